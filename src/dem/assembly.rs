//! One RVE: discs, periodic cell, Verlet list with contact history, and the DEM step.
//!
//! State invariant: the pair forces stored in the assembly always belong to the current
//! positions, so stress and fabric can be read at any time. One step (leapfrog):
//! 1. gather each disc's contact forces, apply Cundall damping to the fluctuating motion,
//!    advance `v'` and `ω` by `dt`;
//! 2. map positions affinely with `M = H_new H_old⁻¹` and add the fluctuation `v'·dt`;
//! 3. set the cell to `H_new`; rebuild the Verlet list if motion could have brought a pair
//!    outside it into contact, else refill the working list (below) if motion could have
//!    closed the gap of a pair left out of it;
//! 4. evaluate contact forces at the new positions, advancing the tangential history with the
//!    relative motion over the step.
//!
//! Two-level list: the contact loop runs over a *working list*, the pairs of the Verlet list
//! whose gap is below `ACTIVE_MARGIN · skin` or that carry tangential history, stored in
//! records of 8 pairs (structure of arrays within a record, each work chunk padded to whole
//! records with zero lanes), with the history in place. The pairs left out cannot touch before
//! the next refill, so their forces and history are exactly zero; every sum over pairs (disc sums,
//! stress) runs in Verlet-list order from zero within fixed chunks of the Verlet list, so
//! leaving out zero terms changes no bit: results do not depend on when the working list was
//! refilled (nor on saving and loading, which keeps the Verlet list as `Vec<Pair>`).
//!
//! The same fixed chunks are used on any number of threads, so results are bitwise identical
//! whatever the thread count.

use super::cell::PeriodicCell;
use super::contact::{
    evaluate_chunk, masked, pack_hot, padded_len, pair_state, shift_code, DiscSum, HotDisc,
    Kinematics, PairChunk, PairForce, PairGroup, LANES,
};
use super::neighbours::{build_pairs, wrap_into_cell, Pair};
use super::params::{ContactParams, IntegrationParams, PhysicsParams};
use super::particles::Particles;
use super::physics::{self, PhysCoeffs, PhysDiscs, PhysLane};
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
/// Margin of the working list as a fraction of the Verlet skin: a pair of the Verlet list is
/// worked on while its gap is below `ACTIVE_MARGIN · skin` (or it carries history); the working
/// list is refreshed before motion could close that gap. A smaller margin means fewer pairs in
/// the contact loop and more refills: 0.1 is 1–4 % faster than 0.2 on an AMD Zen 3 at
/// 400–8000 discs and the same on a Sapphire-Rapids Xeon (docs/perf3-notes.md, perf4 and perf7);
/// the results do not depend on it.
const ACTIVE_MARGIN: f64 = 0.1;
/// The working list is refreshed once the motion bound reaches this fraction of its margin
/// (slack for round-off and the second-order terms the bound leaves out).
const ACTIVE_SLACK: f64 = 0.9;

/// Serialized as [`AssemblyWire`] (the pair forces are written out for readers of the file and
/// derived again from the geometry on loading).
#[derive(Clone, Debug)]
pub struct Assembly {
    pub particles: Particles,
    pub cell: PeriodicCell,
    pub contact: ContactParams,
    pub integration: IntegrationParams,
    /// The optional contact physics (off by default; set with [`Assembly::set_physics`]).
    physics: PhysicsParams,
    /// Rod thickness `t` (m): mass `ρπr²t`, stress divided by `A·t`.
    pub thickness: f64,
    /// Solid density (kg/m³).
    pub density: f64,
    /// Time step (s).
    pub dt: f64,
    /// Verlet skin (m).
    pub skin: f64,
    /// The Verlet list (sorted by `(i, j, sx, sy)`).
    pairs: Vec<Pair>,
    /// For each pair of `pairs`, its place in the working list `act`, or `INACTIVE`.
    active_of: Vec<u32>,
    /// The working list: the pairs that may touch before its next refresh.
    act: WorkList,
    /// Scratch of the parallel path: every working pair's forces for the per-disc gather.
    par_forces: Vec<PairForce>,
    /// End index of each work chunk of the Verlet list; chunks hold about `PAIR_CHUNK` pairs
    /// and never split the pairs of one first disc `i`.
    chunk_ends: Vec<usize>,
    /// Per-disc sums of the current pair forces `(Σfx, Σfy, Σft, Σfn)` (N), in adjacency
    /// order, [`padded_len`] long. Not saved (a gather over the pair forces rebuilds it bitwise).
    disc_sums: Vec<DiscSum>,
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

/// Marks a pair of the Verlet list that is not in the working list.
const INACTIVE: u32 = u32::MAX;

/// The working list: the pairs of the Verlet list whose gap is below the margin (or that carry
/// tangential history), in list order, in records of [`LANES`] pairs for the contact loop. The
/// pairs left out do not touch until the next refresh, so their forces and history are exactly zero
/// and leaving them out of every sum changes no bit of it: results do not depend on when the
/// list was refreshed.
#[derive(Clone, Debug, Default)]
struct WorkList {
    /// Discs, image shift, `kn` and `rsum` of the pairs in groups of [`LANES`] (see
    /// [`PairGroup`]). Every work chunk starts a new group; the lanes left over at the end of a
    /// chunk are padding (all zero: no contact, no force, no history).
    grp: Vec<PairGroup>,
    /// Tangential force (N) of each lane of `grp` (0 for padding): the contact history, and
    /// with the geometry everything the other readers of the pair forces need (see
    /// [`Assembly::pair_force`]).
    hist: Vec<f64>,
    /// Index in the Verlet list of each lane of `grp` (`INACTIVE` for padding).
    idx: Vec<u32>,
    /// State of the optional physics of each lane (empty when the physics is off).
    ph: Vec<PhysLane>,
    /// End of each work chunk (in lanes, a multiple of [`LANES`]): the working pairs of the
    /// Verlet list's chunk (fixed chunks, so the stress sums do not depend on the working list).
    chunk_ends: Vec<usize>,
    /// For disc `k`, `adj[adj_start[k]..adj_start[k+1]]` lists its working pairs; the top bit
    /// marks the pairs where it is the second disc `j`.
    adj_start: Vec<u32>,
    adj: Vec<u32>,
    /// Inverse cell matrix and displacement bound (m) at the last refresh.
    h_inv: Mat2,
    disp0: f64,
}

impl WorkList {
    /// Number of working pairs (padding not counted).
    #[cfg(test)]
    fn len(&self) -> usize {
        self.idx.iter().filter(|&&k| k != INACTIVE).count()
    }

