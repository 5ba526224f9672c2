//! Which way is up in a capture's world coordinates, for the exports that need it (glTF is
//! `+Y` up; a Mitsuba sensor without a pose needs an up vector).
//!
//! **From the cameras.** Hand-held and SLAM cameras are held upright on average: little roll,
//! so the image's x axis (right) is close to horizontal whatever the pitch. The up direction
//! is then the one most nearly perpendicular to every camera's right vector: the eigenvector
//! of least eigenvalue of `sum r r^T` ([`CameraUpSum`] accumulates it, with the unit image-up
//! vectors `-y` and the camera centres), signed towards the mean image-up. The image-up
//! vectors alone would lean towards where the walk looks when it looks down at a table
//! (a 10-frame look at the floor: 12 degrees off); the right vectors do not. When the walk
//! never turns (every right vector parallel, the middle eigenvalue below
//! [`MIN_YAW_SPREAD`]), the right vectors leave one direction free and the mean image-up,
//! with its component along the right vector removed, is used. The length of the mean
//! image-up ([`UpDirection::camera_agreement`], 1 when every camera is equally upright)
//! says whether the cameras agree at all: below [`MIN_CAMERA_AGREEMENT`] (cameras rolled
//! or flipped in every direction) the direction is left undetermined.
//!
//! **Confirmed by the floor.** The horizontal surfaces below the cameras (faces within
//! [`MAX_FLOOR_TILT_DEG`] of the cameras' up whose centroids lie below the cameras' mean
//! height: the floor, table tops) give an area-weighted mean normal. When there are any, it
//! is the direction used (a mesh's floor is flatter than a walk is upright) and its angle to
//! the cameras' mean is reported ([`UpDirection::floor_tilt_deg`]).
//!
//! **Snapped to an axis.** A direction within [`SNAP_DEG`] of a coordinate axis is taken as
//! that axis exactly (most captures are gravity-aligned along one), so that the exports'
//! rotations are exact quarter turns. [`UpDirection::given`] records an axis the user named
//! (`--up`), with what the cameras said beside it.
//!
//! No IO and no threads: the pipeline accumulates, the exporters read the result.

use std::fmt;
use std::str::FromStr;

use glam::{DMat3, DVec3, Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::camera::Pose;
use crate::mesh::Mesh;

/// Below this length of the cameras' mean unit up vector the up direction is undetermined.
pub const MIN_CAMERA_AGREEMENT: f64 = 0.5;
/// The middle eigenvalue of the mean `r r^T` of the cameras' right vectors below which the
/// walk counts as never turning (about 13 degrees of yaw spread).
pub const MIN_YAW_SPREAD: f64 = 0.05;
/// Faces within this angle of the cameras' up count as horizontal (floor, table tops).
pub const MAX_FLOOR_TILT_DEG: f64 = 20.0;
/// A direction within this angle of a coordinate axis is snapped to it.
pub const SNAP_DEG: f64 = 5.0;

/// A signed coordinate axis of the capture's world, written `+x`, `-x`, `+y`, `-y`, `+z`,
/// `-z`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SignedAxis {
    /// `+x`
    PosX,
    /// `-x`
    NegX,
    /// `+y`
    PosY,
    /// `-y`
    NegY,
    /// `+z`
    PosZ,
    /// `-z`
    NegZ,
}

impl SignedAxis {
    /// All six, in the order written above.
    pub const ALL: [SignedAxis; 6] = [
        SignedAxis::PosX,
        SignedAxis::NegX,
        SignedAxis::PosY,
        SignedAxis::NegY,
        SignedAxis::PosZ,
        SignedAxis::NegZ,
    ];

    /// The unit vector of the axis.
    pub fn vector(self) -> Vec3 {
        match self {
            SignedAxis::PosX => Vec3::X,
            SignedAxis::NegX => Vec3::NEG_X,
            SignedAxis::PosY => Vec3::Y,
            SignedAxis::NegY => Vec3::NEG_Y,
            SignedAxis::PosZ => Vec3::Z,
            SignedAxis::NegZ => Vec3::NEG_Z,
        }
    }

    /// The axis within `max_deg` of the unit vector `d`, if any.
    pub fn nearest_within(d: Vec3, max_deg: f64) -> Option<SignedAxis> {
        let cos = max_deg.to_radians().cos();
        SignedAxis::ALL
            .into_iter()
            .find(|a| f64::from(a.vector().dot(d)) >= cos)
    }
}

