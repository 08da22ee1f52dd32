//! Checkpoints: the weights as safetensors (keys = the `vb.pp` paths, so PyTorch reads them with
//! `safetensors.torch.load_file`), the optimiser moments in a second safetensors file, and a JSON sidecar
//! with everything needed to rebuild the network and judge it.
//!
//! The three files are one unit on disk, whatever instant a run is killed at. A checkpoint `stem` is
//! first written whole into a staging folder `.<stem>.next/` beside it (each file fsynced, the sidecar
//! last, then the folder), which makes the new checkpoint *committed*; its files are then renamed into
//! place one by one, the sidecar last, and the staging folder removed. A reader ([`read_sidecar`],
//! [`load_tensors`]) takes each file from a committed staging folder when it is still there, so it sees
//! either the old checkpoint (staging not committed) or the new one (committed, wherever its files are
//! at that moment), never a mix. [`recover`] finishes an interrupted save (or drops an uncommitted
//! one) before a run resumes. The layout of a settled run is the plain `stem.safetensors`,
//! `stem.optim.safetensors`, `stem.json` that the PyTorch twin reads.

use crate::model::{CfraSettings, GraspNet, NetworkSettings};
use crate::{Error, Result};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The JSON beside a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Sidecar {
    /// The network (`arch`, `config`, `variant`, `input`, `channel_size`, `dropout` at the top level).
    #[serde(flatten)]
    pub network: NetworkSettings,
    pub protocol: crate::protocol::Protocol,
    /// Fingerprint of the split's dataset.
    pub split_dataset: String,
    pub fold: usize,
    /// Epochs finished.
    pub epoch: usize,
    pub optimiser_step: u64,
    pub seed: u64,
    /// Validation accuracy of this checkpoint's epoch, and on what it was measured.
    pub val_accuracy: Option<f64>,
    pub val_set: String,
    pub best_epoch: usize,
    pub best_val_accuracy: Option<f64>,
    /// The last epoch's mean loss (none for weights saved from PyTorch, `save_weights`).
    #[serde(default)]
    pub train_loss: Option<f64>,
    /// The run's settings and data fingerprints, checked by `--resume`, kept as written: training reads
    /// it (`train::RunRecord::of`; absent, or of an older shape, in checkpoints of older cfra builds,
    /// which cannot be resumed). The loader needs none of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run: Option<serde_json::Value>,
    /// Set when the checkpoint was taken inside an epoch (Ctrl-C): how far into epoch `epoch + 1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partial: Option<Partial>,
}

impl Sidecar {
    /// The sidecar of weights no cfra run trained: the network and the protocol, no epoch, split,
    /// validation or run record.
    pub fn untrained(network: NetworkSettings, protocol: crate::protocol::Protocol) -> Sidecar {
        Sidecar {
            network,
            protocol,
            split_dataset: String::new(),
            fold: 0,
            epoch: 0,
            optimiser_step: 0,
            seed: 0,
            val_accuracy: None,
            val_set: String::new(),
            best_epoch: 0,
            best_val_accuracy: None,
            train_loss: None,
            run: None,
            partial: None,
        }
    }
}

/// How far into an epoch a checkpoint taken at Ctrl-C is: the steps done and the running loss sums
/// (total, q, cos, sin, width; each weighted by its batch's size), so the epoch resumes exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Partial {
    pub steps: usize,
    pub sums: [f64; 5],
}

/// Paths of the checkpoint named `stem` in `dir`.
pub fn paths(dir: &Path, stem: &str) -> (PathBuf, PathBuf, PathBuf) {
    (
        dir.join(format!("{stem}.safetensors")),
        dir.join(format!("{stem}.optim.safetensors")),
        dir.join(format!("{stem}.json")),
    )
}

fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    candle_core::safetensors::save(tensors, path)
        .map_err(|e| Error::format(path, e.to_string()))?;
    sync_file(path)
}

