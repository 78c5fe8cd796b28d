//! The MAPPO networks: one actor per class, shared by every agent of the
//! class, and the centralised critic.
//!
//! An actor scores rows (`features`): for an incoming agent one row per
//! storage, the storage's logit `beta * warm_pick + mlp(row)`; for a
//! junction one row, the logit of crossing `beta * rule_sign + mlp(row)`
//! against 0 for staying. The MLPs are `FI|FJ -> H -> H -> 1` with tanh,
//! their last layer 0.01 of PyTorch's default scale (CleanRL's small last
//! layer), and `beta` starts where the warm-start heuristic's action has
//! probability 0.9 of being sampled: the untrained actor's argmax *is* the
//! tuned heuristic (so the warm start is exact, not a cloned
//! approximation), and its samples explore around it. The critic is a
//! `G -> Hc -> Hc -> 1` tanh MLP on the global state.
//!
//! Weights live in [`Params`] (plain, sorted by name: what a checkpoint
//! stores and rollouts read through [`FastActors`]) and, while training, in
//! candle [`Var`]s built from them ([`Trainable`]).

use super::features::{widths, FI, FJ};
use super::MappoError;
use crate::decision::AgentClass;
use crate::rng::Stream;
use candle_core::{Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;

/// Probability of the warm heuristic's action in the untrained actor.
pub const WARM_PROBABILITY: f64 = 0.9;

/// The layer sizes of a set of networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Sizes {
    /// Hidden width of both actors.
    pub actor_hidden: usize,
    /// Hidden width of the critic.
    pub critic_hidden: usize,
    /// Inputs of the critic (the plant's global state).
    pub global: usize,
    /// Storages of the plant the `beta` start was set for (only the start
    /// depends on it).
    pub storages: usize,
    /// One critic per class (`critic.incoming.*`, `critic.junction.*`)
    /// instead of one for both (`critic.*`; absent in older files).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub separate_critic: bool,
    /// The actors' rows carry the plant's static facts (`--ppo-facts`;
    /// absent in older files).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub facts: bool,
    /// Junctions of the plant (the length of `junction.agent_bias`; absent
    /// where there is none).
    #[serde(default, skip_serializing_if = "super::is_default")]
    pub junctions: usize,
    /// Each agent has a bias of its own on top of the shared actor
    /// (`--ppo-agent-bias`: `incoming.agent_bias` per storage,
    /// `junction.agent_bias` per junction; absent in older files).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub agent_bias: bool,
}

/// The name suffix of the per-agent biases.
const AGENT_BIAS: &str = ".agent_bias";

/// Named tensors, sorted by name: `(shape, values)`.
pub type Params = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

fn mlp_shapes(prefix: &str, input: usize, hidden: usize, out: &mut Vec<(String, Vec<usize>)>) {
    let dims = [(input, hidden), (hidden, hidden), (hidden, 1)];
    for (l, (i, o)) in dims.into_iter().enumerate() {
        out.push((format!("{prefix}.l{l}.weight"), vec![o, i]));
        out.push((format!("{prefix}.l{l}.bias"), vec![o]));
    }
}

