//! One RVE: discs, periodic cell, Verlet list with contact history, and the DEM step.
//!
//! State invariant: the pair forces stored in the assembly always belong to the current
//! positions, so stress and fabric can be read at any time. One step (leapfrog):
//! 1. gather each disc's contact forces, apply Cundall damping to the fluctuating motion,
//!    advance `v'` and `ω` by `dt`;
//! 2. map positions affinely with `M = H_new H_old⁻¹` and add the fluctuation `v'·dt`;
//! 3. set the cell to `H_new`; rebuild the Verlet list if motion could have brought a pair
//!    outside it into contact;
//! 4. evaluate contact forces at the new positions, advancing the tangential history with the
//!    relative motion over the step.
//!
//! The same fixed chunks are used on any number of threads, so results are bitwise identical
//! whatever the thread count.

use super::cell::PeriodicCell;
use super::contact::{evaluate_chunk, Kinematics, PairForce};
use super::neighbours::{build_pairs, wrap_into_cell, Pair};
use super::params::{ContactParams, IntegrationParams};
use super::particles::Particles;
use crate::error::{GmError, GmResult};
use crate::math::{Mat2, Voigt};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Pairs per work chunk (fixed: the summation order never depends on the thread count).
const PAIR_CHUNK: usize = 2048;
/// Discs per work chunk.
const DISC_CHUNK: usize = 1024;
/// Below this many pairs the step runs on the calling thread even when threads > 1.
pub const PARALLEL_MIN_PAIRS: usize = 4 * PAIR_CHUNK;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Assembly {
    pub particles: Particles,
    pub cell: PeriodicCell,
    pub contact: ContactParams,
    pub integration: IntegrationParams,
    /// Rod thickness `t` (m): mass `ρπr²t`, stress divided by `A·t`.
    pub thickness: f64,
    /// Solid density (kg/m³).
    pub density: f64,
    /// Time step (s).
    pub dt: f64,
    /// Verlet skin (m).
    pub skin: f64,
    pairs: Vec<Pair>,
    hist: Vec<f64>,
    forces: Vec<PairForce>,
    /// For disc `k`, `adj[adj_start[k]..adj_start[k+1]]` lists its pairs; the top bit marks
    /// the pairs where it is the second disc `j`.
    adj_start: Vec<u32>,
    adj: Vec<u32>,
    h_build_inv: Mat2,
    disp_bound: f64,
    /// Affine velocity gradient of the last step (1/s).
    lvel: Mat2,
    /// DEM steps taken over the assembly's life.
    pub steps: u64,
    /// Verlet-list rebuilds over the assembly's life.
    pub rebuilds: u64,
    /// Run the step on the current rayon pool when `> 1` (results do not depend on it).
    #[serde(skip, default = "one")]
    pub threads: usize,
    /// Smallest Verlet list for which the step runs in parallel (results do not depend on it).
    #[serde(skip, default = "parallel_min_pairs")]
    pub parallel_min_pairs: usize,
}

fn one() -> usize {
    1
}

fn parallel_min_pairs() -> usize {
    PARALLEL_MIN_PAIRS
}

const J_ROLE: u32 = 1 << 31;

/// A contact (touching pair) as seen by homogenization and output.
#[derive(Clone, Copy, Debug)]
pub struct ContactView {
    pub i: usize,
    pub j: usize,
    /// Branch vector from `i` to the image of `j` (m).
    pub d: [f64; 2],
    /// Unit normal from `i` to `j`.
    pub n: [f64; 2],
    /// Normal force (N, ≥ 0) and tangential force along `t = ẑ×n` (N).
    pub fn_: f64,
    pub ft: f64,
    /// Force on `i` (N).
    pub f: [f64; 2],
    /// Normal stiffness (N/m); tangential is `νc·kn`.
    pub kn: f64,
    /// At the Coulomb limit.
    pub sliding: bool,
}

