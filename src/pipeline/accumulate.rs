//! Accumulate: the owner of the estimator state. It integrates each frame's observations
//! (radiance field, BRDF offers within the frame's ray shares, top-ups of glossy objects'
//! stored observations), spends the frame's irradiance budget, and hands a clone of its
//! state to solve every [`FrameBudget::publish_every`] frames; it applies solve's verdicts
//! (which objects are diffuse, which glossy) at fixed points offline, as they arrive in real
//! time.

mod finish;

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use super::budget::{AppliedVerdict, FrameCost, ScaleSummary};
use super::metrics::{Progress, Timings};
use super::options::{FrameBudget, PipelineOptions};
use super::stages::{Associated, Work};
use crate::estimate::brdf_fit::{ObjectBrdfFit, PixelFootprint, SpecularObservation};
use crate::estimate::{FrameObservations, IrradianceOperator, ObserveCounts, RadianceField, SurfaceElements};
use crate::mesh::Mesh;
use finish::FinishBound;
pub(super) use finish::FinishRecord;

/// Clean (whole-pixel) observations below which an object takes observations unmixed from
/// the pixels that straddle it ([`Accumulator::unmix`]).
pub const SMALL_OBJECT_OBSERVATIONS: u64 = 16;

/// Least share of a mixed pixel an object must cover to be unmixed from it: below it the
/// other surface's error, divided by the share, dominates.
pub const MIXED_MIN_FRACTION: f32 = 0.4;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;
use crate::snapshot::CameraView;
use crate::up::CameraUpSum;
use crate::Rgb;

pub(super) struct AccumulateStats {
    pub(super) used: u64,
    pub(super) counts: ObserveCounts,
    pub(super) irradiance_rays: u64,
    pub(super) brdf_rays: u64,
    /// Samples in the irradiance cache at the end.
    pub(super) cached_samples: u64,
    pub(super) latency: Timings,
    pub(super) decode: Timings,
    pub(super) associate: Timings,
    pub(super) accumulate: Timings,
    pub(super) handoff: Timings,
    pub(super) redundant: u64,
    /// Objects whose BRDF fit was frozen as diffuse (no longer offered observations), with
    /// the frame it happened at.
    pub(super) frozen: BTreeMap<u32, u64>,
    /// Real time: the verdicts as applied, at which sync point ([`AppliedVerdict`]).
    pub(super) verdicts: Vec<AppliedVerdict>,
    /// The budget scales the integrated frames ran at.
    pub(super) scales: ScaleSummary,
    /// The finish phases, one per end of a stream, in order.
    pub(super) finishes: Vec<FinishRecord>,
}

/// A snapshot's verdicts for accumulate: the objects whose fit may stop
/// ([`PipelineOptions::skip_diffuse_after`]), and those it found glossy (whose fits take
/// top-up directions, [`ObjectBrdfFit::top_up`]).
pub(super) struct Verdict {
    pub(super) diffuse: BTreeSet<u32>,
    pub(super) glossy: BTreeSet<u32>,
}

/// The estimator state after some frame, owned by accumulate and handed to solve as a
/// clone. Cloning it is cheap next to a snapshot's work: radiance statistics, irradiance
/// hits and BRDF samples are shared copy-on-write.
#[derive(Clone)]
pub(super) struct EstimatorState {
    pub(super) field: RadianceField,
    pub(super) irradiance: IrradianceOperator,
    /// Per object id, its BRDF fit.
    pub(super) fits: Vec<(u32, ObjectBrdfFit)>,
    pub(super) observations: BTreeMap<u32, u64>,
    pub(super) frames_seen: u64,
    pub(super) frames_used: u64,
    /// The camera of the last frame integrated.
    pub(super) last_view: Option<CameraView>,
    /// The cameras of the frames integrated, for the capture's up direction.
    pub(super) camera_up: CameraUpSum,
    /// What the finish phase spent, in the state handed over after it (`None` otherwise).
    pub(super) finish: Option<crate::snapshot::FinishSummary>,
}

/// A state for solve, with the arrival times of the frames integrated since the previous
/// hand-over (for [`LatencyMetrics::to_snapshot`]; timings never enter a snapshot).
pub(super) struct HandOff {
    pub(super) state: Arc<EstimatorState>,
    pub(super) arrivals: Vec<Instant>,
    /// The run's last state: nothing is integrated after it, so that solve may take every
    /// core for it.
    pub(super) last: bool,
}

