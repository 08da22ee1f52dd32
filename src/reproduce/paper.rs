//! The figures the CFRA paper reports (Zhu et al., Robotica 2024), as restated in the project's
//! PROTOCOL.md ("CFRA paper settings"): accuracy in percent on the rectangle metric, and milliseconds a
//! forward pass on an RTX 3090. Where the paper gives no figure the value is `None`.

/// Table I (Cornell) and II (Jacquard): the full model's accuracy by dataset and split.
pub fn accuracy(dataset: &str, split: &str) -> Option<f64> {
    match (dataset, split) {
        ("cornell", "image-wise") => Some(94.4),
        ("cornell", "object-wise") => Some(98.9),
        ("jacquard", "image-wise") => Some(94.2),
        _ => None,
    }
}

/// The full model's time a forward pass (ms, RTX 3090).
pub const FULL_MS: f64 = 26.0;

/// Table III: accuracy of each variant on a dataset (the paper's ablation uses the image-wise split).
pub fn ablation(dataset: &str, variant: &str) -> Option<f64> {
    match (dataset, variant) {
        (d, "full") => accuracy(d, "image-wise"),
        ("cornell", "no-cf") => Some(92.1),
        ("jacquard", "no-cf") => Some(93.2),
        ("cornell", "no-fr") => Some(91.0),
        ("jacquard", "no-fr") => Some(91.5),
        ("cornell", "no-ra") => Some(71.9),
        ("jacquard", "no-ra") => Some(86.2),
        _ => None,
    }
}

/// Table III: ms a forward pass of each variant (RTX 3090); none is given without CF.
pub fn ablation_ms(variant: &str) -> Option<f64> {
    match variant {
        "full" => Some(FULL_MS),
        "no-fr" => Some(25.0),
        "no-ra" => Some(23.0),
        _ => None,
    }
}