    fn heap_bytes(&self) -> usize {
        std::mem::size_of::<PairGroup>() * self.grp.capacity()
            + 4 * (self.idx.capacity() + self.adj_start.capacity() + self.adj.capacity())
            + 8 * self.hist.capacity()
            + std::mem::size_of::<PhysLane>() * self.ph.capacity()
            + std::mem::size_of::<usize>() * self.chunk_ends.capacity()
    }
}

/// Per-disc adjacency of `n` discs over the pairs `(index, i, j)` in increasing index order:
/// for disc `k`, `adj[start[k]..start[k+1]]` lists the indices of its pairs in increasing
/// order, the pairs where it is `j` marked with `J_ROLE`.
fn adjacency(
    n: usize,
    pairs: impl Iterator<Item = (u32, u32, u32)> + Clone,
) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; n + 1];
    let mut m = 0;
    for (_, i, j) in pairs.clone() {
        start[i as usize + 1] += 1;
        start[j as usize + 1] += 1;
        m += 1;
    }
    for k in 0..n {
        start[k + 1] += start[k];
    }
    let mut fill = start.clone();
    let mut adj = vec![0u32; 2 * m];
    for (idx, i, j) in pairs {
        let i = i as usize;
        adj[fill[i] as usize] = idx;
        fill[i] += 1;
        let j = j as usize;
        adj[fill[j] as usize] = idx | J_ROLE;
        fill[j] += 1;
    }
    // Pairs were visited in index order, so each disc's list is sorted: deterministic.
    (start, adj)
}

/// The saved form of an [`Assembly`] (field names and order are the file format).
///
/// `hist` holds the tangential force of every pair of the Verlet list. With the optional
/// physics off that is all it holds (the format of an assembly without physics is unchanged).
/// With physics on it goes on with one block (see [`encode_physics`]): a marker, the format
/// version of the block, the parameters, then per pair the normal and tangential forces of
/// the last evaluation, the rolling moment and the bond flag. A reader without physics refuses
/// such a state (its `hist` is longer than the list).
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
        let mut hist: Vec<f64> = (0..self.pairs.len()).map(|p| self.hist_of(p)).collect();
        if !self.physics.is_off() {
            let ph: Vec<PhysLane> = (0..self.pairs.len()).map(|p| self.ph_of(p)).collect();
            encode_physics(&self.physics, &ph, &mut hist);
        }
        let (adj_start, adj) = adjacency(
            self.particles.len(),
            self.pairs
                .iter()
                .enumerate()
                .map(|(k, q)| (k as u32, q.i, q.j)),
        );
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
            hist: &hist,
            forces,
            adj_start: &adj_start,
            adj: &adj,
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
        let mut w = Owned::deserialize(d)?;
        let refuse = |msg: String| {
            let msg = format!("RVE state: {msg}");
            // Binary decoders (postcard) drop a custom error's text: keep it for the caller.
            let _ = LOAD_REFUSAL.try_with(|r| *r.borrow_mut() = Some(msg.clone()));
            serde::de::Error::custom(msg)
        };
        let (physics, ph) = decode_physics(&mut w.hist, w.pairs.len()).map_err(refuse)?;
        let mut a = Assembly {
            particles: w.particles,
            cell: w.cell,
            contact: w.contact,
            integration: w.integration,
            physics,
            thickness: w.thickness,
            density: w.density,
            dt: w.dt,
            skin: w.skin,
            pairs: w.pairs,
            active_of: Vec::new(),
            act: WorkList::default(),
            par_forces: Vec::new(),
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
        };
        // Deserialized arrays grow by doubling: give back the spare capacity.
        a.pairs.shrink_to_fit();
        let p = &mut a.particles;
        for v in [
            &mut p.x,
            &mut p.y,
            &mut p.vx,
            &mut p.vy,
            &mut p.omega,
            &mut p.r,
            &mut p.inv_m,
            &mut p.inv_i,
        ] {
            v.shrink_to_fit();
        }
        // The whole decoded state is checked (a damaged file with a lucky checksum, a buggy
        // writer): refused as a deserialization error, so never stepped or homogenized. The
        // saved adjacency is checked, then derived again from the pairs.
        a.check_loaded(&w.hist, &w.adj_start, &w.adj)
            .and_then(|()| {
                a.physics
                    .validate(a.contact.ec, a.thickness, a.skin)
                    .map_err(|e| e.message)
            })
            .map_err(refuse)?;
        a.set_work_list(&w.hist, &ph);
        Ok(a)
    }
}

const J_ROLE: u32 = 1 << 31;

/// First value of the physics block of a saved `hist` (an unlikely tangential force, N), then
/// the block's format version.
const PHYSICS_MARK: f64 = -1.0e300;
const PHYSICS_VERSION: f64 = 1.0;
/// Values of the block before the per-pair state: mark, version, parameters.
const PHYSICS_HEAD: usize = 9;

/// Append the physics block to the saved tangential forces `hist` (see [`AssemblyWire`]).
fn encode_physics(p: &PhysicsParams, ph: &[PhysLane], hist: &mut Vec<f64>) {
    let mode = physics::mode_of(p) as f64;
    hist.extend([PHYSICS_MARK, PHYSICS_VERSION, mode]);
    hist.extend(p.coefficients());
    hist.extend(ph.iter().flat_map(|l| [l.fn_, l.ft, l.m, l.bond]));
}

/// Split a saved `hist` of `m` pairs into the tangential forces (left in `hist`) and the
/// physics (off, no lanes, when `hist` holds only the forces).
fn decode_physics(hist: &mut Vec<f64>, m: usize) -> Result<(PhysicsParams, Vec<PhysLane>), String> {
    use super::params::{CohesionParams, RollingParams, ViscousParams};
    if hist.len() <= m {
        return Ok((PhysicsParams::default(), Vec::new()));
    }
    let block = hist.split_off(m);
    let expect = PHYSICS_HEAD + 4 * m;
    if block.len() != expect || block[0] != PHYSICS_MARK {
        return Err(format!(
            "{} tangential-force values for {m} pairs (neither {m} nor {m} + a physics block of {expect})",
            m + block.len()
        ));
    }
    if block[1] != PHYSICS_VERSION {
        return Err(format!(
            "physics block of format version {}, this library reads version {PHYSICS_VERSION}",
            block[1]
        ));
    }
    let mode = block[2];
    if !((1.0..=7.0).contains(&mode) && mode.fract() == 0.0) {
        return Err(format!("physics block with combination {mode}"));
    }
    let mode = mode as u8;
    let v = &block[3..PHYSICS_HEAD];
    let p = PhysicsParams {
        rolling: (mode & 1 != 0).then(|| RollingParams {
            beta: v[0],
            eta: v[1],
        }),
        viscous: (mode & 2 != 0).then(|| ViscousParams {
            normal: v[2],
            shear: v[3],
        }),
        cohesion: (mode & 4 != 0).then(|| CohesionParams {
            normal_strength: v[4],
            shear_strength: v[5],
        }),
    };
    let lanes: Vec<PhysLane> = block[PHYSICS_HEAD..]
        .chunks_exact(4)
        .map(|c| PhysLane {
            fn_: c[0],
            ft: c[1],
            m: c[2],
            bond: c[3],
        })
        .collect();
    if let Some(k) = lanes.iter().position(|l| {
        !(l.fn_.is_finite() && l.ft.is_finite() && l.m.is_finite())
            || !(l.bond == 0.0 || l.bond == 1.0)
            || (l.bond != 0.0 && mode & 4 == 0)
            || (l.m != 0.0 && mode & 1 == 0)
    }) {
        return Err(format!(
            "physics state of pair {k} is not valid: {:?}",
            lanes[k]
        ));
    }
    Ok((p, lanes))
}

