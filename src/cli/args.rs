//! The command line's arguments (clap): one struct per command, documented for `--help`.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use matfusion::app::bench::Knob;
use matfusion::eval::DEFAULT_PIXELS_PER_DEGREE;
use matfusion::render::DEFAULT_MAX_DEPTH;
use matfusion::up::SignedAxis;

/// matfusion estimates surface materials (diffuse albedo per surface element and a
/// simplified Disney BRDF per object) from the HDR frames and camera poses of a room
/// capture, and renders scenes with them.
///
/// Conventions: radiance is linear RGB; poses are camera-to-world with OpenCV axes
/// (x right, y down, z forward); roughness is perceptual (GGX alpha = roughness^2).
#[derive(Parser)]
#[command(name = "matfusion", version, about, long_about)]
pub struct Cli {
    /// Worker threads for data-parallel work (default: all cores).
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Render a scene description (JSON) into a ground-truth HDR sequence: frames, poses,
    /// depth, the mesh with object ids, the true materials and the held-out views.
    Synth(SynthArgs),
    /// Path trace one camera of a scene description into a float EXR (linear radiance).
    RenderScene(RenderSceneArgs),
    /// Export a scene description as one PLY per object plus a JSON of materials and
    /// cameras (what the Mitsuba cross-check reads).
    ExportScene(ExportSceneArgs),
    /// Export a published estimate (a replay's or live run's output folder: its
    /// `materials.json` and `albedo.ply`) for other renderers: `materials.glb`, glTF 2.0 with
    /// the per-vertex albedo as COLOR_0 and one material per object (metallic 0, roughness,
    /// KHR_materials_specular / _ior so that F0 = 0.08 specular, emitters with
    /// KHR_materials_emissive_strength), and `mitsuba/`, a Mitsuba 3 scene (`scene.xml`,
    /// one PLY per object with the albedo as the `vertex_color` attribute, `diffuse` or
    /// `principled` BSDFs, area emitters, the last frame's camera as the default sensor).
    /// Every published snapshot writes both too.
    Export(ExportArgs),
    /// Replay a sequence through the estimation pipeline and publish the materials:
    /// `materials.json`, `albedo.ply` (per-vertex albedo), `materials.glb`, `mitsuba/` and `metrics.json`
    /// in OUT.
    /// Bad frames (missing or corrupt files, bad poses, wrong sizes) are skipped and counted.
    Replay(ReplayArgs),
    /// Replay every sequence of a manifest (JSON or CSV: sequence, and optionally mesh,
    /// seed, budget, frames, name), JOBS at a time, each into OUT/NAME/ (written under
    /// OUT/.partial/ and moved into place when finished). A sequence that fails is recorded
    /// with its reason and the others go on; running the same manifest again skips the
    /// sequences whose inputs and options are unchanged (a content hash in
    /// OUT/NAME/batch_entry.json) and redoes those that failed. Writes OUT/batch.json and
    /// OUT/batch.csv: per sequence its status, frames used and skipped, wall time, and with
    /// a truth/materials.json its errors.
    Batch(BatchArgs),
    /// Take frames live over TCP from a SLAM system (or `matfusion send`), in the wire
    /// format of docs/wire.md, and run the replay pipeline on them: snapshots are published
    /// into OUT as frames arrive, and after each producer's stream. Producers connect one
    /// after another; one that connects while another streams is refused. A live stream
    /// never makes the server wait: frames the pipeline cannot take are dropped and counted.
    /// SIGINT or SIGTERM ends the current stream, writes the final snapshot and exits.
    Live(LiveArgs),
    /// Stream a recorded sequence to a `matfusion live` server the way a live system would:
    /// as fast as the server takes it (lossless, nothing dropped), or with --realtime at the
    /// sequence's frame rate as a live stream (the server drops what it cannot take).
    Send(SendArgs),
    /// Measure what the estimator's budgets buy: `bench sweep` (error against run time for
    /// budget settings around the defaults, on ground-truth sequences) and `bench scale`
    /// (time per frame and memory against mesh size and sequence length).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Render novel views with a run's published materials (its `materials.json` and
    /// `albedo.ply`): path traced through the estimated scene, lit by the emitters the run
    /// detected (their estimated radiance), light bouncing through the estimated albedo and
    /// lobes. One linear HDR EXR per pose, named `frame%06d.exr` after the pose's frame
    /// number, so that `matfusion eval` matches them with the captured frames.
    Render(RenderArgs),
    /// Evaluate test renders against reference frames (the paper's protocol): L2 and
    /// LDR-/HDR-FLIP per frame, the first --test set ("ours") compared against the second
    /// (the diffuse-only baseline). Writes REPORT_DIR/report.json, error maps, a plot of
    /// error per frame and side-by-side strips; prints a summary.
    Eval(EvalArgs),
    /// The source paper's evaluation protocol in one command: replay SEQ with the target
    /// frames left out (every K-th with --holdout-every, or the held-out views in
    /// SEQ/holdout/ that `matfusion synth` writes), render the targets with the estimate
    /// and with its diffuse-only reconstruction (the baseline), and `eval` both against the
    /// captured targets. OUT gets estimate/, targets/, ours/, baseline/ and report/.
    Evaluate(EvaluateArgs),
    /// Describe a sequence folder (any supported layout): frames, intrinsics, poses.
    Inspect(InspectArgs),
    /// Make an 8-bit capture of an HDR sequence, as a camera would record it: exposure,
    /// response curve, clipping at the top code, 8-bit JPEG (or PNG) frames; depth, poses,
    /// mesh, truth and held-out views copied. For testing what 8-bit input does to the
    /// estimate (the zoo's LDR variants); OUT/ldr.json records the settings and the share of
    /// clipped pixels.
    Ldr(LdrArgs),
    /// Resample an HDR sequence to another frame size, as a camera of that size with the
    /// same optical centre would see it: scaled to cover the size and cropped about the
    /// centre, radiance interpolated bilinearly, depth by the nearest pixel, intrinsics
    /// scaled; poses, mesh, truth and held-out views copied. For running the real-time
    /// budget on small renders at capture resolution (`bench zoo --size`); the frames hold
    /// no more detail than the originals. OUT/resample.json records what was done.
    Resample(ResampleArgs),
}

