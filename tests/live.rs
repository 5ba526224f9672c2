//! `matfusion live` over loopback: a recording sent losslessly gives the materials of an
//! offline replay; every robustness case of the issue is answered with a reason and loses
//! nothing already estimated; a signal during a stream writes the final snapshot; a soak of
//! thousands of frames accounts for every one. The bad messages are written byte by byte
//! here, not with the crate's encoder, so that a wrong offset in either is caught.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use matfusion::camera::Intrinsics;
use matfusion::frame::Frame;
use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::live::{send_sequence, LiveOptions, LiveServer, SendOptions, ShutdownHandle};
use matfusion::pipeline::{FrameBudget, Pipeline, PipelineOptions, RunReport, SkipReason};

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room")
}

fn small(frames: usize) -> PipelineOptions {
    PipelineOptions {
        max_frames: Some(frames),
        budget: FrameBudget {
            publish_every: 4,
            pixels: 3_500,
            irradiance_rays: 7_000,
            brdf_offers_per_object: 24,
            ..FrameBudget::full()
        },
        ..Default::default()
    }
}

struct Server {
    addr: String,
    stop: ShutdownHandle,
    run: JoinHandle<matfusion::Result<RunReport>>,
}

fn start(out: &Path, opts: PipelineOptions, live: LiveOptions) -> Server {
    let (mesh, _) = load_mesh(&sample().join("mesh.ply")).unwrap();
    let server = LiveServer::bind("127.0.0.1:0", live).unwrap();
    let addr = server.local_addr().to_string();
    let stop = server.shutdown_handle();
    let out = out.to_path_buf();
    let run = std::thread::spawn(move || server.run(mesh, &out, opts, |_| {}));
    Server { addr, stop, run }
}

// ---- the wire format, written out by hand (docs/wire.md) ----

fn prefix(kind: u16, header_len: u32, payload_len: u64) -> Vec<u8> {
    let mut b = b"MFLV".to_vec();
    b.extend_from_slice(&1u16.to_le_bytes());
    b.extend_from_slice(&kind.to_le_bytes());
    b.extend_from_slice(&header_len.to_le_bytes());
    b.extend_from_slice(&payload_len.to_le_bytes());
    b
}

fn hello(mode: u32) -> Vec<u8> {
    let name = b"test";
    let mut b = prefix(1, 8, name.len() as u64);
    b.extend_from_slice(&mode.to_le_bytes());
    b.extend_from_slice(&[0; 4]);
    b.extend_from_slice(name);
    b
}

fn end() -> Vec<u8> {
    prefix(3, 0, 0)
}

/// A frame's 192-byte header.
fn frame_header(index: u64, m: &[f64; 16], k: &Intrinsics, pixel_format: u8) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&index.to_le_bytes());
    b.extend_from_slice(&(index as f64 / 30.0).to_le_bytes());
    for v in m {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for v in [k.fx, k.fy, k.cx, k.cy] {
        b.extend_from_slice(&(v as f64).to_le_bytes());
    }
    b.extend_from_slice(&k.width.to_le_bytes());
    b.extend_from_slice(&k.height.to_le_bytes());
    b.push(pixel_format);
    b.push(0);
    b.extend_from_slice(&[0; 6]);
    assert_eq!(b.len(), 192);
    b
}

/// A whole Frame message in RGB f32 (format 2), payload `announced` bytes long in the prefix.
fn frame_msg(index: u64, m: &[f64; 16], k: &Intrinsics, pixels: &[f32], announced: Option<u64>) -> Vec<u8> {
    let payload: Vec<u8> = pixels.iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut b = prefix(2, 192, announced.unwrap_or(payload.len() as u64));
    b.extend(frame_header(index, m, k, 2));
    b.extend(payload);
    b
}

fn frame_of(f: &Frame) -> (Vec<f32>, [f64; 16], Intrinsics) {
    let px: Vec<f32> = f.image.pixels.iter().flat_map(|p| p.to_array()).collect();
    (px, f.pose.to_row_major(), f.intrinsics)
}

