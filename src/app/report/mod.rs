//! The evaluation report of `matfusion eval` (the source paper's metrics): L2 and FLIP of
//! test renders against reference frames, with the estimate ("ours", the first test set)
//! compared against a diffuse-only baseline (the second test set).
//!
//! It reads the frame folders, calls the numerical core ([`crate::eval`]) for every number
//! and writes the report; it never computes a metric itself.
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
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::eval::display::{l2_map_scale, normalise_map};
use crate::eval::metrics::{compare, frame_metrics, stats, Comparison, FrameMetrics};
use crate::eval::FlipOptions;
use crate::frame::HdrImage;
use crate::io::image::{read_exr, write_error_map_png};

mod draw;
mod summary;
mod types;

pub use draw::strip_label_height;
pub use summary::summary;
pub use types::*;

use crate::io::atomic::write_atomic;
use draw::{draw_plot, write_strips};

/// Pixels between the tiles of a strip.
pub const STRIP_GAP: u32 = 4;

/// Size of `plots/errors.png` (three panels stacked).
pub const PLOT_SIZE: (u32, u32) = (1000, 1050);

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
    /// The configuration of test sets `tests` (first "ours", second the baseline) named
    /// `names` in order (default: the folder's name, or its parent's when the folder is
    /// called `results`), FLIP at `pixels_per_degree`, `top` frames of largest change listed.
    /// Errors on more names than sets.
    pub fn new(
        reference: PathBuf,
        tests: Vec<PathBuf>,
        names: Vec<String>,
        out: PathBuf,
        pixels_per_degree: f64,
        top: usize,
    ) -> Result<Self> {
        if names.len() > tests.len() {
            return Err(Error::Invalid(format!(
                "{} --name given for {} --test sets",
                names.len(),
                tests.len()
            )));
        }
        let tests: Vec<(String, PathBuf)> = tests
            .into_iter()
            .enumerate()
            .map(|(i, dir)| (names.get(i).cloned().unwrap_or_else(|| default_name(&dir)), dir))
            .collect();
        Ok(EvalConfig {
            reference,
            tests,
            out,
            flip: FlipOptions {
                pixels_per_degree,
                ..FlipOptions::default()
            },
            top,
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
    write_atomic(path, (text + "\n").as_bytes())
}
