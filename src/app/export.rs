//! Exports from files: a run's published estimate for other renderers (`matfusion export`)
//! and a scene description as one PLY per object with its materials and cameras
//! (`matfusion export-scene`, what the Mitsuba cross-check reads).

use std::path::{Path, PathBuf};

use crate::export::{mitsuba, write_exports, ExportInput};
use crate::io::atomic::write_atomic;
use crate::io::ply::{read_ply, write_ply};
use crate::io::published::read_published;
use crate::mesh::Mesh;
use crate::scene::Scene;
use crate::up::{CameraUpSum, SignedAxis, UpDirection};
use crate::{Error, Result};

/// What [`export_published`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportSummary {
    /// The glTF file.
    pub glb: PathBuf,
    /// The Mitsuba scene file.
    pub mitsuba_scene: PathBuf,
    /// Objects exported.
    pub objects: usize,
    /// Triangles exported.
    pub triangles: usize,
    /// The snapshot version exported.
    pub version: u64,
}

/// `matfusion export`: the published estimate in `dir` (its `materials.json` and
/// `albedo.ply`) written as `materials.glb` and `mitsuba/` into `out` (default `dir`), with
/// the up direction of `materials.json` or the axis `up` when given.
pub fn export_published(dir: &Path, out: Option<&Path>, up: Option<SignedAxis>) -> Result<ExportSummary> {
    let ply = dir.join("albedo.ply");
    let mesh = read_ply(&ply)?;
    let published = read_published(dir, &mesh)?;
    if published.vertex_albedo.len() != mesh.positions.len() {
        return Err(Error::Mesh {
            path: ply,
            reason: format!(
                "{} albedo values for {} vertices",
                published.vertex_albedo.len(),
                mesh.positions.len()
            ),
        });
    }
    let out = out.unwrap_or(dir);
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let up = match up {
        Some(axis) => Some(UpDirection::given(axis, &CameraUpSum::default())),
        None => published.up,
    };
    write_exports(
        out,
        &ExportInput {
            mesh: &mesh,
            vertex_albedo: &published.vertex_albedo,
            objects: &published.objects,
            view: published.view.as_ref(),
            up: up.as_ref(),
        },
    )?;
    Ok(ExportSummary {
        glb: out.join("materials.glb"),
        mitsuba_scene: out.join("mitsuba").join(mitsuba::SCENE_FILE),
        objects: published.objects.len(),
        triangles: mesh.num_triangles(),
        version: published.version,
    })
}

/// `matfusion export-scene`: `OUT/objects/obj_<id>.ply` per object (its triangles with
/// their own vertices) and `OUT/scene.json` (objects with their materials, every camera of
/// the trajectory and the held-out views). Returns (objects, cameras) written.
pub fn export_scene(scene: &Scene, out: &Path) -> Result<(usize, usize)> {
    let objdir = out.join("objects");
    std::fs::create_dir_all(&objdir).map_err(|e| Error::io(&objdir, e))?;
    let mut objects = Vec::new();
    for m in &scene.materials {
        let tris: Vec<usize> = (0..scene.mesh.num_triangles())
            .filter(|&t| scene.mesh.face_object[t] == m.id)
            .collect();
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for &t in &tris {
            let b = positions.len() as u32;
            positions.extend_from_slice(&scene.mesh.corners(t));
            triangles.push([b, b + 1, b + 2]);
        }
        let n = triangles.len();
        let part = Mesh::new(positions, None, triangles, Some(vec![m.id; n]))
            .map_err(|e| Error::Invalid(format!("object {}: {e}", m.id)))?;
        let rel = format!("objects/obj_{}.ply", m.id);
        write_ply(&out.join(&rel), &part, &[], false)?;
        objects.push(serde_json::json!({
            "id": m.id, "name": m.name, "ply": rel,
            "albedo": m.brdf.albedo.to_array(), "roughness": m.brdf.roughness, "specular": m.brdf.specular,
            "emission": if m.is_emitter() { Some(m.emission.to_array()) } else { None },
        }));
    }
    let trajectory = scene
        .trajectory
        .iter()
        .enumerate()
        .map(|(i, c)| (format!("traj_{i:06}"), c));
    let holdout = scene
        .holdout
        .iter()
        .enumerate()
        .map(|(i, c)| (format!("holdout_{i:06}"), c));
    let cams: Vec<_> = trajectory
        .chain(holdout)
        .map(|(name, c)| {
            let k = c.intrinsics;
            serde_json::json!({"name": name, "c2w": c.pose.to_row_major(), "width": k.width, "height": k.height,
                "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy})
        })
        .collect();
    let n_cams = cams.len();
    let doc = serde_json::json!({"name": scene.name, "max_depth": scene.render.max_depth, "objects": objects, "cameras": cams});
    let text = serde_json::to_string_pretty(&doc).map_err(|e| Error::Invalid(e.to_string()))? + "\n";
    write_atomic(&out.join("scene.json"), text.as_bytes())?;
    Ok((scene.materials.len(), n_cams))
}
