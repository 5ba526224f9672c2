//! The simplified Disney BRDF of the model (`/work/shared/notes/model.md`) and its
//! importance sampling (supplement section A).
//!
//! `f(wo, wi) = albedo / pi + f_nd(wo, wi)`, with the achromatic non-diffuse part
//! `f_nd = D(h) G(wi, wo) F(wo . h) / (4 |n.wi| |n.wo|)`:
//! - `D`: GGX / Trowbridge-Reitz of width `alpha = max(roughness^2, MIN_ALPHA)`;
//! - `G`: Smith masking-shadowing for GGX, **height-correlated** form (Heitz 2014,
//!   "Understanding the masking-shadowing function", eq. 99):
//!   `G2 = 1 / (1 + Lambda(wo) + Lambda(wi))`. Chosen over the separable product
//!   `G1(wo) G1(wi)` because it is the exact Smith result for a surface whose heights
//!   and slopes are correlated (every real surface), the separable form double-counts
//!   the shadowing and darkens rough surfaces at grazing angles; it is what Disney,
//!   Filament, pbrt-v4 and Mitsuba 3 use; and it folds with the `1 / (4 cos cos)`
//!   denominator into a visibility term free of divisions by the cosines (see
//!   [`smith_g2`]), which keeps grazing angles finite;
//! - `F`: Schlick with `F0 = 0.08 specular`.
//!
//! **Energy.** The two parts are simply added (the fixed model), so `albedo = 1` plus
//! any specular reflects more than it receives: the non-diffuse directional albedo at
//! `specular = 1` is 0.08 at normal view and up to 0.92 at 89 degrees for a smooth
//! surface (test `energy_conservation` prints the table). Each part alone is bounded
//! by 1; the estimator must not assume `I_d + I_nd <= E`.
//!
//! **Conventions.** All directions are world-space unit vectors; `n` the shading
//! normal, `wo` towards the camera, `wi` towards the light. Densities are per unit
//! solid angle over the *whole* sphere. Angles come from dot products (and, for the
//! GGX `sin^2`, a cross product); there is no `acos`/`atan2` on these paths.

// `!(x > 0.0)` is deliberate throughout: it is also true for NaN, which must fail too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::sampling::{cosine_hemisphere_pdf, ggx_d_sin_cos, sample_cosine_hemisphere, sample_ggx_half, ShadingFrame};
use crate::Rgb;
use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

/// Lower clamp of the GGX width: `alpha = max(roughness^2, MIN_ALPHA)`, pbrt's
/// convention (its `TrowbridgeReitzDistribution` treats `alpha < 1e-3` as effectively
/// smooth and its roughness remap clamps at 1e-4). It keeps `D` finite (peak
/// `1 / (pi alpha^2) ~ 3.2e7`) for perfectly smooth materials, a mirror as far as any
/// f32 direction can tell, so no delta-lobe special case is needed.
pub const MIN_ALPHA: f32 = 1e-4;

/// The GGX width of a perceptual roughness: `max(roughness^2, MIN_ALPHA)`.
#[inline]
pub fn alpha_from_roughness(roughness: f32) -> f32 {
    (roughness * roughness).max(MIN_ALPHA)
}

/// Smith's `Lambda` for GGX at a direction with cosine `cos_theta` to the normal:
/// `(sqrt(1 + alpha^2 tan^2 theta) - 1) / 2`, evaluated without cancellation. Infinite at
/// `cos_theta <= 0` (fully masked).
#[inline]
pub fn smith_lambda(alpha: f32, cos_theta: f32) -> f32 {
    if !(cos_theta > 0.0) {
        return f32::INFINITY;
    }
    let c2 = cos_theta * cos_theta;
    let tan2 = ((1.0 - cos_theta) * (1.0 + cos_theta)).max(0.0) / c2;
    let x = alpha * alpha * tan2;
    // (sqrt(1 + x) - 1) / 2 = x / (2 (sqrt(1 + x) + 1)).
    x / (2.0 * ((1.0 + x).sqrt() + 1.0))
}

