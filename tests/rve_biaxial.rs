//! The paper's Fig. 1 behaviour at CI size: drained biaxial compression from 300 kPa of dense,
//! medium and loose 400-disc RVEs.

use grainmat::rve::element_test::{run_element_test, CellShear, ElementSummary, ElementTest};
use grainmat::rve::{generate, PackingState, RveScene};

/// The summary and the largest raw q/p over the first 4 % of axial strain.
fn biaxial(state: PackingState, seed: u64) -> (ElementSummary, f64) {
    let mut scene = RveScene::default();
    scene.particles.count = 400;
    scene.packing.state = state;
    scene.packing.seed = seed;
    let (mut a, rep) = generate(&scene, &mut |_, _| {}).unwrap();
    let test = ElementTest::Biaxial {
        axial_strain: 0.12,
        confining: 300e3,
        shear: CellShear::Fixed,
    };
    let (rows, s) = run_element_test(&mut a, &test, 1e-5, 200, &mut |_, _| {}).unwrap();
    assert_eq!(s.e0, rep.e0);
    // Drained: the lateral stress is held at −300 kPa, within 1 % on average and 8 % at any
    // record (a 400-disc RVE fluctuates).
    let errs: Vec<f64> = rows[1..]
        .iter()
        .map(|r| (r.stress[0] + 300e3).abs() / 300e3)
        .collect();
    let mean_err = errs.iter().sum::<f64>() / errs.len() as f64;
    assert!(mean_err < 0.01, "mean lateral stress error {mean_err}");
    assert!(
        errs.iter().all(|e| *e < 0.08),
        "lateral stress error up to {:?}",
        errs.iter().cloned().fold(0.0, f64::max)
    );
    let early = rows
        .iter()
        .filter(|r| r.strain[1].abs() <= 0.04 && r.p > 0.0)
        .map(|r| r.q / r.p)
        .fold(0.0f64, f64::max);
    eprintln!("{state:?} seed {seed}: {s:?}, early max q/p {early:.4}");
    (s, early)
}

#[test]
fn dense_peaks_and_dilates_loose_contracts_without_peak_medium_between() {
    let mut dense = Vec::new();
    let mut medium = Vec::new();
    let mut loose = Vec::new();
    let mut dense_early = Vec::new();
    for seed in [1, 2] {
        let (d, early) = biaxial(PackingState::Dense, seed);
        dense.push(d);
        dense_early.push(early);
        medium.push(biaxial(PackingState::Medium, seed).0);
        loose.push(biaxial(PackingState::Loose, seed).0);
    }
    let mean = |v: &[ElementSummary], f: fn(&ElementSummary) -> f64| {
        v.iter().map(f).sum::<f64>() / v.len() as f64
    };
    for (d, early) in dense.iter().zip(&dense_early) {
        // A clear peak above the residual value, reached early (the largest q/p of the first
        // 4 % is the peak up to a later stick-slip excursion of a 400-disc RVE, which a
        // round-off change of the kernels can move), and net dilation.
        assert!(d.peak_q_over_p > 1.2 * d.final_q_over_p, "dense: {d:?}");
        assert!(
            *early > 1.2 * d.final_q_over_p,
            "dense early peak {early}: {d:?}"
        );
        assert!(
            *early >= 0.95 * d.peak_q_over_p,
            "dense early peak {early}: {d:?}"
        );
        assert!(d.final_volumetric_strain < -0.02, "dense dilates: {d:?}");
    }
    for l in &loose {
        // No marked peak: q/p hardens to its maximum only at large strain (or barely exceeds
        // the residual), and the sample contracts first.
        assert!(
            l.axial_strain_at_peak > 0.04 || l.peak_q_over_p < 1.1 * l.final_q_over_p,
            "loose: {l:?}"
        );
        assert!(l.max_contraction > 0.003, "loose contracts: {l:?}");
    }
    let e0 = |s: &ElementSummary| s.e0;
    let peak = |s: &ElementSummary| s.peak_q_over_p;
    let dil = |s: &ElementSummary| -s.final_volumetric_strain;
    assert!(mean(&dense, e0) < mean(&medium, e0) && mean(&medium, e0) < mean(&loose, e0));
    assert!(mean(&dense, peak) > mean(&medium, peak) && mean(&medium, peak) > mean(&loose, peak));
    assert!(mean(&dense, dil) > mean(&medium, dil) && mean(&medium, dil) > mean(&loose, dil));
}

