//! Cross-host consistency: the DOLFINx 0.11 host (examples/fenicsx/biaxial_fenicsx.py, driving
//! the same libgrainmat.so through bindings/python) against the Rust host (examples/biaxial,
//! its library run in-process), on the same preset files; and DOLFINx serial
//! against `mpiexec -n 2`.
//!
//! Needs `bash scripts/setup-fenicsx.sh` (the venv; its path is in target/fenicsx-venv, else
//! `$GM_FENICSX_VENV`, else `${XDG_CACHE_HOME:-~/.cache}/grainmat/fenicsx-venv`). Without it
//! the tests print a loud SKIPPED message and return — or FAIL when `CI` is set.
//!
//! Tolerances (docs/host-fenicsx.md, "Agreement"): closed-form laws 1e-10 (displacements, Gauss-
//! point stresses) and 1e-8 (load curve) relative, same Newton iterations; dem_rve: the first
//! increment's per-point stresses to 1e-10 relative (the two LU solvers' round-off in the strain
//! increment, amplified by ~100 DEM steps: measured 1e-13), the same iteration and DEM step
//! counts there, and the whole curve within 2 × accept_tolerance × peak q (each host accepts an
//! increment with a relative residual up to accept_tolerance; measured ≤ 7e-3).

use biaxial::testing::*;

use std::collections::HashMap;
use std::process::Command;
use std::sync::{Mutex, OnceLock};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The venv of scripts/setup-fenicsx.sh, or None (after the loud message; panics under CI).
fn venv() -> Option<PathBuf> {
    let cands: Vec<PathBuf> = [
        std::env::var("GM_FENICSX_VENV").ok().map(PathBuf::from),
        std::fs::read_to_string(repo().join("target/fenicsx-venv"))
            .ok()
            .map(|s| PathBuf::from(s.trim())),
        Some(
            std::env::var("XDG_CACHE_HOME")
                .map(PathBuf::from)
                .unwrap_or_else(|_| PathBuf::from(std::env::var("HOME").unwrap()).join(".cache"))
                .join("grainmat/fenicsx-venv"),
        ),
    ]
    .into_iter()
    .flatten()
    .collect();
    for v in &cands {
        if v.join("bin/python").exists()
            && v.join("bin/mpiexec").exists()
            && v.join(".grainmat-stamp").exists()
        {
            return Some(v.clone());
        }
    }
    let msg = format!(
        "SKIPPED (DOLFINx not set up: run bash scripts/setup.sh or scripts/setup-fenicsx.sh; looked at {cands:?})"
    );
    if std::env::var_os("CI").is_some() {
        panic!("CI is set and the DOLFINx host is not set up: {msg}");
    }
    eprintln!("\n!!!!!!!! host_fenicsx: {msg} !!!!!!!!\n");
    None
}

struct FxRun {
    out: PathBuf,
    curve: Vec<HashMap<String, String>>,
    summary: serde_json::Value,
}

