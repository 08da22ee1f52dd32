//! Train / validation / test splits: the reference's image-wise and "object-wise" (file order) splits,
//! exactly, and a true object-wise split.
//!
//! - `image-wise`, one fold, is the reference split: indices 0..n of the sorted samples shuffled with
//!   numpy's legacy `np.random.seed(S); np.random.shuffle(indices)` (MT19937 seeded by `init_genrand`,
//!   Fisher-Yates from the end with the legacy masked-rejection bounded draw), train = the first
//!   floor((1 - test_fraction) n). With K > 1 folds the shuffled order is cut into K near-equal blocks and
//!   fold f tests on block f.
//! - `sequential` is what the reference calls object-wise: no shuffle; fold 0 tests on the last
//!   n - floor((1 - test_fraction) n) samples of the sorted list, and fold f on the block f blocks before
//!   that, wrapping around. It is file order, not object identity.
//! - `object-wise` groups samples by object id; the sorted object ids are shuffled the same way, and with
//!   one fold the first ceil(test_fraction x objects) objects are the test set, with K folds the objects are
//!   cut into K blocks. No object is on both sides.
//! - `val`, when a validation fraction is given, is carved from the end of each fold's train list (by
//!   object for object-wise splits), so it never meets the test set; strict training selects epochs on it.
//!
//! The split file names its dataset by a fingerprint: FNV-1a (64-bit) of the sample ids joined by newlines,
//! so a split made for one dataset is refused on another.

use super::Dataset;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// numpy's MT19937 as the legacy `RandomState` uses it.
pub struct Mt19937 {
    state: [u32; 624],
    index: usize,
}

