//! The fit's uncertainty: the delete-a-group jackknife over groups of elements (module docs
//! of [`super`], "Uncertainty"), for the sigmas of roughness and specular amount and for the
//! confidence set of the roughness.

use super::solve::{f0_and_cost, interpolate, refine_minimum, Solve};
use super::F0_MAX;

/// Groups of elements (by a hash of the element index) for the delete-a-group jackknife of
/// the fit's uncertainty.
pub(super) const JACKKNIFE_GROUPS: usize = 16;

/// The delete-a-group jackknife standard deviation of a statistic from its `n` repeats
/// without each group: `sqrt((n - 1) / n * sum (x - mean)^2)`.
fn jackknife_sd(repeats: &[f64]) -> f64 {
    let n = repeats.len() as f64;
    let m = repeats.iter().sum::<f64>() / n;
    ((n - 1.0) / n * repeats.iter().map(|x| (x - m).powi(2)).sum::<f64>()).sqrt()
}

impl Solve {
    /// `(F0, cost)` with jackknife group `g` left out.
    pub(super) fn without(&self, g: usize) -> (f64, f64) {
        let d = &self.groups[g];
        f0_and_cost([self.sal - d[0], self.saa - d[1], self.sll - d[2]])
    }
}

/// The jackknife sigmas of roughness and specular amount: the selection (grid minimum and
/// parabola) repeated without each group of elements, the specular amount interpolated
/// between grid values at each repeat's roughness. `without[k][g]` is `(F0, cost)` of grid
/// value `k` without group `g`. Infinite with fewer than two repeats.
pub(super) fn jackknife_sigmas(grid: &[f32], without: &[[(f64, f64); JACKKNIFE_GROUPS]]) -> (f32, f32) {
    let mut reps: Vec<(f64, f64)> = Vec::with_capacity(JACKKNIFE_GROUPS);
    for g in 0..JACKKNIFE_GROUPS {
        let (f0s, cs): (Vec<f64>, Vec<f64>) = without.iter().map(|w| w[g]).unzip();
        if let Some((_, phi_g)) = refine_minimum(grid, &cs) {
            reps.push((phi_g as f64, interpolate(grid, &f0s, phi_g) / F0_MAX as f64));
        }
    }
    let jack = |f: fn(&(f64, f64)) -> f64| -> f32 {
        if reps.len() < 2 {
            return f32::INFINITY;
        }
        jackknife_sd(&reps.iter().map(f).collect::<Vec<_>>()) as f32
    };
    (jack(|r| r.0), jack(|r| r.1))
}

/// The confidence set of the cost curve, as the range it spans together with the fitted
/// roughness `phi`: every grid roughness whose cost exceeds the minimum's (grid value
/// `kbest`) by less than `sigmas` jackknife standard errors of that difference. Where the
/// curve is flat within its noise (a small, sharp-lobed object with few highlights), the
/// argmin wanders between seeds; the set says which roughness values the data cannot tell
/// apart, where the sigma only says how far the argmin moves.
pub(super) fn confidence_range(
    grid: &[f32],
    solved: &[Solve],
    without: &[[(f64, f64); JACKKNIFE_GROUPS]],
    kbest: usize,
    phi: f32,
    sigmas: f32,
) -> (f32, f32) {
    let (mut lo, mut hi) = (phi, phi);
    for (k, r) in solved.iter().enumerate() {
        let d: [f64; JACKKNIFE_GROUPS] = std::array::from_fn(|g| without[k][g].1 - without[kbest][g].1);
        let se = jackknife_sd(&d);
        if r.cost - solved[kbest].cost <= sigmas as f64 * se {
            lo = lo.min(grid[k]);
            hi = hi.max(grid[k]);
        }
    }
    (lo, hi)
}
