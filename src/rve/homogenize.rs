//! Homogenization of an RVE: Love stress (Eq. 6), `p`, `q` (Eq. 7), the elastic tangent
//! (Eq. 9), the contact-normal fabric (Eqs. 10–11) and state measures.
//!
//! Signs: stress tension positive; `p` compression positive.

use crate::dem::assembly::{ContactView, Readout};
use crate::dem::Assembly;
use crate::math::{deviatoric_stress, mean_stress, Voigt, Voigt33};
use serde::{Deserialize, Serialize};

/// Homogenized quantities of one RVE state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Homogenized {
    /// Symmetric Love stress (Pa, tension positive, Voigt xx, yy, xy).
    pub stress: Voigt,
    /// Antisymmetric residual `(σxy − σyx)/2` (Pa): zero in rotational equilibrium.
    pub stress_antisym: f64,
    /// Mean stress `p = −σii/2` (Pa, compression positive).
    pub p: f64,
    /// Deviatoric stress `q = sqrt(s_ij s_ij / 2)` (Pa).
    pub q: f64,
    /// Void ratio (void area / solid area).
    pub void_ratio: f64,
    /// Coordination number `2 Nc / N`.
    pub coordination: f64,
    /// Coordination number without rattlers (discs with fewer than 2 contacts, removed recursively).
    pub coordination_nonrattler: f64,
    /// Fraction of discs that are rattlers.
    pub rattler_fraction: f64,
    /// Contact-normal fabric `φij` (Eq. 10), Voigt (xx, yy, xy); `φxx + φyy = 1`.
    pub fabric: Voigt,
    /// Deviatoric fabric `Fij = 4(φij − δij/2)` (Eq. 11), Voigt (xx, yy, xy).
    pub fabric_dev: Voigt,
    /// Anisotropy intensity `Fa = sqrt(Fij Fij / 2)`.
    pub fa: f64,
    /// Unbalanced-force ratio: mean |net force| over discs / mean |contact force| over contacts.
    pub unbalanced: f64,
    /// Kinetic energy of the fluctuating motion (J).
    pub kinetic_energy: f64,
    /// Touching pairs.
    pub contacts: usize,
    /// Fraction of contacts at the Coulomb limit.
    pub sliding_fraction: f64,
    /// Mean overlap over mean radius.
    pub mean_overlap_ratio: f64,
}

