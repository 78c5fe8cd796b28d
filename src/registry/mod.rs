//! The policy registry: the words and files a user names policies with
//! (`high`, `policies/x.ron`, `marl`, `x.safetensors`), resolved to
//! something that builds a fresh policy per episode. It sits above both the
//! heuristics and MARL, so neither needs to know the other.

use crate::decision::{AgentClass, DispatchPolicy};
use crate::model::plant::Plant;
use crate::policy::{tuned, Heuristic, PolicyError, Tunable};

#[cfg(feature = "marl")]
mod trained;

use std::sync::Arc;

/// A named or stored policy, as the CLI accepts it.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum PolicySpec {
    /// A heuristic with its constants.
    Heuristic(Heuristic),
    /// A trained checkpoint: MAPPO actors (`*.safetensors`, `marl` for the
    /// shipped one) or the search recipe's rule-shaped actors (a
    /// `mhs-des-scorer/1` file, or `marl` on a plant that ships one).
    Trained(Arc<dyn Trained>),
}

impl PartialEq for PolicySpec {
    fn eq(&self, o: &PolicySpec) -> bool {
        match (self, o) {
            (PolicySpec::Heuristic(a), PolicySpec::Heuristic(b)) => a == b,
            (PolicySpec::Trained(a), PolicySpec::Trained(b)) => a.same(b.as_ref()),
            _ => false,
        }
    }
}

/// A trained checkpoint as the registry serves it. The `marl` feature's two
/// kinds implement it (in `registry/trained.rs`, the one place that names
/// them), so that nothing else here depends on the feature.
pub trait Trained: std::fmt::Debug + Send + Sync {
    /// A display name.
    fn name(&self) -> String;
    /// This checkpoint acting with `opts` (sampled, assisted, allowed on
    /// other plants; kinds that have no such choice ignore it).
    fn with(&self, opts: Options) -> Arc<dyn Trained>;
    /// How it acts now.
    fn options(&self) -> Options;
    /// What differs when it runs on `plant` instead of its own plant
    /// (moved with `--other-layout`); `None` otherwise.
    fn transfer_note(&self, plant: &Plant) -> Option<String>;
    /// Whether it also decides for junctions.
    fn has_junction_actors(&self) -> bool;
    /// Checks that it fits `plant` (layout and sizes).
    fn check_plant(&self, plant: &Plant) -> Result<(), RegistryError>;
    /// Its policy for agents of `class` on `plant` (checked first).
    fn build(
        &self,
        plant: &Plant,
        class: AgentClass,
    ) -> Result<Box<dyn DispatchPolicy>, RegistryError>;
    /// The concrete checkpoint, for tools that need its metadata.
    fn as_any(&self) -> &dyn std::any::Any;
    /// Whether `other` is the same checkpoint acting the same way.
    fn same(&self, other: &dyn Trained) -> bool;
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
    Marl(Box<crate::learn::MarlError>),
    /// A checkpoint file was named, but this build cannot serve checkpoints.
    #[error("{0} is a MARL checkpoint, but this build has no `marl` feature")]
    NoMarl(String),
    /// A checkpoint trained on another plant, without
    /// [`Options::other_layout`].
    #[error("this checkpoint was trained on another plant (--other-layout runs a per-storage checkpoint on other plants): {0}")]
    OtherPlant(Box<RegistryError>),
}

/// How checkpoints act, for [`resolve`] (`--sample`, `--assist`,
/// `--other-layout`; heuristics ignore them).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Options {
    /// Sample the actors' actions instead of argmax.
    pub sample: bool,
    /// Interleave each checkpoint's training assistant.
    pub assist: bool,
    /// Let a checkpoint run on a plant other than its own where its actors
    /// can move.
    pub other_layout: bool,
}

/// The incoming and the junction policy of one run, as [`resolve`] pairs
/// them, with what the user should be told.
#[derive(Debug, Clone)]
pub struct PolicyPair {
    /// Policy of the incoming agents.
    pub incoming: PolicySpec,
    /// Policy of the junction agents.
    pub junction: PolicySpec,
    /// One sentence each: a plant without tuned constants for the
    /// heuristic named, a checkpoint moved to another plant. The command
    /// line prints them on stderr, Python raises them as warnings.
    pub notes: Vec<String>,
}

/// The one place that pairs policies: the words `incoming` and `junction`
/// (as `--policy` / `--junction` take them) resolved for `plant`, checked
/// against it (a checkpoint's plant and sizes, `--other-layout`; a
/// heuristic's class, so that `--junction high` fails here and not in the
/// first episode), and paired by the rule the command line and Python
/// share: a checkpoint with junction actors also takes the junctions when
/// the junction word is the default `rule`.
pub fn resolve(
    incoming: &str,
    junction: &str,
    plant: &Plant,
    opts: Options,
) -> Result<PolicyPair, RegistryError> {
    let mut notes: Vec<String> = untuned_note(incoming, plant).into_iter().collect();
    let word = |w: &str| Ok::<_, RegistryError>(PolicySpec::parse(w, plant)?.with(opts));
    let inc = word(incoming)?;
    if let Err(e) = inc.check_plant(plant) {
        return Err(if inc.is_checkpoint() && !opts.other_layout {
            RegistryError::OtherPlant(Box::new(e))
        } else {
            e
        });
    }
    notes.extend(inc.transfer_note(plant));
    let jun = if inc.takes_junctions(junction) {
        inc.clone()
    } else {
        let j = word(junction)?;
        j.check_plant(plant)?;
        j
    };
    for (spec, class) in [(&inc, AgentClass::Incoming), (&jun, AgentClass::Junction)] {
        if let PolicySpec::Heuristic(h) = spec {
            h.build(class)?;
        }
    }
    Ok(PolicyPair {
        incoming: inc,
        junction: jun,
        notes,
    })
}

