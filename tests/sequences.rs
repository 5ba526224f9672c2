//! Sequence readers against tiny fixtures laid out exactly as the datasets lay them out
//! (`tests/fixtures/`), plus the bad-input cases on corrupted temporary copies.
//!
//! The fixture images were written once by `generate_fixtures` (ignored; run with
//! `cargo test --test integration sequences::generate_fixtures -- --ignored` to rewrite them).

use std::path::{Path, PathBuf};

use glam::Vec3;
use matfusion::camera::Camera;
use matfusion::frame::{pixel_flags, HdrImage};
use matfusion::io::image::{write_exr, ExrCompression, ExrPrecision};
use matfusion::io::sequence::{open_sequence, Layout, SequenceReader};
use matfusion::{Error, Rgb};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(rel)
}

const HDR: &str = "matfusion_hdr";
const REPLICA: &str = "replica_nice_slam/Replica/office0";
const TUM: &str = "tum/rgbd_dataset_freiburg1_xyz";
const SCANNET: &str = "scannet/scene0000_00";

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

fn assert_projects(cam: &Camera, p: Vec3, uv: (f32, f32)) {
    let (u, v) = cam.project(p).expect("point in front of the camera");
    assert!(
        close(u, uv.0, 1e-4) && close(v, uv.1, 1e-4),
        "projected ({u}, {v}), expected {uv:?}"
    );
}

/// The sRGB EOTF of an 8-bit code, computed here independently in f64.
fn srgb(code: u8) -> f32 {
    let c = code as f64 / 255.0;
    (if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }) as f32
}

// ---------------------------------------------------------------------------------------
// matfusion HDR layout

#[test]
fn hdr_layout_metadata() {
    let seq = open_sequence(fixture(HDR)).unwrap();
    assert_eq!(seq.layout(), Layout::MatfusionHdr);
    assert_eq!(seq.len(), 3);
    let k = seq.intrinsics();
    assert_eq!((k.width, k.height, k.fx, k.fy, k.cx, k.cy), (8, 6, 4.0, 4.0, 3.5, 2.5));
    assert_eq!(seq.fps(), 24.0);
    let info = seq.frame_info(2).unwrap();
    assert_eq!(info.index, 2);
    assert!((info.timestamp - 2.0 / 24.0).abs() < 1e-12);
    assert!(info.image_path.ends_with("results/frame000002.png"));
    assert!(info.depth_path.as_ref().unwrap().ends_with("results/depth000002.png"));
    assert!(seq
        .frame_info(0)
        .unwrap()
        .image_path
        .ends_with("results/frame000000.exr"));
    assert!(seq.frame_info(3).is_none());
    assert_eq!(seq.diagnostics(), &Default::default());
}

#[test]
fn hdr_layout_pixels_flags_depth() {
    let seq = open_sequence(fixture(HDR)).unwrap();
    // Frame 0: half PIZ, pixel (x, y) = (x / 2, y / 4, 1) except (7, 5) = 70000 (overflows
    // half: +inf) and (0, 5) with a negative green.
    let f = seq.read_frame(0).unwrap();
    assert_eq!(f.image.get(3, 2), Rgb::new(1.5, 0.5, 1.0));
    assert_eq!(f.image.flag(3, 2), 0);
    assert_eq!(f.image.flag(7, 5), pixel_flags::CLIPPED | pixel_flags::INVALID);
    assert_eq!(f.image.flag(0, 5), pixel_flags::INVALID);
    let d = f.depth.unwrap();
    // depth value 2000 at scale 1000 -> 2 m; (0, 0) stored 0 = missing.
    assert_eq!((d.width, d.height), (8, 6));
    assert_eq!(d.depth_m[0], 0.0);
    assert_eq!(d.depth_m[1], 2.0);
    // Frame 1: float ZIP, (x, y) = (x / 2, y / 4, 2), no flags.
    let f = seq.read_frame(1).unwrap();
    assert_eq!(f.image.get(5, 1), Rgb::new(2.5, 0.25, 2.0));
    assert!(f.image.flags.iter().all(|&x| x == 0));
    // Frame 2: 8-bit PNG, linearised; (0,0) = (128, 10, 200); (1,0) = (255, 0, 0) clipped.
    let f = seq.read_frame(2).unwrap();
    let p = f.image.get(0, 0);
    assert!(close(p.x, 0.215_860_5, 1e-6), "{p}"); // ((128/255 + 0.055) / 1.055)^2.4
    assert!(close(p.y, 10.0 / 255.0 / 12.92, 1e-7)); // below 0.04045: linear segment
    assert!(close(p.z, srgb(200), 1e-6));
    assert_eq!(f.image.flag(0, 0), 0);
    assert_eq!(f.image.flag(1, 0), pixel_flags::CLIPPED);
    assert_eq!(f.image.get(1, 0), Rgb::new(1.0, 0.0, 0.0));
}

