//! The 1200x680 capture the real-time benchmarks run on (rendered once, reused).

use std::path::{Path, PathBuf};
use std::time::Instant;

use matfusion::scene::Scene;
use matfusion::synth::{synthesize, SynthOptions};

/// Width of the capture.
pub const WIDTH: u32 = 1200;
/// Height of the capture.
pub const HEIGHT: u32 = 680;

/// Upsampling factor of the converged low-resolution renders (see [`ensure_sequence`]).
const UP: u32 = 8;

/// The sample room's walk with `frames` poses at 1200x680. A converged render is what the
/// decoder and the estimator must be timed on (1-spp noise doubles the PIZ files and their
/// decoding time), and rendering 300 converged 1200x680 frames takes hours here, so the
/// frames are rendered converged (64 spp, 5 bounces) at 150x85 and upsampled 8x
/// (bilinear, pixel centres kept consistent with intrinsics scaled by 8), then written as
/// half PIZ. Poses, mesh and truth are those of the render. No depth maps.
pub fn ensure_sequence(frames: u32) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join(format!("target/bench-data/room_{WIDTH}x{HEIGHT}_{frames}_up{UP}"));
    let ready = dir.join("READY");
    if ready.exists() {
        return dir;
    }
    std::fs::create_dir_all(&dir).expect("bench data folder");
    let text = std::fs::read_to_string(root.join("replay/sample_room/scene.json")).expect("sample scene");
    let mut desc: serde_json::Value = serde_json::from_str(&text).expect("scene json");
    desc["camera"]["width"] = (WIDTH / UP).into();
    desc["camera"]["height"] = (HEIGHT / UP).into();
    desc["trajectory"]["frames"] = frames.into();
    desc["render"]["spp"] = 64.into();
    desc["render"]["max_depth"] = 5.into();
    desc["holdout"] = serde_json::Value::Null;
    let scene_path = dir.join("scene.json");
    std::fs::write(&scene_path, serde_json::to_string_pretty(&desc).unwrap()).expect("write scene");
    let scene = Scene::load(&scene_path).expect("scene");
    let t = Instant::now();
    synthesize(
        &scene,
        &dir,
        &SynthOptions {
            spp: None,
            max_frames: None,
        },
        &mut |i, n| {
            if i % 25 == 0 || i == n {
                eprintln!(
                    "rendering bench sequence: {i}/{n} frames, {:.0} s",
                    t.elapsed().as_secs_f64()
                );
            }
        },
    )
    .expect("synthesize");
    upsample(&dir, &scene);
    std::fs::write(&ready, "").expect("marker");
    dir
}

fn upsample(dir: &Path, scene: &Scene) {
    use matfusion::frame::HdrImage;
    use matfusion::io::image::{read_exr, write_exr, ExrCompression, ExrPrecision};
    use rayon::prelude::*;
    let k = scene.trajectory[0].intrinsics;
    let up = UP as f32;
    let big = matfusion::camera::Intrinsics {
        width: WIDTH,
        height: HEIGHT,
        fx: k.fx * up,
        fy: k.fy * up,
        cx: (k.cx + 0.5) * up - 0.5,
        cy: (k.cy + 0.5) * up - 0.5,
    };
    matfusion::synth::write_cam_params(dir, &big, scene.render.fps).expect("cam params");
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("results"))
        .expect("results")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.par_iter().for_each(|f| {
        if f.extension().is_some_and(|x| x == "png") {
            std::fs::remove_file(f).expect("remove depth");
            return;
        }
        let small = read_exr(f).expect("frame");
        let (w, h) = (small.width as usize, small.height as usize);
        let mut img = HdrImage::new(WIDTH, HEIGHT);
        for y in 0..HEIGHT as usize {
            let sy = ((y as f32 + 0.5) / up - 0.5).clamp(0.0, (h - 1) as f32);
            let (y0, fy) = (sy.floor() as usize, sy.fract());
            let y1 = (y0 + 1).min(h - 1);
            for x in 0..WIDTH as usize {
                let sx = ((x as f32 + 0.5) / up - 0.5).clamp(0.0, (w - 1) as f32);
                let (x0, fx) = (sx.floor() as usize, sx.fract());
                let x1 = (x0 + 1).min(w - 1);
                let p = |xx: usize, yy: usize| small.pixels[yy * w + xx];
                img.pixels[y * WIDTH as usize + x] = (p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx) * (1.0 - fy)
                    + (p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx) * fy;
            }
        }
        write_exr(f, &img, ExrPrecision::Half, ExrCompression::PIZ).expect("write");
    });
}
