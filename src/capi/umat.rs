//! Abaqus-convention UMAT entry point over grainmat points: `gm_umat`, with the exact argument
//! list of Abaqus' `SUBROUTINE UMAT` (all arguments by reference, the hidden CMNAME length last).
//! `bindings/umat/umat.c` is a 3-line shim defining the Fortran symbol `umat_` that forwards to
//! it, so the library itself does not export a `umat_` that could clash with a host's own.
//!
//! Mapping (see `bindings/umat/README.md`):
//! - Components (NTENS = 4: 11, 22, 33, 12; NTENS = 6: 11, 22, 33, 12, 13, 23), engineering shear.
//!   grainmat is plane strain: DSTRAN(3), and DSTRAN(5..6) for NTENS = 6, must be 0.
//! - DSTRAN → the total increment (xx, yy, xy); STRESS(1, 2, 4) ← σ; STRESS(3) ← state `sigma_zz`
//!   when the law reports it (else unchanged); STRESS(5, 6) ← 0.
//! - DDSDDE (NTENS×NTENS, column-major): the in-plane 3×3 tangent at rows/cols (1, 2, 4); the
//!   out-of-plane diagonal entries (3,3), (5,5), (6,6) are set to D(1,1), D(4,4), D(4,4) so the
//!   matrix stays regular; the rest 0.
//! - STATEV(1..min(NSTATV, count)) ← the point state in `gm_state_names` order (p, q, eps_v, ...).
//! - PNEWDT ← min(PNEWDT, step_ratio); on any error PNEWDT ← min(PNEWDT, 0.25), outputs untouched,
//!   message on stderr and in `gm_last_error`.
//! - Points are keyed by (CMNAME, NOEL, NPT). A call whose (KSTEP, KINC) differs from the pending
//!   trial's and whose TIME(2) is later commits that trial first (the previous increment converged);
//!   any other call (a Newton iteration, or a retry of the same increment after a cut-back)
//!   restarts from the committed state, i.e. reverts.
//! - Model per CMNAME: the scene file named by env `GRAINMAT_SCENE`, else from PROPS:
//!   NPROPS = 2 → linear_elastic (E, ν); NPROPS ≥ 5 → drucker_prager (E, ν, φ°, ψ°, c, [H]).

use super::{boundary, gm_status};
use crate::error::{ErrorKind, GmError, GmResult};
use crate::material::{MaterialPoint, Model};
use std::collections::HashMap;
use std::ffi::{c_char, c_int};
use std::sync::{Arc, Mutex, OnceLock};

struct UmatPoint {
    point: Box<dyn MaterialPoint>,
    /// (KSTEP, KINC, TIME(2)) of the pending trial.
    pending: Option<(c_int, c_int, f64)>,
}

#[derive(Default)]
struct Registry {
    models: HashMap<String, Arc<dyn Model>>,
    points: HashMap<(String, c_int, c_int), Arc<Mutex<UmatPoint>>>,
}

fn registry() -> &'static Mutex<Registry> {
    static R: OnceLock<Mutex<Registry>> = OnceLock::new();
    R.get_or_init(Default::default)
}

fn model_from_props(props: &[f64]) -> GmResult<Box<dyn Model>> {
    let scene = match props.len() {
        2 => format!(
            "[law]\nkind = \"linear_elastic\"\nyoung = {:e}\npoisson = {:e}\n",
            props[0], props[1]
        ),
        n if n >= 5 => format!(
            "tangent = \"consistent\"\n[law]\nkind = \"drucker_prager\"\nyoung = {:e}\npoisson = {:e}\n\
             friction_angle = {:e}\ndilation_angle = {:e}\ncohesion = {:e}\nhardening = {:e}\n",
            props[0],
            props[1],
            props[2],
            props[3],
            props[4],
            props.get(5).copied().unwrap_or(0.0)
        ),
        n => {
            return Err(GmError::scene(format!(
                "UMAT: set GRAINMAT_SCENE to a scene file, or give PROPS = (E, nu) [2] or \
                 (E, nu, phi, psi, c[, H]) [5-6]; got NPROPS = {n}"
            )))
        }
    };
    crate::material::model_from_text(&scene)
}

