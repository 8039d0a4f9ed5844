//! Physics of the DEM engine checked against theory: each test would fail on a real bug.

use grainmat::dem::{Assembly, ContactParams, IntegrationParams, Particles, PeriodicCell};
use grainmat::rve::driver::strain_update;
use grainmat::rve::{elastic_tangent, UpdateSpec};

const RHO: f64 = 2650.0;
const T: f64 = 2e-3;

fn assembly(
    xy: &[[f64; 2]],
    r: &[f64],
    cell: PeriodicCell,
    contact: ContactParams,
    dt_factor: f64,
) -> Assembly {
    let integ = IntegrationParams {
        dt_factor,
        ..Default::default()
    };
    Assembly::new(Particles::new(xy, r, RHO, T), cell, contact, integ, T, RHO).unwrap()
}

fn kn(r1: f64, r2: f64) -> f64 {
    100e6 * 2.0 * r1 * r2 / (r1 + r2)
}

#[test]
fn two_disc_normal_force_equals_kn_times_overlap() {
    let (r1, r2) = (1e-3, 2e-3);
    let overlap = 1.5e-5;
    let ang: f64 = 0.7;
    let d = r1 + r2 - overlap;
    let c = [0.02, 0.02];
    let xy = [c, [c[0] + d * ang.cos(), c[1] + d * ang.sin()]];
    let a = assembly(
        &xy,
        &[r1, r2],
        PeriodicCell::rectangle(0.05, 0.05),
        ContactParams::default(),
        0.3,
    );
    let f = a.net_forces();
    let expected = kn(r1, r2) * overlap;
    // Force on disc 0 points away from disc 1, on disc 1 the opposite; no torque.
    let (fx0, fy0) = (f[0][0], f[0][1]);
    assert!(((fx0 * fx0 + fy0 * fy0).sqrt() - expected).abs() < 1e-9 * expected);
    assert!((fx0 + expected * ang.cos()).abs() < 1e-9 * expected);
    assert!((fy0 + expected * ang.sin()).abs() < 1e-9 * expected);
    assert_eq!(f[1][0], -fx0);
    assert_eq!(f[1][1], -fy0);
    assert_eq!(f[0][2], 0.0);
    // Apart: no force (no tension).
    let xy = [c, [c[0] + r1 + r2 + 1e-6, c[1]]];
    let a = assembly(
        &xy,
        &[r1, r2],
        PeriodicCell::rectangle(0.05, 0.05),
        ContactParams::default(),
        0.3,
    );
    assert_eq!(a.net_forces()[0], [0.0; 3]);
    assert_eq!(a.contact_count(), 0);
}

/// Total energy with velocities synchronized to the positions (leapfrog: v_{n} = v_{n-1/2} + F_n dt/(2m)).
fn total_energy(a: &Assembly) -> f64 {
    let f = a.net_forces();
    let p = &a.particles;
    let mut e = a.elastic_energy();
    for k in 0..p.len() {
        let vx = p.vx[k] + 0.5 * f[k][0] * p.inv_m[k] * a.dt;
        let vy = p.vy[k] + 0.5 * f[k][1] * p.inv_m[k] * a.dt;
        let w = p.omega[k] + 0.5 * f[k][2] * p.inv_i[k] * a.dt;
        e += 0.5 * (vx * vx + vy * vy) / p.inv_m[k] + 0.5 * w * w / p.inv_i[k];
    }
    e
}

#[test]
fn undamped_elastic_collision_conserves_energy() {
    let r = 1e-3;
    let gap = 2e-7;
    let xy = [[0.02, 0.02], [0.02 + 2.0 * r + gap, 0.02]];
    let contact = ContactParams {
        damping: 0.0,
        ..Default::default()
    };
    let mut a = assembly(
        &xy,
        &[r, r],
        PeriodicCell::rectangle(0.05, 0.05),
        contact,
        1e-3,
    );
    a.particles.vx[0] = 0.01;
    a.particles.vx[1] = -0.01;
    let e0 = total_energy(&a);
    let h = a.cell.h;
    let mut max_dev: f64 = 0.0;
    let mut touched = false;
    for _ in 0..10_000 {
        a.step(&h).unwrap();
        touched |= a.contact_count() > 0;
        max_dev = max_dev.max((total_energy(&a) - e0).abs() / e0);
    }
    assert!(touched, "the discs never collided");
    assert_eq!(a.contact_count(), 0, "the discs should have separated");
    assert!(max_dev < 1e-6, "relative energy deviation {max_dev:e}");
    // Momentum is conserved exactly up to round-off.
    let px = a.particles.vx[0] / a.particles.inv_m[0] + a.particles.vx[1] / a.particles.inv_m[1];
    assert!(px.abs() < 1e-12);
}

