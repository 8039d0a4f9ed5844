//! Long runs at the extremes (issue 19; docs/stability.md).
//!
//! ```text
//! cargo run --release --example long_run -- dem [STEPS] [COUNT]
//! cargo run --release --example long_run -- biaxial [AXIAL_STRAIN] [OUT_DIR] [ACCEPT_TOLERANCE] [EXTRA_TOML]
//! cargo run --release --example long_run -- check-curve OUT_DIR
//! ```
//!
//! `dem`: a packed RVE (COUNT discs, default 400) is driven for STEPS DEM steps (default 10⁶)
//! through three phases and the energy and stress are reported, with the bounds a test would
//! check: (1) a quarter of the steps at a fixed cell **without damping** from a state just
//! deformed by 1e-3 axial strain and not relaxed — a conservative system apart from friction, so
//! kinetic + elastic energy must never rise above its start (the central-difference scheme's
//! own O(dt²) ripple aside); (2) a quarter of strain-driven shear cycles ±1 % with the paper's
//! damping — stress bounded; (3) the rest: the paper's drained biaxial test, axial compression
//! to 20 % spread over the remaining steps with the lateral stress servo-held at p0 — stress
//! bounded (a few p0) and finite.
//!
//! `biaxial`: the multiscale biaxial test of the Rust Q1 host (`quick` preset, 32 RVEs of 150
//! discs) taken to AXIAL_STRAIN (default 0.15), optionally with `solver.accept_tolerance` set to
//! ACCEPT_TOLERANCE (the quick preset's 1e-2; the fast presets use 3e-2) and EXTRA_TOML appended
//! (`\n` for new lines), through the host binary: it must end without a
//! crash, either at the target or at a clean cut-back stop with a checkpoint, never with NaN.
//! The host is called by [`biaxial_host`] only, so that it can be repointed when it moves.

use grainmat::dem::Assembly;
use grainmat::rve::driver::strain_update;
use grainmat::rve::{generate, Control, RveScene, Servo, UpdateSpec};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Long runs at the extremes: a DEM run of bounded energy and stress, the biaxial host to large
/// strain, and the check of a host's curve.
#[derive(clap::Parser)]
#[command(name = "long_run")]
enum LongRun {
    /// A packed RVE driven for STEPS DEM steps through three phases.
    Dem {
        /// DEM steps (a number, e.g. 1e6).
        #[arg(default_value = "1e6", value_parser = parse_count)]
        steps: u64,
        /// Discs of the RVE.
        #[arg(default_value_t = 400)]
        count: usize,
    },
    /// The Rust Q1 host's `quick` preset taken to AXIAL_STRAIN.
    Biaxial {
        #[arg(default_value_t = 0.15)]
        axial_strain: f64,
        #[arg(default_value = "out/long-run-biaxial")]
        out_dir: PathBuf,
        /// `solver.accept_tolerance` (the preset's when not given).
        accept_tolerance: Option<f64>,
        /// TOML appended to the preset (`\n` for new lines).
        #[arg(default_value = "")]
        extra_toml: String,
    },
    /// Increments, last axial strain and non-finite columns of OUT_DIR/curve.csv.
    CheckCurve { out_dir: PathBuf },
}

fn main() {
    use clap::Parser;
    match LongRun::parse() {
        LongRun::Dem { steps, count } => {
            let r = dem_long_run(steps, count);
            println!("{}", serde_json::to_string_pretty(&r).unwrap());
            if !r.ok {
                std::process::exit(1);
            }
        }
        LongRun::Biaxial {
            axial_strain,
            out_dir,
            accept_tolerance,
            extra_toml,
        } => {
            std::process::exit(biaxial_long_run(
                axial_strain,
                accept_tolerance,
                &extra_toml,
                &out_dir,
            ));
        }
        LongRun::CheckCurve { out_dir } => {
            let (rows, last, bad) = check_curve(&out_dir.join("curve.csv"));
            println!(
                "{rows} increments, last axial strain {last:.5}, non-finite mechanical column: {bad}, checkpoint: {}",
                out_dir.join("checkpoint.bin").exists()
            );
            std::process::exit(i32::from(bad));
        }
    }
}

fn parse_count(s: &str) -> Result<u64, String> {
    match s.parse::<f64>() {
        Ok(v) if v >= 1.0 && v.is_finite() => Ok(v as u64),
        _ => Err(format!("{s} is not a count >= 1")),
    }
}