thread_local! {
    /// Full homogenizations ([`homogenize`], [`homogenize_known_unbalanced`]) run on this thread.
    static FULL_CALLS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many full homogenizations ([`homogenize`] or [`homogenize_known_unbalanced`]: fabric,
/// coordination, rattlers, every field of [`Homogenized`]) ran on the calling thread so far.
/// A counter for tests of what an update computes (docs/engine.md, "Outputs only when read").
pub fn full_homogenizations() -> u64 {
    FULL_CALLS.with(|c| c.get())
}

/// The Love stress of an RVE and its number of contacts: what a material update needs of the
/// homogenization (one pass over the contacts).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StressSummary {
    /// Symmetric Love stress (Pa, tension positive, Voigt xx, yy, xy): bitwise
    /// [`Homogenized::stress`] and [`Assembly::stress`].
    pub stress: Voigt,
    /// Touching pairs: bitwise [`Homogenized::contacts`].
    pub contacts: usize,
    /// Antisymmetric residual: bitwise [`Homogenized::stress_antisym`].
    pub stress_antisym: f64,
    /// Every contact normal is finite (so the fabric, [`Homogenized::fabric`] and `fa`, is).
    pub normals_finite: bool,
}

/// Accumulates the Love-stress sum `Σ f_a d_b` exactly as [`Assembly::love_stress_tensor`]
/// does (same operations, same contact order), and counts the contacts.
#[derive(Default)]
struct LoveSum {
    acc: [f64; 4],
    contacts: usize,
    /// Some contact normal is not finite (coincident centres).
    bad_normal: bool,
}

impl LoveSum {
    #[inline]
    fn add(&mut self, c: &ContactView) {
        self.acc[0] += c.f[0] * c.d[0];
        self.acc[1] += c.f[0] * c.d[1];
        self.acc[2] += c.f[1] * c.d[0];
        self.acc[3] += c.f[1] * c.d[1];
        self.contacts += 1;
        self.bad_normal |= !(c.n[0].is_finite() && c.n[1].is_finite());
    }

    /// The full tensor `[xx, xy, yx, yy]` (Pa), bitwise [`Assembly::love_stress_tensor`].
    fn tensor(&self, a: &Assembly) -> [f64; 4] {
        let s = 1.0 / (a.cell.area() * a.thickness);
        self.acc.map(|v| v * s)
    }

    fn summary(&self, a: &Assembly) -> StressSummary {
        let s = self.tensor(a);
        StressSummary {
            stress: [s[0], s[3], 0.5 * (s[1] + s[2])],
            contacts: self.contacts,
            stress_antisym: 0.5 * (s[1] - s[2]),
            normals_finite: !self.bad_normal,
        }
    }
}

/// Stress and contact count alone (one pass over the contacts; see [`StressSummary`]).
pub fn stress_summary(a: &Assembly) -> StressSummary {
    let mut sum = LoveSum::default();
    a.for_each_contact(|c| sum.add(c));
    sum.summary(a)
}

/// [`stress_summary`] and [`elastic_tangent`] in one pass over the contacts, each bitwise the
/// separate function's.
pub fn stress_summary_and_tangent(a: &Assembly) -> (StressSummary, Voigt33) {
    let (s, d) = summary_and_tangent_of(&a.readout(), true);
    (s, d.expect("asked for"))
}

/// [`stress_summary`] (and with `tangent` [`elastic_tangent`]) of the state `r` reads, in one
/// visit of its contacts: bitwise the separate functions' (from the step's stored forces when
/// `r` comes from [`Assembly::step_and_read`], with no pass over the geometry).
pub fn summary_and_tangent_of(r: &Readout<'_>, tangent: bool) -> (StressSummary, Option<Voigt33>) {
    let a = r.assembly();
    let mut sum = LoveSum::default();
    if tangent {
        let mut eq9 = Eq9Sum::new(a);
        r.for_each_contact(|c| {
            sum.add(c);
            eq9.add(c);
        });
        (sum.summary(a), Some(eq9.finish(a)))
    } else {
        r.for_each_contact(|c| sum.add(c));
        (sum.summary(a), None)
    }
}

/// Net contact force and torque on every disc, bitwise [`Assembly::net_forces`], accumulated
/// during a pass over the contacts in list order: the plain contact law (optional physics
/// off), where each disc's sums run over its pairs in list order and the pairs that do not
/// touch add exact zeros. With the optional physics on, `None` (use `net_forces`).
struct NetSum {
    net: Option<Vec<[f64; 3]>>,
}

impl NetSum {
    fn new(a: &Assembly, wanted: bool) -> Self {
        let plain = a.physics().is_off();
        Self {
            net: (wanted && plain).then(|| vec![[0.0; 3]; a.particles.len()]),
        }
    }

    #[inline]
    fn add(&mut self, c: &ContactView, r: &[f64]) {
        if let Some(net) = self.net.as_mut() {
            let o = &mut net[c.i];
            o[0] += c.f[0];
            o[1] += c.f[1];
            o[2] += c.ft * r[c.i];
            let o = &mut net[c.j];
            o[0] += -c.f[0];
            o[1] += -c.f[1];
            o[2] += c.ft * r[c.j];
        }
    }

    /// Mean |net force| over the discs, as [`unbalanced_ratio`] and [`homogenize`] define it.
    fn mean_net(self, a: &Assembly) -> f64 {
        let net = self.net.unwrap_or_else(|| a.net_forces());
        net.iter()
            .map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt())
            .sum::<f64>()
            / a.particles.len() as f64
    }
}

/// Compute every homogenized quantity of the assembly's current state.
pub fn homogenize(a: &Assembly) -> Homogenized {
    homogenize_impl(a, None)
}

/// [`homogenize`] when the unbalanced-force ratio of the state is known (e.g. the one
/// [`crate::rve::strain_update`] returns, which [`unbalanced_ratio`] computed at the final
/// state): the same values bitwise, without the net-force sums.
pub fn homogenize_known_unbalanced(a: &Assembly, unbalanced: f64) -> Homogenized {
    homogenize_impl(a, Some(unbalanced))
}

