//! Triangle meshes with per-face object ids: the geometry every estimate hangs on.
//!
//! A [`Mesh`] is validated on construction ([`Mesh::new`]): finite positions, indices in
//! range, at least one face. Object ids are per face; a mesh read without ids gets one
//! object per connected component of faces sharing vertices ([`connected_component_ids`]).

use glam::Vec3;

/// An indexed triangle mesh with per-face object ids.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Vertex positions, metres, world frame.
    pub positions: Vec<Vec3>,
    /// Optional per-vertex shading normals (unit length where given).
    pub normals: Option<Vec<Vec3>>,
    /// Triangles as vertex indices, counter-clockwise seen from the front.
    pub triangles: Vec<[u32; 3]>,
    /// Object id of each triangle (same length as `triangles`).
    pub face_object: Vec<u32>,
}

/// Why a mesh was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// No triangles.
    #[error("mesh has no faces")]
    NoFaces,
    /// A vertex position is NaN or infinite.
    #[error("vertex {0} has a non-finite position {1:?}")]
    NonFiniteVertex(usize, Vec3),
    /// A face names a vertex that does not exist.
    #[error("face {0} has vertex index out of range ({1:?}, {2} vertices)")]
    IndexOutOfRange(usize, [u32; 3], u64),
    /// Normals given for a different number of vertices.
    #[error("{0} normals for {1} vertices")]
    NormalCount(usize, usize),
    /// Object ids given for a different number of faces.
    #[error("{0} object ids for {1} faces")]
    ObjectIdCount(usize, usize),
}

impl Mesh {
    /// The mesh with every triangle split into four (edge midpoints, shared between neighbours)
    /// until it has at least `min_faces` faces; object ids carried over. The surface is the
    /// same, so frames of the original mesh are frames of the subdivided one.
    pub fn subdivided(&self, min_faces: usize) -> Result<Mesh, MeshError> {
        use std::collections::HashMap;
        let mut pos = self.positions.clone();
        let mut tris = self.triangles.clone();
        let mut ids = self.face_object.clone();
        while tris.len() < min_faces {
            let mut mid: HashMap<(u32, u32), u32> = HashMap::with_capacity(tris.len() * 2);
            let mut next_tris = Vec::with_capacity(tris.len() * 4);
            let mut next_ids = Vec::with_capacity(tris.len() * 4);
            for (t, id) in tris.iter().zip(&ids) {
                let mut m = |a: u32, b: u32| {
                    let key = (a.min(b), a.max(b));
                    *mid.entry(key).or_insert_with(|| {
                        pos.push((pos[a as usize] + pos[b as usize]) * 0.5);
                        (pos.len() - 1) as u32
                    })
                };
                let [a, b, c] = *t;
                let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
                next_tris.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
                next_ids.extend([*id; 4]);
            }
            tris = next_tris;
            ids = next_ids;
        }
        Mesh::new(pos, None, tris, Some(ids))
    }

