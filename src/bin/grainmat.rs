//! `grainmat`: make packings, run RVE element tests, measure DEM throughput.
//!
//! Every subcommand takes `--out DIR`, `--json` (the summary as one JSON object on the last
//! line of standard output) and `--quiet` (no progress bar).

use clap::{Args, Parser, Subcommand, ValueEnum};
use grainmat::dem::{Assembly, ContactParams, IntegrationParams, Particles, PeriodicCell};
use grainmat::error::{parse_scene, GmError, GmResult};
use grainmat::rve::driver::strain_update;
use grainmat::rve::element_test::{run_element_test, CellShear, ElementTest, Record};
use grainmat::rve::{generate, homogenize, PackingState, RveScene};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "grainmat",
    version,
    about = "2D periodic DEM RVEs for hierarchical FEMxDEM (Guo & Zhao 2013)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Clone)]
struct Common {
    /// Output folder (created if missing).
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Print the summary as one JSON object on the last line of standard output.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Clone)]
struct PackingArgs {
    /// RVE scene file (TOML or JSON, `grainmat::rve::RveScene`); options below override it.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Number of discs.
    #[arg(long)]
    particles: Option<usize>,
    /// Seed of radii and positions.
    #[arg(long)]
    seed: Option<u64>,
    /// Target state (preset): dense, medium or loose.
    #[arg(long, value_enum, alias = "preset")]
    state: Option<StateArg>,
    /// Isotropic confining pressure (Pa, compression positive).
    #[arg(long)]
    p0: Option<f64>,
}

#[derive(Clone, Copy, ValueEnum)]
enum StateArg {
    Dense,
    Medium,
    Loose,
}

