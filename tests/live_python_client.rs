//! The Python producer (`replay/client/matfusion_client.py`, standard library only) against
//! an in-process `matfusion live` server: the first 12 frames of `replay/sample_room`,
//! dumped raw and streamed losslessly by the client, give the materials of an offline
//! replay of the same frames; and three bad frames in one stream are each rejected with a
//! reason while the stream goes on. Skipped, with a notice, only where `python3` is missing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::thread::JoinHandle;

use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::io::wire::{self, PixelFormat};
use matfusion::live::{LiveOptions, LiveServer, ShutdownHandle};
use matfusion::pipeline::{Pipeline, PipelineOptions, RunReport, SkipReason};

const FRAMES: usize = 12;

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room")
}

fn client_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/client/matfusion_client.py")
}

/// Whether `python3` can be started at all.
fn have_python() -> bool {
    match Command::new("python3").arg("--version").output() {
        Ok(_) => true,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            eprintln!("SKIPPED: python3 not found ({e}); the Python client was not tested");
            false
        }
        Err(e) => panic!("cannot run python3: {e}"),
    }
}

/// A live server on a free loopback port, serving one stream, running on its own thread.
fn start_server(out: &Path, opts: PipelineOptions) -> (String, ShutdownHandle, JoinHandle<RunReport>) {
    let (mesh, warning) = load_mesh(&sample().join("mesh.ply")).unwrap();
    assert!(warning.is_none(), "{warning:?}");
    let server = LiveServer::bind(
        "127.0.0.1:0",
        LiveOptions {
            max_streams: Some(1),
            ..Default::default()
        },
    )
    .unwrap();
    let addr = server.local_addr().to_string();
    let stop = server.shutdown_handle();
    let out = out.to_path_buf();
    let run = std::thread::spawn(move || server.run(mesh, &out, opts, |_| {}).unwrap());
    (addr, stop, run)
}

