//! Checkpoints of rule-shaped actors ([`crate::policy::scorer`]), the
//! policies `mhs-des train`'s default recipe learns.
//!
//! The file is a safetensors file like a MAPPO checkpoint
//! ([`crate::learn::checkpoint`]): f32 tensors named `scorer.<tensor>` as
//! [`ScorerShape::tensors`] lists them, and one metadata entry under the
//! same key, whose JSON ([`ScorerMeta`]) says `format: "mhs-des-scorer/1"`,
//! the recipe and every setting, the features the actors read, the plant it
//! was made for and how it compared with the tuned heuristics at selection
//! and on held-out seeds. The tensors are read with candle
//! (`candle_core::safetensors`), checked against the metadata's shape and
//! checksum, then copied out for allocation-free inference (as
//! [`crate::learn::fast`] does for MAPPO actors); [`candle_residual`] evaluates
//! the same networks with `candle_nn::Linear`, which the tests compare.

use super::config::SearchRecipe;
use crate::env::features::{INCOMING_FEATURES, JUNCTION_FEATURES};
use crate::learn::checkpoint::{
    check_checksum, check_layout, checksum_of, corrupt_in, display_name, f32_safetensors,
    read_bytes, read_f32_tensors, read_header, read_meta, save_bytes, structure_hash, MadeFor,
    Skeleton,
};
use crate::learn::{MarlError, Result};
use crate::model::plant::Plant;
use crate::policy::scorer::{Scorer, ScorerShape, ScorerWeights};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// The `format` of every scorer checkpoint this version writes.
pub const FORMAT: &str = "mhs-des-scorer/1";

/// Prefix of every tensor name in the file.
pub(crate) const PREFIX: &str = "scorer.";

/// What the actors read beyond the paper's 45-number observation, in words
/// (stored in every checkpoint).
pub const OBSERVATION: &str = "In(s) and Out(s) of every storage (the paper's observation, unnormalised); \
pallets on each loop (read by the junction rule in real time; not in the 45-number observation); \
per-storage travel time from the incoming point and whether it is on another loop (static layout facts)";

/// One comparison of the selected actors with a tuned heuristic on the same
/// seeds (common random numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// The heuristic (`high`, `medium`).
    pub against: String,
    /// Seeds compared.
    pub seeds: usize,
    /// First seed.
    pub seed_base: u64,
    /// Mean throughput of the actors.
    pub mean: f64,
    /// Mean throughput of the heuristic.
    pub base_mean: f64,
    /// Median of the actors over median of the heuristic.
    pub median_ratio: f64,
    /// Mean paired % improvement.
    pub paired_pct: f64,
    /// Its Student-t 95 % interval.
    pub ci: [f64; 2],
    /// Seeds won.
    pub wins: usize,
    /// Seeds lost.
    pub losses: usize,
}

/// How the recipe ended: which stage's actors it kept and how they compare.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScorerRecord {
    /// `start`, `warm` or `fine`: the candidate the selection kept.
    pub selected: String,
    /// Mean selection-seed throughput of `start`, `warm`, `fine`.
    pub selection_means: Vec<(String, f64)>,
    /// The kept actors against the tuned heuristics on the selection seeds.
    pub selection: Vec<Comparison>,
    /// The same on the held-out seeds (the closing report).
    pub held_out: Vec<Comparison>,
}

/// What a scorer checkpoint records besides its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScorerMeta {
    /// Always [`FORMAT`].
    pub format: String,
    /// The recipe that made it (`search`).
    pub recipe: String,
    /// Layout name.
    pub layout: String,
    /// `plant.layout_hash`, as 16 hex digits.
    pub layout_hash: String,
    /// [`structure_hash`] of the plant, as 16 hex digits: the checkpoint
    /// serves the same plant run for another length.
    pub structure_hash: String,
    /// The actors' sizes.
    pub shape: ScorerShape,
    /// Names of the incoming features.
    pub incoming_features: Vec<String>,
    /// Names of the junction features.
    pub junction_features: Vec<String>,
    /// What the actors read ([`OBSERVATION`]).
    pub observation: String,
    /// Every setting of the recipe.
    pub config: SearchRecipe,
    /// Selection and held-out results.
    pub record: ScorerRecord,
    /// Checksum of the tensors (as MAPPO checkpoints), verified on load.
    pub checksum: String,
    /// The mhs-des version that made it.
    pub version: String,
    /// The points and junctions it serves (absent in older files: then
    /// what-if variants of its layout, by name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skeleton: Option<Skeleton>,
    /// A generalist's training plants (`train --family`): nothing
    /// plant-sized in its weights (each storage's bias and each junction's
    /// threshold come from the plant's static facts, or, in files written
    /// before them, one of each for all; [`crate::learn::search::family`]),
    /// and it serves any plant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub family: Option<Vec<String>>,
}

