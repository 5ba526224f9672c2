//! The observed radiance field: per surface element, robust running statistics of the
//! radiance the cameras saw leaving its front side.
//!
//! **One frame, one sample.** The observations of one frame that land on one element are
//! first averaged (radiance and `cos_o`) into a single *frame sample*: an element close to
//! the camera is covered by many pixels of that frame, but they all see it from nearly the
//! same direction, so they are one view, not many. Statistics are then over frame samples,
//! each weighted equally.
//!
//! **Running statistics.** Count, mean and variance per colour channel (Welford's update,
//! in `f64`), over all frame samples. The mean is what the element sends towards a
//! typical viewer; [`RadianceField::mean`] is the value irradiance gathering uses.
//!
//! **Robust diffuse estimate** ([`RadianceField::diffuse`]). The outgoing radiance of a
//! non-emitter is `rho / pi E + I_nd(wo)` with `I_nd >= 0`: view-dependent terms only ever
//! *add* to the diffuse part. Two of them matter:
//! - highlights of glossy objects, seen in a few frames only, far above the others;
//! - the Schlick term of the model: even at `specular = 0`, `F = (1 - wo.h)^5` is not zero
//!   and grows towards grazing views, so a wall seen at grazing angles looks a few per cent
//!   brighter than `rho / pi E`.
//!
//! The estimate therefore (1) uses only frame samples whose mean `cos_o` is at least
//! [`RadianceOptions::min_cos_diffuse`] (falling back to all samples when there are none,
//! reported by [`DiffuseEstimate::grazing_only`]), and (2) rejects *upper* outliers: with
//! `m` the median and `s = 1.4826 b_n MAD` (floored at `rel_noise_floor * m`; `b_n` the
//! small-sample correction of Croux and Rousseeuw, 1.5 at three samples) of the samples'
//! luminance, samples above `m + k s` are dropped and the rest averaged. Elements with fewer
//! than four samples are not trimmed: with two or three the MAD is often near zero and
//! trimming removed ordinary render noise, biasing Lambertian albedo low by 1-2 % on a sparse
//! capture (the loft test scene, 1-7 frames per element). Only the upper side
//! is trimmed because the contamination is one-sided. For a Lambertian element with
//! symmetric noise the estimate is unbiased up to the (tiny) trimmed tail; for a glossy one
//! it is biased *upward* by whatever specular light is present in every view (a broad
//! lobe), which no per-element statistic can separate from diffuse light: that is the job
//! of the per-object BRDF fit.
//!
//! Why median/MAD trimming and not a running minimum or an online quantile: a minimum over
//! noisy frame samples is biased low by about two noise standard deviations (several per
//! cent on path-traced or sensor noise), and a single quantile (P²) is biased by the noise
//! distribution's shape; trimming only genuine outliers keeps the mean's efficiency and its
//! unbiasedness on Lambertian surfaces. The cost is memory: the frame samples are kept, at
//! most [`RadianceOptions::max_kept_samples`] per element, chosen by reservoir sampling
//! keyed by (seed, element, frame index) once there are more, so the kept set is a uniform
//! random subset, independent of thread timing. The Welford statistics stay exact.
//!
//! **Unobserved elements** have no statistics at all: every accessor returns `None` for
//! them, never a zero radiance.

use std::collections::BTreeMap;
use std::sync::Arc;

use glam::{DVec3, Vec3};

use super::element::SurfaceElements;
use super::observe::{FrameObservations, Observation};
use crate::color::luminance;
use crate::rng::Pcg32;
use crate::Rgb;

/// Below this `cos_o` (`n . wo`, about 70 degrees) a view is too grazing for the diffuse
/// estimate and for the BRDF fit: real and modelled reflection both depart from Lambert's
/// most there (the Schlick term; the retro-reflection and Fresnel-weighted diffuse of
/// measured and Disney-like surfaces).
pub const MIN_COS_DIFFUSE: f32 = 0.35;

/// Settings of the radiance field's robust statistics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RadianceOptions {
    /// Frame samples seen at a `cos_o` below this are left out of the diffuse estimate
    /// (grazing views carry the Schlick term). Default [`MIN_COS_DIFFUSE`].
    pub min_cos_diffuse: f32,
    /// Upper-outlier threshold `k` of the diffuse estimate, in robust standard deviations.
    /// Default 2.5.
    pub outlier_k: f32,
    /// Floor of the robust standard deviation, relative to the median (so that nearly
    /// noise-free data does not reject ordinary samples). Default 0.03.
    pub rel_noise_floor: f32,
    /// Frame samples kept per element for the diffuse estimate. Default 64.
    pub max_kept_samples: usize,
}