#[test]
fn sliding_contact_caps_at_coulomb_limit_opposite_to_slip() {
    let r = 1e-3;
    let overlap = 1e-5;
    let xy = [[0.02, 0.02], [0.02 + 2.0 * r - overlap, 0.02]];
    let mut a = assembly(
        &xy,
        &[r, r],
        PeriodicCell::rectangle(0.05, 0.05),
        ContactParams::default(),
        0.3,
    );
    let fnrm = kn(r, r) * overlap;
    let mu = 0.5f64.tan();
    // Small slip: the tangential spring is linear, ft = kt·Δu.
    let dt = a.dt;
    a.particles.vy[1] = 1e-6;
    a.evaluate_forces(dt);
    let f = a.net_forces();
    let kt = 0.7 * kn(r, r);
    assert!((f[1][1] + kt * 1e-6 * dt).abs() < 1e-9 * kt * 1e-6 * dt);
    // Large slip upwards of disc 1: its friction force points down, magnitude fn·tanφ.
    for _ in 0..5 {
        a.particles.vy[1] = 1.0;
        a.evaluate_forces(dt);
    }
    let f = a.net_forces();
    assert!((f[1][1] + mu * fnrm).abs() < 1e-9 * fnrm, "{:?}", f[1]);
    assert!((f[0][1] - mu * fnrm).abs() < 1e-9 * fnrm);
    // Torques: both discs get r·ft with ft = +μ fn along t = ẑ×n = +y for the pair 0→1.
    assert!((f[0][2] - r * mu * fnrm).abs() < 1e-9 * r * fnrm);
    assert!((f[1][2] - r * mu * fnrm).abs() < 1e-9 * r * fnrm);
    // Reverse slip: the force flips sign and stays capped.
    for _ in 0..20 {
        a.particles.vy[1] = -1.0;
        a.evaluate_forces(dt);
    }
    let f = a.net_forces();
    assert!((f[1][1] - mu * fnrm).abs() < 1e-9 * fnrm);
}

#[test]
fn contact_across_the_boundary_of_a_sheared_cell_matches_its_interior_twin() {
    let r = [1.2e-3, 2.1e-3];
    let d = r[0] + r[1] - 2e-5;
    let ang: f64 = 0.4;
    let branch = [d * ang.cos(), d * ang.sin()];
    let mut cell = PeriodicCell::rectangle(0.04, 0.03);
    cell.h[(0, 1)] = 0.012; // shear
    cell.h[(1, 0)] = 0.003;
    // Twin inside the cell.
    let p0 = [0.02, 0.015];
    let inside = [p0, [p0[0] + branch[0], p0[1] + branch[1]]];
    // Across the boundary: disc 1 is placed at its image position minus a cell vector h1 + h2.
    let (sx, sy) = cell.shift(1, 1);
    let q0 = [0.04 + 0.012 - 0.5e-3, 0.03 + 0.003 - 0.5e-3]; // near the far corner
    let across = [q0, [q0[0] + branch[0] - sx, q0[1] + branch[1] - sy]];
    let a = assembly(&inside, &r, cell.clone(), ContactParams::default(), 0.3);
    let b = assembly(&across, &r, cell, ContactParams::default(), 0.3);
    assert_eq!(a.contact_count(), 1);
    assert_eq!(b.contact_count(), 1);
    let (fa, fb) = (a.net_forces(), b.net_forces());
    for k in 0..2 {
        for c in 0..2 {
            assert!((fa[k][c] - fb[k][c]).abs() < 1e-9 * fa[0][0].abs().max(fa[0][1].abs()));
        }
    }
    let (sa, sb) = (a.stress(), b.stress());
    for k in 0..3 {
        assert!((sa[k] - sb[k]).abs() < 1e-9 * sa[0].abs());
    }
}

