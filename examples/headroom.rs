//! How much better than High can any simple dispatching rule do on a plant?
//!
//! A probe of the headroom above the tuned heuristics, to tell a learning
//! problem from a plant that has little left to give: a cross-entropy search
//! (CEM) over a family of linear scoring rules, scored on training seeds with
//! common random numbers, then evaluated on the 150 held-out seeds against
//! High. An incoming agent picks `argmin_s w . f(s)` over the storages, with
//! f(s) = (In, Out, travel from the incoming point in 10 s, In of the
//! storage's loop, 1 if another loop, pallets on the storage's loop / 100,
//! and a per-storage bias); a junction crosses when
//! `own - other loop pallets + a (demand_other - demand_own) + b X_other +
//! c X_own > theta_j`, demand being the sum of Out(s) - In(s) over a
//! loop's storages (retrievals still to get an empty, less the empties that
//! put-aways will free there).
//!
//! `cargo run --release --example headroom [all|junctions|allsoft|junctionssoft] [iterations] [train seeds]`
//! (`junctions`: High at the incoming points, only the junction thresholds
//! are searched; `...soft`: sampled choices, softmax over the scores and a
//! logistic crossing probability).

use mhs_des::decision::{AgentClass, Pending, View};
use mhs_des::decision::{Decision, DispatchPolicy};
use mhs_des::model::plant::{Plant, Tick};
use mhs_des::policy::Heuristic;
use mhs_des::rng::{Stream, Streams};
use mhs_des::sim::engine::Sim;
use mhs_des::sim::episode::run_episode;
use rand::Rng;
use rayon::prelude::*;
use std::sync::Arc;

const N_GLOBAL: usize = 6;

#[derive(Clone)]
struct Linear {
    w: Vec<f64>,
    n_storages: usize,
    /// Incoming decisions by High instead of the scores (junction-only search).
    high: Option<Heuristic>,
    /// Sample softmax(-score) / sigmoid instead of taking argmin / threshold.
    soft: bool,
}

impl Linear {
    fn theta(&self, j: usize) -> f64 {
        self.w[N_GLOBAL + self.n_storages + j]
    }
    fn score(&self, v: &View<'_>, inc_node: u32, own: u32, k: usize) -> f64 {
        let p = v.plant;
        let pt = &p.points[p.storages[k] as usize];
        let l = pt.loop_id as usize;
        let f = [
            v.in_s[k] as f64,
            v.out_s[k] as f64,
            p.distance(inc_node, pt.node) as f64 / 100.0,
            v.loop_in(l) as f64,
            f64::from(pt.loop_id != own),
            v.loop_pallets[l] as f64 / 100.0,
        ];
        let mut s = self.w[N_GLOBAL + k];
        for (wi, fi) in self.w.iter().zip(f) {
            s += wi * fi;
        }
        s
    }
}

impl DispatchPolicy for Linear {
    fn name(&self) -> String {
        "linear".into()
    }
    fn needs_observation(&self) -> bool {
        false
    }
    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let v = &d.view;
        let p = v.plant;
        match d.pending.class {
            AgentClass::Junction => {
                let jn = &p.junctions[d.pending.local as usize];
                let own = v.loop_pallets[jn.loop_id as usize] as f64;
                let other = v.loop_pallets[jn.other_loop as usize] as f64;
                // Demand for empties on a loop: retrievals waiting for a
                // pallet minus the loaded pallets that will free one there.
                let demand = |l: u32| -> f64 {
                    p.loops[l as usize]
                        .storages
                        .iter()
                        .map(|&k| v.out_s[k as usize] as f64 - v.in_s[k as usize] as f64)
                        .sum()
                };
                let j0 = N_GLOBAL + self.n_storages + p.junctions.len();
                let x = own - other
                    + self.w[j0] * (demand(jn.other_loop) - demand(jn.loop_id))
                    + self.w[j0 + 1] * v.loop_in(jn.other_loop as usize) as f64
                    + self.w[j0 + 2] * v.loop_in(jn.loop_id as usize) as f64;
                let z = x - self.theta(d.pending.local as usize);
                if self.soft {
                    u32::from(rng.gen::<f64>() < 1.0 / (1.0 + (-z).exp()))
                } else {
                    u32::from(z > 0.0)
                }
            }
            AgentClass::Incoming if self.high.is_some() => {
                let mut h = self.high.unwrap_or(Heuristic::Random);
                h.decide(d, rng)
            }
            AgentClass::Incoming => {
                let ip = &p.points[p.incoming[d.pending.local as usize] as usize];
                let mut best = (f64::INFINITY, 0u32);
                let mut sc = [0.0f64; 64];
                for (k, slot) in sc.iter_mut().enumerate().take(self.n_storages) {
                    let s = self.score(v, ip.node, ip.loop_id, k);
                    *slot = s;
                    if s < best.0 {
                        best = (s, k as u32);
                    }
                }
                if !self.soft {
                    return best.1;
                }
                let mut tot = 0.0;
                for x in sc.iter_mut().take(self.n_storages) {
                    *x = (best.0 - *x).exp();
                    tot += *x;
                }
                let mut u = rng.gen::<f64>() * tot;
                for (k, x) in sc.iter().take(self.n_storages).enumerate() {
                    u -= x;
                    if u <= 0.0 {
                        return k as u32;
                    }
                }
                best.1
            }
        }
    }
}

