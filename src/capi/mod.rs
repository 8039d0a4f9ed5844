//! The C ABI of grainmat (`include/grainmat.h`, generated from this module by cbindgen).
//!
//! This is the only module with `unsafe` code. Every exported function
//! - checks each pointer argument for NULL (→ `GM_ERR_NULL_ARGUMENT`),
//! - runs inside a panic boundary (a caught panic → `GM_ERR_INTERNAL`; nothing unwinds into C),
//! - computes into locals and copies to the caller's outputs only on success,
//! - records the message of a failure in a thread-local slot read by [`gm_last_error`].
//!
//! Handles: [`gm_model`] owns the immutable [`Model`] plus its (lazily built, cached) rayon
//! pool, shared through an `Arc`; [`gm_point`] owns one [`MaterialPoint`] and an `Arc` to its
//! model's shared part, so a point stays valid even if its model is freed first.
#![deny(unsafe_op_in_unsafe_fn)]
#![allow(non_camel_case_types)]

use crate::error::{ErrorKind, GmError, GmResult};
use crate::material::{persist, MaterialPoint, Model, Response, TangentKind};
use rayon::prelude::*;
use std::cell::RefCell;
use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, OnceLock};

/// Status code returned by every fallible `gm_` function (`GM_OK` or one of `GM_ERR_*`).
/// `gm_status_name` gives each one's name, `gm_status_is_retryable` whether retrying the same
/// call with a smaller strain increment can succeed.
pub type gm_status = u32;

/// Success.
pub const GM_OK: gm_status = 0;
/// A required pointer argument was NULL. A host bug: do not retry.
pub const GM_ERR_NULL_ARGUMENT: gm_status = 1;
/// The scene text could not be parsed, names an unknown key, has a bad value, or asks for more
/// than its resource limits (`[rve.limits]`) allow (the message names the key, number and limit).
pub const GM_ERR_INVALID_SCENE: gm_status = 2;
/// An input value is unusable whatever the increment size: NaN/Inf, an unknown tangent kind,
/// repeated points in a batch, a bad batch size. A host bug: do not retry.
pub const GM_ERR_INVALID_INPUT: gm_status = 3;
/// The RVE could not follow the increment (blew up, non-finite result). Retryable: retry with
/// a smaller increment.
pub const GM_ERR_RVE_FAILURE: gm_status = 4;
/// An output buffer is too small; `*written` holds the size needed.
pub const GM_ERR_BUFFER_TOO_SMALL: gm_status = 5;
/// A saved buffer comes from an incompatible format/ABI version or another law.
pub const GM_ERR_VERSION_MISMATCH: gm_status = 6;
/// A saved buffer is damaged (bad magic, checksum, truncated, or a decoded state that is not
/// internally consistent: array lengths, indices, non-finite values, cell).
pub const GM_ERR_CORRUPT_DATA: gm_status = 7;
/// The call is not valid in the current state.
pub const GM_ERR_INVALID_STATE: gm_status = 8;
/// An I/O error (files named in a scene).
pub const GM_ERR_IO: gm_status = 9;
/// A panic was caught at the C boundary: a bug in grainmat (please report it).
pub const GM_ERR_INTERNAL: gm_status = 10;
/// The strain increment is finite but larger than the law accepts (the DEM RVE's
/// `rve.update.max_increment`, 1 for the closed-form laws). Retryable: retry with a smaller
/// increment (the committed state is untouched).
pub const GM_ERR_INCREMENT_TOO_LARGE: gm_status = 11;

/// One row of the status table.
pub struct StatusInfo {
    pub code: gm_status,
    /// The C name, e.g. `"GM_ERR_RVE_FAILURE"`.
    pub name: &'static CStr,
    /// The Rust error kind (`None` for `GM_OK`).
    pub kind: Option<ErrorKind>,
    /// Whether retrying the call with a smaller strain increment can succeed.
    pub retryable: bool,
}

/// THE status table: codes, names, error kinds and retry advice (every mapping is derived from it).
pub const STATUS_TABLE: [StatusInfo; 12] = {
    const fn row(
        code: gm_status,
        name: &'static CStr,
        kind: Option<ErrorKind>,
        retryable: bool,
    ) -> StatusInfo {
        StatusInfo {
            code,
            name,
            kind,
            retryable,
        }
    }
    use ErrorKind as K;
    [
        row(GM_OK, c"GM_OK", None, false),
        row(
            GM_ERR_NULL_ARGUMENT,
            c"GM_ERR_NULL_ARGUMENT",
            Some(K::NullArgument),
            false,
        ),
        row(
            GM_ERR_INVALID_SCENE,
            c"GM_ERR_INVALID_SCENE",
            Some(K::InvalidScene),
            false,
        ),
        row(
            GM_ERR_INVALID_INPUT,
            c"GM_ERR_INVALID_INPUT",
            Some(K::InvalidInput),
            false,
        ),
        row(
            GM_ERR_RVE_FAILURE,
            c"GM_ERR_RVE_FAILURE",
            Some(K::RveFailure),
            true,
        ),
        row(
            GM_ERR_BUFFER_TOO_SMALL,
            c"GM_ERR_BUFFER_TOO_SMALL",
            Some(K::BufferTooSmall),
            false,
        ),
        row(
            GM_ERR_VERSION_MISMATCH,
            c"GM_ERR_VERSION_MISMATCH",
            Some(K::VersionMismatch),
            false,
        ),
        row(
            GM_ERR_CORRUPT_DATA,
            c"GM_ERR_CORRUPT_DATA",
            Some(K::CorruptData),
            false,
        ),
        row(
            GM_ERR_INVALID_STATE,
            c"GM_ERR_INVALID_STATE",
            Some(K::InvalidState),
            false,
        ),
        row(GM_ERR_IO, c"GM_ERR_IO", Some(K::Io), false),
        row(
            GM_ERR_INTERNAL,
            c"GM_ERR_INTERNAL",
            Some(K::Internal),
            false,
        ),
        row(
            GM_ERR_INCREMENT_TOO_LARGE,
            c"GM_ERR_INCREMENT_TOO_LARGE",
            Some(K::IncrementTooLarge),
            true,
        ),
    ]
};

// The table is indexed by code.
const _: () = {
    let mut k = 0;
    while k < STATUS_TABLE.len() {
        assert!(STATUS_TABLE[k].code as usize == k);
        k += 1;
    }
};

/// The table row of a status, `None` for a value that is no status.
pub fn status_info(status: gm_status) -> Option<&'static StatusInfo> {
    STATUS_TABLE.get(status as usize)
}

/// The error kind of a failing status (an unknown value counts as `Internal`).
pub fn kind_of_status(status: gm_status) -> ErrorKind {
    status_info(status)
        .and_then(|s| s.kind)
        .unwrap_or(ErrorKind::Internal)
}

