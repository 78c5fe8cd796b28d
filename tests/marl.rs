//! MARL: networks, checkpoints, the assisted interleave, PPO
//! returns, determinism, and a real (small) learning test.

use mhs_des::decision::AgentClass;
use mhs_des::decision::{Decision, DispatchPolicy};
use mhs_des::env::Env;
use mhs_des::learn::checkpoint::{Checkpoint, Meta};
use mhs_des::learn::fast::{act, act_per_storage, masked_softmax, FastActors, FastMlp};
use mhs_des::learn::features::StorageFeatures;
use mhs_des::learn::net::{CriticDesign, NetSpec, Nets};
use mhs_des::learn::paper::{config::TrainConfig, train};
use mhs_des::learn::ppo::{discounted_returns, time_discounted_returns};
use mhs_des::learn::rollout::{collect, AgentTrace, TrainingEpisode};
use mhs_des::learn::serve::{MarlModel, MarlPolicy, MarlSpec};
use mhs_des::learn::MarlError;
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::Plant;
use mhs_des::policy::Heuristic;
use mhs_des::registry::PolicySpec;
use mhs_des::rng::{Stream, Streams};
use mhs_des::sim::engine::Sim;
use rand::SeedableRng;
use std::sync::{Arc, Mutex};

/// One incoming point and two storages: S1 on the incoming point's short
/// loop, S2 on a long second loop behind a connector. Every pallet sent to S2
/// makes a long detour, so "always S1" (what Low does here) is optimal:
/// about 68 completions per 20 minutes against about 55 for a coin flip.
const LEARN2: &str = r#"
#![enable(implicit_some)]
Layout(
    name: "learn2",
    horizon_s: 1200.0,
    pallets: 6,
    conveyor: (speed: 1.25, pitch: 1.25),
    incoming: (process_s: 5.0, buffer: 2, arrivals_per_hour: 3600.0),
    storage: (process_s: 10.0, buffer: 4, initial_stock: 5),
    outgoing: (process_s: 6.0, buffer: 3),
    junction: (process_s: 0.5),
    orders: (per_hour: 30.0),
    loops: [
        (name: "L1", length: 50.0, nodes: [
            (name: "I1", at: 0.0, kind: Incoming),
            (name: "S1", at: 12.0, kind: Storage),
            (name: "O1", at: 25.0, kind: Outgoing, demand_weight: 1.0),
            (name: "J12", at: 38.0, kind: Junction),
            (name: "M21", at: 44.0, kind: Merge),
        ]),
        (name: "L2", length: 150.0, nodes: [
            (name: "M12", at: 0.0, kind: Merge),
            (name: "S2", at: 70.0, kind: Storage),
            (name: "J21", at: 140.0, kind: Junction),
        ]),
    ],
    connectors: [
        (from: "J12", to: "M12", length: 5.0, cap: 2),
        (from: "J21", to: "M21", length: 5.0, cap: 2),
    ],
)
"#;

fn learn2() -> Arc<Plant> {
    let layout = Layout::from_str_checked(LEARN2, "learn2").expect("test layout parses");
    Arc::new(Plant::compile(layout, "learn2").expect("test layout compiles"))
}

/// three_loop cut to `minutes` of simulated time.
fn three_loop(minutes: f64) -> Arc<Plant> {
    let mut l = Layout::three_loop();
    l.horizon_s = minutes * 60.0;
    Arc::new(Plant::compile(l, "three_loop").expect("compiles"))
}

fn spec_for(plant: &Plant, hybrid: bool, share: bool, critic: CriticDesign) -> NetSpec {
    NetSpec::for_plant(plant, hybrid, share, critic)
}

fn model(plant: &Plant, nets: &Nets, assist: &str) -> Arc<MarlModel> {
    let mut meta = Meta::new(plant, &nets.spec);
    meta.assist = assist.into();
    let c = Checkpoint {
        meta,
        nets: Nets::from_tensors(
            nets.spec.clone(),
            nets.named()
                .iter()
                .map(|(k, v)| (k.clone(), v.as_tensor().copy().unwrap()))
                .collect(),
        )
        .unwrap(),
    };
    Arc::new(MarlModel::from_checkpoint(&c, "test").unwrap())
}

#[test]
fn masks_are_respected_by_actors() {
    let plant = three_loop(5.0);
    let nets = Nets::new(spec_for(&plant, true, false, CriticDesign::Separate), 3).unwrap();
    let fast = FastActors::from_nets(&nets).unwrap();
    let mlp = fast.actor(AgentClass::Incoming, 0).unwrap();
    let mut scratch = fast.scratch();
    let mut rng = Stream::seed_from_u64(9);
    let obs: Vec<f32> = (0..45).map(|i| (i as f32 * 0.37).fract()).collect();
    // Only storages 3, 7 and 19 allowed.
    let mask: Vec<bool> = (0..20).map(|k| k == 3 || k == 7 || k == 19).collect();
    for sample in [false, true] {
        for _ in 0..2000 {
            let a = act(mlp, &obs, &mask, sample, &mut scratch, &mut rng);
            assert!(mask[a as usize], "masked action {a} chosen");
        }
    }
    let mut logits = vec![0.0; 20];
    mlp.forward(&obs, &mut scratch, &mut logits);
    assert!(masked_softmax(&mut logits, &mask));
    for (k, p) in logits.iter().enumerate() {
        if !mask[k] {
            assert_eq!(*p, 0.0);
        }
    }
    assert!((logits.iter().sum::<f32>() - 1.0).abs() < 1e-5);
}

