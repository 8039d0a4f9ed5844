//! What an RVE models: discs, contact law, integration, packing and update settings.
//! Every struct rejects unknown keys and has the paper's defaults (Table 1).

use crate::dem::{ContactParams, IntegrationParams};
use crate::error::{GmError, GmResult};
use serde::{Deserialize, Serialize};

/// The discs (`[rve.particles]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParticleSpec {
    /// Number of discs (paper: 2000).
    pub count: usize,
    /// Radii uniform in `[r_min, r_max]` (m; paper: 1–3 mm).
    pub r_min: f64,
    pub r_max: f64,
    /// Solid density (kg/m³; paper: 2650).
    pub density: f64,
    /// Rod thickness `t` (m). The paper does not give it; the default (`None`) is the mean
    /// radius, which keeps the dimensionless stiffness `Ec·r̄/(p0·t)` near 333 for Table 1 at
    /// 300 kPa (mean overlap about 0.6 % of the radius).
    pub thickness: Option<f64>,
}

impl Default for ParticleSpec {
    fn default() -> Self {
        Self {
            count: 2000,
            r_min: 1e-3,
            r_max: 3e-3,
            density: 2650.0,
            thickness: None,
        }
    }
}

impl ParticleSpec {
    pub fn mean_radius(&self) -> f64 {
        0.5 * (self.r_min + self.r_max)
    }
    pub fn thickness(&self) -> f64 {
        self.thickness.unwrap_or_else(|| self.mean_radius())
    }
}

/// How dense the packing is made: by the friction used while compacting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PackingState {
    /// Frictionless compaction (densest).
    #[default]
    Dense,
    /// Compaction friction 0.1.
    Medium,
    /// Compaction friction 10 (loosest).
    Loose,
}

impl PackingState {
    pub fn compaction_friction(self) -> f64 {
        match self {
            PackingState::Dense => 0.0,
            PackingState::Medium => 0.1,
            PackingState::Loose => 10.0,
        }
    }
}

/// Packing generation (`[rve.packing]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PackingSpec {
    /// Seed of the radii and positions.
    pub seed: u64,
    /// Target state.
    pub state: PackingState,
    /// Isotropic confining pressure (Pa, compression positive; paper: 300 kPa).
    pub p0: f64,
    /// Friction coefficient during compaction; overrides `state` when given.
    pub compaction_friction: Option<f64>,
    /// Solid fraction of the initial random gas.
    pub initial_solid_fraction: f64,
    /// Relative tolerance on the stress `|σii + p0| / p0`.
    pub stress_tolerance: f64,
    /// Unbalanced-force ratio at which the packing counts as in equilibrium.
    pub unbalanced_tolerance: f64,
    /// Maximum strain per DEM step while compacting.
    pub max_strain_per_step: f64,
    /// Give up after this many DEM steps.
    pub max_steps: u64,
}

impl Default for PackingSpec {
    fn default() -> Self {
        Self {
            seed: 1,
            state: PackingState::Dense,
            p0: 300e3,
            compaction_friction: None,
            initial_solid_fraction: 0.4,
            stress_tolerance: 0.005,
            unbalanced_tolerance: 2e-3,
            max_strain_per_step: 1e-4,
            max_steps: 3_000_000,
        }
    }
}

impl PackingSpec {
    pub fn compaction_friction(&self) -> f64 {
        self.compaction_friction
            .unwrap_or_else(|| self.state.compaction_friction())
    }
}

/// Strain-driven update settings (`[rve.update]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UpdateSpec {
    /// Largest strain component applied in one DEM step.
    pub max_strain_per_step: f64,
    /// Relaxation steps at fixed cell after the increment, at most (0: none).
    pub relax_max_steps: u64,
    /// Relaxation stops when the unbalanced-force ratio is below this.
    pub unbalanced_tolerance: f64,
    /// Above this unbalanced-force ratio after relaxation the update asks for a smaller step
    /// (`step_ratio = 0.5`).
    pub unbalanced_limit: f64,
    /// Increments with a component above this get `step_ratio = soft_increment/|Δε|max`.
    pub soft_increment: f64,
    /// Increments with a component above this are refused (invalid input).
    pub max_increment: f64,
    /// Warm start of a material point's repeated updates (`dem_rve` law only; 0 = off, the
    /// default): an update whose increment differs from the pending trial's by at most
    /// `warm_start · |Δε|max` (largest component) deforms that trial by the difference
    /// instead of the committed state by the whole increment. docs/engine.md, "Warm start".
    pub warm_start: f64,
    /// With `warm_start > 0`: an update whose increment differs from the pending trial's by at
    /// most this strain (largest component; 0 = never, the default) takes no DEM step and
    /// returns the trial as it is.
    pub warm_skip: f64,
}

