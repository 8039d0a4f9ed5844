//! Small fixed-size linear algebra and the one place where conventions live.
//!
//! Conventions (used everywhere in grainmat):
//! - SI units: m, N (per rod of thickness `t`), Pa, s.
//! - Continuum signs: stress positive in tension, strain positive in extension.
//!   Soil-mechanics quantities `p` and `εv` are reported compression-positive.
//! - Voigt order (xx, yy, xy); shear strain is the engineering shear `γxy = 2εxy`;
//!   shear stress is `σxy`.
//! - Tangent `D[i][j] = ∂σ_i/∂ε_j` in that Voigt order, stored row-major.

pub type Vec2 = nalgebra::Vector2<f64>;
pub type Mat2 = nalgebra::Matrix2<f64>;

/// Voigt 3-vector (xx, yy, xy).
pub type Voigt = [f64; 3];
/// Voigt 3×3 matrix, `m[i][j]`, row-major.
pub type Voigt33 = [[f64; 3]; 3];

/// Strain tensor from Voigt strain with engineering shear.
pub fn strain_tensor(e: &Voigt) -> Mat2 {
    Mat2::new(e[0], 0.5 * e[2], 0.5 * e[2], e[1])
}

/// Voigt strain (engineering shear) from a (symmetric part of a) tensor.
pub fn strain_voigt(m: &Mat2) -> Voigt {
    [m[(0, 0)], m[(1, 1)], m[(0, 1)] + m[(1, 0)]]
}

/// Stress tensor from Voigt stress.
pub fn stress_tensor(s: &Voigt) -> Mat2 {
    Mat2::new(s[0], s[2], s[2], s[1])
}

/// Voigt stress from the symmetric part of a tensor.
pub fn stress_voigt(m: &Mat2) -> Voigt {
    [m[(0, 0)], m[(1, 1)], 0.5 * (m[(0, 1)] + m[(1, 0)])]
}

/// Mean stress `p = -σii/2`, compression positive (Eq. 7, soil sign).
pub fn mean_stress(s: &Voigt) -> f64 {
    -0.5 * (s[0] + s[1])
}

/// Deviatoric stress `q = sqrt(s_ij s_ij / 2)` (Eq. 7, 2D).
pub fn deviatoric_stress(s: &Voigt) -> f64 {
    let d = 0.5 * (s[0] - s[1]);
    (d * d + s[2] * s[2]).sqrt()
}

/// Volumetric strain `εv = -εii`, compression positive (Eq. 8, soil sign).
pub fn volumetric_strain(e: &Voigt) -> f64 {
    -(e[0] + e[1])
}

/// Deviatoric strain `εq = sqrt(2 e_ij e_ij)` (Eq. 8, 2D) from Voigt strain with engineering shear.
pub fn deviatoric_strain(e: &Voigt) -> f64 {
    let d = 0.5 * (e[0] - e[1]);
    let exy = 0.5 * e[2];
    (2.0 * (2.0 * d * d + 2.0 * exy * exy)).sqrt()
}

/// `true` if every entry is finite.
pub fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Matrix-vector product in Voigt form.
pub fn mat_vec(m: &Voigt33, v: &Voigt) -> Voigt {
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invariants_of_uniaxial_states() {
        // Uniaxial compression σyy = -2: p = 1, q = 1.
        let s = [0.0, -2.0, 0.0];
        assert_eq!(mean_stress(&s), 1.0);
        assert!((deviatoric_stress(&s) - 1.0).abs() < 1e-15);
        // Pure shear γ = 2e-3 (εxy = 1e-3): εq = sqrt(2 * 2 * 1e-6) = 2e-3.
        let e = [0.0, 0.0, 2e-3];
        assert!((deviatoric_strain(&e) - 2e-3).abs() < 1e-15);
        assert_eq!(volumetric_strain(&[-1e-3, -1e-3, 0.0]), 2e-3);
    }

    #[test]
    fn voigt_round_trip() {
        let e = [1.0, 2.0, 3.0];
        assert_eq!(strain_voigt(&strain_tensor(&e)), e);
        let s = [1.0, 2.0, 3.0];
        assert_eq!(stress_voigt(&stress_tensor(&s)), s);
    }
}
