//! Fuzz targets of grainmat's C boundary, shared by the long-run driver (`cargo run --release
//! --example fuzz`) and the fixed-seed smoke test (`tests/fuzz_capi.rs`).
//!
//! Each target is a function of a byte string, decoded into choices with `arbitrary`'s
//! `Unstructured` (the input format of cargo-fuzz / libFuzzer and AFL, so the same targets can be
//! driven by a coverage-guided fuzzer where a nightly toolchain is available). On stable the
//! driver feeds them seeded random bytes. A target returns `Err(description)` when an
//! invariant is broken:
//!
//! - no call returns `GM_ERR_INTERNAL` (a caught panic is a bug), no call crashes or aborts;
//! - a failing call writes no output (outputs are pre-filled with a sentinel bit pattern and
//!   checked bitwise), except `*written` where documented and a batch's `each` / succeeding points;
//! - a failing call leaves the committed state bitwise unchanged (`gm_point_save` before and after);
//! - every output of a `GM_OK` call is finite, step ratios in (0, 1];
//! - the same call twice gives bitwise the same outputs;
//! - `gm_last_error` is NUL-terminated for any buffer length and writes nothing past it.
#![allow(dead_code)]

use arbitrary::Unstructured;
use grainmat::capi::umat::{gm_umat, gm_umat_reset};
use grainmat::capi::*;
use std::ffi::{c_char, CString};

/// Bit pattern written into outputs before a call (a NaN no law produces).
const SENTINEL: u64 = 0x7ff8_dead_beef_0001;

fn sentinel() -> f64 {
    f64::from_bits(SENTINEL)
}

fn untouched(v: &[f64]) -> bool {
    v.iter().all(|x| x.to_bits() == SENTINEL)
}

/// A closed-form elastic scene.
pub const ELASTIC: &str = "[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n";
/// A Drucker–Prager scene (plastic at moderate strains).
pub const DRUCKER_PRAGER: &str = "tangent = \"consistent\"\n[law]\nkind = \"drucker_prager\"\nyoung = 1e8\npoisson = 0.3\nfriction_angle = 30.0\ndilation_angle = 10.0\ncohesion = 1e4\n";
/// A tiny DEM RVE (24 discs, cheap steps), identical points.
pub const DEM: &str = "threads = 1\n[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 24\n[law.rve.packing]\nmax_steps = 200000\n[law.rve.update]\nmax_strain_per_step = 1e-3\nrelax_max_steps = 20\n";
/// The same with seeded points (`gm_model_new` packs nothing).
pub const DEM_SEEDED: &str = "[law]\nkind = \"dem_rve\"\npoints = \"seeded\"\n[law.rve.particles]\ncount = 30\nr_min = 1e-3\nr_max = 2e-3\n[law.rve.contact]\nec = 1e9\n[law.rve.update]\nmax_increment = 0.1\n";
/// JSON versions.
pub const ELASTIC_JSON: &str =
    r#"{"threads": 2, "law": {"kind": "linear_elastic", "young": 1e8, "poisson": 0.3}}"#;
pub const DEM_JSON: &str = r#"{"law": {"kind": "dem_rve", "points": "seeded", "rve": {"particles": {"count": 50}, "packing": {"p0": 2e5, "seed": 3}}}}"#;

/// Seeds of the scene target.
pub const SCENES: [&str; 6] = [
    ELASTIC,
    DRUCKER_PRAGER,
    DEM,
    DEM_SEEDED,
    ELASTIC_JSON,
    DEM_JSON,
];

/// Tokens the scene mutator inserts (hostile numbers, structure, keys).
const TOKENS: [&str; 40] = [
    "99999999999",
    "100000000",
    "18446744073709551615",
    "-9223372036854775808",
    "1e308",
    "-1e308",
    "1e-320",
    "4.9e-324",
    "-0.0",
    "0",
    "-1",
    "nan",
    "inf",
    "-inf",
    "1e9",
    "true",
    "\"dense\"",
    "\"loose\"",
    "\"seeded\"",
    "\"identical\"",
    "[",
    "]",
    "{",
    "}",
    "=",
    ",",
    "\n",
    "\"",
    ":",
    "count = ",
    "max_steps = ",
    "threads = ",
    "[law.rve.limits]\n",
    "max_particles = ",
    "max_update_steps = ",
    "relax_max_steps = ",
    "max_strain_per_step = ",
    "packing_file = \"/nonexistent\"\n",
    "own_packing = [0, 1]\n",
    "\u{00e9}\u{fffd}",
];

/// Numbers of the increment palette (tiny to huge, signed zeros, denormals, non-finite).
const HOSTILE: [f64; 22] = [
    0.0,
    -0.0,
    5e-324,
    -2.2e-308,
    1e-300,
    1e-12,
    1e-8,
    -1e-6,
    1e-5,
    -3e-4,
    1e-3,
    -5e-3,
    0.02,
    -0.05,
    0.15,
    0.25,
    -0.9,
    1.5,
    f64::MAX,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
];

type R<T> = Result<T, String>;

fn check_not_internal(st: gm_status, what: &str) -> R<()> {
    if st == GM_ERR_INTERNAL {
        return Err(format!(
            "{what} returned GM_ERR_INTERNAL: {}",
            safe::last_error()
        ));
    }
    if status_info(st).is_none() {
        return Err(format!("{what} returned the unknown status {st}"));
    }
    Ok(())
}

