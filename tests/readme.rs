//! The README's examples are real: its `dem_rve` scene builds a model whose points start at the
//! packing pressure and answer the README's increment; every relative link of the documentation exists.

use grainmat::material::model_from_text;
use std::path::Path;

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap()
}

#[test]
fn readme_dem_rve_scene_is_valid_and_answers_the_quick_start_increment() {
    let text = readme();
    let start = text.find("```toml\n").expect("a TOML scene in the README") + 8;
    let scene = &text[start..start + text[start..].find("```").unwrap()];
    let model = model_from_text(scene).unwrap_or_else(|e| panic!("README scene refused: {e}"));
    assert_eq!(model.law(), "dem_rve");
    let mut p = model.init_point(0).unwrap();
    let s0 = p.stress();
    assert!(
        (s0[0] + 3e5).abs() < 0.01 * 3e5 && (s0[1] + 3e5).abs() < 0.01 * 3e5,
        "{s0:?}"
    );
    let r = p.update(&[0.0, -1e-3, 0.0]).unwrap();
    assert!(
        r.stress[1] < s0[1],
        "vertical compression raises |σyy|: {:?}",
        r.stress
    );
    assert_eq!(r.step_ratio, 1.0);
}

fn markdown_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            markdown_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "md") {
            out.push(path);
        }
    }
}

/// Relative links of the README and of every page under docs/ point at files that exist.
#[test]
fn documentation_links_point_at_files_that_exist() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut pages = vec![root.join("README.md")];
    markdown_files(&root.join("docs"), &mut pages);
    let mut missing = Vec::new();
    for page in &pages {
        let text = std::fs::read_to_string(page).unwrap();
        for chunk in text.split("](").skip(1) {
            let Some(end) = chunk.find(')') else { continue };
            let target = &chunk[..end];
            if target.is_empty() || target.contains("://") || target.starts_with('#') {
                continue;
            }
            let path = target.split('#').next().unwrap();
            if !page.parent().unwrap().join(path).exists() {
                missing.push(format!(
                    "{} -> {path}",
                    page.strip_prefix(root).unwrap().display()
                ));
            }
        }
    }
    assert!(missing.is_empty(), "links to missing files: {missing:#?}");
}
