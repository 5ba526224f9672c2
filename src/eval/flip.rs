//! NVIDIA FLIP, the image-difference metric: LDR-FLIP and HDR-FLIP.
//!
//! Our own implementation of the metric of Andersson et al., "FLIP: A Difference Evaluator
//! for Alternating Images" (HPG 2020) and "Visualizing Errors in Rendered High Dynamic
//! Range Images" (Eurographics 2021). Every constant and every step (filter radii, kernel
//! normalisation, border clamping, colour transforms, exposure range) follows the reference
//! implementation `flip-evaluator` 1.7 (NVlabs/flip), and `tests/flip_reference.rs` checks
//! the maps against that reference's output on committed fixtures.
//!
//! Numerics are in `f32` as in the reference, so that maps agree to float rounding; the
//! mean is accumulated in `f64`.
//!
//! # Input convention
//! Both functions take *linear* RGB ([`HdrImage::pixels`]; its flags are ignored).
//! - [`ldr_flip`] clamps each channel to [0, 1] and runs LDR-FLIP on the linear values.
//!   This is the reference's `flip_evaluator.evaluate(ref, test, "LDR", inputsRGB=False)`.
//!   The reference's *default* for LDR (`inputsRGB=True`) decodes its float input from
//!   sRGB first: `evaluate(srgb_encode(x), srgb_encode(y), "LDR")` equals
//!   `ldr_flip(x, y)` (up to the rounding of the encode/decode round trip; the fixture
//!   `ldr_noise_srgb` checks it). `io::image::read_ldr_srgb` linearises with the same sRGB
//!   EOTF, so its output of sRGB-encoded values is what this function expects.
//! - [`hdr_flip`] takes scene-referred linear radiance (any non-negative value), as the
//!   reference's `evaluate(ref, test, "HDR")` does (HDR input is always linear there).
//!   Per exposure `c`, both images are scaled by `2^c`, tone-mapped, clamped to [0, 1]
//!   and compared by LDR-FLIP on those linear values (this version of the reference
//!   applies no sRGB encoding to the tone-mapped images).
//!
//! Non-finite input (NaN, +-inf) is rejected with [`EvalError::NonFinite`]: the reference
//! would propagate NaN through the filters into whole neighbourhoods of the map.

use crate::color::luminance;
use glam::{Vec3, Vec4};
use rayon::prelude::*;

use crate::frame::HdrImage;

/// The reference's default pixels per degree: a 3840-pixel-wide, 0.7 m wide monitor seen
/// from 0.7 m, `0.7 * (3840 / 0.7) * pi / 180`, evaluated in `f32` as the reference does
/// (67.02064514160156).
pub const DEFAULT_PIXELS_PER_DEGREE: f64 = 67.020_645_141_601_56;

/// Pixels per degree of visual angle for a display `width_px` pixels and `width_m` metres
/// wide seen from `distance_m` metres: `distance * (width_px / width_m) * pi / 180` (the
/// reference's small-angle formula).
pub fn pixels_per_degree(distance_m: f64, width_px: f64, width_m: f64) -> f64 {
    distance_m * (width_px / width_m) * std::f64::consts::PI / 180.0
}

/// Errors of the FLIP evaluation. Never a panic on user data.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// Reference and test differ in size.
    #[error("image sizes differ: reference {}x{}, test {}x{}", .reference.0, .reference.1, .test.0, .test.1)]
    SizeMismatch {
        /// Width and height of the reference.
        reference: (u32, u32),
        /// Width and height of the test image.
        test: (u32, u32),
    },
    /// An image whose pixel vector does not hold `width * height` pixels.
    #[error("{image} image is {width}x{height} but holds {len} pixels")]
    PixelCount {
        /// "reference" or "test".
        image: &'static str,
        /// Its declared width.
        width: u32,
        /// Its declared height.
        height: u32,
        /// The length of its pixel vector.
        len: usize,
    },
    /// An image without pixels.
    #[error("images are empty ({width}x{height})")]
    Empty {
        /// The width.
        width: u32,
        /// The height.
        height: u32,
    },
    /// A NaN or infinite channel.
    #[error("{image} image: pixel ({x}, {y}) is not finite")]
    NonFinite {
        /// "reference" or "test".
        image: &'static str,
        /// Column of the first such pixel (row-major scan).
        x: u32,
        /// Row of the first such pixel.
        y: u32,
    },
    /// An option out of its range (pixels per degree not positive and finite, a start
    /// exposure above the stop exposure, zero exposures).
    #[error("invalid FLIP option: {0}")]
    InvalidOption(String),
    /// HDR-FLIP could not derive its exposure range from the reference: its largest or its
    /// median luminance is not positive (for example an all-black reference). Pass
    /// [`FlipOptions::hdr_exposure`] to evaluate such images.
    #[error("no automatic HDR exposure range: reference luminance max {max}, median {median}")]
    NoExposureRange {
        /// The reference's largest luminance.
        max: f32,
        /// The reference's median luminance.
        median: f32,
    },
}

