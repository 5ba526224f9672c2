//! `matfusion eval`: the evaluation protocol of the source paper, L2 and FLIP of test
//! renders against reference frames, with the estimate ("ours", the first test set)
//! compared against a diffuse-only baseline (the second test set).
//!
//! This is an edge module: it reads the frame folders, calls the numerical core
//! ([`crate::eval`]) and writes the report. It never computes a metric itself.
//!
//! # Inputs
//! Each folder holds HDR EXR frames named `frame%06d.exr` (the layout of `SEQ/results/`);
//! other files are ignored. Frames are matched by file name. A reference frame missing
//! from a test set is reported (by name, in `report.json` and the summary) and skipped for
//! that set; a test frame without a reference frame is reported and ignored. A test frame
//! whose size differs from its reference frame is an error naming both files; so is a file
//! that cannot be read. A pixel with a non-finite or negative channel in either image (a
//! saturated half float read as infinity) is masked: zero in both images before the
//! metrics, counted per row as `masked_pixels`.
//!
//! # Metrics (per frame and test set)
//! - **L2**: the mean over pixels of the squared error of linear radiance, where a pixel's
//!   squared error is the mean over its three channels ([`crate::eval::l2`]).
//! - **LDR-FLIP**: [`crate::eval::ldr_flip`] on the linear radiance clamped to [0, 1].
//! - **HDR-FLIP**: [`crate::eval::hdr_flip`], exposure range derived from the reference
//!   frame (the same for every test set of a frame).
//!
//! # Outputs (in the report folder)
//! - `report.json` ([`Report`]): per set the per-frame rows and the statistics (mean,
//!   median, min, max), the frames missing; for the first set against the second, per
//!   metric, how many frames improve (`improvement = baseline error - ours error > 0`),
//!   deteriorate or stay equal, and the frames of largest improvement and deterioration.
//! - `maps/SET/frameNNNNNN_{l2,ldr_flip,hdr_flip}.png`: error maps in the magma colour
//!   map. FLIP maps are in [0, 1] as they are. L2 maps are divided by the frame's **L2 map
//!   scale**, the 99th percentile of the baseline's (second set's) per-pixel L2 map of that
//!   frame (of the first set's when there is no second set or it lacks the frame), and
//!   clamped to [0, 1]; the scale is stored per row (`l2_map_scale`), the same for all sets
//!   of a frame, so their maps compare.
//! - `plots/errors.png`: error per frame, one panel per metric (x frame index, y error,
//!   one line per set, legend); text in the bundled DejaVu Sans Mono font
//!   (`assets/fonts/`, Bitstream Vera licence).
//! - `strips/{hdr_flip,l2}_{improvement,deterioration}_frameNNNNNN.png` (with two or more
//!   sets): for the frame of largest improvement and of largest deterioration by HDR-FLIP
//!   and by L2, a row of reference, ours, baseline (tone mapped for display: scaled so the
//!   reference's 99th-percentile luminance maps to white, clamped, sRGB transfer curve; the
//!   same scale for the three) and the HDR-FLIP maps of ours and baseline (the PNGs under
//!   `maps/`), each under a label; tiles at the frames' resolution, [`STRIP_GAP`] pixels apart.

use std::collections::{BTreeMap, BTreeSet};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::eval::display::{compose_strip, display_scale, l2_map_scale, normalise_map, tone_map_srgb8, Strip, Tile};
use crate::eval::metrics::{compare, frame_metrics, stats, Comparison, FrameMetrics, Stats};
use crate::eval::{FlipOptions, DEFAULT_PIXELS_PER_DEGREE};
use crate::frame::HdrImage;
use crate::io::image::{read_exr, write_error_map_png, write_rgb8_png};

/// Pixels between the tiles of a strip.
pub const STRIP_GAP: u32 = 4;

/// Size of `plots/errors.png` (three panels stacked).
pub const PLOT_SIZE: (u32, u32) = (1000, 1050);

/// The bundled font (DejaVu Sans Mono, Bitstream Vera licence, `assets/fonts/`).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSansMono.ttf");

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

