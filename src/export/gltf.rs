//! glTF 2.0 binary (`.glb`) export of a material estimate: the mesh, the per-vertex albedo
//! and one material per object, for the renderers and engines people load rooms into.
//!
//! # The mapping
//! - **Geometry**: one mesh of one primitive per object (triangles, `u32` indices), all
//!   sharing one vertex buffer: `POSITION` (metres, the mesh's own world coordinates, with
//!   the `min`/`max` glTF requires) and `COLOR_0` (`VEC3` float, the linear per-vertex
//!   albedo of `albedo.ply`). No `NORMAL`: a glTF client then shades the faces flat, as the
//!   estimate is defined (per face, front by winding).
//! - **Up**: glTF is `+Y` up. The buffers stay in the capture's coordinates (so `POSITION`
//!   matches `albedo.ply` and the poses); the root node `capture` carries the rotation that
//!   takes the capture's up ([`crate::up`]: detected from the cameras and the floor, or
//!   given with `--up`) to `+Y`, by the shortest arc, and says in its `extras` which
//!   direction was up and how it was found. Without an up direction the root has no
//!   rotation.
//! - **Camera**: the snapshot's view (the last frame integrated) is the first camera of
//!   the file (`cameras[0]`, node `capture view`, a child of the root), so clients that
//!   open the first camera look at the room as it was captured. OpenCV axes (x right, y
//!   down, z forward) become glTF's (x right, y up, looking along `-z`) by a half turn
//!   about x; `yfov = 2 atan(h / 2 fy)` and `aspectRatio = (w / fx) / (h / fy)`, so both
//!   fields of view are the frame's. glTF cameras have no principal point: an off-centre
//!   `cx, cy` (most real intrinsics) is lost, shifting the image by `cx - (w - 1) / 2` and
//!   `cy - (h - 1) / 2` pixels; `materials.json` keeps the full intrinsics.
//! - **Diffuse**: `baseColorFactor` is 1 and `COLOR_0` the albedo (glTF multiplies them),
//!   `metallicFactor` 0.
//! - **Lobe**: `roughnessFactor` is matfusion's perceptual roughness (both square it to
//!   GGX alpha). matfusion's normal-incidence reflectance is `F0 = 0.08 specular`; glTF's
//!   dielectric `F0` is `((ior - 1) / (ior + 1))^2 specularColor specular`
//!   (`KHR_materials_ior`, `KHR_materials_specular`). With `ior` = [`SPECULAR_IOR`]
//!   (`((ior - 1) / (ior + 1))^2 = 0.08`), `specularColorFactor` 1 and `specularFactor` =
//!   matfusion's specular, the two agree at normal incidence. Diffuse-only objects get
//!   `specularFactor` 0.
//! - **Emitters**: `emissiveFactor` is the estimated radiance divided by its largest
//!   channel and `KHR_materials_emissive_strength` that channel, so that their product is
//!   the radiance in the frames' linear units; base colour black and `specularFactor` 0 (a
//!   glTF client's default `F0` of 0.04 would make them reflect where matfusion's emitters
//!   do not).
//!
//! # What glTF cannot express
//! - Fresnel at grazing angles: glTF scales the reflectance at 90 degrees by
//!   `specularFactor` as well (`F90 = specular`), matfusion's Schlick term goes to 1; the
//!   lobes differ at grazing angles for specular below 1.
//! - glTF's diffuse lobe is weighted by one minus the specular albedo (energy conservation
//!   of the layered model); matfusion's simplified Disney model adds the lobe to the
//!   diffuse term. Dim lobes make the difference small.
//! - Uncertainty, observation counts and confidence have no glTF field: they stay in
//!   `materials.json` (names of objects go to the materials' and primitives' names).
//! - Emission is one constant per object (glTF has no per-vertex emission).
//! - Emissive surfaces light nothing in a rasterizer (three.js, Babylon.js, model viewers):
//!   there the room is lit only by the viewer's own lights or environment, and looks dark
//!   without them. A path tracer (Blender's Cycles) does light the room from them, but
//!   emits from both sides of a surface; matfusion's emitters emit from their front only,
//!   so Cycles needs a backfacing mask on the emission to agree (`docs/exports.md`).

