//! Mutation fuzzing of the shipped layouts: nothing a user writes may crash
//! the simulator. Each case takes `layouts/tiny.ron` or
//! `layouts/three_loop.ron`, applies 1-4 random mutations (nasty numbers,
//! names, removed, duplicated or retyped nodes, rewired connectors...), and
//! must either be refused with a message, or compile and run a short
//! horizon to its end with the engine's invariants checked at every event,
//! without a panic, an abort or a hang (a watchdog fails the test, naming the
//! case, if one case takes longer than `FUZZ_CASE_SECONDS`, default 20).
//!
//! A CI run makes `FUZZ_CASES` cases (default 4000). For a long run:
//!
//! ```text
//! FUZZ_CASES=100000 cargo test --release --test fuzz_layouts -- --nocapture
//! ```
//!
//! `FUZZ_SEED` moves the first case (cases are `FUZZ_SEED..FUZZ_SEED +
//! FUZZ_CASES`); a failure prints its case number, to be added to
//! [`REGRESSIONS`] once fixed.

use mhs_des::decision::AgentClass;
use mhs_des::model::layout::{Connector, Layout, Node, NodeKind, THREE_LOOP, TINY};
use mhs_des::model::plant::Plant;
use mhs_des::registry::PolicySpec;
use mhs_des::rng::Streams;
use mhs_des::sim::engine::Sim;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Cases that once failed, checked on every run. So far the fuzzer has
/// found no failure in the library (4 000 cases per CI run, plus 100 000 from
/// `FUZZ_SEED=1000000`, 60 000 from `FUZZ_SEED=5000000` and 600 000 from
/// `FUZZ_SEED=10000000`); the issue's own reproducers, found by hand before
/// the validation bounds, are explicit tests in `tests/layout_errors.rs`.
const REGRESSIONS: &[u64] = &[
    // A loop length mutated to infinity made the mutator itself panic
    // (`gen_range` over an infinite range) when adding a junction to it.
    1029609,
];

/// Simulated seconds each accepted case runs (its own horizon if shorter).
const RUN_S: f64 = 300.0;

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

const NASTY_F64: &[f64] = &[
    0.0,
    -0.0,
    -1.0,
    1e-300,
    1e-17,
    1e-9,
    1e-3,
    0.009,
    0.01,
    0.04,
    0.05,
    0.1,
    0.5,
    1.0,
    1.25,
    2.0,
    7.5,
    12.0,
    100.0,
    100.1,
    3600.0,
    36000.0,
    36001.0,
    1e6,
    1e6 + 1.0,
    1e9,
    1e12,
    9.3e17,
    1e300,
    1e308,
    f64::MAX,
    f64::MIN_POSITIVE,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NAN,
];

const NASTY_U32: &[u32] = &[
    0,
    1,
    2,
    3,
    6,
    9,
    10,
    100,
    1000,
    999_999,
    1_000_000,
    1_000_001,
    1_000_000_000,
    1_000_000_001,
    u32::MAX - 1,
    u32::MAX,
];

const NASTY_NAMES: &[&str] = &[
    "", " ", "\0", "\n", "\t", " L1", "S1 ", "a\"b", "<&>", "Ö", "x", "I1", "S1", "O1", "L1",
    "J12", "M12",
];

fn f64_value(r: &mut Xoshiro256PlusPlus, old: f64) -> f64 {
    match r.gen_range(0..4) {
        0 => *NASTY_F64.choose(r).unwrap(),
        // Near the old value: plausible edits.
        1 => old * r.gen_range(0.0..3.0),
        2 => -old,
        _ => 10f64.powf(r.gen_range(-12.0..15.0)),
    }
}

fn u32_value(r: &mut Xoshiro256PlusPlus, old: u32) -> u32 {
    match r.gen_range(0..3) {
        0 => *NASTY_U32.choose(r).unwrap(),
        1 => (old as f64 * r.gen_range(0.0..4.0)) as u32,
        _ => r.gen(),
    }
}

