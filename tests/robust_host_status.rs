//! The Rust host (examples/biaxial) acts on the status codes as documented: its status table
//! is the library's, it cuts back on the retryable statuses only, and a DEM run whose
//! increments exceed the RVE's `max_increment` recovers by cutting back
//! (`GM_ERR_INCREMENT_TOO_LARGE`) instead of failing.

use biaxial::testing::*;

use backend::MatError;

#[test]
fn the_host_status_table_is_the_library_one() {
    let lib = grainmat::capi::STATUS_TABLE;
    assert_eq!(ffi::STATUS_TABLE.len(), lib.len());
    for (h, l) in ffi::STATUS_TABLE.iter().zip(lib.iter()) {
        assert_eq!(h.0, l.code);
        assert_eq!(h.1, l.name.to_str().unwrap());
        assert_eq!(h.2, l.retryable, "{}", h.1);
        assert_eq!(ffi::status_name(h.0), h.1);
    }
    assert_eq!(ffi::status_name(99), "GM_UNKNOWN_STATUS");
    let err = |status| MatError {
        status,
        message: String::new(),
    };
    for s in 0..=12 {
        assert_eq!(
            err(s).recoverable(),
            grainmat::capi::gm_status_is_retryable(s) == 1,
            "status {s}"
        );
    }
    // Host bugs are never retried: NaN / repeated points / unknown tangent kind.
    assert!(!err(grainmat::capi::GM_ERR_INVALID_INPUT).recoverable());
    assert!(err(grainmat::capi::GM_ERR_INCREMENT_TOO_LARGE).recoverable());
}

#[test]
fn a_too_large_increment_is_cut_back_by_the_host() {
    // The host's axial increment is 1e-3; the RVE accepts at most 4e-4 per component.
    let text = preset("quick")
        + "\n[material.law.rve.update]\nmax_increment = 4e-4\nsoft_increment = 4e-4\n";
    let mut o = opts("too-large");
    o.stop_after = Some(2);
    let r = run::run(&text, &o).unwrap();
    assert_eq!(r.summary["status"], "stopped", "{}", r.summary);
    assert_eq!(r.state.increments, 2);
    assert!(
        r.summary["cutbacks"].as_u64().unwrap() >= 1,
        "no cut-back: {}",
        r.summary
    );
    // Each converged increment respects the RVE's limit.
    for w in r.rows.windows(2) {
        assert!((w[1].axial_strain - w[0].axial_strain).abs() <= 4e-4 * 1.000001);
    }
    done(&["too-large"]);
}
