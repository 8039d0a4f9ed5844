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

use biaxial::testing::*;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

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
    // Written to the process's stderr handle, not through eprintln!: the test harness captures
    // the latter for passing tests, and this message must be seen.
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "\n!!!!!!!! {msg} !!!!!!!!\n");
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
    kstep: i64,
    kinc: i64,
    #[allow(dead_code)] // part of the record (shown by Debug in assertion messages), not compared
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
                kstep: f[2].parse().unwrap(),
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
    // with an out-of-plane strain at round-off level (ccx constrains it), and PNEWDT arriving
    // as -1 and left there.
    let points: BTreeSet<(i64, i64)> = calls.iter().map(|c| (c.el, c.ip)).collect();
    assert_eq!(points.len(), 60 * 8);
    assert!(calls
        .iter()
        .all(|c| c.pnewdt_in == -1.0 && c.pnewdt_out == -1.0));
    assert!(calls
        .iter()
        .all(|c| [2, 4, 5].iter().all(|&k| c.dstran[k].abs() < 1e-15)));

    let (rust, rout) = run_rust(&preset("elastic"), "rust-elastic");
    let ccx = read_curve(&out.join("curve.csv"));
    assert_eq!(
        ccx.len(),
        rust.rows.len(),
        "same increments (row 0: the confinement step)"
    );
    // Load curve: ccx prints 7 significant digits (rounding <= 5e-7 relative).
    for (c, r) in ccx.iter().zip(&rust.rows).skip(1) {
        assert!(rel(c["axial_strain"], r.axial_strain) < 1e-12);
        let e = rel(c["platen_force_N_per_m"], r.platen_force);
        assert!(
            e <= 1e-6,
            "platen force {} vs {}: {e:e}",
            c["platen_force_N_per_m"],
            r.platen_force
        );
    }
    // Displacements at the end, as printed by ccx (7 digits): within their rounding.
    let last = rust.rows.len() - 1;
    let u_rust = vtu_displacements(&rout.join(format!("biaxial_{last:05}.vtu")));
    let umax = u_rust
        .iter()
        .flat_map(|u| u.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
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
    let cells = vtu_cells(
        &rout.join(format!("biaxial_{last:05}.vtu")),
        "strain_xx_yy_gxy",
    );
    let emax = cells
        .iter()
        .flat_map(|e| e.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let mut worst_e = 0.0f64;
    for ((el, _), (e, _)) in final_points(&calls) {
        let r = cells[el as usize - 1];
        for k in 0..3 {
            worst_e = worst_e.max((e[k] - r[k]).abs() / emax);
        }
    }
    assert!(
        worst_e < 1e-9,
        "strain difference {worst_e:e} of the largest strain"
    );
    let its: Vec<String> = ccx[1..]
        .iter()
        .map(|c| format!("{}", c["iterations"]))
        .collect();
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
    assert_eq!(
        ccx.len(),
        rust.rows.len(),
        "ccx took the preset's increments"
    );
    let mut worst = 0.0f64;
    for (c, r) in ccx.iter().zip(&rust.rows).skip(1) {
        assert!(rel(c["axial_strain"], r.axial_strain) < 1e-12);
        assert_eq!(c["cutbacks"], 0.0);
        for (name, want) in [
            ("platen_force_N_per_m", r.platen_force),
            ("deviatoric_stress_Pa", r.deviatoric_stress),
            ("bottom_force_N_per_m", r.bottom_force),
        ] {
            let e = rel(c[name], want);
            worst = worst.max(e);
            assert!(
                e <= 1e-6,
                "{name} at {}: ccx {} vs Rust {want}: {e:e}",
                r.axial_strain,
                c[name]
            );
        }
        // the Gauss-point means weigh differently (8 vs 4 points per element) but agree too
        let e = rel(c["mean_gp_axial_stress_Pa"], r.mean_gp_axial_stress);
        assert!(e <= 1e-6, "mean GP axial stress: {e:e}");
    }
    // Plasticity really happened (the curve bends): the last secant stiffness is below half the
    // first.
    let q: Vec<f64> = rust.rows.iter().map(|r| r.deviatoric_stress).collect();
    assert!(q[q.len() - 1] - q[q.len() - 2] < 0.5 * (q[1] - q[0]));
    let its: Vec<String> = ccx[1..]
        .iter()
        .map(|c| format!("{}", c["iterations"]))
        .collect();
    eprintln!(
        "ccx drucker-prager: load curve within {worst:.1e} (7 printed digits); ccx iterations per \
         increment {} (DDSDDE symmetrised by ccx), Rust host {} (non-symmetric consistent tangent)",
        its.join(" "),
        rust.rows[1..]
            .iter()
            .map(|r| r.iterations.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
    done(&["ccx-dp", "rust-dp"]);
}

/// The quick DEM preset (2×4 mesh, identical 150-disc RVEs, smooth platens) to 0.3 %.
fn quick_dem() -> String {
    set(&preset("quick"), "axial_strain", "0.003")
}

/// The DEM noise of the answer, measured: the Rust host solved twice with two equally valid
/// iteration schemes (Broyden and Newton, each to its tolerance at the DEM noise floor). Returns
/// (the Broyden run's deviatoric stress per increment, the Newton run's, the largest difference).
fn dem_noise() -> &'static (Vec<f64>, Vec<f64>, f64) {
    static N: OnceLock<(Vec<f64>, Vec<f64>, f64)> = OnceLock::new();
    N.get_or_init(|| {
        let (b, _) = run_rust(&quick_dem(), "rust-quick-broyden");
        let newton = set(&quick_dem(), "method", "\"newton\"");
        let (n, _) = run_rust(&newton, "rust-quick-newton");
        let qb: Vec<f64> = b.rows.iter().map(|r| r.deviatoric_stress).collect();
        let qn: Vec<f64> = n.rows.iter().map(|r| r.deviatoric_stress).collect();
        assert_eq!(qb.len(), qn.len());
        let noise = qb
            .iter()
            .zip(&qn)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        for r in b.rows.iter().chain(&n.rows).skip(1) {
            assert!(
                r.cov_deq < 1e-3,
                "the Rust host's sample is not homogeneous: {}",
                r.cov_deq
            );
        }
        done(&["rust-quick-broyden", "rust-quick-newton"]);
        (qb, qn, noise)
    })
}

/// ccx on the quick DEM deck with 1 thread (shared by the DEM and the threads tests).
fn ccx_quick_1() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let scene = write_scene(&quick_dem(), "quick");
        let out = tmp_dir("ccx-quick-1");
        run_ccx(scene.to_str().unwrap(), &out, 1, &[]);
        out
    })
}

