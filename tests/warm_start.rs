//! Warm start of a `dem_rve` point's repeated updates (`[law.rve.update] warm_start`,
//! `warm_skip`; docs/engine.md, "Warm start"): the contract with commit, revert and save/load,
//! the cost accounting of `dem_steps`, and the warm answer against the cold one.

use grainmat::material::{model_from_text, MaterialPoint, Model};

fn scene(warm_start: f64, warm_skip: f64) -> String {
    format!(
        "[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 150\n\
         [law.rve.update]\nwarm_start = {warm_start}\nwarm_skip = {warm_skip:e}\n"
    )
}

fn model(warm_start: f64, warm_skip: f64) -> Box<dyn Model> {
    model_from_text(&scene(warm_start, warm_skip)).unwrap()
}

fn dem_steps(m: &dyn Model, p: &dyn MaterialPoint) -> f64 {
    let k = m
        .state_names()
        .iter()
        .position(|n| *n == "dem_steps")
        .unwrap();
    p.state()[k]
}

/// A point with one committed increment (so the tests start away from the packing's state).
fn loaded_point(m: &dyn Model) -> Box<dyn MaterialPoint> {
    let mut p = m.init_point(0).unwrap();
    p.update(&[3e-4, -1e-3, 0.0]).unwrap();
    p.commit();
    p
}

fn scaled(d: &[f64; 3], s: f64) -> [f64; 3] {
    [d[0] * s, d[1] * s, d[2] * s]
}

const DE: [f64; 3] = [2.5e-4, -1e-3, 1e-4];

#[test]
fn scene_keys_are_validated() {
    for bad in [
        scene(-0.1, 0.0),
        scene(1.5, 0.0),
        scene(0.5, -1e-6),
        scene(0.5, 1e-2),
    ] {
        let e = model_from_text(&bad).err().expect("refused");
        assert!(e.message.contains("warm_"), "{}", e.message);
    }
    assert!(model_from_text(&scene(0.0, 0.0)).is_ok());
}

#[test]
fn warm_equals_cold_when_the_increment_is_unchanged() {
    let (warm, cold) = (model(0.5, 0.0), model(0.0, 0.0));
    let (mut w, mut c) = (loaded_point(warm.as_ref()), loaded_point(cold.as_ref()));
    let base = dem_steps(warm.as_ref(), w.as_ref());
    assert_eq!(base, dem_steps(cold.as_ref(), c.as_ref()));
    let rc1 = c.update(&DE).unwrap();
    let rc2 = c.update(&DE).unwrap();
    let rw1 = w.update(&DE).unwrap();
    let steps1 = dem_steps(warm.as_ref(), w.as_ref()) - base;
    assert!(steps1 > 0.0);
    let rw2 = w.update(&DE).unwrap();
    // bitwise the cold answer, and the repeat costs no DEM step
    assert_eq!(rw1, rc1);
    assert_eq!(rw2, rc2);
    assert_eq!(rw2, rw1);
    assert_eq!(dem_steps(warm.as_ref(), w.as_ref()) - base, 0.0);
    // every state variable but the step count agrees bitwise
    let names = warm.state_names();
    let k = names.iter().position(|n| *n == "dem_steps").unwrap();
    let (sw, sc) = (w.state(), c.state());
    for i in 0..names.len() {
        if i != k {
            assert_eq!(sw[i], sc[i], "{}", names[i]);
        }
    }
    // committed after the repeat: bitwise the cold commit (payloads differ only in the count)
    w.commit();
    c.commit();
    assert_eq!(w.stress(), c.stress());
    let next = [0.0, -5e-4, 0.0];
    assert_eq!(w.update(&next).unwrap(), c.update(&next).unwrap());
}

#[test]
fn a_change_above_the_threshold_goes_cold() {
    let warm = model(0.1, 0.0);
    let mut w = loaded_point(warm.as_ref());
    let payload = w.save_payload().unwrap();
    w.update(&DE).unwrap();
    // 50 % larger: beyond warm_start = 0.1, so from the committed state
    let big = scaled(&DE, 1.5);
    let r = w.update(&big).unwrap();
    let mut fresh = warm.load_point(&payload).unwrap();
    assert_eq!(r, fresh.update(&big).unwrap());
    assert_eq!(
        dem_steps(warm.as_ref(), w.as_ref()),
        dem_steps(warm.as_ref(), fresh.as_ref())
    );
}