/// Reads one server message: (kind, status word, frame index of a reply, text).
fn read_msg(s: &mut TcpStream) -> Option<(u16, u32, u64, String)> {
    let mut p = [0u8; 20];
    s.read_exact(&mut p).ok()?;
    assert_eq!(&p[0..4], b"MFLV");
    let kind = u16::from_le_bytes([p[6], p[7]]);
    let hl = u32::from_le_bytes(p[8..12].try_into().unwrap()) as usize;
    let pl = u64::from_le_bytes(p[12..20].try_into().unwrap()) as usize;
    assert!(pl < 65536, "reply payload {pl}");
    let mut h = vec![0u8; hl];
    s.read_exact(&mut h).unwrap();
    let mut t = vec![0u8; pl];
    s.read_exact(&mut t).unwrap();
    let (index, status) = if kind == 18 {
        (
            u64::from_le_bytes(h[0..8].try_into().unwrap()),
            u32::from_le_bytes(h[8..12].try_into().unwrap()),
        )
    } else {
        (0, u32::from_le_bytes(h[0..4].try_into().unwrap()))
    };
    Some((kind, status, index, String::from_utf8(t).unwrap()))
}

fn connect(addr: &str) -> TcpStream {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    s
}

/// Connects and says Hello; asserts the Welcome accepts.
fn open_stream(addr: &str, mode: u32) -> TcpStream {
    let mut s = connect(addr);
    s.write_all(&hello(mode)).unwrap();
    let (kind, status, _, text) = read_msg(&mut s).unwrap();
    assert_eq!((kind, status), (17, 0), "not welcomed: {text}");
    s
}

