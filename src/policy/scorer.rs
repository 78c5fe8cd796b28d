//! Rule-shaped actors: the policy that `mhs-des train`'s default recipe
//! learns (`learn::search`), stored as candle tensors by `learn::search::model`.
//!
//! An incoming agent scores every storage it can reach and takes the lowest
//! score; a junction crosses when its score is above the junction's
//! threshold. Each score is a linear term over named features (the features
//! of `headroom`'s linear rule) plus a small ReLU network of the same
//! features (the *residual*):
//!
//! - incoming, storage k: `bias[k] + w . f(k) + v . relu(W x(k) + c)` with
//!   `f(k)` = [`INCOMING_FEATURES`] and `x(k) = f(k) * INCOMING_SCALE`;
//! - junction j: `g0 + w . g[1..] + v . relu(W y + c) > theta[j]` with `g` =
//!   [`JUNCTION_FEATURES`] and `y = g * JUNCTION_SCALE`.
//!
//! The features and their scales are [`crate::env::features`]' (which the
//! environment also offers as an observation).
//!
//! [`INCOMING_FEATURES`]: crate::env::features::INCOMING_FEATURES
//! [`JUNCTION_FEATURES`]: crate::env::features::JUNCTION_FEATURES
//!
//! With the residual at zero the actor is a rule of `headroom`'s linear
//! family, so a searched rule is a warm start that the learner leaves only
//! for something that scores better. The features
//! are what the paper's heuristics read in real time (In, Out, pallets per
//! loop, the demand the junction rule weighs) and static facts of the plant
//! (travel time, which loop); see `docs/results.md` for why the 45-number
//! observation alone is not enough (it has no pallet counts per loop).
//!
//! Deciding allocates nothing and needs no observation vector.

use crate::decision::{AgentClass, Decision, DispatchPolicy};
use crate::env::features::{junction_facts, junction_row, storage_facts, Features};
use crate::env::features::{INCOMING_SCALE, JUNCTION_SCALE, NI, NJ, NQ, NS};
use crate::model::plant::Plant;
use crate::rng::Stream;
use serde::{Deserialize, Serialize};

/// Sizes of a [`ScorerWeights`]: the plant's storages and junctions and the
/// residual networks' hidden width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScorerShape {
    /// Storages (incoming actions).
    pub storages: usize,
    /// Junction agents.
    pub junctions: usize,
    /// Hidden width of both residual networks (0: linear actors).
    pub hidden: usize,
    /// A generalist that reads the plant's static facts
    /// ([`crate::env::features::STORAGE_FACTS`], [`crate::env::features::JUNCTION_FACTS`]):
    /// two more tensors of weights, which [`ScorerWeights::broadcast`]
    /// turns into each storage's bias and each junction's threshold.
    /// Absent (false) in the files written before it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub facts: bool,
}

impl ScorerShape {
    /// The shape of a generalist's weights (`train --family`): those of a
    /// plant with one storage and one junction, so nothing plant-sized;
    /// [`ScorerWeights::broadcast`] fits them to any plant.
    pub fn general(hidden: usize) -> ScorerShape {
        ScorerShape {
            storages: 1,
            junctions: 1,
            hidden,
            facts: true,
        }
    }

    /// The shape for `plant` with residual width `hidden`.
    pub fn for_plant(plant: &Plant, hidden: usize) -> ScorerShape {
        ScorerShape {
            storages: plant.storages.len(),
            junctions: plant.junctions.len(),
            hidden,
            facts: false,
        }
    }

    /// Every tensor's name and shape, in the flat order of
    /// [`ScorerWeights::to_flat`]. Weights are `[out, in]` as in
    /// `candle_nn::Linear`.
    pub fn tensors(&self) -> Vec<(&'static str, Vec<usize>)> {
        let h = self.hidden;
        let mut t = vec![
            ("incoming.linear", vec![NI]),
            ("incoming.bias", vec![self.storages]),
            ("incoming.l0.weight", vec![h, NI]),
            ("incoming.l0.bias", vec![h]),
            ("incoming.l1.weight", vec![1, h]),
            ("junction.linear", vec![NJ - 1]),
            ("junction.theta", vec![self.junctions]),
            ("junction.l0.weight", vec![h, NJ]),
            ("junction.l0.bias", vec![h]),
            ("junction.l1.weight", vec![1, h]),
        ];
        if self.facts {
            t.push(("incoming.facts", vec![NS]));
            t.push(("junction.facts", vec![NQ]));
        }
        t
    }

    /// Number of parameters.
    pub fn dim(&self) -> usize {
        self.tensors()
            .iter()
            .map(|(_, s)| s.iter().product::<usize>())
            .sum()
    }

