//! Assembly, boundary conditions and the incremental Newton–Raphson solver.
//!
//! Sign convention inside the solver: tension positive (as the C ABI). The load program is an
//! axial compression `εa` (compression positive) applied as a prescribed downward displacement
//! `-εa·H` of the top nodes; both lateral edges carry the constant traction `t = -p0 n`.
//!
//! One increment (paper, "solution procedure", done as Newton–Raphson):
//! 1. `K(D) δ = r` with the tangents of the latest material response (the committed one at the
//!    first iteration) and the remaining prescribed displacement on the constrained dofs;
//! 2. all Gauss points are updated with their total strain increment since the last commit in
//!    one batch call (`gm_update_batch`); `r = f_ext - f_int(σ)` on the free dofs;
//! 3. if `‖r‖` grew, a backtracking line search halves the correction (at most
//!    `solver.line_search` times) and keeps the best;
//! 4. converged when `‖r_free‖ / ‖[f_ext, R]‖ < tolerance` (R: reactions) → commit; a material
//!    failure, a `step_ratio < 1`, a non-finite residual or `max_iterations` → revert and cut back.

use crate::backend::{BatchOut, MatError, MaterialBackend};
use crate::linalg::Band;
use crate::mesh::Mesh;
use crate::q1::{self, GaussData};
use crate::scene::{Method, Platens, Scene, SolverScene};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Broyden: restart from a fresh `K₀` solve when the update's denominator `1 - sₙ·z/|sₙ|²` falls
/// below this in magnitude (the product form would amplify round-off) …
const BROYDEN_MIN_DENOMINATOR: f64 = 1e-2;
/// … or when this many steps are stored (each later solve costs one product per stored step).
const BROYDEN_MAX_HISTORY: usize = 30;
/// The backtracking line search multiplies the step length by this at each try.
const LINE_SEARCH_SHRINK: f64 = 0.5;
/// Smallest cut-back factor taken from a material's `step_ratio` (a tiny ratio would stall).
const MIN_STEP_RATIO_CUTBACK: f64 = 0.1;
/// Stagnation: the best residual of the last `solver.stagnation` iterations is no better than
/// this times the best one before them (the DEM noise floor is reached).
const STAGNATION_IMPROVEMENT: f64 = 0.8;
/// An increment that would leave less than this fraction of the target strain is stretched to
/// reach the target (no sliver increment from round-off).
const TARGET_SNAP_FRACTION: f64 = 1e-9;

/// The discretized boundary value problem (immutable during a run).
pub struct Fem {
    pub mesh: Mesh,
    pub gauss: Vec<[GaussData; 4]>,
    /// Constrained dofs (sorted).
    pub fixed: Vec<usize>,
    pub is_fixed: Vec<bool>,
    /// Vertical dofs of the top platen (prescribed `-εa H`).
    pub top_y: Vec<usize>,
    pub bottom_y: Vec<usize>,
    /// External nodal forces of the confining traction (N/m).
    pub f_ext: Vec<f64>,
    pub confining: f64,
    pub band: usize,
}

impl Fem {
    pub fn new(scene: &Scene) -> Result<Fem, String> {
        let m = &scene.mesh;
        Fem::with_mesh(scene, Mesh::new(m.nx, m.ny, m.width, m.height))
    }

