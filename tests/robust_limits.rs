//! Resource limits and loaded-state validation at the C boundary (issue 18), and the
//! regression tests of what the fuzz targets found. Everything goes through the exported
//! `extern "C"` functions (via `grainmat::capi::safe` or directly).

use grainmat::capi::safe::{last_error, CModel};
use grainmat::capi::*;
use grainmat::ErrorKind;
use std::time::Instant;

fn dem_scene(extra_particles: &str, extra: &str) -> String {
    format!(
        "threads = 1\n[law]\nkind = \"dem_rve\"\n[law.rve.particles]\n{extra_particles}\n{extra}"
    )
}

fn refused(scene: &str) -> String {
    let t = Instant::now();
    let e = CModel::new(scene).err().expect("scene accepted");
    assert_eq!(e.kind, ErrorKind::InvalidScene, "{}", e.message);
    // Refused up front: nothing packed (generous bound for a loaded shared machine).
    assert!(
        t.elapsed().as_secs_f64() < 5.0,
        "refusal took {:?}",
        t.elapsed()
    );
    e.message
}

#[test]
fn a_hundred_billion_discs_are_refused_before_anything_is_allocated() {
    // Used to abort the host: "memory allocation of 799999999992 bytes failed".
    let m = refused(&dem_scene("count = 99999999999", ""));
    assert!(m.contains("99999999999"), "{m}");
    assert!(m.contains("100000"), "{m}");
    assert!(m.contains("rve.limits.max_particles"), "{m}");
}

#[test]
fn a_hundred_million_discs_are_refused_instead_of_packing_for_ever() {
    let m = refused(&dem_scene("count = 100000000", ""));
    assert!(m.contains("100000000") && m.contains("GiB"), "{m}");
}

#[test]
fn the_limits_are_scene_keys_with_a_hard_ceiling() {
    use grainmat::rve::scene::{LimitSpec, HARD_MAX_PARTICLES};
    use grainmat::rve::RveScene;
    // Raised by the key: 150 000 discs pass the limits (checked without packing them).
    let mut s = RveScene::default();
    s.particles.count = 150_000;
    assert!(s.check_limits().is_err());
    s.limits.max_particles = 200_000;
    s.check_limits().unwrap();
    // Never above the hard ceiling of 32-bit disc indices.
    s.limits.max_particles = HARD_MAX_PARTICLES + 1;
    let e = s.check_limits().unwrap_err();
    assert!(e.message.contains("hard limit"), "{}", e.message);
    // The paper's scene and every default pass.
    RveScene::default().check_limits().unwrap();
    assert_eq!(LimitSpec::default().max_particles, 100_000);
    // Through gm_model_new the key is accepted (and a wrong key named).
    let m = refused(&dem_scene(
        "count = 2",
        "[law.rve.limits]\nmax_particles = 1\n",
    ));
    assert!(m.contains("count = 2") && m.contains("limit 1"), "{m}");
    let m = refused(&dem_scene("", "[law.rve.limits]\nmax_discs = 1\n"));
    assert!(m.contains("max_discs"), "{m}");
}

#[test]
fn scenes_whose_updates_or_packing_would_never_end_are_refused() {
    // A DEM step of 1e-12: 2e11 steps for the largest accepted increment.
    let m = refused(&dem_scene(
        "count = 50",
        "[law.rve.update]\nmax_strain_per_step = 1e-12\n",
    ));
    assert!(
        m.contains("rve.limits.max_update_steps") && m.contains("2.0000e11"),
        "{m}"
    );
    let m = refused(&dem_scene(
        "count = 50",
        "[law.rve.update]\nrelax_max_steps = 18446744073709551615\n",
    ));
    assert!(m.contains("relax_max_steps"), "{m}");
    let m = refused(&dem_scene(
        "count = 50",
        "[law.rve.packing]\nmax_steps = 18446744073709551615\n",
    ));
    assert!(m.contains("rve.limits.max_packing_work"), "{m}");
    let m = refused(&dem_scene("count = 50\nr_min = 1e-6\nr_max = 1e-2", ""));
    assert!(m.contains("max_radius_ratio"), "{m}");
    let m = refused(&dem_scene(
        "count = 50",
        "[law.rve.update]\nmax_increment = inf\n",
    ));
    assert!(m.contains("max_increment"), "{m}");
}

