//! Driving an RVE: the strain-driven update a Gauss point needs, relaxation, and mixed
//! strain/stress control for element tests.
//!
//! Strain increments are Voigt (xx, yy, xy) with engineering shear, tension positive; an
//! optional spin `Δω` (rad, counter-clockwise) adds a rigid rotation. The cell follows the
//! small-strain displacement gradient `G = [[Δεxx, Δγ/2 − Δω], [Δγ/2 + Δω, Δεyy]]` linearly
//! over `n` steps: `H_k = (I + (k/n) G) H_0`.

use super::homogenize::{elastic_tangent, unbalanced_ratio};
use super::scene::UpdateSpec;
use crate::dem::Assembly;
use crate::error::GmResult;
use crate::math::{Mat2, Voigt, Voigt33};

/// Outcome of one strain-driven update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateOutcome {
    /// DEM steps while deforming.
    pub deform_steps: u64,
    /// DEM steps while relaxing at fixed cell.
    pub relax_steps: u64,
    /// Unbalanced-force ratio at the end.
    pub unbalanced: f64,
}

/// Displacement-gradient increment of a Voigt strain increment and a spin.
pub fn displacement_gradient(dstrain: &Voigt, spin: f64) -> Mat2 {
    Mat2::new(
        dstrain[0],
        0.5 * dstrain[2] - spin,
        0.5 * dstrain[2] + spin,
        dstrain[1],
    )
}

/// Relative slack of the deformation step count: `n` is the smallest count whose strain per
/// step is at most `max_strain_per_step · (1 + STEP_COUNT_SLACK)`.
///
/// Round increments (1e-3 at 1e-5 per step) put `max|G| / max_strain_per_step` on an integer,
/// where a last-bit difference of `Δε` (two hosts' interpolations, two Newton iterations) would
/// otherwise flip `n` by one and change the stress by the DEM's rate effect (~1e-5 relative).
/// With the slack, `n` changes only where the ratio crosses `k · (1 + slack)`, far from the
/// round numbers hosts use, and the strain per step exceeds the limit by at most 1e-9 relative.
pub(crate) const STEP_COUNT_SLACK: f64 = 1e-9;

/// Deformation steps for a displacement-gradient increment whose largest entry is `gmax`
/// (see [`STEP_COUNT_SLACK`]); 0 for a zero increment.
pub fn deform_step_count(gmax: f64, max_strain_per_step: f64) -> u64 {
    let ratio = gmax / max_strain_per_step;
    (ratio / (1.0 + STEP_COUNT_SLACK)).ceil() as u64
}

/// Apply `dstrain` (and `spin`) to the cell over `n = deform_step_count(max|G|, ..)` DEM
/// steps, then relax at fixed cell until the unbalanced-force ratio is below the tolerance
/// or `relax_max_steps` is reached.
pub fn strain_update(
    a: &mut Assembly,
    dstrain: &Voigt,
    spin: f64,
    spec: &UpdateSpec,
) -> GmResult<UpdateOutcome> {
    let g = displacement_gradient(dstrain, spin);
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let n = deform_step_count(gmax, spec.max_strain_per_step);
    let h0 = a.cell.h;
    let gh = g * h0;
    for k in 1..=n {
        let h = h0 + gh * (k as f64 / n as f64);
        a.step(&h)?;
    }
    let (relax_steps, unbalanced) = relax(a, spec.relax_max_steps, spec.unbalanced_tolerance)?;
    Ok(UpdateOutcome {
        deform_steps: n,
        relax_steps,
        unbalanced,
    })
}

/// Relax at fixed cell until the unbalanced-force ratio is below `tolerance` (checked every
/// 20 steps) or `max_steps` steps. Returns the steps taken and the final ratio.
pub fn relax(a: &mut Assembly, max_steps: u64, tolerance: f64) -> GmResult<(u64, f64)> {
    let h = a.cell.h;
    let mut taken = 0;
    let mut ub = unbalanced_ratio(a);
    while ub > tolerance && taken < max_steps {
        let chunk = 20.min(max_steps - taken);
        for _ in 0..chunk {
            a.step(&h)?;
        }
        taken += chunk;
        ub = unbalanced_ratio(a);
    }
    Ok((taken, ub))
}

/// Control of one Voigt component during a mixed-control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Control {
    /// Prescribed strain increment per DEM step (engineering shear for xy).
    StrainPerStep(f64),
    /// Servo-controlled stress target (Pa, tension positive).
    Stress(f64),
}

/// Stress servo: for a stress-controlled component `k`,
/// `Δε_k = clamp(gain·(σ*_k − σ_k)/D_kk, ±max_strain_per_step)` with `D_kk` the Eq. 9
/// stiffness, refreshed every `refresh_every` steps.
#[derive(Clone, Debug)]
pub struct Servo {
    pub gain: f64,
    pub max_strain_per_step: f64,
    pub refresh_every: u64,
    tangent: Voigt33,
    since_refresh: u64,
    /// Last stress seen (Pa, Voigt).
    pub stress: Voigt,
}

impl Servo {
    pub fn new(a: &Assembly, gain: f64, max_strain_per_step: f64) -> Self {
        Self {
            gain,
            max_strain_per_step,
            refresh_every: 50,
            tangent: elastic_tangent(a),
            since_refresh: 0,
            stress: a.stress(),
        }
    }

    /// One DEM step under mixed control. Returns the Voigt stress after the step.
    pub fn step(&mut self, a: &mut Assembly, ctrl: &[Control; 3]) -> GmResult<Voigt> {
        if self.since_refresh >= self.refresh_every {
            self.tangent = elastic_tangent(a);
            self.since_refresh = 0;
        }
        self.since_refresh += 1;
        let mut de = [0.0; 3];
        for k in 0..3 {
            de[k] = match ctrl[k] {
                Control::StrainPerStep(r) => r,
                Control::Stress(target) => {
                    let stiff = self.tangent[k][k].max(1e-12);
                    let raw = self.gain * (target - self.stress[k]) / stiff;
                    raw.clamp(-self.max_strain_per_step, self.max_strain_per_step)
                }
            };
        }
        let g = displacement_gradient(&de, 0.0);
        let h = (Mat2::identity() + g) * a.cell.h;
        let s = a.step_with_stress(&h)?;
        self.stress = [s[0], s[3], 0.5 * (s[1] + s[2])];
        Ok(self.stress)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_count_ignores_last_bit_changes_of_round_increments() {
        let rate = 1e-5;
        let de: f64 = 1e-3;
        let below = f64::from_bits(de.to_bits() - 4);
        let above = f64::from_bits(de.to_bits() + 4);
        for g in [below, de, above] {
            assert_eq!(deform_step_count(g, rate), 100, "{g:e}");
        }
        assert_eq!(deform_step_count(5e-4, 1e-5), 50);
        // A real excess still adds a step, and a zero increment takes none.
        assert_eq!(deform_step_count(1.0001e-3, rate), 101);
        assert_eq!(deform_step_count(0.0, rate), 0);
        assert_eq!(deform_step_count(1e-12, rate), 1);
    }

    #[test]
    fn strain_per_step_never_exceeds_the_limit_by_more_than_the_slack() {
        let rate = 3e-6;
        for i in 1..2000 {
            let g = i as f64 * 7.3e-7;
            let n = deform_step_count(g, rate);
            assert!(
                g / n as f64 <= rate * (1.0 + 2.0 * STEP_COUNT_SLACK),
                "{g:e} {n}"
            );
            assert!(
                n == 1 || g / (n - 1) as f64 > rate,
                "{g:e} {n}: one step too many"
            );
        }
    }
}
