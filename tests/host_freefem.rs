//! Cross-host consistency: the FreeFEM host (examples/freefem/biaxial.edp through the plugin
//! bindings/freefem/grainmat.cpp) against the exact homogeneous solution and the Rust Q1 host
//! (examples/biaxial, run in-process through the same dlopen layer), from the SAME scene files;
//! and bad input through the FreeFEM plugin. Runs the real FreeFEM: without its set-up
//! (`bash scripts/setup.sh`) each test prints a loud SKIPPED message and returns, unless the
//! environment variable CI is set, in which case it fails.
#![allow(
    dead_code,
    clippy::needless_range_loop,
    clippy::neg_cmp_op_on_partial_ord
)]

use biaxial::testing::*;

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Whether FreeFEM and the plugin are set up; prints the loud skip (or panics under CI).
fn freefem_ready(test: &str) -> bool {
    let plugin = repo().join("target/freefem/grainmat.so");
    let on_path = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join("FreeFem++").is_file()))
        .unwrap_or(false);
    let why = if !on_path {
        Some("FreeFem++ is not on PATH".to_string())
    } else if !plugin.is_file() {
        Some(format!("{} is missing", plugin.display()))
    } else {
        None
    };
    match why {
        None => true,
        Some(w) => {
            let msg =
                format!("{test}: SKIPPED (FreeFEM not set up: {w}; run bash scripts/setup.sh)");
            if std::env::var_os("CI").is_some() {
                panic!("{msg} -- CI is set, so this is a failure");
            }
            // straight to the stderr handle: libtest captures eprintln! of passing tests
            use std::io::Write as _;
            let bar = "!".repeat(msg.len() + 8);
            let _ = writeln!(std::io::stderr(), "\n{bar}\n!!! {msg} !!!\n{bar}\n");
            false
        }
    }
}

/// The folder of the libgrainmat.so this test uses (FreeFEM's plugin is pointed at it).
fn lib_dir() -> PathBuf {
    lib_path().parent().unwrap().to_path_buf()
}

/// Run examples/freefem/run.sh on a scene file with its default element (P1); panics with the
/// log on failure.
fn run_freefem(scene: &Path, out: &Path) {
    run_freefem_element(scene, out, "p1")
}