impl ScorerMeta {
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

/// Rule-shaped actors and their record.
#[derive(Debug, Clone, PartialEq)]
pub struct ScorerModel {
    /// Where it came from (file name, or `... (embedded)`).
    pub origin: String,
    /// Its metadata.
    pub meta: ScorerMeta,
    /// Its weights.
    pub weights: ScorerWeights,
}

/// Whether `bytes` are a safetensors file whose metadata says [`FORMAT`].
pub(crate) fn is_scorer(bytes: &[u8]) -> bool {
    let Ok((_, json)) = read_header(bytes) else {
        return false;
    };
    serde_json::from_str::<serde_json::Value>(&json)
        .ok()
        .and_then(|v| {
            v.get("format")
                .and_then(|f| f.as_str())
                .map(|f| f == FORMAT)
        })
        .unwrap_or(false)
}

impl ScorerModel {
    /// New actors for `plant` with their record (not yet saved).
    pub fn new(
        plant: &Plant,
        weights: ScorerWeights,
        config: SearchRecipe,
        record: ScorerRecord,
    ) -> ScorerModel {
        let mut m = ScorerModel::unbound(weights, config, record);
        m.meta.layout = plant.name.clone();
        m.meta.layout_hash = format!("{:016x}", plant.layout_hash);
        m.meta.structure_hash = format!("{:016x}", structure_hash(plant));
        m.meta.skeleton = Some(Skeleton::of(plant));
        m
    }

    /// A generalist trained on the plants `family` (weights of
    /// [`ScorerShape::general`]), not yet saved.
    pub fn general(
        weights: ScorerWeights,
        family: Vec<String>,
        config: SearchRecipe,
        record: ScorerRecord,
    ) -> ScorerModel {
        let mut m = ScorerModel::unbound(weights, config, record);
        m.meta.recipe = "search --family".into();
        m.meta.family = Some(family);
        m
    }

    /// Actors bound to no plant yet (layout `any`, no hashes).
    fn unbound(weights: ScorerWeights, config: SearchRecipe, record: ScorerRecord) -> ScorerModel {
        ScorerModel {
            origin: String::new(),
            meta: ScorerMeta {
                format: FORMAT.into(),
                recipe: "search".into(),
                layout: "any".into(),
                layout_hash: String::new(),
                structure_hash: String::new(),
                shape: weights.shape,
                incoming_features: INCOMING_FEATURES.iter().map(|s| s.to_string()).collect(),
                junction_features: JUNCTION_FEATURES.iter().map(|s| s.to_string()).collect(),
                observation: OBSERVATION.into(),
                config,
                record,
                checksum: String::new(),
                version: env!("CARGO_PKG_VERSION").into(),
                skeleton: None,
                family: None,
            },
            weights,
        }
    }

    /// Whether it is a generalist (serves any plant).
    pub fn is_general(&self) -> bool {
        self.meta.family.is_some()
    }

    /// The file's bytes (the checksum filled in).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let shape = self.weights.shape;
        let bufs: Vec<(String, Vec<usize>, Vec<u8>)> = shape
            .tensors()
            .into_iter()
            .zip(&self.weights.tensors)
            .map(|((name, dims), vals)| {
                let bytes = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
                (format!("{PREFIX}{name}"), dims, bytes)
            })
            .collect();
        let meta = ScorerMeta {
            checksum: checksum_of(&bufs),
            ..self.meta.clone()
        };
        f32_safetensors(&bufs, &meta)
    }

    /// Writes the checkpoint to `path` atomically (a temporary file in the
    /// same folder, flushed, then renamed over `path`).
    pub fn save(&self, path: &Path) -> Result<()> {
        save_bytes(path, &self.to_bytes()?)
    }

    /// Reads the file at `path` once: its actors if it is a scorer
    /// checkpoint, else `None` (and the bytes, for the caller to read as
    /// another kind of checkpoint).
    pub(crate) fn load_if_scorer(path: &Path) -> Result<std::result::Result<ScorerModel, Vec<u8>>> {
        let bytes = read_bytes(path)?;
        if is_scorer(&bytes) {
            return ScorerModel::from_bytes(&bytes, &path.display().to_string()).map(Ok);
        }
        Ok(Err(bytes))
    }