/// The name of a status as a static NUL-terminated string owned by the library (never free
/// it): `"GM_OK"`, `"GM_ERR_RVE_FAILURE"`, ...; `"GM_UNKNOWN_STATUS"` for a value that is no
/// status. Thread-safe; never fails.
#[no_mangle]
pub extern "C" fn gm_status_name(status: gm_status) -> *const c_char {
    status_info(status)
        .map_or(c"GM_UNKNOWN_STATUS", |s| s.name)
        .as_ptr()
}

/// 1 if retrying the failed call with a smaller strain increment can succeed
/// (`GM_ERR_RVE_FAILURE`, `GM_ERR_INCREMENT_TOO_LARGE`), else 0 (success, host bugs such as
/// NaN input, repeated batch points or unknown tangent kinds, bad scenes, damaged saves, and
/// values that are no status). Thread-safe; never fails.
#[no_mangle]
pub extern "C" fn gm_status_is_retryable(status: gm_status) -> u32 {
    status_info(status).is_some_and(|s| s.retryable) as u32
}

/// Tangent kind: the elastic estimate (closed-form elasticity; Eq. 9 of Guo & Zhao for the DEM RVE).
pub const GM_TANGENT_ELASTIC: u32 = 0;
/// Tangent kind: the consistent (algorithmic) tangent; by perturbation for the DEM RVE.
pub const GM_TANGENT_CONSISTENT: u32 = 1;
/// Tangent kind: a secant estimate (laws without one return their elastic tangent).
pub const GM_TANGENT_SECANT: u32 = 2;

mod version;
pub use version::*;
// The header's version (literals written by build.rs) and the save envelope's agree.
const _: () = assert!(GM_ABI_VERSION == persist::ABI_VERSION);

/// Map an [`ErrorKind`] onto its `gm_status` (one-to-one, from [`STATUS_TABLE`]).
pub fn status_of(kind: ErrorKind) -> gm_status {
    STATUS_TABLE
        .iter()
        .find(|s| s.kind == Some(kind))
        .map_or(GM_ERR_INTERNAL, |s| s.code)
}

/// Decode a tangent kind given by C.
pub fn tangent_kind_from_u32(k: u32) -> GmResult<TangentKind> {
    match k {
        GM_TANGENT_ELASTIC => Ok(TangentKind::Elastic),
        GM_TANGENT_CONSISTENT => Ok(TangentKind::Consistent),
        GM_TANGENT_SECANT => Ok(TangentKind::Secant),
        _ => Err(GmError::input(format!(
            "tangent_kind {k} is not GM_TANGENT_ELASTIC (0), GM_TANGENT_CONSISTENT (1) or GM_TANGENT_SECANT (2)"
        ))),
    }
}

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

fn set_last_error(mut msg: String) {
    // A message quotes hostile input (a law name from a damaged save, scene text): a NUL in
    // it would cut the C string short of the size gm_last_error reports.
    if msg.contains('\0') {
        msg = msg.replace('\0', "\\0");
    }
    // try_with: during thread teardown the slot may be gone; losing the message is fine.
    let _ = LAST_ERROR.try_with(|e| *e.borrow_mut() = msg);
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}

/// Run `f` behind the panic boundary, record a failure's message, return its status.
fn boundary(name: &str, f: impl FnOnce() -> GmResult<()>) -> gm_status {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => GM_OK,
        Ok(Err(e)) => {
            set_last_error(format!("{name}: {}", e.message));
            status_of(e.kind)
        }
        Err(p) => {
            set_last_error(format!(
                "{name}: internal error (caught panic: {}); this is a bug in grainmat",
                panic_message(p.as_ref())
            ));
            GM_ERR_INTERNAL
        }
    }
}

/// Return `GM_ERR_NULL_ARGUMENT` (naming the argument) from the enclosing closure if a pointer is NULL.
macro_rules! nonnull {
    ($($p:ident),+ $(,)?) => {
        $(
            if $p.is_null() {
                return Err(GmError::new(
                    ErrorKind::NullArgument,
                    concat!("argument `", stringify!($p), "` is NULL"),
                ));
            }
        )+
    };
}

/// Shared, immutable part of a model: the law and its batch thread pool.
struct ModelShared {
    model: Box<dyn Model>,
    /// Batch worker threads; 0 = all cores.
    threads: usize,
    pool: OnceLock<Result<rayon::ThreadPool, String>>,
}

impl ModelShared {
    fn pool(&self) -> GmResult<&rayon::ThreadPool> {
        self.pool
            .get_or_init(|| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(self.threads)
                    .thread_name(|i| format!("grainmat-batch-{i}"))
                    .build()
                    .map_err(|e| e.to_string())
            })
            .as_ref()
            .map_err(|e| {
                GmError::new(
                    ErrorKind::Internal,
                    format!("cannot build the thread pool: {e}"),
                )
            })
    }
}

/// Opaque handle to a constitutive model built from a scene. Immutable after creation: may be
/// used from any number of threads at once. Created by `gm_model_new`, freed by `gm_model_free`.
pub struct gm_model {
    shared: Arc<ModelShared>,
}

/// Opaque handle to one material point (Gauss point) with a committed and a trial state.
/// Used by one thread at a time; different points may be used concurrently from any threads.
/// Created by `gm_init_point` or `gm_point_load`, freed by `gm_point_free`.
pub struct gm_point {
    point: Box<dyn MaterialPoint>,
    law: &'static str,
    shared: Arc<ModelShared>,
}

// ---------------------------------------------------------------------------------------------
// Small pointer helpers: the only places that dereference caller memory.

/// Read `N` doubles from `p`.
///
/// # Safety
/// `p` must be non-NULL and point to `N` readable doubles.
unsafe fn read_array<const N: usize>(p: *const f64) -> [f64; N] {
    let mut out = [0.0; N];
    // SAFETY: the caller guarantees `p` points to N readable doubles; `out` is a distinct local.
    unsafe { std::ptr::copy_nonoverlapping(p, out.as_mut_ptr(), N) };
    out
}

/// Write `v` to `p`.
///
/// # Safety
/// `p` must be non-NULL and point to `v.len()` writable `T`s not overlapping `v`.
unsafe fn write_slice<T: Copy>(p: *mut T, v: &[T]) {
    // SAFETY: the caller guarantees room for v.len() elements; `v` is our own memory.
    unsafe { std::ptr::copy_nonoverlapping(v.as_ptr(), p, v.len()) };
}

/// Write one value to `p`.
///
/// # Safety
/// `p` must be non-NULL, aligned and writable.
unsafe fn write_one<T>(p: *mut T, v: T) {
    // SAFETY: guaranteed by the caller.
    unsafe { p.write(v) };
}

