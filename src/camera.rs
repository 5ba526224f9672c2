//! Camera poses and pinhole intrinsics, in matfusion's fixed conventions.
//!
//! A [`Pose`] maps camera coordinates to world coordinates (camera-to-world) with
//! OpenCV camera axes: x right, y down, z forward. Readers convert whatever a dataset
//! stores into this form once, at the reader; nothing downstream converts again.

use glam::{Affine3A, Mat3, Mat4, Vec3, Vec3A};
use serde::{Deserialize, Serialize};

/// Why a pose was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// An entry is NaN or infinite.
    #[error("pose has non-finite entries")]
    NotFinite,
    /// The last row of a 4x4 matrix is not (0, 0, 0, 1).
    #[error("pose last row is {0:?}, expected [0, 0, 0, 1]")]
    LastRow([f64; 4]),
    /// The rotation is not orthonormal with determinant +1 (within [`Pose::RIGID_TOLERANCE`]).
    #[error("pose rotation is not rigid (|R^T R - I| = {deviation:.2e}, det = {det:.4})")]
    NotRigid {
        /// Largest entry of `|R^T R - I|`.
        deviation: f32,
        /// The rotation's determinant.
        det: f32,
    },
    /// A quaternion of (near) zero length.
    #[error("pose quaternion has zero length")]
    ZeroQuaternion,
    /// `look_at` with the eye on the target.
    #[error("look_at: eye and target coincide")]
    EyeAtTarget,
    /// `look_at` looking along the up direction.
    #[error("look_at: view direction is parallel to up")]
    ViewAlongUp,
}

/// Why intrinsics were refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum IntrinsicsError {
    /// Zero width or height.
    #[error("image size {0}x{1} is empty")]
    EmptyImage(u32, u32),
    /// A value is NaN or infinite.
    #[error("intrinsic {0} is not finite")]
    NotFinite(&'static str),
    /// A focal length is not positive.
    #[error("focal lengths must be positive (fx = {0}, fy = {1})")]
    FocalLength(f32, f32),
}

/// A rigid camera-to-world transform with OpenCV camera axes (x right, y down, z forward).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    cam_to_world: Affine3A,
}

impl Pose {
    /// Tolerance on `R^T R - I` (max abs entry) and `det R - 1` for a rotation to be accepted.
    pub const RIGID_TOLERANCE: f32 = 1e-3;

    /// The identity pose: camera at the origin looking along world +z.
    pub const IDENTITY: Pose = Pose {
        cam_to_world: Affine3A::IDENTITY,
    };

