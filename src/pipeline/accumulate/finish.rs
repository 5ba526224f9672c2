//! The finish phase: what accumulate does when a stream ends, before its final hand-over.
//!
//! The per-frame budget defers work (the initial samples of elements seen late, top-ups of
//! glossy objects, radiosity rays of unobserved elements, refinement). Offline, or with no
//! time bound, all of it is done ([`Accumulator::complete`]: the result does not depend on
//! timing). In real time the finish is a sequence of steps, each casting at most
//! [`FINISH_STEP_RAYS`], in the order of what lowers the published uncertainty most:
//!
//! 1. initial samples of observed elements that have none: without them an element has no
//!    irradiance, hence no albedo at all;
//! 2. the BRDF offers the per-frame shares could not afford (a keyed sample of at most
//!    [`DEFERRED_OFFERS_PER_OBJECT`] per object, kept as the frames came), the objects with
//!    the fewest observations first: on a short walk the shares leave most objects' fits
//!    too few observations to tell a weak lobe from noise;
//! 3. BRDF top-ups of the objects found glossy, the least topped-up first: their lobes
//!    decide their albedo correction and whether they stay glossy;
//! 4. radiosity rays of unobserved elements (their light lights the observed ones);
//! 5. refinement of the irradiance where its relative error is largest
//!    ([`crate::estimate::IrradianceOperator::refine`]), until the target or the cache's
//!    bound.
//!
//! It stops at the first step boundary past its deadline: the budget
//! ([`PipelineOptions::finish`]) from the last frame's arrival, less the time the final
//! snapshot will take to solve and publish, predicted before every step: the last
//! snapshot's solve CPU time (on its one-thread pool) per cached irradiance sample, times
//! the samples cached now, spread over the pipeline's pool at an efficiency of `(t+1)/2t`
//! for `t` threads, plus the last publication, times 1.25. The steps done are recorded
//! ([`crate::pipeline::budget::RunDecisions::finish`]); a replay of the record does as many.

use std::time::{Duration, Instant};

use super::super::stages::Shared;
use super::Accumulator;
use crate::estimate::brdf_fit::SpecularObservation;
#[cfg(doc)]
use crate::pipeline::PipelineOptions;
use crate::rng::Pcg32;
use crate::snapshot::FinishSummary;

/// Rays a finish step casts at most: tens of milliseconds on 2 cores, so that the deadline
/// is overrun by at most one step.
pub(in crate::pipeline) const FINISH_STEP_RAYS: u64 = 32_768;

/// BRDF offers kept per object at most for the finish (a uniform keyed sample of those the
/// per-frame shares could not afford): about a second of 2 cores for a room's objects.
pub(in crate::pipeline) const DEFERRED_OFFERS_PER_OBJECT: usize = 256;

/// An object's BRDF offers that the per-frame shares could not afford: a keyed reservoir
/// sample of at most [`DEFERRED_OFFERS_PER_OBJECT`], in stream order, deterministic.
#[derive(Clone, Debug, Default)]
pub(in crate::pipeline) struct DeferredOffers {
    seen: u64,
    kept: Vec<SpecularObservation>,
}

impl DeferredOffers {
    /// Adds a frame's unafforded offers of `object`.
    pub(in crate::pipeline) fn add(&mut self, offers: Vec<SpecularObservation>, seed: u64, object: u32) {
        for o in offers {
            let i = self.seen;
            self.seen += 1;
            if self.kept.len() < DEFERRED_OFFERS_PER_OBJECT {
                self.kept.push(o);
            } else {
                let j = (Pcg32::keyed(seed, &[0xDEF0, object as u64, i]).next_f64() * (i + 1) as f64) as usize;
                if j < DEFERRED_OFFERS_PER_OBJECT {
                    self.kept[j] = o;
                }
            }
        }
    }
}

/// Margin on the last snapshot's solve and publish times kept back from the finish budget.
const RESERVE_MARGIN: f64 = 1.25;

/// Where a time-bounded finish is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    Initial,
    Offers,
    Brdf,
    Unobserved,
    Refine,
    Done,
}

