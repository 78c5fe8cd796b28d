//! `mhs-des train`: the clap arguments and the glue around
//! [`crate::learn::paper::train`] (the trainer itself knows nothing of the
//! command line).

use super::common::{self, with_threads, write_file};
use crate::learn::checkpoint::Checkpoint;
use crate::learn::search::config::SearchRecipe;
use crate::learn::net::{CriticDesign, HIDDEN, PER_STORAGE_HIDDEN};
use crate::learn::paper::config::PpoConfig;
use crate::learn::search::model::Comparison;
use crate::learn::paper::{config::TrainConfig, train, TrainReport};
use crate::learn::MarlError;
use crate::model::plant::Plant;
use crate::render::curve::{curve_svg, write_curve_csv};
use crate::render::search::{search_csv, search_svg};
use crate::learn::search::{
    learn_with, total_episodes, Baselines, IterRecord, Journal, Learned, ProgressLog, Step,
};
use anyhow::Context;
use std::path::PathBuf;
use std::sync::Arc;

/// Which learner `train` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Recipe {
    /// The default: rule-shaped actors learned by a paired cross-entropy
    /// search over their weights, warm-started from a searched linear rule,
    /// selected against the plant's tuned heuristics (docs/results.md).
    Search,
    /// The paper's event-based MAPPO; the MAPPO flags below refine it.
    Paper,
}

/// `mhs-des train` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Layout RON file (default: the embedded three_loop plant).
    #[arg(long)]
    pub layout: Option<PathBuf>,
    /// The learner: `search` (default; the flags --warm-iters ..
    /// --test-seeds) or `paper` (MAPPO: the flags --episodes .. --max-grad-norm).
    #[arg(long, value_enum, default_value_t = Recipe::Search)]
    pub recipe: Recipe,
    /// search: iterations over the linear weights (the warm start).
    #[arg(long, default_value_t = 30, value_parser = common::count_arg)]
    pub warm_iters: usize,
    /// search: iterations over the linear weights and the residual networks.
    #[arg(long, default_value_t = 20, value_parser = common::count_arg)]
    pub fine_iters: usize,
    /// search: candidates per iteration.
    #[arg(long, default_value_t = 32, value_parser = common::positive_count_arg)]
    pub population: usize,
    /// search: candidates each refit keeps (below --population).
    #[arg(long, default_value_t = 8, value_parser = common::positive_count_arg)]
    pub elite: usize,
    /// search: training seeds every candidate is scored on (from 1000000).
    #[arg(long, default_value_t = 30, value_parser = common::seeds_arg)]
    pub train_seeds: usize,
    /// search: held-out seeds of the closing report (from 0).
    #[arg(long, default_value_t = 150, value_parser = common::seeds_arg)]
    pub test_seeds: usize,
    /// search: score every candidate on training seeds of its own instead of
    /// common ones (an ablation: what common random numbers are worth).
    #[arg(long)]
    pub unpaired: bool,
    /// search: half-width of the fine stage's box for the linear weights, as
    /// a fraction of the warm box's width, around the warm result.
    #[arg(long, default_value_t = 0.125, value_parser = common::unit_open_arg)]
    pub fine_width: f64,
    /// search: half-width of the fine stage's box for the residual networks'
    /// output weights (the first layer's is twice as wide).
    #[arg(long, default_value_t = 0.5, value_parser = common::weight_arg)]
    pub residual_width: f64,
    /// search: continue a killed run from its progress log (X.progress.jsonl
    /// beside --out, one line per finished iteration); the same arguments
    /// give the same checkpoint bytes as an uninterrupted run, other
    /// arguments are refused, naming what differs.
    #[arg(long)]
    pub resume: bool,
    /// search: hidden width of the residual networks (0: linear actors).
    #[arg(long, default_value_t = 8, value_parser = common::count_arg)]
    pub scorer_hidden: usize,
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
    /// Evaluation seeds for selecting the best checkpoint (default: 40 for
    /// search, from 2^39; 30 for paper).
    #[arg(long, value_parser = common::seeds_arg)]
    pub eval_seeds: Option<usize>,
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
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: common::RunnerArgs,
    /// Where to write the best checkpoint (X.safetensors); the learning
    /// curve goes beside it as X.csv and X.svg (default:
    /// out/LAYOUT_marl.safetensors).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

