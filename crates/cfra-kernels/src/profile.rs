//! Wall time spent in each of the fast path's kernels, for finding where a training step goes
//! (`examples/step_parts.rs` prints it). Off unless [`enable`]d: a disabled scope costs one atomic load.
//! The kernels called from inside a parallel loop are not timed, only the ops' entry points, so the
//! figures add up to the time of the ops, and the rest of a step is candle's own work.
//!
//! A convolution's timer carries its layer's shape after a `|` (`conv forward | 16->32 7x7/2 @224`), so
//! the totals split by layer; [`by_kind`] sums them back by the part before it.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

type Totals = BTreeMap<Cow<'static, str>, (usize, Duration)>;

static ENABLED: AtomicBool = AtomicBool::new(false);
static TOTALS: Mutex<Totals> = Mutex::new(BTreeMap::new());

/// Starts (or stops) recording.
pub fn enable(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

/// Records the time until the returned guard drops under `name`.
pub fn scope(name: &'static str) -> Option<Scope> {
    ENABLED.load(Ordering::Relaxed).then(|| Scope {
        name: Cow::Borrowed(name),
        start: Instant::now(),
    })
}

/// Records under `name | detail()`; `detail` runs only while recording.
pub fn scope_with(name: &'static str, detail: impl FnOnce() -> String) -> Option<Scope> {
    ENABLED.load(Ordering::Relaxed).then(|| Scope {
        name: Cow::Owned(format!("{name} | {}", detail())),
        start: Instant::now(),
    })
}

pub struct Scope {
    name: Cow<'static, str>,
    start: Instant,
}

impl Drop for Scope {
    fn drop(&mut self) {
        let spent = self.start.elapsed();
        let mut totals = TOTALS.lock().unwrap_or_else(|e| e.into_inner());
        let entry = totals.entry(std::mem::take(&mut self.name)).or_default();
        entry.0 += 1;
        entry.1 += spent;
    }
}

/// The totals recorded so far as (name, calls, milliseconds), and clears them.
pub fn take() -> Vec<(String, usize, f64)> {
    let mut totals = TOTALS.lock().unwrap_or_else(|e| e.into_inner());
    std::mem::take(&mut *totals)
        .into_iter()
        .map(|(name, (calls, spent))| (name.into_owned(), calls, spent.as_secs_f64() * 1e3))
        .collect()
}

/// Totals of [`take`] summed over the layers of each kind (the part of a name before ` | `).
pub fn by_kind(totals: &[(String, usize, f64)]) -> Vec<(String, usize, f64)> {
    let mut kinds: BTreeMap<&str, (usize, f64)> = BTreeMap::new();
    for (name, calls, ms) in totals {
        let kind = name.split(" | ").next().unwrap_or(name);
        let entry = kinds.entry(kind).or_default();
        entry.0 += calls;
        entry.1 += ms;
    }
    kinds
        .into_iter()
        .map(|(kind, (calls, ms))| (kind.to_string(), calls, ms))
        .collect()
}

/// The totals of [`take`] over `runs` repeats as a table, per repeat: the kinds, then the layers of each
/// kind that has them, slowest first; and the sum of the kinds in milliseconds.
pub fn table(totals: &[(String, usize, f64)], runs: usize) -> (String, f64) {
    let runs = runs.max(1);
    let per = |calls: usize, ms: f64| (calls / runs, ms / runs as f64);
    let mut out = String::new();
    let mut sum = 0.0;
    for (kind, calls, ms) in by_kind(totals) {
        let (calls, ms) = per(calls, ms);
        sum += ms;
        out += &format!("{kind:<30} {calls:3} calls {ms:8.2} ms\n");
        let mut layers: Vec<_> = totals
            .iter()
            .filter_map(|(name, calls, ms)| {
                let layer = name.strip_prefix(kind.as_str())?.strip_prefix(" | ")?;
                Some((layer, per(*calls, *ms)))
            })
            .collect();
        layers.sort_by(|a, b| b.1 .1.total_cmp(&a.1 .1));
        for (layer, (calls, ms)) in layers {
            out += &format!("    {layer:<26} {calls:3} calls {ms:8.2} ms\n");
        }
    }
    (out, sum)
}

/// Runs `f` `runs` times with the timers on (clearing what they held) and returns [`table`] of those
/// runs, per run, with a last line for the time outside the ops.
pub fn measure(runs: usize, mut f: impl FnMut()) -> String {
    let runs = runs.max(1);
    take();
    enable(true);
    let start = Instant::now();
    for _ in 0..runs {
        f();
    }
    let whole = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    enable(false);
    let (table, ops) = table(&take(), runs);
    format!(
        "{table}{:<30} {:>9} {:8.2} ms of {whole:.2} ms\n",
        "outside the ops",
        "",
        whole - ops
    )
}
