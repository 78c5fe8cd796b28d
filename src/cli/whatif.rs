//! Command-line glue for the what-if tools: `sweep`, `analyze`, `timeline`
//! and `layout draw`, plus the helper `run --trace` calls.
//! The clap structs live here so that `cli.rs` only names them.

use super::common::progress_bar;
use super::common::{
    outputs, policy_words, prepare_outputs, with_threads, write_file, MarlArgs, Output, OutputArgs,
    PlantArgs, PoliciesArgs, PolicyArgs, RunnerArgs, SeedArgs,
};
use super::resume;
use crate::model::params::paths_help;
use crate::model::plant::Plant;
use crate::render::analysis::{analysis_json, analysis_svg, analysis_text, write_analysis_csv};
use crate::render::draw::{layout_svg, RunUse};
use crate::render::plots::sweep_svg;
use crate::render::report::write_json;
use crate::render::sweep::{sweep_table, write_sweep_csv};
use crate::render::timeline::{read_trace_csv, timeline_svg, trace_summary, write_trace_csv};
use crate::study::analyze::analyze;
use crate::study::sweep::{compile_grid, run_compiled, Grid, Plan};
use crate::study::trace::TraceRow;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `sweep` arguments.
#[derive(Args, Debug)]
#[command(mut_arg("policies", |a| a.default_value("medium,high").help(concat!(
    "Comma-separated incoming policies, each ",
    policy_words!(),
    " (a checkpoint must fit every grid point)"
))))]
#[command(mut_arg("baseline", |a| a.help(
    "Policy the others are compared to at each point (default: the first)"
)))]
pub struct SweepArgs {
    #[command(flatten)]
    /// Base plant.
    pub plant: PlantArgs,
    /// A swept parameter, `PATH=VALUES`: values are a comma list of numbers
    /// and inclusive ranges `a..b` (step 1) or `a..b:step`, e.g.
    /// `pallets=300..700:50`, `demand_scale=0.8,1.0,1.2`. Repeat for a grid.
    /// `--list` shows every path.
    #[arg(long = "set", value_name = "PATH=VALUES")]
    pub set: Vec<String>,
    #[command(flatten)]
    /// Incoming policies and their junction policy.
    pub pairs: PoliciesArgs,
    #[command(flatten)]
    /// Seeds per grid point (the same at every point).
    pub seeds: SeedArgs<30, 0>,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: RunnerArgs,
    /// Swept parameter on the plot's x axis (default: the first --set).
    #[arg(long)]
    pub x: Option<String>,
    /// Grid point the others are compared with, seed by seed:
    /// `path=value,...` for every swept path, or `first`. Default: the base
    /// layout's own values if they are in the grid, else the first point.
    #[arg(long)]
    pub reference: Option<String>,
    #[command(flatten)]
    /// Output files.
    pub out: OutputArgs<SweepFiles>,
    /// List the parameter paths and exit.
    #[arg(long)]
    pub list: bool,
    #[command(flatten)]
    /// How MARL checkpoints act.
    pub marl: MarlArgs,
    #[command(flatten)]
    /// Progress log and resuming.
    pub resume: resume::ResumeArgs,
}

/// `analyze` arguments.
#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    #[command(flatten)]
    /// Plant.
    pub plant: PlantArgs,
    /// Change the plant first, `PATH=VALUE` (one value; see `sweep --list`).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
    #[command(flatten)]
    /// Incoming and junction policy.
    pub pair: PolicyArgs,
    #[command(flatten)]
    /// Seeds to average over.
    pub seeds: SeedArgs<30, 0>,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: RunnerArgs,
    #[command(flatten)]
    /// Output files.
    pub out: OutputArgs<AnalyzeFiles>,
    #[command(flatten)]
    /// How MARL checkpoints act.
    pub marl: MarlArgs,
    #[command(flatten)]
    /// Progress log and resuming.
    pub resume: resume::ResumeArgs,
}

outputs! {
    /// `sweep`'s output files.
    SweepFiles {
        Csv: "Write one row per grid point and policy as CSV",
        Json: "Write everything (including per-seed throughput) as JSON",
        Svg: "Draw throughput against the swept parameter as SVG",
    }
}

outputs! {
    /// `analyze`'s output files (JSON first: it names the progress log).
    AnalyzeFiles {
        Json: "Write the whole analysis as JSON",
        Csv: "Write one row per resource as CSV",
        Svg: "Draw utilisation bars and the segment-fill heat map as SVG",
    }
}

