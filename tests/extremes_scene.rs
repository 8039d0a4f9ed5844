//! Stability at the extremes (issue 19), scene parameters: contact stiffness from 1e6 to
//! 1e12 Pa with the time step following, friction from 0 to nearly π/2, damping from 0 to 0.9,
//! confinement from 1 kPa to 10 MPa with the stiffness scaled as a user would, radius ratios
//! up to 10 (and the limit), the loosest and densest packings, and the scenes the DEM cannot
//! run stably, refused before anything runs with the number and the limit. Through
//! `gm_model_new`/`gm_update` as a host calls them (docs/stability.md).

mod extremes_support;
use extremes_support::*;
use grainmat::capi::*;
use grainmat::dem::Assembly;
use grainmat::rve::packing::random_gas;
use grainmat::rve::RveScene;

/// Pack a `count`-disc RVE with the given `[law.rve.*]` tables, check it reached its p0, and
/// push it through a compression, an extension and a shear increment: each finite, with a
/// compressive mean stress that rises under compression. Returns the packed stress and the
/// tangent of the compression.
fn packs_and_updates(count: usize, tables: &str, p0: f64) -> ([f64; 3], Out) {
    let m = Model::new(&dem_scene(count, tables))
        .unwrap_or_else(|r| panic!("{tables}: {} {}", r.name(), r.message));
    let mut p = m.point(0);
    let s0 = p.stress();
    let pk = -0.5 * (s0[0] + s0[1]);
    assert!((pk - p0).abs() < 0.02 * p0, "{tables}: packed at p = {pk}");
    let before = p.save();
    let c = p.update(&[0.0, -1e-3, 0.0]).unwrap();
    assert!(c.finite(), "{tables}: {c:?}");
    assert!(
        c.p() > pk,
        "{tables}: compression lowered p: {} <= {pk}",
        c.p()
    );
    p.revert();
    for de in [[0.0, 1e-3, 0.0], [0.0, 0.0, 2e-3]] {
        let o = p.update(&de).unwrap();
        assert!(o.finite() && o.p() >= 0.0, "{tables} {de:?}: {o:?}");
        assert!(p.state().iter().all(|v| v.is_finite()));
        p.revert();
    }
    assert_eq!(p.save(), before);
    (s0, c)
}

fn refused(count: usize, tables: &str) -> String {
    let r = Model::new(&dem_scene(count, tables))
        .err()
        .unwrap_or_else(|| panic!("accepted: {tables}"));
    assert_eq!(r.status, GM_ERR_INVALID_SCENE, "{tables}: {}", r.message);
    r.message
}

#[test]
fn contact_stiffness_from_1e6_to_1e12_pa_with_the_time_step_following() {
    // Too soft for 300 kPa: refused with the estimated overlap and the 5 % limit.
    for ec in ["1e6", "1e7"] {
        let m = refused(60, &format!("[law.rve.contact]\nec = {ec}\n"));
        assert!(m.contains("overlap") && m.contains("5 %"), "{m}");
    }
    // The time step follows sqrt(m / Ec) exactly.
    let mut s = RveScene::default();
    s.particles.count = 60;
    let dt_of = |ec: f64| {
        let mut s = s.clone();
        s.contact.ec = ec;
        let (p, c) = random_gas(&s).unwrap();
        let a =
            Assembly::new(p, c, s.contact.clone(), s.integration.clone(), 2e-3, 2650.0).unwrap();
        a.dt
    };
    let base = dt_of(1e8) * 1e4;
    for ec in [1e6, 1e8, 1e10, 1e12] {
        let k = dt_of(ec) * ec.sqrt();
        assert!(
            (k - base).abs() < 1e-12 * base,
            "{ec:e}: dt·sqrt(Ec) {k} vs {base}"
        );
    }
    // At 1e12 the default update strain per step is 33 contact strains: accepted with a
    // warning that says so (the packing report's warnings); none at the paper's stiffness.
    let mut stiff = RveScene::default();
    stiff.contact.ec = 1e12;
    let w = stiff.validate().unwrap();
    assert!(
        w.iter()
            .any(|w| w.contains("max_strain_per_step") && w.contains("3.333e1")),
        "{w:?}"
    );
    assert!(RveScene::default().validate().unwrap().is_empty());
    // Stiff contacts pack and update: the stiffness grows with Ec (Eq. 9: D ∝ kn).
    let mut d11 = Vec::new();
    for ec in ["1e8", "1e10", "1e12"] {
        let (_, c) = packs_and_updates(60, &format!("[law.rve.contact]\nec = {ec}\n"), 3e5);
        d11.push(c.tangent[4] / ec.parse::<f64>().unwrap());
    }
    for w in d11.windows(2) {
        assert!(w[1] / w[0] > 0.3 && w[1] / w[0] < 3.0, "D22/Ec {d11:?}");
    }
}