    /// Whether `name` belongs to a residual network.
    pub(crate) fn is_residual(name: &str) -> bool {
        name.contains(".l0.") || name.contains(".l1.")
    }
}

/// The weights of both actors, one `Vec` per tensor of
/// [`ScorerShape::tensors`], in that order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScorerWeights {
    /// The sizes.
    pub shape: ScorerShape,
    /// One flat `Vec` per tensor, row-major.
    pub tensors: Vec<Vec<f32>>,
}

/// Indices of the tensors in [`ScorerWeights::tensors`].
mod t {
    pub(crate) const IN_LINEAR: usize = 0;
    pub(crate) const IN_BIAS: usize = 1;
    pub(crate) const IN_W0: usize = 2;
    pub(crate) const IN_B0: usize = 3;
    pub(crate) const IN_W1: usize = 4;
    pub(crate) const JN_LINEAR: usize = 5;
    pub(crate) const JN_THETA: usize = 6;
    pub(crate) const JN_W0: usize = 7;
    pub(crate) const JN_B0: usize = 8;
    pub(crate) const JN_W1: usize = 9;
    /// The first facts tensor of a generalist ([`super::ScorerShape::facts`]).
    pub(crate) const FACTS: usize = 10;
}

/// A flat vector or tensor of the wrong length.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("scorer weights: {what} has {got} numbers, the plant needs {want}")]
pub struct ShapeError {
    /// Which tensor (or `flat`).
    pub what: String,
    /// Numbers expected.
    pub want: usize,
    /// Numbers given.
    pub got: usize,
}

impl ScorerWeights {
    /// A generalist's weights (of [`ScorerShape::general`]) for `plant`:
    /// the one storage bias for every storage (a shift of every score alike,
    /// so no effect on the argmin), the one threshold for every junction;
    /// with [`ScorerShape::facts`], each storage's bias moved by its
    /// facts' weighted sum and each junction's threshold by its own, so
    /// storages and junctions differ as the plant makes them differ.
    pub fn broadcast(&self, plant: &Plant) -> Result<ScorerWeights, ShapeError> {
        let g = self.shape;
        if (g.storages, g.junctions) != (1, 1) {
            return Err(ShapeError {
                what: "a generalist's storages and junctions".into(),
                want: 1,
                got: g.storages.max(g.junctions),
            });
        }
        let shape = ScorerShape::for_plant(plant, g.hidden);
        let mut tensors = self.tensors.clone();
        tensors.truncate(t::FACTS);
        tensors[t::IN_BIAS] = vec![self.tensors[t::IN_BIAS][0]; shape.storages];
        tensors[t::JN_THETA] = vec![self.tensors[t::JN_THETA][0]; shape.junctions];
        if g.facts {
            let moved = |base: &mut [f32], w: &[f32], rows: Vec<Vec<f64>>| {
                for (b, row) in base.iter_mut().zip(rows) {
                    let dot: f64 = row.iter().zip(w).map(|(x, &w)| x * f64::from(w)).sum();
                    *b = (f64::from(*b) + dot) as f32;
                }
            };
            moved(
                &mut tensors[t::IN_BIAS],
                &self.tensors[t::FACTS],
                storage_facts(plant),
            );
            moved(
                &mut tensors[t::JN_THETA],
                &self.tensors[t::FACTS + 1],
                junction_facts(plant),
            );
        }
        Ok(ScorerWeights { shape, tensors })
    }

    /// All zeros.
    pub fn zeros(shape: ScorerShape) -> ScorerWeights {
        ScorerWeights {
            tensors: shape
                .tensors()
                .iter()
                .map(|(_, s)| vec![0.0; s.iter().product()])
                .collect(),
            shape,
        }
    }

    /// Where the default recipe starts, in High's spirit (the start of
    /// `headroom`'s linear search): argmin Out(s) - In(s) with a penalty of
    /// 2 for another loop; the junction rule at the junctions; no residual.
    pub(crate) fn high_spirit(shape: ScorerShape) -> ScorerWeights {
        let mut w = ScorerWeights::zeros(shape);
        w.tensors[t::IN_LINEAR] = vec![-1.0, 1.0, 0.0, 0.0, 2.0, 0.0];
        w
    }

    /// From a flat vector in [`ScorerShape::tensors`] order (each number
    /// rounded to f32: what is searched is what is stored).
    pub fn from_flat(shape: ScorerShape, flat: &[f64]) -> Result<ScorerWeights, ShapeError> {
        if flat.len() != shape.dim() {
            return Err(ShapeError {
                what: "flat".into(),
                want: shape.dim(),
                got: flat.len(),
            });
        }
        let mut rest = flat;
        let mut tensors = Vec::new();
        for (_, s) in shape.tensors() {
            let (a, b) = rest.split_at(s.iter().product());
            tensors.push(a.iter().map(|&x| x as f32).collect());
            rest = b;
        }
        Ok(ScorerWeights { shape, tensors })
    }

