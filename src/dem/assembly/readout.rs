//! Read-outs: contacts as seen by homogenization and output, pair forces, stress, energy.

use super::work_list::J_ROLE;
use super::Assembly;
use crate::dem::contact::{pair_state, relative, shift_table, PairForce, LANES};
use crate::dem::neighbours::Pair;
use crate::dem::physics::{self, PhysCoeffs, PhysLane};
use crate::math::Voigt;

thread_local! {
    /// Passes over the Verlet list's geometry ([`Assembly::for_each_contact`],
    /// [`Assembly::net_forces`]) run on this thread.
    static GEOMETRY_PASSES: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many read-out passes over the geometry of every Verlet pair
/// ([`Assembly::for_each_contact`], [`Assembly::net_forces`]) ran on the calling thread so
/// far: a counter for tests of what an update computes (docs/engine.md, "What an update
/// computes"). A [`Readout`] from the step runs none.
pub fn geometry_passes() -> u64 {
    GEOMETRY_PASSES.with(|c| c.get())
}

fn count_pass() {
    GEOMETRY_PASSES.with(|c| c.set(c.get() + 1));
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

/// The contacts and per-disc net forces of an assembly's current state, for read-outs
/// (homogenization, the relaxation's unbalanced-force check). Made by
/// [`Assembly::step_and_read`], it reads them from the force evaluation of the step that made
/// the state: the pair forces that evaluation stored and the disc sums the next step's
/// integration uses, with no second pass over the geometry. Made by [`Assembly::readout`] (or
/// by `step_and_read` with the optional physics on), it recomputes them as
/// [`Assembly::for_each_contact`] and [`Assembly::net_forces`] do.
///
/// Either way the values are bitwise the same: the stored forces are those the geometry gives
/// (see [`Assembly::pair_geometry_force`]), the working list holds every touching pair in the
/// order of the Verlet list, and the disc sums add each disc's pair forces in that order from
/// zero, the pairs that do not touch adding exact zeros (tested in `tests::readout_*`). It
/// borrows the assembly, so the state cannot change while it is read.
pub struct Readout<'a> {
    pub(super) a: &'a Assembly,
    /// The step's stored pair forces and disc sums are valid (physics off).
    pub(super) stored: bool,
}

impl Readout<'_> {
    /// The assembly read.
    pub fn assembly(&self) -> &Assembly {
        self.a
    }

    /// Whether the values come from the step's own evaluation (else from passes).
    pub fn from_step(&self) -> bool {
        self.stored
    }

    /// Visit every touching pair in list order: bitwise the views of
    /// [`Assembly::for_each_contact`].
    pub fn for_each_contact(&self, mut visit: impl FnMut(&ContactView)) {
        if !self.stored {
            return self.a.for_each_contact(visit);
        }
        let a = self.a;
        let mu = a.contact.mu();
        let shifts = &shift_table(&a.cell).0;
        let (hot, forces) = (&a.scratch.hot, &a.scratch.par_forces);
        let none = PhysLane::default();
        for (g, p) in a.act.grp.iter().enumerate() {
            let f = &forces[g * LANES..(g + 1) * LANES];
            for l in 0..LANES {
                // As `for_each_contact`: a pair that does not touch has `fn = 0`.
                if f[l].fn_ <= 0.0 {
                    continue;
                }
                let (i, j) = (p.i[l] as usize, p.j[l] as usize);
                let g = relative(&hot[i], &hot[j], &shifts[p.code[l] as usize & 15]);
                visit(&view_of(i, j, p.kn[l], g, &f[l], mu, &none));
            }
        }
    }

    /// Mean |net contact force| over the discs (N): bitwise the mean of the first two entries
    /// of [`Assembly::net_forces`]' (`|(Σfx, Σfy)|` of every disc, rattlers included, summed in
    /// disc order and divided by the number of discs).
    pub fn mean_net_force(&self) -> f64 {
        let n = self.a.particles.len();
        let mean = |it: &mut dyn Iterator<Item = [f64; 2]>| {
            it.map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt()).sum::<f64>() / n as f64
        };
        if self.stored {
            mean(
                &mut self.a.scratch.disc_sums[..n]
                    .iter()
                    .map(|s| [s.0[0], s.0[1]]),
            )
        } else {
            mean(&mut self.a.net_forces().into_iter().map(|f| [f[0], f[1]]))
        }
    }
}

