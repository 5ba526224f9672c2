//! matfusion: online estimation of surface materials from HDR frames of a room capture.
//!
//! The crate is split into a **numerical core** that does no IO and spawns no
//! threads ([`camera`], [`mesh`], [`frame`], [`rng`], [`sampling`], [`brdf`],
//! [`raycast`], [`render`], [`eval`]) and the **edges** that read and write files
//! ([`io`], [`scene`], [`synth`], [`evaluate`]), with the threaded [`pipeline`] that replays a sequence
//! through the estimator and [`publish`], which writes its material snapshots. See `ARCHITECTURE.md` for the code map.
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
#[cfg(feature = "rerun")]
pub mod viewer;
pub mod mesh;
pub mod pipeline;
pub mod raycast;
pub mod render;
pub mod rng;
pub mod sampling;
pub mod scene;
pub mod snapshot;
pub mod stats;
pub mod synth;

pub use error::{Error, Result};

/// Linear, scene-referred RGB radiance (or irradiance, or albedo, as the name of the
/// binding says). A plain alias so that glam's arithmetic applies.
pub type Rgb = glam::Vec3;
