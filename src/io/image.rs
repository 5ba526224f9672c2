//! Decoding and encoding of frames: OpenEXR (half or float RGB, linear), PNG and JPEG
//! (sRGB, linearised, clipped pixels flagged), and 16-bit PNG depth maps.
//!
//! Every error names the file. Pixel values that are not observations of radiance are
//! flagged in [`HdrImage::flags`] rather than rejected:
//! - EXR: NaN, negative or `-inf` samples are [`pixel_flags::INVALID`]; `+inf` (an overflow) is
//!   [`pixel_flags::CLIPPED`] | [`pixel_flags::INVALID`]; a half-float sample at the largest
//!   finite half (65504) is [`pixel_flags::CLIPPED`] (a saturated half).
//! - 8-bit PNG/JPEG: a pixel with any channel at 255 is [`pixel_flags::CLIPPED`]; 16-bit PNG: at
//!   65535.

use std::path::{Path, PathBuf};

use exr::prelude::{ReadChannels, ReadLayers, ReadSpecificChannel};

use crate::frame::{pixel_flags, DepthMap, HdrImage};
use crate::{Error, Result, Rgb};

/// Compression of written EXR files (re-exported from the `exr` crate): `Uncompressed`,
/// `RLE`, `ZIP1`, `ZIP16`, `PIZ`, `PXR24`, `B44`, `B44A`, `DWAA`, `DWAB`. RLE is the fastest,
/// PIZ and ZIP16 the smallest of the lossless ones for photographic content.
pub use exr::compression::Compression as ExrCompression;

/// Sample type of written EXR channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ExrPrecision {
    /// 16-bit half floats (largest finite value 65504; larger values become +inf).
    Half,
    /// 32-bit floats.
    Float,
}

/// The largest finite half float. A half sample at (or above) it has saturated.
pub(crate) const HALF_MAX: f32 = 65504.0;

fn image_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Image {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Pixel storage filled by the exr crate's specific-channel reader.
struct ExrPixels {
    width: usize,
    pixels: Vec<Rgb>,
    any_half: bool,
}

/// How [`read_exr_with`] decompresses a file's blocks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ExrThreads {
    /// On a thread pool the exr crate builds for the file (all cores): lowest latency for
    /// one frame.
    #[default]
    Parallel,
    /// On the calling thread: best throughput when several frames are decoded at once.
    Sequential,
}

/// Reads the R, G and B channels of the first layer of an OpenEXR file that has them, as
/// linear radiance, decompressing in parallel ([`read_exr_with`]).
pub fn read_exr(path: impl AsRef<Path>) -> Result<HdrImage> {
    read_exr_with(path, ExrThreads::Parallel)
}

/// Reads the R, G and B channels of an OpenEXR file as linear radiance. Half, float and uint
/// channels are accepted, with any compression. Flags: see the module documentation.
///
/// Single-part files whose R, G and B channels are half or float and not subsampled (what
/// renderers and capture tools write) take a fast path: raw blocks from the exr crate's
/// block reader, converted row by row (half to float in slices, with the CPU's conversion
/// instructions where it has them). Anything else goes through the exr crate's generic
/// pixel reader. Both give the same pixels (tested).
pub fn read_exr_with(path: impl AsRef<Path>, threads: ExrThreads) -> Result<HdrImage> {
    read_exr_rows(path, threads, None)
}

/// [`read_exr_with`] that decodes only the blocks holding at least one of `rows` (ascending
/// row indices; `None`: all). The pixels of skipped blocks are 0 and flagged
/// [`pixel_flags::NOT_DECODED`]. A file that does not take the fast path is decoded whole.
pub fn read_exr_rows(path: impl AsRef<Path>, threads: ExrThreads, rows: Option<&[u32]>) -> Result<HdrImage> {
    let path = path.as_ref();
    match read_exr_blocks(path, threads, rows)? {
        Some(img) => Ok(img),
        None => read_exr_generic(path),
    }
}

