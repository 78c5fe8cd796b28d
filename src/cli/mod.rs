//! Command-line interface: clap definitions and glue only.

use crate::decision::AgentClass;
use crate::model::plant::{Plant, TICKS_PER_HOUR, TICKS_PER_SECOND};
use crate::policy::to_ron;
use crate::registry::PolicySpec;
use crate::render::replay::{self, Recording};
use crate::render::report;
use crate::rng::Streams;
use crate::sim::engine::Sim;
use crate::sim::episode::run_with_progress;
use crate::study::eval::{run_matrix, summarize};
use crate::study::tune;
use common::progress_bar;
pub mod calibrate;
#[cfg(feature = "marl")]
pub mod checkpoint;
pub mod common;
pub mod headroom;
pub mod resume;
#[cfg(feature = "marl")]
pub mod train;
pub mod whatif;

use common::{
    prepare_output_dir, prepare_outputs, with_threads, write_file, MarlArgs, PlantArgs, RunnerArgs,
    SeedArgs,
};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use serde_json::json;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// mhs-des: conveyor material-handling simulator with pluggable dispatchers.
#[derive(Parser, Debug)]
#[command(name = "mhs-des", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Simulate one episode and print its KPIs.
    Run(RunArgs),
    /// Evaluate policies over many seeds (paired, in parallel).
    ///
    /// Outputs are written whole or not at all. A progress log beside the
    /// first output file (NAME.progress.jsonl, or --log FILE) lets a killed
    /// or interrupted (Ctrl-C) run continue with --resume and end with the
    /// same bytes as an uninterrupted one; a kill loses at most the
    /// episodes that were running (docs/robustness.md).
    Eval(EvalArgs),
    /// Grid-search the heuristics' constants on training seeds.
    ///
    /// The best go where `--policy high` on that layout looks first:
    /// `policies/<name>/` beside the layout file, or in the folder above it
    /// when that has a `policies/` folder (`layouts/ring4.ron` ->
    /// `policies/ring4/`), whatever the working folder (docs/policies.md).
    ///
    /// Outputs are written whole or not at all. A progress log beside the
    /// first output file (NAME.progress.jsonl, or --log FILE) lets a killed
    /// or interrupted (Ctrl-C) run continue with --resume and end with the
    /// same bytes as an uninterrupted one; a kill loses at most the
    /// episodes that were running (docs/robustness.md).
    Tune(TuneArgs),
    /// Learn dispatchers for a plant into a checkpoint (default: the search recipe, which reports against the tuned heuristics; --recipe paper: the paper's event-based MAPPO).
    ///
    /// Outputs are written whole or not at all. The search recipe keeps a
    /// progress log beside the checkpoint (X.progress.jsonl): a killed or
    /// interrupted (Ctrl-C) run continues with --resume and writes the same
    /// checkpoint bytes; a kill loses at most the running iteration
    /// (docs/robustness.md).
    #[cfg(feature = "marl")]
    Train(train::TrainArgs),
    /// Inspect MARL checkpoints.
    #[cfg(feature = "marl")]
    #[command(subcommand)]
    Checkpoint(checkpoint::CheckpointCommand),
    /// Fit a layout's free parameters to observed statistics (a digital
    /// twin's calibration).
    Calibrate(calibrate::CalibrateArgs),
    /// Inspect layouts.
    #[command(subcommand)]
    Layout(LayoutCommand),
    /// Sweep layout parameters over a grid (what-if study).
    ///
    /// Outputs are written whole or not at all. A progress log beside the
    /// first output file (NAME.progress.jsonl, or --log FILE) lets a killed
    /// or interrupted (Ctrl-C) run continue with --resume and end with the
    /// same bytes as an uninterrupted one; a kill loses at most the
    /// episodes that were running (docs/robustness.md).
    Sweep(whatif::SweepArgs),
    /// Bottleneck report: utilisation, occupancy, capacity bound.
    ///
    /// Outputs are written whole or not at all. A progress log beside the
    /// first output file (NAME.progress.jsonl, or --log FILE) lets a killed
    /// or interrupted (Ctrl-C) run continue with --resume and end with the
    /// same bytes as an uninterrupted one; a kill loses at most the
    /// episodes that were running (docs/robustness.md).
    Analyze(whatif::AnalyzeArgs),
    /// Plot decision traces from `run --trace` over time.
    Timeline(whatif::TimelineArgs),
    /// How much room a plant leaves above a base policy: a clairvoyant
    /// rollout bound and the best linear rule found by search.
    ///
    /// Outputs are written whole or not at all. A progress log beside the
    /// first output file (NAME.progress.jsonl, or --log FILE) lets a killed
    /// or interrupted (Ctrl-C) run continue with --resume and end with the
    /// same bytes as an uninterrupted one; a kill loses at most the
    /// episodes that were running (docs/robustness.md).
    Headroom(headroom::HeadroomArgs),
}

