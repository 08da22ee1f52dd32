//! The figures the CFRA paper prints (Zhu et al., "A refined robotic grasp detection network based on
//! coarse-to-fine feature and residual attention", Robotica 2024), each with the table and row it comes
//! from, and which of our measurements each one may stand beside.
//!
//! Accuracy is in percent on the rectangle metric; times are milliseconds a forward pass on an RTX 3090.
//! The paper's splits map onto ours as follows (docs/reproduction.md):
//! - its IW (image-wise) is our `image-wise`: the reference's shuffled 90/10 split;
//! - its OW ("object-wise") is the reference pipelines' object-wise split, which is file order (the last
//!   10% of the sorted samples), our `sequential`; our `object-wise` (no object in both train and test)
//!   goes beyond the paper and gets no paper value;
//! - Jacquard (Table II) reports one figure, on the reference's shuffled 90/10 split: our `image-wise`.
//!
//! Where the paper contradicts itself (docs/reproduction.md lists each case) the tables' value is used.

use crate::model::Arch;
use serde::Serialize;

/// One number the paper prints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperValue {
    /// "I", "II" or "III".
    pub table: &'static str,
    /// The row (and column) as the table labels it.
    pub row: &'static str,
    pub value: f64,
}

const fn value(table: &'static str, row: &'static str, value: f64) -> PaperValue {
    PaperValue { table, row, value }
}

/// Table I (Cornell) and II (Jacquard): the full model's accuracy beside our run on `split`.
pub fn accuracy(dataset: &str, split: &str) -> Option<PaperValue> {
    match (dataset, split) {
        ("cornell", "image-wise") => Some(value("I", "CFRA (ours), IW", 94.4)),
        ("cornell", "sequential") => Some(value("I", "CFRA (ours), OW", 98.9)),
        ("jacquard", "image-wise") => Some(value("II", "CFRA (ours)", 94.2)),
        _ => None,
    }
}

/// Tables I and II's rows for the baselines, beside our run of the same network on `split` (values as
/// the baselines issue quotes the paper's tables: GR-ConvNet 91.5 IW / 95.5 OW on Cornell, 91.8 on
/// Jacquard with RGB input; GG-CNN 73.0 / 69.0 and 84.0; the paper gives no time for them).
pub fn baseline_accuracy(arch: Arch, dataset: &str, split: &str) -> Option<PaperValue> {
    match (arch, dataset, split) {
        (Arch::GrConvNet, "cornell", "image-wise") => Some(value("I", "GR-ConvNet, IW", 91.5)),
        (Arch::GrConvNet, "cornell", "sequential") => Some(value("I", "GR-ConvNet, OW", 95.5)),
        (Arch::GrConvNet, "jacquard", "image-wise") => Some(value("II", "GR-ConvNet (RGB)", 91.8)),
        (Arch::GgCnn, "cornell", "image-wise") => Some(value("I", "GG-CNN, IW", 73.0)),
        (Arch::GgCnn, "cornell", "sequential") => Some(value("I", "GG-CNN, OW", 69.0)),
        (Arch::GgCnn, "jacquard", "image-wise") => Some(value("II", "GG-CNN", 84.0)),
        _ => None,
    }
}

/// Whether a (dataset, split) row goes beyond what the paper measured (our true object-wise split).
pub fn beyond_paper(split: &str) -> bool {
    split == "object-wise"
}

/// The full model's time a forward pass (Tables I-III).
pub const FULL_MS: PaperValue = value("III", "CFRA (full)", 26.0);

/// The split of a dataset that matches the setting of the paper's ablation: Table III's full row is the
/// OW figure on Cornell (98.9) and the Jacquard figure (94.2), and the text's Cornell drops are taken
/// from 98.9.
pub fn ablation_split(dataset: &str) -> &'static str {
    match dataset {
        "cornell" => "sequential",
        _ => "image-wise",
    }
}

/// Table III: accuracy of each variant, beside our ablation on `split` (none on another split).
pub fn ablation(dataset: &str, split: &str, variant: &str) -> Option<PaperValue> {
    if split != ablation_split(dataset) {
        return None;
    }
    match (dataset, variant) {
        ("cornell", "full") => Some(value("III", "CFRA (full), Cornell", 98.9)),
        ("jacquard", "full") => Some(value("III", "CFRA (full), Jacquard", 94.2)),
        ("cornell", "no-cf") => Some(value("III", "without CF, Cornell", 92.1)),
        ("jacquard", "no-cf") => Some(value("III", "without CF, Jacquard", 93.2)),
        ("cornell", "no-fr") => Some(value("III", "without FR, Cornell", 91.0)),
        ("jacquard", "no-fr") => Some(value("III", "without FR, Jacquard", 91.5)),
        ("cornell", "no-ra") => Some(value("III", "without RA, Cornell", 71.9)),
        ("jacquard", "no-ra") => Some(value("III", "without RA, Jacquard", 86.2)),
        _ => None,
    }
}

/// Table III: ms a forward pass of each variant; the table gives none without CF.
pub fn ablation_ms(variant: &str) -> Option<PaperValue> {
    match variant {
        "full" => Some(FULL_MS),
        "no-fr" => Some(value("III", "without FR", 25.0)),
        "no-ra" => Some(value("III", "without RA", 23.0)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ow_figure_stands_beside_the_sequential_split() {
        assert_eq!(accuracy("cornell", "sequential").unwrap().value, 98.9);
        assert_eq!(accuracy("cornell", "object-wise"), None);
        assert!(beyond_paper("object-wise"));
    }

    #[test]
    fn table_three_full_row_is_the_ow_figure() {
        // The text's Cornell drops: -6.8 (CF), -7.9 (FR), -27 (RA) from the full row.
        let full = ablation("cornell", "sequential", "full").unwrap().value;
        let drop = |v: &str| full - ablation("cornell", "sequential", v).unwrap().value;
        assert!((drop("no-cf") - 6.8).abs() < 1e-9);
        assert!((drop("no-fr") - 7.9).abs() < 1e-9);
        assert!((drop("no-ra") - 27.0).abs() < 1e-9);
        assert_eq!(ablation("cornell", "image-wise", "full"), None);
        assert_eq!(
            ablation("jacquard", "image-wise", "full").unwrap().value,
            94.2
        );
    }
}
