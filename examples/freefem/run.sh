#!/usr/bin/env bash
# Run the FreeFEM biaxial host (examples/freefem/biaxial.edp) on a preset or scene TOML.
#   bash examples/freefem/run.sh --preset quick [--out DIR]
#   bash examples/freefem/run.sh my-scene.toml --out out/mine
#   --element p1 (default: P1 triangles, 2 per cell, 1 point each), p1x (P1, 4 triangles per cell
#   cut by both diagonals around a centre vertex, 1 point each), p2 (P2, 3 points each: qf2pT) or
#   p2-7 (P2, 7 points each: qf5pT)
# Needs `bash scripts/setup.sh` (FreeFEM + the plugin in target/freefem/grainmat.so).
# Environment: GRAINMAT_FF_PLUGIN_DIR (folder of grainmat.so, default <repo>/target/freefem);
# GRAINMAT_LIB_DIR (folder of libgrainmat.so to use instead of the plugin's rpath
# <repo>/target/release, via LD_LIBRARY_PATH).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
scene="" ; out="" ; element="p1"
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) scene="$repo/examples/biaxial/presets/$2.toml"; name="$2"; shift 2;;
    --out) out="$2"; shift 2;;
    --element) element="$2"; shift 2;;
    -h|--help) sed -n 2,11p "$0"; exit 0;;
    *) scene="$1"; name="$(basename "$1" .toml)"; shift;;
  esac
done
[ -n "$scene" ] || { echo "run.sh: give --preset NAME or SCENE.toml" >&2; exit 2; }
[ -f "$scene" ] || { echo "run.sh: no scene file $scene" >&2; exit 2; }
out="${out:-$repo/out/freefem-$name}"
mkdir -p "$out"
out="$(cd "$out" && pwd)"
scene="$(cd "$(dirname "$scene")" && pwd)/$(basename "$scene")"
plugin_dir="${GRAINMAT_FF_PLUGIN_DIR:-$repo/target/freefem}"
[ -f "$plugin_dir/grainmat.so" ] || { echo "run.sh: $plugin_dir/grainmat.so missing: run bash scripts/setup.sh" >&2; exit 2; }
command -v FreeFem++ >/dev/null || { echo "run.sh: FreeFem++ not found: run bash scripts/setup.sh" >&2; exit 2; }
python3 "$here/preset2idp.py" "$scene" "$out" "$element"
cp "$scene" "$out/scene.toml"
if [ -n "${GRAINMAT_LIB_DIR:-}" ]; then
  export LD_LIBRARY_PATH="$GRAINMAT_LIB_DIR${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
fi
# Debian's FreeFEM finds neither its own plugins nor its idp files without these.
export FF_LOADPATH="$plugin_dir;/usr/lib/freefem++;/usr/lib/x86_64-linux-gnu/freefem++"
export FF_INCLUDEPATH="$out;/usr/include/freefem++/idp;/usr/share/freefem++/idp"
cd "$out"
t0=$(date +%s.%N)
status=0
FreeFem++ -nw -ns -v 0 "$here/biaxial.edp" > freefem.log 2>&1 || status=$?
t1=$(date +%s.%N)
# the curve so far is plotted also when the run stopped early
if [ -s curve.csv ]; then
  python3 "$here/plot_curve.py" "$out/curve.csv" "$out/load_curve.png" || echo "run.sh: no load_curve.png" >&2
fi
if [ $status -ne 0 ]; then
  tail -20 freefem.log >&2
  echo "run.sh: FreeFEM failed (status $status), log: $out/freefem.log" >&2
  exit $status
fi
grep '^biaxial.edp:' freefem.log | tail -1
python3 -c "import sys; print('run.sh: wall %.2f s (FreeFEM process), outputs in %s' % (float(sys.argv[2]) - float(sys.argv[1]), sys.argv[3]))" "$t0" "$t1" "$out"