use std::path::Path;

use serde_json::{json, Value};

use glam::{DMat3, DQuat, DVec3};

use crate::io::atomic::write_atomic;
use crate::snapshot::{CameraView, ObjectEstimate};
use crate::{Error, Result};

use super::ExportInput;

/// The index of refraction whose normal-incidence reflectance is matfusion's `F0` of a
/// specular amount of 1: `((ior - 1) / (ior + 1))^2 = 0.08`, `ior = (1 + sqrt 0.08) /
/// (1 - sqrt 0.08)`.
pub const SPECULAR_IOR: f64 = 1.788_788_505_379_606_4;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const TRIANGLES: u32 = 4;

/// The glTF material of one object (module docs).
fn material(o: &ObjectEstimate) -> Value {
    let name = o.name.clone().unwrap_or_else(|| format!("object {}", o.id));
    if o.emitter {
        let e = o
            .emission
            .unwrap_or([0.0; 3])
            .map(|v| if v.is_finite() { v.max(0.0) } else { 0.0 });
        let peak = e.iter().copied().fold(0.0f32, f32::max);
        let factor = if peak > 0.0 { e.map(|v| v / peak) } else { [0.0; 3] };
        let mut m = json!({
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.0, 0.0, 0.0, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 1.0
            },
            "emissiveFactor": factor,
            "extensions": {
                "KHR_materials_specular": { "specularFactor": 0.0, "specularColorFactor": [0.0, 0.0, 0.0] }
            }
        });
        if peak > 1.0 {
            m["extensions"]["KHR_materials_emissive_strength"] = json!({ "emissiveStrength": peak });
        } else {
            m["emissiveFactor"] = json!(e);
        }
        return m;
    }
    let unit = |v: f32| if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    let (roughness, specular) = if o.diffuse_only {
        (1.0, 0.0)
    } else {
        (unit(o.roughness), unit(o.specular))
    };
    json!({
        "name": name,
        "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
            "metallicFactor": 0.0,
            "roughnessFactor": roughness
        },
        "extensions": {
            "KHR_materials_ior": { "ior": SPECULAR_IOR },
            "KHR_materials_specular": { "specularFactor": specular }
        }
    })
}

/// The glTF camera of a view (module docs): the camera object and the node's
/// `(translation, rotation)` in the capture's coordinates.
fn camera(view: &CameraView) -> (Value, [f64; 3], [f64; 4]) {
    let k = view.intrinsics;
    let (w, h) = (f64::from(k.width.max(1)), f64::from(k.height.max(1)));
    let (fx, fy) = (f64::from(k.fx), f64::from(k.fy));
    let yfov = 2.0 * (h / (2.0 * fy)).atan();
    let aspect = (w / fx) / (h / fy);
    let r = view.pose.rotation().as_dmat3();
    // OpenCV to glTF camera axes: y and z flipped (a half turn about x).
    let r = r * DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
    // Gram-Schmidt, so that a pose with rounding in its rotation still gives a unit quaternion.
    let x = r.x_axis.normalize_or_zero();
    let y = (r.y_axis - x * x.dot(r.y_axis)).normalize_or_zero();
    let q = DQuat::from_mat3(&DMat3::from_cols(x, y, x.cross(y))).normalize();
    let t = view.pose.centre().as_dvec3();
    let cam = json!({
        "type": "perspective",
        "name": format!("capture view (frame {})", view.frame),
        "perspective": { "yfov": yfov, "aspectRatio": aspect, "znear": 0.01 }
    });
    (cam, t.to_array(), q.to_array())
}

