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

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::brdf::DisneyBrdf;
use crate::camera::{Camera, Intrinsics, Pose};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::Rgb;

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

/// Geometry of an object.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum ShapeDesc {
    /// A parallelogram with corner `origin` and edges `edge_u`, `edge_v`.
    Quad {
        /// A corner.
        origin: [f32; 3],
        /// First edge.
        edge_u: [f32; 3],
        /// Second edge; front normal is `edge_u x edge_v`.
        edge_v: [f32; 3],
    },
    /// An axis-aligned box.
    Box {
        /// Minimum corner.
        min: [f32; 3],
        /// Maximum corner.
        max: [f32; 3],
        /// Normals pointing inside (a room).
        #[serde(default)]
        inward: bool,
    },
    /// An icosphere.
    Sphere {
        /// Centre.
        center: [f32; 3],
        /// Radius.
        radius: f32,
        /// Subdivisions of the icosahedron (0..=6).
        #[serde(default = "three")]
        subdivisions: u32,
        /// Smooth shading: the vertices carry the sphere's radial normals, which renderers
        /// (and matfusion's path tracer and BRDF fit) interpolate over each face, as for a
        /// captured mesh with vertex normals. Default false: flat facets.
        #[serde(default)]
        smooth: bool,
    },
    /// A PLY file (path relative to the scene file).
    Mesh {
        /// Path of the PLY.
        path: PathBuf,
    },
}

fn three() -> u32 {
    3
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

enum BuildError {
    Msg(String),
    Lib(Error),
}

impl From<String> for BuildError {
    fn from(s: String) -> Self {
        BuildError::Msg(s)
    }
}

fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::from_array(a)
}

impl SceneDesc {
    fn intrinsics(&self) -> Result<Intrinsics, String> {
        let c = &self.camera;
        let k = match (c.fov_x_deg, c.fx) {
            (Some(fov), None) => {
                if !(fov > 0.0 && fov < 180.0) {
                    return Err(format!("camera.fov_x_deg = {fov} is not in (0, 180)"));
                }
                Intrinsics::from_fov_x(c.width, c.height, fov)
            }
            (None, Some(fx)) => Intrinsics {
                width: c.width,
                height: c.height,
                fx,
                fy: c.fy.unwrap_or(fx),
                cx: c.cx.unwrap_or((c.width as f32 - 1.0) * 0.5),
                cy: c.cy.unwrap_or((c.height as f32 - 1.0) * 0.5),
            },
            _ => return Err("camera: give exactly one of fov_x_deg or fx".into()),
        };
        k.validate().map_err(|e| format!("camera: {e}"))?;
        Ok(k)
    }