/// Whether any of the ascending `rows` lies in `y0..y1`.
fn any_row_in(rows: &[u32], y0: usize, y1: usize) -> bool {
    let i = rows.partition_point(|&r| (r as usize) < y0);
    rows.get(i).is_some_and(|&r| (r as usize) < y1)
}

fn exr_err(path: &Path, e: exr::error::Error) -> Error {
    match e {
        exr::error::Error::Io(io) => Error::io(path, io),
        other => image_err(path, format!("cannot decode EXR (need R, G, B channels): {other}")),
    }
}

/// The fast path of [`read_exr_with`]; `Ok(None)` when the file is not of the kind it reads.
fn read_exr_blocks(path: &Path, threads: ExrThreads, rows: Option<&[u32]>) -> Result<Option<HdrImage>> {
    use exr::block::reader::ChunksReader;
    use exr::meta::attribute::SampleType;

    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let reader = std::io::BufReader::with_capacity(1 << 20, file);
    let reader = exr::block::read(reader, false).map_err(|e| exr_err(path, e))?;
    let meta = reader.meta_data();
    let [header] = meta.headers.as_slice() else {
        return Ok(None);
    };
    if header.deep {
        return Ok(None);
    }
    let chans = &header.channels.list;
    // Byte offset of each channel within one line of a block, per pixel of the block's width.
    let mut per_pixel_offset = Vec::with_capacity(chans.len());
    let mut line_bytes_per_pixel = 0usize;
    for c in chans {
        per_pixel_offset.push(line_bytes_per_pixel);
        line_bytes_per_pixel += c.sample_type.bytes_per_sample();
    }
    let mut rgb = [(0usize, false); 3];
    for (k, name) in ["R", "G", "B"].iter().enumerate() {
        let Some(i) = chans.iter().position(|c| c.name.eq(name)) else {
            return Ok(None);
        };
        let c = &chans[i];
        if c.sampling != exr::math::Vec2(1, 1) || c.sample_type == SampleType::U32 {
            return Ok(None);
        }
        rgb[k] = (per_pixel_offset[i], c.sample_type == SampleType::F16);
    }
    let any_half = rgb.iter().any(|c| c.1);
    let (width, height) = (header.layer_size.width(), header.layer_size.height());
    let (Ok(w32), Ok(h32)) = (u32::try_from(width), u32::try_from(height)) else {
        return Err(image_err(path, "image too large"));
    };
    // Zeroed by the allocator: pages of rows that are never decoded are never touched.
    let mut pixels: Vec<Rgb> = bytemuck::zeroed_vec(width * height);
    let chunks = reader
        .filter_chunks(false, |_, _, block| {
            let (y0, bh) = (block.pixel_position.y(), block.pixel_size.height());
            block.level == exr::math::Vec2(0, 0) && rows.is_none_or(|r| any_row_in(r, y0, y0 + bh))
        })
        .map_err(|e| exr_err(path, e))?;
    let mut decoded = vec![rows.is_none(); height];
    let mut line = vec![0f32; 0];
    let mut halves = vec![half::f16::ZERO; 0];
    let mut insert = |_: &exr::meta::MetaData, block: exr::block::UncompressedBlock| -> exr::error::UnitResult {
        let idx = block.index;
        let (bw, bh) = (idx.pixel_size.width(), idx.pixel_size.height());
        let (x0, y0) = (idx.pixel_position.x(), idx.pixel_position.y());
        if x0 + bw > width || y0 + bh > height || block.data.len() < bw * bh * line_bytes_per_pixel {
            return Err(exr::error::Error::Invalid("block outside the data window".into()));
        }
        decoded[y0..y0 + bh].iter_mut().for_each(|d| *d = true);
        line.resize(bw, 0.0);
        halves.resize(bw, half::f16::ZERO);
        for row in 0..bh {
            let row_bytes = &block.data[row * bw * line_bytes_per_pixel..(row + 1) * bw * line_bytes_per_pixel];
            let out = &mut pixels[(y0 + row) * width + x0..(y0 + row) * width + x0 + bw];
            for (k, &(offset, is_half)) in rgb.iter().enumerate() {
                let start = offset * bw;
                if is_half {
                    let bytes = &row_bytes[start..start + 2 * bw];
                    for (h, b) in halves.iter_mut().zip(bytes.chunks_exact(2)) {
                        *h = half::f16::from_bits(u16::from_ne_bytes([b[0], b[1]]));
                    }
                    half::slice::HalfFloatSliceExt::convert_to_f32_slice(halves.as_slice(), &mut line);
                } else {
                    let bytes = &row_bytes[start..start + 4 * bw];
                    for (v, b) in line.iter_mut().zip(bytes.chunks_exact(4)) {
                        *v = f32::from_ne_bytes([b[0], b[1], b[2], b[3]]);
                    }
                }
                for (p, v) in out.iter_mut().zip(&line) {
                    p[k] = *v;
                }
            }
        }
        Ok(())
    };
    match threads {
        ExrThreads::Parallel => chunks.decompress_parallel(false, &mut insert),
        ExrThreads::Sequential => chunks.decompress_sequential(false, &mut insert),
    }
    .map_err(|e| exr_err(path, e))?;
    let mut out = HdrImage {
        width: w32,
        height: h32,
        pixels,
        flags: Vec::new(),
    };
    flag_exr(&mut out, any_half, &decoded);
    if decoded.iter().any(|d| !d) {
        if out.flags.is_empty() {
            out.flags = vec![0; width * height];
        }
        for (y, _) in decoded.iter().enumerate().filter(|(_, d)| !**d) {
            out.flags[y * width..(y + 1) * width]
                .iter_mut()
                .for_each(|f| *f |= pixel_flags::NOT_DECODED);
        }
    }
    Ok(Some(out))
}

