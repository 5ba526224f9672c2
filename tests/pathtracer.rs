//! The reference path tracer against analytic answers: furnaces, the irradiance E = pi L
//! of a plane under a uniformly emitting enclosure, and the irradiance under a small
//! square light (the differential-area-to-rectangle form factor).

use glam::Vec3;
use matfusion::camera::{Camera, Intrinsics, Pose};
use matfusion::raycast::RayCaster;
use matfusion::render::{PathTracer, RenderSettings, ShadedScene};
use matfusion::scene::{Scene, SceneDesc};
use matfusion::synth::scene_materials;

fn scene_from(json: serde_json::Value) -> Scene {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.json");
    std::fs::write(&path, json.to_string()).unwrap();
    // Also exercise the serde types directly.
    let _: SceneDesc = serde_json::from_value(json).unwrap();
    Scene::load(&path).unwrap()
}

/// Mean and standard error of the pixels of a render.
fn render_stats(scene: &Scene, cam: &Camera, settings: RenderSettings) -> (Vec3, Vec3) {
    let caster = RayCaster::new(&scene.mesh);
    let shaded = ShadedScene::new(&scene.mesh, &caster, scene_materials(scene));
    let (img, _) = PathTracer::new(&shaded, settings).render(cam);
    let n = img.pixels.len() as f32;
    let mean = img.pixels.iter().copied().sum::<Vec3>() / n;
    let var = img.pixels.iter().map(|p| (*p - mean) * (*p - mean)).sum::<Vec3>() / (n - 1.0);
    (mean, (var / n).powf(0.5))
}

fn furnace(albedo: f32, max_depth: u32) -> (Vec3, Vec3) {
    let scene = scene_from(serde_json::json!({
        "camera": {"width": 16, "height": 16, "fov_x_deg": 90.0},
        "objects": [{"id": 0, "shape": {"type": "box", "min": [-1,-1,-1], "max": [1,1,1], "inward": true},
                     "emission": [1.0, 1.0, 1.0], "albedo": [albedo, albedo, albedo]}],
        "trajectory": {"frames": 1, "keyframes": [{"eye": [0.1, -0.2, 0.05], "target": [1, 0.3, 0.2]}]}
    }));
    let cam = scene.trajectory[0];
    render_stats(
        &scene,
        &cam,
        RenderSettings {
            spp: 64,
            max_depth,
            rr_depth: 3,
            seed: 11,
        },
    )
}

#[test]
fn furnace_reads_the_geometric_series() {
    // A closed enclosure emitting L_e = 1 with albedo rho everywhere: the radiance of a path of
    // at most D vertices is sum_{k<D} rho^k; with unbounded depth 1 / (1 - rho).
    let rho = 0.5f32;
    for (depth, want) in [(1u32, 1.0f32), (2, 1.5), (3, 1.75), (64, 2.0)] {
        let (mean, se) = furnace(rho, depth);
        for c in 0..3 {
            let tol = 4.0 * se[c] + 2e-3 * want;
            assert!(
                (mean[c] - want).abs() <= tol,
                "depth {depth}: {mean} (se {se}) vs {want}"
            );
        }
    }
}

#[test]
fn plane_under_uniform_enclosure_has_irradiance_pi_l() {
    // A Lambertian plane of albedo rho under an enclosure of radiance L_e: E = pi L_e, so the
    // plane's radiance is rho / pi * E = rho * L_e, from any view.
    let (rho, le) = (0.8f32, 2.0f32);
    let scene = scene_from(serde_json::json!({
        "camera": {"width": 12, "height": 12, "fov_x_deg": 20.0},
        "objects": [
            {"id": 0, "shape": {"type": "box", "min": [-3,-3,-1], "max": [3,3,3], "inward": true}, "emission": [le, le, le]},
            {"id": 1, "shape": {"type": "quad", "origin": [-0.5,-0.5,0], "edge_u": [1,0,0], "edge_v": [0,1,0]},
             "albedo": [rho, rho, rho]}
        ],
        "trajectory": {"frames": 1, "keyframes": [{"eye": [0.6, 0.3, 1.2], "target": [0.0, 0.0, 0.0]}]}
    }));
    let cam = scene.trajectory[0];
    for depth in [2u32, 5] {
        let (mean, se) = render_stats(
            &scene,
            &cam,
            RenderSettings {
                spp: 64,
                max_depth: depth,
                rr_depth: 5,
                seed: 3,
            },
        );
        let want = rho * le;
        for c in 0..3 {
            assert!(
                (mean[c] - want).abs() <= 4.0 * se[c] + 2e-3 * want,
                "depth {depth}: {mean} (se {se}) vs {want}"
            );
        }
    }
}

/// Form factor from a differential area to a parallel a x b rectangle at height c with one
/// corner straight above it (e.g. Howell's catalogue, configuration B-3).
fn form_factor_corner(a: f64, b: f64, c: f64) -> f64 {
    let (x, y) = (a / c, b / c);
    let (sx, sy) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
    (x / sx * (y / sx).atan() + y / sy * (x / sy).atan()) / (2.0 * std::f64::consts::PI)
}

