//! What a run is asked to do: [`PipelineOptions`], with the per-frame work of a
//! [`FrameBudget`] and the presets of [`Budget`].

use std::collections::BTreeMap;

use super::budget::{AdaptiveBudget, AppliedVerdict, RunDecisions};
use crate::estimate::brdf_fit::BrdfFitOptions;
use crate::estimate::{
    AlbedoOptions, BandOptions, ElementOptions, IrradianceOptions, MaskBox, ObserveOptions, RadianceOptions,
    UnobservedOptions,
};
use crate::up::SignedAxis;

/// Settings of a run of the pipeline (a replay of a recorded sequence or a live stream).
#[derive(Clone, Debug)]
pub struct PipelineOptions {
    /// Release frames at the sequence's timestamps and drop those that do not fit (see the
    /// module docs of [`crate::pipeline`]). Default false: as fast as the stages take them,
    /// nothing dropped.
    pub realtime: bool,
    /// Seed of every random stream of the estimate; each step gets its own stream derived
    /// from it ([`PipelineOptions::seeds`]).
    pub seed: u64,
    /// Leave every K-th frame out of estimation (frames `K-1, 2K-1, ...`), counted as
    /// skipped (holdout). `None` or `Some(0)`: no holdout.
    pub holdout_every: Option<usize>,
    /// Replay only the first N frames of the sequence.
    pub max_frames: Option<usize>,
    /// Threads of the pipeline's rayon pool (data-parallel work inside stages); `None`:
    /// rayon's default (all cores).
    pub threads: Option<usize>,
    /// Slots of each bounded channel between stages. Default 2.
    pub channel_capacity: usize,
    /// What each frame may cost: pixels, rays, BRDF offers, snapshot cadence.
    pub budget: FrameBudget,
    /// In real time, scale each frame's pixels and rays (at most [`Self::budget`]) so that
    /// the per-frame stages keep up with the frame rate on the share of the machine they
    /// get ([`crate::pipeline::budget`]); `None`: a fixed budget. Ignored offline. Default on.
    pub adaptive: Option<AdaptiveBudget>,
    /// In real time, also hand a state to solve when this long has passed since the last
    /// hand-over (a snapshot every half second reads better to an operator than one every
    /// 30 frames); the solve stays off the per-frame stages, and a state that a newer one
    /// overtakes is superseded. Ignored offline, where hand-overs are fixed points of the
    /// result. `None`: by frames only ([`FrameBudget::publish_every`]).
    pub publish_interval: Option<std::time::Duration>,
    /// In real time (and live), the end of a stream's time budget: from the last frame's
    /// arrival to its final snapshot on disk, the pipeline spends at most this long on
    /// what the per-frame budget left undone (the finish phase,
    /// [`crate::snapshot::FinishSummary`]: initial irradiance samples of observed elements
    /// first, then glossy objects' BRDF top-ups, radiosity rays of unobserved elements,
    /// irradiance refinement where it is most uncertain), keeping back the time the last
    /// snapshot took to solve and publish. `Some(ZERO)`: no finish work; `None`: every
    /// deferred piece done, however long it takes. Offline the finish is always complete
    /// (deterministic). Default 2 s.
    pub finish: Option<std::time::Duration>,
    /// Replay the timing-dependent decisions a real-time run recorded (its `metrics.json`'s
    /// `decisions`: the budget scale of each frame, the frames dropped, when each verdict
    /// was applied), offline and without a clock: the same frames with the same work give
    /// that run's estimate bit for bit. Use with `realtime` false.
    pub decisions: Option<RunDecisions>,
    /// Drop a pixel whose footprint straddles an edge of the mesh (its radiance mixes two
    /// surfaces). Default true.
    pub reject_edges: bool,
    /// Surface element size.
    pub elements: ElementOptions,
    /// Radiance field statistics.
    pub radiance: RadianceOptions,
    /// Irradiance sampling.
    pub irradiance: IrradianceOptions,
    /// Per-object BRDF fit.
    pub brdf: BrdfFitOptions,
    /// Albedo estimate settings.
    pub albedo: AlbedoOptions,
    /// The snapshot's fixed point of the unobserved surfaces' light: the inference of light
    /// no frame saw, the ceiling prior ([`crate::estimate::unobserved`]).
    pub unobserved: UnobservedOptions,
    /// Object names by id, reported in `materials.json` when given.
    pub names: Option<BTreeMap<u32, String>>,
    /// The capture's up axis when the user names it (`--up`); `None` detects it from the
    /// cameras and the mesh ([`crate::up`]).
    pub up: Option<SignedAxis>,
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
    /// Test hook: extra time accumulate spends on each frame (a slow estimator).
    #[cfg(feature = "test-support")]
    pub extra_delay_per_frame: std::time::Duration,
}

