//! Diffuse albedo from radiance and irradiance: `rho = pi L_diffuse / E`.
//!
//! For a Lambertian element the outgoing radiance is `rho / pi E`, so with the robust
//! diffuse radiance of [`RadianceField::diffuse`] and the irradiance of
//! [`super::irradiance`] the ratio recovers `rho`. Per element it is noisy where `E` is
//! (small bright emitters, see the irradiance module) and, being a ratio, biased upward by
//! about the squared relative error of `E` (Jensen's inequality).
//!
//! **Per object** the albedo is a ratio of sums, not a mean of ratios:
//! `rho_obj = pi sum_e w_e L_e / sum_e w_e E_e` with `w_e = area_e * c_e * taper(c_e)` over
//! the observed elements, `c_e` the element's confidence and
//! `taper(c) = clamp((c - c_min) / t, 0, 1)` with `c_min` = [`AlbedoOptions::min_confidence`]
//! and `t` = [`AlbedoOptions::confidence_taper`]: elements below `c_min` are left out, and
//! an element's weight rises continuously from 0 at `c_min`. For an object of one albedo
//! this is exact whatever the weights (`sum w L = rho / pi sum w E`), and its noise bias
//! falls with the number of elements instead of staying at each element's level.
//!
//! **Why a taper, not a cut.** `c_e` is itself a Monte Carlo estimate (the fraction of the
//! element's samples that reached observed surfaces), so an element near `c_min` crosses it
//! back and forth as its irradiance is refined. Where few elements qualify (an object seen
//! in one view, most of its hemisphere unobserved) and their ratios differ (a glossy object's
//! view-dependent radiance), a hard cut made the object's albedo jump whenever one element
//! crossed: the stress case of the same frame repeated 1000 times moved the satin ball's
//! albedo by 7 % (7 of its 744 observed elements qualified). With the taper, the estimate
//! moves only as much as the elements' confidences and irradiances do, which shrinks as
//! their samples grow.
//!
//! **Objects seen with little of their light.** An object none of whose elements reaches
//! `c_min` (a picture frame on a wall, half of whose hemisphere is the ceiling no frame
//! saw) would get no albedo at all; it takes one from its elements at or above
//! [`AlbedoOptions::fallback_confidence`] instead, weighted by area x confidence, and its
//! reported confidence (`sum w / area`) stays as low as that light is known.
//!
//! **Where on the element.** An element's diffuse radiance averages the points the cameras
//! saw of it ([`DiffuseEstimate::point`](super::radiance::DiffuseEstimate::point) is their
//! mean), its `E` the whole (uncovered) element. Where the light changes steeply along the
//! element and part of it is seen less or not at all, the two differ: on a table carrying a
//! lamp, the strip at the lamp's foot (the brightest light of the table) is hidden behind the
//! lamp from most views, and the ratio read the table 9 % dark, more so because a ratio of
//! sums weighs the elements by their light, and the brightest are those beside the lamp.
//! So `E` in the ratio is the irradiance at the observed mean point by the linear model of
//! `E` along the element ([`ElementIrradiance::irradiance_at`], `irradiance` module docs,
//! "Light that changes along an element"), within a factor [`MAX_MATCH_FACTOR`] of the
//! element's mean. The emitter tests keep the element's mean: they bound light, and the
//! bounds are over the whole element.
//!
//! **Emitters.** Reflection cannot send out more than arrives: an apparent albedo above 1
//! (any channel) marks an emitter *candidate*. The clamped albedo is reported in `[0, 1]`,
//! the unclamped one beside it.
//!
//! A candidate is only an **emitter** ([`ObjectAlbedo::emitter`]) when even light from the
//! unobserved part of its elements' hemispheres could not explain it: with `c_e` an
//! element's known fraction (observed, or on an emitter's unseen part), `E_obs` the part
//! of its irradiance from observed surfaces ([`ElementIrradiance::observed_irradiance`]:
//! filled light left out, it is a guess) and from the unseen parts of emitters, which shine at their emission
//! ([`ElementIrradiance::emitted_fill_irradiance`]: a window seen over a quarter of its
//! area lights a box beside it mostly from its unseen part), and
//! `L_max` the brightest radiance observed on any object not found an emitter (per channel),
//! `pi sum a L / sum a (E_obs + (1 - c_e) pi L_max) > 1` over the object's lit elements of
//! area `a` (however little of an element's hemisphere was observed: the bound takes care
//! of the rest), i.e. the apparent albedo stays
//! above 1 even if every unobserved direction brought light as bright as the brightest
//! surface seen that is not itself a light. The emitters are a fixed point: a first pass
//! bounds with the brightest surface of all, and each pass leaves out of `L_max` the
//! emitters found so far, so that a dim window beside a lamp 20 times brighter is judged
//! against the surfaces that are not lamps (itself included, until it passes), not against
//! the lamp. Early in a capture the lamps are often not seen yet, and the walls they light
//! send out more than the observed part of their hemispheres brings; with no emitter found
//! the bound is the brightest surface seen, which such a wall does not pass (the sample's
//! partial replays, `tests/pipeline.rs`). A real emitter passes once `c pi L > E_obs` over
//! its observed elements. Beside a lamp the bound can be far too loose (the top of a table
//! that carries the lamp is brighter than any window), so an object whose radiance is
//! [`DOMINANT_RATIO`] times what its observed light can reflect, with enough of its
//! hemispheres observed, is an emitter as well. And so is one whose radiance is
//! [`ESTIMATED_RATIO`] times what its *estimated* light can reflect: the irradiance with
//! the unseen parts of the surfaces around it filled ([`ElementIrradiance::irradiance`]:
//! the unseen parts of seen objects at their mean or solved as reflectors), over at least
//! [`ESTIMATED_MIN_KNOWN`] of its hemispheres observed or filled from objects some frame
//! saw. Where that estimate is right, a reflector's ratio is its albedo, at most 1; an
//! emitter's is its radiance over what it receives. The fill of an object no frame saw
//! ([`ElementIrradiance::guessed_fraction`]) does not count as known: it cannot hold a
//! lamp nobody saw, and a wall lit by one would pass (the first frame of a walk that has
//! not turned to the lamps yet). This reading matters under sparse observation: the
//! real-time budget's bands of rows leave most of what a frame shows unobserved, so a
//! window sees the room mostly at its filled parts, its observed share stays below
//! [`DOMINANT_MIN_OBSERVED`] and the bound is loose beside a lamp. Light the fills of seen
//! objects lack (a bright spot on a part no frame saw) raises a reflector's ratio; the
//! factor 3 is the margin for it.
//! An object whose pixels clipped ([`RadianceField::clipped_objects`]: most of them at the
//! top of an 8-bit range) is an emitter from the start, with no albedo: its radiance is
//! unknown, at least the clip level, and solved from the light it casts
//! ([`super::unobserved`], "Clipped emitters").
//! Candidates and emitters alike fill their unseen part at their emission
//! ([`super::unobserved`]), so that a window found by its bound but not a candidate (its
//! ratio of sums below 1) lights the room from its unseen part too.

