//! The settings of a training run in the one shape that the command line's flags, `reproduce`'s TOML
//! (`[train]` and its per-dataset overrides) and a checkpoint's sidecar (`Sidecar::run`) all carry:
//! which network (preset, input size, FR layout, input channels) and the run's trajectory (epochs,
//! batch, learning rate and schedule, seed, augmentation, the reference's epoch of N batches). Its
//! defaults, written here only, are the paper's (Cornell). A checkpoint's sidecar records them with the
//! data's fingerprints ([`RunRecord`]); the loader keeps that record as written, and `--resume` reads it
//! back here.

use crate::input::Input;
use crate::loader::checkpoint::Sidecar;
use crate::model::ggcnn::check_input_size;
use crate::model::{grconvnet, Arch, CfraSettings, FrLayout, NetworkSettings, Variant};
use serde::{Deserialize, Serialize};

/// The settings of training, one shape for the command line's flags, `reproduce`'s TOML (`[train]` and
/// its per-dataset overrides) and `ablate`; the defaults, written here only, are the paper's (Cornell).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSettings {
    /// Which network: CFRA (the preset and FR layout below say which), GR-ConvNet (`channel_size`,
    /// `dropout`), GG-CNN or GG-CNN2 (an `input_size` their layers close on).
    pub arch: Arch,
    pub preset: String,
    pub input_size: Option<usize>,
    pub input: Input,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub seed: u64,
    pub cosine: bool,
    pub augment: bool,
    /// The reference scripts' epoch of N batches (`train::epoch_plan`); none: one pass.
    pub batches_per_epoch: Option<usize>,
    /// The FR layout (default: the preset's, the paper's Eq. 5).
    pub fr_layout: Option<FrLayout>,
    /// GR-ConvNet's channel size and the probability of its dropout before the heads (its authors'
    /// defaults, 32 and 0.1); CFRA has neither.
    pub channel_size: usize,
    pub dropout: f64,
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            arch: Arch::Cfra,
            preset: "paper".into(),
            input_size: None,
            input: Input::Rgb,
            epochs: 50,
            batch: 8,
            lr: 1e-4,
            seed: 0,
            cosine: false,
            augment: true,
            batches_per_epoch: None,
            fr_layout: None,
            channel_size: grconvnet::DEFAULT_CHANNEL_SIZE,
            dropout: grconvnet::DEFAULT_DROPOUT,
        }
    }
}

impl TrainSettings {
    /// The network these settings train: the preset, with the input size and the FR layout where given.
    pub fn network(&self) -> std::result::Result<CfraSettings, String> {
        let mut config = CfraSettings::preset(&self.preset)?;
        if let Some(s) = self.input_size {
            crate::limits::check_input_size(s, "`input_size`").map_err(|e| e.to_string())?;
            config.input_size = s;
        }
        if let Some(fr) = self.fr_layout {
            config.fr = fr;
        }
        Ok(config)
    }

    /// Checks every setting against its limit (`crate::limits`), naming the setting: a configuration
    /// asking for 10^12 epochs is refused before anything runs.
    pub fn check(&self) -> std::result::Result<(), String> {
        use crate::limits::{MAX_BATCH, MAX_BATCHES_PER_EPOCH, MAX_EPOCHS};
        let counts = [
            ("epochs", self.epochs, 1, MAX_EPOCHS),
            ("batch", self.batch, 1, MAX_BATCH),
            (
                "batches_per_epoch",
                self.batches_per_epoch.unwrap_or(2),
                2,
                MAX_BATCHES_PER_EPOCH,
            ),
        ];
        for (name, value, low, high) in counts {
            if !(low..=high).contains(&value) {
                return Err(format!("`{name}` is {value}: must be in {low}..={high}"));
            }
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(format!("`lr` is {}: must be a positive number", self.lr));
        }
        self.network_settings(Variant::Full).map(|_| ())
    }

    /// What the sidecar records of the network these settings train (CFRA's `variant` as given).
    pub fn network_settings(
        &self,
        variant: Variant,
    ) -> std::result::Result<NetworkSettings, String> {
        let grconvnet = self.arch == Arch::GrConvNet;
        if grconvnet && !(1..=crate::limits::MAX_CHANNELS).contains(&self.channel_size) {
            return Err(format!(
                "`channel_size` is {}: must be in 1..={}",
                self.channel_size,
                crate::limits::MAX_CHANNELS
            ));
        }
        if grconvnet && !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("`dropout` is {}: must be in [0, 1)", self.dropout));
        }
        let config = self.network()?;
        check_input_size(self.arch, config.input_size).map_err(|e| format!("`input_size`: {e}"))?;
        Ok(NetworkSettings {
            arch: self.arch,
            config,
            variant,
            input: self.input,
            channel_size: grconvnet.then_some(self.channel_size),
            dropout: grconvnet.then_some(self.dropout),
        })
    }
}

/// What decides a training's trajectory besides the weights: the run's settings as given (the same
/// shape as the flags and the TOML) and fingerprints of the data it ran on. `--resume` refuses to
/// continue a run when any of it differs (epochs may grow under a constant learning rate; see `train`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub settings: TrainSettings,
    /// Fingerprint of the fold's sample ids (train, val, test, in order).
    pub fold_ids: String,
    /// Fingerprint of the annotation contents of the dataset's samples.
    pub annotations: String,
}

impl RunRecord {
    /// The record a sidecar holds, or none where it holds none or one of another shape (written by an
    /// older cfra, whose record held a subset of the settings): such a checkpoint still loads for
    /// evaluation, but cannot be resumed.
    pub fn of(sidecar: &Sidecar) -> Option<RunRecord> {
        Self::read(sidecar.run.as_ref()?)
    }

    fn read(value: &serde_json::Value) -> Option<RunRecord> {
        serde_json::from_value(value.clone()).ok()
    }

    /// The record as a sidecar keeps it.
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a run record serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_record_round_trips_and_an_older_shape_reads_as_none() {
        let record = RunRecord {
            settings: TrainSettings {
                preset: "tiny".into(),
                epochs: 7,
                ..TrainSettings::default()
            },
            fold_ids: "f".into(),
            annotations: "a".into(),
        };
        let text = serde_json::to_string(&record.to_value()).unwrap();
        let back: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(RunRecord::read(&back), Some(record));
        // The record of cfra builds before the settings had one shape: a subset, flat.
        let old = serde_json::json!({"epochs": 7, "batch": 8, "lr": 1e-4, "cosine": false,
            "augment": true, "fold_ids": "f", "annotations": "a"});
        assert_eq!(RunRecord::read(&old), None);
    }
}