/// The tone mapper HDR-FLIP applies per exposure (the reference's three).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum ToneMapper {
    /// ACES filmic fit (Narkowicz) with a 0.6 pre-exposure cancelled out; the default.
    #[default]
    Aces,
    /// Hable's (Uncharted 2) curve as a rational fit.
    Hable,
    /// Reinhard on luminance: `c / (1 + Y)`.
    Reinhard,
}

impl ToneMapper {
    /// Coefficients `[a, b, c, d, e, f]` of `T(x) = (a x^2 + b x + c) / (d x^2 + e x + f)`,
    /// per channel. For Reinhard they describe the curve used to find the exposure range
    /// (`x / (1 + x)`); the tone mapping itself divides by `1 + luminance`.
    pub fn coefficients(self) -> [f32; 6] {
        match self {
            ToneMapper::Reinhard => [0.0, 1.0, 0.0, 0.0, 1.0, 1.0],
            ToneMapper::Aces => [0.6 * 0.6 * 2.51, 0.6 * 0.03, 0.0, 0.6 * 0.6 * 2.43, 0.6 * 0.59, 0.14],
            ToneMapper::Hable => [0.231683, 0.013791, 0.0, 0.18, 0.3, 0.018],
        }
    }

    /// Tone-maps one linear colour (not clamped).
    #[inline]
    pub fn apply(self, c: Vec3) -> Vec3 {
        if self == ToneMapper::Reinhard {
            return c * (1.0 / (1.0 + luminance(c)));
        }
        let [a, b, cc, d, e, f] = self.coefficients();
        let c2 = c * c;
        (c2 * a + c * b + Vec3::splat(cc)) / (c2 * d + c * e + Vec3::splat(f))
    }
}

/// Options of [`ldr_flip`] and [`hdr_flip`]. `Default` gives the reference's defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct FlipOptions {
    /// Pixels per degree of visual angle; default [`DEFAULT_PIXELS_PER_DEGREE`]. Sets the
    /// widths of the colour filters and the edge/point detectors. Used in `f32`.
    pub pixels_per_degree: f64,
    /// HDR only: the exposure range `(start, stop)` in stops (log2 scale factors). `None`
    /// derives it from the reference as the reference implementation does.
    pub hdr_exposure: Option<(f32, f32)>,
    /// HDR only: the number of exposures, evenly spaced from start to stop inclusive
    /// (1 evaluates the start exposure alone). `None`: `max(2, ceil(stop - start))`.
    pub hdr_num_exposures: Option<usize>,
    /// HDR only: the tone mapper.
    pub tone_mapper: ToneMapper,
}

impl Default for FlipOptions {
    fn default() -> Self {
        FlipOptions {
            pixels_per_degree: DEFAULT_PIXELS_PER_DEGREE,
            hdr_exposure: None,
            hdr_num_exposures: None,
            tone_mapper: ToneMapper::Aces,
        }
    }
}

/// The exposures HDR-FLIP evaluated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExposureRange {
    /// First exposure, in stops: images are scaled by `2^start`.
    pub start: f32,
    /// Last exposure, in stops.
    pub stop: f32,
    /// Number of exposures, evenly spaced from `start` to `stop`.
    pub count: usize,
}

/// The outcome of a FLIP evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct FlipResult {
    /// Width of the map.
    pub width: u32,
    /// Height of the map.
    pub height: u32,
    /// Per-pixel FLIP error in [0, 1], row-major like the inputs.
    pub map: Vec<f32>,
    /// The mean of `map` (the FLIP score).
    pub mean: f64,
    /// HDR-FLIP: the exposures evaluated. `None` for LDR-FLIP.
    pub exposures: Option<ExposureRange>,
}

