//! Numerical stress of the BRDF and the samplers (`src/brdf.rs`, `src/sampling.rs`).
//!
//! Why: every estimate (irradiance gathering, the BRDF fit's `I_nd`, the path tracer) goes
//! through `DisneyBrdf::{eval, pdf, sample}` and the warps below them. The unit tests check
//! them at ordinary angles against chi-square and analytic values; here they are pushed to
//! the ends of their domains: roughness from 0 through the `MIN_ALPHA` clamp to 1, views and
//! lights at grazing angles (`n.w -> 0`, down to one ulp above the horizon), normals nearly
//! opposite to the view, half vectors at 90 degrees to the normal, `wi = -wo`, uniforms at
//! 0 and just below 1.
//!
//! Asserted everywhere: `eval`, `eval_nd`, `non_diffuse_parts`, `pdf` and the sample weights
//! are finite and non-negative; a returned sample has `pdf > 0`, its `pdf` is the density
//! `pdf()` gives for its direction, its weight is `eval * cos / pdf` (so no sample with pdf 0
//! carries a weight); below the surface `eval` is 0; the clamp makes every roughness below
//! `sqrt(MIN_ALPHA)` the same BRDF bit for bit. Property-based (proptest) with modest case
//! counts.

// `!(x > 0.0)` is deliberate, as in `src/brdf.rs`: it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use glam::Vec3;
use matfusion::brdf::{alpha_from_roughness, mixture_pdf, non_diffuse_parts, DisneyBrdf, MIN_ALPHA};
use matfusion::sampling::{
    cosine_hemisphere_pdf, ggx_d, mis_power, sample_cosine_hemisphere, sample_ggx_half, ShadingFrame,
};
use matfusion::Rgb;
use proptest::prelude::*;

/// A unit vector at cosine `cos` to `n`, azimuth `phi` about it.
fn at_cos(n: Vec3, cos: f32, phi: f32) -> Vec3 {
    let (t, b) = n.any_orthonormal_pair();
    let sin = (1.0 - cos * cos).max(0.0).sqrt();
    (n * cos + (t * phi.cos() + b * phi.sin()) * sin).normalize()
}

/// Any unit normal.
fn normal() -> impl Strategy<Value = Vec3> {
    (-1.0f32..1.0, 0.0f32..std::f32::consts::TAU).prop_map(|(z, phi)| {
        let r = (1.0 - z * z).max(0.0).sqrt();
        let n = Vec3::new(r * phi.cos(), r * phi.sin(), z);
        if n.length_squared() > 0.5 {
            n.normalize()
        } else {
            Vec3::Z
        }
    })
}

/// Cosines concentrated at the ends: exact 0, one ulp, 1e-7..1e-2 (grazing), ordinary
/// values, 1, and negatives just below the horizon and nearly opposite.
fn cosine() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(0.0f32),
        Just(f32::MIN_POSITIVE),
        Just(1e-7f32),
        (-7.0f32..-2.0).prop_map(|e| 10f32.powf(e)),
        0.0f32..=1.0,
        Just(1.0f32),
        (-7.0f32..-2.0).prop_map(|e| -(10f32.powf(e))),
        (-1.0f32..-0.999),
        -1.0f32..0.0,
    ]
}

/// Roughness over [0, 1] with extra weight at 0, inside the clamp (< 0.01) and at 1.
fn roughness() -> impl Strategy<Value = f32> {
    prop_oneof![Just(0.0f32), 0.0f32..0.01, Just(0.01f32), 0.0f32..=1.0, Just(1.0f32),]
}

/// A uniform in [0, 1) with the ends stressed.
fn uniform() -> impl Strategy<Value = f32> {
    prop_oneof![Just(0.0f32), Just(1.0 - f32::EPSILON / 2.0), 0.0f32..1.0, Just(0.5f32)]
}

fn brdf() -> impl Strategy<Value = DisneyBrdf> {
    (0.0f32..=1.0, 0.0f32..=1.0, 0.0f32..=1.0, roughness(), 0.0f32..=1.0)
        .prop_map(|(r, g, b, rough, spec)| DisneyBrdf::new(Rgb::new(r, g, b), rough, spec))
}

