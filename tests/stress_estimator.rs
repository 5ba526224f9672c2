//! Numerical stress of the estimator end to end (`estimate::*` through `pipeline::Replay`).
//!
//! Why: the estimator divides (`rho = pi L / E`), accumulates running statistics over
//! arbitrarily many frames, and fits lobes from whatever views it got. These cases push each
//! of those to its edge on the shipped sample, fed from memory (`stress_support::MemSequence`):
//! - an **unlit** scene (every frame black): `E = 0` everywhere, so no albedo can be known;
//! - **one frame only**, so every object is seen from a single direction;
//! - the **same frame 1000 times**: nothing may drift (running statistics exact, the
//!   estimate the one of a few repeats);
//! - **exposure changes**. The frames are radiance in absolute units, so a changed exposure
//!   is a scaled frame, and the behaviour chosen here is *scaled*, not flagged: a scale of
//!   every frame by `k` leaves every albedo unchanged (`L` and `E` both scale) and scales
//!   every emission by `k`; with `k = 2` (exact in floating point) bit for bit. A sequence
//!   whose exposure alternates between 1 and 2 is outside the contract (the estimator cannot
//!   tell it from flickering light); it must stay finite and bounded, its albedos close to
//!   the clean ones (each element and its surroundings see both exposures) and its emissions
//!   between the clean ones and twice them.
//!
//! Each case asserts the estimate, not only that nothing panicked.

use crate::stress_support;

use std::sync::Arc;

use glam::Vec3;
use matfusion::estimate::{
    observe_frame, ElementOptions, ObserveOptions, RadianceField, RadianceOptions, SurfaceElements,
};
use matfusion::raycast::RayCaster;
use stress_support::*;

/// All frames black: zero radiance, zero irradiance. Every albedo is unknowable; the
/// estimate must say so (confidence 0) and stay in range, and nothing may be an emitter.
#[test]
fn unlit_scene_gives_no_confident_albedo() {
    let base = sample_frames(4);
    let plan = (0..4).map(|i| (i, 0.0)).collect();
    let (r, _dir) = run(MemSequence::new(base, plan, Vec3::ZERO), sample_mesh(), small());
    let s = &r.snapshot;
    assert_bounded(s);
    for o in &s.objects {
        assert!(!o.emitter, "object {} an emitter in the dark", o.id);
        assert_eq!(o.emission, None);
        assert_eq!(
            o.uncertainty.albedo_confidence, 0.0,
            "object {}: albedo {:?} with confidence {} from zero light",
            o.id, o.albedo, o.uncertainty.albedo_confidence
        );
    }
}

/// One frame: objects seen from one direction. Bounded; objects the frame did not see are
/// not observed (fraction 0, confidence 0); the seen ones have positive confidence; a lobe,
/// where one is reported, comes with its uncertainty; and nothing is an emitter.
///
/// Found a defect: frame 0 sees neither lamp, and five of the objects it sees (floor, three
/// walls, cabinet) were flagged emitters: lit from directions no frame observed, they send
/// out more than the observed part of their hemispheres brings (apparent albedo above 1).
/// Replays of the sample's first 1-12 frames flagged up to seven objects, 20 frames still
/// the ceiling. Fixed: an emitter must stay above albedo 1 even with every unobserved
/// direction as bright as the brightest surface seen (`estimate::albedo`, "Emitters"); the
/// candidates keep their role in the fills, so no other estimate moved (the sample, studio
/// and loft replays byte-identical). A first attempt made the same bound decide
/// the fills too and moved albedos with the exposure; reverted then.
#[test]
fn one_frame_only() {
    let (r, _dir) = run(MemSequence::plain(sample_frames(1)), sample_mesh(), small());
    let s = &r.snapshot;
    assert_bounded(s);
    assert_eq!(s.frames_used, 1);
    let mut seen = 0;
    for o in &s.objects {
        eprintln!(
            "object {}: obs {} albedo {:?} conf {} frac {} diffuse_only {} r {} s {} sig {:?} {:?}",
            o.id,
            o.observations,
            o.albedo,
            o.uncertainty.albedo_confidence,
            o.uncertainty.observed_fraction,
            o.diffuse_only,
            o.roughness,
            o.specular,
            o.uncertainty.roughness_sigma,
            o.uncertainty.specular_sigma
        );
        if o.observations == 0 {
            assert_eq!(o.uncertainty.observed_fraction, 0.0, "object {}", o.id);
            assert!(o.uncertainty.albedo_confidence < 0.5, "object {}", o.id);
        } else {
            seen += 1;
            assert!(o.uncertainty.observed_fraction > 0.0, "object {}", o.id);
        }
        if !o.diffuse_only {
            assert!(
                o.uncertainty.roughness_sigma.is_some() && o.uncertainty.specular_sigma.is_some(),
                "object {}: lobe without uncertainty",
                o.id
            );
        }
    }
    assert!(seen >= 3, "frame 0 sees several objects");
    for o in &s.objects {
        assert!(!o.emitter, "object {} flagged an emitter from frame 0 alone", o.id);
    }
    for lamp in [7, 8] {
        assert_eq!(object(s, lamp).observations, 0, "frame 0 does not see lamp {lamp}");
    }
}