#[test]
fn revert_after_warm_starts_leaves_the_committed_state_bitwise() {
    let warm = model(0.5, 0.0);
    let mut p = loaded_point(warm.as_ref());
    let payload = p.save_payload().unwrap();
    let s0 = p.stress();
    let st0 = p.state();
    let base = dem_steps(warm.as_ref(), p.as_ref());
    let mut warm_stress = Vec::new();
    for s in [1.0, 1.1, 1.15, 1.12] {
        warm_stress.push(p.update(&scaled(&DE, s)).unwrap().stress);
    }
    assert!(dem_steps(warm.as_ref(), p.as_ref()) > base);
    p.revert();
    assert_eq!(p.save_payload().unwrap(), payload);
    assert_eq!(p.stress(), s0);
    assert_eq!(p.state(), st0);
    // after the revert the next update is cold: bitwise a fresh point's from the payload
    let d = scaled(&DE, 1.12);
    let r = p.update(&d).unwrap();
    let mut fresh = warm.load_point(&payload).unwrap();
    assert_eq!(r, fresh.update(&d).unwrap());
    // ... and it is not the warm chain's answer (the warm start did change the path)
    assert_ne!(r.stress, *warm_stress.last().unwrap());
}

#[test]
fn commit_of_a_warm_trial_counts_each_update_once_and_saves_and_loads() {
    let warm = model(0.5, 0.0);
    let mut p = loaded_point(warm.as_ref());
    let names = warm.state_names();
    let at =
        |p: &dyn MaterialPoint, n: &str| p.state()[names.iter().position(|x| *x == n).unwrap()];
    let committed = p.save_payload().unwrap();
    let base = at(p.as_ref(), "dem_steps");
    let strain0 = [
        at(p.as_ref(), "strain_xx"),
        at(p.as_ref(), "strain_yy"),
        at(p.as_ref(), "gamma_xy"),
    ];
    // a host's iterations: each update's cost is state − committed, summed
    let mut host_sum = 0.0;
    let mut chain = Vec::new();
    for s in [1.0, 1.2, 1.25, 1.24] {
        p.update(&scaled(&DE, s)).unwrap();
        let cost = at(p.as_ref(), "dem_steps") - base;
        assert!(cost >= 0.0);
        host_sum += cost;
        chain.push(cost);
    }
    // the warm links are much cheaper than the first (cold) update
    for c in &chain[1..] {
        assert!(*c < 0.5 * chain[0], "{chain:?}");
    }
    // a warm start is the cold update of the difference from the trial: the same chain with
    // a commit after each link and the differences as increments is bitwise the same, and its
    // per-update counts add up to the host's sum
    let mut probe = warm.load_point(&committed).unwrap();
    let mut prev_d = [0.0; 3];
    let mut probe_sum = 0.0;
    let mut prev_count = base;
    let mut last_stress = [0.0; 3];
    for s in [1.0, 1.2, 1.25, 1.24] {
        let d = scaled(&DE, s);
        let diff = [d[0] - prev_d[0], d[1] - prev_d[1], d[2] - prev_d[2]];
        last_stress = probe.update(&diff).unwrap().stress;
        probe.commit();
        let now = at(probe.as_ref(), "dem_steps");
        probe_sum += now - prev_count;
        prev_count = now;
        prev_d = d;
    }
    assert_eq!(last_stress, p.stress());
    assert_eq!(probe_sum, host_sum);
    let last = scaled(&DE, 1.24);
    p.commit();
    // the strain state is the committed strain plus the last increment, exactly
    assert_eq!(at(p.as_ref(), "strain_xx"), strain0[0] + last[0]);
    assert_eq!(at(p.as_ref(), "strain_yy"), strain0[1] + last[1]);
    assert_eq!(at(p.as_ref(), "gamma_xy"), strain0[2] + last[2]);
    // the committed count grew by the last update's steps only
    assert_eq!(at(p.as_ref(), "dem_steps") - base, *chain.last().unwrap());
    // save/load of a committed warm trial: the continuation (cold, then warm) is bitwise
    let bytes = p.save_payload().unwrap();
    let mut q = warm.load_point(&bytes).unwrap();
    assert_eq!(q.state(), p.state());
    for s in [1.0, 1.1] {
        let d = scaled(&DE, s);
        assert_eq!(p.update(&d).unwrap(), q.update(&d).unwrap());
    }
    assert_eq!(p.state(), q.state());
}