/// Layout subcommands.
#[derive(Subcommand, Debug)]
pub enum LayoutCommand {
    /// Validate a layout file and print its summary, or every problem found.
    Check {
        /// The RON file.
        file: PathBuf,
    },
    /// Draw a layout as SVG (optionally coloured by a run's utilisation).
    Draw(whatif::DrawArgs),
}

/// `run` shows a progress bar from this horizon on (10 simulated hours,
/// about a tenth of a second of work on three_loop).
pub const RUN_PROGRESS_FROM: crate::model::plant::Tick = (10.0 * TICKS_PER_HOUR) as _;

/// `run` arguments.
#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    /// Plant.
    pub plant: PlantArgs,
    /// Incoming policy: random, low, medium, high, a policies/*.ron file, marl (the plant's own shipped checkpoint, policies/PLANT/marl.safetensors; policies/marl.safetensors on a plant without one) or a *.safetensors checkpoint.
    #[arg(long, default_value = "high")]
    pub policy: String,
    /// Junction policy: rule, random (junction-random), or a policy file; a
    /// hybrid checkpoint given as --policy also takes the junctions.
    #[arg(long, default_value = "rule")]
    pub junction: String,
    /// Seed (0..=18446744073709551615).
    #[arg(long, default_value_t = 0, value_parser = common::seed_arg)]
    pub seed: u64,
    /// Print the KPIs as JSON instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Write the event log as CSV (`--help` for its columns).
    #[arg(long, long_help = format!("Write the event log as CSV. {}", report::LOG_CSV_HELP))]
    pub events_out: Option<PathBuf>,
    /// Write one row per decision as CSV (tick, agent, observation summary,
    /// action, override).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Draw the incoming agents' decisions over time as SVG.
    #[arg(long)]
    pub trace_svg: Option<PathBuf>,
    /// Write a replay of the episode: one self-contained HTML page that
    /// plays it back on the layout drawing from the engine's event log
    /// (docs/replay.md).
    #[arg(long)]
    pub replay: Option<PathBuf>,
    #[command(flatten)]
    /// How MARL checkpoints act.
    pub marl: MarlArgs,
}

/// `eval` arguments.
#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    /// Plant.
    pub plant: PlantArgs,
    /// Comma-separated incoming policies, each random, low, medium, high, a policies/*.ron file, marl (the plant's own shipped checkpoint, policies/PLANT/marl.safetensors; policies/marl.safetensors on a plant without one) or a *.safetensors checkpoint.
    #[arg(long, default_value = "random,low,medium,high", value_delimiter = ',')]
    pub policies: Vec<String>,
    /// Junction policy for all of them.
    #[arg(long, default_value = "rule")]
    pub junction: String,
    #[command(flatten)]
    /// Seeds.
    pub seeds: SeedArgs<150, 0>,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: RunnerArgs,
    /// Policy the others are compared to (default: the first).
    #[arg(long)]
    pub baseline: Option<String>,
    /// Write one row per episode as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the summaries as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Draw box plots of throughput per policy as SVG.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Seed whose episode of the first policy `--replay` records.
    #[arg(long, value_parser = common::seed_arg, requires = "replay")]
    pub replay_seed: Option<u64>,
    /// Write a replay (a self-contained HTML page, docs/replay.md) of the
    /// first policy's episode on `--replay-seed`.
    #[arg(long, requires = "replay_seed")]
    pub replay: Option<PathBuf>,
    #[command(flatten)]
    /// How MARL checkpoints act.
    pub marl: MarlArgs,
    #[command(flatten)]
    /// Progress log and resuming.
    pub resume: resume::ResumeArgs,
}

