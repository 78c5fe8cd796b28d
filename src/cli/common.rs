//! Arguments and helpers every command shares: where the plant comes from,
//! how checkpoints act, the thread pool, and writing output files.

use crate::model::layout::Layout;
use crate::model::plant::Plant;
use crate::policy::{tuned, Tunable, Tuning};
use crate::registry::PolicySpec;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where the plant comes from.
#[derive(Args, Debug, Clone)]
pub struct PlantArgs {
    /// Layout RON file (default: the embedded three_loop plant).
    #[arg(long)]
    pub layout: Option<PathBuf>,
    /// Episode length in hours (default: the layout's horizon).
    #[arg(long)]
    pub hours: Option<f64>,
}

impl PlantArgs {
    /// Loads, checks and compiles the plant.
    pub fn plant(&self) -> Result<Arc<Plant>> {
        let (mut layout, file) = match &self.layout {
            Some(p) => (Layout::load(p)?, p.display().to_string()),
            None => (Layout::three_loop(), "three_loop".to_string()),
        };
        if let Some(h) = self.hours {
            if !(h.is_finite() && h > 0.0) {
                bail!("--hours must be > 0 (got {h})");
            }
            layout.horizon_s = h * 3600.0;
        }
        Ok(Arc::new(Plant::compile(layout, &file)?))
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
}

impl MarlArgs {
    /// Parses a policy word with these options; a hybrid checkpoint also
    /// takes the junctions when `junction` is the default rule.
    pub fn specs(
        &self,
        word: &str,
        junction: &str,
        plant: &Plant,
    ) -> Result<(PolicySpec, PolicySpec)> {
        untuned_note(word, plant);
        let inc = PolicySpec::parse(word, plant)?.with_options(self.sample, self.assist);
        inc.check_plant(plant)?;
        let jun = if inc.has_junction_actors() && junction.eq_ignore_ascii_case("rule") {
            inc.clone()
        } else {
            let j = PolicySpec::parse(junction, plant)?.with_options(self.sample, self.assist);
            j.check_plant(plant)?;
            j
        };
        Ok((inc, jun))
    }
}

/// Says on stderr when `word` is a tunable heuristic that `plant` has no
/// constants of its own for (three_loop's then stand in).
pub fn untuned_note(word: &str, plant: &Plant) {
    if let Some(which) = Tunable::from_word(word) {
        if let Ok((_, Tuning::Untuned)) = tuned::constants(&plant.name, which) {
            eprintln!("{}", tuned::untuned_note(&plant.name, which));
        }
    }
}

/// Runs `f` on a pool of `threads` threads (default: rayon's global pool).
pub fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match threads {
        Some(n) => {
            if n == 0 {
                bail!("--threads must be at least 1");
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
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}