fn flatten_tangent(d: &[[f64; 3]; 3]) -> [f64; 9] {
    [
        d[0][0], d[0][1], d[0][2], d[1][0], d[1][1], d[1][2], d[2][0], d[2][1], d[2][2],
    ]
}

/// Copy a response into the caller's three outputs.
///
/// # Safety
/// `stress` (3), `tangent` (9) and `step_ratio` (1) must be valid for writes.
unsafe fn write_response(r: &Response, stress: *mut f64, tangent: *mut f64, step_ratio: *mut f64) {
    let t = flatten_tangent(&r.tangent);
    // SAFETY: forwarded caller guarantee; all sources are locals.
    unsafe {
        write_slice(stress, &r.stress);
        write_slice(tangent, &t);
        write_one(step_ratio, r.step_ratio);
    }
}

/// Variable-size output protocol shared by `gm_state`, `gm_state_names`, `gm_point_save`, ...:
/// `*written` = elements needed; `buf == NULL && len == 0` is a size query (GM_OK);
/// otherwise `len < needed` is `GM_ERR_BUFFER_TOO_SMALL`.
///
/// # Safety
/// `written` must be valid for writes; `buf`, if non-NULL, valid for `len` writes.
unsafe fn copy_out<T: Copy>(
    data: &[T],
    buf: *mut T,
    len: usize,
    written: *mut usize,
    unit: &str,
) -> GmResult<()> {
    if buf.is_null() && len > 0 {
        return Err(GmError::new(
            ErrorKind::NullArgument,
            "argument `buf` is NULL but len > 0",
        ));
    }
    // SAFETY: `written` was checked non-NULL by the caller and is valid per contract.
    unsafe { write_one(written, data.len()) };
    if buf.is_null() {
        return Ok(());
    }
    if len < data.len() {
        return Err(GmError::new(
            ErrorKind::BufferTooSmall,
            format!("buffer holds {len} {unit}, {} needed", data.len()),
        ));
    }
    // SAFETY: buf is non-NULL with room for len >= data.len() elements (caller contract).
    unsafe { write_slice(buf, data) };
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Versions.

/// The ABI version of the loaded library, `major*10000 + minor*100 + patch` of the crate version.
/// Compare with the `GM_ABI_VERSION` macro of the header the host was compiled against.
/// Thread-safe; never fails.
#[no_mangle]
pub extern "C" fn gm_abi_version() -> u32 {
    GM_ABI_VERSION
}

/// The crate version as a static NUL-terminated string (e.g. "0.1.0"). Owned by the library:
/// never free it. Thread-safe; never fails.
#[no_mangle]
pub extern "C" fn gm_version_string() -> *const c_char {
    static V: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");
    V.as_ptr().cast()
}

// ---------------------------------------------------------------------------------------------
// Models.

/// Build a model from a scene: NUL-terminated UTF-8 text, JSON (if it starts with `{`) or TOML,
/// describing a `grainmat::material::MaterialScene` (`threads`, `tangent`, `[law] kind = ...`).
/// Unknown keys and bad values are refused with `GM_ERR_INVALID_SCENE` and a message naming them.
///
/// Batch threads: the scene's `threads` if > 0, else the environment variable `GM_NUM_THREADS`
/// (read here, once), else all cores.
///
/// Ownership: on success `*out` receives a new model owned by the caller, to be released with
/// `gm_model_free`; on error `*out` is not written. The scene text is only borrowed.
/// Thread-safe.
///
/// # Safety
/// `scene` must be NULL or a NUL-terminated string; `out` must be NULL or valid for a write.
#[no_mangle]
pub unsafe extern "C" fn gm_model_new(scene: *const c_char, out: *mut *mut gm_model) -> gm_status {
    boundary("gm_model_new", || {
        nonnull!(scene, out);
        // SAFETY: scene is non-NULL and NUL-terminated per the contract.
        let text = unsafe { CStr::from_ptr(scene) };
        let text = text
            .to_str()
            .map_err(|e| GmError::scene(format!("scene text is not UTF-8: {e}")))?;
        let model = crate::material::model_from_text(text)?;
        let threads = match model.threads() {
            0 => threads_from_env()?,
            n => n,
        };
        if threads > GM_MAX_THREADS {
            return Err(GmError::scene(format!(
                "threads = {threads} (scene `threads` or GM_NUM_THREADS) is above the limit {GM_MAX_THREADS}"
            )));
        }
        let handle = Box::new(gm_model {
            shared: Arc::new(ModelShared {
                model,
                threads,
                pool: OnceLock::new(),
            }),
        });
        // SAFETY: out is non-NULL and writable per the contract.
        unsafe { write_one(out, Box::into_raw(handle)) };
        Ok(())
    })
}

/// Most batch worker threads a model may ask for (scene `threads` or `GM_NUM_THREADS`): each
/// one is an OS thread with its own stack, spawned when the first batch runs.
pub const GM_MAX_THREADS: usize = 1024;

fn threads_from_env() -> GmResult<usize> {
    match std::env::var("GM_NUM_THREADS") {
        Err(_) => Ok(0),
        Ok(s) if s.trim().is_empty() => Ok(0),
        Ok(s) => s.trim().parse::<usize>().map_err(|_| {
            GmError::input(format!(
                "environment variable GM_NUM_THREADS must be a non-negative integer, got {s:?}"
            ))
        }),
    }
}

/// Free a model. NULL is a no-op. Points created from it stay valid (they share what they need).
/// Must not be called while another thread uses the same model handle.
///
/// # Safety
/// `model` must be NULL or a handle from `gm_model_new` not yet freed.
#[no_mangle]
pub unsafe extern "C" fn gm_model_free(model: *mut gm_model) {
    if model.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: model came from Box::into_raw in gm_model_new and is freed once (contract).
        drop(unsafe { Box::from_raw(model) });
    }));
}

/// Borrow a model handle.
///
/// # Safety
/// `m` must be a valid, non-NULL model handle.
unsafe fn model_ref<'a>(m: *const gm_model) -> &'a gm_model {
    // SAFETY: forwarded caller guarantee.
    unsafe { &*m }
}

/// Borrow a point handle.
///
/// # Safety
/// `p` must be a valid, non-NULL point handle.
unsafe fn point_ref<'a>(p: *const gm_point) -> &'a gm_point {
    // SAFETY: forwarded caller guarantee.
    unsafe { &*p }
}

/// Borrow a point handle mutably.
///
/// # Safety
/// `p` must be a valid, non-NULL point handle not used by any other thread during the call.
unsafe fn point_mut<'a>(p: *mut gm_point) -> &'a mut gm_point {
    // SAFETY: forwarded caller guarantee (one thread at a time per point).
    unsafe { &mut *p }
}