impl Default for RadianceOptions {
    fn default() -> Self {
        RadianceOptions {
            min_cos_diffuse: MIN_COS_DIFFUSE,
            outlier_k: 2.5,
            rel_noise_floor: 0.03,
            max_kept_samples: 64,
        }
    }
}

/// One frame's averaged view of one element.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameSample {
    /// Mean radiance over the frame's pixels on the element.
    pub radiance: Rgb,
    /// Mean `cos_o` of those pixels.
    pub cos_o: f32,
    /// How many pixels.
    pub pixels: u32,
    /// Mean world-space point of those pixels' centre hits: where on the element the
    /// frame looked (the irradiance must average the same points, [`DiffuseEstimate::point`]).
    pub point: Vec3,
    /// The frame's index.
    pub frame: u64,
}

/// Running statistics of one observed element.
#[derive(Clone, Debug, PartialEq)]
pub struct ElementRadiance {
    /// Frame samples so far (frames that saw the element).
    pub frames: u32,
    /// Pixels so far, over all frames.
    pub pixels: u64,
    mean: DVec3,
    m2: DVec3,
    kept: Vec<FrameSample>,
}

impl ElementRadiance {
    /// Mean of the frame samples, per channel.
    pub fn mean(&self) -> Rgb {
        self.mean.as_vec3()
    }

    /// Unbiased sample variance of the frame samples, per channel (zero with one sample).
    pub fn variance(&self) -> Rgb {
        if self.frames < 2 {
            Rgb::ZERO
        } else {
            (self.m2 / (self.frames - 1) as f64).as_vec3()
        }
    }

    /// Standard error of [`Self::mean`], per channel.
    pub fn std_error(&self) -> Rgb {
        (self.variance() / self.frames.max(1) as f32).max(Vec3::ZERO).powf(0.5)
    }

    /// The kept frame samples (all of them up to the cap, then a uniform subset).
    pub fn kept_samples(&self) -> &[FrameSample] {
        &self.kept
    }

    fn push(&mut self, s: FrameSample, cap: usize, seed: u64, element: u32) {
        self.frames += 1;
        self.pixels += s.pixels as u64;
        let x = s.radiance.as_dvec3();
        let d = x - self.mean;
        self.mean += d / self.frames as f64;
        self.m2 += d * (x - self.mean);
        if self.kept.len() < cap {
            self.kept.push(s);
        } else if cap > 0 {
            let r = Pcg32::keyed(seed, &[element as u64, s.frame]).below(self.frames) as usize;
            if r < cap {
                self.kept[r] = s;
            }
        }
    }
}

/// The robust diffuse radiance of an element (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiffuseEstimate {
    /// The estimate, per channel.
    pub radiance: Rgb,
    /// Frame samples averaged into it.
    pub used: u32,
    /// Frame samples rejected as upper outliers.
    pub rejected: u32,
    /// True when no frame sample reached `min_cos_diffuse` and all were used instead.
    pub grazing_only: bool,
    /// Mean of the used frame samples' points ([`FrameSample::point`]): the point of the
    /// element that `radiance` averages, off its centroid where part of the element is
    /// hidden from every camera or seen more often (`crate::estimate::albedo`, "Where on
    /// the element").
    pub point: Vec3,
}

/// Per-object aggregate of the radiance field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectRadiance {
    /// Elements of the object.
    pub elements: usize,
    /// Of those, observed.
    pub observed_elements: usize,
    /// Total area, square metres.
    pub area: f64,
    /// Observed area, square metres.
    pub observed_area: f64,
    /// Area-weighted mean of the observed elements' [`RadianceField::mean`]; `None` when
    /// no element of the object is observed.
    pub mean: Option<Rgb>,
    /// Pixels observed on the object (not clipped).
    pub pixels: u64,
    /// Clipped pixels whose centre ray hit the object ([`FrameObservations::clipped`]).
    pub clipped_pixels: u64,
    /// Mean stored value of those clipped pixels (a lower bound of their radiance).
    pub clipped_mean: Option<Rgb>,
}

