//! `mhs-des train`'s flags, each declared once.
//!
//! Every recipe declares its flags in one `Args` struct ([`SearchArgs`],
//! [`PaperArgs`]), whose defaults are its configuration's [`Default`] and
//! which builds that configuration ([`SearchArgs::recipe`],
//! [`PaperArgs::config`]) with the flags the recipes share ([`TrainArgs`]:
//! `--seed`, `--eval-seeds`). [`RecipeArgs`] puts `--recipe` and every
//! recipe's struct on `train`, each under a help heading of its own, and
//! refuses a flag of a recipe other than the chosen one as clap refuses a
//! conflict: the recipe a flag belongs to is the struct that declares it.
//! [`command_line`] turns a stored configuration back into the `train`
//! line that reproduces it by asking the same definitions which flags give
//! it. A third recipe is one more struct, one more [`Recipe`] and
//! [`RecipeArgs`] variant, and a [`RecipeConfig`] for its configuration.

use super::super::common;
use crate::learn::mappo::MappoConfig;
use crate::learn::paper::config::{PpoConfig, TrainConfig};
use crate::learn::search::config::SearchRecipe;
use clap::parser::ValueSource;
use clap::{ArgMatches, Args, Command, FromArgMatches, ValueEnum};
use serde::Serialize;
use serde_json::Value;
use std::path::PathBuf;

/// `mhs-des train` arguments: the plant, the flags both recipes share,
/// where the checkpoint goes, and the recipe with its own flags.
#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Layout RON file (default: the embedded three_loop plant).
    #[arg(long)]
    pub layout: Option<PathBuf>,
    /// The learner and its flags (`--recipe`).
    #[command(flatten)]
    pub recipe: RecipeArgs,
    /// Run seed (search: the candidate draws; paper: initial weights,
    /// training seeds, sampling).
    #[arg(long, default_value_t = 0, value_parser = common::seed_arg)]
    pub seed: u64,
    /// Evaluation seeds for selecting the best checkpoint (default: 40 for
    /// search and 20 for mappo, from 2^39; 30 for paper).
    #[arg(long, value_parser = common::seeds_arg)]
    pub eval_seeds: Option<usize>,
    /// search and mappo: continue a killed run from its progress file
    /// beside --out (search: X.progress.jsonl, one line per finished
    /// iteration; mappo: X.progress.safetensors, the state after the last
    /// update); the same arguments give the same checkpoint bytes as an
    /// uninterrupted run, other arguments are refused, naming what differs.
    #[arg(long)]
    pub resume: bool,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: common::RunnerArgs,
    /// Where to write the best checkpoint (X.safetensors); the learning
    /// curve goes beside it as X.csv and X.svg (default:
    /// out/LAYOUT_marl.safetensors).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Start from a checkpoint: a fine-tune. Search: `general` (the shipped
    /// generalist, broadcast to the plant) or a scorer checkpoint of this
    /// plant's points; both stages search around it and the selection
    /// keeps it if nothing beats it (a fine-tune: --warm-iters 7
    /// --fine-iters 5 unless given, under a third of the default search's
    /// time). Paper: a paper-recipe checkpoint
    /// (every variable with the same name and shape; the rest start
    /// fresh; another plant's also needs --other-layout). Mappo: use --warm.
    #[arg(long, value_name = "CKPT")]
    pub init: Option<String>,
}

impl TrainArgs {
    /// The checkpoint path: `--out`, or `out/<layout>_marl.safetensors`.
    pub fn out_path(&self, plant: &crate::model::plant::Plant) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from("out").join(format!("{}_marl.safetensors", plant.name))
        })
    }

    /// The chosen recipe's configuration as (field, value) pairs of the
    /// JSON a checkpoint stores it as.
    fn config_fields(&self) -> Option<Vec<(String, Value)>> {
        match &self.recipe {
            RecipeArgs::Search(s) => fields_of(&s.recipe(self)),
            RecipeArgs::Paper(p) => fields_of(&p.config(self)),
            RecipeArgs::Mappo(m) => fields_of(&m.config(self)),
        }
    }
}

/// Which learner `train` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Recipe {
    /// The default: rule-shaped actors learned by a paired cross-entropy
    /// search over their weights, warm-started from a searched linear rule,
    /// selected against the plant's tuned heuristics (docs/results.md).
    Search,
    /// The paper's event-based MAPPO.
    Paper,
    /// Multi-agent PPO done as CleanRL and the MAPPO paper do it, starting
    /// as the plant's tuned heuristic (docs/training.md).
    Mappo,
}

/// The recipe `train` runs without `--recipe`.
const DEFAULT_RECIPE: Recipe = Recipe::Search;

/// The id (and long name) of `--recipe`.
const RECIPE: &str = "recipe";

impl Recipe {
    /// The word `--recipe` takes (clap's name of the variant).
    pub fn word(self) -> String {
        self.to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }

    /// `cmd` with this recipe's flags: its `Args` struct.
    fn augment(self, cmd: Command) -> Command {
        match self {
            Recipe::Search => SearchArgs::augment_args(cmd),
            Recipe::Paper => PaperArgs::augment_args(cmd),
            Recipe::Mappo => MappoArgs::augment_args(cmd),
        }
    }

    /// This recipe's own flags, on a bare command.
    fn flags(self) -> Command {
        self.augment(Command::new(self.word()))
    }
}

/// The chosen recipe with its flags (`--recipe` and every recipe's `Args`
/// struct on the command line; only the chosen one's may be given).
#[derive(Debug, Clone)]
pub enum RecipeArgs {
    /// `--recipe search`.
    Search(SearchArgs),
    /// `--recipe paper`.
    Paper(PaperArgs),
    /// `--recipe mappo`.
    Mappo(MappoArgs),
}

impl Args for RecipeArgs {
    fn augment_args(cmd: Command) -> Command {
        // The heading the caller had, for the flags after these.
        let heading = cmd.get_next_help_heading().map(str::to_owned);
        let recipe = clap::Arg::new(RECIPE)
            .long(RECIPE)
            .value_name("RECIPE")
            .value_parser(clap::value_parser!(Recipe))
            .default_value(DEFAULT_RECIPE.word())
            .help("The learner; each has its own flags, under its heading below");
        let cmd = Recipe::value_variants()
            .iter()
            .fold(cmd.arg(recipe), |cmd, r| r.augment(cmd));
        match heading {
            Some(h) => cmd.next_help_heading(h),
            None => cmd.next_help_heading(None::<&'static str>),
        }
    }

    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

impl FromArgMatches for RecipeArgs {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let chosen = m
            .get_one::<Recipe>(RECIPE)
            .copied()
            .unwrap_or(DEFAULT_RECIPE);
        refuse_others(chosen, m)?;
        Ok(match chosen {
            Recipe::Search => RecipeArgs::Search(SearchArgs::from_arg_matches(m)?),
            Recipe::Paper => RecipeArgs::Paper(PaperArgs::from_arg_matches(m)?),
            Recipe::Mappo => RecipeArgs::Mappo(MappoArgs::from_arg_matches(m)?),
        })
    }

    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

/// A clap conflict error when `m` gives a flag that a recipe other than
/// `chosen` declares, e.g. `--episodes belongs to --recipe paper; add
/// --recipe paper to use it`, with `train`'s usage.
fn refuse_others(chosen: Recipe, m: &ArgMatches) -> Result<(), clap::Error> {
    for other in Recipe::value_variants().iter().filter(|r| **r != chosen) {
        let given: Vec<String> = other
            .flags()
            .get_arguments()
            .filter(|a| m.value_source(a.get_id().as_str()) == Some(ValueSource::CommandLine))
            .map(|a| format!("--{}", a.get_long().unwrap_or(a.get_id().as_str())))
            .collect();
        if given.is_empty() {
            continue;
        }
        let (s, them) = if given.len() == 1 {
            ("s", "it")
        } else {
            ("", "them")
        };
        let word = other.word();
        let mut train = RecipeArgs::augment_args(Command::new("train").bin_name("mhs-des train"));
        return Err(train.error(
            clap::error::ErrorKind::ArgumentConflict,
            format!(
                "{} belong{s} to --recipe {word}; add --recipe {word} to use {them}",
                given.join(", ")
            ),
        ));
    }
    Ok(())
}

/// `--recipe search`'s flags (the default recipe).
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Search recipe (--recipe search, the default)")]
pub struct SearchArgs {
    /// Iterations over the linear weights (the warm start) [default: 30;
    /// with --init, a fine-tune: 7].
    #[arg(long, value_parser = common::count_arg)]
    pub warm_iters: Option<usize>,
    /// Iterations over the linear weights and the residual networks
    /// [default: 20; with --init, a fine-tune: 5].
    #[arg(long, value_parser = common::count_arg)]
    pub fine_iters: Option<usize>,
    /// Candidates per iteration.
    #[arg(long, default_value_t = SearchRecipe::default().population, value_parser = common::positive_count_arg)]
    pub population: usize,
    /// Candidates each refit keeps (below --population).
    #[arg(long, default_value_t = SearchRecipe::default().elite, value_parser = common::positive_count_arg)]
    pub elite: usize,
    /// Training seeds every candidate is scored on (from 1000000).
    #[arg(long, default_value_t = SearchRecipe::default().train_seeds, value_parser = common::seeds_arg)]
    pub train_seeds: usize,
    /// Held-out seeds of the closing report (from 0).
    #[arg(long, default_value_t = SearchRecipe::default().test_seeds, value_parser = common::seeds_arg)]
    pub test_seeds: usize,
    /// Score every candidate on training seeds of its own instead of common
    /// ones (an ablation: what common random numbers are worth).
    #[arg(long)]
    pub unpaired: bool,
    /// Half-width of the fine stage's box for the linear weights, as a
    /// fraction of the warm box's width, around the warm result.
    #[arg(long, default_value_t = SearchRecipe::default().fine_width, value_parser = common::unit_open_arg)]
    pub fine_width: f64,
    /// Half-width of the fine stage's box for the residual networks' output
    /// weights (the first layer's is twice as wide).
    #[arg(long, default_value_t = SearchRecipe::default().residual_width, value_parser = common::weight_arg)]
    pub residual_width: f64,
    /// Hidden width of the residual networks (0: linear actors).
    #[arg(long, default_value_t = SearchRecipe::default().hidden, value_parser = common::count_arg)]
    pub scorer_hidden: usize,
    /// Learn one generalist for a family of plants: layout files and/or
    /// folders of them, comma-separated. Its actors have nothing
    /// plant-sized (one storage bias, one junction threshold), are scored
    /// on every plant's seeds against that plant's best tuned heuristic,
    /// and serve any plant (default --out: out/general.safetensors).
    #[arg(long, value_name = "SPEC", conflicts_with = "layout")]
    pub family: Option<String>,
}

/// The search's iterations (warm, fine) from `--init` when none are given:
/// a fine-tune of the default budget, 25 % of its episodes with the
/// selection and report, and under a third of its time (its episodes are
/// the slower ones of a good dispatcher from the start; `docs/results.md`,
/// "One dispatcher for any plant").
pub const FINE_TUNE_ITERS: (usize, usize) = (7, 5);

impl SearchArgs {
    /// The search recipe of these flags and the shared ones of `a`.
    pub fn recipe(&self, a: &TrainArgs) -> SearchRecipe {
        let d = SearchRecipe::default();
        // A fine-tune starts near its result: under a third of the full
        // search's time, fixed costs (selection, report) included.
        let (warm, fine) = match a.init {
            Some(_) => FINE_TUNE_ITERS,
            None => (d.warm_iters, d.fine_iters),
        };
        SearchRecipe {
            hidden: self.scorer_hidden,
            warm_iters: self.warm_iters.unwrap_or(warm),
            fine_iters: self.fine_iters.unwrap_or(fine),
            population: self.population,
            elite: self.elite,
            train_seeds: self.train_seeds,
            select_seeds: a.eval_seeds.unwrap_or(d.select_seeds),
            test_seeds: self.test_seeds,
            seed: a.seed,
            unpaired: self.unpaired,
            fine_width: self.fine_width,
            residual_width: self.residual_width,
            init: a.init.clone(),
            ..d
        }
    }
}

/// `--recipe paper`'s flags: the paper's switches, network sizes and PPO's
/// settings (defaults: the paper's).
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Paper recipe (--recipe paper: MAPPO)")]
pub struct PaperArgs {
    /// Training episodes.
    #[arg(long, default_value_t = TrainConfig::default().episodes, value_parser = common::positive_count_arg)]
    pub episodes: usize,
    /// Assistant interleaved on odd decisions: none, low, medium, high, or a
    /// policy file (a heuristic .ron or a trained .safetensors: MARL*).
    #[arg(long, default_value_t = TrainConfig::default().assist)]
    pub assist: String,
    /// Junction agents learn too (hybrid); otherwise they follow the rule.
    #[arg(long)]
    pub hybrid: bool,
    /// Only junction agents learn (implies --hybrid); incoming agents always
    /// follow the assistant. Not one of the paper's configurations.
    #[arg(long)]
    pub junctions_only: bool,
    /// Critic design.
    #[arg(long, value_enum, default_value_t = TrainConfig::default().critic)]
    pub critic: crate::learn::net::CriticDesign,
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
    #[arg(long, default_value_t = TrainConfig::default().hidden, value_parser = common::width_arg)]
    pub hidden: usize,
    /// Hidden width of the per-storage actor.
    #[arg(long, default_value_t = TrainConfig::default().per_storage_hidden, value_parser = common::width_arg)]
    pub per_storage_hidden: usize,
    /// Let --init name a checkpoint trained on another plant, when its
    /// actors can move (per-storage actors; see `run --help`).
    #[arg(long)]
    pub other_layout: bool,
    /// Evaluate every K episodes (0: only at the end).
    #[arg(long, default_value_t = TrainConfig::default().eval_every, value_parser = common::count_arg)]
    pub eval_every: usize,
    /// Evaluate (and select the best checkpoint) with sampled actions
    /// instead of argmax.
    #[arg(long)]
    pub eval_sample: bool,
    /// Episodes collected in parallel per PPO update.
    #[arg(long, default_value_t = TrainConfig::default().batch, value_parser = common::positive_count_arg)]
    pub batch: usize,
    /// PPO epochs per update.
    #[arg(long, default_value_t = PpoConfig::default().epochs, value_parser = common::positive_count_arg)]
    pub epochs: usize,
    /// Minibatches per epoch.
    #[arg(long, default_value_t = PpoConfig::default().minibatches, value_parser = common::positive_count_arg)]
    pub minibatches: usize,
    /// AdamW learning rate.
    #[arg(long, default_value_t = PpoConfig::default().lr, value_parser = common::unit_open_arg)]
    pub lr: f64,
    /// Discount over each agent's decisions.
    #[arg(long, default_value_t = PpoConfig::default().gamma, value_parser = |s: &str| common::unit_arg(s).map(|x| x as f32))]
    pub gamma: f32,
    /// Discount by elapsed time with this time constant in seconds instead of
    /// per decision (not the paper's; see docs/results.md).
    #[arg(long, value_parser = common::positive_seconds_arg)]
    pub time_horizon_s: Option<f64>,
    /// PPO clipping epsilon.
    #[arg(long, default_value_t = PpoConfig::default().clip, value_parser = |s: &str| common::unit_open_arg(s).map(|x| x as f32))]
    pub clip: f32,
    /// Entropy bonus coefficient (0: off, as in the paper).
    #[arg(long, default_value_t = PpoConfig::default().entropy, value_parser = |s: &str| common::weight_arg(s).map(|x| x as f32))]
    pub entropy: f32,
    /// Behaviour-cloning weight on the assistant's transitions (0: off, as
    /// in the paper).
    #[arg(long, default_value_t = PpoConfig::default().imitation, value_parser = |s: &str| common::weight_arg(s).map(|x| x as f32))]
    pub imitation: f32,
    /// Normalise advantages (off, as in the paper).
    #[arg(long)]
    pub adv_norm: bool,
    /// Clip each minibatch's gradient to this global L2 norm (off, as in the
    /// paper; CleanRL uses 0.5).
    #[arg(long, value_parser = common::grad_norm_arg)]
    pub max_grad_norm: Option<f32>,
}

impl PaperArgs {
    /// The training configuration of these flags and the shared ones of `a`.
    pub fn config(&self, a: &TrainArgs) -> TrainConfig {
        let d = TrainConfig::default();
        TrainConfig {
            episodes: self.episodes,
            assist: self.assist.clone(),
            hybrid: self.hybrid || self.junctions_only,
            junctions_only: self.junctions_only,
            critic: self.critic,
            share: self.share,
            per_storage: self.per_storage,
            hidden: self.hidden,
            per_storage_hidden: self.per_storage_hidden,
            seed: a.seed,
            init: a.init.clone(),
            eval_every: self.eval_every,
            eval_seeds: a.eval_seeds.unwrap_or(d.eval_seeds),
            eval_sample: self.eval_sample,
            batch: self.batch,
            ppo: PpoConfig {
                gamma: self.gamma,
                time_horizon_s: self.time_horizon_s,
                clip: self.clip,
                lr: self.lr,
                epochs: self.epochs,
                minibatches: self.minibatches,
                entropy: self.entropy,
                adv_norm: self.adv_norm,
                imitation: self.imitation,
                max_grad_norm: self.max_grad_norm,
                ..d.ppo
            },
        }
    }
}

/// `--recipe mappo`'s flags (defaults: [`MappoConfig`]'s). Its PPO
/// settings are `--ppo-*`: the paper recipe's `--lr`, `--epochs`, ... mean
/// the same with the paper's defaults, and a flag belongs to one recipe.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "MAPPO recipe (--recipe mappo)")]
pub struct MappoArgs {
    /// PPO updates (at least: see --min-decisions).
    #[arg(long, default_value_t = MappoConfig::default().updates, value_parser = common::positive_count_arg)]
    pub updates: usize,
    /// Episodes collected in parallel per update.
    #[arg(long, default_value_t = MappoConfig::default().episodes_per_update, value_parser = common::positive_count_arg)]
    pub episodes_per_update: usize,
    /// Training decisions a run sees at least: where --updates updates at
    /// the first update's decisions would see fewer, it trains as many more
    /// updates as this needs, so a plant whose episodes hold few decisions
    /// gets the experience of one whose episodes hold many (0: --updates
    /// exactly).
    #[arg(long, default_value_t = MappoConfig::default().min_decisions)]
    pub min_decisions: u64,
    /// What the actors start as: best (the better of tuned High and tuned
    /// Medium on the selection seeds), high, medium, low, none (from scratch:
    /// the paper's actors), or a search-recipe checkpoint of the plant
    /// (FILE.safetensors: does PPO add to the search?).
    #[arg(long, default_value_t = MappoConfig::default().warm)]
    pub warm: String,
    /// Time constant of the discount, in seconds of plant time.
    #[arg(long, default_value_t = MappoConfig::default().horizon_s, value_parser = common::positive_seconds_arg)]
    pub horizon_s: f64,
    /// Time constant of GAE's lambda, in seconds of plant time.
    #[arg(long, default_value_t = MappoConfig::default().lambda_s, value_parser = common::positive_seconds_arg)]
    pub lambda_s: f64,
    /// Adam's learning rate at the start (annealed linearly to 0).
    #[arg(long, default_value_t = MappoConfig::default().lr, value_parser = common::unit_open_arg)]
    pub ppo_lr: f64,
    /// Passes over each update's decisions.
    #[arg(long, default_value_t = MappoConfig::default().epochs, value_parser = common::positive_count_arg)]
    pub ppo_epochs: usize,
    /// Minibatches per pass.
    #[arg(long, default_value_t = MappoConfig::default().minibatches, value_parser = common::positive_count_arg)]
    pub ppo_minibatches: usize,
    /// Clipping epsilon of the ratio (and of the value, in normalised units).
    #[arg(long, default_value_t = MappoConfig::default().clip, value_parser = |s: &str| common::unit_open_arg(s).map(|x| x as f32))]
    pub ppo_clip: f32,
    /// Entropy bonus at the start (annealed linearly to 0; 0: off), of
    /// both actors unless --ppo-entropy-junction is given.
    #[arg(long, default_value_t = MappoConfig::default().entropy, value_parser = |s: &str| common::weight_arg(s).map(|x| x as f32))]
    pub ppo_entropy: f32,
    /// The junction actor's entropy bonus at the start (default: as
    /// --ppo-entropy); `--ppo-entropy 0.01 --ppo-entropy-junction 0` keeps
    /// the incoming actor from settling early and leaves the junctions free.
    #[arg(long, value_parser = |s: &str| common::weight_arg(s).map(|x| x as f32))]
    pub ppo_entropy_junction: Option<f32>,
    /// Other entropy bonuses to train with, each a run of its own on the
    /// same seeds, side by side (comma-separated; `none`: --ppo-entropy
    /// alone); the kept actors are the best of every run on the selection
    /// seeds. Which bonus suits a plant depends on the plant.
    #[arg(long, default_value_t = EntropyArms(MappoConfig::default().entropy_arms), value_parser = entropy_arms_arg)]
    pub ppo_entropy_arms: EntropyArms,
    /// Clip each step's gradient to this global L2 norm.
    #[arg(long, default_value_t = MappoConfig::default().max_grad_norm.unwrap_or(0.5), value_parser = common::grad_norm_arg)]
    pub ppo_max_grad_norm: f32,
    /// Stop an update's epochs once an actor's approximate KL passes this.
    #[arg(long, default_value_t = MappoConfig::default().target_kl.unwrap_or(0.02), value_parser = |s: &str| common::weight_arg(s).map(|x| x as f32))]
    pub target_kl: f32,
    /// Critic-only epochs on the first batch, before the first policy step.
    #[arg(long, default_value_t = MappoConfig::default().critic_warmup_epochs, value_parser = common::count_arg)]
    pub critic_warmup_epochs: usize,
    /// Hidden width of the actors (both layers).
    #[arg(long, default_value_t = MappoConfig::default().actor_hidden, value_parser = common::width_arg)]
    pub actor_hidden: usize,
    /// Hidden width of the critic (both layers).
    #[arg(long, default_value_t = MappoConfig::default().critic_hidden, value_parser = common::width_arg)]
    pub critic_hidden: usize,
    /// Evaluate the actors greedy and sampled on the selection seeds every
    /// this many updates (and after the last).
    #[arg(long, default_value_t = MappoConfig::default().select_every, value_parser = common::positive_count_arg)]
    pub select_every: usize,
    /// Held-out seeds of the closing report (from 0).
    #[arg(long, default_value_t = MappoConfig::default().test_seeds, value_parser = common::seeds_arg)]
    pub held_out_seeds: usize,
    /// The paper's assisted training: an assistant on each learning agent's
    /// odd decisions (none, random, low, medium, high, a heuristic file, or
    /// a MAPPO checkpoint of the plant: MARL*). Its decisions shape the
    /// returns but are not trained on; `eval --assist` evaluates with it.
    #[arg(long, default_value_t = MappoConfig::default().assist)]
    pub ppo_assist: String,
    /// Which agents learn: both (the paper's hybrid) or incoming (the
    /// junctions follow the junction rule: the paper's MARL + X).
    #[arg(long, value_enum, default_value_t = MappoConfig::default().learn)]
    pub ppo_learn: crate::learn::mappo::Learn,
    /// One centralised critic for both classes (joint) or one per class
    /// (separate).
    #[arg(long, value_enum, default_value_t = MappoConfig::default().critic)]
    pub ppo_critic: crate::learn::net::CriticDesign,
    /// The actors also read the plant's static facts (a storage's travel to
    /// and from the points and its loop's length, a junction's pallet
    /// shares), which let one shared actor treat each storage and junction
    /// apart (`--ppo-facts false`: the rows without them).
    #[arg(long, default_value_t = MappoConfig::default().facts, num_args = 0..=1, default_missing_value = "true", action = clap::ArgAction::Set, value_parser = clap::builder::BoolishValueParser::new())]
    pub ppo_facts: bool,
    /// Probability of the junction rule's action in the untrained junction
    /// actor (0.5: a coin that still reads the rule). The warm-start
    /// candidate is the rule itself whatever this is.
    #[arg(long, default_value_t = MappoConfig::default().junction_start, value_parser = common::open_probability_arg)]
    pub ppo_junction_start: f64,
    /// Selection also tries the actors greedy at the incoming points and
    /// sampled at the junctions, where one shared junction actor may play
    /// a mixed strategy best (`false`: greedy and sampled only).
    #[arg(long, default_value_t = MappoConfig::default().serve_junctions, num_args = 0..=1, default_missing_value = "true", action = clap::ArgAction::Set, value_parser = clap::builder::BoolishValueParser::new())]
    pub ppo_serve_junctions: bool,
    /// Each storage and each junction has a bias of its own on top of the
    /// shared actor's logit (MAPPO's agent identity; it starts at 0).
    #[arg(long, default_value_t = MappoConfig::default().agent_bias, num_args = 0..=1, default_missing_value = "true", action = clap::ArgAction::Set, value_parser = clap::builder::BoolishValueParser::new())]
    pub ppo_agent_bias: bool,
}

impl MappoArgs {
    /// The MAPPO configuration of these flags and the shared ones of `a`
    /// (`--eval-seeds`: the selection seeds, default 20).
    pub fn config(&self, a: &TrainArgs) -> MappoConfig {
        let d = MappoConfig::default();
        MappoConfig {
            updates: self.updates,
            episodes_per_update: self.episodes_per_update,
            min_decisions: self.min_decisions,
            warm: self.warm.clone(),
            horizon_s: self.horizon_s,
            lambda_s: self.lambda_s,
            lr: self.ppo_lr,
            clip: self.ppo_clip,
            epochs: self.ppo_epochs,
            minibatches: self.ppo_minibatches,
            entropy: self.ppo_entropy,
            max_grad_norm: Some(self.ppo_max_grad_norm),
            target_kl: (self.target_kl > 0.0).then_some(self.target_kl),
            critic_warmup_epochs: self.critic_warmup_epochs,
            actor_hidden: self.actor_hidden,
            critic_hidden: self.critic_hidden,
            select_every: self.select_every,
            select_seeds: a.eval_seeds.unwrap_or(d.select_seeds),
            test_seeds: self.held_out_seeds,
            seed: a.seed,
            assist: self.ppo_assist.clone(),
            learn: self.ppo_learn,
            critic: self.ppo_critic,
            facts: self.ppo_facts,
            junction_start: self.ppo_junction_start,
            serve_junctions: self.ppo_serve_junctions,
            entropy_junction: self.ppo_entropy_junction,
            entropy_arms: self.ppo_entropy_arms.0.clone(),
            agent_bias: self.ppo_agent_bias,
            ..d
        }
    }
}

/// `--ppo-entropy-arms`: bonuses, or `none`.
#[derive(Debug, Clone, PartialEq)]
pub struct EntropyArms(pub Vec<f32>);

impl std::fmt::Display for EntropyArms {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&list_text(self.0.iter().map(|x| x.to_string())))
    }
}

