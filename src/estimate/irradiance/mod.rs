//! Irradiance per element by Monte Carlo against the observed radiance field, kept as a
//! sparse operator of cached ray hits.
//!
//! **Estimator.** For element `x` with front normal `n`, sample `j` draws a point `p_j`
//! uniformly on the element and a cosine-weighted direction `w_j` about `n` (density
//! `cos / pi`), and casts one ray. With `L_j` the radiance of the element hit (its observed
//! mean), `E = integral L (n.w) dw` is estimated by `E ~ pi / N sum_j L_j`: unbiased for the
//! irradiance averaged over the element's area, *given* the radiance field. Its biases are
//! those of the field: views of the hit surface stand in for the radiance it sends towards
//! `x` (exact for Lambertian surfaces, an approximation for glossy ones), and unobserved
//! surfaces are filled in (below).
//!
//! **Sparse operator.** Geometry is fixed, so the element each ray hits (or the miss) is
//! cached. Re-gathering after the radiance field changed ([`IrradianceOperator::gather`])
//! is the sparse product `E = pi / N H L` with `H` the hit-count matrix: no new rays.
//!
//! **Side.** Elements are observed on their front (counter-clockwise) side only: observing
//! drops back-facing pixels, so "the side facing the cameras" is the front normal. A ray
//! that reaches the *back* of an element finds no observed radiance there (the back of a
//! one-sided emitter is dark, the back of a wall faces what the cameras never saw); it
//! contributes zero and counts in [`ElementIrradiance::unknown_fraction`].
//!
//! **Unobserved hits.** The front of an element no frame has seen yet is *filled*, and
//! counted in [`ElementIrradiance::filled_fraction`] (never in the observed fraction, so
//! filled light lowers the confidence). [`IrradianceOperator::gather`] fills it with the
//! area-weighted mean radiance of the observed elements of the same object (zero and
//! unknown when the object was never observed). [`IrradianceOperator::gather_filled`] is
//! the radiosity step: unobserved elements get rays of their own
//! ([`IrradianceOperator::add_unobserved_elements`]), and those of a reflecting object
//! ([`Fill::Reflect`]) are solved for as `L = rho / pi E(element)`, a few Jacobi sweeps so
//! that unobserved surfaces light each other, while an emitter's are given a constant
//! ([`Fill::Constant`]). So a partly seen ceiling is bright above the lit floor and dark
//! in its corners, instead of uniformly at its mean. Which albedo each object reflects
//! with is decided in [`super::unobserved`]. Misses (rays leaving the mesh) contribute
//! zero and count as unknown.
//!
//! **Covered points.** The observed radiance of an element is a mean over the points the
//! cameras saw, and `E` must average the same surface. Part of an element can lie under an
//! object resting on it (a lamp standing on a table, a cup on a shelf) or behind a picture
//! hung on a wall: no camera sees it, and its rays all hit the object's underside a few
//! millimetres away (the front of a lamp's bottom face: the full emission over the whole
//! hemisphere). Counted, such points raise the `E` of the elements under a lamp several
//! times over and read the table dark. So each sample first probes along the element's
//! front normal: a surface within [`COVER_DISTANCE`] marks the point covered
//! ([`HIT_COVERED`]), and the sample is left out of every estimate of the element (its
//! `E`, its fractions, its hit counts), as are next-event samples from covered points; `E`
//! is then the irradiance averaged over the uncovered part. Only samples whose own ray hit
//! within [`COVER_DISTANCE`] of the element's plane are probed (a covered point's rays all
//! do, but for grazing ones that slip out through the gap), so the probe, a ray of that
//! length, is cast for a few samples in a hundred.
//!
//! **Light that changes along an element.** `E` is the mean over the element, but what
//! divides it into observed radiance is the light at the points the cameras saw
//! ([`crate::estimate::albedo`], "Where on the element"). So the gathers whose `E` is divided
//! into radiance also fit, per strategy (the cosine samples; each light's next-event
//! samples) and per channel, the least-squares plane `y = a + g . d` of the samples' shares
//! of `E` on their points' coordinates `d` in the element's plane (covered points left out,
//! uncovered ones that found nothing at zero), and sum the strategies' gradients
//! ([`ElementIrradiance::gradient`]); [`ElementIrradiance::irradiance_at`] is the model at
//! a point. A gradient is shrunk by its significance, by `1 - 4 / z^2` (at least 0) with
//! `z^2 = n g^T C g / s^2` (`C` the points' covariance, `s^2` the fit's residual
//! variance): the light over a small element or under a flat ceiling changes by less than
//! the noise, and a gradient fitted to noise would only add noise where the observed point
//! is off the centroid. The points need no storage: they follow from the sample's index
//! (the rotated Halton point; the next-event sample's keyed stream). The fit costs about
//! as much as the gather, so only observed elements get it, and only in the gathers whose
//! `E` is divided into radiance ([`IrradianceOperator::gather`], the last of
//! [`super::unobserved`]'s iterates): not in the radiosity sweeps, the refinement's
//! statistics or the unit gathers of clipped emitters.
//!
//! **Confidence.** Since directions are cosine-weighted, the fraction of samples that hit
//! observed fronts estimates the fraction of the cosine-weighted hemisphere that reaches
//! observed surfaces: [`ElementIrradiance::observed_fraction`], the confidence of `E`.
//!
//! **Sampling and refinement.** Sample `j` of element `e` takes its four uniforms from the
//! Halton sequence (bases 2, 3 for the direction, 5, 7 for the point) at index `j`, shifted
//! by a Cranley-Patterson rotation keyed by `(seed, e)`: any prefix of an element's samples
//! is well stratified, so samples can be added progressively
//! ([`IrradianceOperator::refine`]) and the result never depends on thread timing. The
//! relative standard error reported uses the i.i.d. variance formula, which is
//! conservative for stratified samples. `refine` spends its budget on the observed
//! elements whose relative standard error exceeds the target, in proportion to the samples
//! each needs to reach it.
//!
//! **Variance from small bright emitters: next-event estimation.** A lamp far brighter
//! than the walls and seen under a small solid angle is hit by few cosine samples, so most
//! of the variance of `E` comes from it (a lamp 50 times brighter than the walls, hit by 3 %
//! of a floor element's samples, leaves about 20 % relative error at 256 samples), and
//! ratios of sums over many elements average out only part of it. So once an object is
//! detected as a light (apparent albedo `pi sum a L / sum a E` over its elements lit with
//! confidence at least 0.5 above [`IrradianceOptions::light_min_apparent_albedo`], any
//! channel; or over its elements below that confidence whose samples found observed or
//! filled radiance in at least half their directions, above four times it), every observed
//! element (except its own) also gets
//! [`IrradianceOptions::light_samples`] next-event samples towards it (the elements of
//! other lights included: a ceiling over a small bright lamp, its irradiance short of the
//! lamp's light, reads as a light itself, and without the samples would stay so): a point uniform on
//! the element, a point uniform in area on the light (density `1 / A` in area,
//! `p_L = d^2 / (cos_y A)` in solid angle), one shadow ray; the element of the light reached
//! is cached like a cosine hit, with `cos_x` and `p_L`. The two strategies are combined by
//! the balance heuristic of multiple importance sampling: with `n_C` cosine samples
//! (`p_C = cos_x / pi`) and `n_L` light samples, every sample of either strategy that
//! reaches the light contributes `L cos_x / (n_C p_C + n_L p_L)`, every other cosine sample
//! `pi L / n_C` as before. Unbiased for any object sampled as a light (the weights sum to
//! one wherever both strategies reach its front), so a light detected by mistake only costs
//! rays; near a large emitter (the floor under a window) the cosine samples carry the
//! weight, far from a small one the light samples. For the cosine samples that reach a
//! light, `p_L` needs the hit distance: it is recomputed once from the sample's ray (stored
//! with the hit's index), never at gather time. Detection runs in
//! [`IrradianceOperator::refine`] and the unbounded [`IrradianceOperator::add_new_elements`]
//! from the current field; samples already cast towards an object stay valid (and used)
//! whether or not it is still detected. Light samples are counted in the ray budgets: new
//! elements get them with their initial samples, elements seen before a light was detected
//! from `refine`'s budget before any variance-driven refinement. Confidence
//! (`observed_fraction` and the other fractions) is still the cosine samples' alone.
//!
//! **Layout.** This file holds the operator, its options and results, and its accessors;
//! the steps live beside it:
//! - `cosine.rs`: the cosine-weighted samples of an element (rotated Halton points) and
//!   casting them into the cache;
//! - `nee.rs`: light detection and the next-event samples towards lights;
//! - `refine.rs`: taking in newly observed elements and variance-driven refinement;
//! - `gather.rs`: the sparse gather, both strategies combined by the balance heuristic;
//! - `radiosity.rs`: rays for unobserved elements and the filled (radiosity) gather.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::element::SurfaceElements;
use super::radiance::RadianceField;
use crate::raycast::RayCaster;
use crate::Rgb;
use glam::Vec3;