/// [`open_stream`] after a producer vanished without a word: until the server has seen it
/// go, the slot is still taken ("busy"), so try again for a while.
fn open_stream_after_disconnect(addr: &str) -> TcpStream {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let mut s = connect(addr);
        s.write_all(&hello(1)).unwrap();
        let (kind, status, _, text) = read_msg(&mut s).unwrap();
        if (kind, status) == (17, 0) {
            return s;
        }
        assert!(text.contains("busy") && Instant::now() < deadline, "{text}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn expect_reply(s: &mut TcpStream, index: u64, status: u32, reason: &[&str]) {
    let (kind, st, i, text) = read_msg(s).expect("a reply");
    assert_eq!((kind, i, st), (18, index, status), "frame {index}: {text}");
    for r in reason {
        assert!(text.contains(r), "frame {index}: reason {text:?} lacks {r:?}");
    }
}

fn expect_bye(s: &mut TcpStream, status: u32, reason: &str) -> String {
    let (kind, st, _, text) = read_msg(s).expect("a Bye");
    assert_eq!((kind, st), (19, status), "{text}");
    assert!(text.contains(reason), "Bye {text:?} lacks {reason:?}");
    // Then the server closes the connection.
    let mut b = [0u8; 1];
    assert_eq!(s.read(&mut b).unwrap_or(0), 0, "connection still open after Bye");
    text
}

fn objects_json(r: &RunReport) -> String {
    serde_json::to_string(&r.snapshot.objects).unwrap()
}

#[test]
fn a_recording_sent_losslessly_gives_the_offline_materials() {
    let dir = tempfile::tempdir().unwrap();
    let opts = small(12);
    let server = start(
        &dir.path().join("live"),
        PipelineOptions {
            max_frames: None,
            ..opts.clone()
        },
        LiveOptions {
            max_streams: Some(1),
            ..Default::default()
        },
    );
    // A probe that is refused (here: it says something that is not a Hello) does not count
    // towards `max_streams`: the server still takes the stream after it.
    let mut probe = connect(&server.addr);
    probe.write_all(&[0u8; 20]).unwrap();
    let (kind, status, _, text) = read_msg(&mut probe).unwrap();
    assert_eq!((kind, status), (17, 1), "{text}");
    let seq = open_sequence(sample()).unwrap();
    let sent = send_sequence(
        seq.as_ref(),
        &server.addr,
        &SendOptions {
            max_frames: Some(12),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!((sent.sent, sent.queued, sent.dropped, sent.rejected), (12, 12, 0, 0));
    let live = server.run.join().unwrap().unwrap();
    let (mesh, _) = load_mesh(&sample().join("mesh.ply")).unwrap();
    let offline = Pipeline::replay(
        open_sequence(sample()).unwrap(),
        mesh,
        &dir.path().join("offline"),
        opts,
    )
    .run()
    .unwrap();
    assert_eq!(objects_json(&live), objects_json(&offline));
    let ply = |d: &str| std::fs::read(dir.path().join(d).join("albedo.ply")).unwrap();
    assert!(ply("live") == ply("offline"), "albedo.ply differs");
    let f = &live.metrics.frames;
    assert_eq!((f.frames_in, f.used, f.skipped, f.dropped), (12, 12, 0, 0));
    let g = live.metrics.ingest.as_ref().unwrap();
    assert_eq!((g.connections, g.streams, g.queued, g.disconnects), (2, 1, 12, 0));
    assert_eq!(g.refused_connections, 1);
    assert_eq!(live.metrics.latency_ms.to_snapshot.count, 12);
}

#[test]
fn bad_input_is_answered_with_a_reason_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live");
    let server = start(
        &out,
        small(100),
        LiveOptions {
            idle_timeout: Duration::from_secs(1),
            ..Default::default()
        },
    );
    let seq = open_sequence(sample()).unwrap();
    let frames: Vec<_> = (0..6).map(|i| frame_of(&seq.read_frame(i).unwrap())).collect();
    let (px, m, k) = &frames[0];

    // Garbage instead of a Hello: refused, naming the magic.
    let mut s = connect(&server.addr);
    s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let (kind, status, _, text) = read_msg(&mut s).unwrap();
    assert_eq!((kind, status), (17, 1));
    assert!(text.contains("magic"), "{text}");

    // A stream with every kind of bad frame; the good ones go through.
    let mut a = open_stream(&server.addr, 1);
    a.write_all(&frame_msg(0, m, k, px, None)).unwrap();
    expect_reply(&mut a, 0, 0, &[]);
    let mut nan = *m;
    nan[3] = f64::NAN;
    a.write_all(&frame_msg(1, &nan, k, px, None)).unwrap();
    expect_reply(&mut a, 1, 2, &["frame 1", "non-finite"]);
    let mut scaled = *m;
    for v in &mut scaled[0..3] {
        *v *= 1.5;
    }
    a.write_all(&frame_msg(2, &scaled, k, px, None)).unwrap();
    expect_reply(&mut a, 2, 2, &["not rigid"]);
    let mut unknown = prefix(2, 192, px.len() as u64 * 4);
    unknown.extend(frame_header(3, m, k, 7));
    unknown.extend(px.iter().flat_map(|v| v.to_le_bytes()));
    a.write_all(&unknown).unwrap();
    expect_reply(&mut a, 3, 2, &["pixel format 7"]);
    // A payload shorter than the frame needs (announced and sent consistently).
    let short = &frames[1].0[..px.len() - 30];
    a.write_all(&frame_msg(4, &frames[1].1, k, short, None)).unwrap();
    expect_reply(&mut a, 4, 2, &["payload is", "needs"]);
    a.write_all(&frame_msg(5, &frames[1].1, k, &frames[1].0, None)).unwrap();
    expect_reply(&mut a, 5, 0, &[]);
    a.write_all(&frame_msg(5, &frames[2].1, k, &frames[2].0, None)).unwrap();
    expect_reply(&mut a, 5, 2, &["not above"]);
    // A second producer while this one streams: refused as busy.
    let mut b = connect(&server.addr);
    b.write_all(&hello(1)).unwrap();
    let (kind, status, _, text) = read_msg(&mut b).unwrap();
    assert_eq!((kind, status), (17, 1));
    assert!(text.contains("busy"), "{text}");
    // A header of the wrong size puts the stream out of step: closed with the reason.
    let mut wrong = prefix(2, 191, 0);
    wrong.extend(vec![0u8; 191]);
    a.write_all(&wrong).unwrap();
    expect_bye(&mut a, 1, "191");

    // What stream a brought (frames 0 and 5) is on disk now, before anything else happens.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let used = std::fs::read(out.join("materials.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .and_then(|v| v["frames_used"].as_u64());
        if used == Some(2) {
            break;
        }
        assert!(Instant::now() < deadline, "no snapshot of the first stream ({used:?})");
        std::thread::sleep(Duration::from_millis(50));
    }

    // A producer that disconnects mid-frame.
    let mut c = open_stream(&server.addr, 1);
    let whole = frame_msg(0, &frames[3].1, k, &frames[3].0, None);
    c.write_all(&whole[..whole.len() / 2]).unwrap();
    drop(c);

    // A huge announced size: refused without reading (or allocating) it.
    let mut d = open_stream_after_disconnect(&server.addr);
    let mut huge = prefix(2, 192, 1 << 60);
    huge.extend(frame_header(0, m, k, 2));
    d.write_all(&huge).unwrap();
    expect_bye(&mut d, 1, "payload of 1152921504606846976 bytes");

    // A payload that stops short of what was announced, the producer still connected:
    // the idle timeout ends the stream.
    let mut e = open_stream(&server.addr, 1);
    e.write_all(&whole[..whole.len() - 100]).unwrap();
    expect_bye(&mut e, 1, "timed out");

    // An unknown message kind.
    let mut f = open_stream(&server.addr, 1);
    f.write_all(&prefix(42, 0, 0)).unwrap();
    expect_bye(&mut f, 1, "unknown message kind 42");

    // And a good stream after all that: accepted, ended with End.
    let mut g = open_stream(&server.addr, 1);
    for (i, (px, m, _)) in frames[3..6].iter().enumerate() {
        g.write_all(&frame_msg(i as u64, m, k, px, None)).unwrap();
        expect_reply(&mut g, i as u64, 0, &[]);
    }
    g.write_all(&end()).unwrap();
    let summary = expect_bye(&mut g, 0, "\"queued\":3");
    assert!(summary.contains("\"frames\":3"), "{summary}");

    server.stop.shutdown();
    let report = server.run.join().unwrap().unwrap();
    let fr = &report.metrics.frames;
    let by = |r: SkipReason| fr.skipped_by_reason.get(&r).copied().unwrap_or(0);
    // Frames: a 0..5 (7 headers), c (1, incomplete), d (1, fatal size), e (1, incomplete),
    // g (3).
    assert_eq!(fr.frames_in, 13, "{fr:?}");
    assert_eq!(fr.used, 5, "{fr:?}");
    assert_eq!(by(SkipReason::BadPose), 2);
    assert_eq!(by(SkipReason::UnknownFormat), 1);
    assert_eq!(by(SkipReason::OutOfOrder), 1);
    assert_eq!(by(SkipReason::WrongSize), 2, "short payload and the huge one");
    assert_eq!(by(SkipReason::Incomplete), 2);
    assert_eq!(fr.frames_in, fr.used + fr.skipped + fr.dropped, "{fr:?}");
    let ing = report.metrics.ingest.as_ref().unwrap();
    assert!(ing.connections >= 8, "{ing:?}");
    assert_eq!(ing.streams, 6, "a, c, d, e, f, g");
    assert_eq!(
        ing.refused_connections,
        ing.connections - 6,
        "garbage, busy and retries while c was going: {ing:?}"
    );
    assert_eq!(ing.protocol_errors, 3, "191, huge, kind 42");
    assert_eq!(ing.disconnects, 2, "c and e");
    // Stream g restarted at index 0: its frames were offset past stream a's.
    assert!(report.snapshot.frames_seen > 6, "{}", report.snapshot.frames_seen);
    assert!(out.join("metrics.json").exists());
}

/// Reads the address the `live` binary prints on stderr.
fn spawn_live(out: &Path) -> (std::process::Child, String) {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_matfusion"))
        .args(["live", "--listen", "127.0.0.1:0", "--mesh"])
        .arg(sample().join("mesh.ply"))
        .arg("--out")
        .arg(out)
        .args(["--budget", "full", "--pixel-budget", "3000"])
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    let addr = loop {
        let line = lines.next().expect("live exited before listening").unwrap();
        if let Some(rest) = line.split("listening on ").nth(1) {
            break rest.split_whitespace().next().unwrap().to_string();
        }
    };
    // Keep draining stderr so that the child never blocks on it.
    std::thread::spawn(move || for _ in lines {});
    (child, addr)
}

#[test]
fn a_signal_during_a_stream_writes_the_final_snapshot() {
    let seq = open_sequence(sample()).unwrap();
    let frames: Vec<_> = (0..5).map(|i| frame_of(&seq.read_frame(i).unwrap())).collect();
    for signal in [libc::SIGTERM, libc::SIGINT] {
        let dir = tempfile::tempdir().unwrap();
        let (mut child, addr) = spawn_live(dir.path());
        let mut s = open_stream(&addr, 1);
        for (i, (px, m, k)) in frames.iter().enumerate() {
            s.write_all(&frame_msg(i as u64, m, k, px, None)).unwrap();
            expect_reply(&mut s, i as u64, 0, &[]);
        }
        // SAFETY: kill() with the pid of a child we spawned and still own.
        assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
        expect_bye(&mut s, 2, "");
        let status = child.wait().unwrap();
        assert!(status.success(), "signal {signal}: exit {status:?}");
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("materials.json")).unwrap()).unwrap();
        assert_eq!(m["frames_used"], 5, "signal {signal}");
        let metrics: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("metrics.json")).unwrap()).unwrap();
        assert_eq!(metrics["ingest"]["disconnects"], 1);
        assert_eq!(metrics["frames"]["used"], 5);
        assert!(dir.path().join("albedo.ply").exists());
    }
}

