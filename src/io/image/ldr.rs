//! 8- and 16-bit PNG and JPEG frames, linearised with the camera response (the sRGB EOTF by
//! default; clipped pixels flagged), and 16-bit PNG depth maps.

use std::path::Path;

use super::image_err;
use crate::color::Response;
use crate::frame::{pixel_flags, DepthMap, HdrImage};
use crate::{Error, Result, Rgb};

/// The 256-entry table of [`srgb_to_linear`] for 8-bit codes (computed in f64, then rounded).
pub(crate) fn srgb8_table() -> &'static [f32; 256] {
    static TABLE: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = [0.0f32; 256];
        for (i, v) in t.iter_mut().enumerate() {
            let c = i as f64 / 255.0;
            *v = if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            } as f32;
        }
        t
    })
}

/// The smallest 8-bit code of a JPEG frame that counts as clipped. JPEG's block quantisation
/// moves the codes of a saturated region by a few steps around its edges: on the zoo's 8-bit
/// captures (quality 92, 3 % of the pixels clipped before compression) 8.5 % of the clipped
/// pixels decode below 255 but only 0.2 % below 245, and of the pixels decoding at 245 or
/// above 99 % were clipped. Such a pixel kept as an observation reads a lamp's surroundings
/// at a fraction of their radiance. Lossless frames (PNG) clip at 255 only.
pub const JPEG_CLIP_CODE: u8 = 245;

fn decode_image(path: &Path) -> Result<(image::DynamicImage, Option<image::ImageFormat>)> {
    let reader = image::ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    let format = reader.format();
    let img = reader.decode().map_err(|e| match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => image_err(path, format!("cannot decode: {other}")),
    })?;
    Ok((img, format))
}

/// Reads an 8-bit PNG or JPEG (grey, grey+alpha, RGB or RGBA; alpha ignored) as sRGB and
/// linearises it exactly with the sRGB EOTF. Pixels with any channel at 255 (a PNG) or at
/// [`JPEG_CLIP_CODE`] or above (a JPEG) are flagged [`pixel_flags::CLIPPED`]. 16-bit PNGs are accepted too (EOTF evaluated per value,
/// clipped at 65535).
pub fn read_ldr_srgb(path: impl AsRef<Path>) -> Result<HdrImage> {
    read_ldr(path, &Response::Srgb)
}

/// [`read_ldr_srgb`] with the camera response `response` instead of sRGB (8-bit codes through
/// its 256-entry table, 16-bit values through [`Response::decode`]).
pub fn read_ldr(path: impl AsRef<Path>, response: &Response) -> Result<HdrImage> {
    read_ldr_rows(path, response, None)
}

/// [`read_ldr`] that linearises only the rows `rows` (ascending or not; out-of-range rows
/// ignored) and flags every pixel of the others [`pixel_flags::NOT_DECODED`]: the
/// compressed image is decoded whole (JPEG and PNG have no independent blocks), but the
/// per-pixel work is spent only where the frame's pixel plan looks.
pub fn read_ldr_rows(path: impl AsRef<Path>, response: &Response, rows: Option<&[u32]>) -> Result<HdrImage> {
    let path = path.as_ref();
    let (img, format) = decode_image(path)?;
    let (width, height) = (img.width(), img.height());
    let (w, n) = (width as usize, width as usize * height as usize);
    let mut pixels = vec![Rgb::ZERO; n];
    let mut flags = match rows {
        Some(_) => vec![pixel_flags::NOT_DECODED; n],
        None => Vec::new(),
    };
    let all: Vec<u32>;
    let rows = match rows {
        Some(r) => r,
        None => {
            all = (0..height).collect();
            &all
        }
    };
    use image::DynamicImage as D;
    match img {
        D::ImageLuma8(_) | D::ImageLumaA8(_) | D::ImageRgb8(_) | D::ImageRgba8(_) => {
            let own;
            let t = if *response == Response::Srgb {
                srgb8_table()
            } else {
                own = response.table8();
                &own
            };
            let rgb = img.into_rgb8();
            let raw = rgb.as_raw();
            let top = if format == Some(image::ImageFormat::Jpeg) {
                JPEG_CLIP_CODE
            } else {
                255
            };
            convert_rows(rows, w, height, &mut pixels, &mut flags, |i| {
                let (r, g, b) = (raw[3 * i], raw[3 * i + 1], raw[3 * i + 2]);
                (
                    Rgb::new(t[r as usize], t[g as usize], t[b as usize]),
                    r >= top || g >= top || b >= top,
                )
            });
        }
        D::ImageLuma16(_) | D::ImageLumaA16(_) | D::ImageRgb16(_) | D::ImageRgba16(_) => {
            let rgb = img.into_rgb16();
            let raw = rgb.as_raw();
            let f = |v: u16| response.decode(v as f32 / 65535.0);
            convert_rows(rows, w, height, &mut pixels, &mut flags, |i| {
                let (r, g, b) = (raw[3 * i], raw[3 * i + 1], raw[3 * i + 2]);
                (
                    Rgb::new(f(r), f(g), f(b)),
                    r == u16::MAX || g == u16::MAX || b == u16::MAX,
                )
            });
        }
        other => {
            return Err(image_err(
                path,
                format!("unsupported LDR colour type {:?}", other.color()),
            ));
        }
    }
    Ok(HdrImage {
        width,
        height,
        pixels,
        flags,
    })
}