#[test]
fn small_square_light_gives_the_form_factor_irradiance() {
    // A square light of side 2a at height h, facing down, over a Lambertian floor. The
    // floor point below its centre has E = pi L F with F = 4 F_corner(a, a, h); its radiance
    // is rho / pi * E. A narrow camera looks at that point.
    let (a, h, le, rho) = (0.1f64, 1.0f64, 50.0f64, 0.6f64);
    let want = (rho / std::f64::consts::PI * std::f64::consts::PI * le * 4.0 * form_factor_corner(a, a, h)) as f32;
    let scene = scene_from(serde_json::json!({
        "camera": {"width": 5, "height": 5, "fov_x_deg": 0.2},
        "objects": [
            {"id": 0, "shape": {"type": "quad", "origin": [-5,-5,0], "edge_u": [10,0,0], "edge_v": [0,10,0]},
             "albedo": [rho, rho, rho]},
            {"id": 1, "shape": {"type": "quad", "origin": [-a, -a, h], "edge_u": [0, 2.0*a, 0], "edge_v": [2.0*a, 0, 0]},
             "emission": [le, le, le]}
        ],
        "trajectory": {"frames": 1, "keyframes": [{"eye": [1.5, 0.5, 1.0], "target": [0.0, 0.0, 0.0]}]}
    }));
    let cam = scene.trajectory[0];
    let (mean, se) = render_stats(
        &scene,
        &cam,
        RenderSettings {
            spp: 4096,
            max_depth: 2,
            rr_depth: 5,
            seed: 5,
        },
    );
    for c in 0..3 {
        assert!(
            (mean[c] - want).abs() <= 4.0 * se[c] + 3e-3 * want,
            "{mean} (se {se}) vs {want}"
        );
    }
}

#[test]
fn renders_are_deterministic_whatever_the_thread_count() {
    let scene = scene_from(serde_json::json!({
        "camera": {"width": 24, "height": 16, "fov_x_deg": 70.0},
        "objects": [
            {"id": 0, "shape": {"type": "box", "min": [-2,-2,0], "max": [2,2,2.5], "inward": true}, "albedo": [0.6,0.5,0.4]},
            {"id": 1, "shape": {"type": "quad", "origin": [-0.3,-0.3,2.49], "edge_u": [0,0.6,0], "edge_v": [0.6,0,0]}, "emission": [20,20,20]},
            {"id": 2, "shape": {"type": "sphere", "center": [0.5,0.5,0.5], "radius": 0.4}, "albedo": [0.2,0.3,0.7], "roughness": 0.3, "specular": 0.8}
        ],
        "trajectory": {"frames": 1, "keyframes": [{"eye": [-1.5,-1.5,1.5], "target": [0.5,0.5,0.5]}]}
    }));
    let cam = scene.trajectory[0];
    let caster = RayCaster::new(&scene.mesh);
    let shaded = ShadedScene::new(&scene.mesh, &caster, scene_materials(&scene));
    let settings = RenderSettings {
        spp: 8,
        max_depth: 5,
        rr_depth: 3,
        seed: 9,
    };
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let (a, _) = one.install(|| PathTracer::new(&shaded, settings).render(&cam));
    let (b, _) = three.install(|| PathTracer::new(&shaded, settings).render(&cam));
    assert_eq!(a.pixels, b.pixels);
    assert!(a.mean().max_element() > 0.0);
    // Emitters are one-sided: from above, the lamp's back is black; from below, it reads L_e.
    let look = |eye: Vec3, target: Vec3| Camera {
        pose: Pose::look_at(eye, target, Vec3::X).unwrap(),
        intrinsics: Intrinsics::from_fov_x(4, 4, 10.0),
    };
    let (img, _) = PathTracer::new(&shaded, settings).render(&look(Vec3::new(0.0, 0.0, 2.495), Vec3::ZERO));
    assert_eq!(img.mean(), Vec3::ZERO);
    let (img, _) = PathTracer::new(&shaded, settings).render(&look(Vec3::new(0.0, 0.0, 2.0), Vec3::new(0.0, 0.0, 3.0)));
    assert!(
        (img.mean() - Vec3::splat(20.0)).abs().max_element() < 1e-4,
        "{}",
        img.mean()
    );
}

#[test]
fn progressive_rendering_keeps_the_budget_and_the_furnace_answer() {
    // The furnace of albedo 0.5 (answer 2 at unbounded depth) rendered progressively: every
    // pixel still reads the geometric series, and the paths spent average to the budget.
    let scene = scene_from(serde_json::json!({
        "camera": {"width": 16, "height": 16, "fov_x_deg": 90.0},
        "objects": [{"id": 0, "shape": {"type": "box", "min": [-1,-1,-1], "max": [1,1,1], "inward": true},
                     "emission": [1.0, 1.0, 1.0], "albedo": [0.5, 0.5, 0.5]}],
        "trajectory": {"frames": 1, "keyframes": [{"eye": [0.1, -0.2, 0.05], "target": [1, 0.3, 0.2]}]}
    }));
    let caster = RayCaster::new(&scene.mesh);
    let shaded = ShadedScene::new(&scene.mesh, &caster, scene_materials(&scene));
    let settings = RenderSettings {
        spp: 64,
        max_depth: 64,
        rr_depth: 3,
        seed: 11,
    };
    let (img, _, counts) = PathTracer::new(&shaded, settings).render_progressive(&scene.trajectory[0]);
    let mean_paths = counts.iter().map(|&c| c as f64).sum::<f64>() / counts.len() as f64;
    assert!((mean_paths - 64.0).abs() < 1.0, "mean paths {mean_paths}");
    assert!(counts.iter().all(|&c| (16..=16 * 64).contains(&c)));
    let n = img.pixels.len() as f32;
    let mean = img.pixels.iter().copied().sum::<Vec3>() / n;
    assert!((mean - Vec3::splat(2.0)).abs().max_element() < 0.02, "{mean}");
}
