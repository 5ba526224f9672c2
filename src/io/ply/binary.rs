//! Binary payloads (little and big endian), read directly from the file's bytes: fixed-size
//! vertex records at computed offsets (a plain `f32` little-endian path for the common
//! case), records with lists walked property by property, unneeded elements skipped.

use glam::Vec3;

use super::header::{ElemPlan, Plan, Prop, Role, Scalar, Slot};
use super::read::{check_id, check_index, truncation, Collected, PlyError};
use super::{PlyRead, ReadOptions};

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

/// Reads a binary payload (`big`: big endian) by `plan`.
pub(super) fn read_binary(payload: &[u8], big: bool, plan: &Plan, opts: &ReadOptions) -> Result<PlyRead, PlyError> {
    let mut out = Collected::with_capacity(plan);
    let mut cur = Cursor { data: payload, pos: 0 };
    for (ei, el) in plan.elems.iter().enumerate() {
        let got = match el.role {
            Role::Vertex => binary_vertices(&mut cur, big, el, &mut out),
            Role::Face => binary_faces(&mut cur, big, el, plan.num_vertices, &mut out)?,
            Role::Other => binary_skip(&mut cur, big, el),
        };
        if let Got::Short(n) = got {
            return truncation(out, plan, ei, n, opts);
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

fn binary_faces(cur: &mut Cursor, big: bool, el: &ElemPlan, nv: usize, out: &mut Collected) -> Result<Got, PlyError> {
    let has_ids = el.props.iter().any(|(_, s)| *s == Slot::ObjectId);
    let mut poly: Vec<u32> = Vec::with_capacity(8);
    for f in 0..el.def.count {
        let tri_start = out.triangles.len();
        let mut id: i64 = 0;
        let mut err: Option<PlyError> = None;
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
                    err = Some(PlyError::TooFewIndices { face: f, count: n });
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