/// `layout draw` arguments.
#[derive(Args, Debug)]
pub struct DrawArgs {
    /// The layout RON file.
    pub file: PathBuf,
    /// Where to write the drawing.
    #[arg(long)]
    pub svg: PathBuf,
    /// Colour points by busy share from `mhs-des run --json` output.
    #[arg(long)]
    pub from_run: Option<PathBuf>,
}

/// `timeline` arguments.
#[derive(Args, Debug)]
pub struct TimelineArgs {
    /// Trace CSV files written by `mhs-des run --trace` (one column each).
    #[arg(required = true)]
    pub traces: Vec<PathBuf>,
    /// Column titles, comma-separated (default: the file names).
    #[arg(long, value_delimiter = ',')]
    pub labels: Vec<String>,
    /// Where to write the plot.
    #[arg(long)]
    pub svg: PathBuf,
    /// Start of the time window, seconds.
    #[arg(long, value_parser = super::common::seconds_arg)]
    pub from_s: Option<f64>,
    /// End of the time window, seconds.
    #[arg(long, value_parser = super::common::seconds_arg)]
    pub to_s: Option<f64>,
}

fn layout_file(p: &PlantArgs) -> String {
    p.layout
        .as_ref()
        .map(|f| f.display().to_string())
        .unwrap_or_else(|| "three_loop".into())
}

/// `mhs-des sweep`.
pub fn sweep_cmd(a: SweepArgs) -> Result<()> {
    if a.list {
        print!("parameter paths for --set PATH=VALUES:\n{}", paths_help());
        return Ok(());
    }
    let seeds = a.seeds.range()?;
    a.out.prepare(None)?;
    let base_plant = a.plant.plant()?;
    let base = base_plant.layout.clone();
    let file = layout_file(&a.plant);
    let grid = Grid::parse(&a.set, &base)?;
    let x = match &a.x {
        Some(p) => grid.axis_index(p)?,
        None => 0,
    };
    let contenders = a.pairs.contenders(&a.marl, &base_plant)?;
    let baseline = a.pairs.baseline()?;
    let reference = match a.reference.as_deref() {
        None | Some("first") => None,
        Some(t) => Some(grid.parse_point(t)?),
    };
    let (ok, skipped) = compile_grid(&base, &file, &grid);
    // `first` means the first point that runs.
    let reference = match (a.reference.as_deref(), ok.first()) {
        (Some("first"), Some(p)) => Some(p.index),
        _ => reference,
    };
    for sk in &skipped {
        eprintln!(
            "skipping grid point {} ({}): {}",
            sk.index,
            grid.label(&sk.values),
            sk.reason
        );
    }
    let settings = resume::study_settings(
        &base_plant,
        &contenders,
        (a.seeds.seed_base, seeds.len()),
        &a.marl,
        serde_json::json!({ "set": a.set }),
    );
    let log = a.resume.cells("sweep", settings, &a.out.listed())?;
    let total = ok.len() * contenders.len() * seeds.len();
    let show = a.run.progress();
    let pb = progress_bar(total as u64, show, "episodes");
    let t0 = std::time::Instant::now();
    let sw = with_threads(a.run.threads, || {
        let plan = Plan {
            contenders: &contenders,
            seeds: &seeds,
            baseline,
            reference,
            log: &log,
        };
        run_compiled(&base, &grid, ok, skipped, plan, &pb)
    })??;
    pb.finish_and_clear();
    log.finish()?;
    let dt = t0.elapsed().as_secs_f64();
    print!("{}", sweep_table(&sw));
    eprintln!(
        "{} grid points x {} policies x {} seeds = {total} episodes in {dt:.1} s on {} threads",
        sw.points.len(),
        contenders.len(),
        seeds.len(),
        a.run.threads.unwrap_or_else(rayon::current_num_threads)
    );
    a.out.save(Output::Csv, |p| write_sweep_csv(&sw, p))?;
    a.out.save(Output::Json, |p| write_json(&sw, p))?;
    a.out.save_text(Output::Svg, || sweep_svg(&sw, &grid, x))
}

