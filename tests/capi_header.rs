//! The checked-in `include/grainmat.h` must equal what cbindgen generates from `src/capi/`
//! with `cbindgen.toml` (the version constants are literals build.rs derives from Cargo.toml).
//! `GM_BLESS=1 cargo test --test capi_header` rewrites it.

use std::path::Path;

fn generate() -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml");
    // The same as `cbindgen --config cbindgen.toml --crate grainmat`: the whole crate is parsed,
    // including src/capi/version.rs that build.rs writes from Cargo.toml's version.
    let bindings = cbindgen::Builder::new()
        .with_crate(root)
        .with_config(config)
        .generate()
        .expect("cbindgen failed to generate the header");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).unwrap()
}

#[test]
fn version_constants_follow_cargo_toml() {
    let (major, minor, patch): (u32, u32, u32) = (
        env!("CARGO_PKG_VERSION_MAJOR").parse().unwrap(),
        env!("CARGO_PKG_VERSION_MINOR").parse().unwrap(),
        env!("CARGO_PKG_VERSION_PATCH").parse().unwrap(),
    );
    let header =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("include/grainmat.h"))
            .unwrap();
    assert!(header.contains(&format!(
        "#define GM_ABI_VERSION {}",
        major * 10000 + minor * 100 + patch
    )));
    assert!(header.contains(&format!("#define GM_VERSION_MAJOR {major}")));
    assert!(header.contains(&format!("#define GM_VERSION_MINOR {minor}")));
    assert!(header.contains(&format!("#define GM_VERSION_PATCH {patch}")));
}

#[test]
fn header_is_up_to_date() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("include/grainmat.h");
    let fresh = generate();
    if std::env::var_os("GM_BLESS").is_some_and(|v| v == "1") {
        std::fs::write(&path, &fresh).unwrap();
        return;
    }
    let old = std::fs::read_to_string(&path).unwrap_or_default();
    if old != fresh {
        let (o, f): (Vec<&str>, Vec<&str>) = (old.lines().collect(), fresh.lines().collect());
        let k = o
            .iter()
            .zip(&f)
            .position(|(a, b)| a != b)
            .unwrap_or(o.len().min(f.len()));
        panic!(
            "include/grainmat.h is out of date (first difference at line {}:\n  checked in: {:?}\n  generated:  {:?}).\n\
             Regenerate with: GM_BLESS=1 cargo test --release --test capi_header",
            k + 1,
            o.get(k).copied().unwrap_or("<end of file>"),
            f.get(k).copied().unwrap_or("<end of file>")
        );
    }
}

#[test]
fn header_declares_the_contract() {
    let h = generate();
    for name in [
        "gm_abi_version",
        "gm_version_string",
        "gm_model_new",
        "gm_model_free",
        "gm_model_state_count",
        "gm_state_names",
        "gm_init_point",
        "gm_point_free",
        "gm_update",
        "gm_update_tangent",
        "gm_commit",
        "gm_revert",
        "gm_update_batch",
        "gm_commit_batch",
        "gm_revert_batch",
        "gm_state",
        "gm_stress",
        "gm_point_save",
        "gm_point_load",
        "gm_point_particles",
        "gm_point_contacts",
        "gm_critical_band",
        "gm_last_error",
        "typedef uint32_t gm_status",
        "typedef struct gm_model gm_model",
        "typedef struct gm_point gm_point",
        "#define GM_OK 0",
        "#define GM_ERR_INTERNAL 10",
        "#define GM_TANGENT_SECANT 2",
    ] {
        assert!(h.contains(name), "header lacks {name}");
    }
    assert!(
        h.starts_with("/*"),
        "header must start with the rules block comment"
    );
    let abi = grainmat::capi::GM_ABI_VERSION;
    assert!(h.contains(&format!("#define GM_ABI_VERSION {abi}")));
}
