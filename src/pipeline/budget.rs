//! The adaptive real-time budget: a controller that scales each frame's work (pixels, and
//! the irradiance and BRDF rays) so that the per-frame stages keep up with the frame rate on
//! whatever share of the machine they get, and the record of every timing-dependent decision
//! of a real-time run ([`RunDecisions`]), from which a replay reproduces its estimate bit
//! for bit.
//!
//! **The controller** ([`BudgetController`]) is fed, for each frame accumulate integrated,
//! the wall time of each per-frame stage and the frame's latency ([`FrameCost`]). A stage
//! keeps up when its time per frame stays below the frame interval. Decode's time hardly
//! depends on the scale (it reads the rows of the planned bands); associate's and
//! accumulate's are close to proportional to it (pixels cast, rays). Over a window of the
//! last 9 frames the controller takes the median *load per unit of scale* (the
//! busier of associate and accumulate over the frame interval, divided by the scale the
//! frame ran at: frames decided before a change count at their own scale) and the largest
//! load itself. When the scale that would bring the load to [`AdaptiveBudget::target`] is
//! more than a dead band below the current one, the scale goes there at once (a load that
//! exceeds the interval fills the queues within a few frames); while every frame of the
//! window left room, it rises by 1 % a frame (slow next to the window, so that a load that
//! comes and goes, such as the snapshot's solve every second, does not pull it up and
//! down); when the frames' latency shows a queue ([`AdaptiveBudget::backlog`]), it is cut by
//! a fifth, at most once a window. The scale applied is on a grid of [`SCALE_STEP`], so that
//! the recorded scale is exactly the one applied. A quiet machine whose full budget fits
//! keeps scale 1 throughout.
//!
//! **Determinism.** The decisions depend on timing; nothing else does. Decode decides a
//! frame's scale before reading it and the frame carries it through associate and
//! accumulate, which apply exactly that scale. A real-time run records the scale of every
//! frame, the frames the source dropped, and when each snapshot verdict was applied and what
//! it said; a replay given that record (`replay --decisions metrics.json`) applies the same
//! decisions at the same frames, with no clock involved, and integrates the same frames with
//! the same work into the same state.

use std::collections::{BTreeSet, VecDeque};

use serde::{Deserialize, Serialize};

/// The quantum of the budget scale: every scale applied is a multiple of it.
pub const SCALE_STEP: f32 = 1.0 / 64.0;

/// Settings of the adaptive real-time budget ([`crate::pipeline::PipelineOptions::adaptive`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveBudget {
    /// Share of the frame interval that the busier of associate and accumulate should take
    /// (0.6): the rest absorbs frame-to-frame variation and leaves the cores to the
    /// snapshot's solve.
    pub target: f32,
    /// Latency (decoded to integrated) over the frame interval beyond which frames are
    /// queueing (1.0): the scale comes down by a fifth, at most once per window of frames.
    pub backlog: f32,
    /// Smallest scale (1/8): below it the estimate gathers too little per frame to be worth
    /// the frame; frames are dropped instead.
    pub min_scale: f32,
    /// Largest scale (1: the preset's budget, what a quiet machine runs).
    pub max_scale: f32,
}

impl Default for AdaptiveBudget {
    fn default() -> Self {
        AdaptiveBudget {
            target: 0.6,
            backlog: 1.0,
            min_scale: 0.125,
            max_scale: 1.0,
        }
    }
}

/// What one integrated frame cost, as accumulate measured it (seconds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameCost {
    /// The frame's index in the sequence.
    pub frame: u64,
    /// Its capture time.
    pub timestamp: f64,
    /// The scale it ran at.
    pub scale: f32,
    /// Decode's time on it.
    pub decode_s: f64,
    /// Associate's time on it.
    pub associate_s: f64,
    /// Accumulate's time on it (integration and the frame's irradiance work).
    pub accumulate_s: f64,
    /// Decoded to integrated.
    pub latency_s: f64,
}

