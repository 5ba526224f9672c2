//! End to end against ground truth: `replay` of the shipped sample (rendered by the reference
//! path tracer, which is cross-checked against Mitsuba 3) recovers the materials written in
//! its `truth/materials.json`, which the estimator never reads. Also: errors shrink as frames
//! accumulate.

use std::path::Path;

use matfusion::estimate::MaskBox;
use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{FrameBudget, Pipeline, PipelineOptions};

use crate::common;
use common::rel;

/// The replay of all the sample's frames, shared by the tests of this file (run once).
fn full_run() -> &'static serde_json::Value {
    static FULL: std::sync::OnceLock<serde_json::Value> = std::sync::OnceLock::new();
    FULL.get_or_init(|| run(None))
}

fn run(frames: Option<usize>) -> serde_json::Value {
    run_with(PipelineOptions {
        max_frames: frames,
        budget: FrameBudget {
            publish_every: 0,
            ..FrameBudget::full()
        },
        ..Default::default()
    })
}

fn run_with(opts: PipelineOptions) -> serde_json::Value {
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
    let out = tempfile::tempdir().unwrap();
    let (mesh, _) = load_mesh(&seq.join("mesh.ply")).unwrap();
    Pipeline::replay(open_sequence(&seq).unwrap(), mesh, out.path(), opts)
        .run()
        .unwrap();
    serde_json::from_slice(&std::fs::read(out.path().join("materials.json")).unwrap()).unwrap()
}

#[test]
fn replay_of_the_sample_recovers_its_true_materials() {
    let (lines, failures) = common::compare_to_truth(full_run(), &truth());
    println!("{}", lines.join("\n"));
    assert!(failures.is_empty(), "failed: {failures:?}\n{}", lines.join("\n"));
}

fn truth() -> serde_json::Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
    serde_json::from_slice(&std::fs::read(root.join("truth/materials.json")).unwrap()).unwrap()
}

/// Mean over the Lambertian objects (other than `except`) of the max-channel relative albedo
/// error, and the per-object figures.
fn lambertian_error(est: &serde_json::Value, except: &[u64]) -> (f64, Vec<String>) {
    let t = truth();
    let mut errs = Vec::new();
    let mut lines = Vec::new();
    for o in t["objects"].as_array().unwrap() {
        let id = o["id"].as_u64().unwrap();
        if o["emitter"] == true || o["specular"].as_f64().unwrap() > 0.0 || except.contains(&id) {
            continue;
        }
        let e = est["objects"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["id"].as_u64() == Some(id))
            .unwrap();
        // No albedo yet (unobserved, or flagged as an emitter this early): counted as 100 %.
        let err = if e["albedo"].is_array() {
            rel(&e["albedo"], &o["albedo"]).iter().cloned().fold(0.0, f64::max)
        } else {
            1.0
        };
        lines.push(format!("{}: {:.2}%", o["name"].as_str().unwrap(), 100.0 * err));
        errs.push(err);
    }
    (errs.iter().sum::<f64>() / errs.len() as f64, lines)
}

#[test]
fn an_unobserved_ceiling_is_lit_by_the_radiosity_step() {
    // The ceiling (object 2) is never used as an observation, as if the capture never
    // looked up; the lamp in it still is. Its light is solved for (radiosity step).
    let full = lambertian_error(full_run(), &[2]);
    let hole = |samples: u32| {
        run_with(PipelineOptions {
            budget: FrameBudget {
                publish_every: 10,
                ..FrameBudget::full()
            },
            ignore_objects: vec![2],
            unobserved_samples: samples,
            ..Default::default()
        })
    };
    let solved = lambertian_error(&hole(32), &[2]);
    let black = lambertian_error(&hole(0), &[2]);
    println!("full {:.2}% {:?}", 100.0 * full.0, full.1);
    println!("ceiling unobserved, radiosity {:.2}% {:?}", 100.0 * solved.0, solved.1);
    println!(
        "ceiling unobserved, treated as black {:.2}% {:?}",
        100.0 * black.0,
        black.1
    );
    // Measured: full 1.9 %, radiosity 8.3 %, black 19.4 %. The goal (within twice the
    // fully observed error) is NOT met here and cannot be: with none of the ceiling seen, its
    // albedo is unknowable, and the radiosity step assumes the observed objects' mean albedo
    // (~0.55) for a ceiling whose true albedo is 0.8. (With a fifth of it seen, the goal is met:
    // `a_mostly_unseen_ceiling_is_solved_from_its_seen_part`.) Asserted: the step more than
    // halves the error of treating the ceiling as black, and stays below 10 %.
    assert!(
        solved.0 < 0.5 * black.0,
        "the radiosity step must help: black {:.4} vs {:.4}",
        black.0,
        solved.0
    );
    assert!(solved.0 < 0.10, "radiosity {:.4} vs full {:.4}", solved.0, full.0);
}