#[test]
fn fast_inference_matches_candle() {
    let plant = three_loop(5.0);
    let nets = Nets::new(spec_for(&plant, true, false, CriticDesign::Joint), 5).unwrap();
    for (name, dims) in nets.spec.networks() {
        let out = dims[2].1;
        let fast = FastMlp::from_nets(&nets, &name).unwrap();
        let mlp = nets.mlp(&name).unwrap();
        let mut scratch = mhs_des::learn::fast::Scratch::new(64, 20);
        for s in 0..5 {
            let obs: Vec<f32> = (0..45)
                .map(|i| ((i * 7 + s * 13) as f32 * 0.131).fract())
                .collect();
            let x = candle_core::Tensor::from_vec(obs.clone(), (1, 45), &candle_core::Device::Cpu)
                .unwrap();
            let want = mlp
                .forward(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let mut got = vec![0.0; out];
            fast.forward(&obs, &mut scratch, &mut got);
            for (a, b) in want.iter().zip(&got) {
                assert!((a - b).abs() < 1e-4, "{name}: {a} vs {b}");
            }
        }
    }
}

#[test]
fn returns_on_a_hand_made_trajectory() {
    // One agent, four decisions: rewards 0.03, 0.0, 0.05, 0.02 (the last
    // one until the end of the episode).
    let r = [0.03f32, 0.0, 0.05, 0.02];
    let mut out = Vec::new();
    discounted_returns(&r, 0.99, &mut out);
    let g = 0.99f32;
    let want = [
        0.03 + g * (0.0 + g * (0.05 + g * 0.02)),
        0.0 + g * (0.05 + g * 0.02),
        0.05 + g * 0.02,
        0.02,
    ];
    for (a, b) in out.iter().zip(want) {
        assert!((a - b).abs() < 1e-7, "{a} vs {b}");
    }
    // Time discounting: decisions at ticks 0, 10, 30, 30, horizon 20 ticks.
    time_discounted_returns(&r, &[0, 10, 30, 30], 20.0, &mut out);
    let e = |dt: f64| (-dt / 20.0).exp();
    let r3 = 0.02;
    let r2 = 0.05 + e(0.0) * r3;
    let r1 = 0.0 + e(20.0) * r2;
    let r0 = 0.03 + e(10.0) * r1;
    for (a, b) in out.iter().zip([r0, r1, r2, r3]) {
        assert!((*a as f64 - b).abs() < 1e-6, "{a} vs {b}");
    }
    // Over a real episode, returns start from the reward stored at each
    // agent's decision: with gamma = 0 they are the rewards themselves.
    let plant = three_loop(5.0);
    let nets = Nets::new(spec_for(&plant, false, false, CriticDesign::Separate), 1).unwrap();
    let ep = collect(&plant, &model(&plant, &nets, "none"), None, 4).unwrap();
    let t = &ep.traces[0];
    assert_eq!(t.rewards.len(), t.actions.len());
    discounted_returns(&t.rewards, 0.0, &mut out);
    assert_eq!(out, t.rewards);
    // Rewards of agent 0 add up to the throughput after its first decision.
    assert!(t.rewards.iter().sum::<f32>() > 0.0);
    assert!(
        ep.traces[4].is_empty(),
        "junctions store nothing outside hybrid mode"
    );
}

/// Records which agents it was asked for.
struct Recorder(Arc<Mutex<Vec<u32>>>);
impl DispatchPolicy for Recorder {
    fn name(&self) -> String {
        "recorder".into()
    }
    fn decide(&mut self, d: &Decision<'_>, _: &mut Stream) -> u32 {
        self.0.lock().unwrap().push(d.pending.agent);
        0
    }
}

/// Checks, decision by decision, who decided for each agent.
struct Checked {
    inner: MarlPolicy,
    counts: Vec<u32>,
    wrong: usize,
}
impl DispatchPolicy for Checked {
    fn name(&self) -> String {
        "checked".into()
    }
    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let a = d.pending.agent as usize;
        let k = self.counts[a];
        self.counts[a] += 1;
        let x = self.inner.decide(d, rng);
        if self.inner.last_by_actor() != k.is_multiple_of(2) {
            self.wrong += 1;
        }
        x
    }
}

