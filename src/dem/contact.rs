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

/// Pairs evaluated per block: the block's geometry is gathered into short arrays, the contact
/// law runs over them as a plain loop (the compiler turns it into vector instructions), and
/// the results are scattered in pair order.
const BLOCK: usize = 64;
/// Distance floor (m) that keeps `1/d` finite for coincident centres.
const D_MIN: f64 = 1e-300;

/// `v` where `keep`, else `+0.0` (bit mask, no branch).
#[inline(always)]
fn masked(v: f64, keep: bool) -> f64 {
    f64::from_bits(v.to_bits() & (keep as u64).wrapping_neg())
}

/// Index of the image shift `(sx, sy) ∈ {−1, 0, 1}²` in [`shift_table`].
#[inline(always)]
fn shift_index(sx: i32, sy: i32) -> usize {
    (3 * (sy + 1) + (sx + 1)) as usize
}

/// The nine image shift vectors `H·S` (m) of the cell, by [`shift_index`].
fn shift_table(cell: &PeriodicCell) -> [(f64, f64); 9] {
    std::array::from_fn(|k| cell.shift(k as i32 % 3 - 1, k as i32 / 3 - 1))
}

/// Branch vector `x_j + H·S − x_i` (m) of a pair, with `shift = H·S`. Every reader of the
/// geometry uses this expression, so the contact loop and the contact views agree bitwise.
#[inline(always)]
pub fn branch(xi: f64, yi: f64, xj: f64, yj: f64, shift: (f64, f64)) -> (f64, f64) {
    (xj + shift.0 - xi, yj + shift.1 - yi)
}

/// Gathered inputs and results of one block, structure of arrays.
struct Block {
    dx: [f64; BLOCK],
    dy: [f64; BLOCK],
    dvx: [f64; BLOCK],
    dvy: [f64; BLOCK],
    wsum: [f64; BLOCK],
    kn: [f64; BLOCK],
    rsum: [f64; BLOCK],
    ft: [f64; BLOCK],
    fnrm: [f64; BLOCK],
    fx: [f64; BLOCK],
    fy: [f64; BLOCK],
}

