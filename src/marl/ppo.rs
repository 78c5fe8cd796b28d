//! Monte-Carlo multi-agent PPO: returns and the clipped update.
//!
//! For every agent, the return of its decision t is the discounted sum of the
//! rewards of its *own* later decisions, `R_t = r_t + gamma * R_{t+1}`, with
//! `R` after its last decision equal to that decision's reward (the episode
//! ends: no bootstrap). The advantage is `A_t = R_t - V(s_t)`, `V` being the
//! agent's critic (joint, or that of its class) before the update. Each
//! actor maximises the clipped surrogate
//! `min(rho * A, clip(rho, 1 - eps, 1 + eps) * A)` with
//! `rho = pi(a|s) / pi_old(a|s)` over every stored transition of its agents
//! (the assistant's included: "train on all transitions"), and each critic
//! minimises `(V(s) - R)^2`. One loss, the sum of all actors' and critics'
//! (their parameters are disjoint, so this equals separate updates), goes
//! through one AdamW step per minibatch.
//!
//! Options, off by default (the paper uses neither): an entropy bonus
//! (`entropy > 0` adds `entropy * H(pi)` to each actor's objective) and
//! advantage normalisation (zero mean, unit variance per actor and update).

use super::features::StorageFeatures;
use super::net::{Mlp, NetSpec, Nets};
use super::rollout::TrainingEpisode;
use super::{MarlError, Result};
use crate::decision::AgentClass;
use crate::rng::Stream;
use candle_core::{Device, Tensor, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;

/// PPO hyper-parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PpoConfig {
    /// Discount over each agent's decision sequence (paper: 0.99).
    pub gamma: f32,
    /// Discount by elapsed time instead, with this time constant in ticks
    /// (see [`time_discounted_returns`]); `None`: per decision, as the paper.
    pub time_horizon: Option<f64>,
    /// Clipping range epsilon (paper: 0.2).
    pub clip: f32,
    /// AdamW learning rate (paper: 1e-3).
    pub lr: f64,
    /// AdamW weight decay (PyTorch's default, 0.01).
    pub weight_decay: f64,
    /// Passes over each update's transitions.
    pub epochs: usize,
    /// Minibatches per pass (each takes a slice of every actor's data).
    pub minibatches: usize,
    /// Entropy bonus coefficient (0: off).
    pub entropy: f32,
    /// Normalise advantages per actor and update.
    pub adv_norm: bool,
    /// Weight of the critics' loss in the summed loss.
    pub value_coef: f32,
    /// Weight of a behaviour-cloning term, `-imitation * log pi(a|s)` on the
    /// assistant's transitions (0: off, the paper has none).
    pub imitation: f32,
}

impl Default for PpoConfig {
    fn default() -> PpoConfig {
        PpoConfig {
            gamma: 0.99,
            time_horizon: None,
            clip: 0.2,
            lr: 1e-3,
            weight_decay: 0.01,
            epochs: 4,
            minibatches: 4,
            entropy: 0.0,
            adv_norm: false,
            value_coef: 1.0,
            imitation: 0.0,
        }
    }
}

/// Writes the discounted Monte-Carlo returns of `rewards` into `out`.
pub fn discounted_returns(rewards: &[f32], gamma: f32, out: &mut Vec<f32>) {
    out.clear();
    out.resize(rewards.len(), 0.0);
    let mut acc = 0.0f32;
    for (o, &r) in out.iter_mut().zip(rewards).rev() {
        acc = r + gamma * acc;
        *o = acc;
    }
}

/// Discounted returns with the discount applied per elapsed time instead of
/// per decision: `R_k = r_k + exp(-(t_{k+1} - t_k) / horizon) R_{k+1}`
/// (`ticks[k]` the tick of decision k, `horizon` in ticks). A return then
/// weighs the plant's completions by how soon they come, whatever the
/// spacing of the agent's decisions.
pub fn time_discounted_returns(rewards: &[f32], ticks: &[i64], horizon: f64, out: &mut Vec<f32>) {
    out.clear();
    out.resize(rewards.len(), 0.0);
    let mut acc = 0.0f64;
    let n = rewards.len();
    for k in (0..n).rev() {
        let w = if k + 1 < n {
            (-((ticks[k + 1] - ticks[k]) as f64) / horizon).exp()
        } else {
            0.0
        };
        acc = rewards[k] as f64 + w * acc;
        out[k] = acc as f32;
    }
}