/// LDR-FLIP between a reference and a test image, both linear RGB nominally in [0, 1]
/// (channels are clamped to [0, 1]). See the [module docs](self) for how this maps onto
/// the reference implementation's calls.
pub fn ldr_flip(reference: &HdrImage, test: &HdrImage, options: &FlipOptions) -> Result<FlipResult, EvalError> {
    let (w, h) = check_inputs(reference, test)?;
    let ppd = check_ppd(options)?;
    let filters = Filters::new(ppd);
    let to_ycxcz = |c: Vec3| linear_rgb_to_ycxcz(c.clamp(Vec3::ZERO, Vec3::ONE));
    let mut ws = Workspace::new(w * h);
    ws.convert(reference, test, to_ycxcz);
    let mut map = vec![0.0f32; w * h];
    ws.ldr_pass(w, h, &filters, &mut map);
    Ok(FlipResult {
        width: reference.width,
        height: reference.height,
        mean: mean(&map),
        map,
        exposures: None,
    })
}

/// HDR-FLIP between a reference and a test image of linear, scene-referred radiance: the
/// per-pixel maximum of LDR-FLIP over a range of exposures of the tone-mapped images.
///
/// Without [`FlipOptions::hdr_exposure`], the range comes from the reference's luminance
/// `Y = 0.2126 R + 0.7152 G + 0.0722 B` (BT.709): with `x_max` the input at which the tone
/// curve reaches 0.85, `start = log2(x_max / Y_max)` and `stop = log2(x_max / Y_median)`,
/// where `Y_median` is the element of rank `n / 2` (0-based) of the sorted luminances (the
/// upper median for even `n`), as the reference picks it.
pub fn hdr_flip(reference: &HdrImage, test: &HdrImage, options: &FlipOptions) -> Result<FlipResult, EvalError> {
    let (w, h) = check_inputs(reference, test)?;
    let ppd = check_ppd(options)?;
    let tm = options.tone_mapper;
    let (start, stop) = match options.hdr_exposure {
        Some((start, stop)) => {
            if !(start.is_finite() && stop.is_finite() && start <= stop) {
                return Err(EvalError::InvalidOption(format!(
                    "HDR exposure range ({start}, {stop}) must be finite with start <= stop"
                )));
            }
            (start, stop)
        }
        None => automatic_exposure_range(&reference.pixels, tm)?,
    };
    let count = match options.hdr_num_exposures {
        Some(0) => return Err(EvalError::InvalidOption("zero HDR exposures".into())),
        Some(n) => n,
        None => ((stop - start).ceil()).max(2.0) as usize,
    };
    let step = if count > 1 {
        (stop - start) / (count - 1) as f32
    } else {
        0.0
    };

    let filters = Filters::new(ppd);
    let mut ws = Workspace::new(w * h);
    let mut map = vec![0.0f32; w * h];
    let mut pass = vec![0.0f32; w * h];
    for i in 0..count {
        let exposure = start + i as f32 * step;
        let m = 2.0f32.powf(exposure);
        let to_ycxcz = |c: Vec3| linear_rgb_to_ycxcz(tm.apply(c * m).clamp(Vec3::ZERO, Vec3::ONE));
        ws.convert(reference, test, to_ycxcz);
        ws.ldr_pass(w, h, &filters, &mut pass);
        map.par_iter_mut().zip(pass.par_iter()).for_each(|(d, &s)| {
            if s > *d {
                *d = s;
            }
        });
    }
    Ok(FlipResult {
        width: reference.width,
        height: reference.height,
        mean: mean(&map),
        map,
        exposures: Some(ExposureRange { start, stop, count }),
    })
}