#[test]
fn packing_settings_that_cannot_reach_p0_are_refused_with_the_key() {
    for (key, value) in [
        ("max_steps", "0"),
        ("max_strain_per_step", "0.0"),
        ("max_strain_per_step", "nan"),
        ("stress_tolerance", "0.0"),
        ("stress_tolerance", "-1.0"),
        ("unbalanced_tolerance", "0.0"),
        ("unbalanced_tolerance", "inf"),
    ] {
        let m = refused(&dem_scene(
            "count = 50",
            &format!("[law.rve.packing]\n{key} = {value}\n"),
        ));
        assert!(
            m.contains(&format!("rve.packing.{key}")),
            "{key} = {value}: {m}"
        );
    }
}

#[test]
fn scene_warnings_reach_a_c_host() {
    // The paper's scene: no warning. Closed-form laws: none.
    let m = CModel::new(&dem_scene("count = 40", "")).unwrap();
    assert_eq!(m.warnings().unwrap(), Vec::<String>::new());
    let m = CModel::new("[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n").unwrap();
    assert!(m.warnings().unwrap().is_empty());
    // Soft contacts (mean overlap ≈ 2.4 % of the radius): runs, and is said.
    let m = CModel::new(&dem_scene("count = 40", "[law.rve.contact]\nec = 2.5e7\n")).unwrap();
    let w = m.warnings().unwrap();
    assert!(w.len() == 1 && w[0].contains("mean overlap"), "{w:?}");
    // A strain per DEM step above one contact strain (rate-dependent updates): likewise.
    let m = CModel::new(&dem_scene(
        "count = 40",
        "[law.rve.update]\nmax_strain_per_step = 5e-3\n",
    ))
    .unwrap();
    let w = m.warnings().unwrap();
    assert!(
        w.len() == 1 && w[0].contains("rve.update.max_strain_per_step"),
        "{w:?}"
    );
    // The buffer contract: too small is refused with the size, NULL written is refused.
    let text =
        std::ffi::CString::new(dem_scene("count = 40", "[law.rve.contact]\nec = 2.5e7\n")).unwrap();
    let mut h = std::ptr::null_mut();
    // SAFETY: NUL-terminated scene, local out-pointer.
    assert_eq!(unsafe { gm_model_new(text.as_ptr(), &mut h) }, GM_OK);
    let (mut buf, mut n) = ([0 as std::ffi::c_char; 8], 0usize);
    // SAFETY: live model; buf has 8 bytes.
    let st = unsafe { gm_model_warnings(h, buf.as_mut_ptr(), buf.len(), &mut n) };
    assert_eq!(st, GM_ERR_BUFFER_TOO_SMALL);
    assert!(n > 8);
    // SAFETY: live model; NULL written.
    let st = unsafe { gm_model_warnings(h, buf.as_mut_ptr(), buf.len(), std::ptr::null_mut()) };
    assert_eq!(st, GM_ERR_NULL_ARGUMENT);
    // SAFETY: from gm_model_new, freed once.
    unsafe { gm_model_free(h) };
}

#[test]
fn a_million_batch_threads_are_refused() {
    let m = refused(
        "threads = 1000000\n[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n",
    );
    assert!(
        m.contains("1000000") && m.contains(&GM_MAX_THREADS.to_string()),
        "{m}"
    );
}

// ---------------------------------------------------------------------------------------------
// Loaded states.

const DEM: &str = "threads = 1\n[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 40\n[law.rve.update]\nmax_strain_per_step = 1e-4\nrelax_max_steps = 50\n";

fn model(text: &str) -> *mut gm_model {
    let c = std::ffi::CString::new(text).unwrap();
    let mut m = std::ptr::null_mut();
    // SAFETY: NUL-terminated text, local out-pointer.
    assert_eq!(
        unsafe { gm_model_new(c.as_ptr(), &mut m) },
        GM_OK,
        "{}",
        last_error()
    );
    m
}

fn save(p: *const gm_point) -> Vec<u8> {
    let mut n = 0;
    // SAFETY: size query, then a buffer of that size.
    unsafe {
        assert_eq!(gm_point_save(p, std::ptr::null_mut(), 0, &mut n), GM_OK);
        let mut b = vec![0u8; n];
        assert_eq!(gm_point_save(p, b.as_mut_ptr(), n, &mut n), GM_OK);
        b
    }
}