#[test]
fn hdr_layout_poses_project_known_points() {
    let seq = open_sequence(fixture(HDR)).unwrap();
    let k = seq.intrinsics();
    // Frame 0: identity. Point (1, 0.5, 2) is camera (1, 0.5, 2):
    // u = 4 * 1/2 + 3.5 = 5.5, v = 4 * 0.5/2 + 2.5 = 3.5.
    let cam = Camera {
        pose: seq.frame_info(0).unwrap().pose.clone().unwrap(),
        intrinsics: k,
    };
    assert_projects(&cam, Vec3::new(1.0, 0.5, 2.0), (5.5, 3.5));
    // Frame 1: traj line "0 0 1 1 / 0 1 0 0 / -1 0 0 0 / 0 0 0 1": 90 degrees about world y,
    // centre (1, 0, 0). Camera axes in world: x = (0,0,-1), y = (0,1,0), z = (1,0,0).
    // Point (3, 0.5, 0.5): d = P - C = (2, 0.5, 0.5); camera = (x.d, y.d, z.d) = (-0.5, 0.5, 2);
    // u = 4 * -0.5/2 + 3.5 = 2.5, v = 4 * 0.5/2 + 2.5 = 3.5.
    let f = seq.read_frame(1).unwrap();
    let cam = Camera {
        pose: f.pose,
        intrinsics: f.intrinsics,
    };
    assert_projects(&cam, Vec3::new(3.0, 0.5, 0.5), (2.5, 3.5));
}

#[test]
fn fps_inside_camera_object_and_default() {
    let dir = copy_fixture(HDR);
    let p = dir.path().join("cam_params.json");
    std::fs::write(
        &p,
        r#"{"camera": {"w": 8, "h": 6, "fx": 4.0, "fy": 4.0, "cx": 3.5, "cy": 2.5, "scale": 1000.0, "fps": 12}}"#,
    )
    .unwrap();
    assert_eq!(open_sequence(dir.path()).unwrap().fps(), 12.0);
    std::fs::write(
        &p,
        r#"{"camera": {"w": 8, "h": 6, "fx": 4.0, "fy": 4.0, "cx": 3.5, "cy": 2.5, "scale": 1000.0}}"#,
    )
    .unwrap();
    assert_eq!(open_sequence(dir.path()).unwrap().fps(), 30.0);
}

// ---------------------------------------------------------------------------------------
// NICE-SLAM Replica