impl ObjectRadiance {
    /// Share of the object's pixels that clipped.
    pub fn clipped_share(&self) -> f64 {
        let n = self.pixels + self.clipped_pixels;
        if n == 0 {
            0.0
        } else {
            self.clipped_pixels as f64 / n as f64
        }
    }
}

/// Clipped pixels an object needs before its clipping can make it an emitter of unknown
/// radiance ([`RadianceField::clipped_objects`]).
pub const MIN_CLIPPED_PIXELS: u64 = 16;

/// Share of a clipped emitter's seen area that must lie on elements most of whose pixels
/// clipped ([`RadianceField::clipped_objects`]).
pub const CLIPPED_EMITTER_AREA: f64 = 0.9;

/// Share of the clip level from which an element's mean radiance makes a clipped pixel on it
/// censor it ([`RadianceField::censored`]).
pub const CENSOR_NEAR_CLIP: f32 = 0.5;

/// Share of an object's pixels that must clip for it to be a clipped emitter: a lamp or a
/// window clips over nearly all of its pixels, a glossy object over its highlight only.
pub const CLIPPED_EMITTER_SHARE: f64 = 0.5;

/// Robust running radiance statistics per surface element.
#[derive(Clone, Debug)]
pub struct RadianceField {
    elements: Arc<SurfaceElements>,
    opts: RadianceOptions,
    /// Seed of the reservoir choice.
    seed: u64,
    /// Per element, its statistics; shared copy-on-write, so that a clone of the field (the
    /// state a snapshot is solved from) copies only the elements updated after it.
    stats: Vec<Option<Arc<ElementRadiance>>>,
    frames: u64,
    /// The observed elements in the order they were first seen (what the irradiance
    /// operator reads new elements from, without scanning every element).
    first_seen: Arc<Vec<u32>>,
    /// Per object (every object of the mesh): its element count and area, and the running
    /// area-weighted sum of its observed elements' means, observed area and count, kept
    /// up to date frame by frame so that [`Self::objects`] costs nothing per element.
    objects: BTreeMap<u32, ObjectAggregate>,
    /// Per element, the clipped pixels that hit it and their clip level (empty until the
    /// first one).
    clipped: Arc<Vec<ElementClip>>,
    /// The elements with a clipped pixel, in the order they got their first.
    clipped_elements: Arc<Vec<u32>>,
}

/// The clipped pixels of one element.
#[derive(Clone, Copy, Debug, Default)]
struct ElementClip {
    pixels: u32,
    /// The largest channel of the brightest clipped value: the camera's clip level there.
    level: f32,
}

/// The running per-object aggregate behind [`RadianceField::objects`].
#[derive(Clone, Copy, Debug, Default)]
struct ObjectAggregate {
    elements: usize,
    area: f64,
    observed_elements: usize,
    observed_area: f64,
    /// Sum over observed elements of `area * mean` (the `f64` Welford means).
    sum: DVec3,
    pixels: u64,
    clipped_pixels: u64,
    clipped_sum: DVec3,
}

impl RadianceField {
    /// An empty field (every element unobserved) over `elements`, its reservoir choice keyed
    /// by `seed`.
    pub fn new(elements: Arc<SurfaceElements>, opts: RadianceOptions, seed: u64) -> Self {
        let n = elements.len();
        let mut objects: BTreeMap<u32, ObjectAggregate> = BTreeMap::new();
        for e in 0..n as u32 {
            let o = objects.entry(elements.object(e)).or_default();
            o.elements += 1;
            o.area += elements.area(e) as f64;
        }
        RadianceField {
            elements,
            opts,
            seed,
            stats: vec![None; n],
            frames: 0,
            first_seen: Arc::new(Vec::new()),
            objects,
            clipped: Arc::new(Vec::new()),
            clipped_elements: Arc::new(Vec::new()),
        }
    }

    /// The elements the field is defined on.
    pub fn elements(&self) -> &Arc<SurfaceElements> {
        &self.elements
    }

    /// The options.
    pub fn options(&self) -> &RadianceOptions {
        &self.opts
    }

    /// Frames added so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Adds one frame: its observations are grouped by element, averaged into one frame
    /// sample per element, and each sample updates its element's statistics. Returns the
    /// number of elements the frame saw. Frames may come in any order, but each frame
    /// should be added once.
    pub fn add_frame(&mut self, obs: &FrameObservations) -> usize {
        self.add_frame_with(obs, &[])
    }

