//! Where `--policy high` finds a plant's tuned constants (issue 20): beside
//! the layout file or in the folder above a `layouts/` folder, then the built-in ones, then
//! three_loop's with a note, and never in the working folder because it is
//! the working folder. The command-line tests run the binary from folders
//! of their own; `MHS_DES_BIN` runs them against another binary (the base
//! commit's fails `a_working_folder_policies_not_beside_the_layout_is_not_used`).

use mhs_des::model::plant::Plant;
use mhs_des::policy::tuned::Search;
use mhs_des::policy::{Heuristic, Tunable, Tuning};
use mhs_des::registry::{resolve, Options};
use std::path::{Path, PathBuf};
use std::process::Command;

const OWN: &str = "// test constants\nHigh(c1: 0.0, c2: 0.0, c3: 0.0)\n";

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bin() -> PathBuf {
    std::env::var_os("MHS_DES_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_mhs-des")))
}

/// Runs the binary in `cwd`; (stdout, stderr), asserting success.
fn mhs_in(cwd: &Path, args: &[&str]) -> (String, String) {
    let out = Command::new(bin())
        .current_dir(cwd)
        .args(args)
        .output()
        .expect("runs");
    let (o, e) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "{args:?} in {}: {e}", cwd.display());
    (o, e)
}

/// `run --json` on `layout` (as written, from `cwd`) under `policy`.
fn run_json(cwd: &Path, layout: &str, policy: &str) -> (String, String) {
    mhs_in(
        cwd,
        &[
            "run", "--layout", layout, "--policy", policy, "--seed", "1", "--json",
        ],
    )
}

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