#[derive(Subcommand)]
enum Command {
    /// Make (or import) a packing and save it as packing.json + packing.csv.
    Pack {
        #[command(flatten)]
        packing: PackingArgs,
        /// Import discs from a CSV with columns x,y,r (m) instead of generating them. The cell
        /// size comes from --cell-x/--cell-y or a first line `# cell_x=<m> cell_y=<m>`.
        #[arg(long)]
        import: Option<PathBuf>,
        #[arg(long)]
        cell_x: Option<f64>,
        #[arg(long)]
        cell_y: Option<f64>,
        #[command(flatten)]
        common: Common,
    },
    /// Run an element test on a packing (or a freshly made one) and write rve.csv + summary.json.
    Rve {
        /// packing.json written by `grainmat pack`; without it a packing is made from the options.
        #[arg(long)]
        packing: Option<PathBuf>,
        #[command(flatten)]
        make: PackingArgs,
        /// Element test.
        #[arg(long, value_enum, default_value = "biaxial")]
        test: TestArg,
        /// Axial strain (biaxial, compression positive) or shear strain (simple shear).
        #[arg(long, default_value_t = 0.1)]
        strain: f64,
        /// Confining / normal stress (Pa, compression positive); default: the packing's p0.
        #[arg(long)]
        confining: Option<f64>,
        /// Final mean stress for the isotropic test (Pa, compression positive).
        #[arg(long, default_value_t = 600e3)]
        p_final: f64,
        /// Total strain of the `path` test: "exx,eyy,gxy" (extension positive, engineering shear).
        #[arg(long, default_value = "0.0,-0.02,0.0")]
        path: String,
        /// The cell's shear condition of the biaxial and isotropic tests: `fixed` holds the shear
        /// strain at zero (the standard periodic biaxial test), `free` holds the shear stress at
        /// zero and lets the cell shear.
        #[arg(long, value_enum, default_value = "fixed")]
        shear: ShearArg,
        /// Largest strain per DEM step.
        #[arg(long, default_value_t = 1e-5)]
        rate: f64,
        /// Record a row every this many DEM steps.
        #[arg(long, default_value_t = 100)]
        record_every: u64,
        #[command(flatten)]
        common: Common,
    },
    /// DEM throughput: steps of constant-rate biaxial compression on a packing.
    Bench {
        /// Discs of the packing to make (ignored with --packing).
        #[arg(long, default_value_t = 2000)]
        particles: usize,
        /// packing.json to run instead.
        #[arg(long)]
        packing: Option<PathBuf>,
        /// Threads inside one RVE step (results do not depend on it).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Timed DEM steps.
        #[arg(long, default_value_t = 20000)]
        steps: u64,
        /// Axial strain per DEM step; default: `--total-strain` spread over warm-up + timed steps.
        #[arg(long)]
        strain_per_step: Option<f64>,
        /// Total axial strain of warm-up + timed steps (lateral strain fixed).
        #[arg(long, default_value_t = 0.005)]
        total_strain: f64,
        /// Also time this many RVE updates (strain increment 1e-3 → relaxed stress + Eq. 9 tangent).
        #[arg(long, default_value_t = 0)]
        rve_updates: u64,
        #[command(flatten)]
        common: Common,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum ShearArg {
    Fixed,
    Free,
}

#[derive(Clone, Copy, ValueEnum)]
enum TestArg {
    Biaxial,
    Isotropic,
    SimpleShear,
    Path,
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Pack {
            packing,
            import,
            cell_x,
            cell_y,
            common,
        } => cmd_pack(&packing, import.as_deref(), cell_x, cell_y, &common),
        Command::Rve {
            packing,
            make,
            test,
            strain,
            confining,
            p_final,
            path,
            shear,
            rate,
            record_every,
            common,
        } => cmd_rve(
            packing.as_deref(),
            &make,
            test,
            strain,
            confining,
            p_final,
            &path,
            shear,
            rate,
            record_every,
            &common,
        ),
        Command::Bench {
            particles,
            packing,
            threads,
            steps,
            strain_per_step,
            total_strain,
            rve_updates,
            common,
        } => cmd_bench(
            particles,
            packing.as_deref(),
            threads,
            steps,
            strain_per_step.unwrap_or(total_strain / (steps as f64 + (steps / 10).max(1) as f64)),
            rve_updates,
            &common,
        ),
    };
    if let Err(e) = result {
        eprintln!("grainmat: error: {}", e.message);
        std::process::exit(match e.kind {
            grainmat::ErrorKind::InvalidScene | grainmat::ErrorKind::InvalidInput => 2,
            _ => 1,
        });
    }
}

fn scene_from(args: &PackingArgs) -> GmResult<RveScene> {
    let mut scene: RveScene = match &args.scene {
        Some(p) => parse_scene(&std::fs::read_to_string(p).map_err(|e| {
            GmError::new(grainmat::ErrorKind::Io, format!("{}: {e}", p.display()))
        })?)?,
        None => RveScene::default(),
    };
    if let Some(n) = args.particles {
        scene.particles.count = n;
    }
    if let Some(s) = args.seed {
        scene.packing.seed = s;
    }
    if let Some(s) = args.state {
        scene.packing.state = match s {
            StateArg::Dense => PackingState::Dense,
            StateArg::Medium => PackingState::Medium,
            StateArg::Loose => PackingState::Loose,
        };
    }
    if let Some(p) = args.p0 {
        scene.packing.p0 = p;
    }
    Ok(scene)
}

fn bar(quiet: bool, len: u64, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} {prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
        )
        .unwrap()
        .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

fn make_packing(
    scene: &RveScene,
    quiet: bool,
) -> GmResult<(Assembly, grainmat::rve::PackingReport)> {
    let pb = if quiet {
        ProgressBar::hidden()
    } else {
        let pb = ProgressBar::new_spinner();
        pb.set_style(
            ProgressStyle::with_template("{spinner} packing {pos} DEM steps, {msg} ({elapsed})")
                .unwrap(),
        );
        pb
    };
    let out = generate(scene, &mut |steps, p| {
        pb.set_position(steps);
        pb.set_message(format!("p = {:.1} kPa", p / 1e3));
    });
    pb.finish_and_clear();
    let (a, rep) = out?;
    for w in &rep.warnings {
        eprintln!("grainmat: warning: {w}");
    }
    Ok((a, rep))
}

fn write(path: &Path, text: &str) -> GmResult<()> {
    std::fs::write(path, text)
        .map_err(|e| GmError::new(grainmat::ErrorKind::Io, format!("{}: {e}", path.display())))
}

fn finish(common: &Common, summary: &serde_json::Value) -> GmResult<()> {
    std::fs::create_dir_all(&common.out)?;
    write(
        &common.out.join("summary.json"),
        &serde_json::to_string_pretty(summary).unwrap(),
    )?;
    if common.json {
        println!("{}", serde_json::to_string(summary).unwrap());
    } else {
        println!("{}", serde_json::to_string_pretty(summary).unwrap());
        println!("wrote {}", common.out.display());
    }
    Ok(())
}

/// Save a packing as JSON (the full RVE, exact floats) and CSV (`x,y,r`).
fn save_packing(a: &Assembly, dir: &Path) -> GmResult<()> {
    std::fs::create_dir_all(dir)?;
    write(
        &dir.join("packing.json"),
        &serde_json::to_string(a).unwrap(),
    )?;
    // The cell vectors are h1 = (cell_x, cell_yx) and h2 = (cell_xy, cell_y); the off-diagonal
    // terms are the small skew left by the shear-stress servo of the consolidation.
    let mut csv = format!(
        "# cell_x={:.17e} cell_y={:.17e} cell_xy={:.17e} cell_yx={:.17e} thickness={:.17e} density={:.17e}\nx,y,r\n",
        a.cell.h[(0, 0)],
        a.cell.h[(1, 1)],
        a.cell.h[(0, 1)],
        a.cell.h[(1, 0)],
        a.thickness,
        a.density
    );
    let p = &a.particles;
    for k in 0..p.len() {
        csv.push_str(&format!(
            "{:.17e},{:.17e},{:.17e}\n",
            p.x[k], p.y[k], p.r[k]
        ));
    }
    write(&dir.join("packing.csv"), &csv)
}

/// One disc of an imported packing CSV (columns x, y, r; m).
#[derive(serde::Deserialize)]
struct Disc {
    x: f64,
    y: f64,
    r: f64,
}

fn import_csv(
    path: &Path,
    cell_x: Option<f64>,
    cell_y: Option<f64>,
    scene: &RveScene,
) -> GmResult<Assembly> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| GmError::new(grainmat::ErrorKind::Io, format!("{}: {e}", path.display())))?;
    let (mut lx, mut ly) = (cell_x, cell_y);
    let (mut hxy, mut hyx) = (0.0, 0.0);
    let (mut thickness, mut density) = (None, None);
    let mut xy = Vec::new();
    let mut r = Vec::new();
    // `# key=value ...` lines carry the cell and material; csv skips them as comments.
    for (no, line) in text.lines().enumerate() {
        let Some(h) = line.trim().strip_prefix('#') else {
            continue;
        };
        for kv in h.split_whitespace() {
            if let Some((k, v)) = kv.split_once('=') {
                let v: f64 = v.parse().map_err(|_| {
                    GmError::input(format!(
                        "{}:{}: bad number in header: {kv}",
                        path.display(),
                        no + 1
                    ))
                })?;
                match k {
                    "cell_x" if lx.is_none() => lx = Some(v),
                    "cell_y" if ly.is_none() => ly = Some(v),
                    "cell_xy" => hxy = v,
                    "cell_yx" => hyx = v,
                    "thickness" => thickness = Some(v),
                    "density" => density = Some(v),
                    _ => {}
                }
            }
        }
    }
    // The column line `x,y,r` is optional.
    let has_header = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .is_some_and(|l| l.starts_with('x'));
    let mut rows = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .has_headers(has_header)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    for rec in rows.records() {
        let rec = rec.map_err(|e| GmError::input(format!("{}: {e}", path.display())))?;
        let no = rec.position().map_or(0, |p| p.line());
        if rec.len() == 1 && rec[0].is_empty() {
            continue; // a line of blanks
        }
        if rec.len() != 3 {
            return Err(GmError::input(format!(
                "{}:{no}: expected 3 columns x,y,r, got {}",
                path.display(),
                rec.len()
            )));
        }
        let d: Disc = rec.deserialize(None).map_err(|_| {
            GmError::input(format!(
                "{}:{no}: not a number: {}",
                path.display(),
                rec.iter().collect::<Vec<_>>().join(",")
            ))
        })?;
        if !([d.x, d.y, d.r].iter().all(|x| x.is_finite()) && d.r > 0.0) {
            return Err(GmError::input(format!(
                "{}:{no}: non-finite value or radius <= 0",
                path.display()
            )));
        }
        xy.push([d.x, d.y]);
        r.push(d.r);
    }
    let (lx, ly) = match (lx, ly) {
        (Some(x), Some(y)) if x > 0.0 && y > 0.0 => (x, y),
        _ => return Err(GmError::input("the cell size is missing: give --cell-x and --cell-y or a header line `# cell_x=.. cell_y=..`")),
    };
    let t = thickness.unwrap_or_else(|| scene.particles.thickness());
    let rho = density.unwrap_or(scene.particles.density);
    let mut cell = PeriodicCell::rectangle(lx, ly);
    cell.h[(0, 1)] = hxy;
    cell.h[(1, 0)] = hyx;
    cell.h_ref = cell.h;
    Assembly::new(
        Particles::new(&xy, &r, rho, t),
        cell,
        scene.contact.clone(),
        scene.integration.clone(),
        t,
        rho,
    )
}

