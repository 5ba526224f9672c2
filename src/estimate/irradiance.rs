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
//! of the variance of `E` comes from it (on the sample room's floor: a 3 % chance per sample
//! of a lamp 50 times brighter than the walls, about 20 % relative error at 256 samples; in
//! the loft test scene it put wall_west_right's albedo 5.6 % low and the crate's 4.9 % low
//! through `E` alone, with 128 samples per element). Ratios of sums over many elements
//! average some of it out, not all. So once an object is detected as a light (apparent
//! albedo `pi sum a L / sum a E` over its elements lit with confidence at least 0.5 above
//! [`IrradianceOptions::light_min_apparent_albedo`], any channel), every observed element
//! (except those of lights) also gets [`IrradianceOptions::light_samples`] next-event
//! samples towards it: a point uniform on the element, a point uniform in area on the light
//! (density `1 / A` in area, `p_L = d^2 / (cos_y A)` in solid angle), one shadow ray; the
//! element of the light reached is cached like a cosine hit, with `cos_x` and `p_L`. The two
//! strategies are combined by the balance heuristic of multiple importance sampling: with
//! `n_C` cosine samples (`p_C = cos_x / pi`) and `n_L` light samples, every sample of either
//! strategy that reaches the light contributes `L cos_x / (n_C p_C + n_L p_L)`, every other
//! cosine sample `pi L / n_C` as before. Unbiased for any object sampled as a light (the
//! weights sum to one wherever both strategies reach its front), so a light detected by
//! mistake only costs rays; near a large emitter (the floor under a window) the cosine
//! samples carry the weight, far from a small one the light samples. For the cosine samples
//! that reach a light, `p_L` needs the hit distance: it is recomputed once from the
//! sample's ray (stored with the hit's index), never at gather time. Detection runs in
//! [`IrradianceOperator::refine`] and the unbounded [`IrradianceOperator::add_new_elements`]
//! from the current field; samples already cast towards an object stay valid (and used)
//! whether or not it is still detected. Light samples are counted in the ray budgets: new
//! elements get them with their initial samples, elements seen before a light was detected
//! from `refine`'s budget before any variance-driven refinement. Confidence
//! (`observed_fraction` and the other fractions) is still the cosine samples' alone.

use std::collections::BTreeMap;
use std::sync::Arc;

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::element::SurfaceElements;
use super::radiance::RadianceField;
use crate::raycast::RayCaster;
use crate::render::pathtracer::luminance;
use crate::rng::Pcg32;
use crate::sampling::{sample_cosine_hemisphere, ShadingFrame};
use crate::Rgb;

/// Observed elements per object whose gathered irradiance steers [`IrradianceOperator::refine`]
/// (pooled variance, light detection): a keyed subset, new at every call.
const REFINE_POOL_ELEMENTS: usize = 64;

/// Registered elements [`IrradianceOperator::refine`] weighs the needs of per call: a window
/// that rotates over them, so that a call's cost does not grow with the observed surface
/// (scenes with fewer observed elements are weighed whole at every call).
const REFINE_WINDOW: usize = 32_768;

/// Lit elements whose observed fraction is below this are left out of light detection.
const LIGHT_MIN_CONFIDENCE: f32 = 0.5;

/// Cached hit: the ray left the mesh.
pub const HIT_MISS: u32 = u32::MAX;
/// Cached hit: the ray reached the back side of an element.
pub const HIT_BACK: u32 = u32::MAX - 1;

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
    /// Seed of the sample rotations.
    pub seed: u64,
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
            seed: 0,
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
    /// Fraction that contributed zero for lack of knowledge: misses, back sides, fronts of
    /// objects never observed.
    pub unknown_fraction: f32,
    /// Relative standard error of the luminance of `E` (i.i.d. formula; infinite when the
    /// estimate is zero).
    pub rel_std_error: f32,
}

/// Cached hits of every element's irradiance rays: the sparse gather operator.
#[derive(Clone, Debug)]
pub struct IrradianceOperator {
    elements: Arc<SurfaceElements>,
    opts: IrradianceOptions,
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

/// One next-event sample of an element towards a light object.
#[derive(Clone, Copy, Debug)]
struct LightSample {
    /// The element of the light reached (visible front), or [`HIT_MISS`] (occluded, its back
    /// side, or below the element's horizon: contributes zero, counts in the sample count).
    hit: u32,
    /// `n . w` at the element.
    cos: f32,
    /// Solid-angle density of the light strategy in that direction, `d^2 / (cos_y A_light)`.
    pdf: f32,
}

/// An element's next-event samples (per light object, sorted by object id) and its cosine
/// samples that reached the front of one of those lights, `(sample index, n . w, light
/// density)` sorted by sample index: what the balance heuristic needs.
#[derive(Clone, Debug, Default)]
struct ElementLights {
    lights: Vec<(u32, Vec<LightSample>)>,
    cos_hits: Vec<(u32, f32, f32)>,
}

impl ElementLights {
    fn samples_towards(&self, object: u32) -> usize {
        self.lights
            .binary_search_by_key(&object, |l| l.0)
            .map_or(0, |i| self.lights[i].1.len())
    }

    /// Records which of element `e`'s cosine samples `hits` (sample indices from `first`)
    /// reached the front of a light: `area_of(object)` is the light's total area, `None` for
    /// an object not sampled as a light.
    fn record_cos_hits(
        &mut self,
        el: &SurfaceElements,
        seed: u64,
        e: u32,
        first: u32,
        hits: &[u32],
        area_of: impl Fn(u32) -> Option<f64>,
    ) {
        for (j, &t) in hits.iter().enumerate() {
            if t >= HIT_BACK {
                continue;
            }
            let Some(area) = area_of(el.object(t)) else { continue };
            let j = first + j as u32;
            if let Some((c, p)) = cosine_hit_light_pdf(el, seed, e, j, t, area) {
                self.cos_hits.push((j, c, p));
            }
        }
    }
}

/// The elements of a light object with their cumulative area, for area-uniform sampling.
#[derive(Debug)]
struct LightGeometry {
    elements: Vec<u32>,
    cdf: Vec<f64>,
    area: f64,
}

#[derive(Clone, Copy)]
enum Source {
    Observed(Rgb),
    Filled(Rgb),
    Unknown,
}

/// What a gather reads the radiance reaching a hit from.
trait Sources: Sync {
    /// The source of element `e`; `None` when out of range.
    fn source(&self, e: u32) -> Option<Source>;
}

impl Sources for [Source] {
    #[inline]
    fn source(&self, e: u32) -> Option<Source> {
        self.get(e as usize).copied()
    }
}

impl Sources for Vec<Source> {
    #[inline]
    fn source(&self, e: u32) -> Option<Source> {
        self.get(e as usize).copied()
    }
}

/// Sources looked up from the field as hits need them (for gathers of a few elements,
/// where building the table of every element would cost more than the gather).
struct LazySources<'a> {
    field: &'a RadianceField,
    object_means: BTreeMap<u32, Option<Rgb>>,
}