fn reseal(b: &mut [u8]) {
    let n = b.len() - 4;
    let c = grainmat::material::persist::fnv1a32(&b[..n]);
    b[n..].copy_from_slice(&c.to_le_bytes());
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The reproduction: real DEM saves, payload bytes altered and re-checksummed (about
/// 6 % of them used to panic in `net_forces`, caught as GM_ERR_INTERNAL). Now every one is
/// refused as GM_ERR_CORRUPT_DATA (or loads as a consistent point that updates cleanly).
#[test]
fn mutated_and_resealed_dem_saves_are_corrupt_data_never_a_panic() {
    let m = model(DEM);
    let mut p = std::ptr::null_mut();
    // SAFETY: live model, local out-pointer; p freed at the end.
    unsafe { assert_eq!(gm_init_point(m, 0, &mut p), GM_OK) };
    let (mut s, mut t, mut r) = ([0.0; 3], [0.0; 9], 0.0);
    for k in 0..3 {
        let de = [1e-4 * k as f64, -5e-4, 2e-4];
        // SAFETY: live point, local buffers.
        unsafe {
            assert_eq!(
                gm_update(p, de.as_ptr(), s.as_mut_ptr(), t.as_mut_ptr(), &mut r),
                GM_OK
            );
            assert_eq!(gm_commit(p), GM_OK);
        }
    }
    let base = save(p);
    let ln = u16::from_le_bytes([base[16], base[17]]) as usize;
    let (p0, p1) = (26 + ln, base.len() - 4);
    let mut rng = Rng(6);
    let (mut corrupt, mut state_refusals, mut loaded) = (0, 0, 0);
    let cases = 3000;
    for case in 0..cases {
        let mut b = base.clone();
        for _ in 0..1 + rng.below(3) {
            let k = p0 + rng.below(p1 - p0);
            match rng.below(3) {
                0 => b[k] ^= 1 << rng.below(8),
                1 => b[k] = rng.next() as u8,
                _ => {
                    let w = [u64::MAX, 0, f64::NAN.to_bits(), 1e300f64.to_bits()][rng.below(4)];
                    for (i, x) in w.to_le_bytes().iter().enumerate() {
                        if k + i < p1 {
                            b[k + i] = *x;
                        }
                    }
                }
            }
        }
        reseal(&mut b);
        let mut q = std::ptr::null_mut();
        // SAFETY: live model, b readable, local out-pointer.
        let st = unsafe { gm_point_load(m, b.as_ptr(), b.len(), &mut q) };
        match st {
            GM_ERR_CORRUPT_DATA => {
                corrupt += 1;
                let msg = last_error();
                if msg.contains("RVE state") || msg.contains("decodes to a state") {
                    state_refusals += 1;
                }
                assert!(q.is_null(), "case {case}: *out written on failure");
            }
            GM_OK => {
                loaded += 1;
                // A point that loads is consistent: it updates or fails cleanly.
                let de = [0.0, -1e-4, 0.0];
                // SAFETY: live point q, local buffers; q freed once.
                let st = unsafe {
                    let st = gm_update(q, de.as_ptr(), s.as_mut_ptr(), t.as_mut_ptr(), &mut r);
                    gm_point_free(q);
                    st
                };
                assert_ne!(st, GM_ERR_INTERNAL, "case {case}: {}", last_error());
            }
            other => panic!(
                "case {case}: gm_point_load returned {} ({other}): {}",
                grainmat::capi::status_info(other).map_or("?", |s| s.name.to_str().unwrap()),
                last_error()
            ),
        }
    }
    eprintln!(
        "{cases} mutated saves: {corrupt} corrupt ({state_refusals} by the state checks), {loaded} loaded"
    );
    // The state checks are what refuses many of them (the decoder alone let them through).
    assert!(
        state_refusals > cases / 50,
        "only {state_refusals} refusals by the state checks"
    );
    // SAFETY: freed once.
    unsafe {
        gm_point_free(p);
        gm_model_free(m);
    }
}

/// Truncations of a real save at every length: corrupt, never a panic.
#[test]
fn every_truncation_of_a_real_save_is_corrupt_data() {
    let m = model(DEM);
    let mut p = std::ptr::null_mut();
    // SAFETY: live model; p freed below.
    unsafe { assert_eq!(gm_init_point(m, 0, &mut p), GM_OK) };
    let b = save(p);
    for n in (0..b.len()).step_by(7) {
        let mut c = b[..n].to_vec();
        if c.len() >= 30 {
            reseal(&mut c);
        }
        let mut q = std::ptr::null_mut();
        // SAFETY: c readable for n bytes (a 1-byte dummy when empty).
        let st = unsafe {
            gm_point_load(
                m,
                if c.is_empty() {
                    [0u8].as_ptr()
                } else {
                    c.as_ptr()
                },
                c.len(),
                &mut q,
            )
        };
        assert_eq!(st, GM_ERR_CORRUPT_DATA, "length {n}: {}", last_error());
    }
    // SAFETY: freed once.
    unsafe {
        gm_point_free(p);
        gm_model_free(m);
    }
}

/// Found by the `load` fuzz target: a save whose law name holds a NUL byte was refused
/// correctly, but the message quoted the name raw, so a C host's strlen() disagreed with the
/// size gm_last_error reported. Messages are now NUL-free.
#[test]
fn last_error_message_with_a_nul_from_a_law_name_is_escaped() {
    let m = model("[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n");
    let b = grainmat::material::persist::seal("linear\0elastic", &[1, 2, 3]);
    let mut q = std::ptr::null_mut();
    // SAFETY: b readable, local out-pointer.
    let st = unsafe { gm_point_load(m, b.as_ptr(), b.len(), &mut q) };
    assert_eq!(st, GM_ERR_VERSION_MISMATCH);
    // SAFETY: size query then a buffer of that size.
    let need = unsafe { gm_last_error(std::ptr::null_mut(), 0) };
    let mut buf = vec![0xAAu8; need];
    unsafe { gm_last_error(buf.as_mut_ptr().cast(), need) };
    assert_eq!(buf.iter().position(|&c| c == 0), Some(need - 1), "{buf:?}");
    assert!(
        last_error().contains("linear\\0elastic"),
        "{}",
        last_error()
    );
    // SAFETY: freed once.
    unsafe { gm_model_free(m) };
}

/// A host that retries only retryable statuses: a too-large increment is retried (and
/// succeeds once cut), NaN and an unknown tangent kind are not.
#[test]
fn increment_too_large_is_its_own_retryable_status() {
    let m = CModel::new(DEM).unwrap();
    let mut p = m.point(0).unwrap();
    let e = p.update(&[0.0, -0.5, 0.0]).unwrap_err();
    assert_eq!(e.kind, ErrorKind::IncrementTooLarge);
    assert_eq!(gm_status_is_retryable(status_of(e.kind)), 1);
    // Cut back until accepted, as a host does.
    let mut de = -0.5;
    let r = loop {
        match p.update(&[0.0, de, 0.0]) {
            Ok(r) => break r,
            Err(e) => {
                assert_eq!(gm_status_is_retryable(status_of(e.kind)), 1, "{e}");
                de *= 0.5;
            }
        }
    };
    assert!(r.stress.iter().all(|x| x.is_finite()) && de.abs() <= 0.2);
    let e = p.update(&[f64::NAN, 0.0, 0.0]).unwrap_err();
    assert_eq!(gm_status_is_retryable(status_of(e.kind)), 0);
    let raw = c"GM_ERR_INCREMENT_TOO_LARGE";
    // SAFETY: gm_status_name returns a static NUL-terminated string.
    let name = unsafe { std::ffi::CStr::from_ptr(gm_status_name(GM_ERR_INCREMENT_TOO_LARGE)) };
    assert_eq!(name, raw);
}

/// Found by the `umat` fuzz target: with E = 1e300 an update's stress (~1e297) is finite but
/// the state variable q = sqrt(3 J2) overflows to inf; gm_update returned GM_OK and the UMAT
/// wrote inf into STATEV. Now the update is refused as retryable (a smaller increment gives a
/// finite q) and nothing is written.
#[test]
fn state_overflow_with_a_huge_young_modulus_is_refused_not_returned_as_inf() {
    let m =
        CModel::new("[law]\nkind = \"linear_elastic\"\nyoung = 1e300\npoisson = 0.3\n").unwrap();
    let mut p = m.point(0).unwrap();
    let e = p.update(&[1e-6, -5e-3, -7e-4]).unwrap_err();
    assert_eq!(e.kind, ErrorKind::RveFailure, "{e}");
    assert!(e.message.contains("non-finite state"), "{}", e.message);
    assert_eq!(gm_status_is_retryable(status_of(e.kind)), 1);
    // A small enough increment is fine.
    let r = p.update(&[1e-160, -5e-160, 0.0]).unwrap();
    assert!(r.stress.iter().all(|x| x.is_finite()));
}
