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
use super::contact::{
    evaluate_chunk, pack_hot, padded_len, pair_state, HotDisc, Kinematics, PairForce,
};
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

/// Serialized as [`AssemblyWire`] (the pair forces are written out for readers of the file and
/// derived again from the geometry on loading).
#[derive(Clone, Debug)]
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
    /// Tangential force of every pair (N): its history, and with the geometry everything the
    /// other readers of the pair forces need (see [`Self::pair_force`]).
    hist: Vec<f64>,
    /// Scratch of the parallel path: every pair's forces for the per-disc gather.
    par_forces: Vec<PairForce>,
    /// For disc `k`, `adj[adj_start[k]..adj_start[k+1]]` lists its pairs; the top bit marks
    /// the pairs where it is the second disc `j`.
    adj_start: Vec<u32>,
    adj: Vec<u32>,
    /// End index of each work chunk of the Verlet list; chunks hold about `PAIR_CHUNK` pairs
    /// and never split the pairs of one first disc `i`.
    chunk_ends: Vec<usize>,
    /// Per-disc sums of the current pair forces `(Σfx, Σfy, Σft, Σfn)` (N), in adjacency
    /// order, [`padded_len`] long. Not saved (a gather over the pair forces rebuilds it bitwise).
    disc_sums: Vec<[f64; 4]>,
    /// Scratch: packed copy of the disc kinematics for the contact loop.
    hot: Vec<HotDisc>,
    /// Scratch: `ω·r` of every disc (m/s), for the contact loop.
    wr: Vec<f64>,
    h_build_inv: Mat2,
    /// Largest centre distance a pair can have and still need the list: `2 r_max + skin` (m).
    reach: f64,
    disp_bound: f64,
    /// Affine velocity gradient of the last step (1/s).
    lvel: Mat2,
    /// DEM steps taken over the assembly's life.
    pub steps: u64,
    /// Verlet-list rebuilds over the assembly's life.
    pub rebuilds: u64,
    /// Run the step on the current rayon pool when `> 1` (results do not depend on it; not
    /// saved, 1 after loading).
    pub threads: usize,
    /// Smallest Verlet list for which the step runs in parallel (results do not depend on it;
    /// not saved).
    pub parallel_min_pairs: usize,
}

/// The saved form of an [`Assembly`] (field names and order are the file format).
#[derive(Serialize, Deserialize)]
struct AssemblyWire<P, C, Q, H, F, U, E, M> {
    particles: P,
    cell: C,
    contact: ContactParams,
    integration: IntegrationParams,
    thickness: f64,
    density: f64,
    dt: f64,
    skin: f64,
    pairs: Q,
    hist: H,
    /// Forces of every pair at the saved positions; read but not used on loading (derived
    /// again from the geometry and the tangential forces).
    forces: F,
    adj_start: U,
    adj: U,
    chunk_ends: E,
    h_build_inv: M,
    reach: f64,
    disp_bound: f64,
    lvel: M,
    steps: u64,
    rebuilds: u64,
}

impl Serialize for Assembly {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let forces: Vec<PairForce> = (0..self.pairs.len()).map(|p| self.pair_force(p)).collect();
        AssemblyWire {
            particles: &self.particles,
            cell: &self.cell,
            contact: self.contact.clone(),
            integration: self.integration.clone(),
            thickness: self.thickness,
            density: self.density,
            dt: self.dt,
            skin: self.skin,
            pairs: &self.pairs,
            hist: &self.hist,
            forces,
            adj_start: &self.adj_start,
            adj: &self.adj,
            chunk_ends: &self.chunk_ends,
            h_build_inv: &self.h_build_inv,
            reach: self.reach,
            disp_bound: self.disp_bound,
            lvel: &self.lvel,
            steps: self.steps,
            rebuilds: self.rebuilds,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Assembly {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        type Owned = AssemblyWire<
            Particles,
            PeriodicCell,
            Vec<Pair>,
            Vec<f64>,
            Vec<PairForce>,
            Vec<u32>,
            Vec<usize>,
            Mat2,
        >;
        let w = Owned::deserialize(d)?;
        Ok(Assembly {
            particles: w.particles,
            cell: w.cell,
            contact: w.contact,
            integration: w.integration,
            thickness: w.thickness,
            density: w.density,
            dt: w.dt,
            skin: w.skin,
            pairs: w.pairs,
            hist: w.hist,
            par_forces: Vec::new(),
            adj_start: w.adj_start,
            adj: w.adj,
            chunk_ends: w.chunk_ends,
            disc_sums: Vec::new(),
            hot: Vec::new(),
            wr: Vec::new(),
            h_build_inv: w.h_build_inv,
            reach: w.reach,
            disp_bound: w.disp_bound,
            lvel: w.lvel,
            steps: w.steps,
            rebuilds: w.rebuilds,
            threads: 1,
            parallel_min_pairs: PARALLEL_MIN_PAIRS,
        })
    }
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
            par_forces: Vec::new(),
            adj_start: Vec::new(),
            adj: Vec::new(),
            chunk_ends: Vec::new(),
            disc_sums: Vec::new(),
            hot: Vec::new(),
            wr: Vec::new(),
            h_build_inv: Mat2::identity(),
            reach: 0.0,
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
        // Normal forces of the last evaluation, before `kn` changes.
        let fns: Vec<f64> = (0..self.pairs.len())
            .map(|p| self.pair_force(p).fn_)
            .collect();
        let scale = contact.ec / self.contact.ec;
        self.contact = contact;
        for q in &mut self.pairs {
            q.kn *= scale;
        }
        self.dt = self.critical_dt() * self.integration.dt_factor;
        let mu = self.contact.mu();
        for (h, f) in self.hist.iter_mut().zip(fns) {
            let cap = mu * f;
            if h.abs() > cap {
                *h = cap.copysign(*h);
            }
        }
        self.evaluate_forces(0.0);
        Ok(())
    }

