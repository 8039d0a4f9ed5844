//! The host's scene: mesh, boundary conditions, loading, solver and output settings, and the
//! material scene that is handed verbatim (re-serialized to TOML) to `gm_model_new`.
//!
//! Units are SI (m, Pa). The confining pressure and the axial strain are given
//! **compression positive** (soil convention); inside the solver everything is tension positive.

use serde::{Deserialize, Serialize};

/// Platen type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Platens {
    /// Frictionless: bottom fixed vertically with the bottom-centre node (or bottom-left when
    /// `nx` is odd) fixed horizontally; top nodes share a prescribed vertical displacement and are
    /// free horizontally.
    #[default]
    Smooth,
    /// Fully rough: top and bottom nodes are also fixed horizontally.
    Rough,
}

/// Structured mesh of the rectangular sample.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshScene {
    /// Elements across the width.
    pub nx: usize,
    /// Elements along the height.
    pub ny: usize,
    /// Sample width (m).
    #[serde(default = "default_width")]
    pub width: f64,
    /// Sample height (m).
    #[serde(default = "default_height")]
    pub height: f64,
    /// Strain operator of the Q1 elements: "full" (standard, default) or "bbar" (mean
    /// dilatation; see `q1`). Both use 2×2 Gauss points, one material point each.
    #[serde(default)]
    pub element: crate::q1::Formulation,
}
fn default_width() -> f64 {
    0.1
}
fn default_height() -> f64 {
    0.2
}

/// Boundary conditions.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundaryScene {
    #[serde(default)]
    pub platens: Platens,
    /// Confining pressure on both lateral edges (Pa, compression positive).
    pub confining_pressure: f64,
}

/// Loading program: the top platen moves down until `axial_strain` (compression positive).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadingScene {
    /// Final axial strain of the sample (compression positive, e.g. 0.05 = 5 %).
    pub axial_strain: f64,
    /// Nominal axial strain increment per load step.
    pub increment: f64,
    /// Smallest increment allowed after cut-backs; below it the run stops with an error.
    #[serde(default = "default_min_increment")]
    pub min_increment: f64,
}
fn default_min_increment() -> f64 {
    1e-7
}

/// Iteration scheme within an increment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Newton–Raphson: the stiffness is reassembled from the latest material tangents at
    /// every iteration (the paper's scheme with the elastic estimate).
    #[default]
    Newton,
    /// Quasi-Newton: the stiffness of the first iteration (committed tangents) is factorized once
    /// per increment and improved by Broyden rank-one updates; restarted after a line search.
    Broyden,
}

/// Which critical mode branch switching adds (examples/biaxial/bifurcation.rs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BranchMode {
    /// The eigenvector of the measured stiffness `K` with the least |eigenvalue| (inverse
    /// iteration): the bifurcation mode of `det K = 0`.
    #[default]
    Kernel,
    /// The least mode of the symmetric part of `K` plus the least one of the other mirror
    /// class (least second-order work, Hill; one inclined band rather than an X).
    Hill,
}

/// Newton–Raphson settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverScene {
    /// Tangent the plugin returns in the batch call: "elastic" (Eq. 9 estimate, default),
    /// "consistent" or "secant". When given, it overrides `material.tangent`.
    #[serde(default)]
    pub tangent: Option<String>,
    /// "newton" (default) or "broyden".
    #[serde(default)]
    pub method: Method,
    /// Convergence when ‖r_free‖ / ‖[f_ext, reactions]‖ < tolerance.
    #[serde(default = "default_tol")]
    pub tolerance: f64,
    /// If > tolerance: after `max_iterations` (or on stagnation) an increment whose relative residual is below this is
    /// accepted (counted as `accepted_unconverged`) instead of cut back — a safeguard against the
    /// noise floor of the DEM response. 0 disables it. Stated for Q1 with 2×2 Gauss points on
    /// the preset's mesh; other discretizations scale it by their footprint ratio ρ
    /// (docs/hosts.md; ρ = 1 for this host's Q1 and B-bar elements).
    #[serde(default)]
    pub accept_tolerance: f64,
    /// Stop iterating when the best residual of the last `stagnation` iterations is not below
    /// 0.8 × the best before them (then accept under `accept_tolerance`, else cut back); 0 = off.
    #[serde(default)]
    pub stagnation: usize,
    /// Newton iterations per increment before a cut-back.
    #[serde(default = "default_max_it")]
    pub max_iterations: usize,
    /// Backtracking line search on ‖r‖ (halving), at most this many extra evaluations (0 = off).
    #[serde(default = "default_ls")]
    pub line_search: usize,
    /// Increment factor on a cut-back (also capped by the plugin's step_ratio).
    #[serde(default = "default_cut")]
    pub cutback_factor: f64,
    /// After this many converged increments in a row the increment grows by `growth_factor`
    /// (never beyond `loading.increment`).
    #[serde(default = "default_grow_after")]
    pub grow_after: usize,
    #[serde(default = "default_growth")]
    pub growth_factor: f64,
    /// Testing aid: the first `force_cutbacks` increment attempts are declared non-converged.
    #[serde(default)]
    pub force_cutbacks: usize,
    /// Branch switching at the loss of ellipticity (examples/biaxial/bifurcation.rs): at the
    /// first ellipticity probe where half of the points admit a band, the critical mode of the
    /// measured stiffness is added to the next increment's first trial, scaled so that its
    /// largest nodal displacement is `branch_switch` × the nominal platen displacement of one
    /// increment (`loading.increment · mesh.height`). 0 (default) = off; needs
    /// `output.ellipticity_every > 0`.
    #[serde(default)]
    pub branch_switch: f64,
    /// "kernel" (default) or "hill".
    #[serde(default)]
    pub branch_mode: BranchMode,
    /// The fraction of the Gauss points whose measured response must admit a band for the
    /// switch (default 0.5).
    #[serde(default = "default_branch_fraction")]
    pub branch_switch_fraction: f64,
}
fn default_branch_fraction() -> f64 {
    0.5
}
fn default_tol() -> f64 {
    1e-4
}
fn default_max_it() -> usize {
    15
}
fn default_ls() -> usize {
    2
}
fn default_cut() -> f64 {
    0.5
}
fn default_grow_after() -> usize {
    3
}
fn default_growth() -> f64 {
    2.0
}
impl Default for SolverScene {
    fn default() -> Self {
        toml::from_str("").expect("defaults")
    }
}

