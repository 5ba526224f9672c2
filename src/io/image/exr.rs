//! OpenEXR frames: reading R, G and B as linear radiance (a fast path over the raw blocks of
//! the files renderers write, the exr crate's generic pixel reader for anything else),
//! flagging samples that are not observations, and writing.

use std::path::Path;

use exr::prelude::{ReadChannels, ReadLayers, ReadSpecificChannel};

use super::image_err;
use crate::frame::{pixel_flags, HdrImage};
use crate::io::atomic::write_atomic_with;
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

/// An exr crate error as this crate's: IO errors as [`Error::Io`], the rest as an
/// [`Error::Image`] naming what a frame needs.
fn exr_err(path: &Path, e: exr::error::Error) -> Error {
    match e {
        exr::error::Error::Io(io) => Error::io(path, io),
        other => image_err(path, format!("cannot decode EXR (need R, G, B channels): {other}")),
    }
}

/// The fast path of [`read_exr_with`]; `Ok(None)` when the file is not of the kind it reads.
fn read_exr_blocks(path: &Path, threads: ExrThreads, rows: Option<&[u32]>) -> Result<Option<HdrImage>> {
    use exr::block::reader::ChunksReader;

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
    let Some((rgb, line_bytes_per_pixel)) = rgb_layout(&header.channels.list) else {
        return Ok(None);
    };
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
    flag_not_decoded(&mut out, &decoded);
    Ok(Some(out))
}

/// Where the fast path finds R, G and B in a line of a block: per channel, its byte offset
/// per pixel of the block's width and whether it is half; and the bytes of all channels per
/// pixel. `None` when a channel is missing, subsampled or `uint` (the generic reader's).
fn rgb_layout(chans: &[exr::meta::attribute::ChannelDescription]) -> Option<([(usize, bool); 3], usize)> {
    use exr::meta::attribute::SampleType;
    // Byte offset of each channel within one line of a block, per pixel of the block's width.
    let mut per_pixel_offset = Vec::with_capacity(chans.len());
    let mut line_bytes_per_pixel = 0usize;
    for c in chans {
        per_pixel_offset.push(line_bytes_per_pixel);
        line_bytes_per_pixel += c.sample_type.bytes_per_sample();
    }
    let mut rgb = [(0usize, false); 3];
    for (k, name) in ["R", "G", "B"].iter().enumerate() {
        let i = chans.iter().position(|c| c.name.eq(name))?;
        let c = &chans[i];
        if c.sampling != exr::math::Vec2(1, 1) || c.sample_type == SampleType::U32 {
            return None;
        }
        rgb[k] = (per_pixel_offset[i], c.sample_type == SampleType::F16);
    }
    Some((rgb, line_bytes_per_pixel))
}

/// Flags [`pixel_flags::NOT_DECODED`] every pixel of the rows `decoded` marks false.
fn flag_not_decoded(img: &mut HdrImage, decoded: &[bool]) {
    let width = img.width as usize;
    if decoded.iter().any(|d| !d) {
        if img.flags.is_empty() {
            img.flags = vec![0; width * img.height as usize];
        }
        for (y, _) in decoded.iter().enumerate().filter(|(_, d)| !**d) {
            img.flags[y * width..(y + 1) * width]
                .iter_mut()
                .for_each(|f| *f |= pixel_flags::NOT_DECODED);
        }
    }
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
        .map_err(|e| exr_err(path, e))?;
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
    let px = &img.pixels;
    let encode = |tmp: &Path| match precision {
        ExrPrecision::Half => {
            let channels = SpecificChannels::rgb(|p: Vec2<usize>| {
                let c = px[p.y() * w + p.x()];
                (f16::from_f32(c.x), f16::from_f32(c.y), f16::from_f32(c.z))
            });
            Image::from_encoded_channels((w, h), encoding, channels)
                .write()
                .to_file(tmp)
        }
        ExrPrecision::Float => {
            let channels = SpecificChannels::rgb(|p: Vec2<usize>| {
                let c = px[p.y() * w + p.x()];
                (c.x, c.y, c.z)
            });
            Image::from_encoded_channels((w, h), encoding, channels)
                .write()
                .to_file(tmp)
        }
    };
    write_atomic_with(path, |tmp| {
        encode(tmp).map_err(|e| match e {
            exr::error::Error::Io(io) => Error::io(path, io),
            other => image_err(path, format!("cannot encode EXR: {other}")),
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::tests::tmpdir;

    fn test_image() -> HdrImage {
        let mut img = HdrImage::new(5, 3);
        for (i, p) in img.pixels.iter_mut().enumerate() {
            *p = Rgb::new(i as f32 * 0.25, 1.0 / (i as f32 + 1.0), 3.5);
        }
        img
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

    /// A sample value of channel `c` at pixel `(x, y)` of the fast path's test images: NaN,
    /// +inf, negative values and the half maximum among ordinary ones.
    fn test_value(x: usize, y: usize, c: usize) -> f32 {
        match (x * 7 + y * 13 + c * 5) % 97 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => -1.5,
            3 => 65504.0,
            k => (k as f32 * 0.37 + c as f32).powf(1.7) * 0.01,
        }
    }

    /// Writes a `size` test image of [`test_value`]s with `enc`: `kind` 0 half RGB, 1 float
    /// RGBA, 2 RGB of mixed half and float channels.
    fn write_test_exr(p: &Path, size: (usize, usize), enc: exr::prelude::Encoding, kind: u32) {
        use exr::prelude::*;
        let size = Vec2(size.0, size.1);
        let value = test_value;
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
            .to_file(p),
            1 => Image::from_encoded_channels(
                size,
                enc,
                SpecificChannels::rgba(|Vec2(x, y)| (value(x, y, 0), value(x, y, 1), value(x, y, 2), 0.5f32)),
            )
            .write()
            .to_file(p),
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
            .to_file(p),
        };
        res.unwrap();
    }

    /// The fast block path against the exr crate's generic pixel reader, bit for bit (NaN,
    /// infinities, the half maximum included), on the layouts renderers write: scan lines and
    /// tiles, every lossless compression, half and float, an alpha channel, mixed types.
    #[test]
    fn exr_fast_path_equals_the_generic_reader() {
        use exr::prelude::*;
        let dir = tmpdir();
        let (w, h) = (67usize, 45usize);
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
                    write_test_exr(&p, (w, h), enc, kind);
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
}
