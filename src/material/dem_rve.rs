//! The DEM RVE as a constitutive model (`kind = "dem_rve"`): one periodic disc assembly per
//! material point, driven by the point's strain increment (paper: "Solution procedure").
//!
//! ```toml
//! [law]
//! kind = "dem_rve"
//! points = "identical"      # identical: every point copies one packing prepared at model
//!                           # creation (the paper); seeded: each point packs its own with
//!                           # seed = rve.packing.seed + point_id
//! # packing_file = "out/packing.json"   # optional: a packing written by `grainmat pack`
//! # own_packing = [12, 13, 14, 15]      # with identical points: these point ids pack their own
//! #                                     # (seed + point_id), an imperfection of the sample
//! consistent_perturbation = 1e-4        # strain of the perturbations of the consistent tangent
//! [law.rve.particles]
//! count = 400
//! ```
//!
//! Signs: tension positive; the state variables `p`, `eps_v` are compression positive.

use super::{check_increment, MaterialPoint, Model, Response, TangentKind};
use crate::dem::assembly::Readout;
use crate::dem::Assembly;
use crate::error::{ErrorKind, GmError, GmResult};
use crate::math::{
    deviatoric_strain, deviatoric_stress, mean_stress, volumetric_strain, Voigt, Voigt33,
};
use crate::rve::driver::strain_update_with;
use crate::rve::homogenize::{
    elastic_tangent, homogenize, homogenize_known_unbalanced, stress_summary,
    summary_and_tangent_of, Homogenized, StressSummary,
};
use crate::rve::{generate, RveScene, UpdateSpec};
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;

/// How points get their packing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PointMode {
    #[default]
    Identical,
    Seeded,
}

/// Parameters of the `dem_rve` law.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemRveParams {
    #[serde(default)]
    pub points: PointMode,
    #[serde(default)]
    pub packing_file: Option<String>,
    /// With `points = "identical"`: ids of the points that pack their own assembly as in
    /// `seeded` mode (seed + point id) instead of copying the shared one — an imperfection in
    /// an otherwise homogeneous sample. Empty by default.
    #[serde(default)]
    pub own_packing: Vec<u64>,
    #[serde(default = "default_perturbation")]
    pub consistent_perturbation: f64,
    #[serde(default)]
    pub rve: RveScene,
}

fn default_perturbation() -> f64 {
    1e-4
}

/// Names of the state variables, in order.
pub const STATE_NAMES: [&str; 20] = [
    "p",
    "q",
    "eps_v",
    "eps_q",
    "void_ratio",
    "coordination",
    "coordination_nonrattler",
    "fabric_xx",
    "fabric_yy",
    "fabric_xy",
    "Fa",
    "unbalanced",
    "dem_steps",
    "contacts",
    "sliding_fraction",
    "kinetic_energy",
    "stress_antisym",
    "strain_xx",
    "strain_yy",
    "gamma_xy",
];

/// The model: scene plus (for identical points) the prepared packing.
pub struct DemRve {
    params: DemRveParams,
    tangent: TangentKind,
    threads: usize,
    template: Option<Assembly>,
}

impl DemRve {
    /// Validate the scene and, for identical points, prepare the packing once (from
    /// `packing_file` or by generation). Generation of a 2000-disc packing takes seconds.
    pub fn new(params: DemRveParams, tangent: TangentKind, threads: usize) -> GmResult<Self> {
        params.rve.validate()?;
        if !(params.consistent_perturbation > 0.0 && params.consistent_perturbation < 1e-2) {
            return Err(GmError::scene(
                "law.consistent_perturbation must be in (0, 1e-2)",
            ));
        }
        if params.points == PointMode::Seeded && !params.own_packing.is_empty() {
            return Err(GmError::scene(
                "law.own_packing is for points = \"identical\" (seeded points all pack their own)",
            ));
        }
        let template = match (&params.packing_file, params.points) {
            (Some(path), _) => Some(load_packing_file(path)?),
            (None, PointMode::Identical) => Some(generate(&params.rve, &mut |_, _| {})?.0),
            (None, PointMode::Seeded) => None,
        };
        Ok(Self {
            params,
            tangent,
            threads,
            template,
        })
    }

    fn point_from(&self, state: DemState) -> DemPoint {
        DemPoint {
            spec: self.params.rve.update.clone(),
            tangent: self.tangent,
            perturbation: self.params.consistent_perturbation,
            states: super::Staged::new(state),
            pending: None,
        }
    }
}

