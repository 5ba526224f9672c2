//! The sparse gather: the irradiance of elements from their cached hits and the radiance
//! each hit element sends (its observed mean, or a fill), no rays. The cosine samples and
//! the next-event samples are combined by the balance heuristic (module docs of
//! [`super`]).

use std::collections::BTreeMap;

use glam::DVec3;
use rayon::prelude::*;

use super::nee::LightSample;
use super::{ElementIrradiance, IrradianceOperator, HIT_COVERED, HIT_MISS};
use crate::color::luminance;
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
        self.gather_sources(&self.sources(field))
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
        self.gather_sources(&sources)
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

    pub(super) fn gather_sources(&self, source: &[Source]) -> Vec<Option<ElementIrradiance>> {
        (0..self.hits.len())
            .into_par_iter()
            .map(|e| (!self.hits[e].is_empty()).then(|| self.gather_one(e, source)))
            .collect()
    }

    /// Gathers element `e` (which has cached hits) against `source`: its cosine samples,
    /// and its next-event samples combined with them by the balance heuristic (module docs).
    pub(super) fn gather_one<S: Sources + ?Sized>(&self, e: usize, source: &S) -> ElementIrradiance {
        let h = &self.hits[e];
        let lt = &*self.lights[e];
        let n = h.len().max(1) as f64;
        // Covered samples (module docs, "Covered points") count in neither strategy: both
        // estimate the irradiance times the uncovered share of the element, `u`, which the
        // cosine samples estimate and which is divided out.
        let (cosine, [obs, fill, emit, guessed, uncovered]) = self.cosine_sums(e, source);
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
        for (_, samples) in &lt.lights {
            let nl = samples.len() as f64;
            if samples.is_empty() {
                continue;
            }
            let s = light_sums(samples, n, source);
            let nlu = nl * u;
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
        }
    }

    /// The cosine strategy's sums over element `e`'s cached hits (each `w L`, with `w` the
    /// balance heuristic's weight where the hit is on a light it also has next-event samples
    /// towards, else 1; times `pi / n` they make `E`), and how many hits found observed and
    /// filled sources, of the filled ones how many an emitter's fill and how many a guess
    /// ([`Source::Guessed`]), and how many are not covered ([`HIT_COVERED`]).
    fn cosine_sums<S: Sources + ?Sized>(&self, e: usize, source: &S) -> (StrategySums, [u32; 5]) {
        let el = &*self.elements;
        let h = &self.hits[e];
        let lt = &*self.lights[e];
        let n = h.len().max(1) as f64;
        let pi = std::f64::consts::PI;
        let mut sums = StrategySums::default();
        let (mut obs, mut fill, mut emit, mut guessed) = (0u32, 0u32, 0u32, 0u32);
        let mut uncovered = 0u32;
        let mut next = 0usize;
        for (j, &t) in h.iter().enumerate() {
            uncovered += u32::from(t != HIT_COVERED);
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
/// them: per sample `L cos / p_L * w_L`, with `w_L = n_L p_L / (n p_C + n_L p_L)`.
fn light_sums<S: Sources + ?Sized>(samples: &[LightSample], n: f64, source: &S) -> StrategySums {
    let pi = std::f64::consts::PI;
    let nl = samples.len() as f64;
    let mut sums = StrategySums::default();
    for smp in samples {
        if smp.hit == HIT_MISS {
            continue;
        }
        let (l, kind) = match source.source(smp.hit) {
            Some(Source::Observed(m)) => (m, Kind::Observed),
            Some(Source::Filled(m)) | Some(Source::Guessed(m)) => (m, Kind::Filled),
            Some(Source::Emitted(m)) => (m, Kind::Emitted),
            Some(Source::Unknown) | None => continue,
        };
        let pc = smp.cos as f64 / pi;
        sums.add(
            l.as_dvec3() * (smp.cos as f64 * nl / (n * pc + nl * smp.pdf as f64)),
            kind,
        );
    }
    sums
}