/// Arguments of `matfusion resample`.
#[derive(clap::Args)]
pub struct ResampleArgs {
    /// The HDR sequence folder (matfusion layout, EXR frames).
    pub seq: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame size, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size, default_value = "1200x680")]
    pub size: [u32; 2],
}

/// A frame size `WIDTHxHEIGHT`.
pub fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("size {s:?} is not WIDTHxHEIGHT"))?;
    let n = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| format!("size {s:?}: {v:?} is not a positive integer"))
    };
    Ok([n(w)?, n(h)?])
}

/// Arguments of `matfusion ldr`.
#[derive(clap::Args)]
pub struct LdrArgs {
    /// The HDR sequence folder (matfusion layout, EXR frames).
    pub seq: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Multiply the linear radiance by this before encoding (default: chosen so that
    /// --clip-percent of the pixels clip).
    #[arg(long)]
    pub exposure: Option<f32>,
    /// Percentage of all pixels to clip when --exposure is not given.
    #[arg(long, default_value_t = 3.0)]
    pub clip_percent: f32,
    /// Response curve the codes are written with (as `replay --response`).
    #[arg(long, default_value = "srgb")]
    pub response: String,
    /// JPEG quality (1-100).
    #[arg(long, default_value_t = 92)]
    pub quality: u8,
    /// Write lossless PNG frames instead of JPEG.
    #[arg(long)]
    pub png: bool,
    /// Lay the output out as NICE-SLAM's Replica download: OUT/cam_params.json above the
    /// sequence in OUT/NAME.
    #[arg(long, value_name = "NAME")]
    pub nice_slam: Option<String>,
}

/// Arguments of `matfusion synth`.
#[derive(clap::Args)]
pub struct SynthArgs {
    /// The scene file (format: docs/formats.md, "Scene descriptions").
    pub scene: PathBuf,
    /// Output sequence folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Samples per pixel (default: the scene's `render.spp`).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Render only the first N trajectory frames.
    #[arg(long)]
    pub frames: Option<usize>,
}

/// Arguments of `matfusion render-scene`.
#[derive(clap::Args)]
pub struct RenderSceneArgs {
    /// The scene file.
    pub scene: PathBuf,
    /// Camera index: trajectory frames first, then held-out views.
    #[arg(long, default_value_t = 0)]
    pub camera: usize,
    /// Samples per pixel.
    #[arg(long, default_value_t = 64)]
    pub spp: u32,
    /// Seed of the random streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Maximum path depth (1 = emitters only, 2 = direct light; default: the scene's).
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Output EXR file.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `matfusion export-scene`.
#[derive(clap::Args)]
pub struct ExportSceneArgs {
    /// The scene file.
    pub scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `matfusion export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// The output folder of a run.
    pub dir: PathBuf,
    /// Where to write (default: DIR).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The capture's up axis (+x, -x, +y, -y, +z, -z), overriding the "up" of
    /// materials.json (which the run detected from its cameras and the floor).
    #[arg(long, value_name = "AXIS", allow_hyphen_values = true)]
    pub up: Option<SignedAxis>,
}

/// Arguments of `matfusion replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The sequence folder (any supported layout).
    pub seq: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Mesh with per-face object ids (default: SEQ/mesh.ply).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Release frames at their capture times and drop those the pipeline cannot take.
    #[arg(long)]
    pub realtime: bool,
    /// Per-frame work budgets: `full` (every pixel of small frames, rays for a converged
    /// estimate) or `realtime` (what keeps 1200x680 at 30 fps on 2 cores: 3000 pixels in
    /// three bands of rows, so that only the EXR blocks holding them are decoded).
    /// Default: `realtime` with --realtime or --decisions, else `full`.
    #[arg(long, value_enum)]
    pub budget: Option<BudgetArg>,
    /// Pixels observed per frame at most (overrides the budget's).
    #[arg(long)]
    pub pixel_budget: Option<usize>,
    /// Camera response of 8-bit frames (PNG, JPEG), applied when they are read: `srgb`
    /// (the default), `linear`, `gamma:G` (linear = code^G), or a table file of 256 linear
    /// values, one per code 0-255. The exposure need not be known: albedos are ratios of
    /// radiances and do not depend on it. EXR frames are linear and ignore it.
    #[arg(long, default_value = "srgb")]
    pub response: String,
    /// With --realtime: keep the budget fixed. By default a real-time run scales each
    /// frame's pixels and rays down (never above the budget) when the machine is busy, so
    /// that it keeps up with the frame rate instead of dropping frames; metrics.json
    /// records the scale of every frame ("decisions").
    #[arg(long)]
    pub fixed_budget: bool,
    /// Replay the decisions a real-time run recorded in its metrics.json (the budget scale
    /// of each frame, the frames it dropped, when it applied each snapshot verdict),
    /// offline: the run's estimate, reproduced bit for bit. Give the same sequence, seed
    /// and --budget as that run (the budget defaults to `realtime` here); not with
    /// --realtime.
    #[arg(long, value_name = "METRICS_JSON", conflicts_with = "realtime")]
    pub decisions: Option<PathBuf>,
    /// Seed of the estimate's random streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Leave every K-th frame out of estimation (frames K-1, 2K-1, ...).
    #[arg(long)]
    pub holdout_every: Option<usize>,
    /// Publish a snapshot every N integrated frames (0: only at the end). Default: the
    /// budget's (10 for `full`, 30 for `realtime`), or 0 with --publish-interval.
    #[arg(long)]
    pub publish_every: Option<usize>,
    /// With --realtime: also publish a snapshot when this many seconds have passed since
    /// the last (e.g. 0.5); with it, --publish-every defaults to 0 (by time only).
    #[arg(long, value_name = "SECONDS", requires = "realtime")]
    pub publish_interval: Option<f64>,
    /// With --realtime: when the stream ends, spend at most this long, from the last frame's
    /// arrival to the final snapshot on disk, on what the per-frame budget left undone
    /// (initial irradiance samples of elements seen late, the BRDF offers the per-frame
    /// shares could not afford, glossy objects' top-ups, radiosity of unseen surfaces,
    /// refinement where the irradiance is least certain),
    /// keeping back what the last snapshot took to solve and publish. 0: none; inf: all of
    /// it, however long. metrics.json and materials.json say what it spent. Offline runs
    /// always do all of it.
    #[arg(long, value_name = "SECONDS", default_value_t = 2.0, requires = "realtime")]
    pub finish: f64,
    /// Replay only the first N frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// JSON map of object names, {"<id>": "<name>", ...}, reported in materials.json.
    #[arg(long)]
    pub names: Option<PathBuf>,
    /// The capture's up axis (+x, -x, +y, -y, +z, -z) for the exports: the glTF's root
    /// rotation to its +Y up, and the Mitsuba scene's fallback camera. Default: detected
    /// from the cameras (held upright on average) and confirmed by the floor; written to
    /// materials.json as "up".
    #[arg(long, value_name = "AXIS", allow_hyphen_values = true)]
    pub up: Option<SignedAxis>,
    /// Live view in Rerun: save it to TARGET when it ends in `.rrd`, otherwise stream
    /// it to the viewer at the gRPC URL TARGET (`rerun+http://127.0.0.1:9876/proxy` is
    /// where `rerun` listens). Shows frames, camera path, the mesh coloured by albedo
    /// and by coverage (red unobserved, amber uncertain, green confident), each
    /// object's roughness and specular with their uncertainty, per-frame latency.
    /// Needs a build with `--features rerun`.
    #[arg(long, value_name = "TARGET")]
    pub rerun: Option<String>,
}

/// Arguments of `matfusion batch`.
#[derive(clap::Args)]
pub struct BatchArgs {
    /// The manifest (JSON or CSV); relative paths in it are relative to its folder.
    pub manifest: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Sequences replayed at once (each gets cores / JOBS threads).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Run only the entry of this name (repeatable), leaving OUT/batch.json as it is: its
    /// line goes to OUT/.rows/NAME.json. What a cluster's task runs (scripts/ray/).
    #[arg(long, value_name = "NAME", conflicts_with_all = ["summarize", "list"])]
    pub only: Vec<String>,
    /// Run nothing: write OUT/batch.json and OUT/batch.csv from the lines the entries
    /// recorded in OUT/.rows/ (an entry without one is recorded failed). JOBS and --threads
    /// are recorded as the runner's.
    #[arg(long, conflicts_with = "list")]
    pub summarize: bool,
    /// Run nothing: print the manifest's entries as resolved (output names, paths, seeds),
    /// one JSON object per line.
    #[arg(long)]
    pub list: bool,
}

/// Arguments of `matfusion inspect`.
#[derive(clap::Args)]
pub struct InspectArgs {
    /// The sequence folder.
    pub seq: PathBuf,
}

/// `matfusion bench` sub-commands.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Sweep the budgets (pixels per frame, Monte Carlo samples per element and per
    /// observation, refinement and BRDF ray schedules; one at a time and all together) on
    /// ground-truth sequences (`truth/materials.json` as `matfusion synth` writes it; the
    /// held-out views of `holdout/`, or else every 4th frame left out of the replays). Per setting: replay wall time, per-frame work, rays,
    /// albedo / roughness / specular errors against the truth, HDR-FLIP of the held-out views
    /// rendered with the estimate, and the combined error (each error over its median across
    /// the settings, averaged). Writes OUT/sweep.csv and OUT/sweep.png (Pareto front per
    /// panel, the default ringed; over all sequences together when there are several) and
    /// prints where the default sits. With --from, no replay: a sweep.csv written before is
    /// analysed and plotted again.
    Sweep {
        /// Ground-truth sequence folders.
        #[arg(required_unless_present = "from")]
        seq: Vec<PathBuf>,
        /// Analyse and plot this sweep.csv instead of running the sweep.
        #[arg(long)]
        from: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Seeds per setting.
        #[arg(long, default_value_t = 1)]
        seeds: u64,
        /// Samples per pixel of the held-out renders.
        #[arg(long, default_value_t = 32)]
        spp: u32,
        /// Only these knobs (all, pixels, element_samples, observation_samples, refinement,
        /// brdf_rays); the default setting is always run.
        #[arg(long, value_delimiter = ',')]
        knobs: Vec<Knob>,
    },
    /// The estimator on the scene zoo (rooms rendered by Mitsuba 3, `replay/zoo/`): per scene
    /// and seed the errors against the scene's truth (albedo per object and per vertex of
    /// textured objects, glossy detection, lobe errors, emitters, held-out HDR-FLIP against
    /// the diffuse baseline), then their distributions (median, p90, max). Writes
    /// OUT/zoo_objects.csv, OUT/zoo_runs.csv and OUT/zoo.json and prints the summary.
    Zoo {
        /// Zoo scene folders (default: every scene under replay/zoo/).
        scenes: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Seeds of the estimate.
        #[arg(long, value_delimiter = ',', default_value = "1,2,3,4")]
        seeds: Vec<u64>,
        /// The replays' budget.
        #[arg(long, value_enum, default_value = "full")]
        budget: BudgetArg,
        /// Samples per pixel of the held-out renders (0: no renders).
        #[arg(long, default_value_t = 32)]
        spp: u32,
        /// Objects seen over less than this fraction of their area are reported, not judged.
        #[arg(long, default_value_t = 0.3)]
        min_visible: f64,
        /// Replay without inferring light no frame saw and without the ceiling prior (the
        /// albedo bias that the inference removes, side by side with a default run).
        #[arg(long)]
        no_infer_light: bool,
        /// Replay 8-bit captures of the scenes (`matfusion ldr` with its defaults: the
        /// exposure that clips 3 % of the pixels, sRGB, JPEG quality 92), written to
        /// OUT/ldr/SCENE; emission errors against the truth times the exposure; no
        /// held-out FLIP (the held-out views are the HDR truth's).
        #[arg(long)]
        ldr: bool,
        /// Replay the scenes resampled to this frame size, WIDTHxHEIGHT (`matfusion
        /// resample`, written to OUT/resampled/SCENE and reused), e.g. 1200x680 for the
        /// real-time budget at capture resolution.
        #[arg(long, value_parser = parse_size)]
        size: Option<[u32; 2]>,
        /// Replay every scene and seed twice, offline (--budget) and in real time (at the
        /// frames' rate, the realtime budget and its finish phase), and compare: both
        /// summaries, real time's error ratios, whether the same emitters and glossy objects
        /// were found, drops, latency, the final snapshot's delay and when the final
        /// emitters and lobes were first held.
        #[arg(long)]
        realtime: bool,
    },
    /// Time per frame and resident memory as a run goes on, for the sequence's mesh
    /// subdivided to each --faces count and its frames cycled to --frames (real-time
    /// budget, one snapshot at the end). Writes OUT/scale.csv, OUT/scale_runs.json and
    /// OUT/scale.png.
    Scale {
        /// The sequence (its mesh.ply is subdivided, its frames cycled).
        seq: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Face counts (at least; subdivision quadruples).
        #[arg(long, value_delimiter = ',', default_value = "10000,100000,1000000")]
        faces: Vec<usize>,
        /// Frames per run.
        #[arg(long, default_value_t = 2000)]
        frames: usize,
        /// Frames per measurement window.
        #[arg(long, default_value_t = 100)]
        window: u64,
    },
}

/// Arguments of `matfusion live`.
#[derive(clap::Args)]
pub struct LiveArgs {
    /// Address to listen on (loopback by default; 0.0.0.0:PORT for every interface).
    #[arg(long, default_value = "127.0.0.1:7878")]
    pub listen: String,
    /// The reconstructed mesh with per-face object ids (PLY).
    #[arg(long)]
    pub mesh: PathBuf,
    /// Output folder: materials.json, albedo.ply and, at the end, metrics.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the estimate's random streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Per-frame work budgets (see `replay --help`). Default `realtime`.
    #[arg(long, value_enum, default_value = "realtime")]
    pub budget: BudgetArg,
    /// Pixels observed per frame at most (overrides the budget's).
    #[arg(long)]
    pub pixel_budget: Option<usize>,
    /// Keep the per-frame budget fixed. By default (without --deterministic) each frame's
    /// pixels and rays are scaled down (never above the budget) when the machine is busy,
    /// so that the stream is kept up with instead of dropped; metrics.json records the
    /// scale of every frame.
    #[arg(long)]
    pub fixed_budget: bool,
    /// Publish a snapshot every N integrated frames (and after every stream). Default: the
    /// budget's, or 0 with --publish-interval.
    #[arg(long)]
    pub publish_every: Option<usize>,
    /// Also publish a snapshot when this many seconds have passed since the last (e.g. 0.5;
    /// not with --deterministic, where snapshots are fixed points of the result).
    #[arg(long, value_name = "SECONDS", conflicts_with = "deterministic")]
    pub publish_interval: Option<f64>,
    /// When a producer's stream ends, spend at most this long, from its last frame's arrival
    /// to the final snapshot on disk, on what the per-frame budget left undone (see `replay
    /// --help`, --finish). 0: none; inf: all of it. With --deterministic all of it, always.
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = 2.0,
        conflicts_with = "deterministic"
    )]
    pub finish: f64,
    /// Offline semantics: every snapshot solved in order and diffuse verdicts applied at
    /// fixed points, so that frames sent losslessly (`send` without --realtime) give the
    /// materials of `replay` with the same seed and budget, bit for bit. Without it (live
    /// capture) snapshots are solved on a low-priority thread and the newest state wins.
    #[arg(long)]
    pub deterministic: bool,
    /// Exit after this many producers' streams have ended (default: run until a signal).
    #[arg(long)]
    pub max_streams: Option<u64>,
    /// Disconnect a producer silent for this many seconds.
    #[arg(long, default_value_t = 30.0)]
    pub idle_timeout: f64,
    /// Largest frame accepted, in pixels (width x height).
    #[arg(long, default_value_t = 4096 * 4096)]
    pub max_pixels: u64,
    /// JSON map of object names, {"<id>": "<name>", ...}, reported in materials.json.
    #[arg(long)]
    pub names: Option<PathBuf>,
    /// The capture's up axis (+x, -x, +y, -y, +z, -z) for the exports: the glTF's root
    /// rotation to its +Y up, and the Mitsuba scene's fallback camera. Default: detected
    /// from the cameras (held upright on average) and confirmed by the floor; written to
    /// materials.json as "up".
    #[arg(long, value_name = "AXIS", allow_hyphen_values = true)]
    pub up: Option<SignedAxis>,
}