    /// Heap memory held by the assembly (bytes): disc arrays, Verlet list, history, the pair
    /// forces of the parallel path (empty on one thread), adjacency. The per-step scratch
    /// (packed disc copy, disc sums) is not counted.
    pub fn heap_bytes(&self) -> usize {
        let p = &self.particles;
        let f64s = p.x.capacity()
            + p.y.capacity()
            + p.vx.capacity()
            + p.vy.capacity()
            + p.omega.capacity()
            + p.r.capacity()
            + p.inv_m.capacity()
            + p.inv_i.capacity()
            + self.hist.capacity();
        8 * f64s
            + self.pairs.capacity() * std::mem::size_of::<Pair>()
            + self.par_forces.capacity() * std::mem::size_of::<PairForce>()
            + 4 * (self.adj.capacity() + self.adj_start.capacity())
    }

    /// Number of Verlet pairs.
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// Number of touching pairs.
    pub fn contact_count(&self) -> usize {
        (0..self.pairs.len())
            .filter(|&p| self.pair_force(p).fn_ > 0.0)
            .count()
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
        self.par_forces.clear();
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
        let mut ends = Vec::new();
        let mut last = 0;
        for idx in 1..pairs.len() {
            if idx - last >= PAIR_CHUNK && pairs[idx].i != pairs[idx - 1].i {
                ends.push(idx);
                last = idx;
            }
        }
        ends.push(pairs.len());
        self.chunk_ends = ends;
        self.pairs = pairs;
        self.adj_start = start;
        self.adj = adj;
        self.h_build_inv = self.cell.inverse();
        self.reach = 2.0 * self.particles.max_radius() + self.skin;
        self.disp_bound = 0.0;
        self.rebuilds += 1;
        Ok(())
    }

    /// Check a Verlet list that did not come from [`build_pairs`] (deserialized): disc indices
    /// in range, shifts in `{−1, 0, 1}²`, per-pair arrays and adjacency of matching lengths.
    fn check_pairs(&self) -> GmResult<()> {
        let n = self.particles.len();
        let m = self.pairs.len();
        let ok_pair = |q: &Pair| {
            q.i < q.j && (q.j as usize) < n && (-1..=1).contains(&q.sx) && (-1..=1).contains(&q.sy)
        };
        let ok = self.pairs.iter().all(ok_pair)
            && self.hist.len() == m
            && self.adj_start.len() == n + 1
            && self.adj.len() == 2 * m
            && self.adj.iter().all(|&e| ((e & !J_ROLE) as usize) < m)
            && self.adj_start.windows(2).all(|w| w[0] <= w[1])
            && self.adj_start[n] as usize == self.adj.len()
            && self.chunk_ends.last().copied().unwrap_or(0) == m;
        if ok {
            Ok(())
        } else {
            Err(GmError::new(
                crate::error::ErrorKind::CorruptData,
                "RVE state: inconsistent Verlet list",
            ))
        }
    }

    fn needs_rebuild(&self) -> bool {
        let m = self.cell.h * self.h_build_inv - Mat2::identity();
        2.0 * self.disp_bound + m.norm() * self.reach >= self.skin
    }

    /// Re-evaluate contact forces at the current positions, advancing tangential history by
    /// the relative motion over `dt_hist` seconds (0: no history change).
    pub fn evaluate_forces(&mut self, dt_hist: f64) -> [f64; 4] {
        pack_hot(&self.particles, &mut self.hot, &mut self.wr);
        self.evaluate::<true>(dt_hist)
    }