    /// Reads a scorer checkpoint file.
    pub fn load(path: &Path) -> Result<ScorerModel> {
        ScorerModel::from_bytes(&read_bytes(path)?, &path.display().to_string())
    }

    /// Parses checkpoint bytes; `origin` names them in messages. The header
    /// is checked (format, names, shapes, dtypes) before any tensor is read,
    /// then the checksum.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<ScorerModel> {
        let corrupt = corrupt_in(origin);
        let (header, meta) =
            read_meta(bytes, FORMAT, |m: &ScorerMeta| &m.format).map_err(corrupt)?;
        let want: Vec<(String, Vec<usize>)> = meta
            .shape
            .tensors()
            .into_iter()
            .map(|(n, s)| (format!("{PREFIX}{n}"), s))
            .collect();
        let (raw, vals) = read_f32_tensors(bytes, &header, &want, corrupt)?;
        check_checksum(&raw, &meta.checksum, corrupt)?;
        let mut vals: HashMap<String, Vec<f32>> =
            want.iter().map(|(n, _)| n.clone()).zip(vals).collect();
        let weights =
            ScorerWeights::from_tensors(meta.shape, |n| vals.remove(&format!("{PREFIX}{n}")))
                .map_err(|e| corrupt(e.to_string()))?;
        Ok(ScorerModel {
            origin: origin.to_string(),
            meta,
            weights,
        })
    }

    /// Checks that the actors were made for `plant` (same layout, or the
    /// same structure run for another length, and the same sizes).
    pub fn check_plant(&self, plant: &Plant) -> Result<()> {
        let m = &self.meta;
        if self.is_general() {
            // Plant-agnostic actors: nothing to match.
            return Ok(());
        }
        check_layout(&self.origin, m.made_for(), plant)?;
        let shape = ScorerShape::for_plant(plant, m.shape.hidden);
        if shape != m.shape {
            return Err(MarlError::Mismatch {
                path: self.origin.clone(),
                want: format!(
                    "{} storages, {} junctions",
                    m.shape.storages, m.shape.junctions
                ),
                got: format!("{} storages, {} junctions", shape.storages, shape.junctions),
            });
        }
        Ok(())
    }

    /// The actors as a policy for `plant` (checked first).
    pub fn policy(&self, plant: &Plant) -> Result<Scorer> {
        self.check_plant(plant)?;
        let w = if self.is_general() {
            self.weights
                .broadcast(plant)
                .map_err(|e| MarlError::Internal(e.to_string()))?
        } else {
            self.weights.clone()
        };
        Scorer::new(plant, w, &self.name()).map_err(|e| MarlError::Internal(e.to_string()))
    }

    /// A display name: `scorer(<file stem>)`.
    pub fn name(&self) -> String {
        display_name("scorer", &self.origin)
    }
}

/// A residual network's output `v . relu(W x + c)` computed by candle
/// (`candle_nn::Linear` layers without output bias), for comparing with the
/// copied-out inference. `junction` picks the network.
pub fn candle_residual(w: &ScorerWeights, junction: bool, x: &[f32]) -> Result<f32> {
    use candle_core::{Device, Module, Tensor};
    let (w0, b0, w1) = if junction { (7, 8, 9) } else { (2, 3, 4) };
    let h = w.shape.hidden;
    let dev = Device::Cpu;
    let l0 = candle_nn::Linear::new(
        Tensor::from_vec(w.tensors[w0].clone(), (h, x.len()), &dev)?,
        Some(Tensor::from_vec(w.tensors[b0].clone(), h, &dev)?),
    );
    let l1 = candle_nn::Linear::new(Tensor::from_vec(w.tensors[w1].clone(), (1, h), &dev)?, None);
    let input = Tensor::from_vec(x.to_vec(), (1, x.len()), &dev)?;
    let y = l1.forward(&l0.forward(&input)?.relu()?)?;
    Ok(y.flatten_all()?.to_vec1::<f32>()?[0])
}

/// The shipped scorer checkpoints, one per plant, built into the binary so
/// that `--policy marl` on that plant serves its own actors from any folder:
/// `(layout name, bytes)`.
pub const SHIPPED: &[(&str, &[u8])] = &[
    (
        "three_loop",
        include_bytes!("../../../policies/three_loop/marl.safetensors"),
    ),
    (
        "paper",
        include_bytes!("../../../policies/paper/marl.safetensors"),
    ),
    (
        "ring4",
        include_bytes!("../../../policies/ring4/marl.safetensors"),
    ),
    (
        "family_ring3a",
        include_bytes!("../../../policies/family_ring3a/marl.safetensors"),
    ),
    (
        "family_ring5a",
        include_bytes!("../../../policies/family_ring5a/marl.safetensors"),
    ),
    (
        "family_chain5a",
        include_bytes!("../../../policies/family_chain5a/marl.safetensors"),
    ),
    (
        "holdout_chain4a",
        include_bytes!("../../../policies/holdout_chain4a/marl.safetensors"),
    ),
    (
        "holdout_ring4a",
        include_bytes!("../../../policies/holdout_ring4a/marl.safetensors"),
    ),
];