impl Sizes {
    /// Every actor tensor's name and shape.
    pub fn actor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = vec![
            ("incoming.beta".to_string(), vec![1]),
            ("junction.beta".to_string(), vec![1]),
        ];
        let (fi, fj) = widths(self.facts);
        mlp_shapes("incoming", fi, self.actor_hidden, &mut v);
        mlp_shapes("junction", fj, self.actor_hidden, &mut v);
        if self.agent_bias {
            v.push(("incoming.agent_bias".into(), vec![self.storages.max(1)]));
            v.push(("junction.agent_bias".into(), vec![self.junctions.max(1)]));
        }
        v.sort();
        v
    }

    /// Every critic tensor's name and shape.
    pub fn critic_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = Vec::new();
        for prefix in critic_prefixes(self.separate_critic) {
            mlp_shapes(prefix, self.global, self.critic_hidden, &mut v);
        }
        v.sort();
        v
    }

    /// Fresh weights for the actors and the critic from `seed`: uniform in
    /// +-1/sqrt(fan_in) (PyTorch's Linear), the actors' last layers at
    /// 0.01 of it, `beta` at the warm start, the agents' biases at 0 (and
    /// drawing nothing, so the rest is the same with them or without).
    pub fn init(&self, seed: u64) -> (Params, Params) {
        let mut rng = Stream::seed_from_u64(seed ^ 0x6d61_7070_6f5f_696e);
        let mut fill = |shapes: Vec<(String, Vec<usize>)>, last_gain: f32| -> Params {
            let mut p = Params::new();
            for (name, shape) in shapes {
                let n: usize = shape.iter().product();
                let fan_in = *shape.last().unwrap_or(&1) as f32;
                let bound = 1.0 / fan_in.sqrt();
                let gain = if name.contains(".l2.") {
                    last_gain
                } else {
                    1.0
                };
                let vals = if name.ends_with("beta") || name.ends_with(AGENT_BIAS) {
                    vec![0.0; n]
                } else {
                    (0..n)
                        .map(|_| gain * bound * (2.0 * rng.gen::<f32>() - 1.0))
                        .collect()
                };
                p.insert(name, (shape, vals));
            }
            p
        };
        let mut actors = fill(self.actor_shapes(), 0.01);
        let critic = fill(self.critic_shapes(), 1.0);
        let odds = WARM_PROBABILITY / (1.0 - WARM_PROBABILITY);
        let beta_in = (odds * (self.storages.max(2) - 1) as f64).ln() as f32;
        actors.insert("incoming.beta".into(), (vec![1], vec![beta_in]));
        set_junction_start(&mut actors, WARM_PROBABILITY);
        (actors, critic)
    }
}

/// Sets the junction actor's `beta` so that, before its MLP learns, the
/// rule's action has probability `p` (whichever action it is: the logit of
/// crossing is `beta * sign`).
pub fn set_junction_start(actors: &mut Params, p: f64) {
    let beta_j = (p / (1.0 - p)).ln() as f32;
    actors.insert("junction.beta".into(), (vec![1], vec![beta_j]));
}

/// `FI|FJ -> H -> H -> 1` with tanh, weights stored input-major for
/// single-sample loops.
#[derive(Debug, Clone, PartialEq)]
struct FastMlp {
    hidden: usize,
    /// Inputs.
    input: usize,
    /// Per layer: transposed weights (`[in][out]`) and bias.
    layers: [(Vec<f32>, Vec<f32>); 3],
}

impl FastMlp {
    fn from_params(p: &Params, prefix: &str) -> Result<FastMlp, MappoError> {
        let mut layers: [(Vec<f32>, Vec<f32>); 3] = Default::default();
        let (mut hidden, mut input) = (0, 0);
        for (l, slot) in layers.iter_mut().enumerate() {
            let (shape, w) = get(p, &format!("{prefix}.l{l}.weight"))?;
            let (o, i) = (shape[0], shape[1]);
            if l == 0 {
                (hidden, input) = (o, i);
            }
            let mut t = vec![0.0; i * o];
            for r in 0..o {
                for c in 0..i {
                    t[c * o + r] = w[r * i + c];
                }
            }
            let (_, b) = get(p, &format!("{prefix}.l{l}.bias"))?;
            *slot = (t, b.clone());
        }
        Ok(FastMlp {
            hidden,
            input,
            layers,
        })
    }

    /// The output for one input; `h` is scratch of `2 * hidden`.
    fn forward(&self, x: &[f32], h: &mut [f32]) -> f32 {
        let (h0, h1) = h.split_at_mut(self.hidden);
        dense(x, &self.layers[0], h0);
        dense(h0, &self.layers[1], &mut h1[..self.hidden]);
        let mut y = [0.0f32];
        let (wt, b) = &self.layers[2];
        y[0] = b[0];
        for (&hi, &w) in h1[..self.hidden].iter().zip(wt) {
            y[0] += hi * w;
        }
        y[0]
    }
}

