//! The budget sweep of `matfusion bench sweep` as a cargo bench: the shipped sample (and
//! any further ground-truth sequences in `MATFUSION_SWEEP_SEQS`, colon-separated), each
//! setting's errors and costs printed and written to `target/bench-sweep/` (`sweep.csv`,
//! `sweep.png`), then where the default sits on each Pareto front.
//!
//! `cargo bench --bench sweep` (env: `MATFUSION_SWEEP_SEEDS`, default 2;
//! `MATFUSION_SWEEP_KNOBS`, comma-separated subset of all, pixels, element_samples,
//! observation_samples, refinement, brdf_rays).

use std::path::{Path, PathBuf};

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut sequences = vec![root.join("replay/sample_room")];
    if let Ok(more) = std::env::var("MATFUSION_SWEEP_SEQS") {
        sequences.extend(more.split(':').filter(|s| !s.is_empty()).map(PathBuf::from));
    }
    let seeds = std::env::var("MATFUSION_SWEEP_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    // An unknown knob is an error (the bench stops and names it), not silently ignored.
    let knobs: Vec<matfusion::app::bench::Knob> = std::env::var("MATFUSION_SWEEP_KNOBS")
        .map(|s| {
            s.split(',')
                .filter(|k| !k.is_empty())
                .map(|k| k.parse().unwrap_or_else(|e| panic!("MATFUSION_SWEEP_KNOBS: {e}")))
                .collect()
        })
        .unwrap_or_default();
    let o = matfusion::app::bench::SweepOptions {
        sequences,
        out: root.join("target/bench-sweep"),
        seeds,
        spp: 32,
        max_depth: matfusion::render::DEFAULT_MAX_DEPTH,
        threads: None,
        knobs,
    };
    let rows = matfusion::app::bench::sweep(&o, &mut |done, total, r| {
        println!(
            "[{done}/{total}] {} {:<24} seed {} wall {:.2} s frame p99 {:.2} ms albedo {:.4} rough {:.4} spec {:.4} HDR-FLIP {:.4}",
            r.sequence, r.setting, r.seed, r.wall_s, r.frame_ms_p99, r.albedo_rel, r.roughness, r.specular, r.hdr_flip
        );
    })
    .expect("sweep");
    for (panel, on, knee, returns) in matfusion::app::bench::default_position(&rows) {
        println!(
            "{panel}: default {} the front; knee {knee} (chord), {returns} (returns)",
            if on { "on" } else { "OFF" }
        );
    }
    println!("wrote {}", o.out.display());
}
