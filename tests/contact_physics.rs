//! The optional contact physics (rolling resistance, viscous damping, cohesion) against the
//! closed-form response of one contact, its effect in element tests, its persistence, and
//! "off is today's engine": each test would fail on a real bug.

use grainmat::dem::{
    Assembly, CohesionParams, ContactParams, IntegrationParams, Particles, PeriodicCell,
    PhysicsParams, RollingParams, ViscousParams,
};
use grainmat::rve::driver::strain_update;
use grainmat::rve::element_test::{
    run_element_test, CellShear, ElementSummary, ElementTest, Record,
};
use grainmat::rve::{generate, RveScene, UpdateSpec};

const RHO: f64 = 2650.0;
const T: f64 = 2e-3;
const EC: f64 = 100e6;

/// Two equal discs of radius `r` along x with overlap `overlap` (m), no Cundall damping.
fn pair(r: f64, overlap: f64, dt_factor: f64) -> Assembly {
    let xy = [[0.02, 0.02], [0.02 + 2.0 * r - overlap, 0.02]];
    let contact = ContactParams {
        damping: 0.0,
        ..Default::default()
    };
    let integ = IntegrationParams {
        dt_factor,
        ..Default::default()
    };
    let cell = PeriodicCell::rectangle(0.05, 0.05);
    Assembly::new(
        Particles::new(&xy, &[r, r], RHO, T),
        cell,
        contact,
        integ,
        T,
        RHO,
    )
    .unwrap()
}

fn only_contact(a: &Assembly) -> Option<grainmat::dem::assembly::ContactView> {
    let mut out = None;
    a.for_each_contact(|c| out = Some(*c));
    out
}

#[test]
fn rolling_spring_moment_is_kr_theta_until_the_limit_then_constant() {
    let (r, overlap) = (1e-3, 2e-6);
    let mut a = pair(r, overlap, 0.3);
    let (beta, eta) = (0.8, 0.25);
    a.set_physics(PhysicsParams {
        rolling: Some(RollingParams { beta, eta }),
        ..Default::default()
    })
    .unwrap();
    // Rolling without slip: ω0 = −ω1, so the contact points move together (no tangential
    // spring) and the relative rotation grows as θ = 2ω·t.
    let w = 5.0;
    a.particles.omega[0] = w;
    a.particles.omega[1] = -w;
    let kn = EC * r; // r* = r for equal discs
    let kt = 0.7 * kn;
    let rbar = 0.5 * r;
    let kr = beta * kt * rbar * rbar;
    let fnrm = kn * overlap;
    let cap = eta * rbar * fnrm;
    let dt = a.dt;
    let mut capped_at = None;
    for k in 1..=400u32 {
        a.evaluate_forces(dt);
        let c = only_contact(&a).expect("touching");
        let theta = 2.0 * w * dt * k as f64;
        let expect = (-kr * theta).max(-cap);
        assert!(
            (c.m_roll - expect).abs() <= 1e-9 * cap,
            "step {k}: M = {:e}, k_r·θ = {:e}",
            c.m_roll,
            -kr * theta
        );
        assert!(c.ft.abs() <= 1e-12 * fnrm, "no slip, no tangential force");
        // The moment enters the discs' rotation: torque on 0 is r·ft + M, on 1 r·ft − M.
        let f = a.net_forces();
        assert!((f[0][2] - c.m_roll).abs() <= 1e-9 * cap);
        assert!((f[1][2] + c.m_roll).abs() <= 1e-9 * cap);
        if (c.m_roll + cap).abs() <= 1e-9 * cap && capped_at.is_none() {
            capped_at = Some(k);
        }
    }
    let k = capped_at.expect("the moment reaches η·r̄·fn");
    assert!(
        k > 10,
        "linear range seen before the cap (capped at evaluation {k})"
    );
    // Reversing the rotation unloads along the spring from the cap.
    a.particles.omega[0] = -w;
    a.particles.omega[1] = w;
    a.evaluate_forces(dt);
    let c = only_contact(&a).unwrap();
    assert!((c.m_roll - (-cap + kr * 2.0 * w * dt)).abs() <= 1e-9 * cap);
}