    /// Builds a mesh and checks it. `face_object = None` assigns one object per connected
    /// component. Errors name the fault (first offending face or vertex).
    pub fn new(
        positions: Vec<Vec3>,
        normals: Option<Vec<Vec3>>,
        triangles: Vec<[u32; 3]>,
        face_object: Option<Vec<u32>>,
    ) -> Result<Self, MeshError> {
        if triangles.is_empty() {
            return Err(MeshError::NoFaces);
        }
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(MeshError::NonFiniteVertex(i, positions[i]));
        }
        let nv = positions.len() as u64;
        if let Some((f, t)) = triangles
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&i| i as u64 >= nv))
        {
            return Err(MeshError::IndexOutOfRange(f, *t, nv));
        }
        let normals = match normals {
            Some(n) if n.len() != positions.len() => {
                return Err(MeshError::NormalCount(n.len(), positions.len()));
            }
            Some(n) => Some(
                n.into_iter()
                    .map(|v| {
                        if v.is_finite() {
                            v.normalize_or_zero()
                        } else {
                            Vec3::ZERO
                        }
                    })
                    .collect(),
            ),
            None => None,
        };
        let face_object = match face_object {
            Some(ids) if ids.len() != triangles.len() => {
                return Err(MeshError::ObjectIdCount(ids.len(), triangles.len()));
            }
            Some(ids) => ids,
            None => connected_component_ids(positions.len(), &triangles),
        };
        Ok(Mesh {
            positions,
            normals,
            triangles,
            face_object,
        })
    }

    /// Number of triangles.
    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// The three corner positions of triangle `t`.
    #[inline]
    pub fn corners(&self, t: usize) -> [Vec3; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Unnormalised geometric normal (cross product of the edges; length = 2 x area).
    #[inline]
    pub fn face_cross(&self, t: usize) -> Vec3 {
        let [a, b, c] = self.corners(t);
        (b - a).cross(c - a)
    }

    /// Area of triangle `t`, square metres.
    pub fn face_area(&self, t: usize) -> f32 {
        0.5 * self.face_cross(t).length()
    }

    /// Unit geometric normal of triangle `t` (zero for a degenerate triangle).
    pub fn face_normal(&self, t: usize) -> Vec3 {
        self.face_cross(t).normalize_or_zero()
    }

    /// Unit shading normal of triangle `t` at barycentric weights `(b1, b2)` of its second
    /// and third vertices: the per-vertex normals interpolated and normalised where the mesh
    /// has them (smooth shading, as renderers shade a mesh with vertex normals), the face
    /// normal where it has none, where they interpolate to zero (a vertex normal of zero
    /// marks a flat-shaded part) or where they point away from the face normal. The path
    /// tracer shades with it and the BRDF fit predicts with it, so the two agree.
    pub fn shading_normal(&self, t: usize, b1: f32, b2: f32) -> Vec3 {
        let ng = self.face_normal(t);
        let Some(n) = &self.normals else { return ng };
        let [i, j, k] = self.triangles[t];
        let v = (n[i as usize] * (1.0 - b1 - b2) + n[j as usize] * b1 + n[k as usize] * b2).normalize_or_zero();
        if v.dot(ng) > 0.0 {
            v
        } else {
            ng
        }
    }

    /// The sorted, distinct object ids present in the mesh.
    pub fn object_ids(&self) -> Vec<u32> {
        let mut ids = self.face_object.clone();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// Appends another mesh (its vertex indices shifted), keeping its object ids.
    pub fn append(&mut self, other: &Mesh) {
        let base = self.positions.len() as u32;
        match (&mut self.normals, &other.normals) {
            (Some(a), Some(b)) => a.extend_from_slice(b),
            (Some(a), None) => a.extend(other.positions.iter().map(|_| Vec3::ZERO)),
            (None, Some(b)) => {
                // Zero normals for the parts without: they stay flat-shaded.
                let mut a = vec![Vec3::ZERO; self.positions.len()];
                a.extend_from_slice(b);
                self.normals = Some(a);
            }
            (None, None) => {}
        }
        self.positions.extend_from_slice(&other.positions);
        self.triangles
            .extend(other.triangles.iter().map(|t| [t[0] + base, t[1] + base, t[2] + base]));
        self.face_object.extend_from_slice(&other.face_object);
    }

    /// Axis-aligned bounds (min, max) of the vertices.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.positions.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        )
    }

    /// The origin of working coordinates for this mesh: the centre of its bounds rounded to
    /// whole metres when the centre lies farther from the world origin than the bounds'
    /// diagonal (a scan in georeferenced or drifted SLAM coordinates), zero otherwise (a
    /// room around its own origin, left as it is). Ray offsets and hit precision scale with
    /// the largest coordinate (`RayCaster::ray_epsilon`); working relative to this origin
    /// keeps them at the scene's own size. Whole metres (exact in `f32` up to 2^24 m) make
    /// `p - origin` exact for every vertex within a factor of two of it.
    pub fn working_origin(&self) -> Vec3 {
        let (lo, hi) = self.bounds();
        if !(lo.is_finite() && hi.is_finite()) {
            return Vec3::ZERO;
        }
        let centre = 0.5 * (lo + hi);
        if centre.length() <= (hi - lo).length() {
            return Vec3::ZERO;
        }
        centre.round()
    }

    /// The mesh moved by `offset` (positions only; normals, faces and ids unchanged).
    pub fn translated(&self, offset: Vec3) -> Mesh {
        Mesh {
            positions: self.positions.iter().map(|p| *p + offset).collect(),
            normals: self.normals.clone(),
            triangles: self.triangles.clone(),
            face_object: self.face_object.clone(),
        }
    }
}

