//! 8-bit captures at Replica scale: the 1200x680 walk of `cargo bench --bench realtime`
//! written as NICE-SLAM's JPEG layout (`matfusion ldr`: 3 % of the pixels clipped, sRGB,
//! quality 92), then
//! 1. the decode of its JPEG frames, side by side in one run (interleaved, medians per
//!    frame): the image crate's bare decode to 8-bit RGB, matfusion's reader (the same
//!    decode, linearised through the response table, clipped pixels flagged), and the
//!    reader linearising only the rows of the real-time pixel plan (what replay does);
//! 2. a real-time replay (`--realtime`, 30 fps) of a 2000-frame sequence made of those
//!    frames (the walk cycled, as NICE-SLAM's Replica scenes have 2000 frames): frames
//!    dropped, latency p50/p99.
//!
//! `cargo bench --bench ldr` (after `MATFUSION_RT_FRAMES=150 MATFUSION_RT_DECODE_ONLY=1
//! cargo bench --bench realtime` has rendered the walk). `MATFUSION_LDR_FRAMES` sets the
//! length of the real-time replay (default 2000), `MATFUSION_LDR_REPS` the decode
//! repetitions (default 3).

use std::path::Path;
use std::time::Instant;

use matfusion::app::ldr::{convert_to_ldr, LdrOptions};
use matfusion::io::load_mesh;
use matfusion::pipeline::{Budget, Pipeline, PipelineOptions};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let hdr = root.join("target/bench-data/room_1200x680_150_up8");
    if !hdr.join("READY").exists() {
        println!(
            "(the 1200x680 walk is not rendered: run `MATFUSION_RT_FRAMES=150 MATFUSION_RT_DECODE_ONLY=1 cargo bench \
             --bench realtime` first)"
        );
        return;
    }
    let top = root.join("target/bench-data/room_1200x680_jpg");
    let seq = top.join("room0");
    if !seq.join("traj.txt").exists() {
        let r = convert_to_ldr(
            &hdr,
            &top,
            &LdrOptions {
                nice_slam: Some("room0".into()),
                ..LdrOptions::default()
            },
        )
        .expect("convert");
        println!(
            "wrote {} JPEG frames, exposure {:.3}, {:.2} % clipped",
            r.frames,
            r.exposure,
            100.0 * r.clipped_share
        );
    }
    let mut jpgs: Vec<_> = std::fs::read_dir(seq.join("results"))
        .expect("results")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    jpgs.sort();

    // 1. Decode, interleaved.
    let reps = env("MATFUSION_LDR_REPS", 3);
    let plan_opts = PipelineOptions::preset(Budget::Realtime).observe_options();
    let plans: Vec<Vec<u32>> = (0..jpgs.len())
        .map(|i| {
            matfusion::estimate::PixelPlan::new(1200, 680, i as u64, &plan_opts)
                .rows()
                .to_vec()
        })
        .collect();
    let (mut bare, mut ours, mut planned) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..reps {
        let t = Instant::now();
        for p in &jpgs {
            let img = image::open(p).expect("decode").into_rgb8();
            std::hint::black_box(img);
        }
        bare.push(t.elapsed().as_secs_f64() * 1e3 / jpgs.len() as f64);
        let t = Instant::now();
        for p in &jpgs {
            let img = matfusion::io::image::read_ldr_srgb(p).expect("read");
            std::hint::black_box(img);
        }
        ours.push(t.elapsed().as_secs_f64() * 1e3 / jpgs.len() as f64);
        let t = Instant::now();
        for (p, rows) in jpgs.iter().zip(&plans) {
            let img = matfusion::io::image::read_ldr_rows(p, &Default::default(), Some(rows)).expect("read");
            std::hint::black_box(img);
        }
        planned.push(t.elapsed().as_secs_f64() * 1e3 / jpgs.len() as f64);
    }
    let (b, o, pl) = (median(bare), median(ours), median(planned));
    println!(
        "\n== decode of {} 1200x680 JPEG frames, {reps} repetitions, medians per frame (one thread)",
        jpgs.len()
    );
    println!("bare decode (image crate, 8-bit RGB)   {b:7.2} ms");
    println!("matfusion reader (+ linear, flags)     {o:7.2} ms   ratio {:.2}", o / b);
    println!(
        "matfusion reader, planned rows only    {pl:7.2} ms   ratio {:.2} ({} of 680 rows)",
        pl / b,
        plans[0].len()
    );

    // 2. A 2000-frame real-time replay of the cycled walk.
    let n = env("MATFUSION_LDR_FRAMES", 2000);
    let long = top.join(format!("room0_{n}"));
    if !long.join("traj.txt").exists() {
        std::fs::create_dir_all(long.join("results")).expect("folder");
        let traj = std::fs::read_to_string(seq.join("traj.txt")).expect("traj");
        let lines: Vec<&str> = traj.lines().collect();
        let mut out = String::new();
        for k in 0..n {
            let src = k % jpgs.len();
            out.push_str(lines[src]);
            out.push('\n');
            std::os::unix::fs::symlink(&jpgs[src], long.join(format!("results/frame{k:06}.jpg"))).expect("link");
        }
        std::fs::write(long.join("traj.txt"), out).expect("traj");
        std::os::unix::fs::symlink(seq.join("mesh.ply"), long.join("mesh.ply")).expect("mesh");
    }
    let (mesh, _) = load_mesh(&long.join("mesh.ply")).expect("mesh");
    let out = tempfile::tempdir().expect("tempdir");
    let opts = PipelineOptions {
        realtime: true,
        ..PipelineOptions::preset(Budget::Realtime)
    };
    let reader = matfusion::io::sequence::open_sequence(&long).expect("sequence");
    let r = Pipeline::replay(reader, mesh, out.path(), opts).run().expect("replay");
    let m = &r.metrics;
    println!("\n== real-time replay of {n} JPEG frames at 1200x680, 30 fps, `realtime` budget");
    println!(
        "frames used {} of {}, dropped {} {:?}; latency p50 {:.1} ms p99 {:.1} ms max {:.1} ms; decode p50 {:.1} ms \
         p99 {:.1} ms; budget scale min {:.2} mean {:.2}; wall {:.1} s",
        m.frames.used,
        m.frames.frames_in,
        m.frames.dropped,
        m.frames.dropped_by_reason,
        m.latency_ms.overall.p50,
        m.latency_ms.overall.p99,
        m.latency_ms.overall.max,
        m.latency_ms.decode.p50,
        m.latency_ms.decode.p99,
        m.budget_scale.min,
        m.budget_scale.mean,
        m.wall_time_s
    );
    println!(
        "clipped emitters {} ({} constrained)",
        m.clipped_emitters.emitters, m.clipped_emitters.constrained
    );
}