/// What the DEM long run measured.
#[derive(Debug, serde::Serialize)]
pub struct DemReport {
    pub discs: usize,
    pub steps: u64,
    pub wall_seconds: f64,
    pub p0: f64,
    /// Phase 1 (fixed cell, no damping): energy at the start and its largest and final values.
    pub undamped_energy_start: f64,
    pub undamped_energy_max: f64,
    pub undamped_energy_end: f64,
    /// Largest |σ| component over the whole run, over p0.
    pub max_stress_over_p0: f64,
    /// The same, at the end of each phase (running maximum).
    pub max_stress_over_p0_by_phase: [f64; 3],
    /// Largest kinetic over elastic energy seen after phase 1 (the damped phases).
    pub max_kinetic_over_elastic_damped: f64,
    pub final_stress: [f64; 3],
    pub final_contacts: usize,
    pub ok: bool,
    pub failures: Vec<String>,
}

fn energy(a: &Assembly) -> f64 {
    a.particles.kinetic_energy() + a.elastic_energy()
}

/// The DEM long run (see the module docs).
pub fn dem_long_run(steps: u64, count: usize) -> DemReport {
    let t = Instant::now();
    let mut scene = RveScene::default();
    scene.particles.count = count;
    let p0 = scene.packing.p0;
    let (mut a, _) = generate(&scene, &mut |_, _| {}).expect("packing");
    let mut failures = Vec::new();
    let mut max_s = 0.0f64;
    let track = |a: &Assembly, max_s: &mut f64| {
        let s = a.stress();
        for v in s {
            *max_s = max_s.max(v.abs() / p0);
        }
    };
    // Phase 1: 1e-3 axial strain without relaxation, then a fixed cell and no damping.
    let quick = UpdateSpec {
        relax_max_steps: 0,
        ..scene.update.clone()
    };
    strain_update(&mut a, &[0.0, -1e-3, 0.0], 0.0, &quick).expect("deform");
    let mut undamped = scene.contact.clone();
    undamped.damping = 0.0;
    a.set_contact(undamped).unwrap();
    let e0 = energy(&a);
    let (mut emax, mut taken) = (e0, 0u64);
    let h = a.cell.h;
    let n1 = steps / 4;
    while taken < n1 {
        for _ in 0..100.min(n1 - taken) {
            a.step(&h).expect("undamped step");
            taken += 1;
        }
        let e = energy(&a);
        emax = emax.max(e);
        track(&a, &mut max_s);
    }
    let e_end = energy(&a);
    let mut max_phase = [max_s, 0.0, 0.0];
    // The central-difference scheme conserves a modified energy: the ripple of KE + PE at
    // these time steps is well below 1 % (measured); friction can only take energy out.
    if emax > 1.01 * e0 || emax.is_nan() {
        failures.push(format!("undamped energy rose from {e0:e} to {emax:e} J"));
    }
    // Phase 2: drained shear cycles between γ = ±1 % at 1e-5 per step (4000 steps a cycle),
    // σxx and σyy servo-held at −p0, with the paper's damping.
    a.set_contact(scene.contact.clone()).unwrap();
    let mut ke_ratio = 0.0f64;
    let n2 = taken + steps / 4;
    let mut servo = Servo::new(&a, 0.3, 1e-4);
    let mut k = 0u64;
    while taken < n2 {
        let phase = k % 4000;
        let sign = if (1000..3000).contains(&phase) {
            -1.0
        } else {
            1.0
        };
        let ctrl = [
            Control::Stress(-p0),
            Control::Stress(-p0),
            Control::StrainPerStep(sign * 1e-5),
        ];
        servo.step(&mut a, &ctrl).expect("shear cycle step");
        taken += 1;
        k += 1;
        if k % 100 == 0 {
            track(&a, &mut max_s);
            let pe = a.elastic_energy();
            if pe > 0.0 {
                ke_ratio = ke_ratio.max(a.particles.kinetic_energy() / pe);
            }
        }
    }
    max_phase[1] = max_s;
    // Phase 3: the paper's biaxial test: axial compression to 20 % at a constant rate spread
    // over the remaining steps, lateral stress servo-held at −p0, no shear stress.
    let n3 = steps.saturating_sub(taken).max(1);
    let rate = 0.2 / n3 as f64;
    let ctrl = [
        Control::Stress(-p0),
        Control::StrainPerStep(-rate),
        Control::Stress(0.0),
    ];
    // Lateral servo rate: up to 10× the axial rate (a dense packing dilates faster than it
    // is compressed).
    let mut servo = Servo::new(&a, 0.3, 10.0 * rate);
    while taken < steps {
        for _ in 0..100.min(steps - taken) {
            servo.step(&mut a, &ctrl).expect("biaxial step");
            taken += 1;
        }
        track(&a, &mut max_s);
        let pe = a.elastic_energy();
        if pe > 0.0 {
            ke_ratio = ke_ratio.max(a.particles.kinetic_energy() / pe);
        }
    }
    max_phase[2] = max_s;
    let s = a.stress();
    if !s.iter().all(|v| v.is_finite()) || !max_s.is_finite() {
        failures.push(format!("non-finite stress {s:?}"));
    }
    // A frictional packing in a drained biaxial test: the axial stress peaks at a few p0
    // (q/p below 1 for φ = 0.5 rad discs), never orders of magnitude above it.
    if max_s > 10.0 {
        failures.push(format!("stress reached {max_s:.3} p0"));
    }
    DemReport {
        discs: count,
        steps: taken,
        wall_seconds: t.elapsed().as_secs_f64(),
        p0,
        undamped_energy_start: e0,
        undamped_energy_max: emax,
        undamped_energy_end: e_end,
        max_stress_over_p0: max_s,
        max_stress_over_p0_by_phase: max_phase,
        max_kinetic_over_elastic_damped: ke_ratio,
        final_stress: s,
        final_contacts: a.contact_count(),
        ok: failures.is_empty(),
        failures,
    }
}