impl Default for PipelineOptions {
    /// The [`Budget::Full`] preset.
    fn default() -> Self {
        PipelineOptions {
            realtime: false,
            seed: 1,
            holdout_every: None,
            max_frames: None,
            threads: None,
            channel_capacity: 2,
            budget: FrameBudget::full(),
            adaptive: Some(AdaptiveBudget::default()),
            publish_interval: None,
            finish: Some(std::time::Duration::from_secs(2)),
            decisions: None,
            reject_edges: true,
            elements: ElementOptions::default(),
            radiance: RadianceOptions::default(),
            irradiance: IrradianceOptions::default(),
            brdf: BrdfFitOptions::default(),
            albedo: AlbedoOptions::default(),
            unobserved: UnobservedOptions::default(),
            names: None,
            up: None,
            ignore_objects: Vec::new(),
            mask_boxes: Vec::new(),
            unobserved_samples: 32,
            redundant: Some(RedundancyOptions::default()),
            skip_diffuse_after: 1500,
            #[cfg(feature = "test-support")]
            extra_delay_per_frame: std::time::Duration::ZERO,
        }
    }
}

/// The presets of the per-frame work ([`PipelineOptions::preset`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Budget {
    /// [`FrameBudget::full`]: the converged estimate of a recorded sequence replayed as
    /// fast as possible.
    #[default]
    Full,
    /// [`FrameBudget::realtime`]: a 1200x680 stream at 30 fps on a 2-core machine.
    Realtime,
    /// [`FrameBudget::thorough`] and BRDF reservoirs of [`THOROUGH_RESERVOIR`]
    /// observations: for short recordings of small glossy objects.
    Thorough,
}

impl std::str::FromStr for Budget {
    type Err = String;

    /// `full`, `realtime` or `thorough`.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "full" => Ok(Budget::Full),
            "realtime" => Ok(Budget::Realtime),
            "thorough" => Ok(Budget::Thorough),
            _ => Err(format!("budget {s:?} is not full, realtime or thorough")),
        }
    }
}

/// Observations kept per object by [`Budget::Thorough`] (twice the default reservoir).
pub const THOROUGH_RESERVOIR: usize = 6000;

/// What each frame of a run may cost. Budgets are counted in pixels and rays, never in
/// time, so that a run's result does not depend on the machine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameBudget {
    /// Pixels cast per frame at most: a keyed regular grid over the frame
    /// ([`crate::estimate::PixelPlan`]).
    pub pixels: usize,
    /// Confine the pixels to bands of rows, so that a decoder reads only the compressed
    /// blocks holding them; `None`: a grid over the whole frame.
    pub bands: Option<BandOptions>,
    /// Rays accumulate casts per frame, after integrating it, for the initial irradiance
    /// samples of newly observed elements; elements beyond it wait for later frames (and
    /// the end of the stream). `u64::MAX`: no bound.
    pub new_element_rays: u64,
    /// Further irradiance rays per frame: radiosity rays of unobserved elements, then
    /// refinement where the irradiance is most uncertain.
    pub irradiance_rays: u64,
    /// BRDF rays per frame: each object seen in the frame may keep offers (each casting
    /// [`crate::estimate::brdf_fit::ObjectBrdfFit::rays_per_observation`] rays) within an
    /// equal share of it. Early in a capture most offers are kept; once the reservoirs are
    /// full most are not (and cost nothing), so later frames offer more.
    pub brdf_rays: u64,
    /// Most observations offered to each object's BRDF fit per frame (a keyed regular
    /// subsample when there are more).
    pub brdf_offers_per_object: usize,
    /// Publish a snapshot every this many integrated frames, and always at the end. 0:
    /// only at the end.
    pub publish_every: usize,
    /// Cast 16 sub-rays through each edge pixel and give objects too small for a whole
    /// pixel observations from the pixels that straddle them ([`crate::estimate::MixedPixel`],
    /// unmixed with the other surface's radiance).
    pub mixed_pixels: bool,
}