mod cosine;
mod gather;
mod nee;
mod radiosity;
mod refine;

use nee::{ElementLights, LightGeometry};

/// Cached hit: the ray left the mesh.
pub const HIT_MISS: u32 = u32::MAX;
/// Cached hit: the ray reached the back side of an element.
pub const HIT_BACK: u32 = u32::MAX - 1;
/// Cached hit: the sample's point is covered (module docs, "Covered points"): it is not part
/// of the element's visible surface and the sample does not count.
pub const HIT_COVERED: u32 = u32::MAX - 2;

/// A sample point with a surface this close (metres) along the element's front normal is
/// covered (module docs, "Covered points"): under an object resting on it, behind a frame
/// hung on it. No camera sees such a point, so it cannot be part of what the element's
/// observed radiance averages.
pub const COVER_DISTANCE: f32 = 0.01;

/// Settings of the irradiance operator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IrradianceOptions {
    /// Samples an element gets when it first enters the operator. Default 128.
    pub initial_samples: u32,
    /// Relative standard error of `E` (luminance) that [`IrradianceOperator::refine`] aims
    /// for. Default 0.05.
    pub target_rel_error: f32,
    /// Most samples any element gets. Default 4096.
    pub max_samples: u32,
    /// Most cached samples (cosine hits and next-event samples, all elements together) that
    /// [`IrradianceOperator::refine`]'s variance-driven refinement adds to: once the cache
    /// holds this many, refinement stops (initial, next-event and radiosity samples of newly
    /// seen elements are still cast: they are each element's minimum). This bounds the
    /// memory of a capture of any length: 4 bytes per cosine sample, 12 per next-event
    /// sample. Default 2^26 (67 M samples, about 256 MB of cosine hits).
    pub max_cached_samples: u64,
    /// Next-event samples per observed element towards each light (module docs,
    /// "Next-event estimation"); 0 disables next-event estimation. Default 16.
    pub light_samples: u32,
    /// An object is sampled as a light once its apparent albedo (`pi sum a L / sum a E`
    /// over its confidently lit observed elements, any channel) exceeds this. Default 2:
    /// an emitter clearly brighter than reflection allows (a lamp reads tens), not a wall
    /// whose irradiance is still under-estimated early in a capture.
    pub light_min_apparent_albedo: f32,
}

