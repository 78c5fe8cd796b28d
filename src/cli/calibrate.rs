//! `mhs-des calibrate`: fit a layout's free parameters to observed
//! statistics, then write the fitted layout, its tuned constants and a
//! report.

use super::common::progress_bar;
use super::common::{prepare_outputs, with_threads, write_file, RunnerArgs};
use crate::learn::cem::CemConfig;
use crate::model::layout::Layout;
use crate::model::plant::Plant;
use crate::policy::{to_ron, tuned};
use crate::render::calibration::{
    compare_box_svg, fitted_layout_ron, observed_boxes, report_markdown, report_rows, search_svg,
    tuned_comment, write_search_csv, FitSource,
};
use crate::sim::episode::seeds;
use crate::study::calibrate::{
    calibrate, holdout_throughputs, layout_at, tune_final, FinalTuned, Fit, Free, SearchConfig,
    Target,
};
use crate::study::tune::TRAIN_SEED_BASE;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `calibrate` arguments.
#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The base layout (RON); its other numbers stay as they are.
    #[arg(long)]
    pub layout: PathBuf,
    /// A free parameter and its range, `PATH=lo..hi` (paths as for
    /// `sweep --set`, see `mhs-des sweep --list`); repeat for each.
    #[arg(long = "free", required = true)]
    pub free: Vec<String>,
    /// The observed statistics and how to compare (RON; see
    /// docs/calibration.md).
    #[arg(long)]
    pub target: PathBuf,
    /// Where the fitted layout is written. Also written: its tuned
    /// constants in `policies/<name>/{high,medium}.ron` where `--policy
    /// high` on the fitted layout finds them (beside it, or in the folder
    /// above when that has a `policies/` folder), the search log
    /// (--log), and the report folder (--report-dir: report.md, search.csv,
    /// search.svg, boxes.svg).
    #[arg(long)]
    pub out: PathBuf,
    /// The fitted layout's name (default: the file stem of --out).
    #[arg(long)]
    pub name: Option<String>,
    /// CEM iterations.
    #[arg(long, default_value_t = 20)]
    pub iters: usize,
    /// Candidates per iteration.
    #[arg(long, default_value_t = 16)]
    pub population: usize,
    /// Best candidates each iteration refits to.
    #[arg(long, default_value_t = 4)]
    pub elite: usize,
    /// Seed of the search.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Held-out seeds (0..N) the final fit is evaluated on, with constants
    /// tuned on training seeds (0: skip).
    #[arg(long, default_value_t = 150)]
    pub holdout: usize,
    /// Training seeds of the final tuning on `mhs-des tune`'s full grids.
    #[arg(long, default_value_t = 30)]
    pub final_tune_seeds: usize,
    /// The search log (JSON lines; resumable). Default `<out>.log.jsonl`.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// The report folder. Default `<out stem>_fit/`.
    #[arg(long)]
    pub report_dir: Option<PathBuf>,
    /// Start afresh even if the log holds iterations of this search.
    #[arg(long)]
    pub restart: bool,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: RunnerArgs,
}

/// Runs `mhs-des calibrate`: check everything, search, tune the fitted
/// plant's constants, evaluate on held-out seeds, write the results.
pub fn calibrate_cmd(a: CalibrateArgs) -> Result<()> {
    // The one loader: a problem in the base names its line.
    let base = Plant::load(&a.layout)?.layout;
    let target = Target::load(&a.target)?;
    let free: Vec<Free> = a
        .free
        .iter()
        .map(|s| Free::parse(s, &base))
        .collect::<std::result::Result<_, _>>()?;
    if a.iters == 0 {
        bail!("--iters must be at least 1");
    }
    if a.population < 2 || a.elite == 0 || a.elite >= a.population {
        bail!("need --population >= 2 and 1 <= --elite < --population");
    }
    let name = match &a.name {
        Some(n) => n.clone(),
        None => a
            .out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .context("--out needs a file name")?,
    };
    // The base runs (it loaded), and every output place must be writable,
    // before any time is spent.
    let (log, report_dir) = prepare_places(&a)?;
    let show = a.run.progress();
    let fit = search(&a, (&base, &free, &target), &log, show)?;

    let mut fitted = layout_at(&base, &free, &fit.best.x);
    fitted.name = name.clone();
    let plant = Arc::new(Plant::compile(fitted.clone(), &name)?.with_layout_file(Some(&a.out)));
    let finals = final_constants(&a, &plant, &target, show)?;
    let held = held_out(&a, &plant, &target, &finals, show)?;

    let src = FitSource {
        layout: &a.layout,
        target: &a.target,
        population: a.population,
        seed: a.seed,
        holdout: a.holdout,
    };
    let ron = fitted_layout_ron(&fitted, &src, (&free, &fit), &target, &held);
    write_file(&a.out, &ron)?;
    println!("wrote {}", a.out.display());
    let title = format!("Calibration of {name} to {}", a.target.display());
    write_report(
        &report_dir,
        (&title, &name),
        (&free, &fit, a.elite),
        &target,
        &held,
    )
}