/// `tune` arguments.
#[derive(Args, Debug)]
pub struct TuneArgs {
    #[command(flatten)]
    /// Plant.
    pub plant: PlantArgs,
    /// Which heuristic: high, medium, or all.
    #[arg(long, default_value = "all")]
    pub heuristic: String,
    /// Junction policy the constants are tuned with (rule, junction-random
    /// or a checkpoint whose junction actors then decide).
    #[arg(long, default_value = "rule")]
    pub junction: String,
    #[command(flatten)]
    /// Training seeds per grid point (keep them away from evaluation seeds).
    pub seeds: SeedArgs<30, { tune::TRAIN_SEED_BASE }>,
    /// Folder the tuned constants are written to (high.ron and/or
    /// medium.ron; existing ones are replaced); default: where `--policy
    /// high` on that layout looks first, `policies/<layout name>/` beside
    /// the layout file, or in the folder above it when that has a
    /// `policies/` folder (`layouts/ring4.ron` -> `policies/ring4/`).
    /// Needed without --layout (unless --dry-run).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: RunnerArgs,
    /// Print the grid's best without writing files.
    #[arg(long)]
    pub dry_run: bool,
    #[command(flatten)]
    /// Progress log (default: OUT_DIR/tune.progress.jsonl) and resuming.
    pub resume: resume::ResumeArgs,
}

/// The clap command with every subcommand allowing negative numbers as
/// values, so that `--seed -1` reaches the value parser and is answered with
/// the range instead of "unexpected argument '-1'".
pub fn command() -> clap::Command {
    fn allow(c: clap::Command) -> clap::Command {
        c.allow_negative_numbers(true).mut_subcommands(allow)
    }
    allow(<Cli as clap::CommandFactory>::command())
}

/// Parses the process's arguments with [`command`] (exits on `--help` or an
/// error, as clap does).
pub fn parse() -> Cli {
    let matches = command().get_matches();
    <Cli as clap::FromArgMatches>::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

/// Runs the parsed command line.
pub fn main_with(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run(a),
        Command::Eval(a) => eval(a),
        Command::Tune(a) => tune_cmd(a),
        #[cfg(feature = "marl")]
        Command::Train(a) => {
            // The checkpoint and the learning curve beside it (x.csv, x.svg).
            if let Some(out) = &a.out {
                prepare_outputs([
                    out.as_path(),
                    out.with_extension("csv").as_path(),
                    out.with_extension("svg").as_path(),
                ])?;
            }
            train::train_main(&a).map(|_| ())
        }
        #[cfg(feature = "marl")]
        Command::Checkpoint(c) => checkpoint::checkpoint_cmd(&c),
        Command::Calibrate(a) => calibrate::calibrate_cmd(a),
        Command::Layout(LayoutCommand::Check { file }) => layout_check(&file),
        Command::Layout(LayoutCommand::Draw(a)) => whatif::draw_cmd(a),
        Command::Sweep(a) => whatif::sweep_cmd(a),
        Command::Analyze(a) => whatif::analyze_cmd(a),
        Command::Timeline(a) => whatif::timeline_cmd(a),
        Command::Headroom(a) => headroom::headroom_cmd(a),
    }
}

fn run(a: RunArgs) -> Result<()> {
    prepare_outputs(
        [&a.events_out, &a.trace, &a.trace_svg, &a.replay]
            .into_iter()
            .flatten()
            .map(PathBuf::as_path),
    )?;
    let plant = a.plant.plant()?;
    let pair = a.marl.pair(&a.policy, &a.junction, &plant)?;
    let mut inc = pair.incoming.build(&plant, AgentClass::Incoming)?;
    let mut jun = pair.junction.build(&plant, AgentClass::Junction)?;
    let mut sim = Sim::new(plant.clone(), a.seed);
    let tracing = a.trace.is_some() || a.trace_svg.is_some();
    if a.events_out.is_some() || tracing {
        sim.enable_log();
    }
    let initial = a.replay.as_ref().map(|_| Recording::start(&mut sim));
    let mut rng = Streams::new(a.seed).policy();
    let tracer = crate::study::trace::Tracer::default();
    // Long horizons show how far the simulation has got (in simulated
    // seconds); short ones finish before a bar would be seen.
    let show = plant.horizon >= RUN_PROGRESS_FROM && std::io::stderr().is_terminal();
    let pb = progress_bar(
        (plant.horizon as f64 / TICKS_PER_SECOND) as u64,
        show,
        "simulated s",
    );
    let mut progress =
        |now: crate::model::plant::Tick| pb.set_position((now as f64 / TICKS_PER_SECOND) as u64);
    let t0 = std::time::Instant::now();
    if tracing {
        let (mut ti, mut tj) = (tracer.wrap(inc.as_mut()), tracer.wrap(jun.as_mut()));
        run_with_progress(&mut sim, &mut ti, &mut tj, &mut rng, 4096, &mut progress);
    } else {
        run_with_progress(
            &mut sim,
            inc.as_mut(),
            jun.as_mut(),
            &mut rng,
            4096,
            &mut progress,
        );
    }
    let dt = t0.elapsed();
    pb.finish_and_clear();
    let k = sim.kpis();
    let log = sim.take_log();
    if let Some(p) = &a.events_out {
        report::write_log_csv(&log, p).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {} events to {}", log.len(), p.display());
    }
    if tracing {
        let rows = tracer.finish(&plant, &log);
        whatif::write_trace_outputs(
            &rows,
            a.trace.as_deref(),
            a.trace_svg.as_deref(),
            &format!("{} seed {}", a.policy, a.seed),
        )?;
    }
    if let (Some(path), Some(initial)) = (&a.replay, initial) {
        let rec = Recording {
            kpis: k.clone(),
            log,
            initial,
            segments: sim.segment_samples().cloned().unwrap_or_default(),
        };
        let title = replay_title(&plant, &*inc, &*jun, a.seed);
        write_replay_file(&plant, &rec, &title, path)?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&k)?);
    } else {
        println!(
            "policy {} / junctions {}, simulated in {:.1} ms",
            inc.name(),
            jun.name(),
            dt.as_secs_f64() * 1e3
        );
        print!("{}", k.summary());
    }
    Ok(())
}

