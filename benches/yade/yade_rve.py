# YADE side of the grainmat-vs-YADE DEM throughput benchmark.
#
# Run with YADE's own launcher, single-threaded and without GUI:
#
#   yade -j1 -n -x benches/yade/yade_rve.py --csv DIR/packing.csv --steps K --dt DT \
#        --strain-per-step S [--warmup W] [--verlet-dist D] [--profile P --profile-out FILE]
#
# It rebuilds grainmat's periodic 2D RVE (discs standing for rods of thickness t) as YADE
# spheres lying in one plane, with the same contact law and parameters (Guo & Zhao 2013,
# Table 1, Eqs. 3-5), drives the same constant-rate biaxial compression (axial strain
# `strain_per_step` per step along --axis, lateral strain zero), runs W untimed warm-up steps
# then K timed steps, and prints ONE JSON line on stdout (last line) with the throughput and
# a stress check value.
#
# Model mapping (grainmat -> YADE):
#   disc (x, y, r), rod thickness t     -> sphere at (x, y, Lz/2), radius r, blockedDOFs 'zXY'
#                                          (no z translation, no rotation about x or y)
#   m = rho*pi*r^2*t, I = m*r^2/2       -> b.state.mass, b.state.inertia (set per body; the
#                                          sphere's own 4/3*pi*r^3 mass is overwritten)
#   kn = Ec*r*, r* = 2 r1 r2/(r1+r2)    -> FrictMat(young=Ec): Ip2_FrictMat_FrictMat_FrictPhys
#                                          gives kn = 2 E1 R1 E2 R2/(E1 R1 + E2 R2) = Ec r*
#                                          for equal E (checked at run time, see kn_check)
#   kt = nu_c*kn                        -> poisson = nu_c (Ip2 gives ks = harmonic mean of
#                                          E R nu, = nu_c kn for equal materials; checked)
#   |ft| <= fn tan(phi), no tension     -> frictionAngle = phi, Law2_ScGeom_FrictPhys_CundallStrack
#   Cundall local damping alpha         -> NewtonIntegrator(damping=alpha), which YADE applies
#                                          to the fluctuating velocity in a periodic cell
#   no gravity                          -> gravity=(0,0,0)
#   periodic cell H (maybe skewed),     -> O.periodic, O.cell.hSize (same H in x-y, Lz in z),
#   homogeneous velocity gradient L        O.cell.velGrad
#   2D Love stress (area * t)           -> utils.getStress() (volume Lx*Ly*Lz) * Lz / t
#
# Signs follow grainmat: stress positive in tension, p compression-positive.
#
# The z size of the cell, Lz, only has to be large enough that no sphere touches its own or
# another sphere's z-image; it then cancels in the stress conversion above.

import argparse
import contextlib
import io
import json
import math
import os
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
    utils,
)
import yade.config

import os as _os

# yade -x runs the script with __file__ = the yade binary; sys.argv[0] is the script
sys.path.insert(0, _os.path.dirname(_os.path.abspath(sys.argv[0])))
from packing_csv import read_packing  # noqa: E402  (one reader for both YADE scripts)
from yade import timing

# Segments of the timed part, each timed on its own (best_segment_steps_per_s).
SEGMENTS = 10


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="yade_rve.py", description=__doc__)
    ap.add_argument("--csv", required=True, help="grainmat packing.csv (header line + x,y,r)")
    ap.add_argument("--steps", type=int, required=True, help="timed DEM steps K")
    ap.add_argument("--warmup", type=int, default=200, help="untimed steps before timing")
    ap.add_argument("--dt", type=float, required=True, help="time step (s), grainmat's dt")
    ap.add_argument(
        "--strain-per-step",
        type=float,
        required=True,
        help="axial compressive strain per step (>0 compresses); grainmat's strain_per_step",
    )
    ap.add_argument("--axis", choices=["x", "y"], default="y", help="axial (compressed) axis")
    ap.add_argument("--young", type=float, default=100e6, help="Ec (Pa)")
    ap.add_argument("--nu", type=float, default=0.7, help="nu_c = kt/kn")
    ap.add_argument("--phi", type=float, default=0.5, help="friction angle (rad)")
    ap.add_argument("--damping", type=float, default=0.2, help="Cundall local damping alpha")
    ap.add_argument(
        "--verlet-dist",
        type=float,
        default=-0.5,
        help="InsertionSortCollider.verletDist: >0 absolute (m), <0 fraction of the smallest "
        "radius (YADE convention; YADE default -0.5)",
    )
    ap.add_argument(
        "--cell-h",
        default=None,
        help="full 2D cell matrix 'Hxx,Hxy,Hyx,Hyy' (m, row-major; columns are the cell vectors) "
        "overriding the CSV header's cell_x, cell_y, cell_xy, cell_yx",
    )
    ap.add_argument("--profile", type=int, default=0, help="extra steps with O.timingEnabled")
    ap.add_argument("--profile-out", default=None, help="file for yade.timing.stats() output")
    return ap.parse_args(argv)


