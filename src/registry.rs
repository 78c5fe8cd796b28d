//! The policy registry: the words and files a user names policies with
//! (`high`, `policies/x.ron`, `marl`, `x.safetensors`), resolved to
//! something that builds a fresh policy per episode. It sits above both the
//! heuristics and MARL, so neither needs to know the other.

use crate::decision::{AgentClass, DispatchPolicy};
use crate::model::plant::Plant;
use crate::policy::{Heuristic, PolicyError};

/// A named or stored policy, as the CLI accepts it.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum PolicySpec {
    /// A heuristic with its constants.
    Heuristic(Heuristic),
    /// A trained MARL checkpoint (`*.safetensors`, or `marl` for the shipped one).
    #[cfg(feature = "marl")]
    Marl(crate::marl::serve::MarlSpec),
    /// Rule-shaped actors made by `train`'s default recipe (a
    /// `mhs-des-scorer/1` checkpoint, or `marl` on a plant that ships one).
    #[cfg(feature = "marl")]
    Scorer(std::sync::Arc<crate::marl::scorer::ScorerModel>),
}

/// Why a policy could not be named or built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RegistryError {
    /// Not a known name nor a readable file.
    #[error("{}", unknown_message(.0))]
    Unknown(String),
    /// A heuristic could not be read or does not fit.
    #[error(transparent)]
    Policy(PolicyError),
    /// A MARL checkpoint could not be loaded or does not fit the plant.
    #[cfg(feature = "marl")]
    #[error(transparent)]
    Marl(Box<crate::marl::MarlError>),
    /// A checkpoint file was named, but this build cannot serve checkpoints.
    #[error("{0} is a MARL checkpoint, but this build has no `marl` feature")]
    NoMarl(String),
}

#[cfg(feature = "marl")]
const MARL_WORDS: &str = ", marl (the plant's shipped checkpoint) or a *.safetensors checkpoint";
#[cfg(not(feature = "marl"))]
const MARL_WORDS: &str = " (checkpoints need the `marl` feature)";

impl From<PolicyError> for RegistryError {
    fn from(e: PolicyError) -> RegistryError {
        match e {
            PolicyError::Unknown(w) => RegistryError::Unknown(w),
            e => RegistryError::Policy(e),
        }
    }
}

#[cfg(feature = "marl")]
impl From<crate::marl::MarlError> for RegistryError {
    fn from(e: crate::marl::MarlError) -> RegistryError {
        RegistryError::Marl(Box::new(e))
    }
}

/// The words a policy can be named by (besides files).
const WORDS: [&str; 8] = [
    "random",
    "low",
    "medium",
    "high",
    "rule",
    "junction-random",
    "marl",
    "marl.safetensors",
];

/// Edit distance (insertions, deletions, substitutions) of two short words.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// What [`RegistryError::Unknown`] says: "no such file" for a word that
/// names a file, else the nearest policy word (if close) and the choices.
fn unknown_message(word: &str) -> String {
    let lower = word.to_ascii_lowercase();
    let path_like = word.contains('/')
        || word.contains('\\')
        || lower.ends_with(".ron")
        || lower.ends_with(".safetensors");
    if path_like && !std::path::Path::new(word).exists() {
        return format!("no such policy file \"{word}\" (a policies/*.ron heuristic or a *.safetensors checkpoint)");
    }
    let near = WORDS
        .iter()
        .map(|w| (edit_distance(&lower, w), *w))
        .min()
        .filter(|(d, _)| *d <= 2 && !path_like)
        .map(|(_, w)| format!(" (did you mean {w}?)"))
        .unwrap_or_default();
    format!("unknown policy \"{word}\"{near}: incoming policies are random, low, medium, high, a policies/*.ron file{MARL_WORDS}; junction policies are rule and junction-random")
}