/// Run examples/freefem/run.sh on a scene file with an element (`p1`, `p1x`, `p2` or `p2-7`).
fn run_freefem_element(scene: &Path, out: &Path, element: &str) {
    let o = Command::new("bash")
        .arg(repo().join("examples/freefem/run.sh"))
        .arg(scene)
        .arg("--out")
        .arg(out)
        .arg("--element")
        .arg(element)
        .env("GRAINMAT_LIB_DIR", lib_dir())
        .output()
        .expect("bash");
    assert!(
        o.status.success(),
        "FreeFEM host failed on {}:\n{}\n{}",
        scene.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Run a FreeFEM script in a folder (examples/freefem/run-edp.sh): exit status and stdout+stderr.
fn run_edp(script: &Path, dir: &Path) -> (std::process::ExitStatus, String) {
    let o = Command::new("bash")
        .arg(repo().join("examples/freefem/run-edp.sh"))
        .arg(script)
        .arg(dir)
        .env("GRAINMAT_LIB_DIR", lib_dir())
        .output()
        .expect("bash");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status, text)
}

/// A CSV file as rows of column name -> text.
fn read_csv(path: &Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

fn num(row: &HashMap<String, String>, key: &str) -> f64 {
    row[key]
        .parse()
        .unwrap_or_else(|_| panic!("column {key}: '{}'", row[key]))
}

/// Write a scene text into the test's folder (the one file both hosts read).
fn scene_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn rust_host(text: &str, name: &str) -> run::RunResult {
    run::run(text, &opts(name)).expect("Rust host run")
}

#[test]
fn elastic_homogeneous_matches_exact_solution_and_rust_host() {
    if !freefem_ready("elastic_homogeneous_matches_exact_solution_and_rust_host") {
        return;
    }
    let dir = tmp_dir("ff-elastic");
    let text = preset("elastic");
    let scene_path = scene_file(&dir, "elastic.toml", &text);
    let rs = rust_host(&text, "ff-elastic-rust");
    // the elements of the FreeFEM host: P1 with 1 point per triangle, 2 triangles per cell
    // (`p1`) or 4 (`p1x`, the criss-cross mesh), P2 with 3 points per triangle
    for (element, npt, tpc) in [("p1", 1usize, 2usize), ("p1x", 1, 4), ("p2", 3, 2)] {
        let ff = dir.join(format!("freefem-{element}"));
        run_freefem_element(&scene_path, &ff, element);
        check_elastic(&ff, &rs, element, npt, tpc);
    }
    done(&["ff-elastic", "ff-elastic-rust"]);
}

/// The elastic run of the FreeFEM host in `ff` against the exact solution and the Rust host
/// (`npt` points per triangle, `tpc` triangles per cell).
fn check_elastic(ff: &Path, rs: &run::RunResult, element: &str, npt: usize, tpc: usize) {
    // The exact homogeneous plane-strain solution (smooth platens, bottom-centre node fixed).
    let (e, nu, p0, w, h, ea) = (1.0e8, 0.3, 3.0e5, 0.1, 0.2, 0.01);
    let exx = nu / (1.0 - nu) * ea;
    let syy = -p0 - e * ea / (1.0 - nu * nu);
    let umax = ea * h;

    let disp = read_csv(&ff.join("displacement.csv"));
    // the vertices of the 6x10 grid, and with `p1x` the 60 cell centres after them
    let centres = if tpc == 4 { 60 } else { 0 };
    assert_eq!(disp.len(), 7 * 11 + centres, "vertices");
    let mut worst_exact: f64 = 0.0;
    let mut worst_rust: f64 = 0.0;
    for (v, row) in disp.iter().enumerate() {
        let (x, y) = (num(row, "x"), num(row, "y"));
        let (ux, uy) = (num(row, "ux"), num(row, "uy"));
        worst_exact = worst_exact
            .max((ux - exx * (x - 0.5 * w)).abs() / umax)
            .max((uy + ea * y).abs() / umax);
        // the grid's vertices: the Rust host's nodes, same numbering (row by row); a cell
        // centre: the Rust host's Q1 interpolation there, the mean of the cell's 4 nodes
        let (rx, ry) = if v < 77 {
            (rs.state.u[2 * v], rs.state.u[2 * v + 1])
        } else {
            let c = v - 77;
            let (i, j) = (c % 6, c / 6);
            assert!((x - (i as f64 + 0.5) * w / 6.0).abs() < 1e-12, "centre x");
            assert!((y - (j as f64 + 0.5) * h / 10.0).abs() < 1e-12, "centre y");
            let nodes = [
                j * 7 + i,
                j * 7 + i + 1,
                (j + 1) * 7 + i,
                (j + 1) * 7 + i + 1,
            ];
            let m = |k: usize| nodes.iter().map(|n| rs.state.u[2 * n + k]).sum::<f64>() / 4.0;
            (m(0), m(1))
        };
        worst_rust = worst_rust
            .max((ux - rx).abs() / umax)
            .max((uy - ry).abs() / umax);
    }
    eprintln!("elastic ({element}) displacements: vs exact {worst_exact:.2e}, vs Rust host {worst_rust:.2e} (relative to max |u|)");
    assert!(worst_exact <= 1e-10, "FreeFEM vs exact: {worst_exact:e}");
    assert!(worst_rust <= 1e-10, "FreeFEM vs Rust host: {worst_rust:e}");

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ff.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["points_per_triangle"], npt, "{summary}");
    assert_eq!(summary["triangles_per_cell"], tpc, "{summary}");
    check_footprint_ratio(&summary, element);
    let pts = read_csv(&ff.join("final_state.csv"));
    assert_eq!(
        pts.len(),
        tpc * npt * 60,
        "tpc triangles per cell, npt points each"
    );
    let (mut s_exact, mut s_rust): (f64, f64) = (0.0, 0.0);
    for (k, row) in pts.iter().enumerate() {
        let s = [num(row, "sxx"), num(row, "syy"), num(row, "sxy")];
        let ex = [-p0, syy, 0.0];
        assert_eq!(num(row, "triangle") as usize, k / npt);
        let cell = k / (tpc * npt);
        for i in 0..3 {
            s_exact = s_exact.max((s[i] - ex[i]).abs() / syy.abs());
            for g in 0..4 {
                s_rust = s_rust.max((s[i] - rs.state.stress[4 * cell + g][i]).abs() / syy.abs());
            }
        }
    }
    eprintln!("elastic ({element}) point stresses: vs exact {s_exact:.2e}, vs Rust host {s_rust:.2e} (relative to |σyy|)");
    assert!(s_exact <= 1e-10, "stress vs exact: {s_exact:e}");
    assert!(s_rust <= 1e-10, "stress vs Rust host: {s_rust:e}");

    // The load curve, increment by increment.
    let curve = read_csv(&ff.join("curve.csv"));
    assert_eq!(curve.len(), rs.rows.len());
    for (a, b) in curve.iter().zip(&rs.rows) {
        assert_eq!(num(a, "increment") as usize, b.increment);
        let f = num(a, "platen_force_N_per_m");
        assert!((f - b.platen_force).abs() <= 1e-10 * b.platen_force.abs());
        assert!((num(a, "axial_strain") - b.axial_strain).abs() <= 1e-12);
    }
    let last = curve.last().unwrap();
    let f_exact = -syy * w;
    assert!((num(last, "platen_force_N_per_m") - f_exact).abs() <= 1e-10 * f_exact);
    // the outputs of the issue are there
    for f in [
        "summary.json",
        "biaxial.pvd",
        "biaxial_5.vtu",
        "load_curve.png",
    ] {
        assert!(ff.join(f).is_file(), "missing {f}");
    }
    assert_eq!(summary["status"], "completed");
    assert_eq!(summary["increments"], 5);
}

/// The footprint ratios of examples/freefem/footprint.py (closed form) on a grid: `--rho`
/// (the FreeFEM elements, JSON) or `q1_reference` (the Q1 footprints).
fn footprint_py(code: &str) -> serde_json::Value {
    let o = Command::new("python3")
        .arg("-c")
        .arg(format!(
            "import sys, json; sys.path.insert(0, sys.argv[1]); import footprint; print(json.dumps({code}))"
        ))
        .arg(repo().join("examples/freefem"))
        .output()
        .expect("python3");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The common acceptance rule (docs/hosts.md) on the 6 x 10 grid of the `elastic` and `fast`
/// presets: the ρ that biaxial.edp computed from FreeFEM's own assembly (in `summary`) equals
/// footprint.py's closed form of the same definition, and the one-point-jump footprints that
/// footprint.py measured for docs/host-freefem.md within 1 %; the rounded ρ scales
/// accept_tolerance.
fn check_footprint_ratio(summary: &serde_json::Value, element: &str) {
    let closed = footprint_py("footprint.rho_table(6, 10, 0.1, 0.2, False)");
    let raw = summary["footprint_ratio_unrounded"].as_f64().unwrap();
    let want = closed[element].as_f64().unwrap();
    assert!(
        (raw - want).abs() <= 1e-9 * want,
        "{element}: rho {raw} (FreeFEM) vs {want} (footprint.py)"
    );
    // footprint.py's table (a 40 kPa jump, largest ratio of the three stress components)
    let measured = match element {
        "p1" => 2.45,
        "p1x" => 2.12,
        "p2" => 2.81,
        _ => panic!("{element}"),
    };
    assert!(
        (raw / measured - 1.0).abs() <= 0.01,
        "{element}: rho {raw} vs the measured footprint ratio {measured}"
    );
    let rho = summary["footprint_ratio"].as_f64().unwrap();
    assert_eq!(
        rho,
        (100.0 * want).round() / 100.0,
        "{element}: rounded rho"
    );
    let acc = summary["accept_tolerance"].as_f64().unwrap();
    assert_eq!(
        summary["accept_tolerance_effective"].as_f64().unwrap(),
        acc * rho
    );
    eprintln!("{element}: footprint ratio rho = {rho} ({raw:.6}; footprint.py {want:.6})");
}

/// The Rust host's side of the rule, by the same routine (examples/biaxial/src/solver.rs): ρ = 1
/// exactly for Q1 and B-bar on the presets' meshes, so its runs are unchanged by the rule; its
/// Q1 footprints equal footprint.py's closed form (the Q1 reference FreeFEM is scaled against).
/// No FreeFEM needed.
#[test]
fn acceptance_rule_footprint_ratio_is_one_for_q1_and_matches_footprint_py() {
    for name in ["fast", "quick", "drucker-prager", "fine-imperfect"] {
        let mut sc = scene::Scene::from_toml(&preset(name)).unwrap();
        let fem = solver::Fem::new(&sc).unwrap();
        assert_eq!(solver::footprint_ratio(&fem, &sc).unwrap(), 1.0, "{name}");
        let m = &sc.mesh;
        let rough = sc.boundary.platens == scene::Platens::Rough;
        let py = footprint_py(&format!(
            "footprint.q1_reference({}, {}, {:?}, {:?}, {})",
            m.nx,
            m.ny,
            m.width,
            m.height,
            if rough { "True" } else { "False" }
        ));
        let rust = solver::footprint(&fem);
        for k in 0..3 {
            let p = py[k].as_f64().unwrap();
            assert!(
                (rust[k] - p).abs() <= 1e-12 * p,
                "{name} component {k}: Rust {} vs footprint.py {p}",
                rust[k]
            );
        }
        // B-bar: lower normal footprints, the same shear one, hence ρ = 1 too
        sc.mesh.element = q1::Formulation::Bbar;
        let fem_bbar = solver::Fem::new(&sc).unwrap();
        let bbar = solver::footprint(&fem_bbar);
        assert!(
            bbar[0] < rust[0] && bbar[1] < rust[1],
            "{name}: {bbar:?} vs {rust:?}"
        );
        assert_eq!(bbar[2], rust[2], "{name}: the shear row is Q1's");
        assert_eq!(
            solver::footprint_ratio(&fem_bbar, &sc).unwrap(),
            1.0,
            "{name} bbar"
        );
        eprintln!("{name}: Q1 footprints {rust:?} (footprint.py {py}), B-bar {bbar:?}: rho = 1");
    }
}

#[test]
fn drucker_prager_homogeneous_load_curve_matches_rust_host() {
    if !freefem_ready("drucker_prager_homogeneous_load_curve_matches_rust_host") {
        return;
    }
    let dir = tmp_dir("ff-dp");
    // the drucker-prager preset with smooth platens: a homogeneous plastic response
    let text = set(&preset("drucker-prager"), "platens", "\"smooth\"");
    let scene_path = scene_file(&dir, "drucker-prager-smooth.toml", &text);
    let rs = rust_host(&text, "ff-dp-rust");
    for element in ["p1", "p1x"] {
        let ff = dir.join(format!("freefem-{element}"));
        run_freefem_element(&scene_path, &ff, element);
        check_drucker_prager(&ff, &rs, element);
    }
    // the run is plastic (else this would only repeat the elastic test): the final platen force
    // is well below the elastic one, and Newton needed more than one iteration
    let elastic_force = (3.0e5 + 1.0e8 * 0.02 / (1.0 - 0.09)) * 0.1;
    assert!(rs.rows.last().unwrap().platen_force < 0.8 * elastic_force);
    assert!(rs.rows.iter().any(|r| r.iterations >= 3));
    done(&["ff-dp", "ff-dp-rust"]);
}

/// The homogeneous Drucker–Prager run of the FreeFEM host in `ff` against the Rust host's curve.
fn check_drucker_prager(ff: &Path, rs: &run::RunResult, element: &str) {
    let curve = read_csv(&ff.join("curve.csv"));
    assert_eq!(curve.len(), rs.rows.len(), "same increments");
    let mut worst: f64 = 0.0;
    for (a, b) in curve.iter().zip(&rs.rows) {
        assert_eq!(num(a, "increment") as usize, b.increment);
        assert!((num(a, "axial_strain") - b.axial_strain).abs() <= 1e-12);
        assert_eq!(
            num(a, "iterations") as usize,
            b.iterations,
            "Newton iterations"
        );
        let f = num(a, "platen_force_N_per_m");
        let q = num(a, "deviatoric_stress_Pa");
        let ev = num(a, "volumetric_strain");
        let rf = (f - b.platen_force).abs() / b.platen_force.abs();
        // q and εv relative to their scale over the run (q = 0 in row 0)
        let rq = (q - b.deviatoric_stress).abs() / rs.rows.last().unwrap().deviatoric_stress;
        let rv = (ev - b.volumetric_strain).abs()
            / rs.rows
                .iter()
                .map(|r| r.volumetric_strain.abs())
                .fold(0.0, f64::max);
        worst = worst.max(rf).max(rq).max(rv);
    }
    eprintln!("drucker_prager smooth platens ({element}): largest relative difference of force, q, εv over {} rows: {worst:.2e}", curve.len());
    assert!(worst <= 1e-8, "{element}: load curves differ by {worst:e}");
}

#[test]
fn dem_quick_identical_rves_agree_within_the_noise_until_localization() {
    if !freefem_ready("dem_quick_identical_rves_agree_within_the_noise_until_localization") {
        return;
    }
    let dir = tmp_dir("ff-quick");
    let text = preset("quick");
    let scene_path = scene_file(&dir, "quick.toml", &text);
    let rs = rust_host(&text, "ff-quick-rust");
    for element in ["p1", "p1x", "p2"] {
        let ff = dir.join(format!("freefem-{element}"));
        run_freefem_element(&scene_path, &ff, element);
        check_quick(&ff, &rs, element);
    }
    done(&["ff-quick", "ff-quick-rust"]);
}

/// The `quick` run of the FreeFEM host in `ff` (element `p1` or `p2`) against the Rust host.
fn check_quick(ff: &Path, rs: &run::RunResult, element: &str) {
    let curve = read_csv(&ff.join("curve.csv"));
    // Both hosts start from the same packing (identical RVEs at every point).
    let f0 = num(&curve[0], "platen_force_N_per_m");
    assert!((f0 - rs.rows[0].platen_force).abs() <= 1e-12 * f0);
    // The first increment: every point of both hosts follows one homogeneous strain path.
    // P1 has the Rust host's nodes, so Broyden's dot products over the nodal vectors, hence the
    // iterates, are the same to round-off, and so is the DEM trajectory (the step count ignores
    // last-bit changes of the increment). P2 adds the edge midpoints to those dot products, and
    // the criss-cross P1 mesh (`p1x`) the cell centres: their Broyden iterates from the third on
    // are other homogeneous trial strains, and the two converged solutions agree to the residual
    // each host accepted.
    let f1 = num(&curve[1], "platen_force_N_per_m");
    let d1 = (f1 - rs.rows[1].platen_force).abs() / rs.rows[1].platen_force;
    let res1 = num(&curve[1], "residual").max(rs.rows[1].residual);
    eprintln!(
        "quick ({element}): increment 1 platen force relative difference {d1:.2e} (accepted residual {res1:.2e})"
    );
    if element == "p1" {
        assert!(d1 <= 1e-9, "first increment differs by {d1:e}");
    } else {
        assert!(d1 <= res1, "first increment differs by {d1:e} > {res1:e}");
    }
    // Afterwards each host's field carries its own DEM noise (the CoV of Δεq over the points,
    // zero for an exactly homogeneous response); while both hosts are homogeneous to within
    // cov_deq < 1e-3 the platen forces must agree within the accepted relative residual of the
    // two solutions (the solver's own uncertainty at the DEM noise floor).
    eprintln!("inc  axial      dF/F       max_residual  cov_deq(ff)  cov_deq(rust)");
    let mut homogeneous = 0;
    let mut localized_at = None;
    let mut common_after = 0;
    for a in curve.iter().skip(1) {
        let ea = num(a, "axial_strain");
        // the Rust host's row at the same axial strain: every row while the sample is
        // homogeneous (no cut-back in either host); once it has localized a cut-back in one host
        // (none on `quick` today under accept_tolerance x rho) would shift the later load steps, and the rows at the common
        // strains are compared
        let Some(b) = rs
            .rows
            .iter()
            .find(|b| (ea - b.axial_strain).abs() <= 1e-12)
        else {
            assert!(
                localized_at.is_some(),
                "{element}: no Rust host row at εa = {ea} before localization (a cut-back)"
            );
            continue;
        };
        let rel = (num(a, "platen_force_N_per_m") - b.platen_force).abs() / b.platen_force;
        let res = num(a, "residual").max(b.residual);
        let (ca, cb) = (num(a, "cov_deq"), b.cov_deq);
        eprintln!(
            "{:3}  {ea:.4}  {rel:.3e}  {res:.3e}     {ca:.2e}     {cb:.2e}",
            b.increment
        );
        if localized_at.is_none() && ca.max(cb) >= 1e-3 {
            localized_at = Some(ea);
        }
        if localized_at.is_none() {
            homogeneous += 1;
            assert!(
                rel <= res,
                "increment {}: forces differ by {rel:e}, more than the residual {res:e}",
                b.increment
            );
        } else {
            // after the homogeneous phase the curves still stay close (same material, same
            // sample), but each host's own noise picks its inhomogeneous path
            assert!(rel <= 0.05, "increment {}: {rel:e}", b.increment);
            common_after += 1;
        }
    }
    eprintln!("quick ({element}): homogeneous for {homogeneous} increments; departs from {localized_at:?}; {common_after} common strains after");
    assert!(
        homogeneous >= 4,
        "the homogeneous phase must cover several increments"
    );
    assert!(
        common_after >= 2,
        "the curves are compared after localization too"
    );
    let last = curve.last().unwrap();
    assert!(
        (num(last, "axial_strain") - 0.01).abs() <= 1e-12,
        "{element}: ran to 1 %"
    );
}

#[test]
fn stagnation_diagnostics_locate_the_residual_and_the_jumping_points() {
    if !freefem_ready("stagnation_diagnostics_locate_the_residual_and_the_jumping_points") {
        return;
    }
    // `quick` to 0.3 % with a tolerance the DEM noise floor does not let the iterations reach
    // (only an exactly homogeneous increment may): every other increment ends unconverged and is
    // accepted under accept_tolerance, with one stagnation.csv row each
    let dir = tmp_dir("ff-stag");
    let text = set(
        &set(&preset("quick"), "tolerance", "1e-12"),
        "axial_strain",
        "0.003",
    );
    let scene_path = scene_file(&dir, "quick-stagnating.toml", &text);
    let ff = dir.join("freefem");
    run_freefem(&scene_path, &ff);
    let curve = read_csv(&ff.join("curve.csv"));
    let stag = read_csv(&ff.join("stagnation.csv"));
    assert_eq!(curve.len(), 4, "three increments, no cut-back");
    let unconverged: Vec<_> = curve[1..]
        .iter()
        .filter(|r| num(r, "residual") >= 1e-12)
        .collect();
    assert!(unconverged.len() >= 2, "the DEM noise floor is above 1e-12");
    assert_eq!(
        stag.len(),
        unconverged.len(),
        "one row per unconverged increment"
    );
    let n_points = 2 * 2 * 4; // quick: 2 x 4 cells, P1: one point per triangle
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ff.join("summary.json")).unwrap()).unwrap();
    let accept = summary["accept_tolerance_effective"].as_f64().unwrap();
    for (row, inc) in stag.iter().zip(&unconverged) {
        assert_eq!(row["outcome"], "accepted");
        // the row is written before the increment is committed: its axial strain is the start's
        let start = num(inc, "axial_strain") - 0.001;
        assert!((num(row, "axial_strain") - start).abs() <= 1e-9);
        assert_eq!(num(row, "iterations"), num(inc, "iterations"));
        let (r, r_curve) = (num(row, "residual"), num(inc, "residual"));
        assert!((r - r_curve).abs() <= 1e-5 * r_curve, "{r} vs {r_curve}");
        assert!(r < accept, "accepted below accept_tolerance x rho");
        for share in ["residual_top10pct_dof_share", "dsigma_top10pct_point_share"] {
            let v = num(row, share);
            assert!(v > 0.0 && v <= 1.0 + 1e-12, "{share} = {v}");
        }
        // the largest nodal residuals are in the sample, in decreasing order
        assert!(num(row, "dof1_share") >= num(row, "dof2_share"));
        for k in ["dof1", "dof2", "point1", "point2"] {
            let (x, y) = (num(row, &format!("{k}_x")), num(row, &format!("{k}_y")));
            assert!(
                (0.0..=0.1).contains(&x) && (0.0..=0.2).contains(&y),
                "{k}: {x}, {y}"
            );
        }
        // the points whose stress moved most between the last two iterates, in decreasing order
        let (d1, d2) = (num(row, "point1_dsigma_Pa"), num(row, "point2_dsigma_Pa"));
        assert!(d1 >= d2 && d2 >= 0.0 && d1 > 0.0, "{d1} {d2}");
        assert!((num(row, "point1") as usize) < n_points);
        assert!(num(row, "point1_eq_over_mean") > 0.0);
    }
    assert_eq!(summary["accepted_unconverged"], unconverged.len());

    // The common acceptance rule at work: with accept_tolerance set below the largest residual
    // accepted above (so that a Q1 host would cut that increment back) but above it once scaled
    // by P1's ρ = 2.45, FreeFEM accepts every increment again: the same run, row for row.
    let rho = summary["footprint_ratio"].as_f64().unwrap();
    let r_max = stag.iter().map(|r| num(r, "residual")).fold(0.0, f64::max);
    let lowered = 0.6 * r_max;
    assert!(lowered * rho > r_max && lowered > 1e-12, "rho = {rho}");
    let text2 = set(&text, "accept_tolerance", &format!("{lowered:e}"));
    let scene2 = scene_file(&dir, "quick-stagnating-lowered.toml", &text2);
    let ff2 = dir.join("freefem-lowered");
    run_freefem(&scene2, &ff2);
    let curve2 = read_csv(&ff2.join("curve.csv"));
    assert_eq!(
        curve2.len(),
        curve.len(),
        "no cut-back under accept_tolerance x rho"
    );
    for (a, b) in curve.iter().zip(&curve2) {
        for k in [
            "axial_strain",
            "platen_force_N_per_m",
            "residual",
            "dem_steps",
        ] {
            assert_eq!(num(a, k), num(b, k), "{k}");
        }
    }
    let stag2 = read_csv(&ff2.join("stagnation.csv"));
    assert!(stag2.iter().all(|r| r["outcome"] == "accepted"));
    eprintln!("accept_tolerance {lowered:.3e} < largest accepted residual {r_max:.3e} < {:.3e} (x rho {rho}): accepted, same run", lowered * rho);
    done(&["ff-stag"]);
}