fn cmd_pack(
    args: &PackingArgs,
    import: Option<&Path>,
    cell_x: Option<f64>,
    cell_y: Option<f64>,
    common: &Common,
) -> GmResult<()> {
    let t0 = Instant::now();
    let scene = scene_from(args)?;
    let (a, e0, steps) = match import {
        Some(path) => {
            let a = import_csv(path, cell_x, cell_y, &scene)?;
            let e0 = homogenize(&a).void_ratio;
            (a, e0, 0)
        }
        None => {
            let (a, rep) = make_packing(&scene, common.quiet)?;
            (a, rep.e0, rep.dem_steps)
        }
    };
    save_packing(&a, &common.out)?;
    let h = homogenize(&a);
    let summary = json!({
        "e0": e0,
        "particles": a.particles.len(),
        "contacts": h.contacts,
        "coordination": h.coordination,
        "coordination_nonrattler": h.coordination_nonrattler,
        "p": h.p,
        "q": h.q,
        "stress": h.stress,
        "Fa": h.fa,
        "unbalanced": h.unbalanced,
        "mean_overlap_ratio": h.mean_overlap_ratio,
        "cell": [a.cell.h[(0, 0)], a.cell.h[(1, 1)]],
        "thickness": a.thickness,
        "dt": a.dt,
        "dem_steps": steps,
        "imported": import.map(|p| p.display().to_string()),
        "wall_s": t0.elapsed().as_secs_f64(),
    });
    finish(common, &summary)
}

