//! Boundary-value-level runs: the Rust Q1 host (`target/release/biaxial`) on variants
//! of a preset, each run in its own process; metrics from its `summary.json` and `curve.csv`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One variant of a preset: the preset (`None`: the level's base preset), then dotted keys of
/// the scene and their TOML values.
#[derive(Clone, Debug)]
pub struct Variant {
    pub preset: Option<&'static str>,
    pub overrides: Vec<(String, toml::Value)>,
}

/// Name of the run folder of a scene text and seed: an FNV-1a hash of the scene's physics
/// (the parsed scene without its `[output]` table, which changes no result), so that a run made
/// by hand from the same scene with other outputs can be put in its place for `--reuse`.
pub fn run_name(text: &str, seed: u64) -> String {
    let canonical = toml::from_str::<toml::Table>(text)
        .map(|mut t| {
            t.remove("output");
            toml::to_string(&t).unwrap_or_default()
        })
        .unwrap_or_else(|_| text.to_string());
    let mut h: u64 = 0xcbf29ce484222325;
    for b in canonical.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    format!("host_{h:016x}_s{seed}")
}

/// Set a dotted key (`solver.tolerance`) in a TOML table, creating tables on the way.
pub fn set_dotted(t: &mut toml::Table, key: &str, v: toml::Value) {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = t;
    for p in &parts[..parts.len() - 1] {
        cur = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .expect("a table on the dotted path");
    }
    cur.insert(parts[parts.len() - 1].to_string(), v);
}

/// The scene text of a variant of `base` (preset text) with packing `seed`; outputs that the
/// study does not read (VTU series, pictures, checkpoints) are switched off.
pub fn variant_scene(base: &str, v: &Variant, seed: u64) -> Result<String, String> {
    let mut t: toml::Table = toml::from_str(base).map_err(|e| e.to_string())?;
    for (k, val) in [
        ("output.vtu", toml::Value::Boolean(false)),
        ("output.pictures", toml::Value::Boolean(false)),
        ("output.checkpoint", toml::Value::Boolean(false)),
        (
            "material.law.rve.packing.seed",
            toml::Value::Integer(seed as i64),
        ),
    ] {
        set_dotted(&mut t, k, val);
    }
    for (k, val) in &v.overrides {
        set_dotted(&mut t, k, val.clone());
    }
    toml::to_string(&t).map_err(|e| e.to_string())
}