pub(super) struct Accumulator<'a> {
    caster: &'a RayCaster,
    elements: Arc<SurfaceElements>,
    mesh: Arc<Mesh>,
    opts: &'a PipelineOptions,
    /// The estimator state it owns; what it hands over is a clone of it (every object of the
    /// mesh has a BRDF fit and is offered observations; the objects flagged as emitters at
    /// a snapshot are not fitted).
    est: EstimatorState,
    stats: AccumulateStats,
    verdicts: Receiver<Verdict>,
    states_sent: u64,
    verdicts_applied: u64,
    /// The objects the last applied verdict found glossy.
    glossy: BTreeSet<u32>,
    /// Arrival times of the frames integrated since the last hand-over.
    arrivals: Vec<Instant>,
    /// Where the costs of each frame go (the adaptive budget's controller, in decode).
    costs: Option<Sender<FrameCost>>,
    /// Sync points passed (real time, or replaying recorded verdicts).
    points: u64,
    /// Recorded verdicts not yet applied, in order.
    recorded: std::collections::VecDeque<AppliedVerdict>,
    /// The budget scale of the frame being integrated.
    scale: f32,
    /// Arrival of the last frame integrated (the finish phase's budget starts there).
    last_arrival: Option<Instant>,
    /// Per object, BRDF offers the per-frame shares could not afford, for the finish phase.
    deferred: BTreeMap<u32, finish::DeferredOffers>,
}

impl<'a> Accumulator<'a> {
    pub(super) fn new(
        mesh: Arc<Mesh>,
        caster: &'a RayCaster,
        elements: Arc<SurfaceElements>,
        opts: &'a PipelineOptions,
        verdicts: Receiver<Verdict>,
        costs: Option<Sender<FrameCost>>,
    ) -> Self {
        let seeds = opts.seeds();
        let fits = mesh
            .object_ids()
            .into_iter()
            .map(|id| (id, ObjectBrdfFit::new(id, opts.brdf.clone(), seeds.brdf)))
            .collect();
        Accumulator {
            est: EstimatorState {
                field: RadianceField::new(elements.clone(), opts.radiance, seeds.radiance),
                irradiance: IrradianceOperator::new(elements.clone(), opts.irradiance, seeds.irradiance),
                fits,
                observations: BTreeMap::new(),
                frames_seen: 0,
                frames_used: 0,
                last_view: None,
                camera_up: CameraUpSum::default(),
                finish: None,
            },
            caster,
            elements,
            mesh,
            opts,
            stats: AccumulateStats {
                used: 0,
                counts: ObserveCounts::default(),
                irradiance_rays: 0,
                brdf_rays: 0,
                cached_samples: 0,
                latency: Timings::default(),
                decode: Timings::default(),
                associate: Timings::default(),
                accumulate: Timings::default(),
                handoff: Timings::default(),
                redundant: 0,
                frozen: BTreeMap::new(),
                verdicts: Vec::new(),
                scales: ScaleSummary::default(),
                finishes: Vec::new(),
            },
            verdicts,
            states_sent: 0,
            verdicts_applied: 0,
            glossy: BTreeSet::new(),
            arrivals: Vec::new(),
            costs,
            points: 0,
            recorded: opts.recorded_verdicts().unwrap_or_default().iter().cloned().collect(),
            scale: 1.0,
            last_arrival: None,
            deferred: BTreeMap::new(),
        }
    }

    fn apply(&mut self, v: Verdict) {
        self.verdicts_applied += 1;
        for id in v.diffuse {
            self.stats.frozen.entry(id).or_insert(self.est.frames_seen);
        }
        self.glossy = v.glossy;
    }

    /// Whether verdicts are taken at sync points ([`Self::sync_verdicts`]) rather than at
    /// the offline fixed points.
    fn at_sync_points(&self) -> bool {
        self.opts.verdicts_at_sync_points()
    }

    /// A sync point (the start of a frame, a flush, the end): in real time the verdicts that
    /// have arrived are applied and recorded; replaying a record, those it applied here.
    fn sync_verdicts(&mut self) {
        let point = self.points;
        self.points += 1;
        if self.opts.recorded_verdicts().is_some() {
            while self.recorded.front().is_some_and(|v| v.point <= point) {
                let v = self.recorded.pop_front().expect("front checked");
                self.stats.verdicts.push(AppliedVerdict {
                    point,
                    frames_used: self.stats.used,
                    ..v.clone()
                });
                self.apply(Verdict {
                    diffuse: v.diffuse,
                    glossy: v.glossy,
                });
            }
            return;
        }
        while let Ok(v) = self.verdicts.try_recv() {
            self.stats.verdicts.push(AppliedVerdict {
                point,
                frames_used: self.stats.used,
                diffuse: v.diffuse.clone(),
                glossy: v.glossy.clone(),
            });
            self.apply(v);
        }
    }

