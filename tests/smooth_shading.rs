//! Smooth-shaded meshes: a mesh with vertex normals is shaded by renderers with the normals
//! interpolated over each face, and the BRDF fit must predict highlights with those normals,
//! not with the facets'. The sample room with both balls coarse (320-face icospheres) and
//! smooth-shaded (`"smooth": true`: radial vertex normals in `mesh.ply`), rendered by
//! `synthesize`, replayed with default options: the fit recovers the true roughness and
//! specular, and the same frames replayed with the normals stripped from the mesh (the fit
//! then predicts with the facets' normals) read the glossy ball too rough, which is how
//! the normals are seen to be used (measured: 0.25-0.27 for 0.2 at seeds 1-6 without them,
//! 0.20-0.22 with).

use std::path::Path;

use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{FrameBudget, Pipeline, PipelineOptions};
use matfusion::scene::Scene;

use crate::common;

/// Renders the sample room's description with coarse smooth balls into a temporary folder.
fn render() -> tempfile::TempDir {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("replay/sample_room/scene.json")).unwrap();
    let mut desc: serde_json::Value = serde_json::from_str(&text).unwrap();
    desc["camera"]["width"] = 128.into();
    desc["camera"]["height"] = 96.into();
    desc["trajectory"]["frames"] = 20.into();
    desc["render"]["spp"] = 16.into();
    desc["holdout"] = serde_json::Value::Null;
    let mut spheres = 0;
    for o in desc["objects"].as_array_mut().unwrap() {
        if o["shape"]["type"] == "sphere" {
            o["shape"]["subdivisions"] = 2.into();
            o["shape"]["smooth"] = true.into();
            spheres += 1;
        }
    }
    assert_eq!(spheres, 2, "the sample's two balls");
    let seq = tempfile::tempdir().unwrap();
    let scene_file = seq.path().join("scene.json");
    std::fs::write(&scene_file, serde_json::to_string(&desc).unwrap()).unwrap();
    let scene = Scene::load(&scene_file).unwrap();
    common::synthesize_into(&scene, seq.path());
    seq
}

/// Replays `seq` (with the mesh's vertex normals, or without) and returns materials.json.
fn replay(seq: &Path, normals: bool) -> serde_json::Value {
    let (mut mesh, _) = load_mesh(&seq.join("mesh.ply")).unwrap();
    assert!(
        mesh.normals.is_some(),
        "mesh.ply of a smooth scene carries vertex normals"
    );
    if !normals {
        mesh.normals = None;
    }
    let out = tempfile::tempdir().unwrap();
    let opts = PipelineOptions {
        budget: FrameBudget {
            publish_every: 0,
            ..FrameBudget::full()
        },
        ..Default::default()
    };
    Pipeline::replay(open_sequence(seq).unwrap(), mesh, out.path(), opts)
        .run()
        .unwrap();
    common::json(&out.path().join("materials.json"))
}

/// The object of `m` (an estimate or the truth) that the truth calls `name`.
fn object<'a>(m: &'a serde_json::Value, truth: &serde_json::Value, name: &str) -> &'a serde_json::Value {
    let objects = |v: &'a serde_json::Value| v["objects"].as_array().unwrap();
    let id = &truth["objects"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["name"] == name)
        .unwrap()["id"];
    objects(m).iter().find(|o| o["id"] == *id).unwrap()
}

#[test]
fn the_fit_predicts_highlights_with_the_interpolated_normals() {
    let seq = render();
    let truth = common::json(&seq.path().join("truth/materials.json"));
    let with = replay(seq.path(), true);
    for name in ["glossy_ball", "satin_ball"] {
        let (e, t) = (object(&with, &truth, name), object(&truth, &truth, name));
        let (r, s) = (e["roughness"].as_f64().unwrap(), e["specular"].as_f64().unwrap());
        let (tr, ts) = (t["roughness"].as_f64().unwrap(), t["specular"].as_f64().unwrap());
        println!("{name}: {r:.3} / {s:.3} (truth {tr} / {ts})");
        assert_eq!(e["diffuse_only"], false, "{name} reported diffuse");
        assert!((r - tr).abs() <= 0.05, "{name}: roughness {r:.3}, truth {tr}");
        assert!((s - ts).abs() <= 0.15, "{name}: specular {s:.3}, truth {ts}");
    }
    // The same frames, the fit on the facets' normals: the highlights of the smooth ball
    // spread over facets that the flat model sees at other angles, read as a broader lobe.
    let without = replay(seq.path(), false);
    let flat = object(&without, &truth, "glossy_ball")["roughness"].as_f64().unwrap();
    let smooth = object(&with, &truth, "glossy_ball")["roughness"].as_f64().unwrap();
    println!("glossy_ball on face normals: {flat:.3}");
    assert!(
        flat > smooth + 0.02 && flat > 0.23,
        "without the vertex normals the glossy ball should read rough (facets), read {flat:.3} vs {smooth:.3}"
    );
}