#[test]
fn assisted_interleave_alternates_per_agent() {
    let plant = three_loop(10.0);
    // Training: every learning agent's trace alternates actor / assistant.
    let nets = Nets::new(spec_for(&plant, true, false, CriticDesign::Separate), 2).unwrap();
    let m = model(&plant, &nets, "high");
    let ep = collect(&plant, &m, Some("high"), 8).unwrap();
    for (a, t) in ep.traces.iter().enumerate() {
        assert!(t.len() > 20, "agent {a}: {} decisions", t.len());
        for (k, &b) in t.by_actor.iter().enumerate() {
            assert_eq!(b, k % 2 == 0, "agent {a}, decision {k}");
        }
    }
    // Serving (assisted evaluation): the assistant is asked exactly on each
    // agent's odd decisions, whatever order the agents come in.
    let calls = Arc::new(Mutex::new(Vec::new()));
    let mut inc = Checked {
        inner: MarlPolicy::new(
            m.clone(),
            &plant,
            AgentClass::Incoming,
            false,
            Some(Box::new(Recorder(calls.clone()))),
            false,
        )
        .unwrap(),
        counts: vec![0; 8],
        wrong: 0,
    };
    let mut jun = Checked {
        inner: MarlPolicy::new(
            m.clone(),
            &plant,
            AgentClass::Junction,
            false,
            Some(Box::new(Heuristic::JunctionRule)),
            false,
        )
        .unwrap(),
        counts: vec![0; 8],
        wrong: 0,
    };
    let mut sim = Sim::new(plant.clone(), 3);
    sim.run(&mut inc, &mut jun, &mut Streams::new(3).policy());
    assert_eq!(inc.wrong + jun.wrong, 0);
    let calls = calls.lock().unwrap();
    for a in 0..4 {
        let n = inc.counts[a];
        assert!(n > 20);
        assert_eq!(
            calls.iter().filter(|&&x| x == a as u32).count() as u32,
            n / 2,
            "agent {a}"
        );
    }
    // Through PolicySpec with --assist: the recorded assistant (High) plays
    // the odd decisions, so the episode differs from the non-assisted one.
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let p = dir.join("m.safetensors");
    let mut meta = Meta::new(&plant, &nets.spec);
    meta.assist = "high".into();
    Checkpoint { meta, nets }.save(&p).unwrap();
    let na = PolicySpec::parse(p.to_str().unwrap(), &Plant::three_loop()).unwrap();
    let assisted = na.clone().with_options(false, true);
    let run = |s: &PolicySpec| {
        mhs_des::sim::episode::run_episode(
            &plant,
            3,
            s.build(&plant, AgentClass::Incoming).unwrap().as_mut(),
            s.build(&plant, AgentClass::Junction).unwrap().as_mut(),
        )
        .throughput
    };
    assert_ne!(run(&na), run(&assisted));
    assert!(assisted.name().contains("assist"));
}

/// A training episode played the way the environment's turn-by-turn
/// interface hands out turns and rewards: the independent reference that
/// `collect` (on `sim::drive`) must agree with bit for bit.
fn collect_by_turns(
    plant: &Arc<Plant>,
    m: &Arc<MarlModel>,
    assist: bool,
    seed: u64,
) -> TrainingEpisode {
    let spec = &m.actors.spec;
    let actor =
        |class, helper| MarlPolicy::new(m.clone(), plant, class, true, helper, false).unwrap();
    let high = Heuristic::parse("high", plant.as_ref()).unwrap();
    let mut inc = actor(
        AgentClass::Incoming,
        assist.then(|| high.build(AgentClass::Incoming).unwrap()),
    );
    let rule = || Box::new(Heuristic::JunctionRule) as Box<dyn DispatchPolicy>;
    let mut jun = spec
        .hybrid
        .then(|| actor(AgentClass::Junction, assist.then(rule)));
    let mut traces = vec![AgentTrace::default(); plant.n_agents()];
    let mut env = Env::new(plant.clone(), seed);
    let mut rng = Streams::new(seed).policy();
    while let Some(turn) = env.next_turn() {
        let learns = spec.learns(turn.class);
        let t = &mut traces[turn.agent];
        if learns && t.rewards.len() < t.actions.len() {
            t.rewards.push(turn.reward);
        }
        if turn.done {
            continue;
        }
        let d = Decision {
            pending: env.pending().unwrap(),
            obs: env.observation(),
            view: env.view(),
        };
        let (a, by_actor) = match (turn.class, jun.as_mut()) {
            (AgentClass::Incoming, _) => (inc.decide(&d, &mut rng), inc.last_by_actor()),
            (AgentClass::Junction, Some(j)) => (j.decide(&d, &mut rng), j.last_by_actor()),
            (AgentClass::Junction, None) => (Heuristic::JunctionRule.decide(&d, &mut rng), false),
        };
        if learns {
            t.obs.extend_from_slice(env.observation());
            t.actions.push(a);
            t.by_actor.push(by_actor);
            t.ticks.push(turn.tick);
        }
        env.step(a).unwrap();
    }
    TrainingEpisode {
        seed,
        traces,
        throughput: env.throughput(),
    }
}