/// Arguments of `matfusion send`.
#[derive(clap::Args)]
pub struct SendArgs {
    /// The sequence folder (any supported layout).
    pub seq: PathBuf,
    /// The live server's address.
    #[arg(long, default_value = "127.0.0.1:7878")]
    pub to: String,
    /// Release frames at their capture times, as a live stream.
    #[arg(long)]
    pub realtime: bool,
    /// Pixel format on the wire: `auto` sends half floats when they hold the frame exactly,
    /// else single floats.
    #[arg(long, value_enum, default_value = "auto")]
    pub format: FormatArg,
    /// Send only the first N frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Decode every frame before streaming, so that file decoding does not limit the rate
    /// (for throughput measurements).
    #[arg(long)]
    pub preload: bool,
}

/// `send --format` values.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum FormatArg {
    /// Half floats when exact, else single floats.
    Auto,
    /// Half floats.
    F16,
    /// Single floats.
    F32,
    /// 8-bit sRGB.
    Srgb8,
}

/// `--budget` values.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum BudgetArg {
    /// Converged estimates of recorded sequences.
    Full,
    /// Real time at 1200x680, 30 fps, 2 cores.
    Realtime,
    /// `full`, with every observation offered to the BRDF fits and twice their reservoir:
    /// for short recordings of glossy objects (2-4x the replay time of `full`).
    Thorough,
}

