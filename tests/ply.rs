//! Tests of `matfusion::io::ply`. Reader inputs are written byte by byte here, independently
//! of the crate's writer.

#[path = "common/ply_grid.rs"]
mod ply_grid;
use ply_grid::grid_bytes;
use std::path::{Path, PathBuf};

use glam::Vec3;
use matfusion::io::ply::{read_ply, read_ply_with, write_ply, ReadOptions, VertexProperty};
use matfusion::mesh::Mesh;

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Little-endian byte builder.
#[derive(Default)]
struct Le(Vec<u8>);

impl Le {
    fn head(text: &str) -> Le {
        Le(text.as_bytes().to_vec())
    }
    fn f32(&mut self, v: f32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn i32(&mut self, v: i32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn vert(&mut self, p: [f32; 3]) -> &mut Self {
        self.f32(p[0]).f32(p[1]).f32(p[2])
    }
}

/// Unit square, vertices 0..4, plus a second disjoint square 4..8 (shifted in x by 2).
const SQUARES: [[f32; 3]; 8] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [2.0, 0.0, 0.0],
    [3.0, 0.0, 0.0],
    [3.0, 1.0, 0.0],
    [2.0, 1.0, 0.0],
];

fn err_of(p: &Path) -> String {
    read_ply(p).unwrap_err().to_string()
}

#[test]
fn ascii_triangles() {
    let dir = tempfile::tempdir().unwrap();
    let text = "ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty float x\nproperty float y\n\
property float z\nproperty uchar red\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0 255\n1 0 0 0\n1 1 0 0\n0 1 0 7\n3 0 1 2\n3 0 2 3\n";
    let p = write(dir.path(), "tri_ascii.ply", text.as_bytes());
    let m = read_ply(&p).unwrap();
    assert_eq!(m.positions.len(), 4);
    assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.positions[2], Vec3::new(1.0, 1.0, 0.0));
    assert!(m.normals.is_none());
    assert_eq!(m.face_object, vec![0, 0]);
}

#[test]
fn ascii_quads_with_ids_and_normals() {
    let dir = tempfile::tempdir().unwrap();
    let text = "ply\r\nformat ascii 1.0\r\nelement vertex 4\r\nproperty double x\r\nproperty double y\r\n\
property double z\r\nproperty float nx\r\nproperty float ny\r\nproperty float nz\r\nelement face 1\r\n\
property list uchar uint vertex_index\r\nproperty ushort object_id\r\nend_header\r\n\
0 0 0 0 0 2\r\n1 0 0 0 0 1\r\n1 1 0 0 0 1\r\n0 1 0 0 0 1\r\n4 0 1 2 3 42\r\n";
    let p = write(dir.path(), "quad_ascii.ply", text.as_bytes());
    let m = read_ply(&p).unwrap();
    assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.face_object, vec![42, 42]);
    assert_eq!(m.normals.as_ref().unwrap()[0], Vec3::Z);
}

fn quads_header(id: &str, extra_face_prop: bool) -> String {
    let mut h = String::from(
        "ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\n\
property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\n",
    );
    if extra_face_prop {
        h.push_str("property float quality\n");
    }
    h.push_str("property list uchar int vertex_indices\n");
    if !id.is_empty() {
        h.push_str(&format!("property {id} object_id\n"));
    }
    h.push_str("end_header\n");
    h
}

fn quad_vertices(b: &mut Le) {
    for v in SQUARES {
        b.vert(v).u8(1).u8(2).u8(3);
    }
}

#[test]
fn binary_quads_split_and_no_ids_gives_components() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Le::head(&quads_header("", true));
    quad_vertices(&mut b);
    // Second square first: component ids follow first-face order.
    b.f32(0.5).u8(4).i32(4).i32(5).i32(6).i32(7);
    b.f32(0.5).u8(4).i32(0).i32(1).i32(2).i32(3);
    let p = write(dir.path(), "quads.ply", &b.0);
    let m = read_ply(&p).unwrap();
    assert_eq!(m.triangles, vec![[4, 5, 6], [4, 6, 7], [0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.face_object, vec![0, 0, 1, 1]);
    assert_eq!(m.positions[6], Vec3::new(3.0, 1.0, 0.0));
    // Each triangle of a CCW quad faces +z.
    for t in 0..4 {
        assert!((m.face_normal(t) - Vec3::Z).length() < 1e-6);
    }
}

#[test]
fn replica_habitat_ushort_object_id_after_list() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Le::head(&quads_header("ushort", false));
    quad_vertices(&mut b);
    b.u8(4).i32(0).i32(1).i32(2).i32(3).u16(65535);
    b.u8(4).i32(4).i32(5).i32(6).i32(7).u16(17);
    let p = write(dir.path(), "mesh_semantic.ply", &b.0);
    let m = read_ply(&p).unwrap();
    assert_eq!(m.face_object, vec![65535, 65535, 17, 17]);
    assert_eq!(m.triangles.len(), 4);
}