impl fmt::Display for SignedAxis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SignedAxis::PosX => "+x",
            SignedAxis::NegX => "-x",
            SignedAxis::PosY => "+y",
            SignedAxis::NegY => "-y",
            SignedAxis::PosZ => "+z",
            SignedAxis::NegZ => "-z",
        })
    }
}

impl FromStr for SignedAxis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim().to_ascii_lowercase();
        let t = t.strip_prefix('+').unwrap_or(&t);
        Ok(match t {
            "x" => SignedAxis::PosX,
            "-x" => SignedAxis::NegX,
            "y" => SignedAxis::PosY,
            "-y" => SignedAxis::NegY,
            "z" => SignedAxis::PosZ,
            "-z" => SignedAxis::NegZ,
            _ => return Err(format!("`{s}` is not an axis: one of +x, -x, +y, -y, +z, -z")),
        })
    }
}

impl Serialize for SignedAxis {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for SignedAxis {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Running sums over the cameras of the frames integrated: their unit up vectors (image up,
/// world coordinates) and their centres. Sums in `f64`, added in frame order, so the result
/// is the same whatever the thread timing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CameraUpSum {
    up: DVec3,
    centre: DVec3,
    /// `sum r r^T` of the unit right vectors, as columns.
    right: [DVec3; 3],
    cameras: u64,
}

impl CameraUpSum {
    /// Adds one camera.
    pub fn add(&mut self, pose: &Pose) {
        let up = -pose.dir_to_world(Vec3::Y);
        let right = pose.dir_to_world(Vec3::X).as_dvec3().normalize_or_zero();
        if !up.is_finite() || !right.is_finite() || !pose.centre().is_finite() {
            return;
        }
        self.up += up.normalize_or_zero().as_dvec3();
        for (c, col) in self.right.iter_mut().enumerate() {
            *col += right * right[c];
        }
        self.centre += pose.centre().as_dvec3();
        self.cameras += 1;
    }

    /// Cameras added.
    pub fn cameras(&self) -> u64 {
        self.cameras
    }

    /// The mean unit up vector (its length is the agreement) and the mean centre.
    fn means(&self) -> Option<(DVec3, DVec3)> {
        (self.cameras > 0).then(|| {
            let n = self.cameras as f64;
            (self.up / n, self.centre / n)
        })
    }