/// Rows of `curve.csv`, the last axial strain, and whether any of the host's mechanical
/// columns (everything before the `ellipticity_*` columns, which are NaN when not probed,
/// except `cov_deq_window`, NaN by design outside its window) is not finite.
pub fn check_curve(path: &Path) -> (usize, f64, bool) {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let mech = header
        .iter()
        .position(|h| h.starts_with("ellipticity"))
        .unwrap_or(header.len());
    let (mut rows, mut last, mut bad) = (0, 0.0, false);
    for l in lines {
        let cols: Vec<&str> = l.split(',').collect();
        for (c, h) in cols.iter().zip(&header).take(mech) {
            // NaN by design while the host's localization window is open or after its onset.
            if *h == "cov_deq_window" {
                continue;
            }
            match c.parse::<f64>() {
                Ok(v) if v.is_finite() => {}
                _ => bad = true,
            }
        }
        if let Some(v) = cols.get(1).and_then(|c| c.parse::<f64>().ok()) {
            last = v;
        }
        rows += 1;
    }
    (rows, last, bad)
}

/// The Rust Q1 biaxial host binary (`cargo build --release --bin biaxial`): `GM_BIAXIAL_HOST`,
/// else `biaxial` in the profile directory above this example's (`target/release/`).
pub fn biaxial_host() -> PathBuf {
    if let Ok(p) = std::env::var("GM_BIAXIAL_HOST") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let examples = exe.parent().unwrap();
    examples.parent().unwrap_or(examples).join("biaxial")
}

/// The `quick` preset with its axial strain raised to `strain`, run through the host binary.
/// Returns the exit code for `main`: 0 when the run reached the target or stopped cleanly.
pub fn biaxial_long_run(
    strain: f64,
    accept_tolerance: Option<f64>,
    extra_toml: &str,
    out: &Path,
) -> i32 {
    let host = biaxial_host();
    let preset = Command::new(&host)
        .args(["--print-preset", "quick"])
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", host.display()));
    assert!(preset.status.success(), "cannot print the quick preset");
    let text = String::from_utf8(preset.stdout).unwrap();
    let text = text.replace("axial_strain = 0.01", &format!("axial_strain = {strain}"));
    assert!(text.contains(&format!("axial_strain = {strain}")));
    let text = match accept_tolerance {
        Some(a) => {
            let t = text.replace(
                "accept_tolerance = 1e-2 ",
                &format!("accept_tolerance = {a:e} "),
            );
            assert!(
                t.contains(&format!("accept_tolerance = {a:e} ")),
                "no accept_tolerance in quick"
            );
            t
        }
        None => text,
    };
    // Extra TOML (e.g. a `[material.law.rve.update]` table) appended to the scene.
    let text = format!("{text}\n{}\n", extra_toml.replace("\\n", "\n"));
    std::fs::create_dir_all(out).unwrap();
    let scene = out.join("quick-long.toml");
    std::fs::write(&scene, text).unwrap();
    let t = Instant::now();
    let run = Command::new(&host)
        .arg(&scene)
        .args(["--quiet", "--json", "--out"])
        .arg(out)
        .output()
        .unwrap();
    let wall = t.elapsed().as_secs_f64();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    let (rows, last_strain, nan_in_curve) = check_curve(&out.join("curve.csv"));
    println!("curve.csv: {rows} increments, last axial strain {last_strain:.5}");
    let checkpoint = out.join("checkpoint.bin").exists();
    println!(
        "exit {:?}, {wall:.1} s, checkpoint {checkpoint}, NaN/inf in curve.csv: {nan_in_curve}",
        run.status.code()
    );
    println!("{}", stdout.lines().last().unwrap_or(""));
    if !stderr.trim().is_empty() {
        println!("stderr (last lines):");
        for l in stderr
            .lines()
            .rev()
            .take(5)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
        {
            println!("  {l}");
        }
    }
    // A crash is a signal or a panic's exit 101; a clean stop is 0 or the host's own error
    // exit with a checkpoint behind it.
    let crashed = run.status.code().is_none() || run.status.code() == Some(101);
    if crashed || nan_in_curve || (!run.status.success() && !checkpoint) {
        1
    } else {
        0
    }
}
