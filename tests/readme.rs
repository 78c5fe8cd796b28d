//! The README and the pages under `docs/` tell the truth about what a clone
//! has: the layout example is `layouts/tiny.ron` as it is, every relative
//! link leads to a file (and to a heading, where it names one), the README
//! stays a front door, and the Rust version it states is Cargo.toml's
//! `rust-version`, which the Python crate repeats. `tests/guides.rs` runs
//! their commands.

use std::path::Path;

const README: &str = include_str!("../README.md");

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The README and every page of `docs/`, by path relative to the root.
fn pages() -> Vec<String> {
    let mut v = vec!["README.md".to_string()];
    for e in std::fs::read_dir(root().join("docs")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".md") {
            v.push(format!("docs/{name}"));
        }
    }
    v.sort();
    v
}

#[test]
fn layouts_guide_ron_example_is_layouts_tiny() {
    let page = std::fs::read_to_string(root().join("docs/layouts.md")).unwrap();
    let start = page.find("```ron\n").expect("a RON block") + "```ron\n".len();
    let len = page[start..].find("```").unwrap();
    assert_eq!(
        &page[start..start + len],
        mhs_des::model::layout::TINY,
        "docs/layouts.md's RON block must be layouts/tiny.ron verbatim"
    );
}

/// GitHub's anchor for a heading: lower case, punctuation dropped, spaces
/// to hyphens.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, ' ' | '-' | '_'))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

fn anchors(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| l.starts_with('#'))
        .map(|l| slug(l.trim_start_matches('#')))
        .collect()
}

#[test]
fn links_exist_in_a_clone() {
    let mut checked = 0;
    for page in pages() {
        let text = std::fs::read_to_string(root().join(&page)).unwrap();
        let dir = root().join(&page).parent().unwrap().to_path_buf();
        for (i, _) in text.match_indices("](") {
            let rest = &text[i + 2..];
            let Some(end) = rest.find(')') else { continue };
            let target = &rest[..end];
            if target.contains("://") || target.contains(' ') || target.is_empty() {
                continue;
            }
            let (path, anchor) = match target.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (target, None),
            };
            let file = if path.is_empty() {
                root().join(&page)
            } else {
                dir.join(path)
            };
            assert!(
                file.exists(),
                "{page} links {target}, which a clone does not have"
            );
            let canonical = file.canonicalize().unwrap();
            assert!(
                canonical.starts_with(root().canonicalize().unwrap()),
                "{page} links outside the repository: {target}"
            );
            if let Some(a) = anchor.filter(|_| file.extension().is_some_and(|e| e == "md")) {
                let headings = anchors(&std::fs::read_to_string(&file).unwrap());
                assert!(
                    headings.iter().any(|h| h == a),
                    "{page} links {target}, but {} has no heading #{a} (it has {headings:?})",
                    file.display()
                );
            }
            checked += 1;
        }
    }
    assert!(checked >= 50, "only {checked} links checked");
}

#[test]
fn readme_is_a_front_door() {
    let lines = README.lines().count();
    assert!(
        lines <= 160,
        "the README has {lines} lines; move detail to docs/"
    );
    assert!(README.starts_with(
        "# mhs-des\n\n```sh\ncargo run --release -- run\ncargo test --release\n```\n"
    ));
    let ci = std::fs::read_to_string(root().join(".ci/run")).unwrap();
    assert!(
        ci.lines().any(|l| l == "cargo test --release"),
        "the README's test command must be the one .ci/run runs"
    );
    for guide in [
        "docs/layouts.md",
        "docs/policies.md",
        "docs/what-if.md",
        "docs/training.md",
        "docs/python.md",
        "docs/replay.md",
        "docs/README.md",
    ] {
        assert!(
            README.contains(&format!("]({guide})")),
            "README must link {guide}"
        );
    }
}

#[test]
fn readme_states_the_msrv_of_cargo_toml() {
    let version = |toml: &str| {
        let line = toml
            .lines()
            .find(|l| l.starts_with("rust-version"))
            .expect("rust-version");
        line.split('"').nth(1).unwrap().to_string()
    };
    let root_version = version(include_str!("../Cargo.toml"));
    assert!(
        README.contains(&format!("{root_version} or newer")),
        "README must state Rust {root_version}"
    );
    assert_eq!(
        version(include_str!("../python/Cargo.toml")),
        root_version,
        "python/Cargo.toml's rust-version must be the root's"
    );
}