#[test]
fn collect_agrees_with_the_environments_turns() {
    let plant = three_loop(10.0);
    for (hybrid, assist, seed) in [(false, false, 4), (true, true, 8), (true, false, 2)] {
        let nets = Nets::new(spec_for(&plant, hybrid, false, CriticDesign::Separate), 3).unwrap();
        let m = model(&plant, &nets, if assist { "high" } else { "none" });
        let got = collect(&plant, &m, assist.then_some("high"), seed).unwrap();
        let want = collect_by_turns(&plant, &m, assist, seed);
        let learners = got.traces.iter().filter(|t| !t.is_empty()).count();
        assert_eq!(learners, if hybrid { 8 } else { 4 }, "hybrid {hybrid}");
        assert!(got
            .traces
            .iter()
            .all(|t| t.rewards.len() == t.actions.len()));
        assert_eq!(got, want, "hybrid {hybrid}, assist {assist}, seed {seed}");
    }
}

#[test]
fn checkpoint_round_trip_is_bit_exact() {
    let plant = three_loop(5.0);
    for (hybrid, share, critic) in [
        (false, false, CriticDesign::Separate),
        (true, false, CriticDesign::Joint),
        (true, true, CriticDesign::Separate),
        (true, false, CriticDesign::Separate),
    ] {
        let mut spec = spec_for(&plant, hybrid, share, critic);
        if hybrid && !share && critic == CriticDesign::Separate {
            spec = spec.with_per_storage(&plant);
        }
        let nets = Nets::new(spec, 17).unwrap();
        let mut meta = Meta::new(&plant, &nets.spec);
        meta.eval_score = 4567.25;
        meta.episodes = 42;
        meta.assist = "high".into();
        let c = Checkpoint { meta, nets };
        let bytes = c.to_bytes().unwrap();
        let tmpd = tempfile::tempdir().unwrap();
        let dir = tmpd.path();
        let path = dir.join("c.safetensors");
        c.save(&path).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), bytes);
        let back = Checkpoint::load_for(&path, &plant).unwrap();
        // The file records the tensors' checksum; the rest is as given.
        assert!(back
            .meta
            .checksum
            .as_deref()
            .unwrap()
            .starts_with("fnv1a64:"));
        assert_eq!(
            Meta {
                checksum: None,
                ..back.meta.clone()
            },
            c.meta
        );
        assert_eq!(back.to_bytes().unwrap(), bytes, "save(load(x)) == x");
        for (name, v) in c.nets.named() {
            let a = v
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let b = back.nets.values(name).unwrap();
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{name}"
            );
        }
    }
}

#[test]
fn checkpoint_metadata_keeps_its_keys_flat_and_in_order() {
    // The sizes are one struct shared with the spec, flattened into the
    // record: the JSON (and so the file's bytes) must read as when they
    // were the record's own fields.
    let plant = three_loop(5.0);
    let spec = spec_for(&plant, true, false, CriticDesign::Joint).with_per_storage(&plant);
    let mut meta = Meta::new(&plant, &spec);
    meta.checksum = Some("fnv1a64:0".into());
    let json = serde_json::to_string(&meta).unwrap();
    let keys = [
        "format",
        "layout",
        "layout_hash",
        "structure_hash",
        "obs_len",
        "hidden",
        "n_incoming",
        "n_junction",
        "incoming_actions",
        "junction_actions",
        "agent_classes",
        "hybrid",
        "share",
        "fixed_incoming",
        "critic",
        "per_storage",
        "assist",
        "seed",
        "episodes",
        "eval_score",
        "eval_seeds",
        "checksum",
    ];
    let at: Vec<usize> = keys
        .iter()
        .map(|k| {
            json.find(&format!("\"{k}\":"))
                .unwrap_or_else(|| panic!("{k} in {json}"))
        })
        .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{json}");
    assert!(
        json.starts_with("{\"format\":") && !json.contains("\"shape\""),
        "{json}"
    );
    let back: Meta = serde_json::from_str(&json).unwrap();
    assert_eq!(back, meta);
    assert_eq!(back.spec().unwrap(), spec);
}