/// The object `id` of a published `materials.json`.
fn object(est: &serde_json::Value, id: u64) -> &serde_json::Value {
    est["objects"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["id"].as_u64() == Some(id))
        .unwrap()
}

#[test]
fn a_mostly_unseen_ceiling_is_solved_from_its_seen_part() {
    // Every observation of the ceiling (object 2, the plane z = 2.6) east of x = 0.8 m is
    // dropped: only a strip along the west wall, a fifth of the ceiling and far from the lamp,
    // is ever seen. The lamp (z = 2.58) stays observed. The ceiling's albedo comes from its
    // seen strip, and the light of the rest is solved for from it (radiosity step).
    let hidden = MaskBox {
        min: glam::Vec3::new(0.8, -1.0, 2.595),
        max: glam::Vec3::new(5.0, 5.0, 3.0),
    };
    let partial = run_with(PipelineOptions {
        budget: FrameBudget {
            publish_every: 0,
            ..FrameBudget::full()
        },
        mask_boxes: vec![hidden],
        ..Default::default()
    });
    let (ceiling, full_ceiling) = (object(&partial, 2), object(full_run(), 2));
    let seen = ceiling["uncertainty"]["observed_fraction"].as_f64().unwrap();
    let obs = ceiling["observations"].as_u64().unwrap();
    let full_obs = full_ceiling["observations"].as_u64().unwrap();
    println!(
        "ceiling: {:.1} % of its area observed, {obs} observations (fully observed run: {full_obs})",
        100.0 * seen
    );
    // The strip really is seen in the walk, and the rest really is not.
    assert!((0.15..=0.25).contains(&seen), "observed fraction {seen}");
    assert!(obs >= 1000 && obs * 4 < full_obs, "{obs} of {full_obs}");
    // The seen strip sees less of the room's light from observed surfaces: the confidence
    // of the floor, lit mostly by the ceiling, falls.
    let conf = |est: &serde_json::Value| object(est, 1)["uncertainty"]["albedo_confidence"].as_f64().unwrap();
    println!(
        "floor albedo confidence {:.2} (fully observed run {:.2})",
        conf(&partial),
        conf(full_run())
    );
    assert!(conf(&partial) < conf(full_run()) - 0.1);

    let full = lambertian_error(full_run(), &[]);
    let part = lambertian_error(&partial, &[]);
    println!("full {:.2}% {:?}", 100.0 * full.0, full.1);
    println!("ceiling 80 % unobserved {:.2}% {:?}", 100.0 * part.0, part.1);
    // Issue 3: the albedo error of the observed objects (the partly seen ceiling included)
    // stays within twice that of the fully observed run. Measured: full 1.7 %, partial 1.5 %.
    assert!(part.0 <= 2.0 * full.0, "partial {:.4} vs full {:.4}", part.0, full.0);
    let ceiling_err = rel(&ceiling["albedo"], &object(&truth(), 2)["albedo"]);
    assert!(ceiling_err.iter().all(|&e| e < 0.05), "ceiling {ceiling_err:?}");
}

#[test]
fn albedo_errors_shrink_as_frames_accumulate() {
    // 25 %, 50 % and 100 % of the sample's frames, in capture order.
    let errs: Vec<f64> = [Some(10usize), Some(20), None]
        .iter()
        .map(|&n| match n {
            Some(n) => lambertian_error(&run(Some(n)), &[]).0,
            None => lambertian_error(full_run(), &[]).0,
        })
        .collect();
    println!(
        "mean Lambertian max-channel albedo error after 25/50/100 % of the frames: {:.1} % / {:.1} % / {:.1} %",
        100.0 * errs[0],
        100.0 * errs[1],
        100.0 * errs[2]
    );
    assert!(errs[2] <= errs[1] && errs[1] <= errs[0], "{errs:?}");
    assert!(errs[2] < 0.03, "{errs:?}");
}