/// Linearises the pixels of `rows` (of width `w`, below `height`) with `px(i) -> (linear,
/// clipped)`; `flags` is empty (allocated at the first clipped pixel) or holds every pixel.
fn convert_rows(
    rows: &[u32],
    w: usize,
    height: u32,
    pixels: &mut [Rgb],
    flags: &mut Vec<u8>,
    px: impl Fn(usize) -> (Rgb, bool),
) {
    for &y in rows.iter().filter(|&&y| y < height) {
        let row = y as usize * w;
        for i in row..row + w {
            let (c, clipped) = px(i);
            pixels[i] = c;
            if !flags.is_empty() {
                flags[i] = if clipped { pixel_flags::CLIPPED } else { 0 };
            } else if clipped {
                *flags = vec![0u8; pixels.len()];
                flags[i] = pixel_flags::CLIPPED;
            }
        }
    }
}

/// Reads a 16-bit single-channel PNG depth map; depth in metres is `value / units_per_metre`
/// and 0 means missing (kept as 0). Other colour types are an error.
pub fn read_depth_png(path: impl AsRef<Path>, units_per_metre: f32) -> Result<DepthMap> {
    let path = path.as_ref();
    if !(units_per_metre.is_finite() && units_per_metre > 0.0) {
        return Err(image_err(
            path,
            format!("depth units per metre must be positive, got {units_per_metre}"),
        ));
    }
    let (img, _) = decode_image(path)?;
    let image::DynamicImage::ImageLuma16(buf) = img else {
        return Err(image_err(
            path,
            format!("depth map must be a 16-bit grey PNG, found {:?}", img.color()),
        ));
    };
    let inv = 1.0 / units_per_metre;
    let (width, height) = buf.dimensions();
    let depth_m = buf.into_raw().into_iter().map(|v| v as f32 * inv).collect();
    Ok(DepthMap { width, height, depth_m })
}

#[cfg(test)]
mod tests {
    use super::super::read_frame_image;
    use super::super::tests::tmpdir;
    use super::*;
    use crate::color::srgb_to_linear;

    #[test]
    fn srgb_table_matches_formula() {
        let t = srgb8_table();
        assert_eq!(t[0], 0.0);
        assert_eq!(t[255], 1.0);
        // 10/255 = 0.0392 < 0.04045: linear segment.
        assert!((t[10] - (10.0 / 255.0) / 12.92).abs() < 1e-7);
        // 128/255 -> 0.2158605
        assert!((t[128] - 0.215_860_5).abs() < 1e-6, "{}", t[128]);
        for (i, v) in t.iter().enumerate() {
            assert!((v - srgb_to_linear(i as f32 / 255.0)).abs() < 1e-6);
        }
    }

