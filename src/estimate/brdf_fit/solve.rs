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
    /// The sum of squares without a lobe and without the predicted diffuse variation taken
    /// out: the view-dependent variance the lobe's share is measured against.
    pub(super) sll_plain: f64,
    /// Sum of the split-half products of the centred `A`.
    pub(super) saa: f64,
    /// Sum of the split-half products of the centred `A` and `L - B`.
    pub(super) sal: f64,
    /// Per jackknife group of elements ([`JACKKNIFE_GROUPS`]): that group's share of
    /// `(S_al, S_aa, S_ll)`.
    pub(super) groups: [[f64; 3]; JACKKNIFE_GROUPS],
}

/// The stored observations grouped by element ([`ObjectBrdfFit::layout`]).
pub(super) struct Layout {
    /// Per distinct element, its number of stored observations.
    pub(super) counts: Vec<u32>,
    /// Per stored observation, the index of its element.
    pub(super) slot: Vec<usize>,
    /// Per stored observation, its predicted diffuse radiance `rho_e D` in the two halves,
    /// each centred by its element's mean and scaled by its reliability.
    pub(super) diffuse: Vec<[Rgb; 2]>,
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
    /// observations (`layout`): the observed radiance less each half's `B` and predicted
    /// diffuse radiance, and each half's `A`, centred by element means; `F0 = S_al / S_aa`
    /// clamped to `[0, F0_MAX]`, and the residual `S_ll - 2 F0 S_al + F0^2 S_aa`.
    pub(super) fn solve(&self, phi: f32, layout: &Layout, radiance_of: &dyn Fn(u32) -> Rgb) -> Solve {
        let Layout { counts, slot, diffuse } = layout;
        let ab = self.gather(phi, radiance_of);
        // Per observation and half: the radiance less B and the predicted diffuse radiance
        // (`l`), A (`a`) and the predicted diffuse radiance (`q`).
        type D3 = glam::DVec3;
        let la: Vec<[(D3, D3, D3); 2]> = self
            .stored
            .iter()
            .zip(&ab)
            .zip(diffuse)
            .map(|((s, h), q)| {
                let l = s.radiance.as_dvec3();
                std::array::from_fn(|k| {
                    let q = q[k].as_dvec3();
                    (l - h[k].1.as_dvec3() - q, h[k].0.as_dvec3(), q)
                })
            })
            .collect();
        // Element means of each half's l and A (q is centred already).
        let mut mean = vec![[(D3::ZERO, D3::ZERO); 2]; counts.len()];
        for (v, &i) in la.iter().zip(slot) {
            for k in 0..2 {
                mean[i][k].0 += v[k].0;
                mean[i][k].1 += v[k].1;
            }
        }
        for (m, &c) in mean.iter_mut().zip(counts) {
            for h in m.iter_mut() {
                h.0 /= c as f64;
                h.1 /= c as f64;
            }
        }
        // Cross products of the two independent halves: the Monte Carlo noise of A, B and D
        // averages out of every sum instead of inflating it (a plain least squares on noisy
        // regressors would dilute F0 towards 0 and favour the roughness with least noise).
        let (mut sal, mut saa, mut sll, mut sll_plain) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut groups = [[0.0f64; 3]; JACKKNIFE_GROUPS];
        for ((s, v), &i) in self.stored.iter().zip(&la).zip(slot) {
            if counts[i] < 2 {
                continue;
            }
            let g = (crate::rng::splitmix64(s.element as u64) % JACKKNIFE_GROUPS as u64) as usize;
            let (sal0, saa0, sll0) = (sal, saa, sll);
            let m = &mean[i];
            let (l1, a1) = (v[0].0 - m[0].0, v[0].1 - m[0].1);
            let (l2, a2) = (v[1].0 - m[1].0, v[1].1 - m[1].1);
            sal += 0.5 * (a1.dot(l2) + a2.dot(l1));
            saa += a1.dot(a2);
            sll += l1.dot(l2);
            let p1 = l1 + v[0].2;
            let p2 = l2 + v[1].2;
            sll_plain += p1.dot(p2);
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
            sll_plain,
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
        layout: &Layout,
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
                let r = self.solve(phi, layout, radiance_of);
                let at = points.partition_point(|p| p.0 < phi);
                points.insert(at, (phi, r));
            }
        }
        points
    }
}
