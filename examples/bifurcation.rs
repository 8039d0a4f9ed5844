//! When may a homogeneous sample of this material develop a shear band? A bifurcation
//! (loss of ellipticity) check of the RVE's incremental response along the drained biaxial path.
//!
//! A dense RVE is loaded as one Gauss point of a homogeneous biaxial sample would be: axial strain
//! steps `Δεyy = −δ`, the lateral strain found each step so that σxx stays at −300 kPa. Every few
//! steps, from the committed state, the incremental stiffness `D` (3×3, Voigt xx, yy, xy with
//! engineering shear, tension positive) is measured by central differences about the next
//! drained increment, `D[:, k] = (σ(Δε + h e_k) − σ(Δε − h e_k)) / 2h`, each response relaxed as
//! the plugin does for a FEM host. For every band normal `n = (cos θ, sin θ)` the acoustic tensor
//! `A(n) = Bᵀ D B` (`B` maps a jump `g` to the strain `sym(g ⊗ n)`) is formed; a band can form in
//! a homogeneous, continued-loading state once `min_θ det A(θ) ≤ 0` (Rice 1976). The same is done
//! for the Eq. 9 estimate, the tangent the paper's (and the host's default) Newton iteration uses.
//!
//! At the first state that admits a band, the RVE is also asked about the band mode itself: the
//! increment `Δε + η B g` (the drained increment plus a jump `η g` across a band of the critical
//! normal, `g` the null vector of the measured `A(n)`) for finite `η` of either sign, and the
//! traction change `Bᵀ(σ(Δε + η B g) − σ(Δε))` is compared with the linear prediction `η A g ≈ 0`
//! (reported per `η` as `|Δt| / (|η| · |A_eq9 g|)` and as the work `η g·Δt`, negative when the
//! band mode releases energy). A linear comparison solid would offer no resistance; an
//! incrementally non-linear RVE resists a finite band mode with a stiffer branch.
//!
//! Prints and writes `bifurcation.csv` (per checked state: axial strain, q/p, εv, min det A
//! normalized by its value at the first state, the critical band inclination from the horizontal,
//! the same for Eq. 9, and `D`) and `bifurcation.png` per seed, and `summary.json` with the first
//! axial strain at which the measured `min det A ≤ 0`.
//!
//! `cargo run --release --example bifurcation -- [--particles 2000] [--seeds 1,2,3]
//!  [--strain 0.04] [--step 2.5e-4] [--every 2] [--h 2.5e-4] [--out out/bifurcation]`
//!
//! Signs: stress and strain tension positive in `D`; q/p and εv (compression positive) as soil
//! mechanics reports them.

use biaxial::plot;

use grainmat::material::probe::{central_difference_tangent, drained_step};
use grainmat::material::{model_from_text, TangentKind};
use grainmat::rve::{acoustic_tensor, band_mode, critical_band};
use std::path::PathBuf;

/// Loss of ellipticity of RVEs along the drained biaxial path.
#[derive(clap::Parser)]
struct Options {
    /// Discs per RVE.
    #[arg(long, default_value_t = 2000)]
    particles: usize,
    /// Packing seeds, comma-separated.
    #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
    seeds: Vec<u64>,
    /// Axial strain to reach.
    #[arg(long, default_value_t = 0.04)]
    strain: f64,
    /// Axial strain per drained step.
    #[arg(long, default_value_t = 2.5e-4)]
    step: f64,
    /// Probe the stiffness every N steps.
    #[arg(long, default_value_t = 2)]
    every: usize,
    /// Strain perturbation of the central differences.
    #[arg(long, default_value_t = 2.5e-4)]
    h: f64,
    /// Output folder.
    #[arg(long, default_value = "out/bifurcation")]
    out: PathBuf,
}

type Mat3 = [[f64; 3]; 3];

/// Per seed: the seed, then (axial strain %, value) series of q/p, det A, det A of Eq. 9, inclination.
type Chart = (
    u64,
    Vec<(f64, f64)>,
    Vec<(f64, f64)>,
    Vec<(f64, f64)>,
    Vec<(f64, f64)>,
);

/// `(min_θ det A(θ), band inclination from the horizontal, deg)` over normals every 0.25°.
fn critical(d: &Mat3) -> (f64, f64) {
    let c = critical_band(d, 0.25);
    (c.min_det, c.inclination_deg)
}

struct Row {
    axial: f64,
    q_over_p: f64,
    eps_v: f64,
    det: f64,
    incl: f64,
    det_eq9: f64,
    incl_eq9: f64,
    d: Mat3,
}

/// The RVE's response to the critical band mode at the first loss of ellipticity.
struct BandProbe {
    axial: f64,
    normal_deg: f64,
    /// `(η / step, |Δt| / (|η| · |A_eq9 g|), η g·Δt (Pa))` per probe.
    points: Vec<(f64, f64, f64)>,
    /// `|A_measured g| / |A_eq9 g|`: the linear prediction of the same ratio.
    linear: f64,
    /// `g·A_measured g / |A_eq9 g|`: the sign of the linear prediction of the work (`< 0`:
    /// the linear comparison solid releases energy along the mode).
    linear_work_sign: f64,
}

