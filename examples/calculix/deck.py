#!/usr/bin/env python3
"""Write the CalculiX deck of the biaxial test from a grainmat preset (the Rust host's TOML).

    python3 examples/calculix/deck.py PRESET OUTDIR [--axial-strain X] [--increment D]
                                      [--max-increment D] [--points N]

PRESET is a preset name (examples/biaxial/presets/NAME.toml) or a path to a scene TOML. One
preset defines one problem for every host: mesh, platens, confining pressure, loading and the
material table are read from it; the material table is written unchanged (plus `tangent` from
`[solver] tangent`, as the Rust host does) to OUTDIR/material.json, the scene the UMAT shim loads
through GRAINMAT_SCENE. Writes OUTDIR/biaxial.inp, OUTDIR/material.json, OUTDIR/problem.json.

The deck: CPE4 plane-strain elements (ccx expands them to C3D8 with 2x2x2 Gauss points), node
and element numbering of the Rust host plus one (examples/biaxial/src/mesh.rs), bottom nodes fixed
vertically, top nodes driven by -axial_strain*H (ramped over the step), smooth platens (one
bottom node fixed horizontally: the centre one, or the left one for odd nx) or rough (top and
bottom fixed horizontally), the confining pressure as a face pressure on both lateral edges,
held at its full value from the start (it balances the initial stress of the material), and one
*STATIC step with automatic incrementation whose nominal increment is the preset's.
"""
import argparse
import json
import pathlib
import sys
import tomllib

HERE = pathlib.Path(__file__).resolve().parent
PRESETS = HERE.parent / "biaxial" / "presets"
DEPVAR = {"linear_elastic": 5, "drucker_prager": 7, "dem_rve": 20}


def num(v):
    """A number as ccx reads it: fields of at most 20 characters (shortest repr when it fits)."""
    r = repr(float(v))
    return r if len(r) <= 20 else f"{float(v):.13g}"


def prints(out):
    """The output requests dat2csv.py reads (biaxial.dat, every increment)."""
    out += ["*NODE PRINT, NSET=TOP, TOTALS=ONLY", "RF", "*NODE PRINT, NSET=BOTTOM, TOTALS=ONLY",
            "RF", "*NODE PRINT, NSET=NALL", "U", "*EL PRINT, ELSET=EALL", "S, E, SDV"]


def load_preset(name):
    p = pathlib.Path(name)
    if not p.suffix:
        p = PRESETS / f"{name}.toml"
    with open(p, "rb") as f:
        return tomllib.load(f), p


