//! `mhs-des train`: the clap arguments and the glue around
//! [`crate::marl::train::train`] (the trainer itself knows nothing of the
//! command line).

use super::common::{self, with_threads, write_file};
use crate::marl::checkpoint::Checkpoint;
use crate::marl::net::{CriticDesign, HIDDEN, PER_STORAGE_HIDDEN};
use crate::marl::ppo::PpoConfig;
use crate::marl::train::{train, TrainConfig, TrainReport};
use crate::marl::MarlError;
use crate::model::plant::Plant;
use crate::render::curve::{curve_svg, write_curve_csv};
use anyhow::Context;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;

/// `mhs-des train` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Layout RON file (default: the embedded three_loop plant).
    #[arg(long)]
    pub layout: Option<PathBuf>,
    /// Training episodes.
    #[arg(long, default_value_t = 300, value_parser = common::positive_count_arg)]
    pub episodes: usize,
    /// Assistant interleaved on odd decisions: none, low, medium, high, or a
    /// policy file (a heuristic .ron or a trained .safetensors: MARL*).
    #[arg(long, default_value = "high")]
    pub assist: String,
    /// Junction agents learn too (hybrid); otherwise they follow the rule.
    #[arg(long)]
    pub hybrid: bool,
    /// Only junction agents learn (implies --hybrid); incoming agents always
    /// follow the assistant. Not one of the paper's configurations.
    #[arg(long)]
    pub junctions_only: bool,
    /// Critic design.
    #[arg(long, value_enum, default_value_t = CriticDesign::Separate)]
    pub critic: CriticDesign,
    /// One actor per class (the process id in the observation tells agents apart).
    #[arg(long)]
    pub share: bool,
    /// Incoming actors score every storage with one small MLP from that
    /// storage's row of features (In, Out - In, its loop's In, where it lies
    /// from the agent) instead of the paper's observation-to-20-logits MLP.
    /// Not the paper's; see docs/results.md
    #[arg(long)]
    pub per_storage: bool,
    /// Hidden width of the paper's actors and of the critics.
    #[arg(long, default_value_t = HIDDEN, value_parser = common::width_arg)]
    pub hidden: usize,
    /// Hidden width of the per-storage actor.
    #[arg(long, default_value_t = PER_STORAGE_HIDDEN, value_parser = common::width_arg)]
    pub per_storage_hidden: usize,
    /// Start from this checkpoint's weights (every variable with the same
    /// name and shape; the rest start fresh): a fine-tune. A checkpoint of
    /// another plant also needs --other-layout.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Let --init name a checkpoint trained on another plant, when its
    /// actors can move (per-storage actors; see `run --help`).
    #[arg(long)]
    pub other_layout: bool,
    /// Run seed (initial weights, training seeds, sampling).
    #[arg(long, default_value_t = 0, value_parser = common::seed_arg)]
    pub seed: u64,
    /// Evaluate every K episodes (0: only at the end).
    #[arg(long, default_value_t = 10, value_parser = common::count_arg)]
    pub eval_every: usize,
    /// Evaluation seeds for selecting the best checkpoint.
    #[arg(long, default_value_t = 30, value_parser = common::seeds_arg)]
    pub eval_seeds: usize,
    /// Evaluate (and select the best checkpoint) with sampled actions
    /// instead of argmax.
    #[arg(long)]
    pub eval_sample: bool,
    /// Episodes collected in parallel per PPO update.
    #[arg(long, default_value_t = 2, value_parser = common::positive_count_arg)]
    pub batch: usize,
    /// PPO epochs per update.
    #[arg(long, default_value_t = 4, value_parser = common::positive_count_arg)]
    pub epochs: usize,
    /// Minibatches per epoch.
    #[arg(long, default_value_t = 4, value_parser = common::positive_count_arg)]
    pub minibatches: usize,
    /// AdamW learning rate.
    #[arg(long, default_value_t = 1e-3, value_parser = common::unit_open_arg)]
    pub lr: f64,
    /// Discount over each agent's decisions.
    #[arg(long, default_value_t = 0.99, value_parser = |s: &str| common::unit_arg(s).map(|x| x as f32))]
    pub gamma: f32,
    /// Discount by elapsed time with this time constant in seconds instead of
    /// per decision (not the paper's; see docs/results.md).
    #[arg(long, value_parser = common::positive_seconds_arg)]
    pub time_horizon_s: Option<f64>,
    /// PPO clipping epsilon.
    #[arg(long, default_value_t = 0.2, value_parser = |s: &str| common::unit_open_arg(s).map(|x| x as f32))]
    pub clip: f32,
    /// Entropy bonus coefficient (0: off, as in the paper).
    #[arg(long, default_value_t = 0.0, value_parser = |s: &str| common::weight_arg(s).map(|x| x as f32))]
    pub entropy: f32,
    /// Behaviour-cloning weight on the assistant's transitions (0: off, as
    /// in the paper).
    #[arg(long, default_value_t = 0.0, value_parser = |s: &str| common::weight_arg(s).map(|x| x as f32))]
    pub imitation: f32,
    /// Normalise advantages (off, as in the paper).
    #[arg(long)]
    pub adv_norm: bool,
    /// Clip each minibatch's gradient to this global L2 norm (off, as in the
    /// paper; CleanRL uses 0.5).
    #[arg(long, value_parser = common::grad_norm_arg)]
    pub max_grad_norm: Option<f32>,
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long, value_parser = common::threads_arg)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Where to write the best checkpoint (X.safetensors); the learning
    /// curve goes beside it as X.csv and X.svg.
    #[arg(long)]
    pub out: PathBuf,
}