fn finite_non_negative(c: Rgb) -> bool {
    c.is_finite() && c.min_element() >= 0.0
}

proptest! {
    // A fixed seed: CI runs the cases a local run ran (random seeds made the suite flaky:
    // a grazing case found on CI is in the regressions file).
    #![proptest_config(ProptestConfig {
        cases: 3000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x6d66_7374),
        ..ProptestConfig::default()
    })]

    /// eval, eval_nd, the (a, b) split and the pdf: finite and non-negative for any pair of
    /// directions; zero below the surface; reciprocal.
    #[test]
    fn eval_and_pdf_are_finite_and_non_negative(
        b in brdf(), n in normal(), co in cosine(), ci in cosine(),
        po in 0.0f32..6.3, pi in 0.0f32..6.3,
    ) {
        let wo = at_cos(n, co, po);
        let wi = at_cos(n, ci, pi);
        let f = b.eval(n, wo, wi);
        prop_assert!(finite_non_negative(f), "eval {f} at n.wo {} n.wi {}", n.dot(wo), n.dot(wi));
        let nd = b.eval_nd(n, wo, wi);
        prop_assert!(nd.is_finite() && nd >= 0.0, "eval_nd {nd}");
        let (pa, pb) = non_diffuse_parts(n, wo, wi, b.alpha());
        prop_assert!(pa.is_finite() && pb.is_finite() && pa >= 0.0 && pb >= 0.0, "parts {pa} {pb}");
        if !(n.dot(wo) > 0.0 && n.dot(wi) > 0.0) {
            prop_assert_eq!(f, Rgb::ZERO);
            prop_assert_eq!((pa, pb), (0.0, 0.0));
        }
        // Reciprocity, to float tolerance relative to the value (1e-3: at n.w = 1e-7 on both
        // sides the f32 rounding of the half vector gave 103.708 vs 103.720, 1.2e-4).
        let g = b.eval(n, wi, wo);
        prop_assert!((f - g).abs().max_element() <= 1e-3 * f.max_element().max(1.0), "{f} vs {g}");
        let p = b.pdf(n, wo, wi);
        prop_assert!(p.is_finite() && p >= 0.0, "pdf {p}");
        if !(n.dot(wo) > 0.0) {
            prop_assert_eq!(p, 0.0);
        }
    }

    /// Samples: `None` or a sample with `pdf > 0` finite, equal to `pdf()` at its direction,
    /// unit direction, weight finite, non-negative and equal to `eval cos / pdf` (zero below
    /// the surface).
    #[test]
    fn samples_have_positive_pdf_and_consistent_weights(
        b in brdf(), n in normal(), co in cosine(), po in 0.0f32..6.3,
        u0 in uniform(), u1 in uniform(), u2 in uniform(),
    ) {
        let wo = at_cos(n, co, po);
        let Some(s) = b.sample(n, wo, [u0, u1, u2]) else {
            return Ok(());
        };
        prop_assert!(n.dot(wo) > 0.0, "a sample for a view below the surface");
        prop_assert!(s.pdf > 0.0 && s.pdf.is_finite(), "pdf {}", s.pdf);
        prop_assert!((s.wi.length() - 1.0).abs() < 1e-4, "|wi| {}", s.wi.length());
        prop_assert!(finite_non_negative(s.weight), "weight {}", s.weight);
        let p = b.pdf(n, wo, s.wi);
        prop_assert!((p - s.pdf).abs() <= 1e-5 * p.max(s.pdf), "pdf {} vs pdf() {p}", s.pdf);
        let cos_i = n.dot(s.wi);
        let expect = if cos_i > 0.0 { b.eval(n, wo, s.wi) * (cos_i / s.pdf) } else { Rgb::ZERO };
        prop_assert!(
            (s.weight - expect).abs().max_element() <= 1e-5 * expect.max_element().max(1e-30),
            "weight {} vs eval cos / pdf {expect}", s.weight
        );
        if !(cos_i > 0.0) {
            prop_assert_eq!(s.weight, Rgb::ZERO);
        }
    }

    /// The clamp: every roughness whose square is below `MIN_ALPHA` is the same BRDF, bit
    /// for bit, as roughness `sqrt(MIN_ALPHA)` = 0.01.
    #[test]
    fn roughness_inside_the_clamp_is_one_brdf(
        r in 0.0f32..0.01, n in normal(), co in cosine(), ci in cosine(), po in 0.0f32..6.3, pi in 0.0f32..6.3,
    ) {
        prop_assert_eq!(alpha_from_roughness(r), MIN_ALPHA);
        let a = DisneyBrdf::new(Rgb::splat(0.5), r, 1.0);
        let b = DisneyBrdf::new(Rgb::splat(0.5), MIN_ALPHA.sqrt(), 1.0);
        let (wo, wi) = (at_cos(n, co, po), at_cos(n, ci, pi));
        prop_assert_eq!(a.eval(n, wo, wi), b.eval(n, wo, wi));
        prop_assert_eq!(a.pdf(n, wo, wi), b.pdf(n, wo, wi));
    }

    /// The warps under the mixture: unit, upper-hemisphere directions with finite densities
    /// for uniforms at the ends and every alpha down to the clamp.
    #[test]
    fn warps_stay_on_the_hemisphere(
        r in roughness(), u1 in uniform(), u2 in uniform(), n in normal(),
    ) {
        let alpha = alpha_from_roughness(r);
        let h = sample_ggx_half(alpha, u1, u2);
        // Unit to rounding: the warp's denominator `(1 - u2) + alpha^2 u2` is exact where
        // `1 + (alpha^2 - 1) u2` lost alpha^2 (|h| was up to 1.08; see `sample_ggx_half`).
        prop_assert!(h.is_finite() && (h.length() - 1.0).abs() < 1e-5 && h.z >= 0.0, "h {h} |h| {}", h.length());
        let d = ggx_d(alpha, h.z);
        prop_assert!(d.is_finite() && d >= 0.0, "D {d} at cos {}", h.z);
        let c = sample_cosine_hemisphere(u1, u2);
        prop_assert!(c.is_finite() && (c.length() - 1.0).abs() < 1e-5 && c.z >= 0.0, "c {c}");
        let p = cosine_hemisphere_pdf(c.z);
        prop_assert!(p.is_finite() && p >= 0.0);
        let f = ShadingFrame::from_normal(n);
        for (a, b) in [(f.t1, f.t2), (f.t1, f.n), (f.t2, f.n)] {
            prop_assert!(a.dot(b).abs() < 1e-5, "frame not orthogonal at n {n}");
        }
        prop_assert!((f.to_world(h).length() - 1.0).abs() < 0.011);
    }
}