thread_local! {
    static LOAD_REFUSAL: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Why the last [`Assembly`] decoded on this thread was refused (and forget it): the decoders
/// of binary formats report a refusal without its message, this keeps it for the caller.
pub fn take_load_refusal() -> Option<String> {
    LOAD_REFUSAL
        .try_with(|r| r.borrow_mut().take())
        .ok()
        .flatten()
}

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
    /// At the Coulomb limit (never while bonded).
    pub sliding: bool,
    /// Rolling moment on `i` (N·m; 0 without rolling resistance), `−m_roll` on `j`.
    pub m_roll: f64,
    /// Bonded (cohesion); a bonded pair may carry tension (`fn_ < 0`) and need not touch.
    pub bonded: bool,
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
            physics: PhysicsParams::default(),
            thickness,
            density,
            dt: 0.0,
            skin,
            pairs: Vec::new(),
            active_of: Vec::new(),
            act: WorkList::default(),
            par_forces: Vec::new(),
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
        for g in &mut self.act.grp {
            for kn in &mut g.kn {
                *kn *= scale;
            }
        }
        self.dt = self.critical_dt() * self.integration.dt_factor;
        let mu = self.contact.mu();
        for (h, &p) in self.act.hist.iter_mut().zip(&self.act.idx) {
            if p == INACTIVE {
                continue;
            }
            let cap = mu * fns[p as usize];
            if h.abs() > cap {
                *h = cap.copysign(*h);
            }
        }
        self.evaluate_forces(0.0);
        Ok(())
    }

    /// The optional contact physics in force.
    pub fn physics(&self) -> &PhysicsParams {
        &self.physics
    }

    /// Switch the optional contact physics (validated first; the assembly is unchanged on an
    /// error). The forces in force stay as they are (the next step applies the new law); with
    /// cohesion, every pair touching now is bonded. Rolling moments and bonds start from zero
    /// and none (except these new bonds) when a part is switched on, and are dropped when it
    /// is switched off.
    pub fn set_physics(&mut self, physics: PhysicsParams) -> GmResult<()> {
        physics.validate(self.contact.ec, self.thickness, self.skin)?;
        let was_off = self.physics.is_off();
        let old: Vec<PhysLane> = (0..self.pairs.len()).map(|p| self.ph_of(p)).collect();
        let hist: Vec<f64> = (0..self.pairs.len()).map(|p| self.hist_of(p)).collect();
        let forces: Vec<PairForce> = (0..self.pairs.len()).map(|p| self.pair_force(p)).collect();
        let bonds = physics.cohesion.is_some();
        let roll = physics.rolling.is_some();
        let off = physics.is_off();
        self.physics = physics;
        if off {
            self.set_work_list(&hist, &[]);
            if !was_off {
                self.evaluate_forces(0.0);
            }
            return Ok(());
        }
        let ph: Vec<PhysLane> = forces
            .iter()
            .zip(&old)
            .map(|(f, o)| PhysLane {
                fn_: f.fn_,
                ft: f.ft,
                m: if roll { o.m } else { 0.0 },
                bond: if bonds && (o.bond != 0.0 || (was_off && f.fn_ > 0.0)) {
                    1.0
                } else {
                    0.0
                },
            })
            .collect();
        self.set_work_list(&hist, &ph);
        if !was_off {
            self.evaluate_forces(0.0);
        }
        Ok(())
    }

    /// Run the physics kernel's general loop with every part off (for tests: it must give
    /// bitwise the plain kernel's results). Undone by [`Self::set_physics`].
    #[doc(hidden)]
    pub fn use_general_physics_loop(&mut self) {
        let hist: Vec<f64> = (0..self.pairs.len()).map(|p| self.hist_of(p)).collect();
        let ph: Vec<PhysLane> = (0..self.pairs.len())
            .map(|p| {
                let f = self.pair_force(p);
                PhysLane {
                    fn_: f.fn_,
                    ft: f.ft,
                    ..PhysLane::default()
                }
            })
            .collect();
        self.set_work_list(&hist, &ph);
    }

    /// Heap memory held by the assembly (bytes): disc arrays, Verlet list, working list with
    /// history and adjacency, the pair forces of the parallel path (empty on one thread). The
    /// per-step scratch (packed disc copy, disc sums) is not counted.
    pub fn heap_bytes(&self) -> usize {
        let p = &self.particles;
        let f64s = p.x.capacity()
            + p.y.capacity()
            + p.vx.capacity()
            + p.vy.capacity()
            + p.omega.capacity()
            + p.r.capacity()
            + p.inv_m.capacity()
            + p.inv_i.capacity();
        8 * f64s
            + self.pairs.capacity() * std::mem::size_of::<Pair>()
            + 4 * self.active_of.capacity()
            + self.act.heap_bytes()
            + self.par_forces.capacity() * std::mem::size_of::<PairForce>()
            + std::mem::size_of::<usize>() * self.chunk_ends.capacity()
    }

    /// Number of Verlet pairs.
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// Number of touching pairs.
    pub fn contact_count(&self) -> usize {
        (0..self.pairs.len())
            .filter(|&p| self.is_contact(p, &self.pair_force(p)))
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
        // Lane in the working list of every pair that carries state, by its key after wrapping.
        let mut old: HashMap<(u32, u32, i32, i32), u32> = HashMap::new();
        let with_ph = !self.act.ph.is_empty();
        for (a, (&h, &p)) in self.act.hist.iter().zip(&self.act.idx).enumerate() {
            let carries = h != 0.0
                || (with_ph && {
                    let ph = &self.act.ph[a];
                    ph.keeps() || ph.fn_ != 0.0 || ph.ft != 0.0
                });
            if carries {
                let q = &self.pairs[p as usize];
                let wi = jumps[q.i as usize];
                let wj = jumps[q.j as usize];
                old.insert(
                    (q.i, q.j, q.sx + wj[0] - wi[0], q.sy + wj[1] - wi[1]),
                    a as u32,
                );
            }
        }
        let pairs = build_pairs(&self.particles, &self.cell, self.skin, self.contact.ec)?;
        let lane = |q: &Pair| old.get(&(q.i, q.j, q.sx, q.sy)).map(|&a| a as usize);
        let hist: Vec<f64> = pairs
            .iter()
            .map(|q| lane(q).map_or(0.0, |a| self.act.hist[a]))
            .collect();
        let ph: Vec<PhysLane> = if with_ph {
            pairs
                .iter()
                .map(|q| lane(q).map_or(PhysLane::default(), |a| self.act.ph[a]))
                .collect()
        } else {
            Vec::new()
        };
        self.par_forces.clear();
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
        self.h_build_inv = self.cell.inverse();
        self.reach = 2.0 * self.particles.max_radius() + self.skin;
        self.disp_bound = 0.0;
        self.rebuilds += 1;
        self.set_work_list(&hist, &ph);
        Ok(())
    }

    /// Tangential force (N) of pair `p` of the Verlet list.
    fn hist_of(&self, p: usize) -> f64 {
        match self.active_of.get(p) {
            Some(&a) if a != INACTIVE => self.act.hist[a as usize],
            _ => 0.0,
        }
    }

    /// Physics state of pair `p` of the Verlet list (zero when the physics is off).
    fn ph_of(&self, p: usize) -> PhysLane {
        match self.active_of.get(p) {
            Some(&a) if a != INACTIVE && !self.act.ph.is_empty() => self.act.ph[a as usize],
            _ => PhysLane::default(),
        }
    }

    /// Refill the working list from the Verlet list at the current positions, with `hist` the
    /// tangential force of every pair of the Verlet list and `ph` their physics state (empty
    /// when the physics is off): the pairs whose gap is below the margin
    /// `ACTIVE_MARGIN · skin` or whose history is not zero.
    fn set_work_list(&mut self, hist: &[f64], ph: &[PhysLane]) {
        self.set_work_list_with(hist, ph, ACTIVE_MARGIN * self.skin);
    }

    /// [`Self::set_work_list`] with the margin `margin` (m; [`Self::needs_refresh`] assumes
    /// `ACTIVE_MARGIN · skin`, a larger one is always safe).
    fn set_work_list_with(&mut self, hist: &[f64], ph: &[PhysLane], margin: f64) {
        if ph.is_empty() {
            self.fill_work_list::<false>(hist, ph, margin);
        } else {
            self.fill_work_list::<true>(hist, ph, margin);
        }
    }

    /// [`Self::set_work_list_with`] for physics off (`WITH_PH = false`, `ph` empty: the refill
    /// compiles without a physics test per pair) or on (`ph` as long as `hist`).
    fn fill_work_list<const WITH_PH: bool>(&mut self, hist: &[f64], ph: &[PhysLane], margin: f64) {
        let with_ph = WITH_PH;
        debug_assert!(!with_ph || ph.len() == hist.len());
        let p = &self.particles;
        // First pass: which pairs (so that the arrays get exactly their length).
        self.active_of.clear();
        self.active_of.resize(self.pairs.len(), INACTIVE);
        let mut count = 0;
        for (k, q) in self.pairs.iter().enumerate() {
            let (i, j) = (q.i as usize, q.j as usize);
            let (sx, sy) = self.cell.shift(q.sx, q.sy);
            let dx = (p.x[j] + sx) - p.x[i];
            let dy = (p.y[j] + sy) - p.y[i];
            let reach = q.rsum + margin;
            let keep = with_ph && ph[k].keeps();
            if hist[k] != 0.0 || keep || dx * dx + dy * dy < reach * reach {
                self.active_of[k] = count;
                count += 1;
            }
        }
        let count = count as usize;
        let lanes = count + LANES * self.chunk_ends.len();
        let mut w = WorkList {
            grp: Vec::with_capacity(lanes / LANES),
            hist: Vec::with_capacity(lanes),
            idx: Vec::with_capacity(lanes),
            ph: Vec::with_capacity(if with_ph { lanes } else { 0 }),
            chunk_ends: Vec::with_capacity(self.chunk_ends.len()),
            ..WorkList::default()
        };
        // Close the group being filled, padding its free lanes.
        let close = |w: &mut WorkList| {
            while w.hist.len() % LANES != 0 {
                w.hist.push(0.0);
                w.idx.push(INACTIVE);
                if with_ph {
                    w.ph.push(PhysLane::default());
                }
            }
        };
        let mut chunk = 0;
        for (k, q) in self.pairs.iter().enumerate() {
            while self.chunk_ends.get(chunk).is_some_and(|&e| e <= k) {
                close(&mut w);
                w.chunk_ends.push(w.hist.len());
                chunk += 1;
            }
            if self.active_of[k] != INACTIVE {
                let lane = w.hist.len() % LANES;
                if lane == 0 {
                    w.grp.push(PairGroup::default());
                }
                let g = w.grp.last_mut().unwrap();
                g.i[lane] = q.i;
                g.j[lane] = q.j;
                g.code[lane] = shift_code(q.sx, q.sy);
                g.kn[lane] = q.kn;
                g.rsum[lane] = q.rsum;
                self.active_of[k] = w.hist.len() as u32;
                w.hist.push(hist[k]);
                w.idx.push(k as u32);
                if with_ph {
                    w.ph.push(ph[k]);
                }
            }
        }
        close(&mut w);
        while w.chunk_ends.len() < self.chunk_ends.len() {
            w.chunk_ends.push(w.hist.len());
        }
        debug_assert_eq!(w.grp.len() * LANES, w.hist.len());
        let (start, adj) = adjacency(
            p.len(),
            w.idx.iter().enumerate().filter_map(|(a, &k)| {
                let q = self.pairs.get(k as usize)?;
                Some((a as u32, q.i, q.j))
            }),
        );
        w.adj_start = start;
        w.adj = adj;
        w.h_inv = self.cell.inverse();
        w.disp0 = self.disp_bound;
        self.act = w;
        self.par_forces.clear();
    }

    /// Refill the working list at the current positions, keeping the history.
    fn refresh_work_list(&mut self) {
        let hist: Vec<f64> = (0..self.pairs.len()).map(|p| self.hist_of(p)).collect();
        let ph: Vec<PhysLane> = if self.act.ph.is_empty() {
            Vec::new()
        } else {
            (0..self.pairs.len()).map(|p| self.ph_of(p)).collect()
        };
        self.set_work_list(&hist, &ph);
    }

    /// Whether motion since the last refresh could have closed the margin of a pair left out
    /// of the working list: the bound of [`Self::needs_rebuild`] from the refresh on, with the
    /// affine part taken over the longest branch a listed pair can reach between rebuilds,
    /// `reach + skin` (m).
    fn needs_refresh(&self) -> bool {
        let m = self.cell.h * self.act.h_inv - Mat2::identity();
        2.0 * (self.disp_bound - self.act.disp0) + m.norm() * (self.reach + self.skin)
            >= ACTIVE_SLACK * ACTIVE_MARGIN * self.skin
    }

    /// Check a Verlet list that did not come from [`build_pairs`] (deserialized) with its
    /// saved history and adjacency: disc arrays of one length, disc indices in range, shifts
    /// in `{−1, 0, 1}²`, per-pair arrays and adjacency of matching lengths.
    /// Internal consistency of a decoded state, before anything indexes with it: array
    /// lengths, disc indices and image shifts of the Verlet list (sorted, within the discs),
    /// work chunks, saved adjacency, finite values, positive masses, radii and cell. The
    /// message names the first failure.
    fn check_loaded(&self, hist: &[f64], adj_start: &[u32], adj: &[u32]) -> Result<(), String> {
        let p = &self.particles;
        let n = p.len();
        let m = self.pairs.len();
        if n == 0 || n >= J_ROLE as usize || m >= J_ROLE as usize {
            return Err(format!("{n} discs and {m} pairs (1 ..= 2^31 discs needed)"));
        }
        for (name, v) in [
            ("x", &p.x),
            ("y", &p.y),
            ("vx", &p.vx),
            ("vy", &p.vy),
            ("omega", &p.omega),
            ("inv_m", &p.inv_m),
            ("inv_i", &p.inv_i),
        ] {
            if v.len() != n {
                return Err(format!("{} values of {name} for {n} discs", v.len()));
            }
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(format!("{name}[{k}] = {} is not finite", v[k]));
            }
        }
        for (name, v) in [("r", &p.r), ("inv_m", &p.inv_m), ("inv_i", &p.inv_i)] {
            if let Some(k) = v.iter().position(|x| !(*x > 0.0 && x.is_finite())) {
                return Err(format!("{name}[{k}] = {} is not > 0 and finite", v[k]));
            }
        }
        let h = &self.cell.h;
        let det = h.determinant();
        if !(h.iter().all(|x| x.is_finite())
            && self.cell.h_ref.iter().all(|x| x.is_finite())
            && det > 0.0
            && det.is_finite()
            && self.cell.h_ref.determinant() > 0.0)
        {
            return Err(format!(
                "a degenerate or non-finite cell (det H = {det:e}, det H_ref = {:e})",
                self.cell.h_ref.determinant()
            ));
        }
        self.contact.validate().map_err(|e| e.message)?;
        self.integration.validate().map_err(|e| e.message)?;
        for (name, v) in [
            ("thickness", self.thickness),
            ("density", self.density),
            ("dt", self.dt),
            ("skin", self.skin),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("{name} = {v} is not > 0 and finite"));
            }
        }
        for (name, v) in [("reach", self.reach), ("disp_bound", self.disp_bound)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("{name} = {v} is not >= 0 and finite"));
            }
        }
        if !(self.h_build_inv.iter().all(|x| x.is_finite())
            && self.lvel.iter().all(|x| x.is_finite()))
        {
            return Err("a non-finite Verlet-list cell or velocity gradient".into());
        }
        let ok_pair = |q: &Pair| {
            q.i < q.j
                && (q.j as usize) < n
                && (-1..=1).contains(&q.sx)
                && (-1..=1).contains(&q.sy)
                && q.kn >= 0.0
                && q.kn.is_finite()
                && q.rsum > 0.0
                && q.rsum.is_finite()
        };
        if let Some(k) = self.pairs.iter().position(|q| !ok_pair(q)) {
            let q = &self.pairs[k];
            return Err(format!(
                "Verlet pair {k} = ({}, {}, shift {} {}, kn {}, rsum {}) does not fit {n} discs",
                q.i, q.j, q.sx, q.sy, q.kn, q.rsum
            ));
        }
        let key = |q: &Pair| (q.i, q.j, q.sx, q.sy);
        if let Some(k) = self.pairs.windows(2).position(|w| key(&w[0]) >= key(&w[1])) {
            return Err(format!("Verlet list not sorted at pair {}", k + 1));
        }
        if hist.len() != m || !hist.iter().all(|x| x.is_finite()) {
            return Err(format!(
                "{} tangential forces for {m} pairs, or a non-finite one",
                hist.len()
            ));
        }
        let adj_ok = adj_start.len() == n + 1
            && adj.len() == 2 * m
            && adj.iter().all(|&e| ((e & !J_ROLE) as usize) < m)
            && adj_start.windows(2).all(|w| w[0] <= w[1])
            && adj_start[n] as usize == adj.len();
        if !adj_ok {
            return Err("inconsistent saved adjacency".into());
        }
        let c = &self.chunk_ends;
        let chunks_ok = c.windows(2).all(|w| w[0] < w[1])
            && !c.first().is_some_and(|&e| e == 0 && m > 0)
            && c.last().copied().unwrap_or(0) == m
            && c.iter()
                .all(|&e| e == m || self.pairs[e - 1].i != self.pairs[e].i);
        if !chunks_ok {
            return Err("inconsistent work chunks of the Verlet list".into());
        }
        Ok(())
    }

    fn needs_rebuild(&self) -> bool {
        let m = self.cell.h * self.h_build_inv - Mat2::identity();
        2.0 * self.disp_bound + m.norm() * self.reach >= self.skin
    }

    /// Re-evaluate contact forces at the current positions, advancing tangential history by
    /// the relative motion over `dt_hist` seconds (0: no history change).
    pub fn evaluate_forces(&mut self, dt_hist: f64) -> [f64; 4] {
        // The discs may have been moved from outside the step: refill the working list.
        self.refresh_work_list();
        pack_hot(&self.particles, &mut self.hot, &mut self.wr);
        self.evaluate::<true>(dt_hist)
    }

    /// Evaluate forces from the packed copy `hot`, which must match the disc arrays.
    fn evaluate<const WITH_STRESS: bool>(&mut self, dt_hist: f64) -> [f64; 4] {
        // The optional physics: chosen here, once per evaluation.
        if !self.act.ph.is_empty() {
            return self.evaluate_physics::<WITH_STRESS>(dt_hist);
        }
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
        if self.disc_sums.len() == padded_len(n) {
            zero_sums(&mut self.disc_sums);
        } else {
            self.disc_sums.clear();
            self.disc_sums.resize(padded_len(n), DiscSum::default());
        }
        // Only the parallel path writes the pair forces (for its gather); it overwrites every
        // entry, so the array is only resized (not cleared every step).
        if parallel {
            self.par_forces
                .resize(self.act.hist.len(), PairForce::default());
        } else {
            self.par_forces.clear();
        }
        let mut acc = [0.0; 4];
        let mut add = |c: [f64; 4]| {
            for m in 0..4 {
                acc[m] += c[m];
            }
        };
        if parallel {
            // Pair forces in parallel, then each disc gathers its pairs in pair order.
            let work = split_chunks(&mut self.act, &mut self.par_forces);
            let chunks: Vec<[f64; 4]> = work
                .into_par_iter()
                .map(|(q, h, o)| evaluate_chunk::<WITH_STRESS, false>(&k, q, h, o, &mut []))
                .collect();
            let (forces, adj_start, adj) = (&self.par_forces, &self.act.adj_start, &self.act.adj);
            self.disc_sums[..n]
                .par_chunks_mut(DISC_CHUNK)
                .enumerate()
                .for_each(|(c, sums)| gather(sums, c * DISC_CHUNK, forces, adj_start, adj));
            chunks.into_iter().for_each(add);
        } else {
            // One pass: pair forces and their scatter into the disc sums, chunk by chunk (no
            // per-step allocation; the stress adds up the chunks in the same order).
            let (w, disc) = (&mut self.act, &mut self.disc_sums);
            let mut start = 0;
            for &end in &w.chunk_ends {
                let q = PairChunk {
                    grp: &w.grp[start / LANES..end / LANES],
                };
                let h = &mut w.hist[start..end];
                add(evaluate_chunk::<WITH_STRESS, true>(&k, q, h, &mut [], disc));
                start = end;
            }
        }
        acc
    }

    /// [`Self::evaluate`] with the optional physics: on the calling thread, pair forces
    /// scattered into the disc sums in pair order (so independent of the thread count).
    #[inline(never)]
    fn evaluate_physics<const WITH_STRESS: bool>(&mut self, dt_hist: f64) -> [f64; 4] {
        let k = Kinematics {
            hot: &self.hot,
            wr: &self.wr,
            cell: &self.cell,
            lvel: &self.lvel,
            dt: dt_hist,
            nu_c: self.contact.nu_c,
            mu: self.contact.mu(),
        };
        let c = PhysCoeffs::new(
            &self.physics,
            &self.contact,
            self.thickness,
            &self.lvel,
            dt_hist,
        );
        let n = self.particles.len();
        self.disc_sums.clear();
        self.disc_sums.resize(padded_len(n), DiscSum::default());
        self.par_forces.clear();
        let w = &mut self.act;
        physics::evaluate_physics::<WITH_STRESS>(
            physics::mode_of(&self.physics),
            &k,
            &c,
            &PhysDiscs::of(&self.particles),
            &w.grp,
            &w.chunk_ends,
            &mut w.hist,
            &mut w.ph,
            &mut self.disc_sums,
        )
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
        if self.disc_sums.len() != padded_len(n) && !self.act.ph.is_empty() {
            // Fresh from deserialization, with physics: scatter the saved state in pair order.
            let mut sums = vec![DiscSum::default(); padded_len(n)];
            let roll = self.physics.rolling.is_some();
            for (a, &p) in self.act.idx.iter().enumerate() {
                if p == INACTIVE {
                    continue;
                }
                let q = &self.pairs[p as usize];
                let (i, j) = (q.i as usize, q.j as usize);
                let ph = &self.act.ph[a];
                let f = self.pair_force(p as usize);
                let r = &self.particles.r;
                physics::scatter_stored(&mut sums, i, j, [f.fx, f.fy], ph, roll, r[i], r[j]);
            }
            self.disc_sums = sums;
        }
        if self.disc_sums.len() != padded_len(n) {
            // Fresh from deserialization: rebuild the disc sums from the saved pair forces.
            let forces: Vec<PairForce> = self
                .act
                .idx
                .iter()
                .map(|&p| match p {
                    INACTIVE => PairForce::default(),
                    p => self.pair_force(p as usize),
                })
                .collect();
            let mut sums = vec![DiscSum::default(); padded_len(n)];
            gather(
                &mut sums[..n],
                0,
                &forces,
                &self.act.adj_start,
                &self.act.adj,
            );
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
        } else if self.needs_refresh() {
            self.refresh_work_list();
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
        let with_ph = !self.act.ph.is_empty();
        for (k, o) in out.iter_mut().enumerate() {
            let (start, adj) = (&self.act.adj_start, &self.act.adj);
            for &e in &adj[start[k] as usize..start[k + 1] as usize] {
                let f = self.pair_force(self.act.idx[(e & !J_ROLE) as usize] as usize);
                let s = if e & J_ROLE == 0 { 1.0 } else { -1.0 };
                o[0] += s * f.fx;
                o[1] += s * f.fy;
                o[2] += f.ft * self.particles.r[k];
                if with_ph {
                    o[2] += s * self.act.ph[(e & !J_ROLE) as usize].m;
                }
            }
        }
        out
    }

    /// Branch vector `(dx, dy)` (m), unit normal `(nx, ny)` and forces of pair `k` at the current
    /// positions: the same operations as the contact loop on the same inputs (positions, cell,
    /// `kn`, `rsum`, tangential force), so bitwise what the last evaluation produced.
    /// With the optional physics on, the forces are those the last evaluation stored (see
    /// [`physics::stored_force`]).
    fn pair_geometry_force(&self, k: usize) -> ([f64; 4], PairForce) {
        let (g, f) = self.plain_geometry_force(k);
        if self.act.ph.is_empty() {
            return (g, f);
        }
        self.physics_force(k, g)
    }

    /// The stored forces of pair `k` with branch and normal `g` (physics on; out of line).
    #[inline(never)]
    fn physics_force(&self, k: usize, g: [f64; 4]) -> ([f64; 4], PairForce) {
        let q = &self.pairs[k];
        let ph = self.ph_of(k);
        let touch = g[0] * g[0] + g[1] * g[1] < q.rsum * q.rsum;
        let [fx, fy] = physics::stored_force(g[0], g[1], touch, &ph);
        let active = touch || ph.bond != 0.0;
        (
            g,
            PairForce {
                fx,
                fy,
                ft: if active { ph.ft } else { 0.0 },
                fn_: if active { ph.fn_ } else { 0.0 },
            },
        )
    }

    /// [`Self::pair_geometry_force`] of the plain law (physics off).
    #[inline]
    fn plain_geometry_force(&self, k: usize) -> ([f64; 4], PairForce) {
        let q = &self.pairs[k];
        let p = &self.particles;
        let (i, j) = (q.i as usize, q.j as usize);
        pair_state(
            [p.x[i], p.y[i]],
            [p.x[j], p.y[j]],
            self.cell.shift(q.sx, q.sy),
            q.kn,
            q.rsum,
            self.hist_of(k),
        )
    }

    /// Whether pair `k` is a contact: it touches, or (with cohesion) it is bonded.
    fn is_contact(&self, k: usize, f: &PairForce) -> bool {
        if self.act.ph.is_empty() {
            f.fn_ > 0.0
        } else {
            f.fn_ > 0.0 || self.ph_of(k).bond != 0.0
        }
    }

    /// Forces of pair `k` from its last evaluation (see [`Self::pair_geometry_force`]).
    fn pair_force(&self, k: usize) -> PairForce {
        self.pair_geometry_force(k).1
    }

    /// Visit every touching pair in list order.
    pub fn for_each_contact(&self, mut visit: impl FnMut(&ContactView)) {
        let mu = self.contact.mu();
        let with_ph = !self.act.ph.is_empty();
        for (k, q) in self.pairs.iter().enumerate() {
            // One call of `visit` in the loop: a closure used once is inlined into it (with
            // a second call, in a loop of its own for the physics, the callers' closures were
            // called per contact, a few per cent of an update; docs/physics.md).
            let (g, f, ph) = if with_ph {
                match self.physics_contact(k) {
                    Some(c) => c,
                    None => continue,
                }
            } else {
                // Physics off: the plain law, nothing more per contact.
                let (g, f) = self.plain_geometry_force(k);
                if f.fn_ <= 0.0 {
                    continue;
                }
                (g, f, PhysLane::default())
            };
            visit(&contact_view(q, g, &f, mu, &ph));
        }
    }

    /// Geometry, forces and physics state of pair `k` if it is a contact (physics on; out of
    /// line, so that the plain loop compiles as before).
    #[inline(never)]
    fn physics_contact(&self, k: usize) -> Option<([f64; 4], PairForce, PhysLane)> {
        let (g, f) = self.pair_geometry_force(k);
        self.is_contact(k, &f).then(|| (g, f, self.ph_of(k)))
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

    /// Elastic energy stored in the contact springs, `Σ fn²/(2kn) + ft²/(2kt)` (J), plus
    /// `M²/(2kr)` of the rolling springs. With dashpots the forces include the dashpot part,
    /// so this is the springs' energy only when the relative motion is at rest.
    pub fn elastic_energy(&self) -> f64 {
        let nu = self.contact.nu_c;
        let c0 = PhysCoeffs::new(
            &self.physics,
            &self.contact,
            self.thickness,
            &self.lvel,
            0.0,
        );
        let mut e = 0.0;
        self.for_each_contact(|c| {
            e += 0.5 * c.fn_ * c.fn_ / c.kn;
            if nu > 0.0 {
                e += 0.5 * c.ft * c.ft / (nu * c.kn);
            }
            if c.m_roll != 0.0 {
                e += 0.5 * c.m_roll * c.m_roll / c0.roll_stiffness(c.kn);
            }
        });
        e
    }
}

/// The view of touching pair `q` with branch `g` (`[dx, dy, ..]`, m), force `f` and physics state
/// `ph` (the default lane when the physics is off: no rolling moment, no bond).
#[inline]
fn contact_view(q: &Pair, g: [f64; 4], f: &PairForce, mu: f64, ph: &PhysLane) -> ContactView {
    let (dx, dy) = (g[0], g[1]);
    let d = (dx * dx + dy * dy).sqrt();
    ContactView {
        i: q.i as usize,
        j: q.j as usize,
        d: [dx, dy],
        n: [dx / d, dy / d],
        fn_: f.fn_,
        ft: f.ft,
        f: [f.fx, f.fy],
        kn: q.kn,
        sliding: ph.bond == 0.0 && f.ft.abs() >= mu * f.fn_ * (1.0 - 1e-12),
        m_roll: ph.m,
        bonded: ph.bond != 0.0,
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
    sums: &'a [DiscSum],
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

/// Split the working list and the force array of the parallel path into
/// its work chunks.
fn split_chunks<'a>(
    w: &'a mut WorkList,
    mut forces: &'a mut [PairForce],
) -> Vec<(PairChunk<'a>, &'a mut [f64], &'a mut [PairForce])> {
    let mut out = Vec::with_capacity(w.chunk_ends.len());
    let mut start = 0;
    let mut hist = &mut w.hist[..];
    for &end in &w.chunk_ends {
        let len = end - start;
        let (h, h_rest) = std::mem::take(&mut hist).split_at_mut(len);
        let f_len = len.min(forces.len());
        let (f, f_rest) = std::mem::take(&mut forces).split_at_mut(f_len);
        let q = PairChunk {
            grp: &w.grp[start / LANES..end / LANES],
        };
        out.push((q, h, f));
        hist = h_rest;
        forces = f_rest;
        start = end;
    }
    out
}

/// Sum the pair forces of discs `base..base + sums.len()` as the serial scatter does: from
/// zero, in pair order, `+f` for the pairs where the disc is first (`i`) and `−f` (same `ft`)
/// where it is second (`j`). Bitwise the same sums.
fn gather(sums: &mut [DiscSum], base: usize, forces: &[PairForce], adj_start: &[u32], adj: &[u32]) {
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
        *s = DiscSum(acc);
    }
}

/// Set every per-disc sum to zero, with the widest stores the CPU has (the generic loop the
/// compiler emits for the baseline instruction set is several times slower).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx512cd+avx2+bmi1+bmi2+lzcnt+popcnt",
    "x86_64+avx2"
))]
fn zero_sums(sums: &mut [DiscSum]) {
    for s in sums.iter_mut() {
        *s = DiscSum::default();
    }
}

