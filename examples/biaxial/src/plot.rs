//! PNG pictures with a small software rasterizer (anti-aliased thick lines, rings, Gouraud
//! triangles through a colour map) and the public-domain 8×8 bitmap font of `font8x8`; written with
//! the `png` crate. No system fonts or graphics libraries are needed.

use std::path::Path;

pub type Rgb = [u8; 3];
pub const BLACK: Rgb = [0, 0, 0];
pub const GREY: Rgb = [170, 170, 170];
pub const BLUE: Rgb = [31, 90, 180];
pub const RED: Rgb = [200, 40, 30];

/// Why a picture could not be written. (Display and Error by hand, not `thiserror`: this file is
/// also compiled into the `study` example of the root crate through `#[path]`.)
#[derive(Debug)]
pub enum PlotError {
    /// The file could not be created.
    Create {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// The PNG encoder failed (header or data).
    Encode(png::EncodingError),
}

impl std::fmt::Display for PlotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlotError::Create { path, source } => write!(f, "{}: {source}", path.display()),
            PlotError::Encode(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for PlotError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PlotError::Create { source, .. } => Some(source),
            PlotError::Encode(e) => Some(e),
        }
    }
}

impl From<PlotError> for String {
    fn from(e: PlotError) -> String {
        e.to_string()
    }
}

/// An RGB image.
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    px: Vec<f32>,
}

