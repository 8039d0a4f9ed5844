//! The solver's view of the material: a set of `n` Gauss points updated together.
//!
//! [`MaterialBackend`] is implemented by the dlopen'ed grainmat plugin ([`crate::ffi::Plugin`]) and,
//! for development and cross-checks, by the in-host [`BuiltinElastic`]. Conventions are those of
//! the C ABI: Voigt (xx, yy, xy), engineering shear, tension positive, Pa; tangents row-major 3×3.

/// Failure of a material call.
#[derive(Clone, Debug, thiserror::Error)]
#[error("material status {status} ({}): {message}", crate::ffi::status_name(*.status))]
pub struct MatError {
    /// `gm_status` value (see /work/notes/abi.md), 0 for host-side errors.
    pub status: u32,
    pub message: String,
}

impl MatError {
    /// RVE failure or an increment too large (`GM_ERR_RVE_FAILURE`, `GM_ERR_INCREMENT_TOO_LARGE`:
    /// see [`crate::ffi::STATUS_TABLE`]): the solver cuts the increment back. Host bugs
    /// (`GM_ERR_INVALID_INPUT`: NaN, repeated points, unknown tangent kind) are not retried.
    pub fn recoverable(&self) -> bool {
        crate::ffi::status_retryable(self.status)
    }
}

/// Output buffers of one batch update.
#[derive(Clone, Debug, Default)]
pub struct BatchOut {
    pub stress: Vec<[f64; 3]>,
    pub tangent: Vec<[f64; 9]>,
    pub step_ratio: Vec<f64>,
}

impl BatchOut {
    pub fn new(n: usize) -> BatchOut {
        BatchOut {
            stress: vec![[0.0; 3]; n],
            tangent: vec![[0.0; 9]; n],
            step_ratio: vec![1.0; n],
        }
    }
}

/// `n` material points with committed/trial states, updated in one batch.
pub trait MaterialBackend {
    /// Short description (law, library path and version).
    fn describe(&self) -> String;
    fn n_points(&self) -> usize;
    /// Names of the internal variables (as from `gm_state_names`).
    fn state_names(&self) -> Vec<String>;
    /// Update every point with its total strain increment since the last commit (one call).
    fn update_batch(&mut self, dstrain: &[[f64; 3]], out: &mut BatchOut) -> Result<(), MatError>;
    fn commit(&mut self) -> Result<(), MatError>;
    fn revert(&mut self) -> Result<(), MatError>;
    /// Internal variables of every point (latest state).
    fn states(&self) -> Result<Vec<Vec<f64>>, MatError>;
    /// Variable `index` (in [`Self::state_names`] order) of every point's latest state: bitwise
    /// the entries of [`Self::states`], cheaper where the library reads one variable alone.
    fn state_values(&self, index: usize) -> Result<Vec<f64>, MatError> {
        Ok(self.states()?.iter().map(|s| s[index]).collect())
    }
    /// Committed states, one opaque buffer per point.
    fn save(&self) -> Result<Vec<Vec<u8>>, MatError>;
    /// Replace every point by one loaded from `bufs` (same count).
    fn load(&mut self, bufs: &[Vec<u8>]) -> Result<(), MatError>;
    /// Discs `[x, y, r]` of point `i` (empty for closed-form laws).
    fn particles(&self, i: usize) -> Result<Vec<[f64; 3]>, MatError>;
    /// Contacts `[x1, y1, x2, y2, fn]` of point `i` (empty for closed-form laws).
    fn contacts(&self, i: usize) -> Result<Vec<[f64; 5]>, MatError>;
    /// `gm_critical_band` of a tangent: `[min det A (Pa²), critical normal (deg), band
    /// inclination (deg)]`. Backends without it return an error.
    fn critical_band(&self, tangent: &[f64; 9]) -> Result<[f64; 3], MatError> {
        let _ = tangent;
        Err(MatError {
            status: 0,
            message: "this material backend has no gm_critical_band".into(),
        })
    }
}

