//! The one frame type every sequence reader produces, and the HDR image it carries.

use crate::camera::{Intrinsics, Pose};
use crate::Rgb;

/// Per-pixel flags set by readers. A flagged pixel is not an observation of radiance.
pub mod pixel_flags {
    /// The pixel was clipped at the top of an LDR range (8-bit value 255 in any channel) or
    /// saturated a half float: its true radiance is higher than stored.
    pub const CLIPPED: u8 = 1;
    /// The pixel value is NaN, infinite or negative.
    pub const INVALID: u8 = 2;
    /// The decoder skipped the pixel's rows: no pixel of them was asked for (see
    /// `estimate::PixelPlan`). Its stored value (0) means nothing.
    pub const NOT_DECODED: u8 = 4;
}

/// A linear HDR RGB image, row-major, origin top-left.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HdrImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Linear, scene-referred RGB radiance per pixel, `width * height` entries.
    pub pixels: Vec<Rgb>,
    /// Per-pixel flags ([`pixel_flags`]); empty means no pixel is flagged.
    pub flags: Vec<u8>,
}

impl HdrImage {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Self {
        HdrImage {
            width,
            height,
            pixels: vec![Rgb::ZERO; width as usize * height as usize],
            flags: Vec::new(),
        }
    }

    /// The pixel at (x, y).
    #[inline]
    pub fn get(&self, x: u32, y: u32) -> Rgb {
        self.pixels[y as usize * self.width as usize + x as usize]
    }

    /// The flags of pixel (x, y) (0 when none are stored).
    #[inline]
    pub fn flag(&self, x: u32, y: u32) -> u8 {
        if self.flags.is_empty() {
            0
        } else {
            self.flags[y as usize * self.width as usize + x as usize]
        }
    }

    /// Flags every non-finite or negative pixel [`pixel_flags::INVALID`]. Returns how many.
    pub fn flag_invalid(&mut self) -> usize {
        let mut n = 0;
        for (i, p) in self.pixels.iter().enumerate() {
            if !p.is_finite() || p.min_element() < 0.0 {
                if self.flags.is_empty() {
                    self.flags = vec![0; self.pixels.len()];
                }
                self.flags[i] |= pixel_flags::INVALID;
                n += 1;
            }
        }
        n
    }

    /// Mean of the pixels (all channels), ignoring flagged ones.
    pub fn mean(&self) -> Rgb {
        let mut s = glam::DVec3::ZERO;
        let mut n = 0usize;
        for (i, p) in self.pixels.iter().enumerate() {
            if self.flags.is_empty() || self.flags[i] == 0 {
                s += p.as_dvec3();
                n += 1;
            }
        }
        if n == 0 {
            Rgb::ZERO
        } else {
            (s / n as f64).as_vec3()
        }
    }
}

/// A depth map: z-depth along the camera's optical axis, metres; 0 means missing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Depth per pixel in metres (z, not ray length); 0 = missing.
    pub depth_m: Vec<f32>,
}

/// One captured frame, whatever layout it came from.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Position of the frame in its sequence (0-based, in reading order).
    pub index: u64,
    /// Capture time, seconds (dataset's clock; synthetic sequences: index / fps).
    pub timestamp: f64,
    /// Camera-to-world pose, OpenCV axes.
    pub pose: Pose,
    /// Intrinsics of `image`.
    pub intrinsics: Intrinsics,
    /// Linear HDR radiance (LDR inputs are linearised, clipped pixels flagged).
    pub image: HdrImage,
    /// Optional depth map (may have its own resolution).
    pub depth: Option<DepthMap>,
}
