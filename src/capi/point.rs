//! Material points: create, free, update (with a tangent kind), commit, revert, read the state
//! and stress, save and load, and the RVE's particles and contacts.

use super::*;

/// Tangent kind: the elastic estimate (closed-form elasticity; Eq. 9 of Guo & Zhao for the DEM RVE).
pub const GM_TANGENT_ELASTIC: u32 = 0;
/// Tangent kind: the consistent (algorithmic) tangent; by perturbation for the DEM RVE.
pub const GM_TANGENT_CONSISTENT: u32 = 1;
/// Tangent kind: a secant estimate (laws without one return their elastic tangent).
pub const GM_TANGENT_SECANT: u32 = 2;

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

// ---------------------------------------------------------------------------------------------
// Points.

pub(super) fn new_point_handle(
    shared: &Arc<ModelShared>,
    point: Box<dyn MaterialPoint>,
) -> *mut gm_point {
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

pub(super) fn update_point(
    p: &mut gm_point,
    de: &[f64; 3],
    kind: Option<TangentKind>,
) -> GmResult<Response> {
    update_material(p.point.as_mut(), de, kind)
}

pub(super) fn update_point_box(
    p: &mut Box<dyn MaterialPoint>,
    de: &[f64; 3],
) -> GmResult<Response> {
    update_material(p.as_mut(), de, None)
}

/// Update and refuse non-finite results (the trial is dropped then).
pub(super) fn update_material(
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
    if !p.state_is_finite() {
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

/// One internal variable of the latest state: `*value = ` the variable at `index` in
/// `gm_state_names` order (bitwise what `gm_state` gives there). Cheaper than `gm_state` for
/// variables a law knows without its full read-out — for `dem_rve`: `dem_steps`, `contacts`
/// and the strains (fabric, coordination and the rest are computed when first read). An index
/// at or past `gm_model_state_count` is `GM_ERR_INVALID_INPUT` (`*value` not written).
/// Thread safety: not concurrently with an update of the same point.
///
/// # Safety
/// `point` NULL or valid; `value` NULL or valid for one double.
#[no_mangle]
pub unsafe extern "C" fn gm_state_value(
    point: *const gm_point,
    index: usize,
    value: *mut f64,
) -> gm_status {
    boundary("gm_state_value", || {
        nonnull!(point, value);
        // SAFETY: checked non-NULL; valid per contract.
        let p = unsafe { point_ref(point) };
        let v = p.point.state_value(index).ok_or_else(|| {
            GmError::new(
                ErrorKind::InvalidInput,
                format!("gm_state_value: index {index} is past the law's state variables"),
            )
        })?;
        // SAFETY: value non-NULL; writable per contract.
        unsafe { write_one(value, v) };
        Ok(())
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
pub(super) fn check_loaded(p: &dyn MaterialPoint, state_len: usize) -> GmResult<()> {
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