/// Views one ulp above the horizon, at 1e-7, 1e-4, and lights likewise, at every roughness
/// of a grid including 0 and the clamp: finite values; the sampler never returns a zero pdf.
#[test]
fn grazing_views_and_lights_stay_finite() {
    let n = Vec3::new(0.3, -0.5, 0.8).normalize();
    let cosines = [f32::MIN_POSITIVE, 1e-30, 1e-12, 1e-7, 1e-5, 1e-4, 1e-3, 1e-2];
    for r in [0.0, 0.001, 0.005, 0.01, 0.02, 0.1, 0.5, 1.0] {
        let b = DisneyBrdf::new(Rgb::ONE, r, 1.0);
        for &co in &cosines {
            for &ci in &cosines {
                for phi in [0.0, 1.0, std::f32::consts::PI] {
                    let (wo, wi) = (at_cos(n, co, 0.0), at_cos(n, ci, phi));
                    let f = b.eval(n, wo, wi);
                    let p = b.pdf(n, wo, wi);
                    assert!(
                        finite_non_negative(f) && p.is_finite() && p >= 0.0,
                        "r {r} co {co} ci {ci}: {f} {p}"
                    );
                }
            }
            let wo = at_cos(n, co, 0.0);
            for i in 0..64 {
                let u = [(i % 2) as f32 * 0.75, (i / 2 % 4) as f32 / 4.0, (i / 8) as f32 / 8.0];
                if let Some(s) = b.sample(n, wo, u) {
                    assert!(s.pdf > 0.0 && s.pdf.is_finite(), "r {r} co {co}: pdf {}", s.pdf);
                    assert!(finite_non_negative(s.weight), "r {r} co {co}: weight {}", s.weight);
                }
            }
        }
    }
}