#[test]
fn checkpoint_rejects_corrupt_and_mismatched_files() {
    let plant = three_loop(5.0);
    let nets = Nets::new(spec_for(&plant, false, false, CriticDesign::Separate), 1).unwrap();
    let c = Checkpoint {
        meta: Meta::new(&plant, &nets.spec),
        nets,
    };
    let bytes = c.to_bytes().unwrap();
    // Truncated.
    let e = Checkpoint::from_bytes(&bytes[..bytes.len() / 2], "t")
        .err()
        .unwrap();
    assert!(matches!(e, MarlError::Corrupt { .. }), "{e}");
    // Garbage.
    let e = Checkpoint::from_bytes(b"not a checkpoint at all", "g")
        .err()
        .unwrap();
    assert!(matches!(e, MarlError::Corrupt { .. }), "{e}");
    // `c`'s tensors under metadata changed by `edit`.
    let with_meta = |edit: &dyn Fn(&mut Meta)| {
        let mut meta = c.meta.clone();
        edit(&mut meta);
        Checkpoint {
            meta,
            nets: Nets::from_tensors(
                c.nets.spec.clone(),
                c.nets
                    .named()
                    .iter()
                    .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
                    .collect(),
            )
            .unwrap(),
        }
    };
    // Metadata that promises other networks (hybrid) than the file holds.
    let lying = with_meta(&|m| m.hybrid = true);
    let e = Checkpoint::from_bytes(&lying.to_bytes().unwrap(), "l")
        .err()
        .unwrap();
    assert!(e.to_string().contains("missing"), "{e}");
    // Another format word.
    let other = with_meta(&|m| m.format = "mhs-des-marl/9".into());
    let e = Checkpoint::from_bytes(&other.to_bytes().unwrap(), "f")
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .contains("format \"mhs-des-marl/9\", this build reads \"mhs-des-marl/1\""),
        "{e}"
    );
    // Another layout.
    let tiny = Plant::tiny();
    let e = c.check_plant(&tiny, "x").err().unwrap();
    assert!(matches!(e, MarlError::Mismatch { .. }), "{e}");
    assert!(e.to_string().contains("three_loop"), "{e}");
    // Through PolicySpec: a clear error, no panic.
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let p = dir.join("bad.safetensors");
    std::fs::write(&p, &bytes[..100]).unwrap();
    let e = PolicySpec::parse(p.to_str().unwrap(), &Plant::three_loop())
        .err()
        .unwrap();
    assert!(e.to_string().contains("not a valid MARL checkpoint"), "{e}");
    let good = dir.join("good.safetensors");
    c.save(&good).unwrap();
    let spec = PolicySpec::parse(good.to_str().unwrap(), &Plant::three_loop()).unwrap();
    assert!(spec.check_plant(&tiny).is_err());
    assert!(spec.check_plant(&plant).is_ok());
    // The same plant simulated for another length (`--hours`) fits too.
    assert!(spec.check_plant(&Plant::three_loop()).is_ok());
    let mut other = Layout::three_loop();
    other.pallets = 400;
    let other = Plant::compile(other, "three_loop").unwrap();
    // Another pallet count is a what-if variant of the same plant: its
    // points and junctions are the checkpoint's.
    spec.check_plant(&other).unwrap();
    // Incoming-only checkpoint: junctions fall back to the rule.
    assert_eq!(
        spec.build(&plant, AgentClass::Junction).unwrap().name(),
        "rule"
    );
    assert!(spec
        .build(&plant, AgentClass::Incoming)
        .unwrap()
        .name()
        .starts_with("marl("));
}

fn quick_config(episodes: usize, seed: u64) -> TrainConfig {
    TrainConfig {
        episodes,
        assist: "none".into(),
        seed,
        eval_seeds: 4,
        ..TrainConfig::default()
    }
}

#[test]
fn training_is_deterministic() {
    let plant = three_loop(4.0);
    let mut cfg = quick_config(4, 5);
    cfg.assist = "high".into();
    cfg.hybrid = true;
    let a = train(&plant, &cfg, None, &mhs_des::progress::Silent)
        .unwrap()
        .best
        .to_bytes()
        .unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = one
        .install(|| train(&plant, &cfg, None, &mhs_des::progress::Silent))
        .unwrap()
        .best
        .to_bytes()
        .unwrap();
    assert_eq!(
        a, b,
        "same seed and config, different thread counts: same bytes"
    );
    cfg.seed = 6;
    let c = train(&plant, &cfg, None, &mhs_des::progress::Silent)
        .unwrap()
        .best
        .to_bytes()
        .unwrap();
    assert_ne!(a, c);
}

/// Probability that the trained actor sends to S1, averaged over the
/// decisions of one episode.
fn p_s1(plant: &Arc<Plant>, model: &MarlModel, seed: u64) -> f32 {
    let mlp = model.actors.actor(AgentClass::Incoming, 0).unwrap();
    let mut scratch = model.actors.scratch();
    let mut env = Env::new(plant.clone(), seed);
    let (mut sum, mut n) = (0.0, 0);
    while let Some(t) = env.next_turn() {
        if t.done {
            continue;
        }
        let mut l = vec![0.0; 2];
        if t.class == AgentClass::Incoming {
            mlp.forward(env.observation(), &mut scratch, &mut l);
            masked_softmax(&mut l, &[true, true]);
            sum += l[0];
            n += 1;
        }
        env.step(0).unwrap();
    }
    sum / n as f32
}

