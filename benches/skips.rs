//! What each "skip" of the estimator saves, measured on and off side by side in one run
//! (interleaved repetitions, medians): time of the replay, rays cast, and the error of the
//! estimate against the truth of the sequence (mean Lambertian max-channel albedo error,
//! glossy roughness and specular errors).
//!
//! - diffuse objects: `skip_diffuse_after` 1500 vs 0 (BRDF fits of objects found diffuse
//!   stop);
//! - redundant frames: `redundant` default vs `None` (frames within 5 cm / 3 degrees of the
//!   last full one get 1/16 of the pixels); and their BRDF offers skipped (the default) vs
//!   made;
//! - converged elements: the irradiance refinement's target relative error 5 % vs 0 (rays
//!   keep going to every element);
//! - invalid pixels: flagged pixels cast no ray (the rays saved are counted by the run);
//! - undecoded rows (real-time budget only): the pixels in bands of rows and decode skips
//!   the other blocks, vs the same budget over the whole frame.
//!
//! `cargo bench --bench skips` runs the shipped sample (`full` budget) and, when
//! `cargo bench --bench realtime` has rendered it, the 300-frame 1200x680 sequence
//! (`realtime` budget). `MATFUSION_SKIP_REPS` sets the repetitions (default 3).

use std::path::Path;

use matfusion::io::load_mesh;
use matfusion::pipeline::{Budget, PipelineOptions, RunReport};

mod common;

struct Outcome {
    wall_s: f64,
    rays: u64,
    albedo_err: f64,
    rough_err: f64,
    spec_err: f64,
}

fn main() {
    let reps: usize = std::env::var("MATFUSION_SKIP_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut seqs = vec![(root.join("replay/sample_room"), Budget::Full)];
    let big = root.join("target/bench-data/room_1200x680_300_up8");
    if big.join("READY").exists() {
        seqs.push((big, Budget::Realtime));
    } else {
        println!("(1200x680 sequence not rendered yet: run `cargo bench --bench realtime` first)");
    }
    for (seq, budget) in seqs {
        println!(
            "\n== {} ({budget:?} budget), {reps} repetitions, medians",
            seq.display()
        );
        let base = PipelineOptions::preset(budget);
        let cases: Vec<(&str, PipelineOptions, PipelineOptions)> = vec![
            (
                "diffuse objects",
                base.clone(),
                PipelineOptions {
                    skip_diffuse_after: 0,
                    ..base.clone()
                },
            ),
            (
                "redundant frames",
                base.clone(),
                PipelineOptions {
                    redundant: None,
                    ..base.clone()
                },
            ),
            ("redundant: no offers", base.clone(), {
                let mut o = base.clone();
                if let Some(r) = o.redundant.as_mut() {
                    r.offer_brdf = true;
                }
                o
            }),
            ("converged elements", base.clone(), {
                let mut o = base.clone();
                o.irradiance.target_rel_error = 0.0;
                o
            }),
        ];
        let mut cases = cases;
        if base.budget.bands.is_some() {
            // Undecoded rows: pixels in bands, decode skips the other blocks, vs the same
            // budget spread over the whole frame (every block decoded).
            let mut off = base.clone();
            off.budget.bands = None;
            cases.push(("undecoded rows", base.clone(), off));
        }
        println!(
            "{:<20} {:>9} {:>9} {:>7} {:>9} {:>9} | {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "skip",
            "on s",
            "off s",
            "ratio",
            "on Mrays",
            "off Mrays",
            "alb on",
            "alb off",
            "rgh on",
            "rgh off",
            "spc on",
            "spc off"
        );
        for (name, on, off) in cases {
            let mut a = Vec::new();
            let mut b = Vec::new();
            for _ in 0..reps {
                a.push(run(&seq, on.clone()));
                b.push(run(&seq, off.clone()));
            }
            let (a, b) = (median(a), median(b));
            println!(
                "{name:<20} {:>9.2} {:>9.2} {:>7.2} {:>9.2} {:>9.2} | {:>7.2}% {:>7.2}% {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                a.wall_s,
                b.wall_s,
                b.wall_s / a.wall_s,
                a.rays as f64 * 1e-6,
                b.rays as f64 * 1e-6,
                100.0 * a.albedo_err,
                100.0 * b.albedo_err,
                a.rough_err,
                b.rough_err,
                a.spec_err,
                b.spec_err
            );
        }
        let (r, _) = replay(&seq, base);
        let m = &r.metrics;
        println!(
            "invalid pixels: {} of {} selected pixels flagged (clipped, invalid, not finite): {} centre and up to {} \
             corner rays not cast",
            m.pixels.flagged,
            m.pixels.selected,
            m.pixels.flagged,
            4 * m.pixels.flagged
        );
        println!(
            "redundant frames: {} of {} used; diffuse objects frozen: {:?}",
            m.frames.redundant, m.frames.used, m.diffuse_objects_frozen
        );
    }
}

fn median(mut v: Vec<Outcome>) -> Outcome {
    v.sort_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
    v.swap_remove(v.len() / 2)
}

/// A replay of `seq` (its own mesh) into a temporary folder: its report and its `materials.json`.
fn replay(seq: &Path, opts: PipelineOptions) -> (RunReport, serde_json::Value) {
    let (mesh, _) = load_mesh(&seq.join("mesh.ply")).expect("mesh");
    common::replay(seq, &mesh, opts)
}

fn run(seq: &Path, opts: PipelineOptions) -> Outcome {
    let r = replay(seq, opts);
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(seq.join("truth/materials.json")).expect("truth")).expect("json");
    let est = r.1;
    let r = r.0;
    let (albedo_err, rough_err, spec_err) = common::errors(&est, &truth);
    Outcome {
        wall_s: r.metrics.wall_time_s,
        rays: r.metrics.rays.total,
        albedo_err,
        rough_err,
        spec_err,
    }
}
