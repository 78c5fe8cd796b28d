//! Tuned heuristic constants belong to a plant: `policies/<layout>/high.ron`
//! and `medium.ron`, written by `mhs-des tune --layout F` for the layout
//! named in F and found by that name. The shipped plants' constants are also
//! compiled in, so `--policy high` works from any folder; a file on disk
//! wins over the embedded copy, so a re-tune takes effect without a rebuild.
//! A plant with neither runs on three_loop's constants, and says so.

use super::{parse_ron, Heuristic, PolicyError};
use std::path::{Path, PathBuf};

/// The two heuristics whose constants are tuned per plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tunable {
    /// Medium (c1, c_l).
    Medium,
    /// High (c1, c2, c3).
    High,
}

impl Tunable {
    /// The word and file stem: `medium`, `high`.
    pub fn word(self) -> &'static str {
        match self {
            Tunable::Medium => "medium",
            Tunable::High => "high",
        }
    }

    /// The tunable heuristic a word names, if any.
    pub fn from_word(word: &str) -> Option<Tunable> {
        match word.to_ascii_lowercase().as_str() {
            "medium" => Some(Tunable::Medium),
            "high" => Some(Tunable::High),
            _ => None,
        }
    }
}

/// Where a plant's constants came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Tuning {
    /// A file under `policies/<layout>/`.
    File(PathBuf),
    /// Compiled in for a shipped plant.
    Embedded,
    /// Nothing tuned for this plant: three_loop's constants stand in.
    Untuned,
}

/// Constants of the shipped plants: (layout name, high, medium).
const EMBEDDED: &[(&str, &str, &str)] = &[
    (
        "three_loop",
        include_str!("../../policies/three_loop/high.ron"),
        include_str!("../../policies/three_loop/medium.ron"),
    ),
    (
        "paper",
        include_str!("../../policies/paper/high.ron"),
        include_str!("../../policies/paper/medium.ron"),
    ),
    (
        "ring4",
        include_str!("../../policies/ring4/high.ron"),
        include_str!("../../policies/ring4/medium.ron"),
    ),
    (
        "family_ring3a",
        include_str!("../../policies/family_ring3a/high.ron"),
        include_str!("../../policies/family_ring3a/medium.ron"),
    ),
    (
        "family_ring5a",
        include_str!("../../policies/family_ring5a/high.ron"),
        include_str!("../../policies/family_ring5a/medium.ron"),
    ),
    (
        "family_chain5a",
        include_str!("../../policies/family_chain5a/high.ron"),
        include_str!("../../policies/family_chain5a/medium.ron"),
    ),
    (
        "holdout_chain4a",
        include_str!("../../policies/holdout_chain4a/high.ron"),
        include_str!("../../policies/holdout_chain4a/medium.ron"),
    ),
    (
        "holdout_ring4a",
        include_str!("../../policies/holdout_ring4a/high.ron"),
        include_str!("../../policies/holdout_ring4a/medium.ron"),
    ),
];

/// The folder of a layout's tuned constants, relative to the working folder.
pub fn folder(layout: &str) -> PathBuf {
    Path::new("policies").join(layout)
}

/// The file `tune` writes and `--policy high` reads for a layout.
pub fn file(layout: &str, which: Tunable) -> PathBuf {
    folder(layout).join(format!("{}.ron", which.word()))
}

fn embedded(layout: &str, which: Tunable) -> Option<&'static str> {
    EMBEDDED
        .iter()
        .find(|(name, ..)| *name == layout)
        .map(|(_, high, medium)| match which {
            Tunable::High => *high,
            Tunable::Medium => *medium,
        })
}

/// The tuned constants of `which` for the layout named `layout`, and where
/// they came from, looked up from the working folder.
pub fn constants(layout: &str, which: Tunable) -> Result<(Heuristic, Tuning), PolicyError> {
    constants_in(Path::new("."), layout, which)
}

/// [`constants`] with `policies/` looked up under `root`.
pub fn constants_in(
    root: &Path,
    layout: &str,
    which: Tunable,
) -> Result<(Heuristic, Tuning), PolicyError> {
    let path = root.join(file(layout, which));
    // A layout name that is not a plain file name cannot have a folder.
    let plain = !layout.is_empty() && Path::new(layout).file_name() == Some(layout.as_ref());
    if plain && path.is_file() {
        let text = crate::model::ronfile::read(&path)?;
        let h = parse_ron(&text, &path.display().to_string())?;
        return check(h, which, &path.display().to_string()).map(|h| (h, Tuning::File(path)));
    }
    if let Some(text) = embedded(layout, which) {
        let origin = format!("policies/{layout}/{}.ron (embedded)", which.word());
        return Ok((parse_ron(text, &origin)?, Tuning::Embedded));
    }
    let fallback = embedded("three_loop", which).unwrap_or_default();
    let h = parse_ron(fallback, "policies/three_loop (embedded)")?;
    Ok((h, Tuning::Untuned))
}

fn check(h: Heuristic, which: Tunable, origin: &str) -> Result<Heuristic, PolicyError> {
    let ok = matches!(
        (h, which),
        (Heuristic::High { .. }, Tunable::High) | (Heuristic::Medium { .. }, Tunable::Medium)
    );
    if ok {
        Ok(h)
    } else {
        Err(PolicyError::NotTuned {
            file: origin.to_string(),
            want: which.word(),
            got: format!("{h:?}"),
        })
    }
}

/// A sentence for `run` and `eval` when a plant has no constants of its own.
pub fn untuned_note(layout: &str, which: Tunable) -> String {
    format!(
        "note: {} has no tuned {} constants ({} not found); using three_loop's. Tune them with `mhs-des tune --layout FILE`.",
        layout,
        which.word(),
        file(layout, which).display()
    )
}
