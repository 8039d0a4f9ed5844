//! # grainmat
//!
//! The hierarchical FEM×DEM method of Guo & Zhao (2013) as an embeddable constitutive model:
//! a 2D periodic discrete-element RVE at each Gauss point, behind a UMAT-style C ABI.
//!
//! Layers, from the host down:
//! - [`capi`]: the C ABI (`include/grainmat.h`), the only `unsafe` code written here (the
//!   `multiversion` attribute on the two DEM kernels expands to that crate's run-time-checked
//!   dispatch between AVX-512, AVX2 and baseline builds of the same safe code).
//! - [`material`]: the [`material::Model`]/[`material::MaterialPoint`] interface with commit/revert,
//!   implemented by the DEM RVE and by closed-form laws used to verify hosts.
//! - [`rve`]: strain-driven and mixed-control RVE updates, packings, homogenization.
//! - [`dem`]: the DEM pipeline of one step (neighbours → contact law → damping → integration).
//!
//! Conventions are fixed in [`math`]: SI units, tension positive, Voigt (xx, yy, xy) with
//! engineering shear strain, `p` and `εv` compression positive.

pub mod capi;
pub mod dem;
pub mod error;
pub mod material;
pub mod math;
pub mod rve;

pub use error::{ErrorKind, GmError, GmResult};