#[test]
fn replica_layout() {
    let seq = open_sequence(fixture(REPLICA)).unwrap();
    assert_eq!(seq.layout(), Layout::NiceSlamReplica);
    assert_eq!(seq.len(), 2);
    assert_eq!(seq.fps(), 30.0);
    let k = seq.intrinsics();
    assert_eq!((k.width, k.height, k.fx, k.fy, k.cx, k.cy), (8, 6, 6.0, 6.0, 3.5, 2.5));
    // Frame 0: uniform grey 128 JPEG, linearised; depth 13107 / 6553.5 = 2 m.
    let f = seq.read_frame(0).unwrap();
    assert!(f
        .image
        .pixels
        .iter()
        .all(|p| close(p.x, srgb(128), 1e-6) && p.x == p.y && p.y == p.z));
    assert!(f.image.flags.iter().all(|&x| x == 0));
    let d = f.depth.unwrap();
    assert!(d.depth_m.iter().all(|&z| close(z, 2.0, 1e-6)));
    // Frame 1: uniform white: every pixel clipped.
    let f = seq.read_frame(1).unwrap();
    assert_eq!(f.image.flags.len(), 48);
    assert!(f.image.flags.iter().all(|&x| x == pixel_flags::CLIPPED));
    assert!((f.timestamp - 1.0 / 30.0).abs() < 1e-12);
    // Frame 0 pose: 90 degrees about world z, centre 0. Camera axes in world:
    // x = (0,1,0), y = (-1,0,0), z = (0,0,1). Point (0.5, 1, 2) -> camera (1, -0.5, 2):
    // u = 6 * 1/2 + 3.5 = 6.5, v = 6 * -0.5/2 + 2.5 = 1.0.
    let cam = Camera {
        pose: seq.frame_info(0).unwrap().pose.clone().unwrap(),
        intrinsics: k,
    };
    assert_projects(&cam, Vec3::new(0.5, 1.0, 2.0), (6.5, 1.0));
}

// ---------------------------------------------------------------------------------------
// TUM RGB-D

#[test]
fn tum_association_and_drops() {
    let seq = open_sequence(fixture(TUM)).unwrap();
    assert_eq!(seq.layout(), Layout::Tum);
    // Four rgb frames; the last (…102.275326) has no pose within 0.02 s and is dropped.
    assert_eq!(seq.len(), 3);
    assert_eq!(seq.diagnostics().dropped_without_pose, 1);
    assert_eq!(seq.diagnostics().without_depth, 0);
    let name = |i: usize, depth: bool| {
        let info = seq.frame_info(i).unwrap();
        let p = if depth {
            info.depth_path.clone().unwrap()
        } else {
            info.image_path.clone()
        };
        p.file_name().unwrap().to_string_lossy().into_owned()
    };
    // rgb .175304: depths .160407 (0.0149 away) and .194330 (0.0190): the nearer wins.
    assert_eq!(name(0, false), "1305031102.175304.png");
    assert_eq!(name(0, true), "1305031102.160407.png");
    // rgb .211214: .226738 (0.0155) beats .194330 (0.0169).
    assert_eq!(name(1, true), "1305031102.226738.png");
    // rgb .243211: .245000.
    assert_eq!(name(2, true), "1305031102.245000.png");
    let info = seq.frame_info(0).unwrap();
    assert_eq!(info.timestamp, 1305031102.175304);
    assert_eq!(info.source_index, 0);
    // fps: 1 / the (upper) median of the gaps 0.035910 and 0.031997.
    assert!((seq.fps() - 1.0 / 0.035910).abs() < 1e-3, "{}", seq.fps());
}