/// After a failing call: the message is non-empty and `gm_last_error` honours any length.
fn check_error_message(u: &mut Unstructured, what: &str) -> R<()> {
    // SAFETY: NULL/0 is a size query.
    let need = unsafe { gm_last_error(std::ptr::null_mut(), 0) };
    if need < 2 {
        return Err(format!("{what} failed with an empty message"));
    }
    check_last_error_lengths(u)
}

/// `gm_last_error` into buffers of random lengths with guard bytes behind them.
fn check_last_error_lengths(u: &mut Unstructured) -> R<()> {
    // SAFETY: NULL/0 is a size query.
    let need = unsafe { gm_last_error(std::ptr::null_mut(), 0) };
    let len = match u.int_in_range(0..=3u8).unwrap_or(0) {
        0 => 0,
        1 => 1,
        2 => need,
        _ => u.int_in_range(0..=need + 8).unwrap_or(need),
    };
    let mut buf = vec![0xAAu8; len + 16];
    // SAFETY: buf has len + 16 >= len bytes.
    let got = unsafe { gm_last_error(buf.as_mut_ptr().cast::<c_char>(), len) };
    if got != need {
        return Err(format!(
            "gm_last_error returned {got} then {need} for the same message"
        ));
    }
    if len > 0 {
        let n = (need - 1).min(len - 1);
        if buf[n] != 0 {
            return Err(format!("gm_last_error({len}) not NUL-terminated at {n}"));
        }
        if buf[..n].contains(&0) {
            return Err("gm_last_error wrote a NUL inside the message".into());
        }
    }
    if buf[len..].iter().any(|&b| b != 0xAA) {
        return Err(format!("gm_last_error({len}) wrote past the buffer"));
    }
    Ok(())
}

fn mutate_text(u: &mut Unstructured, text: &mut Vec<u8>) -> arbitrary::Result<()> {
    let at = |u: &mut Unstructured, len: usize| u.int_in_range(0..=len);
    match u.int_in_range(0..=6u8)? {
        0 if !text.is_empty() => {
            let k = at(u, text.len() - 1)?;
            text[k] ^= 1 << u.int_in_range(0..=7u8)?;
        }
        1 if !text.is_empty() => {
            let a = at(u, text.len() - 1)?;
            let b = (a + u.int_in_range(1..=16usize)?).min(text.len());
            text.drain(a..b);
        }
        2 | 3 => {
            let k = at(u, text.len())?;
            let t = u.choose(&TOKENS)?;
            text.splice(k..k, t.bytes());
        }
        4 => {
            // Replace the first number after a random point with a hostile token.
            let k = at(u, text.len())?;
            if let Some(s) = text[k..].iter().position(|c| c.is_ascii_digit()) {
                let s = k + s;
                let e = text[s..]
                    .iter()
                    .position(|c| !(c.is_ascii_alphanumeric() || *c == b'.' || *c == b'-'))
                    .map_or(text.len(), |e| s + e);
                let t = u.choose(&TOKENS[..15])?;
                text.splice(s..e, t.bytes());
            }
        }
        5 => {
            let k = at(u, text.len())?;
            let n = u.int_in_range(1..=8usize)?;
            let bytes: Vec<u8> = (0..n).map(|_| u.arbitrary::<u8>().unwrap_or(0)).collect();
            text.splice(k..k, bytes);
        }
        _ => {
            // Duplicate a line (repeated keys and tables).
            let lines: Vec<&[u8]> = text.split(|&c| c == b'\n').collect();
            if !lines.is_empty() {
                let l = lines[at(u, lines.len() - 1)?].to_vec();
                let k = at(u, text.len())?;
                text.splice(k..k, l.into_iter().chain([b'\n']));
            }
        }
    }
    Ok(())
}

/// Would `gm_model_new` pack discs for longer than a fuzz execution may take? Then only the
/// parse and the validation it starts with are run (the regression tests call `gm_model_new`
/// itself on huge scenes).
fn packs_for_long(text: &str) -> bool {
    use grainmat::material::{dem_rve::PointMode, LawScene, MaterialScene};
    match grainmat::error::parse_scene::<MaterialScene>(text) {
        Ok(MaterialScene {
            law: LawScene::DemRve(p),
            ..
        }) => {
            let packs = p.points == PointMode::Identical && p.packing_file.is_none()
                || !p.own_packing.is_empty();
            packs && (p.rve.particles.count > 40 || p.rve.packing.max_steps > 300_000)
        }
        _ => false,
    }
}

/// Statistics of a run.
#[derive(Default, Debug, Clone)]
pub struct Stats {
    pub execs: u64,
    /// Calls made through the C ABI, by returned status.
    pub by_status: [u64; 12],
    /// Scene target: texts only validated (their packing would be too long).
    pub validated_only: u64,
    /// UMAT target: calls refused (PNEWDT cut, outputs untouched).
    pub umat_refused: u64,
}

impl Stats {
    fn count(&mut self, st: gm_status) {
        if let Some(c) = self.by_status.get_mut(st as usize) {
            *c += 1;
        }
    }
}

