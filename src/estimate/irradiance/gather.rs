//! The sparse gather: the irradiance of elements from their cached hits and the radiance
//! each hit element sends (its observed mean, or a fill), no rays. The cosine samples and
//! the next-event samples are combined by the balance heuristic (module docs of
//! [`super`]).

use std::collections::BTreeMap;

use glam::{DVec2, DVec3, Vec3};
use rayon::prelude::*;

use super::nee::LightSample;
use super::{ElementIrradiance, IrradianceOperator, HIT_COVERED, HIT_MISS};
use crate::color::luminance;
use crate::estimate::element::SurfaceElements;
use crate::estimate::radiance::RadianceField;
use crate::Rgb;

/// The radiance a ray reaching an element's front finds.
#[derive(Clone, Copy)]
pub(super) enum Source {
    /// The element's observed mean radiance.
    Observed(Rgb),
    /// A stand-in for an unobserved element (its object's mean, or a solved radiance).
    Filled(Rgb),
    /// An unobserved element of an emitter, at the emitter's emission ([`super::Fill::Emit`]).
    Emitted(Rgb),
    /// A stand-in for an element of an object no frame saw (solved as a reflector, or with
    /// inferred light): filled like [`Source::Filled`], but a guess that cannot hold light
    /// nobody saw, counted in [`super::ElementIrradiance::guessed_fraction`].
    Guessed(Rgb),
    /// Nothing known: contributes zero.
    Unknown,
}

/// What a gather reads the radiance reaching a hit from.
pub(super) trait Sources: Sync {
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
pub(super) struct LazySources<'a> {
    field: &'a RadianceField,
    object_means: BTreeMap<u32, Option<Rgb>>,
}

