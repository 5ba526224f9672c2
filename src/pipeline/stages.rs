//! The per-frame stages before the estimator: source (frame cursor, real-time pacing,
//! holdout, drops), decode (the pixel plan, the redundant-frame policy, reading the planned
//! rows; bad frames skipped and counted) and associate (a frame's pixels cast into the mesh).
//! Each runs on its own thread and owns what it counts.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};
use glam::Vec3;

use super::budget::{BudgetController, DropReason, DroppedFrame, FrameCost, RunDecisions, ScaleChange};
use super::input::LiveMessage;
use super::metrics::SkipReason;
use super::options::{is_held_out, PipelineOptions, RedundancyOptions};
use crate::camera::{Camera, Intrinsics, Pose};
use crate::estimate::coverage::BandCoverage;
use crate::estimate::{
    observe_planned_mixed, FrameObservations, ObserveOptions, PixelPlan, PlanLayout, SurfaceElements,
};
use crate::frame::Frame;
use crate::io::sequence::{FrameInfo, SequenceReader};
use crate::mesh::Mesh;
use crate::raycast::RayCaster;
use crate::snapshot::CameraView;
use crate::Error;

/// What flows between the per-frame stages: a frame, or a request to publish what has been
/// integrated so far (a live stream ended).
pub(super) enum Work<T> {
    Frame(T),
    Flush,
}

/// A decoded frame on its way to associate.
pub(super) struct Decoded {
    pub(super) frame: Frame,
    /// The pixels associate casts (decided before decoding, so that decode can skip the
    /// rows it does not need).
    pub(super) plan: PixelPlan,
    /// Observed with the reduced budget of [`PipelineOptions::redundant`].
    pub(super) redundant: bool,
    /// The budget scale decode decided for it ([`crate::pipeline::budget`]).
    pub(super) scale: f32,
    /// When the decoded pixels were in memory: the start of the latency window.
    pub(super) decoded_at: Instant,
    pub(super) decode_time: Duration,
}

/// A frame's observations on their way to accumulate.
pub(super) struct Associated {
    pub(super) obs: FrameObservations,
    /// The frame's camera, world coordinates (published as the snapshot's view).
    pub(super) view: CameraView,
    /// Observed with the reduced budget of [`PipelineOptions::redundant`].
    pub(super) redundant: bool,
    /// The budget scale the frame runs at.
    pub(super) scale: f32,
    /// The frame's capture time, seconds.
    pub(super) timestamp: f64,
    pub(super) decoded_at: Instant,
    pub(super) decode_time: Duration,
    pub(super) associate_time: Duration,
}

/// Releases frames at their capture times: a frame with timestamp `t` is due `t - t0` after
/// the pacer started, where `t0` is the first frame's timestamp. The one pacing rule of a
/// real-time replay's source and of `matfusion send --realtime`.
#[derive(Clone, Copy, Debug)]
pub struct Pacer {
    start: Instant,
    t0: f64,
}

impl Pacer {
    /// A pacer started now, for a stream whose first frame has timestamp `t0` (seconds).
    pub fn start(t0: f64) -> Self {
        Pacer {
            start: Instant::now(),
            t0,
        }
    }