/// Target 1: scene text (random mutations of valid TOML and JSON scenes) into `gm_model_new`.
pub fn scene(stats: &mut Stats, data: &[u8]) -> R<()> {
    let mut u = Unstructured::new(data);
    let Ok(seed) = u.choose(&SCENES) else {
        return Ok(());
    };
    let mut text = seed.as_bytes().to_vec();
    let n = u.int_in_range(0..=6u8).unwrap_or(0);
    for _ in 0..n {
        if mutate_text(&mut u, &mut text).is_err() {
            break;
        }
    }
    // C sees the text up to its first NUL.
    if let Some(z) = text.iter().position(|&c| c == 0) {
        text.truncate(z);
    }
    if packs_for_long(&String::from_utf8_lossy(&text)) {
        stats.validated_only += 1;
        let t = String::from_utf8_lossy(&text);
        if let Ok(grainmat::material::MaterialScene {
            law: grainmat::material::LawScene::DemRve(p),
            ..
        }) = grainmat::error::parse_scene(&t)
        {
            let _ = p.rve.validate();
        }
        return Ok(());
    }
    let c = CString::new(text).expect("NULs removed");
    let sentinel_ptr = 0x10 as *mut gm_model;
    let mut out = sentinel_ptr;
    // SAFETY: NUL-terminated text, local out-pointer.
    let st = unsafe { gm_model_new(c.as_ptr(), &mut out) };
    stats.count(st);
    check_not_internal(st, "gm_model_new")?;
    if st != GM_OK {
        if out != sentinel_ptr {
            return Err("gm_model_new failed but wrote *out".into());
        }
        return check_error_message(&mut u, "gm_model_new");
    }
    let mut count = usize::MAX;
    // SAFETY: out is a live model; count a local.
    let st = unsafe { gm_model_state_count(out, &mut count) };
    // SAFETY: out came from gm_model_new and is freed once.
    let law = unsafe { gm_model_law(out) };
    unsafe { gm_model_free(out) };
    if st != GM_OK || count == usize::MAX || law.is_null() {
        return Err("a model from gm_model_new does not answer gm_model_state_count/law".into());
    }
    Ok(())
}

/// Models and real saves shared by the executions of the state targets.
pub struct Fixture {
    pub models: Vec<(&'static str, *mut gm_model)>,
    /// (model index, real save) — committed states after a few loading steps.
    pub saves: Vec<(usize, Vec<u8>)>,
}

impl Drop for Fixture {
    fn drop(&mut self) {
        for &(_, m) in &self.models {
            // SAFETY: each model came from gm_model_new and is freed once.
            unsafe { gm_model_free(m) };
        }
    }
}

fn save(p: *const gm_point) -> Vec<u8> {
    let mut n = 0;
    // SAFETY: size query on a live point.
    let st = unsafe { gm_point_save(p, std::ptr::null_mut(), 0, &mut n) };
    assert_eq!(st, GM_OK);
    let mut b = vec![0u8; n];
    // SAFETY: b holds n bytes.
    let st = unsafe { gm_point_save(p, b.as_mut_ptr(), n, &mut n) };
    assert_eq!(st, GM_OK);
    b
}

fn update(p: *mut gm_point, de: &[f64; 3]) -> (gm_status, [f64; 3], [f64; 9], f64) {
    let (mut s, mut t, mut r) = ([sentinel(); 3], [sentinel(); 9], sentinel());
    // SAFETY: live point, local buffers of the documented sizes.
    let st = unsafe { gm_update(p, de.as_ptr(), s.as_mut_ptr(), t.as_mut_ptr(), &mut r) };
    (st, s, t, r)
}

impl Fixture {
    /// Elastic, Drucker–Prager and the small DEM model, with saves of each after loading.
    pub fn new() -> Self {
        let mut models = Vec::new();
        for (name, text) in [
            ("linear_elastic", ELASTIC),
            ("drucker_prager", DRUCKER_PRAGER),
            ("dem_rve", DEM),
        ] {
            let c = CString::new(text).unwrap();
            let mut m = std::ptr::null_mut();
            // SAFETY: NUL-terminated text, local out-pointer.
            let st = unsafe { gm_model_new(c.as_ptr(), &mut m) };
            assert_eq!(st, GM_OK, "{name}: {}", safe::last_error());
            models.push((name, m));
        }
        let mut saves = Vec::new();
        for (k, &(_, m)) in models.iter().enumerate() {
            let mut p = std::ptr::null_mut();
            // SAFETY: live model, local out-pointer.
            assert_eq!(unsafe { gm_init_point(m, k as u64, &mut p) }, GM_OK);
            saves.push((k, save(p)));
            for step in 0..3 {
                let de = [2e-4 * step as f64, -1e-3, 3e-4];
                let (st, ..) = update(p, &de);
                assert_eq!(st, GM_OK, "{}", safe::last_error());
                // SAFETY: live point.
                assert_eq!(unsafe { gm_commit(p) }, GM_OK);
                saves.push((k, save(p)));
            }
            // SAFETY: freed once.
            unsafe { gm_point_free(p) };
        }
        Self { models, saves }
    }
}

impl Default for Fixture {
    fn default() -> Self {
        Self::new()
    }
}

/// Re-seal a (mutated) envelope: recompute the checksum over all but the last 4 bytes.
pub fn reseal(b: &mut [u8]) {
    if b.len() >= 4 {
        let n = b.len() - 4;
        let c = grainmat::material::persist::fnv1a32(&b[..n]);
        b[n..].copy_from_slice(&c.to_le_bytes());
    }
}

/// Offset of the payload in an envelope (see `persist`), if the header is intact.
fn payload_at(b: &[u8]) -> Option<(usize, usize)> {
    let ln = u16::from_le_bytes(b.get(16..18)?.try_into().ok()?) as usize;
    let at = 18 + ln;
    let n = u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?) as usize;
    Some((at + 8, n))
}

