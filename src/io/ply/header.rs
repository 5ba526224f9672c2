//! The header's plan: which elements and properties the payload readers use, each
//! property's type, and the checks a header must pass (`x y z` present, an integer index
//! list, an integer `object_id` if any).

use ply_rs_bw::ply::{ElementDef, Header, PropertyType, ScalarType};

use super::read::PlyError;

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Scalar {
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
    /// Bytes of one value.
    #[inline]
    pub(super) fn size(self) -> usize {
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

/// The type of a property.
#[derive(Clone, Copy, Debug)]
pub(super) enum Prop {
    /// A number.
    Scalar(Scalar),
    /// (count type, item type)
    List(Scalar, Scalar),
}

/// What a property is used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Slot {
    /// Not used: read past.
    Skip,
    /// Vertex component 0..6 = x, y, z, nx, ny, nz.
    Vert(usize),
    /// The face's index list.
    Indices,
    /// The face's object id.
    ObjectId,
}

/// What an element is read for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Role {
    /// The `vertex` element.
    Vertex,
    /// The `face` element.
    Face,
    /// Anything else: skipped.
    Other,
}

/// One element of the header, in file order, with the use of each of its properties.
pub(super) struct ElemPlan<'h> {
    pub(super) def: &'h ElementDef,
    pub(super) role: Role,
    pub(super) props: Vec<(Prop, Slot)>,
}

/// How to read a file's payload: its elements in order, and what the header promises.
pub(super) struct Plan<'h> {
    pub(super) elems: Vec<ElemPlan<'h>>,
    pub(super) num_vertices: usize,
    pub(super) num_faces: usize,
    /// `nx ny nz` are all present (and read).
    pub(super) has_normals: bool,
    /// Faces carry an integer `object_id`.
    pub(super) has_ids: bool,
}

/// The vertex properties read, in slot order.
pub(super) const VERT_NAMES: [&str; 6] = ["x", "y", "z", "nx", "ny", "nz"];

/// The plan of `header`, or what is wrong with it.
pub(super) fn plan(header: &Header) -> Result<Plan<'_>, PlyError> {
    let vdef = header.elements.get("vertex").ok_or(PlyError::NoVertexElement)?;
    let fdef = header.elements.get("face").ok_or(PlyError::NoFaceElement)?;
    for n in &VERT_NAMES[..3] {
        match vdef.properties.get(*n) {
            None => return Err(PlyError::MissingCoordinate(n)),
            Some(p) if !matches!(p.data_type, PropertyType::Scalar(_)) => return Err(PlyError::CoordinateIsList(n)),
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
        .ok_or(PlyError::NoIndexList)?;
    match &fdef.properties[index_name].data_type {
        PropertyType::List(c, i) if Scalar::from_ply(c).is_int() && Scalar::from_ply(i).is_int() => {}
        t => return Err(PlyError::IndexListType(index_name, format!("{t:?}"))),
    }
    let has_ids = match fdef.properties.get("object_id").map(|p| &p.data_type) {
        None => false,
        Some(PropertyType::Scalar(s)) if Scalar::from_ply(s).is_int() => true,
        Some(t) => return Err(PlyError::ObjectIdType(format!("{t:?}"))),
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
