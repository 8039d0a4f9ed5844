# YADE side of the grainmat-vs-YADE large-strain physics comparison (benches/yade/fidelity.sh).
#
#   yade -j1 -n -x benches/yade/yade_biaxial.py --csv DIR/packing.csv --dt DT --out FILE.csv \
#        [--axial-strain 0.1] [--rate 1e-5] [--confining 300e3] [--shear fixed|free] \
#        [--record-every 100] [--verlet-dist D]
#
# Drained biaxial compression of grainmat's periodic 2D RVE, rebuilt in YADE exactly as
# benches/yade/yade_rve.py does for the speed comparison (discs standing for rods of thickness t
# as spheres lying in one plane, blockedDOFs 'zXY', mass rho*pi*r^2*t and inertia m*r^2/2 set
# per body, FrictMat(young=Ec, poisson=nu_c, frictionAngle=phi) so that kn = Ec*r* and
# kt = nu_c*kn exactly, checked at run time; Cundall-Strack law; NewtonIntegrator local damping
# on the fluctuating velocity; no gravity; Love stress times Lz/t as 2D stress).
#
# The loading is grainmat's element test (src/rve/element_test.rs) step for step:
#   - axial (yy) compression: the cell's yy entry shrinks by the factor (1 - s) every step, with
#     s = 1 - (1 - axial_strain)^(1/n) and n = ceil(axial_strain / rate) steps, so that the
#     engineering axial strain after n steps is exact (YADE updates H <- (I + dt L) H, so
#     L_yy = -s/dt gives the same factor);
#   - lateral stress sigma_xx held at -confining by grainmat's servo: after each step,
#     d eps_xx = clamp((sigma*_xx - sigma_xx) / D_xx, +-5 rate) for the next step, with D_xx the
#     Eq. 9 stiffness (grainmat's elastic_tangent, sliding contacts with their Coulomb term)
#     recomputed every 50 steps;
#   - the cell's shear: `fixed` keeps L_xy = L_yx = 0 (gamma_xy = 0, the standard periodic
#     biaxial test), `free` servo-holds sigma_xy at 0 with the D_xy,xy stiffness (symmetric
#     L_xy = L_yx = d gamma / (2 dt)), as grainmat's `--shear free`.
#
# Writes FILE.csv with the columns of grainmat's rve.csv that both codes can give (same names,
# same signs: stress and strain tension/extension positive, p and eps_v compression positive,
# eps_v = 1 - det F the area change, strain = F - I with F = H H_start^-1) and prints one JSON
# line (last line of stdout) with the run's facts.

import argparse
import json
import math
import sys
import time

from yade import (
    O,
    Matrix3,
    Vector3,
    FrictMat,
    ForceResetter,
    InsertionSortCollider,
    Bo1_Sphere_Aabb,
    InteractionLoop,
    Ig2_Sphere_Sphere_ScGeom,
    Ip2_FrictMat_FrictMat_FrictPhys,
    Law2_ScGeom_FrictPhys_CundallStrack,
    NewtonIntegrator,
    PyRunner,
    utils,
)
import yade.config

import os as _os

# yade -x runs the script with __file__ = the yade binary; sys.argv[0] is the script
sys.path.insert(0, _os.path.dirname(_os.path.abspath(sys.argv[0])))
from packing_csv import read_packing  # noqa: E402  (one reader for both YADE scripts)

