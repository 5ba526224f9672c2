//! `synth`: a scene renders into a sequence that the HDR reader reads back, with the true
//! materials and held-out views, byte-identically for the same scene and seed.

use std::path::Path;

use matfusion::io::sequence::{open_sequence, Layout};
use matfusion::scene::Scene;
use matfusion::synth::{synthesize, SynthOptions};

const SCENE: &str = r#"{
  "version": 1, "name": "tiny",
  "camera": {"width": 20, "height": 14, "fov_x_deg": 70.0},
  "objects": [
    {"id": 3, "name": "room", "shape": {"type": "box", "min": [-2,-2,0], "max": [2,2,2.5], "inward": true}, "albedo": [0.6,0.5,0.4]},
    {"id": 5, "name": "lamp", "shape": {"type": "quad", "origin": [-0.3,-0.3,2.49], "edge_u": [0,0.6,0], "edge_v": [0.6,0,0]}, "emission": [20,20,20]},
    {"id": 7, "name": "ball", "shape": {"type": "sphere", "center": [0.5,0.5,0.5], "radius": 0.4, "subdivisions": 2},
     "albedo": [0.2,0.3,0.7], "roughness": 0.3, "specular": 0.8}
  ],
  "trajectory": {"frames": 3, "keyframes": [{"eye": [-1.5,-1.5,1.5], "target": [0.5,0.5,0.5]}, {"eye": [1.5,-1.5,1.5], "target": [0.5,0.5,0.5]}]},
  "holdout": {"frames": 2, "keyframes": [{"eye": [0,-1.8,1.2], "target": [0.5,0.5,0.5]}, {"eye": [-1.8,0,1.2], "target": [0.5,0.5,0.5]}]},
  "render": {"spp": 4, "max_depth": 4, "seed": 7}
}"#;

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn synth_is_byte_identical_and_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    let scene_path = tmp.path().join("tiny.json");
    std::fs::write(&scene_path, SCENE).unwrap();
    let scene = Scene::load(&scene_path).unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let opts = SynthOptions {
        spp: None,
        max_frames: None,
    };
    synthesize(&scene, &a, &opts, &mut |_, _| {}).unwrap();
    // A different thread count must not change a byte.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    pool.install(|| synthesize(&scene, &b, &opts, &mut |_, _| {})).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    let names: Vec<&str> = fa.iter().map(|f| f.0.as_str()).collect();
    for want in [
        "cam_params.json",
        "traj.txt",
        "mesh.ply",
        "truth/materials.json",
        "results/frame000002.exr",
        "results/depth000000.png",
        "holdout/traj.txt",
        "holdout/results/frame000001.exr",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    assert_eq!(fa.len(), fb.len());
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(x.0, y.0);
        assert!(x.1 == y.1, "{} differs between runs", x.0);
    }

    // The reader sees the layout, the poses and sensible pixels; the mesh keeps the ids.
    let seq = open_sequence(&a).unwrap();
    assert_eq!(seq.layout(), Layout::MatfusionHdr);
    assert_eq!(seq.len(), 3);
    for i in 0..3 {
        let f = seq.read_frame(i).unwrap();
        let want = scene.trajectory[i].pose.cam_to_world();
        assert!(f.pose.cam_to_world().abs_diff_eq(want, 1e-6));
        assert!(f.image.mean().min_element() > 0.0);
        let d = f.depth.expect("depth written");
        assert!(d.depth_m.iter().all(|&z| z > 0.0 && z < 6.0));
    }
    let holdout = open_sequence(a.join("holdout")).unwrap();
    assert_eq!(holdout.len(), 2);
    let mesh = matfusion::io::ply::read_ply(&a.join("mesh.ply")).unwrap();
    assert_eq!(mesh.object_ids(), vec![3, 5, 7]);
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("truth/materials.json")).unwrap()).unwrap();
    let objs = truth["objects"].as_array().unwrap();
    assert_eq!(objs.len(), 3);
    assert_eq!(objs[1]["emitter"], true);
    assert_eq!(objs[2]["roughness"].as_f64().unwrap() as f32, 0.3);
    assert_eq!(objs[2]["specular"].as_f64().unwrap() as f32, 0.8);
}

#[test]
fn bad_scenes_name_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        (SCENE.replace("\"roughness\": 0.3", "\"roughness\": 1.3"), "roughness"),
        (SCENE.replace("\"id\": 7", "\"id\": 3"), "duplicate object id"),
        (
            SCENE.replace("\"fov_x_deg\": 70.0", "\"fov_x_deg\": 190.0"),
            "fov_x_deg",
        ),
        (SCENE.replace("\"radius\": 0.4", "\"radius\": -0.4"), "objects[2]"),
        (SCENE.replace("\"type\": \"box\"", "\"type\": \"torus\""), "torus"),
    ];
    for (i, (text, want)) in cases.iter().enumerate() {
        let p = tmp.path().join(format!("bad{i}.json"));
        std::fs::write(&p, text).unwrap();
        let err = Scene::load(&p).unwrap_err().to_string();
        assert!(err.contains(want) && err.contains(&format!("bad{i}.json")), "{err}");
    }
}
