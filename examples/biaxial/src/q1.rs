//! The bilinear quadrilateral (Q1) in plane strain with 2×2 Gauss integration.
//!
//! Strain is small and in Voigt form (xx, yy, xy) with engineering shear `γxy = ∂ux/∂y + ∂uy/∂x`;
//! element dofs are ordered `[ux0, uy0, ux1, uy1, …]`. Thickness is 1 m: forces are N per m.
//!
//! Two strain operators: the standard one (`B`, full 2×2 integration) and the mean-dilatation
//! one (`B̄`, Hughes' B-bar in its 2D form): the in-plane volumetric strain `εxx + εyy` at each
//! Gauss point is replaced by its element average, the deviatoric part and the shear are kept,
//! i.e. `ε̄xx = εxx + ½(ε̄v − εv)`, `ε̄yy = εyy + ½(ε̄v − εv)`. It removes the volumetric
//! locking of full integration for (nearly) isochoric or dilatant plastic flow, which otherwise
//! stiffens the inclined kinematics of a shear band; it passes the patch test. Internal forces
//! and stiffness use the same operator (`B̄ᵀσ`, `B̄ᵀDB̄`), so Newton stays consistent.

/// Which strain operator the elements use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Formulation {
    /// Standard Q1 with full 2×2 integration.
    #[default]
    Full,
    /// Mean-dilatation (B-bar) Q1, still 2×2 Gauss points.
    Bbar,
}

/// Natural coordinates of the element nodes (counter-clockwise from (-1, -1)).
pub const NODE_XI: [[f64; 2]; 4] = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];

/// Natural coordinates of the 2×2 Gauss points (same order as the nodes), all weights 1.
pub fn gauss_points() -> [[f64; 2]; 4] {
    let g = 1.0 / 3f64.sqrt();
    [[-g, -g], [g, -g], [g, g], [-g, g]]
}

/// Shape functions at (ξ, η).
pub fn shape(xi: f64, eta: f64) -> [f64; 4] {
    let mut n = [0.0; 4];
    for a in 0..4 {
        n[a] = 0.25 * (1.0 + xi * NODE_XI[a][0]) * (1.0 + eta * NODE_XI[a][1]);
    }
    n
}

/// Strain-displacement data at one Gauss point.
#[derive(Clone, Copy, Debug)]
pub struct GaussData {
    /// `dN_a/dx`, `dN_a/dy`.
    pub dn: [[f64; 2]; 4],
    /// Strain operator (3 × 8, Voigt rows xx, yy, xy; element dof columns): `B` or `B̄`.
    pub b: [[f64; 8]; 3],
    /// `det J · w` (m², thickness 1).
    pub wdet: f64,
    /// Physical position (m).
    pub x: [f64; 2],
}

/// An element that cannot be integrated.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ElementError {
    /// The element is inverted or degenerate at a Gauss point (`det J ≤ 0` or NaN).
    #[error("element with non-positive Jacobian {det:e}")]
    Jacobian { det: f64 },
}

/// For the callers that still carry errors as text (the solver's `?`).
impl From<ElementError> for String {
    fn from(e: ElementError) -> String {
        e.to_string()
    }
}

