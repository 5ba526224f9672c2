//! The reader side of one producer's stream: its Hello, then frame headers and payloads
//! read in bounded chunks, validated, and handed to the pipeline (or rejected with a reason
//! and read past), until its End, a protocol error, a disconnect or a timeout.

use std::io::{ErrorKind, Read};
use std::sync::atomic::Ordering;
use std::time::Instant;

use crossbeam_channel::{Sender, TrySendError};

use super::{count, Shared, CHUNK};
use crate::io::wire::{
    self, FrameHeader, FrameProblem, Kind, Prefix, Rejection, ReplyStatus, StreamMode, WelcomeStatus, MAX_TEXT_LEN,
    PREFIX_LEN,
};
use crate::pipeline::{LiveMessage, ReceivedFrame, SkipReason};

/// Reads exactly `buf.len()` bytes. `Ok(false)`: the stream ended before the first byte;
/// `Err`: it ended (or timed out, or failed) after some of them, in words.
pub(super) fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::result::Result<bool, String> {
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
pub(super) enum StreamEnd {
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

/// One producer's stream on the reader side: its Hello, then its frames until its End or
/// whatever ends it.
pub(super) fn read_stream(r: &mut impl Read, peer: &str, sh: &Shared, replies: &Sender<Vec<u8>>) -> StreamEnd {
    let mode = match read_hello(r, peer, sh, replies) {
        Ok(m) => m,
        Err(end) => return end,
    };
    let mut st = Stream {
        base: sh.next_base.load(Ordering::SeqCst),
        last_index: None,
        counts: StreamCounts::default(),
        mode,
    };
    let end = loop {
        if let Err(end) = st.next_message(r, peer, sh, replies) {
            break end;
        }
    };
    // The next stream's frames are numbered past this one's.
    if let Some(l) = st.last_index {
        sh.next_base
            .fetch_max(st.base.saturating_add(l).saturating_add(1), Ordering::SeqCst);
    }
    end
}

/// Reads and answers the Hello: the stream's mode, or why it is refused.
fn read_hello(
    r: &mut impl Read,
    peer: &str,
    sh: &Shared,
    replies: &Sender<Vec<u8>>,
) -> std::result::Result<StreamMode, StreamEnd> {
    let first = match read_prefix(r, sh) {
        Ok(Some(b)) => b,
        Ok(None) => return Err(StreamEnd::Refused("connection closed before Hello".into())),
        Err(w) => return Err(StreamEnd::Refused(format!("before Hello: {w}"))),
    };
    let (kind, p) = match Prefix::parse(&first) {
        Ok(x) => x,
        Err(Rejection::Fatal(w) | Rejection::Frame(_, w)) => return Err(StreamEnd::Refused(w)),
    };
    if kind != Kind::Hello {
        return Err(StreamEnd::Refused(format!(
            "the first message must be Hello, got {kind:?}"
        )));
    }
    if p.payload_len > MAX_TEXT_LEN {
        return Err(StreamEnd::Refused(format!(
            "Hello payload of {} bytes (at most {MAX_TEXT_LEN})",
            p.payload_len
        )));
    }
    let mut head = [0u8; wire::SMALL_HEADER_LEN];
    match read_full(r, &mut head) {
        Ok(true) => bytes_in(sh, head.len()),
        _ => return Err(StreamEnd::Refused("connection closed inside Hello".into())),
    }
    let name = match read_payload(r, p.payload_len, true, sh) {
        Ok(b) => String::from_utf8_lossy(&b).into_owned(),
        Err(w) => return Err(StreamEnd::Refused(format!("inside Hello: {w}"))),
    };
    let mode = match wire::parse_small_header(&head) {
        0 => StreamMode::Live,
        1 => StreamMode::Lossless,
        m => {
            return Err(StreamEnd::Refused(format!(
                "unknown stream mode {m} (0 live, 1 lossless)"
            )))
        }
    };
    if sh.shutdown.is_shut() {
        return Err(StreamEnd::Refused("the server is shutting down".into()));
    }
    count(sh.ingest, |m| m.streams += 1);
    log::info!("live: {peer}: stream from {name:?} ({mode:?})");
    let _ = replies.send(wire::encode_message(
        Kind::Welcome,
        &wire::small_header(WelcomeStatus::Accepted as u32),
        format!("matfusion {} wire v{}", env!("CARGO_PKG_VERSION"), wire::VERSION).as_bytes(),
    ));
    Ok(mode)
}

/// A welcomed stream's state on the reader side.
struct Stream {
    /// Added to the producer's frame indices (module docs, "Frame indices").
    base: u64,
    /// The producer's index of the last frame handed to the pipeline.
    last_index: Option<u64>,
    counts: StreamCounts,
    mode: StreamMode,
}

/// Counts a frame the stream ended inside of, or that put the stream out of step.
fn rejected(sh: &Shared, reason: SkipReason) {
    count(sh.ingest, |m| *m.rejected.entry(reason).or_default() += 1);
}

impl Stream {
    /// Reads the next message: `Ok` to go on, `Err` with how the stream ended.
    fn next_message(
        &mut self,
        r: &mut impl Read,
        peer: &str,
        sh: &Shared,
        replies: &Sender<Vec<u8>>,
    ) -> std::result::Result<(), StreamEnd> {
        let b = match read_prefix(r, sh) {
            Ok(Some(b)) => b,
            Ok(None) => return Err(StreamEnd::Disconnected("connection closed without End".into())),
            Err(w) => return Err(StreamEnd::Disconnected(w)),
        };
        let (kind, p) = match Prefix::parse(&b) {
            Ok(x) => x,
            Err(Rejection::Fatal(w) | Rejection::Frame(_, w)) => return Err(StreamEnd::Protocol(w)),
        };
        match kind {
            Kind::End if p.payload_len != 0 => Err(StreamEnd::Protocol(format!(
                "End with a payload of {} bytes",
                p.payload_len
            ))),
            Kind::End => {
                let c = &self.counts;
                let summary = serde_json::json!({
                    "frames": c.frames, "queued": c.queued, "dropped": c.dropped, "rejected": c.rejected,
                })
                .to_string();
                Err(StreamEnd::Done { summary })
            }
            Kind::Frame => self.frame(r, p.payload_len, peer, sh, replies),
            other => Err(StreamEnd::Protocol(format!("a client may not send {other:?} here"))),
        }
    }

    /// Reads one frame's header and payload (its prefix read) and hands it to the pipeline,
    /// or rejects it and reads past its payload.
    fn frame(
        &mut self,
        r: &mut impl Read,
        payload_len: u64,
        peer: &str,
        sh: &Shared,
        replies: &Sender<Vec<u8>>,
    ) -> std::result::Result<(), StreamEnd> {
        let reply = |i: u64, st: ReplyStatus, why: &str| {
            let _ = replies.send(wire::frame_reply(i, st, why));
        };
        let mut hb = [0u8; wire::FRAME_HEADER_LEN];
        match read_full(r, &mut hb) {
            Ok(true) => bytes_in(sh, hb.len()),
            Ok(false) | Err(_) => {
                count(sh.ingest, |m| m.frames_in += 1);
                rejected(sh, SkipReason::Incomplete);
                return Err(StreamEnd::Disconnected(
                    "connection closed inside a frame header".into(),
                ));
            }
        }
        let Some(h) = FrameHeader::parse(&hb) else {
            return Err(StreamEnd::Protocol("frame header unreadable".into()));
        };
        self.counts.frames += 1;
        count(sh.ingest, |m| m.frames_in += 1);
        let checked = h
            .validate(payload_len, &sh.opts.limits)
            .and_then(|v| match self.last_index {
                Some(l) if h.frame_index <= l => Err(Rejection::Frame(
                    FrameProblem::OutOfOrder,
                    format!("frame {}: index not above the previous frame's {l}", h.frame_index),
                )),
                _ => Ok(v),
            });
        let valid = match checked {
            Ok(v) => v,
            Err(Rejection::Fatal(w)) => {
                rejected(sh, SkipReason::WrongSize);
                return Err(StreamEnd::Protocol(w));
            }
            Err(Rejection::Frame(problem, why)) => {
                // Read past the payload (bounded by the limit, checked by validate) and go on.
                if let Err(w) = read_payload(r, payload_len, false, sh) {
                    rejected(sh, SkipReason::Incomplete);
                    return Err(StreamEnd::Disconnected(w));
                }
                log::warn!("live: {peer}: {why}");
                self.counts.rejected += 1;
                rejected(sh, problem_reason(problem));
                reply(h.frame_index, ReplyStatus::Rejected, &why);
                return Ok(());
            }
        };
        let payload = match read_payload(r, payload_len, true, sh) {
            Ok(b) => b,
            Err(w) => {
                rejected(sh, SkipReason::Incomplete);
                return Err(StreamEnd::Disconnected(format!("frame {}: {w}", h.frame_index)));
            }
        };
        self.last_index = Some(h.frame_index);
        let msg = LiveMessage::Frame(Box::new(ReceivedFrame {
            index: self.base.saturating_add(h.frame_index),
            header: valid,
            payload,
            received_at: Instant::now(),
        }));
        let sent = match self.mode {
            StreamMode::Live => match sh.tx.try_send(msg) {
                Ok(()) => Ok(true),
                Err(TrySendError::Full(_)) => Ok(false),
                Err(TrySendError::Disconnected(_)) => Err(()),
            },
            StreamMode::Lossless => sh.tx.send(msg).map(|_| true).map_err(|_| ()),
        };
        match sent {
            Ok(true) => {
                self.counts.queued += 1;
                count(sh.ingest, |m| m.queued += 1);
                reply(h.frame_index, ReplyStatus::Queued, "");
                Ok(())
            }
            Ok(false) => {
                self.counts.dropped += 1;
                count(sh.ingest, |m| m.dropped += 1);
                reply(h.frame_index, ReplyStatus::Dropped, "pipeline behind: frame dropped");
                Ok(())
            }
            Err(()) => Err(StreamEnd::Protocol("the estimation pipeline has stopped".into())),
        }
    }
}
