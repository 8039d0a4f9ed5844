//! Driving one material point as an element test would, through the [`MaterialPoint`]
//! interface only: a drained biaxial step and a finite-difference stiffness. Used by the
//! examples and tests that study a law's response (noise, loss of ellipticity).
//!
//! Signs: stress and strain tension positive, Voigt (xx, yy, xy) with engineering shear.

use super::{MaterialPoint, Response};
use crate::error::{GmError, GmResult};
use crate::math::{Voigt, Voigt33};

/// Find the lateral strain `de[0]` of the increment `de` from the committed state such that
/// `σxx = lateral` (Pa, e.g. `−300e3` for 300 kPa confinement): `iterations` corrections with
/// the point's tangent `D[0][0]` (under-relaxed by 0.7), then one more update with the final
/// `de`, whose response is returned. The point holds that update as its trial state (not
/// committed). `de[1]`, `de[2]` are left as given.
pub fn drained_step(
    p: &mut dyn MaterialPoint,
    de: &mut Voigt,
    lateral: f64,
    iterations: usize,
) -> GmResult<Response> {
    for _ in 0..iterations {
        let r = p.update(de)?;
        let k = r.tangent[0][0];
        if !(k.is_finite() && k > 0.0) {
            return Err(GmError::rve(format!(
                "drained step: tangent D[0][0] = {k} cannot correct the lateral strain"
            )));
        }
        de[0] += 0.7 * (lateral - r.stress[0]) / k;
    }
    p.update(de)
}

/// The stiffness `D[i][k] = (σ_i(de + h e_k) − σ_i(de − h e_k)) / 2h` (Pa) of the point's
/// response about the increment `de` from its committed state. Six updates; the trial state
/// left behind is the last one's. Keep `h` below the components of `de` that load the point
/// if the loading branch is wanted (an incrementally non-linear law, such as an RVE, answers
/// unloading with a different stiffness).
pub fn central_difference_tangent(
    p: &mut dyn MaterialPoint,
    de: &Voigt,
    h: f64,
) -> GmResult<Voigt33> {
    if !(h > 0.0 && h.is_finite()) {
        return Err(GmError::input(format!("perturbation h = {h} must be > 0")));
    }
    let mut d = [[0.0; 3]; 3];
    for k in 0..3 {
        let (mut up, mut dn) = (*de, *de);
        up[k] += h;
        dn[k] -= h;
        let su = p.update(&up)?.stress;
        let sd = p.update(&dn)?.stress;
        for i in 0..3 {
            d[i][k] = (su[i] - sd[i]) / (2.0 * h);
        }
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::elastic::plane_strain_matrix;
    use crate::material::model_from_text;

    const ELASTIC: &str = "[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n";

    #[test]
    fn central_difference_of_elasticity_is_its_matrix() {
        let model = model_from_text(ELASTIC).unwrap();
        let mut p = model.init_point(0).unwrap();
        let d = central_difference_tangent(p.as_mut(), &[1e-4, -2e-4, 5e-5], 1e-5).unwrap();
        let exact = plane_strain_matrix(1e8, 0.3);
        for i in 0..3 {
            for j in 0..3 {
                assert!((d[i][j] - exact[i][j]).abs() < 1e-6 * exact[0][0], "{d:?}");
            }
        }
        assert!(central_difference_tangent(p.as_mut(), &[0.0; 3], 0.0).is_err());
    }

    #[test]
    fn drained_step_holds_the_lateral_stress_and_leaves_a_trial() {
        let model = model_from_text(ELASTIC).unwrap();
        let mut p = model.init_point(0).unwrap();
        let mut de = [0.0, -1e-3, 0.0];
        let r = drained_step(p.as_mut(), &mut de, -3e4, 40).unwrap();
        // Plane-strain elasticity: σxx = λ'·... solved exactly by the linear correction.
        assert!((r.stress[0] + 3e4).abs() < 1e-6 * 3e4, "{:?}", r.stress);
        // Lateral expansion under axial compression (ν > 0) unless the confinement wins.
        let exact = plane_strain_matrix(1e8, 0.3);
        let expect = (-3e4 - exact[0][1] * de[1]) / exact[0][0];
        assert!((de[0] - expect).abs() < 1e-9, "{} vs {expect}", de[0]);
        // Nothing committed: the step is a trial, and reverting it restores the zero state.
        assert_eq!(p.stress(), r.stress);
        p.revert();
        assert_eq!(p.stress(), [0.0; 3]);
    }
}