/// Number of internal state variables of a point of this model (the length `gm_state` needs).
/// Thread-safe.
///
/// # Safety
/// `model` must be NULL or a valid model; `count` NULL or valid for a write.
#[no_mangle]
pub unsafe extern "C" fn gm_model_state_count(
    model: *const gm_model,
    count: *mut usize,
) -> gm_status {
    boundary("gm_model_state_count", || {
        nonnull!(model, count);
        // SAFETY: checked non-NULL; valid per contract.
        let m = unsafe { model_ref(model) };
        let n = m.shared.model.state_names().len();
        // SAFETY: checked non-NULL; writable per contract.
        unsafe { write_one(count, n) };
        Ok(())
    })
}

/// Names of the state variables, in `gm_state` order, separated by '\n' and NUL-terminated
/// (e.g. "p\nq\neps_v\n..."). `*written` = bytes needed including the NUL, also on
/// `GM_ERR_BUFFER_TOO_SMALL`; `buf = NULL, len = 0` is a size query returning GM_OK.
/// Thread-safe.
///
/// # Safety
/// `model` NULL or valid; `buf` NULL or valid for `len` bytes; `written` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_state_names(
    model: *const gm_model,
    buf: *mut c_char,
    len: usize,
    written: *mut usize,
) -> gm_status {
    boundary("gm_state_names", || {
        nonnull!(model, written);
        // SAFETY: checked non-NULL; valid per contract.
        let m = unsafe { model_ref(model) };
        let mut text = m.shared.model.state_names().join("\n").into_bytes();
        text.push(0);
        // SAFETY: written non-NULL; buf valid for len bytes per contract.
        unsafe { copy_out(&text, buf.cast::<u8>(), len, written, "bytes") }
    })
}

/// Law name of a model ("linear_elastic", "drucker_prager", "dem_rve") as a static
/// NUL-terminated string owned by the library (never free it), or NULL if `model` is NULL.
/// Thread-safe.
///
/// # Safety
/// `model` must be NULL or a valid model.
#[no_mangle]
pub unsafe extern "C" fn gm_model_law(model: *const gm_model) -> *const c_char {
    if model.is_null() {
        return std::ptr::null();
    }
    catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: checked non-NULL; valid per contract.
        let law = unsafe { model_ref(model) }.shared.model.law();
        static NAMES: OnceLock<std::sync::Mutex<Vec<std::ffi::CString>>> = OnceLock::new();
        let mut names = NAMES
            .get_or_init(Default::default)
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if let Some(c) = names.iter().find(|c| c.to_bytes() == law.as_bytes()) {
            return c.as_ptr();
        }
        let c = std::ffi::CString::new(law).unwrap_or_default();
        let ptr = c.as_ptr();
        // The CString's heap buffer does not move when the Vec grows; it lives until exit.
        names.push(c);
        ptr
    }))
    .unwrap_or(std::ptr::null())
}

// ---------------------------------------------------------------------------------------------
// Points.

fn new_point_handle(shared: &Arc<ModelShared>, point: Box<dyn MaterialPoint>) -> *mut gm_point {
    Box::into_raw(Box::new(gm_point {
        point,
        law: shared.model.law(),
        shared: Arc::clone(shared),
    }))
}

/// Create a material point in its initial (equilibrium) state; `point_id` identifies it (e.g. a
/// seed for its own packing when the scene asks for one). `gm_state`/`gm_update` with a zero
/// increment then return the scene's initial stress.
///
/// Ownership: on success `*out` receives a new point owned by the caller (free with
/// `gm_point_free`); `*out` is not written on error. Thread-safe (the model is shared).
///
/// # Safety
/// `model` NULL or valid; `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_init_point(
    model: *const gm_model,
    point_id: u64,
    out: *mut *mut gm_point,
) -> gm_status {
    boundary("gm_init_point", || {
        nonnull!(model, out);
        // SAFETY: checked non-NULL; valid per contract.
        let m = unsafe { model_ref(model) };
        let p = m.shared.model.init_point(point_id)?;
        let h = new_point_handle(&m.shared, p);
        // SAFETY: out checked non-NULL; writable per contract.
        unsafe { write_one(out, h) };
        Ok(())
    })
}

/// Free a point. NULL is a no-op.
///
/// # Safety
/// `point` must be NULL or a handle from `gm_init_point`/`gm_point_load` not yet freed and not
/// in use by another thread.
#[no_mangle]
pub unsafe extern "C" fn gm_point_free(point: *mut gm_point) {
    if point.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: point came from Box::into_raw and is freed once (contract).
        drop(unsafe { Box::from_raw(point) });
    }));
}

fn update_point(p: &mut gm_point, de: &[f64; 3], kind: Option<TangentKind>) -> GmResult<Response> {
    update_material(p.point.as_mut(), de, kind)
}

fn update_point_box(p: &mut Box<dyn MaterialPoint>, de: &[f64; 3]) -> GmResult<Response> {
    update_material(p.as_mut(), de, None)
}

/// Update and refuse non-finite results (the trial is dropped then).
fn update_material(
    p: &mut dyn MaterialPoint,
    de: &[f64; 3],
    kind: Option<TangentKind>,
) -> GmResult<Response> {
    let r = match kind {
        Some(k) => p.update_with(de, k)?,
        None => p.update(de)?,
    };
    let finite = crate::math::all_finite(&r.stress)
        && r.tangent.iter().all(|row| crate::math::all_finite(row))
        && r.step_ratio.is_finite();
    if !finite {
        p.revert();
        return Err(GmError::rve(
            "the update produced a non-finite stress, tangent or step ratio; retry with a smaller increment",
        ));
    }
    // The state variables a host reads next (gm_state, the UMAT's STATEV) must be finite too:
    // e.g. q = sqrt(3 J2) overflows for stresses near 1e300 that are themselves finite.
    if !p.state().iter().all(|v| v.is_finite()) {
        p.revert();
        return Err(GmError::rve(
            "the update produced a non-finite state variable; retry with a smaller increment",
        ));
    }
    Ok(r)
}