/// The controller of the real-time budget scale (module docs).
#[derive(Clone, Debug)]
pub struct BudgetController {
    opts: AdaptiveBudget,
    /// The scale applied: [`Self::level`] on the [`SCALE_STEP`] grid.
    scale: f32,
    /// The controller's continuous scale (rises by less than a step per frame accumulate).
    level: f32,
    /// The last frames' load per unit of scale (the busier of associate and accumulate over
    /// the interval, over the frame's scale), newest last.
    load: VecDeque<f64>,
    /// The last frames' busier stage time over the interval, newest last.
    util: VecDeque<f64>,
    /// The last frames' latency over the interval, newest last.
    latency: VecDeque<f64>,
    /// Mean frame interval, seconds.
    interval: Option<f64>,
    last: Option<(u64, f64)>,
    /// Frames observed since the last backlog cut.
    since_cut: usize,
}

/// Weight of a new frame in the mean frame interval.
const EWMA: f64 = 0.25;
/// Frames over which load and latency are taken as medians: one frame held up by the
/// scheduler (a preempted thread, the snapshot's solve) is no reason to scale, a load that
/// lasts half the window is.
const WINDOW: usize = 9;
/// Frames measured before the scale is changed at all.
const MIN_SAMPLES: usize = 3;
/// Relative rise of the scale per frame while there is room: slow next to the window, so
/// that a load that comes and goes (the snapshot's solve, every second) does not pull the
/// scale up and down.
const MAX_RISE: f32 = 1.01;
/// How far below the current scale the wanted one must be before the scale comes down.
const DEAD_BAND: f64 = 0.15;
/// How far below the target the measured load must be before the scale rises (small: a
/// budget that fits is given back; the dead band keeps it from oscillating).
const RISE_MARGIN: f64 = 0.1;
/// The cut of the scale when frames queue ([`AdaptiveBudget::backlog`]).
const BACKLOG_CUT: f32 = 0.8;

impl BudgetController {
    /// A controller starting at the largest scale.
    pub fn new(opts: AdaptiveBudget) -> Self {
        BudgetController {
            scale: quantise(opts.max_scale, opts),
            level: quantise(opts.max_scale, opts),
            opts,
            load: VecDeque::new(),
            util: VecDeque::new(),
            latency: VecDeque::new(),
            interval: None,
            last: None,
            since_cut: 0,
        }
    }

    /// The scale the next frame runs at.
    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// Takes one frame's cost into account and updates the scale.
    pub fn observe(&mut self, c: &FrameCost) {
        if let Some((f0, t0)) = self.last {
            if c.frame > f0 && c.timestamp > t0 {
                let dt = (c.timestamp - t0) / (c.frame - f0) as f64;
                self.interval = Some(ewma(self.interval, dt));
            }
        }
        self.last = Some((c.frame, c.timestamp));
        let Some(dt) = self.interval else { return };
        self.since_cut += 1;
        // Decode's work hardly depends on the scale (the rows of the planned bands), so it
        // is no measure of what scaling buys; the stages after it scale with the work.
        let busier = c.associate_s.max(c.accumulate_s) / dt;
        let s = f64::from(c.scale.max(SCALE_STEP));
        push_window(&mut self.load, busier / s);
        push_window(&mut self.util, busier);
        push_window(&mut self.latency, c.latency_s / dt);
        let load = window_median(&self.load);
        let util = self.util.iter().copied().fold(0.0, f64::max);
        let latency = window_median(&self.latency);
        if self.load.len() < MIN_SAMPLES {
            return;
        }
        let target = f64::from(self.opts.target);
        // Down to where the busier stage would sit at its target if its time were in
        // proportion to the scale (the samples are normalised by their own scales, so the
        // frames decided before a cut do not count twice; a per-frame overhead makes the
        // cut deeper than needed, which the rise gives back).
        let wanted = target / load;
        let current = f64::from(self.level);
        let mut next = if wanted < current * (1.0 - DEAD_BAND) {
            wanted as f32
        } else if util < target * (1.0 - RISE_MARGIN) && latency <= f64::from(self.opts.backlog) {
            // Up slowly while every frame of the window left room.
            self.level * MAX_RISE
        } else {
            self.level
        };
        // Frames queue (the latency is not proportional to the work, so it is no measure of
        // how much to cut): a fifth less, then a window's wait for the queue to drain.
        if latency > f64::from(self.opts.backlog) && self.since_cut >= WINDOW {
            next = next.min(self.level * BACKLOG_CUT);
            self.since_cut = 0;
        }
        self.level = next.clamp(self.opts.min_scale, self.opts.max_scale);
        if !self.level.is_finite() {
            self.level = self.opts.max_scale;
        }
        let next = quantise(self.level, self.opts);
        if next != self.scale {
            log::debug!(
                "budget: frame {} load {util:.3} ({load:.3} per unit scale), latency {latency:.3} of the {:.1} ms \
                 interval: scale {} -> {next}",
                c.frame,
                dt * 1e3,
                self.scale
            );
        }
        self.scale = next;
    }
}

