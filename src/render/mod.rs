//! Rendering with a material model: the reference path tracer, shared by the ground-truth
//! synthesis (`matfusion synth`), the cross-check against Mitsuba, and (later) novel views
//! and relighting with estimated materials. Numerical core: no IO; rayon for pixels only.

pub mod edit;
pub mod estimated;
pub mod pathtracer;

pub use pathtracer::{PathTracer, RenderSettings, RenderStats, ShadedScene, SurfaceMaterial};
