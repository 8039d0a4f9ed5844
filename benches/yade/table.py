#!/usr/bin/env python3
"""Turn the JSON lines written by compare.sh into the markdown results tables.

Usage: table.py RUNS.jsonl MACHINE.md > results/MACHINE-KIND.md

RUNS.jsonl holds, per disc count, one line
{"n": N, "pack": {...}, "grainmat": {...}, "yade": {...}} where "grainmat" is the JSON line
printed by `grainmat bench --json` (plus "process_time" from /usr/bin/time and "load1"),
"yade" the one printed by yade_rve.py (plus "load1"), and "pack" the `grainmat pack --json`
summary when compare.sh made the packing in this run.  Standard library only.
"""
import json
import os
import sys


def sig(x, digits=3):
    """Significant digits with thin-space thousands separators for big numbers."""
    if x is None:
        return "–"
    if abs(x) >= 10 ** digits:
        return f"{round(x, -int(len(str(int(abs(x)))) - digits)):,.0f}".replace(",", "\u202f")
    return f"{x:.{digits}g}"


def apc(run):
    """Adds per cycle of the machine probe taken before a run (benches/machine/throughput_probe.c)."""
    x = (run.get("probe") or {}).get("adds_per_cycle")
    return "–" if x is None else f"{x:.2f}"


def kpa(x):
    return None if x is None else x / 1e3


def main():
    runs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
    machine = open(sys.argv[2]).read().strip()
    min_wall = float(os.environ.get("MIN_WALL_S", "10"))
    out = []
    w = out.append
    w("Same packing, same dt, same contact law and parameters, same strain path, one thread each.")
    w("")
    w(machine)
    w("")
    w("| discs | timed steps | grainmat steps/s | YADE steps/s | **grainmat / YADE** | grainmat particle-steps/s | YADE particle-steps/s | contacts at end, grainmat / YADE | p at end (kPa), grainmat / YADE |")
    w("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        g, y = r["grainmat"], r["yade"]
        ratio = g["steps_per_s"] / y["steps_per_s"]
        w(
            f"| {r['n']} | {sig(y['steps'])} | {sig(g['steps_per_s'])} | {sig(y['steps_per_s'])} | "
            f"**{ratio:.1f}×** | {sig(g['particle_steps_per_s'])} | {sig(y['particle_steps_per_s'])} | "
            f"{g.get('contacts', '–')} / {y['contacts']} | "
            f"{sig(kpa(g.get('p_end')), 5)} / {sig(kpa(y['stress']['p']), 5)} |"
        )
    short = [
        f"{code} at {r['n']} discs ({r[code]['wall_s']:.1f} s)"
        for r in runs
        for code in ("grainmat", "yade")
        if r[code].get("wall_s", 1e9) < min_wall
    ]
    if short:
        w("")
        w(f"**Warning:** timed runs shorter than {min_wall:g} s: {', '.join(short)}.")
    w("")
    w("Steps/s above are wall-clock rates of the timed loop. On a shared machine a process can get less than one")
    w("full core; the CPU-time rates below are less sensitive to that (grainmat's counts the whole process: loading,")
    w("warm-up and timed steps, so it is a slight underestimate). The probe (benches/machine/throughput_probe.c) runs")
    w("8 independent integer add chains just before each timed run: about 4.5 adds per cycle with the core to itself,")
    w("less when a hyperthread sibling is busy:")
    w("")
    w("| discs | grainmat steps per CPU-s | YADE steps per CPU-s | grainmat / YADE (CPU) | YADE CPU / wall | load avg (1 min) at grainmat / YADE run | probe adds per cycle before grainmat / YADE run |")
    w("|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        g, y = r["grainmat"], r["yade"]
        pt = g.get("process_time", {})
        gcpu = pt.get("cpu_s", 0.0) + pt.get("sys_s", 0.0)
        total = y["total_steps"]  # grainmat runs the same warm-up + timed steps
        g_rate = total / gcpu if gcpu > 0 else None
        y_rate = y["steps"] / y["cpu_s"]
        ratio = f"{g_rate / y_rate:.1f}×" if g_rate else "–"
        w(
            f"| {r['n']} | {sig(g_rate)} | {sig(y_rate)} | {ratio} | {y['cpu_s'] / y['wall_s']:.2f} | "
            f"{g.get('load1', '–')} / {y.get('load1', '–')} | "
            f"{apc(g)} / {apc(y)} |"
        )
    w("")
    w("Each timed run is cut into equal segments timed on their own (same segments for both codes). Another job on")
    w("the host (a busy sibling hyperthread, a neighbour's memory traffic) slows a segment; the best segment is the")
    w("rate least disturbed, the median the typical one:")
    w("")
    w("| discs | segments | grainmat best / median steps/s | YADE best / median steps/s | grainmat / YADE (best) | grainmat / YADE (median) |")
    w("|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        g, y = r["grainmat"], r["yade"]
        gb, gm = g.get("best_segment_steps_per_s"), g.get("median_segment_steps_per_s")
        yb, ym = y.get("best_segment_steps_per_s"), y.get("median_segment_steps_per_s")
        if None in (gb, gm, yb, ym):
            continue
        w(
            f"| {r['n']} | {g.get('segments', '–')} / {y.get('segments', '–')} | {sig(gb)} / {sig(gm)} | "
            f"{sig(yb)} / {sig(ym)} | {gb / yb:.1f}× | {gm / ym:.1f}× |"
        )
    w("")
    w("Run details:")
    w("")
    w("| discs | dt (s) | warm-up + timed steps | axial strain/step | p of the packing (kPa), grainmat / YADE after its 1st step | grainmat Verlet rebuilds (warm-up + timed) | YADE collider runs (timed part; all) | YADE verletDist (m) | grainmat wall (s) | YADE wall (s) |")
    w("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        g, y, p = r["grainmat"], r["yade"], r.get("pack") or {}
        rebuilds = g["rebuilds"] - g["pack_rebuilds"] if "pack_rebuilds" in g and "rebuilds" in g else "–"
        w(
            f"| {r['n']} | {sig(y['dt'], 4)} | {y['warmup_steps']} + {y['steps']} | {sig(y['strain_per_step'])} | "
            f"{sig(kpa(p.get('p')), 5)} / {sig(kpa(y['stress_first_step']['p']), 5)} | {rebuilds} | "
            f"{y['collider_runs']}; {y.get('collider_runs_total', '–')} | {sig(y['verlet_dist_m'])} | "
            f"{sig(g.get('wall_s'))} | {sig(y['wall_s'])} |"
        )
    w("")
    print("\n".join(out))


if __name__ == "__main__":
    main()
