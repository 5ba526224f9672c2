//! The per-object BRDF fit against ground truth: the shipped sample was rendered by the
//! reference path tracer (cross-checked against Mitsuba 3) with known materials; the fit
//! sees only its frames, poses and mesh.

use std::collections::HashMap;

use glam::Vec3;
use matfusion::estimate::brdf_fit::{BrdfFitOptions, ObjectBrdfFit, PixelFootprint, SpecularObservation};
use matfusion::frame::Frame;
use matfusion::io::sequence::open_sequence;
use matfusion::mesh::Mesh;
use matfusion::raycast::RayCaster;

struct Pix {
    tri: u32,
    obj: u32,
    pos: Vec3,
    wo: Vec3,
    n: Vec3,
    l: Vec3,
    fp: PixelFootprint,
}

fn pixels(f: &Frame, mesh: &Mesh, caster: &RayCaster) -> Vec<Pix> {
    let cam = matfusion::camera::Camera {
        pose: f.pose,
        intrinsics: f.intrinsics,
    };
    let mut out = Vec::new();
    for y in 0..f.intrinsics.height {
        for x in 0..f.intrinsics.width {
            if f.image.flag(x, y) != 0 {
                continue;
            }
            let (o, d) = cam.ray(x as f32, y as f32);
            let Some(h) = caster.closest_hit(o, d, 0.0, f32::INFINITY) else {
                continue;
            };
            let mut n = mesh.face_normal(h.triangle as usize);
            if n.dot(-d) <= 0.0 {
                n = -n;
            }
            out.push(Pix {
                tri: h.triangle,
                obj: h.object,
                pos: o + d * h.t,
                wo: -d,
                n,
                l: f.image.get(x, y),
                fp: PixelFootprint {
                    camera: cam,
                    pixel: [x as f32, y as f32],
                },
            });
        }
    }
    out
}

/// The shipped sample: its mesh, a ray caster over it, its truth and every frame's pixels.
fn load_sample() -> (Mesh, RayCaster, serde_json::Value, Vec<Vec<Pix>>) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
    let seq = open_sequence(&root).unwrap();
    let mesh = matfusion::io::ply::read_ply(&root.join("mesh.ply")).unwrap();
    let caster = RayCaster::new(&mesh);
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("truth/materials.json")).unwrap()).unwrap();
    let frames: Vec<Vec<Pix>> = (0..seq.len())
        .map(|i| pixels(&seq.read_frame(i).unwrap(), &mesh, &caster))
        .collect();
    (mesh, caster, truth, frames)
}

/// Offers every pixel of object `id` to `fit`, with its footprint.
fn offer_all(fit: &mut ObjectBrdfFit, frames: &[Vec<Pix>], id: u32, mesh: &Mesh, caster: &RayCaster) {
    for p in frames.iter().flatten().filter(|p| p.obj == id) {
        let o = SpecularObservation {
            element: p.tri,
            position: p.pos,
            normal: p.n,
            geometric_normal: p.n,
            wo: p.wo,
            radiance: p.l,
            footprint: Some(p.fp),
        };
        fit.offer(&o, caster, &|h| h.triangle, &|h| {
            let n = mesh.face_normal(h.triangle as usize);
            (n, n)
        });
    }
}

