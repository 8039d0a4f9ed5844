//! The `biaxial` host binary, for the tests that run it (through `#[path]`): one place that knows
//! where it is.

use std::path::PathBuf;
use std::process::Command;

/// The `biaxial` host binary of this profile (crate examples/biaxial), built on demand into the
/// test's own target directory (a no-op after a `cargo test` at the root, which builds it).
/// Every test that runs the host binary finds it here.
pub fn biaxial_bin() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().unwrap().parent().unwrap();
    let target_dir = profile_dir.parent().unwrap();
    let profile = profile_dir
        .file_name()
        .unwrap()
        .to_string_lossy()
        .to_string();
    let mut cmd = Command::new(env!("CARGO"));
    cmd.args([
        "build",
        "-p",
        "grainmat-biaxial",
        "--bin",
        "biaxial",
        "--quiet",
    ])
    .arg("--target-dir")
    .arg(target_dir)
    .current_dir(env!("CARGO_MANIFEST_DIR"));
    match profile.as_str() {
        "release" => {
            cmd.arg("--release");
        }
        "debug" => {}
        other => {
            cmd.args(["--profile", other]);
        }
    }
    assert!(
        cmd.status().unwrap().success(),
        "cannot build the biaxial host"
    );
    let bin = profile_dir.join("biaxial");
    assert!(bin.exists(), "{} missing", bin.display());
    bin
}
