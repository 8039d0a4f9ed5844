//! Loss of ellipticity (Rice 1976): can a plane band of normal `n` form in a homogeneous state
//! whose incremental response is `dσ = D dε`?
//!
//! A velocity-gradient jump `g ⊗ n` across the band is compatible with equilibrium when the
//! acoustic tensor `A(n) = Bᵀ D B` is singular, `B` mapping the jump `g` to the plane strain
//! `[g_x n_x, g_y n_y, g_x n_y + g_y n_x]` (Voigt xx, yy, xy, engineering shear) and `Bᵀ` the
//! stress to the traction `σ·n`. `det A(n) > 0` for every `n` means the response is elliptic
//! (no band); the first state with `min_n det A ≤ 0` is the earliest onset of localization in
//! a perfectly homogeneous sample. Small strain, no geometric (stress) terms.

use crate::math::Voigt33;

/// Acoustic tensor `Bᵀ D B` (Pa) for the unit normal `(nx, ny)`. `D` in Voigt order with
/// engineering shear (the plugin's tangent convention).
pub fn acoustic_tensor(d: &Voigt33, nx: f64, ny: f64) -> [[f64; 2]; 2] {
    let b = [[nx, 0.0], [0.0, ny], [ny, nx]];
    let mut a = [[0.0; 2]; 2];
    for r in 0..2 {
        for c in 0..2 {
            for i in 0..3 {
                for j in 0..3 {
                    a[r][c] += b[i][r] * d[i][j] * b[j][c];
                }
            }
        }
    }
    a
}

/// The most critical band of `D`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CriticalBand {
    /// `min_n det A(n)` (Pa²); `≤ 0`: a band is possible.
    pub min_det: f64,
    /// Angle of the critical normal from the x axis (deg, in [0, 180)).
    pub normal_deg: f64,
    /// Inclination of the band itself (along `(−n_y, n_x)`) from the x axis, folded into
    /// [0°, 90°] (deg): 90° is a vertical band.
    pub inclination_deg: f64,
}

/// Scan the band normals over [0°, 180°) in steps of `step_deg` and return the one with the
/// smallest `det A` (the first of equal minima).
pub fn critical_band(d: &Voigt33, step_deg: f64) -> CriticalBand {
    assert!(step_deg > 0.0 && step_deg <= 90.0, "step_deg in (0, 90]");
    let count = (180.0 / step_deg).round() as usize;
    let mut best = CriticalBand {
        min_det: f64::INFINITY,
        normal_deg: 0.0,
        inclination_deg: 90.0,
    };
    for k in 0..count {
        let deg = k as f64 * step_deg;
        let (ny, nx) = deg.to_radians().sin_cos();
        let a = acoustic_tensor(d, nx, ny);
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        if det < best.min_det {
            best = CriticalBand {
                min_det: det,
                normal_deg: deg,
                inclination_deg: nx.abs().atan2(ny.abs()).to_degrees(),
            };
        }
    }
    best
}

/// The band mode of the critical normal: the jump direction `g` (unit) that the acoustic tensor
/// maps to the smallest traction `|A g|` (its null vector once `det A = 0`), and the strain a
/// unit jump per unit band width imposes, `B g = [g_x n_x, g_y n_y, g_x n_y + g_y n_x]` (Voigt,
/// engineering shear).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandMode {
    /// The critical band of `D` (see [`critical_band`]).
    pub band: CriticalBand,
    /// Unit band normal `n`.
    pub normal: [f64; 2],
    /// Unit jump direction `g`.
    pub jump: [f64; 2],
    /// `B g` (Voigt xx, yy, xy; engineering shear).
    pub strain: [f64; 3],
    /// `A(n) g` (Pa): the traction the linearized response opposes to the unit mode.
    pub traction: [f64; 2],
}

/// The band mode of `D` at its critical normal (normals scanned every `step_deg`).
pub fn band_mode(d: &Voigt33, step_deg: f64) -> BandMode {
    let band = critical_band(d, step_deg);
    let (ny, nx) = band.normal_deg.to_radians().sin_cos();
    let a = acoustic_tensor(d, nx, ny);
    let jump = least_singular_vector(&a);
    let traction = [
        a[0][0] * jump[0] + a[0][1] * jump[1],
        a[1][0] * jump[0] + a[1][1] * jump[1],
    ];
    BandMode {
        band,
        normal: [nx, ny],
        jump,
        strain: [jump[0] * nx, jump[1] * ny, jump[0] * ny + jump[1] * nx],
        traction,
    }
}