fn sync_file(path: &Path) -> Result<()> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|e| Error::io(path, e))
}

/// Makes a folder's entries (renames, removals) durable.
fn sync_dir(dir: &Path) -> Result<()> {
    match std::fs::File::open(dir).and_then(|f| f.sync_all()) {
        Ok(()) => Ok(()),
        // Some file systems refuse to fsync a directory; the renames are still atomic there.
        Err(e) if e.kind() == std::io::ErrorKind::InvalidInput => Ok(()),
        Err(e) => Err(Error::io(dir, e)),
    }
}

/// The staging folder of checkpoint `stem` in `dir`.
pub fn staging(dir: &Path, stem: &str) -> PathBuf {
    dir.join(format!(".{stem}.next"))
}

/// The file names of checkpoint `stem`, the sidecar last (the order they are written and moved in).
fn file_names(stem: &str) -> [String; 3] {
    [
        format!("{stem}.safetensors"),
        format!("{stem}.optim.safetensors"),
        format!("{stem}.json"),
    ]
}

/// Whether a staging folder holds a whole new checkpoint (its sidecar, written last, is there).
fn committed(staging: &Path, stem: &str) -> bool {
    staging.join(format!("{stem}.json")).is_file()
}

/// Finishes or drops an interrupted save of checkpoint `stem`: a committed staging folder's remaining
/// files are moved into place; an uncommitted one is removed (the previous checkpoint is whole).
pub fn recover(dir: &Path, stem: &str) -> Result<()> {
    let next = staging(dir, stem);
    if !next.is_dir() {
        return Ok(());
    }
    if committed(&next, stem) {
        for name in file_names(stem) {
            let from = next.join(&name);
            if from.is_file() {
                let to = dir.join(&name);
                std::fs::rename(&from, &to).map_err(|e| Error::io(&to, e))?;
            }
        }
        sync_dir(dir)?;
    }
    std::fs::remove_dir_all(&next).map_err(|e| Error::io(&next, e))?;
    sync_dir(dir)
}

/// Where a checkpoint file is to be read: from a committed staging folder while it still holds the
/// file, else at its place.
fn settled(path: &Path) -> PathBuf {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name().and_then(|n| n.to_str())) else {
        return path.to_path_buf();
    };
    let stem = name
        .strip_suffix(".optim.safetensors")
        .or_else(|| name.strip_suffix(".safetensors"))
        .or_else(|| name.strip_suffix(".json"))
        .unwrap_or(name);
    let next = staging(dir, stem);
    let staged = next.join(name);
    if committed(&next, stem) && staged.is_file() {
        staged
    } else {
        path.to_path_buf()
    }
}

/// The weights of a var map by name.
pub fn weights(varmap: &VarMap) -> HashMap<String, Tensor> {
    let data = varmap.data().lock().expect("var map lock");
    data.iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect()
}

/// Writes weights, optimiser state and sidecar as one unit (see the module documentation).
pub fn save(
    dir: &Path,
    stem: &str,
    varmap: &VarMap,
    optimiser: &HashMap<String, Tensor>,
    sidecar: &Sidecar,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    // A staging folder left by a killed save: finish it or drop it first, so it cannot be mistaken for
    // the checkpoint being written now.
    recover(dir, stem)?;
    let next = staging(dir, stem);
    std::fs::create_dir_all(&next).map_err(|e| Error::io(&next, e))?;
    let [w, o, j] = file_names(stem);
    save_tensors(&next.join(&w), &weights(varmap))?;
    save_tensors(&next.join(&o), optimiser)?;
    crate::files::write_json(&next.join(&j), sidecar)?;
    sync_dir(&next)?;
    // Committed: from here on the new checkpoint is the one readers see.
    recover(dir, stem)
}

