//! The typed content of `summary.json`. Written through a `serde_json::Value`, whose object keys
//! are sorted, so the file lists the keys alphabetically whatever the field order here. `None`
//! and non-finite numbers are written as `null`.

use crate::analysis::{NetworkStats, Snapshot};
use serde::Serialize;

/// The whole summary of a run (definitions: docs/biaxial-host.md).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub title: String,
    /// `completed`, `stopped` or `failed: <message>`.
    pub status: String,
    pub library: String,
    /// `<nx>x<ny>`.
    pub mesh: String,
    pub gauss_points: usize,
    pub platens: String,
    pub confining_pressure: f64,
    pub axial_strain_final: f64,
    pub peak_deviatoric_stress: f64,
    pub axial_strain_at_peak: f64,
    pub final_deviatoric_stress: Option<f64>,
    pub localization_onset_axial_strain: Option<f64>,
    pub localization_onset_increment: Option<usize>,
    pub band_angle_deg: Option<f64>,
    pub band_signed_angle_deg: Option<f64>,
    pub band_elongation: Option<f64>,
    pub band_cells: usize,
    pub fa_inside_band: Option<f64>,
    pub fa_outside_band: Option<f64>,
    pub fa_high_strain_at_onset: Option<f64>,
    pub fa_rest_at_onset: Option<f64>,
    pub force_networks: Option<ForceNetworks>,
    pub increments: usize,
    pub newton_iterations: usize,
    pub newton_iterations_per_increment: f64,
    pub cutbacks: usize,
    pub accepted_unconverged: usize,
    /// `solver.accept_tolerance` of the scene (stated for Q1, docs/hosts.md).
    pub accept_tolerance: f64,
    /// The footprint ratio ρ of this discretization (1 for Q1 and B-bar) and the tolerance the
    /// run accepted under, `ρ · accept_tolerance` (the same keys as the other hosts').
    pub footprint_ratio: f64,
    pub accept_tolerance_effective: f64,
    pub rve_updates: u64,
    pub dem_steps: f64,
    pub dem_steps_per_rve_update: f64,
    pub wall_s: f64,
    pub material_s: f64,
    pub fem_and_output_s: f64,
    pub material_fraction: f64,
    pub material_wall_s_per_rve_update: f64,
    pub resumed: bool,
    pub ellipticity_loss_axial_strain: Option<f64>,
    pub ellipticity_band_inclination_deg: Option<f64>,
    pub ellipticity_probe_s: f64,
    pub branch_switch_axial_strain: Option<f64>,
    pub branch_switch_eigenvalue_ratio: Option<f64>,
    pub fa_band_history: Option<FaBandHistory>,
    pub snapshots: Vec<Snapshot>,
    pub band_selection: Option<BandSelection>,
    pub localization_window: f64,
}

/// The force networks of the two pictured Gauss points, outside and inside the band.
#[derive(Clone, Debug, Serialize)]
pub struct ForceNetworks {
    pub outside_gp: usize,
    pub inside_gp: usize,
    pub outside: NetworkStats,
    pub inside: NetworkStats,
}

/// `Fa` inside minus outside the final high-strain zone along the run (`fa_history.csv`).
#[derive(Clone, Debug, Serialize)]
pub struct FaBandHistory {
    pub max_inside_minus_outside: f64,
    pub at_axial_strain: f64,
    pub last_axial_strain_inside_higher: Option<f64>,
}

/// How early the final strain pattern was selected (`band_selection.csv`).
#[derive(Clone, Debug, Serialize)]
pub struct BandSelection {
    pub threshold: f64,
    pub pattern_fixed_from_axial_strain: Option<f64>,
    pub r_at_snapshots: Vec<SnapshotCorrelation>,
    pub r_at_onset: Option<f64>,
}

/// The correlation with the final pattern at one snapshot.
#[derive(Clone, Debug, Serialize)]
pub struct SnapshotCorrelation {
    pub target: f64,
    pub axial_strain: f64,
    pub r: Option<f64>,
}