impl Default for IrradianceOptions {
    fn default() -> Self {
        IrradianceOptions {
            initial_samples: 128,
            target_rel_error: 0.05,
            max_samples: 4096,
            max_cached_samples: 1 << 26,
            light_samples: 16,
            light_min_apparent_albedo: 2.0,
        }
    }
}

/// The gathered irradiance of one element.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElementIrradiance {
    /// Irradiance estimate `E`, per channel.
    pub irradiance: Rgb,
    /// Samples (cached rays) behind it.
    pub samples: u32,
    /// The part of `irradiance` that came from observed element fronts (filled light and
    /// unknown directions left out), per channel.
    pub observed_irradiance: Rgb,
    /// Fraction of samples that reached observed element fronts: the confidence.
    pub observed_fraction: f32,
    /// Fraction that reached unobserved fronts filled with their object's mean.
    pub filled_fraction: f32,
    /// The part of `irradiance` that came from unobserved fronts of emitters filled at their
    /// emission ([`Fill::Emit`]), per channel: filled light, but known (an emitter's unseen
    /// part shines like its seen part), unlike a reflector's guessed fill.
    pub emitted_fill_irradiance: Rgb,
    /// Fraction of samples (within `filled_fraction`) that reached such emitter fronts.
    pub emitted_fill_fraction: f32,
    /// Fraction of samples (within `filled_fraction`) that reached objects no frame saw,
    /// filled by the radiosity solve: a guess that holds no light nobody saw (a lamp never
    /// in view), unlike the fill of a seen object's unseen part.
    pub guessed_fraction: f32,
    /// Fraction that contributed zero for lack of knowledge: misses, back sides, fronts of
    /// objects never observed.
    pub unknown_fraction: f32,
    /// Relative standard error of the luminance of `E` (i.i.d. formula; infinite when the
    /// estimate is zero).
    pub rel_std_error: f32,
    /// Fraction of the element's samples whose point is not covered (module docs, "Covered
    /// points"): the share of its area that is surface a camera can see, 1 for an element
    /// nothing rests on.
    pub uncovered_fraction: f32,
    /// Per channel, the gradient of `E` along the element (world space, per metre; module
    /// docs, "Light that changes along an element"); zero where it was not fitted.
    pub gradient: [Vec3; 3],
    /// With `gradient`, what makes the linear model exact at the samples' mean points
    /// ([`Self::irradiance_at`]).
    pub gradient_offset: Vec3,
}

impl ElementIrradiance {
    /// Fraction of samples that found known radiance: observed fronts, or the filled unseen
    /// part of an object some frame saw (objects no frame saw, [`Self::guessed_fraction`],
    /// left out). What the emitter test and light detection take as covered by estimated
    /// light.
    pub fn known_fraction(&self) -> f64 {
        let filled = (self.filled_fraction - self.guessed_fraction).max(0.0);
        (self.observed_fraction.clamp(0.0, 1.0) as f64 + filled as f64).min(1.0)
    }

