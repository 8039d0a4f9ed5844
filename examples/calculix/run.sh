#!/usr/bin/env bash
# Runs the biaxial test of a grainmat preset in CalculiX through the UMAT shim.
#   bash examples/calculix/run.sh --preset elastic --out out/ccx-elastic [--threads N]
#        [--lib target/release/libgrainmat.so] [--trace] [deck.py options: --axial-strain X
#        --increment D --max-increment D]
# Needs `bash scripts/setup-calculix.sh` (ccx with run-time UMAT loading) and
# `cargo build --release --lib`. Writes into the output folder: biaxial.inp (deck.py),
# material.json (the preset's [material] table: the model, through GRAINMAT_SCENE),
# lib/libGRAINMAT.so (bindings/umat/umat.c linked with libgrainmat: ccx's @ABAQUS_GRAINMAT
# material makes it dlopen libGRAINMAT.so and call umat_), ccx's own outputs (biaxial.dat,
# .sta, .cvg, .frd, ccx.log), and curve.csv / displacements.csv (dat2csv.py). --trace also
# writes umat-trace.txt (one line per UMAT call, GRAINMAT_UMAT_TRACE).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
preset=elastic
out=""
threads=1
lib="${GRAINMAT_LIB:-$root/target/release/libgrainmat.so}"
trace=0
deck_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) preset="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    --lib) lib="$2"; shift 2 ;;
    --trace) trace=1; shift ;;
    --axial-strain|--increment|--max-increment) deck_args+=("$1" "$2"); shift 2 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "run.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -n "$out" ] || out="$root/out/ccx-$(basename "$preset" .toml)"
ccx="${GRAINMAT_CCX:-${GRAINMAT_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/grainmat}/ccx-2.20/bin/ccx}"
[ -x "$ccx" ] || { echo "run.sh: no ccx at $ccx: run bash scripts/setup-calculix.sh" >&2; exit 3; }
[ -f "$lib" ] || { echo "run.sh: no $lib: run cargo build --release --lib" >&2; exit 3; }
lib="$(cd "$(dirname "$lib")" && pwd)/$(basename "$lib")"

mkdir -p "$out/lib"
out="$(cd "$out" && pwd)"
python3 "$here/deck.py" "$preset" "$out" "${deck_args[@]}"
cc -shared -fPIC -O2 -I"$root/include" "$root/bindings/umat/umat.c" "$lib" \
  -Wl,-rpath,"$(dirname "$lib")" -o "$out/lib/libGRAINMAT.so"
cd "$out"
rm -f biaxial.dat biaxial.sta biaxial.cvg biaxial.frd umat-trace.txt curve.csv displacements.csv
env_trace=()
[ "$trace" = 1 ] && env_trace=(GRAINMAT_UMAT_TRACE="$out/umat-trace.txt")
if ! env LD_LIBRARY_PATH="$out/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" \
  GRAINMAT_SCENE="$out/material.json" OMP_NUM_THREADS="$threads" \
  CCX_NPROC_RESULTS="$threads" CCX_NPROC_STIFFNESS="$threads" "${env_trace[@]}" \
  "$ccx" -i biaxial >ccx.log 2>&1; then
  tail -n 20 ccx.log >&2
  echo "run.sh: ccx failed (log: $out/ccx.log)" >&2
  exit 1
fi
# ccx exits 0 after some errors too: a finished job says so.
grep -q "Job finished" ccx.log || { tail -n 20 ccx.log >&2; echo "run.sh: ccx did not finish (log: $out/ccx.log)" >&2; exit 1; }
python3 "$here/dat2csv.py" "$out"
echo "run.sh: $out/curve.csv"