/// What one update did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    /// Transitions used.
    pub transitions: usize,
    /// Mean clipped-surrogate loss over the last epoch's minibatches.
    pub policy_loss: f32,
    /// Mean critic MSE over the last epoch's minibatches.
    pub value_loss: f32,
    /// Mean policy entropy on the update's data, before the update.
    pub entropy: f32,
    /// Fraction of the actor's own transitions in the data.
    pub actor_share: f32,
}

struct Group {
    /// 1 where the assistant chose the action (for the imitation term).
    assisted: Tensor,
    mlp: Mlp,
    critic: usize,
    obs: Tensor,
    /// The actor's input: `obs`, or per-storage rows `[n, storages, features]`.
    actor_in: Tensor,
    actions: Tensor,
    returns: Tensor,
    mask: Option<Tensor>,
    logp_old: Tensor,
    adv: Tensor,
    n: usize,
}

/// The learner: networks, optimizer and configuration.
pub struct Trainer {
    /// The networks being trained.
    pub nets: Nets,
    opt: AdamW,
    cfg: PpoConfig,
    masks: Vec<Vec<bool>>,
    features: Option<StorageFeatures>,
}

fn log_probs(mlp: &Mlp, x: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
    let mut logits = mlp.logits(x)?;
    if let Some(m) = mask {
        logits = (logits + m)?;
    }
    Ok(candle_nn::ops::log_softmax(&logits, D::Minus1)?)
}

impl Trainer {
    /// A learner for `nets`; `masks[agent]` is each agent's static action mask.
    pub fn new(nets: Nets, cfg: PpoConfig, masks: Vec<Vec<bool>>) -> Result<Trainer> {
        if cfg.epochs == 0 || cfg.minibatches == 0 {
            return Err(MarlError::Config(
                "epochs and minibatches must be at least 1",
            ));
        }
        let opt = AdamW::new(
            nets.vars(),
            ParamsAdamW {
                lr: cfg.lr,
                weight_decay: cfg.weight_decay,
                ..ParamsAdamW::default()
            },
        )?;
        Ok(Trainer {
            nets,
            opt,
            cfg,
            masks,
            features: None,
        })
    }

    /// Gives the per-storage feature rows of the plant (needed when the
    /// incoming actors are per-storage).
    pub fn set_features(&mut self, features: StorageFeatures) {
        self.features = Some(features);
    }