/// The word for an empty list.
const NONE: &str = "none";

fn list_text(items: impl Iterator<Item = String>) -> String {
    let items: Vec<String> = items.collect();
    match items.is_empty() {
        true => NONE.to_string(),
        false => items.join(","),
    }
}

fn entropy_arms_arg(s: &str) -> std::result::Result<EntropyArms, String> {
    if s.trim() == NONE {
        return Ok(EntropyArms(Vec::new()));
    }
    s.split(',')
        .map(|x| common::weight_arg(x.trim()).map(|x| x as f32))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map(EntropyArms)
        .map_err(|e| format!("{e} (a comma-separated list of bonuses, or `{NONE}`)"))
}

/// A recipe's configuration as its checkpoints store it.
pub trait RecipeConfig: Serialize {
    /// The recipe whose configuration it is.
    const RECIPE: Recipe;
}

impl RecipeConfig for SearchRecipe {
    const RECIPE: Recipe = Recipe::Search;
}

impl RecipeConfig for TrainConfig {
    const RECIPE: Recipe = Recipe::Paper;
}

impl RecipeConfig for MappoConfig {
    const RECIPE: Recipe = Recipe::Mappo;
}

/// The `mhs-des train` line that gives `config` (defaults left out; no
/// `--layout` or `--out`), for `checkpoint info`.
///
/// Derived from the flags' definitions, not written again: for every field
/// of `config` (in its order) that the line so far does not give, the first
/// flag of `train` that, given that field's value, gets it right and leaves
/// more fields right than before is added (each try is parsed by clap and
/// built into a configuration by the recipe's own `Args` struct, so another
/// recipe's flags are refused there too); then every flag that the others
/// already imply is dropped (`--hybrid` beside `--junctions-only`). Fields no flag
/// sets (PPO's weight decay, the seed bases) stay as they are: a library
/// caller's other values show in `checkpoint info`'s table.
pub fn command_line<C: RecipeConfig>(config: &C) -> String {
    let mut line = vec!["mhs-des".to_string(), "train".to_string()];
    if C::RECIPE != DEFAULT_RECIPE {
        line.extend(["--recipe".to_string(), C::RECIPE.word()]);
    }
    let cmd = TrainArgs::augment_args(Command::new("train"));
    // The configuration a set of flags gives, as (field, value) pairs.
    let parse = |flags: &[Vec<String>]| -> Option<Vec<(String, Value)>> {
        let argv = line.iter().skip(1).chain(flags.iter().flatten());
        let m = cmd.clone().try_get_matches_from(argv).ok()?;
        let a = TrainArgs::from_arg_matches(&m).ok()?;
        a.config_fields()
    };
    let Some(want) = fields_of(config) else {
        return line.join(" ");
    };
    let right = |got: &[(String, Value)]| got.iter().zip(&want).filter(|(g, w)| g == w).count();
    let mut flags: Vec<Vec<String>> = Vec::new();
    let mut now = parse(&flags).unwrap_or_default();
    for (i, (_, value)) in want.iter().enumerate() {
        if now.get(i) == want.get(i) {
            continue;
        }
        for arg in cmd.get_arguments() {
            let (Some(long), true) = (arg.get_long(), arg.get_id() != RECIPE) else {
                continue;
            };
            let flag = match (arg.get_action().takes_values(), value) {
                (true, v) => match value_text(v) {
                    Some(t) => vec![format!("--{long}"), t],
                    None => continue,
                },
                (false, Value::Bool(true)) => vec![format!("--{long}")],
                (false, _) => continue,
            };
            let mut trial = flags.clone();
            trial.push(flag);
            if let Some(got) = parse(&trial) {
                if got.get(i) == want.get(i) && right(&got) > right(&now) {
                    (flags, now) = (trial, got);
                    break;
                }
            }
        }
    }
    let mut i = 0;
    while i < flags.len() {
        let mut fewer = flags.clone();
        fewer.remove(i);
        if parse(&fewer).as_ref() == Some(&now) {
            flags = fewer;
        } else {
            i += 1;
        }
    }
    line.extend(flags.into_iter().flatten());
    line.join(" ")
}

