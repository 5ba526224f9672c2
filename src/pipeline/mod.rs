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
//! [`crate::snapshot::MaterialSnapshot`]). Channels between the per-frame stages are bounded crossbeam
//! channels of [`PipelineOptions::channel_capacity`] slots; states, verdicts and snapshots
//! (a few per second) go over unbounded ones. **Shutdown** is the senders being dropped:
//! the source finishes, its sender drops, every stage drains its input and ends, dropping
//! its own sender in turn. No stage polls or spins.
//!
//! **Per-frame work is bounded**, so that a frame's cost does not depend on how much of
//! the scene is new: at most [`FrameBudget::pixels`] pixels are cast (a keyed
//! regular grid, [`crate::estimate::PixelPlan`]; decided by decode before it reads the frame, so that with
//! [`FrameBudget::bands`] it decodes only the compressed blocks holding them), at most [`FrameBudget::new_element_rays`] rays for the
//! irradiance of newly seen elements (what does not fit waits for later frames) and
//! [`FrameBudget::irradiance_rays`] more (radiosity rays of unobserved elements,
//! refinement where the irradiance is most uncertain), and
//! [`FrameBudget::brdf_rays`] BRDF rays, shared equally by the objects in the
//! frame whose fits still take offers; what an object's offers leave of its share tops up
//! the directions of its stored observations when the last applied verdict found it glossy
//! ([`crate::estimate::brdf_fit::ObjectBrdfFit::top_up`]), and at the end of the stream every glossy object's stored
//! observations are topped up to [`crate::estimate::brdf_fit::BrdfFitOptions::max_samples_per_lobe`].
//! The snapshot's own work (gathering, albedo, BRDF fits, per-vertex albedo) runs on the
//! solve stage, off the per-frame path: accumulate hands it a clone of its state every
//! [`FrameBudget::publish_every`] frames (cheap: the BRDF reservoirs share their cached
//! samples) and goes on with the next frame.
//!
//! **Skipped work.** Pixels flagged clipped or invalid, or not finite, cast no ray (counted
//! in [`PixelMetrics`]). A frame whose pose is within [`PipelineOptions::redundant`]'s bounds
//! of the last fully observed one is observed with a fraction of the pixels (counted in
//! [`FrameCounts::redundant`]); its radiance counts, its BRDF share tops up the stored
//! observations of glossy objects, and its own observations are offered to the fits only
//! with [`RedundancyOptions::offer_brdf`]. An object a snapshot found diffuse on enough observations is no longer offered to its BRDF fit
//! ([`PipelineOptions::skip_diffuse_after`], listed in [`Metrics::diffuse_objects_frozen`]),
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
//! data-parallel loops (rayon, on the pipeline's own pool of [`PipelineOptions::threads`])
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
//! that drifted: [`crate::mesh::Mesh::working_origin`] is non-zero) is estimated in coordinates moved
//! to its own centre: associate moves each frame's pose by the same offset before casting
//! its pixels, and mask boxes move with them. Ray offsets and the hit precision then follow
//! the scene's size, not its distance from the origin (`tests/stress_geometry.rs` places a
//! room 1e4 m out). Snapshots and every output carry the mesh as it
//! was given, in world coordinates.
//!
//! **The snapshot's arithmetic** (emitters, lobe-corrected albedo, per-vertex albedo) is
//! [`crate::estimate::snapshot`]; the pipeline only decides when it runs and on which state.

mod accumulate;
pub mod budget;
mod input;
pub mod metrics;
pub mod options;
mod publish;
mod solve;
mod stages;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::{bounded, unbounded, Receiver, Sender};
use glam::Vec3;

pub use input::{LiveInput, LiveMessage, ReceivedFrame};
pub use metrics::{
    ClippedEmitters, FinishMetrics, FrameCounts, IngestMetrics, LatencyMetrics, Metrics, Percentiles, PixelMetrics,
    Progress, RayMetrics, RunReport, SkipReason, Timings,
};
pub use options::{
    is_held_out, Budget, FrameBudget, PipelineOptions, RedundancyOptions, StreamSeeds, THOROUGH_RESERVOIR,
};
pub use publish::{subscription, write_snapshot, Publisher};
pub use stages::Pacer;

use accumulate::{AccumulateStats, Accumulator, HandOff, Verdict};
use budget::{FrameCost, RunDecisions};
use input::Input;
use publish::{publish_stage, Published};
use solve::{SolveStats, Solver};
use stages::{
    associate_stage, decode_stage, live_decode_stage, lower_thread_priority, source_stage, Associated, BandTargets,
    DecodeStats, Decoded, Scaler, Shared, SourceStats, Work,
};