fn name_value(r: &mut Xoshiro256PlusPlus) -> String {
    match r.gen_range(0..3) {
        0 => "N".repeat(r.gen_range(60..70)),
        _ => NASTY_NAMES.choose(r).unwrap().to_string(),
    }
}

fn all_names(l: &Layout) -> Vec<String> {
    l.loops
        .iter()
        .flat_map(|lp| lp.nodes.iter().map(|n| n.name.clone()))
        .collect()
}

/// One random edit of `l`.
fn mutate(l: &mut Layout, r: &mut Xoshiro256PlusPlus) {
    let nl = l.loops.len();
    let pick_loop = |r: &mut Xoshiro256PlusPlus| (nl > 0).then(|| r.gen_range(0..nl));
    match r.gen_range(0..30) {
        0 => l.horizon_s = f64_value(r, l.horizon_s),
        1 => l.conveyor.speed = f64_value(r, l.conveyor.speed),
        2 => l.conveyor.pitch = f64_value(r, l.conveyor.pitch),
        3 => l.pallets = u32_value(r, l.pallets),
        4 => match r.gen_range(0..4) {
            0 => l.incoming.process_s = f64_value(r, l.incoming.process_s),
            1 => l.storage.process_s = f64_value(r, l.storage.process_s),
            2 => l.outgoing.process_s = f64_value(r, l.outgoing.process_s),
            _ => l.junction.process_s = f64_value(r, l.junction.process_s),
        },
        5 => match r.gen_range(0..4) {
            0 => l.incoming.buffer = u32_value(r, l.incoming.buffer),
            1 => l.storage.buffer = u32_value(r, l.storage.buffer),
            2 => l.outgoing.buffer = u32_value(r, l.outgoing.buffer),
            _ => l.storage.initial_stock = u32_value(r, l.storage.initial_stock),
        },
        6 => l.incoming.arrivals_per_hour = f64_value(r, l.incoming.arrivals_per_hour),
        7 => l.orders.per_hour = f64_value(r, l.orders.per_hour),
        8 => {
            if let Some(i) = pick_loop(r) {
                l.loops[i].length = f64_value(r, l.loops[i].length);
            }
        }
        9 => {
            if let Some(i) = pick_loop(r) {
                l.loops[i].speed = Some(f64_value(r, l.conveyor.speed));
            }
        }
        10 => {
            if let Some(i) = pick_loop(r) {
                l.loops[i].name = name_value(r);
            }
        }
        11..=17 => {
            let Some(i) = pick_loop(r) else { return };
            let lp = &mut l.loops[i];
            if lp.nodes.is_empty() {
                return;
            }
            let k = r.gen_range(0..lp.nodes.len());
            let n = &mut lp.nodes[k];
            match r.gen_range(0..9) {
                0 => n.at = f64_value(r, n.at),
                1 => n.name = name_value(r),
                2 => n.process_s = Some(f64_value(r, 5.0)),
                3 => n.buffer = Some(u32_value(r, 4)),
                4 => n.stock = Some(u32_value(r, 25)),
                5 => n.arrivals_per_hour = Some(f64_value(r, 600.0)),
                6 => n.demand_weight = Some(f64_value(r, 0.3)),
                7 => {
                    n.kind = *[
                        NodeKind::Incoming,
                        NodeKind::Storage,
                        NodeKind::Outgoing,
                        NodeKind::Junction,
                        NodeKind::Merge,
                    ]
                    .choose(r)
                    .unwrap()
                }
                _ => {
                    n.process_s = None;
                    n.buffer = None;
                    n.demand_weight = None;
                }
            }
        }
        18 => {
            // Remove a node.
            if let Some(i) = pick_loop(r) {
                let lp = &mut l.loops[i];
                if !lp.nodes.is_empty() {
                    let k = r.gen_range(0..lp.nodes.len());
                    lp.nodes.remove(k);
                }
            }
        }
        19 => {
            // Duplicate a node just after itself.
            if let Some(i) = pick_loop(r) {
                let lp = &mut l.loops[i];
                if !lp.nodes.is_empty() {
                    let k = r.gen_range(0..lp.nodes.len());
                    let mut n: Node = lp.nodes[k].clone();
                    if r.gen_bool(0.7) {
                        n.name.push('x');
                        n.at += r.gen_range(0.0..3.0);
                    }
                    lp.nodes.insert(k + 1, n);
                }
            }
        }
        20 => {
            // Swap two nodes (out of travel order, or kinds moved around).
            if let Some(i) = pick_loop(r) {
                let lp = &mut l.loops[i];
                if lp.nodes.len() >= 2 {
                    let a = r.gen_range(0..lp.nodes.len());
                    let b = r.gen_range(0..lp.nodes.len());
                    if r.gen_bool(0.5) {
                        lp.nodes.swap(a, b);
                    } else {
                        let (x, y) = (lp.nodes[a].at, lp.nodes[b].at);
                        lp.nodes[a].at = y;
                        lp.nodes[b].at = x;
                        lp.nodes.swap(a, b);
                    }
                }
            }
        }
        21 => {
            if !l.connectors.is_empty() {
                let c = r.gen_range(0..l.connectors.len());
                l.connectors.remove(c);
            }
        }
        22 => {
            if !l.connectors.is_empty() {
                let c = r.gen_range(0..l.connectors.len());
                let dup = l.connectors[c].clone();
                l.connectors.push(dup);
            }
        }
        23 => {
            if !l.connectors.is_empty() {
                let c = r.gen_range(0..l.connectors.len());
                let cn = &mut l.connectors[c];
                match r.gen_range(0..4) {
                    0 => cn.length = f64_value(r, cn.length),
                    1 => cn.cap = Some(u32_value(r, cn.cap.unwrap_or(6))),
                    2 => cn.speed = Some(f64_value(r, 1.25)),
                    _ => cn.cap = None,
                }
            }
        }
        24 => {
            // Rewire a connector end to any node (or swap its ends).
            let names = all_names(l);
            if !l.connectors.is_empty() && !names.is_empty() {
                let c = r.gen_range(0..l.connectors.len());
                let cn = &mut l.connectors[c];
                match r.gen_range(0..3) {
                    0 => cn.from = names.choose(r).unwrap().clone(),
                    1 => cn.to = names.choose(r).unwrap().clone(),
                    _ => std::mem::swap(&mut cn.from, &mut cn.to),
                }
            }
        }
        25 => {
            // A new junction/merge pair joining two loops.
            if nl >= 1 {
                let a = r.gen_range(0..nl);
                let b = r.gen_range(0..nl);
                let (ja, mb) = (format!("Jz{a}{b}"), format!("Mz{a}{b}"));
                for (li, name, kind) in [(a, &ja, NodeKind::Junction), (b, &mb, NodeKind::Merge)] {
                    let lp = &mut l.loops[li];
                    // The length may already be mutated to anything.
                    let len = if lp.length.is_finite() && lp.length >= 1.0 {
                        lp.length
                    } else {
                        100.0
                    };
                    let at = r.gen_range(0.0..len);
                    let pos = lp
                        .nodes
                        .iter()
                        .position(|n| n.at > at)
                        .unwrap_or(lp.nodes.len());
                    lp.nodes.insert(
                        pos,
                        Node {
                            name: name.clone(),
                            at,
                            kind,
                            process_s: None,
                            buffer: None,
                            stock: None,
                            arrivals_per_hour: None,
                            demand_weight: None,
                        },
                    );
                }
                l.connectors.push(Connector {
                    from: ja,
                    to: mb,
                    length: r.gen_range(0.5..30.0),
                    cap: r.gen_bool(0.5).then(|| r.gen_range(1..12)),
                    speed: None,
                });
            }
        }
        26 => {
            if nl > 0 && r.gen_bool(0.5) {
                let i = r.gen_range(0..nl);
                l.loops.remove(i);
            } else if nl > 0 {
                let mut lp = l.loops[r.gen_range(0..nl)].clone();
                lp.name.push('b');
                if r.gen_bool(0.5) {
                    lp.nodes.clear();
                }
                l.loops.push(lp);
            }
        }
        27 => l.name = name_value(r),
        28 => {
            // Scale the whole plant's geometry.
            let f = *[1e-6, 0.01, 0.1, 0.5, 2.0, 10.0, 1e4, 1e7]
                .choose(r)
                .unwrap();
            for lp in &mut l.loops {
                lp.length *= f;
                for n in &mut lp.nodes {
                    n.at *= f;
                }
            }
            for c in &mut l.connectors {
                c.length *= f;
            }
        }
        _ => {
            // Several rates and times at once toward their limits.
            l.incoming.arrivals_per_hour = r.gen_range(0.0..36_000.0);
            l.orders.per_hour = r.gen_range(0.0..36_000.0);
            l.incoming.process_s = r.gen_range(0.1..20.0);
        }
    }
}

