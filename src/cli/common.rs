//! Arguments and helpers every command shares: where the plant comes from,
//! how checkpoints act, the thread pool, and writing output files.

use crate::model::layout::{limits, Layout, LayoutError};
use crate::model::plant::Plant;
use crate::registry::{resolve, Options, PolicyPair};
use crate::study::eval::{contenders, Contender};
use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where the plant comes from.
#[derive(Args, Debug, Clone)]
pub struct PlantArgs {
    /// Layout RON file (default: the embedded three_loop plant).
    #[arg(long)]
    pub layout: Option<PathBuf>,
    /// Episode length in hours, at most 2777.8 (10^7 s; default: the
    /// layout's horizon).
    #[arg(long, value_parser = hours_arg)]
    pub hours: Option<f64>,
}

impl PlantArgs {
    /// Loads, checks and compiles the plant.
    pub fn plant(&self) -> Result<Arc<Plant>> {
        if let Some(h) = self.hours {
            // Parsed by `hours_arg`, but the struct may be built by hand.
            hours_arg(&h.to_string()).map_err(|m| anyhow::anyhow!("--hours {m} (got {h})"))?;
        }
        let hours = |mut l: Layout| -> Result<Layout, LayoutError> {
            if let Some(h) = self.hours {
                l.horizon_s = h * 3600.0;
            }
            Ok(l)
        };
        Ok(Arc::new(match &self.layout {
            Some(p) => Plant::load_with(p, hours)?,
            None => Plant::compile(hours(Layout::three_loop())?, "three_loop")?,
        }))
    }
}

/// Options for MARL checkpoints (`*.safetensors`, `marl`) among the policies.
#[derive(Args, Debug, Clone, Copy)]
pub struct MarlArgs {
    /// Assisted evaluation: interleave each checkpoint's training assistant
    /// (even decisions: actor, odd: assistant); default non-assisted (NA).
    #[arg(long)]
    pub assist: bool,
    /// Sample the actors' actions instead of argmax.
    #[arg(long)]
    pub sample: bool,
    /// Let a checkpoint run on a plant other than the one it was trained
    /// on, when its actors can move (per-storage actors with the same number
    /// of junctions; one shared actor or as many incoming agents). Says on
    /// stderr what differs.
    #[arg(long)]
    pub other_layout: bool,
}

impl MarlArgs {
    /// These options for [`crate::registry::resolve`].
    pub fn options(&self) -> Options {
        Options {
            sample: self.sample,
            assist: self.assist,
            other_layout: self.other_layout,
        }
    }

    /// The policy pair of `word` and `junction` ([`crate::registry::resolve`]),
    /// its notes said on stderr.
    pub fn pair(&self, word: &str, junction: &str, plant: &Plant) -> Result<PolicyPair> {
        let pair = resolve(word, junction, plant, self.options())?;
        for note in &pair.notes {
            eprintln!("{note}");
        }
        Ok(pair)
    }

    /// One contender per policy word (labelled by the word), each paired
    /// with `junction` by [`crate::registry::resolve`], notes said on
    /// stderr; an empty list is an error.
    pub fn contenders(
        &self,
        words: &[String],
        junction: &str,
        plant: &Plant,
    ) -> Result<Vec<Contender>> {
        let (v, notes) = contenders(words, junction, plant, self.options())?;
        for note in &notes {
            eprintln!("{note}");
        }
        if v.is_empty() {
            bail!("--policies is empty");
        }
        Ok(v)
    }
}

/// The policy words every policy flag takes (`--policy`, `--policies`),
/// as a literal so that each flag's help can `concat!` it.
macro_rules! policy_words {
    () => {
        "random, low, medium, high, a policies/*.ron file, general (the shipped generalist, policies/general.safetensors, on any plant), marl (the plant's own shipped checkpoint, policies/PLANT/marl.safetensors; the generalist on a plant without one), marl.safetensors (the paper recipe's MAPPO, three_loop's sizes) or a *.safetensors checkpoint"
    };
}
pub(crate) use policy_words;

/// The policies of a one-policy command (`run`, `analyze`): the incoming
/// word and the junction word ([`crate::registry::resolve`] pairs them).
/// `run` says more about `--junction` (`mut_arg` on its arguments).
#[derive(Args, Debug, Clone)]
pub struct PolicyArgs {
    /// The incoming policy's word.
    #[arg(long, default_value = "high", help = concat!("Incoming policy: ", policy_words!()))]
    pub policy: String,
    /// Junction policy.
    #[arg(long, default_value = "rule")]
    pub junction: String,
}

