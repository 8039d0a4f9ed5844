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
