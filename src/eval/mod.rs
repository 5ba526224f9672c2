//! Image-quality evaluation: numerical metrics that compare a rendered or estimated image
//! with a reference. Part of the numerical core: no IO, no threads of its own (rayon only
//! inside data-parallel loops). Writers of their outputs (error-map PNGs) live in
//! [`crate::io::image`].
//!
//! - [`flip`]: NVIDIA FLIP, LDR-FLIP and HDR-FLIP, checked against the reference
//!   implementation (`flip-evaluator` 1.7) on committed fixtures.
//! - [`magma`]: the magma colour map for showing error maps.

pub mod flip;
pub mod magma;

pub use flip::{
    hdr_flip, ldr_flip, EvalError, ExposureRange, FlipOptions, FlipResult, ToneMapper, DEFAULT_PIXELS_PER_DEGREE,
};
