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
//! Options, off by default (the paper uses none): an entropy bonus
//! (`entropy > 0` adds `entropy * H(pi)` to each actor's objective),
//! advantage normalisation (zero mean, unit variance per actor and update)
//! and gradient-norm clipping (`max_grad_norm`: each minibatch's gradient
//! scaled to at most that global L2 norm before the AdamW step).
//!
//! [`Trainer::prepare`] computes an update's returns, values and
//! advantages once; [`Trainer::update`] runs the epochs and reports CleanRL's
//! diagnostics ([`UpdateStats`]: approx KL and clip fraction over the last
//! epoch, the critics' explained variance before the update, entropy,
//! gradient norm). Cost: one update is a few candle forward/backward passes
//! per minibatch over every transition, about 0.1 s per incoming-only
//! episode of data on one core (the per-storage actor about 3x that).

use super::features::StorageFeatures;
use super::net::{Mlp, NetSpec, Nets};
use super::paper::config::PpoConfig;
use super::rollout::TrainingEpisode;
use super::{MarlError, Result};
use crate::decision::AgentClass;
use crate::model::plant::TICKS_PER_SECOND;
use crate::rng::Stream;
use candle_core::{Device, Tensor, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;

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

/// What one update did: the learner's diagnostics (CleanRL's set).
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
    /// Approximate KL divergence of the updated policy from the collecting
    /// one, `mean((rho - 1) - log rho)` over the last epoch (CleanRL's
    /// `approx_kl`; above ~0.05 the step is too large).
    pub approx_kl: f32,
    /// Fraction of the last epoch's transitions whose ratio left
    /// `[1 - clip, 1 + clip]`.
    pub clip_frac: f32,
    /// Explained variance of the critics before the update,
    /// `1 - Var(R - V) / Var(R)`: 1 is a perfect critic, 0 no better than a
    /// constant, below 0 worse.
    pub explained_variance: f32,
    /// Mean global gradient L2 norm of the minibatches, before clipping.
    pub grad_norm: f32,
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

/// One update's data: per actor, its transitions with their Monte-Carlo
/// returns, advantages and the collecting policy's log-probabilities.
pub struct Batch {
    groups: Vec<Group>,
    /// Transitions in all groups.
    pub transitions: usize,
    /// Fraction of them chosen by the actors (the rest: the assistant).
    pub actor_share: f32,
    /// The critics' explained variance on this data before the update.
    pub explained_variance: f32,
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

/// Population variance of `xs` (0 when empty).
fn variance(xs: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = xs.clone().count() as f64;
    if n == 0.0 {
        return 0.0;
    }
    let m = xs.clone().sum::<f64>() / n;
    xs.map(|x| (x - m) * (x - m)).sum::<f64>() / n
}

/// `1 - Var(y - v) / Var(y)` (0 when `y` is constant or empty).
fn explained_variance(y: &[f32], v: &[f32]) -> f32 {
    let vy = variance(y.iter().map(|&a| a as f64));
    if vy <= 0.0 {
        return 0.0;
    }
    let vr = variance(y.iter().zip(v).map(|(&a, &b)| (a - b) as f64));
    (1.0 - vr / vy) as f32
}

impl Trainer {
    /// A learner for `nets`; `masks[agent]` is each agent's static action mask.
    pub fn new(nets: Nets, cfg: PpoConfig, masks: Vec<Vec<bool>>) -> Result<Trainer> {
        if cfg.epochs == 0 || cfg.minibatches == 0 {
            return Err(MarlError::Config(
                "epochs and minibatches must be at least 1",
            ));
        }
        if cfg
            .max_grad_norm
            .is_some_and(|g| !(g > 0.0 && g.is_finite()))
        {
            return Err(MarlError::Config("max_grad_norm must be positive"));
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
    pub(crate) fn set_features(&mut self, features: StorageFeatures) {
        self.features = Some(features);
    }

    /// The configuration.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// Groups `episodes`' transitions by actor and computes their returns
    /// (Monte-Carlo, per decision or per elapsed time), the critics' values,
    /// the advantages and the collecting policy's log-probabilities.
    pub fn prepare(&self, episodes: &[TrainingEpisode]) -> Result<Batch> {
        let spec: &NetSpec = &self.nets.spec;
        let critics = spec
            .critic_names()
            .iter()
            .map(|c| self.nets.mlp(c))
            .collect::<Result<Vec<_>>>()?;
        let mut groups = Vec::new();
        let mut ret = Vec::new();
        let (mut all_returns, mut all_values) = (Vec::new(), Vec::new());
        for class in [AgentClass::Incoming, AgentClass::Junction] {
            let (first, count) = match class {
                AgentClass::Incoming => (0, spec.shape.n_incoming),
                AgentClass::Junction => (spec.shape.n_incoming, spec.shape.n_junction),
            };
            for g in 0..spec.n_actors(class) {
                let agents: Vec<usize> = (first..first + count)
                    .filter(|a| spec.actor_index(a - first) == g)
                    .collect();
                let rows = self.gather(episodes, (&agents, first), &mut ret)?;
                let sums = (&mut all_returns, &mut all_values);
                if let Some(group) = self.group((class, g), rows, &critics, sums)? {
                    groups.push(group);
                }
            }
        }
        let transitions = groups.iter().map(|g| g.n).sum();
        let own: usize = episodes
            .iter()
            .flat_map(|e| e.traces.iter())
            .map(|t| t.by_actor.iter().filter(|&&b| b).count())
            .sum();
        Ok(Batch {
            groups,
            transitions,
            actor_share: own as f32 / transitions.max(1) as f32,
            explained_variance: explained_variance(&all_returns, &all_values),
        })
    }

    /// The transitions of `agents` (the first of their class is `first`) in
    /// every episode, with their returns; `ret` is scratch.
    fn gather(
        &self,
        episodes: &[TrainingEpisode],
        (agents, first): (&[usize], usize),
        ret: &mut Vec<f32>,
    ) -> Result<Rows> {
        let mut obs = Vec::new();
        let mut actions = Vec::new();
        let mut returns = Vec::new();
        let mut mask_rows = Vec::new();
        let mut assisted = Vec::new();
        let mut locals = Vec::new();
        let mut masked = false;
        for ep in episodes {
            for &a in agents {
                let t = &ep.traces[a];
                if t.rewards.len() != t.actions.len() {
                    return Err(MarlError::Internal(format!(
                        "agent {a}: {} rewards for {} actions",
                        t.rewards.len(),
                        t.actions.len()
                    )));
                }
                match self.cfg.time_horizon_s {
                    Some(h) => {
                        time_discounted_returns(&t.rewards, &t.ticks, h * TICKS_PER_SECOND, ret)
                    }
                    None => discounted_returns(&t.rewards, self.cfg.gamma, ret),
                }
                obs.extend_from_slice(&t.obs);
                actions.extend_from_slice(&t.actions);
                returns.extend_from_slice(ret);
                assisted.extend(t.by_actor.iter().map(|&b| if b { 0.0f32 } else { 1.0 }));
                locals.extend(std::iter::repeat_n(a - first, t.len()));
                let m = &self.masks[a];
                masked |= m.iter().any(|&x| !x);
                for _ in 0..t.len() {
                    mask_rows.extend(m.iter().map(|&x| if x { 0.0f32 } else { -1e9 }));
                }
            }
        }
        Ok(Rows {
            obs,
            actions,
            returns,
            mask_rows,
            assisted,
            locals,
            masked,
        })
    }

    /// Actor `g` of `class`'s training group from its rows: tensors, old log
    /// probabilities, values and advantages. None when it has no rows.
    fn group(
        &self,
        (class, g): (AgentClass, usize),
        rows: Rows,
        critics: &[Mlp],
        (all_returns, all_values): (&mut Vec<f32>, &mut Vec<f32>),
    ) -> Result<Option<Group>> {
        let spec: &NetSpec = &self.nets.spec;
        let dev = Device::Cpu;
        let na = spec.n_actions(class);
        let n = rows.actions.len();
        if n == 0 {
            return Ok(None);
        }
        let actor_in = self.actor_input(class, &rows.obs, &rows.locals)?;
        let obs = Tensor::from_vec(rows.obs, (n, spec.shape.obs_len), &dev)?;
        let actor_in = actor_in.unwrap_or_else(|| obs.clone());
        let actions = Tensor::from_vec(rows.actions, n, &dev)?;
        all_returns.extend_from_slice(&rows.returns);
        let returns = Tensor::from_vec(rows.returns, n, &dev)?;
        let mask = if rows.masked {
            Some(Tensor::from_vec(rows.mask_rows, (n, na), &dev)?)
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
        all_values.extend(v.to_vec1::<f32>()?);
        let mut adv = (&returns - &v)?;
        if self.cfg.adv_norm && n > 1 {
            let mean = adv.mean_all()?;
            let c = adv.broadcast_sub(&mean)?;
            let std = c.sqr()?.mean_all()?.sqrt()?;
            adv = c.broadcast_div(&(std + 1e-8)?)?;
        }
        Ok(Some(Group {
            assisted: Tensor::from_vec(rows.assisted, n, &dev)?,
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
        }))
    }

    /// A per-storage actor's input (a row per storage, from the plant's
    /// features); None for actors that read the observation itself.
    fn actor_input(
        &self,
        class: AgentClass,
        obs: &[f32],
        locals: &[usize],
    ) -> Result<Option<Tensor>> {
        let spec: &NetSpec = &self.nets.spec;
        let dev = Device::Cpu;
        let n = locals.len();
        Ok(if spec.is_per_storage(class) {
            let f = self.features.as_ref().ok_or_else(|| {
                MarlError::Internal("per-storage actors without the plant's features".into())
            })?;
            let (rows, width) = (f.storages(), f.len());
            let mut x = vec![0.0f32; n * rows * width];
            for (i, &local) in locals.iter().enumerate() {
                f.write(
                    local,
                    &obs[i * spec.shape.obs_len..(i + 1) * spec.shape.obs_len],
                    &mut x[i * rows * width..(i + 1) * rows * width],
                );
            }
            Some(Tensor::from_vec(x, (n, rows, width), &dev)?)
        } else {
            None
        })
    }

    /// `epochs` passes of `minibatches` clipped-PPO steps over `batch`;
    /// `rng` shuffles.
    pub fn update(&mut self, batch: &Batch, rng: &mut Stream) -> Result<UpdateStats> {
        let groups = &batch.groups;
        let mut stats = UpdateStats {
            transitions: batch.transitions,
            actor_share: batch.actor_share,
            explained_variance: batch.explained_variance,
            ..UpdateStats::default()
        };
        if groups.is_empty() {
            return Ok(stats);
        }
        let spec = self.nets.spec.clone();
        let critics = spec
            .critic_names()
            .iter()
            .map(|c| self.nets.mlp(c))
            .collect::<Result<Vec<_>>>()?;
        let vars = self.nets.vars();
        stats.entropy = entropy_of(groups)? / stats.transitions as f32;
        let mb = self.cfg.minibatches;
        let eps = self.cfg.clip as f64;
        let mut sums = LastEpoch::default();
        let (mut norm_sum, mut steps) = (0.0f64, 0usize);
        for epoch in 0..self.cfg.epochs {
            let last = epoch + 1 == self.cfg.epochs;
            let perms: Vec<Vec<u32>> = groups
                .iter()
                .map(|g| {
                    let mut p: Vec<u32> = (0..g.n as u32).collect();
                    p.shuffle(rng);
                    p
                })
                .collect();
            for k in 0..mb {
                let m = self.minibatch(groups, (&perms, k), &critics, last)?;
                let Some(loss) = &m.loss else { continue };
                let norm = self.step(loss, &vars)?;
                norm_sum += norm as f64;
                steps += 1;
                if last {
                    m.add_to(&mut sums, eps)?;
                }
            }
            if last {
                stats.policy_loss = sums.pl_sum / mb as f32;
                stats.value_loss = sums.vl_sum / mb as f32;
            }
        }
        stats.approx_kl = (sums.kl_sum / sums.last_n.max(1) as f64) as f32;
        stats.clip_frac = (sums.clipped / sums.last_n.max(1) as f64) as f32;
        stats.grad_norm = (norm_sum / steps.max(1) as f64) as f32;
        Ok(stats)
    }

    /// Minibatch `k` of every group (slices of their permutations `perms`):
    /// the summed loss and, in the last epoch, its parts for the statistics.
    fn minibatch(
        &self,
        groups: &[Group],
        (perms, k): (&[Vec<u32>], usize),
        critics: &[Mlp],
        last: bool,
    ) -> Result<Minibatch> {
        let mb = self.cfg.minibatches;
        let eps = self.cfg.clip as f64;
        let mut loss: Option<Tensor> = None;
        let mut pl_parts = Vec::new();
        let mut vl_parts = Vec::new();
        let mut ratios = Vec::new();
        // Critic sample counts in this minibatch, for the MSE mean.
        let mut critic_n = vec![0usize; critics.len()];
        let mut slices = Vec::with_capacity(groups.len());
        for g in groups {
            let lo = k * g.n / mb;
            let hi = (k + 1) * g.n / mb;
            slices.push((lo, hi));
            critic_n[g.critic] += hi - lo;
        }
        for ((g, p), &(lo, hi)) in groups.iter().zip(perms).zip(&slices) {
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
            let log_ratio = (&lp - old)?;
            let ratio = log_ratio.exp()?;
            if last {
                ratios.push((ratio.detach(), log_ratio.detach()));
            }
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
        Ok(Minibatch {
            loss,
            pl_parts,
            vl_parts,
            ratios,
        })
    }

    /// One optimiser step on `loss`, its gradient clipped to the configured
    /// norm; returns the norm before clipping.
    fn step(&mut self, loss: &Tensor, vars: &[candle_core::Var]) -> Result<f32> {
        let mut grads = loss.backward()?;
        let norm = grad_norm(&grads, vars)?;
        if let Some(max) = self.cfg.max_grad_norm {
            if norm > max {
                let scale = (max / (norm + 1e-6)) as f64;
                for v in vars {
                    if let Some(g) = grads.remove(v) {
                        grads.insert(v, (g * scale)?);
                    }
                }
            }
        }
        self.opt.step(&grads)?;
        Ok(norm)
    }
}

/// The entropy of every group's policy before the update (a diagnostic),
/// summed over transitions.
fn entropy_of(groups: &[Group]) -> Result<f32> {
    let mut ent_sum = 0.0f32;
    for g in groups {
        let lp = log_probs(&g.mlp, &g.actor_in, g.mask.as_ref())?;
        let e = (lp.exp()? * &lp)?
            .sum(1)?
            .neg()?
            .mean_all()?
            .to_scalar::<f32>()?;
        ent_sum += e * g.n as f32;
    }
    Ok(ent_sum)
}

/// One minibatch's loss and, for the statistics, its parts.
struct Minibatch {
    /// None when every group's slice is empty.
    loss: Option<Tensor>,
    pl_parts: Vec<Tensor>,
    vl_parts: Vec<Tensor>,
    /// Ratio and log ratio per group (last epoch only).
    ratios: Vec<(Tensor, Tensor)>,
}

/// Sums over the last epoch's minibatches, for the update's statistics.
#[derive(Default)]
struct LastEpoch {
    pl_sum: f32,
    vl_sum: f32,
    kl_sum: f64,
    clipped: f64,
    last_n: usize,
}

impl Minibatch {
    /// Adds this minibatch's losses, KL and clipped share to `s`.
    fn add_to(&self, s: &mut LastEpoch, eps: f64) -> Result<()> {
        for t in &self.pl_parts {
            s.pl_sum += t.to_scalar::<f32>()?;
        }
        for t in &self.vl_parts {
            s.vl_sum += t.to_scalar::<f32>()?;
        }
        for (ratio, log_ratio) in &self.ratios {
            let kl = ((ratio - 1.0)? - log_ratio)?
                .sum_all()?
                .to_scalar::<f32>()?;
            s.kl_sum += kl as f64;
            let out = ((ratio - 1.0)?.abs()?.gt(eps)?)
                .to_dtype(candle_core::DType::F32)?
                .sum_all()?
                .to_scalar::<f32>()?;
            s.clipped += out as f64;
            s.last_n += ratio.dims1()?;
        }
        Ok(())
    }
}

/// One actor group's transitions, gathered from the episodes.
struct Rows {
    obs: Vec<f32>,
    actions: Vec<u32>,
    returns: Vec<f32>,
    /// Additive action masks (0 or -1e9), a row per transition.
    mask_rows: Vec<f32>,
    /// 1 where the assistant chose (imitation weight), else 0.
    assisted: Vec<f32>,
    /// Each transition's agent, within its class.
    locals: Vec<usize>,
    /// Whether any action is masked.
    masked: bool,
}

/// Global L2 norm of the gradients of `vars` (in their name order, so the
/// sum is the same bits every run).
fn grad_norm(grads: &candle_core::backprop::GradStore, vars: &[candle_core::Var]) -> Result<f32> {
    let mut sq = 0.0f64;
    for v in vars {
        if let Some(g) = grads.get(v) {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    Ok(sq.sqrt() as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explained_variance_by_hand() {
        assert_eq!(explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 1.0);
        assert_eq!(explained_variance(&[1.0, 2.0, 3.0], &[2.0, 2.0, 2.0]), 0.0);
        assert_eq!(explained_variance(&[1.0, 1.0], &[0.0, 5.0]), 0.0);
        assert!(explained_variance(&[1.0, 3.0], &[3.0, 1.0]) < 0.0);
    }

    #[test]
    fn returns_by_hand() {
        let mut out = Vec::new();
        discounted_returns(&[1.0, 0.0, 2.0], 0.5, &mut out);
        assert_eq!(out, vec![1.5, 1.0, 2.0]);
    }
}
