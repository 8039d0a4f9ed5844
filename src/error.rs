//! One error type for the whole crate. The C ABI maps [`ErrorKind`] one-to-one onto `gm_status`.

use std::fmt;

/// What went wrong, grouped so that a host can react without parsing text.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// A required pointer argument was NULL (C ABI only).
    NullArgument,
    /// The scene text could not be parsed or names an unknown key or a bad value.
    InvalidScene,
    /// An input value is unusable: NaN/Inf, a strain increment too large, a bad size.
    InvalidInput,
    /// The RVE could not follow the increment (blew up, lost all contacts, servo failed).
    RveFailure,
    /// A caller's output buffer is too small; the needed size is reported.
    BufferTooSmall,
    /// A saved buffer comes from an incompatible format or ABI version.
    VersionMismatch,
    /// A saved buffer is damaged (bad magic, checksum, truncated payload).
    CorruptData,
    /// The call is not valid in the current state (e.g. save with an uncommitted trial).
    InvalidState,
    /// An I/O error (files given in a scene, output folders).
    Io,
    /// A panic was caught at the C boundary: a bug in grainmat.
    Internal,
    /// The strain increment is finite but larger than the law accepts: recoverable, the host
    /// retries with a smaller increment (the C ABI's `GM_ERR_INCREMENT_TOO_LARGE`).
    IncrementTooLarge,
}

/// Error with a kind and a human-readable message that names the offending key or value.
#[derive(Clone, Debug, PartialEq)]
pub struct GmError {
    pub kind: ErrorKind,
    pub message: String,
}

impl GmError {
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
        }
    }
    pub fn scene(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::InvalidScene, message)
    }
    pub fn input(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::InvalidInput, message)
    }
    pub fn rve(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::RveFailure, message)
    }
    pub fn too_large(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::IncrementTooLarge, message)
    }
}

impl fmt::Display for GmError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}: {}", self.kind, self.message)
    }
}

impl std::error::Error for GmError {}

impl From<std::io::Error> for GmError {
    fn from(e: std::io::Error) -> Self {
        GmError::new(ErrorKind::Io, e.to_string())
    }
}

/// Crate-wide result.
pub type GmResult<T> = Result<T, GmError>;

/// Parse a scene from TOML or JSON text (JSON if the first non-blank character is `{`).
/// Unknown keys are rejected by the target types (`deny_unknown_fields`), and the message names them.
pub fn parse_scene<T: serde::de::DeserializeOwned>(text: &str) -> GmResult<T> {
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') {
        serde_json::from_str(text).map_err(|e| GmError::scene(format!("JSON scene: {e}")))
    } else {
        toml::from_str(text).map_err(|e| GmError::scene(format!("TOML scene: {e}")))
    }
}