    /// The problem on a given (possibly distorted) structured mesh.
    pub fn with_mesh(scene: &Scene, mesh: Mesh) -> Result<Fem, String> {
        let mut gauss = Vec::with_capacity(mesh.elems.len());
        for e in &mesh.elems {
            let xy = [
                mesh.nodes[e[0]],
                mesh.nodes[e[1]],
                mesh.nodes[e[2]],
                mesh.nodes[e[3]],
            ];
            gauss.push(q1::element_gauss_with(&xy, scene.mesh.element)?);
        }
        let nd = mesh.n_dofs();
        let mut is_fixed = vec![false; nd];
        let top_y: Vec<usize> = mesh.top_nodes().iter().map(|&n| 2 * n + 1).collect();
        let bottom_y: Vec<usize> = mesh.bottom_nodes().iter().map(|&n| 2 * n + 1).collect();
        for &d in top_y.iter().chain(bottom_y.iter()) {
            is_fixed[d] = true;
        }
        match scene.boundary.platens {
            Platens::Smooth => {
                // one node fixed horizontally: the bottom-centre node keeps the problem symmetric
                let i = if mesh.nx % 2 == 0 { mesh.nx / 2 } else { 0 };
                is_fixed[2 * mesh.node(i, 0)] = true;
            }
            Platens::Rough => {
                for n in mesh.top_nodes().into_iter().chain(mesh.bottom_nodes()) {
                    is_fixed[2 * n] = true;
                }
            }
        }
        let fixed: Vec<usize> = (0..nd).filter(|&d| is_fixed[d]).collect();
        // confining traction t = -p0 n on x = 0 (n = -ex) and x = W (n = +ex), consistent
        // (lumped = consistent for linear edges with constant traction) nodal forces
        let p0 = scene.boundary.confining_pressure;
        let mut f_ext = vec![0.0; nd];
        for (side, sign) in [(mesh.left_nodes(), 1.0), (mesh.right_nodes(), -1.0)] {
            for w in side.windows(2) {
                let (a, b) = (w[0], w[1]);
                let len = (mesh.nodes[b][1] - mesh.nodes[a][1]).abs();
                f_ext[2 * a] += sign * p0 * 0.5 * len;
                f_ext[2 * b] += sign * p0 * 0.5 * len;
            }
        }
        let band = mesh.half_bandwidth();
        Ok(Fem {
            mesh,
            gauss,
            fixed,
            is_fixed,
            top_y,
            bottom_y,
            f_ext,
            confining: p0,
            band,
        })
    }

    pub fn n_gps(&self) -> usize {
        self.mesh.n_gps()
    }

    fn elem_u(&self, e: usize, u: &[f64]) -> [f64; 8] {
        let mut ue = [0.0; 8];
        for (a, &n) in self.mesh.elems[e].iter().enumerate() {
            ue[2 * a] = u[2 * n];
            ue[2 * a + 1] = u[2 * n + 1];
        }
        ue
    }

    /// Strain (Voigt) at every Gauss point from nodal displacements.
    pub fn gp_strains(&self, u: &[f64]) -> Vec<[f64; 3]> {
        let mut out = Vec::with_capacity(self.n_gps());
        for e in 0..self.mesh.elems.len() {
            let ue = self.elem_u(e, u);
            for g in 0..4 {
                out.push(q1::strain(&self.gauss[e][g], &ue));
            }
        }
        out
    }

    /// Internal force `Σ Bᵀ σ w detJ` (N/m).
    pub fn internal_force(&self, stress: &[[f64; 3]]) -> Vec<f64> {
        let mut f = vec![0.0; self.mesh.n_dofs()];
        for (e, conn) in self.mesh.elems.iter().enumerate() {
            let mut fe = [0.0; 8];
            for g in 0..4 {
                q1::add_internal_force(&self.gauss[e][g], &stress[4 * e + g], &mut fe);
            }
            for (a, &n) in conn.iter().enumerate() {
                f[2 * n] += fe[2 * a];
                f[2 * n + 1] += fe[2 * a + 1];
            }
        }
        f
    }

    /// Tangent stiffness from the Gauss-point tangents (row-major 3×3 each).
    pub fn stiffness(&self, tangent: &[[f64; 9]]) -> Band {
        let mut k = Band::zeros(self.mesh.n_dofs(), self.band);
        for (e, conn) in self.mesh.elems.iter().enumerate() {
            let mut ke = [[0.0; 8]; 8];
            for g in 0..4 {
                q1::add_stiffness(&self.gauss[e][g], &tangent[4 * e + g], &mut ke);
            }
            for (a, &na) in conn.iter().enumerate() {
                for ia in 0..2 {
                    let r = 2 * na + ia;
                    for (b, &nb) in conn.iter().enumerate() {
                        for ib in 0..2 {
                            k.add(r, 2 * nb + ib, ke[2 * a + ia][2 * b + ib]);
                        }
                    }
                }
            }
        }
        k
    }

