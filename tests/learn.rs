//! `train`'s default recipe (`learn::search`): it learns where a plant has
//! room, it is deterministic for a seed whatever the thread count, and its
//! checkpoints serve as policies.

use mhs_des::cli::{main_with, Cli};
use mhs_des::learn::episodes::Episodes;
use mhs_des::learn::search::config::SearchRecipe;
use mhs_des::learn::search::model::ScorerModel;
use mhs_des::learn::search::{learn_with, Baselines, Journal, Learned};
use mhs_des::model::plant::Plant;
use mhs_des::registry::PolicySpec;
use std::sync::Arc;

fn ring4() -> Arc<Plant> {
    Arc::new(Plant::load(std::path::Path::new("layouts/ring4.ron")).unwrap())
}

/// A small budget: a few hundred half-hour ring4 episodes.
fn small() -> SearchRecipe {
    SearchRecipe {
        hidden: 4,
        warm_iters: 6,
        fine_iters: 2,
        population: 12,
        elite: 3,
        train_seeds: 6,
        select_seeds: 12,
        test_seeds: 20,
        ..SearchRecipe::default()
    }
}

fn run(plant: &Arc<Plant>, cfg: &SearchRecipe) -> Learned {
    let base = Baselines::for_plant(plant).unwrap();
    learn_with(
        plant,
        cfg,
        base,
        Episodes::local(&|| {}),
        &mut |_| {},
        Journal::default(),
    )
    .unwrap()
}

#[test]
fn the_recipe_takes_room_on_a_plant_that_has_it() {
    // ring4 leaves room above tuned High (docs/headroom.md): a small search
    // must beat both its own start and tuned High on seeds it never saw.
    let l = run(&ring4(), &small());
    let r = &l.model.meta.record;
    let means: std::collections::HashMap<_, _> = r.selection_means.iter().cloned().collect();
    let kept = means[r.selected.as_str()];
    assert!(kept > means["start"], "{:?}", r.selection_means);
    let high = &r.held_out[0];
    assert_eq!(high.against, "high");
    assert!(
        high.paired_pct > 1.0 && high.wins > high.losses,
        "held-out vs tuned High: {high:?}"
    );
    assert_eq!(l.history.len(), 8);
    // Only candidates the search scored can be kept: the best so far never falls.
    assert!(l
        .history
        .windows(2)
        .all(|w| w[1].best_so_far >= w[0].best_so_far));
}

#[test]
fn the_same_seed_gives_the_same_checkpoint_on_any_thread_count() {
    let plant = ring4();
    let cfg = SearchRecipe {
        warm_iters: 2,
        fine_iters: 2,
        population: 6,
        elite: 2,
        train_seeds: 3,
        select_seeds: 3,
        test_seeds: 3,
        ..small()
    };
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let a = pool(1).install(|| run(&plant, &cfg));
    let b = pool(2).install(|| run(&plant, &cfg));
    assert_eq!(a.model.to_bytes().unwrap(), b.model.to_bytes().unwrap());
    let c = run(
        &plant,
        &SearchRecipe {
            seed: 7,
            ..cfg.clone()
        },
    );
    assert_ne!(a.model.weights, c.model.weights, "the seed is not ignored");
}

