//! A unidirectional path tracer with next-event estimation, multiple importance sampling
//! (power heuristic) and Russian roulette, sharing matfusion's BRDF ([`DisneyBrdf`]).
//!
//! - Emitters are mesh triangles whose material has an emitted radiance; they emit from
//!   their front side only (the side of the counter-clockwise winding's normal).
//!   Materials reflect on both sides.
//! - Emitter triangles are chosen for next-event estimation in proportion to their
//!   power (luminance of the emitted radiance times area), then a point uniformly on
//!   the triangle.
//! - `max_depth` counts path vertices as Mitsuba's `path` integrator does: 1 renders
//!   only emitters seen directly, 2 adds direct lighting, and so on.
//! - Determinism: every pixel's random stream is keyed by (seed, pixel), so an image is
//!   the same bit for bit whatever the number of threads.

use glam::Vec3;
use rayon::prelude::*;

use crate::brdf::DisneyBrdf;
use crate::camera::Camera;
use crate::color::luminance;
use crate::frame::{DepthMap, HdrImage};
use crate::mesh::Mesh;
use crate::raycast::{Hit, RayCaster};
use crate::rng::Pcg32;
use crate::sampling::{mis_power, sample_triangle};
use crate::Rgb;

/// The material of a surface: a BRDF and an emitted radiance (front side only).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceMaterial {
    /// Reflectance.
    pub brdf: DisneyBrdf,
    /// Emitted radiance, linear RGB (zero for non-emitters).
    pub emission: Rgb,
}

/// Geometry plus materials, ready for path tracing.
pub struct ShadedScene<'a> {
    mesh: &'a Mesh,
    caster: &'a RayCaster,
    /// Material index of each triangle.
    tri_material: Vec<u32>,
    materials: Vec<SurfaceMaterial>,
    /// Optional per-vertex albedo overriding the material's (interpolated).
    vertex_albedo: Option<&'a [Rgb]>,
    /// Emitter triangles and the cumulative distribution of their power.
    emit_tris: Vec<u32>,
    emit_cdf: Vec<f32>,
    /// Probability of selecting triangle t for NEE (0 for non-emitters), per triangle.
    emit_select_pdf: Vec<f32>,
}

impl<'a> ShadedScene<'a> {
    /// Binds materials to a mesh: `material_of_object(id)` gives the material of each object
    /// id found in `mesh.face_object` (objects without one get a black non-emitter).
    pub fn new(
        mesh: &'a Mesh,
        caster: &'a RayCaster,
        material_of_object: impl Fn(u32) -> Option<SurfaceMaterial>,
    ) -> Self {
        let mut materials = Vec::new();
        let mut index_of = std::collections::HashMap::new();
        let black = SurfaceMaterial {
            brdf: DisneyBrdf {
                albedo: Rgb::ZERO,
                roughness: 1.0,
                specular: 0.0,
            },
            emission: Rgb::ZERO,
        };
        let tri_material: Vec<u32> = mesh
            .face_object
            .iter()
            .map(|&id| {
                *index_of.entry(id).or_insert_with(|| {
                    materials.push(material_of_object(id).unwrap_or(black));
                    (materials.len() - 1) as u32
                })
            })
            .collect();
        let mut emit_tris = Vec::new();
        let mut power = Vec::new();
        for (t, &m) in tri_material.iter().enumerate() {
            let e = materials[m as usize].emission;
            if e.max_element() > 0.0 {
                let p = luminance(e).max(1e-6 * e.max_element()) * mesh.face_area(t);
                if p > 0.0 && p.is_finite() {
                    emit_tris.push(t as u32);
                    power.push(p);
                }
            }
        }
        let total: f64 = power.iter().map(|&p| p as f64).sum();
        let mut emit_select_pdf = vec![0.0f32; mesh.num_triangles()];
        let mut emit_cdf = Vec::with_capacity(power.len());
        let mut acc = 0.0f64;
        for (&t, &p) in emit_tris.iter().zip(&power) {
            acc += p as f64;
            emit_cdf.push((acc / total) as f32);
            emit_select_pdf[t as usize] = (p as f64 / total) as f32;
        }
        if let Some(last) = emit_cdf.last_mut() {
            *last = 1.0;
        }
        ShadedScene {
            mesh,
            caster,
            tri_material,
            materials,
            vertex_albedo: None,
            emit_tris,
            emit_cdf,
            emit_select_pdf,
        }
    }

