//! `mhs-des train`: the glue around the recipes of [`crate::learn`] (the
//! learners know nothing of the command line); the flags are in [`flags`].

pub mod flags;

use super::common::{self, with_threads, write_file};
use crate::learn::checkpoint::Checkpoint;
use crate::learn::episodes::{Episodes, Local, Runner};
use crate::learn::paper::{train, TrainReport};
use crate::learn::search::config::SearchRecipe;
use crate::learn::search::family::{self, Member};
use crate::learn::search::{
    learn_with, total_episodes, Baselines, IterRecord, Journal, Learned, ProgressLog, SearchError,
    Step,
};
use crate::learn::MarlError;
use crate::model::plant::Plant;
use crate::render::curve::{curve_svg, write_curve_csv};
use crate::render::search::{search_csv, search_svg};
use anyhow::Context;
use flags::{PaperArgs, RecipeArgs, SearchArgs, TrainArgs};
use std::sync::Arc;

/// What `train` made: a MAPPO run's report or the search's result.
pub enum Trained {
    /// `--recipe paper`.
    Paper(Box<TrainReport>),
    /// `--recipe search`.
    Search(Box<Learned>),
    /// `--recipe mappo`.
    Mappo(Box<crate::learn::mappo::checkpoint::MappoModel>),
}

/// `mhs-des train`: runs the chosen recipe (clap has refused the other
/// recipes' flags), writes the checkpoint and curve, prints a summary.
pub fn train_cmd(a: &TrainArgs) -> anyhow::Result<Trained> {
    train_on(a, Where::Here)
}

/// Where `train`'s episodes run.
#[derive(Clone, Copy)]
pub enum Where<'a> {
    /// On this machine's threads; Ctrl-C stops the run so that it resumes.
    Here,
    /// On `runner` (a [`crate::learn::episodes::Remote`] whose driver is
    /// elsewhere: Python's `mhs_des.train` on Ray). Only the search recipe
    /// runs so; Ctrl-C is the caller's.
    On(&'a dyn Runner),
}

/// [`train_cmd`] with its episodes on `at`: the checkpoint is the same
/// bytes wherever they ran.
pub fn train_on(a: &TrainArgs, at: Where<'_>) -> anyhow::Result<Trained> {
    // The checkpoint and the learning curve beside it (x.csv, x.svg).
    if let Some(out) = &a.out {
        common::prepare_outputs([
            out.as_path(),
            out.with_extension("csv").as_path(),
            out.with_extension("svg").as_path(),
        ])?;
    }
    match &a.recipe {
        RecipeArgs::Paper(_) if a.resume => anyhow::bail!(
            "--resume: --recipe paper does not resume (the search and mappo recipes do); run it again"
        ),
        RecipeArgs::Mappo(_) if a.init.is_some() => anyhow::bail!(
            "--init: --recipe mappo starts from --warm (best, high, medium or a search checkpoint)"
        ),
        RecipeArgs::Paper(_) | RecipeArgs::Mappo(_) if matches!(at, Where::On(_)) => anyhow::bail!(
            "only --recipe search (the default) runs its episodes on other machines; the MAPPO recipes update between episodes on this one (run them with mhs-des train)"
        ),
        _ => {}
    }
    candle_threads(a);
    // The plants, loaded once: the room check reads them, then the recipe.
    let family = match &a.recipe {
        RecipeArgs::Search(SearchArgs { family, .. }) => family.as_deref(),
        _ => None,
    };
    let mut plants = match family {
        Some(spec) => family_plants(spec)?,
        None => vec![load_plant(a)?],
    };
    if !a.run.quiet {
        for note in plants.iter().filter_map(room_note) {
            eprintln!("{note}");
        }
    }
    match &a.recipe {
        RecipeArgs::Search(s) => {
            let target = Target::of(plants, family.is_some())?;
            search_cmd(a, s, target, at).map(|l| Trained::Search(Box::new(l)))
        }
        RecipeArgs::Paper(p) => {
            paper_cmd(a, p, plants.remove(0)).map(|r| Trained::Paper(Box::new(r)))
        }
        RecipeArgs::Mappo(m) => {
            let plant = plants.remove(0);
            let out = a.out_path(&plant);
            super::mappo::mappo_cmd(&plant, &m.config(a), &out, a.resume, &a.run)
                .map(|m| Trained::Mappo(Box::new(m)))
        }
    }
}