use std::collections::{BTreeMap, BTreeSet};

use glam::{DVec3, Vec3};

use super::irradiance::ElementIrradiance;
use super::radiance::RadianceField;
use crate::Rgb;

/// Settings of the albedo estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlbedoOptions {
    /// Elements whose irradiance confidence (observed hemisphere fraction) is below this are
    /// left out of the per-object albedo. Default 0.5.
    pub min_confidence: f32,
    /// Width of the confidence range over which an element's weight rises from 0 (at
    /// `min_confidence`) to its full `area * confidence` (module docs). Default 0.2; 0 is a
    /// hard cut.
    pub confidence_taper: f32,
    /// An object none of whose elements reaches `min_confidence` takes its albedo from
    /// those at or above this instead, by area x confidence (module docs, "Objects seen
    /// with little of their light"). Default 0.25; at `min_confidence` or above, such an
    /// object has no albedo.
    pub fallback_confidence: f32,
}

impl Default for AlbedoOptions {
    fn default() -> Self {
        AlbedoOptions {
            min_confidence: 0.5,
            confidence_taper: 0.2,
            fallback_confidence: 0.25,
        }
    }
}

/// The albedo of one element.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElementAlbedo {
    /// `pi L_diffuse / E` clamped to `[0, 1]` per channel.
    pub albedo: Rgb,
    /// The unclamped ratio (infinite where `E` is zero and `L` is not).
    pub apparent: Rgb,
    /// True when some channel of `apparent` exceeds 1: more light leaves than arrives.
    pub emitter_candidate: bool,
    /// Confidence: the irradiance's observed hemisphere fraction; 0 for an unlit element
    /// (zero irradiance and zero radiance in every channel: its albedo is unknown).
    pub confidence: f32,
}

