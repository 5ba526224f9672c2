//! Live input over loopback at capture resolution: the 1200x680 half-float walk of the
//! realtime bench streamed by `send` (in this process, sharing the 2 cores with the
//! server) into a `live` server with the real-time budget, (1) losslessly as fast as the
//! server takes it (sustained frames per second) and (2) as a live stream at the
//! sequence's 30 fps (drops, per-frame latency, arrival to published snapshot). For the
//! ratio, (0) the same frames decoded from their EXR files on one thread, in the same run.
//!
//! `cargo bench --bench live` (env: `MATFUSION_LIVE_FRAMES`, default 300;
//! `MATFUSION_LIVE_REPS`, default 2). Frames are decoded into memory before streaming
//! (`send --preload`) so that the file decoder does not limit the sender.

use std::time::Instant;

use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::live::{send_sequence, LiveOptions, LiveServer, SendOptions};
use matfusion::pipeline::{Budget, PipelineOptions};

mod common;
use common::capture::{ensure_sequence, HEIGHT, WIDTH};

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn main() {
    let frames: u32 = env("MATFUSION_LIVE_FRAMES", 300);
    let reps: usize = env("MATFUSION_LIVE_REPS", 2);
    let seq_dir = ensure_sequence(frames);
    let (mesh, _) = load_mesh(&seq_dir.join("mesh.ply")).expect("mesh");
    println!(
        "live over loopback: {frames} frames {WIDTH}x{HEIGHT} (half floats on the wire, 4.9 MB each), real-time budget, {} cores",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();
    let mut push = |name: &str, v: f64| match rows.iter_mut().find(|r| r.0 == name) {
        Some(r) => r.1.push(v),
        None => rows.push((name.to_string(), vec![v])),
    };
    for _ in 0..reps {
        let reader = open_sequence(&seq_dir).expect("sequence");
        let t = Instant::now();
        for i in 0..reader.len() {
            std::hint::black_box(reader.read_frame(i).expect("frame"));
        }
        let decode_fps = reader.len() as f64 / t.elapsed().as_secs_f64();
        push("decode only: frames/s", decode_fps);
        for realtime in [false, true] {
            let out = tempfile::tempdir().expect("tmp");
            let server = LiveServer::bind(
                "127.0.0.1:0",
                LiveOptions {
                    max_streams: Some(1),
                    ..Default::default()
                },
            )
            .expect("bind");
            let addr = server.local_addr().to_string();
            let opts = PipelineOptions {
                realtime: true,
                ..PipelineOptions::preset(Budget::Realtime)
            };
            let m = mesh.clone();
            let dir = out.path().to_path_buf();
            let run = std::thread::spawn(move || server.run(m, &dir, opts, |_| {}));
            let sent = send_sequence(
                reader.as_ref(),
                &addr,
                &SendOptions {
                    realtime,
                    preload: true,
                    name: "bench".into(),
                    ..Default::default()
                },
            )
            .expect("send");
            let report = run.join().expect("server thread").expect("server");
            let m = &report.metrics;
            let l = &m.latency_ms;
            let name = if realtime { "live 30 fps" } else { "lossless" };
            push(&format!("{name}: frames/s sent"), sent.frames_per_second);
            push(&format!("{name}: frames used"), m.frames.used as f64);
            push(&format!("{name}: frames dropped"), m.frames.dropped as f64);
            push(&format!("{name}: latency p50 ms"), l.overall.p50);
            push(&format!("{name}: latency p99 ms"), l.overall.p99);
            push(&format!("{name}: to snapshot p50 ms"), l.to_snapshot.p50);
            push(&format!("{name}: to snapshot p99 ms"), l.to_snapshot.p99);
            push(&format!("{name}: snapshots"), m.snapshots as f64);
            if !realtime {
                push("lossless: ratio to decode only", sent.frames_per_second / decode_fps);
            }
        }
    }
    println!("{:<36} per repetition", "measure");
    for (name, v) in &rows {
        let vals: Vec<String> = v.iter().map(|x| format!("{x:.1}")).collect();
        println!("{name:<36} {}", vals.join("  "));
    }
}
