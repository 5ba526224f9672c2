//! Held-out views and renders of an estimate from them: what the evaluation protocol and the
//! benches share.
//!
//! The targets of a sequence are either every K-th frame (then left out of the replay too,
//! [`crate::pipeline::is_held_out`]) or the sequence's own held-out views in `SEQ/holdout/`
//! (the layout `matfusion synth` and the scene zoo write). An estimate is rendered from a
//! view with the reference path tracer through [`crate::render::estimated`], each view with
//! its own random stream keyed by the caller's number for it, so a view renders the same
//! alone or in a batch.

use std::path::{Path, PathBuf};

use crate::camera::Camera;
use crate::frame::HdrImage;
use crate::io::sequence::open_sequence;
use crate::mesh::Mesh;
use crate::pipeline::is_held_out;
use crate::raycast::RayCaster;
use crate::render::estimated::EstimatedMaterials;
use crate::render::{PathTracer, RenderSettings, ShadedScene};
use crate::{Error, Result};

/// Where the held-out views of a sequence come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Holdout {
    /// Every K-th frame of the sequence itself (frames K-1, 2K-1, ...), left out of the
    /// replay.
    Every(usize),
    /// The sequence's own held-out views, `SEQ/holdout/` (nothing left out of the replay).
    Folder,
}

impl Holdout {
    /// The rule for `seq`: every K-th frame when `every` is given (and positive), else its
    /// `holdout/` folder when it has one, else `None`.
    pub fn for_sequence(seq: &Path, every: Option<usize>) -> Option<Holdout> {
        match every.filter(|&k| k > 0) {
            Some(k) => Some(Holdout::Every(k)),
            None if seq.join("holdout").is_dir() => Some(Holdout::Folder),
            None => None,
        }
    }

    /// What the replay must leave out (`PipelineOptions::holdout_every`).
    pub fn replay_every(self) -> Option<usize> {
        match self {
            Holdout::Every(k) => Some(k),
            Holdout::Folder => None,
        }
    }

    /// The sequence folder the views are read from.
    pub fn folder(self, seq: &Path) -> PathBuf {
        match self {
            Holdout::Every(_) => seq.to_path_buf(),
            Holdout::Folder => seq.join("holdout"),
        }
    }
}

/// One held-out view: its frame number in its sequence, its camera and captured image.
#[derive(Clone, Debug)]
pub struct HeldOutView {
    /// The frame's number in its sequence (the `frame%06d` of its file).
    pub number: u64,
    /// Pose and intrinsics.
    pub camera: Camera,
    /// The captured image (linear radiance).
    pub image: HdrImage,
}

/// The held-out views of `seq` under `rule`, among its first `max_frames` frames. A view
/// whose frame cannot be read is skipped with a warning naming it; no readable view at all
/// is an error naming the folder.
pub fn held_out_views(seq: &Path, rule: Holdout, max_frames: Option<usize>) -> Result<Vec<HeldOutView>> {
    let folder = rule.folder(seq);
    let reader = open_sequence(&folder)?;
    let n = max_frames.map_or(reader.len(), |m| m.min(reader.len()));
    let mut views = Vec::new();
    for i in 0..n {
        if let Holdout::Every(k) = rule {
            if !is_held_out(i, Some(k)) {
                continue;
            }
        }
        let number = reader.frame_info(i).map_or(i as u64, |f| f.source_index);
        match reader.read_frame(i) {
            Ok(f) => views.push(HeldOutView {
                number,
                camera: Camera {
                    pose: f.pose,
                    intrinsics: f.intrinsics,
                },
                image: f.image,
            }),
            Err(e) => log::warn!("held-out frame {i} skipped: {e}"),
        }
    }
    if views.is_empty() {
        return Err(Error::Sequence {
            path: folder,
            reason: "no held-out frame could be read".into(),
        });
    }
    Ok(views)
}

/// How an estimate is rendered from a view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewSettings {
    /// Paths per pixel (on average when progressive).
    pub spp: u32,
    /// Path vertices at most (1: emitters only, 2: direct light, ...).
    pub max_depth: u32,
    /// Seed of the renderer's random streams.
    pub seed: u64,
    /// More paths where the relative noise is largest (else every pixel the same number).
    pub progressive: bool,
}

/// The estimate `est` on `mesh` as the path tracer shades it (`caster` built over `mesh`).
pub fn estimate_scene<'a>(mesh: &'a Mesh, caster: &'a RayCaster, est: &'a EstimatedMaterials) -> ShadedScene<'a> {
    ShadedScene::new(mesh, caster, |id| est.material(id)).with_vertex_albedo(&est.vertex_albedo)
}

/// Renders `scene` from `camera`, with the random stream keyed by `key` (a view's number).
pub fn render_view(scene: &ShadedScene, camera: &Camera, key: u64, s: &ViewSettings) -> HdrImage {
    let tracer = PathTracer::new(scene, RenderSettings::for_view(s.spp, s.max_depth, s.seed, key));
    if s.progressive {
        tracer.render_progressive(camera).0
    } else {
        tracer.render(camera).0
    }
}