fn homogenize_impl(a: &Assembly, known_unbalanced: Option<f64>) -> Homogenized {
    FULL_CALLS.with(|c| c.set(c.get() + 1));
    let n = a.particles.len();
    let mut nsliding = 0usize;
    let mut phi = [0.0f64; 3];
    let mut fsum = 0.0;
    let mut overlap = 0.0;
    let mut touching: Vec<(u32, u32)> = Vec::with_capacity(a.pair_count());
    let mut degree = vec![0u32; n];
    let mut love = LoveSum::default();
    let mut net = NetSum::new(a, known_unbalanced.is_none());
    let r = &a.particles.r;
    // One pass: each sum sees the contacts in the order of the separate passes it replaces
    // (`love_stress_tensor`, `net_forces`), so every value is bitwise theirs.
    a.for_each_contact(|c| {
        if c.sliding {
            nsliding += 1;
        }
        phi[0] += c.n[0] * c.n[0];
        phi[1] += c.n[1] * c.n[1];
        phi[2] += c.n[0] * c.n[1];
        fsum += (c.fn_ * c.fn_ + c.ft * c.ft).sqrt();
        overlap += c.fn_ / c.kn;
        degree[c.i] += 1;
        degree[c.j] += 1;
        touching.push((c.i as u32, c.j as u32));
        love.add(c);
        net.add(c, r);
    });
    let ncontacts = love.contacts;
    let s = love.tensor(a);
    let stress = [s[0], s[3], 0.5 * (s[1] + s[2])];
    let fabric = if ncontacts > 0 {
        phi.map(|v| v / ncontacts as f64)
    } else {
        [0.5, 0.5, 0.0]
    };
    let fabric_dev = [
        4.0 * (fabric[0] - 0.5),
        4.0 * (fabric[1] - 0.5),
        4.0 * fabric[2],
    ];
    let fa = (0.5
        * (fabric_dev[0] * fabric_dev[0]
            + fabric_dev[1] * fabric_dev[1]
            + 2.0 * fabric_dev[2] * fabric_dev[2]))
        .sqrt();

    let (n_alive, c_alive) = non_rattlers(n, &touching, degree);

    let mean_contact = if ncontacts > 0 {
        fsum / ncontacts as f64
    } else {
        0.0
    };
    let unbalanced = match known_unbalanced {
        Some(u) => u,
        None => {
            let mean_net = net.mean_net(a);
            if mean_contact > 0.0 {
                mean_net / mean_contact
            } else {
                0.0
            }
        }
    };
    let solid = a.particles.solid_area();
    Homogenized {
        stress,
        stress_antisym: 0.5 * (s[1] - s[2]),
        p: mean_stress(&stress),
        q: deviatoric_stress(&stress),
        void_ratio: (a.cell.area() - solid) / solid,
        coordination: 2.0 * ncontacts as f64 / n as f64,
        coordination_nonrattler: if n_alive > 0 {
            2.0 * c_alive as f64 / n_alive as f64
        } else {
            0.0
        },
        rattler_fraction: 1.0 - n_alive as f64 / n as f64,
        fabric,
        fabric_dev,
        fa,
        unbalanced,
        kinetic_energy: a.particles.kinetic_energy(),
        contacts: ncontacts,
        sliding_fraction: if ncontacts > 0 {
            nsliding as f64 / ncontacts as f64
        } else {
            0.0
        },
        mean_overlap_ratio: if ncontacts > 0 {
            overlap / ncontacts as f64 / a.particles.mean_radius()
        } else {
            0.0
        },
    }
}

/// Rattlers: remove discs with fewer than 2 contacts until none is left (the 2-core of the
/// contact graph, which does not depend on the order of removal). Returns the discs and the
/// contacts left. `degree` is each disc's number of contacts (a pair counted once per end).
fn non_rattlers(n: usize, touching: &[(u32, u32)], mut degree: Vec<u32>) -> (usize, usize) {
    // Neighbour lists in one array (disc k: `nb[start[k]..start[k + 1]]`).
    let mut start = vec![0u32; n + 1];
    for k in 0..n {
        start[k + 1] = start[k] + degree[k];
    }
    let mut fill = start.clone();
    let mut nb = vec![0u32; start[n] as usize];
    for &(i, j) in touching {
        nb[fill[i as usize] as usize] = j;
        fill[i as usize] += 1;
        nb[fill[j as usize] as usize] = i;
        fill[j as usize] += 1;
    }
    let mut alive = vec![true; n];
    let mut stack: Vec<usize> = (0..n).filter(|&k| degree[k] < 2).collect();
    while let Some(k) = stack.pop() {
        if !alive[k] {
            continue;
        }
        alive[k] = false;
        for &m in &nb[start[k] as usize..start[k + 1] as usize] {
            let m = m as usize;
            if alive[m] {
                degree[m] -= 1;
                if degree[m] < 2 {
                    stack.push(m);
                }
            }
        }
    }
    let n_alive = alive.iter().filter(|x| **x).count();
    let c_alive = touching
        .iter()
        .filter(|(i, j)| alive[*i as usize] && alive[*j as usize])
        .count();
    (n_alive, c_alive)
}

