//! A live view of the capture in [Rerun](https://rerun.io) (cargo feature `rerun`): what the
//! operator of a capture watches while scanning, saved to an `.rrd` file or streamed to a
//! running viewer.
//!
//! # What is logged
//! On the timeline `frame` (the frame's index in its sequence):
//! - `world/camera`: the camera-to-world pose of every integrated frame (`Transform3D`) and
//!   its `Pinhole` (OpenCV axes: x right, y down, z forward, Rerun's `RDF`);
//!   `world/camera/image`: the frame itself, tone mapped to sRGB (its 99th-percentile
//!   luminance white) and shrunk to at most [`RerunOptions::image_width`] pixels wide, every
//!   [`RerunOptions::image_every`]-th frame (replays only: a live stream's pixels are not
//!   kept);
//! - `world/camera_path`: the camera centres so far, one line strip;
//! - `world/albedo`: the mesh coloured by the current per-vertex albedo (sRGB preview of the
//!   linear albedo; emitters white), at every published snapshot;
//! - `world/coverage`: the same mesh coloured by what is still needed: **red** where no
//!   element around a vertex has an estimate (unobserved), **amber to yellow** where the
//!   albedo's confidence (the observed fraction of its irradiance) is below
//!   [`RerunOptions::confident`], **green** above it, emitters white: where to point the
//!   camera next;
//! - `coverage/unobserved`, `coverage/uncertain`: the fractions of the mesh's area that are
//!   red and amber, per snapshot;
//! - `objects/<name>/roughness` and `objects/<name>/specular`, each with `.../lo` and
//!   `.../hi` one sigma below and above (the fit's uncertainty), per snapshot, for objects
//!   with a lobe; `objects/<name>/albedo_confidence` for every object with an albedo;
//! - `latency/frame_ms`: each frame's latency (pixels in memory to integrated);
//!   `frames/observations`: the pixel observations it contributed.
//!
//! Logging runs on its own thread, fed by the pipeline's progress and snapshot channels; it
//! never feeds back into the estimate (a replay gives the same materials with and without
//! it).

use std::path::Path;

use crate::camera::Intrinsics;
use crate::color::linear_to_srgb8;
use crate::mesh::Mesh;
use crate::pipeline::Progress;
use crate::snapshot::{CameraView, MaterialSnapshot};
use crate::{Error, Result};

/// What the live view shows and how often.
#[derive(Clone, Copy, Debug)]
pub struct RerunOptions {
    /// Log the frame's image every this many integrated frames (0: never).
    pub image_every: u64,
    /// Largest width of a logged image, pixels (shrunk by whole factors).
    pub image_width: u32,
    /// Albedo confidence at or above which a vertex counts as confident (green).
    pub confident: f32,
}

impl Default for RerunOptions {
    fn default() -> Self {
        RerunOptions {
            image_every: 5,
            image_width: 320,
            confident: 0.8,
        }
    }
}

/// Red, for unobserved surfaces.
pub const UNOBSERVED: [u8; 3] = [230, 40, 40];
/// Green, for confident surfaces.
pub const CONFIDENT: [u8; 3] = [40, 200, 70];

/// The coverage colour of a vertex of confidence `c` (module docs).
pub fn coverage_colour(c: f32, confident: f32) -> [u8; 3] {
    if c.is_nan() || c <= 0.0 {
        UNOBSERVED
    } else if c >= confident {
        CONFIDENT
    } else {
        // Amber (low) to yellow (nearly confident).
        let t = (c / confident).clamp(0.0, 1.0);
        [245, (120.0 + 110.0 * t) as u8, 20]
    }
}

/// A recording of a capture's live view (module docs).
pub struct RerunView {
    rec: rerun::RecordingStream,
    opts: RerunOptions,
    path: Vec<[f32; 3]>,
    intrinsics: Option<Intrinsics>,
    mesh_logged: bool,
    triangles: Vec<[u32; 3]>,
}

fn rr_err(target: &str, e: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("Rerun ({target}): {e}"))
}