/// Unit right singular vector of the least singular value of `a` (the least eigenvector of
/// `aᵀa`).
fn least_singular_vector(a: &[[f64; 2]; 2]) -> [f64; 2] {
    let p = a[0][0] * a[0][0] + a[1][0] * a[1][0];
    let q = a[0][1] * a[0][1] + a[1][1] * a[1][1];
    let r = a[0][0] * a[0][1] + a[1][0] * a[1][1];
    let lmin = 0.5 * (p + q) - (0.25 * (p - q) * (p - q) + r * r).sqrt();
    let (gx, gy) = if r != 0.0 {
        (r, lmin - p)
    } else if p <= q {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    let l = gx.hypot(gy);
    [gx / l, gy / l]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::elastic::plane_strain_matrix;

    /// `D` of a material whose frame is rotated by `theta` (rad): `D = Tᵀ D' T` with `T` the
    /// Voigt strain rotation (engineering shear) into the material frame.
    fn rotate(d_loc: &Voigt33, theta: f64) -> Voigt33 {
        let (s, c) = theta.sin_cos();
        // ε' = T ε (engineering shear).
        let t = [
            [c * c, s * s, s * c],
            [s * s, c * c, -s * c],
            [-2.0 * s * c, 2.0 * s * c, c * c - s * s],
        ];
        let mut d = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                for k in 0..3 {
                    for l in 0..3 {
                        d[i][j] += t[k][i] * d_loc[k][l] * t[l][j];
                    }
                }
            }
        }
        d
    }

    #[test]
    fn isotropic_elasticity_is_elliptic_with_the_closed_form_determinant() {
        let (e, nu) = (100e6, 0.25);
        let d = plane_strain_matrix(e, nu);
        let mu = e / (2.0 * (1.0 + nu));
        let lambda = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
        let expect = (lambda + 2.0 * mu) * mu;
        for k in 0..36 {
            let (ny, nx) = (k as f64 * 5.0).to_radians().sin_cos();
            let a = acoustic_tensor(&d, nx, ny);
            let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
            assert!((det - expect).abs() < 1e-9 * expect, "{det} vs {expect}");
            // The eigenvalues are the P and S moduli: trace = λ + 3μ.
            assert!((a[0][0] + a[1][1] - (lambda + 3.0 * mu)).abs() < 1e-6 * mu);
        }
        assert!(critical_band(&d, 1.0).min_det > 0.0);
    }

    #[test]
    fn a_softened_shear_mode_is_found_at_its_orientation() {
        // In its own frame the material has a negative shear stiffness; the most negative
        // det A is a·g at the normal along x' (a > b).
        let (a, b, l, g) = (120e6, 80e6, 30e6, -2e6);
        let d_loc = [[a, l, 0.0], [l, b, 0.0], [0.0, 0.0, g]];
        for theta_deg in [0.0f64, 25.0, 60.0, 140.0] {
            let d = rotate(&d_loc, theta_deg.to_radians());
            let c = critical_band(&d, 0.25);
            assert!((c.min_det - a * g).abs() < 1e-6 * (a * g).abs(), "{c:?}");
            let off = (c.normal_deg - theta_deg).rem_euclid(180.0);
            assert!(off.min(180.0 - off) < 0.3, "normal {c:?} vs {theta_deg}");
            // The band is perpendicular to its normal.
            let incl = (90.0 - theta_deg.rem_euclid(180.0)).abs();
            let incl = if incl > 90.0 { 180.0 - incl } else { incl };
            assert!((c.inclination_deg - incl).abs() < 0.3, "{c:?}");
        }
        // Its band mode: a jump along the band (a pure shear of the material frame), which
        // the linearized response opposes with the negative shear stiffness: A g = g · g_shear.
        let m = band_mode(&rotate(&d_loc, 0.4), 0.25);
        let along = [-m.normal[1], m.normal[0]];
        let dot = m.jump[0] * along[0] + m.jump[1] * along[1];
        assert!((dot.abs() - 1.0).abs() < 1e-4, "{m:?}");
        let work = m.jump[0] * m.traction[0] + m.jump[1] * m.traction[1];
        assert!((work - g).abs() < 1e-3 * g.abs(), "{work} vs {g}");
        // B g is the strain of the jump: sym(g ⊗ n) with engineering shear.
        let (n, j) = (m.normal, m.jump);
        assert!((m.strain[2] - (j[0] * n[1] + j[1] * n[0])).abs() < 1e-15);
        // The same material with a positive shear stiffness is elliptic.
        let stiff = [[a, l, 0.0], [l, b, 0.0], [0.0, 0.0, -g]];
        assert!(critical_band(&rotate(&stiff, 0.4), 0.25).min_det > 0.0);
    }
}
