//! The host's errors, one type per kind of failure, and [`HostError`], what a run can fail on.
//! Every message is the text the host printed before the types (tests and users match them).

pub use crate::backend::MatError;
pub use crate::bifurcation::BifurcationError;
pub use crate::checkpoint::CheckpointError;
pub use crate::ffi::LoadError;
pub use crate::linalg::LinalgError;
pub use crate::plot::PlotError;
pub use crate::q1::ElementError;
pub use crate::scene::SceneError;
use std::path::PathBuf;

/// Why a biaxial run ([`crate::run::run`], [`crate::run::run_with`]) stopped.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// The scene was refused before anything ran (nothing is written).
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// `libgrainmat.so` could not be loaded or is of another ABI.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// A material call failed in a way the solver does not retry.
    #[error(transparent)]
    Material(#[from] MatError),
    /// The library cannot compute the loss-of-ellipticity probe the scene asks for.
    #[error("output.ellipticity_every: {0}")]
    NoCriticalBand(MatError),
    /// Resuming was refused (the checkpoint and the outputs are left as they are), or a
    /// checkpoint could not be written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The output folder could not be created.
    #[error("{}: {source}", path.display())]
    OutputDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// An output file (CSV, VTU, summary) could not be written.
    #[error(transparent)]
    Output(#[from] std::io::Error),
    #[error(transparent)]
    Summary(#[from] serde_json::Error),
    #[error(transparent)]
    Picture(#[from] PlotError),
    /// The critical mode for branch switching could not be computed.
    #[error(transparent)]
    Bifurcation(#[from] BifurcationError),
    /// The FEM set-up or the solver refused (their message).
    #[error("{0}")]
    Solver(String),
    /// The increments stopped short of the target strain (smallest increment reached, a
    /// material failure): the curve, pictures and summary up to there are written in `out`.
    #[error("run failed ({}): {message}", out.display())]
    Failed { out: PathBuf, message: String },
}

/// The solver (`crate::solver`) reports its errors as text.
impl From<String> for HostError {
    fn from(message: String) -> HostError {
        HostError::Solver(message)
    }
}
