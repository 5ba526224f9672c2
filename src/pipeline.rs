//! The streaming pipeline: a sequence replayed through a chain of threads into published
//! material snapshots.
//!
//! ```text
//!  source ─[info]─► decode ─[Frame]─► associate ─[observations]─► accumulate ─[state]─► solve ─[snapshot]─► publish ─► files
//!  (frame_info,     (PixelPlan,       (observe_planned,            (owns RadianceField,   (owns the         (Publisher:    + subscribers
//!   realtime         redundant-frame  rayon)                       IrradianceOperator,    snapshot          materials.json,
//!   pacing,          policy; read the                              ObjectBrdfFits; per-   history; albedo,  albedo.ply)
//!   holdout, drops)  planned rows;                                 frame ray budgets)     BRDF fits)          ▲
//!                    skip + count                                        ▲──[verdicts]───────┘
//!                    bad frames)
//! ```
//!
//! **Ownership.** Each piece of mutable state has one owning thread: the source owns the
//! frame cursor and the drop count, decode its skip counts and the last fully observed pose
//! (redundant-frame decisions), accumulate the estimator state (radiance field, irradiance operator,
//! per-object BRDF fits) and the per-frame timings, solve what carries from one snapshot to
//! the next (version, emitters), publish the output
//! folder and the subscriber list. What crosses threads is a message (a frame, its
//! observations, a solve verdict) or an immutable value in an `Arc` (an estimator state, a
//! [`MaterialSnapshot`]). Channels between the per-frame stages are bounded crossbeam
//! channels of [`ReplayOptions::channel_capacity`] slots; states, verdicts and snapshots
//! (a few per second) go over unbounded ones. **Shutdown** is the senders being dropped:
//! the source finishes, its sender drops, every stage drains its input and ends, dropping
//! its own sender in turn. No stage polls or spins.
//!
//! **Per-frame work is bounded**, so that a frame's cost does not depend on how much of
//! the scene is new: at most [`ObserveOptions::pixel_budget`] pixels are cast (a keyed
//! regular grid, [`PixelPlan`]; decided by decode before it reads the frame, so that with
//! [`ObserveOptions::bands`] it decodes only the compressed blocks holding them), at most [`ReplayOptions::new_element_rays_per_frame`] rays for the
//! irradiance of newly seen elements (what does not fit waits for later frames) and
//! [`ReplayOptions::irradiance_rays_per_frame`] more (radiosity rays of unobserved elements,
//! refinement where the irradiance is most uncertain), and
//! [`ReplayOptions::brdf_rays_per_frame`] BRDF rays, shared equally by the objects in the
//! frame whose fits still take offers; what an object's offers leave of its share tops up
//! the directions of its stored observations when the last applied verdict found it glossy
//! ([`ObjectBrdfFit::top_up`]), and at the end of the stream every glossy object's stored
//! observations are topped up to [`BrdfFitOptions::max_samples_per_lobe`].
//! The snapshot's own work (gathering, albedo, BRDF fits, per-vertex albedo) runs on the
//! solve stage, off the per-frame path: accumulate hands it a clone of its state every
//! [`ReplayOptions::publish_every`] frames (cheap: the BRDF reservoirs share their cached
//! samples) and goes on with the next frame.
//!
//! **Skipped work.** Pixels flagged clipped or invalid, or not finite, cast no ray (counted
//! in [`PixelMetrics`]). A frame whose pose is within [`ReplayOptions::redundant`]'s bounds
//! of the last fully observed one is observed with a fraction of the pixels (counted in
//! [`FrameCounts::redundant`]); what it observes is still offered to the BRDF fits of
//! objects not found diffuse (a highlight moves with the smallest camera motion). An object a snapshot
//! found diffuse on enough observations is no longer offered to its BRDF fit
//! ([`ReplayOptions::skip_diffuse_after`], listed in [`Metrics::diffuse_objects_frozen`]),
//! takes no share of the BRDF rays, and gets no top-ups: only objects found glossy do.
//! Elements whose irradiance reached its target error get no more rays.
//!
//! **Drop policy (real-time mode).** The source releases frame `i` at its capture time
//! (`timestamp_i - timestamp_0` after the start) and never blocks: it `try_send`s to decode,
//! and when decode's channel is full the frame that does not fit (the newest one) is
//! dropped and counted in [`FrameCounts::dropped`]. Frames already queued are never
//! discarded, so the pipeline works on a backlog at most `channel_capacity` frames deep per
//! stage. Later per-frame stages apply back-pressure with blocking sends (only the source
//! drops), so a slow accumulate fills the queues upstream until the source starts
//! dropping. Solve takes the newest state waiting and skips older ones (counted in
//! [`Metrics::states_superseded`]); the last state is always solved and published. Offline
//! (the default) the source sends with a blocking `send`, nothing is dropped and every
//! state is solved.
//!
//! **Skips.** A frame whose pose is bad, whose file is missing or undecodable, or whose
//! image has the wrong size is skipped by decode with a logged warning naming the file, and
//! counted by [`SkipReason`]; so are held-out frames (at the source, never decoded). The
//! run goes on. Frames in = used + skipped + dropped.
//!
//! **Determinism.** Every per-frame stage is one thread over FIFO channels, so accumulate
//! integrates frames in index order. All randomness is keyed by the seed and stable ids
//! (frame, element, object), budgets are counted in rays and pixels (never in time), and
//! data-parallel loops (rayon, on the pipeline's own pool of [`ReplayOptions::threads`])
//! collect in a fixed order; BRDF offers run in parallel across objects but in frame order
//! within each. The one feedback from solve to accumulate (which objects are diffuse) is
//! applied offline at a fixed point: when handing over state `n`, accumulate first waits
//! for the verdict on state `n - 1`. An offline replay therefore gives bit-identical
//! materials whatever the thread count. Timings never enter a snapshot.
//!
//! **Latency** of a frame is measured from the moment its decoded pixels are in memory
//! (an `Instant` carried in the message) to the moment its observations are integrated by
//! accumulate (before its irradiance work and any hand-over). Each stage also measures its
//! own time per frame.
//!
//! **Working coordinates.** A mesh far from the world origin (georeferenced, or a SLAM map
//! that drifted: [`Mesh::working_origin`] is non-zero) is estimated in coordinates moved
//! to its own centre: associate moves each frame's pose by the same offset before casting
//! its pixels, and mask boxes move with them. Ray offsets and the hit precision then follow
//! the scene's size, not its distance from the origin (measured at 1e4 m: every albedo 1.1 %
//! low before, tests/stress_geometry.rs). Snapshots and every output carry the mesh as it
//! was given, in world coordinates.
//!
//! **Per-vertex albedo** (for `albedo.ply`): for each triangle and each of its corners, the
//! element of the triangle touching that corner contributes its albedo weighted by its area;
//! a vertex's albedo is the weighted mean over its triangles. Vertices with no estimated
//! element around them take their object's albedo; emitters' vertices are 0 (emitters have
//! no albedo). The per-vertex confidence is the same weighted mean of the elements' albedo
//! confidence (0 where no element around the vertex was estimated, and on emitters).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, unbounded, Receiver, Sender, TrySendError};
use glam::{DVec3, Vec3};
use serde::Serialize;

use crate::estimate::brdf_fit::{BrdfFitOptions, ObjectBrdfFit, PixelFootprint, SpecularObservation};
use crate::estimate::{
    observe_planned, solve_unobserved, AlbedoOptions, BandOptions, ElementOptions, FrameObservations,
    IrradianceOperator, IrradianceOptions, MaskBox, ObserveCounts, ObserveOptions, PixelPlan, RadianceField,
    RadianceOptions, SurfaceElements, UnobservedOptions,
};
use crate::frame::Frame;
use crate::io::sequence::{FrameInfo, SequenceReader};
use crate::mesh::Mesh;
use crate::publish::{write_atomic, CameraView, MaterialSnapshot, MaterialUncertainty, ObjectMaterial, Publisher};
use crate::raycast::RayCaster;
use crate::rng::Pcg32;
use crate::{Error, Result, Rgb};

