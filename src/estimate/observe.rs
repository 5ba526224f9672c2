//! From a frame to observations: which surface point each selected pixel sees, and what
//! radiance it saw there.
//!
//! **Which pixels.** A frame's [`PixelPlan`] is decided from its size, index and the
//! options alone, before the frame is decoded: the whole frame within the budget, else a
//! keyed regular grid, or (with [`ObserveOptions::bands`]) a denser grid confined to a few
//! bands of rows spread over the frame (or chosen by [`crate::estimate::coverage`]), which lets the decoder skip the compressed blocks
//! no selected pixel lies in (on a 1200x680 PIZ frame with 3000 pixels: 3 of 22 blocks).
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
    /// cover different pixels and the choice never depends on thread timing. With
    /// [`Self::bands`] the grid is confined to a few bands of rows ([`PixelPlan`]).
    pub pixel_budget: usize,
    /// Seed of the grid offsets.
    pub seed: u64,
    /// Drop pixels whose footprint straddles an edge (module docs). Costs four extra rays
    /// per pixel. Default true.
    pub reject_edges: bool,
    /// Confine a frame's selected pixels to a few bands of rows, so that its decoder reads
    /// only the compressed blocks that hold them ([`PixelPlan`]). `None` (the default):
    /// the grid covers the whole frame.
    pub bands: Option<BandOptions>,
}

impl Default for ObserveOptions {
    /// 200 000 pixels per frame (one million rays with the edge test: about 0.2 s at
    /// 5 M rays/s), seed 0, edges rejected, no bands.
    fn default() -> Self {
        ObserveOptions {
            pixel_budget: 200_000,
            seed: 0,
            reject_edges: true,
            bands: None,
        }
    }
}

/// Bands of rows that hold a frame's selected pixels ([`ObserveOptions::bands`]).
///
/// A compressed EXR stores its scanlines in blocks (32 rows for PIZ, B44 and DWAA, 16 for
/// ZIP and PXR24, 1 for RLE and ZIPS) that are decoded whole. A budget of a few thousand
/// pixels spread over a 1200x680 frame touches every block, so decoding costs as much as
/// for the whole frame; the same budget packed `densify` times more densely (in each axis)
/// into bands of `rows` rows touches about `1 / densify^2` of them. The bands are spread
/// over the frame's height (a stratified choice with a per-frame offset) and move from
/// frame to frame, so a few consecutive frames cover the whole view; where the pipeline
/// has the mesh at hand, [`Self::targeted`] of them go where the surfaces seen least lie
/// instead ([`crate::estimate::coverage`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BandOptions {
    /// Rows per band, aligned to multiples of it from the top (32: PIZ blocks).
    pub rows: u32,
    /// How many times denser than the whole-frame grid the pixels of a band are, per axis.
    pub densify: u32,
    /// Bands per frame chosen where the surfaces probed least so far lie
    /// ([`crate::estimate::coverage`]); the others keep the stratified choice. Used where the
    /// pipeline has the mesh at hand (decode, before the frame is read).
    pub targeted: u32,
}

impl Default for BandOptions {
    /// PIZ-aligned bands of 32 rows, 3 times denser per axis (about 1/9 of the blocks), two
    /// of a frame's bands chosen by coverage (`docs/benchmarks.md`, "Bands chosen by
    /// coverage").
    fn default() -> Self {
        BandOptions {
            rows: 32,
            densify: 3,
            targeted: 2,
        }
    }
}

/// The pixels of one frame that [`observe_planned`] casts: rows (ascending) crossed with a
/// regular set of columns. Computed before the frame is decoded, from its size, index and
/// the options alone, so a decoder can skip the rows no selected pixel lies in
/// ([`Self::rows`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PixelPlan {
    width: u32,
    height: u32,
    rows: Vec<u32>,
    x0: u32,
    x_stride: u32,
}

/// A frame's plan before its bands are chosen ([`PixelPlan::layout`]).
#[derive(Clone, Debug, PartialEq)]
pub enum PlanLayout {
    /// Not confined to bands: the whole frame or a grid over it.
    Plain(PixelPlan),
    /// Confined to bands of rows, which are still to be chosen.
    Banded(BandLayout),
}

