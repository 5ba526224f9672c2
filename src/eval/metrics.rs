//! The evaluation protocol's per-frame metrics and their statistics: L2 of linear radiance,
//! LDR-FLIP and HDR-FLIP of one frame against a reference, summaries over frames, and the
//! comparison of two test sets (the estimate with the non-diffuse lobe against the
//! diffuse-only baseline).
//!
//! Part of the numerical core: no IO, no threads of its own (FLIP runs rayon loops inside).

use crate::frame::HdrImage;

use super::flip::{check_inputs, hdr_flip, ldr_flip, EvalError, ExposureRange, FlipOptions};

/// The L2 error of a test image against a reference.
#[derive(Clone, Debug, PartialEq)]
pub struct L2Result {
    /// Width of the map.
    pub width: u32,
    /// Height of the map.
    pub height: u32,
    /// Per-pixel squared error of linear radiance, averaged over the three channels:
    /// `((dR)^2 + (dG)^2 + (dB)^2) / 3`, row-major like the inputs.
    pub map: Vec<f32>,
    /// The mean of the map over all pixels (accumulated in `f64`): the L2 score.
    pub mean: f64,
}

/// L2 between a reference and a test image of linear radiance: the mean over pixels of
/// the squared error, where a pixel's squared error is the mean over its three channels of
/// `(test - reference)^2`. Differences are taken in `f64` (so a constant offset of `d`
/// in every channel gives `d^2` up to the inputs' own `f32` rounding). Flags are ignored.
///
/// Errors: sizes differ, a pixel vector of the wrong length, an empty image, or a
/// non-finite channel (as for FLIP).
pub fn l2(reference: &HdrImage, test: &HdrImage) -> Result<L2Result, EvalError> {
    let (w, h) = check_inputs(reference, test)?;
    let mut sum = 0.0f64;
    let map: Vec<f32> = reference
        .pixels
        .iter()
        .zip(&test.pixels)
        .map(|(r, t)| {
            let d = [
                t.x as f64 - r.x as f64,
                t.y as f64 - r.y as f64,
                t.z as f64 - r.z as f64,
            ];
            let e = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / 3.0;
            sum += e;
            e as f32
        })
        .collect();
    Ok(L2Result {
        width: w as u32,
        height: h as u32,
        map,
        mean: sum / (w * h) as f64,
    })
}

/// The three metrics of one frame of one test set, with their maps.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameMetrics {
    /// L2 ([`l2`]).
    pub l2: L2Result,
    /// LDR-FLIP on the linear radiance clamped to [0, 1] ([`ldr_flip`]).
    pub ldr_flip: super::FlipResult,
    /// HDR-FLIP with the exposure range derived from the reference ([`hdr_flip`]).
    pub hdr_flip: super::FlipResult,
}

impl FrameMetrics {
    /// The exposure range HDR-FLIP evaluated (always present for an HDR-FLIP result).
    pub fn hdr_exposure(&self) -> Option<ExposureRange> {
        self.hdr_flip.exposures
    }
}

/// Pixels that carry no usable radiance in either image (a channel non-finite or negative:
/// a saturated half float read as infinity, a NaN from a broken renderer) are set to zero in
/// both, so that they count as agreeing and the metrics stay finite. Returns how many.
pub fn mask_invalid(reference: &mut HdrImage, test: &mut HdrImage) -> usize {
    let bad = |c: &crate::Rgb| !c.is_finite() || c.min_element() < 0.0;
    let mut n = 0;
    for (r, t) in reference.pixels.iter_mut().zip(test.pixels.iter_mut()) {
        if bad(r) || bad(t) {
            *r = crate::Rgb::ZERO;
            *t = crate::Rgb::ZERO;
            n += 1;
        }
    }
    n
}