#[test]
fn tum_intrinsics_poses_pixels_depth() {
    let seq = open_sequence(fixture(TUM)).unwrap();
    // freiburg1 defaults (517.3, 516.5, 318.6, 255.3) at 640x480, scaled to the 8x6 fixture:
    // s = 8/640 = 6/480 = 0.0125; fx = 6.46625, fy = 6.45625,
    // cx = (318.6 + 0.5) * 0.0125 - 0.5 = 3.48875, cy = (255.3 + 0.5) * 0.0125 - 0.5 = 2.6975.
    let k = seq.intrinsics();
    assert_eq!((k.width, k.height), (8, 6));
    for (a, b) in [(k.fx, 6.46625), (k.fy, 6.45625), (k.cx, 3.48875), (k.cy, 2.6975)] {
        assert!(close(a, b, 1e-5), "{k:?}");
    }
    // rgb .175304 takes ground truth .1780 (0.0027 away; .1650 is 0.0103 away):
    // "1.0 2.0 3.0 0.7071 0.0 0.0 0.7071": 90 degrees about world x, centre (1, 2, 3).
    // Rx(90) columns: camera x = (1,0,0), y = (0,0,1), z = (0,-1,0).
    // Camera point (1, -0.5, 2) is world C + 1 x - 0.5 y + 2 z = (2, 0, 2.5); it projects to
    // u = 6.46625 * 0.5 + 3.48875 = 6.721875, v = 6.45625 * -0.25 + 2.6975 = 1.0834375.
    let f = seq.read_frame(0).unwrap();
    let cam = Camera {
        pose: f.pose,
        intrinsics: f.intrinsics,
    };
    assert_projects(&cam, Vec3::new(2.0, 0.0, 2.5), (6.721875, 1.0834375));
    // Frame 1 takes ground truth .2150 (identity, centre (0.1, 0.2, 0.3)), not .2000.
    let c = seq.frame_info(1).unwrap().pose.clone().unwrap().centre();
    assert!((c - Vec3::new(0.1, 0.2, 0.3)).length() < 1e-6, "{c}");
    // Pixels: rgb (x * 30, y * 40, 255 if x == 7): linearised, right column clipped.
    assert!(close(f.image.get(2, 3).x, srgb(60), 1e-6));
    assert!(close(f.image.get(2, 3).y, srgb(120), 1e-6));
    assert_eq!(f.image.flag(2, 3), 0);
    assert_eq!(f.image.flag(7, 0), pixel_flags::CLIPPED);
    // Depth: 5000 units per metre; value 5000 + 500 x, (0, 0) = 0 missing.
    let d = f.depth.unwrap();
    assert_eq!(d.depth_m[0], 0.0);
    assert!(close(d.depth_m[3], 1.3, 1e-6));
}

// ---------------------------------------------------------------------------------------
// ScanNet

#[test]
fn scannet_layout() {
    let seq = open_sequence(fixture(SCANNET)).unwrap();
    assert_eq!(seq.layout(), Layout::ScanNet);
    // color/{0,1,2,10}.jpg; pose/1.txt holds ScanNet's -inf rows: skipped.
    assert_eq!(seq.len(), 3);
    assert_eq!(seq.diagnostics().dropped_invalid_pose, 1);
    let ids: Vec<u64> = (0..3).map(|i| seq.frame_info(i).unwrap().source_index).collect();
    assert_eq!(ids, vec![0, 2, 10]); // numeric order, not 0, 10, 2
    assert!((seq.frame_info(2).unwrap().timestamp - 10.0 / 30.0).abs() < 1e-12);
    assert_eq!(seq.frame_info(2).unwrap().index, 2);
    assert_eq!(seq.fps(), 30.0);
    let k = seq.intrinsics();
    assert_eq!((k.width, k.height, k.fx, k.fy, k.cx, k.cy), (8, 6, 8.0, 8.0, 3.5, 2.5));
    let kd = seq.depth_intrinsics().unwrap();
    assert_eq!(
        (kd.width, kd.height, kd.fx, kd.fy, kd.cx, kd.cy),
        (4, 3, 4.0, 4.0, 1.5, 1.0)
    );
    // Frame 0: pose "0 0 1 0.5 / 0 1 0 1 / -1 0 0 1.5": 90 degrees about world y, centre
    // (0.5, 1, 1.5); camera x = (0,0,-1), y = (0,1,0), z = (1,0,0). Camera point
    // (0.5, 0.25, 1) = C + 0.5 x + 0.25 y + 1 z = (1.5, 1.25, 1.0);
    // u = 8 * 0.5 + 3.5 = 7.5, v = 8 * 0.25 + 2.5 = 4.5.
    let f = seq.read_frame(0).unwrap();
    let cam = Camera {
        pose: f.pose,
        intrinsics: f.intrinsics,
    };
    assert_projects(&cam, Vec3::new(1.5, 1.25, 1.0), (7.5, 4.5));
    // Uniform grey 128 JPEG; depth in millimetres: 1500 -> 1.5 m, 4x3.
    assert!(f.image.pixels.iter().all(|p| close(p.x, srgb(128), 1e-6)));
    let d = f.depth.unwrap();
    assert_eq!((d.width, d.height), (4, 3));
    assert!(d.depth_m.iter().all(|&z| close(z, 1.5, 1e-6)));
    assert!(seq.read_frame(2).is_ok());
}

