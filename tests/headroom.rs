//! `headroom`: the clairvoyant rollout bound and the linear-rule search.

use indicatif::ProgressBar;
use mhs_des::cli::{main_with, Cli};
use mhs_des::decision::{AgentClass, Decision, DispatchPolicy};
use mhs_des::model::layout::{Layout, Node, NodeKind};
use mhs_des::model::plant::Plant;
use mhs_des::progress::Meter;
use mhs_des::registry::PolicySpec;
use mhs_des::resume::Cells;
use mhs_des::rng::Streams;
use mhs_des::sim::engine::Sim;
use mhs_des::sim::episode::run_episode;
use mhs_des::study::headroom::{
    bound_episode, headroom, search_linear, Base, BoundConfig, Headroom, HeadroomConfig,
    HeadroomError, LinearRule, LinearWeights, SearchConfig,
};
use std::sync::Arc;

fn plant(mut layout: Layout, horizon_s: f64) -> Arc<Plant> {
    layout.horizon_s = horizon_s;
    let name = layout.name.clone();
    Arc::new(Plant::compile(layout, &name).unwrap())
}

fn hidden() -> impl FnMut(mhs_des::study::headroom::Phase, u64) -> Box<dyn Meter> {
    |_, _| Box::new(mhs_des::progress::Silent)
}

fn small_search() -> SearchConfig {
    SearchConfig {
        iters: 2,
        population: 4,
        elite: 2,
        cem_seed: 3,
        train_seeds: 2,
        ..SearchConfig::default()
    }
}

fn base_tp(p: &Arc<Plant>, b: &Base, seed: u64) -> u64 {
    let (mut i, mut j) = (b.incoming, b.junction);
    run_episode(p, seed, &mut i, &mut j).throughput
}

/// With a look-ahead past the horizon every fork is played to the end, and
/// keeping the base's own action (whose fork replays the base exactly, same
/// policy stream) means the kept value never drops from one decision to the
/// next: the bound cannot end below the base on any seed. Checked for a
/// deterministic base and a random one, on tiny and on a short three_loop
/// (junctions in the rollouts).
#[test]
fn full_lookahead_bound_never_below_the_base() {
    let cases = [
        (plant(Layout::tiny(), 1800.0), "high"),
        (plant(Layout::tiny(), 1800.0), "random"),
        (plant(Layout::three_loop(), 120.0), "high"),
        (plant(Layout::three_loop(), 120.0), "random"),
    ];
    for (p, word) in &cases {
        let b = Base::parse(word, "rule", p).unwrap();
        let mut better = 0;
        for (seed, junctions) in (0..6).map(|s| (s, s % 2 == 1)) {
            let cfg = BoundConfig {
                look_s: p.horizon as f64 / 10.0 + 1.0,
                k: usize::MAX,
                junctions,
                futures: 0,
            };
            let base = base_tp(p, &b, seed);
            let (tp, _) = bound_episode(p, seed, &b, &cfg, &ProgressBar::hidden(), None);
            assert!(
                tp >= base,
                "{} {word} seed {seed} (junctions {junctions}): bound {tp} < base {base}",
                p.name
            );
            better += usize::from(tp > base);
        }
        eprintln!("{} {word}: bound above base on {better}/6 seeds", p.name);
    }
}

/// With no other candidate the rule is the base, to the pallet, whatever the
/// look-ahead.
#[test]
fn k_zero_is_the_base_exactly() {
    for (p, word) in [
        (plant(Layout::tiny(), 1800.0), "random"),
        (plant(Layout::three_loop(), 300.0), "high"),
        (plant(Layout::three_loop(), 300.0), "low"),
    ] {
        let b = Base::parse(word, "rule", &p).unwrap();
        let cfg = HeadroomConfig {
            teacher: false,
            seeds: (0..4).collect(),
            bound: Some(BoundConfig {
                look_s: 30.0,
                k: 0,
                junctions: false,
                futures: 3,
            }),
            search: None,
        };
        let h = headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()).unwrap();
        let bound = h.bound.as_ref().unwrap();
        assert_eq!(bound.result.throughput, h.base_throughput, "{word}");
        assert_eq!(bound.result.vs_base.wins + bound.result.vs_base.losses, 0);
        for (i, &s) in h.seeds.iter().enumerate() {
            assert_eq!(h.base_throughput[i], base_tp(&p, &b, s));
        }
    }
}

fn json(h: &Headroom) -> String {
    serde_json::to_string(h).unwrap()
}

