//! The `grainmat` command line: contracts of pack / rve / bench.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grainmat"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("grainmat-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn last_json(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().unwrap()).unwrap()
}

#[test]
fn pack_then_import_then_rve_biaxial() {
    let dir = tmp("pack");
    let out = bin()
        .args([
            "pack",
            "--particles",
            "120",
            "--seed",
            "5",
            "--state",
            "loose",
            "--json",
            "--quiet",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let s = last_json(&out);
    let e0 = s["e0"].as_f64().unwrap();
    assert!(e0 > 0.1 && e0 < 0.4);
    assert_eq!(s["particles"], 120);
    assert!((s["p"].as_f64().unwrap() - 300e3).abs() < 0.01 * 300e3);
    // The CSV has the documented header and one line per disc.
    let csv = std::fs::read_to_string(dir.join("packing.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines.next().unwrap().starts_with("# cell_x="));
    assert_eq!(lines.next().unwrap(), "x,y,r");
    assert_eq!(lines.count(), 120);

    // Import the CSV: the same discs in the same cell give the same stress state.
    let dir2 = tmp("import");
    let out = bin()
        .args(["pack", "--json", "--quiet", "--import"])
        .arg(dir.join("packing.csv"))
        .arg("--out")
        .arg(&dir2)
        .output()
        .unwrap();
    let s2 = last_json(&out);
    assert_eq!(s2["particles"], 120);
    assert!((s2["e0"].as_f64().unwrap() - e0).abs() < 1e-12);
    // Friction history is not in a CSV, so only the normal forces carry over: same p.
    assert!((s2["p"].as_f64().unwrap() - s["p"].as_f64().unwrap()).abs() < 0.02 * 300e3);

    // Biaxial test on the saved packing.
    let dir3 = tmp("rve");
    let out = bin()
        .args([
            "rve",
            "--test",
            "biaxial",
            "--strain",
            "0.01",
            "--json",
            "--quiet",
            "--packing",
        ])
        .arg(dir.join("packing.json"))
        .arg("--out")
        .arg(&dir3)
        .output()
        .unwrap();
    let r = last_json(&out);
    for key in [
        "e0",
        "peak_q_over_p",
        "axial_strain_at_peak",
        "final_q_over_p",
        "final_volumetric_strain",
        "dem_steps",
        "wall_s",
    ] {
        assert!(r.get(key).is_some(), "summary lacks {key}: {r}");
    }
    assert_eq!(r["dem_steps"], 1000);
    assert!((r["e0"].as_f64().unwrap() - e0).abs() < 1e-12);
    let csv = std::fs::read_to_string(dir3.join("rve.csv")).unwrap();
    assert!(csv.starts_with("step,eps_xx,eps_yy,gamma_xy,sigma_xx"));
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (last[2] + 0.01).abs() < 5e-5,
        "axial strain reached {}",
        last[2]
    );
    assert!(std::fs::read_to_string(dir3.join("summary.json")).is_ok());
}

#[test]
fn unknown_scene_key_is_an_error_that_names_it() {
    let dir = tmp("badscene");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        "[particles]\ncount = 50\n[contact]\nfriction = 0.3\n",
    )
    .unwrap();
    let out = bin()
        .args(["pack", "--quiet", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("friction"), "{err}");
    // A bad CSV line is reported with its line number.
    let csv = dir.join("bad.csv");
    std::fs::write(
        &csv,
        "# cell_x=0.1 cell_y=0.1\nx,y,r\n0.01,0.01,0.001\n0.02,zz,0.001\n",
    )
    .unwrap();
    let out = bin()
        .args(["pack", "--quiet", "--import"])
        .arg(&csv)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains(":4:"));
}

#[test]
fn bench_reports_throughput_as_json() {
    let dir = tmp("bench");
    let out = bin()
        .args([
            "bench",
            "--particles",
            "150",
            "--steps",
            "200",
            "--rve-updates",
            "1",
            "--json",
            "--quiet",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let b = last_json(&out);
    for key in [
        "steps_per_s",
        "particle_steps_per_s",
        "contacts",
        "dt",
        "rve_updates_per_s",
        "rve_bytes",
    ] {
        assert!(b[key].as_f64().unwrap() > 0.0, "{key}: {b}");
    }
    assert_eq!(b["particles"], 150);
    assert_eq!(b["steps"], 200);
    // Ten equal segments timed on their own: the overall rate is their harmonic mean, so the
    // best segment is at least the overall rate (within the timer overhead) and the median lies
    // between the worst and the best.
    assert_eq!(b["segments"], 10);
    let best = b["best_segment_steps_per_s"].as_f64().unwrap();
    let median = b["median_segment_steps_per_s"].as_f64().unwrap();
    let overall = b["steps_per_s"].as_f64().unwrap();
    assert!(best >= median && median > 0.0, "{b}");
    assert!(
        best >= 0.99 * overall,
        "best segment {best} vs overall {overall}"
    );
}
