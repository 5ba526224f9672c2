//! The estimator's albedo against the shipped sample's ground truth.
//!
//! `replay/sample_room` was rendered by the reference path tracer from `scene.json`; its
//! true materials are in `truth/materials.json`. Here the estimator sees only what a
//! capture gives (the 40 HDR frames, their poses, the mesh with object ids) and its
//! per-object albedo is compared with the truth file, which the estimator never reads.
//!
//! Assertions: every Lambertian non-emitter (specular 0) within 5 % relative error on the
//! *mean of the channels* (and 6.5 % in every channel); both emitters flagged with apparent
//! albedo above 1.
//!
//! The remaining error is mostly the sample's, not the estimator's: the frames were
//! rendered with `max_depth = 5` (at most four reflections), and rendering the sample's
//! frames 0 and 20 again with depth 40 shows that depth 5 lacks 4-12 % of the radiance of
//! the walls (most in red, where the albedos are highest). The estimator takes the observed
//! radiance as the light arriving from each surface, but a surface lit by a depth-truncated
//! neighbour received one reflection less than the neighbour shows, so `E` comes out a few
//! per cent high and every albedo a few per cent low (-2 to -6 % here, red worst). The glossy balls
//! are reported, not asserted (their highlights and broad specular lobes belong to the
//! per-object BRDF fit). Errors after 25 %, 50 % and 100 % of the frames are reported;
//! only the robust part (the full set is at least as good as a quarter, on the mean error
//! over the Lambertian objects) is asserted.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use matfusion::estimate::{
    estimate_albedo, observe_frame, AlbedoOptions, ElementOptions, FrameObservations, IrradianceOperator,
    IrradianceOptions, ObserveCounts, ObserveOptions, RadianceField, RadianceOptions, SurfaceElements,
};
use matfusion::io::ply::read_ply;
use matfusion::io::sequence::open_sequence;
use matfusion::raycast::RayCaster;
use matfusion::Rgb;

struct TruthObject {
    name: String,
    albedo: Rgb,
    specular: f32,
    emitter: bool,
}

fn read_truth(path: &Path) -> BTreeMap<u32, TruthObject> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let a: Vec<f32> = o["albedo"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect();
            (
                o["id"].as_u64().unwrap() as u32,
                TruthObject {
                    name: o["name"].as_str().unwrap().to_string(),
                    albedo: Rgb::new(a[0], a[1], a[2]),
                    specular: o["specular"].as_f64().unwrap() as f32,
                    emitter: o["emitter"].as_bool().unwrap(),
                },
            )
        })
        .collect()
}

/// Per object: (albedo, apparent, emitter flag, confidence).
type Estimates = BTreeMap<u32, (Option<Rgb>, Option<Rgb>, bool, f32)>;

fn estimate(
    elements: &Arc<SurfaceElements>,
    caster: &RayCaster,
    frames: &[FrameObservations],
    radiance: RadianceOptions,
    log: bool,
) -> Estimates {
    let mut field = RadianceField::new(elements.clone(), radiance, 0);
    for f in frames {
        field.add_frame(f);
    }
    let t = Instant::now();
    let mut op = IrradianceOperator::build(
        caster,
        &field,
        IrradianceOptions {
            initial_samples: 192,
            ..Default::default()
        },
        11,
    );
    let built = t.elapsed();
    let extra = op.refine(caster, &field, 1_000_000);
    let refined = t.elapsed();
    let g = op.gather(&field);
    let gathered = t.elapsed() - refined;
    if log {
        eprintln!(
            "irradiance: {} observed elements of {}, build {:.2?} ({} rays), refine +{} rays ({:.2?} total), \
             gather {:.2?}",
            field.observed_count(),
            elements.len(),
            built,
            op.rays_cast() - extra,
            extra,
            refined,
            gathered
        );
    }
    let report = estimate_albedo(&field, &g, &AlbedoOptions::default());
    if log {
        let mut acc = BTreeMap::<u32, [f64; 5]>::new();
        for (e, gi) in g.iter().enumerate() {
            if let Some(gi) = gi {
                let a = acc.entry(elements.object(e as u32)).or_default();
                let w = elements.area(e as u32) as f64;
                a[0] += w;
                a[1] += w * gi.observed_fraction as f64;
                a[2] += w * gi.filled_fraction as f64;
                a[3] += w * gi.unknown_fraction as f64;
                a[4] += w * gi.rel_std_error.min(10.0) as f64;
            }
        }
        for (id, a) in acc {
            eprintln!(
                "obj {id:>2}: observed {:.3} filled {:.3} unknown {:.3} mean rse {:.3}",
                a[1] / a[0],
                a[2] / a[0],
                a[3] / a[0],
                a[4] / a[0]
            );
        }
    }
    report
        .objects
        .iter()
        .map(|(&id, o)| (id, (o.albedo, o.apparent, o.emitter_candidate, o.confidence)))
        .collect()
}

