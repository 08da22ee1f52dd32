//! The crate's summary statistics: the one median (benchmarks' timings and evaluation's per-image times
//! take it alike) and the one range (the spread of accuracies across protocols, the gap between networks).

/// The median of `values` (the upper middle one of an even count; 0 for none), sorting them in place.
pub fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// The largest of `values` minus the smallest (0 for none).
pub fn range(values: impl IntoIterator<Item = f64>) -> f64 {
    let (lo, hi) = values
        .into_iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if hi >= lo {
        hi - lo
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn range_is_largest_minus_smallest_and_zero_for_none() {
        assert_eq!(super::range([0.25, 0.8, 0.5]), 0.55);
        assert_eq!(super::range([0.4]), 0.0);
        assert_eq!(super::range(std::iter::empty()), 0.0);
    }
}
