//! Shared by the `stress_*` tests: an in-memory sequence reader (frames of the shipped sample,
//! repeated, scaled, edited or moved, without files), small replay settings, and the checks
//! every stressed estimate must pass (finite, within its documented range).

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::Vec3;
use matfusion::camera::{Intrinsics, Pose};
use matfusion::frame::Frame;
use matfusion::io::load_mesh;
use matfusion::io::sequence::{open_sequence, FrameInfo, Layout, SequenceDiagnostics, SequenceReader};
use matfusion::mesh::Mesh;
use matfusion::pipeline::{FrameBudget, Pipeline, PipelineOptions, RunReport};
use matfusion::snapshot::MaterialSnapshot;

/// The shipped sample sequence.
pub fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room")
}

/// The sample's mesh.
pub fn sample_mesh() -> Mesh {
    load_mesh(&sample().join("mesh.ply")).unwrap().0
}

/// The first `n` decoded frames of the sample.
pub fn sample_frames(n: usize) -> Vec<Frame> {
    let seq = open_sequence(sample()).unwrap();
    (0..n).map(|i| seq.read_frame(i).unwrap()).collect()
}

/// Frames from memory: frame `i` is `base[plan[i].0]` with its radiance times `plan[i].1`,
/// its pose moved by `offset`, and index `i`.
pub struct MemSequence {
    root: PathBuf,
    intrinsics: Intrinsics,
    base: Vec<Frame>,
    plan: Vec<(usize, f32)>,
    offset: Vec3,
    infos: Vec<FrameInfo>,
    diag: SequenceDiagnostics,
}

impl MemSequence {
    /// A sequence over `base` in the order and with the scales of `plan`, poses moved by
    /// `offset`.
    pub fn new(base: Vec<Frame>, plan: Vec<(usize, f32)>, offset: Vec3) -> Self {
        let intrinsics = base[0].intrinsics;
        let infos = plan
            .iter()
            .enumerate()
            .map(|(i, &(b, _))| FrameInfo {
                index: i as u64,
                source_index: i as u64,
                timestamp: i as f64 / 30.0,
                pose: Ok(shift(base[b].pose, offset)),
                image_path: PathBuf::from(format!("mem/{i}")),
                depth_path: None,
            })
            .collect();
        MemSequence {
            root: PathBuf::from("mem"),
            intrinsics,
            base,
            plan,
            offset,
            infos,
            diag: SequenceDiagnostics::default(),
        }
    }

    /// `base` once each, unscaled, in place.
    pub fn plain(base: Vec<Frame>) -> Self {
        let plan = (0..base.len()).map(|i| (i, 1.0)).collect();
        Self::new(base, plan, Vec3::ZERO)
    }
}

/// `pose` moved by `offset` (same rotation).
pub fn shift(pose: Pose, offset: Vec3) -> Pose {
    if offset == Vec3::ZERO {
        return pose;
    }
    Pose::from_rotation_translation(pose.rotation(), pose.centre() + offset).unwrap()
}

impl SequenceReader for MemSequence {
    fn layout(&self) -> Layout {
        Layout::MatfusionHdr
    }
    fn root(&self) -> &Path {
        &self.root
    }
    fn len(&self) -> usize {
        self.plan.len()
    }
    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }
    fn depth_intrinsics(&self) -> Option<Intrinsics> {
        None
    }
    fn fps(&self) -> f64 {
        30.0
    }
    fn frame_info(&self, i: usize) -> Option<&FrameInfo> {
        self.infos.get(i)
    }
    fn read_frame(&self, i: usize) -> matfusion::Result<Frame> {
        let (b, scale) = self.plan[i];
        let mut f = self.base[b].clone();
        if scale != 1.0 {
            f.image.pixels.iter_mut().for_each(|p| *p *= scale);
        }
        f.index = i as u64;
        f.timestamp = i as f64 / 30.0;
        f.pose = shift(f.pose, self.offset);
        Ok(f)
    }
    fn diagnostics(&self) -> &SequenceDiagnostics {
        &self.diag
    }
}

