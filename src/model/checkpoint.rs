//! Checkpoints: the weights as safetensors (keys = the `vb.pp` paths, so PyTorch reads them with
//! `safetensors.torch.load_file`), the optimiser moments in a second safetensors file, and a JSON sidecar
//! with everything needed to rebuild the network and judge it. Every file is written to a temporary name
//! and renamed, so an interrupted write leaves the previous checkpoint whole.

use super::{Config, Input, Variant};
use crate::{Error, Result};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The JSON beside a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Sidecar {
    pub config: Config,
    pub variant: Variant,
    pub input: Input,
    pub protocol: crate::Protocol,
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
    pub train_loss: f64,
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
    let tmp = path.with_extension("safetensors.tmp");
    candle_core::safetensors::save(tensors, &tmp)
        .map_err(|e| Error::format(&tmp, e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// The weights of a var map by name.
pub fn weights(varmap: &VarMap) -> HashMap<String, Tensor> {
    let data = varmap.data().lock().expect("var map lock");
    data.iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect()
}

/// Writes weights, optimiser state and sidecar (the sidecar last: it marks the checkpoint complete).
pub fn save(
    dir: &Path,
    stem: &str,
    varmap: &VarMap,
    optimiser: &HashMap<String, Tensor>,
    sidecar: &Sidecar,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let (w, o, j) = paths(dir, stem);
    save_tensors(&w, &weights(varmap))?;
    save_tensors(&o, optimiser)?;
    let text = serde_json::to_string_pretty(sidecar).expect("sidecar serialises");
    crate::error::write_atomic(&j, text.as_bytes())
}

/// Reads a sidecar.
pub fn read_sidecar(path: &Path) -> Result<Sidecar> {
    let bytes = crate::error::read_file(path)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::parse(path, e.line(), e.to_string()))
}

/// Loads tensors from a safetensors file.
pub fn load_tensors(path: &Path, device: &Device) -> Result<HashMap<String, Tensor>> {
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

/// Loads a network for inference from `--model`.
pub fn load_model(model: &Path, device: &Device) -> Result<(super::Cfra, Sidecar)> {
    let (weights_path, sidecar_path) = resolve(model)?;
    let sidecar = read_sidecar(&sidecar_path)?;
    let (net, varmap) =
        super::cfra::build(&sidecar.config, sidecar.variant, sidecar.input, 0, device)?;
    load_into(&varmap, &weights_path, device)?;
    Ok((net, sidecar))
}
