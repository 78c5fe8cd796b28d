//! The MAPPO recipe (`train --recipe mappo`): it learns where a plant
//! leaves room, it is deterministic, and its checkpoints round-trip.

use mhs_des::learn::mappo::checkpoint::{MappoModel, MappoRecord, Serve};
use mhs_des::learn::mappo::state;
use mhs_des::learn::mappo::train::{train, CurveRow, Outcome, State, Timing, Watch};
use mhs_des::learn::mappo::{MappoConfig, MappoError};
use mhs_des::model::plant::Plant;
use std::path::Path;
use std::sync::Arc;

fn plant(name: &str) -> Arc<Plant> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("layouts")
        .join(name);
    Arc::new(Plant::load(&p).unwrap())
}

fn run(plant: &Arc<Plant>, cfg: &MappoConfig, threads: usize) -> Outcome {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| train(plant, cfg, None, &|| {}, &mut ()))
        .unwrap()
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

/// On holdout_ring4a, where the search recipe finds +19 % over tuned High,
/// a short MAPPO run must end above its warm start (the tuned heuristic,
/// greedy) on the selection seeds: the kept candidate is a trained one.
/// Fails when PPO does not learn (every candidate at or below the start).
#[test]
fn mappo_beats_its_warm_start_on_a_plant_with_room() {
    let p = plant("holdout_ring4a.ron");
    let cfg = MappoConfig {
        updates: 40,
        select_every: 10,
        select_seeds: 10,
        ..MappoConfig::default()
    };
    let o = run(&p, &cfg, 2);
    let st = &o.state;
    let start = st.candidates[0].mean;
    assert!(
        st.kept.update > 0 && st.kept.mean > start * 1.02,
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

/// A run stopped after its first update and continued from the saved
/// state (through the file) ends where an uninterrupted run does.
#[test]
fn a_resumed_mappo_run_is_the_uninterrupted_one() {
    struct StopAfter(usize, Option<State>);
    impl Watch for StopAfter {
        fn update(&mut self, _: &CurveRow, _: &Timing, st: &State) {
            self.1 = Some(st.clone());
        }
        fn stop(&self) -> bool {
            self.1.as_ref().is_some_and(|s| s.update >= self.0)
        }
    }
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

#[test]
fn a_mappo_checkpoint_round_trips_and_refuses_damage() {
    let p = plant("ring4.ron");
    let o = run(&p, &tiny(), 2);
    let st = &o.state;
    let record = MappoRecord {
        kept: st.kept.clone(),
        candidates: st.candidates.clone(),
        held_out: Vec::new(),
        episodes: st.episodes,
        value_norm: st.value_norm,
        curve: st.curve.clone(),
    };
    let m = MappoModel::new(
        &p,
        o.sizes,
        st.kept_actors.clone(),
        st.critic.clone(),
        (o.warm, st.warm_word.clone()),
        Serve::Greedy,
        tiny(),
        record,
    )
    .unwrap();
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
