//! Statistics and the Pareto front of a speed/accuracy study (no engine code: shared with
//! tests/study.rs through `#[path]`).

/// Mean of `x` (NaN for an empty slice).
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample standard deviation (n − 1); 0 for fewer than two values.
pub fn sd(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    let m = mean(x);
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
}

/// Error of one setting's runs against a reference, for one metric.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorStat {
    /// Mean of the setting over its seeds.
    pub mean: f64,
    /// Seed-to-seed standard deviation of the setting.
    pub sd: f64,
    /// `mean − mean_ref`.
    pub bias: f64,
    /// Standard error of the bias, `sqrt(sd²/n + sd_ref²/n_ref)`: a bias several times this
    /// is a systematic effect of the setting even when the error is below the floor.
    pub bias_se: f64,
    /// Root mean square over the setting's seeds of `x_s − mean_ref`, relative to `|mean_ref|`:
    /// the expected error of ONE run with this setting (bias and scatter together).
    pub rel_rms: f64,
    /// The reference's own seed-to-seed scatter relative to `|mean_ref|`: the floor below which
    /// no error is claimed (one reference run is itself this far from the reference mean).
    pub rel_floor: f64,
    /// `rel_rms > rel_floor`: the error is resolved (above the reference's scatter).
    pub resolved: bool,
}

impl ErrorStat {
    /// The error as reported: `rel_rms`, but never below the floor.
    pub fn reported(&self) -> f64 {
        self.rel_rms.max(self.rel_floor)
    }
}

/// Error of `values` (one per seed) against the reference runs `reference` (one per seed).
pub fn error_stat(values: &[f64], reference: &[f64]) -> ErrorStat {
    let mr = mean(reference);
    let scale = mr.abs().max(1e-300);
    let m = mean(values);
    let rms = if values.is_empty() {
        f64::NAN
    } else {
        (values.iter().map(|v| (v - mr) * (v - mr)).sum::<f64>() / values.len() as f64).sqrt()
    };
    let floor = sd(reference) / scale;
    let rel_rms = rms / scale;
    ErrorStat {
        mean: m,
        sd: sd(values),
        bias: m - mr,
        bias_se: (sd(values).powi(2) / values.len().max(1) as f64
            + sd(reference).powi(2) / reference.len().max(1) as f64)
            .sqrt(),
        rel_rms,
        rel_floor: floor,
        resolved: rel_rms > floor,
    }
}

/// Indices of the points on the Pareto front of (cost, error), both minimised: a point is on
/// the front when no other point has cost ≤ and error ≤ with one of them strictly smaller.
/// Points with a non-finite coordinate are never on it. Sorted by increasing cost; of exact
/// duplicates only the first index is kept.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len())
        .filter(|&k| points[k].0.is_finite() && points[k].1.is_finite())
        .collect();
    // By cost, then error, then index: a sweep keeps each point whose error is below every
    // cheaper-or-equal point's.
    idx.sort_by(|&a, &b| {
        points[a]
            .0
            .partial_cmp(&points[b].0)
            .unwrap()
            .then(points[a].1.partial_cmp(&points[b].1).unwrap())
            .then(a.cmp(&b))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for k in idx {
        if points[k].1 < best {
            best = points[k].1;
            front.push(k);
        }
    }
    front
}

/// The cheapest point whose error is at most `target`, if any.
pub fn cheapest_within(points: &[(f64, f64)], target: f64) -> Option<usize> {
    pareto_front(points)
        .into_iter()
        .find(|&k| points[k].1 <= target)
}
