//! The biaxial host's FEM core against closed-form laws through the C ABI: Q1 patch test,
//! analytic elastic biaxial solution, quadratic Newton with Drucker–Prager, cut-back with revert,
//! and bit-exact checkpoint/resume. The plugin is the `libgrainmat.so` this crate's build script
//! builds (override with GRAINMAT_LIB).

use biaxial::testing::*;

use backend::{BatchOut, MatError, MaterialBackend};

#[test]
fn abi_version_rule() {
    let want = ffi::expected_abi();
    assert!(ffi::abi_compatible(want, want));
    assert!(!ffi::abi_compatible(want + 10000, want));
    // the library we test against is the one of this package
    let lib = ffi::Library::open(&lib_path()).unwrap();
    assert_eq!(lib.abi, want, "library ABI {} vs package {}", lib.abi, want);
    assert_eq!(lib.version, env!("CARGO_PKG_VERSION"));
}

#[test]
fn banded_lu_solves_a_nonsymmetric_system() {
    let n = 40;
    let b = 5;
    let mut a = linalg::Band::zeros(n, b);
    let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    for i in 0..n {
        for j in i.saturating_sub(b)..(i + b + 1).min(n) {
            let v = if i == j { 10.0 + rnd() } else { rnd() };
            a.set(i, j, v);
            dense[(i, j)] = v;
        }
    }
    let x: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
    let mut rhs = a.mul(&x);
    a.clone().solve(&mut rhs).unwrap();
    let err = rhs
        .iter()
        .zip(&x)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-13, "banded LU error {err:e}");
    let y = dense
        .lu()
        .solve(&nalgebra::DVector::from_vec(a.mul(&x)))
        .unwrap();
    assert!((0..n).all(|i| (y[i] - x[i]).abs() < 1e-12));
}

/// Q1 patch test through the ABI: a distorted mesh, every boundary node given the linear field
/// u = A x + c; the interior nodes must reproduce it and every Gauss point must get the same
/// strain and stress, with the interior residual at round-off.
#[test]
fn q1_patch_test_through_the_abi() {
    patch_test(q1::Formulation::Full);
}

/// The same patch test with the mean-dilatation (B-bar) operator.
#[test]
fn q1_bbar_patch_test_through_the_abi() {
    patch_test(q1::Formulation::Bbar);
}

/// B-bar keeps each Gauss point's deviatoric strain and shear and replaces its in-plane
/// volumetric strain by the element's area average, for any nodal displacement.
#[test]
fn bbar_strain_is_the_mean_dilatation_split() {
    let xy = [[0.0, 0.0], [0.021, 0.003], [0.018, 0.026], [-0.002, 0.019]];
    let full = q1::element_gauss_with(&xy, q1::Formulation::Full).unwrap();
    let bbar = q1::element_gauss_with(&xy, q1::Formulation::Bbar).unwrap();
    let ue: [f64; 8] = std::array::from_fn(|k| 1e-4 * ((3 * k + 1) as f64).sin());
    let ef: Vec<[f64; 3]> = full.iter().map(|g| q1::strain(g, &ue)).collect();
    let eb: Vec<[f64; 3]> = bbar.iter().map(|g| q1::strain(g, &ue)).collect();
    let area: f64 = full.iter().map(|g| g.wdet).sum();
    let mean_v: f64 = (0..4)
        .map(|g| full[g].wdet * (ef[g][0] + ef[g][1]))
        .sum::<f64>()
        / area;
    let spread = (0..4)
        .map(|g| (ef[g][0] + ef[g][1] - mean_v).abs())
        .fold(0.0, f64::max);
    assert!(
        spread > 1e-6,
        "the field must vary in the element for the test to bite"
    );
    for g in 0..4 {
        assert!((eb[g][0] + eb[g][1] - mean_v).abs() < 1e-15);
        assert!(((eb[g][0] - eb[g][1]) - (ef[g][0] - ef[g][1])).abs() < 1e-15);
        assert_eq!(eb[g][2], ef[g][2]);
    }
}

