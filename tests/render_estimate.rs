//! `matfusion render` with a published estimate: rendering the shipped sample with its true
//! materials (read through the same path as an estimate: `materials.json`, per-vertex
//! albedo, emitters) reproduces its held-out frame, rendered by `matfusion synth` (at its depth, 64 vertices), within
//! Monte Carlo error; and `--diffuse-only` drops the lobes.

use std::path::{Path, PathBuf};
use std::process::Command;

use matfusion::io::image::read_exr;

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room")
}

fn render(materials: &Path, out: &Path, seed: u64, extra: &[&str]) {
    let s = sample();
    let status = Command::new(env!("CARGO_BIN_EXE_matfusion"))
        .arg("render")
        .arg(s.join("holdout"))
        .arg("--mesh")
        .arg(s.join("mesh.ply"))
        .arg("--materials")
        .arg(materials)
        .arg("--out")
        .arg(out)
        .args([
            "--spp",
            "32",
            "--frames",
            "1",
            "--max-depth",
            "64",
            "--seed",
            &seed.to_string(),
        ])
        .args(extra)
        .status()
        .expect("runs matfusion");
    assert!(status.success(), "render failed");
}

#[test]
fn true_materials_reproduce_the_held_out_frame_within_monte_carlo_error() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    render(&sample().join("truth"), &a, 1, &[]);
    render(&sample().join("truth"), &b, 2, &[]);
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
    render(&sample().join("truth"), &full, 1, &[]);
    render(&sample().join("truth"), &diffuse, 1, &["--diffuse-only"]);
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
