//! Building a [`Scene`] from its description: every field validated (errors name the
//! field), the parts' meshes merged, materials and cameras made.

use std::collections::BTreeSet;
use std::path::Path;

use glam::Vec3;

use super::{cameras, shape_mesh_tessellated, v3, ObjectMaterial, Scene, SceneDesc, ShapeDesc};
use crate::brdf::DisneyBrdf;
use crate::camera::Intrinsics;
use crate::error::Error;
use crate::mesh::Mesh;

/// Why a description does not build: a fault of the description (in words, naming the
/// field), or an error of a file it names.
pub(super) enum BuildError {
    /// The description is at fault.
    Msg(String),
    /// Reading a file it names failed.
    Lib(Error),
}

impl From<String> for BuildError {
    fn from(s: String) -> Self {
        BuildError::Msg(s)
    }
}

impl SceneDesc {
    /// The camera's intrinsics, validated.
    fn intrinsics(&self) -> Result<Intrinsics, BuildError> {
        let c = &self.camera;
        let k = match (c.fov_x_deg, c.fx) {
            (Some(fov), None) => {
                if !(fov > 0.0 && fov < 180.0) {
                    return Err(format!("camera.fov_x_deg = {fov} is not in (0, 180)").into());
                }
                Intrinsics::from_fov_x(c.width, c.height, fov)
            }
            (None, Some(fx)) => Intrinsics {
                width: c.width,
                height: c.height,
                fx,
                fy: c.fy.unwrap_or(fx),
                cx: c.cx.unwrap_or((c.width as f32 - 1.0) * 0.5),
                cy: c.cy.unwrap_or((c.height as f32 - 1.0) * 0.5),
            },
            _ => return Err("camera: give exactly one of fov_x_deg or fx".to_string().into()),
        };
        k.validate().map_err(|e| format!("camera: {e}"))?;
        Ok(k)
    }

    /// The scene, with `base` the folder mesh paths are relative to.
    pub(super) fn build(&self, base: &Path) -> Result<Scene, BuildError> {
        if self.version != 1 {
            return Err(format!("version {} is not supported (expected 1)", self.version).into());
        }
        let intrinsics = self.intrinsics()?;
        let mut ids = BTreeSet::new();
        let mut mesh = Mesh::default();
        let mut materials = Vec::new();
        for (i, o) in self.objects.iter().enumerate() {
            let field = format!("objects[{i}] (id {})", o.id);
            if !ids.insert(o.id) {
                return Err(format!("{field}: duplicate object id").into());
            }
            let part = match &o.shape {
                ShapeDesc::Mesh { path } => {
                    let p = base.join(path);
                    let mut m = crate::io::ply::read_ply(&p).map_err(BuildError::Lib)?;
                    m.face_object.iter_mut().for_each(|f| *f = o.id);
                    m
                }
                shape => {
                    shape_mesh_tessellated(shape, o.id, self.max_edge_m).map_err(|e| format!("{field}.shape: {e}"))?
                }
            };
            mesh.append(&part);
            let emission = o.emission.map(v3).unwrap_or(Vec3::ZERO);
            let default_albedo = if o.emission.is_some() { [0.0; 3] } else { [0.5; 3] };
            let albedo = v3(o.albedo.unwrap_or(default_albedo));
            let roughness = o.roughness.unwrap_or(1.0);
            let specular = o.specular.unwrap_or(0.0);
            if !albedo.is_finite() || albedo.min_element() < 0.0 || albedo.max_element() > 1.0 {
                return Err(format!("{field}.albedo {albedo} must lie in [0, 1]").into());
            }
            if !(0.0..=1.0).contains(&roughness) {
                return Err(format!("{field}.roughness {roughness} must lie in [0, 1]").into());
            }
            if !(0.0..=1.0).contains(&specular) {
                return Err(format!("{field}.specular {specular} must lie in [0, 1]").into());
            }
            if !emission.is_finite() || emission.min_element() < 0.0 {
                return Err(format!("{field}.emission must be finite and non-negative").into());
            }
            materials.push(ObjectMaterial {
                id: o.id,
                name: if o.name.is_empty() {
                    format!("object_{}", o.id)
                } else {
                    o.name.clone()
                },
                brdf: DisneyBrdf {
                    albedo,
                    roughness,
                    specular,
                },
                emission,
            });
        }
        if mesh.triangles.is_empty() {
            return Err("the scene has no geometry".to_string().into());
        }
        materials.sort_by_key(|m| m.id);
        let normals = mesh.normals.as_ref().map(|_| flat_part_normals(&mesh));
        let mesh = Mesh::new(mesh.positions, normals, mesh.triangles, Some(mesh.face_object))
            .map_err(|e| format!("geometry: {e}"))?;
        let trajectory = cameras(&self.trajectory, intrinsics).map_err(|e| format!("trajectory: {e}"))?;
        let holdout = match &self.holdout {
            Some(h) => cameras(h, intrinsics).map_err(|e| format!("holdout: {e}"))?,
            None => Vec::new(),
        };
        if !matches!(self.render.precision.as_str(), "half" | "float") {
            return Err(format!(
                "render.precision {:?} must be \"half\" or \"float\"",
                self.render.precision
            )
            .into());
        }
        Ok(Scene {
            name: self.name.clone(),
            mesh,
            materials,
            trajectory,
            holdout,
            render: self.render.clone(),
        })
    }
}