/// What [`evaluate`] evaluates: the reference folder, the named test sets (first "ours",
/// second the baseline), the report folder and the FLIP options.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// Folder of reference frames.
    pub reference: PathBuf,
    /// Test sets: (name, folder), in order.
    pub tests: Vec<(String, PathBuf)>,
    /// Report folder (created).
    pub out: PathBuf,
    /// Options of both FLIP variants.
    pub flip: FlipOptions,
    /// Frames of largest improvement / deterioration listed per metric.
    pub top: usize,
}

impl EvalConfig {
    /// The configuration the command line asks for: names from `--name`, else from the
    /// folders. Errors on more names than sets, or names that are empty or repeated.
    pub fn from_args(args: &EvalArgs) -> Result<Self> {
        if args.names.len() > args.tests.len() {
            return Err(Error::Invalid(format!(
                "{} --name given for {} --test sets",
                args.names.len(),
                args.tests.len()
            )));
        }
        let tests: Vec<(String, PathBuf)> = args
            .tests
            .iter()
            .enumerate()
            .map(|(i, dir)| {
                (
                    args.names.get(i).cloned().unwrap_or_else(|| default_name(dir)),
                    dir.clone(),
                )
            })
            .collect();
        Ok(EvalConfig {
            reference: args.reference.clone(),
            tests,
            out: args.out.clone(),
            flip: FlipOptions {
                pixels_per_degree: args.ppd,
                ..FlipOptions::default()
            },
            top: args.top,
        })
    }
}

/// A set's default name: the folder's name, or its parent's when it is `results`.
fn default_name(dir: &Path) -> String {
    let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    let canon = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    match name(&canon) {
        Some(n) if n == "results" => canon.parent().and_then(name).unwrap_or(n),
        Some(n) => n,
        None => dir.display().to_string(),
    }
}

/// A name usable as a folder: characters other than ASCII letters, digits, `.`, `-`, `_`
/// become `_`.
fn folder_name(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The HDR-FLIP exposures of a row.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExposureRow {
    /// First exposure in stops.
    pub start: f32,
    /// Last exposure in stops.
    pub stop: f32,
    /// Number of exposures.
    pub count: usize,
}

/// One frame of one test set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRow {
    /// File name (`frame000012.exr`).
    pub frame: String,
    /// Frame index (12).
    pub index: u32,
    /// L2 (mean over pixels and channels of the squared error of linear radiance).
    pub l2: f64,
    /// LDR-FLIP mean.
    pub ldr_flip: f64,
    /// HDR-FLIP mean.
    pub hdr_flip: f64,
    /// The exposures HDR-FLIP evaluated (derived from the reference frame).
    pub hdr_exposure: ExposureRow,
    /// The scale the L2 map PNG was divided by (see the module docs).
    pub l2_map_scale: f32,
    /// Pixels masked because either image had a non-finite or negative channel there (set
    /// to zero in both before the metrics).
    #[serde(default)]
    pub masked_pixels: usize,
}

/// One test set's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetReport {
    /// The set's name.
    pub name: String,
    /// Its folder.
    pub dir: String,
    /// Its maps' folder, relative to the report folder (`maps/NAME`).
    pub maps: String,
    /// Per-frame rows, by frame index.
    pub frames: Vec<FrameRow>,
    /// Reference frames this set lacks (skipped).
    pub missing: Vec<String>,
    /// Frames of this set without a reference frame (ignored).
    pub extra: Vec<String>,
    /// L2 over the set's frames.
    pub l2: Stats,
    /// LDR-FLIP over the set's frames.
    pub ldr_flip: Stats,
    /// HDR-FLIP over the set's frames.
    pub hdr_flip: Stats,
}

/// A frame of largest improvement or deterioration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChangeRow {
    /// File name.
    pub frame: String,
    /// Frame index.
    pub index: u32,
    /// Ours' error.
    pub ours: f64,
    /// The baseline's error.
    pub baseline: f64,
    /// `baseline - ours`.
    pub improvement: f64,
}

