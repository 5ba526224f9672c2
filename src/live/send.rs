//! The client side, `matfusion send`: a recorded sequence streamed to a live server the way
//! a live system would, losslessly or at the sequence's frame rate.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Instant;

use super::stream::read_full;
use crate::frame::Frame;
use crate::io::sequence::SequenceReader;
use crate::io::wire::{
    self, Kind, PixelFormat, Prefix, Rejection, StreamMode, WelcomeStatus, MAX_TEXT_LEN, PREFIX_LEN,
};
use crate::pipeline::Pacer;
use crate::{Error, Result};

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
    let (mut w, read_half, hello_len) = open_stream(addr, opts).map_err(werr)?;
    let replies = spawn_reply_reader(read_half);
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    let mut preloaded = if opts.preload {
        (0..n).map(|i| seq.read_frame(i)).collect::<Vec<_>>()
    } else {
        Vec::new()
    }
    .into_iter();
    let mut rep_sent = 0u64;
    let mut not_sent = 0u64;
    let mut bytes = hello_len;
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
        match write_frame(&mut w, &frame, opts.format) {
            Ok(n) => bytes += n,
            Err(e) => {
                write_err = Some(format!("sending frame {i}: {e}"));
                break;
            }
        }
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

/// Connects to `addr`, sends the Hello and waits for the Welcome: the buffered write half,
/// the read half, and the Hello's size in bytes. Errors in words (the caller names the peer).
fn open_stream(
    addr: &str,
    opts: &SendOptions,
) -> std::result::Result<(std::io::BufWriter<TcpStream>, TcpStream, u64), String> {
    let stream = TcpStream::connect(addr).map_err(|e| format!("cannot connect: {e}"))?;
    let _ = stream.set_nodelay(true);
    let mut read_half = stream.try_clone().map_err(|e| format!("socket: {e}"))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, stream);
    let mode = if opts.realtime {
        StreamMode::Live
    } else {
        StreamMode::Lossless
    };
    let hello = wire::encode_message(Kind::Hello, &wire::small_header(mode as u32), opts.name.as_bytes());
    w.write_all(&hello)
        .and_then(|_| w.flush())
        .map_err(|e| format!("sending Hello: {e}"))?;
    match read_reply(&mut read_half)? {
        Some((Kind::Welcome, h, p)) if wire::parse_small_header(&h) == WelcomeStatus::Accepted as u32 => {
            log::info!("send: server says {:?}", String::from_utf8_lossy(&p));
        }
        Some((Kind::Welcome, _, p)) | Some((Kind::Bye, _, p)) => {
            return Err(format!("stream refused: {}", String::from_utf8_lossy(&p)))
        }
        Some((k, _, _)) => return Err(format!("expected Welcome, got {k:?}")),
        None => return Err("server closed the connection before Welcome".into()),
    }
    Ok((w, read_half, hello.len() as u64))
}

/// Reads the server's replies on a thread of their own (so that the server never waits on
/// us) until its Bye: the counts of queued, dropped and rejected frames, and its summary.
fn spawn_reply_reader(mut read_half: TcpStream) -> std::thread::JoinHandle<std::result::Result<SendReport, String>> {
    std::thread::spawn(move || {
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
    })
}

/// Writes one frame message (prefix, header, payload in `format`, depth when the frame has
/// a map of its size) and flushes; returns the bytes written.
fn write_frame(w: &mut impl Write, frame: &Frame, format: SendFormat) -> std::io::Result<u64> {
    let pf = match format {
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
    w.write_all(&p.encode())?;
    w.write_all(&header.encode())?;
    w.write_all(&payload)?;
    w.flush()?;
    Ok((PREFIX_LEN + wire::FRAME_HEADER_LEN + payload.len()) as u64)
}