impl PolicyArgs {
    /// The policy pair ([`MarlArgs::pair`]).
    pub fn pair(&self, marl: &MarlArgs, plant: &Plant) -> Result<PolicyPair> {
        marl.pair(&self.policy, &self.junction, plant)
    }

    /// The pair as the one contender of a study ([`MarlArgs::contenders`]).
    pub fn contenders(&self, marl: &MarlArgs, plant: &Plant) -> Result<Vec<Contender>> {
        marl.contenders(std::slice::from_ref(&self.policy), &self.junction, plant)
    }
}

/// The policies a study compares (`eval`, `sweep`): incoming words, each
/// paired with the one junction word, and the one the others are compared
/// to. `sweep` has its own default and says more (`mut_arg` on its
/// arguments).
#[derive(Args, Debug, Clone)]
pub struct PoliciesArgs {
    /// The incoming policies' words.
    #[arg(
        long,
        default_value = "random,low,medium,high",
        value_delimiter = ',',
        help = concat!("Comma-separated incoming policies, each ", policy_words!())
    )]
    pub policies: Vec<String>,
    /// Junction policy for all of them.
    #[arg(long, default_value = "rule")]
    pub junction: String,
    /// Policy the others are compared to (default: the first).
    #[arg(long)]
    pub baseline: Option<String>,
}

impl PoliciesArgs {
    /// One contender per word ([`MarlArgs::contenders`]).
    pub fn contenders(&self, marl: &MarlArgs, plant: &Plant) -> Result<Vec<Contender>> {
        marl.contenders(&self.policies, &self.junction, plant)
    }

    /// Where `--baseline` stands among the words (default: the first).
    pub fn baseline(&self) -> Result<usize> {
        match self.baseline.as_deref() {
            Some(b) => self
                .policies
                .iter()
                .position(|w| w == b)
                .with_context(|| format!("--baseline {b} is not one of --policies")),
            None => Ok(0),
        }
    }
}

/// One of the files a command writes on request (`--NAME FILE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// `--csv`.
    Csv,
    /// `--json`.
    Json,
    /// `--svg`.
    Svg,
    /// `run --trace`.
    Trace,
    /// `run --trace-svg`.
    TraceSvg,
    /// `run --replay`.
    Replay,
}

impl Output {
    /// The clap id, as the derive names a field; the flag is this with
    /// dashes, the value name in capitals.
    fn id(self) -> &'static str {
        match self {
            Output::Csv => "csv",
            Output::Json => "json",
            Output::Svg => "svg",
            Output::Trace => "trace",
            Output::TraceSvg => "trace_svg",
            Output::Replay => "replay",
        }
    }
}

/// A command's output flags: which files it writes on request, in the
/// order its `--help` lists them (the first one given also names the
/// progress log), each with what its file holds.
pub trait Outputs {
    /// The flags and their help, in order.
    const FILES: &'static [(Output, &'static str)];
}

/// Declares a command's [`Outputs`]: a unit type and its flags in order,
/// `Csv: "help", Json: "help", ...` (help without a closing period, as
/// clap shows doc comments).
macro_rules! outputs {
    ($(#[$doc:meta])* $name:ident { $($out:ident: $help:expr),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone)]
        pub struct $name;

        impl $crate::cli::common::Outputs for $name {
            const FILES: &'static [($crate::cli::common::Output, &'static str)] =
                &[$(($crate::cli::common::Output::$out, $help)),*];
        }
    };
}
pub(crate) use outputs;

/// The output files a command was asked for ([`Outputs`] says which flags
/// it has). Its clap arguments are built from that table by hand: a
/// derived flattened struct would give every command the same flags in the
/// same order, but `analyze` lists `--json` first (which also names its
/// progress log) and `headroom` has only `--json`.
#[derive(Debug, Clone)]
pub struct OutputArgs<O> {
    given: Vec<(Output, PathBuf)>,
    files: std::marker::PhantomData<O>,
}