impl TrainArgs {
    /// The checkpoint path: `--out`, or `out/<layout>_marl.safetensors`.
    pub fn out_path(&self, plant: &Plant) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from("out").join(format!("{}_marl.safetensors", plant.name))
        })
    }

    /// The MAPPO flags given with values other than their defaults (which
    /// the search recipe would ignore).
    fn mappo_flags(&self) -> Vec<&'static str> {
        let d = TrainConfig::default();
        let p = &d.ppo;
        let a = self;
        [
            ("--episodes", a.episodes != d.episodes),
            ("--assist", a.assist != d.assist),
            ("--hybrid", a.hybrid),
            ("--junctions-only", a.junctions_only),
            ("--critic", a.critic != d.critic),
            ("--share", a.share),
            ("--per-storage", a.per_storage),
            ("--hidden", a.hidden != d.hidden),
            (
                "--per-storage-hidden",
                a.per_storage_hidden != d.per_storage_hidden,
            ),
            ("--init", a.init.is_some()),
            ("--other-layout", a.other_layout),
            ("--eval-every", a.eval_every != d.eval_every),
            ("--eval-sample", a.eval_sample),
            ("--batch", a.batch != d.batch),
            ("--epochs", a.epochs != p.epochs),
            ("--minibatches", a.minibatches != p.minibatches),
            ("--lr", a.lr != p.lr),
            ("--gamma", a.gamma != p.gamma),
            ("--time-horizon-s", a.time_horizon_s.is_some()),
            ("--clip", a.clip != p.clip),
            ("--entropy", a.entropy != p.entropy),
            ("--imitation", a.imitation != p.imitation),
            ("--adv-norm", a.adv_norm),
            ("--max-grad-norm", a.max_grad_norm.is_some()),
        ]
        .into_iter()
        .filter_map(|(f, on)| on.then_some(f))
        .collect()
    }

    /// The search flags given with values other than their defaults (which
    /// the paper recipe would ignore).
    fn search_flags(&self) -> Vec<&'static str> {
        let d = SearchRecipe::default();
        let a = self;
        [
            ("--warm-iters", a.warm_iters != d.warm_iters),
            ("--fine-iters", a.fine_iters != d.fine_iters),
            ("--population", a.population != d.population),
            ("--elite", a.elite != d.elite),
            ("--train-seeds", a.train_seeds != d.train_seeds),
            ("--test-seeds", a.test_seeds != d.test_seeds),
            ("--scorer-hidden", a.scorer_hidden != d.hidden),
            ("--unpaired", a.unpaired),
            ("--resume", a.resume),
            ("--fine-width", a.fine_width != d.fine_width),
            ("--residual-width", a.residual_width != d.residual_width),
        ]
        .into_iter()
        .filter_map(|(f, on)| on.then_some(f))
        .collect()
    }

    /// The search recipe of these arguments.
    pub fn recipe_of(&self) -> SearchRecipe {
        SearchRecipe {
            hidden: self.scorer_hidden,
            warm_iters: self.warm_iters,
            fine_iters: self.fine_iters,
            population: self.population,
            elite: self.elite,
            train_seeds: self.train_seeds,
            select_seeds: self
                .eval_seeds
                .unwrap_or(SearchRecipe::default().select_seeds),
            test_seeds: self.test_seeds,
            seed: self.seed,
            unpaired: self.unpaired,
            fine_width: self.fine_width,
            residual_width: self.residual_width,
            ..SearchRecipe::default()
        }
    }
}

/// What `train` made: a MAPPO run's report or the search's result.
pub enum Trained {
    /// `--recipe paper`.
    Paper(Box<TrainReport>),
    /// `--recipe search`.
    Search(Box<Learned>),
}

/// `mhs-des train`: runs the chosen recipe (refusing the other recipe's
/// flags), writes the checkpoint and curve, prints a summary.
pub fn train_cmd(a: &TrainArgs) -> anyhow::Result<Trained> {
    // The checkpoint and the learning curve beside it (x.csv, x.svg).
    if let Some(out) = &a.out {
        common::prepare_outputs([
            out.as_path(),
            out.with_extension("csv").as_path(),
            out.with_extension("svg").as_path(),
        ])?;
    }
    let (theirs, recipe) = match a.recipe {
        Recipe::Search => (a.mappo_flags(), "paper"),
        Recipe::Paper => (a.search_flags(), "search"),
    };
    if !theirs.is_empty() {
        anyhow::bail!(
            "{} belong{} to --recipe {recipe}; add --recipe {recipe} to use {}",
            theirs.join(", "),
            if theirs.len() == 1 { "s" } else { "" },
            if theirs.len() == 1 { "it" } else { "them" }
        );
    }
    match a.recipe {
        Recipe::Search => search_cmd(a).map(|l| Trained::Search(Box::new(l))),
        Recipe::Paper => paper_cmd(a).map(|r| Trained::Paper(Box::new(r))),
    }
}

fn load_plant(a: &TrainArgs) -> anyhow::Result<Arc<Plant>> {
    Ok(Arc::new(match &a.layout {
        Some(p) => Plant::load(p)?,
        None => Plant::three_loop(),
    }))
}

/// One comparison as a line: `vs high: +3.52 % [+3.1, +3.9], 148/2 W/L,
/// median ratio 1.0351 (150 seeds)`.
pub(crate) fn comparison_line(c: &Comparison) -> String {
    format!(
        "vs tuned {}: {:+.2} % [{:+.2}, {:+.2}] paired, {}/{} W/L, median ratio {:.4} ({} seeds from {})",
        c.against, c.paired_pct, c.ci[0], c.ci[1], c.wins, c.losses, c.median_ratio, c.seeds, c.seed_base
    )
}

