//! Stability at the extremes (issue 19), strain increments: every size from 1e-12 to 1e-1 in
//! one call, increments that open the packing to no contact at all, long runs of tiny
//! increments against one big one and against none, and 10⁴ update/revert cycles. Everything
//! goes through the exported C functions, as a host calls them (docs/stability.md).

mod extremes_support;
use extremes_support::*;
use grainmat::capi::*;

/// A small DEM RVE (60 discs, the paper's contact law), default update settings.
fn dem() -> Model {
    Model::new(&dem_scene(60, "")).unwrap()
}

#[test]
fn every_increment_size_from_1e_12_to_1e_1_is_finite_and_physical_or_cleanly_refused() {
    let m = dem();
    let mut p = m.point(0);
    let before = p.save();
    let s0 = p.stress();
    let p0 = -0.5 * (s0[0] + s0[1]);
    assert!((p0 - 3e5).abs() < 0.01 * 3e5, "packed at {p0}");
    let elastic = p.update(&[0.0; 3]).unwrap();
    p.revert();
    let d = elastic.tangent;
    for e in -12..=-1 {
        for (name, dir) in [
            ("axial compression", [0.0, -1.0, 0.0]),
            ("axial extension", [0.0, 1.0, 0.0]),
            ("shear", [0.0, 0.0, 1.0]),
            ("isotropic compression", [-1.0, -1.0, 0.0]),
        ] {
            for mag in [1.0, 5.0] {
                let a = mag * 10f64.powi(e);
                if a > 0.1 {
                    continue;
                }
                let de = [a * dir[0], a * dir[1], a * dir[2]];
                let r = p.update(&de);
                match r {
                    Ok(o) => {
                        assert!(o.finite(), "{name} {a:e}: {o:?}");
                        // Soft increment (2 %): the host is asked to cut back above it.
                        if a > 0.02 {
                            assert!(o.step_ratio < 1.0, "{name} {a:e}: {o:?}");
                        }
                        // Small increments: the response is the elastic one, D·Δε.
                        if a <= 1e-7 {
                            for i in 0..3 {
                                let lin: f64 =
                                    s0[i] + (0..3).map(|j| d[3 * i + j] * de[j]).sum::<f64>();
                                let dev = (o.stress[i] - lin).abs();
                                // The DEM's relaxation noise floor on a packed state is far
                                // below 1e-3·p0; the linear change itself is < 1e-7·D.
                                assert!(
                                    dev < 1e-3 * p0,
                                    "{name} {a:e} σ{i}: {} vs {lin} ({dev:e})",
                                    o.stress[i]
                                );
                            }
                        }
                        // Compression never makes the mean stress tensile; a compressive
                        // increment above the noise floor raises p.
                        assert!(o.p() >= 0.0, "{name} {a:e}: p = {}", o.p());
                        if name == "isotropic compression" && a >= 1e-4 {
                            assert!(o.p() > p0, "{name} {a:e}: p = {} <= {p0}", o.p());
                        }
                        p.revert();
                    }
                    Err(f) => {
                        assert!(
                            f.status == GM_ERR_RVE_FAILURE
                                || f.status == GM_ERR_INCREMENT_TOO_LARGE,
                            "{name} {a:e}: {} {}",
                            f.name(),
                            f.message
                        );
                    }
                }
                assert_eq!(p.save(), before, "{name} {a:e}: committed state changed");
            }
        }
    }
    // Above the largest accepted increment: a retryable refusal that names the number and
    // the limit, the committed state bitwise untouched.
    for a in [0.2000001, 0.5, 10.0, 1e300] {
        let f = p.update(&[0.0, -a, 0.0]).unwrap_err();
        assert_eq!(f.status, GM_ERR_INCREMENT_TOO_LARGE, "{a:e}: {}", f.message);
        assert!(
            f.message.contains("2e-1") && f.message.contains(&format!("{:?}", -a)),
            "{}",
            f.message
        );
        assert_eq!(p.save(), before);
    }
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let f = p.update(&[bad, 0.0, 0.0]).unwrap_err();
        assert_eq!(f.status, GM_ERR_INVALID_INPUT, "{}", f.message);
        assert_eq!(p.save(), before);
    }
}