/// One metric of the comparison.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricComparison {
    /// Frames where ours has the smaller error.
    pub improved: usize,
    /// Frames where ours has the larger error.
    pub deteriorated: usize,
    /// Frames of equal error.
    pub unchanged: usize,
    /// Mean of `baseline - ours`.
    pub mean_improvement: f64,
    /// Largest improvements, largest first (only frames that improve).
    pub largest_improvements: Vec<ChangeRow>,
    /// Largest deteriorations, worst first (only frames that deteriorate).
    pub largest_deteriorations: Vec<ChangeRow>,
}

/// The first test set ("ours") against the second (the baseline), over the frames both have.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComparisonReport {
    /// The first set's name.
    pub ours: String,
    /// The second set's name.
    pub baseline: String,
    /// Frames compared.
    pub frames: usize,
    /// L2.
    pub l2: MetricComparison,
    /// LDR-FLIP.
    pub ldr_flip: MetricComparison,
    /// HDR-FLIP.
    pub hdr_flip: MetricComparison,
}

/// A strip written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StripRow {
    /// Path relative to the report folder.
    pub file: String,
    /// The metric that selected the frame (`hdr_flip` or `l2`).
    pub metric: String,
    /// `improvement` or `deterioration`.
    pub kind: String,
    /// The frame's file name.
    pub frame: String,
    /// `baseline - ours` of that metric.
    pub improvement: f64,
}

/// `report.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The reference folder.
    pub reference: String,
    /// Reference frames found.
    pub reference_frames: usize,
    /// Pixels per degree used by FLIP.
    pub pixels_per_degree: f64,
    /// The conventions, in words.
    pub conventions: BTreeMap<String, String>,
    /// Per test set, in the order given.
    pub sets: Vec<SetReport>,
    /// First set against the second (absent with one set).
    pub comparison: Option<ComparisonReport>,
    /// The plot, relative to the report folder.
    pub plot: String,
    /// The strips written.
    pub strips: Vec<StripRow>,
}

fn conventions() -> BTreeMap<String, String> {
    [
        ("l2", "mean over pixels of the squared error of linear radiance; a pixel's squared error is the mean over its 3 channels"),
        ("ldr_flip", "LDR-FLIP (flip-evaluator 1.7 semantics) on linear radiance clamped to [0, 1]"),
        ("hdr_flip", "HDR-FLIP (ACES tone mapper), exposure range derived from the reference frame"),
        ("improvement", "baseline error - ours error (ours = first test set, baseline = second); > 0 means ours is better"),
        ("l2_maps", "per-pixel L2 divided by l2_map_scale (99th percentile of the baseline's L2 map of the frame; the first set's without a baseline), clamped to [0, 1], magma"),
        ("flip_maps", "FLIP map in [0, 1], magma"),
        ("strips", "reference, ours, baseline tone mapped (scale: reference's 99th-percentile luminance -> 1, clamp, sRGB curve), then HDR-FLIP maps of ours and baseline"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect()
}

/// The `frame%06d.exr` frames of a folder: file name -> index (sorted by name, which for
/// six-digit names is index order).
fn list_frames(dir: &Path) -> Result<BTreeMap<String, u32>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut frames = BTreeMap::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(index) = frame_index(&name) {
            frames.insert(name, index);
        }
    }
    Ok(frames)
}