#[test]
fn friction_from_zero_to_nearly_a_right_angle() {
    let mut q_over_p = Vec::new();
    for phi in ["0.0", "0.5", "1.5", "1.57"] {
        let m = Model::new(&dem_scene(
            60,
            &format!("[law.rve.contact]\nfriction_angle = {phi}\n"),
        ))
        .unwrap();
        let mut p = m.point(0);
        // 2 % axial compression in 1e-3 increments, committed.
        let mut last = None;
        for _ in 0..20 {
            let o = p.update(&[0.0, -1e-3, 0.0]).unwrap();
            assert!(o.finite(), "φ = {phi}: {o:?}");
            p.commit();
            last = Some(o);
        }
        let o = last.unwrap();
        let s = o.stress;
        let q = (0.25 * (s[0] - s[1]).powi(2) + s[2] * s[2]).sqrt();
        q_over_p.push(q / o.p());
    }
    // More friction carries more deviator (frictionless discs still carry some by geometry).
    assert!(
        q_over_p[0] < q_over_p[1] && q_over_p[1] < q_over_p[3],
        "{q_over_p:?}"
    );
    assert!(
        q_over_p.iter().all(|r| r.is_finite() && *r < 1.0),
        "{q_over_p:?}"
    );
    for bad in ["1.5707963267948966", "2.0", "-0.1", "nan"] {
        let m = refused(60, &format!("[law.rve.contact]\nfriction_angle = {bad}\n"));
        assert!(m.contains("friction_angle"), "{m}");
    }
}

#[test]
fn damping_from_zero_to_0_9() {
    for alpha in ["0.0", "0.2", "0.9"] {
        packs_and_updates(60, &format!("[law.rve.contact]\ndamping = {alpha}\n"), 3e5);
    }
    for bad in ["1.0", "-0.01"] {
        let m = refused(60, &format!("[law.rve.contact]\ndamping = {bad}\n"));
        assert!(m.contains("contact.damping must be in [0, 1)"), "{m}");
    }
}

#[test]
fn confinement_from_1_kpa_to_10_mpa_with_the_stiffness_scaled() {
    // A user keeps Ec/p0 (the dimensionless stiffness) as in the paper: Ec = 333·p0. The
    // problem is then the same in dimensionless form, up to the round-off the chaotic DEM
    // amplifies: measured, p/p0 after the increment agrees within 1e-3 and D22/p0 within 2 %.
    let mut res = Vec::new();
    for p0 in [1e3, 3e5, 1e7] {
        let ec = p0 * (1e8 / 3e5);
        let (s0, c) = packs_and_updates(
            60,
            &format!("[law.rve.contact]\nec = {ec:e}\n[law.rve.packing]\np0 = {p0:e}\n"),
            p0,
        );
        res.push(((s0[1] - s0[0]) / p0, c.p() / p0, c.tangent[4] / p0));
    }
    for r in &res[1..] {
        assert!((r.1 - res[0].1).abs() < 1e-2 * res[0].1, "{res:?}");
        assert!((r.2 - res[0].2).abs() < 5e-2 * res[0].2, "{res:?}");
    }
    // At the paper's Ec, 1 kPa is very stiff contacts (Ec·r̄/(p0·t) = 1e5): packs too.
    packs_and_updates(60, "[law.rve.packing]\np0 = 1e3\n", 1e3);
    // 10 MPa at the paper's Ec: overlaps of 20 % of the radius, refused with the number.
    let m = refused(60, "[law.rve.packing]\np0 = 1e7\n");
    assert!(m.contains("20.0 %"), "{m}");
}