/// What became of one case.
#[derive(Debug, PartialEq)]
enum Outcome {
    Refused,
    Ran,
}

/// Runs case `case`; panics (with the case number in the message) on any failure.
fn run_case(case: u64) -> Outcome {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(case);
    let (text, file) = if r.gen_bool(0.5) {
        (TINY, "tiny")
    } else {
        (THREE_LOOP, "three_loop")
    };
    let mut layout = Layout::parse(text, file).expect("shipped layout parses");
    for _ in 0..r.gen_range(1..=4) {
        mutate(&mut layout, &mut r);
    }
    // Through the text, as a user's file would come: RON out and back in.
    let ron = layout.to_ron();
    let checked = Layout::from_str_checked(&ron, "mutant.ron").and_then(|l| {
        // Compiling finds what needs the graph (reachability).
        Plant::compile(l.clone(), "mutant.ron").map(|_| l)
    });
    let mut layout = match checked {
        Ok(l) => l,
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains("mutant.ron") && msg.len() > 20,
                "case {case}: refused without a message: {msg:?}"
            );
            return Outcome::Refused;
        }
    };
    // Accepted: it must run. A short horizon keeps the test fast; the
    // bounds on the horizon itself are checked above on the full value.
    layout.horizon_s = layout.horizon_s.min(RUN_S);
    let plant = match Plant::compile(layout, "mutant.ron") {
        Ok(p) => Arc::new(p),
        Err(e) => panic!("case {case}: accepted, but refused with a shorter horizon: {e}"),
    };
    let _ = plant.summary();
    let (pi, pj) = [
        ("high", "rule"),
        ("random", "random"),
        ("medium", "rule"),
        ("low", "junction-random"),
    ][(case % 4) as usize];
    let seed = case.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    let mut sim = Sim::new(plant.clone(), seed);
    sim.enable_checks();
    let mut inc = PolicySpec::parse(pi, &plant)
        .unwrap()
        .build(&plant, AgentClass::Incoming)
        .unwrap();
    let mut jun = PolicySpec::parse(pj, &plant)
        .unwrap()
        .build(&plant, AgentClass::Junction)
        .unwrap();
    sim.run(inc.as_mut(), jun.as_mut(), &mut Streams::new(seed).policy());
    assert_eq!(
        sim.violation(),
        None,
        "case {case}: invariant broken:\n{}",
        plant.layout.to_ron()
    );
    assert!(sim.is_done(), "case {case}: the episode did not end");
    let k = sim.kpis();
    assert_eq!(k.throughput, k.putaways + k.shipped, "case {case}");
    assert!(
        k.ticks <= plant.horizon,
        "case {case}: ran past the horizon"
    );
    let summary = mhs_des::render::report::kpi_summary(&k);
    assert!(
        !summary.contains("NaN") && !summary.contains("inf") && !summary.contains("-0%"),
        "case {case}: summary has a non-number:\n{summary}"
    );
    let _ = mhs_des::render::draw::layout_svg(&plant, None);
    Outcome::Ran
}

