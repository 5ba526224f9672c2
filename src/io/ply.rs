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
//! The header is parsed with `ply-rs-bw`. ASCII payloads are parsed line by line with
//! `ply-rs-bw` into small [`PropertyAccess`] structs. Binary payloads are read directly from
//! the file's bytes (one read of the whole file, then byte slices); that keeps exact counts
//! of whole records for the truncation messages and reads a 1M-quad file (1M vertices, 2M
//! triangles) in about 0.1 s in release, about as fast as `ply-rs-bw`'s `PropertyAccess`
//! path and some 20 times faster than its generic `DefaultElement`.

use std::io::Write;
use std::path::{Path, PathBuf};

use glam::Vec3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    DefaultElement, ElementDef, Encoding, Header, Property, PropertyAccess, PropertyAccessResult, PropertyType,
    ScalarType,
};

use crate::error::{Error, Result};
use crate::mesh::Mesh;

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
    fn name(&self) -> &str {
        match self {
            VertexProperty::Float { name, .. } | VertexProperty::Uchar { name, .. } => name,
        }
    }
    fn len(&self) -> usize {
        match self {
            VertexProperty::Float { values, .. } => values.len(),
            VertexProperty::Uchar { values, .. } => values.len(),
        }
    }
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
    parse_ply(&bytes, opts).map_err(|reason| Error::Mesh {
        path: path.to_path_buf(),
        reason,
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

// ---------------------------------------------------------------------------------------
// Header analysis
// ---------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn from_ply(t: &ScalarType) -> Scalar {
        match t {
            ScalarType::Char => Scalar::I8,
            ScalarType::UChar => Scalar::U8,
            ScalarType::Short => Scalar::I16,
            ScalarType::UShort => Scalar::U16,
            ScalarType::Int => Scalar::I32,
            ScalarType::UInt => Scalar::U32,
            ScalarType::Float => Scalar::F32,
            ScalarType::Double => Scalar::F64,
        }
    }
    #[inline]
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_int(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Copy, Debug)]
enum Prop {
    Scalar(Scalar),
    /// (count type, item type)
    List(Scalar, Scalar),
}

/// What a property is used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    Skip,
    /// Vertex component 0..6 = x, y, z, nx, ny, nz.
    Vert(usize),
    Indices,
    ObjectId,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Vertex,
    Face,
    Other,
}

struct ElemPlan<'h> {
    def: &'h ElementDef,
    role: Role,
    props: Vec<(Prop, Slot)>,
}

struct Plan<'h> {
    elems: Vec<ElemPlan<'h>>,
    num_vertices: usize,
    num_faces: usize,
    has_normals: bool,
    has_ids: bool,
}

const VERT_NAMES: [&str; 6] = ["x", "y", "z", "nx", "ny", "nz"];