/// The albedo of one object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectAlbedo {
    /// Ratio-of-sums albedo (module docs) clamped to `[0, 1]`; `None` when no element
    /// qualified.
    pub albedo: Option<Rgb>,
    /// The unclamped ratio of sums.
    pub apparent: Option<Rgb>,
    /// True when some channel of `apparent` exceeds 1.
    pub emitter_candidate: bool,
    /// True when some channel of the apparent albedo exceeds 1 even with every unobserved
    /// direction of the elements' hemispheres as bright as the brightest surface observed
    /// (module docs, "Emitters"): what is reported as an emitter.
    pub emitter: bool,
    /// `sum (area * confidence * taper)` over the elements used, divided by the object's area:
    /// 1 when the whole object is observed and all its elements' light comes from observed
    /// surfaces.
    pub confidence: f32,
    /// Elements used.
    pub elements_used: usize,
    /// Elements of the object.
    pub elements: usize,
}

impl ObjectAlbedo {
    /// Whether the fills of unobserved surfaces treat it as an emitter (its unseen part at
    /// its emission, left out of the prior): a candidate or an emitter by its bound.
    pub fn fills_as_emitter(&self) -> bool {
        self.emitter_candidate || self.emitter
    }
}

/// Albedo per element (indexed by element id) and per object (by object id).
#[derive(Clone, Debug)]
pub struct AlbedoReport {
    /// Per element; `None` when unobserved or without irradiance samples.
    pub elements: Vec<Option<ElementAlbedo>>,
    /// Per object id (every object of the mesh appears).
    pub objects: BTreeMap<u32, ObjectAlbedo>,
}

/// The taper of an element of confidence `conf` (module docs): 0 below
/// [`AlbedoOptions::min_confidence`], rising linearly to 1 over
/// [`AlbedoOptions::confidence_taper`].
pub fn confidence_taper(conf: f32, opts: &AlbedoOptions) -> f64 {
    if conf.is_nan() || conf < opts.min_confidence {
        return 0.0;
    }
    if opts.confidence_taper <= 0.0 {
        return 1.0;
    }
    (((conf - opts.min_confidence) / opts.confidence_taper) as f64).clamp(0.0, 1.0)
}

/// One object's sums over its elements in [`estimate_albedo`]; `w` is an element's weight
/// (area x confidence x taper).
#[derive(Clone, Copy, Debug, Default)]
struct ObjectSums {
    /// `sum w L` (diffuse radiance).
    radiance: DVec3,
    /// `sum w E` (irradiance).
    irradiance: DVec3,
    /// `sum w`.
    weight: f64,
    /// Elements with a weight.
    used: usize,
    /// Elements of the object.
    count: usize,
    /// The object's area, m^2.
    area: f64,
}

impl ObjectSums {
    /// Adds an element of diffuse radiance `l` and irradiance `e` with weight `w`.
    fn add(&mut self, l: Rgb, e: Rgb, w: f64) {
        self.radiance += l.as_dvec3() * w;
        self.irradiance += e.as_dvec3() * w;
        self.weight += w;
        self.used += 1;
    }
}