    pub(super) fn run(
        mut self,
        pool: &rayon::ThreadPool,
        rx: Receiver<Work<Associated>>,
        tx: Sender<HandOff>,
        progress: Vec<Sender<Progress>>,
        shared: &super::stages::Shared,
    ) -> AccumulateStats {
        let every = self.opts.budget.publish_every as u64;
        // Hand-overs by time: real time only (offline they are fixed points of the result).
        let interval = self.opts.publish_interval.filter(|_| self.opts.realtime);
        let mut last_handoff = Instant::now();
        let mut dirty = false;
        let mut sent = false;
        for w in rx {
            let a = match w {
                Work::Frame(a) => a,
                Work::Flush => {
                    // A live stream ended: what it brought is published now (with the
                    // deferred irradiance work done), not at the next frame of another one.
                    let flushed = self.end_of_stream(pool, shared);
                    if dirty || flushed > 0 {
                        let state = self.handoff();
                        dirty = false;
                        sent = true;
                        let _ = tx.send(state);
                    }
                    self.est.finish = None;
                    continue;
                }
            };
            let t = Instant::now();
            if self.at_sync_points() {
                self.await_verdicts(0);
            }
            self.scale = a.scale;
            self.stats.scales.add(a.scale);
            if a.redundant {
                self.stats.redundant += 1;
            }
            let offer = !a.redundant || self.opts.redundant.is_some_and(|r| r.offer_brdf);
            pool.install(|| self.integrate(&a.obs, offer));
            self.est.last_view = Some(a.view);
            self.est.camera_up.add(&a.view.pose);
            #[cfg(feature = "test-support")]
            if !self.opts.extra_delay_per_frame.is_zero() {
                std::thread::sleep(self.opts.extra_delay_per_frame);
            }
            let done = Instant::now();
            self.stats.latency.push(done - a.decoded_at);
            self.arrivals.push(a.decoded_at);
            self.last_arrival = Some(a.decoded_at);
            // After the frame counts as integrated: this frame's share of irradiance work.
            pool.install(|| self.refine_irradiance());
            let s = &mut self.stats;
            let accumulate_time = t.elapsed();
            s.accumulate.push(accumulate_time);
            s.decode.push(a.decode_time);
            s.associate.push(a.associate_time);
            if let Some(c) = &self.costs {
                let _ = c.send(FrameCost {
                    frame: a.obs.frame_index,
                    timestamp: a.timestamp,
                    scale: a.scale,
                    decode_s: a.decode_time.as_secs_f64(),
                    associate_s: a.associate_time.as_secs_f64(),
                    accumulate_s: accumulate_time.as_secs_f64(),
                    latency_s: (done - a.decoded_at).as_secs_f64(),
                });
            }
            dirty = true;
            for p in &progress {
                let _ = p.send(Progress {
                    frames_seen: self.est.frames_seen,
                    frames_used: s.used,
                    view: a.view,
                    latency: done - a.decoded_at,
                    observations: a.obs.observations.len() as u64,
                    scale: a.scale,
                    dropped: shared.dropped(),
                });
            }
            let by_frames = every > 0 && s.used.is_multiple_of(every);
            let by_time = interval.is_some_and(|iv| last_handoff.elapsed() >= iv);
            if by_frames || by_time {
                let state = self.handoff();
                dirty = false;
                sent = true;
                last_handoff = Instant::now();
                let _ = tx.send(state);
            }
        }
        // The last state must cover every surface: flush what the budgets deferred, and
        // hand over again if that cast rays (or frames came since the last hand-over).
        let flushed = self.end_of_stream(pool, shared);
        if dirty || !sent || flushed > 0 {
            let state = HandOff {
                last: true,
                ..self.handoff()
            };
            let _ = tx.send(state);
        }
        self.stats.cached_samples = self.est.irradiance.cached_samples();
        self.stats
    }