#[test]
fn an_increment_that_opens_the_packing_gives_zero_stress_and_a_zero_tangent() {
    let m = dem();
    let mut p = m.point(0);
    let ic = state_index("contacts");
    assert!(p.state()[ic] > 30.0);
    for de in [
        [0.05, 0.05, 0.0],
        [0.2, 0.2, 0.0],
        [0.2, 0.0, 0.0],
        [0.0, 0.2, 0.0],
        [0.2, 0.2, 0.2],
    ] {
        let before = p.save();
        for kind in [GM_TANGENT_ELASTIC, GM_TANGENT_SECANT, GM_TANGENT_CONSISTENT] {
            let o = p.update_kind(&de, kind).unwrap();
            assert!(o.finite(), "{de:?} kind {kind}: {o:?}");
            let st = p.state();
            assert!(st.iter().all(|v| v.is_finite()), "{de:?}: {st:?}");
            assert_eq!(st[ic], 0.0, "{de:?}: contacts left");
            assert_eq!(o.stress, [0.0; 3], "{de:?}: stress of an open packing");
            // No contact, no stiffness: the tangent says so (all nine entries zero), so a
            // host's assembly sees a zero material stiffness, not garbage.
            if kind != GM_TANGENT_SECANT {
                assert_eq!(o.tangent, [0.0; 9], "{de:?} kind {kind}");
            } else {
                // Secant: σ − σ₀ over Δε, finite.
                assert!(o.tangent.iter().all(|v| v.is_finite()));
            }
            p.revert();
            assert_eq!(p.save(), before);
        }
    }
    // Committed open: the next update from the gas is finite, and closing it again by the
    // same strain gives contacts and a compressive stress back.
    let o = p.update(&[0.05, 0.05, 0.0]).unwrap();
    p.commit();
    assert_eq!(o.stress, [0.0; 3]);
    let o = p.update(&[0.0, 0.0, 0.0]).unwrap();
    assert!(o.finite() && o.stress == [0.0; 3]);
    p.revert();
    let mut closed = None;
    for _ in 0..20 {
        let o = p.update(&[-0.01, -0.01, 0.0]).unwrap();
        assert!(o.finite(), "{o:?}");
        p.commit();
        if o.p() > 0.0 {
            closed = Some(o);
            break;
        }
    }
    let o = closed.expect("recompression gave no stress back");
    assert!(p.state()[ic] > 0.0 && o.p() > 0.0, "{o:?}");
}

#[test]
fn a_thousand_zero_or_tiny_increments_do_not_drift() {
    let m = dem();
    let mut p = m.point(0);
    let s0 = p.stress();
    let p0 = -0.5 * (s0[0] + s0[1]);
    // Zero increments, committed: nothing to do, the state does not move at all.
    let before = p.save();
    for _ in 0..1000 {
        let o = p.update(&[0.0; 3]).unwrap();
        assert_eq!(o.stress, s0);
        p.commit();
    }
    assert_eq!(p.save(), before, "1000 zero increments changed the state");
    // 1000 increments of 1e-12 (10⁻⁹ in all): the stress moves by D·1e-9 (~1e-2 Pa), well
    // below the 1e-4·p0 this test allows — no accumulation of round-off or relaxation noise.
    for _ in 0..1000 {
        p.update(&[0.0, -1e-12, 0.0]).unwrap();
        p.commit();
    }
    let s = p.stress();
    assert!(rel(&s, &s0, p0) < 1e-4, "{s:?} vs {s0:?}");
    // 100 increments of 1e-6 against one of 1e-4 from the same state: the same path up to
    // the relaxation between increments. Both move the stress by about D·1e-4; they agree
    // within a fraction of that change.
    let fresh = m.point(0);
    let mut big = fresh;
    let one = big.update(&[0.0, -1e-4, 0.0]).unwrap();
    let mut small = m.point(0);
    for _ in 0..100 {
        small.update(&[0.0, -1e-6, 0.0]).unwrap();
        small.commit();
    }
    let many = small.stress();
    let change = rel(&one.stress, &s0, 1.0);
    assert!(change > 1e-3 * p0, "1e-4 moved the stress by only {change}");
    let diff = rel(&many, &one.stress, 1.0);
    eprintln!("1e-4 in one: Δσ {change:.4e} Pa; in 100 steps: differs by {diff:.4e} Pa");
    assert!(
        diff < 0.1 * change,
        "{many:?} vs {:?} (change {change})",
        one.stress
    );
}