/// Streams `n` frames of 32x24 (every 100th with a non-finite pose) in `mode`, one every
/// `pace`; returns the server's replies counted (queued, dropped, rejected) and the summary.
fn soak_stream(addr: &str, mode: u32, n: u64, pace: Duration) -> ([u64; 3], String) {
    let seq = open_sequence(sample()).unwrap();
    let k = seq.intrinsics().scaled_to(32, 24);
    let poses: Vec<[f64; 16]> = (0..seq.len())
        .map(|i| seq.frame_info(i).unwrap().pose.as_ref().unwrap().to_row_major())
        .collect();
    let mut s = open_stream(addr, mode);
    let mut reader = s.try_clone().unwrap();
    let replies = std::thread::spawn(move || {
        let mut counts = [0u64; 3];
        loop {
            let (kind, status, _, text) = read_msg(&mut reader).unwrap();
            match kind {
                18 => counts[status as usize] += 1,
                19 => return (counts, text),
                _ => panic!("unexpected kind {kind}"),
            }
        }
    });
    let px: Vec<f32> = (0..32 * 24 * 3).map(|i| 0.1 + (i % 7) as f32 * 0.05).collect();
    let start = Instant::now();
    for i in 0..n {
        let mut m = poses[i as usize % poses.len()];
        if i % 100 == 99 {
            m[0] = f64::INFINITY;
        }
        if let Some(wait) = (start + pace * i as u32).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        s.write_all(&frame_msg(i, &m, &k, &px, None)).unwrap();
    }
    s.write_all(&end()).unwrap();
    replies.join().unwrap()
}