/// The running statistics of an element fed the same frame 1000 times are exactly those of
/// the frame: mean bit-identical, variance zero, robust diffuse estimate bit-identical.
#[test]
fn repeated_frame_leaves_the_radiance_statistics_exact() {
    let mesh = sample_mesh();
    let caster = RayCaster::new(&mesh);
    let elements = Arc::new(SurfaceElements::new(&mesh, &ElementOptions::default()));
    let frame = sample_frames(1).remove(0);
    let obs = observe_frame(&frame, &mesh, &caster, &ObserveOptions::default());
    let mut once = RadianceField::new(elements.clone(), RadianceOptions::default(), 0);
    once.add_frame(&obs);
    let mut many = RadianceField::new(elements.clone(), RadianceOptions::default(), 0);
    for i in 0..1000 {
        let mut o = obs.clone();
        o.frame_index = i;
        many.add_frame(&o);
    }
    assert!(once.observed_count() > 100);
    for e in 0..elements.len() as u32 {
        let (Some(a), Some(b)) = (once.get(e), many.get(e)) else {
            assert_eq!(once.is_observed(e), many.is_observed(e));
            continue;
        };
        assert_eq!(b.frames, 1000);
        assert_eq!(a.mean(), b.mean(), "element {e}: mean drifted");
        assert_eq!(b.variance(), matfusion::Rgb::ZERO, "element {e}");
        assert_eq!(
            once.diffuse(e).unwrap().radiance,
            many.diffuse(e).unwrap().radiance,
            "element {e}"
        );
    }
}

/// The same frame 1000 times through the whole pipeline: bounded, and every albedo within
/// 2 % of the estimate after 200 repeats, the same objects flagged emitters. Every pixel is
/// observed in every frame (no redundant-frame thinning, whose keyed pixel grid would add
/// genuinely new observations), so more repeats add irradiance rays and BRDF offers only.
///
/// Found a defect: the satin ball's (object 11) albedo was 0.618 after 200 repeats and
/// 0.575 after 1000 (-7 %). The radiance statistics are exact (test above); of the ball's
/// 744 observed elements 7 reached the albedo's confidence threshold from this one view,
/// and refining their irradiance moved their Monte Carlo confidence across it, so single
/// elements with differing ratios entered and left the ratio of sums. Fixed by tapering the
/// weights from the threshold up (`estimate::albedo`, `AlbedoOptions::confidence_taper`):
/// now within 2 %, moving only as the irradiance itself converges.
#[test]
fn same_frame_a_thousand_times_does_not_drift() {
    let opts = || {
        let mut o = small();
        o.redundant = None;
        o.reject_edges = false;
        o.budget.irradiance_rays = 3_000;
        o.budget.brdf_rays = 6_000;
        o
    };
    let base = sample_frames(1);
    let plan = |n: usize| (0..n).map(|_| (0, 1.0)).collect::<Vec<_>>();
    let t = std::time::Instant::now();
    let (few, _d1) = run(
        MemSequence::new(base.clone(), plan(200), Vec3::ZERO),
        sample_mesh(),
        opts(),
    );
    let (many, _d2) = run(MemSequence::new(base, plan(1000), Vec3::ZERO), sample_mesh(), opts());
    eprintln!("200 + 1000 frames in {:.1?}", t.elapsed());
    assert_eq!(many.metrics.frames.used, 1000);
    assert_bounded(&many.snapshot);
    // The diffuse reconstruction's albedo of every object (radiance and irradiance only),
    // and the albedo of objects diffuse in both runs. A glossy object's lobe-corrected albedo
    // follows its BRDF fit, which 1000 frames offer 50 times the observations: reported.
    for (a, b) in many.snapshot.objects.iter().zip(&few.snapshot.objects) {
        assert_eq!(a.emitter, b.emitter, "object {}", a.id);
        let pairs = [
            (a.apparent_albedo, b.apparent_albedo),
            if a.diffuse_only && b.diffuse_only {
                (a.albedo, b.albedo)
            } else {
                (None, None)
            },
        ];
        for (p, q) in pairs {
            if let (Some(p), Some(q)) = (p, q) {
                for c in 0..3 {
                    let d = (p[c] - q[c]).abs() / q[c].max(0.02);
                    assert!(d < 0.02, "object {}: {p:?} after 1000 vs {q:?} after 200", a.id);
                }
            }
        }
        eprintln!(
            "object {}: albedo {:?} (200: {:?}), apparent {:?} (200: {:?}), emitter {}, confidence {}, diffuse_only {} (200: {}), roughness {} (200: {})",
            a.id, a.albedo, b.albedo, a.apparent_albedo, b.apparent_albedo, a.emitter, a.uncertainty.albedo_confidence, a.diffuse_only, b.diffuse_only, a.roughness, b.roughness
        );
    }
}