/// `y = tanh(W x + b)` with `W` transposed.
fn dense(x: &[f32], (wt, b): &(Vec<f32>, Vec<f32>), y: &mut [f32]) {
    let o = b.len();
    y[..o].copy_from_slice(b);
    for (i, &xi) in x.iter().enumerate() {
        if xi == 0.0 {
            continue;
        }
        for (yj, &w) in y[..o].iter_mut().zip(&wt[i * o..(i + 1) * o]) {
            *yj += xi * w;
        }
    }
    for v in y[..o].iter_mut() {
        *v = v.tanh();
    }
}

fn get<'a>(p: &'a Params, name: &str) -> Result<&'a (Vec<usize>, Vec<f32>), MappoError> {
    p.get(name)
        .ok_or_else(|| MappoError::Corrupt(format!("no tensor {name}")))
}

/// Both actors, ready for allocation-free single-sample inference.
#[derive(Debug, Clone, PartialEq)]
pub struct FastActors {
    incoming: FastMlp,
    incoming_beta: f32,
    junction: FastMlp,
    junction_beta: f32,
    /// Per storage and per junction (empty without `agent_bias`).
    biases: [Vec<f32>; 2],
}

impl FastActors {
    /// From the actors' parameters.
    pub fn new(p: &Params) -> Result<FastActors, MappoError> {
        Ok(FastActors {
            incoming: FastMlp::from_params(p, "incoming")?,
            incoming_beta: get(p, "incoming.beta")?.1[0],
            junction: FastMlp::from_params(p, "junction")?,
            junction_beta: get(p, "junction.beta")?.1[0],
            biases: ["incoming", "junction"].map(|c| {
                p.get(&format!("{c}{AGENT_BIAS}"))
                    .map(|t| t.1.clone())
                    .unwrap_or_default()
            }),
        })
    }

    /// Whether the rows carry the plant's static facts (wider than
    /// [`FI`] and [`FJ`]).
    pub fn facts(&self) -> bool {
        self.incoming.input != FI || self.junction.input != FJ
    }

    /// Scratch for [`FastActors::incoming_logits`] and
    /// [`FastActors::junction_logit`].
    pub fn scratch(&self) -> Vec<f32> {
        vec![0.0; 2 * self.incoming.hidden.max(self.junction.hidden)]
    }

    /// The logit of every storage from its row in `rows` (`fi` each) into
    /// `out`, skipping those `mask` rules out.
    pub fn incoming_logits(&self, rows: &[f32], mask: &[bool], h: &mut [f32], out: &mut [f32]) {
        for (k, (o, &m)) in out.iter_mut().zip(mask).enumerate() {
            if m {
                let fi = self.incoming.input;
                let row = &rows[k * fi..(k + 1) * fi];
                *o = self.incoming_beta * row[fi - 1]
                    + self.incoming.forward(row, h)
                    + self.biases[0].get(k).copied().unwrap_or(0.0);
            }
        }
    }

    /// The logit of crossing (against 0 for staying) from junction
    /// `local`'s row.
    pub fn junction_logit(&self, row: &[f32], local: usize, h: &mut [f32]) -> f32 {
        let fj = self.junction.input;
        self.junction_beta * row[fj - 1]
            + self.junction.forward(&row[..fj], h)
            + self.biases[1].get(local).copied().unwrap_or(0.0)
    }
}

/// The critics' name prefixes: one for both classes, or incoming's and
/// junctions' (in [`AgentClass`] order).
fn critic_prefixes(separate: bool) -> &'static [&'static str] {
    if separate {
        &["critic.incoming", "critic.junction"]
    } else {
        &["critic"]
    }
}

