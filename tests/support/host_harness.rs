// Shared by tests/host_fem.rs and tests/host_dem.rs through `include!`: the host's modules
// (compiled into the test crate at its root, since they refer to each other as `crate::…`) and
// the helpers both tests use. Module paths are relative to this file (tests/support/).

#[path = "../../examples/biaxial/analysis.rs"]
mod analysis;
#[path = "../../examples/biaxial/backend.rs"]
mod backend;
#[path = "../../examples/biaxial/bifurcation.rs"]
mod bifurcation;
#[path = "../../examples/biaxial/checkpoint.rs"]
mod checkpoint;
#[path = "../../examples/biaxial/ellipticity.rs"]
mod ellipticity;
#[path = "../../examples/biaxial/ffi.rs"]
mod ffi;
#[path = "../../examples/biaxial/figures.rs"]
mod figures;
#[path = "../../examples/biaxial/linalg.rs"]
mod linalg;
#[path = "../../examples/biaxial/mesh.rs"]
mod mesh;
#[path = "../../examples/biaxial/output.rs"]
mod output;
#[path = "../../examples/biaxial/plot.rs"]
mod plot;
#[path = "../../examples/biaxial/q1.rs"]
mod q1;
#[path = "../../examples/biaxial/run.rs"]
mod run;
#[path = "../../examples/biaxial/scene.rs"]
mod scene;
#[path = "../../examples/biaxial/solver.rs"]
mod solver;

use std::path::PathBuf;

/// The cdylib cargo builds together with this test: `target/<profile>/deps/libgrainmat.so`
/// (next to the test binary; the lib target is compiled with `crate-type = ["rlib", "cdylib"]`),
/// else `target/<profile>/libgrainmat.so`; `$GRAINMAT_LIB` overrides both.
fn lib_path() -> PathBuf {
    if let Ok(p) = std::env::var("GRAINMAT_LIB") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    for p in [
        deps.join("libgrainmat.so"),
        deps.parent().unwrap().join("libgrainmat.so"),
    ] {
        if p.exists() {
            return p;
        }
    }
    panic!("libgrainmat.so not found next to {}: run the tests with `cargo test --release`, or set GRAINMAT_LIB", exe.display());
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("grainmat-host-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Remove the output folders of a passed test (a failed test keeps them for inspection).
fn done(names: &[&str]) {
    for n in names {
        let d = std::env::temp_dir().join(format!("grainmat-host-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(d);
    }
}

fn opts(name: &str) -> run::Options {
    run::Options {
        out: tmp_dir(name),
        lib: Some(lib_path()),
        quiet: true,
        ..Default::default()
    }
}

fn preset(name: &str) -> String {
    scene::preset(name).unwrap().to_string()
}

/// Replace `key = ...` (first occurrence at the start of a line) in a TOML text.
fn set(text: &str, key: &str, value: &str) -> String {
    let mut done = false;
    let out: Vec<String> = text
        .lines()
        .map(|l| {
            if !done && l.trim_start().starts_with(&format!("{key} ")) {
                done = true;
                format!("{key} = {value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(done, "key {key} not in the scene");
    out.join("\n") + "\n"
}

fn plugin(scene: &scene::Scene, n: usize) -> ffi::Plugin {
    let lib = ffi::Library::open(&lib_path()).expect("load libgrainmat");
    ffi::Plugin::new(lib, &scene.material_text(), n).expect("model")
}
