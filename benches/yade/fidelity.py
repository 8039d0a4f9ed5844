"""Tabulate and plot the grainmat-vs-YADE large-strain biaxial runs of benches/yade/fidelity.sh.

    python3 benches/yade/fidelity.py [--machine FILE] [--results FILE.md] [--plot FILE.png] \
        CODE,SHEAR,N,SEED,CSV ...

Each CSV has (at least) the columns of grainmat's rve.csv that YADE's yade_biaxial.py writes:
step, eps_xx, eps_yy, gamma_xy, sigma_xx, sigma_yy, sigma_xy, p, q, eps_v, coordination,
coordination_nonrattler. Every measure is computed here from those columns, with one definition
for both codes:

- axial strain a = -eps_yy (engineering: eps = F - I of the cell, F = H H_start^-1);
- eps_v = 1 - det F (area change, compression positive), det F = (1+exx)(1+eyy) - (gxy/2)^2
  (exact for a cell kept without shear; grainmat's free-shear cell has a symmetric F to within
  round-off); eps_v_small = -(exx + eyy), the small-strain sum that grainmat's rve.csv gave
  before it switched to the area change;
- peak q/p: q/p averaged over +-0.5 % axial strain around each record (grainmat's summary), its
  largest value and the axial strain there;
- largest contraction: largest eps_v; eps_v at 2 %, 5 % and 10 % (linear interpolation in a);
  dilation 2-10 %: eps_v(2 %) - eps_v(10 %);
- residual q/p: mean q/p over 8-10 % axial strain; coordination (all discs, non-rattlers) at the
  end; lateral-stress servo error: mean |sigma_xx + p0| / p0.
Only the standard library is needed for the table; the plot needs matplotlib.
"""

import argparse
import csv
import math
import statistics
import sys


