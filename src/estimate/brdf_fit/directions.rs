//! The directions of an observation: its footprint points, the `K x N` directions drawn from
//! the grid's mixture densities at them (stratified lobe choice, shifted R2 uniforms), cast
//! once and cached with the element each reaches; and the estimates `A`, `B` gathered from
//! the cache at any roughness (module docs of [`super`]).

use glam::Vec3;

use super::{ObjectBrdfFit, SpecularObservation, FOOTPRINT_POINTS, MISS};
use crate::brdf::{alpha_from_roughness, mixture_pdf, non_diffuse_parts, sample_mixture_dir};
use crate::raycast::{Hit, RayCaster};
use crate::rng::Pcg32;
use crate::sampling::lowdiscrepancy::r2;
use crate::Rgb;

/// The largest `f32` below 1.
const ONE_MINUS_EPS: f32 = 1.0 - f32::EPSILON / 2.0;

/// One cached direction of a stored observation.
#[derive(Clone, Copy, Debug)]
pub(super) struct CachedSample {
    /// The element the ray hit, or [`MISS`] (also for directions below the surface).
    hit: u32,
    /// The direction.
    wi: Vec3,
    /// `cos / p` with `p` the average of the grid's mixture densities.
    w: f32,
    /// The footprint point the direction was drawn at (index into [`Stored::points`]).
    point: u8,
}

/// One point of an observation's footprint, where its directions are drawn.
#[derive(Clone, Copy, Debug)]
pub(super) struct FootprintPoint {
    /// The surface point.
    position: Vec3,
    /// Unit front shading normal there.
    normal: Vec3,
    /// Unit front geometric normal there.
    geometric: Vec3,
    /// Unit direction from the point towards the camera.
    wo: Vec3,
}

/// A kept observation with its cached directions.
#[derive(Clone, Debug)]
pub(super) struct Stored {
    /// The offer's index (keys its random streams).
    pub(super) offer: u64,
    /// Batches of `K x N` samples drawn so far (1 + top-ups).
    pub(super) batches: u32,
    /// The surface element observed.
    pub(super) element: u32,
    /// The observed radiance.
    pub(super) radiance: Rgb,
    /// The footprint points the samples were drawn at.
    pub(super) points: [FootprintPoint; FOOTPRINT_POINTS],
    /// `K x N` samples, grid-major (even and odd positions are the two halves). Shared, so
    /// that cloning a fit (a snapshot of the estimator state) copies no samples.
    pub(super) samples: std::sync::Arc<[CachedSample]>,
}

/// The shading normal `ns`, or the geometric normal `ng` where `ns` turns away from the
/// viewer direction `wo` (as the path tracer shades).
fn facing_shading_normal(ns: Vec3, ng: Vec3, wo: Vec3) -> Vec3 {
    if ns.dot(wo) > 0.0 {
        ns
    } else {
        ng
    }
}

impl ObjectBrdfFit {
    /// The observation's footprint points and the rays cast to find them. One sub-pixel ray
    /// per cell of a jittered 2 x 2 grid over the pixel; a point whose ray misses the object
    /// (or sees a back face) and every point of an observation without a footprint is the
    /// centre hit.
    pub(super) fn footprint_points(
        &self,
        obs: &SpecularObservation,
        caster: &RayCaster,
        normal_of: &dyn Fn(&Hit) -> (Vec3, Vec3),
        rng: &mut Pcg32,
    ) -> ([FootprintPoint; FOOTPRINT_POINTS], u64) {
        let centre = FootprintPoint {
            position: obs.position,
            normal: facing_shading_normal(obs.normal, obs.geometric_normal, obs.wo),
            geometric: obs.geometric_normal,
            wo: obs.wo,
        };
        let mut points = [centre; FOOTPRINT_POINTS];
        let Some(fp) = obs.footprint else {
            return (points, 0);
        };
        for (i, pt) in points.iter_mut().enumerate() {
            let sx = ((i % 2) as f32 + rng.next_f32()) * 0.5 - 0.5;
            let sy = ((i / 2) as f32 + rng.next_f32()) * 0.5 - 0.5;
            let (o, d) = fp.camera.ray(fp.pixel[0] + sx, fp.pixel[1] + sy);
            let Some(h) = caster.closest_hit(o, d, 0.0, f32::INFINITY) else {
                continue;
            };
            let (ns, ng) = normal_of(&h);
            // A back face, or a degenerate triangle's zero or NaN normal: the centre instead.
            let facing = ng.dot(-d) > 0.0;
            if h.object != self.object || !facing {
                continue;
            }
            *pt = FootprintPoint {
                position: o + d * h.t,
                normal: facing_shading_normal(ns, ng, -d),
                geometric: ng,
                wo: -d,
            };
        }
        (points, FOOTPRINT_POINTS as u64)
    }