/// One object's sums for the emitter test ([`emitters`]) over its lit elements, each
/// weighted by its area `a` alone.
#[derive(Clone, Copy, Debug, Default)]
struct EmitterSums {
    /// `sum a L` (diffuse radiance).
    radiance: DVec3,
    /// `sum a`.
    area: f64,
    /// `sum a (1 - c - f)`, `c` the element's observed fraction and `f` its fraction on
    /// emitters' unseen parts: the weight of unknown light.
    unobserved_area: f64,
    /// `sum a (E_obs + E_emit)`: the irradiance from observed directions and from emitters'
    /// unseen parts filled at their emission.
    observed_irradiance: DVec3,
    /// Frame samples behind the elements' diffuse radiance.
    samples: u64,
    /// `sum a E`: the irradiance with every fill in it (the best estimate of the light).
    estimated_irradiance: DVec3,
    /// `sum a (c + f_filled - f_guessed)`: the weight of light that was observed, or filled
    /// from objects some frame saw.
    estimated_area: f64,
}

/// Frame samples (element x frame) an emitter's elements must rest on: one sample can be a
/// highlight on a small glossy object, which the robust diffuse estimate cannot tell from
/// emission until the object is seen from another direction.
pub const MIN_EMITTER_SAMPLES: u64 = 4;

/// The irradiance at the point `d` (from the element's centroid) that the element's
/// diffuse radiance averages (module docs, "Where on the element"), kept within a factor
/// [`MAX_MATCH_FACTOR`] of the element's mean `E` per channel.
pub fn matched_irradiance(g: &ElementIrradiance, d: Vec3) -> Rgb {
    let at = g.irradiance_at(d);
    let lo = g.irradiance / MAX_MATCH_FACTOR;
    let hi = g.irradiance * MAX_MATCH_FACTOR;
    if at.is_finite() {
        at.clamp(lo.min(hi), hi.max(lo))
    } else {
        g.irradiance
    }
}

/// How far the irradiance at an element's observed point may depart from its mean over
/// the element, as a factor either way: a linear model fitted to a few hundred samples is
/// trusted to correct, not to overturn.
pub const MAX_MATCH_FACTOR: f32 = 2.0;