/// Saves weights trained outside cfra (PyTorch's `cfra.torch.save`) as checkpoint `path`
/// (`DIR/STEM.safetensors`): `tensors` must be exactly the variables of the network `network` describes,
/// names and shapes; the sidecar records the network and `protocol`, and no epoch, validation or run.
/// Written as [`save`] writes (one unit, atomically; an empty optimiser state).
pub fn save_weights(
    path: &Path,
    network: &NetworkSettings,
    protocol: crate::protocol::Protocol,
    tensors: HashMap<String, Tensor>,
) -> Result<()> {
    let text = path.to_string_lossy();
    let stem_path = text.strip_suffix(".safetensors").ok_or_else(|| {
        Error::Invalid(format!(
            "{}: a checkpoint's name ends in .safetensors",
            path.display()
        ))
    })?;
    let stem_path = Path::new(stem_path);
    let (Some(stem), dir) = (
        stem_path.file_name().and_then(|s| s.to_str()),
        stem_path.parent(),
    ) else {
        return Err(Error::Invalid(format!("{}: no file name", path.display())));
    };
    let dir = dir
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let (_, varmap) = network.build(0, &Device::Cpu)?;
    {
        let data = varmap.data().lock().expect("var map lock");
        if let Some(extra) = tensors.keys().find(|k| !data.contains_key(*k)) {
            let arch = network.arch.title();
            return Err(Error::Invalid(format!(
                "{extra}: {arch} has no such parameter"
            )));
        }
        for (name, var) in data.iter() {
            let t = tensors
                .get(name)
                .ok_or_else(|| Error::Invalid(format!("no tensor {name:?}")))?;
            if t.dims() != var.dims() {
                let (given, wanted) = (t.dims(), var.dims());
                let m = format!("{name}: shape {given:?}, the network has {wanted:?}");
                return Err(Error::Invalid(m));
            }
            var.set(&t.to_dtype(var.dtype())?)?;
        }
    }
    let sidecar = Sidecar {
        val_set: "pytorch".into(),
        ..Sidecar::untrained(network.clone(), protocol)
    };
    save(dir, stem, &varmap, &HashMap::new(), &sidecar)
}

/// Reads a sidecar.
pub fn read_sidecar(path: &Path) -> Result<Sidecar> {
    let path = &settled(path);
    let sidecar: Sidecar = crate::files::read_json(path)?;
    check_network(&sidecar.network).map_err(|m| Error::format(path, m))?;
    Ok(sidecar)
}

/// Bounds what network settings from outside (a sidecar, Python's `cfra.torch`) may ask for: the
/// configuration as [`check_config`] bounds it, GR-ConvNet's channel size and dropout probability.
pub fn check_network(network: &NetworkSettings) -> std::result::Result<(), String> {
    check_config(&network.config)?;
    if let Some(c) = network.channel_size {
        if c == 0 || c > crate::limits::MAX_CHANNELS {
            let limit = crate::limits::MAX_CHANNELS;
            return Err(format!("channel_size is {c}: must be in 1..={limit}"));
        }
    }
    if let Some(p) = network.dropout {
        if !(0.0..1.0).contains(&p) {
            return Err(format!("dropout is {p}: must be in [0, 1)"));
        }
    }
    Ok(())
}

/// Bounds the network sizes a sidecar may ask for (a hostile file must not make the tool allocate
/// without bound): every width in `1..=MAX_CHANNELS`, the input size as `--input-size` allows.
pub fn check_config(config: &CfraSettings) -> std::result::Result<(), String> {
    use crate::limits::MAX_CHANNELS;
    for (name, value) in [
        ("stem", config.stem),
        ("cf", config.cf),
        ("mid", config.mid),
        ("memory", config.memory),
        ("decoder", config.decoder),
    ] {
        if value == 0 || value > MAX_CHANNELS {
            return Err(format!(
                "config.{name} is {value}: must be in 1..={MAX_CHANNELS}"
            ));
        }
    }
    if config.decoder < 2 {
        return Err("config.decoder must be at least 2 (the second upsampling halves it)".into());
    }
    crate::limits::check_input_size(config.input_size, "config.input_size")
        .map_err(|e| e.to_string())
}