/// How much a finish may do.
pub(in crate::pipeline) enum FinishBound {
    /// Everything (offline, or no time bound).
    Complete,
    /// Steps until the deadline.
    Until(Deadline),
    /// Exactly these many steps (a recorded run's).
    Steps(u64),
}

/// A time-bounded finish's deadline: the final snapshot on disk by `end`, its solve
/// predicted before every step from the last solve's cost per cached irradiance sample (the
/// solve's gathers grow with them, and the finish adds them; a solve still running when the
/// stream ended reports its cost as it ends).
#[derive(Clone, Copy, Debug)]
pub(in crate::pipeline) struct Deadline {
    /// The last frame's arrival plus the budget.
    end: Instant,
    /// The budget.
    budget: Duration,
    /// Threads of the pool the final state is solved on.
    threads: usize,
}

impl Deadline {
    /// Time to keep back for the final snapshot of a state holding `samples` cached
    /// irradiance samples: the last solve's CPU time per sample (on its one-thread pool)
    /// spread over `threads` at an efficiency of `(t+1)/2t`, plus the last publication,
    /// times 1.25; half the budget while no solve has ended.
    fn reserve(&self, samples: u64, shared: &Shared) -> Duration {
        let (solve, solved_samples, publish) = shared.last_solve_and_publish();
        if solved_samples == 0 {
            return self.budget / 2;
        }
        let alone = solve.as_secs_f64() * 2.0 / (self.threads.max(1) as f64 + 1.0);
        let per_sample = alone / solved_samples as f64;
        Duration::from_secs_f64(RESERVE_MARGIN * (per_sample * samples as f64 + publish.as_secs_f64()))
    }
}

/// A finish as the run's metrics report it.
#[derive(Clone, Debug, Default)]
pub(in crate::pipeline) struct FinishRecord {
    /// What it spent.
    pub(in crate::pipeline) summary: FinishSummary,
    /// Its time budget, when it had one.
    pub(in crate::pipeline) budget: Option<Duration>,
    /// Time kept back for the final snapshot's solve and publication when it stopped.
    pub(in crate::pipeline) reserve: Duration,
    /// Time it worked.
    pub(in crate::pipeline) work: Duration,
    /// Whether it was bounded (by time, or by a record's steps), so that its steps go into
    /// the run's decisions.
    pub(in crate::pipeline) bounded: bool,
}