fn copy_layout(name: &str, to: &Path) {
    std::fs::create_dir_all(to.parent().unwrap()).unwrap();
    std::fs::copy(repo().join("layouts").join(format!("{name}.ron")), to).unwrap();
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const UNTUNED: &str = "tiny has no tuned high constants";

#[test]
fn constants_beside_the_layout_are_used_from_any_working_folder() {
    let t = tempfile::tempdir().unwrap();
    let layout = t.path().join("plant/tiny.ron");
    copy_layout("tiny", &layout);
    let own = t.path().join("plant/policies/tiny/high.ron");
    write(&own, OWN);
    let elsewhere = t.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let (want, _) = run_json(&repo(), s(&layout), s(&own));
    let (untuned, _) = run_json(&repo(), "layouts/tiny.ron", "high");
    assert_ne!(want, untuned, "the test constants must change the run");
    for cwd in [repo(), elsewhere.clone(), t.path().join("plant")] {
        let (got, err) = run_json(&cwd, s(&layout), "high");
        assert_eq!(got, want, "from {}", cwd.display());
        assert!(!err.contains(UNTUNED), "{err}");
    }
    // A relative path beside the working folder's own files: found too.
    let (got, err) = run_json(&t.path().join("plant"), "tiny.ron", "high");
    assert_eq!(
        (got.as_str(), err.contains(UNTUNED)),
        (want.as_str(), false)
    );
    // The folder above the layout's folder: the repository's convention.
    let up = t.path().join("proj");
    copy_layout("tiny", &up.join("layouts/tiny.ron"));
    write(&up.join("policies/tiny/high.ron"), OWN);
    let (got, _) = run_json(&elsewhere, "../proj/layouts/tiny.ron", "high");
    assert_eq!(got, want);
}

#[test]
fn a_working_folder_policies_not_beside_the_layout_is_not_used() {
    let t = tempfile::tempdir().unwrap();
    let layout = t.path().join("lay/tiny.ron");
    copy_layout("tiny", &layout);
    let work = t.path().join("work");
    write(&work.join("policies/tiny/high.ron"), OWN);
    write(&work.join("policies/three_loop/high.ron"), OWN);
    let (untuned, _) = run_json(&repo(), "layouts/tiny.ron", "high");
    for l in [s(&layout), "../lay/tiny.ron"] {
        let (got, err) = run_json(&work, l, "high");
        assert_eq!(got, untuned, "{l} from {}", work.display());
        assert!(err.contains(UNTUNED), "{err}");
    }
    // The embedded default plant takes the built-in constants wherever it runs.
    let default = |cwd: &Path| mhs_in(cwd, &["run", "--policy", "high", "--seed", "1", "--json"]).0;
    assert_eq!(default(&work), default(&repo()));
}

#[test]
fn a_shipped_plant_copied_elsewhere_takes_the_built_in_constants() {
    let t = tempfile::tempdir().unwrap();
    let layout = t.path().join("x/ring4.ron");
    copy_layout("ring4", &layout);
    let (want, _) = run_json(&repo(), "layouts/ring4.ron", "high");
    let (got, err) = run_json(t.path(), s(&layout), "high");
    assert_eq!(got, want);
    assert!(!err.contains("no tuned"), "{err}");
    let plant = Plant::load(&layout).unwrap();
    let (h, tuning) = Search::from(&plant).constants(Tunable::High).unwrap();
    assert_eq!(tuning, Tuning::Embedded);
    let shipped = repo().join("policies/ring4/high.ron");
    assert_eq!(h, Heuristic::parse(s(&shipped), "ring4").unwrap());
    // A file of its own that differs from the built-in constants is said.
    let own = t.path().join("x/policies/ring4/high.ron");
    write(&own, OWN);
    let note = Search::from(&plant).note(Tunable::High).unwrap();
    assert!(
        note.contains(s(&own)) && note.contains("not the built-in"),
        "{note}"
    );
    let (_, err) = run_json(t.path(), s(&layout), "high");
    assert!(err.contains("not the built-in"), "{err}");
    // The same note comes back from the resolver as data (for Python).
    let pair = resolve("high", "rule", &plant, Options::default()).unwrap();
    assert_eq!(pair.notes, vec![note]);
    assert!(resolve("low", "rule", &plant, Options::default())
        .unwrap()
        .notes
        .is_empty());
}

#[test]
fn an_unknown_plant_is_untuned_and_says_where_it_looked() {
    let t = tempfile::tempdir().unwrap();
    let layout = t.path().join("y/tiny.ron");
    copy_layout("tiny", &layout);
    let plant = Plant::load(&layout).unwrap();
    let search = Search::from(&plant);
    let (h, tuning) = search.constants(Tunable::High).unwrap();
    assert_eq!(tuning, Tuning::Untuned);
    assert_eq!(h, Heuristic::parse("high", "three_loop").unwrap());
    let note = search.note(Tunable::High).unwrap();
    for f in search.files(Tunable::High) {
        assert!(note.contains(s(&f)), "{note}");
    }
    assert!(
        note.contains(&format!("--layout {}", layout.display())),
        "{note}"
    );
    let (_, err) = run_json(t.path(), s(&layout), "high");
    assert!(err.contains(UNTUNED), "{err}");
    // A plant with no layout file looks nowhere on disk.
    let name_only = Search::from("tiny");
    assert!(name_only.folders().is_empty() && name_only.home().is_none());
    assert!(name_only
        .note(Tunable::High)
        .unwrap()
        .contains("no layout file"));
    assert_eq!(Search::from(&Plant::tiny()), name_only);
}

#[test]
fn the_search_order_and_where_tune_writes() {
    let t = tempfile::tempdir().unwrap();
    let layout = t.path().join("proj/layouts/tiny.ron");
    copy_layout("tiny", &layout);
    let search = Search {
        name: "tiny",
        layout_file: Some(&layout),
    };
    let beside = t.path().join("proj/layouts/policies/tiny");
    let above = t.path().join("proj/policies/tiny");
    assert_eq!(search.folders(), vec![beside.clone(), above.clone()]);
    // Nothing there yet: beside the layout.
    assert_eq!(search.home(), Some(beside.clone()));
    // A policies/ folder above (the repository's way): there.
    std::fs::create_dir_all(t.path().join("proj/policies")).unwrap();
    assert_eq!(search.home(), Some(above.clone()));
    write(&above.join("high.ron"), "High(c1: 1.0, c2: 2.0, c3: 3.0)\n");
    let found = |s: &Search| s.constants(Tunable::High).unwrap();
    assert_eq!(found(&search).1, Tuning::File(above.join("high.ron")));
    // Beside the layout wins, and tune then writes there.
    write(&beside.join("high.ron"), OWN);
    assert_eq!(found(&search).1, Tuning::File(beside.join("high.ron")));
    assert_eq!(search.home(), Some(beside.clone()));
    // Medium constants in a high file are refused with the file named.
    write(&beside.join("high.ron"), "Medium(c1: 4.0, c_l: 1.0)\n");
    let e = search.constants(Tunable::High).unwrap_err().to_string();
    assert!(
        e.contains("expected high constants") && e.contains("high.ron"),
        "{e}"
    );
    // A layout in the working folder (not named layouts): ./policies
    // beside it only.
    let here = Search {
        name: "tiny",
        layout_file: Some(Path::new("tiny.ron")),
    };
    assert_eq!(here.folders(), vec![PathBuf::from("policies/tiny")]);
    // A layout written anywhere but a layouts/ folder keeps its constants
    // beside it, even where the folder above has a policies/ folder (the
    // repository's, for out/my_plant.ron).
    let out = t.path().join("proj/out/tiny.ron");
    let elsewhere = Search {
        name: "tiny",
        layout_file: Some(&out),
    };
    let own = t.path().join("proj/out/policies/tiny");
    assert_eq!(elsewhere.folders(), vec![own.clone()]);
    assert_eq!(elsewhere.home(), Some(own));
    let rel = Search {
        name: "tiny",
        layout_file: Some(Path::new("layouts/tiny.ron")),
    };
    assert_eq!(rel.folders()[1], PathBuf::from("policies/tiny"));
}

#[test]
fn tune_writes_where_the_next_run_finds_its_constants() {
    let t = tempfile::tempdir().unwrap();
    let proj = t.path().join("proj");
    copy_layout("tiny", &proj.join("layouts/tiny.ron"));
    std::fs::create_dir_all(proj.join("policies")).unwrap();
    let cwd = t.path().join("cwd");
    std::fs::create_dir_all(&cwd).unwrap();
    let layout = "../proj/layouts/tiny.ron";
    let (_, before) = run_json(&cwd, layout, "high");
    assert!(before.contains(UNTUNED), "{before}");
    let (out, _) = mhs_in(
        &cwd,
        &[
            "tune",
            "--layout",
            layout,
            "--hours",
            "0.05",
            "--heuristic",
            "high",
            "--seeds",
            "2",
            "--threads",
            "1",
            "--quiet",
        ],
    );
    let written = proj.join("policies/tiny/high.ron");
    assert!(
        out.contains("wrote ../proj/policies/tiny/high.ron"),
        "{out}"
    );
    assert!(written.is_file());
    assert!(
        !cwd.join("policies").exists(),
        "nothing in the working folder"
    );
    let (got, after) = run_json(&cwd, layout, "high");
    assert!(!after.contains(UNTUNED), "{after}");
    assert_eq!(got, run_json(&cwd, layout, s(&written)).0);
    // The embedded plant has no place to write to.
    let out = Command::new(bin())
        .current_dir(&cwd)
        .args(["tune", "--heuristic", "high", "--seeds", "1", "--quiet"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out-dir"));
}
