//! The split-half least squares of the specular amount at one roughness, and the search
//! for the roughness of least residual: the grid, bisections of the bracket around its
//! minimum, then a parabola (module docs of [`super`], "Eliminating the albedo").

use super::jackknife::JACKKNIFE_GROUPS;
#[cfg(doc)]
use super::BrdfFitOptions;
use super::{ObjectBrdfFit, F0_MAX};
use crate::Rgb;

/// Per-roughness sums of the split-half least squares ([`ObjectBrdfFit::solve`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct Solve {
    /// Best normal-incidence reflectance, in `[0, F0_MAX]`.
    pub(super) f0: f64,
    /// Residual sum of squares at `f0`.
    pub(super) cost: f64,
    /// Residual sum of squares without a lobe (`F0 = 0`).
    pub(super) sll: f64,
    /// Sum of the split-half products of the centred `A`.
    pub(super) saa: f64,
    /// Sum of the split-half products of the centred `A` and `L - B`.
    pub(super) sal: f64,
    /// Per jackknife group of elements ([`JACKKNIFE_GROUPS`]): that group's share of
    /// `(S_al, S_aa, S_ll)`.
    pub(super) groups: [[f64; 3]; JACKKNIFE_GROUPS],
}

/// `(F0, cost)` from the sums `(S_al, S_aa, S_ll)`.
pub(super) fn f0_and_cost([sal, saa, sll]: [f64; 3]) -> (f64, f64) {
    let f0 = if saa > 0.0 {
        (sal / saa).clamp(0.0, F0_MAX as f64)
    } else {
        0.0
    };
    (f0, (sll - 2.0 * f0 * sal + f0 * f0 * saa).max(0.0))
}

/// The index in `0..n` of least `cost` (the first of equal ones); `None` when `n` is 0.
pub(super) fn argmin(n: usize, cost: impl Fn(usize) -> f64) -> Option<usize> {
    (0..n).min_by(|&a, &b| cost(a).total_cmp(&cost(b)))
}

/// The grid index of least cost and the parabola-refined roughness (clamped to the
/// neighbours' interval; the grid value itself at the ends or without curvature).
pub(super) fn refine_minimum(grid: &[f32], cost: &[f64]) -> Option<(usize, f32)> {
    let k = argmin(cost.len(), |i| cost[i])?;
    if k == 0 || k + 1 >= cost.len() {
        return Some((k, grid[k]));
    }
    let (x0, y0) = (grid[k - 1] as f64, cost[k - 1]);
    let (x1, y1) = (grid[k] as f64, cost[k]);
    let (x2, y2) = (grid[k + 1] as f64, cost[k + 1]);
    let d01 = (y1 - y0) / (x1 - x0);
    let d12 = (y2 - y1) / (x2 - x1);
    let c2 = (d12 - d01) / (x2 - x0);
    if c2 > 0.0 {
        let c1 = d01 - c2 * (x0 + x1);
        Some((k, (-c1 / (2.0 * c2)).clamp(x0, x2) as f32))
    } else {
        Some((k, grid[k]))
    }
}

/// Linear interpolation of `values` over the ascending `grid` at `x` (clamped).
pub(super) fn interpolate(grid: &[f32], values: &[f64], x: f32) -> f64 {
    let i = grid.partition_point(|&g| g < x);
    if i == 0 {
        return values[0];
    }
    if i >= grid.len() {
        return values[grid.len() - 1];
    }
    let t = ((x - grid[i - 1]) / (grid[i] - grid[i - 1])) as f64;
    values[i - 1] * (1.0 - t) + values[i] * t
}

