//! Material snapshots and their publication: the immutable, versioned result of the
//! pipeline, written to the output folder atomically and handed to in-process subscribers.
//!
//! A [`MaterialSnapshot`] is built once by the pipeline's accumulate stage and never
//! changed afterwards; it crosses threads as an `Arc`. [`Publisher`] owns the output folder
//! and the subscriber list (one owner, the publish thread): it writes
//!
//! - `materials.json`: the per-object materials ([`MaterialSnapshot::to_json`]); it holds no
//!   timing, so two runs over the same input with the same seed give the same bytes;
//! - `albedo.ply`: the mesh with per-vertex linear albedo `albedo_r/g/b` (float), an sRGB
//!   preview `red green blue` (uchar) and `object_id` per face;
//!
//! each to `X.tmp` first and renamed onto `X`, so a reader never sees a half-written file.
//! `metrics.json` (timings, counts) is written by the pipeline at the end of a run with
//! [`write_atomic`].

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender};
use serde::{Deserialize, Serialize};

use crate::camera::{Intrinsics, Pose};
use crate::io::ply::{write_ply, VertexProperty};
use crate::mesh::Mesh;
use crate::{Error, Result, Rgb};

/// How sure the estimate of one object is.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MaterialUncertainty {
    /// The albedo's confidence in `[0, 1]`: area-weighted fraction of the object's
    /// irradiance that comes from observed surfaces, over the elements used (see
    /// [`crate::estimate::ObjectAlbedo::confidence`]).
    pub albedo_confidence: f32,
    /// One-sigma uncertainty of the roughness; `None` without a BRDF fit.
    pub roughness_sigma: Option<f32>,
    /// One-sigma uncertainty of the specular amount; `None` without a BRDF fit.
    pub specular_sigma: Option<f32>,
    /// The roughness values the BRDF fit cannot tell apart from its best within the noise
    /// of its residual curve (`[lo, hi]`, perceptual; see
    /// [`crate::estimate::brdf_fit::BrdfFit::roughness_range`]); `None` without a fit or for
    /// an object reported diffuse.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roughness_range: Option<[f32; 2]>,
    /// Fraction of the object's area observed by at least one frame.
    pub observed_fraction: f32,
    /// Observations in the object's BRDF reservoir (what the roughness and specular rest
    /// on).
    pub brdf_observations: usize,
}

/// The estimated material of one object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectMaterial {
    /// Object id (the mesh's per-face id).
    pub id: u32,
    /// Name, when the caller gave a names map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Linear diffuse albedo (the estimator's area- and confidence-weighted ratio of sums,
    /// clamped to `[0, 1]`); `None` for emitters and for objects with no usable element.
    pub albedo: Option<[f32; 3]>,
    /// The albedo a diffuse-only reconstruction of the same run reports: the lobe's mean
    /// over the views left in (`albedo` takes the fitted lobe out of every observation of a
    /// glossy object). Equal to `albedo` for diffuse objects; `None` where `albedo` is.
    /// `render --diffuse-only` (the source paper's baseline) uses it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub apparent_albedo: Option<[f32; 3]>,
    /// Perceptual roughness (1 for diffuse objects).
    pub roughness: f32,
    /// Specular amount, `F0 = 0.08 specular` (0 for diffuse objects).
    pub specular: f32,
    /// True when no specular lobe is reported (fit refused, or its signal too weak).
    #[serde(default)]
    pub diffuse_only: bool,
    /// True when the object sends out more light than it receives (apparent albedo > 1).
    pub emitter: bool,
    /// Emitters only: the area-weighted mean observed radiance, linear.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub emission: Option<[f32; 3]>,
    /// Pixel observations of the object integrated so far.
    #[serde(default)]
    pub observations: u64,
    /// How sure the estimate is.
    #[serde(default)]
    pub uncertainty: MaterialUncertainty,
}