    /// Observations unmixed from the frame's mixed pixels ([`crate::estimate::MixedPixel`])
    /// for objects too small for whole pixels: an object with fewer than
    /// [`SMALL_OBJECT_OBSERVATIONS`] clean observations so far, covering at least
    /// [`MIXED_MIN_FRACTION`] of a pixel whose other surface's element has a mean radiance,
    /// gets `(L - f_b L_b) / f_a` at its sub-ray hit nearest the pixel centre (negative
    /// channels clamped to 0). Deterministic: frame order, the field before this frame.
    fn unmix(&self, obs: &FrameObservations) -> Vec<crate::estimate::Observation> {
        let el = &*self.elements;
        let mut out = Vec::new();
        for m in &obs.mixed {
            for (a, b) in [(0, 1), (1, 0)] {
                let (pa, pb) = (&m.parts[a], &m.parts[b]);
                if pa.fraction < MIXED_MIN_FRACTION
                    || self.est.observations.get(&pa.object).copied().unwrap_or(0) >= SMALL_OBJECT_OBSERVATIONS
                {
                    continue;
                }
                let Some(lb) = self.est.field.mean(el.element_of(pb.triangle, pb.bary[0], pb.bary[1])) else {
                    continue;
                };
                let la = ((m.radiance - lb * pb.fraction) / pa.fraction).max(Rgb::ZERO);
                if !la.is_finite() {
                    continue;
                }
                out.push(crate::estimate::Observation {
                    triangle: pa.triangle,
                    bary: pa.bary,
                    radiance: la,
                    wo: pa.wo,
                    cos_o: pa.cos_o,
                    pixel: m.pixel,
                });
            }
        }
        out
    }

    /// Integrates one frame: radiance field and BRDF offers (a keyed subsample per object,
    /// in parallel across objects, each object's kept offers within its share of
    /// [`FrameBudget::brdf_rays`]; none with `offer_brdf` false) and top-ups.
    fn integrate(&mut self, obs: &FrameObservations, offer_brdf: bool) {
        use rayon::prelude::*;
        self.est.frames_seen = obs.frame_index + 1;
        self.stats.used += 1;
        self.stats.counts += obs.counts;
        let unmixed = self.unmix(obs);
        self.est.field.add_frame_with(obs, &unmixed);

        let el = &*self.elements;
        let mesh = &*self.mesh;
        let mut by_object: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
        for (i, o) in obs.observations.iter().enumerate() {
            by_object
                .entry(mesh.face_object[o.triangle as usize])
                .or_default()
                .push(i);
        }
        for (id, v) in &by_object {
            *self.est.observations.entry(*id).or_default() += v.len() as u64;
        }
        let frozen = &self.stats.frozen;
        let cap = self.opts.budget.brdf_offers_per_object;
        // Offers over the share are kept for the finish phase when it is bounded (real time,
        // or a record's replay); offline shares hold every picked offer anyway.
        let defer = self.opts.realtime || self.opts.decisions.is_some();
        // Objects whose fits stopped take no share.
        let fitted = by_object.keys().filter(|id| !frozen.contains_key(id)).count();
        let share = self.budget().brdf_rays / fitted.max(1) as u64;
        let glossy = &self.glossy;
        let seed = self.opts.seeds().offers;
        let caster = self.caster;
        let element_of = |h: &crate::raycast::Hit| el.element_of(h.triangle, h.b1, h.b2);
        let normal_of = |h: &crate::raycast::Hit| {
            let t = h.triangle as usize;
            (mesh.shading_normal(t, h.b1, h.b2), mesh.face_normal(t))
        };
        let rays: Vec<(u64, (u32, Vec<SpecularObservation>))> = self
            .est
            .fits
            .par_iter_mut()
            .map(|(id, fit)| {
                let Some(idx) = by_object.get(id) else {
                    return (0, (*id, Vec::new()));
                };
                if cap == 0 || frozen.contains_key(id) {
                    return (0, (*id, Vec::new()));
                }
                // A frame that offers nothing (redundant) still tops up (below).
                let pick = if offer_brdf {
                    subsample(idx.len(), cap, seed, obs.frame_index, *id)
                } else {
                    Vec::new()
                };
                let per_offer = fit.rays_per_observation();
                let mut rays = 0;
                let mut left = Vec::new();
                for k in pick {
                    let o = &obs.observations[idx[k]];
                    if rays + per_offer > share {
                        // Over the share: kept for the finish phase (real time).
                        if defer {
                            left.push(specular_observation(el, mesh, o, obs.camera));
                        }
                        continue;
                    }
                    let so = specular_observation(el, mesh, o, obs.camera);
                    rays += fit.offer(&so, caster, &element_of, &normal_of);
                }
                // What the offers left of the share: more directions for the stored
                // observations of an object the last snapshot found glossy.
                if glossy.contains(id) {
                    rays += fit.top_up(share.saturating_sub(rays), caster, &element_of);
                }
                (rays, (*id, left))
            })
            .collect();
        self.stats.brdf_rays += rays.iter().map(|r| r.0).sum::<u64>();
        let seed = self.opts.seeds().offers;
        for (_, (id, left)) in rays {
            if !left.is_empty() {
                self.deferred.entry(id).or_default().add(left, seed, id);
            }
        }
    }

