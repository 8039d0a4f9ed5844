#!/usr/bin/env python3
"""The biaxial test of Guo & Zhao (2013) in DOLFINx 0.11, with grainmat through its C ABI.

The same boundary value problem, solver logic and preset files as the Rust host
(examples/biaxial, docs/biaxial-host.md); docs/host-fenicsx.md describes this host.

    python examples/fenicsx/biaxial_fenicsx.py --preset quick --out out/fenicsx-quick
    mpiexec -n 2 python examples/fenicsx/biaxial_fenicsx.py --preset fast

(python and mpiexec of the venv made by scripts/setup-fenicsx.sh). Data flow per Newton
iteration and rank: the strain increments of all Gauss points of the rank's owned cells come out of
one vectorised dolfinx.fem.Expression evaluation, go in ONE gm_update_batch call (bindings/python,
numpy buffers), and the stresses and tangents go back into quadrature functions from which the
residual and the Jacobian are assembled; PETSc (MUMPS LU) solves.
"""

import argparse
import json
import math
import os
import sys
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PRESETS = REPO / "examples" / "biaxial" / "presets"

# ---------------------------------------------------------------------------------------------
# The scene: the Rust host's preset format. Keys this host implements, with their defaults (those
# of examples/biaxial/src/scene.rs); any other key is refused with its name.
DEFAULTS = {
    "mesh": {"nx": None, "ny": None, "width": 0.1, "height": 0.2, "element": "full"},
    "boundary": {"platens": "smooth", "confining_pressure": None},
    "loading": {"axial_strain": None, "increment": None, "min_increment": 1e-7},
    "solver": {"tangent": None, "method": "newton", "tolerance": 1e-4, "accept_tolerance": 0.0,
               "stagnation": 0, "max_iterations": 15, "line_search": 2, "cutback_factor": 0.5,
               "grow_after": 3, "growth_factor": 2.0, "force_cutbacks": 0, "branch_switch": 0.0},
    "output": {"save_every": 10, "vtu": True, "pictures": True, "ellipticity_every": 0,
               "ellipticity_probe": 0.1},
}
# values this host accepts for keys it knows but implements only in part
ONLY = {
    ("mesh", "element"): ("full",),
    ("boundary", "platens"): ("smooth", "rough"),
    ("solver", "method"): ("newton", "broyden"),
    ("solver", "tangent"): (None, "elastic", "consistent", "secant"),
    ("solver", "force_cutbacks"): (0,),
    ("solver", "branch_switch"): (0, 0.0),
}


class SceneError(Exception):
    pass


def read_scene(text):
    """Parse a preset's TOML text: (host settings dict, material table). Refuses unknown keys."""
    raw = tomllib.loads(text)
    cfg = {"title": raw.pop("title", "")}
    material = raw.pop("material", None)
    if not isinstance(material, dict):
        raise SceneError("[material] missing")
    for sec, keys in DEFAULTS.items():
        given = raw.pop(sec, {})
        if not isinstance(given, dict):
            raise SceneError(f"{sec} must be a table")
        for k in given:
            if k not in keys:
                raise SceneError(f"{sec}.{k}: not implemented by the DOLFINx host "
                                 f"(it knows {sec}.{{{', '.join(keys)}}})")
        out = {}
        for k, d in keys.items():
            v = given.get(k, d)
            if v is None and d is None and k not in ("tangent",):
                raise SceneError(f"{sec}.{k} missing")
            allowed = ONLY.get((sec, k))
            if allowed is not None and v not in allowed:
                raise SceneError(f"{sec}.{k} = {v!r}: the DOLFINx host implements only "
                                 f"{[a for a in allowed if a is not None]}")
            out[k] = v
        cfg[sec] = out
    for sec in raw:
        raise SceneError(f"[{sec}]: not implemented by the DOLFINx host")
    m, lo, s, o = cfg["mesh"], cfg["loading"], cfg["solver"], cfg["output"]
    if m["nx"] < 1 or m["ny"] < 1 or not (m["width"] > 0 and m["height"] > 0):
        raise SceneError("mesh.nx, mesh.ny >= 1 and mesh.width, mesh.height > 0 required")
    if not (lo["axial_strain"] > 0 and lo["increment"] > 0 and lo["min_increment"] > 0):
        raise SceneError("loading.axial_strain, increment and min_increment must be positive")
    if not (s["tolerance"] > 0) or s["max_iterations"] < 1:
        raise SceneError("solver.tolerance must be > 0 and solver.max_iterations >= 1")
    if not (0 < s["cutback_factor"] < 1) or s["growth_factor"] < 1:
        raise SceneError("solver.cutback_factor in (0, 1) and solver.growth_factor >= 1 required")
    if o["save_every"] < 1 or not (0 < o["ellipticity_probe"] < 1):
        raise SceneError("output.save_every >= 1 and output.ellipticity_probe in (0, 1) required")
    mat = dict(material)
    if s["tangent"] is not None:
        mat["tangent"] = s["tangent"]  # as the Rust host: solver.tangent overrides material.tangent
    return cfg, mat


def scene_text(args):
    if args.scene:
        return Path(args.scene).read_text(), Path(args.scene).stem
    p = PRESETS / f"{args.preset}.toml"
    if not p.exists():
        names = sorted(q.stem for q in PRESETS.glob("*.toml"))
        raise SceneError(f"unknown preset '{args.preset}' (available: {', '.join(names)})")
    return p.read_text(), args.preset


def rust_e(x):
    """Rust's `{:e}` (shortest round-trip mantissa, plain exponent), as the Rust host's CSV."""
    if not math.isfinite(x):
        return "NaN" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if x == 0:
        return "0e0" if math.copysign(1, x) > 0 else "-0e0"
    import numpy as np
    s = np.format_float_scientific(x, unique=True, trim="-")
    mant, exp = s.split("e")
    return f"{mant}e{int(exp)}"