/// A camera of the capture: the frame the estimate last integrated, where it was seen from.
/// Exports use it as the default view (a Mitsuba scene's sensor). In `materials.json` as
/// `"view": {"frame", "camera_to_world" (16 numbers, row-major, OpenCV axes, world
/// coordinates of the mesh as given), "intrinsics"}`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ViewDoc", into = "ViewDoc")]
pub struct CameraView {
    /// Index of the frame in its sequence.
    pub frame: u64,
    /// Camera-to-world pose, OpenCV axes, world coordinates.
    pub pose: Pose,
    /// The frame's intrinsics.
    pub intrinsics: Intrinsics,
}

/// [`CameraView`] as written.
#[derive(Clone, Copy, Serialize, Deserialize)]
struct ViewDoc {
    frame: u64,
    camera_to_world: [f64; 16],
    intrinsics: Intrinsics,
}

impl From<CameraView> for ViewDoc {
    fn from(v: CameraView) -> Self {
        ViewDoc {
            frame: v.frame,
            camera_to_world: v.pose.to_row_major(),
            intrinsics: v.intrinsics,
        }
    }
}

impl TryFrom<ViewDoc> for CameraView {
    type Error = String;
    fn try_from(d: ViewDoc) -> std::result::Result<Self, String> {
        d.intrinsics.validate().map_err(|e| format!("view intrinsics: {e}"))?;
        Ok(CameraView {
            frame: d.frame,
            pose: Pose::from_row_major(&d.camera_to_world).map_err(|e| format!("view camera_to_world: {e}"))?,
            intrinsics: d.intrinsics,
        })
    }
}

#[cfg(test)]
impl ObjectMaterial {
    /// A material for the exporters' unit tests: apparent albedo = albedo, observed once,
    /// default uncertainty, diffuse-only when `specular` is 0, an emitter when `emission`
    /// is given.
    pub(crate) fn for_test(
        id: u32,
        name: Option<&str>,
        albedo: Option<[f32; 3]>,
        roughness: f32,
        specular: f32,
        emission: Option<[f32; 3]>,
    ) -> Self {
        ObjectMaterial {
            id,
            name: name.map(String::from),
            albedo,
            apparent_albedo: albedo,
            roughness,
            specular,
            diffuse_only: specular == 0.0,
            emitter: emission.is_some(),
            emission,
            observations: 1,
            uncertainty: MaterialUncertainty::default(),
        }
    }
}

/// An immutable, versioned estimate of the scene's materials.
#[derive(Clone, Debug)]
pub struct MaterialSnapshot {
    /// 1 for the first snapshot of a run, then +1 for each.
    pub version: u64,
    /// Frames of the sequence the estimate has gone past: index of the last integrated frame
    /// plus one (used, skipped and dropped frames alike).
    pub frames_seen: u64,
    /// Frames integrated into the estimate.
    pub frames_used: u64,
    /// Per object, by ascending id.
    pub objects: Vec<ObjectMaterial>,
    /// Linear albedo per mesh vertex (see [`crate::pipeline`] for how it is averaged).
    pub vertex_albedo: Vec<Rgb>,
    /// Confidence of the albedo per mesh vertex in `[0, 1]`: the elements' observed
    /// irradiance fraction, averaged as the albedo is (0 where nothing was estimated).
    pub vertex_confidence: Vec<f32>,
    /// The camera of the last frame integrated (`None` before the first).
    pub view: Option<CameraView>,
    /// The mesh the estimate is defined on (shared, never copied).
    pub mesh: Arc<Mesh>,
}

#[derive(Serialize)]
struct MaterialsDoc<'a> {
    version: u64,
    frames_seen: u64,
    frames_used: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    view: Option<CameraView>,
    objects: &'a [ObjectMaterial],
}

impl MaterialSnapshot {
    /// The `materials.json` text (pretty-printed, newline-terminated). Holds no timing.
    pub fn to_json(&self) -> String {
        let doc = MaterialsDoc {
            version: self.version,
            frames_seen: self.frames_seen,
            frames_used: self.frames_used,
            view: self.view,
            objects: &self.objects,
        };
        serde_json::to_string_pretty(&doc).expect("materials serialise") + "\n"
    }

