//! candle's own thread pool, told to sleep sooner.
//!
//! candle 0.11 runs its large element-wise ops (64 Ki elements and more: most of a training step's
//! additions, products and masks) on a pool of its own beside rayon's, whose workers spin 25,000
//! times after each op before they sleep (`CANDLE_BARRIER_POOL_SPIN_LIMIT`). Between those ops the
//! convolutions run on rayon's workers, which fill the cores, so on a 2-core machine the spinning
//! worker took a core from them: 3% of a batch-1 forward pass's samples and 4% of a training step's
//! (`perf`, thread `candle-bp-0`). [`quiet_candle_pool`] sets the limit to [`SPINS`] unless the user
//! has set it: the spinning thread's share of the samples fell to 0.6% (on 2 cores of an AMD EPYC of
//! family 25 with AVX-512). The binary and the examples
//! call it (through `cfra::prepare_own_process`); the Python module does not (it is loaded into a
//! process whose other threads may read the environment), so a Python user sets the variable before
//! candle starts, or keeps candle's 25,000.

/// The spin limit set: a twenty-fifth of candle's, chosen rather than tuned (the spinning thread's
/// share of a profile fell from 3.2% to 0.6%; other values were not tried).
pub const SPINS: u32 = 1000;
/// candle's variable for it (read once, when its pool starts).
const VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

/// Sets candle's spin limit to [`SPINS`] where the environment does not set it. Call it first thing
/// in `main`, before any thread starts (it changes the process's environment).
pub fn quiet_candle_pool() {
    if std::env::var_os(VAR).is_none() {
        std::env::set_var(VAR, SPINS.to_string());
    }
}
