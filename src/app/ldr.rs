//! `matfusion ldr`: an 8-bit capture made from an HDR sequence, as a camera would record it.
//!
//! Each frame's linear radiance is multiplied by an exposure, encoded with a camera
//! response ([`Response::encode`], sRGB by default), clipped to `[0, 1]`, quantised to 8 bits
//! and written as a JPEG (or PNG) in `OUT/results/frame%06d.jpg`; depth maps, poses,
//! intrinsics, the mesh, the truth and the held-out views (HDR, so that evaluation stays
//! radiometric) are copied. With [`LdrOptions::nice_slam`] the result is laid out as
//! NICE-SLAM's Replica download: `OUT/cam_params.json` above `OUT/NAME/{results, traj.txt}`.
//!
//! The exposure is given, or chosen so that a share of the sequence's pixels clips
//! ([`Exposure::ClipShare`]: the `1 - share` quantile of the pixels' largest channel, over
//! every frame, maps to the top code). `OUT/ldr.json` records what was done: the exposure,
//! the response, the quality and the share of clipped pixels.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::color::Response;
use crate::io::sequence::{open_indexed, SequenceReader};
use crate::{Error, Result};

/// How the exposure of an LDR conversion is set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Exposure {
    /// Multiply the linear radiance by this.
    Fixed(f32),
    /// Choose the exposure so that this share of all pixels clips (in `(0, 1)`).
    ClipShare(f32),
}

/// Options of [`convert_to_ldr`].
#[derive(Clone, Debug)]
pub struct LdrOptions {
    /// The exposure.
    pub exposure: Exposure,
    /// The camera response the codes are written with.
    pub response: Response,
    /// JPEG quality 1-100; `None` writes lossless 8-bit PNGs instead.
    pub jpeg_quality: Option<u8>,
    /// Lay the output out as NICE-SLAM's Replica download, the sequence in `OUT/NAME`.
    pub nice_slam: Option<String>,
}

impl Default for LdrOptions {
    fn default() -> Self {
        LdrOptions {
            exposure: Exposure::ClipShare(0.03),
            response: Response::Srgb,
            jpeg_quality: Some(92),
            nice_slam: None,
        }
    }
}

/// What [`convert_to_ldr`] did (also `OUT/ldr.json`).
#[derive(Clone, Debug, Serialize)]
pub struct LdrReport {
    /// The HDR sequence converted.
    pub source: PathBuf,
    /// The sequence folder written (`OUT`, or `OUT/NAME` in the NICE-SLAM layout).
    pub sequence: PathBuf,
    /// The exposure applied to the linear radiance.
    pub exposure: f32,
    /// The response's name (`srgb`, `gamma:G`, `linear`, `table`).
    pub response: String,
    /// JPEG quality, or `None` for PNG.
    pub jpeg_quality: Option<u8>,
    /// Frames written.
    pub frames: usize,
    /// Share of all pixels with some channel at code 255.
    pub clipped_share: f64,
}

/// Converts the HDR sequence `seq` into an 8-bit one in `out` (module docs).
pub fn convert_to_ldr(seq: &Path, out: &Path, opts: &LdrOptions) -> Result<LdrReport> {
    let reader = open_indexed(seq)?;
    let bad = |reason: String| Error::Invalid(format!("matfusion ldr: {reason}"));
    if let Some(q) = opts.jpeg_quality {
        if !(1..=100).contains(&q) {
            return Err(bad(format!("JPEG quality must be 1-100, got {q}")));
        }
    }
    let exposure = match opts.exposure {
        Exposure::Fixed(x) if x.is_finite() && x > 0.0 => x,
        Exposure::Fixed(x) => return Err(bad(format!("exposure must be positive, got {x}"))),
        Exposure::ClipShare(p) if p > 0.0 && p < 1.0 => exposure_for_clip_share(&reader, p)?,
        Exposure::ClipShare(p) => return Err(bad(format!("clipped share must be in (0, 1), got {p}"))),
    };
    let (top, dir) = match &opts.nice_slam {
        Some(name) => (out.to_path_buf(), out.join(name)),
        None => (out.to_path_buf(), out.to_path_buf()),
    };
    let results = dir.join("results");
    std::fs::create_dir_all(&results).map_err(|e| Error::io(&results, e))?;
    copy_file(&seq.join("cam_params.json"), &top.join("cam_params.json"))?;
    copy_companions(seq, &dir)?;
    let table = opts.response.table8();
    let (mut clipped, mut pixels) = (0u64, 0u64);
    for i in 0..reader.len() {
        let info = reader
            .frame_info(i)
            .ok_or_else(|| bad(format!("frame {i} has no metadata")))?;
        let frame = reader.read_frame(i)?;
        let img = &frame.image;
        let mut codes = Vec::with_capacity(img.pixels.len() * 3);
        for p in &img.pixels {
            let mut top_code = false;
            for c in p.to_array() {
                let code = encode8(&opts.response, &table, c * exposure);
                top_code |= code == 255;
                codes.push(code);
            }
            clipped += top_code as u64;
        }
        pixels += img.pixels.len() as u64;
        let k = info.source_index;
        let buf = image::RgbImage::from_raw(img.width, img.height, codes)
            .ok_or_else(|| bad(format!("frame {i}: image buffer of the wrong size")))?;
        let path = match opts.jpeg_quality {
            Some(q) => {
                let path = results.join(format!("frame{k:06}.jpg"));
                let file = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
                let mut w = std::io::BufWriter::new(file);
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut w, q)
                    .encode_image(&buf)
                    .map_err(|e| Error::Image {
                        path: path.clone(),
                        reason: format!("cannot encode: {e}"),
                    })?;
                path
            }
            None => {
                let path = results.join(format!("frame{k:06}.png"));
                buf.save(&path).map_err(|e| Error::Image {
                    path: path.clone(),
                    reason: format!("cannot encode: {e}"),
                })?;
                path
            }
        };
        log::debug!("wrote {}", path.display());
        if let Some(d) = &info.depth_path {
            copy_file(d, &results.join(format!("depth{k:06}.png")))?;
        }
    }
    let report = LdrReport {
        source: seq.to_path_buf(),
        sequence: dir.clone(),
        exposure,
        response: opts.response.to_string(),
        jpeg_quality: opts.jpeg_quality,
        frames: reader.len(),
        clipped_share: if pixels > 0 {
            clipped as f64 / pixels as f64
        } else {
            0.0
        },
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| bad(format!("ldr.json: {e}")))?;
    let path = top.join("ldr.json");
    std::fs::write(&path, json).map_err(|e| Error::io(&path, e))?;
    Ok(report)
}

