//! Scene edits for relighting: virtual objects and virtual lights placed into an estimated
//! scene, and the estimated lights dimmed or switched off, as in the source paper's
//! supplement (Figure 7). Numerical core: the edit is data; PLY files it names are read by
//! the caller.
//!
//! # The scene-edit file (JSON)
//! ```json
//! {
//!   "version": 1,
//!   "emitter_scale": 1.0,
//!   "objects": [
//!     {"name": "chrome ball", "shape": {"type": "sphere", "center": [2.0, 1.5, 0.3], "radius": 0.3},
//!      "albedo": [0.9, 0.9, 0.9], "roughness": 0.2, "specular": 1.0}
//!   ],
//!   "lights": [
//!     {"name": "spot", "shape": {"type": "quad", "origin": [1, 1, 2.7], "edge_u": [0, 0.3, 0], "edge_v": [0.3, 0, 0]},
//!      "emission": [40, 35, 30]}
//!   ]
//! }
//! ```
//! - `objects`: shapes with a material. `shape` is one of the scene format's shapes
//!   (`quad` {origin, edge_u, edge_v}, `box` {min, max, inward?}, `sphere` {center, radius,
//!   subdivisions?}, `mesh` {path: a PLY, relative to the edit file}); `albedo` (linear,
//!   default 0.5 grey), `roughness` (perceptual, default 1), `specular` (F0 = 0.08 x
//!   specular, default 0). An object may also emit (`emission`).
//! - `lights`: shapes that emit `emission` (linear radiance from their front side: a quad's
//!   `edge_u x edge_v`, a sphere's outside); they reflect nothing.
//! - `emitter_scale`: factor on every emitter the estimate detected (0 switches the room's
//!   own lights off; default 1).
//!
//! Virtual objects get object ids above the scene's largest, in file order (objects, then
//! lights).

use std::path::PathBuf;

use serde::Deserialize;

use crate::brdf::DisneyBrdf;
use crate::mesh::Mesh;
use crate::render::SurfaceMaterial;
use crate::shapes::{shape_mesh, ShapeDesc};
use crate::Rgb;

/// A scene-edit file (module docs).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneEdit {
    /// Format version (1).
    #[serde(default = "one")]
    pub version: u32,
    /// Factor on the estimated emitters' radiance.
    #[serde(default = "one_f")]
    pub emitter_scale: f32,
    /// Virtual objects.
    #[serde(default)]
    pub objects: Vec<VirtualObject>,
    /// Virtual lights.
    #[serde(default)]
    pub lights: Vec<VirtualLight>,
}

fn one() -> u32 {
    1
}
fn one_f() -> f32 {
    1.0
}

/// A virtual object with a material.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualObject {
    /// Name (reported only).
    #[serde(default)]
    pub name: String,
    /// Geometry.
    pub shape: ShapeDesc,
    /// Diffuse albedo, linear (default 0.5 grey).
    #[serde(default)]
    pub albedo: Option<[f32; 3]>,
    /// Perceptual roughness (default 1).
    #[serde(default)]
    pub roughness: Option<f32>,
    /// Specular amount (default 0).
    #[serde(default)]
    pub specular: Option<f32>,
    /// Emitted radiance (default none).
    #[serde(default)]
    pub emission: Option<[f32; 3]>,
}

/// A virtual light: an emitting shape.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualLight {
    /// Name (reported only).
    #[serde(default)]
    pub name: String,
    /// Geometry.
    pub shape: ShapeDesc,
    /// Emitted radiance, linear.
    pub emission: [f32; 3],
}

/// What applying an edit adds: per new object id, its mesh and material.
#[derive(Clone, Debug)]
pub struct EditParts {
    /// (object id, mesh with that id on every face, material).
    pub parts: Vec<(u32, Mesh, SurfaceMaterial)>,
    /// Factor on the estimated emitters.
    pub emitter_scale: f32,
}

