//! Cost of the optional contact physics, and "off costs nothing" against today's engine.
//!
//! Part 1 (in process): DEM steps/s of one packing under a slow biaxial-like compression, with
//! each optional part on (rolling, viscous, cohesion, all), with all off, and with the physics
//! kernel's loop running with all parts off, in interleaved
//! rounds; the cost of `homogenize` (stress, fabric, coordination with rattlers, ...) per call
//! beside it.
//!
//! Part 2 (through the C ABI, `--baseline LIB`): the same `dem_rve` scene with no physics run
//! on this build's `libgrainmat.so` (`--current LIB`, default `target/release/libgrainmat.so`)
//! and on a baseline library built from the engine before the optional physics, both loaded
//! with `dlopen` into this one process and run in alternation on the same increments (each
//! increment on both, which one goes first alternating from increment to increment). Prints
//! each one's DEM steps/s, the median over rounds of their ratio, the median and quartiles of
//! the per-increment time ratios, and checks the two give bitwise the same states.
//!
//! `--only LIB` runs one round of part 2 on one library and nothing else, for an instruction
//! count with callgrind (see [`only`]).
//!
//! Run (build the baseline once from the commit before the physics, e.g. with `git archive`
//! into /tmp/gm-base and `cargo build --release --lib` there):
//! `cargo build --release --lib && cargo run --release --example physics_bench -- \
//!    --baseline /tmp/gm-base/target/release/libgrainmat.so`

use grainmat::dem::{Assembly, CohesionParams, PhysicsParams, RollingParams, ViscousParams};
use grainmat::math::Mat2;
use grainmat::rve::{generate, homogenize, RveScene};
use std::ffi::{c_char, c_void, CString};
use std::time::Instant;

