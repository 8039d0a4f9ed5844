//! Objective post-processing definitions (documented in docs/biaxial-host.md).
//!
//! * Localization onset: the strain path is cut into windows of at least `localization_window`
//!   axial strain (whole increments; 0: every increment is a window). The onset is the first
//!   window of the first run of `localization_persist` consecutive windows in which the
//!   coefficient of variation (population std / mean) over all Gauss points of the deviatoric
//!   strain accumulated over the window, Δεq, exceeds `localization_cov`; the onset axial
//!   strain is the sample's axial strain at the end of that window. A window of fixed strain
//!   keeps the measure independent of how the solver cut the increments: the DEM noise has a
//!   floor that does not shrink with the increment, so per-increment CoV grows as increments
//!   get smaller, while over a window the noise adds up more slowly than a band's strain.
//! * Band angle: `f` = εq of the strain accumulated since the onset (`ε - ε_onset`, or the total
//!   strain without an onset), averaged per cell; cells with `f >= band_fraction · max f` enter an
//!   `f`-weighted principal-axis fit of their centres; the angle of the major axis with the
//!   horizontal (0–90°) is the band angle. Reported only when the fit is elongated (eigenvalue
//!   ratio > 8) and an onset was found.

use crate::output::deviatoric_strain;
use crate::solver::Fem;
use serde::{Deserialize, Serialize};

/// The onset rule (see the module documentation).
#[derive(Clone, Copy, Debug)]
pub struct OnsetRule {
    /// CoV of the window's Δεq above which a window counts.
    pub cov: f64,
    /// Consecutive windows needed.
    pub persist: usize,
    /// Smallest axial strain of a window (–; 0: every increment).
    pub window: f64,
}

/// Onset detector state (checkpointed).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Tracker {
    streak: usize,
    /// Gauss-point strains and the sample's axial strain where the current window started
    /// (empty before the first increment).
    window_strain: Vec<[f64; 3]>,
    window_axial: f64,
    /// Δ strain of the window that confirmed the onset.
    confirming_window: Vec<[f64; 3]>,
    candidate_strain: Vec<[f64; 3]>,
    candidate_axial: f64,
    candidate_increment: usize,
    pub onset_axial: Option<f64>,
    pub onset_increment: Option<usize>,
    pub onset_strain: Vec<[f64; 3]>,
    /// Mean `Fa` of the Gauss points whose `Δεq` in the window that confirmed the onset is at
    /// least half the largest, and of the others, when the onset was confirmed (before the band
    /// has gone past its peak; compare `fa_inside_band` at the end).
    #[serde(default)]
    pub fa_at_onset: Option<(f64, f64)>,
    /// After every converged increment: the sample's axial strain, and per Gauss point `Fa` and
    /// the total εq (for the history of the final band, see [`band_history`]).
    #[serde(default)]
    pub history: Vec<(f64, Vec<f64>, Vec<f64>)>,
    /// The fields at the `[output] snapshots` axial strains taken so far.
    #[serde(default)]
    pub snapshots: Vec<Snapshot>,
}

/// Spread of a Gauss-point field: minimum, mean, maximum and coefficient of variation
/// (population std / mean; 0 for a zero mean).
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Spread {
    pub min: f64,
    pub mean: f64,
    pub max: f64,
    pub cov: f64,
}

impl Spread {
    pub fn of(v: &[f64]) -> Spread {
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        Spread {
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            mean,
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            cov: if mean != 0.0 {
                var.sqrt() / mean.abs()
            } else {
                0.0
            },
        }
    }
}

/// The state at one of the `[output] snapshots` axial strains: the first converged increment
/// that reached it.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Snapshot {
    /// The requested axial strain and the one reached (–).
    pub target: f64,
    pub axial_strain: f64,
    /// Total deviatoric strain `εq` (Eq. 8) over the Gauss points.
    pub eps_q: Spread,
    /// `Fa` over the Gauss points (when the law reports it).
    pub fa: Option<Spread>,
    /// The pictures' file names (`eps_q_<tag>.png`, `fa_<tag>.png`).
    pub tag: String,
}

