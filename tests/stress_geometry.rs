//! Numerical stress of the geometry: the mesh the estimate hangs on (`mesh`, `io::ply`,
//! `raycast`, `estimate::{element, observe}`).
//!
//! Why: meshes from reconstructions carry zero-area and sliver triangles, unwelded
//! (duplicate) vertices, normals that are flipped or absent, objects no camera saw; scenes
//! in world coordinates sit far from the origin, where f32 has a millimetre's ulp and ray
//! offsets must scale; a tracked camera can end up inside geometry. Cases, on the shipped
//! sample (few frames, small replay settings), each asserting the estimate:
//! - **degenerate triangles** (zero area: repeated vertex, three equal, collinear; slivers
//!   1e-7 m wide) appended as objects of their own, through a PLY round trip: the sample's
//!   objects' estimate bit-identical to the clean one (zero-area faces cannot be hit; the
//!   slivers are placed out of view), the degenerate objects unobserved, bounded;
//! - **slivers in view**: a fan of 1e-6 m wide slivers across the room: bounded, the other
//!   objects' albedo within 2 % of the clean one;
//! - **duplicate vertices** (the whole mesh unwelded, three vertices per face): every
//!   object's estimate bit-identical to the welded mesh's;
//! - **normals** absent, flipped, NaN (zeroed by `Mesh::new`): shading normals are not used
//!   by the estimate (front faces come from the winding), so bit-identical; flipped winding
//!   of one object: its pixels see back faces (counted), the object is unobserved, bounded;
//! - **an object never observed** (a box hidden inside the cabinet): observed fraction 0,
//!   no observations, confidence below 0.5, finite, not an emitter;
//! - **far from the origin**: mesh and poses moved by (1e4, -1e4, 1e4) m: the estimate
//!   within a stated tolerance of the untranslated one (the precision of ray offsets; the
//!   pipeline works in coordinates centred on the mesh);
//! - **a camera inside a closed box**: every pixel of that frame back-facing (counted
//!   exactly), nothing panics, the estimate bounded, the box unobserved.

use crate::stress_support;

use glam::Vec3;
use matfusion::frame::Frame;
use matfusion::io::load_mesh;
use matfusion::mesh::Mesh;
use matfusion::pipeline::RunReport;
use stress_support::*;

const N: usize = 4;

/// `mesh` with `tris` (over new vertices `verts`) appended as object `id`.
fn with_object(mesh: &Mesh, verts: &[Vec3], tris: &[[u32; 3]], id: u32) -> Mesh {
    let base = mesh.positions.len() as u32;
    let mut p = mesh.positions.clone();
    p.extend_from_slice(verts);
    let mut t = mesh.triangles.clone();
    t.extend(tris.iter().map(|f| f.map(|i| i + base)));
    let mut o = mesh.face_object.clone();
    o.extend(std::iter::repeat_n(id, tris.len()));
    Mesh::new(p, None, t, Some(o)).unwrap()
}

/// A closed axis-aligned box, faces outwards (counter-clockwise seen from outside).
fn closed_box(min: Vec3, max: Vec3) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let c = |i: u32| {
        Vec3::new(
            if i & 1 != 0 { max.x } else { min.x },
            if i & 2 != 0 { max.y } else { min.y },
            if i & 4 != 0 { max.z } else { min.z },
        )
    };
    let v: Vec<Vec3> = (0..8).map(c).collect();
    // Quads (counter-clockwise from outside), two triangles each.
    let quads = [
        [0, 2, 3, 1], // z = min
        [4, 5, 7, 6], // z = max
        [0, 1, 5, 4], // y = min
        [2, 6, 7, 3], // y = max
        [0, 4, 6, 2], // x = min
        [1, 3, 7, 5], // x = max
    ];
    let t = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    (v, t)
}

/// The same estimate for the objects both runs have (the first `a`'s), bit for bit, and the
/// same vertex albedo on the first `nv` vertices.
fn assert_same_objects(a: &RunReport, b: &RunReport, nv: usize, what: &str) {
    for x in &a.snapshot.objects {
        let y = object(&b.snapshot, x.id);
        assert_eq!(x, y, "{what}: object {}", x.id);
    }
    assert_eq!(
        a.snapshot.vertex_albedo[..nv],
        b.snapshot.vertex_albedo[..nv],
        "{what}: vertex albedo"
    );
}