/// L2, LDR-FLIP and HDR-FLIP of `test` against `reference` (see [`FrameMetrics`]).
/// `options` is used for both FLIP variants (pixels per degree; the HDR options).
pub fn frame_metrics(reference: &HdrImage, test: &HdrImage, options: &FlipOptions) -> Result<FrameMetrics, EvalError> {
    Ok(FrameMetrics {
        l2: l2(reference, test)?,
        ldr_flip: ldr_flip(reference, test, options)?,
        hdr_flip: hdr_flip(reference, test, options)?,
    })
}

pub use crate::stats::{percentile, stats, Stats};

/// One frame of a comparison: the two errors and the improvement.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameChange {
    /// Position of the frame in the compared sequences (index into the slices given to
    /// [`compare`]).
    pub position: usize,
    /// Error of the first set ("ours").
    pub ours: f64,
    /// Error of the second set (the baseline).
    pub baseline: f64,
    /// `baseline - ours`: positive when ours is better.
    pub improvement: f64,
}

/// The comparison of two sets' errors over the same frames.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Comparison {
    /// Frames compared.
    pub frames: usize,
    /// Frames where ours has the smaller error (`improvement > 0`).
    pub improved: usize,
    /// Frames where ours has the larger error (`improvement < 0`).
    pub deteriorated: usize,
    /// Frames of equal error.
    pub unchanged: usize,
    /// Mean of the improvements (0 for no frames).
    pub mean_improvement: f64,
    /// Up to `k` frames of largest positive improvement, largest first (ties: earlier
    /// position first).
    pub largest_improvements: Vec<FrameChange>,
    /// Up to `k` frames of largest deterioration (most negative improvement), worst first
    /// (ties: earlier position first). Empty when no frame deteriorates.
    pub largest_deteriorations: Vec<FrameChange>,
}