/// What is written.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputScene {
    /// Write VTU/PVD, a checkpoint and the contour pictures every this many increments (and at the end).
    #[serde(default = "default_save_every")]
    pub save_every: usize,
    #[serde(default = "yes")]
    pub vtu: bool,
    #[serde(default = "yes")]
    pub pictures: bool,
    #[serde(default = "yes")]
    pub checkpoint: bool,
    /// Measure the loss-of-ellipticity indicator of every Gauss point every this many
    /// increments (0: never; six extra batch updates each time, reverted; see
    /// examples/biaxial/ellipticity.rs).
    #[serde(default)]
    pub ellipticity_every: usize,
    /// Probe strain of that measurement relative to each point's last increment (max norm).
    #[serde(default = "default_ellipticity_probe")]
    pub ellipticity_probe: f64,
    /// Axial strains at which to draw the contours (`eps_q_at_0.50pct.png`, `fa_…`) and record
    /// the spread of εq and `Fa` (summary `snapshots`), at the first converged increment that
    /// reaches each; default the paper's stopping point, 0.5 %.
    #[serde(default = "default_snapshots")]
    pub snapshots: Vec<f64>,
}
fn default_snapshots() -> Vec<f64> {
    vec![0.005]
}
fn default_save_every() -> usize {
    10
}
fn default_ellipticity_probe() -> f64 {
    0.1
}
fn yes() -> bool {
    true
}
impl Default for OutputScene {
    fn default() -> Self {
        toml::from_str("").expect("defaults")
    }
}

/// Post-processing definitions (see docs/biaxial-host.md).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalysisScene {
    /// Localization onset: first increment at which the coefficient of variation (std/mean)
    /// of the incremental deviatoric strain Δεq over the Gauss points exceeds this value …
    #[serde(default = "default_loc_thr")]
    pub localization_cov: f64,
    /// … for this many consecutive windows (the onset is the first of them) …
    #[serde(default = "default_persist")]
    pub localization_persist: usize,
    /// … the CoV being taken of the Δεq accumulated over windows of at least this much axial
    /// strain (whole increments; 0: every increment is a window).
    #[serde(default = "default_loc_window")]
    pub localization_window: f64,
    /// Band fit: cells whose εq accumulated since the onset is at least this fraction of the
    /// maximum enter a weighted principal-axis fit.
    #[serde(default = "default_band_frac")]
    pub band_fraction: f64,
}
fn default_loc_thr() -> f64 {
    0.5
}
fn default_loc_window() -> f64 {
    1e-3
}
fn default_persist() -> usize {
    2
}
fn default_band_frac() -> f64 {
    0.5
}
impl Default for AnalysisScene {
    fn default() -> Self {
        toml::from_str("").expect("defaults")
    }
}

/// The whole host scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Free text shown in the summary.
    #[serde(default)]
    pub title: String,
    pub mesh: MeshScene,
    pub boundary: BoundaryScene,
    pub loading: LoadingScene,
    #[serde(default)]
    pub solver: SolverScene,
    #[serde(default)]
    pub output: OutputScene,
    #[serde(default)]
    pub analysis: AnalysisScene,
    /// The plugin's material scene (`grainmat::material::MaterialScene`): passed to `gm_model_new`.
    pub material: toml::Table,
}

