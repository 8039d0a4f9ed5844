//! Constitutive models behind one interface: the DEM RVE, and closed-form laws used to verify hosts.
//!
//! A [`Model`] is built once from a scene and is immutable afterwards (shared by threads).
//! A [`MaterialPoint`] is one Gauss point with a committed state `s0` and a trial state `s1`:
//! [`MaterialPoint::update`] always starts from `s0` and takes the **total** strain increment since
//! the last commit; [`MaterialPoint::commit`] makes `s1` the new `s0`; [`MaterialPoint::revert`]
//! drops `s1`. Conventions are those of [`crate::math`] (tension positive, Voigt xx, yy, xy with
//! engineering shear, tangent `D[i][j] = ∂σ_i/∂ε_j` row-major).

pub mod dem_rve;
pub mod drucker_prager;
pub mod elastic;
pub mod persist;
pub mod probe;

use crate::error::{GmError, GmResult};
use crate::math::{Voigt, Voigt33};
use serde::{Deserialize, Serialize};

/// What an update returns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Response {
    /// Cauchy stress at the end of the increment (Pa, tension positive, Voigt xx, yy, xy).
    pub stress: Voigt,
    /// Tangent `D[i][j] = ∂σ_i/∂ε_j` (Pa), row-major, engineering shear in column 2.
    pub tangent: Voigt33,
    /// 1 when the increment was followed reliably; below 1 the host should retry with
    /// an increment scaled by about this ratio (as Abaqus PNEWDT / MGIS `rdt`).
    pub step_ratio: f64,
}

/// Which tangent an update returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TangentKind {
    /// The elastic estimate: closed-form elasticity, or Eq. 9 for the DEM RVE (the paper's choice).
    #[default]
    Elastic,
    /// Consistent tangent: exact for closed-form laws, by forward perturbation of the trial state for the RVE.
    Consistent,
    /// Secant `Δσ/Δε` estimate, diagonal where the increment component is zero (falls back to elastic).
    Secant,
}

/// One material point (Gauss point). Used by one thread at a time; different points may be
/// updated concurrently.
pub trait MaterialPoint: Send {
    /// Integrate the total strain increment `dstrain` (Voigt, engineering shear, tension positive)
    /// from the committed state into the trial state. Never changes the committed state.
    fn update(&mut self, dstrain: &Voigt) -> GmResult<Response>;
    /// As [`MaterialPoint::update`], returning the tangent of the given kind instead of the
    /// scene's. Laws without a choice of tangent keep this default (their only tangent).
    fn update_with(&mut self, dstrain: &Voigt, tangent: TangentKind) -> GmResult<Response> {
        let _ = tangent;
        self.update(dstrain)
    }
    /// Make the trial state the committed one (no-op without a pending trial).
    fn commit(&mut self);
    /// Drop the trial state (no-op without a pending trial).
    fn revert(&mut self);
    /// Internal variables of the latest state (trial if an update is pending, else committed),
    /// in the order of [`Model::state_names`].
    fn state(&self) -> Vec<f64>;
    /// Whether every entry of [`Self::state`] is finite (what the C ABI checks after each
    /// update); a law may answer without computing the whole state.
    fn state_is_finite(&self) -> bool {
        self.state().iter().all(|v| v.is_finite())
    }
    /// Internal variable `index` of the latest state (`None` past the end): bitwise
    /// `state()[index]`, cheaper for a law that computes some variables only when read.
    fn state_value(&self, index: usize) -> Option<f64> {
        self.state().get(index).copied()
    }
    /// Current stress (trial if pending, else committed), Pa, tension positive.
    fn stress(&self) -> Voigt;
    /// Serialize the committed state (payload only; the versioned envelope is added by the caller).
    fn save_payload(&self) -> GmResult<Vec<u8>>;
    /// Particles of the RVE as `[x, y, r]` (m) in the latest state; empty for closed-form laws.
    fn particles(&self) -> Vec<[f64; 3]> {
        Vec::new()
    }
    /// Contacts of the RVE as `[x1, y1, x2, y2, fn]` (m, N; centres of the two discs, the second
    /// possibly a periodic image outside the cell); empty for closed-form laws.
    fn contacts(&self) -> Vec<[f64; 5]> {
        Vec::new()
    }
}

/// A constitutive model built from a scene. Immutable; `Send + Sync`.
pub trait Model: Send + Sync {
    /// Short law name (`"linear_elastic"`, `"drucker_prager"`, `"dem_rve"`).
    fn law(&self) -> &'static str;
    /// Names of the internal variables returned by [`MaterialPoint::state`].
    fn state_names(&self) -> Vec<&'static str>;
    /// A new point in its initial (equilibrium) state.
    fn init_point(&self, point_id: u64) -> GmResult<Box<dyn MaterialPoint>>;
    /// A point from a payload written by [`MaterialPoint::save_payload`] of the same law.
    fn load_point(&self, payload: &[u8]) -> GmResult<Box<dyn MaterialPoint>>;
    /// Worker threads this model asks for in batch updates (0 = rayon default / `GM_NUM_THREADS`).
    fn threads(&self) -> usize;
}

/// Closed-form law or DEM RVE, chosen by `kind`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[allow(clippy::large_enum_variant)]
pub enum LawScene {
    LinearElastic(elastic::LinearElasticParams),
    DruckerPrager(drucker_prager::DruckerPragerParams),
    DemRve(dem_rve::DemRveParams),
}