/// Appends `x` to the window (non-finite as 0), dropping the oldest beyond [`WINDOW`].
fn push_window(w: &mut VecDeque<f64>, x: f64) {
    if w.len() == WINDOW {
        w.pop_front();
    }
    w.push_back(if x.is_finite() { x } else { 0.0 });
}

/// The window's median ([`crate::stats::median`]; 0 when empty).
fn window_median(w: &VecDeque<f64>) -> f64 {
    let mut v: Vec<f64> = w.iter().copied().collect();
    crate::stats::median(&mut v).unwrap_or(0.0)
}

fn ewma(mean: Option<f64>, x: f64) -> f64 {
    match mean {
        Some(m) => m + EWMA * (x - m),
        None => x,
    }
}

/// `s` within the bounds, on the nearest step of the [`SCALE_STEP`] grid.
fn quantise(s: f32, o: AdaptiveBudget) -> f32 {
    let s = s.clamp(o.min_scale, o.max_scale);
    let q = ((s / SCALE_STEP).round() * SCALE_STEP).clamp(o.min_scale, o.max_scale);
    if q.is_finite() {
        q
    } else {
        o.max_scale
    }
}

/// Why the real-time source dropped a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// Decode had not taken the frames before it while the budget was at its smallest
    /// scale: the machine cannot keep up even with the least work per frame.
    BudgetAtFloor,
    /// Decode had not taken the frames before it while the budget was still coming down
    /// (a sudden load: the controller acts on the frames already measured).
    Backlog,
    /// Decode had not taken the frames before it and the budget is fixed (`--fixed-budget`).
    FixedBudget,
    /// Dropped as a recorded run dropped it ([`RunDecisions`]).
    Recorded,
}

impl DropReason {
    /// The reason's name as `metrics.json` writes it.
    pub fn name(self) -> &'static str {
        match self {
            DropReason::BudgetAtFloor => "budget_at_floor",
            DropReason::Backlog => "backlog",
            DropReason::FixedBudget => "fixed_budget",
            DropReason::Recorded => "recorded",
        }
    }
}

/// A frame the real-time source dropped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DroppedFrame {
    /// Its index in the sequence.
    pub frame: u64,
    /// Seconds after the start of the run.
    pub at_s: f64,
    /// Why.
    pub reason: DropReason,
}

/// A change of the budget scale: from `frame` on (in sequence order), frames run at `scale`
/// until the next change.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScaleChange {
    /// The first frame at the new scale.
    pub frame: u64,
    /// Seconds after the start of the run when it was decided.
    pub at_s: f64,
    /// The scale (a multiple of [`SCALE_STEP`]).
    pub scale: f32,
}

