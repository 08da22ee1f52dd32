//! The threads the network runs on: rayon's workers, and candle's own pool, told to sleep sooner.
//!
//! A network's ops each split their work over rayon's pool. Called from a thread outside the pool (the
//! main thread), every op hands its job to the pool and waits for it: a wake-up of a worker and one of
//! the caller per op, some sixty of them in a batch-1 forward pass and hundreds in a training step.
//! [`on_workers`] runs a whole pass on one of the workers instead, so that each op's parallel loop
//! starts where the last ended and only the other workers are woken (`examples/forward_b1`, 16
//! alternating pairs: 11 faster, medians about 8% lower; docs/performance.md). Only computation goes
//! there: a worker that blocks on a thread that itself waits for the pool (a loader's parallel loop)
//! would stall it, so loading and writing stay outside.
//!
//! candle 0.11 runs its large element-wise ops (64 Ki elements and more: most of a training step's
//! additions, products and masks) on a pool of its own beside rayon's, whose workers spin 25,000
//! times after each op before they sleep (`CANDLE_BARRIER_POOL_SPIN_LIMIT`). Between those ops the
//! convolutions run on rayon's workers, which fill the cores, so on a 2-core machine the spinning
//! worker took a core from them: 3% of a batch-1 forward pass's samples and 4% of a training step's
//! (`perf`, thread `candle-bp-0`). [`quiet_candle_pool`] sets the limit to [`SPINS`] unless the user
//! has set it; docs/performance.md has the sitting that compared the two. The binary and the examples
//! call it; the Python module does not (it is loaded into a process whose other threads may read the
//! environment), so a Python user sets the variable before candle starts, or keeps candle's 25,000.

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

/// Runs `f` on one of rayon's workers and returns what it returns (at once where the caller is one).
/// For computation only: `f` must not wait for other threads.
pub fn on_workers<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        f()
    } else {
        rayon::scope(|_| f())
    }
}

#[cfg(test)]
mod tests {
    use super::on_workers;

    #[test]
    fn on_workers_runs_the_work_on_a_rayon_worker_and_returns_its_value() {
        assert!(rayon::current_thread_index().is_none());
        let (inside, value) = on_workers(|| (rayon::current_thread_index(), 6 * 7));
        assert!(inside.is_some());
        assert_eq!(value, 42);
        // From a worker, in place: the same worker, no second hand-over.
        let (outer, inner) = on_workers(|| {
            let outer = rayon::current_thread_index();
            (outer, on_workers(rayon::current_thread_index))
        });
        assert_eq!(outer, inner);
    }
}
