//! A reusable chi-square goodness-of-fit harness for direction samplers
//! (after Mitsuba's `chi2.py` and pbrt's `bsdfs_test.cpp`).
//!
//! The sphere is cut into `n_theta x n_phi` cells of a [`SphereBinning`]: polar
//! angle measured from a chosen *pole* (put it on the lobe's peak), with polar edges
//! placed by a warp that gives both a sharp lobe (scale `beta`) and the rest of the
//! sphere enough cells. The expected probability of each cell is the pdf integrated by
//! adaptive Gauss-Legendre cubature in `(theta, phi)` with the exact solid-angle
//! element `sin theta dtheta dphi`; cells with expected count below a threshold are
//! pooled (Mitsuba's rule), and Pearson's statistic is compared with the chi-square
//! distribution through the regularised incomplete gamma function.
//!
//! Test support only: nothing in the pipeline calls it. It is public (and tiny) so
//! that unit tests of any module and integration tests can share it.

use crate::rng::Pcg32;
use glam::{DVec3, Vec3};
use std::f64::consts::PI;

/// Cells of the sphere in polar coordinates about a pole.
#[derive(Clone, Debug)]
pub struct SphereBinning {
    pole: DVec3,
    t1: DVec3,
    t2: DVec3,
    n_theta: usize,
    n_phi: usize,
    beta: f64,
    theta_edges: Vec<f64>,
}

impl SphereBinning {
    /// Cells about `pole` (unit). `reference` fixes azimuth 0 (it is projected onto
    /// the plane normal to `pole`; any direction not parallel to it works) and azimuth
    /// cells are *centred* on it, so a lobe stretched along `reference` falls in the
    /// middle of a cell column rather than on an edge. `beta` is the angular scale of
    /// the sharp part of the polar warp, in radians (`beta ~ 2 alpha` for a GGX lobe;
    /// use 1 for smooth densities). Half of the polar cells resolve angles around
    /// `beta`, half are equal-area over the sphere.
    pub fn new(pole: Vec3, reference: Vec3, n_theta: usize, n_phi: usize, beta: f64) -> Self {
        assert!(n_theta >= 2 && n_phi >= 2 && beta > 0.0);
        let pole = pole.as_dvec3().normalize();
        let mut r = reference.as_dvec3();
        r -= pole * pole.dot(r);
        if r.length_squared() < 1e-12 {
            r = pole.any_orthonormal_vector();
        }
        let t1 = r.normalize();
        let t2 = pole.cross(t1);
        let mut b = SphereBinning {
            pole,
            t1,
            t2,
            n_theta,
            n_phi,
            beta,
            theta_edges: Vec::new(),
        };
        b.theta_edges = (0..=n_theta)
            .map(|i| b.invert_warp(i as f64 / n_theta as f64))
            .collect();
        b
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.n_theta * self.n_phi
    }

    /// Never true (there is at least a 2x2 grid); present for clippy's sake.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Polar warp `[0, pi] -> [0, 1]`, monotone: half a stereographic map of scale
    /// `beta`, half the equal-area map `(1 - cos theta) / 2`.
    fn warp(&self, theta: f64) -> f64 {
        let r2 = {
            let t = (0.5 * theta).tan();
            t * t
        };
        let sharp = if r2.is_finite() {
            r2 / (r2 + self.beta * self.beta)
        } else {
            1.0
        };
        let area = 0.5 * (1.0 - theta.cos());
        0.5 * sharp + 0.5 * area
    }

