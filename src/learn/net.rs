//! Actor and critic networks in candle.
//!
//! Every network is the paper's MLP: three dense layers, hidden width 64,
//! ReLU between them. Actors map an observation to one logit per action
//! (softmax over the masked logits gives the policy); critics map it to one
//! value. Actors are decentralized, one per agent, or one per class when
//! weights are shared (the observation's process id tells agents apart).
//! Critics are centralized: one *joint* critic for all actors, or *separate*
//! critics, one per learning agent class.
//!
//! Variables live in a `BTreeMap` keyed by name, so every iteration over
//! them (initialisation, optimizer, checkpoint) is in name order and a run
//! is reproducible bit for bit. Names: `actor.incoming.{i}.l{0,1,2}.{weight,bias}`,
//! `actor.junction.{i}...`, `critic.{joint|incoming|junction}.l{0,1,2}...`;
//! weights are `[out, in]` as in `candle_nn::Linear`.
//!
//! Option (ours): per-storage incoming actors ([`PerStorage`], see
//! [`super::features`]), the same three layers applied to every storage's
//! row of features, one logit per storage.

use super::{MarlError, Result};
use crate::decision::AgentClass;
use crate::env::JUNCTION_ACTIONS;
use crate::model::plant::Plant;
use crate::rng::Stream;
use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::Linear;
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;

/// Hidden width of every network (the paper's table).
pub(crate) const HIDDEN: usize = 64;

/// Number of dense layers of every network (the paper's table).
pub(crate) const LAYERS: usize = 3;

/// Scale of the actors' last-layer initial weights, so that the initial
/// policy is close to uniform.
pub const ACTOR_OUT_INIT: f32 = 0.01;

/// The two critic designs of the paper.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum CriticDesign {
    /// One critic for all actors.
    Joint,
    /// One critic per learning agent class.
    Separate,
}

impl CriticDesign {
    /// The word used on the command line and in checkpoints.
    pub fn word(self) -> &'static str {
        match self {
            CriticDesign::Joint => "joint",
            CriticDesign::Separate => "separate",
        }
    }

    /// Parses [`CriticDesign::word`].
    pub fn from_word(w: &str) -> Option<CriticDesign> {
        match w {
            "joint" => Some(CriticDesign::Joint),
            "separate" => Some(CriticDesign::Separate),
            _ => None,
        }
    }
}

/// Hidden width of the per-storage incoming actor ([`PerStorage`]): it runs
/// once per storage, so it is narrower than the paper's 64 to cost about as
/// much per decision as the paper's actor.
pub(crate) const PER_STORAGE_HIDDEN: usize = 16;

/// Shape of the per-storage incoming actor (ours, see
/// [`super::features`]): one MLP scores every storage from that storage's
/// row of features.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PerStorage {
    /// Numbers per storage row.
    pub features: usize,
    /// Hidden width.
    pub hidden: usize,
}

/// The sizes of a set of actors and critics: what their weights' shapes
/// are made of (and what a checkpoint records of them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct NetShape {
    /// Observation length.
    pub obs_len: usize,
    /// Hidden width.
    pub hidden: usize,
    /// Incoming agents.
    pub n_incoming: usize,
    /// Junction agents.
    pub n_junction: usize,
    /// Actions of an incoming agent (storages).
    pub incoming_actions: usize,
    /// Actions of a junction agent.
    pub junction_actions: usize,
}

/// The shape of a set of actors and critics for one plant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NetSpec {
    /// The sizes.
    pub shape: NetShape,
    /// Junction agents learn too (hybrid); otherwise they follow the rule.
    pub hybrid: bool,
    /// Incoming agents do not learn: they follow the assistant (only with
    /// `hybrid`; not one of the paper's configurations).
    pub fixed_incoming: bool,
    /// One actor per class instead of one per agent.
    pub share: bool,
    /// Critic design.
    pub critic: CriticDesign,
    /// Incoming actors score each storage from its row of features instead
    /// of mapping the observation to all logits at once (ours; `None`: the
    /// paper's actor).
    pub per_storage: Option<PerStorage>,
}

impl NetSpec {
    /// The spec for `plant`.
    pub fn for_plant(plant: &Plant, hybrid: bool, share: bool, critic: CriticDesign) -> NetSpec {
        NetSpec {
            shape: NetShape {
                obs_len: plant.obs_len(),
                hidden: HIDDEN,
                n_incoming: plant.incoming.len(),
                n_junction: plant.junctions.len(),
                incoming_actions: plant.storages.len(),
                junction_actions: JUNCTION_ACTIONS,
            },
            hybrid: hybrid && !plant.junctions.is_empty(),
            fixed_incoming: false,
            share,
            critic,
            per_storage: None,
        }
    }

