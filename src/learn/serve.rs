//! A trained checkpoint as a [`DispatchPolicy`].
//!
//! [`MarlModel`] is a checkpoint's actors, ready for single-sample inference;
//! [`MarlSpec`] is what [`crate::registry::PolicySpec::Trained`] carries for a MAPPO checkpoint: a model,
//! deterministic (argmax) or sampled actions, and the evaluation mode —
//! non-assisted (NA: the actors decide everything) or assisted (the paper's
//! training interleave: on each agent's even decisions the actor, on its odd
//! ones the assistant the checkpoint was trained with).
//!
//! A checkpoint without junction actors (incoming-only training) leaves the
//! junctions to the junction rule.

use super::checkpoint::{Checkpoint, Meta};
use super::fast::{act, act_per_storage, FastActors, Scratch};
use super::features::StorageFeatures;
use super::{MarlError, Result};
use crate::decision::AgentClass;
use crate::decision::{Decision, DispatchPolicy};
use crate::env::action_mask;
use crate::model::plant::Plant;
use crate::policy::{Heuristic, PolicyError};
use crate::rng::Stream;
use std::sync::Arc;

/// A checkpoint's actors and metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct MarlModel {
    /// Where it came from (file name, or `embedded`).
    pub origin: String,
    /// Its metadata.
    pub meta: Meta,
    /// Its actors.
    pub actors: FastActors,
}

impl MarlModel {
    /// Reads a checkpoint file.
    pub fn load(path: &std::path::Path) -> Result<MarlModel> {
        let c = Checkpoint::load(path)?;
        MarlModel::from_checkpoint(&c, &path.display().to_string())
    }

    /// Parses checkpoint bytes; `origin` names them in messages.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<MarlModel> {
        let c = Checkpoint::from_bytes(bytes, origin)?;
        MarlModel::from_checkpoint(&c, origin)
    }

    /// The actors of a checkpoint.
    pub fn from_checkpoint(c: &Checkpoint, origin: &str) -> Result<MarlModel> {
        Ok(MarlModel {
            origin: origin.to_string(),
            meta: c.meta.clone(),
            actors: FastActors::from_nets(&c.nets)?,
        })
    }

    /// Whether junction agents have actors (hybrid training).
    pub fn has_junction_actors(&self) -> bool {
        self.actors.spec.hybrid
    }

    /// Checks the model against `plant` (layout hash and sizes).
    pub fn check_plant(&self, plant: &Plant) -> Result<()> {
        self.meta.check_plant(plant, &self.origin)
    }

    /// A short name: the file stem.
    pub(crate) fn short_name(&self) -> String {
        std::path::Path::new(&self.origin)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.origin.clone())
    }
}

/// A checkpoint as a policy choice: the model and how to use it.
#[derive(Debug, Clone)]
pub struct MarlSpec {
    /// The model.
    pub model: Arc<MarlModel>,
    /// Sample actions instead of argmax.
    pub sample: bool,
    /// Assisted evaluation: interleave the training assistant.
    pub assist: bool,
    /// May run on a plant other than its own, when its actors can move
    /// ([`Meta::check_transfer`]; `--other-layout`).
    pub other_layout: bool,
}

impl PartialEq for MarlSpec {
    fn eq(&self, o: &MarlSpec) -> bool {
        (Arc::ptr_eq(&self.model, &o.model) || self.model == o.model)
            && self.sample == o.sample
            && self.assist == o.assist
            && self.other_layout == o.other_layout
    }
}

impl MarlSpec {
    /// Argmax, non-assisted use of `model`.
    pub fn new(model: Arc<MarlModel>) -> MarlSpec {
        MarlSpec {
            model,
            sample: false,
            assist: false,
            other_layout: false,
        }
    }

    /// A display name, e.g. `marl(marl)` or `marl(x)+assist`.
    pub fn name(&self) -> String {
        let mut s = format!("marl({})", self.model.short_name());
        if self.assist {
            s.push_str("+assist");
        }
        if self.sample {
            s.push_str("+sample");
        }
        s
    }

    /// The policy for agents of `class` on `plant`, which the checkpoint
    /// must fit (checked here, so a policy never meets a plant it was not
    /// made for).
    pub fn build(&self, plant: &Plant, class: AgentClass) -> Result<Box<dyn DispatchPolicy>> {
        self.check_plant(plant)?;
        // The assistant comes from the checkpoint: say so when it fails.
        let assistant_for = |word: &str, plant: &Plant, class| {
            assistant_for(word, plant, class).map_err(|e| MarlError::CheckpointAssistant {
                checkpoint: self.model.origin.clone(),
                word: word.to_string(),
                reason: Box::new(e),
            })
        };
        let learned = self.model.actors.spec.learns(class);
        if !learned {
            if class == AgentClass::Incoming {
                // Junction-only training: incoming agents follow the assistant.
                return assistant_for(&self.model.meta.assist, plant, class)?.ok_or_else(|| {
                    MarlError::Mismatch {
                        path: self.model.origin.clone(),
                        want: "an assistant for its untrained incoming agents".into(),
                        got: "none".into(),
                    }
                });
            }
            return Ok(Box::new(Heuristic::JunctionRule));
        }
        let assistant = if self.assist {
            assistant_for(&self.model.meta.assist, plant, class)?
        } else {
            None
        };
        Ok(Box::new(MarlPolicy::new(
            self.model.clone(),
            plant,
            class,
            self.sample,
            assistant,
            self.other_layout,
        )?))
    }

    /// Checks that the model serves `plant`: its own plant, or with
    /// `other_layout` one its actors can move to.
    pub fn check_plant(&self, plant: &Plant) -> Result<()> {
        check_serves(&self.model, plant, self.other_layout)
    }
}

