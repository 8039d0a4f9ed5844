//! The paper's Fig. 1: drained biaxial compression of dense, medium and loose RVEs from
//! p0 = 300 kPa, computed with the engine directly (no FEM).
//!
//! `cargo run --release --example fig1 -- [--particles 2000] [--strain 0.15] [--out out/fig1] [--seed 1]`
//!
//! Writes `<state>.csv` per sample, `summary.json` and `fig1.png` (q/p and εv against axial
//! strain). Signs: εv compression positive, so dilation is negative.

use biaxial::plot;

use grainmat::rve::element_test::{run_element_test, ElementTest, Record};
use grainmat::rve::{generate, PackingState, RveScene};
use std::path::PathBuf;

/// Drained biaxial compression of dense, medium and loose RVEs (the paper's Fig. 1).
#[derive(clap::Parser)]
struct Options {
    /// Discs per RVE.
    #[arg(long, default_value_t = 2000)]
    particles: usize,
    /// Axial strain to reach.
    #[arg(long, default_value_t = 0.15)]
    strain: f64,
    /// Output folder.
    #[arg(long, default_value = "out/fig1")]
    out: PathBuf,
    /// Packing seed (the same for the three states).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() {
    let Options {
        particles,
        strain,
        out,
        seed,
    } = clap::Parser::parse();
    std::fs::create_dir_all(&out).unwrap();
    let states = [
        ("dense", PackingState::Dense, plot::RED),
        ("medium", PackingState::Medium, [40, 150, 60]),
        ("loose", PackingState::Loose, plot::BLUE),
    ];
    // The three samples are independent: run them on the rayon pool.
    let results: Vec<(String, Vec<Record>, serde_json::Value)> = {
        use rayon::prelude::*;
        states
            .par_iter()
            .map(|(name, state, _)| {
                let mut scene = RveScene::default();
                scene.particles.count = particles;
                scene.packing.state = *state;
                scene.packing.seed = seed;
                let (mut a, rep) = generate(&scene, &mut |_, _| {}).expect("packing");
                let test = ElementTest::Biaxial {
                    axial_strain: strain,
                    confining: 300e3,
                    shear: Default::default(),
                };
                let (rows, s) = run_element_test(&mut a, &test, 1e-5, 200, &mut |_, _| {}).expect("biaxial");
                eprintln!("{name}: e0 = {:.3}, peak q/p = {:.3} at {:.2} %, residual q/p = {:.3}, final εv = {:.2} %",
                    rep.e0, s.peak_q_over_p, 100.0 * s.axial_strain_at_peak, s.final_q_over_p, 100.0 * s.final_volumetric_strain);
                (name.to_string(), rows, serde_json::to_value(&s).unwrap())
            })
            .collect()
    };
    let mut summary = serde_json::Map::new();
    for (name, rows, s) in &results {
        let mut csv = String::from(Record::CSV_HEADER);
        csv.push('\n');
        for r in rows {
            csv.push_str(&r.csv_row());
            csv.push('\n');
        }
        std::fs::write(out.join(format!("{name}.csv")), csv).unwrap();
        summary.insert(name.clone(), s.clone());
    }
    summary.insert("particles".into(), particles.into());
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary).unwrap(),
    )
    .unwrap();

    let curves = |f: fn(&Record) -> f64| -> Vec<Vec<(f64, f64)>> {
        results
            .iter()
            .map(|(_, rows, _)| rows.iter().map(|r| (-100.0 * r.strain[1], f(r))).collect())
            .collect()
    };
    let qp = curves(|r| if r.p > 0.0 { r.q / r.p } else { 0.0 });
    let ev = curves(|r| 100.0 * r.eps_v);
    fn series<'a>(
        pts: &'a [Vec<(f64, f64)>],
        names: &'a [(&'a str, plot::Rgb)],
    ) -> Vec<plot::Series<'a>> {
        pts.iter()
            .zip(names.iter())
            .map(|(p, (name, colour))| plot::Series {
                pts: p,
                colour: *colour,
                label: name,
            })
            .collect()
    }
    let names: Vec<(&str, plot::Rgb)> = states.iter().map(|(n, _, c)| (*n, *c)).collect();
    let mut c = plot::Canvas::new(1400, 560);
    let title = format!("q/p, {particles} discs, p0 300 kPa");
    plot::chart(
        &mut c,
        0.0,
        0.0,
        700.0,
        560.0,
        &title,
        "axial strain (%)",
        "q/p",
        &series(&qp, &names),
    );
    plot::chart(
        &mut c,
        700.0,
        0.0,
        700.0,
        560.0,
        "eps_v, compression +",
        "axial strain (%)",
        "eps_v (%)",
        &series(&ev, &names),
    );
    c.save(&out.join("fig1.png")).unwrap();
    println!("wrote {}", out.display());
}
