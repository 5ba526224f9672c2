//! Sequence readers: one [`Frame`] type out of every dataset layout.
//!
//! [`open_sequence`] detects the layout of a folder and returns a [`SequenceReader`]. Opening
//! reads only the small index files (trajectories, file lists, intrinsics, and at most the
//! header of one image to learn a size); [`SequenceReader::frame_info`] is then cheap and
//! [`SequenceReader::read_frame`] decodes. The reader is `Send + Sync`, so a pipeline can walk
//! the metadata in one thread and decode in others through a shared reference.
//!
//! # Layout detection (first match wins)
//! 1. `traj.txt` and `results/` in the folder: the matfusion HDR layout
//!    ([`Layout::MatfusionHdr`]) when `cam_params.json` is in the folder, NICE-SLAM's Replica
//!    renders ([`Layout::NiceSlamReplica`]) when it is one level up.
//! 2. `rgb.txt` in the folder: TUM RGB-D ([`Layout::Tum`]).
//! 3. `color/` and `intrinsic/intrinsic_color.txt`: a ScanNet SensReader export
//!    ([`Layout::ScanNet`]).
//!
//! # Poses
//! Every layout's pose convention is converted once, here, to matfusion's camera-to-world
//! [`Pose`] with OpenCV axes (all four store camera-to-world already; TUM as a quaternion).
//!
//! # Bad input policy
//! - Opening fails ([`Error::Sequence`] / [`Error::Io`], naming the file and line) when an
//!   index file the layout needs is missing or unreadable, the intrinsics are missing or
//!   unusable, an `rgb.txt`/`depth.txt` line is malformed, or the sequence has no frames.
//! - A **bad pose line** (too few or too many numbers, a token that is not a number, NaN,
//!   a non-rigid matrix) does not refuse the sequence: the frame is kept and its
//!   [`FrameInfo::pose`] is an `Err(`[`BadPose`]`)` naming the file and line, so a pipeline
//!   can skip and count it; [`SequenceReader::read_frame`] on it returns
//!   [`Error::Sequence`]. They are counted in [`SequenceDiagnostics::bad_poses`].
//! - What the datasets themselves mark as missing is dropped at open and counted: TUM rgb
//!   frames with no ground-truth pose within 0.02 s, ScanNet poses with non-finite entries
//!   (its "tracking lost" rows of `-inf`/`nan`).
//! - A missing frame file, an undecodable one, or one whose size differs from the
//!   intrinsics: [`SequenceReader::read_frame`] returns an error naming the file and frame.
//! - Nothing here panics on user data.

mod hdr;
mod scannet;
mod tum;

use std::fmt;
use std::path::{Path, PathBuf};

use crate::camera::{Intrinsics, Pose};
use crate::color::Response;
use crate::frame::Frame;
use crate::io::image::{read_depth_png, read_frame_image_with};
use crate::{Error, Result};

pub use hdr::open_hdr_layout;
pub use scannet::open_scannet;
pub use tum::{open_tum, tum_default_intrinsics, TUM_ASSOCIATION_TOLERANCE_S};

/// Frame rate assumed when a layout does not say (matfusion HDR layout, Replica).
pub const DEFAULT_FPS: f64 = 30.0;

/// The dataset layouts [`open_sequence`] recognises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Layout {
    /// matfusion's HDR layout: `cam_params.json`, `traj.txt`, `results/frame%06d.exr` in SEQ.
    MatfusionHdr,
    /// NICE-SLAM's rendered Replica sequences: as above with `cam_params.json` one level up
    /// and 8-bit JPEG frames.
    NiceSlamReplica,
    /// TUM RGB-D: `rgb.txt`, `depth.txt`, `groundtruth.txt`.
    Tum,
    /// ScanNet, exported by its SensReader: `color/`, `depth/`, `pose/`, `intrinsic/`.
    ScanNet,
}

/// Why a frame has no usable pose: the file and 1-based line (when the file has lines) that
/// held it, and what was wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BadPose {
    /// The file that held the pose (`traj.txt`, `groundtruth.txt`, `pose/{i}.txt`).
    pub path: PathBuf,
    /// 1-based line in `path`, when the pose is one line of a multi-pose file.
    pub line: Option<usize>,
    /// What was wrong, in words.
    pub reason: String,
}

impl fmt::Display for BadPose {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{} line {}: {}", self.path.display(), l, self.reason),
            None => write!(f, "{}: {}", self.path.display(), self.reason),
        }
    }
}

