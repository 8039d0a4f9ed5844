//! Speed against accuracy, measured: sweeps the knobs a user turns, at the RVE level (drained
//! biaxial element test; strain-driven update sequence of one Gauss point) and at the
//! boundary-value level (the Q1 biaxial host on preset variants), and measures for every
//! setting the cost (DEM steps and disc-steps — load-independent —, RVE updates, Newton
//! iterations, wall time with the machine's load beside it) and the error against the most
//! accurate setting of the sweep, over several packing seeds. Errors below the reference's own
//! seed-to-seed scatter are not claimed. Usage and definitions: docs/results/study.md.
//!
//! ```text
//! cargo build --release --bins --examples
//! target/release/examples/study [--scale small|full] [--levels element,sequence,bvp,paper] [--seeds N] [--out DIR] [--only KNOB,..] [--jobs N] [--reuse] [--quiet]
//! ```
//!
//! Writes `runs.csv` (every run), `settings.csv` (every setting: cost, error per metric, front
//! membership), `summary.md` (the tables), `pareto_<level>_<knob>.png` and
//! `pareto_<level>_overall.png`.

#[path = "../biaxial/src/plot.rs"]
#[allow(dead_code, clippy::neg_cmp_op_on_partial_ord)]
mod plot;

mod bvp;
mod pareto;
mod plots;
mod rve;

