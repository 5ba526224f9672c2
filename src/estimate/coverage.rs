//! Which bands of rows a real-time frame observes: those where the surfaces seen least so
//! far lie.
//!
//! A banded plan ([`crate::estimate::PixelPlan::layout`]) takes a few bands of rows per
//! frame, and its stratified choice moves them from frame to frame, so that a long capture
//! covers the whole view. A short walk does not: three bands of 32 rows out of 22, over 40
//! frames, can miss a window entirely, and a light that is never observed is missing from
//! every irradiance. So some of a frame's bands are chosen by what they would show:
//! [`BandCoverage`] casts a few probe rays per band through the frame's pose before it is
//! decoded ([`PROBE_ROWS`] rows of [`PROBE_COLUMNS`] per band: about 2 100 rays for a
//! 1200x680 frame), scores each band by the surface elements its probes reach, each
//! weighted by `1 / (1 + n)^2` with `n` the times the element was probed inside a chosen
//! band before, plus [`NEW_OBJECT_WEIGHT`]` / (1 + m)` for each object in the band, `m` the
//! times the object was, and takes the best [`crate::estimate::BandOptions::targeted`]
//! bands; the rest keep the stratified choice. The counts come from the probes alone (frame order, poses and the
//! mesh), never from what later stages did, so the choice is deterministic for a given
//! sequence and seed, whatever the thread timing.

use glam::Vec3;

use super::element::SurfaceElements;
use super::observe::BandLayout;
use crate::camera::Camera;
use crate::mesh::Mesh;
use crate::raycast::RayCaster;

/// Probe rays per band row.
pub const PROBE_COLUMNS: u32 = 32;

/// Rows of probes per band.
pub const PROBE_ROWS: u32 = 3;

/// What a band's first probe on an object never probed before is worth, in probes on
/// never-probed elements: a window or a lamp a few probes wide must win over a band of
/// floor that is new too.
pub const NEW_OBJECT_WEIGHT: f64 = 8.0;

/// How often each surface element and each object was probed inside a chosen band
/// (saturating).
#[derive(Clone, Debug)]
pub struct BandCoverage {
    counts: Vec<u8>,
    objects: Vec<u32>,
}

impl BandCoverage {
    /// No element probed yet, for `elements` surface elements.
    pub fn new(elements: usize) -> Self {
        BandCoverage {
            counts: vec![0; elements],
            objects: Vec::new(),
        }
    }

    fn object_count(&self, object: u32) -> f64 {
        f64::from(self.objects.get(object as usize).copied().unwrap_or(0))
    }

    /// The bands of `layout` to observe through `camera`: the `targeted` best-scoring bands
    /// (module docs; at most [`BandLayout::per_frame`]), then the layout's stratified choice
    /// ([`BandLayout::keyed_bands`]) for the rest, then the next best by score if the two
    /// coincide. Counts the chosen bands' probes. Ascending.
    pub fn choose(
        &mut self,
        layout: &BandLayout,
        camera: &Camera,
        mesh: &Mesh,
        caster: &RayCaster,
        elements: &SurfaceElements,
        targeted: usize,
    ) -> Vec<u32> {
        let k = layout.per_frame();
        let keyed = layout.keyed_bands();
        let targeted = targeted.min(k);
        if targeted == 0 {
            return keyed;
        }
        let (width, _) = layout.size();
        let probes: Vec<Vec<(u32, u32)>> = (0..layout.band_count())
            .map(|b| self.probe(layout.band_rows(b), width, camera, mesh, caster, elements))
            .collect();
        // Per band: each probe's element by how rarely it was probed, and each distinct
        // object in the band by how rarely its elements were.
        let score = |b: usize| -> f64 {
            let mut objects: Vec<u32> = probes[b].iter().map(|p| p.1).collect();
            objects.sort_unstable();
            objects.dedup();
            let elements: f64 = probes[b]
                .iter()
                .map(|&(e, _)| {
                    let n = f64::from(self.counts.get(e as usize).copied().unwrap_or(u8::MAX));
                    1.0 / ((1.0 + n) * (1.0 + n))
                })
                .sum();
            let new_objects: f64 = objects
                .iter()
                .map(|&o| NEW_OBJECT_WEIGHT / (1.0 + self.object_count(o)))
                .sum();
            elements + new_objects
        };
        // Best first; ties to the lower band (deterministic).
        let mut order: Vec<(usize, f64)> = (0..probes.len()).map(|b| (b, score(b))).collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut chosen: Vec<u32> = order.iter().take(targeted).map(|&(b, _)| b as u32).collect();
        for b in keyed.into_iter().chain(order.iter().map(|&(b, _)| b as u32)) {
            if chosen.len() >= k {
                break;
            }
            if !chosen.contains(&b) {
                chosen.push(b);
            }
        }
        chosen.sort_unstable();
        for &b in &chosen {
            for &(e, o) in &probes[b as usize] {
                if let Some(c) = self.counts.get_mut(e as usize) {
                    *c = c.saturating_add(1);
                }
                let o = o as usize;
                if o >= self.objects.len() {
                    self.objects.resize(o + 1, 0);
                }
                self.objects[o] = self.objects[o].saturating_add(1);
            }
        }
        chosen
    }