/// A mutation of a real save: flips, overwrites with interesting words, insertions,
/// deletions, truncations; usually re-checksummed so that the payload is decoded.
pub fn mutate_save(u: &mut Unstructured, base: &[u8]) -> arbitrary::Result<Vec<u8>> {
    let mut b = base.to_vec();
    let (p0, pn) = payload_at(&b).unwrap_or((0, b.len()));
    let n_mut = u.int_in_range(1..=4u8)?;
    for _ in 0..n_mut {
        let pick = |u: &mut Unstructured, b: &[u8]| -> arbitrary::Result<usize> {
            // Mostly inside the payload.
            if u.ratio(7, 8)? && pn > 0 && p0 + pn <= b.len() {
                Ok(p0 + u.int_in_range(0..=pn - 1)?)
            } else {
                u.int_in_range(0..=b.len().saturating_sub(1))
            }
        };
        if b.is_empty() {
            break;
        }
        match u.int_in_range(0..=5u8)? {
            0 => {
                let k = pick(u, &b)?;
                b[k] ^= 1 << u.int_in_range(0..=7u8)?;
            }
            1 => {
                let k = pick(u, &b)?;
                b[k] = u.arbitrary()?;
            }
            2 => {
                // An interesting 8-byte word (f64 or length) over the payload.
                let k = pick(u, &b)?;
                let w: u64 = *u.choose(&[
                    0,
                    1,
                    u64::MAX,
                    u32::MAX as u64,
                    f64::NAN.to_bits(),
                    f64::INFINITY.to_bits(),
                    (-0.0f64).to_bits(),
                    5e-324f64.to_bits(),
                    1e300f64.to_bits(),
                    (-1.0f64).to_bits(),
                ])?;
                for (i, byte) in w.to_le_bytes().iter().enumerate() {
                    if let Some(x) = b.get_mut(k + i) {
                        *x = *byte;
                    }
                }
            }
            3 => {
                // Postcard varints: a large length prefix.
                let k = pick(u, &b)?;
                let ins: &[u8] =
                    u.choose(&[&[0xff, 0xff, 0xff, 0x0f][..], &[0x80][..], &[0][..]])?;
                b.splice(k..k, ins.iter().copied());
                fix_len(&mut b, p0, ins.len() as i64);
            }
            4 => {
                let k = pick(u, &b)?;
                let e = (k + u.int_in_range(1..=24usize)?).min(b.len());
                let d = (e - k) as i64;
                b.drain(k..e);
                fix_len(&mut b, p0, -d);
            }
            _ => {
                let n = u.int_in_range(0..=b.len())?;
                b.truncate(n);
            }
        }
    }
    if u.ratio(3, 4)? {
        reseal(&mut b);
    }
    Ok(b)
}

/// Keep the envelope's payload length in step with an insertion/deletion (when it is intact).
fn fix_len(b: &mut [u8], p0: usize, delta: i64) {
    if p0 >= 8 && p0 <= b.len() {
        let at = p0 - 8;
        if let Ok(w) = <[u8; 8]>::try_from(&b[at..p0]) {
            let n = (u64::from_le_bytes(w) as i64 + delta).max(0) as u64;
            b[at..p0].copy_from_slice(&n.to_le_bytes());
        }
    }
}

/// Target 2: `gm_point_load` of mutated and truncated real saves.
pub fn load(fx: &Fixture, stats: &mut Stats, data: &[u8]) -> R<()> {
    let mut u = Unstructured::new(data);
    let Ok((mk, base)) = u.choose(&fx.saves) else {
        return Ok(());
    };
    let Ok(buf) = mutate_save(&mut u, base) else {
        return Ok(());
    };
    // Mostly the save's own model; sometimes another law.
    let model_k = if u.ratio(7, 8).unwrap_or(true) {
        *mk
    } else {
        u.int_in_range(0..=fx.models.len() - 1).unwrap_or(0)
    };
    let (law, m) = fx.models[model_k];
    let sentinel_ptr = 0x10 as *mut gm_point;
    let mut out = sentinel_ptr;
    // Never a NULL data pointer (len may be 0).
    let ptr = if buf.is_empty() {
        [0u8; 1].as_ptr()
    } else {
        buf.as_ptr()
    };
    // SAFETY: live model; ptr valid for buf.len() bytes; local out-pointer.
    let st = unsafe { gm_point_load(m, ptr, buf.len(), &mut out) };
    stats.count(st);
    check_not_internal(st, &format!("gm_point_load ({law})"))?;
    if st != GM_OK {
        if out != sentinel_ptr {
            return Err("gm_point_load failed but wrote *out".into());
        }
        if !matches!(st, GM_ERR_CORRUPT_DATA | GM_ERR_VERSION_MISMATCH) {
            return Err(format!(
                "gm_point_load returned {st}: {}",
                safe::last_error()
            ));
        }
        return check_error_message(&mut u, "gm_point_load");
    }
    // Accepted: it must behave like any point.
    let r = exercise_loaded(&mut u, stats, out);
    // SAFETY: out came from gm_point_load and is freed once.
    unsafe { gm_point_free(out) };
    r
}