    /// Uses per-vertex albedo (interpolated over each triangle) instead of the materials'.
    pub fn with_vertex_albedo(mut self, albedo: &'a [Rgb]) -> Self {
        if albedo.len() == self.mesh.positions.len() {
            self.vertex_albedo = Some(albedo);
        }
        self
    }

    /// Number of emitting triangles.
    pub fn num_emitter_triangles(&self) -> usize {
        self.emit_tris.len()
    }

    /// The material of triangle `t`.
    #[inline]
    pub fn material(&self, t: u32) -> &SurfaceMaterial {
        &self.materials[self.tri_material[t as usize] as usize]
    }
}

/// Settings of a render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Samples per pixel.
    pub spp: u32,
    /// Maximum number of path vertices (1 = emitters only, 2 = direct lighting, ...).
    pub max_depth: u32,
    /// Russian roulette starts at this many vertices.
    pub rr_depth: u32,
    /// Seed of the random streams.
    pub seed: u64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            spp: 64,
            max_depth: 5,
            rr_depth: 5,
            seed: 1,
        }
    }
}

impl RenderSettings {
    /// The settings of view `view` of a set of views rendered with one `seed`: its own
    /// random streams (the seed mixed with the view's key), Russian roulette from vertex 5.
    pub fn for_view(spp: u32, max_depth: u32, seed: u64, view: u64) -> Self {
        RenderSettings {
            spp,
            max_depth,
            rr_depth: 5,
            seed: seed ^ view.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        }
    }
}

/// What a render cost.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RenderStats {
    /// Closest-hit rays cast.
    pub closest_rays: u64,
    /// Shadow (occlusion) rays cast.
    pub shadow_rays: u64,
}

impl std::ops::AddAssign for RenderStats {
    fn add_assign(&mut self, o: Self) {
        self.closest_rays += o.closest_rays;
        self.shadow_rays += o.shadow_rays;
    }
}

/// The path tracer over a [`ShadedScene`].
pub struct PathTracer<'s, 'a> {
    scene: &'s ShadedScene<'a>,
    settings: RenderSettings,
}

/// A point on a triangle: position, face normal and shading normal (front side).
struct SurfacePoint {
    p: Vec3,
    ng: Vec3,
    ns: Vec3,
}

/// A path vertex as it is shaded: position, geometric and shading normals on the side the
/// ray arrived from, and the direction back along the ray.
#[derive(Clone, Copy)]
struct Shading {
    p: Vec3,
    ng: Vec3,
    ns: Vec3,
    wo: Vec3,
}

impl<'s, 'a> PathTracer<'s, 'a> {
    /// A path tracer with the given settings.
    pub fn new(scene: &'s ShadedScene<'a>, settings: RenderSettings) -> Self {
        PathTracer { scene, settings }
    }

    fn surface(&self, tri: u32, b1: f32, b2: f32) -> SurfacePoint {
        let mesh = self.scene.mesh;
        let [a, b, c] = mesh.corners(tri as usize);
        let p = a * (1.0 - b1 - b2) + b * b1 + c * b2;
        let ng = mesh.face_normal(tri as usize);
        let ns = mesh.shading_normal(tri as usize, b1, b2);
        SurfacePoint { p, ng, ns }
    }

    fn albedo(&self, tri: u32, b1: f32, b2: f32, m: &SurfaceMaterial) -> Rgb {
        match self.scene.vertex_albedo {
            Some(va) => {
                let [i, j, k] = self.scene.mesh.triangles[tri as usize];
                va[i as usize] * (1.0 - b1 - b2) + va[j as usize] * b1 + va[k as usize] * b2
            }
            None => m.brdf.albedo,
        }
    }

