//! Runs the Python binding's own tests (`bindings/python/tests`, unittest) against the cdylib of
//! this build, so that `cargo test --release` covers them.
//!
//! Interpreter: `$GM_PYTHON` if set, else the first of `python3`, `/usr/bin/python3` that can
//! import numpy. No interpreter with numpy is a test FAILURE (install `python3-numpy` or
//! `pip install numpy`), not a skip.

use std::path::PathBuf;
use std::process::Command;

#[path = "support/cdylib.rs"]
mod cdylib;
use cdylib::{lib_dir, root};

fn cdylib() -> PathBuf {
    lib_dir().join("libgrainmat.so")
}

fn python_with_numpy() -> String {
    let candidates: Vec<String> = match std::env::var("GM_PYTHON") {
        Ok(p) => vec![p],
        Err(_) => vec!["python3".into(), "/usr/bin/python3".into()],
    };
    for py in &candidates {
        let ok = Command::new(py)
            .args(["-c", "import numpy"])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return py.clone();
        }
    }
    panic!(
        "no Python interpreter with numpy among {candidates:?}: install python3-numpy (apt) or \
         `pip install numpy` (scripts/setup.sh should), or set GM_PYTHON"
    );
}

#[test]
fn python_binding_unittests() {
    let so = cdylib();
    let py = python_with_numpy();
    let out = Command::new(&py)
        .args(["-m", "unittest", "discover", "-v", "-s"])
        .arg(root().join("bindings/python/tests"))
        .env("PYTHONPATH", root().join("bindings/python"))
        .env("GRAINMAT_LIB", &so)
        .env_remove("GM_NUM_THREADS")
        .current_dir(root())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{py} unittest failed:\n{stderr}");
    let ran: usize = stderr
        .split("Ran ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(
        ran >= 12 && stderr.contains("\nOK"),
        "expected >= 12 Python tests to pass:\n{stderr}"
    );
}