/// Zero-area triangles (a repeated vertex, three equal vertices, three collinear ones) and
/// slivers 1e-7 m wide, outside the room (behind its south wall, where no camera or
/// irradiance ray reaches), written to PLY and read back: the sample's objects bit-identical to the
/// clean estimate, the degenerate objects unobserved and bounded.
#[test]
fn degenerate_triangles_change_nothing() {
    let mesh = sample_mesh();
    let frames = sample_frames(N);
    let (clean, _d0) = run(MemSequence::plain(frames.clone()), mesh.clone(), small());
    let p = Vec3::new(1.0, -1.0, 1.0); // behind the south wall (y = 0)
    let verts = vec![
        p,
        p + Vec3::X,
        p,                             // a repeated vertex: [0, 1, 2] has area 0
        p + Vec3::new(0.5, 0.0, 0.0),  // collinear with 0 and 1
        p + Vec3::new(0.0, 0.5, 0.0),  // sliver apex below
        p + Vec3::new(0.0, 0.5, 1e-7), // sliver: 1e-7 m wide
        p + Vec3::new(1.0, 0.5, 0.0),
    ];
    let zero_area = [[0, 1, 2], [0, 0, 0], [0, 3, 1], [3, 3, 1]];
    let slivers = [[4, 6, 5], [5, 6, 4]];
    let m = with_object(&mesh, &verts, &zero_area, 40);
    let base = m.positions.len() as u32;
    let m = {
        let mut v = m.positions.clone();
        v.extend(verts.iter().map(|q| *q + Vec3::new(0.0, 0.0, 0.3)));
        let mut t = m.triangles.clone();
        t.extend(slivers.iter().map(|f| f.map(|i| i + base)));
        let mut o = m.face_object.clone();
        o.extend([41, 41]);
        Mesh::new(v, None, t, Some(o)).unwrap()
    };
    // Through a PLY file.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("degenerate.ply");
    matfusion::io::ply::write_ply(&path, &m, &[], true).unwrap();
    let (m2, _) = load_mesh(&path).unwrap();
    assert_eq!(m2.triangles, m.triangles);
    assert_eq!(m2.face_object, m.face_object);
    for t in 0..zero_area.len() {
        assert_eq!(m2.face_area(mesh.triangles.len() + t), 0.0);
    }
    let (r, _d) = run(MemSequence::plain(frames), m2, small());
    assert_bounded(&r.snapshot);
    eprintln!(
        "degenerate: pixels {:?} vs clean {:?}",
        r.metrics.pixels, clean.metrics.pixels
    );
    for id in [40, 41] {
        let o = object(&r.snapshot, id);
        eprintln!("degenerate object {id}: {o:?}");
        assert_eq!(o.observations, 0, "object {id}");
        assert_eq!(o.uncertainty.observed_fraction, 0.0, "object {id}");
        assert!(!o.emitter, "object {id}");
    }
    assert_same_objects(&clean, &r, mesh.positions.len(), "degenerate triangles");
}

/// A fan of slivers 1e-6 m wide and 2 m long across the middle of the room, in view:
/// they can be hit (at most a few pixels) and occlude a negligible solid angle. Bounded; the
/// other objects' albedo within 2 % of the clean one.
#[test]
fn slivers_in_view_stay_bounded() {
    let mesh = sample_mesh();
    let frames = sample_frames(N);
    let (clean, _d0) = run(MemSequence::plain(frames.clone()), mesh.clone(), small());
    let mut verts = Vec::new();
    let mut tris = Vec::new();
    for k in 0..16u32 {
        let a = k as f32 / 16.0 * std::f32::consts::PI;
        let c = Vec3::new(2.0, 1.75, 1.3);
        let d = Vec3::new(a.cos(), a.sin(), 0.3);
        let w = Vec3::new(0.0, 0.0, 1e-6);
        verts.extend([c - d, c + d, c + d + w]);
        tris.push([3 * k, 3 * k + 1, 3 * k + 2]);
    }
    let m = with_object(&mesh, &verts, &tris, 42);
    let (r, _d) = run(MemSequence::plain(frames), m, small());
    assert_bounded(&r.snapshot);
    let o = object(&r.snapshot, 42);
    eprintln!("slivers: {o:?}");
    assert!(!o.emitter);
    let mut worst = (0.0f32, 0);
    for x in clean.snapshot.objects.iter() {
        let y = object(&r.snapshot, x.id);
        if let (Some(p), Some(q)) = (y.albedo, x.albedo) {
            for c in 0..3 {
                let d = (p[c] - q[c]).abs() / q[c].max(0.02);
                if d > worst.0 {
                    worst = (d, x.id);
                }
            }
        }
        assert_eq!(x.emitter, y.emitter, "object {}", x.id);
    }
    eprintln!(
        "slivers: largest albedo change {:.2} % (object {})",
        100.0 * worst.0,
        worst.1
    );
    assert!(worst.0 < 0.02, "object {}: {:.2} %", worst.1, 100.0 * worst.0);
}

