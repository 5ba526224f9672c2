//! Ray casting against the scene mesh: closest hits (triangle, object, barycentrics, t) and
//! occlusion queries, on one compressed wide BVH (obvhs' CWBVH) shared by all threads.
//!
//! The triangles are stored in the BVH's primitive order (so a traversal's primitive slot
//! indexes them directly) with precomputed edges, and intersected with our own
//! double-sided Möller-Trumbore test, which also yields the barycentrics. (obvhs'
//! `Triangle::compute_barycentric` is wrong for triangles whose edge cross product is not of
//! unit length; see the tests.)

use glam::{Vec3, Vec3A};
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

use crate::mesh::Mesh;

/// A closest hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index of the triangle in the mesh.
    pub triangle: u32,
    /// Object id of that triangle.
    pub object: u32,
    /// Distance along the (unit) ray direction.
    pub t: f32,
    /// Barycentric weight of the triangle's second vertex.
    pub b1: f32,
    /// Barycentric weight of the third vertex (the first has `1 - b1 - b2`).
    pub b2: f32,
}

/// Build quality of the BVH.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BuildQuality {
    /// Fastest build, slower traversal (for meshes that change).
    Fast,
    /// Balanced (default).
    #[default]
    Medium,
    /// Slow build, fastest traversal.
    High,
}

#[derive(Clone, Copy, Debug)]
struct PreTri {
    v0: Vec3A,
    e1: Vec3A,
    e2: Vec3A,
}

/// obvhs' CWBVH node test clamps the entry distance to `1e-4` (in units of the ray
/// direction's length), so a hit closer than that is culled with its node: a ray leaving a
/// floor 1e-5 m from a wall would pass through the wall. Directions are therefore scaled by
/// this exact power of two before traversal (parameters scale back exactly), which moves the
/// blind zone to `1e-4 * DIR_SCALE` = 1.6e-6 metres, below every ray offset we use.
const DIR_SCALE: f32 = 1.0 / 64.0;

/// Every triangle's box is grown by this fraction of the scene scale (the largest absolute
/// coordinate) on each side before the BVH is built. obvhs' PLOC builder makes degenerate
/// trees from zero-thickness boxes: the coplanar, axis-aligned triangles that walls, floors
/// and ceilings of rooms are made of. Measured on a box room tessellated into 786k triangles
/// (one thread, rays from the room's interior): 30 us per ray unpadded, 0.6 us padded; the
/// same room rotated off the axes did not show it (`cargo bench --bench raycast` measures
/// both builds side by side). A pad keeps every box conservative: the same triangles are
/// tested for every ray, only in another order.
const BOX_PAD: f32 = 1e-5;

/// A triangle with its box grown by a pad (see [`BOX_PAD`]).
struct PaddedTriangle<'a>(&'a Triangle, f32);

impl obvhs::Boundable for PaddedTriangle<'_> {
    fn aabb(&self) -> obvhs::aabb::Aabb {
        let b = self.0.aabb();
        obvhs::aabb::Aabb {
            min: b.min - self.1,
            max: b.max + self.1,
        }
    }
}

/// Tolerance of the barycentric edge tests.
const BARY_EPS: f32 = 1e-6;

/// Double-sided Möller-Trumbore. Returns (t, b1, b2) when the ray hits within [tmin, tmax)
/// (within [tmin, tmax] when `closed`).
#[inline(always)]
fn intersect(tri: &PreTri, o: Vec3A, d: Vec3A, tmin: f32, tmax: f32, closed: bool) -> Option<(f32, f32, f32)> {
    let p = d.cross(tri.e2);
    let det = tri.e1.dot(p);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - tri.v0;
    let b1 = s.dot(p) * inv;
    // A slightly conservative edge test: rays through a shared edge or vertex must not slip
    // between two triangles by rounding (Möller-Trumbore is not watertight); a double
    // candidate at an edge is harmless, the closest one wins.
    if !(-BARY_EPS..=1.0 + BARY_EPS).contains(&b1) {
        return None;
    }
    let q = s.cross(tri.e1);
    let b2 = d.dot(q) * inv;
    if b2 < -BARY_EPS || b1 + b2 > 1.0 + BARY_EPS {
        return None;
    }
    let t = tri.e2.dot(q) * inv;
    if t >= tmin && (t < tmax || (closed && t == tmax)) {
        let b1 = b1.clamp(0.0, 1.0);
        let b2 = b2.clamp(0.0, 1.0 - b1);
        Some((t, b1, b2))
    } else {
        None
    }
}