impl ObjectBrdfFit {
    /// The split-half least squares at roughness `phi` over the elements with at least two
    /// observations (`slot[i]` the element index of stored observation `i`, `counts` the
    /// observations per element): centred by element means, `F0 = S_al / S_aa` clamped to
    /// `[0, F0_MAX]`, and the residual `S_ll - 2 F0 S_al + F0^2 S_aa`.
    pub(super) fn solve(&self, phi: f32, counts: &[u32], slot: &[usize], radiance_of: &dyn Fn(u32) -> Rgb) -> Solve {
        let ab = self.gather(phi, radiance_of);
        // Element means of L and of each half's A and B.
        type D3 = glam::DVec3;
        let mut mean = vec![[D3::ZERO; 5]; counts.len()];
        for ((s, h), &i) in self.stored.iter().zip(&ab).zip(slot) {
            mean[i][0] += s.radiance.as_dvec3();
            mean[i][1] += h[0].0.as_dvec3();
            mean[i][2] += h[0].1.as_dvec3();
            mean[i][3] += h[1].0.as_dvec3();
            mean[i][4] += h[1].1.as_dvec3();
        }
        for (m, &c) in mean.iter_mut().zip(counts) {
            for v in m.iter_mut() {
                *v /= c as f64;
            }
        }
        // Cross products of the two independent halves: the Monte Carlo noise of A and B
        // averages out of every sum instead of inflating it (a plain least squares on noisy
        // regressors would dilute F0 towards 0 and favour the roughness with least noise).
        let (mut sal, mut saa, mut sll) = (0.0f64, 0.0f64, 0.0f64);
        let mut groups = [[0.0f64; 3]; JACKKNIFE_GROUPS];
        for ((s, h), &i) in self.stored.iter().zip(&ab).zip(slot) {
            if counts[i] < 2 {
                continue;
            }
            let g = (crate::rng::splitmix64(s.element as u64) % JACKKNIFE_GROUPS as u64) as usize;
            let (sal0, saa0, sll0) = (sal, saa, sll);
            let m = &mean[i];
            let dl = s.radiance.as_dvec3() - m[0];
            let l1 = dl - (h[0].1.as_dvec3() - m[2]);
            let l2 = dl - (h[1].1.as_dvec3() - m[4]);
            let a1 = h[0].0.as_dvec3() - m[1];
            let a2 = h[1].0.as_dvec3() - m[3];
            sal += 0.5 * (a1.dot(l2) + a2.dot(l1));
            saa += a1.dot(a2);
            sll += l1.dot(l2);
            let gs = &mut groups[g];
            gs[0] += sal - sal0;
            gs[1] += saa - saa0;
            gs[2] += sll - sll0;
        }
        let (f0, cost) = f0_and_cost([sal, saa, sll]);
        Solve {
            f0,
            cost,
            sll,
            saa,
            sal,
            groups,
        }
    }

    /// The grid's solves with the bracket around the least cost bisected
    /// [`BrdfFitOptions::refine_steps`] times (midpoints between the best point and its
    /// neighbours, each step halving the bracket), ascending in roughness: the points the
    /// parabola is fitted through then lie on one side of the kink where the specular amount
    /// reaches its bound.
    pub(super) fn bisect_around_minimum(
        &self,
        solved: &[Solve],
        counts: &[u32],
        slot: &[usize],
        radiance_of: &dyn Fn(u32) -> Rgb,
    ) -> Vec<(f32, Solve)> {
        let grid = &self.opts.roughness_grid;
        let mut points: Vec<(f32, Solve)> = grid.iter().copied().zip(solved.iter().copied()).collect();
        for _ in 0..self.opts.refine_steps {
            let Some(k) = argmin(points.len(), |i| points[i].1.cost) else {
                break;
            };
            let mut mids = Vec::new();
            if k > 0 {
                mids.push(0.5 * (points[k - 1].0 + points[k].0));
            }
            if k + 1 < points.len() {
                mids.push(0.5 * (points[k].0 + points[k + 1].0));
            }
            for phi in mids {
                let r = self.solve(phi, counts, slot, radiance_of);
                let at = points.partition_point(|p| p.0 < phi);
                points.insert(at, (phi, r));
            }
        }
        points
    }
}