/// Smith's monodirectional masking for GGX: `G1 = 1 / (1 + Lambda)`.
#[inline]
pub fn smith_g1(alpha: f32, cos_theta: f32) -> f32 {
    1.0 / (1.0 + smith_lambda(alpha, cos_theta))
}

/// Height-correlated Smith masking-shadowing for GGX (Heitz 2014),
/// `G2 = 1 / (1 + Lambda(wi) + Lambda(wo))`, here in the equivalent form
/// `2 ci co / (ci sqrt(a2 + (1 - a2) co^2) + co sqrt(a2 + (1 - a2) ci^2))`. In `[0, 1]`,
/// symmetric, exactly 1 at normal incidence. Zero when either cosine is `<= 0`.
#[inline]
pub fn smith_g2(alpha: f32, cos_i: f32, cos_o: f32) -> f32 {
    if !(cos_i > 0.0 && cos_o > 0.0) {
        return 0.0;
    }
    let a2 = alpha * alpha;
    let so = (a2 + (1.0 - a2) * cos_o * cos_o).sqrt();
    let si = (a2 + (1.0 - a2) * cos_i * cos_i).sqrt();
    (2.0 * cos_i * cos_o / (cos_i * so + cos_o * si)).min(1.0)
}

/// `G2 / (4 ci co)` without the divisions: `0.5 / (ci so + co si)` (the form
/// Filament calls `V_SmithGGXCorrelated`). Caller guarantees positive cosines.
#[inline]
fn visibility(a2: f32, cos_i: f32, cos_o: f32) -> f32 {
    let so = (a2 + (1.0 - a2) * cos_o * cos_o).sqrt();
    let si = (a2 + (1.0 - a2) * cos_i * cos_i).sqrt();
    0.5 / (cos_i * so + cos_o * si)
}

/// GGX `D` of the half vector `h` (unit) about `n`, with `sin^2` from a cross product
/// so that it stays accurate for half vectors very close to the normal.
#[inline]
fn d_of_half(n: Vec3, h: Vec3, alpha: f32) -> f32 {
    let c = n.dot(h);
    ggx_d_sin_cos(alpha, n.cross(h).length_squared(), c * c)
}

/// The non-diffuse part split by the Fresnel term: `f_nd = F0 a + b` with
/// `a = D V (1 - s)`, `b = D V s`, `s = (1 - wo.h)^5`, `V = G / (4 |n.wi| |n.wo|)`.
/// `(0, 0)` when either direction is at or below the surface. For a fixed roughness
/// (`alpha`) this makes a least-squares fit of `F0` linear.
#[inline]
pub fn non_diffuse_parts(n: Vec3, wo: Vec3, wi: Vec3, alpha: f32) -> (f32, f32) {
    let (cos_o, cos_i) = (n.dot(wo), n.dot(wi));
    if !(cos_o > 0.0 && cos_i > 0.0) {
        return (0.0, 0.0);
    }
    // Both directions above the surface: wo + wi cannot vanish.
    let h = (wo + wi).normalize();
    let dv = d_of_half(n, h, alpha) * visibility(alpha * alpha, cos_i, cos_o);
    let m = (1.0 - wo.dot(h)).clamp(0.0, 1.0);
    let m2 = m * m;
    let s = m2 * m2 * m;
    (dv * (1.0 - s), dv * s)
}

