//! Shapes of a scene description or a scene edit: their description (`ShapeDesc`, as JSON
//! holds it) and the triangulation of the primitives (quad, box, icosphere), planar faces
//! optionally split into grid cells. Numerical core: no IO (a `mesh` shape names a file the
//! caller reads).

use std::path::PathBuf;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::mesh::Mesh;

/// Geometry of an object.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum ShapeDesc {
    /// A parallelogram with corner `origin` and edges `edge_u`, `edge_v`.
    Quad {
        /// A corner.
        origin: [f32; 3],
        /// First edge.
        edge_u: [f32; 3],
        /// Second edge; front normal is `edge_u x edge_v`.
        edge_v: [f32; 3],
    },
    /// An axis-aligned box.
    Box {
        /// Minimum corner.
        min: [f32; 3],
        /// Maximum corner.
        max: [f32; 3],
        /// Normals pointing inside (a room).
        #[serde(default)]
        inward: bool,
    },
    /// An icosphere.
    Sphere {
        /// Centre.
        center: [f32; 3],
        /// Radius.
        radius: f32,
        /// Subdivisions of the icosahedron (0..=6).
        #[serde(default = "three")]
        subdivisions: u32,
        /// Smooth shading: the vertices carry the sphere's radial normals, which renderers
        /// (and matfusion's path tracer and BRDF fit) interpolate over each face, as for a
        /// captured mesh with vertex normals. Default false: flat facets.
        #[serde(default)]
        smooth: bool,
    },
    /// A PLY file (path relative to the scene file).
    Mesh {
        /// Path of the PLY.
        path: PathBuf,
    },
}

fn three() -> u32 {
    3
}

fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::from_array(a)
}

/// Why a shape cannot be triangulated.
#[derive(Debug, thiserror::Error)]
pub enum ShapeError {
    /// A quad whose edges are parallel or zero.
    #[error("quad edges are parallel or zero")]
    DegenerateQuad,
    /// A box whose max does not exceed its min on every axis.
    #[error("box max must exceed min on every axis")]
    EmptyBox,
    /// A sphere of zero, negative or NaN radius, or more than 6 subdivisions.
    #[error("sphere needs radius > 0 and subdivisions <= 6")]
    BadSphere,
    /// A `mesh` shape, which is read from its file, not triangulated.
    #[error("mesh shapes are loaded from files")]
    MeshShape,
    /// The triangulation is not a valid mesh ([`Mesh::new`]'s reason).
    #[error("{0}")]
    Mesh(crate::mesh::MeshError),
}

/// Triangulates a primitive shape; every face gets object id `id`.
pub fn shape_mesh(shape: &ShapeDesc, id: u32) -> Result<Mesh, ShapeError> {
    shape_mesh_tessellated(shape, id, None)
}

/// Appends a parallelogram (o, o+u, o+u+v, o+v), front normal u x v, as a grid of
/// ceil(|u| / max_edge) x ceil(|v| / max_edge) cells, two triangles each.
fn grid_quad(p: &mut Vec<Vec3>, t: &mut Vec<[u32; 3]>, o: Vec3, u: Vec3, v: Vec3, max_edge: Option<f32>) {
    let cells = |len: f32| match max_edge {
        Some(m) if m > 0.0 => ((len / m).ceil() as u32).clamp(1, 4096),
        _ => 1,
    };
    let (nu, nv) = (cells(u.length()), cells(v.length()));
    let b = p.len() as u32;
    for j in 0..=nv {
        for i in 0..=nu {
            p.push(o + u * (i as f32 / nu as f32) + v * (j as f32 / nv as f32));
        }
    }
    let idx = |i: u32, j: u32| b + j * (nu + 1) + i;
    for j in 0..nv {
        for i in 0..nu {
            t.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            t.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
        }
    }
}

/// Triangulates a primitive shape, splitting planar faces (quads, box faces) into cells of
/// at most `max_edge` metres on a side when given (a captured mesh is fine-grained, and the
/// estimator's surface elements are triangles). Every face gets object id `id`.
pub fn shape_mesh_tessellated(shape: &ShapeDesc, id: u32, max_edge: Option<f32>) -> Result<Mesh, ShapeError> {
    let mut normals = None;
    let (positions, triangles) = match shape {
        ShapeDesc::Quad { origin, edge_u, edge_v } => {
            let (o, u, v) = (v3(*origin), v3(*edge_u), v3(*edge_v));
            if u.cross(v).length() <= 0.0 {
                return Err(ShapeError::DegenerateQuad);
            }
            let (mut p, mut t) = (Vec::new(), Vec::new());
            grid_quad(&mut p, &mut t, o, u, v, max_edge);
            (p, t)
        }
        ShapeDesc::Box { min, max, inward } => {
            let (lo, hi) = (v3(*min), v3(*max));
            if !(hi.cmpgt(lo).all()) {
                return Err(ShapeError::EmptyBox);
            }
            box_mesh(lo, hi, *inward, max_edge)
        }
        ShapeDesc::Sphere {
            center,
            radius,
            subdivisions,
            smooth,
        } => {
            if radius.is_nan() || *radius <= 0.0 || *subdivisions > 6 {
                return Err(ShapeError::BadSphere);
            }
            let (p, t) = icosphere(v3(*center), *radius, *subdivisions);
            if *smooth {
                normals = Some(p.iter().map(|&q| (q - v3(*center)).normalize()).collect());
            }
            (p, t)
        }
        ShapeDesc::Mesh { .. } => return Err(ShapeError::MeshShape),
    };
    let n = triangles.len();
    Mesh::new(positions, normals, triangles, Some(vec![id; n])).map_err(ShapeError::Mesh)
}