fn load_or_make(
    packing: Option<&Path>,
    make: &PackingArgs,
    quiet: bool,
) -> GmResult<(Assembly, f64)> {
    match packing {
        Some(p) => {
            let a = grainmat::material::dem_rve::load_packing_file(&p.display().to_string())?;
            let p0 = homogenize(&a).p;
            Ok((a, p0))
        }
        None => {
            let scene = scene_from(make)?;
            let (a, _) = make_packing(&scene, quiet)?;
            Ok((a, scene.packing.p0))
        }
    }
}

fn cmd_rve(
    packing: Option<&Path>,
    make: &PackingArgs,
    test: TestArg,
    strain: f64,
    confining: Option<f64>,
    p_final: f64,
    path: &str,
    shear: ShearArg,
    rate: f64,
    record_every: u64,
    common: &Common,
) -> GmResult<()> {
    let t0 = Instant::now();
    let (mut a, p0) = load_or_make(packing, make, common.quiet)?;
    let confining = confining.unwrap_or(p0);
    let shear = match shear {
        ShearArg::Fixed => CellShear::Fixed,
        ShearArg::Free => CellShear::Free,
    };
    let test = match test {
        TestArg::Biaxial => ElementTest::Biaxial {
            axial_strain: strain,
            confining,
            shear,
        },
        TestArg::Isotropic => ElementTest::Isotropic { p_final, shear },
        TestArg::SimpleShear => ElementTest::SimpleShear {
            shear_strain: strain,
            normal_stress: confining,
        },
        TestArg::Path => {
            let v: Vec<f64> = path
                .split(',')
                .map(|s| s.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| {
                    GmError::input(format!(
                        "--path must be three numbers exx,eyy,gxy, got {path}"
                    ))
                })?;
            if v.len() != 3 {
                return Err(GmError::input(format!(
                    "--path must be three numbers exx,eyy,gxy, got {path}"
                )));
            }
            ElementTest::StrainPath {
                strain: [v[0], v[1], v[2]],
            }
        }
    };
    let pb = bar(common.quiet, 1, "rve");
    let (rows, s) = run_element_test(&mut a, &test, rate, record_every, &mut |done, total| {
        pb.set_length(total);
        pb.set_position(done);
    })?;
    pb.finish_and_clear();
    std::fs::create_dir_all(&common.out)?;
    let mut csv = String::from(Record::CSV_HEADER);
    csv.push('\n');
    for r in &rows {
        csv.push_str(&r.csv_row());
        csv.push('\n');
    }
    write(&common.out.join("rve.csv"), &csv)?;
    let mut summary = serde_json::to_value(&s).unwrap();
    summary["test"] = serde_json::to_value(&test).unwrap();
    summary["particles"] = json!(a.particles.len());
    summary["wall_s"] = json!(t0.elapsed().as_secs_f64());
    finish(common, &summary)
}

