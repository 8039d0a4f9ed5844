//! Abaqus-convention UMAT entry point over grainmat points: `gm_umat`, with the exact argument
//! list of Abaqus' `SUBROUTINE UMAT` (all arguments by reference, the hidden CMNAME length last,
//! read as a C `int`). `bindings/umat/umat.c` is a 3-line shim defining the Fortran symbol `umat_`
//! that forwards to it, so the library itself does not export a `umat_` that could clash with a
//! host's own. Checked against a real host, CalculiX 2.20 (`tests/host_calculix.rs`).
//!
//! Mapping (see `bindings/umat/README.md`):
//! - Components (NTENS = 4: 11, 22, 33, 12; NTENS = 6: 11, 22, 33, 12, 13, 23), engineering shear.
//!   grainmat is plane strain: DSTRAN(3), and DSTRAN(5..6) for NTENS = 6 (a 3-D element, e.g.
//!   CalculiX's expansion of CPE4 into C3D8), must be 0 up to round-off (1e-9 of the in-plane
//!   increment, or 1e-14 absolute).
//! - DSTRAN → the total increment (xx, yy, xy) = (1, 2, 4); STRESS(1, 2, 4) ← σ; STRESS(3) ←
//!   state `sigma_zz` when the law reports it (else unchanged); STRESS(5, 6) ← 0.
//! - DDSDDE (NTENS×NTENS, column-major, all entries written): the in-plane 3×3 tangent at
//!   rows/cols (1, 2, 4); the out-of-plane part is that of an isotropic body with the in-plane
//!   tangent's averages (`M = (D11 + D22)/2` at (3,3), `λ = (D12 + D21)/2` at (1,3), (3,1), (2,3),
//!   (3,2), `G = D44` at (5,5), (6,6)), zero elsewhere: exact for `linear_elastic`, regular for
//!   every law, and without influence on a plane-strain solution (those strains are constrained).
//! - STATEV(1..min(NSTATV, count)) ← the point state in `gm_state_names` order (p, q, eps_v, ...).
//! - PNEWDT: when the law asks for a smaller step (`step_ratio < 1`) or on any error (ratio 0.25,
//!   outputs untouched, message on stderr with the status name and whether a smaller increment can
//!   help — `gm_status_is_retryable` —, and in `gm_last_error`), with `r = clamp(0.9·ratio,
//!   0.01, 0.9)`: PNEWDT ← r if PNEWDT ≤ 0 on entry (CalculiX passes −1: any positive value asks
//!   for a retry with DTIME·PNEWDT), else min(PNEWDT, r) (Abaqus passes a large value; another
//!   point may have lowered it). Left untouched otherwise.
//! - Points are keyed by (CMNAME, NOEL, NPT). A call whose (KSTEP, KINC) differs from the pending
//!   trial's and whose TIME(2) is later commits that trial first (the previous increment converged);
//!   any other call (a Newton iteration, or a retry of the same increment after a cut-back)
//!   restarts from the committed state, i.e. reverts. A call repeating the pending trial's
//!   (KSTEP, KINC, TIME(2), DSTRAN) bit for bit returns its result again without recomputing it.
//! - Model per CMNAME: the scene file named by env `GRAINMAT_SCENE`, else from PROPS:
//!   NPROPS = 2 → linear_elastic (E, ν); NPROPS ≥ 5 → drucker_prager (E, ν, φ°, ψ°, c, [H]).
//! - Env `GRAINMAT_UMAT_TRACE=path`: one line per call appended to `path` (see README).

use super::{boundary, gm_status};
use crate::error::{ErrorKind, GmError, GmResult};
use crate::material::{MaterialPoint, Model, Response};
use std::collections::HashMap;
use std::ffi::{c_char, c_int};
use std::io::Write as _;
use std::sync::{Arc, Mutex, OnceLock};