/// Candle reads its thread count once, at its first op, and setting an
/// environment variable is sound only while the process has one thread:
/// so before anything else starts threads (the room check's episodes
/// included). An explicit CANDLE_NUM_THREADS wins; results are the same
/// bits either way.
fn candle_threads(a: &TrainArgs) {
    if std::env::var_os("CANDLE_NUM_THREADS").is_some() {
        return;
    }
    match (&a.recipe, a.run.threads) {
        // Candle's CPU backend spreads even tiny element-wise ops over a
        // spinning barrier pool; on a small machine shared with other work
        // that costs 4x (measured: 1.1 s against 4.3 s per hybrid update).
        // The paper's networks are small, so one thread is faster.
        (RecipeArgs::Paper(_), _) => std::env::set_var("CANDLE_NUM_THREADS", "1"),
        // MAPPO's update is most of a run's time: it gets the episodes'
        // threads (its bits do not depend on them, tests/mappo.rs), shared
        // among the arms, which update side by side: two arms' pools
        // spinning on two cores spent half the machine in the kernel
        // (measured on paper.ron: 50 % system time, over 19 min against
        // a run's 13).
        (RecipeArgs::Mappo(m), n) => {
            let n = n.unwrap_or_else(|| {
                std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
            });
            let arms = 1 + m.ppo_entropy_arms.0.len();
            std::env::set_var("CANDLE_NUM_THREADS", (n / arms).max(1).to_string());
        }
        _ => {}
    }
}

/// Seeds of the room check: enough for the median, a blink on any plant.
const ROOM_SEEDS: u64 = 8;

/// How much room the plant leaves, said before any training: tuned High's
/// throughput against the plant's capacity bound (`mhs-des analyze`), so a
/// plant at 96 % of its bound is no surprise when training gains 0.1 %.
/// `None` where the bound says nothing (no bound, or High untunable).
fn room_note(plant: &Arc<Plant>) -> Option<String> {
    let (c, _) =
        crate::study::eval::contenders(&["high".to_string()], "rule", plant, Default::default())
            .ok()?;
    let seeds: Vec<u64> = (0..ROOM_SEEDS).collect();
    let a = crate::study::analyze::analyze(
        plant,
        &c[0],
        &seeds,
        &crate::progress::Silent,
        &crate::resume::Cells::none(),
    )
    .ok()?;
    let m = &a.measures;
    if !(m.fraction_of_bound.is_finite() && m.bound.per_hour > 0.0) {
        return None;
    }
    // The station bound holds for any dispatcher; the traffic terms are
    // for High's traffic mix, so they are quoted, not promised.
    let b = &m.bound;
    let over = ((b.stations_per_hour / m.throughput_per_hour - 1.0) * 100.0).max(0.0);
    let cap = if (b.stations_per_hour - b.per_hour).abs() < 0.5 {
        format!("a station bound no dispatcher exceeds: at most {over:+.1} % over High")
    } else {
        format!(
            "at High's traffic mix; the stations alone cap any dispatcher at {:.0}/h, {over:+.1} % over High",
            b.stations_per_hour
        )
    };
    Some(format!(
        "room: tuned High moves {:.0}/h on {} ({ROOM_SEEDS} seeds), {:.1} % of its capacity bound {:.0}/h (set by {}; {cap}; mhs-des analyze, and mhs-des headroom for what dispatching reaches)",
        m.throughput_per_hour,
        plant.name,
        m.fraction_of_bound * 100.0,
        b.per_hour,
        b.limiting,
    ))
}

fn load_plant(a: &TrainArgs) -> anyhow::Result<Arc<Plant>> {
    Ok(Arc::new(match &a.layout {
        Some(p) => Plant::load(p)?,
        None => Plant::three_loop(),
    }))
}

