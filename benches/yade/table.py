#!/usr/bin/env python3
"""Turn the JSON lines written by compare.sh into the markdown results tables.

Usage: table.py RUNS.jsonl MACHINE.md > results/MACHINE-KIND.md

RUNS.jsonl holds, per disc count, one line
{"n": N, "pack": {...}, "grainmat_runs": [...], "yade_runs": [...]}: the timed runs in the order
grainmat_runs[0], yade_runs[0], grainmat_runs[1], ..., yade_runs[R-1], grainmat_runs[R]. A
grainmat run is the JSON line printed by `grainmat bench --json` (plus "process_time" from
/usr/bin/time, "load1" and the machine "probe"), a YADE run the one printed by yade_rve.py (plus
"load1" and "probe"), and "pack" the `grainmat pack --json` summary when compare.sh made the
packing in this run.  Standard library only.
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


def median(xs):
    xs = sorted(x for x in xs if x is not None)
    if not xs:
        return None
    m = len(xs) // 2
    return xs[m] if len(xs) % 2 else 0.5 * (xs[m - 1] + xs[m])


def cpu_rate(g, y):
    """grainmat's steps per CPU-second over the whole process (warm-up + timed steps, as YADE's)."""
    pt = g.get("process_time", {})
    cpu = pt.get("cpu_s", 0.0) + pt.get("sys_s", 0.0)
    return y["total_steps"] / cpu if cpu > 0 else None


def rounds(r):
    """Per YADE run k: (YADE run, grainmat runs before and after it)."""
    gs, ys = r["grainmat_runs"], r["yade_runs"]
    return [(y, gs[k], gs[k + 1]) for k, y in enumerate(ys)]


def round_ratio(y, g0, g1):
    """grainmat's steps/s, mean of the runs before and after a YADE run, over YADE's."""
    return 0.5 * (g0["steps_per_s"] + g1["steps_per_s"]) / y["steps_per_s"]


def main():
    runs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
    machine = open(sys.argv[2]).read().strip()
    min_wall = float(os.environ.get("MIN_WALL_S", "2"))
    out = []
    w = out.append
    w("Same packing, same dt, same contact law and parameters, same strain path, one thread each.")
    w("The timed runs are interleaved, grainmat, YADE, grainmat, ..., YADE, grainmat; each YADE run's")
    w("ratio is taken against the mean of the grainmat runs just before and after it (a slow change of a")
    w("shared machine then reaches both sides of a ratio), and the table gives the median of these ratios.")
    w("")
    w(machine)
    w("")
    w("| discs | timed steps | YADE runs | grainmat steps/s (median of runs) | YADE steps/s (median) | **grainmat / YADE** (median of rounds) | rounds min – max | best run / best run | grainmat particle-steps/s | YADE particle-steps/s | contacts at end, grainmat / YADE | p at end (kPa), grainmat / YADE |")
    w("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        gs, ys = r["grainmat_runs"], r["yade_runs"]
        ratios = [round_ratio(*t) for t in rounds(r)]
        gmed = median(g["steps_per_s"] for g in gs)
        ymed = median(y["steps_per_s"] for y in ys)
        best = max(g["steps_per_s"] for g in gs) / max(y["steps_per_s"] for y in ys)
        g, y = gs[-1], ys[-1]
        w(
            f"| {r['n']} | {sig(y['steps'])} | {len(ys)} | {sig(gmed)} | {sig(ymed)} | "
            f"**{median(ratios):.1f}×** | {min(ratios):.1f} – {max(ratios):.1f}× | {best:.1f}× | "
            f"{sig(r['n'] * gmed)} | {sig(r['n'] * ymed)} | "
            f"{g.get('contacts', '–')} / {y['contacts']} | "
            f"{sig(kpa(g.get('p_end')), 5)} / {sig(kpa(y['stress']['p']), 5)} |"
        )
    short = [
        f"{code} at {r['n']} discs ({x['wall_s']:.1f} s)"
        for r in runs
        for code, xs in (("grainmat", r["grainmat_runs"]), ("yade", r["yade_runs"]))
        for x in xs
        if x.get("wall_s", 1e9) < min_wall
    ]
    if short:
        w("")
        w(f"**Warning:** timed runs shorter than {min_wall:g} s: {', '.join(short)}.")
    w("")
    w("Steps/s above are wall-clock rates of the timed loop. On a shared machine a process can get less than one")
    w("full core; CPU-time rates are less sensitive to that (grainmat's counts the whole process: loading, warm-up")
    w("and timed steps, so it is a slight underestimate). Each timed run is also cut into equal segments timed on")
    w("their own (same segments for both codes): another job on the host slows a segment, so the best segment is")
    w("the rate least disturbed. Medians over the rounds / runs:")
    w("")
    w("| discs | grainmat / YADE (CPU time) | grainmat best-segment steps/s (best run) | YADE best-segment steps/s (best run) | ratio of the best segments | ratio of the median segments |")
    w("|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        gs, ys = r["grainmat_runs"], r["yade_runs"]
        cpu = []
        for y, g0, g1 in rounds(r):
            a, b = cpu_rate(g0, y), cpu_rate(g1, y)
            if a and b:
                cpu.append(0.5 * (a + b) / (y["steps"] / y["cpu_s"]))
        gb = max((g.get("best_segment_steps_per_s") or 0) for g in gs)
        yb = max((y.get("best_segment_steps_per_s") or 0) for y in ys)
        gm = median(g.get("median_segment_steps_per_s") for g in gs)
        ym = median(y.get("median_segment_steps_per_s") for y in ys)
        cpu_s = f"{median(cpu):.1f}×" if cpu else "–"
        seg = f"{gb / yb:.1f}×" if gb and yb else "–"
        segm = f"{gm / ym:.1f}×" if gm and ym else "–"
        w(f"| {r['n']} | {cpu_s} | {sig(gb or None)} | {sig(yb or None)} | {seg} | {segm} |")
    w("")
    w("Every timed run in the order it ran (the probe, benches/machine/throughput_probe.c, runs 8 independent")
    w("integer add chains just before each run: near 4 adds per cycle with the core to itself, less when another")
    w("tenant shares it):")
    w("")
    w("| discs | run | code | steps/s | best / median segment steps/s | CPU / wall | probe adds per cycle | load avg (1 min) |")
    w("|---:|---:|---|---:|---:|---:|---:|---:|")
    for r in runs:
        order = []
        for k, g in enumerate(r["grainmat_runs"]):
            order.append(("grainmat", g))
            if k < len(r["yade_runs"]):
                order.append(("YADE", r["yade_runs"][k]))
        for k, (code, x) in enumerate(order):
            if code == "YADE":
                cw = x["cpu_s"] / x["wall_s"]
            else:
                pt = x.get("process_time", {})
                cw = (pt.get("cpu_s", 0.0) + pt.get("sys_s", 0.0)) / pt["elapsed_s"] if pt.get("elapsed_s") else None
            w(
                f"| {r['n']} | {k + 1} | {code} | {sig(x['steps_per_s'])} | "
                f"{sig(x.get('best_segment_steps_per_s'))} / {sig(x.get('median_segment_steps_per_s'))} | "
                f"{'–' if cw is None else f'{cw:.2f}'} | {apc(x)} | {x.get('load1', '–')} |"
            )
    w("")
    w("Run details:")
    w("")
    w("| discs | dt (s) | warm-up + timed steps | axial strain/step | p of the packing (kPa), grainmat / YADE after its 1st step | grainmat Verlet rebuilds (warm-up + timed) | YADE collider runs (timed part; all) | YADE verletDist (m) | grainmat wall (s, one run) | YADE wall (s, one run) |")
    w("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        g, y, p = r["grainmat_runs"][-1], r["yade_runs"][-1], r.get("pack") or {}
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
