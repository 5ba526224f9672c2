//! What a run measures and reports: frame accounting, per-stage timings in bounded memory,
//! ray and pixel counts (`metrics.json`), the progress messages of a run and its final
//! report. Timings never enter a snapshot.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

use crate::snapshot::{CameraView, MaterialSnapshot};
use crate::stats::nearest_rank_index;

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

impl SkipReason {
    /// The reason's name as `metrics.json` writes it.
    pub fn name(self) -> &'static str {
        match self {
            SkipReason::Holdout => "holdout",
            SkipReason::BadPose => "bad_pose",
            SkipReason::MissingFile => "missing_file",
            SkipReason::CorruptFile => "corrupt_file",
            SkipReason::WrongSize => "wrong_size",
            SkipReason::UnknownFormat => "unknown_format",
            SkipReason::OutOfOrder => "out_of_order",
            SkipReason::Incomplete => "incomplete",
        }
    }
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
    /// Dropped frames by reason ([`crate::pipeline::budget::DropReason::name`]); each
    /// frame with its time in [`Metrics::decisions`].
    pub dropped_by_reason: BTreeMap<String, u64>,
    /// Of the used frames, those observed with the reduced work of a redundant frame
    /// ([`crate::pipeline::PipelineOptions::redundant`]).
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
            let rank = nearest_rank_index(q, t.count) as u64 + 1;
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
        let at = |q: f64| ms[nearest_rank_index(q, ms.len())];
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
    /// ([`crate::pipeline::PipelineOptions::skip_diffuse_after`]), with the frame count at which it stopped.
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
    /// The budget scale over the integrated frames (1 throughout unless the budget adapts).
    pub budget_scale: crate::pipeline::budget::ScaleSummary,
    /// Every timing-dependent decision of the run (the scale of each frame, the frames
    /// dropped and when, when each verdict was applied): `replay --decisions` on this file
    /// reproduces the estimate.
    pub decisions: crate::pipeline::budget::RunDecisions,
    /// The final snapshot's emitters whose pixels clipped (8-bit captures).
    pub clipped_emitters: ClippedEmitters,
    /// The last end of a stream's finish phase: what it spent and how long it took.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub finish: Option<FinishMetrics>,
}

/// The finish phase at the end of a stream ([`crate::pipeline::PipelineOptions::finish`]),
/// as `metrics.json` reports it (`finish`): its budget and times, and what it spent (the
/// final snapshot's `finish` in `materials.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FinishMetrics {
    /// Its time budget, seconds (`None`: complete, not bounded by time).
    pub budget_s: Option<f64>,
    /// Seconds kept back for the final snapshot's solve and publication (the last
    /// snapshot's times, with a margin).
    pub reserve_s: f64,
    /// Seconds it worked.
    pub work_s: f64,
    /// Seconds from the last frame's arrival to the final snapshot on disk.
    pub last_frame_to_snapshot_s: Option<f64>,
    /// What it spent.
    #[serde(flatten)]
    pub spent: crate::snapshot::FinishSummary,
}

/// What `metrics.json` says about emitters beyond the camera's range (`clipped_emitters`):
/// the details are in `materials.json`, `light.clipped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClippedEmitters {
    /// Emitters whose pixels clipped.
    pub emitters: usize,
    /// Of those, the ones whose radiance the light they cast determined.
    pub constrained: usize,
    /// The largest relative one-sigma uncertainty of a constrained one's radiance.
    pub max_relative_sigma: f32,
    /// The largest relative uncertainty this gives an object's albedo
    /// (`uncertainty.clipped_light_sigma`).
    pub max_albedo_sigma: f32,
}

impl ClippedEmitters {
    /// The summary of a snapshot's clipped emitters.
    pub fn of(snapshot: &crate::snapshot::MaterialSnapshot) -> Self {
        let c = &snapshot.light.clipped;
        ClippedEmitters {
            emitters: c.len(),
            constrained: c.iter().filter(|x| x.constrained).count(),
            max_relative_sigma: c
                .iter()
                .filter(|x| x.constrained)
                .map(|x| x.relative_sigma())
                .fold(0.0, f32::max),
            max_albedo_sigma: snapshot
                .objects
                .iter()
                .map(|o| o.uncertainty.clipped_light_sigma)
                .fold(0.0, f32::max),
        }
    }
}

/// Pixel outcomes over all integrated frames (see [`crate::estimate::ObserveCounts`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PixelMetrics {
    /// Selected pixels.
    pub selected: u64,
    /// Became observations.
    pub observed: u64,
    /// Dropped: clipped, invalid or non-finite.
    pub flagged: u64,
    /// Of `flagged`, clipped (kept as censored observations: [`crate::estimate::ClippedHit`]).
    pub clipped: u64,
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
    /// The budget scale the frame ran at (1: the preset's budget).
    pub scale: f32,
    /// Frames the real-time source dropped so far.
    pub dropped: u64,
}

/// The outcome of [`crate::pipeline::Pipeline::run`].
#[derive(Clone, Debug)]
pub struct RunReport {
    /// What was written to `metrics.json`.
    pub metrics: Metrics,
    /// The final snapshot.
    pub snapshot: Arc<MaterialSnapshot>,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skip_reason_names_are_the_serialised_ones() {
        use SkipReason::*;
        for r in [
            Holdout,
            BadPose,
            MissingFile,
            CorruptFile,
            WrongSize,
            UnknownFormat,
            OutOfOrder,
            Incomplete,
        ] {
            assert_eq!(serde_json::to_value(r).unwrap(), r.name());
        }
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
