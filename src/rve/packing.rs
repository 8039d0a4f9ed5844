//! Packings: random discs compacted isotropically to `p0`, dense to loose by the friction
//! used while compacting. Deterministic: the same scene and seed give a bitwise-identical
//! packing on any machine with the same build, whatever the thread count.

use super::driver::{relax, Control, Servo};
use super::homogenize::{homogenize, unbalanced_ratio, Homogenized};
use super::scene::{RveScene, SOFT_PACKING_STIFFNESS};
use crate::dem::rng::Rng;
use crate::dem::{Assembly, ContactParams, Particles, PeriodicCell};
use crate::error::{GmError, GmResult};
use serde::{Deserialize, Serialize};

/// What packing generation achieved.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PackingReport {
    /// Void ratio at `p0` with the working friction.
    pub e0: f64,
    pub compaction_friction: f64,
    pub dem_steps: u64,
    pub state: Homogenized,
    pub warnings: Vec<String>,
}

/// Random radii and non-overlapping positions at the scene's initial solid fraction, in a
/// square cell. Radii are drawn first, then discs are placed largest first.
pub fn random_gas(scene: &RveScene) -> GmResult<(Particles, PeriodicCell)> {
    let spec = &scene.particles;
    let mut rng = Rng::new(scene.packing.seed);
    let mut radii: Vec<f64> = (0..spec.count)
        .map(|_| rng.range(spec.r_min, spec.r_max))
        .collect();
    radii.sort_by(|a, b| b.partial_cmp(a).unwrap());
    let solid: f64 = radii.iter().map(|r| std::f64::consts::PI * r * r).sum();
    let side = (solid / scene.packing.initial_solid_fraction).sqrt();
    let rmax = spec.r_max;
    let nb = ((side / (2.0 * rmax)).floor() as usize).max(1);
    let bin = side / nb as f64;
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); nb * nb];
    let mut xy: Vec<[f64; 2]> = Vec::with_capacity(spec.count);
    for (k, &r) in radii.iter().enumerate() {
        let mut placed = false;
        for _attempt in 0..10_000 {
            let x = rng.range(0.0, side);
            let y = rng.range(0.0, side);
            let bx = ((x / bin) as usize).min(nb - 1) as isize;
            let by = ((y / bin) as usize).min(nb - 1) as isize;
            let mut ok = true;
            'search: for dy in -1..=1isize {
                for dx in -1..=1isize {
                    let cx = (bx + dx).rem_euclid(nb as isize) as usize;
                    let cy = (by + dy).rem_euclid(nb as isize) as usize;
                    for &m in &grid[cy * nb + cx] {
                        let m = m as usize;
                        let mut ddx = xy[m][0] - x;
                        let mut ddy = xy[m][1] - y;
                        ddx -= side * (ddx / side).round();
                        ddy -= side * (ddy / side).round();
                        let rs = r + radii[m];
                        if ddx * ddx + ddy * ddy < rs * rs {
                            ok = false;
                            break 'search;
                        }
                    }
                }
            }
            if ok {
                grid[by as usize * nb + bx as usize].push(k as u32);
                xy.push([x, y]);
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(GmError::scene(format!(
                "could not place disc {k} without overlap at solid fraction {}: lower rve.packing.initial_solid_fraction",
                scene.packing.initial_solid_fraction
            )));
        }
    }
    // Store discs in spatial order (rows of bins, alternating direction), so that contact
    // partners sit close in memory: the contact loop then reads mostly cached discs.
    let mut order: Vec<usize> = (0..xy.len()).collect();
    let key = |k: usize| {
        let bx = ((xy[k][0] / bin) as usize).min(nb - 1);
        let by = ((xy[k][1] / bin) as usize).min(nb - 1);
        let bx = if by % 2 == 0 { bx } else { nb - 1 - bx };
        (by, bx, k)
    };
    order.sort_by_key(|&k| key(k));
    let xy: Vec<[f64; 2]> = order.iter().map(|&k| xy[k]).collect();
    let radii: Vec<f64> = order.iter().map(|&k| radii[k]).collect();
    let particles = Particles::new(&xy, &radii, spec.density, spec.thickness());
    Ok((particles, PeriodicCell::rectangle(side, side)))
}

