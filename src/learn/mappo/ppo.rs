//! Returns, advantages and the clipped PPO update of the MAPPO recipe.
//!
//! **Returns along the plant's clock.** The episode's decisions, every
//! agent's, form one sequence in time (`rollout`). Decision `k` earns the
//! plant's completions until decision `k + 1` and discounts what follows by
//! `exp(-dt / horizon_s)` for the `dt` seconds in between, so a return is
//! the completions to come weighted by how soon they come, the same
//! whichever agent decides and however often it does (the paper's
//! per-decision discount paid an agent for stretching the gap to its own
//! next decision). GAE runs along the same sequence with its own time
//! constant (`lambda_s`), and the last decision bootstraps from the
//! critic's value of the state at the horizon (the hour is a measuring
//! window, not the plant's end).
//!
//! **The update** is CleanRL's `ppo.py`: advantages normalised per
//! minibatch (per class), the clipped surrogate, a clipped value loss on
//! normalised returns (a running mean and variance: MAPPO's value
//! normalisation), an entropy bonus, Adam with eps 1e-5, the gradient
//! clipped to a global norm, and the epochs cut short once the approximate
//! KL of the actors' own samples passes the target. Only the actors' own
//! decisions enter the policy loss, so the ratio's "old" probability is
//! always the behaviour policy's: an assistant's decisions (`assist`) and a
//! class that follows its rule (`learn`) are part of the plant the returns
//! run through, and the critic learns their states' values, but no actor is
//! trained on them (treating them as the actor's own would put the actor's
//! probability of an action it did not sample into the ratio).

use super::features::Features;
use super::nets::Params;
use super::nets::Trainable;
use super::rollout::Recording;
use super::{MappoConfig, MappoError};
use crate::decision::AgentClass;
use crate::model::plant::TICKS_PER_SECOND;
use crate::rng::Stream;
use candle_core::{DType, Device, Tensor, D};
use rand::seq::SliceRandom;
use std::collections::BTreeMap;

/// A running mean and variance of the returns (Welford, merged a batch at a
/// time): the critic learns returns in these units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ValueNorm {
    /// Returns seen.
    pub count: f64,
    /// Their mean.
    pub mean: f64,
    /// Their variance.
    pub var: f64,
}

impl Default for ValueNorm {
    fn default() -> ValueNorm {
        ValueNorm {
            count: 0.0,
            mean: 0.0,
            var: 1.0,
        }
    }
}

impl ValueNorm {
    fn std(&self) -> f64 {
        self.var.max(1e-8).sqrt()
    }

    /// Merges a batch of returns.
    pub fn update(&mut self, xs: &[f32]) {
        if xs.is_empty() {
            return;
        }
        let n = xs.len() as f64;
        let m = xs.iter().map(|&x| x as f64).sum::<f64>() / n;
        let v = xs.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n;
        if self.count == 0.0 {
            *self = ValueNorm {
                count: n,
                mean: m,
                var: v,
            };
            return;
        }
        let tot = self.count + n;
        let delta = m - self.mean;
        let mean = self.mean + delta * n / tot;
        let m2 = self.var * self.count + v * n + delta * delta * self.count * n / tot;
        *self = ValueNorm {
            count: tot,
            mean,
            var: m2 / tot,
        };
    }

    fn denorm(&self, v: f32) -> f32 {
        (v as f64 * self.std() + self.mean) as f32
    }

    fn norm(&self, v: f32) -> f32 {
        ((v as f64 - self.mean) / self.std()) as f32
    }
}

/// Per class (incoming, junction): each decision's advantage, return and
/// value before the update.
type ClassTargets = [(Vec<f32>, Vec<f32>, Vec<f32>); 2];