fn get_point(
    name: &str,
    props: &[f64],
    noel: c_int,
    npt: c_int,
) -> GmResult<Arc<Mutex<UmatPoint>>> {
    let mut reg = registry().lock().unwrap_or_else(|e| e.into_inner());
    let key = (name.to_string(), noel, npt);
    if let Some(p) = reg.points.get(&key) {
        return Ok(p.clone());
    }
    let model = match reg.models.get(name) {
        Some(m) => m.clone(),
        None => {
            let m: Arc<dyn Model> = match std::env::var_os("GRAINMAT_SCENE") {
                Some(path) => {
                    let text = std::fs::read_to_string(&path).map_err(|e| {
                        GmError::new(
                            ErrorKind::Io,
                            format!(
                                "UMAT: cannot read GRAINMAT_SCENE={}: {e}",
                                path.to_string_lossy()
                            ),
                        )
                    })?;
                    crate::material::model_from_text(&text)?.into()
                }
                None => model_from_props(props)?.into(),
            };
            reg.models.insert(name.to_string(), m.clone());
            m
        }
    };
    let id = ((noel as u32 as u64) << 32) | npt as u32 as u64;
    let p = Arc::new(Mutex::new(UmatPoint {
        point: model.init_point(id)?,
        pending: None,
    }));
    reg.points.insert(key, p.clone());
    Ok(p)
}

/// Forget every UMAT point and model (e.g. between two analyses in one process).
/// Must not run concurrently with `gm_umat`.
#[no_mangle]
pub extern "C" fn gm_umat_reset() {
    let _ = std::panic::catch_unwind(|| {
        let mut reg = registry().lock().unwrap_or_else(|e| e.into_inner());
        reg.points.clear();
        reg.models.clear();
    });
}