#[test]
fn affine_deformation_without_contacts_maps_positions_exactly_with_zero_stress() {
    let xy = [[0.01, 0.01], [0.03, 0.012], [0.02, 0.03], [0.035, 0.035]];
    let r = [1e-3, 1.5e-3, 2e-3, 1e-3];
    let mut a = assembly(
        &xy,
        &r,
        PeriodicCell::rectangle(0.05, 0.05),
        ContactParams::default(),
        0.3,
    );
    let x0 = (a.particles.x.clone(), a.particles.y.clone());
    let de = [2e-3, -3e-3, 1.5e-3];
    let spec = UpdateSpec {
        relax_max_steps: 0,
        ..Default::default()
    };
    let out = strain_update(&mut a, &de, 0.0, &spec).unwrap();
    assert_eq!(out.deform_steps, 300);
    let g = [[de[0], 0.5 * de[2]], [0.5 * de[2], de[1]]];
    for k in 0..4 {
        let ex = x0.0[k] + g[0][0] * x0.0[k] + g[0][1] * x0.1[k];
        let ey = x0.1[k] + g[1][0] * x0.0[k] + g[1][1] * x0.1[k];
        assert!((a.particles.x[k] - ex).abs() < 1e-15, "{k}");
        assert!((a.particles.y[k] - ey).abs() < 1e-15, "{k}");
    }
    assert_eq!(a.stress(), [0.0; 3]);
    let e = a.cell.strain();
    for k in 0..3 {
        assert!((e[k] - de[k]).abs() < 1e-15);
    }
}

#[test]
fn love_stress_of_a_hand_built_configuration() {
    // Three discs: 0–1 overlapping along x, 1–2 overlapping at 90°, with a tangential force on 0–1.
    let r = 1e-3;
    let (o1, o2) = (1e-5, 2e-5);
    let xy = [
        [0.01, 0.01],
        [0.01 + 2.0 * r - o1, 0.01],
        [0.01 + 2.0 * r - o1, 0.01 + 2.0 * r - o2],
    ];
    let mut a = assembly(
        &xy,
        &[r, r, r],
        PeriodicCell::rectangle(0.05, 0.04),
        ContactParams::default(),
        0.3,
    );
    let k = kn(r, r);
    let (f1, f2) = (k * o1, k * o2);
    let area_t = 0.05 * 0.04 * T;
    let (d1, d2) = (2.0 * r - o1, 2.0 * r - o2);
    // σ = (1/(A t)) Σ f_i ⊗ d with f_i = −fn n (compression negative).
    let s = a.love_stress_tensor();
    assert!((s[0] - (-f1 * d1) / area_t).abs() < 1e-9 * f1 * d1 / area_t);
    assert!((s[3] - (-f2 * d2) / area_t).abs() < 1e-9 * f2 * d2 / area_t);
    assert!(s[1].abs() < 1e-12 && s[2].abs() < 1e-12);
    // Add a tangential force on contact 0–1 (t = +y): f_0 gains +ft·ŷ, so σyx = ft·d1/(A t), σxy = 0.
    let dt = a.dt;
    a.particles.vy[1] = 1e-3;
    a.evaluate_forces(dt);
    a.particles.vy[1] = 0.0;
    let ft = 0.7 * k * 1e-3 * dt;
    let s = a.love_stress_tensor();
    assert!(
        (s[2] - ft * d1 / area_t).abs() < 1e-6 * ft * d1 / area_t,
        "{s:?}"
    );
    assert!(s[1].abs() < 1e-9 * ft * d1 / area_t);
    let sym = a.stress();
    assert!((sym[2] - 0.5 * ft * d1 / area_t).abs() < 1e-6 * ft * d1 / area_t);
}

