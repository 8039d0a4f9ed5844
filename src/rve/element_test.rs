//! Element tests on one RVE: drained biaxial compression, isotropic compression, simple
//! shear and a prescribed strain path, recorded as a table of homogenized states.
//!
//! Signs: stresses and strains tension/extension positive; `p`, `εv` compression positive.

use super::driver::{Control, Servo};
use super::homogenize::homogenize;
use crate::dem::Assembly;
use crate::error::{GmError, GmResult};
use crate::math::{deviatoric_strain, Voigt};
use serde::{Deserialize, Serialize};

/// The periodic cell's shear condition during a biaxial or isotropic element test.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellShear {
    /// The cell's shear strain is held at zero (`γxy = 0`, no cell rotation): the standard
    /// periodic biaxial test (YADE's `PeriTriaxController` with a diagonal strain rate) and the
    /// strain a Gauss point on a symmetry axis of an FEM sample sees. The shear stress is
    /// whatever the packing carries.
    #[default]
    Fixed,
    /// The shear stress is servo-held at zero (`σxy = 0`): the cell shears freely, so an RVE
    /// can localize into one shear band across the period.
    Free,
}

impl CellShear {
    /// The control of the xy component.
    fn control(self) -> Control {
        match self {
            CellShear::Fixed => Control::StrainPerStep(0.0),
            CellShear::Free => Control::Stress(0.0),
        }
    }
}

/// Which element test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ElementTest {
    /// Axial (yy) compression to `axial_strain` (> 0, compression) at constant lateral stress
    /// `σxx = −confining` (Pa, compression positive), with the cell's shear condition `shear`
    /// (default: fixed, `γxy = 0`).
    Biaxial {
        axial_strain: f64,
        confining: f64,
        #[serde(default)]
        shear: CellShear,
    },
    /// Isotropic compression from the current state to mean stress `p_final` (Pa, compression
    /// positive), with the cell's shear condition `shear` (default: fixed).
    Isotropic {
        p_final: f64,
        #[serde(default)]
        shear: CellShear,
    },
    /// Simple shear to engineering shear strain `shear_strain` at constant normal stress
    /// `σyy = −normal_stress` and `εxx = 0`.
    SimpleShear {
        shear_strain: f64,
        normal_stress: f64,
    },
    /// Strain path: total Voigt strain (engineering shear) applied proportionally.
    StrainPath { strain: Voigt },
}

/// One recorded row.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Record {
    pub step: u64,
    /// Cell strain since the start of the test, `F − I` with `F = H H_start⁻¹` (Voigt:
    /// `Fxx − 1`, `Fyy − 1`, `Fxy + Fyx`; extension positive). For a biaxial test `−strain[1]`
    /// is the engineering axial strain.
    pub strain: Voigt,
    pub stress: Voigt,
    pub p: f64,
    pub q: f64,
    /// Volumetric (area) strain since the start, `1 − det F = −ΔA/A₀` (compression positive):
    /// exact at any strain, and `e = (1 + e₀)(1 − εv) − 1`. (The small-strain sum
    /// `−(εxx + εyy)` differs from it by `εxx·εyy − …`, more than 1 % at 10 % axial strain.)
    pub eps_v: f64,
    pub eps_q: f64,
    pub void_ratio: f64,
    pub coordination: f64,
    pub coordination_nonrattler: f64,
    pub fabric: Voigt,
    pub fa: f64,
    pub unbalanced: f64,
    pub kinetic_energy: f64,
}

impl Record {
    pub const CSV_HEADER: &'static str = "step,eps_xx,eps_yy,gamma_xy,sigma_xx,sigma_yy,sigma_xy,p,q,eps_v,eps_q,void_ratio,coordination,coordination_nonrattler,phi_xx,phi_yy,phi_xy,Fa,unbalanced,kinetic_energy";
    pub fn csv_row(&self) -> String {
        let v = [
            self.strain[0],
            self.strain[1],
            self.strain[2],
            self.stress[0],
            self.stress[1],
            self.stress[2],
            self.p,
            self.q,
            self.eps_v,
            self.eps_q,
            self.void_ratio,
            self.coordination,
            self.coordination_nonrattler,
            self.fabric[0],
            self.fabric[1],
            self.fabric[2],
            self.fa,
            self.unbalanced,
            self.kinetic_energy,
        ];
        let mut s = self.step.to_string();
        for x in v {
            s.push(',');
            s.push_str(&format!("{x:.9e}"));
        }
        s
    }
}