/// The sample mesh unwelded: every face with three vertices of its own (duplicates of the
/// shared ones). The estimate per object is bit-identical to the welded mesh's.
#[test]
fn duplicate_vertices_change_no_object() {
    let mesh = sample_mesh();
    let frames = sample_frames(N);
    let (clean, _d0) = run(MemSequence::plain(frames.clone()), mesh.clone(), small());
    let mut p = Vec::new();
    let mut t = Vec::new();
    for f in &mesh.triangles {
        let b = p.len() as u32;
        p.extend(f.map(|i| mesh.positions[i as usize]));
        t.push([b, b + 1, b + 2]);
    }
    let m = Mesh::new(p, None, t, Some(mesh.face_object.clone())).unwrap();
    let (r, _d) = run(MemSequence::plain(frames), m, small());
    assert_bounded(&r.snapshot);
    assert_eq!(r.metrics.pixels, clean.metrics.pixels);
    for x in &clean.snapshot.objects {
        assert_eq!(x, object(&r.snapshot, x.id), "object {}", x.id);
    }
}

/// Shading normals absent (the sample's), flipped, or NaN (zeroed by `Mesh::new`), the
/// flipped ones through a PLY round trip: the estimate uses the winding, bit-identical.
/// Then the cabinet's winding flipped: its pixels see back faces, it is unobserved, the
/// estimate bounded.
#[test]
fn flipped_and_missing_normals() {
    let mesh = sample_mesh();
    assert!(mesh.normals.is_none());
    let frames = sample_frames(N);
    let (clean, _d0) = run(MemSequence::plain(frames.clone()), mesh.clone(), small());
    // Flipped (per-vertex: minus the mean of adjacent face normals).
    let mut n = vec![Vec3::ZERO; mesh.positions.len()];
    for (t, f) in mesh.triangles.iter().enumerate() {
        for &i in f {
            n[i as usize] -= mesh.face_normal(t);
        }
    }
    let flipped = Mesh::new(
        mesh.positions.clone(),
        Some(n),
        mesh.triangles.clone(),
        Some(mesh.face_object.clone()),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flipped.ply");
    matfusion::io::ply::write_ply(&path, &flipped, &[], true).unwrap();
    let (flipped, _) = load_mesh(&path).unwrap();
    assert!(flipped.normals.is_some());
    let nan = Mesh::new(
        mesh.positions.clone(),
        Some(vec![Vec3::NAN; mesh.positions.len()]),
        mesh.triangles.clone(),
        Some(mesh.face_object.clone()),
    )
    .unwrap();
    assert!(nan.normals.as_ref().unwrap().iter().all(|v| *v == Vec3::ZERO));
    for (m, what) in [(flipped, "flipped normals"), (nan, "NaN normals")] {
        let (r, _d) = run(MemSequence::plain(frames.clone()), m, small());
        assert_eq!(r.metrics.pixels, clean.metrics.pixels, "{what}");
        assert_same_objects(&clean, &r, mesh.positions.len(), what);
    }
    // The cabinet (9) turned inside out.
    const CAB: u32 = 9;
    let mut m = mesh.clone();
    for (t, f) in m.triangles.iter_mut().enumerate() {
        if mesh.face_object[t] == CAB {
            f.swap(1, 2);
        }
    }
    let (r, _d) = run(MemSequence::plain(frames), m, small());
    assert_bounded(&r.snapshot);
    let c = object(&clean.snapshot, CAB);
    let o = object(&r.snapshot, CAB);
    eprintln!(
        "inside-out cabinet: pixels {:?} (clean {:?}); {o:?}",
        r.metrics.pixels, clean.metrics.pixels
    );
    assert!(c.observations > 0, "the first frames see the cabinet");
    assert_eq!(o.observations, 0);
    assert_eq!(o.uncertainty.observed_fraction, 0.0);
    assert!(!o.emitter);
    assert!(r.metrics.pixels.back_facing > clean.metrics.pixels.back_facing);
    assert_eq!(r.metrics.pixels.selected, clean.metrics.pixels.selected);
}

/// A box hidden inside the cabinet: no camera can see it. Its report: no observations,
/// observed fraction 0, confidence below 0.5, not an emitter, finite (bounded).
#[test]
fn object_never_observed() {
    let (v, t) = closed_box(Vec3::new(0.5, 2.7, 0.2), Vec3::new(0.9, 3.0, 0.6));
    let m = with_object(&sample_mesh(), &v, &t, 43);
    let (r, _d) = run(MemSequence::plain(sample_frames(N)), m, small());
    assert_bounded(&r.snapshot);
    let o = object(&r.snapshot, 43);
    eprintln!("never observed: {o:?}");
    assert_eq!(o.observations, 0);
    assert_eq!(o.uncertainty.observed_fraction, 0.0);
    assert!(o.uncertainty.albedo_confidence < 0.5, "{o:?}");
    assert!(!o.emitter);
}

/// The first `n` frames of the sample that see one of its emitters (the ceiling light 7,
/// the window 8): a baseline whose lights are observed.
fn frames_seeing_lights(n: usize) -> Vec<Frame> {
    let mesh = sample_mesh();
    let caster = matfusion::raycast::RayCaster::new(&mesh);
    let seq = matfusion::io::sequence::open_sequence(sample()).unwrap();
    let mut out = Vec::new();
    for i in 0..seq.len() {
        let f = seq.read_frame(i).unwrap();
        let cam = matfusion::camera::Camera {
            pose: f.pose,
            intrinsics: f.intrinsics,
        };
        let w = f.image.width;
        let sees = (0..f.image.pixels.len() as u32).any(|i| {
            let (o, d) = cam.ray((i % w) as f32, (i / w) as f32);
            caster
                .closest_hit(o, d, 0.0, f32::INFINITY)
                .is_some_and(|h| h.object == 7 || h.object == 8)
        });
        if sees {
            out.push(f);
        }
        if out.len() == n {
            break;
        }
    }
    out
}

/// Mesh and poses moved by (1e4, -1e4, 1e4) m, on frames that see the lights. There the
/// input itself is quantised to f32's ulp (about 1e-3 m: vertices and camera centres), so
/// the estimate is not bit-identical; it must be close: the same emitters, observed pixels
/// within 1 %, every object's diffuse-reconstruction (apparent) albedo within 1.5 % of the
/// untranslated one. (The BRDF verdicts of these four frames' low-confidence lobes are not
/// compared: they flip on any perturbation.)
///
/// Found a defect: ray offsets scaled with the largest coordinate (3 cm at 1e4 m) and pixel
/// rays started 1e4 m from the origin, so every albedo came out lower, by a bias growing
/// with the offset (0.02 % at 1e2 m, 0.3 % at 1e3 m, 1.1 % at 1e4 m). Fixed by estimating
/// in working coordinates (`Mesh::working_origin`, applied by the pipeline to the mesh,
/// the poses and the mask boxes): now 0.02 %, 0.12 %, 0.54 % (the satin ball; the other
/// objects within 0.25 %), what remains being the quantisation of the input. Another
/// offset with `STRESS_FAR_OFFSET=D` (all three axes).
#[test]
fn scene_far_from_the_origin() {
    let offset = std::env::var("STRESS_FAR_OFFSET")
        .map(|v| Vec3::splat(v.parse().unwrap()))
        .unwrap_or(Vec3::new(1e4, -1e4, 1e4));
    let mesh = sample_mesh();
    let frames = frames_seeing_lights(N);
    let (near, _d0) = run(MemSequence::plain(frames.clone()), mesh.clone(), small());
    let mut far_mesh = mesh.clone();
    far_mesh.positions.iter_mut().for_each(|p| *p += offset);
    let plan = (0..N).map(|i| (i, 1.0)).collect();
    let given = far_mesh.positions.clone();
    let (far, d1) = run(MemSequence::new(frames, plan, offset), far_mesh, small());
    assert_bounded(&far.snapshot);
    // Working coordinates stay inside: the snapshot and albedo.ply carry the mesh as given.
    assert_eq!(far.snapshot.mesh.positions, given, "snapshot mesh in world coordinates");
    let written = matfusion::io::ply::read_ply(&d1.path().join("albedo.ply")).unwrap();
    assert_eq!(written.positions, given, "albedo.ply in world coordinates");
    let (pf, pn) = (&far.metrics.pixels, &near.metrics.pixels);
    eprintln!("far: pixels {pf:?}\nnear: pixels {pn:?}");
    assert!((pf.observed as f64 - pn.observed as f64).abs() < 0.01 * pn.observed as f64);
    let mut worst = (0.0f32, 0);
    for (x, y) in far.snapshot.objects.iter().zip(&near.snapshot.objects) {
        eprintln!(
            "object {}: apparent {:?} vs {:?}; albedo {:?} vs {:?}; diffuse_only {} {} conf {} {}",
            x.id,
            x.apparent_albedo,
            y.apparent_albedo,
            x.albedo,
            y.albedo,
            x.diffuse_only,
            y.diffuse_only,
            x.uncertainty.albedo_confidence,
            y.uncertainty.albedo_confidence
        );
        assert_eq!(x.emitter, y.emitter, "object {}", x.id);
        assert_eq!(
            x.apparent_albedo.is_some(),
            y.apparent_albedo.is_some(),
            "object {}",
            x.id
        );
        if let (Some(p), Some(q)) = (x.apparent_albedo, y.apparent_albedo) {
            for c in 0..3 {
                let d = (p[c] - q[c]).abs() / q[c].max(0.02);
                if d > worst.0 {
                    worst = (d, x.id);
                }
            }
        }
    }
    eprintln!(
        "far from the origin: largest apparent albedo change {:.2} % (object {})",
        100.0 * worst.0,
        worst.1
    );
    assert!(worst.0 < 0.015, "object {}: {:.2} %", worst.1, 100.0 * worst.0);
}

/// Frame 0's camera inside a closed 0.2 m box (object 44, faces outwards): every pixel of
/// frame 0 sees a back face, counted exactly; the other frames (outside the box) are
/// observed; nothing panics; bounded; the box unobserved from inside. Then every frame
/// inside the box: nothing observed at all, bounded, no emitter.
#[test]
fn camera_inside_a_closed_box() {
    let mesh = sample_mesh();
    let frames: Vec<Frame> = sample_frames(N);
    let px = frames[0].image.pixels.len() as u64;
    let c = frames[0].pose.centre();
    let (v, t) = closed_box(c - Vec3::splat(0.1), c + Vec3::splat(0.1));
    let m = with_object(&mesh, &v, &t, 44);
    // Frames 1.. must be outside the box for the count below.
    for f in &frames[1..] {
        assert!((f.pose.centre() - c).abs().max_element() > 0.1);
    }
    let (one, _d0) = run(MemSequence::plain(frames[..1].to_vec()), m.clone(), small());
    assert_eq!(one.metrics.pixels.back_facing, px, "{:?}", one.metrics.pixels);
    assert_eq!(one.metrics.pixels.observed, 0);
    assert_bounded(&one.snapshot);
    for o in &one.snapshot.objects {
        assert!(!o.emitter, "object {}", o.id);
        assert_eq!(o.observations, 0, "object {}", o.id);
    }
    let (r, _d) = run(MemSequence::plain(frames), m, small());
    assert_bounded(&r.snapshot);
    eprintln!("camera inside a box: pixels {:?}", r.metrics.pixels);
    assert!(r.metrics.pixels.back_facing >= px);
    assert!(r.metrics.pixels.observed > 0);
    let b = object(&r.snapshot, 44);
    eprintln!("the box: {b:?}");
    assert!(!b.emitter);
}