/// Settings of a replay.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Release frames at the sequence's timestamps and drop those that do not fit (module
    /// docs). Default false: as fast as the stages take them, nothing dropped.
    pub realtime: bool,
    /// Seed of every random stream of the estimate.
    pub seed: u64,
    /// Leave every K-th frame out of estimation (frames `K-1, 2K-1, ...`), counted as
    /// skipped (holdout). `None` or `Some(0)`: no holdout.
    pub holdout_every: Option<usize>,
    /// Publish a snapshot every this many integrated frames, and always at the end.
    /// 0: only at the end.
    pub publish_every: usize,
    /// Replay only the first N frames of the sequence.
    pub max_frames: Option<usize>,
    /// Threads of the pipeline's rayon pool (data-parallel work inside stages); `None`:
    /// rayon's default (all cores).
    pub threads: Option<usize>,
    /// Slots of each bounded channel between stages. Default 2.
    pub channel_capacity: usize,
    /// Pixel selection (its seed is replaced by one derived from [`Self::seed`]).
    pub observe: ObserveOptions,
    /// Surface element size.
    pub elements: ElementOptions,
    /// Radiance field statistics (seed derived from [`Self::seed`]).
    pub radiance: RadianceOptions,
    /// Irradiance sampling (seed derived from [`Self::seed`]).
    pub irradiance: IrradianceOptions,
    /// Rays accumulate casts per frame, after integrating it, for the initial irradiance
    /// samples of newly observed elements; elements beyond it wait for later frames (and
    /// the end of the stream). `u64::MAX`: no bound.
    pub new_element_rays_per_frame: u64,
    /// Further irradiance rays per frame: radiosity rays of unobserved elements, then
    /// refinement where the irradiance is most uncertain.
    pub irradiance_rays_per_frame: u64,
    /// BRDF rays per frame: each object seen in the frame may keep offers (each casting
    /// [`ObjectBrdfFit::rays_per_observation`] rays) within an equal share of it. Early in a
    /// capture most offers are kept; once the reservoirs are full most are not (and cost
    /// nothing), so later frames offer more.
    pub brdf_rays_per_frame: u64,
    /// Per-object BRDF fit (seed derived from [`Self::seed`]).
    pub brdf: BrdfFitOptions,
    /// Most observations offered to each object's BRDF fit per frame (a keyed regular
    /// subsample when there are more).
    pub brdf_offers_per_object_per_frame: usize,
    /// Albedo estimate settings.
    pub albedo: AlbedoOptions,
    /// Object names by id, reported in `materials.json` when given.
    pub names: Option<BTreeMap<u32, String>>,
    /// Objects whose pixels are never used as observations (glass, mirrors, moving people;
    /// also how tests simulate surfaces a capture never saw). They still occlude and, being
    /// unobserved, are lit by the radiosity step.
    pub ignore_objects: Vec<u32>,
    /// World-space boxes whose surface points are never used as observations (a moving
    /// person, a mirror; also how tests simulate parts of a room a capture never saw). The
    /// masked surfaces still occlude and, being unobserved, are lit by the radiosity step.
    pub mask_boxes: Vec<MaskBox>,
    /// Rays per unobserved element (of objects partly or never observed), for the
    /// radiosity step that solves for their light (`estimate::unobserved`). 0 disables it:
    /// unobserved elements of observed objects then take their object's mean radiance, and
    /// objects never observed are black.
    pub unobserved_samples: u32,
    /// Frames that add little: a pose within these bounds of the last frame observed in full
    /// sees the surfaces that frame just observed, from nearly the same directions. Such a
    /// frame is observed with a fraction of the pixel budget (its radiance still counts; its
    /// BRDF share tops up the stored observations, and its own observations are offered to
    /// the fits only with [`RedundancyOptions::offer_brdf`]). `None`: every frame gets full
    /// work.
    pub redundant: Option<RedundancyOptions>,
    /// Stop offering observations to the BRDF fit of an object a snapshot found diffuse
    /// with at least `skip_diffuse_after` observations in its reservoir: it keeps being
    /// reported diffuse, and its rays are saved. Offline, accumulate applies the verdict of
    /// the snapshot before the one it hands over (waiting for it if needed), so the result
    /// does not depend on thread timing; in real time whatever verdicts have arrived. 0
    /// disables the skip.
    pub skip_diffuse_after: usize,
    /// Test hook: extra time accumulate spends on each frame (simulates a slow estimator).
    pub extra_delay_per_frame: Duration,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            realtime: false,
            seed: 1,
            holdout_every: None,
            publish_every: 10,
            max_frames: None,
            threads: None,
            channel_capacity: 2,
            observe: ObserveOptions::default(),
            elements: ElementOptions::default(),
            radiance: RadianceOptions::default(),
            irradiance: IrradianceOptions::default(),
            new_element_rays_per_frame: u64::MAX,
            irradiance_rays_per_frame: 20_000,
            brdf_rays_per_frame: 120_000,
            brdf: BrdfFitOptions::default(),
            brdf_offers_per_object_per_frame: 128,
            albedo: AlbedoOptions::default(),
            names: None,
            ignore_objects: Vec::new(),
            mask_boxes: Vec::new(),
            unobserved_samples: 32,
            redundant: Some(RedundancyOptions::default()),
            skip_diffuse_after: 1500,
            extra_delay_per_frame: Duration::ZERO,
        }
    }
}

/// Presets of the per-frame work budgets ([`ReplayOptions::with_budget`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Budget {
    /// The defaults: every pixel of frames up to 200 000 pixels, rays enough for the
    /// converged estimate of a recorded sequence replayed as fast as possible.
    #[default]
    Full,
    /// What keeps a 1200x680 30 fps stream in real time on a 2-core machine with decoding
    /// (measured by `cargo bench --bench realtime`): 3000 pixels in bands of rows (so that
    /// decode skips about 6/7 of a PIZ frame's blocks, [`BandOptions`]), 6000 + 3000
    /// irradiance rays and 8000 BRDF rays per frame of 8 directions per lobe (as offline),
    /// a snapshot every 30
    /// frames (one a second). A 30 fps stream
    /// has ten times the frames of a sparse recording, so the estimate gathers similar
    /// totals.
    Realtime,
    /// [`Budget::Full`] with every observation of every frame offered to the BRDF fits
    /// (no per-frame cap on offers or BRDF rays) and reservoirs of
    /// [`THOROUGH_RESERVOIR`] observations. What limits the fit of a small sharp-lobed
    /// object in a short recording is the number of its observations the fit keeps, not
    /// their directions: `full` keeps about 70 per object and frame. On the loft test scene
    /// (20 frames of 128x96; ball roughness 0.15, specular 0.8), seeds 1-8: `full` keeps
    /// 1 357 observations of the ball and 2 of 8 fits are within roughness 0.05 and specular
    /// 0.15 (0.07-0.24 / 0.59-1.00); `thorough` keeps 6 000 and 8 of 8 are (0.11-0.18 /
    /// 0.70-0.86), in 3-4x the replay time. Memory: up to 6 000 x 12 x 32 cached samples
    /// (55 MB) per glossy object.
    Thorough,
}

/// Observations kept per object by [`Budget::Thorough`] (twice the default reservoir).
pub const THOROUGH_RESERVOIR: usize = 6000;

impl ReplayOptions {
    /// These options with the per-frame budgets of `budget`.
    pub fn with_budget(mut self, budget: Budget) -> Self {
        match budget {
            Budget::Full => {
                let d = ReplayOptions::default();
                self.observe.pixel_budget = d.observe.pixel_budget;
                self.observe.bands = d.observe.bands;
                self.irradiance_rays_per_frame = d.irradiance_rays_per_frame;
                self.new_element_rays_per_frame = d.new_element_rays_per_frame;
                self.brdf_rays_per_frame = d.brdf_rays_per_frame;
                self.brdf_offers_per_object_per_frame = d.brdf_offers_per_object_per_frame;
                self.brdf.samples_per_lobe = d.brdf.samples_per_lobe;
                self.publish_every = d.publish_every;
            }
            Budget::Realtime => {
                self.observe.pixel_budget = 3000;
                self.observe.bands = Some(BandOptions::default());
                self.new_element_rays_per_frame = 6_000;
                self.irradiance_rays_per_frame = 3_000;
                self.brdf_rays_per_frame = 8_000;
                self.brdf_offers_per_object_per_frame = 32;
                self.brdf.samples_per_lobe = 8;
                self.publish_every = 30;
            }
            Budget::Thorough => {
                self = self.with_budget(Budget::Full);
                self.brdf_rays_per_frame = u64::MAX;
                self.brdf_offers_per_object_per_frame = usize::MAX;
                self.brdf.reservoir = THOROUGH_RESERVOIR;
            }
        }
        self
    }
}

/// When a frame counts as redundant ([`ReplayOptions::redundant`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RedundancyOptions {
    /// Largest camera displacement from the last fully observed frame, metres.
    pub max_translation_m: f32,
    /// Largest rotation from the last fully observed frame, degrees.
    pub max_rotation_deg: f32,
    /// Pixel budget of a redundant frame, as a fraction of [`ObserveOptions::pixel_budget`].
    pub pixel_fraction: f32,
    /// Offer a redundant frame's observations to the BRDF fits (of objects not found
    /// diffuse). Default false: a redundant frame sees what the last full frame saw from
    /// nearly the same direction, so its observations add little that the top-ups of the
    /// stored ones do not (the frame's BRDF share goes to top-ups either way). On the
    /// 300-frame 1200x680 walk (`cargo bench --bench skips`, 152 redundant frames) the
    /// offers cost 1.2-1.4x the replay's time for errors equal within the seeds' spread
    /// (seeds 1-4). Before the top-ups existed they were worth it (specular error 0.010
    /// with them, 0.034 without).
    pub offer_brdf: bool,
}

impl Default for RedundancyOptions {
    /// 5 cm, 3 degrees (at 30 fps: every other frame of a camera moving at 0.75 m/s and
    /// turning at 45 degrees per second), 1/16 of the pixels.
    fn default() -> Self {
        RedundancyOptions {
            max_translation_m: 0.05,
            max_rotation_deg: 3.0,
            pixel_fraction: 1.0 / 16.0,
            offer_brdf: false,
        }
    }
}