/// Runs the client; on failure stops the server (so that its thread ends) and fails with
/// the client's stderr. Returns its JSON report.
fn run_client(args: &[&str], stop: &ShutdownHandle) -> serde_json::Value {
    let out: Output = Command::new("python3")
        .arg(client_script())
        .args(args)
        .output()
        .unwrap_or_else(|e| {
            stop.shutdown();
            panic!("cannot run python3: {e}")
        });
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        stop.shutdown();
        panic!(
            "client {args:?} failed ({}):\n{stderr}\nstdout:\n{}",
            out.status,
            String::from_utf8_lossy(&out.stdout)
        );
    }
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        stop.shutdown();
        panic!(
            "client report is not JSON ({e}):\n{}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// The options of both runs (the defaults: 12 frames of 128x96 take a few seconds).
fn options() -> PipelineOptions {
    PipelineOptions {
        realtime: false,
        max_frames: Some(FRAMES),
        ..Default::default()
    }
}

/// Writes the first [`FRAMES`] frames of the sample as a raw dump (`frames.json` and one
/// half-float payload file per frame), exact since the sample is half-float EXR.
fn write_raw_dump(dir: &Path) {
    let seq = open_sequence(sample()).unwrap();
    let mut entries = Vec::new();
    for i in 0..FRAMES {
        let f = seq.read_frame(i).unwrap();
        assert!(wire::fits_half(&f.image), "frame {i} is not exactly half floats");
        let payload = wire::encode_payload(&f.image, PixelFormat::RgbF16, None);
        let k = f.intrinsics;
        assert_eq!(payload.len(), k.width as usize * k.height as usize * 6);
        let file = format!("frame{i:06}.rgbf16");
        std::fs::write(dir.join(&file), &payload).unwrap();
        entries.push(serde_json::json!({
            "index": f.index,
            "timestamp": f.timestamp,
            "c2w": f.pose.to_row_major(),
            "fx": k.fx as f64, "fy": k.fy as f64, "cx": k.cx as f64, "cy": k.cy as f64,
            "width": k.width, "height": k.height,
            "format": "rgb_f16",
            "file": file,
        }));
    }
    std::fs::write(dir.join("frames.json"), serde_json::to_string_pretty(&entries).unwrap()).unwrap();
}

#[test]
fn python_client_streams_a_raw_dump_and_gets_the_offline_materials() {
    if !have_python() {
        return;
    }
    let dump = tempfile::tempdir().unwrap();
    write_raw_dump(dump.path());

    let live_out = tempfile::tempdir().unwrap();
    let (addr, stop, server) = start_server(live_out.path(), options());
    let dir = dump.path().to_str().unwrap();
    let rep = run_client(&["send-raw", dir, "--to", &addr, "--mode", "lossless"], &stop);
    let live = server.join().expect("server thread");

    assert_eq!(rep["sent"], FRAMES as u64, "{rep}");
    assert_eq!(rep["queued"], FRAMES as u64, "{rep}");
    assert_eq!((&rep["dropped"], &rep["rejected"]), (&0.into(), &0.into()), "{rep}");
    assert_eq!(rep["bye_status"], 0, "{rep}");
    assert_eq!(rep["server"]["frames"], FRAMES as u64, "{rep}");
    assert_eq!(rep["server"]["queued"], FRAMES as u64, "{rep}");
    let ingest = live.metrics.ingest.as_ref().expect("a live run counts ingest");
    assert_eq!((ingest.streams, ingest.frames_in, ingest.queued), (1, 12, 12));
    assert_eq!(live.metrics.frames.used, FRAMES as u64);

    let offline_out = tempfile::tempdir().unwrap();
    let (mesh, _) = load_mesh(&sample().join("mesh.ply")).unwrap();
    let offline = Pipeline::replay(open_sequence(sample()).unwrap(), mesh, offline_out.path(), options())
        .run()
        .unwrap();
    assert_eq!(offline.metrics.frames.used, FRAMES as u64);
    assert_eq!(live.snapshot.frames_used, offline.snapshot.frames_used);
    let (a, b) = (&live.snapshot.objects, &offline.snapshot.objects);
    assert_eq!(a.len(), b.len());
    for (l, o) in a.iter().zip(b) {
        let json = |m| serde_json::to_string(m).unwrap();
        assert_eq!(
            json(l),
            json(o),
            "object {}: live (left) and offline (right) differ",
            o.id
        );
    }
    assert!(a == b);
    assert!(
        live.snapshot.vertex_albedo == offline.snapshot.vertex_albedo,
        "vertex albedo differs"
    );
}

#[test]
fn python_client_bad_frames_are_rejected_with_reasons_and_the_stream_goes_on() {
    if !have_python() {
        return;
    }
    let out = tempfile::tempdir().unwrap();
    let (addr, stop, server) = start_server(out.path(), options());
    let rep = run_client(&["bad-frames", "--to", &addr], &stop);
    let report = server.join().expect("server thread");

    // Three rejected, each for its own problem, then the good frame queued.
    assert_eq!(
        (&rep["sent"], &rep["rejected"], &rep["queued"]),
        (&4.into(), &3.into(), &1.into()),
        "{rep}"
    );
    let reasons = rep["reasons"].as_array().unwrap();
    assert_eq!(reasons.len(), 3, "{rep}");
    for (r, (index, words)) in reasons.iter().zip([(0, "pose"), (1, "pixel format"), (2, "payload")]) {
        assert_eq!(r["index"], index, "{r}");
        assert_eq!(r["status"], "rejected", "{r}");
        let text = r["reason"].as_str().unwrap();
        assert!(
            text.contains(words),
            "frame {index}: reason {text:?} does not name the {words}"
        );
    }
    assert!(reasons[2]["reason"].as_str().unwrap().contains("282"), "{rep}");
    assert_eq!(rep["server"]["rejected"], 3, "{rep}");
    assert_eq!(rep["bye_status"], 0, "{rep}");

    let m = &report.metrics;
    let by = &m.frames.skipped_by_reason;
    for r in [SkipReason::BadPose, SkipReason::UnknownFormat, SkipReason::WrongSize] {
        assert_eq!(by.get(&r), Some(&1), "{r:?} in {by:?}");
    }
    assert_eq!((m.frames.frames_in, m.frames.used, m.frames.skipped), (4, 1, 3));
    let ingest = m.ingest.as_ref().expect("a live run counts ingest");
    assert_eq!(&ingest.rejected, by);
    assert_eq!(
        (ingest.streams, ingest.frames_in, ingest.queued, ingest.dropped),
        (1, 4, 1, 0)
    );
    assert_eq!((ingest.protocol_errors, ingest.disconnects), (0, 0));
}