// ---------------------------------------------------------------------------------------
// Bad input

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

fn copy_fixture(rel: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&fixture(rel), dir.path());
    dir
}

fn replace_line(path: &Path, line: usize, text: &str) {
    let s = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = s.lines().map(String::from).collect();
    lines[line] = text.to_string();
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

#[test]
fn bad_traj_lines_keep_the_frame_with_an_err_pose() {
    for (bad, why) in [
        ("1 0 0 0 0 1 0 0 0 0 1 nan 0 0 0 1", "non-finite"),
        ("1 0 0 0 0 1 0 0 0 0 1 0", "has 12 numbers"),
        ("1 0 0 0 0 1 0 0 0 0 1 x 0 0 0 1", "'x' is not a number"),
        ("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1", "not rigid"),
    ] {
        let dir = copy_fixture(HDR);
        replace_line(&dir.path().join("traj.txt"), 1, bad);
        let seq = open_sequence(dir.path()).unwrap();
        assert_eq!(seq.len(), 3);
        assert_eq!(seq.diagnostics().bad_poses, 1);
        let info = seq.frame_info(1).unwrap();
        let bp = info.pose.as_ref().unwrap_err();
        assert_eq!(bp.line, Some(2));
        assert!(bp.reason.contains(why), "{bp}");
        let e = seq.read_frame(1).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, Error::Sequence { .. }), "{msg}");
        assert!(
            msg.contains("traj.txt") && msg.contains("line 2") && msg.contains("frame 1"),
            "{msg}"
        );
        assert!(seq.read_frame(0).is_ok() && seq.read_frame(2).is_ok());
    }
}

#[test]
fn missing_and_wrong_size_frames() {
    let dir = copy_fixture(HDR);
    let results = dir.path().join("results");
    std::fs::remove_file(results.join("frame000001.exr")).unwrap();
    let seq = open_sequence(dir.path()).unwrap();
    let e = seq.read_frame(1).unwrap_err();
    assert!(
        matches!(e, Error::Io { .. }) && e.to_string().contains("frame000001.exr"),
        "{e}"
    );
    // Wrong size.
    write_exr(
        results.join("frame000001.exr"),
        &HdrImage::new(4, 4),
        ExrPrecision::Half,
        ExrCompression::RLE,
    )
    .unwrap();
    let e = seq.read_frame(1).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            Error::FrameSize {
                frame: 1,
                width: 4,
                height: 4,
                expected_width: 8,
                expected_height: 6,
                ..
            }
        ),
        "{msg}"
    );
    assert!(
        msg.contains("frame000001.exr") && msg.contains("frame 1 is 4x4") && msg.contains("8x6"),
        "{msg}"
    );
    // Depth map of the wrong size.
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 2, vec![1u16; 4])
        .unwrap()
        .save(results.join("depth000000.png"))
        .unwrap();
    let e = seq.read_frame(0).unwrap_err();
    assert!(e.to_string().contains("depth000000.png"), "{e}");
    // Undecodable file.
    std::fs::write(results.join("frame000002.png"), b"garbage").unwrap();
    let e = seq.read_frame(2).unwrap_err();
    assert!(
        matches!(e, Error::Image { .. }) && e.to_string().contains("frame000002.png"),
        "{e}"
    );
    // Out of range.
    assert!(matches!(seq.read_frame(3), Err(Error::Sequence { .. })));
}

