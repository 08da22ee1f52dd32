//! The one median of the crate: benchmarks' timings and evaluation's per-image times take it alike.

/// The median of `values` (the upper middle one of an even count; 0 for none), sorting them in place.
pub fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}