#[test]
fn dem_rve_curve_matches_the_rust_host_within_the_dem_noise() {
    if !ccx_ready("ccx_dem_rve") {
        return;
    }
    let (qb, qn, noise) = dem_noise();
    let out = ccx_quick_1();
    let ccx = read_curve(&out.join("curve.csv"));
    assert_eq!(ccx.len(), qb.len());
    let mut worst = 0.0f64;
    for (k, c) in ccx.iter().enumerate().skip(1) {
        let q = c["deviatoric_stress_Pa"];
        // homogeneous: the increment's deviatoric strain is the same at all 64 points
        if k > 1 {
            assert!(
                c["cov_deq"] < 1e-3,
                "ccx's sample is not homogeneous: {}",
                c["cov_deq"]
            );
        }
        for r in [qb[k], qn[k]] {
            worst = worst.max((q - r).abs());
            assert!(
                (q - r).abs() <= 2.0 * noise,
                "q at increment {}: ccx {q} vs Rust {r}, DEM noise {noise}",
                k
            );
        }
    }
    // the test can fail: the noise band is a small part of the curve
    assert!(
        *noise < 0.01 * qb[qb.len() - 1],
        "noise {noise} vs q {}",
        qb[qb.len() - 1]
    );
    eprintln!(
        "ccx dem_rve: q within {worst:.0} Pa of both Rust runs (measured DEM noise {noise:.0} Pa, \
         q = {:.0} Pa at 0.3 %); ccx iterations {}",
        qb[qb.len() - 1],
        ccx[1..]
            .iter()
            .map(|c| c["iterations"].to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
}

#[test]
fn forced_cutback_is_retried_and_nothing_of_the_abandoned_attempt_survives() {
    if !ccx_ready("ccx_cutback") {
        return;
    }
    // RVEs that ask for a smaller step (step ratio 0.25 % / largest strain component, PNEWDT
    // 0.9 × that) above a strain increment of 0.25 %. (ccx's first iteration of a loading step
    // is a linearized one that overshoots the lateral strain by about -p0/E = -0.24 %: the soft
    // limit must stay above that, or every attempt is refused.)
    let text = quick_dem() + "\n[material.law.rve.update]\nsoft_increment = 0.0025\n";
    let scene = write_scene(&text, "quick-soft");
    // (a) one increment of 0.3 % (too large for the RVE): ccx must cut it back to 0.225 %;
    let big = tmp_dir("ccx-cut-big");
    run_ccx(
        scene.to_str().unwrap(),
        &big,
        1,
        &["--increment", "0.003", "--max-increment", "0.003"],
    );
    // (b) the preset's increments of 0.1 % from the start (the dem_rve test's run).
    let small = ccx_quick_1();

    let calls = read_trace(&big);
    let inc1: Vec<&Call> = calls
        .iter()
        .filter(|c| c.kstep == 2 && c.kinc == 1)
        .collect();
    // The first attempt: every point was asked the full increment and answered with a positive
    // PNEWDT < 1 (ccx passes -1 when nothing was asked before).
    let first: Vec<&&Call> = inc1.iter().filter(|c| c.dtime == 1.0).collect();
    assert!(!first.is_empty(), "no call with the full increment");
    assert!(first
        .iter()
        .any(|c| c.pnewdt_out > 0.0 && c.pnewdt_out < 1.0));
    // ... and ccx retried the same increment number from the same start with that step.
    let retry: Vec<&&Call> = inc1.iter().filter(|c| c.dtime < 1.0).collect();
    assert!(!retry.is_empty(), "ccx did not retry increment 1");
    let ratio = 0.0025 / 0.003;
    assert!(
        retry.iter().all(|c| (c.dtime - 0.9 * ratio).abs() < 1e-6),
        "retry with DTIME*PNEWDT"
    );
    let sta = std::fs::read_to_string(big.join("biaxial.sta")).unwrap();
    assert!(
        sta.lines()
            .any(|l| l.split_whitespace().nth(2) == Some("1U")),
        "{sta}"
    );
    // The retry restarted every point from its committed state: same STRAN (the strain ccx
    // holds at the start of the increment) and same start time as the abandoned attempt, and
    // the shim reverted: nothing was committed between the attempts.
    let start: BTreeMap<(i64, i64), [f64; 3]> =
        first.iter().map(|c| ((c.el, c.ip), c.stran)).collect();
    for c in &retry {
        assert_eq!(c.stran, start[&(c.el, c.ip)]);
        assert_ne!(c.action, "commit+update");
    }
    // The answer at 0.3 % equals the small-increment run's within the DEM noise; the abandoned
    // attempt's 0.3 % increment, had it survived, would add about q itself.
    let (_, _, noise) = dem_noise();
    let cb = read_curve(&big.join("curve.csv"));
    let cs = read_curve(&small.join("curve.csv"));
    let (qb, qs) = (
        cb.last().unwrap()["deviatoric_stress_Pa"],
        cs.last().unwrap()["deviatoric_stress_Pa"],
    );
    assert!(rel(cb.last().unwrap()["axial_strain"], 0.003) < 1e-6);
    assert!(
        (qb - qs).abs() <= 2.0 * noise,
        "q after cut-back {qb} vs small increments {qs}"
    );
    let pb = final_points(&calls);
    let ps = final_points(&read_trace(small));
    let mut worst = 0.0f64;
    for (k, (_, sb)) in &pb {
        let (_, ss) = ps[k];
        worst = worst.max((sb[1] - ss[1]).abs());
    }
    assert!(
        worst <= 4.0 * noise,
        "point stress differs by {worst} Pa (noise {noise})"
    );
    eprintln!(
        "ccx cut-back: q = {qb:.0} Pa at 0.3 % after the cut-back ({} increments) vs {qs:.0} Pa with \
         increments of 0.1 %; largest point difference of sigma_yy {worst:.1} Pa (DEM noise \
         {noise:.0} Pa)",
        cb.len() - 1
    );
    done(&["ccx-cut-big", "quick-soft-scene"]);
}

#[test]
fn two_ccx_threads_give_the_results_of_one() {
    if !ccx_ready("ccx_threads") {
        return;
    }
    // Drucker–Prager: 2 threads reproduce 1 thread to round-off.
    let one = tmp_dir("ccx-dp-t1");
    let two = tmp_dir("ccx-dp-t2");
    run_ccx("drucker-prager", &one, 1, &[]);
    run_ccx("drucker-prager", &two, 2, &[]);
    let t2 = read_trace(&two);
    let threads: BTreeSet<&str> = t2.iter().map(|c| c.thread.as_str()).collect();
    assert!(
        threads.len() >= 2,
        "ccx called the UMAT from {threads:?} only"
    );
    let (p1, p2) = (final_points(&read_trace(&one)), final_points(&t2));
    assert_eq!(p1.len(), p2.len());
    let mut worst = 0.0f64;
    for (k, (_, s1)) in &p1 {
        let (_, s2) = p2[k];
        for i in 0..4 {
            worst = worst.max((s1[i] - s2[i]).abs() / 1e5);
        }
    }
    assert!(worst < 1e-9, "DP stresses differ by {worst:e} of 100 kPa");
    let (c1, c2) = (
        read_curve(&one.join("curve.csv")),
        read_curve(&two.join("curve.csv")),
    );
    assert_eq!(c1.len(), c2.len());
    for (a, b) in c1.iter().zip(&c2) {
        assert!(rel(a["platen_force_N_per_m"], b["platen_force_N_per_m"]) < 1e-6);
        assert_eq!(a["iterations"], b["iterations"]);
    }
    // DEM: 2 threads within the DEM noise of 1 thread.
    let (_, _, noise) = dem_noise();
    let scene = write_scene(&quick_dem(), "quick-t2");
    let dem2 = tmp_dir("ccx-quick-2");
    run_ccx(scene.to_str().unwrap(), &dem2, 2, &[]);
    let (d1, d2) = (
        read_curve(&ccx_quick_1().join("curve.csv")),
        read_curve(&dem2.join("curve.csv")),
    );
    assert_eq!(d1.len(), d2.len());
    let mut worst_q = 0.0f64;
    for (a, b) in d1.iter().zip(&d2) {
        let d = (a["deviatoric_stress_Pa"] - b["deviatoric_stress_Pa"]).abs();
        worst_q = worst_q.max(d);
        assert!(
            d <= 2.0 * noise,
            "DEM q with 2 threads differs by {d} Pa (noise {noise})"
        );
    }
    let dem_threads: BTreeSet<String> =
        read_trace(&dem2).iter().map(|c| c.thread.clone()).collect();
    assert!(dem_threads.len() >= 2);
    eprintln!(
        "ccx threads: DP 2 threads vs 1 within {worst:.1e} of 100 kPa (trace), DEM q within \
         {worst_q:.0} Pa (noise {noise:.0} Pa)"
    );
    done(&["ccx-dp-t1", "ccx-dp-t2", "ccx-quick-2", "quick-t2-scene"]);
}