/// Gauss data of an element with node coordinates `xy` and strain operator `formulation`.
/// Errors on a non-positive Jacobian.
pub fn element_gauss_with(
    xy: &[[f64; 2]; 4],
    formulation: Formulation,
) -> Result<[GaussData; 4], ElementError> {
    let mut out = [GaussData {
        dn: [[0.0; 2]; 4],
        b: [[0.0; 8]; 3],
        wdet: 0.0,
        x: [0.0; 2],
    }; 4];
    for (g, p) in gauss_points().iter().enumerate() {
        let (xi, eta) = (p[0], p[1]);
        let mut dnat = [[0.0; 2]; 4];
        for a in 0..4 {
            dnat[a][0] = 0.25 * NODE_XI[a][0] * (1.0 + eta * NODE_XI[a][1]);
            dnat[a][1] = 0.25 * NODE_XI[a][1] * (1.0 + xi * NODE_XI[a][0]);
        }
        // J[i][k] = ∂x_i/∂ξ_k
        let mut j = [[0.0; 2]; 2];
        for a in 0..4 {
            for i in 0..2 {
                for k in 0..2 {
                    j[i][k] += xy[a][i] * dnat[a][k];
                }
            }
        }
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if !(det > 0.0) {
            return Err(ElementError::Jacobian { det });
        }
        let inv = [
            [j[1][1] / det, -j[0][1] / det],
            [-j[1][0] / det, j[0][0] / det],
        ];
        let n = shape(xi, eta);
        for a in 0..4 {
            // dN/dx_i = dN/dξ_k ∂ξ_k/∂x_i
            out[g].dn[a][0] = dnat[a][0] * inv[0][0] + dnat[a][1] * inv[1][0];
            out[g].dn[a][1] = dnat[a][0] * inv[0][1] + dnat[a][1] * inv[1][1];
            out[g].x[0] += n[a] * xy[a][0];
            out[g].x[1] += n[a] * xy[a][1];
        }
        out[g].wdet = det;
    }
    // element-averaged derivatives for the mean dilatation
    let area: f64 = out.iter().map(|g| g.wdet).sum();
    let mut bar = [[0.0; 2]; 4];
    for g in &out {
        for a in 0..4 {
            for i in 0..2 {
                bar[a][i] += g.wdet * g.dn[a][i] / area;
            }
        }
    }
    for g in out.iter_mut() {
        for a in 0..4 {
            let (bx, by) = (g.dn[a][0], g.dn[a][1]);
            g.b[0][2 * a] = bx;
            g.b[1][2 * a + 1] = by;
            g.b[2][2 * a] = by;
            g.b[2][2 * a + 1] = bx;
            if formulation == Formulation::Bbar {
                // ½(ε̄v − εv) added to εxx and εyy
                let cx = 0.5 * (bar[a][0] - bx);
                let cy = 0.5 * (bar[a][1] - by);
                g.b[0][2 * a] += cx;
                g.b[1][2 * a] += cx;
                g.b[0][2 * a + 1] += cy;
                g.b[1][2 * a + 1] += cy;
            }
        }
    }
    Ok(out)
}

/// Strain (Voigt, engineering shear) from element nodal displacements `ue` (8 values).
pub fn strain(gd: &GaussData, ue: &[f64; 8]) -> [f64; 3] {
    let mut e = [0.0; 3];
    for i in 0..3 {
        for c in 0..8 {
            e[i] += gd.b[i][c] * ue[c];
        }
    }
    e
}

/// Adds `Bᵀ σ w detJ` to the element internal force `fe`.
pub fn add_internal_force(gd: &GaussData, s: &[f64; 3], fe: &mut [f64; 8]) {
    for c in 0..8 {
        fe[c] += gd.wdet * (gd.b[0][c] * s[0] + gd.b[1][c] * s[1] + gd.b[2][c] * s[2]);
    }
}

/// Adds `Bᵀ D B w detJ` to the element stiffness `ke` (row-major 8×8); `d` row-major 3×3,
/// not necessarily symmetric.
pub fn add_stiffness(gd: &GaussData, d: &[f64; 9], ke: &mut [[f64; 8]; 8]) {
    let b = &gd.b;
    // DB (3×8)
    let mut db = [[0.0; 8]; 3];
    for i in 0..3 {
        for c in 0..8 {
            db[i][c] = d[3 * i] * b[0][c] + d[3 * i + 1] * b[1][c] + d[3 * i + 2] * b[2][c];
        }
    }
    for r in 0..8 {
        for c in 0..8 {
            ke[r][c] += gd.wdet * (b[0][r] * db[0][c] + b[1][r] * db[1][c] + b[2][r] * db[2][c]);
        }
    }
}