/// Unbalanced-force ratio alone (cheaper than [`homogenize`]): mean |net force| over discs /
/// mean |contact force| over contacts, in one pass over the contacts (bitwise the ratio of
/// `net_forces` and a separate contact pass).
pub fn unbalanced_ratio(a: &Assembly) -> f64 {
    let mut fsum = 0.0;
    let mut nc = 0usize;
    let mut net = NetSum::new(a, true);
    let r = &a.particles.r;
    a.for_each_contact(|c| {
        fsum += (c.fn_ * c.fn_ + c.ft * c.ft).sqrt();
        nc += 1;
        net.add(c, r);
    });
    if nc == 0 {
        return 0.0;
    }
    let mean_net = net.mean_net(a);
    mean_net / (fsum / nc as f64)
}

/// [`unbalanced_ratio`] of the state `r` reads: bitwise the same value; from the step's own
/// evaluation when `r` comes from [`Assembly::step_and_read`] (the contact forces it stored and
/// the disc sums of its scatter, no pass over the geometry), else [`unbalanced_ratio`] itself.
pub fn unbalanced_ratio_of(r: &Readout<'_>) -> f64 {
    if !r.from_step() {
        return unbalanced_ratio(r.assembly());
    }
    let mut fsum = 0.0;
    let mut nc = 0usize;
    r.for_each_contact(|c| {
        fsum += (c.fn_ * c.fn_ + c.ft * c.ft).sqrt();
        nc += 1;
    });
    if nc == 0 {
        return 0.0;
    }
    r.mean_net_force() / (fsum / nc as f64)
}

/// The homogenized elastic tangent of Eq. 9 under the uniform-strain assumption, as the 3×3
/// plane matrix `D[i][j] = ∂σ_i/∂ε_j` (Pa; Voigt xx, yy, xy; engineering shear; tension positive):
///
/// `D_ijkl = 1/(A t) Σ_c (kn n_i d_j n_k d_l + kt t_i d_j t_k d_l)`.
///
/// Sliding contacts (at `|ft| = fn tan φ`) contribute their exact Coulomb term instead of the
/// tangential spring: along the limit `ft = ±fn tan φ`, so the force on `i` changes by
/// `kn (n ∓ tan φ t)(n·Δu)`; this term is not symmetric. Symmetrize the result yourself if
/// your solver needs a symmetric matrix. Rotations of the discs are held fixed (affine
/// kinematics), so this is an upper bound of the relaxed stiffness.
pub fn elastic_tangent(a: &Assembly) -> Voigt33 {
    let mut eq9 = Eq9Sum::new(a);
    a.for_each_contact(|c| eq9.add(c));
    eq9.finish(a)
}

/// The sum of Eq. 9 over the contacts (see [`elastic_tangent`]).
struct Eq9Sum {
    d: Voigt33,
    nu: f64,
    mu: f64,
}

impl Eq9Sum {
    fn new(a: &Assembly) -> Self {
        Self {
            d: [[0.0f64; 3]; 3],
            nu: a.contact.nu_c,
            mu: a.contact.mu(),
        }
    }

    #[inline]
    fn add(&mut self, c: &ContactView) {
        let n = c.n;
        let t = [-n[1], n[0]];
        if c.sliding {
            let s = if c.ft >= 0.0 { 1.0 } else { -1.0 };
            let va = [n[0] - s * self.mu * t[0], n[1] - s * self.mu * t[1]];
            eq9_term(&mut self.d, c.kn, va, n, c.d);
        } else {
            eq9_term(&mut self.d, c.kn, n, n, c.d);
            eq9_term(&mut self.d, self.nu * c.kn, t, t, c.d);
        }
    }

    fn finish(mut self, a: &Assembly) -> Voigt33 {
        let s = 1.0 / (a.cell.area() * a.thickness);
        for row in self.d.iter_mut() {
            for v in row.iter_mut() {
                *v *= s;
            }
        }
        self.d
    }
}

#[inline]
fn eq9_term(d: &mut Voigt33, k: f64, va: [f64; 2], vb: [f64; 2], br: [f64; 2]) {
    let row = [
        va[0] * br[0],
        va[1] * br[1],
        0.5 * (va[0] * br[1] + va[1] * br[0]),
    ];
    let col = [
        vb[0] * br[0],
        vb[1] * br[1],
        0.5 * (vb[0] * br[1] + vb[1] * br[0]),
    ];
    for i in 0..3 {
        for j in 0..3 {
            d[i][j] += k * row[i] * col[j];
        }
    }
}
