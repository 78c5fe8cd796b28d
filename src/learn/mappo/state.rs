//! A MAPPO run's [`State`] on disk (`X.progress.safetensors` beside the
//! checkpoint), rewritten atomically after every update, so that a killed
//! or interrupted run continues with `--resume` and ends with the same
//! checkpoint bytes. The file names the plant and holds the whole
//! configuration; another plant or configuration is refused, naming what
//! differs.

use super::nets::Params;
use super::ppo::{AdamState, ValueNorm};
use super::record::{Candidate, CurveRow};
use super::train::State;
use super::MappoConfig;
use crate::learn::checkpoint::{
    corrupt_in, f32_safetensors, read_bytes, read_meta, save_bytes, RawTensor,
};
use crate::learn::{MarlError, Result};
use crate::model::plant::Plant;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format word of state files.
pub const FORMAT: &str = "mhs-des-mappo-state/1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StateMeta {
    format: String,
    layout: String,
    layout_hash: String,
    config: MappoConfig,
    update: usize,
    warm_word: String,
    adam_t: u64,
    value_norm: ValueNorm,
    episodes: usize,
    candidates: Vec<Candidate>,
    kept: Candidate,
    curve: Vec<CurveRow>,
}

const GROUPS: [&str; 6] = ["actors", "critic", "adam_m", "adam_v", "kept", ""];

fn groups(s: &State) -> [&Params; 5] {
    [&s.actors, &s.critic, &s.adam.m, &s.adam.v, &s.kept_actors]
}

/// The state file's bytes.
pub fn to_bytes(s: &State, plant: &Plant, cfg: &MappoConfig) -> Result<Vec<u8>> {
    let mut raw: Vec<RawTensor> = Vec::new();
    for (g, p) in GROUPS.iter().zip(groups(s)) {
        for (name, (shape, v)) in p {
            raw.push((
                format!("{g}/{name}"),
                shape.clone(),
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ));
        }
    }
    let meta = StateMeta {
        format: FORMAT.into(),
        layout: plant.name.clone(),
        layout_hash: format!("{:016x}", plant.layout_hash),
        config: cfg.clone(),
        update: s.update,
        warm_word: s.warm_word.clone(),
        adam_t: s.adam.t,
        value_norm: s.value_norm,
        episodes: s.episodes,
        candidates: s.candidates.clone(),
        kept: s.kept.clone(),
        curve: s.curve.clone(),
    };
    f32_safetensors(&raw, &meta)
}

/// Writes the state atomically.
pub fn save(path: &Path, s: &State, plant: &Plant, cfg: &MappoConfig) -> Result<()> {
    save_bytes(path, &to_bytes(s, plant, cfg)?)
}

/// Reads a state file for `plant` and `cfg`; a file of another plant or
/// configuration is refused, naming what differs.
pub fn load(path: &Path, plant: &Plant, cfg: &MappoConfig) -> Result<State> {
    let origin = path.display().to_string();
    let bytes = read_bytes(path)?;
    let corrupt = corrupt_in(&origin);
    let (_, meta) = read_meta(&bytes, FORMAT, |m: &StateMeta| &m.format).map_err(corrupt)?;
    let hash = format!("{:016x}", plant.layout_hash);
    if meta.layout_hash != hash {
        return Err(MarlError::Mismatch {
            path: origin,
            want: format!("layout {:?} (hash {})", meta.layout, meta.layout_hash),
            got: format!("layout {:?} (hash {hash})", plant.name),
        });
    }
    if &meta.config != cfg {
        let a = serde_json::to_value(&meta.config).unwrap_or_default();
        let b = serde_json::to_value(cfg).unwrap_or_default();
        let differ: Vec<String> = match (a.as_object(), b.as_object()) {
            (Some(a), Some(b)) => a
                .iter()
                .filter(|(k, v)| b.get(*k) != Some(v))
                .map(|(k, v)| format!("{k} {v} (now {})", b.get(k).cloned().unwrap_or_default()))
                .collect(),
            _ => vec!["the configuration".into()],
        };
        return Err(MarlError::Mismatch {
            path: origin,
            want: format!("the run it was written by: {}", differ.join(", ")),
            got: "these arguments".into(),
        });
    }
    let tensors = candle_core::safetensors::load_buffer(&bytes, &candle_core::Device::Cpu)
        .map_err(|e| corrupt(format!("bad tensor data: {e}")))?;
    let mut out: [Params; 5] = Default::default();
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for full in names {
        let (g, name) = full
            .split_once('/')
            .ok_or_else(|| corrupt(format!("tensor {full} has no group")))?;
        let k = GROUPS[..5]
            .iter()
            .position(|x| *x == g)
            .ok_or_else(|| corrupt(format!("tensor {full}: unknown group")))?;
        let t = &tensors[full];
        out[k].insert(
            name.to_string(),
            (t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?),
        );
    }
    let [actors, critic, m, v, kept_actors] = out;
    Ok(State {
        update: meta.update,
        warm_word: meta.warm_word,
        actors,
        critic,
        adam: AdamState {
            t: meta.adam_t,
            m,
            v,
        },
        value_norm: meta.value_norm,
        episodes: meta.episodes,
        candidates: meta.candidates,
        kept: meta.kept,
        kept_actors,
        curve: meta.curve,
    })
}
