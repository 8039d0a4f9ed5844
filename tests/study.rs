//! The study's machinery measures what it claims (examples/study): the Pareto front of a
//! synthetic set is the brute-force one; errors below the reference's scatter are not claimed;
//! the element-test metrics read known curves right; the DEM cost counted grows as the strain
//! per step shrinks; the seed-to-seed scatter of an RVE shrinks from 100 to 1000 discs; and
//! the host levels name their run folders by the scene's physics and read completed runs back.

#[path = "../examples/study/bvp.rs"]
#[allow(dead_code)]
mod bvp;
#[path = "../examples/study/pareto.rs"]
#[allow(dead_code)]
mod pareto;
#[path = "../examples/study/rve.rs"]
#[allow(dead_code)]
mod rve;

use grainmat::rve::element_test::{ElementSummary, Record};
use pareto::{cheapest_within, error_stat, pareto_front, sd};
use rve::{RveSetting, SequenceOptions};

/// Brute force: `k` is on the front when no point dominates it.
fn dominated(pts: &[(f64, f64)], k: usize) -> bool {
    let (c, e) = pts[k];
    pts.iter().enumerate().any(|(j, &(cj, ej))| {
        j != k
            && cj <= c
            && ej <= e
            && (cj < c || ej < e || j < k)
            && cj.is_finite()
            && ej.is_finite()
    })
}

#[test]
fn pareto_front_of_synthetic_sets_is_the_brute_force_one() {
    // A hand-made set: 0, 2, 4 on the front; 1 dominated by 0; 3 dominated by 2; 5 a duplicate
    // of 2 (only the first kept); 6 NaN; 7 infinitely expensive.
    let pts = [
        (1.0, 0.5),
        (2.0, 0.6),
        (3.0, 0.1),
        (3.0, 0.2),
        (10.0, 0.01),
        (3.0, 0.1),
        (0.5, f64::NAN),
        (f64::INFINITY, 0.0),
    ];
    assert_eq!(pareto_front(&pts), vec![0, 2, 4]);
    assert_eq!(cheapest_within(&pts, 0.2), Some(2));
    assert_eq!(cheapest_within(&pts, 0.05), Some(4));
    assert_eq!(cheapest_within(&pts, 0.001), None);
    // Pseudo-random sets (with ties on a coarse grid) against the definition.
    let mut x: u64 = 12345;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((x >> 33) % 20) as f64
    };
    for _ in 0..200 {
        let n = 1 + (next() as usize) * 2;
        let pts: Vec<(f64, f64)> = (0..n).map(|_| (next(), next())).collect();
        let front = pareto_front(&pts);
        let brute: Vec<usize> = (0..n).filter(|&k| !dominated(&pts, k)).collect();
        let mut sorted = front.clone();
        sorted.sort();
        assert_eq!(sorted, brute, "{pts:?}");
        // Sorted by cost, errors strictly decreasing along the front.
        for w in front.windows(2) {
            assert!(
                pts[w[0]].0 < pts[w[1]].0 && pts[w[0]].1 > pts[w[1]].1,
                "{pts:?}"
            );
        }
    }
}

#[test]
fn errors_below_the_reference_scatter_are_not_claimed() {
    let reference = [1.0, 1.1, 0.9];
    // Far off: resolved, rms of (1.5 - 1) relative to 1.
    let far = error_stat(&[1.5, 1.5], &reference);
    assert!((far.rel_rms - 0.5).abs() < 1e-12 && far.resolved);
    assert!((far.bias - 0.5).abs() < 1e-12);
    assert!((far.rel_floor - 0.1).abs() < 1e-12);
    // Within the reference's own scatter: not resolved, reported at the floor.
    let near = error_stat(&[1.05, 0.95], &reference);
    assert!((near.rel_rms - 0.05).abs() < 1e-12);
    assert!(!near.resolved);
    assert!((near.reported() - 0.1).abs() < 1e-12);
    // A biased setting with no scatter of its own still carries its bias.
    let biased = error_stat(&[1.2, 1.2, 1.2], &reference);
    assert!((biased.rel_rms - 0.2).abs() < 1e-12 && biased.sd == 0.0);
}