fn patch_test(formulation: q1::Formulation) {
    let text = preset("elastic");
    let mut sc = scene::Scene::from_toml(&text).unwrap();
    sc.mesh.element = formulation;
    let mut m = mesh::Mesh::new(4, 5, 0.1, 0.2);
    let (hx, hy) = (0.1 / 4.0, 0.2 / 5.0);
    for j in 1..5 {
        for i in 1..4 {
            let n = m.node(i, j);
            let s = ((7 * i + 3 * j) as f64).sin();
            let c = ((5 * i + 11 * j) as f64).cos();
            m.nodes[n][0] += 0.3 * hx * s;
            m.nodes[n][1] += 0.3 * hy * c;
        }
    }
    let mut fem = solver::Fem::with_mesh(&sc, m).unwrap();
    let nd = fem.mesh.n_dofs();
    let boundary: Vec<usize> = (0..fem.mesh.n_nodes())
        .filter(|&n| {
            let (i, j) = (n % 5, n / 5);
            i == 0 || i == 4 || j == 0 || j == 5
        })
        .collect();
    fem.fixed = boundary.iter().flat_map(|&n| [2 * n, 2 * n + 1]).collect();
    fem.fixed.sort();
    fem.is_fixed = vec![false; nd];
    for &d in &fem.fixed {
        fem.is_fixed[d] = true;
    }
    let field = |x: f64, y: f64| [1e-5 + 2e-3 * x - 1e-3 * y, -2e-5 + 5e-4 * x - 3e-3 * y];
    let exact: Vec<f64> = (0..fem.mesh.n_nodes())
        .flat_map(|n| field(fem.mesh.nodes[n][0], fem.mesh.nodes[n][1]))
        .collect();
    let eps = [2e-3, -3e-3, -1e-3 + 5e-4];
    let ngp = fem.n_gps();
    let mut mat = plugin(&sc, ngp);
    let mut out = BatchOut::new(ngp);
    mat.update_batch(&vec![[0.0; 3]; ngp], &mut out).unwrap();
    mat.revert().unwrap();
    let s0 = out.stress.clone();
    let k = fem.stiffness(&out.tangent);
    let fi0 = fem.internal_force(&s0);
    let r: Vec<f64> = (0..nd)
        .map(|d| if fem.is_fixed[d] { 0.0 } else { -fi0[d] })
        .collect();
    let u = fem.solve_constrained(k, &r, &exact).unwrap();
    let umax = exact.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    for d in 0..nd {
        assert!(
            (u[d] - exact[d]).abs() < 1e-12 * umax,
            "dof {d}: {} vs {}",
            u[d],
            exact[d]
        );
    }
    let de = fem.gp_strains(&u);
    for e in &de {
        for i in 0..3 {
            assert!(
                (e[i] - eps[i]).abs() < 1e-12 * 3e-3,
                "strain {e:?} vs {eps:?}"
            );
        }
    }
    mat.update_batch(&de, &mut out).unwrap();
    let s_ref = out.stress[0];
    for s in &out.stress {
        for i in 0..3 {
            assert!(
                (s[i] - s_ref[i]).abs() < 1e-9 * 3e5,
                "stress {s:?} vs {s_ref:?}"
            );
        }
    }
    let fi = fem.internal_force(&out.stress);
    let fscale = fi.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    for d in 0..nd {
        if !fem.is_fixed[d] {
            assert!(
                fi[d].abs() < 1e-12 * fscale,
                "interior residual {:e} at dof {d}",
                fi[d]
            );
        }
    }
}