    /// Radiance arriving at `origin` from direction `dir` (unit), one path sample.
    pub fn li(&self, origin: Vec3, dir: Vec3, rng: &mut Pcg32, stats: &mut RenderStats) -> Rgb {
        let sc = self.scene;
        let caster = sc.caster;
        let max_depth = self.settings.max_depth;
        let mut radiance = Rgb::ZERO;
        let mut beta = Rgb::ONE;
        let mut o = origin;
        let mut d = dir;
        // Solid-angle pdf of the BRDF sample that produced the current ray (None: camera ray).
        let mut prev_pdf: Option<f32> = None;
        let mut depth = 1u32;
        while depth <= max_depth {
            stats.closest_rays += 1;
            let Some(hit) = caster.closest_hit(o, d, 0.0, f32::INFINITY) else {
                break;
            };
            let sp = self.surface(hit.triangle, hit.b1, hit.b2);
            let mat = sc.material(hit.triangle);
            let wo = -d;
            let cos_front = sp.ng.dot(wo);
            if mat.emission.max_element() > 0.0 && cos_front > 0.0 {
                let w = self.emission_weight(&hit, cos_front, prev_pdf);
                radiance += beta * mat.emission * w;
            }
            if depth == max_depth {
                break;
            }
            // Two-sided reflection: shade on the side the ray arrived from.
            let (ng, mut ns) = if cos_front >= 0.0 {
                (sp.ng, sp.ns)
            } else {
                (-sp.ng, -sp.ns)
            };
            if ns.dot(wo) <= 0.0 {
                ns = ng;
            }
            let brdf = DisneyBrdf {
                albedo: self.albedo(hit.triangle, hit.b1, hit.b2, mat),
                ..mat.brdf
            };
            // Albedo 0 and specular 0 is a black body (documented): nothing is reflected.
            if brdf.albedo.max_element() <= 0.0 && brdf.specular <= 0.0 {
                break;
            }
            if !sc.emit_tris.is_empty() {
                let shading = Shading { p: sp.p, ng, ns, wo };
                if let Some(l) = self.next_event(&shading, &brdf, beta, rng, stats) {
                    radiance += l;
                }
            }
            // Continue the path by sampling the BRDF.
            let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
            let Some(s) = brdf.sample(ns, wo, u) else { break };
            if s.weight.max_element() <= 0.0 || ng.dot(s.wi) <= 0.0 || !s.weight.is_finite() {
                break;
            }
            beta *= s.weight;
            prev_pdf = Some(s.pdf);
            depth += 1;
            if depth > self.settings.rr_depth {
                let q = beta.max_element().min(0.95);
                if rng.next_f32() >= q {
                    break;
                }
                beta /= q;
            }
            o = caster.offset_origin(sp.p, ng, s.wi);
            d = s.wi;
        }
        radiance
    }

    /// The power heuristic's weight of emission reached by a path: 1 for a camera ray,
    /// else against next-event estimation having chosen the point hit (`prev_pdf` the
    /// solid-angle density of the BRDF sample that reached it, `cos_front` the cosine at the
    /// emitter).
    fn emission_weight(&self, hit: &Hit, cos_front: f32, prev_pdf: Option<f32>) -> f32 {
        let sc = self.scene;
        match prev_pdf {
            None => 1.0,
            Some(pdf_bsdf) => {
                let area = sc.mesh.face_area(hit.triangle as usize);
                let sel = sc.emit_select_pdf[hit.triangle as usize];
                let pdf_light = sel / area * hit.t * hit.t / cos_front;
                mis_power(pdf_bsdf, pdf_light)
            }
        }
    }