/// One class's samples of a batch as tensors, with their advantages and
/// returns.
struct ClassBatch {
    class: AgentClass,
    n: usize,
    rows: Tensor,
    /// Incoming: 0 where allowed, -1e9 where not (`[n, storages]`).
    mask_add: Option<Tensor>,
    /// The deciding agent of each sample (u32, `[n]`).
    locals: Tensor,
    actions: Tensor,
    global: Tensor,
    adv: Vec<f32>,
    /// Whether each sample is the actor's own (the policy loss's).
    own: Vec<bool>,
    /// Returns, normalised.
    ret_n: Tensor,
    /// The critic's normalised values before the update.
    v_old: Tensor,
    logp_old: Tensor,
    /// Raw returns and values, for the explained variance.
    ret: Vec<f32>,
    val: Vec<f32>,
}

impl ClassBatch {
    /// The samples of `idx` that are the actor's own (the policy loss's).
    fn own_of(&self, idx: impl Iterator<Item = u32>) -> Vec<u32> {
        idx.filter(|&i| self.own[i as usize]).collect()
    }
}

/// One epoch's sums for the diagnostics: per class the approximate KL and
/// the clipped ratios (with their counts), the policy and value losses.
#[derive(Default)]
struct EpochSums {
    kl: [(f64, usize); 2],
    clipped: [(f64, usize); 2],
    pl: f32,
    vl: f32,
}

/// What one update did, CleanRL's diagnostics.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UpdateStats {
    /// Decisions in the batch, per class (incoming, junction).
    pub decisions: [usize; 2],
    /// Approximate KL of the last epoch run, per class.
    pub approx_kl: [f32; 2],
    /// Fraction of clipped ratios in the last epoch run, per class.
    pub clip_frac: [f32; 2],
    /// Mean entropy of the actors over their own decisions of the batch
    /// before the update, per class (0 where a class has none).
    pub entropy: [f32; 2],
    /// Explained variance of the critic before the update, per class.
    pub explained_variance: [f32; 2],
    /// Value loss (normalised units) of the last epoch run.
    pub value_loss: f32,
    /// Policy loss of the last epoch run.
    pub policy_loss: f32,
    /// Epochs run (fewer than configured when the KL target stopped them).
    pub epochs: usize,
    /// Mean gradient norm before clipping.
    pub grad_norm: f32,
    /// The learning rate used.
    pub lr: f64,
    /// The entropy coefficient used (the incoming actor's, and the
    /// junction actor's unless `entropy_coef_junction`).
    pub entropy_coef: f32,
    /// The junction actor's, where the run gave it apart
    /// (`MappoConfig::entropy_junction`; absent in older files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy_coef_junction: Option<f32>,
}

/// Adam's moments and step count (bias-corrected Adam, no weight decay),
/// kept as plain numbers so that a run's state can be saved and resumed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AdamState {
    /// Steps taken.
    pub t: u64,
    /// First moments, by variable name.
    pub m: Params,
    /// Second moments, by variable name.
    pub v: Params,
}

/// Adam over the networks' variables.
struct Adam {
    t: u64,
    moments: BTreeMap<String, (Tensor, Tensor)>,
    lr: f64,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
/// CleanRL's Adam epsilon.
const ADAM_EPS: f64 = 1e-5;

impl Adam {
    fn new(nets: &Trainable, state: &AdamState) -> Result<Adam, MappoError> {
        let mut moments = BTreeMap::new();
        for (name, var) in &nets.vars {
            let zeros = || var.as_tensor().zeros_like();
            let load = |p: &Params| -> Result<Tensor, MappoError> {
                match p.get(name) {
                    Some((shape, v)) => Ok(Tensor::from_slice(v, shape.as_slice(), &Device::Cpu)?),
                    None => Ok(zeros()?),
                }
            };
            moments.insert(name.clone(), (load(&state.m)?, load(&state.v)?));
        }
        Ok(Adam {
            t: state.t,
            moments,
            lr: 0.0,
        })
    }

