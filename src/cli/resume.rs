//! `--resume` and `--log` for the long commands, and Ctrl-C.
//!
//! The commands that run many episodes (`eval`, `sweep`, `tune`,
//! `headroom`, `analyze`) keep a progress log beside their first output
//! file (see [`crate::resume`]); rerun with `--resume`, they run only what
//! the log lacks and write the same bytes an uninterrupted run would.

use crate::model::plant::Plant;
use crate::resume::{header, Cells};
use crate::study::eval::Contender;
use anyhow::{bail, Result};
use clap::Args;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The resume flags every long command shares.
#[derive(Args, Debug, Clone, Default)]
pub struct ResumeArgs {
    /// Continue a killed or interrupted run of this same command from its
    /// progress log: logged episodes are not run again and the outputs come
    /// out byte for byte as an uninterrupted run's. A log written with other
    /// settings is refused, naming the setting.
    #[arg(long)]
    pub resume: bool,
    /// The progress log (JSON lines; default: beside the first output file,
    /// as NAME.progress.jsonl; without an output file and --log, nothing is
    /// logged).
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
}

impl ResumeArgs {
    /// The progress log of `command` run with `settings`, writing `outputs`
    /// (the first output file, when there is one, names the log), and the
    /// Ctrl-C handler that stops it cleanly.
    pub fn cells(
        &self,
        command: &str,
        settings: Value,
        outputs: &[Option<&Path>],
    ) -> Result<Cells> {
        stop_on_ctrl_c();
        // Not beside a device (`--csv /dev/stdout`): that folder is not the user's.
        let regular = |p: &&&Path| std::fs::metadata(p).map_or(true, |m| m.is_file());
        let path = self.log.clone().or_else(|| {
            outputs
                .iter()
                .flatten()
                .find(regular)
                .map(|p| p.with_extension("progress.jsonl"))
        });
        let Some(path) = path else {
            if self.resume {
                bail!("--resume needs the progress log: name it with --log FILE, or give the output file the first run wrote");
            }
            return Ok(Cells::none());
        };
        if self.resume && !path.exists() {
            eprintln!(
                "no progress log {} yet: starting from the beginning",
                path.display()
            );
        }
        let cells = Cells::open(&path, &header(command, settings), self.resume)?;
        if cells.resumed() > 0 {
            eprintln!(
                "resuming: {} episodes already done in {}",
                cells.resumed(),
                path.display()
            );
        }
        Ok(cells)
    }
}

/// The settings that decide a plant's episodes.
pub fn plant_settings(plant: &Plant) -> Value {
    json!({
        "layout": plant.name,
        "layout_hash": format!("{:016x}", plant.layout_hash),
        "horizon_ticks": plant.horizon,
    })
}

/// The settings that decide the contenders' episodes: label, incoming and
/// junction policy of each, in order.
pub fn contender_settings(contenders: &[Contender]) -> Value {
    contenders
        .iter()
        .map(|c| json!([c.label, c.incoming.identity(), c.junction.identity()]))
        .collect()
}

/// The settings of a study that runs `contenders` on `plant` on the seeds
/// `seed_base..` (`count` of them), with `marl`'s options and `extra`
/// (e.g. the grid of `--set`).
pub fn study_settings(
    plant: &Plant,
    contenders: &[Contender],
    (seed_base, count): (u64, usize),
    marl: &super::common::MarlArgs,
    extra: Value,
) -> Value {
    let study = json!({
        "contenders": contender_settings(contenders),
        "seeds": [seed_base, count],
        "marl": [marl.assist, marl.sample, marl.other_layout],
    });
    merged(merged(plant_settings(plant), study), extra)
}

/// `a` with the fields of `b` added (both JSON objects).
pub fn merged(mut a: Value, b: Value) -> Value {
    if let (Some(ao), Value::Object(bo)) = (a.as_object_mut(), b) {
        ao.extend(bo);
    }
    a
}

/// Installs (once) the Ctrl-C handler of the long commands: the first
/// Ctrl-C asks the study to stop after the episodes that are running, so
/// that it says how to resume; a second one ends the process at once.
pub fn stop_on_ctrl_c() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let handler = || {
            if crate::resume::stop_requested() {
                std::process::exit(130);
            }
            crate::resume::request_stop();
            eprintln!("\nstopping after the running episodes (Ctrl-C again to quit at once)");
        };
        // Without a handler Ctrl-C still ends the run, only less politely.
        let _ = ctrlc::set_handler(handler);
    });
}
