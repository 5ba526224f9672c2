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

use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{load_mesh, Replay, ReplayOptions, ReplayReport};
use matfusion::scene::Scene;
use matfusion::synth::{synthesize, SynthOptions};

const WIDTH: u32 = 1200;
const HEIGHT: u32 = 680;

fn main() {
    let frames: u32 = env("MATFUSION_RT_FRAMES", 300);
    let reps: usize = env("MATFUSION_RT_REPS", 2);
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

        // (2) As fast as possible.
        let r = replay(&seq, &mesh, false);
        let afap_fps = r.metrics.frames.used as f64 / r.metrics.wall_time_s;
        push("as fast as possible: frames/s", afap_fps);
        push("as fast as possible / decode only", afap_fps / decode_fps);
        push("afap: latency p50 ms", r.metrics.latency_ms.overall.p50);
        push("afap: accumulate p50 ms", r.metrics.latency_ms.accumulate.p50);
        push("afap: associate p50 ms", r.metrics.latency_ms.associate.p50);

        // (3) Real time at the sequence's 30 fps.
        let r = replay(&seq, &mesh, true);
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
        println!("rep {rep} done");
    }
    println!("\n{:<40} {}", "measurement", "per repetition");
    for (name, v) in &rows {
        let vs: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
        println!("{name:<40} {}", vs.join("  "));
    }
}

fn replay(seq: &Path, mesh: &matfusion::mesh::Mesh, realtime: bool) -> ReplayReport {
    let out = tempfile::tempdir().expect("tempdir");
    let opts = ReplayOptions {
        realtime,
        ..ReplayOptions::default()
    };
    Replay::new(open_sequence(seq).expect("sequence"), mesh.clone(), out.path(), opts)
        .run()
        .expect("replay")
}

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// The sample room's scene at 1200x680, `frames` frames along the same walk, 1 spp.
fn ensure_sequence(frames: u32) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join(format!("target/bench-data/room_{WIDTH}x{HEIGHT}_{frames}"));
    let ready = dir.join("READY");
    if ready.exists() {
        return dir;
    }
    std::fs::create_dir_all(&dir).expect("bench data folder");
    let text = std::fs::read_to_string(root.join("replay/sample_room/scene.json")).expect("sample scene");
    let mut desc: serde_json::Value = serde_json::from_str(&text).expect("scene json");
    desc["camera"]["width"] = WIDTH.into();
    desc["camera"]["height"] = HEIGHT.into();
    desc["trajectory"]["frames"] = frames.into();
    desc["render"]["spp"] = 1.into();
    desc["render"]["max_depth"] = 3.into();
    desc["holdout"] = serde_json::Value::Null;
    let scene_path = dir.join("scene.json");
    std::fs::write(&scene_path, serde_json::to_string_pretty(&desc).unwrap()).expect("write scene");
    let scene = Scene::load(&scene_path).expect("scene");
    let t = Instant::now();
    synthesize(
        &scene,
        &dir,
        &SynthOptions {
            spp: None,
            max_frames: None,
        },
        &mut |i, n| {
            if i % 25 == 0 || i == n {
                eprintln!(
                    "rendering bench sequence: {i}/{n} frames, {:.0} s",
                    t.elapsed().as_secs_f64()
                );
            }
        },
    )
    .expect("synthesize");
    std::fs::write(&ready, "").expect("marker");
    dir
}