fn mean_tp(plant: &Arc<Plant>, pol: &Linear, seeds: &[u64]) -> f64 {
    let t = tp_of(
        plant,
        &|| Box::new(pol.clone()),
        &|| Box::new(pol.clone()),
        seeds,
    );
    t.iter().sum::<u64>() as f64 / seeds.len() as f64
}

fn tp_of(
    plant: &Arc<Plant>,
    inc: &(dyn Fn() -> Box<dyn DispatchPolicy> + Sync),
    jun: &(dyn Fn() -> Box<dyn DispatchPolicy> + Sync),
    seeds: &[u64],
) -> Vec<u64> {
    seeds
        .par_iter()
        .map(|&s| run_episode(plant, s, inc().as_mut(), jun().as_mut()).throughput)
        .collect()
}

/// A standard normal draw (Box-Muller), to keep rand_distr out of the tree.
fn gauss(rng: &mut Stream) -> f64 {
    let u: f64 = rng.gen::<f64>().max(1e-300);
    let v: f64 = rng.gen();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn median(mut x: Vec<u64>) -> f64 {
    x.sort_unstable();
    let n = x.len();
    if n % 2 == 1 {
        x[n / 2] as f64
    } else {
        (x[n / 2 - 1] + x[n / 2]) as f64 / 2.0
    }
}

/// What the base policy (High, junction rule) decides for `pd`; neither
/// reads the observation.
fn base_choice(sim: &Sim, pd: Pending, high: Heuristic, rng: &mut Stream) -> u32 {
    let mut h = match pd.class {
        AgentClass::Incoming => high,
        AgentClass::Junction => Heuristic::JunctionRule,
    };
    let d = Decision {
        pending: pd,
        obs: &[],
        view: sim.view(),
    };
    h.decide(&d, rng)
}

/// Throughput of the rest of an episode forked from `sim` with `action`
/// answering its pending decision, High and the junction rule deciding after
/// it, until the first decision at or after `until`.
fn rollout(sim: &Sim, action: u32, until: Tick, high: Heuristic) -> u64 {
    let mut c = sim.clone();
    c.act(action);
    let mut rng = Streams::new(0).policy();
    while let Some(pd) = c.next_decision() {
        if pd.tick >= until {
            break;
        }
        let a = base_choice(&c, pd, high, &mut rng);
        c.act(a);
    }
    c.throughput()
}

/// One episode where every incoming decision tries High's choice and the
/// `k` other storages of lowest In(s) on forks of the plant, each run
/// `look` ticks ahead with High, and takes the best (ties: High's). The
/// forks share the episode's future arrivals and orders, so this rule is
/// clairvoyant over `look`: an optimistic bound for decisions that see only
/// the present.
fn lookahead_episode(plant: &Arc<Plant>, seed: u64, look: Tick, k: usize, high: Heuristic) -> u64 {
    let mut sim = Sim::new(plant.clone(), seed);
    let mut rng = Streams::new(seed).policy();
    let ns = plant.storages.len();
    let mut order: Vec<u32> = (0..ns as u32).collect();
    while let Some(pd) = sim.next_decision() {
        let base = base_choice(&sim, pd, high, &mut rng);
        let mut a = base;
        if pd.class == AgentClass::Incoming {
            let until = pd.tick + look;
            let mut best = rollout(&sim, base, until, high);
            let v = sim.view();
            order.sort_by_key(|&s| (v.in_s[s as usize], s));
            for &cand in order.iter().filter(|&&s| s != base).take(k) {
                let tp = rollout(&sim, cand, until, high);
                if tp > best {
                    best = tp;
                    a = cand;
                }
            }
        }
        sim.act(a);
    }
    sim.throughput()
}

fn lookahead(args: &[String], high: Heuristic) {
    let look_s: i64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(120);
    let k: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5);
    let n: u64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(20);
    let plant = Arc::new(Plant::three_loop());
    let seeds: Vec<u64> = (0..n).collect();
    let la: Vec<u64> = seeds
        .par_iter()
        .map(|&s| lookahead_episode(&plant, s, look_s * 10, k, high))
        .collect();
    let hi = tp_of(
        &plant,
        &|| Box::new(high),
        &|| Box::new(Heuristic::JunctionRule),
        &seeds,
    );
    report("lookahead", &la, &hi);
}

