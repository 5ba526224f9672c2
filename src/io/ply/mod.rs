//! PLY meshes: a reader for binary (little and big endian) and ASCII files, and a binary
//! little endian writer with per-vertex extra properties.
//!
//! # What is read
//! - `vertex` element: `x y z` (any numeric type; required) and optionally `nx ny nz`
//!   (all three, else none). Every other vertex property (colours, ...) is skipped.
//! - `face` element: a `vertex_indices` (or `vertex_index`) list with any integer count type
//!   and any integer index type, and optionally a scalar integer `object_id` of any integer
//!   type (`char`/`uchar`/`short`/`ushort`/`int`/`uint`), before or after the list (Replica's
//!   habitat `mesh_semantic.ply` has `ushort object_id` after the list). Other face properties
//!   are skipped.
//! - Every other element (`tristrips`, `edge`, ...) is skipped.
//!
//! Triangles are kept as they are; a face with `n > 3` indices is fanned around its first
//! corner, `(0,1,2), (0,2,3), ..., (0,n-2,n-1)`, so a quad becomes `(0,1,2),(0,2,3)`. All
//! triangles of a face share the face's object id. Without an `object_id` property,
//! [`Mesh::new`] assigns one object per connected component of faces sharing vertices
//! ([`crate::mesh::connected_component_ids`]). A negative `object_id` is an error. Bytes
//! (binary) or non-blank lines (ASCII) after the last element are ignored with a warning.
//!
//! # Truncated files
//! By default a payload that ends before the header's promised element counts is an error
//! naming the element, the promised count and how many whole records were present. With
//! [`ReadOptions::allow_truncated`] a payload that ends inside the `face` element is trimmed
//! to the whole faces present (at least one), and a payload that ends inside an element that
//! is not needed (for example `tristrips`) is ignored; each such trim logs a `log::warn!` and
//! counts in [`PlyRead::warnings`]. A truncated `vertex` element is always an error.
//!
//! # Implementation
//! The header is parsed with `ply-rs-bw` (`header.rs` turns it into a plan of what to read).
//! ASCII payloads (`ascii.rs`) are parsed line by line with `ply-rs-bw` into small
//! `PropertyAccess` structs. Binary payloads (`binary.rs`) are read directly from the file's
//! bytes (one read of the whole file, then byte slices): that keeps exact counts of whole
//! records for the truncation messages, and is some 20 times faster than `ply-rs-bw`'s
//! generic `DefaultElement` (a 1M-quad file in about 0.1 s in release). `read.rs` holds what
//! both payload readers share and the faults of a file; `write.rs` the writer.

use std::path::Path;

use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};

use crate::error::{Error, Result};
use crate::mesh::Mesh;

mod ascii;
mod binary;
mod header;
mod read;
mod write;

pub use write::{write_ply, VertexProperty};

/// Options of [`read_ply_with`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Accept a payload that ends inside the `face` element (or inside an element that is
    /// not used) and keep the whole faces present, with a warning. Default `false`: such a
    /// file is an error.
    pub allow_truncated: bool,
}

/// The result of [`read_ply_with`]: the mesh and what had to be forgiven to read it.
#[derive(Clone, Debug)]
pub struct PlyRead {
    /// The mesh read.
    pub mesh: Mesh,
    /// Number of warnings logged while reading (truncation trims, trailing bytes).
    pub warnings: usize,
    /// Faces the header promised but the payload did not hold (0 unless truncated).
    pub missing_faces: usize,
}

/// Reads a PLY mesh (binary little/big endian or ASCII) with default [`ReadOptions`]:
/// a truncated payload is an error. See the module documentation for what is read, how
/// polygons are split and how object ids are assigned when the file has none.
///
/// Errors ([`Error::Mesh`] or [`Error::Io`]) name the file and the fault: unparsable header,
/// missing `x`/`y`/`z`, truncated payload, face with fewer than 3 indices, index out of
/// range, non-finite position, no faces.
pub fn read_ply(path: &Path) -> Result<Mesh> {
    read_ply_with(path, &ReadOptions::default()).map(|r| r.mesh)
}

/// Reads a PLY mesh like [`read_ply`], with options (see [`ReadOptions`] and the module
/// documentation on truncated files). Returns the mesh with a warning count.
pub fn read_ply_with(path: &Path, opts: &ReadOptions) -> Result<PlyRead> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    read::parse_ply(&bytes, opts).map_err(|e| Error::Mesh {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Reads the per-vertex linear albedo of a published `albedo.ply` (float properties
/// `albedo_r`, `albedo_g`, `albedo_b`, one triple per vertex). Errors ([`Error::Mesh`]) name
/// the file: unparsable, no vertex element, a vertex without the three properties or with a
/// non-finite or negative value.
pub fn read_vertex_albedo(path: &Path) -> Result<Vec<crate::Rgb>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let err = |reason: String| Error::Mesh {
        path: path.to_path_buf(),
        reason,
    };
    let mut reader = std::io::BufReader::new(bytes.as_slice());
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut reader)
        .map_err(|e| err(format!("unparsable: {e}")))?;
    let vertices = ply
        .payload
        .get("vertex")
        .ok_or_else(|| err("no 'vertex' element".into()))?;
    vertices
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let mut c = [0f32; 3];
            for (k, name) in ["albedo_r", "albedo_g", "albedo_b"].iter().enumerate() {
                c[k] = match v.get(*name) {
                    Some(Property::Float(x)) => *x,
                    Some(Property::Double(x)) => *x as f32,
                    Some(_) => return Err(err(format!("vertex {i}: '{name}' is not a float"))),
                    None => return Err(err(format!("vertex {i} has no '{name}' property"))),
                };
                if !(c[k].is_finite() && c[k] >= 0.0) {
                    return Err(err(format!("vertex {i}: '{name}' = {} is not a finite albedo", c[k])));
                }
            }
            Ok(crate::Rgb::from_array(c))
        })
        .collect()
}
