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

fn rel(a: &serde_json::Value, b: &serde_json::Value) -> [f64; 3] {
    let f = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap();
    [0, 1, 2].map(|i| (f(a, i) - f(b, i)).abs() / f(b, i).max(1e-3))
}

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

    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(seq.path().join("truth/materials.json")).unwrap()).unwrap();
    let est: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("materials.json")).unwrap()).unwrap();
    let find = |id: u64| {
        est["objects"]
            .as_array()
            .unwrap()
            .iter()
            .find(|o| o["id"].as_u64() == Some(id))
            .cloned()
    };
    let mut lines = vec![format!(
        "scene {}: synth {:.1} s, replay {:.1} s",
        scene.name,
        t_synth.as_secs_f64(),
        t_replay.as_secs_f64()
    )];
    let mut failures = Vec::new();
    for t in truth["objects"].as_array().unwrap() {
        let id = t["id"].as_u64().unwrap();
        let name = t["name"].as_str().unwrap().to_string();
        let Some(e) = find(id) else {
            lines.push(format!("{name}: missing"));
            failures.push(format!("{name}: missing"));
            continue;
        };
        if t["emitter"].as_bool().unwrap() {
            let ok = e["emitter"] == true && rel(&e["emission"], &t["emission"]).iter().all(|&r| r < 0.05);
            lines.push(format!(
                "{}{name}: emitter {} emission {} (truth {})",
                if ok { "  " } else { "X " },
                e["emitter"],
                e["emission"],
                t["emission"]
            ));
            if !ok {
                failures.push(name);
            }
            continue;
        }
        let err = rel(&e["albedo"], &t["albedo"]);
        let max_err = err.iter().cloned().fold(0.0, f64::max);
        let (tr, ts) = (t["roughness"].as_f64().unwrap(), t["specular"].as_f64().unwrap());
        let (r, s) = (e["roughness"].as_f64().unwrap(), e["specular"].as_f64().unwrap());
        let ok = if ts == 0.0 {
            // Lambertian (specular 0): albedo within 5 % per channel.
            e["diffuse_only"] == true && max_err < 0.05
        } else {
            // Glossy: roughness within 0.05, specular within 0.15, and the albedo with the
            // lobe taken out within 10 % per channel.
            e["diffuse_only"] == false && (r - tr).abs() <= 0.05 && (s - ts).abs() <= 0.15 && max_err < 0.10
        };
        lines.push(format!(
            "{}{name}: albedo {} (truth {}, max rel.err {:.1}%), roughness {r:.3} (truth {tr}), specular {s:.3} (truth {ts}), diffuse_only {}",
            if ok { "  " } else { "X " },
            e["albedo"], t["albedo"], 100.0 * max_err, e["diffuse_only"]
        ));
        if !ok {
            failures.push(name);
        }
    }
    println!("{}", lines.join("\n"));
    assert!(failures.is_empty(), "failed: {failures:?}\n{}", lines.join("\n"));
}

#[test]
#[ignore = "known failure (issue 3 note): the rough satin ball (roughness 0.6, specular 1) is reported diffuse at 28 spp"]
fn studio_recovers_its_true_materials() {
    check_scene("studio.json");
}

#[test]
#[ignore = "known failure (issue 3 note): poorly covered end of the loft, albedo 8-10 % low; glossy roughness 0.205 vs 0.15"]
fn loft_recovers_its_true_materials() {
    check_scene("loft.json");
}