/// Summary of an element test.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ElementSummary {
    /// Void ratio at the start.
    pub e0: f64,
    /// Peak of q/p smoothed over ±0.5 % strain, and the strain where it occurs.
    pub peak_q_over_p: f64,
    pub axial_strain_at_peak: f64,
    /// Mean q/p over the last 20 % of the test (residual value).
    pub final_q_over_p: f64,
    /// Final εv (compression positive: negative means net dilation).
    pub final_volumetric_strain: f64,
    /// Largest εv reached (compression positive).
    pub max_contraction: f64,
    /// Coordination number at the end (all discs, and without rattlers).
    pub final_coordination: f64,
    pub final_coordination_nonrattler: f64,
    /// The cell's shear condition (biaxial and isotropic tests; `None` for simple shear and
    /// strain paths, where the test prescribes the shear strain).
    pub cell_shear: Option<CellShear>,
    /// Largest `|γxy|` and largest `|σxy|/p` over the records.
    pub max_abs_shear_strain: f64,
    pub max_abs_shear_stress_ratio: f64,
    pub dem_steps: u64,
    pub wall_s: f64,
}

fn record(a: &Assembly, step: u64, h_start: &crate::math::Mat2) -> Record {
    let h = homogenize(a);
    let f = a.cell.h * h_start.try_inverse().unwrap();
    let strain = [f[(0, 0)] - 1.0, f[(1, 1)] - 1.0, f[(0, 1)] + f[(1, 0)]];
    Record {
        step,
        strain,
        stress: h.stress,
        p: h.p,
        q: h.q,
        eps_v: 1.0 - f.determinant(),
        eps_q: deviatoric_strain(&strain),
        void_ratio: h.void_ratio,
        coordination: h.coordination,
        coordination_nonrattler: h.coordination_nonrattler,
        fabric: h.fabric,
        fa: h.fa,
        unbalanced: h.unbalanced,
        kinetic_energy: h.kinetic_energy,
    }
}