    /// The irradiance at the point `d` from the element's centroid
    /// ([`SurfaceElements::centroid`]) by the linear model of `E` along the element
    /// (module docs, "Light that changes along an element"); `irradiance` where no gradient
    /// was fitted. Not clamped: a steep model far from the samples can go negative.
    pub fn irradiance_at(&self, d: Vec3) -> Rgb {
        let g = &self.gradient;
        self.irradiance + Vec3::new(g[0].dot(d), g[1].dot(d), g[2].dot(d)) + self.gradient_offset
    }
}

/// Cached hits of every element's irradiance rays: the sparse gather operator.
#[derive(Clone, Debug)]
pub struct IrradianceOperator {
    elements: Arc<SurfaceElements>,
    opts: IrradianceOptions,
    /// Seed of the sample rotations (module docs).
    seed: u64,
    /// Per element, its cached hits; shared copy-on-write, so that a clone of the operator
    /// (the state a snapshot is solved from) copies no hits.
    hits: Vec<Arc<Vec<u32>>>,
    /// Per element, its next-event samples and the cosine hits on its lights (shared
    /// copy-on-write like `hits`).
    lights: Vec<Arc<ElementLights>>,
    /// Geometry of every object ever sampled as a light, by object id.
    light_geometry: BTreeMap<u32, Arc<LightGeometry>>,
    /// The objects currently detected as lights (sorted): new next-event samples go to these.
    active_lights: Vec<u32>,
    /// Calls of [`Self::refine`] so far (keys the subset of elements its statistics use).
    refinements: u64,
    rays: u64,
    /// Samples held in `hits` and `lights`, all elements together.
    cached: u64,
    /// Every element below this index is observed or has its radiosity samples
    /// ([`Self::add_unobserved_elements_within`] starts here: elements never leave either
    /// state, so each call's scan is bounded by the work it does).
    unobserved_done: u32,
    /// The `samples` argument `unobserved_done` was established for.
    unobserved_samples: u32,
    /// How far into the field's first-seen order new elements have been taken in.
    new_done: usize,
    /// The observed elements with their initial samples, in the order they got them, and
    /// by object: what refinement and light top-ups iterate over (never every element).
    registered: Arc<Vec<u32>>,
    by_object: BTreeMap<u32, Arc<Vec<u32>>>,
    /// Where the next refinement window starts in `registered`.
    refine_cursor: usize,
    /// Where the top-up of next-event samples for lights detected after elements were
    /// registered continues in `registered`, and the light set it tops up towards.
    light_cursor: usize,
    light_cursor_for: Vec<u32>,
}

/// How [`IrradianceOperator::gather_filled`] fills the unobserved elements of an object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fill {
    /// A diffuse reflector of this albedo: `L = rho / pi E(element)`, solved for (radiosity).
    Reflect(Rgb),
    /// A constant radiance (an object's mean observed radiance when it has no albedo).
    Constant(Rgb),
    /// An emitter's unseen part at this emission (its mean observed radiance): constant like
    /// [`Fill::Constant`], and counted in [`ElementIrradiance::emitted_fill_irradiance`].
    Emit(Rgb),
    /// A diffuse reflector of this albedo that also emits light inferred for it
    /// ([`crate::estimate::inferred`]): `L = rho / pi E + L_e`, solved like
    /// [`Fill::Reflect`]; filled light, a guess like any reflector's.
    Inferred {
        /// The reflector's albedo.
        albedo: Rgb,
        /// The inferred emission `L_e`.
        emission: Rgb,
    },
    /// An emitter whose pixels clipped ([`crate::estimate::RadianceField::clipped_objects`]):
    /// every element of the object, observed or not, sends this radiance (its emission as
    /// solved, at least the clip level), counted as observed light.
    Clipped(Rgb),
    /// No estimate: rays reaching them contribute zero and count as unknown.
    Unknown,
}

/// The result of [`IrradianceOperator::gather_filled`].
#[derive(Clone, Debug)]
pub struct FilledGather {
    /// Per element, as [`IrradianceOperator::gather`] returns it.
    pub irradiance: Vec<Option<ElementIrradiance>>,
    /// Per element, the radiance rays reaching its front find: its observed mean, or the
    /// filled (solved) radiance of an unobserved element; `None` when unknown.
    pub radiance: Vec<Option<Rgb>>,
}

impl IrradianceOperator {
    /// An operator with no samples yet, its sample rotations keyed by `seed`.
    pub fn new(elements: Arc<SurfaceElements>, opts: IrradianceOptions, seed: u64) -> Self {
        let n = elements.len();
        // One shared empty cache for every element (copied on first write): a Replica-scale
        // mesh allocates nothing per element until it is sampled.
        let empty = Arc::new(ElementLights::default());
        let no_hits: Arc<Vec<u32>> = Arc::new(Vec::new());
        IrradianceOperator {
            elements,
            opts,
            seed,
            hits: vec![no_hits; n],
            lights: vec![empty; n],
            light_geometry: BTreeMap::new(),
            active_lights: Vec::new(),
            refinements: 0,
            rays: 0,
            cached: 0,
            unobserved_done: 0,
            unobserved_samples: 0,
            new_done: 0,
            registered: Arc::new(Vec::new()),
            by_object: BTreeMap::new(),
            refine_cursor: 0,
            light_cursor: 0,
            light_cursor_for: Vec::new(),
        }
    }

