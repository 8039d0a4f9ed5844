//! The host's errors are typed: each refusal comes back as its own variant, with the message the
//! host has always printed (the binary prints `error: {message}`; tests/robust_killed_runs.rs and
//! users match those texts).

use biaxial::testing::*;
use error::{
    CheckpointError, ElementError, HostError, LinalgError, LoadError, PlotError, SceneError,
};

/// FNV-1a 64, the checksum of `checkpoint.bin` (its format: magic, payload length, payload, sum).
fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn framed(magic: &[u8; 8], payload: &[u8], fix_sum: Option<u64>) -> Vec<u8> {
    let mut b = magic.to_vec();
    b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    b.extend_from_slice(payload);
    let sum = fix_sum.unwrap_or_else(|| fnv1a64(&b));
    b.extend_from_slice(&sum.to_le_bytes());
    b
}

#[test]
fn refused_checkpoints_come_back_as_their_kind() {
    let dir = tmp_dir("errors-checkpoint");
    std::fs::create_dir_all(&dir).unwrap();
    let read = |name: &str, bytes: Option<&[u8]>| {
        let p = dir.join(name);
        if let Some(b) = bytes {
            std::fs::write(&p, b).unwrap();
        }
        (checkpoint::read(&p).err().expect("refused"), p)
    };

    let (e, p) = read("missing.bin", None);
    assert!(matches!(e, CheckpointError::Unreadable { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with(&format!("cannot resume from {}: ", p.display())),
        "{e}"
    );

    let (e, p) = read("foreign.bin", Some(b"P6\n3 2\n255\n......"));
    assert!(matches!(e, CheckpointError::NotACheckpoint { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        format!(
            "{} is not a biaxial host checkpoint (bad magic bytes): refusing to resume",
            p.display()
        )
    );

    let (e, p) = read("old.bin", Some(&framed(b"GMHOST04", b"x", None)));
    match &e {
        CheckpointError::OtherVersion { found, .. } => assert_eq!(found, "GMHOST04"),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        e.to_string(),
        format!(
            "{} is a checkpoint of another host version (format GMHOST04), this host reads GMHOST05: refusing to resume",
            p.display()
        )
    );

    let damaged = |e: &CheckpointError, p: &std::path::Path, why: &str| {
        match e {
            CheckpointError::Damaged { why: w, .. } => assert!(w.contains(why), "{w}"),
            other => panic!("{other:?}"),
        }
        let text = e.to_string();
        assert!(
            text.starts_with(&format!("checkpoint {} is damaged (", p.display()))
                && text.ends_with(
                    "): refusing to resume; delete it (and the output folder) to start over"
                ),
            "{text}"
        );
    };
    let (e, p) = read("short.bin", Some(b"GMHOST05\x01\x02"));
    damaged(&e, &p, "10 bytes, truncated");
    let mut long = framed(b"GMHOST05", b"abc", None);
    long.push(0);
    let (e, p) = read("long.bin", Some(&long));
    damaged(&e, &p, "the header announces 27");
    let (e, p) = read("sum.bin", Some(&framed(b"GMHOST05", b"abc", Some(7))));
    damaged(&e, &p, "checksum mismatch: stored 0x0000000000000007");
    let (e, p) = read("garbage.bin", Some(&framed(b"GMHOST05", b"abc", None)));
    damaged(&e, &p, "cannot decode");
    done(&["errors-checkpoint"]);
}

#[test]
fn refused_scenes_and_presets_come_back_as_their_kind() {
    let e = scene::preset("fastest").unwrap_err();
    match &e {
        SceneError::UnknownPreset { name, available } => {
            assert_eq!(name, "fastest");
            assert!(available.contains(&"fast-switch") && available.contains(&"quick"));
        }
        other => panic!("{other:?}"),
    }
    assert!(
        e.to_string()
            .starts_with("unknown preset 'fastest' (available: paper-2013, "),
        "{e}"
    );
    let e = scene::Scene::from_toml(&format!("frobnicate = 1\n{}", preset("quick"))).unwrap_err();
    assert!(matches!(e, SceneError::Parse(_)), "{e:?}");
    assert!(
        e.to_string().starts_with("scene: ") && e.to_string().contains("frobnicate"),
        "{e}"
    );
    let e = scene::Scene::from_toml(&set(&preset("quick"), "save_every", "0")).unwrap_err();
    assert!(matches!(e, SceneError::Invalid(_)), "{e:?}");
    assert_eq!(e.to_string(), "output.save_every must be >= 1");
}

#[test]
fn a_refused_run_says_why_and_writes_nothing() {
    // a scene error: nothing is written
    let mut o = opts("errors-scene");
    let bad = set(&preset("elastic"), "save_every", "0");
    let e = run::run(&bad, &o).err().expect("refused");
    assert!(
        matches!(e, HostError::Scene(SceneError::Invalid(_))),
        "{e:?}"
    );
    assert!(!o.out.exists());
    // a library that cannot be loaded: the path and the way out are named, nothing is written
    o = opts("errors-lib");
    o.lib = Some(PathBuf::from("/nonexistent/libgrainmat.so"));
    let e = run::run(&preset("elastic"), &o).err().expect("refused");
    assert!(
        matches!(&e, HostError::Load(LoadError::Open { path, .. }) if path == o.lib.as_ref().unwrap()),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("cannot load the grainmat library /nonexistent/libgrainmat.so: ")
            && e.to_string().contains("--lib PATH / set GRAINMAT_LIB"),
        "{e}"
    );
    assert!(!o.out.exists());
    done(&["errors-scene", "errors-lib"]);
}

#[test]
fn numerical_and_picture_errors_name_where() {
    // a singular banded matrix: the dof of the zero pivot
    let mut a = linalg::Band::zeros(3, 1);
    a.set(0, 0, 1.0);
    a.set(2, 2, 1.0);
    let e = a.solve(&mut [1.0, 1.0, 1.0]).unwrap_err();
    assert_eq!(e, LinalgError::Pivot { pivot: 0.0, dof: 1 });
    assert_eq!(e.to_string(), "zero or non-finite pivot 0e0 at dof 1");
    // an inverted element (nodes clockwise)
    let xy = [[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]];
    let e = q1::element_gauss_with(&xy, q1::Formulation::Full).unwrap_err();
    assert!(
        matches!(e, ElementError::Jacobian { det } if det < 0.0),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("element with non-positive Jacobian -"),
        "{e}"
    );
    // a picture into a folder that does not exist
    let p = tmp_dir("errors-png").join("no/such/dir/x.png");
    let e = plot::Canvas::new(4, 4).save(&p).unwrap_err();
    assert!(
        matches!(&e, PlotError::Create { path, .. } if *path == p),
        "{e:?}"
    );
    assert!(
        e.to_string().starts_with(&format!("{}: ", p.display())),
        "{e}"
    );
}

#[test]
fn the_plugin_hands_the_host_its_scene_warnings() {
    let lib = || ffi::Library::open(&lib_path()).expect("load libgrainmat");
    let dem = |extra: &str| {
        format!("threads = 1\n[law]\nkind = \"dem_rve\"\n[law.rve.particles]\ncount = 40\n{extra}")
    };
    // The paper's contact stiffness: nothing to say.
    let quiet = ffi::Plugin::new(lib(), &dem(""), 1).expect("model");
    assert!(quiet.warnings().expect("warnings").is_empty());
    // Soft contacts: the run goes on, the host is told why its results may be soft.
    let soft = ffi::Plugin::new(lib(), &dem("[law.rve.contact]\nec = 2.5e7\n"), 1).expect("model");
    let w = soft.warnings().expect("warnings");
    assert!(w.len() == 1 && w[0].contains("mean overlap"), "{w:?}");
}
