//! From a frame to observations: which surface point each selected pixel sees, and what
//! radiance it saw there.
//!
//! Each selected pixel's centre ray (pixel centres at integer coordinates, the pose's
//! OpenCV axes) is cast against the mesh; the first hit is the observed surface point.
//! A pixel is dropped, and counted by reason ([`ObserveCounts`]), when it is flagged by
//! the reader (clipped or invalid), its value is not finite or negative, its ray misses
//! the mesh, it sees the back of the hit triangle (or a degenerate one), or (with
//! [`ObserveOptions::reject_edges`]) its footprint straddles an edge. Back faces are
//! dropped because emitters emit from their front side only and the radiance field keeps
//! one side per element: the front side, which is the side the cameras of a room capture
//! look at.
//!
//! **Edges.** A pixel's value is the radiance averaged over its footprint (renderers and
//! sensors box-filter), but the observation is assigned to the point its centre ray hits.
//! Where the footprint straddles a silhouette or a crease, the pixel mixes two surfaces: a
//! ceiling pixel at the border of a lamp 40 times brighter carries a few per cent of lamp
//! light, enough to bias the ceiling's albedo by several per cent. The rays through the four
//! pixel corners are therefore cast too, and the pixel is dropped (counted as `edge`) unless
//! all four hit the same object on the plane of the centre hit (within 1 % of the ray
//! length) with a front normal within about 8 degrees of the centre's.

use glam::Vec3;
use rayon::prelude::*;

use crate::camera::Camera;
use crate::frame::{pixel_flags, Frame};
use crate::mesh::Mesh;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;
use crate::Rgb;

/// Which pixels of a frame to observe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObserveOptions {
    /// Largest number of pixels to cast per frame. A frame with at most this many pixels
    /// is observed whole; a larger one on a regular grid of stride
    /// `ceil(sqrt(pixels / budget))` in both axes, whose offset within the stride cell is
    /// drawn per frame from `Pcg32::keyed(seed, [frame index])`, so that successive frames
    /// cover different pixels and the choice never depends on thread timing.
    pub pixel_budget: usize,
    /// Seed of the grid offsets.
    pub seed: u64,
    /// Drop pixels whose footprint straddles an edge (module docs). Costs four extra rays
    /// per pixel. Default true.
    pub reject_edges: bool,
}

impl Default for ObserveOptions {
    /// 200 000 pixels per frame (one million rays with the edge test: about 0.2 s at
    /// 5 M rays/s), seed 0, edges rejected.
    fn default() -> Self {
        ObserveOptions {
            pixel_budget: 200_000,
            seed: 0,
            reject_edges: true,
        }
    }
}

/// One pixel's view of a surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Mesh triangle the pixel sees.
    pub triangle: u32,
    /// Barycentric weights of the triangle's second and third vertex at the hit point.
    pub bary: [f32; 2],
    /// The pixel's linear radiance.
    pub radiance: Rgb,
    /// Unit direction from the surface point towards the camera.
    pub wo: Vec3,
    /// Cosine between `wo` and the triangle's front normal, in `(0, 1]`.
    pub cos_o: f32,
}

/// How many of a frame's selected pixels became observations, and why the others did not.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObserveCounts {
    /// Pixels selected (the sum of all the other fields).
    pub selected: usize,
    /// Pixels that became observations.
    pub observed: usize,
    /// Dropped: flagged [`pixel_flags::CLIPPED`] (true radiance unknown, above the stored value).
    pub clipped: usize,
    /// Dropped: flagged [`pixel_flags::INVALID`] by the reader.
    pub invalid: usize,
    /// Dropped: not flagged, but a channel is NaN, infinite or negative.
    pub non_finite: usize,
    /// Dropped: the pixel ray hits nothing.
    pub miss: usize,
    /// Dropped: the ray hits the back of a triangle, or a degenerate triangle.
    pub back_facing: usize,
    /// Dropped: the pixel's footprint straddles an edge (a corner ray misses, hits another
    /// object, or leaves the centre hit's plane).
    pub edge: usize,
}

impl std::ops::AddAssign for ObserveCounts {
    fn add_assign(&mut self, o: Self) {
        self.selected += o.selected;
        self.observed += o.observed;
        self.clipped += o.clipped;
        self.invalid += o.invalid;
        self.non_finite += o.non_finite;
        self.miss += o.miss;
        self.back_facing += o.back_facing;
        self.edge += o.edge;
    }
}