fn band_probe(
    p: &mut dyn grainmat::material::MaterialPoint,
    de: &[f64; 3],
    d: &Mat3,
    d9: &Mat3,
    axial: f64,
    step: f64,
) -> BandProbe {
    let m = band_mode(d, 0.25);
    let ([nx, ny], g, b) = (m.normal, m.jump, m.strain);
    let traction = |s: &[f64; 3]| [s[0] * nx + s[2] * ny, s[2] * nx + s[1] * ny];
    let a9 = acoustic_tensor(d9, nx, ny);
    let ag9 = [
        a9[0][0] * g[0] + a9[0][1] * g[1],
        a9[1][0] * g[0] + a9[1][1] * g[1],
    ];
    let ref9 = ag9[0].hypot(ag9[1]);
    let ag = m.traction;
    let s0 = p.update(de).expect("update").stress;
    let mut points = Vec::new();
    for f in [-2.0, -1.0, -0.5, -0.25, -0.1, 0.1, 0.25, 0.5, 1.0, 2.0] {
        let eta = f * step;
        let trial = [de[0] + eta * b[0], de[1] + eta * b[1], de[2] + eta * b[2]];
        let s = p.update(&trial).expect("update").stress;
        let t = traction(&[s[0] - s0[0], s[1] - s0[1], s[2] - s0[2]]);
        points.push((
            f,
            t[0].hypot(t[1]) / (eta.abs() * ref9),
            eta * (g[0] * t[0] + g[1] * t[1]),
        ));
    }
    BandProbe {
        axial,
        normal_deg: m.band.normal_deg,
        points,
        linear: ag[0].hypot(ag[1]) / ref9,
        linear_work_sign: (g[0] * ag[0] + g[1] * ag[1]) / ref9,
    }
}

/// The checked states of one seed and its band-mode probe (if it lost ellipticity).
type SeedResult = (Vec<Row>, Option<BandProbe>);

fn run_seed(n: usize, seed: u64, strain: f64, step: f64, every: usize, h: f64) -> SeedResult {
    let scene = format!(
        "[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = {n}\n[law.rve.packing]\nseed = {seed}\nstate = \"dense\"\n"
    );
    let model = model_from_text(&scene).expect("scene");
    let mut p = model.init_point(0).expect("point");
    let s0 = p.stress();
    let p0 = -0.5 * (s0[0] + s0[1]);
    let mut de = [0.3 * step, -step, 0.0];
    let mut strain_tot = [0.0; 3];
    let mut rows: Vec<Row> = Vec::new();
    let mut probe: Option<BandProbe> = None;
    let mut k = 0usize;
    loop {
        if k % every == 0 {
            let s = p.stress();
            let (pp, q) = (-0.5 * (s[0] + s[1]), 0.5 * (s[1] - s[0]).abs());
            let d = central_difference_tangent(p.as_mut(), &de, h).expect("tangent");
            let d9 = p
                .update_with(&de, TangentKind::Elastic)
                .expect("update")
                .tangent;
            let (det, incl) = critical(&d);
            let (det_eq9, incl_eq9) = critical(&d9);
            if det <= 0.0 && probe.is_none() {
                probe = Some(band_probe(p.as_mut(), &de, &d, &d9, -strain_tot[1], step));
            }
            rows.push(Row {
                axial: -strain_tot[1],
                q_over_p: q / pp,
                eps_v: -(strain_tot[0] + strain_tot[1]),
                det,
                incl,
                det_eq9,
                incl_eq9,
                d,
            });
        }
        if -strain_tot[1] >= strain - 1e-12 {
            break;
        }
        // Drained step: the lateral strain corrected until σxx = −p0.
        drained_step(p.as_mut(), &mut de, -p0, 4).expect("drained step");
        p.commit();
        for i in 0..3 {
            strain_tot[i] += de[i];
        }
        k += 1;
    }
    (rows, probe)
}

