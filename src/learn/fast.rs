//! Single-sample inference of the actors without candle.
//!
//! Rollouts and serving ask one actor for one observation at a time, tens of
//! thousands of times per episode. Candle's per-op overhead dominates such
//! tiny products (benches/marl.rs measures both), so the weights are copied
//! out of candle once per update into [`FastMlp`]s, which evaluate the same
//! network with plain loops over transposed weights (the inner loop runs over
//! contiguous outputs, which the compiler vectorises) and allocate nothing.
//! Results agree with candle's to float rounding; training computes its
//! log-probabilities in candle, so that rounding never enters the gradients.

use super::net::{NetSpec, Nets, LAYERS};
use super::Result;
use crate::decision::AgentClass;
use crate::rng::Stream;
use rand::Rng;

/// One MLP with weights stored input-major (`wt[i * out + o]`).
#[derive(Debug, Clone, PartialEq)]
pub struct FastMlp {
    dims: [(usize, usize); LAYERS],
    wt: [Vec<f32>; LAYERS],
    b: [Vec<f32>; LAYERS],
}

impl FastMlp {
    /// Copies the MLP `prefix` out of `nets`.
    pub fn from_nets(nets: &Nets, prefix: &str) -> Result<FastMlp> {
        let dims = nets.spec.layer_dims(prefix)?;
        let mut wt: [Vec<f32>; LAYERS] = Default::default();
        let mut b: [Vec<f32>; LAYERS] = Default::default();
        for (l, &(i, o)) in dims.iter().enumerate() {
            let w = nets.values(&format!("{prefix}.l{l}.weight"))?;
            let mut t = vec![0.0; i * o];
            for r in 0..o {
                for c in 0..i {
                    t[c * o + r] = w[r * i + c];
                }
            }
            wt[l] = t;
            b[l] = nets.values(&format!("{prefix}.l{l}.bias"))?;
        }
        Ok(FastMlp { dims, wt, b })
    }

    /// Number of outputs.
    pub(crate) fn out_len(&self) -> usize {
        self.dims[LAYERS - 1].1
    }

    /// Forward pass of one observation into `out` (`out_len` numbers), using
    /// `scratch` for the hidden layers.
    pub fn forward(&self, x: &[f32], scratch: &mut Scratch, out: &mut [f32]) {
        let h0 = &mut scratch.h0;
        let h1 = &mut scratch.h1;
        layer(x, &self.wt[0], &self.b[0], h0, true);
        layer(h0, &self.wt[1], &self.b[1], h1, true);
        layer(h1, &self.wt[2], &self.b[2], out, false);
    }
}

fn layer(x: &[f32], wt: &[f32], b: &[f32], y: &mut [f32], relu: bool) {
    let o = b.len();
    let y = &mut y[..o];
    y.copy_from_slice(b);
    for (i, &xi) in x.iter().enumerate() {
        if xi == 0.0 {
            continue;
        }
        let row = &wt[i * o..(i + 1) * o];
        for (yj, &w) in y.iter_mut().zip(row) {
            *yj += xi * w;
        }
    }
    if relu {
        for v in y.iter_mut() {
            *v = v.max(0.0);
        }
    }
}

/// Buffers for one forward pass (allocated once per policy).
#[derive(Debug, Clone)]
pub struct Scratch {
    h0: Vec<f32>,
    h1: Vec<f32>,
    /// Logits, then probabilities, of the last call.
    pub logits: Vec<f32>,
    /// Per-storage feature rows (per-storage actors only).
    pub rows: Vec<f32>,
}

impl Scratch {
    /// Buffers for hidden width `hidden` and up to `actions` outputs.
    pub fn new(hidden: usize, actions: usize) -> Scratch {
        Scratch {
            h0: vec![0.0; hidden],
            h1: vec![0.0; hidden],
            logits: vec![0.0; actions.max(1)],
            rows: Vec::new(),
        }
    }
}

/// The actors of a [`NetSpec`], ready for single-sample inference.
#[derive(Debug, Clone, PartialEq)]
pub struct FastActors {
    /// The shape.
    pub spec: NetSpec,
    incoming: Vec<FastMlp>,
    junction: Vec<FastMlp>,
}

impl FastActors {
    /// Copies every actor out of `nets`.
    pub fn from_nets(nets: &Nets) -> Result<FastActors> {
        let spec = nets.spec.clone();
        let get = |class: AgentClass| -> Result<Vec<FastMlp>> {
            (0..spec.n_actors(class))
                .map(|i| FastMlp::from_nets(nets, &NetSpec::actor_name(class, i)))
                .collect()
        };
        Ok(FastActors {
            incoming: get(AgentClass::Incoming)?,
            junction: get(AgentClass::Junction)?,
            spec,
        })
    }