    /// Builds a pose from a row-major 4x4 camera-to-world matrix (OpenCV axes), as stored in
    /// `traj.txt` files. Fails when an entry is not finite, the last row is not (0,0,0,1), or the
    /// rotation is not orthonormal with determinant +1 (within [`Self::RIGID_TOLERANCE`]).
    pub fn from_row_major(m: &[f64; 16]) -> Result<Self, PoseError> {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(PoseError::NotFinite);
        }
        let last = [m[12], m[13], m[14], m[15]];
        let ok_last = (last[0].abs() < 1e-6)
            && (last[1].abs() < 1e-6)
            && (last[2].abs() < 1e-6)
            && ((last[3] - 1.0).abs() < 1e-6);
        if !ok_last {
            return Err(PoseError::LastRow(last));
        }
        let rot = Mat3::from_cols(
            Vec3::new(m[0] as f32, m[4] as f32, m[8] as f32),
            Vec3::new(m[1] as f32, m[5] as f32, m[9] as f32),
            Vec3::new(m[2] as f32, m[6] as f32, m[10] as f32),
        );
        let t = Vec3::new(m[3] as f32, m[7] as f32, m[11] as f32);
        Self::from_rotation_translation(rot, t)
    }

    /// Builds a pose from a camera-to-world rotation (columns are the camera axes in world
    /// coordinates) and the camera centre in world coordinates. Checks rigidity.
    pub fn from_rotation_translation(rot: Mat3, centre: Vec3) -> Result<Self, PoseError> {
        if !rot.is_finite() || !centre.is_finite() {
            return Err(PoseError::NotFinite);
        }
        let rtr = rot.transpose() * rot;
        let dev = (rtr - Mat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0f32, |a, v| a.max(v.abs()));
        let det = rot.determinant();
        if dev > Self::RIGID_TOLERANCE || (det - 1.0).abs() > Self::RIGID_TOLERANCE {
            return Err(PoseError::NotRigid { deviation: dev, det });
        }
        Ok(Pose {
            cam_to_world: Affine3A::from_mat3_translation(rot, centre),
        })
    }

    /// Builds a pose from a unit quaternion (x, y, z, w) and a translation, camera-to-world,
    /// as TUM's `groundtruth.txt` stores them. The quaternion is normalised first; a quaternion
    /// of (near) zero length is rejected.
    pub fn from_quaternion_translation(q: [f64; 4], t: [f64; 3]) -> Result<Self, PoseError> {
        if q.iter().chain(t.iter()).any(|v| !v.is_finite()) {
            return Err(PoseError::NotFinite);
        }
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if n.is_nan() || n <= 1e-6 {
            return Err(PoseError::ZeroQuaternion);
        }
        let quat = glam::Quat::from_xyzw(
            (q[0] / n) as f32,
            (q[1] / n) as f32,
            (q[2] / n) as f32,
            (q[3] / n) as f32,
        );
        Self::from_rotation_translation(Mat3::from_quat(quat), Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32))
    }

    /// A camera at `eye` looking at `target`, with image-up as close to `world_up` as possible.
    /// OpenCV axes: camera y (down in the image) is opposite to `world_up`.
    pub fn look_at(eye: Vec3, target: Vec3, world_up: Vec3) -> Result<Self, PoseError> {
        let z = (target - eye).normalize_or_zero();
        if z == Vec3::ZERO {
            return Err(PoseError::EyeAtTarget);
        }
        let x = (-world_up).cross(z).normalize_or_zero();
        if x == Vec3::ZERO {
            return Err(PoseError::ViewAlongUp);
        }
        let y = z.cross(x);
        Self::from_rotation_translation(Mat3::from_cols(x, y, z), eye)
    }

    /// The camera-to-world transform.
    pub fn cam_to_world(&self) -> Affine3A {
        self.cam_to_world
    }

    /// The world-to-camera transform.
    pub fn world_to_cam(&self) -> Affine3A {
        self.cam_to_world.inverse()
    }

    /// The pose in a world moved by `offset` (the camera centre moved, the rotation kept):
    /// what the pose is in coordinates whose origin is at `-offset`.
    pub fn translated(&self, offset: Vec3) -> Pose {
        let mut m = self.cam_to_world;
        m.translation += Vec3A::from(offset);
        Pose { cam_to_world: m }
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> Vec3 {
        self.cam_to_world.translation.into()
    }

    /// The camera-to-world rotation.
    pub fn rotation(&self) -> Mat3 {
        self.cam_to_world.matrix3.into()
    }

    /// The row-major 4x4 camera-to-world matrix, as written to `traj.txt`.
    pub fn to_row_major(&self) -> [f64; 16] {
        let m = Mat4::from(self.cam_to_world).transpose().to_cols_array();
        let mut out = [0.0f64; 16];
        for (o, v) in out.iter_mut().zip(m.iter()) {
            *o = *v as f64;
        }
        out
    }

    /// Transforms a direction from camera to world coordinates.
    pub fn dir_to_world(&self, d_cam: Vec3) -> Vec3 {
        self.cam_to_world.transform_vector3(d_cam)
    }
}

/// Pinhole intrinsics in pixels. Pixel centres sit at integer coordinates, so a centred
/// principal point of a W-pixel-wide image is `cx = (W - 1) / 2`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels (pixel centres at integers).
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