/// In-host plane-strain linear elasticity with an initial stress; the reference the plugin's
/// `linear_elastic` law is checked against.
pub struct BuiltinElastic {
    d: [f64; 9],
    s0: [f64; 3],
    committed: Vec<[f64; 3]>,
    trial: Vec<Option<[f64; 3]>>,
}

impl BuiltinElastic {
    pub fn new(n: usize, young: f64, poisson: f64, initial_stress: [f64; 3]) -> BuiltinElastic {
        let c = young / ((1.0 + poisson) * (1.0 - 2.0 * poisson));
        let g = young / (2.0 * (1.0 + poisson));
        let d = [
            c * (1.0 - poisson),
            c * poisson,
            0.0,
            c * poisson,
            c * (1.0 - poisson),
            0.0,
            0.0,
            0.0,
            g,
        ];
        BuiltinElastic {
            d,
            s0: initial_stress,
            committed: vec![[0.0; 3]; n],
            trial: vec![None; n],
        }
    }
    fn stress_of(&self, e: &[f64; 3]) -> [f64; 3] {
        let mut s = self.s0;
        for i in 0..3 {
            for j in 0..3 {
                s[i] += self.d[3 * i + j] * e[j];
            }
        }
        s
    }
}

impl MaterialBackend for BuiltinElastic {
    fn describe(&self) -> String {
        "builtin linear elasticity (host-side)".into()
    }
    fn n_points(&self) -> usize {
        self.committed.len()
    }
    fn state_names(&self) -> Vec<String> {
        vec!["eps_q".into()]
    }
    fn update_batch(&mut self, dstrain: &[[f64; 3]], out: &mut BatchOut) -> Result<(), MatError> {
        for k in 0..self.committed.len() {
            let c = self.committed[k];
            let e = [
                c[0] + dstrain[k][0],
                c[1] + dstrain[k][1],
                c[2] + dstrain[k][2],
            ];
            out.stress[k] = self.stress_of(&e);
            out.tangent[k] = self.d;
            out.step_ratio[k] = 1.0;
            self.trial[k] = Some(e);
        }
        Ok(())
    }
    fn commit(&mut self) -> Result<(), MatError> {
        for k in 0..self.committed.len() {
            if let Some(t) = self.trial[k].take() {
                self.committed[k] = t;
            }
        }
        Ok(())
    }
    fn revert(&mut self) -> Result<(), MatError> {
        self.trial.iter_mut().for_each(|t| *t = None);
        Ok(())
    }
    fn states(&self) -> Result<Vec<Vec<f64>>, MatError> {
        Ok((0..self.committed.len())
            .map(|k| {
                let e = self.trial[k].unwrap_or(self.committed[k]);
                let d = 0.5 * (e[0] - e[1]);
                vec![(4.0 * d * d + e[2] * e[2]).sqrt()]
            })
            .collect())
    }
    fn save(&self) -> Result<Vec<Vec<u8>>, MatError> {
        Ok(self
            .committed
            .iter()
            .map(|e| e.iter().flat_map(|x| x.to_le_bytes()).collect())
            .collect())
    }
    fn load(&mut self, bufs: &[Vec<u8>]) -> Result<(), MatError> {
        if bufs.len() != self.committed.len() {
            return Err(MatError {
                status: 3,
                message: "point count mismatch".into(),
            });
        }
        for (k, b) in bufs.iter().enumerate() {
            if b.len() != 24 {
                return Err(MatError {
                    status: 7,
                    message: "bad builtin elastic buffer".into(),
                });
            }
            for i in 0..3 {
                self.committed[k][i] = f64::from_le_bytes(b[8 * i..8 * i + 8].try_into().unwrap());
            }
            self.trial[k] = None;
        }
        Ok(())
    }
    fn particles(&self, _i: usize) -> Result<Vec<[f64; 3]>, MatError> {
        Ok(Vec::new())
    }
    fn contacts(&self, _i: usize) -> Result<Vec<[f64; 5]>, MatError> {
        Ok(Vec::new())
    }
}
