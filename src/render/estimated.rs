//! The estimated scene as a path tracer sees it: the published materials of a run bound to
//! its mesh, with the emitters it detected as the only lights (their estimated radiance)
//! and every other surface reflecting with its estimated albedo and lobe, so that light
//! bounces through the estimate as it bounced through the room. Also the source paper's
//! baseline: the diffuse reconstruction of the same run (no lobe, the albedo a diffuse-only
//! estimator reports). Numerical core: no IO.

use crate::brdf::DisneyBrdf;
use crate::mesh::Mesh;
use crate::render::SurfaceMaterial;
use crate::snapshot::ObjectEstimate;
use crate::Rgb;

/// Albedo given to objects the estimate has none for (never observed, not emitters): a
/// mid grey, so that they still pass light on.
pub const UNKNOWN_ALBEDO: f32 = 0.5;

/// Which reconstruction to render.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reconstruction {
    /// The estimate: per-vertex albedo and each object's roughness and specular lobe.
    Full,
    /// The diffuse-only baseline: no lobe anywhere, every object's albedo scaled to its
    /// [`ObjectEstimate::apparent_albedo`] (the lobe's mean left in, as a diffuse-only
    /// estimator would report it).
    DiffuseOnly,
}

/// Materials per object id and the per-vertex albedo to render with.
#[derive(Clone, Debug)]
pub struct EstimatedMaterials {
    objects: Vec<(u32, SurfaceMaterial)>,
    /// Per mesh vertex, linear.
    pub vertex_albedo: Vec<Rgb>,
}

impl EstimatedMaterials {
    /// Binds `objects` (as published) and the published per-vertex albedo to `mesh`.
    /// `vertex_albedo` must have one entry per mesh vertex (else `Err` with both counts).
    pub fn new(
        mesh: &Mesh,
        objects: &[ObjectEstimate],
        vertex_albedo: &[Rgb],
        which: Reconstruction,
    ) -> Result<Self, String> {
        if vertex_albedo.len() != mesh.positions.len() {
            return Err(format!(
                "the albedo has {} vertices, the mesh {}",
                vertex_albedo.len(),
                mesh.positions.len()
            ));
        }
        let by_id: std::collections::HashMap<u32, &ObjectEstimate> = objects.iter().map(|o| (o.id, o)).collect();
        let rgb = |a: Option<[f32; 3]>| a.map(Rgb::from_array);
        let materials: Vec<(u32, SurfaceMaterial)> = mesh
            .object_ids()
            .into_iter()
            .map(|id| {
                let m = by_id.get(&id);
                let emission = m
                    .filter(|o| o.emitter)
                    .and_then(|o| rgb(o.emission))
                    .unwrap_or(Rgb::ZERO);
                let (albedo, roughness, specular) = match m {
                    Some(o) if !o.emitter => {
                        let albedo = rgb(o.albedo).unwrap_or(Rgb::splat(UNKNOWN_ALBEDO));
                        match which {
                            Reconstruction::Full if !o.diffuse_only => (albedo, o.roughness, o.specular),
                            Reconstruction::Full => (albedo, 1.0, 0.0),
                            Reconstruction::DiffuseOnly => (rgb(o.apparent_albedo).unwrap_or(albedo), 1.0, 0.0),
                        }
                    }
                    Some(_) => (Rgb::ZERO, 1.0, 0.0),
                    None => (Rgb::splat(UNKNOWN_ALBEDO), 1.0, 0.0),
                };
                let brdf = DisneyBrdf {
                    albedo: albedo.clamp(Rgb::ZERO, Rgb::ONE),
                    roughness: roughness.clamp(0.0, 1.0),
                    specular: specular.clamp(0.0, 1.0),
                };
                (id, SurfaceMaterial { brdf, emission })
            })
            .collect();

        // Per-vertex albedo: the published one, scaled per object for the baseline (apparent
        // over lobe-corrected albedo); objects without an albedo get their material's.
        let scale_of = |id: u32| -> Option<Rgb> {
            let o = by_id.get(&id)?;
            match which {
                Reconstruction::Full => Some(Rgb::ONE),
                Reconstruction::DiffuseOnly => {
                    let (a, p) = (rgb(o.albedo)?, rgb(o.apparent_albedo)?);
                    Some(Rgb::from_array([0, 1, 2].map(|k| {
                        if a[k] > 0.0 {
                            p[k] / a[k]
                        } else {
                            1.0
                        }
                    })))
                }
            }
        };
        let mut out = vertex_albedo.to_vec();
        let mut done = vec![false; out.len()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let id = mesh.face_object[t];
            let has_albedo = by_id.get(&id).is_some_and(|o| o.albedo.is_some());
            for &v in tri {
                let v = v as usize;
                if done[v] {
                    continue;
                }
                done[v] = true;
                out[v] = if has_albedo {
                    (out[v] * scale_of(id).unwrap_or(Rgb::ONE)).clamp(Rgb::ZERO, Rgb::ONE)
                } else {
                    materials
                        .iter()
                        .find(|(i, _)| *i == id)
                        .map_or(Rgb::splat(UNKNOWN_ALBEDO), |(_, m)| m.brdf.albedo)
                };
            }
        }
        Ok(EstimatedMaterials {
            objects: materials,
            vertex_albedo: out,
        })
    }

    /// Applies a scene edit ([`crate::render::edit`]): the estimated emitters' radiance
    /// scaled, the virtual objects and lights appended to `mesh` (which must be the mesh
    /// this was made for) with their materials and albedo.
    pub fn apply_edit(&mut self, mesh: &mut Mesh, edit: crate::render::edit::EditParts) {
        for (_, m) in &mut self.objects {
            m.emission *= edit.emitter_scale;
        }
        for (id, part, material) in edit.parts {
            mesh.append(&part);
            self.vertex_albedo
                .extend(std::iter::repeat_n(material.brdf.albedo, part.positions.len()));
            self.objects.push((id, material));
        }
    }

    /// The material of object `id` (for [`crate::render::ShadedScene::new`]).
    pub fn material(&self, id: u32) -> Option<SurfaceMaterial> {
        self.objects.iter().find(|(i, _)| *i == id).map(|(_, m)| *m)
    }
}
