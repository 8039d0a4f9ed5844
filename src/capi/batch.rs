//! Batches: update, commit or revert `n` distinct points at once on the model's thread pool.

use super::*;

/// Read the `n` point handles of a batch, refusing NULL entries and repeated points.
///
/// # Safety
/// `points` non-NULL with `n` readable handle pointers.
pub(super) unsafe fn batch_points(
    points: *const *mut gm_point,
    n: usize,
) -> GmResult<Vec<*mut gm_point>> {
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

pub(super) fn check_len(n: usize, per: usize) -> GmResult<usize> {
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