/// The shipped scorer checkpoint of `plant`, if one was built in for a
/// plant of its name and layout (never read from the working folder).
/// The shipped generalist (`policies/general.safetensors`, made by
/// `train --family`; `docs/results.md` says on which plants and how well):
/// `--policy general`, and `marl` on a plant with no checkpoint of its own.
pub const GENERAL: &[u8] = include_bytes!("../../../policies/general.safetensors");

/// The shipped generalist, read from the binary.
pub fn shipped_general() -> Result<ScorerModel> {
    ScorerModel::from_bytes(GENERAL, "policies/general.safetensors (embedded)")
}

pub(crate) fn shipped_for(plant: &Plant) -> Result<Option<ScorerModel>> {
    let Some((_, bytes)) = SHIPPED.iter().find(|(n, _)| *n == plant.name) else {
        return Ok(None);
    };
    let m = ScorerModel::from_bytes(
        bytes,
        &format!("policies/{}/marl.safetensors (embedded)", plant.name),
    )?;
    // A plant of the same name but another layout keeps the old checkpoint.
    Ok(m.check_plant(plant).is_ok().then_some(m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::features::INCOMING_SCALE;

    fn record() -> ScorerRecord {
        ScorerRecord {
            selected: "fine".into(),
            selection_means: vec![("start".into(), 1.0)],
            selection: vec![],
            held_out: vec![],
        }
    }

    /// Weights of `hidden`-wide residuals for `plant`, parameter i set to
    /// `wave(i)`: none zero, none alike.
    fn weights(plant: &Plant, hidden: usize, wave: fn(f64) -> f64) -> ScorerWeights {
        let shape = ScorerShape::for_plant(plant, hidden);
        let flat: Vec<f64> = (0..shape.dim()).map(|i| wave(i as f64)).collect();
        ScorerWeights::from_flat(shape, &flat).unwrap()
    }

    #[test]
    fn saves_loads_and_refuses_damage() {
        let plant = Plant::three_loop();
        let w = weights(&plant, 4, |i| (i * 0.37).sin());
        let m = ScorerModel::new(&plant, w.clone(), SearchRecipe::default(), record());
        let bytes = m.to_bytes().unwrap();
        assert!(is_scorer(&bytes));
        let back = ScorerModel::from_bytes(&bytes, "t").unwrap();
        assert_eq!(back.weights, w);
        assert_eq!(back.meta.record, record());
        back.check_plant(&plant).unwrap();
        assert!(back.check_plant(&Plant::tiny()).is_err());
        // The same bytes every time.
        assert_eq!(back.to_bytes().unwrap(), bytes);
        // One flipped bit in the last weight.
        let mut bad = bytes.clone();
        let n = bad.len();
        bad[n - 1] ^= 1;
        let e = ScorerModel::from_bytes(&bad, "t").unwrap_err().to_string();
        assert!(e.contains("checksum"), "{e}");
        // Another format word (same length, so the header still parses).
        let at = bytes
            .windows(FORMAT.len())
            .position(|b| b == FORMAT.as_bytes())
            .unwrap();
        let mut other = bytes.clone();
        other[at + FORMAT.len() - 1] = b'9';
        let e = ScorerModel::from_bytes(&other, "t")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!(
                "format \"mhs-des-scorer/9\", this build reads {FORMAT:?}"
            )),
            "{e}"
        );
    }

    #[test]
    fn candle_and_the_copied_out_residual_agree() {
        let plant = Plant::three_loop();
        let w = weights(&plant, 8, |i| (i * 0.61).cos());
        let scorer = Scorer::new(&plant, w.clone(), "t").unwrap();
        let f = [2.0, 3.0, 7.5, 12.0, 1.0, 0.8];
        let x: Vec<f64> = f.iter().zip(INCOMING_SCALE).map(|(a, b)| a * b).collect();
        let fast = scorer.residual_of(false, &x);
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let slow = candle_residual(&w, false, &xf).unwrap();
        assert!((fast - f64::from(slow)).abs() < 1e-4, "{fast} vs {slow}");
    }
}