/// The observations of one frame.
#[derive(Clone, Debug, Default)]
pub struct FrameObservations {
    /// [`Frame::index`] of the frame.
    pub frame_index: u64,
    /// Camera centre, world space.
    pub camera_centre: Vec3,
    /// Observations in pixel order (row-major over the selected pixels).
    pub observations: Vec<Observation>,
    /// What happened to each selected pixel.
    pub counts: ObserveCounts,
}

/// An axis-aligned box in world space (metres) whose surface points are masked out of the
/// observations: a moving person, a mirror, or (in tests) a part of a room a capture never
/// saw. Bounds are inclusive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaskBox {
    /// Minimum corner.
    pub min: Vec3,
    /// Maximum corner.
    pub max: Vec3,
}

impl MaskBox {
    /// True when `p` lies inside the box (bounds included).
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }
}

impl FrameObservations {
    /// Drops the observations whose surface point (on `mesh`, the mesh they were made on)
    /// lies inside any of `boxes`; returns how many were dropped. Masked observations are
    /// not counted in [`Self::counts`]: the pixels were seen, then deliberately discarded.
    pub fn drop_masked(&mut self, mesh: &Mesh, boxes: &[MaskBox]) -> usize {
        if boxes.is_empty() {
            return 0;
        }
        let before = self.observations.len();
        self.observations.retain(|o| {
            let Some(&[a, b, c]) = mesh.triangles.get(o.triangle as usize) else {
                return true;
            };
            let [b1, b2] = o.bary;
            let p = mesh.positions[a as usize] * (1.0 - b1 - b2)
                + mesh.positions[b as usize] * b1
                + mesh.positions[c as usize] * b2;
            !boxes.iter().any(|m| m.contains(p))
        });
        before - self.observations.len()
    }
}

enum PixelOutcome {
    Observed(Observation),
    Clipped,
    Invalid,
    NonFinite,
    Miss,
    BackFacing,
    Edge,
}

/// Casts the selected pixels of `frame` against `mesh` (through `caster`, built over the
/// same mesh) and returns what they observed. Rows are processed in parallel (rayon) and
/// collected in order, so the result does not depend on the number of threads.
pub fn observe_frame(frame: &Frame, mesh: &Mesh, caster: &RayCaster, opts: &ObserveOptions) -> FrameObservations {
    let img = &frame.image;
    let (w, h) = (img.width, img.height);
    let camera = Camera {
        pose: frame.pose,
        intrinsics: frame.intrinsics,
    };
    let pixels = w as usize * h as usize;
    let budget = opts.pixel_budget.max(1);
    let (stride, ox, oy) = if pixels <= budget {
        (1u32, 0u32, 0u32)
    } else {
        let s = ((pixels as f64 / budget as f64).sqrt().ceil() as u32).max(1);
        let mut rng = Pcg32::keyed(opts.seed, &[frame.index]);
        (s, rng.below(s), rng.below(s))
    };
    let rows: Vec<u32> = (oy..h).step_by(stride as usize).collect();
    let per_row: Vec<Vec<PixelOutcome>> = rows
        .par_iter()
        .map(|&y| {
            (ox..w)
                .step_by(stride as usize)
                .map(|x| observe_pixel(img, &camera, mesh, caster, opts.reject_edges, x, y))
                .collect()
        })
        .collect();
    let mut out = FrameObservations {
        frame_index: frame.index,
        camera_centre: frame.pose.centre(),
        observations: Vec::new(),
        counts: ObserveCounts::default(),
    };
    let c = &mut out.counts;
    for o in per_row.into_iter().flatten() {
        c.selected += 1;
        match o {
            PixelOutcome::Observed(ob) => {
                c.observed += 1;
                out.observations.push(ob);
            }
            PixelOutcome::Clipped => c.clipped += 1,
            PixelOutcome::Invalid => c.invalid += 1,
            PixelOutcome::NonFinite => c.non_finite += 1,
            PixelOutcome::Miss => c.miss += 1,
            PixelOutcome::BackFacing => c.back_facing += 1,
            PixelOutcome::Edge => c.edge += 1,
        }
    }
    out
}