use crate::estimate::SurfaceElements;
use crate::io::atomic::write_atomic;
use crate::io::sequence::{FrameInfo, SequenceReader};
use crate::mesh::Mesh;
use crate::raycast::RayCaster;
use crate::snapshot::MaterialSnapshot;
use crate::{Error, Result};

/// One run of the pipeline over a recorded sequence or a live stream, set up and then run
/// once.
pub struct Pipeline {
    input: Input,
    mesh: Arc<Mesh>,
    out: PathBuf,
    opts: PipelineOptions,
    subscribers: Vec<Sender<Arc<MaterialSnapshot>>>,
    progress: Vec<Sender<Progress>>,
}

/// What the stage threads return.
struct StageResults {
    source: SourceStats,
    decode: DecodeStats,
    accumulate: AccumulateStats,
    solve: SolveStats,
    published: Published,
}

impl Pipeline {
    /// A replay of the recorded sequence `seq` over `mesh` into folder `out`.
    pub fn replay(seq: Box<dyn SequenceReader>, mesh: Mesh, out: &Path, opts: PipelineOptions) -> Self {
        Self::with_input(Input::Sequence(seq), mesh, out, opts)
    }

    /// A run over frames received live ([`crate::live`]) instead of a sequence. The
    /// options' `realtime` chooses the semantics of solve and of the diffuse verdicts (module
    /// docs); the source's pacing, `holdout_every` and `max_frames` do not apply (a live
    /// run takes what the producers send).
    pub fn live(input: LiveInput, mesh: Mesh, out: &Path, opts: PipelineOptions) -> Self {
        Self::with_input(Input::Live(input), mesh, out, opts)
    }

    fn with_input(input: Input, mesh: Mesh, out: &Path, opts: PipelineOptions) -> Self {
        Pipeline {
            input,
            mesh: Arc::new(mesh),
            out: out.to_path_buf(),
            opts,
            subscribers: Vec::new(),
            progress: Vec::new(),
        }
    }

    /// A receiver of every snapshot published (after it is on disk).
    pub fn subscribe(&mut self) -> Receiver<Arc<MaterialSnapshot>> {
        let (s, r) = subscription();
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
    pub fn run(self) -> Result<RunReport> {
        let start = Instant::now();
        let Pipeline {
            input,
            mesh,
            out,
            opts,
            subscribers,
            progress,
        } = self;
        let pool = thread_pool(opts.threads, "matfusion-rayon", false)?;
        // Real time: snapshots are solved on a pool of their own (one thread, at a lower
        // scheduling priority), so that a snapshot never holds up the per-frame stages: they
        // take the cores first and the snapshot the time left. Offline they share the
        // pipeline's pool.
        let solve_pool = if opts.realtime {
            Some(thread_pool(Some(1), "matfusion-solve", true)?)
        } else {
            None
        };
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
        let stages = Stages {
            opts: &opts,
            mesh: &mesh,
            world_mesh: &world_mesh,
            origin,
            caster: &caster,
            elements: &elements,
            pool: &pool,
            solve_pool: solve_pool.as_ref().unwrap_or(&pool),
        };
        let results = stages.run(&input, &mut publisher, progress)?;
        let ingest = match &input {
            Input::Live(l) => Some(l.ingest.lock().map(|g| g.clone()).unwrap_or_default()),
            Input::Sequence(_) => None,
        };
        let snapshot = results.published.last.clone().ok_or(Error::NoSnapshot)?;
        let mut metrics = run_metrics(
            results,
            ingest,
            start.elapsed().as_secs_f64(),
            &opts,
            pool.current_num_threads(),
        );
        metrics.clipped_emitters = ClippedEmitters::of(&snapshot);
        let text = serde_json::to_string_pretty(&metrics).expect("metrics serialise") + "\n";
        write_atomic(&out.join("metrics.json"), text.as_bytes())?;
        Ok(RunReport { metrics, snapshot })
    }
}

/// A rayon pool of `threads` (all cores when `None`), its threads named `name-i`, at a lower
/// scheduling priority when `background`.
fn thread_pool(threads: Option<usize>, name: &'static str, background: bool) -> Result<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new().thread_name(move |i| format!("{name}-{i}"));
    if let Some(n) = threads {
        b = b.num_threads(n);
    }
    if background {
        b = b.start_handler(|_| lower_thread_priority());
    }
    b.build().map_err(|e| Error::ThreadPool(e.to_string()))
}

/// What the stage threads share: the run's settings and the read-only estimation inputs.
struct Stages<'a> {
    opts: &'a PipelineOptions,
    /// The mesh in working coordinates.
    mesh: &'a Arc<Mesh>,
    /// The mesh as given (what snapshots carry).
    world_mesh: &'a Arc<Mesh>,
    origin: Vec3,
    caster: &'a RayCaster,
    elements: &'a Arc<SurfaceElements>,
    pool: &'a rayon::ThreadPool,
    solve_pool: &'a rayon::ThreadPool,
}

