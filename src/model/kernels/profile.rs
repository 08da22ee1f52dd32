//! Wall time spent in each of the fast path's kernels, for finding where a training step goes
//! (`examples/step_parts.rs` prints it). Off unless [`enable`]d: a disabled scope costs one atomic load.
//! The kernels called from inside a parallel loop are not timed, only the ops' entry points, so the
//! figures add up to the time of the ops, and the rest of a step is candle's own work.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

static ENABLED: AtomicBool = AtomicBool::new(false);
static TOTALS: Mutex<BTreeMap<&'static str, (usize, Duration)>> = Mutex::new(BTreeMap::new());

/// Starts (or stops) recording.
pub fn enable(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

/// Records the time until the returned guard drops under `name`.
pub fn scope(name: &'static str) -> Option<Scope> {
    ENABLED.load(Ordering::Relaxed).then(|| Scope {
        name,
        start: Instant::now(),
    })
}

pub struct Scope {
    name: &'static str,
    start: Instant,
}

impl Drop for Scope {
    fn drop(&mut self) {
        let spent = self.start.elapsed();
        let mut totals = TOTALS.lock().unwrap_or_else(|e| e.into_inner());
        let entry = totals.entry(self.name).or_default();
        entry.0 += 1;
        entry.1 += spent;
    }
}

/// The totals recorded so far as (name, calls, milliseconds), and clears them.
pub fn take() -> Vec<(&'static str, usize, f64)> {
    let mut totals = TOTALS.lock().unwrap_or_else(|e| e.into_inner());
    std::mem::take(&mut *totals)
        .into_iter()
        .map(|(name, (calls, spent))| (name, calls, spent.as_secs_f64() * 1e3))
        .collect()
}