/// The material scene given to `gm_model_new` (TOML or JSON). Unknown keys are an error.
///
/// ```toml
/// threads = 2           # batch worker threads (0: GM_NUM_THREADS or all cores)
/// tangent = "elastic"   # elastic | consistent | secant
/// [law]
/// kind = "linear_elastic"
/// young = 1e8           # Pa
/// poisson = 0.3
/// initial_stress = [-3e5, -3e5, 0.0]   # Pa, tension positive
/// ```
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialScene {
    #[serde(default)]
    pub threads: usize,
    #[serde(default)]
    pub tangent: TangentKind,
    pub law: LawScene,
}

/// Build a model from scene text (TOML or JSON).
pub fn model_from_text(text: &str) -> GmResult<Box<dyn Model>> {
    let scene: MaterialScene = crate::error::parse_scene(text)?;
    model_from_scene(&scene)
}

/// Warnings of a valid scene that does not stop it from running but may surprise its user
/// (e.g. a strain per DEM step above the contact strain, a large mean overlap); empty for the
/// closed-form laws and for scenes `model_from_scene` refuses.
pub fn scene_warnings(scene: &MaterialScene) -> Vec<String> {
    match &scene.law {
        LawScene::DemRve(p) => p.rve.validate().unwrap_or_default(),
        _ => Vec::new(),
    }
}

/// Build a model and the scene's warnings (see [`scene_warnings`]) from scene text.
pub fn model_and_warnings_from_text(text: &str) -> GmResult<(Box<dyn Model>, Vec<String>)> {
    let scene: MaterialScene = crate::error::parse_scene(text)?;
    let model = model_from_scene(&scene)?;
    Ok((model, scene_warnings(&scene)))
}

/// Build a model from a parsed scene.
pub fn model_from_scene(scene: &MaterialScene) -> GmResult<Box<dyn Model>> {
    match &scene.law {
        LawScene::LinearElastic(p) => Ok(Box::new(elastic::LinearElastic::new(
            p.clone(),
            scene.tangent,
            scene.threads,
        )?)),
        LawScene::DruckerPrager(p) => Ok(Box::new(drucker_prager::DruckerPrager::new(
            p.clone(),
            scene.tangent,
            scene.threads,
        )?)),
        LawScene::DemRve(p) => Ok(Box::new(dem_rve::DemRve::new(
            p.clone(),
            scene.tangent,
            scene.threads,
        )?)),
    }
}

/// The two states of a material point: committed `s0` and, after an update, trial `s1`.
/// The one place where commit (s1 → s0) and revert (drop s1) are implemented.
#[derive(Clone, Debug)]
pub struct Staged<S> {
    pub committed: S,
    pub trial: Option<S>,
}

impl<S> Staged<S> {
    /// Only a committed state.
    pub fn new(committed: S) -> Self {
        Self {
            committed,
            trial: None,
        }
    }
    /// The trial state if an update is pending, else the committed one.
    pub fn latest(&self) -> &S {
        self.trial.as_ref().unwrap_or(&self.committed)
    }
    /// Make the trial state the committed one (no-op without a trial).
    pub fn commit(&mut self) {
        if let Some(t) = self.trial.take() {
            self.committed = t;
        }
    }
    /// Drop the trial state.
    pub fn revert(&mut self) {
        self.trial = None;
    }
}

/// Encode a law's committed state as a save payload (postcard: exact floats).
pub fn encode_payload<T: Serialize>(law: &str, state: &T) -> GmResult<Vec<u8>> {
    postcard::to_stdvec(state).map_err(|e| {
        GmError::new(
            crate::error::ErrorKind::Internal,
            format!("{law} save: {e}"),
        )
    })
}

/// Decode a save payload written by [`encode_payload`]; a damaged payload is `CorruptData`.
pub fn decode_payload<T: serde::de::DeserializeOwned>(law: &str, payload: &[u8]) -> GmResult<T> {
    postcard::from_bytes(payload).map_err(|e| {
        GmError::new(
            crate::error::ErrorKind::CorruptData,
            format!("{law} point payload: {e}"),
        )
    })
}

/// Reject non-finite increments (`InvalidInput`) and increments whose magnitude exceeds `limit`
/// (`IncrementTooLarge`: recoverable by a smaller increment).
pub fn check_increment(dstrain: &Voigt, limit: f64) -> GmResult<()> {
    if !crate::math::all_finite(dstrain) {
        return Err(GmError::input(format!(
            "strain increment has a non-finite entry: {dstrain:?}"
        )));
    }
    let m = dstrain.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if m > limit {
        return Err(GmError::too_large(format!(
            "strain increment {dstrain:?} exceeds the allowed magnitude {limit:e}: retry with a smaller increment"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_are_named() {
        let e = model_from_text(
            "[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\nyoungs = 2\n",
        )
        .err()
        .unwrap();
        assert_eq!(e.kind, crate::ErrorKind::InvalidScene);
        assert!(e.message.contains("youngs"), "{}", e.message);
        let e = model_from_text(
            "colour = 1\n[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n",
        )
        .err()
        .unwrap();
        assert!(e.message.contains("colour"), "{}", e.message);
        let e = model_from_text(r#"{"law": {"kind": "granite", "young": 1}}"#)
            .err()
            .unwrap();
        assert!(e.message.contains("granite"), "{}", e.message);
    }
}