/// What is known about a frame without decoding it.
#[derive(Clone, Debug)]
pub struct FrameInfo {
    /// Position in the sequence, `0..len()` (becomes [`Frame::index`]).
    pub index: u64,
    /// The dataset's own number for the frame: the `traj.txt` line (0-based) and file number
    /// for the HDR/Replica layouts, the `rgb.txt` entry (0-based, comments excluded) for TUM,
    /// `i` of `color/{i}.jpg` for ScanNet. Differs from `index` when frames were dropped.
    pub source_index: u64,
    /// Capture time in seconds: `source_index / fps` for HDR/Replica/ScanNet, the dataset's
    /// clock for TUM.
    pub timestamp: f64,
    /// Camera-to-world pose (OpenCV axes), or why the frame has none.
    pub pose: std::result::Result<Pose, BadPose>,
    /// The colour image (may not exist: reading the frame then fails).
    pub image_path: PathBuf,
    /// The depth map, if the layout has one for this frame.
    pub depth_path: Option<PathBuf>,
}

/// Counts of what opening a sequence dropped or found wrong.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SequenceDiagnostics {
    /// Frames kept with an `Err` pose (malformed pose line or file).
    pub bad_poses: usize,
    /// TUM: rgb frames dropped because no ground-truth pose lay within the tolerance.
    pub dropped_without_pose: usize,
    /// ScanNet: frames dropped because the pose holds non-finite entries (invalid pose).
    pub dropped_invalid_pose: usize,
    /// TUM: rgb frames kept without depth because no depth map lay within the tolerance.
    pub without_depth: usize,
    /// HDR/Replica: frame images in `results/` with no `traj.txt` line (ignored).
    pub unused_frame_files: usize,
}

impl SequenceDiagnostics {
    /// Frames of the dataset that are not in the sequence at all.
    pub fn dropped(&self) -> usize {
        self.dropped_without_pose + self.dropped_invalid_pose
    }
}

/// A sequence of frames of one camera, whatever its on-disk layout.
///
/// Metadata calls are cheap; [`Self::read_frame`] decodes files. Implementations are
/// `Send + Sync` and take `&self`, so frames may be decoded from several threads at once.
pub trait SequenceReader: Send + Sync {
    /// Which layout the sequence was read from.
    fn layout(&self) -> Layout;
    /// The sequence folder.
    fn root(&self) -> &Path;
    /// Number of frames (after dropping those the dataset marks as unusable).
    fn len(&self) -> usize;
    /// Whether the sequence has no frames (never true for an opened sequence).
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Intrinsics of the colour images.
    fn intrinsics(&self) -> Intrinsics;
    /// Intrinsics of the depth maps when they have their own (ScanNet); `None` means the
    /// depth maps share [`Self::intrinsics`] (or there are none).
    fn depth_intrinsics(&self) -> Option<Intrinsics>;
    /// Frames per second (from the layout's metadata or timestamps).
    fn fps(&self) -> f64;
    /// Metadata of frame `i` without decoding; `None` when `i >= len()`.
    fn frame_info(&self, i: usize) -> Option<&FrameInfo>;
    /// Decodes frame `i`: colour (linearised), optional depth (metres), pose, intrinsics.
    /// Fails, naming the file and frame, when `i` is out of range, the pose is bad, a file is
    /// missing or undecodable, or an image's size differs from the intrinsics.
    fn read_frame(&self, i: usize) -> Result<Frame>;
    /// [`Self::read_frame`] for a consumer that needs only `rows` of the colour image
    /// (ascending): the reader may leave the others undecoded (flagged
    /// [`crate::frame::pixel_flags::NOT_DECODED`]). The default decodes everything.
    fn read_frame_rows(&self, i: usize, rows: &[u32]) -> Result<Frame> {
        let _ = rows;
        self.read_frame(i)
    }
    /// What opening dropped or found wrong.
    fn diagnostics(&self) -> &SequenceDiagnostics;
}

/// The reader every layout opens into: an index of frames built at open time, decoded on
/// demand.
#[derive(Clone, Debug)]
pub struct IndexedSequence {
    layout: Layout,
    root: PathBuf,
    intrinsics: Intrinsics,
    depth_intrinsics: Option<Intrinsics>,
    depth_units_per_metre: f32,
    fps: f64,
    frames: Vec<FrameInfo>,
    diagnostics: SequenceDiagnostics,
    /// The camera response of 8- and 16-bit frames (sRGB unless set).
    response: Response,
}

impl IndexedSequence {
    /// Depth-map units per metre of this sequence (value / units = metres).
    pub fn depth_units_per_metre(&self) -> f32 {
        self.depth_units_per_metre
    }

    /// All frames' metadata, in order.
    pub fn frames(&self) -> &[FrameInfo] {
        &self.frames
    }

    /// Linearise 8- and 16-bit frames with `response` instead of sRGB.
    pub fn with_response(mut self, response: Response) -> Self {
        self.response = response;
        self
    }
}