#[test]
fn packing_is_deterministic_and_reports_its_state() {
    let mut scene = RveScene::default();
    scene.particles.count = 200;
    let (a, r1) = generate(&scene, &mut |_, _| {}).unwrap();
    let (b, r2) = generate(&scene, &mut |_, _| {}).unwrap();
    assert_eq!(r1.e0.to_bits(), r2.e0.to_bits());
    assert_eq!(
        postcard::to_stdvec(&a).unwrap(),
        postcard::to_stdvec(&b).unwrap()
    );
    // At p0 within the tolerance, in equilibrium, with the working friction.
    let s = a.stress();
    assert!((s[0] + 300e3).abs() < 0.005 * 300e3 && (s[1] + 300e3).abs() < 0.005 * 300e3);
    assert!(r1.state.unbalanced < 2e-3);
    assert_eq!(a.contact.friction_angle, 0.5);
    assert!(
        r1.e0 > 0.1 && r1.e0 < 0.3,
        "2D disc packing void ratio {}",
        r1.e0
    );
    assert!(r1.state.mean_overlap_ratio < 0.02);
    // A different seed gives a different packing.
    scene.packing.seed = 2;
    let (c, _) = generate(&scene, &mut |_, _| {}).unwrap();
    assert_ne!(a.particles.x, c.particles.x);
}

#[test]
fn bad_scenes_are_refused_with_the_reason() {
    let mut scene = RveScene::default();
    scene.contact.ec = 1e5; // far too soft for 300 kPa
    let e = scene.validate().unwrap_err();
    assert!(e.message.contains("overlap"), "{}", e.message);
    let e = grainmat::error::parse_scene::<RveScene>("[particles]\ncount = 10\nradius = 3\n")
        .unwrap_err();
    assert!(e.message.contains("radius"), "{}", e.message);
    let mut scene = RveScene::default();
    scene.particles.count = 3; // a cell of 3 discs cannot hold a 6 mm disc twice its cutoff
    let e = generate(&scene, &mut |_, _| {}).unwrap_err();
    assert!(e.message.contains("too small"), "{}", e.message);
}

/// A 400-disc dense RVE to 3 % axial strain at 300 kPa with the cell's shear `shear`.
fn short_biaxial(
    shear: CellShear,
) -> (
    Vec<grainmat::rve::element_test::Record>,
    ElementSummary,
    f64,
) {
    let mut scene = RveScene::default();
    scene.particles.count = 400;
    scene.packing.seed = 1;
    let (mut a, rep) = generate(&scene, &mut |_, _| {}).unwrap();
    let test = ElementTest::Biaxial {
        axial_strain: 0.03,
        confining: 300e3,
        shear,
    };
    let (rows, s) = run_element_test(&mut a, &test, 1e-5, 50, &mut |_, _| {}).unwrap();
    (rows, s, rep.e0)
}

#[test]
fn fixed_shear_keeps_gamma_zero_free_keeps_shear_stress_zero_both_agree_to_the_peak() {
    let (fixed, sf, e0) = short_biaxial(CellShear::Fixed);
    let (free, sr, _) = short_biaxial(CellShear::Free);
    assert_eq!(sf.cell_shear, Some(CellShear::Fixed));
    assert_eq!(sr.cell_shear, Some(CellShear::Free));
    assert_eq!(fixed.len(), free.len());
    // Fixed: the cell never shears (γxy = 0 to round-off), while the packing carries a shear
    // stress (so the condition is a real constraint, not a side effect of symmetry).
    for r in &fixed {
        assert!(r.strain[2].abs() < 1e-12, "fixed: γxy = {:e}", r.strain[2]);
    }
    assert!(sf.max_abs_shear_strain < 1e-12, "{sf:?}");
    assert!(
        sf.max_abs_shear_stress_ratio > 5e-3,
        "fixed: σxy/p up to {sf:?}"
    );
    // Free: the servo holds σxy near zero (0.5 % of p at any record) and the cell shears.
    for r in free.iter().skip(1) {
        assert!(
            r.stress[2].abs() < 5e-3 * r.p,
            "free: σxy/p = {} at step {}",
            r.stress[2] / r.p,
            r.step
        );
    }
    assert!(
        sr.max_abs_shear_strain > 1e-4,
        "free: the cell did not shear: {sr:?}"
    );
    // Both are the same test up to the peak (q/p within 0.01 up to 1.5 % axial strain, the peaks
    // within 3 %), and both are drained at 300 kPa.
    for (a, b) in fixed.iter().zip(&free) {
        assert_eq!(a.step, b.step);
        if -a.strain[1] <= 0.015 && a.p > 0.0 {
            let d = a.q / a.p - b.q / b.p;
            assert!(d.abs() < 0.01, "q/p differs by {d} at step {}", a.step);
        }
    }
    assert!(
        (sf.peak_q_over_p - sr.peak_q_over_p).abs() < 0.03 * sf.peak_q_over_p,
        "peaks: fixed {sf:?}, free {sr:?}"
    );
    assert!(sf.peak_q_over_p > 0.4, "dense peak {sf:?}");
    for r in fixed.iter().chain(&free).skip(1) {
        assert!(
            (r.stress[0] + 300e3).abs() < 0.05 * 300e3,
            "σxx {}",
            r.stress[0]
        );
    }
    // εv is the exact area change: the void ratio follows e = (1 + e0)(1 − εv) − 1.
    for r in fixed.iter().chain(&free) {
        let e = (1.0 + e0) * (1.0 - r.eps_v) - 1.0;
        assert!((e - r.void_ratio).abs() < 1e-9, "{e} vs {}", r.void_ratio);
    }
}

