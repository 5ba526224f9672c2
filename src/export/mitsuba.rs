//! Mitsuba 3 scene export of a material estimate: `scene.xml` and one PLY per object in
//! `meshes/`, so that a Mitsuba user renders the estimate directly
//! (`mitsuba scene.xml`, or `mi.load_file` from Python).
//!
//! # The mapping
//! - **Geometry**: one `ply` shape per object (`meshes/object_<id>.ply`, binary, the mesh's
//!   own world coordinates in metres) with `face_normals` set: the estimate is defined per
//!   face, shaded flat, as matfusion's path tracer shades it; an object whose vertices all
//!   carry normals in the mesh (a smooth-shaded one) keeps them and is shaded smooth, as
//!   matfusion's path tracer and BRDF fit shade it ([`crate::mesh::Mesh::shading_normal`]).
//! - **Albedo**: each object's PLY carries the per-vertex linear albedo as `float r g b`,
//!   which Mitsuba's PLY loader exposes as the mesh attribute `vertex_color`; the BSDFs read
//!   it through a `mesh_attribute` texture (interpolated over the triangle, as matfusion's
//!   renderer interpolates it). The values are those `matfusion render` uses: the published
//!   per-vertex albedo clamped to `[0, 1]`, objects without an estimate a mid grey
//!   ([`crate::render::estimated::UNKNOWN_ALBEDO`]).
//! - **Diffuse objects** (specular 0): `diffuse` with that reflectance, inside `twosided`.
//! - **Glossy objects**: `principled` with `base_color` the albedo, `roughness` matfusion's
//!   perceptual roughness (both square it to the GGX alpha), `specular` matfusion's amount
//!   (Mitsuba maps it to the index of refraction whose normal-incidence reflectance is
//!   `0.08 specular`, matfusion's `F0`), metallic, sheen, clearcoat, transmission and
//!   specular tint 0; inside `twosided`.
//! - **Emitters**: an `area` emitter with the estimated radiance (front side, the side of
//!   the counter-clockwise winding's normal, as in matfusion) and a black `diffuse` BSDF.
//! - **Camera**: a `perspective` sensor with a box-filtered float32 `hdrfilm`, from the
//!   snapshot's view (the last frame integrated) when it has one; otherwise at the mesh's
//!   bounding-box centre, 90 degrees wide, 640 x 480, looking horizontally with the image
//!   upright when the capture's up is known ([`crate::up`]), along world +z when not. Every sensor
//!   setting is an XML `<default>` parameter that `mitsuba -D name=value` or
//!   `mi.load_file(path, name=value)` overrides: `to_world` (16 numbers, row-major: the
//!   OpenCV camera-to-world pose times `diag(-1, -1, 1, 1)`, Mitsuba's camera looking along
//!   +z with x left and y up), `fov` (horizontal, degrees, `2 atan(W / 2 fx)`), `ppx`,
//!   `ppy` (principal point offsets in film units, `(cx - (W - 1) / 2) / W`), `width`,
//!   `height`, `spp` and `max_depth` (path vertices, the same meaning as
//!   `matfusion render --max-depth`).
//!
//! # What differs from matfusion's model
//! - `principled`'s diffuse lobe is Disney's (retro-reflection at grazing angles, weighted
//!   by the Fresnel transmittance), matfusion's is Lambertian; its Fresnel is the exact
//!   dielectric one blended with Schlick, matfusion's is Schlick's.
//! - matfusion's model keeps the Schlick term `(1 - F0)(1 - w.h)^5` even at specular 0 (a
//!   faint grazing lobe of roughness 1 on diffuse objects); `diffuse` has none.
//! - Non-square pixels (`fx != fy`) are written with `fx` only (noted in the file).
//! - Uncertainty and confidence have no place in a Mitsuba scene (they are in
//!   `materials.json` and `albedo.ply`).
//!
//! The disagreement these make on a rendered view is measured by
//! `scripts/mitsuba/cross_render.py` (docs/exports.md).

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::Path;

use glam::{DMat4, Vec3};

use crate::io::atomic::write_atomic;
use crate::io::ply::{write_ply, VertexProperty};
use crate::mesh::Mesh;
use crate::render::estimated::{EstimatedMaterials, Reconstruction};
use crate::render::SurfaceMaterial;
use crate::snapshot::{CameraView, ObjectEstimate};
use crate::up::UpDirection;
use crate::{Error, Result};

use super::ExportInput;

