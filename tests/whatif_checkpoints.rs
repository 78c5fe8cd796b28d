//! Checkpoints follow their plant through what-ifs: rates, demand,
//! pallets, buffers, speeds and connector caps never matter, only the
//! plant's points and junctions, and a refusal says which differ.

use indicatif::ProgressBar;
use mhs_des::learn::search::config::SearchRecipe;
use mhs_des::learn::search::model::{ScorerModel, ScorerRecord};
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::Plant;
use mhs_des::policy::scorer::{ScorerShape, ScorerWeights};
use mhs_des::registry::PolicySpec;
use mhs_des::sim::episode::seeds;
use mhs_des::study::eval::contenders;
use mhs_des::study::sweep::{run_sweep, Grid, Plan};
use std::process::Command;

const RING4: &str = include_str!("../layouts/ring4.ron");

fn plant_of(text: &str) -> Plant {
    Plant::compile(
        Layout::from_str_checked(text, "test.ron").unwrap(),
        "test.ron",
    )
    .unwrap()
}

/// ring4 with `from` replaced by `to` in its RON (exactly once).
fn ring4_with(from: &str, to: &str) -> Plant {
    assert_eq!(RING4.matches(from).count(), 1, "{from}");
    plant_of(&RING4.replace(from, to))
}

/// Actors for `plant` saved and read back, so the metadata went through
/// the file.
fn new_checkpoint(plant: &Plant) -> ScorerModel {
    let shape = ScorerShape::for_plant(plant, 0);
    let flat: Vec<f64> = (0..shape.dim()).map(|i| (i as f64 * 0.37).sin()).collect();
    let w = ScorerWeights::from_flat(shape, &flat).unwrap();
    let record = ScorerRecord {
        selected: "fine".into(),
        selection_means: vec![],
        selection: vec![],
        held_out: vec![],
    };
    let m = ScorerModel::new(plant, w, SearchRecipe::default(), record);
    ScorerModel::from_bytes(&m.to_bytes().unwrap(), "new.safetensors").unwrap()
}

#[test]
fn a_checkpoint_serves_every_what_if_variant_of_its_plant() {
    let ring4 = plant_of(RING4);
    let variants = [
        ("orders: (per_hour: 600.0)", "orders: (per_hour: 650.0)"),
        ("pallets: 120", "pallets: 90"),
        ("speed: 1.25, pitch", "speed: 1.6, pitch"),
        (
            "storage: (process_s: 10.0, buffer: 4",
            "storage: (process_s: 8.0, buffer: 6",
        ),
        ("arrivals_per_hour: 240.0", "arrivals_per_hour: 300.0"),
        ("(name: \"S1\", at: 15.0", "(name: \"S1\", at: 20.0"),
    ];
    let fresh = new_checkpoint(&ring4);
    assert!(fresh.meta.skeleton.is_some());
    // The shipped ring4 actors predate the skeleton: they serve variants
    // that keep the layout's name.
    let shipped = PolicySpec::parse("marl", &ring4).unwrap();
    assert!(shipped.name().starts_with("scorer("), "{}", shipped.name());
    for (from, to) in variants {
        let v = ring4_with(from, to);
        assert_ne!(v.layout_hash, ring4.layout_hash);
        fresh
            .check_plant(&v)
            .unwrap_or_else(|e| panic!("{to}: {e}"));
        shipped
            .check_plant(&v)
            .unwrap_or_else(|e| panic!("{to}: {e}"));
    }
    // Renamed, with the same points: a new file still serves it.
    let renamed = ring4_with("name: \"ring4\"", "name: \"my_ring\"");
    fresh.check_plant(&renamed).unwrap();
}

#[test]
fn a_refusal_says_which_points_or_junctions_differ() {
    let ring4 = plant_of(RING4);
    let fresh = new_checkpoint(&ring4);
    let more = ring4_with(
        "(name: \"S3\", at: 30.0, kind: Storage),",
        "(name: \"S3\", at: 30.0, kind: Storage),\n            (name: \"S9\", at: 38.0, kind: Storage),",
    );
    let e = fresh.check_plant(&more).unwrap_err().to_string();
    assert!(e.contains("new in the plant: S9"), "{e}");
    assert!(
        e.contains("storages: the checkpoint's 6, the plant's 7"),
        "{e}"
    );
    let renamed = ring4_with("\"S2\"", "\"S2b\"");
    let e = fresh.check_plant(&renamed).unwrap_err().to_string();
    assert!(
        e.contains("not in the plant: S2") && e.contains("new in the plant: S2b"),
        "{e}"
    );
    // A file without a skeleton refuses another layout, as before.
    let shipped = PolicySpec::parse("marl", &ring4).unwrap();
    let other = Plant::load(std::path::Path::new("layouts/family_ring3a.ron")).unwrap();
    let e = shipped.check_plant(&other).unwrap_err().to_string();
    assert!(e.contains("ring4") && e.contains("family_ring3a"), "{e}");
}

#[test]
fn a_demand_sweep_runs_the_shipped_checkpoint_on_every_point() {
    let base = Layout::from_str_checked(RING4, "ring4.ron").unwrap();
    let grid = Grid::parse(&["demand_scale=0.8,1.0,1.2".to_string()], &base).unwrap();
    let ring4 = plant_of(RING4);
    let c = contenders(
        &["high".to_string(), "marl".to_string()],
        "rule",
        &ring4,
        Default::default(),
    )
    .unwrap()
    .0;
    let s = seeds(100, 2);
    let plan = Plan {
        contenders: &c,
        seeds: &s,
        baseline: 0,
        reference: None,
        log: &mhs_des::resume::Cells::none(),
    };
    let sweep = run_sweep(&base, "ring4", &grid, plan, &ProgressBar::hidden()).unwrap();
    assert_eq!(sweep.points.len(), 3);
}

#[test]
fn the_cli_sweeps_demand_with_the_learned_policy() {
    let out = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args([
            "sweep",
            "--layout",
            "layouts/ring4.ron",
            "--set",
            "demand_scale=0.8,1.2",
            "--policies",
            "high,marl",
            "--seeds",
            "2",
            "--hours",
            "0.1",
            "--quiet",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
}
