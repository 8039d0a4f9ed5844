//! Builds the library this host loads: the root package's cdylib `libgrainmat.so`, with the
//! profile of this build (release or debug), into its own target directory
//! `<target>/capi-cdylib/` (the one tests/support/cdylib.rs uses too, so the two share one build).
//! The host has no Rust dependency on grainmat — Cargo then enforces that it uses the C ABI only —
//! so nothing else would build the library before `cargo run --bin biaxial`. The path is handed to
//! the host as `GM_BUILT_LIB` (its default `--lib`). A separate target directory, because the
//! outer cargo holds the lock of its own; `-p grainmat` keeps the inner build from building this
//! crate again.
//!
//! Under `cargo clippy` (or any `RUSTC_WORKSPACE_WRAPPER`, which only checks) nothing is built: the
//! path is still set, and the library is built by the next real build.

use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let root = manifest.join("../..").canonicalize().unwrap();
    // OUT_DIR = <target>/<profile>/build/<pkg>-<hash>/out
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    let target = out_dir.ancestors().nth(4).unwrap().to_path_buf();
    let release = std::env::var("PROFILE").as_deref() == Ok("release");
    let lib_target = target.join("capi-cdylib");
    let lib = lib_target
        .join(if release { "release" } else { "debug" })
        .join("libgrainmat.so");
    println!("cargo:rustc-env=GM_BUILT_LIB={}", lib.display());
    for p in ["src", "build.rs", "Cargo.toml", "Cargo.lock"] {
        println!("cargo:rerun-if-changed={}", root.join(p).display());
    }
    // A deleted library (e.g. `rm -r target/capi-cdylib`) is rebuilt.
    println!("cargo:rerun-if-changed={}", lib.display());
    println!("cargo:rerun-if-env-changed=RUSTC_WORKSPACE_WRAPPER");
    if std::env::var_os("RUSTC_WORKSPACE_WRAPPER").is_some() {
        return;
    }
    build(&root, &lib_target, release, &lib);
}

fn build(root: &Path, lib_target: &Path, release: bool, lib: &Path) {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--lib", "-p", "grainmat", "--quiet"])
        .arg("--manifest-path")
        .arg(root.join("Cargo.toml"))
        .arg("--target-dir")
        .arg(lib_target)
        .current_dir(root);
    if release {
        cmd.arg("--release");
    }
    // What cargo sets for this build script only: the inner build must not inherit it.
    for (k, _) in std::env::vars_os() {
        let k = k.to_string_lossy();
        if k.starts_with("CARGO_FEATURE_")
            || k.starts_with("CARGO_CFG_")
            || k.starts_with("CARGO_PKG_")
            || k.starts_with("DEP_")
        {
            cmd.env_remove(k.as_ref());
        }
    }
    for k in [
        "CARGO_MANIFEST_DIR",
        "CARGO_MANIFEST_PATH",
        "CARGO_MANIFEST_LINKS",
        "CARGO_PRIMARY_PACKAGE",
        "CARGO_TARGET_DIR",
        "OUT_DIR",
        "TARGET",
        "HOST",
        "NUM_JOBS",
        "OPT_LEVEL",
        "DEBUG",
        "PROFILE",
        "RUSTC_LINKER",
    ] {
        cmd.env_remove(k);
    }
    let out = cmd
        .output()
        .expect("cannot run cargo to build libgrainmat.so");
    if !out.status.success() {
        eprintln!("{}", String::from_utf8_lossy(&out.stderr));
        panic!("building libgrainmat.so (cargo build --lib -p grainmat) failed");
    }
    assert!(lib.exists(), "{} was not built", lib.display());
}