#[test]
fn uchar_and_int_object_ids() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Le::head(&quads_header("uchar", false));
    quad_vertices(&mut b);
    b.u8(4).i32(0).i32(1).i32(2).i32(3).u8(200);
    b.u8(3).i32(4).i32(5).i32(6).u8(3);
    let p = write(dir.path(), "uchar_ids.ply", &b.0);
    let m = read_ply(&p).unwrap();
    assert_eq!(m.face_object, vec![200, 200, 3]);

    let mut b = Le::head(&quads_header("int", true));
    quad_vertices(&mut b);
    b.f32(0.0).u8(4).i32(0).i32(1).i32(2).i32(3).i32(100_000);
    b.f32(0.0).u8(3).i32(4).i32(5).i32(6).i32(0);
    let p = write(dir.path(), "int_ids.ply", &b.0);
    let m = read_ply(&p).unwrap();
    assert_eq!(m.face_object, vec![100_000, 100_000, 0]);

    // Negative ids are refused.
    let mut b = Le::head(&quads_header("int", false));
    quad_vertices(&mut b);
    b.u8(3).i32(0).i32(1).i32(2).i32(-1);
    b.u8(3).i32(4).i32(5).i32(6).i32(0);
    let p = write(dir.path(), "neg_ids.ply", &b.0);
    let e = err_of(&p);
    assert!(e.contains("neg_ids.ply") && e.contains("negative object_id"), "{e}");
}

#[test]
fn normals_doubles_ushort_indices_and_skipped_elements() {
    let dir = tempfile::tempdir().unwrap();
    let h = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\n\
property double z\nproperty float nx\nproperty float ny\nproperty float nz\nelement face 1\n\
property list ushort ushort vertex_indices\nproperty list uchar float texcoord\nelement tristrips 1\n\
property list int int vertex_indices\nend_header\n";
    let mut b = Le::head(h);
    for (p, n) in [
        ([0.5, 0.0, 0.0], [0.0, 0.0, 3.0]),
        ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0]),
    ] {
        b.f64(p[0]).f64(p[1]).f64(p[2]).f32(n[0]).f32(n[1]).f32(n[2]);
    }
    b.u16(3).u16(0).u16(1).u16(2).u8(2).f32(0.1).f32(0.2);
    b.i32(4).i32(0).i32(1).i32(2).i32(-1);
    let p = write(dir.path(), "normals.ply", &b.0);
    let m = read_ply(&p).unwrap();
    assert_eq!(m.positions[0], Vec3::new(0.5, 0.0, 0.0));
    let n = m.normals.unwrap();
    assert_eq!(n[0], Vec3::Z); // normalised by Mesh::new
    assert_eq!(n[1], Vec3::Y);
    assert_eq!(m.triangles, vec![[0, 1, 2]]);
}

#[test]
fn big_endian_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
property float z\nelement face 1\nproperty list uchar int vertex_indices\nproperty short object_id\nend_header\n"
        .to_vec();
    for v in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]] {
        for c in v {
            b.extend_from_slice(&c.to_be_bytes());
        }
    }
    b.push(3);
    for i in [0i32, 1, 2] {
        b.extend_from_slice(&i.to_be_bytes());
    }
    b.extend_from_slice(&300i16.to_be_bytes());
    let p = write(dir.path(), "be.ply", &b);
    let m = read_ply(&p).unwrap();
    assert_eq!(m.positions[2], Vec3::new(0.0, 2.0, 0.0));
    assert_eq!(m.face_object, vec![300]);
}

/// Four triangles over the squares, with `int object_id`; the payload cut after `keep` bytes
/// of the face section.
fn truncated_file(dir: &Path, name: &str, face_bytes: usize) -> PathBuf {
    let mut b = Le::head(&quads_header("int", false).replace("element face 2", "element face 4"));
    quad_vertices(&mut b);
    let start = b.0.len();
    for (k, t) in [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]].iter().enumerate() {
        b.u8(3).i32(t[0]).i32(t[1]).i32(t[2]).i32(k as i32 + 10);
    }
    b.0.truncate(start + face_bytes);
    write(dir, name, &b.0)
}