/// Segments of the timed part of `grainmat bench` (see `best_segment_steps_per_s`).
const BENCH_SEGMENTS: u64 = 10;

fn cmd_bench(
    particles: usize,
    packing: Option<&Path>,
    threads: usize,
    steps: u64,
    strain_per_step: f64,
    rve_updates: u64,
    common: &Common,
) -> GmResult<()> {
    let make = PackingArgs {
        scene: None,
        particles: Some(particles),
        seed: None,
        state: None,
        p0: None,
    };
    let (base, _) = load_or_make(packing, &make, common.quiet)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| GmError::input(format!("thread pool: {e}")))?;
    pool.install(|| {
        let mut a = base.clone();
        a.threads = threads;
        // Warm-up, then constant-rate biaxial compression (yy shortens, xx fixed).
        let warm = (steps / 10).max(1);
        let mut h = a.cell.h;
        let rate = grainmat::math::Mat2::new(1.0, 0.0, 0.0, 1.0 - strain_per_step);
        for _ in 0..warm {
            h = rate * h;
            a.step(&h)?;
        }
        let contacts_before = a.contact_count();
        let rebuilds_before = a.rebuilds;
        let pb = bar(common.quiet, steps, "bench");
        // The timed steps in BENCH_SEGMENTS equal segments, each timed on its own: on a shared
        // machine the best segment is the rate least disturbed by other jobs.
        let t = Instant::now();
        let mut segment_rates = Vec::with_capacity(BENCH_SEGMENTS as usize);
        let (mut k, mut seg_start, mut seg_t) = (0, 0, Instant::now());
        for seg in 1..=BENCH_SEGMENTS {
            let end = steps * seg / BENCH_SEGMENTS;
            while k < end {
                h = rate * h;
                a.step(&h)?;
                if k % 1000 == 0 {
                    pb.set_position(k);
                }
                k += 1;
            }
            let dt = seg_t.elapsed().as_secs_f64();
            if end > seg_start && dt > 0.0 {
                segment_rates.push((end - seg_start) as f64 / dt);
            }
            (seg_start, seg_t) = (end, Instant::now());
        }
        let wall = t.elapsed().as_secs_f64();
        pb.finish_and_clear();
        segment_rates.sort_by(f64::total_cmp);
        let best_segment = segment_rates.last().copied();
        let median_segment = segment_rates.get(segment_rates.len() / 2).copied();
        let n = a.particles.len();
        let mut summary = json!({
            "particles": n,
            "threads": threads,
            "steps": steps,
            "wall_s": wall,
            "steps_per_s": steps as f64 / wall,
            "particle_steps_per_s": (steps as f64 * n as f64) / wall,
            "segments": segment_rates.len(),
            "best_segment_steps_per_s": best_segment,
            "median_segment_steps_per_s": median_segment,
            "contacts": a.contact_count(),
            "contacts_at_start": contacts_before,
            "verlet_pairs": a.pair_count(),
            "rebuilds": a.rebuilds,
            "rebuilds_run": a.rebuilds - rebuilds_before,
            "dt": a.dt,
            "strain_per_step": strain_per_step,
            "p_end": homogenize(&a).p,
            "rve_bytes": base.heap_bytes(),
            "rve_bytes_committed_plus_trial": 2 * base.heap_bytes(),
        });
        if rve_updates > 0 {
            let spec = grainmat::rve::UpdateSpec::default();
            let mut dem_steps = 0;
            let t = Instant::now();
            for _ in 0..rve_updates {
                let mut trial = base.clone();
                let out = strain_update(&mut trial, &[0.0, -1e-3, 0.0], 0.0, &spec)?;
                let _ = grainmat::rve::elastic_tangent(&trial);
                let _ = homogenize(&trial);
                dem_steps += out.deform_steps + out.relax_steps;
            }
            let wall = t.elapsed().as_secs_f64();
            summary["rve_updates"] = json!(rve_updates);
            summary["rve_updates_per_s"] = json!(rve_updates as f64 / wall);
            summary["rve_update_dem_steps_mean"] = json!(dem_steps as f64 / rve_updates as f64);
        }
        let _ = (ContactParams::default(), IntegrationParams::default());
        finish(common, &summary)
    })
}
