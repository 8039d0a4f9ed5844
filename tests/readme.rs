//! The README's examples are real: its `dem_rve` scene builds a model whose points start at the
//! packing pressure and answer the README's increment; every relative link of the documentation
//! (README, docs/, bindings/, examples/) points at a file that exists and at a heading that exists.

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

/// The anchors GitHub gives the headings of a Markdown page: lower case, spaces to hyphens,
/// punctuation dropped, `-1`, `-2`… for repeats; headings inside code fences do not count.
fn anchors(text: &str) -> std::collections::HashSet<String> {
    let mut seen = std::collections::HashMap::<String, usize>::new();
    let mut out = std::collections::HashSet::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.starts_with("```") {
            fenced = !fenced;
            continue;
        }
        let title = line.trim_start_matches('#');
        let level = line.len() - title.len();
        if fenced || !(1..=6).contains(&level) || !title.starts_with(' ') {
            continue;
        }
        let slug: String = title
            .trim()
            .chars()
            .flat_map(|c| match c {
                ' ' => vec!['-'],
                c if c.is_alphanumeric() || c == '-' || c == '_' => c.to_lowercase().collect(),
                _ => vec![],
            })
            .collect();
        let n = seen.entry(slug.clone()).or_insert(0);
        out.insert(if *n == 0 { slug } else { format!("{slug}-{n}") });
        *n += 1;
    }
    out
}

/// Relative links (and images) of the README and of every Markdown page under docs/, bindings/
/// and examples/ point at files that exist, and a `#fragment` into a Markdown page names one of
/// its headings.
#[test]
fn documentation_links_point_at_files_that_exist() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut pages = vec![root.join("README.md")];
    for dir in ["docs", "bindings", "examples"] {
        markdown_files(&root.join(dir), &mut pages);
    }
    assert!(pages.len() > 20, "{} pages found", pages.len());
    let mut missing = Vec::new();
    let mut links = 0;
    for page in &pages {
        let text = std::fs::read_to_string(page).unwrap();
        for chunk in text.split("](").skip(1) {
            let Some(end) = chunk.find(')') else { continue };
            let target = &chunk[..end];
            if target.is_empty() || target.contains("://") {
                continue;
            }
            links += 1;
            let (path, fragment) = target.split_once('#').unwrap_or((target, ""));
            let file = if path.is_empty() {
                page.clone()
            } else {
                page.parent().unwrap().join(path)
            };
            let name = page.strip_prefix(root).unwrap().display();
            if !file.exists() {
                missing.push(format!("{name} -> {path}"));
            } else if !fragment.is_empty() && file.extension().is_some_and(|e| e == "md") {
                let text = std::fs::read_to_string(&file).unwrap();
                if !anchors(&text).contains(fragment) {
                    missing.push(format!("{name} -> {target} (no such heading)"));
                }
            }
        }
    }
    assert!(links > 100, "only {links} relative links found");
    assert!(
        missing.is_empty(),
        "links to missing files or headings: {missing:#?}"
    );
}

/// docs/c-abi.md opens with the README's C quick start (tests/capi_c.rs compiles and runs that
/// one), so the reference cannot drift from the program the tests check.
#[test]
fn the_c_abi_reference_shows_the_tested_c_host() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let first_c_block = |text: &str| -> String {
        let start = text.find("```c\n").expect("a ```c block") + 5;
        text[start..start + text[start..].find("```").unwrap()].to_string()
    };
    let abi = std::fs::read_to_string(root.join("docs/c-abi.md")).unwrap();
    assert_eq!(first_c_block(&abi), first_c_block(&readme()));
}
