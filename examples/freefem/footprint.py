#!/usr/bin/env python3
"""The residual footprint of ONE material point, per discretization.

A DEM RVE's stress can jump between two Newton/Broyden iterates (a slip event in its packing).
The relative residual |r_free| / |[f_ext, R]| that such a jump alone produces is the point's
weight times its B-matrix times the jump, over the reference norm: this script evaluates it on
the grid of a preset (default: the `fast` preset's 6 x 10 cells of 0.1 m x 0.2 m, p0 = 300 kPa)
for the Rust host's Q1 element with 2 x 2 Gauss points and the FreeFEM host's elements
(P1 with one point per triangle, 2 triangles per cell or 4 on the criss-cross mesh `p1x`, P2
with the 3 edge-midpoint points of qf2pT or the 7 points of qf5pT), with the
reference norm of a homogeneous state sigma_xx = -p0, sigma_yy = -(p0 + 2 q).

usage: footprint.py [JUMP_Pa [Q_Pa]]     (defaults 40e3 and 250e3)
       footprint.py --rho NX NY WIDTH HEIGHT [smooth|rough]
Standard library only; docs/host-freefem.md quotes its output.

`--rho` prints, as JSON, the footprint ratio rho of the acceptance rule common to all hosts
(docs/hosts.md) for every element of the FreeFEM host and the Q1 one (rho = 1), computed here in
closed form on the given grid: for each unit Voigt stress e_k (sigma_xx, sigma_yy, sigma_xy) at
one point g alone, phi_gk = |(w_g B_g^T e_k)_free| (the free dofs), relative to |F(-I)| (the
nodal forces of the homogeneous state sigma = -1 Pa, all dofs); rho = max_k (max_g phi_gk /
|F(-I)|) / (the same for the Q1 Gauss points), unrounded. It is the independent check of the
values biaxial.edp computes from FreeFEM's own assembly (tests/host_freefem.rs compares them).
`q1_reference` is also what examples/freefem/preset2idp.py writes into problem.idp.
"""
import json
import math
import sys

W, H, NX, NY, P0 = 0.1, 0.2, 6, 10, 3.0e5


def nodal_norm(grads, w, ds):
    """|w B^T ds| over the nodes with shape-function gradients `grads`."""
    f2 = 0.0
    for gx, gy in grads:
        fx = w * (gx * ds[0] + gy * ds[2])
        fy = w * (gy * ds[1] + gx * ds[2])
        f2 += fx * fx + fy * fy
    return math.sqrt(f2)


def p1_grads(tri):
    """Gradients of the three barycentric coordinates of a triangle, and its area."""
    (x0, y0), (x1, y1), (x2, y2) = tri
    det = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    out = [((y1 - y2) / det, (x2 - x1) / det), ((y2 - y0) / det, (x0 - x2) / det),
           ((y0 - y1) / det, (x1 - x0) / det)]
    return out, det / 2


def reference(side, top, syy):
    """|[f_ext, R]| of a homogeneous state: traction loads on both sides, reactions on top and
    bottom, from the consistent nodal weights of one edge row."""
    a = 2 * sum((P0 * w) ** 2 for w in side)
    b = 2 * sum((syy * w) ** 2 for w in top)
    return math.sqrt(a + b)


