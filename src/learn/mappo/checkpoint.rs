//! `mhs-des-mappo/1` checkpoints: the MAPPO recipe's actors (and critic,
//! for fine-tuning) as safetensors, with the whole configuration, the warm
//! heuristic the actors read, how they are served (greedy or sampled), the
//! selection and held-out record and the learning curve in the metadata.
//! The header (format, names, shapes) is checked before any tensor is read,
//! then a checksum of the weights.

use super::features::{incoming_names, junction_names};
use super::nets::{FastActors, Params, Sizes};
use super::ppo::ValueNorm;
pub use super::record::Serve;
use super::record::{Arms, Candidate, CurveRow};
use super::rollout::{Actor, Assistant, Play};
use super::{Learn, MappoConfig, Warm};
use crate::decision::{AgentClass, DispatchPolicy};
use crate::learn::checkpoint::{
    check_checksum, check_layout, checksum_of, corrupt_in, display_name, f32_safetensors,
    read_bytes, read_f32_tensors, read_header, read_meta, save_bytes, structure_hash, MadeFor,
    RawTensor, Skeleton,
};
use crate::learn::search::model::Comparison;
use crate::learn::{MarlError, Result};
use crate::model::plant::Plant;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// The format word of these checkpoints.
pub const FORMAT: &str = "mhs-des-mappo/1";

/// What the actors read, in words (for `checkpoint info`).
pub const OBSERVATION: &str = "per storage: In, Out, travel from the incoming point, In of its loop, \
another loop, pallets on its loop, and whether the warm heuristic picks it; per junction: the pallet \
difference of its two loops, their demand difference, X of both, and the junction rule's choice";

/// How the run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappoRecord {
    /// The kept candidate.
    pub kept: Candidate,
    /// Every candidate evaluated on the selection seeds.
    pub candidates: Vec<Candidate>,
    /// The kept actors against tuned High and Medium on the held-out seeds.
    pub held_out: Vec<Comparison>,
    /// Episodes simulated.
    pub episodes: usize,
    /// The returns' normalisation at the end.
    pub value_norm: ValueNorm,
    /// One row per update (the kept arm's, where there were arms).
    pub curve: Vec<CurveRow>,
    /// The arms, where the run trained several entropy bonuses (absent
    /// otherwise, and in older files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arms: Option<Arms>,
}

/// A checkpoint's metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappoMeta {
    /// Always [`FORMAT`].
    pub format: String,
    /// `mappo`.
    pub recipe: String,
    /// Layout name.
    pub layout: String,
    /// `plant.layout_hash`, 16 hex digits.
    pub layout_hash: String,
    /// The plant's structure hash (the same plant run for another length).
    pub structure_hash: String,
    /// Network sizes.
    pub sizes: Sizes,
    /// Names of an incoming row's numbers.
    pub incoming_features: Vec<String>,
    /// Names of a junction row's numbers.
    pub junction_features: Vec<String>,
    /// What the actors read ([`OBSERVATION`]).
    pub observation: String,
    /// The warm start, with the constants it was tuned to (or the search
    /// checkpoint's weights): its choices are features, so it is served
    /// with the actors.
    pub warm: Warm,
    /// Its word.
    pub warm_word: String,
    /// How the actors are served.
    pub serve: Serve,
    /// Every setting of the run.
    pub config: MappoConfig,
    /// Selection, held-out report, learning curve.
    pub record: MappoRecord,
    /// Checksum of the tensors, verified on load.
    pub checksum: String,
    /// The mhs-des version that made it.
    pub version: String,
    /// The points and junctions it serves (absent in older files: then
    /// what-if variants of its layout, by name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skeleton: Option<Skeleton>,
}

impl MappoMeta {
    /// What it records of the plant it was made for.
    pub(crate) fn made_for(&self) -> MadeFor<'_> {
        MadeFor {
            layout: &self.layout,
            layout_hash: &self.layout_hash,
            structure_hash: Some(&self.structure_hash),
            skeleton: self.skeleton.as_ref(),
        }
    }
}

/// A MAPPO checkpoint: actors, critic, metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct MappoModel {
    /// Where it came from.
    pub origin: String,
    /// Its metadata.
    pub meta: MappoMeta,
    /// The actors' weights.
    pub actors: Params,
    /// The critic's weights.
    pub critic: Params,
    /// Served with its training assistant on each agent's odd decisions
    /// (the paper's assisted evaluation; `eval --assist`).
    pub assisted: bool,
    fast: Arc<FastActors>,
}

/// Whether `bytes` are a safetensors file whose metadata says [`FORMAT`].
pub fn is_mappo(bytes: &[u8]) -> bool {
    read_header(bytes)
        .ok()
        .and_then(|(_, json)| serde_json::from_str::<serde_json::Value>(&json).ok())
        .and_then(|v| {
            v.get("format")
                .and_then(|f| f.as_str())
                .map(|f| f == FORMAT)
        })
        .unwrap_or(false)
}

