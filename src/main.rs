//! The `matfusion` command line: the edge of the program, where errors become messages.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use matfusion::io::image::{write_exr, ExrCompression, ExrPrecision};
use matfusion::pipeline::{load_mesh, Budget, Replay, ReplayOptions};
use matfusion::raycast::RayCaster;
use matfusion::render::{PathTracer, RenderSettings, ShadedScene};
use matfusion::scene::Scene;
use matfusion::synth::{scene_materials, synthesize, SynthOptions};

/// matfusion estimates surface materials (diffuse albedo per surface element and a
/// simplified Disney BRDF per object) from the HDR frames and camera poses of a room
/// capture, and renders scenes with them.
///
/// Conventions: radiance is linear RGB; poses are camera-to-world with OpenCV axes
/// (x right, y down, z forward); roughness is perceptual (GGX alpha = roughness^2).
#[derive(Parser)]
#[command(name = "matfusion", version, about, long_about)]
struct Cli {
    /// Worker threads for data-parallel work (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene description (JSON) into a ground-truth HDR sequence: frames, poses,
    /// depth, the mesh with object ids, the true materials and the held-out views.
    Synth {
        /// The scene file (see `src/scene.rs` or README for the format).
        scene: PathBuf,
        /// Output sequence folder.
        #[arg(long)]
        out: PathBuf,
        /// Samples per pixel (default: the scene's `render.spp`).
        #[arg(long)]
        spp: Option<u32>,
        /// Render only the first N trajectory frames.
        #[arg(long)]
        frames: Option<usize>,
    },
    /// Path trace one camera of a scene description into a float EXR (linear radiance).
    RenderScene {
        /// The scene file.
        scene: PathBuf,
        /// Camera index: trajectory frames first, then held-out views.
        #[arg(long, default_value_t = 0)]
        camera: usize,
        /// Samples per pixel.
        #[arg(long, default_value_t = 64)]
        spp: u32,
        /// Seed of the random streams.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Maximum path depth (1 = emitters only, 2 = direct light; default: the scene's).
        #[arg(long)]
        max_depth: Option<u32>,
        /// Output EXR file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Export a scene description as one PLY per object plus a JSON of materials and
    /// cameras (what the Mitsuba cross-check reads).
    ExportScene {
        /// The scene file.
        scene: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Export a published estimate (a replay's or live run's output folder: its
    /// `materials.json` and `albedo.ply`) for other renderers: `materials.glb`, glTF 2.0 with
    /// the per-vertex albedo as COLOR_0 and one material per object (metallic 0, roughness,
    /// KHR_materials_specular / _ior so that F0 = 0.08 specular, emitters with
    /// KHR_materials_emissive_strength), and `mitsuba/`, a Mitsuba 3 scene (`scene.xml`,
    /// one PLY per object with the albedo as the `vertex_color` attribute, `diffuse` or
    /// `principled` BSDFs, area emitters, the last frame's camera as the default sensor).
    /// Every published snapshot writes both too.
    Export {
        /// The output folder of a run.
        dir: PathBuf,
        /// Where to write (default: DIR).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Replay a sequence through the estimation pipeline and publish the materials:
    /// `materials.json`, `albedo.ply` (per-vertex albedo), `materials.glb`, `mitsuba/` and `metrics.json`
    /// in OUT.
    /// Bad frames (missing or corrupt files, bad poses, wrong sizes) are skipped and counted.
    Replay {
        /// The sequence folder (any supported layout).
        seq: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Mesh with per-face object ids (default: SEQ/mesh.ply).
        #[arg(long)]
        mesh: Option<PathBuf>,
        /// Release frames at their capture times and drop those the pipeline cannot take.
        #[arg(long)]
        realtime: bool,
        /// Per-frame work budgets: `full` (every pixel of small frames, rays for a converged
        /// estimate) or `realtime` (what keeps 1200x680 at 30 fps on 2 cores: 3000 pixels in
        /// three bands of rows, so that only the EXR blocks holding them are decoded).
        /// Default: `realtime` with --realtime, else `full`.
        #[arg(long, value_enum)]
        budget: Option<BudgetArg>,
        /// Pixels observed per frame at most (overrides the budget's).
        #[arg(long)]
        pixel_budget: Option<usize>,
        /// Seed of the estimate's random streams.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Leave every K-th frame out of estimation (frames K-1, 2K-1, ...).
        #[arg(long)]
        holdout_every: Option<usize>,
        /// Publish a snapshot every N integrated frames (0: only at the end). Default: the
        /// budget's (10 for `full`, 30 for `realtime`).
        #[arg(long)]
        publish_every: Option<usize>,
        /// Replay only the first N frames.
        #[arg(long)]
        frames: Option<usize>,
        /// JSON map of object names, {"<id>": "<name>", ...}, reported in materials.json.
        #[arg(long)]
        names: Option<PathBuf>,
        /// Live view in Rerun: save it to TARGET when it ends in `.rrd`, otherwise stream
        /// it to the viewer at the gRPC URL TARGET (`rerun+http://127.0.0.1:9876/proxy` is
        /// where `rerun` listens). Shows frames, camera path, the mesh coloured by albedo
        /// and by coverage (red unobserved, amber uncertain, green confident), each
        /// object's roughness and specular with their uncertainty, per-frame latency.
        /// Needs a build with `--features rerun`.
        #[arg(long, value_name = "TARGET")]
        rerun: Option<String>,
    },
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
    Eval(matfusion::evaluate::EvalArgs),
    /// The source paper's evaluation protocol in one command: replay SEQ with the target
    /// frames left out (every K-th with --holdout-every, or the held-out views in
    /// SEQ/holdout/ that `matfusion synth` writes), render the targets with the estimate
    /// and with its diffuse-only reconstruction (the baseline), and `eval` both against the
    /// captured targets. OUT gets estimate/, targets/, ours/, baseline/ and report/.
    Evaluate(EvaluateArgs),
    /// Describe a sequence folder (any supported layout): frames, intrinsics, poses.
    Inspect {
        /// The sequence folder.
        seq: PathBuf,
    },
}

/// Prints, per panel of a sweep, whether the default is on the Pareto front and the knee.
fn print_default_position(rows: &[matfusion::bench::SweepRow]) {
    println!(
        "where the default sits (Pareto front of each panel; its knee by the chord rule, and where \
         doubling the cost stops buying {:.0} % lower error):",
        100.0 * matfusion::bench::RETURNS_GAIN
    );
    for (panel, on, knee, returns) in matfusion::bench::default_position(rows) {
        println!(
            "  {panel}: default {} the front; knee: {knee} (chord), {returns} (returns)",
            if on { "on" } else { "OFF" }
        );
    }
}

/// `matfusion bench` sub-commands.
#[derive(Subcommand)]
enum BenchCommand {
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
        knobs: Vec<String>,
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
struct LiveArgs {
    /// Address to listen on (loopback by default; 0.0.0.0:PORT for every interface).
    #[arg(long, default_value = "127.0.0.1:7878")]
    listen: String,
    /// The reconstructed mesh with per-face object ids (PLY).
    #[arg(long)]
    mesh: PathBuf,
    /// Output folder: materials.json, albedo.ply and, at the end, metrics.json.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the estimate's random streams.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Per-frame work budgets (see `replay --help`). Default `realtime`.
    #[arg(long, value_enum, default_value = "realtime")]
    budget: BudgetArg,
    /// Pixels observed per frame at most (overrides the budget's).
    #[arg(long)]
    pixel_budget: Option<usize>,
    /// Publish a snapshot every N integrated frames (and after every stream). Default: the
    /// budget's.
    #[arg(long)]
    publish_every: Option<usize>,
    /// Offline semantics: every snapshot solved in order and diffuse verdicts applied at
    /// fixed points, so that frames sent losslessly (`send` without --realtime) give the
    /// materials of `replay` with the same seed and budget, bit for bit. Without it (live
    /// capture) snapshots are solved on a low-priority thread and the newest state wins.
    #[arg(long)]
    deterministic: bool,
    /// Exit after this many producers' streams have ended (default: run until a signal).
    #[arg(long)]
    max_streams: Option<u64>,
    /// Disconnect a producer silent for this many seconds.
    #[arg(long, default_value_t = 30.0)]
    idle_timeout: f64,
    /// Largest frame accepted, in pixels (width x height).
    #[arg(long, default_value_t = 4096 * 4096)]
    max_pixels: u64,
    /// JSON map of object names, {"<id>": "<name>", ...}, reported in materials.json.
    #[arg(long)]
    names: Option<PathBuf>,
}

/// Arguments of `matfusion send`.
#[derive(clap::Args)]
struct SendArgs {
    /// The sequence folder (any supported layout).
    seq: PathBuf,
    /// The live server's address.
    #[arg(long, default_value = "127.0.0.1:7878")]
    to: String,
    /// Release frames at their capture times, as a live stream.
    #[arg(long)]
    realtime: bool,
    /// Pixel format on the wire: `auto` sends half floats when they hold the frame exactly,
    /// else single floats.
    #[arg(long, value_enum, default_value = "auto")]
    format: FormatArg,
    /// Send only the first N frames.
    #[arg(long)]
    frames: Option<usize>,
    /// Decode every frame before streaming, so that file decoding does not limit the rate
    /// (for throughput measurements).
    #[arg(long)]
    preload: bool,
}

/// `send --format` values.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum FormatArg {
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
enum BudgetArg {
    /// Converged estimates of recorded sequences.
    Full,
    /// Real time at 1200x680, 30 fps, 2 cores.
    Realtime,
    /// `full`, with every observation offered to the BRDF fits and twice their reservoir:
    /// for short recordings of glossy objects (2-4x the replay time of `full`).
    Thorough,
}

fn progress_bar(len: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("setting up threads")?;
    }
    match cli.command {
        Command::Synth {
            scene,
            out,
            spp,
            frames,
        } => cmd_synth(&scene, &out, spp, frames),
        Command::RenderScene {
            scene,
            camera,
            spp,
            seed,
            max_depth,
            out,
        } => cmd_render_scene(&scene, camera, spp, seed, max_depth, &out),
        Command::ExportScene { scene, out } => cmd_export_scene(&scene, &out),
        Command::Export { dir, out } => cmd_export(&dir, out.as_deref()),
        Command::Render(args) => cmd_render(&args),
        Command::Replay {
            seq,
            out,
            mesh,
            realtime,
            budget,
            pixel_budget,
            seed,
            holdout_every,
            publish_every,
            frames,
            names,
            rerun,
        } => {
            let budget = match budget.unwrap_or(if realtime { BudgetArg::Realtime } else { BudgetArg::Full }) {
                BudgetArg::Full => Budget::Full,
                BudgetArg::Realtime => Budget::Realtime,
                BudgetArg::Thorough => Budget::Thorough,
            };
            let mut opts = ReplayOptions {
                realtime,
                seed,
                holdout_every,
                max_frames: frames,
                threads: cli.threads,
                ..Default::default()
            }
            .with_budget(budget);
            if let Some(p) = pixel_budget {
                opts.observe.pixel_budget = p;
            }
            if let Some(n) = publish_every {
                opts.publish_every = n;
            }
            cmd_replay(&seq, &out, mesh.as_deref(), names.as_deref(), opts, rerun.as_deref())
        }
        Command::Inspect { seq } => cmd_inspect(&seq),
        Command::Live(args) => cmd_live(&args, cli.threads),
        Command::Bench(b) => cmd_bench(b, cli.threads),
        Command::Send(args) => cmd_send(&args),
        Command::Eval(args) => matfusion::evaluate::run(&args).map(drop).context("eval"),
        Command::Evaluate(args) => cmd_evaluate(&args, cli.threads),
    }
}

fn cmd_synth(scene_path: &Path, out: &Path, spp: Option<u32>, frames: Option<usize>) -> Result<()> {
    let scene = Scene::load(scene_path)?;
    let n = frames.unwrap_or(usize::MAX).min(scene.trajectory.len()) + scene.holdout.len();
    let pb = progress_bar(n as u64, "synth");
    let start = Instant::now();
    let mut done = 0u64;
    let report = synthesize(
        &scene,
        out,
        &SynthOptions {
            spp,
            max_frames: frames,
        },
        &mut |_, _| {
            done += 1;
            pb.set_position(done);
        },
    )?;
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let rays = report.stats.closest_rays + report.stats.shadow_rays;
    println!(
        "synth {}: {} frames + {} held-out views into {} in {:.1} s ({:.2} M rays/s)",
        scene.name,
        report.frames,
        report.holdout_frames,
        out.display(),
        secs,
        rays as f64 / secs / 1e6
    );
    Ok(())
}

fn cmd_render_scene(
    scene_path: &Path,
    camera: usize,
    spp: u32,
    seed: u64,
    max_depth: Option<u32>,
    out: &Path,
) -> Result<()> {
    let scene = Scene::load(scene_path)?;
    let cams: Vec<_> = scene.trajectory.iter().chain(scene.holdout.iter()).collect();
    let Some(cam) = cams.get(camera) else {
        bail!(
            "camera {camera} does not exist: {} has {} cameras",
            scene_path.display(),
            cams.len()
        );
    };
    let caster = RayCaster::new(&scene.mesh);
    let shaded = ShadedScene::new(&scene.mesh, &caster, scene_materials(&scene));
    let settings = RenderSettings {
        spp,
        max_depth: max_depth.unwrap_or(scene.render.max_depth),
        rr_depth: 5,
        seed,
    };
    let start = Instant::now();
    let (img, stats) = PathTracer::new(&shaded, settings).render(cam);
    let secs = start.elapsed().as_secs_f64();
    write_exr(out, &img, ExrPrecision::Float, ExrCompression::ZIP16)?;
    let rays = stats.closest_rays + stats.shadow_rays;
    println!(
        "rendered camera {camera} at {spp} spp in {secs:.2} s: {rays} rays ({:.2} M rays/s) -> {}",
        rays as f64 / secs / 1e6,
        out.display()
    );
    Ok(())
}

/// Arguments of `matfusion render`.
#[derive(clap::Args)]
struct RenderArgs {
    /// The sequence folder: its mesh, intrinsics and (without --poses) its poses.
    seq: PathBuf,
    /// The run's output folder (holding materials.json and albedo.ply).
    #[arg(long)]
    materials: PathBuf,
    /// A traj.txt to render instead of the sequence's own poses (one row-major
    /// camera-to-world 4x4 per line, OpenCV axes; frame k is line k).
    #[arg(long)]
    poses: Option<PathBuf>,
    /// A cam_params.json with the intrinsics (default: the sequence's).
    #[arg(long)]
    cam: Option<PathBuf>,
    /// Mesh with per-face object ids (default: SEQ/mesh.ply).
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// Output folder for the frames.
    #[arg(long)]
    out: PathBuf,
    /// Paths per pixel (on average with --progressive).
    #[arg(long, default_value_t = 64)]
    spp: u32,
    /// Render the diffuse reconstruction of the same run instead (the source paper's
    /// baseline): no specular lobe, each object's albedo as a diffuse-only estimate
    /// reports it (`apparent_albedo`).
    #[arg(long)]
    diffuse_only: bool,
    /// Path vertices at most (1: emitters only, 2: direct light, ...). A closed room
    /// with bright walls loses about 3 % of its light at 6 (the sample's held-out view).
    #[arg(long, default_value_t = 16)]
    max_depth: u32,
    /// Seed of the renderer's random streams.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Render only the frames `replay --holdout-every K` left out (frames K-1, 2K-1, ...).
    #[arg(long)]
    holdout_every: Option<usize>,
    /// Render only the first N poses (after --holdout-every).
    #[arg(long)]
    frames: Option<usize>,
    /// Progressive: a quarter of the paths first, the rest where the relative noise is
    /// largest (default: the same number in every pixel). On the sample's held-out
    /// views at 64 paths it matched uniform sampling (HDR-FLIP 0.0556 vs 0.0551 against
    /// a 1024-path reference, L2 4.60e-4 vs 4.55e-4): their noise is even.
    #[arg(long)]
    progressive: bool,
    /// Also write a tone-mapped sRGB preview `frame%06d.png` beside each EXR (the
    /// 99th-percentile luminance of the frame mapped to white).
    #[arg(long)]
    preview: bool,
    /// Relight: a scene-edit file (JSON) placing virtual objects and lights into the
    /// estimated scene and scaling its own emitters; format in the docs of
    /// `matfusion::render::edit` and in the README.
    #[arg(long)]
    edit: Option<PathBuf>,
}

fn cmd_render(a: &RenderArgs) -> Result<()> {
    use matfusion::io::sequence::{open_sequence, read_intrinsics, read_trajectory};
    use matfusion::render::estimated::{EstimatedMaterials, Reconstruction};

    let mesh_path = a.mesh.clone().unwrap_or_else(|| a.seq.join("mesh.ply"));
    let (mut mesh, _) = load_mesh(&mesh_path)?;
    let published = matfusion::publish::read_published(&a.materials, &mesh)?;
    let which = if a.diffuse_only {
        Reconstruction::DiffuseOnly
    } else {
        Reconstruction::Full
    };
    let mut est = EstimatedMaterials::new(&mesh, &published.objects, &published.vertex_albedo, which)
        .map_err(|e| anyhow::anyhow!("{} against {}: {e}", a.materials.display(), mesh_path.display()))?;
    if let Some(edit_path) = &a.edit {
        let text = std::fs::read_to_string(edit_path).with_context(|| format!("reading {}", edit_path.display()))?;
        let edit: matfusion::render::edit::SceneEdit =
            serde_json::from_str(&text).with_context(|| format!("{}: not a scene-edit file", edit_path.display()))?;
        let base = edit_path.parent().unwrap_or(Path::new("."));
        let meshes = edit
            .mesh_paths()
            .iter()
            .map(|p| load_mesh(&base.join(p)).map(|(m, _)| m))
            .collect::<matfusion::Result<Vec<_>>>()?;
        let first = mesh.object_ids().last().copied().unwrap_or(0) + 1;
        let parts = edit
            .parts(first, &meshes)
            .map_err(|e| anyhow::anyhow!("{}: {e}", edit_path.display()))?;
        println!(
            "edit {}: {} virtual objects and lights (ids from {first}), estimated emitters x {}",
            edit_path.display(),
            parts.parts.len(),
            parts.emitter_scale
        );
        est.apply_edit(&mut mesh, parts);
    }

    // The poses: (frame number, pose), from --poses or the sequence.
    let (intrinsics, mut poses) = match &a.poses {
        Some(p) => {
            let cam = a.cam.clone().unwrap_or_else(|| a.seq.join("cam_params.json"));
            let k = read_intrinsics(&cam)?;
            let poses: Vec<_> = read_trajectory(p)?
                .into_iter()
                .enumerate()
                .map(|(i, p)| (i as u64, p))
                .collect();
            (k, poses)
        }
        None => {
            let seq = open_sequence(&a.seq)?;
            let k = match &a.cam {
                Some(c) => read_intrinsics(c)?,
                None => seq.intrinsics(),
            };
            let mut v = Vec::new();
            for i in 0..seq.len() {
                let Some(info) = seq.frame_info(i) else { break };
                match &info.pose {
                    Ok(p) => v.push((info.source_index, *p)),
                    Err(e) => log::warn!("frame {}: no pose ({e}); not rendered", info.source_index),
                }
            }
            (k, v)
        }
    };
    if a.holdout_every.is_some_and(|k| k > 0) {
        poses = poses
            .into_iter()
            .enumerate()
            .filter(|(i, _)| matfusion::pipeline::is_held_out(*i, a.holdout_every))
            .map(|(_, p)| p)
            .collect();
    }
    if let Some(n) = a.frames {
        poses.truncate(n);
    }
    if poses.is_empty() {
        bail!("no poses to render");
    }
    render_views(
        &mesh,
        &est,
        intrinsics,
        &poses,
        &a.out,
        &ViewSettings {
            spp: a.spp,
            max_depth: a.max_depth,
            seed: a.seed,
            preview: a.preview,
            progressive: a.progressive,
        },
        if a.diffuse_only { "diffuse-only" } else { "estimated" },
    )
}

/// How [`render_views`] renders.
#[derive(Clone, Copy)]
struct ViewSettings {
    /// Paths per pixel (on average when progressive).
    spp: u32,
    max_depth: u32,
    seed: u64,
    /// PNG previews beside the EXRs.
    preview: bool,
    /// More paths where the relative noise is (else every pixel the same number).
    progressive: bool,
}

/// Path traces `poses` (frame number, pose) through `mesh` with `est`, one linear EXR per
/// pose named `frame%06d.exr` after its frame number; each frame its own random stream
/// (seeded by the frame number), so a frame renders the same alone or in a batch.
fn render_views(
    mesh: &matfusion::mesh::Mesh,
    est: &matfusion::render::estimated::EstimatedMaterials,
    intrinsics: matfusion::camera::Intrinsics,
    poses: &[(u64, matfusion::camera::Pose)],
    out: &Path,
    v: &ViewSettings,
    what: &str,
) -> Result<()> {
    let ViewSettings {
        spp,
        max_depth,
        seed,
        preview,
        progressive,
    } = *v;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let caster = RayCaster::new(mesh);
    let shaded = ShadedScene::new(mesh, &caster, |id| est.material(id)).with_vertex_albedo(&est.vertex_albedo);
    let pb = progress_bar(poses.len() as u64, "render");
    let start = Instant::now();
    for (n, (frame, pose)) in poses.iter().enumerate() {
        let camera = matfusion::camera::Camera {
            pose: *pose,
            intrinsics,
        };
        let tracer = PathTracer::new(&shaded, RenderSettings::for_view(spp, max_depth, seed, *frame));
        let img = if progressive {
            tracer.render_progressive(&camera).0
        } else {
            tracer.render(&camera).0
        };
        let path = out.join(format!("frame{frame:06}.exr"));
        write_exr(&path, &img, ExrPrecision::Float, ExrCompression::ZIP16)?;
        if preview {
            use matfusion::eval::display::{display_scale, tone_map_srgb8};
            let rgb = tone_map_srgb8(&img, display_scale(&img));
            matfusion::io::image::write_rgb8_png(path.with_extension("png"), img.width, img.height, &rgb)?;
        }
        pb.set_position(n as u64 + 1);
    }
    pb.finish_and_clear();
    println!(
        "rendered {} {what} views at {spp} spp in {:.1} s -> {}",
        poses.len(),
        start.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

/// Arguments of `matfusion evaluate`.
#[derive(clap::Args)]
struct EvaluateArgs {
    /// The sequence folder (any supported layout).
    seq: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Mesh with per-face object ids (default: SEQ/mesh.ply).
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// Leave every K-th frame out and evaluate on those (default: SEQ/holdout/).
    #[arg(long)]
    holdout_every: Option<usize>,
    /// Samples per pixel of the renders.
    #[arg(long, default_value_t = 256)]
    spp: u32,
    /// Path vertices at most in the renders.
    #[arg(long, default_value_t = 16)]
    max_depth: u32,
    /// Seed of the estimate and of the renders.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Use only the first N frames of the sequence (and of SEQ/holdout/).
    #[arg(long)]
    frames: Option<usize>,
}

/// The source paper's protocol end to end (module docs of `matfusion::evaluate`): replay
/// with targets left out, the targets rendered with the estimate and with its diffuse-only
/// reconstruction, both evaluated against the captured targets.
fn cmd_evaluate(a: &EvaluateArgs, threads: Option<usize>) -> Result<()> {
    use matfusion::io::sequence::open_sequence;
    use matfusion::render::estimated::{EstimatedMaterials, Reconstruction};

    let mesh_path = a.mesh.clone().unwrap_or_else(|| a.seq.join("mesh.ply"));
    let estimate = a.out.join("estimate");
    let targets_dir = a.out.join("targets");
    // The targets: every K-th frame of the sequence (left out of the replay), or the
    // sequence's own held-out views (SEQ/holdout, as `matfusion synth` writes them).
    let (target_seq, holdout_every) = match a.holdout_every.filter(|&k| k > 0) {
        Some(k) => (a.seq.clone(), Some(k)),
        None if a.seq.join("holdout").is_dir() => (a.seq.join("holdout"), None),
        None => bail!(
            "{} has no holdout/ folder of held-out views: give --holdout-every K",
            a.seq.display()
        ),
    };
    println!("== 1/4 replay {} (targets left out)", a.seq.display());
    let opts = ReplayOptions {
        seed: a.seed,
        holdout_every,
        max_frames: a.frames,
        threads,
        ..Default::default()
    };
    cmd_replay(&a.seq, &estimate, a.mesh.as_deref(), None, opts, None)?;

    println!("== 2/4 targets from {}", target_seq.display());
    let seq = open_sequence(&target_seq)?;
    std::fs::create_dir_all(&targets_dir).with_context(|| format!("creating {}", targets_dir.display()))?;
    let n = a.frames.map_or(seq.len(), |m| m.min(seq.len()));
    let mut poses = Vec::new();
    for i in 0..n {
        if holdout_every.is_some() && !matfusion::pipeline::is_held_out(i, holdout_every) {
            continue;
        }
        // Decoded through the sequence reader (linear radiance whatever the layout), written
        // as the EXR frames eval reads.
        let number = seq.frame_info(i).map_or(i as u64, |f| f.source_index);
        match seq.read_frame(i) {
            Ok(f) => {
                let name = targets_dir.join(format!("frame{number:06}.exr"));
                write_exr(&name, &f.image, ExrPrecision::Float, ExrCompression::ZIP16)?;
                poses.push((number, f.pose));
            }
            Err(e) => log::warn!("target frame {i} skipped: {e}"),
        }
    }
    if poses.is_empty() {
        bail!("no target frame could be read from {}", target_seq.display());
    }

    println!(
        "== 3/4 render {} targets with the estimate and the diffuse-only baseline",
        poses.len()
    );
    let (mesh, _) = load_mesh(&mesh_path)?;
    let published = matfusion::publish::read_published(&estimate, &mesh)?;
    for (which, dir, what) in [
        (Reconstruction::Full, "ours", "estimated"),
        (Reconstruction::DiffuseOnly, "baseline", "diffuse-only"),
    ] {
        let est = EstimatedMaterials::new(&mesh, &published.objects, &published.vertex_albedo, which)
            .map_err(|e| anyhow::anyhow!("{}: {e}", estimate.display()))?;
        render_views(
            &mesh,
            &est,
            seq.intrinsics(),
            &poses,
            &a.out.join(dir),
            &ViewSettings {
                spp: a.spp,
                max_depth: a.max_depth,
                seed: a.seed,
                preview: false,
                progressive: false,
            },
            what,
        )?;
    }

    println!("== 4/4 eval");
    let args = matfusion::evaluate::EvalArgs {
        reference: targets_dir,
        tests: vec![a.out.join("ours"), a.out.join("baseline")],
        out: a.out.join("report"),
        names: vec!["ours".into(), "baseline".into()],
        ppd: matfusion::eval::DEFAULT_PIXELS_PER_DEGREE,
        top: 3,
    };
    matfusion::evaluate::run(&args).context("eval")?;
    Ok(())
}

fn cmd_export(dir: &Path, out: Option<&Path>) -> Result<()> {
    let ply = dir.join("albedo.ply");
    let mesh = matfusion::io::ply::read_ply(&ply)?;
    let published = matfusion::publish::read_published(dir, &mesh)?;
    if published.vertex_albedo.len() != mesh.positions.len() {
        bail!(
            "{}: {} albedo values for {} vertices",
            ply.display(),
            published.vertex_albedo.len(),
            mesh.positions.len()
        );
    }
    let out = out.unwrap_or(dir);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join("materials.glb");
    matfusion::io::gltf::write_glb(&path, &mesh, &published.vertex_albedo, &published.objects)?;
    let scene_dir = out.join("mitsuba");
    matfusion::io::mitsuba::write_scene(
        &scene_dir,
        &mesh,
        &published.vertex_albedo,
        &published.objects,
        published.view.as_ref(),
    )?;
    println!(
        "wrote {} and {} ({} objects, {} triangles, snapshot {})",
        path.display(),
        scene_dir.join(matfusion::io::mitsuba::SCENE_FILE).display(),
        published.objects.len(),
        mesh.num_triangles(),
        published.version
    );
    Ok(())
}

fn cmd_export_scene(scene_path: &Path, out: &Path) -> Result<()> {
    let scene = Scene::load(scene_path)?;
    let objdir = out.join("objects");
    std::fs::create_dir_all(&objdir).with_context(|| format!("creating {}", objdir.display()))?;
    let mut objects = Vec::new();
    for m in &scene.materials {
        let tris: Vec<usize> = (0..scene.mesh.num_triangles())
            .filter(|&t| scene.mesh.face_object[t] == m.id)
            .collect();
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for &t in &tris {
            let b = positions.len() as u32;
            positions.extend_from_slice(&scene.mesh.corners(t));
            triangles.push([b, b + 1, b + 2]);
        }
        let n = triangles.len();
        let part = matfusion::mesh::Mesh::new(positions, None, triangles, Some(vec![m.id; n]))
            .map_err(|e| anyhow::anyhow!("object {}: {e}", m.id))?;
        let rel = format!("objects/obj_{}.ply", m.id);
        matfusion::io::ply::write_ply(&out.join(&rel), &part, &[], false)?;
        objects.push(serde_json::json!({
            "id": m.id, "name": m.name, "ply": rel,
            "albedo": m.brdf.albedo.to_array(), "roughness": m.brdf.roughness, "specular": m.brdf.specular,
            "emission": if m.is_emitter() { Some(m.emission.to_array()) } else { None },
        }));
    }
    let cams: Vec<_> = scene
        .trajectory
        .iter()
        .enumerate()
        .map(|(i, c)| (format!("traj_{i:06}"), c))
        .chain(
            scene
                .holdout
                .iter()
                .enumerate()
                .map(|(i, c)| (format!("holdout_{i:06}"), c)),
        )
        .map(|(name, c)| {
            let k = c.intrinsics;
            serde_json::json!({"name": name, "c2w": c.pose.to_row_major(), "width": k.width, "height": k.height,
                "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy})
        })
        .collect();
    let doc = serde_json::json!({"name": scene.name, "max_depth": scene.render.max_depth, "objects": objects, "cameras": cams});
    let path = out.join("scene.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "exported {} objects and {} cameras to {}",
        scene.materials.len(),
        doc["cameras"].as_array().map_or(0, |a| a.len()),
        out.display()
    );
    Ok(())
}

fn read_names(path: &Path) -> Result<BTreeMap<u32, String>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let raw: BTreeMap<String, String> = serde_json::from_str(&text)
        .with_context(|| format!("{}: expected {{\"<id>\": \"<name>\"}}", path.display()))?;
    raw.into_iter()
        .map(|(k, v)| {
            let id = k
                .parse::<u32>()
                .with_context(|| format!("{}: key {k:?} is not an object id", path.display()))?;
            Ok((id, v))
        })
        .collect()
}

fn cmd_replay(
    seq_path: &Path,
    out: &Path,
    mesh: Option<&Path>,
    names: Option<&Path>,
    mut opts: ReplayOptions,
    rerun: Option<&str>,
) -> Result<()> {
    #[cfg(not(feature = "rerun"))]
    if let Some(t) = rerun {
        bail!("--rerun {t}: this matfusion was built without the Rerun live view (build it with `cargo build --release --features rerun`)");
    }
    let reader = matfusion::io::sequence::open_sequence(seq_path)?;
    let mesh_path = mesh.map_or_else(|| seq_path.join("mesh.ply"), Path::to_path_buf);
    let (mesh, warning) = load_mesh(&mesh_path)?;
    if let Some(w) = warning {
        log::warn!("{w}");
    }
    if let Some(n) = names {
        opts.names = Some(read_names(n)?);
    }
    let total = opts.max_frames.map_or(reader.len(), |m| m.min(reader.len())) as u64;
    let pb = progress_bar(total, "replay");
    let mut replay = Replay::new(reader, mesh, out, opts);
    let progress = replay.progress();
    #[cfg(feature = "rerun")]
    let view = match rerun {
        Some(t) => Some((
            matfusion::liveview::RerunView::open(t, Default::default())?,
            replay.progress(),
            replay.subscribe(),
            matfusion::io::sequence::open_sequence(seq_path)?,
        )),
        None => None,
    };
    #[cfg(not(feature = "rerun"))]
    let _ = rerun;
    let report = std::thread::scope(|s| {
        let run = s.spawn(move || replay.run());
        #[cfg(feature = "rerun")]
        let logger = view.map(|v| s.spawn(move || log_to_rerun(v)));
        for p in progress {
            pb.set_position(p.frames_seen);
            pb.set_message(format!("{} used", p.frames_used));
        }
        #[cfg(feature = "rerun")]
        if let Some(l) = logger {
            let _ = l.join();
        }
        run.join()
    });
    pb.finish_and_clear();
    let report = match report {
        Ok(r) => r?,
        Err(_) => bail!("the replay panicked"),
    };
    print_summary(&format!("replay {} -> {}", seq_path.display(), out.display()), &report);
    Ok(())
}

/// The Rerun logger of a replay: frames (with an image every few, read again from the
/// sequence on this thread) and snapshots, until the run closes both channels.
#[cfg(feature = "rerun")]
fn log_to_rerun(
    (mut view, progress, snapshots, reader): (
        matfusion::liveview::RerunView,
        crossbeam_channel::Receiver<matfusion::pipeline::Progress>,
        crossbeam_channel::Receiver<std::sync::Arc<matfusion::publish::MaterialSnapshot>>,
        Box<dyn matfusion::io::sequence::SequenceReader>,
    ),
) {
    let (mut progress_open, mut snapshots_open) = (true, true);
    let (no_progress, no_snapshots) = (crossbeam_channel::never(), crossbeam_channel::never());
    while progress_open || snapshots_open {
        crossbeam_channel::select! {
            recv(if progress_open { &progress } else { &no_progress }) -> p => match p {
                Ok(p) => {
                    view.frame(&p);
                    if view.wants_image(p.frames_used) {
                        if let Ok(f) = reader.read_frame(p.view.frame as usize) {
                            view.image(p.view.frame, &f.image);
                        }
                    }
                }
                Err(_) => progress_open = false,
            },
            recv(if snapshots_open { &snapshots } else { &no_snapshots }) -> s => match s {
                Ok(s) => view.snapshot(&s),
                Err(_) => snapshots_open = false,
            },
        }
    }
    if let Err(e) = view.flush() {
        log::warn!("{e}");
    }
}

/// The one-screen summary of a run (replay or live).
fn print_summary(title: &str, report: &matfusion::pipeline::ReplayReport) {
    let m = &report.metrics;
    let f = &m.frames;
    let reasons: Vec<String> = f
        .skipped_by_reason
        .iter()
        .map(|(r, n)| {
            format!(
                "{n} {}",
                serde_json::to_value(r)
                    .ok()
                    .and_then(|v| v.as_str().map(String::from))
                    .unwrap_or_default()
            )
        })
        .collect();
    println!(
        "{title}: {} frames in, {} used, {} skipped{}, {} dropped",
        f.frames_in,
        f.used,
        f.skipped,
        if reasons.is_empty() {
            String::new()
        } else {
            format!(" ({})", reasons.join(", "))
        },
        f.dropped
    );
    println!(
        "{:>4} {:<14} {:>20} {:>6} {:>6} {:>5} {:>8} {:>9}",
        "id", "name", "albedo", "rough", "spec", "emit", "conf", "obs"
    );
    for o in &report.snapshot.objects {
        let albedo = match (o.albedo, o.emission) {
            (_, Some(e)) => format!("L {:.2} {:.2} {:.2}", e[0], e[1], e[2]),
            (Some(a), _) => format!("{:.3} {:.3} {:.3}", a[0], a[1], a[2]),
            _ => "-".into(),
        };
        println!(
            "{:>4} {:<14} {:>20} {:>6.3} {:>6.3} {:>5} {:>8.2} {:>9}",
            o.id,
            o.name.as_deref().unwrap_or("-"),
            albedo,
            o.roughness,
            o.specular,
            if o.emitter { "yes" } else { "" },
            o.uncertainty.albedo_confidence,
            o.observations
        );
    }
    let l = &m.latency_ms;
    println!(
        "latency p50 {:.1} ms p99 {:.1} ms (decode p50 {:.1} ms, associate {:.1} ms, accumulate {:.1} ms, snapshot {:.1} ms); \
         {} snapshots; {:.2} M rays; wall {:.2} s ({:.1} frames/s, {} threads)",
        l.overall.p50,
        l.overall.p99,
        l.decode.p50,
        l.associate.p50,
        l.accumulate.p50,
        l.snapshot.p50,
        m.snapshots,
        m.rays.total as f64 / 1e6,
        m.wall_time_s,
        m.frames_per_second,
        m.threads
    );
    println!(
        "work skipped: {} redundant frames observed lightly; BRDF fits stopped (found diffuse) for objects {:?}; \
         {} flagged pixels cast no ray; {} snapshot states superseded",
        f.redundant,
        m.diffuse_objects_frozen.keys().collect::<Vec<_>>(),
        m.pixels.flagged,
        m.states_superseded
    );
    if let Some(g) = &m.ingest {
        println!(
            "live: {} connections, {} streams ({} refused, {} protocol errors, {} disconnects), {:.1} MB in; \
             arrival to published snapshot p50 {:.0} ms p99 {:.0} ms",
            g.connections,
            g.streams,
            g.refused_connections,
            g.protocol_errors,
            g.disconnects,
            g.bytes_in as f64 / 1e6,
            m.latency_ms.to_snapshot.p50,
            m.latency_ms.to_snapshot.p99
        );
    }
}

fn cmd_live(a: &LiveArgs, threads: Option<usize>) -> Result<()> {
    let budget = match a.budget {
        BudgetArg::Full => Budget::Full,
        BudgetArg::Realtime => Budget::Realtime,
        BudgetArg::Thorough => Budget::Thorough,
    };
    let mut opts = ReplayOptions {
        realtime: !a.deterministic,
        seed: a.seed,
        threads,
        ..Default::default()
    }
    .with_budget(budget);
    if let Some(p) = a.pixel_budget {
        opts.observe.pixel_budget = p;
    }
    if let Some(n) = a.publish_every {
        opts.publish_every = n;
    }
    if let Some(n) = &a.names {
        opts.names = Some(read_names(n)?);
    }
    if !(a.idle_timeout.is_finite() && a.idle_timeout > 0.0) {
        bail!("--idle-timeout must be a positive number of seconds");
    }
    let (mesh, warning) = load_mesh(&a.mesh)?;
    if let Some(w) = warning {
        log::warn!("{w}");
    }
    let live = matfusion::live::LiveOptions {
        limits: matfusion::io::wire::Limits {
            max_pixels: a.max_pixels,
        },
        idle_timeout: std::time::Duration::from_secs_f64(a.idle_timeout),
        max_streams: a.max_streams,
    };
    let server = matfusion::live::LiveServer::bind(&a.listen, live)?;
    let stop = server.shutdown_handle();
    let mut signals = signal_hook::iterator::Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
        .context("installing the SIGINT/SIGTERM handler")?;
    let signal_handle = signals.handle();
    let watcher = std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            eprintln!("matfusion live: signal {sig}: ending the stream and writing the final snapshot");
            stop.shutdown();
        }
    });
    eprintln!(
        "matfusion live: listening on {} (wire v{}), publishing into {}",
        server.local_addr(),
        matfusion::io::wire::VERSION,
        a.out.display()
    );
    let report = server.run(mesh, &a.out, opts, |_| {});
    signal_handle.close();
    let _ = watcher.join();
    let report = report?;
    print_summary(&format!("live {} -> {}", a.listen, a.out.display()), &report);
    Ok(())
}

fn cmd_bench(b: BenchCommand, threads: Option<usize>) -> Result<()> {
    match b {
        BenchCommand::Sweep {
            seq,
            from,
            out,
            seeds,
            spp,
            knobs,
        } => {
            if let Some(csv) = from {
                let rows = matfusion::bench::read_sweep_csv(&csv)?;
                matfusion::bench::plot_sweep(&out, &rows)?;
                print_default_position(&rows);
                println!("wrote {}", out.join("sweep.png").display());
                return Ok(());
            }
            for s in &seq {
                if !matfusion::bench::is_ground_truth(s) {
                    bail!(
                        "{}: not a ground-truth sequence (needs truth/materials.json and mesh.ply)",
                        s.display()
                    );
                }
            }
            let o = matfusion::bench::SweepOptions {
                sequences: seq,
                out: out.clone(),
                seeds,
                spp,
                max_depth: 16,
                threads,
                knobs,
            };
            println!(
                "{:<12} {:<26} {:>7} {:>9} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8}",
                "sequence",
                "setting",
                "wall s",
                "frame p50",
                "frame p99",
                "Mrays",
                "albedo",
                "rough",
                "spec",
                "HDR-FLIP"
            );
            let pb = progress_bar(0, "sweep");
            let rows = matfusion::bench::sweep(&o, &mut |done, total, r| {
                pb.set_length(total as u64);
                pb.set_position(done as u64);
                let line = format!(
                    "{:<12} {:<26} {:>7.2} {:>9.2} {:>9.2} {:>7.2} {:>8.4} {:>8.4} {:>8.4} {:>8.4}",
                    r.sequence,
                    r.setting,
                    r.wall_s,
                    r.frame_ms_p50,
                    r.frame_ms_p99,
                    r.mrays,
                    r.albedo_rel,
                    r.roughness,
                    r.specular,
                    r.hdr_flip
                );
                if pb.is_hidden() {
                    println!("{line}");
                } else {
                    pb.println(line);
                }
            })?;
            pb.finish_and_clear();
            print_default_position(&rows);
            println!(
                "wrote {} and {}",
                out.join("sweep.csv").display(),
                out.join("sweep.png").display()
            );
        }
        BenchCommand::Scale {
            seq,
            out,
            faces,
            frames,
            window,
        } => {
            let o = matfusion::bench::ScaleOptions {
                sequence: seq,
                out: out.clone(),
                faces,
                frames,
                window,
                threads,
            };
            let (_, runs) = matfusion::bench::scale(&o, &mut |r| {
                println!(
                    "{} faces ({} elements): {} frames in {:.1} s; latency p50 {:.2} ms p99 {:.2} ms \
                     (associate {:.2}, accumulate {:.2}); final snapshot {:.0} ms; RSS {:.0} -> {:.0} MB (peak {:.0})",
                    r.faces,
                    r.elements,
                    r.frames_used,
                    r.wall_s,
                    r.latency_p50_ms,
                    r.latency_p99_ms,
                    r.associate_p50_ms,
                    r.accumulate_p50_ms,
                    r.snapshot_ms,
                    r.rss_first_mb,
                    r.rss_last_mb,
                    r.peak_mb
                );
            })?;
            println!(
                "{} runs; wrote {}, scale_runs.json and scale.png",
                runs.len(),
                out.join("scale.csv").display()
            );
        }
    }
    Ok(())
}

fn cmd_send(a: &SendArgs) -> Result<()> {
    let reader = matfusion::io::sequence::open_sequence(&a.seq)?;
    let opts = matfusion::live::SendOptions {
        realtime: a.realtime,
        format: match a.format {
            FormatArg::Auto => matfusion::live::SendFormat::Auto,
            FormatArg::F16 => matfusion::live::SendFormat::F16,
            FormatArg::F32 => matfusion::live::SendFormat::F32,
            FormatArg::Srgb8 => matfusion::live::SendFormat::Srgb8,
        },
        max_frames: a.frames,
        preload: a.preload,
        name: format!("matfusion send {}", a.seq.display()),
    };
    let r = matfusion::live::send_sequence(reader.as_ref(), &a.to, &opts)?;
    println!(
        "send {} -> {}: {} frames sent ({} not sent), {} queued, {} dropped, {} rejected; \
         {:.1} MB in {:.2} s ({:.1} frames/s); server: {}",
        a.seq.display(),
        a.to,
        r.sent,
        r.not_sent,
        r.queued,
        r.dropped,
        r.rejected,
        r.bytes as f64 / 1e6,
        r.seconds,
        r.frames_per_second,
        r.server_summary
    );
    Ok(())
}

fn cmd_inspect(seq: &Path) -> Result<()> {
    let reader = matfusion::io::sequence::open_sequence(seq)?;
    let k = reader.intrinsics();
    println!("sequence {} ({:?} layout)", seq.display(), reader.layout());
    println!("  frames: {} at {:.2} fps", reader.len(), reader.fps());
    println!(
        "  intrinsics: {}x{} fx {:.3} fy {:.3} cx {:.3} cy {:.3}",
        k.width, k.height, k.fx, k.fy, k.cx, k.cy
    );
    let d = reader.diagnostics();
    println!(
        "  bad poses {}, dropped without pose {}, dropped invalid pose {}, without depth {}, unused files {}",
        d.bad_poses, d.dropped_without_pose, d.dropped_invalid_pose, d.without_depth, d.unused_frame_files
    );
    let (mut lo, mut hi) = (glam::Vec3::splat(f32::INFINITY), glam::Vec3::splat(f32::NEG_INFINITY));
    for i in 0..reader.len() {
        if let Some(Ok(p)) = reader.frame_info(i).map(|f| f.pose.as_ref()) {
            lo = lo.min(p.centre());
            hi = hi.max(p.centre());
        }
    }
    println!("  camera centres within {lo} .. {hi} m");
    let n = reader.len().min(3);
    for i in 0..n {
        let t = Instant::now();
        match reader.read_frame(i) {
            Ok(f) => println!(
                "  frame {i}: t = {:.3} s, mean radiance {:.4}, {} flagged pixels, depth {}, decoded in {:.1} ms",
                f.timestamp,
                f.image.mean(),
                f.image.flags.iter().filter(|&&x| x != 0).count(),
                if f.depth.is_some() { "yes" } else { "no" },
                t.elapsed().as_secs_f64() * 1e3
            ),
            Err(e) => println!("  frame {i}: {e}"),
        }
    }
    let mesh = seq.join("mesh.ply");
    if mesh.exists() {
        let m = matfusion::io::ply::read_ply(&mesh)?;
        println!(
            "  mesh: {} triangles, {} objects",
            m.num_triangles(),
            m.object_ids().len()
        );
    }
    Ok(())
}
