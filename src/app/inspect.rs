//! `matfusion inspect`: what a sequence folder holds, as the readers see it.

use std::path::Path;
use std::time::Instant;

use glam::Vec3;

use crate::camera::Intrinsics;
use crate::io::ply::read_ply;
use crate::io::sequence::{open_sequence, Layout, SequenceDiagnostics};
use crate::Result;

/// One of the first frames, decoded.
#[derive(Clone, Debug)]
pub struct FrameSummary {
    /// Index in the sequence.
    pub index: usize,
    /// The frame's timestamp, or why it could not be decoded.
    pub decoded: std::result::Result<DecodedFrame, String>,
}

/// What a decoded frame holds.
#[derive(Clone, Debug)]
pub struct DecodedFrame {
    /// Timestamp, seconds.
    pub timestamp: f64,
    /// Mean linear radiance.
    pub mean_radiance: crate::Rgb,
    /// Pixels flagged clipped, invalid or not decoded.
    pub flagged_pixels: usize,
    /// Whether it has a depth map.
    pub depth: bool,
    /// Decoding time, milliseconds.
    pub decode_ms: f64,
}

/// What [`inspect`] found.
#[derive(Clone, Debug)]
pub struct SequenceSummary {
    /// The layout recognised.
    pub layout: Layout,
    /// Frames.
    pub frames: usize,
    /// Frame rate.
    pub fps: f64,
    /// Intrinsics of the colour frames.
    pub intrinsics: Intrinsics,
    /// What the reader counted while indexing.
    pub diagnostics: SequenceDiagnostics,
    /// Bounding box of the camera centres (min, max), metres; infinite when no pose is usable.
    pub centres: (Vec3, Vec3),
    /// The first three frames, decoded.
    pub first_frames: Vec<FrameSummary>,
    /// `SEQ/mesh.ply`'s triangles and objects, when it exists.
    pub mesh: Option<(usize, usize)>,
    /// The relative pixel noise of the first frames ([`crate::eval::noise`]), when they have
    /// depth maps of their own size.
    pub pixel_noise: Option<f64>,
}

/// Describes the sequence in `seq`: layout, frames, intrinsics, poses, the first frames.
pub fn inspect(seq: &Path) -> Result<SequenceSummary> {
    let reader = open_sequence(seq)?;
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for i in 0..reader.len() {
        if let Some(Ok(p)) = reader.frame_info(i).map(|f| f.pose.as_ref()) {
            lo = lo.min(p.centre());
            hi = hi.max(p.centre());
        }
    }
    let mut residuals = Vec::new();
    let first_frames = (0..reader.len().min(3))
        .map(|i| {
            let t = Instant::now();
            let decoded = reader
                .read_frame(i)
                .inspect(|f| {
                    if let Some(d) = &f.depth {
                        residuals.extend(crate::eval::noise::smooth_residuals(
                            &f.image,
                            d,
                            crate::eval::noise::MIN_LUMINANCE,
                        ));
                    }
                })
                .map(|f| DecodedFrame {
                    timestamp: f.timestamp,
                    mean_radiance: f.image.mean(),
                    flagged_pixels: f.image.flags.iter().filter(|&&x| x != 0).count(),
                    depth: f.depth.is_some(),
                    decode_ms: t.elapsed().as_secs_f64() * 1e3,
                })
                .map_err(|e| e.to_string());
            FrameSummary { index: i, decoded }
        })
        .collect();
    let mesh_path = seq.join("mesh.ply");
    let mesh = if mesh_path.exists() {
        let m = read_ply(&mesh_path)?;
        Some((m.num_triangles(), m.object_ids().len()))
    } else {
        None
    };
    Ok(SequenceSummary {
        layout: reader.layout(),
        frames: reader.len(),
        fps: reader.fps(),
        intrinsics: reader.intrinsics(),
        diagnostics: reader.diagnostics().clone(),
        centres: (lo, hi),
        first_frames,
        mesh,
        pixel_noise: crate::eval::noise::relative_noise(&mut residuals),
    })
}
