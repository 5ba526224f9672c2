//! Live input: frames streamed over TCP by a SLAM system (or by `matfusion send`), in the
//! wire format of [`crate::io::wire`] (`docs/wire.md`), into the same pipeline as a replay.
//!
//! ```text
//!  listener ──accept──► connection thread ──[LiveMessage, bounded]──► pipeline (decode → … → publish)
//!  (one producer at a   (reads and validates   try_send (live stream: drop when full)
//!   time; a second one   messages; owns the     or send (lossless stream: TCP back-pressure)
//!   is refused "busy")   stream's counts)  ──► writer thread ──► replies to the producer
//! ```
//!
//! **Ownership.** The accept loop owns the listener and which producer is streaming; a
//! connection thread owns its socket's read half and its stream's frame-index state; a
//! writer thread per connection owns the write half, so that a producer that does not read
//! its replies never blocks the reader. The counts of [`IngestMetrics`] sit behind one
//! mutex that the pipeline reads when the run ends.
//!
//! **Never waiting on estimation.** On a [`StreamMode::Live`] stream the reader hands a
//! frame to the pipeline with `try_send`; when decode's queue is full the frame is dropped,
//! counted and replied [`ReplyStatus::Dropped`] (the newest frame is the one dropped, as in
//! a real-time replay). A [`StreamMode::Lossless`] stream (a recording replayed as fast as
//! possible) blocks instead, and TCP flow control slows its producer.
//!
//! **Robustness.** Every allocation is bounded by what arrived: a payload is read in
//! chunks of at most [`CHUNK`] bytes and a frame's announced size is checked against
//! [`Limits`] before any of it is read. A frame with a bad pose, an unknown format or a
//! payload length that does not match its header is rejected with a reason and the stream
//! goes on; a message that puts the byte stream out of step (bad magic or version, a wrong
//! header size, an unknown kind, an impossible size) closes the connection with a
//! [`ByeStatus::ProtocolError`] naming the problem. A producer that disconnects, mid-frame
//! or not, or stays silent for [`LiveOptions::idle_timeout`], ends its stream; what it sent
//! is published at once ([`LiveMessage::EndOfStream`]) and the server waits for the next
//! producer. [`ShutdownHandle::shutdown`] (SIGINT and SIGTERM in the binary) stops the
//! accept loop and ends the current stream; the pipeline then drains and writes its final
//! snapshot and `metrics.json`.
//!
//! **Frame indices.** The pipeline's index of a frame is the producer's `frame_index` plus
//! the number past the largest index of earlier streams, so that a second producer that
//! starts again from 0 neither repeats keys of the random streams nor goes backwards. For the
//! first stream it is the producer's index itself: the same frames sent with the same seed
//! (losslessly, to a server with [`crate::pipeline::PipelineOptions::realtime`] false) give the
//! materials of an offline replay, bit for bit.

use std::io::{ErrorKind, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, unbounded, Sender, TrySendError};

use crate::io::sequence::SequenceReader;
use crate::io::wire::{
    self, ByeStatus, FrameHeader, FrameProblem, Kind, Limits, PixelFormat, Prefix, Rejection, ReplyStatus, StreamMode,
    WelcomeStatus, MAX_TEXT_LEN, PREFIX_LEN,
};
use crate::mesh::Mesh;
use crate::pipeline::{
    IngestMetrics, LiveInput, LiveMessage, Pacer, Pipeline, PipelineOptions, ReceivedFrame, RunReport, SkipReason,
};
use crate::{Error, Result};

/// Largest piece of a payload read at once (and so the most memory a frame holds before
/// its bytes have arrived).
pub const CHUNK: usize = 1 << 20;

/// Settings of a live server.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    /// Limits on a frame's size.
    pub limits: Limits,
    /// A producer silent for this long (mid-message or between messages) is disconnected.
    pub idle_timeout: Duration,
    /// Stop after this many welcomed streams have ended (`None`: run until shut down).
    /// Connections refused before or at their Hello do not count.
    pub max_streams: Option<u64>,
}

impl Default for LiveOptions {
    fn default() -> Self {
        LiveOptions {
            limits: Limits::default(),
            idle_timeout: Duration::from_secs(30),
            max_streams: None,
        }
    }
}