use clap::Parser;
use pareto::{error_stat, mean, pareto_front, ErrorStat};
use rve::{Measured, RveSetting, SequenceOptions};
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "study",
    about = "Speed against accuracy of grainmat's knobs, measured"
)]
struct Cli {
    /// Sweep size: `small` (minutes, 4 seeds, up to 1000 discs, the `quick` host preset) or
    /// `full` (the benchmark: 8 seeds, up to 4000 discs, the `fast` host preset; hours).
    #[arg(long, default_value = "small")]
    scale: String,
    /// Levels to run, comma-separated: element, sequence, bvp, paper (the presets `fast`,
    /// `balanced` and `accurate` on the paper's problem against `accurate`: hours; not in the
    /// default).
    #[arg(long, default_value = "element,sequence,bvp", value_delimiter = ',')]
    levels: Vec<String>,
    /// Packing seeds per setting (default: 4 small, 8 full).
    #[arg(long)]
    seeds: Option<u64>,
    /// Packing seeds per host (bvp) setting (default: 3 small, 4 full).
    #[arg(long)]
    bvp_seeds: Option<u64>,
    /// Only these knobs (e.g. `discs,rate`; default all).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Output folder.
    #[arg(long, default_value = "out/study")]
    out: PathBuf,
    /// The biaxial host binary (default: next to this example).
    #[arg(long)]
    host: Option<PathBuf>,
    /// Host runs at once (bvp and paper levels; each gets cores/jobs threads). Their DEM steps,
    /// iterations and curves do not depend on it; their wall times do.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Read a host run whose folder in `--out` already holds a completed `summary.json` instead
    /// of running it again (resume an interrupted study; the folder name hashes the scene's
    /// physics, not the library: use a new `--out` after changing the engine).
    #[arg(long)]
    reuse: bool,
    /// Run no host: read the completed runs in `--out` (as `--reuse`) and report the others as
    /// not run (a study of the runs made so far, or made elsewhere).
    #[arg(long)]
    no_run: bool,
    /// Write the host runs' scene files and print, one per line, `<scene> <run folder>`, then
    /// exit: run them elsewhere (`biaxial <scene> --out <run folder>`, other machines), then
    /// the study with `--reuse`.
    #[arg(long)]
    plan: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// A setting of one level.
#[derive(Clone, Debug)]
enum Setting {
    Element(RveSetting),
    Sequence(RveSetting),
    Host(bvp::Variant),
}

impl Setting {
    fn key(&self) -> String {
        match self {
            Setting::Element(s) => format!("element {s:?}"),
            Setting::Sequence(s) => format!("sequence {s:?}"),
            Setting::Host(v) => format!("host {:?} {:?}", v.preset, v.overrides),
        }
    }
}

/// One knob swept at one level: its values (label, setting) and which is the reference.
struct Sweep {
    level: &'static str,
    knob: String,
    values: Vec<(String, Setting)>,
    reference: usize,
    /// Packing seeds of every value (set by the plan).
    seeds: u64,
    /// Names of the metrics whose largest error is the setting's error.
    headline: Vec<&'static str>,
}

/// Study size.
struct Plan {
    seeds: u64,
    element_strain: f64,
    sequence: SequenceOptions,
    host_base: &'static str,
    sweeps: Vec<Sweep>,
}

fn element_sweeps(full: bool) -> Vec<Sweep> {
    let base = RveSetting {
        discs: if full { 2000 } else { 400 },
        ..RveSetting::default()
    };
    // The stresses the issue's target names (peak, 1 %, 5 %); dilatancy, fabric, εv and the
    // stiffnesses are in the per-metric table.
    let head = vec!["peak_qp", "qp_1pc", "qp_5pc"];
    let mut out = Vec::new();
    let mut knob = |name: &str, vals: Vec<(String, RveSetting)>, reference: usize| {
        out.push(Sweep {
            level: "element",
            knob: name.into(),
            values: vals
                .into_iter()
                .map(|(l, s)| (l, Setting::Element(s)))
                .collect(),
            reference,
            seeds: 0,
            headline: head.clone(),
        });
    };
    let sizes: Vec<usize> = if full {
        vec![100, 200, 400, 1000, 2000, 4000]
    } else {
        vec![100, 200, 400, 1000]
    };
    let rates: Vec<f64> = if full {
        vec![1e-4, 3e-5, 1e-5, 3e-6, 1e-6]
    } else {
        vec![1e-4, 3e-5, 1e-5, 3e-6]
    };
    let dts: Vec<f64> = if full {
        vec![0.7, 0.5, 0.3, 0.2, 0.1]
    } else {
        vec![0.5, 0.3, 0.15]
    };
    let dampings = [0.05, 0.1, 0.2, 0.4];
    knob(
        "discs",
        sizes
            .iter()
            .map(|&n| {
                (
                    n.to_string(),
                    RveSetting {
                        discs: n,
                        ..base.clone()
                    },
                )
            })
            .collect(),
        sizes.len() - 1,
    );
    knob(
        "rate",
        rates
            .iter()
            .map(|&r| {
                (
                    format!("{r:e}"),
                    RveSetting {
                        rate: r,
                        ..base.clone()
                    },
                )
            })
            .collect(),
        rates.len() - 1,
    );
    knob(
        "dt_factor",
        dts.iter()
            .map(|&d| {
                (
                    d.to_string(),
                    RveSetting {
                        dt_factor: d,
                        ..base.clone()
                    },
                )
            })
            .collect(),
        dts.len() - 1,
    );
    // Damping is a parameter of the model (Table 1: 0.2), not a numerical knob with an
    // accurate end: the errors are departures from the Table 1 response.
    knob(
        "damping",
        dampings
            .iter()
            .map(|&d| {
                (
                    d.to_string(),
                    RveSetting {
                        damping: d,
                        ..base.clone()
                    },
                )
            })
            .collect(),
        2,
    );
    // Presets' RVEs against the accurate end of every knob at once.
    let accurate = RveSetting {
        discs: *sizes.last().unwrap(),
        rate: *rates.last().unwrap(),
        dt_factor: *dts.last().unwrap(),
        ..base.clone()
    };
    let mut presets = vec![
        (
            "quick:150@1e-5".to_string(),
            RveSetting {
                discs: 150,
                ..RveSetting::default()
            },
        ),
        ("fast:400@1e-5".to_string(), RveSetting::default()),
        (
            "fast:400@1e-4".to_string(),
            RveSetting {
                rate: 1e-4,
                ..RveSetting::default()
            },
        ),
        (
            "paper:2000@1e-5".to_string(),
            RveSetting {
                discs: 2000,
                ..RveSetting::default()
            },
        ),
        (
            "paper:2000@3e-5".to_string(),
            RveSetting {
                discs: 2000,
                rate: 3e-5,
                ..RveSetting::default()
            },
        ),
    ];
    presets.push(("accurate-end".to_string(), accurate));
    let r = presets.len() - 1;
    knob("presets", presets, r);
    out
}

fn sequence_sweeps(full: bool) -> Vec<Sweep> {
    let base = RveSetting {
        discs: if full { 2000 } else { 400 },
        ..RveSetting::default()
    };
    let head = vec!["qp_1pc", "qp_end", "syy_end_kPa"];
    let mut out = Vec::new();
    let mut knob = |name: &str, vals: Vec<(String, RveSetting)>| {
        let reference = vals.len() - 1;
        out.push(Sweep {
            level: "sequence",
            knob: name.into(),
            values: vals
                .into_iter()
                .map(|(l, s)| (l, Setting::Sequence(s)))
                .collect(),
            reference,
            seeds: 0,
            headline: head.clone(),
        });
    };
    let rates: Vec<f64> = if full {
        vec![1e-4, 3e-5, 1e-5, 3e-6, 1e-6]
    } else {
        vec![1e-4, 3e-5, 1e-5, 3e-6]
    };
    knob(
        "update_rate",
        rates
            .iter()
            .map(|&r| {
                (
                    format!("{r:e}"),
                    RveSetting {
                        rate: r,
                        ..base.clone()
                    },
                )
            })
            .collect(),
    );
    knob(
        "relax_max_steps",
        [0u64, 100, 400, 2000]
            .iter()
            .map(|&m| {
                (
                    m.to_string(),
                    RveSetting {
                        relax_max_steps: m,
                        ..base.clone()
                    },
                )
            })
            .collect(),
    );
    knob(
        "relax_tolerance",
        [0.1, 0.03, 0.01, 0.003]
            .iter()
            .map(|&t| {
                (
                    t.to_string(),
                    RveSetting {
                        relax_tolerance: t,
                        relax_max_steps: 2000,
                        ..base.clone()
                    },
                )
            })
            .collect(),
    );
    out
}

fn host_sweeps(full: bool) -> Vec<Sweep> {
    use toml::Value as V;
    let head = vec!["peak_q_kPa", "q_half_kPa", "q_end_kPa"];
    let mut out = Vec::new();
    let mut knob = |name: &str, vals: Vec<(String, Vec<(&str, V)>)>, reference: usize| {
        out.push(Sweep {
            level: "bvp",
            knob: name.into(),
            values: vals
                .into_iter()
                .map(|(l, o)| {
                    (
                        l,
                        Setting::Host(bvp::Variant {
                            preset: None,
                            overrides: o.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
                        }),
                    )
                })
                .collect(),
            reference,
            seeds: 0,
            headline: head.clone(),
        });
    };
    let s = |x: &str| V::String(x.into());
    knob(
        "tangent",
        vec![
            ("elastic".into(), vec![("solver.tangent", s("elastic"))]),
            ("secant".into(), vec![("solver.tangent", s("secant"))]),
            (
                "consistent".into(),
                vec![("solver.tangent", s("consistent"))],
            ),
        ],
        0,
    );
    knob(
        "method",
        vec![
            ("broyden".into(), vec![("solver.method", s("broyden"))]),
            ("newton".into(), vec![("solver.method", s("newton"))]),
        ],
        1,
    );
    knob(
        "tolerance",
        vec![
            ("3e-3".into(), vec![("solver.tolerance", V::Float(3e-3))]),
            ("1e-3".into(), vec![("solver.tolerance", V::Float(1e-3))]),
            (
                "3e-4".into(),
                vec![
                    ("solver.tolerance", V::Float(3e-4)),
                    ("solver.max_iterations", V::Integer(40)),
                ],
            ),
        ],
        2,
    );
    knob(
        "accept_tolerance",
        vec![
            (
                "3e-2".into(),
                vec![("solver.accept_tolerance", V::Float(3e-2))],
            ),
            (
                "1e-2".into(),
                vec![("solver.accept_tolerance", V::Float(1e-2))],
            ),
            (
                "3e-3".into(),
                vec![("solver.accept_tolerance", V::Float(3e-3))],
            ),
        ],
        2,
    );
    knob(
        "increment",
        vec![
            ("2e-3".into(), vec![("loading.increment", V::Float(2e-3))]),
            ("1e-3".into(), vec![("loading.increment", V::Float(1e-3))]),
            ("5e-4".into(), vec![("loading.increment", V::Float(5e-4))]),
        ],
        2,
    );
    let meshes: Vec<(usize, usize)> = if full {
        vec![(3, 5), (6, 10), (9, 15)]
    } else {
        vec![(2, 4), (3, 6)]
    };
    let r = meshes.len() - 1;
    knob(
        "mesh",
        meshes
            .iter()
            .map(|&(nx, ny)| {
                (
                    format!("{nx}x{ny}"),
                    vec![
                        ("mesh.nx", V::Integer(nx as i64)),
                        ("mesh.ny", V::Integer(ny as i64)),
                    ],
                )
            })
            .collect(),
        r,
    );
    // Cost levers (docs/engine.md, "Warm start"): the reference is the cold update (off).
    let ws = "material.law.rve.update.warm_start";
    knob(
        "warm_start",
        [0.0, 0.1, 0.3, 0.5, 1.0]
            .iter()
            .map(|&w| (w.to_string(), vec![(ws, V::Float(w))]))
            .collect(),
        0,
    );
    knob(
        "warm_skip",
        [0.0, 1e-6, 3e-6, 1e-5]
            .iter()
            .map(|&k| {
                (
                    if k == 0.0 {
                        "cold".to_string()
                    } else {
                        format!("{k:e}")
                    },
                    if k == 0.0 {
                        vec![(ws, V::Float(0.0))]
                    } else {
                        vec![
                            (ws, V::Float(0.5)),
                            ("material.law.rve.update.warm_skip", V::Float(k)),
                        ]
                    },
                )
            })
            .collect(),
        0,
    );
    knob(
        "stagnation",
        [2i64, 3, 4, 6]
            .iter()
            .map(|&n| (n.to_string(), vec![("solver.stagnation", V::Integer(n))]))
            .collect(),
        3,
    );
    knob(
        "relax_max_steps",
        [100i64, 200, 400]
            .iter()
            .map(|&n| {
                (
                    n.to_string(),
                    vec![("material.law.rve.update.relax_max_steps", V::Integer(n))],
                )
            })
            .collect(),
        2,
    );
    // The levers of the `paper-fast` preset together, against the base preset.
    knob(
        "levers",
        vec![
            ("base".into(), vec![]),
            ("warm 0.5".into(), vec![(ws, V::Float(0.5))]),
            (
                "warm 0.5 + tolerance 3e-3".into(),
                vec![(ws, V::Float(0.5)), ("solver.tolerance", V::Float(3e-3))],
            ),
        ],
        0,
    );
    let sizes: Vec<i64> = if full {
        vec![150, 400, 1000, 2000]
    } else {
        vec![100, 150, 400]
    };
    let r = sizes.len() - 1;
    knob(
        "rve_discs",
        sizes
            .iter()
            .map(|&n| {
                (
                    n.to_string(),
                    vec![("material.law.rve.particles.count", V::Integer(n))],
                )
            })
            .collect(),
        r,
    );
    out
}

/// The presets on the paper's problem (240 RVEs of the 6 × 10 mesh, to 5 %), each against
/// `accurate` over the same packing seeds: the error of `fast` and `balanced` and the
/// reference's own seed-to-seed scatter (docs/results/study.md, "The presets over seeds").
fn paper_sweeps() -> Vec<Sweep> {
    let values = ["fast", "balanced", "accurate"]
        .iter()
        .map(|&p| {
            (
                p.to_string(),
                Setting::Host(bvp::Variant {
                    preset: Some(p),
                    overrides: Vec::new(),
                }),
            )
        })
        .collect();
    vec![Sweep {
        level: "paper",
        knob: "presets".into(),
        values,
        reference: 2,
        seeds: 0,
        headline: vec!["peak_q_kPa", "q_end_kPa", "q_end_mean_kPa"],
    }]
}

/// Everything measured for one (setting, seed).
#[derive(Clone, Debug, Default)]
struct Outcome {
    metrics: BTreeMap<String, f64>,
    discs: usize,
    dem_steps: f64,
    disc_steps: f64,
    rve_updates: f64,
    newton_iterations: f64,
    packing_steps: f64,
    wall_s: f64,
    load1: f64,
    extra: BTreeMap<String, f64>,
    error: Option<String>,
    /// Host runs: the load curve (axial strain, q in kPa).
    curve: Vec<(f64, f64)>,
}

/// 1-minute load average (the machine's load beside every timing).
fn load1() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|x| x.parse().ok()))
        .unwrap_or(f64::NAN)
}