    /// The cameras' up direction (module docs): unit, signed towards the mean image-up.
    fn direction(&self) -> Option<DVec3> {
        let (mean_up, _) = self.means()?;
        let n = self.cameras as f64;
        let m = DMat3::from_cols(self.right[0] / n, self.right[1] / n, self.right[2] / n);
        let (values, vectors) = symmetric_eigen(m);
        let d = if values[1] >= MIN_YAW_SPREAD {
            vectors[0]
        } else {
            let r = vectors[2];
            mean_up - r * mean_up.dot(r)
        };
        let d = d.normalize_or_zero();
        let d = if d.dot(mean_up) < 0.0 { -d } else { d };
        (d != DVec3::ZERO && d.is_finite()).then_some(d)
    }
}

/// Eigenvalues (ascending) and unit eigenvectors of a symmetric 3 x 3 matrix, by cyclic
/// Jacobi rotations.
fn symmetric_eigen(m: DMat3) -> ([f64; 3], [DVec3; 3]) {
    let mut a = m.to_cols_array_2d();
    let mut v = DMat3::IDENTITY.to_cols_array_2d();
    for _ in 0..32 {
        let off = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
        if off < 1e-30 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * rp[k] - s * rq[k];
                a[q][k] = s * rp[k] + c * rq[k];
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    // Columns of `v` (as stored: v[col][row]) are the eigenvectors.
    let vm = DMat3::from_cols_array_2d(&v).transpose();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let values = order.map(|i| a[i][i]);
    let vectors = order.map(|i| vm.col(i).normalize_or_zero());
    (values, vectors)
}

/// How the up direction was obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UpSource {
    /// Named by the user (`--up`).
    Given,
    /// The cameras' mean up, refined by the floor's normal (module docs).
    CamerasAndFloor,
    /// The cameras' mean up alone (no horizontal surface below them).
    Cameras,
}

/// The capture's up direction (module docs). In `materials.json` as `"up"`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpDirection {
    /// Unit vector, world coordinates of the mesh.
    pub direction: [f32; 3],
    /// The coordinate axis it equals, when it is one (snapped within [`SNAP_DEG`], or given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<SignedAxis>,
    /// How it was obtained.
    pub source: UpSource,
    /// Cameras averaged (0 when none were).
    pub cameras: u64,
    /// Length of the cameras' mean unit up vector, in `[0, 1]`: 1 when every camera was
    /// equally upright.
    pub camera_agreement: f32,
    /// Angle between the cameras' mean up and the direction used, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_tilt_deg: Option<f32>,
    /// Angle between the horizontal surfaces' mean normal and the cameras' mean up,
    /// degrees; absent when no horizontal surface lies below the cameras.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor_tilt_deg: Option<f32>,
}

fn angle_deg(a: DVec3, b: DVec3) -> f32 {
    a.normalize_or_zero()
        .dot(b.normalize_or_zero())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees() as f32
}

/// The area-weighted mean normal of the faces of `mesh` within [`MAX_FLOOR_TILT_DEG`] of
/// `up` whose centroids lie below `height` along `up`; `None` without any.
fn floor_normal(mesh: &Mesh, up: DVec3, height: f64) -> Option<DVec3> {
    let cos = MAX_FLOOR_TILT_DEG.to_radians().cos();
    let mut sum = DVec3::ZERO;
    for t in 0..mesh.num_triangles() {
        let n = mesh.face_normal(t).as_dvec3();
        if !n.is_finite() || n.dot(up) < cos {
            continue;
        }
        let [a, b, c] = mesh.corners(t);
        let centroid = ((a + b + c) / 3.0).as_dvec3();
        if centroid.dot(up) >= height {
            continue;
        }
        let area = f64::from(mesh.face_area(t));
        if area.is_finite() {
            sum += n * area;
        }
    }
    (sum.length() > 0.0).then(|| sum.normalize())
}

impl UpDirection {
    /// The up direction of a capture from its cameras and its mesh (module docs); `None`
    /// without cameras or when they disagree (mean up shorter than
    /// [`MIN_CAMERA_AGREEMENT`]).
    pub fn detect(cameras: &CameraUpSum, mesh: &Mesh) -> Option<UpDirection> {
        let (mean_up, mean_centre) = cameras.means()?;
        let agreement = mean_up.length();
        if !agreement.is_finite() || agreement < MIN_CAMERA_AGREEMENT {
            return None;
        }
        let cam_up = cameras.direction()?;
        let floor = floor_normal(mesh, cam_up, mean_centre.dot(cam_up));
        let (dir, source) = match floor {
            Some(n) => (n, UpSource::CamerasAndFloor),
            None => (cam_up, UpSource::Cameras),
        };
        let axis = SignedAxis::nearest_within(dir.as_vec3(), SNAP_DEG);
        let direction = axis.map(|a| a.vector()).unwrap_or(dir.as_vec3());
        Some(UpDirection {
            direction: direction.to_array(),
            axis,
            source,
            cameras: cameras.cameras,
            camera_agreement: agreement as f32,
            camera_tilt_deg: Some(angle_deg(cam_up, direction.as_dvec3())),
            floor_tilt_deg: floor.map(|n| angle_deg(n, cam_up)),
        })
    }

    /// The axis the user named, with what the cameras said beside it (their agreement and
    /// their angle to it, when there were cameras).
    pub fn given(axis: SignedAxis, cameras: &CameraUpSum) -> UpDirection {
        let means = cameras.means();
        UpDirection {
            direction: axis.vector().to_array(),
            axis: Some(axis),
            source: UpSource::Given,
            cameras: cameras.cameras,
            camera_agreement: means.map_or(0.0, |(u, _)| u.length() as f32),
            camera_tilt_deg: means
                .filter(|(u, _)| u.length() > 0.0)
                .map(|(u, _)| angle_deg(u, axis.vector().as_dvec3())),
            floor_tilt_deg: None,
        }
    }

    /// The unit up vector.
    pub fn vector(&self) -> Vec3 {
        Vec3::from_array(self.direction).normalize_or_zero()
    }

