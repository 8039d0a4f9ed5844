#!/usr/bin/env python3
"""Turn a biaxial preset TOML (examples/biaxial/presets/*.toml, the Rust host's scene format)
into the two files examples/freefem/biaxial.edp reads from its working folder:

  problem.idp    FreeFEM declarations of the mesh, boundary, loading, solver and output settings
  material.json  the material scene handed verbatim to gm_model_new (with solver.tangent applied,
                 as the Rust host does)

Defaults are the Rust host's (examples/biaxial/src/scene.rs). Keys the FreeFEM host cannot honour
are refused, so that one preset file defines one problem for every host.

usage: preset2idp.py SCENE.toml OUTDIR [p1|p1x|p2|p2-7]

The last argument is the FreeFEM host's element: p1 (the default), P1 triangles (2 per cell)
with the 1-point rule qf1pT (FEQF1), p1x, P1 triangles 4 per cell (each cell cut by both
diagonals, a vertex at its centre: the criss-cross mesh) with qf1pT, p2, P2 triangles with the
3-point rule qf2pT (FEQF2), or p2-7, P2 triangles with the 7-point rule qf5pT (FEQF5).
"""
import json
import math
import os
import sys
import tomllib

from footprint import q1_reference

KNOWN = {
    "title": None,
    "mesh": {"nx", "ny", "width", "height", "element"},
    "boundary": {"platens", "confining_pressure"},
    "loading": {"axial_strain", "increment", "min_increment"},
    "solver": {
        "tangent", "method", "tolerance", "accept_tolerance", "stagnation", "max_iterations",
        "line_search", "cutback_factor", "grow_after", "growth_factor", "force_cutbacks",
        "branch_switch", "branch_mode", "branch_switch_fraction",
    },
    "output": {
        "save_every", "vtu", "pictures", "checkpoint", "ellipticity_every", "ellipticity_probe",
        "snapshots",
    },
    "analysis": {"localization_cov", "localization_persist", "localization_window", "band_fraction"},
    "material": None,
}


# element: (displacement space, quadrature-point element, quadrature formula, points per
# triangle, triangles per cell, description)
ELEMENTS = {
    "p2": ("P2", "FEQF2", "qf2pT", 3, 2, "P2 triangles, 2 per cell, 3 points each, qf2pT (FEQF2)"),
    "p1": ("P1", "FEQF1", "qf1pT", 1, 2, "P1 triangles, 2 per cell, 1 point each, qf1pT (FEQF1)"),
    "p1x": (
        "P1",
        "FEQF1",
        "qf1pT",
        1,
        4,
        "P1 triangles, 4 per cell (criss-cross: both diagonals, a centre vertex), 1 point each, qf1pT (FEQF1)",
    ),
    "p2-7": ("P2", "FEQF5", "qf5pT", 7, 2, "P2 triangles, 2 per cell, 7 points each, qf5pT (FEQF5)"),
}


def fail(msg):
    sys.exit(f"preset2idp: {msg}")


def ff_real(x):
    x = float(x)
    if not math.isfinite(x):
        fail(f"non-finite number {x}")
    return repr(x)


def ff_string(s):
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"') + '"'