/// Built-in presets (the files in examples/biaxial/presets/).
pub const PRESETS: &[(&str, &str)] = &[
    ("paper-2013", include_str!("../presets/paper-2013.toml")),
    ("paper-fast", include_str!("../presets/paper-fast.toml")),
    ("balanced", include_str!("../presets/balanced.toml")),
    ("accurate", include_str!("../presets/accurate.toml")),
    ("fast", include_str!("../presets/fast.toml")),
    ("fast-seeded", include_str!("../presets/fast-seeded.toml")),
    ("fast-switch", include_str!("../presets/fast-switch.toml")),
    (
        "fast-imperfect",
        include_str!("../presets/fast-imperfect.toml"),
    ),
    (
        "fine-imperfect",
        include_str!("../presets/fine-imperfect.toml"),
    ),
    ("quick", include_str!("../presets/quick.toml")),
    ("elastic", include_str!("../presets/elastic.toml")),
    (
        "drucker-prager",
        include_str!("../presets/drucker-prager.toml"),
    ),
];

/// Why a scene (or a preset name) was refused.
#[derive(Clone, Debug, thiserror::Error)]
pub enum SceneError {
    #[error("unknown preset '{name}' (available: {})", available.join(", "))]
    UnknownPreset {
        name: String,
        available: Vec<&'static str>,
    },
    /// Not TOML, a key of the wrong type or an unknown key (the parser names it).
    #[error("scene: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value out of its range; the message names the key and the range.
    #[error("{0}")]
    Invalid(String),
}

/// Text of a preset by name.
pub fn preset(name: &str) -> Result<&'static str, SceneError> {
    PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .ok_or_else(|| SceneError::UnknownPreset {
            name: name.to_string(),
            available: PRESETS.iter().map(|(n, _)| *n).collect(),
        })
}

impl Scene {
    /// Parse and validate a scene from TOML text.
    pub fn from_toml(text: &str) -> Result<Scene, SceneError> {
        let s: Scene = toml::from_str(text)?;
        s.validate().map_err(SceneError::Invalid)?;
        Ok(s)
    }

    fn validate(&self) -> Result<(), String> {
        let m = &self.mesh;
        if m.nx == 0 || m.ny == 0 {
            return Err("mesh.nx and mesh.ny must be at least 1".into());
        }
        if !(m.width > 0.0 && m.height > 0.0) {
            return Err("mesh.width and mesh.height must be positive (m)".into());
        }
        if !(self.boundary.confining_pressure.is_finite()) {
            return Err("boundary.confining_pressure must be finite (Pa)".into());
        }
        let l = &self.loading;
        if !(l.axial_strain > 0.0 && l.increment > 0.0 && l.min_increment > 0.0) {
            return Err(
                "loading.axial_strain, increment and min_increment must be positive".into(),
            );
        }
        let s = &self.solver;
        if !(s.tolerance > 0.0) || s.max_iterations == 0 {
            return Err("solver.tolerance must be > 0 and solver.max_iterations >= 1".into());
        }
        if !(s.cutback_factor > 0.0 && s.cutback_factor < 1.0) {
            return Err("solver.cutback_factor must lie in (0, 1)".into());
        }
        if !(s.growth_factor >= 1.0) {
            return Err("solver.growth_factor must be >= 1".into());
        }
        if let Some(t) = &s.tangent {
            if !["elastic", "consistent", "secant"].contains(&t.as_str()) {
                return Err(format!(
                    "solver.tangent must be elastic, consistent or secant, got '{t}'"
                ));
            }
        }
        let b = s.branch_switch;
        if !(b.is_finite() && b >= 0.0) {
            return Err(format!(
                "solver.branch_switch = {b} must be finite and >= 0"
            ));
        }
        let fr = s.branch_switch_fraction;
        if !(fr > 0.0 && fr <= 1.0) {
            return Err(format!(
                "solver.branch_switch_fraction = {fr} must be in (0, 1]"
            ));
        }
        if b > 0.0 && self.output.ellipticity_every == 0 {
            return Err(
                "solver.branch_switch needs output.ellipticity_every > 0 (the mode comes from the ellipticity probe)"
                    .into(),
            );
        }
        if self.output.save_every == 0 {
            return Err("output.save_every must be >= 1".into());
        }
        let pr = self.output.ellipticity_probe;
        if !(pr > 0.0 && pr < 1.0) {
            return Err(format!(
                "output.ellipticity_probe = {pr} must be in (0, 1) (keep the probes on the loading branch)"
            ));
        }
        if let Some(t) = self
            .output
            .snapshots
            .iter()
            .find(|t| !(t.is_finite() && **t > 0.0))
        {
            return Err(format!(
                "output.snapshots: {t} is not an axial strain > 0 (e.g. 0.005 for 0.5 %)"
            ));
        }
        let al = &self.analysis;
        if !(al.localization_window >= 0.0 && al.localization_window.is_finite()) {
            return Err(format!(
                "analysis.localization_window = {} must be >= 0 (axial strain; 0: every increment)",
                al.localization_window
            ));
        }
        Ok(())
    }

    /// The material scene text for `gm_model_new` (TOML), with `solver.tangent` applied.
    pub fn material_text(&self) -> String {
        let mut t = self.material.clone();
        if let Some(k) = &self.solver.tangent {
            t.insert("tangent".into(), toml::Value::String(k.clone()));
        }
        toml::to_string(&t).expect("a TOML table serializes")
    }
}