/// Estimates albedo from a radiance field and the irradiance gathered against it
/// (`irradiance[e]`, as [`super::IrradianceOperator::gather`] returns it).
pub fn estimate_albedo(
    field: &RadianceField,
    irradiance: &[Option<ElementIrradiance>],
    opts: &AlbedoOptions,
) -> AlbedoReport {
    let el = field.elements();
    assert_eq!(irradiance.len(), el.len(), "one irradiance slot per element");
    let pi = std::f32::consts::PI;
    let mut elements = Vec::with_capacity(el.len());
    // The brightest observed radiance of each object, per channel: the bounds of unobserved
    // light that separate emitters from candidates (module docs).
    let mut brightest: BTreeMap<u32, DVec3> = BTreeMap::new();
    for e in 0..el.len() as u32 {
        if let Some(m) = field.mean(e) {
            if m.is_finite() {
                let b = brightest.entry(el.object(e)).or_default();
                *b = b.max(m.as_dvec3());
            }
        }
    }
    let mut acc: BTreeMap<u32, ObjectSums> = BTreeMap::new();
    // Per object, the sums over its elements between the fallback and the minimum
    // confidence.
    let mut low: BTreeMap<u32, ObjectSums> = BTreeMap::new();
    let mut bounds: BTreeMap<u32, EmitterSums> = BTreeMap::new();
    for e in 0..el.len() as u32 {
        let a = el.area(e) as f64;
        let slot = acc.entry(el.object(e)).or_default();
        slot.count += 1;
        slot.area += a;
        let (Some(d), Some(g)) = (field.diffuse(e), irradiance[e as usize]) else {
            elements.push(None);
            continue;
        };
        // Only the uncovered part of the element is surface that cameras see and that its
        // irradiance averages (`irradiance` module docs, "Covered points"): its weight.
        let a = a * g.uncovered_fraction.clamp(0.0, 1.0) as f64;
        let l = d.radiance;
        let e_at = matched_irradiance(&g, d.point - el.centroid(e));
        let ratio = |l: f32, e: f32| {
            if e > 0.0 {
                pi * l / e
            } else if l > 0.0 {
                f32::INFINITY
            } else {
                0.0
            }
        };
        let apparent = Rgb::new(ratio(l.x, e_at.x), ratio(l.y, e_at.y), ratio(l.z, e_at.z));
        // `0 / 0` (no light arrives and none leaves, in every channel) says nothing about
        // the albedo: no confidence, so the element stays out of its object's albedo.
        let unlit = g.irradiance.max_element() <= 0.0 && l.max_element() <= 0.0;
        let conf = if unlit { 0.0 } else { g.observed_fraction };
        elements.push(Some(ElementAlbedo {
            albedo: apparent.clamp(Rgb::ZERO, Rgb::ONE),
            apparent,
            emitter_candidate: apparent.max_element() > 1.0,
            confidence: conf,
        }));
        // An element some of whose pixels clipped has lost its brightest views: its radiance
        // is biased low, so it stays out of its object's albedo.
        let taper = if field.censored(e) {
            0.0
        } else {
            confidence_taper(conf, opts)
        };
        if taper > 0.0 {
            slot.add(l, e_at, a * conf as f64 * taper);
        } else if !field.censored(e) && !conf.is_nan() && conf >= opts.fallback_confidence {
            low.entry(el.object(e)).or_default().add(l, e_at, a * conf as f64);
        }
        // The emitter test bounds the unobserved part of the hemisphere itself, so it takes
        // every lit element by its area, however little of its hemisphere was seen (a
        // window whose room behind the camera was never observed).
        if !unlit && l.is_finite() && g.observed_irradiance.is_finite() && g.emitted_fill_irradiance.is_finite() {
            let c = conf.clamp(0.0, 1.0) as f64;
            let f = (g.emitted_fill_fraction as f64).clamp(0.0, 1.0 - c);
            let known = g.observed_irradiance + g.emitted_fill_irradiance;
            let b = bounds.entry(el.object(e)).or_default();
            b.radiance += l.as_dvec3() * a;
            b.area += a;
            b.unobserved_area += a * (1.0 - c - f);
            b.observed_irradiance += known.as_dvec3() * a;
            b.samples += d.used as u64;
            b.estimated_irradiance += g.irradiance.as_dvec3() * a;
            b.estimated_area += a * g.known_fraction();
        }
    }
    let clipped: BTreeSet<u32> = field.clipped_objects().into_keys().collect();
    let emitters = emitters(&bounds, &brightest, &clipped);
    let objects = acc
        .into_iter()
        .map(|(id, mut s)| {
            if s.used == 0 {
                if let Some(f) = low.get(&id) {
                    s = ObjectSums {
                        count: s.count,
                        area: s.area,
                        ..*f
                    };
                }
            }
            let (wl, we) = (s.radiance, s.irradiance);
            let apparent = (s.used > 0).then(|| Rgb::new(ratio(wl.x, we.x), ratio(wl.y, we.y), ratio(wl.z, we.z)));
            let emitter = emitters.contains(&id);
            if clipped.contains(&id) {
                // Its pixels clipped: an emitter of unknown radiance, no reflector.
                return (
                    id,
                    ObjectAlbedo {
                        albedo: None,
                        apparent: None,
                        emitter_candidate: true,
                        emitter: true,
                        confidence: 0.0,
                        elements_used: 0,
                        elements: s.count,
                    },
                );
            }
            (
                id,
                ObjectAlbedo {
                    albedo: apparent.map(|a| a.clamp(Rgb::ZERO, Rgb::ONE)),
                    apparent,
                    emitter_candidate: apparent.is_some_and(|a| a.max_element() > 1.0),
                    emitter,
                    confidence: if s.area > 0.0 { (s.weight / s.area) as f32 } else { 0.0 },
                    elements_used: s.used,
                    elements: s.count,
                },
            )
        })
        .collect();
    AlbedoReport { elements, objects }
}