impl<'a> LazySources<'a> {
    pub(super) fn new(field: &'a RadianceField) -> Self {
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

impl IrradianceOperator {
    /// Gathers the irradiance of every element from the cached hits against `field` (the
    /// sparse mat-vec; no rays). `None` for elements without samples.
    pub fn gather(&self, field: &RadianceField) -> Vec<Option<ElementIrradiance>> {
        self.gather_sources(&self.sources(field), Gradient::Fit)
    }

    /// The source of every element: observed, filled with its object's mean, or unknown.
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

    /// Element `e`'s uncovered cosine samples (module docs of [`super`], "Covered points"),
    /// and how many of them reached the front of an element of each group
    /// (`group(hit element)`; `None` leaves a hit out), by ascending group. With
    /// cosine-distributed samples, `pi count / samples` is the irradiance a group sends to
    /// `e` per unit of its radiance (the geometry factor of the inference of unseen light,
    /// [`crate::estimate::inferred`]). `(0, [])` for an element without samples.
    pub fn hit_counts(&self, e: u32, group: &dyn Fn(u32) -> Option<u32>) -> (u32, Vec<(u32, u32)>) {
        let Some(h) = self.hits.get(e as usize) else {
            return (0, Vec::new());
        };
        let mut counts: BTreeMap<u32, u32> = BTreeMap::new();
        let mut uncovered = 0u32;
        for &t in h.iter() {
            if t == HIT_COVERED {
                continue;
            }
            uncovered += 1;
            if t == HIT_MISS || t == super::HIT_BACK {
                continue;
            }
            if let Some(k) = group(t) {
                *counts.entry(k).or_default() += 1;
            }
        }
        (uncovered, counts.into_iter().collect())
    }

    /// Per element, the irradiance that object `object` sends it per unit of its radiance
    /// (every element of the object at radiance 1, everything else dark), with the same
    /// estimator as [`Self::gather`], next-event samples towards the object included: the
    /// geometry factor of a light, far less noisy than its cosine hits alone
    /// ([`Self::hit_counts`]) when the light is small; with the variance of that Monte
    /// Carlo estimate. `(0, 0)` for elements without samples.
    pub fn unit_irradiance(&self, object: u32) -> Vec<(f64, f64)> {
        let el = &*self.elements;
        let sources: Vec<Source> = (0..el.len() as u32)
            .map(|e| Source::Observed(if el.object(e) == object { Rgb::ONE } else { Rgb::ZERO }))
            .collect();
        self.gather_sources(&sources, Gradient::Skip)
            .into_iter()
            .map(|g| {
                g.map_or((0.0, 0.0), |g| {
                    let m = g.irradiance.x as f64;
                    let sd = if g.rel_std_error.is_finite() {
                        g.rel_std_error as f64 * m
                    } else {
                        0.0
                    };
                    (m, sd * sd)
                })
            })
            .collect()
    }

    pub(super) fn gather_sources(&self, source: &[Source], gradient: Gradient) -> Vec<Option<ElementIrradiance>> {
        (0..self.hits.len())
            .into_par_iter()
            .map(|e| {
                // Only an observed element's `E` is divided into radiance.
                let gradient = match source.get(e) {
                    Some(Source::Observed(_)) => gradient,
                    _ => Gradient::Skip,
                };
                (!self.hits[e].is_empty()).then(|| self.gather_one(e, source, gradient))
            })
            .collect()
    }

    /// Gathers element `e` (which has cached hits) against `source`: its cosine samples,
    /// and its next-event samples combined with them by the balance heuristic (module docs);
    /// with [`Gradient::Fit`], the gradient of `E` along the element as well (module docs,
    /// "Light that changes along an element").
    pub(super) fn gather_one<S: Sources + ?Sized>(
        &self,
        e: usize,
        source: &S,
        gradient: Gradient,
    ) -> ElementIrradiance {
        let h = &self.hits[e];
        let lt = &*self.lights[e];
        let n = h.len().max(1) as f64;
        let el = &*self.elements;
        let frame = (gradient == Gradient::Fit)
            .then(|| PlaneFrame::of(el, e as u32))
            .flatten();
        let mut moments = frame.map(|_| Moments::default());
        // Covered samples (module docs, "Covered points") count in neither strategy: both
        // estimate the irradiance times the uncovered share of the element, `u`, which the
        // cosine samples estimate and which is divided out.
        let (cosine, [obs, fill, emit, guessed, uncovered]) =
            self.cosine_sums(e, source, frame.as_ref(), moments.as_mut());
        let mut fit = GradientFit::default();
        if let Some(m) = moments.as_ref() {
            fit.add(m, 1.0);
        }
        let uncovered = uncovered as usize;
        let nu = uncovered.max(1) as f64;
        let u = nu / n;
        let pi = std::f64::consts::PI;
        let mean_c = cosine.y1 / nu;
        let var_c = if uncovered > 1 {
            ((cosine.y2 - nu * mean_c * mean_c) / (nu - 1.0)).max(0.0)
        } else {
            0.0
        };
        let mut irradiance = cosine.sum * (pi / nu);
        let mut observed_irradiance = cosine.observed * (pi / nu);
        let mut emitted_irradiance = cosine.emitted * (pi / nu);
        // In units of `E`: the cosine strategy's variance of the mean, then each light's.
        let mut mean_y = mean_c * pi;
        let mut var_y = var_c * pi * pi / nu;
        for (light, samples) in &lt.lights {
            let nl = samples.len() as f64;
            if samples.is_empty() {
                continue;
            }
            let mut moments = frame.map(|_| Moments::default());
            let at = frame.map(|f| {
                move |i: usize| {
                    f.coords(super::nee::light_sample_point(
                        el, self.seed, e as u32, *light, i as u32,
                    ))
                }
            });
            let s = light_sums(
                samples,
                n,
                source,
                at.as_ref().map(|a| a as &dyn Fn(usize) -> DVec2),
                moments.as_mut(),
            );
            let nlu = nl * u;
            if let Some(m) = moments.as_ref() {
                // Each sample's share of `E` is its sum term over `nl u`: in units of `E`
                // over the `m.n` uncovered samples the fit averages.
                fit.add(m, m.n / nlu);
            }
            irradiance += s.sum / nlu;
            observed_irradiance += s.observed / nlu;
            emitted_irradiance += s.emitted / nlu;
            let m = s.y1 / nlu;
            mean_y += m;
            if samples.len() > 1 {
                var_y += ((s.y2 / (u * u) - nl * m * m) / (nl - 1.0)).max(0.0) / nl;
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
            observed_fraction: (obs as f64 / nu) as f32,
            filled_fraction: (fill as f64 / nu) as f32,
            emitted_fill_irradiance: emitted_irradiance.as_vec3(),
            emitted_fill_fraction: (emit as f64 / nu) as f32,
            guessed_fraction: (guessed as f64 / nu) as f32,
            unknown_fraction: if uncovered == 0 {
                1.0
            } else {
                (uncovered.saturating_sub((obs + fill) as usize) as f64 / nu) as f32
            },
            rel_std_error: rse,
            uncovered_fraction: (uncovered as f64 / n) as f32,
            gradient: frame.map_or([Vec3::ZERO; 3], |f| fit.world_gradient(&f)),
            gradient_offset: fit.offset.as_vec3(),
        }
    }

    /// The cosine strategy's sums over element `e`'s cached hits (each `w L`, with `w` the
    /// balance heuristic's weight where the hit is on a light it also has next-event samples
    /// towards, else 1; times `pi / n` they make `E`), and how many hits found observed and
    /// filled sources, of the filled ones how many an emitter's fill and how many a guess
    /// ([`Source::Guessed`]), and how many are not covered ([`HIT_COVERED`]).
    ///
    /// With a plane frame, `moments` takes every uncovered sample's point and its share of
    /// `E` (`pi w L`; zero where the ray found nothing known).
    fn cosine_sums<S: Sources + ?Sized>(
        &self,
        e: usize,
        source: &S,
        frame: Option<&PlaneFrame>,
        mut moments: Option<&mut Moments>,
    ) -> (StrategySums, [u32; 5]) {
        let el = &*self.elements;
        let h = &self.hits[e];
        let shift = frame.map(|_| super::cosine::rotation(self.seed, e as u32));
        let lt = &*self.lights[e];
        let n = h.len().max(1) as f64;
        let pi = std::f64::consts::PI;
        let mut sums = StrategySums::default();
        let (mut obs, mut fill, mut emit, mut guessed) = (0u32, 0u32, 0u32, 0u32);
        let mut uncovered = 0u32;
        let mut next = 0usize;
        for (j, &t) in h.iter().enumerate() {
            uncovered += u32::from(t != HIT_COVERED);
            // The sample's point, for the gradient: every uncovered sample is one, whatever
            // its ray found.
            let d = match (frame, shift.as_ref(), moments.as_deref_mut()) {
                (Some(f), Some(sh), Some(m)) if t != HIT_COVERED => {
                    let d = f.coords(super::cosine::sample_point(el, sh, e as u32, j as u32));
                    m.add_point(d);
                    Some(d)
                }
                _ => None,
            };
            let (l, kind) = match source.source(t) {
                Some(Source::Observed(m)) => {
                    obs += 1;
                    (m, Kind::Observed)
                }
                Some(Source::Filled(m)) => {
                    fill += 1;
                    (m, Kind::Filled)
                }
                Some(Source::Emitted(m)) => {
                    fill += 1;
                    emit += 1;
                    (m, Kind::Emitted)
                }
                Some(Source::Guessed(m)) => {
                    fill += 1;
                    guessed += 1;
                    (m, Kind::Filled)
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
            sums.add(l.as_dvec3() * w, kind);
            if let (Some(d), Some(m)) = (d, moments.as_deref_mut()) {
                m.add_value(d, l.as_dvec3() * (w * pi));
            }
        }
        (sums, [obs, fill, emit, guessed, uncovered])
    }
}

/// Where the radiance of a sample came from, for the partial sums of [`StrategySums`].
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Observed,
    Filled,
    Emitted,
}

/// Running sums of one sampling strategy: of the weighted radiance, of its observed part and
/// its emitter-filled part, and the first two moments of its luminance.
#[derive(Default)]
struct StrategySums {
    sum: DVec3,
    observed: DVec3,
    emitted: DVec3,
    y1: f64,
    y2: f64,
}

impl StrategySums {
    #[inline]
    fn add(&mut self, v: DVec3, kind: Kind) {
        self.sum += v;
        match kind {
            Kind::Observed => self.observed += v,
            Kind::Emitted => self.emitted += v,
            Kind::Filled => {}
        }
        let y = luminance(v.as_vec3()) as f64;
        self.y1 += y;
        self.y2 += y * y;
    }
}

/// The sums of one light's next-event samples `samples`, with `n` cosine samples beside
/// them: per sample `L cos / p_L * w_L`, with `w_L = n_L p_L / (n p_C + n_L p_L)`. With
/// `at` (sample index to its point's plane coordinates), `moments` takes every uncovered
/// sample's point and its sum term.
fn light_sums<S: Sources + ?Sized>(
    samples: &[LightSample],
    n: f64,
    source: &S,
    at: Option<&dyn Fn(usize) -> DVec2>,
    mut moments: Option<&mut Moments>,
) -> StrategySums {
    let pi = std::f64::consts::PI;
    let nl = samples.len() as f64;
    let mut sums = StrategySums::default();
    for (i, smp) in samples.iter().enumerate() {
        let d = match (at, moments.as_deref_mut()) {
            (Some(at), Some(m)) if smp.hit != HIT_COVERED => {
                let d = at(i);
                m.add_point(d);
                Some(d)
            }
            _ => None,
        };
        if smp.hit >= HIT_COVERED {
            continue;
        }
        let (l, kind) = match source.source(smp.hit) {
            Some(Source::Observed(m)) => (m, Kind::Observed),
            Some(Source::Filled(m)) | Some(Source::Guessed(m)) => (m, Kind::Filled),
            Some(Source::Emitted(m)) => (m, Kind::Emitted),
            Some(Source::Unknown) | None => continue,
        };
        let pc = smp.cos as f64 / pi;
        let v = l.as_dvec3() * (smp.cos as f64 * nl / (n * pc + nl * smp.pdf as f64));
        sums.add(v, kind);
        if let (Some(d), Some(m)) = (d, moments.as_deref_mut()) {
            m.add_value(d, v);
        }
    }
    sums
}

/// Whether a gather fits the gradient of `E` along each element (module docs of
/// [`super`], "Light that changes along an element"): only the gathers whose `E` is divided
/// into observed radiance need it, not the radiosity sweeps.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Gradient {
    /// Fit it.
    Fit,
    /// Leave it zero.
    Skip,
}

/// Orthonormal axes of an element's plane about its centroid.
#[derive(Clone, Copy)]
pub(super) struct PlaneFrame {
    centroid: Vec3,
    t: Vec3,
    b: Vec3,
}

impl PlaneFrame {
    /// The frame of element `e`; `None` when it is degenerate.
    fn of(el: &SurfaceElements, e: u32) -> Option<Self> {
        let n = el.normal(e);
        let [a, b, _] = el.corners(e);
        let t = (b - a).normalize_or_zero();
        if n == Vec3::ZERO || t == Vec3::ZERO {
            return None;
        }
        Some(PlaneFrame {
            centroid: el.centroid(e),
            t,
            b: n.cross(t).normalize_or_zero(),
        })
    }

    /// Plane coordinates of point `p` about the centroid.
    #[inline]
    fn coords(&self, p: Vec3) -> DVec2 {
        let d = p - self.centroid;
        DVec2::new(d.dot(self.t) as f64, d.dot(self.b) as f64)
    }
}

/// Sums for the least-squares fit `y = a + g . d` of one strategy's sample values `y`
/// (per channel) on their points' plane coordinates `d`.
#[derive(Default)]
pub(super) struct Moments {
    n: f64,
    d: DVec2,
    /// `sum d d^T`: xx, xy, yy.
    dd: [f64; 3],
    y: DVec3,
    /// Per channel, `sum y^2`.
    yy: DVec3,
    /// Per channel, `sum y d`.
    yd: [DVec2; 3],
}

impl Moments {
    #[inline]
    fn add_point(&mut self, d: DVec2) {
        self.n += 1.0;
        self.d += d;
        self.dd[0] += d.x * d.x;
        self.dd[1] += d.x * d.y;
        self.dd[2] += d.y * d.y;
    }

    #[inline]
    fn add_value(&mut self, d: DVec2, y: DVec3) {
        self.y += y;
        self.yy += y * y;
        for (c, yd) in self.yd.iter_mut().enumerate() {
            *yd += d * y[c];
        }
    }
}

/// Fewest uncovered samples a strategy needs for its gradient to be fitted.
const MIN_GRADIENT_SAMPLES: f64 = 8.0;

/// A fitted gradient is scaled by `1 - GRADIENT_SHRINK / z^2` (at least 0), `z^2` its
/// squared z-score: one whose z-score is under 2 is left out, and a clear one kept nearly
/// whole.
const GRADIENT_SHRINK: f64 = 4.0;

/// The gradient of `E` summed over the strategies, in plane coordinates, and the offset
/// that makes `E + g . d + offset` the linear model of `E` at plane point `d`.
#[derive(Default)]
struct GradientFit {
    g: [DVec2; 3],
    offset: DVec3,
}

impl GradientFit {
    /// Adds one strategy's fit, its values scaled by `scale` into units of `E`.
    fn add(&mut self, m: &Moments, scale: f64) {
        if m.n < MIN_GRADIENT_SAMPLES {
            return;
        }
        let mean = m.d / m.n;
        let cxx = m.dd[0] / m.n - mean.x * mean.x;
        let cxy = m.dd[1] / m.n - mean.x * mean.y;
        let cyy = m.dd[2] / m.n - mean.y * mean.y;
        let det = cxx * cyy - cxy * cxy;
        // The points must spread in both directions (a sliver or a handful of points
        // leaves one direction undetermined).
        let spread = (cxx + cyy) * (cxx + cyy);
        if det.is_nan() || det <= 1e-3 * spread {
            return;
        }
        for c in 0..3 {
            let ybar = m.y[c] / m.n;
            let sx = m.yd[c].x / m.n - ybar * mean.x;
            let sy = m.yd[c].y / m.n - ybar * mean.y;
            let g = DVec2::new(cyy * sx - cxy * sy, cxx * sy - cxy * sx) / det;
            // Shrunk by its significance: with the residual variance `s2` of the fit, the
            // gradient's squared z-score is `n g^T C g / s2`, and a gradient within noise
            // (`z^2` about 2 for a flat light) is mostly left out.
            let var_y = (m.yy[c] / m.n - ybar * ybar).max(0.0);
            let explained = g.x * sx + g.y * sy;
            let s2 = (var_y - explained).max(0.0) * m.n / (m.n - 3.0);
            let z2 = if s2 > 0.0 { m.n * explained / s2 } else { f64::INFINITY };
            let keep = (1.0 - GRADIENT_SHRINK / z2).max(0.0);
            let g = g * (keep * scale);
            if g.is_finite() {
                self.g[c] += g;
                self.offset[c] -= g.dot(mean);
            }
        }
    }

    /// The per-channel gradients in world space.
    fn world_gradient(&self, f: &PlaneFrame) -> [Vec3; 3] {
        self.g.map(|g| f.t * g.x as f32 + f.b * g.y as f32)
    }
}
