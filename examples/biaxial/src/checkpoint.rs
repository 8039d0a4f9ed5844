//! Checkpoint/restart: after every saved increment the host writes `checkpoint.bin` (atomically):
//! the exact scene text, the host state (bit-exact: postcard stores f64 as raw bytes), the curve
//! so far, the localization tracker, the ParaView entries, and every material point's committed
//! state from `gm_point_save`. `--resume` rebuilds the points with `gm_point_load` and continues.

use crate::analysis::Tracker;
use crate::output::Row;
use crate::solver::HostState;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Format of `checkpoint.bin`: `MAGIC`, the payload length (u64 LE), the postcard payload, and
/// an FNV-1a 64-bit checksum (u64 LE) of everything before it. A file that fails any of these
/// checks is refused with a message, never loaded.
const MAGIC: &[u8; 8] = b"GMHOST05";
/// Earlier formats (refused with a message naming them).
const OLD_MAGIC: &[u8; 6] = b"GMHOST";

/// Test hook: with `GM_BIAXIAL_CHECKPOINT_PAUSE_MS=N` in the environment, a checkpoint write
/// stops for N ms half-way through its temporary file, so that a test can kill the host in
/// the middle of a write. No effect otherwise.
pub const PAUSE_ENV: &str = "GM_BIAXIAL_CHECKPOINT_PAUSE_MS";

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Why a checkpoint could not be written or resumed from. Every refusal to resume says so and
/// leaves the output folder as it is.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint encode: {0}")]
    Encode(postcard::Error),
    /// Writing, flushing or renaming the file failed.
    #[error("{}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot resume from {}: {source}", path.display())]
    Unreadable {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{} is a checkpoint of another host version (format {found}), this host reads {}: refusing to resume", path.display(), String::from_utf8_lossy(MAGIC))]
    OtherVersion { path: PathBuf, found: String },
    #[error("{} is not a biaxial host checkpoint (bad magic bytes): refusing to resume", path.display())]
    NotACheckpoint { path: PathBuf },
    /// Truncated, wrong length, checksum mismatch or undecodable payload.
    #[error("checkpoint {} is damaged ({why}): refusing to resume; delete it (and the output folder) to start over", path.display())]
    Damaged { path: PathBuf, why: String },
    /// The checkpoint belongs to another scene text.
    #[error("{} was written for a different scene; refusing to resume", path.display())]
    OtherScene { path: PathBuf },
}

#[derive(Serialize, Deserialize)]
pub struct Checkpoint {
    pub scene_text: String,
    pub host: HostState,
    pub rows: Vec<Row>,
    pub tracker: Tracker,
    pub pvd: Vec<(f64, String)>,
    pub points: Vec<Vec<u8>>,
    pub wall_s: f64,
    pub material_s: f64,
}

/// The temporary file a checkpoint is written to before it is renamed over `path`.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

/// Write atomically: the whole file goes to [`temp_path`], is flushed to disk (`fsync`), and
/// only then renamed over `path`, and the directory is flushed too. A crash or SIGKILL at any
/// moment leaves either the previous checkpoint or the new one, never a mix.
pub fn write(path: &Path, c: &Checkpoint) -> Result<(), CheckpointError> {
    let payload = postcard::to_stdvec(c).map_err(CheckpointError::Encode)?;
    let mut bytes = Vec::with_capacity(payload.len() + 24);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&payload);
    let sum = fnv1a64(&bytes);
    bytes.extend_from_slice(&sum.to_le_bytes());
    let err = |source: std::io::Error| CheckpointError::Write {
        path: path.to_path_buf(),
        source,
    };
    let tmp = temp_path(path);
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp).map_err(err)?;
        let pause = std::env::var(PAUSE_ENV)
            .ok()
            .and_then(|v| v.parse::<u64>().ok());
        match pause {
            Some(ms) => {
                let half = bytes.len() / 2;
                f.write_all(&bytes[..half]).map_err(err)?;
                f.sync_all().map_err(err)?;
                std::thread::sleep(std::time::Duration::from_millis(ms));
                f.write_all(&bytes[half..]).map_err(err)?;
            }
            None => f.write_all(&bytes).map_err(err)?,
        }
        f.sync_all().map_err(err)?;
    }
    std::fs::rename(&tmp, path).map_err(err)?;
    // The rename itself is durable once the directory is flushed (best effort: not every
    // file system lets a directory be opened for that).
    if let Some(dir) = path.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Read and check a checkpoint: magic, length and checksum first, then the decoding.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Unreadable {
        path: path.to_path_buf(),
        source,
    })?;
    let damaged = |why: String| CheckpointError::Damaged {
        path: path.to_path_buf(),
        why,
    };
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        if bytes.len() >= 8 && &bytes[..6] == OLD_MAGIC {
            return Err(CheckpointError::OtherVersion {
                path: path.to_path_buf(),
                found: String::from_utf8_lossy(&bytes[..8]).into_owned(),
            });
        }
        return Err(CheckpointError::NotACheckpoint {
            path: path.to_path_buf(),
        });
    }
    if bytes.len() < 24 {
        return Err(damaged(format!("{} bytes, truncated", bytes.len())));
    }
    let n = u64::from_le_bytes(bytes[8..16].try_into().unwrap());
    let want = n.checked_add(24);
    if want != Some(bytes.len() as u64) {
        return Err(damaged(format!(
            "{} bytes, the header announces {}",
            bytes.len(),
            want.map_or("an impossible size".to_string(), |w| w.to_string())
        )));
    }
    let body = bytes.len() - 8;
    let stored = u64::from_le_bytes(bytes[body..].try_into().unwrap());
    let actual = fnv1a64(&bytes[..body]);
    if stored != actual {
        return Err(damaged(format!(
            "checksum mismatch: stored {stored:#018x}, computed {actual:#018x}"
        )));
    }
    postcard::from_bytes(&bytes[16..body]).map_err(|e| damaged(format!("cannot decode: {e}")))
}