/// Abaqus UMAT over grainmat points (call it from a `umat_` shim; see `bindings/umat/umat.c`).
/// Arguments exactly as Abaqus `SUBROUTINE UMAT`, each by reference, then the hidden length of
/// CMNAME. Units: those of the host (SI expected by the grainmat laws). Arrays are column-major,
/// NTENS = 4 or 6, engineering shear, order 11, 22, 33, 12, 13, 23. SSE, SPD, SCD, RPL and the
/// temperature derivatives are not written. See the module documentation for the mapping,
/// commit/revert inference and model selection. Errors set PNEWDT < 1 and leave the outputs
/// untouched. Thread-safe: different (NOEL, NPT) may be processed concurrently.
///
/// # Safety
/// Pointers as Abaqus passes them: STRESS, DDSDDE, DSTRAN of size NTENS / NTENS² / NTENS,
/// STATEV of NSTATV, PROPS of NPROPS, TIME of 2, CMNAME of `cmname_len` bytes; unused arguments
/// may be NULL.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn gm_umat(
    stress: *mut f64,
    statev: *mut f64,
    ddsdde: *mut f64,
    sse: *mut f64,
    spd: *mut f64,
    scd: *mut f64,
    rpl: *mut f64,
    ddsddt: *mut f64,
    drplde: *mut f64,
    drpldt: *mut f64,
    stran: *const f64,
    dstran: *const f64,
    time: *const f64,
    dtime: *const f64,
    temp: *const f64,
    dtemp: *const f64,
    predef: *const f64,
    dpred: *const f64,
    cmname: *const c_char,
    ndi: *const c_int,
    nshr: *const c_int,
    ntens: *const c_int,
    nstatv: *const c_int,
    props: *const f64,
    nprops: *const c_int,
    coords: *const f64,
    drot: *const f64,
    pnewdt: *mut f64,
    celent: *const f64,
    dfgrd0: *const f64,
    dfgrd1: *const f64,
    noel: *const c_int,
    npt: *const c_int,
    layer: *const c_int,
    kspt: *const c_int,
    kstep: *const c_int,
    kinc: *const c_int,
    cmname_len: usize,
) {
    let _unused = (
        sse, spd, scd, rpl, ddsddt, drplde, drpldt, stran, dtime, temp, dtemp, predef, dpred, ndi,
        nshr, coords, drot, celent, dfgrd0, dfgrd1, layer, kspt,
    );
    let status: gm_status = boundary("gm_umat", || {
        nonnull!(
            stress, ddsdde, dstran, time, ntens, nstatv, nprops, pnewdt, noel, npt, kstep, kinc
        );
        // SAFETY: all scalars checked non-NULL and passed by reference by the host.
        let (nt, nsv, np, el, ip, ks, ki) =
            unsafe { (*ntens, *nstatv, *nprops, *noel, *npt, *kstep, *kinc) };
        if nt != 4 && nt != 6 {
            return Err(GmError::input(format!(
                "UMAT: NTENS must be 4 or 6, got {nt}"
            )));
        }
        let nt = nt as usize;
        let nsv = nsv.max(0) as usize;
        let np = np.max(0) as usize;
        if nsv > 0 {
            nonnull!(statev);
        }
        if np > 0 {
            nonnull!(props);
        }
        // SAFETY: DSTRAN has NTENS entries, TIME 2, PROPS NPROPS (host contract).
        let (d, t, pr) = unsafe {
            (
                std::slice::from_raw_parts(dstran, nt).to_vec(),
                std::slice::from_raw_parts(time, 2).to_vec(),
                if np > 0 {
                    std::slice::from_raw_parts(props, np).to_vec()
                } else {
                    Vec::new()
                },
            )
        };
        let name = if cmname.is_null() {
            String::new()
        } else {
            // SAFETY: CMNAME has cmname_len bytes (Fortran hidden length).
            let b = unsafe { std::slice::from_raw_parts(cmname.cast::<u8>(), cmname_len) };
            String::from_utf8_lossy(b).trim_end().to_string()
        };
        let out_of_plane: f64 = [2usize, 4, 5]
            .iter()
            .filter(|&&i| i < nt)
            .map(|&i| d[i].abs())
            .fold(0.0, f64::max);
        if out_of_plane > 1e-12 {
            return Err(GmError::input(format!(
                "UMAT: grainmat laws are plane strain; DSTRAN(3/5/6) must be 0, got {d:?}"
            )));
        }
        let de = [d[0], d[1], d[3]];
        let entry = get_point(&name, &pr, el, ip)?;
        let mut up = entry.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((pks, pki, pt)) = up.pending {
            if (pks, pki) != (ks, ki) && t[1] > pt {
                up.point.commit();
                up.pending = None;
            }
        }
        let r = super::update_point_box(&mut up.point, &de)?;
        up.pending = Some((ks, ki, t[1]));
        let state = up.point.state();
        let names = entry_names(&name)?;
        let szz = names
            .iter()
            .position(|n| *n == "sigma_zz")
            .map(|k| state[k]);
        drop(up);
        // Copy out.
        let mut s = [0.0; 6];
        // SAFETY: STRESS has NTENS entries.
        unsafe { std::ptr::copy_nonoverlapping(stress, s.as_mut_ptr(), nt) };
        s[0] = r.stress[0];
        s[1] = r.stress[1];
        if let Some(z) = szz {
            s[2] = z;
        }
        s[3] = r.stress[2];
        if nt == 6 {
            s[4] = 0.0;
            s[5] = 0.0;
        }
        let idx = [0usize, 1, 3];
        let mut dd = vec![0.0; nt * nt];
        for (i, &ri) in idx.iter().enumerate() {
            for (j, &cj) in idx.iter().enumerate() {
                dd[ri + cj * nt] = r.tangent[i][j];
            }
        }
        dd[2 + 2 * nt] = r.tangent[0][0];
        if nt == 6 {
            dd[4 + 4 * nt] = r.tangent[2][2];
            dd[5 + 5 * nt] = r.tangent[2][2];
        }
        // SAFETY: sizes NTENS, NTENS², NSTATV, 1 (host contract); sources are locals.
        unsafe {
            super::write_slice(stress, &s[..nt]);
            super::write_slice(ddsdde, &dd);
            let k = nsv.min(state.len());
            if k > 0 {
                super::write_slice(statev, &state[..k]);
            }
            if r.step_ratio < 1.0 {
                *pnewdt = pnewdt.read().min(r.step_ratio);
            }
        }
        Ok(())
    });
    if status != super::GM_OK {
        let mut buf = vec![0u8; 512];
        // SAFETY: buf is our own 512-byte buffer.
        let n = unsafe { super::gm_last_error(buf.as_mut_ptr().cast(), buf.len()) };
        buf.truncate(n.min(512).saturating_sub(1));
        eprintln!(
            "grainmat UMAT: status {status}: {}",
            String::from_utf8_lossy(&buf)
        );
        if !pnewdt.is_null() {
            // SAFETY: PNEWDT is a host scalar passed by reference.
            unsafe { *pnewdt = pnewdt.read().min(0.25) };
        }
    }
}

fn entry_names(name: &str) -> GmResult<Vec<&'static str>> {
    let reg = registry().lock().unwrap_or_else(|e| e.into_inner());
    reg.models
        .get(name)
        .map(|m| m.state_names())
        .ok_or_else(|| GmError::new(ErrorKind::Internal, "UMAT model vanished"))
}
