//! The `marl` feature's checkpoints as the registry serves them: the paper
//! recipe's MAPPO actors ([`MarlSpec`]), the search recipe's rule-shaped
//! actors ([`ScorerModel`]) and the MAPPO recipe's ([`MappoModel`]). The only file of the registry that names them.

use super::{looks_like_checkpoint, Options, RegistryError, Trained};
use crate::decision::{AgentClass, DispatchPolicy};
use crate::learn::mappo::checkpoint::{is_mappo, MappoModel};
use crate::learn::search::model::{shipped_for, shipped_general, ScorerModel};
use crate::learn::serve::{parse_word, MarlModel, MarlSpec};
use crate::model::plant::Plant;
use std::sync::Arc;

/// The checkpoint `word` names, if it names one: `general` (the shipped
/// generalist), `marl` (the plant's own shipped actors, else the
/// generalist), `marl.safetensors` (the shipped paper-recipe MAPPO checkpoint), a file that starts
/// like a safetensors file under any name (read once, whichever kind it
/// is), or `*.safetensors`.
pub(super) fn parse(word: &str, plant: &Plant) -> Result<Option<Arc<dyn Trained>>, RegistryError> {
    if word.eq_ignore_ascii_case("general") {
        return Ok(Some(Arc::new(shipped_general()?)));
    }
    if word.eq_ignore_ascii_case("marl") {
        // The plant's own shipped actors, else the generalist, which
        // serves any plant (the paper's MAPPO checkpoint serves only
        // three_loop's sizes: `marl.safetensors` names it).
        return Ok(Some(match shipped_for(plant)? {
            Some(m) => Arc::new(m),
            None => Arc::new(shipped_general()?),
        }));
    }
    let path = std::path::Path::new(word);
    // A missing checkpoint is a missing file, as a missing .ron is, not an
    // I/O error from deep in the loader (`marl.safetensors` alone is the
    // shipped checkpoint's word).
    let lower = word.to_ascii_lowercase();
    if lower.ends_with(".safetensors") && lower != "marl.safetensors" && !path.exists() {
        return Err(RegistryError::Unknown(word.to_string()));
    }
    if looks_like_checkpoint(path) {
        let origin = path.display().to_string();
        return Ok(Some(match ScorerModel::load_if_scorer(path)? {
            Ok(m) => Arc::new(m),
            Err(bytes) if is_mappo(&bytes) => Arc::new(MappoModel::from_bytes(&bytes, &origin)?),
            Err(bytes) => Arc::new(MarlSpec::new(Arc::new(MarlModel::from_bytes(
                &bytes, &origin,
            )?))),
        }));
    }
    Ok(parse_word(word)?.map(|m| Arc::new(m) as Arc<dyn Trained>))
}

impl Trained for MarlSpec {
    fn name(&self) -> String {
        MarlSpec::name(self)
    }

    fn with(&self, opts: Options) -> Arc<dyn Trained> {
        Arc::new(MarlSpec {
            sample: opts.sample,
            assist: opts.assist,
            other_layout: opts.other_layout,
            model: self.model.clone(),
        })
    }

    fn options(&self) -> Options {
        Options {
            sample: self.sample,
            assist: self.assist,
            other_layout: self.other_layout,
        }
    }

    fn transfer_note(&self, plant: &Plant) -> Option<String> {
        self.other_layout
            .then(|| self.model.meta.transfer_note(plant))
            .flatten()
    }

    fn has_junction_actors(&self) -> bool {
        self.model.has_junction_actors()
    }

    fn check_plant(&self, plant: &Plant) -> Result<(), RegistryError> {
        Ok(MarlSpec::check_plant(self, plant)?)
    }

    fn build(
        &self,
        plant: &Plant,
        class: AgentClass,
    ) -> Result<Box<dyn DispatchPolicy>, RegistryError> {
        Ok(MarlSpec::build(self, plant, class)?)
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }

    fn same(&self, other: &dyn Trained) -> bool {
        other.as_any().downcast_ref::<MarlSpec>() == Some(self)
    }
}

/// The search recipe's actors act one way: argmax of their scores, on
/// their own plant (the options do not apply).
impl Trained for ScorerModel {
    fn name(&self) -> String {
        ScorerModel::name(self)
    }

    fn with(&self, _: Options) -> Arc<dyn Trained> {
        Arc::new(self.clone())
    }

    fn options(&self) -> Options {
        Options::default()
    }

    fn transfer_note(&self, _: &Plant) -> Option<String> {
        None
    }

    fn has_junction_actors(&self) -> bool {
        self.meta.shape.junctions > 0
    }

    fn check_plant(&self, plant: &Plant) -> Result<(), RegistryError> {
        Ok(ScorerModel::check_plant(self, plant)?)
    }

    fn build(
        &self,
        plant: &Plant,
        _class: AgentClass,
    ) -> Result<Box<dyn DispatchPolicy>, RegistryError> {
        // The same actors decide for both classes.
        Ok(Box::new(self.policy(plant)?))
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }

    fn same(&self, other: &dyn Trained) -> bool {
        other.as_any().downcast_ref::<ScorerModel>() == Some(self)
    }
}

/// The MAPPO recipe's actors act as their checkpoint says (greedy or
/// sampled, with the warm heuristic they read), on their own plant;
/// `--assist` interleaves their training assistant (the paper's assisted
/// evaluation; nothing changes for a run that had none).
impl Trained for MappoModel {
    fn name(&self) -> String {
        MappoModel::name(self)
    }

    fn with(&self, opts: Options) -> Arc<dyn Trained> {
        let mut m = self.clone();
        m.assisted = opts.assist;
        Arc::new(m)
    }

    fn options(&self) -> Options {
        Options {
            assist: self.assisted,
            ..Options::default()
        }
    }

    fn transfer_note(&self, _: &Plant) -> Option<String> {
        None
    }

    fn has_junction_actors(&self) -> bool {
        MappoModel::has_junction_actors(self)
    }

    fn check_plant(&self, plant: &Plant) -> Result<(), RegistryError> {
        Ok(MappoModel::check_plant(self, plant)?)
    }

    fn build(
        &self,
        plant: &Plant,
        class: AgentClass,
    ) -> Result<Box<dyn DispatchPolicy>, RegistryError> {
        Ok(self.policy(plant, class)?)
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }

    fn same(&self, other: &dyn Trained) -> bool {
        other.as_any().downcast_ref::<MappoModel>() == Some(self)
    }
}
