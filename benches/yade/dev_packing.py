#!/usr/bin/env python3
"""Development-only packing generator for the YADE benchmark script.

Writes a CSV in grainmat's packing.csv format (header line
`# cell_x=<Lx> cell_y=<Ly> thickness=<t> density=<rho>`, then `x,y,r`, then one disc
per line, metres) so that benches/yade/yade_rve.py can be developed before the
`grainmat pack` command exists.  Final benchmark numbers never use this file:
compare.sh always takes grainmat's own packings.

Method: random sequential addition of discs (radii uniform in [rmin, rmax]) into a
periodic square cell at a loose packing fraction, then all positions and the cell
are scaled down by `--squeeze` so that neighbouring discs overlap slightly and the
assembly carries some stress.  Not an equilibrium state; good enough to exercise
the code paths (contacts, friction, periodic images, stress).

Usage: dev_packing.py N SEED OUT.csv [--fraction 0.5] [--squeeze 0.97] [--thickness 0.002]
"""
import argparse
import math
import random


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("n", type=int)
    ap.add_argument("seed", type=int)
    ap.add_argument("out")
    ap.add_argument("--fraction", type=float, default=0.5)
    ap.add_argument("--squeeze", type=float, default=0.97)
    ap.add_argument("--thickness", type=float, default=0.002)
    ap.add_argument("--density", type=float, default=2650.0)
    ap.add_argument("--rmin", type=float, default=0.001)
    ap.add_argument("--rmax", type=float, default=0.003)
    a = ap.parse_args()

    rng = random.Random(a.seed)
    radii = sorted((rng.uniform(a.rmin, a.rmax) for _ in range(a.n)), reverse=True)
    area = sum(math.pi * r * r for r in radii)
    L = math.sqrt(area / a.fraction)
    cell = 2.0 * a.rmax
    nc = max(1, int(L / cell))
    h = L / nc
    grid = {}
    placed = []
    for r in radii:
        for _attempt in range(100000):
            x, y = rng.uniform(0, L), rng.uniform(0, L)
            ix, iy = int(x / h) % nc, int(y / h) % nc
            ok = True
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for j in grid.get(((ix + dx) % nc, (iy + dy) % nc), ()):
                        xj, yj, rj = placed[j]
                        ddx = (x - xj + L / 2) % L - L / 2
                        ddy = (y - yj + L / 2) % L - L / 2
                        if ddx * ddx + ddy * ddy < (r + rj) ** 2:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                grid.setdefault((ix, iy), []).append(len(placed))
                placed.append((x, y, r))
                break
        else:
            raise SystemExit("could not place all discs; lower --fraction")
    s = a.squeeze
    with open(a.out, "w") as f:
        f.write(f"# cell_x={L*s!r} cell_y={L*s!r} thickness={a.thickness!r} density={a.density!r}\n")
        f.write("x,y,r\n")
        for x, y, r in placed:
            f.write(f"{x*s!r},{y*s!r},{r!r}\n")


if __name__ == "__main__":
    main()
