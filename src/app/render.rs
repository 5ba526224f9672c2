//! Rendering with a run's published materials (`matfusion render`), and one camera of a
//! scene description (`matfusion render-scene`).
//!
//! Novel views are path traced through the estimated scene ([`crate::render::estimated`]):
//! lit by the emitters the run detected, light bouncing through the estimated albedo and
//! lobes; one linear EXR per pose named `frame%06d.exr` after the pose's frame number, so
//! that `matfusion eval` matches them with the captured frames. A scene edit
//! ([`crate::render::edit`]) adds virtual objects and lights (relighting).

use std::path::{Path, PathBuf};

use crate::app::views::{estimate_scene, render_view, ViewSettings};
use crate::camera::{Camera, Intrinsics, Pose};
use crate::frame::HdrImage;
use crate::io::image::{write_exr, write_rgb8_png, ExrCompression, ExrPrecision};
use crate::io::load_mesh;
use crate::io::published::read_published;
use crate::io::sequence::{open_sequence, read_intrinsics, read_trajectory};
use crate::mesh::Mesh;
use crate::pipeline::is_held_out;
use crate::raycast::RayCaster;
use crate::render::edit::SceneEdit;
use crate::render::estimated::{EstimatedMaterials, Reconstruction};
use crate::render::{PathTracer, RenderSettings, RenderStats, ShadedScene};
use crate::scene::Scene;
use crate::synth::scene_materials;
use crate::{Error, Result};

/// What `matfusion render` renders.
#[derive(Clone, Debug)]
pub struct RenderRequest {
    /// The sequence: its mesh, intrinsics and (without `poses`) its poses.
    pub seq: PathBuf,
    /// The run's output folder (`materials.json`, `albedo.ply`).
    pub materials: PathBuf,
    /// A `traj.txt` to render instead of the sequence's poses (frame k is line k).
    pub poses: Option<PathBuf>,
    /// A `cam_params.json` with the intrinsics (default: the sequence's).
    pub cam: Option<PathBuf>,
    /// Mesh with per-face object ids (default: `SEQ/mesh.ply`).
    pub mesh: Option<PathBuf>,
    /// Output folder for the frames.
    pub out: PathBuf,
    /// Render the diffuse-only reconstruction of the run (the source paper's baseline).
    pub diffuse_only: bool,
    /// Only the frames `replay --holdout-every K` left out.
    pub holdout_every: Option<usize>,
    /// Only the first N poses (after `holdout_every`).
    pub frames: Option<usize>,
    /// A scene-edit file placing virtual objects and lights (relighting).
    pub edit: Option<PathBuf>,
    /// How each view is rendered.
    pub view: ViewSettings,
    /// Also write a tone-mapped sRGB preview `frame%06d.png` beside each EXR.
    pub preview: bool,
}

/// What a scene edit added, for the caller to report.
#[derive(Clone, Debug, PartialEq)]
pub struct EditSummary {
    /// The edit file.
    pub path: PathBuf,
    /// Virtual objects and lights added.
    pub parts: usize,
    /// The first object id they were given.
    pub first_id: u32,
    /// The factor on the estimated emitters' radiance.
    pub emitter_scale: f32,
}

/// What [`render`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSummary {
    /// Views rendered.
    pub views: usize,
    /// The scene edit applied, if any.
    pub edit: Option<EditSummary>,
}

/// `matfusion render`: renders the requested poses with the published materials into
/// `req.out`. `progress(done, total)` is called after each view.
pub fn render(req: &RenderRequest, progress: &mut dyn FnMut(usize, usize)) -> Result<RenderSummary> {
    let mesh_path = req.mesh.clone().unwrap_or_else(|| req.seq.join("mesh.ply"));
    let (mut mesh, _) = load_mesh(&mesh_path)?;
    let published = read_published(&req.materials, &mesh)?;
    let which = if req.diffuse_only {
        Reconstruction::DiffuseOnly
    } else {
        Reconstruction::Full
    };
    let mut est = EstimatedMaterials::new(&mesh, &published.objects, &published.vertex_albedo, which).map_err(|e| {
        Error::Invalid(format!(
            "{} against {}: {e}",
            req.materials.display(),
            mesh_path.display()
        ))
    })?;
    let edit = match &req.edit {
        Some(path) => Some(apply_edit(path, &mut mesh, &mut est)?),
        None => None,
    };
    let (intrinsics, mut poses) = request_poses(req)?;
    if req.holdout_every.is_some_and(|k| k > 0) {
        poses = poses
            .into_iter()
            .enumerate()
            .filter(|(i, _)| is_held_out(*i, req.holdout_every))
            .map(|(_, p)| p)
            .collect();
    }
    if let Some(n) = req.frames {
        poses.truncate(n);
    }
    if poses.is_empty() {
        return Err(Error::Invalid("no poses to render".into()));
    }
    render_views(
        &mesh,
        &est,
        intrinsics,
        &poses,
        &req.out,
        &req.view,
        req.preview,
        progress,
    )?;
    Ok(RenderSummary {
        views: poses.len(),
        edit,
    })
}

