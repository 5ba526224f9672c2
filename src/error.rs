//! The library's error type. Every variant that comes from user data names the file
//! (and where it applies the frame, line or field) and what was wrong with it.

use std::path::PathBuf;

/// Errors of the library. Library code never panics on user data; it returns one of these.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An operating-system error while reading or writing `path`.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A mesh file that could not be used.
    #[error("mesh {path}: {reason}")]
    Mesh {
        /// The mesh file.
        path: PathBuf,
        /// What was wrong, in words.
        reason: String,
    },
    /// An image (frame, depth map) that could not be decoded or has the wrong shape.
    #[error("image {path}: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// A sequence folder, or one of its index files, that could not be used.
    #[error("sequence {path}: {reason}")]
    Sequence {
        /// The sequence folder or the index file (traj.txt, rgb.txt, ...).
        path: PathBuf,
        /// What was wrong; names the line or frame where it applies.
        reason: String,
    },
    /// A scene description (JSON) that could not be used.
    #[error("scene {path}: {reason}")]
    Scene {
        /// The scene file.
        path: PathBuf,
        /// What was wrong; names the field where it applies.
        reason: String,
    },
    /// A message of the live wire format ([`crate::io::wire`]) that could not be used.
    #[error("wire {peer}: {reason}")]
    Wire {
        /// Who sent it (peer address) and, where known, the frame.
        peer: String,
        /// What was wrong.
        reason: String,
    },
    /// A frame whose image size differs from the size its sequence's intrinsics give.
    #[error("image {path}: frame {frame} is {width}x{height}, the sequence's intrinsics say {expected_width}x{expected_height}")]
    FrameSize {
        /// The frame's image file.
        path: PathBuf,
        /// The frame's index in its sequence.
        frame: usize,
        /// The image's width.
        width: u32,
        /// The image's height.
        height: u32,
        /// The width the intrinsics give.
        expected_width: u32,
        /// The height the intrinsics give.
        expected_height: u32,
    },
    /// A stage thread of the pipeline panicked (a bug, never bad input): the run's outputs
    /// are those already written.
    #[error("pipeline stage {stage} panicked")]
    StagePanicked {
        /// The stage.
        stage: &'static str,
    },
    /// A thread pool could not be created.
    #[error("thread pool: {0}")]
    ThreadPool(String),
    /// A run ended without publishing a snapshot.
    #[error("no snapshot was published")]
    NoSnapshot,
    /// Invalid arguments to a core routine (for example a non-rigid pose).
    #[error("invalid input: {0}")]
    Invalid(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Wraps an IO error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