/// Linear elasticity: the homogeneous plane-strain solution with constant lateral stress.
#[test]
fn elastic_biaxial_matches_the_analytic_solution() {
    let text = preset("elastic");
    let sc = scene::Scene::from_toml(&text).unwrap();
    let o = opts("elastic");
    let r = run::run(&text, &o).unwrap();
    let (e, nu, p0) = (1.0e8, 0.3, 3.0e5);
    let ea = sc.loading.axial_strain;
    assert!((r.state.axial_strain - ea).abs() < 1e-15);
    let syy = -p0 - e * ea / (1.0 - nu * nu);
    let exx = nu / (1.0 - nu) * ea; // lateral extension (tension positive)
    for s in &r.state.stress {
        assert!(
            (s[0] + p0).abs() < 1e-9 * p0,
            "lateral stress {} must equal the confinement",
            s[0]
        );
        assert!(
            (s[1] - syy).abs() < 1e-9 * p0,
            "axial stress {} vs {syy}",
            s[1]
        );
        assert!(s[2].abs() < 1e-9 * p0);
    }
    let m = mesh::Mesh::new(sc.mesh.nx, sc.mesh.ny, sc.mesh.width, sc.mesh.height);
    for (n, x) in m.nodes.iter().enumerate() {
        let ux = exx * (x[0] - 0.5 * sc.mesh.width);
        let uy = -ea * x[1];
        assert!((r.state.u[2 * n] - ux).abs() < 1e-12, "ux at node {n}");
        assert!((r.state.u[2 * n + 1] - uy).abs() < 1e-12, "uy at node {n}");
    }
    let last = r.rows.last().unwrap();
    let f = sc.mesh.width * (p0 + e * ea / (1.0 - nu * nu));
    assert!((last.platen_force - f).abs() < 1e-9 * f);
    assert!((last.bottom_force - f).abs() < 1e-9 * f);
    assert!((last.volumetric_strain - (ea - exx)).abs() < 1e-12);
    assert!((last.deviatoric_stress - 0.5 * e * ea / (1.0 - nu * nu)).abs() < 1e-9 * p0);
    // a linear problem converges in one Newton iteration per increment
    assert!(
        r.rows[1..].iter().all(|w| w.iterations == 1),
        "{:?}",
        r.rows.iter().map(|w| w.iterations).collect::<Vec<_>>()
    );
    // outputs exist and the summary has the documented keys
    for f in [
        "curve.csv",
        "summary.json",
        "biaxial.pvd",
        "biaxial_00005.vtu",
        "load_curve.png",
        "eps_q_final.png",
    ] {
        assert!(o.out.join(f).exists(), "{f} missing");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(o.out.join("summary.json")).unwrap())
            .unwrap();
    for k in [
        "axial_strain_final",
        "peak_deviatoric_stress",
        "axial_strain_at_peak",
        "localization_onset_axial_strain",
        "band_angle_deg",
        "increments",
        "newton_iterations",
        "cutbacks",
        "rve_updates",
        "dem_steps",
        "wall_s",
        "library",
    ] {
        assert!(j.get(k).is_some(), "summary lacks {k}");
    }
    // the common acceptance rule: Q1's footprint ratio is 1, the tolerance accepted under is the
    // scene's (the same keys as the FreeFEM and FEniCSx hosts write)
    assert_eq!(j["footprint_ratio"], 1.0);
    assert_eq!(j["accept_tolerance_effective"], j["accept_tolerance"]);
    assert!(
        j["localization_onset_axial_strain"].is_null(),
        "no localization in a homogeneous elastic sample"
    );
    // the host's own elasticity gives the same field
    let b = run::builtin_elastic(&sc).unwrap();
    let o2 = opts("elastic-builtin");
    let r2 = run::run_with(&text, &sc, &o2, b).unwrap();
    for d in 0..r.state.u.len() {
        assert!((r.state.u[d] - r2.state.u[d]).abs() < 1e-13);
    }
    done(&["elastic", "elastic-builtin"]);
}

fn ratio_pairs(h: &[f64], tol_floor: f64) -> Vec<f64> {
    h.windows(2)
        .filter(|w| w[0] < 1e-2 && w[1] > tol_floor)
        .map(|w| w[1].ln() / w[0].ln())
        .collect()
}

/// Drucker–Prager (non-associative, rough platens) with the consistent tangent: Newton converges
/// quadratically, log r_{k+1} / log r_k ≈ 2 once in the asymptotic range.
#[test]
fn drucker_prager_newton_converges_quadratically() {
    let text = preset("drucker-prager");
    let r = run::run(&text, &opts("dp")).unwrap();
    let mut ratios = Vec::new();
    for (k, h) in r.residual_histories.iter().enumerate() {
        println!(
            "increment {}: residuals {:?}",
            k + 1,
            h.iter().map(|x| format!("{x:.3e}")).collect::<Vec<_>>()
        );
        assert!(*h.last().unwrap() < 1e-10);
        assert!(h.len() <= 6, "too many iterations: {h:?}");
        ratios.extend(ratio_pairs(h, 1e-13));
    }
    println!("log ratios: {ratios:?}");
    assert!(
        ratios.len() >= 5,
        "too few asymptotic pairs to judge: {ratios:?}"
    );
    for q in &ratios {
        assert!(
            *q > 1.6,
            "convergence rate {q} is not quadratic: {ratios:?}"
        );
    }
    let plastic = r.state_names.iter().position(|n| n == "plastic").unwrap();
    let n_plastic = r.states.iter().filter(|s| s[plastic] > 0.5).count();
    assert!(n_plastic > 0, "the test must reach plasticity");
    // with the elastic tangent the same problem converges only linearly: more iterations
    let text_el = set(&text, "tangent", "\"elastic\"");
    let text_el = set(&text_el, "max_iterations", "200");
    let r_el = run::run(&text_el, &opts("dp-elastic")).unwrap();
    let its: usize = r.rows.iter().map(|w| w.iterations).sum();
    let its_el: usize = r_el.rows.iter().map(|w| w.iterations).sum();
    assert!(
        its_el > 2 * its,
        "elastic tangent {its_el} vs consistent {its} iterations"
    );
    done(&["dp", "dp-elastic"]);
}