impl Mt19937 {
    /// `np.random.seed(seed)` for an integer seed: `init_genrand`.
    pub fn new(seed: u32) -> Self {
        let mut state = [0u32; 624];
        state[0] = seed;
        for i in 1..624 {
            state[i] = 1812433253u32
                .wrapping_mul(state[i - 1] ^ (state[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        Mt19937 { state, index: 624 }
    }

    pub fn next_u32(&mut self) -> u32 {
        if self.index >= 624 {
            for i in 0..624 {
                let y = (self.state[i] & 0x8000_0000) | (self.state[(i + 1) % 624] & 0x7fff_ffff);
                let mut v = self.state[(i + 397) % 624] ^ (y >> 1);
                if y & 1 == 1 {
                    v ^= 0x9908_b0df;
                }
                self.state[i] = v;
            }
            self.index = 0;
        }
        let mut y = self.state[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// numpy's legacy `random_interval(max)`: a uniform integer in [0, max] by masked rejection.
    pub fn interval(&mut self, max: u32) -> u32 {
        if max == 0 {
            return 0;
        }
        let mut mask = max;
        mask |= mask >> 1;
        mask |= mask >> 2;
        mask |= mask >> 4;
        mask |= mask >> 8;
        mask |= mask >> 16;
        loop {
            let v = self.next_u32() & mask;
            if v <= max {
                return v;
            }
        }
    }

    /// `np.random.shuffle(list)` on the legacy generator.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.interval(i as u32) as usize;
            items.swap(i, j);
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SplitMode {
    ImageWise,
    Sequential,
    ObjectWise,
    /// The dataset's own lists (`dataset/official.rs`).
    Official,
}

impl std::str::FromStr for SplitMode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "image-wise" => Ok(SplitMode::ImageWise),
            "sequential" => Ok(SplitMode::Sequential),
            "object-wise" => Ok(SplitMode::ObjectWise),
            "official" => Ok(SplitMode::Official),
            other => Err(format!(
                "unknown split mode {other:?}: expected image-wise, sequential, object-wise or official"
            )),
        }
    }
}

/// What to split and how.
#[derive(Debug, Clone)]
pub struct SplitSettings {
    pub mode: SplitMode,
    pub folds: usize,
    pub seed: u32,
    pub test_fraction: f64,
    pub val_fraction: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fold {
    pub train: Vec<String>,
    pub val: Vec<String>,
    pub test: Vec<String>,
}

/// A split file's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    pub dataset: String,
    pub mode: SplitMode,
    pub seed: u32,
    pub test_fraction: f64,
    pub val_fraction: Option<f64>,
    pub folds: Vec<Fold>,
}

/// FNV-1a of the ids joined by newlines, as 16 hex digits.
pub fn fingerprint<'a>(ids: impl IntoIterator<Item = &'a str>) -> String {
    use super::listing::{fnv, FNV_START};
    let mut h = FNV_START;
    for (k, id) in ids.into_iter().enumerate() {
        if k > 0 {
            h = fnv(h, b"\n");
        }
        h = fnv(h, id.as_bytes());
    }
    format!("{h:016x}")
}

/// The reference image-wise order: indices 0..n shuffled with numpy's legacy generator.
pub fn shuffled_indices(n: usize, seed: u32) -> Vec<usize> {
    let mut indices: Vec<usize> = (0..n).collect();
    Mt19937::new(seed).shuffle(&mut indices);
    indices
}

/// Cuts 0..n into k near-equal contiguous blocks (the first n % k blocks one longer).
fn blocks(n: usize, k: usize) -> Vec<std::ops::Range<usize>> {
    let (base, extra) = (n / k, n % k);
    let mut start = 0;
    (0..k)
        .map(|b| {
            let len = base + usize::from(b < extra);
            let r = start..start + len;
            start += len;
            r
        })
        .collect()
}

/// The samples grouped by object, in object-id order: each sample's own object id, else the one
/// `objects` maps it to; every sample must have one, and there must be two objects or more.
fn object_groups(
    dataset: &Dataset,
    objects: Option<&BTreeMap<String, String>>,
) -> Result<Vec<Vec<String>>> {
    let mut by_object: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut unmapped = Vec::new();
    for s in &dataset.samples {
        match s
            .object
            .clone()
            .or_else(|| objects.and_then(|m| m.get(&s.id).cloned()))
        {
            Some(o) => by_object.entry(o).or_default().push(s.id.clone()),
            None => unmapped.push(s.id.as_str()),
        }
    }
    if by_object.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no object ids: this layout has none, so give an `objects` CSV (image,object) \
             or put objects.csv or z.txt in the dataset folder",
            dataset.root.display()
        )));
    }
    if !unmapped.is_empty() {
        return Err(Error::Invalid(format!(
            "{} sample(s) have no object id in the mapping: {}",
            unmapped.len(),
            unmapped
                .iter()
                .take(10)
                .copied()
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let order: Vec<Vec<String>> = by_object.into_values().collect();
    if order.len() < 2 {
        return Err(Error::Invalid(
            "a single object: too few to split by object".into(),
        ));
    }
    Ok(order)
}

/// Makes the split. `objects` maps sample id -> object id (object-wise only).
pub fn make_split(
    dataset: &Dataset,
    objects: Option<&BTreeMap<String, String>>,
    cfg: &SplitSettings,
) -> Result<Split> {
    let ids: Vec<&str> = dataset.samples.iter().map(|s| s.id.as_str()).collect();
    let n = ids.len();
    if n < 2 {
        return Err(Error::Invalid(format!("{n} sample(s): too few to split")));
    }
    if cfg.folds == 0 || cfg.folds > crate::limits::MAX_FOLDS.min(n) {
        return Err(Error::Invalid(format!(
            "`folds` {}: must be in 1..={} (at most {} and at most the {n} samples)",
            cfg.folds,
            crate::limits::MAX_FOLDS.min(n),
            crate::limits::MAX_FOLDS
        )));
    }
    if !(0.0..1.0).contains(&cfg.test_fraction) {
        return Err(Error::Invalid("`test_fraction` must be in [0, 1)".into()));
    }
    let train_len = ((1.0 - cfg.test_fraction) * n as f64).floor() as usize;
    let name = |i: &usize| ids[*i].to_string();
    let mut folds = Vec::with_capacity(cfg.folds);
    match cfg.mode {
        SplitMode::Official => {
            return Err(Error::Invalid(
                "an official split is read from the dataset's lists (official::official_split), \
                 not made"
                    .into(),
            ))
        }
        SplitMode::ImageWise => {
            let order = shuffled_indices(n, cfg.seed);
            if cfg.folds == 1 {
                folds.push(groups_to_fold(
                    order[..train_len].iter().map(|i| vec![name(i)]).collect(),
                    order[train_len..].iter().map(name).collect(),
                    cfg.val_fraction,
                ));
            } else {
                for block in blocks(n, cfg.folds) {
                    let train = order[..block.start].iter().chain(&order[block.end..]);
                    folds.push(groups_to_fold(
                        train.map(|i| vec![name(i)]).collect(),
                        order[block].iter().map(name).collect(),
                        cfg.val_fraction,
                    ));
                }
            }
        }
        SplitMode::Sequential => {
            let test_len = n - train_len;
            for f in 0..cfg.folds {
                // Fold f tests on the block ending f blocks before the end, wrapping around.
                let end = (n - (f * test_len) % n) % n;
                let end = if end == 0 { n } else { end };
                let test: Vec<usize> = (0..test_len)
                    .map(|k| (end + n - test_len + k) % n)
                    .collect();
                let train: Vec<usize> = (0..n).filter(|i| !test.contains(i)).collect();
                folds.push(groups_to_fold(
                    train.iter().map(|i| vec![name(i)]).collect(),
                    test.iter().map(name).collect(),
                    cfg.val_fraction,
                ));
            }
        }
        SplitMode::ObjectWise => {
            let mut order = object_groups(dataset, objects)?;
            Mt19937::new(cfg.seed).shuffle(&mut order);
            let m = order.len();
            let cuts: Vec<std::ops::Range<usize>> = if cfg.folds == 1 {
                let test = ((cfg.test_fraction * m as f64).ceil() as usize).clamp(1, m - 1);
                std::iter::once(0..test).collect()
            } else {
                blocks(m, cfg.folds)
            };
            for block in cuts {
                let train = order[..block.start]
                    .iter()
                    .chain(&order[block.end..])
                    .cloned()
                    .collect();
                let test = order[block].iter().flatten().cloned().collect();
                folds.push(groups_to_fold(train, test, cfg.val_fraction));
            }
        }
    }
    Ok(Split {
        dataset: fingerprint(ids.iter().copied()),
        mode: cfg.mode,
        seed: cfg.seed,
        test_fraction: cfg.test_fraction,
        val_fraction: cfg.val_fraction,
        folds,
    })
}

/// A fold from its train groups (one sample each, or one object's samples) and test ids; the last
/// ceil(val_fraction x groups) train groups become the validation set.
pub(super) fn groups_to_fold(
    train: Vec<Vec<String>>,
    test: Vec<String>,
    val_fraction: Option<f64>,
) -> Fold {
    let val_groups = match val_fraction {
        Some(v) if v > 0.0 && train.len() > 1 => {
            ((v * train.len() as f64).ceil() as usize).min(train.len() - 1)
        }
        _ => 0,
    };
    let cut = train.len() - val_groups;
    Fold {
        train: train[..cut].iter().flatten().cloned().collect(),
        val: train[cut..].iter().flatten().cloned().collect(),
        test,
    }
}

impl Split {
    /// Reads a split file.
    pub fn read(path: &Path) -> Result<Split> {
        crate::files::read_json(path)
    }

    /// Writes the split file atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::files::write_json(path, self)
    }

    /// Refuses a split made for another dataset.
    pub fn check_dataset(&self, dataset: &Dataset) -> Result<()> {
        let fp = fingerprint(dataset.samples.iter().map(|s| s.id.as_str()));
        if fp != self.dataset {
            return Err(Error::Invalid(format!(
                "the split was made for dataset {} but {} is {fp} (other samples)",
                self.dataset,
                dataset.root.display()
            )));
        }
        Ok(())
    }

    pub fn fold(&self, f: usize) -> Result<&Fold> {
        self.folds.get(f).ok_or_else(|| {
            Error::Invalid(format!(
                "fold {f} does not exist: the split has {} fold(s)",
                self.folds.len()
            ))
        })
    }
}

/// The split `cfra split` makes: object-wise splits read their object ids from `objects` (an
/// `image,object` CSV) or, where none is given, from the dataset's `objects.csv` or `z.txt`.
pub fn split_dataset(
    dataset: &Dataset,
    objects: Option<&Path>,
    cfg: &SplitSettings,
) -> Result<Split> {
    let map = if cfg.mode == SplitMode::ObjectWise {
        find_object_map(dataset, objects)?
    } else {
        None
    };
    make_split(dataset, map.as_ref(), cfg)
}

/// Reads an `image,object` CSV (header optional).
pub fn read_object_map(path: &Path) -> Result<BTreeMap<String, String>> {
    let text = String::from_utf8_lossy(&crate::files::read_file(path)?).into_owned();
    let mut map = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.starts_with("image")) {
            continue;
        }
        let mut parts = line.splitn(2, ',');
        match (parts.next(), parts.next()) {
            (Some(img), Some(obj)) if !img.trim().is_empty() && !obj.trim().is_empty() => {
                map.insert(img.trim().to_string(), obj.trim().to_string());
            }
            _ => {
                return Err(Error::parse(
                    path,
                    i + 1,
                    format!("expected image,object, got {line:?}"),
                ))
            }
        }
    }
    Ok(map)
}