/// The note for a `medium` or `high` on `plant`, if that is what `word`
/// names and there is something to say ([`tuned::Search::note`]: no tuned
/// constants of its own, so three_loop's; a shipped plant on constants from
/// a file that differ from the built-in ones).
pub fn untuned_note(word: &str, plant: &Plant) -> Option<String> {
    let which = Tunable::from_word(word.trim())?;
    tuned::Search::from(plant).note(which)
}

#[cfg(feature = "marl")]
const MARL_WORDS: &str = ", general (the shipped generalist, any plant), marl (the plant's shipped checkpoint, else the generalist) or a *.safetensors checkpoint";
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
impl From<crate::learn::MarlError> for RegistryError {
    fn from(e: crate::learn::MarlError) -> RegistryError {
        RegistryError::Marl(Box::new(e))
    }
}

/// The words a policy can be named by (besides files).
const WORDS: [&str; 9] = [
    "random",
    "low",
    "medium",
    "high",
    "rule",
    "junction-random",
    "marl",
    "marl.safetensors",
    "general",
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
        if let Some(t) = trained::parse(word, plant)? {
            return Ok(PolicySpec::Trained(t));
        }
        // A checkpoint under any name (`x.bin` too) is an error rather than
        // RON text in a build that cannot serve it.
        #[cfg(not(feature = "marl"))]
        if looks_like_checkpoint(std::path::Path::new(word))
            || word.to_ascii_lowercase().ends_with(".safetensors")
            || word.eq_ignore_ascii_case("marl")
            || word.eq_ignore_ascii_case("general")
        {
            return Err(RegistryError::NoMarl(word.to_string()));
        }
        Ok(PolicySpec::Heuristic(Heuristic::parse(word, plant)?))
    }

    /// A display name.
    pub fn name(&self) -> String {
        match self {
            PolicySpec::Heuristic(h) => h.name(),
            PolicySpec::Trained(t) => t.name(),
        }
    }

    /// What decides this policy's episodes, as a progress log records it:
    /// a heuristic with its constants, a checkpoint by its name.
    pub fn identity(&self) -> String {
        match self {
            PolicySpec::Heuristic(h) => format!("{h:?}"),
            PolicySpec::Trained(t) => t.name(),
        }
    }

    /// Whether this is a trained checkpoint (not a heuristic).
    pub fn is_checkpoint(&self) -> bool {
        matches!(self, PolicySpec::Trained(_))
    }

    /// The checkpoint behind this policy as its concrete type, if it is one
    /// of that type.
    pub fn trained_as<T: 'static>(&self) -> Option<&T> {
        match self {
            PolicySpec::Trained(t) => t.as_any().downcast_ref(),
            PolicySpec::Heuristic(_) => None,
        }
    }

    /// This policy acting with `opts` (they only affect checkpoints).
    pub fn with(self, opts: Options) -> PolicySpec {
        match self {
            PolicySpec::Trained(t) => PolicySpec::Trained(t.with(opts)),
            h => h,
        }
    }

    /// With `--sample` / `--assist` applied (its other options kept).
    pub fn with_options(self, sample: bool, assist: bool) -> PolicySpec {
        let opts = self.options();
        self.with(Options {
            sample,
            assist,
            ..opts
        })
    }

    /// With `--other-layout`: a checkpoint may run on a plant other than
    /// its own when its actors can move (per-storage actors; see
    /// `learn::checkpoint::Meta::check_transfer`). Heuristics are unchanged.
    pub fn allow_other_layout(self, yes: bool) -> PolicySpec {
        let opts = self.options();
        self.with(Options {
            other_layout: yes,
            ..opts
        })
    }

    fn options(&self) -> Options {
        match self {
            PolicySpec::Trained(t) => t.options(),
            PolicySpec::Heuristic(_) => Options::default(),
        }
    }

    /// What differs when this policy runs on `plant` instead of its own
    /// (a checkpoint moved with `--other-layout`); `None` otherwise.
    pub fn transfer_note(&self, plant: &Plant) -> Option<String> {
        match self {
            PolicySpec::Trained(t) => t.transfer_note(plant),
            PolicySpec::Heuristic(_) => None,
        }
    }

    /// Whether this policy also decides for junctions (a hybrid checkpoint).
    pub fn has_junction_actors(&self) -> bool {
        match self {
            PolicySpec::Trained(t) => t.has_junction_actors(),
            PolicySpec::Heuristic(_) => false,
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
            PolicySpec::Trained(_) => true,
        }
    }

    /// Checks that the policy fits `plant` (a checkpoint's layout and sizes).
    pub fn check_plant(&self, plant: &Plant) -> Result<(), RegistryError> {
        match self {
            PolicySpec::Heuristic(_) => Ok(()),
            PolicySpec::Trained(t) => t.check_plant(plant),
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
            PolicySpec::Heuristic(h) => Ok(h.build(class)?),
            PolicySpec::Trained(t) => t.build(plant, class),
        }
    }
}
