#!/usr/bin/env bash
# grainmat vs YADE past the peak: drained biaxial compression of the same periodic RVEs to large
# axial strain, with the cell's shear fixed in both codes (the standard periodic biaxial test),
# plus grainmat's free-shear variant. The physics companion of the speed comparison compare.sh.
#
#   bash benches/yade/fidelity.sh          # from anywhere inside the repository
#
# For each disc count N in SIZES and each seed in SEEDS:
#   1. make (or reuse) a packing: grainmat pack --particles N --seed SEED --state STATE
#      (packing.json for grainmat, packing.csv for YADE)
#   2. grainmat rve --test biaxial --strain STRAIN --confining CONFINING --rate RATE
#      --shear fixed, and again with --shear free; with PERTURB=1 also --shear fixed at a strain
#      rate 1.001 x RATE (the scatter between two trajectories of one code on one packing)
#   3. yade -j1 -n -x benches/yade/yade_biaxial.py on the same packing.csv with grainmat's dt, the
#      same strain per step, the same servo of the lateral stress and the cell's shear fixed
#      (YADE_SHEAR="fixed free" adds YADE's free-shear run); one YADE job at a time
# then benches/yade/fidelity.py tabulates both codes with the same definitions (per-seed table,
# means and seed scatter, paired differences) into RESULTS and plots q/p and volumetric strain
# against axial strain (PLOT; needs matplotlib, e.g. Debian's python3-matplotlib, which the
# yade package pulls in).
#
# Environment knobs: SIZES ("400 2000"), SEEDS ("1 2 3"), STATE (dense), STRAIN (0.1),
# RATE (1e-5: grainmat rve's default strain per step), CONFINING (300e3), YADE_SHEAR (fixed),
# PERTURB (1: also grainmat at 1.001 x RATE, the same test on another chaotic trajectory),
# WORK (target/yade-fidelity), RESULTS (benches/yade/results/fidelity.md),
# PLOT (docs/img/fidelity-yade.png), NICE (10), REUSE (1: keep the runs whose output exists), YADE (yade), GRAINMAT (a grainmat binary to use
# instead of building target/release/grainmat), PYTHON (a python3 with matplotlib; default: the
# first of python3, /usr/bin/python3 that has it).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root"

SIZES="${SIZES:-400 2000}"
SEEDS="${SEEDS:-1 2 3}"
STATE="${STATE:-dense}"
STRAIN="${STRAIN:-0.1}"
RATE="${RATE:-1e-5}"
CONFINING="${CONFINING:-300e3}"
YADE_SHEAR="${YADE_SHEAR:-fixed}"
WORK="${WORK:-$root/target/yade-fidelity}"
RESULTS="${RESULTS:-$here/results/fidelity.md}"
PLOT="${PLOT:-$root/docs/img/fidelity-yade.png}"
NICE="${NICE:-10}"
REUSE="${REUSE:-0}"
PERTURB="${PERTURB:-1}"
YADE="${YADE:-yade}"
GM="${GRAINMAT:-$root/target/release/grainmat}"

command -v "$YADE" >/dev/null || { echo "fidelity.sh: '$YADE' not found (bash scripts/setup.sh --bench)" >&2; exit 1; }
if [[ -z "${PYTHON:-}" ]]; then
  PYTHON=python3
  for py in python3 /usr/bin/python3; do
    if command -v "$py" >/dev/null && "$py" -c 'import matplotlib' 2>/dev/null; then PYTHON="$py"; break; fi
  done
fi
if [[ -z "${GRAINMAT:-}" ]]; then
  echo "== building grainmat (release)" >&2
  cargo build --release --quiet
fi
mkdir -p "$WORK" "$(dirname "$RESULTS")" "$(dirname "$PLOT")"
start="$(date -u '+%Y-%m-%d %H:%M UTC')"
start_load="$(cut -d' ' -f1-3 /proc/loadavg)"

