//! The search recipe's configuration (`mhs-des train`, `--recipe search`).
//!
//! [`SearchRecipe`] holds every choice that shapes the search's result and
//! is stored in every checkpoint it writes ([`super::model::ScorerMeta`]);
//! `mhs-des checkpoint info FILE` prints it, with the `mhs-des train` line
//! that reproduces the run.

use serde::{Deserialize, Serialize};

/// The default recipe of `mhs-des train` (`--recipe search`): a
/// cross-entropy search over the weights of rule-shaped actors
/// ([`crate::policy::scorer`]) with common random numbers, in two stages —
/// *warm*, the linear part only from High's spirit (the searched-rule warm
/// start), then *fine*, the linear part near the warm result together with
/// the residual networks — and selection by paired evaluation against the
/// plant's tuned heuristics ([`super`]). Every checkpoint it writes
/// stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchRecipe {
    /// Hidden width of the residual networks (0: linear actors only).
    pub hidden: usize,
    /// Iterations of the warm stage (linear weights only).
    pub warm_iters: usize,
    /// Iterations of the fine stage (linear weights and residual).
    pub fine_iters: usize,
    /// Candidates per iteration.
    pub population: usize,
    /// Candidates each refit keeps.
    pub elite: usize,
    /// Training seeds every candidate is scored on (the same for all).
    pub train_seeds: usize,
    /// First training seed.
    pub train_seed_base: u64,
    /// Selection seeds the stages' best candidates are compared on.
    pub select_seeds: usize,
    /// First selection seed.
    pub select_seed_base: u64,
    /// Held-out seeds of the closing report (seen by nothing else).
    pub test_seeds: usize,
    /// First held-out seed.
    pub test_seed_base: u64,
    /// Seed of the candidate draws.
    pub seed: u64,
    /// Score each candidate on training seeds of its own instead of the
    /// common ones (an ablation: what common random numbers are worth).
    #[serde(default)]
    pub unpaired: bool,
    /// Half-width of the fine stage's box for the linear part, as a
    /// fraction of the warm box's width, around the warm result (its first
    /// spread is half of that).
    pub fine_width: f64,
    /// Half-width of the fine stage's box for the residual networks' output
    /// weights (their first layer's is twice as wide).
    pub residual_width: f64,
    /// Where the search starts (`--init`): `general` (the shipped
    /// generalist) or a scorer checkpoint's file; absent: High's spirit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<String>,
}

impl Default for SearchRecipe {
    fn default() -> SearchRecipe {
        SearchRecipe {
            hidden: 8,
            warm_iters: 30,
            fine_iters: 20,
            population: 32,
            elite: 8,
            train_seeds: 30,
            train_seed_base: 1_000_000,
            select_seeds: 40,
            select_seed_base: 1 << 39,
            test_seeds: 150,
            test_seed_base: 0,
            seed: 0,
            unpaired: false,
            fine_width: 0.125,
            residual_width: 0.5,
            init: None,
        }
    }
}