#[test]
fn learns_the_near_storage() {
    let plant = learn2();
    let mut cfg = quick_config(40, 0);
    // Evaluate only at the end, so the checkpoint is the final policy.
    cfg.eval_every = 0;
    cfg.ppo.time_horizon_s = Some(120.0);
    let nets = Nets::new(spec_for(&plant, false, false, CriticDesign::Separate), 0).unwrap();
    let before = p_s1(&plant, &model(&plant, &nets, "none"), 99);
    assert!(
        (before - 0.5).abs() < 0.05,
        "untrained actor is near uniform: {before}"
    );
    let t0 = std::time::Instant::now();
    let r = train(&plant, &cfg, None, &mhs_des::progress::Silent).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    let m = MarlModel::from_checkpoint(&r.best, "learned").unwrap();
    let after = p_s1(&plant, &m, 99);
    assert!(
        after > 0.8,
        "P(S1) after training: {after} (before {before})"
    );
    // Non-assisted, deterministic evaluation equals the optimal "always S1".
    let spec = MarlSpec::new(Arc::new(m));
    let seeds: Vec<u64> = (0..10).collect();
    let got = mhs_des::learn::rollout::evaluate(&plant, &spec, &seeds).unwrap();
    let low = PolicySpec::parse("low", &Plant::three_loop()).unwrap();
    for (i, &s) in seeds.iter().enumerate() {
        let k = mhs_des::sim::episode::run_episode(
            &plant,
            s,
            low.build(&plant, AgentClass::Incoming).unwrap().as_mut(),
            PolicySpec::parse("rule", &Plant::three_loop())
                .unwrap()
                .build(&plant, AgentClass::Junction)
                .unwrap()
                .as_mut(),
        );
        assert_eq!(got[i], k.throughput, "seed {s}");
    }
    eprintln!("learning test: {secs:.1} s");
}

#[test]
fn per_storage_actor_fast_path_matches_candle() {
    let plant = three_loop(5.0);
    let spec = spec_for(&plant, false, false, CriticDesign::Separate).with_per_storage(&plant);
    let nets = Nets::new(spec, 8).unwrap();
    let feats = StorageFeatures::new(&plant);
    let (rows, width) = (feats.storages(), feats.len());
    let fast = FastMlp::from_nets(&nets, "actor.incoming.2").unwrap();
    let mlp = nets.mlp("actor.incoming.2").unwrap();
    let mut scratch = FastActors::from_nets(&nets).unwrap().scratch();
    scratch.rows = vec![0.0; rows * width];
    let mask = vec![true; rows];
    let mut rng = Stream::seed_from_u64(1);
    for s in 0..5 {
        let obs: Vec<f32> = (0..45)
            .map(|i| ((i * 11 + s * 5) as f32 * 0.173).fract())
            .collect();
        feats.write(2, &obs, &mut scratch.rows);
        let x = candle_core::Tensor::from_vec(
            scratch.rows.clone(),
            (1, rows, width),
            &candle_core::Device::Cpu,
        )
        .unwrap();
        let want = mlp
            .logits(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(want.len(), rows);
        let a = act_per_storage(&fast, width, rows, &mask, false, &mut scratch, &mut rng);
        for (w, g) in want.iter().zip(&scratch.logits[..rows]) {
            assert!((w - g).abs() < 1e-4, "{w} vs {g}");
        }
        let best = (0..rows)
            .max_by(|&i, &j| want[i].total_cmp(&want[j]).then(j.cmp(&i)))
            .unwrap();
        assert_eq!(a as usize, best);
    }
}

#[test]
fn per_storage_actor_learns_the_near_storage() {
    let plant = learn2();
    let mut cfg = quick_config(80, 0);
    cfg.eval_every = 0;
    cfg.per_storage = true;
    cfg.ppo.time_horizon_s = Some(120.0);
    // Share of S1 among the sampled actions of one training-style episode.
    let share_s1 = |m: &Arc<MarlModel>| {
        let ep = collect(&plant, m, None, 99).unwrap();
        let a = &ep.traces[0].actions;
        a.iter().filter(|&&x| x == 0).count() as f64 / a.len() as f64
    };
    let spec0 = spec_for(&plant, false, false, CriticDesign::Separate).with_per_storage(&plant);
    let before = share_s1(&model(&plant, &Nets::new(spec0, 0).unwrap(), "none"));
    assert!((before - 0.5).abs() < 0.1, "untrained: {before}");
    let r = train(&plant, &cfg, None, &mhs_des::progress::Silent).unwrap();
    assert!(r.best.nets.spec.per_storage.is_some());
    let m = Arc::new(MarlModel::from_checkpoint(&r.best, "learned").unwrap());
    let after = share_s1(&m);
    assert!(
        after > 0.8,
        "S1 share after training: {after} (before {before})"
    );
    let spec = MarlSpec::new(m);
    let seeds: Vec<u64> = (0..10).collect();
    let got = mhs_des::learn::rollout::evaluate(&plant, &spec, &seeds).unwrap();
    let low = PolicySpec::parse("low", &Plant::three_loop()).unwrap();
    let rule = PolicySpec::parse("rule", &Plant::three_loop()).unwrap();
    for (i, &s) in seeds.iter().enumerate() {
        let k = mhs_des::sim::episode::run_episode(
            &plant,
            s,
            low.build(&plant, AgentClass::Incoming).unwrap().as_mut(),
            rule.build(&plant, AgentClass::Junction).unwrap().as_mut(),
        );
        assert_eq!(got[i], k.throughput, "seed {s}: argmax is always S1");
    }
}

#[test]
fn shipped_checkpoint_resolves_and_fits_three_loop() {
    let plant = Plant::three_loop();
    for word in ["marl", "marl.safetensors", "MARL"] {
        let spec = PolicySpec::parse(word, &Plant::three_loop()).unwrap();
        spec.check_plant(&plant).unwrap();
        let mut inc = spec.build(&plant, AgentClass::Incoming).unwrap();
        let mut jun = spec.build(&plant, AgentClass::Junction).unwrap();
        let k = mhs_des::sim::episode::run_episode(
            &Arc::new(Plant::three_loop()),
            0,
            inc.as_mut(),
            jun.as_mut(),
        );
        assert!(k.throughput > 4000, "{word}: {}", k.throughput);
    }
    // The copy built into the binary is the file in policies/.
    let disk = std::fs::read("policies/marl.safetensors").unwrap();
    assert_eq!(disk, mhs_des::learn::serve::EMBEDDED);
}

#[test]
fn checkpoint_checksum_catches_any_flipped_weight_byte() {
    let plant = three_loop(5.0);
    let nets = Nets::new(spec_for(&plant, true, false, CriticDesign::Separate), 3).unwrap();
    let c = Checkpoint {
        meta: Meta::new(&plant, &nets.spec),
        nets,
    };
    let bytes = c.to_bytes().unwrap();
    let header = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize + 8;
    // Flip one bit in a few places across the tensor data: each is caught,
    // even where the flipped weight stays a finite number.
    let data = bytes.len() - header;
    for k in [0, 1, data / 3, data / 2 + 1, data - 1] {
        let mut bad = bytes.clone();
        bad[header + k] ^= 0x01;
        let e = Checkpoint::from_bytes(&bad, "flipped").err().unwrap();
        assert!(
            e.to_string().contains("do not match their checksum"),
            "{k}: {e}"
        );
    }
    // The shipped checkpoint carries one too (and so passes it).
    let shipped = Checkpoint::from_bytes(mhs_des::learn::serve::EMBEDDED, "shipped").unwrap();
    assert!(shipped.meta.checksum.is_some());
}

#[test]
fn checkpoint_errors_speak_of_checkpoints() {
    let plant = three_loop(5.0);
    let nets = Nets::new(spec_for(&plant, false, false, CriticDesign::Separate), 5).unwrap();
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let mut meta = Meta::new(&plant, &nets.spec);
    meta.assist = dir.join("gone.ron").display().to_string();
    let c = Checkpoint { meta, nets };
    // A checkpoint under another name is still read as a checkpoint.
    let bin = dir.join("model.bin");
    std::fs::write(&bin, c.to_bytes().unwrap()).unwrap();
    let spec = PolicySpec::parse(bin.to_str().unwrap(), &Plant::three_loop()).unwrap();
    assert!(spec.is_checkpoint(), "{}", spec.name());
    // Its assistant file is gone: the error says it came from the checkpoint.
    let e = spec
        .clone()
        .with_options(false, true)
        .build(&plant, AgentClass::Incoming)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("model.bin")
            && e.contains("trained with the assistant")
            && e.contains("gone.ron"),
        "{e}"
    );
    // Binary junk under a policy name is not a RON or UTF-8 error.
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, [0xffu8, 0x00, 0xfe, 0x12]).unwrap();
    let e = PolicySpec::parse(junk.to_str().unwrap(), &Plant::three_loop())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("not a text file") && !e.contains("stream did not contain"),
        "{e}"
    );
}