impl Assembly {
    /// Assemble an RVE from discs in a cell. Validates parameters, computes the time step,
    /// wraps discs into the cell, builds the Verlet list and evaluates the initial forces.
    pub fn new(
        particles: Particles,
        cell: PeriodicCell,
        contact: ContactParams,
        integration: IntegrationParams,
        thickness: f64,
        density: f64,
    ) -> GmResult<Self> {
        contact.validate()?;
        integration.validate()?;
        if particles.is_empty() {
            return Err(GmError::scene("an RVE needs at least one disc"));
        }
        if !(thickness > 0.0 && density > 0.0) {
            return Err(GmError::scene("thickness and density must be > 0"));
        }
        if particles.r.iter().any(|r| !(*r > 0.0 && r.is_finite())) {
            return Err(GmError::scene("every radius must be > 0 and finite"));
        }
        let skin = integration.skin_factor * particles.mean_radius();
        let mut a = Assembly {
            particles,
            cell,
            contact,
            integration,
            thickness,
            density,
            dt: 0.0,
            skin,
            pairs: Vec::new(),
            hist: Vec::new(),
            forces: Vec::new(),
            adj_start: Vec::new(),
            adj: Vec::new(),
            h_build_inv: Mat2::identity(),
            disp_bound: 0.0,
            lvel: Mat2::zeros(),
            steps: 0,
            rebuilds: 0,
            threads: 1,
            parallel_min_pairs: PARALLEL_MIN_PAIRS,
        };
        a.particles.set_mass(density, thickness);
        a.dt = a.critical_dt() * a.integration.dt_factor;
        a.rebuild()?;
        a.evaluate_forces(0.0);
        Ok(a)
    }

    /// `min_i sqrt(m_i / (2 Ec r_i))` (s): the period scale of the stiffest contact a disc can
    /// have (`kn ≤ 2 Ec r_i`). Multiply by `dt_factor` for the step.
    pub fn critical_dt(&self) -> f64 {
        let p = &self.particles;
        (0..p.len())
            .map(|k| (1.0 / (p.inv_m[k] * 2.0 * self.contact.ec * p.r[k])).sqrt())
            .fold(f64::INFINITY, f64::min)
    }

    /// Change the contact parameters (e.g. the friction used during compaction); recomputes
    /// `kn` of every pair and the time step.
    pub fn set_contact(&mut self, contact: ContactParams) -> GmResult<()> {
        contact.validate()?;
        let scale = contact.ec / self.contact.ec;
        self.contact = contact;
        for q in &mut self.pairs {
            q.kn *= scale;
        }
        self.dt = self.critical_dt() * self.integration.dt_factor;
        let mu = self.contact.mu();
        for (h, f) in self.hist.iter_mut().zip(&self.forces) {
            let cap = mu * f.fn_;
            if h.abs() > cap {
                *h = cap.copysign(*h);
            }
        }
        self.evaluate_forces(0.0);
        Ok(())
    }

    /// Number of Verlet pairs.
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// Number of touching pairs.
    pub fn contact_count(&self) -> usize {
        self.forces.iter().filter(|f| f.fn_ > 0.0).count()
    }