/// The study's JSON, run on a pool of `threads` threads.
fn json_on(threads: usize, p: &Arc<Plant>, b: &Base, cfg: &HeadroomConfig) -> String {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| json(&headroom(p, b, cfg, &mut hidden(), &Cells::none()).unwrap()))
}

/// Same arguments, same numbers, whatever the thread count.
#[test]
fn deterministic_across_runs_and_threads() {
    let p = plant(Layout::three_loop(), 300.0);
    let b = Base::parse("high", "rule", &p).unwrap();
    let cfg = HeadroomConfig {
        teacher: false,
        seeds: (0..3).collect(),
        bound: Some(BoundConfig {
            look_s: 60.0,
            k: 3,
            junctions: true,
            futures: 0,
        }),
        search: Some(small_search()),
    };
    let run = |threads: usize| json_on(threads, &p, &b, &cfg);
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(1));
    let h = headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()).unwrap();
    let l = h.linear.as_ref().unwrap();
    assert_eq!(l.search.history.len(), 2);
    // The best of all candidates is at least the starting mean (candidate 0).
    assert!(l.search.best_train_mean >= l.search.history[0].mean_candidate);
    assert_eq!(l.result.throughput.len(), 3);
}

/// The tuned constants of the plant are used: the base is what
/// `PolicySpec::parse` resolves for it.
#[test]
fn the_base_is_resolved_for_the_plant() {
    let p = Plant::three_loop();
    let b = Base::parse("high", "rule", &p).unwrap();
    match PolicySpec::parse("high", &p).unwrap() {
        PolicySpec::Heuristic(h) => assert_eq!(b.incoming, h),
        #[allow(unreachable_patterns)]
        _ => panic!("high is a heuristic"),
    }
    assert_eq!(b.name(), "high + rule");
    // `random` at the junctions is the coin flip.
    let r = Base::parse("random", "random", &p).unwrap();
    assert_eq!(r.junction.class(), AgentClass::Junction);
    // Wrong classes and checkpoints are typed errors.
    assert!(matches!(
        Base::parse("rule", "rule", &p),
        Err(HeadroomError::Policy(_))
    ));
    assert!(matches!(
        Base::parse("high", "high", &p),
        Err(HeadroomError::Policy(_))
    ));
    assert!(Base::parse("marl", "rule", &p).is_err());
    assert!(matches!(
        Base::parse("nonsense", "rule", &p),
        Err(HeadroomError::Registry(_))
    ));
}

/// A plant with more storages than the probe's old 64-slot array.
fn many_storages(n: usize) -> Arc<Plant> {
    let mut l = Layout::tiny();
    l.name = "many".into();
    l.pallets = 40;
    let lp = &mut l.loops[0];
    let storage = lp
        .nodes
        .iter()
        .find(|nd| nd.kind == NodeKind::Storage)
        .cloned()
        .unwrap();
    lp.nodes.retain(|nd| nd.kind != NodeKind::Storage);
    lp.length = 20.0 * (n as f64 + 3.0);
    for nd in lp.nodes.iter_mut() {
        if nd.kind == NodeKind::Outgoing {
            nd.at = 20.0 * (n as f64 + 1.0);
        }
    }
    for i in 0..n {
        lp.nodes.push(Node {
            name: format!("S{}", i + 1),
            at: 20.0 * (i as f64 + 1.0),
            ..storage.clone()
        });
    }
    lp.nodes.sort_by(|a, b| a.at.total_cmp(&b.at));
    plant(l, 300.0)
}

#[test]
fn more_than_64_storages() {
    let p = many_storages(70);
    assert_eq!(p.storages.len(), 70);
    let b = Base::parse("high", "rule", &p).unwrap();
    let cfg = HeadroomConfig {
        teacher: false,
        seeds: vec![0, 1],
        bound: Some(BoundConfig {
            look_s: 30.0,
            k: 80,
            junctions: false,
            futures: 0,
        }),
        search: Some(small_search()),
    };
    let h = headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()).unwrap();
    assert_eq!(h.bound.as_ref().unwrap().config.k, 69);
    let w = &h.linear.as_ref().unwrap().search.weights;
    assert_eq!(w.storage_bias.len(), 70);
    assert_eq!(LinearWeights::from_flat(&p, &w.to_flat()).unwrap(), *w);
}