impl SceneEdit {
    /// Checks the values (finite, in range) and names the offending entry.
    pub fn validate(&self) -> Result<(), String> {
        if self.version != 1 {
            return Err(format!("version {} (this build reads version 1)", self.version));
        }
        if !(self.emitter_scale.is_finite() && self.emitter_scale >= 0.0) {
            return Err(format!(
                "emitter_scale = {} must be finite and >= 0",
                self.emitter_scale
            ));
        }
        for (i, o) in self.objects.iter().enumerate() {
            let unit = |v: Option<f32>, what: &str| match v {
                Some(x) if !(0.0..=1.0).contains(&x) => Err(format!("objects[{i}].{what} = {x} is not in [0, 1]")),
                _ => Ok(()),
            };
            unit(o.roughness, "roughness")?;
            unit(o.specular, "specular")?;
            if let Some(a) = o.albedo {
                if a.iter().any(|x| !(0.0..=1.0).contains(x)) {
                    return Err(format!("objects[{i}].albedo = {a:?} is not in [0, 1]"));
                }
            }
            if let Some(e) = o.emission {
                if e.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                    return Err(format!("objects[{i}].emission = {e:?} must be finite and >= 0"));
                }
            }
        }
        for (i, l) in self.lights.iter().enumerate() {
            if l.emission.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(format!(
                    "lights[{i}].emission = {:?} must be finite and >= 0",
                    l.emission
                ));
            }
        }
        Ok(())
    }

    /// PLY files the edit names (`mesh` shapes), for the caller to read, in the order
    /// [`Self::parts`] asks for them.
    pub fn mesh_paths(&self) -> Vec<PathBuf> {
        self.objects
            .iter()
            .map(|o| &o.shape)
            .chain(self.lights.iter().map(|l| &l.shape))
            .filter_map(|s| match s {
                ShapeDesc::Mesh { path } => Some(path.clone()),
                _ => None,
            })
            .collect()
    }

    /// The meshes and materials to add, ids from `first_id` on; `meshes` holds the meshes
    /// of [`Self::mesh_paths`], read by the caller, in that order.
    pub fn parts(&self, first_id: u32, meshes: &[Mesh]) -> Result<EditParts, String> {
        self.validate()?;
        let mut loaded = meshes.iter();
        let mut build = |shape: &ShapeDesc, id: u32, what: &str| -> Result<Mesh, String> {
            match shape {
                ShapeDesc::Mesh { path } => {
                    let m = loaded
                        .next()
                        .ok_or_else(|| format!("{what}: mesh {} was not read", path.display()))?;
                    let mut m = m.clone();
                    m.face_object.iter_mut().for_each(|o| *o = id);
                    Ok(m)
                }
                s => shape_mesh(s, id).map_err(|e| format!("{what}: {e}")),
            }
        };
        let mut parts = Vec::new();
        let mut id = first_id;
        for (i, o) in self.objects.iter().enumerate() {
            let mesh = build(&o.shape, id, &format!("objects[{i}]"))?;
            let brdf = DisneyBrdf {
                albedo: Rgb::from_array(o.albedo.unwrap_or([0.5; 3])),
                roughness: o.roughness.unwrap_or(1.0),
                specular: o.specular.unwrap_or(0.0),
            };
            let emission = Rgb::from_array(o.emission.unwrap_or([0.0; 3]));
            parts.push((id, mesh, SurfaceMaterial { brdf, emission }));
            id += 1;
        }
        for (i, l) in self.lights.iter().enumerate() {
            let mesh = build(&l.shape, id, &format!("lights[{i}]"))?;
            let brdf = DisneyBrdf {
                albedo: Rgb::ZERO,
                roughness: 1.0,
                specular: 0.0,
            };
            parts.push((
                id,
                mesh,
                SurfaceMaterial {
                    brdf,
                    emission: Rgb::from_array(l.emission),
                },
            ));
            id += 1;
        }
        Ok(EditParts {
            parts,
            emitter_scale: self.emitter_scale,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_example_and_assigns_ids_in_order() {
        let text = r#"{
          "version": 1, "emitter_scale": 0.5,
          "objects": [{"name": "ball", "shape": {"type": "sphere", "center": [2.0, 1.5, 0.3], "radius": 0.3},
                       "albedo": [0.9, 0.9, 0.9], "roughness": 0.2, "specular": 1.0}],
          "lights": [{"name": "spot", "shape": {"type": "quad", "origin": [1, 1, 2.7], "edge_u": [0, 0.3, 0], "edge_v": [0.3, 0, 0]},
                      "emission": [40, 35, 30]}]
        }"#;
        let e: SceneEdit = serde_json::from_str(text).unwrap();
        let p = e.parts(20, &[]).unwrap();
        assert_eq!(p.emitter_scale, 0.5);
        assert_eq!(p.parts.len(), 2);
        assert_eq!(p.parts[0].0, 20);
        assert_eq!(p.parts[1].0, 21);
        assert!(p.parts[0].1.face_object.iter().all(|&o| o == 20));
        assert_eq!(p.parts[0].2.brdf.roughness, 0.2);
        assert_eq!(p.parts[1].2.emission, Rgb::new(40.0, 35.0, 30.0));
        assert_eq!(p.parts[1].2.brdf.albedo, Rgb::ZERO);
    }

    #[test]
    fn bad_values_are_named() {
        let e: SceneEdit = serde_json::from_str(
            r#"{"objects": [{"shape": {"type": "sphere", "center": [0,0,0], "radius": 1}, "roughness": 1.5}]}"#,
        )
        .unwrap();
        let err = e.parts(1, &[]).unwrap_err();
        assert!(err.contains("objects[0].roughness"), "{err}");
        let e: SceneEdit = serde_json::from_str(
            r#"{"lights": [{"shape": {"type": "sphere", "center": [0,0,0], "radius": 1}, "emission": [1, -1, 0]}]}"#,
        )
        .unwrap();
        assert!(e.parts(1, &[]).unwrap_err().contains("lights[0].emission"));
        assert!(
            serde_json::from_str::<SceneEdit>(r#"{"lamps": []}"#).is_err(),
            "unknown fields are refused"
        );
    }
}
