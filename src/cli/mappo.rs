//! `mhs-des train --recipe mappo`: the glue around
//! [`crate::learn::mappo::arms::train_arms`] (its flags are
//! [`super::train::flags::MappoArgs`]): progress bar with CleanRL's
//! diagnostics, the state file for `--resume`, checkpoint, learning curve,
//! held-out report.

use super::common::{self, write_file};
use crate::learn::mappo::arms::{arm_configs, train_arms};
use crate::learn::mappo::checkpoint::MappoModel;
use crate::learn::mappo::state;
use crate::learn::mappo::train::{held_out, CurveRow, State, Timing, Watch};
use crate::learn::mappo::{MappoConfig, MappoError};
use crate::model::plant::Plant;
use std::path::Path;
use std::sync::Arc;

/// The progress bar's message (the last update's diagnostics), each
/// update's timing, and the state file rewritten after every update.
struct Bar<'a> {
    pb: &'a indicatif::ProgressBar,
    /// Which arm, where there are several (`entropy 0.01: `).
    label: String,
    timings: Vec<Option<Timing>>,
    state_file: &'a Path,
    plant: &'a Plant,
    cfg: &'a MappoConfig,
    error: Option<anyhow::Error>,
}

impl Watch for Bar<'_> {
    fn update(&mut self, r: &CurveRow, t: &Timing, st: &State) {
        let s = &r.stats;
        let junctions = r
            .eval_junctions
            .map(|m| format!(" junctions sampled {m:.1}"))
            .unwrap_or_default();
        let eval = r
            .eval
            .map(|e| format!(", eval greedy {:.1} sampled {:.1}{junctions}", e[0], e[1]))
            .unwrap_or_default();
        self.pb.set_message(format!(
            "{}update {}: train {:.1}, kl {:.4}/{:.4}, clip {:.3}/{:.3}, ev {:.2}/{:.2}, {:.0} dec/s{eval}",
            self.label,
            r.update,
            r.train_throughput,
            s.approx_kl[0],
            s.approx_kl[1],
            s.clip_frac[0],
            s.clip_frac[1],
            s.explained_variance[0],
            s.explained_variance[1],
            t.decisions_per_s
        ));
        if let (1, Some(n)) = (r.update, st.updates(self.cfg)) {
            self.pb.inc_length(extra_episodes(self.cfg, n));
        }
        self.timings.resize(r.update - 1, None);
        self.timings.push(Some(*t));
        if self.error.is_none() {
            if let Err(e) = state::save(self.state_file, st, self.plant, self.cfg) {
                self.error = Some(e.into());
            }
        }
    }

    fn stop(&self) -> bool {
        self.error.is_some() || crate::resume::stop_requested()
    }
}

/// Episodes a run of `cfg` simulates, every arm's, at `cfg.updates` (for
/// the progress bar; an arm that trains more, [`MappoConfig::updates_for`],
/// adds its own once it knows).
fn total_episodes(cfg: &MappoConfig) -> u64 {
    let arms = 1 + cfg.entropy_arms.len() as u64;
    arm_episodes(cfg, cfg.updates) * arms + 3 * cfg.test_seeds as u64
}

/// One arm's episodes, training and selection, over `updates` updates.
fn arm_episodes(cfg: &MappoConfig, updates: usize) -> u64 {
    let evals = updates.div_ceil(cfg.select_every.max(1)) + 1;
    let n = updates * cfg.episodes_per_update
        + (2 + usize::from(cfg.serve_junctions)) * cfg.select_seeds * (evals + 1);
    n as u64
}

/// The episodes an arm that trains `updates` updates adds to
/// [`total_episodes`].
fn extra_episodes(cfg: &MappoConfig, updates: usize) -> u64 {
    arm_episodes(cfg, updates) - arm_episodes(cfg, cfg.updates)
}

/// Arm `k`'s state file beside `out` (arm 0's is a single run's).
fn state_file(out: &Path, k: usize) -> std::path::PathBuf {
    match k {
        0 => out.with_extension("progress.safetensors"),
        k => out.with_extension(format!("progress.arm{k}.safetensors")),
    }
}

/// The state to continue from with `--resume` (None: start afresh, saying
/// so when a resume found no state file).
fn resume_from(
    state_file: &Path,
    resume: bool,
    plant: &Plant,
    cfg: &MappoConfig,
) -> anyhow::Result<Option<State>> {
    if !resume {
        return Ok(None);
    }
    if !state_file.exists() {
        eprintln!(
            "no state file {} yet: starting from the beginning",
            state_file.display()
        );
        return Ok(None);
    }
    let s = state::load(state_file, plant, cfg)?;
    eprintln!(
        "resuming: {} of {} updates done, from {}",
        s.update,
        s.updates(cfg).unwrap_or(cfg.updates),
        state_file.display()
    );
    Ok(Some(s))
}