/// Integrate a strain increment from the committed state into the trial state.
///
/// - `dstrain[3]`: the TOTAL strain increment since the last commit, Voigt (xx, yy, xy),
///   engineering shear γxy = 2εxy, extension positive (dimensionless). Every call starts from
///   the committed state, so a Newton loop calls it once per iteration with the growing total.
/// - `stress[3]` (out): Cauchy stress at the end of the increment, Pa, tension positive, (xx, yy, xy).
/// - `tangent[9]` (out): `tangent[3*i + j] = dσ_i/dε_j` (Pa), ROW-major 3×3 in the same Voigt
///   order, with the engineering shear strain in column 2 (a Fortran host reading it column-major
///   sees the transpose). Kind: the scene's `tangent`.
/// - `step_ratio` (out): 1 when all is well; below 1 the host should retry with the increment
///   scaled by about this factor (as PNEWDT).
///
/// Errors: `GM_ERR_INVALID_INPUT` for NaN/Inf entries (a host bug: do not retry),
/// `GM_ERR_INCREMENT_TOO_LARGE` above the law's largest increment and `GM_ERR_RVE_FAILURE`
/// (both retryable with a smaller increment, see `gm_status_is_retryable`), ...: the committed
/// state is untouched and no output is written. All outputs are caller-owned.
/// Thread safety: one thread at a time per point.
///
/// # Safety
/// `point` NULL or valid; `dstrain` NULL or 3 readable doubles; `stress`, `tangent`,
/// `step_ratio` NULL or valid for 3, 9, 1 writes.
#[no_mangle]
pub unsafe extern "C" fn gm_update(
    point: *mut gm_point,
    dstrain: *const f64,
    stress: *mut f64,
    tangent: *mut f64,
    step_ratio: *mut f64,
) -> gm_status {
    boundary("gm_update", || {
        nonnull!(point, dstrain, stress, tangent, step_ratio);
        // SAFETY: all pointers checked non-NULL; sizes and validity per contract.
        let (p, de) = unsafe { (point_mut(point), read_array::<3>(dstrain)) };
        let r = update_point(p, &de, None)?;
        // SAFETY: output pointers checked non-NULL; sizes per contract.
        unsafe { write_response(&r, stress, tangent, step_ratio) };
        Ok(())
    })
}

/// As `gm_update`, with the tangent kind chosen per call: `GM_TANGENT_ELASTIC`,
/// `GM_TANGENT_CONSISTENT` or `GM_TANGENT_SECANT` (any other value → `GM_ERR_INVALID_INPUT`).
/// Same units, layout, ownership, error and thread-safety rules as `gm_update`.
///
/// # Safety
/// As `gm_update`.
#[no_mangle]
pub unsafe extern "C" fn gm_update_tangent(
    point: *mut gm_point,
    dstrain: *const f64,
    tangent_kind: u32,
    stress: *mut f64,
    tangent: *mut f64,
    step_ratio: *mut f64,
) -> gm_status {
    boundary("gm_update_tangent", || {
        nonnull!(point, dstrain, stress, tangent, step_ratio);
        let kind = tangent_kind_from_u32(tangent_kind)?;
        // SAFETY: all pointers checked non-NULL; sizes and validity per contract.
        let (p, de) = unsafe { (point_mut(point), read_array::<3>(dstrain)) };
        let r = update_point(p, &de, Some(kind))?;
        // SAFETY: output pointers checked non-NULL; sizes per contract.
        unsafe { write_response(&r, stress, tangent, step_ratio) };
        Ok(())
    })
}

/// Make the trial state the committed one (after the host's increment converged). No-op
/// without a pending trial. One thread at a time per point.
///
/// # Safety
/// `point` NULL or valid.
#[no_mangle]
pub unsafe extern "C" fn gm_commit(point: *mut gm_point) -> gm_status {
    boundary("gm_commit", || {
        nonnull!(point);
        // SAFETY: checked non-NULL; exclusive per contract.
        unsafe { point_mut(point) }.point.commit();
        Ok(())
    })
}

/// Drop the trial state (the host will retry the increment). No-op without a pending trial.
/// One thread at a time per point.
///
/// # Safety
/// `point` NULL or valid.
#[no_mangle]
pub unsafe extern "C" fn gm_revert(point: *mut gm_point) -> gm_status {
    boundary("gm_revert", || {
        nonnull!(point);
        // SAFETY: checked non-NULL; exclusive per contract.
        unsafe { point_mut(point) }.point.revert();
        Ok(())
    })
}

/// Read the `n` point handles of a batch, refusing NULL entries and repeated points.
///
/// # Safety
/// `points` non-NULL with `n` readable handle pointers.
unsafe fn batch_points(points: *const *mut gm_point, n: usize) -> GmResult<Vec<*mut gm_point>> {
    // SAFETY: the caller guarantees n readable entries.
    let v = unsafe { std::slice::from_raw_parts(points, n) }.to_vec();
    if let Some(k) = v.iter().position(|p| p.is_null()) {
        return Err(GmError::new(
            ErrorKind::NullArgument,
            format!("points[{k}] is NULL"),
        ));
    }
    let mut sorted: Vec<usize> = v.iter().map(|&p| p as usize).collect();
    sorted.sort_unstable();
    if sorted.windows(2).any(|w| w[0] == w[1]) {
        return Err(GmError::input(
            "a point appears more than once in the batch",
        ));
    }
    Ok(v)
}

fn check_len(n: usize, per: usize) -> GmResult<usize> {
    n.checked_mul(per)
        .filter(|&m| m.checked_mul(8).is_some_and(|b| b <= isize::MAX as usize))
        .ok_or_else(|| GmError::input(format!("batch size {n} overflows")))
}

