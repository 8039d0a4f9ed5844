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

/// What the contact loop reads of one disc, packed in one cache line: the loop reads discs
/// by random index, so one line per disc beats six scattered arrays. Rebuilt from the
/// structure-of-arrays storage before each force evaluation.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct HotDisc {
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    /// `ω·r` (m/s).
    pub wr: f64,
}

/// Fill `hot` from the disc arrays.
pub fn pack_hot(p: &Particles, hot: &mut Vec<HotDisc>) {
    hot.clear();
    hot.extend((0..p.len()).map(|k| HotDisc {
        x: p.x[k],
        y: p.y[k],
        vx: p.vx[k],
        vy: p.vy[k],
        wr: p.omega[k] * p.r[k],
    }));
}

/// Inputs of one force evaluation that are the same for every pair.
pub struct Kinematics<'a> {
    pub hot: &'a [HotDisc],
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
///
/// With `SCATTER` the per-disc sums `(Σfx, Σfy, Σft)` are accumulated into `disc` as well:
/// for the second disc `j` directly, for the first disc `i` in registers over its run of
/// pairs (the chunk must not split a run), added once when the run ends. A gather over the
/// sorted adjacency reproduces exactly this order (see `Assembly`), so both are bitwise equal.
#[inline]
pub fn evaluate_chunk<const WITH_STRESS: bool, const SCATTER: bool>(
    k: &Kinematics<'_>,
    pairs: &[Pair],
    hist: &mut [f64],
    out: &mut [PairForce],
    disc: &mut [[f64; 3]],
) -> [f64; 4] {
    let hot = k.hot;
    let h = &k.cell.h;
    let (h00, h01, h10, h11) = (h[(0, 0)], h[(0, 1)], h[(1, 0)], h[(1, 1)]);
    let (l00, l01, l10, l11) = (
        k.lvel[(0, 0)],
        k.lvel[(0, 1)],
        k.lvel[(1, 0)],
        k.lvel[(1, 1)],
    );
    let mut acc = [0.0f64; 4];
    let mut run_i = usize::MAX;
    let mut run = [0.0f64; 3];
    for ((q, ft_hist), o) in pairs.iter().zip(hist.iter_mut()).zip(out.iter_mut()) {
        let i = q.i as usize;
        let j = q.j as usize;
        let (sx, sy) = (q.sx as f64, q.sy as f64);
        let (a, b) = (&hot[i], &hot[j]);
        let dx = b.x + h00 * sx + h01 * sy - a.x;
        let dy = b.y + h10 * sx + h11 * sy - a.y;
        let d2 = dx * dx + dy * dy;
        // Branch-free: pairs of the Verlet list that do not touch get zero force and history
        // (most pairs touch, and a mispredicted branch costs more than the arithmetic).
        let touch = d2 < q.rsum * q.rsum;
        let d = d2.sqrt().max(1e-300);
        let inv_d = 1.0 / d;
        let nx = dx * inv_d;
        let ny = dy * inv_d;
        let fnrm = if touch { q.kn * (q.rsum - d) } else { 0.0 };
        // Relative velocity of the contact points (j minus i), tangential component.
        let rvx = b.vx - a.vx + l00 * dx + l01 * dy;
        let rvy = b.vy - a.vy + l10 * dx + l11 * dy;
        let vt = -rvx * ny + rvy * nx - (a.wr + b.wr);
        let trial = *ft_hist + k.nu_c * q.kn * vt * k.dt;
        let cap = k.mu * fnrm;
        let ft = if touch { trial.clamp(-cap, cap) } else { 0.0 };
        *ft_hist = ft;
        let fx = -fnrm * nx - ft * ny;
        let fy = -fnrm * ny + ft * nx;
        *o = PairForce {
            fx,
            fy,
            ft,
            fn_: fnrm,
        };
        if SCATTER {
            if i != run_i {
                if run_i != usize::MAX {
                    let a = &mut disc[run_i];
                    *a = [a[0] + run[0], a[1] + run[1], a[2] + run[2]];
                }
                run_i = i;
                run = [0.0; 3];
            }
            run[0] += fx;
            run[1] += fy;
            run[2] += ft;
            let b = &mut disc[j];
            b[0] += -fx;
            b[1] += -fy;
            b[2] += ft;
        }
        if WITH_STRESS {
            acc[0] += fx * dx;
            acc[1] += fx * dy;
            acc[2] += fy * dx;
            acc[3] += fy * dy;
        }
    }
    if SCATTER && run_i != usize::MAX {
        let a = &mut disc[run_i];
        *a = [a[0] + run[0], a[1] + run[1], a[2] + run[2]];
    }
    acc
}