impl Stages<'_> {
    /// Spawns every stage on its own thread (module docs), waits for all of them and
    /// collects what they counted.
    fn run(&self, input: &Input, publisher: &mut Publisher, progress: Vec<Sender<Progress>>) -> Result<StageResults> {
        let o = self.opts;
        let cap = o.channel_capacity.max(1);
        let (info_tx, info_rx) = bounded::<FrameInfo>(cap);
        let (frame_tx, frame_rx) = bounded::<Work<Decoded>>(cap);
        let (obs_tx, obs_rx) = bounded::<Work<Associated>>(cap);
        let (state_tx, state_rx) = unbounded::<HandOff>();
        let (verdict_tx, verdict_rx) = unbounded::<Verdict>();
        let (snap_tx, snap_rx) = unbounded::<(Arc<MaterialSnapshot>, Vec<Instant>)>();
        // The adaptive budget: accumulate's frame costs back to decode's controller.
        let (cost_tx, cost_rx) = if o.controls_budget() {
            let (t, r) = unbounded::<FrameCost>();
            (Some(t), Some(r))
        } else {
            (None, None)
        };
        let shared = &Shared::new();
        let scaler = Scaler::new(o, shared, cost_rx);
        let targets = || BandTargets::new(o, self.mesh, self.caster, self.elements, self.origin);
        std::thread::scope(|s| {
            let spawn = |name: &str| std::thread::Builder::new().name(name.into());
            let (src, dec) = match input {
                Input::Sequence(seq) => {
                    let seq = seq.as_ref();
                    let src = spawn("source")
                        .spawn_scoped(s, move || source_stage(seq, o, shared, info_tx))
                        .expect("spawn source");
                    let targets = targets();
                    let dec = spawn("decode")
                        .spawn_scoped(s, move || decode_stage(seq, o, targets, scaler, info_rx, frame_tx))
                        .expect("spawn decode");
                    (Some(src), dec)
                }
                Input::Live(live) => {
                    drop((info_tx, info_rx));
                    let rx = live.messages.clone();
                    let targets = targets();
                    let dec = spawn("decode")
                        .spawn_scoped(s, move || live_decode_stage(o, targets, scaler, rx, frame_tx))
                        .expect("spawn decode");
                    (None, dec)
                }
            };
            let (mesh, caster, pool, origin) = (&**self.mesh, self.caster, self.pool, self.origin);
            let associate = spawn("associate")
                .spawn_scoped(s, move || {
                    associate_stage(mesh, caster, pool, o, origin, frame_rx, obs_tx)
                })
                .expect("spawn associate");
            let state = Accumulator::new(self.mesh.clone(), caster, self.elements.clone(), o, verdict_rx, cost_tx);
            let acc = spawn("accumulate")
                .spawn_scoped(s, move || state.run(pool, obs_rx, state_tx, progress, shared))
                .expect("spawn accumulate");
            let solver = Solver::new(self.world_mesh.clone(), self.elements.clone(), o);
            let (solve_pool, last_pool) = (self.solve_pool, self.pool);
            let solve = spawn("solve")
                .spawn_scoped(s, move || {
                    solver.run(solve_pool, last_pool, state_rx, snap_tx, verdict_tx, shared)
                })
                .expect("spawn solve");
            let publ = spawn("publish")
                .spawn_scoped(s, move || publish_stage(publisher, snap_rx, shared))
                .expect("spawn publish");
            let panicked = |stage: &'static str| move |_| Error::StagePanicked { stage };
            associate.join().map_err(panicked("associate"))?;
            let source = match src {
                Some(h) => h.join().map_err(panicked("source"))?,
                None => SourceStats {
                    frames_in: 0,
                    holdout: 0,
                    dropped: Vec::new(),
                },
            };
            let decode = dec.join().map_err(panicked("decode"))?;
            let accumulate = acc.join().map_err(panicked("accumulate"))?;
            let solve = solve.join().map_err(panicked("solve"))?;
            let published = publ.join().map_err(panicked("publish"))??;
            Ok(StageResults {
                source,
                decode,
                accumulate,
                solve,
                published,
            })
        })
    }
}