fn rel_err(est: Rgb, truth: Rgb) -> Rgb {
    (est - truth).abs() / truth.max(Rgb::splat(1e-6))
}

#[test]
fn albedo_of_the_sample_room_matches_the_truth() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
    let truth = read_truth(&root.join("truth/materials.json"));
    let mesh = read_ply(&root.join("mesh.ply")).unwrap();
    let caster = RayCaster::new(&mesh);
    let elements = Arc::new(SurfaceElements::new(&mesh, &ElementOptions::default()));
    let seq = open_sequence(&root).unwrap();
    assert_eq!(seq.len(), 40);

    let mut observed = Vec::new();
    let mut counts = ObserveCounts::default();
    let mut observe_time = std::time::Duration::ZERO;
    for i in 0..seq.len() {
        let frame = seq.read_frame(i).unwrap();
        let t = Instant::now();
        let o = observe_frame(&frame, &mesh, &caster, &ObserveOptions::default());
        observe_time += t.elapsed();
        counts += o.counts;
        observed.push(o);
    }
    eprintln!(
        "observe: {:.2?} per frame ({} px); counts {counts:?}",
        observe_time / seq.len() as u32,
        observed[0].counts.selected
    );
    assert_eq!(counts.selected, 40 * 128 * 96);
    assert!(counts.observed as f64 > 0.8 * counts.selected as f64);
    assert_eq!(counts.miss + counts.clipped + counts.invalid + counts.non_finite, 0);

    let is_lambertian = |t: &TruthObject| !t.emitter && t.specular == 0.0;
    let report = |label: &str, est: &Estimates| -> f32 {
        let mut sum = 0.0;
        let mut n = 0;
        for (id, t) in &truth {
            let (albedo, apparent, flag, conf) = est[id];
            let line = match (t.emitter, albedo, apparent) {
                (true, _, Some(app)) => format!("apparent {app:.2} flagged {flag}"),
                (false, Some(a), _) => {
                    let e = rel_err(a, t.albedo);
                    if is_lambertian(t) {
                        sum += e.max_element();
                        n += 1;
                    }
                    format!(
                        "est {:.3} true {:.3} rel.err {:.3} max {:.1}% mean-ch {:.1}%",
                        a,
                        t.albedo,
                        e,
                        100.0 * e.max_element(),
                        100.0 * (a.element_sum() - t.albedo.element_sum()).abs() / t.albedo.element_sum()
                    )
                }
                _ => "no estimate".into(),
            };
            eprintln!("{label} {id:>2} {:<14} conf {conf:.2} {line}", t.name);
        }
        sum / n as f32
    };

    // All frames: the asserted estimate.
    let t = Instant::now();
    let full = estimate(&elements, &caster, &observed, RadianceOptions::default(), true);
    eprintln!("full estimate in {:.2?}", t.elapsed());
    let full_mean = report("100%", &full);
    for (id, t) in &truth {
        let (albedo, _, flag, _) = full[id];
        if t.emitter {
            assert!(flag, "emitter {} ({}) not flagged: {:?}", id, t.name, full[id]);
        } else if is_lambertian(t) {
            let a = albedo.unwrap();
            let e = rel_err(a, t.albedo);
            let mean_err = (a.element_sum() - t.albedo.element_sum()).abs() / t.albedo.element_sum();
            assert!(
                mean_err < 0.05,
                "{} ({}): est {a} true {} channel-mean rel.err {mean_err}",
                id,
                t.name,
                t.albedo
            );
            assert!(
                e.max_element() < 0.05,
                "{} ({}): est {a} true {} rel.err {e}",
                id,
                t.name,
                t.albedo
            );
            assert!(!flag);
        }
    }

    // Without the grazing-view cut (min_cos 0): the Schlick term's effect, reported.
    let no_cut = estimate(
        &elements,
        &caster,
        &observed,
        RadianceOptions {
            min_cos_diffuse: 0.0,
            ..Default::default()
        },
        false,
    );
    report("nocut", &no_cut);

    // Accumulating frames (in capture order).
    let q = estimate(&elements, &caster, &observed[..10], RadianceOptions::default(), false);
    let q_mean = report("25%", &q);
    let h = estimate(&elements, &caster, &observed[..20], RadianceOptions::default(), false);
    let h_mean = report("50%", &h);
    eprintln!(
        "mean over Lambertian objects of the max-channel rel.err: 25% {:.2}%, 50% {:.2}%, 100% {:.2}%",
        100.0 * q_mean,
        100.0 * h_mean,
        100.0 * full_mean
    );
    assert!(full_mean <= q_mean + 0.005, "{full_mean} vs {q_mean}");
}
