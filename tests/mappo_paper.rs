//! The paper's configurations on the MAPPO recipe's machinery: an
//! assistant on each learning agent's odd decisions (never trained on), the
//! incoming agents learning alone, separate critics, actors from scratch,
//! and MARL* (a first run's checkpoint as the assistant).

use mhs_des::decision::AgentClass;
use mhs_des::learn::mappo::checkpoint::MappoModel;
use mhs_des::learn::mappo::nets::FastActors;
use mhs_des::learn::mappo::rollout::{collect, evaluate, Assistant, Play};
use mhs_des::learn::mappo::train::{sizes_of, train, Outcome};
use mhs_des::learn::mappo::{Learn, MappoConfig, Warm};
use mhs_des::learn::net::CriticDesign;
use mhs_des::model::plant::Plant;
use mhs_des::policy::Heuristic;
use mhs_des::registry::{Options, PolicySpec};
use std::path::Path;
use std::sync::Arc;

fn plant(name: &str) -> Arc<Plant> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("layouts")
        .join(name);
    Arc::new(Plant::load(&p).unwrap())
}

fn tiny() -> MappoConfig {
    MappoConfig {
        updates: 2,
        episodes_per_update: 2,
        select_every: 1,
        select_seeds: 2,
        critic_warmup_epochs: 2,
        ..MappoConfig::default()
    }
}

fn run(p: &Arc<Plant>, cfg: &MappoConfig, threads: usize) -> Outcome {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| train(p, cfg, None, &|| {}, &mut ()))
        .unwrap()
}

/// In an assisted episode every agent's decisions alternate actor,
/// assistant, actor, ...; the assistant's are recorded as not the actor's
/// (so PPO does not train on them), and where only the incoming agents
/// learn, no junction decision is the actor's.
#[test]
fn assisted_episodes_alternate_and_mark_whose_decision_it_was() {
    let p = plant("ring4.ron");
    let cfg = tiny();
    let (actors, _) = sizes_of(&p, &cfg).init(cfg.seed);
    let fast = Arc::new(FastActors::new(&actors).unwrap());
    let high = Heuristic::parse("high", &*p).unwrap();
    let play = Play {
        warm: Warm::None,
        learn: Learn::Incoming,
        assist: Some(Assistant::Heuristic(high)),
    };
    let rec = collect(&p, &fast, &play, 7).unwrap();
    let inc = &rec.incoming;
    assert!(inc.len() > 20, "{} incoming decisions", inc.len());
    let mut seen = std::collections::BTreeMap::<u32, usize>::new();
    for (&local, &own) in inc.locals.iter().zip(&inc.own) {
        let k = seen.entry(local).or_default();
        assert_eq!(own, k.is_multiple_of(2), "agent {local}'s decision {k}");
        *k += 1;
    }
    let jun = &rec.junction;
    assert!(!jun.is_empty() && jun.own.iter().all(|&o| !o));
    // The junctions followed the junction rule: its decisions replayed.
    assert_eq!(jun.own.len(), jun.actions.len());
}

/// A class that does not learn keeps its start weights through training
/// (no gradient reaches it: none of its decisions are its actor's), and the
/// class that learns moves.
#[test]
fn only_the_actors_own_decisions_are_trained_on() {
    let p = plant("ring4.ron");
    let cfg = MappoConfig {
        warm: "none".into(),
        assist: "high".into(),
        learn: Learn::Incoming,
        ..tiny()
    };
    let o = run(&p, &cfg, 2);
    let (start, _) = sizes_of(&p, &cfg).init(cfg.seed);
    let moved = |prefix: &str| {
        start
            .iter()
            .filter(|(n, _)| n.starts_with(prefix))
            .any(|(n, v)| o.state.actors[n] != *v)
    };
    assert!(!moved("junction."), "the junction actor was trained");
    assert!(moved("incoming."), "the incoming actor did not move");
}

/// Separate critics are one network per class in the checkpoint, which
/// round-trips; the run is deterministic whatever the thread count.
#[test]
fn separate_critics_round_trip_and_are_deterministic() {
    let p = plant("ring4.ron");
    let cfg = MappoConfig {
        critic: CriticDesign::Separate,
        ..tiny()
    };
    let a = run(&p, &cfg, 1);
    let b = run(&p, &cfg, 2);
    assert_eq!(a.state, b.state);
    let names: Vec<&String> = a.state.critic.keys().collect();
    assert!(
        names.iter().any(|n| n.starts_with("critic.incoming.")),
        "{names:?}"
    );
    assert!(
        names.iter().any(|n| n.starts_with("critic.junction.")),
        "{names:?}"
    );
    let joint = run(&p, &tiny(), 2);
    assert_ne!(joint.state.actors, a.state.actors);
    let m = a.checkpoint(&p, &cfg, Vec::new()).unwrap();
    let bytes = m.to_bytes().unwrap();
    let back = MappoModel::from_bytes(&bytes, "x").unwrap();
    assert_eq!(back.critic, m.critic);
    assert_eq!(back.meta.config, cfg);
}

/// MARL*: a first run's checkpoint assists a second. Served assisted
/// (`eval --assist`), a checkpoint plays with its assistant; one trained
/// without an assistant plays the same assisted or not.
#[test]
fn a_checkpoint_assists_marl_star_and_assisted_evaluation_uses_it() {
    let p = plant("ring4.ron");
    let d = tempfile::tempdir().unwrap();
    let first_cfg = MappoConfig {
        assist: "high".into(),
        ..tiny()
    };
    let first = run(&p, &first_cfg, 2)
        .checkpoint(&p, &first_cfg, Vec::new())
        .unwrap();
    let f = d.path().join("first.safetensors");
    first.save(&f).unwrap();
    let star_cfg = MappoConfig {
        assist: f.display().to_string(),
        critic: CriticDesign::Separate,
        ..tiny()
    };
    let star = run(&p, &star_cfg, 2);
    assert_eq!(star.state.update, 2);
    let seeds: Vec<u64> = (0..4).collect();
    // `first` served through the registry, as `eval` serves it.
    let eval_first = |assist: bool| -> Vec<u64> {
        let spec = PolicySpec::parse(&f.display().to_string(), &p)
            .unwrap()
            .with(Options {
                assist,
                ..Options::default()
            });
        seeds
            .iter()
            .map(|&s| {
                let mut inc = spec.build(&p, AgentClass::Incoming).unwrap();
                let mut jun = spec.build(&p, AgentClass::Junction).unwrap();
                mhs_des::sim::episode::run_episode(&p, s, &mut *inc, &mut *jun).throughput
            })
            .collect()
    };
    // `first` was assisted by High: assisted and not, it plays differently.
    assert_ne!(eval_first(true), eval_first(false));
    // A checkpoint without an assistant: the same either way.
    let plain = run(&p, &tiny(), 2)
        .checkpoint(&p, &tiny(), Vec::new())
        .unwrap();
    let play = plain.play(&p).unwrap();
    let fast = Arc::new(FastActors::new(&plain.actors).unwrap());
    let a = evaluate(&p, &fast, &play, (false, true), &seeds, &|| {}).unwrap();
    let b = evaluate(&p, &fast, &play, (false, false), &seeds, &|| {}).unwrap();
    assert_eq!(a, b);
    // A word that is no assistant is a clear error before any episode.
    let bad = MappoConfig {
        assist: "nonsense".into(),
        ..tiny()
    };
    let e = train(&p, &bad, None, &|| {}, &mut ())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--ppo-assist nonsense"), "{e}");
}
