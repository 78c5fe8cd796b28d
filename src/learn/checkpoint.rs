//! Checkpoints: safetensors files with the networks and a metadata record.
//!
//! The file holds every variable of a [`Nets`] (f32, named as in
//! [`crate::learn::net`]) and one metadata entry, `mhs_des`, whose value is
//! the JSON of [`Meta`] (one key, so the header serialises the same way every
//! time and equal networks give equal bytes). Loading reads and checks the
//! header first (format, the set of names, every shape and dtype against the
//! spec the metadata describes) and only then the tensors, so a truncated,
//! foreign or hand-edited file fails with a message instead of loading
//! partially; then the tensors' checksum ([`Meta::checksum`], written by
//! every save) is verified, so a flipped byte in the weights is an error
//! rather than a silently different policy; [`Checkpoint::check_plant`] then
//! compares it with the plant.

use super::net::{CriticDesign, NetShape, NetSpec, Nets, PerStorage};
use super::paper::config::TrainConfig;
use super::{MarlError, Result};
use crate::model::plant::Plant;
use candle_core::{Device, Tensor};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// The `format` field of every checkpoint this version writes.
pub const FORMAT: &str = "mhs-des-marl/1";

/// Largest checkpoint file read (the shipped one is well under 1 MiB).
pub(crate) const MAX_CHECKPOINT_BYTES: u64 = 256 << 20;

/// The metadata key holding [`Meta`].
pub(crate) const META_KEY: &str = "mhs_des";

/// What a checkpoint records besides its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// Always [`FORMAT`].
    pub format: String,
    /// Layout name.
    pub layout: String,
    /// `plant.layout_hash`, as 16 hex digits.
    pub layout_hash: String,
    /// Hash of the layout without its horizon ([`structure_hash`]): a
    /// checkpoint also serves the same plant run for another length
    /// (`--hours`). Absent in older files.
    #[serde(default)]
    pub structure_hash: Option<String>,
    /// The networks' sizes (their keys stand in this record itself).
    #[serde(flatten)]
    pub shape: NetShape,
    /// Class of each agent, by global id (`incoming` / `junction`).
    pub agent_classes: Vec<String>,
    /// Junction agents have actors.
    pub hybrid: bool,
    /// One actor per class.
    pub share: bool,
    /// Incoming agents follow the assistant (no incoming actors).
    #[serde(default)]
    pub fixed_incoming: bool,
    /// `joint` or `separate`.
    pub critic: String,
    /// Per-storage incoming actors: `[features per row, hidden width]`
    /// (ours; absent: the paper's actor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_storage: Option<[usize; 2]>,
    /// The assistant used in training (`none`, `high`, a file...).
    pub assist: String,
    /// Training seed.
    pub seed: u64,
    /// Training episodes done when this checkpoint was taken.
    pub episodes: usize,
    /// Mean evaluation throughput (non-assisted) that selected it.
    pub eval_score: f64,
    /// Number of evaluation seeds behind `eval_score`.
    pub eval_seeds: usize,
    /// Checksum of the tensors ([`tensor_checksum`]) as `fnv1a64:` and 16
    /// hex digits; written by [`Checkpoint::to_bytes`], verified on load.
    /// Absent in files written before it existed (loaded unverified).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksum: Option<String>,
    /// The whole training configuration (absent in files written before
    /// it was stored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<TrainConfig>,
    /// The mhs-des version that trained it (absent in older files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
    /// The points and junctions it serves (absent in older files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skeleton: Option<Skeleton>,
}

