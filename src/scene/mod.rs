//! Scene descriptions: the documented JSON format that `matfusion synth` renders into
//! ground-truth sequences, and that the reference path tracer and the cross-checks read.
//!
//! Format (version 1), all lengths in metres, colours linear RGB:
//! ```json
//! {
//!   "version": 1,
//!   "name": "cornell",
//!   "camera": {"width": 64, "height": 48, "fov_x_deg": 55.0},
//!   "objects": [
//!     {"id": 0, "name": "floor",
//!      "shape": {"type": "quad", "origin": [0,0,0], "edge_u": [2,0,0], "edge_v": [0,2,0]},
//!      "albedo": [0.7, 0.7, 0.7], "roughness": 1.0, "specular": 0.0},
//!     {"id": 1, "name": "room", "shape": {"type": "box", "min": [0,0,0], "max": [4,3,2.5], "inward": true}},
//!     {"id": 2, "name": "ball", "shape": {"type": "sphere", "center": [1,1,0.3], "radius": 0.3, "subdivisions": 3},
//!      "albedo": [0.2, 0.3, 0.6], "roughness": 0.3, "specular": 0.5},
//!     {"id": 3, "name": "lamp", "shape": {"type": "quad", "...": "..."}, "emission": [15, 15, 15]},
//!     {"id": 4, "name": "statue", "shape": {"type": "mesh", "path": "statue.ply"}}
//!   ],
//!   "trajectory": {"up": [0, 0, 1], "frames": 60, "keyframes": [{"eye": [..], "target": [..]}, ...]},
//!   "holdout": {"frames": 4, "keyframes": [...]},
//!   "render": {"spp": 64, "max_depth": 5, "fps": 30, "precision": "half", "seed": 1},
//!   "max_edge_m": 0.25
//! }
//! ```
//! - `camera`: `width`, `height` and either `fov_x_deg` (centred principal point) or
//!   `fx`, `fy`, `cx`, `cy` in pixels (pixel centres at integer coordinates).
//! - Shapes: a `quad` has front normal `normalize(edge_u x edge_v)` and triangles
//!   (o, o+u, o+u+v), (o, o+u+v, o+v); a `box` has outward normals, inward with
//!   `"inward": true` (a room seen from inside); a `sphere` is an icosphere with that many
//!   subdivisions (default 3), shaded flat unless `"smooth": true` (radial vertex normals,
//!   interpolated); a `mesh` is a PLY file (with its vertex normals if it has them), relative
//!   paths from the scene file. Once any part has vertex normals, the parts without get
//!   them where their faces agree (planar parts: the face normal) and zero elsewhere, which
//!   marks them flat ([`crate::mesh::Mesh::shading_normal`]).
//! - Materials: `albedo` (default `[0.5,0.5,0.5]`, or `[0,0,0]` for emitters), perceptual
//!   `roughness` (default 1, GGX alpha = roughness^2), `specular` (default 0; F0 = 0.08 x
//!   specular), optional `emission` (radiance, front side only). Materials are two-sided.
//! - `trajectory` / `holdout`: `frames` poses interpolated along the keyframes (linearly
//!   in eye and target, by arc length of the eye path; a single keyframe repeats). Each
//!   camera looks from `eye` at `target` with image-up nearest to `up`.
//! - `max_edge_m` (optional): planar faces are split into grid cells of at most this size,
//!   like the fine meshes a capture produces (the estimator's elements are triangles).
//! - `render`: samples per pixel, path depth (1 = emitters only, 2 = direct light, ...),
//!   frames per second of the sequence, EXR precision (`half` or `float`), seed.
//!
//! This file holds the format's types and [`Scene::load`]; `build.rs` validates a
//! description and assembles the scene, `shapes.rs` triangulates the primitive shapes and
//! `trajectory.rs` makes the cameras of a trajectory.

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::brdf::DisneyBrdf;
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::Rgb;

mod build;
mod trajectory;

pub use crate::shapes::{shape_mesh, shape_mesh_tessellated, ShapeDesc, ShapeError};
use build::BuildError;
pub use trajectory::{cameras, TrajectoryError};

/// The scene file, as written in JSON.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneDesc {
    /// Format version; 1.
    #[serde(default = "one")]
    pub version: u32,
    /// Scene name (used in outputs).
    #[serde(default)]
    pub name: String,
    /// Camera intrinsics shared by all views.
    pub camera: CameraDesc,
    /// The objects.
    pub objects: Vec<ObjectDesc>,
    /// The capture trajectory.
    pub trajectory: TrajectoryDesc,
    /// Held-out views (not part of the capture, for evaluation).
    #[serde(default)]
    pub holdout: Option<TrajectoryDesc>,
    /// Rendering settings for `synth`.
    #[serde(default)]
    pub render: RenderDesc,
    /// Split planar faces (quads, box faces) into cells of at most this many metres.
    #[serde(default)]
    pub max_edge_m: Option<f32>,
}

fn one() -> u32 {
    1
}