/// `train --recipe search`: the search, the checkpoint and its curve, and
/// the held-out report with a warning when the actors lose to a tuned
/// heuristic.
fn search_cmd(a: &TrainArgs) -> anyhow::Result<Learned> {
    let plant = load_plant(a)?;
    let out = a.out_path(&plant);
    let cfg = a.recipe_of();
    let base = Baselines::for_plant(&plant)?;
    for word in ["high", "medium"] {
        super::common::untuned_note(word, &plant);
    }
    let show = a.run.progress();
    let pb = super::common::progress_bar(total_episodes(&cfg), show, "episodes");
    let t0 = std::time::Instant::now();
    let mut on_step = |s: &Step| {
        pb.set_message(format!(
            "{} {}/{}: best {:.1}, elite {:.1}, so far {:.1} (High {:.1}), sd {:.3}",
            s.stage,
            s.iteration + 1,
            s.iters,
            s.best,
            s.elite_mean,
            s.best_so_far,
            s.high,
            s.mean_sd
        ));
    };
    let on_episode = || pb.inc(1);
    let log_path = out.with_extension("progress.jsonl");
    let (mut log, done) = if a.resume && log_path.exists() {
        ProgressLog::resume(&log_path, &plant, &cfg)?
    } else {
        if a.resume {
            // Killed before its first line: nothing was done yet.
            eprintln!(
                "no progress log {} yet: starting from the beginning",
                log_path.display()
            );
        }
        (ProgressLog::create(&log_path, &plant, &cfg)?, Vec::new())
    };
    if !done.is_empty() {
        eprintln!(
            "resuming after {} finished iterations from {}",
            done.len(),
            log_path.display()
        );
        pb.inc((done.len() * cfg.population * cfg.train_seeds) as u64);
    }
    let mut record = |r: &IterRecord| log.append(r);
    super::resume::stop_on_ctrl_c();
    let learned = with_threads(a.run.threads, || {
        let journal = Journal::new(done, &mut record);
        learn_with(&plant, &cfg, base, &on_episode, &mut on_step, journal)
    })?;
    let mut learned = learned.map_err(|e| match e {
        crate::learn::search::SearchError::Stopped(n) => {
            anyhow::Error::new(crate::resume::ResumeError::Interrupted {
                done: n as u64,
                log: log_path.display().to_string(),
            })
        }
        e => e.into(),
    })?;
    pb.finish_and_clear();
    learned.model.origin = out.display().to_string();
    learned.model.save(&out)?;
    let (csv, svg) = (out.with_extension("csv"), out.with_extension("svg"));
    write_file(&csv, &search_csv(&learned.history))?;
    write_file(&svg, &search_svg(&learned.history, &plant.name))?;
    let r = &learned.model.meta.record;
    eprintln!(
        "searched {} episodes on {} in {:.1} s; kept the {} actors (selection means: {}) -> {}",
        learned.episodes,
        plant.name,
        t0.elapsed().as_secs_f64(),
        r.selected,
        r.selection_means
            .iter()
            .map(|(n, m)| format!("{n} {m:.1}"))
            .collect::<Vec<_>>()
            .join(", "),
        out.display()
    );
    for c in &r.held_out {
        println!("held-out {}", comparison_line(c));
    }
    for c in r.held_out.iter().filter(|c| c.paired_pct < 0.0) {
        eprintln!(
            "warning: the learned actors are WORSE than tuned {} on the held-out seeds ({:+.2} %); keep using {} on this plant",
            c.against, c.paired_pct, c.against
        );
    }
    Ok(learned)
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
        eval_seeds: a.eval_seeds.unwrap_or(TrainConfig::default().eval_seeds),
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

/// `train --recipe paper`: trains, writes the checkpoint and curve, prints a summary.
fn paper_cmd(a: &TrainArgs) -> anyhow::Result<TrainReport> {
    // Candle's CPU backend spreads even tiny element-wise ops over a
    // spinning barrier pool; on a small machine shared with other work that
    // costs 4x (measured: 1.1 s against 4.3 s per hybrid update). The
    // networks are small, so one thread is faster. Set before candle's
    // first op, while this process has no other threads; an explicit
    // CANDLE_NUM_THREADS wins. Results are the same bits either way.
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    let plant = load_plant(a)?;
    let out = a.out_path(&plant);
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
    let pb = train_bar(a.run.progress());
    let r = with_threads(a.run.threads, || train(&plant, &cfg, Some(&out), &pb))??;
    let (csv, svg) = (out.with_extension("csv"), out.with_extension("svg"));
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
        out.display()
    );
    Ok(r)
}

/// The paper recipe's bar: episodes, with the last update's diagnostics.
fn train_bar(show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(0);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} train [{bar:30}] {pos}/{len} ep {elapsed_precise} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb
}
