//! Homogenization of an RVE: Love stress (Eq. 6), `p`, `q` (Eq. 7), the elastic tangent
//! (Eq. 9), the contact-normal fabric (Eqs. 10–11) and state measures.
//!
//! Signs: stress tension positive; `p` compression positive.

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

/// Compute every homogenized quantity of the assembly's current state.
pub fn homogenize(a: &Assembly) -> Homogenized {
    let n = a.particles.len();
    let mut ncontacts = 0usize;
    let mut nsliding = 0usize;
    let mut phi = [0.0f64; 3];
    let mut fsum = 0.0;
    let mut overlap = 0.0;
    let mut touching: Vec<(u32, u32)> = Vec::new();
    let mut degree = vec![0u32; n];
    a.for_each_contact(|c| {
        ncontacts += 1;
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
    });
    let s = a.love_stress_tensor();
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

    // Rattlers: remove discs with fewer than 2 contacts until none is left.
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    for &(i, j) in &touching {
        neighbours[i as usize].push(j);
        neighbours[j as usize].push(i);
    }
    let mut alive = vec![true; n];
    let mut stack: Vec<usize> = (0..n).filter(|&k| degree[k] < 2).collect();
    while let Some(k) = stack.pop() {
        if !alive[k] {
            continue;
        }
        alive[k] = false;
        for &m in &neighbours[k] {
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

    let net = a.net_forces();
    let mean_net = net
        .iter()
        .map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt())
        .sum::<f64>()
        / n as f64;
    let mean_contact = if ncontacts > 0 {
        fsum / ncontacts as f64
    } else {
        0.0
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
        unbalanced: if mean_contact > 0.0 {
            mean_net / mean_contact
        } else {
            0.0
        },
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

/// Unbalanced-force ratio alone (cheaper than [`homogenize`]).
pub fn unbalanced_ratio(a: &Assembly) -> f64 {
    let mut fsum = 0.0;
    let mut nc = 0usize;
    a.for_each_contact(|c| {
        fsum += (c.fn_ * c.fn_ + c.ft * c.ft).sqrt();
        nc += 1;
    });
    if nc == 0 {
        return 0.0;
    }
    let net = a.net_forces();
    let mean_net = net
        .iter()
        .map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt())
        .sum::<f64>()
        / a.particles.len() as f64;
    mean_net / (fsum / nc as f64)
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
    let mut d = [[0.0f64; 3]; 3];
    let nu = a.contact.nu_c;
    let mu = a.contact.mu();
    let add = |d: &mut Voigt33, k: f64, va: [f64; 2], vb: [f64; 2], br: [f64; 2]| {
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
    };
    a.for_each_contact(|c| {
        let n = c.n;
        let t = [-n[1], n[0]];
        if c.sliding {
            let s = if c.ft >= 0.0 { 1.0 } else { -1.0 };
            let va = [n[0] - s * mu * t[0], n[1] - s * mu * t[1]];
            add(&mut d, c.kn, va, n, c.d);
        } else {
            add(&mut d, c.kn, n, n, c.d);
            add(&mut d, nu * c.kn, t, t, c.d);
        }
    });
    let s = 1.0 / (a.cell.area() * a.thickness);
    for row in d.iter_mut() {
        for v in row.iter_mut() {
            *v *= s;
        }
    }
    d
}
