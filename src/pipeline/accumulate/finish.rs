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
//! 2. BRDF top-ups of the objects found glossy, all of them in parallel each step, the least
//!    topped-up first when there are more than the pool's threads: their lobes decide
//!    their albedo correction and whether they stay glossy;
//! 3. radiosity rays of unobserved elements (their light lights the observed ones);
//! 4. refinement of the irradiance where its relative error is largest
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
#[cfg(doc)]
use crate::pipeline::PipelineOptions;
use crate::snapshot::FinishSummary;

/// Rays a finish step casts at most: tens of milliseconds on 2 cores, so that the deadline
/// is overrun by at most one step.
pub(in crate::pipeline) const FINISH_STEP_RAYS: u64 = 32_768;

/// Margin on the last snapshot's solve and publish times kept back from the finish budget.
const RESERVE_MARGIN: f64 = 1.25;

/// Where a time-bounded finish is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    Initial,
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
/// predicted from the last one's cost per cached irradiance sample (the solve's gathers
/// grow with them, and the finish adds them).
#[derive(Clone, Copy, Debug)]
pub(in crate::pipeline) struct Deadline {
    /// The last frame's arrival plus the budget.
    end: Instant,
    /// Seconds of solve per cached irradiance sample on the pipeline's pool.
    solve_per_sample: f64,
    /// Seconds of publication.
    publish: f64,
}

impl Deadline {
    /// Time to keep back for the final snapshot of a state holding `samples` cached
    /// irradiance samples.
    fn reserve(&self, samples: u64) -> Duration {
        Duration::from_secs_f64(RESERVE_MARGIN * (self.solve_per_sample * samples as f64 + self.publish))
    }

    /// Whether a further step may start now.
    fn allows(&self, samples: u64) -> bool {
        Instant::now() + self.reserve(samples) < self.end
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
    pub(super) fn finish_bound(&self, k: usize, shared: &Shared, threads: usize) -> (FinishBound, Option<Duration>) {
        if let Some(d) = &self.opts.decisions {
            return match d.finish.get(k) {
                Some(&n) => (FinishBound::Steps(n), None),
                None => (FinishBound::Complete, None),
            };
        }
        match self.opts.finish.filter(|_| self.opts.realtime) {
            None => (FinishBound::Complete, None),
            Some(budget) => {
                // The final state is solved on the pipeline's pool: `threads` threads for
                // what one thread did in `solve`, counted at an efficiency of (t+1)/2t.
                let (solve, samples, publish) = shared.last_solve_and_publish();
                let alone = solve.as_secs_f64() * 2.0 / (threads.max(1) as f64 + 1.0);
                let start = self.last_arrival.unwrap_or_else(Instant::now);
                let deadline = Deadline {
                    end: start + budget,
                    solve_per_sample: alone / samples.max(1) as f64,
                    publish: publish.as_secs_f64(),
                };
                (FinishBound::Until(deadline), Some(budget))
            }
        }
    }

    /// The finish phase (module docs): returns what it spent and, bounded by time, the
    /// time it kept back for the final snapshot when it stopped.
    pub(super) fn finish(&mut self, bound: FinishBound) -> (FinishSummary, Duration) {
        let mut s = FinishSummary::default();
        let mut reserve = Duration::ZERO;
        let field_pending = |acc: &Self| acc.est.irradiance.elements_awaiting_initial_samples(&acc.est.field);
        match bound {
            FinishBound::Complete => {
                let (initial, unobserved) = self.complete_irradiance();
                s.initial_rays = initial;
                s.unobserved_rays = unobserved;
                s.brdf_rays = self.complete_brdf();
                s.complete = true;
            }
            FinishBound::Until(_) | FinishBound::Steps(_) => {
                self.choose_glossy_for_finish();
                let mut stage = Stage::Initial;
                loop {
                    let samples = self.est.irradiance.cached_samples();
                    let more = match &bound {
                        FinishBound::Until(d) => {
                            reserve = d.reserve(samples);
                            d.allows(samples)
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
        let (glossy, frozen) = (&self.glossy, &self.stats.frozen);
        s.glossy_pending = self
            .est
            .fits
            .iter()
            .filter(|(id, fit)| glossy.contains(id) && !frozen.contains_key(id) && fit.wants_top_up())
            .count() as u64;
        (s, reserve)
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
                    Stage::Brdf
                }
            }
            Stage::Brdf => {
                let el = &*self.elements;
                let element_of = |h: &crate::raycast::Hit| el.element_of(h.triangle, h.b1, h.b2);
                let (glossy, frozen) = (&self.glossy, &self.stats.frozen);
                let mut wanting: Vec<(f32, u32)> = self
                    .est
                    .fits
                    .iter()
                    .filter(|(id, fit)| glossy.contains(id) && !frozen.contains_key(id) && fit.wants_top_up())
                    .map(|(id, fit)| (fit.top_up_progress(), *id))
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