/// The exposure range HDR-FLIP derives from a reference image (see [`hdr_flip`]).
pub fn automatic_exposure_range(reference: &[Vec3], tone_mapper: ToneMapper) -> Result<(f32, f32), EvalError> {
    let [a0, b0, c0, d0, e0, f0] = tone_mapper.coefficients();
    let t = 0.85f32;
    let (a, b, c) = (a0 - t * d0, b0 - t * e0, c0 - t * f0);
    // Larger root of a x^2 + b x + c = 0: where the tone curve reaches t.
    let x_max = if a == 0.0 {
        -c / b
    } else {
        let d1 = -0.5 * (b / a);
        let d2 = (d1 * d1 - c / a).sqrt();
        d1 + d2
    };
    let mut lum: Vec<f32> = reference.iter().map(|&p| luminance(p)).collect();
    let y_max = lum.iter().copied().fold(-1e30f32, f32::max);
    let median = if lum.is_empty() {
        0.0
    } else {
        let mid = lum.len() / 2;
        *lum.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    let start = (x_max / y_max).log2();
    let stop = (x_max / median).log2();
    if !(y_max > 0.0 && median > 0.0 && start.is_finite() && stop.is_finite()) {
        return Err(EvalError::NoExposureRange { max: y_max, median });
    }
    Ok((start, stop))
}

// ---------------------------------------------------------------------------------------
// Constants of the reference (FLIP.h of flip-evaluator 1.7).

/// Exponent of the colour difference (`gqc`).
const COLOR_EXPONENT: f32 = 0.7;
/// Fraction of `cmax` where the colour remap changes slope (`gpc`).
const COLOR_KNEE: f32 = 0.4;
/// Remapped value at the knee (`gpt`).
const COLOR_KNEE_VALUE: f32 = 0.95;
/// Width of the edge/point detectors in degrees (`gw`); sigma = 0.5 * gw * ppd pixels.
const FEATURE_WIDTH: f32 = 0.082;
/// Exponent of the feature difference (`gqf`).
const FEATURE_EXPONENT: f32 = 0.5;

/// CSF Gaussians `a sqrt(pi / b) exp(-pi^2 x^2 / b)`, x in degrees: (a, b).
const GAUSS_Y: (f32, f32) = (1.0, 0.0047);
const GAUSS_CX: (f32, f32) = (1.0, 0.0053);
const GAUSS_CZ1: (f32, f32) = (34.1, 0.04);
const GAUSS_CZ2: (f32, f32) = (13.5, 0.025);

/// D65 reference white (XYZ, Y = 1) and its reciprocal, as the reference spells them
/// (nine digits: the same f32 values, kept so they can be compared with the source).
#[allow(clippy::excessive_precision)]
const D65: Vec3 = Vec3::new(0.950_428_545, 1.0, 1.088_900_371);
#[allow(clippy::excessive_precision)]
const INV_D65: Vec3 = Vec3::new(1.052_156_925, 1.0, 0.918_357_670);

#[inline]
fn linear_rgb_to_xyz(c: Vec3) -> Vec3 {
    let a11 = 10135552.0f32 / 24577794.0;
    let a12 = 8788810.0f32 / 24577794.0;
    let a13 = 4435075.0f32 / 24577794.0;
    let a21 = 2613072.0f32 / 12288897.0;
    let a22 = 8788810.0f32 / 12288897.0;
    let a23 = 887015.0f32 / 12288897.0;
    let a31 = 1425312.0f32 / 73733382.0;
    let a32 = 8788810.0f32 / 73733382.0;
    let a33 = 70074185.0f32 / 73733382.0;
    Vec3::new(
        a11 * c.x + a12 * c.y + a13 * c.z,
        a21 * c.x + a22 * c.y + a23 * c.z,
        a31 * c.x + a32 * c.y + a33 * c.z,
    )
}

/// XYZ (D65) to linear sRGB primaries, the reference's nine-digit matrix.
#[inline]
#[allow(clippy::excessive_precision)]
fn xyz_to_linear_rgb(c: Vec3) -> Vec3 {
    Vec3::new(
        3.241_003_275 * c.x + -1.537_398_934 * c.y + -0.498_615_861 * c.z,
        -0.969_224_334 * c.x + 1.875_930_071 * c.y + 0.041_554_224 * c.z,
        0.055_639_423 * c.x + -0.204_011_202 * c.y + 1.057_148_933 * c.z,
    )
}

#[inline]
fn linear_rgb_to_ycxcz(c: Vec3) -> Vec3 {
    let v = linear_rgb_to_xyz(c) * INV_D65;
    Vec3::new(116.0 * v.y - 16.0, 500.0 * (v.x - v.y), 200.0 * (v.y - v.z))
}

#[inline]
fn ycxcz_to_xyz(c: Vec3) -> Vec3 {
    let y = (c.x + 16.0) / 116.0;
    let cx = c.y / 500.0;
    let cz = c.z / 200.0;
    Vec3::new(y + cx, y, y - cz) * D65
}

#[inline]
fn xyz_to_lab(c: Vec3) -> Vec3 {
    let delta = 6.0f32 / 29.0;
    let delta_sq = delta * delta;
    let delta_cube = delta * delta_sq;
    let factor = 1.0 / (3.0 * delta_sq);
    let term = 4.0f32 / 29.0;
    let f = |t: f32| {
        if t > delta_cube {
            t.powf(1.0 / 3.0)
        } else {
            factor * t + term
        }
    };
    let v = c * INV_D65;
    let (fx, fy, fz) = (f(v.x), f(v.y), f(v.z));
    Vec3::new(116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz))
}