fn report(label: &str, x: &[u64], hi: &[u64]) {
    let paired: f64 = x
        .iter()
        .zip(hi)
        .map(|(a, b)| (*a as f64 - *b as f64) / *b as f64)
        .sum::<f64>()
        / hi.len() as f64;
    let (ml, mh) = (median(x.to_vec()), median(hi.to_vec()));
    println!(
        "{} seeds: {label} median {ml}, High median {mh}: {:+.2} % median, {:+.2} % paired",
        hi.len(),
        100.0 * (ml / mh - 1.0),
        100.0 * paired
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    // The tuned constants shipped for three_loop.
    let high = Heuristic::parse("high", "three_loop").expect("embedded High parses");
    if args.get(1).is_some_and(|s| s == "lookahead") {
        lookahead(&args, high);
        return;
    }
    let junctions_only = args.get(1).is_some_and(|s| s.starts_with("junctions"));
    let soft = args.get(1).is_some_and(|s| s.ends_with("soft"));
    let iters: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let n_train: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20);
    let plant = Arc::new(Plant::three_loop());
    let ns = plant.storages.len();
    assert!(ns <= 64, "the probe keeps scores in a 64-slot array");
    let nj = plant.junctions.len();
    let dim = N_GLOBAL + ns + nj + 3;
    let train: Vec<u64> = (0..n_train).map(|i| 1_000_000 + i).collect();
    let held: Vec<u64> = (0..150).collect();
    // Start near High's spirit: prefer low In, low Out - In, own loop.
    let mut mu = vec![0.0; dim];
    mu[0] = -1.0;
    mu[1] = 1.0;
    mu[4] = 2.0;
    let mut sd = vec![1.0; dim];
    for s in sd.iter_mut().skip(N_GLOBAL + ns).take(nj) {
        *s = 10.0;
    }
    for s in sd.iter_mut().skip(N_GLOBAL).take(ns) {
        *s = 0.5;
    }
    let high_train = median(tp_of(
        &plant,
        &|| Box::new(high),
        &|| Box::new(Heuristic::JunctionRule),
        &train,
    ));
    println!("High on the training seeds: median {high_train}");
    let fixed = junctions_only.then_some(high);
    if junctions_only {
        for s in sd.iter_mut().take(N_GLOBAL + ns) {
            *s = 0.0;
        }
    }
    let mut rng = Streams::new(7).policy();
    let pop = 32;
    let elite = 8;
    let mut best: (f64, Vec<f64>) = (0.0, mu.clone());
    for it in 0..iters {
        let cands: Vec<Vec<f64>> = (0..pop)
            .map(|c| {
                if c == 0 {
                    return mu.clone();
                }
                (0..dim).map(|i| mu[i] + sd[i] * gauss(&mut rng)).collect()
            })
            .collect();
        let mut scored: Vec<(f64, Vec<f64>)> = cands
            .into_iter()
            .map(|w| {
                let pol = Linear {
                    w,
                    n_storages: ns,
                    high: fixed,
                    soft,
                };
                (mean_tp(&plant, &pol, &train), pol.w)
            })
            .collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        if scored[0].0 > best.0 {
            best = scored[0].clone();
        }
        for i in 0..dim {
            let m: f64 = scored[..elite].iter().map(|e| e.1[i]).sum::<f64>() / elite as f64;
            let v: f64 = scored[..elite]
                .iter()
                .map(|e| (e.1[i] - m).powi(2))
                .sum::<f64>()
                / elite as f64;
            mu[i] = m;
            if sd[i] > 0.0 {
                sd[i] = v.sqrt().max(0.02) + 0.02 * rng.gen::<f64>();
            }
        }
        println!(
            "iter {it}: best {:.1} elite-mean {:.1} (overall best {:.1})",
            scored[0].0,
            scored[..elite].iter().map(|e| e.0).sum::<f64>() / elite as f64,
            best.0
        );
    }
    println!("best weights: {:?}", best.1);
    let pol = Linear {
        w: best.1.clone(),
        n_storages: ns,
        high: fixed,
        soft,
    };
    let lin = tp_of(
        &plant,
        &|| Box::new(pol.clone()),
        &|| Box::new(pol.clone()),
        &held,
    );
    let hi = tp_of(
        &plant,
        &|| Box::new(high),
        &|| Box::new(Heuristic::JunctionRule),
        &held,
    );
    report("linear", &lin, &hi);
}
