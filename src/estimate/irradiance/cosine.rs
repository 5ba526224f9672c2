//! The cosine-weighted samples of an element (module docs of [`super`], "Sampling and
//! refinement"): sample `j` is a point uniform on the element and a cosine-weighted
//! direction about its front normal, both from the Halton point `j` (bases 2, 3 for the
//! direction, 5, 7 for the point) under a Cranley-Patterson rotation keyed by
//! `(seed, element)`, so that sample `j` is the same ray whenever it is cast. Casting
//! appends the element each ray hits to the cache.

use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;

use super::{IrradianceOperator, COVER_DISTANCE, HIT_BACK, HIT_COVERED, HIT_MISS};
use crate::estimate::element::SurfaceElements;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;
use crate::sampling::lowdiscrepancy::{cranley_patterson, radical_inverse};
use crate::sampling::{sample_cosine_hemisphere, ShadingFrame};

impl IrradianceOperator {
    /// Casts `count` more samples for each `(element, count)` of `plan`, in parallel.
    pub(super) fn cast(&mut self, caster: &RayCaster, plan: &[(u32, u32)]) -> u64 {
        let el = &*self.elements;
        let seed = self.seed;
        let hits = &self.hits;
        let new: Vec<Vec<u32>> = plan
            .par_iter()
            .map(|&(e, count)| {
                let start = hits[e as usize].len() as u32;
                (start..start + count)
                    .map(|j| cast_sample(el, caster, seed, e, j))
                    .collect()
            })
            .collect();
        let mut rays = 0;
        for (&(e, _), h) in plan.iter().zip(new) {
            rays += h.len() as u64;
            let start = self.hits[e as usize].len() as u32;
            if !self.lights[e as usize].lights.is_empty() {
                let lights = Arc::make_mut(&mut self.lights[e as usize]);
                let towards: Vec<u32> = lights.lights.iter().filter(|l| !l.1.is_empty()).map(|l| l.0).collect();
                let geometry = &self.light_geometry;
                let area_of = |o: u32| towards.contains(&o).then(|| geometry.get(&o).map_or(0.0, |g| g.area));
                lights.record_cos_hits(el, seed, e, start, &h, area_of);
            }
            Arc::make_mut(&mut self.hits[e as usize]).extend(h);
        }
        self.rays += rays;
        self.cached += rays;
        rays
    }
}

/// The ray of sample `j` of element `e` (module docs): its point on the element and its
/// cosine-weighted direction; `None` for a degenerate element.
pub(super) fn sample_ray(el: &SurfaceElements, seed: u64, e: u32, j: u32) -> Option<(Vec3, Vec3)> {
    let n = el.normal(e);
    if n == Vec3::ZERO {
        return None;
    }
    let shift = rotation(seed, e);
    let u = [
        cranley_patterson(radical_inverse(j, 2), shift[0]),
        cranley_patterson(radical_inverse(j, 3), shift[1]),
    ];
    let dir = ShadingFrame::from_normal(n).to_world(sample_cosine_hemisphere(u[0], u[1]));
    Some((sample_point(el, &shift, e, j), dir))
}

/// The Cranley-Patterson rotation of element `e`'s samples (module docs).
pub(super) fn rotation(seed: u64, e: u32) -> [f32; 4] {
    let mut rng = Pcg32::keyed(seed, &[0x1EE_u64, e as u64]);
    [rng.next_f32(), rng.next_f32(), rng.next_f32(), rng.next_f32()]
}

/// The point of sample `j` of element `e`, whose samples are rotated by `shift`
/// ([`rotation`]).
#[inline]
pub(super) fn sample_point(el: &SurfaceElements, shift: &[f32; 4], e: u32, j: u32) -> Vec3 {
    el.sample_point(
        e,
        cranley_patterson(radical_inverse(j, 5), shift[2]),
        cranley_patterson(radical_inverse(j, 7), shift[3]),
    )
}

/// Whether a ray from point `p` (front normal `n`) along `dir` that hit at distance `t`
/// starts from a covered point (module docs of [`super`], "Covered points"): some surface
/// lies within [`COVER_DISTANCE`] along `n`. The normal is probed only when the ray hit
/// within that distance of the plane: a covered point's rays all do, but for the grazing
/// ones that slip out through the gap (about `(gap / COVER_DISTANCE)^2` of them, counted).
pub(super) fn covered(caster: &RayCaster, p: Vec3, n: Vec3, dir: Vec3, t: f32) -> bool {
    t * n.dot(dir) < COVER_DISTANCE && {
        let o = caster.offset_origin(p, n, n);
        caster.closest_hit(o, n, 0.0, COVER_DISTANCE).is_some()
    }
}

/// Casts sample `j` of element `e` (module docs) and returns the cached hit.
fn cast_sample(el: &SurfaceElements, caster: &RayCaster, seed: u64, e: u32, j: u32) -> u32 {
    let Some((p, dir)) = sample_ray(el, seed, e, j) else {
        return HIT_MISS;
    };
    let n = el.normal(e);
    let o = caster.offset_origin(p, n, dir);
    match caster.closest_hit(o, dir, 0.0, f32::INFINITY) {
        None => HIT_MISS,
        Some(h) if covered(caster, p, n, dir, h.t) => HIT_COVERED,
        Some(h) => {
            let t = el.element_of(h.triangle, h.b1, h.b2);
            if dir.dot(el.normal(t)) < 0.0 {
                t
            } else {
                HIT_BACK
            }
        }
    }
}
