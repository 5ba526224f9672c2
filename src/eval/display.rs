//! Turning images and error maps into 8-bit pictures for people: tone mapping of linear
//! radiance for display, normalisation of unbounded error maps, and side-by-side strips.
//!
//! Part of the numerical core: pixel buffers in, pixel buffers out; no IO. Buffers are
//! interleaved 8-bit sRGB, 3 bytes a pixel, row-major from the top-left.

pub use crate::color::{linear_to_srgb, luminance};
use crate::frame::HdrImage;

use super::metrics::percentile;

/// The percentile of the reference's luminance that display tone mapping maps to white.
pub const DISPLAY_WHITE_PERCENTILE: f64 = 99.0;

/// The exposure scale that maps the [`DISPLAY_WHITE_PERCENTILE`]-th percentile of an
/// image's BT.709 luminance (`0.2126 R + 0.7152 G + 0.0722 B`) to 1 (white). Falls back to
/// the largest luminance when that percentile is not positive, and to 1 when no luminance
/// is positive.
pub fn display_scale(reference: &HdrImage) -> f32 {
    let lum: Vec<f32> = reference.pixels.iter().map(|&p| luminance(p)).collect();
    let p = percentile(&lum, DISPLAY_WHITE_PERCENTILE).unwrap_or(0.0);
    if p > 0.0 {
        return 1.0 / p;
    }
    let max = lum.iter().copied().filter(|x| x.is_finite()).fold(0.0f32, f32::max);
    if max > 0.0 {
        1.0 / max
    } else {
        1.0
    }
}

/// Tone maps linear radiance for display: each channel times `scale` (use the reference's
/// [`display_scale`] for every image of a comparison, so that they stay comparable),
/// clamped to [0, 1], sRGB-encoded ([`linear_to_srgb`]) and rounded to 8 bits. NaN shows
/// as black.
pub fn tone_map_srgb8(img: &HdrImage, scale: f32) -> Vec<u8> {
    let enc = |v: f32| {
        let v = if v.is_nan() { 0.0 } else { (v * scale).clamp(0.0, 1.0) };
        (linear_to_srgb(v) * 255.0 + 0.5) as u8
    };
    img.pixels.iter().flat_map(|p| [enc(p.x), enc(p.y), enc(p.z)]).collect()
}

/// The scale that normalises per-pixel L2 maps for display: the 99th percentile of
/// `map` (the baseline's map of the frame, by the report's convention), or its largest
/// value when that percentile is 0, or 1 when the map is all zero (or holds no finite value).
pub fn l2_map_scale(map: &[f32]) -> f32 {
    let p = percentile(map, 99.0).unwrap_or(0.0);
    if p > 0.0 {
        return p;
    }
    let max = map.iter().copied().filter(|x| x.is_finite()).fold(0.0f32, f32::max);
    if max > 0.0 {
        max
    } else {
        1.0
    }
}

/// `map / scale`, clamped to [0, 1] (ready for the magma colour map). A non-positive or
/// non-finite `scale` is treated as 1.
pub fn normalise_map(map: &[f32], scale: f32) -> Vec<f32> {
    let s = if scale > 0.0 && scale.is_finite() { scale } else { 1.0 };
    map.iter()
        .map(|&v| if v.is_nan() { 0.0 } else { (v / s).clamp(0.0, 1.0) })
        .collect()
}

/// One picture of a strip: width, height and its 8-bit sRGB pixels (3 bytes a pixel).
#[derive(Clone, Copy, Debug)]
pub struct Tile<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Interleaved RGB, `3 * width * height` bytes.
    pub rgb: &'a [u8],
}

/// A composed strip: tiles side by side, each below a blank band for its label.
#[derive(Clone, Debug, PartialEq)]
pub struct Strip {
    /// Width: the tiles' widths plus `gap` between neighbours.
    pub width: u32,
    /// Height: `label_height` plus the tallest tile.
    pub height: u32,
    /// Interleaved RGB, `3 * width * height` bytes.
    pub rgb: Vec<u8>,
    /// Top-left corner of each tile's label band (the tile itself starts `label_height`
    /// lower), in tile order.
    pub label_origins: Vec<(u32, u32)>,
}

/// Errors of strip composition.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StripError {
    /// No tile was given.
    #[error("a strip needs at least one tile")]
    NoTiles,
    /// A tile whose buffer does not hold `3 * width * height` bytes.
    #[error("tile {index} is {width}x{height} but holds {len} bytes")]
    TileSize {
        /// The tile's position in the row.
        index: usize,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
        /// Its buffer length.
        len: usize,
    },
}