/// Normals nearly opposite to the view (`n.wo` from -1 to just below 0): no value, no
/// density, no sample.
#[test]
fn normals_opposite_to_the_view_give_nothing() {
    let n = Vec3::Z;
    for co in [-1.0, -0.999_999, -0.5, -1e-7, -f32::MIN_POSITIVE, 0.0] {
        let wo = at_cos(n, co, 0.3);
        for r in [0.0, 0.3, 1.0] {
            let b = DisneyBrdf::new(Rgb::ONE, r, 1.0);
            assert_eq!(b.pdf(n, wo, n), 0.0, "co {co}");
            assert_eq!(b.eval(n, wo, n), Rgb::ZERO, "co {co}");
            assert!(b.sample(n, wo, [0.7, 0.2, 0.4]).is_none(), "co {co}");
            assert!(b.sample(n, wo, [0.1, 0.2, 0.4]).is_none(), "co {co}");
        }
    }
    // Exactly -Z: the frame still builds.
    let f = ShadingFrame::from_normal(-Vec3::Z);
    assert!(f.t1.is_finite() && f.t2.is_finite());
}

/// Half vectors at 90 degrees to the normal (`n.wo = -n.wi`, so `n.h = 0`) and `wi = -wo`
/// (`h` undefined): eval 0 (one direction is below), densities finite, `D` its finite
/// horizon value `alpha^2 / pi`.
#[test]
fn half_vectors_at_ninety_degrees() {
    let n = Vec3::Z;
    for r in [0.0, 0.01, 0.3, 1.0] {
        let alpha = alpha_from_roughness(r);
        let d = ggx_d(alpha, 0.0);
        assert!(
            (d - alpha * alpha / std::f32::consts::PI).abs() <= 1e-6 * d.max(1e-30),
            "{d}"
        );
        let b = DisneyBrdf::new(Rgb::ONE, r, 1.0);
        for c in [1e-7, 0.01, 0.5, 0.999, 1.0] {
            let wo = at_cos(n, c, 0.0);
            let wi = Vec3::new(wo.x, wo.y, -wo.z); // h = (wo + wi) / |..| lies in the tangent plane
            assert_eq!(b.eval(n, wo, wi), Rgb::ZERO);
            let p = b.pdf(n, wo, wi);
            assert!(p.is_finite() && p >= 0.0, "r {r} c {c}: {p}");
            let p = mixture_pdf(n, wo, -wo, alpha);
            assert!(p.is_finite() && p >= 0.0, "wi = -wo: {p}");
        }
    }
}

/// The defect this suite found: at roughness below 0.0156 (`alpha^2 < 2^-24`) the GGX warp
/// lost `alpha^2` in `1 + (alpha^2 - 1) u2`, and for `u2` within a few ulps of 1 returned
/// half vectors of length up to 1.08 (roughness 0, `u2 = 1 - 2^-24`: `(0.41, 0, 1)`), so the
/// reflected direction was not the one the density describes. Now unit within 1 %.
#[test]
fn ggx_half_vectors_of_smooth_surfaces_are_unit() {
    for r in [0.0f32, 0.005, 0.01, 0.0125, 0.015, 0.02, 0.05] {
        let alpha = alpha_from_roughness(r);
        for k in 1..=4096u32 {
            let u2 = 1.0 - k as f32 * f32::EPSILON / 2.0;
            let h = sample_ggx_half(alpha, 0.25, u2);
            assert!(
                (h.length() - 1.0).abs() < 0.011,
                "r {r} u2 {u2}: h {h} |h| {}",
                h.length()
            );
        }
    }
}

/// MIS weights at degenerate densities: in [0, 1], finite.
#[test]
fn mis_weights_at_degenerate_densities() {
    // Densities are never NaN (the samplers return `None` instead), so NaN is not among them.
    let v = [0.0, f32::MIN_POSITIVE, 1e-30, 1.0, 1e30, f32::MAX, f32::INFINITY];
    for &a in &v {
        for &b in &v {
            let w = mis_power(a, b);
            assert!((0.0..=1.0).contains(&w), "mis_power({a}, {b}) = {w}");
        }
    }
}
