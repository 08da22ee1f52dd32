//! The official splits of the datasets that ship one (`cfra split --mode official`), as split files like
//! any other: fold `k` holds its train and test lists, in the dataset's order.
//!
//! - OCID-grasp: `data_split/training_K.txt` and `validation_K.txt` (lines `seq_path,img_name.png`) in the
//!   dataset's root, fold K each (`validation` is what the authors test on).
//! - Grasp-Anything: the authors' `seen.obj` and `unseen.obj` (pickled lists of ids `<scene>_<obj>`),
//!   which come with their code, not with the data: `--lists DIR` names the folder holding them. One
//!   fold: train on the seen ids, test on the unseen ones (the zero-shot reading of the lists).
//! - GraspNet-1Billion: train on scenes 0-99; three folds test on the seen (100-129), similar (130-159)
//!   and novel (160-189) scenes.
//! - VMRD: `ImageSets/Main/trainval.txt` and `test.txt`, one id a line.
//!
//! An entry of a list that the dataset does not hold is left out and counted, as the authors' loaders
//! keep only the files a list names; samples in no list are counted too. `--val-fraction` carves
//! validation samples from the end of each fold's train list as for the other modes.

use super::graspnet::scene_number;
use super::split::{fingerprint, groups_to_fold, Split, SplitMode};
use super::{Dataset, Format};
use crate::torch_file::pickle::{self, Value};
use crate::{Error, Result};
use serde::Serialize;
use std::collections::HashSet;
use std::path::Path;

/// What reading the lists counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ListCounts {
    /// Entries naming no sample of the dataset.
    pub unknown: usize,
    /// Samples that no list names.
    pub unlisted: usize,
}

/// The official split of `dataset`; `lists` is the folder of Grasp-Anything's `seen.obj` / `unseen.obj`.
pub fn official_split(
    dataset: &Dataset,
    lists: Option<&Path>,
    val_fraction: Option<f64>,
) -> Result<(Split, ListCounts)> {
    if lists.is_some() && dataset.format != Format::GraspAnything {
        return Err(Error::Invalid(format!(
            "--lists applies to grasp-anything only; {} reads its split from the dataset",
            dataset.format
        )));
    }
    let folds: Vec<(Vec<String>, Vec<String>)> = match dataset.format {
        Format::Ocid => ocid_lists(&dataset.root)?,
        Format::Vmrd => {
            let main = dataset.root.join("ImageSets").join("Main");
            vec![(
                id_lines(&main.join("trainval.txt"))?,
                id_lines(&main.join("test.txt"))?,
            )]
        }
        Format::GraspAnything => {
            let dir = lists.ok_or_else(|| {
                Error::Invalid(
                    "Grasp-Anything's official lists come with its authors' code, not the data: \
                     give --lists DIR, the folder holding seen.obj and unseen.obj \
                     (split/grasp-anything/ in andvg3/Grasp-Anything)"
                        .into(),
                )
            })?;
            vec![(
                pickled_ids(&dir.join("seen.obj"))?,
                pickled_ids(&dir.join("unseen.obj"))?,
            )]
        }
        Format::GraspNetRealsense | Format::GraspNetKinect => graspnet_folds(dataset),
        other => {
            return Err(Error::Invalid(format!(
                "{other} has no official split: use image-wise, sequential or object-wise"
            )))
        }
    };
    let mut counts = ListCounts::default();
    let mut listed = HashSet::new();
    let mut keep = |ids: Vec<String>, counts: &mut ListCounts| -> Vec<String> {
        let mut known: Vec<(usize, String)> = Vec::with_capacity(ids.len());
        for id in ids {
            match dataset.position(&id) {
                Some(i) => {
                    listed.insert(i);
                    known.push((i, id));
                }
                None => counts.unknown += 1,
            }
        }
        known.sort();
        known.dedup();
        known.into_iter().map(|(_, id)| id).collect()
    };
    let mut out = Vec::with_capacity(folds.len());
    for (train, test) in folds {
        let train = keep(train, &mut counts);
        let test = keep(test, &mut counts);
        let train = train.into_iter().map(|id| vec![id]).collect();
        out.push(groups_to_fold(train, test, val_fraction));
    }
    counts.unlisted = dataset.samples.len() - listed.len();
    let split = Split {
        dataset: fingerprint(dataset.samples.iter().map(|s| s.id.as_str())),
        mode: SplitMode::Official,
        seed: 0,
        test_fraction: 0.0,
        val_fraction,
        folds: out,
    };
    Ok((split, counts))
}