#[test]
fn checkpoint_stores_the_config_and_the_diagnostics_are_sane() {
    let plant = three_loop(4.0);
    let mut cfg = quick_config(4, 2);
    cfg.assist = "high".into();
    cfg.ppo.adv_norm = true;
    let r = train(&plant, &cfg, None, &mhs_des::progress::Silent).unwrap();
    // The metadata carries the whole configuration, and it survives a save.
    let bytes = r.best.to_bytes().unwrap();
    let back = Checkpoint::from_bytes(&bytes, "x").unwrap();
    assert_eq!(back.meta.config.as_ref(), Some(&cfg));
    assert_eq!(
        back.meta.version.as_deref(),
        Some(env!("CARGO_PKG_VERSION"))
    );
    assert_eq!(
        mhs_des::cli::train::flags::command_line(&cfg),
        "mhs-des train --recipe paper --episodes 4 --seed 2 --eval-seeds 4 --adv-norm"
    );
    let updates: Vec<_> = r.curve.iter().filter(|c| c.episode > 0).collect();
    assert_eq!(updates.len(), 2);
    for c in updates {
        let s = &c.stats;
        assert!(s.transitions > 0);
        // (rho - 1) - log rho >= 0 for every rho, so its mean is too.
        assert!(
            s.approx_kl >= 0.0 && s.approx_kl < 1.0,
            "kl {}",
            s.approx_kl
        );
        assert!((0.0..=1.0).contains(&s.clip_frac), "clip {}", s.clip_frac);
        assert!(s.explained_variance <= 1.0 && s.explained_variance.is_finite());
        assert!(s.entropy > 0.0 && s.entropy <= (20f32).ln() + 1e-4);
        assert!(s.grad_norm > 0.0 && s.grad_norm.is_finite());
        assert!(c.decisions_per_s > 0.0);
    }
}