/// Stops a running server from another thread (a signal handler, a test).
#[derive(Clone, Debug)]
pub struct ShutdownHandle {
    flag: Arc<AtomicBool>,
    addr: SocketAddr,
    current: Arc<Mutex<Option<TcpStream>>>,
}

impl ShutdownHandle {
    /// Stops accepting producers and ends the current stream (its reader sees the end of
    /// input; the producer is told [`ByeStatus::ShuttingDown`]). Returns at once; the
    /// server's [`LiveServer::run`] then returns after the final snapshot is written.
    pub fn shutdown(&self) {
        self.flag.store(true, Ordering::SeqCst);
        if let Ok(mut cur) = self.current.lock() {
            if let Some(s) = cur.take() {
                let _ = s.shutdown(Shutdown::Read);
            }
        }
        self.wake();
    }

    fn is_shut(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }

    /// Unblocks the accept loop (a connection to ourselves, closed at once).
    fn wake(&self) {
        let mut addr = self.addr;
        if addr.ip().is_unspecified() {
            addr.set_ip(if addr.is_ipv4() {
                std::net::Ipv4Addr::LOCALHOST.into()
            } else {
                std::net::Ipv6Addr::LOCALHOST.into()
            });
        }
        let _ = TcpStream::connect_timeout(&addr, Duration::from_secs(1));
    }
}

/// A bound listener, ready to run.
pub struct LiveServer {
    listener: TcpListener,
    shutdown: ShutdownHandle,
    opts: LiveOptions,
}

impl LiveServer {
    /// Binds `addr` (port 0: any free port, see [`Self::local_addr`]).
    pub fn bind(addr: &str, opts: LiveOptions) -> Result<Self> {
        let listener = TcpListener::bind(addr).map_err(|e| Error::Wire {
            peer: addr.to_string(),
            reason: format!("cannot listen: {e}"),
        })?;
        let local = listener.local_addr().map_err(|e| Error::Wire {
            peer: addr.to_string(),
            reason: format!("no local address: {e}"),
        })?;
        Ok(LiveServer {
            listener,
            shutdown: ShutdownHandle {
                flag: Arc::new(AtomicBool::new(false)),
                addr: local,
                current: Arc::new(Mutex::new(None)),
            },
            opts,
        })
    }

    /// The address producers connect to.
    pub fn local_addr(&self) -> SocketAddr {
        self.shutdown.addr
    }

    /// A handle that stops [`Self::run`].
    pub fn shutdown_handle(&self) -> ShutdownHandle {
        self.shutdown.clone()
    }

    /// Serves producers one after another into one pipeline over `mesh`, publishing into
    /// `out`, until shut down or [`LiveOptions::max_streams`] streams have ended; then the
    /// pipeline drains and the final snapshot and `metrics.json` are written. `configure`
    /// gets the replay before it starts (to subscribe to snapshots or progress).
    pub fn run(
        self,
        mesh: Mesh,
        out: &Path,
        opts: PipelineOptions,
        configure: impl FnOnce(&mut Pipeline),
    ) -> Result<RunReport> {
        let ingest = Arc::new(Mutex::new(IngestMetrics::default()));
        let (tx, rx) = bounded::<LiveMessage>(opts.channel_capacity.max(1));
        let mut replay = Pipeline::live(
            LiveInput {
                messages: rx,
                ingest: ingest.clone(),
            },
            mesh,
            out,
            opts,
        );
        configure(&mut replay);
        let LiveServer {
            listener,
            shutdown,
            opts,
        } = self;
        std::thread::scope(|s| {
            let run = std::thread::Builder::new()
                .name("live-pipeline".into())
                .spawn_scoped(s, move || replay.run())
                .map_err(|e| Error::Invalid(format!("spawn pipeline: {e}")))?;
            accept_loop(&listener, &shutdown, &opts, tx, &ingest);
            run.join()
                .map_err(|_| Error::Invalid("the live pipeline panicked".into()))?
        })
    }
}

/// State shared by the accept loop and the connection thread.
struct Shared<'a> {
    tx: Sender<LiveMessage>,
    ingest: &'a Mutex<IngestMetrics>,
    shutdown: &'a ShutdownHandle,
    opts: &'a LiveOptions,
    /// Whether a producer is streaming.
    busy: AtomicBool,
    /// First pipeline index free for the next stream.
    next_base: AtomicU64,
    /// Streams ended so far.
    ended: AtomicU64,
}

