//! TUM RGB-D sequences.
//!
//! ```text
//! rgb.txt           # comments; lines "timestamp filename" (filename relative to the folder)
//! depth.txt         same; 16-bit PNG, 5000 units per metre, 0 = missing   (optional here)
//! groundtruth.txt   lines "timestamp tx ty tz qx qy qz qw", camera-to-world
//! cam_params.json   optional, not part of TUM: overrides intrinsics ("camera"), depth
//!                   scale ("camera.scale") and fps, in the matfusion format
//! ```
//! Each rgb frame is associated with a depth map and a pose as TUM's `associate.py` does:
//! all pairs closer than [`TUM_ASSOCIATION_TOLERANCE_S`] are taken greedily, closest first,
//! each entry used at most once. Rgb frames with no pose are dropped (counted); rgb frames
//! with no depth are kept without depth (counted).
//!
//! Intrinsics: TUM folders hold none; the published defaults of freiburg1/2/3 are chosen by
//! the folder name, else 525, 525, 319.5, 239.5 ([`tum_default_intrinsics`]). They are for
//! 640x480; when the first colour image has another size (a downscaled copy), they are
//! scaled to it with [`Intrinsics::scaled_to`].

use std::path::{Path, PathBuf};

use super::{
    image_size, read_cam_params, read_text, BadPose, FrameInfo, IndexedSequence, Layout, SequenceDiagnostics,
    DEFAULT_FPS,
};
use crate::camera::{Intrinsics, Pose};
use crate::{Error, Result};

/// Largest timestamp difference (seconds, exclusive) at which TUM streams are associated.
pub const TUM_ASSOCIATION_TOLERANCE_S: f64 = 0.02;

/// TUM depth-map units per metre.
const TUM_DEPTH_UNITS: f32 = 5000.0;

/// The default 640x480 intrinsics of a TUM RGB-D folder, by name: `freiburg1`, `freiburg2`,
/// `freiburg3` (fx, fy, cx, cy = 517.3, 516.5, 318.6, 255.3 / 520.9, 521.0, 325.1, 249.7 /
/// 535.4, 539.2, 320.1, 247.6), else 525, 525, 319.5, 239.5.
pub fn tum_default_intrinsics(folder_name: &str) -> Intrinsics {
    let (fx, fy, cx, cy) = if folder_name.contains("freiburg1") {
        (517.3, 516.5, 318.6, 255.3)
    } else if folder_name.contains("freiburg2") {
        (520.9, 521.0, 325.1, 249.7)
    } else if folder_name.contains("freiburg3") {
        (535.4, 539.2, 320.1, 247.6)
    } else {
        (525.0, 525.0, 319.5, 239.5)
    };
    Intrinsics {
        width: 640,
        height: 480,
        fx,
        fy,
        cx,
        cy,
    }
}

/// Meaningful lines of a TUM list file: (1-based line number, trimmed text).
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

/// Parses a `timestamp filename` list (rgb.txt, depth.txt).
fn read_list(path: &Path) -> Result<Vec<(f64, String)>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (n, line) in content_lines(&text) {
        let mut tok = line.split_whitespace();
        let (Some(t), Some(f)) = (tok.next(), tok.next()) else {
            return Err(Error::Sequence {
                path: path.to_path_buf(),
                reason: format!("line {n}: expected 'timestamp filename', found '{line}'"),
            });
        };
        let t = parse_timestamp(path, n, t)?;
        out.push((t, f.to_string()));
    }
    Ok(out)
}

/// A finite timestamp from line `n` of `path`, or an error naming both.
fn parse_timestamp(path: &Path, n: usize, t: &str) -> Result<f64> {
    t.parse::<f64>()
        .ok()
        .filter(|t| t.is_finite())
        .ok_or_else(|| Error::Sequence {
            path: path.to_path_buf(),
            reason: format!("line {n}: timestamp '{t}' is not a number"),
        })
}

/// Parses groundtruth.txt: (timestamp, pose or why not). A line whose timestamp cannot be
/// read is an error (it cannot be associated); other faults make a [`BadPose`].
fn read_groundtruth(path: &Path) -> Result<Vec<(f64, std::result::Result<Pose, BadPose>)>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (n, line) in content_lines(&text) {
        let mut tok = line.split_whitespace();
        let t = parse_timestamp(path, n, tok.next().unwrap_or_default())?;
        let rest: Vec<&str> = tok.collect();
        let pose = super::parse_numbers(&rest.join(" "))
            .and_then(|v| {
                if v.len() != 7 {
                    return Err(format!(
                        "has {} numbers after the timestamp, expected 7 (tx ty tz qx qy qz qw)",
                        v.len()
                    ));
                }
                Pose::from_quaternion_translation([v[3], v[4], v[5], v[6]], [v[0], v[1], v[2]])
                    .map_err(|e| e.to_string())
            })
            .map_err(|reason| BadPose {
                path: path.to_path_buf(),
                line: Some(n),
                reason,
            });
        out.push((t, pose));
    }
    Ok(out)
}

