//! Reading a file's bytes into a mesh: the header's plan, then the payload reader of its
//! encoding, and what the readers share (collecting vertices and faces, index and id checks,
//! the handling of a truncated payload, the faults of a file).

use glam::Vec3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{DefaultElement, ElementDef, Encoding};

use super::header::{plan, Plan, Role};
use super::{ascii, binary, PlyRead, ReadOptions};
use crate::mesh::Mesh;

/// What the payload readers collect.
#[derive(Default)]
pub(super) struct Collected {
    pub(super) positions: Vec<Vec3>,
    pub(super) normals: Vec<Vec3>,
    pub(super) triangles: Vec<[u32; 3]>,
    pub(super) ids: Vec<u32>,
    /// Faces read whole so far.
    pub(super) faces_read: usize,
    warnings: usize,
}

impl Collected {
    /// Empty, with room for the header's counts (capped: they are not trusted).
    pub(super) fn with_capacity(plan: &Plan) -> Self {
        let nv = plan.num_vertices.min(1 << 26);
        let nt = plan.num_faces.min(1 << 26);
        Collected {
            positions: Vec::with_capacity(nv),
            normals: Vec::with_capacity(if plan.has_normals { nv } else { 0 }),
            triangles: Vec::with_capacity(nt),
            ids: Vec::with_capacity(if plan.has_ids { nt } else { 0 }),
            ..Default::default()
        }
    }

    /// Fans the polygon `idx` (already range-checked) into triangles.
    #[inline]
    pub(super) fn push_polygon(&mut self, idx: &[u32]) {
        for k in 1..idx.len() - 1 {
            self.triangles.push([idx[0], idx[k], idx[k + 1]]);
        }
    }

    /// Logs a warning and counts it.
    pub(super) fn warn(&mut self, msg: String) {
        log::warn!("{msg}");
        self.warnings += 1;
    }

    /// The mesh of what was collected.
    pub(super) fn finish(self, plan: &Plan) -> Result<PlyRead, PlyError> {
        let Collected {
            positions,
            normals,
            triangles,
            ids,
            faces_read,
            warnings,
        } = self;
        let normals = plan.has_normals.then_some(normals);
        let ids = plan.has_ids.then_some(ids);
        let mesh = Mesh::new(positions, normals, triangles, ids).map_err(PlyError::Mesh)?;
        Ok(PlyRead {
            mesh,
            warnings,
            missing_faces: plan.num_faces - faces_read,
        })
    }
}

/// What is wrong with a PLY file: the faults [`super::read_ply`] reports, each as the reason
/// of an [`crate::Error::Mesh`] that names the file.
#[derive(Debug)]
pub(super) enum PlyError {
    /// The header could not be parsed.
    Header(ply_rs_bw::parser::ParseError),
    /// The header declares no `vertex` element.
    NoVertexElement,
    /// The header declares no `face` element.
    NoFaceElement,
    /// The header declares a `face` element with no records.
    NoFaceRecords,
    /// A required vertex coordinate (`x`, `y` or `z`) is missing.
    MissingCoordinate(&'static str),
    /// A vertex coordinate is a list.
    CoordinateIsList(&'static str),
    /// The `face` element has no index list.
    NoIndexList,
    /// The index list (named) is not a list of integers; its type as the header gives it.
    IndexListType(&'static str, String),
    /// `object_id` is not a scalar integer; its type as the header gives it.
    ObjectIdType(String),
    /// An ASCII payload that is not UTF-8.
    NotText(std::str::Utf8Error),
    /// An ASCII line (1-based, counting the header) that does not parse as record `record`
    /// of element `element`.
    Line {
        /// Line number in the file.
        line: usize,
        /// The element's name.
        element: String,
        /// The record's index within its element.
        record: usize,
        /// The parser's complaint.
        source: ply_rs_bw::parser::ParseError,
    },
    /// A face with fewer than three indices.
    TooFewIndices {
        /// The face's index.
        face: usize,
        /// Its number of indices.
        count: i64,
    },
    /// A face index that is negative or not below the vertex count.
    IndexOutOfRange {
        /// The face's index.
        face: usize,
        /// The index.
        index: i64,
        /// The number of vertices.
        vertices: usize,
    },
    /// A negative `object_id`.
    NegativeObjectId {
        /// The face's index.
        face: usize,
        /// The id.
        id: i64,
    },
    /// The payload ends before the header's count of an element.
    Truncated {
        /// The element, as a plural noun ("faces", "'tristrips' elements").
        what: String,
        /// The header's count.
        promised: usize,
        /// Whole records present.
        got: usize,
        /// Truncated faces were allowed, but not one whole face is there.
        nothing_kept: bool,
    },
    /// The mesh read is not valid ([`Mesh::new`]'s reason).
    Mesh(crate::mesh::MeshError),
}

impl std::fmt::Display for PlyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlyError::Header(e) => write!(f, "unparsable header: {e}"),
            PlyError::NoVertexElement => f.write_str("header has no 'vertex' element"),
            PlyError::NoFaceElement => f.write_str("no faces: header has no 'face' element"),
            PlyError::NoFaceRecords => f.write_str("no faces: header declares 0 faces"),
            PlyError::MissingCoordinate(n) => write!(f, "vertex element has no '{n}' property (x, y, z are required)"),
            PlyError::CoordinateIsList(n) => write!(f, "vertex property '{n}' is a list, expected a number"),
            PlyError::NoIndexList => f.write_str("face element has no 'vertex_indices' (or 'vertex_index') property"),
            PlyError::IndexListType(name, t) => {
                write!(f, "face property '{name}' has type {t}, expected a list of integers")
            }
            PlyError::ObjectIdType(t) => write!(f, "face property 'object_id' has type {t}, expected a scalar integer"),
            PlyError::NotText(e) => write!(f, "ASCII payload is not valid text: {e}"),
            PlyError::Line {
                line,
                element,
                record,
                source,
            } => write!(f, "line {line} ({element} {record}): {source}"),
            PlyError::TooFewIndices { face, count } => {
                write!(f, "face {face} has {count} vertex indices, need at least 3")
            }
            PlyError::IndexOutOfRange { face, index, vertices } => {
                write!(
                    f,
                    "face {face} has vertex index {index} out of range ({vertices} vertices)"
                )
            }
            PlyError::NegativeObjectId { face, id } => write!(f, "face {face} has negative object_id {id}"),
            PlyError::Truncated {
                what,
                promised,
                got,
                nothing_kept,
            } => {
                write!(
                    f,
                    "truncated payload: header promises {promised} {what}, payload ends after {got}"
                )?;
                if *nothing_kept {
                    f.write_str(" (no whole face to keep)")?;
                }
                Ok(())
            }
            PlyError::Mesh(reason) => write!(f, "{reason}"),
        }
    }
}

