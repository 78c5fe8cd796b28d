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
#[cfg(feature = "marl")]
pub mod mappo;
pub mod resume;
#[cfg(feature = "marl")]
pub mod train;
pub mod whatif;

use common::{
    outputs, prepare_output_dir, prepare_outputs, with_threads, write_file, MarlArgs, Output,
    OutputArgs, PlantArgs, PoliciesArgs, PolicyArgs, RunnerArgs, SeedArgs,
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
    /// `policies/<name>/` beside the layout file, or, for a layout in a
    /// `layouts/` folder, in the folder above it when that has a `policies/` folder (`layouts/ring4.ron` ->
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
    Train(train::flags::TrainArgs),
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
#[command(mut_arg("junction", |a| a.help(
    "Junction policy: rule, random (junction-random), or a policy file; a hybrid checkpoint given as --policy also takes the junctions"
)))]
pub struct RunArgs {
    #[command(flatten)]
    /// Plant.
    pub plant: PlantArgs,
    #[command(flatten)]
    /// Incoming and junction policy.
    pub pair: PolicyArgs,
    /// Seed (0..=18446744073709551615).
    #[arg(long, default_value_t = 0, value_parser = common::seed_arg)]
    pub seed: u64,
    /// Print the KPIs as JSON instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Write the event log as CSV (`--help` for its columns).
    #[arg(long, long_help = format!("Write the event log as CSV. {}", report::LOG_CSV_HELP))]
    pub events_out: Option<PathBuf>,
    #[command(flatten)]
    /// Trace and replay files.
    pub out: OutputArgs<RunFiles>,
    #[command(flatten)]
    /// How MARL checkpoints act.
    pub marl: MarlArgs,
}

outputs! {
    /// `run`'s output files besides `--events-out`.
    RunFiles {
        Trace: "Write one row per decision as CSV (tick, agent, observation summary, action, override)",
        TraceSvg: "Draw the incoming agents' decisions over time as SVG",
        Replay: "Write a replay of the episode: one self-contained HTML page that plays it back on the layout drawing from the engine's event log (docs/replay.md)",
    }
}

/// `eval` arguments.
#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    /// Plant.
    pub plant: PlantArgs,
    #[command(flatten)]
    /// Incoming policies and their junction policy.
    pub pairs: PoliciesArgs,
    #[command(flatten)]
    /// Seeds.
    pub seeds: SeedArgs<150, 0>,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: RunnerArgs,
    #[command(flatten)]
    /// Output files.
    pub out: OutputArgs<EvalFiles>,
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

outputs! {
    /// `eval`'s output files.
    EvalFiles {
        Csv: "Write one row per episode as CSV",
        Json: "Write the summaries as JSON",
        Svg: "Draw box plots of throughput per policy as SVG",
    }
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
    /// the layout file, or, for a layout in a `layouts/` folder, in the
    /// folder above it when that has a `policies/` folder (`layouts/ring4.ron` -> `policies/ring4/`).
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

/// Parses `args` (the program's name first) as [`parse`] would, with the
/// error (or the `--help` text) returned instead of printed: for callers
/// that build a command line, such as Python's `mhs_des.train`.
pub fn try_parse_from<I, T>(args: I) -> std::result::Result<Cli, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let matches = command().try_get_matches_from(args)?;
    <Cli as clap::FromArgMatches>::from_arg_matches(&matches)
}

/// Runs the parsed command line.
pub fn main_with(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run_cmd(a),
        Command::Eval(a) => eval_cmd(a),
        Command::Tune(a) => tune_cmd(a),
        #[cfg(feature = "marl")]
        Command::Train(a) => train::train_cmd(&a).map(|_| ()),
        #[cfg(feature = "marl")]
        Command::Checkpoint(c) => checkpoint::checkpoint_cmd(&c),
        Command::Calibrate(a) => calibrate::calibrate_cmd(a),
        Command::Layout(LayoutCommand::Check { file }) => layout_check_cmd(&file),
        Command::Layout(LayoutCommand::Draw(a)) => whatif::draw_cmd(a),
        Command::Sweep(a) => whatif::sweep_cmd(a),
        Command::Analyze(a) => whatif::analyze_cmd(a),
        Command::Timeline(a) => whatif::timeline_cmd(a),
        Command::Headroom(a) => headroom::headroom_cmd(a),
    }
}