fn plan(header: &Header) -> std::result::Result<Plan<'_>, String> {
    let vdef = header.elements.get("vertex").ok_or("header has no 'vertex' element")?;
    let fdef = header
        .elements
        .get("face")
        .ok_or("no faces: header has no 'face' element")?;
    for n in &VERT_NAMES[..3] {
        match vdef.properties.get(*n) {
            None => return Err(format!("vertex element has no '{n}' property (x, y, z are required)")),
            Some(p) if !matches!(p.data_type, PropertyType::Scalar(_)) => {
                return Err(format!("vertex property '{n}' is a list, expected a number"))
            }
            _ => {}
        }
    }
    let has_normals = VERT_NAMES[3..].iter().all(|n| {
        matches!(
            vdef.properties.get(*n).map(|p| &p.data_type),
            Some(PropertyType::Scalar(_))
        )
    });
    let index_name = ["vertex_indices", "vertex_index"]
        .into_iter()
        .find(|n| fdef.properties.contains_key(*n))
        .ok_or("face element has no 'vertex_indices' (or 'vertex_index') property")?;
    match &fdef.properties[index_name].data_type {
        PropertyType::List(c, i) if Scalar::from_ply(c).is_int() && Scalar::from_ply(i).is_int() => {}
        t => {
            return Err(format!(
                "face property '{index_name}' has type {t:?}, expected a list of integers"
            ))
        }
    }
    let has_ids = match fdef.properties.get("object_id").map(|p| &p.data_type) {
        None => false,
        Some(PropertyType::Scalar(s)) if Scalar::from_ply(s).is_int() => true,
        Some(t) => {
            return Err(format!(
                "face property 'object_id' has type {t:?}, expected a scalar integer"
            ))
        }
    };
    let mut elems = Vec::with_capacity(header.elements.len());
    for (name, def) in &header.elements {
        let role = match name.as_str() {
            "vertex" => Role::Vertex,
            "face" => Role::Face,
            _ => Role::Other,
        };
        let props = def
            .properties
            .iter()
            .map(|(pname, p)| {
                let prop = match &p.data_type {
                    PropertyType::Scalar(s) => Prop::Scalar(Scalar::from_ply(s)),
                    PropertyType::List(c, i) => Prop::List(Scalar::from_ply(c), Scalar::from_ply(i)),
                };
                let slot = match role {
                    Role::Vertex => match VERT_NAMES.iter().position(|n| n == pname) {
                        Some(k) if k < 3 || has_normals => Slot::Vert(k),
                        _ => Slot::Skip,
                    },
                    Role::Face if pname == index_name => Slot::Indices,
                    Role::Face if pname == "object_id" => Slot::ObjectId,
                    _ => Slot::Skip,
                };
                (prop, slot)
            })
            .collect();
        elems.push(ElemPlan { def, role, props });
    }
    Ok(Plan {
        elems,
        num_vertices: vdef.count,
        num_faces: fdef.count,
        has_normals,
        has_ids,
    })
}

// ---------------------------------------------------------------------------------------
// Shared assembly
// ---------------------------------------------------------------------------------------

/// What the payload readers collect.
#[derive(Default)]
struct Collected {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    ids: Vec<u32>,
    faces_read: usize,
    warnings: usize,
}

impl Collected {
    fn with_capacity(plan: &Plan) -> Self {
        // Cap the reservations: the header's counts are not trusted.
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
    fn push_polygon(&mut self, idx: &[u32]) {
        for k in 1..idx.len() - 1 {
            self.triangles.push([idx[0], idx[k], idx[k + 1]]);
        }
    }

    fn warn(&mut self, msg: String) {
        log::warn!("{msg}");
        self.warnings += 1;
    }

    fn finish(self, plan: &Plan) -> std::result::Result<PlyRead, String> {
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
        let mesh = Mesh::new(positions, normals, triangles, ids)?;
        Ok(PlyRead {
            mesh,
            warnings,
            missing_faces: plan.num_faces - faces_read,
        })
    }
}

fn check_index(face: usize, v: i64, nv: usize) -> std::result::Result<u32, String> {
    if v < 0 || v as u64 >= nv as u64 {
        Err(format!("face {face} has vertex index {v} out of range ({nv} vertices)"))
    } else {
        Ok(v as u32)
    }
}

fn check_id(face: usize, v: i64) -> std::result::Result<u32, String> {
    u32::try_from(v).map_err(|_| format!("face {face} has negative object_id {v}"))
}

fn too_few(face: usize, n: i64) -> String {
    format!("face {face} has {n} vertex indices, need at least 3")
}

fn truncated(what: &str, promised: usize, got: usize) -> String {
    format!("truncated payload: header promises {promised} {what}, payload ends after {got}")
}

fn element_noun(def: &ElementDef, role: Role) -> String {
    match role {
        Role::Vertex => "vertices".into(),
        Role::Face => "faces".into(),
        Role::Other => format!("'{}' elements", def.name),
    }
}

fn parse_ply(bytes: &[u8], opts: &ReadOptions) -> std::result::Result<PlyRead, String> {
    let mut reader = Reader::new(bytes);
    let header = Parser::<DefaultElement>::new()
        .read_header(&mut reader)
        .map_err(|e| format!("unparsable header: {e}"))?;
    let payload: &[u8] = reader.get_ref();
    let header_len = bytes.len() - payload.len();
    let plan = plan(&header)?;
    if plan.num_faces == 0 {
        return Err("no faces: header declares 0 faces".into());
    }
    match header.encoding {
        Encoding::Ascii => {
            let header_lines = bytes[..header_len].iter().filter(|&&b| b == b'\n').count();
            read_ascii(payload, header_lines, &plan, opts)
        }
        Encoding::BinaryLittleEndian => read_binary(payload, false, &plan, opts),
        Encoding::BinaryBigEndian => read_binary(payload, true, &plan, opts),
    }
}

// ---------------------------------------------------------------------------------------
// Binary payloads
// ---------------------------------------------------------------------------------------

#[inline(always)]
fn arr<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&b[..N]);
    a
}