/// The `.glb` bytes of an estimate: its mesh with the per-vertex albedo, the materials of
/// its objects, and its camera and up direction when known (module docs). Faces of an
/// object missing from the objects get a grey diffuse material. Errors when the albedo
/// does not have one value per vertex.
pub fn glb_bytes(input: &ExportInput) -> Result<Vec<u8>> {
    let ExportInput {
        mesh,
        vertex_albedo,
        objects,
        view,
        up,
    } = *input;
    if vertex_albedo.len() != mesh.positions.len() {
        return Err(Error::Invalid(format!(
            "glTF export: {} albedo values for {} vertices",
            vertex_albedo.len(),
            mesh.positions.len()
        )));
    }
    let mut bin: Vec<u8> = Vec::new();
    let (lo, hi) = mesh.bounds();
    for p in &mesh.positions {
        for c in p.to_array() {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    let colours_at = bin.len();
    for a in vertex_albedo {
        for c in a.to_array() {
            let c = if c.is_finite() { c.clamp(0.0, 1.0) } else { 0.0 };
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    let indices_at = bin.len();
    let nv = mesh.positions.len();
    let mut accessors = vec![
        json!({ "bufferView": 0, "componentType": FLOAT, "count": nv, "type": "VEC3",
                "min": lo.to_array(), "max": hi.to_array() }),
        json!({ "bufferView": 1, "componentType": FLOAT, "count": nv, "type": "VEC3" }),
    ];
    let mut ids = mesh.object_ids();
    ids.sort_unstable();
    let mut materials = Vec::new();
    let mut primitives = Vec::new();
    for id in ids {
        let start = bin.len() - indices_at;
        let mut count = 0usize;
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if mesh.face_object[t] == id {
                for &i in tri {
                    bin.extend_from_slice(&i.to_le_bytes());
                }
                count += 3;
            }
        }
        let o = objects.iter().find(|o| o.id == id);
        materials.push(match o {
            Some(o) => material(o),
            None => json!({
                "name": format!("object {id}"),
                "pbrMetallicRoughness": { "baseColorFactor": [0.5, 0.5, 0.5, 1.0],
                                          "metallicFactor": 0.0, "roughnessFactor": 1.0 }
            }),
        });
        accessors.push(json!({
            "bufferView": 2, "byteOffset": start, "componentType": UNSIGNED_INT,
            "count": count, "type": "SCALAR"
        }));
        primitives.push(json!({
            "attributes": { "POSITION": 0, "COLOR_0": 1 },
            "indices": accessors.len() - 1,
            "material": materials.len() - 1,
            "mode": TRIANGLES
        }));
    }
    let index_bytes = bin.len() - indices_at;
    let mut used: Vec<String> = materials
        .iter()
        .filter_map(|m| m["extensions"].as_object())
        .flat_map(|e| e.keys().cloned())
        .collect();
    used.sort();
    used.dedup();
    let children = if view.is_some() { json!([1, 2]) } else { json!([1]) };
    let mut root = json!({ "name": "capture", "children": children });
    match up {
        Some(u) => {
            let q = u.rotation_to_y_up().as_dquat().normalize();
            if q != DQuat::IDENTITY {
                root["rotation"] = json!(q.to_array());
            }
            root["extras"] = json!({ "up": u });
        }
        None => root["extras"] = json!({ "up": Value::Null }),
    }
    let mut nodes = vec![root, json!({ "mesh": 0, "name": "room" })];
    let mut cameras = Vec::new();
    if let Some(v) = view {
        let (cam, t, q) = camera(v);
        cameras.push(cam);
        nodes.push(json!({ "name": "capture view", "camera": 0, "translation": t, "rotation": q }));
    }
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": concat!("matfusion ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": nodes,
        "meshes": [{ "name": "room", "primitives": primitives }],
        "materials": materials,
        "accessors": accessors,
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": colours_at, "target": ARRAY_BUFFER },
            { "buffer": 0, "byteOffset": colours_at, "byteLength": indices_at - colours_at, "target": ARRAY_BUFFER },
            { "buffer": 0, "byteOffset": indices_at, "byteLength": index_bytes, "target": ELEMENT_ARRAY_BUFFER }
        ],
        "buffers": [{ "byteLength": bin.len() }]
    });
    if !used.is_empty() {
        doc["extensionsUsed"] = json!(used);
    }
    if !cameras.is_empty() {
        doc["cameras"] = json!(cameras);
    }
    Ok(assemble_glb(&doc, bin))
}