    /// An operator with [`IrradianceOptions::initial_samples`] rays cast for every element
    /// `field` has observed, its sample rotations keyed by `seed`.
    pub fn build(caster: &RayCaster, field: &RadianceField, opts: IrradianceOptions, seed: u64) -> Self {
        let mut op = Self::new(field.elements().clone(), opts, seed);
        op.add_new_elements(caster, field);
        op
    }

    /// Rays cast so far.
    pub fn rays_cast(&self) -> u64 {
        self.rays
    }

    /// Samples held in the cache, all elements together (cosine and next-event samples;
    /// bounded for refinement by [`IrradianceOptions::max_cached_samples`]).
    pub fn cached_samples(&self) -> u64 {
        self.cached
    }

    /// Samples of element `e` so far.
    pub fn samples(&self, e: u32) -> u32 {
        self.hits[e as usize].len() as u32
    }

    /// The cached hits of element `e`: element ids, [`HIT_MISS`] or [`HIT_BACK`].
    pub fn hits(&self, e: u32) -> &[u32] {
        &self.hits[e as usize]
    }

    /// The objects currently sampled as lights by next-event estimation (sorted ids).
    pub fn lights(&self) -> &[u32] {
        &self.active_lights
    }

    /// Next-event samples of element `e` towards light object `object` so far.
    pub fn light_samples(&self, e: u32, object: u32) -> usize {
        self.lights[e as usize].samples_towards(object)
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::element::ElementOptions;
    use super::super::observe::{FrameObservations, Observation};
    use super::super::radiance::RadianceOptions;
    use super::*;
    use crate::mesh::Mesh;
    use glam::Vec3;

    /// An inward box (a closed room) whose every element is observed at radiance 1: the
    /// irradiance everywhere is pi (a furnace), with full confidence.
    #[test]
    fn furnace_room_reads_pi() {
        let room = crate::shapes::shape_mesh(
            &crate::shapes::ShapeDesc::Box {
                min: [0.0, 0.0, 0.0],
                max: [2.0, 1.5, 1.0],
                inward: true,
            },
            3,
        )
        .unwrap();
        let mesh = Mesh::new(room.positions, None, room.triangles, Some(room.face_object)).unwrap();
        let caster = RayCaster::new(&mesh);
        let el = elements_of(&mesh, 0.5);
        // Observe all but the elements of triangle 0; they are filled from their object.
        let skip = el.elements_of_triangle(0);
        let field = observed_at_centroids(&mesh, &el, |e| (!skip.contains(&e)).then_some(Rgb::ONE));
        assert_eq!(field.observed_count(), el.len() - skip.len());
        let mut op = operator(&caster, &field, 64, 0);
        let g = op.gather(&field);
        let mut some_filled = false;
        let (mut unknown, mut total) = (0.0f64, 0.0f64);
        for (e, g) in g.iter().enumerate() {
            let e = e as u32;
            if skip.contains(&e) {
                assert!(g.is_none());
                continue;
            }
            let g = g.unwrap();
            // A ray may very rarely slip past a room corner it starts next to (seen once
            // in 17k rays: a point 2e-5 m from the corner); such a sample reads zero.
            let expect = std::f32::consts::PI * (1.0 - g.unknown_fraction);
            assert!((g.irradiance - Rgb::splat(expect)).abs().max_element() < 1e-4, "{g:?}");
            // Unit radiance everywhere: the observed part is pi times the observed fraction.
            let observed = std::f32::consts::PI * g.observed_fraction;
            assert!(
                (g.observed_irradiance - Rgb::splat(observed)).abs().max_element() < 1e-4,
                "{g:?}"
            );
            assert!((g.observed_fraction + g.filled_fraction + g.unknown_fraction - 1.0).abs() < 1e-6);
            assert!(g.unknown_fraction < 0.02, "{g:?}");
            unknown += g.unknown_fraction as f64 * g.samples as f64;
            total += g.samples as f64;
            some_filled |= g.filled_fraction > 0.0;
        }
        assert!(some_filled);
        assert!(unknown / total < 1e-3, "{unknown} of {total}");
        // Zero variance everywhere: refine adds nothing beyond new elements.
        assert_eq!(op.refine(&caster, &field, 10_000), 0);
    }

    /// A furnace room (every surface observed at radiance 1) with a box resting 0.1 mm above
    /// its floor, the box's bottom face observed at radiance 100 (a lamp's underside). An
    /// uncovered floor point sees radiance 1 in every direction but a sliver through the
    /// gap, so its irradiance is pi; a point under the box would see 100 over its whole
    /// hemisphere. Covered points are left out (module docs, "Covered points"), so every
    /// floor element reads pi, those the box partly covers included, and an element wholly
    /// under it has no confidence.
    #[test]
    fn points_under_a_resting_box_are_left_out() {
        use crate::shapes::{shape_mesh, ShapeDesc};
        let mut mesh = shape_mesh(
            &ShapeDesc::Box {
                min: [0.0, 0.0, 0.0],
                max: [2.0, 1.5, 1.0],
                inward: true,
            },
            1,
        )
        .unwrap();
        let lamp = shape_mesh(
            &ShapeDesc::Box {
                min: [0.6, 0.5, 0.0001],
                max: [1.1, 0.9, 0.3],
                inward: false,
            },
            2,
        )
        .unwrap();
        mesh.append(&lamp);
        let caster = RayCaster::new(&mesh);
        let el = elements_of(&mesh, 0.2);
        let underside = |e: u32| el.object(e) == 2 && el.normal(e).z < -0.9;
        let floor = |e: u32| el.object(e) == 1 && el.normal(e).z > 0.9;
        let field = observed_at_centroids(&mesh, &el, |e| {
            Some(if underside(e) { Rgb::splat(100.0) } else { Rgb::ONE })
        });
        assert_eq!(field.observed_count(), el.len());
        let op = operator(&caster, &field, 256, 0);
        let g = op.gather(&field);
        let inside = |p: Vec3| p.x > 0.6 && p.x < 1.1 && p.y > 0.5 && p.y < 0.9;
        let (mut partly, mut wholly, mut clear) = (Vec::new(), 0, Vec::new());
        for e in (0..el.len() as u32).filter(|&e| floor(e)) {
            let g = g[e as usize].unwrap();
            let under = el.corners(e).iter().filter(|&&p| inside(p)).count();
            if under == 3 {
                wholly += 1;
                assert_eq!(g.observed_fraction, 0.0, "{g:?}");
            } else if under > 0 {
                partly.push(g.irradiance.x as f64 / std::f64::consts::PI / (1.0 - g.unknown_fraction as f64));
            } else {
                // A ray may slip past a room corner it starts next to and read zero.
                let expect = std::f32::consts::PI * (1.0 - g.unknown_fraction);
                clear.push((e, (g.irradiance.x - expect).abs()));
            }
        }
        // Points just outside the box see its underside through the gap at grazing angles
        // (light that truly arrives there): a few samples in a thousand; counted, the points
        // under the box would make these elements read tens of times pi.
        partly.sort_by(f64::total_cmp);
        let mean = partly.iter().sum::<f64>() / partly.len().max(1) as f64;
        assert!(
            (partly[partly.len() / 2] - 1.0).abs() < 1e-3 && mean < 1.2,
            "{partly:?}"
        );
        assert!(
            partly.len() > 4 && wholly > 0,
            "{} partly and {wholly} wholly covered",
            partly.len()
        );
        assert!(clear.iter().all(|c| c.1 < 1e-4), "{clear:?}");
    }

    /// A lamp whose samples reach mostly unseen surface is still sampled as a light: a 2 m
    /// floor with a 0.2 m lamp (radiance 10, facing down) 0.25 m above its middle, one
    /// floor element in eight observed (radiance 0.1). The lamp's samples find observed
    /// fronts in about a twentieth of their directions and the floor's filled part in 90 %
    /// (measured 0.05 and 0.90), so its irradiance is known but mostly filled, and its
    /// apparent albedo (measured 105) passes the test that elements lit mostly by filled light get. Every
    /// observed floor element gets its next-event samples towards the lamp. A floor
    /// element's apparent albedo is far below the threshold: the floor is not a light.
    #[test]
    fn a_lamp_lighting_mostly_unseen_surface_is_sampled_as_a_light() {
        let (h, half) = (0.25f32, 0.1f32);
        let l0 = Vec3::new(-half, -half, h);
        let mesh = lamp_over_floor(-1.0, 1.0, l0, half);
        let caster = RayCaster::new(&mesh);
        let el = elements_of(&mesh, 0.25);
        let seen = |e: u32| el.object(e) == 2 || e.is_multiple_of(8);
        let field = observed_at_centroids(&mesh, &el, |e| {
            seen(e).then(|| Rgb::splat(if el.object(e) == 2 { 10.0 } else { 0.1 }))
        });
        let opts = IrradianceOptions {
            initial_samples: 256,
            light_samples: 16,
            ..Default::default()
        };
        let op = IrradianceOperator::build(&caster, &field, opts, 1);
        let g = op.gather(&field);
        let lamp: Vec<ElementIrradiance> = (0..el.len())
            .filter(|&e| el.object(e as u32) == 2)
            .map(|e| g[e].unwrap())
            .collect();
        let observed = lamp.iter().map(|g| g.observed_fraction).sum::<f32>() / lamp.len() as f32;
        let filled = lamp.iter().map(|g| g.filled_fraction).sum::<f32>() / lamp.len() as f32;
        assert!(
            observed < 0.3 && filled > 0.5,
            "the lamp's samples: observed {observed}, filled {filled}"
        );
        assert_eq!(op.lights(), &[2]);
        let floor: Vec<u32> = (0..el.len() as u32).filter(|&e| el.object(e) == 1 && seen(e)).collect();
        assert!(floor.len() >= 4, "{} observed floor elements", floor.len());
        for e in floor {
            assert_eq!(op.light_samples(e, 2), 16, "floor element {e}");
        }
    }

    /// A 1 m floor lit only by a small square lamp 0.25 m above one side of it: the light
    /// falls off several times across each 0.33 m element. The linear model of `E` along an
    /// element ([`ElementIrradiance::irradiance_at`]) must follow the light that a
    /// quadrature over the lamp gives at points inside the element far closer than the
    /// element's mean does (its squared error at most a third of the mean's; measured 0.26,
    /// the rest in the elements under the lamp, whose light peaks inside them), and it must
    /// keep the mean at the element's centroid.
    #[test]
    fn the_gradient_follows_light_that_changes_along_an_element() {
        let (h, half, lamp_at, radiance) = (0.25f32, 0.1f32, Vec3::new(0.2, 0.5, 0.0), 10.0f32);
        let l0 = lamp_at + Vec3::new(-half, -half, h);
        let mesh = lamp_over_floor(0.0, 1.0, l0, half);
        let caster = RayCaster::new(&mesh);
        let el = elements_of(&mesh, 0.5);
        let field = observed_at_centroids(&mesh, &el, |e| {
            Some(Rgb::splat(if el.object(e) == 2 { radiance } else { 0.0 }))
        });
        let op = operator(&caster, &field, 2048, 3);
        let g = op.gather(&field);
        // The direct irradiance at floor point `p`: a 200 x 200 midpoint rule over the lamp.
        let exact = |p: Vec3| {
            let n = 200;
            let cell = 2.0 * half / n as f32;
            let mut sum = 0.0f64;
            for i in 0..n {
                for j in 0..n {
                    let y = l0 + Vec3::new((i as f32 + 0.5) * cell, (j as f32 + 0.5) * cell, 0.0);
                    let v = y - p;
                    let d2 = v.length_squared();
                    let cos = v.z / d2.sqrt();
                    sum += (cos * cos / d2) as f64;
                }
            }
            sum * (cell * cell * radiance) as f64
        };
        let (mut err_mean, mut err_linear, mut tested) = (0.0f64, 0.0f64, 0);
        for e in (0..el.len() as u32).filter(|&e| el.object(e) == 1) {
            let c = el.centroid(e);
            if (c - lamp_at).length() > 0.45 {
                continue;
            }
            let g = g[e as usize].unwrap();
            assert!(
                (g.irradiance_at(Vec3::ZERO).x - g.irradiance.x).abs() <= 0.02 * g.irradiance.x,
                "element {e}: {g:?}"
            );
            for corner in el.corners(e) {
                let p = c + (corner - c) * 0.6;
                let want = exact(p);
                err_mean += (g.irradiance.x as f64 - want).powi(2);
                err_linear += (g.irradiance_at(p - c).x as f64 - want).powi(2);
                tested += 1;
            }
        }
        assert!(tested >= 12, "{tested} points");
        assert!(
            err_linear <= err_mean / 3.0,
            "squared error: linear {err_linear}, mean {err_mean}"
        );
    }

    /// The square floor `[lo, hi]^2` at z = 0 facing up (object 1) and a square lamp of side
    /// `2 half` with corner `l0`, facing down (object 2).
    fn lamp_over_floor(lo: f32, hi: f32, l0: Vec3, half: f32) -> Mesh {
        let positions = vec![
            Vec3::new(lo, lo, 0.0),
            Vec3::new(hi, lo, 0.0),
            Vec3::new(hi, hi, 0.0),
            Vec3::new(lo, hi, 0.0),
            l0,
            l0 + Vec3::new(2.0 * half, 0.0, 0.0),
            l0 + Vec3::new(2.0 * half, 2.0 * half, 0.0),
            l0 + Vec3::new(0.0, 2.0 * half, 0.0),
        ];
        let triangles = vec![[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]];
        Mesh::new(positions, None, triangles, Some(vec![1, 1, 2, 2])).unwrap()
    }

    /// The elements of `mesh` at cells of at most `max_edge` metres.
    fn elements_of(mesh: &Mesh, max_edge: f32) -> Arc<SurfaceElements> {
        Arc::new(SurfaceElements::new(
            mesh,
            &ElementOptions {
                max_edge,
                max_splits: 64,
            },
        ))
    }

    /// The operator of `field` with `initial_samples` samples per element.
    fn operator(caster: &RayCaster, field: &RadianceField, initial_samples: u32, seed: u64) -> IrradianceOperator {
        IrradianceOperator::build(
            caster,
            field,
            IrradianceOptions {
                initial_samples,
                ..Default::default()
            },
            seed,
        )
    }

    /// A field over `el` (elements of `mesh`) with one frame seeing each element at its
    /// centroid, head on, at `radiance(e)`; elements it gives `None` stay unobserved.
    fn observed_at_centroids(
        mesh: &Mesh,
        el: &Arc<SurfaceElements>,
        radiance: impl Fn(u32) -> Option<Rgb>,
    ) -> RadianceField {
        let observations = (0..el.len() as u32)
            .filter_map(|e| {
                let [a, b, c] = el.corners(e);
                let [p0, p1, p2] = mesh.corners(el.triangle(e) as usize);
                let m = glam::Mat3::from_cols(p1 - p0, p2 - p0, mesh.face_normal(el.triangle(e) as usize));
                let bc = m.inverse() * ((a + b + c) / 3.0 - p0);
                Some(Observation {
                    triangle: el.triangle(e),
                    bary: [bc.x, bc.y],
                    radiance: radiance(e)?,
                    wo: el.normal(e),
                    cos_o: 1.0,
                    pixel: [0.0, 0.0],
                })
            })
            .collect();
        let mut field = RadianceField::new(el.clone(), RadianceOptions::default(), 0);
        field.add_frame(&FrameObservations {
            frame_index: 0,
            camera_centre: Vec3::ONE,
            camera: None,
            observations,
            mixed: Vec::new(),
            clipped: Vec::new(),
            counts: Default::default(),
        });
        field
    }

    /// An inward icosphere of radius 1 (a closed enclosure; 1280 triangles, one element
    /// each). Objects by the height of a triangle's centroid: 1 above z = 0.5 (a cap), 3
    /// below z = -0.3, 2 between. Inside a sphere the form factor from any point to a patch
    /// is the patch's share of the sphere's area (`cos_i = cos_j = r / 2R`), so the
    /// irradiance is `pi` times the area-weighted mean radiance of the whole sphere,
    /// wherever it is gathered (up to the tessellation): radiosity with an analytic answer.
    pub(in crate::estimate) fn inward_sphere() -> (Mesh, RayCaster, Arc<SurfaceElements>) {
        let s = crate::shapes::shape_mesh(
            &crate::shapes::ShapeDesc::Sphere {
                center: [0.0; 3],
                radius: 1.0,
                subdivisions: 3,
                smooth: false,
            },
            0,
        )
        .unwrap();
        let tris: Vec<[u32; 3]> = s.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect();
        let ids = tris
            .iter()
            .map(|t| {
                let z = t.iter().map(|&v| s.positions[v as usize].z).sum::<f32>() / 3.0;
                if z > 0.5 {
                    1
                } else if z < -0.3 {
                    3
                } else {
                    2
                }
            })
            .collect();
        let mesh = Mesh::new(s.positions, None, tris, Some(ids)).unwrap();
        let caster = RayCaster::new(&mesh);
        let el = Arc::new(SurfaceElements::new(
            &mesh,
            &ElementOptions {
                max_edge: f32::INFINITY,
                max_splits: 1,
            },
        ));
        assert_eq!(el.len(), 1280);
        (mesh, caster, el)
    }

    /// A field over `el` with one frame seeing each `(element, radiance)` at its centroid,
    /// head on.
    pub(in crate::estimate) fn observed(el: &Arc<SurfaceElements>, seen: &[(u32, Rgb)]) -> RadianceField {
        let mut field = RadianceField::new(el.clone(), RadianceOptions::default(), 0);
        let observations = seen
            .iter()
            .map(|&(e, radiance)| Observation {
                triangle: el.triangle(e),
                bary: [1.0 / 3.0, 1.0 / 3.0],
                radiance,
                wo: el.normal(e),
                cos_o: 1.0,
                pixel: [0.0, 0.0],
            })
            .collect();
        field.add_frame(&FrameObservations {
            frame_index: 0,
            camera_centre: Vec3::ZERO,
            camera: None,
            observations,
            mixed: Vec::new(),
            clipped: Vec::new(),
            counts: Default::default(),
        });
        field
    }

    /// Area-weighted mean of `f(e)` over the elements `pick` selects.
    pub(super) fn area_mean(el: &SurfaceElements, pick: impl Fn(u32) -> bool, f: impl Fn(u32) -> f64) -> f64 {
        let (mut s, mut a) = (0.0, 0.0);
        for e in (0..el.len() as u32).filter(|&e| pick(e)) {
            s += f(e) * el.area(e) as f64;
            a += el.area(e) as f64;
        }
        s / a
    }
}