/// Steps/s of the optional contact physics against everything off, and (with `--baseline`) this
/// library against another through the C ABI, paired per increment.
#[derive(clap::Parser)]
#[command(name = "physics_bench")]
struct Args {
    /// Discs of the RVE.
    #[arg(long, default_value_t = 1000)]
    count: usize,
    /// DEM steps per run (part 1).
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    /// Interleaved rounds (medians are taken over them).
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Library to compare this one with (part 2; skipped without it).
    #[arg(long)]
    baseline: Option<String>,
    /// The library measured against the baseline.
    #[arg(long, default_value = "target/release/libgrainmat.so")]
    current: String,
    /// Only run part 2's increments on this library, once (for an instruction count).
    #[arg(long)]
    only: Option<String>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// Steps/s of `steps` steps of compression along y (1e-5 per step) from `a`.
fn run_steps(a: &Assembly, steps: usize) -> f64 {
    let mut a = a.clone();
    let rate = Mat2::new(1.0, 0.0, 0.0, 1.0 - 1e-5);
    let mut h = a.cell.h;
    let t = Instant::now();
    for _ in 0..steps {
        h = rate * h;
        a.step(&h).unwrap();
    }
    steps as f64 / t.elapsed().as_secs_f64()
}

fn variants() -> Vec<(&'static str, PhysicsParams)> {
    let rolling = Some(RollingParams {
        beta: 1.0,
        eta: 0.3,
    });
    let viscous = Some(ViscousParams {
        normal: 0.1,
        shear: 0.1,
    });
    let cohesion = Some(CohesionParams {
        normal_strength: 2e5,
        shear_strength: 2e5,
    });
    vec![
        ("off", PhysicsParams::default()),
        (
            "rolling",
            PhysicsParams {
                rolling: rolling.clone(),
                ..Default::default()
            },
        ),
        (
            "viscous",
            PhysicsParams {
                viscous: viscous.clone(),
                ..Default::default()
            },
        ),
        (
            "cohesion",
            PhysicsParams {
                cohesion: cohesion.clone(),
                ..Default::default()
            },
        ),
        (
            "all three",
            PhysicsParams {
                rolling,
                viscous,
                cohesion,
            },
        ),
    ]
}

type ModelNew = unsafe extern "C" fn(*const c_char, *mut *mut c_void) -> u32;
type InitPoint = unsafe extern "C" fn(*const c_void, u64, *mut *mut c_void) -> u32;
type Update = unsafe extern "C" fn(*mut c_void, *const f64, *mut f64, *mut f64, *mut f64) -> u32;
type Commit = unsafe extern "C" fn(*mut c_void) -> u32;
type State = unsafe extern "C" fn(*const c_void, *mut f64, usize, *mut usize) -> u32;

/// The few C-ABI entry points the comparison needs, from one dlopen'ed library.
struct Lib {
    model_new: ModelNew,
    init_point: InitPoint,
    update: Update,
    commit: Commit,
    state: State,
}

impl Lib {
    fn open(path: &str) -> Lib {
        let c = CString::new(path).unwrap();
        // SAFETY: a NUL-terminated path; RTLD_LOCAL keeps the two libraries' symbols apart.
        let h = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL) };
        assert!(!h.is_null(), "cannot dlopen {path}");
        let sym = |name: &str| {
            let n = CString::new(name).unwrap();
            // SAFETY: `h` is a live handle and `n` NUL-terminated.
            let p = unsafe { libc::dlsym(h, n.as_ptr()) };
            assert!(!p.is_null(), "{path} has no {name}");
            p
        };
        // SAFETY: the symbols have these signatures (include/grainmat.h).
        unsafe {
            Lib {
                model_new: std::mem::transmute::<*mut c_void, ModelNew>(sym("gm_model_new")),
                init_point: std::mem::transmute::<*mut c_void, InitPoint>(sym("gm_init_point")),
                update: std::mem::transmute::<*mut c_void, Update>(sym("gm_update")),
                commit: std::mem::transmute::<*mut c_void, Commit>(sym("gm_commit")),
                state: std::mem::transmute::<*mut c_void, State>(sym("gm_state")),
            }
        }
    }

    fn point(&self, scene: &str) -> *mut c_void {
        let s = CString::new(scene).unwrap();
        let (mut m, mut p) = (std::ptr::null_mut(), std::ptr::null_mut());
        // SAFETY: valid pointers; the model lives as long as the process (not freed).
        unsafe {
            assert_eq!((self.model_new)(s.as_ptr(), &mut m), 0, "gm_model_new");
            assert_eq!((self.init_point)(m, 0, &mut p), 0, "gm_init_point");
        }
        p
    }

    /// DEM steps taken so far and the state vector.
    fn state(&self, p: *mut c_void) -> (f64, Vec<f64>) {
        let mut st = vec![0.0; 64];
        let mut n = 0usize;
        // SAFETY: `p` is a live point; the buffer has the length passed.
        unsafe { (self.state)(p, st.as_mut_ptr(), st.len(), &mut n) };
        st.truncate(n);
        (st[12], st)
    }

    /// Apply one increment (update + commit); returns its wall time (s).
    fn increment(&self, p: *mut c_void, inc: &[f64; 3]) -> f64 {
        let (mut s, mut d, mut r) = ([0.0; 3], [0.0; 9], 0.0);
        let t = Instant::now();
        // SAFETY: `p` is a live point; the buffers have the sizes the header asks for.
        unsafe {
            assert_eq!(
                (self.update)(p, inc.as_ptr(), s.as_mut_ptr(), d.as_mut_ptr(), &mut r),
                0
            );
            assert_eq!((self.commit)(p), 0);
        }
        t.elapsed().as_secs_f64()
    }
}

/// The `dem_rve` scene of part 2 (no physics, one thread).
fn abi_scene(count: usize) -> String {
    format!("threads = 1\n[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = {count}\n")
}

/// Increments of a biaxial-like path, 1e-4 each (10 DEM steps plus relaxation); the path goes
/// on from round to round, the same for both libraries.
fn abi_increments() -> Vec<[f64; 3]> {
    (0..60)
        .map(|k| [3e-5, -1e-4, 1e-5 * (k % 3) as f64])
        .collect()
}