    /// Solve `K δ = r` on the free dofs with `δ = val[c]` on constrained dof `c` (used by the
    /// patch test).
    pub fn solve_constrained(&self, k: Band, r: &[f64], val: &[f64]) -> Result<Vec<f64>, String> {
        Ok(self.factor_constrained(k, r, val)?.1)
    }

    /// Eliminate the constraints (`δ_c = val[c]`), factorize, solve; returns the factorization
    /// (reusable by [`Fem::solve_free`]) and the solution.
    pub fn factor_constrained(
        &self,
        mut k: Band,
        r: &[f64],
        val: &[f64],
    ) -> Result<(Band, Vec<f64>), String> {
        let nd = self.mesh.n_dofs();
        let mut rhs = r.to_vec();
        let scale = (0..nd)
            .map(|i| k.get(i, i).abs())
            .fold(0.0, f64::max)
            .max(1.0);
        for &c in &self.fixed {
            let v = val[c];
            for i in k.row_range(c) {
                if i != c {
                    let kic = k.get(i, c);
                    rhs[i] -= kic * v;
                    k.set(i, c, 0.0);
                    k.set(c, i, 0.0);
                }
            }
            k.set(c, c, scale);
            rhs[c] = scale * v;
        }
        k.factor()?;
        k.solve_factored(&mut rhs)?;
        Ok((k, rhs))
    }

    /// `δ = K⁻¹ r` on the free dofs, `δ_c = 0`, with a factorization from [`Fem::factor_constrained`].
    pub fn solve_free(&self, lu: &Band, r: &[f64]) -> Result<Vec<f64>, String> {
        let mut rhs = r.to_vec();
        for &c in &self.fixed {
            rhs[c] = 0.0;
        }
        lu.solve_factored(&mut rhs)?;
        Ok(rhs)
    }

    /// Area-weighted average of a Gauss-point quantity.
    pub fn gp_average(&self, f: impl Fn(usize) -> f64) -> f64 {
        let (mut s, mut a) = (0.0, 0.0);
        for e in 0..self.mesh.elems.len() {
            for g in 0..4 {
                let w = self.gauss[e][g].wdet;
                s += w * f(4 * e + g);
                a += w;
            }
        }
        s / a
    }
}

/// The acceptance rule common to every host (docs/hosts.md): `solver.accept_tolerance` is stated
/// for the reference discretization, Q1 with 2×2 Gauss points (`mesh.element = "full"`) on the
/// preset's mesh, and a host scales it by the footprint ratio of its own discretization.
///
/// Footprint of a discretization: for each unit Voigt stress `e_k` (σxx, σyy, σxy) at one point
/// `g` alone, `φ_gk = ‖(w_g B_gᵀ e_k)_free‖` — the norm over the free dofs of the nodal force
/// that a unit stress jump at that point alone leaves in the residual — relative to `‖F(−I)‖`,
/// the norm (all dofs) of the nodal forces of the homogeneous state `σ = −1 Pa` (the reference
/// norm `‖[f_ext, R]‖` of the relative residual in that state, per pascal). Returns
/// `[max_g φ_gk / ‖F(−I)‖]` for k = xx, yy, xy.
pub fn footprint(fem: &Fem) -> [f64; 3] {
    let f0 = fem.internal_force(&vec![[-1.0, -1.0, 0.0]; fem.n_gps()]);
    let reference = norm(&f0);
    let mut phi = [0.0f64; 3];
    for (e, conn) in fem.mesh.elems.iter().enumerate() {
        for gd in &fem.gauss[e] {
            for (k, p) in phi.iter_mut().enumerate() {
                let mut s2 = 0.0;
                for (a, &n) in conn.iter().enumerate() {
                    for i in 0..2 {
                        if !fem.is_fixed[2 * n + i] {
                            let f = gd.wdet * gd.b[k][2 * a + i];
                            s2 += f * f;
                        }
                    }
                }
                *p = p.max(s2.sqrt());
            }
        }
    }
    phi.map(|p| p / reference)
}