fn read_csv(path: &std::path::Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let head: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .filter(|l| !l.is_empty())
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

fn f(row: &HashMap<String, String>, k: &str) -> f64 {
    row[k]
        .parse()
        .unwrap_or_else(|_| panic!("column {k}: {:?}", row[k]))
}

/// Run the DOLFINx host on a scene text (`ranks` MPI processes) and read its outputs.
fn run_fenicsx(venv: &std::path::Path, tag: &str, text: &str, ranks: usize, fields: bool) -> FxRun {
    run_fenicsx_with(venv, tag, text, ranks, fields, &[])
}

fn run_fenicsx_with(
    venv: &std::path::Path,
    tag: &str,
    text: &str,
    ranks: usize,
    fields: bool,
    extra: &[&str],
) -> FxRun {
    let dir = std::env::temp_dir().join(format!("grainmat-fenicsx-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, text).unwrap();
    let out = dir.join("out");
    let script = repo().join("examples/fenicsx/biaxial_fenicsx.py");
    let py = venv.join("bin/python");
    let mut cmd = if ranks > 1 {
        let mut c = Command::new(venv.join("bin/mpiexec"));
        c.arg("-n").arg(ranks.to_string()).arg(&py);
        c
    } else {
        Command::new(&py)
    };
    cmd.arg(&script)
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .arg("--quiet");
    if !fields {
        cmd.arg("--no-output-fields");
    }
    cmd.args(extra);
    let o = cmd
        .env("GRAINMAT_LIB", lib_path())
        .env_remove("GM_NUM_THREADS")
        .output()
        .expect("run the DOLFINx host");
    assert!(
        o.status.success(),
        "DOLFINx host ({tag}, {ranks} ranks) failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "completed", "{summary}");
    assert_eq!(summary["ranks"].as_u64(), Some(ranks as u64));
    FxRun {
        curve: read_csv(&out.join("curve.csv")),
        out,
        summary,
    }
}

/// Runs shared by several tests (DOLFINx start-up is seconds): made once per process. The lock
/// is held while the run is made: two tests asking at once must not both run it, since each
/// run starts by removing the other's output folder (same tag).
fn shared(key: &str, make: impl FnOnce() -> FxRun) -> &'static FxRun {
    static RUNS: OnceLock<Mutex<HashMap<String, &'static FxRun>>> = OnceLock::new();
    let mut m = RUNS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(r) = m.get(key) {
        return r;
    }
    let r: &'static FxRun = Box::leak(Box::new(make()));
    m.insert(key.to_string(), r);
    r
}

fn quick_serial(v: &std::path::Path) -> &'static FxRun {
    shared("quick-1", || {
        run_fenicsx(v, "quick-1", &preset("quick"), 1, true)
    })
}

fn rust(text: &str, tag: &str, stop_after: Option<usize>) -> run::RunResult {
    let mut o = opts(tag);
    o.stop_after = stop_after;
    let r = run::run(text, &o).unwrap();
    done(&[tag]);
    r
}

/// Per-point values of gauss_points.csv / gp_stress_history.csv, by point id.
fn points_of(rows: &[HashMap<String, String>], cols: &[&str]) -> Vec<Vec<f64>> {
    let mut v: Vec<(usize, Vec<f64>)> = rows
        .iter()
        .map(|r| {
            (
                r["point"].parse().unwrap(),
                cols.iter().map(|c| f(r, c)).collect(),
            )
        })
        .collect();
    v.sort_by_key(|x| x.0);
    for (k, (id, _)) in v.iter().enumerate() {
        assert_eq!(*id, k, "point ids must be 0..n");
    }
    v.into_iter().map(|x| x.1).collect()
}

fn max_rel(a: &[[f64; 3]], b: &[Vec<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a
        .iter()
        .flat_map(|x| x.iter())
        .fold(0.0f64, |m, x| m.max(x.abs()));
    let mut d = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        for i in 0..3 {
            d = d.max((x[i] - y[i]).abs());
        }
    }
    d / scale
}

const STRESS: [&str; 3] = ["stress_xx", "stress_yy", "stress_xy"];

/// linear_elastic with rough platens (a non-homogeneous field): same displacements and Gauss-
/// point stresses to 1e-10; the Gauss points sit where the Rust host's are (the mapping by
/// position of DOLFINx's orientation-dependent quadrature order).
#[test]
fn fenicsx_linear_elastic_rough_platens_matches_the_rust_host() {
    let Some(v) = venv() else { return };
    let text = set(&preset("elastic"), "platens", "\"rough\"");
    let rs = rust(&text, "fx-elastic-rough", None);
    // create_rectangle's mesh (one quadrature order for all cells), then the same grid with every
    // other cell's vertex list turned by a quarter (several orders: the mapping must hold)
    for (tag, extra) in [
        ("elastic-rough", &[][..]),
        ("elastic-rough-rot", &["--rotated-cells"][..]),
    ] {
        let fx = run_fenicsx_with(&v, tag, &text, 1, false, extra);
        let orders = fx.summary["quadrature_point_orders"]
            .as_array()
            .unwrap()
            .len();
        if !extra.is_empty() {
            assert!(orders >= 2, "{tag}: {orders} quadrature orders");
        }
        compare_elastic(&text, &rs, &fx, tag, orders);
    }
}

fn compare_elastic(text: &str, rs: &run::RunResult, fx: &FxRun, tag: &str, orders: usize) {
    let sc = scene::Scene::from_toml(text).unwrap();
    let mesh = mesh::Mesh::new(sc.mesh.nx, sc.mesh.ny, sc.mesh.width, sc.mesh.height);
    // Gauss-point positions and ids
    let gp = read_csv(&fx.out.join("gauss_points.csv"));
    let xy = points_of(&gp, &["x", "y"]);
    assert_eq!(xy.len(), mesh.n_gps());
    for (e, conn) in mesh.elems.iter().enumerate() {
        for (g, p) in q1::gauss_points().iter().enumerate() {
            let n = q1::shape(p[0], p[1]);
            let (mut x, mut y) = (0.0, 0.0);
            for a in 0..4 {
                x += n[a] * mesh.nodes[conn[a]][0];
                y += n[a] * mesh.nodes[conn[a]][1];
            }
            let k = 4 * e + g;
            assert!(
                (xy[k][0] - x).abs() < 1e-14 && (xy[k][1] - y).abs() < 1e-14,
                "{tag}: point {k}: DOLFINx at {:?}, Rust host at ({x}, {y})",
                xy[k]
            );
        }
    }
    // the field is not homogeneous (else a wrong point mapping could not show)
    let syy: Vec<f64> = rs.state.stress.iter().map(|s| s[1]).collect();
    let (lo, hi) = syy
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    assert!(hi - lo > 0.05 * hi.abs(), "rough platens: σyy {lo}..{hi}");
    let s_fx = points_of(&gp, &STRESS);
    let ds = max_rel(&rs.state.stress, &s_fx);
    assert!(ds < 1e-10, "{tag}: Gauss-point stresses differ by {ds:e}");
    // nodal displacements
    let nodes = read_csv(&fx.out.join("nodes.csv"));
    assert_eq!(nodes.len(), mesh.n_nodes());
    let umax = rs.state.u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut du = 0.0f64;
    for r in &nodes {
        let n: usize = r["node"].parse().unwrap();
        du = du.max((f(r, "ux") - rs.state.u[2 * n]).abs());
        du = du.max((f(r, "uy") - rs.state.u[2 * n + 1]).abs());
    }
    assert!(
        du / umax < 1e-10,
        "{tag}: displacements differ by {:e}",
        du / umax
    );
    eprintln!(
        "{tag}: stresses {ds:.1e}, displacements {:.1e}, {orders} quadrature orders",
        du / umax
    );
}

/// drucker_prager, consistent tangent: the same load curve to 1e-8 and the same Newton
/// iteration count in every increment.
#[test]
fn fenicsx_drucker_prager_same_curve_and_newton_iterations() {
    let Some(v) = venv() else { return };
    let text = preset("drucker-prager");
    let rs = rust(&text, "fx-dp", None);
    let fx = run_fenicsx(&v, "dp", &text, 1, false);
    assert_eq!(fx.curve.len(), rs.rows.len());
    let qmax = rs
        .rows
        .iter()
        .fold(0.0f64, |m, r| m.max(r.deviatoric_stress.abs()));
    let mut worst = 0.0f64;
    for (a, b) in rs.rows.iter().zip(&fx.curve) {
        assert_eq!(a.axial_strain, f(b, "axial_strain"));
        assert_eq!(
            a.iterations.to_string(),
            b["iterations"],
            "increment {}",
            a.increment
        );
        assert_eq!(a.cutbacks.to_string(), b["cutbacks"]);
        worst = worst.max((a.deviatoric_stress - f(b, "deviatoric_stress_Pa")).abs() / qmax);
        worst = worst.max(
            (a.volumetric_strain - f(b, "volumetric_strain")).abs()
                / rs.rows
                    .iter()
                    .fold(0.0f64, |m, r| m.max(r.volumetric_strain.abs())),
        );
    }
    assert!(worst < 1e-8, "load curves differ by {worst:e} (relative)");
    // the consistent tangent's quadratic convergence was exercised (not one-iteration increments)
    assert!(rs.rows.iter().any(|r| r.iterations >= 4));
    eprintln!("drucker-prager: curve {worst:.1e}");
}

/// q at the Rust host's axial strains, interpolated on a curve (increments may be cut back
/// differently by the two hosts at the DEM noise floor).
fn q_at(curve: &[HashMap<String, String>], ea: f64) -> f64 {
    let pts: Vec<(f64, f64)> = curve
        .iter()
        .map(|r| (f(r, "axial_strain"), f(r, "deviatoric_stress_Pa")))
        .collect();
    for w in pts.windows(2) {
        if ea >= w[0].0 && ea <= w[1].0 {
            let t = if w[1].0 > w[0].0 {
                (ea - w[0].0) / (w[1].0 - w[0].0)
            } else {
                0.0
            };
            return w[0].1 + t * (w[1].1 - w[0].1);
        }
    }
    panic!("axial strain {ea} outside the curve");
}

fn history(fx: &FxRun, increment: usize) -> Vec<Vec<f64>> {
    let rows: Vec<_> = read_csv(&fx.out.join("gp_stress_history.csv"))
        .into_iter()
        .filter(|r| r["increment"] == increment.to_string())
        .collect();
    points_of(&rows, &STRESS)
}

/// The curve tolerance of the DEM runs: 2 × accept_tolerance of the quick preset (each host
/// accepts increments with a relative residual up to it) of the peak q.
const DEM_CURVE_TOL: f64 = 2.0 * 1e-2;

/// dem_rve (`quick`, identical RVEs): per-point stresses of the first increment to the last
/// bits, the same iteration and DEM step counts there, and the whole curve within the DEM tolerance.
#[test]
fn fenicsx_dem_rve_quick_matches_the_rust_host() {
    let Some(v) = venv() else { return };
    let text = preset("quick");
    let rs1 = rust(&text, "fx-quick-1", Some(1));
    let rs = rust(&text, "fx-quick", None);
    let fx = quick_serial(&v);
    // first increment, point by point
    let s1 = history(fx, 1);
    let d1 = max_rel(&rs1.state.stress, &s1);
    assert!(
        d1 < 1e-10,
        "increment 1: per-point stresses differ by {d1:e}"
    );
    let r1 = &fx.curve[1];
    assert_eq!(rs.rows[1].iterations.to_string(), r1["iterations"]);
    assert_eq!(rs.rows[1].dem_steps, f(r1, "dem_steps"));
    assert_eq!(rs.rows[1].residual_history, r1["residual_history"]);
    // the whole curve
    let qpeak = rs
        .rows
        .iter()
        .fold(0.0f64, |m, r| m.max(r.deviatoric_stress));
    let mut worst = 0.0f64;
    let mut growth = Vec::new();
    for r in &rs.rows {
        let d = (q_at(&fx.curve, r.axial_strain) - r.deviatoric_stress).abs() / qpeak;
        growth.push(format!("{:.1e}", d));
        worst = worst.max(d);
    }
    eprintln!("quick, DOLFINx vs Rust: |dq|/q_peak per increment {growth:?}; increment 1 per point {d1:.1e}");
    assert!(
        worst <= DEM_CURVE_TOL,
        "curves differ by {worst:e} of the peak q"
    );
    let last = fx.curve.last().unwrap();
    assert_eq!(f(last, "axial_strain"), rs.state.axial_strain);
    // the outputs of a real run are there
    for f in [
        "biaxial.xdmf",
        "biaxial.h5",
        "load_curve.png",
        "summary.json",
    ] {
        assert!(fx.out.join(f).exists(), "{f} missing");
    }
    assert_eq!(
        fx.summary["increments"].as_u64(),
        Some(fx.curve.len() as u64 - 1)
    );
}

/// `mpiexec -n 2`: the same problem partitioned; each rank its own points and batch call.
#[test]
fn fenicsx_mpi_two_ranks_matches_serial() {
    let Some(v) = venv() else { return };
    let text = preset("quick");
    let par = run_fenicsx(&v, "quick-2", &text, 2, false);
    let ser = quick_serial(&v);
    let d1 = {
        let a = history(ser, 1);
        let b = history(&par, 1);
        let a3: Vec<[f64; 3]> = a.iter().map(|x| [x[0], x[1], x[2]]).collect();
        max_rel(&a3, &b)
    };
    assert!(d1 < 1e-10, "increment 1: serial vs 2 ranks {d1:e}");
    assert_eq!(ser.curve[1]["iterations"], par.curve[1]["iterations"]);
    assert_eq!(ser.curve[1]["dem_steps"], par.curve[1]["dem_steps"]);
    let qpeak = ser
        .curve
        .iter()
        .fold(0.0f64, |m, r| m.max(f(r, "deviatoric_stress_Pa")));
    let mut worst = 0.0f64;
    for r in &ser.curve {
        let ea = f(r, "axial_strain");
        worst = worst.max((q_at(&par.curve, ea) - f(r, "deviatoric_stress_Pa")).abs() / qpeak);
    }
    eprintln!(
        "quick, serial vs 2 ranks: {worst:.1e} of the peak q; increment 1 per point {d1:.1e}"
    );
    assert!(worst <= DEM_CURVE_TOL, "serial vs 2 ranks: {worst:e}");
    // the two ranks split the points: every point once
    let gp = read_csv(&par.out.join("gauss_points.csv"));
    assert_eq!(points_of(&gp, &["x"]).len(), 32);
}

/// A preset key the DOLFINx host does not implement is refused, naming it.
#[test]
fn fenicsx_refuses_unimplemented_scene_keys() {
    let Some(v) = venv() else { return };
    let script = repo().join("examples/fenicsx/biaxial_fenicsx.py");
    for (preset_name, key, edit) in [
        ("fast-switch", "solver.branch", None),
        (
            "quick",
            "mesh.element",
            Some(("[mesh]\n", "[mesh]\nelement = \"bbar\"\n")),
        ),
        (
            "quick",
            "[analysis]",
            Some((
                "[solver]\n",
                "[analysis]\nlocalization_cov = 0.4\n\n[solver]\n",
            )),
        ),
        (
            "quick",
            "solver.force_cutbacks",
            Some(("[solver]\n", "[solver]\nforce_cutbacks = 1\n")),
        ),
    ] {
        let mut text = preset(preset_name);
        if let Some((from, to)) = edit {
            assert!(text.contains(from));
            text = text.replacen(from, to, 1);
        }
        let dir =
            std::env::temp_dir().join(format!("grainmat-fenicsx-{}-refuse", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let scene = dir.join(format!("{}.toml", key.replace('.', "_")));
        std::fs::write(&scene, &text).unwrap();
        let o = Command::new(v.join("bin/python"))
            .arg(&script)
            .arg(&scene)
            .arg("--out")
            .arg(dir.join("out"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{key}: {err}");
        assert!(err.contains(key), "{key} not named in: {err}");
        assert!(
            !dir.join("out").exists(),
            "nothing is written for a refused scene"
        );
    }
}

/// `points = "seeded"` (each Gauss point packs its own RVE from seed + point id) under
/// `mpiexec -n 2`: the point ids come from the structured element and the Gauss point, not from
/// the partition, so the initial per-point stresses equal the Rust host's bit for bit. After the
/// first increment the heterogeneous packings amplify the solvers' last-bit differences of Δε
/// more than identical RVEs do (a contact that slides or not on a last-bit change): measured
/// 1.2e-6 relative, with the same iteration and DEM step counts; bound 1e-5.
#[test]
fn fenicsx_seeded_points_under_mpi_match_the_rust_host_point_by_point() {
    let Some(v) = venv() else { return };
    let text = set(&preset("quick"), "points", "\"seeded\"");
    let text = set(&text, "axial_strain", "0.001");
    let rs0 = rust(&text, "fx-seeded-0", Some(0));
    let rs1 = rust(&text, "fx-seeded-1", None);
    let par = run_fenicsx(&v, "seeded-2", &text, 2, false);
    let s0 = history(&par, 0);
    for (k, (a, b)) in rs0.state.stress.iter().zip(&s0).enumerate() {
        for i in 0..3 {
            assert_eq!(
                a[i].to_bits(),
                b[i].to_bits(),
                "point {k}: initial stress {a:?} vs {b:?}"
            );
        }
    }
    // the packings do differ from point to point (else ids would not matter)
    assert!(rs0.state.stress.iter().any(|s| s != &rs0.state.stress[0]));
    let d1 = max_rel(&rs1.state.stress, &history(&par, 1));
    assert!(d1 < 1e-5, "seeded, increment 1, 2 ranks vs Rust: {d1:e}");
    assert_eq!(
        rs1.rows[1].iterations.to_string(),
        par.curve[1]["iterations"]
    );
    assert_eq!(rs1.rows[1].dem_steps, f(&par.curve[1], "dem_steps"));
    eprintln!("seeded quick, 2 ranks vs Rust: initial stresses bitwise, increment 1 {d1:.1e}");
}