#[test]
fn weights_must_fit_the_plant() {
    let p = Plant::three_loop();
    let n = LinearWeights::dim(&p);
    assert!(LinearWeights::from_flat(&p, &vec![0.0; n]).is_ok());
    assert!(matches!(
        LinearWeights::from_flat(&p, &vec![0.0; n - 1]),
        Err(HeadroomError::Weights { .. })
    ));
    let tiny = Plant::tiny();
    assert!(LinearRule::new(&tiny, LinearWeights::start(&p)).is_err());
    assert!(LinearRule::new(&p, LinearWeights::start(&p)).is_ok());
}

#[test]
fn bad_search_settings_are_errors() {
    let p = Arc::new(Plant::tiny());
    let b = Base::parse("high", "rule", &p).unwrap();
    let pb = ProgressBar::hidden();
    for bad in [
        SearchConfig {
            elite: 4,
            ..small_search()
        },
        SearchConfig {
            population: 1,
            elite: 0,
            ..small_search()
        },
        SearchConfig {
            iters: 0,
            ..small_search()
        },
        SearchConfig {
            train_seeds: 0,
            ..small_search()
        },
    ] {
        assert!(
            search_linear(&p, &b, &bad, &pb, &Cells::none()).is_err(),
            "{bad:?}"
        );
    }
    let no_seeds = HeadroomConfig {
        teacher: false,
        seeds: vec![],
        bound: None,
        search: None,
    };
    assert!(headroom(&p, &b, &no_seeds, &mut hidden(), &Cells::none()).is_err());
    for look_s in [0.0, -1.0, f64::NAN] {
        let cfg = HeadroomConfig {
            teacher: false,
            seeds: vec![0],
            bound: Some(BoundConfig {
                look_s,
                k: 1,
                junctions: false,
                futures: 0,
            }),
            search: None,
        };
        assert!(matches!(
            headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()),
            Err(HeadroomError::Look(_))
        ));
    }
}

fn cli(args: &[&str]) -> anyhow::Result<()> {
    let mut v = vec!["mhs-des", "headroom", "--layout", "layouts/tiny.ron"];
    v.extend_from_slice(args);
    main_with(<Cli as clap::Parser>::try_parse_from(v)?)
}

#[test]
fn cli_runs_and_writes_json() {
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let f = dir.join("h.json");
    let fs = f.display().to_string();
    cli(&[
        "--seeds",
        "3",
        "--k",
        "all",
        "--look",
        "60",
        "--iters",
        "2",
        "--population",
        "4",
        "--elite",
        "2",
        "--train-seeds",
        "2",
        "--threads",
        "1",
        "--quiet",
        "--json",
        &fs,
    ])
    .unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    assert_eq!(v["layout"], "tiny");
    assert_eq!(v["bound"]["k"], 1);
    assert_eq!(v["seeds"].as_array().unwrap().len(), 3);
    assert!(v["linear"]["result"]["vs_base"]["pct"]["mean"].is_number());
    assert!(v["linear"]["search"]["weights"]["storage_bias"].is_array());
    cli(&[
        "--only", "bound", "--seeds", "2", "--k", "0", "--quiet", "--json", &fs,
    ])
    .unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    assert!(v["linear"].is_null());
    assert_eq!(v["bound"]["result"]["throughput"], v["base_throughput"]);
    // The teacher CSV: a header with the observation's columns, one row per
    // judged decision (tiny's incoming decisions, every storage tried).
    let t = dir.join("sub").join("teacher.csv");
    let ts = t.display().to_string();
    cli(&[
        "--only",
        "bound",
        "--seeds",
        "1",
        "--k",
        "all",
        "--look",
        "30",
        "--quiet",
        "--teacher-out",
        &ts,
    ])
    .unwrap();
    let text = std::fs::read_to_string(&t).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let p = Plant::tiny();
    assert_eq!(head[..3], ["seed", "tick", "class"]);
    assert_eq!(head.len(), 9 + p.obs_len());
    assert_eq!(
        head.last().copied(),
        Some(format!("obs_{}", p.obs_len() - 1).as_str())
    );
    let rows: Vec<&str> = lines.collect();
    assert!(!rows.is_empty());
    assert!(rows
        .iter()
        .all(|r| r.split(',').count() == head.len() && r.contains(",incoming,")));
}