#[test]
fn gradient_clipping_changes_the_steps_only_when_on() {
    let plant = three_loop(4.0);
    let mut cfg = quick_config(2, 3);
    cfg.eval_every = 0;
    let plain = train(&plant, &cfg, None, &mhs_des::progress::Silent).unwrap();
    let norm = plain.curve.last().unwrap().stats.grad_norm;
    // A bound far above the norms seen leaves the run bit-identical...
    cfg.ppo.max_grad_norm = Some(norm * 1000.0);
    let loose = train(&plant, &cfg, None, &mhs_des::progress::Silent).unwrap();
    let same = |a: &Checkpoint, b: &Checkpoint| {
        a.nets
            .named()
            .iter()
            .zip(b.nets.named())
            .all(|((_, x), (_, y))| {
                x.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
                    == y.as_tensor()
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap()
            })
    };
    assert!(same(&plain.best, &loose.best));
    // ...and a tight one changes the weights.
    cfg.ppo.max_grad_norm = Some(norm * 0.01);
    let tight = train(&plant, &cfg, None, &mhs_des::progress::Silent).unwrap();
    assert!(!same(&plain.best, &tight.best));
}

/// The four-loop ring (2 incoming agents, 4 junctions), cut to 4 minutes.
fn ring4() -> Arc<Plant> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/layouts/ring4.ron");
    let mut l = Plant::load(std::path::Path::new(path)).unwrap().layout;
    l.horizon_s = 240.0;
    Arc::new(Plant::compile(l, "ring4").unwrap())
}

#[test]
fn per_storage_checkpoints_move_to_other_plants_only_when_asked() {
    let plant = three_loop(4.0);
    let other = ring4();
    assert!(other.incoming.len() < plant.incoming.len());
    let mut cfg = quick_config(2, 4);
    cfg.per_storage = true;
    cfg.share = true;
    let ck = train(&plant, &cfg, None, &mhs_des::progress::Silent)
        .unwrap()
        .best;
    let m = Arc::new(MarlModel::from_checkpoint(&ck, "ps.safetensors").unwrap());
    let spec = PolicySpec::Trained(std::sync::Arc::new(MarlSpec::new(m.clone())));
    // Without the flag: refused as another plant's checkpoint.
    assert!(matches!(
        spec.check_plant(&other),
        Err(mhs_des::registry::RegistryError::Marl(_))
    ));
    let moved = spec.clone().allow_other_layout(true);
    moved.check_plant(&other).unwrap();
    let note = moved.transfer_note(&other).unwrap();
    assert!(
        note.contains("ring4") && note.contains("2 incoming"),
        "{note}"
    );
    assert!(moved.transfer_note(&plant).is_none());
    let mut inc = moved.build(&other, AgentClass::Incoming).unwrap();
    let mut jun = moved.build(&other, AgentClass::Junction).unwrap();
    let k = mhs_des::sim::episode::run_episode(&other, 1, inc.as_mut(), jun.as_mut());
    assert!(k.throughput > 0);
    // Whole-observation actors serve a what-if variant of their plant
    // (three_loop with more pallets, a sweep point) as they are.
    let mut c = quick_config(2, 4);
    (c.eval_every, c.hybrid) = (0, true);
    let ck = train(&plant, &c, None, &mhs_des::progress::Silent)
        .unwrap()
        .best;
    let m = Arc::new(MarlModel::from_checkpoint(&ck, "h.safetensors").unwrap());
    let mut l = plant.layout.clone();
    l.pallets += 40;
    let more = Arc::new(Plant::compile(l, "three_loop").unwrap());
    let hybrid = PolicySpec::Trained(std::sync::Arc::new(MarlSpec::new(m)));
    hybrid.check_plant(&more).unwrap();
    let hybrid = hybrid.allow_other_layout(true);
    hybrid.check_plant(&more).unwrap();
    // Its own plant's variant needs no note.
    assert_eq!(hybrid.transfer_note(&more), None);
    // One actor per agent does not move to a plant with fewer agents; the
    // paper's actor and junction actors never move.
    for (per_storage, share, hybrid, why) in [
        (true, false, false, "one actor per incoming agent"),
        (
            false,
            true,
            false,
            "incoming actors read the whole observation",
        ),
        (
            true,
            true,
            true,
            "junction actors read the whole observation",
        ),
    ] {
        let mut c = quick_config(2, 4);
        c.eval_every = 0;
        (c.per_storage, c.share, c.hybrid) = (per_storage, share, hybrid);
        let ck = train(&plant, &c, None, &mhs_des::progress::Silent)
            .unwrap()
            .best;
        let m = Arc::new(MarlModel::from_checkpoint(&ck, "x.safetensors").unwrap());
        let e = PolicySpec::Trained(std::sync::Arc::new(MarlSpec::new(m)))
            .allow_other_layout(true)
            .check_plant(&other)
            .unwrap_err()
            .to_string();
        assert!(e.contains(why), "{e}");
    }
}
