//! The README tells the truth about what a clone has: its RON example is
//! `layouts/tiny.ron` as it is, its relative links lead to files, and the
//! Rust version it states is Cargo.toml's `rust-version`.

const README: &str = include_str!("../README.md");

#[test]
fn readme_ron_example_is_layouts_tiny() {
    let start = README.find("```ron\n").expect("a RON block") + "```ron\n".len();
    let len = README[start..].find("```").unwrap();
    assert_eq!(
        &README[start..start + len],
        mhs_des::model::layout::TINY,
        "the README's RON block must be layouts/tiny.ron verbatim"
    );
}

#[test]
fn readme_links_exist_in_a_clone() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    for (i, _) in README.match_indices("](") {
        let rest = &README[i + 2..];
        let target = &rest[..rest.find(')').unwrap()];
        if target.contains("://") || target.starts_with('#') {
            continue;
        }
        let path = target.split('#').next().unwrap();
        assert!(
            root.join(path).exists(),
            "README links {target}, which a clone does not have"
        );
        assert!(
            !path.starts_with(".."),
            "README links outside the repository: {target}"
        );
        checked += 1;
    }
    assert!(checked >= 3);
}

#[test]
fn readme_states_the_msrv_of_cargo_toml() {
    let toml = include_str!("../Cargo.toml");
    let line = toml
        .lines()
        .find(|l| l.starts_with("rust-version"))
        .expect("rust-version in Cargo.toml");
    let version = line.split('"').nth(1).unwrap();
    assert!(
        README.contains(&format!("{version} or newer")),
        "README must state Rust {version}"
    );
}
