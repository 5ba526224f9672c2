//! The writer: binary little endian PLY with optional normals, extra per-vertex properties
//! and per-face object ids, written to a temporary file and renamed into place.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::mesh::Mesh;

/// One extra per-vertex property for [`write_ply`]; `values` has one entry per vertex.
#[derive(Clone, Copy, Debug)]
pub enum VertexProperty<'a> {
    /// A `float` property, for example `albedo_r`.
    Float {
        /// Property name in the header.
        name: &'a str,
        /// One value per vertex.
        values: &'a [f32],
    },
    /// A `uchar` property, for example `red`.
    Uchar {
        /// Property name in the header.
        name: &'a str,
        /// One value per vertex.
        values: &'a [u8],
    },
}

impl VertexProperty<'_> {
    /// The property's name in the header.
    fn name(&self) -> &str {
        match self {
            VertexProperty::Float { name, .. } | VertexProperty::Uchar { name, .. } => name,
        }
    }
    /// Its number of values.
    fn len(&self) -> usize {
        match self {
            VertexProperty::Float { values, .. } => values.len(),
            VertexProperty::Uchar { values, .. } => values.len(),
        }
    }
}

/// Writes `mesh` as binary little endian PLY: `float x y z`, `float nx ny nz` when the mesh
/// has normals, then `vertex_props` in order (each with one value per vertex), and faces as
/// `list uchar int vertex_indices`, followed by `int object_id` when `face_object_id` is
/// true. The file is written to `<path>.tmp` and renamed onto `path`, so readers never see
/// a half-written file.
///
/// Errors: a property whose length is not the vertex count, an empty or whitespace-holding
/// property name, a name that repeats a standard one, more vertices or object ids than
/// `int` holds, and IO errors.
pub fn write_ply(path: &Path, mesh: &Mesh, vertex_props: &[VertexProperty], face_object_id: bool) -> Result<()> {
    let names = check_properties(path, mesh, vertex_props, face_object_id)?;
    let head = header(mesh, vertex_props, face_object_id);
    let buf = payload(head, mesh, vertex_props, names.len(), face_object_id);
    write_atomic(path, &buf)
}

/// The vertex property names of the file (standard ones first), after checking that the
/// extra properties and the mesh can be written (see [`write_ply`]'s errors).
fn check_properties<'a>(
    path: &Path,
    mesh: &Mesh,
    vertex_props: &'a [VertexProperty],
    face_object_id: bool,
) -> Result<Vec<&'a str>> {
    let bad = |reason: String| Error::Mesh {
        path: path.to_path_buf(),
        reason,
    };
    let nv = mesh.positions.len();
    let mut names: Vec<&str> = vec!["x", "y", "z"];
    if mesh.normals.is_some() {
        names.extend(["nx", "ny", "nz"]);
    }
    for p in vertex_props {
        let name = p.name();
        if name.is_empty() || name.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(bad(format!("invalid vertex property name {name:?}")));
        }
        if names.contains(&name) {
            return Err(bad(format!("vertex property '{name}' given twice")));
        }
        if p.len() != nv {
            return Err(bad(format!(
                "vertex property '{name}' has {} values for {nv} vertices",
                p.len()
            )));
        }
        names.push(name);
    }
    if nv > i32::MAX as usize {
        return Err(bad(format!("{nv} vertices do not fit PLY 'int' indices")));
    }
    if face_object_id {
        if let Some(id) = mesh.face_object.iter().find(|&&id| id > i32::MAX as u32) {
            return Err(bad(format!("object id {id} does not fit PLY 'int'")));
        }
    }
    Ok(names)
}

/// The header text, `ply` to `end_header`.
fn header(mesh: &Mesh, vertex_props: &[VertexProperty], face_object_id: bool) -> String {
    let mut head = String::new();
    head.push_str("ply\nformat binary_little_endian 1.0\ncomment written by matfusion\n");
    head.push_str(&format!("element vertex {}\n", mesh.positions.len()));
    for n in ["x", "y", "z"] {
        head.push_str(&format!("property float {n}\n"));
    }
    if mesh.normals.is_some() {
        for n in ["nx", "ny", "nz"] {
            head.push_str(&format!("property float {n}\n"));
        }
    }
    for p in vertex_props {
        let t = match p {
            VertexProperty::Float { .. } => "float",
            VertexProperty::Uchar { .. } => "uchar",
        };
        head.push_str(&format!("property {t} {}\n", p.name()));
    }
    head.push_str(&format!("element face {}\n", mesh.triangles.len()));
    head.push_str("property list uchar int vertex_indices\n");
    if face_object_id {
        head.push_str("property int object_id\n");
    }
    head.push_str("end_header\n");
    head
}

/// The whole file: `head`, then the vertex records (`num_props` properties each), then the
/// face records.
fn payload(
    head: String,
    mesh: &Mesh,
    vertex_props: &[VertexProperty],
    num_props: usize,
    face_object_id: bool,
) -> Vec<u8> {
    let nv = mesh.positions.len();
    let vsize = 4 * num_props
        - vertex_props
            .iter()
            .filter(|p| matches!(p, VertexProperty::Uchar { .. }))
            .count()
            * 3;
    let fsize = 13 + if face_object_id { 4 } else { 0 };
    let mut buf = Vec::with_capacity(head.len() + nv * vsize + mesh.triangles.len() * fsize);
    buf.extend_from_slice(head.as_bytes());
    for (i, p) in mesh.positions.iter().enumerate() {
        for c in p.to_array() {
            buf.extend_from_slice(&c.to_le_bytes());
        }
        if let Some(n) = &mesh.normals {
            for c in n[i].to_array() {
                buf.extend_from_slice(&c.to_le_bytes());
            }
        }
        for p in vertex_props {
            match p {
                VertexProperty::Float { values, .. } => buf.extend_from_slice(&values[i].to_le_bytes()),
                VertexProperty::Uchar { values, .. } => buf.push(values[i]),
            }
        }
    }
    for (t, tri) in mesh.triangles.iter().enumerate() {
        buf.push(3);
        for &v in tri {
            buf.extend_from_slice(&(v as i32).to_le_bytes());
        }
        if face_object_id {
            buf.extend_from_slice(&(mesh.face_object[t] as i32).to_le_bytes());
        }
    }
    buf
}
