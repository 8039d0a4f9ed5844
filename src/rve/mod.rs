//! The RVE layer: scenes, packings, strain-driven and mixed-control updates, homogenization,
//! the loss-of-ellipticity check of a tangent.

pub mod driver;
pub mod element_test;
pub mod homogenize;
pub mod localization;
pub mod packing;
pub mod scene;

pub use driver::{strain_update, Control, Servo, UpdateOutcome};
pub use homogenize::{elastic_tangent, homogenize, Homogenized};
pub use localization::{acoustic_tensor, band_mode, critical_band, BandMode, CriticalBand};
pub use packing::{generate, PackingReport};
pub use scene::{PackingSpec, PackingState, ParticleSpec, RveScene, UpdateSpec};
