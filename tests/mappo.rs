//! The MAPPO recipe (`train --recipe mappo`): it learns where a plant
//! leaves room, it is deterministic, and its checkpoints round-trip; the
//! paper's configurations on its machinery.

use mhs_des::decision::AgentClass;
use mhs_des::learn::mappo::arms::{arm_configs, train_arms};
use mhs_des::learn::mappo::checkpoint::MappoModel;
use mhs_des::learn::mappo::nets::FastActors;
use mhs_des::learn::mappo::rollout::{collect, evaluate, Assistant, Play};
use mhs_des::learn::mappo::state;
use mhs_des::learn::mappo::train::{
    sizes_of, train, CurveRow, Outcome, Serve, State, Timing, Watch,
};
use mhs_des::learn::mappo::{Learn, MappoConfig, MappoError, Warm};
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

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(f)
}

fn run(plant: &Arc<Plant>, cfg: &MappoConfig, threads: usize) -> Outcome {
    in_pool(threads, || train(plant, cfg, None, &|| {}, &mut ())).unwrap()
}

fn tiny() -> MappoConfig {
    MappoConfig {
        updates: 2,
        episodes_per_update: 2,
        select_every: 1,
        select_seeds: 2,
        critic_warmup_epochs: 2,
        min_decisions: 0,
        ..MappoConfig::default()
    }
}

/// On holdout_chain4a, where the search recipe finds +18 % over tuned
/// High, a short MAPPO run (25 updates, a sixth of the recipe) must end 3 %
/// above its warm start (the better tuned heuristic, greedy) on the
/// selection seeds: the kept candidate is a trained one. Fails when PPO
/// does not learn (every candidate at or below the start; measured: +11 %).
#[test]
fn mappo_beats_its_warm_start_on_a_plant_with_room() {
    let p = plant("holdout_chain4a.ron");
    let cfg = MappoConfig {
        updates: 25,
        select_every: 25,
        select_seeds: 10,
        min_decisions: 0,
        ..MappoConfig::default()
    };
    let o = run(&p, &cfg, 2);
    let st = &o.state;
    let start = st.candidates[0].mean;
    assert!(
        st.kept.update > 0 && st.kept.mean > start * 1.03,
        "kept {:?}, warm start {start}: {:?}",
        st.kept,
        st.candidates
    );
}

#[test]
fn mappo_is_deterministic_for_a_seed_whatever_the_threads() {
    let p = plant("ring4.ron");
    let a = run(&p, &tiny(), 1);
    let b = run(&p, &tiny(), 2);
    assert_eq!(a.state, b.state);
    let c = run(&p, &MappoConfig { seed: 1, ..tiny() }, 2);
    assert_ne!(a.state.actors, c.state.actors);
}

/// Stops a run after `.0` updates, keeping its last state.
struct StopAfter(usize, Option<State>);

impl Watch for StopAfter {
    fn update(&mut self, _: &CurveRow, _: &Timing, st: &State) {
        self.1 = Some(st.clone());
    }
    fn stop(&self) -> bool {
        self.1.as_ref().is_some_and(|s| s.update >= self.0)
    }
}