/// Read a packing written by `grainmat pack` (JSON of an [`Assembly`]).
pub fn load_packing_file(path: &str) -> GmResult<Assembly> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| GmError::new(ErrorKind::Io, format!("packing_file {path}: {e}")))?;
    let a: Assembly = serde_json::from_str(&text).map_err(|e| {
        GmError::scene(format!(
            "packing_file {path} is not a grainmat packing: {e}"
        ))
    })?;
    Ok(a)
}

/// The state of one point: the assembly, the applied strain, and what updates need of the
/// homogenization (stress, contact count) at once; the rest of [`Homogenized`] (fabric,
/// coordination, rattlers, …) only when read (docs/engine.md, "Outputs only when read").
#[derive(Clone)]
struct DemState {
    assembly: Assembly,
    /// Accumulated applied strain (Voigt, engineering shear).
    strain: Voigt,
    /// Love stress and contact count of `assembly` (bitwise those of `homog`).
    summary: StressSummary,
    /// The unbalanced-force ratio of `assembly` when known (the one its update's relaxation
    /// computed at the final state, bitwise [`Homogenized::unbalanced`]); saves the net-force
    /// sums when `homog` is computed.
    unbalanced: Option<f64>,
    /// Every homogenized quantity of `assembly`, computed on first read (state vector, save).
    homog: OnceLock<Homogenized>,
    /// DEM step count of the assembly when the point was created, plus the steps of the
    /// earlier links of warm-started updates (so `assembly.steps − steps0`, the `dem_steps`
    /// state variable, grows by exactly the steps of each update).
    steps0: u64,
}

impl DemState {
    /// A state of `assembly` whose homogenization is computed when read.
    fn new(assembly: Assembly, strain: Voigt, steps0: u64, unbalanced: Option<f64>) -> Self {
        Self {
            summary: stress_summary(&assembly),
            assembly,
            strain,
            unbalanced,
            homog: OnceLock::new(),
            steps0,
        }
    }

    /// Every homogenized quantity, bitwise [`homogenize`] of the assembly (computed once).
    fn homog(&self) -> &Homogenized {
        self.homog.get_or_init(|| match self.unbalanced {
            Some(u) => homogenize_known_unbalanced(&self.assembly, u),
            None => homogenize(&self.assembly),
        })
    }

    /// The assembly changed (an update): its stress summary (given) and the unbalanced ratio
    /// of its relaxation; the homogenization is dropped until read again.
    fn updated(&mut self, summary: StressSummary, unbalanced: f64) {
        self.summary = summary;
        self.unbalanced = Some(unbalanced);
        self.homog = OnceLock::new();
    }
}

/// The saved form of a [`DemState`]: field names and order are the payload format (unchanged
/// by the lazy homogenization: the full [`Homogenized`] is written).
#[derive(Serialize)]
struct DemStateOut<'a> {
    assembly: &'a Assembly,
    strain: &'a Voigt,
    homog: &'a Homogenized,
    steps0: u64,
}

#[derive(Deserialize)]
struct DemStateIn {
    assembly: Assembly,
    strain: Voigt,
    homog: Homogenized,
    steps0: u64,
}

impl Serialize for DemState {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        DemStateOut {
            assembly: &self.assembly,
            strain: &self.strain,
            homog: self.homog(),
            steps0: self.steps0,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for DemState {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let w = DemStateIn::deserialize(d)?;
        Ok(Self {
            summary: StressSummary {
                stress: w.homog.stress,
                contacts: w.homog.contacts,
                stress_antisym: w.homog.stress_antisym,
                normals_finite: crate::math::all_finite(&w.homog.fabric),
            },
            unbalanced: Some(w.homog.unbalanced),
            homog: OnceLock::from(w.homog),
            assembly: w.assembly,
            strain: w.strain,
            steps0: w.steps0,
        })
    }
}

struct DemPoint {
    spec: UpdateSpec,
    tangent: TangentKind,
    perturbation: f64,
    states: super::Staged<DemState>,
    /// The pending trial's increment (the strain it was deformed by from the committed state)
    /// and its unbalanced-force ratio after relaxation; `None` without a pending update.
    pending: Option<Pending>,
}

#[derive(Clone, Copy)]
struct Pending {
    increment: Voigt,
    unbalanced: f64,
}

/// Where an update starts.
enum Start {
    /// The committed state, deformed by the whole increment.
    Cold,
    /// The pending trial, deformed by this difference of the increments.
    Warm(Voigt),
    /// The pending trial as it is (the increments are equal, or closer than `warm_skip`).
    Reuse,
}

impl DemPoint {
    fn latest(&self) -> &DemState {
        self.states.latest()
    }