struct Runner {
    out: PathBuf,
    host: PathBuf,
    /// Preset texts of the host levels: the bvp level's base (key `""`) and the paper level's.
    preset_texts: HashMap<&'static str, String>,
    reuse: bool,
    no_run: bool,
    packings: HashMap<String, (grainmat::dem::Assembly, u64)>,
    sequence: SequenceOptions,
    element_strain: f64,
}

impl Runner {
    fn packing(
        &mut self,
        s: &RveSetting,
        seed: u64,
    ) -> grainmat::GmResult<&(grainmat::dem::Assembly, u64)> {
        let key = s.packing_key(seed);
        if !self.packings.contains_key(&key) {
            let p = rve::pack(s, seed)?;
            self.packings.insert(key.clone(), p);
        }
        Ok(&self.packings[&key])
    }

    fn from_measured(m: Measured, discs: usize, load: f64) -> Outcome {
        Outcome {
            metrics: m.metrics,
            discs,
            dem_steps: m.dem_steps as f64,
            disc_steps: m.dem_steps as f64 * discs as f64,
            rve_updates: m.rve_updates as f64,
            newton_iterations: 0.0,
            packing_steps: m.packing_steps as f64,
            wall_s: m.wall_s,
            load1: load,
            extra: m.extra,
            error: None,
            curve: Vec::new(),
        }
    }