fn record(ea: f64, q: f64, p: f64, ev: f64) -> Record {
    Record {
        step: 0,
        strain: [0.0, -ea, 0.0],
        stress: [-(p - q), -(p + q), 0.0],
        p,
        q,
        eps_v: ev,
        eps_q: 0.0,
        void_ratio: 0.2,
        coordination: 4.0,
        coordination_nonrattler: 4.0,
        fabric: [0.5, 0.5, 0.0],
        fa: 0.1 + ea,
        unbalanced: 0.0,
        kinetic_energy: 0.0,
    }
}

#[test]
fn element_metrics_read_a_known_curve() {
    // q/p = 0.2 + 10 εa to the peak 0.4 at 2 %, then falling by 2.5 per unit strain (0.3 at
    // 1 %, 0.325 at 5 %); εv contracts to 0.5 % at 2 %, then dilates at −Δεv/Δεa = 0.4;
    // σa = p (1 + q/p) rises by 10 p per unit strain at first.
    let p = 300e3;
    let rows: Vec<Record> = (0..=600)
        .map(|k| {
            let ea = k as f64 * 1e-4;
            let qp = if ea < 0.02 {
                0.2 + 10.0 * ea
            } else {
                0.4 - 2.5 * (ea - 0.02)
            };
            let ev = if ea < 0.02 {
                0.25 * ea
            } else {
                0.005 - 0.4 * (ea - 0.02)
            };
            record(ea, qp * p, p, ev)
        })
        .collect();
    let s = ElementSummary {
        e0: 0.2,
        peak_q_over_p: 0.4,
        axial_strain_at_peak: 0.02,
        final_q_over_p: 0.3,
        final_volumetric_strain: rows.last().unwrap().eps_v,
        max_contraction: 0.005,
        final_coordination: 3.0,
        final_coordination_nonrattler: 3.4,
        cell_shear: None,
        max_abs_shear_strain: 0.0,
        max_abs_shear_stress_ratio: 0.0,
        dem_steps: 600,
        wall_s: 0.0,
    };
    let m = rve::element_metrics(&rows, &s);
    let close = |k: &str, v: f64, rel: f64| {
        assert!((m[k] - v).abs() <= rel * v.abs(), "{k}: {} vs {v}", m[k]);
    };
    close("qp_1pc", 0.3, 1e-3);
    close("qp_5pc", 0.325, 1e-3);
    close("q_1pc_kPa", 90.0, 1e-3);
    close("q_5pc_kPa", 97.5, 1e-3);
    close("dilatancy_max", 0.4, 1e-2);
    close("fa_5pc", 0.15, 1e-3);
    close("modulus_MPa", 10.0 * p / 1e6, 1e-2);
    close("ev_final", -0.011, 1e-9);
    close("peak_qp", 0.4, 1e-12);
}

/// A 100-disc packing (seed 1).
fn small_packing() -> (grainmat::dem::Assembly, RveSetting) {
    let s = RveSetting {
        discs: 100,
        ..RveSetting::default()
    };
    let (a, _) = rve::pack(&s, 1).expect("packing");
    (a, s)
}

