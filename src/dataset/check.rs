//! `cfra dataset check`: read every file of a dataset and account for what is wrong.
//!
//! Annotations are read as for scoring; then every sample's images are decoded (RGB, depth, and for
//! Jacquard the stereo depth and mask; for Cornell the point cloud when there is one). A missing or
//! unreadable file is a problem of that sample, which still counts. A point cloud with many bad lines
//! reports its first few and a count, so one broken file cannot flood the report.

use super::layout::FileKind;
use super::{images, pcd, Dataset, Format, Problem, Sample};
use crate::progress::Progress;
use rayon::prelude::*;
use serde::Serialize;

/// At most this many problems are listed per point cloud; the rest are counted in one line.
const MAX_PROBLEMS_PER_FILE: usize = 10;

#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    pub root: String,
    pub format: Format,
    pub samples: usize,
    pub positive: usize,
    pub negative: usize,
    /// Rectangles dropped as unreadable.
    pub skipped: usize,
    /// Samples without any readable positive rectangle.
    pub without_positives: usize,
    /// Distinct object ids, where the layout gives them.
    pub objects: Option<usize>,
    pub images_read: usize,
    pub problems: Vec<Problem>,
    /// What the layout noted of the tree (its edition, files the authors' loader would miss).
    pub notes: Vec<String>,
}

/// Checks every sample's files.
pub fn check(dataset: &Dataset, progress: &dyn Progress) -> CheckReport {
    progress.start("check", dataset.samples.len() as u64);
    let per_sample: Vec<(usize, Vec<Problem>)> = dataset
        .samples
        .par_iter()
        .map(|s| {
            let r = check_sample(dataset.format, s);
            progress.advance(1);
            r
        })
        .collect();
    progress.finish();
    let (positive, negative) = dataset.rect_counts();
    let mut problems = dataset.problems.clone();
    let mut images_read = 0;
    for (n, p) in per_sample {
        images_read += n;
        problems.extend(p);
    }
    let objects: std::collections::BTreeSet<&str> = dataset
        .samples
        .iter()
        .filter_map(|s| s.object.as_deref())
        .collect();
    CheckReport {
        root: dataset.root.display().to_string(),
        notes: dataset.notes.clone(),
        format: dataset.format,
        samples: dataset.samples.len(),
        positive,
        negative,
        skipped: dataset.skipped,
        without_positives: dataset
            .samples
            .iter()
            .filter(|s| s.positives.is_empty())
            .count(),
        objects: (!objects.is_empty()).then_some(objects.len()),
        images_read,
        problems,
    }
}

fn check_sample(format: Format, s: &Sample) -> (usize, Vec<Problem>) {
    let mut problems = Vec::new();
    let mut read = 0;
    let mut need = |path: &Option<std::path::PathBuf>,
                    what: &str,
                    expected: String,
                    load: &dyn Fn(&std::path::Path) -> crate::Result<()>| {
        match path {
            None => problems.push(Problem::file(
                &s.annotation,
                format!("{} has no {what} ({expected})", s.id),
            )),
            Some(p) => match load(p) {
                Ok(()) => read += 1,
                Err(e) => problems.push(Problem::from_error(p, &e)),
            },
        }
    };
    for r in format.layout().required(s) {
        let load = |p: &std::path::Path| match r.kind {
            FileKind::Rgb => images::read_rgb(p).map(drop),
            FileKind::Depth => images::read_depth(p).map(drop),
            FileKind::Mask => images::read_gray_png(p).map(drop),
        };
        need(&r.path, r.what, r.expected, &load);
    }
    if let Some(cloud) = &s.point_cloud {
        match pcd::cloud_depth(cloud, pcd::CORNELL_WIDTH, pcd::CORNELL_HEIGHT) {
            Ok(c) => {
                read += 1;
                let extra = c.problems.len().saturating_sub(MAX_PROBLEMS_PER_FILE);
                problems.extend(c.problems.into_iter().take(MAX_PROBLEMS_PER_FILE));
                if extra > 0 {
                    problems.push(Problem::file(
                        cloud,
                        format!("{extra} more bad point lines not listed"),
                    ));
                }
            }
            Err(e) => problems.push(Problem::from_error(cloud, &e)),
        }
    }
    (read, problems)
}