/// One MLP's candle variables.
struct CandleMlp {
    layers: Vec<(Var, Var)>,
}

impl CandleMlp {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        let n = self.layers.len();
        for (l, (w, b)) in self.layers.iter().enumerate() {
            h = h.broadcast_matmul(&w.t()?)?.broadcast_add(b)?;
            if l + 1 < n {
                h = h.tanh()?;
            }
        }
        Ok(h)
    }
}

/// The networks as candle variables, for an update.
pub struct Trainable {
    /// Every variable by name (sorted: the optimiser's order).
    pub vars: BTreeMap<String, Var>,
    incoming: CandleMlp,
    junction: CandleMlp,
    /// One, or one per class.
    critics: Vec<CandleMlp>,
}

impl Trainable {
    /// Variables holding `actors` and `critic`.
    pub fn new(actors: &Params, critic: &Params) -> Result<Trainable, MappoError> {
        let mut vars = BTreeMap::new();
        for (name, (shape, v)) in actors.iter().chain(critic) {
            let t = Tensor::from_vec(v.clone(), shape.as_slice(), &Device::Cpu)?;
            vars.insert(name.clone(), Var::from_tensor(&t)?);
        }
        let mlp = |prefix: &str| -> Result<CandleMlp, MappoError> {
            let mut layers = Vec::new();
            for l in 0..3 {
                let w = vars.get(&format!("{prefix}.l{l}.weight"));
                let b = vars.get(&format!("{prefix}.l{l}.bias"));
                match (w, b) {
                    (Some(w), Some(b)) => layers.push((w.clone(), b.clone())),
                    _ => return Err(MappoError::Corrupt(format!("no layer {prefix}.l{l}"))),
                }
            }
            Ok(CandleMlp { layers })
        };
        let separate = !critic.contains_key("critic.l0.weight");
        let critics = critic_prefixes(separate)
            .iter()
            .map(|p| mlp(p))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Trainable {
            incoming: mlp("incoming")?,
            junction: mlp("junction")?,
            critics,
            vars,
        })
    }

    fn var(&self, name: &str) -> Result<&Var, MappoError> {
        self.vars
            .get(name)
            .ok_or_else(|| MappoError::Corrupt(format!("no tensor {name}")))
    }

    /// Logits `[n, actions]` of class `class` for rows `x` of the agents
    /// `locals` (`[n]`, u32): incoming `[n, storages, FI]` (masked entries
    /// should be added `-inf`-like by the caller), junction `[n, FJ]`
    /// (giving `[n, 2]`: stay 0, cross z).
    pub fn logits(
        &self,
        class: AgentClass,
        x: &Tensor,
        locals: &Tensor,
    ) -> Result<Tensor, MappoError> {
        match class {
            AgentClass::Incoming => {
                let (n, s, f) = x.dims3()?;
                let flat = x.reshape((n * s, f))?;
                let mut y = self.incoming.forward(&flat)?.reshape((n, s))?;
                if let Some(b) = self.vars.get("incoming.agent_bias") {
                    y = y.broadcast_add(&b.as_tensor().narrow(0, 0, s)?.unsqueeze(0)?)?;
                }
                let pick = x.narrow(2, f - 1, 1)?.squeeze(2)?;
                let beta = self.var("incoming.beta")?;
                Ok((y + pick.broadcast_mul(beta.as_tensor())?)?)
            }
            AgentClass::Junction => {
                let (n, f) = x.dims2()?;
                let mut y = self.junction.forward(x)?;
                if let Some(b) = self.vars.get("junction.agent_bias") {
                    y = (y + b.as_tensor().index_select(locals, 0)?.unsqueeze(1)?)?;
                }
                let sign = x.narrow(1, f - 1, 1)?;
                let beta = self.var("junction.beta")?;
                let z = (y + sign.broadcast_mul(beta.as_tensor())?)?;
                Ok(Tensor::cat(
                    &[&Tensor::zeros((n, 1), z.dtype(), z.device())?, &z],
                    1,
                )?)
            }
        }
    }

    /// `class`'s critic's (normalised) values `[n]` of global states
    /// `[n, G]` (the one critic, when it is joint).
    pub fn values(&self, class: AgentClass, g: &Tensor) -> Result<Tensor, MappoError> {
        let k = usize::from(class == AgentClass::Junction).min(self.critics.len() - 1);
        Ok(self.critics[k].forward(g)?.squeeze(1)?)
    }

    /// The variables whose names start with `prefix`, as plain params.
    pub fn params(&self, keep: impl Fn(&str) -> bool) -> Result<Params, MappoError> {
        let mut p = Params::new();
        for (name, v) in &self.vars {
            if keep(name) {
                let t = v.as_tensor();
                p.insert(
                    name.clone(),
                    (t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?),
                );
            }
        }
        Ok(p)
    }
}

