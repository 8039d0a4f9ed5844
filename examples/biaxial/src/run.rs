//! One biaxial run: scene → FEM + material backend → increments → outputs.

use crate::analysis::{self, Tracker};
use crate::backend::MaterialBackend;
use crate::bifurcation;
use crate::checkpoint::{self, Checkpoint, CheckpointError};
use crate::ellipticity::{self, Ellipticity};
use crate::error::{HostError, SceneError};
use crate::figures;
use crate::output::{self, deviatoric_strain, CellFields, Row};
use crate::scene::{BranchMode, Scene};
use crate::solver::{Fem, HostState, IncrementResult, Solver};
use crate::summary::{BandSelection, FaBandHistory, ForceNetworks, SnapshotCorrelation, Summary};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Command-line options that are not part of the scene.
#[derive(Clone, Debug, Default)]
pub struct Options {
    pub out: PathBuf,
    pub lib: Option<PathBuf>,
    pub quiet: bool,
    pub resume: bool,
    /// Stop (as if killed) after this many converged increments in total (testing resume).
    pub stop_after: Option<usize>,
    pub verbose: bool,
}

/// What a run returns (the summary is also written to `summary.json`; the rest is read by the
/// tests in tests/host_*.rs).
pub struct RunResult {
    pub summary: serde_json::Value,
    pub rows: Vec<Row>,
    pub state: HostState,
    /// Converged increments' residual histories (for tests).
    pub residual_histories: Vec<Vec<f64>>,
    pub states: Vec<Vec<f64>>,
    pub state_names: Vec<String>,
}

fn find_name(names: &[String], aliases: &[&str]) -> Option<usize> {
    names
        .iter()
        .position(|n| aliases.iter().any(|a| n.eq_ignore_ascii_case(a)))
}

/// Load the plugin named by `lib` (see [`crate::ffi::resolve_library`]) and build `n` points.
pub fn open_plugin(
    scene: &Scene,
    lib: Option<&Path>,
    n: usize,
) -> Result<Box<dyn MaterialBackend>, HostError> {
    let path = crate::ffi::resolve_library(lib);
    let l = crate::ffi::Library::open(&path)?;
    let p = crate::ffi::Plugin::new(l, &scene.material_text(), n)?;
    // Settings that run but may surprise: said once, also in quiet runs.
    for w in p.warnings()? {
        eprintln!("grainmat warning: {w}");
    }
    Ok(Box::new(p))
}

/// The in-host linear-elastic backend built from `material.law.{young, poisson, initial_stress}`
/// (development and cross-checks of the plugin's `linear_elastic` law).
pub fn builtin_elastic(scene: &Scene) -> Result<Box<dyn MaterialBackend>, HostError> {
    let law = scene
        .material
        .get("law")
        .and_then(|v| v.as_table())
        .ok_or_else(|| SceneError::Invalid("material.law missing".into()))?;
    let num = |k: &str| -> Result<f64, SceneError> {
        law.get(k)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .ok_or_else(|| {
                SceneError::Invalid(format!(
                    "material.law.{k} missing for the builtin elastic backend"
                ))
            })
    };
    let mut s0 = [0.0; 3];
    if let Some(a) = law.get("initial_stress").and_then(|v| v.as_array()) {
        for (i, v) in a.iter().take(3).enumerate() {
            s0[i] = v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .unwrap_or(0.0);
        }
    }
    let n = 4 * scene.mesh.nx * scene.mesh.ny;
    Ok(Box::new(crate::backend::BuiltinElastic::new(
        n,
        num("young")?,
        num("poisson")?,
        s0,
    )))
}

/// Run the scene with the grainmat plugin.
pub fn run(scene_text: &str, opts: &Options) -> Result<RunResult, HostError> {
    let scene = Scene::from_toml(scene_text)?;
    let n = 4 * scene.mesh.nx * scene.mesh.ny;
    let backend = open_plugin(&scene, opts.lib.as_deref(), n)?;
    run_with(scene_text, &scene, opts, backend)
}

struct Ctx<'a> {
    fem: &'a Fem,
    scene: &'a Scene,
    out: &'a Path,
    names: Vec<String>,
    fa: Option<usize>,
}

