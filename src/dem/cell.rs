//! The periodic deformable cell. Its columns `h1`, `h2` are the cell vectors (m); a point's
//! cell coordinates are `s = H⁻¹ x`, and a periodic image is `x + H·S` for an integer shift `S`.

use crate::math::{Mat2, Vec2};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PeriodicCell {
    /// Cell matrix (columns are the cell vectors), m.
    pub h: Mat2,
    /// Cell matrix at the start of the RVE's life (reference for total strain), m.
    pub h_ref: Mat2,
}

impl PeriodicCell {
    /// A rectangular cell `lx × ly` (m).
    pub fn rectangle(lx: f64, ly: f64) -> Self {
        let h = Mat2::new(lx, 0.0, 0.0, ly);
        Self { h, h_ref: h }
    }

    /// Area `|det H|` (m²).
    pub fn area(&self) -> f64 {
        self.h.determinant().abs()
    }

    /// Perpendicular widths `(w1, w2)`: distance between the cell sides parallel to `h2`,
    /// resp. `h1` (m). A disc of diameter near these widths would touch its own image.
    pub fn widths(&self) -> (f64, f64) {
        let a = self.area();
        let h1 = Vec2::new(self.h[(0, 0)], self.h[(1, 0)]);
        let h2 = Vec2::new(self.h[(0, 1)], self.h[(1, 1)]);
        (a / h2.norm(), a / h1.norm())
    }

    /// Image shift vector `H·S` (m).
    #[inline]
    pub fn shift(&self, sx: i32, sy: i32) -> (f64, f64) {
        let (fx, fy) = (sx as f64, sy as f64);
        (
            self.h[(0, 0)] * fx + self.h[(0, 1)] * fy,
            self.h[(1, 0)] * fx + self.h[(1, 1)] * fy,
        )
    }

    /// Inverse cell matrix.
    pub fn inverse(&self) -> Mat2 {
        self.h.try_inverse().expect("degenerate periodic cell")
    }

    /// Small-strain total strain of the cell, `sym(H H_ref⁻¹ − I)` (Voigt, engineering shear).
    pub fn strain(&self) -> crate::math::Voigt {
        let f = self.h * self.h_ref.try_inverse().expect("degenerate reference cell");
        [f[(0, 0)] - 1.0, f[(1, 1)] - 1.0, f[(0, 1)] + f[(1, 0)]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_of_a_sheared_cell() {
        let mut c = PeriodicCell::rectangle(2.0, 1.0);
        c.h[(0, 1)] = 1.0; // h2 = (1, 1): shear the top side by 1
        let (w1, w2) = c.widths();
        assert!((w1 - 2.0 / 2f64.sqrt()).abs() < 1e-14);
        assert!((w2 - 1.0).abs() < 1e-14);
        assert_eq!(c.shift(1, 1), (3.0, 1.0));
    }
}