    /// Draws one batch of `K x N` directions at the footprint `points` (module docs,
    /// "Stratified directions"), casts them and caches the element each reaches.
    pub(super) fn cast(
        &self,
        points: &[FootprintPoint; FOOTPRINT_POINTS],
        caster: &RayCaster,
        element_of: &dyn Fn(&Hit) -> u32,
        rng: &mut Pcg32,
    ) -> std::sync::Arc<[CachedSample]> {
        let n = self.samples_per_lobe();
        let grid: Vec<f32> = self
            .opts
            .roughness_grid
            .iter()
            .map(|&r| alpha_from_roughness(r))
            .collect();
        let k = grid.len().max(1) as f32;
        let mut out = Vec::with_capacity(grid.len() * n);
        // Stratified uniforms, per half (even / odd samples, kept independent of each other):
        // the lobe choice stratified within each grid value's half (as many cosine as GGX
        // directions), the two direction uniforms of each lobe a randomly shifted R2
        // low-discrepancy sequence running over the whole half.
        let shifts: [[f32; 2]; 4] = std::array::from_fn(|_| [rng.next_f32(), rng.next_f32()]);
        let mut counters = [0u32; 4];
        let m = (n / 2) as f32;
        for &alpha in &grid {
            let choice: [f32; 2] = [rng.next_f32(), rng.next_f32()];
            // Footprint points in turn, from a random start per half: every point gets each
            // lobe equally often in expectation, whatever the stratified lobe choice.
            let start: [usize; 2] = [
                rng.below(FOOTPRINT_POINTS as u32) as usize,
                rng.below(FOOTPRINT_POINTS as u32) as usize,
            ];
            for i in 0..n {
                let p = (i / 2 + start[i % 2]) % FOOTPRINT_POINTS;
                let FootprintPoint {
                    position,
                    normal,
                    geometric,
                    wo,
                } = points[p];
                let u = {
                    let half = i % 2;
                    let u0 = ((i / 2) as f32 + choice[half]) / m;
                    let set = half * 2 + usize::from(u0 >= 0.5);
                    let [u1, u2] = r2(counters[set], shifts[set]);
                    counters[set] += 1;
                    [u0.min(ONE_MINUS_EPS), u1.min(ONE_MINUS_EPS), u2.min(ONE_MINUS_EPS)]
                };
                let wi = sample_mixture_dir(normal, wo, alpha, u);
                let cos = normal.dot(wi);
                // The density of the whole sample set at this point: the average over the grid.
                let pdf = grid.iter().map(|&a| mixture_pdf(normal, wo, wi, a)).sum::<f32>() / k;
                // Below the surface (shading or geometric; or failed): zero contribution, still
                // counted in N.
                if !(cos > 0.0 && geometric.dot(wi) > 0.0 && pdf > 0.0 && pdf.is_finite()) {
                    out.push(CachedSample {
                        hit: MISS,
                        wi,
                        w: 0.0,
                        point: p as u8,
                    });
                    continue;
                }
                let o = caster.offset_origin(position, geometric, wi);
                let hit = caster
                    .closest_hit(o, wi, 0.0, f32::INFINITY)
                    .map_or(MISS, |h| element_of(&h));
                out.push(CachedSample {
                    hit,
                    wi,
                    w: cos / pdf,
                    point: p as u8,
                });
            }
        }
        out.into()
    }

    /// `(A, B)` of every stored observation at perceptual roughness `phi`, gathered from
    /// `radiance_of`, as two independent halves (even and odd samples): `[(A1, B1), (A2, B2)]`.
    /// Their mean is the eq. 2 estimate with all `K x N` samples.
    pub(super) fn gather(&self, phi: f32, radiance_of: &dyn Fn(u32) -> Rgb) -> Vec<[(Rgb, Rgb); 2]> {
        let alpha = alpha_from_roughness(phi);
        self.stored
            .iter()
            .map(|s| {
                let mut h = [(Rgb::ZERO, Rgb::ZERO); 2];
                for (j, c) in s.samples.iter().enumerate() {
                    if c.hit != MISS {
                        let pt = &s.points[c.point as usize];
                        let (a, b) = non_diffuse_parts(pt.normal, pt.wo, c.wi, alpha);
                        let l = radiance_of(c.hit) * c.w;
                        h[j % 2].0 += l * a;
                        h[j % 2].1 += l * b;
                    }
                }
                let half = (s.samples.len() / 2).max(1) as f32;
                [(h[0].0 / half, h[0].1 / half), (h[1].0 / half, h[1].1 / half)]
            })
            .collect()
    }
}

impl ObjectBrdfFit {
    /// `D = (1/pi) int L cos` of every stored observation (the radiance a white Lambertian
    /// surface would send at its footprint), gathered from `radiance_of` with the cached
    /// directions' weights `cos / p`, as the same two independent halves as [`Self::gather`].
    pub(super) fn gather_diffuse(&self, radiance_of: &dyn Fn(u32) -> Rgb) -> Vec<[Rgb; 2]> {
        self.stored
            .iter()
            .map(|s| {
                let mut h = [Rgb::ZERO; 2];
                for (j, c) in s.samples.iter().enumerate() {
                    if c.hit != MISS {
                        h[j % 2] += radiance_of(c.hit) * c.w;
                    }
                }
                let half = (s.samples.len() / 2).max(1) as f32 * std::f32::consts::PI;
                [h[0] / half, h[1] / half]
            })
            .collect()
    }
}