#[test]
fn bad_input_is_a_freefem_error_with_grainmat_message() {
    if !freefem_ready("bad_input_is_a_freefem_error_with_grainmat_message") {
        return;
    }
    let dir = tmp_dir("ff-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let (status, out) = run_edp(&repo().join("examples/freefem/bad_input.edp"), &dir);
    assert!(
        status.success(),
        "bad_input.edp must survive every error:\n{out}"
    );
    let line = |prefix: &str| -> String {
        out.lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no line '{prefix}' in:\n{out}"))
            .to_string()
    };
    // the text from a CASE line up to the next STATE/CASE line (messages may span lines)
    let block = |prefix: &str| -> String {
        let start = out
            .find(prefix)
            .unwrap_or_else(|| panic!("no '{prefix}' in:\n{out}"));
        let rest = &out[start..];
        let end = rest[1..]
            .find("\nSTATE ")
            .into_iter()
            .chain(rest[1..].find("\nCASE "))
            .min()
            .unwrap_or(rest.len() - 1);
        rest[..end + 1].to_string()
    };
    let key = block("CASE bad_scene_key");
    assert!(key.contains("caught=1 status=2"), "{key}");
    assert!(
        key.contains("frction"),
        "grainmat's message names the key: {key}"
    );
    let nan = line("CASE nan_strain");
    assert!(nan.contains("caught=1 status=3"), "{nan}");
    assert!(
        nan.contains("point 2") && nan.contains("non-finite"),
        "{nan}"
    );
    let huge = line("CASE huge_increment");
    assert!(huge.contains("caught=1 status=11"), "{huge}");
    assert!(
        huge.contains("point 1") && huge.contains("exceeds the allowed magnitude"),
        "{huge}"
    );
    assert!(line("CASE intact_load").ends_with("diff=0"));
    let flipped = line("CASE corrupt_flipped.bin");
    assert!(flipped.contains("caught=1 status=7"), "{flipped}");
    assert!(flipped.contains("checksum"), "{flipped}");
    for c in ["CASE corrupt_truncated.bin", "CASE corrupt_magic.bin"] {
        let l = line(c);
        assert!(l.contains("caught=1"), "{l}");
    }
    // no point state changed, no output written by a failing call
    for case in [
        "bad_scene_key",
        "nan_strain",
        "huge_increment",
        "corrupt_save",
    ] {
        let l = line(&format!("STATE {case} "));
        assert!(
            l.contains("maxdiff=0 ") && l.ends_with("outputs_untouched=1"),
            "{l}"
        );
    }
    // the FreeFEM error text carries grainmat's message
    assert!(out.contains("grainmat: gm_update_batch failed with GM_ERR_INVALID_INPUT"));
    assert!(line("ALIVE").contains("ratio=1"));
    assert!(out.contains("\nDONE"));

    // Without try/catch the error ends the script with FreeFEM's error status and the message,
    // not with a signal.
    let script = dir.join("uncaught.edp");
    std::fs::write(
        &script,
        "load \"grainmat\"\nint m = gmModel(\"[law]\\nkind = \\\"linear_elastic\\\"\\nyoung = 1e8\\npoisson = 0.3\\n\");\n\
         int[int] ids = [0];\nint P = gmPoints(m, ids);\nreal z = 0;\nreal[int] e = [sqrt(z - 1)], o(1);\n\
         real[int,int] T(9, 1);\ngmUpdate(P, e, o, o, o, o, o, T);\ncout << \"NOT REACHED\" << endl;\n",
    )
    .unwrap();
    let (status, out) = run_edp(&script, &dir);
    assert!(!status.success(), "{out}");
    assert!(status.code().is_some(), "killed by a signal: {out}");
    assert!(out.contains("non-finite"), "{out}");
    assert!(!out.contains("NOT REACHED"));

    // A scene that runs but may surprise: its warnings reach the script (gmWarnings), "" else.
    let script = dir.join("warnings.edp");
    std::fs::write(
        &script,
        "load \"grainmat\"\n\
         int soft = gmModel(\"threads = 1\\n[law]\\nkind = \\\"dem_rve\\\"\\n[law.rve.particles]\\ncount = 40\\n[law.rve.contact]\\nec = 2.5e7\\n\");\n\
         int plain = gmModel(\"[law]\\nkind = \\\"linear_elastic\\\"\\nyoung = 1e8\\npoisson = 0.3\\n\");\n\
         cout << \"SOFT \" << gmWarnings(soft) << endl;\n\
         cout << \"PLAIN [\" << gmWarnings(plain) << \"]\" << endl;\n",
    )
    .unwrap();
    let (status, out) = run_edp(&script, &dir);
    assert!(status.success(), "{out}");
    let soft = line_of(&out, "SOFT ");
    assert!(soft.contains("mean overlap"), "{out}");
    assert!(out.contains("PLAIN []"), "{out}");
    done(&["ff-bad"]);
}

fn line_of(out: &str, prefix: &str) -> String {
    out.lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no line '{prefix}' in:\n{out}"))
        .to_string()
}
