//! Real-time replay at capture resolution: a 1200x680 half-float PIZ EXR sequence of the
//! sample room at 30 fps, replayed (1) decode only, (2) as fast as possible and (3) in
//! real time; reports frames per second, per-frame latency percentiles, dropped frames,
//! and the ratios of (2) and (3) to (1), measured side by side in one run.
//!
//! `cargo bench --bench realtime` (env: `MATFUSION_RT_FRAMES` frames, default 300;
//! `MATFUSION_RT_REPS` repetitions of each measurement, default 2). The sequence is rendered
//! once (1 spp, 3 bounces: the pixels' noise does not matter for timing, their format and
//! size do) into `target/bench-data/` and reused.

use std::path::{Path, PathBuf};
use std::time::Instant;

use matfusion::estimate::{ObserveOptions, PixelPlan};
use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{Budget, PipelineOptions, RunReport};

mod common;

use common::capture::{ensure_sequence, HEIGHT, WIDTH};

fn main() {
    let frames: u32 = env("MATFUSION_RT_FRAMES", 300);
    let reps: usize = env("MATFUSION_RT_REPS", 2);
    let only_decode = std::env::var("MATFUSION_RT_DECODE_ONLY").is_ok();
    let seq = ensure_sequence(frames);
    let (mesh, _) = load_mesh(&seq.join("mesh.ply")).expect("mesh");
    println!(
        "sequence {}: {frames} frames {WIDTH}x{HEIGHT} half PIZ, mesh {} triangles; {} cores",
        seq.display(),
        mesh.num_triangles(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );

    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();
    let mut push = |name: &str, v: f64| match rows.iter_mut().find(|r| r.0 == name) {
        Some(r) => r.1.push(v),
        None => rows.push((name.to_string(), vec![v])),
    };
    decoders(&seq, frames.min(60) as usize);
    if only_decode {
        return;
    }
    for rep in 0..reps {
        // (1) Decode only: the frames read and decoded in order on one thread, as the
        // pipeline's decode stage does (the EXR decoder parallelises inside a frame).
        let reader = open_sequence(&seq).expect("sequence");
        let t = Instant::now();
        let mut per_frame = Vec::new();
        for i in 0..reader.len() {
            let t1 = Instant::now();
            let f = reader.read_frame(i).expect("frame");
            std::hint::black_box(&f);
            per_frame.push(t1.elapsed().as_secs_f64() * 1e3);
        }
        let decode_fps = reader.len() as f64 / t.elapsed().as_secs_f64();
        per_frame.sort_by(f64::total_cmp);
        push("decode only: frames/s", decode_fps);
        push("decode only: ms/frame p50", per_frame[per_frame.len() / 2]);
        // (1b) Decode only the rows the real-time budget's pixel plans need (bands).
        let observe = PipelineOptions::preset(Budget::Realtime).observe_options();
        let k = reader.intrinsics();
        let t = Instant::now();
        for i in 0..reader.len() {
            let plan = PixelPlan::new(k.width, k.height, i as u64, &ObserveOptions { seed: 1, ..observe });
            let f = reader.read_frame_rows(i, plan.rows()).expect("frame");
            std::hint::black_box(&f);
        }
        let banded_fps = reader.len() as f64 / t.elapsed().as_secs_f64();
        push("decode planned rows only: frames/s", banded_fps);

        // (2) As fast as possible.
        let rr = replay(&seq, &mesh, false);
        let r = &rr.0;
        let afap_fps = r.metrics.frames.used as f64 / r.metrics.wall_time_s;
        push("as fast as possible: frames/s", afap_fps);
        push("as fast as possible / decode only", afap_fps / decode_fps);
        push("as fast as possible / decode planned rows", afap_fps / banded_fps);
        push("afap: latency p50 ms", r.metrics.latency_ms.overall.p50);
        push("afap: accumulate p50 ms", r.metrics.latency_ms.accumulate.p50);
        push("afap: associate p50 ms", r.metrics.latency_ms.associate.p50);
        let e = errors(&seq, &rr);
        push("afap: albedo error %", 100.0 * e.0);
        push("afap: roughness error", e.1);
        push("afap: specular error", e.2);

        // (3) Real time at the sequence's 30 fps.
        let rr = replay(&seq, &mesh, true);
        let r = &rr.0;
        let used = r.metrics.frames.used as f64;
        push("realtime: frames used", used);
        push("realtime: frames dropped", r.metrics.frames.dropped as f64);
        push("realtime: latency p50 ms", r.metrics.latency_ms.overall.p50);
        push("realtime: latency p99 ms", r.metrics.latency_ms.overall.p99);
        push("realtime: latency max ms", r.metrics.latency_ms.overall.max);
        push("realtime: associate p99 ms", r.metrics.latency_ms.associate.p99);
        push("realtime: accumulate p99 ms", r.metrics.latency_ms.accumulate.p99);
        push("realtime: decode p99 ms", r.metrics.latency_ms.decode.p99);
        push("realtime: wall s", r.metrics.wall_time_s);
        let e = errors(&seq, &rr);
        push("realtime: albedo error %", 100.0 * e.0);
        push("realtime: roughness error", e.1);
        push("realtime: specular error", e.2);
        println!("rep {rep} done");
    }
    println!("\n{:<40} per repetition", "measurement");
    for (name, v) in &rows {
        let vs: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
        println!("{name:<40} {}", vs.join("  "));
    }
}

/// EXR decoders side by side on the same frames, interleaved: the exr crate's generic pixel
/// reader, and matfusion's block path in parallel and on one thread.
fn decoders(seq: &Path, n: usize) {
    use matfusion::io::image::{read_exr_generic, read_exr_rows, read_exr_with, ExrThreads};
    let files: Vec<PathBuf> = (0..n).map(|i| seq.join(format!("results/frame{i:06}.exr"))).collect();
    let observe = PipelineOptions::preset(Budget::Realtime).observe_options();
    let mut t = [Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for (i, f) in files.iter().enumerate() {
        let plan = PixelPlan::new(WIDTH, HEIGHT, i as u64, &ObserveOptions { seed: 1, ..observe });
        for (k, times) in t.iter_mut().enumerate() {
            let t0 = Instant::now();
            let img = match k {
                0 => read_exr_generic(f),
                1 => read_exr_with(f, ExrThreads::Parallel),
                2 => read_exr_with(f, ExrThreads::Sequential),
                3 => read_exr_rows(f, ExrThreads::Parallel, Some(plan.rows())),
                _ => read_exr_rows(f, ExrThreads::Sequential, Some(plan.rows())),
            }
            .expect("decode");
            std::hint::black_box(&img);
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let [mut g, mut p, mut q, mut bp, mut bq] = t;
    let (g, p, q, bp, bq) = (med(&mut g), med(&mut p), med(&mut q), med(&mut bp), med(&mut bq));
    println!(
        "decode {n} frames, median ms: exr generic {g:.1}, block path parallel {p:.1} ({:.2}x), \
         block path one thread {q:.1} ({:.2}x); real-time plan's rows only: parallel {bp:.1} ({:.2}x), \
         one thread {bq:.1} ({:.2}x)",
        g / p,
        g / q,
        g / bp,
        g / bq
    );
}

/// Errors of a replay's final materials against the sequence's truth ([`common::errors`]).
fn errors(seq: &Path, r: &(RunReport, serde_json::Value)) -> (f64, f64, f64) {
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(seq.join("truth/materials.json")).expect("truth")).expect("json");
    common::errors(&r.1, &truth)
}

fn replay(seq: &Path, mesh: &matfusion::mesh::Mesh, realtime: bool) -> (RunReport, serde_json::Value) {
    let opts = PipelineOptions {
        realtime,
        ..PipelineOptions::preset(Budget::Realtime)
    };
    common::replay(seq, mesh, opts)
}

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}