    /// Sleeps until a frame with `timestamp` is due (a deadline, not polling); returns at
    /// once when it is already due.
    pub fn wait_for(&self, timestamp: f64) {
        let due = self.start + Duration::from_secs_f64((timestamp - self.t0).max(0.0));
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

/// What the stages share besides their channels: the budget scale decode decided last and
/// the frames dropped so far (for the source's drop reasons and the progress line), the last
/// snapshot's solve and publication times (for the finish phase's deadline; its steps are
/// recorded). None of them enters the estimate.
#[derive(Debug)]
pub(super) struct Shared {
    /// The run's start, the origin of the recorded decision times.
    pub(super) start: Instant,
    scale_bits: AtomicU32,
    dropped: AtomicU64,
    /// The last snapshot's solve time and publication time, nanoseconds (what the finish
    /// phase keeps back for the final snapshot).
    solve_ns: AtomicU64,
    /// The irradiance samples cached in the state that snapshot solved.
    solve_samples: AtomicU64,
    publish_ns: AtomicU64,
}

impl Shared {
    pub(super) fn new() -> Self {
        Shared {
            start: Instant::now(),
            scale_bits: AtomicU32::new(1.0f32.to_bits()),
            dropped: AtomicU64::new(0),
            solve_ns: AtomicU64::new(0),
            solve_samples: AtomicU64::new(0),
            publish_ns: AtomicU64::new(0),
        }
    }

    /// Records the time the last snapshot took to solve a state holding `samples` cached
    /// irradiance samples.
    pub(super) fn set_solve_time(&self, t: std::time::Duration, samples: u64) {
        self.solve_ns.store(t.as_nanos() as u64, Ordering::Relaxed);
        self.solve_samples.store(samples, Ordering::Relaxed);
    }

    /// Records the time the last snapshot took to publish.
    pub(super) fn set_publish_time(&self, t: std::time::Duration) {
        self.publish_ns.store(t.as_nanos() as u64, Ordering::Relaxed);
    }

    /// The last snapshot's solve time, the cached irradiance samples of the state it solved
    /// and its publication time (zeros before the first).
    pub(super) fn last_solve_and_publish(&self) -> (std::time::Duration, u64, std::time::Duration) {
        let ns = |a: &AtomicU64| std::time::Duration::from_nanos(a.load(Ordering::Relaxed));
        (
            ns(&self.solve_ns),
            self.solve_samples.load(Ordering::Relaxed),
            ns(&self.publish_ns),
        )
    }

    /// The scale decided last.
    pub(super) fn scale(&self) -> f32 {
        f32::from_bits(self.scale_bits.load(Ordering::Relaxed))
    }

    /// Frames dropped so far.
    pub(super) fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

pub(super) struct SourceStats {
    pub(super) frames_in: u64,
    pub(super) holdout: u64,
    pub(super) dropped: Vec<DroppedFrame>,
}

pub(super) fn source_stage(
    seq: &dyn SequenceReader,
    opts: &PipelineOptions,
    shared: &Shared,
    tx: Sender<FrameInfo>,
) -> SourceStats {
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    let mut st = SourceStats {
        frames_in: 0,
        holdout: 0,
        dropped: Vec::new(),
    };
    let floor = opts.adaptive.map(|a| a.min_scale);
    let record_drop = |st: &mut SourceStats, frame: u64, reason: DropReason| {
        st.dropped.push(DroppedFrame {
            frame,
            at_s: shared.start.elapsed().as_secs_f64(),
            reason,
        });
        shared.dropped.fetch_add(1, Ordering::Relaxed);
    };
    let pacer = Pacer::start(seq.frame_info(0).map_or(0.0, |f| f.timestamp));
    for i in 0..n {
        let Some(info) = seq.frame_info(i) else { break };
        if opts.realtime {
            pacer.wait_for(info.timestamp);
        }
        st.frames_in += 1;
        if is_held_out(i, opts.holdout_every) {
            st.holdout += 1;
            continue;
        }
        if opts.decisions.as_ref().is_some_and(|d| d.was_dropped(info.index)) {
            record_drop(&mut st, info.index, DropReason::Recorded);
            continue;
        }
        if opts.realtime {
            match tx.try_send(info.clone()) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    let reason = match floor {
                        None => DropReason::FixedBudget,
                        Some(f) if shared.scale() <= f => DropReason::BudgetAtFloor,
                        Some(_) => DropReason::Backlog,
                    };
                    log::debug!("real-time: decode busy, frame {i} dropped ({})", reason.name());
                    record_drop(&mut st, info.index, reason);
                }
                Err(TrySendError::Disconnected(_)) => break,
            }
        } else if tx.send(info.clone()).is_err() {
            break;
        }
    }
    st
}

/// Decode's choice of each frame's budget scale: recorded, adaptive (the controller fed by
/// accumulate's frame costs) or 1; every change is recorded.
pub(super) struct Scaler<'a> {
    recorded: Option<&'a RunDecisions>,
    controller: Option<BudgetController>,
    feedback: Option<Receiver<FrameCost>>,
    shared: &'a Shared,
    changes: Vec<ScaleChange>,
}