    fn step(
        &mut self,
        nets: &Trainable,
        grads: &candle_core::backprop::GradStore,
    ) -> Result<(), MappoError> {
        self.t += 1;
        let c1 = 1.0 - BETA1.powi(self.t as i32);
        let c2 = 1.0 - BETA2.powi(self.t as i32);
        for (name, var) in &nets.vars {
            let Some(g) = grads.get(var) else { continue };
            let Some((m, v)) = self.moments.get_mut(name) else {
                continue;
            };
            *m = (m.affine(BETA1, 0.0)? + g.affine(1.0 - BETA1, 0.0)?)?;
            *v = (v.affine(BETA2, 0.0)? + g.sqr()?.affine(1.0 - BETA2, 0.0)?)?;
            let mhat = m.affine(1.0 / c1, 0.0)?;
            let vhat = v.affine(1.0 / c2, 0.0)?;
            let delta = (mhat / (vhat.sqrt()? + ADAM_EPS)?)?.affine(self.lr, 0.0)?;
            var.set(&(var.as_tensor() - delta)?)?;
        }
        Ok(())
    }

    fn state(&self) -> Result<AdamState, MappoError> {
        let mut s = AdamState {
            t: self.t,
            ..AdamState::default()
        };
        for (name, (m, v)) in &self.moments {
            let plain = |t: &Tensor| -> Result<(Vec<usize>, Vec<f32>), MappoError> {
                Ok((t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?))
            };
            s.m.insert(name.clone(), plain(m)?);
            s.v.insert(name.clone(), plain(v)?);
        }
        Ok(s)
    }
}

/// The learner's state between updates: the networks, the optimiser, the
/// value normalisation.
pub struct Learner {
    /// The networks.
    pub nets: Trainable,
    opt: Adam,
    /// The returns' running normalisation.
    pub value_norm: ValueNorm,
    cfg: MappoConfig,
}

fn t1(v: Vec<f32>) -> Result<Tensor, MappoError> {
    let n = v.len();
    Ok(Tensor::from_vec(v, n, &Device::Cpu)?)
}

fn explained_variance(ret: &[f32], val: &[f32]) -> f32 {
    let n = ret.len() as f64;
    if n < 2.0 {
        return f32::NAN;
    }
    let m = ret.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = ret.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n;
    let r: Vec<f64> = ret.iter().zip(val).map(|(&a, &b)| (a - b) as f64).collect();
    let rm = r.iter().sum::<f64>() / n;
    let rv = r.iter().map(|x| (x - rm).powi(2)).sum::<f64>() / n;
    if var == 0.0 {
        f32::NAN
    } else {
        (1.0 - rv / var) as f32
    }
}

impl Learner {
    /// A learner over `nets` with Adam's state `adam` and the returns'
    /// normalisation `value_norm` (both default for a fresh run).
    pub fn new(
        nets: Trainable,
        adam: &AdamState,
        value_norm: ValueNorm,
        cfg: &MappoConfig,
    ) -> Result<Learner, MappoError> {
        Ok(Learner {
            opt: Adam::new(&nets, adam)?,
            nets,
            value_norm,
            cfg: cfg.clone(),
        })
    }

    /// Adam's state now.
    pub fn adam_state(&self) -> Result<AdamState, MappoError> {
        self.opt.state()
    }

    /// `class`'s critic's raw values of `global` states (`g` numbers each).
    fn values_raw(
        &self,
        class: AgentClass,
        global: &[f32],
        g: usize,
    ) -> Result<Vec<f32>, MappoError> {
        let n = global.len() / g.max(1);
        if n == 0 {
            return Ok(Vec::new());
        }
        let t = Tensor::from_slice(global, (n, g), &Device::Cpu)?;
        let v = self.nets.values(class, &t)?.to_vec1::<f32>()?;
        Ok(v.into_iter().map(|x| self.value_norm.denorm(x)).collect())
    }