impl<O: Outputs> OutputArgs<O> {
    /// The path of `out`, if given.
    pub fn get(&self, out: Output) -> Option<&Path> {
        self.given
            .iter()
            .find(|(o, _)| *o == out)
            .map(|(_, p)| p.as_path())
    }

    /// Every flag's path (or none) in the command's order: the progress
    /// log goes beside the first one given.
    pub fn listed(&self) -> Vec<Option<&Path>> {
        O::FILES.iter().map(|&(out, _)| self.get(out)).collect()
    }

    /// Prepares the files given, in order, then `more` ([`prepare_outputs`]).
    pub fn prepare<'a>(&'a self, more: impl IntoIterator<Item = &'a Path>) -> Result<()> {
        prepare_outputs(self.listed().into_iter().flatten().chain(more))
    }

    /// Writes `out` with `write` if it was asked for, and says so.
    pub fn save(
        &self,
        out: Output,
        write: impl FnOnce(&Path) -> std::io::Result<()>,
    ) -> Result<()> {
        save(self.get(out), write)
    }

    /// Writes `out`, if it was asked for, with the text `text` makes
    /// ([`write_file`]), and says so.
    pub fn save_text(&self, out: Output, text: impl FnOnce() -> String) -> Result<()> {
        if let Some(p) = self.get(out) {
            write_file(p, &text())?;
            eprintln!("wrote {}", p.display());
        }
        Ok(())
    }
}

impl<O: Outputs> clap::FromArgMatches for OutputArgs<O> {
    fn from_arg_matches(m: &clap::ArgMatches) -> std::result::Result<Self, clap::Error> {
        let mut v = OutputArgs {
            given: Vec::new(),
            files: std::marker::PhantomData,
        };
        v.update_from_arg_matches(m)?;
        Ok(v)
    }

    fn update_from_arg_matches(
        &mut self,
        m: &clap::ArgMatches,
    ) -> std::result::Result<(), clap::Error> {
        for &(out, _) in O::FILES {
            if let Some(p) = m.get_one::<PathBuf>(out.id()) {
                self.given.retain(|(o, _)| *o != out);
                self.given.push((out, p.clone()));
            }
        }
        Ok(())
    }
}