/// Why a frame was not integrated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SkipReason {
    /// Left out on purpose (`holdout_every`).
    Holdout,
    /// The trajectory holds no usable pose for it (malformed or non-finite line).
    BadPose,
    /// The frame's image file does not exist.
    MissingFile,
    /// The image file could not be decoded.
    CorruptFile,
    /// The image's size differs from the sequence's intrinsics (live: the payload length
    /// or the intrinsics are wrong).
    WrongSize,
    /// Live: an unknown pixel or depth format.
    UnknownFormat,
    /// Live: a frame index not above the previous one of its stream.
    OutOfOrder,
    /// Live: the producer disconnected (or the server shut down) before the frame's
    /// payload was complete.
    Incomplete,
}

/// What happened to the frames of a run. `frames_in = used + skipped + dropped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FrameCounts {
    /// Frames the source read from the sequence.
    pub frames_in: u64,
    /// Frames integrated into the estimate.
    pub used: u64,
    /// Frames skipped, total.
    pub skipped: u64,
    /// Skipped frames by reason.
    pub skipped_by_reason: BTreeMap<SkipReason, u64>,
    /// Frames dropped by the real-time source because decode's channel was full.
    pub dropped: u64,
    /// Of the used frames, those observed with the reduced work of a redundant frame
    /// ([`ReplayOptions::redundant`]).
    pub redundant: u64,
}

/// Durations recorded per frame, in bounded memory whatever the length of the capture: the
/// values themselves up to [`Timings::EXACT`] of them, then a histogram of logarithmic bins
/// 1 % wide (1 us to about 2.4 hours; outside, the end bins) into which the kept values move.
/// Count, mean and maximum stay exact; percentiles are exact (nearest rank) while the values
/// are kept and within 1 % after.
#[derive(Clone, Debug, Default)]
pub struct Timings {
    exact: Vec<Duration>,
    bins: Vec<u64>,
    count: usize,
    sum_ms: f64,
    max_ms: f64,
}

impl Timings {
    /// Values kept exactly before the histogram takes over (32 KiB).
    pub const EXACT: usize = 4096;
    /// Bins of the histogram: `1.01^k` microseconds.
    const BINS: usize = 2300;

    /// Records one duration.
    pub fn push(&mut self, d: Duration) {
        let ms = d.as_secs_f64() * 1e3;
        self.count += 1;
        self.sum_ms += ms;
        self.max_ms = self.max_ms.max(ms);
        if self.bins.is_empty() {
            self.exact.push(d);
            if self.exact.len() > Self::EXACT {
                self.bins = vec![0; Self::BINS];
                for d in std::mem::take(&mut self.exact) {
                    self.bins[Self::bin(d.as_secs_f64() * 1e3)] += 1;
                }
            }
        } else {
            self.bins[Self::bin(ms)] += 1;
        }
    }

    /// Durations recorded.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    fn bin(ms: f64) -> usize {
        let us = (ms * 1e3).max(1.0);
        ((us.ln() / 1.01f64.ln()) as usize).min(Self::BINS - 1)
    }

    /// The geometric centre of bin `k`, milliseconds.
    fn bin_value(k: usize) -> f64 {
        1.01f64.powf(k as f64 + 0.5) * 1e-3
    }
}

impl Extend<Duration> for Timings {
    fn extend<I: IntoIterator<Item = Duration>>(&mut self, iter: I) {
        for d in iter {
            self.push(d);
        }
    }
}

/// Percentiles of a set of durations, milliseconds (nearest rank).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// How many values.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl Percentiles {
    /// Percentiles of recorded timings (exact while they keep their values, [`Timings`]).
    pub fn of_timings(t: &Timings) -> Self {
        if t.bins.is_empty() {
            return Self::of(&t.exact);
        }
        let at = |q: f64| {
            let rank = ((q * t.count as f64).ceil() as u64).clamp(1, t.count as u64);
            let mut seen = 0;
            for (k, &n) in t.bins.iter().enumerate() {
                seen += n;
                if seen >= rank {
                    return Timings::bin_value(k).min(t.max_ms);
                }
            }
            t.max_ms
        };
        Percentiles {
            count: t.count,
            p50: at(0.5),
            p95: at(0.95),
            p99: at(0.99),
            max: t.max_ms,
            mean: t.sum_ms / t.count as f64,
        }
    }

    /// Percentiles of `d` (all zero when empty).
    pub fn of(d: &[Duration]) -> Self {
        if d.is_empty() {
            return Percentiles::default();
        }
        let mut ms: Vec<f64> = d.iter().map(|x| x.as_secs_f64() * 1e3).collect();
        ms.sort_by(f64::total_cmp);
        let at = |q: f64| ms[((q * ms.len() as f64).ceil() as usize).clamp(1, ms.len()) - 1];
        Percentiles {
            count: ms.len(),
            p50: at(0.5),
            p95: at(0.95),
            p99: at(0.99),
            max: ms[ms.len() - 1],
            mean: ms.iter().sum::<f64>() / ms.len() as f64,
        }
    }
}

/// Per-frame latency and the time each stage spent per frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LatencyMetrics {
    /// Decoded pixels in memory -> observations integrated.
    pub overall: Percentiles,
    /// Reading and decoding a frame (its planned rows), outside the latency window.
    pub decode: Percentiles,
    /// `observe_planned` per frame (the pixel rays).
    pub associate: Percentiles,
    /// Integration per frame (radiance field, new irradiance elements, BRDF offers).
    pub accumulate: Percentiles,
    /// Solving one snapshot (gather with the radiosity step, albedo, BRDF fits), on the
    /// solve stage.
    pub snapshot: Percentiles,
    /// Handing the estimator state from accumulate to solve (a clone).
    pub handoff: Percentiles,
    /// Writing one snapshot to disk.
    pub publish: Percentiles,
    /// Decoded pixels in memory (received from the network, for a live run) -> the first
    /// snapshot holding the frame written to disk: how stale the published materials are.
    pub to_snapshot: Percentiles,
}

/// Rays cast and Monte Carlo samples drawn during a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RayMetrics {
    /// Pixel centre rays (exact).
    pub observe_centre: u64,
    /// Pixel corner rays of the edge test (an upper bound: four per front-facing hit).
    pub observe_corner_max: u64,
    /// Irradiance rays (one per Monte Carlo sample).
    pub irradiance: u64,
    /// BRDF-fit rays (one per Monte Carlo sample).
    pub brdf: u64,
    /// Sum of the above.
    pub total: u64,
    /// Monte Carlo samples: irradiance + BRDF.
    pub monte_carlo_samples: u64,
    /// Irradiance samples held in the cache at the end (cosine hits and next-event
    /// samples; refinement stops at `IrradianceOptions::max_cached_samples`).
    pub irradiance_cached_samples: u64,
}

/// Everything `metrics.json` holds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// Frame accounting.
    pub frames: FrameCounts,
    /// Latency and per-stage times.
    pub latency_ms: LatencyMetrics,
    /// Ray and sample counts.
    pub rays: RayMetrics,
    /// What the integrated frames' pixels became.
    pub pixels: PixelMetrics,
    /// Snapshots published.
    pub snapshots: u64,
    /// Real time: estimator states not solved because a newer one was already waiting.
    pub states_superseded: u64,
    /// Objects whose BRDF fit stopped because a snapshot found them diffuse
    /// ([`ReplayOptions::skip_diffuse_after`]), with the frame count at which it stopped.
    pub diffuse_objects_frozen: BTreeMap<u32, u64>,
    /// Wall time of the run, seconds.
    pub wall_time_s: f64,
    /// Integrated frames per second of wall time.
    pub frames_per_second: f64,
    /// Real-time mode.
    pub realtime: bool,
    /// Threads of the rayon pool.
    pub threads: usize,
    /// A live run: what the network side counted (absent for a replay).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ingest: Option<IngestMetrics>,
}

/// Pixel outcomes over all integrated frames (see [`ObserveCounts`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PixelMetrics {
    /// Selected pixels.
    pub selected: u64,
    /// Became observations.
    pub observed: u64,
    /// Dropped: clipped, invalid or non-finite.
    pub flagged: u64,
    /// Dropped: missed the mesh.
    pub miss: u64,
    /// Dropped: back faces.
    pub back_facing: u64,
    /// Dropped: footprint on an edge.
    pub edge: u64,
}

/// Progress of a run, sent by accumulate after each integrated frame (for progress bars
/// and live views; nothing in it feeds back into the estimate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Frames of the sequence gone past (last integrated index + 1).
    pub frames_seen: u64,
    /// Frames integrated so far.
    pub frames_used: u64,
    /// The integrated frame's camera (world coordinates).
    pub view: CameraView,
    /// The frame's latency: from its pixels in memory to its observations integrated.
    pub latency: Duration,
    /// Pixel observations the frame contributed.
    pub observations: u64,
}

/// The outcome of [`Replay::run`].
#[derive(Clone, Debug)]
pub struct ReplayReport {
    /// What was written to `metrics.json`.
    pub metrics: Metrics,
    /// The final snapshot.
    pub snapshot: Arc<MaterialSnapshot>,
}

