//! The exports open upright with the capture's camera: the sample (z-up) and copies of it
//! whose world is turned so that its up is +y or -y (mesh and poses rotated, frames the
//! same) each detect their own up axis, and their glTF's root rotation brings it to +Y, so
//! the floor (object 1) lies level in glTF's frame; the first camera is the last view.
//! `--up` (given axis) overrides the detection in the replay and in `matfusion export`.

use std::path::Path;

use glam::{Mat3, Vec3};
use matfusion::app::export::export_published;
use matfusion::app::replay::replay;
use matfusion::camera::{Camera, Intrinsics, Pose};
use matfusion::export::gltf::{node_rotation, parse_glb};
use matfusion::io::ply::{read_ply, write_ply};
use matfusion::io::sequence::read_trajectory;
use matfusion::mesh::Mesh;
use matfusion::pipeline::{Budget, PipelineOptions};
use matfusion::up::{SignedAxis, UpSource};
use serde_json::Value;

const SAMPLE: &str = "replay/sample_room";

/// A copy of the sample whose world is rotated by `r` (the frames linked, not copied).
fn reoriented(r: Mat3, dir: &Path) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join(SAMPLE);
    let mesh = read_ply(&src.join("mesh.ply")).unwrap();
    let positions = mesh.positions.iter().map(|&p| r * p).collect();
    let turned = Mesh::new(positions, None, mesh.triangles.clone(), Some(mesh.face_object.clone())).unwrap();
    write_ply(&dir.join("mesh.ply"), &turned, &[], true).unwrap();
    let intrinsics = Intrinsics::from_fov_x(128, 96, 80.0);
    let cams: Vec<Camera> = read_trajectory(&src.join("traj.txt"))
        .unwrap()
        .iter()
        .map(|p| Camera {
            pose: Pose::from_rotation_translation(r * p.rotation(), r * p.centre()).unwrap(),
            intrinsics,
        })
        .collect();
    matfusion::synth::write_traj(&dir.join("traj.txt"), &cams).unwrap();
    std::fs::copy(src.join("cam_params.json"), dir.join("cam_params.json")).unwrap();
    std::os::unix::fs::symlink(src.join("results"), dir.join("results")).unwrap();
}

fn opts(up: Option<SignedAxis>) -> PipelineOptions {
    PipelineOptions {
        max_frames: Some(6),
        up,
        ..PipelineOptions::preset(Budget::Full)
    }
}

/// The area-weighted normal of object 1's faces (the floor) after the glTF root rotation.
fn floor_normal_in_gltf(dir: &Path) -> (Vec3, Value) {
    let (doc, _) = parse_glb(&std::fs::read(dir.join("materials.glb")).unwrap()).unwrap();
    let mesh = read_ply(&dir.join("albedo.ply")).unwrap();
    let mut n = Vec3::ZERO;
    for t in 0..mesh.num_triangles() {
        if mesh.face_object[t] == 1 {
            n += mesh.face_normal(t) * mesh.face_area(t);
        }
    }
    (node_rotation(&doc["nodes"][0]) * n.normalize(), doc)
}

#[test]
fn z_up_y_up_and_y_down_captures_open_upright_with_their_camera() {
    use std::f32::consts::FRAC_PI_2;
    let worlds = [
        (Mat3::IDENTITY, SignedAxis::PosZ),
        (Mat3::from_rotation_x(-FRAC_PI_2), SignedAxis::PosY),
        (Mat3::from_rotation_x(FRAC_PI_2), SignedAxis::NegY),
    ];
    for (r, axis) in worlds {
        let seq = tempfile::tempdir().unwrap();
        let out = tempfile::tempdir().unwrap();
        reoriented(r, seq.path());
        let report = replay(seq.path(), out.path(), None, opts(None)).unwrap();
        let snap = report.snapshot;
        let up = snap.up.expect("an up direction");
        assert_eq!(up.axis, Some(axis), "{up:?}");
        assert_eq!(up.source, UpSource::CamerasAndFloor);
        let (floor, doc) = floor_normal_in_gltf(out.path());
        assert!(floor.angle_between(Vec3::Y).to_degrees() < 1.0, "{axis}: floor {floor}");
        // The first camera is the last view, upright in glTF's frame.
        let view = snap.view.unwrap();
        assert_eq!(view.frame, 5);
        let cam = &doc["nodes"][2];
        assert_eq!(cam["camera"], 0);
        assert_eq!(doc["nodes"][0]["children"], serde_json::json!([1, 2]));
        let q = node_rotation(&doc["nodes"][0]) * node_rotation(cam);
        let forward = q * Vec3::NEG_Z;
        let want = node_rotation(&doc["nodes"][0]) * view.pose.dir_to_world(Vec3::Z);
        assert!(
            (forward - want).length() < 1e-4,
            "{axis}: camera looks along {forward}, pose {want}"
        );
        assert!((q * Vec3::Y).y > 0.8, "{axis}: camera upright");
        // materials.json carries the up for `matfusion export`, which writes the same file.
        let json: Value =
            serde_json::from_str(&std::fs::read_to_string(out.path().join("materials.json")).unwrap()).unwrap();
        assert_eq!(json["up"]["axis"], axis.to_string());
        let again = tempfile::tempdir().unwrap();
        export_published(out.path(), Some(again.path()), None).unwrap();
        assert_eq!(
            std::fs::read(out.path().join("materials.glb")).unwrap(),
            std::fs::read(again.path().join("materials.glb")).unwrap()
        );
    }
}

/// A wrong axis given with `--up` is what the files carry: the replay's and the export's.
#[test]
fn a_given_up_axis_overrides_the_detection() {
    let out = tempfile::tempdir().unwrap();
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join(SAMPLE);
    let report = replay(&seq, out.path(), None, opts(Some(SignedAxis::NegX))).unwrap();
    let up = report.snapshot.up.unwrap();
    assert_eq!((up.axis, up.source), (Some(SignedAxis::NegX), UpSource::Given));
    assert!(
        up.camera_tilt_deg.unwrap() > 80.0,
        "the cameras disagree with -x: {up:?}"
    );
    let (floor, _) = floor_normal_in_gltf(out.path());
    assert!(
        floor.angle_between(Vec3::Y).to_degrees() > 80.0,
        "the floor is not level: {floor}"
    );
    export_published(out.path(), None, Some(SignedAxis::PosZ)).unwrap();
    let (floor, _) = floor_normal_in_gltf(out.path());
    assert!(
        floor.angle_between(Vec3::Y).to_degrees() < 1.0,
        "export --up +z: {floor}"
    );
}
