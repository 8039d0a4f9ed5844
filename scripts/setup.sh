#!/usr/bin/env bash
# Installs what grainmat's build, tests and examples need on a Debian 12 machine that has a
# Rust toolchain (rustup, Rust >= 1.80). Idempotent: skips what is already there.
#   bash scripts/setup.sh            # build + test dependencies
#   bash scripts/setup.sh --bench    # also YADE, for benches/yade/compare.sh
set -euo pipefail

need_apt=()
command -v cc >/dev/null 2>&1 || need_apt+=(build-essential)
command -v python3 >/dev/null 2>&1 || need_apt+=(python3)
if [ "${1:-}" = "--bench" ]; then
  command -v yade >/dev/null 2>&1 || need_apt+=(yade)
fi
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: apt-get install ${need_apt[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

# numpy for the Python binding's tests: pip where the interpreter allows it, else Debian's package.
if ! python3 -c 'import numpy' >/dev/null 2>&1; then
  echo "setup: installing numpy"
  python3 -m pip install --quiet numpy 2>/dev/null \
    || { export DEBIAN_FRONTEND=noninteractive; apt-get update -qq; apt-get install -y -qq python3-numpy >/dev/null; }
fi
python3 -c 'import numpy' || { echo "setup: numpy is still missing" >&2; exit 1; }

# pip, setuptools and wheel (bdist_wheel, for setuptools < 70.1): the test that installs
# bindings/python as a package builds it offline with them.
if ! python3 -c 'import setuptools, pip, wheel' >/dev/null 2>&1; then
  echo "setup: installing pip, setuptools and wheel"
  python3 -m pip install --quiet setuptools wheel 2>/dev/null \
    || { export DEBIAN_FRONTEND=noninteractive; apt-get update -qq; apt-get install -y -qq python3-pip python3-setuptools python3-wheel >/dev/null; }
fi
python3 -c 'import setuptools, pip, wheel' || { echo "setup: pip, setuptools or wheel still missing" >&2; exit 1; }

# The C ABI tests need the cdylib built with the profile the tests run in.
cargo build --release --lib --quiet

# The other hosts that drive the same library (FreeFEM, DOLFINx, CalculiX): each has its own
# idempotent set-up script, run here so that the README's two commands stay two.
here="$(cd "$(dirname "$0")" && pwd)"
for host in freefem fenicsx calculix; do
  if [ -f "$here/setup-$host.sh" ]; then
    bash "$here/setup-$host.sh"
  fi
done
echo "setup: ok"
