//! Sampling routines (warps from the unit square) and their densities, pbrt style.
//!
//! Every warp comes as a triple: `sample_*` maps uniforms in `[0, 1)` to a point,
//! `*_pdf` gives the density of that point in the measure the doc comment states
//! (solid angle for directions, area for triangles), and, where cheap, `invert_*` maps
//! the point back to the uniforms (for tests and for sample reuse).
//!
//! Directions produced here are in a **local frame** whose `z` axis is the shading
//! normal; [`ShadingFrame`] converts to and from world space. Angles are handled with
//! dot products; the only trigonometric calls are the azimuths' `sin_cos`.
//!
//! The module also holds [`chi2`], the reusable chi-square goodness-of-fit harness that
//! tests every direction sampler of the crate against its pdf (pbrt's `bsdfs_test.cpp`,
//! Mitsuba's `chi2.py`).

// `!(x > 0.0)` is deliberate throughout: it is also true for NaN, which must fail too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use glam::Vec3;
use std::f32::consts::{FRAC_1_PI, PI};

/// An orthonormal, right-handed shading frame `(t1, t2, n)`: `t1 x t2 = n`.
///
/// Built as in the supplement's eqs. 6-8, so that directions sampled here agree
/// bit-for-bit with any other implementation of that construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadingFrame {
    /// First tangent, `t1 = t2 x n`.
    pub t1: Vec3,
    /// Second tangent (eq. 7).
    pub t2: Vec3,
    /// The shading normal (eq. 8: `t3 = n`), the local `z` axis.
    pub n: Vec3,
}

impl ShadingFrame {
    /// The frame of unit normal `n` (eqs. 6-8): `t2 = (-ny, nx, 0) / |.|` when
    /// `|nx| > |nz|`, else `(0, -nz, ny) / |.|`; `t1 = t2 x n`.
    ///
    /// `n` must be a unit vector. The branch keeps the vector that is normalised away
    /// from zero length: in the first branch its length is at least `|nx| > 0`; in the
    /// else branch `ny^2 + nz^2 = 0` would force `nx = 0` too, i.e. `n = 0`.
    #[inline]
    pub fn from_normal(n: Vec3) -> Self {
        let t2 = if n.x.abs() > n.z.abs() {
            Vec3::new(-n.y, n.x, 0.0)
        } else {
            Vec3::new(0.0, -n.z, n.y)
        }
        .normalize();
        let t1 = t2.cross(n);
        ShadingFrame { t1, t2, n }
    }

    /// Local coordinates `(x, y, z)` (z along the normal) to world space.
    #[inline]
    pub fn to_world(&self, local: Vec3) -> Vec3 {
        self.t1 * local.x + self.t2 * local.y + self.n * local.z
    }

    /// World space to local coordinates (z along the normal).
    #[inline]
    pub fn to_local(&self, world: Vec3) -> Vec3 {
        Vec3::new(world.dot(self.t1), world.dot(self.t2), world.dot(self.n))
    }
}

/// Cosine-weighted hemisphere direction in the local frame (supplement eq. 9):
/// `s = (sqrt(u1) cos 2 pi u2, sqrt(u1) sin 2 pi u2, sqrt(max(0, 1 - s1^2 - s2^2)))`.
/// Density [`cosine_hemisphere_pdf`] per unit solid angle.
#[inline]
pub fn sample_cosine_hemisphere(u1: f32, u2: f32) -> Vec3 {
    let r = u1.sqrt();
    let (s, c) = (2.0 * PI * u2).sin_cos();
    let (x, y) = (r * c, r * s);
    // 1 - u1 is more accurate than 1 - x^2 - y^2 and equal in exact arithmetic.
    let z = (1.0 - u1).max(0.0).sqrt();
    Vec3::new(x, y, z)
}

/// Density of [`sample_cosine_hemisphere`] per unit solid angle: `max(cos_theta, 0) / pi`
/// (zero on the lower hemisphere, so it integrates to 1 over the whole sphere).
#[inline]
pub fn cosine_hemisphere_pdf(cos_theta: f32) -> f32 {
    cos_theta.max(0.0) * FRAC_1_PI
}