/// The footprint ratio `ρ = max_k footprint_k(host) / footprint_k(Q1)`, rounded to 0.01 (so that
/// hosts of one discretization get one factor whatever their round-off): the factor of
/// `accept_tolerance` under the common acceptance rule. The reference is built by the same
/// routine on the same mesh with `mesh.element = "full"`, so the standard Q1 host has ρ = 1
/// exactly. B-bar (`"bbar"`) changes only the normal rows of `B`, which lowers their footprints
/// (0.93× and 0.95× on the `fast` mesh), and keeps the shear row: ρ = 1 as well.
pub fn footprint_ratio(fem: &Fem, scene: &Scene) -> Result<f64, String> {
    let host = footprint(fem);
    let reference = if scene.mesh.element == q1::Formulation::Full {
        host
    } else {
        let mut q1_scene = scene.clone();
        q1_scene.mesh.element = q1::Formulation::Full;
        footprint(&Fem::with_mesh(&q1_scene, fem.mesh.clone())?)
    };
    let raw = (0..3)
        .map(|k| host[k] / reference[k])
        .fold(0.0f64, f64::max);
    Ok((100.0 * raw).round() / 100.0)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Euclidean norm.
pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Everything the host needs to continue a run (checkpointed bit-exactly).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HostState {
    /// Committed nodal displacements (m).
    pub u: Vec<f64>,
    /// Committed total strain at each Gauss point.
    pub strain: Vec<[f64; 3]>,
    /// Committed stress at each Gauss point (Pa, tension positive).
    pub stress: Vec<[f64; 3]>,
    /// Tangent of the committed response at each Gauss point.
    pub tangent: Vec<[f64; 9]>,
    /// Committed `dem_steps` state variable per point (if the law has one).
    pub dem_steps_committed: Vec<f64>,
    /// Committed axial strain (compression positive).
    pub axial_strain: f64,
    /// Current axial strain increment.
    pub increment: f64,
    /// Converged increments since the last cut-back or growth.
    pub streak: usize,
    pub increments: usize,
    pub newton_iterations: usize,
    pub cutbacks: usize,
    pub rve_updates: u64,
    pub dem_steps: f64,
    pub accepted_unconverged: usize,
    pub forced_left: usize,
    /// Branch switching: nodal displacement (m) added to the first trial of the next
    /// increment, dropped once an increment converges.
    pub perturbation: Option<Vec<f64>>,
    /// Axial strain at which the branch-switching mode was computed (None: not yet).
    pub branch_switch_at: Option<f64>,
    /// Least eigenvalue of the symmetric measured stiffness over that of the committed one at
    /// that moment (≤ 0: Hill's loss of stability).
    pub branch_switch_eigen_ratio: Option<f64>,
}

/// Result of one converged increment.
#[derive(Clone, Debug)]
pub struct IncrementResult {
    pub iterations: usize,
    pub cutbacks: usize,
    pub residuals: Vec<f64>,
    pub dem_steps: f64,
    pub d_axial: f64,
    /// Strain increment of each Gauss point over this increment.
    pub dstrain: Vec<[f64; 3]>,
    pub reactions: Vec<f64>,
    pub material_s: f64,
    pub unconverged_accept: bool,
}

/// Why an attempt failed.
enum Attempt {
    Converged(Box<IncrementResult>),
    /// Recoverable: cut the increment by this factor.
    Cut(f64, String),
}

/// Material + FEM: runs increments.
pub struct Solver<'a> {
    pub fem: &'a Fem,
    pub cfg: SolverScene,
    pub mat: Box<dyn MaterialBackend + 'a>,
    pub state: HostState,
    pub dem_index: Option<usize>,
    out: BatchOut,
    pub material_time: f64,
    pub nominal_increment: f64,
    pub min_increment: f64,
    pub verbose: bool,
    /// The footprint ratio ρ of this discretization ([`footprint_ratio`]; 1 for Q1).
    pub footprint_ratio: f64,
    /// DEM steps of all evaluations since the start of the current `step` (failed attempts too).
    step_dem: f64,
}

