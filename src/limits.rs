//! The limits every size read from a file or a flag is checked against, in one place.
//!
//! `cfra` reads hostile input as well as its own: a predictions row with a height of `1e12`, an npz whose
//! header promises an array of 2^64 elements, a zip member that inflates to gigabytes, `--top-k` at
//! `u64::MAX`. Each such size is checked here against a stated bound, and a value past it is an error that
//! names the file and line or the flag, never a panic, a hang or an unbounded allocation. The bounds sit
//! far above anything the datasets or the networks use (Cornell images are 640 x 480, Jacquard's
//! 1024 x 1024, the paper's network takes 224 or 300 pixels), so no real input meets them.
//! docs/reliability.md lists them with the reasons.

use crate::{Error, Result};

/// Largest absolute pixel coordinate (centre, corner) accepted from a predictions or annotation file.
pub const MAX_COORDINATE: f64 = 100_000.0;

/// Largest absolute rectangle side (opening or jaw), in pixels.
pub const MAX_RECT_SIDE: f64 = 100_000.0;

/// The raster IoU counts pixels with both coordinates in `[0, RASTER_CANVAS)` only. Every image the tool
/// reads is far smaller, so a rectangle inside its image is filled exactly as the reference fills it; a
/// rectangle reaching past the canvas costs at most this many rows of work.
pub const RASTER_CANVAS: i64 = 1 << 15;

/// Largest distance of a point-cloud point from the camera, in metres (Cornell's are under 1 m).
pub const MAX_DEPTH_M: f64 = 1000.0;

/// Largest `--top-k` (grasps per image).
pub const MAX_TOP_K: usize = 10_000;

/// Largest `--folds`.
pub const MAX_FOLDS: usize = 100;

/// Largest `--jobs` (worker threads).
pub const MAX_JOBS: usize = 1024;

/// Largest `cfra bench --runs`.
pub const MAX_BENCH_RUNS: usize = 10_000;

/// Largest `cfra visualize --count` (panels).
pub const MAX_PANELS: usize = 10_000;

/// Network input size: at least this, a multiple of [`INPUT_SIZE_MULTIPLE`] ...
pub const MIN_INPUT_SIZE: usize = 16;
/// ... and at most this.
pub const MAX_INPUT_SIZE: usize = 2048;
/// The network downsamples by 4 and upsamples back, so the input must divide by 4.
pub const INPUT_SIZE_MULTIPLE: usize = 4;

/// Largest channel width or memory size of a network configuration (presets use at most 64).
pub const MAX_CHANNELS: usize = 1024;

/// Largest number of elements of one npz array (a 4096 x 4096 map is 2^24).
pub const MAX_ARRAY_ELEMENTS: usize = 1 << 26;

/// Largest uncompressed size of one zip member read into memory (an npz array of
/// [`MAX_ARRAY_ELEMENTS`] float64 values plus its header).
pub const MAX_MEMBER_BYTES: u64 = (MAX_ARRAY_ELEMENTS as u64) * 8 + 65_536;

/// The most memory reserved ahead for data a file announces (a zip member's stated size): reading
/// grows past it as the bytes really arrive, so a header that lies costs no memory (a fuzzing finding:
/// a 300-byte zip whose member claims 4 GiB).
pub const MAX_PREALLOCATION: u64 = 16 << 20;

/// The capacity to reserve for `declared` bytes a file announces.
pub fn preallocation(declared: u64) -> usize {
    declared.min(MAX_PREALLOCATION) as usize
}

/// Largest `cfra synth --images`.
pub const MAX_SYNTH_IMAGES: usize = 100_000;

/// Largest `cfra synth --images` with `--annotations-only` (a few KB of disk a sample).
pub const MAX_SYNTH_ANNOTATIONS: usize = 2_000_000;

/// Largest `--batch`, `--epochs` accepted by training.
pub const MAX_BATCH: usize = 4096;
/// See [`MAX_BATCH`].
pub const MAX_EPOCHS: usize = 100_000;
/// Largest `--batches-per-epoch` (the reference's epoch of N batches; the paper's budget uses 1000).
pub const MAX_BATCHES_PER_EPOCH: usize = 10_000_000;

/// Checks a grasp read from a file: centre within [`MAX_COORDINATE`], sides within [`MAX_RECT_SIDE`].
pub fn check_grasp(x: f64, y: f64, opening: f64, jaw: f64) -> std::result::Result<(), String> {
    for (name, value, max) in [
        ("x", x, MAX_COORDINATE),
        ("y", y, MAX_COORDINATE),
        ("width", opening, MAX_RECT_SIDE),
        ("height", jaw, MAX_RECT_SIDE),
    ] {
        if value.abs() > max {
            return Err(format!(
                "{name} is {value}: beyond the limit of {max} pixels (docs/reliability.md)"
            ));
        }
    }
    Ok(())
}

/// Checks a network input size; `what` names the flag or the file it came from.
pub fn check_input_size(size: usize, what: &str) -> Result<()> {
    if !(MIN_INPUT_SIZE..=MAX_INPUT_SIZE).contains(&size)
        || !size.is_multiple_of(INPUT_SIZE_MULTIPLE)
    {
        return Err(Error::Invalid(format!(
            "{what} {size}: the input size must be a multiple of {INPUT_SIZE_MULTIPLE} in \
             {MIN_INPUT_SIZE}..={MAX_INPUT_SIZE}"
        )));
    }
    Ok(())
}

/// Checks a count against `1..=max`; `what` names the flag.
pub fn check_count(value: usize, max: usize, what: &str) -> Result<()> {
    if value == 0 || value > max {
        return Err(Error::Invalid(format!(
            "{what} {value}: must be in 1..={max}"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_sizes() {
        assert!(check_input_size(224, "--input-size").is_ok());
        assert!(check_input_size(300, "--input-size").is_ok());
        let e = check_input_size(usize::MAX, "--input-size").unwrap_err();
        assert!(e.to_string().contains("--input-size"), "{e}");
        assert!(check_input_size(0, "--input-size").is_err());
        assert!(check_input_size(226, "--input-size").is_err());
    }

    #[test]
    fn counts() {
        assert!(check_count(1, MAX_TOP_K, "--top-k").is_ok());
        assert!(check_count(0, MAX_TOP_K, "--top-k").is_err());
        let e = check_count(usize::MAX, MAX_TOP_K, "--top-k").unwrap_err();
        assert!(
            e.to_string().contains("--top-k 18446744073709551615"),
            "{e}"
        );
    }
}