impl Meta {
    /// Metadata for networks of `spec` trained on `plant`.
    pub fn new(plant: &Plant, spec: &NetSpec) -> Meta {
        let n = plant.n_agents();
        Meta {
            format: FORMAT.into(),
            layout: plant.name.clone(),
            layout_hash: format!("{:016x}", plant.layout_hash),
            structure_hash: Some(format!("{:016x}", structure_hash(plant))),
            shape: spec.shape,
            agent_classes: (0..n)
                .map(|a| {
                    if a < spec.shape.n_incoming {
                        "incoming"
                    } else {
                        "junction"
                    }
                    .to_string()
                })
                .collect(),
            hybrid: spec.hybrid,
            share: spec.share,
            fixed_incoming: spec.fixed_incoming,
            critic: spec.critic.word().into(),
            per_storage: spec.per_storage.map(|p| [p.features, p.hidden]),
            assist: "none".into(),
            seed: 0,
            episodes: 0,
            eval_score: 0.0,
            eval_seeds: 0,
            checksum: None,
            config: None,
            version: None,
            skeleton: Some(Skeleton::of(plant)),
        }
    }

    /// What it records of the plant it was made for.
    pub(crate) fn made_for(&self) -> MadeFor<'_> {
        MadeFor {
            layout: &self.layout,
            layout_hash: &self.layout_hash,
            structure_hash: self.structure_hash.as_deref(),
            skeleton: self.skeleton.as_ref(),
        }
    }

    /// The network spec this metadata describes.
    pub fn spec(&self) -> std::result::Result<NetSpec, String> {
        let critic = CriticDesign::from_word(&self.critic)
            .ok_or_else(|| format!("unknown critic design {:?}", self.critic))?;
        if self.agent_classes.len() != self.shape.n_incoming + self.shape.n_junction {
            return Err("agent_classes does not list every agent".into());
        }
        Ok(NetSpec {
            shape: self.shape,
            hybrid: self.hybrid,
            share: self.share,
            fixed_incoming: self.fixed_incoming,
            critic,
            per_storage: self
                .per_storage
                .map(|[features, hidden]| PerStorage { features, hidden }),
        })
    }

    /// Checks that the checkpoint was made for `plant`: same layout hash,
    /// observation length, agents and action counts.
    pub fn check_plant(&self, plant: &Plant, origin: &str) -> Result<()> {
        let m = self;
        let mismatch = |want: String, got: String| MarlError::Mismatch {
            path: origin.to_string(),
            want,
            got,
        };
        check_layout(origin, m.made_for(), plant)?;
        let sizes = |obs: usize, ni: usize, nj: usize, ia: usize| {
            format!(
                "{obs} observations, {ni} incoming agents with {ia} actions, {nj} junction agents"
            )
        };
        let want = sizes(
            m.shape.obs_len,
            m.shape.n_incoming,
            m.shape.n_junction,
            m.shape.incoming_actions,
        );
        let got = sizes(
            plant.obs_len(),
            plant.incoming.len(),
            plant.junctions.len(),
            plant.storages.len(),
        );
        if want != got || m.shape.junction_actions != crate::env::JUNCTION_ACTIONS {
            return Err(mismatch(want, got));
        }
        if let Some([f, _]) = m.per_storage {
            let have = super::features::StorageFeatures::new(plant).len();
            if f != have {
                return Err(mismatch(
                    format!("per-storage actors with {f} features per storage"),
                    format!("{have} features per storage"),
                ));
            }
        }
        Ok(())
    }
}

