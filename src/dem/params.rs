//! Parameters of the contact law and of the time integration, validated once before a run.

use crate::error::{GmError, GmResult};
use serde::{Deserialize, Serialize};

/// Linear contact with Coulomb friction and Cundall local damping (paper Eqs. 3–5, Table 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactParams {
    /// Contact modulus `Ec` (Pa): normal stiffness `kn = Ec·r*` (N/m), `r* = 2 r1 r2/(r1 + r2)`.
    pub ec: f64,
    /// Stiffness ratio `νc = kt/kn`.
    pub nu_c: f64,
    /// Interparticle friction angle `φ` (rad): `|ft| ≤ fn·tan φ`.
    pub friction_angle: f64,
    /// Cundall local damping ratio `α` in [0, 1), applied to the fluctuating motion.
    pub damping: f64,
}

impl Default for ContactParams {
    fn default() -> Self {
        Self {
            ec: 100e6,
            nu_c: 0.7,
            friction_angle: 0.5,
            damping: 0.2,
        }
    }
}

impl ContactParams {
    pub fn validate(&self) -> GmResult<()> {
        if !(self.ec.is_finite() && self.ec > 0.0) {
            return Err(GmError::scene(format!(
                "contact.ec must be > 0 Pa, got {}",
                self.ec
            )));
        }
        if !(self.nu_c.is_finite() && self.nu_c >= 0.0) {
            return Err(GmError::scene(format!(
                "contact.nu_c must be >= 0, got {}",
                self.nu_c
            )));
        }
        if !(self.friction_angle >= 0.0 && self.friction_angle < std::f64::consts::FRAC_PI_2) {
            return Err(GmError::scene(format!(
                "contact.friction_angle must be in [0, pi/2) rad, got {}",
                self.friction_angle
            )));
        }
        if !(self.damping >= 0.0 && self.damping < 1.0) {
            return Err(GmError::scene(format!(
                "contact.damping must be in [0, 1), got {}",
                self.damping
            )));
        }
        Ok(())
    }
    /// Friction coefficient `tan φ`.
    pub fn mu(&self) -> f64 {
        self.friction_angle.tan()
    }
}

/// Knobs of the time integration and the neighbour search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegrationParams {
    /// Time step as a fraction of `min_i sqrt(m_i / (2 Ec r_i))` (the stiffest contact a disc can have).
    pub dt_factor: f64,
    /// Verlet skin as a fraction of the mean radius.
    pub skin_factor: f64,
}

impl Default for IntegrationParams {
    fn default() -> Self {
        Self {
            dt_factor: 0.3,
            skin_factor: 0.3,
        }
    }
}

impl IntegrationParams {
    pub fn validate(&self) -> GmResult<()> {
        if !(self.dt_factor > 0.0 && self.dt_factor <= 1.0) {
            return Err(GmError::scene(format!(
                "integration.dt_factor must be in (0, 1], got {}",
                self.dt_factor
            )));
        }
        if !(self.skin_factor > 0.0 && self.skin_factor <= 2.0) {
            return Err(GmError::scene(format!(
                "integration.skin_factor must be in (0, 2], got {}",
                self.skin_factor
            )));
        }
        Ok(())
    }
}

/// Optional contact physics (`[rve.physics]`, in a material scene `[law.rve.physics]`): each
/// part is off unless its table is given, and what is off costs nothing (the step runs the
/// plain linear–Coulomb kernel when all are off, and a kernel specialised for the active
/// combination otherwise; see `dem::physics`).
///
/// ```toml
/// [law.rve.physics.rolling]      # rolling spring k_r = beta·kt·r̄², |M| ≤ eta·r̄·fn
/// beta = 1.0
/// eta = 0.3
/// [law.rve.physics.viscous]      # contact dashpots as fractions of critical damping
/// normal = 0.05
/// shear = 0.0
/// [law.rve.physics.cohesion]     # bonds at the contacts of the packed state
/// normal_strength = 1e6          # Pa: tension limit σn·r*·t
/// shear_strength = 1e6           # Pa: shear limit σs·r*·t
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsParams {
    pub rolling: Option<RollingParams>,
    pub viscous: Option<ViscousParams>,
    pub cohesion: Option<CohesionParams>,
}

/// Rolling resistance: a rolling spring on the relative rotation `θr = ∫(ωi − ωj) dt` of the
/// pair, `M = −kr·θr` on `i` (`+kr·θr` on `j`), `kr = β·kt·r̄²` with `r̄ = ri rj/(ri + rj)`,
/// capped at `|M| ≤ η·r̄·fn` (the moment slides at the cap, as the tangential spring does).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RollingParams {
    /// `β` (–): rolling stiffness relative to `kt·r̄²`, > 0.
    pub beta: f64,
    /// `η` (–): rolling-friction coefficient, ≥ 0.
    pub eta: f64,
}