/// `mhs-des analyze`.
pub fn analyze_cmd(a: AnalyzeArgs) -> Result<()> {
    let seeds = a.seeds.range()?;
    a.out.prepare(None)?;
    let mut plant = a.plant.plant()?;
    if !a.set.is_empty() {
        let grid = Grid::parse(&a.set, &plant.layout)?;
        if let Some(ax) = grid.axes.iter().find(|ax| ax.values.len() != 1) {
            bail!(
                "--set {}: analyze takes one value per parameter (got {}); use `mhs-des sweep` for several",
                ax.path,
                ax.values.len()
            );
        }
        let values: Vec<f64> = grid.axes.iter().map(|ax| ax.values[0]).collect();
        let layout = grid.layout_at(&plant.layout, &values);
        plant = Arc::new(
            Plant::compile(layout, &layout_file(&a.plant))
                .with_context(|| format!("the layout with {}", grid.label(&values)))?
                .with_layout_file(a.plant.layout.as_deref()),
        );
    }
    let c = a.pair.contenders(&a.marl, &plant)?;
    let settings = resume::study_settings(
        &plant,
        &c,
        (a.seeds.seed_base, seeds.len()),
        &a.marl,
        serde_json::json!({ "set": a.set }),
    );
    let cells = a.resume.cells("analyze", settings, &a.out.listed())?;
    let show = a.run.progress();
    let pb = progress_bar(seeds.len() as u64, show, "episodes");
    let an = with_threads(a.run.threads, || {
        analyze(&plant, &c[0], &seeds, &pb, &cells)
    })??;
    pb.finish_and_clear();
    cells.finish()?;
    print!("{}", analysis_text(&an));
    a.out
        .save(Output::Json, |p| write_json(&analysis_json(&an), p))?;
    a.out.save(Output::Csv, |p| write_analysis_csv(&an, p))?;
    a.out.save_text(Output::Svg, || analysis_svg(&an))
}

/// `mhs-des layout draw`.
pub fn draw_cmd(a: DrawArgs) -> Result<()> {
    prepare_outputs([a.svg.as_path()])?;
    let plant = Plant::load(&a.file)?;
    let run = match &a.from_run {
        Some(p) => Some(RunUse::load(p, &plant)?),
        None => None,
    };
    write_file(&a.svg, &layout_svg(&plant, run.as_ref()))?;
    eprintln!("wrote {}", a.svg.display());
    Ok(())
}

/// `mhs-des timeline`.
pub fn timeline_cmd(a: TimelineArgs) -> Result<()> {
    if !a.labels.is_empty() && a.labels.len() != a.traces.len() {
        bail!(
            "--labels has {} names for {} trace files",
            a.labels.len(),
            a.traces.len()
        );
    }
    prepare_outputs([a.svg.as_path()])?;
    let mut traces = Vec::new();
    for (i, p) in a.traces.iter().enumerate() {
        let rows = read_trace_csv(p).with_context(|| format!("reading trace {}", p.display()))?;
        let label = a.labels.get(i).cloned().unwrap_or_else(|| {
            p.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| p.display().to_string())
        });
        eprintln!("{label}: {}", trace_summary(&rows));
        traces.push((label, rows));
    }
    let window = window(a.from_s, a.to_s, &traces)?;
    write_file(&a.svg, &timeline_svg(&traces, window))?;
    eprintln!("wrote {}", a.svg.display());
    Ok(())
}

fn window(
    from: Option<f64>,
    to: Option<f64>,
    traces: &[(String, Vec<TraceRow>)],
) -> Result<Option<(f64, f64)>> {
    if from.is_none() && to.is_none() {
        return Ok(None);
    }
    let end = traces
        .iter()
        .flat_map(|(_, r)| r.iter().map(|x| x.time_s))
        .fold(0.0, f64::max);
    let (a, b) = (from.unwrap_or(0.0), to.unwrap_or(end));
    if !(a.is_finite() && b.is_finite() && a < b) {
        bail!("the time window must have --from-s < --to-s (got {a} .. {b})");
    }
    Ok(Some((a, b)))
}

/// After `run --trace`: writes the trace CSV and, if asked, its timeline.
pub fn write_trace_outputs(
    rows: &[TraceRow],
    csv: Option<&Path>,
    svg: Option<&Path>,
    label: &str,
) -> Result<()> {
    if let Some(p) = csv {
        write_trace_csv(rows, p).with_context(|| format!("writing {}", p.display()))?;
        // The summary starts with the count of decisions.
        eprintln!("wrote {} ({})", p.display(), trace_summary(rows));
    }
    if let Some(p) = svg {
        write_file(
            p,
            &timeline_svg(&[(label.to_string(), rows.to_vec())], None),
        )?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}
