//! Disc integration: gather, damp, advance velocities and positions, and the packed copy.

use super::{Assembly, DISC_CHUNK};
use crate::dem::contact::{masked, padded_len, DiscSum, HotDisc};
use crate::math::Mat2;
use rayon::prelude::*;

impl Assembly {
    /// Gather forces, damp, advance velocities and positions. Returns `max |v'|²`.
    pub(super) fn integrate(&mut self, m: &Mat2, spin: f64) -> f64 {
        let dt = self.dt;
        let alpha = self.contact.damping;
        let n = self.particles.len();
        self.scratch.hot.resize(padded_len(n), HotDisc::default());
        self.scratch.wr.resize(padded_len(n), 0.0);
        let sums = &self.scratch.disc_sums;
        let p = &mut self.particles;
        let k = StepCoeffs {
            m: [m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]],
            spin,
            alpha,
            dt,
        };
        let kernel = |c: DiscChunk<'_>| advance_discs(&k, c);
        let parallel = self.threads > 1 && self.pairs.len() >= self.parallel_min_pairs;
        let fold = |a: f64, b: f64| {
            if a.is_nan() || b.is_nan() {
                f64::NAN
            } else {
                a.max(b)
            }
        };
        if parallel {
            p.x.par_chunks_mut(DISC_CHUNK)
                .zip(p.y.par_chunks_mut(DISC_CHUNK))
                .zip(p.vx.par_chunks_mut(DISC_CHUNK))
                .zip(p.vy.par_chunks_mut(DISC_CHUNK))
                .zip(p.omega.par_chunks_mut(DISC_CHUNK))
                .zip(p.r.par_chunks(DISC_CHUNK))
                .zip(p.inv_m.par_chunks(DISC_CHUNK))
                .zip(p.inv_i.par_chunks(DISC_CHUNK))
                .zip(sums.par_chunks(DISC_CHUNK))
                .zip(self.scratch.hot.par_chunks_mut(DISC_CHUNK))
                .zip(self.scratch.wr.par_chunks_mut(DISC_CHUNK))
                .map(
                    |((((((((((x, y), vx), vy), om), r), inv_m), inv_i), sums), hot), wr)| {
                        kernel(DiscChunk {
                            x,
                            y,
                            vx,
                            vy,
                            om,
                            r,
                            inv_m,
                            inv_i,
                            sums,
                            hot,
                            wr,
                        })
                    },
                )
                .reduce(|| 0.0, fold)
        } else {
            kernel(DiscChunk {
                x: &mut p.x,
                y: &mut p.y,
                vx: &mut p.vx,
                vy: &mut p.vy,
                om: &mut p.omega,
                r: &p.r,
                inv_m: &p.inv_m,
                inv_i: &p.inv_i,
                sums,
                hot: &mut self.scratch.hot,
                wr: &mut self.scratch.wr,
            })
        }
    }
}

/// The arrays of one chunk of discs, for the integration kernel.
pub(super) struct DiscChunk<'a> {
    pub(super) x: &'a mut [f64],
    pub(super) y: &'a mut [f64],
    pub(super) vx: &'a mut [f64],
    pub(super) vy: &'a mut [f64],
    pub(super) om: &'a mut [f64],
    pub(super) r: &'a [f64],
    pub(super) inv_m: &'a [f64],
    pub(super) inv_i: &'a [f64],
    pub(super) sums: &'a [DiscSum],
    pub(super) hot: &'a mut [HotDisc],
    pub(super) wr: &'a mut [f64],
}

/// Coefficients of one step of the disc update: affine map `M` (row-major), spin of the cell
/// (rad/s), Cundall damping ratio and time step (s).
pub(super) struct StepCoeffs {
    pub(super) m: [f64; 4],
    pub(super) spin: f64,
    pub(super) alpha: f64,
    pub(super) dt: f64,
}

/// Damp, advance velocities and positions of one chunk of discs and write the packed copy.
/// Returns `max |v'|²` of the chunk (NaN if some motion is not finite). Compiled for several
/// instruction sets and picked at run time; every version runs the same IEEE operations.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx512cd+avx2+bmi1+bmi2+lzcnt+popcnt",
    "x86_64+avx2"
))]
pub(super) fn advance_discs<'a>(k: &StepCoeffs, c: DiscChunk<'a>) -> f64 {
    let [m00, m01, m10, m11] = k.m;
    let (spin, alpha, dt) = (k.spin, k.alpha, k.dt);
    let n = c.x.len();
    let (x, y, vx, vy, om) = (
        c.x,
        &mut c.y[..n],
        &mut c.vx[..n],
        &mut c.vy[..n],
        &mut c.om[..n],
    );
    let (r, inv_m, inv_i, sums, hot, wr) = (
        &c.r[..n],
        &c.inv_m[..n],
        &c.inv_i[..n],
        &c.sums[..n],
        &mut c.hot[..n],
        &mut c.wr[..n],
    );
    // Running maxima of `|v'|²` and `|ω|` as bit patterns: for non-negative floats
    // (NaN included, above infinity) the integer order is the float order, and an
    // integer maximum lets the loop vectorize. Exact whatever the order. Signed, because
    // the sign bit is clear and AVX2 has a signed 64-bit compare but no unsigned one.
    let mut v2_bits = 0i64;
    let mut om_bits = 0i64;
    for l in 0..n {
        let [mut fx, mut fy, mut tq, _] = sums[l].0;
        tq *= r[l];
        let wf = om[l] - spin;
        fx -= alpha * fx.abs() * sign(vx[l]);
        fy -= alpha * fy.abs() * sign(vy[l]);
        tq -= alpha * tq.abs() * sign(wf);
        let vxn = vx[l] + fx * inv_m[l] * dt;
        let vyn = vy[l] + fy * inv_m[l] * dt;
        let omn = om[l] + tq * inv_i[l] * dt;
        let (x0, y0) = (x[l], y[l]);
        let xn = m00 * x0 + m01 * y0 + vxn * dt;
        let yn = m10 * x0 + m11 * y0 + vyn * dt;
        x[l] = xn;
        y[l] = yn;
        vx[l] = vxn;
        vy[l] = vyn;
        om[l] = omn;
        hot[l] = HotDisc([xn, yn, vxn, vyn]);
        wr[l] = omn * r[l];
        let v2 = vxn * vxn + vyn * vyn;
        v2_bits = v2_bits.max(v2.abs().to_bits() as i64);
        om_bits = om_bits.max(omn.abs().to_bits() as i64);
    }
    let inf = f64::INFINITY.to_bits() as i64;
    if v2_bits < inf && om_bits < inf {
        f64::from_bits(v2_bits as u64)
    } else {
        f64::NAN
    }
}

/// Sign of `v` (`+0` for `±0` and NaN), branch-free: `1.0` masked by `v > 0` minus `1.0`
/// masked by `v < 0`, so each lane is two compares, two ANDs and a subtraction (converting the
/// compare results to floats, as `(v > 0) as i32 as f64` does, costs shuffles and conversions in
/// the AVX2 build of the disc update). The same values as that form, bit for bit.
#[inline(always)]
pub(super) fn sign(v: f64) -> f64 {
    masked(1.0, v > 0.0) - masked(1.0, v < 0.0)
}
