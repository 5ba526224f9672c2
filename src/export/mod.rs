//! Exports of an estimate for other renderers: glTF 2.0 binary ([`gltf`], `materials.glb`)
//! and a Mitsuba 3 scene ([`mitsuba`], `mitsuba/`). Every published snapshot writes both,
//! and `matfusion export` writes them again from a run's published files.
//!
//! Above [`crate::render`] (the Mitsuba scene holds exactly the materials that
//! [`crate::render::estimated`] renders) and below the pipeline; it reads nothing, and
//! writes each file atomically ([`crate::io::atomic`]).

pub mod gltf;
pub mod mitsuba;

use std::path::Path;

use crate::mesh::Mesh;
use crate::snapshot::{CameraView, ObjectEstimate};
use crate::up::UpDirection;
use crate::{Result, Rgb};

/// Writes `materials.glb` and the Mitsuba scene folder `mitsuba/` of an estimate into `dir`
/// (the scene's XML after its meshes). `view` is the camera both carry, `up` the capture's
/// up direction (the glTF's root rotation; the Mitsuba scene's fallback sensor).
pub fn write_exports(
    dir: &Path,
    mesh: &Mesh,
    vertex_albedo: &[Rgb],
    objects: &[ObjectEstimate],
    view: Option<&CameraView>,
    up: Option<&UpDirection>,
) -> Result<()> {
    gltf::write_glb(&dir.join("materials.glb"), mesh, vertex_albedo, objects, view, up)?;
    mitsuba::write_scene(&dir.join("mitsuba"), mesh, vertex_albedo, objects, view, up)
}
