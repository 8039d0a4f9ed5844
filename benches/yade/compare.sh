#!/usr/bin/env bash
# grainmat vs YADE: DEM steps per second on one thread, on the same periodic RVE.
#
#   bash benches/yade/compare.sh            # from anywhere inside the repository
#
# For each disc count N (SIZES, default "400 2000 8000"):
#   1. make (or reuse) a grainmat packing: grainmat pack --particles N --seed SEED --state STATE
#      (packing.json for grainmat, packing.csv for YADE)
#   2. calibrate: a short grainmat bench and a short YADE run on that packing give each code's
#      rate; the timed step count K is the larger of the counts that make YADE's timed run take
#      YADE_WALL_S seconds and grainmat's 2.5 x MIN_WALL_S at the calibration rate (which reads
#      low), rounded up to a multiple of 1000 (at 30x YADE's speed grainmat's need decides, and a
#      YADE run then takes 2-5 min); the table flags a timed run shorter than MIN_WALL_S
#   3. timed runs, interleaved: grainmat, YADE, grainmat, ..., YADE, grainmat (ROUNDS YADE runs,
#      each between two grainmat runs, so that a slow change of a shared machine reaches both
#      codes; the table gives the ratio of each YADE run to the mean of its two neighbours).
#      Same packing, same dt, same warm-up (K/10 steps, as grainmat bench does), same K timed
#      steps, same axial strain per step (TOTAL_STRAIN spread over warm-up + K steps):
#        grainmat bench --packing DIR/packing.json --steps K --strain-per-step S --threads 1 --json
#        yade -j1 -n -x benches/yade/yade_rve.py --csv DIR/packing.csv --steps K --warmup K/10 ...
#   4. a YADE profile (O.timingEnabled, yade.timing.stats()) over PROFILE_STEPS extra steps after
#      the last YADE run
# then writes the markdown table to benches/yade/results/MACHINE-KIND.md (CPU model and vector
# build, e.g. amd-epyc-avx2.md) and prints it.
#
# Environment knobs: SIZES, SEED (1), STATE (dense), ROUNDS (3), YADE_WALL_S (60), MIN_WALL_S (2),
# TOTAL_STRAIN (0.005),
# PROFILE_STEPS (2000), RESULTS (benches/yade/results/MACHINE-KIND.md), WORK (target/yade-bench: packings, raw JSON, logs, profiles),
# YADE (yade), VERLET_DIST (YADE verletDist in m; default half grainmat's skin),
# GRAINMAT (a grainmat binary to use instead of building target/release/grainmat),
# NICE (niceness of the timed runs, default -10 when run as root so that other jobs on a shared
# machine disturb the measurement less; 0 to disable).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root"

SIZES="${SIZES:-400 2000 8000}"
SEED="${SEED:-1}"
STATE="${STATE:-dense}"
MIN_WALL_S="${MIN_WALL_S:-2}"
YADE_WALL_S="${YADE_WALL_S:-60}"
ROUNDS="${ROUNDS:-3}"
TOTAL_STRAIN="${TOTAL_STRAIN:-0.005}"
PROFILE_STEPS="${PROFILE_STEPS:-2000}"
WORK="${WORK:-$root/target/yade-bench}"
YADE="${YADE:-yade}"
if [[ -z "${NICE:-}" ]]; then
  if [[ "$(id -u)" == 0 ]]; then NICE=-10; else NICE=0; fi
fi
GM="${GRAINMAT:-$root/target/release/grainmat}"
# One results file per kind of machine (CPU model and the widest vector build the kernels run),
# so that a run on another machine does not overwrite the last one's table.
machine_kind() {
  local model isa
  model="$(lscpu | sed -n 's/^Model name: *//p' | head -n1 | sed 's/([^)]*)//g')"
  if grep -qw avx512f /proc/cpuinfo; then isa=avx512; elif grep -qw avx2 /proc/cpuinfo; then isa=avx2; else isa=baseline; fi
  echo "$model $isa" | tr 'A-Z' 'a-z' | sed 's/[^a-z0-9]\+/-/g; s/^-//; s/-$//'
}
RESULTS="${RESULTS:-$here/results/$(machine_kind).md}"

command -v "$YADE" >/dev/null || { echo "compare.sh: '$YADE' not found (apt-get install yade)" >&2; exit 1; }
command -v python3 >/dev/null || { echo "compare.sh: python3 not found" >&2; exit 1; }

if [[ -z "${GRAINMAT:-}" ]]; then
  echo "== building grainmat (release)" >&2
  cargo build --release --quiet
fi
mkdir -p "$WORK" "$(dirname "$RESULTS")"
runs="$WORK/runs.jsonl"
: >"$runs"

run() { nice -n "$NICE" "$@"; }
# py EXPR FILE...: evaluate a python expression with j[k] = JSON object on the last line of FILE k
py() {
  local expr="$1"; shift
  python3 -c '
import json, math, sys
j = [json.loads(open(f).read().strip().splitlines()[-1]) for f in sys.argv[2:]]
print(eval(sys.argv[1]))' "$expr" "$@"
}