/// One evaluated trial.
struct Eval {
    du: Vec<f64>,
    norm: f64,
    r: Vec<f64>,
    reactions: Vec<f64>,
    stress: Vec<[f64; 3]>,
    tangent: Vec<[f64; 9]>,
    min_ratio: f64,
    dem_steps: f64,
}

impl<'a> Solver<'a> {
    /// A solver at the material's initial state: one zero-increment batch update gives the
    /// initial stress and tangent, then the points are reverted (nothing committed).
    pub fn new(
        fem: &'a Fem,
        scene: &Scene,
        mut mat: Box<dyn MaterialBackend + 'a>,
    ) -> Result<Solver<'a>, String> {
        let n = fem.n_gps();
        if mat.n_points() != n {
            return Err(format!("material has {} points, mesh {n}", mat.n_points()));
        }
        let names = mat.state_names();
        let dem_index = names.iter().position(|s| s == "dem_steps");
        let mut out = BatchOut::new(n);
        let t0 = Instant::now();
        mat.update_batch(&vec![[0.0; 3]; n], &mut out)
            .map_err(|e| format!("initial material update: {e}"))?;
        let dem0 = match dem_index {
            Some(k) => mat
                .states()
                .map_err(|e| e.to_string())?
                .iter()
                .map(|s| s[k])
                .collect(),
            None => Vec::new(),
        };
        mat.revert().map_err(|e| e.to_string())?;
        let material_time = t0.elapsed().as_secs_f64();
        let footprint_ratio = footprint_ratio(fem, scene)?;
        let state = HostState {
            u: vec![0.0; fem.mesh.n_dofs()],
            strain: vec![[0.0; 3]; n],
            stress: out.stress.clone(),
            tangent: out.tangent.clone(),
            dem_steps_committed: dem0,
            axial_strain: 0.0,
            increment: scene.loading.increment,
            streak: 0,
            increments: 0,
            newton_iterations: 0,
            cutbacks: 0,
            rve_updates: n as u64,
            perturbation: None,
            branch_switch_at: None,
            branch_switch_eigen_ratio: None,
            dem_steps: 0.0,
            accepted_unconverged: 0,
            forced_left: scene.solver.force_cutbacks,
        };
        Ok(Solver {
            fem,
            cfg: scene.solver.clone(),
            mat,
            state,
            dem_index,
            out,
            material_time,
            nominal_increment: scene.loading.increment,
            min_increment: scene.loading.min_increment,
            verbose: false,
            footprint_ratio,
            step_dem: 0.0,
        })
    }

    /// Reactions `R = f_int - f_ext` at the constrained dofs (zero elsewhere) and the residual
    /// `r = f_ext - f_int` at the free dofs (zero at constrained ones).
    fn residual(&self, stress: &[[f64; 3]]) -> (Vec<f64>, Vec<f64>, f64) {
        let fi = self.fem.internal_force(stress);
        let nd = fi.len();
        let mut r = vec![0.0; nd];
        let mut reac = vec![0.0; nd];
        for d in 0..nd {
            if self.fem.is_fixed[d] {
                reac[d] = fi[d] - self.fem.f_ext[d];
            } else {
                r[d] = self.fem.f_ext[d] - fi[d];
            }
        }
        let reference = (norm(&self.fem.f_ext).powi(2) + norm(&reac).powi(2)).sqrt();
        let rel = norm(&r) / reference.max(f64::MIN_POSITIVE);
        (r, reac, rel)
    }

    /// The committed state's reactions.
    pub fn committed_reactions(&self) -> Vec<f64> {
        self.residual(&self.state.stress).1
    }

    /// Relative residual of the committed state.
    pub fn committed_residual(&self) -> f64 {
        self.residual(&self.state.stress).2
    }

    fn evaluate(&mut self, du: Vec<f64>) -> Result<Eval, MatError> {
        let de = self.fem.gp_strains(&du);
        let t0 = Instant::now();
        let res = self.mat.update_batch(&de, &mut self.out);
        self.state.rve_updates += de.len() as u64;
        let mut dem_steps = 0.0;
        if res.is_ok() {
            if let Some(k) = self.dem_index {
                // One variable: a dem_rve point computes its full read-out only when asked.
                let st = self.mat.state_values(k)?;
                for (p, s) in st.iter().enumerate() {
                    dem_steps += s - self.state.dem_steps_committed[p];
                }
            }
        }
        self.material_time += t0.elapsed().as_secs_f64();
        self.step_dem += dem_steps;
        res?;
        let (r, reactions, rel) = self.residual(&self.out.stress);
        let min_ratio = self.out.step_ratio.iter().cloned().fold(1.0, f64::min);
        Ok(Eval {
            du,
            norm: rel,
            r,
            reactions,
            stress: self.out.stress.clone(),
            tangent: self.out.tangent.clone(),
            min_ratio,
            dem_steps,
        })
    }

    /// One attempt at an axial-strain increment `d_axial` (compression positive).
    fn attempt(&mut self, d_axial: f64) -> Result<Attempt, String> {
        let fem = self.fem;
        let nd = fem.mesh.n_dofs();
        let mut target = vec![0.0; nd];
        for &d in &fem.top_y {
            target[d] = -d_axial * fem.mesh.height;
        }
        // branch switching: start from the critical mode (zero on the constrained dofs)
        let mut du = match &self.state.perturbation {
            Some(p) => p.clone(),
            None => vec![0.0; nd],
        };
        let (mut r, _, mut prev) = self.residual(&self.state.stress);
        let mut tangent = self.state.tangent.clone();
        let mut residuals = Vec::new();
        let mut dem_steps = 0.0;
        let mut best: Option<Eval> = None;
        let m0 = self.material_time;
        let broyden = self.cfg.method == Method::Broyden;
        let mut lu: Option<Band> = None;
        // Broyden steps taken since the last restart (full steps only)
        let mut hist: Vec<Vec<f64>> = Vec::new();
        for it in 1..=self.cfg.max_iterations {
            let delta = match (&lu, broyden && it > 1) {
                (Some(f), true) => {
                    // Kelley's product form of Broyden's good method:
                    // H_{n+1} = (I + s_{n+1} s_nᵀ / |s_n|²) H_n, only K₀ solves needed
                    let mut z = match fem.solve_free(f, &r) {
                        Ok(x) => x,
                        Err(e) => return Ok(Attempt::Cut(self.cfg.cutback_factor, e)),
                    };
                    for j in 0..hist.len().saturating_sub(1) {
                        let c = dot(&hist[j], &z) / dot(&hist[j], &hist[j]);
                        for (zd, sd) in z.iter_mut().zip(&hist[j + 1]) {
                            *zd += c * sd;
                        }
                    }
                    if let Some(sn) = hist.last() {
                        let den = 1.0 - dot(sn, &z) / dot(sn, sn);
                        if den.abs() < BROYDEN_MIN_DENOMINATOR || hist.len() >= BROYDEN_MAX_HISTORY
                        {
                            hist.clear();
                            z = fem.solve_free(f, &r).map_err(|e| e.to_string())?;
                        } else {
                            z.iter_mut().for_each(|x| *x /= den);
                        }
                    }
                    z
                }
                _ => {
                    let k = fem.stiffness(&tangent);
                    let val: Vec<f64> = (0..nd).map(|d| target[d] - du[d]).collect();
                    match fem.factor_constrained(k, &r, &val) {
                        Ok((f, x)) => {
                            if broyden {
                                lu = Some(f);
                            }
                            x
                        }
                        Err(e) => return Ok(Attempt::Cut(self.cfg.cutback_factor, e)),
                    }
                }
            };
            let mut full_step = true;
            let trial = |a: f64| -> Vec<f64> { (0..nd).map(|d| du[d] + a * delta[d]).collect() };
            let mut ev = match self.evaluate(trial(1.0)) {
                Ok(e) => e,
                Err(e) if e.recoverable() => {
                    return Ok(Attempt::Cut(self.cfg.cutback_factor, e.to_string()))
                }
                Err(e) => return Err(e.to_string()),
            };
            dem_steps += ev.dem_steps;
            // backtracking line search from the second iteration on (the first one carries the
            // prescribed displacement, its residual is not comparable)
            if it > 1 && ev.norm.is_finite() && ev.norm > prev && ev.min_ratio >= 1.0 {
                let mut alpha = 1.0;
                let mut kept = ev;
                let mut kept_alpha = 1.0;
                let mut last_alpha = 1.0;
                for _ in 0..self.cfg.line_search {
                    alpha *= LINE_SEARCH_SHRINK;
                    let e2 = match self.evaluate(trial(alpha)) {
                        Ok(e) => e,
                        Err(e) if e.recoverable() => {
                            return Ok(Attempt::Cut(self.cfg.cutback_factor, e.to_string()))
                        }
                        Err(e) => return Err(e.to_string()),
                    };
                    dem_steps += e2.dem_steps;
                    last_alpha = alpha;
                    let better = e2.norm < kept.norm;
                    if better {
                        kept = e2;
                        kept_alpha = alpha;
                    }
                    if kept.norm <= prev {
                        break;
                    }
                }
                if kept_alpha != last_alpha {
                    // the points hold the last trial: re-evaluate the kept one
                    kept = match self.evaluate(trial(kept_alpha)) {
                        Ok(e) => e,
                        Err(e) if e.recoverable() => {
                            return Ok(Attempt::Cut(self.cfg.cutback_factor, e.to_string()))
                        }
                        Err(e) => return Err(e.to_string()),
                    };
                    dem_steps += kept.dem_steps;
                }
                ev = kept;
                full_step = kept_alpha == 1.0;
            }
            if broyden && it > 1 {
                if full_step {
                    hist.push(delta.clone());
                } else {
                    hist.clear();
                }
            }
            residuals.push(ev.norm);
            if self.verbose {
                eprintln!("  it {it}: |r|/|f| = {:.3e}", ev.norm);
            }
            if ev.min_ratio < 1.0 {
                let f = ev
                    .min_ratio
                    .clamp(MIN_STEP_RATIO_CUTBACK, self.cfg.cutback_factor);
                return Ok(Attempt::Cut(
                    f,
                    format!(
                        "material asked for a smaller step (step_ratio {:.3})",
                        ev.min_ratio
                    ),
                ));
            }
            if !ev.norm.is_finite() {
                return Ok(Attempt::Cut(
                    self.cfg.cutback_factor,
                    "non-finite residual".into(),
                ));
            }
            let converged = ev.norm < self.cfg.tolerance;
            // stagnation: the best residual of the last `stagnation` iterations is no better
            // than STAGNATION_IMPROVEMENT × the best one before them (the DEM noise floor)
            let w = self.cfg.stagnation;
            let stagnated = w > 0 && residuals.len() > w && {
                let n = residuals.len();
                let recent = residuals[n - w..]
                    .iter()
                    .cloned()
                    .fold(f64::INFINITY, f64::min);
                let before = residuals[..n - w]
                    .iter()
                    .cloned()
                    .fold(f64::INFINITY, f64::min);
                recent > STAGNATION_IMPROVEMENT * before
            };
            let last = it == self.cfg.max_iterations || stagnated;
            // the common acceptance rule: accept_tolerance is stated for Q1, scaled by ρ
            let accept_tolerance = self.cfg.accept_tolerance * self.footprint_ratio;
            let accept_loose =
                last && accept_tolerance > self.cfg.tolerance && ev.norm < accept_tolerance;
            if stagnated && !converged && !accept_loose {
                return Ok(Attempt::Cut(
                    self.cfg.cutback_factor,
                    format!(
                        "stagnated at |r|/|f| = {:.3e} after {it} iterations",
                        ev.norm
                    ),
                ));
            }
            if converged || accept_loose {
                if self.state.forced_left > 0 {
                    self.state.forced_left -= 1;
                    return Ok(Attempt::Cut(
                        self.cfg.cutback_factor,
                        "forced non-convergence (solver.force_cutbacks)".into(),
                    ));
                }
                let dstrain = fem.gp_strains(&ev.du);
                let res = IncrementResult {
                    iterations: it,
                    cutbacks: 0,
                    residuals,
                    dem_steps,
                    d_axial,
                    dstrain,
                    reactions: ev.reactions.clone(),
                    material_s: self.material_time - m0,
                    unconverged_accept: !converged,
                };
                best = Some(ev);
                let ev = best.take().unwrap();
                self.accept(ev, &res)?;
                return Ok(Attempt::Converged(Box::new(res)));
            }
            prev = ev.norm;
            r = ev.r.clone();
            tangent = ev.tangent.clone();
            du = ev.du.clone();
            best = Some(ev);
        }
        let _ = best;
        Ok(Attempt::Cut(
            self.cfg.cutback_factor,
            format!(
                "no convergence in {} iterations (last |r|/|f| = {:.3e})",
                self.cfg.max_iterations,
                residuals.last().copied().unwrap_or(f64::NAN)
            ),
        ))
    }

    fn accept(&mut self, ev: Eval, res: &IncrementResult) -> Result<(), String> {
        let t0 = Instant::now();
        self.mat.commit().map_err(|e| e.to_string())?;
        if let Some(k) = self.dem_index {
            let st = self.mat.state_values(k).map_err(|e| e.to_string())?;
            self.state.dem_steps_committed = st;
        }
        self.material_time += t0.elapsed().as_secs_f64();
        let s = &mut self.state;
        for (d, x) in s.u.iter_mut().enumerate() {
            *x += ev.du[d];
        }
        for (p, e) in s.strain.iter_mut().enumerate() {
            for i in 0..3 {
                e[i] += res.dstrain[p][i];
            }
        }
        s.stress = ev.stress;
        s.tangent = ev.tangent;
        s.axial_strain += res.d_axial;
        s.perturbation = None;
        Ok(())
    }

    /// Advance by one converged increment towards `target` axial strain, cutting back as needed.
    pub fn step(&mut self, target: f64) -> Result<IncrementResult, String> {
        let mut cuts = 0;
        self.step_dem = 0.0;
        let m0 = self.material_time;
        loop {
            let remaining = target - self.state.axial_strain;
            let h = self.state.increment.min(remaining);
            let h = if remaining - h < TARGET_SNAP_FRACTION * target {
                remaining
            } else {
                h
            };
            match self.attempt(h)? {
                Attempt::Converged(mut res) => {
                    // count the work of failed attempts too
                    res.dem_steps = self.step_dem;
                    res.material_s = self.material_time - m0;
                    let s = &mut self.state;
                    s.increments += 1;
                    s.newton_iterations += res.iterations;
                    s.dem_steps += res.dem_steps;
                    if res.unconverged_accept {
                        s.accepted_unconverged += 1;
                    }
                    s.streak += 1;
                    if s.streak >= self.cfg.grow_after && s.increment < self.nominal_increment {
                        s.increment =
                            (s.increment * self.cfg.growth_factor).min(self.nominal_increment);
                        s.streak = 0;
                    }
                    res.cutbacks = cuts;
                    return Ok(*res);
                }
                Attempt::Cut(f, why) => {
                    let t0 = Instant::now();
                    self.mat.revert().map_err(|e| e.to_string())?;
                    self.material_time += t0.elapsed().as_secs_f64();
                    let s = &mut self.state;
                    s.cutbacks += 1;
                    cuts += 1;
                    s.streak = 0;
                    s.increment = h * f;
                    if self.verbose {
                        eprintln!("cut-back to {:.3e}: {why}", s.increment);
                    }
                    if s.increment < self.min_increment {
                        return Err(format!(
                            "increment {:.3e} below loading.min_increment after a cut-back at axial strain {:.5}: {why}",
                            s.increment, s.axial_strain
                        ));
                    }
                }
            }
        }
    }
}
