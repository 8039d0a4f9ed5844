//! Status codes: the one status table, the lookups derived from it, the panic boundary every
//! export runs in, and the thread's last error message.

use super::*;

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

/// Map an [`ErrorKind`] onto its `gm_status` (one-to-one, from [`STATUS_TABLE`]).
pub fn status_of(kind: ErrorKind) -> gm_status {
    STATUS_TABLE
        .iter()
        .find(|s| s.kind == Some(kind))
        .map_or(GM_ERR_INTERNAL, |s| s.code)
}

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

pub(super) fn set_last_error(mut msg: String) {
    // A message quotes hostile input (a law name from a damaged save, scene text): a NUL in
    // it would cut the C string short of the size gm_last_error reports.
    if msg.contains('\0') {
        msg = msg.replace('\0', "\\0");
    }
    // try_with: during thread teardown the slot may be gone; losing the message is fine.
    let _ = LAST_ERROR.try_with(|e| *e.borrow_mut() = msg);
}

pub(super) fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}

/// Run `f` behind the panic boundary, record a failure's message, return its status.
pub(super) fn boundary(name: &str, f: impl FnOnce() -> GmResult<()>) -> gm_status {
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