fn exercise_loaded(u: &mut Unstructured, stats: &mut Stats, p: *mut gm_point) -> R<()> {
    check_outputs(u, stats, p)?;
    let s = save(p);
    let de = [
        *u.choose(&HOSTILE[..12]).unwrap_or(&0.0),
        *u.choose(&HOSTILE[..12]).unwrap_or(&0.0),
        0.0,
    ];
    let (st, ..) = checked_update(u, stats, p, &de, None)?;
    if st == GM_OK {
        // SAFETY: live point.
        unsafe { gm_revert(p) };
    }
    if save(p) != s {
        return Err("an update + revert of a loaded point changed its save".into());
    }
    Ok(())
}

/// `gm_state`, `gm_stress`, `gm_point_particles`, `gm_point_contacts` with random buffer sizes.
fn check_outputs(u: &mut Unstructured, stats: &mut Stats, p: *mut gm_point) -> R<()> {
    type F = unsafe extern "C" fn(*const gm_point, *mut f64, usize, *mut usize) -> gm_status;
    let fs: [(&str, F); 3] = [
        ("gm_state", gm_state),
        ("gm_point_particles", gm_point_particles),
        ("gm_point_contacts", gm_point_contacts),
    ];
    for (name, f) in fs {
        let mut need = usize::MAX;
        // SAFETY: live point; NULL/0 is a size query.
        let st = unsafe { f(p, std::ptr::null_mut(), 0, &mut need) };
        stats.count(st);
        if st != GM_OK || need == usize::MAX {
            return Err(format!("{name} size query returned {st}"));
        }
        let len = match u.int_in_range(0..=3u8).unwrap_or(0) {
            0 => need,
            1 => need.saturating_sub(1),
            2 => need + 3,
            _ => u.int_in_range(0..=need + 3).unwrap_or(need),
        };
        let mut buf = vec![sentinel(); len + 4];
        let mut w = usize::MAX;
        // SAFETY: buf has len + 4 >= len doubles.
        let st = unsafe { f(p, buf.as_mut_ptr(), len, &mut w) };
        stats.count(st);
        check_not_internal(st, name)?;
        if w != need {
            return Err(format!("{name}: *written {w}, size query {need}"));
        }
        if !untouched(&buf[len.min(need)..]) {
            return Err(format!("{name} wrote past the values it reported"));
        }
        match st {
            GM_OK if len >= need => {
                if !buf[..need].iter().all(|x| x.is_finite()) {
                    return Err(format!("{name} returned GM_OK with a non-finite value"));
                }
                // Same call twice: bitwise the same.
                let mut again = vec![sentinel(); need];
                // SAFETY: again has need doubles.
                unsafe { f(p, again.as_mut_ptr(), need, &mut w) };
                if again
                    .iter()
                    .zip(&buf)
                    .any(|(a, b)| a.to_bits() != b.to_bits())
                {
                    return Err(format!("{name} twice gave different values"));
                }
            }
            GM_ERR_BUFFER_TOO_SMALL if len < need => {
                if !untouched(&buf) {
                    return Err(format!("{name} failed but wrote values"));
                }
                check_error_message(u, name)?;
            }
            _ => return Err(format!("{name}({len} of {need}) returned {st}")),
        }
    }
    let mut s = [sentinel(); 3];
    // SAFETY: live point, 3 doubles.
    let st = unsafe { gm_stress(p, s.as_mut_ptr()) };
    if st != GM_OK || !s.iter().all(|x| x.is_finite()) {
        return Err(format!("gm_stress returned {st} / {s:?}"));
    }
    Ok(())
}

/// One `gm_update` / `gm_update_tangent` with all single-call invariants checked; a
/// successful update is repeated once and must agree bitwise.
fn checked_update(
    u: &mut Unstructured,
    stats: &mut Stats,
    p: *mut gm_point,
    de: &[f64; 3],
    kind: Option<u32>,
) -> R<(gm_status, [f64; 3])> {
    let before = save(p);
    let call = |p| {
        let (mut s, mut t, mut r) = ([sentinel(); 3], [sentinel(); 9], sentinel());
        // SAFETY: live point, local buffers of the documented sizes.
        let st = unsafe {
            match kind {
                None => gm_update(p, de.as_ptr(), s.as_mut_ptr(), t.as_mut_ptr(), &mut r),
                Some(k) => {
                    gm_update_tangent(p, de.as_ptr(), k, s.as_mut_ptr(), t.as_mut_ptr(), &mut r)
                }
            }
        };
        (st, s, t, r)
    };
    let (st, s, t, r) = call(p);
    stats.count(st);
    check_not_internal(st, "gm_update")?;
    if st != GM_OK {
        if !(untouched(&s) && untouched(&t) && r.to_bits() == SENTINEL) {
            return Err(format!("gm_update failed ({st}) but wrote outputs"));
        }
        if save(p) != before {
            return Err(format!(
                "gm_update failed ({st}) and changed the committed state"
            ));
        }
        let finite = de.iter().all(|x| x.is_finite());
        if !finite && st != GM_ERR_INVALID_INPUT {
            return Err(format!("non-finite increment {de:?} gave {st}"));
        }
        if kind.is_some_and(|k| k > 2) && st != GM_ERR_INVALID_INPUT {
            return Err(format!("unknown tangent kind gave {st}"));
        }
        check_error_message(u, "gm_update")?;
        return Ok((st, s));
    }
    if !(s.iter().chain(&t).all(|x| x.is_finite()) && r > 0.0 && r <= 1.0) {
        return Err(format!(
            "gm_update GM_OK with non-finite outputs or step ratio {r}: {s:?} {t:?}"
        ));
    }
    if save(p) != before {
        return Err("gm_update changed the committed state".into());
    }
    if u.ratio(1, 2).unwrap_or(false) {
        let (st2, s2, t2, r2) = call(p);
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        if st2 != GM_OK || !same(&s, &s2) || !same(&t, &t2) || r.to_bits() != r2.to_bits() {
            return Err(format!("gm_update twice on {de:?} gave different results"));
        }
    }
    Ok((st, s))
}