def props_of(law):
    """*USER MATERIAL constants: the PROPS convention of the shim (used only without a scene)."""
    kind = law["kind"]
    if kind == "linear_elastic":
        return [law["young"], law["poisson"]]
    if kind == "drucker_prager":
        return [law["young"], law["poisson"], law["friction_angle"], law["dilation_angle"],
                law["cohesion"], law.get("hardening", 0.0)]
    return [0.0]  # dem_rve: the scene file is the model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("out")
    ap.add_argument("--axial-strain", type=float, help="final axial strain (default: the preset's)")
    ap.add_argument("--increment", type=float, help="first axial strain increment (default: the preset's)")
    ap.add_argument("--max-increment", type=float,
                    help="largest axial strain increment ccx may grow to (default: --increment)")
    a = ap.parse_args(argv)

    scene, path = load_preset(a.preset)
    mesh, bnd, load = scene["mesh"], scene["boundary"], scene["loading"]
    nx, ny = mesh["nx"], mesh["ny"]
    w, h = mesh.get("width", 0.1), mesh.get("height", 0.2)
    if mesh.get("element", "full") != "full":
        sys.exit("deck.py: only [mesh] element = \"full\" (CPE4) is mapped to CalculiX")
    platens = bnd.get("platens", "smooth")
    p0 = bnd["confining_pressure"]
    eps = a.axial_strain if a.axial_strain is not None else load["axial_strain"]
    inc = a.increment if a.increment is not None else load["increment"]
    inc_max = a.max_increment if a.max_increment is not None else inc
    inc_min = min(load.get("min_increment", 1e-7), inc)

    material = dict(scene["material"])
    tangent = scene.get("solver", {}).get("tangent")
    if tangent:
        material["tangent"] = tangent
    law = material["law"]

    node = lambda i, j: j * (nx + 1) + i + 1  # noqa: E731  (1-based ids of mesh.rs)
    out = []
    out.append("*HEADING")
    out.append(f"grainmat biaxial test, preset {path.stem}: {scene.get('title', '')}")
    out.append("*NODE, NSET=NALL")
    for j in range(ny + 1):
        for i in range(nx + 1):
            out.append(f"{node(i, j)}, {num(w * i / nx)}, {num(h * j / ny)}, 0.0")
    out.append("*ELEMENT, TYPE=CPE4, ELSET=EALL")
    for j in range(ny):
        for i in range(nx):
            e = j * nx + i + 1
            out.append(f"{e}, {node(i, j)}, {node(i + 1, j)}, {node(i + 1, j + 1)}, {node(i, j + 1)}")

    def nset(name, ids):
        out.append(f"*NSET, NSET={name}")
        for k in range(0, len(ids), 8):
            out.append(", ".join(str(n) for n in ids[k:k + 8]))

    def elset(name, ids):
        out.append(f"*ELSET, ELSET={name}")
        for k in range(0, len(ids), 8):
            out.append(", ".join(str(n) for n in ids[k:k + 8]))

    bottom = [node(i, 0) for i in range(nx + 1)]
    top = [node(i, ny) for i in range(nx + 1)]
    nset("BOTTOM", bottom)
    nset("TOP", top)
    if platens == "smooth":
        nset("FIXX", [node(nx // 2 if nx % 2 == 0 else 0, 0)])
    else:
        nset("FIXX", bottom + top)
    elset("LEFT", [j * nx + 1 for j in range(ny)])
    elset("RIGHT", [j * nx + nx for j in range(ny)])

    mat = "@ABAQUS_GRAINMAT"
    props = props_of(law)
    out.append(f"*MATERIAL, NAME={mat}")
    out.append(f"*USER MATERIAL, CONSTANTS={len(props)}")
    for k in range(0, len(props), 8):
        out.append(", ".join(num(v) for v in props[k:k + 8]))
    out.append("*DEPVAR")
    out.append(str(DEPVAR[law["kind"]]))
    out.append(f"*SOLID SECTION, ELSET=EALL, MATERIAL={mat}")
    out.append("1.0")  # thickness: forces are N per m, as the Rust host's
    out.append("*AMPLITUDE, NAME=HELD")
    out.append("0.0, 1.0, 1.0, 1.0")
    out.append("*BOUNDARY")
    out.append("BOTTOM, 2, 2, 0.0")
    out.append("FIXX, 1, 1, 0.0")
    # Step 1 holds the confinement at zero displacement: the material's initial stress balances
    # it, so ccx converges at once and prints the initial state (row 0 of curve.csv). Loading the
    # sample in the first step instead would make ccx's linearized first iteration (static step,
    # prescribed displacements changing) predict the confinement as a fresh load, a lateral
    # strain of about -p0/E, which a DEM RVE with a small soft_increment refuses (PNEWDT).
    out.append("*STEP")
    out.append("*STATIC")
    out.append("1.0, 1.0")
    out.append("*BOUNDARY")
    out.append("TOP, 2, 2, 0.0")
    out.append("*DLOAD, AMPLITUDE=HELD")
    out.append(f"LEFT, P4, {num(p0)}")
    out.append(f"RIGHT, P2, {num(p0)}")
    prints(out)
    out.append("*END STEP")
    out.append("*STEP, INC=100000")  # step 2: the axial loading
    out.append("*STATIC")
    out.append(f"{num(inc / eps)}, 1.0, {num(inc_min / eps)}, {num(inc_max / eps)}")
    # Convergence: residual below 1e-9 of the average force for the closed-form laws (tighter
    # than the default 5e-3, so the hosts' answers can be compared to 1e-6 and better); the
    # DEM's noise floor needs the default-like looseness of the Rust host's accept_tolerance.
    if law["kind"] == "dem_rve":
        tol = scene.get("solver", {}).get("accept_tolerance", 1e-2)
        out.append("*CONTROLS, PARAMETERS=FIELD")
        out.append(f"{num(tol)}, 1.0, , , {num(tol)}, , 1.0")
    else:
        out.append("*CONTROLS, PARAMETERS=FIELD")
        out.append("1e-9, , , , 1e-9")
        # ccx symmetrizes DDSDDE (umat_abaqus.f), so a non-associative law converges linearly:
        # let it iterate (up to 60) instead of cutting increments back for a slow rate, so that
        # it takes the preset's increments, as the Rust host does.
        out.append("*CONTROLS, PARAMETERS=TIME INCREMENTATION")
        out.append("50, 50, 9, 60, 60, 4, , 5")
    out.append("*BOUNDARY")
    out.append(f"TOP, 2, 2, {num(-eps * h)}")
    prints(out)
    out.append("*END STEP")

    d = pathlib.Path(a.out)
    d.mkdir(parents=True, exist_ok=True)
    (d / "biaxial.inp").write_text("\n".join(out) + "\n")
    (d / "material.json").write_text(json.dumps(material, indent=1) + "\n")
    problem = {"preset": str(path), "nx": nx, "ny": ny, "width": w, "height": h,
               "platens": platens, "confining_pressure": p0, "axial_strain": eps,
               "increment": inc, "max_increment": inc_max, "law": law["kind"],
               "state_names_count": DEPVAR[law["kind"]]}
    (d / "problem.json").write_text(json.dumps(problem, indent=1) + "\n")


if __name__ == "__main__":
    main()
