//! The RVE layer: scenes, packings, strain-driven and mixed-control updates, homogenization.

pub mod driver;
pub mod element;
pub mod homogenize;
pub mod packing;
pub mod scene;

pub use driver::{strain_update, Control, Servo, UpdateOutcome};
pub use homogenize::{elastic_tangent, homogenize, Homogenized};
pub use packing::{generate, PackingReport};
pub use scene::{PackingSpec, PackingState, ParticleSpec, RveScene, UpdateSpec};
