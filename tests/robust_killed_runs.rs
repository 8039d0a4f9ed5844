//! Killed runs: the biaxial host (`quick` preset, the real `biaxial` binary loading the real
//! cdylib) is SIGKILLed at random moments several times — during DEM work and once in the
//! middle of a checkpoint write — and resumed each time with `--resume`; the run it ends with
//! is bitwise identical to an uninterrupted one (curve, ParaView files, summary; timings
//! aside). A damaged checkpoint is refused with a message, never loaded.
//!
//! The kill moments come from a fixed seed (`GM_KILL_SEED` overrides it; the seed is printed).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[path = "support/biaxial_bin.rs"]
mod biaxial_bin;
#[path = "support/cdylib.rs"]
mod cdylib;

fn out_dir(name: &str) -> PathBuf {
    let d = cdylib::lib_dir().join("robust-killed").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn start(bin: &Path, out: &Path, resume: bool, pause_ms: Option<u64>) -> Child {
    let mut cmd = Command::new(bin);
    cmd.args(["--preset", "quick", "--quiet", "--out"])
        .arg(out)
        .arg("--lib")
        .arg(cdylib::lib_dir().join("libgrainmat.so"))
        .env("GM_NUM_THREADS", "2")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if resume {
        cmd.arg("--resume");
    }
    if let Some(ms) = pause_ms {
        cmd.env("GM_BIAXIAL_CHECKPOINT_PAUSE_MS", ms.to_string());
    }
    cmd.spawn().expect("cannot start the biaxial host")
}

fn wait_ok(mut c: Child, what: &str) {
    let st = c.wait().unwrap();
    let mut err = String::new();
    if let Some(mut e) = c.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut err);
    }
    assert!(st.success(), "{what} failed ({st}): {err}");
}

/// SIGKILL (no chance to clean up, like a power cut for this process).
fn kill9(c: &mut Child) -> bool {
    if c.try_wait().unwrap().is_some() {
        return false;
    }
    c.kill().unwrap(); // SIGKILL on Unix
    let st = c.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(st.signal(), Some(9), "not killed by SIGKILL: {st}");
    true
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Everything of a finished run that must not depend on interruptions: the curve without its
/// timing columns, every ParaView file, and the summary without timings and the resume flag.
fn fingerprint(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = Vec::new();
    let curve = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    let mut lines = curve.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let drop: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| **h == "wall_s" || **h == "material_s")
        .map(|(k, _)| k)
        .collect();
    assert_eq!(drop.len(), 2, "curve.csv header changed: {header:?}");
    let kept: String = curve
        .lines()
        .map(|l| {
            let c: Vec<&str> = l
                .split(',')
                .enumerate()
                .filter(|(k, _)| !drop.contains(k))
                .map(|(_, c)| c)
                .collect();
            c.join(",") + "\n"
        })
        .collect();
    v.push(("curve.csv".to_string(), kept.into_bytes()));
    let mut names: Vec<String> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".vtu") || n.ends_with(".pvd"))
        .collect();
    names.sort();
    assert!(names.len() >= 3, "too few ParaView files: {names:?}");
    for n in names {
        v.push((n.clone(), std::fs::read(out.join(&n)).unwrap()));
    }
    let mut s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let obj = s.as_object_mut().unwrap();
    obj.retain(|k, _| {
        !(k.ends_with("_s")
            || k.contains("wall")
            || k == "material_fraction"
            || k == "resumed"
            || k == "library")
    });
    v.push(("summary.json".to_string(), s.to_string().into_bytes()));
    v
}

#[test]
fn sigkilled_and_resumed_runs_end_bitwise_identical() {
    let bin = biaxial_bin::biaxial_bin();
    let seed: u64 = std::env::var("GM_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(18);
    eprintln!("kill seed {seed} (GM_KILL_SEED)");

    let reference = out_dir("reference");
    let t0 = Instant::now();
    wait_ok(start(&bin, &reference, false, None), "uninterrupted run");
    let full_s = t0.elapsed().as_secs_f64();

    let out = out_dir("killed");
    let ckpt = out.join("checkpoint.bin");
    let partial = out.join("checkpoint.bin.partial");
    let mut rng = Rng(seed);
    let mut kills = 0;
    let mut mid_write = false;
    let mut runs = 0;
    // Five kills at random moments (10-35 % of an uninterrupted run after each start),
    // the third in the middle of a checkpoint write; then the run is let finish.
    for k in 0..5 {
        let resume = ckpt.exists();
        let during_write = k == 2 && resume;
        let mut c = start(&bin, &out, resume, during_write.then_some(2000));
        runs += 1;
        if during_write {
            // Wait for the half-written temporary file, then kill inside the write.
            let t = Instant::now();
            while !partial.exists() && t.elapsed() < Duration::from_secs(120) {
                if c.try_wait().unwrap().is_some() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            std::thread::sleep(Duration::from_millis(200));
            if kill9(&mut c) {
                kills += 1;
                mid_write = partial.exists();
                // The previous checkpoint is intact: the next start resumes from it.
                assert!(ckpt.exists(), "checkpoint.bin gone after a kill mid-write");
            }
        } else {
            let delay = (0.1 + 0.25 * rng.next()) * full_s;
            std::thread::sleep(Duration::from_secs_f64(delay));
            if kill9(&mut c) {
                kills += 1;
            } else {
                wait_ok(c, "a run that finished before its kill");
            }
        }
    }
    let resume = ckpt.exists();
    wait_ok(start(&bin, &out, resume, None), "the last resumed run");
    runs += 1;
    eprintln!(
        "{kills} SIGKILLs over {runs} starts (one inside a checkpoint write: {mid_write}); \
         uninterrupted run {full_s:.1} s"
    );
    assert!(kills >= 4, "only {kills} kills landed");
    assert!(
        mid_write,
        "the kill meant for a checkpoint write did not land inside one"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["resumed"], true, "the last run did not resume");
    let (a, b) = (fingerprint(&reference), fingerprint(&out));
    assert_eq!(
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{name} differs between the uninterrupted and the killed run"
        );
    }

    // A damaged checkpoint is refused with a message, never loaded.
    let good = std::fs::read(&ckpt).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "flipped byte",
            {
                let mut b = good.clone();
                let k = b.len() / 2;
                b[k] ^= 0x04;
                b
            },
            "damaged",
        ),
        ("truncated", good[..good.len() * 2 / 3].to_vec(), "damaged"),
        ("empty", Vec::new(), "not a biaxial host checkpoint"),
        (
            "foreign file",
            b"P6\n3 2\n255\n......".to_vec(),
            "not a biaxial host checkpoint",
        ),
    ];
    for (what, bytes, expect) in cases {
        let d = out_dir(&format!("damaged-{}", what.replace(' ', "-")));
        std::fs::write(d.join("checkpoint.bin"), &bytes).unwrap();
        let o = start(&bin, &d, true, None).wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "{what}: a damaged checkpoint was accepted"
        );
        assert!(
            err.contains(expect),
            "{what}: message {err:?} lacks {expect:?}"
        );
        assert!(!d.join("curve.csv").exists(), "{what}: the host ran on");
    }
}