def main():
    if len(sys.argv) not in (3, 4):
        fail("usage: preset2idp.py SCENE.toml OUTDIR [p1|p1x|p2|p2-7]")
    element = sys.argv[3] if len(sys.argv) == 4 else "p1"
    if element not in ELEMENTS:
        fail(f"element '{element}' (p1, p1x, p2 or p2-7)")
    fev, feq, qft, npt, tri_per_cell, element_name = ELEMENTS[element]
    with open(sys.argv[1], "rb") as f:
        scene = tomllib.load(f)
    for k, v in scene.items():
        if k not in KNOWN:
            fail(f"unknown key '{k}'")
        if isinstance(KNOWN[k], set):
            for kk in v:
                if kk not in KNOWN[k]:
                    fail(f"unknown key '{k}.{kk}'")
    for need in ("mesh", "boundary", "loading", "material"):
        if need not in scene:
            fail(f"missing table [{need}]")
    mesh, bnd, load = scene["mesh"], scene["boundary"], scene["loading"]
    sol, out = scene.get("solver", {}), scene.get("output", {})
    if mesh.get("element", "full") != "full":
        fail("mesh.element = 'bbar' is a Q1 formulation; the FreeFEM host uses triangles")
    if sol.get("branch_switch", 0.0) != 0.0:
        fail("solver.branch_switch is not implemented by the FreeFEM host")
    if sol.get("force_cutbacks", 0) != 0:
        fail("solver.force_cutbacks is not implemented by the FreeFEM host")
    method = sol.get("method", "newton")
    if method not in ("newton", "broyden"):
        fail(f"solver.method '{method}'")
    platens = bnd.get("platens", "smooth")
    if platens not in ("smooth", "rough"):
        fail(f"boundary.platens '{platens}'")
    tangent = sol.get("tangent")
    if tangent is not None and tangent not in ("elastic", "consistent", "secant"):
        fail(f"solver.tangent '{tangent}'")

    if out.get("ellipticity_every", 0):
        print(
            "preset2idp: note: output.ellipticity_every is a post-processing probe of the Rust host "
            "(the run is bitwise unchanged by it); the FreeFEM host does not probe, its columns are NaN",
            file=sys.stderr,
        )
    material = dict(scene["material"])
    if tangent is not None:
        material["tangent"] = tangent

    fp_q1 = q1_reference(int(mesh["nx"]), int(mesh["ny"]), float(mesh.get("width", 0.1)),
                         float(mesh.get("height", 0.2)), platens == "rough")
    lines = [
        "// generated by examples/freefem/preset2idp.py from " + sys.argv[1],
        f"string title = {ff_string(scene.get('title', ''))};",
        f"string titleJson = {ff_string(json.dumps(scene.get('title', '')))};",
        f"macro FEV {fev} //",
        f"macro FEQ {feq} //",
        f"macro QFT {qft} //",
        f"int npt = {npt};",
        f"int triPerCell = {tri_per_cell};",
        f"string elementName = {ff_string(element_name)};",
        f"int nx = {int(mesh['nx'])};",
        f"int ny = {int(mesh['ny'])};",
        f"real W = {ff_real(mesh.get('width', 0.1))};",
        f"real H = {ff_real(mesh.get('height', 0.2))};",
        f"int rough = {1 if platens == 'rough' else 0};",
        f"real p0 = {ff_real(bnd['confining_pressure'])};",
        f"real axialFinal = {ff_real(load['axial_strain'])};",
        f"real nominalIncrement = {ff_real(load['increment'])};",
        f"real minIncrement = {ff_real(load.get('min_increment', 1e-7))};",
        f"int broyden = {1 if method == 'broyden' else 0};",
        f"real tolerance = {ff_real(sol.get('tolerance', 1e-4))};",
        f"real acceptTolerance = {ff_real(sol.get('accept_tolerance', 0.0))};",
        "// the acceptance rule's Q1 reference (docs/hosts.md; examples/freefem/footprint.py):",
        "// per unit Voigt stress, the largest free-dof footprint of a Q1 Gauss point over |F(-I)|",
        "real[int] fpQ1 = [" + ", ".join(ff_real(v) for v in fp_q1) + "];",
        f"int stagnation = {int(sol.get('stagnation', 0))};",
        f"int maxIterations = {int(sol.get('max_iterations', 15))};",
        f"int lineSearch = {int(sol.get('line_search', 2))};",
        f"real cutbackFactor = {ff_real(sol.get('cutback_factor', 0.5))};",
        f"int growAfter = {int(sol.get('grow_after', 3))};",
        f"real growthFactor = {ff_real(sol.get('growth_factor', 2.0))};",
        f"int saveEvery = {int(out.get('save_every', 10))};",
        f"int writeVtk = {1 if out.get('vtu', True) else 0};",
        f"int ellipticityEvery = {int(out.get('ellipticity_every', 0))};",
        'string materialFile = "material.json";',
        "",
    ]
    os.makedirs(sys.argv[2], exist_ok=True)
    with open(os.path.join(sys.argv[2], "problem.idp"), "w") as f:
        f.write("\n".join(lines))
    with open(os.path.join(sys.argv[2], "material.json"), "w") as f:
        json.dump(material, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
