//! `matfusion resample`: an HDR sequence at another frame size, as a camera of that size
//! with the same optical centre and field of view (cropped to the new aspect) would see
//! it, for running the real-time budget on small renders at capture resolution (the zoo
//! is rendered at 256x192; real time is specified at 1200x680).
//!
//! The frames are scaled by `s = max(W / w, H / h)` (the smallest scale that covers the new
//! size) and cropped to `W x H` about their centre: radiance sampled bilinearly (linear
//! values, so the scaling keeps the radiometry), depth by the nearest pixel (a depth edge
//! must not become a ramp of depths no surface has). The intrinsics follow (pixel centres
//! at integers): `f' = f s`, `c' = (c + 0.5) s - 0.5 - offset`. The poses, mesh, truth and
//! held-out views are copied; `OUT/resample.json` records what was done. Upscaled frames
//! carry the original pixel noise spread over several pixels: a resampled frame has no
//! more information than the original.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::app::ldr::copy_companions;
use crate::frame::HdrImage;
use crate::io::image::{write_exr, ExrCompression, ExrPrecision};
use crate::io::sequence::{open_indexed, SequenceReader};
use crate::{Error, Result, Rgb};

/// What [`resample_sequence`] did (also `OUT/resample.json`).
#[derive(Clone, Debug, Serialize)]
pub struct ResampleReport {
    /// The sequence read.
    pub source: PathBuf,
    /// The sequence written.
    pub sequence: PathBuf,
    /// The source frame size.
    pub from: [u32; 2],
    /// The frame size written.
    pub to: [u32; 2],
    /// The scale applied before the crop.
    pub scale: f64,
    /// Frames written.
    pub frames: usize,
}

/// The map from a resampled image to its source: scale and crop offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resampling {
    /// Source size.
    pub from: [u32; 2],
    /// Target size.
    pub to: [u32; 2],
    /// Scale.
    pub scale: f64,
    /// Crop offset in the scaled image, pixels.
    pub offset: [f64; 2],
}

impl Resampling {
    /// The resampling from `from` to `to`: the smallest scale that covers `to`, cropped
    /// about the centre. Errors on an empty size.
    pub fn new(from: [u32; 2], to: [u32; 2]) -> Result<Self> {
        if from.contains(&0) || to.contains(&0) {
            return Err(Error::Invalid(format!(
                "resample: cannot resample {}x{} to {}x{}",
                from[0], from[1], to[0], to[1]
            )));
        }
        let scale = (to[0] as f64 / from[0] as f64).max(to[1] as f64 / from[1] as f64);
        let offset = [
            (from[0] as f64 * scale - to[0] as f64) * 0.5,
            (from[1] as f64 * scale - to[1] as f64) * 0.5,
        ];
        Ok(Resampling {
            from,
            to,
            scale,
            offset,
        })
    }

    /// The source coordinate (pixel centres at integers) of target coordinate `x` along
    /// axis `axis`.
    pub fn source_of(&self, x: f64, axis: usize) -> f64 {
        (x + self.offset[axis] + 0.5) / self.scale - 0.5
    }

    /// The principal point coordinate `c` (along `axis`) in the target image.
    pub fn principal_point(&self, c: f64, axis: usize) -> f64 {
        (c + 0.5) * self.scale - 0.5 - self.offset[axis]
    }

    /// `img` resampled bilinearly (edges clamped). Flags are not carried.
    pub fn radiance(&self, img: &HdrImage) -> HdrImage {
        let (w, h) = (img.width as usize, img.height as usize);
        let [tw, th] = self.to;
        let at = |x: usize, y: usize| img.pixels[y.min(h - 1) * w + x.min(w - 1)];
        let taps = |x: f64, n: usize| {
            let x = x.clamp(0.0, (n - 1) as f64);
            let i = x.floor() as usize;
            (i, (i + 1).min(n - 1), (x - i as f64) as f32)
        };
        let pixels: Vec<Rgb> = (0..th as usize)
            .into_par_iter()
            .flat_map_iter(|ty| {
                let (y0, y1, fy) = taps(self.source_of(ty as f64, 1), h);
                (0..tw as usize).map(move |tx| {
                    let (x0, x1, fx) = taps(self.source_of(tx as f64, 0), w);
                    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                    top * (1.0 - fy) + bottom * fy
                })
            })
            .collect();
        HdrImage {
            width: tw,
            height: th,
            pixels,
            flags: Vec::new(),
        }
    }

    /// A `from`-sized raster of `values` resampled by the nearest source pixel.
    pub fn nearest<T: Copy + Send + Sync>(&self, values: &[T]) -> Vec<T> {
        let [w, h] = self.from.map(|v| v as usize);
        let [tw, th] = self.to.map(|v| v as usize);
        let near = |x: f64, n: usize| (x.round().max(0.0) as usize).min(n - 1);
        (0..th)
            .flat_map(|ty| {
                let y = near(self.source_of(ty as f64, 1), h);
                (0..tw).map(move |tx| values[y * w + near(self.source_of(tx as f64, 0), w)])
            })
            .collect()
    }
}