impl Tracker {
    /// The snapshot targets (of `targets`) first reached at axial strain `axial` and not yet
    /// taken, in increasing order.
    pub fn due_snapshots(&self, targets: &[f64], axial: f64) -> Vec<f64> {
        let mut due: Vec<f64> = targets
            .iter()
            .copied()
            .filter(|&t| axial >= t * (1.0 - 1e-9) && !self.snapshots.iter().any(|s| s.target == t))
            .collect();
        due.sort_by(f64::total_cmp);
        due
    }
}

/// File tag of the snapshot at axial strain `target`: `at_0.50pct` for 0.5 %.
pub fn snapshot_tag(target: f64) -> String {
    format!("at_{:.2}pct", 100.0 * target)
}

/// Pearson correlation of two Gauss-point fields (–, in [−1, 1]); `None` when either is constant
/// (or the lengths differ), since a pattern is then undefined. Scale-free: a field whose spread is
/// 1e-5 of its mean correlates as well as one with a strong contrast.
pub fn correlation(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.is_empty() {
        return None;
    }
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    (saa > 0.0 && sbb > 0.0).then(|| (sab / (saa * sbb).sqrt()).clamp(-1.0, 1.0))
}

/// Correlation with the final εq field above which the final pattern counts as selected (–).
pub const PATTERN_THRESHOLD: f64 = 0.5;

/// How early the final strain pattern was selected: after every converged increment of the
/// history, the correlation of the total εq field over the Gauss points with the final one
/// (`(axial strain, r)`; increments where either field is uniform are left out).
pub fn pattern_correlation(tracker: &Tracker, final_eq: &[f64]) -> Vec<(f64, f64)> {
    tracker
        .history
        .iter()
        .filter_map(|(a, _, eq)| correlation(eq, final_eq).map(|r| (*a, r)))
        .collect()
}

/// The axial strain from which the correlation `rows` (of [`pattern_correlation`]) stays at or
/// above `threshold` to the end of the run: where the final pattern's place is fixed. `None` if
/// the last row is below it (or there are none).
pub fn pattern_fixed_from(rows: &[(f64, f64)], threshold: f64) -> Option<f64> {
    rows.iter()
        .rev()
        .take_while(|(_, r)| *r >= threshold)
        .last()
        .map(|(a, _)| *a)
}

/// One row of the band history: means over the Gauss points of the final band's cells and over
/// the others.
#[derive(Clone, Copy, Debug)]
pub struct BandHistoryRow {
    pub axial_strain: f64,
    pub fa_inside: f64,
    pub fa_outside: f64,
    pub eps_q_inside: f64,
    pub eps_q_outside: f64,
}

/// The cells of the high-strain zone for the band history: the fifth of the cells (at least
/// one) with the largest cell mean of `f_gp` (εq accumulated since the onset, see
/// [`Tracker::band_field`]).
pub fn high_strain_cells(f_gp: &[f64]) -> Vec<bool> {
    let ne = f_gp.len() / 4;
    let cell: Vec<f64> = (0..ne)
        .map(|e| (0..4).map(|g| f_gp[4 * e + g]).sum::<f64>())
        .collect();
    let mut order: Vec<usize> = (0..ne).collect();
    order.sort_by(|&a, &b| cell[b].total_cmp(&cell[a]).then(a.cmp(&b)));
    let mut cells = vec![false; ne];
    for &e in order.iter().take((ne / 5).max(1)) {
        cells[e] = true;
    }
    cells
}