    /// This frame's irradiance work: initial samples of newly observed elements within
    /// [`FrameBudget::new_element_rays`] (in the order they were first seen;
    /// what does not fit waits for the next frames), then within
    /// [`FrameBudget::irradiance_rays`]
    /// the radiosity rays of unobserved elements and refinement where `E` is most uncertain.
    fn refine_irradiance(&mut self) {
        let b = self.budget();
        let (new_rays, pending) =
            self.est
                .irradiance
                .add_new_elements_within(self.caster, &self.est.field, b.new_element_rays);
        let budget = b.irradiance_rays;
        let mut rays = 0;
        if self.opts.unobserved_samples > 0 {
            rays += self.est.irradiance.add_unobserved_elements_within(
                self.caster,
                &self.est.field,
                self.opts.unobserved_samples,
                budget,
            );
        }
        // Refinement only once every observed element has its initial samples (`refine`
        // would otherwise cast them all at once).
        if !pending && rays < budget {
            rays += self.est.irradiance.refine(self.caster, &self.est.field, budget - rays);
        }
        self.stats.irradiance_rays += new_rays + rays;
    }

    /// The end of a stream (or of a live stream, at a flush): the verdicts that have arrived
    /// (offline, all), then the finish phase ([`finish`]), recorded. Returns the rays it
    /// cast; the state it leaves carries what it spent.
    fn end_of_stream(&mut self, pool: &rayon::ThreadPool, shared: &super::stages::Shared) -> u64 {
        self.await_verdicts(0);
        self.scale = 1.0;
        let t = Instant::now();
        let (bound, budget) = self.finish_bound(self.stats.finishes.len(), pool.current_num_threads());
        let bounded = !matches!(bound, FinishBound::Complete);
        let (summary, reserve) = pool.install(|| self.finish(bound, shared));
        let rays = summary.initial_rays + summary.brdf_rays + summary.unobserved_rays + summary.refine_rays;
        self.est.finish = Some(summary.clone());
        self.stats.finishes.push(FinishRecord {
            summary,
            budget,
            reserve,
            work: t.elapsed(),
            bounded,
        });
        rays
    }

    /// At the end of the stream: the observed elements still waiting for their initial
    /// samples and the unobserved elements still without radiosity rays get them, so that
    /// the final snapshot covers every surface. Returns the rays cast for each.
    fn complete_irradiance(&mut self) -> (u64, u64) {
        let initial = self.est.irradiance.add_new_elements(self.caster, &self.est.field);
        let mut unobserved = 0;
        if self.opts.unobserved_samples > 0 {
            unobserved =
                self.est
                    .irradiance
                    .add_unobserved_elements(self.caster, &self.est.field, self.opts.unobserved_samples);
        }
        self.stats.irradiance_rays += initial + unobserved;
        (initial, unobserved)
    }

    /// At the end of a stream: every glossy object's stored observations topped up to
    /// [`BrdfFitOptions::max_samples_per_lobe`] directions per lobe (the rays the per-frame
    /// shares could not give them), glossy as found by the verdicts of every state handed
    /// over so far (offline, waited for: the result does not depend on thread timing; in
    /// real time those that have arrived), or, when no snapshot has been made yet, by the
    /// fits themselves. Returns the rays cast.
    fn complete_brdf(&mut self) -> u64 {
        use rayon::prelude::*;
        self.choose_glossy_for_finish();
        let caster = self.caster;
        let el = &*self.elements;
        let element_of = |h: &crate::raycast::Hit| el.element_of(h.triangle, h.b1, h.b2);
        let glossy = &self.glossy;
        let frozen = &self.stats.frozen;
        let rays: u64 = self
            .est
            .fits
            .par_iter_mut()
            .filter(|(id, _)| glossy.contains(id) && !frozen.contains_key(id))
            .map(|(_, fit)| fit.top_up(u64::MAX, caster, &element_of))
            .sum();
        self.stats.brdf_rays += rays;
        rays
    }

