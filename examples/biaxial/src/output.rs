//! Text outputs: `curve.csv`, `summary.json`, and the ParaView series (`.vtu` per saved
//! increment plus `biaxial.pvd`). Cell data are averages over the cell's four Gauss points.
//! Sign conventions in the files: stresses in Pa tension positive (Voigt xx, yy, xy), `p`, `εv`
//! and the sample's `axial_strain`, `platen_force` compression positive.

use crate::solver::Fem;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// One line of `curve.csv` (one converged increment; row 0 is the initial state).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    pub increment: usize,
    /// Axial strain of the sample `-u_top / H` (compression positive).
    pub axial_strain: f64,
    /// `q = (σa - σc) / 2` with `σa = F / W` and `σc` the confining pressure (Pa).
    pub deviatoric_stress: f64,
    /// `p = (σa + σc) / 2` (Pa, compression positive).
    pub mean_stress: f64,
    /// Area average of the Gauss-point `εv` (compression positive).
    pub volumetric_strain: f64,
    /// Force of the top platen on the sample (N per m thickness, compression positive).
    pub platen_force: f64,
    /// Force of the bottom platen (N/m, compression positive; equals `platen_force` at equilibrium).
    pub bottom_force: f64,
    /// Area averages of `-σyy` and `-σxx` over the Gauss points (Pa).
    pub mean_gp_axial_stress: f64,
    pub mean_gp_lateral_stress: f64,
    /// Newton iterations and cut-backs of this increment.
    pub iterations: usize,
    pub cutbacks: usize,
    /// DEM steps spent by all RVE updates of this increment (incl. failed attempts' last ones).
    pub dem_steps: f64,
    /// Final relative residual.
    pub residual: f64,
    /// Coefficient of variation of the incremental `εq` over the Gauss points.
    pub cov_deq: f64,
    /// The same for the `εq` accumulated over the onset window this increment closed
    /// (`[analysis] localization_window`; NaN while the window is open or after the onset).
    #[serde(default = "nan")]
    pub cov_deq_window: f64,
    /// Wall time of the increment and the part spent in the plugin (s).
    pub wall_s: f64,
    pub material_s: f64,
    /// Fraction of the Gauss points whose measured response admits a band (`[output]
    /// ellipticity_every`; NaN when not probed at this increment).
    #[serde(default = "nan")]
    pub ellipticity_lost_fraction: f64,
    /// Median over the Gauss points of `min det A(measured) / min det A(committed tangent)`
    /// (1: as stiff against banding as the Eq. 9 estimate; ≤ 0: a band is admissible; NaN
    /// when not probed).
    #[serde(default = "nan")]
    pub ellipticity_median_ratio: f64,
    /// Median critical band inclination from the x axis over those points (deg; NaN if none).
    #[serde(default = "nan")]
    pub ellipticity_band_inclination_deg: f64,
    /// Relative residual after every iteration, `;`-separated.
    pub residual_history: String,
}

fn nan() -> f64 {
    f64::NAN
}

pub const CSV_HEADER: &str = "increment,axial_strain,deviatoric_stress_Pa,mean_stress_Pa,volumetric_strain,platen_force_N_per_m,bottom_force_N_per_m,mean_gp_axial_stress_Pa,mean_gp_lateral_stress_Pa,iterations,cutbacks,dem_steps,residual,cov_deq,cov_deq_window,wall_s,material_s,ellipticity_lost_fraction,ellipticity_median_ratio,ellipticity_band_inclination_deg,residual_history";

