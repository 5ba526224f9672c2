//! Decoding and encoding of frames: OpenEXR (half or float RGB, linear), PNG and JPEG
//! (sRGB, linearised, clipped pixels flagged), and 16-bit PNG depth maps.
//!
//! Every error names the file. Pixel values that are not observations of radiance are
//! flagged in [`HdrImage::flags`] rather than rejected:
//! - EXR: NaN, negative or `-inf` samples are [`pixel_flags::INVALID`]; `+inf` (an overflow) is
//!   [`pixel_flags::CLIPPED`] | [`pixel_flags::INVALID`]; a half-float sample at the largest
//!   finite half (65504) is [`pixel_flags::CLIPPED`] (a saturated half).
//! - 8-bit PNG: a pixel with any channel at 255 is [`pixel_flags::CLIPPED`]; 8-bit JPEG: at
//!   [`JPEG_CLIP_CODE`] (245) or above (compression moves saturated codes); 16-bit PNG: at
//!   65535.

//!
//! - `exr.rs`: OpenEXR reading (a fast path over raw blocks, the exr crate's generic reader
//!   otherwise), flagging and writing;
//! - `ldr.rs`: 8- and 16-bit PNG and JPEG frames through the sRGB EOTF, and depth PNGs;
//! - `png.rs`: writing 8-bit RGB PNGs and error maps;
//! - this file: reading a frame image by its extension, and what the others share.

use std::path::Path;

#[cfg(doc)]
use crate::frame::pixel_flags;
use crate::frame::HdrImage;
use crate::{Error, Result};

mod exr;
mod ldr;
mod png;

pub(crate) use self::exr::flag_exr;
pub use self::exr::{
    read_exr, read_exr_generic, read_exr_rows, read_exr_with, write_exr, ExrCompression, ExrPrecision, ExrThreads,
};
pub use crate::color::srgb_to_linear;
pub(crate) use ldr::srgb8_table;
pub use ldr::{read_depth_png, read_ldr, read_ldr_rows, read_ldr_srgb, JPEG_CLIP_CODE};
pub use png::{write_error_map_png, write_rgb8_png};

/// An [`Error::Image`] for `path`.
fn image_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Image {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Reads a frame image by extension (case-insensitive): `.exr` with [`read_exr`]; `.png`,
/// `.jpg`, `.jpeg` with [`read_ldr_srgb`]. Other extensions are an [`Error::Image`].
pub fn read_frame_image(path: impl AsRef<Path>) -> Result<HdrImage> {
    read_frame_image_rows(path, None)
}

/// [`read_frame_image`] that may skip rows: an EXR decodes only the blocks holding one of
/// `rows` ([`read_exr_rows`]); 8-bit frames are decoded whole and linearised in `rows`
/// only ([`read_ldr_rows`]).
pub fn read_frame_image_rows(path: impl AsRef<Path>, rows: Option<&[u32]>) -> Result<HdrImage> {
    read_frame_image_with(path, rows, &crate::color::Response::Srgb)
}

/// [`read_frame_image_rows`] with the camera response of 8- and 16-bit frames ([`read_ldr`]);
/// EXR frames are linear and ignore it.
pub fn read_frame_image_with(
    path: impl AsRef<Path>,
    rows: Option<&[u32]>,
    response: &crate::color::Response,
) -> Result<HdrImage> {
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
        Some("png" | "jpg" | "jpeg") => read_ldr_rows(path, response, rows),
        _ => Err(image_err(
            path,
            "unknown frame image extension (expected .exr, .png, .jpg or .jpeg)",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) fn tmpdir() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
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
