//! Numerical stress of the radiance input: what the readers flag and the estimator drops
//! (`io::image`, `estimate::observe`), and the range of values the estimate must survive.
//!
//! Why: a pixel is an observation of radiance only when its value is one. EXR input can hold
//! NaN, infinities, negative values (denoisers, subtraction) and saturated halves (65504, or
//! +inf once a value overflowed the half range); the readers flag them and `observe` drops
//! them, counted in `metrics.pixels.flagged`. A dropped pixel must leave no trace: the
//! estimate with bad pixels must equal, bit for bit, the estimate of the same frames with
//! those pixels removed (flagged invalid, their values untouched). Beyond the bad values,
//! the estimate must stay finite and in range over eleven decades of radiance in one frame
//! (a lamp at 1e5 beside a shadow at 1e-6) and on fully black or fully saturated frames.
//!
//! Cases:
//! - **bad EXR pixels** written with `write_exr` (half: 1e5 overflowing to +inf, 65504,
//!   +inf, -inf, NaN, negative in one channel) and read through `open_sequence` of a copy of
//!   the sample's layout: flagged count exact, estimate identical to the clean frames with
//!   those pixels flagged;
//! - **bad values without flags** in frames built in memory (the reader not the point):
//!   counted as non-finite, same identity;
//! - **the range ends**: the whole sequence scaled by `2^17` (lamp above 1e5) and by
//!   `2^-24` (everything below 1e-7): a power of two is exact in floating point, so albedos
//!   must be those of the clean run bit for bit and emissions scale exactly;
//! - **a lamp beside a shadow** in one frame: the emitters' pixels near 2e5, an object's
//!   near 1e-6;
//! - **black and saturated frames** among clean ones: black frames are zero radiance (valid,
//!   they darken the estimate but keep it bounded); fully saturated (clipped) frames are all
//!   flagged and leave the estimate of the other frames unchanged.

use crate::stress_support;

use std::path::Path;

use glam::Vec3;
use matfusion::camera::Camera;
use matfusion::frame::{pixel_flags, Frame};
use matfusion::io::image::{write_exr, ExrCompression, ExrPrecision};
use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::RunReport;
use matfusion::raycast::RayCaster;
use matfusion::Rgb;
use stress_support::*;

/// Frames of the cases below (few: each replay of 4 frames takes a few seconds).
const N: usize = 4;

/// Pixels flagged by the sample's own reader in `frames` (expected 0: the sample is clean).
fn flagged_in(frames: &[Frame]) -> u64 {
    frames
        .iter()
        .map(|f| f.image.flags.iter().filter(|&&x| x != 0).count() as u64)
        .sum()
}

/// The bad pixels of frame `k`: a deterministic scatter over the whole frame (every 53rd
/// pixel, offset by the frame) and one full row, each with the value kind `i % 7`.
fn bad_pixels(f: &Frame, k: usize) -> Vec<usize> {
    let w = f.image.width as usize;
    let n = f.image.pixels.len();
    let row = 20 + 7 * k;
    (0..n)
        .filter(|i| (i + 11 * k).is_multiple_of(53) || i / w == row)
        .collect()
}

/// The bad value of kind `i % 7` replacing `p`.
fn bad_value(p: Rgb, i: usize) -> Rgb {
    match i % 7 {
        0 => Rgb::new(1e5, p.y, p.z), // overflows half: +inf
        1 => Rgb::splat(65504.0),     // the largest half: saturated
        2 => Rgb::new(p.x, f32::INFINITY, p.z),
        3 => Rgb::new(p.x, p.y, f32::NEG_INFINITY),
        4 => Rgb::new(f32::NAN, p.y, p.z),
        5 => Rgb::new(p.x, -0.25, p.z),
        _ => Rgb::new(-1e-3, -1e-3, -1e-3),
    }
}

/// The clean frames with the pixels of `bad` flagged invalid, their values untouched: the
/// plan with those pixels removed.
fn removed(frames: &[Frame], bad: &[Vec<usize>]) -> Vec<Frame> {
    frames
        .iter()
        .zip(bad)
        .map(|(f, b)| {
            let mut f = f.clone();
            if f.image.flags.is_empty() {
                f.image.flags = vec![0; f.image.pixels.len()];
            }
            for &i in b {
                f.image.flags[i] |= pixel_flags::INVALID;
            }
            f
        })
        .collect()
}

