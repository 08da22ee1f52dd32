//! The reproduction's figures: each tabled split's training curves and sample panels (its first test
//! images, the `best` checkpoint's grasp and Q map under the compat view), and one comparison a dataset
//! of every network trained on it. They are drawn from finished stages' run folders.

use super::stages::{load_checkpoint, Evaluated};
use crate::dataset::split::Split;
use crate::dataset::Dataset;
use crate::model::Arch;
use crate::train;
use crate::{Protocol, Result};
use candle_core::Device;
use std::path::{Path, PathBuf};

/// The test images the figures show: the first `panels` of fold 0's test set.
fn panel_ids(split: &Split, panels: usize) -> Result<Vec<String>> {
    Ok(split.fold(0)?.test.iter().take(panels).cloned().collect())
}

/// A run's `best` checkpoint on the samples `ids` (compat view, its best grasp).
fn test_views(
    e: &Evaluated,
    dataset: &Dataset,
    ids: &[String],
    device: &Device,
) -> Result<Vec<crate::visualize::ImageView>> {
    let samples = crate::predictor::pick(dataset, ids)?;
    let net = load_checkpoint(&e.run, "best", device)?;
    let net = net.as_ref();
    crate::visualize::sources::from_model(dataset, &samples, net, Protocol::Compat, 1, device)
}

/// The comparison figure (Figures 6 and 8): each network's best grasp and Q map on the first test
/// images of a split, one row pair a network.
pub fn comparison_figure(
    networks: &[(Arch, Evaluated)],
    dataset: &Dataset,
    split: &Split,
    panels: usize,
    dir: &Path,
    label: &str,
    device: &Device,
) -> Result<Option<(String, PathBuf)>> {
    let ids = panel_ids(split, panels)?;
    if ids.is_empty() || networks.len() < 2 {
        return Ok(None);
    }
    let models = networks
        .iter()
        .map(|(arch, e)| {
            Ok((
                arch.title().to_string(),
                test_views(e, dataset, &ids, device)?,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let path = dir.join(format!("{label}-compare.png"));
    crate::visualize::save_png(&path, &crate::visualize::comparison(&models))?;
    let names: Vec<&str> = networks.iter().map(|(a, _)| a.title()).collect();
    let caption = format!(
        "{label}: {} on the same test images (compat view)",
        names.join(", ")
    );
    Ok(Some((caption, path)))
}

/// The sample panels (first test images, compat view) and the training curves of a run.
pub fn figures(
    e: &Evaluated,
    dataset: &Dataset,
    split: &Split,
    panels: usize,
    dir: &Path,
    label: &str,
    device: &Device,
) -> Result<Vec<(String, PathBuf)>> {
    use crate::visualize;
    let mut out = Vec::new();
    let curves = dir.join(format!("{label}-curves.png"));
    let log = train::read_log(&e.run.join("log.csv"))?;
    visualize::save_png(&curves, &visualize::curves(&log))?;
    out.push((format!("{label}: training curves"), curves));
    let ids = panel_ids(split, panels)?;
    if ids.is_empty() {
        return Ok(out);
    }
    let views = test_views(e, dataset, &ids, device)?;
    let grid = dir.join(format!("{label}-panels.png"));
    visualize::save_png(&grid, &visualize::grid(&views))?;
    out.push((
        format!("{label}: test images (compat view, best checkpoint)"),
        grid,
    ));
    Ok(out)
}