    /// The configuration.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    fn groups(&self, episodes: &[TrainingEpisode]) -> Result<Vec<Group>> {
        let spec: &NetSpec = &self.nets.spec;
        let dev = Device::Cpu;
        let critics = spec
            .critic_names()
            .iter()
            .map(|c| self.nets.mlp(c))
            .collect::<Result<Vec<_>>>()?;
        let mut groups = Vec::new();
        let mut ret = Vec::new();
        for class in [AgentClass::Incoming, AgentClass::Junction] {
            let (first, count) = match class {
                AgentClass::Incoming => (0, spec.n_incoming),
                AgentClass::Junction => (spec.n_incoming, spec.n_junction),
            };
            let na = spec.n_actions(class);
            for g in 0..spec.n_actors(class) {
                let agents: Vec<usize> = (first..first + count)
                    .filter(|a| spec.actor_index(a - first) == g)
                    .collect();
                let mut obs = Vec::new();
                let mut actions = Vec::new();
                let mut returns = Vec::new();
                let mut mask_rows = Vec::new();
                let mut assisted = Vec::new();
                let mut locals = Vec::new();
                let mut masked = false;
                for ep in episodes {
                    for &a in &agents {
                        let t = &ep.traces[a];
                        if t.rewards.len() != t.actions.len() {
                            return Err(MarlError::Internal(format!(
                                "agent {a}: {} rewards for {} actions",
                                t.rewards.len(),
                                t.actions.len()
                            )));
                        }
                        match self.cfg.time_horizon {
                            Some(h) => time_discounted_returns(&t.rewards, &t.ticks, h, &mut ret),
                            None => discounted_returns(&t.rewards, self.cfg.gamma, &mut ret),
                        }
                        obs.extend_from_slice(&t.obs);
                        actions.extend_from_slice(&t.actions);
                        returns.extend_from_slice(&ret);
                        assisted.extend(t.by_actor.iter().map(|&b| if b { 0.0f32 } else { 1.0 }));
                        locals.extend(std::iter::repeat_n(a - first, t.len()));
                        let m = &self.masks[a];
                        masked |= m.iter().any(|&x| !x);
                        for _ in 0..t.len() {
                            mask_rows.extend(m.iter().map(|&x| if x { 0.0f32 } else { -1e9 }));
                        }
                    }
                }
                let n = actions.len();
                if n == 0 {
                    continue;
                }
                let actor_in = if spec.is_per_storage(class) {
                    let f = self.features.as_ref().ok_or_else(|| {
                        MarlError::Internal(
                            "per-storage actors without the plant's features".into(),
                        )
                    })?;
                    let (rows, width) = (f.storages(), f.len());
                    let mut x = vec![0.0f32; n * rows * width];
                    for (i, &local) in locals.iter().enumerate() {
                        f.write(
                            local,
                            &obs[i * spec.obs_len..(i + 1) * spec.obs_len],
                            &mut x[i * rows * width..(i + 1) * rows * width],
                        );
                    }
                    Some(Tensor::from_vec(x, (n, rows, width), &dev)?)
                } else {
                    None
                };
                let obs = Tensor::from_vec(obs, (n, spec.obs_len), &dev)?;
                let actor_in = actor_in.unwrap_or_else(|| obs.clone());
                let actions = Tensor::from_vec(actions, n, &dev)?;
                let returns = Tensor::from_vec(returns, n, &dev)?;
                let mask = if masked {
                    Some(Tensor::from_vec(mask_rows, (n, na), &dev)?)
                } else {
                    None
                };
                let mlp = self.nets.mlp(&NetSpec::actor_name(class, g))?;
                let critic = spec.critic_index(class);
                let logp_old = log_probs(&mlp, &actor_in, mask.as_ref())?
                    .gather(&actions.unsqueeze(1)?, 1)?
                    .squeeze(1)?
                    .detach();
                let v = critics[critic].forward(&obs)?.squeeze(1)?.detach();
                let mut adv = (&returns - &v)?;
                if self.cfg.adv_norm && n > 1 {
                    let mean = adv.mean_all()?;
                    let c = adv.broadcast_sub(&mean)?;
                    let std = c.sqr()?.mean_all()?.sqrt()?;
                    adv = c.broadcast_div(&(std + 1e-8)?)?;
                }
                groups.push(Group {
                    assisted: Tensor::from_vec(assisted, n, &dev)?,
                    mlp,
                    critic,
                    obs,
                    actor_in,
                    actions,
                    returns,
                    mask,
                    logp_old,
                    adv: adv.detach(),
                    n,
                });
            }
        }
        Ok(groups)
    }

    /// One PPO update on the transitions of `episodes`; `rng` shuffles.
    pub fn update(
        &mut self,
        episodes: &[TrainingEpisode],
        rng: &mut Stream,
    ) -> Result<UpdateStats> {
        let groups = self.groups(episodes)?;
        let mut stats = UpdateStats::default();
        if groups.is_empty() {
            return Ok(stats);
        }
        let spec = self.nets.spec.clone();
        let critics = spec
            .critic_names()
            .iter()
            .map(|c| self.nets.mlp(c))
            .collect::<Result<Vec<_>>>()?;
        stats.transitions = groups.iter().map(|g| g.n).sum();
        let own: usize = episodes
            .iter()
            .flat_map(|e| e.traces.iter())
            .map(|t| t.by_actor.iter().filter(|&&b| b).count())
            .sum();
        stats.actor_share = own as f32 / stats.transitions.max(1) as f32;
        // Entropy before the update (diagnostic).
        let mut ent_sum = 0.0f32;
        for g in &groups {
            let lp = log_probs(&g.mlp, &g.actor_in, g.mask.as_ref())?;
            let e = (lp.exp()? * &lp)?
                .sum(1)?
                .neg()?
                .mean_all()?
                .to_scalar::<f32>()?;
            ent_sum += e * g.n as f32;
        }
        stats.entropy = ent_sum / stats.transitions as f32;
        let mb = self.cfg.minibatches;
        let eps = self.cfg.clip as f64;
        for epoch in 0..self.cfg.epochs {
            let perms: Vec<Vec<u32>> = groups
                .iter()
                .map(|g| {
                    let mut p: Vec<u32> = (0..g.n as u32).collect();
                    p.shuffle(rng);
                    p
                })
                .collect();
            let mut pl_sum = 0.0f32;
            let mut vl_sum = 0.0f32;
            for k in 0..mb {
                let mut loss: Option<Tensor> = None;
                let mut pl_parts = Vec::new();
                let mut vl_parts = Vec::new();
                // Critic sample counts in this minibatch, for the MSE mean.
                let mut critic_n = vec![0usize; critics.len()];
                let mut slices = Vec::with_capacity(groups.len());
                for g in &groups {
                    let lo = k * g.n / mb;
                    let hi = (k + 1) * g.n / mb;
                    slices.push((lo, hi));
                    critic_n[g.critic] += hi - lo;
                }
                for ((g, p), &(lo, hi)) in groups.iter().zip(&perms).zip(&slices) {
                    if hi <= lo {
                        continue;
                    }
                    let idx = Tensor::from_slice(&p[lo..hi], hi - lo, &Device::Cpu)?;
                    let obs = g.obs.index_select(&idx, 0)?;
                    let x = g.actor_in.index_select(&idx, 0)?;
                    let act = g.actions.index_select(&idx, 0)?;
                    let old = g.logp_old.index_select(&idx, 0)?;
                    let adv = g.adv.index_select(&idx, 0)?;
                    let ret = g.returns.index_select(&idx, 0)?;
                    let mask = match &g.mask {
                        Some(m) => Some(m.index_select(&idx, 0)?),
                        None => None,
                    };
                    let lp_all = log_probs(&g.mlp, &x, mask.as_ref())?;
                    let lp = lp_all.gather(&act.unsqueeze(1)?, 1)?.squeeze(1)?;
                    let ratio = (&lp - old)?.exp()?;
                    let s1 = (&ratio * &adv)?;
                    let s2 = (ratio.clamp(1.0 - eps, 1.0 + eps)? * &adv)?;
                    let mut pl = s1.minimum(&s2)?.mean_all()?.neg()?;
                    if self.cfg.imitation > 0.0 {
                        let w = g.assisted.index_select(&idx, 0)?;
                        let bc = (&lp * &w)?.mean_all()?.neg()?;
                        pl = (pl + (bc * self.cfg.imitation as f64)?)?;
                    }
                    if self.cfg.entropy > 0.0 {
                        let ent = (lp_all.exp()? * &lp_all)?.sum(1)?.neg()?.mean_all()?;
                        pl = (pl - (ent * self.cfg.entropy as f64)?)?;
                    }
                    let v = critics[g.critic].forward(&obs)?.squeeze(1)?;
                    let w = (hi - lo) as f64 / critic_n[g.critic] as f64;
                    let vl = ((v - ret)?.sqr()?.mean_all()? * w)?;
                    pl_parts.push(pl.clone());
                    vl_parts.push(vl.clone());
                    let term = (pl + (vl * self.cfg.value_coef as f64)?)?;
                    loss = Some(match loss {
                        None => term,
                        Some(l) => (l + term)?,
                    });
                }
                let Some(loss) = loss else { continue };
                self.opt.backward_step(&loss)?;
                if epoch + 1 == self.cfg.epochs {
                    for t in &pl_parts {
                        pl_sum += t.to_scalar::<f32>()?;
                    }
                    for t in &vl_parts {
                        vl_sum += t.to_scalar::<f32>()?;
                    }
                }
            }
            if epoch + 1 == self.cfg.epochs {
                stats.policy_loss = pl_sum / mb as f32;
                stats.value_loss = vl_sum / mb as f32;
            }
        }
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_by_hand() {
        let mut out = Vec::new();
        discounted_returns(&[1.0, 0.0, 2.0], 0.5, &mut out);
        assert_eq!(out, vec![1.5, 1.0, 2.0]);
    }
}