impl<O: Outputs> Args for OutputArgs<O> {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        O::FILES.iter().fold(cmd, |cmd, &(out, help)| {
            cmd.arg(
                clap::Arg::new(out.id())
                    .long(out.id().replace('_', "-"))
                    .value_name(out.id().to_ascii_uppercase())
                    .value_parser(clap::value_parser!(PathBuf))
                    .action(clap::ArgAction::Set)
                    .help(help),
            )
        })
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

/// Writes an output file the user asked for (none: nothing) with `write`,
/// an error naming the file, and says on stderr that it was written.
pub fn save(path: Option<&Path>, write: impl FnOnce(&Path) -> std::io::Result<()>) -> Result<()> {
    if let Some(p) = path {
        write(p).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

/// Says on stderr when `word` is a tuned heuristic the plant has no
/// constants for, or runs on a file's instead of the built-in ones (see
/// [`crate::registry::untuned_note`]).
pub fn untuned_note(word: &str, plant: &Plant) {
    if let Some(note) = crate::registry::untuned_note(word, plant) {
        eprintln!("{note}");
    }
}

/// The seeds a command runs, `seed_base..seed_base + seeds`; each command
/// picks its defaults (evaluation seeds start at 0, tuning and training
/// seeds at 1 000 000).
#[derive(Args, Debug, Clone, Copy)]
pub struct SeedArgs<const SEEDS: usize, const BASE: u64> {
    /// Number of seeds (1..=100000; the same seeds for every policy and
    /// grid point).
    // `default_value_t` would keep the first command's default for all of
    // them (clap caches it in a static its generic function shares).
    #[arg(long, default_value = SEEDS.to_string(), value_parser = seeds_arg)]
    pub seeds: usize,
    /// First seed (evaluation seeds start at 0; tuning uses 1000000..).
    #[arg(long, default_value = BASE.to_string(), value_parser = seed_arg)]
    pub seed_base: u64,
}

impl<const SEEDS: usize, const BASE: u64> SeedArgs<SEEDS, BASE> {
    /// The seeds, checked.
    pub fn range(&self) -> Result<Vec<u64>> {
        seed_range(self.seed_base, self.seeds)
    }
}

/// How a long command runs: its worker threads and its progress bar.
#[derive(Args, Debug, Clone, Copy, Default)]
pub struct RunnerArgs {
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long, value_parser = threads_arg)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl RunnerArgs {
    /// Whether to draw a progress bar: not with `--quiet`, nor when stderr
    /// is not a terminal (a log file, CI).
    pub fn progress(&self) -> bool {
        !self.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())
    }
}

/// Most seeds one command runs per policy and grid point: every episode's
/// KPIs are kept for the paired statistics, so this bounds memory.
pub const MAX_SEEDS: usize = 100_000;

/// Most worker threads (`--threads`): far above any core count the work
/// scales to, and low enough that a typo does not spawn thousands.
pub const MAX_THREADS: usize = 256;

/// Parses a whole number in `lo..=hi` for clap; the message states the range
/// (negative numbers reach here too: every subcommand allows them, so that
/// `--seed -1` is answered with the range rather than "unexpected argument").
fn whole(s: &str, lo: u64, hi: u64) -> std::result::Result<u64, String> {
    let t = s.trim();
    let bad = || format!("must be a whole number in {lo}..={hi}");
    if let Ok(v) = t.parse::<u64>() {
        if (lo..=hi).contains(&v) {
            return Ok(v);
        }
    } else if t.parse::<i128>().is_err() {
        return Err(format!("{} (not a whole number)", bad()));
    }
    Err(bad())
}

/// `--seed`, `--seed-base`: any u64.
pub fn seed_arg(s: &str) -> std::result::Result<u64, String> {
    whole(s, 0, u64::MAX)
}

/// `--seeds`: 1 ..= [`MAX_SEEDS`].
pub fn seeds_arg(s: &str) -> std::result::Result<usize, String> {
    whole(s, 1, MAX_SEEDS as u64).map(|v| v as usize)
}

/// `--threads`: 1 ..= [`MAX_THREADS`].
pub fn threads_arg(s: &str) -> std::result::Result<usize, String> {
    whole(s, 1, MAX_THREADS as u64).map(|v| v as usize)
}

/// A count of at least 1 (episodes, batch sizes...), at most 10^9.
pub fn positive_count_arg(s: &str) -> std::result::Result<usize, String> {
    whole(s, 1, 1_000_000_000).map(|v| v as usize)
}

/// Widest hidden layer `train` builds: far above what these small inputs
/// need, and small enough that a typo cannot ask for gigabytes.
pub const MAX_WIDTH: u64 = 4096;

/// A network width: 1..=[`MAX_WIDTH`].
pub fn width_arg(s: &str) -> std::result::Result<usize, String> {
    whole(s, 1, MAX_WIDTH).map(|v| v as usize)
}

/// A count that may be 0, at most 10^9.
pub fn count_arg(s: &str) -> std::result::Result<usize, String> {
    whole(s, 0, 1_000_000_000).map(|v| v as usize)
}

/// `--hours`: more than 0, at most the longest horizon a layout may have.
pub fn hours_arg(s: &str) -> std::result::Result<f64, String> {
    let hi = limits::MAX_HORIZON_S / 3600.0;
    match s.trim().parse::<f64>() {
        Ok(h) if h.is_finite() && h > 0.0 && h <= hi => Ok(h),
        _ => Err(format!("must be a number of hours > 0 and at most {hi:.1}")),
    }
}

/// A finite number in `lo..=hi` (or `(lo, hi]` when `open_lo`), with the
/// range in the message.
fn real(s: &str, lo: f64, hi: f64, open_lo: bool) -> std::result::Result<f64, String> {
    let ok = |x: f64| x.is_finite() && x <= hi && if open_lo { x > lo } else { x >= lo };
    match s.trim().parse::<f64>() {
        Ok(x) if ok(x) => Ok(x),
        _ => Err(format!(
            "must be a number in {}{lo}, {hi}]",
            if open_lo { "(" } else { "[" }
        )),
    }
}

/// A learning rate or a PPO clip: in (0, 1].
pub fn unit_open_arg(s: &str) -> std::result::Result<f64, String> {
    real(s, 0.0, 1.0, true)
}

/// A probability strictly between 0 and 1 (a logit must exist).
pub fn open_probability_arg(s: &str) -> std::result::Result<f64, String> {
    match real(s, 0.0, 1.0, true) {
        Ok(x) if x < 1.0 => Ok(x),
        _ => Err("must be a number in (0, 1)".into()),
    }
}

/// A discount factor: in [0, 1].
pub fn unit_arg(s: &str) -> std::result::Result<f64, String> {
    real(s, 0.0, 1.0, false)
}

/// A gradient-norm bound: in (0, 10^6].
pub fn grad_norm_arg(s: &str) -> std::result::Result<f32, String> {
    real(s, 0.0, 1e6, true).map(|x| x as f32)
}

/// A loss weight (entropy, imitation): in [0, 100].
pub fn weight_arg(s: &str) -> std::result::Result<f64, String> {
    real(s, 0.0, 100.0, false)
}

/// A positive time in seconds, at most the longest horizon.
pub fn positive_seconds_arg(s: &str) -> std::result::Result<f64, String> {
    real(s, 0.0, limits::MAX_HORIZON_S, true)
}

/// Seconds on a time axis: a finite number >= 0.
pub fn seconds_arg(s: &str) -> std::result::Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err("must be a number of seconds >= 0".into()),
    }
}