/// Text of a built-in preset, from the host itself.
pub fn preset_text(host: &Path, name: &str) -> Result<String, String> {
    let out = std::process::Command::new(host)
        .args(["--print-preset", name])
        .output()
        .map_err(|e| format!("{}: {e}", host.display()))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Result of one host run.
#[derive(Clone, Debug, Default)]
pub struct HostRun {
    pub metrics: BTreeMap<String, f64>,
    pub wall_s: f64,
    pub dem_steps: f64,
    pub rve_updates: f64,
    pub newton_iterations: f64,
    pub increments: f64,
    pub status: String,
    /// The load curve: (axial strain, q in kPa) of every row of `curve.csv`.
    pub curve: Vec<(f64, f64)>,
}

/// Run the host on a scene file into `out` and read its summary and curve. `threads` > 0 sets
/// the host's thread count (`GM_NUM_THREADS`; for parallel host runs).
pub fn run_host(host: &Path, scene: &Path, out: &Path, threads: usize) -> Result<HostRun, String> {
    let mut cmd = std::process::Command::new(host);
    cmd.arg(scene)
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--json"]);
    if threads > 0 {
        cmd.env("GM_NUM_THREADS", threads.to_string());
    }
    let o = cmd
        .output()
        .map_err(|e| format!("{}: {e}", host.display()))?;
    if !o.status.success() {
        return Err(format!(
            "host failed on {}: {}",
            scene.display(),
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    read_host_run(out)
}

/// A completed host run's metrics, read from its folder (`summary.json`, `curve.csv`).
pub fn read_host_run(out: &Path) -> Result<HostRun, String> {
    let text = std::fs::read_to_string(out.join("summary.json")).map_err(|e| e.to_string())?;
    let s: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let curve = read_curve(&out.join("curve.csv"))?;
    let mut run = host_metrics(&s, &curve);
    run.curve = curve.iter().map(|r| (r.0, r.1 / 1e3)).collect();
    if run.status != "completed" {
        return Err(format!("host run {}: status {}", out.display(), run.status));
    }
    Ok(run)
}

/// `(axial_strain, q_Pa, eps_v)` rows of a `curve.csv`.
pub fn read_curve(path: &Path) -> Result<Vec<(f64, f64, f64)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).ok_or(format!("no {n}"));
    let (ia, iq, iv) = (
        col("axial_strain")?,
        col("deviatoric_stress_Pa")?,
        col("volumetric_strain")?,
    );
    let mut rows = Vec::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let g = |i: usize| {
            f.get(i)
                .and_then(|x| x.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        rows.push((g(ia), g(iq), g(iv)));
    }
    Ok(rows)
}

/// Linear interpolation of column `c` of the curve at axial strain `e` (NaN outside).
pub fn interp(curve: &[(f64, f64, f64)], e: f64, c: impl Fn(&(f64, f64, f64)) -> f64) -> f64 {
    for w in curve.windows(2) {
        if (w[0].0 - e) * (w[1].0 - e) <= 0.0 && w[1].0 != w[0].0 {
            let t = (e - w[0].0) / (w[1].0 - w[0].0);
            return c(&w[0]) + t * (c(&w[1]) - c(&w[0]));
        }
    }
    f64::NAN
}

/// Metrics and cost of a host run: peak q, q at half and at the end of the loading (5 % for
/// the `fast`-like presets), the mean of q over the last tenth of the loading (4.5–5 %: the
/// post-peak curves zig-zag from one increment to the next), εv at the same strains,
/// localization onset and band angle.
pub fn host_metrics(s: &serde_json::Value, curve: &[(f64, f64, f64)]) -> HostRun {
    let f = |k: &str| s.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    let end = f("axial_strain_final");
    let mut m = BTreeMap::new();
    m.insert("peak_q_kPa".into(), f("peak_deviatoric_stress") / 1e3);
    m.insert("q_half_kPa".into(), interp(curve, 0.5 * end, |r| r.1) / 1e3);
    m.insert(
        "q_end_kPa".into(),
        curve.last().map(|r| r.1).unwrap_or(f64::NAN) / 1e3,
    );
    let tail: Vec<f64> = curve
        .iter()
        .filter(|r| r.0 >= (0.9 - 1e-9) * end && r.1.is_finite())
        .map(|r| r.1)
        .collect();
    m.insert(
        "q_end_mean_kPa".into(),
        if tail.is_empty() {
            f64::NAN
        } else {
            tail.iter().sum::<f64>() / tail.len() as f64 / 1e3
        },
    );
    m.insert("ev_half".into(), interp(curve, 0.5 * end, |r| r.2));
    m.insert(
        "ev_end".into(),
        curve.last().map(|r| r.2).unwrap_or(f64::NAN),
    );
    m.insert("onset_axial".into(), f("localization_onset_axial_strain"));
    m.insert("band_angle_deg".into(), f("band_angle_deg"));
    HostRun {
        metrics: m,
        wall_s: f("wall_s"),
        dem_steps: f("dem_steps"),
        rve_updates: f("rve_updates"),
        newton_iterations: f("newton_iterations"),
        increments: f("increments"),
        status: s
            .get("status")
            .and_then(|v| v.as_str())
            .unwrap_or("")
            .to_string(),
        curve: Vec::new(),
    }
}

/// Where the host binary is: `--host`, else in the profile directory above this example's.
pub fn default_host() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| {
            p.parent()
                .and_then(|d| d.parent())
                .map(|d| d.join("biaxial"))
        })
        .unwrap_or_else(|| PathBuf::from("target/release/biaxial"))
}