    /// The elements (and their objects) whose front the probes in `rows` reach:
    /// [`PROBE_ROWS`] rows evenly spaced down the band, [`PROBE_COLUMNS`] evenly spaced
    /// columns each.
    fn probe(
        &self,
        rows: std::ops::Range<u32>,
        width: u32,
        camera: &Camera,
        mesh: &Mesh,
        caster: &RayCaster,
        elements: &SurfaceElements,
    ) -> Vec<(u32, u32)> {
        let h = rows.end.saturating_sub(rows.start);
        if h == 0 {
            return Vec::new();
        }
        let mut out = Vec::with_capacity((PROBE_ROWS * PROBE_COLUMNS) as usize);
        for r in 0..PROBE_ROWS {
            let y = rows.start as f32 + (r as f32 + 0.5) * h as f32 / PROBE_ROWS as f32 - 0.5;
            for i in 0..PROBE_COLUMNS {
                let x = (i as f32 + 0.5) * width as f32 / PROBE_COLUMNS as f32 - 0.5;
                let (o, d) = camera.ray(x, y);
                let Some(hit) = caster.closest_hit(o, d, 0.0, f32::INFINITY) else {
                    continue;
                };
                let n: Vec3 = mesh.face_normal(hit.triangle as usize);
                // Back faces and degenerate triangles are not observed (observe's rules).
                #[allow(clippy::neg_cmp_op_on_partial_ord)]
                if !(-d.dot(n) > 0.0) {
                    continue;
                }
                out.push((elements.element_of(hit.triangle, hit.b1, hit.b2), hit.object));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Intrinsics, Pose};
    use crate::estimate::{BandOptions, ElementOptions, ObserveOptions, PixelPlan, PlanLayout};
    use crate::shapes::{shape_mesh, ShapeDesc};

    /// A 4 m room (object 1) with a small window (object 2) on the wall the camera faces,
    /// above the view's centre; a 640x480 frame whose 600-pixel budget takes 1 band of 15.
    fn room() -> (Mesh, Camera, BandLayout) {
        let mut mesh = shape_mesh(
            &ShapeDesc::Box {
                min: [-2.0, -2.0, 0.0],
                max: [2.0, 2.0, 3.0],
                inward: true,
            },
            1,
        )
        .unwrap();
        // On the wall y = 2, facing the room (-y): 0.3 m wide, 0.2 m high, 0.5 m above the eye.
        let window = shape_mesh(
            &ShapeDesc::Quad {
                origin: [-0.15, 1.99, 2.0],
                edge_u: [0.3, 0.0, 0.0],
                edge_v: [0.0, 0.0, 0.2],
            },
            2,
        )
        .unwrap();
        mesh.append(&window);
        let pose = Pose::look_at(Vec3::new(0.0, 0.0, 1.5), Vec3::new(0.0, 2.0, 1.5), Vec3::Z).unwrap();
        let camera = Camera {
            pose,
            intrinsics: Intrinsics::from_fov_x(640, 480, 70.0),
        };
        let opts = ObserveOptions {
            pixel_budget: 600,
            seed: 3,
            bands: Some(BandOptions {
                rows: 32,
                densify: 6,
                targeted: 1,
            }),
            ..ObserveOptions::default()
        };
        let PlanLayout::Banded(layout) = PixelPlan::layout(640, 480, 0, &opts) else {
            panic!("expected a banded plan");
        };
        (mesh, camera, layout)
    }

    /// The bands of `layout` that rows `top..=bottom` cross.
    fn bands_across(layout: &BandLayout, top: f32, bottom: f32) -> Vec<u32> {
        (0..layout.band_count())
            .filter(|&b| {
                let r = layout.band_rows(b);
                (r.start as f32) <= bottom && (r.end as f32) > top
            })
            .collect()
    }

    /// A never-seen window a few probes wide wins the targeted band over the wall around
    /// it, and once it is covered the next frame's band goes elsewhere; without targeted
    /// bands the choice is the stratified one.
    #[test]
    fn targeted_bands_go_to_what_was_seen_least() {
        let (mesh, camera, layout) = room();
        assert_eq!(layout.per_frame(), 1);
        let caster = RayCaster::new(&mesh);
        let elements = SurfaceElements::new(&mesh, &ElementOptions::default());
        let (_, top) = camera.project(Vec3::new(0.0, 1.99, 2.2)).unwrap();
        let (_, bottom) = camera.project(Vec3::new(0.0, 1.99, 2.0)).unwrap();
        let window_bands = bands_across(&layout, top, bottom);
        assert!(window_bands.len() < layout.band_count() as usize / 4);
        let mut cov = BandCoverage::new(elements.len());
        let first = cov.choose(&layout, &camera, &mesh, &caster, &elements, 1);
        assert_eq!(first.len(), 1);
        assert!(
            window_bands.contains(&first[0]),
            "band {first:?}; the window (rows {top:.0}-{bottom:.0}) is in {window_bands:?}"
        );
        let second = cov.choose(&layout, &camera, &mesh, &caster, &elements, 1);
        assert_eq!(second.len(), 1);
        assert_ne!(second, first, "the covered window's band again");
        // Deterministic: the same sequence of frames chooses the same bands.
        let mut again = BandCoverage::new(elements.len());
        assert_eq!(again.choose(&layout, &camera, &mesh, &caster, &elements, 1), first);
        assert_eq!(again.choose(&layout, &camera, &mesh, &caster, &elements, 1), second);
        // No targeted band: the layout's own stratified choice.
        let mut none = BandCoverage::new(elements.len());
        assert_eq!(
            none.choose(&layout, &camera, &mesh, &caster, &elements, 0),
            layout.keyed_bands()
        );
    }
}
