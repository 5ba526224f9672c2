//! `matfusion render` with a published estimate: rendering the shipped sample with its true
//! materials (read through the same path as an estimate: `materials.json`, per-vertex
//! albedo, emitters) reproduces its held-out frame, rendered by `matfusion synth` (at its depth, 64 vertices), within
//! Monte Carlo error; and `--diffuse-only` drops the lobes.

use std::path::{Path, PathBuf};

use matfusion::app::render::RenderRequest;
use matfusion::app::views::ViewSettings;
use matfusion::io::image::read_exr;

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room")
}

/// The request of `matfusion render` for the sample's first held-out view at 32 paths per
/// pixel and depth 64.
fn request(materials: &Path, out: &Path, seed: u64) -> RenderRequest {
    let s = sample();
    RenderRequest {
        seq: s.join("holdout"),
        materials: materials.to_path_buf(),
        poses: None,
        cam: None,
        mesh: Some(s.join("mesh.ply")),
        out: out.to_path_buf(),
        diffuse_only: false,
        holdout_every: None,
        frames: Some(1),
        edit: None,
        view: ViewSettings {
            spp: 32,
            max_depth: 64,
            seed,
            progressive: false,
        },
        preview: false,
    }
}

fn render_with(req: RenderRequest) -> matfusion::Result<matfusion::app::render::RenderSummary> {
    matfusion::app::render::render(&req, &mut |_, _| {})
}

fn render(materials: &Path, out: &Path, seed: u64) {
    render_with(request(materials, out, seed)).expect("render");
}

#[test]
fn true_materials_reproduce_the_held_out_frame_within_monte_carlo_error() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    render(&sample().join("truth"), &a, 1);
    render(&sample().join("truth"), &b, 2);
    let ra = read_exr(a.join("frame000000.exr")).unwrap();
    let rb = read_exr(b.join("frame000000.exr")).unwrap();
    // The reference: rendered by synth at 256 spp with the scene's own materials.
    let reference = read_exr(sample().join("holdout/results/frame000000.exr")).unwrap();
    assert_eq!((ra.width, ra.height), (reference.width, reference.height));
    let n = ra.pixels.len() as f64;
    let msd = |x: &[glam::Vec3], y: &[glam::Vec3]| {
        x.iter()
            .zip(y)
            .map(|(p, q)| (*p - *q).length_squared() as f64)
            .sum::<f64>()
            / n
    };
    // Two independent renders differ by 2 var (per pixel, summed over channels); the
    // reference has 32/256 of our variance. Without bias, E|ours - ref|^2 = var (1 + 1/8).
    let var = 0.5 * msd(&ra.pixels, &rb.pixels);
    let err = msd(&ra.pixels, &reference.pixels);
    let expected = var * (1.0 + 32.0 / 256.0);
    println!("mean squared difference to the reference {err:.4e}, Monte Carlo expectation {expected:.4e}");
    assert!(
        err < 1.3 * expected,
        "{err:.4e} vs {expected:.4e}: a bias beyond the noise"
    );
    // The mean radiance agrees closely (a wrong albedo or emitter shows here first).
    let mean = |v: &[glam::Vec3]| v.iter().map(|p| p.element_sum() as f64).sum::<f64>() / n;
    let (m, mr) = (mean(&ra.pixels), mean(&reference.pixels));
    assert!((m / mr - 1.0).abs() < 0.02, "mean radiance {m:.4} vs reference {mr:.4}");
}

#[test]
fn diffuse_only_renders_without_the_lobes() {
    let tmp = tempfile::tempdir().unwrap();
    let (full, diffuse) = (tmp.path().join("full"), tmp.path().join("diffuse"));
    render(&sample().join("truth"), &full, 1);
    render_with(RenderRequest {
        diffuse_only: true,
        ..request(&sample().join("truth"), &diffuse, 1)
    })
    .expect("render");
    let f = read_exr(full.join("frame000000.exr")).unwrap();
    let d = read_exr(diffuse.join("frame000000.exr")).unwrap();
    // The truth has glossy balls: the renders differ; the brightest pixels (highlights) are
    // brighter with the lobes.
    let max = |v: &[glam::Vec3]| v.iter().map(|p| p.max_element()).fold(0.0f32, f32::max);
    assert_ne!(f.pixels, d.pixels);
    println!(
        "brightest pixel: with lobes {:.3}, diffuse only {:.3}",
        max(&f.pixels),
        max(&d.pixels)
    );
}

fn edit_file(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("edit.json");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn relighting_switches_the_estimated_lights_and_adds_virtual_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let truth = sample().join("truth");
    // The room's own emitters off and nothing added: no light anywhere, every pixel black.
    let dark = edit_file(tmp.path(), r#"{"version": 1, "emitter_scale": 0.0}"#);
    let out = tmp.path().join("dark");
    render_with(RenderRequest {
        edit: Some(dark.clone()),
        ..request(&truth, &out, 1)
    })
    .expect("render");
    let img = read_exr(out.join("frame000000.exr")).unwrap();
    assert!(
        img.pixels.iter().all(|p| *p == glam::Vec3::ZERO),
        "light without emitters"
    );

    // Only a virtual panel light: light again, and twice the emission gives twice the image
    // (same random streams, linear light transport).
    let one = edit_file(
        tmp.path(),
        r#"{"emitter_scale": 0.0, "lights": [{"shape": {"type": "quad", "origin": [1.6, 1.35, 2.5],
            "edge_u": [0, 0.8, 0], "edge_v": [0.8, 0, 0]}, "emission": [10, 10, 10]}]}"#,
    );
    let (o1, o2) = (tmp.path().join("one"), tmp.path().join("two"));
    render_with(RenderRequest {
        edit: Some(one.clone()),
        ..request(&truth, &o1, 1)
    })
    .expect("render");
    let two = edit_file(
        tmp.path(),
        r#"{"emitter_scale": 0.0, "lights": [{"shape": {"type": "quad", "origin": [1.6, 1.35, 2.5],
            "edge_u": [0, 0.8, 0], "edge_v": [0.8, 0, 0]}, "emission": [20, 20, 20]}]}"#,
    );
    render_with(RenderRequest {
        edit: Some(two.clone()),
        ..request(&truth, &o2, 1)
    })
    .expect("render");
    let (a, b) = (
        read_exr(o1.join("frame000000.exr")).unwrap(),
        read_exr(o2.join("frame000000.exr")).unwrap(),
    );
    let sum = |v: &[glam::Vec3]| v.iter().map(|p| p.element_sum() as f64).sum::<f64>();
    assert!(sum(&a.pixels) > 0.0);
    let ratio = sum(&b.pixels) / sum(&a.pixels);
    assert!(
        (ratio - 2.0).abs() < 1e-3,
        "doubling the light gives {ratio}x the image"
    );

    // A bad edit names the entry.
    let bad = edit_file(
        tmp.path(),
        r#"{"objects": [{"shape": {"type": "sphere", "center": [2, 2, 0.3], "radius": 0.3}, "specular": 3}]}"#,
    );
    let e = render_with(RenderRequest {
        edit: Some(bad),
        frames: Some(1),
        ..request(&truth, &tmp.path().join("bad"), 1)
    })
    .expect_err("a bad edit is refused");
    let msg = e.to_string();
    assert!(msg.contains("objects[0].specular"), "{msg}");
}
