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
use crate::snapshot::{CameraView, MaterialSnapshot, ObjectEstimate};
use crate::up::UpDirection;
use crate::{Result, Rgb};

/// What the exporters write: an estimate as published (a [`MaterialSnapshot`], or its files
/// read back) on its mesh, with the capture's camera and up direction when known.
#[derive(Clone, Copy, Debug)]
pub struct ExportInput<'a> {
    /// The mesh the estimate is defined on.
    pub mesh: &'a Mesh,
    /// Linear albedo per mesh vertex.
    pub vertex_albedo: &'a [Rgb],
    /// Per object, as published.
    pub objects: &'a [ObjectEstimate],
    /// The camera both exports carry (glTF `cameras[0]`, the Mitsuba sensor).
    pub view: Option<&'a CameraView>,
    /// The capture's up direction (the glTF's root rotation; the Mitsuba fallback sensor).
    pub up: Option<&'a UpDirection>,
}

impl<'a> From<&'a MaterialSnapshot> for ExportInput<'a> {
    fn from(s: &'a MaterialSnapshot) -> Self {
        ExportInput {
            mesh: &s.mesh,
            vertex_albedo: &s.vertex_albedo,
            objects: &s.objects,
            view: s.view.as_ref(),
            up: s.up.as_ref(),
        }
    }
}

/// Writes `materials.glb` and the Mitsuba scene folder `mitsuba/` of an estimate into `dir`
/// (the scene's XML after its meshes).
pub fn write_exports(dir: &Path, input: &ExportInput) -> Result<()> {
    gltf::write_glb(&dir.join("materials.glb"), input)?;
    mitsuba::write_scene(&dir.join("mitsuba"), input)
}
