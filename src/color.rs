//! Colour arithmetic shared by every module that turns radiance into numbers or pixels:
//! BT.709 luminance, the sRGB transfer curves (IEC 61966-2-1) and the camera responses an
//! 8-bit frame is linearised with ([`Response`]). Numerical core: no IO.

use std::sync::Arc;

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

/// How a camera's encoded values map to linear radiance (its response curve), applied by
/// the frame readers to 8- and 16-bit frames; HDR frames (EXR, float wire frames) are
/// linear already and ignore it.
///
/// The linear values are in the camera's own units: a code of 255 is radiance 1 times an
/// unknown exposure, which the estimate does not need (albedos are ratios of radiances in
/// the same units; docs/design.md, "8-bit captures").
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Response {
    /// The sRGB EOTF (IEC 61966-2-1): what phones, webcams and the datasets' JPEGs use.
    #[default]
    Srgb,
    /// A pure power law `linear = code^gamma` (`code` in `[0, 1]`), gamma > 0.
    Gamma(f32),
    /// The codes are linear already (`linear = code`).
    Linear,
    /// A measured response: the linear value of each of the 256 8-bit codes, non-decreasing
    /// (16-bit codes interpolate it).
    Table(Arc<[f32; 256]>),
}

impl Response {
    /// The linear value of an encoded value `c` in `[0, 1]`.
    pub fn decode(&self, c: f32) -> f32 {
        let c = c.clamp(0.0, 1.0);
        match self {
            Response::Srgb => srgb_to_linear(c),
            Response::Gamma(g) => c.powf(*g),
            Response::Linear => c,
            Response::Table(t) => {
                let x = c * 255.0;
                let i = (x.floor() as usize).min(254);
                let f = x - i as f32;
                t[i] + (t[i + 1] - t[i]) * f
            }
        }
    }

    /// The encoded value in `[0, 1]` of a linear value (clamped to the response's range):
    /// the inverse of [`Self::decode`].
    pub fn encode(&self, l: f32) -> f32 {
        let l = if l.is_finite() { l.max(0.0) } else { 0.0 };
        if l >= 1.0 && !matches!(self, Response::Table(_)) {
            return 1.0;
        }
        match self {
            Response::Srgb => linear_to_srgb(l.min(1.0)),
            Response::Gamma(g) => l.min(1.0).powf(1.0 / *g),
            Response::Linear => l.min(1.0),
            Response::Table(t) => {
                if l <= t[0] {
                    return 0.0;
                }
                if l >= t[255] {
                    return 1.0;
                }
                // The last code whose value is at most `l`, then linear within its step.
                let i = t.partition_point(|&v| v <= l).clamp(1, 255) - 1;
                let step = t[i + 1] - t[i];
                let f = if step > 0.0 { (l - t[i]) / step } else { 0.0 };
                (i as f32 + f) / 255.0
            }
        }
    }

    /// The 256-entry decode table of the 8-bit codes.
    pub fn table8(&self) -> [f32; 256] {
        match self {
            Response::Table(t) => **t,
            _ => std::array::from_fn(|i| self.decode(i as f32 / 255.0)),
        }
    }

    /// Checks a measured table: finite, non-negative, non-decreasing, not constant.
    pub fn from_table(t: [f32; 256]) -> std::result::Result<Response, String> {
        if let Some(i) = t.iter().position(|v| !v.is_finite() || *v < 0.0) {
            return Err(format!("code {i}: value {} is not a finite non-negative number", t[i]));
        }
        if let Some(i) = (1..256).find(|&i| t[i] < t[i - 1]) {
            return Err(format!(
                "code {i}: value {} is below code {}'s {}",
                t[i],
                i - 1,
                t[i - 1]
            ));
        }
        if t[255] <= t[0] {
            return Err("the table is constant".into());
        }
        Ok(Response::Table(Arc::new(t)))
    }
}

impl std::fmt::Display for Response {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Response::Srgb => write!(f, "srgb"),
            Response::Gamma(g) => write!(f, "gamma:{g}"),
            Response::Linear => write!(f, "linear"),
            Response::Table(_) => write!(f, "table"),
        }
    }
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

    #[test]
    fn responses_invert_and_tables_interpolate() {
        let t = Response::Srgb.table8();
        for (i, v) in t.iter().enumerate() {
            assert!((v - srgb_to_linear(i as f32 / 255.0)).abs() < 1e-6);
        }
        let table = Response::from_table(t).unwrap();
        for r in [Response::Srgb, Response::Gamma(2.2), Response::Linear, table] {
            for k in 0..=20 {
                let l = k as f32 / 20.0;
                let back = r.decode(r.encode(l));
                assert!((back - l).abs() < 2e-3, "{r}: {l} -> {back}");
            }
            assert_eq!(r.encode(7.0), 1.0, "{r} clamps");
        }
        assert!((Response::Gamma(2.0).decode(0.5) - 0.25).abs() < 1e-7);
        let mut bad = t;
        bad[10] = bad[9] - 1e-3;
        assert!(Response::from_table(bad).unwrap_err().contains("code 10"));
    }
}
