//! The banded product of a stride-1 convolution with a tall kernel, which builds no im2col tiles.
//!
//! im2col copies every input element once per tap, and for a layer with few output channels and a
//! large kernel the copies weigh: GR-ConvNet's last layer (9 x 9, 32 to 32 channels at 225 x 225) spent
//! 15 of its 61 ms building tiles. When a lowering's rows are `taps` runs of the same (plane, column
//! offset) pairs at row offsets `dy0, dy0 + 1, ...`, the rows of tap row t for output row y are those
//! of tap row 0 for output row y + t. So one block per source row, holding the pairs' rows (each padded
//! to a [`gemm_width`]), serves every tap row, and the im2col matrix of output row y is the `taps`
//! consecutive blocks from y's: a view, not a copy. Each input element is copied once per tap column,
//! and a band of output rows rebuilds only the `taps - 1` blocks it shares with the next band. The GEMM
//! of a row runs at the padded width; its extra columns are discarded.

use super::{gemm_width, matmul, threads, with_scratch, Direct, Lowered, Mat, Row, SharedOut};
use gemm::Parallelism;
use rayon::prelude::*;

/// Fewest tap rows for which the banded product is used. It saves copies in proportion to the tap
/// rows and costs the padded columns; the 9 x 9 layers gain (DESIGN.md), and 3 x 3 or 4 x 4
/// layers were not tried banded (GR-ConvNet's 56-wide rows would be computed 64 wide).
const MIN_TAPS: usize = 5;
/// Most padded columns, as a fraction of the row (a 224-wide row is computed 240 wide).
const MOST_PADDING: f64 = 0.08;
/// Elements of one thread's blocks, about: 30 blocks of GR-ConvNet's last layer (22 output rows and the
/// 8 blocks they share with the next band). Of 2^19 to 2^23, this ran that layer fastest.
const BAND_ELEMENTS: usize = 1 << 21;

/// A lowering's band structure: its rows reordered tap row by tap row.
pub(super) struct Band {
    /// The (plane, column offset) pairs of every tap row, in order.
    across: Vec<Row>,
    /// The row offset of tap row 0.
    dy0: isize,
    taps: usize,
    /// The lowering's row of each (tap row, pair), tap rows first.
    order: Vec<usize>,
    /// The padded width of a block's rows.
    width: usize,
}

impl Band {
    /// The band structure of `low`, where it has one and the banded product pays (see the
    /// constants).
    pub(super) fn of(low: &Lowered) -> Option<Band> {
        let width = gemm_width(low.gw);
        if (width - low.gw) as f64 > MOST_PADDING * low.gw as f64 {
            return None;
        }
        let dy0 = low.rows.iter().map(|r| r.dy).min()?;
        let dy1 = low.rows.iter().map(|r| r.dy).max()?;
        let taps = (dy1 - dy0 + 1) as usize;
        if taps < MIN_TAPS || !low.rows.len().is_multiple_of(taps) {
            return None;
        }
        let mut runs = vec![Vec::with_capacity(low.rows.len() / taps); taps];
        for (i, r) in low.rows.iter().enumerate() {
            runs[(r.dy - dy0) as usize].push(i);
        }
        let same = |a: &Row, b: &Row| a.plane == b.plane && a.dx == b.dx;
        let first = &runs[0];
        if runs.iter().any(|run| {
            run.len() != first.len()
                || run
                    .iter()
                    .zip(first)
                    .any(|(&i, &j)| !same(&low.rows[i], &low.rows[j]))
        }) {
            return None;
        }
        Some(Band {
            across: first.iter().map(|&i| low.rows[i]).collect(),
            dy0,
            taps,
            order: runs.concat(),
            width,
        })
    }

    /// `a (m x the lowering's rows, row-major) * the lowering`, written to `direct`'s rows: bands of
    /// output rows in parallel, each built in its thread's scratch.
    pub(super) fn matmul(&self, low: &Lowered, a: &[f32], m: usize, direct: Direct) {
        let (k, gw, width) = (self.order.len(), low.gw, self.width);
        let block = self.across.len() * width;
        let ordered: Vec<f32> = (0..m)
            .flat_map(|r| self.order.iter().map(move |&i| a[r * k + i]))
            .collect();
        let most = (BAND_ELEMENTS / block.max(1))
            .saturating_sub(self.taps - 1)
            .max(1);
        let bands = low.gh.div_ceil(most).next_multiple_of(threads());
        let rows = low.gh.div_ceil(bands).max(1);
        let starts: Vec<usize> = (0..low.gh).step_by(rows).collect();
        starts.par_iter().for_each(|&y0| {
            let ys = y0..(y0 + rows).min(low.gh);
            let blocks = (ys.len() + self.taps - 1) * block;
            with_scratch(blocks, m * width, |blocks, product| {
                for (b, out) in blocks.chunks_mut(block).enumerate() {
                    let iy = (ys.start + b) as isize + self.dy0;
                    for (row, o) in self.across.iter().zip(out.chunks_mut(width)) {
                        let (o, pad) = o.split_at_mut(gw);
                        low.src.read(row, iy, 0..gw, o);
                        pad.fill(0.0);
                    }
                }
                for y in ys.clone() {
                    let b = Mat::rows(&blocks[(y - ys.start) * block..], width);
                    let shape = [m, width, k];
                    let a = Mat::rows(&ordered, k);
                    matmul(
                        SharedOut::new(product),
                        width,
                        false,
                        shape,
                        a,
                        b,
                        Parallelism::None,
                    );
                    for (c, values) in product.chunks(width).enumerate() {
                        let row = direct.out.part(c * direct.rs + y * gw, gw);
                        // SAFETY: output row y of channel c is this band's alone, and is written
                        // here in full before it is read.
                        let row = unsafe { row.copy_from(&values[..gw]) };
                        if let Some((ep, first)) = direct.epilogue {
                            ep.apply(first + c, row);
                        }
                    }
                }
            })
        });
    }
}