/// One line of `curve.csv` as written: the columns of [`CSV_HEADER`] (the field names, renamed
/// where the header carries a unit) with the number format of each (`{:e}`: shortest
/// round-tripping scientific notation; `{:.6}` for times; plain `{}` for counts and the
/// ellipticity columns).
#[derive(Serialize)]
struct CurveLine<'a> {
    increment: usize,
    #[serde(serialize_with = "sci")]
    axial_strain: f64,
    #[serde(rename = "deviatoric_stress_Pa", serialize_with = "sci")]
    deviatoric_stress: f64,
    #[serde(rename = "mean_stress_Pa", serialize_with = "sci")]
    mean_stress: f64,
    #[serde(serialize_with = "sci")]
    volumetric_strain: f64,
    #[serde(rename = "platen_force_N_per_m", serialize_with = "sci")]
    platen_force: f64,
    #[serde(rename = "bottom_force_N_per_m", serialize_with = "sci")]
    bottom_force: f64,
    #[serde(rename = "mean_gp_axial_stress_Pa", serialize_with = "sci")]
    mean_gp_axial_stress: f64,
    #[serde(rename = "mean_gp_lateral_stress_Pa", serialize_with = "sci")]
    mean_gp_lateral_stress: f64,
    iterations: usize,
    cutbacks: usize,
    #[serde(serialize_with = "plain")]
    dem_steps: f64,
    #[serde(serialize_with = "sci")]
    residual: f64,
    #[serde(serialize_with = "sci")]
    cov_deq: f64,
    #[serde(serialize_with = "sci")]
    cov_deq_window: f64,
    #[serde(serialize_with = "micro")]
    wall_s: f64,
    #[serde(serialize_with = "micro")]
    material_s: f64,
    #[serde(serialize_with = "plain")]
    ellipticity_lost_fraction: f64,
    #[serde(serialize_with = "plain")]
    ellipticity_median_ratio: f64,
    #[serde(serialize_with = "plain")]
    ellipticity_band_inclination_deg: f64,
    residual_history: &'a str,
}

fn sci<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{x:e}"))
}

fn micro<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{x:.6}"))
}

fn plain<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(x)
}

impl<'a> From<&'a Row> for CurveLine<'a> {
    fn from(r: &'a Row) -> Self {
        CurveLine {
            increment: r.increment,
            axial_strain: r.axial_strain,
            deviatoric_stress: r.deviatoric_stress,
            mean_stress: r.mean_stress,
            volumetric_strain: r.volumetric_strain,
            platen_force: r.platen_force,
            bottom_force: r.bottom_force,
            mean_gp_axial_stress: r.mean_gp_axial_stress,
            mean_gp_lateral_stress: r.mean_gp_lateral_stress,
            iterations: r.iterations,
            cutbacks: r.cutbacks,
            dem_steps: r.dem_steps,
            residual: r.residual,
            cov_deq: r.cov_deq,
            cov_deq_window: r.cov_deq_window,
            wall_s: r.wall_s,
            material_s: r.material_s,
            ellipticity_lost_fraction: r.ellipticity_lost_fraction,
            ellipticity_median_ratio: r.ellipticity_median_ratio,
            ellipticity_band_inclination_deg: r.ellipticity_band_inclination_deg,
            residual_history: &r.residual_history,
        }
    }
}

/// The text of `curve.csv`: the header line, then one line per row.
pub fn curve_csv(rows: &[Row]) -> std::io::Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    if rows.is_empty() {
        // serde writes the header with the first record
        w.write_record(CSV_HEADER.split(','))?;
    }
    for r in rows {
        w.serialize(CurveLine::from(r))?;
    }
    w.into_inner().map_err(|e| e.into_error())
}

/// Write the whole curve (rewritten after every increment: a few hundred lines at most).
pub fn write_csv(path: &Path, rows: &[Row]) -> std::io::Result<()> {
    write_atomic(path, &curve_csv(rows)?)
}

/// Write via a temporary file and a rename (a killed run never leaves half a file).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp~");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// Per-cell fields for the VTU file.
pub struct CellFields<'a> {
    pub fem: &'a Fem,
    pub u: &'a [f64],
    pub strain: &'a [[f64; 3]],
    pub stress: &'a [[f64; 3]],
    pub state_names: &'a [String],
    pub states: &'a [Vec<f64>],
    /// The last loss-of-ellipticity probe (per Gauss point), if any.
    pub ellipticity: Option<&'a crate::ellipticity::Ellipticity>,
}