/// The name a replay page gives its run.
fn replay_title(
    plant: &Plant,
    inc: &dyn crate::decision::DispatchPolicy,
    jun: &dyn crate::decision::DispatchPolicy,
    seed: u64,
) -> String {
    format!(
        "{}, seed {}: {} / junctions {}",
        plant.name,
        seed,
        inc.name(),
        jun.name()
    )
}

fn write_replay_file(plant: &Plant, rec: &Recording, title: &str, path: &Path) -> Result<()> {
    replay::write_replay(plant, rec, title, path)
        .with_context(|| format!("writing {}", path.display()))?;
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "wrote {} ({:.1} MB, {} log records)",
        path.display(),
        size as f64 / 1e6,
        rec.log.len()
    );
    Ok(())
}

/// `eval --replay-seed N --replay F`: the first policy's episode on seed N
/// again, recorded (the same episode `eval` ran: same seed, same streams).
fn eval_replay(a: &EvalArgs, plant: &std::sync::Arc<Plant>) -> Result<()> {
    let (Some(seed), Some(path)) = (a.replay_seed, &a.replay) else {
        return Ok(());
    };
    let contenders = a.marl.contenders(&a.policies[..1], &a.junction, plant)?;
    let c = &contenders[0];
    let mut inc = c.incoming.build(plant, AgentClass::Incoming)?;
    let mut jun = c.junction.build(plant, AgentClass::Junction)?;
    let mut sim = Sim::new(plant.clone(), seed);
    let initial = Recording::start(&mut sim);
    let mut rng = Streams::new(seed).policy();
    sim.run(inc.as_mut(), jun.as_mut(), &mut rng);
    let rec = Recording::finish(&mut sim, initial);
    write_replay_file(plant, &rec, &replay_title(plant, &*inc, &*jun, seed), path)
}

