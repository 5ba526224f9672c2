//! Helpers shared by the benchmarks.

#![allow(dead_code)]

pub mod capture;

use std::path::Path;

use matfusion::pipeline::{Pipeline, PipelineOptions, RunReport};

/// A replay of `seq` over `mesh` into a temporary folder: its report and its
/// `materials.json`.
pub fn replay(seq: &Path, mesh: &matfusion::mesh::Mesh, opts: PipelineOptions) -> (RunReport, serde_json::Value) {
    let out = tempfile::tempdir().expect("tempdir");
    let reader = matfusion::io::sequence::open_sequence(seq).expect("sequence");
    let r = Pipeline::replay(reader, mesh.clone(), out.path(), opts)
        .run()
        .expect("replay");
    let est =
        serde_json::from_slice(&std::fs::read(out.path().join("materials.json")).expect("materials")).expect("json");
    (r, est)
}

/// Mean Lambertian max-channel relative albedo error; mean |d roughness| and |d specular|
/// over the glossy objects (a glossy object reported diffuse counts with roughness 1,
/// specular 0).
pub fn errors(est: &serde_json::Value, truth: &serde_json::Value) -> (f64, f64, f64) {
    let (mut alb, mut rgh, mut spc) = (Vec::new(), Vec::new(), Vec::new());
    for t in truth["objects"].as_array().expect("objects") {
        if t["emitter"] == true {
            continue;
        }
        let id = t["id"].as_u64();
        let Some(e) = est["objects"]
            .as_array()
            .and_then(|v| v.iter().find(|o| o["id"].as_u64() == id))
        else {
            continue;
        };
        let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        if f(&t["specular"]) == 0.0 {
            let err = (0..3)
                .map(|c| {
                    let (a, b) = (f(&e["albedo"][c]), f(&t["albedo"][c]));
                    if a.is_finite() {
                        (a - b).abs() / b.max(1e-3)
                    } else {
                        1.0
                    }
                })
                .fold(0.0, f64::max);
            alb.push(err);
        } else {
            rgh.push((f(&e["roughness"]) - f(&t["roughness"])).abs());
            spc.push((f(&e["specular"]) - f(&t["specular"])).abs());
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    (mean(&alb), mean(&rgh), mean(&spc))
}
