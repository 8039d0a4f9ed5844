//! Long runs at the extremes (issue 19; docs/stability.md).
//!
//! ```text
//! cargo run --release --example long_run -- dem [STEPS] [COUNT]
//! cargo run --release --example long_run -- biaxial [AXIAL_STRAIN] [OUT_DIR]
//! ```
//!
//! `dem`: a packed RVE (COUNT discs, default 400) is driven for STEPS DEM steps (default 10⁶)
//! through three phases and the energy and stress are reported, with the bounds a test would
//! check: (1) a quarter of the steps at a fixed cell **without damping** from a state just
//! deformed by 1e-3 axial strain and not relaxed — a conservative system apart from friction, so
//! kinetic + elastic energy must never rise above its start (the central-difference scheme's
//! own O(dt²) ripple aside); (2) a quarter of strain-driven shear cycles ±0.5 % with the paper's
//! damping — stress bounded; (3) the rest: biaxial compression at constant lateral strain to
//! as far as the steps go, then at a fixed cell — stress bounded and finite.
//!
//! `biaxial`: the multiscale biaxial test of the Rust Q1 host (`quick` preset, 32 RVEs of 150
//! discs) taken to AXIAL_STRAIN (default 0.15) through the host binary: it must end without a
//! crash, either at the target or at a clean cut-back stop with a checkpoint, never with NaN.
//! The host is called by [`biaxial_host`] only, so that it can be repointed when it moves.

use grainmat::dem::Assembly;
use grainmat::math::Mat2;
use grainmat::rve::driver::strain_update;
use grainmat::rve::{generate, RveScene, UpdateSpec};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("dem") => {
            let steps = args.get(1).map_or(1_000_000, |s| parse_count(s));
            let count = args.get(2).map_or(400, |s| parse_count(s) as usize);
            let r = dem_long_run(steps, count);
            println!("{}", serde_json::to_string_pretty(&r).unwrap());
            if !r.ok {
                std::process::exit(1);
            }
        }
        Some("biaxial") => {
            let strain: f64 = args
                .get(1)
                .map_or(0.15, |s| s.parse().expect("AXIAL_STRAIN"));
            let out = PathBuf::from(
                args.get(2)
                    .cloned()
                    .unwrap_or_else(|| "out/long-run-biaxial".into()),
            );
            std::process::exit(biaxial_long_run(strain, &out));
        }
        _ => {
            eprintln!(
                "usage: long_run dem [STEPS] [COUNT] | long_run biaxial [AXIAL_STRAIN] [OUT_DIR]"
            );
            std::process::exit(2);
        }
    }
}

fn parse_count(s: &str) -> u64 {
    s.parse::<f64>().expect("a number") as u64
}

/// What the DEM long run measured.
#[derive(serde::Serialize)]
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
    let mut track = |a: &Assembly, max_s: &mut f64| {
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
    // The central-difference scheme conserves a modified energy: the ripple of KE + PE at
    // these time steps is well below 1 % (measured); friction can only take energy out.
    if !(emax <= 1.01 * e0) {
        failures.push(format!("undamped energy rose from {e0:e} to {emax:e} J"));
    }
    // Phase 2: shear cycles ±0.5 % with the paper's damping, relaxing after each update.
    a.set_contact(scene.contact.clone()).unwrap();
    let spec = scene.update.clone();
    let mut ke_ratio = 0.0f64;
    let n2 = taken + steps / 4;
    let mut k = 0u64;
    while taken < n2 {
        let sign = if (k / 10) % 2 == 0 { 1.0 } else { -1.0 };
        let o = strain_update(&mut a, &[0.0, 0.0, sign * 1e-3], 0.0, &spec).expect("cycle");
        taken += o.deform_steps + o.relax_steps;
        k += 1;
        track(&a, &mut max_s);
        let pe = a.elastic_energy();
        if pe > 0.0 {
            ke_ratio = ke_ratio.max(a.particles.kinetic_energy() / pe);
        }
    }
    // Phase 3: biaxial compression at constant lateral strain, 1e-3 per update, up to 20 %.
    let mut axial = 0.0;
    while taken < steps {
        if axial < 0.2 {
            let o = strain_update(&mut a, &[0.0, -1e-3, 0.0], 0.0, &spec).expect("compression");
            taken += o.deform_steps + o.relax_steps;
            axial += 1e-3;
        } else {
            a.step(&a.cell.h.clone()).expect("fixed-cell step");
            taken += 1;
        }
        track(&a, &mut max_s);
        let pe = a.elastic_energy();
        if pe > 0.0 {
            ke_ratio = ke_ratio.max(a.particles.kinetic_energy() / pe);
        }
    }
    let s = a.stress();
    if !s.iter().all(|v| v.is_finite()) || !max_s.is_finite() {
        failures.push(format!("non-finite stress {s:?}"));
    }
    // A frictional packing at constant lateral strain and p0 = 300 kPa: stresses of a few p0,
    // never orders of magnitude above it.
    if max_s > 20.0 {
        failures.push(format!("stress reached {max_s:.3} p0"));
    }
    let _ = Mat2::identity();
    DemReport {
        discs: count,
        steps: taken,
        wall_seconds: t.elapsed().as_secs_f64(),
        p0,
        undamped_energy_start: e0,
        undamped_energy_max: emax,
        undamped_energy_end: e_end,
        max_stress_over_p0: max_s,
        max_kinetic_over_elastic_damped: ke_ratio,
        final_stress: s,
        final_contacts: a.contact_count(),
        ok: failures.is_empty(),
        failures,
    }
}

/// The Rust Q1 biaxial host binary (`cargo build --release --example biaxial`). The one place
/// that names it: repoint here when the host moves to its own crate.
pub fn biaxial_host() -> PathBuf {
    if let Ok(p) = std::env::var("GM_BIAXIAL_HOST") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().join("biaxial")
}

/// The `quick` preset with its axial strain raised to `strain`, run through the host binary.
/// Returns the exit code for `main`: 0 when the run reached the target or stopped cleanly.
pub fn biaxial_long_run(strain: f64, out: &Path) -> i32 {
    let host = biaxial_host();
    let preset = Command::new(&host)
        .args(["--print-preset", "quick"])
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", host.display()));
    assert!(preset.status.success(), "cannot print the quick preset");
    let text = String::from_utf8(preset.stdout).unwrap();
    let text = text.replace("axial_strain = 0.01", &format!("axial_strain = {strain}"));
    assert!(text.contains(&format!("axial_strain = {strain}")));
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
    let curve = std::fs::read_to_string(out.join("curve.csv")).unwrap_or_default();
    let nan_in_curve = curve.contains("NaN") || curve.contains("nan") || curve.contains("inf");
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
