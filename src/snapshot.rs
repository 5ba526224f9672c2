//! The estimate as the rest of the program sees it: a [`MaterialSnapshot`], immutable and
//! versioned, made by the pipeline's solve stage and shared as an `Arc` by the publisher,
//! subscribers, exporters and live views. Per object an [`ObjectEstimate`] (albedo,
//! roughness, specular, emission and how sure each is); per mesh vertex the albedo and its
//! confidence; the camera last integrated. `materials.json` is its serialisation
//! ([`MaterialSnapshot::to_json`]; it holds no timing, so two runs over the same input with
//! the same seed give the same bytes). Plain data: no IO, no threads.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::camera::{Intrinsics, Pose};
use crate::mesh::Mesh;
use crate::up::UpDirection;
use crate::Rgb;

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
    /// Share of the object's irradiance that comes from light no frame saw, as the snapshot's
    /// light balance found it ([`LightReport`]): inferred light when the inference was
    /// accepted (the albedo's relative error if that light were wrong), light missing from
    /// the albedo's irradiance when it was not (the albedo then reads high by about this
    /// share). 0 where the light seen accounts for the object, or it was not in the fit.
    #[serde(default)]
    pub unexplained_light: f32,
    /// Share of the object's irradiance from emitters whose pixels clipped, at their solved
    /// emission ([`LightReport::clipped`]). 0 where nothing clipped.
    #[serde(default)]
    pub clipped_light: f32,
    /// The relative uncertainty of the albedo from that light: `clipped_light` times the
    /// largest relative sigma of the clipped emitters' emission (1 for one the solve could
    /// not constrain: the albedo is then known only up to that share).
    #[serde(default)]
    pub clipped_light_sigma: f32,
}

/// An emitter whose pixels clipped ([`LightReport::clipped`]): its radiance was beyond the
/// camera's range, and solved from the light it casts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClippedLight {
    /// Object id.
    pub id: u32,
    /// Name, when the caller gave a names map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Share of the object's pixels that clipped.
    pub clipped_share: f64,
    /// The clip level its radiance is at least (mean clipped value), linear, camera units.
    pub floor: [f32; 3],
    /// Solved radiance (at least `floor`), linear, camera units.
    pub emission: [f32; 3],
    /// One-sigma uncertainty of `emission` (least squares; 0 when unconstrained).
    pub emission_sigma: [f32; 3],
    /// True when the light it casts determined its radiance in every channel; false when
    /// the fit could not reach it or left a channel at its floor (the emission is then only
    /// a lower bound).
    pub constrained: bool,
    /// Area of the object, m^2.
    pub area_m2: f64,
}

impl ClippedLight {
    /// The largest relative one-sigma uncertainty of its emission over the channels
    /// (`emission_sigma / emission`; meaningful when `constrained`).
    pub fn relative_sigma(&self) -> f32 {
        max_relative_sigma(self.emission_sigma, self.emission)
    }
}

/// The largest relative one-sigma uncertainty over the channels of a radiance,
/// `sigma[c] / value[c]` (a zero channel counts as 1e-12, so an uncertain zero is large).
pub fn max_relative_sigma(sigma: [f32; 3], value: [f32; 3]) -> f32 {
    (0..3).map(|c| sigma[c] / value[c].max(1e-12)).fold(0.0f32, f32::max)
}

/// Light inferred on one object no frame saw ([`LightReport::inferred`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InferredLight {
    /// Object id.
    pub id: u32,
    /// Name, when the caller gave a names map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Inferred radiance of its unobserved surface, linear.
    pub emission: [f32; 3],
    /// One-sigma uncertainty of `emission` (least squares).
    pub emission_sigma: [f32; 3],
    /// Area of the unobserved surface that emits, m^2.
    pub area_m2: f64,
    /// Radiant flux `pi L A`, per channel (W for radiance in W sr^-1 m^-2).
    pub power: [f64; 3],
}

