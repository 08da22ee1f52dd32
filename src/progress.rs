//! How the library reports long work: through a [`Progress`] it is handed, never by printing or drawing
//! itself. A long function (generating a dataset, checking one, writing depth images, training) takes a
//! `&dyn Progress` and says when a stage starts, how far it got and when it ends, and passes on notes
//! for the user ("reusing out/runs/..."); training's own observer (`train::Observer`) adds the epochs.
//! The command line draws bars and prints the lines (`cli::progress`); tests and library users that want
//! silence pass [`Quiet`]. Every method has an empty default, so an observer implements what it shows.

/// What long work reports as it goes. `advance` may be called from any thread (rayon workers).
pub trait Progress: Sync {
    /// A stage of `total` steps begins ("synth", "check", "epoch 3").
    fn start(&self, _stage: &str, _total: u64) {}
    /// `steps` more steps of the current stage are done.
    fn advance(&self, _steps: u64) {}
    /// A short status of the current stage ("loss 0.0213").
    fn status(&self, _text: &str) {}
    /// The current stage is done.
    fn finish(&self) {}
    /// A line for the user.
    fn note(&self, _line: &str) {}
}

/// Reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quiet;

impl Progress for Quiet {}