/// The ray caster: one BVH over the mesh's triangles. `Send + Sync`; share it by reference.
pub struct RayCaster {
    bvh: CwBvh,
    tris: Vec<PreTri>,
    /// BVH slot -> mesh triangle index.
    slot_face: Vec<u32>,
    /// BVH slot -> object id.
    slot_object: Vec<u32>,
    scene_scale: f32,
}

impl RayCaster {
    /// Builds the BVH over `mesh` with the default quality.
    pub fn new(mesh: &Mesh) -> Self {
        Self::with_quality(mesh, BuildQuality::default())
    }

    /// Builds the BVH over `mesh` with the given quality.
    pub fn with_quality(mesh: &Mesh, quality: BuildQuality) -> Self {
        Self::with_box_pad(mesh, quality, BOX_PAD)
    }

    /// Builds the BVH with triangle boxes grown by `pad` times the scene scale (the default
    /// is `1e-5`; `0` gives obvhs' unpadded build, for the benchmark that measures the
    /// difference on flat geometry).
    pub fn with_box_pad(mesh: &Mesh, quality: BuildQuality, pad: f32) -> Self {
        let obvhs_tris: Vec<Triangle> = (0..mesh.num_triangles())
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                Triangle {
                    v0: a.into(),
                    v1: b.into(),
                    v2: c.into(),
                }
            })
            .collect();
        let params = match quality {
            BuildQuality::Fast => BvhBuildParams::very_fast_build(),
            BuildQuality::Medium => BvhBuildParams::medium_build(),
            BuildQuality::High => BvhBuildParams::slow_build(),
        };
        let (lo, hi) = mesh.bounds();
        let scene_scale = lo.abs().max(hi.abs()).max_element().max(1.0);
        let pad = scene_scale * pad.max(0.0);
        let padded: Vec<PaddedTriangle> = obvhs_tris.iter().map(|t| PaddedTriangle(t, pad)).collect();
        let mut build_time = std::time::Duration::ZERO;
        let bvh = obvhs::cwbvh::builder::build_cwbvh(&padded, params, &mut build_time);
        let slot_face: Vec<u32> = bvh.primitive_indices.clone();
        let tris = slot_face
            .iter()
            .map(|&f| {
                let t = &obvhs_tris[f as usize];
                PreTri {
                    v0: t.v0,
                    e1: t.v1 - t.v0,
                    e2: t.v2 - t.v0,
                }
            })
            .collect();
        let slot_object = slot_face.iter().map(|&f| mesh.face_object[f as usize]).collect();
        RayCaster {
            bvh,
            tris,
            slot_face,
            slot_object,
            scene_scale,
        }
    }

    /// The underlying obvhs BVH (for benchmarks that compare against raw traversal).
    pub fn bvh(&self) -> &CwBvh {
        &self.bvh
    }

    /// Largest absolute coordinate of the scene (at least 1): the scale of ray offsets.
    pub fn scene_scale(&self) -> f32 {
        self.scene_scale
    }

    /// A safe distance to move a ray origin off a surface at this scene's scale: a few
    /// hundred ulps of the largest coordinate, so that a scene far from the origin
    /// (1e4 m) still escapes its own surface.
    #[inline]
    pub fn ray_epsilon(&self) -> f32 {
        self.scene_scale * 3e-6
    }

    /// Moves a point off a surface with geometric normal `n_geom`, to the side `towards` points to.
    #[inline]
    pub fn offset_origin(&self, p: Vec3, n_geom: Vec3, towards: Vec3) -> Vec3 {
        let eps = self.ray_epsilon();
        if n_geom.dot(towards) >= 0.0 {
            p + n_geom * eps
        } else {
            p - n_geom * eps
        }
    }

    /// The closest hit along `origin + t dir` for t in [tmin, tmax]. `dir` need not be unit;
    /// `t` is in units of `dir`'s length.
    #[inline]
    pub fn closest_hit(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        let o = Vec3A::from(origin);
        let d = Vec3A::from(dir) * DIR_SCALE;
        if !o.is_finite() || !d.is_finite() || d == Vec3A::ZERO {
            return None;
        }
        let ray = Ray::new(o, d, tmin / DIR_SCALE, tmax / DIR_SCALE);
        let mut hit = RayHit::none();
        // The closest candidate so far: (t, mesh triangle, slot, b1, b2). Candidates at the
        // same `t` (a ray through an edge or vertex shared by coplanar triangles) are decided
        // by the lower triangle index, so the hit is a function of the geometry alone, not
        // of the order the BVH's layout visits them in.
        let mut best: Option<(f32, u32, usize, f32, f32)> = None;
        let (tris, faces) = (&self.tris, &self.slot_face);
        self.bvh.ray_traverse(ray, &mut hit, |r, slot| {
            let closed = best.is_some();
            match intersect(&tris[slot], r.origin, r.direction, r.tmin, r.tmax, closed) {
                Some((t, b1, b2)) => {
                    let face = faces[slot];
                    if best.is_none_or(|(bt, bf, ..)| t < bt || face < bf) {
                        best = Some((t, face, slot, b1, b2));
                    }
                    t
                }
                None => f32::INFINITY,
            }
        });
        // obvhs shrinks tmax to each accepted t, so a later candidate passes `intersect` only
        // when closer or (closed interval) tied with the best.
        let (t, triangle, slot, b1, b2) = best?;
        Some(Hit {
            triangle,
            object: self.slot_object[slot],
            t: t * DIR_SCALE,
            b1,
            b2,
        })
    }

    /// True when anything lies along `origin + t dir` for t in [tmin, tmax] (shadow rays;
    /// stops at the first hit).
    #[inline]
    pub fn occluded(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> bool {
        let o = Vec3A::from(origin);
        let d = Vec3A::from(dir) * DIR_SCALE;
        if !o.is_finite() || !d.is_finite() || d == Vec3A::ZERO {
            return false;
        }
        let ray = Ray::new(o, d, tmin / DIR_SCALE, tmax / DIR_SCALE);
        let tris = &self.tris;
        !self.bvh.ray_traverse_miss(ray, |r, slot| {
            intersect(&tris[slot], r.origin, r.direction, r.tmin, r.tmax, false).map_or(f32::INFINITY, |h| h.0)
        })
    }

    /// True when the segment from `a` to `b` is unobstructed, ignoring `eps` at both ends.
    pub fn visible(&self, a: Vec3, b: Vec3) -> bool {
        let d = b - a;
        let len = d.length();
        if len <= 0.0 {
            return true;
        }
        let eps = self.ray_epsilon();
        !self.occluded(a, d / len, eps, len - eps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_quads() -> Mesh {
        // A 2x4 quad at z = 0 (object 3) and a 0.5x0.5 one at z = 1 (object 8).
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(2.0, 4.0, 0.0),
            Vec3::new(0.0, 4.0, 0.0),
            Vec3::new(0.5, 0.5, 1.0),
            Vec3::new(1.0, 0.5, 1.0),
            Vec3::new(1.0, 1.0, 1.0),
            Vec3::new(0.5, 1.0, 1.0),
        ];
        let t = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
        Mesh::new(p, None, t, Some(vec![3, 3, 8, 8])).unwrap()
    }

    #[test]
    fn barycentrics_on_non_unit_triangles() {
        let mesh = two_quads();
        let rc = RayCaster::new(&mesh);
        // Point on triangle 0 (corners (0,0,0),(2,0,0),(2,4,0)) with weights (0.2, 0.5, 0.3).
        let [a, b, c] = mesh.corners(0);
        let p = a * 0.2 + b * 0.5 + c * 0.3;
        let h = rc
            .closest_hit(p + Vec3::new(0.0, 0.0, 0.5), Vec3::NEG_Z, 0.0, 10.0)
            .unwrap();
        assert_eq!((h.triangle, h.object), (0, 3));
        assert!((h.t - 0.5).abs() < 1e-5);
        assert!((h.b1 - 0.5).abs() < 1e-5 && (h.b2 - 0.3).abs() < 1e-5, "{h:?}");
        // obvhs' own barycentrics are wrong on this (non-unit) triangle: the pitfall we avoid.
        let tri = Triangle {
            v0: a.into(),
            v1: b.into(),
            v2: c.into(),
        };
        let ray = Ray::new_inf((p + Vec3::new(0.0, 0.0, 0.5)).into(), Vec3A::NEG_Z);
        let theirs = tri.compute_barycentric(&ray);
        assert!((theirs.x - 0.5).abs() > 1e-3 || (theirs.y - 0.3).abs() > 1e-3);
    }

    #[test]
    fn closest_of_several_and_backfaces() {
        let mesh = two_quads();
        let rc = RayCaster::new(&mesh);
        let h = rc
            .closest_hit(Vec3::new(0.7, 0.7, 3.0), Vec3::NEG_Z, 0.0, f32::INFINITY)
            .unwrap();
        assert_eq!(h.object, 8);
        assert!((h.t - 2.0).abs() < 1e-5);
        // From below (back faces): first the floor.
        let h = rc
            .closest_hit(Vec3::new(0.7, 0.7, -1.0), Vec3::Z, 0.0, f32::INFINITY)
            .unwrap();
        assert_eq!(h.object, 3);
        assert!((h.t - 1.0).abs() < 1e-5);
        assert!(rc
            .closest_hit(Vec3::new(5.0, 5.0, 3.0), Vec3::NEG_Z, 0.0, f32::INFINITY)
            .is_none());
        assert!(rc.occluded(Vec3::new(0.7, 0.7, 3.0), Vec3::NEG_Z, 0.0, 2.5));
        assert!(!rc.occluded(Vec3::new(0.7, 0.7, 3.0), Vec3::NEG_Z, 0.0, 1.5));
        assert!(!rc.visible(Vec3::new(0.7, 0.7, 3.0), Vec3::new(0.7, 0.7, 0.5)));
        assert!(rc.visible(Vec3::new(1.5, 3.0, 3.0), Vec3::new(1.5, 3.0, 0.0)));
    }

    /// Rays aimed at the shared vertices of a tessellated room (where
    /// several triangles are hit at once) get the same hit from differently built BVHs:
    /// ties are decided by the triangle index, not by the order a layout visits them in.
    #[test]
    fn hits_do_not_depend_on_the_bvh_layout() {
        let floor = crate::shapes::shape_mesh(
            &crate::shapes::ShapeDesc::Box {
                min: [0.0, 0.0, 0.0],
                max: [2.0, 2.0, 1.0],
                inward: true,
            },
            0,
        )
        .unwrap();
        let mesh = floor.subdivided(3000).unwrap();
        let casters = [
            // (Unpadded, obvhs' build loses rays aimed exactly at some vertices of this flat
            // floor: the zero-thickness boxes again; hence no `0.0` here.)
            RayCaster::with_box_pad(&mesh, BuildQuality::Fast, 1e-5),
            RayCaster::with_box_pad(&mesh, BuildQuality::Medium, 1e-5),
            RayCaster::with_box_pad(&mesh, BuildQuality::High, 1e-3),
        ];
        let o = Vec3::new(0.93, 1.07, 0.61);
        let mut ties = 0;
        for p in &mesh.positions {
            let d = (*p - o).normalize();
            let hits: Vec<Option<Hit>> = casters.iter().map(|c| c.closest_hit(o, d, 0.0, 10.0)).collect();
            assert!(hits.iter().all(|h| h.is_some()), "vertex {p} missed: {hits:?}");
            assert_eq!(hits[0], hits[1], "vertex {p}");
            assert_eq!(hits[0], hits[2], "vertex {p}");
            // How many triangles this ray hits at the same distance (exact ties).
            let t = hits[0].unwrap().t;
            let at_t = (0..mesh.num_triangles())
                .filter(|&f| {
                    let [a, b, c] = mesh.corners(f);
                    let tri = PreTri {
                        v0: a.into(),
                        e1: (b - a).into(),
                        e2: (c - a).into(),
                    };
                    intersect(&tri, o.into(), (d * DIR_SCALE).into(), 0.0, f32::INFINITY, false)
                        .is_some_and(|h| h.0 * DIR_SCALE == t)
                })
                .count();
            if at_t > 1 {
                ties += 1;
            }
        }
        assert!(
            ties > 0,
            "no exact tie among the rays: the test would not exercise the rule"
        );
    }

    #[test]
    fn matches_brute_force_on_random_rays() {
        let sphere = crate::shapes::shape_mesh(
            &crate::shapes::ShapeDesc::Sphere {
                center: [0.2, -0.1, 0.3],
                radius: 1.3,
                subdivisions: 3,
                smooth: false,
            },
            1,
        )
        .unwrap();
        let rc = RayCaster::new(&sphere);
        let mut rng = crate::rng::Pcg32::new(5, 0);
        let pre: Vec<PreTri> = (0..sphere.num_triangles())
            .map(|t| {
                let [a, b, c] = sphere.corners(t);
                PreTri {
                    v0: a.into(),
                    e1: (b - a).into(),
                    e2: (c - a).into(),
                }
            })
            .collect();
        for _ in 0..2000 {
            let o = Vec3::new(
                rng.next_f32() * 6.0 - 3.0,
                rng.next_f32() * 6.0 - 3.0,
                rng.next_f32() * 6.0 - 3.0,
            );
            let d = (Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0).normalize();
            let brute = pre
                .iter()
                .enumerate()
                .filter_map(|(i, t)| intersect(t, o.into(), d.into(), 0.0, f32::INFINITY, false).map(|h| (i, h.0)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let got = rc.closest_hit(o, d, 0.0, f32::INFINITY);
            match (brute, got) {
                (None, None) => {}
                (Some((_, t)), Some(h)) => assert!((t - h.t).abs() < 1e-5),
                other => panic!("mismatch {other:?}"),
            }
        }
    }

    #[test]
    fn closed_box_is_watertight_from_near_its_corners() {
        let room = crate::shapes::shape_mesh(
            &crate::shapes::ShapeDesc::Box {
                min: [0.0; 3],
                max: [4.0, 3.5, 2.6],
                inward: true,
            },
            0,
        )
        .unwrap();
        let rc = RayCaster::new(&room);
        let mut rng = crate::rng::Pcg32::new(9, 1);
        let mut escaped = 0;
        for i in 0..20000 {
            // Origins within 1e-4 m of a corner or an edge, rays in every direction.
            let c = Vec3::new([0.0, 4.0][i % 2], [0.0, 3.5][(i / 2) % 2], [0.0, 2.6][(i / 4) % 2]);
            let inward = (Vec3::new(2.0, 1.75, 1.3) - c).normalize();
            let o = c + inward * (1e-5 + 1e-4 * rng.next_f32());
            let d = crate::sampling::sample_uniform_sphere(rng.next_f32(), rng.next_f32());
            if rc.closest_hit(o, d, 0.0, f32::INFINITY).is_none() {
                escaped += 1;
            }
        }
        assert_eq!(escaped, 0, "rays escaped a closed box");
        // The same rays through obvhs' own traversal without the direction scaling lose the
        // hits closer than its 1e-4 node epsilon: the defect the scaling works around.
        let raw_tris: Vec<Triangle> = rc
            .slot_face
            .iter()
            .map(|&f| {
                let [a, b, c] = room.corners(f as usize);
                Triangle {
                    v0: a.into(),
                    v1: b.into(),
                    v2: c.into(),
                }
            })
            .collect();
        let o = Vec3A::new(2.0, 1.75, 1e-5);
        let lost = (0..2000)
            .filter(|_| {
                let d = crate::sampling::sample_uniform_sphere(rng.next_f32(), rng.next_f32());
                let mut hit = RayHit::none();
                !rc.bvh
                    .ray_traverse(Ray::new_inf(o, d.into()), &mut hit, |r, id| raw_tris[id].intersect(r))
            })
            .count();
        assert!(lost > 100, "obvhs no longer loses near hits ({lost}): DIR_SCALE may go");
    }

    #[test]
    fn far_from_origin_offsets_escape_the_surface() {
        let mut mesh = two_quads();
        for p in &mut mesh.positions {
            *p += Vec3::splat(1.0e4);
        }
        let rc = RayCaster::new(&mesh);
        let p = Vec3::new(1.0e4 + 1.3, 1.0e4 + 2.7, 1.0e4);
        let n = Vec3::Z;
        let o = rc.offset_origin(p, n, Vec3::new(0.3, 0.2, 1.0));
        // Shooting away from the floor must not hit the floor itself.
        let h = rc.closest_hit(o, Vec3::new(0.3, 0.2, 1.0).normalize(), 0.0, f32::INFINITY);
        assert!(h.is_none_or(|h| h.object != 3), "{h:?}");
    }
}