impl Meta {
    /// Checks that the checkpoint's actors can serve `plant`, a plant other
    /// than the one it was trained on (asked for with `--other-layout`).
    ///
    /// Per-storage incoming actors score each storage from its own row of
    /// features, so nothing in their weights counts storages: they need the
    /// same row width (the rows end with one connector load per junction,
    /// so the same number of junctions) and either one shared actor or as
    /// many incoming agents. Actors that read the whole observation (the
    /// paper's incoming actor, junction actors) need the same sizes: as
    /// many agents of each class, storages and observation numbers; they
    /// then read this plant's observation slot by slot (the use: a sweep of
    /// the plant they were trained on, e.g. over its pallet count).
    pub fn check_transfer(&self, plant: &Plant, origin: &str) -> Result<()> {
        let no = |why: String| MarlError::Transfer {
            path: origin.to_string(),
            to: plant.name.clone(),
            why,
        };
        let whole_obs = self.per_storage.is_none() || self.hybrid;
        if whole_obs {
            let same = self.shape.obs_len == plant.obs_len()
                && self.shape.n_incoming == plant.incoming.len()
                && self.shape.n_junction == plant.junctions.len()
                && self.shape.incoming_actions == plant.storages.len();
            if !same {
                return Err(no(format!(
                    "its {} actors read the whole observation ({} numbers: {} incoming agents, {} storages, {} junctions) and this plant's has {} ({}, {}, {}); only per-storage incoming actors move between plants of different sizes",
                    if self.hybrid { "junction" } else { "incoming" },
                    self.shape.obs_len,
                    self.shape.n_incoming,
                    self.shape.incoming_actions,
                    self.shape.n_junction,
                    plant.obs_len(),
                    plant.incoming.len(),
                    plant.storages.len(),
                    plant.junctions.len()
                )));
            }
        }
        if let Some([f, _]) = self.per_storage {
            let have = super::features::StorageFeatures::new(plant).len();
            if f != have {
                return Err(no(format!(
                    "its storage rows have {f} features ({} junctions), this plant's have {have} ({} junctions)",
                    f.saturating_sub(have - plant.junctions.len()),
                    plant.junctions.len()
                )));
            }
            if !self.share && self.shape.n_incoming != plant.incoming.len() {
                return Err(no(format!(
                    "it has one actor per incoming agent ({}) and this plant has {} incoming agents (train with --share for one actor)",
                    self.shape.n_incoming,
                    plant.incoming.len()
                )));
            }
        }
        Ok(())
    }

    /// Checks that the checkpoint serves `plant`: its own plant
    /// ([`Meta::check_plant`]), or with `other_layout` one its actors can
    /// move to ([`Meta::check_transfer`]).
    pub(crate) fn check_serves(
        &self,
        plant: &Plant,
        origin: &str,
        other_layout: bool,
    ) -> Result<()> {
        match self.check_plant(plant, origin) {
            Err(MarlError::Mismatch { .. }) if other_layout => self.check_transfer(plant, origin),
            r => r,
        }
    }

    /// One line on what differs when the checkpoint runs on `plant`
    /// instead of its own plant (`None`: it is its own plant).
    pub fn transfer_note(&self, plant: &Plant) -> Option<String> {
        if self.check_plant(plant, "").is_ok() {
            return None;
        }
        Some(format!(
            "note: running a checkpoint trained on {:?} ({} incoming agents, {} storages) on {:?} ({} incoming agents, {} storages, {} junctions): {}",
            self.layout,
            self.shape.n_incoming,
            self.shape.incoming_actions,
            plant.name,
            plant.incoming.len(),
            plant.storages.len(),
            plant.junctions.len(),
            if self.per_storage.is_some() && !self.hybrid {
                "its per-storage actor scores each of this plant's storages; the connector loads are this plant's, in its junction order"
            } else {
                "its actors read this plant's observation slot by slot"
            }
        ))
    }
}

/// What a per-plant checkpoint's actors are bound to: the names of the
/// plant's incoming, storage and outgoing points and of its junctions, in
/// the order agents and actions are numbered. Rates, demand, pallets,
/// buffers, positions, lengths, speeds and connector caps are not in it:
/// the actors read those from the plant they run on, so every what-if
/// variant of a plant (a sweep's grid point, `--set`, more orders) keeps
/// its checkpoint, and only a plant with other points or junctions needs
/// one of its own.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Skeleton {
    /// Incoming points (incoming agents), in agent order.
    pub incoming: Vec<String>,
    /// Storages (the incoming agents' actions), in action order.
    pub storages: Vec<String>,
    /// Outgoing points.
    pub outgoing: Vec<String>,
    /// Junctions (junction agents), in agent order.
    pub junctions: Vec<String>,
}