    /// Writes `materials.json`, `albedo.ply` (per vertex: linear albedo, sRGB preview,
    /// confidence; object id per face), `materials.glb` ([`crate::io::gltf`]) and the
    /// Mitsuba 3 scene `mitsuba/` ([`crate::io::mitsuba`]) into `dir` (atomically, each
    /// file on its own; the scene's XML after its meshes).
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_atomic(&dir.join("materials.json"), self.to_json().as_bytes())?;
        let r: Vec<f32> = self.vertex_albedo.iter().map(|a| a.x).collect();
        let g: Vec<f32> = self.vertex_albedo.iter().map(|a| a.y).collect();
        let b: Vec<f32> = self.vertex_albedo.iter().map(|a| a.z).collect();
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
                values: &self.vertex_confidence,
            },
        ];
        write_ply(&dir.join("albedo.ply"), &self.mesh, &props, true)?;
        crate::io::gltf::write_glb(
            &dir.join("materials.glb"),
            &self.mesh,
            &self.vertex_albedo,
            &self.objects,
        )?;
        crate::io::mitsuba::write_scene(
            &dir.join("mitsuba"),
            &self.mesh,
            &self.vertex_albedo,
            &self.objects,
            self.view.as_ref(),
        )
    }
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
    pub objects: Vec<ObjectMaterial>,
    /// Linear albedo per mesh vertex.
    pub vertex_albedo: Vec<Rgb>,
    /// The camera of the last frame integrated, when the file has one.
    pub view: Option<CameraView>,
}

#[derive(Deserialize)]
struct MaterialsIn {
    #[serde(default)]
    version: u64,
    #[serde(default)]
    frames_used: u64,
    #[serde(default)]
    view: Option<CameraView>,
    objects: Vec<ObjectMaterial>,
}

/// Reads `DIR/materials.json` and `DIR/albedo.ply` as [`MaterialSnapshot::write`] wrote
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
    })
}

/// The sRGB-encoded 8-bit value of a linear value (clamped to `[0, 1]`).
pub fn linear_to_srgb8(x: f32) -> u8 {
    let x = if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 };
    let s = if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Writes `bytes` to `path.tmp`, then renames it onto `path`: readers see the old file or
/// the new one, never a part. Errors name the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp: PathBuf = path.as_os_str().to_owned().into();
    tmp.as_mut_os_string().push(".tmp");
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Owner of the output folder and of the subscriber list: writes each snapshot and hands
/// it on. Meant to live on one thread (the pipeline's publish stage).
pub struct Publisher {
    dir: PathBuf,
    subscribers: Vec<Sender<Arc<MaterialSnapshot>>>,
    published: u64,
}

impl Publisher {
    /// A publisher into folder `dir` (created if missing) for `subscribers`.
    pub fn new(dir: &Path, subscribers: Vec<Sender<Arc<MaterialSnapshot>>>) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(Publisher {
            dir: dir.to_path_buf(),
            subscribers,
            published: 0,
        })
    }

    /// Writes `snap` to disk, then sends it to every subscriber. Subscribers that hung up
    /// are forgotten (their receiver was dropped); the channels are unbounded because
    /// snapshots are few (one per `publish_every` frames), so a slow subscriber never
    /// blocks the pipeline.
    pub fn publish(&mut self, snap: &Arc<MaterialSnapshot>) -> Result<()> {
        snap.write(&self.dir)?;
        self.subscribers.retain(|s| s.send(snap.clone()).is_ok());
        self.published += 1;
        Ok(())
    }

    /// Snapshots published so far.
    pub fn published(&self) -> u64 {
        self.published
    }
}

/// A new subscription: the sender goes to a [`Publisher`], the receiver to the subscriber.
pub fn subscription() -> (Sender<Arc<MaterialSnapshot>>, Receiver<Arc<MaterialSnapshot>>) {
    crossbeam_channel::unbounded()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_end_points() {
        assert_eq!(linear_to_srgb8(0.0), 0);
        assert_eq!(linear_to_srgb8(1.0), 255);
        assert_eq!(linear_to_srgb8(0.18), 118);
        assert_eq!(linear_to_srgb8(f32::NAN), 0);
    }
}