# Machine probe before each timed run (benches/machine/throughput_probe.c): clock and integer
# throughput of this core right now; a drop in adds per cycle means a busy hyperthread sibling.
probe_bin="$WORK/throughput_probe"
if command -v cc >/dev/null && cc -O1 -o "$probe_bin" "$root/benches/machine/throughput_probe.c" 2>/dev/null; then
  probe() { "$probe_bin"; }
else
  probe() { echo '{"imul_chain_ghz": null, "independent_adds_per_ns": null, "adds_per_cycle": null}'; }
fi

start_load="$(cut -d' ' -f1-3 /proc/loadavg)"
# gm_run N DIR K SPS OUT: one timed grainmat run; its JSON (with process time, load, probe) to OUT
gm_run() {
  local n="$1" dir="$2" k="$3" sps="$4" out="$5" load pr
  load="$(cut -d' ' -f1 /proc/loadavg)"
  pr="$(probe)"
  /usr/bin/time -f '{"cpu_s": %U, "sys_s": %S, "elapsed_s": %e}' -o "$out.time" \
    nice -n "$NICE" "$GM" bench --packing "$dir/packing.json" --steps "$k" --strain-per-step "$sps" --threads 1 --json --quiet |
    tail -n 1 >"$out.raw"
  python3 -c '
import json, sys
g = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
g["process_time"] = json.load(open(sys.argv[2])); g["load1"] = float(sys.argv[3]); g["probe"] = json.loads(sys.argv[4])
print(json.dumps(g))' "$out.raw" "$out.time" "$load" "$pr" >"$out"
  rm -f "$out.raw" "$out.time"
}
# yade_run N DIR K WARM DT SPS VD OUT [PROFILE]: one timed YADE run (with the profile when PROFILE=1)
yade_run() {
  local n="$1" dir="$2" k="$3" warm="$4" dt="$5" sps="$6" vd="$7" out="$8" prof="${9:-0}" load pr extra=()
  load="$(cut -d' ' -f1 /proc/loadavg)"
  pr="$(probe)"
  if [[ "$prof" == 1 ]]; then extra=(--profile "$PROFILE_STEPS" --profile-out "$WORK/yade-profile-$n.txt"); fi
  run "$YADE" -j1 -n -x "$here/yade_rve.py" --csv "$dir/packing.csv" --steps "$k" --warmup "$warm" \
    --dt "$dt" --strain-per-step "$sps" --verlet-dist "$vd" "${extra[@]}" \
    2>"$out.log" | tail -n 1 >"$out.raw"
  python3 -c '
import json, sys
y = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
y["load1"] = float(sys.argv[2]); y["probe"] = json.loads(sys.argv[3])
print(json.dumps(y))' "$out.raw" "$load" "$pr" >"$out"
  rm -f "$out.raw"
}

for n in $SIZES; do
  dir="$WORK/n$n-seed$SEED-$STATE"
  if [[ ! -f "$dir/packing.json" || ! -f "$dir/packing.csv" ]]; then
    echo "== N=$n: grainmat pack --particles $n --seed $SEED --state $STATE" >&2
    "$GM" pack --particles "$n" --seed "$SEED" --state "$STATE" --out "$dir" --json --quiet | tail -n 1 >"$dir.pack.json"
  fi
  # The packing's cell may be slightly skewed (the consolidation servo holds the shear stress at
  # zero); the CSV header carries the full cell matrix (cell_x, cell_y, cell_xy, cell_yx).
  # YADE enlarges every bound by verletDist and re-sorts when a body has left its bound, i.e. it
  # finds pairs with a gap below 2*verletDist and rebuilds after a displacement of verletDist;
  # grainmat's Verlet list with skin s finds gaps below s and rebuilds after s/2: verletDist = s/2.
  vd="${VERLET_DIST:-$(py '0.5 * j[0]["skin"]' "$dir/packing.json")}"

  echo "== N=$n: calibration" >&2
  # (grainmat's rate over a short run is pessimistic: its first steps pay for the initial
  # neighbour lists and cold caches, so calibrate over 10000 steps)
  run "$GM" bench --packing "$dir/packing.json" --steps 10000 --strain-per-step 1e-7 --threads 1 --json --quiet |
    tail -n 1 >"$WORK/cal-gm-$n.json"
  dt="$(py 'repr(j[0]["dt"])' "$WORK/cal-gm-$n.json")"
  run "$YADE" -j1 -n -x "$here/yade_rve.py" --csv "$dir/packing.csv" --steps 300 --warmup 30 \
    --dt "$dt" --strain-per-step 1e-7 --verlet-dist "$vd" 2>"$WORK/cal-yade-$n.log" | tail -n 1 >"$WORK/cal-yade-$n.json"
  # K: YADE's timed run about YADE_WALL_S seconds, and grainmat's at least MIN_WALL_S (2.5 x MIN_WALL_S
  # at the calibration rate: its short run pays for cold caches and the first lists, so it reads low)
  k="$(py "int(math.ceil(max($YADE_WALL_S * j[1]['steps_per_s'], $MIN_WALL_S * 2.5 * j[0]['steps_per_s']) / 1000.0)) * 1000" \
    "$WORK/cal-gm-$n.json" "$WORK/cal-yade-$n.json")"
  warm=$((k / 10))
  sps="$(python3 -c "print(repr($TOTAL_STRAIN / ($k + $warm)))")"

  # Interleaved: grainmat, YADE, grainmat, YADE, ..., grainmat (ROUNDS YADE runs, each between
  # two grainmat runs), so that a slow change of the machine (another tenant) reaches both codes.
  for ((r = 0; r <= ROUNDS; r++)); do
    echo "== N=$n: grainmat bench $((r + 1))/$((ROUNDS + 1)), $warm + $k steps" >&2
    gm_run "$n" "$dir" "$k" "$sps" "$WORK/gm-$n-$r.json"
    if ((r < ROUNDS)); then
      echo "== N=$n: YADE $((r + 1))/$ROUNDS, $warm + $k steps (dt=$dt, strain/step=$sps, verletDist=$vd)" >&2
      yade_run "$n" "$dir" "$k" "$warm" "$dt" "$sps" "$vd" "$WORK/yade-$n-$r.json" "$((r + 1 == ROUNDS ? 1 : 0))"
    fi
  done
  # grainmat's rebuild counter covers the assembly's whole life; the packing's share is
  # subtracted in the table (pack_rebuilds)
  pack_rebuilds="$(py 'j[0]["rebuilds"]' "$dir/packing.json")"
  python3 -c '