impl MappoModel {
    /// A new checkpoint (not yet saved).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        plant: &Plant,
        sizes: Sizes,
        actors: Params,
        critic: Params,
        (warm, warm_word): (Warm, String),
        serve: Serve,
        config: MappoConfig,
        record: MappoRecord,
    ) -> Result<MappoModel> {
        let fast =
            Arc::new(FastActors::new(&actors).map_err(|e| MarlError::Internal(e.to_string()))?);
        Ok(MappoModel {
            origin: String::new(),
            meta: MappoMeta {
                format: FORMAT.into(),
                recipe: "mappo".into(),
                layout: plant.name.clone(),
                layout_hash: format!("{:016x}", plant.layout_hash),
                structure_hash: format!("{:016x}", structure_hash(plant)),
                skeleton: Some(Skeleton::of(plant)),
                sizes,
                incoming_features: incoming_names(sizes.facts),
                junction_features: junction_names(sizes.facts),
                observation: OBSERVATION.into(),
                warm,
                warm_word,
                serve,
                config,
                record,
                checksum: String::new(),
                version: env!("CARGO_PKG_VERSION").into(),
            },
            actors,
            critic,
            assisted: false,
            fast,
        })
    }

    fn raw(&self) -> Vec<RawTensor> {
        self.actors
            .iter()
            .chain(&self.critic)
            .map(|(n, (s, v))| {
                (
                    n.clone(),
                    s.clone(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                )
            })
            .collect()
    }

    /// The file's bytes (checksum filled in).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let raw = self.raw();
        let meta = MappoMeta {
            checksum: checksum_of(&raw),
            ..self.meta.clone()
        };
        f32_safetensors(&raw, &meta)
    }

    /// Writes the checkpoint atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        save_bytes(path, &self.to_bytes()?)
    }

    /// Reads a checkpoint file.
    pub fn load(path: &Path) -> Result<MappoModel> {
        MappoModel::from_bytes(&read_bytes(path)?, &path.display().to_string())
    }

    /// Parses checkpoint bytes; `origin` names them in messages.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<MappoModel> {
        let corrupt = corrupt_in(origin);
        let (header, meta) =
            read_meta(bytes, FORMAT, |m: &MappoMeta| &m.format).map_err(corrupt)?;
        let shapes = meta.sizes.actor_shapes();
        let want: Vec<(String, Vec<usize>)> = shapes
            .iter()
            .chain(&meta.sizes.critic_shapes())
            .cloned()
            .collect();
        let (raw, vals) = read_f32_tensors(bytes, &header, &want, corrupt)?;
        check_checksum(&raw, &meta.checksum, corrupt)?;
        let mut params = want.into_iter().zip(vals).map(|((n, s), v)| (n, (s, v)));
        let actors: Params = params.by_ref().take(shapes.len()).collect();
        let critic: Params = params.collect();
        let mut m = MappoModel::new_loaded(meta, actors, critic)?;
        m.origin = origin.to_string();
        Ok(m)
    }

    fn new_loaded(meta: MappoMeta, actors: Params, critic: Params) -> Result<MappoModel> {
        let fast =
            Arc::new(FastActors::new(&actors).map_err(|e| MarlError::Internal(e.to_string()))?);
        Ok(MappoModel {
            origin: String::new(),
            meta,
            actors,
            critic,
            assisted: false,
            fast,
        })
    }

    /// Checks that the actors were made for `plant` (the same layout, or
    /// the same structure run for another length).
    pub fn check_plant(&self, plant: &Plant) -> Result<()> {
        let m = &self.meta;
        check_layout(&self.origin, m.made_for(), plant)
    }

    /// How its actors play on `plant`: the warm start they read, the
    /// classes that learned, and (only if [`MappoModel::assisted`]) the
    /// training assistant.
    pub fn play(&self, plant: &Plant) -> Result<Play> {
        let c = &self.meta.config;
        Ok(Play {
            warm: self.meta.warm.clone(),
            learn: c.learn,
            assist: if self.assisted {
                assistant_of(&c.assist, plant)?
            } else {
                None
            },
        })
    }

    /// Its actors as an assistant of another run (MARL*), unassisted.
    pub fn as_assistant(&self) -> Assistant {
        Assistant::Actors {
            nets: self.fast.clone(),
            play: Box::new(Play {
                warm: self.meta.warm.clone(),
                learn: self.meta.config.learn,
                assist: None,
            }),
            serve: self.meta.serve,
        }
    }

    /// Whether its junction actors learned (else they are the junction
    /// rule).
    pub fn has_junction_actors(&self) -> bool {
        self.meta.config.learn == Learn::Both
    }

    /// The actors of `class` as a policy for `plant` (checked first),
    /// served as the checkpoint says.
    pub fn policy(&self, plant: &Plant, class: AgentClass) -> Result<Box<dyn DispatchPolicy>> {
        self.check_plant(plant)?;
        let play = self.play(plant)?;
        let a = Actor::new(
            plant,
            self.fast.clone(),
            &play,
            self.meta.serve.samples(class),
            self.assisted,
            None,
        )
        .map_err(|e| MarlError::Internal(e.to_string()))?;
        Ok(Box::new(a))
    }

    /// A display name: `mappo(<file stem>)`.
    pub fn name(&self) -> String {
        display_name("mappo", &self.origin)
    }
}

/// The assistant `word` names for `plant`: `none` (None), an incoming
/// heuristic (`random`, `low`, `medium`, `high` with the plant's tuned
/// constants, or a heuristic file; the junction rule assists at
/// junctions), or a MAPPO checkpoint of the plant (its actors as it serves
/// them: the paper's MARL*).
pub fn assistant_of(word: &str, plant: &Plant) -> Result<Option<Assistant>> {
    if word.eq_ignore_ascii_case("none") {
        return Ok(None);
    }
    let path = Path::new(word);
    let lower = word.to_ascii_lowercase();
    if lower.ends_with(".safetensors") || (path.is_file() && !lower.ends_with(".ron")) {
        let m = MappoModel::load(path)?;
        m.check_plant(plant)?;
        return Ok(Some(m.as_assistant()));
    }
    let h = crate::policy::Heuristic::parse(word, plant)?;
    if h.class() != AgentClass::Incoming {
        return Err(MarlError::Assistant {
            word: word.to_string(),
        });
    }
    Ok(Some(Assistant::Heuristic(h)))
}