/// Compares per-frame errors of "ours" against a baseline over the same frames (same
/// positions in both slices; the shorter length is used if they differ). Keeps the `k`
/// largest improvements and deteriorations. A NaN improvement counts as unchanged and is
/// never selected.
pub fn compare(ours: &[f64], baseline: &[f64], k: usize) -> Comparison {
    let changes: Vec<FrameChange> = ours
        .iter()
        .zip(baseline)
        .enumerate()
        .map(|(position, (&o, &b))| FrameChange {
            position,
            ours: o,
            baseline: b,
            improvement: b - o,
        })
        .collect();
    let improved = changes.iter().filter(|c| c.improvement > 0.0).count();
    let deteriorated = changes.iter().filter(|c| c.improvement < 0.0).count();
    let mut up: Vec<FrameChange> = changes.iter().copied().filter(|c| c.improvement > 0.0).collect();
    // Stable sorts: ties keep the earlier position first.
    up.sort_by(|a, b| b.improvement.total_cmp(&a.improvement));
    up.truncate(k);
    let mut down: Vec<FrameChange> = changes.iter().copied().filter(|c| c.improvement < 0.0).collect();
    down.sort_by(|a, b| a.improvement.total_cmp(&b.improvement));
    down.truncate(k);
    let finite: Vec<f64> = changes
        .iter()
        .map(|c| c.improvement)
        .filter(|x| x.is_finite())
        .collect();
    Comparison {
        frames: changes.len(),
        improved,
        deteriorated,
        unchanged: changes.len() - improved - deteriorated,
        mean_improvement: if finite.is_empty() {
            0.0
        } else {
            finite.iter().sum::<f64>() / finite.len() as f64
        },
        largest_improvements: up,
        largest_deteriorations: down,
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn invalid_pixels_are_masked_in_both_images() {
        let mut r = HdrImage::new(3, 1);
        let mut t = HdrImage::new(3, 1);
        r.pixels = vec![
            crate::Rgb::ONE,
            crate::Rgb::splat(f32::INFINITY),
            crate::Rgb::splat(0.5),
        ];
        t.pixels = vec![
            crate::Rgb::splat(2.0),
            crate::Rgb::ONE,
            crate::Rgb::new(0.5, f32::NAN, -1.0),
        ];
        assert_eq!(mask_invalid(&mut r, &mut t), 2);
        assert_eq!(r.pixels, vec![crate::Rgb::ONE, crate::Rgb::ZERO, crate::Rgb::ZERO]);
        assert_eq!(
            t.pixels,
            vec![crate::Rgb::splat(2.0), crate::Rgb::ZERO, crate::Rgb::ZERO]
        );
    }

    use super::*;
    use crate::Rgb;

    fn ramp(w: u32, h: u32) -> HdrImage {
        let mut img = HdrImage::new(w, h);
        for (i, p) in img.pixels.iter_mut().enumerate() {
            let t = i as f32 / (w * h) as f32;
            *p = Rgb::new(0.1 + 0.8 * t, 0.5 * t + 0.2, 0.9 - 0.7 * t);
        }
        img
    }

    #[test]
    fn l2_of_constant_offset_is_its_square() {
        let r = ramp(16, 8);
        let mut t = r.clone();
        for p in &mut t.pixels {
            *p += Rgb::splat(0.1);
        }
        let res = l2(&r, &t).unwrap();
        assert!((res.mean - 0.01).abs() < 1e-8, "{}", res.mean);
        assert!(res.map.iter().all(|&e| (e - 0.01).abs() < 1e-7));
    }

    #[test]
    fn l2_averages_channels() {
        let r = HdrImage::new(2, 1);
        let mut t = r.clone();
        t.pixels[0] = Rgb::new(0.3, 0.0, 0.0);
        let res = l2(&r, &t).unwrap();
        assert!((res.map[0] as f64 - 0.03).abs() < 1e-7);
        assert_eq!(res.map[1], 0.0);
        assert!((res.mean - 0.015).abs() < 1e-8);
    }

    #[test]
    fn l2_rejects_bad_input() {
        let r = HdrImage::new(4, 4);
        assert!(matches!(
            l2(&r, &HdrImage::new(4, 3)),
            Err(EvalError::SizeMismatch { .. })
        ));
        let mut t = r.clone();
        t.pixels[5] = Rgb::new(f32::NAN, 0.0, 0.0);
        assert!(matches!(l2(&r, &t), Err(EvalError::NonFinite { x: 1, y: 1, .. })));
    }

    #[test]
    fn stats_and_percentile() {
        let s = stats(&[3.0, 1.0, 2.0, 10.0]);
        assert_eq!((s.count, s.mean, s.median, s.min, s.max), (4, 4.0, 2.5, 1.0, 10.0));
        assert_eq!(stats(&[5.0, 1.0, 3.0]).median, 3.0);
        assert_eq!(stats(&[]), Stats::default());
        let v: Vec<f32> = (1..=100).map(|i| i as f32).collect();
        assert_eq!(percentile(&v, 99.0), Some(99.0));
        assert_eq!(percentile(&v, 100.0), Some(100.0));
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(percentile(&[f32::NAN], 50.0), None);
    }

    #[test]
    fn compare_counts_and_ranks() {
        let ours = [1.0, 2.0, 3.0, 4.0, 5.0];
        let base = [2.0, 2.0, 1.0, 7.0, 4.5];
        let c = compare(&ours, &base, 2);
        assert_eq!((c.frames, c.improved, c.deteriorated, c.unchanged), (5, 2, 2, 1));
        let up: Vec<usize> = c.largest_improvements.iter().map(|f| f.position).collect();
        let down: Vec<usize> = c.largest_deteriorations.iter().map(|f| f.position).collect();
        assert_eq!(up, [3, 0]);
        assert_eq!(down, [2, 4]);
        assert!((c.mean_improvement - 0.3).abs() < 1e-12);
        let none = compare(&[1.0], &[2.0], 3);
        assert!(none.largest_deteriorations.is_empty());
    }
}
