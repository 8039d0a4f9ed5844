//! The working list (the pairs of the Verlet list that may touch before its next refresh, in
//! records of `LANES` pairs), its refill and the Verlet-list rebuild.

use super::{Assembly, PAIR_CHUNK};
use crate::dem::contact::{shift_code, PairChunk, PairForce, PairGroup, LANES};
use crate::dem::neighbours::{build_pairs, wrap_into_cell, Pair};
use crate::dem::physics::PhysLane;
use crate::error::GmResult;
use crate::math::Mat2;
use std::collections::HashMap;

/// Margin of the working list as a fraction of the Verlet skin: a pair of the Verlet list is
/// worked on while its gap is below `ACTIVE_MARGIN · skin` (or it carries history); the working
/// list is refreshed before motion could close that gap. A smaller margin means fewer pairs in
/// the contact loop and more refills (the choice is measured in docs/log/performance-log.md);
/// the results do not depend on it.
pub(super) const ACTIVE_MARGIN: f64 = 0.1;
/// The working list is refreshed once the motion bound reaches this fraction of its margin
/// (slack for round-off and the second-order terms the bound leaves out).
pub(super) const ACTIVE_SLACK: f64 = 0.9;

/// Marks a pair of the Verlet list that is not in the working list.
pub(super) const INACTIVE: u32 = u32::MAX;

/// The working list: the pairs of the Verlet list whose gap is below the margin (or that carry
/// tangential history), in list order, in records of [`LANES`] pairs for the contact loop. The
/// pairs left out do not touch until the next refresh, so their forces and history are exactly zero
/// and leaving them out of every sum changes no bit of it: results do not depend on when the
/// list was refreshed.
#[derive(Clone, Debug, Default)]
pub(super) struct WorkList {
    /// Discs, image shift, `kn` and `rsum` of the pairs in groups of [`LANES`] (see
    /// [`PairGroup`]). Every work chunk starts a new group; the lanes left over at the end of a
    /// chunk are padding (all zero: no contact, no force, no history).
    pub(super) grp: Vec<PairGroup>,
    /// Tangential force (N) of each lane of `grp` (0 for padding): the contact history, and
    /// with the geometry everything the other readers of the pair forces need (see
    /// [`Assembly::pair_force`]).
    pub(super) hist: Vec<f64>,
    /// Index in the Verlet list of each lane of `grp` (`INACTIVE` for padding).
    pub(super) idx: Vec<u32>,
    /// State of the optional physics of each lane (empty when the physics is off).
    pub(super) ph: Vec<PhysLane>,
    /// End of each work chunk (in lanes, a multiple of [`LANES`]): the working pairs of the
    /// Verlet list's chunk (fixed chunks, so the stress sums do not depend on the working list).
    pub(super) chunk_ends: Vec<usize>,
    /// For disc `k`, `adj[adj_start[k]..adj_start[k+1]]` lists its working pairs; the top bit
    /// marks the pairs where it is the second disc `j`.
    pub(super) adj_start: Vec<u32>,
    pub(super) adj: Vec<u32>,
    /// Inverse cell matrix and displacement bound (m) at the last refresh.
    pub(super) h_inv: Mat2,
    pub(super) disp0: f64,
}

impl WorkList {
    /// Number of working pairs (padding not counted).
    #[cfg(test)]
    pub(super) fn len(&self) -> usize {
        self.idx.iter().filter(|&&k| k != INACTIVE).count()
    }

    pub(super) fn heap_bytes(&self) -> usize {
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
pub(super) fn adjacency(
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

pub(super) const J_ROLE: u32 = 1 << 31;

impl Assembly {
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
        self.scratch.par_forces.clear();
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
    pub(super) fn hist_of(&self, p: usize) -> f64 {
        match self.active_of.get(p) {
            Some(&a) if a != INACTIVE => self.act.hist[a as usize],
            _ => 0.0,
        }
    }

    /// Physics state of pair `p` of the Verlet list (zero when the physics is off).
    pub(super) fn ph_of(&self, p: usize) -> PhysLane {
        match self.active_of.get(p) {
            Some(&a) if a != INACTIVE && !self.act.ph.is_empty() => self.act.ph[a as usize],
            _ => PhysLane::default(),
        }
    }

    /// Refill the working list from the Verlet list at the current positions, with `hist` the
    /// tangential force of every pair of the Verlet list and `ph` their physics state (empty
    /// when the physics is off): the pairs whose gap is below the margin
    /// `ACTIVE_MARGIN · skin` or whose history is not zero.
    pub(super) fn set_work_list(&mut self, hist: &[f64], ph: &[PhysLane]) {
        self.set_work_list_with(hist, ph, ACTIVE_MARGIN * self.skin);
    }

    /// [`Self::set_work_list`] with the margin `margin` (m; [`Self::needs_refresh`] assumes
    /// `ACTIVE_MARGIN · skin`, a larger one is always safe).
    pub(super) fn set_work_list_with(&mut self, hist: &[f64], ph: &[PhysLane], margin: f64) {
        if ph.is_empty() {
            self.fill_work_list::<false>(hist, ph, margin);
        } else {
            self.fill_work_list::<true>(hist, ph, margin);
        }
    }

    /// [`Self::set_work_list_with`] for physics off (`WITH_PH = false`, `ph` empty: the refill
    /// compiles without a physics test per pair) or on (`ph` as long as `hist`).
    pub(super) fn fill_work_list<const WITH_PH: bool>(
        &mut self,
        hist: &[f64],
        ph: &[PhysLane],
        margin: f64,
    ) {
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
        self.scratch.par_forces.clear();
    }

    /// Refill the working list at the current positions, keeping the history.
    pub(super) fn refresh_work_list(&mut self) {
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
    pub(super) fn needs_refresh(&self) -> bool {
        let m = self.cell.h * self.act.h_inv - Mat2::identity();
        2.0 * (self.disp_bound - self.act.disp0) + m.norm() * (self.reach + self.skin)
            >= ACTIVE_SLACK * ACTIVE_MARGIN * self.skin
    }

    pub(super) fn needs_rebuild(&self) -> bool {
        let m = self.cell.h * self.h_build_inv - Mat2::identity();
        2.0 * self.disp_bound + m.norm() * self.reach >= self.skin
    }
}

/// Split the working list and the force array of the parallel path into
/// its work chunks.
pub(super) fn split_chunks<'a>(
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
