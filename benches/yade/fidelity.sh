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
#      rate 1.001 x RATE (the scatter between two trajectories of one code on one packing), and
#      at the slower rates of SLOW
#   3. yade -j1 -n -x benches/yade/yade_biaxial.py on the same packing.csv with grainmat's dt, the
#      same strain per step, the same servo of the lateral stress and the cell's shear fixed
#      (and with it free at the sizes in YADE_FREE_SIZES); one YADE job at a time
# then benches/yade/fidelity.py tabulates both codes with the same definitions (per-seed table,
# means and seed scatter, paired differences) into RESULTS and plots q/p and volumetric strain
# against axial strain (PLOT; needs matplotlib, e.g. Debian's python3-matplotlib, which the
# yade package pulls in).
#
# Environment knobs: SIZES ("400 2000"), SEEDS ("1 2 3"), STATE (dense), STRAIN (0.1),
# RATE (1e-5: grainmat rve's default strain per step), CONFINING (300e3), YADE_FREE_SIZES ("400":
# the disc counts at which YADE also runs with the cell's shear free),
# PERTURB (1: also grainmat at 1.001 x RATE, the same test on another chaotic trajectory),
# SLOW (factors below 1, e.g. "0.5 0.25 0.1": also grainmat at those multiples of RATE, the rate
# dependence; default none),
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
YADE_FREE_SIZES="${YADE_FREE_SIZES:-400}"
WORK="${WORK:-$root/target/yade-fidelity}"
RESULTS="${RESULTS:-$here/results/fidelity.md}"
PLOT="${PLOT:-$root/docs/img/fidelity-yade.png}"
NICE="${NICE:-10}"
REUSE="${REUSE:-0}"
PERTURB="${PERTURB:-1}"
SLOW="${SLOW:-}"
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
    # the same test at a strain rate 1.001 x RATE (PERTURB=1): physically the same, a different
    # chaotic trajectory, whose scatter against the first run is the scale any two codes can agree
    # to; and at the slower rates SLOW x RATE: the rate dependence (grainmat only)
    factors=()
    [[ "$PERTURB" == 1 ]] && factors+=(1.001)
    for f in $SLOW; do factors+=("$f"); done
    for f in "${factors[@]}"; do
      v="fixed-rate$f"
      runs+=("grainmat,$v,$n,$seed,$dir/grainmat-$v/rve.csv")
      [[ "$REUSE" == 1 && -f "$dir/grainmat-$v/rve.csv" ]] && continue
      echo "== N=$n seed $seed: grainmat rve --shear fixed --rate $f x $RATE" >&2
      nice -n "$NICE" "$GM" rve --packing "$dir/packing.json" --test biaxial --strain "$STRAIN" \
        --confining "$CONFINING" --rate "$("$PYTHON" -c "print(repr($f * $RATE))")" --shear fixed \
        --out "$dir/grainmat-$v" --json --quiet | tail -n 1 >"$dir/grainmat-$v.json"
    done
    yade_shear=(fixed)
    [[ " $YADE_FREE_SIZES " == *" $n "* ]] && yade_shear+=(free)
    for shear in "${yade_shear[@]}"; do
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
  echo "- \`SIZES=\"$SIZES\" SEEDS=\"$SEEDS\" STATE=$STATE STRAIN=$STRAIN RATE=$RATE CONFINING=$CONFINING YADE_FREE_SIZES=\"$YADE_FREE_SIZES\" PERTURB=$PERTURB SLOW=\"$SLOW\" bash benches/yade/fidelity.sh\`"
} >"$machine"

"$PYTHON" "$here/fidelity.py" --machine "$machine" --results "$RESULTS" --plot "$PLOT" "${runs[@]}"
echo "== written to $RESULTS and $PLOT" >&2
