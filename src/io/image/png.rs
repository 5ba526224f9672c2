//! Writing PNGs: interleaved 8-bit RGB, and per-pixel error maps in the magma colour map.

use std::path::Path;

use super::image_err;
use crate::io::atomic::write_atomic_with;
use crate::{Error, Result};

/// Writes a per-pixel error map (for example [`crate::eval::FlipResult::map`], values in
/// [0, 1], row-major) as an 8-bit sRGB PNG in the magma colour map
/// ([`crate::eval::magma`]). Written to a temporary sibling and renamed onto `path`.
pub fn write_error_map_png(path: impl AsRef<Path>, width: u32, height: u32, map: &[f32]) -> Result<()> {
    let path = path.as_ref();
    if map.len() != width as usize * height as usize {
        return Err(image_err(
            path,
            format!("{width}x{height} error map holds {} values", map.len()),
        ));
    }
    if width == 0 || height == 0 {
        return Err(image_err(path, "empty error map"));
    }
    let rgb = crate::eval::magma::magma_rgb8_image(map);
    write_rgb8_png(path, width, height, &rgb)
}

/// Writes interleaved 8-bit RGB (3 bytes a pixel, row-major from the top-left, sRGB
/// display values) as a PNG. Written to a temporary sibling and renamed onto `path`.
pub fn write_rgb8_png(path: impl AsRef<Path>, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    let path = path.as_ref();
    if rgb.len() != 3 * width as usize * height as usize {
        return Err(image_err(
            path,
            format!("{width}x{height} RGB image holds {} bytes", rgb.len()),
        ));
    }
    if width == 0 || height == 0 {
        return Err(image_err(path, "cannot write an empty image"));
    }
    write_atomic_with(path, |tmp| {
        image::save_buffer_with_format(
            tmp,
            rgb,
            width,
            height,
            image::ExtendedColorType::Rgb8,
            image::ImageFormat::Png,
        )
        .map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => image_err(path, format!("cannot encode PNG: {other}")),
        })
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::tmpdir;
    use super::*;

    #[test]
    fn error_map_png_is_magma() {
        let dir = tmpdir();
        let p = dir.path().join("err.png");
        let map = [0.0f32, 0.5, 1.0, 0.25, 0.75, 0.1];
        write_error_map_png(&p, 3, 2, &map).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (3, 2));
        for (i, px) in img.pixels().enumerate() {
            assert_eq!(px.0, crate::eval::magma::magma_rgb8(map[i]), "pixel {i}");
        }
        assert_eq!(img.get_pixel(2, 0).0, [252, 253, 191]);
        assert!(write_error_map_png(&p, 4, 2, &map).is_err());
    }
}
