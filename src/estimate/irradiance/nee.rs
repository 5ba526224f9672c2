//! Next-event estimation: which objects are lights, and the samples of observed elements
//! towards them (a point uniform on the element, a point uniform in area on the light, one
//! shadow ray), cached like the cosine hits (module docs of [`super`], "Variance from small
//! bright emitters").

use std::collections::BTreeMap;
use std::sync::Arc;

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::cosine::{covered, sample_ray};
use super::{ElementIrradiance, IrradianceOperator, HIT_COVERED, HIT_MISS};
use crate::estimate::element::SurfaceElements;
use crate::estimate::radiance::RadianceField;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;

/// One next-event sample of an element towards a light object.
#[derive(Clone, Copy, Debug)]
pub(super) struct LightSample {
    /// The element of the light reached (visible front), [`HIT_MISS`] (occluded, its back
    /// side, below the element's horizon) or [`HIT_COVERED`] (from a covered point): the
    /// last two contribute zero and count in the sample count; covered points are divided
    /// out with the cosine samples' uncovered share (module docs of [`super`], "Covered
    /// points"), and left out of the gradient.
    pub(super) hit: u32,
    /// `n . w` at the element.
    pub(super) cos: f32,
    /// Solid-angle density of the light strategy in that direction, `d^2 / (cos_y A_light)`.
    pub(super) pdf: f32,
}

/// An element's next-event samples (per light object, sorted by object id) and its cosine
/// samples that reached the front of one of those lights, `(sample index, n . w, light
/// density)` sorted by sample index: what the balance heuristic needs.
#[derive(Clone, Debug, Default)]
pub(super) struct ElementLights {
    pub(super) lights: Vec<(u32, Vec<LightSample>)>,
    pub(super) cos_hits: Vec<(u32, f32, f32)>,
}

impl ElementLights {
    /// Next-event samples cast towards light object `object`.
    pub(super) fn samples_towards(&self, object: u32) -> usize {
        self.lights
            .binary_search_by_key(&object, |l| l.0)
            .map_or(0, |i| self.lights[i].1.len())
    }

