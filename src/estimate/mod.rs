//! The material estimator's numerical core: from frames to observed radiance, irradiance
//! and albedo. No IO, no threads of its own (rayon data-parallel loops only).
//!
//! The chain, one module per step:
//! 1. [`element`]: the surface elements (mesh triangles, split into cells of at most
//!    [`ElementOptions::max_edge`]) that every quantity is kept per.
//! 2. [`observe`]: a frame's pixels cast into the mesh, giving [`Observation`]s of the
//!    radiance leaving front faces, with every dropped pixel counted by reason.
//! 3. [`radiance`]: the [`RadianceField`], robust running statistics per element (one
//!    frame = one sample), with a diffuse estimate that keeps highlights and grazing views
//!    out.
//! 4. [`irradiance`]: Monte Carlo irradiance per element against the radiance field, as a
//!    sparse operator of cached ray hits: re-gathering after the field changes casts no ray.
//!    A radiosity step fills unobserved elements (`L = rho / pi E`).
//! 5. [`albedo`]: `rho = pi L_diffuse / E` per element and per object, with confidences
//!    and emitter flags (apparent albedo above 1).
//!    [`unobserved`]: the fixed point of albedo and the unobserved surfaces' solved light;
//!    [`inferred`]: light no frame saw, inferred from what the observed surfaces need.
//! 6. [`brdf_fit`]: per-object roughness and specular amount from the view-dependent
//!    (element-centred) residual, with the supplement's importance-sampled estimator of
//!    `I_nd` over a bounded reservoir of observations with cached rays.

pub mod albedo;
pub mod brdf_fit;
pub mod coverage;
pub mod element;
pub mod inferred;
pub mod irradiance;
pub mod observe;
pub mod radiance;
pub mod snapshot;
pub mod unobserved;

pub use albedo::{confidence_taper, estimate_albedo, AlbedoOptions, AlbedoReport, ElementAlbedo, ObjectAlbedo};
pub use element::{ElementOptions, SurfaceElements};
pub use inferred::{infer_light, solve_clipped_emission, InferOptions, InferredEmitter, LightBalance};
pub use irradiance::{ElementIrradiance, Fill, FilledGather, IrradianceOperator, IrradianceOptions};
pub use observe::{
    observe_frame, observe_planned, observe_planned_mixed, BandLayout, BandOptions, ClippedHit, FrameObservations,
    MaskBox, MixedPart, MixedPixel, Observation, ObserveCounts, ObserveOptions, PixelPlan, PlanLayout,
};
pub use radiance::{DiffuseEstimate, ElementRadiance, FrameSample, ObjectRadiance, RadianceField, RadianceOptions};
pub use unobserved::{solve_unobserved, UnobservedOptions, UnobservedSolution};