    /// [`Self::add_frame`] with `extra` observations of the same frame beside the frame's
    /// own (those the pipeline unmixes from mixed pixels), without copying the frame's.
    pub fn add_frame_with(&mut self, obs: &FrameObservations, extra: &[Observation]) -> usize {
        self.frames += 1;
        let el = &self.elements;
        if !obs.clipped.is_empty() && self.clipped.is_empty() {
            self.clipped = Arc::new(vec![ElementClip::default(); el.len()]);
        }
        for c in &obs.clipped {
            let e = el.element_of(c.triangle, c.bary[0], c.bary[1]);
            let slot = &mut Arc::make_mut(&mut self.clipped)[e as usize];
            if slot.pixels == 0 {
                Arc::make_mut(&mut self.clipped_elements).push(e);
            }
            slot.pixels += 1;
            slot.level = slot.level.max(c.radiance.max_element());
            let agg = self.objects.entry(el.object(e)).or_default();
            agg.clipped_pixels += 1;
            agg.clipped_sum += c.radiance.as_dvec3();
        }
        let n_own = obs.observations.len();
        let at = |i: usize| {
            if i < n_own {
                &obs.observations[i]
            } else {
                &extra[i - n_own]
            }
        };
        let mut keyed: Vec<(u32, u32)> = obs
            .observations
            .iter()
            .chain(extra)
            .enumerate()
            .map(|(i, o)| (el.element_of(o.triangle, o.bary[0], o.bary[1]), i as u32))
            .collect();
        keyed.sort_unstable();
        let mut seen = 0;
        let mut i = 0;
        while i < keyed.len() {
            let e = keyed[i].0;
            let mut sum = DVec3::ZERO;
            let mut cos = 0.0f64;
            let mut point = DVec3::ZERO;
            let mut n = 0u32;
            while i < keyed.len() && keyed[i].0 == e {
                let o = at(keyed[i].1 as usize);
                sum += o.radiance.as_dvec3();
                cos += o.cos_o as f64;
                point += el.point_of(o.triangle, o.bary[0], o.bary[1]).as_dvec3();
                n += 1;
                i += 1;
            }
            let s = FrameSample {
                radiance: (sum / n as f64).as_vec3(),
                cos_o: (cos / n as f64) as f32,
                pixels: n,
                point: (point / n as f64).as_vec3(),
                frame: obs.frame_index,
            };
            let area = el.area(e) as f64;
            let agg = self.objects.entry(el.object(e)).or_default();
            agg.pixels += n as u64;
            let st = match &mut self.stats[e as usize] {
                Some(st) => {
                    agg.sum -= st.mean * area;
                    st
                }
                slot @ None => {
                    agg.observed_elements += 1;
                    agg.observed_area += area;
                    Arc::make_mut(&mut self.first_seen).push(e);
                    slot.insert(Arc::new(ElementRadiance {
                        frames: 0,
                        pixels: 0,
                        mean: DVec3::ZERO,
                        m2: DVec3::ZERO,
                        kept: Vec::new(),
                    }))
                }
            };
            Arc::make_mut(st).push(s, self.opts.max_kept_samples, self.seed, e);
            agg.sum += st.mean * area;
            seen += 1;
        }
        seen
    }

    /// Statistics of element `e`; `None` while it is unobserved.
    pub fn get(&self, e: u32) -> Option<&ElementRadiance> {
        self.stats[e as usize].as_deref()
    }

    /// True when element `e` has been seen by at least one frame.
    pub fn is_observed(&self, e: u32) -> bool {
        self.stats[e as usize].is_some()
    }

    /// Number of observed elements.
    pub fn observed_count(&self) -> usize {
        self.stats.iter().filter(|s| s.is_some()).count()
    }

    /// Mean observed radiance of element `e` over its frame samples; `None` if unobserved.
    pub fn mean(&self, e: u32) -> Option<Rgb> {
        self.get(e).map(|s| s.mean())
    }