#[test]
fn glossy_objects_of_the_sample_recover_roughness_and_specular() {
    let (mesh, caster, truth, frames) = load_sample();
    // A plain radiance field: the mean observed radiance per triangle, unobserved triangles
    // filled with their object's mean.
    let mut sum: HashMap<u32, (Vec3, u32)> = HashMap::new();
    let mut obj_sum: HashMap<u32, (Vec3, u32)> = HashMap::new();
    for p in frames.iter().flatten() {
        let e = sum.entry(p.tri).or_default();
        e.0 += p.l;
        e.1 += 1;
        let o = obj_sum.entry(p.obj).or_default();
        o.0 += p.l;
        o.1 += 1;
    }
    let field: Vec<Vec3> = (0..mesh.num_triangles() as u32)
        .map(|t| match sum.get(&t) {
            Some((s, c)) => *s / *c as f32,
            None => obj_sum
                .get(&mesh.face_object[t as usize])
                .map_or(Vec3::ZERO, |(s, c)| *s / *c as f32),
        })
        .collect();
    let radiance_of = |t: u32| field[t as usize];

    let mut report = Vec::new();
    let mut failures = Vec::new();
    for obj in truth["objects"].as_array().unwrap() {
        let id = obj["id"].as_u64().unwrap() as u32;
        if obj["emitter"].as_bool().unwrap() {
            continue;
        }
        let mut fit = ObjectBrdfFit::new(id, BrdfFitOptions::default(), 1);
        offer_all(&mut fit, &frames, id, &mesh, &caster);
        let r = fit.fit(&radiance_of).expect("a fit");
        let (tr, ts) = (
            obj["roughness"].as_f64().unwrap() as f32,
            obj["specular"].as_f64().unwrap() as f32,
        );
        report.push(format!(
            "{:>14}: roughness {:.3} (+-{:.3}, truth {tr}), specular {:.3} (+-{:.3}, truth {ts}), diffuse_only {}, explained {:.2}, {} obs",
            obj["name"].as_str().unwrap(),
            r.roughness,
            r.roughness_sigma,
            r.specular,
            r.specular_sigma,
            r.diffuse_only,
            r.explained,
            r.observations
        ));
        let ok = if ts > 0.0 {
            !r.diffuse_only && (r.roughness - tr).abs() <= 0.05 && (r.specular - ts).abs() <= 0.15
        } else {
            r.diffuse_only
        };
        if !ok {
            failures.push(obj["name"].as_str().unwrap().to_string());
        }
    }
    println!("{}", report.join("\n"));
    assert!(failures.is_empty(), "failed: {failures:?}\n{}", report.join("\n"));

    // The reported uncertainty is not overconfident: across seeds of the fit (its Monte
    // Carlo directions and its reservoir) the estimates scatter by no more than about the
    // sigma each fit reports (the jackknife also carries the observations' own scatter, so it
    // may be larger, but not absurdly: under a quarter of the parameter range).
    for obj in truth["objects"].as_array().unwrap() {
        if obj["emitter"].as_bool().unwrap() || obj["specular"].as_f64().unwrap() == 0.0 {
            continue;
        }
        let id = obj["id"].as_u64().unwrap() as u32;
        let fits: Vec<_> = (1..=5u64)
            .map(|seed| {
                let mut fit = ObjectBrdfFit::new(id, BrdfFitOptions::default(), seed);
                offer_all(&mut fit, &frames, id, &mesh, &caster);
                fit.fit(&radiance_of).expect("a fit")
            })
            .collect();
        let spread = |v: Vec<f32>| {
            let m = v.iter().sum::<f32>() / v.len() as f32;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f32>() / (v.len() - 1) as f32).sqrt()
        };
        let sd_r = spread(fits.iter().map(|f| f.roughness).collect());
        let sd_s = spread(fits.iter().map(|f| f.specular).collect());
        let sig_r = fits.iter().map(|f| f.roughness_sigma).sum::<f32>() / 5.0;
        let sig_s = fits.iter().map(|f| f.specular_sigma).sum::<f32>() / 5.0;
        let name = obj["name"].as_str().unwrap();
        println!(
            "{name:>14}: across 5 seeds roughness sd {sd_r:.4} (mean sigma {sig_r:.4}), specular sd {sd_s:.4} (mean sigma {sig_s:.4})"
        );
        assert!(
            sd_r <= 2.0 * sig_r + 0.005 && sd_s <= 2.0 * sig_s + 0.01,
            "{name}: overconfident sigma"
        );
        assert!(sig_r < 0.25 && sig_s < 0.25, "{name}: sigma uninformative");
    }
}

