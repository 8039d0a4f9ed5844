//! The saved form of an [`Assembly`]: the wire struct, its (de)serialization, the optional
//! physics block of the saved `hist`, and the checks of a decoded state.
//!
//! What is saved is the assembly's state: every field but the working list (`active_of`, `act`,
//! refilled on loading from the saved history), the step's `scratch` buffers (empty after
//! loading) and the run settings `threads` and `parallel_min_pairs`. The (de)serialization is
//! written by hand, not derived, because three of the saved arrays are views the assembly does
//! not hold in that form: `hist` is per pair of the Verlet list while the live tangential
//! history (and the physics state) sits in the working list's lanes, updated in place by the
//! contact kernel; `forces` is derived from the geometry; the Verlet-list adjacency
//! (`adj_start`, `adj`) is only written for readers of the file. A derive over the state would
//! need them stored in Verlet order — a conversion per step or per save, which is this code.
//! The saved bytes are a format: `saved_states_load_and_save_again_byte_identically` checks
//! them against states written by an earlier build (`fixtures/`).

use super::work_list::{adjacency, WorkList, J_ROLE};
use super::{Assembly, Scratch, PARALLEL_MIN_PAIRS};
use crate::dem::cell::PeriodicCell;
use crate::dem::contact::PairForce;
use crate::dem::neighbours::Pair;
use crate::dem::params::{ContactParams, IntegrationParams, PhysicsParams};
use crate::dem::particles::Particles;
use crate::dem::physics::{self, PhysLane};
use crate::math::Mat2;
use serde::{Deserialize, Serialize};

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
            chunk_ends: w.chunk_ends,
            scratch: Scratch::default(),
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

/// First value of the physics block of a saved `hist` (an unlikely tangential force, N), then
/// the block's format version.
pub(super) const PHYSICS_MARK: f64 = -1.0e300;
pub(super) const PHYSICS_VERSION: f64 = 1.0;
/// Values of the block before the per-pair state: mark, version, parameters.
pub(super) const PHYSICS_HEAD: usize = 9;

/// Append the physics block to the saved tangential forces `hist` (see [`AssemblyWire`]).
pub(super) fn encode_physics(p: &PhysicsParams, ph: &[PhysLane], hist: &mut Vec<f64>) {
    let mode = physics::mode_of(p) as f64;
    hist.extend([PHYSICS_MARK, PHYSICS_VERSION, mode]);
    hist.extend(p.coefficients());
    hist.extend(ph.iter().flat_map(|l| [l.fn_, l.ft, l.m, l.bond]));
}

/// Split a saved `hist` of `m` pairs into the tangential forces (left in `hist`) and the
/// physics (off, no lanes, when `hist` holds only the forces).
pub(super) fn decode_physics(
    hist: &mut Vec<f64>,
    m: usize,
) -> Result<(PhysicsParams, Vec<PhysLane>), String> {
    use crate::dem::params::{CohesionParams, RollingParams, ViscousParams};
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

impl Assembly {
    /// Check a Verlet list that did not come from [`build_pairs`] (deserialized) with its
    /// saved history and adjacency: disc arrays of one length, disc indices in range, shifts
    /// in `{−1, 0, 1}²`, per-pair arrays and adjacency of matching lengths.
    /// Internal consistency of a decoded state, before anything indexes with it: array
    /// lengths, disc indices and image shifts of the Verlet list (sorted, within the discs),
    /// work chunks, saved adjacency, finite values, positive masses, radii and cell. The
    /// message names the first failure.
    pub(super) fn check_loaded(
        &self,
        hist: &[f64],
        adj_start: &[u32],
        adj: &[u32],
    ) -> Result<(), String> {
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
}
