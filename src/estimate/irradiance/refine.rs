//! Taking in newly observed elements (their initial cosine and next-event samples) and
//! variance-driven refinement (module docs of [`super`], "Sampling and refinement").

use std::collections::BTreeMap;
use std::sync::Arc;

use rayon::prelude::*;

use super::gather::{Gradient, LazySources};
#[cfg(doc)]
use super::IrradianceOptions;
use super::{ElementIrradiance, IrradianceOperator};
use crate::estimate::radiance::RadianceField;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;

/// Observed elements per object whose gathered irradiance steers [`IrradianceOperator::refine`]
/// (pooled variance, light detection): a keyed subset, new at every call.
const REFINE_POOL_ELEMENTS: usize = 64;

/// Registered elements [`IrradianceOperator::refine`] weighs the needs of per call: a window
/// that rotates over them, so that a call's cost does not grow with the observed surface
/// (scenes with fewer observed elements are weighed whole at every call).
const REFINE_WINDOW: usize = 32_768;

impl IrradianceOperator {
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

    /// Like [`Self::add_new_elements`], within a budget: the new elements in the order the
    /// field first saw them ([`RadianceField::first_seen`], read from where the last call
    /// stopped: no scan of every element) while their initial samples fit in `max_rays`.
    /// Returns the rays cast and whether new elements are left for a later call. Deterministic: the same field and budget give the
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

    /// Observed elements still without their initial samples: those the field has seen
    /// that [`Self::add_new_elements_within`] has not taken in yet (a budget deferred them).
    pub fn elements_awaiting_initial_samples(&self, field: &RadianceField) -> u64 {
        let k = self.opts.initial_samples;
        let seen = field.first_seen();
        seen.get(self.new_done..)
            .unwrap_or(&[])
            .iter()
            .filter(|&&e| (self.hits[e as usize].len() as u32) < k)
            .count() as u64
    }

    /// Adds up to `extra_samples` samples (rays) where the irradiance of observed elements
    /// is most uncertain (their `E` makes the albedo; unobserved elements keep the rays they
    /// were given), after giving newly observed elements their initial samples (not counted
    /// in `extra_samples`) and, from `extra_samples` first, the next-event samples of elements
    /// seen before a light was detected (lights detected anew from the current field). With `v`
    /// the relative variance per sample pooled over the observed elements of an element's
    /// object (the mean of `r^2 n` over a keyed subset of at most 64 of them, new at every
    /// call, `r` the relative standard error of `E` with `n` samples), element `e` with `n_e`
    /// samples needs `v / t^2 - n_e` more to reach the target `t` (capped by
    /// [`IrradianceOptions::max_samples`]); when the needs exceed the budget, each gets its
    /// share in proportion. The needs are weighed over a window of at most
    /// `REFINE_WINDOW` (32 768) of the observed elements that rotates from call to call, and
    /// lights detected late are topped up from a cursor, so that no part of a call grows with
    /// the observed surface; refinement stops at [`IrradianceOptions::max_cached_samples`].
    /// Pooling keeps each element's own samples out of the decision (self-decided stopping
    /// biases `E` low). Returns the rays cast.
    pub fn refine(&mut self, caster: &RayCaster, field: &RadianceField, mut extra_samples: u64) -> u64 {
        let mut rays = self.add_new_elements_within(caster, field, u64::MAX).0;
        let sample = self.gather_pool_subset(field);
        if self.opts.light_samples > 0 {
            // Lights detected from the current field; elements seen before a light was
            // detected get their next-event samples first, from `extra_samples`.
            self.detect_lights(field, &sample);
            let nee = self.add_light_samples_within(caster, field, None, extra_samples);
            rays += nee;
            extra_samples -= nee;
        }
        let t = self.opts.target_rel_error.max(1e-6) as f64;
        let pool = self.pooled_relative_variance(&sample);
        let need = self.window_needs(&pool, t);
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

    /// The gathered irradiance of a keyed subset of each object's observed elements (at most
    /// `REFINE_POOL_ELEMENTS`, new at every call): the statistics that steer refinement and
    /// light detection, from a sample whose size does not grow with the surface observed.
    fn gather_pool_subset(&mut self, field: &RadianceField) -> Vec<(u32, ElementIrradiance)> {
        self.refinements += 1;
        let observed = self.by_object.clone();
        let seed = self.seed;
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
        subset
            .par_iter()
            .map(|&e| (e, self.gather_one(e as usize, &sources, Gradient::Skip)))
            .collect()
    }

    /// Per object, the sum of `r^2 n` over the elements of `sample` and their count: the
    /// relative variance per sample pooled over the object. An element's own estimate must
    /// not decide its own sampling, or the elements whose samples happened to miss a bright
    /// emitter (low E, low variance) stop early and keep their low E, biasing the albedo up
    /// (on the sample room, 2.0 % mean albedo error with per-element decisions against 1.0 %
    /// with uniform refinement).
    fn pooled_relative_variance(&self, sample: &[(u32, ElementIrradiance)]) -> BTreeMap<u32, (f64, f64)> {
        let el = &*self.elements;
        let mut pool: BTreeMap<u32, (f64, f64)> = BTreeMap::new();
        for (e, g) in sample {
            let (n, r) = (g.samples as f64, g.rel_std_error as f64);
            if r.is_finite() {
                let p = pool.entry(el.object(*e)).or_default();
                p.0 += r * r * n;
                p.1 += 1.0;
            }
        }
        pool
    }

    /// The samples each element of the next window of registered elements (all of them
    /// when they fit in `REFINE_WINDOW`) needs to reach the relative error `t`, from its
    /// object's pooled variance; elements that need less than one are left out. Advances
    /// the window.
    fn window_needs(&mut self, pool: &BTreeMap<u32, (f64, f64)>, t: f64) -> Vec<(u32, f64)> {
        let el = &*self.elements;
        let reg = &self.registered;
        let w = REFINE_WINDOW.min(reg.len());
        let start = if reg.len() > w {
            self.refine_cursor % reg.len()
        } else {
            0
        };
        self.refine_cursor = (start + w) % reg.len().max(1);
        (start..start + w)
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
            .collect()
    }
}