/// A snapshot verdict as accumulate applied it. Real-time accumulate takes the verdicts
/// that have arrived at its sync points: the start of each frame, each flush of a live
/// stream and the end, numbered from 0 in order; `point` is the one it was applied at (and
/// `frames_used` how many frames were integrated by then, for the reader).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AppliedVerdict {
    /// The sync point it was applied at.
    pub point: u64,
    /// Frames integrated before it.
    pub frames_used: u64,
    /// Objects found diffuse on enough observations (their fits stop).
    pub diffuse: BTreeSet<u32>,
    /// Objects found glossy (their fits take top-ups).
    pub glossy: BTreeSet<u32>,
}

/// Every decision of a run that depended on timing, in the order it was made: the budget
/// scale of each frame (as changes), the frames dropped, the verdicts applied. Written into
/// `metrics.json` as `decisions`; a replay given them ([`crate::pipeline::PipelineOptions::decisions`])
/// reproduces the run's estimate bit for bit, offline.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunDecisions {
    /// Whether the run's frame work was adaptive (else every scale is 1).
    pub adaptive: bool,
    /// The scale changes, the first at the first frame decoded.
    pub scale: Vec<ScaleChange>,
    /// The frames dropped.
    pub dropped: Vec<DroppedFrame>,
    /// The snapshot verdicts, in the order applied; `None` when they were applied at fixed
    /// points (an offline run, reproducible as it is).
    pub verdicts: Option<Vec<AppliedVerdict>>,
    /// The steps each time-bounded finish phase did (one per end of a stream, in order;
    /// [`crate::snapshot::FinishSummary::steps`]). Empty: the finishes were complete.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub finish: Vec<u64>,
}

impl RunDecisions {
    /// The scale frame `frame` ran at (1 before the first change).
    pub fn scale_of(&self, frame: u64) -> f32 {
        let k = self.scale.partition_point(|c| c.frame <= frame);
        if k == 0 {
            1.0
        } else {
            self.scale[k - 1].scale
        }
    }

    /// Whether frame `frame` was dropped.
    pub fn was_dropped(&self, frame: u64) -> bool {
        self.dropped.binary_search_by_key(&frame, |d| d.frame).is_ok()
    }

    /// Checks the record is usable: scale changes and drops in increasing frame order,
    /// scales within (0, 1] (not NaN). Names what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        if !self.scale.windows(2).all(|w| w[0].frame < w[1].frame) {
            return Err("decisions.scale: frames not in increasing order".into());
        }
        if let Some(c) = self.scale.iter().find(|c| !(c.scale > 0.0 && c.scale <= 1.0)) {
            return Err(format!(
                "decisions.scale: frame {}: scale {} not in (0, 1]",
                c.frame, c.scale
            ));
        }
        if !self.dropped.windows(2).all(|w| w[0].frame < w[1].frame) {
            return Err("decisions.dropped: frames not in increasing order".into());
        }
        Ok(())
    }
}

/// Summary of the scale over a run, for `metrics.json` and the summary line; kept as the
/// frames are integrated ([`ScaleSummary::add`]), in constant memory.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScaleSummary {
    /// Frames integrated.
    pub frames: u64,
    /// Smallest scale of an integrated frame.
    pub min: f32,
    /// Mean scale over the integrated frames.
    pub mean: f32,
    /// Integrated frames that ran below scale 1.
    pub reduced: u64,
    #[serde(skip)]
    sum: f64,
}

impl Default for ScaleSummary {
    /// No frame yet: min and mean 1 (the full budget).
    fn default() -> Self {
        ScaleSummary {
            frames: 0,
            min: 1.0,
            mean: 1.0,
            reduced: 0,
            sum: 0.0,
        }
    }
}