    /// The same spec with per-storage incoming actors for `plant`.
    pub fn with_per_storage(mut self, plant: &Plant) -> NetSpec {
        self.per_storage = Some(PerStorage {
            features: super::features::StorageFeatures::new(plant).len(),
            hidden: PER_STORAGE_HIDDEN,
        });
        self
    }

    /// Whether agents of `class` are learned (have actors).
    pub fn learns(&self, class: AgentClass) -> bool {
        match class {
            AgentClass::Incoming => self.shape.n_incoming > 0 && !self.fixed_incoming,
            AgentClass::Junction => self.hybrid,
        }
    }

    /// Number of actors of `class`.
    pub(crate) fn n_actors(&self, class: AgentClass) -> usize {
        let n = match class {
            AgentClass::Incoming => self.shape.n_incoming,
            AgentClass::Junction => self.shape.n_junction,
        };
        if !self.learns(class) {
            0
        } else if self.share {
            n.min(1)
        } else {
            n
        }
    }

    /// Actions of an agent of `class`.
    pub fn n_actions(&self, class: AgentClass) -> usize {
        match class {
            AgentClass::Incoming => self.shape.incoming_actions,
            AgentClass::Junction => self.shape.junction_actions,
        }
    }

    /// The actor (index within its class) of the agent `local` of `class`.
    pub(crate) fn actor_index(&self, local: usize) -> usize {
        if self.share {
            0
        } else {
            local
        }
    }

    /// Name prefix of actor `i` of `class`.
    pub(crate) fn actor_name(class: AgentClass, i: usize) -> String {
        format!("actor.{}.{i}", class.word())
    }

    /// The critics, by name prefix, in order.
    pub(crate) fn critic_names(&self) -> Vec<String> {
        match self.critic {
            CriticDesign::Joint => vec!["critic.joint".into()],
            CriticDesign::Separate => {
                let mut v = Vec::new();
                if self.learns(AgentClass::Incoming) {
                    v.push("critic.incoming".to_string());
                }
                if self.hybrid {
                    v.push("critic.junction".into());
                }
                v
            }
        }
    }

    /// Index (into [`NetSpec::critic_names`]) of the critic of `class`.
    pub(crate) fn critic_index(&self, class: AgentClass) -> usize {
        match (self.critic, class) {
            (CriticDesign::Separate, AgentClass::Junction) => {
                usize::from(self.learns(AgentClass::Incoming))
            }
            _ => 0,
        }
    }

    /// Whether the actors of `class` are per-storage.
    pub(crate) fn is_per_storage(&self, class: AgentClass) -> bool {
        class == AgentClass::Incoming && self.per_storage.is_some()
    }

    /// Every network: (name prefix, (in, out) of each layer), actors first,
    /// by class.
    pub fn networks(&self) -> Vec<(String, [(usize, usize); LAYERS])> {
        let mut v = Vec::new();
        for class in [AgentClass::Incoming, AgentClass::Junction] {
            let dims = match (self.is_per_storage(class), self.per_storage) {
                (true, Some(ps)) => dims(ps.features, ps.hidden, 1),
                _ => dims(self.shape.obs_len, self.shape.hidden, self.n_actions(class)),
            };
            for i in 0..self.n_actors(class) {
                v.push((NetSpec::actor_name(class, i), dims));
            }
        }
        for c in self.critic_names() {
            v.push((c, dims(self.shape.obs_len, self.shape.hidden, 1)));
        }
        v
    }

    /// Every variable's name and shape, sorted by name.
    pub(crate) fn var_shapes(&self) -> BTreeMap<String, Vec<usize>> {
        let mut m = BTreeMap::new();
        for (prefix, d) in self.networks() {
            for (l, (i, o)) in d.into_iter().enumerate() {
                m.insert(format!("{prefix}.l{l}.weight"), vec![o, i]);
                m.insert(format!("{prefix}.l{l}.bias"), vec![o]);
            }
        }
        m
    }

    /// (in, out) of each layer of network `prefix`.
    pub(crate) fn layer_dims(&self, prefix: &str) -> Result<[(usize, usize); LAYERS]> {
        self.networks()
            .into_iter()
            .find(|(n, _)| n == prefix)
            .map(|(_, d)| d)
            .ok_or_else(|| MarlError::Internal(format!("no network {prefix}")))
    }
}

fn dims(input: usize, hidden: usize, out: usize) -> [(usize, usize); LAYERS] {
    [(input, hidden), (hidden, hidden), (hidden, out)]
}

/// One MLP: three `Linear` layers with ReLU between them.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: [Linear; LAYERS],
}

impl Mlp {
    /// Forward pass on a `[batch, in]` tensor (or `[batch, rows, in]`).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.layers[0].forward(x)?.relu()?;
        let h = self.layers[1].forward(&h)?.relu()?;
        Ok(self.layers[2].forward(&h)?)
    }

    /// Logits `[batch, actions]` of an actor: `x` is `[batch, obs]` for the
    /// paper's actor, `[batch, storages, features]` for a per-storage one.
    pub fn logits(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.forward(x)?;
        Ok(if x.rank() == 3 { y.squeeze(2)? } else { y })
    }
}

