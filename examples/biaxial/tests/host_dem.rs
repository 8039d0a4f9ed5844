//! The multiscale (FEM×DEM) biaxial host on the quick preset (2 × 4 mesh, 32 identical
//! 150-disc RVEs, through the C ABI): convergence, equilibrium of the platen force with the
//! integrated stress, the confining pressure, left–right symmetry before localization, dense-sand
//! behaviour, and bit-exact checkpoint/resume. Seconds of CPU time.

use biaxial::testing::*;

fn quick(axial: &str) -> String {
    let t = set(&preset("quick"), "axial_strain", axial);
    set(&t, "save_every", "1")
}

/// Mirror of Gauss point `k` about the vertical centre line.
/// A CSV file with one header line and numeric rows: its text (for messages) and the rows.
fn numeric_csv(path: &std::path::Path) -> (String, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let rows = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    (text, rows)
}

fn mirror_gp(m: &mesh::Mesh, k: usize) -> usize {
    let (e, g) = (k / 4, k % 4);
    let (i, j) = (e % m.nx, e / m.nx);
    let em = j * m.nx + (m.nx - 1 - i);
    let gm = [1, 0, 3, 2][g];
    4 * em + gm
}

#[test]
fn quick_multiscale_physics_and_resume() {
    let text = quick("0.004");
    let sc = scene::Scene::from_toml(&text).unwrap();
    let o = opts("dem-full");
    let r = run::run(&text, &o).unwrap();
    let p0 = sc.boundary.confining_pressure;
    let tol = sc.solver.tolerance;
    let m = mesh::Mesh::new(sc.mesh.nx, sc.mesh.ny, sc.mesh.width, sc.mesh.height);
    println!(
        "summary: {}",
        serde_json::to_string_pretty(&r.summary).unwrap()
    );

    // converged within the iteration limit, every increment
    assert_eq!(r.summary["status"], "completed");
    assert_eq!(r.state.accepted_unconverged, 0);
    for w in &r.rows[1..] {
        assert!(
            w.residual < tol,
            "increment {} residual {}",
            w.increment,
            w.residual
        );
        assert!(w.iterations <= sc.solver.max_iterations);
        assert!(w.dem_steps > 0.0, "the RVEs must have run DEM steps");
    }
    let total_steps: f64 = r.rows.iter().map(|w| w.dem_steps).sum();
    assert_eq!(total_steps, r.state.dem_steps);

    // the initial state: identical RVEs at the confinement, in equilibrium
    let init = &r.rows[0];
    assert!(init.residual < 1e-2, "initial residual {}", init.residual);
    assert!((init.mean_gp_lateral_stress - p0).abs() < 0.02 * p0);

    // platen force = integrated boundary stress (F = W · mean(-σyy), equilibrium identity),
    // and both platens carry the same force
    for w in &r.rows[1..] {
        let f_int = sc.mesh.width * w.mean_gp_axial_stress;
        let rel = (w.platen_force - f_int).abs() / w.platen_force;
        assert!(
            rel < 10.0 * tol,
            "increment {}: platen {} vs integrated stress {} ({rel:e})",
            w.increment,
            w.platen_force,
            f_int
        );
        assert!((w.platen_force - w.bottom_force).abs() < 10.0 * tol * w.platen_force);
        // the confinement: mean lateral stress over the sample equals the applied pressure
        let rel_c = (w.mean_gp_lateral_stress - p0).abs() / p0;
        assert!(
            rel_c < 10.0 * tol,
            "increment {}: mean lateral stress {} vs {p0}",
            w.increment,
            w.mean_gp_lateral_stress
        );
    }
    // at the lateral edges themselves: the Gauss points of the outer element columns
    let edge: Vec<usize> = (0..m.elems.len())
        .filter(|e| e % m.nx == 0 || e % m.nx == m.nx - 1)
        .flat_map(|e| 4 * e..4 * e + 4)
        .collect();
    let sxx = edge.iter().map(|&k| -r.state.stress[k][0]).sum::<f64>() / edge.len() as f64;
    assert!(
        (sxx - p0).abs() < 0.05 * p0,
        "lateral stress at the edges {sxx} vs {p0}"
    );
    // loading happened: the sample carries a deviator well above the DEM noise
    let last = r.rows.last().unwrap();
    assert!(
        last.deviatoric_stress > 0.1 * p0,
        "q = {}",
        last.deviatoric_stress
    );

    // left-right symmetry before localization. The smooth platens leave the top free to slide,
    // and a finite packing is not mirror-symmetric (its Eq. 9 tangent couples σxy to εxx, εyy),
    // so identical RVEs may shear the whole sample homogeneously: each row translates by
    // γ·y. Relative to that row translation the field must be mirror-symmetric, and the
    // homogeneous shear must be small next to the axial strain.
    assert!(m.nx % 2 == 0);
    let umax = r.state.u.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let ctr = |j: usize| r.state.u[2 * m.node(m.nx / 2, j)];
    let gamma = ctr(m.ny) / sc.mesh.height;
    let mut asym: f64 = 0.0;
    let mut shear_dev: f64 = 0.0;
    for j in 0..=m.ny {
        let c = ctr(j);
        shear_dev = shear_dev.max((c - gamma * m.nodes[m.node(0, j)][1]).abs());
        for i in 0..=m.nx {
            let (a, b) = (m.node(i, j), m.node(m.nx - i, j));
            asym = asym.max((r.state.u[2 * a] - c + r.state.u[2 * b] - c).abs());
            asym = asym.max((r.state.u[2 * a + 1] - r.state.u[2 * b + 1]).abs());
        }
    }
    let ea = r.state.axial_strain;
    println!("homogeneous shear of the sample γ = {gamma:.3e} (axial strain {ea:.3e}), deviation from uniform shear {shear_dev:.3e} m");
    assert!(
        gamma.abs() < 0.1 * ea,
        "sample shear {gamma:e} vs axial strain {ea:e}"
    );
    assert!(
        shear_dev < 1e-2 * umax,
        "row translations are not a uniform shear: {shear_dev:e}"
    );
    let mut asym_s: f64 = 0.0;
    for k in 0..r.state.stress.len() {
        let (s, t) = (r.state.stress[k], r.state.stress[mirror_gp(&m, k)]);
        asym_s = asym_s
            .max((s[0] - t[0]).abs())
            .max((s[1] - t[1]).abs())
            .max((s[2] + t[2]).abs());
    }
    println!(
        "asymmetry: displacement {:.3e} of max {umax:.3e}; stress {asym_s:.3e} Pa",
        asym
    );
    assert!(umax > 1e-4);
    assert!(
        asym < 1e-2 * umax,
        "displacement asymmetry {asym:e} vs {umax:e}"
    );
    assert!(asym_s < 0.02 * p0, "stress asymmetry {asym_s:e} Pa");
    let cov = r.rows.iter().map(|w| w.cov_deq).fold(0.0, f64::max);
    assert!(
        r.summary["localization_onset_axial_strain"].is_null(),
        "no onset expected this early (max CoV {cov})"
    );

    // the outputs a user looks at
    for f in [
        "curve.csv",
        "summary.json",
        "biaxial.pvd",
        "load_curve.png",
        "eps_q_final.png",
        "fa_final.png",
        "force_network.png",
    ] {
        assert!(o.out.join(f).exists(), "{f} missing");
    }
    // the band history: one row per increment; at the end the final band's cells carry more
    // deviatoric strain than the rest and the two Fa means bracket the sample's mean
    let (hist, hist_rows) = numeric_csv(&o.out.join("fa_history.csv"));
    let last = hist_rows.last().unwrap();
    assert_eq!(hist_rows.len(), r.state.increments, "{hist}");
    assert_eq!(last[0], r.state.axial_strain);
    assert!(
        last[3] > last[4],
        "band eps_q {} vs rest {}",
        last[3],
        last[4]
    );
    let k = r
        .state_names
        .iter()
        .position(|n| n.eq_ignore_ascii_case("fa"))
        .expect("the DEM law reports Fa");
    let mean = r.states.iter().map(|v| v[k]).sum::<f64>() / r.states.len() as f64;
    assert!(
        last[1].min(last[2]) <= mean + 1e-12 && mean <= last[1].max(last[2]) + 1e-12,
        "Fa inside {} / outside {} vs mean {mean}",
        last[1],
        last[2]
    );
    assert!(o.out.join("fa_history.png").exists());
    assert!(r.summary["fa_band_history"]["at_axial_strain"].is_number());
    // the band selection: the last increment's field is the final one (r = 1), so the final
    // pattern is fixed at the latest from there; every r is a correlation
    let (sel, rows) = numeric_csv(&o.out.join("band_selection.csv"));
    assert!(
        !rows.is_empty() && rows.len() <= r.state.increments,
        "{sel}"
    );
    assert!(rows.iter().all(|w| (-1.0..=1.0).contains(&w[1])), "{sel}");
    let lastrow = rows.last().unwrap();
    assert_eq!(lastrow[0], r.state.axial_strain);
    assert!((lastrow[1] - 1.0).abs() < 1e-12, "{sel}");
    let fixed = r.summary["band_selection"]["pattern_fixed_from_axial_strain"]
        .as_f64()
        .unwrap();
    assert!(
        fixed <= r.state.axial_strain && fixed > 0.0,
        "{}",
        r.summary["band_selection"]
    );
    assert!(o.out.join("band_selection.png").exists());
    let vtu = std::fs::read_to_string(o.out.join("biaxial_00004.vtu")).unwrap();
    for field in [
        "displacement",
        "eps_q",
        "stress_xx_yy_xy",
        "\"p\"",
        "\"q\"",
        "state_void_ratio",
        "state_Fa",
    ] {
        assert!(vtu.contains(field), "vtu lacks {field}");
    }

    // interrupted after increment 2 and resumed: bit for bit the same run
    let mut o2 = opts("dem-resumed");
    o2.stop_after = Some(2);
    run::run(&text, &o2).unwrap();
    o2.stop_after = None;
    o2.resume = true;
    let r2 = run::run(&text, &o2).unwrap();
    assert_eq!(r.rows.len(), r2.rows.len());
    for (x, y) in r.rows.iter().zip(&r2.rows) {
        assert_eq!(
            x.platen_force.to_bits(),
            y.platen_force.to_bits(),
            "increment {}",
            x.increment
        );
        assert_eq!(x.residual_history, y.residual_history);
        assert_eq!(x.dem_steps.to_bits(), y.dem_steps.to_bits());
    }
    for d in 0..r.state.u.len() {
        assert_eq!(r.state.u[d].to_bits(), r2.state.u[d].to_bits(), "dof {d}");
    }
    assert_eq!(r.states, r2.states, "RVE internal variables after resume");
    done(&["dem-full", "dem-resumed"]);
}

