//! Development runner for the MAPPO recipe: `cargo run --release --example
//! mappo_dev -- LAYOUT [updates] [episodes_per_update] [key=value ...]`:
//! one run at `entropy`, with every update's diagnostics (the
//! configuration's `entropy_arms` are `train --recipe mappo`'s to run).
use mhs_des::learn::mappo::train::{train, CurveRow, State, Timing, Watch};
use mhs_des::learn::mappo::MappoConfig;
use mhs_des::model::plant::Plant;
use std::sync::Arc;

struct Print;
impl Watch for Print {
    fn update(&mut self, r: &CurveRow, t: &Timing, _: &State) {
        let s = &r.stats;
        eprintln!(
            "u{:3} ep{:5} train {:7.1} kl {:.5}/{:.5} clip {:.3}/{:.3} ent {:.3}/{:.3} ev {:.2}/{:.2} vl {:.3} ep {} gn {:.2} dps {:.0} n {:?} [{:.2}s {:.2}s] {}",
            r.update, r.episodes, r.train_throughput, s.approx_kl[0], s.approx_kl[1], s.clip_frac[0], s.clip_frac[1],
            s.entropy[0], s.entropy[1], s.explained_variance[0], s.explained_variance[1], s.value_loss, s.epochs, s.grad_norm,
            t.decisions_per_s, s.decisions, t.collect_s, t.update_s,
            r.eval.map(|e| format!("eval greedy {:.1} sampled {:.1}", e[0], e[1])).unwrap_or_default()
        );
    }
}

fn main() -> anyhow::Result<()> {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    let a: Vec<String> = std::env::args().collect();
    let plant = Arc::new(Plant::load(std::path::Path::new(&a[1]))?);
    let mut cfg = MappoConfig::default();
    for kv in &a[2..] {
        let (k, v) = kv.split_once('=').unwrap();
        let mut j = serde_json::to_value(&cfg)?;
        let val: serde_json::Value =
            serde_json::from_str(v).unwrap_or(serde_json::Value::String(v.into()));
        j[k] = val;
        cfg = serde_json::from_value(j)?;
    }
    eprintln!("{cfg:?}");
    let o = train(&plant, &cfg, None, &|| {}, &mut Print)?;
    eprintln!(
        "warm {} kept {:?} in {:.1} s, {} episodes",
        o.state.warm_word, o.state.kept, o.seconds, o.state.episodes
    );
    for c in &o.state.candidates {
        eprintln!("  {:?}", c);
    }
    let mut h: u64 = 0xcbf29ce484222325;
    for (_, (_, v)) in o.state.actors.iter().chain(&o.state.critic) {
        for x in v {
            for b in x.to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x100000001b3);
            }
        }
    }
    eprintln!("weights hash {h:016x}");
    let n: usize = std::env::var("TEST")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    if n > 0 {
        for c in mhs_des::learn::mappo::train::held_out(&plant, &o, n, &|| {})? {
            eprintln!(
                "held-out vs {}: {:+.2} % [{:+.2}, {:+.2}] {}/{}",
                c.against, c.paired_pct, c.ci[0], c.ci[1], c.wins, c.losses
            );
        }
    }
    Ok(())
}
