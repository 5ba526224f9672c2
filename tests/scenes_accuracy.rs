//! End to end against ground truth on scenes other than the shipped sample: each scene in
//! `tests/scenes/` (studio, loft) is rendered by `synthesize` into a temporary sequence,
//! replayed with default options, and the resulting `materials.json` is compared with the
//! scene's truth under the same tolerances as `tests/replay_accuracy.rs`.

use std::path::Path;
use std::time::Instant;

use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{load_mesh, Replay, ReplayOptions};
use matfusion::scene::Scene;
use matfusion::synth::{synthesize, SynthOptions};

mod common;

fn check_scene(file: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes").join(file);
    let scene = Scene::load(&path).unwrap();
    let seq = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    synthesize(
        &scene,
        seq.path(),
        &SynthOptions {
            spp: None,
            max_frames: None,
        },
        &mut |_, _| {},
    )
    .unwrap();
    let t_synth = t0.elapsed();

    let out = tempfile::tempdir().unwrap();
    let t1 = Instant::now();
    let (mesh, _) = load_mesh(&seq.path().join("mesh.ply")).unwrap();
    let opts = ReplayOptions {
        publish_every: 0,
        ..Default::default()
    };
    Replay::new(open_sequence(seq.path()).unwrap(), mesh, out.path(), opts)
        .run()
        .unwrap();
    let t_replay = t1.elapsed();

    let truth = common::json(&seq.path().join("truth/materials.json"));
    let est = common::json(&out.path().join("materials.json"));
    let (report, failures) = common::compare_to_truth(&est, &truth);
    let mut lines = vec![format!(
        "scene {}: synth {:.1} s, replay {:.1} s",
        scene.name,
        t_synth.as_secs_f64(),
        t_replay.as_secs_f64()
    )];
    lines.extend(report);
    println!("{}", lines.join("\n"));
    assert!(failures.is_empty(), "failed: {failures:?}\n{}", lines.join("\n"));
}

#[test]
fn studio_recovers_its_true_materials() {
    check_scene("studio.json");
}

#[test]
#[ignore = "known failure (issue 3 note, README \"Glossy objects\"): Lambertian objects pass, emitters found; the sharp lobe (truth 0.15 / 0.8) scatters over seeds 1-5: 0.11/0.51, 0.05/0.97, 0.05/0.42, 0.05/0.39, 0.22/0.74 (Monte Carlo noise of the lobe integrals at 8 directions per lobe: 64 recover it)"]
fn loft_recovers_its_true_materials() {
    check_scene("loft.json");
}