    fn build(&self, base: &Path) -> Result<Scene, BuildError> {
        if self.version != 1 {
            return Err(format!("version {} is not supported (expected 1)", self.version).into());
        }
        let intrinsics = self.intrinsics()?;
        let mut ids = BTreeSet::new();
        let mut mesh = Mesh::default();
        let mut materials = Vec::new();
        for (i, o) in self.objects.iter().enumerate() {
            let field = format!("objects[{i}] (id {})", o.id);
            if !ids.insert(o.id) {
                return Err(format!("{field}: duplicate object id").into());
            }
            let part = match &o.shape {
                ShapeDesc::Mesh { path } => {
                    let p = base.join(path);
                    let mut m = crate::io::ply::read_ply(&p).map_err(BuildError::Lib)?;
                    m.face_object.iter_mut().for_each(|f| *f = o.id);
                    m
                }
                shape => {
                    shape_mesh_tessellated(shape, o.id, self.max_edge_m).map_err(|e| format!("{field}.shape: {e}"))?
                }
            };
            mesh.append(&part);
            let emission = o.emission.map(v3).unwrap_or(Vec3::ZERO);
            let default_albedo = if o.emission.is_some() { [0.0; 3] } else { [0.5; 3] };
            let albedo = v3(o.albedo.unwrap_or(default_albedo));
            let roughness = o.roughness.unwrap_or(1.0);
            let specular = o.specular.unwrap_or(0.0);
            if !albedo.is_finite() || albedo.min_element() < 0.0 || albedo.max_element() > 1.0 {
                return Err(format!("{field}.albedo {albedo} must lie in [0, 1]").into());
            }
            if !(0.0..=1.0).contains(&roughness) {
                return Err(format!("{field}.roughness {roughness} must lie in [0, 1]").into());
            }
            if !(0.0..=1.0).contains(&specular) {
                return Err(format!("{field}.specular {specular} must lie in [0, 1]").into());
            }
            if !emission.is_finite() || emission.min_element() < 0.0 {
                return Err(format!("{field}.emission must be finite and non-negative").into());
            }
            materials.push(ObjectMaterial {
                id: o.id,
                name: if o.name.is_empty() {
                    format!("object_{}", o.id)
                } else {
                    o.name.clone()
                },
                brdf: DisneyBrdf {
                    albedo,
                    roughness,
                    specular,
                },
                emission,
            });
        }
        if mesh.triangles.is_empty() {
            return Err("the scene has no geometry".to_string().into());
        }
        materials.sort_by_key(|m| m.id);
        let normals = mesh.normals.as_ref().map(|_| flat_part_normals(&mesh));
        let mesh = Mesh::new(mesh.positions, normals, mesh.triangles, Some(mesh.face_object))
            .map_err(|e| format!("geometry: {e}"))?;
        let trajectory = cameras(&self.trajectory, intrinsics).map_err(|e| format!("trajectory: {e}"))?;
        let holdout = match &self.holdout {
            Some(h) => cameras(h, intrinsics).map_err(|e| format!("holdout: {e}"))?,
            None => Vec::new(),
        };
        if !matches!(self.render.precision.as_str(), "half" | "float") {
            return Err(format!(
                "render.precision {:?} must be \"half\" or \"float\"",
                self.render.precision
            )
            .into());
        }
        Ok(Scene {
            name: self.name.clone(),
            mesh,
            materials,
            trajectory,
            holdout,
            render: self.render.clone(),
        })
    }
}

/// Poses along a trajectory: `frames` poses, keyframes interpolated linearly in eye and
/// target by the arc length of the eye path (equal arc-length steps; with zero path
/// length, by keyframe index).
pub fn cameras(t: &TrajectoryDesc, intrinsics: Intrinsics) -> Result<Vec<Camera>, String> {
    if t.frames == 0 {
        return Ok(Vec::new());
    }
    if t.keyframes.is_empty() {
        return Err("no keyframes".into());
    }
    let up = v3(t.up);
    let eyes: Vec<Vec3> = t.keyframes.iter().map(|k| v3(k.eye)).collect();
    let targets: Vec<Vec3> = t.keyframes.iter().map(|k| v3(k.target)).collect();
    let mut cum = vec![0.0f32];
    for w in eyes.windows(2) {
        let l = (w[1] - w[0]).length();
        cum.push(cum.last().copied().unwrap_or(0.0) + l);
    }
    let total = *cum.last().unwrap_or(&0.0);
    let n = t.frames as usize;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let s = if n == 1 { 0.0 } else { i as f32 / (n - 1) as f32 };
        let (eye, target) = if eyes.len() == 1 {
            (eyes[0], targets[0])
        } else if total > 1e-6 {
            let d = s * total;
            let k = cum.partition_point(|&c| c <= d).clamp(1, eyes.len() - 1) - 1;
            let seg = (cum[k + 1] - cum[k]).max(1e-12);
            let f = ((d - cum[k]) / seg).clamp(0.0, 1.0);
            (eyes[k].lerp(eyes[k + 1], f), targets[k].lerp(targets[k + 1], f))
        } else {
            let x = s * (eyes.len() - 1) as f32;
            let k = (x.floor() as usize).min(eyes.len() - 2);
            let f = x - k as f32;
            (eyes[k].lerp(eyes[k + 1], f), targets[k].lerp(targets[k + 1], f))
        };
        let pose = Pose::look_at(eye, target, up).map_err(|e| format!("pose {i}: {e}"))?;
        out.push(Camera { pose, intrinsics });
    }
    Ok(out)
}