    /// The robust diffuse estimate of element `e` (module docs); `None` if unobserved.
    pub fn diffuse(&self, e: u32) -> Option<DiffuseEstimate> {
        let st = self.get(e)?;
        let o = &self.opts;
        let mut pool: Vec<(f32, Rgb, Vec3)> = st
            .kept
            .iter()
            .filter(|s| s.cos_o >= o.min_cos_diffuse)
            .map(|s| (luminance(s.radiance), s.radiance, s.point))
            .collect();
        let grazing_only = pool.is_empty();
        if grazing_only {
            pool = st
                .kept
                .iter()
                .map(|s| (luminance(s.radiance), s.radiance, s.point))
                .collect();
        }
        let mut ys: Vec<f32> = pool.iter().map(|p| p.0).collect();
        let med = crate::stats::median(&mut ys).unwrap_or(0.0);
        let mut dev: Vec<f32> = ys.iter().map(|y| (y - med).abs()).collect();
        let mad = crate::stats::median(&mut dev).unwrap_or(0.0);
        let n = ys.len();
        let sigma =
            (crate::stats::MAD_TO_SIGMA as f32 * mad_small_sample_factor(n) * mad).max(o.rel_noise_floor * med.abs());
        // Below `MIN_TRIM_SAMPLES` nothing tells an outlier from noise: keep every sample.
        let cut = if n < MIN_TRIM_SAMPLES {
            f32::INFINITY
        } else {
            med + o.outlier_k * sigma
        };
        let mut sum = DVec3::ZERO;
        let mut point = DVec3::ZERO;
        let mut used = 0u32;
        for (y, c, p) in &pool {
            if *y <= cut {
                sum += c.as_dvec3();
                point += p.as_dvec3();
                used += 1;
            }
        }
        Some(DiffuseEstimate {
            radiance: (sum / used.max(1) as f64).as_vec3(),
            used,
            rejected: pool.len() as u32 - used,
            grazing_only,
            point: if used > 0 {
                (point / used as f64).as_vec3()
            } else {
                self.elements.centroid(e)
            },
        })
    }

    /// Per-object aggregates, by object id (every object of the mesh appears). Kept up to
    /// date by [`Self::add_frame`]: the cost is per object, not per element.
    pub fn objects(&self) -> BTreeMap<u32, ObjectRadiance> {
        self.objects
            .iter()
            .map(|(&id, a)| {
                let mean = (a.observed_area > 0.0).then(|| (a.sum / a.observed_area).as_vec3());
                (
                    id,
                    ObjectRadiance {
                        elements: a.elements,
                        observed_elements: a.observed_elements,
                        area: a.area,
                        observed_area: a.observed_area,
                        mean,
                        pixels: a.pixels,
                        clipped_pixels: a.clipped_pixels,
                        clipped_mean: (a.clipped_pixels > 0)
                            .then(|| (a.clipped_sum / a.clipped_pixels as f64).as_vec3()),
                    },
                )
            })
            .collect()
    }

    /// The objects whose pixels clipped: at least [`MIN_CLIPPED_PIXELS`] of them, making up
    /// at least [`CLIPPED_EMITTER_SHARE`] of the object's pixels, on elements most of whose
    /// pixels clipped over at least [`CLIPPED_EMITTER_AREA`] of its seen area (an emitter
    /// brighter than the camera's range clips wherever it is seen; a reflector beside a lamp
    /// clips where its light is strongest: on the zoo's 8-bit captures the emitters' share
    /// is 1.0 and the reflectors' 0.52-0.78 where their pixel share passed). Their radiance is unknown
    /// and at least the value returned (the mean clipped value, per channel): emitters
    /// brighter than the camera's range, whose emission the solve infers from the light
    /// they cast ([`super::unobserved`]).
    pub fn clipped_objects(&self) -> BTreeMap<u32, Rgb> {
        let cand: BTreeMap<u32, Rgb> = self
            .objects
            .iter()
            .filter(|(_, a)| {
                let n = a.pixels + a.clipped_pixels;
                a.clipped_pixels >= MIN_CLIPPED_PIXELS && a.clipped_pixels as f64 >= CLIPPED_EMITTER_SHARE * n as f64
            })
            .map(|(&id, a)| (id, (a.clipped_sum / a.clipped_pixels as f64).as_vec3()))
            .collect();
        if cand.is_empty() {
            return cand;
        }
        // Per candidate: the area of its elements most of whose pixels clipped, and the area
        // seen (observed, or seen only clipped).
        let el = &self.elements;
        let mut area: BTreeMap<u32, (f64, f64)> = cand
            .keys()
            .map(|&id| (id, (0.0, self.objects[&id].observed_area)))
            .collect();
        for &e in self.clipped_elements.iter() {
            let Some(a) = area.get_mut(&el.object(e)) else { continue };
            let c = self.clipped_pixels(e) as u64;
            let seen = self.get(e).map_or(0, |s| s.pixels);
            let ea = el.area(e) as f64;
            if c >= seen {
                a.0 += ea;
            }
            if seen == 0 {
                a.1 += ea;
            }
        }
        cand.into_iter()
            .filter(|(id, _)| {
                let (clipped, seen) = area[id];
                seen > 0.0 && clipped >= CLIPPED_EMITTER_AREA * seen
            })
            .collect()
    }