    /// From named tensors, checked against `shape`.
    pub fn from_tensors(
        shape: ScorerShape,
        mut get: impl FnMut(&str) -> Option<Vec<f32>>,
    ) -> Result<ScorerWeights, ShapeError> {
        let mut tensors = Vec::new();
        for (name, s) in shape.tensors() {
            let want: usize = s.iter().product();
            let v = get(name).unwrap_or_default();
            if v.len() != want {
                return Err(ShapeError {
                    what: name.into(),
                    want,
                    got: v.len(),
                });
            }
            tensors.push(v);
        }
        Ok(ScorerWeights { shape, tensors })
    }

    /// The flat vector [`ScorerWeights::from_flat`] reads.
    pub fn to_flat(&self) -> Vec<f64> {
        self.tensors
            .iter()
            .flat_map(|v| v.iter().map(|&x| f64::from(x)))
            .collect()
    }

    /// Whether either residual network can change a score (some output
    /// weight is not zero).
    pub(crate) fn has_residual(&self) -> bool {
        self.tensors[t::IN_W1]
            .iter()
            .chain(&self.tensors[t::JN_W1])
            .any(|&w| w != 0.0)
    }
}

/// `v . relu(W x + c)` for a residual network of width `c.len()`.
fn residual(w0: &[f32], c: &[f32], v: &[f32], x: &[f64]) -> f64 {
    let n = x.len();
    let mut out = 0.0;
    for (h, (&ch, &vh)) in c.iter().zip(v).enumerate() {
        if vh == 0.0 {
            continue;
        }
        let row = &w0[h * n..(h + 1) * n];
        let mut a = f64::from(ch);
        for (&wi, &xi) in row.iter().zip(x) {
            a += f64::from(wi) * xi;
        }
        out += f64::from(vh) * a.max(0.0);
    }
    out
}

/// Rule-shaped actors for both classes as a [`DispatchPolicy`].
#[derive(Debug, Clone)]
pub struct Scorer {
    w: ScorerWeights,
    residual: bool,
    /// The plant's tables behind the features, and scratch.
    feats: Features,
    name: String,
}

impl Scorer {
    /// The actors with weights `w` for `plant` (whose sizes `w` must fit).
    pub fn new(plant: &Plant, w: ScorerWeights, name: &str) -> Result<Scorer, ShapeError> {
        let want = ScorerShape::for_plant(plant, w.shape.hidden);
        if w.shape != want {
            return Err(ShapeError {
                what: "storages and junctions".into(),
                want: want.storages + want.junctions,
                got: w.shape.storages + w.shape.junctions,
            });
        }
        Ok(Scorer {
            residual: w.has_residual(),
            w,
            feats: Features::new(plant),
            name: name.to_string(),
        })
    }

    /// Its weights.
    pub fn weights(&self) -> &ScorerWeights {
        &self.w
    }

    /// One residual network's output for the scaled input `x` (`junction`
    /// picks the network): what the candle layers of `learn::search::model` compute.
    pub fn residual_of(&self, junction: bool, x: &[f64]) -> f64 {
        let ts = &self.w.tensors;
        if junction {
            residual(&ts[t::JN_W0], &ts[t::JN_B0], &ts[t::JN_W1], x)
        } else {
            residual(&ts[t::IN_W0], &ts[t::IN_B0], &ts[t::IN_W1], x)
        }
    }

    /// The score of storage `k` for incoming agent `local` (lower is
    /// better), `None` when `k` is unreachable from it. The features'
    /// scratch must hold the current In of each loop (`read_loops`).
    fn incoming_score(&self, v: &crate::decision::View<'_>, local: usize, k: usize) -> Option<f64> {
        let f = self.feats.incoming_raw(v, local, k)?;
        let ts = &self.w.tensors;
        let mut s = f64::from(ts[t::IN_BIAS][k]);
        for (&w, &x) in ts[t::IN_LINEAR].iter().zip(&f) {
            s += f64::from(w) * x;
        }
        if self.residual {
            let mut x = [0.0; NI];
            for ((xi, fi), sc) in x.iter_mut().zip(f).zip(INCOMING_SCALE) {
                *xi = fi * sc;
            }
            s += residual(&ts[t::IN_W0], &ts[t::IN_B0], &ts[t::IN_W1], &x);
        }
        Some(s)
    }

