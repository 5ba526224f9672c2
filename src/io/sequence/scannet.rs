//! ScanNet scenes as exported by its SensReader.
//!
//! ```text
//! color/{i}.jpg                   colour, 8-bit sRGB (numbered without padding)
//! depth/{i}.png                   16-bit depth, millimetres, 0 = missing (optional folder)
//! pose/{i}.txt                    4 lines of 4 numbers: camera-to-world (OpenCV axes)
//! intrinsic/intrinsic_color.txt   4x4: fx = m00, fy = m11, cx = m02, cy = m12
//! intrinsic/intrinsic_depth.txt   4x4, for the depth maps (optional)
//! ```
//! Frames are the colour images sorted numerically by `i`; timestamp `i / 30` (ScanNet is
//! 30 Hz). Poses with non-finite entries (ScanNet's rows of `-inf` / `nan` for lost
//! tracking) are dropped and counted; a missing or malformed pose file keeps the frame with
//! a [`BadPose`]. Image sizes come from the headers of the first colour and depth images.

use std::path::Path;

use super::{
    image_size, list_dir, parse_numbers, read_text, BadPose, FrameInfo, IndexedSequence, Layout, SequenceDiagnostics,
};
use crate::camera::{Intrinsics, Pose};
use crate::{Error, Result};

/// ScanNet's frame rate.
const SCANNET_FPS: f64 = 30.0;
/// ScanNet depth-map units per metre (millimetres).
const SCANNET_DEPTH_UNITS: f32 = 1000.0;

/// Reads a 4x4 intrinsic matrix file into (fx, fy, cx, cy).
fn read_intrinsic_matrix(path: &Path) -> Result<[f32; 4]> {
    let text = read_text(path)?;
    let err = |reason: String| Error::Sequence {
        path: path.to_path_buf(),
        reason,
    };
    let v = parse_numbers(&text).map_err(err)?;
    if v.len() != 16 {
        return Err(err(format!("has {} numbers, expected 16 (4x4 matrix)", v.len())));
    }
    Ok([v[0] as f32, v[5] as f32, v[2] as f32, v[6] as f32])
}

fn intrinsics_from(path: &Path, m: [f32; 4], (width, height): (u32, u32)) -> Result<Intrinsics> {
    let k = Intrinsics {
        width,
        height,
        fx: m[0],
        fy: m[1],
        cx: m[2],
        cy: m[3],
    };
    k.validate().map_err(|e| Error::Sequence {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    Ok(k)
}

/// What a pose file holds.
enum PoseFile {
    Valid(Pose),
    /// Non-finite entries: ScanNet's marker of an invalid pose.
    Invalid,
    Bad(BadPose),
}

fn read_pose_file(path: &Path) -> PoseFile {
    let bad = |reason: String| {
        PoseFile::Bad(BadPose {
            path: path.to_path_buf(),
            line: None,
            reason,
        })
    };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => return bad(format!("cannot read: {e}")),
    };
    let v = match parse_numbers(&text) {
        Ok(v) => v,
        Err(r) => return bad(r),
    };
    let Ok(m) = <[f64; 16]>::try_from(v.as_slice()) else {
        return bad(format!("has {} numbers, expected 16 (4x4 matrix)", v.len()));
    };
    if m.iter().any(|x| !x.is_finite()) {
        return PoseFile::Invalid;
    }
    match Pose::from_row_major(&m) {
        Ok(p) => PoseFile::Valid(p),
        Err(r) => bad(r.to_string()),
    }
}

/// Opens a ScanNet SensReader export in folder `path`.
pub fn open_scannet(path: impl AsRef<Path>) -> Result<IndexedSequence> {
    let root = path.as_ref();
    let color_dir = root.join("color");
    let mut ids: Vec<(u64, String)> = list_dir(&color_dir)?
        .into_iter()
        .filter_map(|name| {
            let (stem, ext) = name.split_once('.')?;
            let ext = ext.to_ascii_lowercase();
            if !matches!(ext.as_str(), "jpg" | "jpeg" | "png") {
                return None;
            }
            if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            Some((stem.parse().ok()?, name))
        })
        .collect();
    ids.sort();
    ids.dedup_by_key(|e| e.0);
    if ids.is_empty() {
        return Err(Error::Sequence {
            path: color_dir,
            reason: "no {i}.jpg colour images".into(),
        });
    }

    let kc_path = root.join("intrinsic").join("intrinsic_color.txt");
    let kc = read_intrinsic_matrix(&kc_path)?;
    let intrinsics = intrinsics_from(&kc_path, kc, image_size(&color_dir.join(&ids[0].1))?)?;

    let depth_dir = root.join("depth");
    let has_depth = depth_dir.is_dir();
    let mut diagnostics = SequenceDiagnostics::default();
    let mut frames = Vec::with_capacity(ids.len());
    for (i, name) in &ids {
        let pose = match read_pose_file(&root.join("pose").join(format!("{i}.txt"))) {
            PoseFile::Valid(p) => Ok(p),
            PoseFile::Invalid => {
                diagnostics.dropped_invalid_pose += 1;
                continue;
            }
            PoseFile::Bad(b) => {
                diagnostics.bad_poses += 1;
                Err(b)
            }
        };
        frames.push(FrameInfo {
            index: frames.len() as u64,
            source_index: *i,
            timestamp: *i as f64 / SCANNET_FPS,
            pose,
            image_path: color_dir.join(name),
            depth_path: has_depth.then(|| depth_dir.join(format!("{i}.png"))),
        });
    }
    if frames.is_empty() {
        return Err(Error::Sequence {
            path: root.join("pose"),
            reason: format!("all {} poses are invalid", ids.len()),
        });
    }

    let kd_path = root.join("intrinsic").join("intrinsic_depth.txt");
    // Depth maps have their own size; without intrinsic_depth.txt the colour intrinsics are
    // scaled to it.
    let depth_size = frames
        .iter()
        .filter_map(|f| f.depth_path.as_deref())
        .find_map(|p| image_size(p).ok());
    let depth_intrinsics = match depth_size {
        None => None,
        Some(size) if kd_path.is_file() => Some(intrinsics_from(&kd_path, read_intrinsic_matrix(&kd_path)?, size)?),
        Some((w, h)) => Some(intrinsics.scaled_to(w, h)),
    };
    Ok(IndexedSequence {
        layout: Layout::ScanNet,
        root: root.to_path_buf(),
        intrinsics,
        depth_intrinsics,
        depth_units_per_metre: SCANNET_DEPTH_UNITS,
        fps: SCANNET_FPS,
        frames,
        diagnostics,
        response: Default::default(),
    })
}