def rust_3e(x):
    """Rust's `{:.3e}` (the residual history)."""
    if not math.isfinite(x):
        return rust_e(x)
    mant, exp = f"{x:.3e}".split("e")
    return f"{mant}e{int(exp)}"


def rust_nan(x):
    """Rust's `{}` of an f64 (no ".0" on whole numbers)."""
    if math.isnan(x):
        return "NaN"
    s = repr(float(x))
    return s[:-2] if s.endswith(".0") else s


CSV_HEADER = ("increment,axial_strain,deviatoric_stress_Pa,mean_stress_Pa,volumetric_strain,"
              "platen_force_N_per_m,bottom_force_N_per_m,mean_gp_axial_stress_Pa,"
              "mean_gp_lateral_stress_Pa,iterations,cutbacks,dem_steps,residual,cov_deq,"
              "cov_deq_window,wall_s,material_s,ellipticity_lost_fraction,"
              "ellipticity_median_ratio,ellipticity_band_inclination_deg,residual_history")


def write_csv(path, rows):
    lines = [CSV_HEADER]
    for r in rows:
        lines.append(",".join([
            str(r["increment"]), rust_e(r["axial_strain"]), rust_e(r["deviatoric_stress"]),
            rust_e(r["mean_stress"]), rust_e(r["volumetric_strain"]), rust_e(r["platen_force"]),
            rust_e(r["bottom_force"]), rust_e(r["mean_gp_axial_stress"]),
            rust_e(r["mean_gp_lateral_stress"]), str(r["iterations"]), str(r["cutbacks"]),
            repr(float(r["dem_steps"])).removesuffix(".0"), rust_e(r["residual"]),
            rust_e(r["cov_deq"]), rust_e(r["cov_deq_window"]), f"{r['wall_s']:.6f}",
            f"{r['material_s']:.6f}", rust_nan(r["ellipticity_lost_fraction"]),
            rust_nan(r["ellipticity_median_ratio"]),
            rust_nan(r["ellipticity_band_inclination_deg"]), r["residual_history"]]))
    tmp = path.with_suffix(".tmp~")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


