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
//!
//! Submodules, one idea each: [`status`] (the status table, the panic boundary, the last error),
//! [`handles`] (handles and pointer helpers), [`model`], [`point`], [`batch`]; the Rust-side
//! wrappers in [`safe`] and the Abaqus UMAT shim in [`umat`].
#![deny(unsafe_op_in_unsafe_fn)]
#![allow(non_camel_case_types)]

use crate::error::{ErrorKind, GmError, GmResult};
use crate::material::{persist, MaterialPoint, Model, Response, TangentKind};
use rayon::prelude::*;
use std::cell::RefCell;
use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, OnceLock};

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

// In the header's order (cbindgen reads the modules as declared).
mod status;
pub use status::*;
mod handles;
pub use handles::*;
mod model;
pub use model::*;
mod point;
pub use point::*;
mod batch;
pub use batch::*;

mod version;
pub use version::*;
// The header's version (literals written by build.rs) and the save envelope's agree.
const _: () = assert!(GM_ABI_VERSION == persist::ABI_VERSION);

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
            warnings: Vec::new(),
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