impl FrameBudget {
    /// Every pixel of frames up to 200 000 pixels, and rays enough for the converged
    /// estimate of a recorded sequence; a snapshot every 10 frames.
    pub fn full() -> Self {
        FrameBudget {
            pixels: 200_000,
            bands: None,
            new_element_rays: u64::MAX,
            irradiance_rays: 20_000,
            brdf_rays: 120_000,
            brdf_offers_per_object: 128,
            publish_every: 10,
            mixed_pixels: true,
        }
    }

    /// What keeps a 1200x680 stream at 30 fps in real time on a 2-core machine with its
    /// decoding (`cargo bench --bench realtime`): 3000 pixels in bands of rows (a PIZ
    /// frame's decoder then skips most of its blocks), 6000 + 3000 irradiance rays and 8000
    /// BRDF rays per frame, a snapshot every 30 frames (one a second). A 30 fps stream has
    /// many more frames than a sparse recording, so the estimate gathers similar totals.
    pub fn realtime() -> Self {
        FrameBudget {
            pixels: 3000,
            bands: Some(BandOptions::default()),
            new_element_rays: 6_000,
            irradiance_rays: 3_000,
            brdf_rays: 8_000,
            brdf_offers_per_object: 32,
            publish_every: 30,
            mixed_pixels: false,
        }
    }

    /// [`FrameBudget::full`] with every observation of every frame offered to the BRDF fits
    /// (no per-frame cap on offers or BRDF rays). What limits the fit of a small sharp lobe
    /// in a short recording is how many of its observations the fit keeps, not their
    /// directions (`docs/accuracy.md`).
    pub fn thorough() -> Self {
        FrameBudget {
            brdf_rays: u64::MAX,
            brdf_offers_per_object: usize::MAX,
            ..FrameBudget::full()
        }
    }

    /// This budget's rays scaled by `scale` (the adaptive real-time budget,
    /// [`crate::pipeline::budget`]): `n` becomes `round(n * scale)`, at least 1 where `n` was
    /// not 0; unbounded stays unbounded. Scale 1 is this budget exactly.
    pub fn rays_scaled(&self, scale: f32) -> Self {
        let f = |n: u64| {
            if n == u64::MAX || n == 0 || scale >= 1.0 {
                n
            } else {
                ((n as f64 * f64::from(scale)).round() as u64).max(1)
            }
        };
        FrameBudget {
            new_element_rays: f(self.new_element_rays),
            irradiance_rays: f(self.irradiance_rays),
            brdf_rays: f(self.brdf_rays),
            ..*self
        }
    }

    /// The budget of a preset.
    pub fn of(budget: Budget) -> Self {
        match budget {
            Budget::Full => FrameBudget::full(),
            Budget::Realtime => FrameBudget::realtime(),
            Budget::Thorough => FrameBudget::thorough(),
        }
    }
}

impl PipelineOptions {
    /// The default options with the budget of `budget` (and, for [`Budget::Thorough`], BRDF
    /// reservoirs of [`THOROUGH_RESERVOIR`] observations).
    pub fn preset(budget: Budget) -> Self {
        let mut o = PipelineOptions {
            budget: FrameBudget::of(budget),
            ..PipelineOptions::default()
        };
        if budget == Budget::Thorough {
            o.brdf.reservoir = THOROUGH_RESERVOIR;
        }
        o
    }