/// Update `n` distinct points in parallel on the model's rayon pool (the pool of the model of
/// `points[0]`, built on first use with the model's thread count: scene `threads`, else
/// `GM_NUM_THREADS`, else all cores). Results are bitwise identical to `n` single `gm_update`
/// calls, for any thread count.
///
/// Layout: `dstrain` is n×3, `stress` n×3, `tangent` n×9 (point k at `tangent[9k + 3i + j]`),
/// `step_ratio` n, `each` n. Units and conventions as `gm_update`; tangent kind: the scene's.
///
/// Returns `GM_OK` if every point succeeded, else the status of the first failing point (lowest
/// k; its message goes to `gm_last_error`). `each[k]` receives point k's status; a failing point's
/// outputs are not written and its committed state is untouched. Argument errors (NULL arrays,
/// NULL or repeated points) write nothing at all. `n = 0` is a no-op.
///
/// Thread safety: the points and arrays must not be used by other threads during the call; the
/// arrays must not overlap one another.
///
/// # Safety
/// All arrays NULL or valid for their sizes above; handles valid.
#[no_mangle]
pub unsafe extern "C" fn gm_update_batch(
    points: *const *mut gm_point,
    n: usize,
    dstrain: *const f64,
    stress: *mut f64,
    tangent: *mut f64,
    step_ratio: *mut f64,
    each: *mut gm_status,
) -> gm_status {
    boundary("gm_update_batch", || {
        if n == 0 {
            return Ok(());
        }
        nonnull!(points, dstrain, stress, tangent, step_ratio, each);
        let n9 = check_len(n, 9)?;
        // SAFETY: points non-NULL with n entries (contract).
        let ptrs = unsafe { batch_points(points, n) }?;
        let n3 = 3 * n;
        // SAFETY: the arrays are non-NULL, valid for the documented sizes and do not overlap
        // each other (contract); nothing else accesses them during the call.
        let (de, st, tg, sr, ea) = unsafe {
            (
                std::slice::from_raw_parts(dstrain, n3),
                std::slice::from_raw_parts_mut(stress, n3),
                std::slice::from_raw_parts_mut(tangent, n9),
                std::slice::from_raw_parts_mut(step_ratio, n),
                std::slice::from_raw_parts_mut(each, n),
            )
        };
        // SAFETY: handles are valid, non-NULL and pairwise distinct (checked), and not used by
        // other threads during the call (contract): the &mut are exclusive.
        let mut pts: Vec<&mut gm_point> = ptrs.iter().map(|&p| unsafe { point_mut(p) }).collect();
        let shared = pts[0].shared.clone();
        let first: Option<(usize, GmError)> = shared.pool()?.install(|| {
            pts.par_iter_mut()
                .zip(de.par_chunks(3))
                .zip(st.par_chunks_mut(3))
                .zip(tg.par_chunks_mut(9))
                .zip(sr.par_iter_mut())
                .zip(ea.par_iter_mut())
                .enumerate()
                .filter_map(|(k, (((((p, d), s), t), r), e))| {
                    let d = [d[0], d[1], d[2]];
                    let res = catch_unwind(AssertUnwindSafe(|| update_point(p, &d, None)))
                        .unwrap_or_else(|e| {
                            Err(GmError::new(
                                ErrorKind::Internal,
                                format!("caught panic: {}", panic_message(e.as_ref())),
                            ))
                        });
                    match res {
                        Ok(resp) => {
                            s.copy_from_slice(&resp.stress);
                            t.copy_from_slice(&flatten_tangent(&resp.tangent));
                            *r = resp.step_ratio;
                            *e = GM_OK;
                            None
                        }
                        Err(err) => {
                            *e = status_of(err.kind);
                            Some((k, err))
                        }
                    }
                })
                .min_by_key(|(k, _)| *k)
        });
        first.map_or(Ok(()), |(k, e)| {
            Err(GmError::new(e.kind, format!("point {k}: {}", e.message)))
        })
    })
}

/// Commit `n` distinct points (see `gm_commit`). NULL or repeated entries are refused before any
/// point is committed. `n = 0` is a no-op. The points must not be in use by other threads.
///
/// # Safety
/// `points` NULL or valid for `n` handles.
#[no_mangle]
pub unsafe extern "C" fn gm_commit_batch(points: *const *mut gm_point, n: usize) -> gm_status {
    boundary("gm_commit_batch", || {
        if n == 0 {
            return Ok(());
        }
        nonnull!(points);
        // SAFETY: points non-NULL with n entries (contract).
        for p in unsafe { batch_points(points, n) }? {
            // SAFETY: non-NULL, valid, exclusive (contract); one &mut at a time.
            unsafe { point_mut(p) }.point.commit();
        }
        Ok(())
    })
}

/// Revert `n` distinct points (see `gm_revert`). NULL or repeated entries are refused before any
/// point is reverted. `n = 0` is a no-op. The points must not be in use by other threads.
///
/// # Safety
/// `points` NULL or valid for `n` handles.
#[no_mangle]
pub unsafe extern "C" fn gm_revert_batch(points: *const *mut gm_point, n: usize) -> gm_status {
    boundary("gm_revert_batch", || {
        if n == 0 {
            return Ok(());
        }
        nonnull!(points);
        // SAFETY: points non-NULL with n entries (contract).
        for p in unsafe { batch_points(points, n) }? {
            // SAFETY: non-NULL, valid, exclusive (contract); one &mut at a time.
            unsafe { point_mut(p) }.point.revert();
        }
        Ok(())
    })
}

/// Internal state variables of the latest state (trial if an update is pending, else committed),
/// in the order `gm_state_names` lists (units: Pa for stresses, dimensionless otherwise; `p` and
/// `eps_v` compression positive). `len` and `*written` count doubles; `*written` = count needed,
/// also on `GM_ERR_BUFFER_TOO_SMALL`; `values = NULL, len = 0` is a size query returning GM_OK.
/// Thread safety: not concurrently with an update of the same point.
///
/// # Safety
/// `point` NULL or valid; `values` NULL or valid for `len` doubles; `written` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_state(
    point: *const gm_point,
    values: *mut f64,
    len: usize,
    written: *mut usize,
) -> gm_status {
    boundary("gm_state", || {
        nonnull!(point, written);
        // SAFETY: checked non-NULL; valid per contract.
        let s = unsafe { point_ref(point) }.point.state();
        // SAFETY: written non-NULL; values valid for len per contract.
        unsafe { copy_out(&s, values, len, written, "doubles") }
    })
}

/// Latest stress (trial if an update is pending, else committed): Pa, tension positive,
/// Voigt (xx, yy, xy). Thread safety: not concurrently with an update of the same point.
///
/// # Safety
/// `point` NULL or valid; `stress` NULL or valid for 3 doubles.
#[no_mangle]
pub unsafe extern "C" fn gm_stress(point: *const gm_point, stress: *mut f64) -> gm_status {
    boundary("gm_stress", || {
        nonnull!(point, stress);
        // SAFETY: checked non-NULL; valid per contract.
        let s = unsafe { point_ref(point) }.point.stress();
        // SAFETY: checked non-NULL; room for 3 doubles per contract.
        unsafe { write_slice(stress, &s) };
        Ok(())
    })
}

/// Loss-of-ellipticity check of a tangent (Rice 1976), for hosts that look for shear bands: the
/// smallest determinant of the acoustic tensor `A(n) = Bᵀ D B` over band normals `n` every
/// `step_deg` degrees (`B` maps a jump `g` to the strain `sym(g ⊗ n)`). `min_det ≤ 0` means a band
/// of that orientation is admissible in a homogeneous state with incremental stiffness `D`.
/// `tangent`: 9 doubles, row-major, Voigt (xx, yy, xy) with engineering shear, Pa — as
/// `gm_update` returns it, or measured by finite differences of its stresses (the Eq. 9
/// estimate is elliptic by construction). `step_deg` in (0, 90]. On success writes `band[0]` =
/// min det A (Pa²), `band[1]` = angle of the critical normal from the x axis (deg, [0, 180)),
/// `band[2]` = inclination of the band itself from the x axis (deg, [0, 90]). Non-finite
/// entries or a bad step: `GM_ERR_INVALID_INPUT`. Pure function: thread-safe.
///
/// # Safety
/// `tangent` NULL or valid for 9 doubles; `band` NULL or valid for 3 doubles.
#[no_mangle]
pub unsafe extern "C" fn gm_critical_band(
    tangent: *const f64,
    step_deg: f64,
    band: *mut f64,
) -> gm_status {
    boundary("gm_critical_band", || {
        nonnull!(tangent, band);
        // SAFETY: checked non-NULL; 9 doubles per contract.
        let t = unsafe { std::slice::from_raw_parts(tangent, 9) };
        if !t.iter().all(|x| x.is_finite()) {
            return Err(GmError::input(format!(
                "tangent has a non-finite entry: {t:?}"
            )));
        }
        if !(step_deg > 0.0 && step_deg <= 90.0) {
            return Err(GmError::input(format!(
                "step_deg = {step_deg} must be in (0, 90]"
            )));
        }
        let d = [[t[0], t[1], t[2]], [t[3], t[4], t[5]], [t[6], t[7], t[8]]];
        let c = crate::rve::critical_band(&d, step_deg);
        // SAFETY: checked non-NULL; room for 3 doubles per contract.
        unsafe { write_slice(band, &[c.min_det, c.normal_deg, c.inclination_deg]) };
        Ok(())
    })
}

