//! The shipped sample in `replay/`: its scene file loads, and its camera walk sees every
//! object (each emitter, wall, the ceiling and both glossy balls) in several frames, and
//! sees the glossy balls' mirror directions towards the lamps (their highlights).

use matfusion::raycast::RayCaster;
use matfusion::render::{PathTracer, RenderSettings, ShadedScene};
use matfusion::scene::Scene;
use matfusion::synth::scene_materials;

#[test]
fn sample_walk_sees_every_object_and_the_highlights() {
    let root = env!("CARGO_MANIFEST_DIR");
    let scene = Scene::load(&std::path::Path::new(root).join("replay/sample_room/scene.json")).unwrap();
    let caster = RayCaster::new(&scene.mesh);
    let shaded = ShadedScene::new(&scene.mesh, &caster, scene_materials(&scene));
    let tracer = PathTracer::new(&shaded, RenderSettings::default());
    let mut frames_seeing = std::collections::BTreeMap::<u32, usize>::new();
    for cam in &scene.trajectory {
        let (_, ids) = tracer.depth_and_ids(cam);
        let mut seen: Vec<u32> = ids.into_iter().filter(|&i| i != u32::MAX).collect();
        seen.sort_unstable();
        seen.dedup();
        for id in seen {
            *frames_seeing.entry(id).or_default() += 1;
        }
    }
    for m in &scene.materials {
        let n = frames_seeing.get(&m.id).copied().unwrap_or(0);
        assert!(
            n >= 3,
            "object {} ({}) seen in only {n} frames: {frames_seeing:?}",
            m.id,
            m.name
        );
    }
    // Highlights: some pixel of each glossy ball reflects the camera ray into an emitter.
    for m in scene.materials.iter().filter(|m| m.brdf.specular > 0.0) {
        let mut highlight_frames = 0;
        for cam in &scene.trajectory {
            let k = cam.intrinsics;
            let mut found = false;
            'px: for y in (0..k.height).step_by(2) {
                for x in (0..k.width).step_by(2) {
                    let (o, d) = cam.ray(x as f32, y as f32);
                    let Some(h) = caster.closest_hit(o, d, 0.0, f32::INFINITY) else {
                        continue;
                    };
                    if h.object != m.id {
                        continue;
                    }
                    let n = scene.mesh.face_normal(h.triangle as usize);
                    let p = o + d * h.t;
                    let r = d - 2.0 * d.dot(n) * n;
                    let q = caster.offset_origin(p, n, r);
                    if let Some(h2) = caster.closest_hit(q, r, 0.0, f32::INFINITY) {
                        if scene.material(h2.object).is_some_and(|e| e.is_emitter()) {
                            found = true;
                            break 'px;
                        }
                    }
                }
            }
            highlight_frames += found as usize;
        }
        assert!(
            highlight_frames >= 3,
            "{}: mirror highlight in only {highlight_frames} frames",
            m.name
        );
    }
}