    /// The seeds of the estimate's random streams, each derived from [`Self::seed`].
    pub fn seeds(&self) -> StreamSeeds {
        StreamSeeds::from(self.seed)
    }

    /// Whether a frame's work is scaled from frame to frame: in real time with
    /// [`Self::adaptive`], or when replaying recorded [`Self::decisions`].
    pub fn scales_budget(&self) -> bool {
        self.decisions.is_some() || self.controls_budget()
    }

    /// Whether the budget controller decides the scales from measured costs: in real time
    /// with [`Self::adaptive`], and not replaying recorded decisions.
    pub fn controls_budget(&self) -> bool {
        self.realtime && self.adaptive.is_some() && self.decisions.is_none()
    }

    /// The verdicts a replayed record applies, when it recorded them.
    pub fn recorded_verdicts(&self) -> Option<&[AppliedVerdict]> {
        self.decisions.as_ref().and_then(|d| d.verdicts.as_deref())
    }

    /// Whether snapshot verdicts are applied at accumulate's sync points (as they arrive, or
    /// as a record says) rather than at the offline fixed points: in real time, and when
    /// replaying a real-time run's record.
    pub fn verdicts_at_sync_points(&self) -> bool {
        self.realtime || self.recorded_verdicts().is_some()
    }

    /// The pixel selection of a frame: the budget's pixels and bands.
    pub fn observe_options(&self) -> ObserveOptions {
        ObserveOptions {
            pixel_budget: self.budget.pixels,
            seed: self.seeds().pixels,
            reject_edges: self.reject_edges,
            bands: self.budget.bands,
        }
    }
}

/// The seeds of a run's independent random streams, derived from one seed so that each
/// step's stream is its own whatever the others draw.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamSeeds {
    /// Pixel selection ([`crate::estimate::PixelPlan`]).
    pub pixels: u64,
    /// Radiance field statistics.
    pub radiance: u64,
    /// Irradiance sampling.
    pub irradiance: u64,
    /// BRDF fits.
    pub brdf: u64,
    /// The keyed subsample of BRDF offers per object and frame.
    pub offers: u64,
}

impl From<u64> for StreamSeeds {
    fn from(seed: u64) -> Self {
        StreamSeeds {
            pixels: seed,
            radiance: seed ^ 0x5241_4449,
            irradiance: seed ^ 0x4952_5241,
            brdf: seed ^ 0x4252_4446,
            offers: seed,
        }
    }
}

/// When a frame counts as redundant ([`PipelineOptions::redundant`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RedundancyOptions {
    /// Largest camera displacement from the last fully observed frame, metres.
    pub max_translation_m: f32,
    /// Largest rotation from the last fully observed frame, degrees.
    pub max_rotation_deg: f32,
    /// Pixel budget of a redundant frame, as a fraction of [`FrameBudget::pixels`].
    pub pixel_fraction: f32,
    /// Offer a redundant frame's observations to the BRDF fits (of objects not found
    /// diffuse). Default false: a redundant frame sees what the last full frame saw from
    /// nearly the same direction, so its observations add little that the top-ups of the
    /// stored ones do not (the frame's BRDF share goes to top-ups either way); on a 300-frame
    /// 1200x680 walk the offers cost 1.2-1.4x the replay's time for errors within the
    /// seeds' spread (`cargo bench --bench skips`).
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

/// Whether frame `index` (0-based, in sequence order) is left out by
/// [`PipelineOptions::holdout_every`]: frames K-1, 2K-1, ... (`None` or `Some(0)`: none). The
/// one rule that replay, `render --holdout-every` and `evaluate` share.
pub fn is_held_out(index: usize, every: Option<usize>) -> bool {
    every.is_some_and(|k| k > 0 && (index + 1).is_multiple_of(k))
}