impl SequenceReader for IndexedSequence {
    fn layout(&self) -> Layout {
        self.layout
    }
    fn root(&self) -> &Path {
        &self.root
    }
    fn len(&self) -> usize {
        self.frames.len()
    }
    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }
    fn depth_intrinsics(&self) -> Option<Intrinsics> {
        self.depth_intrinsics
    }
    fn fps(&self) -> f64 {
        self.fps
    }
    fn frame_info(&self, i: usize) -> Option<&FrameInfo> {
        self.frames.get(i)
    }
    fn diagnostics(&self) -> &SequenceDiagnostics {
        &self.diagnostics
    }

    fn read_frame(&self, i: usize) -> Result<Frame> {
        self.read_frame_rows_opt(i, None)
    }

    fn read_frame_rows(&self, i: usize, rows: &[u32]) -> Result<Frame> {
        self.read_frame_rows_opt(i, Some(rows))
    }
}

impl IndexedSequence {
    fn read_frame_rows_opt(&self, i: usize, rows: Option<&[u32]>) -> Result<Frame> {
        let Some(info) = self.frames.get(i) else {
            return Err(Error::Sequence {
                path: self.root.clone(),
                reason: format!("frame {i} out of range (sequence has {})", self.frames.len()),
            });
        };
        let pose = match &info.pose {
            Ok(p) => *p,
            Err(bad) => {
                return Err(Error::Sequence {
                    path: bad.path.clone(),
                    reason: format!(
                        "frame {i} has no usable pose: {}{}",
                        bad.line.map(|l| format!("line {l}: ")).unwrap_or_default(),
                        bad.reason
                    ),
                })
            }
        };
        let image = read_frame_image_with(&info.image_path, rows, &self.response)?;
        let k = self.intrinsics;
        if (image.width, image.height) != (k.width, k.height) {
            return Err(Error::FrameSize {
                path: info.image_path.clone(),
                frame: i,
                width: image.width,
                height: image.height,
                expected_width: k.width,
                expected_height: k.height,
            });
        }
        let depth = match &info.depth_path {
            None => None,
            Some(p) => {
                let d = read_depth_png(p, self.depth_units_per_metre)?;
                let dk = self.depth_intrinsics.unwrap_or(k);
                if (d.width, d.height) != (dk.width, dk.height) {
                    return Err(Error::Image {
                        path: p.clone(),
                        reason: format!(
                            "depth map of frame {i} is {}x{}, expected {}x{}",
                            d.width, d.height, dk.width, dk.height
                        ),
                    });
                }
                Some(d)
            }
        };
        Ok(Frame {
            index: info.index,
            timestamp: info.timestamp,
            pose,
            intrinsics: k,
            image,
            depth,
        })
    }
}

/// Opens the sequence in folder `path`, detecting its layout (see the module documentation).
pub fn open_sequence(path: impl AsRef<Path>) -> Result<Box<dyn SequenceReader>> {
    Ok(Box::new(open_indexed(path)?))
}

/// [`open_sequence`] whose 8- and 16-bit frames are linearised with `response`.
pub fn open_sequence_with(path: impl AsRef<Path>, response: Response) -> Result<Box<dyn SequenceReader>> {
    Ok(Box::new(open_indexed(path)?.with_response(response)))
}

/// As [`open_sequence`], returning the concrete reader.
pub fn open_indexed(path: impl AsRef<Path>) -> Result<IndexedSequence> {
    let root = path.as_ref();
    match detect_layout(root)? {
        Layout::MatfusionHdr | Layout::NiceSlamReplica => open_hdr_layout(root),
        Layout::Tum => open_tum(root),
        Layout::ScanNet => open_scannet(root),
    }
}

/// Detects the layout of folder `path` by the files it holds (see the module documentation).
pub fn detect_layout(path: impl AsRef<Path>) -> Result<Layout> {
    let root = path.as_ref();
    if !root.is_dir() {
        let e = std::fs::metadata(root)
            .err()
            .unwrap_or_else(|| std::io::Error::new(std::io::ErrorKind::NotADirectory, "not a folder"));
        return Err(Error::io(root, e));
    }
    if root.join("traj.txt").is_file() && root.join("results").is_dir() {
        if root.join("cam_params.json").is_file() {
            return Ok(Layout::MatfusionHdr);
        }
        if root.join("..").join("cam_params.json").is_file() {
            return Ok(Layout::NiceSlamReplica);
        }
        return Err(Error::Sequence {
            path: root.to_path_buf(),
            reason: "traj.txt and results/ found but no cam_params.json here or one level up".into(),
        });
    }
    if root.join("rgb.txt").is_file() {
        return Ok(Layout::Tum);
    }
    if root.join("color").is_dir() && root.join("intrinsic").join("intrinsic_color.txt").is_file() {
        return Ok(Layout::ScanNet);
    }
    Err(Error::Sequence {
        path: root.to_path_buf(),
        reason: "unrecognised layout: expected traj.txt + results/ (matfusion HDR, NICE-SLAM \
                 Replica), rgb.txt (TUM RGB-D) or color/ + intrinsic/intrinsic_color.txt (ScanNet)"
            .into(),
    })
}