/// CIELAB with the Hunt adjustment: a and b scaled by 0.01 L.
#[inline]
fn hunt_lab(lab: Vec3) -> Vec3 {
    Vec3::new(lab.x, 0.01 * lab.x * lab.y, 0.01 * lab.x * lab.z)
}

/// HyAB distance: |dL| + |d(a, b)|.
#[inline]
fn hyab(p: Vec3, q: Vec3) -> f32 {
    let da = p.y - q.y;
    let db = p.z - q.z;
    (p.x - q.x).abs() + (da * da + db * db).sqrt()
}

/// `cmax`: the HyAB distance, raised to the colour exponent, between Hunt-adjusted green
/// and blue, the largest difference of the gamut.
fn max_color_distance() -> f32 {
    let green = hunt_lab(xyz_to_lab(linear_rgb_to_xyz(Vec3::new(0.0, 1.0, 0.0))));
    let blue = hunt_lab(xyz_to_lab(linear_rgb_to_xyz(Vec3::new(0.0, 0.0, 1.0))));
    hyab(green, blue).powf(COLOR_EXPONENT)
}

/// The separable filters of one ppd.
struct Filters {
    /// Colour (CSF) filter taps, one 1D kernel per lane: (Y, Cx, Cz part 1, Cz part 2).
    /// The 2D filter of Y and Cx is the outer product of its lane with itself; that of Cz is
    /// the sum of the outer products of lanes 3 and 4 (each the square root of its 2D
    /// Gaussian), normalised so that the 2D weights of each channel sum to 1.
    spatial: Vec<Vec4>,
    /// Feature filter taps for the first (horizontal) pass, applied to the normalised
    /// luminance: lanes (dG, ddG, G, G).
    feature_first: Vec<Vec4>,
    /// Feature filter taps for the second (vertical) pass on (dx, ddx, G, G): lanes
    /// (G, G, dG, ddG), giving (dx, ddx, dy, ddy).
    feature_second: Vec<Vec4>,
    cmax: f32,
    pccmax: f32,
}

