//! Checkpoint/restart: after every saved increment the host writes `checkpoint.bin` (atomically):
//! the exact scene text, the host state (bit-exact: postcard stores f64 as raw bytes), the curve
//! so far, the localization tracker, the ParaView entries, and every material point's committed
//! state from `gm_point_save`. `--resume` rebuilds the points with `gm_point_load` and continues.

use crate::analysis::Tracker;
use crate::output::Row;
use crate::solver::HostState;
use serde::{Deserialize, Serialize};
use std::path::Path;

const MAGIC: &[u8; 8] = b"GMHOST04";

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

pub fn write(path: &Path, c: &Checkpoint) -> Result<(), String> {
    let mut bytes = MAGIC.to_vec();
    bytes.extend(postcard::to_stdvec(c).map_err(|e| format!("checkpoint encode: {e}"))?);
    crate::output::write_atomic(path, &bytes).map_err(|e| format!("{}: {e}", path.display()))
}

pub fn read(path: &Path) -> Result<Checkpoint, String> {
    let bytes =
        std::fs::read(path).map_err(|e| format!("cannot resume from {}: {e}", path.display()))?;
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(format!(
            "{} is not a biaxial host checkpoint",
            path.display()
        ));
    }
    postcard::from_bytes(&bytes[8..])
        .map_err(|e| format!("checkpoint {} is damaged: {e}", path.display()))
}
