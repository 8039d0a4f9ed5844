//! Driving an RVE: the strain-driven update a Gauss point needs, relaxation, and mixed
//! strain/stress control for element tests.
//!
//! Strain increments are Voigt (xx, yy, xy) with engineering shear, tension positive; an
//! optional spin `Δω` (rad, counter-clockwise) adds a rigid rotation. The cell follows the
//! small-strain displacement gradient `G = [[Δεxx, Δγ/2 − Δω], [Δγ/2 + Δω, Δεyy]]` linearly
//! over `n` steps: `H_k = (I + (k/n) G) H_0`.

use super::homogenize::{elastic_tangent, unbalanced_ratio_of};
use super::scene::UpdateSpec;
use crate::dem::assembly::Readout;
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
    strain_update_with(a, dstrain, spin, spec, |_| ()).map(|(out, ())| out)
}

/// [`strain_update`], and `read` the final state (stress, tangent, …) from the step that made
/// it (a [`Readout`] of [`Assembly::step_and_read`]: no pass over the geometry; by passes when
/// the update took no step). Returns the outcome and what `read` returned.
///
/// What the update computes besides its DEM steps (docs/engine.md, "What an update
/// computes"): the unbalanced-force ratio after the last deformation step and after every 20
/// relaxation steps, each from the last step's own force evaluation, then `read` once, from
/// the same evaluation as the last ratio. Every value is bitwise the one the passes over the
/// contacts give ([`super::homogenize::unbalanced_ratio`], [`super::homogenize::stress_summary`],
/// …), so the relaxation stops where it did with them.
pub fn strain_update_with<R>(
    a: &mut Assembly,
    dstrain: &Voigt,
    spin: f64,
    spec: &UpdateSpec,
    read: impl FnOnce(&Readout<'_>) -> R,
) -> GmResult<(UpdateOutcome, R)> {
    let g = displacement_gradient(dstrain, spin);
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let n = deform_step_count(gmax, spec.max_strain_per_step);
    let h0 = a.cell.h;
    let gh = g * h0;
    let cell_at = |k: u64| h0 + gh * (k as f64 / n as f64);
    for k in 1..n {
        a.step(&cell_at(k))?;
    }
    let last = (n > 0).then(|| cell_at(n));
    let (relax_steps, unbalanced, r) = settle(
        a,
        last,
        spec.relax_max_steps,
        spec.unbalanced_tolerance,
        read,
    )?;
    Ok((
        UpdateOutcome {
            deform_steps: n,
            relax_steps,
            unbalanced,
        },
        r,
    ))
}

/// Relax at fixed cell until the unbalanced-force ratio is below `tolerance` (checked every
/// 20 steps) or `max_steps` steps. Returns the steps taken and the final ratio.
pub fn relax(a: &mut Assembly, max_steps: u64, tolerance: f64) -> GmResult<(u64, f64)> {
    settle(a, None, max_steps, tolerance, |_| ()).map(|(taken, ub, ())| (taken, ub))
}

/// Take the step to the cell `first` (if any), then relax at fixed cell until the
/// unbalanced-force ratio is below `tolerance` (checked after `first`, or at the start
/// without it, then every 20 steps) or `max_steps` relaxation steps; `read` the final state.
/// Each ratio comes from the force evaluation of the step before it ([`unbalanced_ratio_of`]).
/// Returns the relaxation steps, the final ratio and what `read` returned.
fn settle<R>(
    a: &mut Assembly,
    first: Option<Mat2>,
    max_steps: u64,
    tolerance: f64,
    read: impl FnOnce(&Readout<'_>) -> R,
) -> GmResult<(u64, f64, R)> {
    let mut taken = 0;
    let mut next = first;
    loop {
        let state = match next {
            Some(h) => a.step_and_read(&h)?,
            None => a.readout(),
        };
        let ub = unbalanced_ratio_of(&state);
        if !(ub > tolerance && taken < max_steps) {
            let r = read(&state);
            return Ok((taken, ub, r));
        }
        let h = a.cell.h;
        let chunk = 20.min(max_steps - taken);
        for _ in 1..chunk {
            a.step(&h)?;
        }
        next = Some(h);
        taken += chunk;
    }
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
    use crate::dem::assembly::geometry_passes;
    use crate::rve::homogenize::{
        elastic_tangent, stress_summary, summary_and_tangent_of, unbalanced_ratio,
    };

    fn rve() -> Assembly {
        let mut scene = crate::rve::RveScene::default();
        scene.particles.count = 150;
        crate::rve::generate(&scene, &mut |_, _| {}).unwrap().0
    }

    /// The relaxation checks the ratio from the steps' own evaluations; replayed with the
    /// pass over the geometry (`unbalanced_ratio`) every 20 steps, it is above the tolerance
    /// at every earlier check and bitwise the returned one at the check where it stopped.
    #[test]
    fn relaxation_stops_at_the_first_check_below_the_tolerance() {
        // A fast deformation, not relaxed: far from equilibrium.
        let spec = UpdateSpec {
            relax_max_steps: 0,
            max_strain_per_step: 2e-4,
            ..UpdateSpec::default()
        };
        let mut a = rve();
        strain_update(&mut a, &[0.0, -2e-3, 1e-3], 0.0, &spec).unwrap();
        let start = a.clone();
        let tol = 0.01;
        assert!(
            unbalanced_ratio(&a) > tol,
            "nothing to relax: {}",
            unbalanced_ratio(&a)
        );
        let passes = geometry_passes();
        let (taken, ub) = relax(&mut a, 4000, tol).unwrap();
        // One pass: the ratio before the first step (no step has evaluated this state).
        assert_eq!(geometry_passes(), passes + 1);
        assert!(
            ub <= tol && taken < 4000,
            "did not relax: {taken} steps, {ub}"
        );
        assert!(taken >= 60 && taken % 20 == 0, "{taken} steps");
        let mut b = start;
        let h = b.cell.h;
        for done in (20..=taken).step_by(20) {
            for _ in 0..20 {
                b.step(&h).unwrap();
            }
            let u = unbalanced_ratio(&b);
            if done < taken {
                assert!(u > tol, "{done} steps: {u} already below {tol}");
            } else {
                assert_eq!(u.to_bits(), ub.to_bits());
            }
        }
        assert_eq!(b.particles.x, a.particles.x);
        // A budget that ends before the tolerance: every step is taken.
        let mut c = rve();
        strain_update(&mut c, &[0.0, -2e-3, 1e-3], 0.0, &spec).unwrap();
        let (taken, ub) = relax(&mut c, 45, tol).unwrap();
        assert_eq!(taken, 45);
        assert!(ub > tol);
        assert_eq!(ub.to_bits(), unbalanced_ratio(&c).to_bits());
    }

    /// What an update reads of its final state comes from its last step with no pass over
    /// the geometry, bitwise the passes' values; an update without a step reads by passes.
    #[test]
    fn update_reads_its_final_state_from_its_last_step() {
        let spec = UpdateSpec::default();
        let mut a = rve();
        for de in [[0.0, -1e-3, 0.0], [3e-4, -2e-4, 5e-4], [0.0, 0.0, 0.0]] {
            let passes = geometry_passes();
            let (out, (from_step, (s, d9))) = strain_update_with(&mut a, &de, 0.0, &spec, |r| {
                (r.from_step(), summary_and_tangent_of(r, true))
            })
            .unwrap();
            let steps = out.deform_steps + out.relax_steps;
            assert_eq!(from_step, steps > 0);
            let expected = if steps == 0 { 2 } else { 0 };
            assert_eq!(geometry_passes() - passes, expected, "{de:?}: {out:?}");
            assert_eq!(s, stress_summary(&a));
            let t = elastic_tangent(&a);
            let bits = |d: &Voigt33| d.map(|r| r.map(f64::to_bits));
            assert_eq!(bits(&d9.unwrap()), bits(&t));
            assert_eq!(out.unbalanced.to_bits(), unbalanced_ratio(&a).to_bits());
        }
    }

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
