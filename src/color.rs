//! Colour arithmetic shared by every module that turns radiance into numbers or pixels:
//! BT.709 luminance and the sRGB transfer curves (IEC 61966-2-1). Numerical core: no IO.

use crate::Rgb;

/// BT.709 luminance of linear RGB: `0.2126 R + 0.7152 G + 0.0722 B`.
#[inline]
pub fn luminance(c: Rgb) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// The sRGB OETF of a linear value: `12.92 c` for `c <= 0.0031308`, else
/// `1.055 c^(1/2.4) - 0.055`. No clamping: callers clamp to `[0, 1]` as they need.
#[inline]
pub fn linear_to_srgb(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// The sRGB EOTF of an encoded value `c` in `[0, 1]`: `c / 12.92` for `c <= 0.04045`, else
/// `((c + 0.055) / 1.055)^2.4`.
#[inline]
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The 8-bit sRGB code of a linear value, clamped to `[0, 1]` first (non-finite values give 0).
pub fn linear_to_srgb8(x: f32) -> u8 {
    let x = if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 };
    (linear_to_srgb(x) * 255.0 + 0.5) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_end_points_and_round_trip() {
        assert_eq!(linear_to_srgb8(0.0), 0);
        assert_eq!(linear_to_srgb8(1.0), 255);
        assert_eq!(linear_to_srgb8(0.18), 118);
        assert_eq!(linear_to_srgb8(f32::NAN), 0);
        for i in 0..=100 {
            let x = i as f32 / 100.0;
            assert!((srgb_to_linear(linear_to_srgb(x)) - x).abs() < 1e-6);
        }
        assert!((luminance(Rgb::ONE) - 1.0).abs() < 1e-6);
    }
}