/// The leaves of `x`'s JSON in field order, `a.b` for nested ones, read
/// back from its text, so f32 fields read as written (0.2, not the f64
/// widening 0.20000000298023224).
fn fields_of<T: Serialize>(x: &T) -> Option<Vec<(String, Value)>> {
    let text = serde_json::to_string(x).ok()?;
    serde_json::from_str::<Fields>(&text).ok().map(|f| f.0)
}

/// A JSON object's leaves in document order (serde_json's [`Value`] keeps
/// an object's keys sorted).
struct Fields(Vec<(String, Value)>);

impl<'de> serde::Deserialize<'de> for Fields {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Fields, D::Error> {
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum Node {
            Object(Fields),
            Leaf(Value),
        }
        struct Object;
        impl<'de> serde::de::Visitor<'de> for Object {
            type Value = Fields;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Fields, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = m.next_entry::<String, Node>()? {
                    match v {
                        Node::Object(Fields(inner)) => {
                            out.extend(inner.into_iter().map(|(k2, x)| (format!("{k}.{k2}"), x)))
                        }
                        Node::Leaf(x) => out.push((k, x)),
                    }
                }
                Ok(Fields(out))
            }
        }
        d.deserialize_map(Object)
    }
}

/// A JSON value as a flag's value on the command line (numbers as Rust
/// prints them: `120`, not `120.0`); `None` for what no flag value writes.
fn value_text(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Bool(b) => Some(b.to_string()),
        Value::Number(n) => Some(match (n.as_u64(), n.as_f64()) {
            (Some(u), _) => u.to_string(),
            (None, Some(f)) => f.to_string(),
            (None, None) => n.to_string(),
        }),
        Value::Array(xs) => xs
            .iter()
            .map(value_text)
            .collect::<Option<Vec<_>>>()
            .map(|t| list_text(t.into_iter())),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::net::CriticDesign;

    /// The configuration `line` (without `mhs-des`) gives.
    fn parsed(line: &str) -> TrainArgs {
        let m = TrainArgs::augment_args(Command::new("train"))
            .try_get_matches_from(line.split(' ').skip(1))
            .unwrap();
        TrainArgs::from_arg_matches(&m).unwrap()
    }

    #[test]
    fn init_is_a_fine_tune_unless_the_iterations_are_given() {
        let recipe = |line: &str| {
            let a = parsed(line);
            let RecipeArgs::Search(s) = &a.recipe else {
                panic!("{line}")
            };
            let r = s.recipe(&a);
            (r.warm_iters, r.fine_iters)
        };
        let d = SearchRecipe::default();
        assert_eq!(recipe("mhs-des train"), (d.warm_iters, d.fine_iters));
        assert_eq!(recipe("mhs-des train --init general"), FINE_TUNE_ITERS);
        assert_eq!(
            recipe("mhs-des train --init general --warm-iters 3"),
            (3, FINE_TUNE_ITERS.1)
        );
        // A fine-tune's checkpoint says how to make it again, in the fewest flags.
        let ft = SearchRecipe {
            init: Some("general".into()),
            warm_iters: FINE_TUNE_ITERS.0,
            fine_iters: FINE_TUNE_ITERS.1,
            ..d
        };
        assert_eq!(command_line(&ft), "mhs-des train --init general");
    }

    #[test]
    fn the_search_recipe_names_its_own_flags() {
        let d = SearchRecipe::default();
        assert_eq!(command_line(&d), "mhs-des train");
        let c = SearchRecipe {
            hidden: 4,
            population: 16,
            unpaired: true,
            ..d
        };
        assert_eq!(
            command_line(&c),
            "mhs-des train --scorer-hidden 4 --population 16 --unpaired"
        );
    }

    #[test]
    fn default_is_the_paper_and_round_trips() {
        let d = TrainConfig::default();
        assert_eq!(command_line(&d), "mhs-des train --recipe paper");
        let mut c = d.clone();
        c.per_storage = true;
        c.ppo.time_horizon_s = Some(120.0);
        c.ppo.max_grad_norm = Some(0.5);
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<TrainConfig>(&json).unwrap(), c);
        assert_eq!(
            command_line(&c),
            "mhs-des train --recipe paper --per-storage --time-horizon-s 120 --max-grad-norm 0.5"
        );
    }

    #[test]
    fn every_flag_set_line_gives_back_its_configuration() {
        let search = SearchRecipe {
            hidden: 3,
            warm_iters: 2,
            fine_iters: 1,
            population: 9,
            elite: 4,
            train_seeds: 5,
            select_seeds: 6,
            test_seeds: 7,
            seed: 8,
            unpaired: true,
            fine_width: 0.2,
            residual_width: 0.3,
            ..SearchRecipe::default()
        };
        let line = command_line(&search);
        let a = parsed(&line);
        let RecipeArgs::Search(s) = &a.recipe else {
            panic!("{line}")
        };
        assert_eq!(s.recipe(&a), search, "{line}");
        let d = TrainConfig::default();
        let paper = TrainConfig {
            episodes: 7,
            assist: "policies/x.ron".into(),
            hybrid: true,
            junctions_only: false,
            critic: CriticDesign::Joint,
            share: true,
            per_storage: true,
            hidden: 32,
            per_storage_hidden: 8,
            seed: 3,
            init: Some("init.safetensors".into()),
            batch: 4,
            eval_every: 0,
            eval_seeds: 5,
            eval_sample: true,
            ppo: PpoConfig {
                gamma: 0.95,
                time_horizon_s: Some(60.5),
                clip: 0.1,
                lr: 3e-4,
                epochs: 2,
                minibatches: 3,
                entropy: 0.01,
                adv_norm: true,
                imitation: 0.25,
                max_grad_norm: Some(0.5),
                ..d.ppo
            },
        };
        for (c, expect) in [
            (paper.clone(), "--hybrid --critic joint"),
            (
                TrainConfig {
                    junctions_only: true,
                    ..paper.clone()
                },
                "--junctions-only --critic joint",
            ),
        ] {
            let line = command_line(&c);
            assert!(line.contains(expect), "{line}");
            let a = parsed(&line);
            let RecipeArgs::Paper(p) = &a.recipe else {
                panic!("{line}")
            };
            assert_eq!(p.config(&a), c, "{line}");
        }
    }

    #[test]
    fn a_flag_of_the_other_recipe_is_a_clap_conflict() {
        let cmd = || TrainArgs::augment_args(Command::new("train"));
        for (argv, says) in [
            (
                &["train", "--episodes", "5"][..],
                "--episodes belongs to --recipe paper; add --recipe paper to use it",
            ),
            (
                &["train", "--recipe", "paper", "--population", "5", "--unpaired"][..],
                "--population, --unpaired belong to --recipe search; add --recipe search to use them",
            ),
        ] {
            let m = cmd().try_get_matches_from(argv).unwrap();
            let e = TrainArgs::from_arg_matches(&m).unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict);
            let text = e.to_string();
            assert!(text.contains(says), "{text}");
            assert!(text.contains("Usage: mhs-des train"), "{text}");
        }
        // A flag both share, and the recipe's own, are fine; so is a
        // default given explicitly only for the chosen recipe.
        let m = cmd()
            .try_get_matches_from(["train", "--recipe", "paper", "--seed", "2", "--lr", "0.01"])
            .unwrap();
        assert!(TrainArgs::from_arg_matches(&m).is_ok());
    }
}