/// Whether the light the capture saw accounts for what its surfaces send
/// ([`crate::estimate::inferred`]), and the light inferred where it does not.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LightReport {
    /// Share of the observed diffuse surfaces' irradiance (cell-weighted, each object
    /// alike) that the light seen does not account for: the inferred light's share when
    /// `accepted`, the missing share the fit found otherwise. Above 0.1 without `accepted`,
    /// albedos read high by about this share.
    pub unexplained: f32,
    /// True when the inferred light passed its tests and lights the solution.
    pub accepted: bool,
    /// The inferred light per object (empty unless `accepted`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inferred: Vec<InferredLight>,
    /// Share of the fit's residual the inferred light removes.
    pub gain: f32,
    /// The F statistic of the inferred light.
    pub f_statistic: f32,
    /// Cells, objects and regions of the fit.
    pub cells: usize,
    /// Objects in the fit.
    pub objects: usize,
    /// Never-observed objects the fit could light.
    pub regions: usize,
    /// Never-observed ceilings given the ceiling albedo prior.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub assumed_ceilings: Vec<u32>,
    /// Emitters whose pixels clipped, with their radiance solved from the light they cast.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clipped: Vec<ClippedLight>,
}

/// The estimated material of one object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectEstimate {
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
impl ObjectEstimate {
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
        ObjectEstimate {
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
    pub objects: Vec<ObjectEstimate>,
    /// Linear albedo per mesh vertex (see [`crate::estimate::snapshot`] for how it is averaged).
    pub vertex_albedo: Vec<Rgb>,
    /// Confidence of the albedo per mesh vertex in `[0, 1]`: the elements' observed
    /// irradiance fraction, averaged as the albedo is (0 where nothing was estimated).
    pub vertex_confidence: Vec<f32>,
    /// The camera of the last frame integrated (`None` before the first).
    pub view: Option<CameraView>,
    /// The capture's up direction ([`crate::up`]): given, or from the cameras integrated and
    /// the mesh; `None` while undetermined.
    pub up: Option<UpDirection>,
    /// Whether the light seen accounts for the observed radiance, and the light inferred
    /// where it does not.
    pub light: LightReport,
    /// What the end-of-stream completion spent before this snapshot (the final snapshot
    /// of a stream; `None` for the snapshots during it).
    pub finish: Option<FinishSummary>,
    /// The mesh the estimate is defined on (shared, never copied).
    pub mesh: Arc<Mesh>,
}

/// What the completion at the end of a stream spent, in the order it spends it (the
/// pipeline's finish phase, `crate::pipeline`): initial irradiance samples of observed
/// elements the per-frame budget deferred, the BRDF offers it deferred, top-ups of the
/// glossy objects' BRDF observations, radiosity rays of unobserved elements, then
/// refinement of the irradiance where it is most uncertain. Counts only, no timing (`metrics.json` has the times), so
/// that a replay of a run's recorded decisions reproduces it.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FinishSummary {
    /// Steps done (each casts a bounded number of rays; a time-bounded finish stops between
    /// two).
    pub steps: u64,
    /// Whether it ran to the end: every deferred piece of work done (and, time-bounded, the
    /// refinement at its target or at the cache's bound). False: stopped by its time budget.
    pub complete: bool,
    /// Rays cast for initial samples (cosine and next-event) of observed elements.
    pub initial_rays: u64,
    /// Rays cast for BRDF offers the per-frame shares had deferred and for glossy objects'
    /// top-ups.
    pub brdf_rays: u64,
    /// Deferred BRDF offers made.
    #[serde(default)]
    pub offers: u64,
    /// Radiosity rays cast for unobserved elements.
    pub unobserved_rays: u64,
    /// Rays cast refining the irradiance of observed elements.
    pub refine_rays: u64,
    /// Observed elements still without their initial samples (no albedo) after it.
    pub elements_pending: u64,
    /// Glossy objects whose BRDF observations could take more top-ups after it.
    pub glossy_pending: u64,
    /// Deferred BRDF offers not made.
    #[serde(default)]
    pub offers_pending: u64,
}

#[derive(Serialize)]
struct MaterialsDoc<'a> {
    version: u64,
    frames_seen: u64,
    frames_used: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    view: Option<CameraView>,
    #[serde(skip_serializing_if = "Option::is_none")]
    up: Option<UpDirection>,
    light: &'a LightReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    finish: Option<&'a FinishSummary>,
    objects: &'a [ObjectEstimate],
}

impl MaterialSnapshot {
    /// The `materials.json` text (pretty-printed, newline-terminated). Holds no timing.
    pub fn to_json(&self) -> String {
        let doc = MaterialsDoc {
            version: self.version,
            frames_seen: self.frames_seen,
            frames_used: self.frames_used,
            view: self.view,
            up: self.up,
            light: &self.light,
            finish: self.finish.as_ref(),
            objects: &self.objects,
        };
        serde_json::to_string_pretty(&doc).expect("materials serialise") + "\n"
    }
}