/// The six faces of the box `lo..hi`, each its own grid (sharp edges), normals outward or
/// `inward`.
fn box_mesh(lo: Vec3, hi: Vec3, inward: bool, max_edge: Option<f32>) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    // Six faces, each its own four vertices (sharp edges), outward counter-clockwise.
    let c = |x: bool, y: bool, z: bool| {
        Vec3::new(
            if x { hi.x } else { lo.x },
            if y { hi.y } else { lo.y },
            if z { hi.z } else { lo.z },
        )
    };
    let faces = [
        [
            c(false, false, false),
            c(false, true, false),
            c(true, true, false),
            c(true, false, false),
        ], // -z
        [
            c(false, false, true),
            c(true, false, true),
            c(true, true, true),
            c(false, true, true),
        ], // +z
        [
            c(false, false, false),
            c(true, false, false),
            c(true, false, true),
            c(false, false, true),
        ], // -y
        [
            c(false, true, false),
            c(false, true, true),
            c(true, true, true),
            c(true, true, false),
        ], // +y
        [
            c(false, false, false),
            c(false, false, true),
            c(false, true, true),
            c(false, true, false),
        ], // -x
        [
            c(true, false, false),
            c(true, true, false),
            c(true, true, true),
            c(true, false, true),
        ], // +x
    ];
    let mut p = Vec::new();
    let mut t = Vec::new();
    for f in faces {
        // Corners a, b, c, d counter-clockwise seen from outside; inward swaps the edges.
        let (u, v) = (f[1] - f[0], f[3] - f[0]);
        if inward {
            grid_quad(&mut p, &mut t, f[0], v, u, max_edge);
        } else {
            grid_quad(&mut p, &mut t, f[0], u, v, max_edge);
        }
    }
    (p, t)
}

/// An icosphere: the icosahedron's faces split in four `subdivisions` times, vertices pushed
/// onto the sphere; outward counter-clockwise.
fn icosphere(center: Vec3, radius: f32, subdivisions: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let phi = (1.0 + 5f32.sqrt()) * 0.5;
    let mut p: Vec<Vec3> = [
        (-1.0, phi, 0.0),
        (1.0, phi, 0.0),
        (-1.0, -phi, 0.0),
        (1.0, -phi, 0.0),
        (0.0, -1.0, phi),
        (0.0, 1.0, phi),
        (0.0, -1.0, -phi),
        (0.0, 1.0, -phi),
        (phi, 0.0, -1.0),
        (phi, 0.0, 1.0),
        (-phi, 0.0, -1.0),
        (-phi, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut t: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut mid = std::collections::HashMap::new();
        let mut midpoint = |a: u32, b: u32, p: &mut Vec<Vec3>| -> u32 {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                p.push(((p[a as usize] + p[b as usize]) * 0.5).normalize());
                (p.len() - 1) as u32
            })
        };
        let mut nt = Vec::with_capacity(t.len() * 4);
        for [a, b, c] in t {
            let ab = midpoint(a, b, &mut p);
            let bc = midpoint(b, c, &mut p);
            let ca = midpoint(c, a, &mut p);
            nt.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        t = nt;
    }
    let p = p.into_iter().map(|v| center + v * radius).collect();
    (p, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_normals_point_out_or_in() {
        let (lo, hi) = (Vec3::ZERO, Vec3::new(1.0, 2.0, 3.0));
        for (inward, max_edge) in [(false, None), (true, None), (false, Some(0.3)), (true, Some(0.45))] {
            let shape = ShapeDesc::Box {
                min: lo.into(),
                max: hi.into(),
                inward,
            };
            let m = shape_mesh_tessellated(&shape, 0, max_edge).unwrap();
            if let Some(max_edge) = max_edge {
                assert!(m.num_triangles() > 12);
                for t in 0..m.num_triangles() {
                    let [a, b, c] = m.corners(t);
                    let longest = (a - b).length().max((b - c).length()).max((c - a).length());
                    assert!(longest <= max_edge * 1.4143, "{longest}");
                }
            }
            let c = (lo + hi) * 0.5;
            let mut area = 0.0;
            for t in 0..m.num_triangles() {
                let [a, b, cc] = m.corners(t);
                let centroid = (a + b + cc) / 3.0;
                let out = m.face_normal(t).dot(centroid - c) > 0.0;
                assert_eq!(out, !inward, "triangle {t}");
                area += m.face_area(t);
            }
            assert!((area - 2.0 * (2.0 + 3.0 + 6.0)).abs() < 1e-4);
        }
    }

    #[test]
    fn icosphere_is_outward_and_on_the_sphere() {
        let m = shape_mesh(
            &ShapeDesc::Sphere {
                center: [1.0, 2.0, 3.0],
                radius: 0.5,
                subdivisions: 2,
                smooth: false,
            },
            7,
        )
        .unwrap();
        assert_eq!(m.num_triangles(), 20 * 16);
        for p in &m.positions {
            assert!(((*p - Vec3::new(1.0, 2.0, 3.0)).length() - 0.5).abs() < 1e-5);
        }
        for t in 0..m.num_triangles() {
            let [a, b, c] = m.corners(t);
            assert!(m.face_normal(t).dot((a + b + c) / 3.0 - Vec3::new(1.0, 2.0, 3.0)) > 0.0);
        }
        assert!(m.face_object.iter().all(|&i| i == 7));
    }
}