/// The 8-bit code of a linear value: the response's encoding rounded to the nearest code
/// whose decoded value is closest (for sRGB, the usual `round(255 oetf(x))`).
fn encode8(response: &Response, table: &[f32; 256], linear: f32) -> u8 {
    if !linear.is_finite() || linear <= table[0] {
        return 0;
    }
    if linear >= table[255] {
        return 255;
    }
    (response.encode(linear) * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// The exposure at which a share `p` of the sequence's pixels has its largest channel above
/// the top code: over every frame, every 4th pixel. A pass of its own before the
/// conversion's: the exposure is one for the whole sequence, and holding its frames in
/// memory instead of reading them twice would not fit at Replica scale.
fn exposure_for_clip_share(reader: &dyn SequenceReader, p: f32) -> Result<f32> {
    let mut peaks: Vec<f32> = Vec::new();
    for i in 0..reader.len() {
        let f = reader.read_frame(i)?;
        peaks.extend(
            f.image
                .pixels
                .iter()
                .step_by(4)
                .map(|c| c.max_element())
                .filter(|v| v.is_finite()),
        );
    }
    if peaks.is_empty() {
        return Err(Error::Invalid(
            "matfusion ldr: the sequence has no finite pixels".into(),
        ));
    }
    let k = (((1.0 - p as f64) * peaks.len() as f64) as usize).min(peaks.len() - 1);
    let (_, q, _) = peaks.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    if q.is_nan() || *q <= 0.0 {
        return Err(Error::Invalid(format!(
            "matfusion ldr: the {:.1} % brightest pixels are black",
            100.0 * p
        )));
    }
    Ok(1.0 / *q)
}

/// Copies what a converted sequence keeps from `seq` into `dir`: the poses, the mesh and
/// scene description when present, the truth and the held-out views.
pub(crate) fn copy_companions(seq: &Path, dir: &Path) -> Result<()> {
    copy_file(&seq.join("traj.txt"), &dir.join("traj.txt"))?;
    for f in ["mesh.ply", "scene.json"] {
        if seq.join(f).is_file() {
            copy_file(&seq.join(f), &dir.join(f))?;
        }
    }
    for d in ["truth", "holdout", "holdout_diffuse"] {
        if seq.join(d).is_dir() {
            copy_dir(&seq.join(d), &dir.join(d))?;
        }
    }
    Ok(())
}

pub(crate) fn copy_file(from: &Path, to: &Path) -> Result<()> {
    if let Some(d) = to.parent() {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    std::fs::copy(from, to).map_err(|e| Error::io(from, e))?;
    Ok(())
}

pub(crate) fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| Error::io(to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| Error::io(from, e))? {
        let entry = entry.map_err(|e| Error::io(from, e))?;
        let p = entry.path();
        let dest = to.join(entry.file_name());
        if p.is_dir() {
            copy_dir(&p, &dest)?;
        } else {
            copy_file(&p, &dest)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_to_the_response() {
        let r = Response::Srgb;
        let t = r.table8();
        assert_eq!(encode8(&r, &t, 0.0), 0);
        assert_eq!(encode8(&r, &t, 1.0), 255);
        assert_eq!(encode8(&r, &t, 40.0), 255);
        assert_eq!(encode8(&r, &t, f32::NAN), 0);
        assert_eq!(encode8(&r, &t, 0.18), crate::color::linear_to_srgb8(0.18));
        let g = Response::Gamma(2.2);
        let tg = g.table8();
        for code in [1u8, 17, 128, 254] {
            assert_eq!(encode8(&g, &tg, tg[code as usize]), code);
        }
    }
}