    /// Records which of element `e`'s cosine samples `hits` (sample indices from `first`)
    /// reached the front of a light: `area_of(object)` is the light's total area, `None` for
    /// an object not sampled as a light.
    pub(super) fn record_cos_hits(
        &mut self,
        el: &SurfaceElements,
        seed: u64,
        e: u32,
        first: u32,
        hits: &[u32],
        area_of: impl Fn(u32) -> Option<f64>,
    ) {
        for (j, &t) in hits.iter().enumerate() {
            if t >= HIT_COVERED {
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
pub(super) struct LightGeometry {
    elements: Vec<u32>,
    cdf: Vec<f64>,
    pub(super) area: f64,
}

/// Lit elements whose samples found observed radiance in at least this fraction of their
/// directions take part in light detection at [`super::IrradianceOptions::light_min_apparent_albedo`].
const LIGHT_MIN_CONFIDENCE: f32 = 0.5;

/// Lit elements below [`LIGHT_MIN_CONFIDENCE`] whose samples found *known* radiance
/// ([`ElementIrradiance::known_fraction`]) in at least this fraction take part
/// too, in a test of their own at [`LIGHT_FILLED_RATIO`] times the threshold. A ceiling
/// panel's samples reach mostly the floor's unseen part when the walk saw the floor from
/// above at a slant (0.25-0.35 observed and 0.6 filled on zoo z03); left out of detection it
/// gets no next-event samples, and a vertical face a few metres away finds it with one of
/// its 128 cosine samples or none (its irradiance 0.35 or 0.95 where the truth is 0.6).
const LIGHT_MIN_KNOWN_FRACTION: f64 = 0.5;

/// How far above the threshold the elements that pass only by their filled light must put
/// their object: filled light is a guess (a seen object's mean stands in for its unseen
/// part), so a surface lit mostly by fills can read several times its albedo; a lamp or a
/// panel reads tens (z03's panel 88).
const LIGHT_FILLED_RATIO: f64 = 4.0;

impl IrradianceOperator {
    /// Detects the lights from `gathered` (module docs) and makes them the active ones.
    pub(super) fn detect_lights(&mut self, field: &RadianceField, gathered: &[(u32, ElementIrradiance)]) {
        let el = &*self.elements;
        // Per object, the area-weighted sums of L and E over its confidently lit elements
        // and over those lit mostly by filled light.
        let mut acc: BTreeMap<u32, [(DVec3, DVec3); 2]> = BTreeMap::new();
        for &(e, ref g) in gathered {
            let Some(l) = field.mean(e) else {
                continue;
            };
            let set = if g.observed_fraction >= LIGHT_MIN_CONFIDENCE {
                0
            } else if g.known_fraction() >= LIGHT_MIN_KNOWN_FRACTION {
                1
            } else {
                continue;
            };
            let a = el.area(e) as f64;
            let s = &mut acc.entry(el.object(e)).or_default()[set];
            s.0 += l.as_dvec3() * a;
            s.1 += g.irradiance.as_dvec3() * a;
        }
        let t = self.opts.light_min_apparent_albedo as f64;
        let pi = std::f64::consts::PI;
        let bright =
            |(l, e): &(DVec3, DVec3), t: f64| (0..3).any(|c| l[c] > 0.0 && (e[c] <= 0.0 || pi * l[c] / e[c] > t));
        // Objects whose pixels clipped are lights whatever their few unclipped pixels say.
        let clipped = field.clipped_objects();
        self.active_lights = acc
            .into_iter()
            .filter(|(_, [lit, filled])| bright(lit, t) || bright(filled, t * LIGHT_FILLED_RATIO))
            .map(|(id, _)| id)
            .chain(clipped.into_keys())
            .collect();
        self.active_lights.sort_unstable();
        self.active_lights.dedup();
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
    /// An element samples every light but its own object: an object taken for a light
    /// still needs the others' light (the light test reads its irradiance, and a surface
    /// whose irradiance lacks a small bright lamp's light looks like a light itself).
    /// Returns the rays cast.
    pub(super) fn add_light_samples_within(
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
            let own = el.object(e);
            let mut want = Vec::new();
            for &l in &self.active_lights {
                if l == own {
                    continue;
                }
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
        let seed = self.seed;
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

/// The random numbers of next-event sample `i` of element `e` towards light object
/// `light`: the first two place its point on the element.
fn light_sample_rng(seed: u64, e: u32, light: u32, i: u32) -> Pcg32 {
    Pcg32::keyed(seed, &[0x4E45_u64, e as u64, light as u64, i as u64])
}

/// The point on element `e` of next-event sample `i` towards light object `light`.
pub(super) fn light_sample_point(el: &SurfaceElements, seed: u64, e: u32, light: u32, i: u32) -> Vec3 {
    let mut rng = light_sample_rng(seed, e, light, i);
    el.sample_point(e, rng.next_f32(), rng.next_f32())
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
    let mut rng = light_sample_rng(seed, e, light, i);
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
        Some(h) if covered(caster, x, n, w, h.t) => LightSample {
            hit: HIT_COVERED,
            ..zero
        },
        Some(h) if h.t >= dist - slack && pdf.is_finite() => LightSample { hit: target, cos, pdf },
        _ => zero,
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{area_mean, inward_sphere, observed};
    use super::super::IrradianceOptions;
    use super::*;
    use crate::Rgb;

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
                0,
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

    /// Two lights in the sphere: the top cap (object 1) at 50 and the bottom cap (object 3)
    /// at 40, the band between at 0.1 (both caps send more than 1.2 times what they receive
    /// in this closed sphere, the light test's threshold here). An element of a light samples the other light and not
    /// its own object (a surface taken for a light still receives the lamp's light: without
    /// those samples its irradiance would come from its cosine samples alone); the band
    /// samples both. The irradiance of the bottom cap is unbiased against the analytic
    /// enclosure value `pi sum_k L_k a_k` (mean within 1 %).
    #[test]
    fn an_element_of_a_light_samples_the_other_lights() {
        let (_mesh, caster, el) = inward_sphere();
        let radiance = |o: u32| match o {
            1 => 50.0,
            3 => 40.0,
            _ => 0.1,
        };
        let seen: Vec<(u32, Rgb)> = (0..el.len() as u32)
            .map(|e| (e, Rgb::splat(radiance(el.object(e)))))
            .collect();
        let field = observed(&el, &seen);
        let expect: f64 = std::f64::consts::PI * area_mean(&el, |_| true, |e| radiance(el.object(e)) as f64);
        let mut op = IrradianceOperator::new(
            el.clone(),
            IrradianceOptions {
                initial_samples: 32,
                light_samples: 16,
                light_min_apparent_albedo: 1.2,
                ..Default::default()
            },
            0,
        );
        op.add_new_elements(&caster, &field);
        assert_eq!(op.lights(), &[1, 3]);
        for e in 0..el.len() as u32 {
            let o = el.object(e);
            for l in [1u32, 3] {
                let want = if l == o { 0 } else { 16 };
                assert_eq!(
                    op.light_samples(e, l),
                    want,
                    "element {e} of object {o} towards light {l}"
                );
            }
        }
        let g = op.gather(&field);
        let errs: Vec<f64> = (0..el.len() as u32)
            .filter(|&e| el.object(e) == 3)
            .map(|e| g[e as usize].unwrap().irradiance.x as f64 / expect - 1.0)
            .collect();
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        assert!(mean.abs() < 0.01, "bottom cap's irradiance: mean relative error {mean}");
    }
}