/// The bands of rows a frame's plan may take, and the pixels it takes in each.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandLayout {
    width: u32,
    height: u32,
    band_rows: u32,
    band_count: u32,
    per_frame: usize,
    /// The stratified choice's offset, in `[0, 1)`.
    offset: f64,
    ox: u32,
    oy: u32,
    tx: u32,
    ty: u32,
}

impl BandLayout {
    /// Bands of the frame, from the top.
    pub fn band_count(&self) -> u32 {
        self.band_count
    }

    /// Bands a plan takes (within its pixel budget).
    pub fn per_frame(&self) -> usize {
        self.per_frame
    }

    /// The rows of band `band`.
    pub fn band_rows(&self, band: u32) -> std::ops::Range<u32> {
        let y0 = band * self.band_rows;
        y0.min(self.height)..(y0 + self.band_rows).min(self.height)
    }

    /// The frame size.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The stratified choice: [`Self::per_frame`] bands spread evenly over the frame, from
    /// a per-frame keyed offset, so that consecutive frames cover the whole view.
    pub fn keyed_bands(&self) -> Vec<u32> {
        let gap = self.band_count as f64 / self.per_frame as f64;
        (0..self.per_frame)
            .map(|j| (((j as f64 + self.offset) * gap) as u32).min(self.band_count - 1))
            .collect()
    }
}

impl PixelPlan {
    /// The plan of frame `frame_index` of a `width` x `height` sequence under `opts`
    /// ([`ObserveOptions::pixel_budget`], [`ObserveOptions::bands`]).
    pub fn new(width: u32, height: u32, frame_index: u64, opts: &ObserveOptions) -> Self {
        match Self::layout(width, height, frame_index, opts) {
            PlanLayout::Plain(plan) => plan,
            PlanLayout::Banded(l) => Self::banded(&l, &l.keyed_bands()),
        }
    }

    /// The plan of frame `frame_index`, or, when it is confined to bands of rows, the layout
    /// of its bands: which bands it takes is then the caller's ([`Self::banded`]; the
    /// stratified choice of [`Self::new`] is [`BandLayout::keyed_bands`]).
    pub fn layout(width: u32, height: u32, frame_index: u64, opts: &ObserveOptions) -> PlanLayout {
        let pixels = width as usize * height as usize;
        let budget = opts.pixel_budget.max(1);
        let all = |rows: Vec<u32>, x0, x_stride| PixelPlan {
            width,
            height,
            rows,
            x0,
            x_stride,
        };
        if pixels <= budget {
            return PlanLayout::Plain(all((0..height).collect(), 0, 1));
        }
        let s = ((pixels as f64 / budget as f64).sqrt().ceil() as u32).max(1);
        let grid = || {
            let mut rng = Pcg32::keyed(opts.seed, &[frame_index]);
            let (ox, oy) = (rng.below(s), rng.below(s));
            PlanLayout::Plain(all((oy..height).step_by(s as usize).collect(), ox, s))
        };
        let Some(b) = opts.bands.filter(|b| b.rows > 0 && b.densify > 1 && height > b.rows) else {
            return grid();
        };
        let band_rows = b.rows;
        let n_bands = height.div_ceil(band_rows);
        let t = s.div_ceil(b.densify).max(1);
        let per_band = band_rows.div_ceil(t) as usize * width.div_ceil(t) as usize;
        let k = budget.div_ceil(per_band).max(1);
        if k >= n_bands as usize {
            return grid();
        }
        let (mut ty, mut tx) = (t, t);
        if k == 1 {
            // One band holds more than the budget at the densified stride: thin it out,
            // rows first, then columns to fill the budget.
            ty = ((band_rows as f64 * width as f64 / budget as f64).sqrt().floor() as u32).max(1);
            let rows = band_rows.div_ceil(ty) as usize;
            tx = ((width as usize * rows).div_ceil(budget) as u32).max(1);
        }
        let mut rng = Pcg32::keyed(opts.seed, &[frame_index, 0xBA4D]);
        let offset = rng.next_f64();
        let (ox, oy) = (rng.below(tx), rng.below(ty));
        PlanLayout::Banded(BandLayout {
            width,
            height,
            band_rows,
            band_count: n_bands,
            per_frame: k,
            offset,
            ox,
            oy,
            tx,
            ty,
        })
    }

