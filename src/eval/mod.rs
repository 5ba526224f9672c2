//! Image-quality evaluation: numerical metrics that compare a rendered or estimated image
//! with a reference. Part of the numerical core: no IO, no threads of its own (rayon only
//! inside data-parallel loops); the error-map PNGs and reports are written by `io::image`
//! and `app::report`.
//!
//! - [`flip`]: NVIDIA FLIP, LDR-FLIP and HDR-FLIP, checked against the reference
//!   implementation (`flip-evaluator` 1.7) on committed fixtures.
//! - [`metrics`]: L2 of linear radiance, the three metrics of a frame, statistics over
//!   frames, and the comparison of two test sets (improvement counts, largest
//!   improvements and deteriorations).
//! - [`display`]: tone mapping for display, normalisation of L2 maps, side-by-side strips.
//! - [`magma`]: the magma colour map for showing error maps.
//! - [`noise`]: the relative pixel noise of captured frames, from the frames alone.

pub mod display;
pub mod flip;
pub mod magma;
pub mod metrics;
pub mod noise;

pub use flip::{
    hdr_flip, ldr_flip, EvalError, ExposureRange, FlipOptions, FlipResult, ToneMapper, DEFAULT_PIXELS_PER_DEGREE,
};
pub use metrics::{compare, frame_metrics, l2, stats, Comparison, FrameChange, FrameMetrics, L2Result, Stats};
