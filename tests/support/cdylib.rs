//! Locate a fresh `libgrainmat.so` for tests that load the library as a C host would.
//!
//! `cargo test` builds the library only as the rlib the test binaries link, so a
//! `libgrainmat.so` lying in `target/` may be stale. We therefore run `cargo build --lib` for the
//! profile of the running test binary, into its own target directory `target/capi-cdylib/`:
//! a plain `cargo build --lib` resolves dependency features without the dev-dependencies, so
//! sharing `target/` with `cargo test` would make the two invocations rebuild the crate
//! alternately. The first run compiles the dependencies once; later runs are a no-op when the
//! sources did not change. The outer `cargo test` holds no build lock while tests run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Directory holding the fresh `libgrainmat.so`.
pub fn lib_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().unwrap();
        // <target>/<profile>/deps/<test binary>
        let profile_dir = exe.parent().unwrap().parent().unwrap();
        let target_dir = profile_dir.parent().unwrap().join("capi-cdylib");
        let profile = profile_dir
            .file_name()
            .unwrap()
            .to_string_lossy()
            .to_string();
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "--lib", "-p", "grainmat", "--quiet"])
            .arg("--target-dir")
            .arg(&target_dir)
            .current_dir(root());
        let out_dir = match profile.as_str() {
            "release" => {
                cmd.arg("--release");
                "release"
            }
            "debug" => "debug",
            other => {
                cmd.args(["--profile", other]);
                other
            }
        };
        let st = cmd.status().expect("cannot run cargo");
        assert!(st.success(), "cargo build --lib failed");
        let dir = target_dir.join(out_dir);
        assert!(
            dir.join("libgrainmat.so").exists(),
            "{} has no libgrainmat.so",
            dir.display()
        );
        dir
    })
}
