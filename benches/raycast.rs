//! Rays per second of matfusion's ray caster against obvhs' own traversal of the same BVH
//! and the same rays (obvhs' `Triangle::intersect`), measured side by side, interleaved, in
//! one run; reports the median of the repetitions and the ratio. Also the path tracer's
//! rays per second on a small room.
//!
//! Then the same comparison for flat geometry: a box room tessellated into about 786k
//! coplanar, axis-aligned triangles (walls, floor and ceiling as a room scan has them), rays
//! leaving its surfaces, with the BVH built from padded triangle boxes (the default) and
//! unpadded (obvhs' own build), interleaved.
//!
//! `cargo bench --bench raycast` (env `MATFUSION_BENCH_SUBDIV` sets the spheres' subdivision,
//! default 5: ~330k triangles; `MATFUSION_BENCH_FLAT` the flat room's faces, default 786k).

use std::time::Instant;

use glam::{Vec3, Vec3A};
use matfusion::raycast::RayCaster;
use matfusion::rng::Pcg32;
use matfusion::scene::{shape_mesh, ShapeDesc};
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;
use rayon::prelude::*;

fn main() {
    let subdiv: u32 = std::env::var("MATFUSION_BENCH_SUBDIV")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    // A room (inward box) with a grid of icospheres.
    let mut mesh = shape_mesh(
        &ShapeDesc::Box {
            min: [-4.0, -4.0, 0.0],
            max: [4.0, 4.0, 3.0],
            inward: true,
        },
        0,
    )
    .unwrap();
    for i in 0..4 {
        for j in 0..4 {
            let c = [-3.0 + 2.0 * i as f32, -3.0 + 2.0 * j as f32, 1.0];
            mesh.append(
                &shape_mesh(
                    &ShapeDesc::Sphere {
                        center: c,
                        radius: 0.6,
                        subdivisions: subdiv,
                        smooth: false,
                    },
                    1 + i * 4 + j,
                )
                .unwrap(),
            );
        }
    }
    let t0 = Instant::now();
    let caster = RayCaster::new(&mesh);
    println!(
        "mesh: {} triangles, BVH built in {:.3} s",
        mesh.num_triangles(),
        t0.elapsed().as_secs_f64()
    );

    // Rays: half camera-like (coherent, from one point), half random (incoherent, from surfaces).
    let n_rays = 1_000_000usize;
    let mut rng = Pcg32::new(1, 2);
    let rays: Vec<(Vec3, Vec3)> = (0..n_rays)
        .map(|i| {
            let o = if i % 2 == 0 {
                Vec3::new(0.1, -3.5, 1.6)
            } else {
                Vec3::new(
                    rng.next_f32() * 7.0 - 3.5,
                    rng.next_f32() * 7.0 - 3.5,
                    rng.next_f32() * 2.8 + 0.1,
                )
            };
            let d = loop {
                let v = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
                if v.length_squared() > 1e-3 && v.length_squared() <= 1.0 {
                    break v.normalize();
                }
            };
            (o, d)
        })
        .collect();

    // The raw obvhs path: its triangles in BVH order and its own intersection routine.
    let bvh = caster.bvh();
    let raw_tris: Vec<Triangle> = bvh
        .primitive_indices
        .iter()
        .map(|&f| {
            let [a, b, c] = mesh.corners(f as usize);
            Triangle {
                v0: a.into(),
                v1: b.into(),
                v2: c.into(),
            }
        })
        .collect();

    let ours = || {
        rays.par_iter()
            .map(|&(o, d)| caster.closest_hit(o, d, 0.0, f32::INFINITY).map_or(0.0, |h| h.t as f64))
            .sum::<f64>()
    };
    let raw = || {
        rays.par_iter()
            .map(|&(o, d)| {
                let ray = Ray::new(Vec3A::from(o), Vec3A::from(d), 0.0, f32::INFINITY);
                let mut hit = RayHit::none();
                if bvh.ray_traverse(ray, &mut hit, |r, id| raw_tris[id].intersect(r)) {
                    hit.t as f64
                } else {
                    0.0
                }
            })
            .sum::<f64>()
    };
    let (s_ours, s_raw) = (ours(), raw());
    println!("checksum of hit distances: ours {s_ours:.3}, obvhs {s_raw:.3} (should agree closely)");

    let reps = 7;
    let (mo, mr) = interleaved_medians(reps, &ours, &raw);
    println!(
        "closest hit, {} rays, {} threads: matfusion {:.2} M rays/s, raw obvhs {:.2} M rays/s, ratio matfusion/raw = {:.3}",
        n_rays,
        rayon::current_num_threads(),
        n_rays as f64 / mo / 1e6,
        n_rays as f64 / mr / 1e6,
        mr / mo
    );

    let occl = || {
        rays.par_iter()
            .filter(|&&(o, d)| caster.occluded(o, d, 0.0, 2.0))
            .count()
    };
    let mut t_occ = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        std::hint::black_box(occl());
        t_occ.push(t.elapsed().as_secs_f64());
    }
    t_occ.sort_by(f64::total_cmp);
    println!(
        "occlusion (tmax 2 m): {:.2} M rays/s",
        n_rays as f64 / t_occ[reps / 2] / 1e6
    );

    flat_room(reps);
}