    /// The rotation taking this up direction to `+Y` (glTF's up) by the shortest arc; the
    /// identity when the direction is not a unit vector.
    pub fn rotation_to_y_up(&self) -> Quat {
        let u = self.vector();
        if u == Vec3::ZERO {
            return Quat::IDENTITY;
        }
        Quat::from_rotation_arc(u, Vec3::Y).normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Mat3;

    /// A box room of 4 x 3 x 2.5 m (floor at height 0 along `up`), as a mesh whose faces
    /// face inwards, in a world whose up is `up` (`r` takes z-up coordinates to the world).
    fn room(r: Mat3) -> Mesh {
        let c = |x: f32, y: f32, z: f32| r * Vec3::new(x, y, z);
        let p = vec![
            c(0.0, 0.0, 0.0),
            c(4.0, 0.0, 0.0),
            c(4.0, 3.0, 0.0),
            c(0.0, 3.0, 0.0),
            c(0.0, 0.0, 2.5),
            c(4.0, 0.0, 2.5),
            c(4.0, 3.0, 2.5),
            c(0.0, 3.0, 2.5),
        ];
        // Floor (normal +z), ceiling (normal -z), two walls.
        let tris = vec![
            [0, 1, 2],
            [0, 2, 3],
            [4, 6, 5],
            [4, 7, 6],
            [0, 4, 5],
            [0, 5, 1],
            [3, 2, 6],
            [3, 6, 7],
        ];
        Mesh::new(p, None, tris, None).unwrap()
    }

    /// Cameras at eye height looking around horizontally, each rolled and pitched a little
    /// (seeded), in the world of `r`.
    fn walk(r: Mat3, n: usize, max_tilt_deg: f32) -> CameraUpSum {
        let mut sum = CameraUpSum::default();
        let mut rng = crate::rng::Pcg32::new(7, 0);
        for i in 0..n {
            let yaw = i as f32 * 0.7;
            let fwd = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
            let tilt = max_tilt_deg.to_radians();
            let roll = (rng.next_f32() * 2.0 - 1.0) * tilt;
            let pitch = (rng.next_f32() * 2.0 - 1.0) * tilt;
            let fwd = (fwd + Vec3::Z * pitch.tan()).normalize();
            let right = fwd.cross(Vec3::Z).normalize();
            let up = fwd.cross(right);
            let right = right * roll.cos() + up * roll.sin();
            let down = fwd.cross(right);
            let rot = r * Mat3::from_cols(right, down, fwd);
            let pose = Pose::from_rotation_translation(rot, r * Vec3::new(2.0, 1.5, 1.6)).unwrap();
            sum.add(&pose);
        }
        sum
    }

    /// z-up, y-up and y-down worlds (the z-up room turned by quarter turns): the detected
    /// up is the world's up axis exactly, confirmed by the floor.
    #[test]
    fn detects_the_up_axis_of_z_up_y_up_and_y_down_worlds() {
        let worlds = [
            (Mat3::IDENTITY, SignedAxis::PosZ),
            (Mat3::from_rotation_x(-std::f32::consts::FRAC_PI_2), SignedAxis::PosY),
            (Mat3::from_rotation_x(std::f32::consts::FRAC_PI_2), SignedAxis::NegY),
        ];
        for (r, want) in worlds {
            assert!((r * Vec3::Z - want.vector()).length() < 1e-6);
            let up = UpDirection::detect(&walk(r, 40, 15.0), &room(r)).unwrap();
            assert_eq!(up.axis, Some(want), "{up:?}");
            assert_eq!(up.source, UpSource::CamerasAndFloor);
            assert!(up.camera_agreement > 0.9, "{up:?}");
            assert!(up.floor_tilt_deg.unwrap() < SNAP_DEG as f32, "{up:?}");
            let q = up.rotation_to_y_up();
            assert!((q * want.vector() - Vec3::Y).length() < 1e-6, "{want}: {q:?}");
        }
    }

    /// A world tilted 12 degrees off every axis: no snapping, the floor's normal is the
    /// direction (exactly, the cameras only within their scatter).
    #[test]
    fn a_tilted_world_keeps_the_floor_normal() {
        let r = Mat3::from_rotation_x(12f32.to_radians());
        let up = UpDirection::detect(&walk(r, 40, 15.0), &room(r)).unwrap();
        assert_eq!(up.axis, None);
        assert!((up.vector() - r * Vec3::Z).length() < 1e-5, "{up:?}");
        assert!(up.camera_tilt_deg.unwrap() < 5.0, "{up:?}");
    }

    /// The eigen-decomposition against a matrix built from known eigenvectors.
    #[test]
    fn symmetric_eigen_recovers_a_known_basis() {
        let q = glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 0.7);
        let basis = DMat3::from_quat(q);
        let m = basis * DMat3::from_diagonal(DVec3::new(0.5, 0.01, 0.2)) * basis.transpose();
        let (values, vectors) = symmetric_eigen(m);
        assert!((values[0] - 0.01).abs() < 1e-12 && (values[1] - 0.2).abs() < 1e-12 && (values[2] - 0.5).abs() < 1e-12);
        for (v, col) in vectors.iter().zip([basis.y_axis, basis.z_axis, basis.x_axis]) {
            assert!((v.dot(col).abs() - 1.0).abs() < 1e-12, "{v} vs {col}");
        }
    }