    /// Where an update starts (docs/engine.md, "Warm start"): cold (the committed state
    /// deformed by the whole increment) unless `rve.update.warm_start > 0` and an update is
    /// pending whose increment is close to `dstrain`.
    fn start(&self, dstrain: &Voigt) -> Start {
        let (Some(pending), Some(_)) = (&self.pending, &self.states.trial) else {
            return Start::Cold;
        };
        if self.spec.warm_start <= 0.0 {
            return Start::Cold;
        }
        let diff = [
            dstrain[0] - pending.increment[0],
            dstrain[1] - pending.increment[1],
            dstrain[2] - pending.increment[2],
        ];
        let dmax = diff.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let gmax = dstrain.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if dmax == 0.0 || dmax <= self.spec.warm_skip {
            Start::Reuse
        } else if dmax <= self.spec.warm_start * gmax {
            Start::Warm(diff)
        } else {
            Start::Cold
        }
    }

    /// The pending trial, taken out of the point (which is left without a pending update).
    fn take_trial(&mut self) -> DemState {
        self.pending = None;
        self.states.trial.take().expect("start() checked the trial")
    }

    /// Update with an explicit tangent kind.
    pub fn update_kind(&mut self, dstrain: &Voigt, kind: TangentKind) -> GmResult<Response> {
        check_increment(dstrain, self.spec.max_increment)?;
        // The stress and contact count of the new state, and (with the elastic or secant
        // tangent asked for) Eq. 9, in one visit of its contacts from the last step's own
        // force evaluation (no pass over the geometry); the rest of the homogenization waits
        // until the state is read (`DemState::homog`).
        let eq9_wanted = matches!(kind, TangentKind::Elastic | TangentKind::Secant);
        let read = |r: &Readout<'_>| summary_and_tangent_of(r, eq9_wanted);
        let (trial, increment, unbalanced, eq9) = match self.start(dstrain) {
            Start::Cold => {
                let mut trial = self.states.committed.clone();
                let (out, (summary, eq9)) =
                    strain_update_with(&mut trial.assembly, dstrain, 0.0, &self.spec, read)?;
                for k in 0..3 {
                    trial.strain[k] += dstrain[k];
                }
                trial.updated(summary, out.unbalanced);
                (trial, *dstrain, out.unbalanced, eq9)
            }
            Start::Warm(diff) => {
                // The pending trial is deformed in place (it is replaced by the new one
                // anyway): no copy of the RVE. If the update fails, the point is left without
                // a trial, as after a revert (the committed state is untouched).
                let mut trial = self.take_trial();
                let prev_steps = trial.assembly.steps;
                let (out, (summary, eq9)) =
                    strain_update_with(&mut trial.assembly, &diff, 0.0, &self.spec, read)?;
                let c = &self.states.committed;
                for k in 0..3 {
                    trial.strain[k] = c.strain[k] + dstrain[k];
                }
                trial.updated(summary, out.unbalanced);
                // `dem_steps` (assembly steps − steps0) of a trial is the committed count plus
                // the steps of the update that made it: the earlier links of a warm chain were
                // counted by the updates that made them.
                trial.steps0 = prev_steps - (c.assembly.steps - c.steps0);
                (trial, *dstrain, out.unbalanced, eq9)
            }
            Start::Reuse => {
                let pending = *self
                    .pending
                    .as_ref()
                    .expect("start() checked the pending update");
                let mut trial = self.take_trial();
                // no DEM step: the count of this update is zero
                let c = &self.states.committed;
                trial.steps0 = trial.assembly.steps - (c.assembly.steps - c.steps0);
                (trial, pending.increment, pending.unbalanced, None)
            }
        };
        let stress = trial.summary.stress;
        if !crate::math::all_finite(&stress) {
            return Err(GmError::rve("RVE stress became non-finite"));
        }
        let tangent = match kind {
            TangentKind::Elastic => eq9.unwrap_or_else(|| elastic_tangent(&trial.assembly)),
            TangentKind::Secant => {
                let d9 = eq9.unwrap_or_else(|| elastic_tangent(&trial.assembly));
                self.secant(&trial, dstrain, d9)
            }
            TangentKind::Consistent => self.perturbed_tangent(&trial)?,
        };
        let gmax = dstrain.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut step_ratio: f64 = 1.0;
        if gmax > self.spec.soft_increment {
            step_ratio = step_ratio.min(self.spec.soft_increment / gmax);
        }
        if unbalanced > self.spec.unbalanced_limit {
            step_ratio = step_ratio.min(0.5);
        }
        if trial.summary.contacts == 0 {
            step_ratio = step_ratio.min(0.5);
        }
        self.states.trial = Some(trial);
        self.pending = Some(Pending {
            increment,
            unbalanced,
        });
        Ok(Response {
            stress,
            tangent,
            step_ratio,
        })
    }