    /// The actor of agent `local` of `class`, if that class learns.
    pub fn actor(&self, class: AgentClass, local: usize) -> Option<&FastMlp> {
        let v = match class {
            AgentClass::Incoming => &self.incoming,
            AgentClass::Junction => &self.junction,
        };
        v.get(self.spec.actor_index(local))
    }

    /// Scratch buffers fitting every actor.
    pub fn scratch(&self) -> Scratch {
        let per_storage = self.spec.per_storage.map_or(0, |p| p.hidden);
        Scratch::new(
            self.spec.shape.hidden.max(per_storage),
            self.spec
                .shape
                .incoming_actions
                .max(self.spec.shape.junction_actions),
        )
    }
}

/// Masked softmax of `logits[..n]` in place: masked-out entries get
/// probability 0. Returns false if the mask allows nothing.
pub fn masked_softmax(logits: &mut [f32], mask: &[bool]) -> bool {
    let mut mx = f32::NEG_INFINITY;
    for (l, &m) in logits.iter().zip(mask) {
        if m && *l > mx {
            mx = *l;
        }
    }
    if mx == f32::NEG_INFINITY {
        return false;
    }
    let mut sum = 0.0;
    for (l, &m) in logits.iter_mut().zip(mask) {
        *l = if m { (*l - mx).exp() } else { 0.0 };
        sum += *l;
    }
    for l in logits.iter_mut() {
        *l /= sum;
    }
    true
}

/// The allowed action of largest logit (ties to the lower index).
pub(crate) fn masked_argmax(logits: &[f32], mask: &[bool]) -> u32 {
    let mut best = (f32::NEG_INFINITY, None);
    for (k, (&l, &m)) in logits.iter().zip(mask).enumerate() {
        if m && (best.1.is_none() || l > best.0) {
            best = (l, Some(k));
        }
    }
    best.1.unwrap_or(0) as u32
}

/// Samples from probabilities `p` (from [`masked_softmax`]) with one draw.
pub fn sample(p: &[f32], mask: &[bool], rng: &mut Stream) -> u32 {
    let u: f32 = rng.gen();
    let mut acc = 0.0;
    let mut last = 0;
    for (k, (&pk, &m)) in p.iter().zip(mask).enumerate() {
        if !m {
            continue;
        }
        last = k;
        acc += pk;
        if u < acc {
            return k as u32;
        }
    }
    last as u32
}

/// Picks an action of `mlp` for `obs`: argmax, or a sample if `sample`.
pub fn act(
    mlp: &FastMlp,
    obs: &[f32],
    mask: &[bool],
    sample_it: bool,
    scratch: &mut Scratch,
    rng: &mut Stream,
) -> u32 {
    let n = mlp.out_len();
    let mut logits = std::mem::take(&mut scratch.logits);
    mlp.forward(obs, scratch, &mut logits[..n]);
    let a = choose(&mut logits[..n], &mask[..n], sample_it, rng);
    scratch.logits = logits;
    a
}

/// Picks an action of the per-storage actor `mlp` from the feature rows in
/// `scratch.rows` (`actions` rows of `f` numbers): one score per row.
pub fn act_per_storage(
    mlp: &FastMlp,
    f: usize,
    actions: usize,
    mask: &[bool],
    sample_it: bool,
    scratch: &mut Scratch,
    rng: &mut Stream,
) -> u32 {
    let mut logits = std::mem::take(&mut scratch.logits);
    let rows = std::mem::take(&mut scratch.rows);
    for (k, l) in logits[..actions].iter_mut().enumerate() {
        let mut y = [0.0f32];
        mlp.forward(&rows[k * f..(k + 1) * f], scratch, &mut y);
        *l = y[0];
    }
    let a = choose(&mut logits[..actions], &mask[..actions], sample_it, rng);
    scratch.rows = rows;
    scratch.logits = logits;
    a
}

/// Argmax of `logits`, or a sample of their masked softmax (in place).
fn choose(logits: &mut [f32], mask: &[bool], sample_it: bool, rng: &mut Stream) -> u32 {
    if !sample_it {
        return masked_argmax(logits, mask);
    }
    if masked_softmax(logits, mask) {
        sample(logits, mask, rng)
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn masked_softmax_zeroes_masked() {
        let mut l = vec![5.0, 1.0, 3.0];
        let m = [false, true, true];
        assert!(masked_softmax(&mut l, &m));
        assert_eq!(l[0], 0.0);
        assert!((l[1] + l[2] - 1.0).abs() < 1e-6);
        assert_eq!(masked_argmax(&[5.0, 1.0, 3.0], &m), 2);
        let mut rng = Stream::seed_from_u64(1);
        for _ in 0..1000 {
            assert_ne!(sample(&l, &m, &mut rng), 0);
        }
    }
}