fn run_cmd(a: RunArgs) -> Result<()> {
    let (trace, trace_svg) = (a.out.get(Output::Trace), a.out.get(Output::TraceSvg));
    let replay = a.out.get(Output::Replay);
    prepare_outputs(
        a.events_out
            .as_deref()
            .into_iter()
            .chain(a.out.listed().into_iter().flatten()),
    )?;
    let plant = a.plant.plant()?;
    let pair = a.pair.pair(&a.marl, &plant)?;
    let mut inc = pair.incoming.build(&plant, AgentClass::Incoming)?;
    let mut jun = pair.junction.build(&plant, AgentClass::Junction)?;
    let mut sim = Sim::new(plant.clone(), a.seed);
    let tracing = trace.is_some() || trace_svg.is_some();
    if a.events_out.is_some() || tracing {
        sim.enable_log();
    }
    let initial = replay.map(|_| Recording::start(&mut sim));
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
            trace,
            trace_svg,
            &format!("{} seed {}", a.pair.policy, a.seed),
        )?;
    }
    if let (Some(path), Some(initial)) = (replay, initial) {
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
        print!("{}", report::kpi_summary(&k));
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
    let first = &a.pairs.policies[..1];
    let contenders = a.marl.contenders(first, &a.pairs.junction, plant)?;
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

fn eval_cmd(a: EvalArgs) -> Result<()> {
    let seeds = a.seeds.range()?;
    a.out.prepare(a.replay.as_deref())?;
    let plant = a.plant.plant()?;
    let mut contenders = a.pairs.contenders(&a.marl, &plant)?;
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
    let baseline = a.pairs.baseline()?;
    let settings = resume::study_settings(
        &plant,
        &contenders,
        (a.seeds.seed_base, seeds.len()),
        &a.marl,
        json!({}),
    );
    let cells = a.resume.cells("eval", settings, &a.out.listed())?;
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
    a.out
        .save(Output::Csv, |p| report::write_episodes_csv(&ev, p))?;
    a.out.save(Output::Json, |p| report::write_json(&ev, p))?;
    a.out
        .save_text(Output::Svg, || crate::render::plots::eval_box_svg(&ev))?;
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

fn layout_check_cmd(file: &Path) -> Result<()> {
    let plant = Plant::load(file)?;
    print!("{}", plant.summary());
    println!("ok");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Command {
        let m = command().try_get_matches_from(args).unwrap();
        <Cli as clap::FromArgMatches>::from_arg_matches(&m)
            .unwrap()
            .command
    }

    /// Every command keeps its own defaults in the shared groups: with
    /// clap's `default_value_t` on the generic `SeedArgs`, the first
    /// command's (`eval`: 150 from 0) served them all, and `tune` trained
    /// on evaluation seeds.
    #[test]
    fn each_command_keeps_its_own_defaults() {
        let seeds = |args: &[&str]| match parse(args) {
            Command::Eval(a) => (a.seeds.seeds, a.seeds.seed_base),
            Command::Sweep(a) => (a.seeds.seeds, a.seeds.seed_base),
            Command::Analyze(a) => (a.seeds.seeds, a.seeds.seed_base),
            Command::Tune(a) => (a.seeds.seeds, a.seeds.seed_base),
            Command::Headroom(a) => (a.seeds.seeds, a.seeds.seed_base),
            other => panic!("{other:?}"),
        };
        assert_eq!(seeds(&["mhs-des", "eval"]), (150, 0));
        assert_eq!(seeds(&["mhs-des", "sweep"]), (30, 0));
        assert_eq!(seeds(&["mhs-des", "analyze"]), (30, 0));
        assert_eq!(seeds(&["mhs-des", "tune"]), (30, tune::TRAIN_SEED_BASE));
        assert_eq!(seeds(&["mhs-des", "headroom"]), (20, 0));
        let Command::Sweep(a) = parse(&["mhs-des", "sweep"]) else {
            unreachable!()
        };
        assert_eq!(a.pairs.policies, ["medium", "high"]);
        let Command::Eval(a) = parse(&["mhs-des", "eval", "--csv", "e.csv"]) else {
            unreachable!()
        };
        assert_eq!(a.pairs.policies, ["random", "low", "medium", "high"]);
        assert_eq!(a.out.listed(), [Some(Path::new("e.csv")), None, None]);
        let Command::Analyze(a) = parse(&["mhs-des", "analyze", "--csv", "a.csv"]) else {
            unreachable!()
        };
        // analyze lists --json first: its progress log goes beside that one.
        assert_eq!(a.out.listed(), [None, Some(Path::new("a.csv")), None]);
    }
}