#[test]
fn rolling_moment_turns_the_discs_back_like_a_torsion_spring() {
    // A periodic chain of 4 equal discs along x, each pressed on by its two neighbours (in
    // equilibrium), spun alternately ±ω: pure rolling at every contact (no tangential spring).
    // Each disc feels 2 rolling springs on θ = 2φ, so φ'' = −4 kr φ / I: the moment enters
    // the discs' rotation, with the torsion period 2π √(I/(4 kr)).
    let (r, overlap) = (1e-3, 2e-6);
    let s = 2.0 * r - overlap;
    let xy: Vec<[f64; 2]> = (0..4).map(|k| [0.5 * s + k as f64 * s, 0.02]).collect();
    let contact = ContactParams {
        damping: 0.0,
        ..Default::default()
    };
    let integ = IntegrationParams {
        dt_factor: 0.02,
        ..Default::default()
    };
    let cell = PeriodicCell::rectangle(4.0 * s, 0.05);
    let p = Particles::new(&xy, &[r; 4], RHO, T);
    let mut a = Assembly::new(p, cell, contact, integ, T, RHO).unwrap();
    assert_eq!(a.contact_count(), 4);
    let beta = 1.0;
    a.set_physics(PhysicsParams {
        rolling: Some(RollingParams { beta, eta: 1e3 }),
        ..Default::default()
    })
    .unwrap();
    for k in 0..4 {
        a.particles.omega[k] = if k % 2 == 0 { 1.0 } else { -1.0 };
    }
    let kr = beta * 0.7 * EC * r * (0.5 * r) * (0.5 * r);
    let inertia = 1.0 / a.particles.inv_i[0];
    let period = 2.0 * std::f64::consts::PI * (inertia / (4.0 * kr)).sqrt();
    let h = a.cell.h;
    let mut last = a.particles.omega[0];
    let mut crossings = Vec::new();
    let mut t = 0.0;
    while crossings.len() < 3 {
        a.step(&h).unwrap();
        t += a.dt;
        let w = a.particles.omega[0];
        if (last > 0.0 && w <= 0.0) || (last < 0.0 && w >= 0.0) {
            crossings.push(t);
        }
        last = w;
        assert!(t < 10.0 * period, "no oscillation");
    }
    let measured = crossings[2] - crossings[0];
    assert!(
        (measured - period).abs() < 0.01 * period,
        "period {measured:e} s, torsion oscillator {period:e} s"
    );
    // Undamped: the amplitude of the spin comes back.
    let wmax = a.particles.omega.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    assert!(wmax <= 1.0 + 1e-3);
}

/// A bonded pair with normal dashpots (ζ), released from an overlap: a damped oscillator.
#[test]
fn dashpot_force_is_c_v_and_dissipates_as_the_damped_oscillator() {
    let (r, overlap) = (1e-3, 1e-7);
    let mut a = pair(r, overlap, 0.02);
    let zeta = 0.1;
    a.set_physics(PhysicsParams {
        viscous: Some(ViscousParams {
            normal: zeta,
            shear: 0.0,
        }),
        cohesion: Some(CohesionParams {
            normal_strength: 5e6,
            shear_strength: 5e6,
        }),
        ..Default::default()
    })
    .unwrap();
    assert!(only_contact(&a).unwrap().bonded);
    let kn = EC * r;
    let m = 1.0 / a.particles.inv_m[0];
    let ms = 0.5 * m;
    let wn = (kn / ms).sqrt();
    let cn = 2.0 * zeta * (ms * kn).sqrt();
    let h = a.cell.h;
    let energy = |a: &Assembly| {
        let p = &a.particles;
        let delta = 2.0 * r - (p.x[1] - p.x[0]);
        let v = p.vx[1] - p.vx[0];
        0.5 * kn * delta * delta + 0.5 * ms * v * v
    };
    // Peaks of the overlap (velocity sign change from closing to opening).
    let mut peaks: Vec<(f64, f64)> = Vec::new();
    let mut t = 0.0;
    let mut last_v = 0.0;
    let mut checked = 0;
    while peaks.len() < 4 {
        a.step(&h).unwrap();
        t += a.dt;
        let p = &a.particles;
        let v = p.vx[1] - p.vx[0];
        let delta = 2.0 * r - (p.x[1] - p.x[0]);
        // The dashpot force is c·v on the relative normal velocity the step ended with.
        let c = only_contact(&a).expect("bonded: always a contact");
        let expect = kn * delta - cn * v;
        if v.abs() > 1e-4 * overlap * wn {
            assert!(
                (c.fn_ - expect).abs() < 1e-6 * kn * overlap,
                "fn {:e}, kn δ − cn v {expect:e}",
                c.fn_
            );
            checked += 1;
        }
        if last_v > 0.0 && v <= 0.0 {
            // Separation velocity goes from + to −: the overlap is at a minimum; use maxima
            // of the stretch |δ| in both directions via the energy at v ≈ 0.
            peaks.push((t, energy(&a)));
        }
        last_v = v;
        assert!(t < 1.0, "no oscillation");
    }
    assert!(checked > 100);
    let td = 2.0 * std::f64::consts::PI / (wn * (1.0 - zeta * zeta).sqrt());
    for w in peaks.windows(2) {
        let (dt_meas, ratio) = (w[1].0 - w[0].0, w[1].1 / w[0].1);
        assert!(
            (dt_meas - td).abs() < 0.01 * td,
            "damped period {dt_meas:e} vs {td:e}"
        );
        let expect = (-2.0 * zeta * wn * td).exp();
        assert!(
            (ratio - expect).abs() < 0.03 * expect,
            "energy ratio per period {ratio}, analytic {expect}"
        );
    }
}

