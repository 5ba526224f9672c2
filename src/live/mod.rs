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
//! **Never waiting on estimation.** On a [`StreamMode::Live`](wire::StreamMode::Live) stream the reader hands a
//! frame to the pipeline with `try_send`; when decode's queue is full the frame is dropped,
//! counted and replied [`ReplyStatus::Dropped`](wire::ReplyStatus::Dropped) (the newest frame is the one dropped, as in
//! a real-time replay). A [`StreamMode::Lossless`](wire::StreamMode::Lossless) stream (a recording replayed as fast as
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

mod send;
mod stream;

use std::io::Write;
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crossbeam_channel::{bounded, unbounded, Sender};

pub use send::{send_sequence, SendFormat, SendOptions, SendReport};

use crate::io::wire::{self, ByeStatus, Kind, Limits, WelcomeStatus};
use crate::mesh::Mesh;
use crate::pipeline::{IngestMetrics, LiveInput, LiveMessage, Pipeline, PipelineOptions, RunReport};
use crate::{Error, Result};
use stream::{read_stream, StreamEnd};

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

    pub(super) fn is_shut(&self) -> bool {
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
pub(super) struct Shared<'a> {
    pub(super) tx: Sender<LiveMessage>,
    pub(super) ingest: &'a Mutex<IngestMetrics>,
    pub(super) shutdown: &'a ShutdownHandle,
    pub(super) opts: &'a LiveOptions,
    /// Whether a producer is streaming.
    pub(super) busy: AtomicBool,
    /// First pipeline index free for the next stream.
    pub(super) next_base: AtomicU64,
    /// Streams ended so far.
    pub(super) ended: AtomicU64,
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

pub(super) fn count(ingest: &Mutex<IngestMetrics>, f: impl FnOnce(&mut IngestMetrics)) {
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
