//! matfusion: online estimation of surface materials from HDR frames of a room capture.
//!
//! The crate is layered; each layer uses only those below it (`ARCHITECTURE.md` has the
//! code map and the invariants):
//! - the **numerical core**, no IO and no threads of its own: [`camera`], [`mesh`],
//!   [`frame`], [`rng`], [`color`], [`stats`], [`sampling`], [`brdf`], [`raycast`],
//!   [`estimate`] (the estimator), [`snapshot`] (what it publishes), [`up`] (the capture's
//!   up direction), [`render`] (the reference path tracer) and [`eval`] (image metrics);
//! - the **edges** that read and write files: [`io`] (meshes, images, sequences, the live
//!   wire format, published estimates), [`scene`] and [`synth`] (scene descriptions and
//!   ground-truth sequences), [`export`] (glTF, Mitsuba);
//! - the threaded [`pipeline`] that runs a sequence or a live stream through the estimator
//!   and publishes snapshots, and [`live`], its TCP input;
//! - [`app`]: the commands as library functions, which the command line calls.
//!
//! Conventions (fixed for the whole crate):
//! - radiance is linear RGB, scene-referred, W sr^-1 m^-2 per channel;
//! - world units are metres; poses are camera-to-world with OpenCV camera axes
//!   (x right, y down, z forward); pixel centres sit at integer coordinates;
//! - roughness is perceptual: the GGX width is `alpha = roughness^2`.

pub mod app;
pub mod brdf;
pub mod camera;
pub mod color;
pub mod error;
pub mod estimate;
pub mod eval;
pub mod export;
pub mod frame;
pub mod io;
pub mod live;
pub mod mesh;
pub mod pipeline;
pub mod raycast;
pub mod render;
pub mod rng;
pub mod sampling;
pub mod scene;
pub mod shapes;
pub mod snapshot;
pub mod stats;
pub mod synth;
pub mod up;
#[cfg(feature = "rerun")]
pub mod viewer;

pub use error::{Error, Result};

/// Linear, scene-referred RGB radiance (or irradiance, or albedo, as the name of the
/// binding says). A plain alias so that glam's arithmetic applies.
pub type Rgb = glam::Vec3;
