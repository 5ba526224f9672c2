//! Rendering with a material model: the reference path tracer, shared by the ground-truth
//! synthesis (`matfusion synth`), the cross-check against Mitsuba, and (later) novel views
//! and relighting with estimated materials. Numerical core: no IO; rayon for pixels only.

pub mod edit;
pub mod estimated;
pub mod pathtracer;

pub use pathtracer::{PathTracer, RenderSettings, RenderStats, ShadedScene, SurfaceMaterial};

/// Path vertices at most of a render of an estimate (`render`, `evaluate`, the benches): deep
/// enough that a closed room with bright walls loses well under 1 % of its light (at 6 the
/// sample's held-out view loses about 3 %).
pub const DEFAULT_MAX_DEPTH: u32 = 16;