/// Whether `path` is a file that starts like a safetensors file: an 8-byte
/// little-endian header length no longer than the file, then `{`.
pub(crate) fn looks_like_checkpoint(path: &std::path::Path) -> bool {
    use std::io::Read;
    let Ok(mut f) = std::fs::File::open(path) else {
        return false;
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let mut head = [0u8; 9];
    if !f.metadata().is_ok_and(|m| m.is_file()) || f.read_exact(&mut head).is_err() {
        return false;
    }
    let n = u64::from_le_bytes([
        head[0], head[1], head[2], head[3], head[4], head[5], head[6], head[7],
    ]);
    head[8] == b'{' && n > 1 && n <= len.saturating_sub(8)
}

impl PolicySpec {
    /// The junction rule, the default junction policy everywhere.
    pub(crate) fn junction_rule() -> PolicySpec {
        PolicySpec::Heuristic(Heuristic::JunctionRule)
    }

    /// Resolves a CLI word for `plant`: a heuristic name (`medium` and `high`
    /// with that plant's tuned constants), a checkpoint, or a file.
    pub fn parse(word: &str, plant: &Plant) -> Result<PolicySpec, RegistryError> {
        // `--policies "high, medium"`: the space after a comma is not part of the word.
        let word = word.trim();
        #[cfg(feature = "marl")]
        {
            use crate::marl::scorer::{shipped_for, ScorerModel};
            use std::sync::Arc;
            // `marl` on a plant with its own shipped actors serves those.
            if word.eq_ignore_ascii_case("marl") {
                if let Some(m) = shipped_for(plant)? {
                    return Ok(PolicySpec::Scorer(Arc::new(m)));
                }
            }
            let path = std::path::Path::new(word);
            // A checkpoint under any name (`x.bin` too) is read as one
            // rather than failed on as RON text; one read serves both kinds.
            if looks_like_checkpoint(path) {
                let origin = path.display().to_string();
                return Ok(match ScorerModel::load_if_scorer(path)? {
                    Ok(m) => PolicySpec::Scorer(Arc::new(m)),
                    Err(bytes) => PolicySpec::Marl(crate::marl::serve::MarlSpec::new(Arc::new(
                        crate::marl::serve::MarlModel::from_bytes(&bytes, &origin)?,
                    ))),
                });
            }
        }
        #[cfg(feature = "marl")]
        if let Some(m) = crate::marl::serve::parse_word(word)? {
            return Ok(PolicySpec::Marl(m));
        }
        // A checkpoint under any name (`x.bin` too) was read above; without
        // the feature it is an error rather than RON text.
        #[cfg(not(feature = "marl"))]
        if looks_like_checkpoint(std::path::Path::new(word))
            || word.to_ascii_lowercase().ends_with(".safetensors")
            || word.eq_ignore_ascii_case("marl")
        {
            return Err(RegistryError::NoMarl(word.to_string()));
        }
        Ok(PolicySpec::Heuristic(Heuristic::parse(word, &plant.name)?))
    }

    /// A display name.
    pub fn name(&self) -> String {
        match self {
            PolicySpec::Heuristic(h) => h.name(),
            #[cfg(feature = "marl")]
            PolicySpec::Marl(m) => m.name(),
            #[cfg(feature = "marl")]
            PolicySpec::Scorer(m) => m.name(),
        }
    }

    /// Whether this is a trained checkpoint (not a heuristic).
    pub fn is_checkpoint(&self) -> bool {
        !matches!(self, PolicySpec::Heuristic(_))
    }

    /// With `--sample` / `--assist` applied (they only affect checkpoints).
    pub fn with_options(self, sample: bool, assist: bool) -> PolicySpec {
        match self {
            #[cfg(feature = "marl")]
            PolicySpec::Marl(m) => PolicySpec::Marl(crate::marl::serve::MarlSpec {
                sample,
                assist,
                ..m
            }),
            h => {
                let _ = (sample, assist);
                h
            }
        }
    }

    /// With `--other-layout`: a checkpoint may run on a plant other than
    /// its own when its actors can move (per-storage actors; see
    /// `marl::checkpoint::Meta::check_transfer`). Heuristics are unchanged.
    pub fn allow_other_layout(self, yes: bool) -> PolicySpec {
        match self {
            #[cfg(feature = "marl")]
            PolicySpec::Marl(m) => PolicySpec::Marl(crate::marl::serve::MarlSpec {
                other_layout: yes,
                ..m
            }),
            h => {
                let _ = yes;
                h
            }
        }
    }

    /// What differs when this policy runs on `plant` instead of its own
    /// (a checkpoint moved with `--other-layout`); `None` otherwise.
    pub fn transfer_note(&self, plant: &Plant) -> Option<String> {
        match self {
            #[cfg(feature = "marl")]
            PolicySpec::Marl(m) if m.other_layout => m.model.meta.transfer_note(plant),
            _ => {
                let _ = plant;
                None
            }
        }
    }

    /// Whether this policy also decides for junctions (a hybrid checkpoint).
    pub fn has_junction_actors(&self) -> bool {
        match self {
            #[cfg(feature = "marl")]
            PolicySpec::Marl(m) => m.model.has_junction_actors(),
            #[cfg(feature = "marl")]
            PolicySpec::Scorer(m) => m.meta.shape.junctions > 0,
            _ => false,
        }
    }

    /// Whether this incoming policy also takes the junctions when the
    /// junction policy given beside it is `junction`: a checkpoint with
    /// junction actors does when that is the default `rule` (the command
    /// line's and Python's convention).
    pub fn takes_junctions(&self, junction: &str) -> bool {
        self.has_junction_actors() && junction.eq_ignore_ascii_case("rule")
    }

    /// Whether it decides for agents of `class` (a checkpoint decides for
    /// both: junctions it has no actors for follow the junction rule).
    pub fn decides(&self, class: AgentClass) -> bool {
        match self {
            PolicySpec::Heuristic(h) => h.build(class).is_ok(),
            #[cfg(feature = "marl")]
            PolicySpec::Marl(_) | PolicySpec::Scorer(_) => true,
        }
    }

    /// Checks that the policy fits `plant` (a checkpoint's layout and sizes).
    pub fn check_plant(&self, plant: &Plant) -> Result<(), RegistryError> {
        match self {
            PolicySpec::Heuristic(_) => {
                let _ = plant;
                Ok(())
            }
            #[cfg(feature = "marl")]
            PolicySpec::Marl(m) => Ok(m.check_plant(plant)?),
            #[cfg(feature = "marl")]
            PolicySpec::Scorer(m) => Ok(m.check_plant(plant)?),
        }
    }

    /// Builds the policy for agents of `class` on `plant` (a checkpoint is
    /// checked against it first).
    pub fn build(
        &self,
        plant: &Plant,
        class: AgentClass,
    ) -> Result<Box<dyn DispatchPolicy>, RegistryError> {
        match self {
            PolicySpec::Heuristic(h) => {
                let _ = plant;
                Ok(h.build(class)?)
            }
            #[cfg(feature = "marl")]
            PolicySpec::Marl(m) => Ok(m.build(plant, class)?),
            #[cfg(feature = "marl")]
            PolicySpec::Scorer(m) => {
                let _ = class; // the same actors decide for both classes
                Ok(Box::new(m.policy(plant)?))
            }
        }
    }
}
