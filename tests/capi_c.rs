//! Compiles the C programs in `tests/c/` with `cc -std=c11 -Wall -Wextra -Werror -pedantic`
//! against the checked-in `include/grainmat.h`, links them to the cdylib built by this very
//! `cargo test` run, and runs them (and once more with `-fsanitize=address,undefined` where the
//! compiler supports it).
//!
//! Finding the cdylib: see `tests/support/cdylib.rs` (a `cargo build --lib` of the same profile
//! into `target/capi-cdylib/`). The programs are linked with an rpath to that directory.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

#[path = "support/cdylib.rs"]
mod cdylib;
use cdylib::{lib_dir, root};

fn build_dir() -> PathBuf {
    let d = lib_dir().join("capi-c");
    std::fs::create_dir_all(&d).unwrap();
    d
}

const WARN: [&str; 5] = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic"];
const SAN: [&str; 3] = [
    "-fsanitize=address,undefined",
    "-fno-omit-frame-pointer",
    "-fno-sanitize-recover=all",
];

fn cc() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".to_string())
}

/// Does the C compiler build and run a sanitized program here?
fn sanitizers_work() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let dir = build_dir();
        let src = dir.join("san_probe.c");
        std::fs::write(&src, "int main(void) { return 0; }\n").unwrap();
        let exe = dir.join("san_probe");
        let built = Command::new(cc())
            .args(SAN)
            .arg(&src)
            .arg("-o")
            .arg(&exe)
            .status()
            .is_ok_and(|s| s.success());
        let ok = built && Command::new(&exe).status().is_ok_and(|s| s.success());
        if !ok {
            eprintln!("WARNING: {} cannot build/run -fsanitize=address,undefined here: sanitizer runs SKIPPED", cc());
        }
        ok
    })
}

/// Compile `sources` (relative to the repo root) into an executable.
fn compile(name: &str, sources: &[&str], sanitize: bool) -> PathBuf {
    let exe = build_dir().join(if sanitize {
        format!("{name}-san")
    } else {
        name.to_string()
    });
    let mut cmd = Command::new(cc());
    cmd.args(WARN);
    if sanitize {
        cmd.args(SAN);
    }
    cmd.arg("-O1")
        .arg("-I")
        .arg(root().join("include"))
        .arg("-I")
        .arg(root().join("tests/c"));
    for s in sources {
        cmd.arg(root().join(s));
    }
    cmd.arg("-o")
        .arg(&exe)
        .arg("-L")
        .arg(lib_dir())
        .arg(format!("-Wl,-rpath,{}", lib_dir().display()))
        .args(["-lgrainmat", "-lpthread", "-lm"]);
    let out = cmd.output().expect("cannot run the C compiler");
    assert!(
        out.status.success(),
        "compiling {sources:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// Run an executable with extra environment; assert success; return stdout.
fn run(exe: &Path, env: &[(&str, Option<&str>)]) -> String {
    let mut cmd = Command::new(exe);
    // cargo puts target/<profile> on LD_LIBRARY_PATH, which the dynamic loader searches before
    // the programs' rpath: a libgrainmat.so left there by an older `cargo build` would be loaded
    // instead of the fresh one in lib_dir().
    cmd.env_remove("LD_LIBRARY_PATH");
    for (k, v) in env {
        match v {
            Some(v) => cmd.env(k, v),
            None => cmd.env_remove(k),
        };
    }
    cmd.env("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=0");
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{} failed ({}):\nstdout:\n{stdout}\nstderr:\n{}",
        exe.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn build_and_run(name: &str, sources: &[&str], env: &[(&str, Option<&str>)]) -> String {
    let out = run(&compile(name, sources, false), env);
    if sanitizers_work() {
        let san = run(&compile(name, sources, true), env);
        assert_eq!(out, san, "{name}: output differs under the sanitizers");
    }
    out
}

#[test]
fn lifecycle_exact_elasticity_determinism_save_load_and_error_paths() {
    let out = build_and_run("lifecycle", &["tests/c/lifecycle.c"], &[]);
    assert!(out.contains("lifecycle: all checks passed"), "{out}");
}

#[test]
fn batch_equals_singles_for_any_thread_count() {
    let exe = compile("batch", &["tests/c/batch.c"], false);
    let digests: Vec<String> = [None, Some("1"), Some("2")]
        .iter()
        .map(|t| run(&exe, &[("GM_NUM_THREADS", *t)]))
        .collect();
    assert!(digests[0].starts_with("batch digest "), "{}", digests[0]);
    assert_eq!(
        digests[0], digests[1],
        "GM_NUM_THREADS=1 differs from the default pool"
    );
    assert_eq!(
        digests[0], digests[2],
        "GM_NUM_THREADS=2 differs from the default pool"
    );
    if sanitizers_work() {
        let san = run(
            &compile("batch", &["tests/c/batch.c"], true),
            &[("GM_NUM_THREADS", Some("2"))],
        );
        assert_eq!(san, digests[0]);
    }
    // A malformed GM_NUM_THREADS is refused when the model is created.
    let out = Command::new(&exe)
        .env_remove("LD_LIBRARY_PATH")
        .env("GM_NUM_THREADS", "two")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("GM_NUM_THREADS"));
}

#[test]
fn two_pthreads_and_fresh_threads_per_call() {
    let out = build_and_run("threads", &["tests/c/threads.c"], &[]);
    assert!(out.contains("threads: all checks passed"), "{out}");
}

#[test]
fn umat_called_as_abaqus_would() {
    let out = build_and_run(
        "umat_test",
        &["tests/c/umat_test.c", "bindings/umat/umat.c"],
        &[("GRAINMAT_SCENE", None)],
    );
    assert!(out.contains("umat: all checks passed"), "{out}");
}

#[test]
fn readme_example_compiles_runs_and_matches_the_docs() {
    let example = std::fs::read_to_string(root().join("tests/c/readme_example.c")).unwrap();
    let docs = std::fs::read_to_string(root().join("README.md")).unwrap();
    let start = docs.find("```c\n").expect("README.md has no ```c block") + 5;
    let end = start + docs[start..].find("```").unwrap();
    assert_eq!(
        &docs[start..end],
        example,
        "the C example in README.md must be identical to tests/c/readme_example.c"
    );
    let lines = example.lines().count();
    assert!((10..=30).contains(&lines), "example has {lines} lines");
    let out = build_and_run("readme_example", &["tests/c/readme_example.c"], &[]);
    // Uniaxial strain -1e-3 in xx: σxx = E(1-ν)/((1+ν)(1-2ν)) εxx.
    let (e, nu) = (1e8f64, 0.3f64);
    let sxx = e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)) * -1e-3;
    let got: f64 = out
        .split("sxx = ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no stress printed: {out}"));
    assert!((got - sxx).abs() <= 1e-5 * sxx.abs(), "{got} vs {sxx}");
}

#[test]
fn dem_rve_lifecycle_batch_and_save_load() {
    let exe = compile("dem", &["tests/c/dem.c"], false);
    let outs: Vec<String> = [Some("1"), Some("2")]
        .iter()
        .map(|t| run(&exe, &[("GM_NUM_THREADS", *t)]))
        .collect();
    assert!(outs[0].starts_with("dem digest "), "{}", outs[0]);
    assert_eq!(
        outs[0], outs[1],
        "DEM batch differs between GM_NUM_THREADS=1 and 2"
    );
    if sanitizers_work() {
        let san = run(
            &compile("dem", &["tests/c/dem.c"], true),
            &[("GM_NUM_THREADS", Some("2"))],
        );
        assert_eq!(san, outs[0]);
    }
}
