#!/usr/bin/env python3
"""Turn the JSON lines written by compare.sh into the markdown results table.

Usage: table.py RUNS.jsonl MACHINE.txt > results.md

RUNS.jsonl holds, per particle count, one line {"n": N, "grainmat": {...}, "yade": {...}}
where the two objects are the JSON lines printed by `grainmat bench --json` and by
yade_rve.py.  Standard library only (runs with the system python3).
"""
import json
import sys


def fmt(x, digits=3):
    if x is None:
        return "–"
    if isinstance(x, int):
        return f"{x:,}".replace(",", "\u202f")
    if x == 0:
        return "0"
    return f"{x:.{digits}g}"


def gm_stress(g):
    """grainmat's stress check, whichever of the documented key layouts the bench prints."""
    s = g.get("stress")
    if isinstance(s, dict):
        return s
    if isinstance(s, list) and len(s) >= 3:  # Voigt (xx, yy, xy), tension positive
        xx, yy, xy = s[0], s[1], s[2]
        p = -0.5 * (xx + yy)
        q = (0.25 * (xx - yy) ** 2 + xy * xy) ** 0.5
        return {"xx": xx, "yy": yy, "xy": xy, "p": g.get("p", p), "q": g.get("q", q)}
    if "p" in g:
        return {"p": g["p"], "q": g.get("q")}
    return {}


def kpa(x):
    return None if x is None else x / 1e3


def main():
    runs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
    machine = open(sys.argv[2]).read().strip()
    out = []
    w = out.append
    w("# grainmat vs YADE: DEM throughput on one thread, same periodic RVE")
    w("")
    w(machine)
    w("")
    w("| discs | timed steps | grainmat steps/s | YADE steps/s | **ratio** | grainmat particle-steps/s | YADE particle-steps/s | contacts grainmat / YADE | p grainmat / YADE (kPa) | q grainmat / YADE (kPa) |")
    w("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        g, y = r["grainmat"], r["yade"]
        gs, ys = gm_stress(g), y["stress"]
        ratio = g["steps_per_s"] / y["steps_per_s"]
        w(
            f"| {r['n']} | {fmt(y['steps'])} | {fmt(g['steps_per_s'])} | {fmt(y['steps_per_s'])} | "
            f"**{ratio:.1f}×** | {fmt(g['particle_steps_per_s'])} | {fmt(y['particle_steps_per_s'])} | "
            f"{fmt(g.get('contacts'))} / {fmt(y['contacts'])} | "
            f"{fmt(kpa(gs.get('p')))} / {fmt(kpa(ys['p']))} | {fmt(kpa(gs.get('q')))} / {fmt(kpa(ys['q']))} |"
        )
    w("")
    w("Run details (same packing, dt and strain per step in both codes):")
    w("")
    w("| discs | dt (s) | axial strain/step | grainmat wall (s) | YADE wall (s) | YADE warm-up steps | YADE collider runs | YADE threads | p after 1st YADE step (kPa) |")
    w("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        g, y = r["grainmat"], r["yade"]
        w(
            f"| {r['n']} | {fmt(y['dt'])} | {fmt(y['strain_per_step'])} | {fmt(g.get('wall_s'))} | "
            f"{fmt(y['wall_s'])} | {y['warmup_steps']} | {y['collider_runs']} | {y['yade_threads']} | "
            f"{fmt(kpa(y['stress_first_step']['p']))} |"
        )
    w("")
    print("\n".join(out))


if __name__ == "__main__":
    main()