/// The one-sample mixture density of supplement eq. 4, per unit solid angle over the
/// whole sphere, for the sampler [`sample_mixture_dir`]:
///
/// `p(wi) = 1/2 max(n.wi, 0) / pi + 1/2 D(h) |n.h| / (4 |wo.h|)`, `h = normalize(wo + wi)`.
///
/// Both branches are evaluated for every direction (it is a mixture). The cosine part
/// uses `max(n.wi, 0)`, not the paper's `|n.wi|`: the cosine sampler only produces
/// upper-hemisphere directions and `|n.w| / pi` would integrate to 2. The GGX part is
/// non-zero below the horizon too, where reflected half vectors land.
///
/// Returns 0 when `wo` is at or below the surface (the sampler is then not used), and
/// drops the GGX part at `wi == -wo` exactly (`h` undefined; a null set).
#[inline]
pub fn mixture_pdf(n: Vec3, wo: Vec3, wi: Vec3, alpha: f32) -> f32 {
    if !(n.dot(wo) > 0.0) {
        return 0.0;
    }
    let p_cos = cosine_hemisphere_pdf(n.dot(wi));
    let sum = wo + wi;
    let len2 = sum.length_squared();
    // No threshold on |wo + wi|: for any representable non-zero length the GGX term stays
    // finite (D <= 1 / (pi MIN_ALPHA^2) ~ 3e7, 1 / len <= ~1e23).
    let p_ggx = if len2 > 0.0 {
        let len = len2.sqrt();
        let h = sum / len;
        // |wo.h| = |wo + wi| / 2 exactly for unit vectors; the dot product can round to 0
        // when wi is near -wo while |wo + wi| does not.
        let wo_h = 0.5 * len;
        d_of_half(n, h, alpha) * n.dot(h).abs() / (4.0 * wo_h)
    } else {
        0.0
    };
    0.5 * (p_cos + p_ggx)
}

/// Draw a direction from the mixture of supplement eq. 5 with uniforms `u` in `[0, 1)`:
/// `u[0] < 1/2` gives a cosine-weighted direction about `n` from `(u[1], u[2])` (eq. 9);
/// otherwise a GGX half vector `h` from `(u[1], u[2])` (eq. 10) and the reflection
/// `2 (wo.h) h - wo`, which may point below the surface. Density [`mixture_pdf`].
///
/// The result is a unit vector (renormalised after the reflection). `wo` should be
/// above the surface; the direction is computed regardless.
#[inline]
pub fn sample_mixture_dir(n: Vec3, wo: Vec3, alpha: f32, u: [f32; 3]) -> Vec3 {
    let frame = ShadingFrame::from_normal(n);
    if u[0] < 0.5 {
        frame.to_world(sample_cosine_hemisphere(u[1], u[2]))
    } else {
        let h = frame.to_world(sample_ggx_half(alpha, u[1], u[2]));
        (2.0 * wo.dot(h) * h - wo).normalize_or_zero()
    }
}

/// The simplified Disney BRDF: Lambertian albedo plus an achromatic GGX lobe.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DisneyBrdf {
    /// Diffuse albedo `rho` per channel, in `[0, 1]`.
    pub albedo: Rgb,
    /// Perceptual roughness `phi` in `[0, 1]`; the GGX width is [`DisneyBrdf::alpha`].
    pub roughness: f32,
    /// Specular amount `psi` in `[0, 1]`; `F0 = 0.08 psi` ([`DisneyBrdf::f0`]).
    pub specular: f32,
}

/// One direction drawn by [`DisneyBrdf::sample`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BrdfSample {
    /// The sampled incident direction (towards the light), world space, unit length.
    pub wi: Vec3,
    /// The mixture density of `wi` per unit solid angle ([`DisneyBrdf::pdf`]), `> 0`.
    pub pdf: f32,
    /// `f(wo, wi) |n.wi| / pdf`; zero when `wi` is at or below the surface.
    pub weight: Rgb,
}

impl DisneyBrdf {
    /// A BRDF from its three parameters (not clamped; see the fields' ranges).
    pub fn new(albedo: Rgb, roughness: f32, specular: f32) -> Self {
        DisneyBrdf {
            albedo,
            roughness,
            specular,
        }
    }

    /// GGX width `alpha = max(roughness^2, MIN_ALPHA)` (pbrt's clamp, see [`MIN_ALPHA`]).
    #[inline]
    pub fn alpha(&self) -> f32 {
        alpha_from_roughness(self.roughness)
    }

    /// Normal-incidence Fresnel reflectance `F0 = 0.08 specular`.
    #[inline]
    pub fn f0(&self) -> f32 {
        0.08 * self.specular
    }

