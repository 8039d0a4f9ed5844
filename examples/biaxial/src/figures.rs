//! The pictures: load curve, contours over the (deformed) mesh (paper Fig. 3), and the contact
//! force networks of two RVEs (paper Fig. 4).

use crate::output::Row;
use crate::plot::{self, Canvas, PlotError, Series, BLACK, BLUE, GREY, RED};
use crate::solver::Fem;
use std::path::Path;

/// `q` and `εv` against the axial strain (two panels), strains in %.
pub fn load_curve(path: &Path, rows: &[Row], title: &str) -> Result<(), PlotError> {
    let q: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (100.0 * r.axial_strain, r.deviatoric_stress / 1e3))
        .collect();
    let qgp: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| {
            (
                100.0 * r.axial_strain,
                0.5 * (r.mean_gp_axial_stress - r.mean_gp_lateral_stress) / 1e3,
            )
        })
        .collect();
    let ev: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (100.0 * r.axial_strain, 100.0 * r.volumetric_strain))
        .collect();
    two_panels(
        path,
        (
            title,
            "q (kPa)",
            &[
                Series {
                    pts: &q,
                    colour: BLUE,
                    label: "platen (sa-sc)/2",
                },
                Series {
                    pts: &qgp,
                    colour: RED,
                    label: "mean over GPs",
                },
            ],
        ),
        (
            "",
            "volumetric strain (%, compression +)",
            &[Series {
                pts: &ev,
                colour: BLUE,
                label: "",
            }],
        ),
    )
}

/// `Fa` and εq inside and outside the final high-strain zone along the run
/// (analysis::band_history).
pub fn band_history(path: &Path, h: &[crate::analysis::BandHistoryRow]) -> Result<(), PlotError> {
    let pts = |f: &dyn Fn(&crate::analysis::BandHistoryRow) -> f64| -> Vec<(f64, f64)> {
        h.iter().map(|r| (100.0 * r.axial_strain, f(r))).collect()
    };
    let (fi, fo) = (pts(&|r| r.fa_inside), pts(&|r| r.fa_outside));
    let (ei, eo) = (
        pts(&|r| 100.0 * r.eps_q_inside),
        pts(&|r| 100.0 * r.eps_q_outside),
    );
    let pair = |a, b| {
        [
            Series {
                pts: a,
                colour: RED,
                label: "inside",
            },
            Series {
                pts: b,
                colour: BLUE,
                label: "outside",
            },
        ]
    };
    two_panels(
        path,
        (
            "Fa: final high-strain zone vs the rest",
            "Fa",
            &pair(&fi, &fo),
        ),
        ("", "eps_q (%)", &pair(&ei, &eo)),
    )
}

/// The correlation of each increment's εq field with the final one against the axial strain,
/// with the selection threshold ([`crate::analysis::PATTERN_THRESHOLD`]) as a grey line and the
/// axial strains of the peak and of the localization onset (when known) as vertical lines.
pub fn band_selection(
    path: &Path,
    rows: &[(f64, f64)],
    peak: Option<f64>,
    onset: Option<f64>,
) -> Result<(), PlotError> {
    let pts: Vec<(f64, f64)> = rows.iter().map(|&(a, r)| (100.0 * a, r)).collect();
    let (a0, a1) = (
        pts.first().map_or(0.0, |p| p.0),
        pts.last().map_or(1.0, |p| p.0),
    );
    let lo = pts.iter().map(|p| p.1).fold(0.0, f64::min);
    let t = crate::analysis::PATTERN_THRESHOLD;
    let line = [(a0, t), (a1, t)];
    let vertical =
        |a: Option<f64>| a.map_or(Vec::new(), |a| vec![(100.0 * a, lo), (100.0 * a, 1.0)]);
    let (peak, onset) = (vertical(peak), vertical(onset));
    let series = [
        Series {
            pts: &pts,
            colour: RED,
            label: "r",
        },
        Series {
            pts: &line,
            colour: GREY,
            label: "threshold",
        },
        Series {
            pts: &peak,
            colour: BLACK,
            label: "peak",
        },
        Series {
            pts: &onset,
            colour: BLUE,
            label: "onset",
        },
    ];
    let mut c = Canvas::new(900, 450);
    plot::chart(
        &mut c,
        0.0,
        0.0,
        900.0,
        450.0,
        "r of each eps_q field with the final one",
        "axial strain (%)",
        "r",
        &series,
    );
    c.save(path)
}