/// Triangulates a primitive shape; every face gets object id `id`.
pub fn shape_mesh(shape: &ShapeDesc, id: u32) -> Result<Mesh, String> {
    shape_mesh_tessellated(shape, id, None)
}

/// Appends a parallelogram (o, o+u, o+u+v, o+v), front normal u x v, as a grid of
/// ceil(|u| / max_edge) x ceil(|v| / max_edge) cells, two triangles each.
fn grid_quad(p: &mut Vec<Vec3>, t: &mut Vec<[u32; 3]>, o: Vec3, u: Vec3, v: Vec3, max_edge: Option<f32>) {
    let cells = |len: f32| match max_edge {
        Some(m) if m > 0.0 => ((len / m).ceil() as u32).clamp(1, 4096),
        _ => 1,
    };
    let (nu, nv) = (cells(u.length()), cells(v.length()));
    let b = p.len() as u32;
    for j in 0..=nv {
        for i in 0..=nu {
            p.push(o + u * (i as f32 / nu as f32) + v * (j as f32 / nv as f32));
        }
    }
    let idx = |i: u32, j: u32| b + j * (nu + 1) + i;
    for j in 0..nv {
        for i in 0..nu {
            t.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            t.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
        }
    }
}

/// Triangulates a primitive shape, splitting planar faces (quads, box faces) into cells of
/// at most `max_edge` metres on a side when given (a captured mesh is fine-grained, and the
/// estimator's surface elements are triangles). Every face gets object id `id`.
pub fn shape_mesh_tessellated(shape: &ShapeDesc, id: u32, max_edge: Option<f32>) -> Result<Mesh, String> {
    let mut normals = None;
    let (positions, triangles) = match shape {
        ShapeDesc::Quad { origin, edge_u, edge_v } => {
            let (o, u, v) = (v3(*origin), v3(*edge_u), v3(*edge_v));
            if u.cross(v).length() <= 0.0 {
                return Err("quad edges are parallel or zero".into());
            }
            let (mut p, mut t) = (Vec::new(), Vec::new());
            grid_quad(&mut p, &mut t, o, u, v, max_edge);
            (p, t)
        }
        ShapeDesc::Box { min, max, inward } => {
            let (lo, hi) = (v3(*min), v3(*max));
            if !(hi.cmpgt(lo).all()) {
                return Err("box max must exceed min on every axis".into());
            }
            box_mesh(lo, hi, *inward, max_edge)
        }
        ShapeDesc::Sphere {
            center,
            radius,
            subdivisions,
            smooth,
        } => {
            if radius.is_nan() || *radius <= 0.0 || *subdivisions > 6 {
                return Err("sphere needs radius > 0 and subdivisions <= 6".into());
            }
            let (p, t) = icosphere(v3(*center), *radius, *subdivisions);
            if *smooth {
                normals = Some(p.iter().map(|&q| (q - v3(*center)).normalize()).collect());
            }
            (p, t)
        }
        ShapeDesc::Mesh { .. } => return Err("mesh shapes are loaded from files".into()),
    };
    let n = triangles.len();
    Mesh::new(positions, normals, triangles, Some(vec![id; n]))
}