    /// Next-event estimation at a path vertex (the scene has emitters): an emitter triangle
    /// chosen by power, a point uniform on it, one shadow ray; the radiance it brings
    /// (times the path throughput `beta`), weighted by the power heuristic against BRDF
    /// sampling, or `None` when the sample contributes nothing.
    // `!(x > 0.0)` is deliberate: it is also true for NaN, which contributes nothing too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    fn next_event(
        &self,
        at: &Shading,
        brdf: &DisneyBrdf,
        beta: Rgb,
        rng: &mut Pcg32,
        stats: &mut RenderStats,
    ) -> Option<Rgb> {
        let sc = self.scene;
        let caster = sc.caster;
        let Shading { p, ng, ns, wo } = *at;
        let u = rng.next_f32();
        let k = sc.emit_cdf.partition_point(|&c| c <= u).min(sc.emit_tris.len() - 1);
        let et = sc.emit_tris[k];
        let (w0, w1, w2) = sample_triangle(rng.next_f32(), rng.next_f32());
        let [a, b, c] = sc.mesh.corners(et as usize);
        let q = a * w0 + b * w1 + c * w2;
        let ne = sc.mesh.face_normal(et as usize);
        let to = q - p;
        let dist2 = to.length_squared();
        if !(dist2 > 0.0) {
            return None;
        }
        let dist = dist2.sqrt();
        let wi = to / dist;
        let cos_e = -ne.dot(wi);
        if !(cos_e > 0.0 && ns.dot(wi) > 0.0 && ng.dot(wi) > 0.0) {
            return None;
        }
        let f = brdf.eval(ns, wo, wi);
        if !(f.max_element() > 0.0) {
            return None;
        }
        let origin = caster.offset_origin(p, ng, wi);
        let eps = caster.ray_epsilon();
        stats.shadow_rays += 1;
        if caster.occluded(origin, wi, 0.0, dist - 2.0 * eps) {
            return None;
        }
        let area = sc.mesh.face_area(et as usize);
        let pdf_light = sc.emit_select_pdf[et as usize] / area * dist2 / cos_e;
        let pdf_bsdf = brdf.pdf(ns, wo, wi);
        let w = mis_power(pdf_light, pdf_bsdf);
        let le = sc.material(et).emission;
        Some(beta * f * le * (ns.dot(wi) * w / pdf_light))
    }

    /// Renders one image: each pixel the mean of `spp` paths through points uniformly
    /// jittered over the pixel's footprint (box filter). Parallel over rows; deterministic.
    pub fn render(&self, camera: &Camera) -> (HdrImage, RenderStats) {
        let k = camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let spp = self.settings.spp.max(1);
        let rows: Vec<(Vec<Rgb>, RenderStats)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut stats = RenderStats::default();
                let row = (0..w)
                    .map(|x| {
                        let pixel = (y * w + x) as u64;
                        let mut rng = Pcg32::keyed(self.settings.seed, &[pixel]);
                        let mut sum = glam::DVec3::ZERO;
                        for _ in 0..spp {
                            let u = x as f32 + rng.next_f32() - 0.5;
                            let v = y as f32 + rng.next_f32() - 0.5;
                            let (o, d) = camera.ray(u, v);
                            let l = self.li(o, d, &mut rng, &mut stats);
                            if l.is_finite() {
                                sum += l.as_dvec3();
                            }
                        }
                        (sum / spp as f64).as_vec3()
                    })
                    .collect();
                (row, stats)
            })
            .collect();
        let mut img = HdrImage::new(k.width, k.height);
        let mut stats = RenderStats::default();
        for (y, (row, s)) in rows.into_iter().enumerate() {
            img.pixels[y * w..(y + 1) * w].copy_from_slice(&row);
            stats += s;
        }
        (img, stats)
    }

    /// Renders one image progressively, with more samples where they matter: a first pass
    /// of a quarter of the budget (at least 4 paths per pixel) measures each pixel's
    /// variance; the rest of the budget (`settings.spp` paths per pixel on average) goes to
    /// the pixels in proportion to their standard deviation relative to their brightness
    /// (`sigma / (mean + 1 % of the image's mean)`, the allocation that minimises the summed
    /// relative variance), at most 16 x `spp` per pixel. Each pixel's value is the mean of
    /// all its paths (the allocation depends on the first pass, a bias far below the noise
    /// it removes). Parallel over rows; deterministic. Returns the image, the statistics and
    /// the paths traced per pixel.
    pub fn render_progressive(&self, camera: &Camera) -> (HdrImage, RenderStats, Vec<u32>) {
        let k = camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let spp = self.settings.spp.max(1);
        let first = (spp / 4).max(4).min(spp);
        let trace = |x: usize, y: usize, n: u32, pass: u64, stats: &mut RenderStats| {
            let pixel = (y * w + x) as u64;
            let mut rng = Pcg32::keyed(self.settings.seed, &[pixel, pass]);
            let (mut sum, mut sq) = (glam::DVec3::ZERO, 0.0f64);
            for _ in 0..n {
                let u = x as f32 + rng.next_f32() - 0.5;
                let v = y as f32 + rng.next_f32() - 0.5;
                let (o, d) = camera.ray(u, v);
                let l = self.li(o, d, &mut rng, stats);
                if l.is_finite() {
                    sum += l.as_dvec3();
                    sq += (luminance(l) as f64).powi(2);
                }
            }
            (sum, sq)
        };
        let pass = |counts: &(dyn Fn(usize) -> u32 + Sync), key: u64| -> (Vec<(glam::DVec3, f64)>, RenderStats) {
            let rows: Vec<(Vec<(glam::DVec3, f64)>, RenderStats)> = (0..h)
                .into_par_iter()
                .map(|y| {
                    let mut stats = RenderStats::default();
                    let row = (0..w)
                        .map(|x| trace(x, y, counts(y * w + x), key, &mut stats))
                        .collect();
                    (row, stats)
                })
                .collect();
            let mut all = Vec::with_capacity(w * h);
            let mut stats = RenderStats::default();
            for (row, s) in rows {
                all.extend(row);
                stats += s;
            }
            (all, stats)
        };
        let (p1, mut stats) = pass(&|_| first, 0);
        // Relative standard deviation of each pixel's paths.
        let n1 = first as f64;
        let means: Vec<f64> = p1.iter().map(|(s, _)| luminance(s.as_vec3()) as f64 / n1).collect();
        let floor = 0.01 * means.iter().sum::<f64>() / means.len().max(1) as f64 + 1e-12;
        let weight: Vec<f64> = p1
            .iter()
            .zip(&means)
            .map(|((_, sq), m)| ((sq / n1 - m * m).max(0.0)).sqrt() / (m + floor))
            .collect();
        let total_w: f64 = weight.iter().sum();
        let rest = (spp - first) as f64 * (w * h) as f64;
        let cap = 16 * spp;
        let extra: Vec<u32> = weight
            .iter()
            .map(|&wt| {
                if total_w > 0.0 {
                    ((rest * wt / total_w).round() as u32).min(cap - first)
                } else {
                    spp - first
                }
            })
            .collect();
        let (p2, s2) = pass(&|i| extra[i], 1);
        stats += s2;
        let mut img = HdrImage::new(k.width, k.height);
        let mut counts = Vec::with_capacity(w * h);
        for (i, px) in img.pixels.iter_mut().enumerate() {
            let n = first + extra[i];
            *px = ((p1[i].0 + p2[i].0) / n as f64).as_vec3();
            counts.push(n);
        }
        (img, stats, counts)
    }

    /// The z-depth (metres along the optical axis) and object id seen through each pixel
    /// centre; depth 0 and id `u32::MAX` where nothing is hit.
    pub fn depth_and_ids(&self, camera: &Camera) -> (DepthMap, Vec<u32>) {
        let k = camera.intrinsics;
        let z_axis = camera.pose.rotation().z_axis;
        let (depth, ids): (Vec<f32>, Vec<u32>) = (0..k.width as usize * k.height as usize)
            .into_par_iter()
            .map(|i| {
                let (x, y) = ((i % k.width as usize) as f32, (i / k.width as usize) as f32);
                let (o, d) = camera.ray(x, y);
                match self.scene.caster.closest_hit(o, d, 0.0, f32::INFINITY) {
                    Some(hit) => (hit.t * d.dot(z_axis), hit.object),
                    None => (0.0, u32::MAX),
                }
            })
            .unzip();
        (
            DepthMap {
                width: k.width,
                height: k.height,
                depth_m: depth,
            },
            ids,
        )
    }
}