/// The uniforms `(u1, u2)` that [`sample_cosine_hemisphere`] maps to the local direction
/// `w` (upper hemisphere, unit length). Uses `atan2` (not for hot paths).
pub fn invert_cosine_hemisphere_sample(w: Vec3) -> (f32, f32) {
    let u1 = (w.x * w.x + w.y * w.y).min(1.0);
    let mut u2 = w.y.atan2(w.x) / (2.0 * PI);
    if u2 < 0.0 {
        u2 += 1.0;
    }
    (u1, u2)
}

/// A GGX (Trowbridge-Reitz) half vector in the local frame, distributed with density
/// `D(h) cos(theta_h)` per unit solid angle (supplement eq. 10): azimuth `2 pi u1` and
/// `cos theta = sqrt((1 - u2) / (1 + (alpha^2 - 1) u2))`.
///
/// No `acos`: `sin^2 theta = alpha^2 u2 / (1 + (alpha^2 - 1) u2)` is computed directly,
/// which stays accurate for tiny `alpha` where `1 - cos^2` would cancel. The denominator is
/// evaluated as `(1 - u2) + alpha^2 u2` (exact `1 - u2`), not as `1 + (alpha^2 - 1) u2`:
/// there `alpha^2 - 1` rounds away the `alpha^2` below `2^-24` (roughness below 0.0156),
/// and for `u2` near 1 the half vector came out with length up to 1.08 (`cos^2` clamped to
/// 1 plus a non-zero `sin^2`); smooth surfaces near roughness 0.05 were off by up to a few
/// per cent in that corner too.
#[inline]
pub fn sample_ggx_half(alpha: f32, u1: f32, u2: f32) -> Vec3 {
    let a2 = alpha * alpha;
    let den = (1.0 - u2) + a2 * u2;
    let cos2 = ((1.0 - u2) / den).clamp(0.0, 1.0);
    let sin2 = (a2 * u2 / den).clamp(0.0, 1.0);
    let (cos_t, sin_t) = (cos2.sqrt(), sin2.sqrt());
    let (s, c) = (2.0 * PI * u1).sin_cos();
    Vec3::new(sin_t * c, sin_t * s, cos_t)
}

/// GGX normal distribution `D = alpha^2 / (pi ((cos_h)^2 (alpha^2 - 1) + 1)^2)`, per unit
/// solid angle of the half vector (so `D cos_h` integrates to 1 over the hemisphere).
///
/// The bracket is evaluated as `(1 - c)(1 + c) + alpha^2 c^2`, equal in exact arithmetic
/// and free of cancellation near `c = 1`. When the caller has `sin^2 theta_h` from a
/// cross product, [`ggx_d_sin_cos`] is more accurate still.
#[inline]
pub fn ggx_d(alpha: f32, cos_h: f32) -> f32 {
    let c = cos_h;
    ggx_d_sin_cos(alpha, ((1.0 - c) * (1.0 + c)).max(0.0), c * c)
}

/// GGX `D` from `sin^2 theta_h` and `cos^2 theta_h` separately:
/// `alpha^2 / (pi (sin2 + alpha^2 cos2)^2)`. Passing `sin2 = |n x h|^2` keeps full
/// relative precision for half vectors within `alpha << 1e-3` of the normal, where
/// `1 - cos^2` in `f32` would round to zero.
#[inline]
pub fn ggx_d_sin_cos(alpha: f32, sin2: f32, cos2: f32) -> f32 {
    let a2 = alpha * alpha;
    let t = sin2 + a2 * cos2;
    a2 / (PI * t * t)
}

/// The uniforms `(u1, u2)` that [`sample_ggx_half`] maps to the local half vector `h`
/// (upper hemisphere, unit length). Uses `atan2` (not for hot paths).
pub fn invert_ggx_half_sample(alpha: f32, h: Vec3) -> (f32, f32) {
    let a2 = alpha * alpha;
    let sin2 = h.x * h.x + h.y * h.y;
    let cos2 = h.z * h.z;
    // From cos2 (1 + (a2 - 1) u2) = 1 - u2: u2 = sin2 / (sin2 + a2 cos2).
    let u2 = sin2 / (sin2 + a2 * cos2);
    let mut u1 = h.y.atan2(h.x) / (2.0 * PI);
    if u1 < 0.0 {
        u1 += 1.0;
    }
    (u1, u2)
}

/// A uniformly distributed direction on the unit sphere. Density [`uniform_sphere_pdf`].
#[inline]
pub fn sample_uniform_sphere(u1: f32, u2: f32) -> Vec3 {
    let z = 1.0 - 2.0 * u1;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (s, c) = (2.0 * PI * u2).sin_cos();
    Vec3::new(r * c, r * s, z)
}