/// Reads the scene edit at `path` (its PLY files relative to it) and applies it to the
/// estimated scene.
fn apply_edit(path: &Path, mesh: &mut Mesh, est: &mut EstimatedMaterials) -> Result<EditSummary> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let edit: SceneEdit = serde_json::from_str(&text).map_err(|e| Error::Scene {
        path: path.to_path_buf(),
        reason: format!("not a scene-edit file: {e}"),
    })?;
    let base = path.parent().unwrap_or(Path::new("."));
    let meshes = edit
        .mesh_paths()
        .iter()
        .map(|p| load_mesh(&base.join(p)).map(|(m, _)| m))
        .collect::<Result<Vec<_>>>()?;
    let first_id = mesh.object_ids().last().copied().unwrap_or(0) + 1;
    let parts = edit.parts(first_id, &meshes).map_err(|reason| Error::Scene {
        path: path.to_path_buf(),
        reason,
    })?;
    let summary = EditSummary {
        path: path.to_path_buf(),
        parts: parts.parts.len(),
        first_id,
        emitter_scale: parts.emitter_scale,
    };
    est.apply_edit(mesh, parts);
    Ok(summary)
}

/// The poses of a request as (frame number, pose), with their intrinsics: from
/// `req.poses` or from the sequence (frames without a pose are skipped with a warning).
fn request_poses(req: &RenderRequest) -> Result<(Intrinsics, Vec<(u64, Pose)>)> {
    if let Some(p) = &req.poses {
        let cam = req.cam.clone().unwrap_or_else(|| req.seq.join("cam_params.json"));
        let k = read_intrinsics(&cam)?;
        let poses = read_trajectory(p)?
            .into_iter()
            .enumerate()
            .map(|(i, p)| (i as u64, p))
            .collect();
        return Ok((k, poses));
    }
    let seq = open_sequence(&req.seq)?;
    let k = match &req.cam {
        Some(c) => read_intrinsics(c)?,
        None => seq.intrinsics(),
    };
    let mut v = Vec::new();
    for i in 0..seq.len() {
        let Some(info) = seq.frame_info(i) else { break };
        match &info.pose {
            Ok(p) => v.push((info.source_index, *p)),
            Err(e) => log::warn!("frame {}: no pose ({e}); not rendered", info.source_index),
        }
    }
    Ok((k, v))
}

/// Path traces `poses` (frame number, pose) through `mesh` with `est`, one linear EXR per
/// pose named `frame%06d.exr` after its frame number (and a PNG preview with `preview`);
/// each frame's random stream is keyed by its number. `progress(done, total)` after each.
#[allow(clippy::too_many_arguments)]
pub fn render_views(
    mesh: &Mesh,
    est: &EstimatedMaterials,
    intrinsics: Intrinsics,
    poses: &[(u64, Pose)],
    out: &Path,
    settings: &ViewSettings,
    preview: bool,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let caster = RayCaster::new(mesh);
    let shaded = estimate_scene(mesh, &caster, est);
    for (n, (frame, pose)) in poses.iter().enumerate() {
        let camera = Camera {
            pose: *pose,
            intrinsics,
        };
        let img = render_view(&shaded, &camera, *frame, settings);
        let path = out.join(format!("frame{frame:06}.exr"));
        write_exr(&path, &img, ExrPrecision::Float, ExrCompression::ZIP16)?;
        if preview {
            write_preview(&path.with_extension("png"), &img)?;
        }
        progress(n + 1, poses.len());
    }
    Ok(())
}

/// A tone-mapped sRGB preview of `img` (the 99th-percentile luminance mapped to white).
fn write_preview(path: &Path, img: &HdrImage) -> Result<()> {
    use crate::eval::display::{display_scale, tone_map_srgb8};
    let rgb = tone_map_srgb8(img, display_scale(img));
    write_rgb8_png(path, img.width, img.height, &rgb)
}

/// One camera of a scene description rendered with the true materials.
#[derive(Clone, Debug)]
pub struct SceneRender {
    /// The image (linear radiance).
    pub image: HdrImage,
    /// Rays cast.
    pub stats: RenderStats,
    /// Cameras of the scene (trajectory then held-out views).
    pub cameras: usize,
}

/// `matfusion render-scene`: path traces camera `camera` (trajectory frames first, then
/// held-out views) of `scene` at `spp` with `seed`, `max_depth` path vertices at most (default:
/// the scene's).
pub fn render_scene(scene: &Scene, camera: usize, spp: u32, seed: u64, max_depth: Option<u32>) -> Result<SceneRender> {
    let cams: Vec<_> = scene.trajectory.iter().chain(scene.holdout.iter()).collect();
    let Some(cam) = cams.get(camera) else {
        return Err(Error::Invalid(format!(
            "camera {camera} does not exist: the scene has {} cameras",
            cams.len()
        )));
    };
    let settings = RenderSettings {
        spp,
        max_depth: max_depth.unwrap_or(scene.render.max_depth),
        rr_depth: 5,
        seed,
    };
    let caster = RayCaster::new(&scene.mesh);
    let shaded = ShadedScene::new(&scene.mesh, &caster, scene_materials(scene));
    let (image, stats) = PathTracer::new(&shaded, settings).render(cam);
    Ok(SceneRender {
        image,
        stats,
        cameras: cams.len(),
    })
}