    /// Advantages and returns of every decision of `eps`, per class, in
    /// the order of the episodes and then of each class's samples.
    fn advantages(&self, eps: &[Recording], g: usize) -> Result<ClassTargets, MappoError> {
        let mut out: ClassTargets = Default::default();
        let (tau, tau_l) = (self.cfg.horizon_s, self.cfg.lambda_s);
        for ep in eps {
            let vals = [
                self.values_raw(AgentClass::Incoming, &ep.incoming.global, g)?,
                self.values_raw(AgentClass::Junction, &ep.junction.global, g)?,
            ];
            // The horizon's bootstrap is the last decider's critic's.
            let last = match ep.steps.last() {
                Some(s) if s.junction => AgentClass::Junction,
                _ => AgentClass::Incoming,
            };
            let v_end = self
                .values_raw(last, &ep.end_global, g)?
                .first()
                .copied()
                .unwrap_or(0.0);
            let class_n = [ep.incoming.len(), ep.junction.len()];
            let mut adv = [vec![0.0f32; class_n[0]], vec![0.0f32; class_n[1]]];
            let mut next_v = v_end;
            let mut next_tick = ep.end_tick;
            let mut next_done = ep.throughput;
            let mut a_next = 0.0f64;
            for s in ep.steps.iter().rev() {
                let c = usize::from(s.junction);
                let i = s.index as usize;
                let v = vals[c][i];
                let dt = (next_tick - s.tick) as f64 / TICKS_PER_SECOND;
                let disc = (-dt / tau).exp();
                let lam = (-dt / tau_l).exp();
                let r = (next_done - s.completions) as f64;
                let delta = r + disc * next_v as f64 - v as f64;
                let a = delta + disc * lam * a_next;
                adv[c][i] = a as f32;
                a_next = a;
                next_v = v;
                next_tick = s.tick;
                next_done = s.completions;
            }
            for c in 0..2 {
                let (av, rv, vv) = &mut out[c];
                for (a, v) in adv[c].iter().zip(&vals[c]) {
                    av.push(*a);
                    rv.push(a + v);
                    vv.push(*v);
                }
            }
        }
        Ok(out)
    }

    /// Builds one class's batch (None when it has no samples).
    fn class_batch<'e>(
        &self,
        class: AgentClass,
        eps: &'e [Recording],
        feats: &Features,
        (adv, ret, val): (Vec<f32>, Vec<f32>, Vec<f32>),
    ) -> Result<Option<ClassBatch>, MappoError> {
        let dev = Device::Cpu;
        let pick = |r: &'e Recording| -> &'e super::rollout::Samples {
            match class {
                AgentClass::Incoming => &r.incoming,
                AgentClass::Junction => &r.junction,
            }
        };
        let n: usize = eps.iter().map(|e| pick(e).len()).sum();
        if n == 0 {
            return Ok(None);
        }
        let g = feats.global_len();
        let mut rows = Vec::new();
        let mut global = Vec::with_capacity(n * g);
        let mut actions = Vec::with_capacity(n);
        let mut locals = Vec::with_capacity(n);
        let mut own = Vec::with_capacity(n);
        for e in eps {
            let s = pick(e);
            own.extend_from_slice(&s.own);
            rows.extend_from_slice(&s.rows);
            global.extend_from_slice(&s.global);
            actions.extend_from_slice(&s.actions);
            locals.extend_from_slice(&s.locals);
        }
        let ns = feats.storages();
        let (rows, mask_add) = match class {
            AgentClass::Incoming => {
                let mut m = Vec::with_capacity(n * ns);
                for &l in &locals {
                    m.extend(
                        feats
                            .mask(l as usize)
                            .iter()
                            .map(|&ok| if ok { 0.0f32 } else { -1e9 }),
                    );
                }
                (
                    Tensor::from_vec(rows, (n, ns, feats.fi()), &dev)?,
                    Some(Tensor::from_vec(m, (n, ns), &dev)?),
                )
            }
            AgentClass::Junction => {
                let f = rows.len() / n;
                (Tensor::from_vec(rows, (n, f), &dev)?, None)
            }
        };
        let actions = Tensor::from_vec(actions, n, &dev)?;
        let global = Tensor::from_vec(global, (n, g), &dev)?;
        let locals = Tensor::from_vec(locals, n, &dev)?;
        let logp_old = self
            .log_probs(class, (&rows, &locals), mask_add.as_ref(), &actions)?
            .0
            .detach();
        let v_old = self.nets.values(class, &global)?.detach();
        let ret_n = t1(ret.iter().map(|&r| self.value_norm.norm(r)).collect())?;
        Ok(Some(ClassBatch {
            class,
            n,
            rows,
            mask_add,
            locals,
            actions,
            global,
            adv,
            own,
            ret_n,
            v_old,
            logp_old,
            ret,
            val,
        }))
    }

