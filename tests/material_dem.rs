//! The `dem_rve` law through the Model / MaterialPoint interface (what the C ABI wraps).

use grainmat::material::{model_from_text, TangentKind};

const SCENE: &str = r#"
[law]
kind = "dem_rve"
[law.rve.particles]
count = 150
"#;

#[test]
fn point_starts_in_equilibrium_and_commit_revert_follow_the_contract() {
    let model = model_from_text(SCENE).unwrap();
    assert_eq!(model.law(), "dem_rve");
    let names = model.state_names();
    let mut p = model.init_point(0).unwrap();
    let s0 = p.stress();
    assert!((s0[0] + 300e3).abs() < 0.005 * 300e3 && (s0[1] + 300e3).abs() < 0.005 * 300e3);
    // A zero increment returns the initial equilibrium state: no DEM step needed.
    let r = p.update(&[0.0; 3]).unwrap();
    assert_eq!(r.stress, s0);
    assert_eq!(r.step_ratio, 1.0);
    let st = p.state();
    assert_eq!(st.len(), names.len());
    let at = |n: &str| st[names.iter().position(|x| *x == n).unwrap()];
    assert_eq!(at("dem_steps"), 0.0);
    assert!((at("p") - 300e3).abs() < 0.005 * 300e3);
    p.revert();

    // Same increment twice from the committed state: bitwise the same.
    let de = [1e-4, -5e-4, 2e-4];
    let a = p.update(&de).unwrap();
    let b = p.update(&de).unwrap();
    assert_eq!(a, b);
    // Compression along y stiffens σyy (more negative) and Eq. 9 is positive on the diagonal.
    assert!(a.stress[1] < s0[1]);
    assert!(a.tangent[0][0] > 0.0 && a.tangent[1][1] > 0.0 && a.tangent[2][2] > 0.0);
    // Revert drops the trial; commit makes it the start of the next increment.
    p.revert();
    assert_eq!(p.stress(), s0);
    p.update(&de).unwrap();
    p.commit();
    assert_eq!(p.stress(), a.stress);
    let c = p.update(&[0.0; 3]).unwrap();
    assert!((c.stress[1] - a.stress[1]).abs() < 0.05 * 300e3);

    // Save/load the committed state: the continuation is bitwise identical.
    let bytes = p.save_payload().unwrap();
    let mut q = model.load_point(&bytes).unwrap();
    let next = [-2e-4, -3e-4, 0.0];
    assert_eq!(p.update(&next).unwrap(), q.update(&next).unwrap());
}

#[test]
fn tangent_kinds_and_step_ratio() {
    let model = model_from_text(SCENE).unwrap();
    let mut p = model.init_point(0).unwrap();
    let de = [0.0, -1e-3, 0.0];
    let el = p.update_with(&de, TangentKind::Elastic).unwrap();
    let co = p.update_with(&de, TangentKind::Consistent).unwrap();
    let se = p.update_with(&de, TangentKind::Secant).unwrap();
    // Same stress whatever the tangent; the relaxed (consistent) and secant tangents are softer
    // than the affine Eq. 9 estimate along the loading direction.
    assert_eq!(el.stress, co.stress);
    assert_eq!(el.stress, se.stress);
    assert!(
        co.tangent[1][1] < el.tangent[1][1],
        "{} vs {}",
        co.tangent[1][1],
        el.tangent[1][1]
    );
    assert!(se.tangent[1][1] <= el.tangent[1][1]);
    // A large increment is followed but the host is asked to cut it.
    let big = p.update(&[0.0, -0.04, 0.0]).unwrap();
    assert!((big.step_ratio - 0.5).abs() < 1e-12, "{}", big.step_ratio);
    // Too large or non-finite: refused, committed state untouched.
    let s0 = model.init_point(0).unwrap().stress();
    p.revert();
    assert_eq!(
        p.update(&[0.0, -0.5, 0.0]).unwrap_err().kind,
        grainmat::ErrorKind::IncrementTooLarge
    );
    assert_eq!(
        p.update(&[f64::NAN, 0.0, 0.0]).unwrap_err().kind,
        grainmat::ErrorKind::InvalidInput
    );
    assert_eq!(p.stress(), s0);
}

#[test]
fn seeded_points_get_their_own_packing() {
    let scene = SCENE.replace(
        "kind = \"dem_rve\"",
        "kind = \"dem_rve\"\npoints = \"seeded\"",
    );
    let model = model_from_text(&scene).unwrap();
    let a = model.init_point(3).unwrap();
    let b = model.init_point(4).unwrap();
    let a2 = model.init_point(3).unwrap();
    assert_ne!(a.particles(), b.particles());
    assert_eq!(a.particles(), a2.particles());
    assert!(!a.contacts().is_empty());
}

#[test]
fn own_packing_points_are_an_imperfection_of_identical_points() {
    let identical = SCENE.replace(
        "kind = \"dem_rve\"",
        "kind = \"dem_rve\"\nown_packing = [4]",
    );
    let seeded = SCENE.replace(
        "kind = \"dem_rve\"",
        "kind = \"dem_rve\"\npoints = \"seeded\"",
    );
    let model = model_from_text(&identical).unwrap();
    let reference = model_from_text(&seeded).unwrap();
    let (p3, p4, p5) = (
        model.init_point(3).unwrap(),
        model.init_point(4).unwrap(),
        model.init_point(5).unwrap(),
    );
    // The other points copy the shared packing; point 4 packs with seed + 4, as seeded mode does.
    assert_eq!(p3.particles(), p5.particles());
    assert_ne!(p3.particles(), p4.particles());
    assert_eq!(p4.particles(), reference.init_point(4).unwrap().particles());
    // Seeded points all pack their own: the list would mean nothing, so it is refused.
    let both = seeded.replace(
        "points = \"seeded\"",
        "points = \"seeded\"\nown_packing = [1]",
    );
    let err = model_from_text(&both).err().expect("refused");
    assert!(err.message.contains("own_packing"), "{}", err.message);
}

/// Two hosts interpolate the same strain increment to within a few ulps. The update's response
/// must not jump there: a round increment (1e-3 at the default 1e-5 per DEM step) sits exactly
/// on a step-count boundary, where a one-step difference changed the stress by ~3e-5 relative.
#[test]
fn update_is_insensitive_to_last_bit_changes_of_a_round_increment() {
    let model = model_from_text(SCENE).unwrap();
    let names = model.state_names();
    let steps_at = names.iter().position(|x| *x == "dem_steps").unwrap();
    let ulps = |x: f64, k: i64| f64::from_bits((x.to_bits() as i64 + k) as u64);
    let base = [3.1e-4, -1e-3, 0.0];
    let mut reference = None;
    for k in [-3i64, -1, 0, 1, 3] {
        let mut p = model.init_point(0).unwrap();
        let de = [base[0], ulps(base[1], k), base[2]];
        let r = p.update(&de).unwrap();
        let state = p.state();
        let (s_ref, steps_ref) = *reference.get_or_insert((r.stress, state[steps_at]));
        assert_eq!(
            state[steps_at], steps_ref,
            "{k} ulps: another DEM step count"
        );
        for c in 0..3 {
            let rel = (r.stress[c] - s_ref[c]).abs() / 300e3;
            assert!(
                rel < 1e-9,
                "{k} ulps: stress[{c}] differs by {rel:e} relative"
            );
        }
    }
}