/// The file name of the scene inside the export folder.
pub const SCENE_FILE: &str = "scene.xml";

/// Default samples per pixel written into the scene.
pub const DEFAULT_SPP: u32 = 256;

/// Default path vertices written into the scene (as `matfusion render`'s default).
pub const DEFAULT_MAX_DEPTH: u32 = crate::render::DEFAULT_MAX_DEPTH;

/// The Mitsuba sensor settings of a camera (module docs): `(to_world, fov_x_deg, ppx, ppy)`.
pub fn sensor_settings(view: &CameraView) -> ([f64; 16], f64, f64, f64) {
    let c2w = DMat4::from_cols_array(&view.pose.to_row_major()).transpose();
    let flip = DMat4::from_diagonal(glam::DVec4::new(-1.0, -1.0, 1.0, 1.0));
    let to_world = (c2w * flip).transpose().to_cols_array();
    let k = view.intrinsics;
    let (w, h) = (k.width as f64, k.height as f64);
    let fov = (2.0 * (w / (2.0 * k.fx as f64)).atan()).to_degrees();
    let ppx = (k.cx as f64 - (w - 1.0) / 2.0) / w;
    let ppy = (k.cy as f64 - (h - 1.0) / 2.0) / h;
    (to_world, fov, ppx, ppy)
}

/// Escapes text for an XML comment (no `--`, no trailing `-`).
fn comment_text(s: &str) -> String {
    let mut t = s.replace("--", "- -");
    if t.ends_with('-') {
        t.push(' ');
    }
    t
}

/// The default view when a snapshot has none (module docs).
fn fallback_view(mesh: &Mesh, up: Option<&UpDirection>) -> CameraView {
    let (lo, hi) = mesh.bounds();
    let centre = if lo.is_finite() && hi.is_finite() {
        0.5 * (lo + hi)
    } else {
        Vec3::ZERO
    };
    let level = up.map(|u| u.vector()).filter(|u| *u != Vec3::ZERO).and_then(|u| {
        let forward = u.any_orthonormal_vector();
        crate::camera::Pose::look_at(centre, centre + forward, u).ok()
    });
    CameraView {
        frame: 0,
        pose: level.unwrap_or_else(|| {
            crate::camera::Pose::from_rotation_translation(glam::Mat3::IDENTITY, centre)
                .unwrap_or(crate::camera::Pose::IDENTITY)
        }),
        intrinsics: crate::camera::Intrinsics::from_fov_x(640, 480, 90.0),
    }
}

/// Writes the Mitsuba 3 scene of an estimate into `dir` (created): `meshes/object_<id>.ply`
/// for every object of the mesh, then `scene.xml` (each file atomically). The input's view
/// is the default camera; without one, the fallback camera is upright by its up direction
/// (module docs).
///
/// Errors: a `vertex_albedo` whose length is not the vertex count, and IO errors (naming
/// the file).
pub fn write_scene(dir: &Path, input: &ExportInput) -> Result<()> {
    let ExportInput {
        mesh,
        vertex_albedo,
        objects,
        view,
        up,
    } = *input;
    let est = EstimatedMaterials::new(mesh, objects, vertex_albedo, Reconstruction::Full)
        .map_err(|e| Error::Invalid(format!("Mitsuba export to {}: {e}", dir.display())))?;
    let meshes = dir.join("meshes");
    std::fs::create_dir_all(&meshes).map_err(|e| Error::io(&meshes, e))?;
    let fallback;
    let view = match view {
        Some(v) => v,
        None => {
            fallback = fallback_view(mesh, up);
            &fallback
        }
    };
    let mut x = scene_header(view, objects);
    // Triangles per object, in mesh order.
    let mut by_object: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (t, &id) in mesh.face_object.iter().enumerate() {
        by_object.entry(id).or_default().push(t);
    }
    let by_id: HashMap<u32, &ObjectEstimate> = objects.iter().map(|o| (o.id, o)).collect();
    for (&id, tris) in &by_object {
        let Some(m) = est.material(id) else { continue };
        let rel = format!("meshes/object_{id}.ply");
        let smooth = write_object_mesh(&dir.join(&rel), mesh, &est, id, tris)?;
        let label = match by_id.get(&id) {
            Some(o) => match &o.name {
                Some(n) => format!("object {id}: {n}"),
                None => format!("object {id}"),
            },
            None => format!("object {id} (no estimate: grey)"),
        };
        let _ = writeln!(x, "    <!-- {} -->", comment_text(&label));
        write_shape(&mut x, id, &rel, smooth, &m);
    }
    x.push_str("</scene>\n");
    write_atomic(&dir.join(SCENE_FILE), x.as_bytes())
}

