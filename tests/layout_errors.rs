//! Every validation error has a malformed layout that produces it, with the
//! field path and, where it can be found, the line.

use mhs_des::model::layout::LayoutError;
use mhs_des::model::plant::Plant;
use mhs_des::model::ronfile::RonFileError;
use std::path::Path;

fn load_err(name: &str) -> LayoutError {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/layouts")
        .join(name);
    match Plant::load(&path) {
        Ok(_) => panic!("{name} should not load"),
        Err(e) => e,
    }
}

/// The error must name the file, and contain a problem at `path` (with a
/// line) whose message contains `needle`.
fn expect_problem(name: &str, path: &str, needle: &str) {
    let e = load_err(name);
    let text = e.to_string();
    assert!(
        text.contains(name),
        "{name}: message lacks the file: {text}"
    );
    let p = e
        .problems()
        .iter()
        .find(|p| p.path == path)
        .unwrap_or_else(|| panic!("{name}: no problem at {path}: {text}"));
    assert!(p.message.contains(needle), "{name}: {p}");
    assert!(p.line.is_some(), "{name}: problem without a line: {p}");
}

#[test]
fn loop_that_is_not_a_cycle() {
    expect_problem("not_a_cycle.ron", "loops[0].nodes[2].at", "not a cycle");
}

#[test]
fn zero_buffer() {
    expect_problem("zero_buffer.ron", "incoming.buffer", "at least 1");
}

#[test]
fn zero_time() {
    expect_problem("zero_time.ron", "incoming.process_s", "must be > 0");
}

#[test]
fn zero_connector_cap() {
    expect_problem("zero_connector_cap.ron", "connectors[0].cap", "at least 1");
}

#[test]
fn too_many_pallets() {
    expect_problem("too_many_pallets.ron", "pallets", "do not fit");
}

#[test]
fn duplicate_name() {
    expect_problem(
        "duplicate_name.ron",
        "loops[0].nodes[2].name",
        "already used",
    );
}

#[test]
fn dangling_connector_reports_every_problem() {
    expect_problem(
        "dangling_connector.ron",
        "connectors[0].from",
        "unknown node \"J9\"",
    );
    // ... and the junction left without a connector, in the same report.
    expect_problem(
        "dangling_connector.ron",
        "loops[0].nodes[2]",
        "has no connector",
    );
    assert_eq!(load_err("dangling_connector.ron").problems().len(), 2);
}

#[test]
fn unreachable_destination() {
    expect_problem("unreachable.ron", "loops[1].nodes[1]", "S2 cannot reach I1");
}

#[test]
fn syntax_error_has_line_and_column() {
    match load_err("syntax_error.ron") {
        LayoutError::File(RonFileError::Parse { line, col, .. }) => {
            assert_eq!((line, col), (16, 13))
        }
        e => panic!("expected a parse error, got {e}"),
    }
}

#[test]
fn unknown_field_is_named() {
    let e = load_err("unknown_field.ron");
    let text = e.to_string();
    assert!(text.contains("pich") && text.contains("6:"), "{text}");
}

#[test]
fn missing_file_is_an_io_error() {
    assert!(matches!(
        Plant::load(Path::new("no/such/layout.ron")),
        Err(LayoutError::File(RonFileError::Io { .. }))
    ));
}

#[test]
fn shipped_layouts_load() {
    for f in ["layouts/three_loop.ron", "layouts/tiny.ron"] {
        let p = Plant::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(f))
            .unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(p.pallets > 0);
    }
    let p = Plant::three_loop();
    assert_eq!(
        (
            p.loops.len(),
            p.incoming.len(),
            p.storages.len(),
            p.outgoing.len(),
            p.junctions.len()
        ),
        (3, 4, 20, 6, 4)
    );
    assert_eq!(p.obs_len(), 45);
    assert_eq!(p.n_agents(), 8);
}
