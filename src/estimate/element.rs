//! Surface elements: the units the estimator keeps radiance, irradiance and albedo for.
//!
//! An element is a mesh triangle, or one cell of a regular subdivision of a mesh triangle
//! when the triangle is larger than [`ElementOptions::max_edge`]. Subdivision matters for
//! the albedo estimate `rho = pi L / E`: `L` is averaged over where the cameras' pixels
//! landed on the element, `E` over points drawn uniformly on it, and the two only agree
//! when irradiance is nearly constant over the element. A room whose walls are two
//! triangles each (the shipped sample) has irradiance varying by a factor of several
//! across one triangle, so the ratio of the two averages would be biased by far more than
//! the noise; cells a few decimetres wide keep that bias second order.
//!
//! A triangle with corners `(p0, p1, p2)` split `s` times per edge has `s^2` congruent
//! cells in barycentric coordinates `(b1, b2)` (weights of `p1`, `p2`): the "lower" cell
//! `(i, j)` (`i + j <= s - 1`) has corners `(i, j), (i + 1, j), (i, j + 1)` scaled by
//! `1 / s`, the "upper" cell `(i, j)` (`i + j <= s - 2`) has `(i + 1, j + 1), (i, j + 1),
//! (i + 1, j)`. Lower cells are numbered row by row first, then the upper cells. With
//! `s = 1` the only cell is the triangle itself.

use glam::Vec3;

use crate::mesh::Mesh;

/// How mesh triangles are split into elements.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElementOptions {
    /// Longest allowed element edge, metres. A triangle whose longest edge is `l` is split
    /// `ceil(l / max_edge)` times per edge. `f32::INFINITY` makes every element a triangle.
    pub max_edge: f32,
    /// Cap on the splits per triangle edge (a triangle gives at most `max_splits^2` cells).
    pub max_splits: u32,
}

impl Default for ElementOptions {
    /// 0.25 m cells, at most 64 splits per edge.
    fn default() -> Self {
        ElementOptions {
            max_edge: 0.25,
            max_splits: 64,
        }
    }
}

/// The elements of a mesh: for each element its triangle, object, area, front normal and
/// barycentric corners. Immutable once built; `Send + Sync`.
#[derive(Clone, Debug)]
pub struct SurfaceElements {
    /// Per triangle: splits per edge.
    splits: Vec<u32>,
    /// Per triangle: id of its first element (prefix sum of `splits^2`), plus a final total.
    first: Vec<u32>,
    /// Per element: the triangle it lies on.
    triangle: Vec<u32>,
    /// Per element: object id.
    object: Vec<u32>,
    /// Per element: area, square metres.
    area: Vec<f32>,
    /// Per element: the triangle's unit front (counter-clockwise) normal; zero if degenerate.
    normal: Vec<Vec3>,
    /// Per element: world-space corners.
    corners: Vec<[Vec3; 3]>,
}

