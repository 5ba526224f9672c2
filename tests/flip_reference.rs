//! FLIP against the reference implementation (`flip-evaluator` 1.7): the committed fixtures
//! in tests/fixtures/flip were written by scripts/flip/gen_fixtures.py from the reference's
//! own output. Plus properties that need no reference.
//!
//! Agreement reached (the table printed by `cargo test --release --test integration
//! flip_reference:: -- --nocapture`): the maps are bit-identical on x86-64 Linux except for the fixture that
//! goes through the sRGB round trip (max 5e-6); means differ by < 4e-7 (the reference sums
//! in f32). The asserted tolerances leave room for another libm's last-bit differences:
//! mean within 1e-5 (the brief asked for 2e-3); per pixel, mean absolute difference
//! < 1e-6, 99th percentile < 1e-5, maximum < 1e-4.

use std::path::{Path, PathBuf};

use matfusion::eval::flip::{automatic_exposure_range, pixels_per_degree};
use matfusion::eval::{hdr_flip, ldr_flip, EvalError, FlipOptions, DEFAULT_PIXELS_PER_DEGREE};
use matfusion::frame::HdrImage;
use matfusion::Rgb;

const MEAN_TOL: f64 = 1e-5;
const PIXEL_MEAN_ABS_TOL: f64 = 1e-6;
const PIXEL_P99_TOL: f32 = 1e-5;
const PIXEL_MAX_TOL: f32 = 1e-4;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/flip")
}

fn read_f32(name: &str) -> Vec<f32> {
    let bytes = std::fs::read(dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(bytes.len() % 4, 0, "{name}");
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn read_image(name: &str, w: u32, h: u32) -> HdrImage {
    let v = read_f32(name);
    assert_eq!(v.len(), (w * h * 3) as usize, "{name}");
    let mut img = HdrImage::new(w, h);
    for (p, c) in img.pixels.iter_mut().zip(v.chunks_exact(3)) {
        *p = Rgb::new(c[0], c[1], c[2]);
    }
    img
}

struct Agreement {
    max: f32,
    mean: f64,
    p99: f32,
}

fn compare_maps(ours: &[f32], theirs: &[f32]) -> Agreement {
    assert_eq!(ours.len(), theirs.len());
    let mut d: Vec<f32> = ours.iter().zip(theirs).map(|(a, b)| (a - b).abs()).collect();
    let mean = d.iter().map(|&x| x as f64).sum::<f64>() / d.len() as f64;
    d.sort_by(f32::total_cmp);
    let p99 = d[((d.len() as f64 * 0.99).ceil() as usize).min(d.len() - 1)];
    Agreement {
        max: *d.last().unwrap(),
        mean,
        p99,
    }
}

#[test]
fn matches_reference_fixtures() {
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir().join("manifest.json")).unwrap()).unwrap();
    let fixtures = manifest["fixtures"].as_array().unwrap();
    assert!(fixtures.len() >= 8);
    let mut failures = Vec::new();
    println!(
        "{:28} {:>10} {:>10} {:>9} {:>9} {:>9} {:>9}  exposures",
        "fixture", "ours", "reference", "|diff|", "px max", "px mean", "px p99"
    );
    for f in fixtures {
        let name = f["name"].as_str().unwrap();
        let mode = f["mode"].as_str().unwrap();
        let w = f["width"].as_u64().unwrap() as u32;
        let h = f["height"].as_u64().unwrap() as u32;
        let reference = read_image(f["reference"].as_str().unwrap(), w, h);
        let test = read_image(f["test"].as_str().unwrap(), w, h);
        let expected_map = read_f32(f["map"].as_str().unwrap());
        let expected_mean = f["mean"].as_f64().unwrap();
        let ppd = f["ppd"].as_f64().unwrap();
        let params = &f["parameters_in"];
        let mut options = FlipOptions {
            pixels_per_degree: ppd,
            ..FlipOptions::default()
        };
        if params.get("ppd").is_none() {
            assert_eq!(ppd, DEFAULT_PIXELS_PER_DEGREE, "{name}: the reference's default ppd");
            options.pixels_per_degree = DEFAULT_PIXELS_PER_DEGREE;
        }
        if let (Some(a), Some(b)) = (params.get("startExposure"), params.get("stopExposure")) {
            options.hdr_exposure = Some((a.as_f64().unwrap() as f32, b.as_f64().unwrap() as f32));
        }
        if let Some(n) = params.get("numExposures") {
            options.hdr_num_exposures = Some(n.as_u64().unwrap() as usize);
        }
        let result = match mode {
            "LDR" => ldr_flip(&reference, &test, &options).unwrap(),
            "HDR" => hdr_flip(&reference, &test, &options).unwrap(),
            other => panic!("{name}: mode {other}"),
        };
        let exposures = if mode == "HDR" {
            let e = result.exposures.expect("HDR reports its exposures");
            let (start, stop) = (
                f["start_exposure"].as_f64().unwrap(),
                f["stop_exposure"].as_f64().unwrap(),
            );
            let count = f["num_exposures"].as_u64().unwrap() as usize;
            if (e.start as f64 - start).abs() > 1e-5 || (e.stop as f64 - stop).abs() > 1e-5 || e.count != count {
                failures.push(format!("{name}: exposures {e:?}, reference {start}..{stop} x{count}"));
            }
            format!("{:.3}..{:.3} x{}", e.start, e.stop, e.count)
        } else {
            assert!(result.exposures.is_none());
            String::new()
        };
        let a = compare_maps(&result.map, &expected_map);
        let dmean = (result.mean - expected_mean).abs();
        println!(
            "{name:28} {:>10.6} {:>10.6} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e}  {exposures}",
            result.mean, expected_mean, dmean, a.max, a.mean, a.p99
        );
        if dmean > MEAN_TOL {
            failures.push(format!("{name}: mean {} vs reference {expected_mean}", result.mean));
        }
        if a.mean > PIXEL_MEAN_ABS_TOL || a.p99 > PIXEL_P99_TOL || a.max > PIXEL_MAX_TOL {
            failures.push(format!(
                "{name}: per-pixel |diff| max {:.3e} mean {:.3e} p99 {:.3e}",
                a.max, a.mean, a.p99
            ));
        }
        if name == "ldr_identical" {
            assert!(expected_map.iter().all(|&v| v == 0.0) && result.map.iter().all(|&v| v == 0.0));
        }
    }
    assert!(
        failures.is_empty(),
        "disagreements with the reference:\n{}",
        failures.join("\n")
    );
}

