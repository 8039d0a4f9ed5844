//! The opaque handles (`gm_model`, `gm_point`) and the small pointer helpers: the only places
//! that dereference caller memory.

use super::*;

/// Shared, immutable part of a model: the law and its batch thread pool.
pub(super) struct ModelShared {
    pub(super) model: Box<dyn Model>,
    /// Batch worker threads; 0 = all cores.
    pub(super) threads: usize,
    pub(super) pool: OnceLock<Result<rayon::ThreadPool, String>>,
    /// Warnings of the scene (see `grainmat::material::scene_warnings`).
    pub(super) warnings: Vec<String>,
}

impl ModelShared {
    pub(super) fn pool(&self) -> GmResult<&rayon::ThreadPool> {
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
    pub(super) shared: Arc<ModelShared>,
}

/// Opaque handle to one material point (Gauss point) with a committed and a trial state.
/// Used by one thread at a time; different points may be used concurrently from any threads.
/// Created by `gm_init_point` or `gm_point_load`, freed by `gm_point_free`.
pub struct gm_point {
    pub(super) point: Box<dyn MaterialPoint>,
    pub(super) law: &'static str,
    pub(super) shared: Arc<ModelShared>,
}

/// Borrow a model handle.
///
/// # Safety
/// `m` must be a valid, non-NULL model handle.
pub(super) unsafe fn model_ref<'a>(m: *const gm_model) -> &'a gm_model {
    // SAFETY: forwarded caller guarantee.
    unsafe { &*m }
}

/// Borrow a point handle.
///
/// # Safety
/// `p` must be a valid, non-NULL point handle.
pub(super) unsafe fn point_ref<'a>(p: *const gm_point) -> &'a gm_point {
    // SAFETY: forwarded caller guarantee.
    unsafe { &*p }
}

/// Borrow a point handle mutably.
///
/// # Safety
/// `p` must be a valid, non-NULL point handle not used by any other thread during the call.
pub(super) unsafe fn point_mut<'a>(p: *mut gm_point) -> &'a mut gm_point {
    // SAFETY: forwarded caller guarantee (one thread at a time per point).
    unsafe { &mut *p }
}

// ---------------------------------------------------------------------------------------------
// Small pointer helpers: the only places that dereference caller memory.

/// Read `N` doubles from `p`.
///
/// # Safety
/// `p` must be non-NULL and point to `N` readable doubles.
pub(super) unsafe fn read_array<const N: usize>(p: *const f64) -> [f64; N] {
    let mut out = [0.0; N];
    // SAFETY: the caller guarantees `p` points to N readable doubles; `out` is a distinct local.
    unsafe { std::ptr::copy_nonoverlapping(p, out.as_mut_ptr(), N) };
    out
}

/// Write `v` to `p`.
///
/// # Safety
/// `p` must be non-NULL and point to `v.len()` writable `T`s not overlapping `v`.
pub(super) unsafe fn write_slice<T: Copy>(p: *mut T, v: &[T]) {
    // SAFETY: the caller guarantees room for v.len() elements; `v` is our own memory.
    unsafe { std::ptr::copy_nonoverlapping(v.as_ptr(), p, v.len()) };
}

/// Write one value to `p`.
///
/// # Safety
/// `p` must be non-NULL, aligned and writable.
pub(super) unsafe fn write_one<T>(p: *mut T, v: T) {
    // SAFETY: guaranteed by the caller.
    unsafe { p.write(v) };
}

pub(super) fn flatten_tangent(d: &[[f64; 3]; 3]) -> [f64; 9] {
    [
        d[0][0], d[0][1], d[0][2], d[1][0], d[1][1], d[1][2], d[2][0], d[2][1], d[2][2],
    ]
}

/// Copy a response into the caller's three outputs.
///
/// # Safety
/// `stress` (3), `tangent` (9) and `step_ratio` (1) must be valid for writes.
pub(super) unsafe fn write_response(
    r: &Response,
    stress: *mut f64,
    tangent: *mut f64,
    step_ratio: *mut f64,
) {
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
pub(super) unsafe fn copy_out<T: Copy>(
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