/// The exr crate's generic pixel reader (any sample type, layers, subsampling): the path
/// [`read_exr_with`] falls back to, public as the reference for tests and benchmarks.
pub fn read_exr_generic(path: &Path) -> Result<HdrImage> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let reader = std::io::BufReader::with_capacity(1 << 20, file);
    let image = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .specific_channels()
        .required("R")
        .required("G")
        .required("B")
        .collect_pixels(
            |size, (r, g, b)| {
                let any_half = [r, g, b]
                    .iter()
                    .any(|c| c.sample_type == exr::meta::attribute::SampleType::F16);
                ExrPixels {
                    width: size.width(),
                    pixels: vec![Rgb::ZERO; size.area()],
                    any_half,
                }
            },
            |px: &mut ExrPixels, pos, (r, g, b): (f32, f32, f32)| {
                px.pixels[pos.y() * px.width + pos.x()] = Rgb::new(r, g, b);
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(reader)
        .map_err(|e| match e {
            exr::error::Error::Io(io) => Error::io(path, io),
            other => image_err(path, format!("cannot decode EXR (need R, G, B channels): {other}")),
        })?;
    let size = image.layer_data.size;
    let px = image.layer_data.channel_data.pixels;
    let (width, height) = (u32::try_from(size.width()), u32::try_from(size.height()));
    let (Ok(width), Ok(height)) = (width, height) else {
        return Err(image_err(path, "image too large"));
    };
    let mut out = HdrImage {
        width,
        height,
        pixels: px.pixels,
        flags: Vec::new(),
    };
    flag_exr(&mut out, px.any_half, &[]);
    Ok(out)
}

/// Sets INVALID / CLIPPED flags of a decoded EXR image, in the rows `decoded` marks (all
/// rows when it is empty).
pub(crate) fn flag_exr(img: &mut HdrImage, half: bool, decoded: &[bool]) {
    let mut flags: Vec<u8> = Vec::new();
    // Below the limit and not negative: the common case, one comparison pair per pixel
    // (false for NaN too, which falls through to the full test).
    let limit = if half { HALF_MAX } else { f32::INFINITY };
    let w = (img.width as usize).max(1);
    for (y, row) in img.pixels.chunks_exact(w).enumerate() {
        if decoded.get(y) == Some(&false) {
            continue;
        }
        for (x, p) in row.iter().enumerate() {
            let inside = |c: f32| c >= 0.0 && c < limit;
            if inside(p.x) & inside(p.y) & inside(p.z) {
                continue;
            }
            let mut f = 0u8;
            for c in p.to_array() {
                if c == f32::INFINITY {
                    f |= pixel_flags::CLIPPED | pixel_flags::INVALID;
                } else if c.is_nan() || c < 0.0 {
                    // NaN, negative, -inf
                    f |= pixel_flags::INVALID;
                } else if half && c >= HALF_MAX {
                    f |= pixel_flags::CLIPPED;
                }
            }
            if f != 0 {
                if flags.is_empty() {
                    flags = vec![0; img.pixels.len()];
                }
                flags[y * w + x] = f;
            }
        }
    }
    img.flags = flags;
}

/// A sibling path to write to before renaming onto `path`.
fn tmp_path(path: &Path) -> PathBuf {
    let mut name = std::ffi::OsString::from(".");
    name.push(path.file_name().unwrap_or_default());
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Writes `img` as an RGB OpenEXR file (scan lines, increasing line order, no time stamps
/// or other varying attributes, so the same input gives the same bytes). The file is
/// written to a temporary sibling and renamed onto `path`, so readers never see half a file.
///
/// With [`ExrPrecision::Half`], values above 65504 become +inf (which [`read_exr`] flags as
/// clipped). Flags of `img` are not stored.
pub fn write_exr(
    path: impl AsRef<Path>,
    img: &HdrImage,
    precision: ExrPrecision,
    compression: ExrCompression,
) -> Result<()> {
    use exr::prelude::{f16, Blocks, Encoding, Image, LineOrder, SpecificChannels, Vec2, WritableImage};
    let path = path.as_ref();
    let (w, h) = (img.width as usize, img.height as usize);
    if img.pixels.len() != w * h {
        return Err(image_err(
            path,
            format!("{}x{} image holds {} pixels", w, h, img.pixels.len()),
        ));
    }
    if w == 0 || h == 0 {
        return Err(image_err(path, "cannot write an empty image"));
    }
    let encoding = Encoding {
        compression,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let tmp = tmp_path(path);
    let px = &img.pixels;
    let result = match precision {
        ExrPrecision::Half => {
            let channels = SpecificChannels::rgb(|p: Vec2<usize>| {
                let c = px[p.y() * w + p.x()];
                (f16::from_f32(c.x), f16::from_f32(c.y), f16::from_f32(c.z))
            });
            Image::from_encoded_channels((w, h), encoding, channels)
                .write()
                .to_file(&tmp)
        }
        ExrPrecision::Float => {
            let channels = SpecificChannels::rgb(|p: Vec2<usize>| {
                let c = px[p.y() * w + p.x()];
                (c.x, c.y, c.z)
            });
            Image::from_encoded_channels((w, h), encoding, channels)
                .write()
                .to_file(&tmp)
        }
    };
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(match e {
            exr::error::Error::Io(io) => Error::io(path, io),
            other => image_err(path, format!("cannot encode EXR: {other}")),
        });
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// The sRGB EOTF (IEC 61966-2-1), piecewise: `c / 12.92` for `c <= 0.04045`, else
/// `((c + 0.055) / 1.055)^2.4`, for an encoded value `c` in [0, 1].
#[inline]
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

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

fn decode_image(path: &Path) -> Result<image::DynamicImage> {
    let reader = image::ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    reader.decode().map_err(|e| match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => image_err(path, format!("cannot decode: {other}")),
    })
}

/// Reads an 8-bit PNG or JPEG (grey, grey+alpha, RGB or RGBA; alpha ignored) as sRGB and
/// linearises it exactly with the sRGB EOTF. Pixels with any channel at 255 are flagged
/// [`pixel_flags::CLIPPED`]. 16-bit PNGs are accepted too (EOTF evaluated per value,
/// clipped at 65535).
pub fn read_ldr_srgb(path: impl AsRef<Path>) -> Result<HdrImage> {
    let path = path.as_ref();
    let img = decode_image(path)?;
    let (width, height) = (img.width(), img.height());
    let n = width as usize * height as usize;
    let mut pixels = Vec::with_capacity(n);
    let mut flags = Vec::new();
    let mark = |i: usize, flags: &mut Vec<u8>| {
        if flags.is_empty() {
            *flags = vec![0u8; n];
        }
        flags[i] |= pixel_flags::CLIPPED;
    };
    use image::DynamicImage as D;
    match img {
        D::ImageLuma8(_) | D::ImageLumaA8(_) | D::ImageRgb8(_) | D::ImageRgba8(_) => {
            let t = srgb8_table();
            let rgb = img.into_rgb8();
            for (i, p) in rgb.pixels().enumerate() {
                let [r, g, b] = p.0;
                pixels.push(Rgb::new(t[r as usize], t[g as usize], t[b as usize]));
                if r == 255 || g == 255 || b == 255 {
                    mark(i, &mut flags);
                }
            }
        }
        D::ImageLuma16(_) | D::ImageLumaA16(_) | D::ImageRgb16(_) | D::ImageRgba16(_) => {
            let rgb = img.into_rgb16();
            let f = |v: u16| srgb_to_linear(v as f32 / 65535.0);
            for (i, p) in rgb.pixels().enumerate() {
                let [r, g, b] = p.0;
                pixels.push(Rgb::new(f(r), f(g), f(b)));
                if r == u16::MAX || g == u16::MAX || b == u16::MAX {
                    mark(i, &mut flags);
                }
            }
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
    let img = decode_image(path)?;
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

/// Reads a frame image by extension (case-insensitive): `.exr` with [`read_exr`]; `.png`,
/// `.jpg`, `.jpeg` with [`read_ldr_srgb`]. Other extensions are an [`Error::Image`].
pub fn read_frame_image(path: impl AsRef<Path>) -> Result<HdrImage> {
    read_frame_image_rows(path, None)
}

/// [`read_frame_image`] that may skip rows: an EXR decodes only the blocks holding one of
/// `rows` ([`read_exr_rows`]); other formats are decoded whole.
pub fn read_frame_image_rows(path: impl AsRef<Path>, rows: Option<&[u32]>) -> Result<HdrImage> {
    let path = path.as_ref();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        // A few blocks are decoded faster on this thread than on a pool made for them.
        Some("exr") => {
            let threads = if rows.is_some() {
                ExrThreads::Sequential
            } else {
                ExrThreads::Parallel
            };
            read_exr_rows(path, threads, rows)
        }
        Some("png" | "jpg" | "jpeg") => read_ldr_srgb(path),
        _ => Err(image_err(
            path,
            "unknown frame image extension (expected .exr, .png, .jpg or .jpeg)",
        )),
    }
}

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
    let tmp = tmp_path(path);
    let result = image::save_buffer_with_format(
        &tmp,
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    );
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => image_err(path, format!("cannot encode PNG: {other}")),
        });
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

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

    fn test_image() -> HdrImage {
        let mut img = HdrImage::new(5, 3);
        for (i, p) in img.pixels.iter_mut().enumerate() {
            *p = Rgb::new(i as f32 * 0.25, 1.0 / (i as f32 + 1.0), 3.5);
        }
        img
    }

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
    fn exr_round_trip_float_and_half_all_compressions() {
        let dir = tmpdir();
        let img = test_image();
        for comp in [
            ExrCompression::Uncompressed,
            ExrCompression::RLE,
            ExrCompression::ZIP16,
            ExrCompression::PIZ,
        ] {
            let p = dir.path().join("f.exr");
            write_exr(&p, &img, ExrPrecision::Float, comp).unwrap();
            let back = read_exr(&p).unwrap();
            assert_eq!(back.pixels, img.pixels, "{comp:?}");
            assert!(back.flags.is_empty());
            write_exr(&p, &img, ExrPrecision::Half, comp).unwrap();
            let back = read_exr(&p).unwrap();
            for (a, b) in back.pixels.iter().zip(&img.pixels) {
                assert!((*a - *b).abs().max_element() <= b.abs().max_element() * 1e-3, "{a} {b}");
            }
        }
    }

    /// The fast block path against the exr crate's generic pixel reader, bit for bit (NaN,
    /// infinities, the half maximum included), on the layouts renderers write: scan lines and
    /// tiles, every lossless compression, half and float, an alpha channel, mixed types.
    #[test]
    fn exr_fast_path_equals_the_generic_reader() {
        use exr::prelude::*;
        let dir = tmpdir();
        let (w, h) = (67usize, 45usize);
        let value = |x: usize, y: usize, c: usize| -> f32 {
            match (x * 7 + y * 13 + c * 5) % 97 {
                0 => f32::NAN,
                1 => f32::INFINITY,
                2 => -1.5,
                3 => 65504.0,
                k => (k as f32 * 0.37 + c as f32).powf(1.7) * 0.01,
            }
        };
        let blocks = [Blocks::ScanLines, Blocks::Tiles(Vec2(16, 16))];
        let comps = [
            Compression::Uncompressed,
            Compression::RLE,
            Compression::ZIP1,
            Compression::ZIP16,
            Compression::PIZ,
        ];
        let mut checked = 0;
        for block in blocks {
            for comp in comps {
                for kind in 0..3 {
                    let p = dir.path().join(format!("t{checked}.exr"));
                    let enc = Encoding {
                        compression: comp,
                        blocks: block,
                        line_order: LineOrder::Increasing,
                    };
                    let size = Vec2(w, h);
                    let res = match kind {
                        0 => Image::from_encoded_channels(
                            size,
                            enc,
                            SpecificChannels::rgb(|Vec2(x, y)| {
                                let v = |c| f16::from_f32(value(x, y, c));
                                (v(0), v(1), v(2))
                            }),
                        )
                        .write()
                        .to_file(&p),
                        1 => Image::from_encoded_channels(
                            size,
                            enc,
                            SpecificChannels::rgba(|Vec2(x, y)| {
                                (value(x, y, 0), value(x, y, 1), value(x, y, 2), 0.5f32)
                            }),
                        )
                        .write()
                        .to_file(&p),
                        _ => Image::from_encoded_channels(
                            size,
                            enc,
                            SpecificChannels::rgb(|Vec2(x, y)| {
                                (
                                    f16::from_f32(value(x, y, 0)),
                                    value(x, y, 1),
                                    f16::from_f32(value(x, y, 2)),
                                )
                            }),
                        )
                        .write()
                        .to_file(&p),
                    };
                    res.unwrap();
                    let generic = read_exr_generic(&p).unwrap();
                    for threads in [ExrThreads::Parallel, ExrThreads::Sequential] {
                        let fast = read_exr_blocks(&p, threads, None).unwrap().expect("fast path taken");
                        assert_eq!((fast.width, fast.height), (generic.width, generic.height));
                        let bits = |i: &HdrImage| -> Vec<u32> {
                            i.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect()
                        };
                        assert_eq!(bits(&fast), bits(&generic), "{block:?} {comp:?} kind {kind}");
                        assert_eq!(fast.flags, generic.flags, "{block:?} {comp:?} kind {kind}");
                        // Only the blocks holding rows 3 and 4: those rows decoded exactly
                        // as by the generic reader, the blocks between skipped and flagged.
                        let part = read_exr_blocks(&p, threads, Some(&[3, 4])).unwrap().unwrap();
                        let mut skipped_rows = 0;
                        for y in 0..h {
                            let row = y * w..(y + 1) * w;
                            let nd = part.flags[row.clone()]
                                .iter()
                                .filter(|f| **f & pixel_flags::NOT_DECODED != 0)
                                .count();
                            assert!(nd == 0 || nd == w, "row {y} partly decoded");
                            if nd == w {
                                skipped_rows += 1;
                                assert!(y != 3 && y != 4, "{block:?} {comp:?}: row {y} was asked for");
                                continue;
                            }
                            for i in row {
                                let (a, b) = (part.pixels[i].to_array(), generic.pixels[i].to_array());
                                assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "{block:?} {comp:?} pixel {i}");
                                assert_eq!(part.flags[i], generic.flags.get(i).copied().unwrap_or(0));
                            }
                        }
                        assert!(skipped_rows >= 13, "{block:?} {comp:?}: {skipped_rows} rows skipped");
                    }
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 30);
    }

    #[test]
    fn exr_uint_channels_take_the_generic_path() {
        use exr::prelude::*;
        let dir = tmpdir();
        let p = dir.path().join("u.exr");
        Image::from_channels(
            Vec2(4, 3),
            SpecificChannels::rgb(|Vec2(x, y)| ((x + y) as u32, 1u32, 2u32)),
        )
        .write()
        .to_file(&p)
        .unwrap();
        assert!(read_exr_blocks(&p, ExrThreads::Sequential, None).unwrap().is_none());
        let img = read_exr(&p).unwrap();
        assert_eq!(img.pixels[5], Rgb::new(2.0, 1.0, 2.0));
    }

    #[test]
    fn exr_is_deterministic_and_leaves_no_tmp() {
        let dir = tmpdir();
        let img = test_image();
        let (a, b) = (dir.path().join("a.exr"), dir.path().join("b.exr"));
        write_exr(&a, &img, ExrPrecision::Half, ExrCompression::PIZ).unwrap();
        write_exr(&b, &img, ExrPrecision::Half, ExrCompression::PIZ).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn exr_flags_invalid_and_clipped() {
        let dir = tmpdir();
        let mut img = HdrImage::new(5, 1);
        img.pixels[0] = Rgb::new(0.5, 0.5, 0.5);
        img.pixels[1] = Rgb::new(f32::NAN, 0.5, 0.5);
        img.pixels[2] = Rgb::new(0.5, -1.0, 0.5);
        img.pixels[3] = Rgb::new(0.5, 0.5, 1e6); // overflows half -> +inf
        img.pixels[4] = Rgb::new(65504.0, 0.0, 0.0); // largest half: saturated
        let p = dir.path().join("h.exr");
        write_exr(&p, &img, ExrPrecision::Half, ExrCompression::ZIP1).unwrap();
        let back = read_exr(&p).unwrap();
        assert_eq!(
            back.flags,
            vec![0, pixel_flags::INVALID, pixel_flags::INVALID, 3, pixel_flags::CLIPPED]
        );
        // As float, 1e6 and 65504 are ordinary values.
        write_exr(&p, &img, ExrPrecision::Float, ExrCompression::ZIP1).unwrap();
        let back = read_exr(&p).unwrap();
        assert_eq!(back.flags, vec![0, pixel_flags::INVALID, pixel_flags::INVALID, 0, 0]);
        assert_eq!(back.pixels[3].z, 1e6);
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

    #[test]
    fn errors_name_the_file() {
        let dir = tmpdir();
        let p = dir.path().join("missing.exr");
        let e = read_frame_image(&p).unwrap_err().to_string();
        assert!(e.contains("missing.exr"), "{e}");
        let bad = dir.path().join("bad.exr");
        std::fs::write(&bad, b"not an exr").unwrap();
        let e = read_exr(&bad).unwrap_err();
        assert!(
            matches!(e, Error::Image { .. }) && e.to_string().contains("bad.exr"),
            "{e}"
        );
        let e = read_frame_image(dir.path().join("x.tif")).unwrap_err();
        assert!(matches!(e, Error::Image { .. }));
    }
}