CSV_HEADER = (
    "step,eps_xx,eps_yy,gamma_xy,sigma_xx,sigma_yy,sigma_xy,p,q,eps_v,void_ratio,"
    "coordination,coordination_nonrattler,unbalanced,kinetic_energy"
)


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="yade_biaxial.py")
    ap.add_argument("--csv", required=True, help="grainmat packing.csv (header line + x,y,r)")
    ap.add_argument("--out", required=True, help="output CSV of the records")
    ap.add_argument("--dt", type=float, required=True, help="time step (s), grainmat's dt")
    ap.add_argument("--axial-strain", type=float, default=0.1, help="engineering axial strain")
    ap.add_argument("--rate", type=float, default=1e-5, help="axial strain per step (grainmat's --rate)")
    ap.add_argument("--confining", type=float, default=300e3, help="lateral stress (Pa, compression +)")
    ap.add_argument("--shear", choices=["fixed", "free"], default="fixed")
    ap.add_argument("--record-every", type=int, default=100)
    ap.add_argument("--young", type=float, default=100e6, help="Ec (Pa)")
    ap.add_argument("--nu", type=float, default=0.7, help="nu_c = kt/kn")
    ap.add_argument("--phi", type=float, default=0.5, help="friction angle (rad)")
    ap.add_argument("--damping", type=float, default=0.2, help="Cundall local damping alpha")
    ap.add_argument("--verlet-dist", type=float, default=-0.5,
                    help="InsertionSortCollider.verletDist (>0 m, <0 fraction of the smallest radius)")
    return ap.parse_args(argv)


