//! `mhs-des calibrate`: fit a layout's free parameters to observed
//! statistics, then write the fitted layout, its tuned constants and a
//! report.

use super::common::{prepare_outputs, with_threads, write_file};
use crate::model::layout::Layout;
use crate::model::plant::Plant;
use crate::policy::{to_ron, tuned, Tunable};
use crate::registry::PolicySpec;
use crate::render::calibration::{
    compare_box_svg, five_of, report_markdown, search_svg, write_search_csv, Row,
};
use crate::resume::Cells;
use crate::study::calibrate::{calibrate, layout_at, Free, Kpi, SearchConfig, Stat, Target};
use crate::study::cem::CemConfig;
use crate::study::eval::{progress_bar, run_matrix, seeds, Contender};
use crate::study::stats::five_number;
use crate::study::tune::{self, TRAIN_SEED_BASE};
use anyhow::{bail, Context, Result};
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;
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
    /// constants in `policies/<name>/{high,medium}.ron`, the search log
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
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Runs `mhs-des calibrate`.
pub fn calibrate_cmd(a: CalibrateArgs) -> Result<()> {
    let base = Layout::load(&a.layout)?;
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
    // The base must run, and every output place must be writable, before
    // any time is spent.
    Plant::compile(base.clone(), &a.layout.display().to_string())?;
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
    let cfg = SearchConfig {
        iterations: a.iters,
        cem: CemConfig {
            population: a.population,
            elite: a.elite,
            seed: a.seed,
            ..CemConfig::default()
        },
    };
    let show = std::io::stderr().is_terminal();
    let pb = progress_bar(0, show, "calibrate");
    let fit = with_threads(a.threads, || {
        calibrate(&base, &free, &target, cfg, Some(&log), &pb)
    })??;
    pb.finish_and_clear();
    eprintln!(
        "best loss {:.3} after {} iterations (log: {})",
        fit.best.loss,
        fit.iterations.len(),
        log.display()
    );

    let mut fitted = layout_at(&base, &free, &fit.best.x);
    fitted.name = name.clone();
    let plant = Arc::new(Plant::compile(fitted.clone(), &name)?);

    // Final constants: the full grids on training seeds, as `tune` does.
    let mut finals = Vec::new();
    if let Some(t) = &target.tune {
        let train = seeds(TRAIN_SEED_BASE, a.final_tune_seeds.max(1));
        for w in &t.heuristics {
            let Some(which) = Tunable::from_word(w) else {
                continue;
            };
            let grid = match which {
                Tunable::High => tune::high_grid(),
                Tunable::Medium => tune::medium_grid(),
            };
            let pb = progress_bar((grid.len() * train.len()) as u64, show, which.word());
            let scored = with_threads(a.threads, || {
                tune::grid_search(
                    &plant,
                    &grid,
                    &crate::registry::PolicySpec::junction_rule(),
                    &train,
                    &pb,
                    (&Cells::none(), ""),
                )
            })??;
            pb.finish_and_clear();
            let best = scored.first().context("empty tuning grid")?;
            let path = tuned::file(&name, which);
            let comment = format!(
                "{} constants for {name}, tuned by `mhs-des calibrate` ({} grid points, {} training seeds from {}: median {:.1})",
                which.word(),
                grid.len(),
                train.len(),
                TRAIN_SEED_BASE,
                best.median
            );
            write_file(&path, &to_ron(&best.heuristic, &comment))?;
            println!("wrote {}", path.display());
            finals.push((which, best.heuristic));
        }
    }

    // Held-out evaluation of every target policy with the final constants.
    let mut held: Vec<Vec<f64>> = Vec::new();
    if a.holdout > 0 {
        let junction = PolicySpec::parse(&target.junction, &plant)?;
        let contenders: Vec<Contender> = target
            .policies
            .iter()
            .map(|p| {
                let incoming = match finals
                    .iter()
                    .find(|(w, _)| Some(*w) == Tunable::from_word(&p.policy))
                {
                    Some((_, h)) => PolicySpec::Heuristic(*h),
                    None => PolicySpec::parse(&p.policy, &plant)?,
                };
                Ok(Contender {
                    label: p.policy.clone(),
                    incoming,
                    junction: junction.clone(),
                })
            })
            .collect::<Result<_>>()?;
        let hs = seeds(0, a.holdout);
        let pb = progress_bar((contenders.len() * hs.len()) as u64, show, "held out");
        let eps = with_threads(a.threads, || {
            run_matrix(&plant, &contenders, &hs, &pb, (&Cells::none(), ""))
        })??;
        pb.finish_and_clear();
        held = eps
            .iter()
            .map(|ks| ks.iter().map(|k| k.throughput as f64).collect())
            .collect();
    }

    // The fitted layout, commented with the fit.
    let mut head = format!(
        "// {name}: fitted by `mhs-des calibrate` from {} to {}\n// (CEM, {} iterations x {} candidates, seed {}; loss {:.3}, weighted squared % residuals).\n// Fitted parameters:\n",
        a.layout.display(),
        a.target.display(),
        fit.iterations.len(),
        a.population,
        a.seed,
        fit.best.loss
    );
    for (f, x) in free.iter().zip(&fit.best.x) {
        head.push_str(&format!(
            "//   {} = {}  (range {} .. {})\n",
            f.path, x, f.lo, f.hi
        ));
    }
    if !held.is_empty() {
        head.push_str(&format!("// Held-out medians ({} seeds):", a.holdout));
        for (p, xs) in target.policies.iter().zip(&held) {
            head.push_str(&format!(" {} {:.1};", p.policy, five_number(xs).median));
        }
        head.push('\n');
    }
    write_file(&a.out, &(head + &fitted.to_ron() + "\n"))?;
    println!("wrote {}", a.out.display());

    // The report.
    let mut rows = Vec::new();
    for f in &fit.best.stats {
        let pi = target.policies.iter().position(|p| p.policy == f.policy);
        let held_out = pi.and_then(|i| held.get(i)).and_then(|xs| {
            (f.kpi == Kpi::Throughput).then(|| crate::study::calibrate::stat_of(xs, f.stat))
        });
        rows.push(Row { fit: f, held_out });
    }
    let title = format!("Calibration of {name} to {}", a.target.display());
    write_file(
        &report_dir.join("report.md"),
        &report_markdown(&title, &free, &fit, &rows),
    )?;
    write_search_csv(&free, &fit, &report_dir.join("search.csv"))
        .with_context(|| format!("writing {}", report_dir.join("search.csv").display()))?;
    write_file(
        &report_dir.join("search.svg"),
        &search_svg(&title, &fit, a.elite),
    )?;
    let boxes: Vec<_> = target
        .policies
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let obs: Vec<(Stat, f64)> = p
                .stats
                .iter()
                .filter(|o| o.kpi == Kpi::Throughput)
                .map(|o| (o.stat, o.value))
                .collect();
            (
                p.policy.clone(),
                five_of(&obs),
                held.get(i).map(|xs| five_number(xs)),
            )
        })
        .collect();
    write_file(
        &report_dir.join("boxes.svg"),
        &compare_box_svg(
            &format!("{name}: observed against simulated (held out)"),
            ("observed", "simulated"),
            &boxes,
        ),
    )?;
    print!("{}", report_markdown(&title, &free, &fit, &rows));
    println!(
        "wrote {}/{{report.md,search.csv,search.svg,boxes.svg}}",
        report_dir.display()
    );
    Ok(())
}