#[test]
fn closed_form_laws_integrate_tiny_increments_without_drift() {
    for scene in [
        "[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n",
        "[law]\nkind = \"drucker_prager\"\nyoung = 1e8\npoisson = 0.3\ncohesion = 1e5\nfriction_angle = 30.0\n",
    ] {
        let m = Model::new(scene).unwrap();
        let mut big = m.point(0);
        let one = big.update(&[1e-5, -1e-4, 3e-5]).unwrap();
        let mut small = m.point(0);
        for _ in 0..10_000 {
            small.update(&[1e-9, -1e-8, 3e-9]).unwrap();
            small.commit();
        }
        let s = small.stress();
        let scale = one.stress.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(rel(&s, &one.stress, scale) < 1e-9, "{scene}: {s:?} vs {:?}", one.stress);
    }
}

#[test]
fn ten_thousand_update_revert_cycles_leave_the_committed_state_bitwise_equal() {
    let m = Model::new(&dem_scene(
        40,
        "[law.rve.update]\nmax_strain_per_step = 1e-4\nrelax_max_steps = 40\n",
    ))
    .unwrap();
    let mut p = m.point(0);
    p.update(&[0.0, -1e-3, 0.0]).unwrap();
    p.commit();
    let before = p.save();
    let first = p.update(&[1e-4, -2e-4, 5e-5]).unwrap();
    p.revert();
    for k in 0..10_000u32 {
        // Alternate the increment (and a refused one now and then) so that the trial state
        // differs from cycle to cycle.
        let de = match k % 4 {
            0 => [1e-4, -2e-4, 5e-5],
            1 => [0.0, 1e-3, 0.0],
            2 => [-3e-4, 0.0, 0.0],
            _ => [0.0, -0.5, 0.0],
        };
        let r = p.update(&de);
        if k % 4 == 3 {
            assert_eq!(r.unwrap_err().status, GM_ERR_INCREMENT_TOO_LARGE);
        } else if k % 4 == 0 {
            assert_eq!(r.unwrap(), first, "cycle {k}");
        } else {
            assert!(r.unwrap().finite());
        }
        p.revert();
        if k % 1000 == 0 {
            assert_eq!(p.save(), before, "cycle {k}");
        }
    }
    assert_eq!(p.save(), before);
    for scene in [
        "[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n",
        "[law]\nkind = \"drucker_prager\"\nyoung = 1e8\npoisson = 0.3\ncohesion = 1e4\nfriction_angle = 30.0\n",
    ] {
        let m = Model::new(scene).unwrap();
        let mut p = m.point(0);
        p.update(&[0.0, -2e-3, 0.0]).unwrap();
        p.commit();
        let before = p.save();
        let first = p.update(&[0.0, -1e-2, 1e-3]).unwrap();
        p.revert();
        for _ in 0..10_000 {
            assert_eq!(p.update(&[0.0, -1e-2, 1e-3]).unwrap(), first);
            p.revert();
        }
        assert_eq!(p.save(), before, "{scene}");
    }
}