    /// Junction `local`'s score less its threshold: it crosses when > 0.
    fn junction_margin(&self, v: &crate::decision::View<'_>, local: usize) -> f64 {
        let g = junction_row(v, local);
        let ts = &self.w.tensors;
        let mut x = g[0];
        for (&w, &gi) in ts[t::JN_LINEAR].iter().zip(&g[1..]) {
            x += f64::from(w) * gi;
        }
        if self.residual {
            let mut y = [0.0; NJ];
            for ((yi, gi), sc) in y.iter_mut().zip(g).zip(JUNCTION_SCALE) {
                *yi = gi * sc;
            }
            x += residual(&ts[t::JN_W0], &ts[t::JN_B0], &ts[t::JN_W1], &y);
        }
        x - f64::from(ts[t::JN_THETA][local])
    }
}

impl DispatchPolicy for Scorer {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn needs_observation(&self) -> bool {
        false
    }

    fn decide(&mut self, d: &Decision<'_>, _rng: &mut Stream) -> u32 {
        let v = &d.view;
        let local = d.pending.local as usize;
        match d.pending.class {
            AgentClass::Junction => u32::from(self.junction_margin(v, local) > 0.0),
            AgentClass::Incoming => {
                self.feats.read_loops(v);
                let mut best = (f64::INFINITY, 0u32);
                for k in 0..self.w.shape.storages {
                    if let Some(s) = self.incoming_score(v, local, k) {
                        if s < best.0 {
                            best = (s, k as u32);
                        }
                    }
                }
                best.1
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_generalist_broadcasts_its_bias_and_threshold() {
        let plant = Plant::three_loop();
        // As the generalists written before the facts were.
        let shape = ScorerShape {
            facts: false,
            ..ScorerShape::general(2)
        };
        let flat: Vec<f64> = (0..shape.dim()).map(|i| i as f64 * 0.5 - 3.0).collect();
        let g = ScorerWeights::from_flat(shape, &flat).unwrap();
        let w = g.broadcast(&plant).unwrap();
        assert_eq!(w.shape, ScorerShape::for_plant(&plant, 2));
        for ((name, _), (t, gt)) in shape
            .tensors()
            .into_iter()
            .zip(w.tensors.iter().zip(&g.tensors))
        {
            if name == "incoming.bias" || name == "junction.theta" {
                assert!(t.len() > 1 && t.iter().all(|&x| x == gt[0]), "{name}");
            } else {
                assert_eq!(t, gt, "{name}");
            }
        }
        // A per-plant shape is not a generalist's.
        assert!(w.broadcast(&plant).is_err());
    }

    #[test]
    fn a_generalists_facts_move_each_bias_and_threshold() {
        let plant = Plant::three_loop();
        let shape = ScorerShape::general(0);
        let mut g = ScorerWeights::zeros(shape);
        g.tensors[t::IN_BIAS] = vec![0.5];
        g.tensors[t::FACTS] = vec![1.0, 0.0, 0.0];
        g.tensors[t::FACTS + 1] = vec![0.0, 10.0];
        let w = g.broadcast(&plant).unwrap();
        assert_eq!(w.shape, ScorerShape::for_plant(&plant, 0));
        assert_eq!(w.tensors.len(), t::FACTS);
        let (sf, jf) = (storage_facts(&plant), junction_facts(&plant));
        for (k, b) in w.tensors[t::IN_BIAS].iter().enumerate() {
            assert_eq!(*b, (0.5 + sf[k][0]) as f32, "storage {k}");
        }
        for (j, th) in w.tensors[t::JN_THETA].iter().enumerate() {
            assert_eq!(*th, (10.0 * jf[j][1]) as f32, "junction {j}");
        }
        // The facts are relative: they differ between storages and average 0.
        let mean: f64 = sf.iter().map(|r| r[0]).sum::<f64>() / sf.len() as f64;
        assert!(mean.abs() < 1e-9 && sf.iter().any(|r| r[0].abs() > 0.01));
    }

    #[test]
    fn flat_round_trips_and_names_every_parameter() {
        let plant = Plant::three_loop();
        let shape = ScorerShape::for_plant(&plant, 8);
        assert_eq!(shape.dim(), 6 + 20 + 48 + 8 + 8 + 3 + 4 + 32 + 8 + 8);
        let flat: Vec<f64> = (0..shape.dim()).map(|i| i as f64 * 0.5).collect();
        let w = ScorerWeights::from_flat(shape, &flat).unwrap();
        assert_eq!(w.to_flat(), flat);
        assert!(w.has_residual());
        assert!(!ScorerWeights::high_spirit(shape).has_residual());
        assert!(ScorerWeights::from_flat(shape, &flat[1..]).is_err());
    }

    #[test]
    fn a_wrong_plant_is_refused() {
        let plant = Plant::three_loop();
        let shape = ScorerShape {
            storages: 3,
            junctions: 1,
            hidden: 0,
            facts: false,
        };
        assert!(Scorer::new(&plant, ScorerWeights::zeros(shape), "x").is_err());
    }
}
