//! The pixel noise of captured frames, measured from the frames alone: what bounds how weak
//! a view-dependent signal (a lobe) the estimator can tell from noise.
//!
//! **Estimator.** Where a pixel and its four neighbours see one smooth surface (their depths
//! agree with the plane through them: the centre's depth within [`SMOOTH_DEPTH`] of the
//! neighbours' mean, relative), the difference between the pixel's luminance and its
//! neighbours' mean is noise plus the surface's second difference, which is small on smooth
//! shading. With independent pixel noise of relative standard deviation `s`, that difference
//! over the neighbours' mean has variance `s^2 (1 + 1/4)`; its median absolute value times
//! 1.4826 (a normal distribution's MAD scale) over `sqrt(5/4)` estimates `s`, unmoved by the
//! edges, textures and highlights that the depth test lets through. Renderers' Monte Carlo
//! noise and sensors' shot and read noise are both independent per pixel; a denoised or
//! heavily compressed frame (JPEG) correlates neighbours and reads less noisy than it is.

use crate::color::luminance;
use crate::frame::{DepthMap, HdrImage};

/// Relative depth tolerance of a smooth neighbourhood (second difference of depth over
/// depth): 0.2 %, a plane tilted up to some 80 degrees at the zoo's pixel pitch.
pub const SMOOTH_DEPTH: f32 = 0.002;

/// The darkest neighbourhood [`smooth_residuals`] takes by default, relative to its frame's
/// mean luminance: a tenth.
pub const MIN_LUMINANCE: f32 = 0.1;

/// Relative residuals `(L - mean of 4 neighbours) / mean` of the smooth pixels of one frame
/// (module docs); empty when `depth` is of another size than `image` (or either holds
/// another number of values than its size says). Neighbourhoods darker than
/// `min_luminance` (relative to the frame's mean) are left out: their relative noise says
/// little about lit surfaces.
pub fn smooth_residuals(image: &HdrImage, depth: &DepthMap, min_luminance: f32) -> Vec<f32> {
    let (w, h) = (image.width as usize, image.height as usize);
    let sizes_agree = depth.width as usize == w
        && depth.height as usize == h
        && depth.depth_m.len() == w * h
        && image.pixels.len() == w * h;
    if !sizes_agree || w < 3 || h < 3 {
        return Vec::new();
    }
    let lum: Vec<f32> = image.pixels.iter().map(|&p| luminance(p)).collect();
    let mean = lum.iter().map(|&l| l as f64).sum::<f64>() / lum.len() as f64;
    let floor = (mean as f32 * min_luminance).max(f32::MIN_POSITIVE);
    let d = &depth.depth_m;
    let mut out = Vec::new();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let n = [i - w, i + w, i - 1, i + 1];
            if d[i] <= 0.0 || n.iter().any(|&j| d[j] <= 0.0) {
                continue;
            }
            let dn = n.iter().map(|&j| d[j]).sum::<f32>() / 4.0;
            if (d[i] - dn).abs() > SMOOTH_DEPTH * d[i] {
                continue;
            }
            let ln = n.iter().map(|&j| lum[j]).sum::<f32>() / 4.0;
            if !(ln > floor && lum[i].is_finite()) {
                continue;
            }
            out.push((lum[i] - ln) / ln);
        }
    }
    out
}

/// The relative pixel noise (module docs) from the residuals of [`smooth_residuals`], over
/// any number of frames (replaced by their absolute values); `None` without residuals.
pub fn relative_noise(residuals: &mut [f32]) -> Option<f64> {
    residuals.iter_mut().for_each(|r| *r = r.abs());
    let mad = crate::stats::median(residuals)?;
    Some(crate::stats::MAD_TO_SIGMA * mad as f64 / 1.25f64.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;
    use crate::Rgb;

    /// A tilted plane (depth linear in x and y) under a smooth shading ramp, with pixel noise
    /// of relative sd `s` drawn from a normal distribution.
    fn frame(s: f32, seed: u64) -> (HdrImage, DepthMap) {
        let (w, h) = (96u32, 64u32);
        let mut rng = Pcg32::keyed(seed, &[1]);
        let mut img = HdrImage::new(w, h);
        let mut depth = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let base = 0.2 + 0.3 * x as f32 / w as f32 + 0.1 * y as f32 / h as f32;
                let z = rng.next_standard_normal();
                img.pixels[(y * w + x) as usize] = Rgb::splat(base * (1.0 + s * z));
                depth.push(2.0 + 0.01 * x as f32 + 0.005 * y as f32);
            }
        }
        (
            img,
            DepthMap {
                width: w,
                height: h,
                depth_m: depth,
            },
        )
    }

    #[test]
    fn recovers_the_noise_of_a_smooth_surface() {
        for (s, seed) in [(0.02f32, 1u64), (0.12, 2)] {
            let (img, depth) = frame(s, seed);
            let mut r = smooth_residuals(&img, &depth, 0.01);
            assert!(r.len() > 5000, "{} smooth pixels", r.len());
            let est = relative_noise(&mut r).expect("noise");
            assert!((est / s as f64 - 1.0).abs() < 0.1, "noise {est} for {s}");
        }
    }

    #[test]
    fn a_noiseless_frame_reads_nearly_noiseless_and_edges_are_left_out() {
        let (img, mut depth) = frame(0.0, 3);
        // A depth step down the middle: an occluding edge, whose pixels must not count.
        for y in 0..depth.height {
            for x in 48..depth.width {
                depth.depth_m[(y * depth.width + x) as usize] += 1.0;
            }
        }
        let mut r = smooth_residuals(&img, &depth, 0.01);
        let est = relative_noise(&mut r).expect("noise");
        assert!(est < 1e-3, "noise {est} of a noiseless ramp");
        let (img2, _) = frame(0.0, 3);
        let short = DepthMap {
            width: 10,
            height: 10,
            depth_m: vec![1.0; 100],
        };
        assert!(smooth_residuals(&img2, &short, 0.01).is_empty());
    }
}
