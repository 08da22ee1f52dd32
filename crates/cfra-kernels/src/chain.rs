//! A run of layers, each feeding only the next, as one candle op in training.
//!
//! candle's backward pass gives every op input that needs a gradient a zeroed tensor of its size and
//! adds the gradient into it: a zero fill and an addition over every activation between two layers
//! (at batch 8 of the paper preset, 115 M elements a step, about 7% of it, most of the time candle
//! spends outside the ops). Inside a chain the layers hand their outputs and gradients to each other
//! directly; candle sees one op with three inputs: the chain's input, every layer's weight flattened
//! into one vector, and every batch norm's gamma and beta likewise. A layer is a convolution or a
//! transposed convolution without bias ([`Stage::Linear`]) or one followed by batch normalisation and
//! optionally ReLU ([`Stage::Bn`]); each runs the kernels it runs alone, in the same order, so a chain
//! gives the maps and gradients its layers give one at a time.

use super::ops::{cpu_slice, with_f32, ConvBnTrainOp, Linear};
use crate::state::ForwardState;
use candle_core::{bail, CpuStorage, CustomOp3, Device, Layout, Result, Shape, Tensor};
use std::ops::Range;

/// One layer of a [`ChainTrainOp`].
#[derive(Debug, Clone)]
pub enum Stage {
    Linear(Linear),
    Bn(ConvBnTrainOp),
}

/// What the forward pass keeps for the backward pass.
#[derive(Debug, Default)]
struct Kept {
    /// The layers' outputs but the last, with their dims: the inputs of layers 1...
    outputs: Vec<(Vec<f32>, [usize; 4])>,
    /// Where each layer's weight and affine values (none for `Linear`) are in the packed arguments.
    parts: Vec<(Range<usize>, Range<usize>)>,
}

/// Layers in sequence; arguments (x, weights, affine): the layers' weights (with `weights` as their
/// dims) flattened and concatenated in order, and the `Bn` layers' (gamma, beta) likewise.
#[derive(Debug, Clone)]
pub struct ChainTrainOp {
    pub stages: Vec<Stage>,
    pub weights: Vec<[usize; 4]>,
    kept: ForwardState<Kept>,
}

impl ChainTrainOp {
    pub fn new(stages: Vec<Stage>, weights: Vec<[usize; 4]>) -> Self {
        ChainTrainOp {
            stages,
            weights,
            kept: ForwardState::new("layer chain"),
        }
    }
}

/// `v[at]`, or an error naming the chain's argument.
fn part<'a>(v: &'a [f32], at: &Range<usize>, what: &str) -> Result<&'a [f32]> {
    match v.get(at.clone()) {
        Some(p) => Ok(p),
        None => bail!("layer chain: the packed {what} are too short"),
    }
}

impl CustomOp3 for ChainTrainOp {
    fn name(&self) -> &'static str {
        "cfra-chain-train"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        if self.stages.is_empty() || self.stages.len() != self.weights.len() {
            bail!(
                "layer chain: {} layers, {} weight shapes",
                self.stages.len(),
                self.weights.len()
            );
        }
        let (x, weights, affine) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?, cpu_slice(s3, l3)?);
        let (a, b, c, d) = l1.shape().dims4()?;
        let mut dims = [a, b, c, d];
        let (mut kept, mut at) = (Kept::default(), [0, 0]);
        for (stage, &wd) in self.stages.iter().zip(&self.weights) {
            let input = kept.outputs.last().map_or(x, |(v, _)| v.as_slice());
            let wr = at[0]..at[0] + wd.iter().product::<usize>();
            let w = part(weights, &wr, "weights")?;
            let (out, ar) = match stage {
                Stage::Linear(l) => {
                    let g = l.geom(dims, wd)?;
                    ((l.forward(&g, input, w), l.out_dims(&g)), at[1]..at[1])
                }
                Stage::Bn(op) => {
                    let c = op.linear.out_dims(&op.linear.geom(dims, wd)?)[1];
                    let ar = at[1]..at[1] + 2 * c;
                    let ab = part(affine, &ar, "affine values")?;
                    (op.forward(input, dims, w, wd, ab)?, ar)
                }
            };
            at = [wr.end, ar.end];
            kept.parts.push((wr, ar));
            dims = out.1;
            kept.outputs.push(out);
        }
        if at != [weights.len(), affine.len()] {
            bail!("layer chain: the packed weights or affine values do not fit its layers");
        }
        let Some((y, dims)) = kept.outputs.pop() else {
            bail!("layer chain: no layers");
        };
        self.kept.keep(kept)?;
        Ok((CpuStorage::F32(y), Shape::from(dims.to_vec())))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weights: &Tensor,
        affine: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let kept = self.kept.kept()?;
        let (a, b, c, d) = x.dims4()?;
        let mut inputs = vec![[a, b, c, d]];
        inputs.extend(kept.outputs.iter().map(|(_, dims)| *dims));
        let (w_all, a_all) = (weights.to_vec1::<f32>()?, affine.to_vec1::<f32>()?);
        let need = [weights.track_op(), affine.track_op()];
        let (mut dw_all, mut da_all) = (vec![0f32; w_all.len()], vec![0f32; a_all.len()]);
        let dx = with_f32(x, |xv| {
            with_f32(grad, |gs| -> Result<Option<Vec<f32>>> {
                let mut dy: Option<Vec<f32>> = None;
                for (i, stage) in self.stages.iter().enumerate().rev() {
                    let input = if i == 0 {
                        xv
                    } else {
                        kept.outputs[i - 1].0.as_slice()
                    };
                    let (wd, (wr, ar)) = (self.weights[i], &kept.parts[i]);
                    let w = part(&w_all, wr, "weights")?;
                    let g = dy.as_deref().unwrap_or(gs);
                    let need_x = i > 0 || x.track_op();
                    let (gx, gw) = match stage {
                        Stage::Linear(l) => {
                            let geom = l.geom(inputs[i], wd)?;
                            l.gradients_of(&geom, input, w, g, [need_x, need[0]])
                        }
                        Stage::Bn(op) => {
                            let ab = part(&a_all, ar, "affine values")?;
                            let grads = op.backward(
                                input,
                                inputs[i],
                                w,
                                wd,
                                ab,
                                g,
                                [need_x, need[0], need[1]],
                            )?;
                            if let Some(ga) = grads.affine {
                                da_all[ar.clone()].copy_from_slice(&ga);
                            }
                            (grads.x, grads.w)
                        }
                    };
                    if let Some(gw) = gw {
                        dw_all[wr.clone()].copy_from_slice(&gw);
                    }
                    dy = gx;
                }
                Ok(dy)
            })
        })???;
        let vector = |v: Vec<f32>| {
            let n = v.len();
            Tensor::from_vec(v, n, &Device::Cpu)
        };
        Ok((
            dx.map(|v| Tensor::from_vec(v, x.shape().clone(), &Device::Cpu))
                .transpose()?,
            need[0].then(|| vector(dw_all)).transpose()?,
            need[1].then(|| vector(da_all)).transpose()?,
        ))
    }
}
