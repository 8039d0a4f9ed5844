//! RVE-level runs of the study: the drained biaxial element test (servo-controlled cell) and
//! the strain-driven update sequence a Gauss point sees (through [`MaterialPoint`]), with the
//! metrics each run is judged by and the cost it took.
//!
//! Signs: εv and εa compression positive (εa = −εyy); q = (σa − σc)/2, p = (σa + σc)/2.

use grainmat::dem::Assembly;
use grainmat::material::{model_from_text, MaterialPoint};
use grainmat::rve::element_test::{run_element_test, ElementSummary, ElementTest, Record};
use grainmat::rve::{elastic_tangent, generate, RveScene};
use grainmat::GmResult;
use std::collections::BTreeMap;

/// Confining pressure of every RVE-level run (Pa; the paper's p0).
pub const CONFINING: f64 = 300e3;

/// The knobs of an RVE a user turns.
#[derive(Clone, Debug, PartialEq)]
pub struct RveSetting {
    /// Discs per RVE.
    pub discs: usize,
    /// Strain per DEM step (element test: axial rate; update sequence: `max_strain_per_step`).
    pub rate: f64,
    /// Time step factor (`rve.integration.dt_factor`).
    pub dt_factor: f64,
    /// Cundall local damping (`rve.contact.damping`).
    pub damping: f64,
    /// Relaxation budget after each update (`rve.update.relax_max_steps`; update sequence only).
    pub relax_max_steps: u64,
    /// Relaxation tolerance (`rve.update.unbalanced_tolerance`; update sequence only).
    pub relax_tolerance: f64,
}

impl Default for RveSetting {
    fn default() -> Self {
        Self {
            discs: 400,
            rate: 1e-5,
            dt_factor: 0.3,
            damping: 0.2,
            relax_max_steps: 400,
            relax_tolerance: 0.01,
        }
    }
}

impl RveSetting {
    /// The RVE scene of this setting and packing seed (Table 1 otherwise, dense).
    pub fn scene(&self, seed: u64) -> RveScene {
        let mut s = RveScene::default();
        s.particles.count = self.discs;
        s.packing.seed = seed;
        s.integration.dt_factor = self.dt_factor;
        s.contact.damping = self.damping;
        s.update.max_strain_per_step = self.rate;
        s.update.relax_max_steps = self.relax_max_steps;
        s.update.unbalanced_tolerance = self.relax_tolerance;
        s
    }
    /// What the packing depends on (packings are cached by it).
    pub fn packing_key(&self, seed: u64) -> String {
        format!(
            "n{}_dt{}_d{}_s{seed}",
            self.discs, self.dt_factor, self.damping
        )
    }
}

/// Metrics and cost of one run.
#[derive(Clone, Debug, Default)]
pub struct Measured {
    pub metrics: BTreeMap<String, f64>,
    /// DEM steps of the run (packing excluded).
    pub dem_steps: u64,
    /// RVE updates (update sequence; 0 for the element test).
    pub rve_updates: u64,
    /// DEM steps of the packing this run started from (one-off per model).
    pub packing_steps: u64,
    pub wall_s: f64,
    /// Extra measurements (cost levers), free-form `key → value`.
    pub extra: BTreeMap<String, f64>,
}

/// A packing for a setting and seed, with the DEM steps it took.
pub fn pack(setting: &RveSetting, seed: u64) -> GmResult<(Assembly, u64)> {
    let (a, rep) = generate(&setting.scene(seed), &mut |_, _| {})?;
    Ok((a, rep.dem_steps))
}

/// The one call of the drained biaxial element test. Isolated here so that a change of
/// `run_element_test`'s signature (e.g. a shear-condition option) is adapted in one place.
pub fn element_biaxial(
    a: &mut Assembly,
    axial_strain: f64,
    rate: f64,
    record_every: u64,
) -> GmResult<(Vec<Record>, ElementSummary)> {
    let test = ElementTest::Biaxial {
        axial_strain,
        confining: CONFINING,
        shear: Default::default(),
    };
    run_element_test(a, &test, rate, record_every, &mut |_, _| {})
}

