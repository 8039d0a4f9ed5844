//! Homogenized outputs computed only when read (docs/engine.md, "Outputs only when read"): a
//! `dem_rve` update computes the stress and the contact count of its new state (and Eq. 9 in the
//! same pass); fabric, coordination, rattlers and the rest of the state vector wait until the
//! state is read or saved. Checked here against the homogenization as it was computed before
//! (separate passes over the contacts and `net_forces`, written out below from the public
//! API): every value and every saved byte bitwise equal along a strain path with revert,
//! commit, save and load; and the number of full homogenizations an update runs drops to zero.

use grainmat::dem::{Assembly, PhysicsParams, RollingParams};
use grainmat::material::{model_from_text, Model};
use grainmat::math::{
    deviatoric_strain, deviatoric_stress, mean_stress, volumetric_strain, Voigt, Voigt33,
};
use grainmat::rve::homogenize::{
    full_homogenizations, homogenize, homogenize_known_unbalanced, stress_summary,
    stress_summary_and_tangent, unbalanced_ratio, Homogenized,
};
use grainmat::rve::{elastic_tangent, generate, strain_update, RveScene, UpdateSpec};
use serde::Serialize;

const DISCS: usize = 150;

fn rve_scene() -> RveScene {
    let mut s = RveScene::default();
    s.particles.count = DISCS;
    s
}

fn packing() -> Assembly {
    generate(&rve_scene(), &mut |_, _| {}).unwrap().0
}

/// The homogenization as computed before the lazy state: separate passes for the contact
/// statistics, the Love stress and the net forces, rattlers from per-disc neighbour lists.
fn homogenize_before(a: &Assembly) -> Homogenized {
    let n = a.particles.len();
    let (mut ncontacts, mut nsliding) = (0usize, 0usize);
    let mut phi = [0.0f64; 3];
    let (mut fsum, mut overlap) = (0.0, 0.0);
    let mut touching: Vec<(usize, usize)> = Vec::new();
    let mut degree = vec![0u32; n];
    a.for_each_contact(|c| {
        ncontacts += 1;
        if c.sliding {
            nsliding += 1;
        }
        phi[0] += c.n[0] * c.n[0];
        phi[1] += c.n[1] * c.n[1];
        phi[2] += c.n[0] * c.n[1];
        fsum += (c.fn_ * c.fn_ + c.ft * c.ft).sqrt();
        overlap += c.fn_ / c.kn;
        degree[c.i] += 1;
        degree[c.j] += 1;
        touching.push((c.i, c.j));
    });
    let s = a.love_stress_tensor();
    let stress = [s[0], s[3], 0.5 * (s[1] + s[2])];
    let fabric = if ncontacts > 0 {
        phi.map(|v| v / ncontacts as f64)
    } else {
        [0.5, 0.5, 0.0]
    };
    let fd = [
        4.0 * (fabric[0] - 0.5),
        4.0 * (fabric[1] - 0.5),
        4.0 * fabric[2],
    ];
    let fa = (0.5 * (fd[0] * fd[0] + fd[1] * fd[1] + 2.0 * fd[2] * fd[2])).sqrt();
    let mut nb: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &(i, j) in &touching {
        nb[i].push(j);
        nb[j].push(i);
    }
    let mut alive = vec![true; n];
    let mut stack: Vec<usize> = (0..n).filter(|&k| degree[k] < 2).collect();
    while let Some(k) = stack.pop() {
        if !alive[k] {
            continue;
        }
        alive[k] = false;
        for &m in &nb[k] {
            if alive[m] {
                degree[m] -= 1;
                if degree[m] < 2 {
                    stack.push(m);
                }
            }
        }
    }
    let n_alive = alive.iter().filter(|x| **x).count();
    let c_alive = touching
        .iter()
        .filter(|(i, j)| alive[*i] && alive[*j])
        .count();
    let mean_net = a
        .net_forces()
        .iter()
        .map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt())
        .sum::<f64>()
        / n as f64;
    let mean_contact = if ncontacts > 0 {
        fsum / ncontacts as f64
    } else {
        0.0
    };
    let solid = a.particles.solid_area();
    Homogenized {
        stress,
        stress_antisym: 0.5 * (s[1] - s[2]),
        p: mean_stress(&stress),
        q: deviatoric_stress(&stress),
        void_ratio: (a.cell.area() - solid) / solid,
        coordination: 2.0 * ncontacts as f64 / n as f64,
        coordination_nonrattler: if n_alive > 0 {
            2.0 * c_alive as f64 / n_alive as f64
        } else {
            0.0
        },
        rattler_fraction: 1.0 - n_alive as f64 / n as f64,
        fabric,
        fabric_dev: fd,
        fa,
        unbalanced: if mean_contact > 0.0 {
            mean_net / mean_contact
        } else {
            0.0
        },
        kinetic_energy: a.particles.kinetic_energy(),
        contacts: ncontacts,
        sliding_fraction: if ncontacts > 0 {
            nsliding as f64 / ncontacts as f64
        } else {
            0.0
        },
        mean_overlap_ratio: if ncontacts > 0 {
            overlap / ncontacts as f64 / a.particles.mean_radius()
        } else {
            0.0
        },
    }
}