/// The mesh's vertex normals with the zero ones (parts without normals) replaced by their
/// faces' common normal where every face around the vertex has it (planar parts), so that a
/// renderer reading the PLY shades them as they are; zero (flat, see
/// [`Mesh::shading_normal`]) where the faces disagree (a faceted sphere).
fn flat_part_normals(mesh: &Mesh) -> Vec<Vec3> {
    let given = mesh.normals.clone().unwrap_or_default();
    let mut common: Vec<Option<Vec3>> = vec![None; mesh.positions.len()];
    let mut agree = vec![true; mesh.positions.len()];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let ng = mesh.face_normal(t);
        for &v in tri {
            let v = v as usize;
            match common[v] {
                None => common[v] = Some(ng),
                Some(c) if c.dot(ng) < 0.999_99 => agree[v] = false,
                Some(_) => {}
            }
        }
    }
    given
        .iter()
        .enumerate()
        .map(|(v, &n)| match (n == Vec3::ZERO, common[v]) {
            (true, Some(c)) if agree[v] => c,
            _ => n,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::shape_mesh;
    use super::*;

    /// A smooth sphere carries radial vertex normals; in the scene's mesh the planar parts
    /// then get their face normal per vertex, a faceted sphere zero (flat).
    #[test]
    fn smooth_spheres_carry_radial_normals_and_planar_parts_their_faces() {
        let c = [1.0, 2.0, 3.0];
        let sphere = |smooth| ShapeDesc::Sphere {
            center: c,
            radius: 0.5,
            subdivisions: 1,
            smooth,
        };
        let m = shape_mesh(&sphere(true), 3).unwrap();
        let ns = m.normals.as_ref().unwrap();
        for (p, n) in m.positions.iter().zip(ns) {
            assert!((*n - (*p - Vec3::from(c)).normalize()).length() < 1e-5);
        }
        assert!(shape_mesh(&sphere(false), 3).unwrap().normals.is_none());
        let quad = ShapeDesc::Quad {
            origin: [0.0; 3],
            edge_u: [1.0, 0.0, 0.0],
            edge_v: [0.0, 1.0, 0.0],
        };
        let mut all = shape_mesh(&quad, 1).unwrap();
        let faceted = shape_mesh(&sphere(false), 2).unwrap();
        let (nq, nf) = (all.positions.len(), faceted.positions.len());
        all.append(&faceted);
        all.append(&m);
        let filled = flat_part_normals(&all);
        assert!(filled[..nq].iter().all(|n| *n == Vec3::Z));
        assert!(filled[nq..nq + nf].iter().all(|n| *n == Vec3::ZERO));
        assert_eq!(&filled[nq + nf..], &ns[..]);
    }
}
