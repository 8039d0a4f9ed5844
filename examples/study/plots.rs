//! Error-against-cost pictures (log–log) with the Pareto front and the reference's scatter.

use crate::pareto::pareto_front;
use crate::plot::{Canvas, Rgb, BLACK};
use std::path::Path;

/// A group of points (one knob, or one level) with one colour.
pub struct Group {
    pub label: String,
    pub colour: Rgb,
    /// `(cost, error, name)`; the name is written beside the point when `label_points`.
    pub pts: Vec<(f64, f64, String)>,
}

pub const PALETTE: [Rgb; 8] = [
    [200, 40, 30],
    [31, 90, 180],
    [40, 150, 60],
    [150, 60, 170],
    [230, 130, 20],
    [20, 160, 170],
    [120, 120, 120],
    [170, 120, 60],
];

fn log_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for x in v.filter(|x| x.is_finite() && *x > 0.0) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if lo > hi {
        return (0.0, 1.0);
    }
    let (a, b) = (lo.log10().floor(), hi.log10().ceil());
    (a, if b <= a { a + 1.0 } else { b })
}

/// Draw `groups` as points, the Pareto front of all their points as a step line, and the
/// error floor (the reference's relative seed-to-seed scatter) as a grey line; save a PNG.
pub fn pareto_png(
    path: &Path,
    title: &str,
    xlabel: &str,
    groups: &[Group],
    floor: f64,
    label_points: bool,
) -> Result<(), String> {
    let (w, h) = (900.0, 620.0);
    let mut c = Canvas::new(w as usize, h as usize);
    let (ml, mr, mt, mb) = (90.0, 30.0, 40.0, 60.0);
    let (pw, ph) = (w - ml - mr, h - mt - mb);
    // Only points drawable on log axes (a reference with one seed has error 0).
    let ok = |p: &(f64, f64, String)| p.0.is_finite() && p.1.is_finite() && p.0 > 0.0 && p.1 > 0.0;
    let all: Vec<(f64, f64)> = groups
        .iter()
        .flat_map(|g| g.pts.iter().filter(|p| ok(p)).map(|p| (p.0, p.1)))
        .collect();
    let (x0, x1) = log_range(all.iter().map(|p| p.0));
    let (y0, y1) = log_range(all.iter().map(|p| p.1).chain([floor]));
    let tx = |x: f64| ml + (x.log10() - x0) / (x1 - x0) * pw;
    let ty = |y: f64| mt + ph - (y.log10() - y0) / (y1 - y0) * ph;
    c.text(
        0.5 * (w - Canvas::text_width(title, 2)),
        8.0,
        title,
        2,
        BLACK,
    );
    for d in (x0 as i64)..=(x1 as i64) {
        let x = tx(10f64.powi(d as i32));
        c.line(x, mt, x, mt + ph, 1.0, [225, 225, 225]);
        let s = format!("1e{d}");
        c.text(
            x - 0.5 * Canvas::text_width(&s, 1),
            mt + ph + 6.0,
            &s,
            1,
            BLACK,
        );
    }
    for d in (y0 as i64)..=(y1 as i64) {
        let y = ty(10f64.powi(d as i32));
        c.line(ml, y, ml + pw, y, 1.0, [225, 225, 225]);
        let s = format!("1e{d}");
        c.text(ml - 8.0 - Canvas::text_width(&s, 1), y - 4.0, &s, 1, BLACK);
    }
    c.line(ml, mt + ph, ml + pw, mt + ph, 1.5, BLACK);
    c.line(ml, mt, ml, mt + ph, 1.5, BLACK);
    c.text(
        ml + 0.5 * (pw - Canvas::text_width(xlabel, 1)),
        mt + ph + 26.0,
        xlabel,
        1,
        BLACK,
    );
    c.text(
        8.0,
        mt - 16.0,
        "relative error (max over headline metrics)",
        1,
        BLACK,
    );
    if floor.is_finite() && floor > 0.0 {
        let y = ty(floor);
        let mut x = ml;
        while x < ml + pw {
            c.line(x, y, (x + 8.0).min(ml + pw), y, 1.5, [150, 150, 150]);
            x += 14.0;
        }
        c.text(
            ml + 6.0,
            y - 12.0,
            "reference seed-to-seed scatter",
            1,
            [110, 110, 110],
        );
    }
    let front = pareto_front(&all);
    for w2 in front.windows(2) {
        let (a, b) = (all[w2[0]], all[w2[1]]);
        c.line(tx(a.0), ty(a.1), tx(b.0), ty(a.1), 1.5, BLACK);
        c.line(tx(b.0), ty(a.1), tx(b.0), ty(b.1), 1.5, BLACK);
    }
    for (k, g) in groups.iter().enumerate() {
        for p in &g.pts {
            if !ok(p) {
                continue;
            }
            c.ring(tx(p.0), ty(p.1), 4.0, 2.0, g.colour);
            if label_points && !p.2.is_empty() {
                c.text(tx(p.0) + 6.0, ty(p.1) - 10.0, &p.2, 1, g.colour);
            }
        }
        let ly = mt + 10.0 + 14.0 * k as f64;
        c.ring(ml + pw - 190.0, ly + 4.0, 4.0, 2.0, g.colour);
        c.text(ml + pw - 180.0, ly, &g.label, 1, BLACK);
    }
    c.text(
        ml + pw - 190.0,
        mt + 12.0 + 14.0 * groups.len() as f64,
        "black: Pareto front",
        1,
        BLACK,
    );
    Ok(c.save(path)?)
}