    /// The plan of a banded `layout` over the bands `bands` (indices below
    /// [`BandLayout::band_count`]; any order, duplicates ignored).
    pub fn banded(layout: &BandLayout, bands: &[u32]) -> Self {
        let mut bands: Vec<u32> = bands.iter().copied().filter(|&b| b < layout.band_count).collect();
        bands.sort_unstable();
        bands.dedup();
        let mut rows = Vec::new();
        for band in bands {
            let r = layout.band_rows(band);
            rows.extend((r.start + layout.oy..r.end).step_by(layout.ty as usize));
        }
        PixelPlan {
            width: layout.width,
            height: layout.height,
            rows,
            x0: layout.ox,
            x_stride: layout.tx,
        }
    }

    /// The selected rows, ascending.
    pub fn rows(&self) -> &[u32] {
        &self.rows
    }

    /// The selected columns of every selected row, ascending.
    pub fn columns(&self) -> impl Iterator<Item = u32> {
        (self.x0..self.width).step_by(self.x_stride as usize)
    }

    /// Number of selected pixels.
    pub fn len(&self) -> usize {
        self.rows.len() * self.columns().count()
    }

    /// Whether no pixel is selected.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether every row is selected (nothing for a decoder to skip).
    pub fn all_rows(&self) -> bool {
        self.rows.len() == self.height as usize
    }

    /// The frame size the plan is for.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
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
    /// The pixel (column, row; centres at integer coordinates) whose centre ray this is:
    /// with [`FrameObservations::camera`], the footprint the pixel's value averages over.
    pub pixel: [f32; 2],
}

/// One of the two surfaces a mixed pixel's footprint covers ([`MixedPixel`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixedPart {
    /// Object id of the surface.
    pub object: u32,
    /// Share of the footprint's sub-rays that reach it, in `(0, 1)`.
    pub fraction: f32,
    /// The triangle its sub-ray nearest the pixel centre hits.
    pub triangle: u32,
    /// Barycentric weights of that hit (second and third vertex).
    pub bary: [f32; 2],
    /// Unit direction from that hit towards the camera.
    pub wo: Vec3,
    /// Cosine between `wo` and the triangle's front normal, in `(0, 1]`.
    pub cos_o: f32,
}

/// A pixel whose footprint straddles exactly two objects' front faces (dropped as `edge`
/// from the observations): its value is `f_a L_a + f_b L_b`, which gives the radiance of
/// one surface once the other's is known (objects too small for a whole pixel).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixedPixel {
    /// The pixel's linear radiance.
    pub radiance: Rgb,
    /// The pixel (column, row).
    pub pixel: [f32; 2],
    /// The two surfaces, by ascending object id.
    pub parts: [MixedPart; 2],
}

/// Sub-ray offsets per axis of a mixed pixel's footprint: a 4 x 4 stratified grid, whose
/// shares are within 1/16 of the covered area for a straight edge.
const MIXED_GRID: [f32; 4] = [-0.375, -0.125, 0.125, 0.375];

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
    /// The camera the observations were taken with (`None` for observations made up
    /// without one): sub-pixel rays through an observation's footprint.
    pub camera: Option<Camera>,
    /// Observations in pixel order (row-major over the selected pixels).
    pub observations: Vec<Observation>,
    /// Edge pixels whose footprint covers exactly two objects' front faces, in pixel order
    /// (only when asked for: [`observe_planned_mixed`]); counted in `counts.edge`.
    pub mixed: Vec<MixedPixel>,
    /// Clipped pixels whose centre ray reached the front of a surface away from an edge, in
    /// pixel order (counted in `counts.clipped`): where the scene is brighter than the
    /// camera's range ([`super::radiance::RadianceField::clipped_objects`]).
    pub clipped: Vec<ClippedHit>,
    /// What happened to each selected pixel.
    pub counts: ObserveCounts,
}