impl Filters {
    fn new(ppd: f32) -> Self {
        let pi = std::f32::consts::PI;
        let pi_sq = pi * pi;
        let gauss = |x2: f32, (a, b): (f32, f32)| a * (pi / b).sqrt() * (-pi_sq * x2 / b).exp();
        let gauss_sqrt = |x2: f32, (a, b): (f32, f32)| (a * (pi / b).sqrt()).sqrt() * (-pi_sq * x2 / b).exp();

        // Colour filters: radius from the widest Gaussian, taps at pixel centres in degrees.
        let b_max = GAUSS_Y.1.max(GAUSS_CX.1).max(GAUSS_CZ1.1).max(GAUSS_CZ2.1);
        let radius = (3.0 * (b_max / (2.0 * pi_sq)).sqrt() * ppd).ceil() as i32;
        let dx = 1.0 / ppd;
        let mut spatial: Vec<Vec4> = (-radius..=radius)
            .map(|i| {
                let x = i as f32 * dx;
                let x2 = x * x;
                Vec4::new(
                    gauss(x2, GAUSS_Y),
                    gauss(x2, GAUSS_CX),
                    gauss_sqrt(x2, GAUSS_CZ1),
                    gauss_sqrt(x2, GAUSS_CZ2),
                )
            })
            .collect();
        let mut sum = Vec4::ZERO;
        for w in &spatial {
            sum += *w;
        }
        let cz_norm = 1.0 / (sum.z * sum.z + sum.w * sum.w).sqrt();
        for w in &mut spatial {
            *w = Vec4::new(w.x * (1.0 / sum.x), w.y * (1.0 / sum.y), w.z * cz_norm, w.w * cz_norm);
        }

        // Feature filters: Gaussian of sigma 0.5 * gw * ppd pixels and its first and second
        // derivatives; G sums to 1, the positive and the negative taps of each derivative to
        // +1 and -1.
        let sigma = 0.5 * FEATURE_WIDTH * ppd;
        let fr = (3.0 * sigma).ceil() as i32;
        let raw: Vec<(f32, f32, f32)> = (-fr..=fr)
            .map(|i| {
                let x = i as f32;
                let g = (-(x * x) / (2.0 * sigma * sigma)).exp();
                (g, -x * g, (x * x / (sigma * sigma) - 1.0) * g)
            })
            .collect();
        let (mut g_sum, mut dg_pos, mut dg_neg, mut ddg_pos, mut ddg_neg) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for &(g, dg, ddg) in &raw {
            g_sum += g;
            if dg > 0.0 {
                dg_pos += dg;
            } else {
                dg_neg -= dg;
            }
            if ddg > 0.0 {
                ddg_pos += ddg;
            } else {
                ddg_neg -= ddg;
            }
        }
        let norm: Vec<(f32, f32, f32)> = raw
            .iter()
            .map(|&(g, dg, ddg)| {
                (
                    g / g_sum,
                    dg / if dg > 0.0 { dg_pos } else { dg_neg },
                    ddg / if ddg > 0.0 { ddg_pos } else { ddg_neg },
                )
            })
            .collect();
        let feature_first = norm.iter().map(|&(g, dg, ddg)| Vec4::new(dg, ddg, g, g)).collect();
        let feature_second = norm.iter().map(|&(g, dg, ddg)| Vec4::new(g, g, dg, ddg)).collect();

        let cmax = max_color_distance();
        Filters {
            spatial,
            feature_first,
            feature_second,
            cmax,
            pccmax: COLOR_KNEE * cmax,
        }
    }
}

/// Buffers of one LDR-FLIP pass, reused across the exposures of HDR-FLIP.
struct Workspace {
    ref_ycc: Vec<Vec3>,
    test_ycc: Vec<Vec3>,
    ref_h: Vec<Vec4>,
    test_h: Vec<Vec4>,
    color: Vec<f32>,
}

impl Workspace {
    /// Both images through `to_ycxcz` into the YCxCz buffers.
    fn convert(&mut self, reference: &HdrImage, test: &HdrImage, to_ycxcz: impl Fn(Vec3) -> Vec3 + Sync) {
        for (out, img) in [(&mut self.ref_ycc, reference), (&mut self.test_ycc, test)] {
            out.par_iter_mut()
                .zip(img.pixels.par_iter())
                .for_each(|(o, &c)| *o = to_ycxcz(c));
        }
    }

    fn new(n: usize) -> Self {
        Workspace {
            ref_ycc: vec![Vec3::ZERO; n],
            test_ycc: vec![Vec3::ZERO; n],
            ref_h: vec![Vec4::ZERO; n],
            test_h: vec![Vec4::ZERO; n],
            color: vec![0.0; n],
        }
    }

    /// LDR-FLIP of `ref_ycc` against `test_ycc` (YCxCz of linear RGB in [0, 1]) into `out`.
    fn ldr_pass(&mut self, w: usize, h: usize, f: &Filters, out: &mut [f32]) {
        // Colour pipeline: CSF filter per opponent channel, then the HyAB difference.
        let lanes = |c: &Vec3| Vec4::new(c.x, c.y, c.z, c.z);
        convolve_rows(&self.ref_ycc, lanes, w, &f.spatial, &mut self.ref_h);
        convolve_rows(&self.test_ycc, lanes, w, &f.spatial, &mut self.test_h);
        let (cmax, pccmax) = (f.cmax, f.pccmax);
        convolve_columns(
            &self.ref_h,
            &self.test_h,
            w,
            h,
            &f.spatial,
            &mut self.color,
            |r, t, _| color_difference(r, t, cmax, pccmax),
        );

        // Feature pipeline on the unfiltered normalised luminance (Y + 16) / 116.
        let gray = |c: &Vec3| Vec4::splat(c.x * (1.0 / 116.0) + 16.0 / 116.0);
        convolve_rows(&self.ref_ycc, gray, w, &f.feature_first, &mut self.ref_h);
        convolve_rows(&self.test_ycc, gray, w, &f.feature_first, &mut self.test_h);
        let color = &self.color;
        convolve_columns(&self.ref_h, &self.test_h, w, h, &f.feature_second, out, |r, t, i| {
            let edge_r = (r.x * r.x + r.z * r.z).sqrt();
            let edge_t = (t.x * t.x + t.z * t.z).sqrt();
            let point_r = (r.y * r.y + r.w * r.w).sqrt();
            let point_t = (t.y * t.y + t.w * t.w).sqrt();
            let d_edge = (edge_r - edge_t).abs();
            let d_point = (point_r - point_t).abs();
            let feature = (std::f32::consts::FRAC_1_SQRT_2 * if d_edge > d_point { d_edge } else { d_point })
                .powf(FEATURE_EXPONENT);
            color[i].powf(1.0 - feature)
        });
    }
}