impl ScaleSummary {
    /// Counts one integrated frame that ran at `scale`.
    pub fn add(&mut self, scale: f32) {
        self.frames += 1;
        self.sum += f64::from(scale);
        self.min = self.min.min(scale);
        self.mean = (self.sum / self.frames as f64) as f32;
        self.reduced += u64::from(scale < 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A simulated pipeline stage on a machine of which the frames get `share`: a frame at
    /// scale `s` takes `(fixed + per_scale * s) / share` seconds of wall time, at 30 fps.
    fn run(ctl: &mut BudgetController, frames: std::ops::Range<u64>, share: impl Fn(u64) -> f64) -> Vec<f32> {
        let dt = 1.0 / 30.0;
        let mut out = Vec::new();
        for f in frames {
            let s = ctl.scale();
            out.push(s);
            let busy = (0.002 + 0.018 * f64::from(s)) / share(f);
            ctl.observe(&FrameCost {
                frame: f,
                timestamp: f as f64 * dt,
                scale: s,
                decode_s: 0.4 * busy,
                associate_s: 0.7 * busy,
                accumulate_s: busy,
                latency_s: 1.2 * busy,
            });
        }
        out
    }

    #[test]
    fn a_quiet_machine_keeps_the_full_budget() {
        // 20 ms of a 33 ms interval is the target (0.6); the full budget takes 20 ms / 1.2
        // of latency: the scale must stay 1.
        let mut c = BudgetController::new(AdaptiveBudget::default());
        let s = run(&mut c, 0..300, |_| 1.25);
        assert!(s.iter().all(|&x| x == 1.0), "{:?}", &s[..20]);
    }

    #[test]
    fn half_the_machine_halves_the_work_without_oscillating() {
        let mut c = BudgetController::new(AdaptiveBudget::default());
        let s = run(&mut c, 0..300, |f| if f < 100 { 1.25 } else { 0.5 });
        // Load from frame 100: the scale falls within a few frames...
        let after = &s[110..300];
        let lo = after.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = after.iter().copied().fold(0.0, f32::max);
        // ... to where the busiest stage takes at most the interval, and it settles: the
        // last 150 frames hold one or two neighbouring steps.
        let busy = |s: f32| (0.002 + 0.018 * f64::from(s)) / 0.5;
        assert!(busy(hi) < 1.0 / 30.0, "scale {hi} too high under load");
        let tail: BTreeSet<u32> = s[150..].iter().map(|&x| (x / SCALE_STEP) as u32).collect();
        assert!(tail.len() <= 2, "oscillates: {tail:?}");
        assert!(lo >= 0.125);
        // Load gone: the scale climbs back to 1.
        let mut c2 = c.clone();
        let back = run(&mut c2, 300..500, |_| 1.25);
        assert_eq!(*back.last().unwrap(), 1.0);
    }

    #[test]
    fn an_overloaded_machine_sits_at_the_floor() {
        let mut c = BudgetController::new(AdaptiveBudget::default());
        let s = run(&mut c, 0..100, |_| 0.05);
        assert_eq!(*s.last().unwrap(), 0.125);
    }

    #[test]
    fn scales_are_on_the_grid_and_recorded_scales_read_back() {
        let o = AdaptiveBudget::default();
        for x in [0.0, 0.1, 0.3333, 0.77, 1.0, 7.0, f32::NAN] {
            let q = quantise(x, o);
            assert!(
                (q / SCALE_STEP).fract() == 0.0 && (o.min_scale..=o.max_scale).contains(&q),
                "{x} -> {q}"
            );
        }
        let d = RunDecisions {
            adaptive: true,
            scale: vec![
                ScaleChange {
                    frame: 3,
                    at_s: 0.1,
                    scale: 0.5,
                },
                ScaleChange {
                    frame: 10,
                    at_s: 0.3,
                    scale: 0.75,
                },
            ],
            dropped: vec![DroppedFrame {
                frame: 7,
                at_s: 0.2,
                reason: DropReason::Backlog,
            }],
            verdicts: None,
            finish: Vec::new(),
        };
        assert!(d.validate().is_ok());
        assert_eq!([0, 3, 9, 10, 99].map(|f| d.scale_of(f)), [1.0, 0.5, 0.5, 0.75, 0.75]);
        assert!(d.was_dropped(7) && !d.was_dropped(6));
        let bad = RunDecisions {
            scale: vec![ScaleChange {
                frame: 1,
                at_s: 0.0,
                scale: 1.5,
            }],
            ..d
        };
        assert!(bad.validate().unwrap_err().contains("frame 1"));
    }
}