/// Save the COMMITTED state of a point (a pending trial is not saved) into a versioned,
/// checksummed envelope (see `grainmat::material::persist`). `len`/`*written` count bytes;
/// `*written` = bytes needed, also on `GM_ERR_BUFFER_TOO_SMALL`; `buf = NULL, len = 0` is a size
/// query returning GM_OK. The buffer is caller-owned. Thread safety: not concurrently with an
/// update of the same point.
///
/// # Safety
/// `point` NULL or valid; `buf` NULL or valid for `len` bytes; `written` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_point_save(
    point: *const gm_point,
    buf: *mut u8,
    len: usize,
    written: *mut usize,
) -> gm_status {
    boundary("gm_point_save", || {
        nonnull!(point, written);
        // SAFETY: checked non-NULL; valid per contract.
        let p = unsafe { point_ref(point) };
        let bytes = persist::seal(p.law, &p.point.save_payload()?);
        // SAFETY: written non-NULL; buf valid for len per contract.
        unsafe { copy_out(&bytes, buf, len, written, "bytes") }
    })
}

/// Create a point from a buffer written by `gm_point_save`. The buffer must come from a point of
/// the same law and a compatible grainmat version: otherwise `GM_ERR_VERSION_MISMATCH`; a damaged
/// or truncated buffer gives `GM_ERR_CORRUPT_DATA`. The loaded point has no pending trial and
/// continues exactly (bitwise) as the saved one would have. The model supplies the parameters.
///
/// Ownership: `buf` is borrowed; on success `*out` receives a new caller-owned point (free with
/// `gm_point_free`), not written on error. Thread-safe.
///
/// # Safety
/// `model` NULL or valid; `buf` NULL or valid for `len` bytes; `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_point_load(
    model: *const gm_model,
    buf: *const u8,
    len: usize,
    out: *mut *mut gm_point,
) -> gm_status {
    boundary("gm_point_load", || {
        nonnull!(model, buf, out);
        // SAFETY: checked non-NULL; valid per contract.
        let m = unsafe { model_ref(model) };
        // SAFETY: buf non-NULL with len readable bytes (contract).
        let bytes = unsafe { std::slice::from_raw_parts(buf, len) };
        let payload = persist::open(bytes, m.shared.model.law())?;
        let _ = crate::dem::assembly::take_load_refusal();
        let p = m.shared.model.load_point(payload).map_err(|e| {
            match crate::dem::assembly::take_load_refusal() {
                Some(why) if e.kind == ErrorKind::CorruptData => {
                    GmError::new(e.kind, format!("{}: {why}", e.message))
                }
                _ => e,
            }
        })?;
        check_loaded(p.as_ref(), m.shared.model.state_names().len())?;
        let h = new_point_handle(&m.shared, p);
        // SAFETY: out checked non-NULL; writable.
        unsafe { write_one(out, h) };
        Ok(())
    })
}

/// What every law's loaded point must satisfy before it is handed out (the laws check their own
/// payloads' structure; this is the common last line): finite stress, state and RVE geometry,
/// and the state vector its model names. A failure is `CorruptData`.
fn check_loaded(p: &dyn MaterialPoint, state_len: usize) -> GmResult<()> {
    let corrupt = |what: &str| {
        GmError::new(
            ErrorKind::CorruptData,
            format!("saved point decodes to a state with {what}: the buffer is damaged"),
        )
    };
    if !crate::math::all_finite(&p.stress()) {
        return Err(corrupt("a non-finite stress"));
    }
    let s = p.state();
    if s.len() != state_len {
        return Err(corrupt(&format!(
            "{} state variables ({state_len} expected)",
            s.len()
        )));
    }
    if !s.iter().all(|v| v.is_finite()) {
        return Err(corrupt("a non-finite state variable"));
    }
    if !p.particles().iter().flatten().all(|v| v.is_finite()) {
        return Err(corrupt("a non-finite disc position or radius"));
    }
    if !p.contacts().iter().flatten().all(|v| v.is_finite()) {
        return Err(corrupt("a non-finite contact"));
    }
    Ok(())
}

/// Particles of the point's RVE in its latest state, 3 doubles per disc: x, y, r (m).
/// `len`/`*written` count doubles (query with NULL/0 → GM_OK). Empty for closed-form laws.
/// Thread safety: not concurrently with an update of the same point.
///
/// # Safety
/// `point` NULL or valid; `xyr` NULL or valid for `len` doubles; `written` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_point_particles(
    point: *const gm_point,
    xyr: *mut f64,
    len: usize,
    written: *mut usize,
) -> gm_status {
    boundary("gm_point_particles", || {
        nonnull!(point, written);
        // SAFETY: checked non-NULL; valid per contract.
        let v: Vec<f64> = unsafe { point_ref(point) }
            .point
            .particles()
            .into_iter()
            .flatten()
            .collect();
        // SAFETY: written non-NULL; xyr valid for len per contract.
        unsafe { copy_out(&v, xyr, len, written, "doubles") }
    })
}

/// Contacts of the point's RVE in its latest state, 5 doubles per contact: x1, y1, x2, y2 (m,
/// centres of the two discs, the second possibly a periodic image) and the normal force fn (N).
/// `len`/`*written` count doubles (query with NULL/0 → GM_OK). Empty for closed-form laws.
/// Thread safety: not concurrently with an update of the same point.
///
/// # Safety
/// `point` NULL or valid; `c` NULL or valid for `len` doubles; `written` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_point_contacts(
    point: *const gm_point,
    c: *mut f64,
    len: usize,
    written: *mut usize,
) -> gm_status {
    boundary("gm_point_contacts", || {
        nonnull!(point, written);
        // SAFETY: checked non-NULL; valid per contract.
        let v: Vec<f64> = unsafe { point_ref(point) }
            .point
            .contacts()
            .into_iter()
            .flatten()
            .collect();
        // SAFETY: written non-NULL; c valid for len per contract.
        unsafe { copy_out(&v, c, len, written, "doubles") }
    })
}