    #[test]
    fn ldr_and_depth_png() {
        let dir = tmpdir();
        let p = dir.path().join("c.png");
        let buf = image::RgbImage::from_raw(2, 1, vec![128, 10, 0, 255, 20, 30]).unwrap();
        buf.save(&p).unwrap();
        let img = read_frame_image(&p).unwrap();
        assert!((img.get(0, 0).x - 0.215_860_5).abs() < 1e-6);
        assert_eq!(img.flag(0, 0), 0);
        assert_eq!(img.flag(1, 0), pixel_flags::CLIPPED);
        let d = dir.path().join("d.png");
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 1, vec![0u16, 5000])
            .unwrap()
            .save(&d)
            .unwrap();
        let dm = read_depth_png(&d, 5000.0).unwrap();
        assert_eq!(dm.depth_m, vec![0.0, 1.0]);
        // An 8-bit PNG is not a depth map.
        assert!(matches!(read_depth_png(&p, 5000.0), Err(Error::Image { .. })));
    }

    /// A JPEG of a saturated disc (code 255) on a grey ground (128), quality 92: the
    /// compression moves the disc's codes near its rim below 255, and the JPEG threshold
    /// flags them; the ground stays unflagged. The same image as a PNG flags the disc exactly.
    #[test]
    fn jpeg_clips_below_the_top_code() {
        let dir = tmpdir();
        let (w, h) = (64u32, 64u32);
        let inside = |x: u32, y: u32| (x as f32 - 31.5).powi(2) + (y as f32 - 31.5).powi(2) < 16.0f32.powi(2);
        let far = |x: u32, y: u32| (x as f32 - 31.5).powi(2) + (y as f32 - 31.5).powi(2) > 24.0f32.powi(2);
        let buf = image::RgbImage::from_fn(w, h, |x, y| image::Rgb(if inside(x, y) { [255; 3] } else { [128; 3] }));
        let jpg = dir.path().join("disc.jpg");
        let mut out = std::fs::File::create(&jpg).unwrap();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 92)
            .encode_image(&buf)
            .unwrap();
        drop(out);
        let decoded = image::open(&jpg).unwrap().into_rgb8();
        let below_top = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| inside(x, y) && decoded.get_pixel(x, y).0.iter().all(|&c| c < 255))
            .count();
        assert!(
            below_top > 0,
            "the encoder left every disc pixel at 255: nothing to test"
        );
        let img = read_ldr(&jpg, &Response::Srgb).unwrap();
        let (mut disc, mut flagged, mut ground_flagged) = (0, 0, 0);
        for y in 0..h {
            for x in 0..w {
                let f = img.flag(x, y) == pixel_flags::CLIPPED;
                if inside(x, y) {
                    disc += 1;
                    flagged += f as usize;
                } else if far(x, y) {
                    ground_flagged += f as usize;
                }
            }
        }
        assert!(
            flagged * 100 >= disc * 99,
            "{flagged} of {disc} disc pixels flagged ({below_top} below 255)"
        );
        assert_eq!(ground_flagged, 0);
        let png = dir.path().join("disc.png");
        buf.save(&png).unwrap();
        let img = read_ldr(&png, &Response::Srgb).unwrap();
        for y in 0..h {
            for x in 0..w {
                assert_eq!(
                    img.flag(x, y) == pixel_flags::CLIPPED,
                    inside(x, y),
                    "PNG pixel {x} {y}"
                );
            }
        }
    }

    /// Only the planned rows are linearised; the others are flagged not decoded, and the
    /// planned ones equal a whole read (a gamma response, to leave the sRGB table's path).
    #[test]
    fn planned_rows_only() {
        let dir = tmpdir();
        let p = dir.path().join("r.png");
        let mut codes: Vec<u8> = (0..18).map(|i| (i * 14) as u8).collect();
        codes[15] = 255;
        image::RgbImage::from_raw(2, 3, codes).unwrap().save(&p).unwrap();
        let g = Response::Gamma(2.2);
        let whole = read_ldr(&p, &g).unwrap();
        let part = read_ldr_rows(&p, &g, Some(&[2, 7])).unwrap();
        for x in 0..2 {
            assert_eq!(part.get(x, 2), whole.get(x, 2));
            assert_eq!(part.flag(x, 2), whole.flag(x, 2));
            for y in 0..2 {
                assert_eq!(part.flag(x, y), pixel_flags::NOT_DECODED);
            }
        }
        assert_eq!(whole.flag(1, 2), pixel_flags::CLIPPED);
        assert!((whole.get(0, 0).y - (14.0f32 / 255.0).powf(2.2)).abs() < 1e-6);
    }
}