/// A run stopped after its first update and continued from the saved
/// state (through the file) ends where an uninterrupted run does.
#[test]
fn a_resumed_mappo_run_is_the_uninterrupted_one() {
    let p = plant("ring4.ron");
    let cfg = MappoConfig {
        updates: 3,
        ..tiny()
    };
    let whole = run(&p, &cfg, 2);
    let mut w = StopAfter(1, None);
    let e = train(&p, &cfg, None, &|| {}, &mut w).err().unwrap();
    assert!(matches!(e, MappoError::Stopped(1)), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("x.progress.safetensors");
    state::save(&file, &w.1.unwrap(), &p, &cfg).unwrap();
    let back = state::load(&file, &p, &cfg).unwrap();
    let rest = train(&p, &cfg, Some(back), &|| {}, &mut ()).unwrap();
    assert_eq!(rest.state, whole.state);
    // Another configuration is refused, naming what differs.
    let other = MappoConfig { updates: 4, ..cfg };
    let e = state::load(&file, &p, &other).unwrap_err().to_string();
    assert!(e.contains("updates 3 (now 4)"), "{e}");
}

/// `min_decisions`: a run whose first update's decisions leave `updates`
/// updates short of it trains as many as it needs, bit for bit the run
/// told that many, and a run resumed after its first update still knows
/// how many.
#[test]
fn min_decisions_stretches_the_updates_to_the_experience_asked_for() {
    let p = plant("ring4.ron");
    let two = run(&p, &tiny(), 2);
    let first: usize = two.state.curve[0].stats.decisions.iter().sum();
    let stretched = MappoConfig {
        min_decisions: 3 * first as u64 - 1,
        ..tiny()
    };
    assert_eq!(stretched.updates_for(first), 3);
    let enough = MappoConfig {
        min_decisions: 2 * first as u64,
        ..tiny()
    };
    assert_eq!(enough.updates_for(first), 2);
    let three = MappoConfig {
        updates: 3,
        ..tiny()
    };
    let (a, b) = (run(&p, &stretched, 2), run(&p, &three, 2));
    assert_eq!(a.state.update, 3);
    assert_eq!(
        (&a.state.actors, &a.state.curve),
        (&b.state.actors, &b.state.curve)
    );
    let mut w = StopAfter(1, None);
    let e = train(&p, &stretched, None, &|| {}, &mut w).err().unwrap();
    assert!(matches!(e, MappoError::Stopped(1)), "{e}");
    let rest = train(&p, &stretched, w.1, &|| {}, &mut ()).unwrap();
    assert_eq!(rest.state, a.state);
}

#[test]
fn a_mappo_checkpoint_round_trips_and_refuses_damage() {
    let p = plant("ring4.ron");
    let o = run(&p, &tiny(), 2);
    let m = o.checkpoint(&p, &tiny(), Vec::new()).unwrap();
    let bytes = m.to_bytes().unwrap();
    let back = MappoModel::from_bytes(&bytes, "x").unwrap();
    assert_eq!(back.actors, m.actors);
    assert_eq!(back.meta.record, m.meta.record);
    assert_eq!(back.to_bytes().unwrap(), bytes);
    // One weight byte flipped: the checksum refuses it.
    let mut bad = bytes.clone();
    let n = bad.len();
    bad[n - 3] ^= 0x40;
    let e = MappoModel::from_bytes(&bad, "x").unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
    // Another plant is refused, naming both.
    let other = plant("three_loop.ron");
    let e = back.check_plant(&other).unwrap_err().to_string();
    assert!(e.contains("ring4") && e.contains("three_loop"), "{e}");
}

const EXE: &str = env!("CARGO_BIN_EXE_mhs-des");

fn mhs(args: &[&str], envs: &[(&str, &str)]) -> std::process::Output {
    let out = std::process::Command::new(EXE)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .envs(envs.iter().copied())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `train --recipe mappo` writes a checkpoint that `checkpoint info`
/// explains and reproduces, that `eval` serves, and whose bytes do not
/// depend on how many threads candle's kernels use.
#[test]
fn the_mappo_recipe_from_the_command_line() {
    let d = tempfile::tempdir().unwrap();
    let file = |n: &str| d.path().join(n).display().to_string();
    let train = |out: &str, candle: &str| {
        mhs(
            &[
                "train",
                "--recipe",
                "mappo",
                "--layout",
                "layouts/ring4.ron",
                "--updates",
                "2",
                "--episodes-per-update",
                "2",
                "--eval-seeds",
                "2",
                "--held-out-seeds",
                "3",
                "--quiet",
                "--out",
                out,
            ],
            &[("CANDLE_NUM_THREADS", candle)],
        )
    };
    let out = train(&file("a.safetensors"), "1");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("held-out vs tuned high"), "{text}");
    train(&file("b.safetensors"), "2");
    let (a, b) = (
        std::fs::read(file("a.safetensors")).unwrap(),
        std::fs::read(file("b.safetensors")).unwrap(),
    );
    assert!(a == b, "candle's thread count changed the checkpoint");
    for f in ["a.csv", "a.svg"] {
        assert!(d.path().join(f).exists(), "{f}");
    }
    let info = mhs(&["checkpoint", "info", &file("a.safetensors")], &[]);
    let info = String::from_utf8_lossy(&info.stdout);
    for want in [
        "mhs-des-mappo/1",
        "warm start",
        "served",
        "held-out vs high",
        "mhs-des train --recipe mappo --updates 2 --episodes-per-update 2 --eval-seeds 2 --held-out-seeds 3",
    ] {
        assert!(info.contains(want), "{want}: {info}");
    }
    let e = mhs(
        &[
            "eval",
            "--layout",
            "layouts/ring4.ron",
            "--policies",
            &format!("high,{}", file("a.safetensors")),
            "--seeds",
            "3",
            "--quiet",
        ],
        &[],
    );
    assert!(String::from_utf8_lossy(&e.stdout).contains("a.safetensors"));
    // Another recipe's flag is refused by the command line itself.
    let bad = std::process::Command::new(EXE)
        .args(["train", "--recipe", "mappo", "--episodes", "3"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--episodes belongs to --recipe paper"));
}

/// The default recipe's untrained actors, started as `warm`, greedy: their
/// throughput on each of `seeds`.
fn untrained_greedy(p: &Arc<Plant>, warm: mhs_des::learn::mappo::Warm, seeds: &[u64]) -> Vec<u64> {
    let cfg = MappoConfig::default();
    let (actors, _) = sizes_of(p, &cfg).init(cfg.seed);
    let fast = Arc::new(FastActors::new(&actors).unwrap());
    evaluate(
        p,
        &fast,
        &Play::plain(warm),
        (Serve::Greedy, false),
        seeds,
        &|| {},
    )
    .unwrap()
}

/// The untrained actors, greedy, are their warm start exactly: on every
/// seed their episode has the heuristic's throughput (High or Medium at the
/// incoming points, the junction rule at the junctions).
#[test]
fn the_untrained_actors_are_the_tuned_heuristic() {
    for (layout, word) in [("ring4.ron", "medium"), ("family_ring3a.ron", "high")] {
        let p = plant(layout);
        let h = Heuristic::parse(word, &*p).unwrap();
        let seeds: Vec<u64> = (0..4).collect();
        let got = untrained_greedy(&p, Warm::Heuristic(h), &seeds);
        let want: Vec<u64> = seeds
            .iter()
            .map(|&s| {
                let mut i = PolicySpec::parse(word, &p)
                    .unwrap()
                    .build(&p, AgentClass::Incoming)
                    .unwrap();
                let mut j = PolicySpec::parse("rule", &p)
                    .unwrap()
                    .build(&p, AgentClass::Junction)
                    .unwrap();
                mhs_des::sim::episode::run_episode(&p, s, i.as_mut(), j.as_mut()).throughput
            })
            .collect();
        assert_eq!(
            got, want,
            "{layout}: the untrained greedy actors are not {word}"
        );
    }
    // Started from the search recipe's shipped actors (`--warm FILE`),
    // they are those actors.
    let p = plant("ring4.ron");
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/ring4/marl.safetensors");
    let m = mhs_des::learn::search::model::ScorerModel::load(&file).unwrap();
    let seeds: Vec<u64> = (0..4).collect();
    let got = untrained_greedy(&p, Warm::Scorer(m.weights.clone()), &seeds);
    let want: Vec<u64> = seeds
        .iter()
        .map(|&s| {
            let mut a = m.policy(&p).unwrap();
            let mut b = m.policy(&p).unwrap();
            mhs_des::sim::episode::run_episode(&p, s, &mut a, &mut b).throughput
        })
        .collect();
    assert_eq!(
        got, want,
        "the untrained actors are not the search checkpoint's"
    );
}

/// What `env::Env` offers under `Observation::Features` and as its state
/// is exactly what the MAPPO actors and critic read at a decision (the
/// actors' rows less their MAPPO column).
#[test]
fn the_env_features_and_state_are_what_the_mappo_actors_and_critic_read() {
    use mhs_des::env::features::{NI, NJ};
    use mhs_des::env::{Env, Observation};
    use mhs_des::learn::mappo::features::{Features, FI, FJ};
    for name in ["ring4.ron", "holdout_chain4a.ron"] {
        let plant = plant(name);
        let mut env = Env::with_observation(plant.clone(), 5, Observation::Features);
        let mut feats = Features::new(&plant);
        let ns = feats.storages();
        let (mut rows, mut obs) = (vec![0.0; ns * FI], vec![0.0; env.max_obs_len()]);
        let mut paper = vec![0.0; plant.obs_len()];
        let (mut global, mut state) = (vec![0.0; feats.global_len()], vec![0.0; env.state_len()]);
        assert_eq!(global.len(), state.len());
        let mut i = 0;
        while let Some(pd) = env.pending() {
            let (a, local) = (pd.agent as usize, pd.local as usize);
            let v = env.view();
            env.observe(a, &mut obs);
            if a < plant.incoming.len() {
                assert_eq!(env.obs_len(a), ns * NI);
                feats.incoming_rows(&v, local, (i % ns) as u32, &mut rows);
                for k in 0..ns {
                    assert_eq!(rows[k * FI..k * FI + NI], obs[k * NI..(k + 1) * NI]);
                }
            } else {
                assert_eq!(env.obs_len(a), NJ);
                feats.junction_row(
                    &v,
                    local,
                    if i % 2 == 0 { 1.0 } else { -1.0 },
                    &mut rows[..FJ],
                );
                assert_eq!(rows[..NJ], obs[..NJ]);
            }
            env.sim().observe(a, &mut paper);
            feats.global(&v, &paper, Some(pd), &mut global);
            env.state(&mut state);
            assert_eq!(global, state, "{name}, decision {i}");
            env.step((i % 2) as u32).unwrap();
            i += 1;
        }
        assert!(i > 500, "{name}: {i} decisions");
        // At the end nobody decides: the critic's bootstrap state.
        env.sim().observe(0, &mut paper);
        feats.global(&env.view(), &paper, None, &mut global);
        env.state(&mut state);
        assert_eq!(global, state);
    }
}

/// With `--ppo-facts` every row carries the plant's static facts before
/// its last column (the storage's for reachable storages, the junction's
/// own), the rest of the row as without them; the run's checkpoint is
/// wider, says so, round-trips and serves.
#[test]
fn the_facts_ride_in_the_rows_and_the_checkpoint_says_so() {
    use mhs_des::env::features::{junction_facts, storage_facts, NI, NJ, NQ, NS};
    use mhs_des::env::{Env, Observation};
    use mhs_des::learn::mappo::features::{Features, FI, FJ};
    let p = plant("ring4.ron");
    let (sf, jf) = (storage_facts(&p), junction_facts(&p));
    let mut with = Features::with_facts(&p, true);
    let mut without = Features::new(&p);
    assert_eq!((with.fi(), with.fj()), (FI + NS, FJ + NQ));
    let ns = with.storages();
    let mut env = Env::with_observation(p.clone(), 3, Observation::Features);
    let (mut a, mut b) = (vec![0.0; ns * with.fi()], vec![0.0; ns * FI]);
    let mut checked = [0, 0];
    while let Some(pd) = env.pending() {
        let local = pd.local as usize;
        let v = env.view();
        if (pd.agent as usize) < p.incoming.len() {
            with.incoming_rows(&v, local, 1, &mut a);
            without.incoming_rows(&v, local, 1, &mut b);
            for k in 0..ns {
                let (ra, rb) = (
                    &a[k * with.fi()..(k + 1) * with.fi()],
                    &b[k * FI..(k + 1) * FI],
                );
                assert_eq!(ra[..NI], rb[..NI]);
                assert_eq!(ra[with.fi() - 1], rb[FI - 1]);
                if with.mask(local)[k] {
                    let want: Vec<f32> = sf[k].iter().map(|&x| x as f32).collect();
                    assert_eq!(ra[NI..NI + NS], want[..]);
                }
            }
            checked[0] += 1;
        } else {
            with.junction_row(&v, local, -1.0, &mut a[..with.fj()]);
            without.junction_row(&v, local, -1.0, &mut b[..FJ]);
            assert_eq!(a[..NJ], b[..NJ]);
            let want: Vec<f32> = jf[local].iter().map(|&x| x as f32).collect();
            assert_eq!(a[NJ..NJ + NQ], want[..]);
            assert_eq!(a[with.fj() - 1], -1.0);
            checked[1] += 1;
        }
        env.step(0).unwrap();
    }
    assert!(checked[0] > 50 && checked[1] > 50, "{checked:?}");
    let cfg = MappoConfig {
        facts: true,
        ..tiny()
    };
    let o = run(&p, &cfg, 2);
    let m = o.checkpoint(&p, &cfg, Vec::new()).unwrap();
    assert!(m.meta.sizes.facts);
    assert!(m
        .meta
        .incoming_features
        .contains(&"out_travel_rel".to_string()));
    let back = MappoModel::from_bytes(&m.to_bytes().unwrap(), "x").unwrap();
    assert_eq!(back.actors, m.actors);
    let mut inc = back.policy(&p, AgentClass::Incoming).unwrap();
    let mut jun = back.policy(&p, AgentClass::Junction).unwrap();
    let k = mhs_des::sim::episode::run_episode(&p, 0, &mut *inc, &mut *jun);
    assert!(k.throughput > 0);
}

// The paper's configurations on the MAPPO recipe's machinery: an
// assistant on each learning agent's odd decisions (never trained on), the
// incoming agents learning alone, separate critics, actors from scratch,
// and MARL* (a first run's checkpoint as the assistant).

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

/// `--ppo-junction-start`: training starts with the junction actor at
/// that probability of the rule's action, while the warm-start candidate
/// is still the rule itself (the same episodes, so the same means as the
/// default's), and the start travels in the checkpoint's configuration.
#[test]
fn a_coin_junction_start_keeps_the_warm_candidate_and_trains_from_the_coin() {
    let p = plant("ring4.ron");
    let coin = MappoConfig {
        junction_start: 0.5,
        updates: 1,
        ..tiny()
    };
    let rule = MappoConfig {
        junction_start: mhs_des::learn::mappo::nets::WARM_PROBABILITY,
        ..coin.clone()
    };
    let (a, b) = (run(&p, &coin, 2), run(&p, &rule, 2));
    let first = |o: &Outcome| o.state.candidates[..2].to_vec();
    assert_eq!(first(&a), first(&b), "the warm-start candidates differ");
    let beta = |actors: &mhs_des::learn::mappo::nets::Params| actors["junction.beta"].1[0];
    // The coin's beta starts at 0 and one update moves it a step of the
    // learning rate's order; the rule's starts at ln 9.
    let (coin_now, rule_now) = (beta(&a.state.actors), beta(&b.state.actors));
    assert!(coin_now.abs() < 0.1, "{coin_now}");
    assert!((rule_now - 9f32.ln()).abs() < 0.1, "{rule_now}");
    // The start's junctions-sampled candidate is the coin, where training
    // starts, not the rule at 0.9.
    let junctions = |o: &Outcome| o.state.candidates[2].clone();
    assert_eq!(junctions(&a).serve, Serve::Junctions);
    assert_ne!(junctions(&a).mean, junctions(&b).mean);
    if a.state.kept.update == 0 {
        let (mut start, _) = sizes_of(&p, &coin).init(coin.seed);
        if a.state.kept.serve == Serve::Junctions {
            mhs_des::learn::mappo::nets::set_junction_start(&mut start, 0.5);
        }
        assert_eq!(
            a.state.kept_actors, start,
            "the kept start is not the start"
        );
    }
    let m = a.checkpoint(&p, &coin, Vec::new()).unwrap();
    let back = MappoModel::from_bytes(&m.to_bytes().unwrap(), "x").unwrap();
    assert_eq!(back.meta.config.junction_start, 0.5);
    let bad = MappoConfig {
        junction_start: 1.0,
        ..tiny()
    };
    let e = train(&p, &bad, None, &|| {}, &mut ()).err().unwrap();
    assert!(e.to_string().contains("--ppo-junction-start"), "{e}");
}

/// `--ppo-entropy-junction`: the junction actor's bonus apart from the
/// incoming actor's. Absent, it is the shared bonus (older files' meaning,
/// the same weights bit for bit as giving it equal); given apart, the
/// junction actor trains differently, and each update records it.
#[test]
fn the_junction_entropy_bonus_is_its_own_and_absent_means_the_shared_one() {
    let p = plant("ring4.ron");
    let shared = MappoConfig {
        entropy: 0.05,
        updates: 1,
        ..tiny()
    };
    let same = MappoConfig {
        entropy_junction: Some(0.05),
        ..shared.clone()
    };
    let apart = MappoConfig {
        entropy_junction: Some(0.0),
        ..shared.clone()
    };
    let (a, b, c) = (run(&p, &shared, 2), run(&p, &same, 2), run(&p, &apart, 2));
    assert_eq!(a.state.actors, b.state.actors);
    let junction = |o: &Outcome| {
        o.state
            .actors
            .iter()
            .filter(|(n, _)| n.starts_with("junction."))
            .map(|(_, v)| v.clone())
            .collect::<Vec<_>>()
    };
    assert_ne!(junction(&a), junction(&c), "the junction bonus did nothing");
    let coef = |o: &Outcome| {
        let s = &o.state.curve[0].stats;
        (s.entropy_coef, s.entropy_coef_junction)
    };
    assert_eq!(coef(&a), (0.05, None));
    assert_eq!(coef(&c), (0.05, Some(0.0)));
    let m = c.checkpoint(&p, &apart, Vec::new()).unwrap();
    let back = MappoModel::from_bytes(&m.to_bytes().unwrap(), "x").unwrap();
    assert_eq!(back.meta.config.entropy_junction, Some(0.0));
}

/// `entropy_arms`: one run per bonus, side by side on the same seeds, the
/// best kept on the selection seeds. Each arm is its single run bit for
/// bit whatever the threads (arm 0 the run at `entropy`), no arms is the
/// single run, and the checkpoint records every arm's best.
#[test]
fn entropy_arms_run_side_by_side_and_the_best_is_kept() {
    let p = plant("ring4.ron");
    let cfg = MappoConfig {
        entropy: 0.0,
        entropy_arms: vec![0.05],
        ..tiny()
    };
    let arms = |threads| {
        in_pool(threads, || {
            train_arms(&p, &cfg, vec![None, None], &|| {}, &mut [(), ()])
        })
        .unwrap()
    };
    let (a, b) = (arms(1), arms(2));
    assert_eq!(a.state, b.state);
    let singles: Vec<Outcome> = arm_configs(&cfg).iter().map(|c| run(&p, c, 2)).collect();
    assert_ne!(singles[0].state.actors, singles[1].state.actors);
    let rec = a.arms.clone().unwrap();
    assert_eq!(rec.runs.len(), 2);
    for ((e, kept), (want, s)) in rec.runs.iter().zip([0.0, 0.05].iter().zip(&singles)) {
        assert_eq!((e, kept), (want, &s.state.kept));
    }
    let best = usize::from(singles[1].state.kept.mean > singles[0].state.kept.mean);
    assert_eq!(rec.kept, best);
    assert_eq!(a.state.kept_actors, singles[best].state.kept_actors);
    assert_eq!(
        a.state.episodes,
        singles[0].state.episodes + singles[1].state.episodes
    );
    let one = MappoConfig {
        entropy_arms: Vec::new(),
        ..cfg.clone()
    };
    let o = train_arms(&p, &one, vec![None], &|| {}, &mut [()]).unwrap();
    assert!(o.arms.is_none());
    assert_eq!(o.state, singles[0].state);
    let m = a.checkpoint(&p, &cfg, Vec::new()).unwrap();
    let back = MappoModel::from_bytes(&m.to_bytes().unwrap(), "x").unwrap();
    assert_eq!(back.meta.record.arms, Some(rec));
    assert_eq!(back.meta.config.entropy_arms, vec![0.05]);
}

/// Files made before the arms were the default (no `entropy_arms`: one
/// run at `entropy`) reproduce with `--ppo-entropy-arms none`; other
/// lists as written, the default with no flag.
#[test]
fn entropy_arms_reproduce_in_checkpoint_info() {
    use mhs_des::cli::train::flags::command_line;
    let line = |entropy_arms: Vec<f32>| {
        command_line(&MappoConfig {
            entropy_arms,
            ..MappoConfig::default()
        })
    };
    let base = "mhs-des train --recipe mappo";
    assert_eq!(line(MappoConfig::default().entropy_arms), base);
    assert_eq!(line(Vec::new()), format!("{base} --ppo-entropy-arms none"));
    assert_eq!(
        line(vec![0.005, 0.02]),
        format!("{base} --ppo-entropy-arms 0.005,0.02")
    );
}

/// `agent_bias`: each storage and each junction has a bias of its own on
/// the shared actor's logit. It starts at 0, so the first update's
/// rollouts are the run without it; it learns agent by agent; it rides in
/// the checkpoint, which serves it and reproduces it; without it no file
/// has one.
#[test]
fn agent_biases_start_at_zero_learn_per_agent_and_round_trip() {
    use mhs_des::cli::train::flags::command_line;
    let p = plant("ring4.ron");
    let plain = MappoConfig {
        updates: 1,
        ..tiny()
    };
    let biased = MappoConfig {
        agent_bias: true,
        ..plain.clone()
    };
    let (a, b) = (run(&p, &plain, 2), run(&p, &biased, 2));
    assert_eq!(
        a.state.curve[0].train_throughput,
        b.state.curve[0].train_throughput
    );
    assert!(a.state.actors.keys().all(|k| !k.contains("agent_bias")));
    let bias = |c: &str| b.state.actors[&format!("{c}.agent_bias")].1.clone();
    let (inc, jun) = (bias("incoming"), bias("junction"));
    assert_eq!(inc.len(), p.storages.len());
    assert_eq!(jun.len(), p.junctions.len());
    for v in [&inc, &jun] {
        assert!(
            v.windows(2).any(|w| w[0] != w[1]),
            "one bias per agent: {v:?}"
        );
    }
    let m = b.checkpoint(&p, &biased, Vec::new()).unwrap();
    assert!(m.meta.sizes.agent_bias && m.meta.config.agent_bias);
    let back = MappoModel::from_bytes(&m.to_bytes().unwrap(), "x").unwrap();
    assert_eq!(back.actors, m.actors);
    let mut inc = back.policy(&p, AgentClass::Incoming).unwrap();
    let mut jun = back.policy(&p, AgentClass::Junction).unwrap();
    assert!(mhs_des::sim::episode::run_episode(&p, 0, &mut *inc, &mut *jun).throughput > 0);
    let plain_file = a
        .checkpoint(&p, &plain, Vec::new())
        .unwrap()
        .to_bytes()
        .unwrap();
    assert!(!String::from_utf8_lossy(&plain_file).contains("agent_bias"));
    assert!(command_line(&biased).contains("--ppo-agent-bias true"));
    assert!(!command_line(&plain).contains("agent-bias"));
}

/// Selection also tries the actors greedy at the incoming points with the
/// junctions sampled (`serve_junctions`, on by default), and a candidate
/// records how it was served in the form older files read.
#[test]
fn selection_tries_sampled_junctions_and_candidates_keep_their_old_form() {
    let p = plant("ring4.ron");
    let on = run(&p, &tiny(), 2);
    let off = run(
        &p,
        &MappoConfig {
            serve_junctions: false,
            ..tiny()
        },
        2,
    );
    let evaluations = 1 + tiny().updates; // the warm start and every update
    assert_eq!(on.state.candidates.len(), 3 * evaluations);
    assert_eq!(off.state.candidates.len(), 2 * evaluations);
    let serves: Vec<Serve> = on.state.candidates[..3].iter().map(|c| c.serve).collect();
    assert_eq!(serves, [Serve::Greedy, Serve::Sampled, Serve::Junctions]);
    // The same training either way: selection does not steer it.
    assert_eq!(on.state.actors, off.state.actors);
    let last = on.state.curve.last().unwrap();
    assert_eq!(
        last.eval_junctions,
        on.state.candidates.last().map(|c| c.mean)
    );
    assert_eq!(off.state.curve.last().unwrap().eval_junctions, None);
    assert_eq!(Serve::Junctions.sampled(), (false, true));
    for (text, serve) in [
        (r#"{"update":3,"sampled":false,"mean":1.5}"#, Serve::Greedy),
        (r#"{"update":3,"sampled":true,"mean":1.5}"#, Serve::Sampled),
        (
            r#"{"update":3,"sampled":false,"junctions":true,"mean":1.5}"#,
            Serve::Junctions,
        ),
    ] {
        let c: mhs_des::learn::mappo::train::Candidate = serde_json::from_str(text).unwrap();
        assert_eq!(c.serve, serve);
        assert_eq!(serde_json::to_string(&c).unwrap(), text);
    }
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
    let a = evaluate(&p, &fast, &play, (Serve::Greedy, true), &seeds, &|| {}).unwrap();
    let b = evaluate(&p, &fast, &play, (Serve::Greedy, false), &seeds, &|| {}).unwrap();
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