/// The remapped colour difference of two filtered YCxCz values (lanes Y, Cx, Cz1, Cz2).
#[inline]
fn color_difference(r: Vec4, t: Vec4, cmax: f32, pccmax: f32) -> f32 {
    let lab = |v: Vec4| {
        let rgb = xyz_to_linear_rgb(ycxcz_to_xyz(Vec3::new(v.x, v.y, v.z + v.w))).clamp(Vec3::ZERO, Vec3::ONE);
        hunt_lab(xyz_to_lab(linear_rgb_to_xyz(rgb)))
    };
    let d = hyab(lab(r), lab(t)).powf(COLOR_EXPONENT);
    if d < pccmax {
        d * (COLOR_KNEE_VALUE / pccmax)
    } else {
        COLOR_KNEE_VALUE + ((d - pccmax) / (cmax - pccmax)) * (1.0 - COLOR_KNEE_VALUE)
    }
}

/// Horizontal pass: `dst[x] = sum_k taps[k] * lanes(src[clamp(x + k - r)])`, rows in
/// parallel, borders clamped (edge pixels repeated), taps summed in increasing k.
fn convolve_rows<F>(src: &[Vec3], lanes: F, w: usize, taps: &[Vec4], dst: &mut [Vec4])
where
    F: Fn(&Vec3) -> Vec4 + Sync,
{
    let r = taps.len() / 2;
    dst.par_chunks_mut(w).zip(src.par_chunks(w)).for_each_init(
        || Vec::with_capacity(w + 2 * r),
        |padded, (out, row)| {
            padded.clear();
            let first = lanes(&row[0]);
            let last = lanes(&row[w - 1]);
            padded.extend(std::iter::repeat_n(first, r));
            padded.extend(row.iter().map(&lanes));
            padded.extend(std::iter::repeat_n(last, r));
            for (x, o) in out.iter_mut().enumerate() {
                let window = &padded[x..x + taps.len()];
                let mut acc = Vec4::ZERO;
                for (t, v) in taps.iter().zip(window) {
                    acc += *t * *v;
                }
                *o = acc;
            }
        },
    );
}

/// Vertical pass over both images, then a per-pixel function of the two filtered values
/// and the pixel index: `out[i] = finish(ref, test, i)`. Rows clamped at the borders, taps
/// summed in increasing k (as the reference does).
fn convolve_columns<F>(a: &[Vec4], b: &[Vec4], w: usize, h: usize, taps: &[Vec4], out: &mut [f32], finish: F)
where
    F: Fn(Vec4, Vec4, usize) -> f32 + Sync,
{
    let r = taps.len() as isize / 2;
    out.par_chunks_mut(w).enumerate().for_each_init(
        || (vec![Vec4::ZERO; w], vec![Vec4::ZERO; w]),
        |(acc_a, acc_b), (y, out_row)| {
            acc_a.fill(Vec4::ZERO);
            acc_b.fill(Vec4::ZERO);
            for (k, t) in taps.iter().enumerate() {
                let yy = (y as isize + k as isize - r).clamp(0, h as isize - 1) as usize;
                let (row_a, row_b) = (&a[yy * w..(yy + 1) * w], &b[yy * w..(yy + 1) * w]);
                for x in 0..w {
                    acc_a[x] += *t * row_a[x];
                    acc_b[x] += *t * row_b[x];
                }
            }
            let base = y * w;
            for (x, o) in out_row.iter_mut().enumerate() {
                *o = finish(acc_a[x], acc_b[x], base + x);
            }
        },
    );
}