class Rve:
    def __init__(self, a):
        self.a = a
        hdr, discs = read_packing(a.csv)
        self.t, rho = hdr["thickness"], hdr["density"]
        self.n = len(discs)
        hxx, hxy, hyx, hyy = hdr["cell_x"], hdr.get("cell_xy", 0.0), hdr.get("cell_yx", 0.0), hdr["cell_y"]
        rmax = max(r for _, _, r in discs)
        rmin = min(r for _, _, r in discs)
        verlet = a.verlet_dist if a.verlet_dist > 0 else -a.verlet_dist * rmin
        self.lz = 10.0 * (rmax + verlet)
        self.solid = sum(math.pi * r * r for _, _, r in discs)
        self.mu = math.tan(a.phi)
        O.reset()
        O.periodic = True
        O.cell.hSize = Matrix3(hxx, hxy, 0, hyx, hyy, 0, 0, 0, self.lz)
        mat = O.materials.append(FrictMat(young=a.young, poisson=a.nu, frictionAngle=a.phi, density=rho))
        for x, y, r in discs:
            b = utils.sphere((x, y, 0.5 * self.lz), r, material=mat)
            m = rho * math.pi * r * r * self.t
            inert = 0.5 * m * r * r
            b.state.mass = m
            b.state.inertia = Vector3(inert, inert, inert)
            b.state.blockedDOFs = "zXY"
            O.bodies.append(b)
        self.h0 = [[hxx, hxy], [hyx, hyy]]
        det0 = hxx * hyy - hxy * hyx
        self.h0inv = [[hyy / det0, -hxy / det0], [-hyx / det0, hxx / det0]]

    # -- homogenized quantities (grainmat's definitions) --------------------------------
    def stress(self):
        """2D Love stress (Pa, tension positive): xx, yy, xy (symmetric part)."""
        s = utils.getStress()
        f = self.lz / self.t
        return s[0, 0] * f, s[1, 1] * f, 0.5 * (s[0, 1] + s[1, 0]) * f

    def contacts(self):
        """Touching pairs as (i, j, n, d, kn, ks, fn, ft_signed): n from i to j, d branch."""
        out = []
        h = O.cell.hSize
        for i in O.interactions:
            if not i.isReal:
                continue
            fn = i.phys.normalForce.norm()
            if fn <= 0.0:
                continue
            p1 = O.bodies[i.id1].state.pos
            p2 = O.bodies[i.id2].state.pos
            cd = i.cellDist
            d = p2 + h * Vector3(cd[0], cd[1], cd[2]) - p1
            dn = math.hypot(d[0], d[1])
            n = (d[0] / dn, d[1] / dn)
            t = (-n[1], n[0])
            # YADE's shearForce acts on body 2; grainmat's ft is the force on i along t
            fs = i.phys.shearForce
            ft = -(fs[0] * t[0] + fs[1] * t[1])
            out.append((i.id1, i.id2, n, (d[0], d[1]), i.phys.kn, i.phys.ks, fn, ft))
        return out

    def tangent_diag(self, cs):
        """D_xx,xx and D_xy,xy of grainmat's elastic_tangent (Eq. 9, engineering shear)."""
        dxx = dss = 0.0
        for _, _, n, d, kn, ks, fn, ft in cs:
            t = (-n[1], n[0])
            row_n = (n[0] * d[0], 0.5 * (n[0] * d[1] + n[1] * d[0]))
            if abs(ft) >= self.mu * fn * (1.0 - 1e-12):
                s = 1.0 if ft >= 0.0 else -1.0
                va = (n[0] - s * self.mu * t[0], n[1] - s * self.mu * t[1])
                row_a = (va[0] * d[0], 0.5 * (va[0] * d[1] + va[1] * d[0]))
                dxx += kn * row_a[0] * row_n[0]
                dss += kn * row_a[1] * row_n[1]
            else:
                row_t = (t[0] * d[0], 0.5 * (t[0] * d[1] + t[1] * d[0]))
                dxx += kn * row_n[0] ** 2 + ks * row_t[0] ** 2
                dss += kn * row_n[1] ** 2 + ks * row_t[1] ** 2
        area = self.area()
        return dxx / (area * self.t), dss / (area * self.t)

    def area(self):
        h = O.cell.hSize
        return abs(h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0])

    def strain(self):
        h = O.cell.hSize
        hh = [[h[0, 0], h[0, 1]], [h[1, 0], h[1, 1]]]
        f = [[sum(hh[i][k] * self.h0inv[k][j] for k in range(2)) for j in range(2)] for i in range(2)]
        det = f[0][0] * f[1][1] - f[0][1] * f[1][0]
        return f[0][0] - 1.0, f[1][1] - 1.0, f[0][1] + f[1][0], 1.0 - det

    def coordination(self, cs):
        n = self.n
        deg = [0] * n
        nb = [[] for _ in range(n)]
        for i, j, *_ in cs:
            deg[i] += 1
            deg[j] += 1
            nb[i].append(j)
            nb[j].append(i)
        alive = [True] * n
        stack = [k for k in range(n) if deg[k] < 2]
        while stack:
            k = stack.pop()
            if not alive[k]:
                continue
            alive[k] = False
            for m in nb[k]:
                if alive[m]:
                    deg[m] -= 1
                    if deg[m] < 2:
                        stack.append(m)
        n_alive = sum(alive)
        c_alive = sum(1 for i, j, *_ in cs if alive[i] and alive[j])
        return 2.0 * len(cs) / n, (2.0 * c_alive / n_alive if n_alive else 0.0)

    def kinetic_energy(self):
        e = 0.0
        lg = O.cell.velGrad
        for b in O.bodies:
            v = b.state.vel - lg * b.state.pos  # fluctuating part (YADE stores the total velocity)
            w = b.state.angVel
            e += 0.5 * b.state.mass * (v[0] ** 2 + v[1] ** 2) + 0.5 * b.state.inertia[2] * w[2] ** 2
        return e