impl<'a> Scaler<'a> {
    pub(super) fn new(opts: &'a PipelineOptions, shared: &'a Shared, feedback: Option<Receiver<FrameCost>>) -> Self {
        let recorded = opts.decisions.as_ref();
        let controller = opts
            .adaptive
            .filter(|_| opts.controls_budget())
            .map(BudgetController::new);
        Scaler {
            recorded,
            controller,
            feedback,
            shared,
            changes: Vec::new(),
        }
    }

    /// The scale of frame `frame` (decided before it is read).
    fn decide(&mut self, frame: u64) -> f32 {
        let s = if let Some(d) = self.recorded {
            d.scale_of(frame)
        } else if let Some(c) = &mut self.controller {
            if let Some(rx) = &self.feedback {
                while let Ok(cost) = rx.try_recv() {
                    c.observe(&cost);
                }
            }
            c.scale()
        } else {
            1.0
        };
        if self.changes.last().is_none_or(|c| c.scale != s) {
            self.changes.push(ScaleChange {
                frame,
                at_s: self.shared.start.elapsed().as_secs_f64(),
                scale: s,
            });
        }
        self.shared.scale_bits.store(s.to_bits(), Ordering::Relaxed);
        s
    }
}

pub(super) struct DecodeStats {
    pub(super) skipped: BTreeMap<SkipReason, u64>,
    /// The budget scale changes decode decided.
    pub(super) scale: Vec<ScaleChange>,
}

/// Decode's choice of pixels per frame: the keyed plan, reduced for a redundant frame.
struct Planner<'a> {
    observe: ObserveOptions,
    redundant: Option<RedundancyOptions>,
    /// The pose of the last frame observed with the full budget (redundancy decisions).
    last_full: Option<Pose>,
    /// The probes that choose a banded plan's targeted bands, when it has any.
    targets: Option<BandTargets<'a>>,
}

/// What decode needs to choose bands by coverage ([`crate::estimate::coverage`]): the mesh
/// in working coordinates, its caster and elements, the working origin, and the counts.
pub(super) struct BandTargets<'a> {
    mesh: &'a Mesh,
    caster: &'a RayCaster,
    elements: &'a SurfaceElements,
    origin: Vec3,
    coverage: BandCoverage,
}

impl<'a> BandTargets<'a> {
    /// The probes for a run with `opts`, or `None` when its plans have no targeted bands.
    pub(super) fn new(
        opts: &PipelineOptions,
        mesh: &'a Mesh,
        caster: &'a RayCaster,
        elements: &'a SurfaceElements,
        origin: Vec3,
    ) -> Option<Self> {
        opts.observe_options().bands.filter(|b| b.targeted > 0)?;
        Some(BandTargets {
            mesh,
            caster,
            elements,
            origin,
            coverage: BandCoverage::new(elements.len()),
        })
    }
}

impl<'a> Planner<'a> {
    fn new(opts: &PipelineOptions, targets: Option<BandTargets<'a>>) -> Self {
        Planner {
            observe: opts.observe_options(),
            redundant: opts.redundant,
            last_full: None,
            targets,
        }
    }

    /// The pixels to observe of frame `index` of size `intrinsics` at `pose` with the budget
    /// scaled by `scale`, and whether the frame is redundant.
    fn plan(&mut self, index: u64, pose: &Pose, intrinsics: &Intrinsics, scale: f32) -> (PixelPlan, bool) {
        let (width, height) = (intrinsics.width, intrinsics.height);
        let redundant = match (&self.redundant, &self.last_full) {
            (Some(r), Some(p)) => is_redundant(p, pose, r),
            _ => false,
        };
        let observe = if scale < 1.0 {
            ObserveOptions {
                pixel_budget: ((self.observe.pixel_budget as f64 * f64::from(scale)).round() as usize).max(1),
                ..self.observe
            }
        } else {
            self.observe
        };
        let frame_observe = match (&self.redundant, redundant) {
            (Some(r), true) => ObserveOptions {
                pixel_budget: ((observe.pixel_budget as f32 * r.pixel_fraction) as usize).max(1),
                ..observe
            },
            _ => observe,
        };
        let plan = match PixelPlan::layout(width, height, index, &frame_observe) {
            PlanLayout::Plain(plan) => plan,
            PlanLayout::Banded(layout) => {
                let targeted = frame_observe.bands.map_or(0, |b| b.targeted) as usize;
                let bands = match &mut self.targets {
                    Some(t) => {
                        let camera = Camera {
                            pose: pose.translated(-t.origin),
                            intrinsics: *intrinsics,
                        };
                        t.coverage
                            .choose(&layout, &camera, t.mesh, t.caster, t.elements, targeted)
                    }
                    None => layout.keyed_bands(),
                };
                PixelPlan::banded(&layout, &bands)
            }
        };
        (plan, redundant)
    }