    /// Eq. 9 scaled so that it reproduces the work of the increment: `s·D9` with
    /// `s = (Δσ·Δε)/(Δε·D9·Δε)` clamped to [0.01, 1]; Eq. 9 itself for a zero increment.
    fn secant(&self, trial: &DemState, dstrain: &Voigt, d9: Voigt33) -> Voigt33 {
        let ds: Vec<f64> = (0..3)
            .map(|k| trial.summary.stress[k] - self.states.committed.summary.stress[k])
            .collect();
        let num: f64 = (0..3).map(|k| ds[k] * dstrain[k]).sum();
        let dd = crate::math::mat_vec(&d9, dstrain);
        let den: f64 = (0..3).map(|k| dd[k] * dstrain[k]).sum();
        if den <= 0.0 {
            return d9;
        }
        let s = (num / den).clamp(0.01, 1.0);
        d9.map(|row| row.map(|v| v * s))
    }

    /// Forward-difference tangent about the trial state: each column is the relaxed stress
    /// change for a perturbation `h` of one strain component, divided by `h`.
    fn perturbed_tangent(&self, trial: &DemState) -> GmResult<Voigt33> {
        let h = self.perturbation;
        let mut d = [[0.0; 3]; 3];
        for k in 0..3 {
            let mut a = trial.assembly.clone();
            let mut de = [0.0; 3];
            de[k] = h;
            let (_, (s, _)) = strain_update_with(&mut a, &de, 0.0, &self.spec, |r| {
                summary_and_tangent_of(r, false)
            })?;
            let s = s.stress;
            for i in 0..3 {
                d[i][k] = (s[i] - trial.summary.stress[i]) / h;
            }
        }
        Ok(d)
    }
}

impl MaterialPoint for DemPoint {
    fn update(&mut self, dstrain: &Voigt) -> GmResult<Response> {
        self.update_kind(dstrain, self.tangent)
    }
    fn update_with(&mut self, dstrain: &Voigt, tangent: TangentKind) -> GmResult<Response> {
        self.update_kind(dstrain, tangent)
    }
    fn commit(&mut self) {
        self.states.commit();
        self.pending = None;
    }
    fn revert(&mut self) {
        self.states.revert();
        self.pending = None;
    }
    fn state(&self) -> Vec<f64> {
        let s = self.latest();
        let h = s.homog();
        vec![
            h.p,
            h.q,
            volumetric_strain(&s.strain),
            deviatoric_strain(&s.strain),
            h.void_ratio,
            h.coordination,
            h.coordination_nonrattler,
            h.fabric[0],
            h.fabric[1],
            h.fabric[2],
            h.fa,
            h.unbalanced,
            (s.assembly.steps - s.steps0) as f64,
            h.contacts as f64,
            h.sliding_fraction,
            h.kinetic_energy,
            h.stress_antisym,
            s.strain[0],
            s.strain[1],
            s.strain[2],
        ]
    }
    fn state_value(&self, index: usize) -> Option<f64> {
        // The variables an update knows without the full homogenization (same values as
        // `state()`); the others compute it (once per state) as `state()` does.
        let s = self.latest();
        match *STATE_NAMES.get(index)? {
            "eps_v" => Some(volumetric_strain(&s.strain)),
            "eps_q" => Some(deviatoric_strain(&s.strain)),
            "dem_steps" => Some((s.assembly.steps - s.steps0) as f64),
            "contacts" => Some(s.summary.contacts as f64),
            "strain_xx" => Some(s.strain[0]),
            "strain_yy" => Some(s.strain[1]),
            "gamma_xy" => Some(s.strain[2]),
            _ => self.state().get(index).copied(),
        }
    }
    fn state_is_finite(&self) -> bool {
        // Whether every entry of `state()` is finite, without the full homogenization when it
        // is not computed yet (the C ABI checks this after every update): the entries an
        // update does not know are finite by construction (ratios of counts), or finite
        // exactly when the contact normals are (fabric, Fa), or cheap (void ratio and kinetic
        // energy, one sum over the discs; p and q from the stress). The same answer as the
        // full check (tested).
        let s = self.latest();
        if s.homog.get().is_some() {
            return self.state().iter().all(|v| v.is_finite());
        }
        let Some(unbalanced) = s.unbalanced else {
            return self.state().iter().all(|v| v.is_finite());
        };
        let a = &s.assembly;
        let m = &s.summary;
        let solid = a.particles.solid_area();
        let known = [
            mean_stress(&m.stress),
            deviatoric_stress(&m.stress),
            volumetric_strain(&s.strain),
            deviatoric_strain(&s.strain),
            (a.cell.area() - solid) / solid,
            unbalanced,
            a.particles.kinetic_energy(),
            m.stress_antisym,
            s.strain[0],
            s.strain[1],
            s.strain[2],
        ];
        m.normals_finite && known.iter().all(|v| v.is_finite())
    }
    fn stress(&self) -> Voigt {
        self.latest().summary.stress
    }
    fn save_payload(&self) -> GmResult<Vec<u8>> {
        super::encode_payload("dem_rve", &self.states.committed)
    }
    fn particles(&self) -> Vec<[f64; 3]> {
        let p = &self.latest().assembly.particles;
        (0..p.len()).map(|k| [p.x[k], p.y[k], p.r[k]]).collect()
    }
    fn contacts(&self) -> Vec<[f64; 5]> {
        let a = &self.latest().assembly;
        let mut out = Vec::new();
        a.for_each_contact(|c| {
            let (x1, y1) = (a.particles.x[c.i], a.particles.y[c.i]);
            out.push([x1, y1, x1 + c.d[0], y1 + c.d[1], c.fn_]);
        });
        out
    }
}

impl Model for DemRve {
    fn law(&self) -> &'static str {
        "dem_rve"
    }
    fn state_names(&self) -> Vec<&'static str> {
        STATE_NAMES.to_vec()
    }
    fn init_point(&self, point_id: u64) -> GmResult<Box<dyn MaterialPoint>> {
        let own = self.params.own_packing.contains(&point_id);
        let assembly = match &self.template {
            Some(a) if !own => a.clone(),
            _ => {
                let mut scene = self.params.rve.clone();
                let seed = scene.packing.seed.wrapping_add(point_id);
                scene.packing.seed = seed;
                generate(&scene, &mut |_, _| {})
                    .map_err(|e| {
                        GmError::new(
                            e.kind,
                            format!("point {point_id} (packing seed {seed}): {}", e.message),
                        )
                    })?
                    .0
            }
        };
        let steps0 = assembly.steps;
        Ok(Box::new(self.point_from(DemState::new(
            assembly, [0.0; 3], steps0, None,
        ))))
    }
    fn load_point(&self, payload: &[u8]) -> GmResult<Box<dyn MaterialPoint>> {
        let committed: DemState = super::decode_payload("dem_rve", payload)?;
        Ok(Box::new(self.point_from(committed)))
    }
    fn threads(&self) -> usize {
        self.threads
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::assembly::geometry_passes;

    /// The model of a 150-disc dense RVE (the default scene otherwise) with `warm_start`, and
    /// a fresh point of it.
    fn point_of_150_discs(warm_start: f64) -> (DemRve, DemPoint) {
        let mut rve = RveScene::default();
        rve.particles.count = 150;
        rve.update.warm_start = warm_start;
        let params = DemRveParams {
            points: PointMode::Identical,
            packing_file: None,
            own_packing: Vec::new(),
            consistent_perturbation: 1e-4,
            rve,
        };
        let model = DemRve::new(params, TangentKind::Elastic, 1).unwrap();
        let a = model.template.clone().unwrap();
        let steps0 = a.steps;
        let p = model.point_from(DemState::new(a, [0.0; 3], steps0, None));
        (model, p)
    }

    /// An update reads its new state (stress, contact count, Eq. 9) from its last DEM step
    /// and checks the relaxation the same way: cold, warm, with each tangent kind and the
    /// consistent tangent's perturbations, it runs no read-out pass over the geometry of the
    /// Verlet pairs. The stress is the state's: bitwise `Assembly::stress` of its positions.
    #[test]
    fn updates_run_no_pass_over_the_geometry() {
        let (model, mut p) = point_of_150_discs(0.5);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for kind in [
            TangentKind::Elastic,
            TangentKind::Secant,
            TangentKind::Consistent,
        ] {
            // cold, then two warm iterations of the same increment
            for (k, de) in [[0.0, -1e-3, 0.0], [1e-4, -1e-3, 0.0], [1.5e-4, -1e-3, 1e-5]]
                .into_iter()
                .enumerate()
            {
                assert_eq!(matches!(p.start(&de), Start::Warm(_)), k > 0);
                let before = geometry_passes();
                let r = p.update_kind(&de, kind).unwrap();
                assert_eq!(geometry_passes(), before, "{kind:?} {de:?}");
                let s = p.latest();
                assert_eq!(bits(&r.stress), bits(&s.assembly.stress()));
                assert_eq!(s.summary.contacts, s.assembly.contact_count());
                if kind == TangentKind::Elastic {
                    let t = elastic_tangent(&s.assembly);
                    assert_eq!(r.tangent.map(|x| bits(&x)), t.map(|x| bits(&x)));
                }
            }
            // the cheap finiteness check is the full one
            assert!(p.state_is_finite());
            assert!(p.state().iter().all(|v| v.is_finite()));
            p.commit();
            // a saved and loaded state has the same stress
            let payload = p.save_payload().unwrap();
            let loaded = model.load_point(&payload).unwrap();
            assert_eq!(bits(&loaded.stress()), bits(&p.stress()));
            assert_eq!(bits(&p.stress()), bits(&p.latest().assembly.stress()));
        }
    }

    /// `state_is_finite` without the homogenization says what the full state says, also when
    /// an entry is not finite.
    #[test]
    fn state_is_finite_without_the_homogenization_is_the_full_check() {
        let (_model, mut p) = point_of_150_discs(0.0);
        p.update_kind(&[0.0, -1e-3, 0.0], TangentKind::Elastic)
            .unwrap();
        let fresh = |p: &DemPoint| p.latest().homog.get().is_none();
        assert!(fresh(&p) && p.state_is_finite());
        assert!(fresh(&p), "the check computed the homogenization");
        assert!(p.state().iter().all(|v| v.is_finite()));
        // a disc that moves too fast: the kinetic energy overflows
        let trial = p.states.trial.as_mut().unwrap();
        trial.homog = OnceLock::new();
        trial.assembly.particles.vx[3] = 1e200;
        assert!(!p.state_is_finite());
        assert!(!p.state().iter().all(|v| v.is_finite()));
        // a contact normal that is not finite (coincident centres): the fabric is not
        let trial = p.states.trial.as_mut().unwrap();
        trial.homog = OnceLock::new();
        trial.assembly.particles.vx[3] = 0.0;
        assert!(p.state_is_finite());
        p.states.trial.as_mut().unwrap().summary.normals_finite = false;
        assert!(!p.state_is_finite());
    }

    /// A warm update deforms the pending trial in place; when it fails, the point is left
    /// without a trial (as after a revert) and its committed state is untouched.
    #[test]
    fn failed_warm_update_leaves_the_committed_state() {
        let (_model, mut p) = point_of_150_discs(0.5);
        let committed = p.save_payload().unwrap();
        p.update_kind(&[0.0, -1e-3, 0.0], TangentKind::Elastic)
            .unwrap();
        // the trial's RVE is broken: its next step's motion is not finite
        p.states.trial.as_mut().unwrap().assembly.particles.vx[5] = f64::NAN;
        let de = [1e-4, -1e-3, 0.0];
        assert!(matches!(p.start(&de), Start::Warm(_)));
        let e = p.update_kind(&de, TangentKind::Elastic).unwrap_err();
        assert_eq!(e.kind, ErrorKind::RveFailure, "{e:?}");
        assert!(p.states.trial.is_none() && p.pending.is_none());
        assert_eq!(p.save_payload().unwrap(), committed);
        // and it goes on from the committed state (cold)
        assert!(matches!(p.start(&de), Start::Cold));
        p.update_kind(&de, TangentKind::Elastic).unwrap();
    }
}
