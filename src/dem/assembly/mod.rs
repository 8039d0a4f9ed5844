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
//!
//! Layout: this file holds the [`Assembly`] and its public API with the step that calls the
//! stages in order; `work_list` the working list, its refill and the Verlet-list rebuild;
//! `integrate` the disc update; `evaluate` the force evaluation into the per-disc sums;
//! `readout` the contacts, pair forces, stress and energy as read by homogenization and output;
//! `wire` the saved form and the checks of a loaded state.

mod evaluate;
mod integrate;
mod readout;
mod wire;
mod work_list;

pub use readout::{geometry_passes, ContactView, Readout};
pub use wire::take_load_refusal;

use self::evaluate::gather;
use self::work_list::{WorkList, INACTIVE};
use crate::dem::cell::PeriodicCell;
use crate::dem::contact::{pack_hot, padded_len, DiscSum, HotDisc, PairForce};
use crate::dem::neighbours::Pair;
use crate::dem::params::{ContactParams, IntegrationParams, PhysicsParams};
use crate::dem::particles::Particles;
use crate::dem::physics::{self, PhysLane};
use crate::error::{GmError, GmResult};
use crate::math::Mat2;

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
    /// End index of each work chunk of the Verlet list; chunks hold about `PAIR_CHUNK` pairs
    /// and never split the pairs of one first disc `i`.
    chunk_ends: Vec<usize>,
    /// The step's buffers, derived from the state above (never saved; empty after loading).
    scratch: Scratch,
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

/// The buffers of the step, kept between steps so that it allocates nothing: all derived from
/// the assembly's state (positions, velocities, the working list's forces), never saved, empty
/// after loading (the first step rebuilds them).
#[derive(Debug, Default)]
struct Scratch {
    /// The forces of every working pair: the parallel path's, for the per-disc gather, and a
    /// read-out step's ([`Assembly::step_and_read`]), for the [`Readout`].
    par_forces: Vec<PairForce>,
    /// Per-disc sums of the current pair forces `(Σfx, Σfy, Σft, Σfn)` (N), in adjacency
    /// order, [`padded_len`] long (a gather over the pair forces rebuilds it bitwise).
    disc_sums: Vec<DiscSum>,
    /// Packed copy of the disc kinematics for the contact loop.
    hot: Vec<HotDisc>,
    /// `ω·r` of every disc (m/s), for the contact loop.
    wr: Vec<f64>,
}

/// A clone keeps only the disc sums, which the next step integrates: the packed copy is
/// rewritten by every step before the force evaluation reads it, and the pair forces by every
/// evaluation that needs them (a [`Readout`] borrows the assembly it reads, so a clone never
/// has one). Cloning a state (a warm start, a commit) then copies no buffer it does not need.
impl Clone for Scratch {
    fn clone(&self) -> Self {
        Scratch {
            par_forces: Vec::new(),
            disc_sums: self.disc_sums.clone(),
            hot: Vec::new(),
            wr: Vec::new(),
        }
    }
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
            chunk_ends: Vec::new(),
            scratch: Scratch::default(),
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
    /// history and adjacency, the pair forces of the parallel path or of a read-out step
    /// (empty on one thread until a read-out, and in a clone). The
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
            + self.scratch.par_forces.capacity() * std::mem::size_of::<PairForce>()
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

    /// One DEM step that ends with the cell matrix `h_new`. Errors if the motion became
    /// non-finite or the cell got too small for its discs.
    pub fn step(&mut self, h_new: &Mat2) -> GmResult<()> {
        self.step_impl::<false, false>(h_new).map(|_| ())
    }

    /// As [`Self::step`], and return the Love stress after the step (Pa, tension positive,
    /// tensor `[xx, xy, yx, yy]`).
    pub fn step_with_stress(&mut self, h_new: &Mat2) -> GmResult<[f64; 4]> {
        let acc = self.step_impl::<true, false>(h_new)?;
        let s = 1.0 / (self.cell.area() * self.thickness);
        Ok([acc[0] * s, acc[1] * s, acc[2] * s, acc[3] * s])
    }

    /// As [`Self::step`], and read the new state's contacts from this step's own force
    /// evaluation (no second pass over the geometry): see [`Readout`]. The read-out borrows
    /// the assembly, so nothing changes the state while it is read.
    pub fn step_and_read(&mut self, h_new: &Mat2) -> GmResult<Readout<'_>> {
        self.step_impl::<false, true>(h_new)?;
        Ok(Readout {
            a: self,
            stored: self.act.ph.is_empty(),
        })
    }

    /// The read-out of the current state by passes over the geometry (what [`Readout`] gives
    /// after a step, bitwise, at the cost of recomputing every pair).
    pub fn readout(&self) -> Readout<'_> {
        Readout {
            a: self,
            stored: false,
        }
    }

    fn step_impl<const WITH_STRESS: bool, const STORE: bool>(
        &mut self,
        h_new: &Mat2,
    ) -> GmResult<[f64; 4]> {
        let n = self.particles.len();
        if self.scratch.disc_sums.len() != padded_len(n) && !self.act.ph.is_empty() {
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
            self.scratch.disc_sums = sums;
        }
        if self.scratch.disc_sums.len() != padded_len(n) {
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
            self.scratch.disc_sums = sums;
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
            pack_hot(&self.particles, &mut self.scratch.hot, &mut self.scratch.wr);
        } else if self.needs_refresh() {
            self.refresh_work_list();
        }
        let acc = self.evaluate::<WITH_STRESS, STORE>(dt);
        self.steps += 1;
        Ok(acc)
    }
}

#[cfg(test)]
mod tests {
    use super::integrate::{advance_discs, sign, DiscChunk, StepCoeffs};
    use super::work_list::ACTIVE_MARGIN;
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