#[inline]
fn observe_pixel(
    img: &crate::frame::HdrImage,
    camera: &Camera,
    mesh: &Mesh,
    caster: &RayCaster,
    reject_edges: bool,
    x: u32,
    y: u32,
) -> PixelOutcome {
    let flag = img.flag(x, y);
    if flag & pixel_flags::CLIPPED != 0 {
        return PixelOutcome::Clipped;
    }
    if flag & pixel_flags::INVALID != 0 {
        return PixelOutcome::Invalid;
    }
    let radiance = img.get(x, y);
    if !radiance.is_finite() || radiance.min_element() < 0.0 {
        return PixelOutcome::NonFinite;
    }
    let (origin, dir) = camera.ray(x as f32, y as f32);
    let Some(hit) = caster.closest_hit(origin, dir, 0.0, f32::INFINITY) else {
        return PixelOutcome::Miss;
    };
    let n = mesh.face_normal(hit.triangle as usize);
    let cos_o = -dir.dot(n);
    // Also true for NaN (a degenerate triangle's zero normal gives 0, caught too).
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(cos_o > 0.0) {
        return PixelOutcome::BackFacing;
    }
    if reject_edges {
        let p = origin + dir * hit.t;
        for (dx, dy) in [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)] {
            let (o, d) = camera.ray(x as f32 + dx, y as f32 + dy);
            let Some(h) = caster.closest_hit(o, d, 0.0, f32::INFINITY) else {
                return PixelOutcome::Edge;
            };
            let q = o + d * h.t;
            let same = h.object == hit.object
                && mesh.face_normal(h.triangle as usize).dot(n) > 0.99
                && (q - p).dot(n).abs() <= 0.01 * hit.t;
            if !same {
                return PixelOutcome::Edge;
            }
        }
    }
    PixelOutcome::Observed(Observation {
        triangle: hit.triangle,
        bary: [hit.b1, hit.b2],
        radiance,
        wo: -dir,
        cos_o: cos_o.min(1.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Intrinsics, Pose};
    use crate::frame::HdrImage;

    #[test]
    fn counts_every_reason() {
        // A floor quad at z = 0 facing up, seen from above, half the view beyond its edge.
        let p = vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ];
        let mesh = Mesh::new(p, None, vec![[0, 1, 2], [0, 2, 3]], Some(vec![1, 1])).unwrap();
        let caster = RayCaster::new(&mesh);
        let k = Intrinsics::from_fov_x(8, 4, 90.0);
        let pose = Pose::look_at(Vec3::new(1.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 0.0), Vec3::Y).unwrap();
        let mut img = HdrImage::new(8, 4);
        img.pixels.iter_mut().for_each(|p| *p = Rgb::splat(0.5));
        img.flags = vec![0; 32];
        img.flags[0] = pixel_flags::CLIPPED;
        img.flags[1] = pixel_flags::INVALID;
        img.pixels[2] = Rgb::new(f32::NAN, 0.0, 0.0);
        let frame = Frame {
            index: 0,
            timestamp: 0.0,
            pose,
            intrinsics: k,
            image: img,
            depth: None,
        };
        let obs = observe_frame(&frame, &mesh, &caster, &ObserveOptions::default());
        let c = obs.counts;
        assert_eq!(c.selected, 32);
        assert_eq!((c.clipped, c.invalid, c.non_finite), (1, 1, 1));
        assert!(c.miss > 0 && c.observed > 0, "{c:?}");
        assert!(c.edge > 0, "the quad's border crosses the view: {c:?}");
        assert_eq!(c.observed + c.miss + c.back_facing + c.edge + 3, 32);
        for o in &obs.observations {
            assert!((o.cos_o - o.wo.z).abs() < 1e-5 && (o.wo.length() - 1.0).abs() < 1e-5);
        }
        // From below, every hit is a back face.
        let pose = Pose::look_at(Vec3::new(0.0, 0.0, -1.0), Vec3::ZERO, Vec3::Y).unwrap();
        let frame = Frame { pose, ..frame };
        let obs = observe_frame(&frame, &mesh, &caster, &ObserveOptions::default());
        assert_eq!(obs.counts.observed, 0);
        assert!(obs.counts.back_facing > 0);
        // A budget below the pixel count selects a grid.
        let obs = observe_frame(
            &frame,
            &mesh,
            &caster,
            &ObserveOptions {
                pixel_budget: 8,
                seed: 3,
                reject_edges: true,
            },
        );
        assert!(obs.counts.selected <= 8 && obs.counts.selected >= 2, "{:?}", obs.counts);
    }
}