impl Ctx<'_> {
    fn row(&self, s: &Solver, inc: Option<&IncrementResult>, reactions: &[f64], wall: f64) -> Row {
        let fem = self.fem;
        let top: f64 = fem.top_y.iter().map(|&d| reactions[d]).sum();
        let bot: f64 = fem.bottom_y.iter().map(|&d| reactions[d]).sum();
        let force = -top;
        let sa = force / fem.mesh.width;
        let st = &s.state;
        Row {
            increment: st.increments,
            axial_strain: st.axial_strain,
            deviatoric_stress: 0.5 * (sa - fem.confining),
            mean_stress: 0.5 * (sa + fem.confining),
            volumetric_strain: fem.gp_average(|k| -(st.strain[k][0] + st.strain[k][1])),
            platen_force: force,
            bottom_force: bot,
            mean_gp_axial_stress: -fem.gp_average(|k| st.stress[k][1]),
            mean_gp_lateral_stress: -fem.gp_average(|k| st.stress[k][0]),
            iterations: inc.map_or(0, |r| r.iterations),
            cutbacks: inc.map_or(0, |r| r.cutbacks),
            dem_steps: inc.map_or(0.0, |r| r.dem_steps),
            residual: inc
                .and_then(|r| r.residuals.last().copied())
                .unwrap_or_else(|| s.committed_residual()),
            cov_deq: inc.map_or(0.0, |r| analysis::cov_deq(&r.dstrain)),
            cov_deq_window: f64::NAN,
            wall_s: wall,
            material_s: inc.map_or(0.0, |r| r.material_s),
            ellipticity_lost_fraction: f64::NAN,
            ellipticity_median_ratio: f64::NAN,
            ellipticity_band_inclination_deg: f64::NAN,
            residual_history: inc.map_or(String::new(), |r| {
                r.residuals
                    .iter()
                    .map(|x| format!("{x:.3e}"))
                    .collect::<Vec<_>>()
                    .join(";")
            }),
        }
    }

    fn save_vtu(
        &self,
        s: &Solver,
        pvd: &mut Vec<(f64, String)>,
        ellipticity: Option<&Ellipticity>,
    ) -> Result<(), HostError> {
        if !self.scene.output.vtu {
            return Ok(());
        }
        let states = s.mat.states()?;
        let name = format!("biaxial_{:05}.vtu", s.state.increments);
        output::write_vtu(
            &self.out.join(&name),
            &CellFields {
                fem: self.fem,
                u: &s.state.u,
                strain: &s.state.strain,
                stress: &s.state.stress,
                state_names: &self.names,
                states: &states,
                ellipticity,
            },
        )?;
        pvd.retain(|(_, f)| *f != name);
        pvd.push((s.state.axial_strain, name));
        Ok(output::write_pvd(&self.out.join("biaxial.pvd"), pvd)?)
    }

    /// Measure the loss-of-ellipticity indicators after a converged increment, fill the row's
    /// columns and draw the map at the first probe where half of the points admit a band.
    /// A failed probe (an RVE that cannot follow a perturbation) is reported and skipped.
    fn probe_ellipticity(
        &self,
        solver: &mut Solver,
        res: &IncrementResult,
        row: &mut Row,
        rows: &[Row],
    ) -> Result<Option<Ellipticity>, HostError> {
        let e = match ellipticity::probe(
            &mut *solver.mat,
            &res.dstrain,
            &solver.state.tangent,
            self.scene.output.ellipticity_probe,
        ) {
            Ok(e) => e,
            Err(e) => {
                eprintln!(
                    "warning: increment {}: ellipticity probe failed: {e}",
                    solver.state.increments
                );
                return Ok(None);
            }
        };
        row.ellipticity_lost_fraction = e.lost_fraction();
        row.ellipticity_median_ratio = e.median_ratio();
        row.ellipticity_band_inclination_deg = e.median_inclination_lost();
        let first = row.ellipticity_lost_fraction >= 0.5
            && !rows.iter().any(|r| r.ellipticity_lost_fraction >= 0.5);
        if first && self.scene.output.pictures {
            figures::contour(
                &self.out.join("ellipticity_onset.png"),
                self.fem,
                &solver.state.u,
                &e.ratio,
                &format!(
                    "min det A / Eq. 9, ea = {:.2}%",
                    100.0 * solver.state.axial_strain
                ),
                "det ratio",
                &[],
            )?;
        }
        let b = self.scene.solver.branch_switch;
        if b > 0.0
            && solver.state.branch_switch_at.is_none()
            && row.ellipticity_lost_fraction >= self.scene.solver.branch_switch_fraction
        {
            self.switch_branch(solver, &e, b)?;
        }
        Ok(Some(e))
    }

    /// Branch switching (`solver.branch_switch`): the critical mode of the measured stiffness,
    /// scaled to `b` × the nominal platen displacement, becomes the next increment's first trial.
    fn switch_branch(&self, solver: &mut Solver, e: &Ellipticity, b: f64) -> Result<(), HostError> {
        let (mode, ratio, note) = match self.scene.solver.branch_mode {
            BranchMode::Kernel => {
                let re = bifurcation::spectrum_real_parts(self.fem, &e.measured)?;
                let re0 = bifurcation::spectrum_real_parts(self.fem, &solver.state.tangent)?;
                let negative = re.iter().filter(|x| **x < 0.0).count();
                // the most negative eigenvalue if any (the fastest-growing mode), else the least
                let shift = if negative > 0 {
                    re[0] * (1.0 + 1e-7)
                } else {
                    0.0
                };
                let m = bifurcation::kernel_mode(self.fem, &e.measured, shift, 30)?;
                let note = format!(
                    "{negative} eigenvalues with negative real part, least real part / Eq. 9 least = {:.3e}, inverse-iteration residual {:.2e}",
                    re[0] / re0[0],
                    m.residual
                );
                (m.mode, m.eigenvalue / re0[0], note)
            }
            BranchMode::Hill => {
                let m = bifurcation::critical_mode(self.fem, &e.measured)?;
                let r = bifurcation::critical_mode(self.fem, &solver.state.tangent)?;
                let partner = m.partner.as_ref().map_or(f64::NAN, |p| p.1 / r.eigenvalue);
                let note = format!("other mirror class {partner:.3e}");
                (m.asymmetric(), m.eigenvalue / r.eigenvalue, note)
            }
        };
        let amplitude = b * self.scene.loading.increment * self.fem.mesh.height;
        let strain = solver.state.axial_strain;
        eprintln!(
            "branch switching at axial strain {:.3}%: critical eigenvalue of the measured stiffness / Eq. 9 = {ratio:.3e} ({note}), mode amplitude {amplitude:.3e} m",
            100.0 * strain
        );
        if self.scene.output.pictures {
            // the mode's deviatoric strain on the mode's shape (largest displacement 4 % of the width)
            let shown: Vec<f64> = mode
                .iter()
                .map(|x| 0.04 * self.fem.mesh.width * x)
                .collect();
            let eq: Vec<f64> = self
                .fem
                .gp_strains(&mode)
                .iter()
                .map(deviatoric_strain)
                .collect();
            figures::contour(
                &self.out.join("branch_mode.png"),
                self.fem,
                &shown,
                &eq,
                &format!(
                    "critical mode, ea = {:.2}%, lambda ratio {ratio:.2e}",
                    100.0 * strain
                ),
                "mode eps_q",
                &[],
            )?;
        }
        let s = &mut solver.state;
        s.perturbation = Some(mode.iter().map(|x| amplitude * x).collect());
        s.branch_switch_at = Some(strain);
        s.branch_switch_eigen_ratio = Some(ratio);
        Ok(())
    }

    fn contours(&self, s: &Solver, tag: &str, marks: &[figures::Mark]) -> Result<(), HostError> {
        let eq: Vec<f64> = s.state.strain.iter().map(deviatoric_strain).collect();
        let pct = 100.0 * s.state.axial_strain;
        figures::contour(
            &self.out.join(format!("eps_q_{tag}.png")),
            self.fem,
            &s.state.u,
            &eq,
            &format!("deviatoric strain, ea = {pct:.2}%"),
            "eps_q",
            marks,
        )?;
        if let Some(k) = self.fa {
            let st = s.mat.states()?;
            let fa: Vec<f64> = st.iter().map(|v| v[k]).collect();
            figures::contour(
                &self.out.join(format!("fa_{tag}.png")),
                self.fem,
                &s.state.u,
                &fa,
                &format!("fabric anisotropy Fa, ea = {pct:.2}%"),
                "Fa",
                marks,
            )?;
        }
        Ok(())
    }
}

