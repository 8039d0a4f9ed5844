//! What the host's tests and the other hosts' cross-checks share: `use biaxial::testing::*;`
//! brings the host's modules and these helpers into scope.

pub use crate::{
    analysis, backend, bifurcation, checkpoint, ellipticity, error, ffi, figures, linalg, mesh,
    output, plot, q1, run, scene, solver,
};
pub use std::path::PathBuf;

/// The plugin the tests load: `$GRAINMAT_LIB`, else the `libgrainmat.so` built with this crate
/// (build.rs, same profile).
pub fn lib_path() -> PathBuf {
    ffi::resolve_library(None)
}

/// A fresh (removed) output folder of a test, named after it and this process.
pub fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("grainmat-host-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Remove the output folders of a passed test (a failed test keeps them for inspection).
pub fn done(names: &[&str]) {
    for n in names {
        let d = std::env::temp_dir().join(format!("grainmat-host-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Run options writing to [`tmp_dir`]`(name)`, quiet, with the tested plugin.
pub fn opts(name: &str) -> run::Options {
    run::Options {
        out: tmp_dir(name),
        lib: Some(lib_path()),
        quiet: true,
        ..Default::default()
    }
}

/// The text of a built-in preset.
pub fn preset(name: &str) -> String {
    scene::preset(name).unwrap().to_string()
}

/// Replace `key = ...` (first occurrence at the start of a line) in a TOML text.
pub fn set(text: &str, key: &str, value: &str) -> String {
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

/// The tested plugin with the scene's material law and `n` points.
pub fn plugin(scene: &scene::Scene, n: usize) -> ffi::Plugin {
    let lib = ffi::Library::open(&lib_path()).expect("load libgrainmat");
    ffi::Plugin::new(lib, &scene.material_text(), n).expect("model")
}