    /// A frame was decoded and goes on to be observed.
    fn used(&mut self, pose: Pose, redundant: bool) {
        if !redundant {
            self.last_full = Some(pose);
        }
    }
}

pub(super) fn decode_stage(
    seq: &dyn SequenceReader,
    opts: &PipelineOptions,
    targets: Option<BandTargets>,
    mut scaler: Scaler,
    rx: Receiver<FrameInfo>,
    tx: Sender<Work<Decoded>>,
) -> DecodeStats {
    let mut st = DecodeStats {
        skipped: BTreeMap::new(),
        scale: Vec::new(),
    };
    let k = seq.intrinsics();
    let mut planner = Planner::new(opts, targets);
    for info in rx {
        let i = info.index as usize;
        let pose = match &info.pose {
            Ok(p) => *p,
            Err(bad) => {
                log::warn!(
                    "frame {i} skipped: no usable pose in {}{}: {}",
                    bad.path.display(),
                    bad.line.map(|l| format!(" line {l}")).unwrap_or_default(),
                    bad.reason
                );
                *st.skipped.entry(SkipReason::BadPose).or_default() += 1;
                continue;
            }
        };
        let scale = scaler.decide(info.index);
        let (plan, redundant) = planner.plan(info.index, &pose, &k, scale);
        let t = Instant::now();
        let read = if plan.all_rows() {
            seq.read_frame(i)
        } else {
            seq.read_frame_rows(i, plan.rows())
        };
        match read {
            Ok(frame) => {
                let decode_time = t.elapsed();
                planner.used(pose, redundant);
                let msg = Decoded {
                    frame,
                    plan,
                    redundant,
                    scale,
                    decoded_at: Instant::now(),
                    decode_time,
                };
                if tx.send(Work::Frame(msg)).is_err() {
                    break;
                }
            }
            Err(e) => {
                let reason = if !info.image_path.exists() {
                    SkipReason::MissingFile
                } else if matches!(&e, Error::FrameSize { .. }) {
                    SkipReason::WrongSize
                } else {
                    SkipReason::CorruptFile
                };
                log::warn!("frame {i} skipped ({reason:?}): {e}");
                *st.skipped.entry(reason).or_default() += 1;
            }
        }
    }
    st.scale = scaler.changes;
    st
}

/// Decode for a live run: the frames arrive validated with their payload in memory (the
/// latency window opens at their arrival); decode plans the pixels and converts the rows
/// the plan needs. Rejections were counted by the network reader.
pub(super) fn live_decode_stage(
    opts: &PipelineOptions,
    targets: Option<BandTargets>,
    mut scaler: Scaler,
    rx: Receiver<LiveMessage>,
    tx: Sender<Work<Decoded>>,
) -> DecodeStats {
    let mut planner = Planner::new(opts, targets);
    for m in rx {
        let msg = match m {
            LiveMessage::EndOfStream => Work::Flush,
            LiveMessage::Frame(f) => {
                let t = Instant::now();
                let k = f.header.intrinsics;
                let scale = scaler.decide(f.index);
                let (plan, redundant) = planner.plan(f.index, &f.header.pose, &k, scale);
                let rows = (!plan.all_rows()).then(|| plan.rows());
                let frame = crate::io::wire::decode_frame(f.index, &f.header, &f.payload, rows);
                planner.used(f.header.pose, redundant);
                Work::Frame(Decoded {
                    frame,
                    plan,
                    redundant,
                    scale,
                    decoded_at: f.received_at,
                    decode_time: t.elapsed(),
                })
            }
        };
        if tx.send(msg).is_err() {
            break;
        }
    }
    DecodeStats {
        skipped: BTreeMap::new(),
        scale: scaler.changes,
    }
}

