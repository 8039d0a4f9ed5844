//! Neighbour search: a Verlet list of disc pairs `(i, j, S)` (partner `j` seen through the
//! periodic image shift `S`) whose gap is below the skin, built with a bin grid in cell
//! coordinates so that it stays exact in a sheared, stretched cell.
//!
//! Bins are parallelograms whose perpendicular widths are at least the search cutoff, so a
//! disc's neighbours lie in its own and the 8 surrounding bins whatever the shear. The list
//! is rebuilt only when the accumulated motion could have let a pair outside it come into
//! contact (see [`crate::dem::Assembly`]).

use super::cell::PeriodicCell;
use super::particles::Particles;
use crate::error::{GmError, GmResult};
use serde::{Deserialize, Serialize};

/// A candidate pair: disc `i` and the image of disc `j > i` shifted by `(sx, sy)` cells.
/// `kn` (N/m) and `rsum = r_i + r_j` (m) are cached at build time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pair {
    pub i: u32,
    pub j: u32,
    pub sx: i32,
    pub sy: i32,
    pub kn: f64,
    pub rsum: f64,
}

/// Wrap every disc centre into the cell (`0 ≤ s < 1`); returns each disc's lattice jump `w`
/// (the disc moved by `−H·w`).
pub fn wrap_into_cell(p: &mut Particles, cell: &PeriodicCell) -> Vec<[i32; 2]> {
    let inv = cell.inverse();
    let mut jumps = vec![[0i32; 2]; p.len()];
    for k in 0..p.len() {
        let s1 = inv[(0, 0)] * p.x[k] + inv[(0, 1)] * p.y[k];
        let s2 = inv[(1, 0)] * p.x[k] + inv[(1, 1)] * p.y[k];
        let w1 = s1.floor() as i32;
        let w2 = s2.floor() as i32;
        if w1 != 0 || w2 != 0 {
            let (dx, dy) = cell.shift(w1, w2);
            p.x[k] -= dx;
            p.y[k] -= dy;
            jumps[k] = [w1, w2];
        }
    }
    jumps
}

/// Check that the cell can hold the discs: each perpendicular width must exceed twice the
/// search cutoff, so that no disc can reach two images of one partner or its own image.
pub fn check_cell_size(p: &Particles, cell: &PeriodicCell, skin: f64) -> GmResult<()> {
    let cutoff = 2.0 * p.max_radius() + skin;
    let (w1, w2) = cell.widths();
    let w = w1.min(w2);
    if w.is_nan() || w < 2.0 * cutoff {
        return Err(GmError::rve(format!(
            "periodic cell too small for its largest disc: width {w:.4e} m < 2·(2·r_max + skin) = {:.4e} m \
             (use more discs, smaller radii or a less distorted cell)",
            2.0 * cutoff
        )));
    }
    Ok(())
}