def load(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    out = []
    for r in rows:
        exx, eyy, gxy = float(r["eps_xx"]), float(r["eps_yy"]), float(r["gamma_xy"])
        det = (1.0 + exx) * (1.0 + eyy) - 0.25 * gxy * gxy
        p = float(r["p"])
        out.append({
            "a": -eyy,
            "exx": exx,
            "gxy": gxy,
            "sxx": float(r["sigma_xx"]),
            "sxy": float(r["sigma_xy"]),
            "p": p,
            "qp": float(r["q"]) / p if p > 0 else 0.0,
            "ev": 1.0 - det,
            "ev_small": -(exx + eyy),
            "z": float(r["coordination"]),
            "z_nr": float(r["coordination_nonrattler"]),
        })
    return out


def interp(rows, key, a):
    for r0, r1 in zip(rows, rows[1:]):
        if r0["a"] <= a <= r1["a"]:
            if r1["a"] == r0["a"]:
                return r1[key]
            w = (a - r0["a"]) / (r1["a"] - r0["a"])
            return (1 - w) * r0[key] + w * r1[key]
    return rows[-1][key] if a >= rows[-1]["a"] else rows[0][key]


def metrics(rows, p0):
    a = [r["a"] for r in rows]
    qp = [r["qp"] for r in rows]
    peak, at_peak = 0.0, 0.0
    for k in range(len(rows)):
        win = [qp[m] for m in range(len(rows)) if abs(a[m] - a[k]) <= 0.005]
        avg = sum(win) / len(win)
        if avg > peak:
            peak, at_peak = avg, a[k]
    total = a[-1]
    tail = [r["qp"] for r in rows if r["a"] >= 0.8 * total - 1e-12]
    m = {
        "peak": peak,
        "a_peak": at_peak,
        "max_contraction": max(r["ev"] for r in rows),
        "ev2": interp(rows, "ev", 0.02),
        "ev5": interp(rows, "ev", 0.05),
        "ev10": interp(rows, "ev", 0.10),
        "ev_small10": interp(rows, "ev_small", 0.10),
        "residual": sum(tail) / len(tail),
        "z": rows[-1]["z"],
        "z_nr": rows[-1]["z_nr"],
        "servo": sum(abs(r["sxx"] + p0) / p0 for r in rows[1:]) / max(1, len(rows) - 1),
        "max_gxy": max(abs(r["gxy"]) for r in rows),
        "max_sxy_p": max(abs(r["sxy"]) / r["p"] for r in rows if r["p"] > 0),
    }
    m["dil"] = m["ev2"] - m["ev10"]
    m["dil_small"] = interp(rows, "ev_small", 0.02) - m["ev_small10"]
    return m


COLS = [
    ("peak", "peak q/p", "{:.3f}"),
    ("a_peak", "at a (%)", "pct1"),
    ("max_contraction", "largest contraction εv (%)", "pct2"),
    ("ev5", "εv at 5 % (%)", "pct2"),
    ("ev10", "εv at 10 % (%)", "pct2"),
    ("dil", "dilation 2–10 % (%)", "pct2"),
    ("residual", "mean q/p 8–10 %", "{:.3f}"),
    ("z", "Z at end", "{:.2f}"),
    ("z_nr", "Z non-rattlers", "{:.2f}"),
    ("max_gxy", "max abs γxy", "{:.1e}"),
    ("max_sxy_p", "max abs σxy/p", "{:.3f}"),
]


def fmt(v, f):
    if f == "pct1":
        return f"{100 * v:.1f}"
    if f == "pct2":
        return f"{100 * v:.2f}"
    return f.format(v)


def label(code, shear):
    name = "grainmat" if code == "grainmat" else "YADE"
    base, _, extra = shear.partition("-")
    extra = f", {extra.replace('rate', 'strain rate ×')}" if extra else ""
    return f"{name} ({base} shear{extra})"


def paired(out, runs, n, seeds, va, vb):
    """Per-seed differences va - vb on the same packings."""
    pairs = []
    for s in seeds:
        g = [r for r in runs if r["n"] == n and r["seed"] == s and (r["code"], r["shear"]) == va]
        y = [r for r in runs if r["n"] == n and r["seed"] == s and (r["code"], r["shear"]) == vb]
        if g and y:
            pairs.append((g[0]["m"], y[0]["m"]))
    if len(pairs) < 2:
        return
    out.append(f"#### {n} discs: {label(*va)} − {label(*vb)}, paired by packing ({len(pairs)} seeds)")
    out.append("")
    out.append(f"| measure | mean difference | std of the differences | {label(*vb)}: std over seeds | "
               "ratio of means |")
    out.append("|---|---:|---:|---:|---:|")
    for k, name, f in COLS[:8]:
        d = [g[k] - y[k] for g, y in pairs]
        ys = [y[k] for _, y in pairs]
        gs = [g[k] for g, _ in pairs]
        ratio = statistics.mean(gs) / statistics.mean(ys) if statistics.mean(ys) != 0 else float("nan")
        out.append(f"| {name} | {fmt(statistics.mean(d), f)} | {fmt(statistics.stdev(d), f)} | "
                   f"{fmt(statistics.stdev(ys), f)} | {ratio:.3f} |")
    d_new = [g["dil"] / y["dil"] for g, y in pairs]
    out.append(f"| dilation 2–10 %: ratio per seed | | | | {' / '.join(f'{x:.2f}' for x in d_new)} |")
    if va == ("grainmat", "fixed") and vb[0] == "yade":
        # what a comparison of grainmat's former eps_v column with YADE's volume change shows
        d_old = [g["dil_small"] / y["dil"] for g, y in pairs]
        out.append("| dilation 2–10 % with grainmat's former εv = −(εxx+εyy) against YADE's area change: "
                   f"ratio per seed | | | | {' / '.join(f'{x:.2f}' for x in d_old)} |")
    out.append("")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--machine", default=None, help="markdown lines on how the runs were made")
    ap.add_argument("--results", default=None, help="write the markdown here (else stdout)")
    ap.add_argument("--plot", default=None, help="PNG of q/p and eps_v against axial strain")
    ap.add_argument("--p0", type=float, default=300e3)
    ap.add_argument("runs", nargs="+", help="CODE,SHEAR,N,SEED,CSV")
    a = ap.parse_args()
    runs = []
    for spec in a.runs:
        code, shear, n, seed, path = spec.split(",", 4)
        rows = load(path)
        runs.append({"code": code, "shear": shear, "n": int(n), "seed": int(seed),
                     "rows": rows, "m": metrics(rows, a.p0)})
    variants = []
    for r in runs:
        v = (r["code"], r["shear"])
        if v not in variants:
            variants.append(v)
    # grainmat fixed, YADE fixed, grainmat free, YADE free
    order = {("grainmat", "fixed"): 0, ("yade", "fixed"): 1, ("grainmat", "free"): 2, ("yade", "free"): 3}
    variants.sort(key=lambda v: order.get(v, 9))
    sizes = sorted({r["n"] for r in runs})
    out = []
    if a.machine:
        out.append(open(a.machine).read().rstrip())
        out.append("")
    out.append("Axial strain a = −εyy (engineering), εv = 1 − det F (area change, compression "
               "positive; negative = dilation), q/p peak smoothed over ±0.5 % of a, Z = 2·contacts/discs.")
    out.append("")
    for n in sizes:
        out.append(f"#### {n} discs: per seed")
        out.append("")
        out.append("| seed | code (cell shear) | " + " | ".join(c[1] for c in COLS) + " | servo error σxx |")
        out.append("|---:|---|" + "---:|" * (len(COLS) + 1))
        seeds = sorted({r["seed"] for r in runs if r["n"] == n})
        for s in seeds:
            for v in variants:
                rr = [r for r in runs if r["n"] == n and r["seed"] == s and (r["code"], r["shear"]) == v]
                if not rr:
                    continue
                m = rr[0]["m"]
                out.append(f"| {s} | {label(*v)} | " + " | ".join(fmt(m[k], f) for k, _, f in COLS)
                           + f" | {100 * m['servo']:.2f} % |")
        out.append("")
        out.append(f"#### {n} discs: mean ± standard deviation over the seeds")
        out.append("")
        out.append("| code (cell shear) | seeds | " + " | ".join(c[1] for c in COLS[:9]) + " |")
        out.append("|---|---:|" + "---:|" * 9)
        for v in variants:
            rr = [r for r in runs if r["n"] == n and (r["code"], r["shear"]) == v]
            if not rr:
                continue
            cells = []
            for k, _, f in COLS[:9]:
                xs = [r["m"][k] for r in rr]
                mu = statistics.mean(xs)
                sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
                cells.append(f"{fmt(mu, f)} ± {fmt(sd, f)}")
            out.append(f"| {label(*v)} | {len(rr)} | " + " | ".join(cells) + " |")
        out.append("")
        seeds = sorted({r["seed"] for r in runs if r["n"] == n})
        for va, vb in [(("grainmat", "fixed"), ("yade", "fixed")),
                       (("grainmat", "fixed"), ("grainmat", "fixed-rate1.001")),
                       (("grainmat", "fixed"), ("grainmat", "free"))]:
            paired(out, runs, n, seeds, va, vb)
    text = "\n".join(out) + "\n"
    if a.results:
        with open(a.results, "w") as f:
            f.write(text)
    sys.stdout.write(text)
    if a.plot:
        plot(runs, variants, sizes, a.plot)


def plot(runs, variants, sizes, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        sys.stderr.write("fidelity.py: matplotlib missing, no plot (apt-get install python3-matplotlib)\n")
        return
    colours = {("grainmat", "fixed"): "tab:red", ("yade", "fixed"): "tab:blue",
               ("grainmat", "free"): "tab:orange", ("yade", "free"): "tab:cyan"}
    grid = [0.001 * k for k in range(0, 101)]  # axial strain 0-10 %
    fig, axes = plt.subplots(2, len(sizes), figsize=(6.0 * len(sizes), 8.0), squeeze=False, sharex=True)

    def band(ax, rr, key, scale, colour, ls, text, lw=1.6):
        curves = [[scale * interp(r["rows"], key, x) for x in grid] for r in rr]
        mean = [statistics.mean(c[k] for c in curves) for k in range(len(grid))]
        x = [100 * g for g in grid]
        if len(curves) > 1:
            sd = [statistics.stdev(c[k] for c in curves) for k in range(len(grid))]
            ax.fill_between(x, [m - d for m, d in zip(mean, sd)], [m + d for m, d in zip(mean, sd)],
                            color=colour, alpha=0.12, lw=0)
        for c in curves:
            ax.plot(x, c, color=colour, lw=0.5, alpha=0.35, ls=ls)
        ax.plot(x, mean, color=colour, lw=lw, ls=ls, label=text)

    for c, n in enumerate(sizes):
        for v in variants:
            rr = [r for r in runs if r["n"] == n and (r["code"], r["shear"]) == v]
            if not rr or "-" in v[1]:
                continue  # the strain-rate variants are in the tables only
            ls = "-" if v[1] == "fixed" else "--"
            text = f"{label(*v)}: mean of {len(rr)} seeds ± 1 sd"
            band(axes[0][c], rr, "qp", 1.0, colours.get(v, "k"), ls, text)
            band(axes[1][c], rr, "ev", 100.0, colours.get(v, "k"), ls, text)
        old = [r for r in runs if r["n"] == n and (r["code"], r["shear"]) == ("grainmat", "fixed")]
        if old:
            curves = [[100 * interp(r["rows"], "ev_small", x) for x in grid] for r in old]
            mean = [statistics.mean(cv[k] for cv in curves) for k in range(len(grid))]
            axes[1][c].plot([100 * g for g in grid], mean, color="tab:red", lw=1.2, ls=":",
                            label="grainmat (fixed shear), former εv = −(εxx + εyy): mean")
        axes[0][c].set_title(f"{n} discs, dense, drained biaxial at 300 kPa")
        axes[0][c].set_ylabel("q/p")
        axes[1][c].set_ylabel("volumetric strain εv = 1 − det F (%), compression +")
        axes[1][c].set_xlabel("axial strain (%)")
        for ax in (axes[0][c], axes[1][c]):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="lower left" if ax is axes[1][c] else "lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    sys.stderr.write(f"fidelity.py: plot written to {path}\n")


main()