impl Skeleton {
    /// The skeleton of `plant`.
    pub fn of(plant: &Plant) -> Skeleton {
        let names = |ids: &[crate::model::ids::PointId]| {
            ids.iter()
                .map(|&p| plant.nodes[plant.points[p].node.index()].name.clone())
                .collect()
        };
        Skeleton {
            incoming: names(&plant.incoming),
            storages: names(&plant.storages),
            outgoing: names(&plant.outgoing),
            junctions: plant
                .junctions
                .iter()
                .map(|j| plant.nodes[j.node.index()].name.clone())
                .collect(),
        }
    }

    /// What differs from `plant`'s skeleton, one clause per kind that
    /// differs (`None`: the same).
    pub fn differences(&self, plant: &Skeleton) -> Option<String> {
        let kinds = [
            ("incoming points", &self.incoming, &plant.incoming),
            ("storages", &self.storages, &plant.storages),
            ("outgoing points", &self.outgoing, &plant.outgoing),
            ("junctions", &self.junctions, &plant.junctions),
        ];
        let clauses: Vec<String> = kinds
            .into_iter()
            .filter(|(_, want, got)| want != got)
            .map(|(kind, want, got)| name_differences(kind, want, got))
            .collect();
        (!clauses.is_empty()).then(|| clauses.join("; "))
    }
}

/// One kind's difference: the names only one side has, else the order.
fn name_differences(kind: &str, want: &[String], got: &[String]) -> String {
    let only = |a: &[String], b: &[String]| -> Vec<String> {
        a.iter().filter(|n| !b.contains(n)).cloned().collect()
    };
    let list = |v: &[String]| {
        const SHOWN: usize = 6;
        let mut s = v[..v.len().min(SHOWN)].join(", ");
        if v.len() > SHOWN {
            s.push_str(&format!(" and {} more", v.len() - SHOWN));
        }
        s
    };
    let (missing, extra) = (only(want, got), only(got, want));
    let mut parts = vec![format!(
        "{kind}: the checkpoint's {}, the plant's {}",
        want.len(),
        got.len()
    )];
    if !missing.is_empty() {
        parts.push(format!("not in the plant: {}", list(&missing)));
    }
    if !extra.is_empty() {
        parts.push(format!("new in the plant: {}", list(&extra)));
    }
    if missing.is_empty() && extra.is_empty() {
        parts.push("the same names in another order".into());
    }
    parts.join(", ")
}

/// FNV-1a hash of the plant's layout (as RON) with the horizon set to 0:
/// equal for the same plant simulated for different lengths.
pub fn structure_hash(plant: &Plant) -> u64 {
    let mut l = plant.layout.clone();
    l.horizon_s = 0.0;
    let text = ron::to_string(&l).unwrap_or_default();
    let mut h: u64 = 0xcbf29ce484222325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// FNV-1a (64 bit) over every tensor in name order: its name, a 0 byte, its
/// dimensions (u64 little-endian) and its f32 little-endian bytes. Any one
/// changed byte changes it (each FNV-1a step is a bijection of the state).
pub fn tensor_checksum<'a>(
    tensors: impl IntoIterator<Item = (&'a str, &'a [usize], &'a [u8])>,
) -> String {
    let mut sorted: Vec<_> = tensors.into_iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut h: u64 = 0xcbf29ce484222325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x100000001b3);
        }
    };
    for (name, dims, data) in sorted {
        eat(name.as_bytes());
        eat(&[0]);
        for &d in dims {
            eat(&(d as u64).to_le_bytes());
        }
        eat(data);
    }
    format!("fnv1a64:{h:016x}")
}

/// f32 tensors as a checkpoint writes them: name, shape, little-endian bytes.
pub(crate) type RawTensor = (String, Vec<usize>, Vec<u8>);

/// [`tensor_checksum`] of raw tensors.
pub(crate) fn checksum_of(bufs: &[RawTensor]) -> String {
    tensor_checksum(
        bufs.iter()
            .map(|(n, s, b)| (n.as_str(), s.as_slice(), b.as_slice())),
    )
}