/// `pi l / e` in `f32`, infinite for light leaving without any arriving, 0 for none.
fn ratio(l: f64, e: f64) -> f32 {
    if e > 0.0 {
        (std::f64::consts::PI * l / e) as f32
    } else if l > 0.0 {
        f32::INFINITY
    } else {
        0.0
    }
}

/// An object whose radiance is this many times what its observed light can reflect
/// (`pi L / E_obs`, over at least [`DOMINANT_MIN_OBSERVED`] of its hemispheres observed) is
/// an emitter whatever the bound of unobserved light: on the zoo's rooms reflectors reach
/// 4.3 (a table half of whose light comes from unobserved directions; walls under a ceiling
/// panel no frame saw 3.4) and emitters 6.5-170 (a window seen over a fifth of its area,
/// beside a table whose top next to a lamp is seven times brighter than the window: 24).
pub const DOMINANT_RATIO: f64 = 8.0;

/// The observed share of an object's hemispheres (area-weighted) for [`DOMINANT_RATIO`].
pub const DOMINANT_MIN_OBSERVED: f64 = 0.3;

/// An object whose radiance is this many times what its estimated light can reflect
/// (`pi L / E`, `E` with the unseen parts of the surfaces around it filled:
/// [`ElementIrradiance::irradiance`]), over at least [`ESTIMATED_MIN_KNOWN`] of its
/// hemispheres observed or filled, is an emitter. A reflector's ratio is its albedo when its
/// light is estimated right; on the zoo's rooms (13 scenes, 2 seeds) reflectors reach 1.07
/// under `full` and 1.48 under the real-time budget, whose sparse bands leave more to the
/// fills, and emitters read 1.9 and up (a window beside a table lamp whose light falls on
/// it: 3.6).
pub const ESTIMATED_RATIO: f64 = 3.0;

/// The observed or filled share of an object's hemispheres (area-weighted) for
/// [`ESTIMATED_RATIO`], objects no frame saw not counted: the rest is unknown, or a guess
/// counted at the radiance the radiosity solve gives it, so it can raise a reflector's ratio
/// by at most `1 / 0.8` over what the known light does.
pub const ESTIMATED_MIN_KNOWN: f64 = 0.8;

/// The emitters among the objects (module docs, "Emitters"): those whose apparent albedo
/// stays above 1 with every unobserved direction as bright as the brightest surface seen
/// that is not itself an emitter. Found by a fixed point: the brightest surface of all
/// bounds the first pass; each pass leaves out the emitters found so far, which can only
/// lower the bound and add emitters, so it ends within as many passes as there are objects.
/// The `clipped` objects (pixels beyond the camera's range) are emitters from the start.
fn emitters(
    sums: &BTreeMap<u32, EmitterSums>,
    brightest: &BTreeMap<u32, DVec3>,
    clipped: &BTreeSet<u32>,
) -> BTreeSet<u32> {
    let mut found = clipped.clone();
    loop {
        let l_max = brightest
            .iter()
            .filter(|(id, _)| !found.contains(*id))
            .fold(DVec3::ZERO, |m, (_, b)| m.max(*b));
        let next: BTreeSet<u32> = sums
            .iter()
            .filter(|(_, s)| s.area > 0.0 && s.samples >= MIN_EMITTER_SAMPLES)
            .filter(|(_, s)| {
                let bound = s.observed_irradiance + std::f64::consts::PI * s.unobserved_area * l_max;
                let dominant = s.area - s.unobserved_area >= DOMINANT_MIN_OBSERVED * s.area;
                let estimated = s.estimated_area >= ESTIMATED_MIN_KNOWN * s.area;
                (0..3).any(|c| {
                    ratio(s.radiance[c], bound[c]) > 1.0
                        || (dominant && ratio(s.radiance[c], s.observed_irradiance[c]) as f64 > DOMINANT_RATIO)
                        || (estimated && ratio(s.radiance[c], s.estimated_irradiance[c]) as f64 > ESTIMATED_RATIO)
                })
            })
            .map(|(id, _)| *id)
            .chain(clipped.iter().copied())
            .collect();
        if next.len() <= found.len() {
            return found;
        }
        found = next;
    }
}