/// Where a run's frames come from.
enum Input {
    /// A recorded sequence, read by the source and decode stages.
    Sequence(Box<dyn SequenceReader>),
    /// Frames received over the network ([`crate::live`]).
    Live(LiveInput),
}

/// The receiving end of a live stream: what the network reader hands the pipeline, and
/// the counts it keeps (merged into `metrics.json` when the run ends).
pub struct LiveInput {
    /// Messages from the network reader, in arrival order. The run ends when every sender
    /// is dropped.
    pub messages: Receiver<LiveMessage>,
    /// What the network reader counted; read once the channel has disconnected.
    pub ingest: Arc<std::sync::Mutex<IngestMetrics>>,
}

/// A message from the network reader to the pipeline.
pub enum LiveMessage {
    /// A frame, validated ([`crate::io::wire::FrameHeader::validate`]) but not yet decoded.
    Frame(Box<ReceivedFrame>),
    /// A producer's stream ended (end-of-stream message, disconnect or shutdown): publish
    /// what was estimated so far.
    EndOfStream,
}

/// A frame as it came off the wire.
pub struct ReceivedFrame {
    /// The pipeline's frame index (the producer's, offset past earlier streams').
    pub index: u64,
    /// The validated header.
    pub header: crate::io::wire::ValidHeader,
    /// Colour then depth, as sent.
    pub payload: Vec<u8>,
    /// When the last payload byte was in memory: the start of the latency window.
    pub received_at: Instant,
}

/// What the network side of a live run counted (`metrics.json` field `ingest`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct IngestMetrics {
    /// Connections accepted by the listener.
    pub connections: u64,
    /// Streams (producers) that were accepted with a Welcome.
    pub streams: u64,
    /// Connections refused (another producer streaming, a bad first message, shutdown).
    pub refused_connections: u64,
    /// Connections closed for a protocol error (bad magic, wrong header size, unknown
    /// message kind, oversized payload, garbage).
    pub protocol_errors: u64,
    /// Streams that ended without an end-of-stream message (disconnect, timeout, shutdown).
    pub disconnects: u64,
    /// Frame headers received (each is then queued, dropped, rejected or incomplete).
    pub frames_in: u64,
    /// Frames queued for the pipeline.
    pub queued: u64,
    /// Frames dropped because the pipeline's queue was full (live streams).
    pub dropped: u64,
    /// Frames rejected, by reason.
    pub rejected: BTreeMap<SkipReason, u64>,
    /// Bytes read from producers.
    pub bytes_in: u64,
}

/// A replay of a sequence through the pipeline, set up and then run once.
pub struct Replay {
    input: Input,
    mesh: Arc<Mesh>,
    out: PathBuf,
    opts: ReplayOptions,
    subscribers: Vec<Sender<Arc<MaterialSnapshot>>>,
    progress: Vec<Sender<Progress>>,
}

impl Replay {
    /// A replay of `seq` over `mesh` into folder `out`.
    pub fn new(seq: Box<dyn SequenceReader>, mesh: Mesh, out: &Path, opts: ReplayOptions) -> Self {
        Self::with_input(Input::Sequence(seq), mesh, out, opts)
    }

    fn with_input(input: Input, mesh: Mesh, out: &Path, opts: ReplayOptions) -> Self {
        Replay {
            input,
            mesh: Arc::new(mesh),
            out: out.to_path_buf(),
            opts,
            subscribers: Vec::new(),
            progress: Vec::new(),
        }
    }

    /// A run over frames received live ([`crate::live`]) instead of a sequence. The
    /// options' `realtime` chooses the semantics of solve and of the diffuse verdicts (module
    /// docs); the source's pacing, `holdout_every` and `max_frames` do not apply (a live
    /// run takes what the producers send).
    pub fn live(input: LiveInput, mesh: Mesh, out: &Path, opts: ReplayOptions) -> Self {
        Self::with_input(Input::Live(input), mesh, out, opts)
    }

    /// A receiver of every snapshot published (after it is on disk).
    pub fn subscribe(&mut self) -> Receiver<Arc<MaterialSnapshot>> {
        let (s, r) = crate::publish::subscription();
        self.subscribers.push(s);
        r
    }

    /// A receiver of [`Progress`] messages; it disconnects when the run ends.
    pub fn progress(&mut self) -> Receiver<Progress> {
        let (s, r) = unbounded();
        self.progress.push(s);
        r
    }

    /// Runs the pipeline to the end of the sequence: writes the snapshots, then
    /// `metrics.json`, and returns the metrics and the final snapshot. Bad frames are
    /// skipped and counted; errors are only those that stop every output (the output
    /// folder cannot be written, a stage panicked).
    pub fn run(self) -> Result<ReplayReport> {
        let start = Instant::now();
        let Replay {
            input,
            mesh,
            out,
            opts,
            subscribers,
            progress,
        } = self;
        let mut pool = rayon::ThreadPoolBuilder::new();
        if let Some(n) = opts.threads {
            pool = pool.num_threads(n);
        }
        let pool = pool
            .thread_name(|i| format!("matfusion-rayon-{i}"))
            .build()
            .map_err(|e| Error::Invalid(format!("rayon pool: {e}")))?;
        let threads = pool.current_num_threads();
        // Working coordinates (module docs): the estimate runs on the mesh and poses moved by
        // `-origin`; snapshots carry the mesh as given.
        let origin = mesh.working_origin();
        let world_mesh = mesh;
        let (mesh, opts) = if origin == Vec3::ZERO {
            (world_mesh.clone(), opts)
        } else {
            let mut o = opts;
            for b in &mut o.mask_boxes {
                b.min -= origin;
                b.max -= origin;
            }
            (Arc::new(world_mesh.translated(-origin)), o)
        };
        let caster = pool.install(|| RayCaster::new(&mesh));
        let elements = Arc::new(SurfaceElements::new(&mesh, &opts.elements));
        let mut publisher = Publisher::new(&out, subscribers)?;
        let cap = opts.channel_capacity.max(1);
        let (info_tx, info_rx) = bounded::<FrameInfo>(cap);
        let (frame_tx, frame_rx) = bounded::<Work<Decoded>>(cap);
        let (obs_tx, obs_rx) = bounded::<Work<Associated>>(cap);
        let (state_tx, state_rx) = unbounded::<HandOff>();
        let (verdict_tx, verdict_rx) = unbounded::<Verdict>();
        let (snap_tx, snap_rx) = unbounded::<(Arc<MaterialSnapshot>, Vec<Instant>)>();
        // Real time: snapshots are solved on a pool of their own (one thread, at a lower
        // scheduling priority), so that a snapshot never holds up the per-frame stages: they
        // take the cores first and the snapshot the time left. Offline they share the
        // pipeline's pool.
        let solve_pool = if opts.realtime {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(1)
                    .thread_name(|i| format!("matfusion-solve-{i}"))
                    .start_handler(|_| lower_thread_priority())
                    .build()
                    .map_err(|e| Error::Invalid(format!("rayon pool: {e}")))?,
            )
        } else {
            None
        };

        let (seq, live) = match &input {
            Input::Sequence(seq) => (Some(seq.as_ref()), None),
            Input::Live(l) => (None, Some(l)),
        };
        let (assoc, src, dec, acc, solve, publ) = std::thread::scope(|s| {
            let o = &opts;
            let (src, dec) = if let Some(seq) = seq {
                let src = std::thread::Builder::new()
                    .name("source".into())
                    .spawn_scoped(s, move || source_stage(seq, o, info_tx))
                    .expect("spawn source");
                let dec = std::thread::Builder::new()
                    .name("decode".into())
                    .spawn_scoped(s, move || decode_stage(seq, o, info_rx, frame_tx))
                    .expect("spawn decode");
                (Some(src), dec)
            } else {
                drop((info_tx, info_rx));
                let rx = live.expect("live input").messages.clone();
                let dec = std::thread::Builder::new()
                    .name("decode".into())
                    .spawn_scoped(s, move || live_decode_stage(o, rx, frame_tx))
                    .expect("spawn decode");
                (None, dec)
            };
            let (mesh_a, caster_a, pool_a) = (&*mesh, &caster, &pool);
            let associate = std::thread::Builder::new()
                .name("associate".into())
                .spawn_scoped(s, move || {
                    associate_stage(mesh_a, caster_a, pool_a, o, origin, frame_rx, obs_tx)
                })
                .expect("spawn associate");
            let state = Accumulator::new(mesh.clone(), &caster, elements.clone(), o, verdict_rx);
            let pool_b = &pool;
            let acc = std::thread::Builder::new()
                .name("accumulate".into())
                .spawn_scoped(s, move || state.run(pool_b, obs_rx, state_tx, progress))
                .expect("spawn accumulate");
            let solver = Solver::new(world_mesh.clone(), elements.clone(), o);
            let pool_c = solve_pool.as_ref().unwrap_or(&pool);
            let solve = std::thread::Builder::new()
                .name("solve".into())
                .spawn_scoped(s, move || solver.run(pool_c, state_rx, snap_tx, verdict_tx))
                .expect("spawn solve");
            let publ = std::thread::Builder::new()
                .name("publish".into())
                .spawn_scoped(s, move || publish_stage(&mut publisher, snap_rx))
                .expect("spawn publish");
            let join = |name: &str| Error::Invalid(format!("pipeline stage {name} panicked"));
            (
                associate.join().map_err(|_| join("associate")),
                src.map_or(
                    Ok(SourceStats {
                        frames_in: 0,
                        holdout: 0,
                        dropped: 0,
                    }),
                    |h| h.join().map_err(|_| join("source")),
                ),
                dec.join().map_err(|_| join("decode")),
                acc.join().map_err(|_| join("accumulate")),
                solve.join().map_err(|_| join("solve")),
                publ.join().map_err(|_| join("publish")),
            )
        });
        assoc?;
        let src = src?;
        let dec = dec?;
        let acc = acc?;
        let solve = solve?;
        let published = publ??;
        let snapshot = published
            .last
            .ok_or_else(|| Error::Invalid("no snapshot was published".into()))?;
        let publish_times = published.times;