/// Run an element test with strain `rate` per DEM step (largest component), recording every
/// `record_every` steps; `progress(done, total)` is called at each record.
pub fn run_element_test(
    a: &mut Assembly,
    test: &ElementTest,
    rate: f64,
    record_every: u64,
    progress: &mut dyn FnMut(u64, u64),
) -> GmResult<(Vec<Record>, ElementSummary)> {
    let t0 = std::time::Instant::now();
    if !(rate > 0.0 && rate < 1e-2) {
        return Err(GmError::input(format!(
            "strain rate per step must be in (0, 1e-2), got {rate}"
        )));
    }
    let h_start = a.cell.h;
    let steps0 = a.steps;
    let e0 = homogenize(a).void_ratio;
    let mut rows = vec![record(a, 0, &h_start)];
    let mut servo = Servo::new(a, 1.0, rate);
    let every = record_every.max(1);
    // Tests of a fixed step count give their controls and count to the one loop below.
    let fixed: Option<([Control; 3], u64)> = match *test {
        ElementTest::Biaxial {
            axial_strain,
            confining,
            shear,
        } => {
            let n = (axial_strain.abs() / rate).ceil() as u64;
            // Per-step factor so that the engineering axial strain after n steps is exact.
            let per_step = 1.0 - (1.0 - axial_strain).powf(1.0 / n as f64);
            let ctrl = [
                Control::Stress(-confining),
                Control::StrainPerStep(-per_step),
                shear.control(),
            ];
            // The servo's rate limit must let it follow dilation.
            servo.max_strain_per_step = 5.0 * rate;
            Some((ctrl, n))
        }
        ElementTest::SimpleShear {
            shear_strain,
            normal_stress,
        } => {
            let n = (shear_strain.abs() / rate).ceil() as u64;
            let ctrl = [
                Control::StrainPerStep(0.0),
                Control::Stress(-normal_stress),
                Control::StrainPerStep(shear_strain / n as f64),
            ];
            servo.max_strain_per_step = 5.0 * rate;
            Some((ctrl, n))
        }
        ElementTest::Isotropic { p_final, shear } => {
            let ctrl = [
                Control::Stress(-p_final),
                Control::Stress(-p_final),
                shear.control(),
            ];
            let max_steps = 2_000_000u64;
            let mut k = 0;
            loop {
                servo.step(a, &ctrl)?;
                k += 1;
                let s = servo.stress;
                let done = ((s[0] + p_final).abs()).max((s[1] + p_final).abs()) < 0.005 * p_final;
                if k % every == 0 || done {
                    rows.push(record(a, k, &h_start));
                    progress(k, max_steps);
                }
                if done {
                    break;
                }
                if k >= max_steps {
                    return Err(GmError::rve("isotropic compression did not reach p_final"));
                }
            }
            None
        }
        ElementTest::StrainPath { strain } => {
            let m = strain.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let n = (m / rate).ceil().max(1.0) as u64;
            let ctrl = [
                Control::StrainPerStep(strain[0] / n as f64),
                Control::StrainPerStep(strain[1] / n as f64),
                Control::StrainPerStep(strain[2] / n as f64),
            ];
            Some((ctrl, n))
        }
    };
    if let Some((ctrl, n)) = fixed {
        for k in 1..=n {
            servo.step(a, &ctrl)?;
            if k % every == 0 || k == n {
                rows.push(record(a, k, &h_start));
                progress(k, n);
            }
        }
    }
    // q/p smoothed over a window of 1 % axial (or major) strain, so that the peak is the
    // material's and not one stick-slip event; the residual is the mean over the last 20 %.
    let measure = |r: &Record| -> f64 { r.strain.iter().fold(0.0f64, |m, v| m.max(v.abs())) };
    let ratio: Vec<f64> = rows
        .iter()
        .map(|r| if r.p > 0.0 { r.q / r.p } else { 0.0 })
        .collect();
    let strain: Vec<f64> = rows.iter().map(measure).collect();
    let total = strain.last().copied().unwrap_or(0.0);
    let window = 0.005;
    let mut peak = 0.0;
    let mut at_peak = 0.0;
    for k in 0..rows.len() {
        let (mut sum, mut cnt) = (0.0, 0);
        for m in 0..rows.len() {
            if (strain[m] - strain[k]).abs() <= window {
                sum += ratio[m];
                cnt += 1;
            }
        }
        let avg = sum / cnt as f64;
        if avg > peak {
            peak = avg;
            at_peak = strain[k];
        }
    }
    let tail: Vec<f64> = (0..rows.len())
        .filter(|&k| strain[k] >= 0.8 * total)
        .map(|k| ratio[k])
        .collect();
    let residual = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
    let max_contraction = rows.iter().fold(0.0f64, |m, r| m.max(r.eps_v));
    let last = rows.last().unwrap();
    let cell_shear = match *test {
        ElementTest::Biaxial { shear, .. } | ElementTest::Isotropic { shear, .. } => Some(shear),
        _ => None,
    };
    let max_abs_shear_strain = rows.iter().fold(0.0f64, |m, r| m.max(r.strain[2].abs()));
    let max_abs_shear_stress_ratio = rows
        .iter()
        .filter(|r| r.p > 0.0)
        .fold(0.0f64, |m, r| m.max(r.stress[2].abs() / r.p));
    let summary = ElementSummary {
        e0,
        peak_q_over_p: peak,
        axial_strain_at_peak: at_peak,
        final_q_over_p: residual,
        final_volumetric_strain: last.eps_v,
        max_contraction,
        final_coordination: last.coordination,
        final_coordination_nonrattler: last.coordination_nonrattler,
        cell_shear,
        max_abs_shear_strain,
        max_abs_shear_stress_ratio,
        dem_steps: a.steps - steps0,
        wall_s: t0.elapsed().as_secs_f64(),
    };
    Ok((rows, summary))
}
