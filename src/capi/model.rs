//! Versions and models: build a model from a scene, free it, query its state layout and law.

use super::*;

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
        let (model, warnings) = crate::material::model_and_warnings_from_text(text)?;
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
                warnings,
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

pub(super) fn threads_from_env() -> GmResult<usize> {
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

/// Warnings of the model's scene, one per line, separated by '\n' and NUL-terminated (""
/// when there are none): settings that run but may surprise, e.g. a DEM strain per step above
/// one contact strain (rate-dependent updates) or a mean overlap above 2 % of the radius. A
/// host should show them to its user once. `*written` = bytes needed including the NUL, also
/// on `GM_ERR_BUFFER_TOO_SMALL`; `buf = NULL, len = 0` is a size query returning GM_OK.
/// Thread-safe.
///
/// # Safety
/// `model` NULL or valid; `buf` NULL or valid for `len` bytes; `written` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn gm_model_warnings(
    model: *const gm_model,
    buf: *mut c_char,
    len: usize,
    written: *mut usize,
) -> gm_status {
    boundary("gm_model_warnings", || {
        nonnull!(model, written);
        // SAFETY: checked non-NULL; valid per contract.
        let m = unsafe { model_ref(model) };
        let mut text = m.shared.warnings.join("\n").into_bytes();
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