/// The index of a `frame%06d.exr` file name (six or more digits).
fn frame_index(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("frame")?.strip_suffix(".exr")?;
    if digits.len() < 6 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

fn stem(name: &str) -> &str {
    name.strip_suffix(".exr").unwrap_or(name)
}

fn read_image(path: &Path) -> Result<HdrImage> {
    read_exr(path)
}

/// One frame's rows, one per set (None: the set lacks the frame).
type FrameOutcome = Vec<Option<FrameRow>>;

/// Runs the evaluation and writes the report folder (see the module docs). `progress` is
/// called with (frames done, frames in total) after each reference frame, from any thread.
/// Returns the report that `report.json` holds.
pub fn evaluate(config: &EvalConfig, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<Report> {
    if config.tests.is_empty() {
        return Err(Error::Invalid("eval needs at least one --test folder".into()));
    }
    let mut seen = BTreeSet::new();
    for (name, _) in &config.tests {
        if name.is_empty() {
            return Err(Error::Invalid("a test set's name is empty".into()));
        }
        if !seen.insert(folder_name(name)) {
            return Err(Error::Invalid(format!(
                "two test sets are named {name:?} (or names that map to the same folder): give --name for each"
            )));
        }
    }
    let reference = list_frames(&config.reference)?;
    if reference.is_empty() {
        return Err(Error::Sequence {
            path: config.reference.clone(),
            reason: "no frame%06d.exr frames".into(),
        });
    }
    let mut sets: Vec<BTreeMap<String, u32>> = Vec::with_capacity(config.tests.len());
    for (_, dir) in &config.tests {
        sets.push(list_frames(dir)?);
    }
    let maps_dirs: Vec<PathBuf> = config
        .tests
        .iter()
        .map(|(name, _)| config.out.join("maps").join(folder_name(name)))
        .collect();
    for d in maps_dirs
        .iter()
        .chain([&config.out.join("plots"), &config.out.join("strips")])
    {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }

    let frames: Vec<(&String, u32)> = reference.iter().map(|(n, &i)| (n, i)).collect();
    let total = frames.len() as u64;
    let done = AtomicU64::new(0);
    progress(0, total);
    let outcomes: Vec<FrameOutcome> = frames
        .par_iter()
        .map(|&(name, index)| {
            let out = evaluate_frame(config, &sets, &maps_dirs, name, index);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            out
        })
        .collect::<Result<_>>()?;

    let mut set_reports = Vec::with_capacity(config.tests.len());
    for (s, (name, dir)) in config.tests.iter().enumerate() {
        let rows: Vec<FrameRow> = outcomes.iter().filter_map(|o| o[s].clone()).collect();
        let missing: Vec<String> = reference
            .keys()
            .filter(|n| !sets[s].contains_key(*n))
            .cloned()
            .collect();
        let extra: Vec<String> = sets[s]
            .keys()
            .filter(|n| !reference.contains_key(*n))
            .cloned()
            .collect();
        for m in &missing {
            log::warn!("test set {name:?} ({}) lacks {m}: skipped", dir.display());
        }
        if !extra.is_empty() {
            log::warn!(
                "test set {name:?} has {} frames without a reference frame (ignored), first {}",
                extra.len(),
                extra[0]
            );
        }
        let col = |f: fn(&FrameRow) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
        set_reports.push(SetReport {
            name: name.clone(),
            dir: dir.display().to_string(),
            maps: format!("maps/{}", folder_name(name)),
            l2: stats(&col(|r| r.l2)),
            ldr_flip: stats(&col(|r| r.ldr_flip)),
            hdr_flip: stats(&col(|r| r.hdr_flip)),
            frames: rows,
            missing,
            extra,
        });
    }

    let comparison = (config.tests.len() >= 2).then(|| comparison_report(&outcomes, config));
    let plot = "plots/errors.png".to_string();
    draw_plot(&config.out.join(&plot), &set_reports)?;
    let strips = match &comparison {
        Some(c) => write_strips(config, c, &set_reports)?,
        None => Vec::new(),
    };
    let report = Report {
        reference: config.reference.display().to_string(),
        reference_frames: reference.len(),
        pixels_per_degree: config.flip.pixels_per_degree,
        conventions: conventions(),
        sets: set_reports,
        comparison,
        plot,
        strips,
    };
    write_json(&config.out.join("report.json"), &report)?;
    Ok(report)
}

/// Reads one reference frame and each set's frame of that name, evaluates them and writes
/// their maps.
fn evaluate_frame(
    config: &EvalConfig,
    sets: &[BTreeMap<String, u32>],
    maps_dirs: &[PathBuf],
    name: &str,
    index: u32,
) -> Result<FrameOutcome> {
    let ref_path = config.reference.join(name);
    let reference = read_image(&ref_path)?;
    let mut metrics: Vec<Option<(FrameMetrics, usize)>> = Vec::with_capacity(sets.len());
    for (s, (_, dir)) in config.tests.iter().enumerate() {
        if !sets[s].contains_key(name) {
            metrics.push(None);
            continue;
        }
        let path = dir.join(name);
        let test = read_image(&path)?;
        if (test.width, test.height) != (reference.width, reference.height) {
            return Err(Error::Image {
                path,
                reason: format!(
                    "is {}x{} but the reference frame {} is {}x{}",
                    test.width,
                    test.height,
                    ref_path.display(),
                    reference.width,
                    reference.height
                ),
            });
        }
        // Pixels without usable radiance in either image are masked (zero in both) and
        // counted, not fatal.
        let (mut r, mut t) = (reference.clone(), test);
        let masked = crate::eval::metrics::mask_invalid(&mut r, &mut t);
        let m = frame_metrics(&r, &t, &config.flip).map_err(|e| Error::Image {
            path: path.clone(),
            reason: format!("against reference {}: {e}", ref_path.display()),
        })?;
        metrics.push(Some((m, masked)));
    }
    // The L2 map scale: the baseline's map, else the first set's that has the frame.
    let scale_source = metrics
        .get(1)
        .and_then(|m| m.as_ref())
        .or_else(|| metrics.iter().flatten().next())
        .map(|(m, _)| m);
    let scale = scale_source.map(|m| l2_map_scale(&m.l2.map)).unwrap_or(1.0);
    let (w, h) = (reference.width, reference.height);
    let st = stem(name);
    let mut rows = Vec::with_capacity(sets.len());
    for (s, m) in metrics.into_iter().enumerate() {
        let Some((m, masked)) = m else {
            rows.push(None);
            continue;
        };
        let d = &maps_dirs[s];
        write_error_map_png(d.join(format!("{st}_l2.png")), w, h, &normalise_map(&m.l2.map, scale))?;
        write_error_map_png(d.join(format!("{st}_ldr_flip.png")), w, h, &m.ldr_flip.map)?;
        write_error_map_png(d.join(format!("{st}_hdr_flip.png")), w, h, &m.hdr_flip.map)?;
        let e = m.hdr_exposure().unwrap_or(crate::eval::ExposureRange {
            start: 0.0,
            stop: 0.0,
            count: 0,
        });
        rows.push(Some(FrameRow {
            frame: name.to_string(),
            index,
            l2: m.l2.mean,
            ldr_flip: m.ldr_flip.mean,
            hdr_flip: m.hdr_flip.mean,
            hdr_exposure: ExposureRow {
                start: e.start,
                stop: e.stop,
                count: e.count,
            },
            l2_map_scale: scale,
            masked_pixels: masked,
        }));
    }
    Ok(rows)
}

fn comparison_report(outcomes: &[FrameOutcome], config: &EvalConfig) -> ComparisonReport {
    let pairs: Vec<(&FrameRow, &FrameRow)> = outcomes
        .iter()
        .filter_map(|o| Some((o[0].as_ref()?, o[1].as_ref()?)))
        .collect();
    let metric = |f: fn(&FrameRow) -> f64| {
        let ours: Vec<f64> = pairs.iter().map(|p| f(p.0)).collect();
        let base: Vec<f64> = pairs.iter().map(|p| f(p.1)).collect();
        let c: Comparison = compare(&ours, &base, config.top);
        let rows = |v: &[crate::eval::FrameChange]| {
            v.iter()
                .map(|fc| ChangeRow {
                    frame: pairs[fc.position].0.frame.clone(),
                    index: pairs[fc.position].0.index,
                    ours: fc.ours,
                    baseline: fc.baseline,
                    improvement: fc.improvement,
                })
                .collect()
        };
        MetricComparison {
            improved: c.improved,
            deteriorated: c.deteriorated,
            unchanged: c.unchanged,
            mean_improvement: c.mean_improvement,
            largest_improvements: rows(&c.largest_improvements),
            largest_deteriorations: rows(&c.largest_deteriorations),
        }
    };
    ComparisonReport {
        ours: config.tests[0].0.clone(),
        baseline: config.tests[1].0.clone(),
        frames: pairs.len(),
        l2: metric(|r| r.l2),
        ldr_flip: metric(|r| r.ldr_flip),
        hdr_flip: metric(|r| r.hdr_flip),
    }
}

fn write_json(path: &Path, report: &Report) -> Result<()> {
    let text = serde_json::to_string_pretty(report).map_err(|e| Error::Invalid(format!("report: {e}")))?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Registers the bundled font with plotters (once).
pub(crate) fn register_font() -> Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE
        .get_or_init(|| plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(Error::Invalid("the bundled font could not be loaded".into()))
    }
}

pub(crate) fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Image {
        path: path.to_path_buf(),
        reason: format!("cannot draw: {e}"),
    }
}

/// Picks one metric of a row.
type RowMetric = fn(&FrameRow) -> f64;

/// Colours of the sets' lines, in order (then repeated).
const SET_COLOURS: [(u8, u8, u8); 6] = [
    (214, 39, 40),
    (31, 119, 180),
    (44, 160, 44),
    (148, 103, 189),
    (255, 127, 14),
    (23, 190, 207),
];

/// `plots/errors.png`: three panels (L2, LDR-FLIP, HDR-FLIP), x = frame index, y = error,
/// one line (with markers) per set, legend.
fn draw_plot(path: &Path, sets: &[SetReport]) -> Result<()> {
    use plotters::prelude::*;
    register_font()?;
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![255u8; 3 * w as usize * h as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let panels = root.split_evenly((3, 1));
        let metrics: [(&str, RowMetric); 3] = [
            ("L2 (mean squared error, linear radiance)", |r| r.l2),
            ("LDR-FLIP", |r| r.ldr_flip),
            ("HDR-FLIP", |r| r.hdr_flip),
        ];
        let all = || sets.iter().flat_map(|s| s.frames.iter());
        let xmin = all().map(|r| r.index).min().unwrap_or(0) as f64;
        let mut xmax = all().map(|r| r.index).max().unwrap_or(1) as f64;
        if xmax <= xmin {
            xmax = xmin + 1.0;
        }
        for (area, (title, f)) in panels.iter().zip(metrics) {
            let ymax = all().map(f).filter(|v| v.is_finite()).fold(0.0f64, f64::max);
            let ymax = if ymax > 0.0 { ymax * 1.1 } else { 1.0 };
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(xmin..xmax, 0.0..ymax)
                .map_err(|e| plot_err(path, e))?;
            chart
                .configure_mesh()
                .x_desc("frame index")
                .y_desc("error")
                .y_label_formatter(&|v| format!("{v:.3e}"))
                // Frame indices are integers: at most one tick per frame, none between.
                .x_labels(((xmax - xmin) as usize + 1).clamp(2, 11))
                .x_label_formatter(&|v| {
                    if (v - v.round()).abs() < 1e-6 {
                        format!("{v:.0}")
                    } else {
                        String::new()
                    }
                })
                .draw()
                .map_err(|e| plot_err(path, e))?;
            for (k, set) in sets.iter().enumerate() {
                let (r, g, b) = SET_COLOURS[k % SET_COLOURS.len()];
                let colour = RGBColor(r, g, b);
                let pts: Vec<(f64, f64)> = set.frames.iter().map(|row| (row.index as f64, f(row))).collect();
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                    .map_err(|e| plot_err(path, e))?
                    .label(set.name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| plot_err(path, e))?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_rgb8_png(path, w, h, &buf)
}

/// The label band's height for tiles `h` pixels high.
pub fn strip_label_height(h: u32) -> u32 {
    (h / 14).clamp(16, 40)
}

/// Writes the strips of the frames of largest improvement and deterioration by HDR-FLIP
/// and by L2.
fn write_strips(config: &EvalConfig, c: &ComparisonReport, sets: &[SetReport]) -> Result<Vec<StripRow>> {
    let mut picks: Vec<(&str, &str, &ChangeRow)> = Vec::new();
    for (metric, mc) in [("hdr_flip", &c.hdr_flip), ("l2", &c.l2)] {
        if let Some(r) = mc.largest_improvements.first() {
            picks.push((metric, "improvement", r));
        }
        if let Some(r) = mc.largest_deteriorations.first() {
            picks.push((metric, "deterioration", r));
        }
    }
    let mut rows = Vec::new();
    for (metric, kind, change) in picks {
        let file = format!("strips/{metric}_{kind}_{}.png", stem(&change.frame));
        let hdr = (hdr_of(sets, 0, &change.frame), hdr_of(sets, 1, &change.frame));
        write_strip(config, &change.frame, hdr, &config.out.join(&file))?;
        rows.push(StripRow {
            file,
            metric: metric.to_string(),
            kind: kind.to_string(),
            frame: change.frame.clone(),
            improvement: change.improvement,
        });
    }
    Ok(rows)
}

/// HDR-FLIP of `frame` in set `s` (NaN when the set lacks it, which a compared frame never does).
fn hdr_of(sets: &[SetReport], s: usize, frame: &str) -> f64 {
    sets[s]
        .frames
        .iter()
        .find(|r| r.frame == frame)
        .map_or(f64::NAN, |r| r.hdr_flip)
}

fn write_strip(config: &EvalConfig, frame: &str, hdr: (f64, f64), path: &Path) -> Result<()> {
    let ref_path = config.reference.join(frame);
    let reference = read_image(&ref_path)?;
    let ours = read_image(&config.tests[0].1.join(frame))?;
    let base = read_image(&config.tests[1].1.join(frame))?;
    let (w, h) = (reference.width, reference.height);
    // The HDR-FLIP maps as written under maps/ (the same colours as `magma_rgb8_image` of
    // the maps: PNG is lossless), rather than evaluating HDR-FLIP again.
    let map_of = |set: usize| -> Result<Vec<u8>> {
        let p = config
            .out
            .join("maps")
            .join(folder_name(&config.tests[set].0))
            .join(format!("{}_hdr_flip.png", stem(frame)));
        let img = image::open(&p).map_err(|e| Error::Image {
            path: p.clone(),
            reason: format!("cannot read back the map: {e}"),
        })?;
        if (img.width(), img.height()) != (w, h) {
            return Err(Error::Image {
                path: p,
                reason: format!("map is {}x{}, the frame {w}x{h}", img.width(), img.height()),
            });
        }
        Ok(img.into_rgb8().into_raw())
    };
    let scale = display_scale(&reference);
    let pictures = [
        (tone_map_srgb8(&reference, scale), "reference".to_string()),
        (tone_map_srgb8(&ours, scale), config.tests[0].0.clone()),
        (tone_map_srgb8(&base, scale), config.tests[1].0.clone()),
        (map_of(0)?, format!("HDR-FLIP {} {:.4}", config.tests[0].0, hdr.0)),
        (map_of(1)?, format!("HDR-FLIP {} {:.4}", config.tests[1].0, hdr.1)),
    ];
    let tiles: Vec<Tile<'_>> = pictures
        .iter()
        .map(|(rgb, _)| Tile {
            width: w,
            height: h,
            rgb,
        })
        .collect();
    let label_h = strip_label_height(h);
    let mut strip = compose_strip(&tiles, STRIP_GAP, label_h).map_err(|e| Error::Image {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let labels: Vec<String> = pictures
        .iter()
        .enumerate()
        .map(|(i, (_, l))| {
            if i == 0 {
                format!("{l} {}", stem(frame))
            } else {
                l.clone()
            }
        })
        .collect();
    draw_labels(path, &mut strip, &labels, label_h, w)?;
    write_rgb8_png(path, strip.width, strip.height, &strip.rgb)
}

/// Draws each label in its tile's label band, in a font sized to the band, clipped to
/// the tile's width.
fn draw_labels(path: &Path, strip: &mut Strip, labels: &[String], label_h: u32, tile_w: u32) -> Result<()> {
    use plotters::prelude::*;
    register_font()?;
    let (sw, sh) = (strip.width, strip.height);
    let origins = strip.label_origins.clone();
    let root = BitMapBackend::with_buffer(&mut strip.rgb, (sw, sh)).into_drawing_area();
    let size = (label_h as f64 * 0.7).max(10.0);
    for (&(x, y), label) in origins.iter().zip(labels) {
        let area = root.clone().shrink((x, y), (tile_w, label_h));
        area.draw(&Text::new(
            label.as_str(),
            (2, (label_h as i32 - size as i32) / 2),
            ("sans-serif", size).into_font().color(&BLACK),
        ))
        .map_err(|e| plot_err(path, e))?;
    }
    root.present().map_err(|e| plot_err(path, e))
}

/// The one-screen summary: per set and metric the mean (and median), the comparison's
/// improvement counts, missing frames.
pub fn summary(report: &Report, out: &Path, seconds: f64) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "eval: {} reference frames from {}, {} test set(s), {:.1} s -> {}",
        report.reference_frames,
        report.reference,
        report.sets.len(),
        seconds,
        out.display()
    );
    let _ = writeln!(
        s,
        "{:<16} {:>6}  {:>21}  {:>17}  {:>17}",
        "set", "frames", "L2 mean (median)", "LDR-FLIP mean (med)", "HDR-FLIP mean (med)"
    );
    for set in &report.sets {
        let _ = writeln!(
            s,
            "{:<16} {:>6}  {:>9.3e} ({:>9.3e})  {:>7.4} ({:>7.4})  {:>7.4} ({:>7.4})",
            set.name,
            set.frames.len(),
            set.l2.mean,
            set.l2.median,
            set.ldr_flip.mean,
            set.ldr_flip.median,
            set.hdr_flip.mean,
            set.hdr_flip.median
        );
    }
    if let Some(c) = &report.comparison {
        let _ = writeln!(
            s,
            "{} vs {} over {} frames (improvement = baseline - ours):",
            c.ours, c.baseline, c.frames
        );
        for (label, m) in [("L2", &c.l2), ("LDR-FLIP", &c.ldr_flip), ("HDR-FLIP", &c.hdr_flip)] {
            let best = m
                .largest_improvements
                .first()
                .map(|r| format!("best {} ({:+.3e})", stem(&r.frame), r.improvement))
                .unwrap_or_default();
            let worst = m
                .largest_deteriorations
                .first()
                .map(|r| format!("worst {} ({:+.3e})", stem(&r.frame), r.improvement))
                .unwrap_or_default();
            let _ = writeln!(
                s,
                "  {label:<9} improves {}/{}, worse {}, equal {}; mean {:+.3e}  {best}  {worst}",
                m.improved, c.frames, m.deteriorated, m.unchanged, m.mean_improvement
            );
        }
    }
    for set in &report.sets {
        if !set.missing.is_empty() {
            let shown: Vec<&str> = set.missing.iter().take(5).map(String::as_str).collect();
            let more = if set.missing.len() > 5 { ", ..." } else { "" };
            let _ = writeln!(
                s,
                "  {} lacks {} frame(s), skipped: {}{more}",
                set.name,
                set.missing.len(),
                shown.join(", ")
            );
        }
    }
    let _ = writeln!(
        s,
        "report.json, {}, maps/, strips/ ({} written)",
        report.plot,
        report.strips.len()
    );
    s
}

/// `matfusion eval`: evaluates with a progress bar on a terminal (stderr) and prints the
/// summary on stdout.
pub fn run(args: &EvalArgs) -> Result<Report> {
    let config = EvalConfig::from_args(args)?;
    let pb = if std::io::stderr().is_terminal() {
        let pb = indicatif::ProgressBar::new(0);
        pb.set_style(
            indicatif::ProgressStyle::with_template("eval [{bar:40}] {pos}/{len} frames {elapsed_precise} eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        pb
    } else {
        indicatif::ProgressBar::hidden()
    };
    let start = Instant::now();
    let report = evaluate(&config, &|done, total| {
        pb.set_length(total);
        pb.set_position(done);
    })?;
    pb.finish_and_clear();
    print!("{}", summary(&report, &config.out, start.elapsed().as_secs_f64()));
    Ok(report)
}