/// Arguments of `matfusion render`.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// The sequence folder: its mesh, intrinsics and (without --poses) its poses.
    pub seq: PathBuf,
    /// The run's output folder (holding materials.json and albedo.ply).
    #[arg(long)]
    pub materials: PathBuf,
    /// A traj.txt to render instead of the sequence's own poses (one row-major
    /// camera-to-world 4x4 per line, OpenCV axes; frame k is line k).
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// A cam_params.json with the intrinsics (default: the sequence's).
    #[arg(long)]
    pub cam: Option<PathBuf>,
    /// Mesh with per-face object ids (default: SEQ/mesh.ply).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Output folder for the frames.
    #[arg(long)]
    pub out: PathBuf,
    /// Paths per pixel (on average with --progressive).
    #[arg(long, default_value_t = 64)]
    pub spp: u32,
    /// Render the diffuse reconstruction of the same run instead (the source paper's
    /// baseline): no specular lobe, each object's albedo as a diffuse-only estimate
    /// reports it (`apparent_albedo`).
    #[arg(long)]
    pub diffuse_only: bool,
    /// Path vertices at most (1: emitters only, 2: direct light, ...). A closed room
    /// with bright walls loses about 3 % of its light at 6 (the sample's held-out view).
    #[arg(long, default_value_t = DEFAULT_MAX_DEPTH)]
    pub max_depth: u32,
    /// Seed of the renderer's random streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Render only the frames `replay --holdout-every K` left out (frames K-1, 2K-1, ...).
    #[arg(long)]
    pub holdout_every: Option<usize>,
    /// Render only the first N poses (after --holdout-every).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Progressive: a quarter of the paths first, the rest where the relative noise is
    /// largest (default: the same number in every pixel; where the noise is even, as in the
    /// sample's held-out views, both give the same error).
    #[arg(long)]
    pub progressive: bool,
    /// Also write a tone-mapped sRGB preview `frame%06d.png` beside each EXR (the
    /// 99th-percentile luminance of the frame mapped to white).
    #[arg(long)]
    pub preview: bool,
    /// Relight: a scene-edit file (JSON) placing virtual objects and lights into the
    /// estimated scene and scaling its own emitters; format in the docs of
    /// `matfusion::render::edit` and in docs/evaluation.md ("Relighting").
    #[arg(long)]
    pub edit: Option<PathBuf>,
}