/// Density of [`sample_uniform_sphere`] per unit solid angle: `1 / (4 pi)`.
#[inline]
pub fn uniform_sphere_pdf() -> f32 {
    0.25 * FRAC_1_PI
}

/// A uniformly distributed direction on the upper (`z >= 0`) unit hemisphere.
/// Density [`uniform_hemisphere_pdf`].
#[inline]
pub fn sample_uniform_hemisphere(u1: f32, u2: f32) -> Vec3 {
    let z = 1.0 - u1;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (s, c) = (2.0 * PI * u2).sin_cos();
    Vec3::new(r * c, r * s, z)
}

/// Density of [`sample_uniform_hemisphere`] per unit solid angle: `1 / (2 pi)` on the
/// upper hemisphere (callers check the side themselves).
#[inline]
pub fn uniform_hemisphere_pdf() -> f32 {
    0.5 * FRAC_1_PI
}

/// Uniform barycentric coordinates `(b0, b1, b2)` on a triangle (for area lights): the
/// point `b0 p0 + b1 p1 + b2 p2` is uniform in area, density [`triangle_pdf`].
///
/// Uses the square-root warp `b0 = 1 - sqrt(u1)`, `b1 = u2 sqrt(u1)` (Shirley 1990 /
/// Turk 1990), so `b0, b1, b2 >= 0` and they sum to 1.
#[inline]
pub fn sample_triangle(u1: f32, u2: f32) -> (f32, f32, f32) {
    let su = u1.sqrt();
    let b0 = 1.0 - su;
    let b1 = u2 * su;
    let b2 = (1.0 - b0 - b1).max(0.0);
    (b0, b1, b2)
}

/// Density of [`sample_triangle`] per unit **area**: `1 / area` (0 for a degenerate
/// triangle). Convert to solid angle with `pdf_area * dist^2 / |cos_light|`.
#[inline]
pub fn triangle_pdf(area: f32) -> f32 {
    if area > 0.0 {
        1.0 / area
    } else {
        0.0
    }
}

/// The uniforms that [`sample_triangle`] maps to barycentrics `(b0, b1, _)`.
pub fn invert_triangle_sample(b0: f32, b1: f32) -> (f32, f32) {
    let su = 1.0 - b0;
    let u1 = su * su;
    let u2 = if su > 0.0 { b1 / su } else { 0.0 };
    (u1, u2)
}

/// Veach's power heuristic with exponent 2, the MIS weight of a sample drawn from
/// strategy `a` when strategy `b` could also have drawn it (one sample each):
/// `pdf_a^2 / (pdf_a^2 + pdf_b^2)`.
///
/// Computed from the ratio, so huge pdfs (near-specular lobes) do not overflow; an
/// infinite `pdf_a` (a delta strategy) gives 1 and `pdf_a == 0` gives 0.
#[inline]
pub fn mis_power(pdf_a: f32, pdf_b: f32) -> f32 {
    if !(pdf_a > 0.0) {
        return 0.0;
    }
    if pdf_a.is_infinite() {
        return if pdf_b.is_infinite() { 0.5 } else { 1.0 };
    }
    let r = pdf_b / pdf_a;
    1.0 / (1.0 + r * r)
}

pub mod chi2 {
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
    fn adaptive(
        f: &dyn Fn(f64, f64) -> f64,
        t0: f64,
        t1: f64,
        p0: f64,
        p1: f64,
        whole: f64,
        tol: f64,
        depth: u32,
    ) -> f64 {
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
}

#[cfg(test)]
mod tests {
    use super::chi2::{chi2_test, sidak_alpha, SphereBinning};
    use super::*;
    use crate::rng::Pcg32;