/// A clipped pixel's centre hit: its true radiance is unknown, at least `radiance` (the
/// clip level in the channels that clipped, the value itself in the others).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClippedHit {
    /// Mesh triangle the pixel sees.
    pub triangle: u32,
    /// Barycentric weights of the triangle's second and third vertex at the hit point.
    pub bary: [f32; 2],
    /// The pixel's stored (clipped) linear value: a lower bound of its radiance.
    pub radiance: Rgb,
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
        let inside = |triangle: u32, [b1, b2]: [f32; 2]| {
            let Some(&[a, b, c]) = mesh.triangles.get(triangle as usize) else {
                return false;
            };
            let p = mesh.positions[a as usize] * (1.0 - b1 - b2)
                + mesh.positions[b as usize] * b1
                + mesh.positions[c as usize] * b2;
            boxes.iter().any(|m| m.contains(p))
        };
        let before = self.observations.len();
        self.observations.retain(|o| !inside(o.triangle, o.bary));
        self.clipped.retain(|o| !inside(o.triangle, o.bary));
        before - self.observations.len()
    }
}

enum PixelOutcome {
    Observed(Observation),
    /// Clipped; with where its centre ray hit (not on an edge).
    Clipped(Option<ClippedHit>),
    Invalid,
    NonFinite,
    Miss,
    BackFacing,
    Edge(Option<MixedPixel>),
}

/// Casts the selected pixels of `frame` against `mesh` (through `caster`, built over the
/// same mesh) and returns what they observed: [`observe_planned`] with the frame's
/// [`PixelPlan`] under `opts`.
pub fn observe_frame(frame: &Frame, mesh: &Mesh, caster: &RayCaster, opts: &ObserveOptions) -> FrameObservations {
    let plan = PixelPlan::new(frame.image.width, frame.image.height, frame.index, opts);
    observe_planned(frame, mesh, caster, &plan, opts.reject_edges)
}

/// Casts the pixels of `plan` (made for this frame's size; for another size the whole frame
/// is observed) against `mesh` and returns what they observed. Rows are processed in
/// parallel (rayon) and collected in order, so the result does not depend on the number of
/// threads. A selected pixel the decoder skipped ([`pixel_flags::NOT_DECODED`]) counts as
/// invalid.
pub fn observe_planned(
    frame: &Frame,
    mesh: &Mesh,
    caster: &RayCaster,
    plan: &PixelPlan,
    reject_edges: bool,
) -> FrameObservations {
    observe_planned_mixed(frame, mesh, caster, plan, reject_edges, false)
}

/// [`observe_planned`], and with `mixed` (and `reject_edges`) the edge pixels that cover
/// exactly two objects' front faces as [`MixedPixel`]s: 16 more rays per edge pixel.
pub fn observe_planned_mixed(
    frame: &Frame,
    mesh: &Mesh,
    caster: &RayCaster,
    plan: &PixelPlan,
    reject_edges: bool,
    mixed: bool,
) -> FrameObservations {
    let img = &frame.image;
    let camera = Camera {
        pose: frame.pose,
        intrinsics: frame.intrinsics,
    };
    let whole;
    let plan = if plan.size() == (img.width, img.height) {
        plan
    } else {
        whole = PixelPlan::new(
            img.width,
            img.height,
            frame.index,
            &ObserveOptions {
                pixel_budget: usize::MAX,
                ..ObserveOptions::default()
            },
        );
        &whole
    };
    let per_row: Vec<Vec<PixelOutcome>> = plan
        .rows()
        .par_iter()
        .map(|&y| {
            plan.columns()
                .map(|x| observe_pixel(img, &camera, mesh, caster, reject_edges, mixed, x, y))
                .collect()
        })
        .collect();
    let mut out = FrameObservations {
        frame_index: frame.index,
        camera_centre: frame.pose.centre(),
        camera: Some(camera),
        observations: Vec::new(),
        mixed: Vec::new(),
        clipped: Vec::new(),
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
            PixelOutcome::Clipped(hit) => {
                c.clipped += 1;
                out.clipped.extend(hit);
            }
            PixelOutcome::Invalid => c.invalid += 1,
            PixelOutcome::NonFinite => c.non_finite += 1,
            PixelOutcome::Miss => c.miss += 1,
            PixelOutcome::BackFacing => c.back_facing += 1,
            PixelOutcome::Edge(m) => {
                c.edge += 1;
                out.mixed.extend(m);
            }
        }
    }
    // A frame more than half of whose pixels clipped is overexposed (or broken): its
    // clipped pixels say nothing about where the light is brighter than the camera's range.
    if 2 * out.counts.clipped > out.counts.selected {
        out.clipped.clear();
    }
    out
}

