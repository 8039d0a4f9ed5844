//! Where does the material admit a shear band? A loss-of-ellipticity map of the Gauss points.
//!
//! After a converged increment, every point's incremental stiffness is measured by central
//! differences about the increment it just took (`D[:, k] = (σ(Δε + h e_k) − σ(Δε − h e_k)) / 2h`,
//! six batch updates from the committed state, reverted afterwards, so the run itself is not
//! changed), and `gm_critical_band` scans the band normals for the smallest determinant of the
//! acoustic tensor (Rice 1976). The indicator of a point is that determinant divided by the
//! one of its committed tangent (the Eq. 9 estimate for DEM RVEs, elliptic by construction):
//! `≤ 0` means the point's response admits a band. `h = probe · max|Δε|` per point, so that
//! the probes stay on the loading branch (an RVE answers unloading with a stiffer response).

use crate::backend::{BatchOut, MatError, MaterialBackend};

/// The measured indicators of every Gauss point.
#[derive(Clone, Debug)]
pub struct Ellipticity {
    /// `min det A(measured) / min det A(committed tangent)` per point; `≤ 0`: a band is admissible.
    pub ratio: Vec<f64>,
    /// Inclination of the critical band from the x axis (deg, 0–90) per point.
    pub inclination_deg: Vec<f64>,
    /// The measured incremental stiffness per point (row-major 3×3, Pa, engineering shear).
    pub measured: Vec<[f64; 9]>,
}

impl Ellipticity {
    /// Fraction of the points whose response admits a band.
    pub fn lost_fraction(&self) -> f64 {
        let n = self.ratio.len().max(1);
        self.ratio.iter().filter(|r| **r <= 0.0).count() as f64 / n as f64
    }

    /// Median of the ratio over all points.
    pub fn median_ratio(&self) -> f64 {
        median(self.ratio.clone())
    }

    /// Median of the critical inclination over the points that admit a band (NaN if none).
    pub fn median_inclination_lost(&self) -> f64 {
        let lost = self
            .ratio
            .iter()
            .zip(&self.inclination_deg)
            .filter(|(r, _)| **r <= 0.0)
            .map(|(_, a)| *a);
        median(lost.collect())
    }
}

/// Middle value of `v` after sorting (the upper one of an even count; NaN if empty).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Measure the indicators about each point's last increment `dstrain` (committed state, Voigt,
/// engineering shear), with the committed tangents `tangent` (row-major 3×3) as reference.
/// Leaves every point at its committed state (reverts the probes).
pub fn probe(
    mat: &mut dyn MaterialBackend,
    dstrain: &[[f64; 3]],
    tangent: &[[f64; 9]],
    probe: f64,
) -> Result<Ellipticity, MatError> {
    let n = dstrain.len();
    let h: Vec<f64> = dstrain
        .iter()
        .map(|d| (probe * d.iter().fold(0.0f64, |a, x| a.max(x.abs()))).max(1e-7))
        .collect();
    let mut out = BatchOut::new(n);
    let mut d = vec![[0.0f64; 9]; n];
    let result = (|| {
        for k in 0..3 {
            let (mut plus, mut minus) = (dstrain.to_vec(), dstrain.to_vec());
            for g in 0..n {
                plus[g][k] += h[g];
                minus[g][k] -= h[g];
            }
            mat.update_batch(&plus, &mut out)?;
            let sp = out.stress.clone();
            mat.update_batch(&minus, &mut out)?;
            for g in 0..n {
                for i in 0..3 {
                    d[g][3 * i + k] = (sp[g][i] - out.stress[g][i]) / (2.0 * h[g]);
                }
            }
        }
        Ok(())
    })();
    mat.revert()?;
    result?;
    let mut ratio = Vec::with_capacity(n);
    let mut inclination_deg = Vec::with_capacity(n);
    for g in 0..n {
        let measured = mat.critical_band(&d[g])?;
        let reference = mat.critical_band(&tangent[g])?;
        ratio.push(measured[0] / reference[0]);
        inclination_deg.push(measured[2]);
    }
    Ok(Ellipticity {
        ratio,
        inclination_deg,
        measured: d,
    })
}