#[test]
fn a_soak_of_thousands_of_frames_accounts_for_every_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut opts = PipelineOptions {
        realtime: true,
        ..PipelineOptions::preset(matfusion::pipeline::Budget::Realtime)
    };
    opts.budget.publish_every = 400;
    let server = start(
        dir.path(),
        opts,
        LiveOptions {
            max_streams: Some(2),
            ..Default::default()
        },
    );
    let n = 1500u64;
    // A live stream at 1000 frames per second (the pipeline drops what it cannot take),
    // then a lossless one as fast as the server reads (nothing dropped).
    let (live, live_summary) = soak_stream(&server.addr, 0, n, Duration::from_millis(1));
    let (lossless, lossless_summary) = soak_stream(&server.addr, 1, n, Duration::ZERO);
    for ([queued, dropped, rejected], summary) in [(live, &live_summary), (lossless, &lossless_summary)] {
        assert_eq!(queued + dropped + rejected, n, "{summary}");
        assert_eq!(rejected, 15, "{summary}");
        assert!(summary.contains(&format!("\"queued\":{queued}")), "{summary}");
    }
    assert_eq!(lossless, [n - 15, 0, 15]);
    let report = server.run.join().unwrap().unwrap();
    let f = &report.metrics.frames;
    assert_eq!(f.frames_in, 2 * n);
    assert_eq!(f.used, live[0] + lossless[0], "{f:?}");
    assert_eq!(f.dropped, live[1]);
    assert_eq!(f.skipped_by_reason.get(&SkipReason::BadPose), Some(&30));
    assert_eq!(f.frames_in, f.used + f.skipped + f.dropped, "{f:?}");
    let g = report.metrics.ingest.as_ref().unwrap();
    assert_eq!((g.streams, g.queued, g.dropped), (2, f.used, f.dropped));
    println!(
        "soak: 2 x {n} frames of 32x24; live stream {} used, {} dropped; lossless {} used; {} snapshots, wall {:.1} s",
        live[0], live[1], lossless[0], report.metrics.snapshots, report.metrics.wall_time_s
    );
}