/// Eq. 9 as computed before (its own pass, its own closure).
fn tangent_before(a: &Assembly) -> Voigt33 {
    let mut d = [[0.0f64; 3]; 3];
    let (nu, mu) = (a.contact.nu_c, a.contact.mu());
    let add = |d: &mut Voigt33, k: f64, va: [f64; 2], vb: [f64; 2], br: [f64; 2]| {
        let row = [
            va[0] * br[0],
            va[1] * br[1],
            0.5 * (va[0] * br[1] + va[1] * br[0]),
        ];
        let col = [
            vb[0] * br[0],
            vb[1] * br[1],
            0.5 * (vb[0] * br[1] + vb[1] * br[0]),
        ];
        for i in 0..3 {
            for j in 0..3 {
                d[i][j] += k * row[i] * col[j];
            }
        }
    };
    a.for_each_contact(|c| {
        let n = c.n;
        let t = [-n[1], n[0]];
        if c.sliding {
            let s = if c.ft >= 0.0 { 1.0 } else { -1.0 };
            add(
                &mut d,
                c.kn,
                [n[0] - s * mu * t[0], n[1] - s * mu * t[1]],
                n,
                c.d,
            );
        } else {
            add(&mut d, c.kn, n, n, c.d);
            add(&mut d, nu * c.kn, t, t, c.d);
        }
    });
    let s = 1.0 / (a.cell.area() * a.thickness);
    d.map(|row| row.map(|v| v * s))
}

fn unbalanced_before(a: &Assembly) -> f64 {
    let (mut fsum, mut nc) = (0.0, 0usize);
    a.for_each_contact(|c| {
        fsum += (c.fn_ * c.fn_ + c.ft * c.ft).sqrt();
        nc += 1;
    });
    if nc == 0 {
        return 0.0;
    }
    let mean_net = a
        .net_forces()
        .iter()
        .map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt())
        .sum::<f64>()
        / a.particles.len() as f64;
    mean_net / (fsum / nc as f64)
}

