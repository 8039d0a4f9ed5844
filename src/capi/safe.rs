//! Safe Rust handles that drive the exported `extern "C"` functions, i.e. exactly the code path a
//! C host takes (minus the dynamic-linker indirection). Used by the benchmarks to measure the
//! overhead of the C ABI against the Rust API, and usable by Rust hosts that want to exercise the
//! ABI. Errors come back as [`GmError`] with the kind mapped back from the status code.

use super::*;
use std::ffi::CString;

fn kind_of(status: gm_status) -> ErrorKind {
    kind_of_status(status)
}

/// This thread's last error message.
pub fn last_error() -> String {
    // SAFETY: NULL/0 is a size query.
    let n = unsafe { gm_last_error(std::ptr::null_mut(), 0) };
    let mut buf = vec![0u8; n.max(1)];
    // SAFETY: buf has n bytes.
    unsafe { gm_last_error(buf.as_mut_ptr().cast(), buf.len()) };
    buf.truncate(n.saturating_sub(1));
    String::from_utf8_lossy(&buf).into_owned()
}

fn check(status: gm_status) -> GmResult<()> {
    if status == GM_OK {
        Ok(())
    } else {
        Err(GmError::new(kind_of(status), last_error()))
    }
}

/// Owned `gm_model`.
pub struct CModel(*mut gm_model);
// SAFETY: a gm_model is immutable and documented as shareable by threads.
unsafe impl Send for CModel {}
// SAFETY: as above.
unsafe impl Sync for CModel {}

impl CModel {
    /// `gm_model_new`.
    pub fn new(scene: &str) -> GmResult<Self> {
        let text = CString::new(scene).map_err(|_| GmError::scene("scene contains a NUL byte"))?;
        let mut h = std::ptr::null_mut();
        // SAFETY: text is NUL-terminated; h is a local out-pointer.
        check(unsafe { gm_model_new(text.as_ptr(), &mut h) })?;
        Ok(Self(h))
    }

    /// `gm_model_warnings`, one entry per warning.
    pub fn warnings(&self) -> GmResult<Vec<String>> {
        let mut n = 0usize;
        // SAFETY: live model; NULL/0 is a size query; n is a local out-pointer.
        check(unsafe { gm_model_warnings(self.0, std::ptr::null_mut(), 0, &mut n) })?;
        let mut buf = vec![0u8; n.max(1)];
        // SAFETY: buf has buf.len() bytes.
        check(unsafe { gm_model_warnings(self.0, buf.as_mut_ptr().cast(), buf.len(), &mut n) })?;
        buf.truncate(n.saturating_sub(1));
        let text = String::from_utf8_lossy(&buf).into_owned();
        Ok(text.lines().map(str::to_owned).collect())
    }

    /// `gm_init_point`.
    pub fn point(&self, id: u64) -> GmResult<CPoint> {
        let mut h = std::ptr::null_mut();
        // SAFETY: self.0 is a live model; h is a local out-pointer.
        check(unsafe { gm_init_point(self.0, id, &mut h) })?;
        Ok(CPoint(h))
    }
}

impl Drop for CModel {
    fn drop(&mut self) {
        // SAFETY: self.0 came from gm_model_new and is freed once.
        unsafe { gm_model_free(self.0) }
    }
}

/// Owned `gm_point`.
pub struct CPoint(*mut gm_point);
// SAFETY: a gm_point may move between threads (used by one at a time; &mut enforces that).
unsafe impl Send for CPoint {}

impl CPoint {
    /// `gm_update`.
    pub fn update(&mut self, dstrain: &[f64; 3]) -> GmResult<Response> {
        let mut s = [0.0; 3];
        let mut t = [0.0; 9];
        let mut r = 0.0;
        // SAFETY: self.0 is live and exclusively borrowed; all buffers are locals of the right size.
        check(unsafe {
            gm_update(
                self.0,
                dstrain.as_ptr(),
                s.as_mut_ptr(),
                t.as_mut_ptr(),
                &mut r,
            )
        })?;
        Ok(Response {
            stress: s,
            tangent: [[t[0], t[1], t[2]], [t[3], t[4], t[5]], [t[6], t[7], t[8]]],
            step_ratio: r,
        })
    }

    /// `gm_commit`.
    pub fn commit(&mut self) -> GmResult<()> {
        // SAFETY: live, exclusively borrowed handle.
        check(unsafe { gm_commit(self.0) })
    }

