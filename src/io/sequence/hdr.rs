//! matfusion's HDR sequence layout and NICE-SLAM's rendered Replica sequences.
//!
//! ```text
//! SEQ/cam_params.json        {"camera": {"w","h","fx","fy","cx","cy","scale"}, "fps"?}
//!                            (NICE-SLAM Replica: one level up, SEQ/../cam_params.json)
//! SEQ/traj.txt               one line per frame: 16 numbers, row-major camera-to-world
//! SEQ/results/frame%06d.exr  (or .png / .jpg / .jpeg)
//! SEQ/results/depth%06d.png  optional; metres = value / scale
//! ```
//! Frames are the lines of `traj.txt` (trailing blank lines ignored); line `k` (0-based) is
//! frame `k` with image `frame{k:06}.*` and timestamp `k / fps`. Files in `results/` beyond the
//! last line are ignored and counted.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::{
    list_dir, pose_from_16, read_cam_params, read_text, BadPose, FrameInfo, IndexedSequence, Layout,
    SequenceDiagnostics, DEFAULT_FPS,
};
use crate::{Error, Result};

/// Frame-image extensions in order of preference when several exist for one frame.
const FRAME_EXTS: [&str; 4] = ["exr", "png", "jpg", "jpeg"];

/// Splits `frame000012.exr` into (12, "exr") for `prefix` = "frame".
fn numbered(name: &str, prefix: &str) -> Option<(u64, String)> {
    let rest = name.strip_prefix(prefix)?;
    let (num, ext) = rest.split_once('.')?;
    if num.is_empty() || !num.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((num.parse().ok()?, ext.to_ascii_lowercase()))
}

/// Opens a matfusion HDR sequence or a NICE-SLAM Replica sequence in folder `path`
/// (`cam_params.json` is looked for in `path`, then in its parent).
pub fn open_hdr_layout(path: impl AsRef<Path>) -> Result<IndexedSequence> {
    let root = path.as_ref();
    let (cam_path, layout) = find_cam_params(root)?;
    let cam = read_cam_params(&cam_path)?;
    let fps = cam.fps.unwrap_or(DEFAULT_FPS);

    let traj_path = root.join("traj.txt");
    let traj = read_text(&traj_path)?;
    let lines: Vec<&str> = traj.trim_end().lines().collect();
    if traj.trim().is_empty() {
        return Err(Error::Sequence {
            path: traj_path,
            reason: "no poses (empty file)".into(),
        });
    }

    let results = root.join("results");
    let (frame_files, depth_files) = scan_results(&results)?;
    // A frame whose file is missing is named with the extension of its nearest earlier frame
    // (else the nearest later one, else the layout's usual one); reading it then fails.
    let fallback_ext = if layout == Layout::NiceSlamReplica {
        "jpg"
    } else {
        "exr"
    }
    .to_string();
    let ext_for_missing = |k: u64| -> String {
        frame_files
            .range(..k)
            .next_back()
            .or_else(|| frame_files.range(k..).next())
            .map(|(_, e)| e.clone())
            .unwrap_or_else(|| fallback_ext.clone())
    };
    if !depth_files.is_empty() && cam.scale.is_none() {
        return Err(Error::Sequence {
            path: cam_path,
            reason: "field camera.scale (depth units per metre) is missing but results/ holds \
                     depth maps"
                .into(),
        });
    }

    let mut diagnostics = SequenceDiagnostics::default();
    let mut frames = Vec::with_capacity(lines.len());
    for (k, line) in lines.iter().enumerate() {
        let pose = pose_from_16(line).map_err(|reason| BadPose {
            path: traj_path.clone(),
            line: Some(k + 1),
            reason,
        });
        if pose.is_err() {
            diagnostics.bad_poses += 1;
        }
        let kk = k as u64;
        let ext = frame_files.get(&kk).cloned().unwrap_or_else(|| ext_for_missing(kk));
        frames.push(FrameInfo {
            index: kk,
            source_index: kk,
            timestamp: kk as f64 / fps,
            pose,
            image_path: results.join(format!("frame{k:06}.{ext}")),
            depth_path: depth_files
                .contains(&kk)
                .then(|| results.join(format!("depth{k:06}.png"))),
        });
    }
    diagnostics.unused_frame_files = frame_files.range(lines.len() as u64..).count();
    warn_diagnostics(&diagnostics, &results, &traj_path);
    Ok(IndexedSequence {
        layout,
        root: root.to_path_buf(),
        intrinsics: cam.intrinsics,
        depth_intrinsics: None,
        depth_units_per_metre: cam.scale.unwrap_or(1.0),
        fps,
        frames,
        diagnostics,
        response: Default::default(),
    })
}

/// The `cam_params.json` of the sequence in `root`, and the layout its place tells: in the
/// folder (matfusion's layout) or one level up (NICE-SLAM's Replica).
fn find_cam_params(root: &Path) -> Result<(PathBuf, Layout)> {
    if root.join("cam_params.json").is_file() {
        Ok((root.join("cam_params.json"), Layout::MatfusionHdr))
    } else if root.join("..").join("cam_params.json").is_file() {
        Ok((root.join("..").join("cam_params.json"), Layout::NiceSlamReplica))
    } else {
        Err(Error::Sequence {
            path: root.to_path_buf(),
            reason: "no cam_params.json in the folder or one level up".into(),
        })
    }
}

/// The numbered files of `results/`: per frame number, the extension of its image (the
/// most preferred of [`FRAME_EXTS`] when there are several), and the frame numbers with a
/// depth PNG.
fn scan_results(results: &Path) -> Result<(BTreeMap<u64, String>, BTreeSet<u64>)> {
    let mut frame_files: BTreeMap<u64, String> = BTreeMap::new();
    let mut depth_files: BTreeSet<u64> = BTreeSet::new();
    for name in list_dir(results)? {
        if let Some((k, ext)) = numbered(&name, "frame") {
            let Some(rank) = FRAME_EXTS.iter().position(|e| *e == ext) else {
                continue;
            };
            let better = frame_files
                .get(&k)
                .is_none_or(|old| FRAME_EXTS.iter().position(|e| e == old).unwrap_or(9) > rank);
            if better {
                frame_files.insert(k, ext);
            }
        } else if let Some((k, ext)) = numbered(&name, "depth") {
            if ext == "png" {
                depth_files.insert(k);
            }
        }
    }
    Ok((frame_files, depth_files))
}

/// Logs what opening the sequence had to ignore.
fn warn_diagnostics(diagnostics: &SequenceDiagnostics, results: &Path, traj_path: &Path) {
    if diagnostics.unused_frame_files > 0 {
        log::warn!(
            "{}: {} frame images have no traj.txt line and are ignored",
            results.display(),
            diagnostics.unused_frame_files
        );
    }
    if diagnostics.bad_poses > 0 {
        log::warn!("{}: {} bad pose lines", traj_path.display(), diagnostics.bad_poses);
    }
}