/// Reads Cornell's `z.txt`: lines `<image number> <object id> ...`; image 100 is sample `pcd0100`. The
/// file's remaining columns are ignored. (The file itself was not available to check this layout
/// against; the two leading columns are what the dataset's documentation describes.)
pub fn read_cornell_z(path: &Path) -> Result<BTreeMap<String, String>> {
    let text = String::from_utf8_lossy(&crate::files::read_file(path)?).into_owned();
    let mut map = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let mut parts = line.split_whitespace();
        let (Some(image), Some(object)) = (parts.next(), parts.next()) else {
            if line.trim().is_empty() {
                continue;
            }
            return Err(Error::parse(
                path,
                i + 1,
                format!("expected <image> <object>, got {line:?}"),
            ));
        };
        let number: u32 = image.parse().map_err(|_| {
            Error::parse(
                path,
                i + 1,
                format!("image number {image:?} is not a number"),
            )
        })?;
        map.insert(format!("pcd{number:04}"), object.to_string());
    }
    Ok(map)
}

/// The object mapping to use: the given CSV, else `objects.csv` or `z.txt` in the dataset folder.
pub fn find_object_map(
    dataset: &Dataset,
    given: Option<&Path>,
) -> Result<Option<BTreeMap<String, String>>> {
    if let Some(p) = given {
        return read_object_map(p).map(Some);
    }
    let csv = dataset.root.join("objects.csv");
    if csv.is_file() {
        return read_object_map(&csv).map(Some);
    }
    let z = dataset.root.join("z.txt");
    if z.is_file() {
        return read_cornell_z(&z).map(Some);
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mt19937_matches_the_reference_generator() {
        // init_genrand(5489) is the reference implementation's default; its first output is 3499211612.
        let mut mt = Mt19937::new(5489);
        assert_eq!(mt.next_u32(), 3499211612);
    }

    #[test]
    fn blocks_partition() {
        let b = blocks(10, 3);
        assert_eq!(b, vec![0..4, 4..7, 7..10]);
    }

    #[test]
    fn fingerprint_depends_on_order_and_content() {
        assert_ne!(fingerprint(["a", "b"]), fingerprint(["b", "a"]));
        assert_ne!(fingerprint(["ab"]), fingerprint(["a", "b"]));
        assert_eq!(fingerprint(["a", "b"]).len(), 16);
    }
}
