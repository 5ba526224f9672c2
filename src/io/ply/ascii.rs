//! ASCII payloads, parsed line by line with `ply-rs-bw` into small [`PropertyAccess`]
//! structs.

use glam::Vec3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{Property, PropertyAccess, PropertyAccessResult};

use super::header::{Plan, Role, VERT_NAMES};
use super::read::{check_id, check_index, truncation, Collected, PlyError};
use super::{PlyRead, ReadOptions};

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

/// Reads an ASCII payload by `plan`; `header_lines` is the header's line count (for the line
/// numbers of messages).
pub(super) fn read_ascii(
    payload: &[u8],
    header_lines: usize,
    plan: &Plan,
    opts: &ReadOptions,
) -> Result<PlyRead, PlyError> {
    let text = std::str::from_utf8(payload).map_err(PlyError::NotText)?;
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
            let bad = |source| PlyError::Line {
                line: lineno,
                element: el.def.name.clone(),
                record: k,
                source,
            };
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
                        return Err(PlyError::TooFewIndices {
                            face: k,
                            count: face.indices.len() as i64,
                        });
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
            return truncation(out, plan, ei, n, opts);
        }
    }
    let extra = lines.filter(|(_, l)| !l.trim().is_empty()).count();
    if extra > 0 {
        out.warn(format!("{extra} lines after the end of the payload ignored"));
    }
    out.finish(plan)
}