/// The history of `Fa` and εq inside and outside the cells `cells` (four Gauss points each).
/// Empty when either set is empty.
pub fn band_history(tracker: &Tracker, cells: &[bool]) -> Vec<BandHistoryRow> {
    let inside = cells.iter().filter(|c| **c).count();
    if inside == 0 || inside == cells.len() {
        return Vec::new();
    }
    let mean = |v: &[f64], want: bool| {
        let (mut s, mut n) = (0.0, 0usize);
        for (k, x) in v.iter().enumerate() {
            if cells.get(k / 4).copied().unwrap_or(false) == want {
                s += x;
                n += 1;
            }
        }
        s / n.max(1) as f64
    };
    tracker
        .history
        .iter()
        .map(|(a, fa, eq)| BandHistoryRow {
            axial_strain: *a,
            fa_inside: mean(fa, true),
            fa_outside: mean(fa, false),
            eps_q_inside: mean(eq, true),
            eps_q_outside: mean(eq, false),
        })
        .collect()
}

/// Coefficient of variation of the incremental εq over the Gauss points (0 without strain).
pub fn cov_deq(dstrain: &[[f64; 3]]) -> f64 {
    let v: Vec<f64> = dstrain.iter().map(deviatoric_strain).collect();
    let s = Spread::of(&v);
    if s.mean > 0.0 {
        s.cov
    } else {
        0.0
    }
}

impl Tracker {
    /// Feed one converged increment: the Gauss-point strains before and after it and the
    /// sample's axial strain before and after. Returns the CoV of the window it closed (`None`
    /// while a window is open or after the onset) and whether the onset has just been confirmed.
    pub fn feed(
        &mut self,
        before: &[[f64; 3]],
        after: &[[f64; 3]],
        axial_before: f64,
        axial_after: f64,
        increment: usize,
        rule: OnsetRule,
    ) -> (Option<f64>, bool) {
        if self.onset_axial.is_some() {
            return (None, false);
        }
        if self.window_strain.len() != before.len() {
            self.window_strain = before.to_vec();
            self.window_axial = axial_before;
        }
        // whole increments: the window closes with the first one that reaches its length
        if axial_after - self.window_axial < rule.window * (1.0 - 1e-9) {
            return (None, false);
        }
        let d: Vec<[f64; 3]> = after
            .iter()
            .zip(&self.window_strain)
            .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]])
            .collect();
        let cov = cov_deq(&d);
        let start = std::mem::replace(&mut self.window_strain, after.to_vec());
        self.window_axial = axial_after;
        if cov > rule.cov {
            if self.streak == 0 {
                self.candidate_strain = start;
                self.candidate_axial = axial_after;
                self.candidate_increment = increment;
            }
            self.streak += 1;
            if self.streak >= rule.persist.max(1) {
                self.onset_axial = Some(self.candidate_axial);
                self.onset_increment = Some(self.candidate_increment);
                self.onset_strain = std::mem::take(&mut self.candidate_strain);
                self.confirming_window = d;
                return (Some(cov), true);
            }
        } else {
            self.streak = 0;
        }
        (Some(cov), false)
    }

    /// Record `fa_at_onset` from the strain of the window that confirmed the onset and every
    /// point's `Fa`.
    pub fn record_fa_at_onset(&mut self, fa: &[f64]) {
        let d: Vec<f64> = self
            .confirming_window
            .iter()
            .map(deviatoric_strain)
            .collect();
        let max = d.iter().copied().fold(0.0f64, f64::max);
        let (mut si, mut ni, mut so, mut no) = (0.0, 0usize, 0.0, 0usize);
        for (x, f) in d.iter().zip(fa) {
            if *x >= 0.5 * max {
                si += f;
                ni += 1;
            } else {
                so += f;
                no += 1;
            }
        }
        if ni > 0 && no > 0 {
            self.fa_at_onset = Some((si / ni as f64, so / no as f64));
        }
    }

    /// εq of the strain accumulated since the onset (total strain without onset) per GP.
    pub fn band_field(&self, strain: &[[f64; 3]]) -> Vec<f64> {
        strain
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let e0 = self.onset_strain.get(k).copied().unwrap_or([0.0; 3]);
                deviatoric_strain(&[e[0] - e0[0], e[1] - e0[1], e[2] - e0[2]])
            })
            .collect()
    }
}