/// The pending trial of a point: when it was computed and what it returned.
#[derive(Clone)]
struct Trial {
    /// (KSTEP, KINC, TIME(2)).
    key: (c_int, c_int, f64),
    /// DSTRAN (in-plane) bit patterns.
    de: [u64; 3],
    response: Response,
    state: Vec<f64>,
}

struct UmatPoint {
    point: Box<dyn MaterialPoint>,
    pending: Option<Trial>,
    /// Index of `sigma_zz` in the state, if the law reports it.
    szz: Option<usize>,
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

/// `GRAINMAT_UMAT_TRACE`: the open trace file, if asked for.
fn trace() -> Option<&'static Mutex<std::fs::File>> {
    static T: OnceLock<Option<Mutex<std::fs::File>>> = OnceLock::new();
    T.get_or_init(|| {
        let path = std::env::var_os("GRAINMAT_UMAT_TRACE")?;
        match std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
        {
            Ok(f) => Some(Mutex::new(f)),
            Err(e) => {
                eprintln!(
                    "grainmat UMAT: cannot open GRAINMAT_UMAT_TRACE={}: {e}",
                    path.to_string_lossy()
                );
                None
            }
        }
    })
    .as_ref()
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

fn model_for(reg: &mut Registry, name: &str, props: &[f64]) -> GmResult<Arc<dyn Model>> {
    if let Some(m) = reg.models.get(name) {
        return Ok(m.clone());
    }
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
    Ok(m)
}

fn get_point(
    name: &str,
    props: &[f64],
    noel: c_int,
    npt: c_int,
) -> GmResult<Arc<Mutex<UmatPoint>>> {
    let key = (name.to_string(), noel, npt);
    let model = {
        let mut reg = registry().lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = reg.points.get(&key) {
            return Ok(p.clone());
        }
        model_for(&mut reg, name, props)?
    };
    // A new point is initialised outside the registry lock (a law may pack an RVE per point):
    // other threads' points go on meanwhile. Two threads never create the same (NOEL, NPT)
    // (a host's thread owns whole elements); if they did, the first inserted wins.
    let id = ((noel as u32 as u64) << 32) | npt as u32 as u64;
    let szz = model.state_names().iter().position(|n| *n == "sigma_zz");
    let p = Arc::new(Mutex::new(UmatPoint {
        point: model.init_point(id)?,
        pending: None,
        szz,
    }));
    let mut reg = registry().lock().unwrap_or_else(|e| e.into_inner());
    Ok(reg.points.entry(key).or_insert(p).clone())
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

/// The PNEWDT request of a point for a law's `step_ratio` (or 0.25 on an error): 0.9 × the
/// ratio, clamped to [0.01, 0.9], so that the retried increment lands inside the law's limit
/// (an implicit host's iterates scatter around the increment: a retry at exactly the ratio
/// meets the limit again and again, with requests like 0.99999). Combined with what arrives:
/// the request if nothing positive was asked before (CalculiX passes −1), else the smaller of
/// both (Abaqus passes a large value; another point may have lowered it already).
fn request_cutback(pnewdt: f64, ratio: f64) -> f64 {
    let want = (0.9 * ratio).clamp(0.01, 0.9);
    if pnewdt > 0.0 {
        pnewdt.min(want)
    } else {
        want
    }
}

/// Abaqus UMAT over grainmat points (call it from a `umat_` shim; see `bindings/umat/umat.c`).
/// Arguments exactly as Abaqus `SUBROUTINE UMAT`, each by reference, then the hidden length of
/// CMNAME as a C `int` (what CalculiX passes; the low half of gfortran's `size_t` on the usual
/// little-endian targets). Units: those of the host (SI expected by the grainmat laws). Arrays
/// are column-major, NTENS = 4 or 6, engineering shear, order 11, 22, 33, 12, 13, 23. SSE, SPD,
/// SCD, RPL and the temperature derivatives are not written. See the module documentation for
/// the mapping, PNEWDT, commit/revert inference and model selection. Errors ask for a cut-back
/// through PNEWDT and leave the other outputs untouched. Thread-safe: different (NOEL, NPT) may be
/// processed concurrently.
///
/// # Safety
/// Pointers as Abaqus passes them: STRESS, DDSDDE, DSTRAN of size NTENS / NTENS² / NTENS,
/// STATEV of NSTATV, PROPS of NPROPS, TIME of 2, CMNAME of `cmname_len` bytes (at most 80 are
/// read); unused arguments may be NULL.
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
    cmname_len: c_int,
) {
    let _unused = (
        sse, spd, scd, rpl, ddsddt, drplde, drpldt, temp, dtemp, predef, dpred, ndi, nshr, coords,
        drot, celent, dfgrd0, dfgrd1, layer, kspt,
    );
    let pnewdt_in = if pnewdt.is_null() {
        f64::NAN
    } else {
        // SAFETY: PNEWDT is a host scalar passed by reference.
        unsafe { pnewdt.read() }
    };
    let mut action = "error";
    let mut call_key = (0, 0, 0, 0, f64::NAN, f64::NAN, f64::NAN);
    let mut de6 = [0.0; 6];
    let mut e0 = [f64::NAN; 3];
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
        de6[..nt].copy_from_slice(&d);
        if !stran.is_null() {
            // SAFETY: STRAN has NTENS entries (host contract); only read for the trace.
            let s0 = unsafe { std::slice::from_raw_parts(stran, nt) };
            e0 = [s0[0], s0[1], s0[3]];
        }
        let dt = if dtime.is_null() {
            f64::NAN
        } else {
            // SAFETY: DTIME is a host scalar passed by reference.
            unsafe { dtime.read() }
        };
        call_key = (el, ip, ks, ki, t[0], t[1], dt);
        let name = if cmname.is_null() {
            String::new()
        } else {
            // SAFETY: CMNAME has cmname_len bytes (Fortran hidden length, CHARACTER*80).
            let len = cmname_len.clamp(0, 80) as usize;
            let b = unsafe { std::slice::from_raw_parts(cmname.cast::<u8>(), len) };
            let b = b.split(|&c| c == 0).next().unwrap_or(&[]);
            String::from_utf8_lossy(b).trim_end().to_string()
        };
        let in_plane = [d[0], d[1], d[3]];
        let scale = in_plane.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let out_of_plane: f64 = [2usize, 4, 5]
            .iter()
            .filter(|&&i| i < nt)
            .map(|&i| d[i].abs())
            .fold(0.0, f64::max);
        if d.iter().any(|v| !v.is_finite()) {
            return Err(GmError::input(format!(
                "UMAT: DSTRAN must be finite, got {d:?}"
            )));
        }
        if out_of_plane > 1e-9 * scale + 1e-14 {
            return Err(GmError::input(format!(
                "UMAT: grainmat laws are plane strain; DSTRAN(3/5/6) must be 0, got {d:?}"
            )));
        }
        let de = in_plane;
        let bits = [de[0].to_bits(), de[1].to_bits(), de[2].to_bits()];
        let key = (ks, ki, t[1]);
        let entry = get_point(&name, &pr, el, ip)?;
        let mut up = entry.lock().unwrap_or_else(|e| e.into_inner());
        let mut cached = None;
        if let Some(p) = &up.pending {
            if (p.key.0, p.key.1) != (ks, ki) && t[1] > p.key.2 {
                up.point.commit();
                up.pending = None;
                action = "commit+update";
            } else if p.key == key && p.de == bits {
                cached = Some(p.clone());
                action = "repeat";
            } else {
                action = "revert+update";
            }
        } else {
            action = "update";
        }
        let trial = match cached {
            Some(c) => c,
            None => {
                let response = super::update_point_box(&mut up.point, &de)?;
                let trial = Trial {
                    key,
                    de: bits,
                    response,
                    state: up.point.state(),
                };
                up.pending = Some(trial.clone());
                trial
            }
        };
        let szz = up.szz.map(|k| trial.state[k]);
        drop(up);
        let (r, state) = (&trial.response, &trial.state);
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
        let dd = ddsdde_of(&r.tangent, nt);
        // SAFETY: sizes NTENS, NTENS², NSTATV, 1 (host contract); sources are locals.
        unsafe {
            super::write_slice(stress, &s[..nt]);
            super::write_slice(ddsdde, &dd);
            let k = nsv.min(state.len());
            if k > 0 {
                super::write_slice(statev, &state[..k]);
            }
            if r.step_ratio < 1.0 {
                *pnewdt = request_cutback(pnewdt.read(), r.step_ratio);
            }
        }
        Ok(())
    });
    if status != super::GM_OK {
        let mut buf = vec![0u8; 512];
        // SAFETY: buf is our own 512-byte buffer.
        let n = unsafe { super::gm_last_error(buf.as_mut_ptr().cast(), buf.len()) };
        buf.truncate(n.min(512).saturating_sub(1));
        let (name, retry) = super::status_info(status).map_or(("GM_UNKNOWN_STATUS", false), |s| {
            (s.name.to_str().unwrap_or("?"), s.retryable)
        });
        // A Fortran host has no other channel than PNEWDT: every error asks for a cut-back, and
        // one that a smaller increment cannot cure ends at the host's minimum increment.
        eprintln!(
            "grainmat UMAT: {name} ({status}{}): {}",
            if retry {
                ", a smaller increment may help"
            } else {
                ", a smaller increment cannot help"
            },
            String::from_utf8_lossy(&buf)
        );
        if !pnewdt.is_null() {
            // SAFETY: PNEWDT is a host scalar passed by reference.
            unsafe { *pnewdt = request_cutback(pnewdt.read(), 0.25) };
        }
    }
    if let Some(f) = trace() {
        let _ = std::panic::catch_unwind(|| {
            let (el, ip, ks, ki, t1, t2, dt) = call_key;
            let out = if pnewdt.is_null() {
                f64::NAN
            } else {
                // SAFETY: PNEWDT is a host scalar passed by reference.
                unsafe { pnewdt.read() }
            };
            let mut line = format!(
                "{el} {ip} {ks} {ki} {t1:e} {t2:e} {dt:e} {action} {:?}",
                std::thread::current().id()
            );
            for v in de6.iter().chain(e0.iter()) {
                line.push_str(&format!(" {v:e}"));
            }
            if status == super::GM_OK {
                // SAFETY: STRESS has NTENS >= 4 entries (checked above when the status is OK).
                let s = unsafe { std::slice::from_raw_parts(stress, 4) };
                for v in s {
                    line.push_str(&format!(" {v:e}"));
                }
            } else {
                line.push_str(" NaN NaN NaN NaN");
            }
            line.push_str(&format!(" {pnewdt_in:e} {out:e}\n"));
            let mut f = f.lock().unwrap_or_else(|e| e.into_inner());
            let _ = f.write_all(line.as_bytes());
        });
    }
}

/// DDSDDE (NTENS², column-major) from the in-plane tangent `D[i][j] = ∂σ_i/∂ε_j` (xx, yy, xy):
/// rows/cols (1, 2, 4) ← D; the out-of-plane part that of an isotropic body with D's averages.
fn ddsdde_of(d: &[[f64; 3]; 3], nt: usize) -> Vec<f64> {
    let idx = [0usize, 1, 3];
    let mut dd = vec![0.0; nt * nt];
    for (i, &ri) in idx.iter().enumerate() {
        for (j, &cj) in idx.iter().enumerate() {
            dd[ri + cj * nt] = d[i][j];
        }
    }
    let m = 0.5 * (d[0][0] + d[1][1]);
    let lambda = 0.5 * (d[0][1] + d[1][0]);
    dd[2 + 2 * nt] = m;
    for k in [0usize, 1] {
        dd[2 + k * nt] = lambda;
        dd[k + 2 * nt] = lambda;
    }
    if nt == 6 {
        dd[4 + 4 * nt] = d[2][2];
        dd[5 + 5 * nt] = d[2][2];
    }
    dd
}