#[test]
fn warm_answer_is_within_the_dem_noise_of_the_cold_one() {
    // A Gauss point's Newton iterations: the axial increment fixed, the lateral one corrected
    // toward σxx = −300 kPa. Warm and cold points see the same increments; after each
    // iteration the warm stress is compared with the cold one. The relaxation stops at an
    // unbalanced-force ratio of 1 % (`unbalanced_tolerance`), so a relaxed stress is known to
    // about 1 % of p: that is the DEM noise the warm answer must stay within.
    let (warm, cold) = (model(0.5, 0.0), model(0.0, 0.0));
    let (mut w, mut c) = (warm.init_point(0).unwrap(), cold.init_point(0).unwrap());
    let mut worst: f64 = 0.0;
    let mut devs = Vec::new();
    let (mut warm_steps, mut cold_steps) = (0.0, 0.0);
    for _inc in 0..6 {
        let (bw, bc) = (
            dem_steps(warm.as_ref(), w.as_ref()),
            dem_steps(cold.as_ref(), c.as_ref()),
        );
        let mut de = [0.3e-3, -1e-3, 0.0];
        for _it in 0..5 {
            let rc = c.update(&de).unwrap();
            let rw = w.update(&de).unwrap();
            warm_steps += dem_steps(warm.as_ref(), w.as_ref()) - bw;
            cold_steps += dem_steps(cold.as_ref(), c.as_ref()) - bc;
            let p = -0.5 * (rc.stress[0] + rc.stress[1]);
            let dev = (0..3).fold(0.0f64, |m, k| m.max((rw.stress[k] - rc.stress[k]).abs())) / p;
            worst = worst.max(dev);
            devs.push(dev);
            // the cold answer drives both (the same increments for both points)
            de[0] += 0.7 * (-300e3 - rc.stress[0]) / rc.tangent[0][0];
        }
        // commit both at the cold point's last increment: the warm one then holds a trial of
        // the same increment reached by another path
        w.commit();
        c.commit();
        // restart the warm point from the cold committed state so increments stay comparable
        w = warm.load_point(&c.save_payload().unwrap()).unwrap();
    }
    devs.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = devs[devs.len() / 2];
    eprintln!(
        "warm vs cold: median {median:.2e}, max {worst:.2e} of p; DEM steps {warm_steps} vs {cold_steps}"
    );
    assert!(worst < 0.01, "warm vs cold: max {worst:.4} of p");
    assert!(median < 0.005, "warm vs cold: median {median:.4} of p");
    // and it pays: the warm iterations take far fewer DEM steps
    assert!(
        warm_steps < 0.6 * cold_steps,
        "{warm_steps} vs {cold_steps} DEM steps"
    );
}

#[test]
fn warm_skip_returns_the_trial_without_a_dem_step() {
    let m = model(0.5, 1e-6);
    let mut p = loaded_point(m.as_ref());
    let base = dem_steps(m.as_ref(), p.as_ref());
    let r1 = p.update(&DE).unwrap();
    let st1 = p.state();
    // below warm_skip: no DEM step, the same stress and state (the trial's increment is kept)
    let tiny = [DE[0] + 5e-7, DE[1] - 5e-7, DE[2]];
    let r2 = p.update(&tiny).unwrap();
    assert_eq!(r2.stress, r1.stress);
    assert_eq!(dem_steps(m.as_ref(), p.as_ref()) - base, 0.0);
    let k = m
        .state_names()
        .iter()
        .position(|n| *n == "dem_steps")
        .unwrap();
    let st2 = p.state();
    for i in 0..st1.len() {
        if i != k {
            assert_eq!(st1[i], st2[i]);
        }
    }
    // above it: a warm update that moves the stress
    let more = [DE[0] + 5e-6, DE[1] - 5e-6, DE[2]];
    let r3 = p.update(&more).unwrap();
    assert_ne!(r3.stress, r1.stress);
    assert!(dem_steps(m.as_ref(), p.as_ref()) - base > 0.0);
}