        let mut skipped_by_reason = dec.skipped;
        if src.holdout > 0 {
            skipped_by_reason.insert(SkipReason::Holdout, src.holdout);
        }
        let ingest = live.map(|l| l.ingest.lock().map(|g| g.clone()).unwrap_or_default());
        let (frames_in, dropped) = match &ingest {
            Some(g) => {
                for (r, n) in &g.rejected {
                    *skipped_by_reason.entry(*r).or_default() += n;
                }
                (g.frames_in, g.dropped)
            }
            None => (src.frames_in, src.dropped),
        };
        let skipped = skipped_by_reason.values().sum();
        let wall = start.elapsed().as_secs_f64();
        let c = acc.counts;
        let rays = RayMetrics {
            observe_centre: c.selected as u64 - (c.clipped + c.invalid + c.non_finite) as u64,
            observe_corner_max: 4 * (c.observed + c.edge) as u64,
            irradiance: acc.irradiance_rays,
            brdf: acc.brdf_rays,
            total: 0,
            monte_carlo_samples: acc.irradiance_rays + acc.brdf_rays,
            irradiance_cached_samples: acc.cached_samples,
        };
        let rays = RayMetrics {
            total: rays.observe_centre + rays.observe_corner_max + rays.irradiance + rays.brdf,
            ..rays
        };
        let metrics = Metrics {
            frames: FrameCounts {
                frames_in,
                used: acc.used,
                skipped,
                skipped_by_reason,
                dropped,
                redundant: acc.redundant,
            },
            diffuse_objects_frozen: acc.frozen.clone(),
            latency_ms: LatencyMetrics {
                overall: Percentiles::of_timings(&acc.latency),
                decode: Percentiles::of_timings(&acc.decode),
                associate: Percentiles::of_timings(&acc.associate),
                accumulate: Percentiles::of_timings(&acc.accumulate),
                snapshot: Percentiles::of_timings(&solve.snapshot),
                handoff: Percentiles::of_timings(&acc.handoff),
                publish: Percentiles::of_timings(&publish_times),
                to_snapshot: Percentiles::of_timings(&published.to_snapshot),
            },
            rays,
            pixels: PixelMetrics {
                selected: c.selected as u64,
                observed: c.observed as u64,
                flagged: (c.clipped + c.invalid + c.non_finite) as u64,
                miss: c.miss as u64,
                back_facing: c.back_facing as u64,
                edge: c.edge as u64,
            },
            snapshots: publish_times.len() as u64,
            states_superseded: solve.superseded,
            wall_time_s: wall,
            frames_per_second: acc.used as f64 / wall.max(1e-9),
            realtime: opts.realtime,
            threads,
            ingest,
        };
        let text = serde_json::to_string_pretty(&metrics).expect("metrics serialise") + "\n";
        write_atomic(&out.join("metrics.json"), text.as_bytes())?;
        Ok(ReplayReport { metrics, snapshot })
    }
}

/// Reads a mesh for a replay. A mesh whose faces carry no `object_id` gets one object per
/// connected component (as [`crate::io::ply::read_ply`] does); the returned warning says so.
pub fn load_mesh(path: &Path) -> Result<(Mesh, Option<String>)> {
    let mesh = crate::io::ply::read_ply(path)?;
    let head = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let end = head
        .windows(10)
        .position(|w| w == b"end_header")
        .unwrap_or(head.len().min(65536));
    let header = String::from_utf8_lossy(&head[..end]);
    let mut in_face = false;
    let mut has_ids = false;
    for line in header.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["element", name, ..] => in_face = *name == "face",
            ["property", .., "object_id"] if in_face => has_ids = true,
            _ => {}
        }
    }
    let warning = (!has_ids).then(|| {
        format!(
            "mesh {} has no per-face object_id: using its {} connected components as objects",
            path.display(),
            mesh.object_ids().len()
        )
    });
    Ok((mesh, warning))
}

// ---------------------------------------------------------------------------------------
// Messages

/// What flows between the per-frame stages: a frame, or a request to publish what has been
/// integrated so far (a live stream ended).
enum Work<T> {
    Frame(T),
    Flush,
}

/// A decoded frame on its way to associate.
struct Decoded {
    frame: Frame,
    /// The pixels associate casts (decided before decoding, so that decode can skip the
    /// rows it does not need).
    plan: PixelPlan,
    /// Observed with the reduced budget of [`ReplayOptions::redundant`].
    redundant: bool,
    /// When the decoded pixels were in memory: the start of the latency window.
    decoded_at: Instant,
    decode_time: Duration,
}

/// A frame's observations on their way to accumulate.
struct Associated {
    obs: FrameObservations,
    /// The frame's camera, world coordinates (published as the snapshot's view).
    view: CameraView,
    /// Observed with the reduced budget of [`ReplayOptions::redundant`].
    redundant: bool,
    decoded_at: Instant,
    decode_time: Duration,
    associate_time: Duration,
}

// ---------------------------------------------------------------------------------------
// Stages

struct SourceStats {
    frames_in: u64,
    holdout: u64,
    dropped: u64,
}

/// Whether frame `index` (0-based, in sequence order) is left out by
/// [`ReplayOptions::holdout_every`]: frames K-1, 2K-1, ... (`None` or `Some(0)`: none). The
/// one rule replay, `render --holdout-every` and `evaluate` share.
pub fn is_held_out(index: usize, every: Option<usize>) -> bool {
    every.is_some_and(|k| k > 0 && (index + 1).is_multiple_of(k))
}

fn source_stage(seq: &dyn SequenceReader, opts: &ReplayOptions, tx: Sender<FrameInfo>) -> SourceStats {
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    let mut st = SourceStats {
        frames_in: 0,
        holdout: 0,
        dropped: 0,
    };
    let start = Instant::now();
    let t0 = seq.frame_info(0).map_or(0.0, |f| f.timestamp);
    for i in 0..n {
        let Some(info) = seq.frame_info(i) else { break };
        if opts.realtime {
            // Sleeping until a deadline, not polling: the frame's capture time.
            let due = start + Duration::from_secs_f64((info.timestamp - t0).max(0.0));
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        st.frames_in += 1;
        if is_held_out(i, opts.holdout_every) {
            st.holdout += 1;
            continue;
        }
        if opts.realtime {
            match tx.try_send(info.clone()) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    log::debug!("real-time: decode busy, frame {i} dropped");
                    st.dropped += 1;
                }
                Err(TrySendError::Disconnected(_)) => break,
            }
        } else if tx.send(info.clone()).is_err() {
            break;
        }
    }
    st
}

struct DecodeStats {
    skipped: BTreeMap<SkipReason, u64>,
}

/// Decode's choice of pixels per frame: the keyed plan, reduced for a redundant frame.
struct Planner {
    observe: ObserveOptions,
    redundant: Option<RedundancyOptions>,
    /// The pose of the last frame observed with the full budget (redundancy decisions).
    last_full: Option<crate::camera::Pose>,
}

impl Planner {
    fn new(opts: &ReplayOptions) -> Self {
        Planner {
            observe: ObserveOptions {
                seed: opts.seed,
                ..opts.observe
            },
            redundant: opts.redundant,
            last_full: None,
        }
    }

    /// The pixels to observe of frame `index` of `width x height` at `pose`, and whether the
    /// frame is redundant.
    fn plan(&self, index: u64, pose: &crate::camera::Pose, width: u32, height: u32) -> (PixelPlan, bool) {
        let redundant = match (&self.redundant, &self.last_full) {
            (Some(r), Some(p)) => is_redundant(p, pose, r),
            _ => false,
        };
        let frame_observe = match (&self.redundant, redundant) {
            (Some(r), true) => ObserveOptions {
                pixel_budget: ((self.observe.pixel_budget as f32 * r.pixel_fraction) as usize).max(1),
                ..self.observe
            },
            _ => self.observe,
        };
        (PixelPlan::new(width, height, index, &frame_observe), redundant)
    }

    /// A frame was decoded and goes on to be observed.
    fn used(&mut self, pose: crate::camera::Pose, redundant: bool) {
        if !redundant {
            self.last_full = Some(pose);
        }
    }
}