impl SurfaceElements {
    /// Splits the triangles of `mesh` as `opts` says.
    pub fn new(mesh: &Mesh, opts: &ElementOptions) -> Self {
        let nt = mesh.num_triangles();
        let mut splits = Vec::with_capacity(nt);
        let mut first = Vec::with_capacity(nt + 1);
        let mut total = 0u32;
        for t in 0..nt {
            let [a, b, c] = mesh.corners(t);
            let l = (b - a).length().max((c - b).length()).max((a - c).length());
            let s = if opts.max_edge.is_finite() && opts.max_edge > 0.0 {
                ((l / opts.max_edge).ceil() as u32).clamp(1, opts.max_splits.max(1))
            } else {
                1
            };
            splits.push(s);
            first.push(total);
            total += s * s;
        }
        first.push(total);
        let n = total as usize;
        let mut triangle = Vec::with_capacity(n);
        let mut object = Vec::with_capacity(n);
        let mut area = Vec::with_capacity(n);
        let mut normal = Vec::with_capacity(n);
        let mut corners = Vec::with_capacity(n);
        for (t, &s) in splits.iter().enumerate() {
            let [p0, p1, p2] = mesh.corners(t);
            let nrm = mesh.face_normal(t);
            let a = mesh.face_area(t) / (s * s) as f32;
            let inv = 1.0 / s as f32;
            let at = |b1: f32, b2: f32| p0 + (p1 - p0) * (b1 * inv) + (p2 - p0) * (b2 * inv);
            for k in 0..s * s {
                let (i, j, upper) = cell_of_index(s, k);
                let (i, j) = (i as f32, j as f32);
                let c = if upper {
                    [at(i + 1.0, j + 1.0), at(i, j + 1.0), at(i + 1.0, j)]
                } else {
                    [at(i, j), at(i + 1.0, j), at(i, j + 1.0)]
                };
                triangle.push(t as u32);
                object.push(mesh.face_object[t]);
                area.push(a);
                normal.push(nrm);
                corners.push(c);
            }
        }
        SurfaceElements {
            splits,
            first,
            triangle,
            object,
            area,
            normal,
            corners,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.triangle.len()
    }

    /// True when there are no elements (never, for a valid mesh).
    pub fn is_empty(&self) -> bool {
        self.triangle.is_empty()
    }

    /// The element holding the point of triangle `tri` with barycentrics `(b1, b2)`
    /// (weights of the second and third vertex), as [`crate::raycast::Hit`] reports them.
    #[inline]
    pub fn element_of(&self, tri: u32, b1: f32, b2: f32) -> u32 {
        let s = self.splits[tri as usize];
        let base = self.first[tri as usize];
        if s == 1 {
            return base;
        }
        let sf = s as f32;
        let (x, y) = (b1.clamp(0.0, 1.0) * sf, b2.clamp(0.0, 1.0) * sf);
        let i = (x as u32).min(s - 1);
        let j = (y as u32).min(s - 1 - i);
        let upper = i + j < s - 1 && (x - i as f32) + (y - j as f32) > 1.0;
        base + index_of_cell(s, i, j, upper)
    }

    /// The elements of triangle `tri`, as a range of ids.
    pub fn elements_of_triangle(&self, tri: u32) -> std::ops::Range<u32> {
        self.first[tri as usize]..self.first[tri as usize + 1]
    }

    /// The triangle element `e` lies on.
    #[inline]
    pub fn triangle(&self, e: u32) -> u32 {
        self.triangle[e as usize]
    }

    /// Object id of element `e`.
    #[inline]
    pub fn object(&self, e: u32) -> u32 {
        self.object[e as usize]
    }

    /// Area of element `e`, square metres.
    #[inline]
    pub fn area(&self, e: u32) -> f32 {
        self.area[e as usize]
    }

    /// Unit front normal of element `e` (its triangle's counter-clockwise normal; zero
    /// for a degenerate triangle).
    #[inline]
    pub fn normal(&self, e: u32) -> Vec3 {
        self.normal[e as usize]
    }

    /// World-space corners of element `e`.
    #[inline]
    pub fn corners(&self, e: u32) -> [Vec3; 3] {
        self.corners[e as usize]
    }

    /// The world-space point of triangle `tri` at barycentrics `(b1, b2)` (weights of the
    /// second and third vertex, as [`Self::element_of`] takes them).
    #[inline]
    pub fn point_of(&self, tri: u32, b1: f32, b2: f32) -> Vec3 {
        // The triangle's first element is its corner cell at the first vertex, one split
        // along each edge: its corners give the triangle's.
        let s = self.splits[tri as usize] as f32;
        let [p0, a, b] = self.corners[self.first[tri as usize] as usize];
        p0 + (a - p0) * (s * b1) + (b - p0) * (s * b2)
    }

    /// The centroid of element `e`.
    #[inline]
    pub fn centroid(&self, e: u32) -> Vec3 {
        let [a, b, c] = self.corners[e as usize];
        (a + b + c) / 3.0
    }

    /// A point of element `e`, uniform in area for uniform `(u1, u2)` in `[0, 1)^2`
    /// ([`crate::sampling::sample_triangle`] on the element's corners).
    #[inline]
    pub fn sample_point(&self, e: u32, u1: f32, u2: f32) -> Vec3 {
        let (b0, b1, b2) = crate::sampling::sample_triangle(u1, u2);
        let [a, b, c] = self.corners[e as usize];
        a * b0 + b * b1 + c * b2
    }

    /// Object ids of all elements (indexable by element id).
    pub fn objects(&self) -> &[u32] {
        &self.object
    }

    /// Areas of all elements (indexable by element id).
    pub fn areas(&self) -> &[f32] {
        &self.area
    }
}

/// `(i, j, upper)` of cell number `k` of a triangle split `s` times (see the module docs).
fn cell_of_index(s: u32, k: u32) -> (u32, u32, bool) {
    let lower_count = s * (s + 1) / 2;
    let (mut k, upper, row_len0) = if k < lower_count {
        (k, false, s)
    } else {
        (k - lower_count, true, s - 1)
    };
    let mut i = 0;
    let mut len = row_len0;
    while k >= len {
        k -= len;
        i += 1;
        len -= 1;
    }
    (i, k, upper)
}

/// Inverse of [`cell_of_index`].
fn index_of_cell(s: u32, i: u32, j: u32, upper: bool) -> u32 {
    if upper {
        // Rows of upper cells have s - 1, s - 2, ... entries.
        s * (s + 1) / 2 + i * (s - 1) - i * (i.max(1) - 1) / 2 + j
    } else {
        i * s - i * (i.max(1) - 1) / 2 + j
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_numbering_round_trips() {
        for s in 1..9 {
            for k in 0..s * s {
                let (i, j, u) = cell_of_index(s, k);
                assert_eq!(index_of_cell(s, i, j, u), k, "s {s} k {k}");
            }
        }
    }

    #[test]
    fn points_map_back_to_their_element_and_areas_add_up() {
        let p = vec![Vec3::ZERO, Vec3::new(3.0, 0.0, 0.0), Vec3::new(0.5, 2.0, 0.0)];
        let mesh = Mesh::new(p, None, vec![[0, 1, 2]], Some(vec![4])).unwrap();
        let el = SurfaceElements::new(
            &mesh,
            &ElementOptions {
                max_edge: 0.5,
                max_splits: 64,
            },
        );
        assert_eq!(el.len(), 49); // longest edge 3.2 m: 7 splits
        let total: f32 = el.areas().iter().sum();
        assert!((total - mesh.face_area(0)).abs() < 1e-4);
        let [p0, p1, p2] = mesh.corners(0);
        let m = glam::Mat3::from_cols(p1 - p0, p2 - p0, Vec3::Z);
        let inv = m.inverse();
        let mut rng = crate::rng::Pcg32::keyed(1, &[2]);
        for e in 0..el.len() as u32 {
            for _ in 0..20 {
                let q = el.sample_point(e, rng.next_f32(), rng.next_f32());
                let b = inv * (q - p0);
                assert_eq!(el.element_of(0, b.x, b.y), e);
                assert_eq!(el.object(e), 4);
                assert!((el.point_of(0, b.x, b.y) - q).length() < 1e-5, "element {e}");
            }
        }
    }
}