fn accept_loop(
    listener: &TcpListener,
    shutdown: &ShutdownHandle,
    opts: &LiveOptions,
    tx: Sender<LiveMessage>,
    ingest: &Mutex<IngestMetrics>,
) {
    let shared = Shared {
        tx,
        ingest,
        shutdown,
        opts,
        busy: AtomicBool::new(false),
        next_base: AtomicU64::new(0),
        ended: AtomicU64::new(0),
    };
    std::thread::scope(|s| {
        for conn in listener.incoming() {
            if shutdown.is_shut() {
                break;
            }
            let stream = match conn {
                Ok(c) => c,
                Err(e) => {
                    log::warn!("live: accept failed: {e}");
                    continue;
                }
            };
            let peer = stream.peer_addr().map_or_else(|_| "?".to_string(), |a| a.to_string());
            count(ingest, |m| m.connections += 1);
            if shared.busy.swap(true, Ordering::SeqCst) {
                log::warn!("live: {peer} refused: another producer is streaming");
                count(ingest, |m| m.refused_connections += 1);
                refuse(
                    stream,
                    "busy: another producer is streaming; connect again when it has finished",
                );
                continue;
            }
            if let Ok(c) = stream.try_clone() {
                if let Ok(mut cur) = shutdown.current.lock() {
                    *cur = Some(c);
                }
            }
            let sh = &shared;
            let spawned = std::thread::Builder::new()
                .name(format!("live-conn-{peer}"))
                .spawn_scoped(s, move || {
                    // Released before the producer hears its Bye, so that a producer that
                    // connects as soon as the previous one has heard it is accepted.
                    let release = || {
                        if let Ok(mut cur) = sh.shutdown.current.lock() {
                            *cur = None;
                        }
                        sh.busy.store(false, Ordering::SeqCst);
                    };
                    // Only streams that were welcomed count towards `max_streams` (not a
                    // probe that connects and says nothing, nor a refused Hello).
                    if !serve(stream, &peer, sh, release) {
                        return;
                    }
                    let ended = sh.ended.fetch_add(1, Ordering::SeqCst) + 1;
                    if sh.opts.max_streams.is_some_and(|m| ended >= m) {
                        sh.shutdown.flag.store(true, Ordering::SeqCst);
                        sh.shutdown.wake();
                    }
                });
            if let Err(e) = spawned {
                log::error!("live: cannot start a connection thread: {e}");
                shared.busy.store(false, Ordering::SeqCst);
            }
        }
    });
    // Every connection thread has ended (the scope joined them): dropping the sender ends
    // the pipeline.
}

fn count(ingest: &Mutex<IngestMetrics>, f: impl FnOnce(&mut IngestMetrics)) {
    if let Ok(mut m) = ingest.lock() {
        f(&mut m);
    }
}

/// Refuses a connection: a Welcome with status refused and the reason, then close.
fn refuse(mut stream: TcpStream, reason: &str) {
    let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
    let msg = wire::encode_message(
        Kind::Welcome,
        &wire::small_header(WelcomeStatus::Refused as u32),
        reason.as_bytes(),
    );
    let _ = stream.write_all(&msg);
    let _ = stream.shutdown(Shutdown::Both);
}

/// Reads exactly `buf.len()` bytes. `Ok(false)`: the stream ended before the first byte;
/// `Err`: it ended (or timed out, or failed) after some of them, in words.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::result::Result<bool, String> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) if got == 0 => return Ok(false),
            Ok(0) => return Err(format!("connection closed after {got} of {} bytes", buf.len())),
            Ok(n) => got += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                return Err("idle too long: timed out".into())
            }
            Err(e) => return Err(format!("read failed: {e}")),
        }
    }
    Ok(true)
}

fn bytes_in(sh: &Shared, n: usize) {
    count(sh.ingest, |m| m.bytes_in += n as u64);
}