    /// Zero every fluctuating velocity.
    pub fn stop_motion(&mut self) {
        let p = &mut self.particles;
        p.vx.iter_mut().for_each(|v| *v = 0.0);
        p.vy.iter_mut().for_each(|v| *v = 0.0);
        p.omega.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Rebuild the Verlet list now: wrap discs into the cell, carry the tangential history
    /// over to the new list, rebuild the adjacency. Forces must be re-evaluated after it.
    pub fn rebuild(&mut self) -> GmResult<()> {
        let jumps = wrap_into_cell(&mut self.particles, &self.cell);
        let mut old: HashMap<(u32, u32, i32, i32), f64> = HashMap::new();
        for (q, &h) in self.pairs.iter().zip(&self.hist) {
            if h != 0.0 {
                let wi = jumps[q.i as usize];
                let wj = jumps[q.j as usize];
                old.insert((q.i, q.j, q.sx + wj[0] - wi[0], q.sy + wj[1] - wi[1]), h);
            }
        }
        let pairs = build_pairs(&self.particles, &self.cell, self.skin, self.contact.ec)?;
        self.hist = pairs
            .iter()
            .map(|q| old.get(&(q.i, q.j, q.sx, q.sy)).copied().unwrap_or(0.0))
            .collect();
        self.forces = vec![PairForce::default(); pairs.len()];
        let n = self.particles.len();
        let mut start = vec![0u32; n + 1];
        for q in &pairs {
            start[q.i as usize + 1] += 1;
            start[q.j as usize + 1] += 1;
        }
        for k in 0..n {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut adj = vec![0u32; 2 * pairs.len()];
        for (idx, q) in pairs.iter().enumerate() {
            let i = q.i as usize;
            adj[fill[i] as usize] = idx as u32;
            fill[i] += 1;
            let j = q.j as usize;
            adj[fill[j] as usize] = idx as u32 | J_ROLE;
            fill[j] += 1;
        }
        // Pairs were visited in index order, so each disc's list is sorted: deterministic.
        self.pairs = pairs;
        self.adj_start = start;
        self.adj = adj;
        self.h_build_inv = self.cell.inverse();
        self.disp_bound = 0.0;
        self.rebuilds += 1;
        Ok(())
    }

    fn needs_rebuild(&self) -> bool {
        let m = self.cell.h * self.h_build_inv - Mat2::identity();
        let reach = 2.0 * self.particles.max_radius() + self.skin;
        2.0 * self.disp_bound + m.norm() * reach >= self.skin
    }

    /// Re-evaluate contact forces at the current positions, advancing tangential history by
    /// the relative motion over `dt_hist` seconds (0: no history change).
    pub fn evaluate_forces(&mut self, dt_hist: f64) -> [f64; 4] {
        self.evaluate::<true>(dt_hist)
    }

    fn evaluate<const WITH_STRESS: bool>(&mut self, dt_hist: f64) -> [f64; 4] {
        let k = Kinematics {
            p: &self.particles,
            cell: &self.cell,
            lvel: &self.lvel,
            dt: dt_hist,
            nu_c: self.contact.nu_c,
            mu: self.contact.mu(),
        };
        let parallel = self.threads > 1 && self.pairs.len() >= self.parallel_min_pairs;
        let chunks: Vec<[f64; 4]> = if parallel {
            self.pairs
                .par_chunks(PAIR_CHUNK)
                .zip(self.hist.par_chunks_mut(PAIR_CHUNK))
                .zip(self.forces.par_chunks_mut(PAIR_CHUNK))
                .map(|((q, h), o)| evaluate_chunk::<WITH_STRESS>(&k, q, h, o))
                .collect()
        } else {
            self.pairs
                .chunks(PAIR_CHUNK)
                .zip(self.hist.chunks_mut(PAIR_CHUNK))
                .zip(self.forces.chunks_mut(PAIR_CHUNK))
                .map(|((q, h), o)| evaluate_chunk::<WITH_STRESS>(&k, q, h, o))
                .collect()
        };
        let mut acc = [0.0; 4];
        for c in chunks {
            for m in 0..4 {
                acc[m] += c[m];
            }
        }
        acc
    }

    /// One DEM step that ends with the cell matrix `h_new`. Errors if the motion became
    /// non-finite or the cell got too small for its discs.
    pub fn step(&mut self, h_new: &Mat2) -> GmResult<()> {
        self.step_impl::<false>(h_new).map(|_| ())
    }

    /// As [`Self::step`], and return the Love stress after the step (Pa, tension positive,
    /// tensor `[xx, xy, yx, yy]`).
    pub fn step_with_stress(&mut self, h_new: &Mat2) -> GmResult<[f64; 4]> {
        let acc = self.step_impl::<true>(h_new)?;
        let s = 1.0 / (self.cell.area() * self.thickness);
        Ok([acc[0] * s, acc[1] * s, acc[2] * s, acc[3] * s])
    }

    fn step_impl<const WITH_STRESS: bool>(&mut self, h_new: &Mat2) -> GmResult<[f64; 4]> {
        let dt = self.dt;
        let m = h_new * self.cell.inverse();
        let spin = 0.5 * ((m[(1, 0)] - m[(0, 1)]) / dt);
        let vmax2 = self.integrate(&m, spin);
        if !vmax2.is_finite() {
            return Err(GmError::rve(format!(
                "DEM motion became non-finite after {} steps (time step too large or the RVE exploded)",
                self.steps
            )));
        }
        self.cell.h = *h_new;
        self.lvel = (m - Mat2::identity()) / dt;
        self.disp_bound += vmax2.sqrt() * dt;
        if self.needs_rebuild() {
            self.rebuild()?;
        }
        let acc = self.evaluate::<WITH_STRESS>(dt);
        self.steps += 1;
        Ok(acc)
    }

    /// Gather forces, damp, advance velocities and positions. Returns `max |v'|²`.
    fn integrate(&mut self, m: &Mat2, spin: f64) -> f64 {
        let dt = self.dt;
        let alpha = self.contact.damping;
        let forces = &self.forces;
        let adj_start = &self.adj_start;
        let adj = &self.adj;
        let p = &mut self.particles;
        let (m00, m01, m10, m11) = (m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]);
        let kernel = |base: usize,
                      x: &mut [f64],
                      y: &mut [f64],
                      vx: &mut [f64],
                      vy: &mut [f64],
                      om: &mut [f64],
                      r: &[f64],
                      inv_m: &[f64],
                      inv_i: &[f64]|
         -> f64 {
            let mut vmax2 = 0.0f64;
            for l in 0..x.len() {
                let k = base + l;
                let (mut fx, mut fy, mut tq) = (0.0, 0.0, 0.0);
                for &e in &adj[adj_start[k] as usize..adj_start[k + 1] as usize] {
                    let f = &forces[(e & !J_ROLE) as usize];
                    if e & J_ROLE == 0 {
                        fx += f.fx;
                        fy += f.fy;
                    } else {
                        fx -= f.fx;
                        fy -= f.fy;
                    }
                    tq += f.ft;
                }
                tq *= r[l];
                let wf = om[l] - spin;
                fx -= alpha * fx.abs() * sign(vx[l]);
                fy -= alpha * fy.abs() * sign(vy[l]);
                tq -= alpha * tq.abs() * sign(wf);
                vx[l] += fx * inv_m[l] * dt;
                vy[l] += fy * inv_m[l] * dt;
                om[l] += tq * inv_i[l] * dt;
                let (x0, y0) = (x[l], y[l]);
                x[l] = m00 * x0 + m01 * y0 + vx[l] * dt;
                y[l] = m10 * x0 + m11 * y0 + vy[l] * dt;
                vmax2 = vmax2.max(vx[l] * vx[l] + vy[l] * vy[l]);
                if !(vx[l].is_finite() && vy[l].is_finite() && om[l].is_finite()) {
                    vmax2 = f64::NAN;
                }
            }
            vmax2
        };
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
                .enumerate()
                .map(|(c, (((((((x, y), vx), vy), om), r), im), ii))| {
                    kernel(c * DISC_CHUNK, x, y, vx, vy, om, r, im, ii)
                })
                .reduce(|| 0.0, fold)
        } else {
            kernel(
                0,
                &mut p.x,
                &mut p.y,
                &mut p.vx,
                &mut p.vy,
                &mut p.omega,
                &p.r,
                &p.inv_m,
                &p.inv_i,
            )
        }
    }