/// `train --recipe mappo`: trains (continuing from the state file beside
/// `out` with `resume`), writes the checkpoint and its curve (`X.csv`,
/// `X.svg`), prints the held-out report.
pub fn mappo_cmd(
    plant: &Arc<Plant>,
    cfg: &MappoConfig,
    out: &Path,
    resume: bool,
    run: &common::RunnerArgs,
) -> anyhow::Result<MappoModel> {
    for word in ["high", "medium"] {
        common::untuned_note(word, plant);
    }
    let arms = arm_configs(cfg);
    let files: Vec<_> = (0..arms.len()).map(|k| state_file(out, k)).collect();
    let starts = arms
        .iter()
        .zip(&files)
        .map(|(c, f)| resume_from(f, resume, plant, c))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let pb = common::progress_bar(total_episodes(cfg), run.progress(), "episodes");
    for (s, c) in starts.iter().zip(&arms) {
        if let Some(s) = s {
            pb.inc_length(extra_episodes(c, s.updates(c).unwrap_or(c.updates)));
            pb.inc(s.episodes as u64);
        }
    }
    let on_episode = || pb.inc(1);
    crate::cli::resume::stop_on_ctrl_c();
    let mut bars: Vec<Bar> = arms
        .iter()
        .zip(&files)
        .map(|(c, f)| Bar {
            pb: &pb,
            label: match arms.len() {
                1 => String::new(),
                _ => format!("entropy {}: ", c.entropy),
            },
            timings: Vec::new(),
            state_file: f,
            plant,
            cfg: c,
            error: None,
        })
        .collect();
    let result = common::with_threads(run.threads, || -> Result<_, MappoError> {
        let o = train_arms(plant, cfg, starts, &on_episode, &mut bars)?;
        let report = held_out(plant, &o, cfg.test_seeds, &on_episode)?;
        Ok((o, report))
    })?;
    for b in &mut bars {
        if let Some(e) = b.error.take() {
            let file = b.state_file.display();
            return Err(e.context(format!("writing the state file {file}")));
        }
    }
    let (o, report) = result.map_err(|e| match e {
        MappoError::Stopped(n) => anyhow::Error::new(crate::resume::ResumeError::Interrupted {
            done: n as u64,
            log: files[0].display().to_string(),
        }),
        e => e.into(),
    })?;
    pb.finish_and_clear();
    let mut model = o.checkpoint(plant, cfg, report)?;
    let st = &o.state;
    model.origin = out.display().to_string();
    model.save(out)?;
    let timings = &mut bars[o.arms.as_ref().map_or(0, |a| a.kept)].timings;
    let (csv, svg) = (out.with_extension("csv"), out.with_extension("svg"));
    timings.resize(st.curve.len(), None);
    write_file(&csv, &crate::render::mappo::curve_csv(&st.curve, timings))?;
    write_file(
        &svg,
        &crate::render::mappo::curve_svg(&st.curve, timings, &plant.name),
    )?;
    summary(plant, &o, &model, out);
    Ok(model)
}

/// The closing lines: what was trained and kept, the held-out report, a
/// warning where the actors lose.
fn summary(plant: &Plant, o: &crate::learn::mappo::train::Outcome, model: &MappoModel, out: &Path) {
    let st = &o.state;
    let decisions: usize = st
        .curve
        .iter()
        .map(|r| r.stats.decisions.iter().sum::<usize>())
        .sum();
    // The episodes are every arm's, the curve the kept arm's alone.
    let whose = if o.arms.is_some() {
        " in the kept arm"
    } else {
        ""
    };
    let arms_text = o.arms.as_ref().map_or(String::new(), |a| {
        let each: Vec<String> = a
            .runs
            .iter()
            .map(|(e, c)| format!("{e}: {:.1}", c.mean))
            .collect();
        format!(
            " the arm at entropy {} (of {}),",
            a.runs[a.kept].0,
            each.join(", ")
        )
    });
    eprintln!(
        "trained {} updates ({} episodes, {} training decisions{whose}) on {} in {:.1} s; warm start tuned {}; kept{arms_text} update {} served {} (selection mean {:.1}, warm start {:.1}) -> {}",
        st.update,
        st.episodes,
        decisions,
        plant.name,
        o.seconds,
        st.warm_word,
        st.kept.update,
        st.kept.serve.word(),
        st.kept.mean,
        st.candidates[0].mean,
        out.display()
    );
    for c in &model.meta.record.held_out {
        println!("held-out {}", crate::render::report::comparison_line(c));
    }
    for c in model
        .meta
        .record
        .held_out
        .iter()
        .filter(|c| c.paired_pct < 0.0)
    {
        eprintln!(
            "warning: the learned actors are WORSE than tuned {} on the held-out seeds ({:+.2} %); keep using {} on this plant",
            c.against, c.paired_pct, c.against
        );
    }
}
