//! Tuned heuristic constants belong to a plant: `high.ron` and
//! `medium.ron` in a `policies/<name>/` folder found from the plant's layout
//! file, `<name>` being the layout's `name`. For a plant read from
//! `DIR/F.ron` the search is, first file found wins:
//!
//! 1. `DIR/policies/<name>/` — beside the layout file;
//! 2. `DIR/../policies/<name>/` — the folder above, where `DIR` is named
//!    `layouts`, as this repository keeps them (`layouts/ring4.ron` ->
//!    `policies/ring4/high.ron`); a layout elsewhere (`out/my_plant.ron`)
//!    keeps its constants beside it, never in the repository's;
//! 3. the constants compiled in for the shipped plants (so `--policy high`
//!    works on a shipped layout copied anywhere);
//! 4. three_loop's, with a note that the plant is untuned.
//!
//! A plant with no layout file (the embedded default plant, a layout built in
//! memory, Python's `three_loop` and `tiny`) starts at 3. The working folder
//! is never searched for its own sake: the paths follow the layout's path as
//! it is written (`DIR/..` is its parent as written, `..` for a layout in the
//! working folder), so `./policies/` is read only for a layout in `./` or in
//! `./layouts/`. `mhs-des tune` and
//! `calibrate` write to [`Search::home`], the place this search reads first,
//! so a re-tune takes effect.

use super::{parse_ron, Heuristic, PolicyError};
use crate::model::plant::Plant;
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
    /// A file the search found (see [`Search`]).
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

/// Whose tuned constants to look for, and where: a layout's name and the
/// file the plant was read from, if any (see the module docs for the
/// search). A name alone (`"three_loop".into()`) has no file to look beside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Search<'a> {
    /// The layout's name (the `policies/<name>/` folder, the embedded key).
    pub name: &'a str,
    /// The layout file the plant was read from.
    pub layout_file: Option<&'a Path>,
}

impl<'a> From<&'a str> for Search<'a> {
    fn from(name: &'a str) -> Search<'a> {
        Search {
            name,
            layout_file: None,
        }
    }
}

impl<'a> From<&'a Plant> for Search<'a> {
    fn from(plant: &'a Plant) -> Search<'a> {
        Search {
            name: &plant.name,
            layout_file: plant.layout_file.as_deref(),
        }
    }
}

impl Search<'_> {
    /// The folders searched, in order: beside the layout file, then, for a
    /// layout in a folder named `layouts` (this repository's way), in the
    /// folder above it. None without a layout file or for a name that is
    /// not a plain file name.
    ///
    /// Only a `layouts` folder looks above: a layout written to `out/`
    /// would otherwise find, and have `tune` replace, the repository's own
    /// `policies/` beside `out/`.
    pub fn folders(&self) -> Vec<PathBuf> {
        let plain =
            !self.name.is_empty() && Path::new(self.name).file_name() == Some(self.name.as_ref());
        let Some(file) = self.layout_file.filter(|_| plain) else {
            return Vec::new();
        };
        let dir = file.parent().unwrap_or(Path::new(""));
        // The folder's name as the path is written, else as it is on disk
        // (`ring4.ron` run from inside `layouts/`).
        let name = match dir.file_name() {
            Some(n) => Some(n.to_os_string()),
            None => std::fs::canonicalize(if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            })
            .ok()
            .and_then(|d| d.file_name().map(|n| n.to_os_string())),
        };
        let mut folders = vec![dir.to_path_buf()];
        if name.is_some_and(|n| n == "layouts") {
            // The parent as the path is written; `..` only where the path
            // itself does not say (`ring4.ron`, `./x.ron`).
            folders.push(match dir.file_name() {
                Some(_) => dir.parent().unwrap_or(Path::new("")).to_path_buf(),
                None => dir.join(".."),
            });
        }
        folders
            .iter()
            .map(|d| d.join("policies").join(self.name))
            .collect()
    }

    /// The files looked for, in order, for `which`.
    pub fn files(&self, which: Tunable) -> Vec<PathBuf> {
        let file = format!("{}.ron", which.word());
        self.folders().iter().map(|d| d.join(&file)).collect()
    }

    /// Where `tune` and `calibrate` write this plant's constants: the first
    /// searched folder whose `policies/` exists (beside the layout, else
    /// above a `layouts` folder), else beside the layout (created). What is written there
    /// is what the search finds first. None for a plant with no layout
    /// file: nothing written anywhere would be read for it.
    pub fn home(&self) -> Option<PathBuf> {
        let folders = self.folders();
        let exists = |d: &&PathBuf| d.parent().is_some_and(Path::is_dir);
        folders.iter().find(exists).or(folders.first()).cloned()
    }

    /// The tuned constants of `which`, and where they came from.
    pub fn constants(&self, which: Tunable) -> Result<(Heuristic, Tuning), PolicyError> {
        if let Some(path) = self.files(which).into_iter().find(|f| f.is_file()) {
            let origin = path.display().to_string();
            let text = crate::model::ronfile::read(&path)?;
            let h = check(parse_ron(&text, &origin)?, which, &origin)?;
            return Ok((h, Tuning::File(path)));
        }
        if let Some(text) = embedded(self.name, which) {
            let origin = format!("policies/{}/{}.ron (embedded)", self.name, which.word());
            return Ok((parse_ron(text, &origin)?, Tuning::Embedded));
        }
        let fallback = embedded("three_loop", which).unwrap_or_default();
        let h = parse_ron(fallback, "policies/three_loop (embedded)")?;
        Ok((h, Tuning::Untuned))
    }

    /// What a user running `which` on this plant should be told, if
    /// anything: that it has no constants of its own (three_loop's stand
    /// in), or that a shipped plant runs on constants from a file that
    /// differ from the built-in ones. Errors are left to [`Search::constants`].
    pub fn note(&self, which: Tunable) -> Option<String> {
        let (h, tuning) = self.constants(which).ok()?;
        let w = which.word();
        match tuning {
            Tuning::Untuned => Some(self.untuned_note(which)),
            Tuning::File(path) => {
                let shipped = embedded(self.name, which).and_then(|t| parse_ron(t, "").ok())?;
                (shipped != h).then(|| {
                    format!(
                        "note: {}'s {w} constants are read from {}, not the built-in ones.",
                        self.name,
                        path.display()
                    )
                })
            }
            Tuning::Embedded => None,
        }
    }

    fn untuned_note(&self, which: Tunable) -> String {
        let w = which.word();
        let files: Vec<String> = self
            .files(which)
            .iter()
            .map(|f| f.display().to_string())
            .collect();
        let (looked, layout) = match (files.is_empty(), self.layout_file) {
            (false, Some(f)) => (
                format!("none in {}", files.join(" or ")),
                f.display().to_string(),
            ),
            (true, Some(f)) => (
                "its name cannot name a folder".to_string(),
                f.display().to_string(),
            ),
            (_, None) => (
                "no layout file to look beside".to_string(),
                "FILE".to_string(),
            ),
        };
        format!(
            "note: {} has no tuned {w} constants ({looked}, none built in); using three_loop's. Tune them with `mhs-des tune --layout {layout}`.",
            self.name
        )
    }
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