impl Canvas {
    pub fn new(w: usize, h: usize) -> Canvas {
        Canvas {
            w,
            h,
            px: vec![1.0; 3 * w * h],
        }
    }
    /// Blend colour `c` into pixel (x, y) with coverage `a` in [0, 1].
    pub fn blend(&mut self, x: i64, y: i64, c: Rgb, a: f32) {
        if x < 0 || y < 0 || x >= self.w as i64 || y >= self.h as i64 || a <= 0.0 {
            return;
        }
        let a = a.min(1.0);
        let k = 3 * (y as usize * self.w + x as usize);
        for i in 0..3 {
            self.px[k + i] = self.px[k + i] * (1.0 - a) + a * c[i] as f32 / 255.0;
        }
    }
    pub fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Rgb) {
        for y in y0.round() as i64..y1.round() as i64 {
            for x in x0.round() as i64..x1.round() as i64 {
                self.blend(x, y, c, 1.0);
            }
        }
    }
    /// Anti-aliased segment of width `w` pixels.
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, w: f64, c: Rgb) {
        let hw = 0.5 * w.max(0.5);
        let (minx, maxx) = (x0.min(x1) - hw - 1.0, x0.max(x1) + hw + 1.0);
        let (miny, maxy) = (y0.min(y1) - hw - 1.0, y0.max(y1) + hw + 1.0);
        let (dx, dy) = (x1 - x0, y1 - y0);
        let l2 = dx * dx + dy * dy;
        for y in miny.floor() as i64..=maxy.ceil() as i64 {
            for x in minx.floor() as i64..=maxx.ceil() as i64 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let t = if l2 > 0.0 {
                    (((px - x0) * dx + (py - y0) * dy) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (x0 + t * dx - px, y0 + t * dy - py);
                let d = (qx * qx + qy * qy).sqrt();
                self.blend(x, y, c, (hw - d + 0.5).clamp(0.0, 1.0) as f32);
            }
        }
    }
    /// Circle outline of radius `r`.
    pub fn ring(&mut self, cx: f64, cy: f64, r: f64, w: f64, c: Rgb) {
        let e = r + w + 1.0;
        for y in (cy - e).floor() as i64..=(cy + e).ceil() as i64 {
            for x in (cx - e).floor() as i64..=(cx + e).ceil() as i64 {
                let d = ((x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2)).sqrt();
                let a = (0.5 * w - (d - r).abs() + 0.5).clamp(0.0, 1.0);
                self.blend(x, y, c, a as f32);
            }
        }
    }
    /// Triangle with a scalar per vertex, coloured through `cmap` after normalizing to [lo, hi].
    pub fn tri_scalar(&mut self, p: [[f64; 2]; 3], v: [f64; 3], lo: f64, hi: f64) {
        let minx = p.iter().map(|q| q[0]).fold(f64::MAX, f64::min).floor() as i64;
        let maxx = p.iter().map(|q| q[0]).fold(f64::MIN, f64::max).ceil() as i64;
        let miny = p.iter().map(|q| q[1]).fold(f64::MAX, f64::min).floor() as i64;
        let maxy = p.iter().map(|q| q[1]).fold(f64::MIN, f64::max).ceil() as i64;
        let den =
            (p[1][1] - p[2][1]) * (p[0][0] - p[2][0]) + (p[2][0] - p[1][0]) * (p[0][1] - p[2][1]);
        if den.abs() < 1e-12 {
            return;
        }
        for y in miny..=maxy {
            for x in minx..=maxx {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let l0 = ((p[1][1] - p[2][1]) * (px - p[2][0])
                    + (p[2][0] - p[1][0]) * (py - p[2][1]))
                    / den;
                let l1 = ((p[2][1] - p[0][1]) * (px - p[2][0])
                    + (p[0][0] - p[2][0]) * (py - p[2][1]))
                    / den;
                let l2 = 1.0 - l0 - l1;
                let eps = -1e-9;
                if l0 >= eps && l1 >= eps && l2 >= eps {
                    let s = l0 * v[0] + l1 * v[1] + l2 * v[2];
                    let t = if hi > lo { (s - lo) / (hi - lo) } else { 0.5 };
                    self.blend(x, y, cmap(t), 1.0);
                }
            }
        }
    }
    /// Text with the 8×8 font scaled by `scale` (top-left at x, y).
    pub fn text(&mut self, x: f64, y: f64, s: &str, scale: usize, c: Rgb) {
        let mut cx = x.round() as i64;
        let cy = y.round() as i64;
        for ch in s.chars() {
            let code = ch as usize;
            let glyph = if code < 128 {
                font8x8::legacy::BASIC_LEGACY[code]
            } else {
                font8x8::legacy::BASIC_LEGACY[b'?' as usize]
            };
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.blend(
                                    cx + (col * scale + sx) as i64,
                                    cy + (row * scale + sy) as i64,
                                    c,
                                    1.0,
                                );
                            }
                        }
                    }
                }
            }
            cx += (8 * scale) as i64;
        }
    }
    pub fn text_width(s: &str, scale: usize) -> f64 {
        (s.chars().count() * 8 * scale) as f64
    }
    pub fn save(&self, path: &Path) -> Result<(), PlotError> {
        let f = std::fs::File::create(path).map_err(|source| PlotError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let mut enc = png::Encoder::new(std::io::BufWriter::new(f), self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(PlotError::Encode)?;
        let data: Vec<u8> = self
            .px
            .iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        wr.write_image_data(&data).map_err(PlotError::Encode)?;
        Ok(())
    }
}

/// Blue → cyan → green → yellow → red.
pub fn cmap(t: f64) -> Rgb {
    let stops: [(f64, [f64; 3]); 5] = [
        (0.0, [0.17, 0.2, 0.7]),
        (0.25, [0.1, 0.6, 0.9]),
        (0.5, [0.3, 0.8, 0.3]),
        (0.75, [0.98, 0.85, 0.15]),
        (1.0, [0.85, 0.12, 0.1]),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    for w in stops.windows(2) {
        let (a, b) = (w[0], w[1]);
        if t <= b.0 {
            let s = (t - a.0) / (b.0 - a.0);
            let c: Vec<u8> = (0..3)
                .map(|i| ((a.1[i] + s * (b.1[i] - a.1[i])) * 255.0).round() as u8)
                .collect();
            return [c[0], c[1], c[2]];
        }
    }
    [217, 31, 26]
}

/// Short number label.
pub fn fmt_num(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if (1e-2..1e4).contains(&a) {
        let s = format!("{v:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
        s
    } else {
        format!("{v:.2e}")
    }
}

fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !(hi > lo) {
        return vec![lo];
    }
    let raw = (hi - lo) / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 * step {
        out.push(if t.abs() < 1e-12 * step { 0.0 } else { t });
        t += step;
    }
    out
}

/// One series of an x–y chart.
pub struct Series<'a> {
    pub pts: &'a [(f64, f64)],
    pub colour: Rgb,
    pub label: &'a str,
}

/// An x–y chart into the rectangle (x0, y0, w, h) of `c`.
#[allow(clippy::too_many_arguments)]
pub fn chart(
    c: &mut Canvas,
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    title: &str,
    xl: &str,
    yl: &str,
    series: &[Series],
) {
    let (ml, mr, mt, mb) = (90.0, 20.0, 30.0, 50.0);
    let (px0, py0, pw, ph) = (x0 + ml, y0 + mt, w - ml - mr, h - mt - mb);
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.pts.iter().cloned())
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &all {
        xmin = xmin.min(p.0);
        xmax = xmax.max(p.0);
        ymin = ymin.min(p.1);
        ymax = ymax.max(p.1);
    }
    if all.is_empty() {
        (xmin, xmax, ymin, ymax) = (0.0, 1.0, 0.0, 1.0);
    }
    xmin = xmin.min(0.0);
    if ymin > 0.0 {
        ymin = 0.0;
    }
    if ymax <= ymin {
        ymax = ymin + 1.0;
    }
    if xmax <= xmin {
        xmax = xmin + 1.0;
    }
    let pad = 0.05 * (ymax - ymin);
    let (ymin, ymax) = (ymin - if ymin < 0.0 { pad } else { 0.0 }, ymax + pad);
    let tx = |x: f64| px0 + (x - xmin) / (xmax - xmin) * pw;
    let ty = |y: f64| py0 + ph - (y - ymin) / (ymax - ymin) * ph;
    c.text(
        x0 + 0.5 * (w - Canvas::text_width(title, 2)),
        y0 + 6.0,
        title,
        2,
        BLACK,
    );
    for t in nice_ticks(xmin, xmax, 6) {
        let x = tx(t);
        c.line(x, py0, x, py0 + ph, 1.0, [225, 225, 225]);
        let s = fmt_num(t);
        c.text(
            x - 0.5 * Canvas::text_width(&s, 1),
            py0 + ph + 6.0,
            &s,
            1,
            BLACK,
        );
    }
    for t in nice_ticks(ymin, ymax, 6) {
        let y = ty(t);
        c.line(px0, y, px0 + pw, y, 1.0, [225, 225, 225]);
        let s = fmt_num(t);
        c.text(px0 - 6.0 - Canvas::text_width(&s, 1), y - 4.0, &s, 1, BLACK);
    }
    c.line(px0, py0 + ph, px0 + pw, py0 + ph, 1.5, BLACK);
    c.line(px0, py0, px0, py0 + ph, 1.5, BLACK);
    c.text(
        px0 + 0.5 * (pw - Canvas::text_width(xl, 1)),
        py0 + ph + 24.0,
        xl,
        1,
        BLACK,
    );
    c.text(x0 + 4.0, py0 - 14.0, yl, 1, BLACK);
    for (k, s) in series.iter().enumerate() {
        for w in s.pts.windows(2) {
            c.line(
                tx(w[0].0),
                ty(w[0].1),
                tx(w[1].0),
                ty(w[1].1),
                2.0,
                s.colour,
            );
        }
        if s.pts.len() == 1 {
            c.ring(tx(s.pts[0].0), ty(s.pts[0].1), 2.0, 2.0, s.colour);
        }
        if !s.label.is_empty() {
            let ly = py0 + 8.0 + 14.0 * k as f64;
            c.line(
                px0 + pw - 150.0,
                ly + 4.0,
                px0 + pw - 130.0,
                ly + 4.0,
                2.0,
                s.colour,
            );
            c.text(px0 + pw - 124.0, ly, s.label, 1, BLACK);
        }
    }
}

/// Vertical colour bar with min/max labels at (x, y).
pub fn colour_bar(c: &mut Canvas, x: f64, y: f64, h: f64, lo: f64, hi: f64, label: &str) {
    for k in 0..(h as usize) {
        let t = 1.0 - k as f64 / h;
        c.rect(x, y + k as f64, x + 18.0, y + k as f64 + 1.0, cmap(t));
    }
    c.text(x + 24.0, y - 4.0, &format!("{hi:.4e}"), 1, BLACK);
    c.text(x + 24.0, y + h - 4.0, &format!("{lo:.4e}"), 1, BLACK);
    c.text(
        x + 24.0,
        y + 0.5 * h - 4.0,
        &format!("{:.4e}", 0.5 * (lo + hi)),
        1,
        BLACK,
    );
    c.text(x - 4.0, y - 22.0, label, 1, BLACK);
}
