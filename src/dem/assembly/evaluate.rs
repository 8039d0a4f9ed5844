//! Force evaluation: the plain kernel over the working list (serial scatter or parallel
//! gather) or the optional physics kernel, into the per-disc sums.

use super::work_list::{split_chunks, J_ROLE};
use super::{Assembly, DISC_CHUNK};
use crate::dem::contact::{
    evaluate_chunk, pack_hot, padded_len, DiscSum, Kinematics, PairChunk, PairForce, LANES,
};
use crate::dem::physics::{self, PhysCoeffs, PhysDiscs};
use rayon::prelude::*;

impl Assembly {
    /// Re-evaluate contact forces at the current positions, advancing tangential history by
    /// the relative motion over `dt_hist` seconds (0: no history change).
    pub fn evaluate_forces(&mut self, dt_hist: f64) -> [f64; 4] {
        // The discs may have been moved from outside the step: refill the working list.
        self.refresh_work_list();
        pack_hot(&self.particles, &mut self.scratch.hot, &mut self.scratch.wr);
        self.evaluate::<true, false>(dt_hist)
    }

    /// Evaluate forces from the packed copy `hot`, which must match the disc arrays. With
    /// `STORE` (or on the parallel path) every working lane's forces are left in
    /// `scratch.par_forces` for a read-out of the new state ([`super::Readout`]); the physics
    /// kernel ignores `STORE` (its read-outs recompute the geometry).
    pub(super) fn evaluate<const WITH_STRESS: bool, const STORE: bool>(
        &mut self,
        dt_hist: f64,
    ) -> [f64; 4] {
        // The optional physics: chosen here, once per evaluation.
        if !self.act.ph.is_empty() {
            return self.evaluate_physics::<WITH_STRESS>(dt_hist);
        }
        let k = Kinematics {
            hot: &self.scratch.hot,
            wr: &self.scratch.wr,
            cell: &self.cell,
            lvel: &self.lvel,
            dt: dt_hist,
            nu_c: self.contact.nu_c,
            mu: self.contact.mu(),
        };
        let parallel = self.threads > 1 && self.pairs.len() >= self.parallel_min_pairs;
        let n = self.particles.len();
        if self.scratch.disc_sums.len() == padded_len(n) {
            zero_sums(&mut self.scratch.disc_sums);
        } else {
            self.scratch.disc_sums.clear();
            self.scratch
                .disc_sums
                .resize(padded_len(n), DiscSum::default());
        }
        // Only the parallel path (for its gather) and a storing evaluation write the pair
        // forces; they overwrite every entry, so the array is only resized (not cleared every
        // step).
        if parallel || STORE {
            self.scratch
                .par_forces
                .resize(self.act.hist.len(), PairForce::default());
        } else {
            self.scratch.par_forces.clear();
        }
        let mut acc = [0.0; 4];
        let mut add = |c: [f64; 4]| {
            for m in 0..4 {
                acc[m] += c[m];
            }
        };
        if parallel {
            // Pair forces in parallel, then each disc gathers its pairs in pair order.
            let work = split_chunks(&mut self.act, &mut self.scratch.par_forces);
            let chunks: Vec<[f64; 4]> = work
                .into_par_iter()
                .map(|(q, h, o)| evaluate_chunk::<WITH_STRESS, false, false>(&k, q, h, o, &mut []))
                .collect();
            let (forces, adj_start, adj) =
                (&self.scratch.par_forces, &self.act.adj_start, &self.act.adj);
            self.scratch.disc_sums[..n]
                .par_chunks_mut(DISC_CHUNK)
                .enumerate()
                .for_each(|(c, sums)| gather(sums, c * DISC_CHUNK, forces, adj_start, adj));
            chunks.into_iter().for_each(add);
        } else {
            // One pass: pair forces and their scatter into the disc sums, chunk by chunk (no
            // per-step allocation; the stress adds up the chunks in the same order).
            let (w, disc) = (&mut self.act, &mut self.scratch.disc_sums);
            let forces = &mut self.scratch.par_forces;
            let mut start = 0;
            for &end in &w.chunk_ends {
                let q = PairChunk {
                    grp: &w.grp[start / LANES..end / LANES],
                };
                let h = &mut w.hist[start..end];
                add(if STORE {
                    let o = &mut forces[start..end];
                    evaluate_chunk::<WITH_STRESS, true, true>(&k, q, h, o, disc)
                } else {
                    evaluate_chunk::<WITH_STRESS, true, false>(&k, q, h, &mut [], disc)
                });
                start = end;
            }
        }
        acc
    }

    /// [`Self::evaluate`] with the optional physics: on the calling thread, pair forces
    /// scattered into the disc sums in pair order (so independent of the thread count).
    #[inline(never)]
    pub(super) fn evaluate_physics<const WITH_STRESS: bool>(&mut self, dt_hist: f64) -> [f64; 4] {
        let k = Kinematics {
            hot: &self.scratch.hot,
            wr: &self.scratch.wr,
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
        self.scratch.disc_sums.clear();
        self.scratch
            .disc_sums
            .resize(padded_len(n), DiscSum::default());
        self.scratch.par_forces.clear();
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
            &mut self.scratch.disc_sums,
        )
    }
}

/// Sum the pair forces of discs `base..base + sums.len()` as the serial scatter does: from
/// zero, in pair order, `+f` for the pairs where the disc is first (`i`) and `−f` (same `ft`)
/// where it is second (`j`). Bitwise the same sums.
pub(super) fn gather(
    sums: &mut [DiscSum],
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
        *s = DiscSum(acc);
    }
}

/// Set every per-disc sum to zero, with the widest stores the CPU has (the generic loop the
/// compiler emits for the baseline instruction set is several times slower).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx512cd+avx2+bmi1+bmi2+lzcnt+popcnt",
    "x86_64+avx2"
))]
pub(super) fn zero_sums(sums: &mut [DiscSum]) {
    for s in sums.iter_mut() {
        *s = DiscSum::default();
    }
}