/// Two charts against the axial strain (%) on one 900×700 picture: `(title, y label, series)`
/// on top (400 px) and below (300 px).
fn two_panels(
    path: &Path,
    top: (&str, &str, &[Series]),
    bottom: (&str, &str, &[Series]),
) -> Result<(), PlotError> {
    let mut c = Canvas::new(900, 700);
    for (y0, h, (title, ylabel, series)) in [(0.0, 400.0, top), (400.0, 300.0, bottom)] {
        plot::chart(
            &mut c,
            0.0,
            y0,
            900.0,
            h,
            title,
            "axial strain (%)",
            ylabel,
            series,
        );
    }
    c.save(path)
}

/// Gauss-point values extrapolated to the nodes (2×2 rule inverted) and averaged.
pub fn nodal_values(fem: &Fem, gp: &[f64]) -> Vec<f64> {
    let m = &fem.mesh;
    let mut s = vec![0.0; m.n_nodes()];
    let mut w = vec![0.0; m.n_nodes()];
    let r3 = 3f64.sqrt();
    for (e, conn) in m.elems.iter().enumerate() {
        for (a, &n) in conn.iter().enumerate() {
            let xi = crate::q1::NODE_XI[a];
            let sh = crate::q1::shape(xi[0] * r3, xi[1] * r3);
            let v: f64 = (0..4).map(|g| sh[g] * gp[4 * e + g]).sum();
            s[n] += v;
            w[n] += 1.0;
        }
    }
    s.iter().zip(&w).map(|(a, b)| a / b).collect()
}

/// A marked Gauss point on a contour picture.
pub struct Mark {
    pub gp: usize,
    pub label: String,
}

/// Contour of a Gauss-point field over the deformed mesh (true scale).
pub fn contour(
    path: &Path,
    fem: &Fem,
    u: &[f64],
    gp: &[f64],
    title: &str,
    label: &str,
    marks: &[Mark],
) -> Result<(), PlotError> {
    let m = &fem.mesh;
    let (cw, ch) = (560usize, 820usize);
    let mut c = Canvas::new(cw, ch);
    let nv = nodal_values(fem, gp);
    // colour range over the Gauss-point and the extrapolated nodal values: nothing saturates
    let (lo, hi) = gp
        .iter()
        .chain(nv.iter())
        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 1e-12, lo + 1e-12)
    };
    let pos: Vec<[f64; 2]> = (0..m.n_nodes())
        .map(|n| [m.nodes[n][0] + u[2 * n], m.nodes[n][1] + u[2 * n + 1]])
        .collect();
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &pos {
        xmin = xmin.min(p[0]);
        xmax = xmax.max(p[0]);
        ymin = ymin.min(p[1]);
        ymax = ymax.max(p[1]);
    }
    let (ox, oy, aw, ah) = (40.0, 60.0, 380.0, 720.0);
    let s = (aw / (xmax - xmin)).min(ah / (ymax - ymin));
    let tx = |x: f64| ox + (x - xmin) * s;
    let ty = |y: f64| oy + ah - (y - ymin) * s;
    let sub = 12;
    for conn in &m.elems {
        let xy: Vec<[f64; 2]> = conn
            .iter()
            .map(|&n| [tx(pos[n][0]), ty(pos[n][1])])
            .collect();
        let vv: Vec<f64> = conn.iter().map(|&n| nv[n]).collect();
        let at = |xi: f64, eta: f64| {
            let sh = crate::q1::shape(xi, eta);
            let mut p = [0.0; 2];
            let mut v = 0.0;
            for a in 0..4 {
                p[0] += sh[a] * xy[a][0];
                p[1] += sh[a] * xy[a][1];
                v += sh[a] * vv[a];
            }
            (p, v)
        };
        for i in 0..sub {
            for j in 0..sub {
                let x0 = -1.0 + 2.0 * i as f64 / sub as f64;
                let x1 = -1.0 + 2.0 * (i + 1) as f64 / sub as f64;
                let y0 = -1.0 + 2.0 * j as f64 / sub as f64;
                let y1 = -1.0 + 2.0 * (j + 1) as f64 / sub as f64;
                let (p00, v00) = at(x0, y0);
                let (p10, v10) = at(x1, y0);
                let (p11, v11) = at(x1, y1);
                let (p01, v01) = at(x0, y1);
                c.tri_scalar([p00, p10, p11], [v00, v10, v11], lo, hi);
                c.tri_scalar([p00, p11, p01], [v00, v11, v01], lo, hi);
            }
        }
    }
    for conn in &m.elems {
        for k in 0..4 {
            let (a, b) = (conn[k], conn[(k + 1) % 4]);
            c.line(
                tx(pos[a][0]),
                ty(pos[a][1]),
                tx(pos[b][0]),
                ty(pos[b][1]),
                1.0,
                [90, 90, 90],
            );
        }
    }
    for mk in marks {
        let e = mk.gp / 4;
        let g = mk.gp % 4;
        let gpx = crate::q1::gauss_points()[g];
        let sh = crate::q1::shape(gpx[0], gpx[1]);
        let (mut x, mut y) = (0.0, 0.0);
        for a in 0..4 {
            x += sh[a] * pos[m.elems[e][a]][0];
            y += sh[a] * pos[m.elems[e][a]][1];
        }
        c.ring(tx(x), ty(y), 6.0, 2.5, BLACK);
        c.text(tx(x) + 8.0, ty(y) - 18.0, &mk.label, 2, BLACK);
    }
    c.text(10.0, 10.0, title, 2, BLACK);
    plot::colour_bar(&mut c, 440.0, 100.0, 500.0, lo, hi, label);
    c.save(path)
}

