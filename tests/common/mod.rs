//! Helpers shared by the end-to-end accuracy tests: comparing a published `materials.json`
//! with a ground-truth `truth/materials.json` under the tolerances of issue 3.

#![allow(dead_code)]

use std::path::Path;

/// Per-channel relative difference of two RGB arrays (denominator floored at 1e-3).
pub fn rel(a: &serde_json::Value, b: &serde_json::Value) -> [f64; 3] {
    let f = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap();
    [0, 1, 2].map(|i| (f(a, i) - f(b, i)).abs() / f(b, i).max(1e-3))
}

/// Renders every frame of `scene` into the sequence folder `dir` with the scene's own
/// settings (`matfusion synth` without options).
pub fn synthesize_into(scene: &matfusion::scene::Scene, dir: &Path) {
    let opts = matfusion::synth::SynthOptions {
        spp: None,
        max_frames: None,
    };
    matfusion::synth::synthesize(scene, dir, &opts, &mut |_, _| {}).unwrap();
}

/// Reads a JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Compares estimates with the truth: emitters detected with emission within 5 %;
/// Lambertian objects (specular 0) `diffuse_only` with albedo within 5 % per channel;
/// glossy objects not `diffuse_only`, roughness within 0.05, specular within 0.15, albedo
/// within 10 %. Returns the report lines (failures marked X) and the failing objects.
pub fn compare_to_truth(est: &serde_json::Value, truth: &serde_json::Value) -> (Vec<String>, Vec<String>) {
    let find = |id: u64| {
        est["objects"]
            .as_array()
            .unwrap()
            .iter()
            .find(|o| o["id"].as_u64() == Some(id))
            .cloned()
    };
    let mut lines = Vec::new();
    let mut failures = Vec::new();
    for t in truth["objects"].as_array().unwrap() {
        let id = t["id"].as_u64().unwrap();
        let name = t["name"].as_str().unwrap().to_string();
        let Some(e) = find(id) else {
            lines.push(format!("X {name}: missing"));
            failures.push(name);
            continue;
        };
        let (ok, line) = if t["emitter"].as_bool().unwrap() {
            let ok = e["emitter"] == true && rel(&e["emission"], &t["emission"]).iter().all(|&r| r < 0.05);
            (
                ok,
                format!(
                    "{name}: emitter {} emission {} (truth {})",
                    e["emitter"], e["emission"], t["emission"]
                ),
            )
        } else {
            let max_err = rel(&e["albedo"], &t["albedo"]).iter().cloned().fold(0.0, f64::max);
            let (tr, ts) = (t["roughness"].as_f64().unwrap(), t["specular"].as_f64().unwrap());
            let (r, s) = (e["roughness"].as_f64().unwrap(), e["specular"].as_f64().unwrap());
            let ok = if ts == 0.0 {
                e["diffuse_only"] == true && max_err < 0.05
            } else {
                e["diffuse_only"] == false && (r - tr).abs() <= 0.05 && (s - ts).abs() <= 0.15 && max_err < 0.10
            };
            let line = format!(
                "{name}: albedo {} (truth {}, max rel.err {:.1}%), roughness {r:.3} (truth {tr}), specular {s:.3} (truth {ts}), diffuse_only {}",
                e["albedo"], t["albedo"], 100.0 * max_err, e["diffuse_only"]
            );
            (ok, line)
        };
        lines.push(format!("{}{line}", if ok { "  " } else { "X " }));
        if !ok {
            failures.push(name);
        }
    }
    (lines, failures)
}