/// Raw bytes of a value's fields (postcard writes every f64 as its 8 bytes): equal bytes are
/// bitwise equal values, signed zeros and NaN payloads included.
fn bytes<T: Serialize>(v: &T) -> Vec<u8> {
    postcard::to_stdvec(v).unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every function of the homogenization against its former computation on the states of a
/// strain path (compression, shear, an extension that opens most contacts), with the optional
/// physics off and with rolling resistance (where the net forces come from `net_forces`).
#[test]
fn homogenization_is_bitwise_the_separate_passes() {
    let spec = UpdateSpec::default();
    let path: [Voigt; 5] = [
        [0.0, -1e-3, 0.0],
        [2e-4, -5e-4, 8e-4],
        [-3e-4, -2e-3, -4e-4],
        [0.0, 0.0, 0.0],
        [6e-3, 6e-3, 0.0],
    ];
    for rolling in [false, true] {
        let mut a = packing();
        if rolling {
            a.set_physics(PhysicsParams {
                rolling: Some(RollingParams {
                    beta: 0.5,
                    eta: 0.3,
                }),
                ..PhysicsParams::default()
            })
            .unwrap();
        }
        let mut states = 0;
        for de in path {
            let out = strain_update(&mut a, &de, 0.0, &spec).unwrap();
            let before = homogenize_before(&a);
            assert!(before.contacts > 0 || de[0] > 0.0);
            assert_eq!(bytes(&homogenize(&a)), bytes(&before), "rolling {rolling}");
            // the relaxation's ratio is the state's, so the net-force sums can be skipped
            assert_eq!(out.unbalanced.to_bits(), before.unbalanced.to_bits());
            assert_eq!(
                unbalanced_ratio(&a).to_bits(),
                unbalanced_before(&a).to_bits()
            );
            assert_eq!(
                bytes(&homogenize_known_unbalanced(&a, out.unbalanced)),
                bytes(&before)
            );
            let s = stress_summary(&a);
            assert_eq!(bits(&s.stress), bits(&before.stress));
            assert_eq!(bits(&s.stress), bits(&a.stress()));
            assert_eq!(s.contacts, before.contacts);
            let t9 = tangent_before(&a);
            assert_eq!(bytes(&elastic_tangent(&a)), bytes(&t9));
            let (s2, t2) = stress_summary_and_tangent(&a);
            assert_eq!(s2, s);
            assert_eq!(bytes(&t2), bytes(&t9));
            states += 1;
        }
        assert_eq!(states, path.len());
    }
}

fn scene(warm_start: f64) -> String {
    format!(
        "[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = {DISCS}\n\
         [law.rve.update]\nwarm_start = {warm_start}\n"
    )
}

/// The state vector the point returned before the lazy state, from the former
/// homogenization of the assembly the update made.
fn state_before(a: &Assembly, strain: &Voigt, steps0: u64) -> Vec<f64> {
    let h = homogenize_before(a);
    vec![
        h.p,
        h.q,
        volumetric_strain(strain),
        deviatoric_strain(strain),
        h.void_ratio,
        h.coordination,
        h.coordination_nonrattler,
        h.fabric[0],
        h.fabric[1],
        h.fabric[2],
        h.fa,
        h.unbalanced,
        (a.steps - steps0) as f64,
        h.contacts as f64,
        h.sliding_fraction,
        h.kinetic_energy,
        h.stress_antisym,
        strain[0],
        strain[1],
        strain[2],
    ]
}

/// The saved payload as written before the lazy state (field order of the former `DemState`).
#[derive(Serialize)]
struct SavedBefore<'a> {
    assembly: &'a Assembly,
    strain: &'a Voigt,
    homog: &'a Homogenized,
    steps0: u64,
}