impl RerunView {
    /// Opens a recording: into the `.rrd` file `target` when it ends in `.rrd`, otherwise
    /// streamed to the viewer at the gRPC URL `target` (for example
    /// `rerun+http://127.0.0.1:9876/proxy`, what `rerun` listens on by default).
    pub fn open(target: &str, opts: RerunOptions) -> Result<Self> {
        let builder = rerun::RecordingStreamBuilder::new("matfusion");
        let rec = if target.ends_with(".rrd") {
            let path = Path::new(target);
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            }
            builder.save(path).map_err(|e| rr_err(target, e))?
        } else {
            builder
                .connect_grpc_opts(target.to_string())
                .map_err(|e| rr_err(target, e))?
        };
        Ok(RerunView {
            rec,
            opts,
            path: Vec::new(),
            intrinsics: None,
            mesh_logged: false,
            triangles: Vec::new(),
        })
    }

    fn log(&self, entity: &str, what: &impl rerun::AsComponents) {
        // A failing log call (a viewer gone) must not stop the capture: it is dropped.
        let _ = self.rec.log(entity, what);
    }

    /// Logs an integrated frame: camera pose and intrinsics, path, latency, observations.
    pub fn frame(&mut self, p: &Progress) {
        let v: &CameraView = &p.view;
        self.rec.set_time_sequence("frame", p.view.frame as i64);
        let m = v.pose.to_row_major();
        let rot = rerun::datatypes::Mat3x3::from([
            [m[0] as f32, m[4] as f32, m[8] as f32],
            [m[1] as f32, m[5] as f32, m[9] as f32],
            [m[2] as f32, m[6] as f32, m[10] as f32],
        ]);
        let t = [m[3] as f32, m[7] as f32, m[11] as f32];
        self.log("world/camera", &rerun::Transform3D::from_translation_mat3x3(t, rot));
        if self.intrinsics != Some(v.intrinsics) {
            let k = v.intrinsics;
            self.log(
                "world/camera/image",
                &rerun::Pinhole::from_focal_length_and_resolution([k.fx, k.fy], [k.width as f32, k.height as f32])
                    .with_principal_point([k.cx + 0.5, k.cy + 0.5]),
            );
            self.intrinsics = Some(k);
        }
        self.path.push(t);
        self.log("world/camera_path", &rerun::LineStrips3D::new([self.path.clone()]));
        self.log(
            "latency/frame_ms",
            &rerun::Scalars::single(p.latency.as_secs_f64() * 1e3),
        );
        self.log("frames/observations", &rerun::Scalars::single(p.observations as f64));
    }

    /// Whether frame number `used` (1-based count of integrated frames) gets its image.
    pub fn wants_image(&self, used: u64) -> bool {
        self.opts.image_every > 0 && (used - 1).is_multiple_of(self.opts.image_every)
    }

    /// Logs a frame's image (tone mapped and shrunk, module docs) at frame `index`.
    pub fn image(&mut self, index: u64, img: &crate::frame::HdrImage) {
        self.rec.set_time_sequence("frame", index as i64);
        let f = img.width.div_ceil(self.opts.image_width.max(1)).max(1);
        let (w, h) = (img.width / f, img.height / f);
        if w == 0 || h == 0 {
            return;
        }
        let scale = crate::eval::display::display_scale(img);
        let mut small = crate::frame::HdrImage {
            width: w,
            height: h,
            pixels: Vec::with_capacity((w * h) as usize),
            flags: Vec::new(),
        };
        for y in 0..h {
            for x in 0..w {
                let mut s = crate::Rgb::ZERO;
                for dy in 0..f {
                    for dx in 0..f {
                        let p = img.pixels[((y * f + dy) * img.width + x * f + dx) as usize];
                        if p.is_finite() {
                            s += p;
                        }
                    }
                }
                small.pixels.push(s / (f * f) as f32);
            }
        }
        let bytes = crate::eval::display::tone_map_srgb8(&small, scale);
        self.log("world/camera/image", &rerun::Image::from_rgb24(bytes, [w, h]));
    }

    /// Logs a published snapshot: the albedo and coverage meshes, the coverage fractions and
    /// every object's lobe and confidence.
    pub fn snapshot(&mut self, s: &MaterialSnapshot) {
        let mesh: &Mesh = &s.mesh;
        if let Some(v) = &s.view {
            self.rec.set_time_sequence("frame", v.frame as i64);
        }
        let emitter_ids: std::collections::BTreeSet<u32> =
            s.objects.iter().filter(|o| o.emitter).map(|o| o.id).collect();
        let mut is_emitter = vec![false; mesh.positions.len()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if emitter_ids.contains(&mesh.face_object[t]) {
                for &v in tri {
                    is_emitter[v as usize] = true;
                }
            }
        }
        let albedo: Vec<rerun::Color> = s
            .vertex_albedo
            .iter()
            .zip(&is_emitter)
            .map(|(a, &e)| {
                if e {
                    rerun::Color::from_rgb(255, 255, 255)
                } else {
                    rerun::Color::from_rgb(linear_to_srgb8(a.x), linear_to_srgb8(a.y), linear_to_srgb8(a.z))
                }
            })
            .collect();
        let coverage: Vec<rerun::Color> = s
            .vertex_confidence
            .iter()
            .zip(&is_emitter)
            .map(|(&c, &e)| {
                let [r, g, b] = if e {
                    [255, 255, 255]
                } else {
                    coverage_colour(c, self.opts.confident)
                };
                rerun::Color::from_rgb(r, g, b)
            })
            .collect();
        if !self.mesh_logged {
            self.triangles = mesh.triangles.clone();
            let positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| p.to_array()).collect();
            for entity in ["world/albedo", "world/coverage"] {
                let _ = self.rec.log_static(
                    entity,
                    &rerun::Mesh3D::new(positions.clone()).with_triangle_indices(self.triangles.clone()),
                );
            }
            self.mesh_logged = true;
        }
        self.log(
            "world/albedo",
            &rerun::Mesh3D::update_fields().with_vertex_colors(albedo),
        );
        self.log(
            "world/coverage",
            &rerun::Mesh3D::update_fields().with_vertex_colors(coverage),
        );

        // Coverage fractions by area (a face counts by the mean of its corners' state).
        let (mut total, mut unobserved, mut uncertain) = (0.0f64, 0.0f64, 0.0f64);
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if emitter_ids.contains(&mesh.face_object[t]) {
                continue;
            }
            let area = mesh.face_area(t) as f64;
            total += area;
            for &v in tri {
                let c = s.vertex_confidence[v as usize];
                if c.is_nan() || c <= 0.0 {
                    unobserved += area / 3.0;
                } else if c < self.opts.confident {
                    uncertain += area / 3.0;
                }
            }
        }
        if total > 0.0 {
            self.log("coverage/unobserved", &rerun::Scalars::single(unobserved / total));
            self.log("coverage/uncertain", &rerun::Scalars::single(uncertain / total));
        }

        for o in &s.objects {
            let name = o.name.clone().unwrap_or_else(|| format!("object_{}", o.id));
            let base = format!("objects/{name}");
            if let Some(_a) = o.albedo {
                self.log(
                    &format!("{base}/albedo_confidence"),
                    &rerun::Scalars::single(o.uncertainty.albedo_confidence as f64),
                );
            }
            if o.emitter || o.diffuse_only {
                continue;
            }
            for (what, value, sigma) in [
                ("roughness", o.roughness, o.uncertainty.roughness_sigma),
                ("specular", o.specular, o.uncertainty.specular_sigma),
            ] {
                self.log(&format!("{base}/{what}"), &rerun::Scalars::single(value as f64));
                if let Some(sd) = sigma {
                    self.log(
                        &format!("{base}/{what}/lo"),
                        &rerun::Scalars::single((value - sd) as f64),
                    );
                    self.log(
                        &format!("{base}/{what}/hi"),
                        &rerun::Scalars::single((value + sd) as f64),
                    );
                }
            }
        }
    }

    /// Flushes what is buffered (blocking until it is written or sent).
    pub fn flush(&self) -> Result<()> {
        self.rec.flush_blocking().map_err(|e| rr_err("flush", e))
    }
}

