//! The network and what it needs: [`cfra`] (the architecture and its variants), [`init`] (deterministic
//! initialisation), [`adam`] (the optimiser, with state that checkpoints can hold), [`checkpoint`].

pub mod adam;
pub mod cfra;
pub mod checkpoint;
pub mod init;
pub mod kernels;

pub use cfra::{Cfra, Config, FrLayout, Input, Normalisation, Variant};