    /// Evaluate forces from the packed copy `hot`, which must match the disc arrays.
    fn evaluate<const WITH_STRESS: bool>(&mut self, dt_hist: f64) -> [f64; 4] {
        let k = Kinematics {
            hot: &self.hot,
            wr: &self.wr,
            cell: &self.cell,
            lvel: &self.lvel,
            dt: dt_hist,
            nu_c: self.contact.nu_c,
            mu: self.contact.mu(),
        };
        let parallel = self.threads > 1 && self.pairs.len() >= self.parallel_min_pairs;
        let n = self.particles.len();
        self.disc_sums.clear();
        self.disc_sums.resize(padded_len(n), [0.0; 4]);
        // Only the parallel path writes the pair forces (for its gather); it overwrites every
        // entry, so the array is only resized (not cleared every step).
        if parallel {
            self.par_forces
                .resize(self.pairs.len(), PairForce::default());
        } else {
            self.par_forces.clear();
        }
        let work = split_chunks(
            &self.chunk_ends,
            &self.pairs,
            &mut self.hist,
            &mut self.par_forces,
        );
        let chunks: Vec<[f64; 4]> = if parallel {
            // Pair forces in parallel, then each disc gathers its pairs in pair order.
            let chunks = work
                .into_par_iter()
                .map(|(q, h, o)| evaluate_chunk::<WITH_STRESS, false>(&k, q, h, o, &mut []))
                .collect();
            let (forces, adj_start, adj) = (&self.par_forces, &self.adj_start, &self.adj);
            self.disc_sums[..n]
                .par_chunks_mut(DISC_CHUNK)
                .enumerate()
                .for_each(|(c, sums)| gather(sums, c * DISC_CHUNK, forces, adj_start, adj));
            chunks
        } else {
            // One pass: pair forces and their scatter into the disc sums.
            let disc = &mut self.disc_sums;
            work.into_iter()
                .map(|(q, h, o)| evaluate_chunk::<WITH_STRESS, true>(&k, q, h, o, disc))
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
        let n = self.particles.len();
        if self.disc_sums.len() != padded_len(n) {
            // Fresh from deserialization: check the list, rebuild the disc sums from the saved
            // pair forces.
            self.check_pairs()?;
            let forces: Vec<PairForce> =
                (0..self.pairs.len()).map(|p| self.pair_force(p)).collect();
            let mut sums = vec![[0.0; 4]; padded_len(n)];
            gather(&mut sums[..n], 0, &forces, &self.adj_start, &self.adj);
            self.disc_sums = sums;
        }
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
            // Wrapping moved discs by lattice vectors: refresh the packed copy.
            pack_hot(&self.particles, &mut self.hot, &mut self.wr);
        }
        let acc = self.evaluate::<WITH_STRESS>(dt);
        self.steps += 1;
        Ok(acc)
    }