/// All networks of a [`NetSpec`], as trainable candle variables.
pub struct Nets {
    /// The shape.
    pub spec: NetSpec,
    vars: BTreeMap<String, Var>,
}

impl Nets {
    /// Fresh networks, initialised from `seed` like PyTorch's `Linear`
    /// (uniform in ±1/sqrt(fan_in) for weights and biases), except that
    /// actors' last layers are scaled by [`ACTOR_OUT_INIT`] with zero bias.
    pub fn new(spec: NetSpec, seed: u64) -> Result<Nets> {
        let mut rng = Stream::seed_from_u64(seed ^ 0x6d61_726c_696e_6974);
        let mut vars = BTreeMap::new();
        for (name, shape) in spec.var_shapes() {
            let fan_in = *shape.last().unwrap_or(&1);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let n: usize = shape.iter().product();
            let last_actor = name.starts_with("actor.") && name.contains(".l2.");
            let data: Vec<f32> = (0..n)
                .map(|_| {
                    let u: f32 = rng.gen_range(-bound..bound);
                    match (last_actor, name.ends_with(".bias")) {
                        (true, true) => 0.0,
                        (true, false) => u * ACTOR_OUT_INIT,
                        _ => u,
                    }
                })
                .collect();
            let t = Tensor::from_vec(data, shape.as_slice(), &Device::Cpu)?;
            vars.insert(name, Var::from_tensor(&t)?);
        }
        Ok(Nets { spec, vars })
    }

    /// Fresh networks of `spec` (seeded as [`Nets::new`]) that take every
    /// variable of `from` with the same name and shape (a fine-tune, possibly
    /// on another plant); returns them with the names taken.
    pub(crate) fn new_from(spec: NetSpec, seed: u64, from: &Nets) -> Result<(Nets, Vec<String>)> {
        let mut nets = Nets::new(spec, seed)?;
        let mut taken = Vec::new();
        for (name, var) in nets.vars.iter_mut() {
            if let Some(src) = from.vars.get(name) {
                if src.as_tensor().dims() == var.as_tensor().dims() {
                    *var = Var::from_tensor(&src.as_tensor().copy()?)?;
                    taken.push(name.clone());
                }
            }
        }
        Ok((nets, taken))
    }

    /// Networks from named tensors, which must be exactly the spec's
    /// variables with the spec's shapes (checked).
    pub fn from_tensors(spec: NetSpec, tensors: BTreeMap<String, Tensor>) -> Result<Nets> {
        let want = spec.var_shapes();
        let names_match =
            want.len() == tensors.len() && want.keys().zip(tensors.keys()).all(|(a, b)| a == b);
        if !names_match {
            return Err(MarlError::WrongVariables {
                found: tensors.keys().cloned().collect(),
                expected: want.keys().cloned().collect(),
            });
        }
        let mut vars = BTreeMap::new();
        for (name, t) in tensors {
            if t.dims() != want[&name].as_slice() {
                return Err(MarlError::WrongShape {
                    expected: want[&name].clone(),
                    found: t.dims().to_vec(),
                    name,
                });
            }
            let t = t.to_dtype(DType::F32)?;
            vars.insert(name, Var::from_tensor(&t)?);
        }
        Ok(Nets { spec, vars })
    }

    /// The variables, sorted by name.
    pub(crate) fn vars(&self) -> Vec<Var> {
        self.vars.values().cloned().collect()
    }

    /// The variables by name.
    pub fn named(&self) -> &BTreeMap<String, Var> {
        &self.vars
    }

    /// The MLP with name prefix `prefix` (sharing the variables).
    pub fn mlp(&self, prefix: &str) -> Result<Mlp> {
        let get = |n: String| -> Result<Tensor> {
            self.vars
                .get(&n)
                .map(|v| v.as_tensor().clone())
                .ok_or_else(|| MarlError::Internal(format!("no variable {n}")))
        };
        let layer = |l: usize| -> Result<Linear> {
            Ok(Linear::new(
                get(format!("{prefix}.l{l}.weight"))?,
                Some(get(format!("{prefix}.l{l}.bias"))?),
            ))
        };
        Ok(Mlp {
            layers: [layer(0)?, layer(1)?, layer(2)?],
        })
    }

    /// A variable's values, row-major.
    pub fn values(&self, name: &str) -> Result<Vec<f32>> {
        let v = self
            .vars
            .get(name)
            .ok_or_else(|| MarlError::Internal(format!("no variable {name}")))?;
        Ok(v.as_tensor().flatten_all()?.to_vec1::<f32>()?)
    }
}
