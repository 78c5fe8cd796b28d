//! `mhs-des headroom`: the clap struct and glue; the study is
//! [`crate::study::headroom`], the table [`crate::render::headroom`].

use super::common::progress_bar;
use super::common::{
    self, outputs, seed_range, untuned_note, with_threads, Output, OutputArgs, PlantArgs,
    RunnerArgs, SeedArgs,
};
use super::resume;
use crate::render::headroom::{headroom_table, write_teacher_csv};
use crate::render::report::write_json;
use crate::study::headroom::{
    headroom, Base, BoundConfig, HeadroomConfig, SearchConfig, TRAIN_SEED_BASE,
};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Which half of the study to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Only {
    /// Only the clairvoyant rollout bound.
    Bound,
    /// Only the linear-rule search.
    Linear,
}

/// `headroom` arguments.
#[derive(Args, Debug)]
pub struct HeadroomArgs {
    #[command(flatten)]
    /// Plant.
    pub plant: PlantArgs,
    /// Base incoming heuristic (random, low, medium, high or a policy file;
    /// medium and high with this layout's tuned constants).
    #[arg(long, default_value = "high")]
    pub base: String,
    /// Base junction heuristic (rule, junction-random or a policy file).
    #[arg(long, default_value = "rule")]
    pub junction: String,
    /// Bound: seconds each fork is played ahead under the base.
    #[arg(long, default_value_t = 600.0, value_parser = common::positive_seconds_arg)]
    pub look: f64,
    /// Bound: storages tried besides the base's choice, those of lowest
    /// In(s); `all` (or the storage count less one) tries every one.
    #[arg(long, default_value = "5", value_parser = parse_k)]
    pub k: usize,
    /// Bound: also try the other direction at every junction decision
    /// (about 10 000 more forks per hour on three_loop).
    #[arg(long)]
    pub junctions: bool,
    /// Bound: play each candidate on this many fresh random futures and
    /// keep the best mean (0, the default: on the episode's own future,
    /// clairvoyant); 0..=1000, each costs as much again.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u16).range(0..=1000))]
    pub futures: u16,
    #[command(flatten)]
    /// Held-out seeds the bound, the best linear rule and the base run on.
    pub seeds: SeedArgs<20, 0>,
    /// Linear search: training seeds each candidate is scored on.
    #[arg(long, default_value_t = 20, value_parser = common::seeds_arg)]
    pub train_seeds: usize,
    /// Linear search: first training seed (keep it away from the held-out seeds).
    #[arg(long, default_value_t = TRAIN_SEED_BASE, value_parser = common::seed_arg)]
    pub train_seed_base: u64,
    /// Linear search: CEM iterations.
    #[arg(long, default_value_t = 20, value_parser = common::positive_count_arg)]
    pub iters: usize,
    /// Linear search: candidates per iteration.
    #[arg(long, default_value_t = 32)]
    pub population: usize,
    /// Linear search: best candidates each refit keeps.
    #[arg(long, default_value_t = 8)]
    pub elite: usize,
    /// Linear search: seed of the candidate draws.
    #[arg(long, default_value_t = 1)]
    pub cem_seed: u64,
    /// Linear search: search only the incoming weights; the junctions
    /// follow `--junction` (without it the rule decides there too, starting
    /// from the junction rule).
    #[arg(long)]
    pub linear_incoming_only: bool,
    /// Run only the bound or only the linear search (default: both).
    #[arg(long, value_enum)]
    pub only: Option<Only>,
    /// Bound: write one CSV row per decision it judged (seed, tick, class,
    /// agent, the base's and the rule's actions and rollout values, the best
    /// other candidate's value, then the agent's observation obs_0..):
    /// imitation data for a student of the rollout policy.
    #[arg(long)]
    pub teacher_out: Option<PathBuf>,
    #[command(flatten)]
    /// Output file (`--json`).
    pub out: OutputArgs<HeadroomFiles>,
    #[command(flatten)]
    /// Threads and progress bar.
    pub run: RunnerArgs,
    #[command(flatten)]
    /// Progress log and resuming.
    pub resume: super::resume::ResumeArgs,
}

outputs! {
    /// `headroom`'s output file besides `--teacher-out`.
    HeadroomFiles {
        Json: "Write everything (per-seed throughput, the rule's weights, the search's path) as JSON",
    }
}

/// `--k`: a count or `all`.
fn parse_k(s: &str) -> Result<usize, String> {
    if s.eq_ignore_ascii_case("all") {
        return Ok(usize::MAX);
    }
    s.parse()
        .map_err(|_| format!("expected a number of storages or `all`, got {s:?}"))
}

/// Runs `headroom`.
pub fn headroom_cmd(a: HeadroomArgs) -> Result<()> {
    let plant = a.plant.plant()?;
    untuned_note(&a.base, &plant);
    let base = Base::parse(&a.base, &a.junction, &plant)?;
    if a.teacher_out.is_some() && a.only == Some(Only::Linear) {
        anyhow::bail!(
            "--teacher-out records the bound's decisions: it needs the bound (drop --only linear)"
        );
    }
    a.out.prepare(a.teacher_out.as_deref())?;
    seed_range(a.train_seed_base, a.train_seeds)?;
    let cfg = HeadroomConfig {
        seeds: a.seeds.range()?,
        bound: (a.only != Some(Only::Linear)).then_some(BoundConfig {
            look_s: a.look,
            k: a.k,
            junctions: a.junctions,
            futures: a.futures as usize,
        }),
        search: (a.only != Some(Only::Bound)).then_some(SearchConfig {
            iters: a.iters,
            population: a.population,
            elite: a.elite,
            cem_seed: a.cem_seed,
            train_seeds: a.train_seeds,
            train_seed_base: a.train_seed_base,
            incoming_only: a.linear_incoming_only,
        }),
        teacher: a.teacher_out.is_some(),
    };
    let settings = serde_json::json!({ "base": format!("{base:?}"), "config": cfg });
    let cells = a.resume.cells(
        "headroom",
        resume::merged(resume::plant_settings(&plant), settings),
        &[a.out.get(Output::Json), a.teacher_out.as_deref()],
    )?;
    let show = a.run.progress();
    let t0 = std::time::Instant::now();
    let h = with_threads(a.run.threads, || {
        let mut bar =
            |phase: crate::study::headroom::Phase, len| -> Box<dyn crate::progress::Meter> {
                Box::new(progress_bar(len, show, phase.label()))
            };
        headroom(&plant, &base, &cfg, &mut bar, &cells)
    })??;
    cells.finish()?;
    print!("{}", headroom_table(&h));
    eprintln!("headroom in {:.1} s", t0.elapsed().as_secs_f64());
    if let Some(p) = a.out.get(Output::Json) {
        write_json(&h, p).with_context(|| format!("writing {}", p.display()))?;
    }
    if let (Some(p), Some(b)) = (&a.teacher_out, &h.bound) {
        write_teacher_csv(&b.teacher, plant.obs_len(), p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