fn eval(a: EvalArgs) -> Result<()> {
    let seeds = a.seeds.range()?;
    prepare_outputs(
        [&a.csv, &a.json, &a.svg, &a.replay]
            .into_iter()
            .flatten()
            .map(PathBuf::as_path),
    )?;
    let plant = a.plant.plant()?;
    let mut contenders = a.marl.contenders(&a.policies, &a.junction, &plant)?;
    // Say how a checkpoint acted; heuristics keep their word (--baseline).
    for c in &mut contenders {
        if c.incoming.is_checkpoint() {
            let how = match (a.marl.assist, a.marl.sample) {
                (true, true) => "assisted, sampled",
                (true, false) => "assisted",
                (false, true) => "NA, sampled",
                (false, false) => "NA",
            };
            c.label = format!("{} ({how})", c.label);
        }
    }
    let baseline = match &a.baseline {
        Some(b) => a
            .policies
            .iter()
            .position(|w| w == b)
            .with_context(|| format!("--baseline {b} is not one of --policies"))?,
        None => 0,
    };
    let settings = resume::study_settings(
        &plant,
        &contenders,
        (a.seeds.seed_base, seeds.len()),
        &a.marl,
        json!({}),
    );
    let outputs = [a.csv.as_deref(), a.json.as_deref(), a.svg.as_deref()];
    let cells = a.resume.cells("eval", settings, &outputs)?;
    let show = a.run.progress();
    let pb = progress_bar((contenders.len() * seeds.len()) as u64, show, "episodes");
    let t0 = std::time::Instant::now();
    let eps = with_threads(a.run.threads, || {
        run_matrix(&plant, &contenders, &seeds, &pb, (&cells, ""))
    })??;
    pb.finish_and_clear();
    cells.finish()?;
    let ev = summarize(&plant.name, &contenders, &seeds, eps, baseline);
    print!("{}", report::eval_table(&ev));
    eprintln!(
        "{} episodes in {:.2} s",
        contenders.len() * seeds.len(),
        t0.elapsed().as_secs_f64()
    );
    if let Some(p) = &a.csv {
        report::write_episodes_csv(&ev, p).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    if let Some(p) = &a.json {
        report::write_json(&ev, p).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    if let Some(p) = &a.svg {
        whatif::write_eval_svg(&ev, p)?;
    }
    eval_replay(&a, &plant)
}

fn tune_cmd(a: TuneArgs) -> Result<()> {
    let plant = a.plant.plant()?;
    let which: Vec<&str> = match a.heuristic.as_str() {
        "all" => vec!["medium", "high"],
        "high" => vec!["high"],
        "medium" => vec!["medium"],
        other => bail!("--heuristic must be high, medium or all (got {other})"),
    };
    let seeds = a.seeds.range()?;
    // Built once here (which also checks a checkpoint against the plant)
    // so that a wrong word fails before any output is prepared.
    let junction = PolicySpec::parse(&a.junction, &plant)?;
    junction
        .build(&plant, AgentClass::Junction)
        .with_context(|| format!("--junction {}", a.junction))?;
    let home = crate::policy::tuned::Search::from(&*plant).home();
    let out_dir = match a.out_dir.clone().or(home) {
        Some(d) => d,
        None if a.dry_run => PathBuf::new(),
        None => bail!("the embedded plant has no layout file for its constants to lie beside (it always takes the built-in ones): give --layout FILE or --out-dir DIR"),
    };
    if !a.dry_run {
        prepare_output_dir(&out_dir)?;
    }
    let settings = json!({
        "heuristics": which,
        "junction": junction.identity(),
        "seeds": [a.seeds.seed_base, seeds.len()],
    });
    // tune writes one file per heuristic; the log is named as if for one
    // `tune.ron` beside them (OUT_DIR/tune.progress.jsonl, as --help says).
    let log_at = (!a.dry_run).then(|| out_dir.join("tune.ron"));
    let cells = a.resume.cells(
        "tune",
        resume::merged(resume::plant_settings(&plant), settings),
        &[log_at.as_deref()],
    )?;
    for h in which {
        let grid = if h == "high" {
            tune::high_grid()
        } else {
            tune::medium_grid()
        };
        let show = a.run.progress();
        let pb = progress_bar((grid.len() * seeds.len()) as u64, show, h);
        let scored = with_threads(a.run.threads, || {
            tune::grid_search(
                &plant,
                &grid,
                &junction,
                &seeds,
                &pb,
                (&cells, &format!("{h}/")),
            )
        })??;
        pb.finish_and_clear();
        cells.finish()?;
        println!(
            "{h}: {} grid points x {} training seeds ({}..); best by median:",
            grid.len(),
            seeds.len(),
            a.seeds.seed_base
        );
        for s in scored.iter().take(5) {
            println!(
                "  {:?}: median {:.1}, mean {:.1}",
                s.heuristic, s.median, s.mean
            );
        }
        let best = &scored[0];
        if !a.dry_run {
            let path = out_dir.join(format!("{h}.ron"));
            let comment = format!(
                "{h} constants for {}, written by `mhs-des tune` ({} grid points, {} training seeds from {}, junctions: {}: median {:.1})",
                plant.name,
                grid.len(),
                seeds.len(),
                a.seeds.seed_base,
                junction.name(),
                best.median
            );
            write_file(&path, &to_ron(&best.heuristic, &comment))?;
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}

fn layout_check(file: &Path) -> Result<()> {
    let plant = Plant::load(file)?;
    print!("{}", plant.summary());
    println!("ok");
    Ok(())
}
