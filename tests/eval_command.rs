//! `matfusion eval`: the metrics on small images, and the command end to end on folders of
//! 48x32 EXR frames written to a temporary folder.

use std::path::Path;

use matfusion::app::report::{evaluate, strip_label_height, EvalConfig, Report, PLOT_SIZE, STRIP_GAP};
use matfusion::eval::{hdr_flip, l2, ldr_flip, FlipOptions};
use matfusion::frame::HdrImage;
use matfusion::io::image::{read_exr, write_exr, ExrCompression, ExrPrecision};
use matfusion::rng::Pcg32;
use matfusion::Rgb;

const W: u32 = 48;
const H: u32 = 32;

/// A reference with structure (gradients, a bright square above 1, an edge), frame `k`
/// shifted a little.
fn reference(k: u32) -> HdrImage {
    let mut img = HdrImage::new(W, H);
    for y in 0..H {
        for x in 0..W {
            let u = x as f32 / W as f32;
            let v = y as f32 / H as f32;
            let mut c = Rgb::new(0.05 + 0.6 * u, 0.1 + 0.5 * v, 0.3 + 0.2 * (u - v).abs());
            if (10 + k..18 + k).contains(&x) && (8..16).contains(&y) {
                c = Rgb::new(3.0, 2.5, 2.0);
            }
            if x > 36 {
                c *= 0.3;
            }
            img.pixels[(y * W + x) as usize] = c;
        }
    }
    img
}

/// `img` with multiplicative noise of amplitude `amp`: each channel times `1 + amp (2u - 1)`,
/// `u` uniform from a stream keyed by `seed` (the same pattern for every amplitude).
fn noisy(img: &HdrImage, amp: f32, seed: u64) -> HdrImage {
    let mut out = img.clone();
    let mut rng = Pcg32::keyed(seed, &[17]);
    for p in &mut out.pixels {
        let n = Rgb::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - Rgb::ONE;
        *p *= Rgb::ONE + n * amp;
    }
    out
}

fn write(dir: &Path, index: u32, img: &HdrImage) {
    std::fs::create_dir_all(dir).unwrap();
    write_exr(
        dir.join(format!("frame{index:06}.exr")),
        img,
        ExrPrecision::Float,
        ExrCompression::ZIP16,
    )
    .unwrap();
}

fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (img.width(), img.height())
}

#[test]
fn identical_images_score_zero() {
    let r = reference(0);
    let o = FlipOptions::default();
    assert_eq!(l2(&r, &r).unwrap().mean, 0.0);
    assert_eq!(ldr_flip(&r, &r, &o).unwrap().mean, 0.0);
    assert_eq!(hdr_flip(&r, &r, &o).unwrap().mean, 0.0);
}

#[test]
fn errors_grow_with_noise_amplitude() {
    let r = reference(0);
    let o = FlipOptions::default();
    let scores: Vec<[f64; 3]> = [0.05f32, 0.15, 0.4]
        .iter()
        .map(|&a| {
            let t = noisy(&r, a, 5);
            [
                l2(&r, &t).unwrap().mean,
                ldr_flip(&r, &t, &o).unwrap().mean,
                hdr_flip(&r, &t, &o).unwrap().mean,
            ]
        })
        .collect();
    for m in 0..3 {
        assert!(scores[0][m] > 0.0, "metric {m}: {scores:?}");
        assert!(
            scores[0][m] < scores[1][m] && scores[1][m] < scores[2][m],
            "metric {m}: {scores:?}"
        );
    }
}

#[test]
fn l2_of_a_constant_offset() {
    let r = reference(0);
    let mut t = r.clone();
    for p in &mut t.pixels {
        *p += Rgb::splat(0.1);
    }
    let e = l2(&r, &t).unwrap().mean;
    // 0.1^2, up to the f32 rounding of the offset pixels (values up to 3).
    assert!((e - 0.01).abs() < 1e-7, "{e}");
}

fn config(reference: &Path, tests: &[(&str, &Path)], out: &Path) -> EvalConfig {
    EvalConfig {
        reference: reference.to_path_buf(),
        tests: tests.iter().map(|(n, d)| (n.to_string(), d.to_path_buf())).collect(),
        out: out.to_path_buf(),
        flip: FlipOptions::default(),
        top: 3,
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300)
}