/// A forced non-convergence: the first attempt is computed, reverted, and the run continues with
/// half the increment; it must equal bit for bit a run that used that increment from the start.
#[test]
fn cutback_reverts_and_equals_the_smaller_step_run() {
    let base = set(&preset("drucker-prager"), "save_every", "100");
    let base = base.replace("[solver]\n", "[solver]\ngrow_after = 1000\n");
    let a_text = base.replace("[solver]\n", "[solver]\nforce_cutbacks = 1\n");
    let b_text = set(&base, "increment", "0.001");
    let a = run::run(&a_text, &opts("cut-a")).unwrap();
    let b = run::run(&b_text, &opts("cut-b")).unwrap();
    assert_eq!(a.state.cutbacks, 1);
    assert_eq!(b.state.cutbacks, 0);
    assert_eq!(a.state.increments, b.state.increments);
    assert_eq!(a.rows[1].cutbacks, 1);
    for d in 0..a.state.u.len() {
        assert_eq!(a.state.u[d].to_bits(), b.state.u[d].to_bits(), "dof {d}");
    }
    for k in 0..a.state.stress.len() {
        assert_eq!(a.state.stress[k], b.state.stress[k]);
    }
    done(&["cut-a", "cut-b"]);
}

/// A backend that asks for smaller steps (step_ratio = 0.5) whenever a strain increment exceeds
/// a limit, and counts reverts: the solver must cut back, revert, and stay exact.
struct Fussy {
    inner: backend::BuiltinElastic,
    limit: f64,
    reverts: std::rc::Rc<std::cell::Cell<usize>>,
    max_seen_accepted: std::rc::Rc<std::cell::Cell<f64>>,
    last_max: f64,
}

impl MaterialBackend for Fussy {
    fn describe(&self) -> String {
        "fussy elastic".into()
    }
    fn n_points(&self) -> usize {
        self.inner.n_points()
    }
    fn state_names(&self) -> Vec<String> {
        self.inner.state_names()
    }
    fn update_batch(&mut self, d: &[[f64; 3]], out: &mut BatchOut) -> Result<(), MatError> {
        self.inner.update_batch(d, out)?;
        self.last_max = d
            .iter()
            .flat_map(|e| e.iter())
            .fold(0.0f64, |a, x| a.max(x.abs()));
        if self.last_max > self.limit {
            out.step_ratio.iter_mut().for_each(|r| *r = 0.5);
        }
        Ok(())
    }
    fn commit(&mut self) -> Result<(), MatError> {
        self.max_seen_accepted
            .set(self.max_seen_accepted.get().max(self.last_max));
        self.inner.commit()
    }
    fn revert(&mut self) -> Result<(), MatError> {
        self.reverts.set(self.reverts.get() + 1);
        self.inner.revert()
    }
    fn states(&self) -> Result<Vec<Vec<f64>>, MatError> {
        self.inner.states()
    }
    fn save(&self) -> Result<Vec<Vec<u8>>, MatError> {
        self.inner.save()
    }
    fn load(&mut self, b: &[Vec<u8>]) -> Result<(), MatError> {
        self.inner.load(b)
    }
    fn particles(&self, i: usize) -> Result<Vec<[f64; 3]>, MatError> {
        self.inner.particles(i)
    }
    fn contacts(&self, i: usize) -> Result<Vec<[f64; 5]>, MatError> {
        self.inner.contacts(i)
    }
}

#[test]
fn step_ratio_below_one_cuts_back() {
    let text = preset("elastic");
    let sc = scene::Scene::from_toml(&text).unwrap();
    let reverts = std::rc::Rc::new(std::cell::Cell::new(0));
    let seen = std::rc::Rc::new(std::cell::Cell::new(0.0));
    let b = Box::new(Fussy {
        inner: backend::BuiltinElastic::new(
            4 * sc.mesh.nx * sc.mesh.ny,
            1e8,
            0.3,
            [-3e5, -3e5, 0.0],
        ),
        limit: 1.5e-3,
        reverts: reverts.clone(),
        max_seen_accepted: seen.clone(),
        last_max: 0.0,
    });
    let r = run::run_with(&text, &sc, &opts("fussy"), b).unwrap();
    assert!(r.state.cutbacks > 0);
    // Solver::new reverts once after the initial zero update; every cut-back reverts once more
    assert_eq!(reverts.get(), 1 + r.state.cutbacks);
    assert!(
        seen.get() <= 1.5e-3,
        "an increment the material refused was committed: {}",
        seen.get()
    );
    assert!((r.state.axial_strain - sc.loading.axial_strain).abs() < 1e-15);
    let q = r.rows.last().unwrap().deviatoric_stress;
    let q_exact = 0.5 * 1e8 * 0.01 / (1.0 - 0.09);
    assert!((q - q_exact).abs() < 1e-9 * q_exact);
    done(&["fussy"]);
}