fn box_mesh(lo: Vec3, hi: Vec3, inward: bool, max_edge: Option<f32>) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    // Six faces, each its own four vertices (sharp edges), outward counter-clockwise.
    let c = |x: bool, y: bool, z: bool| {
        Vec3::new(
            if x { hi.x } else { lo.x },
            if y { hi.y } else { lo.y },
            if z { hi.z } else { lo.z },
        )
    };
    let faces = [
        [
            c(false, false, false),
            c(false, true, false),
            c(true, true, false),
            c(true, false, false),
        ], // -z
        [
            c(false, false, true),
            c(true, false, true),
            c(true, true, true),
            c(false, true, true),
        ], // +z
        [
            c(false, false, false),
            c(true, false, false),
            c(true, false, true),
            c(false, false, true),
        ], // -y
        [
            c(false, true, false),
            c(false, true, true),
            c(true, true, true),
            c(true, true, false),
        ], // +y
        [
            c(false, false, false),
            c(false, false, true),
            c(false, true, true),
            c(false, true, false),
        ], // -x
        [
            c(true, false, false),
            c(true, true, false),
            c(true, true, true),
            c(true, false, true),
        ], // +x
    ];
    let mut p = Vec::new();
    let mut t = Vec::new();
    for f in faces {
        // Corners a, b, c, d counter-clockwise seen from outside; inward swaps the edges.
        let (u, v) = (f[1] - f[0], f[3] - f[0]);
        if inward {
            grid_quad(&mut p, &mut t, f[0], v, u, max_edge);
        } else {
            grid_quad(&mut p, &mut t, f[0], u, v, max_edge);
        }
    }
    (p, t)
}

/// The mesh's vertex normals with the zero ones (parts without normals) replaced by their
/// faces' common normal where every face around the vertex has it (planar parts), so that a
/// renderer reading the PLY shades them as they are; zero (flat, see
/// [`Mesh::shading_normal`]) where the faces disagree (a faceted sphere).
fn flat_part_normals(mesh: &Mesh) -> Vec<Vec3> {
    let given = mesh.normals.clone().unwrap_or_default();
    let mut common: Vec<Option<Vec3>> = vec![None; mesh.positions.len()];
    let mut agree = vec![true; mesh.positions.len()];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let ng = mesh.face_normal(t);
        for &v in tri {
            let v = v as usize;
            match common[v] {
                None => common[v] = Some(ng),
                Some(c) if c.dot(ng) < 0.999_99 => agree[v] = false,
                Some(_) => {}
            }
        }
    }
    given
        .iter()
        .enumerate()
        .map(|(v, &n)| match (n == Vec3::ZERO, common[v]) {
            (true, Some(c)) if agree[v] => c,
            _ => n,
        })
        .collect()
}

