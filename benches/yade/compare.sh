#!/usr/bin/env bash
# grainmat vs YADE: DEM steps per second on one thread, on the same periodic RVE.
#
#   bash benches/yade/compare.sh            # from the repository root (or anywhere inside it)
#
# For each disc count N (SIZES, default "400 2000 8000"):
#   1. make (or reuse) a grainmat packing: grainmat pack --particles N --seed SEED --state STATE
#   2. calibrate: a short grainmat bench and a short YADE run on that packing give each code's
#      rate; the timed step count K is chosen so that the faster code runs >= MIN_WALL_S seconds
#      (the slower one then runs longer), rounded up to a multiple of 1000
#   3. timed runs, same packing, same K, same dt and axial strain per step:
#        grainmat bench --packing DIR/packing.json --steps K --threads 1 --json
#        yade -j1 -n -x benches/yade/yade_rve.py --csv DIR/packing.csv --steps K ...
#   4. a YADE profile (O.timingEnabled, yade.timing.stats()) over PROFILE_STEPS extra steps
# then writes the markdown table (benches/yade/results.md) and prints it.
#
# Environment knobs: SIZES, SEED (1), STATE (dense), MIN_WALL_S (10), PROFILE_STEPS (2000),
# WORK (target/yade-bench: packings, raw JSON, logs), YADE (yade), VERLET_DIST (see below).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root"

SIZES="${SIZES:-400 2000 8000}"
SEED="${SEED:-1}"
STATE="${STATE:-dense}"
MIN_WALL_S="${MIN_WALL_S:-10}"
PROFILE_STEPS="${PROFILE_STEPS:-2000}"
WORK="${WORK:-$root/target/yade-bench}"
YADE="${YADE:-yade}"
GM="$root/target/release/grainmat"
RESULTS="$here/results.md"

command -v "$YADE" >/dev/null || { echo "compare.sh: '$YADE' not found (apt-get install yade)" >&2; exit 1; }
command -v python3 >/dev/null || { echo "compare.sh: python3 not found" >&2; exit 1; }

echo "== building grainmat (release)" >&2
cargo build --release --quiet
mkdir -p "$WORK"
runs="$WORK/runs.jsonl"
: >"$runs"

# json FILE KEY: print a top-level key of the one-line JSON object in FILE
json() { python3 -c 'import json,sys; print(json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])[sys.argv[2]])' "$1" "$2"; }
# lastline: keep the last line of stdin (the JSON summary of both tools)
lastline() { tail -n 1; }

start_load="$(cut -d' ' -f1-3 /proc/loadavg)"
for n in $SIZES; do
  dir="$WORK/n$n-s$SEED-$STATE"
  if [[ ! -f "$dir/packing.json" || ! -f "$dir/packing.csv" ]]; then
    echo "== N=$n: grainmat pack" >&2
    "$GM" pack --particles "$n" --seed "$SEED" --state "$STATE" --out "$dir" --json --quiet | lastline >"$dir.pack.json"
  fi

  # grainmat's neighbour skin, so that YADE gets a comparable Verlet distance: YADE enlarges
  # every bound by verletDist and re-sorts when a body has moved by more than that, i.e. it
  # finds pairs with a gap below 2*verletDist; a Verlet list with skin s finds gaps below s.
  # Default: verletDist = half grainmat's skin when the bench reports it, else YADE's default
  # (-0.5 = half the smallest radius).
  echo "== N=$n: calibration" >&2
  "$GM" bench --packing "$dir/packing.json" --steps 2000 --threads 1 --json --quiet | lastline >"$WORK/cal-gm-$n.json"
  dt="$(json "$WORK/cal-gm-$n.json" dt)"
  sps="$(json "$WORK/cal-gm-$n.json" strain_per_step)"
  skin="$(python3 -c 'import json,sys; d=json.loads(open(sys.argv[1]).read()); print(d.get("skin", d.get("skin_m", "")))' "$WORK/cal-gm-$n.json")"
  if [[ -n "${VERLET_DIST:-}" ]]; then vd="$VERLET_DIST"
  elif [[ -n "$skin" ]]; then vd="$(python3 -c "print(0.5*float('$skin'))")"
  else vd=-0.5; fi
  "$YADE" -j1 -n -x "$here/yade_rve.py" --csv "$dir/packing.csv" --steps 300 --warmup 50 \
    --dt "$dt" --strain-per-step "$sps" --verlet-dist "$vd" 2>"$WORK/cal-yade-$n.log" | lastline >"$WORK/cal-yade-$n.json"
  k="$(python3 -c '
import json, math, sys
g = json.load(open(sys.argv[1])); y = json.load(open(sys.argv[2]))
rate = max(g["steps_per_s"], y["steps_per_s"])
print(int(math.ceil(float(sys.argv[3]) * 1.2 * rate / 1000.0)) * 1000)' "$WORK/cal-gm-$n.json" "$WORK/cal-yade-$n.json" "$MIN_WALL_S")"

  echo "== N=$n: grainmat bench, $k steps" >&2
  "$GM" bench --packing "$dir/packing.json" --steps "$k" --threads 1 --json --quiet | lastline >"$WORK/gm-$n.json"
  echo "== N=$n: YADE, $k steps (dt=$dt, strain/step=$sps, verletDist=$vd)" >&2
  "$YADE" -j1 -n -x "$here/yade_rve.py" --csv "$dir/packing.csv" --steps "$k" --warmup 0 \
    --dt "$dt" --strain-per-step "$sps" --verlet-dist "$vd" \
    --profile "$PROFILE_STEPS" --profile-out "$WORK/yade-profile-$n.txt" \
    2>"$WORK/yade-$n.log" | lastline >"$WORK/yade-$n.json"
  python3 -c '
import json, sys
print(json.dumps({"n": int(sys.argv[1]), "grainmat": json.load(open(sys.argv[2])), "yade": json.load(open(sys.argv[3]))}))' \
    "$n" "$WORK/gm-$n.json" "$WORK/yade-$n.json" >>"$runs"
done
end_load="$(cut -d' ' -f1-3 /proc/loadavg)"

machine="$WORK/machine.md"
{
  echo "- machine: $(lscpu | sed -n 's/^Model name: *//p' | head -n1), $(nproc) logical CPUs ($(lscpu | sed -n 's/^Core(s) per socket: *//p' | head -n1) cores/socket, $(lscpu | sed -n 's/^Socket(s): *//p' | head -n1) socket), $(awk '/MemTotal/ {printf "%.0f GiB", $2/1048576}' /proc/meminfo), $(uname -sr)"
  echo "- date: $(date -u '+%Y-%m-%d %H:%M UTC'); load average (1/5/15 min) at start $start_load, at end $end_load"
  echo "- grainmat: $(git -C "$root" describe --always --dirty) ($(rustc --version)), \`grainmat bench --threads 1\`"
  echo "- YADE: $("$YADE" --version 2>/dev/null | sed -n 's/^Yade version: *//p' | head -n1) (Debian package), \`yade -j1\` (O.numThreads = 1)"
  echo "- packings: \`grainmat pack --seed $SEED --state $STATE\`; rerun: \`bash benches/yade/compare.sh\`"
} >"$machine"

python3 "$here/table.py" "$runs" "$machine" >"$RESULTS"
for n in $SIZES; do
  if [[ -f "$WORK/yade-profile-$n.txt" ]]; then
    { echo; echo "YADE profile, $n discs (\`O.timingEnabled = True\`, \`yade.timing.stats()\`):"; echo; echo '```'; cat "$WORK/yade-profile-$n.txt"; echo '```'; } >>"$RESULTS"
  fi
done
cat "$RESULTS"