/// The XML up to the shapes: the header comment, the `<default>` parameters of the view,
/// the integrator and the sensor.
fn scene_header(view: &CameraView, objects: &[ObjectEstimate]) -> String {
    let (to_world, fov, ppx, ppy) = sensor_settings(view);
    let k = view.intrinsics;
    let mut x = String::new();
    let _ = writeln!(x, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(
        x,
        "<!-- Mitsuba 3 scene of a matfusion estimate: one ply shape per object, albedo as the\n     \
         vertex_color mesh attribute; see the docs of matfusion::io::mitsuba for the mapping. -->"
    );
    let _ = writeln!(x, "<scene version=\"3.0.0\">");
    if view.frame > 0 || objects.iter().any(|o| o.observations > 0) {
        let _ = writeln!(x, "    <!-- default view: frame {} of the capture -->", view.frame);
    }
    if (k.fx - k.fy).abs() > 1e-6 * k.fx {
        let _ = writeln!(
            x,
            "    <!-- non-square pixels (fx {} fy {}): the sensor uses fx only -->",
            k.fx, k.fy
        );
    }
    let matrix = to_world.iter().map(|v| format!("{v}")).collect::<Vec<_>>().join(" ");
    for (name, value) in [
        ("spp", DEFAULT_SPP.to_string()),
        ("max_depth", DEFAULT_MAX_DEPTH.to_string()),
        ("width", k.width.to_string()),
        ("height", k.height.to_string()),
        ("fov", format!("{fov}")),
        ("ppx", format!("{ppx}")),
        ("ppy", format!("{ppy}")),
        ("to_world", matrix),
    ] {
        let _ = writeln!(x, "    <default name=\"{name}\" value=\"{value}\"/>");
    }
    x.push_str(SENSOR_XML);
    x
}

/// The integrator and the sensor, every setting a `<default>` parameter.
const SENSOR_XML: &str = r#"    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>
    <sensor type="perspective">
        <string name="fov_axis" value="x"/>
        <float name="fov" value="$fov"/>
        <float name="principal_point_offset_x" value="$ppx"/>
        <float name="principal_point_offset_y" value="$ppy"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="10000"/>
        <transform name="to_world">
            <matrix value="$to_world"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <string name="pixel_format" value="rgb"/>
            <string name="component_format" value="float32"/>
            <rfilter type="box"/>
        </film>
    </sensor>
"#;

/// Writes object `id`'s triangles `tris` of `mesh` as a PLY at `path`: its own vertices,
/// compacted, with their albedo as `r g b`, and its vertex normals when the object is smooth
/// (every vertex has a non-zero normal in the mesh, see `Mesh::shading_normal`). Returns
/// whether it is smooth.
fn write_object_mesh(path: &Path, mesh: &Mesh, est: &EstimatedMaterials, id: u32, tris: &[usize]) -> Result<bool> {
    let mut remap = HashMap::new();
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let (mut r, mut g, mut b) = (Vec::new(), Vec::new(), Vec::new());
    let mut triangles = Vec::with_capacity(tris.len());
    for &t in tris {
        let tri = mesh.triangles[t];
        let mut out = [0u32; 3];
        for (c, &v) in tri.iter().enumerate() {
            out[c] = *remap.entry(v).or_insert_with(|| {
                let a = est.vertex_albedo[v as usize];
                positions.push(mesh.positions[v as usize]);
                if let Some(ns) = &mesh.normals {
                    normals.push(ns[v as usize]);
                }
                r.push(a.x);
                g.push(a.y);
                b.push(a.z);
                positions.len() as u32 - 1
            });
        }
        triangles.push(out);
    }
    let n = triangles.len();
    let smooth = !normals.is_empty() && normals.iter().all(|v| *v != Vec3::ZERO);
    let part = Mesh::new(positions, smooth.then_some(normals), triangles, Some(vec![id; n]))
        .map_err(|e| Error::Invalid(format!("Mitsuba export, object {id}: {e}")))?;
    let props = [
        VertexProperty::Float { name: "r", values: &r },
        VertexProperty::Float { name: "g", values: &g },
        VertexProperty::Float { name: "b", values: &b },
    ];
    write_ply(path, &part, &props, false)?;
    Ok(smooth)
}

/// Appends object `id`'s `<shape>` (its PLY at `rel`) with the BSDF or emitter of `m`.
fn write_shape(x: &mut String, id: u32, rel: &str, smooth: bool, m: &SurfaceMaterial) {
    let _ = writeln!(x, "    <shape type=\"ply\" id=\"object_{id}\">");
    let _ = writeln!(x, "        <string name=\"filename\" value=\"{rel}\"/>");
    if !smooth {
        let _ = writeln!(x, "        <boolean name=\"face_normals\" value=\"true\"/>");
    }
    let e = m.emission;
    let attr = |name: &str| {
        format!(
            "<texture type=\"mesh_attribute\" name=\"{name}\"><string name=\"name\" value=\"vertex_color\"/></texture>"
        )
    };
    if e.max_element() > 0.0 {
        let _ = writeln!(x, "        <emitter type=\"area\">");
        let _ = writeln!(
            x,
            "            <rgb name=\"radiance\" value=\"{} {} {}\"/>",
            e.x, e.y, e.z
        );
        let _ = writeln!(x, "        </emitter>");
        let _ = writeln!(
            x,
            "        <bsdf type=\"twosided\"><bsdf type=\"diffuse\"><rgb name=\"reflectance\" value=\"0 0 0\"/></bsdf></bsdf>"
        );
    } else if m.brdf.specular > 0.0 {
        let _ = writeln!(x, "        <bsdf type=\"twosided\">");
        let _ = writeln!(x, "            <bsdf type=\"principled\">");
        let _ = writeln!(x, "                {}", attr("base_color"));
        let _ = writeln!(
            x,
            "                <float name=\"roughness\" value=\"{}\"/>",
            m.brdf.roughness
        );
        let _ = writeln!(
            x,
            "                <float name=\"specular\" value=\"{}\"/>",
            m.brdf.specular
        );
        for p in ["metallic", "spec_tint", "sheen", "clearcoat", "spec_trans"] {
            let _ = writeln!(x, "                <float name=\"{p}\" value=\"0\"/>");
        }
        let _ = writeln!(x, "            </bsdf>");
        let _ = writeln!(x, "        </bsdf>");
    } else {
        let _ = writeln!(
            x,
            "        <bsdf type=\"twosided\"><bsdf type=\"diffuse\">{}</bsdf></bsdf>",
            attr("reflectance")
        );
    }
    let _ = writeln!(x, "    </shape>");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Intrinsics, Pose};
    use crate::Rgb;

    fn input<'a>(
        mesh: &'a Mesh,
        vertex_albedo: &'a [Rgb],
        objects: &'a [ObjectEstimate],
        view: Option<&'a CameraView>,
    ) -> ExportInput<'a> {
        ExportInput {
            mesh,
            vertex_albedo,
            objects,
            view,
            up: None,
        }
    }

    fn object(
        id: u32,
        albedo: Option<[f32; 3]>,
        roughness: f32,
        specular: f32,
        emission: Option<[f32; 3]>,
    ) -> ObjectEstimate {
        ObjectEstimate::for_test(id, Some(&format!("o{id}")), albedo, roughness, specular, emission)
    }

    #[test]
    fn scene_has_one_shape_per_object_with_its_albedo_and_lobe() {
        // Four quads' worth of triangles: object 1 diffuse, 2 glossy, 3 emitter, 4 without
        // an estimate; vertex 2 shared by objects 1 and 2.
        let p = |x: f32, y: f32| Vec3::new(x, y, 0.0);
        let positions = vec![
            p(0., 0.),
            p(1., 0.),
            p(1., 1.),
            p(2., 1.),
            p(3., 0.),
            p(3., 1.),
            p(4., 0.),
            p(4., 1.),
        ];
        let triangles = vec![[0, 1, 2], [2, 1, 3], [3, 4, 5], [5, 6, 7]];
        let mesh = Mesh::new(positions, None, triangles, Some(vec![1, 2, 3, 4])).unwrap();
        let albedo: Vec<Rgb> = (0..8).map(|i| Rgb::new(0.1 * i as f32, 0.05, 0.5)).collect();
        let objects = vec![
            object(1, Some([0.3, 0.2, 0.1]), 1.0, 0.0, None),
            object(2, Some([0.5, 0.5, 0.5]), 0.3, 0.7, None),
            object(3, None, 1.0, 0.0, Some([4.0, 5.0, 6.0])),
        ];
        let view = CameraView {
            frame: 7,
            pose: Pose::from_rotation_translation(glam::Mat3::IDENTITY, Vec3::new(1.0, 2.0, 3.0)).unwrap(),
            intrinsics: Intrinsics {
                width: 100,
                height: 50,
                fx: 50.0,
                fy: 50.0,
                cx: 59.5,
                cy: 24.5,
            },
        };
        let dir = tempfile::tempdir().unwrap();
        write_scene(dir.path(), &input(&mesh, &albedo, &objects, Some(&view))).unwrap();
        let xml = std::fs::read_to_string(dir.path().join(SCENE_FILE)).unwrap();
        assert_eq!(xml.matches("<shape type=\"ply\"").count(), 4, "{xml}");
        assert_eq!(xml.matches("type=\"principled\"").count(), 1);
        assert_eq!(xml.matches("<emitter type=\"area\">").count(), 1);
        assert!(xml.contains("<rgb name=\"radiance\" value=\"4 5 6\"/>"));
        assert!(xml.contains("<float name=\"roughness\" value=\"0.3\"/>"));
        assert!(xml.contains("<float name=\"specular\" value=\"0.7\"/>"));
        // fov = 2 atan(100 / 100) = 90 degrees; ppx = (59.5 - 49.5) / 100.
        assert!(xml.contains("<default name=\"fov\" value=\"90\"/>"), "{xml}");
        assert!(xml.contains("<default name=\"ppx\" value=\"0.1\"/>"), "{xml}");
        assert!(xml.contains("<default name=\"ppy\" value=\"0\"/>"), "{xml}");
        // OpenCV identity rotation at (1, 2, 3) -> x and y flipped.
        assert!(
            xml.contains("<default name=\"to_world\" value=\"-1 0 0 1 0 -1 0 2 0 0 1 3 0 0 0 1\"/>"),
            "{xml}"
        );
        assert!(xml.contains("frame 7"));
        // Object 2's PLY: triangles 1 (vertices 2, 1, 3) compacted, with the published albedo;
        // object 4 (no estimate) grey.
        let m2 = crate::io::ply::read_ply(&dir.path().join("meshes/object_2.ply")).unwrap();
        assert_eq!(m2.positions, vec![p(1., 1.), p(1., 0.), p(2., 1.)]);
        let text = std::fs::read(dir.path().join("meshes/object_2.ply")).unwrap();
        let head = String::from_utf8_lossy(&text[..200]).to_string();
        for prop in ["property float r\n", "property float g\n", "property float b\n"] {
            assert!(head.contains(prop), "{head}");
        }
        let floats = |path: &str, n: usize| -> Vec<f32> {
            let bytes = std::fs::read(dir.path().join(path)).unwrap();
            let start = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
            (0..n * 6)
                .map(|i| f32::from_le_bytes(bytes[start + 4 * i..start + 4 * i + 4].try_into().unwrap()))
                .collect()
        };
        let v2 = floats("meshes/object_2.ply", 3);
        assert_eq!(&v2[3..6], &[0.2, 0.05, 0.5], "vertex 2's albedo");
        let v4 = floats("meshes/object_4.ply", 3);
        // (Its first vertex, 5, is shared with the emitter and has the emitter's black, as
        // `matfusion render` gives it; vertex 6 is its own.)
        assert_eq!(&v4[9..12], &[0.5, 0.5, 0.5], "no estimate: grey");
    }

    #[test]
    fn without_a_view_the_camera_sits_in_the_middle() {
        let mesh = Mesh::new(
            vec![Vec3::ZERO, Vec3::new(2.0, 0.0, 0.0), Vec3::new(0.0, 4.0, 0.0)],
            None,
            vec![[0, 1, 2]],
            Some(vec![1]),
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let objects = vec![object(1, Some([0.5; 3]), 1.0, 0.0, None)];
        write_scene(dir.path(), &input(&mesh, &[Rgb::splat(0.5); 3], &objects, None)).unwrap();
        let xml = std::fs::read_to_string(dir.path().join(SCENE_FILE)).unwrap();
        assert!(xml.contains("value=\"-1 0 0 1 0 -1 0 2 0 0 1 0 0 0 0 1\""), "{xml}");
        assert!(xml.contains("<default name=\"width\" value=\"640\"/>"));
        // A wrong albedo length is an error naming the counts.
        let e = write_scene(dir.path(), &input(&mesh, &[Rgb::ZERO; 2], &objects, None)).unwrap_err();
        assert!(e.to_string().contains("2 vertices"), "{e}");
    }
}