def main():
    a = parse_args(sys.argv[1:])
    rve = Rve(a)
    n = int(math.ceil(abs(a.axial_strain) / a.rate))
    per_step = 1.0 - (1.0 - a.axial_strain) ** (1.0 / n)
    max_step = 5.0 * a.rate
    sxx_goal = -a.confining
    every = max(1, a.record_every)
    state = {"dxx": 1.0, "dss": 1.0, "since": 50, "k": 0}
    rows = []

    def servo():
        """grainmat's Servo::step, run after the contact laws of YADE's iteration k (forces of
        the cell after k deforming steps): the record, then the strain increments of the next
        step from this stress, D refreshed every 50 steps. YADE defers the velGrad assignment
        to NewtonIntegrator (Cell.nextVelGrad), which applies it to this iteration's motion and
        to the cell update at the start of the next."""
        k = O.iter
        if k == 0:
            check_contacts()
        if k % every == 0 or k == n:
            record(k)
        if k >= n:
            O.cell.velGrad = Matrix3.Zero
            return
        if state["since"] >= 50:
            state["dxx"], state["dss"] = rve.tangent_diag(rve.contacts())
            state["since"] = 0
        state["since"] += 1
        sxx, syy, sxy = rve.stress()
        dexx = (sxx_goal - sxx) / max(state["dxx"], 1e-12)
        dexx = max(-max_step, min(max_step, dexx))
        dg = 0.0
        if a.shear == "free":
            dg = (0.0 - sxy) / max(state["dss"], 1e-12)
            dg = max(-max_step, min(max_step, dg))
        O.cell.velGrad = Matrix3(dexx / a.dt, 0.5 * dg / a.dt, 0, 0.5 * dg / a.dt, -per_step / a.dt, 0, 0, 0, 0)

    def record(k):
        cs = rve.contacts()
        sxx, syy, sxy = rve.stress()
        exx, eyy, gxy, ev = rve.strain()
        p = -0.5 * (sxx + syy)
        q = math.sqrt(0.25 * (sxx - syy) ** 2 + sxy ** 2)
        z, z_nr = rve.coordination(cs)
        e = (rve.area() - rve.solid) / rve.solid
        rows.append((k, exx, eyy, gxy, sxx, syy, sxy, p, q, ev, e, z, z_nr,
                     utils.unbalancedForce(), rve.kinetic_energy()))

    def check_contacts():
        for i in O.interactions:
            if not i.isReal:
                continue
            r1 = O.bodies[i.id1].shape.radius
            r2 = O.bodies[i.id2].shape.radius
            kn = a.young * 2 * r1 * r2 / (r1 + r2)
            if abs(i.phys.kn - kn) > 1e-9 * kn or abs(i.phys.ks - a.nu * kn) > 1e-9 * a.nu * kn:
                raise SystemExit("contact stiffness mismatch")
            if abs(i.phys.tangensOfFrictionAngle - rve.mu) > 1e-12:
                raise SystemExit("friction coefficient mismatch")

    import __main__
    __main__.gm_servo = servo
    collider = InsertionSortCollider([Bo1_Sphere_Aabb()], verletDist=a.verlet_dist)
    O.engines = [
        ForceResetter(),
        collider,
        InteractionLoop(
            [Ig2_Sphere_Sphere_ScGeom()],
            [Ip2_FrictMat_FrictMat_FrictPhys()],
            [Law2_ScGeom_FrictPhys_CundallStrack()],
        ),
        # between the contact laws and Newton, every iteration (see servo)
        PyRunner(command="gm_servo()", iterPeriod=1, initRun=True),
        NewtonIntegrator(damping=a.damping, gravity=(0, 0, 0)),
    ]
    O.dt = a.dt
    O.cell.velGrad = Matrix3.Zero
    # Iteration 0 creates the interactions of the packing at the packing's cell (grainmat's
    # packing.json also carries the tangential forces; YADE's contacts start without them),
    # iterations 1..n see the cell after 1..n deforming steps.
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    O.run(n + 1, True)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    if rows[-1][0] != n:
        raise SystemExit(f"the last record is step {rows[-1][0]}, not {n}")
    with open(a.out, "w") as f:
        f.write(CSV_HEADER + "\n")
        for r in rows:
            f.write(str(r[0]) + "," + ",".join(f"{v:.9e}" for v in r[1:]) + "\n")
    print(json.dumps({
        "code": "yade",
        "version": yade.config.version,
        "particles": rve.n,
        "steps": n,
        "dt": O.dt,
        "rate": a.rate,
        "axial_strain": a.axial_strain,
        "confining": a.confining,
        "shear": a.shear,
        "damping": a.damping,
        "wall_s": wall,
        "cpu_s": cpu,
        "steps_per_s": n / wall,
        "out": a.out,
    }), flush=True)


main()