/// Runs `cases` on all cores with a watchdog: a case running longer than
/// the limit fails the whole test at once, naming the case (a hang would
/// otherwise only time out the CI job).
fn run_cases(cases: &[u64]) -> (usize, usize, Duration, u64) {
    let limit = Duration::from_secs(env_u64("FUZZ_CASE_SECONDS", 20));
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    let t0 = Instant::now();
    // Per thread: the case it runs (u64::MAX: none) and since when (ms after t0).
    let slots: Vec<(AtomicU64, AtomicU64)> = (0..threads)
        .map(|_| (AtomicU64::new(u64::MAX), AtomicU64::new(0)))
        .collect();
    let done = AtomicBool::new(false);
    let next = AtomicU64::new(0);
    let ran = AtomicU64::new(0);
    let slowest = std::sync::Mutex::new((Duration::ZERO, 0u64));
    let failed = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        s.spawn(|| {
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                let now = t0.elapsed().as_millis() as u64;
                for (case, since) in &slots {
                    let c = case.load(Ordering::Relaxed);
                    if c != u64::MAX && now.saturating_sub(since.load(Ordering::Relaxed)) > limit.as_millis() as u64 {
                        eprintln!("fuzz case {c} ran longer than {limit:?}: a hang; add it to REGRESSIONS once fixed");
                        std::process::exit(1);
                    }
                }
            }
        });
        let workers: Vec<_> = slots
            .iter()
            .map(|(case_slot, since)| {
                let (next, ran, slowest, failed) = (&next, &ran, &slowest, &failed);
                s.spawn(move || loop {
                    let i = next.fetch_add(1, Ordering::Relaxed) as usize;
                    let Some(&case) = cases.get(i) else { break };
                    since.store(t0.elapsed().as_millis() as u64, Ordering::Relaxed);
                    case_slot.store(case, Ordering::Relaxed);
                    let c0 = Instant::now();
                    let out = std::panic::catch_unwind(|| run_case(case));
                    let dt = c0.elapsed();
                    case_slot.store(u64::MAX, Ordering::Relaxed);
                    match out {
                        Ok(Outcome::Ran) => {
                            ran.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(Outcome::Refused) => {}
                        Err(_) => failed.lock().unwrap().push(case),
                    }
                    let mut sl = slowest.lock().unwrap();
                    if dt > sl.0 {
                        *sl = (dt, case);
                    }
                })
            })
            .collect();
        for w in workers {
            w.join().expect("a worker catches its cases' panics");
        }
        done.store(true, Ordering::Relaxed);
    });
    let mut failed = failed.into_inner().unwrap();
    failed.sort_unstable();
    assert!(
        failed.is_empty(),
        "fuzz cases {failed:?} failed (their messages are above); add them to REGRESSIONS once fixed"
    );
    let ran = ran.load(Ordering::Relaxed) as usize;
    let (dt, case) = *slowest.lock().unwrap();
    (ran, cases.len() - ran, dt, case)
}

#[test]
fn mutated_layouts_are_refused_or_run_to_the_end() {
    let n = env_u64("FUZZ_CASES", 4000);
    let first = env_u64("FUZZ_SEED", 0);
    let cases: Vec<u64> = (first..first.saturating_add(n)).collect();
    let t0 = Instant::now();
    let (ran, refused, slowest, slow_case) = run_cases(&cases);
    eprintln!(
        "fuzz: {} cases from {first} in {:.1} s: {ran} ran, {refused} refused; slowest case {slow_case} took {:.0} ms",
        cases.len(),
        t0.elapsed().as_secs_f64(),
        slowest.as_secs_f64() * 1e3
    );
    // Mutations must leave enough plants valid to exercise the engine.
    assert!(
        ran * 10 >= cases.len(),
        "only {ran} of {} cases ran",
        cases.len()
    );
    assert!(
        refused * 10 >= cases.len(),
        "only {refused} of {} cases refused",
        cases.len()
    );
}

#[test]
fn cases_that_once_failed_are_refused_or_run() {
    run_cases(REGRESSIONS);
}