/// A copy of the sample's layout (`cam_params.json`, the first `frames.len()` poses, the
/// depth maps) with `frames`' images written as half PIZ EXR, as the sample's are.
fn write_layout(dir: &Path, frames: &[Frame]) {
    let src = sample();
    std::fs::create_dir_all(dir.join("results")).unwrap();
    std::fs::copy(src.join("cam_params.json"), dir.join("cam_params.json")).unwrap();
    let traj = std::fs::read_to_string(src.join("traj.txt")).unwrap();
    let lines: Vec<&str> = traj.lines().take(frames.len()).collect();
    std::fs::write(dir.join("traj.txt"), lines.join("\n") + "\n").unwrap();
    for (k, f) in frames.iter().enumerate() {
        let d = format!("results/depth{k:06}.png");
        if src.join(&d).is_file() {
            std::fs::copy(src.join(&d), dir.join(&d)).unwrap();
        }
        write_exr(
            dir.join(format!("results/frame{k:06}.exr")),
            &f.image,
            ExrPrecision::Half,
            ExrCompression::PIZ,
        )
        .unwrap();
    }
}

/// The two runs give the same estimate, bit for bit.
fn assert_same_estimate(a: &RunReport, b: &RunReport, what: &str) {
    assert_eq!(a.snapshot.objects, b.snapshot.objects, "{what}: objects differ");
    assert_eq!(
        a.snapshot.vertex_albedo, b.snapshot.vertex_albedo,
        "{what}: vertex albedo differs"
    );
}