impl Assembly {
    /// Net contact force and torque on every disc (N, N·m), in disc order.
    pub fn net_forces(&self) -> Vec<[f64; 3]> {
        count_pass();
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
    pub(super) fn pair_geometry_force(&self, k: usize) -> ([f64; 4], PairForce) {
        let (g, f) = self.plain_geometry_force(k);
        if self.act.ph.is_empty() {
            return (g, f);
        }
        self.physics_force(k, g)
    }

    /// The stored forces of pair `k` with branch and normal `g` (physics on; out of line).
    #[inline(never)]
    pub(super) fn physics_force(&self, k: usize, g: [f64; 4]) -> ([f64; 4], PairForce) {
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
    pub(super) fn plain_geometry_force(&self, k: usize) -> ([f64; 4], PairForce) {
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
    pub(super) fn is_contact(&self, k: usize, f: &PairForce) -> bool {
        if self.act.ph.is_empty() {
            f.fn_ > 0.0
        } else {
            f.fn_ > 0.0 || self.ph_of(k).bond != 0.0
        }
    }

    /// Forces of pair `k` from its last evaluation (see [`Self::pair_geometry_force`]).
    pub(super) fn pair_force(&self, k: usize) -> PairForce {
        self.pair_geometry_force(k).1
    }

    /// Visit every touching pair in list order.
    pub fn for_each_contact(&self, mut visit: impl FnMut(&ContactView)) {
        count_pass();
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
    pub(super) fn physics_contact(&self, k: usize) -> Option<([f64; 4], PairForce, PhysLane)> {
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
pub(super) fn contact_view(
    q: &Pair,
    g: [f64; 4],
    f: &PairForce,
    mu: f64,
    ph: &PhysLane,
) -> ContactView {
    view_of(q.i as usize, q.j as usize, q.kn, g, f, mu, ph)
}

/// [`contact_view`] of the pair `(i, j)` of normal stiffness `kn` (N/m).
#[inline(always)]
fn view_of(
    i: usize,
    j: usize,
    kn: f64,
    g: [f64; 4],
    f: &PairForce,
    mu: f64,
    ph: &PhysLane,
) -> ContactView {
    let (dx, dy) = (g[0], g[1]);
    let d = (dx * dx + dy * dy).sqrt();
    ContactView {
        i,
        j,
        d: [dx, dy],
        n: [dx / d, dy / d],
        fn_: f.fn_,
        ft: f.ft,
        f: [f.fx, f.fy],
        kn,
        sliding: ph.bond == 0.0 && f.ft.abs() >= mu * f.fn_ * (1.0 - 1e-12),
        m_roll: ph.m,
        bonded: ph.bond != 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::{geometry_passes, ContactView};
    use crate::dem::assembly::Assembly;
    use crate::dem::params::{PhysicsParams, RollingParams};
    use crate::math::Mat2;

    fn rve() -> Assembly {
        let mut scene = crate::rve::RveScene::default();
        scene.particles.count = 150;
        crate::rve::generate(&scene, &mut |_, _| {}).unwrap().0
    }

    /// Every field of a view, as bits.
    fn key(c: &ContactView) -> Vec<u64> {
        let mut v = vec![c.i as u64, c.j as u64, c.sliding as u64, c.bonded as u64];
        let f = [
            c.d[0], c.d[1], c.n[0], c.n[1], c.fn_, c.ft, c.f[0], c.f[1], c.kn, c.m_roll,
        ];
        v.extend(f.map(f64::to_bits));
        v
    }

    /// Compress and shear `a` for `steps` steps, reading every new state from the step and by
    /// the passes; both must agree bitwise. Returns the contacts seen at the last step.
    fn compare(a: &mut Assembly, steps: usize, from_step: bool) -> usize {
        let rate = Mat2::new(1.0, 1e-5, 0.0, 1.0 - 2e-5);
        let mut h = a.cell.h;
        let mut seen = 0;
        for k in 0..steps {
            // Half the steps at a fixed cell (relaxation), half deforming it.
            if k % 2 == 0 {
                h = rate * h;
            }
            let r = a.step_and_read(&h).unwrap();
            assert_eq!(r.from_step(), from_step);
            let (mut got, mut net) = (Vec::new(), 0.0);
            let before = geometry_passes();
            r.for_each_contact(|c| got.push(key(c)));
            if from_step {
                net = r.mean_net_force();
                assert_eq!(
                    geometry_passes(),
                    before,
                    "a read-out from the step made a pass"
                );
            }
            let a = r.assembly();
            let mut want = Vec::new();
            a.for_each_contact(|c| want.push(key(c)));
            assert!(got == want, "step {k}: the contacts differ");
            let pass = a.readout().mean_net_force();
            if from_step {
                assert_eq!(net.to_bits(), pass.to_bits(), "step {k}: mean net force");
            }
            seen = got.len();
        }
        seen
    }

    #[test]
    fn readout_from_the_step_is_bitwise_the_passes() {
        let base = rve();
        let mut a = base.clone();
        assert!(compare(&mut a, 300, true) > 150);
        // The parallel path (forces stored by the parallel kernel, disc sums gathered).
        let mut b = base.clone();
        b.threads = 2;
        b.parallel_min_pairs = 0;
        assert!(compare(&mut b, 300, true) > 150);
        assert_eq!(a.particles.x, b.particles.x);
    }

    #[test]
    fn readout_with_the_optional_physics_falls_back_to_the_passes() {
        let mut a = rve();
        a.set_physics(PhysicsParams {
            rolling: Some(RollingParams {
                beta: 0.5,
                eta: 0.3,
            }),
            ..PhysicsParams::default()
        })
        .unwrap();
        assert!(compare(&mut a, 40, false) > 150);
    }
}