fn assert_same_run(a: &run::RunResult, b: &run::RunResult) {
    assert_eq!(a.rows.len(), b.rows.len());
    for (x, y) in a.rows.iter().zip(&b.rows) {
        assert_eq!(x.axial_strain.to_bits(), y.axial_strain.to_bits());
        assert_eq!(x.deviatoric_stress.to_bits(), y.deviatoric_stress.to_bits());
        assert_eq!(x.volumetric_strain.to_bits(), y.volumetric_strain.to_bits());
        assert_eq!(x.platen_force.to_bits(), y.platen_force.to_bits());
        assert_eq!(x.iterations, y.iterations);
        assert_eq!(x.dem_steps.to_bits(), y.dem_steps.to_bits());
        assert_eq!(x.residual_history, y.residual_history);
    }
    for d in 0..a.state.u.len() {
        assert_eq!(a.state.u[d].to_bits(), b.state.u[d].to_bits(), "dof {d}");
    }
    assert_eq!(a.state.stress, b.state.stress);
    assert_eq!(a.states, b.states);
    for k in [
        "increments",
        "newton_iterations",
        "cutbacks",
        "rve_updates",
        "dem_steps",
        "peak_deviatoric_stress",
        "localization_onset_axial_strain",
        "band_angle_deg",
    ] {
        assert_eq!(a.summary[k], b.summary[k], "summary {k}");
    }
}

/// Interrupted after a saved increment and resumed: identical to the uninterrupted run.
fn resume_is_identical(preset_name: &str, stop: usize) {
    let text = set(&preset(preset_name), "save_every", "2");
    let full = run::run(&text, &opts(&format!("{preset_name}-full"))).unwrap();
    let mut o = opts(&format!("{preset_name}-resumed"));
    o.stop_after = Some(stop);
    let part = run::run(&text, &o).unwrap();
    assert_eq!(part.summary["status"], "stopped");
    assert_eq!(part.state.increments, stop);
    o.stop_after = None;
    o.resume = true;
    let resumed = run::run(&text, &o).unwrap();
    assert_eq!(resumed.summary["resumed"], true);
    assert_same_run(&full, &resumed);
    // a checkpoint of another scene is refused
    let other = set(&text, "axial_strain", "0.03");
    let e = run::run(&other, &o)
        .err()
        .expect("another scene's checkpoint");
    assert!(
        matches!(
            e,
            biaxial::error::HostError::Checkpoint(
                biaxial::error::CheckpointError::OtherScene { .. }
            )
        ),
        "{e}"
    );
    done(&[
        &format!("{preset_name}-full"),
        &format!("{preset_name}-resumed"),
    ]);
}

#[test]
fn resume_is_identical_elastic() {
    resume_is_identical("elastic", 3);
}

#[test]
fn resume_is_identical_drucker_prager() {
    resume_is_identical("drucker-prager", 5);
}

/// Every built-in preset is a valid scene whose mesh builds, and the seeded variant differs from
/// `fast` only in how the points get their packing.
#[test]
fn presets_parse_and_fast_seeded_is_fast_with_seeded_points() {
    for (name, text) in scene::PRESETS {
        let sc = scene::Scene::from_toml(text).unwrap_or_else(|e| panic!("preset {name}: {e}"));
        solver::Fem::new(&sc).unwrap_or_else(|e| panic!("preset {name}: {e}"));
    }
    let fast = scene::Scene::from_toml(&preset("fast")).unwrap();
    let seeded = scene::Scene::from_toml(&preset("fast-seeded")).unwrap();
    let law = |s: &scene::Scene| s.material["law"].as_table().unwrap().clone();
    let (mut a, b) = (law(&fast), law(&seeded));
    assert_eq!(a["points"].as_str(), Some("identical"));
    assert_eq!(b["points"].as_str(), Some("seeded"));
    a.insert("points".into(), b["points"].clone());
    assert_eq!(a, b);
    assert_eq!(format!("{:?}", fast.solver), format!("{:?}", seeded.solver));
}

fn isotropic_tangent(lambda: f64, mu: f64) -> [f64; 9] {
    let c = lambda + 2.0 * mu;
    [c, lambda, 0.0, lambda, c, 0.0, 0.0, 0.0, mu]
}

fn elastic_fem(nx: usize, ny: usize) -> solver::Fem {
    let text = set(
        &set(&preset("elastic"), "nx", &nx.to_string()),
        "ny",
        &ny.to_string(),
    );
    solver::Fem::new(&scene::Scene::from_toml(&text).unwrap()).unwrap()
}