fn cell_avg<T>(v: &[T], e: usize, f: impl Fn(&T) -> f64) -> f64 {
    0.25 * (0..4).map(|g| f(&v[4 * e + g])).sum::<f64>()
}

fn vtk_name(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// One `.vtu` (ASCII XML UnstructuredGrid of VTK_QUAD cells, undeformed coordinates;
/// use ParaView's "Warp By Vector" with `displacement`).
pub fn write_vtu(path: &Path, c: &CellFields) -> std::io::Result<()> {
    let m = &c.fem.mesh;
    let (np, ne) = (m.n_nodes(), m.elems.len());
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n<UnstructuredGrid>\n");
    let _ = writeln!(s, "<Piece NumberOfPoints=\"{np}\" NumberOfCells=\"{ne}\">");
    s.push_str(
        "<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n",
    );
    for p in &m.nodes {
        let _ = writeln!(s, "{:e} {:e} 0", p[0], p[1]);
    }
    s.push_str("</DataArray>\n</Points>\n<Cells>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for e in &m.elems {
        let _ = writeln!(s, "{} {} {} {}", e[0], e[1], e[2], e[3]);
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    for k in 0..ne {
        let _ = write!(s, "{} ", 4 * (k + 1));
    }
    s.push_str("\n</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
    for _ in 0..ne {
        s.push_str("9 ");
    }
    s.push_str("\n</DataArray>\n</Cells>\n<PointData Vectors=\"displacement\">\n");
    s.push_str("<DataArray type=\"Float64\" Name=\"displacement\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for n in 0..np {
        let _ = writeln!(s, "{:e} {:e} 0", c.u[2 * n], c.u[2 * n + 1]);
    }
    s.push_str("</DataArray>\n</PointData>\n<CellData>\n");
    let vec3 = |s: &mut String, name: &str, f: &dyn Fn(usize, usize) -> f64| {
        let _ = writeln!(
            s,
            "<DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"ascii\">"
        );
        for e in 0..ne {
            let _ = writeln!(s, "{:e} {:e} {:e}", f(e, 0), f(e, 1), f(e, 2));
        }
        s.push_str("</DataArray>\n");
    };
    let scal = |s: &mut String, name: &str, f: &dyn Fn(usize) -> f64| {
        let _ = writeln!(
            s,
            "<DataArray type=\"Float64\" Name=\"{}\" format=\"ascii\">",
            vtk_name(name)
        );
        for e in 0..ne {
            let _ = write!(s, "{:e} ", f(e));
        }
        s.push_str("\n</DataArray>\n");
    };
    vec3(&mut s, "strain_xx_yy_gxy", &|e, i| {
        cell_avg(c.strain, e, |v| v[i])
    });
    vec3(&mut s, "stress_xx_yy_xy", &|e, i| {
        cell_avg(c.stress, e, |v| v[i])
    });
    scal(&mut s, "eps_q", &|e| {
        cell_avg(c.strain, e, deviatoric_strain)
    });
    scal(&mut s, "eps_v", &|e| {
        cell_avg(c.strain, e, |v| -(v[0] + v[1]))
    });
    scal(&mut s, "p", &|e| {
        cell_avg(c.stress, e, |v| -0.5 * (v[0] + v[1]))
    });
    scal(&mut s, "q", &|e| cell_avg(c.stress, e, deviatoric_stress));
    for (k, name) in c.state_names.iter().enumerate() {
        scal(&mut s, &format!("state_{name}"), &|e| {
            cell_avg(c.states, e, |v| v[k])
        });
    }
    if let Some(el) = c.ellipticity {
        scal(&mut s, "ellipticity_ratio", &|e| {
            cell_avg(&el.ratio, e, |v| *v)
        });
        scal(&mut s, "band_inclination_deg", &|e| {
            cell_avg(&el.inclination_deg, e, |v| *v)
        });
    }
    s.push_str("</CellData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    write_atomic(path, s.as_bytes())
}

/// The `.pvd` collection: (time = axial strain, file name) pairs.
pub fn write_pvd(path: &Path, entries: &[(f64, String)]) -> std::io::Result<()> {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
    );
    for (t, f) in entries {
        let _ = writeln!(
            s,
            "<DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
        );
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    write_atomic(path, s.as_bytes())
}

/// `εq = sqrt(2 e_ij e_ij)` (Eq. 8, 2D) of a Voigt strain with engineering shear.
pub fn deviatoric_strain(e: &[f64; 3]) -> f64 {
    let d = 0.5 * (e[0] - e[1]);
    (4.0 * d * d + e[2] * e[2]).sqrt()
}

/// `q = sqrt(s_ij s_ij / 2)` (Eq. 7, 2D).
pub fn deviatoric_stress(s: &[f64; 3]) -> f64 {
    let d = 0.5 * (s[0] - s[1]);
    (d * d + s[2] * s[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: usize) -> Row {
        Row {
            increment: k,
            axial_strain: 1.0e-3 * k as f64,
            deviatoric_stress: 123456.789,
            mean_stress: -2.0,
            volumetric_strain: 1.0 / 3.0,
            platen_force: 0.0,
            bottom_force: 1e300,
            mean_gp_axial_stress: -0.0,
            mean_gp_lateral_stress: 5e-324,
            iterations: 3,
            cutbacks: 1,
            dem_steps: 12345.0,
            residual: 1.5e-7,
            cov_deq: f64::NAN,
            cov_deq_window: f64::NAN,
            wall_s: 0.1234567,
            material_s: 2.0,
            ellipticity_lost_fraction: f64::NAN,
            ellipticity_median_ratio: 0.25,
            ellipticity_band_inclination_deg: -45.0,
            residual_history: "1e-2;3.5e-5".into(),
        }
    }

    /// The header is CSV_HEADER and every line has each column's format (scientific notation
    /// for the physics, six decimals for times, plain numbers for counts and ellipticity).
    #[test]
    fn curve_csv_lines() {
        let text = String::from_utf8(curve_csv(&[row(0), row(7)]).unwrap()).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(CSV_HEADER));
        // the format of the hand-written writer this one replaced
        let r = row(7);
        let by_hand = format!(
            "{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{},{},{},{:e},{:e},{:e},{:.6},{:.6},{},{},{},{}",
            r.increment,
            r.axial_strain,
            r.deviatoric_stress,
            r.mean_stress,
            r.volumetric_strain,
            r.platen_force,
            r.bottom_force,
            r.mean_gp_axial_stress,
            r.mean_gp_lateral_stress,
            r.iterations,
            r.cutbacks,
            r.dem_steps,
            r.residual,
            r.cov_deq,
            r.cov_deq_window,
            r.wall_s,
            r.material_s,
            r.ellipticity_lost_fraction,
            r.ellipticity_median_ratio,
            r.ellipticity_band_inclination_deg,
            r.residual_history
        );
        assert_eq!(
            lines.next(),
            Some("0,0e0,1.23456789e5,-2e0,3.333333333333333e-1,0e0,1e300,-0e0,5e-324,3,1,12345,1.5e-7,NaN,NaN,0.123457,2.000000,NaN,0.25,-45,1e-2;3.5e-5")
        );
        assert_eq!(lines.next(), Some(by_hand.as_str()));
        assert_eq!(lines.next(), None);
        assert!(text.ends_with('\n'));
        let empty = String::from_utf8(curve_csv(&[]).unwrap()).unwrap();
        assert_eq!(empty, format!("{CSV_HEADER}\n"));
    }
}