/// A safetensors file of `bufs` with `meta`'s JSON under [`META_KEY`] (one
/// key, so equal inputs give equal bytes).
pub(crate) fn f32_safetensors<M: Serialize>(bufs: &[RawTensor], meta: &M) -> Result<Vec<u8>> {
    let views = bufs
        .iter()
        .map(|(n, s, b)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| MarlError::Internal(format!("{n}: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    let json = serde_json::to_string(meta).map_err(|e| MarlError::Internal(e.to_string()))?;
    let info = HashMap::from([(META_KEY.to_string(), json)]);
    safetensors::tensor::serialize(views, Some(info))
        .map_err(|e| MarlError::Internal(e.to_string()))
}

/// A checkpoint's safetensors header and the metadata JSON it holds under
/// [`META_KEY`], read before any tensor; the error says what is wrong.
pub(crate) fn read_header(
    bytes: &[u8],
) -> std::result::Result<(safetensors::tensor::Metadata, String), String> {
    let (_, header) =
        SafeTensors::read_metadata(bytes).map_err(|e| format!("bad safetensors header: {e}"))?;
    let json = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_KEY))
        .cloned()
        .ok_or_else(|| format!("no \"{META_KEY}\" metadata (not written by mhs-des train)"))?;
    Ok((header, json))
}

/// Turns a reason into the [`MarlError::Corrupt`] of the checkpoint `origin` names.
pub(crate) fn corrupt_in(origin: &str) -> impl Fn(String) -> MarlError + Copy + '_ {
    move |why| MarlError::Corrupt {
        path: origin.to_string(),
        why,
    }
}

/// A checkpoint's safetensors header ([`read_header`]) and its metadata
/// parsed as `M`, whose format word (`format_of`) must be `format`; the
/// error says what is wrong.
pub(crate) fn read_meta<M: DeserializeOwned>(
    bytes: &[u8],
    format: &str,
    format_of: impl Fn(&M) -> &str,
) -> std::result::Result<(safetensors::tensor::Metadata, M), String> {
    let (header, json) = read_header(bytes)?;
    let meta: M = serde_json::from_str(&json).map_err(|e| format!("bad metadata: {e}"))?;
    let found = format_of(&meta);
    if found != format {
        return Err(format!("format {found:?}, this build reads {format:?}"));
    }
    Ok((header, meta))
}

/// A checkpoint file's bytes (at most [`MAX_CHECKPOINT_BYTES`]).
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    crate::model::ronfile::read_bounded(path, MAX_CHECKPOINT_BYTES).map_err(|reason| {
        MarlError::Io {
            path: path.to_path_buf(),
            reason,
        }
    })
}

/// Writes checkpoint bytes to `path` atomically, creating its folder.
pub(crate) fn save_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |reason| MarlError::Io {
        path: path.to_path_buf(),
        reason,
    };
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
    }
    crate::atomic::write(path, bytes).map_err(io)
}

/// Networks plus metadata.
pub struct Checkpoint {
    /// The record.
    pub meta: Meta,
    /// The networks.
    pub nets: Nets,
}