/// The log and report folder (defaults beside --out), their folders made and
/// every output checked writable; --restart removes the old log. Returns
/// (log, report folder).
fn prepare_places(a: &CalibrateArgs) -> Result<(PathBuf, PathBuf)> {
    let stem = a.out.with_extension("");
    let report_dir = a
        .report_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}_fit", stem.display())));
    let log = a
        .log
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}.log.jsonl", stem.display())));
    for dir in [a.out.parent(), log.parent(), Some(report_dir.as_path())]
        .into_iter()
        .flatten()
    {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
    }
    let mut outputs = vec![a.out.clone(), log.clone()];
    outputs
        .extend(["report.md", "search.csv", "search.svg", "boxes.svg"].map(|f| report_dir.join(f)));
    prepare_outputs(outputs.iter().map(|p| p.as_path()))?;
    if a.restart && log.exists() {
        std::fs::remove_file(&log).with_context(|| format!("removing {}", log.display()))?;
    }
    Ok((log, report_dir))
}

/// The CEM search, logged to `log`.
fn search(
    a: &CalibrateArgs,
    (base, free, target): (&Layout, &[Free], &Target),
    log: &Path,
    show: bool,
) -> Result<Fit> {
    let cfg = SearchConfig {
        iterations: a.iters,
        cem: CemConfig {
            population: a.population,
            elite: a.elite,
            seed: a.seed,
            ..CemConfig::default()
        },
    };
    let pb = progress_bar(0, show, "calibrate");
    let fit = with_threads(a.run.threads, || {
        calibrate(base, free, target, cfg, Some(log), &pb)
    })??;
    pb.finish_and_clear();
    eprintln!(
        "best loss {:.3} after {} iterations (log: {})",
        fit.best.loss,
        fit.iterations.len(),
        log.display()
    );
    Ok(fit)
}

/// The fitted plant's constants on the full grids, written where `--policy
/// high` on it finds them.
fn final_constants(
    a: &CalibrateArgs,
    plant: &Arc<Plant>,
    target: &Target,
    show: bool,
) -> Result<Vec<FinalTuned>> {
    let train = seeds(TRAIN_SEED_BASE, a.final_tune_seeds.max(1));
    let bar = |len: u64, label: &str| -> Box<dyn crate::progress::Meter> {
        Box::new(progress_bar(len, show, label))
    };
    let finals = with_threads(a.run.threads, || tune_final(plant, target, &train, &bar))??;
    let home = tuned::Search::from(&**plant).home().with_context(|| {
        format!(
            "\"{}\" cannot name a folder of tuned constants (--name)",
            plant.name
        )
    })?;
    for f in &finals {
        let path = home.join(format!("{}.ron", f.which.word()));
        let comment = tuned_comment(&plant.name, f, train.len());
        write_file(&path, &to_ron(&f.heuristic, &comment))?;
        println!("wrote {}", path.display());
    }
    Ok(finals)
}

/// Held-out throughputs of every target policy (none with --holdout 0).
fn held_out(
    a: &CalibrateArgs,
    plant: &Arc<Plant>,
    target: &Target,
    finals: &[FinalTuned],
    show: bool,
) -> Result<Vec<Vec<f64>>> {
    if a.holdout == 0 {
        return Ok(Vec::new());
    }
    let hs = seeds(0, a.holdout);
    let pb = progress_bar((target.policies.len() * hs.len()) as u64, show, "held out");
    let held = with_threads(a.run.threads, || {
        holdout_throughputs(plant, target, finals, &hs, &pb)
    })??;
    pb.finish_and_clear();
    Ok(held)
}

/// The report folder: report.md (also printed), search.csv, search.svg and
/// boxes.svg.
fn write_report(
    dir: &Path,
    (title, name): (&str, &str),
    (free, fit, elite): (&[Free], &Fit, usize),
    target: &Target,
    held: &[Vec<f64>],
) -> Result<()> {
    let rows = report_rows(fit, target, held);
    write_file(
        &dir.join("report.md"),
        &report_markdown(title, free, fit, &rows),
    )?;
    write_search_csv(free, fit, &dir.join("search.csv"))
        .with_context(|| format!("writing {}", dir.join("search.csv").display()))?;
    write_file(&dir.join("search.svg"), &search_svg(title, fit, elite))?;
    let boxes = observed_boxes(target, held);
    write_file(
        &dir.join("boxes.svg"),
        &compare_box_svg(
            &format!("{name}: observed against simulated (held out)"),
            ("observed", "simulated"),
            &boxes,
        ),
    )?;
    print!("{}", report_markdown(title, free, fit, &rows));
    println!(
        "wrote {}/{{report.md,search.csv,search.svg,boxes.svg}}",
        dir.display()
    );
    Ok(())
}
