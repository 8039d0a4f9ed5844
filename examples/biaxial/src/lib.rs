//! The paper's multiscale biaxial compression test (Guo & Zhao 2013), computed by a small
//! plane-strain Q1 FEM host that uses grainmat **only through its C ABI**: `libgrainmat.so` is
//! loaded at run time with `dlopen`/`dlsym` (see [`ffi`]); this crate has no Rust dependency on
//! grainmat, so Cargo enforces it. Usage and definitions: docs/biaxial-host.md.
//!
//! The library holds the host (used by the `biaxial` binary, the host's tests and the other
//! hosts' cross-checks); [`testing`] has the helpers those tests share.

pub mod analysis;
pub mod backend;
pub mod bifurcation;
pub mod checkpoint;
pub mod ellipticity;
pub mod error;
pub mod ffi;
pub mod figures;
pub mod linalg;
pub mod mesh;
pub mod output;
pub mod plot;
pub mod q1;
pub mod run;
pub mod scene;
pub mod solver;
pub mod summary;
pub mod testing;