/// Every frame scaled by 2: albedos bit-identical, emissions exactly doubled.
#[test]
fn uniform_exposure_scale_scales_emission_only() {
    let base = sample_frames(6);
    let plan = |k: f32| (0..6).map(|i| (i, k)).collect::<Vec<_>>();
    let (a, _d1) = run(
        MemSequence::new(base.clone(), plan(1.0), Vec3::ZERO),
        sample_mesh(),
        small(),
    );
    let (b, _d2) = run(MemSequence::new(base, plan(2.0), Vec3::ZERO), sample_mesh(), small());
    assert_bounded(&b.snapshot);
    for (x, y) in a.snapshot.objects.iter().zip(&b.snapshot.objects) {
        assert_eq!(x.albedo, y.albedo, "object {}: albedo changed with exposure", x.id);
        assert_eq!(x.emitter, y.emitter, "object {}", x.id);
        if let (Some(e1), Some(e2)) = (x.emission, y.emission) {
            assert_eq!(e1.map(|v| 2.0 * v), e2, "object {}: emission not doubled", x.id);
        }
        assert_eq!((x.roughness, x.specular), (y.roughness, y.specular), "object {}", x.id);
    }
}

/// Exposure alternating 1, 2, 1, 2, ... over 20 frames: bounded; the albedos the clean run
/// is confident of (albedo confidence at least 0.3) within 10 % of the clean ones, emissions
/// between the clean ones and twice them, the same emitters. No frame of the 20 sees the
/// window: both runs infer its light, within two sigmas of each other, and an albedo may
/// move by its share of that light more (`uncertainty.unexplained_light`: the alternating
/// run's inferred window differs from the clean run's by 20 %, within its sigma of 18 %).
///
/// Over the first 8 frames (as this case ran before emitters needed confidence), the walls
/// were reported as emitters in both runs and so never compared; reported as reflectors, with
/// confidences of 0.06-0.12 (most of their hemispheres unobserved, a few elements seen in one
/// or two frames), their albedos differ by up to 30 % between the exposure patterns: an
/// element seen only at exposure 2 beside surroundings seen at both is what alternating
/// exposure does to a ratio. Their low confidence is the estimate's statement of that.
#[test]
fn alternating_exposure_stays_bounded() {
    let base = sample_frames(20);
    let (a, _d1) = run(MemSequence::plain(base.clone()), sample_mesh(), small());
    let plan = (0..20).map(|i| (i, if i % 2 == 1 { 2.0 } else { 1.0 })).collect();
    let (b, _d2) = run(MemSequence::new(base, plan, Vec3::ZERO), sample_mesh(), small());
    assert_bounded(&b.snapshot);
    let mut compared = 0;
    let (mut d, mut id) = (0.0f32, 0);
    for (x, y) in b.snapshot.objects.iter().zip(&a.snapshot.objects) {
        assert_eq!(
            x.emitter, y.emitter,
            "object {}: emitter flag changed with the exposure",
            x.id
        );
        eprintln!(
            "object {}: albedo {:?} (clean {:?}), confidence {} (clean {})",
            x.id, x.albedo, y.albedo, x.uncertainty.albedo_confidence, y.uncertainty.albedo_confidence
        );
        let (Some(p), Some(q)) = (x.albedo, y.albedo) else {
            continue;
        };
        if y.uncertainty.albedo_confidence < 0.3 {
            continue;
        }
        compared += 1;
        for c in 0..3 {
            // Beyond 10 %, what the object's albedo rests on of the inferred light.
            let r = (p[c] - q[c]).abs() / q[c].max(0.02) - y.uncertainty.unexplained_light;
            if r > d {
                (d, id) = (r, x.id);
            }
        }
    }
    assert!(compared >= 4, "only {compared} confident albedos to compare");
    eprintln!(
        "alternating exposure: largest albedo change beyond the inferred light's share {:.1} % (object {id})",
        100.0 * d
    );
    assert!(d < 0.10, "object {id}: {:.1} %", 100.0 * d);
    let (la, lb) = (&a.snapshot.light, &b.snapshot.light);
    eprintln!("light clean {la:?}\nlight alternating {lb:?}");
    assert_eq!(la.accepted, lb.accepted, "the same light inferred");
    for (x, y) in la.inferred.iter().zip(&lb.inferred) {
        assert_eq!(x.id, y.id);
        for c in 0..3 {
            let s = (x.emission_sigma[c].powi(2) + y.emission_sigma[c].powi(2)).sqrt();
            assert!(
                (x.emission[c] - y.emission[c]).abs() <= 2.0 * s,
                "inferred light on object {}: {:?} vs {:?}",
                x.id,
                x.emission,
                y.emission
            );
        }
    }
    for (x, y) in a.snapshot.objects.iter().zip(&b.snapshot.objects) {
        if let (Some(e1), Some(e2)) = (x.emission, y.emission) {
            for c in 0..3 {
                assert!(
                    e2[c] >= 0.99 * e1[c] && e2[c] <= 2.01 * e1[c],
                    "object {}: {e2:?} vs {e1:?}",
                    x.id
                );
            }
        }
    }
}