#[test]
fn train_writes_a_checkpoint_that_runs_and_tells_its_recipe() {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("r.safetensors");
    let cli = |args: &[&str]| -> anyhow::Result<()> {
        use clap::Parser;
        let mut v = vec!["mhs-des"];
        v.extend_from_slice(args);
        main_with(Cli::try_parse_from(v)?)
    };
    let cks = ck.to_str().unwrap();
    #[rustfmt::skip]
    cli(&[
        "train", "--layout", "layouts/ring4.ron", "--warm-iters", "2", "--fine-iters", "1",
        "--population", "4", "--elite", "2", "--train-seeds", "2", "--eval-seeds", "2",
        "--test-seeds", "2", "--quiet", "--out", cks,
    ])
    .unwrap();
    for f in ["r.csv", "r.svg"] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    let svg = std::fs::read_to_string(dir.path().join("r.svg")).unwrap();
    assert!(
        svg.starts_with("<?xml") && !svg.contains("fill=\"none\" fill="),
        "an attribute given twice makes the SVG invalid XML"
    );
    let csv = std::fs::read_to_string(dir.path().join("r.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3, "{csv}");
    let m = ScorerModel::load(&ck).unwrap();
    assert_eq!(m.meta.recipe, "search");
    assert_eq!(m.meta.config.population, 4);
    assert_eq!(m.meta.record.held_out.len(), 2);
    // It serves ring4 through the registry, and nothing else.
    let plant = ring4();
    let spec = PolicySpec::parse(cks, &plant).unwrap();
    assert!(spec.has_junction_actors() && spec.is_checkpoint());
    spec.check_plant(&plant).unwrap();
    assert!(spec.check_plant(&Plant::three_loop()).is_err());
    cli(&["run", "--layout", "layouts/ring4.ron", "--policy", cks]).unwrap();
    // The other recipe's flags are refused by clap, by name.
    let refused = |args: &[&str], says: &str| {
        let e = cli(args).unwrap_err();
        let kind = e.downcast_ref::<clap::Error>().map(|c| c.kind());
        assert_eq!(kind, Some(clap::error::ErrorKind::ArgumentConflict), "{e}");
        assert!(e.to_string().contains(says), "{e}");
    };
    refused(
        &["train", "--episodes", "5", "--out", cks],
        "--episodes belongs to --recipe paper",
    );
    #[rustfmt::skip]
    refused(
        &["train", "--recipe", "paper", "--population", "5", "--out", cks],
        "--population belongs to --recipe search",
    );
}

/// The plants that ship their own default-recipe checkpoint.
const SHIPPED: [&str; 8] = [
    "three_loop",
    "paper",
    "ring4",
    "family_ring3a",
    "family_ring5a",
    "family_chain5a",
    "holdout_chain4a",
    "holdout_ring4a",
];

#[test]
fn marl_serves_the_plants_own_checkpoint_and_its_record_reproduces() {
    use mhs_des::policy::Heuristic;
    use mhs_des::sim::episode::run_episode;
    use rayon::prelude::*;
    for name in SHIPPED {
        let plant =
            Arc::new(Plant::load(std::path::Path::new(&format!("layouts/{name}.ron"))).unwrap());
        let spec = PolicySpec::parse("marl", &plant).unwrap();
        let Some(m) = spec.trained_as::<mhs_des::learn::search::model::ScorerModel>() else {
            panic!("{name}: `marl` is not its own checkpoint");
        };
        let rec = &m.meta.record.held_out[0];
        assert_eq!(
            (rec.against.as_str(), rec.seeds, rec.seed_base),
            ("high", 150, 0)
        );
        if name == "paper" || name == "three_loop" {
            // An hour-long plant: the record's first 10 seeds are enough.
            continue;
        }
        let high = Heuristic::parse("high", name).unwrap();
        let seeds: Vec<u64> = (0..150).collect();
        let (mine, base): (Vec<u64>, Vec<u64>) = seeds
            .par_iter()
            .map(|&s| {
                let mut a = m.policy(&plant).unwrap();
                let mut b = a.clone();
                let x = run_episode(&plant, s, &mut a, &mut b).throughput;
                let (mut h, mut j) = (high, Heuristic::JunctionRule);
                (x, run_episode(&plant, s, &mut h, &mut j).throughput)
            })
            .unzip();
        let mean = |v: &[u64]| v.iter().sum::<u64>() as f64 / v.len() as f64;
        assert_eq!(mean(&mine), rec.mean, "{name}");
        assert_eq!(mean(&base), rec.base_mean, "{name}");
        // The plants with room: at least the paper's +3.5 % over tuned High.
        if !["ring4", "three_loop", "paper"].contains(&name) {
            assert!(rec.paired_pct > 3.5 && rec.losses == 0, "{name}: {rec:?}");
        }
    }
    // The MAPPO checkpoint of three_loop is still there by its file name.
    let three = Plant::three_loop();
    assert!(PolicySpec::parse("policies/marl.safetensors", &three)
        .unwrap()
        .trained_as::<mhs_des::learn::serve::MarlSpec>()
        .is_some());
}

#[test]
fn policy_words_are_forgiving_and_their_errors_helpful() {
    let plant = Plant::three_loop();
    let e = |w: &str| PolicySpec::parse(w, &plant).unwrap_err().to_string();
    assert!(e("hihg").contains("did you mean high?"), "{}", e("hihg"));
    assert!(
        e("nope").contains("unknown policy \"nope\""),
        "{}",
        e("nope")
    );
    assert!(!e("nope").contains("did you mean"), "{}", e("nope"));
    let m = e("policies/nothere.ron");
    assert!(
        m.contains("no such policy file \"policies/nothere.ron\""),
        "{m}"
    );
    // A space after a comma in --policies is not part of the word.
    assert_eq!(
        PolicySpec::parse(" medium", &plant).unwrap().name(),
        PolicySpec::parse("medium", &plant).unwrap().name()
    );
}

#[test]
fn a_killed_search_resumes_to_the_same_checkpoint_bytes() {
    use clap::Parser;
    let dir = tempfile::tempdir().unwrap();
    let cli = |args: &[&str]| {
        let mut v = vec!["mhs-des"];
        v.extend_from_slice(args);
        main_with(Cli::try_parse_from(v).unwrap())
    };
    let ck = dir.path().join("k.safetensors");
    let cks = ck.to_str().unwrap();
    #[rustfmt::skip]
    let args = |extra: &[&'static str]| -> Vec<String> {
        let mut v: Vec<String> = [
            "train", "--layout", "layouts/ring4.ron", "--warm-iters", "3", "--fine-iters", "2",
            "--population", "4", "--elite", "2", "--train-seeds", "2", "--eval-seeds", "2",
            "--test-seeds", "2", "--scorer-hidden", "2", "--quiet", "--out", cks,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let run = |extra: &[&'static str]| {
        let a = args(extra);
        cli(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>())
    };
    run(&[]).unwrap();
    let whole = std::fs::read(&ck).unwrap();
    let log_path = dir.path().join("k.progress.jsonl");
    let log = std::fs::read_to_string(&log_path).unwrap();
    let lines: Vec<&str> = log.lines().collect();
    assert_eq!(lines.len(), 1 + 5, "a header and one line per iteration");
    // What a kill leaves: the header and the first k iterations, perhaps a
    // torn line after them.
    for (k, torn) in [(0, false), (1, true), (3, false), (4, true), (5, false)] {
        let mut text = lines[..=k].join("\n") + "\n";
        if torn {
            text.push_str(&lines[k + 1][..20]);
        }
        std::fs::write(&log_path, text).unwrap();
        std::fs::remove_file(&ck).unwrap();
        run(&["--resume"]).unwrap();
        assert_eq!(
            std::fs::read(&ck).unwrap(),
            whole,
            "resumed after {k} iterations"
        );
        assert_eq!(
            std::fs::read_to_string(&log_path).unwrap(),
            log,
            "after {k}"
        );
    }
    // Other arguments are refused, by name.
    let e = cli(&[
        "train",
        "--layout",
        "layouts/ring4.ron",
        "--resume",
        "--quiet",
        "--out",
        cks,
    ])
    .unwrap_err();
    assert!(
        e.to_string().contains("warm_iters (3 there, 30 here)"),
        "{e}"
    );
}

#[cfg(unix)]
#[test]
fn sigkill_at_seeded_moments_then_resume_gives_the_same_bytes() {
    use std::process::{Command, Stdio};
    let exe = env!("CARGO_BIN_EXE_mhs-des");
    let dir = tempfile::tempdir().unwrap();
    #[rustfmt::skip]
    let cmd = |out: &std::path::Path, resume: bool| {
        let mut c = Command::new(exe);
        c.args([
            "train", "--layout", "layouts/ring4.ron", "--warm-iters", "6", "--fine-iters", "4",
            "--population", "8", "--elite", "2", "--train-seeds", "4", "--eval-seeds", "4",
            "--test-seeds", "4", "--scorer-hidden", "2", "--threads", "1", "--quiet", "--out",
        ])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
        if resume {
            c.arg("--resume");
        }
        c
    };
    let whole = dir.path().join("whole.safetensors");
    let t0 = std::time::Instant::now();
    assert!(cmd(&whole, false).status().unwrap().success());
    let span = t0.elapsed().as_micros() as u64;
    let want = std::fs::read(&whole).unwrap();
    // Five kill moments from a fixed-seed generator, over the run's length.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    for i in 0..5 {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let at = (x >> 33) % span.max(1);
        let out = dir.path().join(format!("k{i}.safetensors"));
        let mut child = cmd(&out, false).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_micros(at));
        let _ = child.kill(); // SIGKILL; it may have finished already
        let _ = child.wait();
        assert!(cmd(&out, true).status().unwrap().success(), "resume {i}");
        assert_eq!(std::fs::read(&out).unwrap(), want, "killed at {at} us");
    }
}