/// Reads `len` bytes in chunks into a vector that grows only as they arrive.
fn read_payload(r: &mut impl Read, len: u64, keep: bool, sh: &Shared) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut scratch = Vec::new();
    let mut left = len;
    while left > 0 {
        let n = left.min(CHUNK as u64) as usize;
        let buf = if keep {
            let at = out.len();
            out.resize(at + n, 0);
            &mut out[at..]
        } else {
            scratch.resize(n, 0);
            &mut scratch[..]
        };
        match read_full(r, buf) {
            Ok(true) => {}
            Ok(false) => return Err(format!("connection closed with {left} of {len} payload bytes missing")),
            Err(why) => return Err(format!("{why} ({left} of {len} payload bytes missing)")),
        }
        bytes_in(sh, n);
        left -= n as u64;
    }
    Ok(out)
}

/// One producer's stream, from its Hello to its End (or whatever ends it). `release` frees
/// the producer slot; it is called once the stream's frames are all handed to the pipeline,
/// before the last reply. Returns whether the stream was welcomed.
fn serve(stream: TcpStream, peer: &str, sh: &Shared, release: impl FnOnce()) -> bool {
    let _ = stream.set_read_timeout(Some(sh.opts.idle_timeout));
    let _ = stream.set_nodelay(true);
    let Ok(write_half) = stream.try_clone() else {
        log::warn!("live: {peer}: cannot clone the socket");
        release();
        return false;
    };
    let (reply_tx, reply_rx) = unbounded::<Vec<u8>>();
    let writer = std::thread::Builder::new().name("live-writer".into()).spawn(move || {
        let mut w = write_half;
        let _ = w.set_write_timeout(Some(Duration::from_secs(30)));
        for msg in reply_rx {
            if w.write_all(&msg).is_err() {
                break;
            }
        }
        let _ = w.flush();
        let _ = w.shutdown(Shutdown::Write);
    });
    let mut reader = std::io::BufReader::with_capacity(64 * 1024, stream);
    let outcome = read_stream(&mut reader, peer, sh, &reply_tx);
    let (status, text, accepted) = match outcome {
        StreamEnd::Done { summary } => (ByeStatus::Done, summary, true),
        StreamEnd::Refused(reason) => {
            count(sh.ingest, |m| m.refused_connections += 1);
            (ByeStatus::ProtocolError, reason, false)
        }
        StreamEnd::Protocol(reason) => {
            log::warn!("live: {peer}: protocol error, closing: {reason}");
            count(sh.ingest, |m| m.protocol_errors += 1);
            (ByeStatus::ProtocolError, reason, true)
        }
        StreamEnd::Disconnected(reason) => {
            let status = if sh.shutdown.is_shut() {
                ByeStatus::ShuttingDown
            } else {
                ByeStatus::ProtocolError
            };
            log::info!("live: {peer}: stream ended without End: {reason}");
            count(sh.ingest, |m| m.disconnects += 1);
            (status, reason, true)
        }
    };
    if accepted {
        // Publish what this stream brought before the next producer may start.
        let _ = sh.tx.send(LiveMessage::EndOfStream);
    }
    release();
    if !accepted {
        let _ = reply_tx.send(wire::encode_message(
            Kind::Welcome,
            &wire::small_header(WelcomeStatus::Refused as u32),
            text.as_bytes(),
        ));
    }
    let _ = reply_tx.send(wire::encode_message(
        Kind::Bye,
        &wire::small_header(status as u32),
        text.as_bytes(),
    ));
    drop(reply_tx);
    if let Ok(w) = writer {
        let _ = w.join();
    }
    accepted
}

enum StreamEnd {
    /// End received; the summary (JSON) for the Bye.
    Done { summary: String },
    /// The Hello was not acceptable (nothing was streamed).
    Refused(String),
    /// A message put the byte stream out of step.
    Protocol(String),
    /// Disconnect, timeout, shutdown.
    Disconnected(String),
}

#[derive(Default)]
struct StreamCounts {
    frames: u64,
    queued: u64,
    dropped: u64,
    rejected: u64,
}

fn problem_reason(p: FrameProblem) -> SkipReason {
    match p {
        FrameProblem::BadPose => SkipReason::BadPose,
        FrameProblem::WrongSize => SkipReason::WrongSize,
        FrameProblem::UnknownFormat => SkipReason::UnknownFormat,
        FrameProblem::OutOfOrder => SkipReason::OutOfOrder,
    }
}

