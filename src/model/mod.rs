//! The networks and what they need: [`cfra`] (the architecture and its variants), [`grconvnet`] (the
//! GR-ConvNet baseline, inference on imported weights), [`init`] (deterministic initialisation),
//! [`adam`] (the optimiser, with state that checkpoints can hold), [`checkpoint`].

pub mod adam;
pub mod cfra;
pub mod checkpoint;
pub mod grconvnet;
pub mod init;
pub mod kernels;

pub use cfra::{Cfra, Config, FrLayout, Input, Normalisation, Variant};