/// Sign of `v` (`+0` for `±0` and NaN), branch-free: `1.0` masked by `v > 0` minus `1.0`
/// masked by `v < 0`, so each lane is two compares, two ANDs and a subtraction (converting the
/// compare results to floats, as `(v > 0) as i32 as f64` does, costs shuffles and conversions in
/// the AVX2 build of the disc update). The same values as that form, bit for bit.
#[inline(always)]
fn sign(v: f64) -> f64 {
    masked(1.0, v > 0.0) - masked(1.0, v < 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_is_the_float_of_the_two_compares() {
        let values = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::MIN_POSITIVE / 4.0,
            -f64::MIN_POSITIVE / 4.0,
            f64::MAX,
            -f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            3.7e-12,
            -2.5e8,
        ];
        for v in values {
            let reference = (v > 0.0) as i32 as f64 - (v < 0.0) as i32 as f64;
            assert_eq!(sign(v).to_bits(), reference.to_bits(), "sign({v})");
        }
    }

    #[test]
    fn disc_update_reports_the_largest_speed_and_flags_non_finite_motion() {
        let coeffs = StepCoeffs {
            m: [1.0, 0.0, 0.0, 1.0],
            spin: 0.0,
            alpha: 0.0,
            dt: 1e-3,
        };
        let run = |vx: Vec<f64>, om: Vec<f64>| {
            let n = vx.len();
            let (mut x, mut y, mut vy) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            let (mut vx, mut om) = (vx, om);
            let (r, inv_m, inv_i) = (vec![1e-3; n], vec![1.0; n], vec![1.0; n]);
            let sums = vec![DiscSum::default(); n];
            let (mut hot, mut wr) = (vec![HotDisc::default(); n], vec![0.0; n]);
            advance_discs(
                &coeffs,
                DiscChunk {
                    x: &mut x,
                    y: &mut y,
                    vx: &mut vx,
                    vy: &mut vy,
                    om: &mut om,
                    r: &r,
                    inv_m: &inv_m,
                    inv_i: &inv_i,
                    sums: &sums,
                    hot: &mut hot,
                    wr: &mut wr,
                },
            )
        };
        // Nine discs: the vector body and the remainder both take part.
        let speeds = vec![0.5, -3.0, 1.0, 0.0, 2.0, -0.25, 1.5, -2.0, 0.1];
        assert_eq!(run(speeds.clone(), vec![0.0; 9]), 9.0);
        let mut bad = speeds.clone();
        bad[8] = f64::NAN;
        assert!(run(bad, vec![0.0; 9]).is_nan());
        let mut spin = vec![0.0; 9];
        spin[2] = f64::INFINITY;
        assert!(run(speeds, spin).is_nan());
    }

    fn small_rve() -> Assembly {
        let mut scene = crate::rve::RveScene::default();
        scene.particles.count = 150;
        crate::rve::generate(&scene, &mut |_, _| {}).unwrap().0
    }

    /// Compress `a` along y for `steps` steps and return the stress of every step; with
    /// `margin`, refill the working list with that margin (m) before every step.
    fn compress(a: &mut Assembly, steps: usize, margin: Option<f64>) -> Vec<[u64; 4]> {
        let rate = Mat2::new(1.0, 0.0, 0.0, 1.0 - 2e-5);
        let mut h = a.cell.h;
        let mut out = Vec::new();
        for _ in 0..steps {
            if let Some(m) = margin {
                let hist: Vec<f64> = (0..a.pairs.len()).map(|p| a.hist_of(p)).collect();
                a.set_work_list_with(&hist, &[], m);
            }
            h = rate * h;
            out.push(a.step_with_stress(&h).unwrap().map(f64::to_bits));
        }
        out
    }

    #[test]
    fn results_do_not_depend_on_the_working_list() {
        let base = small_rve();
        let (mut a, mut b, mut c) = (base.clone(), base.clone(), base.clone());
        let steps = 600;
        let sa = compress(&mut a, steps, None);
        // Refilled before every step, and with every pair of the Verlet list in it.
        let sb = compress(&mut b, steps, Some(ACTIVE_MARGIN * base.skin));
        let sc = compress(&mut c, steps, Some(f64::INFINITY));
        assert!(a.contact_count() > 100);
        assert!(
            a.act.len() < a.pairs.len() && c.act.len() == c.pairs.len(),
            "working list {} of {} pairs",
            a.act.len(),
            a.pairs.len()
        );
        assert!(sa == sb && sa == sc, "stress differs");
        for m in [&b, &c] {
            for k in 0..a.particles.len() {
                assert_eq!(a.particles.x[k].to_bits(), m.particles.x[k].to_bits());
                assert_eq!(a.particles.vy[k].to_bits(), m.particles.vy[k].to_bits());
                assert_eq!(
                    a.particles.omega[k].to_bits(),
                    m.particles.omega[k].to_bits()
                );
            }
        }
        // Every pair that touches (from the geometry alone) is worked on.
        for k in 0..a.pairs.len() {
            if a.pair_force(k).fn_ > 0.0 {
                assert_ne!(a.active_of[k], INACTIVE, "touching pair {k} left out");
            }
        }
    }

    /// The saved states of `src/dem/assembly/fixtures` (40 discs, compressed 50 steps; the second with all
    /// three optional physics parts on for 50 more steps), as written by the engine when they
    /// were made: `GM_BLESS=1` writes them again from this engine.
    fn fixture_states() -> Vec<(&'static str, Assembly)> {
        let mut scene = crate::rve::RveScene::default();
        scene.particles.count = 40;
        let (mut a, _) = crate::rve::generate(&scene, &mut |_, _| {}).unwrap();
        compress(&mut a, 50, None);
        let mut b = a.clone();
        b.set_physics(PhysicsParams {
            rolling: Some(super::super::params::RollingParams {
                beta: 1.0,
                eta: 0.3,
            }),
            viscous: Some(super::super::params::ViscousParams {
                normal: 0.1,
                shear: 0.1,
            }),
            cohesion: Some(super::super::params::CohesionParams {
                normal_strength: 2e5,
                shear_strength: 2e5,
            }),
        })
        .unwrap();
        compress(&mut b, 50, None);
        vec![("off", a), ("physics", b)]
    }

    /// A state saved by an earlier build loads and saves again byte for byte (postcard, the
    /// format of `gm_point_save`, and JSON, the packing files): the saved form is a format.
    #[test]
    fn saved_states_load_and_save_again_byte_identically() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/dem/assembly/fixtures");
        if std::env::var_os("GM_BLESS").is_some() {
            std::fs::create_dir_all(&dir).unwrap();
            for (name, a) in fixture_states() {
                std::fs::write(
                    dir.join(format!("{name}.postcard")),
                    postcard::to_stdvec(&a).unwrap(),
                )
                .unwrap();
                std::fs::write(
                    dir.join(format!("{name}.json")),
                    serde_json::to_vec(&a).unwrap(),
                )
                .unwrap();
            }
        }
        for name in ["off", "physics"] {
            let bytes = std::fs::read(dir.join(format!("{name}.postcard"))).unwrap();
            let a: Assembly = postcard::from_bytes(&bytes).unwrap();
            assert_eq!(name == "off", a.physics().is_off(), "{name}");
            assert!(
                postcard::to_stdvec(&a).unwrap() == bytes,
                "{name}.postcard saved differently"
            );
            let json = std::fs::read(dir.join(format!("{name}.json"))).unwrap();
            let b: Assembly = serde_json::from_slice(&json).unwrap();
            assert!(
                serde_json::to_vec(&b).unwrap() == json,
                "{name}.json saved differently"
            );
            // Both forms hold the same state, and it steps on.
            assert!(
                postcard::to_stdvec(&b).unwrap() == bytes,
                "{name}: JSON and postcard differ"
            );
            let mut c = a.clone();
            let h = c.cell.h;
            c.step(&h).unwrap();
        }
    }

    #[test]
    fn loaded_state_that_fails_its_check_is_refused() {
        let a = small_rve();
        let json = serde_json::to_value(&a).unwrap();
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v = json.clone();
            f(&mut v);
            v
        };
        let n = a.particles.len();
        let bad = [
            edit(&|v| v["pairs"][0]["j"] = serde_json::json!(n + 5)),
            edit(&|v| {
                v["hist"].as_array_mut().unwrap().pop();
            }),
            edit(&|v| {
                v["particles"]["x"].as_array_mut().unwrap().pop();
            }),
            edit(&|v| {
                v["particles"]["r"]
                    .as_array_mut()
                    .unwrap()
                    .push(serde_json::json!(1e-3));
            }),
            edit(&|v| v["particles"]["inv_m"][3] = serde_json::json!(-1.0)),
            edit(&|v| v["cell"]["h"] = serde_json::json!([0.0, 0.0, 0.0, 0.0])),
            edit(&|v| v["dt"] = serde_json::json!(0.0)),
            edit(&|v| v["adj_start"][1] = serde_json::json!(u32::MAX)),
            edit(&|v| v["chunk_ends"] = serde_json::json!([1])),
            edit(&|v| v["pairs"][1] = v["pairs"][0].clone()),
        ];
        for (k, v) in bad.into_iter().enumerate() {
            let e = serde_json::from_value::<Assembly>(v).unwrap_err();
            assert!(e.to_string().contains("RVE state"), "case {k}: {e}");
        }
        // The intact state loads and continues.
        let mut b: Assembly = serde_json::from_value(json).unwrap();
        assert_eq!(b.contact_count(), a.contact_count());
        let h = b.cell.h;
        b.step(&h).unwrap();
    }
}