/// Background of strips (gaps, label bands, below shorter tiles): white.
pub const STRIP_BACKGROUND: [u8; 3] = [255, 255, 255];

/// Places `tiles` left to right, `gap` pixels apart, each below a label band of
/// `label_height` pixels, on a [`STRIP_BACKGROUND`] canvas of
/// `sum(widths) + gap * (n - 1)` by `label_height + max(heights)` pixels.
pub fn compose_strip(tiles: &[Tile<'_>], gap: u32, label_height: u32) -> Result<Strip, StripError> {
    if tiles.is_empty() {
        return Err(StripError::NoTiles);
    }
    for (index, t) in tiles.iter().enumerate() {
        if t.rgb.len() != 3 * t.width as usize * t.height as usize {
            return Err(StripError::TileSize {
                index,
                width: t.width,
                height: t.height,
                len: t.rgb.len(),
            });
        }
    }
    let width = tiles.iter().map(|t| t.width).sum::<u32>() + gap * (tiles.len() as u32 - 1);
    let height = label_height + tiles.iter().map(|t| t.height).max().unwrap_or(0);
    let stride = 3 * width as usize;
    let mut rgb: Vec<u8> = STRIP_BACKGROUND
        .iter()
        .copied()
        .cycle()
        .take(stride * height as usize)
        .collect();
    let mut x0 = 0u32;
    let mut label_origins = Vec::with_capacity(tiles.len());
    for t in tiles {
        label_origins.push((x0, 0));
        let row = 3 * t.width as usize;
        for y in 0..t.height as usize {
            let dst = (label_height as usize + y) * stride + 3 * x0 as usize;
            rgb[dst..dst + row].copy_from_slice(&t.rgb[y * row..(y + 1) * row]);
        }
        x0 += t.width + gap;
    }
    Ok(Strip {
        width,
        height,
        rgb,
        label_origins,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rgb;

    #[test]
    fn srgb_curve_endpoints() {
        assert_eq!(linear_to_srgb(0.0), 0.0);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-6);
        assert!((linear_to_srgb(0.18) - 0.4614).abs() < 1e-3);
    }

    #[test]
    fn display_scale_maps_p99_to_white() {
        let mut img = HdrImage::new(10, 10);
        for (i, p) in img.pixels.iter_mut().enumerate() {
            *p = Rgb::splat(i as f32 + 1.0);
        }
        let s = display_scale(&img);
        assert!((s - 1.0 / 99.0).abs() < 1e-7);
        let px = tone_map_srgb8(&img, s);
        assert_eq!(&px[3 * 98..3 * 99], &[255, 255, 255]);
        assert!(px[3 * 10] < 255);
        assert_eq!(display_scale(&HdrImage::new(2, 2)), 1.0);
    }

    #[test]
    fn strip_layout() {
        let a = vec![10u8; 3 * 2 * 3];
        let b = vec![20u8; 3 * 4 * 2];
        let s = compose_strip(
            &[
                Tile {
                    width: 2,
                    height: 3,
                    rgb: &a,
                },
                Tile {
                    width: 4,
                    height: 2,
                    rgb: &b,
                },
            ],
            1,
            2,
        )
        .unwrap();
        assert_eq!((s.width, s.height), (7, 5));
        assert_eq!(s.label_origins, [(0, 0), (3, 0)]);
        let px = |x: usize, y: usize| &s.rgb[3 * (y * 7 + x)..3 * (y * 7 + x) + 3];
        assert_eq!(px(0, 0), STRIP_BACKGROUND);
        assert_eq!(px(1, 2), [10, 10, 10]);
        assert_eq!(px(2, 3), STRIP_BACKGROUND);
        assert_eq!(px(3, 3), [20, 20, 20]);
        assert_eq!(px(6, 4), STRIP_BACKGROUND);
        assert!(matches!(
            compose_strip(
                &[Tile {
                    width: 2,
                    height: 2,
                    rgb: &a
                }],
                0,
                0
            ),
            Err(StripError::TileSize { index: 0, .. })
        ));
    }

    #[test]
    fn l2_scale_falls_back() {
        assert_eq!(l2_map_scale(&[0.0; 10]), 1.0);
        let mut m = vec![0.0f32; 200];
        m[199] = 4.0;
        assert_eq!(l2_map_scale(&m), 4.0);
        assert_eq!(normalise_map(&[2.0, 8.0], 4.0), [0.5, 1.0]);
    }
}