    /// The full BRDF value `albedo / pi + f_nd` (per steradian); zero when
    /// `n.wi <= 0` or `n.wo <= 0`. Reciprocal: `eval(n, wo, wi) == eval(n, wi, wo)`.
    #[inline]
    pub fn eval(&self, n: Vec3, wo: Vec3, wi: Vec3) -> Rgb {
        if !(n.dot(wo) > 0.0 && n.dot(wi) > 0.0) {
            return Rgb::ZERO;
        }
        self.albedo * FRAC_1_PI + Rgb::splat(self.eval_nd(n, wo, wi))
    }

    /// The non-diffuse part `f_nd = D G F / (4 |n.wi| |n.wo|)` (achromatic); zero below
    /// the surface.
    #[inline]
    pub fn eval_nd(&self, n: Vec3, wo: Vec3, wi: Vec3) -> f32 {
        let (a, b) = self.nd_parts(n, wo, wi);
        self.f0() * a + b
    }

    /// `(a, b)` with `eval_nd = f0() * a + b` (see [`non_diffuse_parts`]): the
    /// specular amount enters linearly for a fixed roughness.
    #[inline]
    pub fn nd_parts(&self, n: Vec3, wo: Vec3, wi: Vec3) -> (f32, f32) {
        non_diffuse_parts(n, wo, wi, self.alpha())
    }

    /// The density of [`DisneyBrdf::sample`] per unit solid angle over the whole sphere
    /// (the eq. 4 mixture, [`mixture_pdf`]). Zero when `wo` is at or below the surface.
    #[inline]
    pub fn pdf(&self, n: Vec3, wo: Vec3, wi: Vec3) -> f32 {
        mixture_pdf(n, wo, wi, self.alpha())
    }