#[test]
fn eval_command_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let (rd, od, bd, out) = (
        tmp.path().join("ref"),
        tmp.path().join("ours"),
        tmp.path().join("base"),
        tmp.path().join("report"),
    );
    // Ours close to the reference except frame 2 (worse than the baseline there); ours
    // lacks frame 4.
    for k in 0..5 {
        let r = reference(k);
        write(&rd, k, &r);
        let ours_amp = if k == 2 { 0.5 } else { 0.03 + 0.01 * k as f32 };
        if k != 4 {
            write(&od, k, &noisy(&r, ours_amp, 100 + k as u64));
        }
        write(&bd, k, &noisy(&r, 0.25, 200 + k as u64));
    }
    std::fs::write(rd.join("notes.txt"), "not a frame").unwrap();
    let cfg = config(&rd, &[("ours", &od), ("diffuse", &bd)], &out);
    let calls = std::sync::atomic::AtomicU64::new(0);
    let report = evaluate(&cfg, &|_, total| {
        assert_eq!(total, 5);
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(calls.into_inner(), 6);

    // report.json holds what evaluate returned.
    let text = std::fs::read_to_string(out.join("report.json")).unwrap();
    let parsed: Report = serde_json::from_str(&text).unwrap();
    assert_eq!(parsed.sets.len(), 2);
    assert_eq!(parsed.reference_frames, 5);
    assert_eq!(report.sets[0].missing, ["frame000004.exr"]);
    assert!(report.sets[1].missing.is_empty());
    assert_eq!(parsed.sets[0].frames.len(), 4);
    assert_eq!(parsed.sets[1].frames.len(), 5);

    // Per-frame values equal direct calls on the files.
    let o = FlipOptions::default();
    for (set, dir) in parsed.sets.iter().zip([&od, &bd]) {
        for row in &set.frames {
            let r = read_exr(rd.join(&row.frame)).unwrap();
            let t = read_exr(dir.join(&row.frame)).unwrap();
            assert_eq!(row.frame, format!("frame{:06}.exr", row.index));
            assert!(close(row.l2, l2(&r, &t).unwrap().mean), "{row:?}");
            assert!(close(row.ldr_flip, ldr_flip(&r, &t, &o).unwrap().mean), "{row:?}");
            let h = hdr_flip(&r, &t, &o).unwrap();
            assert!(close(row.hdr_flip, h.mean), "{row:?}");
            let e = h.exposures.unwrap();
            assert_eq!(
                (row.hdr_exposure.start, row.hdr_exposure.stop, row.hdr_exposure.count),
                (e.start, e.stop, e.count)
            );
            for m in ["l2", "ldr_flip", "hdr_flip"] {
                let p = out.join(&set.maps).join(format!("frame{:06}_{m}.png", row.index));
                assert_eq!(png_size(&p), (W, H), "{}", p.display());
            }
        }
        let mean = set.frames.iter().map(|r| r.hdr_flip).sum::<f64>() / set.frames.len() as f64;
        assert!(close(set.hdr_flip.mean, mean));
    }
    assert!(!out.join("maps/ours/frame000004_l2.png").exists());

    // Improvement counts agree with the rows (over the 4 frames both sets have).
    let c = parsed.comparison.as_ref().unwrap();
    assert_eq!((c.ours.as_str(), c.baseline.as_str(), c.frames), ("ours", "diffuse", 4));
    let rows = |s: usize, i: u32| parsed.sets[s].frames.iter().find(|r| r.index == i).unwrap();
    type Pick = fn(&matfusion::app::report::FrameRow) -> f64;
    let pairs: [(&matfusion::app::report::MetricComparison, Pick); 3] = [
        (&c.l2, |r| r.l2),
        (&c.ldr_flip, |r| r.ldr_flip),
        (&c.hdr_flip, |r| r.hdr_flip),
    ];
    for (m, f) in pairs {
        let imp: Vec<(u32, f64)> = (0..4).map(|i| (i, f(rows(1, i)) - f(rows(0, i)))).collect();
        assert_eq!(m.improved, imp.iter().filter(|x| x.1 > 0.0).count());
        assert_eq!(m.deteriorated, imp.iter().filter(|x| x.1 < 0.0).count());
        assert_eq!(m.improved + m.deteriorated + m.unchanged, 4);
        let best = imp.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        assert_eq!(m.largest_improvements[0].index, best.0);
        assert!(close(m.largest_improvements[0].improvement, best.1));
    }
    // Frame 2 is the designed deterioration.
    assert_eq!((c.l2.improved, c.l2.deteriorated), (3, 1));
    assert_eq!(c.l2.largest_deteriorations[0].index, 2);
    assert_eq!(c.hdr_flip.largest_deteriorations[0].index, 2);

    // Plot and strips.
    assert_eq!(png_size(&out.join(&parsed.plot)), PLOT_SIZE);
    assert_eq!(parsed.strips.len(), 4);
    let strip_size = (5 * W + 4 * STRIP_GAP, strip_label_height(H) + H);
    for s in &parsed.strips {
        assert_eq!(png_size(&out.join(&s.file)), strip_size, "{}", s.file);
    }
    assert!(out.join("strips/hdr_flip_deterioration_frame000002.png").exists());

    let summary = matfusion::app::report::summary(&parsed, &out, 1.0);
    assert!(
        summary.contains("ours lacks 1 frame(s), skipped: frame000004.exr"),
        "{summary}"
    );
    assert!(summary.contains("improves 3/4"), "{summary}");
}

#[test]
fn one_test_set_has_no_comparison() {
    let tmp = tempfile::tempdir().unwrap();
    let (rd, td, out) = (tmp.path().join("r"), tmp.path().join("t"), tmp.path().join("o"));
    write(&rd, 7, &reference(0));
    write(&td, 7, &noisy(&reference(0), 0.1, 1));
    let report = evaluate(&config(&rd, &[("t", &td)], &out), &|_, _| {}).unwrap();
    assert!(report.comparison.is_none() && report.strips.is_empty());
    assert_eq!(report.sets[0].frames[0].index, 7);
    assert_eq!(png_size(&out.join("plots/errors.png")), PLOT_SIZE);
}

#[test]
fn size_mismatch_and_unreadable_files_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let (rd, td, out) = (tmp.path().join("r"), tmp.path().join("t"), tmp.path().join("o"));
    write(&rd, 0, &reference(0));
    write(&rd, 1, &reference(1));
    write(&td, 0, &reference(0));
    let mut small = HdrImage::new(40, H);
    small.pixels.fill(Rgb::splat(0.5));
    write(&td, 1, &small);
    let err = evaluate(&config(&rd, &[("t", &td)], &out), &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains(&td.join("frame000001.exr").display().to_string()), "{err}");
    assert!(err.contains(&rd.join("frame000001.exr").display().to_string()), "{err}");
    assert!(err.contains("40x32") && err.contains("48x32"), "{err}");

    std::fs::write(td.join("frame000001.exr"), b"not an exr").unwrap();
    let err = evaluate(&config(&rd, &[("t", &td)], &out), &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains(&td.join("frame000001.exr").display().to_string()), "{err}");

    let err = evaluate(&config(&tmp.path().join("nope"), &[("t", &td)], &out), &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("nope"), "{err}");
}