#[test]
fn element_tests_default_to_fixed_shear() {
    let t: ElementTest =
        serde_json::from_str(r#"{"kind":"biaxial","axial_strain":0.1,"confining":3e5}"#).unwrap();
    assert_eq!(
        t,
        ElementTest::Biaxial {
            axial_strain: 0.1,
            confining: 3e5,
            shear: CellShear::Fixed
        }
    );
    let t: ElementTest =
        serde_json::from_str(r#"{"kind":"isotropic","p_final":6e5,"shear":"free"}"#).unwrap();
    assert_eq!(
        t,
        ElementTest::Isotropic {
            p_final: 6e5,
            shear: CellShear::Free
        }
    );
    assert!(serde_json::from_str::<ElementTest>(
        r#"{"kind":"biaxial","axial_strain":0.1,"confining":3e5,"shear":"sideways"}"#
    )
    .is_err());
}

#[test]
fn cli_summary_records_the_shear_condition() {
    let dir = std::env::temp_dir().join(format!("grainmat-rve-shear-{}", std::process::id()));
    let bin = env!("CARGO_BIN_EXE_grainmat");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let pack = dir.join("pack");
    let pack_s = pack.to_str().unwrap();
    run(&[
        "pack",
        "--particles",
        "200",
        "--seed",
        "3",
        "--out",
        pack_s,
        "--quiet",
    ]);
    let packing = pack.join("packing.json");
    for (flag, want) in [
        (None, "fixed"),
        (Some("free"), "free"),
        (Some("fixed"), "fixed"),
    ] {
        let out = dir.join(format!("rve-{want}-{}", flag.is_some()));
        let mut args = vec![
            "rve",
            "--packing",
            packing.to_str().unwrap(),
            "--strain",
            "0.002",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ];
        if let Some(f) = flag {
            args.extend(["--shear", f]);
        }
        run(&args);
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(s["cell_shear"], want, "{s}");
        assert_eq!(s["test"]["shear"], want, "{s}");
    }
    let bad = std::process::Command::new(bin)
        .args([
            "rve",
            "--packing",
            packing.to_str().unwrap(),
            "--shear",
            "sideways",
        ])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn isotropic_compression_takes_the_shear_condition_too() {
    let mut scene = RveScene::default();
    scene.particles.count = 200;
    scene.packing.seed = 2;
    let (a0, _) = generate(&scene, &mut |_, _| {}).unwrap();
    for shear in [CellShear::Fixed, CellShear::Free] {
        let mut a = a0.clone();
        let test = ElementTest::Isotropic {
            p_final: 400e3,
            shear,
        };
        let (rows, s) = run_element_test(&mut a, &test, 1e-5, 20, &mut |_, _| {}).unwrap();
        assert_eq!(s.cell_shear, Some(shear));
        let last = rows.last().unwrap();
        assert!(
            (last.p - 400e3).abs() < 0.01 * 400e3,
            "{shear:?}: p = {}",
            last.p
        );
        // Isotropic compression contracts.
        assert!(last.eps_v > 0.0, "{shear:?}: εv = {}", last.eps_v);
        match shear {
            CellShear::Fixed => assert!(s.max_abs_shear_strain < 1e-12, "{s:?}"),
            CellShear::Free => assert!(
                last.stress[2].abs() < 5e-3 * last.p,
                "free: σxy/p = {}",
                last.stress[2] / last.p
            ),
        }
    }
}