/// Top-ups ([`ObjectBrdfFit::top_up`]) add directions to stored observations within the ray
/// budget given, one batch per observation in turn, up to the configured maximum; the
/// result is deterministic, and the extra directions pay: starting from 2 directions per
/// lobe, the sample's glossy balls are recovered within the replay tests' tolerances with
/// top-ups to 16, and the reported sigmas shrink.
#[test]
fn top_ups_add_directions_within_the_budget_and_sharpen_the_fit() {
    let (mesh, caster, truth, frames) = load_sample();
    let mut sum: HashMap<u32, (Vec3, u32)> = HashMap::new();
    for p in frames.iter().flatten() {
        let e = sum.entry(p.tri).or_default();
        e.0 += p.l;
        e.1 += 1;
    }
    let field: Vec<Vec3> = (0..mesh.num_triangles() as u32)
        .map(|t| sum.get(&t).map_or(Vec3::ZERO, |(s, c)| *s / *c as f32))
        .collect();
    let radiance_of = |t: u32| field[t as usize];
    for obj in truth["objects"].as_array().unwrap() {
        if obj["emitter"].as_bool().unwrap() || obj["specular"].as_f64().unwrap() == 0.0 {
            continue;
        }
        let id = obj["id"].as_u64().unwrap() as u32;
        let name = obj["name"].as_str().unwrap();
        let (tr, ts) = (
            obj["roughness"].as_f64().unwrap() as f32,
            obj["specular"].as_f64().unwrap() as f32,
        );
        let make = || {
            let mut fit = ObjectBrdfFit::new(
                id,
                BrdfFitOptions {
                    samples_per_lobe: 2,
                    max_samples_per_lobe: 16,
                    reservoir: 1500,
                    ..BrdfFitOptions::default()
                },
                1,
            );
            offer_all(&mut fit, &frames, id, &mesh, &caster);
            fit
        };
        let mut fit = make();
        let before = fit.fit(&radiance_of).expect("a fit");
        assert!(fit.wants_top_up());
        let per = fit.rays_per_top_up();
        // A budget that is not a multiple of a batch: whole batches only, never over it.
        let budget = 10 * per + per / 2;
        let rays = fit.top_up(budget, &caster, &|h| h.triangle);
        assert_eq!(rays, 10 * per, "{name}: rays of a bounded top-up");
        let mut total = rays;
        loop {
            let r = fit.top_up(u64::MAX, &caster, &|h| h.triangle);
            total += r;
            if r == 0 {
                break;
            }
        }
        // 2 -> 16 directions per lobe: 7 further batches for every stored observation.
        assert_eq!(total, 7 * per * fit.kept() as u64, "{name}: rays to the maximum");
        assert!(!fit.wants_top_up());
        let after = fit.fit(&radiance_of).expect("a fit");
        // Deterministic: the same offers and top-ups (in other budget slices) give the same fit.
        let mut again = make();
        while again.top_up(3 * per, &caster, &|h| h.triangle) > 0 {}
        assert_eq!(again.fit(&radiance_of).unwrap(), after, "{name}: not deterministic");
        println!(
            "{name:>14}: 2 directions per lobe {:.3}/{:.3} (sigma {:.3}/{:.3}); topped up to 16 {:.3}/{:.3} (sigma {:.3}/{:.3}); truth {tr}/{ts}",
            before.roughness,
            before.specular,
            before.roughness_sigma,
            before.specular_sigma,
            after.roughness,
            after.specular,
            after.roughness_sigma,
            after.specular_sigma
        );
        assert!(
            !after.diffuse_only && (after.roughness - tr).abs() <= 0.05 && (after.specular - ts).abs() <= 0.15,
            "{name}: topped-up fit off the truth"
        );
        assert!(
            after.roughness_sigma < before.roughness_sigma && after.specular_sigma < before.specular_sigma,
            "{name}: top-ups did not sharpen the fit"
        );
    }
}