/// Build the Verlet list for discs already wrapped into the cell. Pairs come out sorted by
/// `(i, j, sx, sy)`, which makes the list (and every sum over it) deterministic.
pub fn build_pairs(p: &Particles, cell: &PeriodicCell, skin: f64, ec: f64) -> GmResult<Vec<Pair>> {
    check_cell_size(p, cell, skin)?;
    let n = p.len();
    let cutoff = 2.0 * p.max_radius() + skin;
    let (w1, w2) = cell.widths();
    let n1 = ((w1 / cutoff).floor() as usize).clamp(1, 1 << 12);
    let n2 = ((w2 / cutoff).floor() as usize).clamp(1, 1 << 12);
    let inv = cell.inverse();

    // Counting sort of discs into bins.
    let mut bin_of = vec![0usize; n];
    let mut count = vec![0usize; n1 * n2 + 1];
    for k in 0..n {
        let s1 = inv[(0, 0)] * p.x[k] + inv[(0, 1)] * p.y[k];
        let s2 = inv[(1, 0)] * p.x[k] + inv[(1, 1)] * p.y[k];
        let b1 = ((s1 * n1 as f64).floor() as isize).clamp(0, n1 as isize - 1) as usize;
        let b2 = ((s2 * n2 as f64).floor() as isize).clamp(0, n2 as isize - 1) as usize;
        let b = b2 * n1 + b1;
        bin_of[k] = b;
        count[b + 1] += 1;
    }
    for b in 0..n1 * n2 {
        count[b + 1] += count[b];
    }
    let start = count.clone();
    let mut fill = count;
    let mut members = vec![0u32; n];
    for k in 0..n {
        let b = bin_of[k];
        members[fill[b]] = k as u32;
        fill[b] += 1;
    }

    let mut pairs = Vec::with_capacity(4 * n);
    let mut local: Vec<Pair> = Vec::with_capacity(32);
    for i in 0..n {
        local.clear();
        let b = bin_of[i];
        let (b1, b2) = ((b % n1) as isize, (b / n1) as isize);
        let (xi, yi, ri) = (p.x[i], p.y[i], p.r[i]);
        for d2 in -1isize..=1 {
            let t2 = b2 + d2;
            let (c2, sy) = wrap_index(t2, n2);
            for d1 in -1isize..=1 {
                let t1 = b1 + d1;
                let (c1, sx) = wrap_index(t1, n1);
                let (shx, shy) = cell.shift(sx, sy);
                let tb = c2 * n1 + c1;
                for &j in &members[start[tb]..start[tb + 1]] {
                    let j = j as usize;
                    if j <= i {
                        continue;
                    }
                    let dx = p.x[j] + shx - xi;
                    let dy = p.y[j] + shy - yi;
                    let rsum = ri + p.r[j];
                    let reach = rsum + skin;
                    if dx * dx + dy * dy < reach * reach {
                        let rstar = 2.0 * ri * p.r[j] / rsum;
                        local.push(Pair {
                            i: i as u32,
                            j: j as u32,
                            sx,
                            sy,
                            kn: ec * rstar,
                            rsum,
                        });
                    }
                }
            }
        }
        local.sort_unstable_by_key(|q| (q.j, q.sx, q.sy));
        pairs.extend_from_slice(&local);
    }
    // The list lives until the next rebuild: give back the spare capacity.
    pairs.shrink_to_fit();
    Ok(pairs)
}

fn wrap_index(t: isize, n: usize) -> (usize, i32) {
    if t < 0 {
        ((t + n as isize) as usize, -1)
    } else if t >= n as isize {
        ((t - n as isize) as usize, 1)
    } else {
        (t as usize, 0)
    }
}

/// Brute-force reference: every `(i, j > i, S)` with `S ∈ {-1, 0, 1}²` within reach.
/// Used by tests to check [`build_pairs`].
pub fn brute_force_pairs(
    p: &Particles,
    cell: &PeriodicCell,
    skin: f64,
) -> Vec<(u32, u32, i32, i32)> {
    let mut out = Vec::new();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            for sy in -1..=1 {
                for sx in -1..=1 {
                    let (shx, shy) = cell.shift(sx, sy);
                    let dx = p.x[j] + shx - p.x[i];
                    let dy = p.y[j] + shy - p.y[i];
                    let reach = p.r[i] + p.r[j] + skin;
                    if dx * dx + dy * dy < reach * reach {
                        out.push((i as u32, j as u32, sx, sy));
                    }
                }
            }
        }
    }
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::rng::Rng;

    #[test]
    fn bin_grid_finds_exactly_the_brute_force_pairs_in_a_sheared_cell() {
        let mut rng = Rng::new(3);
        let n = 300;
        let xy: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.range(0.0, 0.1), rng.range(0.0, 0.08)])
            .collect();
        let r: Vec<f64> = (0..n).map(|_| rng.range(1e-3, 3e-3)).collect();
        let mut p = Particles::new(&xy, &r, 2650.0, 2e-3);
        let mut cell = PeriodicCell::rectangle(0.1, 0.08);
        cell.h[(0, 1)] = 0.035; // strong shear
        cell.h[(1, 0)] = -0.01;
        let skin = 0.6e-3;
        wrap_into_cell(&mut p, &cell);
        let fast: Vec<_> = build_pairs(&p, &cell, skin, 1e8)
            .unwrap()
            .iter()
            .map(|q| (q.i, q.j, q.sx, q.sy))
            .collect();
        let mut sorted = fast.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, brute_force_pairs(&p, &cell, skin));
        assert_eq!(sorted, fast, "pairs must come out sorted");
    }

    #[test]
    fn too_small_cell_is_an_error() {
        let p = Particles::new(&[[0.001, 0.001]], &[3e-3], 2650.0, 2e-3);
        let cell = PeriodicCell::rectangle(0.01, 0.01);
        let e = build_pairs(&p, &cell, 1e-3, 1e8).unwrap_err();
        assert_eq!(e.kind, crate::ErrorKind::RveFailure);
        assert!(e.message.contains("too small"));
    }
}
