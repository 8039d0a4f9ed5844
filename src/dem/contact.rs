//! Contact geometry and the linear–Coulomb contact law over the Verlet list (paper Eqs. 3–4).
//!
//! Geometry: branch `d = x_j + H·S − x_i` (m), normal `n = d/|d|` (from `i` to `j`),
//! tangent `t = ẑ × n`, overlap `δ = r_i + r_j − |d|`.
//! Law: `fn = kn·δ` (no tension), tangential history `ft += kt·Δu_t` with the relative
//! tangential displacement of the contact points over the step, capped at `|ft| ≤ fn·tan φ`.
//! Force on `i` is `−fn·n + ft·t`, on `j` the opposite; the torque on both is `r·ft`.
//!
//! The kernel is generic over what it accumulates (`WITH_STRESS`), so an output that is not
//! asked for costs nothing; a further law (rolling resistance, viscous damping) is another
//! kernel chosen once per step, with its own history arrays, not a per-contact branch.

use super::cell::PeriodicCell;
use super::neighbours::Pair;
use super::particles::Particles;
use crate::math::Mat2;

/// Per-pair result of the last force evaluation: force on `i` (N), tangential force `ft`
/// (N, along `t`) and normal force `fn ≥ 0` (N; 0 when the pair does not touch).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairForce {
    pub fx: f64,
    pub fy: f64,
    pub ft: f64,
    pub fn_: f64,
}

/// Inputs of one force evaluation that are the same for every pair.
pub struct Kinematics<'a> {
    pub p: &'a Particles,
    pub cell: &'a PeriodicCell,
    /// Affine velocity gradient of the last step, `(M − I)/dt` (1/s).
    pub lvel: &'a Mat2,
    /// Time over which the tangential history advances (s); 0 re-evaluates without history.
    pub dt: f64,
    /// `νc = kt/kn`.
    pub nu_c: f64,
    /// `tan φ`.
    pub mu: f64,
}

/// Evaluate forces of the pairs `pairs` (a chunk of the Verlet list), updating their
/// tangential history `hist` and writing `out`. Returns `Σ f_i ⊗ d` (N·m; xx, xy, yx, yy)
/// when `WITH_STRESS`, else zeros.
#[inline]
pub fn evaluate_chunk<const WITH_STRESS: bool>(
    k: &Kinematics<'_>,
    pairs: &[Pair],
    hist: &mut [f64],
    out: &mut [PairForce],
) -> [f64; 4] {
    let p = k.p;
    let h = &k.cell.h;
    let (h00, h01, h10, h11) = (h[(0, 0)], h[(0, 1)], h[(1, 0)], h[(1, 1)]);
    let (l00, l01, l10, l11) = (
        k.lvel[(0, 0)],
        k.lvel[(0, 1)],
        k.lvel[(1, 0)],
        k.lvel[(1, 1)],
    );
    let mut acc = [0.0f64; 4];
    for ((q, ft_hist), o) in pairs.iter().zip(hist.iter_mut()).zip(out.iter_mut()) {
        let i = q.i as usize;
        let j = q.j as usize;
        let (sx, sy) = (q.sx as f64, q.sy as f64);
        let dx = p.x[j] + h00 * sx + h01 * sy - p.x[i];
        let dy = p.y[j] + h10 * sx + h11 * sy - p.y[i];
        let d2 = dx * dx + dy * dy;
        if d2 >= q.rsum * q.rsum {
            *ft_hist = 0.0;
            *o = PairForce::default();
            continue;
        }
        let d = d2.sqrt();
        let inv_d = 1.0 / d;
        let nx = dx * inv_d;
        let ny = dy * inv_d;
        let fnrm = q.kn * (q.rsum - d);
        // Relative velocity of the contact points (j minus i), tangential component.
        let rvx = p.vx[j] - p.vx[i] + l00 * dx + l01 * dy;
        let rvy = p.vy[j] - p.vy[i] + l10 * dx + l11 * dy;
        let vt = -rvx * ny + rvy * nx - (p.omega[i] * p.r[i] + p.omega[j] * p.r[j]);
        let mut ft = *ft_hist + k.nu_c * q.kn * vt * k.dt;
        let cap = k.mu * fnrm;
        if ft.abs() > cap {
            ft = cap.copysign(ft);
        }
        *ft_hist = ft;
        let fx = -fnrm * nx - ft * ny;
        let fy = -fnrm * ny + ft * nx;
        *o = PairForce {
            fx,
            fy,
            ft,
            fn_: fnrm,
        };
        if WITH_STRESS {
            acc[0] += fx * dx;
            acc[1] += fx * dy;
            acc[2] += fy * dx;
            acc[3] += fy * dy;
        }
    }
    acc
}
