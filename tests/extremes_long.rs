//! Stability at the extremes (issue 19), long runs: the short version of
//! `cargo run --release --example long_run -- dem` (10⁶ steps, 400 discs; docs/stability.md).
//! 10⁵ DEM steps on 60 discs through the same code: a quarter undamped at a fixed cell with the
//! energy never rising above its start, shear cycles and a drained biaxial compression to 20 % with the stress
//! bounded and finite.

#[allow(dead_code)]
#[path = "../examples/long_run.rs"]
mod long_run;

#[test]
fn a_hundred_thousand_dem_steps_keep_energy_and_stress_bounded() {
    let r = long_run::dem_long_run(100_000, 60);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert!(r.ok, "{:?}", r.failures);
    assert!(r.steps >= 100_000);
    // Undamped at a fixed cell: kinetic + elastic energy is conserved up to the scheme's
    // ripple, and friction only takes energy out.
    assert!(r.undamped_energy_start > 0.0);
    assert!(
        r.undamped_energy_max <= 1.01 * r.undamped_energy_start,
        "{r:?}"
    );
    assert!(r.undamped_energy_end <= r.undamped_energy_max);
    assert!(r.max_stress_over_p0.is_finite() && r.max_stress_over_p0 < 10.0);
    assert!(r.final_stress.iter().all(|v| v.is_finite()));
    // Still a packing under load at the end, not an exploded gas.
    assert!(r.final_contacts > 30, "{r:?}");
}