#[test]
fn viscous_collision_has_the_restitution_of_the_linear_dashpot() {
    // Unbonded discs approaching: e = exp(−πζ/√(1−ζ²)) for a linear spring–dashpot (the
    // contact ends a little earlier here, when the floored normal force reaches 0, so e is
    // slightly higher than that value, and at ζ = 0 it is 1).
    let r = 1e-3;
    let zeta = 0.2;
    let run = |zeta: f64| {
        let mut a = pair(r, -1e-7, 0.02);
        a.set_physics(PhysicsParams {
            viscous: Some(ViscousParams {
                normal: zeta,
                shear: 0.0,
            }),
            ..Default::default()
        })
        .unwrap();
        a.particles.vx[0] = 0.01;
        a.particles.vx[1] = -0.01;
        let h = a.cell.h;
        let mut touched = false;
        for _ in 0..20_000 {
            a.step(&h).unwrap();
            touched |= a.contact_count() > 0;
            if touched && a.contact_count() == 0 {
                break;
            }
        }
        assert!(touched && a.contact_count() == 0);
        (a.particles.vx[1] - a.particles.vx[0]) / 0.02
    };
    let e = run(zeta);
    let linear = (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
    assert!(
        e > linear && e < linear + 0.2,
        "restitution {e}, linear {linear}"
    );
    let e0 = run(0.0);
    assert!((e0 - 1.0).abs() < 1e-3, "no damping: elastic ({e0})");
}

#[test]
fn bond_holds_tension_up_to_its_strength_breaks_then_carries_no_tension() {
    let (r, overlap) = (1e-3, 1e-6);
    let mut a = pair(r, overlap, 0.3);
    let sn = 1e6;
    a.set_physics(PhysicsParams {
        cohesion: Some(CohesionParams {
            normal_strength: sn,
            shear_strength: sn,
        }),
        ..Default::default()
    })
    .unwrap();
    let kn = EC * r;
    let strength = sn * r * T; // σn·r*·t, r* = r
    let x0 = a.particles.x[0];
    let set_gap = |a: &mut Assembly, gap: f64| {
        a.particles.x[1] = x0 + 2.0 * r + gap;
        a.evaluate_forces(0.0);
    };
    let gap_limit = strength / kn;
    for frac in [0.1, 0.5, 0.9, 0.99] {
        set_gap(&mut a, frac * gap_limit);
        let c = only_contact(&a).expect("bonded pair apart is a contact");
        assert!(c.bonded);
        assert!(
            (c.fn_ + kn * frac * gap_limit).abs() < 1e-9 * strength,
            "tension {:e} at {frac} of the limit",
            c.fn_
        );
        assert_eq!(a.contact_count(), 1);
        // Tension pulls the discs together.
        assert!(a.net_forces()[0][0] > 0.0);
    }
    set_gap(&mut a, 1.01 * gap_limit);
    assert!(only_contact(&a).is_none(), "broken past its strength");
    assert_eq!(a.net_forces()[0], [0.0; 3]);
    // Back inside the range it held: no tension any more (broken for good).
    set_gap(&mut a, 0.5 * gap_limit);
    assert!(only_contact(&a).is_none());
    assert_eq!(a.net_forces()[0], [0.0; 3]);
    // In compression: a plain contact again.
    set_gap(&mut a, -overlap);
    let c = only_contact(&a).unwrap();
    assert!(!c.bonded && (c.fn_ - kn * overlap).abs() < 1e-9 * kn * overlap);
}

#[test]
fn bond_carries_shear_beyond_coulomb_until_its_shear_strength() {
    let (r, overlap) = (1e-3, 1e-6);
    let mut a = pair(r, overlap, 0.3);
    let ss = 2e5;
    a.set_physics(PhysicsParams {
        cohesion: Some(CohesionParams {
            normal_strength: 1e6,
            shear_strength: ss,
        }),
        ..Default::default()
    })
    .unwrap();
    let kn = EC * r;
    let kt = 0.7 * kn;
    let fnrm = kn * overlap;
    let coulomb = 0.5f64.tan() * fnrm;
    let shear_strength = ss * r * T;
    assert!(shear_strength > 3.0 * coulomb);
    // Slide disc 1 along +y at constant speed (tangential spring kt·v·t).
    let v = 1e-3;
    a.particles.vy[1] = v;
    let dt = a.dt;
    let mut broke = false;
    for k in 1..=100_000u32 {
        a.evaluate_forces(dt);
        let c = only_contact(&a).unwrap();
        let spring = kt * v * dt * k as f64;
        if c.bonded {
            assert!(
                (c.ft - spring).abs() < 1e-6 * spring,
                "bonded: no Coulomb cap"
            );
            assert!(spring <= shear_strength * (1.0 + 1e-9));
        } else {
            assert!(spring > shear_strength, "broke before its strength");
            assert!(
                (c.ft.abs() - coulomb).abs() < 1e-9 * coulomb,
                "then Coulomb"
            );
            broke = true;
            break;
        }
    }
    assert!(broke, "the bond never broke in shear");
}

/// A 300-disc dense packing at 300 kPa (the same for every variant).
fn packing() -> Assembly {
    let mut scene = RveScene::default();
    scene.particles.count = 300;
    generate(&scene, &mut |_, _| {}).unwrap().0
}

fn biaxial(a: &mut Assembly) -> (Vec<Record>, ElementSummary) {
    let test = ElementTest::Biaxial {
        axial_strain: 0.06,
        confining: 300e3,
        shear: CellShear::Fixed,
    };
    run_element_test(a, &test, 1e-5, 200, &mut |_, _| {}).unwrap()
}

#[test]
fn element_tests_show_each_physics() {
    let base = packing();
    // Rolling resistance: higher peak q/p and more dilatancy in drained biaxial compression.
    let (_, plain) = biaxial(&mut base.clone());
    let mut rolling = base.clone();
    rolling
        .set_physics(PhysicsParams {
            rolling: Some(RollingParams {
                beta: 1.0,
                eta: 0.3,
            }),
            ..Default::default()
        })
        .unwrap();
    let (_, roll) = biaxial(&mut rolling);
    eprintln!(
        "biaxial plain: peak q/p {:.3}, eps_v {:.4}; rolling: peak q/p {:.3}, eps_v {:.4}",
        plain.peak_q_over_p,
        plain.final_volumetric_strain,
        roll.peak_q_over_p,
        roll.final_volumetric_strain
    );
    assert!(
        roll.peak_q_over_p > 1.1 * plain.peak_q_over_p,
        "rolling resistance raises the peak: {} vs {}",
        roll.peak_q_over_p,
        plain.peak_q_over_p
    );
    // eps_v is compression positive: more dilatancy is a more negative final eps_v.
    assert!(
        roll.final_volumetric_strain < plain.final_volumetric_strain - 0.002,
        "rolling resistance dilates more: {} vs {}",
        roll.final_volumetric_strain,
        plain.final_volumetric_strain
    );

    // Cohesion: strength at zero confinement. Isotropic extension of 2 %: without bonds the
    // packing falls apart (no contact, zero stress, never tension); with bonds it carries
    // tension up to the bonds' strength.
    let extension = ElementTest::StrainPath {
        strain: [0.02, 0.02, 0.0],
    };
    let run = |a: &mut Assembly| run_element_test(a, &extension, 1e-5, 50, &mut |_, _| {}).unwrap();
    let (rows_plain, _) = run(&mut base.clone());
    let sn = 1e6;
    let mut bonded = base.clone();
    bonded
        .set_physics(PhysicsParams {
            cohesion: Some(CohesionParams {
                normal_strength: sn,
                shear_strength: sn,
            }),
            ..Default::default()
        })
        .unwrap();
    let contacts0 = bonded.contact_count();
    let mean_branch = {
        let mut s = 0.0;
        bonded.for_each_contact(|c| s += (c.d[0] * c.d[0] + c.d[1] * c.d[1]).sqrt());
        s / contacts0 as f64
    };
    let area_t = bonded.cell.area() * bonded.thickness;
    let (rows_bond, _) = run(&mut bonded);
    let tension = |rows: &[Record]| rows.iter().map(|r| -r.p).fold(f64::MIN, f64::max);
    let last = rows_plain.last().unwrap();
    assert_eq!(
        last.p, 0.0,
        "without bonds an opened packing carries nothing"
    );
    // Upper bound: every bond at its normal strength (σn·r*·t ≤ σn·2 r_max·t) in isotropic
    // tension, p = Σ fn |d| / (2 A t).
    let bound = contacts0 as f64 * sn * 2.0 * 3e-3 * T * mean_branch / (2.0 * area_t);
    let (tp, tb) = (tension(&rows_plain), tension(&rows_bond));
    eprintln!(
        "isotropic extension: max tension plain {tp:.1} Pa, bonded {tb:.1} Pa, bound {bound:.1} Pa"
    );
    assert!(
        tb > 0.05 * bound && tb < bound,
        "bonded tensile strength {tb} Pa"
    );
    assert!(tp < 1e-3 * tb, "unbonded tension {tp} Pa");

    // Viscous damping: a different (faster) relaxation after a sudden strain increment
    // (2e-3 in 4 steps).
    let spec = UpdateSpec {
        max_strain_per_step: 5e-4,
        relax_max_steps: 50_000,
        unbalanced_tolerance: 0.002,
        ..UpdateSpec::default()
    };
    let relax = |a: &mut Assembly| strain_update(a, &[0.0, -2e-3, 0.0], 0.0, &spec).unwrap();
    let mut plain = base.clone();
    let mut visc = base.clone();
    visc.set_physics(PhysicsParams {
        viscous: Some(ViscousParams {
            normal: 0.5,
            shear: 0.2,
        }),
        ..Default::default()
    })
    .unwrap();
    let (op, ov) = (relax(&mut plain), relax(&mut visc));
    eprintln!(
        "relaxation steps to unbalanced 0.002: plain {}, viscous {}",
        op.relax_steps, ov.relax_steps
    );
    assert!(ov.unbalanced <= 0.002 && op.unbalanced <= 0.002);
    assert!(op.relax_steps > 100, "a relaxation to measure");
    assert!(
        (ov.relax_steps as f64) < 0.8 * op.relax_steps as f64,
        "dashpots speed up the relaxation: {} vs {} steps",
        ov.relax_steps,
        op.relax_steps
    );
}

fn all_physics() -> PhysicsParams {
    PhysicsParams {
        rolling: Some(RollingParams {
            beta: 1.0,
            eta: 0.3,
        }),
        viscous: Some(ViscousParams {
            normal: 0.1,
            shear: 0.1,
        }),
        cohesion: Some(CohesionParams {
            normal_strength: 2e5,
            shear_strength: 2e5,
        }),
    }
}

fn same_bits(a: &Assembly, b: &Assembly) {
    assert_eq!(a.steps, b.steps);
    for k in 0..a.particles.len() {
        assert_eq!(a.particles.x[k].to_bits(), b.particles.x[k].to_bits());
        assert_eq!(a.particles.vy[k].to_bits(), b.particles.vy[k].to_bits());
        assert_eq!(
            a.particles.omega[k].to_bits(),
            b.particles.omega[k].to_bits()
        );
    }
    let (sa, sb) = (a.stress(), b.stress());
    for k in 0..3 {
        assert_eq!(sa[k].to_bits(), sb[k].to_bits());
    }
}

#[test]
fn physics_state_is_saved_and_restored_bitwise_and_damaged_blocks_are_refused() {
    let mut scene = RveScene::default();
    scene.particles.count = 150;
    let (mut a, _) = generate(&scene, &mut |_, _| {}).unwrap();
    a.set_physics(all_physics()).unwrap();
    let spec = UpdateSpec::default();
    strain_update(&mut a, &[3e-3, 3e-3, 1e-3], 0.0, &spec).unwrap();
    let mut moments = 0;
    let mut bonds = 0;
    a.for_each_contact(|c| {
        moments += (c.m_roll != 0.0) as usize;
        bonds += c.bonded as usize;
    });
    assert!(
        moments > 10 && bonds > 10,
        "{moments} moments, {bonds} bonds"
    );
    let bytes = postcard::to_stdvec(&a).unwrap();
    let mut b: Assembly = postcard::from_bytes(&bytes).unwrap();
    let json = serde_json::to_string(&a).unwrap();
    let mut c: Assembly = serde_json::from_str(&json).unwrap();
    assert_eq!(b.physics(), &all_physics());
    for m in [&mut a, &mut b, &mut c] {
        strain_update(m, &[-1e-3, -3e-3, 1e-3], 0.0, &spec).unwrap();
    }
    same_bits(&a, &b);
    same_bits(&a, &c);
    // A damaged physics block is refused as an RVE-state error.
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let m = v["pairs"].as_array().unwrap().len();
    let edit = |f: &dyn Fn(&mut Vec<serde_json::Value>)| {
        let mut v = v.clone();
        f(v["hist"].as_array_mut().unwrap());
        v
    };
    let bad = [
        edit(&|h| {
            h.pop();
        }),
        edit(&|h| h[m] = serde_json::json!(1.0)),
        edit(&|h| h[m + 1] = serde_json::json!(2.0)),
        edit(&|h| h[m + 2] = serde_json::json!(9.0)),
        edit(&|h| h[m + 9 + 3] = serde_json::json!(0.5)),
        edit(&|h| h[m + 3] = serde_json::json!(-1.0)),
    ];
    for (k, v) in bad.into_iter().enumerate() {
        let e = serde_json::from_value::<Assembly>(v).unwrap_err();
        assert!(e.to_string().contains("RVE state"), "case {k}: {e}");
    }
}

#[test]
fn off_is_the_plain_engine_bitwise() {
    let mut scene = RveScene::default();
    scene.particles.count = 150;
    let (base, _) = generate(&scene, &mut |_, _| {}).unwrap();
    // An explicit empty `[rve.physics]` is the default, and the packing does not change.
    let text = "[particles]\ncount = 150\n[physics]\n";
    let parsed: RveScene = toml::from_str(text).unwrap();
    assert!(parsed.physics.is_off() && parsed == scene);
    let spec = UpdateSpec::default();
    let path = [
        [1e-3, -2e-3, 5e-4],
        [-1e-3, -3e-3, 1e-3],
        [2e-3, 0.0, -1e-3],
    ];
    // The plain kernel, and the physics kernel's loop with every part off, and physics
    // switched on and off again before the run: the same bits.
    let mut a = base.clone();
    let mut b = base.clone();
    b.use_general_physics_loop();
    let mut c = base.clone();
    c.set_physics(all_physics()).unwrap();
    c.set_physics(PhysicsParams::default()).unwrap();
    for d in path {
        for m in [&mut a, &mut b, &mut c] {
            strain_update(m, &d, 0.0, &spec).unwrap();
        }
    }
    same_bits(&a, &b);
    same_bits(&a, &c);
    // Off: the saved state has no physics block (the format of an assembly without physics).
    let v = serde_json::to_value(&a).unwrap();
    assert_eq!(
        v["hist"].as_array().unwrap().len(),
        v["pairs"].as_array().unwrap().len()
    );
    // And with physics on the results do differ (the check above can fail).
    let mut d = base.clone();
    d.set_physics(all_physics()).unwrap();
    for p in path {
        strain_update(&mut d, &p, 0.0, &spec).unwrap();
    }
    assert_ne!(a.stress(), d.stress());
}

#[test]
fn bad_physics_values_are_refused_with_the_state_untouched() {
    let mut a = pair(1e-3, 1e-6, 0.3);
    let before = serde_json::to_string(&a).unwrap();
    let bad = [
        PhysicsParams {
            rolling: Some(RollingParams {
                beta: 0.0,
                eta: 0.1,
            }),
            ..Default::default()
        },
        PhysicsParams {
            viscous: Some(ViscousParams {
                normal: 1.5,
                shear: 0.0,
            }),
            ..Default::default()
        },
        PhysicsParams {
            viscous: Some(ViscousParams {
                normal: 0.1,
                shear: 0.5,
            }),
            ..Default::default()
        },
        PhysicsParams {
            cohesion: Some(CohesionParams {
                normal_strength: f64::NAN,
                shear_strength: 1e5,
            }),
            ..Default::default()
        },
        // A bond that could open more than half the Verlet skin before breaking.
        PhysicsParams {
            cohesion: Some(CohesionParams {
                normal_strength: 1e9,
                shear_strength: 1e5,
            }),
            ..Default::default()
        },
    ];
    for p in bad {
        let e = a.set_physics(p.clone()).unwrap_err();
        assert!(e.message.contains("physics."), "{}", e.message);
        assert_eq!(serde_json::to_string(&a).unwrap(), before);
        let scene = RveScene {
            physics: p,
            ..Default::default()
        };
        assert!(scene.validate().is_err());
    }
    // A scene table with an unknown key is refused by name.
    let e = toml::from_str::<RveScene>("[physics.rolling]\nbeta = 1.0\neta = 0.1\nmu = 2\n")
        .unwrap_err();
    assert!(e.to_string().contains("mu"), "{e}");
}

#[test]
fn a_material_scene_asks_for_the_physics_and_its_points_save_and_load_it() {
    let with = "[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 150\n\
                [law.rve.physics.rolling]\nbeta = 1.0\neta = 0.3\n\
                [law.rve.physics.cohesion]\nnormal_strength = 2e5\nshear_strength = 2e5\n";
    let without = "[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 150\n";
    let run = |text: &str| {
        let model = grainmat::material::model_from_text(text).unwrap();
        let mut p = model.init_point(0).unwrap();
        let de = [2e-4, 2e-4, 0.0];
        let mut s = [0.0; 3];
        for _ in 0..5 {
            s = p.update(&de).unwrap().stress;
            p.commit();
        }
        // Saved and loaded, the point goes on bitwise as the original.
        let payload = p.save_payload().unwrap();
        let mut q = model.load_point(&payload).unwrap();
        let (a, b) = (p.update(&de).unwrap(), q.update(&de).unwrap());
        for k in 0..3 {
            assert_eq!(a.stress[k].to_bits(), b.stress[k].to_bits());
        }
        (s, payload)
    };
    let (s_with, payload_with) = run(with);
    let (s_without, payload_without) = run(without);
    // Extension by 1e-3 from 300 kPa: with rolling springs and bonds the response differs
    // from the plain one (the scene's physics is in force).
    assert_ne!(s_with, s_without);
    // The saved state carries its own physics (it is longer by the physics block) and loads
    // into a model whose scene has none.
    let plain_model = grainmat::material::model_from_text(without).unwrap();
    let mut q = plain_model.load_point(&payload_with).unwrap();
    q.update(&[1e-4, 1e-4, 0.0]).unwrap();
    assert!(payload_with.len() > payload_without.len());
}