fn read_prefix(r: &mut impl Read, sh: &Shared) -> std::result::Result<Option<[u8; PREFIX_LEN]>, String> {
    let mut b = [0u8; PREFIX_LEN];
    match read_full(r, &mut b)? {
        false => Ok(None),
        true => {
            bytes_in(sh, PREFIX_LEN);
            Ok(Some(b))
        }
    }
}

fn read_stream(r: &mut impl Read, peer: &str, sh: &Shared, replies: &Sender<Vec<u8>>) -> StreamEnd {
    // Hello.
    let first = match read_prefix(r, sh) {
        Ok(Some(b)) => b,
        Ok(None) => return StreamEnd::Refused("connection closed before Hello".into()),
        Err(w) => return StreamEnd::Refused(format!("before Hello: {w}")),
    };
    let (kind, p) = match Prefix::parse(&first) {
        Ok(x) => x,
        Err(Rejection::Fatal(w) | Rejection::Frame(_, w)) => return StreamEnd::Refused(w),
    };
    if kind != Kind::Hello {
        return StreamEnd::Refused(format!("the first message must be Hello, got {kind:?}"));
    }
    if p.payload_len > MAX_TEXT_LEN {
        return StreamEnd::Refused(format!(
            "Hello payload of {} bytes (at most {MAX_TEXT_LEN})",
            p.payload_len
        ));
    }
    let mut head = [0u8; wire::SMALL_HEADER_LEN];
    match read_full(r, &mut head) {
        Ok(true) => bytes_in(sh, head.len()),
        _ => return StreamEnd::Refused("connection closed inside Hello".into()),
    }
    let name = match read_payload(r, p.payload_len, true, sh) {
        Ok(b) => String::from_utf8_lossy(&b).into_owned(),
        Err(w) => return StreamEnd::Refused(format!("inside Hello: {w}")),
    };
    let mode = match wire::parse_small_header(&head) {
        0 => StreamMode::Live,
        1 => StreamMode::Lossless,
        m => return StreamEnd::Refused(format!("unknown stream mode {m} (0 live, 1 lossless)")),
    };
    if sh.shutdown.is_shut() {
        return StreamEnd::Refused("the server is shutting down".into());
    }
    count(sh.ingest, |m| m.streams += 1);
    log::info!("live: {peer}: stream from {name:?} ({mode:?})");
    let _ = replies.send(wire::encode_message(
        Kind::Welcome,
        &wire::small_header(WelcomeStatus::Accepted as u32),
        format!("matfusion {} wire v{}", env!("CARGO_PKG_VERSION"), wire::VERSION).as_bytes(),
    ));

    let base = sh.next_base.load(Ordering::SeqCst);
    let mut last_index: Option<u64> = None;
    let mut c = StreamCounts::default();
    let end_of_stream = |last: Option<u64>| {
        if let Some(l) = last {
            sh.next_base
                .fetch_max(base.saturating_add(l).saturating_add(1), Ordering::SeqCst);
        }
    };
    let reply = |i: u64, st: ReplyStatus, why: &str| {
        let _ = replies.send(wire::frame_reply(i, st, why));
    };
    loop {
        let b = match read_prefix(r, sh) {
            Ok(Some(b)) => b,
            Ok(None) => {
                end_of_stream(last_index);
                return StreamEnd::Disconnected("connection closed without End".into());
            }
            Err(w) => {
                end_of_stream(last_index);
                return StreamEnd::Disconnected(w);
            }
        };
        let (kind, p) = match Prefix::parse(&b) {
            Ok(x) => x,
            Err(Rejection::Fatal(w) | Rejection::Frame(_, w)) => {
                end_of_stream(last_index);
                return StreamEnd::Protocol(w);
            }
        };
        match kind {
            Kind::End => {
                end_of_stream(last_index);
                if p.payload_len != 0 {
                    return StreamEnd::Protocol(format!("End with a payload of {} bytes", p.payload_len));
                }
                let summary = serde_json::json!({
                    "frames": c.frames, "queued": c.queued, "dropped": c.dropped, "rejected": c.rejected,
                })
                .to_string();
                return StreamEnd::Done { summary };
            }
            Kind::Frame => {}
            other => {
                end_of_stream(last_index);
                return StreamEnd::Protocol(format!("a client may not send {other:?} here"));
            }
        }
        let mut hb = [0u8; wire::FRAME_HEADER_LEN];
        match read_full(r, &mut hb) {
            Ok(true) => bytes_in(sh, hb.len()),
            Ok(false) | Err(_) => {
                end_of_stream(last_index);
                count(sh.ingest, |m| {
                    m.frames_in += 1;
                    *m.rejected.entry(SkipReason::Incomplete).or_default() += 1;
                });
                return StreamEnd::Disconnected("connection closed inside a frame header".into());
            }
        }
        let Some(h) = FrameHeader::parse(&hb) else {
            end_of_stream(last_index);
            return StreamEnd::Protocol("frame header unreadable".into());
        };
        c.frames += 1;
        count(sh.ingest, |m| m.frames_in += 1);
        let checked = h
            .validate(p.payload_len, &sh.opts.limits)
            .and_then(|v| match last_index {
                Some(l) if h.frame_index <= l => Err(Rejection::Frame(
                    FrameProblem::OutOfOrder,
                    format!("frame {}: index not above the previous frame's {l}", h.frame_index),
                )),
                _ => Ok(v),
            });
        let valid = match checked {
            Ok(v) => v,
            Err(Rejection::Fatal(w)) => {
                end_of_stream(last_index);
                count(sh.ingest, |m| {
                    *m.rejected.entry(SkipReason::WrongSize).or_default() += 1
                });
                return StreamEnd::Protocol(w);
            }
            Err(Rejection::Frame(problem, why)) => {
                // Read past the payload (bounded by the limit, checked by validate) and go on.
                if let Err(w) = read_payload(r, p.payload_len, false, sh) {
                    end_of_stream(last_index);
                    count(sh.ingest, |m| {
                        *m.rejected.entry(SkipReason::Incomplete).or_default() += 1
                    });
                    return StreamEnd::Disconnected(w);
                }
                log::warn!("live: {peer}: {why}");
                c.rejected += 1;
                count(sh.ingest, |m| {
                    *m.rejected.entry(problem_reason(problem)).or_default() += 1
                });
                reply(h.frame_index, ReplyStatus::Rejected, &why);
                continue;
            }
        };
        let payload = match read_payload(r, p.payload_len, true, sh) {
            Ok(b) => b,
            Err(w) => {
                end_of_stream(last_index);
                count(sh.ingest, |m| {
                    *m.rejected.entry(SkipReason::Incomplete).or_default() += 1
                });
                return StreamEnd::Disconnected(format!("frame {}: {w}", h.frame_index));
            }
        };
        last_index = Some(h.frame_index);
        let msg = LiveMessage::Frame(Box::new(ReceivedFrame {
            index: base.saturating_add(h.frame_index),
            header: valid,
            payload,
            received_at: Instant::now(),
        }));
        let sent = match mode {
            StreamMode::Live => match sh.tx.try_send(msg) {
                Ok(()) => Ok(true),
                Err(TrySendError::Full(_)) => Ok(false),
                Err(TrySendError::Disconnected(_)) => Err(()),
            },
            StreamMode::Lossless => sh.tx.send(msg).map(|_| true).map_err(|_| ()),
        };
        match sent {
            Ok(true) => {
                c.queued += 1;
                count(sh.ingest, |m| m.queued += 1);
                reply(h.frame_index, ReplyStatus::Queued, "");
            }
            Ok(false) => {
                c.dropped += 1;
                count(sh.ingest, |m| m.dropped += 1);
                reply(h.frame_index, ReplyStatus::Dropped, "pipeline behind: frame dropped");
            }
            Err(()) => {
                end_of_stream(last_index);
                return StreamEnd::Protocol("the estimation pipeline has stopped".into());
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// The client side: `matfusion send`.

/// Pixel format `send` uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SendFormat {
    /// Half floats when every value of the frame is a half (exact), else single floats.
    #[default]
    Auto,
    /// Always half floats (values that are not halves are rounded).
    F16,
    /// Always single floats.
    F32,
    /// 8-bit sRGB (lossy; what an LDR camera sends).
    Srgb8,
}

/// Settings of [`send_sequence`].
#[derive(Clone, Debug, Default)]
pub struct SendOptions {
    /// Release frames at their capture times and ask for a live stream (the server drops
    /// frames it cannot take). Otherwise as fast as the server takes them, lossless.
    pub realtime: bool,
    /// Pixel format.
    pub format: SendFormat,
    /// Send only the first N frames.
    pub max_frames: Option<usize>,
    /// Decode every frame before streaming (so that file decoding does not limit the rate).
    pub preload: bool,
    /// Name in the Hello.
    pub name: String,
}

/// What [`send_sequence`] did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SendReport {
    /// Frames sent.
    pub sent: u64,
    /// Frames of the sequence not sent (no pose, unreadable file), with reasons logged.
    pub not_sent: u64,
    /// Frames the server queued.
    pub queued: u64,
    /// Frames the server dropped.
    pub dropped: u64,
    /// Frames the server rejected.
    pub rejected: u64,
    /// Bytes written.
    pub bytes: u64,
    /// Seconds from the first frame sent to the server's Bye.
    pub seconds: f64,
    /// Frames sent per second.
    pub frames_per_second: f64,
    /// The server's summary of the stream (its Bye payload).
    pub server_summary: String,
}

/// A server message: kind, header, payload.
type Reply = (Kind, Vec<u8>, Vec<u8>);

/// Reads one message (prefix, header, payload of at most [`MAX_TEXT_LEN`]) from a server.
fn read_reply(r: &mut impl Read) -> std::result::Result<Option<Reply>, String> {
    let mut b = [0u8; PREFIX_LEN];
    match read_full(r, &mut b) {
        Ok(false) => return Ok(None),
        Ok(true) => {}
        Err(w) => return Err(w),
    }
    let (kind, p) = Prefix::parse(&b).map_err(|e| match e {
        Rejection::Fatal(w) | Rejection::Frame(_, w) => w,
    })?;
    if p.payload_len > MAX_TEXT_LEN {
        return Err(format!("reply payload of {} bytes", p.payload_len));
    }
    let mut head = vec![0u8; p.header_len as usize];
    let mut payload = vec![0u8; p.payload_len as usize];
    for buf in [&mut head, &mut payload] {
        match read_full(r, buf) {
            Ok(true) => {}
            Ok(false) if buf.is_empty() => {}
            _ => return Err("connection closed inside a reply".into()),
        }
    }
    Ok(Some((kind, head, payload)))
}

/// Streams `seq` to a live server at `addr` the way a live system would: Hello, one Frame
/// per frame (with the sequence's index, timestamp, pose and intrinsics), End; then waits
/// for the server's Bye. Fails when the server refuses the stream or the connection breaks.
pub fn send_sequence(seq: &dyn SequenceReader, addr: &str, opts: &SendOptions) -> Result<SendReport> {
    let werr = |reason: String| Error::Wire {
        peer: addr.to_string(),
        reason,
    };
    let stream = TcpStream::connect(addr).map_err(|e| werr(format!("cannot connect: {e}")))?;
    let _ = stream.set_nodelay(true);
    let mut read_half = stream.try_clone().map_err(|e| werr(format!("socket: {e}")))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, stream);
    let mode = if opts.realtime {
        StreamMode::Live
    } else {
        StreamMode::Lossless
    };
    let hello = wire::encode_message(Kind::Hello, &wire::small_header(mode as u32), opts.name.as_bytes());
    w.write_all(&hello)
        .and_then(|_| w.flush())
        .map_err(|e| werr(format!("sending Hello: {e}")))?;
    match read_reply(&mut read_half).map_err(werr)? {
        Some((Kind::Welcome, h, p)) if wire::parse_small_header(&h) == WelcomeStatus::Accepted as u32 => {
            log::info!("send: server says {:?}", String::from_utf8_lossy(&p));
        }
        Some((Kind::Welcome, _, p)) | Some((Kind::Bye, _, p)) => {
            return Err(werr(format!("stream refused: {}", String::from_utf8_lossy(&p))))
        }
        Some((k, _, _)) => return Err(werr(format!("expected Welcome, got {k:?}"))),
        None => return Err(werr("server closed the connection before Welcome".into())),
    }
    // Replies are read on their own thread, so that the server never waits on us.
    let replies = std::thread::spawn(move || {
        let mut rep = SendReport::default();
        loop {
            match read_reply(&mut read_half) {
                Ok(Some((Kind::FrameReply, h, p))) => match wire::parse_frame_reply(&h) {
                    Some((_, 0)) => rep.queued += 1,
                    Some((_, 1)) => rep.dropped += 1,
                    Some((i, _)) => {
                        rep.rejected += 1;
                        log::warn!("send: frame {i} rejected: {}", String::from_utf8_lossy(&p));
                    }
                    None => {}
                },
                Ok(Some((Kind::Bye, _, p))) => {
                    rep.server_summary = String::from_utf8_lossy(&p).into_owned();
                    return Ok(rep);
                }
                Ok(Some(_)) => {}
                Ok(None) => return Err("server closed the connection before Bye".to_string()),
                Err(e) => return Err(e),
            }
        }
    });
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    let mut preloaded = if opts.preload {
        (0..n).map(|i| seq.read_frame(i)).collect::<Vec<_>>()
    } else {
        Vec::new()
    }
    .into_iter();
    let mut rep_sent = 0u64;
    let mut not_sent = 0u64;
    let mut bytes = hello.len() as u64;
    let start = Instant::now();
    let pacer = Pacer::start(seq.frame_info(0).map_or(0.0, |f| f.timestamp));
    let mut write_err = None;
    for i in 0..n {
        if opts.realtime {
            if let Some(info) = seq.frame_info(i) {
                pacer.wait_for(info.timestamp);
            }
        }
        let frame = if opts.preload {
            preloaded
                .next()
                .unwrap_or_else(|| Err(Error::Invalid(format!("frame {i} not preloaded"))))
        } else {
            seq.read_frame(i)
        };
        let frame = match frame {
            Ok(f) => f,
            Err(e) => {
                log::warn!("send: frame {i} not sent: {e}");
                not_sent += 1;
                continue;
            }
        };
        let pf = match opts.format {
            SendFormat::Auto if wire::fits_half(&frame.image) => PixelFormat::RgbF16,
            SendFormat::Auto | SendFormat::F32 => PixelFormat::RgbF32,
            SendFormat::F16 => PixelFormat::RgbF16,
            SendFormat::Srgb8 => PixelFormat::Rgb8Srgb,
        };
        let depth = frame
            .depth
            .as_ref()
            .filter(|d| d.width == frame.image.width && d.height == frame.image.height);
        let df = if depth.is_some() {
            wire::DepthFormat::F32Metres
        } else {
            wire::DepthFormat::None
        };
        let header = wire::frame_header(frame.index, frame.timestamp, &frame.pose, &frame.intrinsics, pf, df);
        let payload = wire::encode_payload(&frame.image, pf, depth);
        let p = Prefix {
            kind: Kind::Frame as u16,
            header_len: wire::FRAME_HEADER_LEN as u32,
            payload_len: payload.len() as u64,
        };
        let r = w
            .write_all(&p.encode())
            .and_then(|_| w.write_all(&header.encode()))
            .and_then(|_| w.write_all(&payload))
            .and_then(|_| w.flush());
        if let Err(e) = r {
            write_err = Some(format!("sending frame {i}: {e}"));
            break;
        }
        bytes += (PREFIX_LEN + wire::FRAME_HEADER_LEN + payload.len()) as u64;
        rep_sent += 1;
    }
    if write_err.is_none() {
        let end = wire::encode_message(Kind::End, &[], &[]);
        if let Err(e) = w.write_all(&end).and_then(|_| w.flush()) {
            write_err = Some(format!("sending End: {e}"));
        }
        bytes += end.len() as u64;
    }
    let got = replies.join().map_err(|_| werr("reply reader panicked".into()))?;
    let seconds = start.elapsed().as_secs_f64();
    let mut rep = match (got, write_err) {
        (Ok(r), None) => r,
        (Ok(r), Some(e)) => return Err(werr(format!("{e}; server said {}", r.server_summary))),
        (Err(e), Some(w)) => return Err(werr(format!("{w}; {e}"))),
        (Err(e), None) => return Err(werr(e)),
    };
    rep.sent = rep_sent;
    rep.not_sent = not_sent;
    rep.bytes = bytes;
    rep.seconds = seconds;
    rep.frames_per_second = rep_sent as f64 / seconds.max(1e-9);
    Ok(rep)
}