#[test]
fn bad_cam_params_and_layouts_fail_to_open() {
    let dir = copy_fixture(HDR);
    let p = dir.path().join("cam_params.json");
    std::fs::write(
        &p,
        r#"{"camera": {"w": 8, "h": 6, "fx": "four", "fy": 4, "cx": 3.5, "cy": 2.5}}"#,
    )
    .unwrap();
    let e = open_sequence(dir.path()).err().unwrap().to_string();
    assert!(e.contains("cam_params.json") && e.contains("camera.fx"), "{e}");
    std::fs::write(
        &p,
        r#"{"camera": {"w": 8, "h": 6, "fx": 4, "fy": 4, "cx": 3.5, "cy": 2.5}}"#,
    )
    .unwrap();
    let e = open_sequence(dir.path()).err().unwrap().to_string();
    assert!(e.contains("camera.scale"), "{e}"); // depth maps present but no scale
    std::fs::write(&p, "{not json").unwrap();
    assert!(open_sequence(dir.path())
        .err()
        .unwrap()
        .to_string()
        .contains("invalid JSON"));
    std::fs::remove_file(&p).unwrap();
    let e = open_sequence(dir.path()).err().unwrap().to_string();
    assert!(e.contains("cam_params.json"), "{e}");
    // Empty traj.txt.
    let dir = copy_fixture(HDR);
    std::fs::write(dir.path().join("traj.txt"), "\n").unwrap();
    assert!(open_sequence(dir.path())
        .err()
        .unwrap()
        .to_string()
        .contains("traj.txt"));
    // Not a sequence at all / not a folder.
    let empty = tempfile::tempdir().unwrap();
    let e = open_sequence(empty.path()).err().unwrap();
    assert!(matches!(e, Error::Sequence { .. }) && e.to_string().contains("unrecognised layout"));
    assert!(matches!(
        open_sequence(empty.path().join("nope")),
        Err(Error::Io { .. })
    ));
}

#[test]
fn tum_bad_lines() {
    // A malformed rgb.txt line refuses the sequence, naming the line.
    let dir = copy_fixture(TUM);
    replace_line(&dir.path().join("rgb.txt"), 4, "1305031102.211214");
    let e = open_sequence(dir.path()).err().unwrap().to_string();
    assert!(e.contains("rgb.txt") && e.contains("line 5"), "{e}");
    // A ground-truth line with NaN keeps the frame with an Err pose naming the line.
    let dir = copy_fixture(TUM);
    replace_line(
        &dir.path().join("groundtruth.txt"),
        4,
        "1305031102.1780 1.0 2.0 nan 0.7071 0.0 0.0 0.7071",
    );
    let seq = open_sequence(dir.path()).unwrap();
    assert_eq!(seq.len(), 3);
    assert_eq!(seq.diagnostics().bad_poses, 1);
    let e = seq.read_frame(0).unwrap_err().to_string();
    assert!(e.contains("groundtruth.txt") && e.contains("line 5"), "{e}");
    // Too few numbers.
    replace_line(
        &dir.path().join("groundtruth.txt"),
        4,
        "1305031102.1780 1.0 2.0 3.0 0.7071",
    );
    let seq = open_sequence(dir.path()).unwrap();
    let e = seq.read_frame(0).unwrap_err().to_string();
    assert!(e.contains("has 4 numbers"), "{e}");
    // cam_params.json next to the files overrides the defaults.
    std::fs::write(
        dir.path().join("cam_params.json"),
        r#"{"camera": {"w": 8, "h": 6, "fx": 5.0, "fy": 5.0, "cx": 3.5, "cy": 2.5}}"#,
    )
    .unwrap();
    let k = open_sequence(dir.path()).unwrap().intrinsics();
    assert_eq!((k.fx, k.cx), (5.0, 3.5));
}

#[test]
fn scannet_malformed_pose_file() {
    let dir = copy_fixture(SCANNET);
    std::fs::write(dir.path().join("pose/2.txt"), "1.0 0.0 0.0\n").unwrap();
    let seq = open_sequence(dir.path()).unwrap();
    assert_eq!(seq.len(), 3);
    assert_eq!(seq.diagnostics().bad_poses, 1);
    let e = seq.read_frame(1).unwrap_err().to_string();
    assert!(e.contains("2.txt") && e.contains("has 3 numbers"), "{e}");
    std::fs::remove_file(dir.path().join("depth/10.png")).unwrap();
    let e = seq.read_frame(2).unwrap_err().to_string();
    assert!(e.contains("10.png"), "{e}");
}