/// The critical mode of branch switching: for an elastic stiffness it is the least eigenpair
/// of K (Rayleigh quotient = eigenvalue, positive), zero on the constrained dofs, largest
/// component +1, with a partner of the other mirror class; eigenvalues scale with the
/// tangent; a material without shear stiffness is not positive definite; bad input is an error.
#[test]
fn critical_mode_of_the_assembled_stiffness() {
    let f = elastic_fem(4, 6);
    let t = vec![isotropic_tangent(5e7, 4e7); f.n_gps()];
    let m = bifurcation::critical_mode(&f, &t).unwrap();
    assert!(m.eigenvalue > 0.0, "{}", m.eigenvalue);
    for &c in &f.fixed {
        assert_eq!(m.mode[c], 0.0);
    }
    let big = m.mode.iter().cloned().fold(f64::MIN, f64::max);
    assert!((big - 1.0).abs() < 1e-12, "{big}");
    let rayleigh = |v: &[f64]| {
        let kv = f.stiffness(&t).mul(v);
        v.iter().zip(&kv).map(|(a, b)| a * b).sum::<f64>() / v.iter().map(|a| a * a).sum::<f64>()
    };
    assert!((rayleigh(&m.mode) - m.eigenvalue).abs() < 1e-8 * m.eigenvalue);
    // a symmetric material on a symmetric mesh: modes are mirror-symmetric or antisymmetric
    let p = bifurcation::mirror_parity(&f.mesh, &m.mode);
    assert!((p.abs() - 1.0).abs() < 1e-8, "parity {p}");
    let (partner, lp) = m.partner.clone().expect("a mode of the other class");
    let pp = bifurcation::mirror_parity(&f.mesh, &partner);
    assert!((pp + p).abs() < 1e-8, "parities {p} and {pp}");
    assert!(lp >= m.eigenvalue && (rayleigh(&partner) - lp).abs() < 1e-8 * lp);
    // the single-band combination breaks the mirror symmetry
    let single = m.asymmetric();
    assert!(bifurcation::mirror_parity(&f.mesh, &single).abs() < 0.9);
    // scaling
    let t2 = vec![isotropic_tangent(1e8, 8e7); f.n_gps()];
    let m2 = bifurcation::critical_mode(&f, &t2).unwrap();
    assert!((m2.eigenvalue / m.eigenvalue - 2.0).abs() < 1e-9);
    // no shear stiffness and a negative Lamé constant: not positive definite
    let soft = vec![isotropic_tangent(-1e6, 0.0); f.n_gps()];
    assert!(bifurcation::critical_mode(&f, &soft).unwrap().eigenvalue < 0.0);
    // bad input
    assert!(bifurcation::critical_mode(&f, &t[..3]).is_err());
    let mut bad = t.clone();
    bad[5][4] = f64::NAN;
    assert!(bifurcation::critical_mode(&f, &bad).is_err());
}

/// `solver.branch_switch` is validated: finite, non-negative, and only with the probe.
#[test]
fn branch_switch_needs_the_ellipticity_probe() {
    let text = set(&preset("quick"), "line_search", "2\nbranch_switch = 0.3");
    let e = scene::Scene::from_toml(&text).unwrap_err();
    assert!(matches!(e, scene::SceneError::Invalid(_)), "{e:?}");
    assert!(e.to_string().contains("ellipticity_every"), "{e}");
    let ok = set(&text, "ellipticity_every", "2");
    assert!(scene::Scene::from_toml(&ok).is_ok());
    let neg = set(&ok, "branch_switch", "-1");
    assert!(scene::Scene::from_toml(&neg)
        .unwrap_err()
        .to_string()
        .contains("branch_switch"));
    let mode = set(&ok, "branch_switch", "0.3\nbranch_mode = \"sideways\"");
    // an unknown mode is refused by the parser, naming the value
    let e = scene::Scene::from_toml(&mode).unwrap_err();
    assert!(matches!(e, scene::SceneError::Parse(_)), "{e:?}");
    assert!(e.to_string().contains("sideways"), "{e}");
}