def q1_reference(nx, ny, width, height, rough):
    """The Q1 side of the rule: per unit Voigt stress (xx, yy, xy), the largest free-dof norm
    of w_g B_g^T e over the 2 x 2 Gauss points of the grid, over |F(-I)| (all dofs); the
    constraints are the hosts' (top and bottom y; smooth: the bottom-centre node's x, the
    bottom-left one for odd nx; rough: x of the top and bottom rows)."""
    hx, hy = width / nx, height / ny
    g = 1 / math.sqrt(3)
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    gauss = [(-g, -g), (g, -g), (g, g), (-g, g)]
    w = hx * hy / 4
    pin = nx // 2 if nx % 2 == 0 else 0

    def fixed(i, j, comp):
        if comp == 1:
            return j in (0, ny)
        return (rough and j in (0, ny)) or (not rough and j == 0 and i == pin)

    phi = [0.0, 0.0, 0.0]
    f0 = [0.0] * (2 * (nx + 1) * (ny + 1))
    for j in range(ny):
        for i in range(nx):
            nodes = [(i + (a + 1) // 2, j + (b + 1) // 2) for a, b in corners]
            for xi, eta in gauss:
                grads = [(a * (1 + eta * b) / (2 * hx), b * (1 + xi * a) / (2 * hy)) for a, b in corners]
                for k, e in enumerate([(1, 0, 0), (0, 1, 0), (0, 0, 1)]):
                    s2 = 0.0
                    for (ni, nj), (gx, gy) in zip(nodes, grads):
                        fx, fy = w * (gx * e[0] + gy * e[2]), w * (gy * e[1] + gx * e[2])
                        s2 += (0 if fixed(ni, nj, 0) else fx * fx) + (0 if fixed(ni, nj, 1) else fy * fy)
                    phi[k] = max(phi[k], math.sqrt(s2))
                for (ni, nj), (gx, gy) in zip(nodes, grads):
                    d = 2 * (nj * (nx + 1) + ni)
                    f0[d] += -w * gx
                    f0[d + 1] += -w * gy
    ref = math.sqrt(sum(v * v for v in f0))
    return [p / ref for p in phi]


def rho_table(nx, ny, width, height, rough):
    """rho per element (interior points: all their dofs free, which holds for ny >= 3)."""
    hx, hy = width / nx, height / ny
    q1 = q1_reference(nx, ny, width, height, rough)
    # |F(-I)|: the consistent loads of a unit pressure on all four edges
    lin_side = [hy / 2] + [hy] * (ny - 1) + [hy / 2]
    lin_top = [hx / 2] + [hx] * (nx - 1) + [hx / 2]
    p2_side = [hy / 6] + [2 * hy / 3, hy / 3] * ny
    p2_side[-1] = hy / 6
    p2_top = [hx / 6] + [2 * hx / 3, hx / 3] * nx
    p2_top[-1] = hx / 6

    def ref(side, top):
        return math.sqrt(2 * sum(v * v for v in side) + 2 * sum(v * v for v in top))

    ref_lin, ref_p2 = ref(lin_side, lin_top), ref(p2_side, p2_top)
    pts = element_points(hx, hy)
    out = {"q1": 1.0}
    for name, plist in pts.items():
        r = ref_p2 if name.startswith("p2") else ref_lin
        out[name] = max(max(nodal_norm(gr, w, ds) for gr, w in plist) / r / q1[k]
                        for k, ds in enumerate([(1, 0, 0), (0, 1, 0), (0, 0, 1)]))
    return out


def element_points(hx, hy):
    """(shape-function gradients, weight) of every point of one cell, per FreeFEM element."""
    area = hx * hy / 2
    lam_grad = [(-1 / hx, -1 / hy), (1 / hx, 0.0), (0.0, 1 / hy)]

    def p2_grads(lam):
        out = [tuple((4 * lam[i] - 1) * c for c in lam_grad[i]) for i in range(3)]
        for i, j in [(0, 1), (1, 2), (2, 0)]:
            out.append(tuple(4 * (lam[j] * lam_grad[i][k] + lam[i] * lam_grad[j][k]) for k in range(2)))
        return out

    mids = [(0.5, 0.5, 0.0), (0.0, 0.5, 0.5), (0.5, 0.0, 0.5)]
    a, b, wa = 0.059715871789770, 0.470142064105115, 0.132394152788506
    c, d, wc = 0.797426985353087, 0.101286507323456, 0.125939180544827
    qf5 = [((1 / 3, 1 / 3, 1 / 3), 0.225)]
    qf5 += [(p, wa) for p in [(a, b, b), (b, a, b), (b, b, a)]]
    qf5 += [(p, wc) for p in [(c, d, d), (d, c, d), (d, d, c)]]
    a_, b_, c_, d_, m_ = (0, 0), (hx, 0), (hx, hy), (0, hy), (hx / 2, hy / 2)
    cross = [p1_grads(t) for t in [(a_, b_, m_), (b_, c_, m_), (c_, d_, m_), (d_, a_, m_)]]
    return {
        "p1": [(lam_grad, area)],
        "p1x": cross,
        "p2": [(p2_grads(m), area / 3) for m in mids],
        "p2-7": [(p2_grads(m), area * w) for m, w in qf5],
    }


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--rho":
        nx, ny = int(sys.argv[2]), int(sys.argv[3])
        width, height = float(sys.argv[4]), float(sys.argv[5])
        rough = len(sys.argv) > 6 and sys.argv[6] == "rough"
        print(json.dumps(rho_table(nx, ny, width, height, rough)))
        return
    jump = float(sys.argv[1]) if len(sys.argv) > 1 else 40e3
    q = float(sys.argv[2]) if len(sys.argv) > 2 else 250e3
    hx, hy = W / NX, H / NY
    syy = -(P0 + 2 * q)
    lin_side = [hy / 2] + [hy] * (NY - 1) + [hy / 2]
    lin_top = [hx / 2] + [hx] * (NX - 1) + [hx / 2]
    p2_side = [hy / 6] + [2 * hy / 3, hy / 3] * NY
    p2_side[-1] = hy / 6
    p2_top = [hx / 6] + [2 * hx / 3, hx / 3] * NX
    p2_top[-1] = hx / 6
    ref_lin = reference(lin_side, lin_top, syy)
    ref_p2 = reference(p2_side, p2_top, syy)

    g = 1 / math.sqrt(3)
    q1 = [
        (a * (1 + b * -g) / 4 * 2 / hx, b * (1 + a * -g) / 4 * 2 / hy)
        for a, b in [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    ]
    points = element_points(hx, hy)  # (gradients, weight) of each point, per element
    print(f"one point's stress jump of {jump / 1e3:.0f} kPa at q = {q / 1e3:.0f} kPa "
          f"(reference norm: {ref_lin:.4g} N/m linear edges, {ref_p2:.4g} N/m P2)")
    print("| jump | Q1, 2x2 Gauss point | P1, 1 point per triangle | P1 criss-cross (p1x), point (largest) "
          "| P2, qf2pT point (largest) | P2, qf5pT point (largest) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, ds in [("sigma_xx", (jump, 0, 0)), ("sigma_yy", (0, jump, 0)), ("sigma_xy", (0, 0, jump))]:
        rq = nodal_norm(q1, hx * hy / 4, ds) / ref_lin
        def worst(element, ref):
            return max(nodal_norm(gr, w, ds) for gr, w in points[element]) / ref

        rp1, rpx = worst("p1", ref_lin), worst("p1x", ref_lin)
        rp2, rp7 = worst("p2", ref_p2), worst("p2-7", ref_p2)
        print(f"| {name} | {rq:.2e} | {rp1:.2e} ({rp1 / rq:.2f}x) | {rpx:.2e} ({rpx / rq:.2f}x) "
              f"| {rp2:.2e} ({rp2 / rq:.2f}x) | {rp7:.2e} ({rp7 / rq:.2f}x) |")


if __name__ == "__main__":
    main()
