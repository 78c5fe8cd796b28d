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

/// Problems of `layouts/tiny.ron` with `from` replaced by `to` (exactly once).
fn tiny_with(from: &str, to: &str) -> Vec<mhs_des::model::layout::Problem> {
    use mhs_des::model::layout::{Layout, TINY};
    assert_eq!(TINY.matches(from).count(), 1, "{from:?} must occur once");
    let text = TINY.replacen(from, to, 1);
    let layout = match Layout::from_str_checked(&text, "tiny-mutant") {
        Ok(l) => l,
        Err(e) => return e.problems().to_vec(),
    };
    match Plant::compile(layout, "tiny-mutant") {
        Ok(_) => Vec::new(),
        Err(e) => e.problems().to_vec(),
    }
}

/// The mutant must be rejected at `path` with a message containing `needle`.
fn rejects(from: &str, to: &str, path: &str, needle: &str) {
    let problems = tiny_with(from, to);
    let p = problems
        .iter()
        .find(|p| p.path == path)
        .unwrap_or_else(|| panic!("{to}: no problem at {path}: {problems:?}"));
    assert!(p.message.contains(needle), "{to}: {p}");
}

#[test]
fn numbers_beyond_what_the_engine_represents_are_refused_with_their_range() {
    rejects(
        "pitch: 1.25",
        "pitch: 1e-9",
        "conveyor.pitch",
        "[0.01, 100] m",
    );
    rejects(
        "speed: 1.25",
        "speed: 1e-17",
        "conveyor.speed",
        "[0.01, 100] m/s",
    );
    rejects(
        "horizon_s: 600.0",
        "horizon_s: 1e308",
        "horizon_s",
        "at most 10000000 s (got 1e308)",
    );
    rejects(
        "horizon_s: 600.0",
        "horizon_s: 1e9",
        "horizon_s",
        "at most 10000000 s",
    );
    rejects(
        "arrivals_per_hour: 120.0",
        "arrivals_per_hour: 1e12",
        "incoming.arrivals_per_hour",
        "[0, 36000] per hour",
    );
    rejects(
        "per_hour: 90.0",
        "per_hour: 1e7",
        "orders.per_hour",
        "[0, 36000]",
    );
    rejects(
        "process_s: 10.0",
        "process_s: 9.3e17",
        "storage.process_s",
        "at most 1000000 s",
    );
    rejects(
        "process_s: 5.0",
        "process_s: 1e300",
        "incoming.process_s",
        "at most 1000000 s",
    );
    rejects(
        "(process_s: 0.5)",
        "(process_s: 1e300)",
        "junction.process_s",
        "at most",
    );
    rejects(
        "buffer: 3, initial",
        "buffer: 4294967295, initial",
        "storage.buffer",
        "[1, 1000000] pallets",
    );
    rejects(
        "initial_stock: 2",
        "initial_stock: 4294967295",
        "storage.initial_stock",
        "[0, 1000000000]",
    );
    rejects(
        "length: 100.0",
        "length: 1e9",
        "loops[0].length",
        "at most 1000000 m",
    );
    rejects(
        "demand_weight: 1.0",
        "demand_weight: 1e300",
        "loops[0].nodes[3].demand_weight",
        "[0, 1000000]",
    );
}

#[test]
fn the_sum_of_pallet_places_is_bounded_without_wrapping() {
    // Each field is in range; together they exceed what is allocated.
    let p = tiny_with("length: 100.0", "length: 999999.0");
    assert!(p.is_empty(), "{p:?}");
    let p = tiny_with("pitch: 1.25", "pitch: 0.5");
    assert!(p.is_empty(), "{p:?}");
    rejects(
        "(name: \"S1\", at: 25.0, kind: Storage)",
        "(name: \"S1\", at: 25.0, kind: Storage, buffer: 999999)",
        "loops",
        "pallet places",
    );
}

#[test]
fn names_must_be_printable_and_not_blank() {
    for bad in ["\"\"", "\" \"", "\"\\u{0}\"", "\"\\n\"", "\" S1\""] {
        rejects("\"S1\"", bad, "loops[0].nodes[1].name", "name");
    }
    rejects("\"L1\"", "\"\"", "loops[0].name", "empty");
    rejects(
        "name: \"tiny\"",
        "name: \"\\t\"",
        "name",
        "control character",
    );
}

#[test]
fn connectors_shorter_than_a_pallet_or_overfull_are_refused() {
    let base = mhs_des::model::layout::THREE_LOOP;
    let check = |from: &str, to: &str| {
        let text = base.replacen(from, to, 1);
        mhs_des::model::layout::Layout::from_str_checked(&text, "three-mutant")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let m = check("length: 12.0, cap: 6", "length: 1e-9, cap: 6");
    assert!(
        m.contains("connectors[0].length") && m.contains("holds no pallet"),
        "{m}"
    );
    assert!(m.contains("line 63"), "{m}");
    let m = check("length: 12.0, cap: 6", "length: 12.0, cap: 4294967295");
    assert!(
        m.contains("connectors[0].cap") && m.contains("at most 9"),
        "{m}"
    );
}

#[test]
fn unreachable_names_the_loops_and_one_loop_plants_never_blame_connectors() {
    // A slow but representable conveyor: one loop always reaches itself.
    assert!(tiny_with("speed: 1.25", "speed: 0.01").is_empty());
    let e = load_err("unreachable.ron");
    let p = e
        .problems()
        .iter()
        .find(|p| p.message.contains("cannot reach"))
        .unwrap();
    assert!(
        p.message.contains("no chain of connectors leads from loop"),
        "{p}"
    );
}

#[test]
fn endless_and_binary_input_files_are_refused_without_reading_them_whole() {
    let e = Plant::load(Path::new("/dev/zero"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("larger than 16 MiB"), "{e}");
    let tmpd = tempfile::tempdir().unwrap();
    let bin = tmpd.path().join("mhs-des-bin.ron");
    std::fs::write(&bin, [0xffu8, 0xfe, 0x00, 0x80]).unwrap();
    let e = Plant::load(&bin).err().unwrap().to_string();
    assert!(e.contains("not a text file"), "{e}");
}