#[test]
fn snapshot_and_onset_window_settings_are_validated() {
    let base = preset("quick");
    let with = |extra: &str| set(&base, "save_every", &format!("2\n{extra}"));
    let sc = scene::Scene::from_toml(&with("snapshots = [0.002, 0.005]")).unwrap();
    assert_eq!(sc.output.snapshots, vec![0.002, 0.005]);
    // the default: the paper's stopping point
    assert_eq!(
        scene::Scene::from_toml(&base).unwrap().output.snapshots,
        vec![0.005]
    );
    for bad in [
        "snapshots = [0.005, -0.001]",
        "snapshots = [0.0]",
        "snapshots = [nan]",
    ] {
        let e = scene::Scene::from_toml(&with(bad)).unwrap_err();
        assert!(e.to_string().contains("output.snapshots"), "{bad}: {e}");
    }
    let window = |w: &str| format!("{base}\n[analysis]\nlocalization_window = {w}\n");
    assert_eq!(
        scene::Scene::from_toml(&window("0.0"))
            .unwrap()
            .analysis
            .localization_window,
        0.0
    );
    for bad in ["-1e-3", "inf"] {
        let e = scene::Scene::from_toml(&window(bad)).unwrap_err();
        assert!(e.to_string().contains("localization_window"), "{bad}: {e}");
    }
    // the snapshot bookkeeping: due once, in order, each target once
    let mut t = analysis::Tracker::default();
    assert_eq!(t.due_snapshots(&[0.005, 0.002], 0.001), Vec::<f64>::new());
    assert_eq!(t.due_snapshots(&[0.005, 0.002], 0.006), vec![0.002, 0.005]);
    t.snapshots.push(analysis::Snapshot {
        target: 0.002,
        ..Default::default()
    });
    assert_eq!(t.due_snapshots(&[0.005, 0.002], 0.006), vec![0.005]);
    assert_eq!(analysis::snapshot_tag(0.005), "at_0.50pct");
    let sp = analysis::Spread::of(&[1.0, 2.0, 3.0]);
    assert_eq!((sp.min, sp.mean, sp.max), (1.0, 2.0, 3.0));
    assert!((sp.cov - (2.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-15);
}

/// The band-selection measure: the correlation is scale- and offset-free (a pattern of
/// 1e-6 contrast on a large mean correlates fully with the same pattern at full contrast),
/// changes sign with the pattern, is undefined for a uniform field, and the "fixed from" strain
/// is where the correlation last climbs above the threshold for good.
#[test]
fn band_selection_measures_when_the_final_pattern_appears() {
    let band = [0.0, 1.0, 3.0, 1.0, 0.0, 0.0, 2.0, 0.5];
    let faint: Vec<f64> = band.iter().map(|b| 7e-3 * (1.0 + 1e-6 * b)).collect();
    let r = analysis::correlation(&faint, &band).unwrap();
    assert!((r - 1.0).abs() < 1e-6, "{r}");
    let mirrored: Vec<f64> = band.iter().map(|b| 5.0 - b).collect();
    assert!((analysis::correlation(&mirrored, &band).unwrap() + 1.0).abs() < 1e-12);
    assert_eq!(analysis::correlation(&[2.0; 8], &band), None);
    assert_eq!(analysis::correlation(&band[..4], &band), None);
    // an unrelated pattern: orthogonal to the band's deviation from its mean
    let mean = band.iter().sum::<f64>() / 8.0;
    let dev: Vec<f64> = band.iter().map(|b| b - mean).collect();
    let mut other = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0];
    let proj = other.iter().zip(&dev).map(|(o, d)| o * d).sum::<f64>()
        / dev.iter().map(|d| d * d).sum::<f64>();
    for (o, d) in other.iter_mut().zip(&dev) {
        *o -= proj * d;
    }
    assert!(analysis::correlation(&other, &band).unwrap().abs() < 1e-12);

    // a history: noise, then the band's pattern from 0.3 % on, one dip at 0.4 %
    let mut t = analysis::Tracker::default();
    let hist: [(f64, &[f64]); 5] = [
        (0.001, &other),
        (0.002, &mirrored),
        (0.003, &faint),
        (0.004, &other),
        (0.005, &faint),
    ];
    for (a, eq) in hist {
        t.history.push((a, vec![0.0; 8], eq.to_vec()));
    }
    t.history.push((0.006, vec![0.0; 8], vec![1.0; 8])); // uniform: left out
    let rows = analysis::pattern_correlation(&t, &band);
    assert_eq!(rows.len(), 5);
    assert!(rows[1].1 < -0.99 && rows[2].1 > 0.99 && rows[3].1.abs() < 1e-12);
    let th = analysis::PATTERN_THRESHOLD;
    assert_eq!(analysis::pattern_fixed_from(&rows, th), Some(0.005));
    assert_eq!(analysis::pattern_fixed_from(&rows[..4], th), None);
    assert_eq!(analysis::pattern_fixed_from(&rows[..3], th), Some(0.003));
    assert_eq!(analysis::pattern_fixed_from(&[], th), None);
}

/// A branch-switching kick cannot change a unique solution: with a linear elastic law, the
/// increment started from the critical mode converges to the same displacements as without it
/// (to the iteration tolerance), and the kick is used once.
#[test]
fn branch_switch_kick_vanishes_when_the_solution_is_unique() {
    let text = preset("elastic");
    let sc = scene::Scene::from_toml(&text).unwrap();
    let fem = solver::Fem::new(&sc).unwrap();
    let n = fem.n_gps();
    let solve = |kick: Option<f64>| {
        let b = Box::new(backend::BuiltinElastic::new(n, 1e8, 0.3, [-3e5, -3e5, 0.0]));
        let mut s = solver::Solver::new(&fem, &sc, b).unwrap();
        if let Some(a) = kick {
            let m = bifurcation::kernel_mode(&fem, &s.state.tangent, 0.0, 30).unwrap();
            assert!(
                m.residual < 1e-8,
                "inverse iteration residual {}",
                m.residual
            );
            s.state.perturbation = Some(m.mode.iter().map(|x| a * x).collect());
        }
        let r = s.step(sc.loading.increment).unwrap();
        assert!(s.state.perturbation.is_none());
        (s.state.u.clone(), r.iterations)
    };
    let (u0, it0) = solve(None);
    let (u1, it1) = solve(Some(1e-4));
    assert_eq!(it0, 1);
    // the first iteration carries the kick, the second (exact for a linear law) removes it
    assert_eq!(it1, 2);
    let scale = u0.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    for d in 0..u0.len() {
        assert!(
            (u0[d] - u1[d]).abs() < 1e-8 * scale,
            "dof {d}: {} vs {}",
            u0[d],
            u1[d]
        );
    }
}

/// Drive the onset detector with a synthetic strain history: `n` Gauss points, increments of
/// axial strain `h`, each point's increment `shape(k, axial) · [0.5, −1, 0] · h` plus a noise
/// of fixed amplitude `noise` (in every component, the same whatever `h`, as the DEM noise
/// floor). Returns the onset axial strain and the tracker.
fn drive_onset(
    h: f64,
    total: f64,
    noise: f64,
    window: f64,
    shape: impl Fn(usize, f64) -> f64,
) -> (Option<f64>, analysis::Tracker) {
    let n = 240;
    let mut seed = 12345u64;
    let mut uniform = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let rule = analysis::OnsetRule {
        cov: 0.5,
        persist: 2,
        window,
    };
    let mut t = analysis::Tracker::default();
    let mut strain = vec![[0.0f64; 3]; n];
    let mut axial = 0.0;
    let steps = (total / h).round() as usize;
    for inc in 1..=steps {
        let before = strain.clone();
        for (k, e) in strain.iter_mut().enumerate() {
            let s = shape(k, axial);
            for (c, d) in [0.5, -1.0, 0.0].iter().enumerate() {
                e[c] += s * d * h + noise * uniform();
            }
        }
        let axial_before = axial;
        axial = inc as f64 * h;
        t.feed(&before, &strain, axial_before, axial, inc, rule);
    }
    (t.onset_axial, t)
}

#[test]
fn onset_rule_is_not_fooled_by_small_increments_and_finds_a_persistent_band() {
    let uniform = |_: usize, _: f64| 1.0;
    // A homogeneous response under a noise floor of 3e-6 per increment: with increments of
    // 1e-6 the per-increment CoV is O(1) and the per-increment rule reports an onset at once;
    // over windows of 0.1 % the noise adds up as a random walk and the rule stays silent.
    let (per_increment, _) = drive_onset(1e-6, 5e-3, 3e-6, 0.0, uniform);
    assert!(
        per_increment.is_some_and(|a| a < 1e-4),
        "the per-increment rule should be fooled here: {per_increment:?}"
    );
    let (windowed, t) = drive_onset(1e-6, 5e-3, 3e-6, 1e-3, uniform);
    assert!(windowed.is_none(), "false onset at {windowed:?}");
    assert!(t.onset_strain.is_empty());
    // The same with increments 100 times larger: no onset either way.
    for window in [0.0, 1e-3] {
        let (a, _) = drive_onset(1e-4, 5e-3, 3e-6, window, uniform);
        assert!(a.is_none(), "window {window}: false onset at {a:?}");
    }
    // A band from 1 % on: one point in five takes 5× the deviatoric increment, the rest
    // half of it. With windows of 0.1 % and increments of 2.5e-4 the first window with band
    // strain is (1.0 %, 1.1 %]: the onset is its end, confirmed by the next one, and the strain
    // since the onset is the band's.
    let band = |k: usize, axial: f64| {
        if axial < 0.01 - 1e-12 {
            1.0
        } else if k % 5 == 0 {
            5.0
        } else {
            0.5
        }
    };
    let (onset, t) = drive_onset(2.5e-4, 2e-2, 1e-6, 1e-3, band);
    let onset = onset.expect("the band is found");
    assert!((onset - 0.011).abs() < 1e-9, "onset at {onset}");
    assert_eq!(t.onset_increment, Some(44));
    let f = t.band_field(&vec![[0.0; 3]; 240]);
    assert_eq!(f.len(), 240);
    // the strain at the onset is the state before the band: 1 % of homogeneous compression
    let e0 = output::deviatoric_strain(&t.onset_strain[1]);
    let homogeneous = output::deviatoric_strain(&[0.005, -0.01, 0.0]);
    assert!(
        (e0 / homogeneous - 1.0).abs() < 0.01,
        "{e0} vs {homogeneous}"
    );
}