/// Evaluate forces of the pairs `pairs` (a chunk of the Verlet list), updating their
/// tangential history `hist` and writing `out`. Returns `Σ f_i ⊗ d` (N·m; xx, xy, yx, yy)
/// when `WITH_STRESS`, else zeros.
///
/// Pairs go in blocks of `BLOCK` from the start of the chunk; each pair gets the same IEEE
/// operations whatever its place (no fused multiply–add), so a pair's force never depends on
/// the chunking; the stress sum does, and chunks are fixed. With `SCATTER` the per-disc sums
/// `(Σfx, Σfy, Σft)` are accumulated into `disc` as well, in pair order: `+f` into disc `i`,
/// `−f` (same `ft`) into disc `j`. A gather over the sorted adjacency reproduces exactly this
/// order (see `Assembly`), so both are bitwise equal. Compiled for several instruction sets
/// and picked at run time; every version runs the same IEEE operations.
#[multiversion::multiversion(targets("x86_64+avx2"))]
pub fn evaluate_chunk<const WITH_STRESS: bool, const SCATTER: bool>(
    k: &Kinematics<'_>,
    pairs: &[Pair],
    hist: &mut [f64],
    out: &mut [PairForce],
    disc: &mut [[f64; 3]],
) -> [f64; 4] {
    let hot = k.hot;
    let shifts = shift_table(k.cell);
    let lv = k.lvel;
    let (l00, l01, l10, l11) = (lv[(0, 0)], lv[(0, 1)], lv[(1, 0)], lv[(1, 1)]);
    let (kt_dt, mu) = (k.nu_c * k.dt, k.mu);
    let mut acc = [[0.0f64; 4]; 4];
    let mut b = Block {
        dx: [0.0; BLOCK],
        dy: [0.0; BLOCK],
        dvx: [0.0; BLOCK],
        dvy: [0.0; BLOCK],
        wsum: [0.0; BLOCK],
        kn: [0.0; BLOCK],
        rsum: [0.0; BLOCK],
        ft: [0.0; BLOCK],
        fnrm: [0.0; BLOCK],
        fx: [0.0; BLOCK],
        fy: [0.0; BLOCK],
    };
    let n = pairs.len().min(hist.len()).min(out.len());
    let mut base = 0;
    while base < n {
        let len = (n - base).min(BLOCK);
        let (q, h, o) = (
            &pairs[base..base + len],
            &mut hist[base..base + len],
            &mut out[base..base + len],
        );
        // 1. Gather the relative geometry and motion (j minus i).
        for (l, p) in q.iter().enumerate() {
            let (a, c) = (&hot[p.i as usize], &hot[p.j as usize]);
            let (dx, dy) = branch(a.x, a.y, c.x, c.y, shifts[shift_index(p.sx, p.sy)]);
            b.dx[l] = dx;
            b.dy[l] = dy;
            b.dvx[l] = c.vx - a.vx;
            b.dvy[l] = c.vy - a.vy;
            b.wsum[l] = a.wr + c.wr;
            b.kn[l] = p.kn;
            b.rsum[l] = p.rsum;
        }
        b.ft[..len].copy_from_slice(h);
        // 2. The contact law, lane by lane.
        for l in 0..BLOCK {
            let (dx, dy, kn, rsum) = (b.dx[l], b.dy[l], b.kn[l], b.rsum[l]);
            let d2 = dx * dx + dy * dy;
            // Branch-free: pairs that do not touch get zero force and history.
            let touch = d2 < rsum * rsum;
            let s = d2.sqrt();
            let d = if s > D_MIN { s } else { D_MIN };
            let inv_d = 1.0 / d;
            let nx = dx * inv_d;
            let ny = dy * inv_d;
            let fnrm = masked(kn * (rsum - d), touch);
            // Relative velocity of the contact points, tangential component.
            let rvx = b.dvx[l] + l00 * dx + l01 * dy;
            let rvy = b.dvy[l] + l10 * dx + l11 * dy;
            let vt = -rvx * ny + rvy * nx - b.wsum[l];
            let trial = b.ft[l] + kt_dt * kn * vt;
            let cap = mu * fnrm;
            let c = if trial < -cap { -cap } else { trial };
            let c = if c > cap { cap } else { c };
            let ft = masked(c, touch);
            b.ft[l] = ft;
            b.fnrm[l] = fnrm;
            b.fx[l] = -fnrm * nx - ft * ny;
            b.fy[l] = -fnrm * ny + ft * nx;
        }
        // 3. Store and scatter in pair order.
        h.copy_from_slice(&b.ft[..len]);
        for (l, f) in o.iter_mut().enumerate() {
            *f = PairForce {
                fx: b.fx[l],
                fy: b.fy[l],
                ft: b.ft[l],
                fn_: b.fnrm[l],
            };
        }
        if SCATTER {
            for (l, p) in q.iter().enumerate() {
                let (fx, fy, ft) = (b.fx[l], b.fy[l], b.ft[l]);
                let a = &mut disc[p.i as usize];
                *a = [a[0] + fx, a[1] + fy, a[2] + ft];
                let c = &mut disc[p.j as usize];
                *c = [c[0] - fx, c[1] - fy, c[2] + ft];
            }
        }
        if WITH_STRESS {
            for l in 0..BLOCK {
                // Lanes past the end of a short block hold stale values: masked out.
                let keep = l < len;
                let (fx, fy) = (masked(b.fx[l], keep), masked(b.fy[l], keep));
                let (dx, dy) = (masked(b.dx[l], keep), masked(b.dy[l], keep));
                let m = l % 4;
                acc[0][m] += fx * dx;
                acc[1][m] += fx * dy;
                acc[2][m] += fy * dx;
                acc[3][m] += fy * dy;
            }
        }
        base += len;
    }
    acc.map(|a| ((a[0] + a[1]) + a[2]) + a[3])
}
