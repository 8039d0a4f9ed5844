//! Fixed-seed short runs of the C-boundary fuzz targets (examples/fuzz/targets.rs; the long runs
//! are `cargo run --release --example fuzz -- all 1000000`). Each target runs a few thousand
//! executions; a broken invariant fails the test with the input that broke it (hex), which
//! `targets::scene/load/sequence` replays.

#[path = "../examples/fuzz/targets.rs"]
mod targets;

use std::sync::OnceLock;

fn fixture() -> &'static targets::Fixture {
    struct Shared(targets::Fixture);
    // SAFETY: the fixture's models are immutable gm_model handles, shareable by threads.
    unsafe impl Sync for Shared {}
    // SAFETY: as above.
    unsafe impl Send for Shared {}
    static FX: OnceLock<Shared> = OnceLock::new();
    &FX.get_or_init(|| Shared(targets::Fixture::new())).0
}

fn run(target: &str, seed: u64, execs: u64) -> targets::Stats {
    let mut stats = targets::Stats::default();
    if let Err((msg, input)) = targets::run(target, seed, execs, fixture(), &mut stats) {
        let hex: String = input.iter().map(|b| format!("{b:02x}")).collect();
        panic!(
            "{target}: invariant broken at execution {} (seed {seed}): {msg}\ninput: {hex}",
            stats.execs
        );
    }
    eprintln!("{target}: {stats:?}");
    stats
}

#[test]
fn fuzz_scene_text_fixed_seed() {
    let s = run("scene", 20260, 3000);
    // The mutations reach both outcomes.
    assert!(s.by_status[0] > 100 && s.by_status[2] > 1000, "{s:?}");
}

#[test]
fn fuzz_point_load_fixed_seed() {
    let s = run("load", 20261, 5000);
    assert!(s.by_status[7] > 1000 && s.by_status[0] > 1000, "{s:?}");
}

#[test]
fn fuzz_call_sequences_fixed_seed() {
    let s = run("sequence", 20262, 3000);
    // Hostile increments give both kinds of refusal, and plenty of successes.
    assert!(
        s.by_status[3] > 100 && s.by_status[11] > 100 && s.by_status[0] > 10_000,
        "{s:?}"
    );
}

#[test]
fn fuzz_umat_shim_fixed_seed() {
    let s = run("umat", 20263, 5000);
    assert!(s.by_status[0] > 1000 && s.umat_refused > 500, "{s:?}");
}

/// The driver's byte source and so every run are deterministic (a failure replays from its seed).
#[test]
fn fuzz_driver_is_deterministic() {
    let mut a = targets::Rng::new(7);
    let mut b = targets::Rng::new(7);
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for _ in 0..100 {
        a.bytes(64, &mut x);
        b.bytes(64, &mut y);
        assert_eq!(x, y);
    }
    let s1 = run("sequence", 5, 300);
    let s2 = run("sequence", 5, 300);
    assert_eq!(s1.by_status, s2.by_status);
}