impl Intrinsics {
    /// Checks that the values describe a usable camera.
    pub fn validate(&self) -> Result<(), IntrinsicsError> {
        if self.width == 0 || self.height == 0 {
            return Err(IntrinsicsError::EmptyImage(self.width, self.height));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(IntrinsicsError::NotFinite(name));
            }
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(IntrinsicsError::FocalLength(self.fx, self.fy));
        }
        Ok(())
    }

    /// Intrinsics of a centred pinhole with the given horizontal field of view in degrees.
    pub fn from_fov_x(width: u32, height: u32, fov_x_deg: f32) -> Self {
        let fx = 0.5 * width as f32 / (0.5 * fov_x_deg.to_radians()).tan();
        Intrinsics {
            width,
            height,
            fx,
            fy: fx,
            cx: (width as f32 - 1.0) * 0.5,
            cy: (height as f32 - 1.0) * 0.5,
        }
    }

    /// The intrinsics scaled to another image size (e.g. a depth map at a different
    /// resolution). Pixel-centre convention preserved.
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Intrinsics {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
        }
    }

    /// The (unnormalised) camera-space direction through pixel coordinates (u, v):
    /// `((u - cx) / fx, (v - cy) / fy, 1)`.
    #[inline]
    pub fn ray_cam_unnormalised(&self, u: f32, v: f32) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Projects a camera-space point to pixel coordinates; `None` behind the camera.
    #[inline]
    pub fn project_cam(&self, p: Vec3) -> Option<(f32, f32)> {
        if p.z <= 0.0 {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }
}

/// A camera: where it is and how it images.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Camera-to-world pose.
    pub pose: Pose,
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
}

impl Camera {
    /// The normalised world-space ray direction through pixel (u, v) and the ray origin.
    #[inline]
    pub fn ray(&self, u: f32, v: f32) -> (Vec3, Vec3) {
        let d = self
            .pose
            .dir_to_world(self.intrinsics.ray_cam_unnormalised(u, v))
            .normalize();
        (self.pose.centre(), d)
    }

    /// Projects a world point to pixel coordinates; `None` behind the camera.
    pub fn project(&self, p_world: Vec3) -> Option<(f32, f32)> {
        let p = self.pose.world_to_cam().transform_point3a(Vec3A::from(p_world));
        self.intrinsics.project_cam(p.into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_ray_and_projection_round_trip() {
        let pose = Pose::look_at(Vec3::new(1.0, 2.0, 3.0), Vec3::new(0.0, 0.0, 0.0), Vec3::Z).unwrap();
        let cam = Camera {
            pose,
            intrinsics: Intrinsics::from_fov_x(64, 48, 70.0),
        };
        let (o, d) = cam.ray(10.0, 40.0);
        let p = o + d * 2.5;
        let (u, v) = cam.project(p).unwrap();
        assert!((u - 10.0).abs() < 1e-3 && (v - 40.0).abs() < 1e-3, "{u} {v}");
    }

    #[test]
    fn opencv_axes_in_look_at() {
        // Looking along +x with z up: image right is world -y, image down is world -z.
        let pose = Pose::look_at(Vec3::ZERO, Vec3::X, Vec3::Z).unwrap();
        let r = pose.rotation();
        assert!((r.x_axis - Vec3::NEG_Y).length() < 1e-6);
        assert!((r.y_axis - Vec3::NEG_Z).length() < 1e-6);
        assert!((r.z_axis - Vec3::X).length() < 1e-6);
    }

    #[test]
    fn rejects_non_rigid_and_nan() {
        let mut m = [
            1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ];
        assert!(Pose::from_row_major(&m).is_ok());
        m[0] = 2.0;
        assert!(Pose::from_row_major(&m).is_err());
        m[0] = f64::NAN;
        assert!(Pose::from_row_major(&m).is_err());
    }

    #[test]
    fn row_major_round_trip() {
        let pose = Pose::look_at(Vec3::new(0.5, -1.0, 1.5), Vec3::new(2.0, 0.0, 1.0), Vec3::Z).unwrap();
        let back = Pose::from_row_major(&pose.to_row_major()).unwrap();
        assert!(back.cam_to_world().abs_diff_eq(pose.cam_to_world(), 1e-6));
    }
}