    /// The objects the end of a stream tops up: those found glossy by the verdicts applied
    /// so far, or, when no snapshot has judged the objects yet, by the fits themselves.
    fn choose_glossy_for_finish(&mut self) {
        use rayon::prelude::*;
        if self.verdicts_applied == 0 {
            // No snapshot has judged the objects yet (one snapshot at the end only): the
            // fits judge themselves against the observed radiance field (unobserved
            // elements dark), only to choose where the rays go.
            let field = &self.est.field;
            let radiance_of = |e: u32| field.mean(e).unwrap_or(Rgb::ZERO);
            self.glossy = self
                .est
                .fits
                .par_iter()
                .filter(|(id, fit)| fit.kept() > 0 && !self.stats.frozen.contains_key(id))
                .filter(|(_, fit)| fit.fit(&radiance_of).is_some_and(|f| !f.diffuse_only))
                .map(|(id, _)| *id)
                .collect();
        }
    }

    /// The frame budget at the scale of the frame being integrated.
    fn budget(&self) -> FrameBudget {
        self.opts.budget.rays_scaled(self.scale)
    }

    /// Applies the snapshots' verdicts: offline, waits until all but the last `lag` states
    /// handed over have theirs (so that what accumulate does next does not depend on thread
    /// timing); in real time, applies those that have arrived (a sync point, recorded;
    /// replaying a record, those it recorded here). Never called inside the
    /// thread pool: a pool thread blocked here could hold, lower on its stack, the work of
    /// the very snapshot it waits for (rayon steals jobs while joining).
    fn await_verdicts(&mut self, lag: u64) {
        if self.at_sync_points() {
            self.sync_verdicts();
            return;
        }
        while self.verdicts_applied + lag < self.states_sent {
            match self.verdicts.recv() {
                Ok(v) => self.apply(v),
                Err(_) => break,
            }
        }
    }

    /// The state to solve a snapshot from.
    fn handoff(&mut self) -> HandOff {
        let t = Instant::now();
        // Offline: the verdict of the state before last, waited for (module docs).
        if !self.at_sync_points() {
            self.await_verdicts(1);
        }
        self.states_sent += 1;
        self.est.frames_used = self.stats.used;
        let state = Arc::new(self.est.clone());
        self.stats.handoff.push(t.elapsed());
        HandOff {
            state,
            arrivals: std::mem::take(&mut self.arrivals),
            last: false,
        }
    }
}

/// The BRDF fit's view of observation `o` of a frame seen by `camera`.
fn specular_observation(
    el: &SurfaceElements,
    mesh: &Mesh,
    o: &crate::estimate::Observation,
    camera: Option<crate::camera::Camera>,
) -> SpecularObservation {
    let [p0, p1, p2] = mesh.corners(o.triangle as usize);
    let [b1, b2] = o.bary;
    SpecularObservation {
        element: el.element_of(o.triangle, b1, b2),
        position: p0 * (1.0 - b1 - b2) + p1 * b1 + p2 * b2,
        normal: mesh.shading_normal(o.triangle as usize, b1, b2),
        geometric_normal: mesh.face_normal(o.triangle as usize),
        wo: o.wo,
        radiance: o.radiance,
        footprint: camera.map(|camera| PixelFootprint { camera, pixel: o.pixel }),
    }
}

/// Indices of a keyed regular subsample of at most `cap` of `n` items: all of them when
/// `n <= cap`, else `cap` evenly spaced ones from an offset drawn from
/// `Pcg32::keyed(seed, [frame, object])`.
pub(super) fn subsample(n: usize, cap: usize, seed: u64, frame: u64, object: u32) -> Vec<usize> {
    if n <= cap {
        return (0..n).collect();
    }
    let step = n as f64 / cap as f64;
    let off = Pcg32::keyed(seed, &[0x5355_4253, frame, object as u64]).next_f64() * step;
    (0..cap)
        .map(|k| ((off + k as f64 * step) as usize).min(n - 1))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsample_is_keyed_and_bounded() {
        assert_eq!(subsample(3, 5, 1, 0, 0), vec![0, 1, 2]);
        let a = subsample(1000, 10, 1, 2, 3);
        assert_eq!(a.len(), 10);
        assert!(a.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(a, subsample(1000, 10, 1, 2, 3));
        assert_ne!(a, subsample(1000, 10, 1, 3, 3));
    }
}