/// `--only LIB`: one round of part 2's increments on one library, nothing else (for an
/// instruction count: `valgrind --tool=callgrind --collect-atstart=no
/// --toggle-collect=gm_update --toggle-collect=gm_commit` counts only the increments; divide
/// by the DEM steps printed).
fn only(lib: &str, count: usize) {
    let l = Lib::open(lib);
    let p = l.point(&abi_scene(count));
    let (n0, _) = l.state(p);
    let incs = abi_increments();
    for inc in &incs {
        l.increment(p, inc);
    }
    let (n1, st) = l.state(p);
    let hash = st.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, x| {
        (h ^ x.to_bits()).wrapping_mul(0x100_0000_01b3)
    });
    println!(
        "{lib}: {count} discs, {} increments, {} DEM steps; state hash {hash:016x}",
        incs.len(),
        n1 - n0
    );
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let (count, steps, rounds) = (args.count, args.steps, args.rounds);
    if let Some(lib) = &args.only {
        only(lib, count);
        return;
    }
    println!(
        "# physics_bench: {count} discs, {steps} steps per run, {rounds} interleaved rounds, median"
    );
    let mut scene = RveScene::default();
    scene.particles.count = count;
    let (base, _) = generate(&scene, &mut |_, _| {}).unwrap();
    let vs = variants();
    let mut vs = vs;
    let mut packs: Vec<Assembly> = vs
        .iter()
        .map(|(_, p)| {
            let mut a = base.clone();
            a.set_physics(p.clone()).unwrap();
            a
        })
        .collect();
    // The physics kernel's loop with every part off (the same law as the plain kernel,
    // bitwise): what leaving the vectorised kernel costs by itself.
    let mut general = base.clone();
    general.use_general_physics_loop();
    packs.push(general);
    vs.push(("physics loop, all off", PhysicsParams::default()));
    let mut rates = vec![Vec::new(); vs.len()];
    let mut homog = Vec::new();
    for _ in 0..rounds {
        for (k, a) in packs.iter().enumerate() {
            rates[k].push(run_steps(a, steps));
        }
        let t = Instant::now();
        for _ in 0..20 {
            std::hint::black_box(homogenize(&base));
        }
        homog.push(t.elapsed().as_secs_f64() / 20.0);
    }
    let off = median(rates[0].clone());
    println!("| physics | steps/s | relative to off |\n|---|---|---|");
    for (k, (name, _)) in vs.iter().enumerate() {
        let r = median(rates[k].clone());
        println!("| {name} | {r:.0} | {:.3} |", r / off);
    }
    let h = median(homog);
    println!(
        "homogenize (stress, fabric, coordination with rattlers, ...): {:.1} µs per call = {:.1} DEM steps",
        1e6 * h,
        h * off
    );

    let Some(baseline) = args.baseline else {
        println!("(no --baseline LIB: today's engine vs this one skipped)");
        return;
    };
    let current = args.current;
    let (old, new) = (Lib::open(&baseline), Lib::open(&current));
    let scene = abi_scene(count);
    let (po, pn) = (old.point(&scene), new.point(&scene));
    let incs = abi_increments();
    // Each increment is run on both libraries one after the other (which one goes first
    // alternates from increment to increment), so both see the same load; per round, the ratio
    // of the summed times, and over all increments the median of the per-increment ratios (the
    // more robust figure on a loaded machine: a burst of load hits one increment pair).
    let (mut ro, mut rn) = (Vec::new(), Vec::new());
    let mut per_inc = Vec::new();
    for _ in 0..rounds {
        let ((no0, _), (nn0, _)) = (old.state(po), new.state(pn));
        let (mut so, mut sn) = (0.0, 0.0);
        for (k, inc) in incs.iter().enumerate() {
            let (to, tn) = if k % 2 == 0 {
                let o = old.increment(po, inc);
                (o, new.increment(pn, inc))
            } else {
                let n = new.increment(pn, inc);
                (old.increment(po, inc), n)
            };
            so += to;
            sn += tn;
            per_inc.push(to / tn);
        }
        let ((no, sto), (nn, stn)) = (old.state(po), new.state(pn));
        let (no, nn) = (no - no0, nn - nn0);
        assert_eq!(no, nn, "different DEM step counts");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&sto),
            bits(&stn),
            "states differ: off is not today's engine"
        );
        ro.push(no / so);
        rn.push(nn / sn);
    }
    let ratios: Vec<f64> = ro.iter().zip(&rn).map(|(o, n)| n / o).collect();
    let (lo, hi) = ratios
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), r| (l.min(*r), h.max(*r)));
    let (mo, mn) = (median(ro), median(rn));
    per_inc.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let q = |f: f64| per_inc[((per_inc.len() - 1) as f64 * f).round() as usize];
    println!(
        "C ABI, no physics, {count} discs, {} increments of 1e-4 per round: today's engine {mo:.0} steps/s, \
         this one {mn:.0} steps/s; this / today per round: median {:.3} (range {lo:.3}–{hi:.3}); \
         per increment: median {:.3} (quartiles {:.3}–{:.3}); states bitwise equal",
        incs.len(),
        median(ratios.clone()),
        q(0.5),
        q(0.25),
        q(0.75)
    );
}
