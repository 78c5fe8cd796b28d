//! MARL speed: actor inference (decisions per second) with the allocation-free
//! path used in rollouts (the paper's actor and the per-storage one) against
//! candle on one sample and on a batch; one training episode's collection;
//! one PPO update on it.
//!
//! `cargo bench --bench marl` (add `-- --quick` for a fast look). The full
//! 300-episode training wall time is measured by `scripts/train_time.sh`.

use candle_core::{Device, Tensor};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mhs_des::decision::AgentClass;
use mhs_des::env::action_mask;
use mhs_des::learn::checkpoint::{Checkpoint, Meta};
use mhs_des::learn::fast::{act, act_per_storage, FastActors};
use mhs_des::learn::features::StorageFeatures;
use mhs_des::learn::net::{CriticDesign, NetSpec, Nets};
use mhs_des::learn::paper::config::PpoConfig;
use mhs_des::learn::ppo::Trainer;
use mhs_des::learn::rollout::collect;
use mhs_des::learn::serve::MarlModel;
use mhs_des::model::plant::Plant;
use mhs_des::rng::Stream;
use rand::SeedableRng;
use std::sync::Arc;
use std::time::Duration;

fn nets(plant: &Plant, hybrid: bool) -> Nets {
    Nets::new(
        NetSpec::for_plant(plant, hybrid, false, CriticDesign::Separate),
        1,
    )
    .expect("nets")
}

fn bench_inference(c: &mut Criterion) {
    let plant = Plant::three_loop();
    let n = nets(&plant, true);
    let fast = FastActors::from_nets(&n).expect("fast");
    let mlp = fast.actor(AgentClass::Incoming, 0).expect("actor");
    let mut scratch = fast.scratch();
    let mut rng = Stream::seed_from_u64(1);
    let obs: Vec<f32> = (0..45).map(|i| (i as f32 * 0.37).fract()).collect();
    let mask = vec![true; 20];
    let mut g = c.benchmark_group("actor_inference");
    g.measurement_time(Duration::from_secs(3));
    g.throughput(Throughput::Elements(1));
    g.bench_function("fast_argmax", |b| {
        b.iter(|| act(mlp, &obs, &mask, false, &mut scratch, &mut rng))
    });
    g.bench_function("fast_sample", |b| {
        b.iter(|| act(mlp, &obs, &mask, true, &mut scratch, &mut rng))
    });
    // The per-storage actor: build the 20 feature rows, score each.
    let ps_nets = Nets::new(
        NetSpec::for_plant(&plant, false, false, CriticDesign::Separate).with_per_storage(&plant),
        1,
    )
    .expect("nets");
    let ps = FastActors::from_nets(&ps_nets).expect("fast");
    let ps_mlp = ps.actor(AgentClass::Incoming, 0).expect("actor");
    let feats = StorageFeatures::new(&plant);
    let mut ps_scratch = ps.scratch();
    ps_scratch.rows = vec![0.0; feats.storages() * feats.len()];
    g.bench_function("fast_per_storage_argmax", |b| {
        b.iter(|| {
            feats.write(0, &obs, &mut ps_scratch.rows);
            act_per_storage(
                ps_mlp,
                feats.len(),
                feats.storages(),
                &mask,
                false,
                &mut ps_scratch,
                &mut rng,
            )
        })
    });
    let cm = n.mlp("actor.incoming.0").expect("mlp");
    let x1 = Tensor::from_vec(obs.clone(), (1, 45), &Device::Cpu).expect("x");
    g.bench_function("candle_one_sample", |b| {
        b.iter(|| {
            cm.forward(&x1)
                .and_then(|t| Ok(t.argmax(1)?.to_vec1::<u32>()?))
                .expect("forward")
        })
    });
    let batch = 4096;
    let xb = Tensor::from_vec(obs.repeat(batch), (batch, 45), &Device::Cpu).expect("x");
    g.throughput(Throughput::Elements(batch as u64));
    g.bench_function("candle_batch_4096", |b| {
        b.iter(|| {
            cm.forward(&xb)
                .and_then(|t| Ok(t.argmax(1)?.to_vec1::<u32>()?))
                .expect("forward")
        })
    });
    g.finish();
}

fn bench_training(c: &mut Criterion) {
    let plant = Arc::new(Plant::three_loop());
    let mut g = c.benchmark_group("training");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(10));
    for hybrid in [false, true] {
        let n = nets(&plant, hybrid);
        let meta = Meta::new(&plant, &n.spec);
        let ckpt = Checkpoint { meta, nets: n };
        let model = Arc::new(MarlModel::from_checkpoint(&ckpt, "bench").expect("model"));
        let tag = if hybrid { "hybrid" } else { "incoming" };
        g.bench_function(format!("collect_episode_{tag}"), |b| {
            b.iter(|| collect(&plant, &model, Some("high"), 7).expect("collect"))
        });
        let ep = collect(&plant, &model, Some("high"), 7).expect("collect");
        let masks = (0..plant.n_agents())
            .map(|a| action_mask(&plant, a))
            .collect::<Vec<_>>();
        let mut trainer = Trainer::new(ckpt.nets, PpoConfig::default(), masks).expect("trainer");
        let mut rng = Stream::seed_from_u64(3);
        g.bench_function(format!("ppo_update_one_episode_{tag}"), |b| {
            b.iter(|| {
                let batch = trainer.prepare(std::slice::from_ref(&ep)).expect("prepare");
                trainer.update(&batch, &mut rng).expect("update")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_inference, bench_training);
criterion_main!(benches);