#[test]
fn truncated_is_an_error_by_default_and_trimmed_when_allowed() {
    let dir = tempfile::tempdir().unwrap();
    // 17 bytes per face: 2 whole faces and part of the third.
    let p = truncated_file(dir.path(), "cut.ply", 17 * 2 + 9);
    let e = err_of(&p);
    assert!(e.contains("cut.ply"), "{e}");
    assert!(e.contains("header promises 4 faces, payload ends after 2"), "{e}");

    let r = read_ply_with(&p, &ReadOptions { allow_truncated: true }).unwrap();
    assert_eq!(r.warnings, 1);
    assert_eq!(r.missing_faces, 2);
    assert_eq!(r.mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(r.mesh.face_object, vec![10, 11]);

    // Nothing of the faces left: an error even when allowed.
    let p = truncated_file(dir.path(), "cut0.ply", 5);
    let e = read_ply_with(&p, &ReadOptions { allow_truncated: true })
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut0.ply") && e.contains("payload ends after 0"), "{e}");

    // A whole file is read the same way with both options, without warnings.
    let p = truncated_file(dir.path(), "whole.ply", 17 * 4);
    let r = read_ply_with(&p, &ReadOptions { allow_truncated: true }).unwrap();
    assert_eq!((r.warnings, r.missing_faces, r.mesh.triangles.len()), (0, 0, 4));
}

#[test]
fn truncated_vertices_are_always_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Le::head(&quads_header("", false));
    quad_vertices(&mut b);
    b.0.truncate(b.0.len() - 20);
    let p = write(dir.path(), "vcut.ply", &b.0);
    for allow in [false, true] {
        let e = read_ply_with(&p, &ReadOptions { allow_truncated: allow })
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("vcut.ply") && e.contains("header promises 8 vertices, payload ends after 6"),
            "{e}"
        );
    }
}

#[test]
fn truncated_ascii() {
    let dir = tempfile::tempdir().unwrap();
    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
element face 3\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 2 1 0\n";
    let p = write(dir.path(), "cut_ascii.ply", text.as_bytes());
    let e = err_of(&p);
    assert!(
        e.contains("cut_ascii.ply") && e.contains("header promises 3 faces, payload ends after 2"),
        "{e}"
    );
    let r = read_ply_with(&p, &ReadOptions { allow_truncated: true }).unwrap();
    assert_eq!((r.warnings, r.mesh.triangles.len()), (1, 2));
}

#[test]
fn malformed_files_name_the_file_and_the_fault() {
    let dir = tempfile::tempdir().unwrap();

    let mut b = Le::head(&quads_header("", false));
    quad_vertices(&mut b);
    b.u8(4).i32(0).i32(1).i32(2).i32(3);
    b.u8(4).i32(4).i32(5).i32(6).i32(8);
    let e = err_of(&write(dir.path(), "range.ply", &b.0));
    assert!(
        e.contains("range.ply") && e.contains("face 1 has vertex index 8 out of range (8 vertices)"),
        "{e}"
    );

    let mut b = Le::head(&quads_header("", false));
    quad_vertices(&mut b);
    b.u8(4).i32(0).i32(-1).i32(2).i32(3);
    b.u8(4).i32(4).i32(5).i32(6).i32(7);
    let e = err_of(&write(dir.path(), "negative.ply", &b.0));
    assert!(e.contains("negative.ply") && e.contains("out of range"), "{e}");

    let mut b = Le::head(&quads_header("", false));
    for (i, v) in SQUARES.iter().enumerate() {
        let x = if i == 5 { f32::NAN } else { v[0] };
        b.vert([x, v[1], v[2]]).u8(0).u8(0).u8(0);
    }
    b.u8(4).i32(0).i32(1).i32(2).i32(3);
    b.u8(4).i32(4).i32(5).i32(6).i32(7);
    let e = err_of(&write(dir.path(), "nan.ply", &b.0));
    assert!(
        e.contains("nan.ply") && e.contains("vertex 5 has a non-finite position"),
        "{e}"
    );

    let mut b = Le::head(&quads_header("", false));
    quad_vertices(&mut b);
    b.u8(2).i32(0).i32(1);
    b.u8(4).i32(4).i32(5).i32(6).i32(7);
    let e = err_of(&write(dir.path(), "two.ply", &b.0));
    assert!(
        e.contains("two.ply") && e.contains("face 0 has 2 vertex indices, need at least 3"),
        "{e}"
    );

    let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
element face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n";
    let e = err_of(&write(dir.path(), "nofaces.ply", text.as_bytes()));
    assert!(e.contains("nofaces.ply") && e.contains("no faces"), "{e}");

    let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n";
    let e = err_of(&write(dir.path(), "noface_el.ply", text.as_bytes()));
    assert!(e.contains("noface_el.ply") && e.contains("no faces"), "{e}");

    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float z\n\
element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0\n1 0\n0 1\n3 0 1 2\n";
    let e = err_of(&write(dir.path(), "noy.ply", text.as_bytes()));
    assert!(e.contains("noy.ply") && e.contains("no 'y' property"), "{e}");

    let e = err_of(&write(
        dir.path(),
        "garbage.ply",
        b"\x89PNG\r\n\x1a\n not a ply file at all",
    ));
    assert!(e.contains("garbage.ply") && e.contains("unparsable header"), "{e}");
    let e = err_of(&write(
        dir.path(),
        "badline.ply",
        b"ply\nformat ascii 1.0\nelement vertex three\nend_header\n",
    ));
    assert!(e.contains("badline.ply") && e.contains("unparsable header"), "{e}");
    let e = err_of(&write(dir.path(), "empty.ply", b""));
    assert!(e.contains("empty.ply") && e.contains("unparsable header"), "{e}");

    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n";
    let e = err_of(&write(dir.path(), "badnum.ply", text.as_bytes()));
    assert!(e.contains("badnum.ply") && e.contains("line 11"), "{e}");

    let e = read_ply(&dir.path().join("missing.ply")).unwrap_err().to_string();
    assert!(e.contains("missing.ply"), "{e}");
}