#[test]
fn radius_ratio_up_to_10_and_the_limit() {
    // r_min 0.3 mm, r_max 3 mm: the time step follows the smallest disc.
    packs_and_updates(80, "r_min = 3e-4\nr_max = 3e-3\n", 3e5);
    // Ratio 100 is still accepted and packs (a few discs of 30 µm among 3 mm ones).
    let m = Model::new(&dem_scene(80, "r_min = 3e-5\nr_max = 3e-3\n")).unwrap();
    let mut p = m.point(0);
    let o = p.update(&[0.0, -1e-3, 0.0]).unwrap();
    assert!(o.finite() && o.p() > 0.0, "{o:?}");
    // Above the limit: refused before packing, naming the ratio and the key.
    let m = refused(80, "r_min = 2e-5\nr_max = 3e-3\n");
    assert!(
        m.contains("1.5000e2") && m.contains("rve.limits.max_radius_ratio"),
        "{m}"
    );
}

#[test]
fn loosest_and_densest_packings() {
    let e0 = |tables: &str| {
        let m = Model::new(&dem_scene(60, tables)).unwrap();
        let p = m.point(0);
        let st = p.state();
        let e = st[state_index("void_ratio")];
        assert!(e.is_finite() && e > 0.0, "{tables}: {st:?}");
        e
    };
    let dense = e0("[law.rve.packing]\nstate = \"dense\"\n");
    let loose = e0("[law.rve.packing]\nstate = \"loose\"\n");
    let loosest = e0("[law.rve.packing]\ncompaction_friction = 1000.0\n");
    // Measured on 60 discs: dense 0.175, loose 0.256, compaction friction 1000: 0.233 (past
    // a compaction friction of about 1 the packing gets no looser).
    assert!(
        loose > dense + 0.03 && loosest > dense + 0.03,
        "{dense} {loose} {loosest}"
    );
    // The loosest packing is still a solid: it carries p0 and stiffens under compression.
    packs_and_updates(60, "[law.rve.packing]\ncompaction_friction = 1000.0\n", 3e5);
    // The initial gas from very dilute to nearly jammed.
    for f in ["0.06", "0.59"] {
        packs_and_updates(
            60,
            &format!("[law.rve.packing]\ninitial_solid_fraction = {f}\n"),
            3e5,
        );
    }
    let m = refused(60, "[law.rve.packing]\ninitial_solid_fraction = 0.6\n");
    assert!(m.contains("initial_solid_fraction"), "{m}");
}

/// Where the explicit DEM cannot be stable, the scene is refused by `gm_model_new` before any
/// disc moves, with the number and the limit. Measured: `dt_factor` 0.9 (νc 0.7) and νc 7
/// (`dt_factor` 0.3) never settle (the packing runs into its step limit with an unbalanced
/// ratio of 0.07–0.2); `dt_factor` 0.8 and νc 5 do.
#[test]
fn unstable_time_steps_and_overlaps_are_refused_before_running() {
    use std::time::Instant;
    for (tables, number) in [
        ("[law.rve.integration]\ndt_factor = 0.9\n", "1.3042"),
        ("[law.rve.integration]\ndt_factor = 1.0\n", "1.4491"),
        ("[law.rve.contact]\nnu_c = 7.0\n", "1.3748"),
        (
            "[law.rve.contact]\nnu_c = 3.0\n[law.rve.integration]\ndt_factor = 0.5\n",
            "1.5000",
        ),
    ] {
        let t = Instant::now();
        let m = refused(2000, tables);
        assert!(t.elapsed().as_secs_f64() < 5.0, "not refused up front");
        assert!(
            m.contains(number) && m.contains("limit 1.2") && m.contains("dt_factor"),
            "{tables}: {m}"
        );
    }
    // Just inside: accepted and packed.
    packs_and_updates(60, "[law.rve.integration]\ndt_factor = 0.8\n", 3e5);
    packs_and_updates(60, "[law.rve.contact]\nnu_c = 5.0\n", 3e5);
    // Overlap too large for the contact law (estimated 2·p0·t/(Ec·r̄) above 5 %).
    let m = refused(2000, "[law.rve.contact]\nec = 1e7\n");
    assert!(m.contains("6.0 %") && m.contains("> 5 %"), "{m}");
}