    /// Log-probabilities of `actions` and the entropies, per sample of
    /// `rows` and their agents.
    fn log_probs(
        &self,
        class: AgentClass,
        (rows, locals): (&Tensor, &Tensor),
        mask_add: Option<&Tensor>,
        actions: &Tensor,
    ) -> Result<(Tensor, Tensor), MappoError> {
        let mut logits = self.nets.logits(class, rows, locals)?;
        if let Some(m) = mask_add {
            logits = (logits + m)?;
        }
        let lp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
        let ent = (lp.exp()? * &lp)?.sum(D::Minus1)?.neg()?;
        let a = lp.gather(&actions.unsqueeze(1)?, 1)?.squeeze(1)?;
        Ok((a, ent))
    }

    /// One PPO update on the episodes `eps` of `feats`'s plant; `frac` is
    /// how far through training it is (0 first, towards 1 last), for the
    /// learning-rate and entropy schedules; `policy` false fits the critic
    /// alone (the warm-up before the first policy step).
    pub fn update(
        &mut self,
        eps: &[Recording],
        feats: &Features,
        frac: f64,
        policy: bool,
        rng: &mut Stream,
    ) -> Result<UpdateStats, MappoError> {
        let cfg = self.cfg.clone();
        let g = feats.global_len();
        let [inc, jun] = self.advantages(eps, g)?;
        let mut all_ret: Vec<f32> = inc.1.clone();
        all_ret.extend_from_slice(&jun.1);
        self.value_norm.update(&all_ret);
        let batches: Vec<ClassBatch> = [
            self.class_batch(AgentClass::Incoming, eps, feats, inc)?,
            self.class_batch(AgentClass::Junction, eps, feats, jun)?,
        ]
        .into_iter()
        .flatten()
        .collect();
        let lr = cfg.lr * (1.0 - frac).max(0.0);
        let anneal = |e: f32| (e as f64 * (1.0 - frac).max(0.0)) as f32;
        let ent_coef = [
            anneal(cfg.entropy),
            anneal(cfg.entropy_junction.unwrap_or(cfg.entropy)),
        ];
        self.opt.lr = lr;
        let mut st = UpdateStats {
            lr,
            entropy_coef: ent_coef[0],
            entropy_coef_junction: cfg.entropy_junction.map(|_| ent_coef[1]),
            ..UpdateStats::default()
        };
        self.batch_stats(&batches, &mut st)?;
        let epochs = if policy {
            cfg.epochs
        } else {
            cfg.critic_warmup_epochs
        };
        let (mut norm_sum, mut steps) = (0.0f64, 0usize);
        for epoch in 0..epochs {
            let perms: Vec<Vec<u32>> = batches
                .iter()
                .map(|b| {
                    let mut p: Vec<u32> = (0..b.n as u32).collect();
                    p.shuffle(rng);
                    p
                })
                .collect();
            let mut sums = EpochSums::default();
            for k in 0..cfg.minibatches {
                let parts = (&batches[..], &perms[..], k);
                if let Some(l) = self.minibatch_loss(parts, policy, &ent_coef, &mut sums)? {
                    norm_sum += self.step(&l)? as f64;
                    steps += 1;
                }
            }
            st.epochs = epoch + 1;
            st.value_loss = sums.vl;
            st.policy_loss = sums.pl;
            for c in 0..2 {
                st.approx_kl[c] = (sums.kl[c].0 / sums.kl[c].1.max(1) as f64) as f32;
                st.clip_frac[c] = (sums.clipped[c].0 / sums.clipped[c].1.max(1) as f64) as f32;
            }
            if policy {
                if let Some(t) = cfg.target_kl {
                    if st.approx_kl.iter().any(|&k| k > t) {
                        break;
                    }
                }
            }
        }
        st.grad_norm = (norm_sum / steps.max(1) as f64) as f32;
        Ok(st)
    }