    /// `gm_revert`.
    pub fn revert(&mut self) -> GmResult<()> {
        // SAFETY: live, exclusively borrowed handle.
        check(unsafe { gm_revert(self.0) })
    }
}

impl Drop for CPoint {
    fn drop(&mut self) {
        // SAFETY: self.0 came from gm_init_point and is freed once.
        unsafe { gm_point_free(self.0) }
    }
}

/// Reusable buffers for `gm_update_batch` over a set of points.
pub struct CBatch {
    handles: Vec<*mut gm_point>,
    /// n×3 total increments (input).
    pub dstrain: Vec<f64>,
    /// n×3 stresses (output).
    pub stress: Vec<f64>,
    /// n×9 row-major tangents (output).
    pub tangent: Vec<f64>,
    /// n step ratios (output).
    pub step_ratio: Vec<f64>,
    /// n statuses (output).
    pub each: Vec<gm_status>,
}

impl CBatch {
    /// Batch over `points`; they stay mutably borrowed by the batch's users through `run`.
    pub fn new(points: &mut [CPoint]) -> Self {
        let n = points.len();
        Self {
            handles: points.iter().map(|p| p.0).collect(),
            dstrain: vec![0.0; 3 * n],
            stress: vec![0.0; 3 * n],
            tangent: vec![0.0; 9 * n],
            step_ratio: vec![0.0; n],
            each: vec![GM_OK; n],
        }
    }

    /// `gm_update_batch` on the points given at construction; `points` must be the same slice
    /// (it is borrowed mutably so nobody else uses them meanwhile).
    pub fn run(&mut self, points: &mut [CPoint]) -> GmResult<()> {
        let same = points.len() == self.handles.len()
            && points.iter().zip(&self.handles).all(|(p, &h)| p.0 == h);
        if !same {
            return Err(GmError::input("CBatch::run: not the points of this batch"));
        }
        let n = self.handles.len();
        // SAFETY: handles are live (borrowed via `points`), distinct (from distinct CPoints),
        // and every buffer has the documented size for n points.
        check(unsafe {
            gm_update_batch(
                self.handles.as_ptr(),
                n,
                self.dstrain.as_ptr(),
                self.stress.as_mut_ptr(),
                self.tangent.as_mut_ptr(),
                self.step_ratio.as_mut_ptr(),
                self.each.as_mut_ptr(),
            )
        })
    }

    /// `gm_commit_batch` (same contract as `run`).
    pub fn commit(&mut self, points: &mut [CPoint]) -> GmResult<()> {
        let same = points.len() == self.handles.len()
            && points.iter().zip(&self.handles).all(|(p, &h)| p.0 == h);
        if !same {
            return Err(GmError::input(
                "CBatch::commit: not the points of this batch",
            ));
        }
        // SAFETY: as in `run`.
        check(unsafe { gm_commit_batch(self.handles.as_ptr(), self.handles.len()) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn safe_handles_match_the_rust_api_and_report_errors() {
        let scene = "[law]\nkind = \"linear_elastic\"\nyoung = 1e8\npoisson = 0.3\n";
        let m = CModel::new(scene).unwrap();
        let rust = crate::material::model_from_text(scene).unwrap();
        let mut rp = rust.init_point(0).unwrap();
        let mut pts: Vec<CPoint> = (0..4).map(|k| m.point(k).unwrap()).collect();
        let de = [1e-4, -2e-4, 3e-4];
        let a = pts[0].update(&de).unwrap();
        let b = rp.update(&de).unwrap();
        assert_eq!(a, b);
        let mut batch = CBatch::new(&mut pts);
        for k in 0..4 {
            batch.dstrain[3 * k..3 * k + 3].copy_from_slice(&de);
        }
        batch.run(&mut pts).unwrap();
        assert_eq!(&batch.stress[0..3], &b.stress);
        batch.commit(&mut pts).unwrap();
        let e = pts[1].update(&[f64::NAN, 0.0, 0.0]).unwrap_err();
        assert_eq!(e.kind, ErrorKind::InvalidInput);
        assert!(e.message.contains("non-finite"), "{}", e.message);
        let e =
            CModel::new("[law]\nkind = \"linear_elastic\"\nyoung = 1\npoisson = 0.3\nfoo = 1\n")
                .err()
                .unwrap();
        assert_eq!(e.kind, ErrorKind::InvalidScene);
        assert!(e.message.contains("foo"));
    }
}
