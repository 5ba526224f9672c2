//! Order statistics shared by the estimator, the metrics and the benches: the median and
//! nearest-rank percentiles, and summary [`Stats`] of a set of values. Numerical core: no IO.

/// Values [`median_of_sorted`] and [`nearest_rank`] work on: `f32` and `f64`, each with its
/// own arithmetic (the mean of the two middle values is taken in the type itself).
pub trait OrderValue: Copy {
    /// The mean of `a` and `b`, in the type's own precision.
    fn midpoint(a: Self, b: Self) -> Self;
    /// The total order of [`f32::total_cmp`] / [`f64::total_cmp`] (NaN sorts last).
    fn total_cmp(&self, other: &Self) -> std::cmp::Ordering;
}

impl OrderValue for f32 {
    fn midpoint(a: f32, b: f32) -> f32 {
        0.5 * (a + b)
    }
    fn total_cmp(&self, other: &f32) -> std::cmp::Ordering {
        f32::total_cmp(self, other)
    }
}

impl OrderValue for f64 {
    fn midpoint(a: f64, b: f64) -> f64 {
        0.5 * (a + b)
    }
    fn total_cmp(&self, other: &f64) -> std::cmp::Ordering {
        f64::total_cmp(self, other)
    }
}

/// The median absolute deviation's scale to a normal distribution's standard deviation
/// (`1 / Phi^-1(3/4)`): `sigma = MAD_TO_SIGMA * MAD` for normal samples.
pub const MAD_TO_SIGMA: f64 = 1.4826;

/// The median of values sorted ascending: the middle value, or the mean of the two middle
/// values for an even count; `None` when there are none.
pub fn median_of_sorted<T: OrderValue>(sorted: &[T]) -> Option<T> {
    let n = sorted.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(sorted[n / 2]),
        _ => Some(T::midpoint(sorted[n / 2 - 1], sorted[n / 2])),
    }
}

/// The median of `values` (sorted in place by the total order); `None` when empty.
pub fn median<T: OrderValue>(values: &mut [T]) -> Option<T> {
    values.sort_unstable_by(T::total_cmp);
    median_of_sorted(values)
}

/// The median of the finite values of `values`; `None` when none is finite.
pub fn finite_median(mut values: Vec<f64>) -> Option<f64> {
    values.retain(|x| x.is_finite());
    values.sort_by(f64::total_cmp);
    median_of_sorted(&values)
}

/// The 0-based index of the nearest-rank `q`-quantile (`q` in `[0, 1]`) of `n` sorted values:
/// rank `ceil(q n)`, clamped to `[1, n]`, minus one. `n` must be positive.
pub fn nearest_rank_index(q: f64, n: usize) -> usize {
    ((q * n as f64).ceil() as usize).clamp(1, n) - 1
}

/// The nearest-rank `q`-quantile of values sorted ascending; `None` when there are none.
pub fn nearest_rank<T: OrderValue>(sorted: &[T], q: f64) -> Option<T> {
    (!sorted.is_empty()).then(|| sorted[nearest_rank_index(q, sorted.len())])
}

/// The nearest-rank percentile `p` (in percent: 99 for the 99th) of the finite values of
/// `values`, found by selection (no full sort); `None` when none is finite.
pub fn percentile(values: &[f32], p: f64) -> Option<f32> {
    let mut v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let rank = nearest_rank_index(p / 100.0, v.len());
    let (_, x, _) = v.select_nth_unstable_by(rank, f32::total_cmp);
    Some(*x)
}

/// Summary statistics of a set of values.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Stats {
    /// Number of values.
    pub count: usize,
    /// Arithmetic mean (0 for no values).
    pub mean: f64,
    /// Median: the middle value, or the mean of the two middle values for an even count
    /// (0 for no values).
    pub median: f64,
    /// Smallest value (0 for no values).
    pub min: f64,
    /// Largest value (0 for no values).
    pub max: f64,
}

/// [`Stats`] of `values` (NaN sorts last, as `f64::total_cmp` orders it).
pub fn stats(values: &[f64]) -> Stats {
    if values.is_empty() {
        return Stats::default();
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    Stats {
        count: n,
        mean: values.iter().sum::<f64>() / n as f64,
        median: median_of_sorted(&sorted).unwrap_or(0.0),
        min: sorted[0],
        max: sorted[n - 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_odd_even_and_empty() {
        assert_eq!(median(&mut [3.0f32, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0f64, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median::<f32>(&mut []), None);
        assert_eq!(finite_median(vec![f64::NAN, 1.0, 3.0]), Some(2.0));
        assert_eq!(finite_median(vec![f64::NAN]), None);
    }

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(nearest_rank(&v, 0.5), Some(50.0));
        assert_eq!(nearest_rank(&v, 0.99), Some(99.0));
        assert_eq!(nearest_rank(&v, 1.0), Some(100.0));
        assert_eq!(nearest_rank(&v, 0.0), Some(1.0));
        let f: Vec<f32> = (1..=100).rev().map(|x| x as f32).collect();
        assert_eq!(percentile(&f, 99.0), Some(99.0));
        assert_eq!(percentile(&[f32::NAN], 50.0), None);
    }
}