    /// The loss of minibatch `k` of every class's batch (shuffled by
    /// `perms`): the value loss on all its samples, the policy loss and
    /// entropy bonus (`ent_coef` per class) on the actor's own, where
    /// `policy`; `None` where no class has a sample in it.
    fn minibatch_loss(
        &self,
        (batches, perms, k): (&[ClassBatch], &[Vec<u32>], usize),
        policy: bool,
        ent_coef: &[f32; 2],
        sums: &mut EpochSums,
    ) -> Result<Option<Tensor>, MappoError> {
        let cfg = &self.cfg;
        let mut loss: Option<Tensor> = None;
        for (b, perm) in batches.iter().zip(perms) {
            let (lo, hi) = (k * b.n / cfg.minibatches, (k + 1) * b.n / cfg.minibatches);
            if hi <= lo {
                continue;
            }
            let idx: Vec<u32> = perm[lo..hi].to_vec();
            let idx_t = Tensor::from_vec(idx.clone(), idx.len(), &Device::Cpu)?;
            let vl = self.value_loss(b, &idx_t)?;
            sums.vl += vl.to_scalar::<f32>()? / cfg.minibatches as f32;
            let mut part = vl.affine(cfg.value_coef as f64, 0.0)?;
            let mine: Vec<u32> = idx.iter().copied().filter(|&i| b.own[i as usize]).collect();
            if policy && !mine.is_empty() {
                let mine_t = if mine.len() == idx.len() {
                    idx_t.clone()
                } else {
                    Tensor::from_vec(mine.clone(), mine.len(), &Device::Cpu)?
                };
                let (pl, bonus) = self.policy_loss(b, (&mine, &mine_t), ent_coef, sums)?;
                part = ((part + pl)? - bonus)?;
            }
            loss = Some(match loss {
                Some(l) => (l + part)?,
                None => part,
            });
        }
        Ok(loss)
    }

    /// Each class's decisions, the critic's explained variance and the
    /// actor's entropy over its own decisions (0 for a class that follows
    /// its rule: NaN would not survive JSON or equality), before the
    /// update.
    fn batch_stats(&self, batches: &[ClassBatch], st: &mut UpdateStats) -> Result<(), MappoError> {
        for b in batches {
            let c = usize::from(b.class == AgentClass::Junction);
            st.decisions[c] = b.n;
            st.explained_variance[c] = explained_variance(&b.ret, &b.val);
            let (_, ent) = self.log_probs(
                b.class,
                (&b.rows, &b.locals),
                b.mask_add.as_ref(),
                &b.actions,
            )?;
            let mine = b.own_of(0..b.n as u32);
            st.entropy[c] = match mine.len() {
                0 => 0.0,
                m if m == b.n => ent.mean_all()?.to_scalar::<f32>()?,
                m => ent
                    .index_select(&Tensor::from_vec(mine, m, &Device::Cpu)?, 0)?
                    .mean_all()?
                    .to_scalar::<f32>()?,
            };
        }
        Ok(())
    }