/// What a search runs on: one plant, or a family (`--family`).
enum Target {
    /// One plant and its tuned heuristics: per-plant actors.
    Plant(Arc<Plant>, Baselines),
    /// A family: one generalist for all.
    Family(Vec<Member>),
}

impl Target {
    /// `plants` as one plant's search, or a family's (`--family`).
    fn of(plants: Vec<Arc<Plant>>, family: bool) -> anyhow::Result<Target> {
        for p in &plants {
            for word in ["high", "medium"] {
                super::common::untuned_note(word, p);
            }
        }
        if family {
            let members = plants.into_iter().map(Member::new);
            return Ok(Target::Family(members.collect::<Result<_, _>>()?));
        }
        let plant = plants.into_iter().next().context("a plant to train on")?;
        let base = Baselines::for_plant(&plant)?;
        Ok(Target::Plant(plant, base))
    }

    /// The progress log's subject, which is also the curve's title.
    fn subject(&self) -> (String, u64) {
        match self {
            Target::Plant(p, _) => (p.name.clone(), p.layout_hash),
            Target::Family(m) => family::subject(m),
        }
    }

    fn plants(&self) -> usize {
        match self {
            Target::Plant(..) => 1,
            Target::Family(m) => m.len(),
        }
    }

    fn total_episodes(&self, cfg: &SearchRecipe) -> u64 {
        match self {
            Target::Plant(..) => total_episodes(cfg),
            Target::Family(m) => family::family_episodes(cfg, m.len()),
        }
    }

    /// `--out`, or the default: `out/<layout>_marl.safetensors`, a
    /// family's `out/general.safetensors`.
    fn out(&self, a: &TrainArgs) -> std::path::PathBuf {
        match self {
            Target::Plant(p, _) => a.out_path(p),
            Target::Family(_) => a
                .out
                .clone()
                .unwrap_or_else(|| std::path::PathBuf::from("out/general.safetensors")),
        }
    }

    fn learn(
        &self,
        cfg: &SearchRecipe,
        ep: Episodes<'_>,
        on_step: &mut dyn FnMut(&Step),
        journal: Journal<'_>,
    ) -> Result<Learned, SearchError> {
        match self {
            Target::Plant(p, base) => learn_with(p, cfg, *base, ep, on_step, journal),
            Target::Family(m) => family::learn_family(m, cfg, ep, on_step, journal),
        }
    }
}

/// The plants of `--family SPEC`: comma-separated layout files and
/// folders (every `*.ron` in a folder, in name order), no name twice.
fn family_plants(spec: &str) -> anyhow::Result<Vec<Arc<Plant>>> {
    let mut files = Vec::new();
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let path = std::path::Path::new(part);
        if path.is_dir() {
            let mut here: Vec<_> = std::fs::read_dir(path)
                .with_context(|| format!("--family: reading {part}"))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "ron"))
                .collect();
            if here.is_empty() {
                anyhow::bail!("--family: {part} has no .ron layouts");
            }
            here.sort();
            files.extend(here);
        } else {
            files.push(path.to_path_buf());
        }
    }
    if files.is_empty() {
        anyhow::bail!("--family {spec:?}: name layout files or folders, comma-separated");
    }
    let mut plants: Vec<Arc<Plant>> = Vec::with_capacity(files.len());
    for f in files {
        let p = Arc::new(Plant::load(&f)?);
        if let Some(q) = plants.iter().find(|q| q.name == p.name) {
            anyhow::bail!(
                "--family: two plants named {:?} ({} and {}); a family's plants need names of their own",
                p.name,
                q.layout_file.as_deref().unwrap_or(std::path::Path::new("?")).display(),
                f.display()
            );
        }
        plants.push(p);
    }
    Ok(plants)
}