    /// Net contact force and torque on every disc (N, N·m), in disc order.
    pub fn net_forces(&self) -> Vec<[f64; 3]> {
        let n = self.particles.len();
        let mut out = vec![[0.0; 3]; n];
        for (k, o) in out.iter_mut().enumerate() {
            for &e in &self.adj[self.adj_start[k] as usize..self.adj_start[k + 1] as usize] {
                let f = &self.forces[(e & !J_ROLE) as usize];
                let s = if e & J_ROLE == 0 { 1.0 } else { -1.0 };
                o[0] += s * f.fx;
                o[1] += s * f.fy;
                o[2] += f.ft * self.particles.r[k];
            }
        }
        out
    }

    /// Visit every touching pair in list order.
    pub fn for_each_contact(&self, mut visit: impl FnMut(&ContactView)) {
        let mu = self.contact.mu();
        let p = &self.particles;
        for (q, f) in self.pairs.iter().zip(&self.forces) {
            if f.fn_ <= 0.0 {
                continue;
            }
            let (i, j) = (q.i as usize, q.j as usize);
            let (shx, shy) = self.cell.shift(q.sx, q.sy);
            let dx = p.x[j] + shx - p.x[i];
            let dy = p.y[j] + shy - p.y[i];
            let d = (dx * dx + dy * dy).sqrt();
            visit(&ContactView {
                i,
                j,
                d: [dx, dy],
                n: [dx / d, dy / d],
                fn_: f.fn_,
                ft: f.ft,
                f: [f.fx, f.fy],
                kn: q.kn,
                sliding: f.ft.abs() >= mu * f.fn_ * (1.0 - 1e-12),
            });
        }
    }

    /// Love stress (Eq. 6), full (possibly non-symmetric) tensor `[xx, xy, yx, yy]`, Pa,
    /// tension positive: `σ_ab = (1/(A t)) Σ_c f_a d_b` with `f` the force on `i`.
    pub fn love_stress_tensor(&self) -> [f64; 4] {
        let mut acc = [0.0; 4];
        self.for_each_contact(|c| {
            acc[0] += c.f[0] * c.d[0];
            acc[1] += c.f[0] * c.d[1];
            acc[2] += c.f[1] * c.d[0];
            acc[3] += c.f[1] * c.d[1];
        });
        let s = 1.0 / (self.cell.area() * self.thickness);
        acc.map(|v| v * s)
    }

    /// Symmetric Love stress, Voigt (xx, yy, xy), Pa, tension positive.
    pub fn stress(&self) -> Voigt {
        let s = self.love_stress_tensor();
        [s[0], s[3], 0.5 * (s[1] + s[2])]
    }

    /// Elastic energy stored in the contact springs, `Σ fn²/(2kn) + ft²/(2kt)` (J).
    pub fn elastic_energy(&self) -> f64 {
        let nu = self.contact.nu_c;
        let mut e = 0.0;
        self.for_each_contact(|c| {
            e += 0.5 * c.fn_ * c.fn_ / c.kn;
            if nu > 0.0 {
                e += 0.5 * c.ft * c.ft / (nu * c.kn);
            }
        });
        e
    }
}

#[inline]
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}