/// Non-blank lines of a text file, trimmed.
fn id_lines(path: &Path) -> Result<Vec<String>> {
    let bytes = crate::files::read_file(path)?;
    Ok(String::from_utf8_lossy(&bytes)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect())
}

/// OCID's `data_split/training_K.txt` / `validation_K.txt` pairs, K from 0 while both exist.
fn ocid_lists(root: &Path) -> Result<Vec<(Vec<String>, Vec<String>)>> {
    let dir = root.join("data_split");
    let mut folds = Vec::new();
    for k in 0.. {
        let (train, test) = (
            dir.join(format!("training_{k}.txt")),
            dir.join(format!("validation_{k}.txt")),
        );
        if !train.is_file() || !test.is_file() {
            break;
        }
        let ids = |p: &Path| -> Result<Vec<String>> {
            id_lines(p)?
                .into_iter()
                .enumerate()
                .map(|(i, line)| {
                    ocid_id(&line).ok_or_else(|| {
                        Error::parse(
                            p,
                            i + 1,
                            format!("expected seq_path,img_name.png, got {line:?}"),
                        )
                    })
                })
                .collect()
        };
        folds.push((ids(&train)?, ids(&test)?));
    }
    if folds.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no training_0.txt and validation_0.txt (OCID-grasp's official split)",
            dir.display()
        )));
    }
    Ok(folds)
}

/// The sample id an OCID split line names: `seq_path,img_name.png` is `seq_path/img_name`.
pub fn ocid_id(line: &str) -> Option<String> {
    let (sequence, image) = line.split_once(',')?;
    let image = image.trim();
    let stem = image.strip_suffix(".png").unwrap_or(image);
    (!sequence.is_empty() && !stem.is_empty()).then(|| format!("{}/{stem}", sequence.trim()))
}

/// A pickled `list[str]` (Grasp-Anything's `seen.obj`), read by the restricted pickle reader: any global
/// or persistent id is refused.
pub fn pickled_ids(path: &Path) -> Result<Vec<String>> {
    let bytes = crate::files::read_file(path)?;
    let refuse = |_: &Value| -> std::result::Result<Value, pickle::PickleError> {
        Err(pickle::PickleError {
            at: 0,
            message: "a persistent id in a list of ids".into(),
        })
    };
    let (value, _) =
        pickle::read(&bytes, 0, &refuse).map_err(|e| Error::format(path, e.to_string()))?;
    let Value::List(items) = value else {
        return Err(Error::format(path, "expected a pickled list of ids"));
    };
    items
        .into_iter()
        .map(|v| match v {
            Value::Str(s) => Ok(s),
            other => Err(Error::format(
                path,
                format!("a list entry that is not a string: {other:?}"),
            )),
        })
        .collect()
}

/// GraspNet's train scenes and its three test sets, by scene number.
fn graspnet_folds(dataset: &Dataset) -> Vec<(Vec<String>, Vec<String>)> {
    let within = |range: std::ops::RangeInclusive<u32>| -> Vec<String> {
        dataset
            .samples
            .iter()
            .filter(|s| scene_number(&s.id).is_some_and(|n| range.contains(&n)))
            .map(|s| s.id.clone())
            .collect()
    };
    let train = within(0..=99);
    [100..=129, 130..=159, 160..=189]
        .into_iter()
        .map(|test| (train.clone(), within(test)))
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn ocid_lines_name_ids() {
        assert_eq!(
            super::ocid_id("ARID20/table/top/seq08,result_2018-08-21-14-44-31.png").as_deref(),
            Some("ARID20/table/top/seq08/result_2018-08-21-14-44-31")
        );
        assert_eq!(super::ocid_id("no comma"), None);
    }
}