/// Viscous contact damping: dashpots `cn = 2ζn √(m* kn)` on the normal and
/// `ct = 2ζt √(m* kt)` on the tangential relative velocity, `m* = mi mj/(mi + mj)`. An
/// unbonded contact never pulls (the normal force is floored at 0) and the tangential force,
/// dashpot included, stays within the Coulomb limit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViscousParams {
    /// `ζn` (fraction of critical damping of the normal spring), in [0, 1].
    pub normal: f64,
    /// `ζt` (fraction of critical damping of the tangential spring), in [0, 0.3].
    pub shear: f64,
}

impl Default for ViscousParams {
    fn default() -> Self {
        Self {
            normal: 0.0,
            shear: 0.0,
        }
    }
}

/// Contact cohesion: every pair touching when the physics is switched on (the packed state)
/// is bonded. A bond carries tension (`fn < 0`) up to `σn·r*·t` and a tangential force up to
/// `σs·r*·t` (`r* = 2 ri rj/(ri + rj)`, `t` the thickness) with no Coulomb cap; beyond either
/// it breaks for good and the pair becomes a plain frictional contact (no tension).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CohesionParams {
    /// `σn` (Pa), > 0.
    pub normal_strength: f64,
    /// `σs` (Pa), > 0.
    pub shear_strength: f64,
}

impl PhysicsParams {
    /// The six coefficients `[β, η, ζn, ζt, σn, σs]`, 0 for a part that is off (the order of the
    /// saved physics block).
    pub fn coefficients(&self) -> [f64; 6] {
        let (beta, eta) = self
            .rolling
            .as_ref()
            .map_or((0.0, 0.0), |r| (r.beta, r.eta));
        let (zn, zt) = self
            .viscous
            .as_ref()
            .map_or((0.0, 0.0), |v| (v.normal, v.shear));
        let (sn, ss) = self
            .cohesion
            .as_ref()
            .map_or((0.0, 0.0), |c| (c.normal_strength, c.shear_strength));
        [beta, eta, zn, zt, sn, ss]
    }

    /// Nothing asked for: the plain law.
    pub fn is_off(&self) -> bool {
        self.rolling.is_none() && self.viscous.is_none() && self.cohesion.is_none()
    }

    /// Check the values; `ec` (Pa), `thickness` and `skin` (m) bound the gap a bond may open
    /// before it breaks (it must stay well inside the Verlet skin: `σn·t/Ec < skin/2`).
    pub fn validate(&self, ec: f64, thickness: f64, skin: f64) -> GmResult<()> {
        let bad =
            |what: &str, v: f64| Err(GmError::scene(format!("physics.{what} out of range: {v}")));
        if let Some(r) = &self.rolling {
            if !(r.beta.is_finite() && r.beta > 0.0) {
                return bad("rolling.beta (must be > 0)", r.beta);
            }
            if !(r.eta.is_finite() && r.eta >= 0.0) {
                return bad("rolling.eta (must be >= 0)", r.eta);
            }
        }
        if let Some(v) = &self.viscous {
            if !(0.0..=1.0).contains(&v.normal) {
                return bad("viscous.normal (must be in [0, 1])", v.normal);
            }
            // The tangential dashpot also damps the discs' rotation, which several contacts
            // share (effective mass per contact about m/3 per contact): above about 0.4 the
            // explicit step of the default time step goes unstable (measured on the default
            // dense packing), so the limit is kept at 0.3.
            if !(0.0..=0.3).contains(&v.shear) {
                return bad(
                    "viscous.shear (must be in [0, 0.3]: the explicit step is unstable above)",
                    v.shear,
                );
            }
        }
        if let Some(c) = &self.cohesion {
            for (name, s) in [
                ("cohesion.normal_strength", c.normal_strength),
                ("cohesion.shear_strength", c.shear_strength),
            ] {
                if !(s.is_finite() && s > 0.0) {
                    return bad(&format!("{name} (Pa, must be > 0)"), s);
                }
            }
            // A bond in tension opens a gap of σn·t/Ec before it breaks.
            let gap = c.normal_strength * thickness / ec;
            if skin.is_finite() && gap >= 0.5 * skin {
                return Err(GmError::scene(format!(
                    "physics.cohesion.normal_strength {} Pa lets a bond open {gap:e} m before it \
                     breaks, more than half the Verlet skin {skin:e} m (limit σn < {:e} Pa)",
                    c.normal_strength,
                    0.5 * skin * ec / thickness
                )));
            }
        }
        Ok(())
    }
}
