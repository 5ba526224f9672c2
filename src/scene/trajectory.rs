//! The cameras of a trajectory: poses interpolated along its keyframes.

use glam::Vec3;

use super::{v3, TrajectoryDesc};
use crate::camera::{Camera, Intrinsics, Pose};

/// Why a trajectory has no cameras.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// Frames are asked for but no keyframe is given.
    #[error("no keyframes")]
    NoKeyframes,
    /// Pose `index` cannot look at its target (eye on the target, or looking along `up`).
    #[error("pose {index}: {reason}")]
    Pose {
        /// The frame's index.
        index: usize,
        /// [`Pose::look_at`]'s reason.
        reason: crate::camera::PoseError,
    },
}

/// Poses along a trajectory: `frames` poses, keyframes interpolated linearly in eye and
/// target by the arc length of the eye path (equal arc-length steps; with zero path
/// length, by keyframe index).
pub fn cameras(t: &TrajectoryDesc, intrinsics: Intrinsics) -> Result<Vec<Camera>, TrajectoryError> {
    if t.frames == 0 {
        return Ok(Vec::new());
    }
    if t.keyframes.is_empty() {
        return Err(TrajectoryError::NoKeyframes);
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
        let pose = Pose::look_at(eye, target, up).map_err(|reason| TrajectoryError::Pose { index: i, reason })?;
        out.push(Camera { pose, intrinsics });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::super::KeyframeDesc;
    use super::*;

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