#[test]
fn binary_reports_errors_without_panicking() {
    let tmp = tempfile::tempdir().unwrap();
    let (rd, od, bd, out) = (
        tmp.path().join("r"),
        tmp.path().join("seq_a/results"),
        tmp.path().join("seq_b/results"),
        tmp.path().join("o"),
    );
    for k in 0..2 {
        write(&rd, k, &reference(k));
        write(&od, k, &noisy(&reference(k), 0.05, k as u64));
    }
    write(&bd, 0, &noisy(&reference(0), 0.2, 9));
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_matfusion"))
            .args(["eval", "--reference"])
            .arg(&rd)
            .arg("--test")
            .arg(&od)
            .arg("--test")
            .arg(&bd)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let ok = run(&[]);
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(ok.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&ok.stderr));
    // Default names: the parent of a `results` folder.
    assert!(stdout.contains("seq_a vs seq_b over 1 frames"), "{stdout}");
    assert!(
        stdout.contains("seq_b lacks 1 frame(s), skipped: frame000001.exr"),
        "{stdout}"
    );

    let mut bad = HdrImage::new(8, 8);
    bad.pixels.fill(Rgb::splat(0.2));
    write(&bd, 1, &bad);
    let fail = run(&["--name", "ours", "--name", "diffuse"]);
    let stderr = String::from_utf8_lossy(&fail.stderr);
    assert!(!fail.status.success());
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("frame000001.exr") && stderr.contains("8x8"), "{stderr}");
}

#[test]
fn non_finite_pixels_are_masked_and_counted() {
    // A saturated reference pixel (infinity) and a NaN in the test: both pixels are masked
    // (zero in both images), the metrics equal those of the images with those pixels zeroed.
    let tmp = tempfile::tempdir().unwrap();
    let (rd, td, out) = (tmp.path().join("r"), tmp.path().join("t"), tmp.path().join("o"));
    let mut r = reference(0);
    let mut t = noisy(&r, 0.05, 3);
    r.pixels[5] = Rgb::splat(f32::INFINITY);
    t.pixels[9] = Rgb::new(0.2, f32::NAN, 0.2);
    write(&rd, 0, &r);
    write(&td, 0, &t);
    let report = evaluate(&config(&rd, &[("t", &td)], &out), &|_, _| {}).unwrap();
    let row = &report.sets[0].frames[0];
    assert_eq!(row.masked_pixels, 2);
    for i in [5, 9] {
        r.pixels[i] = Rgb::ZERO;
        t.pixels[i] = Rgb::ZERO;
    }
    let want = hdr_flip(&r, &t, &FlipOptions::default()).unwrap().mean;
    assert!(close(row.hdr_flip, want), "{} vs {want}", row.hdr_flip);
    assert!(close(row.l2, l2(&r, &t).unwrap().mean));
}