impl Checkpoint {
    /// The file's bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut bufs: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (name, var) in self.nets.named() {
            let t = var.as_tensor();
            let vals = t.flatten_all()?.to_vec1::<f32>()?;
            let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
            bufs.push((name.clone(), t.dims().to_vec(), bytes));
        }
        let meta = Meta {
            checksum: Some(checksum_of(&bufs)),
            ..self.meta.clone()
        };
        f32_safetensors(&bufs, &meta)
    }

    /// Writes the checkpoint to `path` (atomically: a temporary file, then a rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        save_bytes(path, &self.to_bytes()?)
    }

    /// Reads a checkpoint file.
    pub fn load(path: &Path) -> Result<Checkpoint> {
        Checkpoint::from_bytes(&read_bytes(path)?, &path.display().to_string())
    }

    /// Parses a checkpoint; `origin` names it in messages.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Checkpoint> {
        let corrupt = corrupt_in(origin);
        let (header, meta) = read_meta(bytes, FORMAT, |m: &Meta| &m.format).map_err(corrupt)?;
        let spec = meta.spec().map_err(corrupt)?;
        let want = spec.var_shapes();
        let infos = header.tensors();
        let mut have: Vec<&String> = infos.keys().collect();
        have.sort();
        if have.len() != want.len() || !want.keys().zip(&have).all(|(a, b)| a == *b) {
            let missing: Vec<_> = want.keys().filter(|k| !infos.contains_key(*k)).collect();
            let extra: Vec<_> = have.iter().filter(|k| !want.contains_key(**k)).collect();
            return Err(corrupt(format!("tensor names do not match its metadata (missing {missing:?}, unexpected {extra:?})")));
        }
        for (name, shape) in &want {
            let info = infos[name];
            if info.dtype != Dtype::F32 || &info.shape != shape {
                return Err(corrupt(format!(
                    "{name}: {:?} {:?}, expected F32 {shape:?}",
                    info.dtype, info.shape
                )));
            }
        }
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| corrupt(format!("bad tensor data: {e}")))?;
        if let Some(want_sum) = &meta.checksum {
            let mut views = Vec::new();
            for name in want.keys() {
                let view = st
                    .tensor(name)
                    .map_err(|e| corrupt(format!("{name}: {e}")))?;
                views.push((name.as_str(), view));
            }
            let got = tensor_checksum(views.iter().map(|(n, v)| (*n, v.shape(), v.data())));
            if &got != want_sum {
                return Err(corrupt(format!(
                    "the weights do not match their checksum ({want_sum} recorded, {got} computed): the file was damaged or edited after it was saved"
                )));
            }
        }
        let mut tensors = BTreeMap::new();
        for name in want.keys() {
            let view = st
                .tensor(name)
                .map_err(|e| corrupt(format!("{name}: {e}")))?;
            let vals: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if vals.iter().any(|v| !v.is_finite()) {
                return Err(corrupt(format!("{name}: non-finite weights")));
            }
            tensors.insert(
                name.clone(),
                Tensor::from_vec(vals, view.shape(), &Device::Cpu)?,
            );
        }
        let nets = Nets::from_tensors(spec, tensors).map_err(|e| corrupt(e.to_string()))?;
        Ok(Checkpoint { meta, nets })
    }

    /// Checks that the checkpoint was made for `plant` (see [`Meta::check_plant`]).
    pub fn check_plant(&self, plant: &Plant, origin: &str) -> Result<()> {
        self.meta.check_plant(plant, origin)
    }

    /// Reads a checkpoint and checks it against `plant`.
    pub fn load_for(path: &Path, plant: &Plant) -> Result<Checkpoint> {
        let c = Checkpoint::load(path)?;
        c.check_plant(plant, &path.display().to_string())?;
        Ok(c)
    }
}

/// The tensors `want` (name, shape) of a checkpoint whose header is
/// `header`: refused unless the header lists exactly those, as F32 of those
/// shapes, and every value is finite; then the raw tensors (for the
/// checksum) and the values, both in `want`'s order. `corrupt` words the
/// error.
pub(crate) fn read_f32_tensors(
    bytes: &[u8],
    header: &safetensors::tensor::Metadata,
    want: &[(String, Vec<usize>)],
    corrupt: impl Fn(String) -> MarlError,
) -> Result<(Vec<RawTensor>, Vec<Vec<f32>>)> {
    let infos = header.tensors();
    if infos.len() != want.len() {
        return Err(corrupt(format!(
            "{} tensors, the metadata's sizes have {}",
            infos.len(),
            want.len()
        )));
    }
    for (name, shape) in want {
        match infos.get(name) {
            Some(i) if i.dtype == Dtype::F32 && &i.shape == shape => {}
            Some(i) => {
                return Err(corrupt(format!(
                    "{name}: {:?} {:?}, expected F32 {shape:?}",
                    i.dtype, i.shape
                )))
            }
            None => return Err(corrupt(format!("no tensor {name}"))),
        }
    }
    let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
        .map_err(|e| corrupt(format!("bad tensor data: {e}")))?;
    let (mut raw, mut vals) = (Vec::new(), Vec::new());
    for (name, shape) in want {
        let v = tensors
            .get(name)
            .ok_or_else(|| corrupt(format!("no tensor {name}")))?
            .flatten_all()?
            .to_vec1::<f32>()?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(corrupt(format!("{name}: non-finite weights")));
        }
        raw.push((
            name.clone(),
            shape.clone(),
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ));
        vals.push(v);
    }
    Ok((raw, vals))
}