/// One RVE picture: title, discs `[x, y, r]`, contacts `[x1, y1, x2, y2, fn]`.
pub type Panel = (String, Vec<[f64; 3]>, Vec<[f64; 5]>);

/// Contact force networks of several RVEs side by side with one common force scale:
/// line width ∝ normal force (max 9 px at the largest force of all panels).
pub fn force_networks(path: &Path, panels: &[Panel]) -> Result<(), PlotError> {
    let pw = 520usize;
    let mut c = Canvas::new(pw * panels.len().max(1), pw + 60);
    let fmax = panels
        .iter()
        .flat_map(|p| p.2.iter().map(|k| k[4]))
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    for (k, (title, parts, cons)) in panels.iter().enumerate() {
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in parts {
            xmin = xmin.min(p[0] - p[2]);
            xmax = xmax.max(p[0] + p[2]);
            ymin = ymin.min(p[1] - p[2]);
            ymax = ymax.max(p[1] + p[2]);
        }
        if parts.is_empty() {
            continue;
        }
        let ox = (k * pw) as f64 + 10.0;
        let oy = 50.0;
        let a = pw as f64 - 20.0;
        let s = (a / (xmax - xmin)).min(a / (ymax - ymin));
        let tx = |x: f64| ox + (x - xmin) * s;
        let ty = |y: f64| oy + a - (y - ymin) * s;
        for p in parts {
            c.ring(tx(p[0]), ty(p[1]), p[2] * s, 1.0, GREY);
        }
        for q in cons {
            let w = 9.0 * q[4].max(0.0) / fmax;
            if w > 0.05 {
                c.line(tx(q[0]), ty(q[1]), tx(q[2]), ty(q[3]), w.max(0.6), BLACK);
            }
        }
        c.text(ox, 10.0, title, 2, BLACK);
        let pmax = cons.iter().map(|q| q[4]).fold(0.0f64, f64::max);
        c.text(
            ox,
            30.0,
            &format!(
                "{} discs, {} contacts, max fn {:.3e} N",
                parts.len(),
                cons.len(),
                pmax
            ),
            1,
            BLACK,
        );
    }
    c.save(path)
}
