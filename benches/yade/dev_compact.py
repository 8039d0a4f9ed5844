# Development-only: isotropically compress a dev_packing.py CSV in YADE to a target 2D mean
# stress and write it back in grainmat's CSV format, so that yade_rve.py can be exercised on a
# realistic, contact-rich packing before grainmat's `pack` command lands.  The benchmark
# itself (compare.sh) always uses grainmat's own packings.
#
#   yade -j1 -n -x benches/yade/dev_compact.py IN.csv OUT.csv [p0_Pa]
import math
import sys

from yade import O, Matrix3, Vector3, FrictMat, ForceResetter, InsertionSortCollider, \
    Bo1_Sphere_Aabb, InteractionLoop, Ig2_Sphere_Sphere_ScGeom, \
    Ip2_FrictMat_FrictMat_FrictPhys, Law2_ScGeom_FrictPhys_CundallStrack, NewtonIntegrator, utils

src, dst = sys.argv[1], sys.argv[2]
p0 = float(sys.argv[3]) if len(sys.argv) > 3 else 300e3
with open(src) as f:
    hdr = dict(tok.split("=") for tok in f.readline()[1:].split())
    f.readline()
    discs = [tuple(float(v) for v in l.split(",")) for l in f if l.strip()]
lx, ly, t, rho = (float(hdr[k]) for k in ("cell_x", "cell_y", "thickness", "density"))
rmax = max(d[2] for d in discs)
lz = 20 * rmax
O.periodic = True
O.cell.hSize = Matrix3(lx, 0, 0, 0, ly, 0, 0, 0, lz)
# frictionless compaction gives a dense state quickly
mat = O.materials.append(FrictMat(young=100e6, poisson=0.7, frictionAngle=0.0, density=rho))
for x, y, r in discs:
    b = utils.sphere((x, y, 0.5 * lz), r, material=mat)
    m = rho * math.pi * r * r * t
    b.state.mass = m
    b.state.inertia = Vector3(1, 1, 1) * 0.5 * m * r * r
    b.state.blockedDOFs = "zXY"
    O.bodies.append(b)
O.engines = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb()]),
             InteractionLoop([Ig2_Sphere_Sphere_ScGeom()], [Ip2_FrictMat_FrictMat_FrictPhys()],
                             [Law2_ScGeom_FrictPhys_CundallStrack()]),
             NewtonIntegrator(damping=0.5, gravity=(0, 0, 0))]
mmin = min(rho * math.pi * d[2] ** 2 * t for d in discs)
O.dt = 0.3 * math.sqrt(mmin / (2 * 100e6 * min(d[2] for d in discs)))
rate_max = 1e-5 / O.dt
for it in range(4000):
    O.run(100, True)
    s = utils.getStress()
    p = -0.5 * (s[0, 0] + s[1, 1]) * lz / t
    err = (p0 - p) / p0
    rate = max(-rate_max, min(rate_max, 2.0 * err * rate_max))
    O.cell.velGrad = Matrix3(-rate, 0, 0, 0, -rate, 0, 0, 0, 0)
    unb = utils.unbalancedForce()
    if it % 20 == 0:
        print(f"iter {O.iter} p {p:.4g} unb {unb:.3g} contacts {O.interactions.countReal()}", flush=True)
    if abs(err) < 0.02 and unb < 0.01:
        break
O.cell.velGrad = Matrix3()
h = O.cell.hSize
with open(dst, "w") as f:
    f.write(f"# cell_x={h[0,0]!r} cell_y={h[1,1]!r} thickness={t!r} density={rho!r}\n")
    f.write("x,y,r\n")
    for b in O.bodies:
        pos = O.cell.wrap(b.state.pos)
        f.write(f"{pos[0]!r},{pos[1]!r},{b.shape.radius!r}\n")
print(f"wrote {dst}: p={p:.4g} Pa, unbalanced={unb:.3g}, steps={O.iter}")
