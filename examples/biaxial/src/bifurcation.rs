//! Branch switching at the loss of ellipticity: the critical mode of the measured stiffness.
//!
//! A sample of identical RVEs under a symmetric load follows the homogeneous solution even after
//! the RVEs' response admits a shear band, because nothing breaks the symmetry: the bifurcated
//! branch exists but Newton's iteration, started from the homogeneous trial, never leaves the
//! fundamental one. The classical remedy (e.g. de Borst 1987 for softening solids; Hill's
//! second-order work for non-symmetric ones) is to add the critical mode to the trial.
//!
//! Both modes come from the global stiffness `K` assembled from the *measured* incremental
//! tangents (the ellipticity probe's central differences, not the Eq. 9 estimate), on the free
//! dofs:
//! - [`kernel_mode`]: the eigenvector of `K` of least |eigenvalue| (inverse iteration), the
//!   mode along which the linear comparison solid first bifurcates (`det K = 0`);
//! - [`critical_mode`]: the eigenvector of the least eigenvalue of the symmetric part of `K`,
//!   the field of least second-order work `uᵀ K u` (Hill's loss of stability), with its partner
//!   of the other mirror class.
//!
//! Eigenvalues are reported relative to the same quantity of the committed (Eq. 9) stiffness,
//! which is positive definite.

use crate::mesh::Mesh;
use crate::solver::{norm, Fem};
use nalgebra::{DMatrix, SymmetricEigen};

/// The critical mode of a stiffness.
#[derive(Clone, Debug)]
pub struct CriticalMode {
    /// Nodal displacement field (dof order of the mesh), largest component +1, zero on the
    /// constrained dofs.
    pub mode: Vec<f64>,
    /// Least eigenvalue of the symmetric part of the stiffness on the free dofs (N/m² per m of
    /// thickness: the units of the assembled plane-strain stiffness).
    pub eigenvalue: f64,
    /// The least mode of the other mirror class (see [`mirror_parity`]) and its eigenvalue,
    /// normalized as `mode`: a single inclined band is the sum of a mirror-symmetric and an
    /// antisymmetric mode (the symmetric one alone is an X of two bands).
    pub partner: Option<(Vec<f64>, f64)>,
}

impl CriticalMode {
    /// `mode + partner`, largest component +1 (the mode itself without a partner).
    pub fn asymmetric(&self) -> Vec<f64> {
        match &self.partner {
            None => self.mode.clone(),
            Some((p, _)) => normalized(self.mode.iter().zip(p).map(|(a, b)| a + b).collect()),
        }
    }
}

/// The least-|eigenvalue| eigenvector of the non-symmetric `K(tangents)` on the free dofs.
#[derive(Clone, Debug)]
pub struct KernelMode {
    /// Nodal displacement field, largest component +1, zero on the constrained dofs.
    pub mode: Vec<f64>,
    /// Its eigenvalue estimate `vᵀ K v / vᵀ v` (units of the assembled stiffness).
    pub eigenvalue: f64,
    /// Relative residual `‖K v − λ v‖ / ‖K v‖` of the last iterate (small: converged; of order
    /// one: the least eigenvalues are a complex pair or nearly degenerate, and the iterate is a
    /// combination of their modes).
    pub residual: f64,
}

/// Why a mode or spectrum of the assembled stiffness could not be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BifurcationError {
    #[error("{got} tangents for {want} Gauss points")]
    TangentCount { got: usize, want: usize },
    #[error("non-finite tangent: no critical mode")]
    NonFiniteTangent,
    /// The shifted stiffness could not be factorized or solved (the solver's message).
    #[error("{0}")]
    Solve(String),
    #[error("inverse iteration diverged")]
    Diverged,
    #[error("no free dofs")]
    NoFreeDofs,
    #[error("empty spectrum")]
    EmptySpectrum,
    #[error("degenerate critical mode")]
    DegenerateMode,
}

/// Inverse iteration `v ← (K − σI)⁻¹ v / ‖·‖` from a fixed, deterministic start field
/// (`iterations` solves with one banded LU), for the eigenvector of `K(tangents)` whose eigenvalue
/// is closest to the shift `σ` (0: the least in magnitude).
pub fn kernel_mode(
    fem: &Fem,
    tangents: &[[f64; 9]],
    shift: f64,
    iterations: usize,
) -> Result<KernelMode, BifurcationError> {
    check(fem, tangents)?;
    let nd = fem.mesh.n_dofs();
    let k = fem.stiffness(tangents);
    let mut ks = k.clone();
    for d in 0..nd {
        if !fem.is_fixed[d] {
            ks.add(d, d, -shift);
        }
    }
    let zero = vec![0.0; nd];
    // start: a smooth, asymmetric field on the free dofs (deterministic, no preferred band)
    let mut v: Vec<f64> = (0..nd)
        .map(|d| {
            if fem.is_fixed[d] {
                0.0
            } else {
                let n = d / 2;
                let x = fem.mesh.nodes[n];
                1.0 + (17.0 * x[0] + 29.0 * x[1] + d as f64).sin()
            }
        })
        .collect();
    let (lu, _) = fem
        .factor_constrained(ks, &zero, &zero)
        .map_err(BifurcationError::Solve)?;
    let unit = |v: &mut Vec<f64>| {
        let n = norm(v);
        v.iter_mut().for_each(|x| *x /= n);
    };
    unit(&mut v);
    for _ in 0..iterations.max(1) {
        let mut w = fem.solve_free(&lu, &v).map_err(BifurcationError::Solve)?;
        if w.iter().any(|x| !x.is_finite()) {
            return Err(BifurcationError::Diverged);
        }
        unit(&mut w);
        v = w;
    }
    let mut kv = k.mul(&v);
    for &c in &fem.fixed {
        kv[c] = 0.0;
    }
    let lambda: f64 = v.iter().zip(&kv).map(|(a, b)| a * b).sum();
    let res: f64 = kv
        .iter()
        .zip(&v)
        .map(|(a, b)| (a - lambda * b).powi(2))
        .sum::<f64>()
        .sqrt()
        / norm(&kv).max(f64::MIN_POSITIVE);
    // v is finite and of unit norm (checked in every iteration)
    Ok(KernelMode {
        mode: normalized(v),
        eigenvalue: lambda,
        residual: res,
    })
}