impl Default for UpdateSpec {
    fn default() -> Self {
        Self {
            max_strain_per_step: 1e-5,
            relax_max_steps: 400,
            unbalanced_tolerance: 0.01,
            unbalanced_limit: 0.2,
            soft_increment: 0.02,
            max_increment: 0.2,
            warm_start: 0.0,
            warm_skip: 0.0,
        }
    }
}

/// Resource limits (`[rve.limits]`): a scene asking for more is refused up front by
/// [`RveScene::validate`] (so by `gm_model_new`, with `GM_ERR_INVALID_SCENE`), before anything
/// is allocated or packed. The defaults are far above every preset; raise them for a bigger RVE.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitSpec {
    /// Largest `rve.particles.count` accepted (default 100 000; never above [`HARD_MAX_PARTICLES`]).
    pub max_particles: usize,
    /// Largest number of DEM steps one update may take: the deformation steps of the largest
    /// accepted increment, `rve.update.max_increment / rve.update.max_strain_per_step`, and
    /// `rve.update.relax_max_steps` each (default 10⁶).
    pub max_update_steps: u64,
    /// Largest `rve.packing.count × rve.packing.max_steps` (disc-steps) a packing may take
    /// (default 10¹², i.e. the default 3·10⁶ steps up to about 330 000 discs).
    pub max_packing_work: f64,
    /// Largest `r_max / r_min` (the time step follows the smallest disc, the neighbour grid
    /// the largest; default 100).
    pub max_radius_ratio: f64,
}

/// Disc indices are 32-bit with one flag bit: no limit key can go above this many discs.
pub const HARD_MAX_PARTICLES: usize = 1 << 30;

/// Bytes of memory per disc of a packed RVE, a generous estimate (disc arrays, about three
/// Verlet pairs per disc with their working-list copies, scratch), used in the limit messages.
pub const BYTES_PER_DISC_ESTIMATE: usize = 600;

impl Default for LimitSpec {
    fn default() -> Self {
        Self {
            max_particles: 100_000,
            max_update_steps: 1_000_000,
            max_packing_work: 1e12,
            max_radius_ratio: 100.0,
        }
    }
}

/// A complete RVE scene (`[rve]`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RveScene {
    pub particles: ParticleSpec,
    pub contact: ContactParams,
    pub integration: IntegrationParams,
    pub packing: PackingSpec,
    pub update: UpdateSpec,
    pub limits: LimitSpec,
}

impl RveScene {
    /// Validate once, before any run. Refuses scenes whose mean overlap at `p0` would exceed
    /// 5 % of the mean radius (estimate `δ/r̄ ≈ 2 p0 t / (Ec r̄)`), warns above 2 %.
    pub fn validate(&self) -> GmResult<Vec<String>> {
        let mut warnings = Vec::new();
        self.check_limits()?;
        let p = &self.particles;
        if !(p.r_min > 0.0 && p.r_max >= p.r_min && p.r_max.is_finite()) {
            return Err(GmError::scene(format!(
                "rve.particles radii must satisfy 0 < r_min <= r_max, got {} .. {}",
                p.r_min, p.r_max
            )));
        }
        if !(p.density > 0.0 && p.density.is_finite()) {
            return Err(GmError::scene("rve.particles.density must be > 0"));
        }
        if let Some(t) = p.thickness {
            if !(t > 0.0 && t.is_finite()) {
                return Err(GmError::scene("rve.particles.thickness must be > 0"));
            }
        }
        self.contact.validate()?;
        self.integration.validate()?;
        let k = &self.packing;
        if !(k.p0 > 0.0 && k.p0.is_finite()) {
            return Err(GmError::scene(
                "rve.packing.p0 must be > 0 Pa (compression positive)",
            ));
        }
        if !(k.initial_solid_fraction > 0.05 && k.initial_solid_fraction < 0.6) {
            return Err(GmError::scene(
                "rve.packing.initial_solid_fraction must be in (0.05, 0.6)",
            ));
        }
        if let Some(f) = k.compaction_friction {
            if !(f >= 0.0 && f.is_finite()) {
                return Err(GmError::scene(
                    "rve.packing.compaction_friction must be >= 0",
                ));
            }
        }
        let u = &self.update;
        if !(u.max_strain_per_step > 0.0 && u.max_strain_per_step < 1e-2) {
            return Err(GmError::scene(
                "rve.update.max_strain_per_step must be in (0, 1e-2)",
            ));
        }
        if !(u.warm_start >= 0.0 && u.warm_start <= 1.0) {
            return Err(GmError::scene("rve.update.warm_start must be in [0, 1]"));
        }
        if !(u.warm_skip >= 0.0 && u.warm_skip < 1e-3) {
            return Err(GmError::scene("rve.update.warm_skip must be in [0, 1e-3)"));
        }
        if !(u.soft_increment > 0.0 && u.max_increment >= u.soft_increment) {
            return Err(GmError::scene(
                "rve.update needs 0 < soft_increment <= max_increment",
            ));
        }
        let ratio = self.overlap_estimate();
        if ratio > 0.05 {
            return Err(GmError::scene(format!(
                "the contacts are too soft for p0: estimated mean overlap 2·p0·t/(Ec·r̄) = {:.1} % of the mean radius \
                 (> 5 %); raise rve.contact.ec or lower rve.particles.thickness or rve.packing.p0",
                100.0 * ratio
            )));
        }
        if ratio > 0.02 {
            warnings.push(format!(
                "estimated mean overlap at p0 is {:.1} % of the mean radius (> 2 %): results depend on contact softness",
                100.0 * ratio
            ));
        }
        Ok(warnings)
    }