/// One object id per connected component of faces that share a vertex, numbered 0.. in
/// order of each component's first face. This is the documented rule for meshes without
/// per-face object ids.
pub fn connected_component_ids(num_vertices: usize, triangles: &[[u32; 3]]) -> Vec<u32> {
    // Union-find over vertices.
    let mut parent: Vec<u32> = (0..num_vertices as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let p = parent[x as usize];
            parent[x as usize] = parent[p as usize];
            x = p;
        }
        x
    }
    for t in triangles {
        let a = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = find(&mut parent, v);
            if a != b {
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                parent[hi as usize] = lo;
            }
        }
    }
    let mut label = vec![u32::MAX; num_vertices];
    let mut next = 0u32;
    triangles
        .iter()
        .map(|t| {
            let r = find(&mut parent, t[0]) as usize;
            if label[r] == u32::MAX {
                label[r] = next;
                next += 1;
            }
            label[r]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle_at(o: Vec3) -> Mesh {
        let p = vec![o, o + Vec3::new(4.0, 0.0, 0.0), o + Vec3::new(0.0, 3.0, 0.5)];
        Mesh::new(p, None, vec![[0, 1, 2]], Some(vec![7])).unwrap()
    }

    /// The shading normal interpolates the vertex normals (normalised), falls back to the
    /// face normal without normals, where they are zero (a flat part) or where they turn
    /// away from the face; appending a part with normals to one without keeps them, the
    /// earlier part flat.
    #[test]
    fn shading_normal_interpolates_and_falls_back_to_the_face() {
        let flat = triangle_at(Vec3::ZERO);
        let ng = flat.face_normal(0);
        assert_eq!(flat.shading_normal(0, 0.3, 0.3), ng);
        let (x, z) = (Vec3::X, Vec3::Z);
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        let smooth = Mesh::new(p.clone(), Some(vec![z, z, (x + z).normalize()]), vec![[0, 1, 2]], None).unwrap();
        let n = smooth.shading_normal(0, 0.0, 0.5);
        let want = (z * 0.5 + (x + z).normalize() * 0.5).normalize();
        assert!((n - want).length() < 1e-6, "{n} vs {want}");
        assert!((smooth.shading_normal(0, 0.0, 0.0) - z).length() < 1e-6);
        let zero = Mesh::new(p.clone(), Some(vec![Vec3::ZERO; 3]), vec![[0, 1, 2]], None).unwrap();
        assert_eq!(zero.shading_normal(0, 0.2, 0.2), Vec3::Z);
        let away = Mesh::new(p, Some(vec![-z; 3]), vec![[0, 1, 2]], None).unwrap();
        assert_eq!(away.shading_normal(0, 0.2, 0.2), Vec3::Z);
        let mut both = flat.clone();
        both.append(&smooth);
        let ns = both.normals.as_ref().expect("normals kept");
        assert_eq!(ns.len(), both.positions.len());
        assert!(ns[..3].iter().all(|v| *v == Vec3::ZERO));
        assert_eq!(both.shading_normal(0, 0.3, 0.3), ng);
        assert!((both.shading_normal(1, 0.0, 0.5) - want).length() < 1e-6);
    }

    /// A room around its own origin keeps its coordinates; one far from it gets an origin
    /// of whole metres near its centre, and moving the mesh by minus it is exact there.
    #[test]
    fn working_origin_only_for_scenes_far_from_the_origin() {
        assert_eq!(triangle_at(Vec3::new(-2.0, -1.0, 0.0)).working_origin(), Vec3::ZERO);
        assert_eq!(triangle_at(Vec3::new(1.0, 0.0, 0.5)).working_origin(), Vec3::ZERO);
        // Beside the origin by more than its own size: rebased (harmless, whole metres).
        assert_eq!(
            triangle_at(Vec3::new(3.0, 0.0, 1.0)).working_origin(),
            Vec3::new(5.0, 2.0, 1.0)
        );
        let far = triangle_at(Vec3::new(1e4, -1e4, 1e4) + Vec3::new(0.3, 0.7, 0.1));
        let o = far.working_origin();
        assert_eq!(o, Vec3::new(10002.0, -9998.0, 10000.0));
        let local = far.translated(-o);
        for (a, b) in far.positions.iter().zip(&local.positions) {
            assert_eq!(*b + o, *a, "the round trip is exact");
            assert!(b.abs().max_element() < 3.0);
        }
        assert_eq!(
            (local.triangles.clone(), local.face_object.clone()),
            (far.triangles, far.face_object)
        );
    }

    #[test]
    fn components_label_in_first_face_order() {
        // Two disjoint triangles, second listed first.
        let tris = vec![[3, 4, 5], [0, 1, 2], [2, 1, 6]];
        let ids = connected_component_ids(7, &tris);
        assert_eq!(ids, vec![0, 1, 1]);
    }

    #[test]
    fn rejects_bad_meshes() {
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        assert_eq!(
            Mesh::new(p.clone(), None, vec![], None).unwrap_err(),
            MeshError::NoFaces
        );
        let e = Mesh::new(p.clone(), None, vec![[0, 1, 3]], None).unwrap_err();
        assert_eq!(e, MeshError::IndexOutOfRange(0, [0, 1, 3], 3));
        assert!(e.to_string().contains("out of range"));
        let mut q = p.clone();
        q[1].x = f32::NAN;
        let e = Mesh::new(q, None, vec![[0, 1, 2]], None).unwrap_err();
        assert!(matches!(e, MeshError::NonFiniteVertex(1, _)));
        assert!(e.to_string().contains("non-finite"));
        let m = Mesh::new(p, None, vec![[0, 1, 2]], None).unwrap();
        assert!((m.face_area(0) - 0.5).abs() < 1e-6);
    }
}
