//! What an RVE models: discs, contact law, integration, packing and update settings.
//! Every struct rejects unknown keys and has the paper's defaults (Table 1).

use crate::dem::{ContactParams, IntegrationParams, PhysicsParams};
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

/// Dimensionless contact stiffness `κ = Ec·r̄/(p0·t)` above which [`generate`](super::generate) compacts at a
/// softer `Ec` first (the paper's Table 1 at 300 kPa: κ ≈ 333).
///
/// Why: the compaction servo moves the cell by up to `rve.packing.max_strain_per_step` (1e-4)
/// per DEM step, and the time step follows `Ec` (`dt ∝ 1/√Ec`), so in units of the contact
/// strain `1/κ` the servo moves `1e-4·κ` per step: 0.03 at κ = 333, 330 at `Ec = 1e12` Pa.
/// A jamming packing is hit like a wall: measured on 60 discs, the kinetic energy stayed
/// above the elastic energy for 10⁶ steps and the packing did not settle within 3·10⁶.
pub(crate) const SOFT_PACKING_STIFFNESS: f64 = 1e4;

/// Largest accepted [`RveScene::time_step_number`], `dt_factor · √max(1, 3 νc)`. A single
/// contact is stable up to 2 (central differences, `ω dt < 2`); a disc with several contacts
/// has faster modes. Measured on dense 60- and 200-disc packings (docs/stability.md): stable at
/// 1.16 (`dt_factor` 0.8 with `νc` 0.7, `νc` 5 with 0.3, radius ratios 1–100), unstable at 1.30
/// and above (`dt_factor` 0.9 with `νc` 0.7, `νc` 7 with 0.3, ...). The defaults give 0.43.
pub(crate) const MAX_TIME_STEP_NUMBER: f64 = 1.2;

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
    /// Optional contact physics (`[rve.physics]`; all off by default), switched on once the
    /// packing is made (see `dem::PhysicsParams` and docs/physics.md).
    pub physics: PhysicsParams,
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
        self.check_time_step()?;
        self.physics.validate(
            self.contact.ec,
            p.thickness(),
            self.integration.skin_factor * p.mean_radius(),
        )?;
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
        if k.max_steps == 0 {
            return Err(GmError::scene(
                "rve.packing.max_steps must be >= 1 (the packing needs DEM steps to reach p0)",
            ));
        }
        if !(k.max_strain_per_step > 0.0 && k.max_strain_per_step < 1e-2) {
            return Err(GmError::scene(
                "rve.packing.max_strain_per_step must be in (0, 1e-2)",
            ));
        }
        if !(k.stress_tolerance > 0.0 && k.stress_tolerance < 1.0) {
            return Err(GmError::scene(
                "rve.packing.stress_tolerance must be in (0, 1) (relative to p0)",
            ));
        }
        if !(k.unbalanced_tolerance > 0.0 && k.unbalanced_tolerance < 1.0) {
            return Err(GmError::scene(
                "rve.packing.unbalanced_tolerance must be in (0, 1)",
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
        // The update's strain per DEM step against the contact strain 1/κ = p0·t/(Ec·r̄):
        // at the paper's stiffness 1e-5 per step is 0.003 of it; far above 1 the update is a
        // dynamic impact rather than a quasi-static step (measured at Ec = 1e12 Pa, κ = 3.3e6:
        // the stress after 2e-4 differs by 15 % between 1e-5 and 1e-6 per step).
        let per_contact_strain = u.max_strain_per_step * 2.0 / ratio;
        if per_contact_strain > 1.0 {
            warnings.push(format!(
                "rve.update.max_strain_per_step = {} is {per_contact_strain:.3e} times the contact strain \
                 p0·t/(Ec·r̄) = {:.3e}: updates are rate-dependent; lower it towards {:.3e}",
                u.max_strain_per_step,
                0.5 * ratio,
                0.5 * ratio * 0.03
            ));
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

    /// Stability number of the time step, `dt_factor · √max(1, 3 νc)`: the step over the
    /// period scale of the stiffest single-contact mode. The time step is
    /// `dt_factor · min √(m/(2 Ec r))`, which is `1/ω` of the normal mode of the stiffest
    /// contact a disc can have; the tangential spring `kt = νc kn` acting on the discs'
    /// translation and rotation (`I = m r²/2`) has `ω² = 3 kt/m_eff`, i.e. √(3 νc) times faster.
    pub fn time_step_number(&self) -> f64 {
        self.integration.dt_factor * (3.0 * self.contact.nu_c).max(1.0).sqrt()
    }

    /// Refuses a time step above the stable one before anything runs (see
    /// [`MAX_TIME_STEP_NUMBER`]).
    pub fn check_time_step(&self) -> GmResult<()> {
        let s = self.time_step_number();
        if s > MAX_TIME_STEP_NUMBER {
            let nu = self.contact.nu_c;
            let dtf_max = MAX_TIME_STEP_NUMBER / (3.0 * nu).max(1.0).sqrt();
            return Err(GmError::scene(format!(
                "time step above the stable one: rve.integration.dt_factor × √max(1, 3·rve.contact.nu_c) = {} × √max(1, {:.4}) \
                 = {s:.4} is above the limit {} (packed discs with several contacts go unstable \
                 there: the packing never settles); lower dt_factor to at most {dtf_max:.4} for nu_c = {nu}",
                self.integration.dt_factor,
                3.0 * nu,
                MAX_TIME_STEP_NUMBER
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