fn check_serves(model: &MarlModel, plant: &Plant, other_layout: bool) -> Result<()> {
    model.meta.check_serves(plant, &model.origin, other_layout)
}

/// The assistant named `word` (as recorded in a checkpoint) for `class`:
/// `None` for `none`; for junctions, a policy that only decides incoming
/// agents (a heuristic, an incoming-only checkpoint) means the junction rule.
pub(crate) fn assistant_for(
    word: &str,
    plant: &Plant,
    class: AgentClass,
) -> Result<Option<Box<dyn DispatchPolicy>>> {
    if word.eq_ignore_ascii_case("none") {
        return Ok(None);
    }
    let built = match parse_word(word)? {
        Some(m) => m.build(plant, class),
        None => Heuristic::parse(word, plant)
            .and_then(|h| h.build(class))
            .map_err(MarlError::from),
    };
    match built {
        Ok(p) => Ok(Some(p)),
        Err(MarlError::Policy(PolicyError::WrongClass { .. })) if class == AgentClass::Junction => {
            Ok(Some(Box::new(Heuristic::JunctionRule)))
        }
        Err(MarlError::Policy(PolicyError::Unknown(w))) => Err(MarlError::Assistant { word: w }),
        Err(e) => Err(e),
    }
}

/// The actors of one class of a model, optionally interleaved with an
/// assistant (even decisions of each agent: actor; odd: assistant).
pub struct MarlPolicy {
    model: Arc<MarlModel>,
    class: AgentClass,
    sample: bool,
    assistant: Option<Box<dyn DispatchPolicy>>,
    counts: Vec<u32>,
    masks: Vec<Vec<bool>>,
    scratch: Scratch,
    by_actor: bool,
    features: Option<StorageFeatures>,
}

impl MarlPolicy {
    /// The actors of `class` in `model` on `plant` (checked against the
    /// checkpoint, or with `other_layout` against
    /// [`Meta::check_transfer`]); `assistant` takes every odd decision of
    /// each agent if given.
    pub fn new(
        model: Arc<MarlModel>,
        plant: &Plant,
        class: AgentClass,
        sample: bool,
        assistant: Option<Box<dyn DispatchPolicy>>,
        other_layout: bool,
    ) -> Result<MarlPolicy> {
        check_serves(&model, plant, other_layout)?;
        let n = plant.n_agents();
        let mut scratch = model.actors.scratch();
        let features = if model.actors.spec.is_per_storage(class) {
            let f = StorageFeatures::new(plant);
            scratch.rows = vec![0.0; f.storages() * f.len()];
            Some(f)
        } else {
            None
        };
        Ok(MarlPolicy {
            scratch,
            masks: (0..plant.n_agents())
                .map(|a| action_mask(plant, a))
                .collect(),
            model,
            class,
            sample,
            assistant,
            counts: vec![0; n],
            by_actor: true,
            features,
        })
    }

    /// Whether the last decision was the actor's (false: the assistant's).
    pub fn last_by_actor(&self) -> bool {
        self.by_actor
    }
}

impl DispatchPolicy for MarlPolicy {
    fn name(&self) -> String {
        let mut s = format!("marl({})", self.model.short_name());
        if self.assistant.is_some() {
            s.push_str("+assist");
        }
        s
    }

    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let agent = d.pending.agent as usize;
        let k = self.counts[agent];
        self.counts[agent] += 1;
        if let Some(a) = self.assistant.as_mut() {
            if k % 2 == 1 {
                self.by_actor = false;
                return a.decide(d, rng);
            }
        }
        self.by_actor = true;
        let Some(mlp) = self
            .model
            .actors
            .actor(self.class, d.pending.local as usize)
        else {
            return 0;
        };
        if let Some(f) = &self.features {
            f.write(d.pending.local as usize, d.obs, &mut self.scratch.rows);
            return act_per_storage(
                mlp,
                f.len(),
                f.storages(),
                &self.masks[agent],
                self.sample,
                &mut self.scratch,
                rng,
            );
        }
        act(
            mlp,
            d.obs,
            &self.masks[agent],
            self.sample,
            &mut self.scratch,
            rng,
        )
    }
}

/// The shipped checkpoint (`policies/marl.safetensors`), built into the
/// binary so that `--policy marl` works from any directory.
pub const EMBEDDED: &[u8] = include_bytes!("../../policies/marl.safetensors");

/// Where `marl` and `marl.safetensors` point to on disk.
pub(crate) const SHIPPED_PATH: &str = "policies/marl.safetensors";

/// Resolves a policy word to a checkpoint, if it names one: `marl` or
/// `marl.safetensors` (the shipped checkpoint: `policies/marl.safetensors`
/// if present, else the embedded copy), or any `*.safetensors` file.
pub(crate) fn parse_word(word: &str) -> Result<Option<MarlSpec>> {
    let lower = word.to_ascii_lowercase();
    let load =
        |path: &std::path::Path| MarlModel::load(path).map(|m| Some(MarlSpec::new(Arc::new(m))));
    if lower == "marl" || (lower == "marl.safetensors" && !std::path::Path::new(word).exists()) {
        let p = std::path::Path::new(SHIPPED_PATH);
        if p.exists() {
            return load(p);
        }
        if EMBEDDED.is_empty() {
            return Err(MarlError::NoShipped);
        }
        return MarlModel::from_bytes(EMBEDDED, "marl.safetensors (embedded)")
            .map(|m| Some(MarlSpec::new(Arc::new(m))));
    }
    if lower.ends_with(".safetensors") {
        return load(std::path::Path::new(word));
    }
    Ok(None)
}