import json, sys
n, rounds, work, pack, pack_rebuilds = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4], int(sys.argv[5])
gms = [json.load(open(f"{work}/gm-{n}-{r}.json")) for r in range(rounds + 1)]
for g in gms:
    g["pack_rebuilds"] = pack_rebuilds
ys = [json.load(open(f"{work}/yade-{n}-{r}.json")) for r in range(rounds)]
p = json.loads(open(pack).read().strip().splitlines()[-1]) if pack else {}
print(json.dumps({"n": n, "pack": p, "grainmat_runs": gms, "yade_runs": ys}))' \
    "$n" "$ROUNDS" "$WORK" "$( [[ -f $dir.pack.json ]] && echo "$dir.pack.json" )" "$pack_rebuilds" >>"$runs"
done
end_load="$(cut -d' ' -f1-3 /proc/loadavg)"

machine="$WORK/machine.md"
{
  echo "- machine: $(lscpu | sed -n 's/^Model name: *//p' | head -n1), $(nproc) logical CPUs ($(lscpu | sed -n 's/^Core(s) per socket: *//p' | head -n1) cores per socket, $(lscpu | sed -n 's/^Socket(s): *//p' | head -n1) socket, $(lscpu | sed -n 's/^Hypervisor vendor: *//p' | head -n1) guest), $(awk '/MemTotal/ {printf "%.0f GiB", $2/1048576}' /proc/meminfo), $(uname -sr)"
  echo "- date: $(date -u '+%Y-%m-%d %H:%M UTC'); load average (1/5/15 min) at start $start_load, at end $end_load; timed runs at niceness $NICE"
  if [[ -n "${GRAINMAT:-}" ]]; then gmv="binary $GRAINMAT"
  else
    gmv="commit $(git -C "$root" rev-parse --short HEAD)"
    git -C "$root" diff --quiet HEAD -- src Cargo.toml Cargo.lock || gmv="$gmv with uncommitted changes in src/"
    gmv="$gmv, release build"
  fi
  echo "- grainmat $gmv ($(rustc --version | cut -d' ' -f1-2)), \`grainmat bench --threads 1\`"
  echo "- YADE $("$YADE" --version 2>/dev/null | sed -n 's/^Yade version: *//p' | head -n1) (Debian package, double precision), \`yade -j1\` (O.numThreads = 1)"
  echo "- packings: \`grainmat pack --seed $SEED --state $STATE\`; total axial strain $TOTAL_STRAIN over warm-up + timed steps; rerun: \`bash benches/yade/compare.sh\`"
} >"$machine"

MIN_WALL_S="$MIN_WALL_S" ROUNDS="$ROUNDS" python3 "$here/table.py" "$runs" "$machine" >"$RESULTS"
for n in $SIZES; do
  if [[ -f "$WORK/yade-profile-$n.txt" ]]; then
    { echo; echo "YADE profile, $n discs (\`O.timingEnabled = True\`, \`yade.timing.stats()\`; inclusive times, the indented lines split NewtonIntegrator):"; echo; echo '```'; cat "$WORK/yade-profile-$n.txt"; echo '```'; } >>"$RESULTS"
  fi
done
cat "$RESULTS"
echo "== written to $RESULTS" >&2