/// The real parts of the eigenvalues of the non-symmetric `K(tangents)` on the free dofs,
/// ascending (a dense Schur decomposition: for meshes of a few thousand dofs at most).
pub fn spectrum_real_parts(fem: &Fem, tangents: &[[f64; 9]]) -> Result<Vec<f64>, BifurcationError> {
    check(fem, tangents)?;
    let k = fem.stiffness(tangents);
    let free: Vec<usize> = (0..fem.mesh.n_dofs())
        .filter(|&d| !fem.is_fixed[d])
        .collect();
    let nf = free.len();
    let m = DMatrix::from_fn(nf, nf, |a, b| k.get(free[a], free[b]));
    let mut re: Vec<f64> = m.complex_eigenvalues().iter().map(|z| z.re).collect();
    re.sort_by(f64::total_cmp);
    Ok(re)
}

fn check(fem: &Fem, tangents: &[[f64; 9]]) -> Result<(), BifurcationError> {
    if tangents.len() != fem.n_gps() {
        return Err(BifurcationError::TangentCount {
            got: tangents.len(),
            want: fem.n_gps(),
        });
    }
    if tangents.iter().flatten().any(|x| !x.is_finite()) {
        return Err(BifurcationError::NonFiniteTangent);
    }
    Ok(())
}

/// `v` scaled so that its largest-magnitude component is +1 (unchanged if zero).
fn normalized(mut v: Vec<f64>) -> Vec<f64> {
    let big = v
        .iter()
        .copied()
        .max_by(|a, b| a.abs().total_cmp(&b.abs()))
        .unwrap_or(0.0);
    if big != 0.0 && big.is_finite() {
        v.iter_mut().for_each(|x| *x /= big);
    }
    v
}

/// Mirror parity of a nodal displacement field about the vertical mid-line of a structured
/// mesh, `⟨v, M v⟩ / ⟨v, v⟩` with `M` the mirror `x → width − x` (`u_x` changes sign): +1 for a
/// symmetric field, −1 for an antisymmetric one.
pub fn mirror_parity(mesh: &Mesh, v: &[f64]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for j in 0..=mesh.ny {
        for i in 0..=mesh.nx {
            let (n, m) = (mesh.node(i, j), mesh.node(mesh.nx - i, j));
            num += v[2 * n] * -v[2 * m] + v[2 * n + 1] * v[2 * m + 1];
            den += v[2 * n] * v[2 * n] + v[2 * n + 1] * v[2 * n + 1];
        }
    }
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// The mode of least second-order work of the symmetric part of `K(tangents)` on the free
/// dofs (`tangents`: row-major 3×3 per Gauss point, Voigt xx, yy, xy, engineering shear).
pub fn critical_mode(fem: &Fem, tangents: &[[f64; 9]]) -> Result<CriticalMode, BifurcationError> {
    check(fem, tangents)?;
    let k = fem.stiffness(tangents);
    let nd = fem.mesh.n_dofs();
    let free: Vec<usize> = (0..nd).filter(|&d| !fem.is_fixed[d]).collect();
    let nf = free.len();
    if nf == 0 {
        return Err(BifurcationError::NoFreeDofs);
    }
    let sym = DMatrix::from_fn(nf, nf, |a, b| {
        0.5 * (k.get(free[a], free[b]) + k.get(free[b], free[a]))
    });
    let eig = SymmetricEigen::new(sym);
    let (imin, &lmin) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or(BifurcationError::EmptySpectrum)?;
    let full = |k: usize| -> Vec<f64> {
        let mut m = vec![0.0; nd];
        for (a, &d) in free.iter().enumerate() {
            m[d] = eig.eigenvectors[(a, k)];
        }
        normalized(m)
    };
    let mode = full(imin);
    if mode.iter().all(|x| *x == 0.0) || mode.iter().any(|x| !x.is_finite()) {
        return Err(BifurcationError::DegenerateMode);
    }
    let parity = mirror_parity(&fem.mesh, &mode);
    let partner = (0..nf)
        .filter(|&k| k != imin)
        .map(|k| (k, eig.eigenvalues[k]))
        .filter(|&(k, _)| mirror_parity(&fem.mesh, &full(k)) * parity < -0.25)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, l)| (full(k), l));
    Ok(CriticalMode {
        mode,
        eigenvalue: lmin,
        partner,
    })
}
