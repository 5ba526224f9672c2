//! FLIP on a 1200x680 pair (the frame size of the real-time sequences): LDR-FLIP and
//! HDR-FLIP wall time, median of `MATFUSION_FLIP_REPS` runs (default 5) on all cores.
//!
//! `cargo bench --bench flip`

use std::time::Instant;

use matfusion::eval::{hdr_flip, ldr_flip, FlipOptions};
use matfusion::frame::HdrImage;
use matfusion::Rgb;

fn scene(w: u32, h: u32, hdr: bool, perturb: f32) -> HdrImage {
    let mut img = HdrImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let fx = x as f32 / w as f32;
            let fy = y as f32 / h as f32;
            let hash = ((i as u32).wrapping_mul(2_654_435_761) >> 8) as f32 / (1u32 << 24) as f32;
            let mut c = Rgb::new(
                0.1 + 0.8 * fx,
                0.2 + 0.6 * fy,
                0.5 + 0.4 * ((x / 16 + y / 16) % 2) as f32,
            );
            c += Rgb::splat(perturb * (hash - 0.5));
            if hdr {
                c *= 2.0;
                if (x as i32 - 900).abs() < 6 && (y as i32 - 120).abs() < 6 {
                    c = Rgb::new(800.0, 700.0, 500.0);
                }
            }
            img.pixels[i] = c.max(Rgb::ZERO);
        }
    }
    img
}

fn median_time(reps: usize, mut f: impl FnMut() -> f64) -> (f64, f64) {
    let mut times = Vec::new();
    let mut mean = 0.0;
    for _ in 0..reps {
        let t = Instant::now();
        mean = f();
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], mean)
}

fn main() {
    let reps: usize = std::env::var("MATFUSION_FLIP_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let (w, h) = (1200, 680);
    let o = FlipOptions::default();
    let (lr, lt) = (scene(w, h, false, 0.0), scene(w, h, false, 0.1));
    let (t, m) = median_time(reps, || ldr_flip(&lr, &lt, &o).unwrap().mean);
    println!("LDR-FLIP {w}x{h}: {:.1} ms (mean error {m:.4})", t * 1e3);
    let (hr, ht) = (scene(w, h, true, 0.0), scene(w, h, true, 0.1));
    let mut count = 0;
    let (t, m) = median_time(reps, || {
        let r = hdr_flip(&hr, &ht, &o).unwrap();
        count = r.exposures.unwrap().count;
        r.mean
    });
    println!(
        "HDR-FLIP {w}x{h}: {:.1} ms, {count} exposures, {:.1} ms each (mean error {m:.4})",
        t * 1e3,
        t * 1e3 / count as f64
    );
}