#[test]
fn write_read_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let positions: Vec<Vec3> = SQUARES.iter().map(|v| Vec3::from_array(*v)).collect();
    let normals = Some(vec![Vec3::Z; 8]);
    let tris = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
    let mesh = Mesh::new(positions, normals, tris, Some(vec![3, 3, 9, 1_000_000])).unwrap();
    let albedo: Vec<f32> = (0..8).map(|i| i as f32 / 8.0).collect();
    let red: Vec<u8> = (0..8).map(|i| i * 30).collect();
    let props = [
        VertexProperty::Float {
            name: "albedo_r",
            values: &albedo,
        },
        VertexProperty::Uchar {
            name: "red",
            values: &red,
        },
    ];
    let p = dir.path().join("out.ply");
    write_ply(&p, &mesh, &props, true).unwrap();
    assert!(!dir.path().join("out.ply.tmp").exists());
    let back = read_ply(&p).unwrap();
    assert_eq!(back.positions, mesh.positions);
    assert_eq!(back.normals, mesh.normals);
    assert_eq!(back.triangles, mesh.triangles);
    assert_eq!(back.face_object, mesh.face_object);

    // Extra properties sit where the header says: check the bytes of vertex 3.
    let bytes = std::fs::read(&p).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    assert!(text.contains("property float albedo_r\nproperty uchar red\n"));
    let start = text.find("end_header\n").unwrap() + "end_header\n".len();
    let v3 = &bytes[start + 3 * 29..start + 4 * 29];
    assert_eq!(f32::from_le_bytes(v3[24..28].try_into().unwrap()), 3.0 / 8.0);
    assert_eq!(v3[28], 90);

    // Without ids, the reader falls back to connected components.
    write_ply(&p, &mesh, &[], false).unwrap();
    assert_eq!(read_ply(&p).unwrap().face_object, vec![0, 0, 1, 1]);

    // Wrong lengths are refused.
    let short = [VertexProperty::Float {
        name: "a",
        values: &albedo[..3],
    }];
    let e = write_ply(&p, &mesh, &short, false).unwrap_err().to_string();
    assert!(e.contains("out.ply") && e.contains("3 values for 8 vertices"), "{e}");
}

#[test]
fn million_quads() {
    let dir = tempfile::tempdir().unwrap();
    let n = 1000;
    let p = write(dir.path(), "grid.ply", &grid_bytes(n, true));
    let m = read_ply(&p).unwrap();
    assert_eq!(m.positions.len(), 1001 * 1001);
    assert_eq!(m.triangles.len(), 2_000_000);
    assert_eq!(m.face_object.len(), 2_000_000);
    assert_eq!(m.positions[0], Vec3::new(0.0, 0.0, 0.5));
    assert_eq!(m.positions[1001 * 1001 - 1], Vec3::new(10.0, 10.0, 0.5));
    assert_eq!(m.positions[1001 * 3 + 7], Vec3::new(0.07, 0.03, 0.5));
    // Quad (i=7, j=3): vertices v, v+1, w+1, w.
    let q = 3 * n + 7;
    let v = (3 * 1001 + 7) as u32;
    assert_eq!(m.triangles[2 * q], [v, v + 1, v + 1002]);
    assert_eq!(m.triangles[2 * q + 1], [v, v + 1002, v + 1001]);
    assert_eq!(m.face_object[2 * q + 1], 3);
    assert_eq!(*m.face_object.last().unwrap(), 999);
    let area: f32 = (0..m.triangles.len()).step_by(9973).map(|t| m.face_area(t)).sum();
    assert!(area > 0.0);
}
