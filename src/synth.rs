//! Ground-truth sequences: renders a [`Scene`] into matfusion's HDR sequence layout.
//!
//! ```text
//! SEQ/cam_params.json          {"camera": {"w","h","fx","fy","cx","cy","scale"}, "fps"}
//! SEQ/traj.txt                 one row-major 4x4 camera-to-world (OpenCV axes) per line
//! SEQ/results/frame%06d.exr    linear HDR radiance (half or float, PIZ)
//! SEQ/results/depth%06d.png    uint16 z-depth, metres = value / scale
//! SEQ/mesh.ply                 the scene mesh with per-face object_id
//! SEQ/truth/materials.json     per object: id, name, albedo, roughness, specular, emission
//! SEQ/holdout/...              the held-out views, laid out as a sequence of their own
//! ```
//! The same scene file and seed give byte-identical files: every pixel's random stream is
//! keyed by (seed, frame, pixel) and the writers embed no time stamps.

use std::path::Path;

use serde::Serialize;

use crate::camera::{Camera, Intrinsics};
use crate::error::{Error, Result};
use crate::frame::DepthMap;
use crate::io::atomic::{write_atomic, write_atomic_with};
use crate::io::image::{write_exr, ExrCompression, ExrPrecision};
use crate::raycast::RayCaster;
use crate::render::{PathTracer, RenderSettings, RenderStats, ShadedScene, SurfaceMaterial};
use crate::scene::Scene;

/// Depth PNG units per metre (NICE-SLAM's Replica `scale`).
pub const DEPTH_SCALE: f32 = 6553.5;

/// Options of a synthesis run.
#[derive(Clone, Debug)]
pub struct SynthOptions {
    /// Samples per pixel (overrides the scene's `render.spp` when set).
    pub spp: Option<u32>,
    /// Render at most this many trajectory frames (all when `None`).
    pub max_frames: Option<usize>,
}

/// What a synthesis run did.
#[derive(Clone, Debug, Default)]
pub struct SynthReport {
    /// Trajectory frames written.
    pub frames: usize,
    /// Held-out frames written.
    pub holdout_frames: usize,
    /// Rays cast.
    pub stats: RenderStats,
}

#[derive(Serialize)]
struct CamParams {
    camera: CamJson,
    fps: f32,
}

#[derive(Serialize)]
struct CamJson {
    w: u32,
    h: u32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    scale: f32,
}

#[derive(Serialize)]
struct TruthObject<'a> {
    id: u32,
    name: &'a str,
    albedo: [f32; 3],
    roughness: f32,
    specular: f32,
    emitter: bool,
    emission: Option<[f32; 3]>,
    area_m2: f64,
}

#[derive(Serialize)]
struct Truth<'a> {
    scene: &'a str,
    objects: Vec<TruthObject<'a>>,
}

/// Material lookup of a scene, for the renderer.
pub fn scene_materials(scene: &Scene) -> impl Fn(u32) -> Option<SurfaceMaterial> + '_ {
    move |id| {
        scene.material(id).map(|m| SurfaceMaterial {
            brdf: m.brdf,
            emission: m.emission,
        })
    }
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, text.as_bytes())
}

/// Writes `cam_params.json` for intrinsics and fps.
pub fn write_cam_params(dir: &Path, k: &Intrinsics, fps: f32) -> Result<()> {
    let cp = CamParams {
        camera: CamJson {
            w: k.width,
            h: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            scale: DEPTH_SCALE,
        },
        fps,
    };
    let text = serde_json::to_string_pretty(&cp).map_err(|e| Error::Invalid(e.to_string()))?;
    write_text(&dir.join("cam_params.json"), &(text + "\n"))
}

/// Writes `traj.txt`: one row-major camera-to-world matrix per line.
pub fn write_traj(path: &Path, cams: &[Camera]) -> Result<()> {
    let mut s = String::new();
    for c in cams {
        let m = c.pose.to_row_major();
        let line: Vec<String> = m.iter().map(|v| format!("{:.9e}", v)).collect();
        s.push_str(&line.join(" "));
        s.push('\n');
    }
    write_text(path, &s)
}