    /// Gather forces, damp, advance velocities and positions. Returns `max |v'|²`.
    fn integrate(&mut self, m: &Mat2, spin: f64) -> f64 {
        let dt = self.dt;
        let alpha = self.contact.damping;
        let n = self.particles.len();
        self.hot.resize(padded_len(n), HotDisc::default());
        self.wr.resize(padded_len(n), 0.0);
        let sums = &self.disc_sums;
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
                .zip(self.hot.par_chunks_mut(DISC_CHUNK))
                .zip(self.wr.par_chunks_mut(DISC_CHUNK))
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
                hot: &mut self.hot,
                wr: &mut self.wr,
            })
        }
    }

    /// Net contact force and torque on every disc (N, N·m), in disc order.
    pub fn net_forces(&self) -> Vec<[f64; 3]> {
        let n = self.particles.len();
        let mut out = vec![[0.0; 3]; n];
        for (k, o) in out.iter_mut().enumerate() {
            for &e in &self.adj[self.adj_start[k] as usize..self.adj_start[k + 1] as usize] {
                let f = self.pair_force((e & !J_ROLE) as usize);
                let s = if e & J_ROLE == 0 { 1.0 } else { -1.0 };
                o[0] += s * f.fx;
                o[1] += s * f.fy;
                o[2] += f.ft * self.particles.r[k];
            }
        }
        out
    }

    /// Branch vector `(dx, dy)` (m), unit normal `(nx, ny)` and forces of pair `k` at the current
    /// positions: the same operations as the contact loop on the same inputs (positions, cell,
    /// `kn`, `rsum`, tangential force), so bitwise what the last evaluation produced.
    fn pair_geometry_force(&self, k: usize) -> ([f64; 4], PairForce) {
        let q = &self.pairs[k];
        let p = &self.particles;
        let (i, j) = (q.i as usize, q.j as usize);
        pair_state(
            [p.x[i], p.y[i]],
            [p.x[j], p.y[j]],
            self.cell.shift(q.sx, q.sy),
            q.kn,
            q.rsum,
            self.hist[k],
        )
    }

    /// Forces of pair `k` from its last evaluation (see [`Self::pair_geometry_force`]).
    fn pair_force(&self, k: usize) -> PairForce {
        self.pair_geometry_force(k).1
    }

    /// Visit every touching pair in list order.
    pub fn for_each_contact(&self, mut visit: impl FnMut(&ContactView)) {
        let mu = self.contact.mu();
        for (k, q) in self.pairs.iter().enumerate() {
            let (g, f) = self.pair_geometry_force(k);
            if f.fn_ <= 0.0 {
                continue;
            }
            let (dx, dy) = (g[0], g[1]);
            let d = (dx * dx + dy * dy).sqrt();
            visit(&ContactView {
                i: q.i as usize,
                j: q.j as usize,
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

/// The arrays of one chunk of discs, for the integration kernel.
struct DiscChunk<'a> {
    x: &'a mut [f64],
    y: &'a mut [f64],
    vx: &'a mut [f64],
    vy: &'a mut [f64],
    om: &'a mut [f64],
    r: &'a [f64],
    inv_m: &'a [f64],
    inv_i: &'a [f64],
    sums: &'a [[f64; 4]],
    hot: &'a mut [HotDisc],
    wr: &'a mut [f64],
}

/// Coefficients of one step of the disc update: affine map `M` (row-major), spin of the cell
/// (rad/s), Cundall damping ratio and time step (s).
struct StepCoeffs {
    m: [f64; 4],
    spin: f64,
    alpha: f64,
    dt: f64,
}

/// Damp, advance velocities and positions of one chunk of discs and write the packed copy.
/// Returns `max |v'|²` of the chunk (NaN if some motion is not finite). Compiled for several
/// instruction sets and picked at run time; every version runs the same IEEE operations.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx512cd+avx2+bmi1+bmi2+lzcnt+popcnt",
    "x86_64+avx2"
))]
fn advance_discs<'a>(k: &StepCoeffs, c: DiscChunk<'a>) -> f64 {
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
    // integer maximum lets the loop vectorize. Exact whatever the order.
    let mut v2_bits = 0u64;
    let mut om_bits = 0u64;
    for l in 0..n {
        let [mut fx, mut fy, mut tq, _] = sums[l];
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
        v2_bits = v2_bits.max(v2.abs().to_bits());
        om_bits = om_bits.max(omn.abs().to_bits());
    }
    let inf = f64::INFINITY.to_bits();
    if v2_bits < inf && om_bits < inf {
        f64::from_bits(v2_bits)
    } else {
        f64::NAN
    }
}

/// Split the Verlet list and its per-pair arrays into the work chunks ending at `ends`.
fn split_chunks<'a>(
    ends: &[usize],
    pairs: &'a [Pair],
    mut hist: &'a mut [f64],
    mut forces: &'a mut [PairForce],
) -> Vec<(&'a [Pair], &'a mut [f64], &'a mut [PairForce])> {
    let mut out = Vec::with_capacity(ends.len());
    let mut start = 0;
    let mut pairs = pairs;
    for &end in ends {
        let len = end - start;
        let (q, q_rest) = pairs.split_at(len);
        let (h, h_rest) = std::mem::take(&mut hist).split_at_mut(len);
        // The serial path passes no force array: empty slices for it.
        let f_len = len.min(forces.len());
        let (f, f_rest) = std::mem::take(&mut forces).split_at_mut(f_len);
        out.push((q, h, f));
        pairs = q_rest;
        hist = h_rest;
        forces = f_rest;
        start = end;
    }
    out
}

/// Sum the pair forces of discs `base..base + sums.len()` as the serial scatter does: from
/// zero, in pair order, `+f` for the pairs where the disc is first (`i`) and `−f` (same `ft`)
/// where it is second (`j`). Bitwise the same sums.
fn gather(
    sums: &mut [[f64; 4]],
    base: usize,
    forces: &[PairForce],
    adj_start: &[u32],
    adj: &[u32],
) {
    for (l, s) in sums.iter_mut().enumerate() {
        let d = base + l;
        let mut acc = [0.0f64; 4];
        for &e in &adj[adj_start[d] as usize..adj_start[d + 1] as usize] {
            let f = &forces[(e & !J_ROLE) as usize];
            if e & J_ROLE == 0 {
                acc = [acc[0] + f.fx, acc[1] + f.fy, acc[2] + f.ft, acc[3] + f.fn_];
            } else {
                acc = [acc[0] - f.fx, acc[1] - f.fy, acc[2] + f.ft, acc[3] + f.fn_];
            }
        }
        *s = acc;
    }
}

/// Sign of `v` (0 for 0), branch-free.
#[inline(always)]
fn sign(v: f64) -> f64 {
    (v > 0.0) as i32 as f64 - (v < 0.0) as i32 as f64
}