/// Copy this thread's last error message (of the latest failing `gm_` call on this thread;
/// successful calls leave it unchanged; empty if none) into `buf`, truncated to `len - 1` bytes
/// and always NUL-terminated when `len > 0`. Returns the bytes needed for the whole message
/// including the NUL, so `gm_last_error(NULL, 0)` queries the size. Thread-safe (per thread).
///
/// # Safety
/// `buf` must be NULL or valid for `len` bytes.
#[no_mangle]
pub unsafe extern "C" fn gm_last_error(buf: *mut c_char, len: usize) -> usize {
    catch_unwind(AssertUnwindSafe(|| {
        let msg = LAST_ERROR
            .try_with(|e| e.borrow().clone())
            .unwrap_or_default();
        let bytes = msg.as_bytes();
        if !buf.is_null() && len > 0 {
            let n = bytes.len().min(len - 1);
            // SAFETY: buf valid for len > n bytes (contract).
            unsafe {
                write_slice(buf.cast::<u8>(), &bytes[..n]);
                write_one(buf.add(n), 0);
            }
        }
        bytes.len() + 1
    }))
    .unwrap_or(0)
}

pub mod safe;
pub mod umat;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Voigt;

    /// A law whose update panics when dstrain[0] > 0: stands in for a bug in a law.
    struct PanicModel;
    struct PanicPoint(Voigt);

    impl MaterialPoint for PanicPoint {
        fn update(&mut self, d: &Voigt) -> GmResult<Response> {
            if d[0] > 0.0 {
                panic!("law bug on purpose");
            }
            self.0 = *d;
            Ok(Response {
                stress: *d,
                tangent: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                step_ratio: 1.0,
            })
        }
        fn commit(&mut self) {}
        fn revert(&mut self) {}
        fn state(&self) -> Vec<f64> {
            vec![]
        }
        fn stress(&self) -> Voigt {
            self.0
        }
        fn save_payload(&self) -> GmResult<Vec<u8>> {
            Ok(vec![])
        }
    }

    impl Model for PanicModel {
        fn law(&self) -> &'static str {
            "panic_test"
        }
        fn state_names(&self) -> Vec<&'static str> {
            vec![]
        }
        fn init_point(&self, _: u64) -> GmResult<Box<dyn MaterialPoint>> {
            Ok(Box::new(PanicPoint([0.0; 3])))
        }
        fn load_point(&self, _: &[u8]) -> GmResult<Box<dyn MaterialPoint>> {
            self.init_point(0)
        }
        fn threads(&self) -> usize {
            2
        }
    }

    #[test]
    fn panics_become_internal_errors_in_single_and_batch_calls() {
        let shared = Arc::new(ModelShared {
            model: Box::new(PanicModel),
            threads: 2,
            pool: OnceLock::new(),
        });
        let pts: Vec<*mut gm_point> = (0..4)
            .map(|_| new_point_handle(&shared, shared.model.init_point(0).unwrap()))
            .collect();
        let (mut s, mut t, mut r) = ([7.0; 3], [7.0; 9], 7.0);
        let bad = [1.0, 0.0, 0.0];
        // SAFETY: live handle and local buffers.
        let st = unsafe { gm_update(pts[0], bad.as_ptr(), s.as_mut_ptr(), t.as_mut_ptr(), &mut r) };
        assert_eq!(st, GM_ERR_INTERNAL);
        assert!(safe::last_error().contains("law bug on purpose"));
        assert_eq!((s, r), ([7.0; 3], 7.0), "outputs written on a panic");

        let mut de = [-1e-3; 12];
        de[6] = 1.0; // point 2 panics
        let (mut bs, mut bt, mut br, mut each) =
            (vec![0.0; 12], vec![0.0; 36], vec![0.0; 4], vec![99; 4]);
        // SAFETY: live, distinct handles; buffers sized for 4 points.
        let st = unsafe {
            gm_update_batch(
                pts.as_ptr(),
                4,
                de.as_ptr(),
                bs.as_mut_ptr(),
                bt.as_mut_ptr(),
                br.as_mut_ptr(),
                each.as_mut_ptr(),
            )
        };
        assert_eq!(st, GM_ERR_INTERNAL);
        assert_eq!(each, vec![GM_OK, GM_OK, GM_ERR_INTERNAL, GM_OK]);
        assert_eq!(&bs[6..9], &[0.0; 3]);
        assert_eq!(&bs[9..12], &[-1e-3; 3]);
        assert!(safe::last_error().contains("point 2"));
        for p in pts {
            // SAFETY: each handle freed once.
            unsafe { gm_point_free(p) };
        }
    }

    #[test]
    fn status_mapping_is_one_to_one() {
        use ErrorKind::*;
        let kinds = [
            NullArgument,
            InvalidScene,
            InvalidInput,
            RveFailure,
            BufferTooSmall,
            VersionMismatch,
            CorruptData,
            InvalidState,
            Io,
            Internal,
            IncrementTooLarge,
        ];
        let codes: Vec<gm_status> = kinds.iter().map(|&k| status_of(k)).collect();
        assert_eq!(codes, (1..=11).collect::<Vec<_>>());
        for (k, &code) in kinds.iter().zip(&codes) {
            assert_eq!(kind_of_status(code), *k);
        }
        // Names: from the table, matching the constant names; unknown values named as such.
        let name = |s| {
            // SAFETY: gm_status_name returns a static NUL-terminated string.
            unsafe { CStr::from_ptr(gm_status_name(s)) }
                .to_str()
                .unwrap()
                .to_string()
        };
        assert_eq!(name(GM_OK), "GM_OK");
        assert_eq!(name(GM_ERR_RVE_FAILURE), "GM_ERR_RVE_FAILURE");
        assert_eq!(
            name(GM_ERR_INCREMENT_TOO_LARGE),
            "GM_ERR_INCREMENT_TOO_LARGE"
        );
        assert_eq!(name(12), "GM_UNKNOWN_STATUS");
        assert_eq!(name(u32::MAX), "GM_UNKNOWN_STATUS");
        let retry: Vec<gm_status> = (0..=12)
            .filter(|&s| gm_status_is_retryable(s) == 1)
            .collect();
        assert_eq!(retry, vec![GM_ERR_RVE_FAILURE, GM_ERR_INCREMENT_TOO_LARGE]);
        for k in 0..3 {
            assert!(tangent_kind_from_u32(k).is_ok());
        }
        assert_eq!(tangent_kind_from_u32(3).unwrap_err().kind, InvalidInput);
    }
}
