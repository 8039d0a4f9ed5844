#!/usr/bin/env bash
# Set-up of the DOLFINx (FEniCSx) host, examples/fenicsx: a virtual environment with CPython >= 3.12
# and the binary wheel dolfinx-solver-real (DOLFINx 0.11 + PETSc + mpi4py + MPICH, whose
# `mpiexec` lands in the venv's bin/), numpy and matplotlib (the load-curve PNG).
#
# The venv lives OUTSIDE the clone, in ${XDG_CACHE_HOME:-$HOME/.cache}/grainmat/fenicsx-venv
# (override: GM_FENICSX_VENV), so that every clone on the machine reuses the ~600 MB install;
# its path is written to target/fenicsx-venv (ignored) for the tests and the docs' commands.
# Idempotent: when the venv's stamp matches the pinned requirements it only checks the import.
#   bash scripts/setup-fenicsx.sh
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/.." && pwd)"
venv="${GM_FENICSX_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/grainmat/fenicsx-venv}"
reqs="dolfinx-solver-real==0.11.0.post0 numpy matplotlib"
stamp="$venv/.grainmat-stamp"

find_python() {
  local c v
  local cands=()
  [ -n "${GM_PYTHON:-}" ] && cands+=("$GM_PYTHON")
  for v in 3.14 3.13 3.12; do
    command -v "python$v" >/dev/null 2>&1 && cands+=("$(command -v "python$v")")
  done
  command -v python3 >/dev/null 2>&1 && cands+=("$(command -v python3)")
  for c in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.1[2-9]*/bin/python3 \
           /usr/local/bin/python3.1[2-9] /opt/python*/bin/python3 /opt/conda/bin/python3; do
    [ -x "$c" ] && cands+=("$c")
  done
  for c in "${cands[@]}"; do
    if "$c" -c 'import sys, venv, ensurepip; sys.exit(0 if sys.version_info >= (3, 12) else 1)' \
        >/dev/null 2>&1; then
      echo "$c"
      return 0
    fi
  done
  return 1
}

if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$reqs" ] \
   && "$venv/bin/python" -c 'import dolfinx_solver, dolfinx, numpy, matplotlib' >/dev/null 2>&1; then
  :
else
  py="$(find_python)" || {
    echo "setup-fenicsx: no CPython >= 3.12 with venv/ensurepip found (looked at \$GM_PYTHON," \
         "python3.1x on PATH, ~/.pyenv/versions/3.1[2-9]*, /usr/local/bin, /opt)." >&2
    echo "setup-fenicsx: install one (e.g. 'pyenv install 3.12', or Debian 13's python3)" \
         "or set GM_PYTHON=/path/to/python3.12, then rerun." >&2
    exit 1
  }
  echo "setup-fenicsx: venv $venv with $("$py" -c 'import sys; print(sys.version.split()[0])') ($py)"
  rm -rf "$venv"
  mkdir -p "$(dirname "$venv")"
  "$py" -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
  # shellcheck disable=SC2086
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check $reqs
  "$venv/bin/python" -c 'import dolfinx_solver, dolfinx; print("setup-fenicsx: DOLFINx", dolfinx.__version__)'
  echo "$reqs" > "$stamp"
fi
[ -x "$venv/bin/mpiexec" ] || { echo "setup-fenicsx: $venv/bin/mpiexec missing (the wheel's MPICH)" >&2; exit 1; }
mkdir -p "$repo/target"
echo "$venv" > "$repo/target/fenicsx-venv"
echo "setup-fenicsx: ok ($venv)"