    /// The clipped value loss of batch `b`'s samples `idx` (normalised
    /// units).
    fn value_loss(&self, b: &ClassBatch, idx: &Tensor) -> Result<Tensor, MappoError> {
        let v = self.nets.values(b.class, &b.global.index_select(idx, 0)?)?;
        let v_old = b.v_old.index_select(idx, 0)?;
        let ret = b.ret_n.index_select(idx, 0)?;
        let eps = self.cfg.clip as f64;
        let v_clip = (&v_old + (&v - &v_old)?.clamp(-eps, eps)?)?;
        Ok((&v - &ret)?
            .sqr()?
            .maximum(&(&v_clip - &ret)?.sqr()?)?
            .mean_all()?
            .affine(0.5, 0.0)?)
    }

    /// The clipped surrogate of batch `b`'s samples `idx` and the entropy
    /// bonus (to subtract); adds the loss, approximate KL and clipped
    /// ratios to `sums`.
    fn policy_loss(
        &self,
        b: &ClassBatch,
        (idx, idx_t): (&[u32], &Tensor),
        ent_coef: &[f32; 2],
        sums: &mut EpochSums,
    ) -> Result<(Tensor, Tensor), MappoError> {
        let cfg = &self.cfg;
        let (m, c) = (idx.len(), usize::from(b.class == AgentClass::Junction));
        let rows = b.rows.index_select(idx_t, 0)?;
        let mask = match &b.mask_add {
            Some(mk) => Some(mk.index_select(idx_t, 0)?),
            None => None,
        };
        let acts = b.actions.index_select(idx_t, 0)?;
        let locals = b.locals.index_select(idx_t, 0)?;
        let (lp, ent) = self.log_probs(b.class, (&rows, &locals), mask.as_ref(), &acts)?;
        let lp_old = b.logp_old.index_select(idx_t, 0)?;
        let mut a: Vec<f32> = idx.iter().map(|&i| b.adv[i as usize]).collect();
        if cfg.adv_norm && m > 1 {
            let mean = a.iter().sum::<f32>() / m as f32;
            let sd = (a.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / (m - 1) as f32).sqrt();
            for x in a.iter_mut() {
                *x = (*x - mean) / (sd + 1e-8);
            }
        }
        let a = t1(a)?;
        let eps = cfg.clip as f64;
        let logratio = (&lp - &lp_old)?;
        let ratio = logratio.exp()?;
        let pg1 = (&ratio * &a)?.neg()?;
        let pg2 = (ratio.clamp(1.0 - eps, 1.0 + eps)? * &a)?.neg()?;
        let pl = pg1.maximum(&pg2)?.mean_all()?;
        sums.pl += pl.to_scalar::<f32>()? / cfg.minibatches as f32;
        let ak = ((&ratio - 1.0)? - &logratio)?
            .sum_all()?
            .to_scalar::<f32>()?;
        sums.kl[c].0 += ak as f64;
        sums.kl[c].1 += m;
        let cf = ((&ratio - 1.0)?.abs()?.gt(eps)?)
            .to_dtype(DType::F32)?
            .sum_all()?
            .to_scalar::<f32>()?;
        sums.clipped[c].0 += cf as f64;
        sums.clipped[c].1 += m;
        Ok((pl, ent.mean_all()?.affine(ent_coef[c] as f64, 0.0)?))
    }

    /// One Adam step on `loss`, its gradient clipped to the global norm.
    fn step(&mut self, loss: &Tensor) -> Result<f32, MappoError> {
        let mut grads = loss.backward()?;
        let mut sq = 0.0f64;
        for v in self.nets.vars.values() {
            if let Some(g) = grads.get(v) {
                sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            }
        }
        let norm = sq.sqrt() as f32;
        if let Some(max) = self.cfg.max_grad_norm {
            if norm > max {
                let scale = (max / (norm + 1e-6)) as f64;
                for v in self.nets.vars.values() {
                    if let Some(g) = grads.remove(v) {
                        grads.insert(v, g.affine(scale, 0.0)?);
                    }
                }
            }
        }
        self.opt.step(&self.nets, &grads)?;
        Ok(norm)
    }
}