/// A replay followed in Rerun: frames as they are integrated (with an image every few,
/// read again from the sequence on the follower's thread) and snapshots as they are
/// published, until the run closes both channels.
pub struct Follow {
    /// Where the view goes.
    pub view: RerunView,
    /// The run's progress messages ([`crate::pipeline::Pipeline::progress`]).
    pub progress: crossbeam_channel::Receiver<Progress>,
    /// The run's snapshots ([`crate::pipeline::Pipeline::subscribe`]).
    pub snapshots: crossbeam_channel::Receiver<std::sync::Arc<MaterialSnapshot>>,
    /// The sequence, for the frames' images.
    pub reader: Box<dyn crate::io::sequence::SequenceReader>,
}

impl Follow {
    /// Logs until the run ends, then flushes the view (a failure is logged, not returned:
    /// the run's outputs do not depend on the view).
    pub fn run(self) {
        let Follow {
            mut view,
            progress,
            snapshots,
            reader,
        } = self;
        let (mut progress_open, mut snapshots_open) = (true, true);
        let (no_progress, no_snapshots) = (crossbeam_channel::never(), crossbeam_channel::never());
        while progress_open || snapshots_open {
            crossbeam_channel::select! {
                recv(if progress_open { &progress } else { &no_progress }) -> p => match p {
                    Ok(p) => {
                        view.frame(&p);
                        if view.wants_image(p.frames_used) {
                            if let Ok(f) = reader.read_frame(p.view.frame as usize) {
                                view.image(p.view.frame, &f.image);
                            }
                        }
                    }
                    Err(_) => progress_open = false,
                },
                recv(if snapshots_open { &snapshots } else { &no_snapshots }) -> s => match s {
                    Ok(s) => view.snapshot(&s),
                    Err(_) => snapshots_open = false,
                },
            }
        }
        if let Err(e) = view.flush() {
            log::warn!("{e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_colours() {
        assert_eq!(coverage_colour(0.0, 0.8), UNOBSERVED);
        assert_eq!(coverage_colour(f32::NAN, 0.8), UNOBSERVED);
        assert_eq!(coverage_colour(0.8, 0.8), CONFIDENT);
        assert_eq!(coverage_colour(1.0, 0.8), CONFIDENT);
        let low = coverage_colour(0.1, 0.8);
        let high = coverage_colour(0.7, 0.8);
        assert!(low != UNOBSERVED && low != CONFIDENT);
        assert!(high[1] > low[1], "yellower as the confidence grows");
    }
}