/// Result of the band fit.
#[derive(Clone, Debug)]
pub struct Band {
    /// Angle of the band with the horizontal (deg, 0–90), None when not elongated.
    pub angle_deg: Option<f64>,
    /// Signed inclination of the major axis from +x (deg, in (-90, 90]).
    pub signed_angle_deg: f64,
    pub elongation: f64,
    /// Cells in the band.
    pub cells: Vec<bool>,
}

/// Weighted principal-axis fit of the high-`f` cells (`f` per GP, averaged per cell).
pub fn fit_band(fem: &Fem, f_gp: &[f64], fraction: f64) -> Band {
    let ne = fem.mesh.elems.len();
    let cell: Vec<f64> = (0..ne)
        .map(|e| 0.25 * (0..4).map(|g| f_gp[4 * e + g]).sum::<f64>())
        .collect();
    let fmax = cell.iter().cloned().fold(0.0, f64::max);
    let cells: Vec<bool> = cell
        .iter()
        .map(|&v| fmax > 0.0 && v >= fraction * fmax)
        .collect();
    let (mut w, mut mx, mut my) = (0.0, 0.0, 0.0);
    for e in 0..ne {
        if cells[e] {
            let c = fem.mesh.centre(e);
            w += cell[e];
            mx += cell[e] * c[0];
            my += cell[e] * c[1];
        }
    }
    let mut out = Band {
        angle_deg: None,
        signed_angle_deg: f64::NAN,
        elongation: 0.0,
        cells,
    };
    if !(w > 0.0) || out.cells.iter().filter(|b| **b).count() < 3 {
        return out;
    }
    mx /= w;
    my /= w;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for e in 0..ne {
        if out.cells[e] {
            let c = fem.mesh.centre(e);
            let (dx, dy) = (c[0] - mx, c[1] - my);
            sxx += cell[e] * dx * dx;
            syy += cell[e] * dy * dy;
            sxy += cell[e] * dx * dy;
        }
    }
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) / 4.0 + sxy * sxy).sqrt();
    let (l1, l2) = (0.5 * tr + disc, 0.5 * tr - disc);
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let deg = theta.to_degrees();
    out.signed_angle_deg = deg;
    out.elongation = if l2 > 0.0 { l1 / l2 } else { f64::INFINITY };
    if out.elongation > 8.0 {
        out.angle_deg = Some(deg.abs().min(180.0 - deg.abs()));
    }
    out
}

/// Statistics of one RVE's contact network.
#[derive(Clone, Debug, Serialize)]
pub struct NetworkStats {
    pub contacts: usize,
    pub mean_fn: f64,
    pub max_fn: f64,
    /// Angle (deg) between the vertical (compression) axis and the major axis of the
    /// fn-weighted fabric of the branch vectors.
    pub strong_direction_from_vertical_deg: f64,
    /// Anisotropy of that force-weighted fabric, (λ1 - λ2) / (λ1 + λ2).
    pub force_anisotropy: f64,
}

pub fn network_stats(c: &[[f64; 5]]) -> NetworkStats {
    let (mut sxx, mut syy, mut sxy, mut tot, mut mx) = (0.0, 0.0, 0.0, 0.0, 0.0f64);
    for k in c {
        let (dx, dy) = (k[2] - k[0], k[3] - k[1]);
        let l = (dx * dx + dy * dy).sqrt().max(f64::MIN_POSITIVE);
        let (nx, ny) = (dx / l, dy / l);
        let f = k[4].max(0.0);
        sxx += f * nx * nx;
        syy += f * ny * ny;
        sxy += f * nx * ny;
        tot += f;
        mx = mx.max(k[4]);
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let from_vertical = 90.0 - theta.to_degrees().abs();
    let disc = ((sxx - syy).powi(2) / 4.0 + sxy * sxy).sqrt();
    NetworkStats {
        contacts: c.len(),
        mean_fn: if c.is_empty() {
            0.0
        } else {
            tot / c.len() as f64
        },
        max_fn: mx,
        strong_direction_from_vertical_deg: from_vertical,
        force_anisotropy: if tot > 0.0 {
            2.0 * disc / (sxx + syy)
        } else {
            0.0
        },
    }
}