#[test]
fn cli_argument_errors() {
    let err = |args: &[&str]| {
        let mut a = vec!["--quiet"];
        a.extend_from_slice(args);
        cli(&a).unwrap_err().to_string()
    };
    assert!(err(&["--seeds", "0", "--only", "bound"]).contains("--seeds"));
    assert!(err(&["--look", "0", "--only", "bound"]).contains("--look"));
    assert!(err(&["--population", "4", "--elite", "4", "--only", "linear"]).contains("--elite"));
    assert!(err(&["--iters", "0", "--only", "linear"]).contains("--iters"));
    assert!(err(&["--train-seeds", "0", "--only", "linear"]).contains("--train-seeds"));
    assert!(err(&["--k", "some"]).contains("all"));
    assert!(err(&["--only", "both"]).contains("both"));
    assert!(err(&["--base", "rule"]).contains("Junction"));
    assert!(err(&["--junction", "high"]).contains("Incoming"));
    assert!(err(&["--base", "nope"]).contains("unknown policy"));
    assert!(err(&["--threads", "0", "--only", "bound", "--seeds", "1"]).contains("--threads"));
    assert!(err(&["--hours", "0"]).contains("--hours"));
    assert!(err(&["--only", "linear", "--teacher-out", "t.csv"]).contains("--teacher-out"));
}

/// Runs `sim` to its end under High and the junction rule.
fn finish(sim: &mut Sim, p: &Arc<Plant>) -> mhs_des::sim::kpi::Kpis {
    let b = Base::parse("high", "rule", p).unwrap();
    let (mut i, mut j) = (b.incoming, b.junction);
    sim.run(&mut i, &mut j, &mut Streams::new(0).policy());
    sim.kpis()
}

/// A refreshed fork meets a new future: the same refresh seed gives the
/// same bits, another seed other goods and orders; arrivals go on at the
/// layout's rates (a Poisson stream redrawn from now on, not a burst or a
/// gap); and the engine's invariants hold across the refresh.
#[test]
fn refreshed_futures_are_new_reproducible_and_at_the_rates() {
    let p = plant(Layout::three_loop(), 3600.0);
    let b = Base::parse("high", "rule", &p).unwrap();
    let mut sim = Sim::new(p.clone(), 5);
    sim.enable_checks();
    let mut rng = Streams::new(5).policy();
    // Into the episode, stopped at a pending decision (as a rollout forks).
    while let Some(pd) = sim.next_decision() {
        let a = {
            let d = Decision {
                pending: pd,
                obs: &[],
                view: sim.view(),
            };
            match pd.class {
                AgentClass::Incoming => b.incoming.clone().decide(&d, &mut rng),
                AgentClass::Junction => b.junction.clone().decide(&d, &mut rng),
            }
        };
        sim.act(a);
        // Half the hour: a fork that forgot to start its new streams at
        // now would meet half an hour of goods at once.
        if sim.now() > 18_000 {
            break;
        }
    }
    let fork = |s: Option<u64>| {
        let mut c = sim.clone();
        if let Some(s) = s {
            c.refresh_future(s);
        }
        c
    };
    let own = finish(&mut fork(None), &p);
    let a = finish(&mut fork(Some(7)), &p);
    let a2 = finish(&mut fork(Some(7)), &p);
    let c = finish(&mut fork(Some(8)), &p);
    assert_eq!(format!("{a:?}"), format!("{a2:?}"));
    assert_ne!(a.goods_arrived, own.goods_arrived);
    assert_ne!(a.goods_arrived, c.goods_arrived);
    assert_ne!(a.orders_arrived, c.orders_arrived);
    let goods_rate: f64 = p
        .incoming
        .iter()
        .map(|&i| p.points[i].arrival_rate_per_tick)
        .sum();
    let horizon = p.horizon as f64;
    for k in [&own, &a, &c] {
        let want = goods_rate * horizon;
        let got = k.goods_arrived as f64;
        assert!(
            (got - want).abs() < 5.0 * want.sqrt(),
            "goods {got} against {want}"
        );
        let want = p.order_rate_per_tick * horizon;
        let got = k.orders_arrived as f64;
        assert!(
            (got - want).abs() < 5.0 * want.sqrt(),
            "orders {got} against {want}"
        );
    }
    let mut checked = fork(Some(9));
    finish(&mut checked, &p);
    assert_eq!(checked.violation(), None);
}

/// Two seeds of a short three_loop, junctions and two storages judged on
/// two fresh futures each.
fn fresh_future_config(teacher: bool) -> HeadroomConfig {
    HeadroomConfig {
        teacher,
        seeds: (0..2).collect(),
        bound: Some(BoundConfig {
            look_s: 60.0,
            k: 2,
            junctions: true,
            futures: 2,
        }),
        search: None,
    }
}