#[test]
fn dem_cost_grows_as_the_strain_per_step_shrinks() {
    let (a, s) = small_packing();
    // Element test: exactly ⌈εa / rate⌉ DEM steps, counted by the machinery.
    let mut steps = Vec::new();
    for rate in [1e-4, 1e-5] {
        let set = RveSetting { rate, ..s.clone() };
        let m = rve::run_element(&a, 0, &set, 0.01).expect("element test");
        assert_eq!(m.dem_steps, (0.01 / rate).round() as u64, "rate {rate}");
        assert!(m.metrics["qp_1pc"] > 0.1, "{:?}", m.metrics);
        steps.push(m.dem_steps);
    }
    assert_eq!(steps[1], 10 * steps[0]);
    // Update sequence without relaxation: every update deforms over ⌈|Δε|max / rate⌉ steps
    // (the axial 1e-3 is the largest component), so the DEM steps counted over the updates are
    // updates × that; with relaxation the count can only grow.
    let dir = std::env::temp_dir().join(format!("grainmat-study-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("p100.json");
    rve::write_packing(&a, &file).unwrap();
    let opts = SequenceOptions {
        increment: 1e-3,
        axial_strain: 0.003,
        corrections: 1,
        levers: false,
    };
    let mut per_update = Vec::new();
    for rate in [1e-4, 1e-5] {
        let set = RveSetting {
            rate,
            relax_max_steps: 0,
            ..s.clone()
        };
        let m = rve::run_sequence(&set, &file.to_string_lossy(), &opts).expect("sequence");
        assert_eq!(m.rve_updates, 6, "3 increments x (1 correction + final)");
        assert_eq!(
            m.dem_steps,
            m.rve_updates * (1e-3 / rate).round() as u64,
            "rate {rate}"
        );
        per_update.push(m.dem_steps / m.rve_updates);
        let relaxed = RveSetting {
            relax_max_steps: 400,
            relax_tolerance: 1e-3,
            ..set
        };
        let r = rve::run_sequence(&relaxed, &file.to_string_lossy(), &opts).expect("sequence");
        assert!(
            r.dem_steps > m.dem_steps,
            "{} vs {}",
            r.dem_steps,
            m.dem_steps
        );
        assert!(r.metrics["qp_end"] > 0.05, "{:?}", r.metrics);
    }
    assert_eq!(per_update[1], 10 * per_update[0]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn seed_to_seed_scatter_shrinks_from_100_to_1000_discs() {
    // Twenty-four seeds at 100 discs (cheap), eight at 1000. The scatter of an RVE's
    // homogenized response falls about as 1/sqrt(N): an sd ratio of about 0.32 from 100 to
    // 1000 discs. The assertions allow 0.7 for q/p at 1 % and the Eq. 9 stiffness and 0.8 for
    // the peak q/p (a smoothed maximum, whose scatter falls more slowly): were the true ratio
    // 0.32, a sample ratio above 0.7 would have odds of about 0.15 % (F(7, 23) > 4.9). The
    // seeds are fixed, so a run is deterministic; the margin is there for engine changes.
    // The void ratio e0 is printed, not asserted: its scatter is set by where the compaction
    // stops (the packing's stress tolerance) more than by the RVE size.
    let mut by_size = Vec::new();
    for (discs, seeds) in [(100usize, 24u64), (1000, 8)] {
        let set = RveSetting {
            discs,
            rate: 1e-4,
            ..RveSetting::default()
        };
        let mut v: [Vec<f64>; 4] = Default::default();
        for seed in 1..=seeds {
            let (a, _) = rve::pack(&set, seed).expect("packing");
            let m = rve::run_element(&a, 0, &set, 0.02).expect("element test");
            for (k, name) in ["qp_1pc", "peak_qp", "eq9_d11_MPa", "e0"]
                .iter()
                .enumerate()
            {
                v[k].push(m.metrics[*name]);
            }
        }
        eprintln!(
            "{discs} discs: q/p at 1 % {:.4} ± {:.4}, peak q/p {:.4} ± {:.4}, Eq. 9 D11 {:.2} ± {:.2} MPa, e0 {:.4} ± {:.4}",
            pareto::mean(&v[0]),
            sd(&v[0]),
            pareto::mean(&v[1]),
            sd(&v[1]),
            pareto::mean(&v[2]),
            sd(&v[2]),
            pareto::mean(&v[3]),
            sd(&v[3]),
        );
        by_size.push(v);
    }
    let (small, large) = (&by_size[0], &by_size[1]);
    for (k, name, limit) in [
        (0, "q/p at 1 %", 0.7),
        (1, "peak q/p", 0.8),
        (2, "Eq. 9 D11", 0.7),
    ] {
        let ratio = sd(&large[k]) / sd(&small[k]);
        assert!(
            ratio < limit,
            "{name}: sd at 1000 discs / sd at 100 = {ratio:.3} (expected about 0.3, limit {limit})"
        );
        // The floor the study reports (the reference's relative scatter) shrinks alike.
        let fa = error_stat(&small[k], &small[k]).rel_floor;
        let fb = error_stat(&large[k], &large[k]).rel_floor;
        assert!(fb < fa, "{name}: floor {fb:.3e} vs {fa:.3e}");
    }
}

/// A scene's run folder is named by its physics: outputs do not change it, the seed and any
/// physical or numerical key do (so a hand-made run of the same scene can stand in for `--reuse`).
#[test]
fn host_run_folders_are_named_by_the_scenes_physics() {
    let base = "[mesh]\nnx = 6\nny = 10\n\n[solver]\ntolerance = 3e-3\n";
    let with_outputs = format!("{base}\n[output]\nvtu = true\nsave_every = 10\n");
    let respaced = "[solver]\ntolerance = 0.003\n[mesh]\nny = 10\nnx = 6\n[output]\nvtu = false\n";
    let n = bvp::run_name(base, 1);
    assert_eq!(n, bvp::run_name(&with_outputs, 1));
    assert_eq!(
        n,
        bvp::run_name(respaced, 1),
        "formatting and key order are not physics"
    );
    assert_ne!(n, bvp::run_name(base, 2));
    assert_ne!(n, bvp::run_name(&base.replace("3e-3", "1e-3"), 1));
    // The study's own scene text of a variant names the same folder as the bare preset text.
    let v = bvp::Variant {
        preset: None,
        overrides: vec![],
    };
    let text = bvp::variant_scene(base, &v, 1).unwrap();
    let seeded = format!("{base}\n[material.law.rve.packing]\nseed = 1\n");
    assert_eq!(bvp::run_name(&text, 1), bvp::run_name(&seeded, 1));
}

/// The host metrics of a known curve, read back from a run folder: peak from the summary,
/// q at the end and its mean over the last tenth of the loading from the curve; a run that did
/// not complete is refused (never reused as a result).
#[test]
fn host_metrics_of_a_known_run_folder() {
    let dir = std::env::temp_dir().join(format!("grainmat-study-host-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // q = 100 kPa × (1 + k) at ea = k × 0.5 %, k = 0..10 (to 5 %).
    let mut csv = String::from("increment,axial_strain,deviatoric_stress_Pa,volumetric_strain\n");
    for k in 0..=10 {
        let _ = std::fmt::Write::write_fmt(
            &mut csv,
            format_args!(
                "{k},{},{},{}\n",
                k as f64 * 0.005,
                1e5 * (1.0 + k as f64),
                -1e-4 * k as f64
            ),
        );
    }
    std::fs::write(dir.join("curve.csv"), csv).unwrap();
    let summary = |status: &str| {
        format!(
            r#"{{"status":"{status}","axial_strain_final":0.05,"peak_deviatoric_stress":1.1e6,"dem_steps":1234,"rve_updates":56,"newton_iterations":7,"increments":10,"wall_s":8.5,"localization_onset_axial_strain":0.029,"band_angle_deg":55.0}}"#
        )
    };
    std::fs::write(dir.join("summary.json"), summary("completed")).unwrap();
    let run = bvp::read_host_run(&dir).unwrap();
    let m = &run.metrics;
    assert_eq!(m["peak_q_kPa"], 1100.0);
    assert_eq!(m["q_end_kPa"], 1100.0);
    // Rows at 4.5 % and 5 % (ea ≥ 0.9 × 5 %): (1000 + 1100) / 2.
    assert!(
        (m["q_end_mean_kPa"] - 1050.0).abs() < 1e-9,
        "{}",
        m["q_end_mean_kPa"]
    );
    assert!((m["q_half_kPa"] - 600.0).abs() < 1e-9);
    assert_eq!(m["onset_axial"], 0.029);
    assert_eq!(
        (run.dem_steps, run.rve_updates, run.newton_iterations),
        (1234.0, 56.0, 7.0)
    );
    std::fs::write(dir.join("summary.json"), summary("stopped")).unwrap();
    let e = bvp::read_host_run(&dir).unwrap_err();
    assert!(e.contains("status stopped"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
