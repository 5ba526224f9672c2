//! 8-bit captures of zoo rooms (`matfusion ldr`: exposure, sRGB, clipping, JPEG) replayed
//! as a user's phone or RGB-D capture would be: every emitter clips, its radiance is
//! unknown and solved from the light it casts. The truth is the generator's (Mitsuba 3);
//! its emission is in the camera's units once multiplied by the capture's exposure.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use matfusion::app::bench::zoo::{compare_run, read_zoo_truth, ObjectRow, ZooTruth};
use matfusion::app::ldr::{convert_to_ldr, Exposure, LdrOptions};
use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{Pipeline, PipelineOptions, RunReport};

fn zoo(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/zoo").join(name)
}

fn replay(seq: &Path) -> RunReport {
    let (mesh, _) = load_mesh(&seq.join("mesh.ply")).unwrap();
    let out = tempfile::tempdir().unwrap();
    Pipeline::replay(
        open_sequence(seq).unwrap(),
        mesh,
        out.path(),
        PipelineOptions::default(),
    )
    .run()
    .unwrap()
}

fn rows_of(truth: &ZooTruth, report: &RunReport) -> Vec<ObjectRow> {
    let (rows, _) = compare_run(truth, &report.snapshot, 1, 0.3);
    for r in &rows {
        println!(
            "{:>2} {:<14} vis {:.2} albedo err {:.4} emitter {}/{} emission err {:.4}",
            r.id, r.name, r.visible_fraction, r.albedo_error, r.truth_emitter, r.est_emitter, r.emission_error
        );
    }
    rows
}

fn p90(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * 0.9).round() as usize]
}

/// z02 (an L-shaped room lit by a lamp and three windows, 22:1) as a JPEG capture (quality
/// 92, sRGB, 3 % of the pixels clipped): every emitter clips. Without the solve of clipped
/// emitters their radiance was the clip level, 8 objects were reported emitters that are
/// not, and the albedos read 28 % high at the median (up to 1.0). Held to: every emitter
/// found, none false, the constrained ones' radiance within 12 % (measured 2-4 %), the
/// Lambertian p90 within 8 % (measured 3.4 %).
#[test]
fn every_emitter_clipped_still_gives_the_albedos() {
    let dir = tempfile::tempdir().unwrap();
    let ldr = convert_to_ldr(&zoo("z02"), dir.path(), &LdrOptions::default()).unwrap();
    println!("{ldr:?}");
    assert!((ldr.clipped_share - 0.03).abs() < 0.01, "{ldr:?}");
    let truth = read_zoo_truth(dir.path()).unwrap();
    let report = replay(dir.path());
    let rows = rows_of(&truth, &report);
    let light = &report.snapshot.light;
    println!("{:?}", light.clipped);
    // Every emitter a frame saw clipped, and is reported an emitter with its radiance solved.
    let seen: Vec<&ObjectRow> = rows
        .iter()
        .filter(|r| r.truth_emitter && r.visible_fraction > 0.0)
        .collect();
    assert!(seen.len() >= 3);
    for r in &seen {
        assert!(r.est_emitter, "emitter {} missed", r.name);
        let c = light.clipped.iter().find(|c| c.id == r.id);
        let c = c.unwrap_or_else(|| panic!("emitter {} did not clip", r.name));
        if c.constrained {
            assert!(
                r.emission_error <= 0.12,
                "{}: emission error {}",
                r.name,
                r.emission_error
            );
        }
    }
    // Never a false emitter.
    for r in rows.iter().filter(|r| r.est_emitter) {
        assert!(r.truth_emitter, "{} reported an emitter", r.name);
    }
    // The Lambertian objects seen over 30 % of their area: p90 of the relative error <= 8 %.
    let errors: Vec<f64> = rows
        .iter()
        .filter(|r| r.judged && !r.truth_emitter && !r.truth_glossy)
        .map(|r| r.albedo_error)
        .collect();
    assert!(errors.len() >= 8);
    let p = p90(errors);
    println!("Lambertian albedo error p90 {p:.4}");
    assert!(p <= 0.08, "p90 {p}");
    assert_eq!(report.metrics.clipped_emitters.emitters, light.clipped.len());
}

/// The same frames at two exposures a factor 2 apart (lossless PNG, so that only the
/// exposure differs): the albedos do not depend on it, although the radiance the camera
/// reports, and so every emitter's solved radiance, doubles.
#[test]
fn albedos_do_not_depend_on_the_exposure() {
    let run = |exposure: f32| {
        let dir = tempfile::tempdir().unwrap();
        let opts = LdrOptions {
            exposure: Exposure::Fixed(exposure),
            jpeg_quality: None,
            ..LdrOptions::default()
        };
        let ldr = convert_to_ldr(&zoo("z40"), dir.path(), &opts).unwrap();
        println!("{ldr:?}");
        let report = replay(dir.path());
        let albedo: BTreeMap<u32, [f32; 3]> = report
            .snapshot
            .objects
            .iter()
            .filter(|o| o.uncertainty.albedo_confidence > 0.3)
            .filter_map(|o| o.albedo.map(|a| (o.id, a)))
            .collect();
        (albedo, report.snapshot.light.clipped.clone())
    };
    let (a, ca) = run(3.0);
    let (b, cb) = run(6.0);
    assert!(!ca.is_empty() && ca.len() == cb.len(), "{ca:?} {cb:?}");
    for (x, y) in ca.iter().zip(&cb) {
        let ratio = y.emission[1] / x.emission[1];
        println!(
            "emitter {}: {:?} -> {:?} (ratio {ratio:.3})",
            x.id, x.emission, y.emission
        );
        assert!((ratio - 2.0).abs() < 0.2, "emission ratio {ratio}");
    }
    let mut worst = 0.0f32;
    let mut compared = 0;
    for (id, x) in &a {
        let Some(y) = b.get(id) else { continue };
        compared += 1;
        for c in 0..3 {
            let d = (x[c] - y[c]).abs() / x[c].max(0.02);
            worst = worst.max(d);
        }
        println!("object {id}: {x:?} vs {y:?}");
    }
    println!("worst relative albedo difference {worst:.4} over {compared} objects");
    assert!(compared >= 8);
    assert!(worst <= 0.03, "{worst}");
}