    fn run(&mut self, setting: &Setting, seed: u64, levers: bool) -> Outcome {
        let load = load1();
        let failed = |e: String| Outcome {
            error: Some(e),
            load1: load,
            ..Outcome::default()
        };
        match setting {
            Setting::Element(s) => {
                let strain = self.element_strain;
                let (a, steps) = match self.packing(s, seed) {
                    Ok((a, st)) => (a.clone(), *st),
                    Err(e) => return failed(e.to_string()),
                };
                match rve::run_element(&a, steps, s, strain) {
                    Ok(m) => Self::from_measured(m, s.discs, load),
                    Err(e) => failed(e.to_string()),
                }
            }
            Setting::Sequence(s) => {
                let key = s.packing_key(seed);
                let file = self.out.join("packings").join(format!("{key}.json"));
                if !file.exists() {
                    let (a, _) = match self.packing(s, seed) {
                        Ok(p) => p,
                        Err(e) => return failed(e.to_string()),
                    };
                    if let Err(e) = rve::write_packing(a, &file) {
                        return failed(e.to_string());
                    }
                }
                let mut opts = self.sequence.clone();
                opts.levers = levers;
                match rve::run_sequence(s, &file.to_string_lossy(), &opts) {
                    Ok(m) => Self::from_measured(m, s.discs, load),
                    Err(e) => failed(e.to_string()),
                }
            }
            Setting::Host(v) => host_outcome(
                &self.out,
                &self.host,
                &self.preset_texts,
                v,
                seed,
                (self.reuse, self.no_run),
                0,
            ),
        }
    }
}

/// Write the scene file of a host run; its path, the run's folder (named by the scene's
/// physics and seed, [`bvp::run_name`]) and the scene's text.
fn host_scene(
    out: &std::path::Path,
    preset_texts: &HashMap<&'static str, String>,
    v: &bvp::Variant,
    seed: u64,
) -> Result<(PathBuf, PathBuf, String), String> {
    let base = preset_texts
        .get(v.preset.unwrap_or(""))
        .cloned()
        .unwrap_or_default();
    let text = bvp::variant_scene(&base, v, seed)?;
    let name = bvp::run_name(&text, seed);
    let scene = out.join("scenes").join(format!("{name}.toml"));
    std::fs::write(&scene, &text).map_err(|e| format!("{}: {e}", scene.display()))?;
    Ok((scene, out.join("host").join(name), text))
}

/// One host run (or, with `reuse`, the completed run already in its folder) as an outcome.
fn host_outcome(
    out: &std::path::Path,
    host: &std::path::Path,
    preset_texts: &HashMap<&'static str, String>,
    v: &bvp::Variant,
    seed: u64,
    (reuse, no_run): (bool, bool),
    threads: usize,
) -> Outcome {
    let load = load1();
    let failed = |e: String| Outcome {
        error: Some(e),
        load1: load,
        ..Outcome::default()
    };
    let (scene, dir, text) = match host_scene(out, preset_texts, v, seed) {
        Ok(p) => p,
        Err(e) => return failed(e),
    };
    let done = (reuse || no_run)
        .then(|| bvp::read_host_run(&dir).ok())
        .flatten();
    let run = match done {
        Some(h) => Ok(h),
        None if no_run => Err(format!("not run (--no-run): {}", dir.display())),
        None => bvp::run_host(host, &scene, &dir, threads),
    };
    match run {
        Ok(h) => {
            let discs = toml::from_str::<toml::Table>(&text)
                .ok()
                .and_then(|t| t["material"]["law"]["rve"]["particles"]["count"].as_integer())
                .unwrap_or(0) as usize;
            Outcome {
                metrics: h.metrics,
                discs,
                dem_steps: h.dem_steps,
                disc_steps: h.dem_steps * discs as f64,
                rve_updates: h.rve_updates,
                newton_iterations: h.newton_iterations,
                packing_steps: 0.0,
                wall_s: h.wall_s,
                load1: load,
                extra: BTreeMap::from([("increments".to_string(), h.increments)]),
                error: None,
                curve: h.curve,
            }
        }
        Err(e) => failed(e),
    }
}

/// One setting's aggregate.
struct Aggregate {
    level: &'static str,
    knob: String,
    value: String,
    is_reference: bool,
    seeds: usize,
    failed: usize,
    cost_disc_steps: f64,
    cost_dem_steps: f64,
    cost_updates: f64,
    cost_iterations: f64,
    wall_s: f64,
    load1: f64,
    stats: BTreeMap<String, ErrorStat>,
    error: f64,
    floor: f64,
    resolved: bool,
    on_knob_front: bool,
    on_overall_front: bool,
}