runs=()
for n in $SIZES; do
  for seed in $SEEDS; do
    dir="$WORK/n$n-seed$seed-$STATE"
    if [[ ! -f "$dir/packing.json" || ! -f "$dir/packing.csv" ]]; then
      echo "== N=$n seed $seed: grainmat pack" >&2
      nice -n "$NICE" "$GM" pack --particles "$n" --seed "$seed" --state "$STATE" --out "$dir" --json --quiet | tail -n 1 >"$dir.pack.json"
    fi
    dt="$("$PYTHON" -c 'import json, sys; print(repr(json.load(open(sys.argv[1]))["dt"]))' "$dir/packing.json")"
    for shear in fixed free; do
      runs+=("grainmat,$shear,$n,$seed,$dir/grainmat-$shear/rve.csv")
      [[ "$REUSE" == 1 && -f "$dir/grainmat-$shear/rve.csv" ]] && continue
      echo "== N=$n seed $seed: grainmat rve --shear $shear" >&2
      nice -n "$NICE" "$GM" rve --packing "$dir/packing.json" --test biaxial --strain "$STRAIN" \
        --confining "$CONFINING" --rate "$RATE" --shear "$shear" --out "$dir/grainmat-$shear" --json --quiet |
        tail -n 1 >"$dir/grainmat-$shear.json"
    done
    if [[ "$PERTURB" == 1 ]]; then
      # the same test at a strain rate 1.001 x RATE: physically the same, a different chaotic
      # trajectory; its scatter against the first run is the scale any two codes can agree to
      runs+=("grainmat,fixed-rate1.001,$n,$seed,$dir/grainmat-fixed-rate1.001/rve.csv")
      if [[ "$REUSE" != 1 || ! -f "$dir/grainmat-fixed-rate1.001/rve.csv" ]]; then
        echo "== N=$n seed $seed: grainmat rve --shear fixed --rate 1.001 x $RATE" >&2
        nice -n "$NICE" "$GM" rve --packing "$dir/packing.json" --test biaxial --strain "$STRAIN" \
          --confining "$CONFINING" --rate "$("$PYTHON" -c "print(repr(1.001 * $RATE))")" --shear fixed \
          --out "$dir/grainmat-fixed-rate1.001" --json --quiet | tail -n 1 >"$dir/grainmat-fixed-rate1.001.json"
      fi
    fi
    for shear in $YADE_SHEAR; do
      runs+=("yade,$shear,$n,$seed,$dir/yade-$shear.csv")
      [[ "$REUSE" == 1 && -f "$dir/yade-$shear.csv" ]] && continue
      echo "== N=$n seed $seed: YADE --shear $shear (dt=$dt)" >&2
      nice -n "$NICE" "$YADE" -j1 -n -x "$here/yade_biaxial.py" --csv "$dir/packing.csv" --dt "$dt" \
        --axial-strain "$STRAIN" --rate "$RATE" --confining "$CONFINING" --shear "$shear" \
        --out "$dir/yade-$shear.csv" 2>"$dir/yade-$shear.log" | tail -n 1 >"$dir/yade-$shear.json"
    done
  done
done

machine="$WORK/machine.md"
{
  echo "- made on $start (load average at start $start_load, at end $(cut -d' ' -f1-3 /proc/loadavg)): $(lscpu | sed -n 's/^Model name: *//p' | head -n1), $(nproc) logical CPUs, $(uname -sr)"
  gmv="commit $(git -C "$root" rev-parse --short HEAD)"
  git -C "$root" diff --quiet HEAD -- src Cargo.toml Cargo.lock || gmv="$gmv with uncommitted changes in src/"
  [[ -n "${GRAINMAT:-}" ]] && gmv="binary $GRAINMAT"
  echo "- grainmat $gmv; YADE $("$YADE" --version 2>/dev/null | sed -n 's/^Yade version: *//p' | head -n1) (Debian package)"
  echo "- \`SIZES=\"$SIZES\" SEEDS=\"$SEEDS\" STATE=$STATE STRAIN=$STRAIN RATE=$RATE CONFINING=$CONFINING YADE_SHEAR=\"$YADE_SHEAR\" PERTURB=$PERTURB bash benches/yade/fidelity.sh\`"
} >"$machine"

"$PYTHON" "$here/fidelity.py" --machine "$machine" --results "$RESULTS" --plot "$PLOT" "${runs[@]}"
echo "== written to $RESULTS and $PLOT" >&2
