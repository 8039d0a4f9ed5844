//! The DEM pipeline for a 2D periodic RVE: one idea per module.
//!
//! - [`params`]: the contact law's parameters and the integration knobs, validated once.
//! - [`particles`]: discs as structure-of-arrays.
//! - [`cell`]: the periodic deformable cell (cell matrix `H`).
//! - [`neighbours`]: Verlet list with skin, built with a bin grid in cell coordinates.
//! - [`contact`]: contact geometry and the linear–Coulomb law over the working pair list (the
//!   hot loop).
//! - [`physics`]: the optional contact physics (rolling resistance, viscous damping,
//!   cohesion), a kernel specialised for the active combination.
//! - [`assembly`]: state of one RVE and the step that calls the stages in order.
//! - [`rng`]: a small deterministic generator (bitwise identical on every machine).

pub mod assembly;
pub mod cell;
pub mod contact;
pub mod neighbours;
pub mod params;
pub mod particles;
pub mod physics;
pub mod rng;

pub use assembly::Assembly;
pub use cell::PeriodicCell;
pub use params::{
    CohesionParams, ContactParams, IntegrationParams, PhysicsParams, RollingParams, ViscousParams,
};
pub use particles::Particles;
