//! The training examples of a set of samples as `cfra train` draws them, one at a time: sample `i`
//! (its place in the set, the fold's train ids in their order) in pass `p` of epoch `e` is read from its
//! files and augmented from [`super::sample_rng`]`(seed, e, p, i)`, viewed, normalised and given its
//! targets by the network's input settings ([`NetworkSettings::network_input`]) under the protocol;
//! [`TrainingExamples::order`] is the order a pass visits them in ([`super::pass_order`]). Python's
//! `cfra.torch.GraspDataset` and `cfra dataset examples` hand these out; `cfra train` loads its batches
//! through the same two functions.

use super::settings::TrainSettings;
use crate::dataset::Dataset;
use crate::model::{NetworkSettings, Variant};
use crate::pipeline::{load_example, Example, ViewSettings};
use crate::protocol::Protocol;
use crate::{Error, Result};
use std::borrow::Borrow;

/// The examples of some samples of a dataset (held as `D`: a reference, or an `Arc` shared with
/// Python), as training with `settings` under `protocol` builds them.
pub struct TrainingExamples<D: Borrow<Dataset>> {
    dataset: D,
    /// Places in the dataset's samples, in the set's order.
    samples: Vec<usize>,
    network: NetworkSettings,
    policy: ViewSettings,
    settings: TrainSettings,
}

impl<D: Borrow<Dataset>> TrainingExamples<D> {
    /// The samples `ids` (each must be in the dataset) of `dataset`, viewed for the network `settings`
    /// describe (its architecture, preset, input and input size), augmented when `settings.augment`,
    /// drawn from `settings.seed`.
    pub fn new(
        dataset: D,
        ids: &[String],
        settings: &TrainSettings,
        protocol: Protocol,
    ) -> Result<Self> {
        let network = settings
            .network_settings(Variant::Full)
            .map_err(Error::Invalid)?;
        let policy = ViewSettings::for_input(&network.network_input()?, protocol, settings.augment);
        let data: &Dataset = dataset.borrow();
        let samples = ids
            .iter()
            .map(|id| crate::predictor::place(data, id))
            .collect::<Result<_>>()?;
        Ok(TrainingExamples {
            dataset,
            samples,
            network,
            policy,
            settings: settings.clone(),
        })
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The network the examples are made for (its input size, normalisation and width target).
    pub fn network(&self) -> &NetworkSettings {
        &self.network
    }

    /// How the pictures are viewed (input size, window, width target, augmentation).
    pub fn view_settings(&self) -> &ViewSettings {
        &self.policy
    }

    pub fn dataset(&self) -> &Dataset {
        self.dataset.borrow()
    }

    /// Sample `i`'s id.
    pub fn id(&self, i: usize) -> Option<&str> {
        let at = *self.samples.get(i)?;
        Some(&self.dataset().samples[at].id)
    }

    /// The example of sample `i` in `pass` of `epoch` (0-based), as training builds it.
    pub fn example(&self, i: usize, epoch: usize, pass: usize) -> Result<Example> {
        let Some(&at) = self.samples.get(i) else {
            return Err(Error::Invalid(format!(
                "example {i}: the set has {} samples",
                self.samples.len()
            )));
        };
        let dataset = self.dataset();
        let mut rng = super::sample_rng(self.settings.seed, epoch, pass, i);
        let input = self.settings.input;
        load_example(
            dataset,
            &dataset.samples[at],
            input,
            &self.policy,
            Some(&mut rng),
        )
    }

    /// The order `pass` of `epoch` visits the samples in (places in the set).
    pub fn order(&self, epoch: usize, pass: usize) -> Vec<usize> {
        super::pass_order(self.samples.len(), self.settings.seed, epoch, pass)
    }
}
