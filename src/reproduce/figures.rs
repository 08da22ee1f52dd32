//! The reproduction's figures: each tabled split's training curves and sample panels (its first test
//! images, the `best` checkpoint's grasp and Q map under the compat view), and one comparison a dataset
//! of every network trained on it. They are drawn from finished trainings' run folders.

use super::runs::load_checkpoint;
use crate::dataset::split::Split;
use crate::dataset::Dataset;
use crate::model::Arch;
use crate::protocol::Protocol;
use crate::visualize::{self, ImageView};
use crate::{train, Result};
use candle_core::Device;
use std::path::{Path, PathBuf};

/// The figures of one split: where they are drawn from and to.
pub struct Figures<'a> {
    pub dataset: &'a Dataset,
    pub split: &'a Split,
    /// Test images a figure shows (the first of fold 0's test set).
    pub panels: usize,
    pub dir: &'a Path,
    /// The start of every file name (`cornell-image-wise`).
    pub label: &'a str,
    pub device: &'a Device,
}

impl Figures<'_> {
    /// The test images the figures show: the first `panels` of fold 0's test set.
    fn panel_ids(&self) -> Result<Vec<String>> {
        let test = &self.split.fold(0)?.test;
        Ok(test.iter().take(self.panels).cloned().collect())
    }

    /// A run's `best` checkpoint on the samples `ids` (compat view, its best grasp).
    fn test_views(&self, run: &Path, ids: &[String]) -> Result<Vec<ImageView>> {
        let samples = crate::predictor::pick(self.dataset, ids)?;
        let net = load_checkpoint(run, "best", self.device)?;
        let (dataset, device) = (self.dataset, self.device);
        visualize::sources::from_model(
            dataset,
            &samples,
            net.as_ref(),
            Protocol::GrConvNet,
            1,
            device,
        )
    }

    /// The comparison figure (Figures 6 and 8): each network's best grasp and Q map on the first test
    /// images of the split, one row pair a network (none for fewer than two networks or no test image).
    pub fn comparison(&self, networks: &[(Arch, PathBuf)]) -> Result<Option<(String, PathBuf)>> {
        let ids = self.panel_ids()?;
        if ids.is_empty() || networks.len() < 2 {
            return Ok(None);
        }
        let models = networks
            .iter()
            .map(|(arch, run)| Ok((arch.title().to_string(), self.test_views(run, &ids)?)))
            .collect::<Result<Vec<_>>>()?;
        let label = self.label;
        let path = self.dir.join(format!("{label}-compare.png"));
        visualize::save_png(&path, &visualize::comparison(&models))?;
        let names: Vec<&str> = networks.iter().map(|(a, _)| a.title()).collect();
        let caption = format!(
            "{label}: {} on the same test images (compat view)",
            names.join(", ")
        );
        Ok(Some((caption, path)))
    }

    /// The training curves of a run and its sample panels (first test images, compat view).
    pub fn of_run(&self, run: &Path) -> Result<Vec<(String, PathBuf)>> {
        let label = self.label;
        let mut out = Vec::new();
        let curves = self.dir.join(format!("{label}-curves.png"));
        let log = train::read_log(&run.join("log.csv"))?;
        visualize::save_png(&curves, &visualize::curves(&log))?;
        out.push((format!("{label}: training curves"), curves));
        let ids = self.panel_ids()?;
        if ids.is_empty() {
            return Ok(out);
        }
        let views = self.test_views(run, &ids)?;
        let grid = self.dir.join(format!("{label}-panels.png"));
        visualize::save_png(&grid, &visualize::grid(&views))?;
        out.push((
            format!("{label}: test images (compat view, best checkpoint)"),
            grid,
        ));
        Ok(out)
    }
}