/// The non-clairvoyant rollout (fresh futures) is deterministic for its
/// arguments and thread count, and with junctions on it decides something
/// other than the base on a short three_loop.
#[test]
fn fresh_future_bound_is_deterministic() {
    let p = plant(Layout::three_loop(), 300.0);
    let b = Base::parse("high", "junction-random", &p).unwrap();
    let cfg = fresh_future_config(false);
    let run = |threads: usize| json_on(threads, &p, &b, &cfg);
    let one = run(1);
    assert_eq!(one, run(2));
    let h = headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()).unwrap();
    let bound = h.bound.as_ref().unwrap();
    assert_eq!(bound.config.futures, 2);
    assert_ne!(bound.result.throughput, h.base_throughput);
}

/// `incoming_only`: the junction weights stay at zero, the junctions follow
/// the base's heuristic (here a coin, which the rule's zero junction weights
/// are not: the junction rule), and the result is the same on any thread
/// count.
#[test]
fn incoming_only_search_keeps_the_base_junctions() {
    let p = plant(Layout::three_loop(), 300.0);
    let b = Base::parse("high", "junction-random", &p).unwrap();
    let cfg = HeadroomConfig {
        teacher: false,
        seeds: (0..3).collect(),
        bound: None,
        search: Some(SearchConfig {
            incoming_only: true,
            ..small_search()
        }),
    };
    let one = json_on(1, &p, &b, &cfg);
    assert_eq!(one, json_on(2, &p, &b, &cfg));
    let h = headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()).unwrap();
    let l = h.linear.as_ref().unwrap();
    assert!(l.config.incoming_only);
    let w = &l.search.weights;
    assert!(w
        .junction_theta
        .iter()
        .chain(&w.junction)
        .all(|&x| x == 0.0));
    let rule = LinearRule::new(&p, w.clone()).unwrap();
    let mut by_rule_at_junctions = Vec::new();
    for (i, &seed) in h.seeds.iter().enumerate() {
        let (mut a, mut j) = (rule.clone(), b.junction);
        let k = run_episode(&p, seed, &mut a, &mut j);
        assert_eq!(l.result.throughput[i], k.throughput, "seed {seed}");
        let (mut a, mut r) = (rule.clone(), rule.clone());
        by_rule_at_junctions.push(run_episode(&p, seed, &mut a, &mut r).throughput);
    }
    assert_ne!(l.result.throughput, by_rule_at_junctions);
}

/// `teacher`: one row per decision of the rule's episodes, in order. Replaying
/// the rows' actions on a fresh episode meets the same decisions with the
/// same observations and ends at the bound's throughput; a changed action
/// has the higher value; and recording changes no result.
#[test]
fn teacher_rows_are_the_rules_episode() {
    let p = plant(Layout::three_loop(), 300.0);
    let b = Base::parse("high", "junction-random", &p).unwrap();
    let mut cfg = fresh_future_config(true);
    let h = headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()).unwrap();
    let bound = h.bound.as_ref().unwrap();
    let rows = &bound.teacher;
    let mut changed = 0;
    for (i, &seed) in h.seeds.iter().enumerate() {
        let mine: Vec<_> = rows.iter().filter(|r| r.seed == seed).collect();
        assert!(mine.iter().any(|r| r.class == AgentClass::Junction));
        let mut sim = Sim::new(p.clone(), seed);
        let mut obs = vec![0.0f32; p.obs_len()];
        let mut n = 0;
        while let Some(pd) = sim.next_decision() {
            let r = mine[n];
            assert_eq!((r.tick, r.agent, r.class), (pd.tick, pd.agent, pd.class));
            sim.observe(pd.agent as usize, &mut obs);
            assert_eq!(r.obs, obs);
            assert!(r.obs.iter().all(|x| (0.0..=1.0).contains(x)));
            assert!(r.value >= r.runner_up);
            if r.class == AgentClass::Junction {
                assert!(r.runner_up == r.base_value || r.value == r.base_value);
            }
            if r.action == r.base_action {
                assert_eq!(r.value, r.base_value);
            } else {
                assert!(r.value > r.base_value);
                changed += 1;
            }
            sim.act(r.action);
            n += 1;
        }
        assert_eq!(n, mine.len(), "seed {seed}");
        assert_eq!(sim.throughput(), bound.result.throughput[i]);
    }
    assert!(changed > 0);
    let with = json(&h);
    cfg.teacher = false;
    let h = headroom(&p, &b, &cfg, &mut hidden(), &Cells::none()).unwrap();
    assert!(h.bound.as_ref().unwrap().teacher.is_empty());
    assert_eq!(with, json(&h));
}