/// The quick preset to 1 %: dense-sand response (a mobilized friction in the granular range and
/// dilatancy: the volumetric strain turns from contraction to dilation).
#[test]
fn quick_multiscale_dense_sand_response() {
    let text = set(&preset("quick"), "save_every", "100");
    let sc = scene::Scene::from_toml(&text).unwrap();
    let o = opts("dem-sand");
    let r = run::run(&text, &o).unwrap();
    assert_eq!(r.summary["status"], "completed");
    let p0 = sc.boundary.confining_pressure;

    // the snapshot at the paper's stopping point (0.5 %, the default): taken once, at the first
    // increment that reached it, with the spread of the fields it drew
    let snaps = r.summary["snapshots"].as_array().unwrap();
    assert_eq!(snaps.len(), 1, "{snaps:?}");
    let s0 = &snaps[0];
    assert_eq!(s0["target"], 0.005);
    let first = r
        .rows
        .iter()
        .find(|w| w.axial_strain >= 0.005 * (1.0 - 1e-9))
        .unwrap();
    assert_eq!(s0["axial_strain"].as_f64(), Some(first.axial_strain));
    for field in ["eps_q", "fa"] {
        let g = |k: &str| s0[field][k].as_f64().unwrap();
        assert!(
            g("min") <= g("mean") && g("mean") <= g("max") && g("min") > 0.0 && g("cov") >= 0.0,
            "{field}: {s0}"
        );
    }
    // εq = |εxx − εyy| (no shear): the axial shortening εa plus a lateral strain that is
    // small against it this early (units and field check)
    let eq_mean = s0["eps_q"]["mean"].as_f64().unwrap();
    assert!(
        (0.5 * first.axial_strain..3.0 * first.axial_strain).contains(&eq_mean),
        "{s0}"
    );
    for f in ["eps_q_at_0.50pct.png", "fa_at_0.50pct.png"] {
        assert!(o.out.join(f).exists(), "{f} missing");
    }
    let qmax = r
        .rows
        .iter()
        .map(|w| w.deviatoric_stress)
        .fold(0.0, f64::max);
    let sin_phi = qmax / (p0 + qmax);
    println!("peak q {qmax:.4e} Pa, mobilized sin(phi) {sin_phi:.3}");
    assert!(
        (0.2..0.8).contains(&sin_phi),
        "mobilized friction sin(phi) = {sin_phi}"
    );
    let ev: Vec<f64> = r.rows.iter().map(|w| w.volumetric_strain).collect();
    let (kmax, evmax) = ev
        .iter()
        .enumerate()
        .fold((0, f64::MIN), |a, (k, &v)| if v > a.1 { (k, v) } else { a });
    println!("volumetric strain {ev:?}");
    assert!(
        kmax > 0 && kmax < ev.len() - 1,
        "no contraction-dilation transition: {ev:?}"
    );
    assert!(
        ev.last().unwrap() < &(evmax - 1e-5),
        "no dilation after the maximum compaction: {ev:?}"
    );

    // The same run with the loss-of-ellipticity probe at every increment: the probes are
    // reverted, so the run itself is bitwise unchanged; the RVEs' measured response becomes
    // about neutral against banding (min det A of the acoustic tensor near zero, against the
    // Eq. 9 tangent's) long before the peak, with the critical band at about 50°.
    let probed = set(&text, "ellipticity_every", "1");
    let rp = run::run(&probed, &opts("dem-sand-probed")).unwrap();
    assert_eq!(rp.rows.len(), r.rows.len());
    for (a, b) in r.rows.iter().zip(&rp.rows) {
        assert_eq!(
            a.deviatoric_stress, b.deviatoric_stress,
            "increment {}",
            a.increment
        );
        assert_eq!(a.volumetric_strain, b.volumetric_strain);
        assert!(a.ellipticity_median_ratio.is_nan());
    }
    let ratio: Vec<f64> = rp.rows[1..]
        .iter()
        .map(|w| w.ellipticity_median_ratio)
        .collect();
    println!("median det ratio per increment {ratio:?}");
    let lost: Vec<f64> = rp.rows[1..]
        .iter()
        .map(|w| w.ellipticity_lost_fraction)
        .collect();
    println!("fraction of points that admit a band {lost:?}");
    assert!(ratio.iter().all(|x| x.is_finite()), "{ratio:?}");
    assert!(
        ratio[0] > 0.15,
        "at 0.1 % the response is elliptic: {ratio:?}"
    );
    let late = &ratio[5..];
    let late_mean = late.iter().sum::<f64>() / late.len() as f64;
    assert!(
        late_mean < 0.5 * ratio[0],
        "no loss of stiffness against banding: {ratio:?}"
    );
    assert!(
        ratio[3..].iter().any(|x| *x <= 0.05),
        "never close to the loss of ellipticity: {ratio:?}"
    );
    for w in &rp.rows[1..] {
        if w.ellipticity_lost_fraction >= 0.5 {
            let a = w.ellipticity_band_inclination_deg;
            assert!(
                (40.0..70.0).contains(&a),
                "band at {a}° (increment {})",
                w.increment
            );
        }
    }

    // Branch switching (solver.branch_switch): at the first probe where half of the points
    // admit a band, the critical mode of the measured stiffness is added once to the next
    // increment's first trial. Up to that probe the run is the probed one bit for bit; the
    // next increment is no longer homogeneous; the solution still converges.
    // (the quick 150-disc RVEs: at most 16 % of the points admit a band at once (28 % before
    // the step count became insensitive to last-bit changes of the increment: the DEM's path is
    // chaotic), so the switch waits for an eighth)
    let switched = set(
        &probed,
        "line_search",
        "2\nbranch_switch = 0.3\nbranch_switch_fraction = 0.125",
    );
    let rs = run::run(&switched, &opts("dem-sand-switched")).unwrap();
    assert_eq!(rs.summary["status"], "completed");
    let k = rp
        .rows
        .iter()
        .position(|w| w.ellipticity_lost_fraction >= 0.125)
        .expect("an eighth of the quick RVEs lose ellipticity within 1 %");
    assert_eq!(
        rs.summary["branch_switch_axial_strain"].as_f64(),
        Some(rp.rows[k].axial_strain)
    );
    let ratio = rs.summary["branch_switch_eigenvalue_ratio"]
        .as_f64()
        .unwrap();
    assert!(ratio.is_finite(), "{ratio}");
    for (a, b) in rp.rows[..=k].iter().zip(&rs.rows) {
        assert_eq!(a.deviatoric_stress, b.deviatoric_stress);
        assert_eq!(a.cov_deq, b.cov_deq);
    }
    let (after_p, after_s) = (rp.rows[k + 1].cov_deq, rs.rows[k + 1].cov_deq);
    println!("CoV of the increment after the switch: {after_s:.3e} (without: {after_p:.3e})");
    assert_ne!(
        rp.rows[k + 1].deviatoric_stress,
        rs.rows[k + 1].deviatoric_stress,
        "the mode did not enter the solution"
    );
    assert_ne!(after_p, after_s);
    assert!(rs.state.perturbation.is_none(), "the mode is used once");
    done(&["dem-sand", "dem-sand-probed", "dem-sand-switched"]);
}

/// Below the DEM noise floor the residual stagnates: the stagnation test stops the iteration
/// early and `accept_tolerance` accepts (and counts) the increment instead of cutting it back
/// forever.
#[test]
fn stagnation_at_the_noise_floor_is_accepted_and_counted() {
    let text = set(&quick("0.003"), "tolerance", "1e-9");
    let text = set(&text, "max_iterations", "40");
    let sc = scene::Scene::from_toml(&text).unwrap();
    assert_eq!(sc.solver.stagnation, 4);
    let r = run::run(&text, &opts("dem-stagnation")).unwrap();
    assert_eq!(r.summary["status"], "completed");
    assert!(
        r.state.accepted_unconverged > 0,
        "a 1e-9 tolerance cannot be met by the DEM"
    );
    for w in &r.rows[1..] {
        println!(
            "increment {}: {} iterations, residuals {}",
            w.increment, w.iterations, w.residual_history
        );
        assert!(w.residual < sc.solver.accept_tolerance);
        assert!(
            w.iterations < 40,
            "stagnation must stop the iteration early"
        );
    }
    done(&["dem-stagnation"]);
}