#[test]
fn extra_frame_files_and_frames_without_depth_are_counted() {
    // traj.txt shorter than results/: the extra image is ignored and counted.
    let dir = copy_fixture(HDR);
    let traj = dir.path().join("traj.txt");
    let text = std::fs::read_to_string(&traj).unwrap();
    let two: Vec<&str> = text.lines().take(2).collect();
    std::fs::write(&traj, two.join("\n") + "\n").unwrap();
    let seq = open_sequence(dir.path()).unwrap();
    assert_eq!(seq.len(), 2);
    assert_eq!(seq.diagnostics().unused_frame_files, 1);
    // TUM: without depth .245000, rgb .243211 has no depth within 0.02 s (.226738 is taken
    // by .211214): kept, without depth.
    let dir = copy_fixture(TUM);
    let depth = dir.path().join("depth.txt");
    let text = std::fs::read_to_string(&depth).unwrap();
    let kept: Vec<&str> = text.lines().filter(|l| !l.contains("245000")).collect();
    std::fs::write(&depth, kept.join("\n") + "\n").unwrap();
    let seq = open_sequence(dir.path()).unwrap();
    assert_eq!(seq.len(), 3);
    assert_eq!(seq.diagnostics().without_depth, 1);
    assert!(seq.frame_info(2).unwrap().depth_path.is_none());
    assert!(seq.read_frame(2).unwrap().depth.is_none());
}

#[test]
fn decoding_in_another_thread() {
    let seq: std::sync::Arc<dyn SequenceReader> = open_sequence(fixture(HDR)).unwrap().into();
    let infos: Vec<_> = (0..seq.len()).map(|i| seq.frame_info(i).unwrap().timestamp).collect();
    let s2 = seq.clone();
    let frames = std::thread::spawn(move || (0..s2.len()).map(|i| s2.read_frame(i).unwrap()).collect::<Vec<_>>())
        .join()
        .unwrap();
    assert_eq!(frames.iter().map(|f| f.timestamp).collect::<Vec<_>>(), infos);
}

// ---------------------------------------------------------------------------------------
// Fixture generator (run once; the outputs are committed).