    fn invert_warp(&self, u: f64) -> f64 {
        if u <= 0.0 {
            return 0.0;
        }
        if u >= 1.0 {
            return PI;
        }
        let (mut lo, mut hi) = (0.0f64, PI);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if self.warp(mid) < u {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// `(theta, phi)` of a direction, `phi` in `[-dphi/2, 2 pi - dphi/2)`.
    fn angles(&self, d: DVec3) -> (f64, f64) {
        let (x, y, z) = (d.dot(self.t1), d.dot(self.t2), d.dot(self.pole));
        let theta = (x * x + y * y).sqrt().atan2(z);
        let half = PI / self.n_phi as f64;
        let mut phi = y.atan2(x);
        if phi < -half {
            phi += 2.0 * PI;
        }
        (theta, phi)
    }

    fn direction(&self, theta: f64, phi: f64) -> DVec3 {
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = phi.sin_cos();
        self.t1 * (st * cp) + self.t2 * (st * sp) + self.pole * ct
    }

    /// The cell index of direction `d`, or `None` if `d` is not finite or zero.
    pub fn cell_of(&self, d: Vec3) -> Option<usize> {
        let d = d.as_dvec3();
        if !d.is_finite() || d.length_squared() == 0.0 {
            return None;
        }
        let (theta, phi) = self.angles(d);
        let it = ((self.warp(theta) * self.n_theta as f64) as usize).min(self.n_theta - 1);
        let dphi = 2.0 * PI / self.n_phi as f64;
        let ip = (((phi + 0.5 * dphi) / dphi) as usize).min(self.n_phi - 1);
        Some(it * self.n_phi + ip)
    }

    /// The probability of every cell under `pdf` (per unit solid angle), by adaptive
    /// cubature with absolute tolerance `tol` per cell.
    pub fn integrate(&self, pdf: &dyn Fn(Vec3) -> f64, tol: f64) -> Vec<f64> {
        let dphi = 2.0 * PI / self.n_phi as f64;
        let f = |theta: f64, phi: f64| pdf(self.direction(theta, phi).as_vec3()) * theta.sin();
        let mut out = Vec::with_capacity(self.len());
        for it in 0..self.n_theta {
            let (t0, t1) = (self.theta_edges[it], self.theta_edges[it + 1]);
            for ip in 0..self.n_phi {
                let p0 = (ip as f64 - 0.5) * dphi;
                let p1 = p0 + dphi;
                let q = gauss_cell(&f, t0, t1, p0, p1);
                out.push(adaptive(&f, t0, t1, p0, p1, q, tol, 0));
            }
        }
        out
    }
}

/// 5-point Gauss-Legendre nodes and weights on [-1, 1] (odd, so the centre is a node).
const GL_X: [f64; 5] = [
    -0.906_179_845_938_664,
    -0.538_469_310_105_683,
    0.0,
    0.538_469_310_105_683,
    0.906_179_845_938_664,
];
const GL_W: [f64; 5] = [
    0.236_926_885_056_189,
    0.478_628_670_499_366,
    0.568_888_888_888_889,
    0.478_628_670_499_366,
    0.236_926_885_056_189,
];
const MAX_DEPTH: u32 = 9;

fn gauss_cell(f: &dyn Fn(f64, f64) -> f64, t0: f64, t1: f64, p0: f64, p1: f64) -> f64 {
    let (tm, th) = (0.5 * (t0 + t1), 0.5 * (t1 - t0));
    let (pm, ph) = (0.5 * (p0 + p1), 0.5 * (p1 - p0));
    let mut s = 0.0;
    for i in 0..5 {
        let t = tm + th * GL_X[i];
        for j in 0..5 {
            s += GL_W[i] * GL_W[j] * f(t, pm + ph * GL_X[j]);
        }
    }
    s * th * ph
}

#[allow(clippy::too_many_arguments)]
fn adaptive(f: &dyn Fn(f64, f64) -> f64, t0: f64, t1: f64, p0: f64, p1: f64, whole: f64, tol: f64, depth: u32) -> f64 {
    let (tm, pm) = (0.5 * (t0 + t1), 0.5 * (p0 + p1));
    let subs = [(t0, tm, p0, pm), (t0, tm, pm, p1), (tm, t1, p0, pm), (tm, t1, pm, p1)];
    let q: Vec<f64> = subs.iter().map(|&(a, b, c, d)| gauss_cell(f, a, b, c, d)).collect();
    let split: f64 = q.iter().sum();
    if depth >= MAX_DEPTH || (split - whole).abs() <= tol {
        return split;
    }
    subs.iter()
        .zip(&q)
        .map(|(&(a, b, c, d), &qi)| adaptive(f, a, b, c, d, qi, 0.5 * tol, depth + 1))
        .sum()
}

/// The outcome of one chi-square test.
#[derive(Clone, Debug)]
pub struct Chi2Outcome {
    /// Pearson's statistic over the (pooled) cells.
    pub statistic: f64,
    /// Degrees of freedom: cells used minus one.
    pub dof: usize,
    /// Upper-tail probability of `statistic` under the chi-square law with `dof`.
    pub p_value: f64,
    /// The pdf's integral over the sphere (should be 1).
    pub total_mass: f64,
    /// Samples the sampler returned `None` for.
    pub failed: usize,
    /// Samples that were not finite or zero-length (always a bug).
    pub invalid: usize,
    /// Samples that fell in a cell of zero expected probability (always a bug).
    pub in_empty_cells: u64,
    /// How many cells were pooled for having too small an expected count.
    pub pooled: usize,
}

impl Chi2Outcome {
    /// True when the sampler matches the pdf at significance level `alpha` (one test)
    /// and nothing invalid happened.
    pub fn passes(&self, alpha: f64) -> bool {
        self.invalid == 0 && self.in_empty_cells == 0 && self.p_value > alpha
    }
}

/// Run a chi-square test: draw `n_samples` directions with `sample` (a `None` is a
/// failed sample; it still counts towards the expectation, so a sampler that fails
/// where its pdf has mass is detected), histogram them in `binning`, integrate `pdf`
/// (per unit solid angle, over the whole sphere) over the cells, pool cells whose
/// expected count is below `min_expected` (5 is customary) and compute Pearson's
/// statistic.
pub fn chi2_test(
    binning: &SphereBinning,
    n_samples: usize,
    rng: &mut Pcg32,
    mut sample: impl FnMut(&mut Pcg32) -> Option<Vec3>,
    pdf: impl Fn(Vec3) -> f64,
    min_expected: f64,
) -> Chi2Outcome {
    let mut observed = vec![0u64; binning.len()];
    let (mut failed, mut invalid) = (0, 0);
    for _ in 0..n_samples {
        match sample(rng) {
            None => failed += 1,
            Some(d) => match binning.cell_of(d) {
                Some(c) => observed[c] += 1,
                None => invalid += 1,
            },
        }
    }
    let mass = binning.integrate(&pdf, 1e-3 / n_samples as f64);
    let total_mass: f64 = mass.iter().sum();
    let expected: Vec<f64> = mass.iter().map(|m| m * n_samples as f64).collect();
    let (statistic, dof, pooled, in_empty_cells) = pearson(&observed, &expected, min_expected);
    let p_value = chi2_sf(statistic, dof as f64);
    Chi2Outcome {
        statistic,
        dof,
        p_value,
        total_mass,
        failed,
        invalid,
        in_empty_cells,
        pooled,
    }
}

/// Pearson's statistic with Mitsuba's pooling: cells of expected count below
/// `min_expected` are merged into one pooled cell (dropped if the pool is still
/// below the threshold, together with its observations; observations in cells of
/// exactly zero expectation are reported separately). Returns
/// `(statistic, dof, pooled cells, observations in zero-expectation cells)`.
pub fn pearson(observed: &[u64], expected: &[f64], min_expected: f64) -> (f64, usize, usize, u64) {
    let (mut stat, mut cells, mut pooled) = (0.0, 0usize, 0usize);
    let (mut pool_o, mut pool_e, mut empty) = (0.0f64, 0.0f64, 0u64);
    for (&o, &e) in observed.iter().zip(expected) {
        if e <= 0.0 {
            empty += o;
        } else if e < min_expected {
            pool_o += o as f64;
            pool_e += e;
            pooled += 1;
        } else {
            let d = o as f64 - e;
            stat += d * d / e;
            cells += 1;
        }
    }
    if pool_e >= min_expected {
        let d = pool_o - pool_e;
        stat += d * d / pool_e;
        cells += 1;
    } else if pool_o > 3.0 * min_expected.max(1.0) {
        // Far more samples than the pooled cells' tiny expectation: count it anyway so
        // that a sampler leaking into low-density regions is not silently ignored.
        let d = pool_o - pool_e.max(1e-300);
        stat += d * d / pool_e.max(1e-300);
        cells += 1;
    }
    (stat, cells.saturating_sub(1).max(1), pooled, empty)
}

/// The Sidak-corrected per-test significance level for `n_tests` tests at family
/// level `alpha`: `1 - (1 - alpha)^(1 / n_tests)`.
pub fn sidak_alpha(alpha: f64, n_tests: usize) -> f64 {
    1.0 - (1.0 - alpha).powf(1.0 / n_tests as f64)
}

/// Upper tail of the chi-square distribution: `P(X > x)` for `dof` degrees of
/// freedom, `Q(dof / 2, x / 2)`.
pub fn chi2_sf(x: f64, dof: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    gamma_q(0.5 * dof, 0.5 * x)
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, 9 terms; about 15 digits).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection formula.
        return (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised lower incomplete gamma `P(a, x)`.
pub fn gamma_p(a: f64, x: f64) -> f64 {
    1.0 - gamma_q(a, x)
}

/// Regularised upper incomplete gamma `Q(a, x) = 1 - P(a, x)`: the power series of
/// `P` for `x < a + 1`, else the continued fraction of `Q` (modified Lentz).
pub fn gamma_q(a: f64, x: f64) -> f64 {
    assert!(a > 0.0);
    if x <= 0.0 {
        return 1.0;
    }
    let ln_pre = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // P = e^-x x^a / Gamma(a + 1) * sum_n x^n / ((a + 1) ... (a + n)).
        let (mut term, mut sum, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..10_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        1.0 - sum * ln_pre.exp()
    } else {
        // Q = e^-x x^a / Gamma(a) * 1 / (x + 1 - a - 1 (1 - a) / (x + 3 - a - ...)).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        ln_pre.exp() * h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn incomplete_gamma_known_values() {
        // Gamma(5) = 24, Gamma(0.5) = sqrt(pi).
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
        assert!((ln_gamma(0.5) - PI.sqrt().ln()).abs() < 1e-12);
        // dof 2: P(X > x) = exp(-x / 2) exactly.
        for x in [0.1, 1.0, 5.0, 30.0] {
            assert!((chi2_sf(x, 2.0) - (-0.5 * x).exp()).abs() < 1e-12, "{x}");
        }
        // Q(1/2, x) = erfc(sqrt(x)); erfc(1) = 0.157299207050285.
        assert!((gamma_q(0.5, 1.0) - 0.157_299_207_050_285).abs() < 1e-12);
        // Tabulated chi-square quantiles: 95% of dof 10 at 18.307, 99% of dof 100 at
        // 135.807, 99.9% of dof 799 at about 927.6 (R: qchisq(0.999, 799) = 927.62).
        assert!((chi2_sf(18.307, 10.0) - 0.05).abs() < 1e-4);
        assert!((chi2_sf(135.807, 100.0) - 0.01).abs() < 1e-4);
        assert!((chi2_sf(927.62, 799.0) - 0.001).abs() < 1e-4);
        assert!((gamma_p(3.0, 2.0) + gamma_q(3.0, 2.0) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn binning_cells_cover_the_sphere_with_exact_solid_angle() {
        let b = SphereBinning::new(Vec3::new(0.2, -0.3, 0.9).normalize(), Vec3::X, 20, 40, 0.01);
        let area: f64 = b.integrate(&|_| 1.0, 1e-9).iter().sum();
        assert!((area - 4.0 * PI).abs() < 1e-9, "{area}");
        // Cells from cell_of agree with the cells' angular ranges.
        let mut rng = Pcg32::new(3, 4);
        for _ in 0..1000 {
            let d = crate::sampling::sample_uniform_sphere(rng.next_f32(), rng.next_f32());
            let c = b.cell_of(d).unwrap();
            let (theta, _) = b.angles(d.as_dvec3());
            let it = c / 40;
            assert!(theta >= b.theta_edges[it] - 1e-9 && theta <= b.theta_edges[it + 1] + 1e-9);
        }
    }

    #[test]
    fn uniform_sphere_passes_and_a_wrong_pdf_fails() {
        let b = SphereBinning::new(Vec3::Z, Vec3::X, 10, 20, 1.0);
        let sample = |r: &mut Pcg32| Some(crate::sampling::sample_uniform_sphere(r.next_f32(), r.next_f32()));
        let ok = chi2_test(&b, 200_000, &mut Pcg32::new(1, 1), sample, |_| 0.25 / PI, 5.0);
        assert!(ok.passes(0.001), "{ok:?}");
        // A density 5% too high on the upper half and 5% too low on the lower half.
        let wrong = |d: Vec3| 0.25 / PI * if d.z > 0.0 { 1.05 } else { 0.95 };
        let bad = chi2_test(&b, 200_000, &mut Pcg32::new(1, 1), sample, wrong, 5.0);
        assert!(!bad.passes(0.001), "{bad:?}");
    }
}