/// Whether a parameter name belongs to the critic.
pub fn is_critic(name: &str) -> bool {
    name.starts_with("critic.")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rollouts score with [`FastActors`] and the update with candle:
    /// both must give the same logits, per-agent biases included, or the
    /// PPO ratio's "old" probability is not the behaviour policy's.
    #[test]
    fn fast_and_candle_logits_agree_with_agent_biases() {
        let sizes = Sizes {
            actor_hidden: 5,
            critic_hidden: 4,
            global: 3,
            storages: 4,
            separate_critic: false,
            facts: false,
            junctions: 3,
            agent_bias: true,
        };
        let (mut actors, critic) = sizes.init(7);
        for (name, (_, v)) in actors.iter_mut() {
            if name.ends_with(AGENT_BIAS) {
                assert!(v.iter().all(|&b| b == 0.0), "{name} starts at 0");
                for (k, b) in v.iter_mut().enumerate() {
                    *b = 0.3 * k as f32 - 0.4;
                }
            }
        }
        let (plain, _) = Sizes {
            agent_bias: false,
            junctions: 0,
            ..sizes
        }
        .init(7);
        for (name, t) in &plain {
            assert_eq!(actors.get(name), Some(t), "{name}: the biases drew nothing");
        }
        let fast = FastActors::new(&actors).unwrap();
        let nets = Trainable::new(&actors, &critic).unwrap();
        let (fi, fj) = widths(false);
        let rows: Vec<f32> = (0..4 * fi)
            .map(|i| ((i * 7 % 11) as f32 - 5.0) / 5.0)
            .collect();
        let mut h = fast.scratch();
        let mut want = vec![0.0; 4];
        fast.incoming_logits(&rows, &[true; 4], &mut h, &mut want);
        let x = Tensor::from_vec(rows.clone(), (1, 4, fi), &Device::Cpu).unwrap();
        let no = Tensor::from_vec(vec![0u32], 1, &Device::Cpu).unwrap();
        let got = nets.logits(AgentClass::Incoming, &x, &no).unwrap();
        let got: Vec<f32> = got.flatten_all().unwrap().to_vec1().unwrap();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "incoming {got:?} vs {want:?}");
        }
        let jrow = &rows[..fj];
        let x = Tensor::from_vec([jrow, jrow, jrow].concat(), (3, fj), &Device::Cpu).unwrap();
        let locals = Tensor::from_vec(vec![0u32, 1, 2], 3, &Device::Cpu).unwrap();
        let got = nets.logits(AgentClass::Junction, &x, &locals).unwrap();
        let got: Vec<Vec<f32>> = got.to_vec2().unwrap();
        for (j, g) in got.iter().enumerate() {
            let w = fast.junction_logit(jrow, j, &mut h);
            assert_eq!(g[0], 0.0);
            assert!((g[1] - w).abs() < 1e-5, "junction {j}: {} vs {w}", g[1]);
        }
        assert!(
            (got[2][1] - got[0][1] - 0.6).abs() < 1e-5,
            "each junction its bias"
        );
    }
}