/// Run the scene with a given material backend.
pub fn run_with(
    scene_text: &str,
    scene: &Scene,
    opts: &Options,
    backend: Box<dyn MaterialBackend>,
) -> Result<RunResult, HostError> {
    let t_start = Instant::now();
    let out = opts.out.as_path();
    std::fs::create_dir_all(out).map_err(|source| HostError::OutputDir {
        path: out.to_path_buf(),
        source,
    })?;
    let library = backend.describe();
    let fem = Fem::new(scene)?;
    let mut solver = Solver::new(&fem, scene, backend)?;
    solver.verbose = opts.verbose;
    let names = solver.mat.state_names();
    if scene.output.ellipticity_every > 0 {
        // Fail now rather than at every probe if the library cannot do it.
        solver
            .mat
            .critical_band(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
            .map_err(HostError::NoCriticalBand)?;
    }
    let ctx = Ctx {
        fem: &fem,
        scene,
        out,
        fa: find_name(&names, &["fa", "fabric_anisotropy", "f_a"]),
        names: names.clone(),
    };
    let ckpt_path = out.join("checkpoint.bin");
    let mut rows: Vec<Row>;
    let mut tracker: Tracker;
    let mut pvd: Vec<(f64, String)>;
    let mut wall0 = 0.0;
    let mut histories: Vec<Vec<f64>> = Vec::new();
    // The latest loss-of-ellipticity probe (for the VTU files) and the time spent probing.
    let mut last_ellipticity: Option<Ellipticity> = None;
    let mut probe_s = 0.0;
    let resumed = opts.resume;
    if opts.resume {
        let c = checkpoint::read(&ckpt_path)?;
        if c.scene_text != scene_text {
            return Err(CheckpointError::OtherScene { path: ckpt_path }.into());
        }
        solver.mat.load(&c.points)?;
        solver.state = c.host;
        solver.material_time = c.material_s;
        rows = c.rows;
        tracker = c.tracker;
        pvd = c.pvd;
        wall0 = c.wall_s;
    } else {
        let reac = solver.committed_reactions();
        rows = vec![ctx.row(&solver, None, &reac, 0.0)];
        tracker = Tracker::default();
        pvd = Vec::new();
        output::write_csv(&out.join("curve.csv"), &rows)?;
        ctx.save_vtu(&solver, &mut pvd, last_ellipticity.as_ref())?;
    }
    let target = scene.loading.axial_strain;
    let pb = if opts.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let pb = indicatif::ProgressBar::new(1000);
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:36} {percent:>3}% of target strain | {msg} | {elapsed_precise} elapsed, ETA {eta_precise}")
                .unwrap(),
        );
        pb
    };
    let mut failure: Option<String> = None;
    let mut stopped = false;
    let save_every = scene.output.save_every;
    while solver.state.axial_strain < target * (1.0 - 1e-12) {
        if let Some(n) = opts.stop_after {
            if solver.state.increments >= n {
                stopped = true;
                break;
            }
        }
        let before = solver.state.strain.clone();
        let axial_before = solver.state.axial_strain;
        let t0 = Instant::now();
        let res = match solver.step(target) {
            Ok(r) => r,
            Err(e) => {
                failure = Some(e);
                break;
            }
        };
        let row = ctx.row(
            &solver,
            Some(&res),
            &res.reactions,
            t0.elapsed().as_secs_f64(),
        );
        let mut row = row;
        let every = scene.output.ellipticity_every;
        if every > 0 && solver.state.increments % every == 0 {
            let t = Instant::now();
            if let Some(e) = ctx.probe_ellipticity(&mut solver, &res, &mut row, &rows)? {
                last_ellipticity = Some(e);
            }
            let dt = t.elapsed().as_secs_f64();
            probe_s += dt;
            // Plugin time (the probe is batch updates and a revert).
            solver.material_time += dt;
        }
        histories.push(res.residuals.clone());
        let (window_cov, confirmed) = tracker.feed(
            &before,
            &solver.state.strain,
            axial_before,
            solver.state.axial_strain,
            solver.state.increments,
            analysis::OnsetRule {
                cov: scene.analysis.localization_cov,
                persist: scene.analysis.localization_persist,
                window: scene.analysis.localization_window,
            },
        );
        row.cov_deq_window = window_cov.unwrap_or(f64::NAN);
        rows.push(row);
        // every point's Fa after this increment (the band history, and the onset's Fa)
        let fa_now: Option<Vec<f64>> = match ctx.fa {
            Some(k) => {
                let st = solver.mat.states()?;
                Some(st.iter().map(|v| v[k]).collect())
            }
            None => None,
        };
        // every point's total εq after this increment (the band history and the snapshots)
        let eq_now: Vec<f64> = solver.state.strain.iter().map(deviatoric_strain).collect();
        if let Some(fa) = &fa_now {
            tracker
                .history
                .push((solver.state.axial_strain, fa.clone(), eq_now.clone()));
        }
        pb.set_position((1000.0 * solver.state.axial_strain / target) as u64);
        pb.set_message(format!(
            "ea {:.3}% inc {} it {} (total {}) cut {} |r| {:.1e}",
            100.0 * solver.state.axial_strain,
            solver.state.increments,
            res.iterations,
            solver.state.newton_iterations,
            solver.state.cutbacks,
            res.residuals.last().copied().unwrap_or(0.0)
        ));
        if confirmed {
            if let Some(fa) = &fa_now {
                tracker.record_fa_at_onset(fa);
            }
            if scene.output.pictures {
                ctx.contours(&solver, "onset", &[])?;
            }
        }
        for t in tracker.due_snapshots(&scene.output.snapshots, solver.state.axial_strain) {
            let snap = analysis::Snapshot {
                target: t,
                axial_strain: solver.state.axial_strain,
                eps_q: analysis::Spread::of(&eq_now),
                fa: fa_now.as_deref().map(analysis::Spread::of),
                tag: analysis::snapshot_tag(t),
            };
            if scene.output.pictures {
                ctx.contours(&solver, &snap.tag, &[])?;
            }
            tracker.snapshots.push(snap);
        }
        output::write_csv(&out.join("curve.csv"), &rows)?;
        let done = solver.state.axial_strain >= target * (1.0 - 1e-12);
        let stop_next = opts
            .stop_after
            .is_some_and(|n| solver.state.increments >= n);
        if solver.state.increments % save_every == 0 || done || stop_next {
            ctx.save_vtu(&solver, &mut pvd, last_ellipticity.as_ref())?;
            if scene.output.checkpoint {
                let points = solver.mat.save()?;
                checkpoint::write(
                    &ckpt_path,
                    &Checkpoint {
                        scene_text: scene_text.to_string(),
                        host: solver.state.clone(),
                        rows: rows.clone(),
                        tracker: tracker.clone(),
                        pvd: pvd.clone(),
                        points,
                        wall_s: wall0 + t_start.elapsed().as_secs_f64(),
                        material_s: solver.material_time,
                    },
                )?;
            }
        }
    }
    pb.finish_and_clear();

    // ---- analysis and pictures
    let st = &solver.state;
    let states = solver.mat.states()?;
    let band_field = tracker.band_field(&st.strain);
    let band = analysis::fit_band(&fem, &band_field, scene.analysis.band_fraction);
    let (mut peak_q, mut peak_e) = (f64::MIN, 0.0);
    for r in &rows {
        if r.deviatoric_stress > peak_q {
            peak_q = r.deviatoric_stress;
            peak_e = r.axial_strain;
        }
    }
    let inside = (0..band_field.len())
        .max_by(|&a, &b| band_field[a].total_cmp(&band_field[b]))
        .unwrap_or(0);
    let outside = (0..band_field.len())
        .min_by(|&a, &b| band_field[a].total_cmp(&band_field[b]))
        .unwrap_or(0);
    let fa_in_out = ctx.fa.filter(|_| tracker.onset_axial.is_some()).map(|k| {
        let (mut si, mut ni, mut so, mut no) = (0.0, 0, 0.0, 0);
        for e in 0..fem.mesh.elems.len() {
            for g in 0..4 {
                let v = states[4 * e + g][k];
                if band.cells[e] {
                    si += v;
                    ni += 1;
                } else {
                    so += v;
                    no += 1;
                }
            }
        }
        (
            (ni > 0).then(|| si / ni as f64),
            (no > 0).then(|| so / no as f64),
        )
    });
    // Fa and εq inside and outside the final high-strain zone along the whole run.
    let zone = analysis::high_strain_cells(&band_field);
    let history = analysis::band_history(&tracker, &zone);
    let mut fa_history = None;
    if !history.is_empty() {
        let mut csv = String::from(
            "axial_strain,fa_inside_band,fa_outside_band,eps_q_inside_band,eps_q_outside_band\n",
        );
        for h in &history {
            csv.push_str(&format!(
                "{:e},{:e},{:e},{:e},{:e}\n",
                h.axial_strain, h.fa_inside, h.fa_outside, h.eps_q_inside, h.eps_q_outside
            ));
        }
        output::write_atomic(&out.join("fa_history.csv"), csv.as_bytes())?;
        let (excess, at) = history
            .iter()
            .map(|h| (h.fa_inside - h.fa_outside, h.axial_strain))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap_or((f64::NAN, f64::NAN));
        let last_higher = history
            .iter()
            .rev()
            .find(|h| h.fa_inside > h.fa_outside)
            .map(|h| h.axial_strain);
        fa_history = Some(FaBandHistory {
            max_inside_minus_outside: excess,
            at_axial_strain: at,
            last_axial_strain_inside_higher: last_higher,
        });
        if scene.output.pictures {
            figures::band_history(&out.join("fa_history.png"), &history)?;
        }
    }
    // How early the final strain pattern was selected: the correlation of every increment's εq
    // field with the final one, and from where it stays at or above PATTERN_THRESHOLD.
    let final_eq: Vec<f64> = st.strain.iter().map(deviatoric_strain).collect();
    let selection = analysis::pattern_correlation(&tracker, &final_eq);
    let mut band_selection = None;
    if !selection.is_empty() {
        let mut csv = String::from("axial_strain,eps_q_correlation_with_final\n");
        for (a, r) in &selection {
            csv.push_str(&format!("{a:e},{r:e}\n"));
        }
        output::write_atomic(&out.join("band_selection.csv"), csv.as_bytes())?;
        let at = |strain: f64| {
            selection
                .iter()
                .find(|(a, _)| *a >= strain * (1.0 - 1e-9))
                .map(|&(_, r)| r)
        };
        let snaps: Vec<SnapshotCorrelation> = tracker
            .snapshots
            .iter()
            .map(|s| SnapshotCorrelation {
                target: s.target,
                axial_strain: s.axial_strain,
                r: at(s.axial_strain),
            })
            .collect();
        band_selection = Some(BandSelection {
            threshold: analysis::PATTERN_THRESHOLD,
            pattern_fixed_from_axial_strain: analysis::pattern_fixed_from(
                &selection,
                analysis::PATTERN_THRESHOLD,
            ),
            r_at_snapshots: snaps,
            r_at_onset: tracker.onset_axial.and_then(at),
        });
        if scene.output.pictures {
            figures::band_selection(
                &out.join("band_selection.png"),
                &selection,
                (peak_q > f64::MIN).then_some(peak_e),
                tracker.onset_axial,
            )?;
        }
    }
    let mut networks = None;
    if scene.output.pictures {
        figures::load_curve(
            &out.join("load_curve.png"),
            &rows,
            if scene.title.is_empty() {
                "biaxial test"
            } else {
                &scene.title
            },
        )?;
        let marks = [
            figures::Mark {
                gp: outside,
                label: "A".into(),
            },
            figures::Mark {
                gp: inside,
                label: "B".into(),
            },
        ];
        ctx.contours(&solver, "final", &marks)?;
        let pa = solver.mat.particles(outside)?;
        if !pa.is_empty() {
            let ca = solver.mat.contacts(outside)?;
            let pb_ = solver.mat.particles(inside)?;
            let cb = solver.mat.contacts(inside)?;
            networks = Some(ForceNetworks {
                outside_gp: outside,
                inside_gp: inside,
                outside: analysis::network_stats(&ca),
                inside: analysis::network_stats(&cb),
            });
            figures::force_networks(
                &out.join("force_network.png"),
                &[
                    (format!("(a) A outside, GP {outside}"), pa, ca),
                    (format!("(b) B inside, GP {inside}"), pb_, cb),
                ],
            )?;
        }
    }
    // First increment at which half of the probed points admit a band.
    let ellipticity_onset = rows.iter().find(|r| r.ellipticity_lost_fraction >= 0.5);
    let wall = wall0 + t_start.elapsed().as_secs_f64();
    let mat_s = solver.material_time;
    let status = match (&failure, stopped) {
        (Some(e), _) => format!("failed: {e}"),
        (None, true) => "stopped".to_string(),
        (None, false) => "completed".to_string(),
    };
    let summary = Summary {
        title: scene.title.clone(),
        status,
        library,
        mesh: format!("{}x{}", scene.mesh.nx, scene.mesh.ny),
        gauss_points: fem.n_gps(),
        accept_tolerance: scene.solver.accept_tolerance,
        footprint_ratio: solver.footprint_ratio,
        accept_tolerance_effective: scene.solver.accept_tolerance * solver.footprint_ratio,
        platens: format!("{:?}", scene.boundary.platens).to_lowercase(),
        confining_pressure: scene.boundary.confining_pressure,
        axial_strain_final: st.axial_strain,
        peak_deviatoric_stress: peak_q,
        axial_strain_at_peak: peak_e,
        final_deviatoric_stress: rows.last().map(|r| r.deviatoric_stress),
        localization_onset_axial_strain: tracker.onset_axial,
        localization_onset_increment: tracker.onset_increment,
        band_angle_deg: if tracker.onset_axial.is_some() {
            band.angle_deg
        } else {
            None
        },
        band_signed_angle_deg: band
            .signed_angle_deg
            .is_finite()
            .then_some(band.signed_angle_deg),
        band_elongation: band.elongation.is_finite().then_some(band.elongation),
        band_cells: band.cells.iter().filter(|b| **b).count(),
        fa_inside_band: fa_in_out.and_then(|x| x.0),
        fa_outside_band: fa_in_out.and_then(|x| x.1),
        fa_high_strain_at_onset: tracker.fa_at_onset.map(|x| x.0),
        fa_rest_at_onset: tracker.fa_at_onset.map(|x| x.1),
        force_networks: networks,
        increments: st.increments,
        newton_iterations: st.newton_iterations,
        newton_iterations_per_increment: st.newton_iterations as f64
            / (st.increments.max(1)) as f64,
        cutbacks: st.cutbacks,
        accepted_unconverged: st.accepted_unconverged,
        rve_updates: st.rve_updates,
        dem_steps: st.dem_steps,
        dem_steps_per_rve_update: st.dem_steps / st.rve_updates.max(1) as f64,
        wall_s: wall,
        material_s: mat_s,
        fem_and_output_s: wall - mat_s,
        material_fraction: mat_s / wall.max(1e-12),
        material_wall_s_per_rve_update: mat_s / st.rve_updates.max(1) as f64,
        resumed,
        ellipticity_loss_axial_strain: ellipticity_onset.map(|r| r.axial_strain),
        ellipticity_band_inclination_deg: ellipticity_onset
            .map(|r| r.ellipticity_band_inclination_deg),
        ellipticity_probe_s: probe_s,
        branch_switch_axial_strain: solver.state.branch_switch_at,
        branch_switch_eigenvalue_ratio: solver.state.branch_switch_eigen_ratio,
        fa_band_history: fa_history,
        snapshots: tracker.snapshots.clone(),
        band_selection,
        localization_window: scene.analysis.localization_window,
    };
    // Through a Value: its keys are sorted, so the file's key order does not follow the struct.
    let summary = serde_json::to_value(&summary)?;
    output::write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary).unwrap().as_bytes(),
    )?;
    if let Some(e) = failure {
        return Err(HostError::Failed {
            out: out.to_path_buf(),
            message: e,
        });
    }
    Ok(RunResult {
        summary,
        rows,
        state: solver.state.clone(),
        residual_histories: histories,
        states,
        state_names: names,
    })
}
