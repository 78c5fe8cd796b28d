//! `train --family`: one generalist learned over several plants; it is
//! deterministic for a seed whatever the thread count, learns on plants
//! with room, resumes to the same bytes, and serves plants it never saw.

use mhs_des::learn::episodes::Episodes;
use mhs_des::learn::search::config::SearchRecipe;
use mhs_des::learn::search::family::{learn_family, Member};
use mhs_des::learn::search::model::ScorerModel;
use mhs_des::learn::search::{Journal, Learned};
use mhs_des::model::plant::Plant;
use mhs_des::registry::PolicySpec;
use mhs_des::sim::episode::run_episode;
use std::process::Command;
use std::sync::Arc;

fn load(name: &str) -> Arc<Plant> {
    Arc::new(Plant::load(std::path::Path::new(&format!("layouts/{name}.ron"))).unwrap())
}

fn family() -> Vec<Member> {
    ["ring4", "family_ring3a"]
        .into_iter()
        .map(|n| Member::new(load(n)).unwrap())
        .collect()
}

/// A small budget: a few hundred half-hour episodes per plant.
fn small() -> SearchRecipe {
    SearchRecipe {
        hidden: 4,
        warm_iters: 6,
        fine_iters: 2,
        population: 12,
        elite: 3,
        train_seeds: 4,
        select_seeds: 8,
        test_seeds: 16,
        ..SearchRecipe::default()
    }
}

fn run(members: &[Member], cfg: &SearchRecipe, threads: usize) -> Learned {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        learn_family(
            members,
            cfg,
            Episodes::local(&|| {}),
            &mut |_| {},
            Journal::default(),
        )
    })
    .unwrap()
}

#[test]
fn a_generalist_learns_is_deterministic_and_serves_a_plant_it_never_saw() {
    let members = family();
    let cfg = small();
    let a = run(&members, &cfg, 1);
    let b = run(&members, &cfg, 2);
    let bytes = a.model.to_bytes().unwrap();
    assert_eq!(
        bytes,
        b.model.to_bytes().unwrap(),
        "thread count changed the bytes"
    );
    // It learned: the kept actors are a searched candidate, well above the
    // start (High's spirit with no junction threshold) on the selection seeds.
    let r = &a.model.meta.record;
    let score = |n: &str| r.selection_means.iter().find(|(k, _)| k == n).unwrap().1;
    assert_ne!(r.selected, "start");
    assert!(score(&r.selected) > score("start") + 1.0, "{r:?}");
    assert_eq!(r.held_out.len(), members.len());
    // One checkpoint for any plant: saved, read back, served on a plant of
    // other sizes it never saw.
    let m = ScorerModel::from_bytes(&bytes, "general.safetensors").unwrap();
    assert!(m.is_general());
    // It reads the plants' static facts, and they were searched.
    assert!(m.meta.shape.facts);
    assert_eq!(m.weights, a.model.weights);
    assert!(m.weights.tensors[10..].iter().flatten().any(|&w| w != 0.0));
    let other = load("holdout_chain4a");
    assert_ne!(other.storages.len(), members[0].plant.storages.len());
    let t = tempfile::tempdir().unwrap();
    let f = t.path().join("general.safetensors");
    std::fs::write(&f, &bytes).unwrap();
    let spec = PolicySpec::parse(f.to_str().unwrap(), &other).unwrap();
    spec.check_plant(&other).unwrap();
    let mut i = m.policy(&other).unwrap();
    let mut j = i.clone();
    assert!(run_episode(&other, 3, &mut i, &mut j).throughput > 0);
}

#[test]
fn the_cli_trains_a_family_and_a_resume_ends_in_the_same_bytes() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("g.safetensors");
    let args = |out: &std::path::Path| {
        vec![
            "train".to_string(),
            "--family".into(),
            "layouts/ring4.ron,layouts/family_ring3a.ron".into(),
            "--out".into(),
            out.display().to_string(),
            "--warm-iters".into(),
            "2".into(),
            "--fine-iters".into(),
            "1".into(),
            "--population".into(),
            "4".into(),
            "--elite".into(),
            "2".into(),
            "--train-seeds".into(),
            "2".into(),
            "--test-seeds".into(),
            "4".into(),
            "--eval-seeds".into(),
            "2".into(),
            "--quiet".into(),
        ]
    };
    let mhs = |a: &[String]| {
        let o = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
            .args(a)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o
    };
    mhs(&args(&out));
    let whole = std::fs::read(&out).unwrap();
    // Cut the log after its header and first iteration, then resume.
    let log = out.with_extension("progress.jsonl");
    let text = std::fs::read_to_string(&log).unwrap();
    let kept: Vec<&str> = text.lines().take(2).collect();
    std::fs::write(&log, kept.join("\n") + "\n").unwrap();
    let mut again = args(&out);
    again.push("--resume".into());
    let o = mhs(&again);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("resuming after 1 finished iterations"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        whole,
        "a resumed family run ended elsewhere"
    );
    // A family is refused beside --layout, by clap.
    let o = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args([
            "train",
            "--family",
            "layouts",
            "--layout",
            "layouts/ring4.ron",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    // Two plants of one name are refused, naming both files.
    let o = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args([
            "train",
            "--family",
            "layouts/ring4.ron,layouts/ring4.ron",
            "--quiet",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("two plants named \"ring4\""), "{err}");
}

#[test]
fn a_search_starts_from_the_generalist_with_init() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("ft.safetensors");
    let run = |extra: &[&str]| {
        let mut a = vec![
            "train",
            "--layout",
            "layouts/holdout_ring4a.ron",
            "--out",
            out.to_str().unwrap(),
            "--warm-iters",
            "1",
            "--fine-iters",
            "1",
            "--population",
            "4",
            "--elite",
            "2",
            "--train-seeds",
            "2",
            "--test-seeds",
            "4",
            "--eval-seeds",
            "4",
            "--quiet",
        ];
        a.extend_from_slice(extra);
        Command::new(env!("CARGO_BIN_EXE_mhs-des"))
            .args(&a)
            .output()
            .unwrap()
    };
    let o = run(&["--init", "general"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = ScorerModel::load(&out).unwrap();
    assert_eq!(m.meta.config.init.as_deref(), Some("general"));
    assert!(!m.is_general(), "a fine-tune is a per-plant checkpoint");
    // The selection compares against the generalist itself: `start`.
    assert_eq!(m.meta.record.selection_means[0].0, "start");
    let info = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args(["checkpoint", "info", out.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(text.contains("--init general"), "{text}");
    // Another residual width than the generalist's is refused, saying so.
    let o = run(&["--init", "general", "--scorer-hidden", "3"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--scorer-hidden"),
        "{err}"
    );
    // MAPPO starts from --warm.
    let o = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args(["train", "--recipe", "mappo", "--init", "general", "--quiet"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("--warm"));
}
