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

/// Copy the files of a directory tree (the package sources) into `to`.
fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let name = e.file_name();
        if name == "__pycache__" {
            continue;
        }
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &to.join(&name));
        } else {
            std::fs::copy(e.path(), to.join(&name)).unwrap();
        }
    }
}

/// bindings/python installs with pip (`pip install --target`, no network: the installed
/// setuptools builds it) and the installed package, with the library copied into it before the
/// build, imports from anywhere without GRAINMAT_LIB and loads the library shipped beside it; its
/// version is the crate's. Without pip or setuptools for the interpreter: a loud skip (a failure
/// under `CI`, where scripts/setup.sh has installed them).
#[test]
fn pip_install_ships_and_finds_the_library() {
    let py = python_with_numpy();
    let has = |code: &str| {
        Command::new(&py)
            .args(["-c", code])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if !has("import setuptools, pip, wheel") {
        assert!(
            std::env::var_os("CI").is_none(),
            "{py} has no pip, setuptools or wheel under CI: scripts/setup.sh installs them"
        );
        eprintln!(
            "SKIPPED pip_install_ships_and_finds_the_library ({py} has no pip, setuptools or wheel: \
             run bash scripts/setup.sh)"
        );
        return;
    }
    let pyproject = std::fs::read_to_string(root().join("bindings/python/pyproject.toml")).unwrap();
    assert!(
        pyproject.contains(&format!("\nversion = \"{}\"\n", env!("CARGO_PKG_VERSION"))),
        "bindings/python/pyproject.toml must carry the crate version {}",
        env!("CARGO_PKG_VERSION")
    );
    let tmp = std::env::temp_dir().join(format!("grainmat-pip-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    // Build from a copy: setuptools writes build/ and *.egg-info beside the sources.
    let src = tmp.join("src");
    copy_tree(&root().join("bindings/python"), &src);
    std::fs::copy(cdylib(), src.join("grainmat/libgrainmat.so")).unwrap();
    let target = tmp.join("site");
    let out = Command::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-index",
            "--no-deps",
            "--no-build-isolation",
            "--target",
        ])
        .arg(&target)
        .arg(&src)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pip install failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(&py)
        .args([
            "-c",
            "import grainmat as g; print(g.__file__); print(g.library_path()); print(g.version()); \
             m = g.Model('[law]\\nkind = \"linear_elastic\"\\nyoung = 1e9\\npoisson = 0.25\\n'); \
             print(m.law)",
        ])
        .env("PYTHONPATH", &target)
        .env_remove("GRAINMAT_LIB")
        .current_dir(&tmp)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "import failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = stdout.lines().collect();
    let pkg = target.join("grainmat");
    assert!(lines[0].starts_with(pkg.to_str().unwrap()), "{stdout}");
    assert_eq!(
        lines[1],
        pkg.join("libgrainmat.so").to_str().unwrap(),
        "{stdout}"
    );
    assert_eq!(lines[2], env!("CARGO_PKG_VERSION"));
    assert_eq!(lines[3], "linear_elastic");
    let _ = std::fs::remove_dir_all(&tmp);
}