/// A GLB container: the 12-byte header, the JSON chunk padded with spaces and the binary
/// chunk padded with zeros to 4 bytes.
fn assemble_glb(doc: &Value, mut bin: Vec<u8>) -> Vec<u8> {
    let mut text = serde_json::to_vec(doc).expect("glTF JSON serialises");
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + text.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

/// Writes [`glb_bytes`] to `path` atomically.
pub fn write_glb(path: &Path, input: &ExportInput) -> Result<()> {
    let bytes = glb_bytes(input)?;
    if bytes.len() > u32::MAX as usize {
        return Err(Error::Invalid(format!(
            "{}: {} bytes exceed the 4 GiB a GLB can hold",
            path.display(),
            bytes.len()
        )));
    }
    write_atomic(path, &bytes)
}

/// A GLB read back into its JSON and binary chunks: for tests and the export check.
pub fn parse_glb(bytes: &[u8]) -> std::result::Result<(Value, Vec<u8>), String> {
    let u32_at = |o: usize| -> std::result::Result<u32, String> {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .ok_or_else(|| format!("truncated at byte {o}"))
    };
    if bytes.get(0..4) != Some(b"glTF") {
        return Err("bad magic".into());
    }
    if u32_at(4)? != 2 {
        return Err("not glTF 2".into());
    }
    if u32_at(8)? as usize != bytes.len() {
        return Err(format!("header length {} for {} bytes", u32_at(8)?, bytes.len()));
    }
    let jl = u32_at(12)? as usize;
    if bytes.get(16..20) != Some(b"JSON") {
        return Err("first chunk is not JSON".into());
    }
    let text = bytes.get(20..20 + jl).ok_or("JSON chunk truncated")?;
    let doc: Value = serde_json::from_slice(text).map_err(|e| format!("JSON chunk: {e}"))?;
    let b = 20 + jl;
    let bl = u32_at(b)? as usize;
    if bytes.get(b + 4..b + 8) != Some(b"BIN\0") {
        return Err("second chunk is not BIN".into());
    }
    let bin = bytes.get(b + 8..b + 8 + bl).ok_or("BIN chunk truncated")?.to_vec();
    Ok((doc, bin))
}

/// A node's `rotation` read back as a quaternion: the identity when the node has none or
/// it is not four numbers. For tests and the export check.
pub fn node_rotation(node: &Value) -> glam::Quat {
    let q: Option<Vec<f32>> = node["rotation"]
        .as_array()
        .map(|q| q.iter().filter_map(|v| v.as_f64()).map(|v| v as f32).collect());
    match q.as_deref() {
        Some(&[x, y, z, w]) => glam::Quat::from_xyzw(x, y, z, w),
        _ => glam::Quat::IDENTITY,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Intrinsics, Pose};
    use crate::mesh::Mesh;
    use crate::up::{CameraUpSum, SignedAxis, UpDirection};
    use crate::Rgb;
    use glam::{Mat3, Vec3};

    fn input<'a>(
        mesh: &'a Mesh,
        vertex_albedo: &'a [Rgb],
        objects: &'a [ObjectEstimate],
        view: Option<&'a CameraView>,
        up: Option<&'a UpDirection>,
    ) -> ExportInput<'a> {
        ExportInput {
            mesh,
            vertex_albedo,
            objects,
            view,
            up,
        }
    }

    /// A z-up capture whose last camera stands at (1, 2, 1.5) looking along +x, upright,
    /// with 640 x 480 intrinsics of fx 500, fy 520: the root turns +z to +Y; the camera
    /// node, composed with the root, sits at the rotated centre, looks along the rotated +x
    /// (glTF cameras look along their -z) with its +y along +Y; yfov and the aspect ratio
    /// give the frame's two fields of view.
    #[test]
    fn z_up_capture_gets_a_root_rotation_and_its_camera() {
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        let mesh = Mesh::new(p, None, vec![[0, 1, 2]], None).unwrap();
        let albedo = vec![Rgb::splat(0.5); 3];
        let objects = vec![object(0, 1.0, 0.0, None)];
        let eye = Vec3::new(1.0, 2.0, 1.5);
        let pose = Pose::look_at(eye, eye + Vec3::X, Vec3::Z).unwrap();
        let intrinsics = Intrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 520.0,
            cx: 319.5,
            cy: 239.5,
        };
        let view = CameraView {
            frame: 7,
            pose,
            intrinsics,
        };
        let up = UpDirection::given(SignedAxis::PosZ, &CameraUpSum::default());
        let (doc, _) =
            parse_glb(&glb_bytes(&input(&mesh, &albedo, &objects, Some(&view), Some(&up))).unwrap()).unwrap();
        let root = node_rotation(&doc["nodes"][0]);
        assert!((root * Vec3::Z - Vec3::Y).length() < 1e-6, "{root:?}");
        assert_eq!(doc["nodes"][0]["children"], json!([1, 2]));
        assert_eq!(doc["nodes"][0]["extras"]["up"]["axis"], "+z");
        let cam = &doc["nodes"][2];
        assert_eq!(cam["camera"], 0);
        let t: Vec<f32> = cam["translation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert!((Vec3::from_slice(&t) - eye).length() < 1e-6);
        let q = root * node_rotation(cam);
        assert!(
            (q * Vec3::NEG_Z - root * Vec3::X).length() < 1e-5,
            "looks along the rotated +x"
        );
        assert!((q * Vec3::Y - Vec3::Y).length() < 1e-5, "upright in the +Y-up world");
        let persp = &doc["cameras"][0]["perspective"];
        let yfov = persp["yfov"].as_f64().unwrap();
        let aspect = persp["aspectRatio"].as_f64().unwrap();
        assert!((yfov - 2.0 * (240.0f64 / 520.0).atan()).abs() < 1e-9);
        let xfov = 2.0 * (aspect * (yfov / 2.0).tan()).atan();
        assert!((xfov - 2.0 * (320.0f64 / 500.0).atan()).abs() < 1e-9);
        // A tilted pose whose rotation is a little off orthonormal still gives unit quaternions.
        let r = Mat3::from_rotation_z(0.3) * Mat3::from_rotation_x(1.2) * 1.0001;
        let tilted = CameraView {
            pose: Pose::from_rotation_translation(r, eye).unwrap_or(pose),
            ..view
        };
        let (doc, _) =
            parse_glb(&glb_bytes(&input(&mesh, &albedo, &objects, Some(&tilted), Some(&up))).unwrap()).unwrap();
        assert!((node_rotation(&doc["nodes"][2]).length() - 1.0).abs() < 1e-6);
    }

    fn object(id: u32, roughness: f32, specular: f32, emission: Option<[f32; 3]>) -> ObjectEstimate {
        let albedo = emission.is_none().then_some([0.5, 0.4, 0.3]);
        ObjectEstimate::for_test(id, (id == 2).then_some("ball"), albedo, roughness, specular, emission)
    }

    /// Two quads of objects 1 and 2 and a triangle of object 3 (an emitter): the GLB's
    /// header and chunks are consistent, every accessor lies inside its buffer view, the
    /// positions and colours read back exactly, each object's faces are its primitive's
    /// indices, and the materials carry the mapping (F0 of the ior is 0.08).
    #[test]
    fn glb_round_trip_and_mapping() {
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(2.0, 0.0, 1.0),
            Vec3::new(3.0, 0.0, 1.0),
            Vec3::new(3.0, 2.0, 1.0),
        ];
        let tris = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [1, 5, 2], [2, 5, 6]];
        let ids = vec![1, 1, 3, 2, 2];
        let mesh = Mesh::new(p.clone(), None, tris.clone(), Some(ids.clone())).unwrap();
        let albedo: Vec<Rgb> = (0..7).map(|i| Rgb::splat(i as f32 / 10.0)).collect();
        let objects = vec![
            object(1, 1.0, 0.0, None),
            object(2, 0.3, 0.6, None),
            object(3, 1.0, 0.0, Some([20.0, 10.0, 5.0])),
        ];
        let bytes = glb_bytes(&input(&mesh, &albedo, &objects, None, None)).unwrap();
        assert_eq!(bytes.len() % 4, 0);
        let (doc, bin) = parse_glb(&bytes).unwrap();
        assert_eq!(doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize, bin.len());
        let f32_at = |o: usize| f32::from_le_bytes(bin[o..o + 4].try_into().unwrap());
        let u32_at = |o: usize| u32::from_le_bytes(bin[o..o + 4].try_into().unwrap());
        let views = doc["bufferViews"].as_array().unwrap();
        for a in doc["accessors"].as_array().unwrap() {
            let v = &views[a["bufferView"].as_u64().unwrap() as usize];
            let comps = if a["type"] == "VEC3" { 3 } else { 1 };
            let end = a["byteOffset"].as_u64().unwrap_or(0) + 4 * comps * a["count"].as_u64().unwrap();
            assert!(end <= v["byteLength"].as_u64().unwrap(), "{a} outside {v}");
        }
        for (i, q) in p.iter().enumerate() {
            for c in 0..3 {
                assert_eq!(f32_at(12 * i + 4 * c), q[c]);
                let off = views[1]["byteOffset"].as_u64().unwrap() as usize;
                assert_eq!(f32_at(off + 12 * i + 4 * c), albedo[i][c]);
            }
        }
        let prims = doc["meshes"][0]["primitives"].as_array().unwrap();
        assert_eq!(prims.len(), 3);
        let ibase = views[2]["byteOffset"].as_u64().unwrap() as usize;
        for (k, id) in [1u32, 2, 3].iter().enumerate() {
            let acc = &doc["accessors"][prims[k]["indices"].as_u64().unwrap() as usize];
            let off = ibase + acc["byteOffset"].as_u64().unwrap() as usize;
            let got: Vec<u32> = (0..acc["count"].as_u64().unwrap() as usize)
                .map(|j| u32_at(off + 4 * j))
                .collect();
            let want: Vec<u32> = tris
                .iter()
                .zip(&ids)
                .filter(|(_, o)| *o == id)
                .flat_map(|(t, _)| t.iter().copied())
                .collect();
            assert_eq!(got, want, "object {id}");
        }
        let mats = doc["materials"].as_array().unwrap();
        let ior = mats[1]["extensions"]["KHR_materials_ior"]["ior"].as_f64().unwrap();
        assert!((((ior - 1.0) / (ior + 1.0)).powi(2) - 0.08).abs() < 1e-12);
        assert_eq!(mats[1]["name"], "ball");
        assert!((mats[1]["pbrMetallicRoughness"]["roughnessFactor"].as_f64().unwrap() - 0.3).abs() < 1e-6);
        let s = mats[1]["extensions"]["KHR_materials_specular"]["specularFactor"]
            .as_f64()
            .unwrap();
        assert!((s - 0.6).abs() < 1e-6);
        assert_eq!(mats[0]["extensions"]["KHR_materials_specular"]["specularFactor"], 0.0);
        let e = &mats[2];
        let strength = e["extensions"]["KHR_materials_emissive_strength"]["emissiveStrength"]
            .as_f64()
            .unwrap();
        let factor: Vec<f64> = e["emissiveFactor"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (c, want) in [20.0, 10.0, 5.0].iter().enumerate() {
            assert!((factor[c] * strength - want).abs() < 1e-5, "{factor:?} x {strength}");
        }
        assert_eq!(
            e["extensions"]["KHR_materials_specular"]["specularFactor"], 0.0,
            "emitters do not reflect"
        );
        assert!(doc.get("cameras").is_none(), "no view, no camera");
        assert_eq!(doc["nodes"][0]["children"], json!([1]));
        assert!(doc["nodes"][0].get("rotation").is_none(), "no up, no rotation");
        let used: Vec<&str> = doc["extensionsUsed"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(
            used,
            [
                "KHR_materials_emissive_strength",
                "KHR_materials_ior",
                "KHR_materials_specular"
            ]
        );
        assert!(
            glb_bytes(&input(&mesh, &albedo[..6], &objects, None, None)).is_err(),
            "albedo of the wrong length"
        );
    }
}
