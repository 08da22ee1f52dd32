//! Deterministic weight initialisation. Candle's CPU random generator cannot be seeded, so after a network
//! is built every variable is overwritten from our own generator, in name order: convolution and linear
//! weights from a normal distribution of deviation sqrt(2 / fan_in) (He et al.), biases and batch-norm
//! shifts 0, batch-norm scales 1, running means 0 and variances 1. The four output heads start near the
//! background of their targets instead: weights of deviation 0.01 and biases 0, except the cos 2 theta
//! head's bias 1 (the target where no rectangle is drawn). With He-scaled heads the first hundreds of
//! steps went into shrinking outputs of order 1 everywhere, and the sparse grasp regions were learnt late.

use crate::rng::Rng;
use candle_core::{Result, Tensor};
use candle_nn::VarMap;

pub fn initialise(varmap: &VarMap, seed: u64) -> Result<()> {
    let data = varmap.data().lock().expect("var map lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = Rng::new(seed);
    for name in names {
        let var = &data[name];
        let shape = var.shape().clone();
        let n = shape.elem_count();
        let dims = shape.dims();
        let is_bn = name.contains(".bn.")
            || name.ends_with("running_mean")
            || name.ends_with("running_var");
        let values: Vec<f32> = if name == "heads.cos.bias"
            || name.ends_with("running_var")
            || (is_bn && name.ends_with("weight"))
        {
            vec![1.0; n]
        } else if name.starts_with("heads.") && name.ends_with("weight") {
            (0..n).map(|_| (rng.normal() * 0.01) as f32).collect()
        } else if name.ends_with("bias") || name.ends_with("running_mean") {
            vec![0.0; n]
        } else {
            // Conv weights (out, in/groups, k, k), transposed conv (in, out, k, k), linear (out, in).
            let fan_in = if name.contains("up") && dims.len() == 4 {
                dims[0] * dims[2] * dims[3] / 4
            } else {
                dims[1..].iter().product::<usize>().max(1)
            };
            let std = (2.0 / fan_in as f64).sqrt();
            (0..n).map(|_| (rng.normal() * std) as f32).collect()
        };
        var.set(&Tensor::from_vec(values, shape, var.device())?)?;
    }
    Ok(())
}