fn main() {
    let cli = Cli::parse();
    let full = match cli.scale.as_str() {
        "small" => false,
        "full" => true,
        s => {
            eprintln!("error: --scale must be small or full, got '{s}'");
            std::process::exit(2);
        }
    };
    let seeds = cli.seeds.unwrap_or(if full { 8 } else { 4 });
    let mut plan = Plan {
        seeds,
        element_strain: 0.05,
        sequence: SequenceOptions {
            increment: 1e-3,
            axial_strain: if full { 0.05 } else { 0.02 },
            corrections: 3,
            levers: false,
        },
        host_base: if full { "fast" } else { "quick" },
        sweeps: Vec::new(),
    };
    for l in &cli.levels {
        match l.as_str() {
            "element" => plan.sweeps.extend(element_sweeps(full)),
            "sequence" => plan.sweeps.extend(sequence_sweeps(full)),
            "bvp" => plan.sweeps.extend(host_sweeps(full)),
            "paper" => plan.sweeps.extend(paper_sweeps()),
            other => {
                eprintln!("error: unknown level '{other}' (element, sequence, bvp, paper)");
                std::process::exit(2);
            }
        }
    }
    if !cli.only.is_empty() {
        plan.sweeps.retain(|s| cli.only.contains(&s.knob));
    }
    let bvp_seeds = cli.bvp_seeds.unwrap_or(if full { 4 } else { 3 });
    for s in &mut plan.sweeps {
        s.seeds = if s.level == "bvp" || s.level == "paper" {
            bvp_seeds
        } else {
            plan.seeds
        };
    }
    for d in ["packings", "scenes", "host"] {
        std::fs::create_dir_all(cli.out.join(d)).expect("output folder");
    }
    let host = cli.host.clone().unwrap_or_else(bvp::default_host);
    let mut wanted: Vec<(&'static str, &'static str)> = Vec::new();
    if plan.sweeps.iter().any(|s| s.level == "bvp") {
        wanted.push(("", plan.host_base));
    }
    for s in plan.sweeps.iter().filter(|s| s.level == "paper") {
        for (_, v) in &s.values {
            if let Setting::Host(bvp::Variant {
                preset: Some(p), ..
            }) = v
            {
                wanted.push((p, p));
            }
        }
    }
    let mut preset_texts = HashMap::new();
    for (key, name) in wanted {
        match bvp::preset_text(&host, name) {
            Ok(t) => {
                preset_texts.insert(key, t);
            }
            Err(e) => {
                eprintln!(
                    "error: the host levels need the host ({}): {e}",
                    host.display()
                );
                std::process::exit(2);
            }
        }
    }
    if cli.jobs == 0 {
        eprintln!("error: --jobs must be at least 1");
        std::process::exit(2);
    }
    let mut runner = Runner {
        out: cli.out.clone(),
        host,
        preset_texts,
        reuse: cli.reuse,
        no_run: cli.no_run,
        packings: HashMap::new(),
        sequence: plan.sequence.clone(),
        element_strain: plan.element_strain,
    };
    // Unique runs, in order.
    let mut order: Vec<(String, Setting, u64)> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for s in &plan.sweeps {
        for (_, v) in &s.values {
            for seed in 1..=s.seeds {
                let k = format!("{}#{seed}", v.key());
                if seen.insert(k.clone()) {
                    order.push((k, v.clone(), seed));
                }
            }
        }
    }
    if cli.plan {
        for (_, setting, seed) in &order {
            if let Setting::Host(v) = setting {
                match host_scene(&runner.out, &runner.preset_texts, v, *seed) {
                    Ok((scene, dir, _)) => println!("{} {}", scene.display(), dir.display()),
                    Err(e) => {
                        eprintln!("error: {e}");
                        std::process::exit(1);
                    }
                }
            }
        }
        return;
    }
    // Lever measurements: the sequence level's base setting, every seed.
    let lever_base = plan.sweeps.iter().any(|s| s.level == "sequence").then(|| {
        Setting::Sequence(RveSetting {
            discs: if full { 2000 } else { 400 },
            ..RveSetting::default()
        })
    });
    let total = order.len() + lever_base.as_ref().map_or(0, |_| plan.seeds as usize);
    let bar = if cli.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(total as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta} {msg}",
            )
            .unwrap()
            .progress_chars("=> "),
        );
        b
    };
    let t_start = std::time::Instant::now();
    let load_start = load1();
    let mut results: HashMap<String, Outcome> = HashMap::new();
    if cli.jobs > 1 {
        // Host runs in parallel processes first (cores shared among them).
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = (cores / cli.jobs).max(1);
        let hosts: Vec<&(String, Setting, u64)> = order
            .iter()
            .filter(|(_, s, _)| matches!(s, Setting::Host(_)))
            .collect();
        let next = std::sync::atomic::AtomicUsize::new(0);
        let done = std::sync::Mutex::new(Vec::new());
        std::thread::scope(|sc| {
            for _ in 0..cli.jobs.min(hosts.len()) {
                sc.spawn(|| loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some((k, Setting::Host(v), seed)) = hosts.get(i).copied() else {
                        break;
                    };
                    let o = host_outcome(
                        &runner.out,
                        &runner.host,
                        &runner.preset_texts,
                        v,
                        *seed,
                        (runner.reuse, runner.no_run),
                        threads,
                    );
                    if let Some(e) = &o.error {
                        bar.println(format!("run failed: {} seed {seed}: {e}", short(k)));
                    }
                    bar.inc(1);
                    done.lock().expect("results").push((k.clone(), o));
                });
            }
        });
        results.extend(done.into_inner().expect("results"));
    }
    for (k, setting, seed) in &order {
        if results.contains_key(k) {
            continue;
        }
        bar.set_message(format!("{} seed {seed}", short(k)));
        let o = runner.run(setting, *seed, false);
        if let Some(e) = &o.error {
            bar.println(format!("run failed: {} seed {seed}: {e}", short(k)));
        }
        results.insert(k.clone(), o);
        bar.inc(1);
    }
    let mut levers: Vec<Outcome> = Vec::new();
    if let Some(b) = &lever_base {
        for seed in 1..=plan.seeds {
            bar.set_message(format!("levers seed {seed}"));
            levers.push(runner.run(b, seed, true));
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let wall_total = t_start.elapsed().as_secs_f64();

    // runs.csv: one row per (sweep, value, seed).
    let mut metric_names: Vec<String> = Vec::new();
    for o in results.values() {
        for k in o.metrics.keys() {
            if !metric_names.contains(k) {
                metric_names.push(k.clone());
            }
        }
    }
    metric_names.sort();
    let mut csv = String::from("level,knob,value,seed,is_reference,discs,dem_steps,disc_steps,rve_updates,newton_iterations,packing_steps,wall_s,load1,error");
    for m in &metric_names {
        csv.push(',');
        csv.push_str(m);
    }
    csv.push('\n');
    let mut aggs: Vec<Aggregate> = Vec::new();
    for s in &plan.sweeps {
        let runs_of = |v: &Setting| -> Vec<&Outcome> {
            (1..=s.seeds)
                .map(|seed| &results[&format!("{}#{seed}", v.key())])
                .collect()
        };
        let reference = runs_of(&s.values[s.reference].1);
        for (vi, (label, v)) in s.values.iter().enumerate() {
            let runs = runs_of(v);
            for (si, o) in runs.iter().enumerate() {
                let _ = write!(
                    csv,
                    "{},{},{},{},{},{},{},{},{},{},{},{:.3},{:.2},{}",
                    s.level,
                    s.knob,
                    label.replace(',', ";"),
                    si + 1,
                    vi == s.reference,
                    o.discs,
                    o.dem_steps,
                    o.disc_steps,
                    o.rve_updates,
                    o.newton_iterations,
                    o.packing_steps,
                    o.wall_s,
                    o.load1,
                    o.error.as_deref().unwrap_or("").replace([',', '\n'], ";")
                );
                for m in &metric_names {
                    match o.metrics.get(m) {
                        Some(x) => {
                            let _ = write!(csv, ",{x:.6e}");
                        }
                        None => csv.push(','),
                    }
                }
                csv.push('\n');
            }
            let ok: Vec<&&Outcome> = runs.iter().filter(|o| o.error.is_none()).collect();
            let ok_ref: Vec<&&Outcome> = reference.iter().filter(|o| o.error.is_none()).collect();
            let mut stats = BTreeMap::new();
            for m in &metric_names {
                let vals: Vec<f64> = ok
                    .iter()
                    .filter_map(|o| o.metrics.get(m).copied())
                    .filter(|x| x.is_finite())
                    .collect();
                let refv: Vec<f64> = ok_ref
                    .iter()
                    .filter_map(|o| o.metrics.get(m).copied())
                    .filter(|x| x.is_finite())
                    .collect();
                if !vals.is_empty() && !refv.is_empty() {
                    stats.insert(m.clone(), error_stat(&vals, &refv));
                }
            }
            let (mut error, mut floor, mut resolved) = (f64::NAN, 0.0f64, false);
            for h in &s.headline {
                if let Some(st) = stats.get(*h) {
                    if error.is_nan() || st.reported() > error {
                        error = st.reported();
                    }
                    floor = floor.max(st.rel_floor);
                    resolved |= st.resolved;
                }
            }
            let avg = |f: fn(&Outcome) -> f64| mean(&ok.iter().map(|o| f(o)).collect::<Vec<_>>());
            aggs.push(Aggregate {
                level: s.level,
                knob: s.knob.clone(),
                value: label.clone(),
                is_reference: vi == s.reference,
                seeds: ok.len(),
                failed: runs.len() - ok.len(),
                cost_disc_steps: avg(|o| o.disc_steps),
                cost_dem_steps: avg(|o| o.dem_steps),
                cost_updates: avg(|o| o.rve_updates),
                cost_iterations: avg(|o| o.newton_iterations),
                wall_s: avg(|o| o.wall_s),
                load1: avg(|o| o.load1),
                stats,
                error: if vi == s.reference { floor } else { error },
                floor,
                resolved: resolved && vi != s.reference,
                on_knob_front: false,
                on_overall_front: false,
            });
        }
    }
    // Load curves of the host knobs: every run of every value, one colour per value.
    for sw in plan
        .sweeps
        .iter()
        .filter(|s| s.level == "bvp" || s.level == "paper")
    {
        // (label, points in %, colour) of every completed run.
        type Run = (String, Vec<(f64, f64)>, plot::Rgb);
        let mut runs: Vec<Run> = Vec::new();
        for (vi, (label, v)) in sw.values.iter().enumerate() {
            for seed in 1..=sw.seeds {
                let o = &results[&format!("{}#{seed}", v.key())];
                if o.error.is_none() && !o.curve.is_empty() {
                    let pct = o.curve.iter().map(|p| (100.0 * p.0, p.1)).collect();
                    runs.push((
                        format!("{label} s{seed}"),
                        pct,
                        plots::PALETTE[vi % plots::PALETTE.len()],
                    ));
                }
            }
        }
        if runs.is_empty() {
            continue;
        }
        let series: Vec<plot::Series> = runs
            .iter()
            .map(|(l, pts, c)| plot::Series {
                pts,
                colour: *c,
                label: l,
            })
            .collect();
        let mut c = plot::Canvas::new(900, 520);
        let title = format!(
            "{}: {} (load curves, {} runs)",
            sw.level,
            sw.knob,
            runs.len()
        );
        plot::chart(
            &mut c,
            0.0,
            0.0,
            900.0,
            520.0,
            &title,
            "axial strain (%)",
            "q (kPa)",
            &series,
        );
        let path = cli.out.join(format!("curves_{}_{}.png", sw.level, sw.knob));
        if let Err(e) = c.save(&path) {
            eprintln!("warning: {}: {e}", path.display());
        }
    }
    std::fs::write(cli.out.join("runs.csv"), csv).expect("runs.csv");

    // Fronts per knob and per level (over the settings of all the level's knobs).
    let levels: Vec<&'static str> = {
        let mut v: Vec<&'static str> = aggs.iter().map(|a| a.level).collect();
        v.dedup();
        v
    };
    let cost_of = |a: &Aggregate| a.cost_disc_steps;
    let knobs: Vec<(&'static str, String)> = {
        let mut v: Vec<(&'static str, String)> =
            aggs.iter().map(|a| (a.level, a.knob.clone())).collect();
        v.dedup();
        v
    };
    for (level, knob) in &knobs {
        let idx: Vec<usize> = (0..aggs.len())
            .filter(|&i| aggs[i].level == *level && aggs[i].knob == *knob)
            .collect();
        let pts: Vec<(f64, f64)> = idx
            .iter()
            .map(|&i| (cost_of(&aggs[i]), aggs[i].error))
            .collect();
        for f in pareto_front(&pts) {
            aggs[idx[f]].on_knob_front = true;
        }
    }
    for level in &levels {
        let idx: Vec<usize> = (0..aggs.len())
            .filter(|&i| aggs[i].level == *level)
            .collect();
        let pts: Vec<(f64, f64)> = idx
            .iter()
            .map(|&i| (cost_of(&aggs[i]), aggs[i].error))
            .collect();
        for f in pareto_front(&pts) {
            aggs[idx[f]].on_overall_front = true;
        }
    }

    // settings.csv
    let mut sc = String::from("level,knob,value,is_reference,seeds,failed,disc_steps,dem_steps,rve_updates,newton_iterations,wall_s,load1,error,floor,resolved,on_knob_front,on_level_front");
    for m in &metric_names {
        let _ = write!(sc, ",{m}_mean,{m}_sd,{m}_rel_rms,{m}_rel_floor");
    }
    sc.push('\n');
    for a in &aggs {
        let _ = write!(
            sc,
            "{},{},{},{},{},{},{:.4e},{:.4e},{},{},{:.3},{:.2},{:.4e},{:.4e},{},{},{}",
            a.level,
            a.knob,
            a.value.replace(',', ";"),
            a.is_reference,
            a.seeds,
            a.failed,
            a.cost_disc_steps,
            a.cost_dem_steps,
            a.cost_updates,
            a.cost_iterations,
            a.wall_s,
            a.load1,
            a.error,
            a.floor,
            a.resolved,
            a.on_knob_front,
            a.on_overall_front
        );
        for m in &metric_names {
            match a.stats.get(m) {
                Some(s) => {
                    let _ = write!(
                        sc,
                        ",{:.5e},{:.3e},{:.3e},{:.3e}",
                        s.mean, s.sd, s.rel_rms, s.rel_floor
                    );
                }
                None => sc.push_str(",,,,"),
            }
        }
        sc.push('\n');
    }
    std::fs::write(cli.out.join("settings.csv"), sc).expect("settings.csv");

    // Pictures.
    let xlabel = "cost: DEM disc-steps (DEM steps x discs, mean over seeds)";
    for level in &levels {
        let mut groups = Vec::new();
        let mut floor = 0.0f64;
        for (k, (lv, knob)) in knobs.iter().filter(|(l, _)| l == level).enumerate() {
            let sel: Vec<&Aggregate> = aggs
                .iter()
                .filter(|a| a.level == *lv && &a.knob == knob)
                .collect();
            let g = plots::Group {
                label: knob.clone(),
                colour: plots::PALETTE[k % plots::PALETTE.len()],
                pts: sel
                    .iter()
                    .map(|a| (cost_of(a), a.error, a.value.clone()))
                    .collect(),
            };
            let f = sel.iter().map(|a| a.floor).fold(0.0, f64::max);
            floor = floor.max(f);
            let path = cli.out.join(format!("pareto_{level}_{knob}.png"));
            let n = plan
                .sweeps
                .iter()
                .find(|s| &s.knob == knob)
                .map_or(0, |s| s.seeds);
            let title = format!("{level}: {knob} ({n} seeds)");
            if let Err(e) =
                plots::pareto_png(&path, &title, xlabel, std::slice::from_ref(&g), f, true)
            {
                eprintln!("picture {}: {e}", path.display());
            }
            groups.push(g);
        }
        let path = cli.out.join(format!("pareto_{level}_overall.png"));
        let title = format!("{level}: all knobs");
        if let Err(e) = plots::pareto_png(&path, &title, xlabel, &groups, floor, false) {
            eprintln!("picture {}: {e}", path.display());
        }
    }

    // summary.md
    let mut md = String::new();
    let _ = writeln!(
        md,
        "Study `--scale {}`, {} seeds per RVE-level setting, {} per host setting, {} unique runs in {:.0} s (load average {:.1} at the start, {:.1} at the end).\n",
        cli.scale,
        plan.seeds,
        bvp_seeds,
        order.len(),
        wall_total,
        load_start,
        load1()
    );
    for level in &levels {
        let _ = writeln!(md, "### {level}\n");
        let _ = writeln!(md, "| knob | value | disc-steps | DEM steps | RVE updates | Newton it. | wall s (load) | error | ref. scatter | front knob/level | headline metrics: mean ± sd |");
        let _ = writeln!(md, "|---|---|---:|---:|---:|---:|---:|---:|---:|:---:|---|");
        for a in aggs.iter().filter(|a| a.level == *level) {
            let sweep = plan
                .sweeps
                .iter()
                .find(|s| s.level == a.level && s.knob == a.knob)
                .unwrap();
            let heads: Vec<String> = sweep
                .headline
                .iter()
                .filter_map(|h| a.stats.get(*h).map(|s| format!("{h} {}", pm(s.mean, s.sd))))
                .collect();
            let err = if a.is_reference {
                "reference".to_string()
            } else if a.resolved {
                format!("{:.2} %", 100.0 * a.error)
            } else {
                format!("≤ {:.2} % (scatter)", 100.0 * a.error)
            };
            let _ = writeln!(
                md,
                "| {} | {}{} | {:.3e} | {:.0} | {:.0} | {:.0} | {:.1} ({:.1}) | {} | {:.2} % | {}/{} | {} |",
                a.knob,
                a.value,
                if a.failed > 0 {
                    format!(" ({} failed)", a.failed)
                } else {
                    String::new()
                },
                a.cost_disc_steps,
                a.cost_dem_steps,
                a.cost_updates,
                a.cost_iterations,
                a.wall_s,
                a.load1,
                err,
                100.0 * a.floor,
                if a.on_knob_front { "●" } else { "·" },
                if a.on_overall_front { "●" } else { "·" },
                heads.join("; ")
            );
        }
        let sel: Vec<&Aggregate> = aggs.iter().filter(|a| a.level == *level).collect();
        let pts: Vec<(f64, f64)> = sel.iter().map(|a| (cost_of(a), a.error)).collect();
        for target in [0.01, 0.02, 0.05, 0.1] {
            match pareto::cheapest_within(&pts, target) {
                Some(i) => {
                    let _ = writeln!(
                        md,
                        "- cheapest setting within {:.0} %: {} = {} ({:.3e} disc-steps, error {:.2} %)",
                        100.0 * target,
                        sel[i].knob,
                        sel[i].value,
                        sel[i].cost_disc_steps,
                        100.0 * sel[i].error
                    );
                }
                None => {
                    let _ = writeln!(md, "- no setting within {:.0} %", 100.0 * target);
                }
            }
        }
        md.push('\n');
    }
    for level in &levels {
        let names: Vec<&String> = metric_names
            .iter()
            .filter(|m| {
                aggs.iter()
                    .any(|a| a.level == *level && a.stats.contains_key(*m))
            })
            .collect();
        let _ = writeln!(
            md,
            "### {level}: error per metric\n\nEach cell: relative rms error of one run against the reference mean (`*`: above the reference's scatter), then bias ± its standard error.\n"
        );
        let _ = write!(md, "| knob | value |");
        for m in &names {
            let _ = write!(md, " {m} |");
        }
        let _ = write!(md, "\n|---|---|");
        for _ in &names {
            md.push_str("---:|");
        }
        md.push('\n');
        for a in aggs.iter().filter(|a| a.level == *level) {
            let _ = write!(md, "| {} | {} |", a.knob, a.value);
            for m in &names {
                match a.stats.get(*m) {
                    Some(s) if a.is_reference => {
                        let _ = write!(md, " ref. {} |", pm(s.mean, s.sd));
                    }
                    Some(s) => {
                        let _ = write!(
                            md,
                            " {:.1} %{} ({} ± {}) |",
                            100.0 * s.rel_rms,
                            if s.resolved { "*" } else { "" },
                            sig(s.bias),
                            sig(s.bias_se)
                        );
                    }
                    None => md.push_str(" |"),
                }
            }
            md.push('\n');
        }
        md.push('\n');
    }
    if !levers.is_empty() {
        let _ = writeln!(md, "### cost levers (sequence level, base setting)\n");
        let _ = writeln!(md, "| seed | corrections | median max\\|Δ(Δε)\\| between iterations | share below 1e-6 | share below 1e-5 | median iteration-to-iteration stress change / p | warm start: median (max) stress deviation / p | warm/cold DEM steps (median) |");
        let _ = writeln!(md, "|---:|---:|---:|---:|---:|---:|---:|---:|");
        for (k, o) in levers.iter().enumerate() {
            let g = |n: &str| o.extra.get(n).copied().unwrap_or(f64::NAN);
            let _ = writeln!(
                md,
                "| {} | {:.0} | {:.2e} | {:.2} | {:.2} | {:.2e} | {:.2e} ({:.2e}) | {:.2} |",
                k + 1,
                g("lever_corrections"),
                g("lever_change_median"),
                g("lever_skippable_below_1e-6"),
                g("lever_skippable_below_1e-5"),
                g("lever_iter_change_median"),
                g("lever_warm_dev_median"),
                g("lever_warm_dev_max"),
                g("lever_warm_steps_ratio_median"),
            );
        }
        md.push('\n');
    }
    std::fs::write(cli.out.join("summary.md"), &md).expect("summary.md");
    if !cli.quiet {
        print!("{md}");
        eprintln!("outputs in {}", cli.out.display());
    }
}

/// `mean ± sd` with 3 significant digits.
fn pm(m: f64, s: f64) -> String {
    format!("{} ± {}", sig(m), sig(s))
}

fn sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let d = (3 - 1 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.d$}")
}

fn short(k: &str) -> String {
    k.chars().take(70).collect()
}