def stress_2d(lz, t):
    """Love stress of the assembly as 2D stress (Pa, tension positive) and p, q (Eq. 7).

    YADE's getStress() divides by the 3D cell volume Lx*Ly*Lz; grainmat divides by the cell
    area times the rod thickness, hence the factor Lz/t.  YADE's sign: negative in compression,
    the same as grainmat's.
    """
    s = utils.getStress()
    f = lz / t
    sxx, syy, sxy = s[0, 0] * f, s[1, 1] * f, 0.5 * (s[0, 1] + s[1, 0]) * f
    p = -0.5 * (sxx + syy)
    q = math.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2)
    return {"xx": sxx, "yy": syy, "xy": sxy, "p": p, "q": q}


def main():
    a = parse_args(sys.argv[1:])
    hdr, discs = read_packing(a.csv)
    t, rho = hdr["thickness"], hdr["density"]
    if a.cell_h:
        hxx, hxy, hyx, hyy = (float(v) for v in a.cell_h.split(","))
    else:
        # cell vectors h1 = (cell_x, cell_yx), h2 = (cell_xy, cell_y); the skew terms are
        # absent from older headers (rectangular cell)
        hxx, hxy, hyx, hyy = hdr["cell_x"], hdr.get("cell_xy", 0.0), hdr.get("cell_yx", 0.0), hdr["cell_y"]
    rmax = max(r for _, _, r in discs)
    rmin = min(r for _, _, r in discs)
    verlet = a.verlet_dist if a.verlet_dist > 0 else -a.verlet_dist * rmin
    # z period: a sphere's AABB (radius + Verlet distance) must stay far from its z-images
    lz = 10.0 * (rmax + verlet)

    O.reset()
    O.periodic = True
    O.cell.hSize = Matrix3(hxx, hxy, 0, hyx, hyy, 0, 0, 0, lz)
    mat = O.materials.append(
        FrictMat(young=a.young, poisson=a.nu, frictionAngle=a.phi, density=rho, label="grain")
    )
    for x, y, r in discs:
        b = utils.sphere((x, y, 0.5 * lz), r, material=mat)
        m = rho * math.pi * r * r * t
        inert = 0.5 * m * r * r
        b.state.mass = m
        b.state.inertia = Vector3(inert, inert, inert)
        b.state.blockedDOFs = "zXY"
        O.bodies.append(b)

    collider = InsertionSortCollider([Bo1_Sphere_Aabb()], verletDist=a.verlet_dist, label="collider")
    newton = NewtonIntegrator(damping=a.damping, gravity=(0, 0, 0), label="newton")
    O.engines = [
        ForceResetter(),
        collider,
        InteractionLoop(
            [Ig2_Sphere_Sphere_ScGeom()],
            [Ip2_FrictMat_FrictMat_FrictPhys()],
            [Law2_ScGeom_FrictPhys_CundallStrack()],
        ),
        newton,
    ]
    O.dt = a.dt
    rate = a.strain_per_step / a.dt  # compressive axial strain rate (1/s)
    vg = [[0.0] * 3 for _ in range(3)]
    ax = 0 if a.axis == "x" else 1
    vg[ax][ax] = -rate
    O.cell.velGrad = Matrix3(*[vg[i][j] for i in range(3) for j in range(3)])

    # first step: creates the contacts of the packing; record the initial stress and check
    # that the contact stiffnesses are exactly grainmat's
    O.run(1, True)
    stress_first = stress_2d(lz, t)
    kn_err = 0.0
    ks_err = 0.0
    for i in O.interactions:
        if not i.isReal:
            continue
        r1 = O.bodies[i.id1].shape.radius
        r2 = O.bodies[i.id2].shape.radius
        kn = a.young * 2 * r1 * r2 / (r1 + r2)
        kn_err = max(kn_err, abs(i.phys.kn - kn) / kn)
        ks_err = max(ks_err, abs(i.phys.ks - a.nu * kn) / (a.nu * kn))
        if abs(i.phys.tangensOfFrictionAngle - math.tan(a.phi)) > 1e-12:
            raise SystemExit("friction coefficient mismatch")
    if kn_err > 1e-9 or ks_err > 1e-9:
        raise SystemExit(f"contact stiffness mismatch: kn rel err {kn_err}, ks rel err {ks_err}")

    if a.warmup > 1:
        O.run(a.warmup - 1, True)
    warm_steps = O.iter
    coll_before = collider.numAction
    # The timed steps in SEGMENTS equal segments, each timed on its own, as grainmat bench
    # does: on a shared machine the best segment is the rate least disturbed by other jobs.
    segment_rates = []
    done = 0
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    for seg in range(1, SEGMENTS + 1):
        end = a.steps * seg // SEGMENTS
        if end > done:
            ts = time.perf_counter()
            O.run(end - done, True)
            segment_rates.append((end - done) / (time.perf_counter() - ts))
            done = end
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    segment_rates.sort()
    collider_runs = collider.numAction - coll_before
    collider_runs_total = collider.numAction  # initial sort + warm-up + timed part
    stress_end = stress_2d(lz, t)
    contacts = O.interactions.countReal()
    total_steps = O.iter
    h = O.cell.hSize
    unb = utils.unbalancedForce()

    profile_text = None
    if a.profile > 0:
        O.timingEnabled = True
        timing.reset()
        O.run(a.profile, True)
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            timing.stats()
        profile_text = buf.getvalue()
        O.timingEnabled = False
        if a.profile_out:
            with open(a.profile_out, "w") as f:
                f.write(f"# yade.timing.stats() over {a.profile} steps after {total_steps} steps, "
                        f"{len(discs)} particles, O.numThreads={O.numThreads}\n")
                f.write(profile_text)
        else:
            sys.stderr.write(profile_text)

    with open("/proc/self/status") as f:
        os_threads = int(next(l for l in f if l.startswith("Threads:")).split()[1])

    out = {
        "code": "yade",
        "version": yade.config.version,
        "particles": len(discs),
        "warmup_steps": warm_steps,
        "steps": a.steps,
        "total_steps": total_steps,
        "wall_s": wall,
        "cpu_s": cpu,
        "steps_per_s": a.steps / wall,
        "particle_steps_per_s": a.steps * len(discs) / wall,
        "segments": len(segment_rates),
        "best_segment_steps_per_s": segment_rates[-1] if segment_rates else None,
        "median_segment_steps_per_s": segment_rates[len(segment_rates) // 2] if segment_rates else None,
        "contacts": contacts,
        "dt": O.dt,
        "strain_per_step": a.strain_per_step,
        "axis": a.axis,
        "yade_threads": O.numThreads,
        "os_threads": os_threads,
        "verlet_dist_m": verlet,
        "collider_runs": collider_runs,
        "collider_runs_total": collider_runs_total,
        "kn_rel_err": kn_err,
        "ks_rel_err": ks_err,
        "cell_h": [h[0, 0], h[0, 1], h[1, 0], h[1, 1]],
        "cell_z": lz,
        "thickness": t,
        "stress_first_step": stress_first,
        "stress": stress_end,
        "unbalanced_force": unb,
    }
    print(json.dumps(out), flush=True)


main()