fn hostile(u: &mut Unstructured) -> f64 {
    match u.int_in_range(0..=3u8).unwrap_or(0) {
        0 => f64::from_bits(u.arbitrary::<u64>().unwrap_or(0)),
        1 => u.int_in_range(-1000..=1000i32).unwrap_or(0) as f64 * 1e-5,
        _ => *u.choose(&HOSTILE).unwrap_or(&0.0),
    }
}

/// Target 3: random sequences of update / update_tangent / commit / revert / batch calls
/// with hostile increments and random buffer sizes on the other outputs.
pub fn sequence(fx: &Fixture, stats: &mut Stats, data: &[u8]) -> R<()> {
    let mut u = Unstructured::new(data);
    // The DEM model is the slow one: one sequence in eight.
    let mk = if u.ratio(1, 8).unwrap_or(false) {
        2
    } else {
        u.int_in_range(0..=1usize).unwrap_or(0)
    };
    let m = fx.models[mk].1;
    let n = u.int_in_range(1..=4usize).unwrap_or(1);
    let mut pts: Vec<*mut gm_point> = Vec::new();
    for k in 0..n {
        let mut p = std::ptr::null_mut();
        // SAFETY: live model; local out-pointer.
        let st = unsafe { gm_init_point(m, k as u64, &mut p) };
        if st != GM_OK {
            return Err(format!("gm_init_point: {}", safe::last_error()));
        }
        pts.push(p);
    }
    let r = run_sequence(&mut u, stats, &pts, mk == 2);
    for p in pts {
        // SAFETY: each point freed once.
        unsafe { gm_point_free(p) };
    }
    r
}

fn run_sequence(
    u: &mut Unstructured,
    stats: &mut Stats,
    pts: &[*mut gm_point],
    dem: bool,
) -> R<()> {
    let ops = u.int_in_range(1..=if dem { 6 } else { 24u8 }).unwrap_or(1);
    for _ in 0..ops {
        if u.is_empty() {
            break;
        }
        let p = pts[u.int_in_range(0..=pts.len() - 1).unwrap_or(0)];
        match u.int_in_range(0..=9u8).unwrap_or(0) {
            0..=2 => {
                let de = [hostile(u), hostile(u), hostile(u)];
                checked_update(u, stats, p, &de, None)?;
            }
            3 => {
                let de = [hostile(u), hostile(u), hostile(u)];
                let k = if u.ratio(3, 4).unwrap_or(true) {
                    u.int_in_range(0..=2u32).unwrap_or(0)
                } else {
                    u.arbitrary::<u32>().unwrap_or(3).max(3)
                };
                checked_update(u, stats, p, &de, Some(k))?;
            }
            4 => {
                // SAFETY: live point.
                let st = unsafe { gm_commit(p) };
                stats.count(st);
                if st != GM_OK {
                    return Err(format!("gm_commit returned {st}"));
                }
            }
            5 => {
                // SAFETY: live point.
                let st = unsafe { gm_revert(p) };
                stats.count(st);
                if st != GM_OK {
                    return Err(format!("gm_revert returned {st}"));
                }
            }
            6 | 7 => batch(u, stats, pts)?,
            8 => check_outputs(u, stats, p)?,
            _ => check_last_error_lengths(u)?,
        }
    }
    Ok(())
}