#[test]
fn save_restore_continue_is_bitwise_identical() {
    let mut scene = grainmat::rve::RveScene::default();
    scene.particles.count = 150;
    let (mut a, _) = grainmat::rve::generate(&scene, &mut |_, _| {}).unwrap();
    let spec = UpdateSpec::default();
    strain_update(&mut a, &[1e-3, -2e-3, 5e-4], 0.0, &spec).unwrap();
    let bytes = postcard::to_stdvec(&a).unwrap();
    let mut b: Assembly = postcard::from_bytes(&bytes).unwrap();
    let json = serde_json::to_string(&a).unwrap();
    let mut c: Assembly = serde_json::from_str(&json).unwrap();
    for m in [&mut a, &mut b, &mut c] {
        strain_update(m, &[-1e-3, -3e-3, 1e-3], 0.0, &spec).unwrap();
    }
    for m in [&b, &c] {
        assert_eq!(a.steps, m.steps);
        for k in 0..a.particles.len() {
            assert_eq!(a.particles.x[k].to_bits(), m.particles.x[k].to_bits());
            assert_eq!(a.particles.vy[k].to_bits(), m.particles.vy[k].to_bits());
            assert_eq!(
                a.particles.omega[k].to_bits(),
                m.particles.omega[k].to_bits()
            );
        }
        let (sa, sm) = (a.stress(), m.stress());
        for k in 0..3 {
            assert_eq!(sa[k].to_bits(), sm[k].to_bits());
        }
    }
}

#[test]
fn eq9_tangent_matches_finite_difference_of_affine_response() {
    let mut scene = grainmat::rve::RveScene::default();
    scene.particles.count = 400;
    let (base, _) = grainmat::rve::generate(&scene, &mut |_, _| {}).unwrap();
    let d9 = elastic_tangent(&base);
    let spec = UpdateSpec {
        relax_max_steps: 0,
        ..Default::default()
    };
    let h = 1e-7;
    let s0 = {
        let mut a = base.clone();
        a.stop_motion();
        strain_update(&mut a, &[0.0; 3], 0.0, &spec).unwrap();
        a.stress()
    };
    for k in 0..3 {
        let mut a = base.clone();
        a.stop_motion();
        let mut de = [0.0; 3];
        de[k] = h;
        let out = strain_update(&mut a, &de, 0.0, &spec).unwrap();
        assert_eq!(out.deform_steps, 1);
        let s = a.stress();
        let scale = d9[k][k].abs();
        for i in 0..3 {
            let fd = (s[i] - s0[i]) / h;
            // Both zero-step and one-step states have the same motionless start; the only difference is the strain.
            assert!(
                (fd - d9[i][k]).abs() < 0.03 * scale,
                "D[{i}][{k}]: finite difference {fd:.4e} vs Eq. 9 {:.4e}",
                d9[i][k]
            );
        }
    }
    // Sanity of Eq. 9 itself: symmetric up to the few sliding contacts' Coulomb terms, positive diagonal.
    let sliding = grainmat::rve::homogenize(&base).sliding_fraction;
    let tol = if sliding == 0.0 { 1e-9 } else { 0.02 };
    assert!((d9[0][1] - d9[1][0]).abs() < tol * d9[0][0]);
    assert!(d9[0][0] > 0.0 && d9[1][1] > 0.0 && d9[2][2] > 0.0);
}

#[test]
fn one_and_two_threads_are_bitwise_identical() {
    // Big enough that the parallel path runs (≥ 8192 Verlet pairs).
    let mut scene = grainmat::rve::RveScene::default();
    scene.particles.count = 4000;
    scene.packing.initial_solid_fraction = 0.5;
    let (p, cell) = grainmat::rve::packing::random_gas(&scene).unwrap();
    let base = Assembly::new(
        p,
        cell,
        ContactParams::default(),
        IntegrationParams::default(),
        T,
        RHO,
    )
    .unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut a = base.clone();
            a.threads = threads;
            a.parallel_min_pairs = 0;
            let spec = UpdateSpec {
                max_strain_per_step: 1e-4,
                relax_max_steps: 0,
                ..Default::default()
            };
            strain_update(&mut a, &[-0.15, -0.15, 0.0], 0.0, &spec).unwrap();
            a
        })
    };
    let (a, b) = (run(1), run(2));
    assert!(
        a.pair_count() > 3 * 2048,
        "several chunks expected: {} pairs",
        a.pair_count()
    );
    assert!(a.contact_count() > 1000);
    for k in 0..a.particles.len() {
        assert_eq!(a.particles.x[k].to_bits(), b.particles.x[k].to_bits());
        assert_eq!(
            a.particles.omega[k].to_bits(),
            b.particles.omega[k].to_bits()
        );
    }
    assert_eq!(a.stress().map(f64::to_bits), b.stress().map(f64::to_bits));
}