    /// A walk that keeps looking down 30 degrees at a table: its image-up vectors lean 30
    /// degrees towards where it looks on each frame, but it turns, so the right vectors fix
    /// the up to a fraction of a degree, before the floor is consulted.
    #[test]
    fn a_walk_looking_down_is_not_tilted() {
        let mut sum = CameraUpSum::default();
        for i in 0..10 {
            let yaw = i as f32 * 0.15;
            let fwd = Vec3::new(yaw.cos(), yaw.sin(), -(30f32.to_radians().tan())).normalize();
            let eye = Vec3::new(2.0, 1.5, 1.6);
            sum.add(&Pose::look_at(eye, eye + fwd, Vec3::Z).unwrap());
        }
        let d = sum.direction().unwrap();
        assert!(d.angle_between(DVec3::Z).to_degrees() < 0.01, "{d}");
        let (mean_up, _) = sum.means().unwrap();
        assert!(
            mean_up.angle_between(DVec3::Z).to_degrees() > 25.0,
            "the naive mean leans: {mean_up}"
        );
    }

    /// Cameras rolled in every direction say nothing: undetermined. No cameras: undetermined.
    #[test]
    fn disagreeing_or_absent_cameras_leave_it_undetermined() {
        let mut sum = CameraUpSum::default();
        for k in 0..8 {
            let a = k as f32 * std::f32::consts::FRAC_PI_4;
            let rot = Mat3::from_rotation_z(a);
            sum.add(&Pose::from_rotation_translation(rot, Vec3::ZERO).unwrap());
        }
        let mesh = room(Mat3::IDENTITY);
        assert_eq!(UpDirection::detect(&sum, &mesh), None);
        assert_eq!(UpDirection::detect(&CameraUpSum::default(), &mesh), None);
    }

    /// Without a floor below the cameras (a mesh of walls only) the cameras' mean is used.
    #[test]
    fn without_a_floor_the_cameras_decide() {
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(4.0, 0.0, 0.0),
            Vec3::new(4.0, 0.0, 2.5),
            Vec3::new(0.0, 0.0, 2.5),
        ];
        let mesh = Mesh::new(p, None, vec![[0, 1, 2], [0, 2, 3]], None).unwrap();
        let up = UpDirection::detect(&walk(Mat3::IDENTITY, 40, 10.0), &mesh).unwrap();
        assert_eq!(up.source, UpSource::Cameras);
        assert_eq!(up.axis, Some(SignedAxis::PosZ));
    }

    #[test]
    fn axes_parse_print_and_serialise() {
        for a in SignedAxis::ALL {
            assert_eq!(a.to_string().parse::<SignedAxis>().unwrap(), a);
            let j = serde_json::to_string(&a).unwrap();
            assert_eq!(serde_json::from_str::<SignedAxis>(&j).unwrap(), a);
        }
        assert_eq!("Z".parse::<SignedAxis>().unwrap(), SignedAxis::PosZ);
        assert!("up".parse::<SignedAxis>().unwrap_err().contains("+x, -x"));
        let given = UpDirection::given(SignedAxis::NegY, &CameraUpSum::default());
        let back: UpDirection = serde_json::from_str(&serde_json::to_string(&given).unwrap()).unwrap();
        assert_eq!(back, given);
    }
}
