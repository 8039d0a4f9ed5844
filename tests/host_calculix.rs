//! Cross-host tests: an unmodified production FEM code, CalculiX ccx 2.20 (Debian's source
//! rebuilt with run-time UMAT loading by scripts/setup-calculix.sh), runs the biaxial decks of
//! examples/calculix through grainmat's Abaqus UMAT shim (`@ABAQUS_GRAINMAT` → dlopen
//! libGRAINMAT.so → `umat_` → `gm_umat`), and its answers are compared with the Rust host's
//! (examples/biaxial, run in-process on the same preset). Without the set-up the tests print a
//! loud SKIPPED message and return; with env `CI` set they fail instead.
//!
//! Every ccx run writes the shim's call trace (GRAINMAT_UMAT_TRACE): full-precision strains and
//! stresses as ccx passed and received them, and what the shim inferred (commit, revert,
//! repeat), which the tests read besides ccx's own printed output (7 digits).
#![allow(
    dead_code,
    clippy::needless_range_loop,
    clippy::neg_cmp_op_on_partial_ord
)]

include!("support/host_harness.rs");

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The ccx that scripts/setup-calculix.sh caches (or `$GRAINMAT_CCX`).
fn ccx_path() -> PathBuf {
    if let Some(p) = std::env::var_os("GRAINMAT_CCX") {
        return PathBuf::from(p);
    }
    let cache = match (
        std::env::var_os("GRAINMAT_CACHE"),
        std::env::var_os("XDG_CACHE_HOME"),
    ) {
        (Some(c), _) => PathBuf::from(c),
        (None, Some(x)) => PathBuf::from(x).join("grainmat"),
        (None, None) => PathBuf::from(std::env::var_os("HOME").unwrap_or_default())
            .join(".cache")
            .join("grainmat"),
    };
    cache.join("ccx-2.20/bin/ccx")
}

/// True when ccx is set up; else a loud skip, or a failure under CI.
fn ccx_ready(test: &str) -> bool {
    let ccx = ccx_path();
    let python = Command::new("python3")
        .args(["-c", "import tomllib"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if ccx.exists() && python {
        return true;
    }
    let msg = format!(
        "{test}: SKIPPED (CalculiX not set up: no {} or no python3 >= 3.11; run bash scripts/setup.sh)",
        ccx.display()
    );
    if std::env::var_os("CI").is_some() {
        panic!("{msg} -- CI is set, so this is a failure");
    }
    eprintln!("\n!!!!!!!! {msg} !!!!!!!!\n");
    false
}

/// Run examples/calculix/run.sh on a preset (name or TOML path) into `out` with the trace on.
fn run_ccx(preset: &str, out: &Path, threads: usize, extra: &[&str]) {
    let _ = std::fs::remove_dir_all(out);
    let o = Command::new("bash")
        .arg(root().join("examples/calculix/run.sh"))
        .args(["--preset", preset, "--out"])
        .arg(out)
        .args(["--threads", &threads.to_string(), "--trace", "--lib"])
        .arg(lib_path())
        .args(extra)
        .env("GRAINMAT_CCX", ccx_path())
        .output()
        .expect("run bash");
    assert!(
        o.status.success(),
        "run.sh {preset} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// curve.csv as rows of named columns (both hosts write the same header).
fn read_curve(path: &Path) -> Vec<BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            head.iter()
                .zip(l.split(','))
                .filter_map(|(h, v)| v.parse::<f64>().ok().map(|x| (h.to_string(), x)))
                .collect()
        })
        .collect()
}

/// One UMAT call as the shim traced it.
#[derive(Clone, Debug)]
struct Call {
    el: i64,
    ip: i64,
    kinc: i64,
    time_start: f64,
    dtime: f64,
    action: String,
    thread: String,
    dstran: [f64; 6],
    stran: [f64; 3],
    stress: [f64; 4],
    pnewdt_in: f64,
    pnewdt_out: f64,
}

fn read_trace(out: &Path) -> Vec<Call> {
    let text = std::fs::read_to_string(out.join("umat-trace.txt")).expect("umat-trace.txt");
    text.lines()
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(f.len(), 24, "trace line {l}");
            let n = |i: usize| f[i].parse::<f64>().unwrap();
            Call {
                el: f[0].parse().unwrap(),
                ip: f[1].parse().unwrap(),
                kinc: f[3].parse().unwrap(),
                time_start: n(5),
                dtime: n(6),
                action: f[7].to_string(),
                thread: f[8].to_string(),
                dstran: [n(9), n(10), n(11), n(12), n(13), n(14)],
                stran: [n(15), n(16), n(17)],
                stress: [n(18), n(19), n(20), n(21)],
                pnewdt_in: n(22),
                pnewdt_out: n(23),
            }
        })
        .collect()
}