    fn normals() -> Vec<Vec3> {
        let mut v = vec![Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
        v.push(Vec3::new(1.0, 1.0, 0.0).normalize());
        v.push(Vec3::new(1.0, 0.0, 1.0).normalize()); // |nx| == |nz|: the else branch
        v.push(Vec3::new(0.0, 1.0, 1e-7).normalize());
        v.push(Vec3::new(1e-7, 1.0, 0.0).normalize());
        let mut r = Pcg32::new(11, 0);
        for _ in 0..2000 {
            v.push(sample_uniform_sphere(r.next_f32(), r.next_f32()));
        }
        v
    }

    #[test]
    fn frame_is_orthonormal_and_right_handed() {
        for n in normals() {
            let f = ShadingFrame::from_normal(n);
            for (a, b) in [(f.t1, f.t2), (f.t1, f.n), (f.t2, f.n)] {
                assert!(a.dot(b).abs() < 1e-6, "{n}: {a} . {b}");
            }
            for t in [f.t1, f.t2, f.n] {
                assert!((t.length() - 1.0).abs() < 1e-6, "{n}");
            }
            assert!((f.t1.cross(f.t2) - f.n).length() < 1e-6, "{n}: not right-handed");
            let w = Vec3::new(0.3, -0.4, 0.866);
            assert!((f.to_local(f.to_world(w)) - w).length() < 1e-6);
            assert!((f.to_world(Vec3::Z) - n).length() < 1e-6);
        }
    }

    #[test]
    fn frame_follows_eq_7() {
        let n = Vec3::new(0.8, 0.6, 0.0);
        let f = ShadingFrame::from_normal(n);
        assert!((f.t2 - Vec3::new(-0.6, 0.8, 0.0)).length() < 1e-7);
        let f = ShadingFrame::from_normal(Vec3::Z);
        assert!((f.t2 - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-7);
        assert!((f.t1 - Vec3::new(-1.0, 0.0, 0.0)).length() < 1e-7);
    }

    #[test]
    fn warps_invert() {
        let mut r = Pcg32::new(5, 6);
        for _ in 0..10_000 {
            let (u1, u2) = (r.next_f32(), r.next_f32());
            let w = sample_cosine_hemisphere(u1, u2);
            assert!((w.length() - 1.0).abs() < 1e-5 && w.z >= 0.0);
            let (v1, v2) = invert_cosine_hemisphere_sample(w);
            assert!((u1 - v1).abs() < 1e-5, "{u1} {v1}");
            // Azimuth wraps; compare on the circle (and skip the pole, where it is undefined).
            if u1 > 1e-4 {
                let d = (u2 - v2).abs();
                assert!(d.min(1.0 - d) < 1e-4, "{u2} {v2}");
            }
            for alpha in [0.05f32, 0.3, 1.0] {
                let h = sample_ggx_half(alpha, u1, u2);
                assert!((h.length() - 1.0).abs() < 1e-5 && h.z >= 0.0);
                let (v1, v2) = invert_ggx_half_sample(alpha, h);
                assert!((u2 - v2).abs() < 2e-4, "{alpha} {u2} {v2}");
                if u2 > 1e-3 {
                    let d = (u1 - v1).abs();
                    assert!(d.min(1.0 - d) < 1e-4, "{u1} {v1}");
                }
            }
            let (b0, b1, b2) = sample_triangle(u1, u2);
            assert!(b0 >= 0.0 && b1 >= 0.0 && b2 >= 0.0 && (b0 + b1 + b2 - 1.0).abs() < 1e-6);
            let (v1, v2) = invert_triangle_sample(b0, b1);
            assert!((u1 - v1).abs() < 1e-5);
            if u1 > 1e-3 {
                assert!((u2 - v2).abs() < 1e-3, "{u2} {v2}");
            }
        }
    }

    #[test]
    fn ggx_d_is_normalised_and_matches_the_formula() {
        for alpha in [1e-2f32, 0.05, 0.25, 0.7, 1.0] {
            // D(h) cos theta_h over the hemisphere, in u = cos^2 theta: dw = dphi du / (2 cos).
            // integral = pi * int_0^1 D(sqrt(u)) du; the substitution u = (1 - t) / (1 + (a^2 - 1) t)
            // would make it trivial, so use plain midpoint with many points in t = tan^2 / a^2.
            let n = 200_000;
            let mut s = 0.0f64;
            for i in 0..n {
                // theta in [0, pi/2) with cubature dense near 0.
                let x = (i as f64 + 0.5) / n as f64;
                let theta = std::f64::consts::FRAC_PI_2 * x * x;
                let dtheta = std::f64::consts::FRAC_PI_2 * 2.0 * x / n as f64;
                let c = theta.cos() as f32;
                s += ggx_d(alpha, c) as f64 * theta.cos() * theta.sin() * 2.0 * std::f64::consts::PI * dtheta;
            }
            assert!((s - 1.0).abs() < 2e-3, "alpha {alpha}: {s}");
            let c = 0.8f32;
            let literal = alpha.powi(2) / (PI * (c * c * (alpha * alpha - 1.0) + 1.0).powi(2));
            assert!((ggx_d(alpha, c) - literal).abs() <= 1e-5 * literal);
        }
        // Peak value 1 / (pi alpha^2), even at the clamp.
        let a = 1e-4f32;
        assert!((ggx_d(a, 1.0) * PI * a * a - 1.0).abs() < 1e-5);
        assert!(ggx_d(a, 0.0).is_finite() && ggx_d(a, 0.0) > 0.0);
    }

    #[test]
    fn warps_pass_chi2() {
        let n_tests = 3;
        let level = sidak_alpha(0.01, n_tests);
        let pole = Vec3::Z;
        let b = SphereBinning::new(pole, Vec3::X, 10, 20, 1.0);
        let cos = chi2_test(
            &b,
            300_000,
            &mut Pcg32::new(1, 2),
            |r| Some(sample_cosine_hemisphere(r.next_f32(), r.next_f32())),
            |d| cosine_hemisphere_pdf(d.z) as f64,
            5.0,
        );
        assert!(cos.passes(level), "{cos:?}");
        let hemi = chi2_test(
            &b,
            300_000,
            &mut Pcg32::new(1, 3),
            |r| Some(sample_uniform_hemisphere(r.next_f32(), r.next_f32())),
            |d| {
                if d.z >= 0.0 {
                    uniform_hemisphere_pdf() as f64
                } else {
                    0.0
                }
            },
            5.0,
        );
        assert!(hemi.passes(level), "{hemi:?}");
        let alpha = 0.2f32;
        let bg = SphereBinning::new(pole, Vec3::X, 20, 40, 2.0 * alpha as f64);
        let ggx = chi2_test(
            &bg,
            300_000,
            &mut Pcg32::new(1, 4),
            |r| Some(sample_ggx_half(alpha, r.next_f32(), r.next_f32())),
            |d| {
                if d.z > 0.0 {
                    (ggx_d(alpha, d.z) * d.z) as f64
                } else {
                    0.0
                }
            },
            5.0,
        );
        assert!(ggx.passes(level), "{ggx:?}");
    }

    #[test]
    fn triangle_samples_are_uniform() {
        // Chi-square over a 10 x 10 grid of the unit square folded to the triangle
        // (b1, b2) with b1 + b2 <= 1: cells cut by the diagonal have half the area.
        let k = 16usize;
        let mut obs = vec![0u64; k * k];
        let n = 200_000;
        let mut r = Pcg32::new(9, 9);
        for _ in 0..n {
            let (_, b1, b2) = sample_triangle(r.next_f32(), r.next_f32());
            let (i, j) = (
                ((b1 * k as f32) as usize).min(k - 1),
                ((b2 * k as f32) as usize).min(k - 1),
            );
            obs[i * k + j] += 1;
        }
        let exp: Vec<f64> = (0..k * k)
            .map(|c| {
                let (i, j) = (c / k, c % k);
                let frac = if i + j + 1 < k {
                    1.0
                } else if i + j + 1 == k {
                    0.5
                } else {
                    0.0
                };
                frac / (k * k) as f64 * 2.0 * n as f64
            })
            .collect();
        let (stat, dof, _, empty) = chi2::pearson(&obs, &exp, 5.0);
        let p = chi2::chi2_sf(stat, dof as f64);
        assert!(empty == 0 && p > 1e-3, "p = {p}, empty = {empty}");
        assert_eq!(triangle_pdf(0.5), 2.0);
    }

    #[test]
    fn power_heuristic() {
        assert!((mis_power(1.0, 1.0) - 0.5).abs() < 1e-7);
        assert!((mis_power(2.0, 1.0) - 0.8).abs() < 1e-7);
        assert!((mis_power(2.0, 1.0) + mis_power(1.0, 2.0) - 1.0).abs() < 1e-7);
        assert_eq!(mis_power(0.0, 1.0), 0.0);
        assert_eq!(mis_power(0.0, 0.0), 0.0);
        assert_eq!(mis_power(f32::INFINITY, 3.0), 1.0);
        assert!((mis_power(1e30, 1e30) - 0.5).abs() < 1e-7);
    }
}