/// Reads a number of type `s` from the start of `b` (which holds at least `s.size()` bytes).
#[inline(always)]
fn num_at(b: &[u8], s: Scalar, big: bool) -> f64 {
    macro_rules! rd {
        ($t:ty, $n:literal) => {
            if big {
                <$t>::from_be_bytes(arr::<$n>(b)) as f64
            } else {
                <$t>::from_le_bytes(arr::<$n>(b)) as f64
            }
        };
    }
    match s {
        Scalar::I8 => b[0] as i8 as f64,
        Scalar::U8 => b[0] as f64,
        Scalar::I16 => rd!(i16, 2),
        Scalar::U16 => rd!(u16, 2),
        Scalar::I32 => rd!(i32, 4),
        Scalar::U32 => rd!(u32, 4),
        Scalar::F32 => rd!(f32, 4),
        Scalar::F64 => rd!(f64, 8),
    }
}

/// Reads an integer of type `s` (an integer type) from the start of `b`.
#[inline(always)]
fn int_at(b: &[u8], s: Scalar, big: bool) -> i64 {
    macro_rules! rd {
        ($t:ty, $n:literal) => {
            if big {
                <$t>::from_be_bytes(arr::<$n>(b)) as i64
            } else {
                <$t>::from_le_bytes(arr::<$n>(b)) as i64
            }
        };
    }
    match s {
        Scalar::I8 => b[0] as i8 as i64,
        Scalar::U8 => b[0] as i64,
        Scalar::I16 => rd!(i16, 2),
        Scalar::U16 => rd!(u16, 2),
        Scalar::I32 => rd!(i32, 4),
        Scalar::U32 => rd!(u32, 4),
        // Not reached for validated integer properties; list counts of float type are
        // invalid PLY and are read as their truncated value.
        Scalar::F32 | Scalar::F64 => num_at(b, s, big) as i64,
    }
}

/// A cursor over the binary payload.
struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    #[inline(always)]
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.pos.checked_add(n)?;
        let s = self.data.get(self.pos..end)?;
        self.pos = end;
        Some(s)
    }
}

/// Outcome of reading one element's records.
enum Got {
    All,
    /// The payload ended after this many whole records.
    Short(usize),
}

fn read_binary(payload: &[u8], big: bool, plan: &Plan, opts: &ReadOptions) -> std::result::Result<PlyRead, String> {
    let mut out = Collected::with_capacity(plan);
    let mut cur = Cursor { data: payload, pos: 0 };
    for (ei, el) in plan.elems.iter().enumerate() {
        let got = match el.role {
            Role::Vertex => binary_vertices(&mut cur, big, el, &mut out),
            Role::Face => binary_faces(&mut cur, big, el, plan.num_vertices, &mut out)?,
            Role::Other => binary_skip(&mut cur, big, el),
        };
        if let Got::Short(n) = got {
            let msg = truncated(&element_noun(el.def, el.role), el.def.count, n);
            let needed_later = plan.elems[ei + 1..].iter().any(|e| e.role != Role::Other);
            let forgivable = opts.allow_truncated && el.role != Role::Vertex && !needed_later;
            if !forgivable {
                return Err(msg);
            }
            if el.role == Role::Face && n == 0 {
                return Err(format!("{msg} (no whole face to keep)"));
            }
            out.warn(format!("{msg}; keeping what is there"));
            return out.finish(plan);
        }
    }
    if cur.pos < payload.len() {
        out.warn(format!(
            "{} bytes after the end of the payload ignored",
            payload.len() - cur.pos
        ));
    }
    out.finish(plan)
}

