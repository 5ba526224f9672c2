//! A published estimate on disk: `materials.json` (the snapshot's serialisation,
//! [`MaterialSnapshot::to_json`]) and `albedo.ply` (the mesh with per-vertex linear albedo
//! `albedo_r/g/b` as floats, an sRGB preview `red green blue` as uchar, the per-vertex
//! `confidence`, and `object_id` per face), written atomically ([`crate::io::atomic`]), and
//! read back by [`read_published`] for rendering, exporting and evaluating a run.

use std::path::Path;

use serde::Deserialize;

use crate::color::linear_to_srgb8;
use crate::io::atomic::write_atomic;
use crate::io::ply::{write_ply, VertexProperty};
use crate::mesh::Mesh;
use crate::snapshot::{CameraView, MaterialSnapshot, ObjectEstimate};
use crate::up::UpDirection;
use crate::{Error, Result, Rgb};

/// Writes `materials.json` and then `albedo.ply` of `snap` into folder `dir` (each file
/// atomically, on its own).
pub fn write_materials(dir: &Path, snap: &MaterialSnapshot) -> Result<()> {
    write_atomic(&dir.join("materials.json"), snap.to_json().as_bytes())?;
    let r: Vec<f32> = snap.vertex_albedo.iter().map(|a| a.x).collect();
    let g: Vec<f32> = snap.vertex_albedo.iter().map(|a| a.y).collect();
    let b: Vec<f32> = snap.vertex_albedo.iter().map(|a| a.z).collect();
    let srgb = |v: &[f32]| -> Vec<u8> { v.iter().map(|&x| linear_to_srgb8(x)).collect() };
    let (sr, sg, sb) = (srgb(&r), srgb(&g), srgb(&b));
    let props = [
        VertexProperty::Float {
            name: "albedo_r",
            values: &r,
        },
        VertexProperty::Float {
            name: "albedo_g",
            values: &g,
        },
        VertexProperty::Float {
            name: "albedo_b",
            values: &b,
        },
        VertexProperty::Uchar {
            name: "red",
            values: &sr,
        },
        VertexProperty::Uchar {
            name: "green",
            values: &sg,
        },
        VertexProperty::Uchar {
            name: "blue",
            values: &sb,
        },
        VertexProperty::Float {
            name: "confidence",
            values: &snap.vertex_confidence,
        },
    ];
    write_ply(&dir.join("albedo.ply"), &snap.mesh, &props, true)
}

/// A published estimate read back from an output folder: `materials.json` and the per-vertex
/// albedo of `albedo.ply`.
#[derive(Clone, Debug)]
pub struct PublishedMaterials {
    /// The snapshot version read.
    pub version: u64,
    /// Frames integrated into it.
    pub frames_used: u64,
    /// Per object, as written.
    pub objects: Vec<ObjectEstimate>,
    /// Linear albedo per mesh vertex.
    pub vertex_albedo: Vec<Rgb>,
    /// The camera of the last frame integrated, when the file has one.
    pub view: Option<CameraView>,
    /// The capture's up direction, when the file has one.
    pub up: Option<UpDirection>,
}

#[derive(Deserialize)]
struct MaterialsIn {
    #[serde(default)]
    version: u64,
    #[serde(default)]
    frames_used: u64,
    #[serde(default)]
    view: Option<CameraView>,
    #[serde(default)]
    up: Option<UpDirection>,
    objects: Vec<ObjectEstimate>,
}

/// Reads `DIR/materials.json` and `DIR/albedo.ply` as [`write_materials`] wrote
/// them. Also reads a synthetic sequence's `truth/` folder (its `materials.json` has the
/// same object fields, and no `albedo.ply`): without `albedo.ply`, each vertex takes the
/// albedo of an object of `mesh` it belongs to. Errors name the file and what is wrong.
pub fn read_published(dir: &Path, mesh: &Mesh) -> Result<PublishedMaterials> {
    let path = dir.join("materials.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let doc: MaterialsIn =
        serde_json::from_str(&text).map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
    let ply = dir.join("albedo.ply");
    let vertex_albedo = if ply.exists() {
        crate::io::ply::read_vertex_albedo(&ply)?
    } else {
        let mut v = vec![Rgb::ZERO; mesh.positions.len()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let id = mesh.face_object[t];
            if let Some(a) = doc.objects.iter().find(|o| o.id == id).and_then(|o| o.albedo) {
                for &i in tri {
                    v[i as usize] = Rgb::from_array(a);
                }
            }
        }
        v
    };
    Ok(PublishedMaterials {
        version: doc.version,
        frames_used: doc.frames_used,
        objects: doc.objects,
        vertex_albedo,
        view: doc.view,
        up: doc.up,
    })
}
