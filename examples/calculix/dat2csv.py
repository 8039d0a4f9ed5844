#!/usr/bin/env python3
"""Convert CalculiX's results of the biaxial deck into the Rust host's curve.csv columns.

    python3 examples/calculix/dat2csv.py OUTDIR

Reads OUTDIR/problem.json (written by deck.py), biaxial.dat (*NODE PRINT totals of RF on TOP
and BOTTOM, U on NALL, *EL PRINT S, E), biaxial.sta (iterations and attempts per increment) and
biaxial.cvg (residual per iteration). Writes OUTDIR/curve.csv with the header of
examples/biaxial/src/output.rs (row 0: the confinement step at zero displacement, the initial
state; then one row per converged increment of the loading step), the columns that do not apply to ccx (DEM steps, wall times, windowed CoV,
ellipticity) as NaN, and OUTDIR/displacements.csv (increment, node, ux, uy; ccx's 7 digits).

Definitions as the Rust host's (docs/biaxial-host.md): platen_force = -RF_y(TOP) (compression
positive, N per m), sigma_a = platen_force / W, q = (sigma_a - p0)/2, p = (sigma_a + p0)/2;
axial_strain = -u_y(top) / H; Gauss-point means over all ccx integration points (8 per element
of the expanded C3D8, equal weights on the uniform mesh); volumetric_strain = mean of
-(exx + eyy); cov_deq = std/mean of the increment's eps_q = sqrt((exx - eyy)^2 + (2 exy)^2) over
the integration points (ccx prints tensor shear exy); residual = ccx's last residual force
(largest residual / average force, ccx's own measure, not the Rust host's norm).
"""
import json
import math
import pathlib
import re
import sys

HEADER = ("increment,axial_strain,deviatoric_stress_Pa,mean_stress_Pa,volumetric_strain,"
          "platen_force_N_per_m,bottom_force_N_per_m,mean_gp_axial_stress_Pa,"
          "mean_gp_lateral_stress_Pa,iterations,cutbacks,dem_steps,residual,cov_deq,"
          "cov_deq_window,wall_s,material_s,ellipticity_lost_fraction,ellipticity_median_ratio,"
          "ellipticity_band_inclination_deg,residual_history")
BLOCK = re.compile(r"^\s*(.*?)\s+for set (\S+) and time\s+(\S+)\s*$")


def parse_dat(path):
    """[{(kind, set): [rows of floats]}] per printed increment, in file order (a new increment
    starts with the TOP totals, the first request of deck.py)."""
    res = []
    cur = None
    for line in pathlib.Path(path).read_text().splitlines():
        m = BLOCK.match(line)
        if m:
            title, nset = m.group(1), m.group(2)
            kind = title.split()[0] if not title.startswith("total force") else "total"
            if (kind, nset) == ("total", "TOP"):
                res.append({})
            cur = res[-1].setdefault((kind, nset), [])
            continue
        s = line.split()
        if cur is not None and s:
            try:
                cur.append([float(v) for v in s])
            except ValueError:
                cur = None
    return res


def parse_sta(path):
    """[(step, inc, attempt, iterations)] of the converged increments."""
    rows = []
    for line in pathlib.Path(path).read_text().splitlines():
        s = line.split()
        # an attempt marked U (e.g. "1U") did not converge: ccx cut the increment back
        if len(s) >= 7 and s[0].isdigit() and s[2].isdigit():
            rows.append((int(s[0]), int(s[1]), int(s[2]), int(s[3])))
    return rows


def parse_cvg(path):
    """{(step, inc, attempt): [residual force (fraction) per iteration]}."""
    out = {}
    for line in pathlib.Path(path).read_text().splitlines():
        s = line.split()
        if len(s) >= 9 and s[0].isdigit():
            out.setdefault((int(s[0]), int(s[1]), int(s[2])), []).append(float(s[5]) / 100.0)
    return out


def fmt(v):
    if isinstance(v, float) and math.isnan(v):
        return "NaN"
    return repr(float(v)) if isinstance(v, float) else str(v)


def main(out):
    d = pathlib.Path(out)
    prob = json.loads((d / "problem.json").read_text())
    nx, ny, w, h, p0 = prob["nx"], prob["ny"], prob["width"], prob["height"], prob["confining_pressure"]
    top_node = ny * (nx + 1) + 1
    dat = parse_dat(d / "biaxial.dat")
    sta = parse_sta(d / "biaxial.sta")
    cvg = parse_cvg(d / "biaxial.cvg")
    if len(sta) != len(dat):
        sys.exit(f"dat2csv: {len(dat)} printed increments but {len(sta)} converged in biaxial.sta")
    rows, disp = [], []
    prev_strain = None
    # step 1 (confinement, zero displacement) is row 0, the increments of step 2 rows 1, 2, ...
    for k, (b, (step, inc, att, its)) in enumerate(zip(dat, sta)):
        ftop = -b[("total", "TOP")][0][1]
        fbot = b[("total", "BOTTOM")][0][1]
        u = {int(r[0]): (r[1], r[2]) for r in b[("displacements", "NALL")]}
        for n in sorted(u):
            disp.append((k, n, u[n][0], u[n][1]))
        stress = b[("stresses", "EALL")]
        strain = {(int(r[0]), int(r[1])): r[2:8] for r in b[("strains", "EALL")]}
        sa = ftop / w
        n = len(stress)
        mean_ax = sum(-r[3] for r in stress) / n
        mean_lat = sum(-r[2] for r in stress) / n
        ev = sum(-(e[0] + e[1]) for e in strain.values()) / len(strain)
        cov = float("nan")
        if prev_strain is not None:
            deq = []
            for key, e in strain.items():
                e0 = prev_strain[key]
                dxx, dyy, dxy = e[0] - e0[0], e[1] - e0[1], e[3] - e0[3]
                deq.append(math.sqrt((dxx - dyy) ** 2 + (2 * dxy) ** 2))
            m = sum(deq) / len(deq)
            if m > 0:
                cov = math.sqrt(sum((x - m) ** 2 for x in deq) / len(deq)) / m
        prev_strain = strain
        hist = cvg.get((step, inc, att), [])
        rows.append([k, -u[top_node][1] / h, 0.5 * (sa - p0), 0.5 * (sa + p0), ev, ftop, fbot,
                     mean_ax, mean_lat, its, att - 1, float("nan"),
                     hist[-1] if hist else float("nan"), cov, float("nan"), float("nan"),
                     float("nan"), float("nan"), float("nan"), float("nan"),
                     ";".join(f"{r:.3e}" for r in hist)])
    with open(d / "curve.csv", "w") as f:
        f.write(HEADER + "\n")
        for r in rows:
            f.write(",".join(fmt(v) for v in r) + "\n")
    with open(d / "displacements.csv", "w") as f:
        f.write("increment,node,ux,uy\n")
        for k, n, ux, uy in disp:
            f.write(f"{k},{n},{ux!r},{uy!r}\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
