#!/usr/bin/env python3
"""Pool the interleaved rounds of several compare.sh runs.

Usage: pool.py [--quiet-probe X] RESULTS.md|REV:PATH ...

Each argument is a results file written by compare.sh (table.py), or `REV:PATH` for the version
of one in git history (e.g. `5ffced4:benches/yade/results/amd-epyc-avx2.md`): compare.sh keeps
only the latest run in the file, git keeps the others. From the per-run table of each file
("Every timed run in the order it ran") every YADE run's ratio is taken against the mean of the
two grainmat runs beside it (table.py's `round_ratio`). Prints, per disc count, each file's rounds and then the median, mean and range over all
of them, and the rounds whose three runs all had the machine probe at or above X adds per cycle
(default 3.4: a core to itself reads 3.5-4 on the AMD EPYC machines, 4.3-4.5 on the Xeon).
Standard library only.
"""
import os
import statistics
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from table import round_ratio  # noqa: E402  (the round's definition lives in table.py)


def number(text):
    """A table number with thin-space or space thousands separators."""
    return float(text.replace("\u202f", "").replace(" ", ""))


def timed_runs(text):
    """(discs, code, steps/s, probe) of each row of the per-run table."""
    rows = []
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 8 or cells[2] not in ("grainmat", "YADE") or not cells[1].isdigit():
            continue
        probe = None if cells[6] in ("–", "-") else float(cells[6])
        rows.append((int(cells[0]), cells[2], number(cells[3]), probe))
    return rows


def rounds(rows):
    """(ratio, lowest probe of the three runs) of every YADE run."""
    out = []
    for k in range(1, len(rows) - 1):
        g0, y, g1 = rows[k - 1], rows[k], rows[k + 1]
        if y[1] != "YADE" or g0[1] != "grainmat" or g1[1] != "grainmat" or not g0[0] == y[0] == g1[0]:
            continue
        probes = [r[3] for r in (g0, y, g1)]
        low = None if None in probes else min(probes)
        y_run, g0_run, g1_run = ({"steps_per_s": r[2]} for r in (y, g0, g1))
        out.append((round_ratio(y_run, g0_run, g1_run), low))
    return out


def read(spec):
    if ":" in spec and not spec.startswith("/"):
        return subprocess.run(["git", "show", spec], capture_output=True, text=True, check=True).stdout
    with open(spec) as f:
        return f.read()


def main():
    args = sys.argv[1:]
    quiet = 3.4
    if args[:1] == ["--quiet-probe"]:
        quiet, args = float(args[1]), args[2:]
    if not args:
        sys.exit(__doc__)
    pooled = {}
    for spec in args:
        by_size = {}
        for row in timed_runs(read(spec)):
            by_size.setdefault(row[0], []).append(row)
        for n, rows in sorted(by_size.items()):
            rs = rounds(rows)
            pooled.setdefault(n, []).extend(rs)
            shown = ", ".join(f"{w:.1f}x (probe {'?' if p is None else f'{p:.2f}'})" for w, p in rs)
            print(f"{n} discs, {spec}: {shown}")
    for n, rs in sorted(pooled.items()):
        wall = [w for w, _ in rs]
        calm = [w for w, p in rs if p is not None and p >= quiet]
        print(
            f"{n} discs, {len(rs)} rounds: grainmat / YADE median {statistics.median(wall):.1f}x, "
            f"mean {statistics.mean(wall):.1f}x, range {min(wall):.1f}-{max(wall):.1f}x"
        )
        listed = ", ".join(f"{w:.1f}x" for w in calm) or "none"
        print(f"{n} discs, rounds with every probe >= {quiet}: {listed}")


if __name__ == "__main__":
    main()