// ---------------------------------------------------------------------------------------
// Helpers shared by the layouts.

/// Reads a text file, naming it in the error.
fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

/// Parses whitespace-separated numbers; `Err` names the first token that is not one.
fn parse_numbers(text: &str) -> std::result::Result<Vec<f64>, String> {
    text.split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| format!("'{t}' is not a number")))
        .collect()
}

/// Parses 16 numbers of a row-major camera-to-world matrix into a pose.
fn pose_from_16(text: &str) -> std::result::Result<Pose, String> {
    let v = parse_numbers(text)?;
    let m: [f64; 16] = v
        .as_slice()
        .try_into()
        .map_err(|_| format!("has {} numbers, expected 16 (row-major 4x4)", v.len()))?;
    Pose::from_row_major(&m).map_err(|e| e.to_string())
}

/// Intrinsics and depth scale from a `cam_params.json` (`{"camera": {...}, "fps"?}`).
struct CamParams {
    intrinsics: Intrinsics,
    scale: Option<f32>,
    fps: Option<f64>,
}

fn read_cam_params(path: &Path) -> Result<CamParams> {
    let text = read_text(path)?;
    let err = |reason: String| Error::Sequence {
        path: path.to_path_buf(),
        reason,
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| err(format!("invalid JSON: {e}")))?;
    let cam = v.get("camera").ok_or_else(|| err("no \"camera\" object".into()))?;
    if !cam.is_object() {
        return Err(err("\"camera\" is not an object".into()));
    }
    let num = |name: &str| -> Result<Option<f64>> {
        match cam.get(name) {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(x) => x
                .as_f64()
                .filter(|f| f.is_finite())
                .map(Some)
                .ok_or_else(|| err(format!("field camera.{name} is not a number"))),
        }
    };
    let req = |name: &str| -> Result<f64> { num(name)?.ok_or_else(|| err(format!("field camera.{name} is missing"))) };
    let size = |name: &str| -> Result<u32> {
        let x = req(name)?;
        if x.fract() != 0.0 || !(1.0..=1e6).contains(&x) {
            return Err(err(format!("field camera.{name} = {x} is not a positive image size")));
        }
        Ok(x as u32)
    };
    let intrinsics = Intrinsics {
        width: size("w")?,
        height: size("h")?,
        fx: req("fx")? as f32,
        fy: req("fy")? as f32,
        cx: req("cx")? as f32,
        cy: req("cy")? as f32,
    };
    intrinsics.validate().map_err(|e| err(e.to_string()))?;
    let scale = num("scale")?.map(|s| s as f32);
    if let Some(s) = scale {
        if s <= 0.0 {
            return Err(err(format!("field camera.scale = {s} must be positive")));
        }
    }
    let fps = match v.get("fps").or_else(|| cam.get("fps")) {
        None | Some(serde_json::Value::Null) => None,
        Some(x) => match x.as_f64() {
            Some(f) if f.is_finite() && f > 0.0 => Some(f),
            _ => return Err(err("field fps is not a positive number".into())),
        },
    };
    Ok(CamParams { intrinsics, scale, fps })
}

/// Reads the intrinsics of a `cam_params.json` (the HDR / NICE-SLAM layout's camera file).
/// Errors name the file and the field.
pub fn read_intrinsics(path: &Path) -> Result<Intrinsics> {
    read_cam_params(path).map(|c| c.intrinsics)
}

/// Reads a `traj.txt`: one row-major camera-to-world 4x4 matrix (OpenCV axes) per line,
/// trailing blank lines ignored. A malformed line is an error naming the file and the line.
pub fn read_trajectory(path: &Path) -> Result<Vec<Pose>> {
    let text = read_text(path)?;
    let lines: Vec<&str> = text.trim_end().lines().collect();
    lines
        .iter()
        .enumerate()
        .map(|(i, l)| {
            pose_from_16(l).map_err(|reason| Error::Sequence {
                path: path.to_path_buf(),
                reason: format!("line {}: {reason}", i + 1),
            })
        })
        .collect()
}

/// The size of an image from its header, without decoding the pixels.
fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::image_dimensions(path).map_err(|e| match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => Error::Image {
            path: path.to_path_buf(),
            reason: format!("cannot read header: {other}"),
        },
    })
}

/// Names of the entries of a folder, naming it in the error.
fn list_dir(path: &Path) -> Result<Vec<String>> {
    let rd = std::fs::read_dir(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| Error::io(path, e))?;
        if let Some(name) = entry.file_name().to_str() {
            out.push(name.to_string());
        }
    }
    Ok(out)
}
