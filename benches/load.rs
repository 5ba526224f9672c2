//! Real time beside a busy machine: the 1200x680 walk of the real-time bench
//! (`common::capture`), replayed in real time at 30 and 60 fps, on the quiet machine and
//! with a competing CPU load that this bench starts and stops itself (a busy-looping copy
//! of its own process on one core, ended by its pid), each with the fixed budget and with
//! the adaptive one (`pipeline::budget`). Per run: frames dropped (by reason), latency
//! p50/p99, the budget scale (mean, min), the errors of the final materials against the
//! sequence's truth, and how many of the glossy objects were found glossy. The runs are
//! interleaved within each repetition, so that the machine's drift hits all of them alike.
//! Prints the scale trace of the loaded adaptive runs.
//!
//! `cargo bench --bench load` (env: `MATFUSION_LOAD_FRAMES`, default 150;
//! `MATFUSION_LOAD_REPS`, default 2; `MATFUSION_LOAD_PROCS` busy processes, default 1).

use std::path::{Path, PathBuf};
use std::process::{Child, Command};

use matfusion::io::load_mesh;
use matfusion::pipeline::{Budget, PipelineOptions, RunReport};

mod common;

use common::capture::ensure_sequence;

fn main() {
    if std::env::var_os("MATFUSION_BUSY_LOOP").is_some() {
        busy_loop();
    }
    let frames: u32 = env("MATFUSION_LOAD_FRAMES", 150);
    let reps: usize = env("MATFUSION_LOAD_REPS", 2);
    let procs: usize = env("MATFUSION_LOAD_PROCS", 1);
    let seq30 = ensure_sequence(frames);
    let seq60 = with_fps(&seq30, 60.0);
    let (mesh, _) = load_mesh(&seq30.join("mesh.ply")).expect("mesh");
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(seq30.join("truth/materials.json")).expect("truth")).expect("json");
    println!(
        "sequence {}: {frames} frames 1200x680; load: {procs} busy process(es); {} cores",
        seq30.display(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    let mut rows: Vec<(String, Vec<Row>)> = Vec::new();
    for rep in 0..reps {
        for (fps, seq) in [(30, &seq30), (60, &seq60)] {
            for loaded in [false, true] {
                let load = loaded.then(|| start_load(procs));
                for adaptive in [false, true] {
                    let (r, est) = replay(seq, &mesh, adaptive);
                    let row = Row::of(&r, &est, &truth);
                    if loaded && adaptive {
                        let trace: Vec<String> = r
                            .metrics
                            .decisions
                            .scale
                            .iter()
                            .map(|c| format!("{}:{:.2}", c.frame, c.scale))
                            .collect();
                        println!(
                            "rep {rep} {fps} fps loaded, adaptive: scale from frame {}",
                            trace.join(" ")
                        );
                    }
                    let name = format!(
                        "{fps} fps {} {}",
                        if loaded { "loaded" } else { "quiet " },
                        if adaptive { "adaptive" } else { "fixed   " }
                    );
                    match rows.iter_mut().find(|x| x.0 == name) {
                        Some(x) => x.1.push(row),
                        None => rows.push((name, vec![row])),
                    }
                }
                if let Some(children) = load {
                    stop_load(children);
                }
            }
        }
        println!("rep {rep} done");
    }
    println!(
        "\n{:<26} {:>8} {:>8} {:>8} {:>11} {:>9} {:>9} {:>9} {:>7}   (per repetition, separated by /)",
        "run", "dropped", "p50 ms", "p99 ms", "scale mean", "albedo %", "rough", "spec", "glossy"
    );
    for (name, v) in &rows {
        let col = |f: &dyn Fn(&Row) -> String| v.iter().map(f).collect::<Vec<_>>().join("/");
        println!(
            "{name:<26} {:>8} {:>8} {:>8} {:>11} {:>9} {:>9} {:>9} {:>7}",
            col(&|r| format!("{}", r.dropped)),
            col(&|r| format!("{:.1}", r.p50)),
            col(&|r| format!("{:.1}", r.p99)),
            col(&|r| format!("{:.2}", r.scale_mean)),
            col(&|r| format!("{:.1}", 100.0 * r.albedo)),
            col(&|r| format!("{:.3}", r.rough)),
            col(&|r| format!("{:.3}", r.spec)),
            col(&|r| format!("{}of{}", r.glossy_found, r.glossy_true)),
        );
    }
}

struct Row {
    dropped: u64,
    p50: f64,
    p99: f64,
    scale_mean: f32,
    albedo: f64,
    rough: f64,
    spec: f64,
    glossy_found: usize,
    glossy_true: usize,
}

impl Row {
    fn of(r: &RunReport, est: &serde_json::Value, truth: &serde_json::Value) -> Self {
        let (albedo, rough, spec) = common::errors(est, truth);
        let glossy: Vec<u64> = truth["objects"]
            .as_array()
            .expect("objects")
            .iter()
            .filter(|t| t["emitter"] != true && t["specular"].as_f64().unwrap_or(0.0) > 0.0)
            .filter_map(|t| t["id"].as_u64())
            .collect();
        let found = est["objects"]
            .as_array()
            .map(|v| {
                v.iter()
                    .filter(|o| glossy.contains(&o["id"].as_u64().unwrap_or(u64::MAX)) && o["diffuse_only"] == false)
                    .count()
            })
            .unwrap_or(0);
        Row {
            dropped: r.metrics.frames.dropped,
            p50: r.metrics.latency_ms.overall.p50,
            p99: r.metrics.latency_ms.overall.p99,
            scale_mean: r.metrics.budget_scale.mean,
            albedo,
            rough,
            spec,
            glossy_found: found,
            glossy_true: glossy.len(),
        }
    }
}

/// The same sequence at another frame rate: a folder beside it whose files link to it, with
/// the camera file's `fps` changed.
fn with_fps(seq: &Path, fps: f64) -> PathBuf {
    let dir = seq.with_file_name(format!(
        "{}_{fps:.0}fps",
        seq.file_name().expect("name").to_string_lossy()
    ));
    std::fs::create_dir_all(&dir).expect("folder");
    for name in ["results", "mesh.ply", "traj.txt", "truth"] {
        let link = dir.join(name);
        if !link.exists() {
            std::os::unix::fs::symlink(seq.join(name), &link).expect("link");
        }
    }
    let mut cam: serde_json::Value =
        serde_json::from_slice(&std::fs::read(seq.join("cam_params.json")).expect("cam")).expect("json");
    cam["fps"] = fps.into();
    std::fs::write(dir.join("cam_params.json"), cam.to_string()).expect("cam");
    dir
}

fn start_load(procs: usize) -> Vec<Child> {
    let exe = std::env::current_exe().expect("own path");
    let children: Vec<Child> = (0..procs)
        .map(|_| {
            Command::new(&exe)
                .env("MATFUSION_BUSY_LOOP", "1")
                .spawn()
                .expect("start the load process")
        })
        .collect();
    // Let the scheduler see them busy before the replay starts.
    std::thread::sleep(std::time::Duration::from_millis(300));
    children
}

fn stop_load(children: Vec<Child>) {
    for mut c in children {
        let pid = c.id();
        let _ = c.kill();
        let _ = c.wait();
        eprintln!("load process {pid} stopped");
    }
}

fn busy_loop() -> ! {
    let mut x: u64 = 1;
    loop {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}

fn replay(seq: &Path, mesh: &matfusion::mesh::Mesh, adaptive: bool) -> (RunReport, serde_json::Value) {
    let mut opts = PipelineOptions {
        realtime: true,
        ..PipelineOptions::preset(Budget::Realtime)
    };
    if !adaptive {
        opts.adaptive = None;
    }
    common::replay(seq, mesh, opts)
}

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}
