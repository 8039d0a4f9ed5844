//! Helpers of the `tests/extremes_*.rs` tests: thin RAII handles over the exported
//! `extern "C"` functions (the calls a C host makes), with saves and state vectors, so that a
//! test can compare the committed state bitwise before and after a failing call.
#![allow(dead_code)]

use grainmat::capi::safe::last_error;
use grainmat::capi::*;
use std::ffi::CString;

/// Index of a DEM state variable (`grainmat::material::dem_rve::STATE_NAMES`).
pub fn state_index(name: &str) -> usize {
    grainmat::material::dem_rve::STATE_NAMES
        .iter()
        .position(|n| *n == name)
        .unwrap_or_else(|| panic!("no state variable {name}"))
}

/// A refusal: the status and the message of `gm_last_error`.
#[derive(Debug)]
pub struct Refusal {
    pub status: gm_status,
    pub message: String,
}

impl Refusal {
    pub fn name(&self) -> String {
        // SAFETY: gm_status_name returns a static NUL-terminated string.
        unsafe { std::ffi::CStr::from_ptr(gm_status_name(self.status)) }
            .to_string_lossy()
            .into_owned()
    }
}

fn check(status: gm_status) -> Result<(), Refusal> {
    if status == GM_OK {
        Ok(())
    } else {
        Err(Refusal {
            status,
            message: last_error(),
        })
    }
}

pub struct Model(*mut gm_model);
// SAFETY: a gm_model is documented as shareable by threads.
unsafe impl Send for Model {}
// SAFETY: as above.
unsafe impl Sync for Model {}

impl Model {
    pub fn new(scene: &str) -> Result<Model, Refusal> {
        let c = CString::new(scene).unwrap();
        let mut m = std::ptr::null_mut();
        // SAFETY: NUL-terminated text, local out-pointer.
        check(unsafe { gm_model_new(c.as_ptr(), &mut m) })?;
        Ok(Model(m))
    }
    pub fn point(&self, id: u64) -> Point {
        let mut p = std::ptr::null_mut();
        // SAFETY: live model, local out-pointer.
        check(unsafe { gm_init_point(self.0, id, &mut p) }).unwrap();
        Point(p)
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: from gm_model_new, freed once.
        unsafe { gm_model_free(self.0) }
    }
}

pub struct Point(*mut gm_point);
// SAFETY: a point may move between threads.
unsafe impl Send for Point {}

/// Outputs of one accepted update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Out {
    pub stress: [f64; 3],
    pub tangent: [f64; 9],
    pub step_ratio: f64,
}

impl Out {
    pub fn finite(&self) -> bool {
        self.stress
            .iter()
            .chain(&self.tangent)
            .all(|v| v.is_finite())
            && self.step_ratio > 0.0
            && self.step_ratio <= 1.0
    }
    /// Mean stress, compression positive.
    pub fn p(&self) -> f64 {
        -0.5 * (self.stress[0] + self.stress[1])
    }
}

impl Point {
    /// `gm_update_tangent` (kind 0: the scene's elastic tangent). Outputs are pre-filled
    /// with NaN; a refusal must leave them so (checked here).
    pub fn update_kind(&mut self, de: &[f64; 3], kind: u32) -> Result<Out, Refusal> {
        let mut o = Out {
            stress: [f64::NAN; 3],
            tangent: [f64::NAN; 9],
            step_ratio: f64::NAN,
        };
        // SAFETY: live point, buffers of 3, 9 and 1 doubles.
        let st = unsafe {
            gm_update_tangent(
                self.0,
                de.as_ptr(),
                kind,
                o.stress.as_mut_ptr(),
                o.tangent.as_mut_ptr(),
                &mut o.step_ratio,
            )
        };
        match check(st) {
            Ok(()) => Ok(o),
            Err(r) => {
                assert!(
                    o.stress.iter().chain(&o.tangent).all(|v| v.is_nan()) && o.step_ratio.is_nan(),
                    "a refused update ({}) wrote outputs",
                    r.name()
                );
                assert!(!r.message.is_empty(), "a refusal without a message");
                assert_ne!(r.status, GM_ERR_INTERNAL, "caught panic: {}", r.message);
                Err(r)
            }
        }
    }
    pub fn update(&mut self, de: &[f64; 3]) -> Result<Out, Refusal> {
        self.update_kind(de, GM_TANGENT_ELASTIC)
    }
    pub fn commit(&mut self) {
        // SAFETY: live point.
        check(unsafe { gm_commit(self.0) }).unwrap()
    }
    pub fn revert(&mut self) {
        // SAFETY: live point.
        check(unsafe { gm_revert(self.0) }).unwrap()
    }
    /// `gm_point_save`: the committed state as bytes.
    pub fn save(&self) -> Vec<u8> {
        let mut n = 0;
        // SAFETY: size query, then a buffer of that size.
        unsafe {
            check(gm_point_save(self.0, std::ptr::null_mut(), 0, &mut n)).unwrap();
            let mut b = vec![0u8; n];
            check(gm_point_save(self.0, b.as_mut_ptr(), n, &mut n)).unwrap();
            b.truncate(n);
            b
        }
    }
    /// `gm_state`: the latest (trial if any, else committed) state variables.
    pub fn state(&self) -> Vec<f64> {
        let mut n = 0;
        // SAFETY: size query, then a buffer of that size.
        unsafe {
            let _ = gm_state(self.0, std::ptr::null_mut(), 0, &mut n);
            let mut v = vec![0.0; n];
            check(gm_state(self.0, v.as_mut_ptr(), n, &mut n)).unwrap();
            v
        }
    }
    /// `gm_stress`.
    pub fn stress(&self) -> [f64; 3] {
        let mut s = [0.0; 3];
        // SAFETY: live point, 3 doubles.
        check(unsafe { gm_stress(self.0, s.as_mut_ptr()) }).unwrap();
        s
    }
}

impl Drop for Point {
    fn drop(&mut self) {
        // SAFETY: from gm_init_point, freed once.
        unsafe { gm_point_free(self.0) }
    }
}

/// A DEM material scene with `count` identical discs per point and extra TOML lines appended
/// under their tables (`rve_tables` is TOML text whose table headers are `[law.rve.*]`).
pub fn dem_scene(count: usize, rve_tables: &str) -> String {
    format!(
        "threads = 1\n[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = {count}\n{rve_tables}\n"
    )
}

/// Relative difference of two stresses, against a scale.
pub fn rel(a: &[f64; 3], b: &[f64; 3], scale: f64) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}