    /// Importance-sample an incident direction (supplement eq. 5, [`sample_mixture_dir`])
    /// with three uniforms in `[0, 1)`.
    ///
    /// **Measure:** `pdf` is per unit solid angle. **Failure convention:** `None` when
    /// `wo` is at or below the surface, or when the density at the drawn direction is 0
    /// or not finite. A GGX reflection that lands below the surface is *not* a failure:
    /// it returns `Some` with zero `weight`, and the caller must count it in its sample
    /// count `N` (the estimator `1/N sum weight * L` stays unbiased because the
    /// integrand is zero there). A returned sample never has `pdf == 0`.
    #[inline]
    pub fn sample(&self, n: Vec3, wo: Vec3, u: [f32; 3]) -> Option<BrdfSample> {
        if !(n.dot(wo) > 0.0) {
            return None;
        }
        let alpha = self.alpha();
        let wi = sample_mixture_dir(n, wo, alpha, u);
        let pdf = mixture_pdf(n, wo, wi, alpha);
        if !(pdf > 0.0 && pdf.is_finite()) {
            return None;
        }
        let cos_i = n.dot(wi);
        let weight = if cos_i > 0.0 {
            self.eval(n, wo, wi) * (cos_i / pdf)
        } else {
            Rgb::ZERO
        };
        Some(BrdfSample { wi, pdf, weight })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;
    use crate::sampling::chi2::{chi2_test, sidak_alpha, SphereBinning};
    use crate::sampling::sample_uniform_sphere;

    const ROUGHNESS: [f32; 4] = [0.05, 0.2, 0.5, 1.0];
    const VIEWS_DEG: [f32; 5] = [0.0, 30.0, 60.0, 85.0, 89.0];

    /// Normals for the sweeps: the axes and a few unaligned ones.
    fn normal(i: usize) -> Vec3 {
        let list = [
            Vec3::Z,
            Vec3::new(0.3, -0.5, 0.8).normalize(),
            -Vec3::X,
            Vec3::new(-0.7, 0.1, -0.2).normalize(),
            Vec3::Y,
            Vec3::new(0.55, 0.55, -0.63).normalize(),
        ];
        list[i % list.len()]
    }

    /// `wo` at polar angle `theta_deg` from `n`, azimuth `phi` about it (not along a frame
    /// axis, so the tests do not share the sampler's frame).
    fn view(n: Vec3, theta_deg: f32, phi: f32) -> Vec3 {
        let (t, b) = n.any_orthonormal_pair();
        let (st, ct) = theta_deg.to_radians().sin_cos();
        let (sp, cp) = phi.sin_cos();
        (n * ct + (t * cp + b * sp) * st).normalize()
    }

    fn uniforms(r: &mut Pcg32) -> [f32; 3] {
        [r.next_f32(), r.next_f32(), r.next_f32()]
    }

    /// A binning with its pole on the mirror direction of `wo` and azimuth 0 in the plane
    /// of incidence, resolving a GGX lobe of width `alpha`.
    fn lobe_binning(n: Vec3, wo: Vec3, alpha: f32, n_theta: usize, n_phi: usize) -> SphereBinning {
        let r = 2.0 * n.dot(wo) * n - wo;
        SphereBinning::new(r, n, n_theta, n_phi, (2.0 * alpha as f64).max(1e-3))
    }

    #[test]
    fn known_value_at_a_hand_computed_direction() {
        // n = z, wo at 60 degrees in the xz plane, wi = n. Then h = (0.5, 0, sqrt(3)/2)
        // (30 degrees), n.h = wo.h = sqrt(3)/2. Roughness 0.5: alpha = 0.25, a2 = 0.0625.
        // D = a2 / (pi (0.75 (a2 - 1) + 1)^2) = 0.0625 / (pi 0.296875^2) = 0.2257267.
        // G = 2 ci co / (ci sqrt(a2 + (1 - a2) co^2) + co sqrt(a2 + (1 - a2) ci^2))
        //   = 1 / (sqrt(0.296875) + 0.5) = 0.9570638.
        // s = (1 - 0.8660254)^5 = 4.316307e-5; specular 0.5: F0 = 0.04,
        // F = 0.04 + 0.96 s = 0.04004144.
        // f_nd = D G F / (4 * 1 * 0.5) = 0.004325173.
        // f = albedo / pi + f_nd = (0.1634801, 0.0839026, 0.0361562) for albedo (0.5, 0.25, 0.1).
        // pdf = 1/2 * 1/pi + 1/2 D (n.h) / (4 wo.h) = 0.1591549 + D / 8 = 0.1873708.
        let b = DisneyBrdf::new(Rgb::new(0.5, 0.25, 0.1), 0.5, 0.5);
        let n = Vec3::Z;
        let wo = Vec3::new(3f32.sqrt() / 2.0, 0.0, 0.5);
        let wi = Vec3::Z;
        let rel = |a: f32, b: f32| (a - b).abs() / b;
        assert!(rel(smith_g2(0.25, 1.0, 0.5), 0.957_063_85) < 1e-5);
        assert!(
            rel(b.eval_nd(n, wo, wi), 0.004_325_173) < 1e-4,
            "{}",
            b.eval_nd(n, wo, wi)
        );
        let f = b.eval(n, wo, wi);
        for (got, want) in f.to_array().into_iter().zip([0.163_480_1, 0.083_902_64, 0.036_156_16]) {
            assert!(rel(got, want) < 1e-5, "{got} vs {want}");
        }
        assert!(rel(b.pdf(n, wo, wi), 0.187_370_78) < 1e-5);
        // Normal incidence: f_nd = F0 / (4 pi alpha^2).
        let fnd = b.eval_nd(n, Vec3::Z, Vec3::Z);
        assert!(rel(fnd, 0.04 / (4.0 * std::f32::consts::PI * 0.0625)) < 1e-5);
    }

    #[test]
    fn height_correlated_g_properties() {
        let mut r = Pcg32::new(2, 7);
        for alpha in [MIN_ALPHA, 0.01, 0.1, 0.5, 1.0] {
            assert!((smith_g2(alpha, 1.0, 1.0) - 1.0).abs() < 1e-6);
            for _ in 0..2000 {
                let (ci, co) = (r.next_f32().max(1e-6), r.next_f32().max(1e-6));
                let g = smith_g2(alpha, ci, co);
                assert!((0.0..=1.0).contains(&g), "{alpha} {ci} {co}: {g}");
                assert_eq!(g, smith_g2(alpha, co, ci));
                // Equal to 1 / (1 + Lambda_i + Lambda_o) and between the separable
                // product and the smaller G1.
                let lam = 1.0 / (1.0 + smith_lambda(alpha, ci) + smith_lambda(alpha, co));
                assert!((g - lam).abs() < 2e-4 * lam.max(1e-3), "{alpha} {ci} {co}: {g} {lam}");
                let (g1i, g1o) = (smith_g1(alpha, ci), smith_g1(alpha, co));
                assert!(g >= g1i * g1o * (1.0 - 1e-4) && g <= g1i.min(g1o) * (1.0 + 1e-4));
            }
        }
        // Small alpha: no masking away from grazing.
        assert!(smith_g2(1e-3, 0.3, 0.5) > 0.99999);
        assert_eq!(smith_g2(0.5, 0.0, 0.5), 0.0);
        assert_eq!(smith_g2(0.5, -0.1, 0.5), 0.0);
        assert!(smith_g2(1.0, 1e-6, 1e-6) < 1e-5);
    }

    #[test]
    fn reciprocity_and_linearity_in_f0() {
        let mut r = Pcg32::new(3, 1);
        for i in 0..4000 {
            let n = normal(i);
            let b = DisneyBrdf::new(Rgb::new(0.7, 0.4, 0.2), ROUGHNESS[i % 4], (i % 5) as f32 / 4.0);
            let wo = sample_uniform_sphere(r.next_f32(), r.next_f32());
            let wi = sample_uniform_sphere(r.next_f32(), r.next_f32());
            let (f, g) = (b.eval(n, wo, wi), b.eval(n, wi, wo));
            assert!(
                (f - g).abs().max_element() <= 1e-5 * f.max_element().max(1e-3),
                "{f} {g}"
            );
            let (a, c) = b.nd_parts(n, wo, wi);
            let nd = b.eval_nd(n, wo, wi);
            assert!((b.f0() * a + c - nd).abs() <= 1e-6 * nd.max(1e-6));
            assert!(a >= 0.0 && c >= 0.0);
            if n.dot(wo) > 0.0 && n.dot(wi) > 0.0 {
                assert!(((f - b.albedo * FRAC_1_PI) - Rgb::splat(nd)).abs().max_element() <= 1e-5 * f.max_element());
            } else {
                assert_eq!(f, Rgb::ZERO);
                assert_eq!(nd, 0.0);
            }
        }
    }

    #[test]
    fn pdf_integrates_to_one() {
        let mut case = 0;
        for &rough in &[0.05f32, 0.2, 1.0] {
            for &deg in &[0.0f32, 60.0, 89.0] {
                let n = normal(case);
                let wo = view(n, deg, 0.3 * case as f32);
                let alpha = alpha_from_roughness(rough);
                let bins = lobe_binning(n, wo, alpha, 20, 40);
                let total: f64 = bins
                    .integrate(&|d| mixture_pdf(n, wo, d, alpha) as f64, 1e-7)
                    .iter()
                    .sum();
                assert!((total - 1.0).abs() < 2e-3, "roughness {rough}, view {deg}: {total}");
                case += 1;
            }
        }
    }

    #[test]
    fn chi2_sampling_matches_pdf() {
        let n_tests = ROUGHNESS.len() * VIEWS_DEG.len();
        let level = sidak_alpha(0.01, n_tests);
        let n_samples = 400_000;
        let mut report = Vec::new();
        let mut failures = Vec::new();
        let mut case = 0usize;
        for &rough in &ROUGHNESS {
            for &deg in &VIEWS_DEG {
                let n = normal(case);
                let wo = view(n, deg, 0.7 * case as f32);
                let brdf = DisneyBrdf::new(Rgb::splat(0.5), rough, 0.5);
                let alpha = brdf.alpha();
                let bins = lobe_binning(n, wo, alpha, 20, 40);
                let out = chi2_test(
                    &bins,
                    n_samples,
                    &mut Pcg32::keyed(0xC412, &[case as u64]),
                    |r| brdf.sample(n, wo, uniforms(r)).map(|s| s.wi),
                    |d| brdf.pdf(n, wo, d) as f64,
                    5.0,
                );
                let line = format!(
                    "roughness {rough:4} view {deg:2}: chi2 {:9.1} dof {:3} p {:.4} mass {:.6} pooled {}",
                    out.statistic, out.dof, out.p_value, out.total_mass, out.pooled
                );
                if !out.passes(level) || out.failed != 0 || (out.total_mass - 1.0).abs() > 2e-3 {
                    failures.push(format!("{line} {out:?}"));
                }
                report.push(line);
                case += 1;
            }
        }
        eprintln!("chi2 (level {level:.2e}):\n{}", report.join("\n"));
        assert!(failures.is_empty(), "failed:\n{}", failures.join("\n"));
    }

    /// Directional albedo `int f_nd |n.wi| dwi` of the non-diffuse part, by quadrature.
    fn spec_albedo_quadrature(b: &DisneyBrdf, n: Vec3, wo: Vec3) -> f64 {
        let bins = lobe_binning(n, wo, b.alpha(), 20, 40);
        let f = |d: Vec3| (b.eval_nd(n, wo, d) * n.dot(d).max(0.0)) as f64;
        bins.integrate(&f, 1e-6).iter().sum()
    }

    #[test]
    fn energy_conservation() {
        let mut worst = 0.0f64;
        let mut case = 0;
        for &rough in &[0.0f32, 0.05, 0.2, 0.5, 1.0] {
            for &deg in &VIEWS_DEG {
                let n = normal(case);
                let wo = view(n, deg, 1.1 * case as f32);
                case += 1;
                // Non-diffuse lobe alone at full specular: reflects at most everything.
                let spec = DisneyBrdf::new(Rgb::ZERO, rough, 1.0);
                let q = spec_albedo_quadrature(&spec, n, wo);
                assert!((0.0..=1.0).contains(&q), "roughness {rough} view {deg}: {q}");
                worst = worst.max(q);
                eprintln!("specular albedo, roughness {rough:4} view {deg:2}: {q:.4}");
                // The same by importance-sampled Monte Carlo (mean of the weights).
                let mut r = Pcg32::keyed(44, &[case as u64]);
                let m = 100_000;
                let (mut s, mut s2) = (0.0f64, 0.0f64);
                for _ in 0..m {
                    let w = spec.sample(n, wo, uniforms(&mut r)).map_or(0.0, |x| x.weight.x as f64);
                    s += w;
                    s2 += w * w;
                }
                let mean = s / m as f64;
                let se = ((s2 / m as f64 - mean * mean).max(0.0) / m as f64).sqrt();
                assert!(
                    (mean - q).abs() <= 5.0 * se + 2e-3 * q,
                    "roughness {rough} view {deg}: MC {mean} +- {se}, quadrature {q}"
                );
                // The diffuse part alone is Lambert: albedo exactly.
                let full = DisneyBrdf::new(Rgb::new(1.0, 0.5, 0.25), rough, 1.0);
                // Smooth integrand: equal-area cells about the normal suffice.
                let bins = SphereBinning::new(n, wo, 10, 20, 1.0);
                let diffuse = |d: Vec3| {
                    let f = full.eval(n, wo, d) - Rgb::splat(full.eval_nd(n, wo, d));
                    (f.y * n.dot(d).max(0.0)) as f64
                };
                let e: f64 = bins.integrate(&diffuse, 1e-8).iter().sum();
                assert!((e - 0.5).abs() < 1e-4, "diffuse albedo {e}");
            }
        }
        // Note: albedo 1 plus specular 1 reflects 1 + q > 1; the model is additive
        // (not energy-coupled), see the module report.
        eprintln!("largest specular directional albedo (specular 1): {worst:.4}");
    }

    #[test]
    fn degenerate_inputs_stay_finite() {
        let n = Vec3::new(0.3, -0.5, 0.8).normalize();
        let (t, _) = n.any_orthonormal_pair();
        let grazing = |c: f32| (n * c + t * (1.0 - c * c).sqrt()).normalize();
        let mut dirs = vec![n, -n, grazing(1e-6), grazing(0.0), grazing(-1e-6), -grazing(1e-6)];
        // Mirror pairs, h at 90 degrees to n (wo + wi in the tangent plane).
        dirs.push((t - n * 1e-3).normalize());
        dirs.push((t + n * 1e-3).normalize());
        dirs.push(-t);
        let mut r = Pcg32::new(8, 8);
        for _ in 0..200 {
            dirs.push(sample_uniform_sphere(r.next_f32(), r.next_f32()));
        }
        for rough in [0.0f32, 1e-3, MIN_ALPHA.sqrt(), 0.05, 1.0] {
            let b = DisneyBrdf::new(Rgb::ONE, rough, 1.0);
            for &wo in &dirs {
                for &wi in &dirs {
                    let f = b.eval(n, wo, wi);
                    let p = b.pdf(n, wo, wi);
                    assert!(f.is_finite() && f.min_element() >= 0.0, "{rough} {wo} {wi}: {f}");
                    assert!(p.is_finite() && p >= 0.0, "{rough} {wo} {wi}: {p}");
                    let (a, c) = b.nd_parts(n, wo, wi);
                    assert!(a.is_finite() && c.is_finite() && a >= 0.0 && c >= 0.0);
                }
                let edge = [0.0f32, 0.49999997, 0.5, 0.99999994];
                for u0 in edge {
                    for u1 in edge {
                        for u2 in edge {
                            check_sample(&b, n, wo, [u0, u1, u2]);
                        }
                    }
                }
                for _ in 0..50 {
                    check_sample(&b, n, wo, uniforms(&mut r));
                }
            }
        }
    }

    fn check_sample(b: &DisneyBrdf, n: Vec3, wo: Vec3, u: [f32; 3]) {
        match b.sample(n, wo, u) {
            None => assert!(!(n.dot(wo) > 0.0) || !(b.pdf(n, wo, sample_mixture_dir(n, wo, b.alpha(), u)) > 0.0)),
            Some(s) => {
                assert!(n.dot(wo) > 0.0);
                assert!(s.pdf > 0.0 && s.pdf.is_finite(), "{u:?}: {s:?}");
                assert!(s.weight.is_finite() && s.weight.min_element() >= 0.0, "{u:?}: {s:?}");
                assert!((s.wi.length() - 1.0).abs() < 1e-5);
                assert_eq!(s.pdf, b.pdf(n, wo, s.wi));
                if n.dot(s.wi) <= 0.0 {
                    assert_eq!(s.weight, Rgb::ZERO);
                } else {
                    let want = b.eval(n, wo, s.wi) * n.dot(s.wi) / s.pdf;
                    assert!((s.weight - want).abs().max_element() <= 1e-5 * want.max_element());
                }
            }
        }
    }

    #[test]
    fn below_surface_view_fails_and_zero_roughness_is_clamped() {
        let b = DisneyBrdf::new(Rgb::ONE, 0.0, 1.0);
        assert_eq!(b.alpha(), MIN_ALPHA);
        assert_eq!(DisneyBrdf::new(Rgb::ONE, 0.5, 1.0).alpha(), 0.25);
        assert_eq!(b.f0(), 0.08);
        let n = Vec3::Z;
        assert!(b.sample(n, -Vec3::Z, [0.7, 0.2, 0.3]).is_none());
        assert!(b.sample(n, Vec3::X, [0.7, 0.2, 0.3]).is_none());
        assert_eq!(b.pdf(n, -Vec3::Z, Vec3::Z), 0.0);
        // A near-mirror: the GGX branch returns the mirror direction, with finite pdf.
        let wo = Vec3::new(0.6, 0.0, 0.8);
        let s = b.sample(n, wo, [0.9, 0.3, 0.5]).unwrap();
        assert!((s.wi - Vec3::new(-0.6, 0.0, 0.8)).length() < 1e-3);
        assert!(s.pdf.is_finite() && s.pdf > 1e5);
    }
}