/// Loads tensors from a safetensors file.
pub fn load_tensors(path: &Path, device: &Device) -> Result<HashMap<String, Tensor>> {
    let path = &settled(path);
    if !path.is_file() {
        return Err(Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such checkpoint file"),
        ));
    }
    candle_core::safetensors::load(path, device).map_err(|e| Error::format(path, e.to_string()))
}

/// Copies stored weights into a var map; every variable must be present with its shape.
pub fn load_into(varmap: &VarMap, path: &Path, device: &Device) -> Result<()> {
    let stored = load_tensors(path, device)?;
    let data = varmap.data().lock().expect("var map lock");
    for (name, var) in data.iter() {
        let t = stored
            .get(name)
            .ok_or_else(|| Error::format(path, format!("no tensor {name:?}")))?;
        if t.dims() != var.dims() {
            return Err(Error::format(
                path,
                format!(
                    "{name}: shape {:?}, the network has {:?}",
                    t.dims(),
                    var.dims()
                ),
            ));
        }
        var.set(&t.to_dtype(var.dtype())?)?;
    }
    Ok(())
}

/// Resolves `--model RUN_DIR|CKPT` to (weights, sidecar): a run folder means its `best` checkpoint; a
/// `.safetensors` or `.json` path means that checkpoint.
pub fn resolve(model: &Path) -> Result<(PathBuf, PathBuf)> {
    if model.is_dir() {
        let (w, _, j) = paths(model, "best");
        return Ok((w, j));
    }
    let text = model.to_string_lossy();
    let stem = text
        .strip_suffix(".safetensors")
        .or_else(|| text.strip_suffix(".json"))
        .unwrap_or(&text);
    Ok((
        PathBuf::from(format!("{stem}.safetensors")),
        PathBuf::from(format!("{stem}.json")),
    ))
}

/// Weights by name.
pub type Weights = HashMap<String, Tensor>;