    /// The resource limits of `[rve.limits]`, checked before anything is allocated: each
    /// refusal names the number, the limit and the key that raises it.
    pub fn check_limits(&self) -> GmResult<()> {
        let l = &self.limits;
        let p = &self.particles;
        if l.max_particles > HARD_MAX_PARTICLES {
            return Err(GmError::scene(format!(
                "rve.limits.max_particles = {} is above the hard limit {HARD_MAX_PARTICLES} (32-bit disc indices)",
                l.max_particles
            )));
        }
        if p.count < 2 {
            return Err(GmError::scene(format!(
                "rve.particles.count = {} must be >= 2",
                p.count
            )));
        }
        if p.count > l.max_particles {
            let gib = p.count as f64 * BYTES_PER_DISC_ESTIMATE as f64 / (1u64 << 30) as f64;
            return Err(GmError::scene(format!(
                "rve.particles.count = {} is above the limit {} (about {gib:.3} GiB of memory and a packing \
                 time growing faster than the count); raise rve.limits.max_particles (at most {HARD_MAX_PARTICLES}) \
                 if this RVE is meant",
                p.count, l.max_particles
            )));
        }
        if l.max_radius_ratio.is_nan() || l.max_radius_ratio < 1.0 {
            return Err(GmError::scene(format!(
                "rve.limits.max_radius_ratio = {} must be >= 1",
                l.max_radius_ratio
            )));
        }
        if p.r_min > 0.0 && p.r_max / p.r_min > l.max_radius_ratio {
            return Err(GmError::scene(format!(
                "rve.particles r_max / r_min = {} / {} = {:.4e} is above the limit {} (the time step follows \
                 the smallest disc); raise rve.limits.max_radius_ratio if this is meant",
                p.r_max,
                p.r_min,
                p.r_max / p.r_min,
                l.max_radius_ratio
            )));
        }
        let work = p.count as f64 * self.packing.max_steps as f64;
        if l.max_packing_work.is_nan() || l.max_packing_work <= 0.0 || work > l.max_packing_work {
            return Err(GmError::scene(format!(
                "packing work rve.particles.count × rve.packing.max_steps = {} × {} = {work:.4e} disc-steps is above \
                 the limit {:.4e}; lower rve.packing.max_steps or raise rve.limits.max_packing_work",
                p.count, self.packing.max_steps, l.max_packing_work
            )));
        }
        let u = &self.update;
        if u.max_strain_per_step > 0.0 && u.max_increment.is_finite() {
            let steps = u.max_increment / u.max_strain_per_step;
            if steps > l.max_update_steps as f64 {
                return Err(GmError::scene(format!(
                    "the largest accepted increment needs rve.update.max_increment / rve.update.max_strain_per_step = \
                     {} / {} = {steps:.4e} DEM steps, above the limit {}; raise max_strain_per_step, lower \
                     max_increment or raise rve.limits.max_update_steps",
                    u.max_increment, u.max_strain_per_step, l.max_update_steps
                )));
            }
        } else if !u.max_increment.is_finite() {
            return Err(GmError::scene(format!(
                "rve.update.max_increment = {} must be finite",
                u.max_increment
            )));
        }
        if u.relax_max_steps > l.max_update_steps {
            return Err(GmError::scene(format!(
                "rve.update.relax_max_steps = {} is above the limit {}; raise rve.limits.max_update_steps",
                u.relax_max_steps, l.max_update_steps
            )));
        }
        Ok(())
    }

    /// Estimated mean overlap over mean radius at `p0`: `2 p0 t / (Ec r̄)`.
    pub fn overlap_estimate(&self) -> f64 {
        2.0 * self.packing.p0 * self.particles.thickness()
            / (self.contact.ec * self.particles.mean_radius())
    }
}