/// Writes the HDR sequence `seq` (the layout of [`crate::io::sequence`]'s `hdr` reader:
/// `cam_params.json`, `traj.txt`, `results/frame%06d.exr`, optional 16-bit depth PNGs) at
/// `size` into `out` (module docs).
pub fn resample_sequence(seq: &Path, out: &Path, size: [u32; 2]) -> Result<ResampleReport> {
    let reader = open_indexed(seq)?;
    let params_path = seq.join("cam_params.json");
    let text = std::fs::read_to_string(&params_path).map_err(|e| Error::io(&params_path, e))?;
    let bad = |reason: String| Error::Invalid(format!("{}: {reason}", params_path.display()));
    let mut params: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let cam = params
        .get_mut("camera")
        .and_then(|c| c.as_object_mut())
        .ok_or_else(|| bad("no \"camera\" object".into()))?;
    let num = |cam: &serde_json::Map<String, serde_json::Value>, k: &str| {
        cam.get(k)
            .and_then(|v| v.as_f64())
            .ok_or_else(|| bad(format!("camera.{k} missing or not a number")))
    };
    let from = [num(cam, "w")? as u32, num(cam, "h")? as u32];
    let r = Resampling::new(from, size)?;
    let (fx, fy, cx, cy) = (num(cam, "fx")?, num(cam, "fy")?, num(cam, "cx")?, num(cam, "cy")?);
    cam.insert("w".into(), size[0].into());
    cam.insert("h".into(), size[1].into());
    cam.insert("fx".into(), (fx * r.scale).into());
    cam.insert("fy".into(), (fy * r.scale).into());
    cam.insert("cx".into(), r.principal_point(cx, 0).into());
    cam.insert("cy".into(), r.principal_point(cy, 1).into());
    let results = out.join("results");
    std::fs::create_dir_all(&results).map_err(|e| Error::io(&results, e))?;
    let json = serde_json::to_string_pretty(&params).map_err(|e| bad(e.to_string()))? + "\n";
    let dest = out.join("cam_params.json");
    std::fs::write(&dest, json).map_err(|e| Error::io(&dest, e))?;
    copy_companions(seq, out)?;
    for i in 0..reader.len() {
        let info = reader
            .frame_info(i)
            .ok_or_else(|| Error::Invalid(format!("resample: frame {i} has no metadata")))?;
        let frame = reader.read_frame(i)?;
        if [frame.image.width, frame.image.height] != from {
            return Err(Error::Invalid(format!(
                "{}: {}x{} frame in a {}x{} sequence",
                info.image_path.display(),
                frame.image.width,
                frame.image.height,
                from[0],
                from[1]
            )));
        }
        let k = info.source_index;
        let img = r.radiance(&frame.image);
        write_exr(
            results.join(format!("frame{k:06}.exr")),
            &img,
            ExrPrecision::Half,
            ExrCompression::PIZ,
        )?;
        if let Some(d) = &info.depth_path {
            let raw = image::open(d)
                .map_err(|e| Error::Image {
                    path: d.clone(),
                    reason: e.to_string(),
                })?
                .into_luma16();
            if [raw.width(), raw.height()] != from {
                return Err(Error::Invalid(format!(
                    "{}: {}x{} depth in a {}x{} sequence",
                    d.display(),
                    raw.width(),
                    raw.height(),
                    from[0],
                    from[1]
                )));
            }
            let values = r.nearest(raw.as_raw());
            let path = results.join(format!("depth{k:06}.png"));
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(size[0], size[1], values)
                .ok_or_else(|| Error::Invalid(format!("{}: depth buffer of the wrong size", path.display())))?
                .save(&path)
                .map_err(|e| Error::Image {
                    path: path.clone(),
                    reason: format!("cannot encode: {e}"),
                })?;
        }
    }
    let report = ResampleReport {
        source: seq.to_path_buf(),
        sequence: out.to_path_buf(),
        from,
        to: size,
        scale: r.scale,
        frames: reader.len(),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| Error::Invalid(e.to_string()))? + "\n";
    let path = out.join("resample.json");
    std::fs::write(&path, json).map_err(|e| Error::io(&path, e))?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_map_keeps_the_optical_axis_and_the_field_of_view() {
        let r = Resampling::new([256, 192], [1200, 680]).unwrap();
        assert!((r.scale - 4.6875).abs() < 1e-12);
        // The centre maps to the centre.
        assert!((r.source_of(599.5, 0) - 127.5).abs() < 1e-9);
        assert!((r.source_of(339.5, 1) - 95.5).abs() < 1e-9);
        assert!((r.principal_point(127.5, 0) - 599.5).abs() < 1e-9);
        assert!((r.principal_point(95.5, 1) - 339.5).abs() < 1e-9);
        // A ray through source pixel x leaves through target x' = (x + 0.5) s - 0.5 - o:
        // the angle (x - c) / f is the same on both sides.
        let (f, c) = (180.0, 127.5);
        let x = 30.0;
        let xt = (x + 0.5) * r.scale - 0.5 - r.offset[0];
        let (ft, ct) = (f * r.scale, r.principal_point(c, 0));
        assert!(((x - c) / f - (xt - ct) / ft).abs() < 1e-12);
        assert!(Resampling::new([0, 4], [4, 4]).is_err());
    }

    #[test]
    fn radiance_is_interpolated_linearly_and_depth_by_the_nearest_pixel() {
        // A horizontal ramp L = x: bilinear sampling reproduces it where it is not clamped.
        let mut img = HdrImage::new(8, 4);
        for y in 0..4 {
            for x in 0..8 {
                img.pixels[y * 8 + x] = Rgb::splat(x as f32);
            }
        }
        let r = Resampling::new([8, 4], [16, 8]).unwrap();
        let out = r.radiance(&img);
        for tx in 1..15 {
            let want = r.source_of(tx as f64, 0).clamp(0.0, 7.0) as f32;
            assert!((out.pixels[3 * 16 + tx].x - want).abs() < 1e-5, "{tx}");
        }
        // Depth: a step stays a step (no value between the two sides).
        let depth: Vec<u16> = (0..32).map(|i| if i % 8 < 4 { 1000 } else { 3000 }).collect();
        let d = r.nearest(&depth);
        assert_eq!(d.len(), 128);
        assert!(d.iter().all(|&v| v == 1000 || v == 3000));
        assert_eq!(d.iter().filter(|&&v| v == 1000).count(), 64);
    }
}