pub(super) fn associate_stage(
    mesh: &Mesh,
    caster: &RayCaster,
    pool: &rayon::ThreadPool,
    opts: &PipelineOptions,
    origin: Vec3,
    rx: Receiver<Work<Decoded>>,
    tx: Sender<Work<Associated>>,
) {
    for w in rx {
        let mut d = match w {
            Work::Frame(d) => d,
            Work::Flush => {
                if tx.send(Work::Flush).is_err() {
                    break;
                }
                continue;
            }
        };
        let t = Instant::now();
        let view = CameraView {
            frame: d.frame.index,
            pose: d.frame.pose,
            intrinsics: d.frame.intrinsics,
        };
        if origin != Vec3::ZERO {
            d.frame.pose = d.frame.pose.translated(-origin);
        }
        let mut obs = pool.install(|| {
            observe_planned_mixed(
                &d.frame,
                mesh,
                caster,
                &d.plan,
                opts.reject_edges,
                opts.budget.mixed_pixels,
            )
        });
        if !opts.ignore_objects.is_empty() {
            obs.observations
                .retain(|o| !opts.ignore_objects.contains(&mesh.face_object[o.triangle as usize]));
        }
        obs.drop_masked(mesh, &opts.mask_boxes);
        let msg = Associated {
            obs,
            view,
            redundant: d.redundant,
            scale: d.scale,
            timestamp: d.frame.timestamp,
            decoded_at: d.decoded_at,
            decode_time: d.decode_time,
            associate_time: t.elapsed(),
        };
        if tx.send(Work::Frame(msg)).is_err() {
            break;
        }
    }
}

/// Lowers the calling thread's scheduling priority to nice 10 (Linux, where nice values are
/// per thread; elsewhere a no-op). Used by real-time replay's solve pool: a snapshot is
/// background work, the per-frame stages must not wait for it. Failure is ignored (the
/// thread keeps its priority).
pub(super) fn lower_thread_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: `gettid` and `setpriority` take plain integers and touch no memory of ours;
    // `PRIO_PROCESS` with a thread id sets that thread's nice value on Linux.
    unsafe {
        let tid = libc::gettid();
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 10);
    }
}

/// Whether pose `b` is within `r`'s bounds of pose `a`.
pub(super) fn is_redundant(a: &Pose, b: &Pose, r: &RedundancyOptions) -> bool {
    let moved = a.centre().distance(b.centre());
    let rel = a.rotation().transpose() * b.rotation();
    let cos = ((rel.x_axis.x + rel.y_axis.y + rel.z_axis.z - 1.0) * 0.5).clamp(-1.0, 1.0);
    moved <= r.max_translation_m && cos.acos().to_degrees() <= r.max_rotation_deg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn redundancy_bounds_translation_and_rotation() {
        use crate::camera::Pose;
        use glam::Vec3;
        let r = RedundancyOptions::default();
        let a = Pose::look_at(Vec3::ZERO, Vec3::new(0.0, 1.0, 0.0), Vec3::Z).unwrap();
        let moved = |d: f32| Pose::look_at(Vec3::new(d, 0.0, 0.0), Vec3::new(d, 1.0, 0.0), Vec3::Z).unwrap();
        // Turned by `deg` about the up axis, from the same place.
        let turned = |deg: f32| {
            let t = deg.to_radians();
            Pose::look_at(Vec3::ZERO, Vec3::new(t.sin(), t.cos(), 0.0), Vec3::Z).unwrap()
        };
        assert!(is_redundant(&a, &a, &r));
        assert!(is_redundant(&a, &moved(0.04), &r));
        assert!(!is_redundant(&a, &moved(0.06), &r));
        assert!(is_redundant(&a, &turned(2.9), &r));
        assert!(!is_redundant(&a, &turned(3.1), &r));
        assert!(!is_redundant(&a, &turned(180.0), &r));
    }
}