/// The `paper-fast` host preset is `paper-2013` with exactly the cost levers changed, and its
/// material scene (with the warm-start key) is one the plugin accepts.
#[test]
fn paper_fast_preset_is_paper_2013_plus_the_levers() {
    let parse = |t: &str| -> toml::Table { toml::from_str(t).unwrap() };
    let mut reference = parse(include_str!("../examples/biaxial/presets/paper-2013.toml"));
    let fast = parse(include_str!("../examples/biaxial/presets/paper-fast.toml"));
    let set = |t: &mut toml::Table, path: &[&str], v: toml::Value| {
        let mut cur = t;
        for p in &path[..path.len() - 1] {
            cur = cur
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .unwrap();
        }
        cur.insert(path[path.len() - 1].to_string(), v);
    };
    use toml::Value as V;
    set(&mut reference, &["loading", "increment"], V::Float(1e-3));
    set(&mut reference, &["solver", "tolerance"], V::Float(3e-3));
    set(
        &mut reference,
        &["output", "ellipticity_every"],
        V::Integer(0),
    );
    set(
        &mut reference,
        &["material", "law", "rve", "update", "warm_start"],
        V::Float(0.5),
    );
    set(&mut reference, &["title"], fast["title"].clone());
    assert_eq!(reference, fast);
    // the material scene parses and validates (without packing the 2000-disc RVE)
    let material = toml::to_string(fast["material"].as_table().unwrap()).unwrap();
    let scene: grainmat::material::MaterialScene = grainmat::error::parse_scene(&material).unwrap();
    match &scene.law {
        grainmat::material::LawScene::DemRve(p) => {
            p.rve.validate().unwrap();
            assert_eq!(p.rve.update.warm_start, 0.5);
            assert_eq!(p.rve.particles.count, 2000);
        }
        _ => panic!("paper-fast is a dem_rve scene"),
    }
}

/// The three presets of the speed–accuracy front of the paper's problem
/// (docs/results/study.md, "Three presets"): `balanced` is `paper-fast` and `accurate` is
/// `paper-2013`, key for key (only the titles differ); `fast` is the 400-disc variant of the
/// paper's setting.
#[test]
fn balanced_and_accurate_presets_are_paper_fast_and_paper_2013() {
    let parse = |t: &str| -> toml::Table { toml::from_str(t).unwrap() };
    let untitled = |mut t: toml::Table| {
        assert!(t.remove("title").is_some());
        t
    };
    let p = |name: &str| match name {
        "paper-2013" => include_str!("../examples/biaxial/presets/paper-2013.toml"),
        "paper-fast" => include_str!("../examples/biaxial/presets/paper-fast.toml"),
        "balanced" => include_str!("../examples/biaxial/presets/balanced.toml"),
        "accurate" => include_str!("../examples/biaxial/presets/accurate.toml"),
        "fast" => include_str!("../examples/biaxial/presets/fast.toml"),
        _ => unreachable!(),
    };
    assert_eq!(
        untitled(parse(p("balanced"))),
        untitled(parse(p("paper-fast")))
    );
    assert_eq!(
        untitled(parse(p("accurate"))),
        untitled(parse(p("paper-2013")))
    );
    // fast: the paper's setting with 400-disc RVEs and 0.1 % increments
    let fast = untitled(parse(p("fast")));
    let paper = untitled(parse(p("paper-2013")));
    let count = |t: &toml::Table| -> toml::Value {
        t["material"]["law"]["rve"]["particles"].as_table().unwrap()["count"].clone()
    };
    assert_eq!(count(&fast).as_integer(), Some(400));
    assert_eq!(count(&paper).as_integer(), Some(2000));
    assert_eq!(fast["mesh"], paper["mesh"]);
    assert_eq!(fast["boundary"], paper["boundary"]);
    assert_eq!(fast["loading"]["increment"].as_float(), Some(1e-3));
}