fn decode_stage(
    seq: &dyn SequenceReader,
    opts: &ReplayOptions,
    rx: Receiver<FrameInfo>,
    tx: Sender<Work<Decoded>>,
) -> DecodeStats {
    let mut st = DecodeStats {
        skipped: BTreeMap::new(),
    };
    let k = seq.intrinsics();
    let mut planner = Planner::new(opts);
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
        let (plan, redundant) = planner.plan(info.index, &pose, k.width, k.height);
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
                } else if matches!(&e, Error::Image { reason, .. } if reason.contains("intrinsics say")) {
                    SkipReason::WrongSize
                } else {
                    SkipReason::CorruptFile
                };
                log::warn!("frame {i} skipped ({reason:?}): {e}");
                *st.skipped.entry(reason).or_default() += 1;
            }
        }
    }
    st
}

/// Decode for a live run: the frames arrive validated with their payload in memory (the
/// latency window opens at their arrival); decode plans the pixels and converts the rows
/// the plan needs. Rejections were counted by the network reader.
fn live_decode_stage(opts: &ReplayOptions, rx: Receiver<LiveMessage>, tx: Sender<Work<Decoded>>) -> DecodeStats {
    let mut planner = Planner::new(opts);
    for m in rx {
        let msg = match m {
            LiveMessage::EndOfStream => Work::Flush,
            LiveMessage::Frame(f) => {
                let t = Instant::now();
                let k = f.header.intrinsics;
                let (plan, redundant) = planner.plan(f.index, &f.header.pose, k.width, k.height);
                let rows = (!plan.all_rows()).then(|| plan.rows());
                let frame = crate::io::wire::decode_frame(f.index, &f.header, &f.payload, rows);
                planner.used(f.header.pose, redundant);
                Work::Frame(Decoded {
                    frame,
                    plan,
                    redundant,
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
    }
}

fn associate_stage(
    mesh: &Mesh,
    caster: &RayCaster,
    pool: &rayon::ThreadPool,
    opts: &ReplayOptions,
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
        let mut obs = pool.install(|| observe_planned(&d.frame, mesh, caster, &d.plan, opts.observe.reject_edges));
        if !opts.ignore_objects.is_empty() {
            obs.observations
                .retain(|o| !opts.ignore_objects.contains(&mesh.face_object[o.triangle as usize]));
        }
        obs.drop_masked(mesh, &opts.mask_boxes);
        let msg = Associated {
            obs,
            view,
            redundant: d.redundant,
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
fn lower_thread_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: `gettid` and `setpriority` take plain integers and touch no memory of ours;
    // `PRIO_PROCESS` with a thread id sets that thread's nice value on Linux.
    unsafe {
        let tid = libc::gettid();
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 10);
    }
}

/// Whether pose `b` is within `r`'s bounds of pose `a`.
fn is_redundant(a: &crate::camera::Pose, b: &crate::camera::Pose, r: &RedundancyOptions) -> bool {
    let moved = a.centre().distance(b.centre());
    let rel = a.rotation().transpose() * b.rotation();
    let cos = ((rel.x_axis.x + rel.y_axis.y + rel.z_axis.z - 1.0) * 0.5).clamp(-1.0, 1.0);
    moved <= r.max_translation_m && cos.acos().to_degrees() <= r.max_rotation_deg
}

struct Published {
    /// Time to write each snapshot.
    times: Timings,
    /// Per integrated frame: its arrival to its first snapshot on disk.
    to_snapshot: Timings,
    last: Option<Arc<MaterialSnapshot>>,
}

fn publish_stage(publisher: &mut Publisher, rx: Receiver<(Arc<MaterialSnapshot>, Vec<Instant>)>) -> Result<Published> {
    let mut times = Timings::default();
    let mut to_snapshot = Timings::default();
    let mut last = None;
    let mut first_err = None;
    for (snap, arrivals) in rx {
        let t = Instant::now();
        match publisher.publish(&snap) {
            Ok(()) => {
                let done = Instant::now();
                times.push(done - t);
                to_snapshot.extend(arrivals.iter().map(|a| done - *a));
            }
            Err(e) => {
                log::error!("snapshot {} not published: {e}", snap.version);
                first_err.get_or_insert(e);
            }
        }
        last = Some(snap);
    }
    match first_err {
        Some(e) => Err(e),
        None => Ok(Published {
            times,
            to_snapshot,
            last,
        }),
    }
}

// ---------------------------------------------------------------------------------------
// Accumulate: the owner of the estimator state

struct AccumulateStats {
    used: u64,
    counts: ObserveCounts,
    irradiance_rays: u64,
    brdf_rays: u64,
    /// Samples in the irradiance cache at the end.
    cached_samples: u64,
    latency: Timings,
    decode: Timings,
    associate: Timings,
    accumulate: Timings,
    handoff: Timings,
    redundant: u64,
    /// Objects whose BRDF fit was frozen as diffuse (no longer offered observations), with
    /// the frame it happened at.
    frozen: BTreeMap<u32, u64>,
}

/// A snapshot's verdicts for accumulate: the objects whose fit may stop
/// ([`ReplayOptions::skip_diffuse_after`]), and those it found glossy (whose fits take
/// top-up directions, [`ObjectBrdfFit::top_up`]).
struct Verdict {
    diffuse: BTreeSet<u32>,
    glossy: BTreeSet<u32>,
}

/// The estimator state after some frame, owned by accumulate and handed to solve as a
/// clone. Cloning it is cheap next to a snapshot's work: radiance statistics, irradiance
/// hits and BRDF samples are shared copy-on-write.
#[derive(Clone)]
struct EstimatorState {
    field: RadianceField,
    irradiance: IrradianceOperator,
    /// Per object id, its BRDF fit.
    fits: Vec<(u32, ObjectBrdfFit)>,
    observations: BTreeMap<u32, u64>,
    frames_seen: u64,
    frames_used: u64,
    /// The camera of the last frame integrated.
    last_view: Option<CameraView>,
}

/// A state for solve, with the arrival times of the frames integrated since the previous
/// hand-over (for [`LatencyMetrics::to_snapshot`]; timings never enter a snapshot).
struct HandOff {
    state: Arc<EstimatorState>,
    arrivals: Vec<Instant>,
}

struct Accumulator<'a> {
    caster: &'a RayCaster,
    elements: Arc<SurfaceElements>,
    mesh: Arc<Mesh>,
    opts: &'a ReplayOptions,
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
}

impl<'a> Accumulator<'a> {
    fn new(
        mesh: Arc<Mesh>,
        caster: &'a RayCaster,
        elements: Arc<SurfaceElements>,
        opts: &'a ReplayOptions,
        verdicts: Receiver<Verdict>,
    ) -> Self {
        let radiance = RadianceOptions {
            seed: opts.seed ^ 0x5241_4449,
            ..opts.radiance
        };
        let irr = IrradianceOptions {
            seed: opts.seed ^ 0x4952_5241,
            ..opts.irradiance
        };
        let brdf = BrdfFitOptions {
            seed: opts.seed ^ 0x4252_4446,
            ..opts.brdf.clone()
        };
        let fits = mesh
            .object_ids()
            .into_iter()
            .map(|id| (id, ObjectBrdfFit::new(id, brdf.clone())))
            .collect();
        Accumulator {
            est: EstimatorState {
                field: RadianceField::new(elements.clone(), radiance),
                irradiance: IrradianceOperator::new(elements.clone(), irr),
                fits,
                observations: BTreeMap::new(),
                frames_seen: 0,
                frames_used: 0,
                last_view: None,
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
            },
            verdicts,
            states_sent: 0,
            verdicts_applied: 0,
            glossy: BTreeSet::new(),
            arrivals: Vec::new(),
        }
    }

    fn apply(&mut self, v: Verdict) {
        self.verdicts_applied += 1;
        for id in v.diffuse {
            self.stats.frozen.entry(id).or_insert(self.est.frames_seen);
        }
        self.glossy = v.glossy;
    }

    fn run(
        mut self,
        pool: &rayon::ThreadPool,
        rx: Receiver<Work<Associated>>,
        tx: Sender<HandOff>,
        progress: Vec<Sender<Progress>>,
    ) -> AccumulateStats {
        let every = self.opts.publish_every as u64;
        let mut dirty = false;
        let mut sent = false;
        for w in rx {
            let a = match w {
                Work::Frame(a) => a,
                Work::Flush => {
                    // A live stream ended: what it brought is published now (with the
                    // deferred irradiance work done), not at the next frame of another one.
                    self.await_verdicts(0);
                    let flushed = pool.install(|| self.complete_irradiance() + self.complete_brdf());
                    if dirty || flushed > 0 {
                        let state = self.handoff();
                        dirty = false;
                        sent = true;
                        let _ = tx.send(state);
                    }
                    continue;
                }
            };
            let t = Instant::now();
            if self.opts.realtime {
                self.await_verdicts(0);
            }
            if a.redundant {
                self.stats.redundant += 1;
            }
            let offer = !a.redundant || self.opts.redundant.is_some_and(|r| r.offer_brdf);
            pool.install(|| self.integrate(&a.obs, offer));
            self.est.last_view = Some(a.view);
            if !self.opts.extra_delay_per_frame.is_zero() {
                std::thread::sleep(self.opts.extra_delay_per_frame);
            }
            let done = Instant::now();
            self.stats.latency.push(done - a.decoded_at);
            self.arrivals.push(a.decoded_at);
            // After the frame counts as integrated: this frame's share of irradiance work.
            pool.install(|| self.refine_irradiance());
            let s = &mut self.stats;
            s.accumulate.push(t.elapsed());
            s.decode.push(a.decode_time);
            s.associate.push(a.associate_time);
            dirty = true;
            for p in &progress {
                let _ = p.send(Progress {
                    frames_seen: self.est.frames_seen,
                    frames_used: s.used,
                    view: a.view,
                    latency: done - a.decoded_at,
                    observations: a.obs.observations.len() as u64,
                });
            }
            if every > 0 && s.used.is_multiple_of(every) {
                let state = self.handoff();
                dirty = false;
                sent = true;
                let _ = tx.send(state);
            }
        }
        // The last state must cover every surface: flush what the budgets deferred, and
        // hand over again if that cast rays (or frames came since the last hand-over).
        self.await_verdicts(0);
        let flushed = pool.install(|| self.complete_irradiance() + self.complete_brdf());
        if dirty || !sent || flushed > 0 {
            let state = self.handoff();
            let _ = tx.send(state);
        }
        self.stats.cached_samples = self.est.irradiance.cached_samples();
        self.stats
    }

    /// Integrates one frame: radiance field and BRDF offers (a keyed subsample per object,
    /// in parallel across objects, each object's kept offers within its share of
    /// [`ReplayOptions::brdf_rays_per_frame`]; none with `offer_brdf` false) and top-ups.
    fn integrate(&mut self, obs: &FrameObservations, offer_brdf: bool) {
        use rayon::prelude::*;
        self.est.frames_seen = obs.frame_index + 1;
        self.stats.used += 1;
        self.stats.counts += obs.counts;
        self.est.field.add_frame(obs);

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
        let cap = self.opts.brdf_offers_per_object_per_frame;
        // Objects whose fits stopped take no share.
        let fitted = by_object.keys().filter(|id| !frozen.contains_key(id)).count();
        let share = self.opts.brdf_rays_per_frame / fitted.max(1) as u64;
        let glossy = &self.glossy;
        let seed = self.opts.seed;
        let caster = self.caster;
        let element_of = |h: &crate::raycast::Hit| el.element_of(h.triangle, h.b1, h.b2);
        let normal_of = |h: &crate::raycast::Hit| {
            let t = h.triangle as usize;
            (mesh.shading_normal(t, h.b1, h.b2), mesh.face_normal(t))
        };
        let rays: Vec<u64> = self
            .est
            .fits
            .par_iter_mut()
            .map(|(id, fit)| {
                let Some(idx) = by_object.get(id) else { return 0 };
                if cap == 0 || frozen.contains_key(id) {
                    return 0;
                }
                // A frame that offers nothing (redundant) still tops up (below).
                let pick = if offer_brdf {
                    subsample(idx.len(), cap, seed, obs.frame_index, *id)
                } else {
                    Vec::new()
                };
                let per_offer = fit.rays_per_observation();
                let mut rays = 0;
                for k in pick {
                    if rays + per_offer > share {
                        break;
                    }
                    let o = &obs.observations[idx[k]];
                    let [p0, p1, p2] = mesh.corners(o.triangle as usize);
                    let [b1, b2] = o.bary;
                    let so = SpecularObservation {
                        element: el.element_of(o.triangle, b1, b2),
                        position: p0 * (1.0 - b1 - b2) + p1 * b1 + p2 * b2,
                        normal: mesh.shading_normal(o.triangle as usize, b1, b2),
                        geometric_normal: mesh.face_normal(o.triangle as usize),
                        wo: o.wo,
                        radiance: o.radiance,
                        footprint: obs.camera.map(|camera| PixelFootprint { camera, pixel: o.pixel }),
                    };
                    rays += fit.offer(&so, caster, &element_of, &normal_of);
                }
                // What the offers left of the share: more directions for the stored
                // observations of an object the last snapshot found glossy.
                if glossy.contains(id) {
                    rays += fit.top_up(share.saturating_sub(rays), caster, &element_of);
                }
                rays
            })
            .collect();
        self.stats.brdf_rays += rays.iter().sum::<u64>();
    }

    /// This frame's irradiance work: initial samples of newly observed elements within
    /// [`ReplayOptions::new_element_rays_per_frame`] (in the order they were first seen;
    /// what does not fit waits for the next frames), then within
    /// [`ReplayOptions::irradiance_rays_per_frame`]
    /// the radiosity rays of unobserved elements and refinement where `E` is most uncertain.
    fn refine_irradiance(&mut self) {
        let (new_rays, pending) = self.est.irradiance.add_new_elements_within(
            self.caster,
            &self.est.field,
            self.opts.new_element_rays_per_frame,
        );
        let budget = self.opts.irradiance_rays_per_frame;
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

    /// At the end of the stream: the observed elements still waiting for their initial
    /// samples and the unobserved elements still without radiosity rays get them, so that
    /// the final snapshot covers every surface. Returns the rays cast.
    fn complete_irradiance(&mut self) -> u64 {
        let mut rays = self.est.irradiance.add_new_elements(self.caster, &self.est.field);
        if self.opts.unobserved_samples > 0 {
            rays +=
                self.est
                    .irradiance
                    .add_unobserved_elements(self.caster, &self.est.field, self.opts.unobserved_samples);
        }
        self.stats.irradiance_rays += rays;
        rays
    }

    /// At the end of a stream: every glossy object's stored observations topped up to
    /// [`BrdfFitOptions::max_samples_per_lobe`] directions per lobe (the rays the per-frame
    /// shares could not give them), glossy as found by the verdicts of every state handed
    /// over so far (offline, waited for: the result does not depend on thread timing; in
    /// real time those that have arrived), or, when no snapshot has been made yet, by the
    /// fits themselves. Returns the rays cast.
    fn complete_brdf(&mut self) -> u64 {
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

    /// Applies the snapshots' verdicts: offline, waits until all but the last `lag` states
    /// handed over have theirs (so that what accumulate does next does not depend on thread
    /// timing); in real time, applies those that have arrived. Never called inside the
    /// thread pool: a pool thread blocked here could hold, lower on its stack, the work of
    /// the very snapshot it waits for (rayon steals jobs while joining).
    fn await_verdicts(&mut self, lag: u64) {
        if self.opts.realtime {
            while let Ok(v) = self.verdicts.try_recv() {
                self.apply(v);
            }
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
        if !self.opts.realtime {
            self.await_verdicts(1);
        }
        self.states_sent += 1;
        self.est.frames_used = self.stats.used;
        let state = Arc::new(self.est.clone());
        self.stats.handoff.push(t.elapsed());
        HandOff {
            state,
            arrivals: std::mem::take(&mut self.arrivals),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Solve: snapshots from estimator states

struct SolveStats {
    snapshot: Timings,
    superseded: u64,
}

/// The owner of what carries from one snapshot to the next: the version counter and the
/// emitters of the last snapshot.
struct Solver<'a> {
    mesh: Arc<Mesh>,
    elements: Arc<SurfaceElements>,
    opts: &'a ReplayOptions,
    emitters: BTreeSet<u32>,
    version: u64,
}

impl<'a> Solver<'a> {
    fn new(mesh: Arc<Mesh>, elements: Arc<SurfaceElements>, opts: &'a ReplayOptions) -> Self {
        Solver {
            mesh,
            elements,
            opts,
            emitters: BTreeSet::new(),
            version: 0,
        }
    }

    /// Solves every state in order (offline), or in real time the newest one waiting
    /// (states that a newer one overtook in the queue are superseded and counted; the
    /// last state is always solved).
    fn run(
        mut self,
        pool: &rayon::ThreadPool,
        rx: Receiver<HandOff>,
        tx: Sender<(Arc<MaterialSnapshot>, Vec<Instant>)>,
        verdicts: Sender<Verdict>,
    ) -> SolveStats {
        let mut st = SolveStats {
            snapshot: Timings::default(),
            superseded: 0,
        };
        while let Ok(HandOff {
            mut state,
            mut arrivals,
        }) = rx.recv()
        {
            if self.opts.realtime {
                while let Ok(newer) = rx.try_recv() {
                    state = newer.state;
                    arrivals.extend(newer.arrivals);
                    st.superseded += 1;
                }
            }
            let t = Instant::now();
            let snap = pool.install(|| self.snapshot(&state));
            st.snapshot.push(t.elapsed());
            drop(state);
            let min = self.opts.skip_diffuse_after;
            let diffuse = if min == 0 {
                BTreeSet::new()
            } else {
                snap.objects
                    .iter()
                    .filter(|o| o.diffuse_only && !o.emitter && o.uncertainty.brdf_observations >= min)
                    .map(|o| o.id)
                    .collect()
            };
            let glossy = snap
                .objects
                .iter()
                .filter(|o| !o.diffuse_only && !o.emitter)
                .map(|o| o.id)
                .collect();
            let _ = verdicts.send(Verdict { diffuse, glossy });
            if tx.send((snap, arrivals)).is_err() {
                break;
            }
        }
        st
    }

    /// Computes a snapshot of `st`: the radiosity fixed point of `estimate::unobserved`
    /// (irradiance with the unobserved surfaces' light solved for, and albedo; deterministic
    /// within the snapshot), BRDF fits, per-vertex albedo.
    fn snapshot(&mut self, st: &EstimatorState) -> Arc<MaterialSnapshot> {
        use rayon::prelude::*;
        self.version += 1;
        let field = &st.field;
        let el = &*self.elements;
        // Unobserved surfaces light the others too: their radiance is solved for (radiosity
        // step, `estimate::unobserved`) together with the albedo, within this snapshot.
        let solved = solve_unobserved(&st.irradiance, field, &self.opts.albedo, &UnobservedOptions::default());
        let (g, report) = (solved.irradiance, solved.albedo);
        let objects = field.objects();
        // Incident radiance for the BRDF fits: the field's mean, unobserved elements as solved.
        let radiance: Vec<Rgb> = solved.radiance.iter().map(|r| r.unwrap_or(Rgb::ZERO)).collect();
        // Emitters as of this snapshot: candidates that even unobserved light as bright as
        // the brightest surface seen could not explain (`estimate::albedo`, "Emitters"). Not
        // sticky: a later snapshot may clear what an early one flagged, or flag what an early
        // one could not yet tell from a surface lit by something unseen.
        self.emitters = report
            .objects
            .iter()
            .filter(|(_, o)| o.emitter)
            .map(|(id, _)| *id)
            .collect();
        let emitters = &self.emitters;
        let fits: Vec<_> = st
            .fits
            .par_iter()
            .map(|(id, fit)| {
                if emitters.contains(id) || fit.kept() == 0 {
                    None
                } else {
                    fit.fit(&|e| radiance[e as usize])
                }
            })
            .collect();

        // Glossy objects: the albedo with the fitted lobe taken out of each observation
        // (the robust diffuse radiance still holds the part of the lobe every view sees).
        let corrected: BTreeMap<u32, Rgb> = st
            .fits
            .iter()
            .zip(&fits)
            .filter_map(|((id, fitter), fit)| {
                let f = fit.as_ref().filter(|f| !f.diffuse_only)?;
                let a = fitter.diffuse_albedo(f, &|e| radiance[e as usize], &|e| {
                    g.get(e as usize).and_then(|x| x.as_ref()).map(|x| x.irradiance)
                })?;
                Some((*id, a))
            })
            .collect();
        let mut out = Vec::new();
        for ((id, fitter), fit) in st.fits.iter().zip(&fits) {
            let alb = report.objects.get(id);
            let rad = objects.get(id);
            let emitter = self.emitters.contains(id);
            let diffuse = emitter || fit.as_ref().is_none_or(|f| f.diffuse_only);
            out.push(ObjectMaterial {
                id: *id,
                name: self.opts.names.as_ref().and_then(|n| n.get(id).cloned()),
                albedo: if emitter {
                    None
                } else if let Some(c) = corrected.get(id) {
                    Some(c.to_array())
                } else {
                    alb.and_then(|a| a.albedo).map(|a| a.to_array())
                },
                apparent_albedo: if emitter {
                    None
                } else {
                    alb.and_then(|a| a.albedo).map(|a| a.to_array())
                },
                roughness: if diffuse {
                    1.0
                } else {
                    fit.as_ref().map_or(1.0, |f| f.roughness)
                },
                specular: if diffuse {
                    0.0
                } else {
                    fit.as_ref().map_or(0.0, |f| f.specular)
                },
                diffuse_only: diffuse,
                emitter,
                emission: if emitter {
                    rad.and_then(|r| r.mean).map(|m| m.to_array())
                } else {
                    None
                },
                observations: st.observations.get(id).copied().unwrap_or(0),
                uncertainty: MaterialUncertainty {
                    albedo_confidence: alb.map_or(0.0, |a| a.confidence),
                    roughness_sigma: fit.as_ref().map(|f| f.roughness_sigma),
                    specular_sigma: fit.as_ref().map(|f| f.specular_sigma),
                    roughness_range: fit.as_ref().filter(|_| !diffuse).map(|f| f.roughness_range),
                    brdf_observations: fitter.kept(),
                    observed_fraction: rad.map_or(0.0, |r| {
                        if r.area > 0.0 {
                            (r.observed_area / r.area) as f32
                        } else {
                            0.0
                        }
                    }),
                },
            });
        }

        // Per-vertex albedo (module docs).
        let mesh = &*self.mesh;
        let object_albedo: BTreeMap<u32, Rgb> = out
            .iter()
            .filter_map(|o| o.albedo.map(|a| (o.id, Rgb::from_array(a))))
            .collect();
        // Elements of glossy objects are scaled by the object's lobe-corrected / raw albedo.
        let scale: BTreeMap<u32, Rgb> = corrected
            .iter()
            .filter_map(|(id, c)| {
                let raw = report.objects.get(id)?.albedo?;
                (raw.min_element() > 0.0).then(|| (*id, *c / raw))
            })
            .collect();
        let nv = mesh.positions.len();
        let mut sum = vec![DVec3::ZERO; nv];
        let mut conf = vec![0.0f64; nv];
        let mut w = vec![0.0f64; nv];
        let corner_bary = [(1e-4, 1e-4), (1.0 - 2e-4, 1e-4), (1e-4, 1.0 - 2e-4)];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if self.emitters.contains(&mesh.face_object[t]) {
                continue;
            }
            for (c, &v) in tri.iter().enumerate() {
                let (b1, b2) = corner_bary[c];
                let e = el.element_of(t as u32, b1, b2);
                if let Some(a) = &report.elements[e as usize] {
                    let area = el.area(e) as f64;
                    let s = scale.get(&mesh.face_object[t]).copied().unwrap_or(Rgb::ONE);
                    sum[v as usize] += (a.albedo * s).min(Rgb::ONE).as_dvec3() * area;
                    conf[v as usize] += a.confidence as f64 * area;
                    w[v as usize] += area;
                }
            }
        }
        let mut fallback = vec![Rgb::ZERO; nv];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if let Some(a) = object_albedo.get(&mesh.face_object[t]) {
                for &v in tri {
                    fallback[v as usize] = *a;
                }
            }
        }
        let vertex_albedo = (0..nv)
            .map(|v| {
                if w[v] > 0.0 {
                    (sum[v] / w[v]).as_vec3()
                } else {
                    fallback[v]
                }
            })
            .collect();
        let vertex_confidence = (0..nv)
            .map(|v| if w[v] > 0.0 { (conf[v] / w[v]) as f32 } else { 0.0 })
            .collect();
        Arc::new(MaterialSnapshot {
            version: self.version,
            frames_seen: st.frames_seen,
            frames_used: st.frames_used,
            objects: out,
            vertex_albedo,
            vertex_confidence,
            view: st.last_view,
            mesh: self.mesh.clone(),
        })
    }
}

/// Indices of a keyed regular subsample of at most `cap` of `n` items: all of them when
/// `n <= cap`, else `cap` evenly spaced ones from an offset drawn from
/// `Pcg32::keyed(seed, [frame, object])`.
fn subsample(n: usize, cap: usize, seed: u64, frame: u64, object: u32) -> Vec<usize> {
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

    #[test]
    fn percentiles_nearest_rank() {
        let d: Vec<Duration> = (1..=100).map(Duration::from_millis).collect();
        let p = Percentiles::of(&d);
        assert_eq!((p.p50, p.p95, p.p99, p.max), (50.0, 95.0, 99.0, 100.0));
        assert_eq!(Percentiles::of(&[]).count, 0);
        let mut t = Timings::default();
        t.extend(d.iter().copied());
        assert_eq!(Percentiles::of_timings(&t), p);
    }

    #[test]
    fn timings_stay_bounded_and_within_one_percent() {
        // 100 000 durations, 0.1 ms to 10 s log-uniformly: far more than are kept.
        let n = 100_000u32;
        let d: Vec<Duration> = (0..n)
            .map(|i| Duration::from_secs_f64(1e-4 * 1e5f64.powf((i as f64 * 0.618_034).fract())))
            .collect();
        let mut t = Timings::default();
        t.extend(d.iter().copied());
        assert!(t.exact.is_empty() && t.bins.len() == Timings::BINS);
        let (exact, binned) = (Percentiles::of(&d), Percentiles::of_timings(&t));
        assert_eq!((binned.count, binned.max), (exact.count, exact.max));
        assert!((binned.mean - exact.mean).abs() <= 1e-9 * exact.mean);
        for (a, b) in [
            (exact.p50, binned.p50),
            (exact.p95, binned.p95),
            (exact.p99, binned.p99),
        ] {
            assert!((a - b).abs() <= 0.01 * a, "exact {a} binned {b}");
        }
    }
}