/// The error for weights whose checksum is not the `recorded` one.
pub(crate) fn check_checksum(
    raw: &[RawTensor],
    recorded: &str,
    corrupt: impl Fn(String) -> MarlError,
) -> Result<()> {
    let got = checksum_of(raw);
    if got != recorded {
        return Err(corrupt(format!(
            "the weights do not match their checksum ({recorded} recorded, {got} computed): the file was damaged or edited after it was saved"
        )));
    }
    Ok(())
}

/// What a checkpoint records of the plant it was made for.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MadeFor<'a> {
    /// Layout name.
    pub layout: &'a str,
    /// Its `layout_hash`, 16 hex digits.
    pub layout_hash: &'a str,
    /// Its [`structure_hash`] (absent in the oldest files).
    pub structure_hash: Option<&'a str>,
    /// Its [`Skeleton`] (absent in files written before it was stored).
    pub skeleton: Option<&'a Skeleton>,
}

/// Refuses `plant` unless a checkpoint at `origin` made for `made` can
/// serve it: the same layout, or any plant with the same [`Skeleton`] (a
/// what-if variant). A file that records no skeleton serves what-if
/// variants that keep its layout's name; the size checks that follow
/// this one still compare the agents and actions.
pub(crate) fn check_layout(origin: &str, made: MadeFor, plant: &Plant) -> Result<()> {
    let hash = format!("{:016x}", plant.layout_hash);
    if made.layout_hash == hash
        || made.structure_hash == Some(format!("{:016x}", structure_hash(plant)).as_str())
    {
        return Ok(());
    }
    let mismatch = |want: String, got: String| MarlError::Mismatch {
        path: origin.to_string(),
        want,
        got,
    };
    match made.skeleton {
        Some(sk) => match sk.differences(&Skeleton::of(plant)) {
            None => Ok(()),
            Some(d) => Err(mismatch(
                format!("the points and junctions of layout {:?}", made.layout),
                format!("layout {:?} ({d})", plant.name),
            )),
        },
        None if made.layout == plant.name => Ok(()),
        None => Err(mismatch(
            format!("layout {:?} (hash {})", made.layout, made.layout_hash),
            format!("layout {:?} (hash {hash})", plant.name),
        )),
    }
}

/// A checkpoint's display name, `kind(<file stem of origin>)`.
pub(crate) fn display_name(kind: &str, origin: &str) -> String {
    let stem = Path::new(origin)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| origin.to_string());
    format!("{kind}({stem})")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_skeleton_names_what_differs_kind_by_kind() {
        let a = Skeleton {
            incoming: names(&["I1"]),
            storages: names(&["S1", "S2"]),
            outgoing: names(&["O1"]),
            junctions: names(&["J1"]),
        };
        assert_eq!(a.differences(&a.clone()), None);
        let swapped = Skeleton {
            storages: names(&["S2", "S1"]),
            ..a.clone()
        };
        let d = a.differences(&swapped).unwrap();
        assert!(d.contains("the same names in another order"), "{d}");
        let other = Skeleton {
            junctions: vec![],
            ..a.clone()
        };
        let d = a.differences(&other).unwrap();
        assert_eq!(
            d,
            "junctions: the checkpoint's 1, the plant's 0, not in the plant: J1"
        );
    }
}