#[inline]
#[allow(clippy::too_many_arguments)]
fn observe_pixel(
    img: &crate::frame::HdrImage,
    camera: &Camera,
    mesh: &Mesh,
    caster: &RayCaster,
    reject_edges: bool,
    mixed: bool,
    x: u32,
    y: u32,
) -> PixelOutcome {
    let flag = img.flag(x, y);
    if flag & (pixel_flags::INVALID | pixel_flags::NOT_DECODED) != 0 {
        return PixelOutcome::Invalid;
    }
    let radiance = img.get(x, y);
    let clipped = flag & pixel_flags::CLIPPED != 0;
    if !radiance.is_finite() || radiance.min_element() < 0.0 {
        return if clipped {
            PixelOutcome::Clipped(None)
        } else {
            PixelOutcome::NonFinite
        };
    }
    let (origin, dir) = camera.ray(x as f32, y as f32);
    let hit = caster.closest_hit(origin, dir, 0.0, f32::INFINITY);
    let n = hit.map(|h| mesh.face_normal(h.triangle as usize));
    let cos_o = n.map_or(0.0, |n| -dir.dot(n));
    let Some(hit) = hit else {
        return if clipped {
            PixelOutcome::Clipped(None)
        } else {
            PixelOutcome::Miss
        };
    };
    let n = n.unwrap_or(Vec3::ZERO);
    // Also true for NaN (a degenerate triangle's zero normal gives 0, caught too).
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(cos_o > 0.0) {
        return if clipped {
            PixelOutcome::Clipped(None)
        } else {
            PixelOutcome::BackFacing
        };
    }
    if reject_edges {
        let p = origin + dir * hit.t;
        for (dx, dy) in [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)] {
            let (o, d) = camera.ray(x as f32 + dx, y as f32 + dy);
            let edge = || {
                if clipped {
                    return PixelOutcome::Clipped(None);
                }
                PixelOutcome::Edge(
                    mixed
                        .then(|| mixed_pixel(camera, mesh, caster, radiance, x, y))
                        .flatten(),
                )
            };
            let Some(h) = caster.closest_hit(o, d, 0.0, f32::INFINITY) else {
                return edge();
            };
            let q = o + d * h.t;
            let same = h.object == hit.object
                && mesh.face_normal(h.triangle as usize).dot(n) > 0.99
                && (q - p).dot(n).abs() <= 0.01 * hit.t;
            if !same {
                return edge();
            }
        }
    }
    if clipped {
        return PixelOutcome::Clipped(Some(ClippedHit {
            triangle: hit.triangle,
            bary: [hit.b1, hit.b2],
            radiance,
        }));
    }
    PixelOutcome::Observed(Observation {
        triangle: hit.triangle,
        bary: [hit.b1, hit.b2],
        radiance,
        wo: -dir,
        cos_o: cos_o.min(1.0),
        pixel: [x as f32, y as f32],
    })
}