/// Loads a network for inference from `--model`: the network, its weights by name and its sidecar.
pub fn load_model(model: &Path, device: &Device) -> Result<(Box<dyn GraspNet>, Weights, Sidecar)> {
    let (weights_path, sidecar_path) = resolve(model)?;
    let sidecar = read_sidecar(&sidecar_path)?;
    let (net, varmap) = sidecar.network.build(0, device)?;
    load_into(&varmap, &weights_path, device)?;
    Ok((net, weights(&varmap), sidecar))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::Init;

    /// A one-tensor var map whose values are all `value`, and a sidecar of `epoch`.
    fn state(value: f64, epoch: usize) -> (VarMap, HashMap<String, Tensor>, Sidecar) {
        let varmap = VarMap::new();
        varmap
            .get(
                (2, 2),
                "w",
                Init::Const(value),
                candle_core::DType::F32,
                &Device::Cpu,
            )
            .unwrap();
        let moments = HashMap::from([(
            "m.w".to_string(),
            Tensor::full(value as f32, (2, 2), &Device::Cpu).unwrap(),
        )]);
        let sidecar = Sidecar {
            network: NetworkSettings {
                arch: crate::model::Arch::Cfra,
                config: CfraSettings::tiny(),
                variant: crate::model::Variant::Full,
                input: crate::input::Input::Rgb,
                channel_size: None,
                dropout: None,
            },
            protocol: crate::protocol::Protocol::GrConvNet,
            split_dataset: String::new(),
            fold: 0,
            epoch,
            optimiser_step: epoch as u64,
            seed: 0,
            val_accuracy: None,
            val_set: String::new(),
            best_epoch: epoch,
            best_val_accuracy: None,
            train_loss: Some(0.0),
            run: None,
            partial: None,
        };
        (varmap, moments, sidecar)
    }

    /// (sidecar epoch, weight value, moment value) of `last` as a reader sees it.
    fn seen(dir: &Path) -> (usize, f32, f32) {
        let (w, o, j) = paths(dir, "last");
        let first = |path: &Path, key: &str| {
            load_tensors(path, &Device::Cpu).unwrap()[key]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()[0]
        };
        (
            read_sidecar(&j).unwrap().epoch,
            first(&w, "w"),
            first(&o, "m.w"),
        )
    }

    #[test]
    fn a_sidecar_reads_whatever_shape_its_run_record_has() {
        let (_, _, sidecar) = state(1.0, 3);
        let mut value = serde_json::to_value(&sidecar).unwrap();
        // The record of cfra builds before the settings had one shape: a subset, flat.
        value["run"] = serde_json::json!({"epochs": 7, "batch": 8, "lr": 1e-4, "cosine": false,
            "augment": true, "fold_ids": "f", "annotations": "a"});
        let old: Sidecar = serde_json::from_value(value.clone()).unwrap();
        assert_eq!(old.run, Some(value["run"].clone()));
        assert_eq!(old.epoch, 3);
    }

    #[test]
    fn an_interrupted_save_shows_the_old_or_the_new_checkpoint_never_a_mix() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        for epoch in [1, 2] {
            let (v, m, s) = state(epoch as f64, epoch);
            save(&dir, "last", &v, &m, &s).unwrap();
        }
        assert_eq!(seen(&dir), (2, 2.0, 2.0));
        assert!(!staging(&dir, "last").exists());

        // Epoch 3's files, as a save writes them into the staging folder.
        let scratch = tmp.path().join("scratch");
        let (v, m, s) = state(3.0, 3);
        save(&scratch, "last", &v, &m, &s).unwrap();
        let next = staging(&dir, "last");
        let [w, o, j] = file_names("last");

        // Killed while staging, before the sidecar: the old checkpoint, and recovery drops the rest.
        std::fs::create_dir_all(&next).unwrap();
        std::fs::copy(scratch.join(&w), next.join(&w)).unwrap();
        std::fs::copy(scratch.join(&o), next.join(&o)).unwrap();
        assert_eq!(seen(&dir), (2, 2.0, 2.0));
        recover(&dir, "last").unwrap();
        assert!(!next.exists());
        assert_eq!(seen(&dir), (2, 2.0, 2.0));

        // Killed after the commit, with the weights already moved: the new checkpoint, whole.
        std::fs::create_dir_all(&next).unwrap();
        for name in [&w, &o, &j] {
            std::fs::copy(scratch.join(name), next.join(name)).unwrap();
        }
        std::fs::rename(next.join(&w), dir.join(&w)).unwrap();
        assert_eq!(seen(&dir), (3, 3.0, 3.0));
        // ... and with weights and moments moved, the sidecar not yet.
        std::fs::rename(next.join(&o), dir.join(&o)).unwrap();
        assert_eq!(seen(&dir), (3, 3.0, 3.0));
        recover(&dir, "last").unwrap();
        assert!(!next.exists());
        assert_eq!(seen(&dir), (3, 3.0, 3.0));

        // Killed after the last move, before the staging folder went: nothing left to do.
        std::fs::create_dir_all(&next).unwrap();
        assert_eq!(seen(&dir), (3, 3.0, 3.0));
        let (v, m, s) = state(4.0, 4);
        save(&dir, "last", &v, &m, &s).unwrap();
        assert_eq!(seen(&dir), (4, 4.0, 4.0));
    }

    #[test]
    fn hostile_network_sizes_are_refused() {
        let mut c = CfraSettings::tiny();
        assert!(check_config(&c).is_ok());
        c.memory = usize::MAX;
        assert!(check_config(&c).unwrap_err().contains("config.memory"));
        let mut c = CfraSettings::tiny();
        c.input_size = 1 << 40;
        assert!(check_config(&c).unwrap_err().contains("config.input_size"));
    }
}