/// Arguments of `matfusion evaluate`.
#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// The sequence folder (any supported layout).
    pub seq: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Mesh with per-face object ids (default: SEQ/mesh.ply).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Leave every K-th frame out and evaluate on those (default: SEQ/holdout/).
    #[arg(long)]
    pub holdout_every: Option<usize>,
    /// Samples per pixel of the renders.
    #[arg(long, default_value_t = 256)]
    pub spp: u32,
    /// Path vertices at most in the renders.
    #[arg(long, default_value_t = DEFAULT_MAX_DEPTH)]
    pub max_depth: u32,
    /// Seed of the estimate and of the renders.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Use only the first N frames of the sequence (and of SEQ/holdout/).
    #[arg(long)]
    pub frames: Option<usize>,
}

/// Arguments of `matfusion eval`.
#[derive(Clone, Debug, clap::Args)]
pub struct EvalArgs {
    /// Folder of reference HDR frames `frame%06d.exr` (for example a sequence's
    /// `holdout/results/` or `results/`).
    #[arg(long, value_name = "IMGDIR")]
    pub reference: PathBuf,
    /// Folder of test frames with the reference's file names; repeat for several sets. The
    /// first is "ours" (the estimate with the non-diffuse lobe), the second the baseline
    /// (diffuse only): comparisons are the first against the second.
    #[arg(long = "test", value_name = "IMGDIR", required = true)]
    pub tests: Vec<PathBuf>,
    /// Report folder: report.json, maps/, plots/, strips/.
    #[arg(long, value_name = "REPORT_DIR")]
    pub out: PathBuf,
    /// Names of the test sets, in the order of --test (default: the folder's name, or its
    /// parent's when the folder is called `results`).
    #[arg(long = "name", value_name = "NAME")]
    pub names: Vec<String>,
    /// Pixels per degree of visual angle for FLIP (default: the reference
    /// implementation's 67.02, a 3840-pixel 0.7 m monitor at 0.7 m).
    #[arg(long, value_name = "F", default_value_t = DEFAULT_PIXELS_PER_DEGREE)]
    pub ppd: f64,
    /// How many frames of largest improvement and deterioration report.json lists per metric.
    #[arg(long, value_name = "K", default_value_t = 3)]
    pub top: usize,
}

impl From<BudgetArg> for matfusion::pipeline::Budget {
    fn from(b: BudgetArg) -> Self {
        match b {
            BudgetArg::Full => matfusion::pipeline::Budget::Full,
            BudgetArg::Realtime => matfusion::pipeline::Budget::Realtime,
            BudgetArg::Thorough => matfusion::pipeline::Budget::Thorough,
        }
    }
}

impl From<FormatArg> for matfusion::live::SendFormat {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Auto => matfusion::live::SendFormat::Auto,
            FormatArg::F16 => matfusion::live::SendFormat::F16,
            FormatArg::F32 => matfusion::live::SendFormat::F32,
            FormatArg::Srgb8 => matfusion::live::SendFormat::Srgb8,
        }
    }
}