/// `count` consecutive seeds from `base`, refused if the range would run
/// past `u64::MAX` (it would wrap to seed 0 and repeat seeds).
pub fn seed_range(base: u64, count: usize) -> Result<Vec<u64>> {
    if count == 0 {
        bail!("--seeds must be at least 1");
    }
    match base.checked_add(count as u64 - 1) {
        Some(_) => Ok(crate::sim::episode::seeds(base, count)),
        None => bail!(
            "--seed-base {base} with --seeds {count} runs past the last seed ({}): use a --seed-base of at most {}",
            u64::MAX,
            u64::MAX - (count as u64 - 1)
        ),
    }
}

/// Prepares every output file a command will write, before any work: one
/// rule for all of them. The folder is created; the path must not be a
/// folder and must be writable. A file that did not exist is not left
/// behind, so a command that fails later leaves nothing half-made.
pub fn prepare_outputs<'a>(paths: impl IntoIterator<Item = &'a Path>) -> Result<()> {
    for path in paths {
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating folder {} for output", dir.display()))?;
            }
        }
        if path.is_dir() {
            bail!(
                "{} is a folder; an output file was expected",
                path.display()
            );
        }
        let existed = path.exists();
        std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(path)
            .with_context(|| format!("cannot write output {}", path.display()))?;
        if !existed {
            let _ = std::fs::remove_file(path);
        }
    }
    Ok(())
}

/// Prepares an output folder (`tune --out-dir`): created, and checked.
pub fn prepare_output_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating output folder {}", dir.display()))?;
    if !dir.is_dir() {
        bail!("{} is not a folder", dir.display());
    }
    Ok(())
}

/// Runs `f` on a pool of `threads` threads (default: rayon's global pool).
pub fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match threads {
        Some(n) => {
            if !(1..=MAX_THREADS).contains(&n) {
                bail!("--threads must be in 1..={MAX_THREADS} (got {n})");
            }
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build()?;
            Ok(pool.install(f))
        }
        None => Ok(f()),
    }
}

/// Writes `text` to `path`, creating its folder.
pub fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
    }
    crate::atomic::write(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// A progress bar on stderr (hidden when `show` is false or stderr is not a terminal).
pub fn progress_bar(len: u64, show: bool, what: &str) -> ProgressBar {
    let pb = if show {
        ProgressBar::new(len)
    } else {
        ProgressBar::hidden()
    };
    pb.set_style(
        ProgressStyle::with_template(
            "{msg:>10} [{elapsed_precise}] {wide_bar} {pos}/{len} ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_message(what.to_string());
    pb
}

/// The command line's progress bars are the library's meters.
impl crate::progress::Meter for ProgressBar {
    fn inc(&self, n: u64) {
        ProgressBar::inc(self, n)
    }

    fn set_length(&self, len: u64) {
        ProgressBar::set_length(self, len)
    }

    fn set_position(&self, pos: u64) {
        ProgressBar::set_position(self, pos)
    }

    fn set_message(&self, msg: String) {
        ProgressBar::set_message(self, msg)
    }

    fn finish_and_clear(&self) {
        ProgressBar::finish_and_clear(self)
    }
}