fn gradient(w: u32, h: u32) -> HdrImage {
    let mut img = HdrImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            img.pixels[i] = Rgb::new(
                0.1 + 0.8 * x as f32 / w as f32,
                0.2 + 0.5 * y as f32 / h as f32,
                0.5 + 0.4 * ((x + 2 * y) % 7) as f32 / 7.0,
            );
        }
    }
    img
}

/// Deterministic zero-mean noise in [-1, 1] (an integer hash).
fn noise(i: usize, c: usize) -> f32 {
    let mut z = (i as u64 * 3 + c as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z ^= z >> 31;
    z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^= z >> 29;
    (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

fn with_noise(img: &HdrImage, amplitude: f32) -> HdrImage {
    let mut out = img.clone();
    for (i, p) in out.pixels.iter_mut().enumerate() {
        *p = (*p + Rgb::new(noise(i, 0), noise(i, 1), noise(i, 2)) * amplitude).clamp(Rgb::ZERO, Rgb::ONE);
    }
    out
}

#[test]
fn identical_images_give_an_exactly_zero_map() {
    let img = gradient(40, 30);
    let o = FlipOptions::default();
    let ldr = ldr_flip(&img, &img, &o).unwrap();
    assert!(ldr.map.iter().all(|&v| v == 0.0));
    assert_eq!(ldr.mean, 0.0);
    let mut hdr_img = img.clone();
    hdr_img.pixels[7] = Rgb::splat(300.0);
    let hdr = hdr_flip(&hdr_img, &hdr_img, &o).unwrap();
    assert!(hdr.map.iter().all(|&v| v == 0.0));
    assert!(hdr.exposures.unwrap().count >= 2);
}

#[test]
fn error_grows_with_noise_amplitude() {
    let img = gradient(48, 32);
    let o = FlipOptions::default();
    let means: Vec<f64> = [0.0, 0.01, 0.03, 0.1, 0.3]
        .iter()
        .map(|&a| ldr_flip(&img, &with_noise(&img, a), &o).unwrap().mean)
        .collect();
    assert_eq!(means[0], 0.0);
    for w in means.windows(2) {
        assert!(w[1] > w[0], "LDR means not increasing: {means:?}");
    }
    let hdr_means: Vec<f64> = [0.01, 0.05, 0.2]
        .iter()
        .map(|&a| {
            let r = HdrImage {
                pixels: img.pixels.iter().map(|p| *p * 4.0).collect(),
                ..img.clone()
            };
            let t = HdrImage {
                pixels: with_noise(&img, a).pixels.iter().map(|p| *p * 4.0).collect(),
                ..img.clone()
            };
            hdr_flip(&r, &t, &o).unwrap().mean
        })
        .collect();
    for w in hdr_means.windows(2) {
        assert!(w[1] > w[0], "HDR means not increasing: {hdr_means:?}");
    }
}

#[test]
fn size_mismatch_is_an_error() {
    let a = gradient(10, 8);
    let b = gradient(8, 10);
    let o = FlipOptions::default();
    assert_eq!(
        ldr_flip(&a, &b, &o),
        Err(EvalError::SizeMismatch {
            reference: (10, 8),
            test: (8, 10)
        })
    );
    assert!(matches!(hdr_flip(&a, &b, &o), Err(EvalError::SizeMismatch { .. })));
    let mut short = gradient(10, 8);
    short.pixels.pop();
    assert!(matches!(
        ldr_flip(&a, &short, &o),
        Err(EvalError::PixelCount { image: "test", .. })
    ));
    let empty = HdrImage::new(0, 5);
    assert!(matches!(ldr_flip(&empty, &empty, &o), Err(EvalError::Empty { .. })));
}

#[test]
fn non_finite_input_is_rejected_with_its_pixel() {
    let a = gradient(12, 9);
    let o = FlipOptions::default();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut b = a.clone();
        b.pixels[2 * 12 + 5].y = bad;
        assert_eq!(
            ldr_flip(&a, &b, &o),
            Err(EvalError::NonFinite {
                image: "test",
                x: 5,
                y: 2
            })
        );
        assert_eq!(
            hdr_flip(&b, &a, &o),
            Err(EvalError::NonFinite {
                image: "reference",
                x: 5,
                y: 2
            })
        );
    }
}

#[test]
fn degenerate_options_and_black_hdr_reference_are_errors() {
    let a = gradient(12, 9);
    let bad_ppd = FlipOptions {
        pixels_per_degree: 0.0,
        ..FlipOptions::default()
    };
    assert!(matches!(ldr_flip(&a, &a, &bad_ppd), Err(EvalError::InvalidOption(_))));
    let reversed = FlipOptions {
        hdr_exposure: Some((2.0, -1.0)),
        ..FlipOptions::default()
    };
    assert!(matches!(hdr_flip(&a, &a, &reversed), Err(EvalError::InvalidOption(_))));
    let black = HdrImage::new(12, 9);
    assert!(matches!(
        hdr_flip(&black, &a, &FlipOptions::default()),
        Err(EvalError::NoExposureRange { .. })
    ));
    // With an explicit range a black reference is fine.
    let fixed = FlipOptions {
        hdr_exposure: Some((-1.0, 1.0)),
        hdr_num_exposures: Some(3),
        ..FlipOptions::default()
    };
    let r = hdr_flip(&black, &a, &fixed).unwrap();
    assert!(r.mean > 0.0 && r.map.iter().all(|v| (0.0..=1.0).contains(v)));
    assert_eq!(r.exposures.unwrap().count, 3);
}

#[test]
fn exposure_range_uses_the_upper_median() {
    // Luminances 1, 2, 3, 4 (grey pixels): the reference takes the element of rank n/2 = 2,
    // i.e. 3, and the maximum 4.
    let px: Vec<Rgb> = [4.0f32, 1.0, 3.0, 2.0].iter().map(|&v| Rgb::splat(v)).collect();
    let (start, stop) = automatic_exposure_range(&px, Default::default()).unwrap();
    let x_max = 2f32.powf(start) * 4.0;
    assert!((2f32.powf(stop) * 3.0 - x_max).abs() < 1e-4 * x_max, "{start} {stop}");
    assert!((pixels_per_degree(0.7, 3840.0, 0.7) - 67.0206).abs() < 1e-3);
}
