//! How smooth is an RVE's response to its strain increment? The noise floor a FEM host's
//! Newton iteration meets.
//!
//! A dense RVE is loaded in drained biaxial compression (axial strain steps of 1e-3, the
//! lateral strain adjusted each step so that σxx stays at −300 kPa) up to the axial strain
//! asked for and committed there. From that state the same increment is repeated with its
//! εxx perturbed by `k·h`, k = 0..4: a smooth response has second differences of order `h²`;
//! what is left above that is the noise of the discrete response (contacts opening, sliding
//! starting, relaxation ending at a different step). Prints, per `h`, the slope ∂σyy/∂εxx and
//! the largest |second difference| (Pa).
//!
//! `cargo run --release --example rve_noise -- [--particles N] [--at AXIAL,AXIAL,..] [--seed S]`

use grainmat::material::model_from_text;
use grainmat::material::probe::drained_step;

/// Noise of the RVE response to small strain changes along the drained path.
#[derive(clap::Parser)]
struct Options {
    /// Discs per RVE.
    #[arg(long, default_value_t = 400)]
    particles: usize,
    /// Packing seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Axial strains at which the noise is measured, comma-separated.
    #[arg(long, default_value = "0.01,0.02,0.03", value_delimiter = ',')]
    at: Vec<f64>,
}

fn main() {
    let Options {
        particles: n,
        seed,
        at: targets,
    } = clap::Parser::parse();
    let scene = format!(
        "[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = {n}\n[law.rve.packing]\nseed = {seed}\nstate = \"dense\"\n"
    );
    let model = model_from_text(&scene).expect("scene");
    println!("# {n}-disc dense RVE, seed {seed}; stress in Pa, tension positive");
    println!("axial_strain,h,slope_dsyy_dexx,max_abs_second_difference,noise_over_slope_h,q");
    for &target in &targets {
        let mut p = model.init_point(0).expect("point");
        let mut de = [0.3e-3, -1e-3, 0.0];
        let mut ea = 0.0;
        while ea < target - 1e-12 {
            drained_step(p.as_mut(), &mut de, -300e3, 4).expect("drained step");
            p.commit();
            ea += 1e-3;
        }
        let s = p.stress();
        let q = 0.5 * (s[0] - s[1]);
        for h in [1e-8, 1e-7, 1e-6, 1e-5, 3e-5] {
            let row: Vec<f64> = (0..5)
                .map(|k| {
                    let d = [de[0] + h * k as f64, de[1], de[2]];
                    p.update(&d).expect("update").stress[1]
                })
                .collect();
            let d2 = (1..4)
                .map(|k| (row[k + 1] - 2.0 * row[k] + row[k - 1]).abs())
                .fold(0.0f64, f64::max);
            let slope = (row[4] - row[0]) / (4.0 * h);
            println!(
                "{ea:.3},{h:e},{slope:.4e},{d2:.2},{:.3e},{q:.1}",
                d2 / (slope * h).abs()
            );
        }
        p.revert();
    }
}