fn icosphere(center: Vec3, radius: f32, subdivisions: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let phi = (1.0 + 5f32.sqrt()) * 0.5;
    let mut p: Vec<Vec3> = [
        (-1.0, phi, 0.0),
        (1.0, phi, 0.0),
        (-1.0, -phi, 0.0),
        (1.0, -phi, 0.0),
        (0.0, -1.0, phi),
        (0.0, 1.0, phi),
        (0.0, -1.0, -phi),
        (0.0, 1.0, -phi),
        (phi, 0.0, -1.0),
        (phi, 0.0, 1.0),
        (-phi, 0.0, -1.0),
        (-phi, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut t: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut mid = std::collections::HashMap::new();
        let mut midpoint = |a: u32, b: u32, p: &mut Vec<Vec3>| -> u32 {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                p.push(((p[a as usize] + p[b as usize]) * 0.5).normalize());
                (p.len() - 1) as u32
            })
        };
        let mut nt = Vec::with_capacity(t.len() * 4);
        for [a, b, c] in t {
            let ab = midpoint(a, b, &mut p);
            let bc = midpoint(b, c, &mut p);
            let ca = midpoint(c, a, &mut p);
            nt.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        t = nt;
    }
    let p = p.into_iter().map(|v| center + v * radius).collect();
    (p, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_normals_point_out_or_in() {
        let (lo, hi) = (Vec3::ZERO, Vec3::new(1.0, 2.0, 3.0));
        for (inward, max_edge) in [(false, None), (true, None), (false, Some(0.3)), (true, Some(0.45))] {
            let shape = ShapeDesc::Box {
                min: lo.into(),
                max: hi.into(),
                inward,
            };
            let m = shape_mesh_tessellated(&shape, 0, max_edge).unwrap();
            if let Some(max_edge) = max_edge {
                assert!(m.num_triangles() > 12);
                for t in 0..m.num_triangles() {
                    let [a, b, c] = m.corners(t);
                    let longest = (a - b).length().max((b - c).length()).max((c - a).length());
                    assert!(longest <= max_edge * 1.4143, "{longest}");
                }
            }
            let c = (lo + hi) * 0.5;
            let mut area = 0.0;
            for t in 0..m.num_triangles() {
                let [a, b, cc] = m.corners(t);
                let centroid = (a + b + cc) / 3.0;
                let out = m.face_normal(t).dot(centroid - c) > 0.0;
                assert_eq!(out, !inward, "triangle {t}");
                area += m.face_area(t);
            }
            assert!((area - 2.0 * (2.0 + 3.0 + 6.0)).abs() < 1e-4);
        }
    }

    /// A smooth sphere carries radial vertex normals; in the scene's mesh the planar parts
    /// then get their face normal per vertex, a faceted sphere zero (flat).
    #[test]
    fn smooth_spheres_carry_radial_normals_and_planar_parts_their_faces() {
        let c = [1.0, 2.0, 3.0];
        let sphere = |smooth| ShapeDesc::Sphere {
            center: c,
            radius: 0.5,
            subdivisions: 1,
            smooth,
        };
        let m = shape_mesh(&sphere(true), 3).unwrap();
        let ns = m.normals.as_ref().unwrap();
        for (p, n) in m.positions.iter().zip(ns) {
            assert!((*n - (*p - Vec3::from(c)).normalize()).length() < 1e-5);
        }
        assert!(shape_mesh(&sphere(false), 3).unwrap().normals.is_none());
        let quad = ShapeDesc::Quad {
            origin: [0.0; 3],
            edge_u: [1.0, 0.0, 0.0],
            edge_v: [0.0, 1.0, 0.0],
        };
        let mut all = shape_mesh(&quad, 1).unwrap();
        let faceted = shape_mesh(&sphere(false), 2).unwrap();
        let (nq, nf) = (all.positions.len(), faceted.positions.len());
        all.append(&faceted);
        all.append(&m);
        let filled = flat_part_normals(&all);
        assert!(filled[..nq].iter().all(|n| *n == Vec3::Z));
        assert!(filled[nq..nq + nf].iter().all(|n| *n == Vec3::ZERO));
        assert_eq!(&filled[nq + nf..], &ns[..]);
    }

    #[test]
    fn icosphere_is_outward_and_on_the_sphere() {
        let m = shape_mesh(
            &ShapeDesc::Sphere {
                center: [1.0, 2.0, 3.0],
                radius: 0.5,
                subdivisions: 2,
                smooth: false,
            },
            7,
        )
        .unwrap();
        assert_eq!(m.num_triangles(), 20 * 16);
        for p in &m.positions {
            assert!(((*p - Vec3::new(1.0, 2.0, 3.0)).length() - 0.5).abs() < 1e-5);
        }
        for t in 0..m.num_triangles() {
            let [a, b, c] = m.corners(t);
            assert!(m.face_normal(t).dot((a + b + c) / 3.0 - Vec3::new(1.0, 2.0, 3.0)) > 0.0);
        }
        assert!(m.face_object.iter().all(|&i| i == 7));
    }

    #[test]
    fn trajectory_interpolates_by_arc_length() {
        let t = TrajectoryDesc {
            up: [0.0, 0.0, 1.0],
            frames: 5,
            keyframes: vec![
                KeyframeDesc {
                    eye: [0.0, 0.0, 1.0],
                    target: [0.0, 5.0, 1.0],
                },
                KeyframeDesc {
                    eye: [1.0, 0.0, 1.0],
                    target: [1.0, 5.0, 1.0],
                },
                KeyframeDesc {
                    eye: [4.0, 0.0, 1.0],
                    target: [4.0, 5.0, 1.0],
                },
            ],
        };
        let cams = cameras(&t, Intrinsics::from_fov_x(8, 6, 60.0)).unwrap();
        let xs: Vec<f32> = cams.iter().map(|c| c.pose.centre().x).collect();
        for (x, want) in xs.iter().zip([0.0, 1.0, 2.0, 3.0, 4.0]) {
            assert!((x - want).abs() < 1e-5, "{xs:?}");
        }
    }
}
