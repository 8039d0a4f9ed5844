//! Probes behind the numbers of docs/stability.md (issue 19).
//!
//! ```text
//! cargo run --release --example extremes_probe -- pack COUNT EC P0 [MAX_STEPS] [key=value ...]
//! cargo run --release --example extremes_probe -- pack-unchecked COUNT EC P0 [MAX_STEPS] [key=value ...]
//! cargo run --release --example extremes_probe -- old-compaction COUNT EC P0 [key=value ...]
//! cargo run --release --example extremes_probe -- update-rate EC
//! ```
//!
//! `pack`: generate a packing (`grainmat::rve::generate`) of COUNT discs at contact modulus EC
//! (Pa) and confinement P0 (Pa) and print its DEM steps, void ratio and time; keys: `damping`,
//! `phi` (friction angle, rad), `nu` (`nu_c`), `dtf` (`dt_factor`), `rmin` (m), `cf`
//! (compaction friction), `isf` (initial solid fraction). A scene the DEM cannot run is printed
//! as its refusal. `pack-unchecked`: the same stages without the scene's validation (how a
//! refused scene would run; only for Ec·r̄/(p0·t) <= 1e4). `old-compaction`: the compaction stage as it was before the soft stage for
//! stiff contacts (one servo stage at the scene's own Ec), 10⁵ steps at a time, printing the
//! stress, unbalanced ratio and energies after each. `update-rate`: five committed 2e-4 axial
//! compressions of a 200-disc RVE at EC with 1e-5 and 1e-6 strain per DEM step.

use grainmat::dem::{Assembly, ContactParams};
use grainmat::material::model_from_text;
use grainmat::rve::packing::{consolidate, random_gas};
use grainmat::rve::{generate, PackingState, RveScene};
use std::time::Instant;

fn scene(args: &[String]) -> (RveScene, usize) {
    let mut s = RveScene::default();
    s.particles.count = args[0].parse().expect("COUNT");
    s.contact.ec = args[1].parse().expect("EC");
    s.packing.p0 = args[2].parse().expect("P0");
    let mut rest = 3;
    if let Some(n) = args.get(3).and_then(|a| a.parse::<f64>().ok()) {
        s.packing.max_steps = n as u64;
        rest = 4;
    }
    for kv in &args[rest..] {
        let (k, v) = kv.split_once('=').expect("key=value");
        if k == "state" {
            s.packing.state = match v {
                "loose" => PackingState::Loose,
                "medium" => PackingState::Medium,
                _ => PackingState::Dense,
            };
            continue;
        }
        let v: f64 = v.parse().expect("a number");
        match k {
            "damping" => s.contact.damping = v,
            "phi" => s.contact.friction_angle = v,
            "nu" => s.contact.nu_c = v,
            "dtf" => s.integration.dt_factor = v,
            "rmin" => s.particles.r_min = v,
            "cf" => s.packing.compaction_friction = Some(v),
            "isf" => s.packing.initial_solid_fraction = v,
            _ => panic!("unknown key {k}"),
        }
    }
    (s, rest)
}

/// The random gas with the compaction's contact law, as `generate` starts.
fn compaction_assembly(s: &RveScene) -> Assembly {
    let (particles, cell) = random_gas(s).unwrap();
    let mut c = ContactParams {
        friction_angle: s.packing.compaction_friction().atan(),
        ..s.contact.clone()
    };
    c.damping = c.damping.max(0.5);
    Assembly::new(
        particles,
        cell,
        c,
        s.integration.clone(),
        s.particles.thickness(),
        s.particles.density,
    )
    .unwrap()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("pack") => {
            let (s, _) = scene(&args[1..]);
            let t = Instant::now();
            match generate(&s, &mut |_, _| {}) {
                Ok((a, rep)) => println!(
                    "ok: {} discs, Ec {:e}, p0 {:e}: {} DEM steps, e0 {:.4}, {} contacts, p {:.5e}, dt {:.4e} s, {:.1} s",
                    s.particles.count,
                    s.contact.ec,
                    s.packing.p0,
                    rep.dem_steps,
                    rep.e0,
                    a.contact_count(),
                    rep.state.p,
                    a.dt,
                    t.elapsed().as_secs_f64()
                ),
                Err(e) => println!("refused/failed after {:.1} s: {}", t.elapsed().as_secs_f64(), e.message),
            }
        }
        Some("pack-unchecked") => {
            // generate's stages (the path of scenes with κ <= 1e4) without the scene's
            // validation: how a scene the validation refuses would run.
            let (s, _) = scene(&args[1..]);
            let t = Instant::now();
            let mut a = compaction_assembly(&s);
            let p0 = s.packing.p0;
            let rate = s.packing.max_strain_per_step;
            let r = consolidate(&mut a, p0, &s, rate, &mut |_, _| {}).and_then(|n| {
                a.set_contact(s.contact.clone())?;
                Ok(n + consolidate(&mut a, p0, &s, 0.1 * rate, &mut |_, _| {})?)
            });
            match r {
                Ok(n) => println!("settled: {n} DEM steps, {:.1} s", t.elapsed().as_secs_f64()),
                Err(e) => println!(
                    "failed after {:.1} s: {}",
                    t.elapsed().as_secs_f64(),
                    e.message
                ),
            }
        }
        Some("old-compaction") => {
            let (s, _) = scene(&args[1..]);
            let mut a = compaction_assembly(&s);
            let mut chunk = s.clone();
            chunk.packing.max_steps = 100_000;
            for k in 1..=30 {
                match consolidate(
                    &mut a,
                    s.packing.p0,
                    &chunk,
                    s.packing.max_strain_per_step,
                    &mut |_, _| {},
                ) {
                    Ok(n) => {
                        println!("settled after {} steps", (k - 1) * 100_000 + n);
                        return;
                    }
                    Err(e) => println!(
                        "{}e5 steps: {} | contacts {}, kinetic {:.3e} J, elastic {:.3e} J",
                        k,
                        e.message,
                        a.contact_count(),
                        a.particles.kinetic_energy(),
                        a.elastic_energy()
                    ),
                }
            }
        }
        Some("update-rate") => {
            let ec = args.get(1).expect("EC");
            for rate in ["1e-5", "1e-6"] {
                let text = format!(
                    "threads = 1\n[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 200\n[law.rve.contact]\nec = {ec}\n\
                     [law.rve.update]\nmax_strain_per_step = {rate}\nrelax_max_steps = 4000\n"
                );
                let m = model_from_text(&text).unwrap();
                let mut p = m.init_point(0).unwrap();
                let mut syy = Vec::new();
                for _ in 0..5 {
                    let r = p.update(&[0.0, -2e-4, 0.0]).unwrap();
                    p.commit();
                    syy.push(format!("{:.4e}", r.stress[1]));
                }
                println!(
                    "Ec {ec}, {rate} per step: σyy after each 2e-4: {}",
                    syy.join(", ")
                );
            }
        }
        _ => {
            eprintln!("usage: extremes_probe pack|pack-unchecked COUNT EC P0 [MAX_STEPS] [key=value ...] | old-compaction COUNT EC P0 [key=value ...] | update-rate EC");
            std::process::exit(2);
        }
    }
}