fn mean(map: &[f32]) -> f64 {
    map.iter().map(|&v| v as f64).sum::<f64>() / map.len() as f64
}

fn check_ppd(options: &FlipOptions) -> Result<f32, EvalError> {
    let ppd = options.pixels_per_degree as f32;
    if !(ppd.is_finite() && ppd > 0.0) {
        return Err(EvalError::InvalidOption(format!(
            "pixels per degree must be positive and finite, got {}",
            options.pixels_per_degree
        )));
    }
    Ok(ppd)
}

pub(crate) fn check_inputs(reference: &HdrImage, test: &HdrImage) -> Result<(usize, usize), EvalError> {
    if (reference.width, reference.height) != (test.width, test.height) {
        return Err(EvalError::SizeMismatch {
            reference: (reference.width, reference.height),
            test: (test.width, test.height),
        });
    }
    let (w, h) = (reference.width as usize, reference.height as usize);
    for (name, img) in [("reference", reference), ("test", test)] {
        if img.pixels.len() != w * h {
            return Err(EvalError::PixelCount {
                image: name,
                width: img.width,
                height: img.height,
                len: img.pixels.len(),
            });
        }
    }
    if w == 0 || h == 0 {
        return Err(EvalError::Empty {
            width: reference.width,
            height: reference.height,
        });
    }
    for (name, img) in [("reference", reference), ("test", test)] {
        if let Some(i) = img.pixels.iter().position(|p| !p.is_finite()) {
            return Err(EvalError::NonFinite {
                image: name,
                x: (i % w) as u32,
                y: (i / w) as u32,
            });
        }
    }
    Ok((w, h))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_ppd_is_the_reference_f32_value() {
        let ppd = 0.7f32 * (3840.0f32 / 0.7) * (std::f32::consts::PI / 180.0);
        assert_eq!(ppd as f64, DEFAULT_PIXELS_PER_DEGREE);
        assert!((pixels_per_degree(0.7, 3840.0, 0.7) - DEFAULT_PIXELS_PER_DEGREE).abs() < 1e-5);
    }

    #[test]
    fn filter_sizes_and_normalisation() {
        let f = Filters::new(DEFAULT_PIXELS_PER_DEGREE as f32);
        // ceil(3 sqrt(0.04 / (2 pi^2)) 67.02) = ceil(9.05) = 10; ceil(3 * 0.5 * 0.082 * 67.02) = 9.
        assert_eq!(f.spatial.len(), 21);
        assert_eq!(f.feature_first.len(), 19);
        let s: Vec4 = f.spatial.iter().copied().sum();
        assert!((s.x - 1.0).abs() < 1e-6 && (s.y - 1.0).abs() < 1e-6);
        assert!((s.z * s.z + s.w * s.w - 1.0).abs() < 1e-5);
        let pos: f32 = f.feature_first.iter().map(|t| t.x.max(0.0)).sum();
        let neg: f32 = f.feature_first.iter().map(|t| t.y.min(0.0)).sum();
        assert!((pos - 1.0).abs() < 1e-6 && (neg + 1.0).abs() < 1e-6);
    }

    #[test]
    fn colour_round_trip_and_white() {
        let white = linear_rgb_to_ycxcz(Vec3::ONE);
        assert!(
            (white - Vec3::new(100.0, 0.0, 0.0)).abs().max_element() < 1e-3,
            "{white}"
        );
        let c = Vec3::new(0.2, 0.5, 0.9);
        let back = xyz_to_linear_rgb(ycxcz_to_xyz(linear_rgb_to_ycxcz(c)));
        assert!((back - c).abs().max_element() < 1e-5, "{back}");
    }

    #[test]
    fn aces_reaches_085_at_x_max() {
        let [a, b, c, d, e, f] = ToneMapper::Aces.coefficients();
        let t = 0.85f32;
        let (qa, qb, qc) = (a - t * d, b - t * e, c - t * f);
        let d1 = -0.5 * (qb / qa);
        let x = d1 + (d1 * d1 - qc / qa).sqrt();
        let y = ToneMapper::Aces.apply(Vec3::splat(x)).x;
        assert!((y - 0.85).abs() < 1e-5, "{x} -> {y}");
    }
}