fn main() {
    let Options {
        particles: n,
        seeds,
        strain,
        step,
        every,
        h,
        out,
    } = clap::Parser::parse();
    std::fs::create_dir_all(&out).unwrap();

    let results: Vec<(u64, SeedResult)> = {
        use rayon::prelude::*;
        seeds
            .par_iter()
            .map(|&s| (s, run_seed(n, s, strain, step, every, h)))
            .collect()
    };
    let mut summary = serde_json::Map::new();
    let mut csv = String::from(
        "seed,axial_strain,q_over_p,eps_v,min_det_norm,band_inclination_deg,min_det_eq9_norm,band_inclination_eq9_deg,d11,d12,d13,d21,d22,d23,d31,d32,d33\n",
    );
    let mut charts = Vec::new();
    for (seed, (rows, probe)) in &results {
        let det0 = rows[0].det;
        let det9 = rows[0].det_eq9;
        for r in rows {
            let d = &r.d;
            csv.push_str(&format!(
                "{seed},{:.5},{:.5},{:.5},{:.5},{:.2},{:.5},{:.2},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e}\n",
                r.axial, r.q_over_p, r.eps_v, r.det / det0, r.incl, r.det_eq9 / det9, r.incl_eq9,
                d[0][0], d[0][1], d[0][2], d[1][0], d[1][1], d[1][2], d[2][0], d[2][1], d[2][2]
            ));
        }
        let peak = rows
            .iter()
            .max_by(|a, b| a.q_over_p.total_cmp(&b.q_over_p))
            .unwrap();
        let first = rows.iter().find(|r| r.det <= 0.0);
        let eq9_lost = rows.iter().any(|r| r.det_eq9 <= 0.0);
        eprintln!(
            "seed {seed}: peak q/p {:.3} at {:.2} %; measured tangent: min det A <= 0 first at {}; Eq. 9: {}",
            peak.q_over_p,
            100.0 * peak.axial,
            first.map_or("never".to_string(), |r| format!(
                "{:.3} % (band {:.1}° from the horizontal)",
                100.0 * r.axial,
                r.incl
            )),
            if eq9_lost { "lost" } else { "elliptic throughout" }
        );
        let band = probe.as_ref().map(|b| {
            eprintln!(
                "seed {seed}: band mode at {:.3} % (normal {:.1}°): linear prediction |A g|/|A9 g| = {:.3} (g.A g/|A9 g| = {:+.3}); measured |dt|/(|eta| |A9 g|) for eta/step = {}",
                100.0 * b.axial,
                b.normal_deg,
                b.linear,
                b.linear_work_sign,
                b.points
                    .iter()
                    .map(|(f, r, w)| format!("{f}: {r:.3} (work {w:.2e} Pa)"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            serde_json::json!({
                "axial_strain": b.axial,
                "normal_deg": b.normal_deg,
                "linear_ratio": b.linear,
                "linear_work_sign": b.linear_work_sign,
                "eta_over_step": b.points.iter().map(|p| p.0).collect::<Vec<_>>(),
                "measured_ratio": b.points.iter().map(|p| p.1).collect::<Vec<_>>(),
                "work_pa": b.points.iter().map(|p| p.2).collect::<Vec<_>>(),
            })
        });
        summary.insert(
            format!("seed_{seed}"),
            serde_json::json!({
                "peak_q_over_p": peak.q_over_p,
                "axial_strain_at_peak": peak.axial,
                "first_loss_of_ellipticity_axial_strain": first.map(|r| r.axial),
                "band_inclination_deg_at_loss": first.map(|r| r.incl),
                "eq9_loses_ellipticity": eq9_lost,
                "band_mode_probe": band,
            }),
        );
        charts.push((
            *seed,
            rows.iter()
                .map(|r| (100.0 * r.axial, r.q_over_p))
                .collect::<Vec<_>>(),
            rows.iter()
                .map(|r| (100.0 * r.axial, r.det / det0))
                .collect::<Vec<_>>(),
            rows.iter()
                .map(|r| (100.0 * r.axial, r.det_eq9 / det9))
                .collect::<Vec<_>>(),
            rows.iter()
                .map(|r| (100.0 * r.axial, r.incl))
                .collect::<Vec<_>>(),
        ));
    }
    summary.insert("particles".into(), n.into());
    summary.insert("step".into(), step.into());
    summary.insert("h".into(), h.into());
    std::fs::write(out.join("bifurcation.csv"), csv).unwrap();
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary).unwrap(),
    )
    .unwrap();

    let colours = [
        plot::RED,
        plot::BLUE,
        [40, 150, 60],
        [150, 80, 170],
        plot::BLACK,
    ];
    let labels: Vec<String> = charts.iter().map(|c| format!("seed {}", c.0)).collect();
    let mut c = plot::Canvas::new(1500, 520);
    let pick = |f: &dyn Fn(&Chart) -> &Vec<(f64, f64)>| {
        charts
            .iter()
            .enumerate()
            .map(|(k, ch)| plot::Series {
                pts: f(ch),
                colour: colours[k % colours.len()],
                label: &labels[k],
            })
            .collect::<Vec<_>>()
    };
    let title = format!("q/p ({n} discs)");
    plot::chart(
        &mut c,
        0.0,
        0.0,
        500.0,
        520.0,
        &title,
        "axial strain (%)",
        "q/p",
        &pick(&|ch| &ch.1),
    );
    let mut det_series = pick(&|ch| &ch.2);
    let eq9_labels: Vec<String> = charts
        .iter()
        .map(|c| format!("Eq. 9, seed {}", c.0))
        .collect();
    det_series.extend(pick(&|ch| &ch.3).into_iter().enumerate().map(|(k, mut s)| {
        s.colour = plot::GREY;
        s.label = &eq9_labels[k];
        s
    }));
    plot::chart(
        &mut c,
        500.0,
        0.0,
        500.0,
        520.0,
        "min det A / initial",
        "axial strain (%)",
        "min det A (norm.)",
        &det_series,
    );
    plot::chart(
        &mut c,
        1000.0,
        0.0,
        500.0,
        520.0,
        "band inclination",
        "axial strain (%)",
        "deg from x",
        &pick(&|ch| &ch.4),
    );
    c.save(&out.join("bifurcation.png")).unwrap();
    println!("wrote {}", out.display());
}