/// The run's `metrics.json` from what the stages counted (and, for a live run, what the
/// network side counted).
fn run_metrics(
    r: StageResults,
    ingest: Option<IngestMetrics>,
    wall: f64,
    opts: &PipelineOptions,
    threads: usize,
) -> Metrics {
    let realtime = opts.realtime;
    let (src, acc) = (&r.source, &r.accumulate);
    let mut dropped_by_reason = BTreeMap::new();
    for d in &src.dropped {
        *dropped_by_reason.entry(d.reason.name().to_string()).or_insert(0u64) += 1;
    }
    let decisions = RunDecisions {
        adaptive: opts.scales_budget(),
        scale: r.decode.scale.clone(),
        dropped: src.dropped.clone(),
        verdicts: opts.verdicts_at_sync_points().then(|| acc.verdicts.clone()),
        finish: acc
            .finishes
            .iter()
            .filter(|f| f.bounded)
            .map(|f| f.summary.steps)
            .collect(),
    };
    let finish = acc.finishes.last().map(|f| FinishMetrics {
        budget_s: f.budget.map(|b| b.as_secs_f64()),
        reserve_s: f.reserve.as_secs_f64(),
        work_s: f.work.as_secs_f64(),
        last_frame_to_snapshot_s: r.published.last_frame_to_snapshot.map(|d| d.as_secs_f64()),
        spent: f.summary.clone(),
    });
    let budget_scale = acc.scales.clone();
    let mut skipped_by_reason = r.decode.skipped;
    if src.holdout > 0 {
        skipped_by_reason.insert(SkipReason::Holdout, src.holdout);
    }
    let (frames_in, dropped) = match &ingest {
        Some(g) => {
            for (reason, n) in &g.rejected {
                *skipped_by_reason.entry(*reason).or_default() += n;
            }
            (g.frames_in, g.dropped)
        }
        None => (src.frames_in, src.dropped.len() as u64),
    };
    let skipped = skipped_by_reason.values().sum();
    let c = acc.counts;
    let observe_centre = c.selected as u64 - (c.invalid + c.non_finite) as u64;
    let observe_corner_max = 4 * (c.observed + c.edge) as u64;
    let rays = RayMetrics {
        observe_centre,
        observe_corner_max,
        irradiance: acc.irradiance_rays,
        brdf: acc.brdf_rays,
        total: observe_centre + observe_corner_max + acc.irradiance_rays + acc.brdf_rays,
        monte_carlo_samples: acc.irradiance_rays + acc.brdf_rays,
        irradiance_cached_samples: acc.cached_samples,
    };
    Metrics {
        frames: FrameCounts {
            frames_in,
            used: acc.used,
            skipped,
            skipped_by_reason,
            dropped,
            dropped_by_reason,
            redundant: acc.redundant,
        },
        diffuse_objects_frozen: acc.frozen.clone(),
        latency_ms: LatencyMetrics {
            overall: Percentiles::of_timings(&acc.latency),
            decode: Percentiles::of_timings(&acc.decode),
            associate: Percentiles::of_timings(&acc.associate),
            accumulate: Percentiles::of_timings(&acc.accumulate),
            snapshot: Percentiles::of_timings(&r.solve.snapshot),
            handoff: Percentiles::of_timings(&acc.handoff),
            publish: Percentiles::of_timings(&r.published.times),
            to_snapshot: Percentiles::of_timings(&r.published.to_snapshot),
        },
        rays,
        pixels: PixelMetrics {
            selected: c.selected as u64,
            observed: c.observed as u64,
            flagged: (c.clipped + c.invalid + c.non_finite) as u64,
            clipped: c.clipped as u64,
            miss: c.miss as u64,
            back_facing: c.back_facing as u64,
            edge: c.edge as u64,
        },
        snapshots: r.published.times.len() as u64,
        states_superseded: r.solve.superseded,
        wall_time_s: wall,
        frames_per_second: acc.used as f64 / wall.max(1e-9),
        realtime,
        threads,
        ingest,
        budget_scale,
        decisions,
        clipped_emitters: ClippedEmitters::default(),
        finish,
    }
}