# ---------------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene", nargs="?", help="scene TOML (the Rust host's format)")
    ap.add_argument("--preset", default="quick", help="examples/biaxial/presets/NAME.toml")
    ap.add_argument("--out", help="output folder (default out/fenicsx-<name>)")
    ap.add_argument("--quiet", action="store_true", help="no progress line per increment")
    ap.add_argument("--json", action="store_true", help="summary as the last line of stdout")
    ap.add_argument("--verbose", action="store_true", help="residual per iteration on stderr")
    ap.add_argument("--axial-strain", type=float,
                    help="stop at this axial strain instead of loading.axial_strain")
    ap.add_argument("--rotated-cells", action="store_true",
                    help="same mesh, but the vertex lists of cells (i + j) odd rotated by a "
                         "quarter turn (tests the quadrature-point mapping by position)")
    ap.add_argument("--no-output-fields", action="store_true",
                    help="skip the XDMF series and the PNG (tests)")
    args = ap.parse_args(argv)

    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    rank, size = comm.rank, comm.size
    try:
        text, name = scene_text(args)
        cfg, mat_scene = read_scene(text)
    except (SceneError, tomllib.TOMLDecodeError, OSError) as e:
        if rank == 0:
            print(f"error: scene: {e}", file=sys.stderr)
        return 2
    if args.axial_strain is not None:
        cfg["loading"]["axial_strain"] = args.axial_strain

    # Each rank's batch pool gets its share of the node's cores (never oversubscribe).
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    cores = os.cpu_count() or 1  # the node's cores (a rank's affinity may already be one core)
    if int(mat_scene.get("threads", 0) or 0) > 0:
        threads = int(mat_scene["threads"])
    elif os.environ.get("GM_NUM_THREADS"):
        threads = int(os.environ["GM_NUM_THREADS"])
    else:
        threads = max(1, cores // node.size)
        os.environ["GM_NUM_THREADS"] = str(threads)

    t_start = time.perf_counter()
    import dolfinx_solver  # noqa: F401  (must come before dolfinx: the wheel's PETSc/MPI)
    import basix
    import basix.ufl
    import dolfinx
    import dolfinx.fem.petsc
    import numpy as np
    import ufl
    from dolfinx import fem, mesh as dmesh
    from petsc4py import PETSc

    sys.path.insert(0, str(REPO / "bindings" / "python"))
    import grainmat as gm

    out = Path(args.out or REPO / "out" / f"fenicsx-{name}")
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    cache = Path(os.environ.get("GM_FENICSX_JIT") or Path(os.environ.get(
        "XDG_CACHE_HOME", Path.home() / ".cache")) / "grainmat" / "fenicsx-jit")
    jit = {"cache_dir": str(cache)}

    M, B, L, S, O = (cfg[k] for k in ("mesh", "boundary", "loading", "solver", "output"))
    nx, ny, W, H = M["nx"], M["ny"], float(M["width"]), float(M["height"])
    p0 = float(B["confining_pressure"])

    # --- mesh, spaces, forms -------------------------------------------------------------------
    t_setup = time.perf_counter()
    if args.rotated_cells:
        # the same grid given cell by cell; DOLFINx's quadrilateral vertex order is the tensor
        # product one (v0 v1 / v2 v3), a quarter turn is (v1 v3 v0 v2)
        if rank == 0:
            jj, ii = np.meshgrid(np.arange(ny + 1), np.arange(nx + 1), indexing="ij")
            xg = np.stack([ii.ravel() * W / nx, jj.ravel() * H / ny], axis=1)
            cl = []
            for j in range(ny):
                for i in range(nx):
                    n0 = j * (nx + 1) + i
                    c = [n0, n0 + 1, n0 + nx + 1, n0 + nx + 2]
                    cl.append([c[1], c[3], c[0], c[2]] if (i + j) % 2 else c)
            cl = np.array(cl, dtype=np.int64)
        else:
            xg, cl = np.zeros((0, 2)), np.zeros((0, 4), dtype=np.int64)
        cel = ufl.Mesh(basix.ufl.element("Lagrange", "quadrilateral", 1, shape=(2,)))
        msh = dmesh.create_mesh(comm, cl, cel, xg)
    else:
        msh = dmesh.create_rectangle(comm, [np.array([0.0, 0.0]), np.array([W, H])], [nx, ny],
                                     cell_type=dmesh.CellType.quadrilateral)
    tdim = msh.topology.dim
    ncell = msh.topology.index_map(tdim).size_local
    V = fem.functionspace(msh, ("Lagrange", 1, (2,)))
    qpts, qw = basix.make_quadrature(basix.CellType.quadrilateral, 2)
    nq = len(qw)
    assert nq == 4

    def qspace(n):
        return fem.functionspace(msh, basix.ufl.quadrature_element(
            msh.basix_cell(), value_shape=(n,), scheme="default", degree=2))

    Q3, Q9 = qspace(3), qspace(9)
    sig, Dq = fem.Function(Q3), fem.Function(Q9)
    dU = fem.Function(V)  # the displacement increment of the trial
    v, w = ufl.TestFunction(V), ufl.TrialFunction(V)

    def epsv(z):  # Voigt (xx, yy, xy) with engineering shear, as the C ABI
        return ufl.as_vector([z[0].dx(0), z[1].dx(1), z[0].dx(1) + z[1].dx(0)])

    dxq = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": 2,
                                                  "quadrature_scheme": "default"})
    Dm = ufl.as_matrix([[Dq[3 * i + j] for j in range(3)] for i in range(3)])
    F_int = fem.form(ufl.dot(sig, epsv(v)) * dxq, jit_options=jit)
    J_form = fem.form(ufl.dot(epsv(v), ufl.dot(Dm, epsv(w))) * dxq, jit_options=jit)
    # confining traction t = -p0 n on the lateral edges x = 0 and x = W
    fdim = tdim - 1
    lat = dmesh.locate_entities_boundary(
        msh, fdim, lambda x: np.isclose(x[0], 0.0) | np.isclose(x[0], W))
    tags = dmesh.meshtags(msh, fdim, np.sort(lat), np.full(len(lat), 1, dtype=np.int32))
    ds = ufl.Measure("ds", domain=msh, subdomain_data=tags)
    nrm = ufl.FacetNormal(msh)
    f_ext_form = fem.form(ufl.dot(-p0 * nrm, v) * ds(1), jit_options=jit)
    strain_expr = fem.Expression(epsv(dU), qpts, jit_options=jit)
    x_expr = fem.Expression(ufl.SpatialCoordinate(msh), qpts, jit_options=jit)
    detj_expr = fem.Expression(abs(ufl.JacobianDeterminant(msh)), qpts, jit_options=jit)
    cells = np.arange(ncell, dtype=np.int32)

    # --- quadrature points -> the Rust host's Gauss points, by position ------------------------
    # DOLFINx orders a cell's quadrature points by the cell's own vertex order (its orientation);
    # the Rust host's element e = j*nx + i has its points g counter-clockwise from the bottom-left
    # one, point id 4e + g. Map each DOLFINx point to (e, g) by where it is.
    xq = x_expr.eval(msh, cells).reshape(ncell, nq, -1)[:, :, :2]
    centre = xq.mean(axis=1)
    ci = np.floor(centre[:, 0] / W * nx).astype(np.int64)
    cj = np.floor(centre[:, 1] / H * ny).astype(np.int64)
    elem = cj * nx + ci
    perm = np.empty((ncell, 4), dtype=np.int64)  # perm[c, g] = DOLFINx point of Rust point g
    for c in range(ncell):
        seen = set()
        for q in range(nq):
            dx, dy = xq[c, q] - centre[c]
            g = (0 if dy < 0 else 3) if dx < 0 else (1 if dy < 0 else 2)
            perm[c, g] = q
            seen.add(g)
        if len(seen) != 4:
            raise RuntimeError(f"cell {c}: quadrature points do not map onto 2x2 Gauss points")
    orders = sorted(set().union(*comm.allgather({tuple(int(q) for q in p_) for p_ in perm})))
    gid = (4 * elem[:, None] + np.arange(4)[None, :]).reshape(-1)  # the Rust host's point ids
    xgp = np.take_along_axis(xq, perm[:, :, None], axis=1).reshape(-1, 2)
    wgp = np.take_along_axis(detj_expr.eval(msh, cells).reshape(ncell, nq) * qw[None, :],
                             perm, axis=1).reshape(-1)
    q3dofs = Q3.dofmap.list[:ncell]
    qidx = np.take_along_axis(q3dofs, perm, axis=1).reshape(-1)  # Q dof of local point 4c+g
    npts = 4 * ncell

    def gp_values(vals):  # Expression values (ncell, nq, k) -> local points in Rust order
        return np.take_along_axis(vals.reshape(ncell, nq, -1), perm[:, :, None],
                                  axis=1).reshape(npts, -1)

    # --- dofs, constraints, external force ------------------------------------------------------
    imap = V.dofmap.index_map
    nown_b = imap.size_local
    nown = 2 * nown_b
    gstart = 2 * imap.local_range[0]
    dofx = V.tabulate_dof_coordinates()[:nown_b, :2]
    tol = 1e-9 * max(W, H)
    bottom = np.abs(dofx[:, 1]) < tol
    top = np.abs(dofx[:, 1] - H) < tol
    fixed = np.zeros(nown, dtype=bool)
    fixed[2 * np.flatnonzero(bottom) + 1] = True
    fixed[2 * np.flatnonzero(top) + 1] = True
    if B["platens"] == "rough":
        fixed[2 * np.flatnonzero(bottom | top)] = True
    else:  # the bottom-centre node (bottom-left if nx is odd) fixed horizontally
        xa = (nx // 2) * W / nx if nx % 2 == 0 else 0.0
        anchor = bottom & (np.abs(dofx[:, 0] - xa) < tol)
        fixed[2 * np.flatnonzero(anchor)] = True
    top_y = 2 * np.flatnonzero(top) + 1
    bot_y = 2 * np.flatnonzero(bottom) + 1
    fixed_rows = (gstart + np.flatnonzero(fixed)).astype(PETSc.IntType)

    def assemble_owned(form):
        b = fem.assemble_vector(form)
        b.scatter_reverse(dolfinx.la.InsertMode.add)
        return b.array[:nown].copy()

    def gsum(x):
        return comm.allreduce(float(x), op=MPI.SUM)

    def gdot(a, b):
        return gsum(np.dot(a, b))

    f_ext = assemble_owned(f_ext_form)
    fext_sq = gsum(np.dot(f_ext, f_ext))
    area = gsum(wgp.sum())

    def gp_average(vals):
        return gsum(np.dot(wgp, vals)) / area

    # --- the acceptance rule common to all hosts (docs/hosts.md) --------------------------------
    # solver.accept_tolerance is stated for Q1 with 2x2 Gauss points on the preset's mesh; a host
    # scales it by its footprint ratio rho: for each unit Voigt stress e_k at one point alone,
    # the free-dof norm of the nodal force it leaves (here from DOLFINx's own assembly of F_int),
    # over |F(-I)| (all dofs) of the homogeneous state sigma = -1 Pa, the largest over the points;
    # rho = max_k (that) / (the same for Q1, closed form: examples/freefem/footprint.py), rounded
    # to 0.01. This host is Q1 with the 2x2 Gauss rule (checked above): rho = 1.
    def footprint():
        sig.x.array[:] = 0.0
        sig.x.array.reshape(-1, 3)[qidx] = [-1.0, -1.0, 0.0]
        sig.x.scatter_forward()
        f0 = assemble_owned(F_int)
        ref0 = math.sqrt(gsum(np.dot(f0, f0)))
        local = {int(g_): l_ for l_, g_ in enumerate(gid)}
        phi = [0.0, 0.0, 0.0]
        for k in range(3):
            for g_ in range(4 * nx * ny):
                sig.x.array[:] = 0.0
                if g_ in local:
                    sig.x.array.reshape(-1, 3)[qidx[local[g_]], k] = 1.0
                sig.x.scatter_forward()
                fg = np.where(fixed, 0.0, assemble_owned(F_int))
                phi[k] = max(phi[k], math.sqrt(gsum(np.dot(fg, fg))) / ref0)
        return phi

    sys.path.insert(0, str(REPO / "examples" / "freefem"))
    from footprint import q1_reference
    fp_q1 = q1_reference(nx, ny, W, H, B["platens"] == "rough")
    fp_host = footprint()
    rho_raw = max(fp_host[k] / fp_q1[k] for k in range(3))
    rho = math.floor(100 * rho_raw + 0.5) / 100
    accept_tol = S["accept_tolerance"] * rho
    if rank == 0 and not args.quiet:
        print(f"acceptance rule: footprint ratio rho = {rho} (unrounded {rho_raw:.15g}): "
              f"accept_tolerance {S['accept_tolerance']} -> {accept_tol}", file=sys.stderr)

    # --- the plugin: this rank's points ---------------------------------------------------------
    timers = {"material_s": 0.0, "assembly_s": 0.0, "solve_s": 0.0}
    model = gm.Model(mat_scene)
    points = [model.point(int(k)) for k in gid]
    names = model.state_names
    k_dem = names.index("dem_steps") if "dem_steps" in names else None
    k_fa = next((names.index(a) for a in ("Fa", "fa", "fabric_anisotropy", "f_a") if a in names),
                None)

    class MatError(Exception):
        def __init__(self, status, message, recoverable):
            super().__init__(f"material status {status}: {message}")
            self.status, self.recoverable = status, recoverable

    def states():
        return np.array([p.state() for p in points]).reshape(npts, -1)

    def batch(de):
        """One gm_update_batch of this rank; the outcome is agreed by all ranks."""
        t0 = time.perf_counter()
        res = model.update_batch(points, de, raise_on_error=False)
        timers["material_s"] += time.perf_counter() - t0
        allst = comm.allgather((res.status, res.message))
        bad = [(s, m) for s, m in allst if s != 0]
        if bad:
            s, m = bad[0]
            # cut back only on what a smaller increment can cure (gm_status_is_retryable)
            raise MatError(s, m, all(gm.is_retryable(b[0]) for b in bad))
        return res

    def timed(key, f, *a):
        t0 = time.perf_counter()
        r = f(*a)
        timers[key] += time.perf_counter() - t0
        return r

    # --- linear algebra ---------------------------------------------------------------------------
    ksp = PETSc.KSP().create(comm)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    A = dolfinx.fem.petsc.create_matrix(J_form)
    bvec = A.createVecRight()
    xvec = A.createVecRight()
    sol = A.createVecRight()

    def factor_constrained(tangent, r, val):
        """K from the tangents, constraints eliminated as the Rust host (diagonal = max|K_ii|),
        factorized (kept for Broyden) and solved."""
        t0 = time.perf_counter()
        Dq.x.array.reshape(-1, 9)[qidx] = tangent
        Dq.x.scatter_forward()
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, J_form)
        A.assemble()
        d = A.getDiagonal()
        scale = max(d.norm(PETSc.NormType.INFINITY), 1.0)
        d.destroy()
        xvec.array[:] = np.where(fixed, val, 0.0)
        bvec.array[:] = r
        A.zeroRowsColumns(fixed_rows, diag=scale, x=xvec, b=bvec)
        timers["assembly_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        ksp.setOperators(A)
        ksp.setUp()
        ksp.solve(bvec, sol)
        timers["solve_s"] += time.perf_counter() - t0
        if ksp.getConvergedReason() < 0:
            raise ZeroDivisionError(f"linear solve failed (reason {ksp.getConvergedReason()})")
        return sol.array.copy()

    def solve_free(r):
        t0 = time.perf_counter()
        bvec.array[:] = np.where(fixed, 0.0, r)
        ksp.solve(bvec, sol)
        timers["solve_s"] += time.perf_counter() - t0
        if ksp.getConvergedReason() < 0:
            raise ZeroDivisionError(f"linear solve failed (reason {ksp.getConvergedReason()})")
        return sol.array.copy()

    def strains(du):
        t0 = time.perf_counter()
        dU.x.array[:nown] = du
        dU.x.scatter_forward()
        e = gp_values(strain_expr.eval(msh, cells))
        timers["assembly_s"] += time.perf_counter() - t0
        return e

    def residual(stress):
        t0 = time.perf_counter()
        sig.x.array.reshape(-1, 3)[qidx] = stress
        sig.x.scatter_forward()
        fi = assemble_owned(F_int)
        r = np.where(fixed, 0.0, f_ext - fi)
        reac = np.where(fixed, fi - f_ext, 0.0)
        ref = math.sqrt(fext_sq + gsum(np.dot(reac, reac)))
        rel = math.sqrt(gsum(np.dot(r, r))) / max(ref, sys.float_info.min)
        timers["assembly_s"] += time.perf_counter() - t0
        return r, reac, rel

    # --- solver state (the Rust host's HostState) -----------------------------------------------
    res0 = batch(np.zeros((npts, 3)))
    t0 = time.perf_counter()
    dem_committed = states()[:, k_dem].copy() if k_dem is not None else None
    model.revert_batch(points)
    timers["material_s"] += time.perf_counter() - t0
    st = {"u": np.zeros(nown), "strain": np.zeros((npts, 3)), "stress": res0.stress.copy(),
          "tangent": res0.tangent.reshape(npts, 9).copy(), "axial": 0.0,
          "increment": float(L["increment"]), "streak": 0, "increments": 0,
          "newton_iterations": 0, "cutbacks": 0, "rve_updates": gsum(npts), "dem_steps": 0.0,
          "accepted_unconverged": 0}
    step_dem = [0.0]
    broyden = S["method"] == "broyden"

    def evaluate(du):
        de = strains(du)
        res = batch(de)  # raises MatError
        st["rve_updates"] += gsum(npts)
        dsteps = 0.0
        if k_dem is not None:
            t0 = time.perf_counter()
            dsteps = gsum(np.sum(states()[:, k_dem] - dem_committed))
            timers["material_s"] += time.perf_counter() - t0
        step_dem[0] += dsteps
        r, reac, rel = residual(res.stress)
        ratio = comm.allreduce(float(np.min(res.step_ratio, initial=1.0)), op=MPI.MIN)
        return {"du": du, "norm": rel, "r": r, "reac": reac, "stress": res.stress.copy(),
                "tangent": res.tangent.reshape(npts, 9).copy(), "min_ratio": ratio,
                "dem_steps": dsteps, "de": de}

    class Cut(Exception):
        def __init__(self, factor, why):
            super().__init__(why)
            self.factor = factor

    cutf = S["cutback_factor"]

    def attempt(d_axial):
        target = np.zeros(nown)
        target[top_y] = -d_axial * H
        du = np.zeros(nown)
        r, _, prev = residual(st["stress"])
        tangent = st["tangent"]
        residuals = []
        hist = []
        have_lu = False
        for it in range(1, S["max_iterations"] + 1):
            try:
                if broyden and it > 1 and have_lu:
                    z = solve_free(r)
                    for j in range(len(hist) - 1):
                        c = gdot(hist[j], z) / gdot(hist[j], hist[j])
                        z = z + c * hist[j + 1]
                    if hist:
                        sn = hist[-1]
                        den = 1.0 - gdot(sn, z) / gdot(sn, sn)
                        if abs(den) < 1e-2 or len(hist) >= 30:
                            hist.clear()
                            z = solve_free(r)
                        else:
                            z = z / den
                    delta = z
                else:
                    delta = factor_constrained(tangent, r, target - du)
                    have_lu = broyden
            except ZeroDivisionError as e:
                raise Cut(cutf, str(e))

            def trial(a):
                return du + a * delta

            def ev_or_cut(a):
                try:
                    return evaluate(trial(a))
                except MatError as e:
                    if e.recoverable:
                        raise Cut(cutf, str(e))
                    raise

            full_step = True
            ev = ev_or_cut(1.0)
            if it > 1 and math.isfinite(ev["norm"]) and ev["norm"] > prev and ev["min_ratio"] >= 1:
                alpha, kept, kept_alpha, last_alpha = 1.0, ev, 1.0, 1.0
                for _ in range(S["line_search"]):
                    alpha *= 0.5
                    e2 = ev_or_cut(alpha)
                    last_alpha = alpha
                    if e2["norm"] < kept["norm"]:
                        kept, kept_alpha = e2, alpha
                    if kept["norm"] <= prev:
                        break
                if kept_alpha != last_alpha:
                    kept = ev_or_cut(kept_alpha)  # the points hold the last trial
                ev = kept
                full_step = kept_alpha == 1.0
            if broyden and it > 1:
                if full_step:
                    hist.append(delta.copy())
                else:
                    hist.clear()
            residuals.append(ev["norm"])
            if args.verbose and rank == 0:
                print(f"  it {it}: |r|/|f| = {ev['norm']:.3e}", file=sys.stderr)
            if ev["min_ratio"] < 1.0:
                raise Cut(min(max(ev["min_ratio"], 0.1), cutf),
                          f"material asked for a smaller step (step_ratio {ev['min_ratio']:.3f})")
            if not math.isfinite(ev["norm"]):
                raise Cut(cutf, "non-finite residual")
            converged = ev["norm"] < S["tolerance"]
            wst = S["stagnation"]
            stagnated = wst > 0 and len(residuals) > wst and (
                min(residuals[-wst:]) > 0.8 * min(residuals[:-wst]))
            last = it == S["max_iterations"] or stagnated
            loose = last and accept_tol > S["tolerance"] and ev["norm"] < accept_tol
            if stagnated and not converged and not loose:
                raise Cut(cutf, f"stagnated at |r|/|f| = {ev['norm']:.3e} after {it} iterations")
            if converged or loose:
                return ev, {"iterations": it, "residuals": residuals, "d_axial": d_axial,
                            "dstrain": strains(ev["du"]), "unconverged": not converged}
            prev, r, tangent, du = ev["norm"], ev["r"], ev["tangent"], ev["du"]
        raise Cut(cutf, f"no convergence in {S['max_iterations']} iterations (last |r|/|f| = "
                        f"{residuals[-1] if residuals else float('nan'):.3e})")

    def accept(ev, inc):
        nonlocal dem_committed
        t0 = time.perf_counter()
        model.commit_batch(points)
        if k_dem is not None:
            dem_committed = states()[:, k_dem].copy()
        timers["material_s"] += time.perf_counter() - t0
        st["u"] = st["u"] + ev["du"]
        st["strain"] = st["strain"] + inc["dstrain"]
        st["stress"], st["tangent"] = ev["stress"], ev["tangent"]
        st["axial"] += inc["d_axial"]

    def step(target):
        cuts = 0
        step_dem[0] = 0.0
        m0 = timers["material_s"]
        while True:
            remaining = target - st["axial"]
            h = min(st["increment"], remaining)
            if remaining - h < 1e-9 * target:
                h = remaining
            try:
                ev, inc = attempt(h)
            except Cut as c:
                t0 = time.perf_counter()
                model.revert_batch(points)
                timers["material_s"] += time.perf_counter() - t0
                st["cutbacks"] += 1
                cuts += 1
                st["streak"] = 0
                st["increment"] = h * c.factor
                if args.verbose and rank == 0:
                    print(f"cut-back to {st['increment']:.3e}: {c}", file=sys.stderr)
                if st["increment"] < L["min_increment"]:
                    raise RuntimeError(
                        f"increment {st['increment']:.3e} below loading.min_increment after a "
                        f"cut-back at axial strain {st['axial']:.5f}: {c}")
                continue
            accept(ev, inc)
            inc["dem_steps"] = step_dem[0]
            inc["material_s"] = timers["material_s"] - m0
            inc["cutbacks"] = cuts
            inc["reac"] = ev["reac"]
            st["increments"] += 1
            st["newton_iterations"] += inc["iterations"]
            st["dem_steps"] += inc["dem_steps"]
            if inc["unconverged"]:
                st["accepted_unconverged"] += 1
            st["streak"] += 1
            if st["streak"] >= S["grow_after"] and st["increment"] < L["increment"]:
                st["increment"] = min(st["increment"] * S["growth_factor"], L["increment"])
                st["streak"] = 0
            return inc

    # --- outputs ---------------------------------------------------------------------------------
    def deq(e):
        d = 0.5 * (e[:, 0] - e[:, 1])
        return np.sqrt(4 * d * d + e[:, 2] ** 2)

    def gather_points(arr):
        """(ids, values) of all points on rank 0, sorted by point id (None elsewhere)."""
        parts = comm.gather((gid, arr), root=0)
        if rank != 0:
            return None, None
        ids = np.concatenate([p[0] for p in parts])
        vals = np.concatenate([p[1] for p in parts])
        o = np.argsort(ids, kind="stable")
        return ids[o], vals[o]

    def cov_of(vals):
        _, allv = gather_points(vals)
        cov = 0.0
        if rank == 0:
            mean = allv.mean()
            std = math.sqrt(np.mean((allv - mean) ** 2))
            cov = std / abs(mean) if mean > 0 else 0.0
        return comm.bcast(cov, root=0)

    def row(inc, reac, wall):
        top_f = gsum(reac[top_y].sum())
        bot_f = gsum(reac[bot_y].sum())
        force = -top_f
        sa = force / W
        e, s = st["strain"], st["stress"]
        return {"increment": st["increments"], "axial_strain": st["axial"],
                "deviatoric_stress": 0.5 * (sa - p0), "mean_stress": 0.5 * (sa + p0),
                "volumetric_strain": gp_average(-(e[:, 0] + e[:, 1])), "platen_force": force,
                "bottom_force": bot_f, "mean_gp_axial_stress": -gp_average(s[:, 1]),
                "mean_gp_lateral_stress": -gp_average(s[:, 0]),
                "iterations": inc["iterations"] if inc else 0,
                "cutbacks": inc["cutbacks"] if inc else 0,
                "dem_steps": inc["dem_steps"] if inc else 0.0,
                "residual": inc["residuals"][-1] if inc else residual(st["stress"])[2],
                "cov_deq": cov_of(deq(inc["dstrain"])) if inc else 0.0,
                "cov_deq_window": float("nan"), "wall_s": wall,
                "material_s": inc["material_s"] if inc else 0.0,
                "ellipticity_lost_fraction": float("nan"),
                "ellipticity_median_ratio": float("nan"),
                "ellipticity_band_inclination_deg": float("nan"),
                "residual_history": ";".join(rust_3e(x) for x in inc["residuals"]) if inc else ""}

    def probe_ellipticity(inc, rw):
        """The Rust host's loss-of-ellipticity probe (examples/biaxial/src/ellipticity.rs): central
        differences about each point's last increment (6 batch calls), then revert."""
        ds_ = inc["dstrain"]
        h = np.maximum(O["ellipticity_probe"] * np.abs(ds_).max(axis=1), 1e-7)
        d = np.zeros((npts, 3, 3))
        err = None
        try:
            for k in range(3):
                plus, minus = ds_.copy(), ds_.copy()
                plus[:, k] += h
                minus[:, k] -= h
                sp = batch(plus).stress
                sm = batch(minus).stress
                d[:, :, k] = (sp - sm) / (2 * h[:, None])
        except MatError as e:
            err = e
        t0 = time.perf_counter()
        model.revert_batch(points)
        timers["material_s"] += time.perf_counter() - t0
        if err is not None:
            if rank == 0:
                print(f"warning: increment {st['increments']}: ellipticity probe failed: {err}",
                      file=sys.stderr)
            return
        ratio = np.empty(npts)
        incl = np.empty(npts)
        for g in range(npts):
            m_ = gm.critical_band(d[g])
            ref = gm.critical_band(st["tangent"][g].reshape(3, 3))
            ratio[g], incl[g] = m_[0] / ref[0], m_[2]
        _, allr = gather_points(np.stack([ratio, incl], axis=1))
        vals = None
        if rank == 0:
            r_, a_ = allr[:, 0], allr[:, 1]

            def median(x):
                x = np.sort(x)
                return float(x[len(x) // 2]) if len(x) else float("nan")
            vals = (float(np.mean(r_ <= 0)), median(r_), median(a_[r_ <= 0]))
        vals = comm.bcast(vals, root=0)
        rw["ellipticity_lost_fraction"], rw["ellipticity_median_ratio"], \
            rw["ellipticity_band_inclination_deg"] = vals

    # point-wise history (the cross-host tests compare stresses point by point)
    gp_hist = []

    def record_points():
        ids, s = gather_points(st["stress"])
        if rank == 0:
            gp_hist.append((st["increments"], st["axial"], ids, s))

    # ParaView series: displacement (P1), eps_q and Fa (cell averages of the Gauss points, DG0)
    xdmf = None
    if O["vtu"] and not args.no_output_fields:
        DG0 = fem.functionspace(msh, ("DG", 0))
        u_out = fem.Function(V, name="displacement")
        eq_out = fem.Function(DG0, name="eps_q")
        fa_out = fem.Function(DG0, name="Fa")
        xdmf = dolfinx.io.XDMFFile(comm, str(out / "biaxial.xdmf"), "w")
        xdmf.write_mesh(msh)

    def save_fields():
        if xdmf is None:
            return
        u_out.x.array[:nown] = st["u"]
        u_out.x.scatter_forward()
        eq_out.x.array[:ncell] = deq(st["strain"]).reshape(ncell, 4).mean(axis=1)
        eq_out.x.scatter_forward()
        xdmf.write_function(u_out, st["axial"])
        xdmf.write_function(eq_out, st["axial"])
        if k_fa is not None:
            fa_out.x.array[:ncell] = states()[:, k_fa].reshape(ncell, 4).mean(axis=1)
            fa_out.x.scatter_forward()
            xdmf.write_function(fa_out, st["axial"])

    setup_s = time.perf_counter() - t_setup
    rows = [row(None, residual(st["stress"])[1], 0.0)]
    record_points()
    save_fields()
    if rank == 0:
        write_csv(out / "curve.csv", rows)
    target = L["axial_strain"]
    failure = None
    t_loop = time.perf_counter()
    while st["axial"] < target * (1.0 - 1e-12):
        t0 = time.perf_counter()
        try:
            inc = step(target)
        except RuntimeError as e:
            failure = str(e)
            break
        except MatError as e:
            failure = str(e)
            break
        rw = row(inc, inc["reac"], time.perf_counter() - t0)
        ev_n = O["ellipticity_every"]
        if ev_n > 0 and st["increments"] % ev_n == 0:
            tp = time.perf_counter()
            probe_ellipticity(inc, rw)
            timers.setdefault("ellipticity_probe_s", 0.0)
            timers["ellipticity_probe_s"] += time.perf_counter() - tp
        rows.append(rw)
        record_points()
        if st["increments"] % O["save_every"] == 0 or st["axial"] >= target * (1 - 1e-12):
            save_fields()
        if rank == 0:
            write_csv(out / "curve.csv", rows)
            if not args.quiet:
                print(f"inc {st['increments']:3d}  ea {100 * st['axial']:.3f} %  it "
                      f"{inc['iterations']:2d} (total {st['newton_iterations']})  cut "
                      f"{st['cutbacks']}  |r| {inc['residuals'][-1]:.1e}  q "
                      f"{rw['deviatoric_stress'] / 1e3:.1f} kPa  {rw['wall_s']:.2f} s",
                      flush=True)
    loop_s = time.perf_counter() - t_loop
    if xdmf is not None:
        xdmf.close()

    # gathered final fields (rank 0): nodes, Gauss points
    ux = comm.gather((dofx, st["u"].reshape(-1, 2)), root=0)
    ids, gdata = gather_points(np.concatenate(
        [xgp, st["strain"], st["stress"], wgp[:, None]], axis=1))
    mat_all = comm.allreduce(timers["material_s"], op=MPI.MAX)
    timers_max = {k: comm.allreduce(v, op=MPI.MAX) for k, v in timers.items()}
    wall = time.perf_counter() - t_start
    if rank != 0:
        return 0 if failure is None else 1
    nodes = np.concatenate([a for a, _ in ux])
    uu = np.concatenate([b for _, b in ux])
    i_ = np.rint(nodes[:, 0] / W * nx).astype(int)
    j_ = np.rint(nodes[:, 1] / H * ny).astype(int)
    nid = j_ * (nx + 1) + i_
    o = np.argsort(nid)
    with open(out / "nodes.csv", "w") as f:
        f.write("node,x,y,ux,uy\n")
        for k in o:
            f.write(f"{nid[k]}," + ",".join(repr(float(x)) for x in (
                nodes[k, 0], nodes[k, 1], uu[k, 0], uu[k, 1])) + "\n")
    with open(out / "gauss_points.csv", "w") as f:
        f.write("point,element,gp,x,y,strain_xx,strain_yy,strain_xy,stress_xx,stress_yy,"
                "stress_xy,weight\n")
        for k, p in enumerate(ids):
            f.write(f"{p},{p // 4},{p % 4}," + ",".join(repr(float(x)) for x in gdata[k]) + "\n")
    with open(out / "gp_stress_history.csv", "w") as f:
        f.write("increment,axial_strain,point,stress_xx,stress_yy,stress_xy\n")
        for incn, ax, pid, s in gp_hist:
            for k in range(len(pid)):
                f.write(f"{incn},{float(ax)!r},{pid[k]}," + ",".join(
                    repr(float(x)) for x in s[k]) + "\n")
    qs = [r["deviatoric_stress"] for r in rows]
    kp = int(np.argmax(qs))
    ell = next((r for r in rows if r["ellipticity_lost_fraction"] >= 0.5), None)
    if O["pictures"] and not args.no_output_fields:
        try:
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
            ea = [100 * r["axial_strain"] for r in rows]
            fig, ax1 = plt.subplots(figsize=(6, 4))
            ax1.plot(ea, [q / 1e3 for q in qs], "k-o", ms=3, label="q")
            ax1.set_xlabel("axial strain (%)")
            ax1.set_ylabel("q (kPa)")
            ax2 = ax1.twinx()
            ax2.plot(ea, [100 * r["volumetric_strain"] for r in rows], "b--", label="εv")
            ax2.set_ylabel("volumetric strain (%, compression +)", color="b")
            ax1.set_title(f"{cfg['title']} (DOLFINx, {size} rank{'s' if size > 1 else ''})")
            fig.tight_layout()
            fig.savefig(out / "load_curve.png", dpi=110)
            plt.close(fig)
        except ImportError as e:
            print(f"warning: no load_curve.png ({e})", file=sys.stderr)
    summary = {
        "title": cfg["title"], "host": f"dolfinx {dolfinx.__version__}",
        "status": "completed" if failure is None else f"failed: {failure}",
        "library": f"{gm.library_path()} (grainmat {gm.version()}, ABI {gm.abi_version()})",
        "mesh": f"{nx}x{ny}", "gauss_points": 4 * nx * ny, "platens": B["platens"],
        "confining_pressure": p0, "axial_strain_final": st["axial"],
        "peak_deviatoric_stress": qs[kp], "axial_strain_at_peak": rows[kp]["axial_strain"],
        "final_deviatoric_stress": qs[-1], "increments": st["increments"],
        "newton_iterations": st["newton_iterations"],
        "newton_iterations_per_increment": st["newton_iterations"] / max(st["increments"], 1),
        "cutbacks": st["cutbacks"], "accepted_unconverged": st["accepted_unconverged"],
        "accept_tolerance": S["accept_tolerance"], "footprint_ratio": rho,
        "footprint_ratio_unrounded": rho_raw, "accept_tolerance_effective": accept_tol,
        "rve_updates": int(st["rve_updates"]), "dem_steps": st["dem_steps"],
        "dem_steps_per_rve_update": st["dem_steps"] / max(st["rve_updates"], 1),
        "wall_s": wall, "material_s": mat_all, "fem_and_output_s": wall - mat_all,
        "material_fraction": mat_all / max(wall, 1e-12),
        "material_wall_s_per_rve_update": mat_all / max(st["rve_updates"], 1),
        "ellipticity_loss_axial_strain": ell["axial_strain"] if ell else None,
        "ellipticity_band_inclination_deg": ell["ellipticity_band_inclination_deg"] if ell
        else None,
        "ellipticity_probe_s": timers_max.get("ellipticity_probe_s", 0.0),
        "ranks": size, "threads_per_rank": threads,
        # the distinct orders of a cell's quadrature points met (DOLFINx point of Rust GP 0..3)
        "quadrature_point_orders": [list(o_) for o_ in orders],
        "setup_s": setup_s, "loop_s": loop_s,
        "assembly_s": timers_max["assembly_s"], "solve_s": timers_max["solve_s"],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
    if failure is not None:
        print(f"error: run failed ({out}): {failure}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