/// `train --recipe search`: the search, the checkpoint and its curve, and
/// the held-out report with a warning when the actors lose to a tuned
/// heuristic. With `--family`, one generalist over all its plants.
fn search_cmd(
    a: &TrainArgs,
    s: &SearchArgs,
    target: Target,
    at: Where<'_>,
) -> anyhow::Result<Learned> {
    let out = target.out(a);
    let cfg = s.recipe(a);
    let show = a.run.progress();
    let pb = super::common::progress_bar(target.total_episodes(&cfg), show, "episodes");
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
    let (name, hash) = target.subject();
    let (mut log, done) = if a.resume && log_path.exists() {
        ProgressLog::resume(&log_path, (&name, hash), &cfg)?
    } else {
        if a.resume {
            // Killed before its first line: nothing was done yet.
            eprintln!(
                "no progress log {} yet: starting from the beginning",
                log_path.display()
            );
        }
        (
            ProgressLog::create(&log_path, (&name, hash), &cfg)?,
            Vec::new(),
        )
    };
    // Episodes the log holds: counted in the total, not in this run's time.
    let logged = (done.len() * cfg.population * cfg.train_seeds * target.plants()) as u64;
    if !done.is_empty() {
        eprintln!(
            "resuming after {} finished iterations from {}",
            done.len(),
            log_path.display()
        );
        pb.inc(logged);
    }
    let mut record = |r: &IterRecord| log.append(r);
    let runner: &dyn Runner = match at {
        Where::Here => {
            super::resume::stop_on_ctrl_c();
            &Local
        }
        Where::On(r) => r,
    };
    let learned = with_threads(a.run.threads, || {
        let journal = Journal::new(done, &mut record);
        let ep = Episodes::new(runner, &on_episode);
        target.learn(&cfg, ep, &mut on_step, journal)
    })?;
    let mut learned = learned.map_err(|e| match e {
        SearchError::Stopped(n) => anyhow::Error::new(crate::resume::ResumeError::Interrupted {
            done: n as u64,
            log: log_path.display().to_string(),
        }),
        e => e.into(),
    })?;
    pb.finish_and_clear();
    learned.model.origin = out.display().to_string();
    learned.model.save(&out)?;
    let (csv, svg) = (out.with_extension("csv"), out.with_extension("svg"));
    write_file(&csv, &search_csv(&learned.history))?;
    write_file(&svg, &search_svg(&learned.history, &name))?;
    search_summary(&learned, &name, logged, t0.elapsed().as_secs_f64(), &out);
    Ok(learned)
}

/// The search's closing lines: what ran (apart from the `logged` episodes
/// a resumed run read from its log), what it kept, the held-out report.
fn search_summary(
    learned: &Learned,
    plant: &str,
    logged: u64,
    seconds: f64,
    out: &std::path::Path,
) {
    let r = &learned.model.meta.record;
    let from_log = if logged > 0 {
        format!(" ({logged} more read from the log, run before)")
    } else {
        String::new()
    };
    eprintln!(
        "searched {} episodes on {plant} in {seconds:.1} s{from_log}; kept the {} actors (selection means: {}) -> {}",
        learned.episodes.saturating_sub(logged),
        r.selected,
        r.selection_means
            .iter()
            .map(|(n, m)| format!("{n} {m:.1}"))
            .collect::<Vec<_>>()
            .join(", "),
        out.display()
    );
    for c in &r.held_out {
        println!("held-out {}", crate::render::report::comparison_line(c));
    }
    for c in r.held_out.iter().filter(|c| c.paired_pct < 0.0) {
        eprintln!(
            "warning: the learned actors are WORSE than tuned {} on the held-out seeds ({:+.2} %); keep using that heuristic there",
            c.against, c.paired_pct
        );
    }
}

/// `train --recipe paper`: trains, writes the checkpoint and curve, prints a summary.
fn paper_cmd(a: &TrainArgs, p: &PaperArgs, plant: Arc<Plant>) -> anyhow::Result<TrainReport> {
    let out = a.out_path(&plant);
    let cfg = p.config(a);
    if let Some(init) = a.init.as_deref().map(std::path::Path::new) {
        let c = Checkpoint::load(init)?;
        let origin = init.display().to_string();
        match c.meta.check_serves(&plant, &origin, p.other_layout) {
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