#[cfg(test)]
mod tests {
    use super::super::irradiance::tests::{inward_sphere, observed};
    use super::*;

    /// Every element of the inward sphere observed at its object's radiance, with the
    /// irradiance given per object: `(radiance, E with fills, E observed, observed
    /// fraction, filled fraction)`; with `guessed`, the fills are of objects no frame saw.
    fn report(objects: &[(u32, f32, f32, f32, f32, f32)], guessed: bool) -> AlbedoReport {
        let (_mesh, _caster, el) = inward_sphere();
        let of = |e: u32| objects.iter().find(|o| o.0 == el.object(e)).copied().unwrap();
        let seen: Vec<(u32, Rgb)> = (0..el.len() as u32).map(|e| (e, Rgb::splat(of(e).1))).collect();
        let field = observed(&el, &seen);
        let irradiance: Vec<Option<ElementIrradiance>> = (0..el.len() as u32)
            .map(|e| {
                let (_, _, e_all, e_obs, c, f) = of(e);
                Some(ElementIrradiance {
                    irradiance: Rgb::splat(e_all),
                    samples: 256,
                    observed_irradiance: Rgb::splat(e_obs),
                    observed_fraction: c,
                    filled_fraction: f,
                    emitted_fill_irradiance: Rgb::ZERO,
                    emitted_fill_fraction: 0.0,
                    guessed_fraction: if guessed { f } else { 0.0 },
                    unknown_fraction: 1.0 - c - f,
                    rel_std_error: 0.05,
                    uncovered_fraction: 1.0,
                    gradient: [Vec3::ZERO; 3],
                    gradient_offset: Vec3::ZERO,
                })
            })
            .collect();
        estimate_albedo(&field, &irradiance, &AlbedoOptions::default())
    }

    /// A dim window whose hemispheres were mostly not observed but filled from the surfaces
    /// seen around them (observed share 0.2, below [`DOMINANT_MIN_OBSERVED`]), beside a
    /// bright reflector (radiance 30, which makes the bound of unobserved light useless):
    /// its radiance is 10 times what its estimated light reflects, so it is an emitter. A
    /// reflector seen the same way whose radiance is twice its estimated light (light
    /// missing from the fills) is not, nor is an object at 10 times its estimated light
    /// whose hemispheres are half unknown (counted dark), or filled from objects no frame
    /// saw.
    #[test]
    fn an_emitter_far_brighter_than_its_estimated_light_is_found() {
        let pi = std::f32::consts::PI;
        let objects = [
            (1, 1.0, pi / 10.0, 0.1, 0.2, 0.8),
            (2, 30.0, 200.0, 200.0, 1.0, 0.0),
            (3, 1.0, pi / 2.0, 0.1, 0.2, 0.8),
        ];
        let r = report(&objects, false);
        let emitter = |id: u32| r.objects[&id].emitter;
        assert!(emitter(1), "{:?}", r.objects[&1]);
        assert!(!emitter(2), "{:?}", r.objects[&2]);
        assert!(!emitter(3), "{:?}", r.objects[&3]);
        let r = report(
            &[
                (1, 1.0, pi / 10.0, 0.1, 0.2, 0.3),
                (2, 30.0, 200.0, 200.0, 1.0, 0.0),
                (3, 1.0, pi / 2.0, 0.1, 0.2, 0.8),
            ],
            false,
        );
        assert!(!r.objects[&1].emitter, "{:?}", r.objects[&1]);
        // Lit by objects no frame saw (a lamp among them, for all the fill knows): their
        // fill is a guess, so the same ratio says nothing.
        let r = report(&objects, true);
        assert!(!r.objects[&1].emitter, "{:?}", r.objects[&1]);
    }
}