impl<'a> LazySources<'a> {
    fn new(field: &'a RadianceField) -> Self {
        let object_means = field.objects().into_iter().map(|(id, o)| (id, o.mean)).collect();
        LazySources { field, object_means }
    }
}

impl Sources for LazySources<'_> {
    #[inline]
    fn source(&self, e: u32) -> Option<Source> {
        if e as usize >= self.field.elements().len() {
            return None;
        }
        Some(match self.field.mean(e) {
            Some(m) => Source::Observed(m),
            None => match self
                .object_means
                .get(&self.field.elements().object(e))
                .copied()
                .flatten()
            {
                Some(m) => Source::Filled(m),
                None => Source::Unknown,
            },
        })
    }
}

/// How [`IrradianceOperator::gather_filled`] fills the unobserved elements of an object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fill {
    /// A diffuse reflector of this albedo: `L = rho / pi E(element)`, solved for (radiosity).
    Reflect(Rgb),
    /// A constant radiance (an emitter's mean observed emission, say).
    Constant(Rgb),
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
    /// An operator with no samples yet.
    pub fn new(elements: Arc<SurfaceElements>, opts: IrradianceOptions) -> Self {
        let n = elements.len();
        // One shared empty cache for every element (copied on first write): a Replica-scale
        // mesh allocates nothing per element until it is sampled.
        let empty = Arc::new(ElementLights::default());
        let no_hits: Arc<Vec<u32>> = Arc::new(Vec::new());
        IrradianceOperator {
            elements,
            opts,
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
    /// `field` has observed.
    pub fn build(caster: &RayCaster, field: &RadianceField, opts: IrradianceOptions) -> Self {
        let mut op = Self::new(field.elements().clone(), opts);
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

    /// Casts the initial samples of every observed element that has fewer (elements seen for
    /// the first time since the last call; those that had rays as unobserved elements are
    /// topped up: sample `j` of an element is the same ray whenever it is cast). Returns the
    /// rays cast.
    /// Next-event samples are part of the initial samples: first the lights are detected
    /// again from the gathered irradiance ([`Self::lights`]), then every observed element
    /// gets [`IrradianceOptions::light_samples`] towards each of them.
    pub fn add_new_elements(&mut self, caster: &RayCaster, field: &RadianceField) -> u64 {
        let mut rays = self.add_new_elements_within(caster, field, u64::MAX).0;
        if self.opts.light_samples > 0 {
            let gathered: Vec<(u32, ElementIrradiance)> = self
                .gather(field)
                .into_iter()
                .enumerate()
                .filter_map(|(e, g)| Some((e as u32, g?)))
                .collect();
            self.detect_lights(field, &gathered);
            rays += self.add_light_samples_within(caster, field, None, u64::MAX);
        }
        rays
    }

    /// The objects currently sampled as lights by next-event estimation (sorted ids).
    pub fn lights(&self) -> &[u32] {
        &self.active_lights
    }

    /// Next-event samples of element `e` towards light object `object` so far.
    pub fn light_samples(&self, e: u32, object: u32) -> usize {
        self.lights[e as usize].samples_towards(object)
    }

    /// Detects the lights from `gathered` (module docs) and makes them the active ones.
    fn detect_lights(&mut self, field: &RadianceField, gathered: &[(u32, ElementIrradiance)]) {
        let el = &*self.elements;
        let mut acc: BTreeMap<u32, (DVec3, DVec3)> = BTreeMap::new();
        for &(e, ref g) in gathered {
            let Some(l) = field.mean(e) else {
                continue;
            };
            if g.observed_fraction < LIGHT_MIN_CONFIDENCE {
                continue;
            }
            let a = el.area(e) as f64;
            let s = acc.entry(el.object(e)).or_default();
            s.0 += l.as_dvec3() * a;
            s.1 += g.irradiance.as_dvec3() * a;
        }
        let t = self.opts.light_min_apparent_albedo as f64;
        let pi = std::f64::consts::PI;
        self.active_lights = acc
            .into_iter()
            .filter(|(_, (l, e))| (0..3).any(|c| l[c] > 0.0 && (e[c] <= 0.0 || pi * l[c] / e[c] > t)))
            .map(|(id, _)| id)
            .collect();
        for &id in &self.active_lights {
            self.light_geometry.entry(id).or_insert_with(|| {
                let elements: Vec<u32> = (0..el.len() as u32).filter(|&e| el.object(e) == id).collect();
                let mut cdf = Vec::with_capacity(elements.len());
                let mut area = 0.0f64;
                for &e in &elements {
                    area += el.area(e) as f64;
                    cdf.push(area);
                }
                Arc::new(LightGeometry { elements, cdf, area })
            });
        }
    }

    /// Tops up the next-event samples of the observed elements (all of them, or those of
    /// `only`) towards the active lights, in element order while they fit in `max_rays`.
    /// Elements of a light object sample no light. Returns the rays cast.
    fn add_light_samples_within(
        &mut self,
        caster: &RayCaster,
        field: &RadianceField,
        only: Option<&[u32]>,
        max_rays: u64,
    ) -> u64 {
        let k = self.opts.light_samples as usize;
        if k == 0 || self.active_lights.is_empty() {
            return 0;
        }
        let el = &*self.elements;
        let mut budget = max_rays;
        let mut plan: Vec<(u32, Vec<(u32, u32)>)> = Vec::new();
        // Without `only`: the registered elements, from where the last call stopped for the
        // same light set (a new set starts over; each call's scan is bounded by its work
        // once every element is topped up towards the current lights).
        if only.is_none() && self.light_cursor_for != self.active_lights {
            self.light_cursor = 0;
            self.light_cursor_for = self.active_lights.clone();
        }
        let registered = self.registered.clone();
        let candidates: &[u32] = match only {
            Some(v) => v,
            None => &registered[self.light_cursor..],
        };
        // Candidates before `scanned` are topped up (the one a full budget stopped at is not).
        let mut scanned = candidates.len();
        'outer: for (idx, &e) in candidates.iter().enumerate() {
            if !field.is_observed(e) || self.hits[e as usize].is_empty() {
                continue;
            }
            if self.active_lights.binary_search(&el.object(e)).is_ok() {
                continue;
            }
            let mut want = Vec::new();
            for &l in &self.active_lights {
                let have = self.lights[e as usize].samples_towards(l);
                if have < k {
                    let need = (k - have) as u64;
                    if budget < need {
                        if !want.is_empty() {
                            plan.push((e, want));
                        }
                        scanned = idx;
                        break 'outer;
                    }
                    budget -= need;
                    want.push((l, (k - have) as u32));
                }
            }
            if !want.is_empty() {
                plan.push((e, want));
            }
        }
        if only.is_none() {
            self.light_cursor += scanned;
        }
        self.cast_lights(caster, &plan)
    }

    /// Casts the next-event samples of `plan` (per element: light objects and counts), in
    /// parallel, and records the element's cosine hits on lights new to it.
    fn cast_lights(&mut self, caster: &RayCaster, plan: &[(u32, Vec<(u32, u32)>)]) -> u64 {
        let el = &*self.elements;
        let seed = self.opts.seed;
        let geometry = &self.light_geometry;
        let (hits, lights) = (&self.hits, &self.lights);
        let updated: Vec<(ElementLights, u64)> = plan
            .par_iter()
            .map(|(e, want)| {
                let e = *e;
                let mut cur = (*lights[e as usize]).clone();
                let mut rays = 0;
                for &(l, count) in want {
                    let Some(g) = geometry.get(&l) else { continue };
                    let pos = match cur.lights.binary_search_by_key(&l, |x| x.0) {
                        Ok(i) => i,
                        Err(i) => {
                            cur.lights.insert(i, (l, Vec::new()));
                            // Cosine samples already cast that reach this light.
                            cur.record_cos_hits(el, seed, e, 0, &hits[e as usize], |o| (o == l).then_some(g.area));
                            i
                        }
                    };
                    let start = cur.lights[pos].1.len() as u32;
                    for i in start..start + count {
                        cur.lights[pos].1.push(cast_light_sample(el, caster, seed, e, l, g, i));
                        rays += 1;
                    }
                }
                cur.cos_hits.sort_by_key(|c| c.0);
                (cur, rays)
            })
            .collect();
        let mut rays = 0;
        for ((e, _), (cur, r)) in plan.iter().zip(updated) {
            self.lights[*e as usize] = Arc::new(cur);
            rays += r;
        }
        self.cached += rays;
        self.rays += rays;
        rays
    }

    /// Like [`Self::add_new_elements`], within a budget: the new elements in the order the
    /// field first saw them ([`RadianceField::first_seen`], read from where the last call
    /// stopped: no scan of every element) while their initial samples fit in `max_rays`. Returns the rays cast and whether new
    /// elements are left for a later call. Deterministic: the same field and budget give the
    /// same rays.
    pub fn add_new_elements_within(&mut self, caster: &RayCaster, field: &RadianceField, max_rays: u64) -> (u64, bool) {
        let k = self.opts.initial_samples;
        let mut budget = max_rays;
        let mut pending = false;
        let mut plan: Vec<(u32, u32)> = Vec::new();
        let seen = field.first_seen();
        let mut i = self.new_done;
        while i < seen.len() {
            let e = seen[i];
            let have = self.hits[e as usize].len() as u32;
            if have < k {
                let need = (k - have) as u64;
                if budget < need {
                    pending = true;
                    break;
                }
                budget -= need;
                plan.push((e, k - have));
            }
            i += 1;
        }
        let taken = seen[self.new_done..i].to_vec();
        self.new_done = i;
        let mut rays = self.cast(caster, &plan);
        // Every element taken in now has its initial samples (or had them as an unobserved
        // element): registered for refinement.
        let el = &*self.elements;
        for &e in &taken {
            if !self.hits[e as usize].is_empty() {
                Arc::make_mut(&mut self.registered).push(e);
                Arc::make_mut(self.by_object.entry(el.object(e)).or_default()).push(e);
            }
        }
        // Their next-event samples towards the lights known so far, within what is left.
        let new: Vec<u32> = plan.iter().map(|p| p.0).collect();
        let left = max_rays.saturating_sub(rays);
        rays += self.add_light_samples_within(caster, field, Some(&new), left);
        (rays, pending)
    }

    /// Adds up to `extra_samples` samples (rays) where the irradiance of observed elements
    /// is most uncertain (their `E` makes the albedo; unobserved elements keep the rays they
    /// were given), after giving newly observed elements their initial samples (not counted
    /// in `extra_samples`) and, from `extra_samples` first, the next-event samples of elements
    /// seen before a light was detected (lights detected anew from the current field). With `v`
    /// the relative variance per sample pooled over the observed elements of an element's
    /// object (a keyed subset of at most 64 of them, new at every call: the cost of a call
    /// does not grow with the observed surface) (the mean of `r^2 n` over them, `r` the
    /// relative standard error of `E` with `n` samples), element `e` with `n_e` samples needs
    /// `v / t^2 - n_e` more to reach the target `t` (capped by
    /// [`IrradianceOptions::max_samples`]); when the needs exceed the budget, each gets its
    /// share in proportion. The needs are weighed over a window of at most
    /// `REFINE_WINDOW` (32 768) of the observed elements that rotates from call to call, and
    /// lights detected late are topped up from a cursor, so that no part of a call grows with
    /// the observed surface; refinement stops at [`IrradianceOptions::max_cached_samples`]. Pooling keeps each element's own samples out of the decision
    /// (self-decided stopping biases `E` low). Returns the rays cast.
    pub fn refine(&mut self, caster: &RayCaster, field: &RadianceField, mut extra_samples: u64) -> u64 {
        let mut rays = self.add_new_elements_within(caster, field, u64::MAX).0;
        // The statistics that steer refinement and light detection come from a bounded,
        // keyed subset of each object's observed elements (`REFINE_POOL_ELEMENTS`), so that a
        // call's cost does not grow with the surface observed so far.
        self.refinements += 1;
        let observed = self.by_object.clone();
        let seed = self.opts.seed;
        let subset: Vec<u32> = observed
            .iter()
            .flat_map(|(&id, v)| {
                let k = REFINE_POOL_ELEMENTS.min(v.len());
                let stride = v.len() as f64 / k.max(1) as f64;
                let u = Pcg32::keyed(seed, &[0x5EF1, id as u64, self.refinements]).next_f64();
                (0..k).map(move |i| v[(((i as f64 + u) * stride) as usize).min(v.len() - 1)])
            })
            .collect();
        let sources = LazySources::new(field);
        let sample: Vec<(u32, ElementIrradiance)> = subset
            .par_iter()
            .map(|&e| (e, self.gather_one(e as usize, &sources)))
            .collect();
        if self.opts.light_samples > 0 {
            // Lights detected from the current field; elements seen before a light was
            // detected get their next-event samples first, from `extra_samples`.
            self.detect_lights(field, &sample);
            let nee = self.add_light_samples_within(caster, field, None, extra_samples);
            rays += nee;
            extra_samples -= nee;
        }
        let t = self.opts.target_rel_error.max(1e-6) as f64;
        // The relative variance per sample, pooled over each object's observed elements: an
        // element's own estimate must not decide its own sampling, or the elements whose
        // samples happened to miss a bright emitter (low E, low variance) stop early and
        // keep their low E, biasing the albedo up (measured on the sample: 2.0 % mean
        // error with per-element decisions, 1.0 % with uniform refinement).
        let el = &*self.elements;
        let mut pool: BTreeMap<u32, (f64, f64)> = BTreeMap::new();
        for (e, g) in &sample {
            let (n, r) = (g.samples as f64, g.rel_std_error as f64);
            if r.is_finite() {
                let p = pool.entry(el.object(*e)).or_default();
                p.0 += r * r * n;
                p.1 += 1.0;
            }
        }
        // The needs of one window of the registered elements (all of them when they fit).
        let reg = &self.registered;
        let w = REFINE_WINDOW.min(reg.len());
        let start = if reg.len() > w {
            self.refine_cursor % reg.len()
        } else {
            0
        };
        self.refine_cursor = (start + w) % reg.len().max(1);
        let need: Vec<(u32, f64)> = (start..start + w)
            .map(|i| reg[i % reg.len()])
            .map(|e| (el.object(e), e))
            .filter_map(|(id, e)| {
                let n = self.hits[e as usize].len() as f64;
                let (v, k) = *pool.get(&id)?;
                let per_sample = v / k.max(1.0);
                if per_sample / n <= t * t {
                    return None;
                }
                let want = (per_sample / (t * t)).min(self.opts.max_samples as f64) - n;
                (want >= 1.0).then_some((e, want))
            })
            .collect();
        let total: f64 = need.iter().map(|x| x.1).sum();
        // The cache's bound: refinement adds only what fits under it.
        let room = self.opts.max_cached_samples.saturating_sub(self.cached);
        let extra_samples = extra_samples.min(room);
        if total <= 0.0 || extra_samples == 0 {
            return rays;
        }
        let scale = (extra_samples as f64 / total).min(1.0);
        let plan: Vec<(u32, u32)> = need
            .iter()
            .map(|&(e, w)| (e, (w * scale).floor() as u32))
            .filter(|p| p.1 > 0)
            .collect();
        rays += self.cast(caster, &plan);
        rays
    }

    /// Casts `count` more samples for each `(element, count)` of `plan`, in parallel.
    fn cast(&mut self, caster: &RayCaster, plan: &[(u32, u32)]) -> u64 {
        let el = &*self.elements;
        let seed = self.opts.seed;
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

    /// Gathers the irradiance of every element from the cached hits against `field` (the
    /// sparse mat-vec; no rays). `None` for elements without samples.
    pub fn gather(&self, field: &RadianceField) -> Vec<Option<ElementIrradiance>> {
        self.gather_sources(&self.sources(field))
    }

    fn sources(&self, field: &RadianceField) -> Vec<Source> {
        let el = &*self.elements;
        let objects = field.objects();
        (0..el.len() as u32)
            .map(|e| match field.mean(e) {
                Some(m) => Source::Observed(m),
                None => match objects.get(&el.object(e)).and_then(|o| o.mean) {
                    Some(m) => Source::Filled(m),
                    None => Source::Unknown,
                },
            })
            .collect()
    }

    /// Casts rays for every element `field` has not observed that has fewer than `samples`
    /// (topping it up to `samples`), whether its object is partly observed or never observed:
    /// what [`Self::gather_filled`] needs to solve for their light. Returns the rays cast.
    pub fn add_unobserved_elements(&mut self, caster: &RayCaster, field: &RadianceField, samples: u32) -> u64 {
        self.add_unobserved_elements_within(caster, field, samples, u64::MAX)
    }

    /// Like [`Self::add_unobserved_elements`], within a budget: elements in index order
    /// while their rays fit in `max_rays`. Returns the rays cast.
    pub fn add_unobserved_elements_within(
        &mut self,
        caster: &RayCaster,
        field: &RadianceField,
        samples: u32,
        max_rays: u64,
    ) -> u64 {
        let mut budget = max_rays;
        let mut plan: Vec<(u32, u32)> = Vec::new();
        if samples != self.unobserved_samples {
            self.unobserved_done = 0;
            self.unobserved_samples = samples;
        }
        let mut e = self.unobserved_done;
        while e < self.elements.len() as u32 {
            let have = self.hits[e as usize].len() as u32;
            if !field.is_observed(e) && have < samples {
                let need = (samples - have) as u64;
                if budget < need {
                    break;
                }
                budget -= need;
                plan.push((e, samples - have));
            }
            e += 1;
        }
        // Every element below `e` is now observed or has `samples` (those of `plan` once cast).
        self.unobserved_done = e;
        self.cast(caster, &plan)
    }

    /// Like [`Self::gather`], but the unobserved elements are filled by `fill(object id)`
    /// (module docs, "Unobserved hits"): [`Fill::Reflect`] elements are solved for as diffuse
    /// reflectors, `L = rho / pi E` with `E` gathered from their own cached rays, by
    /// `bounces` Jacobi sweeps (each sweep lets light bounce once more between unobserved
    /// surfaces). A sweep starts from the object's mean observed radiance, or from zero when
    /// the object was never observed. Elements of a `Reflect` object without rays keep the
    /// object's mean observed radiance (or are unknown). Everything filled counts in
    /// [`ElementIrradiance::filled_fraction`], so the confidence of the elements it lights
    /// drops accordingly.
    pub fn gather_filled(&self, field: &RadianceField, fill: &dyn Fn(u32) -> Fill, bounces: u32) -> FilledGather {
        let el = &*self.elements;
        let objects = field.objects();
        let object_mean = |e: u32| objects.get(&el.object(e)).and_then(|o| o.mean);
        let mut reflect: Vec<(usize, Rgb)> = Vec::new();
        let mut sources: Vec<Source> = (0..el.len() as u32)
            .map(|e| {
                if let Some(m) = field.mean(e) {
                    return Source::Observed(m);
                }
                let start = match object_mean(e) {
                    Some(m) => Source::Filled(m),
                    None => Source::Unknown,
                };
                match fill(el.object(e)) {
                    Fill::Reflect(rho) if !self.hits[e as usize].is_empty() => {
                        let rho = rho.clamp(Rgb::ZERO, Rgb::ONE);
                        reflect.push((e as usize, rho / std::f32::consts::PI));
                        start
                    }
                    Fill::Reflect(_) => start,
                    Fill::Constant(l) => Source::Filled(l.max(Rgb::ZERO)),
                    Fill::Unknown => Source::Unknown,
                }
            })
            .collect();
        for _ in 0..bounces {
            let next: Vec<Rgb> = reflect
                .par_iter()
                .map(|&(e, k)| k * self.gather_one(e, &sources).irradiance)
                .collect();
            for (&(e, _), l) in reflect.iter().zip(next) {
                sources[e] = Source::Filled(l);
            }
        }
        let radiance = sources
            .iter()
            .map(|s| match s {
                Source::Observed(m) | Source::Filled(m) => Some(*m),
                Source::Unknown => None,
            })
            .collect();
        FilledGather {
            irradiance: self.gather_sources(&sources),
            radiance,
        }
    }

    fn gather_sources(&self, source: &[Source]) -> Vec<Option<ElementIrradiance>> {
        (0..self.hits.len())
            .into_par_iter()
            .map(|e| (!self.hits[e].is_empty()).then(|| self.gather_one(e, source)))
            .collect()
    }

    /// Gathers element `e` (which has cached hits) against `source`: its cosine samples,
    /// and its next-event samples combined with them by the balance heuristic (module docs).
    fn gather_one<S: Sources + ?Sized>(&self, e: usize, source: &S) -> ElementIrradiance {
        let el = &*self.elements;
        let h = &self.hits[e];
        let lt = &*self.lights[e];
        let n = h.len().max(1) as f64;
        let pi = std::f64::consts::PI;
        // Cosine strategy: sum of `w L` (times `pi / n` at the end), luminance moments.
        let mut sum = DVec3::ZERO;
        let mut sum_observed = DVec3::ZERO;
        let (mut y1, mut y2) = (0.0f64, 0.0f64);
        let (mut obs, mut fill) = (0u32, 0u32);
        let mut next = 0usize;
        for (j, &t) in h.iter().enumerate() {
            let (l, observed) = match source.source(t) {
                Some(Source::Observed(m)) => {
                    obs += 1;
                    (m, true)
                }
                Some(Source::Filled(m)) => {
                    fill += 1;
                    (m, false)
                }
                Some(Source::Unknown) | None => continue,
            };
            let mut w = 1.0f64;
            if !lt.lights.is_empty() {
                let nl = lt.samples_towards(el.object(t)) as f64;
                if nl > 0.0 {
                    while next < lt.cos_hits.len() && (lt.cos_hits[next].0 as usize) < j {
                        next += 1;
                    }
                    if let Some(&(_, c, pl)) = lt.cos_hits.get(next).filter(|c| c.0 as usize == j) {
                        let pc = c as f64 / pi;
                        w = n * pc / (n * pc + nl * pl as f64);
                    }
                }
            }
            let v = l.as_dvec3() * w;
            sum += v;
            if observed {
                sum_observed += v;
            }
            let y = luminance(v.as_vec3()) as f64;
            y1 += y;
            y2 += y * y;
        }
        let mean_c = y1 / n;
        let var_c = if h.len() > 1 {
            ((y2 - n * mean_c * mean_c) / (n - 1.0)).max(0.0)
        } else {
            0.0
        };
        let mut irradiance = sum * (pi / n);
        let mut observed_irradiance = sum_observed * (pi / n);
        // In units of `E`: the cosine strategy's variance of the mean, then each light's.
        let mut mean_y = mean_c * pi;
        let mut var_y = var_c * pi * pi / n;
        for (_, samples) in &lt.lights {
            let nl = samples.len() as f64;
            if samples.is_empty() {
                continue;
            }
            let (mut s, mut s_observed, mut z1, mut z2) = (DVec3::ZERO, DVec3::ZERO, 0.0f64, 0.0f64);
            for smp in samples {
                if smp.hit == HIT_MISS {
                    continue;
                }
                let (l, observed) = match source.source(smp.hit) {
                    Some(Source::Observed(m)) => (m, true),
                    Some(Source::Filled(m)) => (m, false),
                    Some(Source::Unknown) | None => continue,
                };
                let pc = smp.cos as f64 / pi;
                // Per sample `L cos / pl * w_L` with `w_L = nl pl / (n pc + nl pl)`.
                let v = l.as_dvec3() * (smp.cos as f64 * nl / (n * pc + nl * smp.pdf as f64));
                s += v;
                if observed {
                    s_observed += v;
                }
                let y = luminance(v.as_vec3()) as f64;
                z1 += y;
                z2 += y * y;
            }
            irradiance += s / nl;
            observed_irradiance += s_observed / nl;
            let m = z1 / nl;
            mean_y += m;
            if samples.len() > 1 {
                var_y += ((z2 - nl * m * m) / (nl - 1.0)).max(0.0) / nl;
            }
        }
        let rse = if mean_y > 0.0 {
            (var_y.sqrt() / mean_y) as f32
        } else {
            f32::INFINITY
        };
        ElementIrradiance {
            irradiance: irradiance.as_vec3(),
            observed_irradiance: observed_irradiance.as_vec3(),
            samples: h.len() as u32,
            observed_fraction: (obs as f64 / n) as f32,
            filled_fraction: (fill as f64 / n) as f32,
            unknown_fraction: ((h.len() as u32 - obs - fill) as f64 / n) as f32,
            rel_std_error: rse,
        }
    }
}

/// Radical inverse of `i` in base `b` (van der Corput).
#[inline]
fn radical_inverse(mut i: u32, b: u32) -> f32 {
    let inv = 1.0 / b as f64;
    let mut f = inv;
    let mut r = 0.0f64;
    while i > 0 {
        r += (i % b) as f64 * f;
        i /= b;
        f *= inv;
    }
    r as f32
}

/// `x + shift` modulo 1, kept below 1.
#[inline]
fn rotate(x: f32, shift: f32) -> f32 {
    let y = x + shift;
    let y = if y >= 1.0 { y - 1.0 } else { y };
    y.min(1.0 - f32::EPSILON)
}

/// The ray of sample `j` of element `e` (module docs): its point on the element and its
/// cosine-weighted direction; `None` for a degenerate element.
fn sample_ray(el: &SurfaceElements, seed: u64, e: u32, j: u32) -> Option<(Vec3, Vec3)> {
    let n = el.normal(e);
    if n == Vec3::ZERO {
        return None;
    }
    let mut rng = Pcg32::keyed(seed, &[0x1EE_u64, e as u64]);
    let shift = [rng.next_f32(), rng.next_f32(), rng.next_f32(), rng.next_f32()];
    let u = [
        rotate(radical_inverse(j, 2), shift[0]),
        rotate(radical_inverse(j, 3), shift[1]),
        rotate(radical_inverse(j, 5), shift[2]),
        rotate(radical_inverse(j, 7), shift[3]),
    ];
    let dir = ShadingFrame::from_normal(n).to_world(sample_cosine_hemisphere(u[0], u[1]));
    Some((el.sample_point(e, u[2], u[3]), dir))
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

/// For cosine sample `j` of element `e`, which reached the front of element `t` of a light
/// of total area `area`: `(n . w, d^2 / (cos_t area))`, the cosine and the light strategy's
/// solid-angle density of its direction (the hit point recomputed on `t`'s plane).
fn cosine_hit_light_pdf(el: &SurfaceElements, seed: u64, e: u32, j: u32, t: u32, area: f64) -> Option<(f32, f32)> {
    let (p, dir) = sample_ray(el, seed, e, j)?;
    let nt = el.normal(t);
    let dn = dir.dot(nt);
    if dn.is_nan() || dn >= 0.0 || area <= 0.0 {
        return None;
    }
    let dist = (el.corners(t)[0] - p).dot(nt) / dn;
    if dist.is_nan() || dist <= 0.0 {
        return None;
    }
    let pdf = dist * dist / (-dn * area as f32);
    pdf.is_finite().then_some((el.normal(e).dot(dir), pdf))
}

/// Next-event sample `i` of element `e` towards light object `light` (geometry `g`): a
/// point uniform on the element, a point uniform in area on the light, one shadow ray.
fn cast_light_sample(
    el: &SurfaceElements,
    caster: &RayCaster,
    seed: u64,
    e: u32,
    light: u32,
    g: &LightGeometry,
    i: u32,
) -> LightSample {
    let zero = LightSample {
        hit: HIT_MISS,
        cos: 0.0,
        pdf: 0.0,
    };
    let n = el.normal(e);
    if n == Vec3::ZERO || g.elements.is_empty() || g.area <= 0.0 {
        return zero;
    }
    let mut rng = Pcg32::keyed(seed, &[0x4E45_u64, e as u64, light as u64, i as u64]);
    let x = el.sample_point(e, rng.next_f32(), rng.next_f32());
    let u = rng.next_f64() * g.area;
    let k = g.cdf.partition_point(|&c| c <= u).min(g.elements.len() - 1);
    let target = g.elements[k];
    let y = el.sample_point(target, rng.next_f32(), rng.next_f32());
    let v = y - x;
    let d2 = v.length_squared();
    let dist = d2.sqrt();
    if dist.is_nan() || dist <= 0.0 {
        return zero;
    }
    let w = v / dist;
    let cos = n.dot(w);
    let cos_y = -w.dot(el.normal(target));
    if !(cos > 0.0 && cos_y > 0.0) {
        return zero;
    }
    let pdf = d2 / (cos_y * g.area as f32);
    let o = caster.offset_origin(x, n, w);
    let slack = 1e-4 * dist + 4.0 * caster.ray_epsilon();
    match caster.closest_hit(o, w, 0.0, f32::INFINITY) {
        Some(h) if h.t >= dist - slack && pdf.is_finite() => LightSample { hit: target, cos, pdf },
        _ => zero,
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
        let room = crate::scene::shape_mesh(
            &crate::scene::ShapeDesc::Box {
                min: [0.0, 0.0, 0.0],
                max: [2.0, 1.5, 1.0],
                inward: true,
            },
            3,
        )
        .unwrap();
        let mesh = Mesh::new(room.positions, None, room.triangles, Some(room.face_object)).unwrap();
        let caster = RayCaster::new(&mesh);
        let el = Arc::new(SurfaceElements::new(
            &mesh,
            &ElementOptions {
                max_edge: 0.5,
                max_splits: 64,
            },
        ));
        let mut field = RadianceField::new(el.clone(), RadianceOptions::default());
        // Observe all but the elements of triangle 0; they are filled from their object.
        let skip = el.elements_of_triangle(0);
        let observations = (0..el.len() as u32)
            .filter(|e| !skip.contains(e))
            .map(|e| {
                let [a, b, c] = el.corners(e);
                let p = (a + b + c) / 3.0;
                let [p0, p1, p2] = mesh.corners(el.triangle(e) as usize);
                let m = glam::Mat3::from_cols(p1 - p0, p2 - p0, mesh.face_normal(el.triangle(e) as usize));
                let bc = m.inverse() * (p - p0);
                Observation {
                    triangle: el.triangle(e),
                    bary: [bc.x, bc.y],
                    radiance: Rgb::ONE,
                    wo: el.normal(e),
                    cos_o: 1.0,
                    pixel: [0.0, 0.0],
                }
            })
            .collect();
        field.add_frame(&FrameObservations {
            frame_index: 0,
            camera_centre: Vec3::ONE,
            camera: None,
            observations,
            counts: Default::default(),
        });
        assert_eq!(field.observed_count(), el.len() - skip.len());
        let mut op = IrradianceOperator::build(
            &caster,
            &field,
            IrradianceOptions {
                initial_samples: 64,
                ..Default::default()
            },
        );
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

    /// An inward icosphere of radius 1 (a closed enclosure; 1280 triangles, one element
    /// each). Objects by the height of a triangle's centroid: 1 above z = 0.5 (a cap), 3
    /// below z = -0.3, 2 between. Inside a sphere the form factor from any point to a patch
    /// is the patch's share of the sphere's area (`cos_i = cos_j = r / 2R`), so the
    /// irradiance is `pi` times the area-weighted mean radiance of the whole sphere,
    /// wherever it is gathered (up to the tessellation): radiosity with an analytic answer.
    pub(in crate::estimate) fn inward_sphere() -> (Mesh, RayCaster, Arc<SurfaceElements>) {
        let s = crate::scene::shape_mesh(
            &crate::scene::ShapeDesc::Sphere {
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
        let mut field = RadianceField::new(el.clone(), RadianceOptions::default());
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
            counts: Default::default(),
        });
        field
    }

    /// Area-weighted mean of `f(e)` over the elements `pick` selects.
    fn area_mean(el: &SurfaceElements, pick: impl Fn(u32) -> bool, f: impl Fn(u32) -> f64) -> f64 {
        let (mut s, mut a) = (0.0, 0.0);
        for e in (0..el.len() as u32).filter(|&e| pick(e)) {
            s += f(e) * el.area(e) as f64;
            a += el.area(e) as f64;
        }
        s / a
    }

    /// Next-event estimation inside the sphere: object 1 (the cap above z = 0.5) is a lamp
    /// observed at radiance 50, the rest at 0.1, so the irradiance of every other element is
    /// `pi (50 a + 0.1 (1 - a))` with `a` the cap's area fraction. The cap is detected as a
    /// light; with 16 light samples per element on top of 32 cosine samples the estimate is
    /// unbiased (mean within 1 %) and its per-element error at least twice smaller than with
    /// the 32 cosine samples alone (measured: rms 4.7 % against 13.7 %; on a sphere the light
    /// strategy's integrand is constant, so only the cosine samples' share of the balance
    /// heuristic and the tessellation remain).
    #[test]
    fn next_event_samples_towards_a_detected_lamp_cut_the_variance() {
        let (_mesh, caster, el) = inward_sphere();
        let a = area_mean(&el, |_| true, |e| (el.object(e) == 1) as u64 as f64);
        let seen: Vec<(u32, Rgb)> = (0..el.len() as u32)
            .map(|e| (e, Rgb::splat(if el.object(e) == 1 { 50.0 } else { 0.1 })))
            .collect();
        let field = observed(&el, &seen);
        let expect = std::f64::consts::PI * (50.0 * a + 0.1 * (1.0 - a));
        let run = |light_samples: u32| {
            let mut op = IrradianceOperator::new(
                el.clone(),
                IrradianceOptions {
                    initial_samples: 32,
                    light_samples,
                    ..Default::default()
                },
            );
            op.add_new_elements(&caster, &field);
            let g = op.gather(&field);
            let errs: Vec<f64> = (0..el.len() as u32)
                .filter(|&e| el.object(e) != 1)
                .map(|e| g[e as usize].unwrap().irradiance.x as f64 / expect - 1.0)
                .collect();
            let mean = errs.iter().sum::<f64>() / errs.len() as f64;
            let rms = (errs.iter().map(|x| x * x).sum::<f64>() / errs.len() as f64).sqrt();
            (op.lights().to_vec(), mean, rms)
        };
        let (lights, mean_nee, rms_nee) = run(16);
        let (none, mean_cos, rms_cos) = run(0);
        assert_eq!(lights, vec![1], "the cap is detected as the only light");
        assert!(none.is_empty());
        assert!(mean_nee.abs() < 0.01, "NEE biased: mean relative error {mean_nee}");
        assert!(mean_cos.abs() < 0.05, "cosine-only mean {mean_cos}");
        assert!(
            rms_nee * 2.0 < rms_cos,
            "rms relative error: NEE {rms_nee}, cosine only {rms_cos}"
        );
    }

    /// The radiosity fill against the sphere's analytic answer. Object 1 is a lamp observed
    /// at radiance 1; object 2 (albedo 0.6) is observed where `x < 0` at its true radiance
    /// and hidden where `x >= 0`; object 3 (albedo 0.4) is never observed. With area
    /// fractions `a, b, c`, the mean radiance is `M = a + b L_2 + c L_3` and `L_i = rho_i M`,
    /// so `M = a / (1 - 0.6 b - 0.4 c)`: the hidden half of object 2 must come out like its
    /// observed (symmetric) half, and object 3 at `0.4 M`.
    #[test]
    fn radiosity_fill_matches_the_sphere_enclosure() {
        let (_mesh, caster, el) = inward_sphere();
        let total: f64 = (0..el.len() as u32).map(|e| el.area(e) as f64).sum();
        let frac = |id: u32| area_mean(&el, |_| true, |e| (el.object(e) == id) as u64 as f64);
        let (a, b, c) = (frac(1), frac(2), frac(3));
        assert!(
            a > 0.15 && b > 0.3 && c > 0.2 && (a + b + c - 1.0).abs() < 1e-9,
            "{a} {b} {c} of {total}"
        );
        let (rho2, rho3) = (0.6f32, 0.4f32);
        let m = a / (1.0 - rho2 as f64 * b - rho3 as f64 * c);
        let (l2, l3) = (rho2 as f64 * m, rho3 as f64 * m);
        let centre_x = |e: u32| el.corners(e).iter().map(|p| p.x).sum::<f32>() / 3.0;
        let hidden = |e: u32| el.object(e) == 3 || (el.object(e) == 2 && centre_x(e) >= 0.0);
        let seen: Vec<(u32, Rgb)> = (0..el.len() as u32)
            .filter(|&e| !hidden(e))
            .map(|e| {
                (
                    e,
                    if el.object(e) == 1 {
                        Rgb::ONE
                    } else {
                        Rgb::splat(l2 as f32)
                    },
                )
            })
            .collect();
        let field = observed(&el, &seen);
        let mut op = IrradianceOperator::build(
            &caster,
            &field,
            IrradianceOptions {
                initial_samples: 256,
                ..Default::default()
            },
        );
        let cast = op.add_unobserved_elements(&caster, &field, 256);
        assert_eq!(cast, 256 * (el.len() - seen.len()) as u64);
        assert_eq!(op.add_unobserved_elements(&caster, &field, 256), 0);
        let fill = |id: u32| match id {
            2 => Fill::Reflect(Rgb::splat(rho2)),
            3 => Fill::Reflect(Rgb::splat(rho3)),
            _ => Fill::Unknown,
        };
        let solved = op.gather_filled(&field, &fill, 20);
        let lum = |e: u32| solved.radiance[e as usize].unwrap().x as f64;
        let hidden2 = |e: u32| el.object(e) == 2 && hidden(e);
        let mean2 = area_mean(&el, hidden2, lum);
        let mean3 = area_mean(&el, |e| el.object(e) == 3, lum);
        println!("hidden half {mean2:.4} (truth {l2:.4}), never observed {mean3:.4} (truth {l3:.4})");
        assert!((mean2 / l2 - 1.0).abs() < 0.03, "{mean2} vs {l2}");
        assert!((mean3 / l3 - 1.0).abs() < 0.03, "{mean3} vs {l3}");
        // Per element: 256 samples, about 6 % relative error each.
        for e in (0..el.len() as u32).filter(|&e| hidden(e)) {
            let t = if el.object(e) == 2 { l2 } else { l3 };
            assert!((lum(e) / t - 1.0).abs() < 0.3, "element {e}: {} vs {t}", lum(e));
        }
        // Observed elements keep their observations; grey stays grey.
        assert!(seen.iter().all(|&(e, l)| solved.radiance[e as usize] == Some(l)));
        let r = solved.radiance[seen[0].0 as usize].unwrap();
        assert!(r.x == r.y && r.y == r.z);
        // Filled light is not observed light: the lamp's confidence is the observed share of
        // the sphere, and the rest is filled.
        let lamp = |e: u32| el.object(e) == 1;
        let g = |e: u32| solved.irradiance[e as usize].unwrap();
        let obs = area_mean(&el, lamp, |e| g(e).observed_fraction as f64);
        let filled = area_mean(&el, lamp, |e| g(e).filled_fraction as f64);
        let hidden_share = area_mean(&el, |_| true, |e| hidden(e) as u64 as f64);
        assert!((filled - hidden_share).abs() < 0.03, "{filled} vs {hidden_share}");
        assert!((obs - (1.0 - hidden_share)).abs() < 0.03, "{obs}");
        // Plain gathering fills the hidden half with its object's mean and leaves object 3
        // dark and unknown.
        let plain = op.gather(&field);
        let unknown = area_mean(&el, lamp, |e| plain[e as usize].unwrap().unknown_fraction as f64);
        assert!((unknown - c).abs() < 0.03, "{unknown} vs {c}");
        // One sweep is one bounce: object 3 then misses the light it sends itself (a
        // relative `rho_3 c`, about 10 %).
        let once = op.gather_filled(&field, &fill, 1);
        let once3 = area_mean(
            &el,
            |e| el.object(e) == 3,
            |e| once.radiance[e as usize].unwrap().x as f64,
        );
        assert!(once3 < 0.95 * l3, "{once3} vs {l3}");
        // A constant fill is taken as given, without sweeps.
        let constant = op.gather_filled(
            &field,
            &|id| {
                if id == 3 {
                    Fill::Constant(Rgb::splat(2.0))
                } else {
                    fill(id)
                }
            },
            5,
        );
        assert!((0..el.len() as u32)
            .filter(|&e| el.object(e) == 3)
            .all(|e| constant.radiance[e as usize] == Some(Rgb::splat(2.0))));
    }

    #[test]
    fn halton_prefix_is_stratified() {
        let xs: Vec<f32> = (0..16).map(|j| radical_inverse(j, 2)).collect();
        let mut bins = [0; 16];
        for x in xs {
            bins[(x * 16.0) as usize] += 1;
        }
        assert!(bins.iter().all(|&b| b == 1));
        assert!((radical_inverse(1, 3) - 1.0 / 3.0).abs() < 1e-7);
    }
}