/// Padded against unpadded triangle boxes on a tessellated box room (module docs).
fn flat_room(reps: usize) {
    use matfusion::raycast::BuildQuality;
    let faces: usize = std::env::var("MATFUSION_BENCH_FLAT")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(700_000);
    let room = shape_mesh(
        &ShapeDesc::Box {
            min: [0.0, 0.0, 0.0],
            max: [6.0, 5.0, 2.8],
            inward: true,
        },
        0,
    )
    .unwrap();
    let mesh = matfusion::app::bench::subdivide(&room, faces).unwrap();
    let t0 = Instant::now();
    let padded = RayCaster::new(&mesh);
    let t_padded = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let unpadded = RayCaster::with_box_pad(&mesh, BuildQuality::default(), 0.0);
    let t_unpadded = t0.elapsed().as_secs_f64();
    // Rays from random points of random triangles into their hemisphere, as irradiance
    // sampling casts them.
    let mut rng = Pcg32::new(3, 4);
    let n_rays = 100_000usize;
    let nt = mesh.num_triangles();
    let rays: Vec<(Vec3, Vec3)> = (0..n_rays)
        .map(|_| {
            let t = ((rng.next_f32() * nt as f32) as usize).min(nt - 1);
            let [a, b, c] = mesh.corners(t);
            let (mut u, mut v) = (rng.next_f32(), rng.next_f32());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let n = mesh.face_normal(t);
            let d = loop {
                let w = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
                if w.length_squared() > 1e-3 && w.length_squared() <= 1.0 {
                    break w.normalize();
                }
            };
            let d = if d.dot(n) < 0.0 { -d } else { d };
            (padded.offset_origin(a + (b - a) * u + (c - a) * v, n, d), d)
        })
        .collect();
    let run = |c: &RayCaster| {
        rays.par_iter()
            .map(|&(o, d)| c.closest_hit(o, d, 0.0, f32::INFINITY).map_or(0.0, |h| h.t as f64))
            .sum::<f64>()
    };
    let (a, b) = (run(&padded), run(&unpadded));
    println!(
        "flat room: {nt} triangles, BVH built in {t_padded:.2} s padded, {t_unpadded:.2} s unpadded; \
         checksum of hit distances {a:.3} / {b:.3} (must agree)"
    );
    let (mp, mu) = interleaved_medians(reps.min(5), &|| run(&padded), &|| run(&unpadded));
    println!(
        "flat room closest hit, {} rays, {} threads: padded {:.2} M rays/s, unpadded {:.2} M rays/s, ratio padded/unpadded = {:.1}",
        n_rays,
        rayon::current_num_threads(),
        n_rays as f64 / mp / 1e6,
        n_rays as f64 / mu / 1e6,
        mu / mp
    );
}

/// Median wall times (seconds) of `a` and `b` over `reps` repetitions run alternately, so
/// that both see the same state of a shared machine.
fn interleaved_medians(reps: usize, a: &dyn Fn() -> f64, b: &dyn Fn() -> f64) -> (f64, f64) {
    let (mut ta, mut tb) = (Vec::new(), Vec::new());
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        std::hint::black_box(a());
        ta.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        std::hint::black_box(b());
        tb.push(t.elapsed().as_secs_f64());
    }
    ta.sort_by(f64::total_cmp);
    tb.sort_by(f64::total_cmp);
    (ta[ta.len() / 2], tb[tb.len() / 2])
}