impl Accumulator<'_> {
    /// The bound of the finish starting now (the `k`-th of the run), and its time budget.
    pub(super) fn finish_bound(&self, k: usize, threads: usize) -> (FinishBound, Option<Duration>) {
        if let Some(d) = &self.opts.decisions {
            return match d.finish.get(k) {
                Some(&n) => (FinishBound::Steps(n), None),
                None => (FinishBound::Complete, None),
            };
        }
        match self.opts.finish.filter(|_| self.opts.realtime) {
            None => (FinishBound::Complete, None),
            Some(budget) => {
                let start = self.last_arrival.unwrap_or_else(Instant::now);
                let deadline = Deadline {
                    end: start + budget,
                    budget,
                    threads,
                };
                (FinishBound::Until(deadline), Some(budget))
            }
        }
    }

    /// The finish phase (module docs): returns what it spent and, bounded by time, the
    /// time it kept back for the final snapshot when it stopped.
    pub(super) fn finish(&mut self, bound: FinishBound, shared: &Shared) -> (FinishSummary, Duration) {
        let mut s = FinishSummary::default();
        let mut reserve = Duration::ZERO;
        let field_pending = |acc: &Self| acc.est.irradiance.elements_awaiting_initial_samples(&acc.est.field);
        match bound {
            FinishBound::Complete => {
                let (initial, unobserved) = self.complete_irradiance();
                s.initial_rays = initial;
                s.unobserved_rays = unobserved;
                // Deferred offers (real time only: offline shares defer none).
                while self.finish_step(Stage::Offers, &mut s) == Stage::Offers {}
                self.stats.brdf_rays += s.brdf_rays;
                s.brdf_rays += self.complete_brdf();
                s.complete = true;
            }
            FinishBound::Until(_) | FinishBound::Steps(_) => {
                self.choose_glossy_for_finish();
                let mut stage = Stage::Initial;
                loop {
                    let samples = self.est.irradiance.cached_samples();
                    let more = match &bound {
                        FinishBound::Until(d) => {
                            reserve = d.reserve(samples, shared);
                            Instant::now() + reserve < d.end
                        }
                        FinishBound::Steps(n) => s.steps < *n,
                        FinishBound::Complete => unreachable!("matched above"),
                    };
                    if stage == Stage::Done || !more {
                        break;
                    }
                    stage = self.finish_step(stage, &mut s);
                    s.steps += 1;
                }
                s.complete = stage == Stage::Done;
                self.stats.irradiance_rays += s.initial_rays + s.unobserved_rays + s.refine_rays;
                self.stats.brdf_rays += s.brdf_rays;
            }
        }
        s.elements_pending = field_pending(self);
        s.offers_pending = self.deferred.values().map(|d| d.kept.len() as u64).sum();
        s.glossy_pending = self.glossy_wanting_top_up().count() as u64;
        (s, reserve)
    }

    /// The fits of the objects found glossy (not frozen) that can take more top-ups.
    fn glossy_wanting_top_up(&self) -> impl Iterator<Item = (u32, &crate::estimate::brdf_fit::ObjectBrdfFit)> {
        let (glossy, frozen) = (&self.glossy, &self.stats.frozen);
        self.est
            .fits
            .iter()
            .filter(move |(id, fit)| glossy.contains(id) && !frozen.contains_key(id) && fit.wants_top_up())
            .map(|(id, fit)| (*id, fit))
    }

    /// One step of `stage`; returns the stage of the next step (the next stage when this
    /// one has nothing left).
    fn finish_step(&mut self, stage: Stage, s: &mut FinishSummary) -> Stage {
        use rayon::prelude::*;
        let (caster, field) = (self.caster, &self.est.field);
        match stage {
            Stage::Initial => {
                let (rays, pending) = self
                    .est
                    .irradiance
                    .add_new_elements_within(caster, field, FINISH_STEP_RAYS);
                s.initial_rays += rays;
                if pending && rays > 0 {
                    Stage::Initial
                } else {
                    Stage::Offers
                }
            }
            Stage::Offers => {
                let frozen = &self.stats.frozen;
                self.deferred
                    .retain(|id, d| !d.kept.is_empty() && !frozen.contains_key(id));
                let kept = |id: &u32| self.est.fits.iter().find(|f| f.0 == *id).map_or(0, |f| f.1.kept());
                let mut order: Vec<(usize, u32)> = self.deferred.keys().map(|id| (kept(id), *id)).collect();
                if order.is_empty() {
                    return Stage::Brdf;
                }
                // The objects with the fewest observations first, as many as the pool has
                // threads, each its share of the step in offers.
                order.sort_unstable();
                order.truncate(rayon::current_num_threads().max(1));
                let share = FINISH_STEP_RAYS / order.len() as u64;
                let mut chunks = std::collections::BTreeMap::new();
                for &(_, id) in &order {
                    let per = self
                        .est
                        .fits
                        .iter()
                        .find(|f| f.0 == id)
                        .map_or(1, |f| f.1.rays_per_observation().max(1));
                    let d = self.deferred.get_mut(&id).expect("listed");
                    let n = ((share / per) as usize).clamp(1, d.kept.len());
                    let at = d.kept.len() - n;
                    chunks.insert(id, d.kept.split_off(at));
                }
                let (el, mesh) = (&*self.elements, &*self.mesh);
                let element_of = |h: &crate::raycast::Hit| el.element_of(h.triangle, h.b1, h.b2);
                let normal_of = |h: &crate::raycast::Hit| {
                    let t = h.triangle as usize;
                    (mesh.shading_normal(t, h.b1, h.b2), mesh.face_normal(t))
                };
                let rays: u64 = self
                    .est
                    .fits
                    .par_iter_mut()
                    .filter_map(|(id, fit)| Some((chunks.get(id)?, fit)))
                    .map(|(offers, fit)| {
                        offers
                            .iter()
                            .map(|o| fit.offer(o, caster, &element_of, &normal_of))
                            .sum::<u64>()
                    })
                    .sum();
                s.offers += chunks.values().map(|c| c.len() as u64).sum::<u64>();
                s.brdf_rays += rays;
                Stage::Offers
            }
            Stage::Brdf => {
                let el = &*self.elements;
                let element_of = |h: &crate::raycast::Hit| el.element_of(h.triangle, h.b1, h.b2);
                let mut wanting: Vec<(f32, u32)> = self
                    .glossy_wanting_top_up()
                    .map(|(id, fit)| (fit.top_up_progress(), id))
                    .collect();
                if wanting.is_empty() {
                    return Stage::Unobserved;
                }
                // The least topped-up first, as many as the pool has threads.
                wanting.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                wanting.truncate(rayon::current_num_threads().max(1));
                let share = FINISH_STEP_RAYS / wanting.len() as u64;
                let chosen: Vec<u32> = wanting.iter().map(|w| w.1).collect();
                let rays: u64 = self
                    .est
                    .fits
                    .par_iter_mut()
                    .filter(|(id, _)| chosen.contains(id))
                    .map(|(_, fit)| fit.top_up(share.max(fit.rays_per_top_up()), caster, &element_of))
                    .sum();
                s.brdf_rays += rays;
                if rays > 0 {
                    Stage::Brdf
                } else {
                    Stage::Unobserved
                }
            }
            Stage::Unobserved => {
                let samples = self.opts.unobserved_samples;
                let rays = if samples > 0 {
                    self.est
                        .irradiance
                        .add_unobserved_elements_within(caster, field, samples, FINISH_STEP_RAYS)
                } else {
                    0
                };
                s.unobserved_rays += rays;
                if rays > 0 {
                    Stage::Unobserved
                } else {
                    Stage::Refine
                }
            }
            Stage::Refine => {
                let rays = self.est.irradiance.refine(caster, field, FINISH_STEP_RAYS);
                s.refine_rays += rays;
                if rays > 0 {
                    Stage::Refine
                } else {
                    Stage::Done
                }
            }
            Stage::Done => Stage::Done,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reserve_grows_with_the_samples_and_shrinks_with_threads() {
        let shared = Shared::new();
        let d = Deadline {
            end: Instant::now(),
            budget: Duration::from_secs(2),
            threads: 2,
        };
        // No solve has ended: half the budget.
        assert_eq!(d.reserve(1_000, &shared), Duration::from_secs(1));
        shared.set_solve_time(Duration::from_millis(600), 1_000);
        shared.set_publish_time(Duration::from_millis(40));
        // 600 ms for 1000 samples on one thread: 2000 samples on two threads at 3/4
        // efficiency take 800 ms, plus 40 ms publication, times 1.25.
        let r = d.reserve(2_000, &shared).as_secs_f64();
        assert!((r - 1.25 * 0.84).abs() < 1e-9, "{r}");
        let one = Deadline { threads: 1, ..d };
        assert!(one.reserve(2_000, &shared) > d.reserve(2_000, &shared));
    }

    #[test]
    fn deferred_offers_are_a_bounded_keyed_sample() {
        let o = SpecularObservation {
            element: 0,
            position: glam::Vec3::ZERO,
            normal: glam::Vec3::Z,
            geometric_normal: glam::Vec3::Z,
            wo: glam::Vec3::Z,
            radiance: crate::Rgb::ONE,
            footprint: None,
        };
        let offers = |n: u32| {
            (0..n)
                .map(|e| SpecularObservation { element: e, ..o })
                .collect::<Vec<_>>()
        };
        let mut a = DeferredOffers::default();
        a.add(offers(100), 7, 3);
        assert_eq!(a.kept.len(), 100);
        for _ in 0..10 {
            a.add(offers(100), 7, 3);
        }
        assert_eq!((a.seen, a.kept.len()), (1100, DEFERRED_OFFERS_PER_OBJECT));
        let mut b = DeferredOffers::default();
        for _ in 0..11 {
            b.add(offers(100), 7, 3);
        }
        let elements = |d: &DeferredOffers| d.kept.iter().map(|k| k.element).collect::<Vec<_>>();
        assert_eq!(elements(&a), elements(&b), "the same stream keeps the same sample");
        let mut c = DeferredOffers::default();
        for _ in 0..11 {
            c.add(offers(100), 8, 3);
        }
        assert_ne!(elements(&a), elements(&c), "another seed keeps another sample");
    }
}
