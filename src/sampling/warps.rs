//! The warps: maps from uniforms in `[0, 1)^2` to directions and triangle points, each with
//! its density and, where cheap, its inversion.
//!
//! Every warp comes as a triple: `sample_*` maps uniforms to a point, `*_pdf` gives the
//! density of that point in the measure the doc comment states (solid angle for
//! directions, area for triangles), and `invert_*` maps the point back to the uniforms (for
//! tests and for sample reuse). Directions are in the local frame of a
//! [`super::ShadingFrame`] (`z` along the normal). Angles are handled with dot products; the
//! only trigonometric calls are the azimuths' `sin_cos`.

use glam::Vec3;
use std::f32::consts::{FRAC_1_PI, PI};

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
/// evaluated as `(1 - u2) + alpha^2 u2` (exact `1 - u2`), not as `1 + (alpha^2 - 1) u2`,
/// where `alpha^2 - 1` rounds away the `alpha^2` below `2^-24` (roughness below 0.0156):
/// for `u2` near 1 that form gives half vectors of length up to 1.08 (`cos^2` clamped to 1
/// beside a non-zero `sin^2`) and, near roughness 0.05, errors of a few per cent.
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

#[cfg(test)]
mod tests {
    use super::super::chi2::{self, chi2_test, sidak_alpha, SphereBinning};
    use super::*;
    use crate::rng::Pcg32;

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
}