/// Bad EXR pixels of every kind, written as half floats and read through the sequence
/// reader: each is flagged (the 65504 ones clipped, the others invalid), counted exactly
/// once in `metrics.pixels.flagged`, and not used: the estimate is bit-identical to the one
/// of the clean frames with the same pixels removed.
#[test]
fn bad_exr_pixels_are_counted_and_not_used() {
    let clean = sample_frames(N);
    assert_eq!(flagged_in(&clean), 0, "the sample has no flagged pixel");
    let bad: Vec<Vec<usize>> = clean.iter().enumerate().map(|(k, f)| bad_pixels(f, k)).collect();
    let expected: u64 = bad.iter().map(|b| b.len() as u64).sum();
    let written: Vec<Frame> = clean
        .iter()
        .zip(&bad)
        .map(|(f, b)| {
            let mut f = f.clone();
            for (j, &i) in b.iter().enumerate() {
                f.image.pixels[i] = bad_value(f.image.pixels[i], j);
            }
            f
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    write_layout(dir.path(), &written);
    // The reader flags exactly the written pixels, each with the flag its kind calls for.
    let seq = open_sequence(dir.path()).unwrap();
    for (k, b) in bad.iter().enumerate() {
        let f = seq.read_frame(k).unwrap();
        let img = &f.image;
        let flagged: Vec<usize> = (0..img.pixels.len()).filter(|&i| img.flags[i] != 0).collect();
        assert_eq!(&flagged, b, "frame {k}: flagged pixels");
        for (j, &i) in b.iter().enumerate() {
            let want = match j % 7 {
                0 | 2 => pixel_flags::CLIPPED | pixel_flags::INVALID,
                1 => pixel_flags::CLIPPED,
                _ => pixel_flags::INVALID,
            };
            assert_eq!(img.flags[i], want, "frame {k} pixel {i} kind {}", j % 7);
        }
        // The other pixels read back bit for bit (the sample is half already).
        for i in (0..img.pixels.len()).filter(|i| b.binary_search(i).is_err()) {
            assert_eq!(img.pixels[i], clean[k].image.pixels[i], "frame {k} pixel {i}");
        }
    }
    let (with_bad, _d1) = run_boxed(seq, sample_mesh(), small());
    let (without, _d2) = run(MemSequence::plain(removed(&clean, &bad)), sample_mesh(), small());
    eprintln!(
        "bad EXR pixels: {expected} written, flagged {} (removed run {}), observed {} vs {}",
        with_bad.metrics.pixels.flagged,
        without.metrics.pixels.flagged,
        with_bad.metrics.pixels.observed,
        without.metrics.pixels.observed
    );
    assert_eq!(with_bad.metrics.pixels.flagged, expected);
    assert_eq!(without.metrics.pixels.flagged, expected);
    // Saturated halves are clipped pixels (kept as lower bounds, too few anywhere to make an
    // emitter or censor an element); the removed run flags them invalid instead.
    let clipped = with_bad.metrics.pixels.clipped;
    println!("clipped {clipped}");
    assert!(clipped > 0 && without.metrics.pixels.clipped == 0);
    assert_eq!(
        matfusion::pipeline::PixelMetrics {
            clipped: 0,
            ..with_bad.metrics.pixels.clone()
        },
        without.metrics.pixels
    );
    assert_bounded(&with_bad.snapshot);
    assert_same_estimate(&with_bad, &without, "bad EXR pixels");
}

/// NaN, infinite and negative values in frames built in memory, without reader flags:
/// `observe` drops them itself (counted as non-finite, in `flagged`), with the same identity.
#[test]
fn unflagged_bad_values_are_counted_and_not_used() {
    let clean = sample_frames(N);
    let bad: Vec<Vec<usize>> = clean.iter().enumerate().map(|(k, f)| bad_pixels(f, k)).collect();
    let expected: u64 = bad.iter().map(|b| b.len() as u64).sum();
    let values = [
        Rgb::new(f32::NAN, 0.0, 0.0),
        Rgb::splat(f32::NAN),
        Rgb::new(0.5, f32::INFINITY, 0.5),
        Rgb::new(0.5, 0.5, f32::NEG_INFINITY),
        Rgb::new(-1e-30, 0.5, 0.5),
        Rgb::splat(-1e30),
        Rgb::new(f32::MAX, f32::NAN, -1.0),
    ];
    let frames: Vec<Frame> = clean
        .iter()
        .zip(&bad)
        .map(|(f, b)| {
            let mut f = f.clone();
            for (j, &i) in b.iter().enumerate() {
                f.image.pixels[i] = values[j % values.len()];
            }
            f
        })
        .collect();
    let (with_bad, _d1) = run(MemSequence::plain(frames), sample_mesh(), small());
    let (without, _d2) = run(MemSequence::plain(removed(&clean, &bad)), sample_mesh(), small());
    assert_eq!(with_bad.metrics.pixels.flagged, expected);
    assert_eq!(with_bad.metrics.pixels, without.metrics.pixels);
    assert_bounded(&with_bad.snapshot);
    assert_same_estimate(&with_bad, &without, "unflagged bad values");
}

/// The brightest and the darkest non-zero radiance of `frames`.
fn range(frames: &[Frame]) -> (f32, f32) {
    let mut lo = f32::INFINITY;
    let mut hi = 0.0f32;
    for f in frames {
        for p in &f.image.pixels {
            for c in p.to_array() {
                if c > 0.0 {
                    lo = lo.min(c);
                }
                hi = hi.max(c);
            }
        }
    }
    (lo, hi)
}

/// The whole sequence scaled by `2^17` (the first frames' radiance 7e2 .. 1.5e5) and by
/// `2^-24` (3e-10 .. 7e-8): albedos, confidences and vertex albedo bit-identical to the clean
/// run's, emissions scaled by the same power of two exactly (no absolute threshold anywhere
/// the scale reaches).
#[test]
fn radiance_at_the_ends_of_the_range() {
    let base = sample_frames(N);
    let (lo, hi) = range(&base);
    eprintln!("sample radiance: {lo:e} .. {hi:e}");
    let (clean, _d0) = run(MemSequence::plain(base.clone()), sample_mesh(), small());
    for e in [17, -24] {
        let k = 2f32.powi(e);
        eprintln!("scale 2^{e}: radiance {:e} .. {:e}", lo * k, hi * k);
        let plan = (0..N).map(|i| (i, k)).collect();
        let (r, _d) = run(MemSequence::new(base.clone(), plan, Vec3::ZERO), sample_mesh(), small());
        assert_bounded(&r.snapshot);
        assert_eq!(r.metrics.pixels, clean.metrics.pixels, "2^{e}");
        let (d, id) = max_albedo_rel_diff(&r.snapshot, &clean.snapshot);
        eprintln!("scale 2^{e}: largest albedo change {d:e} (object {id})");
        for (x, y) in r.snapshot.objects.iter().zip(&clean.snapshot.objects) {
            assert_eq!(x.emitter, y.emitter, "2^{e}: object {}", x.id);
            assert_eq!(x.albedo, y.albedo, "2^{e}: object {} albedo", x.id);
            assert_eq!(
                x.uncertainty.albedo_confidence, y.uncertainty.albedo_confidence,
                "2^{e}: object {}",
                x.id
            );
            if let (Some(a), Some(b)) = (x.emission, y.emission) {
                assert_eq!(a, b.map(|v| v * k), "2^{e}: object {} emission", x.id);
            }
        }
        assert_eq!(r.snapshot.vertex_albedo, clean.snapshot.vertex_albedo, "2^{e}");
    }
}

/// The object each pixel's centre ray hits (`u32::MAX`: none), as `observe` assigns it.
fn pixel_objects(f: &Frame, caster: &RayCaster) -> Vec<u32> {
    let cam = Camera {
        pose: f.pose,
        intrinsics: f.intrinsics,
    };
    let w = f.image.width;
    (0..f.image.pixels.len() as u32)
        .map(|i| {
            let (o, d) = cam.ray((i % w) as f32, (i / w) as f32);
            caster
                .closest_hit(o, d, 0.0, f32::INFINITY)
                .map_or(u32::MAX, |h| h.object)
        })
        .collect()
}

/// Eleven decades and more in one frame: in frames that see the sample's emitters (the
/// ceiling light 7 and the window 8), the emitters' pixels times `2^up` (their brightest above
/// 1e5) beside the cabinet's (9) times `2^-18` (its darkest pixel near 1e-8, its mean near
/// 1e-6). The data are not a consistent scene (the lamp lights nothing brighter), so the
/// estimate is bounded, not compared: finite and in range; the same objects emitters, their
/// emission scaled by `2^up` (within 1e-5 relative); the cabinet's albedo at most `2^-18`
/// times the clean one (plus 10 %: its irradiance only grows); every other albedo at most
/// 10 % above the clean one (irradiance grows, radiance does not); the pixel outcomes those
/// of the clean run. Without mixed pixels: the scaling goes by the object at a pixel's
/// centre, so a pixel straddling the lamp and the ceiling is no longer a mixture of the two
/// (unmixing it would move the lamp's emission by a few tenths of a per cent).
#[test]
fn lamp_beside_a_shadow_in_one_frame() {
    let small = || {
        let mut o = small();
        o.budget.mixed_pixels = false;
        o
    };
    let mesh = sample_mesh();
    let caster = RayCaster::new(&mesh);
    const LIGHTS: [u32; 2] = [7, 8];
    const DARK: u32 = 9; // the cabinet
                         // The first N frames that see a light and the cabinet.
    let seq = open_sequence(sample()).unwrap();
    let mut base = Vec::new();
    let mut ids = Vec::new();
    for i in 0..seq.len() {
        let f = seq.read_frame(i).unwrap();
        let o = pixel_objects(&f, &caster);
        if o.iter().any(|id| LIGHTS.contains(id)) && o.contains(&DARK) {
            base.push(f);
            ids.push(o);
        }
        if base.len() == N {
            break;
        }
    }
    assert_eq!(
        base.len(),
        N,
        "the sample has {N} frames seeing a light and the cabinet"
    );
    let brightest = base
        .iter()
        .zip(&ids)
        .flat_map(|(f, o)| f.image.pixels.iter().zip(o).filter(|(_, id)| LIGHTS.contains(id)))
        .map(|(p, _)| p.max_element())
        .fold(0.0f32, f32::max);
    let e = (1.5e5 / brightest).log2().ceil() as i32;
    let (up, down) = (2f32.powi(e), 2f32.powi(-18));
    let (clean, _d0) = run(MemSequence::plain(base.clone()), sample_mesh(), small());
    for id in LIGHTS {
        assert!(object(&clean.snapshot, id).emitter, "clean run: object {id} an emitter");
    }
    let frames: Vec<Frame> = base
        .iter()
        .zip(ids)
        .map(|(f, ids)| {
            let mut f = f.clone();
            for (p, id) in f.image.pixels.iter_mut().zip(ids) {
                if LIGHTS.contains(&id) {
                    *p *= up;
                } else if id == DARK {
                    *p *= down;
                }
            }
            f
        })
        .collect();
    let (lo, hi) = range(&frames);
    eprintln!("lamp beside a shadow: emitters times 2^{e}, radiance {lo:e} .. {hi:e}");
    assert!(lo < 1e-6 && hi > 1e5, "{lo:e} .. {hi:e}");
    let (r, _d) = run(MemSequence::plain(frames), sample_mesh(), small());
    assert_bounded(&r.snapshot);
    assert_eq!(r.metrics.pixels, clean.metrics.pixels);
    for (x, y) in r.snapshot.objects.iter().zip(&clean.snapshot.objects) {
        eprintln!(
            "object {}: albedo {:?} (clean {:?}) emission {:?} (clean {:?}) conf {}",
            x.id, x.albedo, y.albedo, x.emission, y.emission, x.uncertainty.albedo_confidence
        );
        assert_eq!(x.emitter, y.emitter, "object {}", x.id);
        if let (Some(a), Some(b)) = (x.emission, y.emission) {
            let k = if LIGHTS.contains(&x.id) { up } else { 1.0 };
            for c in 0..3 {
                let want = b[c] * k;
                assert!((a[c] - want).abs() <= 1e-5 * want, "object {}: {a:?} vs {b:?}", x.id);
            }
        }
        if let (Some(a), Some(b)) = (x.albedo, y.albedo) {
            let k = if x.id == DARK { down } else { 1.0 };
            for c in 0..3 {
                assert!(a[c] <= 1.1 * k * b[c] + 1e-7, "object {}: {a:?} vs clean {b:?}", x.id);
            }
        }
    }
}

/// Fully black frames (zero radiance: valid observations, no pixel flagged) and fully
/// saturated ones (every channel at the largest half, written to EXR and read back: every
/// pixel flagged clipped) among clean frames, read through `open_sequence`. Flagged count:
/// exactly the saturated frames' pixels; the estimate bit-identical to the one of the same
/// frames in memory with the saturated frames' pixels removed (flagged, values untouched)
/// and the black frames kept black; bounded. Then a sequence of saturated frames only:
/// nothing observed, nothing an emitter, every confidence and observed fraction 0.
#[test]
fn black_and_saturated_frames() {
    let clean = sample_frames(N + 2);
    let px = clean[0].image.pixels.len();
    // Frames 1 and 4 black, 2 and 5 saturated.
    let black = [1usize, 4];
    let sat = [2usize, 5];
    let written: Vec<Frame> = clean
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let mut f = f.clone();
            if black.contains(&k) {
                f.image.pixels.fill(Rgb::ZERO);
            } else if sat.contains(&k) {
                f.image.pixels.fill(Rgb::splat(65504.0));
            }
            f
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    write_layout(dir.path(), &written);
    let (r, _d1) = run_boxed(open_sequence(dir.path()).unwrap(), sample_mesh(), small());
    let bad: Vec<Vec<usize>> = (0..N + 2)
        .map(|k| {
            if sat.contains(&k) {
                (0..px).collect()
            } else {
                Vec::new()
            }
        })
        .collect();
    let mut mem = removed(&clean, &bad);
    for &k in &black {
        mem[k].image.pixels.fill(Rgb::ZERO);
    }
    let (m, _d2) = run(MemSequence::plain(mem), sample_mesh(), small());
    eprintln!("black and saturated: pixels {:?}", r.metrics.pixels);
    assert_eq!(r.metrics.frames.used, (N + 2) as u64);
    assert_eq!(r.metrics.pixels.flagged, (sat.len() * px) as u64);
    // The saturated frames' pixels are clipped (overexposed frames: not kept as bounds).
    assert_eq!(r.metrics.pixels.clipped, (sat.len() * px) as u64);
    assert_eq!(
        matfusion::pipeline::PixelMetrics {
            clipped: 0,
            ..r.metrics.pixels.clone()
        },
        m.metrics.pixels
    );
    assert_bounded(&r.snapshot);
    assert_same_estimate(&r, &m, "black and saturated frames");

    // Saturated frames only.
    let all: Vec<Frame> = clean[..3]
        .iter()
        .map(|f| {
            let mut f = f.clone();
            f.image.pixels.fill(Rgb::splat(65504.0));
            f
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    write_layout(dir.path(), &all);
    let (s, _d3) = run_boxed(open_sequence(dir.path()).unwrap(), sample_mesh(), small());
    assert_eq!(s.metrics.pixels.flagged, (3 * px) as u64);
    assert_eq!(s.metrics.pixels.observed, 0);
    assert_bounded(&s.snapshot);
    for o in &s.snapshot.objects {
        assert!(!o.emitter, "object {}", o.id);
        assert_eq!(o.observations, 0, "object {}", o.id);
        assert_eq!(o.uncertainty.albedo_confidence, 0.0, "object {}", o.id);
        assert_eq!(o.uncertainty.observed_fraction, 0.0, "object {}", o.id);
    }
}