    /// Clipped pixels that hit element `e`.
    pub fn clipped_pixels(&self, e: u32) -> u32 {
        self.clipped.get(e as usize).map_or(0, |c| c.pixels)
    }

    /// True when element `e`'s observed radiance is censored by clipping (its brightest
    /// views are missing, so it is biased low and the albedo and the light fits leave it
    /// out): a clipped pixel hit it while its mean radiance reaches [`CENSOR_NEAR_CLIP`] of
    /// the clip level (a surface that bright clips in its brighter views or parts: the
    /// boundary of a clipped region), or at least 4 of its pixels and a quarter of them
    /// clipped. A stray saturated pixel on a surface far below the camera's range (a fault, a
    /// glint, an emitter's edge inside the pixel) censors nothing.
    pub fn censored(&self, e: u32) -> bool {
        let Some(clip) = self.clipped.get(e as usize).filter(|c| c.pixels > 0) else {
            return false;
        };
        let Some(s) = self.get(e) else {
            return true;
        };
        let c = clip.pixels as u64;
        (c >= 4 && 4 * c >= c + s.pixels) || s.mean().max_element() >= CENSOR_NEAR_CLIP * clip.level
    }

    /// The observed elements in the order they were first seen.
    pub fn first_seen(&self) -> &[u32] {
        &self.first_seen
    }
}

/// Median of a non-empty slice (reorders it); 0 for an empty one.
/// Fewest frame samples the diffuse estimate trims upper outliers from (module docs).
const MIN_TRIM_SAMPLES: usize = 4;

/// Small-sample correction of the MAD as an estimate of the standard deviation of normal
/// data (Croux and Rousseeuw 1992, the `b_n` of their table; `n / (n - 0.8)` beyond 9): the
/// plain `1.4826 MAD` is biased low for a handful of samples, which trimmed ordinary noise.
fn mad_small_sample_factor(n: usize) -> f32 {
    const B: [f32; 10] = [1.0, 1.0, 1.196, 1.495, 1.363, 1.206, 1.200, 1.140, 1.129, 1.107];
    if n < B.len() {
        B[n]
    } else {
        n as f32 / (n as f32 - 0.8)
    }
}

#[cfg(test)]
mod tests {
    use super::super::element::ElementOptions;
    use super::super::observe::Observation;
    use super::*;
    use crate::mesh::Mesh;

    fn one_triangle_field() -> RadianceField {
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        let mesh = Mesh::new(p, None, vec![[0, 1, 2]], Some(vec![2])).unwrap();
        let el = Arc::new(SurfaceElements::new(
            &mesh,
            &ElementOptions {
                max_edge: f32::INFINITY,
                max_splits: 1,
            },
        ));
        RadianceField::new(el, RadianceOptions::default(), 0)
    }

    fn frame(index: u64, pixels: &[(Rgb, f32)]) -> FrameObservations {
        FrameObservations {
            frame_index: index,
            camera_centre: Vec3::Z,
            camera: None,
            observations: pixels
                .iter()
                .map(|&(radiance, cos_o)| Observation {
                    triangle: 0,
                    bary: [0.2, 0.2],
                    radiance,
                    wo: Vec3::Z,
                    cos_o,
                    pixel: [0.0, 0.0],
                })
                .collect(),
            mixed: Vec::new(),
            clipped: Vec::new(),
            counts: Default::default(),
        }
    }

