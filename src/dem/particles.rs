//! Discs as structure-of-arrays. Each disc stands for a rod of thickness `t` (m) along z.

use serde::{Deserialize, Serialize};

/// Disc state. Positions are Cartesian (m) and may sit slightly outside the cell between
/// neighbour-list rebuilds; velocities are the **fluctuating** part `v' = v − L·x` (m/s);
/// `omega` is the total angular velocity (rad/s, counter-clockwise positive).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Particles {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub vx: Vec<f64>,
    pub vy: Vec<f64>,
    pub omega: Vec<f64>,
    /// Radius (m).
    pub r: Vec<f64>,
    /// 1/mass (1/kg), mass `ρ π r² t`.
    pub inv_m: Vec<f64>,
    /// 1/inertia (1/(kg m²)), inertia `½ m r²`.
    pub inv_i: Vec<f64>,
}

impl Particles {
    /// Discs at rest at the given centres and radii, for density `rho` (kg/m³) and thickness `t` (m).
    pub fn new(xy: &[[f64; 2]], radii: &[f64], rho: f64, t: f64) -> Self {
        let n = radii.len();
        assert_eq!(xy.len(), n);
        let mut p = Particles {
            x: xy.iter().map(|c| c[0]).collect(),
            y: xy.iter().map(|c| c[1]).collect(),
            vx: vec![0.0; n],
            vy: vec![0.0; n],
            omega: vec![0.0; n],
            r: radii.to_vec(),
            inv_m: vec![0.0; n],
            inv_i: vec![0.0; n],
        };
        p.set_mass(rho, t);
        p
    }

    /// Recompute masses and inertias for density `rho` and thickness `t`.
    pub fn set_mass(&mut self, rho: f64, t: f64) {
        for k in 0..self.len() {
            let r = self.r[k];
            let m = rho * std::f64::consts::PI * r * r * t;
            self.inv_m[k] = 1.0 / m;
            self.inv_i[k] = 1.0 / (0.5 * m * r * r);
        }
    }

    pub fn len(&self) -> usize {
        self.r.len()
    }

    pub fn is_empty(&self) -> bool {
        self.r.is_empty()
    }

    /// Total solid area `Σ π r²` (m²).
    pub fn solid_area(&self) -> f64 {
        self.r.iter().map(|r| std::f64::consts::PI * r * r).sum()
    }

    /// Kinetic energy of the fluctuating motion, translation + rotation (J).
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for k in 0..self.len() {
            let v2 = self.vx[k] * self.vx[k] + self.vy[k] * self.vy[k];
            e += 0.5 * v2 / self.inv_m[k] + 0.5 * self.omega[k] * self.omega[k] / self.inv_i[k];
        }
        e
    }

    pub fn max_radius(&self) -> f64 {
        self.r.iter().fold(0.0, |a: f64, &b| a.max(b))
    }

    pub fn mean_radius(&self) -> f64 {
        if self.is_empty() {
            0.0
        } else {
            self.r.iter().sum::<f64>() / self.len() as f64
        }
    }
}