/// TUM's `associate.py` matching: for each entry of `a`, the index of its partner in `b`,
/// if any. Pairs with `|a - b| < tol` are taken greedily in order of increasing difference,
/// each entry at most once.
pub(crate) fn associate(a: &[f64], b: &[f64], tol: f64) -> Vec<Option<usize>> {
    let mut order: Vec<usize> = (0..b.len()).collect();
    order.sort_by(|&i, &j| b[i].total_cmp(&b[j]));
    let sorted: Vec<f64> = order.iter().map(|&i| b[i]).collect();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, &t) in a.iter().enumerate() {
        let start = sorted.partition_point(|&s| s <= t - tol);
        for (k, &s) in sorted.iter().enumerate().skip(start) {
            if s >= t + tol {
                break;
            }
            let d = (t - s).abs();
            if d < tol {
                pairs.push((d, i, order[k]));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut out = vec![None; a.len()];
    let mut used = vec![false; b.len()];
    for (_, i, j) in pairs {
        if out[i].is_none() && !used[j] {
            out[i] = Some(j);
            used[j] = true;
        }
    }
    out
}

/// Opens a TUM RGB-D sequence in folder `path`.
pub fn open_tum(path: impl AsRef<Path>) -> Result<IndexedSequence> {
    let root = path.as_ref();
    let rgb_path = root.join("rgb.txt");
    let rgb = read_list(&rgb_path)?;
    let depth_list = root.join("depth.txt");
    let depth = if depth_list.is_file() {
        read_list(&depth_list)?
    } else {
        Vec::new()
    };
    let gt_path = root.join("groundtruth.txt");
    let gt = read_groundtruth(&gt_path)?;

    let rgb_t: Vec<f64> = rgb.iter().map(|e| e.0).collect();
    let depth_t: Vec<f64> = depth.iter().map(|e| e.0).collect();
    let gt_t: Vec<f64> = gt.iter().map(|e| e.0).collect();
    let to_depth = associate(&rgb_t, &depth_t, TUM_ASSOCIATION_TOLERANCE_S);
    let to_pose = associate(&rgb_t, &gt_t, TUM_ASSOCIATION_TOLERANCE_S);

    let mut diagnostics = SequenceDiagnostics::default();
    let mut frames: Vec<FrameInfo> = Vec::with_capacity(rgb.len());
    for (k, (t, file)) in rgb.iter().enumerate() {
        let Some(p) = to_pose[k] else {
            diagnostics.dropped_without_pose += 1;
            continue;
        };
        let pose = gt[p].1.clone();
        if pose.is_err() {
            diagnostics.bad_poses += 1;
        }
        let depth_path: Option<PathBuf> = to_depth[k].map(|d| root.join(&depth[d].1));
        if depth_path.is_none() {
            diagnostics.without_depth += 1;
        }
        frames.push(FrameInfo {
            index: frames.len() as u64,
            source_index: k as u64,
            timestamp: *t,
            pose,
            image_path: root.join(file),
            depth_path,
        });
    }
    if frames.is_empty() {
        return Err(Error::Sequence {
            path: rgb_path,
            reason: format!(
                "no rgb frame has a ground-truth pose within {TUM_ASSOCIATION_TOLERANCE_S} s \
                 ({} rgb entries, {} poses)",
                rgb.len(),
                gt.len()
            ),
        });
    }
    if diagnostics.dropped_without_pose > 0 {
        log::info!(
            "{}: {} rgb frames without a pose within {} s dropped",
            root.display(),
            diagnostics.dropped_without_pose,
            TUM_ASSOCIATION_TOLERANCE_S
        );
    }

    let cam_path = root.join("cam_params.json");
    let cam = if cam_path.is_file() {
        Some(read_cam_params(&cam_path)?)
    } else {
        None
    };
    let intrinsics = match &cam {
        Some(c) => c.intrinsics,
        None => default_intrinsics(root, &frames[0].image_path),
    };
    let fps = cam
        .as_ref()
        .and_then(|c| c.fps)
        .unwrap_or_else(|| fps_from_timestamps(&frames));
    let depth_units_per_metre = cam.as_ref().and_then(|c| c.scale).unwrap_or(TUM_DEPTH_UNITS);
    Ok(IndexedSequence {
        layout: Layout::Tum,
        root: root.to_path_buf(),
        intrinsics,
        depth_intrinsics: None,
        depth_units_per_metre,
        fps,
        frames,
        diagnostics,
        response: Default::default(),
    })
}

/// The TUM default intrinsics of the folder `root` ([`tum_default_intrinsics`], by its
/// name), scaled to the size of `first_image` when that is not 640x480.
fn default_intrinsics(root: &Path, first_image: &Path) -> Intrinsics {
    let name = std::fs::canonicalize(root)
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| root.to_string_lossy().into_owned());
    let k = tum_default_intrinsics(&name);
    match image_size(first_image) {
        Ok((w, h)) if (w, h) != (k.width, k.height) => {
            log::warn!(
                "{}: images are {w}x{h}, not 640x480: TUM default intrinsics scaled",
                root.display()
            );
            k.scaled_to(w, h)
        }
        _ => k,
    }
}

/// 1 / median of the positive differences of consecutive timestamps; [`DEFAULT_FPS`] when
/// there are none.
fn fps_from_timestamps(frames: &[FrameInfo]) -> f64 {
    let mut d: Vec<f64> = frames
        .windows(2)
        .map(|w| w[1].timestamp - w[0].timestamp)
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return DEFAULT_FPS;
    }
    d.sort_by(f64::total_cmp);
    1.0 / d[d.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn associate_is_greedy_closest_first_and_one_to_one() {
        // a[0] and a[1] are both nearest to b[0]; a[1] is closer so it wins, a[0] takes b[1].
        let a = [1.000, 1.004];
        let b = [1.003, 0.990, 1.5];
        assert_eq!(associate(&a, &b, 0.02), vec![Some(1), Some(0)]);
        // Nothing within tolerance (strictly less than).
        assert_eq!(associate(&[2.0], &[2.02, 1.97], 0.02), vec![None]);
        assert_eq!(associate(&[], &b, 0.02), Vec::<Option<usize>>::new());
        assert_eq!(associate(&a, &[], 0.02), vec![None, None]);
    }
}