/// Camera intrinsics: a size and either a horizontal field of view or explicit pinhole values.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDesc {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Horizontal field of view, degrees (centred principal point, square pixels).
    #[serde(default)]
    pub fov_x_deg: Option<f32>,
    /// Focal length x, pixels.
    #[serde(default)]
    pub fx: Option<f32>,
    /// Focal length y, pixels.
    #[serde(default)]
    pub fy: Option<f32>,
    /// Principal point x, pixels.
    #[serde(default)]
    pub cx: Option<f32>,
    /// Principal point y, pixels.
    #[serde(default)]
    pub cy: Option<f32>,
}

/// One object: a shape and its material.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectDesc {
    /// Object id (unique in the scene): the per-face `object_id` of the mesh.
    pub id: u32,
    /// Human-readable name.
    #[serde(default)]
    pub name: String,
    /// The geometry.
    pub shape: ShapeDesc,
    /// Diffuse albedo, linear RGB in [0, 1].
    #[serde(default)]
    pub albedo: Option<[f32; 3]>,
    /// Perceptual roughness in [0, 1] (alpha = roughness^2).
    #[serde(default)]
    pub roughness: Option<f32>,
    /// Specular amount in [0, 1] (F0 = 0.08 x specular).
    #[serde(default)]
    pub specular: Option<f32>,
    /// Emitted radiance (front side), linear RGB.
    #[serde(default)]
    pub emission: Option<[f32; 3]>,
}

/// A camera path: keyframes and how many poses to make along them.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryDesc {
    /// World up direction (image up is as close to it as possible).
    #[serde(default = "z_up")]
    pub up: [f32; 3],
    /// Number of poses.
    pub frames: u32,
    /// Keyframes (eye, target).
    pub keyframes: Vec<KeyframeDesc>,
}

fn z_up() -> [f32; 3] {
    [0.0, 0.0, 1.0]
}

/// A keyframe: where the camera is and what it looks at.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframeDesc {
    /// Camera centre.
    pub eye: [f32; 3],
    /// Point looked at.
    pub target: [f32; 3],
}

/// Rendering settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderDesc {
    /// Samples per pixel.
    #[serde(default = "default_spp")]
    pub spp: u32,
    /// Maximum path depth (1 = emitters only, 2 = direct light, ...).
    #[serde(default = "default_depth")]
    pub max_depth: u32,
    /// Frames per second of the sequence.
    #[serde(default = "default_fps")]
    pub fps: f32,
    /// EXR channel precision: "half" or "float".
    #[serde(default = "default_precision")]
    pub precision: String,
    /// Seed of the renderer's random streams.
    #[serde(default = "one_u64")]
    pub seed: u64,
}

fn default_spp() -> u32 {
    64
}
fn default_depth() -> u32 {
    5
}
fn default_fps() -> f32 {
    30.0
}
fn default_precision() -> String {
    "half".into()
}
fn one_u64() -> u64 {
    1
}

impl Default for RenderDesc {
    fn default() -> Self {
        RenderDesc {
            spp: default_spp(),
            max_depth: default_depth(),
            fps: default_fps(),
            precision: default_precision(),
            seed: 1,
        }
    }
}

/// The material of one object, as the renderer and the ground truth use it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectMaterial {
    /// Object id.
    pub id: u32,
    /// Name.
    pub name: String,
    /// The BRDF (albedo, perceptual roughness, specular).
    pub brdf: DisneyBrdf,
    /// Emitted radiance (zero for non-emitters).
    pub emission: Rgb,
}

impl ObjectMaterial {
    /// True when the object emits light.
    pub fn is_emitter(&self) -> bool {
        self.emission.max_element() > 0.0
    }
}

/// A scene ready to render: one mesh with object ids, per-object materials and cameras.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Name of the scene.
    pub name: String,
    /// All geometry; `face_object` holds object ids.
    pub mesh: Mesh,
    /// Materials, sorted by id.
    pub materials: Vec<ObjectMaterial>,
    /// The capture trajectory's cameras.
    pub trajectory: Vec<Camera>,
    /// The held-out cameras.
    pub holdout: Vec<Camera>,
    /// Rendering settings.
    pub render: RenderDesc,
}

impl Scene {
    /// Reads and builds a scene file.
    pub fn load(path: &Path) -> Result<Scene> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let desc: SceneDesc = serde_json::from_str(&text).map_err(|e| Error::Scene {
            path: path.into(),
            reason: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        desc.build(base).map_err(|reason| match reason {
            BuildError::Msg(reason) => Error::Scene {
                path: path.into(),
                reason,
            },
            BuildError::Lib(e) => e,
        })
    }

    /// The material with object id `id`.
    pub fn material(&self, id: u32) -> Option<&ObjectMaterial> {
        self.materials
            .binary_search_by_key(&id, |m| m.id)
            .ok()
            .map(|i| &self.materials[i])
    }
}

/// A JSON triple as a vector.
fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::from_array(a)
}