    /// Clipped pixels count per element and object; an object is a clipped emitter from
    /// 16 clipped pixels making up half of its pixels, with their mean value as floor.
    #[test]
    fn clipped_pixels_make_a_clipped_emitter_from_half_of_its_pixels() {
        use crate::estimate::ClippedHit;
        let mut f = one_triangle_field();
        let clipped = |n: usize| -> Vec<ClippedHit> {
            (0..n)
                .map(|i| ClippedHit {
                    triangle: 0,
                    bary: [0.2, 0.2],
                    radiance: Rgb::new(1.0, 1.0, if i % 2 == 0 { 0.8 } else { 1.0 }),
                })
                .collect()
        };
        let mut obs = frame(0, &vec![(Rgb::splat(0.5), 0.9); 20]);
        obs.clipped = clipped(15);
        f.add_frame(&obs);
        let o = f.objects()[&2];
        assert_eq!((o.pixels, o.clipped_pixels), (20, 15));
        assert_eq!(f.clipped_pixels(0), 15);
        // 15 clipped pixels: below the 16 needed.
        assert!(f.clipped_objects().is_empty());
        let mut obs = frame(1, &[]);
        obs.clipped = clipped(6);
        f.add_frame(&obs);
        // 21 of 41 clipped: an emitter, floor the mean clipped value.
        let c = f.clipped_objects();
        let floor = c[&2];
        assert!((floor.z - (11.0 * 0.8 + 10.0) / 21.0).abs() < 1e-6, "{floor:?}");
        assert!((f.objects()[&2].clipped_share() - 21.0 / 41.0).abs() < 1e-12);
    }

    #[test]
    fn unobserved_is_none_and_frames_count_once() {
        let mut f = one_triangle_field();
        assert!(f.mean(0).is_none() && f.diffuse(0).is_none());
        assert!(f.objects()[&2].mean.is_none());
        // Frame 0: 99 pixels at 1.0; frame 1: one pixel at 3.0. Per-frame aggregation
        // gives mean 2, not (99 + 3) / 100.
        let many: Vec<(Rgb, f32)> = vec![(Rgb::ONE, 0.9); 99];
        f.add_frame(&frame(0, &many));
        f.add_frame(&frame(1, &[(Rgb::splat(3.0), 0.9)]));
        let st = f.get(0).unwrap();
        assert_eq!((st.frames, st.pixels), (2, 100));
        assert!((st.mean() - Rgb::splat(2.0)).abs().max_element() < 1e-6);
        assert!((st.variance() - Rgb::splat(2.0)).abs().max_element() < 1e-5);
    }

    #[test]
    fn diffuse_rejects_highlights_and_grazing_views() {
        let mut f = one_triangle_field();
        // 30 frames at about 0.5 with +-2% noise, 4 highlight frames at 5.0, 3 grazing
        // frames at 0.6.
        let mut rng = Pcg32::keyed(9, &[]);
        let mut idx = 0;
        for _ in 0..30 {
            let v = 0.5 * (1.0 + 0.04 * (rng.next_f32() - 0.5));
            f.add_frame(&frame(idx, &[(Rgb::splat(v), 0.8)]));
            idx += 1;
        }
        for _ in 0..4 {
            f.add_frame(&frame(idx, &[(Rgb::splat(5.0), 0.8)]));
            idx += 1;
        }
        for _ in 0..3 {
            f.add_frame(&frame(idx, &[(Rgb::splat(0.6), 0.1)]));
            idx += 1;
        }
        let d = f.diffuse(0).unwrap();
        assert_eq!((d.used, d.rejected, d.grazing_only), (30, 4, false));
        assert!((d.radiance.x - 0.5).abs() < 0.005, "{d:?}");
        assert!(f.mean(0).unwrap().x > 0.9);
    }

    #[test]
    fn reservoir_keeps_at_most_the_cap() {
        let mut f = RadianceField::new(
            one_triangle_field().elements().clone(),
            RadianceOptions {
                max_kept_samples: 8,
                ..Default::default()
            },
            0,
        );
        for i in 0..100 {
            f.add_frame(&frame(i, &[(Rgb::splat(i as f32), 0.9)]));
        }
        let st = f.get(0).unwrap();
        assert_eq!(st.kept_samples().len(), 8);
        assert_eq!(st.frames, 100);
        assert!((st.mean().x - 49.5).abs() < 1e-4);
        // The reservoir is not just the first 8 frames.
        assert!(st.kept_samples().iter().any(|s| s.frame >= 8));
    }
}