/// A batch over a random selection of the points (sometimes repeating one: refused whole).
fn batch(u: &mut Unstructured, stats: &mut Stats, pts: &[*mut gm_point]) -> R<()> {
    let n = u.int_in_range(0..=pts.len() + 1).unwrap_or(1);
    let mut sel: Vec<*mut gm_point> = Vec::with_capacity(n);
    for _ in 0..n {
        sel.push(pts[u.int_in_range(0..=pts.len() - 1).unwrap_or(0)]);
    }
    let mut dedup = sel.clone();
    dedup.sort();
    dedup.dedup();
    let repeated = dedup.len() != sel.len();
    let de: Vec<f64> = (0..3 * n).map(|_| hostile(u)).collect();
    let saves: Vec<Vec<u8>> = sel.iter().map(|&p| save(p)).collect();
    let (mut s, mut t, mut r) = (
        vec![sentinel(); 3 * n],
        vec![sentinel(); 9 * n],
        vec![sentinel(); n],
    );
    let mut each = vec![u32::MAX; n];
    let ptr = |v: &mut Vec<f64>| {
        if v.is_empty() {
            std::ptr::NonNull::<f64>::dangling().as_ptr()
        } else {
            v.as_mut_ptr()
        }
    };
    // SAFETY: every array sized for n points (dangling only when n = 0, never read then).
    let st = unsafe {
        gm_update_batch(
            if sel.is_empty() {
                std::ptr::NonNull::dangling().as_ptr()
            } else {
                sel.as_ptr()
            },
            n,
            de.as_ptr(),
            ptr(&mut s),
            ptr(&mut t),
            ptr(&mut r),
            if each.is_empty() {
                std::ptr::NonNull::dangling().as_ptr()
            } else {
                each.as_mut_ptr()
            },
        )
    };
    stats.count(st);
    check_not_internal(st, "gm_update_batch")?;
    if repeated {
        if st != GM_ERR_INVALID_INPUT || !untouched(&s) || each.iter().any(|&e| e != u32::MAX) {
            return Err(format!(
                "a batch with a repeated point returned {st} or wrote outputs"
            ));
        }
        return check_error_message(u, "gm_update_batch");
    }
    for k in 0..n {
        let (sk, tk, rk) = (&s[3 * k..3 * k + 3], &t[9 * k..9 * k + 9], r[k]);
        check_not_internal(each[k], "gm_update_batch point")?;
        if each[k] == GM_OK {
            if !(sk.iter().chain(tk).all(|x| x.is_finite()) && rk > 0.0 && rk <= 1.0) {
                return Err(format!("batch point {k} GM_OK with non-finite outputs"));
            }
            // Bitwise the single call.
            let d = [de[3 * k], de[3 * k + 1], de[3 * k + 2]];
            let (st1, s1, t1, r1) = update(sel[k], &d);
            let same =
                |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            if st1 != GM_OK || !same(sk, &s1) || !same(tk, &t1) || rk.to_bits() != r1.to_bits() {
                return Err(format!("batch point {k} differs from gm_update"));
            }
        } else if !(untouched(sk) && untouched(tk) && rk.to_bits() == SENTINEL) {
            return Err(format!(
                "batch point {k} failed but its outputs were written"
            ));
        }
        if save(sel[k]) != saves[k] {
            return Err(format!(
                "batch point {k}: committed state changed by an update"
            ));
        }
    }
    let first_bad = each.iter().position(|&e| e != GM_OK);
    let want = first_bad.map_or(GM_OK, |k| each[k]);
    if st != want {
        return Err(format!(
            "batch returned {st}, first failing point says {want}"
        ));
    }
    if u.ratio(1, 2).unwrap_or(false) && !sel.is_empty() {
        // SAFETY: distinct live points.
        let st = unsafe {
            if u.ratio(1, 2).unwrap_or(true) {
                gm_commit_batch(sel.as_ptr(), n)
            } else {
                gm_revert_batch(sel.as_ptr(), n)
            }
        };
        stats.count(st);
        if st != GM_OK {
            return Err(format!("commit/revert batch returned {st}"));
        }
    }
    Ok(())
}