/// Writes a uint16 depth PNG (metres x [`DEPTH_SCALE`], 0 = missing).
pub fn write_depth_png(path: &Path, depth: &DepthMap) -> Result<()> {
    let data: Vec<u16> = depth
        .depth_m
        .iter()
        .map(|&d| {
            if d > 0.0 && d.is_finite() {
                (d * DEPTH_SCALE).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    let img =
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(depth.width, depth.height, data).ok_or_else(|| {
            Error::Image {
                path: path.into(),
                reason: "depth buffer size mismatch".into(),
            }
        })?;
    write_atomic_with(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::Image {
                path: path.into(),
                reason: e.to_string(),
            })
    })
}

struct SeqJob<'a, 'b> {
    scene: &'a ShadedScene<'b>,
    settings: RenderSettings,
    precision: ExrPrecision,
    fps: f32,
}

fn render_sequence(
    job: &SeqJob,
    dir: &Path,
    cams: &[Camera],
    stream: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<RenderStats> {
    let results = dir.join("results");
    std::fs::create_dir_all(&results).map_err(|e| Error::io(&results, e))?;
    if let Some(c) = cams.first() {
        write_cam_params(dir, &c.intrinsics, job.fps)?;
    }
    write_traj(&dir.join("traj.txt"), cams)?;
    let mut stats = RenderStats::default();
    for (i, cam) in cams.iter().enumerate() {
        // One random stream per frame: (seed, stream, frame).
        let frame_seed = crate::rng::splitmix64(job.settings.seed ^ crate::rng::splitmix64((stream << 32) | i as u64));
        let t = PathTracer::new(
            job.scene,
            RenderSettings {
                seed: frame_seed,
                ..job.settings
            },
        );
        let (img, s) = t.render(cam);
        stats += s;
        write_exr(
            results.join(format!("frame{i:06}.exr")),
            &img,
            job.precision,
            ExrCompression::PIZ,
        )?;
        let (depth, _) = t.depth_and_ids(cam);
        write_depth_png(&results.join(format!("depth{i:06}.png")), &depth)?;
        progress(i + 1, cams.len());
    }
    Ok(stats)
}

/// Renders `scene` into the sequence folder `out` (created if needed).
pub fn synthesize(
    scene: &Scene,
    out: &Path,
    opts: &SynthOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SynthReport> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let caster = RayCaster::new(&scene.mesh);
    let shaded = ShadedScene::new(&scene.mesh, &caster, scene_materials(scene));
    let settings = RenderSettings {
        spp: opts.spp.unwrap_or(scene.render.spp),
        max_depth: scene.render.max_depth,
        rr_depth: 5,
        seed: scene.render.seed,
    };
    let precision = if scene.render.precision == "float" {
        ExrPrecision::Float
    } else {
        ExrPrecision::Half
    };
    let n = opts.max_frames.unwrap_or(usize::MAX).min(scene.trajectory.len());
    let traj = &scene.trajectory[..n];
    let job = SeqJob {
        scene: &shaded,
        settings,
        precision,
        fps: scene.render.fps,
    };
    let mut stats = render_sequence(&job, out, traj, 0, progress)?;
    if !scene.holdout.is_empty() {
        stats += render_sequence(&job, &out.join("holdout"), &scene.holdout, 1, progress)?;
    }
    crate::io::ply::write_ply(&out.join("mesh.ply"), &scene.mesh, &[], true)?;
    write_truth(scene, &out.join("truth"))?;
    Ok(SynthReport {
        frames: traj.len(),
        holdout_frames: scene.holdout.len(),
        stats,
    })
}

/// Writes `truth/materials.json` for a scene.
pub fn write_truth(scene: &Scene, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut area = std::collections::BTreeMap::<u32, f64>::new();
    for t in 0..scene.mesh.num_triangles() {
        *area.entry(scene.mesh.face_object[t]).or_default() += scene.mesh.face_area(t) as f64;
    }
    let objects = scene
        .materials
        .iter()
        .map(|m| TruthObject {
            id: m.id,
            name: &m.name,
            albedo: m.brdf.albedo.to_array(),
            roughness: m.brdf.roughness,
            specular: m.brdf.specular,
            emitter: m.is_emitter(),
            emission: m.is_emitter().then(|| m.emission.to_array()),
            area_m2: area.get(&m.id).copied().unwrap_or(0.0),
        })
        .collect();
    let truth = Truth {
        scene: &scene.name,
        objects,
    };
    let text = serde_json::to_string_pretty(&truth).map_err(|e| Error::Invalid(e.to_string()))?;
    write_text(&dir.join("materials.json"), &(text + "\n"))
}
