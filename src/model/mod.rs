//! The networks and what they need: [`cfra`] (the architecture and its variants), [`grconvnet`] (the
//! GR-ConvNet baseline, inference on imported weights), [`init`] (deterministic initialisation),
//! [`adam`] (the optimiser, with state that checkpoints can hold), [`checkpoint`].

pub mod adam;
pub mod cfra;
pub mod checkpoint;
pub mod grconvnet;
pub mod init;
pub mod kernels;
pub mod loss;
pub mod settings;

pub use cfra::{Cfra, Config, FrLayout, Input, Normalisation, Variant};

/// What evaluation needs of a grasp network, whichever architecture: the input it takes (channels as the
/// pipeline builds them: R, G, B, then depth), its input size and RGB centring, and its maps at inference.
pub trait GraspNet {
    fn input(&self) -> Input;
    fn input_size(&self) -> usize;
    fn normalisation(&self) -> Normalisation;
    /// (B, C, S, S) in the pipeline's channel order -> (B, 4, S, S): q, cos 2 theta, sin 2 theta and
    /// width / 150.
    fn infer_maps(&self, x: &candle_core::Tensor) -> candle_core::Result<candle_core::Tensor>;
}

impl GraspNet for Cfra {
    fn input(&self) -> Input {
        self.input
    }
    fn input_size(&self) -> usize {
        self.config.input_size
    }
    fn normalisation(&self) -> Normalisation {
        self.config.normalisation
    }
    fn infer_maps(&self, x: &candle_core::Tensor) -> candle_core::Result<candle_core::Tensor> {
        self.forward_t(x, false)
    }
}
