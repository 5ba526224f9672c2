//! The report's rows and sections, as `report.json` holds them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::eval::metrics::Stats;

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