fn fixed_stride(el: &ElemPlan) -> Option<usize> {
    el.props
        .iter()
        .map(|(p, _)| match p {
            Prop::Scalar(s) => Some(s.size()),
            Prop::List(..) => None,
        })
        .sum()
}

/// Reads one record of `el` generically, calling `f(slot, value bytes, type)` for scalar
/// properties and `list(slot, count, item bytes, item type)` for lists. `None` = payload ended.
#[inline]
fn walk_record<'a>(
    cur: &mut Cursor<'a>,
    big: bool,
    el: &ElemPlan,
    mut scalar: impl FnMut(Slot, &'a [u8], Scalar),
    mut list: impl FnMut(Slot, i64, &'a [u8], Scalar),
) -> Option<()> {
    for &(p, slot) in &el.props {
        match p {
            Prop::Scalar(s) => scalar(slot, cur.take(s.size())?, s),
            Prop::List(c, i) => {
                let n = int_at(cur.take(c.size())?, c, big);
                let len = usize::try_from(n).unwrap_or(0);
                let items = cur.take(len.checked_mul(i.size())?)?;
                list(slot, n, items, i);
            }
        }
    }
    Some(())
}

fn binary_skip(cur: &mut Cursor, big: bool, el: &ElemPlan) -> Got {
    let count = el.def.count;
    if let Some(stride) = fixed_stride(el) {
        let have = (cur.data.len() - cur.pos).checked_div(stride).unwrap_or(count);
        if have < count {
            cur.pos += have * stride;
            return Got::Short(have);
        }
        cur.pos += count * stride;
        return Got::All;
    }
    for k in 0..count {
        if walk_record(cur, big, el, |_, _, _| {}, |_, _, _, _| {}).is_none() {
            return Got::Short(k);
        }
    }
    Got::All
}

fn binary_vertices(cur: &mut Cursor, big: bool, el: &ElemPlan, out: &mut Collected) -> Got {
    let count = el.def.count;
    let want_normals = el.props.iter().any(|(_, s)| *s == Slot::Vert(3));
    if let Some(stride) = fixed_stride(el) {
        // Fixed-size records: offsets computed once.
        let mut offs = [(0usize, Scalar::F32); 6];
        let mut off = 0;
        for &(p, slot) in &el.props {
            if let (Prop::Scalar(s), Slot::Vert(k)) = (p, slot) {
                offs[k] = (off, s);
            }
            if let Prop::Scalar(s) = p {
                off += s.size();
            }
        }
        let rest = &cur.data[cur.pos..];
        let have = (rest.len() / stride.max(1)).min(count);
        let all_f32_le = !big
            && offs
                .iter()
                .take(if want_normals { 6 } else { 3 })
                .all(|o| o.1 == Scalar::F32);
        let recs = rest[..have * stride].chunks_exact(stride.max(1)).take(have);
        if all_f32_le {
            let f = |r: &[u8], o: usize| f32::from_le_bytes(arr::<4>(&r[o..]));
            for r in recs {
                out.positions
                    .push(Vec3::new(f(r, offs[0].0), f(r, offs[1].0), f(r, offs[2].0)));
                if want_normals {
                    out.normals
                        .push(Vec3::new(f(r, offs[3].0), f(r, offs[4].0), f(r, offs[5].0)));
                }
            }
        } else {
            let f = |r: &[u8], k: usize| num_at(&r[offs[k].0..], offs[k].1, big) as f32;
            for r in recs {
                out.positions.push(Vec3::new(f(r, 0), f(r, 1), f(r, 2)));
                if want_normals {
                    out.normals.push(Vec3::new(f(r, 3), f(r, 4), f(r, 5)));
                }
            }
        }
        cur.pos += have * stride;
        return if have < count { Got::Short(have) } else { Got::All };
    }
    // Records with list properties: walk each.
    for k in 0..count {
        let mut v = [0f32; 6];
        let ok = walk_record(
            cur,
            big,
            el,
            |slot, b, s| {
                if let Slot::Vert(i) = slot {
                    v[i] = num_at(b, s, big) as f32;
                }
            },
            |_, _, _, _| {},
        );
        if ok.is_none() {
            return Got::Short(k);
        }
        out.positions.push(Vec3::new(v[0], v[1], v[2]));
        if want_normals {
            out.normals.push(Vec3::new(v[3], v[4], v[5]));
        }
    }
    Got::All
}

fn binary_faces(
    cur: &mut Cursor,
    big: bool,
    el: &ElemPlan,
    nv: usize,
    out: &mut Collected,
) -> std::result::Result<Got, String> {
    let has_ids = el.props.iter().any(|(_, s)| *s == Slot::ObjectId);
    let mut poly: Vec<u32> = Vec::with_capacity(8);
    for f in 0..el.def.count {
        let tri_start = out.triangles.len();
        let mut id: i64 = 0;
        let mut err: Option<String> = None;
        poly.clear();
        let ok = walk_record(
            cur,
            big,
            el,
            |slot, b, s| {
                if slot == Slot::ObjectId {
                    id = int_at(b, s, big);
                }
            },
            |slot, n, items, s| {
                if slot != Slot::Indices || err.is_some() {
                    return;
                }
                if n < 3 {
                    err = Some(too_few(f, n));
                    return;
                }
                for c in items.chunks_exact(s.size()) {
                    match check_index(f, int_at(c, s, big), nv) {
                        Ok(i) => poly.push(i),
                        Err(e) => {
                            err = Some(e);
                            return;
                        }
                    }
                }
            },
        );
        if ok.is_none() {
            out.triangles.truncate(tri_start);
            return Ok(Got::Short(f));
        }
        if let Some(e) = err {
            return Err(e);
        }
        out.push_polygon(&poly);
        if has_ids {
            let id = check_id(f, id)?;
            let added = out.triangles.len() - tri_start;
            out.ids.extend(std::iter::repeat_n(id, added));
        }
        out.faces_read = f + 1;
    }
    Ok(Got::All)
}

// ---------------------------------------------------------------------------------------
// ASCII payloads (through ply-rs-bw)
// ---------------------------------------------------------------------------------------

/// A vertex as parsed by ply-rs-bw: x, y, z, nx, ny, nz.
struct AsciiVertex([f64; 6]);

impl PropertyAccess for AsciiVertex {
    fn new() -> Self {
        AsciiVertex([0.0; 6])
    }
    fn set_property(&mut self, name: &str, p: Property) -> PropertyAccessResult {
        match VERT_NAMES.iter().position(|n| *n == name) {
            Some(k) => match scalar_f64(&p) {
                Some(v) => {
                    self.0[k] = v;
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            },
            None => PropertyAccessResult::Ignored,
        }
    }
}

fn scalar_f64(p: &Property) -> Option<f64> {
    match *p {
        Property::Float(v) => Some(v as f64),
        Property::Double(v) => Some(v),
        ref other => scalar_int(other).map(|v| v as f64),
    }
}

/// A face as parsed by ply-rs-bw.
#[derive(Default)]
struct AsciiFace {
    indices: Vec<i64>,
    id: i64,
}

fn scalar_int(p: &Property) -> Option<i64> {
    Some(match *p {
        Property::Char(v) => v as i64,
        Property::UChar(v) => v as i64,
        Property::Short(v) => v as i64,
        Property::UShort(v) => v as i64,
        Property::Int(v) => v as i64,
        Property::UInt(v) => v as i64,
        _ => return None,
    })
}

fn list_int(p: Property) -> Option<Vec<i64>> {
    fn c<T: Into<i64>>(v: Vec<T>) -> Vec<i64> {
        v.into_iter().map(Into::into).collect()
    }
    Some(match p {
        Property::ListChar(v) => c(v),
        Property::ListUChar(v) => c(v),
        Property::ListShort(v) => c(v),
        Property::ListUShort(v) => c(v),
        Property::ListInt(v) => c(v),
        Property::ListUInt(v) => c(v),
        _ => return None,
    })
}

impl PropertyAccess for AsciiFace {
    fn new() -> Self {
        AsciiFace::default()
    }
    fn set_property(&mut self, name: &str, p: Property) -> PropertyAccessResult {
        match name {
            "vertex_indices" | "vertex_index" => match list_int(p) {
                Some(v) => {
                    self.indices = v;
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            },
            "object_id" => match scalar_int(&p) {
                Some(v) => {
                    self.id = v;
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            },
            _ => PropertyAccessResult::Ignored,
        }
    }
}

/// An element of no interest: nothing is stored.
struct Ignored;

impl PropertyAccess for Ignored {
    fn new() -> Self {
        Ignored
    }
}

fn read_ascii(
    payload: &[u8],
    header_lines: usize,
    plan: &Plan,
    opts: &ReadOptions,
) -> std::result::Result<PlyRead, String> {
    let text = std::str::from_utf8(payload).map_err(|e| format!("ASCII payload is not valid text: {e}"))?;
    let mut lines = text.lines().enumerate().map(|(i, l)| (header_lines + i + 1, l));
    let mut out = Collected::with_capacity(plan);
    let vparser = Parser::<AsciiVertex>::new();
    let fparser = Parser::<AsciiFace>::new();
    let iparser = Parser::<Ignored>::new();
    let nv = plan.num_vertices;
    let mut poly: Vec<u32> = Vec::with_capacity(8);
    for (ei, el) in plan.elems.iter().enumerate() {
        let mut short = None;
        for k in 0..el.def.count {
            let Some((lineno, line)) = lines.next() else {
                short = Some(k);
                break;
            };
            let bad = |e: ply_rs_bw::parser::ParseError| format!("line {lineno} ({} {k}): {e}", el.def.name);
            match el.role {
                Role::Vertex => {
                    let v = vparser.read_ascii_element(line, el.def).map_err(bad)?.0;
                    out.positions.push(Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32));
                    if plan.has_normals {
                        out.normals.push(Vec3::new(v[3] as f32, v[4] as f32, v[5] as f32));
                    }
                }
                Role::Face => {
                    let face = fparser.read_ascii_element(line, el.def).map_err(bad)?;
                    if face.indices.len() < 3 {
                        return Err(too_few(k, face.indices.len() as i64));
                    }
                    poly.clear();
                    for &i in &face.indices {
                        poly.push(check_index(k, i, nv)?);
                    }
                    let tri_start = out.triangles.len();
                    out.push_polygon(&poly);
                    if plan.has_ids {
                        let id = check_id(k, face.id)?;
                        let added = out.triangles.len() - tri_start;
                        out.ids.extend(std::iter::repeat_n(id, added));
                    }
                    out.faces_read = k + 1;
                }
                Role::Other => {
                    iparser.read_ascii_element(line, el.def).map_err(bad)?;
                }
            }
        }
        if let Some(n) = short {
            let msg = truncated(&element_noun(el.def, el.role), el.def.count, n);
            let needed_later = plan.elems[ei + 1..].iter().any(|e| e.role != Role::Other);
            if !opts.allow_truncated || el.role == Role::Vertex || needed_later {
                return Err(msg);
            }
            if el.role == Role::Face && n == 0 {
                return Err(format!("{msg} (no whole face to keep)"));
            }
            out.warn(format!("{msg}; keeping what is there"));
            return out.finish(plan);
        }
    }
    let extra = lines.filter(|(_, l)| !l.trim().is_empty()).count();
    if extra > 0 {
        out.warn(format!("{extra} lines after the end of the payload ignored"));
    }
    out.finish(plan)
}

// ---------------------------------------------------------------------------------------
// Writer
// ---------------------------------------------------------------------------------------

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

    let mut head = String::new();
    head.push_str("ply\nformat binary_little_endian 1.0\ncomment written by matfusion\n");
    head.push_str(&format!("element vertex {nv}\n"));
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

    let vsize = 4 * names.len()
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

    let tmp = tmp_path(path);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&buf)?;
        f.sync_all()?;
        Ok(())
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(&tmp, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// `<path>.tmp`, next to `path`.
fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(".tmp");
    PathBuf::from(s)
}