/// The training configuration of `args`.
fn config_of(a: &TrainArgs) -> TrainConfig {
    TrainConfig {
        episodes: a.episodes,
        assist: a.assist.clone(),
        hybrid: a.hybrid || a.junctions_only,
        junctions_only: a.junctions_only,
        critic: a.critic,
        share: a.share,
        per_storage: a.per_storage,
        hidden: a.hidden,
        per_storage_hidden: a.per_storage_hidden,
        seed: a.seed,
        init: a.init.as_ref().map(|p| p.display().to_string()),
        eval_every: a.eval_every,
        eval_seeds: a.eval_seeds,
        eval_sample: a.eval_sample,
        batch: a.batch,
        ppo: PpoConfig {
            gamma: a.gamma,
            time_horizon_s: a.time_horizon_s,
            clip: a.clip,
            lr: a.lr,
            epochs: a.epochs,
            minibatches: a.minibatches,
            entropy: a.entropy,
            adv_norm: a.adv_norm,
            imitation: a.imitation,
            max_grad_norm: a.max_grad_norm,
            ..PpoConfig::default()
        },
    }
}

/// `mhs-des train`: trains, writes the checkpoint and curve, prints a summary.
pub fn train_cmd(a: &TrainArgs) -> anyhow::Result<TrainReport> {
    // Candle's CPU backend spreads even tiny element-wise ops over a
    // spinning barrier pool; on a small machine shared with other work that
    // costs 4x (measured: 1.1 s against 4.3 s per hybrid update). The
    // networks are small, so one thread is faster. Set before candle's
    // first op, while this process has no other threads; an explicit
    // CANDLE_NUM_THREADS wins. Results are the same bits either way.
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    let plant = Arc::new(match &a.layout {
        Some(p) => Plant::load(p)?,
        None => Plant::three_loop(),
    });
    let cfg = config_of(a);
    if let Some(init) = &a.init {
        let c = Checkpoint::load(init)?;
        let origin = init.display().to_string();
        match c.meta.check_serves(&plant, &origin, a.other_layout) {
            Err(e @ MarlError::Mismatch { .. }) => {
                return Err(anyhow::Error::new(e)
                    .context("--init names a checkpoint of another plant (add --other-layout to fine-tune it here)"));
            }
            r => r?,
        }
        if let Some(note) = c.meta.transfer_note(&plant) {
            eprintln!("{note}");
        }
    }
    let progress = !a.quiet && std::io::stderr().is_terminal();
    let r = with_threads(a.threads, || train(&plant, &cfg, Some(&a.out), progress))??;
    let (csv, svg) = (a.out.with_extension("csv"), a.out.with_extension("svg"));
    write_curve_csv(&r.curve, &csv).with_context(|| format!("writing {}", csv.display()))?;
    write_file(&svg, &curve_svg(&r.curve, &plant.name))?;
    eprintln!(
        "trained {} episodes on {} in {:.1} s (collect {:.1} s, update {:.1} s, eval {:.1} s); best eval {:.1} at episode {} -> {}",
        cfg.episodes,
        plant.name,
        r.seconds,
        r.split[0],
        r.split[1],
        r.split[2],
        r.best.meta.eval_score,
        r.best.meta.episodes,
        a.out.display()
    );
    Ok(r)
}