/// The footprint of pixel `(x, y)` on a 4 x 4 grid of sub-rays: a [`MixedPixel`] when
/// every sub-ray reaches the front of one of exactly two objects.
fn mixed_pixel(camera: &Camera, mesh: &Mesh, caster: &RayCaster, radiance: Rgb, x: u32, y: u32) -> Option<MixedPixel> {
    // Per object: sub-rays, and the hit nearest the pixel centre (squared offset).
    let mut parts: Vec<(u32, u32, f32, MixedPart)> = Vec::with_capacity(2);
    for dy in MIXED_GRID {
        for dx in MIXED_GRID {
            let (o, d) = camera.ray(x as f32 + dx, y as f32 + dy);
            let h = caster.closest_hit(o, d, 0.0, f32::INFINITY)?;
            let cos = -d.dot(mesh.face_normal(h.triangle as usize));
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(cos > 0.0) {
                return None;
            }
            let r2 = dx * dx + dy * dy;
            let part = MixedPart {
                object: h.object,
                fraction: 0.0,
                triangle: h.triangle,
                bary: [h.b1, h.b2],
                wo: -d,
                cos_o: cos.min(1.0),
            };
            match parts.iter().position(|p| p.0 == h.object) {
                Some(i) => {
                    let p = &mut parts[i];
                    p.1 += 1;
                    if r2 < p.2 {
                        (p.2, p.3) = (r2, part);
                    }
                }
                None if parts.len() < 2 => parts.push((h.object, 1, r2, part)),
                None => return None,
            }
        }
    }
    if parts.len() != 2 {
        return None;
    }
    parts.sort_by_key(|p| p.0);
    let n = (MIXED_GRID.len() * MIXED_GRID.len()) as f32;
    let part = |i: usize| MixedPart {
        fraction: parts[i].1 as f32 / n,
        ..parts[i].3
    };
    Some(MixedPixel {
        radiance,
        pixel: [x as f32, y as f32],
        parts: [part(0), part(1)],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Intrinsics, Pose};
    use crate::frame::HdrImage;

    #[test]
    fn counts_every_reason() {
        // A floor quad at z = 0 facing up, seen from above, half the view beyond its edge
        // (which falls inside a pixel column: exactly on a column of pixel corners, the
        // conservative triangle test counts the corner rays as hits, and no pixel straddles).
        let p = vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ];
        let mesh = Mesh::new(p, None, vec![[0, 1, 2], [0, 2, 3]], Some(vec![1, 1])).unwrap();
        let caster = RayCaster::new(&mesh);
        let k = Intrinsics::from_fov_x(8, 4, 90.0);
        let pose = Pose::look_at(Vec3::new(1.1, 0.0, 1.0), Vec3::new(1.1, 0.0, 0.0), Vec3::Y).unwrap();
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
                bands: None,
            },
        );
        assert!(obs.counts.selected <= 8 && obs.counts.selected >= 2, "{:?}", obs.counts);
    }

    /// A strip half a pixel wide on a floor, seen from above: it has no whole pixel, and the
    /// pixels it lies in come out as mixed pixels of the floor and the strip, the strip's
    /// share 1/2 (on the 4 x 4 grid), its hit on the strip; without `mixed`, none.
    #[test]
    fn a_strip_narrower_than_a_pixel_gives_mixed_pixels() {
        let mut p = vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ];
        // 8 pixels over 2 m at 1 m: a pixel is 0.25 m; the strip spans x in [0, 0.125].
        p.extend([
            Vec3::new(0.0, -1.0, 0.001),
            Vec3::new(0.125, -1.0, 0.001),
            Vec3::new(0.125, 1.0, 0.001),
            Vec3::new(0.0, 1.0, 0.001),
        ]);
        let tris = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
        let mesh = Mesh::new(p, None, tris, Some(vec![1, 1, 2, 2])).unwrap();
        let caster = RayCaster::new(&mesh);
        let k = Intrinsics::from_fov_x(8, 4, 90.0);
        let pose = Pose::look_at(Vec3::new(0.0, 0.0, 1.0), Vec3::ZERO, Vec3::Y).unwrap();
        let mut img = HdrImage::new(8, 4);
        img.pixels.iter_mut().for_each(|p| *p = Rgb::splat(0.5));
        img.flags = vec![0; 32];
        let frame = Frame {
            index: 0,
            timestamp: 0.0,
            pose,
            intrinsics: k,
            image: img,
            depth: None,
        };
        let plan = PixelPlan::new(8, 4, 0, &ObserveOptions::default());
        let obs = observe_planned_mixed(&frame, &mesh, &caster, &plan, true, true);
        assert!(
            obs.observations
                .iter()
                .all(|o| mesh.face_object[o.triangle as usize] == 1),
            "no whole pixel on the strip"
        );
        let on_strip: Vec<_> = obs.mixed.iter().filter(|m| m.parts[1].object == 2).collect();
        assert_eq!(on_strip.len(), 4, "one per row: {:?}", obs.mixed);
        for m in on_strip {
            assert_eq!(m.parts[0].object, 1);
            assert_eq!((m.parts[0].fraction, m.parts[1].fraction), (0.5, 0.5), "{m:?}");
            assert_eq!(mesh.face_object[m.parts[1].triangle as usize], 2);
            assert!((m.parts[1].cos_o - m.parts[1].wo.z).abs() < 1e-5);
        }
        assert!(obs.mixed.len() <= obs.counts.edge, "mixed pixels are edge pixels");
        let plain = observe_planned(&frame, &mesh, &caster, &plan, true);
        assert!(plain.mixed.is_empty() && plain.counts == obs.counts);
    }

    /// Without bands the plan is the regular grid of the documented stride and keyed
    /// offsets; with bands it stays near the budget, touches few bands, and the bands move
    /// so that consecutive frames cover the whole height.
    #[test]
    fn pixel_plans_grid_and_bands() {
        let (w, h) = (1200u32, 680u32);
        let opts = ObserveOptions {
            pixel_budget: 3000,
            seed: 9,
            ..ObserveOptions::default()
        };
        for f in 0..20u64 {
            let plan = PixelPlan::new(w, h, f, &opts);
            let s = 17; // ceil(sqrt(816000 / 3000))
            let mut rng = Pcg32::keyed(9, &[f]);
            let (ox, oy) = (rng.below(s), rng.below(s));
            assert_eq!(plan.rows(), (oy..h).step_by(s as usize).collect::<Vec<_>>().as_slice());
            assert_eq!(
                plan.columns().collect::<Vec<_>>(),
                (ox..w).step_by(s as usize).collect::<Vec<_>>()
            );
        }
        let banded = ObserveOptions {
            bands: Some(BandOptions::default()),
            ..opts
        };
        let mut seen = [false; 22];
        for f in 0..40u64 {
            let plan = PixelPlan::new(w, h, f, &banded);
            assert_eq!(plan, PixelPlan::new(w, h, f, &banded), "deterministic");
            assert!((2000..=4500).contains(&plan.len()), "frame {f}: {} pixels", plan.len());
            let mut bands: Vec<u32> = plan.rows().iter().map(|y| y / 32).collect();
            assert!(plan.rows().windows(2).all(|r| r[0] < r[1]) && *plan.rows().last().unwrap() < h);
            bands.dedup();
            assert!(bands.len() <= 3, "frame {f}: bands {bands:?}");
            // Spread over the height, not bunched.
            assert!(bands.windows(2).all(|b| b[1] - b[0] >= 5), "frame {f}: bands {bands:?}");
            bands.iter().for_each(|&b| seen[b as usize] = true);
        }
        assert!(seen.iter().all(|s| *s), "every band used within 40 frames: {seen:?}");
        // A redundant frame's small budget stays small in one band.
        let small = PixelPlan::new(
            w,
            h,
            3,
            &ObserveOptions {
                pixel_budget: 187,
                ..banded
            },
        );
        assert!((100..=300).contains(&small.len()), "{}", small.len());
        // A frame within the budget is observed whole, bands or not.
        let whole = PixelPlan::new(
            64,
            48,
            0,
            &ObserveOptions {
                pixel_budget: 5000,
                ..banded
            },
        );
        assert!(whole.all_rows() && whole.len() == 64 * 48);
    }
}