/// Mean of `f` over the records whose axial strain is within `half` of `at` (NaN if none).
fn window(rows: &[(f64, &Record)], at: f64, half: f64, f: impl Fn(&Record) -> f64) -> f64 {
    let v: Vec<f64> = rows
        .iter()
        .filter(|(e, _)| (e - at).abs() <= half * (1.0 + 1e-6))
        .map(|(_, r)| f(r))
        .collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Metrics of an element test's records (axial strain to at least 5 % for the 5 % metrics):
/// q/p and q averaged over ±0.25 % axial strain at 1 % and 5 %, peak and residual q/p (the
/// engine's smoothed values), the largest dilatancy `−Δεv/Δεa` over 1 % secants, the final εv,
/// the fabric anisotropy Fa at 5 %, e0, and the secant modulus `Δσa/Δεa` to 0.2 %.
pub fn element_metrics(rows: &[Record], s: &ElementSummary) -> BTreeMap<String, f64> {
    let er: Vec<(f64, &Record)> = rows.iter().map(|r| (-r.strain[1], r)).collect();
    let qp = |r: &Record| if r.p > 0.0 { r.q / r.p } else { 0.0 };
    let mut m = BTreeMap::new();
    m.insert("peak_qp".into(), s.peak_q_over_p);
    m.insert("residual_qp".into(), s.final_q_over_p);
    m.insert("qp_1pc".into(), window(&er, 0.01, 0.0025, qp));
    m.insert("qp_5pc".into(), window(&er, 0.05, 0.0025, qp));
    m.insert("q_1pc_kPa".into(), window(&er, 0.01, 0.0025, |r| r.q) / 1e3);
    m.insert("q_5pc_kPa".into(), window(&er, 0.05, 0.0025, |r| r.q) / 1e3);
    // Largest dilatancy over secants of 1 % axial strain, each end averaged over ±0.1 %.
    let emax = er.last().map(|x| x.0).unwrap_or(0.0);
    let mut dil = f64::NAN;
    let mut e = 0.0;
    while e + 0.01 <= emax + 1e-12 {
        let a = window(&er, e, 0.001, |r| r.eps_v);
        let b = window(&er, e + 0.01, 0.001, |r| r.eps_v);
        let d = -(b - a) / 0.01;
        if d.is_finite() && (dil.is_nan() || d > dil) {
            dil = d;
        }
        e += 0.0025;
    }
    m.insert("dilatancy_max".into(), dil);
    m.insert("ev_final".into(), s.final_volumetric_strain);
    m.insert("fa_5pc".into(), window(&er, 0.05, 0.0025, |r| r.fa));
    m.insert("e0".into(), s.e0);
    let s0 = rows.first().map(|r| r.stress[1]).unwrap_or(f64::NAN);
    let s2 = window(&er, 0.002, 0.0002, |r| r.stress[1]);
    m.insert("modulus_MPa".into(), -(s2 - s0) / 0.002 / 1e6);
    m
}

/// One drained biaxial element test from a packing: metrics and cost.
pub fn run_element(
    packing: &Assembly,
    packing_steps: u64,
    setting: &RveSetting,
    axial_strain: f64,
) -> GmResult<Measured> {
    let t0 = std::time::Instant::now();
    let mut a = packing.clone();
    // A record every 1e-4 axial strain.
    let every = ((1e-4 / setting.rate).round() as u64).max(1);
    let (rows, s) = element_biaxial(&mut a, axial_strain, setting.rate, every)?;
    let mut metrics = element_metrics(&rows, &s);
    // The Eq. 9 stiffness of the packing (a tangent the FEM sees at the first increment).
    let d = elastic_tangent(packing);
    metrics.insert("eq9_d11_MPa".into(), d[1][1] / 1e6);
    Ok(Measured {
        metrics,
        dem_steps: s.dem_steps,
        rve_updates: 0,
        packing_steps,
        wall_s: t0.elapsed().as_secs_f64(),
        extra: BTreeMap::new(),
    })
}

/// Index of `dem_steps` in the dem_rve law's state vector.
const STATE_DEM_STEPS: usize = 12;

/// The `dem_rve` material scene of a setting, from a packing file.
pub fn material_scene(setting: &RveSetting, packing_file: &str, tangent: &str) -> String {
    let s = setting.scene(1);
    format!(
        "tangent = \"{tangent}\"\n[law]\nkind = \"dem_rve\"\npacking_file = {packing_file:?}\n\
         [law.rve.particles]\ncount = {}\n[law.rve.contact]\ndamping = {}\n\
         [law.rve.integration]\ndt_factor = {}\n\
         [law.rve.update]\nmax_strain_per_step = {:e}\nrelax_max_steps = {}\nunbalanced_tolerance = {:e}\n",
        s.particles.count,
        s.contact.damping,
        s.integration.dt_factor,
        s.update.max_strain_per_step,
        s.update.relax_max_steps,
        s.update.unbalanced_tolerance,
    )
}

/// Options of the update sequence.
#[derive(Clone, Debug)]
pub struct SequenceOptions {
    /// Axial strain per increment (the FEM host's increment).
    pub increment: f64,
    /// Axial strain to reach.
    pub axial_strain: f64,
    /// Lateral corrections per increment (each one more RVE update, as Newton iterations).
    pub corrections: usize,
    /// Also measure the two cost levers (warm start from the previous iteration's trial, and
    /// the size of the iteration-to-iteration change of the increment): costs extra updates
    /// that are not counted in the sequence's cost.
    pub levers: bool,
}

/// Counts updates and their DEM steps on one point. Every update starts from the committed
/// state, so its cost is its trial's step count minus the committed one's (`committed`, read
/// after each commit: `state()` reports the trial while one is pending).
struct Counter {
    updates: u64,
    steps: u64,
    committed: f64,
}

impl Counter {
    fn update(
        &mut self,
        p: &mut dyn MaterialPoint,
        de: &[f64; 3],
    ) -> GmResult<grainmat::material::Response> {
        let r = p.update(de)?;
        self.updates += 1;
        self.steps += (p.state()[STATE_DEM_STEPS] - self.committed).max(0.0) as u64;
        Ok(r)
    }
    fn commit(&mut self, p: &mut dyn MaterialPoint) {
        p.commit();
        self.committed = p.state()[STATE_DEM_STEPS];
    }
}

/// The strain-driven update sequence of one Gauss point in a drained biaxial test: axial
/// increments, each with `corrections` updates that correct the lateral strain to hold
/// `σxx = −p0` (with the returned tangent's `D[0][0]`, under-relaxed by 0.7) and a final
/// update that is committed, as a host's Newton iterations would. The point's updates always
/// start from the committed state (the engine's contract).
///
/// With `levers`, at each correction after the first the sequence also measures (on a copy
/// restored from the saved payload, not counted in the cost): the warm-started update (from
/// the previous iteration's trial, by the difference of the increments) against the cold one,
/// in stress and DEM steps, and the change of the increment between iterations.
pub fn run_sequence(
    setting: &RveSetting,
    packing_file: &str,
    opts: &SequenceOptions,
) -> GmResult<Measured> {
    let t0 = std::time::Instant::now();
    let model = model_from_text(&material_scene(setting, packing_file, "elastic"))?;
    let mut p = model.init_point(0)?;
    let mut c = Counter {
        updates: 0,
        steps: 0,
        committed: p.state()[STATE_DEM_STEPS],
    };
    let n = (opts.axial_strain / opts.increment).round() as usize;
    let mut de = [0.3 * opts.increment, -opts.increment, 0.0];
    let mut qp_1 = f64::NAN;
    let mut lever = LeverStats::default();
    let mut last = None;
    for k in 1..=n {
        let mut prev_de: Option<[f64; 3]> = None;
        let mut prev_stress = [0.0; 3];
        for it in 0..=opts.corrections {
            if opts.levers {
                if let Some(pd) = prev_de {
                    lever.measure(model.as_ref(), &mut p, c.committed, &pd, &de, &prev_stress)?;
                }
            }
            let r = c.update(p.as_mut(), &de)?;
            prev_de = Some(de);
            prev_stress = r.stress;
            if it < opts.corrections {
                let kxx = r.tangent[0][0];
                if !(kxx.is_finite() && kxx > 0.0) {
                    return Err(grainmat::GmError::rve("update sequence: D[0][0] <= 0"));
                }
                de[0] += 0.7 * (-CONFINING - r.stress[0]) / kxx;
            }
            last = Some(r);
        }
        c.commit(p.as_mut());
        let s = p.stress();
        let (sa, sc) = (-s[1], -s[0]);
        if (k as f64 * opts.increment - 0.01).abs() < 0.5 * opts.increment {
            qp_1 = (sa - sc) / (sa + sc);
        }
    }
    let st = p.state();
    let s = p.stress();
    let (sa, sc) = (-s[1], -s[0]);
    let mut metrics = BTreeMap::new();
    metrics.insert("qp_1pc".into(), qp_1);
    metrics.insert("qp_end".into(), (sa - sc) / (sa + sc));
    metrics.insert("ev_end".into(), st[2]);
    metrics.insert("syy_end_kPa".into(), s[1] / 1e3);
    // The returned (Eq. 9) tangent's D[1][1] over the measured drained axial stiffness of the
    // last increment (Δσyy/Δεyy): how far the Eq. 9 estimate is from the response.
    if let Some(r) = last {
        metrics.insert("d11_eq9_MPa".into(), r.tangent[1][1] / 1e6);
    }
    let mut extra = lever.summary();
    extra.insert("updates_per_increment".into(), c.updates as f64 / n as f64);
    Ok(Measured {
        metrics,
        dem_steps: c.steps,
        rve_updates: c.updates,
        packing_steps: 0,
        wall_s: t0.elapsed().as_secs_f64(),
        extra,
    })
}

/// Measurements of the two cost levers over a sequence.
#[derive(Default)]
struct LeverStats {
    /// Per correction: max |Δ(de)| between consecutive iterations.
    changes: Vec<f64>,
    /// Per correction: |σ_warm − σ_cold|max / p.
    warm_dev: Vec<f64>,
    /// Per correction: DEM steps warm / cold.
    warm_steps: Vec<f64>,
    /// Per correction: |σ_cold(k) − σ_cold(k−1)|max / p (what the iteration changes).
    iter_change: Vec<f64>,
}

impl LeverStats {
    /// `p` holds the trial of `prev` (from the committed state). Measures the warm start of
    /// `de` from that trial and the cold update of `de`, then leaves `p` with the committed
    /// state and no trial (the caller's next update repeats the cold one).
    fn measure(
        &mut self,
        model: &dyn grainmat::material::Model,
        p: &mut Box<dyn MaterialPoint>,
        committed: f64,
        prev: &[f64; 3],
        de: &[f64; 3],
        prev_stress: &[f64; 3],
    ) -> GmResult<()> {
        let payload = p.save_payload()?;
        let change = (0..3).fold(0.0f64, |m, k| m.max((de[k] - prev[k]).abs()));
        // Cold: from committed.
        let cold = p.update(de)?.stress;
        let cold_steps = p.state()[STATE_DEM_STEPS] - committed;
        // Warm: committed → prev (trial) → commit → de − prev.
        let mut w = model.load_point(&payload)?;
        w.update(prev)?;
        w.commit();
        let b2 = w.state()[STATE_DEM_STEPS];
        let diff = [de[0] - prev[0], de[1] - prev[1], de[2] - prev[2]];
        let warm = w.update(&diff)?.stress;
        let warm_steps = w.state()[STATE_DEM_STEPS] - b2;
        let pm = -0.5 * (cold[0] + cold[1]);
        let dev = (0..3).fold(0.0f64, |m, k| m.max((warm[k] - cold[k]).abs())) / pm;
        let itc = (0..3).fold(0.0f64, |m, k| m.max((cold[k] - prev_stress[k]).abs())) / pm;
        self.changes.push(change);
        self.warm_dev.push(dev);
        self.warm_steps.push(warm_steps / cold_steps.max(1.0));
        self.iter_change.push(itc);
        p.revert();
        Ok(())
    }

    fn summary(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        if self.changes.is_empty() {
            return m;
        }
        let med = |v: &[f64]| {
            let mut s = v.to_vec();
            s.sort_by(|a, b| a.partial_cmp(b).unwrap());
            s[s.len() / 2]
        };
        m.insert("lever_corrections".into(), self.changes.len() as f64);
        m.insert("lever_change_median".into(), med(&self.changes));
        m.insert("lever_warm_dev_median".into(), med(&self.warm_dev));
        m.insert(
            "lever_warm_dev_max".into(),
            self.warm_dev.iter().cloned().fold(0.0, f64::max),
        );
        m.insert(
            "lever_warm_steps_ratio_median".into(),
            med(&self.warm_steps),
        );
        m.insert("lever_iter_change_median".into(), med(&self.iter_change));
        for thr in [1e-6, 1e-5] {
            let f = self.changes.iter().filter(|c| **c < thr).count() as f64
                / self.changes.len() as f64;
            m.insert(format!("lever_skippable_below_{thr:e}"), f);
        }
        m
    }
}

/// Write a packing (JSON of the assembly, as `grainmat pack`) for the update sequences.
pub fn write_packing(a: &Assembly, path: &std::path::Path) -> std::io::Result<()> {
    std::fs::write(
        path,
        serde_json::to_string(a).map_err(std::io::Error::other)?,
    )
}