#[test]
#[ignore = "writes the committed fixtures; run once by hand"]
fn generate_fixtures() {
    use image::{ImageBuffer, Luma, Rgb as IRgb};
    let depth16 = |path: PathBuf, w: u32, h: u32, f: &dyn Fn(u32, u32) -> u16| {
        ImageBuffer::<Luma<u16>, _>::from_fn(w, h, |x, y| Luma([f(x, y)]))
            .save(path)
            .unwrap();
    };
    let jpeg = |path: PathBuf, v: u8| {
        let img = ImageBuffer::<IRgb<u8>, _>::from_pixel(8, 6, IRgb([v, v, v]));
        let mut out = std::fs::File::create(path).unwrap();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 100)
            .encode_image(&img)
            .unwrap();
    };

    // matfusion HDR.
    let r = fixture(HDR).join("results");
    std::fs::create_dir_all(&r).unwrap();
    for frame in 0..2u32 {
        let mut img = HdrImage::new(8, 6);
        for y in 0..6 {
            for x in 0..8 {
                img.pixels[(y * 8 + x) as usize] = Rgb::new(x as f32 * 0.5, y as f32 * 0.25, 1.0 + frame as f32);
            }
        }
        let (prec, comp) = if frame == 0 {
            img.pixels[5 * 8 + 7] = Rgb::new(70000.0, 1.0, 1.0);
            img.pixels[5 * 8] = Rgb::new(0.0, -1.0, 1.0);
            (ExrPrecision::Half, ExrCompression::PIZ)
        } else {
            (ExrPrecision::Float, ExrCompression::ZIP16)
        };
        write_exr(r.join(format!("frame{frame:06}.exr")), &img, prec, comp).unwrap();
    }
    let mut png = ImageBuffer::<IRgb<u8>, _>::from_pixel(8, 6, IRgb([40, 80, 120]));
    png.put_pixel(0, 0, IRgb([128, 10, 200]));
    png.put_pixel(1, 0, IRgb([255, 0, 0]));
    png.save(r.join("frame000002.png")).unwrap();
    for frame in 0..3 {
        depth16(r.join(format!("depth{frame:06}.png")), 8, 6, &|x, y| {
            if x + y == 0 {
                0
            } else {
                2000
            }
        });
    }

    // Replica.
    let r = fixture(REPLICA).join("results");
    std::fs::create_dir_all(&r).unwrap();
    jpeg(r.join("frame000000.jpg"), 128);
    jpeg(r.join("frame000001.jpg"), 255);
    for frame in 0..2 {
        depth16(r.join(format!("depth{frame:06}.png")), 8, 6, &|_, _| 13107);
    }

    // TUM.
    let t = fixture(TUM);
    std::fs::create_dir_all(t.join("rgb")).unwrap();
    std::fs::create_dir_all(t.join("depth")).unwrap();
    for ts in ["175304", "211214", "243211", "275326"] {
        ImageBuffer::<IRgb<u8>, _>::from_fn(8, 6, |x, y| {
            IRgb([(x * 30) as u8, (y * 40) as u8, if x == 7 { 255 } else { 100 }])
        })
        .save(t.join(format!("rgb/1305031102.{ts}.png")))
        .unwrap();
    }
    for ts in ["160407", "194330", "226738", "245000"] {
        depth16(t.join(format!("depth/1305031102.{ts}.png")), 8, 6, &|x, y| {
            if x + y == 0 {
                0
            } else {
                5000 + 500 * x as u16
            }
        });
    }

    // ScanNet.
    let s = fixture(SCANNET);
    std::fs::create_dir_all(s.join("color")).unwrap();
    std::fs::create_dir_all(s.join("depth")).unwrap();
    for i in [0, 1, 2, 10] {
        jpeg(s.join(format!("color/{i}.jpg")), 128);
        depth16(s.join(format!("depth/{i}.png")), 4, 3, &|_, _| 1500);
    }
}

/// Timing note (not a benchmark harness): decode a 1200x680 half-float PIZ frame 20 times.
/// Run with `cargo test --release --test integration sequences::time_read_exr -- --ignored --nocapture`.
#[test]
#[ignore = "timing note, run by hand in release"]
fn time_read_exr() {
    let (w, h) = (1200u32, 680u32);
    let mut img = HdrImage::new(w, h);
    let mut state = 0x853c_49e6_748f_ea9bu64;
    for (i, p) in img.pixels.iter_mut().enumerate() {
        // Smooth shading plus a little noise, like a rendered frame.
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let noise = (state >> 40) as f32 / (1u64 << 24) as f32 * 0.05;
        let (x, y) = ((i as u32 % w) as f32 / w as f32, (i as u32 / w) as f32 / h as f32);
        *p = Rgb::new(
            0.2 + x * 3.0 + noise,
            0.5 * y + noise,
            1.0 + (x * y * 10.0).sin() + noise,
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frame.exr");
    for comp in [ExrCompression::PIZ, ExrCompression::RLE, ExrCompression::Uncompressed] {
        write_exr(&path, &img, ExrPrecision::Half, comp).unwrap();
        let size = std::fs::metadata(&path).unwrap().len();
        let _ = matfusion::io::image::read_exr(&path).unwrap(); // warm the page cache
        let n = 20;
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            let back = matfusion::io::image::read_exr(&path).unwrap();
            assert_eq!(back.pixels.len(), (w * h) as usize);
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / n as f64;
        println!("read_exr 1200x680 half {comp:?} ({size} bytes): {ms:.2} ms per frame");
    }
}