/// The last call of every point: its final total strain (STRAN + DSTRAN) and stress.
fn final_points(calls: &[Call]) -> BTreeMap<(i64, i64), ([f64; 3], [f64; 4])> {
    let mut m = BTreeMap::new();
    for c in calls {
        let e = [
            c.stran[0] + c.dstran[0],
            c.stran[1] + c.dstran[1],
            c.stran[2] + c.dstran[3],
        ];
        m.insert((c.el, c.ip), (e, c.stress));
    }
    m
}

/// The Rust host's cell data array `name` (3 components per cell) of a .vtu file.
fn vtu_cells(path: &Path, name: &str) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let start = text
        .find(&format!("Name=\"{name}\""))
        .unwrap_or_else(|| panic!("{name} not in {}", path.display()));
    let body = &text[start..];
    let body = &body[body.find('>').unwrap() + 1..body.find("</DataArray>").unwrap()];
    let v: Vec<f64> = body
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()
}

fn vtu_displacements(path: &Path) -> Vec<[f64; 2]> {
    let text = std::fs::read_to_string(path).unwrap();
    let start = text.find("Name=\"displacement\"").unwrap();
    let body = &text[start..];
    let body = &body[body.find('>').unwrap() + 1..body.find("</DataArray>").unwrap()];
    let v: Vec<f64> = body
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    v.chunks(3).map(|c| [c[0], c[1]]).collect()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// The Rust host on a scene text, into `name`'s temporary folder.
fn run_rust(text: &str, name: &str) -> (run::RunResult, PathBuf) {
    let o = opts(name);
    let out = o.out.clone();
    let r = run::run(text, &o).unwrap_or_else(|e| panic!("Rust host on {name}: {e}"));
    (r, out)
}

fn write_scene(text: &str, name: &str) -> PathBuf {
    let dir = tmp_dir(&format!("{name}-scene"));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn ccx_calls_grainmat_and_the_elastic_solution_matches_the_rust_host() {
    if !ccx_ready("ccx_elastic") {
        return;
    }
    let out = tmp_dir("ccx-elastic");
    run_ccx("elastic", &out, 1, &[]);
    let calls = read_trace(&out);
    // ccx really called the shim: 60 CPE4 expanded to C3D8, 8 integration points each, NTENS=6
    // with a zero out-of-plane strain, and PNEWDT arriving as -1 and left there.
    let points: BTreeSet<(i64, i64)> = calls.iter().map(|c| (c.el, c.ip)).collect();
    assert_eq!(points.len(), 60 * 8);
    assert!(calls.iter().all(|c| c.pnewdt_in == -1.0 && c.pnewdt_out == -1.0));
    assert!(calls
        .iter()
        .all(|c| c.dstran[2] == 0.0 && c.dstran[4].abs() < 1e-15 && c.dstran[5].abs() < 1e-15));

    let (rust, rout) = run_rust(&preset("elastic"), "rust-elastic");
    let ccx = read_curve(&out.join("curve.csv"));
    assert_eq!(ccx.len(), rust.rows.len() - 1, "same increments (ccx prints no row 0)");
    // Load curve: ccx prints 7 significant digits (rounding <= 5e-7 relative).
    for (c, r) in ccx.iter().zip(&rust.rows[1..]) {
        assert!(rel(c["axial_strain"], r.axial_strain) < 1e-12);
        let e = rel(c["platen_force_N_per_m"], r.platen_force);
        assert!(e <= 1e-6, "platen force {} vs {}: {e:e}", c["platen_force_N_per_m"], r.platen_force);
    }
    // Displacements at the end, as printed by ccx (7 digits): within their rounding.
    let last = rust.rows.len() - 1;
    let u_rust = vtu_displacements(&rout.join(format!("biaxial_{last:05}.vtu")));
    let umax = u_rust.iter().flat_map(|u| u.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
    let disp = std::fs::read_to_string(out.join("displacements.csv")).unwrap();
    let mut worst = 0.0f64;
    let mut n = 0;
    for l in disp.lines().skip(1) {
        let f: Vec<f64> = l.split(',').map(|s| s.parse().unwrap()).collect();
        if f[0] as usize != last {
            continue;
        }
        let node = f[1] as usize - 1;
        for k in 0..2 {
            let d = (f[2 + k] - u_rust[node][k]).abs();
            // half a unit of the 7th printed digit, plus 1e-9 of the largest displacement
            assert!(
                d <= 5.0e-7 * u_rust[node][k].abs() + 1e-9 * umax,
                "node {} dof {k}: ccx {} vs Rust {}",
                node + 1,
                f[2 + k],
                u_rust[node][k]
            );
            worst = worst.max(d / umax);
        }
        n += 1;
    }
    assert_eq!(n, u_rust.len());
    // Full precision through the trace: the strain ccx passed at every integration point
    // (STRAN + DSTRAN of its last call) is the Rust host's Gauss-point strain to 1e-9: the
    // displacement gradients of both hosts agree beyond ccx's printed digits.
    let cells = vtu_cells(&rout.join(format!("biaxial_{last:05}.vtu")), "strain_xx_yy_gxy");
    let emax = cells.iter().flat_map(|e| e.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
    let mut worst_e = 0.0f64;
    for ((el, _), (e, _)) in final_points(&calls) {
        let r = cells[el as usize - 1];
        for k in 0..3 {
            worst_e = worst_e.max((e[k] - r[k]).abs() / emax);
        }
    }
    assert!(worst_e < 1e-9, "strain difference {worst_e:e} of the largest strain");
    let its: Vec<String> = ccx.iter().map(|c| format!("{}", c["iterations"])).collect();
    eprintln!(
        "ccx elastic: displacements within {worst:.1e} of max|u| (7 printed digits), strains within \
         {worst_e:.1e} (trace); ccx iterations per increment {}, Rust host {}",
        its.join(" "),
        rust.rows[1..].iter().map(|r| r.iterations.to_string()).collect::<Vec<_>>().join(" ")
    );
    done(&["ccx-elastic", "rust-elastic"]);
}

#[test]
fn drucker_prager_load_curve_matches_the_rust_host() {
    if !ccx_ready("ccx_drucker_prager") {
        return;
    }
    let out = tmp_dir("ccx-dp");
    run_ccx("drucker-prager", &out, 1, &[]);
    let (rust, _) = run_rust(&preset("drucker-prager"), "rust-dp");
    let ccx = read_curve(&out.join("curve.csv"));
    assert_eq!(ccx.len(), rust.rows.len() - 1, "ccx took the preset's increments");
    let mut worst = 0.0f64;
    for (c, r) in ccx.iter().zip(&rust.rows[1..]) {
        assert!(rel(c["axial_strain"], r.axial_strain) < 1e-12);
        assert_eq!(c["cutbacks"], 0.0);
        for (name, want) in [
            ("platen_force_N_per_m", r.platen_force),
            ("deviatoric_stress_Pa", r.deviatoric_stress),
            ("bottom_force_N_per_m", r.bottom_force),
        ] {
            let e = rel(c[name], want);
            worst = worst.max(e);
            assert!(e <= 1e-6, "{name} at {}: ccx {} vs Rust {want}: {e:e}", r.axial_strain, c[name]);
        }
        // the Gauss-point means weigh differently (8 vs 4 points per element) but agree too
        let e = rel(c["mean_gp_axial_stress_Pa"], r.mean_gp_axial_stress);
        assert!(e <= 1e-6, "mean GP axial stress: {e:e}");
    }
    // Plasticity really happened (the curve bends): the last secant stiffness is below half the
    // first.
    let q: Vec<f64> = rust.rows.iter().map(|r| r.deviatoric_stress).collect();
    assert!(q[q.len() - 1] - q[q.len() - 2] < 0.5 * (q[1] - q[0]));
    let its: Vec<String> = ccx.iter().map(|c| format!("{}", c["iterations"])).collect();
    eprintln!(
        "ccx drucker-prager: load curve within {worst:.1e} (7 printed digits); ccx iterations per \
         increment {} (DDSDDE symmetrised by ccx), Rust host {} (non-symmetric consistent tangent)",
        its.join(" "),
        rust.rows[1..].iter().map(|r| r.iterations.to_string()).collect::<Vec<_>>().join(" ")
    );
    done(&["ccx-dp", "rust-dp"]);
}
