//! Engine speed: one three_loop hour under High, raw event rate, the two
//! event-queue implementations, and the event engine against the naive
//! tick-stepped oracle on the same episode.
//!
//! `cargo bench --bench engine` (add `-- --quick` for a fast look).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mhs_des::decision::AgentClass;
use mhs_des::decision::DispatchPolicy;
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::Plant;
use mhs_des::policy::Heuristic;
use mhs_des::rng::Streams;
use mhs_des::sim::engine::Sim;
use mhs_des::sim::oracle::run_oracle;
use mhs_des::sim::queue::QueueKind;
use std::sync::Arc;
use std::time::Duration;

fn policies() -> (Box<dyn DispatchPolicy>, Box<dyn DispatchPolicy>) {
    (
        Heuristic::parse("high", "three_loop")
            .and_then(|p| p.build(AgentClass::Incoming))
            .expect("embedded high"),
        Heuristic::parse("rule", "three_loop")
            .and_then(|p| p.build(AgentClass::Junction))
            .expect("embedded rule"),
    )
}

fn episode(plant: &Arc<Plant>, seed: u64, kind: QueueKind) -> u64 {
    let (mut inc, mut jun) = policies();
    let mut sim = Sim::with_queue(plant.clone(), seed, kind);
    sim.run(inc.as_mut(), jun.as_mut(), &mut Streams::new(seed).policy());
    sim.kpis().events
}

fn bench_episode(c: &mut Criterion) {
    let plant = Arc::new(Plant::three_loop());
    let events = episode(&plant, 1, QueueKind::Wheel);
    let mut g = c.benchmark_group("three_loop_hour_high");
    g.measurement_time(Duration::from_secs(8));
    g.throughput(Throughput::Elements(events));
    for (name, kind) in [("wheel", QueueKind::Wheel), ("heap", QueueKind::Heap)] {
        g.bench_function(BenchmarkId::new("queue", name), |b| {
            b.iter(|| episode(&plant, 1, kind))
        });
    }
    g.finish();
}

fn bench_oracle(c: &mut Criterion) {
    // A five-minute episode keeps the oracle's share of the bench short.
    let mut l = Layout::three_loop();
    l.horizon_s = 300.0;
    let plant = Arc::new(Plant::compile(l, "three_loop_5min").expect("valid"));
    let mut g = c.benchmark_group("engine_vs_oracle_5min");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(10));
    g.bench_function("engine", |b| {
        b.iter(|| episode(&plant, 2, QueueKind::Wheel))
    });
    g.bench_function("oracle", |b| {
        b.iter(|| {
            let (mut inc, mut jun) = policies();
            run_oracle(&plant, 2, inc.as_mut(), jun.as_mut())
        })
    });
    g.finish();
}

criterion_group!(benches, bench_episode, bench_oracle);
criterion_main!(benches);