fn add(a: &Voigt, b: &Voigt) -> Voigt {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// A point driven through updates (iterations of one increment), a revert, commits, a save and
/// a load, against the same assemblies driven with the RVE functions and homogenized as
/// before: stress, tangent, every state variable and the saved bytes bitwise equal, cold and
/// warm-started.
#[test]
fn lazy_state_is_bitwise_the_eager_one_through_revert_commit_save_load() {
    let spec = UpdateSpec::default();
    for warm in [0.0, 0.5] {
        let m = model_from_text(&scene(warm)).unwrap();
        let mut p = m.init_point(0).unwrap();
        // the reference: the committed assembly, its strain, the creation step count
        let mut committed = packing();
        let steps0 = committed.steps;
        let mut strain: Voigt = [0.0; 3];
        assert_eq!(
            bits(&p.state()),
            bits(&state_before(&committed, &strain, steps0))
        );

        // one increment, three iterations: cold from the committed state, or warm from the
        // previous iterate (the increments differ by less than half the increment)
        let iterations: [Voigt; 3] = [
            [3e-4, -1e-3, 0.0],
            [2.6e-4, -1e-3, 5e-5],
            [2.7e-4, -1e-3, 4e-5],
        ];
        let mut trial = committed.clone();
        let mut prev: Option<Voigt> = None;
        let mut trial_steps0: u64;
        for de in iterations {
            let r = p.update(&de).unwrap();
            match prev {
                Some(d0) if warm > 0.0 => {
                    let diff = [de[0] - d0[0], de[1] - d0[1], de[2] - d0[2]];
                    // dem_steps counts the committed steps plus this update's
                    trial_steps0 = trial.steps - (committed.steps - steps0);
                    strain_update(&mut trial, &diff, 0.0, &spec).unwrap();
                }
                _ => {
                    trial = committed.clone();
                    trial_steps0 = steps0;
                    strain_update(&mut trial, &de, 0.0, &spec).unwrap();
                }
            }
            prev = Some(de);
            let expect = state_before(&trial, &add(&strain, &de), trial_steps0);
            assert_eq!(bits(&r.stress), bits(&homogenize_before(&trial).stress));
            assert_eq!(bytes(&r.tangent), bytes(&tangent_before(&trial)));
            assert_eq!(bits(&p.state()), bits(&expect), "warm {warm}, {de:?}");
            assert_eq!(bits(&p.stress()), bits(&homogenize_before(&trial).stress));
        }
        // revert: the committed state, bitwise
        p.revert();
        assert_eq!(
            bits(&p.state()),
            bits(&state_before(&committed, &strain, steps0))
        );

        // an update and a commit (cold: no pending trial after the revert)
        let de: Voigt = [1e-4, -1.5e-3, 2e-4];
        p.update(&de).unwrap();
        strain_update(&mut committed, &de, 0.0, &spec).unwrap();
        strain = add(&strain, &de);
        p.commit();
        assert_eq!(
            bits(&p.state()),
            bits(&state_before(&committed, &strain, steps0))
        );

        // a save writes the bytes it wrote before (the full homogenization included)
        let h = homogenize_before(&committed);
        let expect = bytes(&SavedBefore {
            assembly: &committed,
            strain: &strain,
            homog: &h,
            steps0,
        });
        let saved = p.save_payload().unwrap();
        assert_eq!(saved, expect);
        // ... also when the state was not read before the save
        let de2: Voigt = [0.0, -1e-3, 0.0];
        p.update(&de2).unwrap();
        p.commit();
        strain_update(&mut committed, &de2, 0.0, &spec).unwrap();
        strain = add(&strain, &de2);
        let h = homogenize_before(&committed);
        let saved = p.save_payload().unwrap();
        assert_eq!(
            saved,
            bytes(&SavedBefore {
                assembly: &committed,
                strain: &strain,
                homog: &h,
                steps0,
            })
        );

        // a loaded point goes on bitwise as the original
        let mut q = m.load_point(&saved).unwrap();
        assert_eq!(bits(&q.state()), bits(&p.state()));
        let de3: Voigt = [-2e-4, -1e-3, 0.0];
        let (rp, rq) = (p.update(&de3).unwrap(), q.update(&de3).unwrap());
        assert_eq!(rp, rq);
        assert_eq!(bits(&q.state()), bits(&p.state()));
        strain_update(&mut committed, &de3, 0.0, &spec).unwrap();
        assert_eq!(
            bits(&q.state()),
            bits(&state_before(&committed, &add(&strain, &de3), steps0))
        );
        assert_eq!(
            q.save_payload().unwrap(),
            saved,
            "a save holds the committed state"
        );
    }
}

/// What an update computes: no full homogenization (a thread-local counter), one on the first
/// read of a new state, none on repeated reads, commits, saves of a read state or reverts.
#[test]
fn updates_run_no_full_homogenization_until_the_state_is_read() {
    let m: Box<dyn Model> = model_from_text(&scene(0.0)).unwrap();
    let mut p = m.init_point(0).unwrap();
    let names = m.state_names();
    let k_fa = names.iter().position(|n| *n == "Fa").unwrap();
    let c0 = full_homogenizations();
    for s in 1..=5 {
        let r = p.update(&[0.0, -2e-4 * s as f64, 0.0]).unwrap();
        assert!(r.stress[1] < 0.0);
        let _ = p.stress();
    }
    // before: one full homogenization per update (5); now none
    assert_eq!(full_homogenizations() - c0, 0);
    let fa = p.state()[k_fa];
    assert!(fa > 0.0 && fa < 1.0);
    assert_eq!(full_homogenizations() - c0, 1);
    let again = p.state();
    assert_eq!(again[k_fa].to_bits(), fa.to_bits());
    p.commit();
    let _ = p.state();
    let _ = p.save_payload().unwrap();
    assert_eq!(
        full_homogenizations() - c0,
        1,
        "the committed trial keeps its read state"
    );
    p.update(&[0.0, -1e-3, 0.0]).unwrap();
    p.revert();
    let _ = p.state();
    assert_eq!(full_homogenizations() - c0, 1);
    // the other tangent kinds need no full homogenization either
    for kind in [
        grainmat::material::TangentKind::Secant,
        grainmat::material::TangentKind::Consistent,
    ] {
        p.update_with(&[0.0, -1e-3, 0.0], kind).unwrap();
    }
    assert_eq!(full_homogenizations() - c0, 1);
    // a save of an unread committed state computes it once
    p.commit();
    let _ = p.save_payload().unwrap();
    let _ = p.save_payload().unwrap();
    assert_eq!(full_homogenizations() - c0, 2);
}

/// The cost of the homogenization's parts in DEM steps of the same RVE (the paper's 2000-disc
/// dense packing after a 0.1 % compression, one thread): a measurement, not a test (timings are
/// never asserted). Run on demand, quiet machine preferred (each figure is the fastest of 30
/// batches of 10 calls, the one least disturbed by other jobs):
/// `cargo test --release --test lazy_homogenization -- --ignored --nocapture cost`
#[test]
#[ignore]
fn cost_of_the_homogenization_in_dem_steps() {
    use std::time::Instant;
    let mut scene = RveScene::default();
    scene.particles.count = 2000;
    let mut a = generate(&scene, &mut |_, _| {}).unwrap().0;
    a.threads = 1;
    let out = strain_update(&mut a, &[0.0, -1e-3, 0.0], 0.0, &UpdateSpec::default()).unwrap();
    let ub = out.unbalanced;
    let mut b = a.clone();
    let h = b.cell.h;
    type Job<'a> = Box<dyn FnMut() + 'a>;
    let jobs: Vec<(&str, Job)> = vec![
        ("DEM step", Box::new(|| b.step(&h).unwrap())),
        (
            "homogenize, before",
            Box::new(|| {
                std::hint::black_box(homogenize_before(&a));
            }),
        ),
        (
            "homogenize",
            Box::new(|| {
                std::hint::black_box(homogenize(&a));
            }),
        ),
        (
            "homogenize_known_unbalanced",
            Box::new(|| {
                std::hint::black_box(homogenize_known_unbalanced(&a, ub));
            }),
        ),
        (
            "Eq. 9 tangent, before",
            Box::new(|| {
                std::hint::black_box(tangent_before(&a));
            }),
        ),
        (
            "stress_summary",
            Box::new(|| {
                std::hint::black_box(stress_summary(&a));
            }),
        ),
        (
            "stress_summary_and_tangent",
            Box::new(|| {
                std::hint::black_box(stress_summary_and_tangent(&a));
            }),
        ),
        (
            "unbalanced_ratio, before",
            Box::new(|| {
                std::hint::black_box(unbalanced_before(&a));
            }),
        ),
        (
            "unbalanced_ratio",
            Box::new(|| {
                std::hint::black_box(unbalanced_ratio(&a));
            }),
        ),
    ];
    let mut jobs = jobs;
    let mut best = vec![f64::INFINITY; jobs.len()];
    for _ in 0..30 {
        for (k, (_, f)) in jobs.iter_mut().enumerate() {
            let t = Instant::now();
            for _ in 0..10 {
                f();
            }
            best[k] = best[k].min(t.elapsed().as_secs_f64() / 10.0);
        }
    }
    println!(
        "2000 discs, {} pairs in the Verlet list, {} contacts",
        a.pair_count(),
        a.contact_count()
    );
    println!("| computation | µs | DEM steps |\n|---|---:|---:|");
    for (k, (name, _)) in jobs.iter().enumerate() {
        println!(
            "| {name} | {:.1} | {:.2} |",
            best[k] * 1e6,
            best[k] / best[0]
        );
    }
}

/// `gm_state_value` (one variable through the C ABI) is bitwise `gm_state`'s entry for every
/// index and both states; reading `dem_steps`, `contacts` or a strain that way runs no full
/// homogenization; an index past the end is refused with nothing written.
#[test]
fn one_state_value_through_the_c_abi_is_bitwise_and_needs_no_full_homogenization() {
    use grainmat::capi::*;
    let text = std::ffi::CString::new(scene(0.0)).unwrap();
    let (mut m, mut p) = (std::ptr::null_mut(), std::ptr::null_mut());
    let (mut s, mut t, mut r) = ([0.0; 3], [0.0; 9], 0.0);
    let mut n = 0usize;
    // SAFETY: NUL-terminated scene, local out-pointers and buffers throughout; handles freed once.
    unsafe {
        assert_eq!(gm_model_new(text.as_ptr(), &mut m), GM_OK);
        assert_eq!(gm_init_point(m, 0, &mut p), GM_OK);
        assert_eq!(gm_model_state_count(m, &mut n), GM_OK);
        let value = |i: usize| {
            let mut v = f64::NAN;
            assert_eq!(gm_state_value(p, i, &mut v), GM_OK);
            v
        };
        let names = model_from_text(&scene(0.0)).unwrap().state_names();
        let cheap = [
            "eps_v",
            "eps_q",
            "dem_steps",
            "contacts",
            "strain_xx",
            "strain_yy",
            "gamma_xy",
        ];
        for step in 0..3 {
            let de = [1e-4, -3e-4 * (step + 1) as f64, 2e-5];
            assert_eq!(
                gm_update(p, de.as_ptr(), s.as_mut_ptr(), t.as_mut_ptr(), &mut r),
                GM_OK
            );
            let c0 = full_homogenizations();
            for (i, name) in names.iter().enumerate().filter(|(_, n)| cheap.contains(n)) {
                let v = value(i);
                assert!(v.is_finite(), "{name}");
            }
            assert_eq!(
                full_homogenizations(),
                c0,
                "a cheap variable ran the full read-out"
            );
            let mut all = vec![0.0; n];
            assert_eq!(gm_state(p, all.as_mut_ptr(), n, &mut n), GM_OK);
            for (i, name) in names.iter().enumerate() {
                assert_eq!(value(i).to_bits(), all[i].to_bits(), "{name}, trial {step}");
            }
            if step == 1 {
                assert_eq!(gm_revert(p), GM_OK);
            } else {
                assert_eq!(gm_commit(p), GM_OK);
            }
            assert_eq!(gm_state(p, all.as_mut_ptr(), n, &mut n), GM_OK);
            for (i, name) in names.iter().enumerate() {
                assert_eq!(
                    value(i).to_bits(),
                    all[i].to_bits(),
                    "{name}, committed {step}"
                );
            }
        }
        let mut v = 7.0;
        assert_eq!(gm_state_value(p, n, &mut v), GM_ERR_INVALID_INPUT);
        assert_eq!(v, 7.0);
        assert_eq!(
            gm_state_value(p, 0, std::ptr::null_mut()),
            GM_ERR_NULL_ARGUMENT
        );
        gm_point_free(p);
        gm_model_free(m);
    }
}