/// Face `face`'s vertex index `v`, checked against the vertex count `nv`.
pub(super) fn check_index(face: usize, v: i64, nv: usize) -> Result<u32, PlyError> {
    if v < 0 || v as u64 >= nv as u64 {
        Err(PlyError::IndexOutOfRange {
            face,
            index: v,
            vertices: nv,
        })
    } else {
        Ok(v as u32)
    }
}

/// Face `face`'s object id `v`, checked to be non-negative.
pub(super) fn check_id(face: usize, v: i64) -> Result<u32, PlyError> {
    u32::try_from(v).map_err(|_| PlyError::NegativeObjectId { face, id: v })
}

/// The plural noun of an element in messages.
fn element_noun(def: &ElementDef, role: Role) -> String {
    match role {
        Role::Vertex => "vertices".into(),
        Role::Face => "faces".into(),
        Role::Other => format!("'{}' elements", def.name),
    }
}

/// A payload that ended after `got` whole records of element `ei` of `plan`: an error, or,
/// with [`ReadOptions::allow_truncated`], when the element is not `vertex`, no element needed
/// later follows and (for `face`) at least one whole face is there, the mesh of what was read,
/// with a warning.
pub(super) fn truncation(
    mut out: Collected,
    plan: &Plan,
    ei: usize,
    got: usize,
    opts: &ReadOptions,
) -> Result<PlyRead, PlyError> {
    let el = &plan.elems[ei];
    let err = |nothing_kept| PlyError::Truncated {
        what: element_noun(el.def, el.role),
        promised: el.def.count,
        got,
        nothing_kept,
    };
    let needed_later = plan.elems[ei + 1..].iter().any(|e| e.role != Role::Other);
    if !opts.allow_truncated || el.role == Role::Vertex || needed_later {
        return Err(err(false));
    }
    if el.role == Role::Face && got == 0 {
        return Err(err(true));
    }
    out.warn(format!("{}; keeping what is there", err(false)));
    out.finish(plan)
}

/// Reads a whole PLY file from its bytes.
pub(super) fn parse_ply(bytes: &[u8], opts: &ReadOptions) -> Result<PlyRead, PlyError> {
    let mut reader = Reader::new(bytes);
    let header = Parser::<DefaultElement>::new()
        .read_header(&mut reader)
        .map_err(PlyError::Header)?;
    let payload: &[u8] = reader.get_ref();
    let header_len = bytes.len() - payload.len();
    let plan = plan(&header)?;
    if plan.num_faces == 0 {
        return Err(PlyError::NoFaceRecords);
    }
    match header.encoding {
        Encoding::Ascii => {
            let header_lines = bytes[..header_len].iter().filter(|&&b| b == b'\n').count();
            ascii::read_ascii(payload, header_lines, &plan, opts)
        }
        Encoding::BinaryLittleEndian => binary::read_binary(payload, false, &plan, opts),
        Encoding::BinaryBigEndian => binary::read_binary(payload, true, &plan, opts),
    }
}