/// Small replay settings (as `tests/pipeline.rs`): every pixel of the 128x96 frames, a
/// snapshot only at the end, two threads.
pub fn small() -> PipelineOptions {
    PipelineOptions {
        threads: Some(2),
        budget: FrameBudget {
            publish_every: 0,
            pixels: 20_000,
            irradiance_rays: 7_000,
            brdf_offers_per_object: 24,
            ..FrameBudget::full()
        },
        ..Default::default()
    }
}

/// Runs `seq` over `mesh` into a temporary folder; returns the report and the folder.
pub fn run(seq: impl SequenceReader + 'static, mesh: Mesh, opts: PipelineOptions) -> (RunReport, tempfile::TempDir) {
    let out = tempfile::tempdir().unwrap();
    let r = Pipeline::replay(Box::new(seq), mesh, out.path(), opts).run().unwrap();
    (r, out)
}

/// [`run`] for a reader already boxed (as `open_sequence` returns one).
pub fn run_boxed(seq: Box<dyn SequenceReader>, mesh: Mesh, opts: PipelineOptions) -> (RunReport, tempfile::TempDir) {
    let out = tempfile::tempdir().unwrap();
    let r = Pipeline::replay(seq, mesh, out.path(), opts).run().unwrap();
    (r, out)
}

/// Every number of a snapshot within its documented range: albedo in [0, 1], roughness and
/// specular in [0, 1], emission finite and non-negative, confidences and the observed
/// fraction in [0, 1], sigmas finite and non-negative, vertex albedo in [0, 1].
pub fn assert_bounded(s: &Arc<MaterialSnapshot>) {
    let unit = |v: f32| (0.0..=1.0).contains(&v);
    for o in &s.objects {
        if let Some(a) = o.albedo {
            assert!(a.iter().all(|&v| unit(v)), "object {}: albedo {a:?}", o.id);
        }
        if let Some(a) = o.apparent_albedo {
            assert!(a.iter().all(|&v| unit(v)), "object {}: apparent albedo {a:?}", o.id);
        }
        assert!(
            unit(o.roughness) && unit(o.specular),
            "object {}: {} {}",
            o.id,
            o.roughness,
            o.specular
        );
        if let Some(e) = o.emission {
            assert!(
                e.iter().all(|v| v.is_finite() && *v >= 0.0),
                "object {}: emission {e:?}",
                o.id
            );
        }
        let u = &o.uncertainty;
        assert!(
            unit(u.albedo_confidence) && unit(u.observed_fraction),
            "object {}: {u:?}",
            o.id
        );
        for s in [u.roughness_sigma, u.specular_sigma].into_iter().flatten() {
            assert!(s.is_finite() && s >= 0.0, "object {}: {u:?}", o.id);
        }
    }
    for a in &s.vertex_albedo {
        assert!(
            a.is_finite() && a.min_element() >= 0.0 && a.max_element() <= 1.0,
            "vertex albedo {a}"
        );
    }
}

/// Largest per-channel relative difference of the non-emitter albedos of two snapshots
/// (objects with an albedo in both), and the object it is on.
pub fn max_albedo_rel_diff(a: &MaterialSnapshot, b: &MaterialSnapshot) -> (f32, u32) {
    let mut worst = (0.0f32, 0);
    for (x, y) in a.objects.iter().zip(&b.objects) {
        assert_eq!(x.id, y.id);
        if let (Some(p), Some(q)) = (x.albedo, y.albedo) {
            for c in 0..3 {
                let d = (p[c] - q[c]).abs() / q[c].max(0.02);
                if d > worst.0 {
                    worst = (d, x.id);
                }
            }
        }
    }
    worst
}

/// The object of a snapshot.
pub fn object(s: &MaterialSnapshot, id: u32) -> &matfusion::snapshot::ObjectEstimate {
    s.objects.iter().find(|o| o.id == id).unwrap()
}