/// Target 4: the Abaqus UMAT shim (`gm_umat`) with random argument sets: NTENS (valid or
/// not), NSTATV, NPROPS and PROPS (plausible and hostile), hostile DSTRAN (in and out of plane),
/// TIME/KSTEP/KINC sequences that commit, retry or go back, a few CMNAME/NOEL/NPT keys, and now
/// and then `gm_umat_reset`. Invariants: a call either writes finite STRESS/DDSDDE/STATEV and
/// keeps PNEWDT in (0, 1], or leaves every output untouched and sets PNEWDT <= 0.25; never a
/// caught panic.
pub fn umat(stats: &mut Stats, data: &[u8]) -> R<()> {
    use std::ffi::c_int;
    let mut u = Unstructured::new(data);
    if u.ratio(1, 64).unwrap_or(false) {
        gm_umat_reset();
    }
    let calls = u.int_in_range(1..=6u8).unwrap_or(1);
    for _ in 0..calls {
        if u.is_empty() {
            break;
        }
        let nt: c_int = *u.choose(&[4, 4, 4, 6, 6, 3, 0, -1, 7]).unwrap_or(&4);
        let nsv: c_int = *u.choose(&[0, 3, 20, 24, -1]).unwrap_or(&0);
        let np: c_int = *u.choose(&[2, 2, 5, 6, 6, 0, 1, 3, -2]).unwrap_or(&2);
        let pick = |u: &mut Unstructured, good: f64, bad: &[f64]| {
            if u.ratio(7, 8).unwrap_or(true) {
                good
            } else {
                *u.choose(bad).unwrap_or(&good)
            }
        };
        let hostile_p = [0.0, -1.0, f64::NAN, f64::INFINITY, 1e300, 5e-324, 90.0];
        let props = [
            pick(&mut u, 1e8, &hostile_p),
            pick(&mut u, 0.3, &[0.5, -1.0, f64::NAN, 0.49999]),
            pick(&mut u, 30.0, &hostile_p),
            pick(&mut u, 10.0, &hostile_p),
            pick(&mut u, 1e4, &hostile_p),
            pick(&mut u, 1e6, &hostile_p),
        ];
        let mut dstran = [0.0f64; 6];
        dstran[0] = hostile(&mut u) * 0.1;
        dstran[1] = hostile(&mut u) * 0.1;
        dstran[3] = hostile(&mut u) * 0.1;
        if u.ratio(1, 8).unwrap_or(false) {
            dstran[2] = hostile(&mut u);
        }
        let time = [0.0, u.int_in_range(0..=20u8).unwrap_or(0) as f64 * 0.1];
        let (kstep, kinc): (c_int, c_int) = (
            u.int_in_range(1..=2).unwrap_or(1),
            u.int_in_range(1..=8).unwrap_or(1),
        );
        let (noel, npt): (c_int, c_int) = (
            u.int_in_range(1..=3).unwrap_or(1),
            u.int_in_range(1..=4).unwrap_or(1),
        );
        let cmname: &[u8] = u
            .choose(&[&b"GRAIN"[..], &b"MAT2    "[..], &b""[..], &b"M\0X"[..]])
            .unwrap_or(&&b"GRAIN"[..]);
        let n = 6usize;
        let mut stress = [-1e5f64, -1e5, -1e5, 0.0, 0.0, 0.0];
        let stress0 = stress;
        let mut ddsdde = [sentinel(); 36];
        let mut statev = [sentinel(); 24];
        let mut pnewdt = 1.0f64;
        let (dtime, temp, dtemp, celent) = (0.1f64, 0.0f64, 0.0f64, 1.0f64);
        let (ndi, nshr, layer, kspt) = (3 as c_int, 1 as c_int, 1 as c_int, 1 as c_int);
        let mut sse = 0.0f64;
        let (mut spd, mut scd, mut rpl) = (0.0f64, 0.0f64, 0.0f64);
        let mut ddsddt = [0.0f64; 6];
        let mut drplde = [0.0f64; 6];
        let mut drpldt = 0.0f64;
        let stran = [0.0f64; 6];
        let predef = [0.0f64; 1];
        let dpred = [0.0f64; 1];
        let coords = [0.0f64; 3];
        let drot = [1.0f64, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let dfgrd = drot;
        // SAFETY: every array is at least as long as the largest NTENS/NSTATV/NPROPS that a
        // valid call can announce (6, 24, 6); invalid counts are refused before any access.
        unsafe {
            gm_umat(
                stress.as_mut_ptr(),
                statev.as_mut_ptr(),
                ddsdde.as_mut_ptr(),
                &mut sse,
                &mut spd,
                &mut scd,
                &mut rpl,
                ddsddt.as_mut_ptr(),
                drplde.as_mut_ptr(),
                &mut drpldt,
                stran.as_ptr(),
                dstran.as_ptr(),
                time.as_ptr(),
                &dtime,
                &temp,
                &dtemp,
                predef.as_ptr(),
                dpred.as_ptr(),
                cmname.as_ptr().cast(),
                &ndi,
                &nshr,
                &nt,
                &nsv,
                props.as_ptr(),
                &np,
                coords.as_ptr(),
                drot.as_ptr(),
                &mut pnewdt,
                &celent,
                dfgrd.as_ptr(),
                dfgrd.as_ptr(),
                &noel,
                &npt,
                &layer,
                &kspt,
                &kstep,
                &kinc,
                cmname.len() as std::ffi::c_int,
            )
        };
        let _ = n;
        if untouched(&ddsdde) {
            stats.umat_refused += 1;
            if safe::last_error().contains("caught panic") {
                return Err(format!("gm_umat: {}", safe::last_error()));
            }
            let st_same = stress
                .iter()
                .zip(&stress0)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            if !(st_same && untouched(&statev) && pnewdt <= 0.25) {
                return Err(format!(
                    "gm_umat refused (PNEWDT {pnewdt}) but wrote outputs or kept PNEWDT"
                ));
            }
        } else {
            stats.count(GM_OK);
            let ntu = nt as usize;
            let k = (nsv.max(0) as usize).min(24);
            if !(stress[..ntu].iter().all(|x| x.is_finite())
                && ddsdde[..ntu * ntu].iter().all(|x| x.is_finite())
                && untouched(&ddsdde[ntu * ntu..])
                && statev[..k]
                    .iter()
                    .all(|x| x.is_finite() || x.to_bits() == SENTINEL)
                && untouched(&statev[k..])
                && pnewdt > 0.0
                && pnewdt <= 1.0)
            {
                return Err(format!(
                    "gm_umat wrote non-finite outputs or out of bounds (NTENS {nt}, NSTATV {nsv}, NPROPS {np}, PNEWDT {pnewdt}): props {props:?} dstran {dstran:?} stress {stress:?} ddsdde {ddsdde:?} statev {statev:?}"
                ));
            }
        }
    }
    Ok(())
}

/// Seeded byte source of the driver (SplitMix64).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// A random input of 0..=max_len bytes.
    pub fn bytes(&mut self, max_len: usize, out: &mut Vec<u8>) {
        let n = (self.next() % (max_len as u64 + 1)) as usize;
        out.clear();
        while out.len() < n {
            out.extend_from_slice(&self.next().to_le_bytes());
        }
        out.truncate(n);
    }
}

/// The targets by name.
pub const TARGETS: [&str; 4] = ["scene", "load", "sequence", "umat"];

/// Run `execs` executions of `target` from `seed`; stop at the first broken invariant, which is
/// returned with the input that broke it.
pub fn run(
    target: &str,
    seed: u64,
    execs: u64,
    fx: &Fixture,
    stats: &mut Stats,
) -> Result<(), (String, Vec<u8>)> {
    let mut rng = Rng::new(seed);
    let mut data = Vec::new();
    for _ in 0..execs {
        rng.bytes(512, &mut data);
        stats.execs += 1;
        let r = match target {
            "scene" => scene(stats, &data),
            "load" => load(fx, stats, &data),
            "sequence" => sequence(fx, stats, &data),
            "umat" => umat(stats, &data),
            other => panic!("unknown target {other}"),
        };
        if let Err(e) = r {
            return Err((e, data));
        }
    }
    Ok(())
}