/// Servo the assembly isotropically to `σxx = σyy = −p0` (zero shear strain) until the
/// stress is within tolerance and the unbalanced-force ratio is small. Returns steps taken.
pub fn consolidate(
    a: &mut Assembly,
    p0: f64,
    scene: &RveScene,
    max_rate: f64,
    progress: &mut dyn FnMut(u64, f64),
) -> GmResult<u64> {
    let spec = &scene.packing;
    let ctrl = [
        Control::Stress(-p0),
        Control::Stress(-p0),
        Control::Stress(0.0),
    ];
    let mut servo = Servo::new(a, 0.3, max_rate);
    let mut steps = 0u64;
    let mut calm = 0;
    loop {
        for _ in 0..100 {
            servo.step(a, &ctrl)?;
        }
        steps += 100;
        let s = servo.stress;
        let err = ((s[0] + p0).abs())
            .max((s[1] + p0).abs())
            .max(2.0 * s[2].abs())
            / p0;
        progress(steps, -0.5 * (s[0] + s[1]));
        if err < spec.stress_tolerance {
            // Check equilibrium at fixed cell; the servo continues if stress drifted.
            let ub = unbalanced_ratio(a);
            if ub < spec.unbalanced_tolerance {
                calm += 1;
                if calm >= 2 {
                    let st = a.stress();
                    let err = ((st[0] + p0).abs())
                        .max((st[1] + p0).abs())
                        .max(2.0 * st[2].abs())
                        / p0;
                    if err < spec.stress_tolerance {
                        return Ok(steps);
                    }
                }
            }
        } else {
            calm = 0;
        }
        if steps >= spec.max_steps {
            return Err(GmError::rve(format!(
                "packing did not reach p0 = {p0} Pa within {} DEM steps (stress {:?}, unbalanced {:.3e})",
                spec.max_steps,
                s,
                unbalanced_ratio(a)
            )));
        }
    }
}

/// The `Ec` of the soft compaction stage of a scene stiffer than [`SOFT_PACKING_STIFFNESS`],
/// else `None` (the packing is generated exactly as before).
pub fn soft_packing_ec(scene: &RveScene) -> Option<f64> {
    let kappa = 2.0 / scene.overlap_estimate();
    (kappa > SOFT_PACKING_STIFFNESS).then(|| scene.contact.ec * SOFT_PACKING_STIFFNESS / kappa)
}

/// Generate a packing from the scene: random gas → compaction with the compaction friction
/// (and strong damping) to `p0` → working friction and damping → re-equilibrated at `p0`.
/// The cell's reference is reset so strains are measured from the packed state.
pub fn generate(
    scene: &RveScene,
    progress: &mut dyn FnMut(u64, f64),
) -> GmResult<(Assembly, PackingReport)> {
    let warnings = scene.validate()?;
    let (particles, cell) = random_gas(scene)?;
    let mut compaction = ContactParams {
        friction_angle: scene.packing.compaction_friction().atan(),
        ..scene.contact.clone()
    };
    compaction.damping = compaction.damping.max(0.5);
    let mut a = Assembly::new(
        particles,
        cell,
        compaction,
        scene.integration.clone(),
        scene.particles.thickness(),
        scene.particles.density,
    )?;
    let p0 = scene.packing.p0;
    // Servo rate of the stages at the scene's own stiffness: the compaction's at contacts no
    // stiffer than SOFT_PACKING_STIFFNESS, scaled down with the stiffness above it.
    let mut rate = scene.packing.max_strain_per_step;
    let mut steps = match soft_packing_ec(scene) {
        None => consolidate(&mut a, p0, scene, rate, progress)?,
        Some(soft_ec) => {
            // Very stiff contacts: compact at the softer Ec, where the servo's largest strain
            // per step is a small part of the contact strain p0·t/(Ec·r̄), then stiffen the
            // contacts in place and servo back to p0 at a rate scaled by soft/stiff (the same
            // strain per step relative to the contact strain as the soft stage).
            a.set_contact(ContactParams {
                ec: soft_ec,
                ..a.contact.clone()
            })?;
            let mut s = consolidate(&mut a, p0, scene, rate, progress)?;
            rate *= soft_ec / scene.contact.ec;
            a.set_contact(ContactParams {
                ec: scene.contact.ec,
                ..a.contact.clone()
            })?;
            s += consolidate(&mut a, p0, scene, rate, progress)?;
            s
        }
    };
    a.set_contact(scene.contact.clone())?;
    steps += consolidate(&mut a, p0, scene, 0.1 * rate, progress)?;
    let (s, _) = relax(&mut a, 2000, scene.packing.unbalanced_tolerance)?;
    steps += s;
    a.cell.h_ref = a.cell.h;
    // The optional contact physics starts on the packed state (bonds at its contacts).
    a.set_physics(scene.physics.clone())?;
    let state = homogenize(&a);
    Ok((
        a,
        PackingReport {
            e0: state.void_ratio,
            compaction_friction: scene.packing.compaction_friction(),
            dem_steps: steps,
            state,
            warnings,
        },
    ))
}
