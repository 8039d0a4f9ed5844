#!/usr/bin/env bash
# Run any FreeFEM script that does `load "grainmat"`, in folder DIR (default: the current one),
# with the environment Debian's FreeFEM needs (FF_LOADPATH, FF_INCLUDEPATH).
#   bash examples/freefem/run-edp.sh examples/freefem/bad_input.edp /tmp/bad
# GRAINMAT_FF_PLUGIN_DIR and GRAINMAT_LIB_DIR as for run.sh.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
script="$(cd "$(dirname "$1")" && pwd)/$(basename "$1")"
dir="${2:-.}"
mkdir -p "$dir"
plugin_dir="${GRAINMAT_FF_PLUGIN_DIR:-$repo/target/freefem}"
if [ -n "${GRAINMAT_LIB_DIR:-}" ]; then
  export LD_LIBRARY_PATH="$GRAINMAT_LIB_DIR${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
fi
export FF_LOADPATH="$plugin_dir;/usr/lib/freefem++;/usr/lib/x86_64-linux-gnu/freefem++"
export FF_INCLUDEPATH="$(cd "$dir" && pwd);/usr/include/freefem++/idp;/usr/share/freefem++/idp"
cd "$dir"
exec FreeFem++ -nw -ns -v 0 "$script"
