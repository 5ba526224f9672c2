//! The live wire format, version 1: how a SLAM system streams frames to `matfusion live`.
//! The specification, with a worked byte layout, is `docs/wire.md`; this module is its one
//! implementation in the crate (the Python client in `replay/client/` is the other).
//!
//! Every message is a fixed 20-byte [`Prefix`] (magic `MFLV`, version, kind, header
//! length, payload length; little-endian), a kind-specific fixed header, then a payload.
//! Client to server: [`Kind::Hello`] (once, first), [`Kind::Frame`] (header
//! [`FrameHeader`], payload the pixels then the optional depth), [`Kind::End`]. Server to
//! client: [`Kind::Welcome`], one [`Kind::FrameReply`] per frame (queued, dropped or
//! rejected with a reason) and [`Kind::Bye`] (the stream's summary, or why the server
//! closes the connection).
//!
//! Nothing here touches a socket: parsing and encoding are over byte slices, and
//! [`decode_frame`] turns a received frame into the crate's [`Frame`] the way the file
//! readers do (linear radiance; saturated, non-finite and negative pixels flagged).

use crate::camera::{Intrinsics, Pose};
use crate::frame::{pixel_flags, DepthMap, Frame, HdrImage};
use crate::Rgb;

/// The 4 bytes every message starts with.
pub const MAGIC: [u8; 4] = *b"MFLV";
/// The version this crate speaks.
pub const VERSION: u16 = 1;
/// Bytes of a message prefix.
pub const PREFIX_LEN: usize = 20;
/// Bytes of a [`Kind::Frame`] header.
pub const FRAME_HEADER_LEN: usize = 192;
/// Bytes of the [`Kind::Hello`], [`Kind::Welcome`] and [`Kind::Bye`] headers.
pub const SMALL_HEADER_LEN: usize = 8;
/// Bytes of a [`Kind::FrameReply`] header.
pub const REPLY_HEADER_LEN: usize = 16;
/// Longest text payload (client name, reply reason, summary) a peer must accept.
pub const MAX_TEXT_LEN: u64 = 64 * 1024;

/// Message kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum Kind {
    /// Client, first message: header `u32 mode` ([`StreamMode`]), `u32` reserved; payload
    /// the client's name (UTF-8).
    Hello = 1,
    /// Client: one frame, header [`FrameHeader`], payload colour then depth.
    Frame = 2,
    /// Client: the stream ends (no header, no payload).
    End = 3,
    /// Server, answer to Hello: header `u32 status` ([`WelcomeStatus`]), `u32` reserved;
    /// payload a message (UTF-8).
    Welcome = 17,
    /// Server, answer to each Frame: header `u64 frame_index`, `u32 status`
    /// ([`ReplyStatus`]), `u32` reserved; payload the reason (UTF-8, empty when queued).
    FrameReply = 18,
    /// Server, last message of a connection: header `u32 status` ([`ByeStatus`]), `u32`
    /// reserved; payload the stream's summary (JSON) or the reason for closing.
    Bye = 19,
}

impl Kind {
    /// The kind of a raw value, if known.
    pub fn from_u16(v: u16) -> Option<Kind> {
        Some(match v {
            1 => Kind::Hello,
            2 => Kind::Frame,
            3 => Kind::End,
            17 => Kind::Welcome,
            18 => Kind::FrameReply,
            19 => Kind::Bye,
            _ => return None,
        })
    }

    /// The header length this kind must announce.
    pub fn header_len(self) -> usize {
        match self {
            Kind::Frame => FRAME_HEADER_LEN,
            Kind::End => 0,
            Kind::FrameReply => REPLY_HEADER_LEN,
            Kind::Hello | Kind::Welcome | Kind::Bye => SMALL_HEADER_LEN,
        }
    }
}

/// How the server treats a stream when estimation falls behind, chosen by the client in
/// its Hello.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum StreamMode {
    /// A live capture: the server never waits; a frame that finds the pipeline's queue full
    /// is dropped (replied [`ReplyStatus::Dropped`]) and counted.
    Live = 0,
    /// A recording: the server stops reading while the queue is full, so TCP flow control
    /// slows the client; nothing is dropped.
    Lossless = 1,
}

/// Status of a Welcome.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum WelcomeStatus {
    /// The stream is accepted; send frames.
    Accepted = 0,
    /// Refused (another producer is streaming, the server is shutting down, a bad Hello);
    /// the payload says why and the server closes the connection.
    Refused = 1,
}

/// Status of a FrameReply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum ReplyStatus {
    /// Queued for estimation.
    Queued = 0,
    /// Dropped: the pipeline was behind ([`StreamMode::Live`]).
    Dropped = 1,
    /// Rejected; the payload says why. The stream goes on.
    Rejected = 2,
}

/// Status of a Bye.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum ByeStatus {
    /// The End was received; the payload is the stream's summary (JSON).
    Done = 0,
    /// A message could not be parsed (bad magic or version, wrong header size, unknown
    /// kind, announced size too large): the payload says why, the connection closes.
    ProtocolError = 1,
    /// The server is shutting down (signal); what was received is kept.
    ShuttingDown = 2,
}

/// Pixel formats of a frame's colour payload: interleaved RGB, row-major from the top-left
/// pixel, little-endian.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum PixelFormat {
    /// IEEE half floats, linear radiance (6 bytes per pixel).
    RgbF16 = 1,
    /// IEEE single floats, linear radiance (12 bytes per pixel).
    RgbF32 = 2,
    /// 8-bit sRGB-encoded values (3 bytes per pixel): linearised with the sRGB EOTF; 255 in
    /// any channel marks the pixel clipped.
    Rgb8Srgb = 3,
}

impl PixelFormat {
    /// The format of a raw value, if known.
    pub fn from_u8(v: u8) -> Option<PixelFormat> {
        Some(match v {
            1 => PixelFormat::RgbF16,
            2 => PixelFormat::RgbF32,
            3 => PixelFormat::Rgb8Srgb,
            _ => return None,
        })
    }

    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> u64 {
        match self {
            PixelFormat::RgbF16 => 6,
            PixelFormat::RgbF32 => 12,
            PixelFormat::Rgb8Srgb => 3,
        }
    }
}

/// Formats of the optional depth payload (after the colour, same width and height): z-depth
/// along the optical axis, 0 = missing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum DepthFormat {
    /// No depth.
    None = 0,
    /// Single floats, metres.
    F32Metres = 1,
    /// Unsigned 16-bit, millimetres.
    U16Millimetres = 2,
}

impl DepthFormat {
    /// The format of a raw value, if known.
    pub fn from_u8(v: u8) -> Option<DepthFormat> {
        Some(match v {
            0 => DepthFormat::None,
            1 => DepthFormat::F32Metres,
            2 => DepthFormat::U16Millimetres,
            _ => return None,
        })
    }

    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> u64 {
        match self {
            DepthFormat::None => 0,
            DepthFormat::F32Metres => 4,
            DepthFormat::U16Millimetres => 2,
        }
    }
}

/// The 20 bytes that start every message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Prefix {
    /// Raw kind (see [`Kind`]).
    pub kind: u16,
    /// Bytes of the header that follows.
    pub header_len: u32,
    /// Bytes of the payload after the header.
    pub payload_len: u64,
}

/// Why a prefix, header or frame was not accepted, in words fit for a reply.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// The connection cannot go on: the byte stream cannot be trusted to be in step.
    Fatal(String),
    /// This frame is refused (its payload is read and discarded); the stream goes on. The
    /// category is what metrics count it under.
    Frame(FrameProblem, String),
}

/// Categories of a refused frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameProblem {
    /// The pose is not finite or not rigid, or its last row is not (0, 0, 0, 1).
    BadPose,
    /// The size is zero or too large, the intrinsics are unusable, or the payload length is
    /// not what width, height and formats give.
    WrongSize,
    /// The pixel or depth format is unknown.
    UnknownFormat,
    /// The frame index is not greater than the previous frame's of the stream.
    OutOfOrder,
}

impl Prefix {
    /// Parses and checks a prefix: magic, version, known kind, header length of the kind.
    pub fn parse(b: &[u8; PREFIX_LEN]) -> Result<(Kind, Prefix), Rejection> {
        if b[0..4] != MAGIC {
            return Err(Rejection::Fatal(format!(
                "bad magic {:?} (bytes {}; expected \"MFLV\"): not a matfusion wire stream, or out of step",
                String::from_utf8_lossy(&b[0..4]),
                b[0..4].iter().map(|x| format!("{x:02x}")).collect::<Vec<_>>().join(" ")
            )));
        }
        let version = u16::from_le_bytes([b[4], b[5]]);
        if version != VERSION {
            return Err(Rejection::Fatal(format!(
                "wire version {version} not supported (this server speaks {VERSION})"
            )));
        }
        let p = Prefix {
            kind: u16::from_le_bytes([b[6], b[7]]),
            header_len: u32::from_le_bytes(b[8..12].try_into().expect("4 bytes")),
            payload_len: u64::from_le_bytes(b[12..20].try_into().expect("8 bytes")),
        };
        let kind =
            Kind::from_u16(p.kind).ok_or_else(|| Rejection::Fatal(format!("unknown message kind {}", p.kind)))?;
        if p.header_len as usize != kind.header_len() {
            return Err(Rejection::Fatal(format!(
                "{kind:?} header is {} bytes, version {VERSION} has {}",
                p.header_len,
                kind.header_len()
            )));
        }
        Ok((kind, p))
    }

    /// The 20 bytes of this prefix.
    pub fn encode(&self) -> [u8; PREFIX_LEN] {
        let mut b = [0u8; PREFIX_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4..6].copy_from_slice(&VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&self.kind.to_le_bytes());
        b[8..12].copy_from_slice(&self.header_len.to_le_bytes());
        b[12..20].copy_from_slice(&self.payload_len.to_le_bytes());
        b
    }
}

/// A whole message as bytes: prefix, header, payload.
pub fn encode_message(kind: Kind, header: &[u8], payload: &[u8]) -> Vec<u8> {
    let p = Prefix {
        kind: kind as u16,
        header_len: header.len() as u32,
        payload_len: payload.len() as u64,
    };
    let mut out = Vec::with_capacity(PREFIX_LEN + header.len() + payload.len());
    out.extend_from_slice(&p.encode());
    out.extend_from_slice(header);
    out.extend_from_slice(payload);
    out
}

/// An 8-byte header holding one status word (Hello, Welcome, Bye).
pub fn small_header(status: u32) -> [u8; SMALL_HEADER_LEN] {
    let mut h = [0u8; SMALL_HEADER_LEN];
    h[0..4].copy_from_slice(&status.to_le_bytes());
    h
}

/// The status word of an 8-byte header.
pub fn parse_small_header(h: &[u8]) -> u32 {
    h.get(0..4)
        .map_or(u32::MAX, |b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
}

/// A FrameReply message.
pub fn frame_reply(frame_index: u64, status: ReplyStatus, reason: &str) -> Vec<u8> {
    let mut h = [0u8; REPLY_HEADER_LEN];
    h[0..8].copy_from_slice(&frame_index.to_le_bytes());
    h[8..12].copy_from_slice(&(status as u32).to_le_bytes());
    encode_message(Kind::FrameReply, &h, reason.as_bytes())
}

/// The frame index and status word of a FrameReply header.
pub fn parse_frame_reply(h: &[u8]) -> Option<(u64, u32)> {
    Some((
        u64::from_le_bytes(h.get(0..8)?.try_into().ok()?),
        u32::from_le_bytes(h.get(8..12)?.try_into().ok()?),
    ))
}

/// The fixed 192-byte header of a Frame, as sent (not yet validated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameHeader {
    /// The producer's frame number; strictly increasing within a stream.
    pub frame_index: u64,
    /// Capture time, seconds.
    pub timestamp_s: f64,
    /// Camera-to-world pose, row-major 4x4 (OpenCV axes: x right, y down, z forward).
    pub camera_to_world: [f64; 16],
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel centres at integers).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Raw [`PixelFormat`].
    pub pixel_format: u8,
    /// Raw [`DepthFormat`].
    pub depth_format: u8,
}

/// Limits a server puts on frames (bounded allocation whatever a header announces).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Most pixels (width x height) of a frame.
    pub max_pixels: u64,
}

impl Default for Limits {
    /// 4096 x 4096 pixels (a payload of at most 256 MiB: f32 colour plus f32 depth).
    fn default() -> Self {
        Limits {
            max_pixels: 4096 * 4096,
        }
    }
}

impl Limits {
    /// The largest payload a valid frame can have: what a server may read before it knows
    /// the frame is good.
    pub fn max_payload(&self) -> u64 {
        self.max_pixels * (PixelFormat::RgbF32.bytes_per_pixel() + DepthFormat::F32Metres.bytes_per_pixel())
    }
}

/// A frame header that passed [`FrameHeader::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidHeader {
    /// The header as sent.
    pub raw: FrameHeader,
    /// The pose.
    pub pose: Pose,
    /// The intrinsics.
    pub intrinsics: Intrinsics,
    /// Colour format.
    pub pixel_format: PixelFormat,
    /// Depth format.
    pub depth_format: DepthFormat,
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

impl FrameHeader {
    /// Parses the 192 header bytes (`b.len()` must be [`FRAME_HEADER_LEN`]; checked by
    /// [`Prefix::parse`]). Nothing is validated yet.
    pub fn parse(b: &[u8]) -> Option<FrameHeader> {
        if b.len() != FRAME_HEADER_LEN {
            return None;
        }
        let mut m = [0.0; 16];
        for (k, v) in m.iter_mut().enumerate() {
            *v = f64_at(b, 16 + 8 * k);
        }
        Some(FrameHeader {
            frame_index: u64::from_le_bytes(b[0..8].try_into().ok()?),
            timestamp_s: f64_at(b, 8),
            camera_to_world: m,
            fx: f64_at(b, 144),
            fy: f64_at(b, 152),
            cx: f64_at(b, 160),
            cy: f64_at(b, 168),
            width: u32::from_le_bytes(b[176..180].try_into().ok()?),
            height: u32::from_le_bytes(b[180..184].try_into().ok()?),
            pixel_format: b[184],
            depth_format: b[185],
        })
    }

    /// The 192 bytes of this header (reserved bytes zero).
    pub fn encode(&self) -> [u8; FRAME_HEADER_LEN] {
        let mut b = [0u8; FRAME_HEADER_LEN];
        b[0..8].copy_from_slice(&self.frame_index.to_le_bytes());
        b[8..16].copy_from_slice(&self.timestamp_s.to_le_bytes());
        for (k, v) in self.camera_to_world.iter().enumerate() {
            b[16 + 8 * k..24 + 8 * k].copy_from_slice(&v.to_le_bytes());
        }
        for (k, v) in [self.fx, self.fy, self.cx, self.cy].iter().enumerate() {
            b[144 + 8 * k..152 + 8 * k].copy_from_slice(&v.to_le_bytes());
        }
        b[176..180].copy_from_slice(&self.width.to_le_bytes());
        b[180..184].copy_from_slice(&self.height.to_le_bytes());
        b[184] = self.pixel_format;
        b[185] = self.depth_format;
        b
    }

    /// The payload length width, height and formats give (`None` for an unknown format).
    pub fn expected_payload(&self) -> Option<u64> {
        let pf = PixelFormat::from_u8(self.pixel_format)?;
        let df = DepthFormat::from_u8(self.depth_format)?;
        Some(self.width as u64 * self.height as u64 * (pf.bytes_per_pixel() + df.bytes_per_pixel()))
    }

    /// Checks the header against `limits` and the announced `payload_len`. A refused frame
    /// whose payload is within [`Limits::max_payload`] is [`Rejection::Frame`] (the server
    /// reads and discards its payload); a larger announced payload is fatal (the server
    /// does not read it).
    pub fn validate(&self, payload_len: u64, limits: &Limits) -> Result<ValidHeader, Rejection> {
        let i = self.frame_index;
        if payload_len > limits.max_payload() {
            return Err(Rejection::Fatal(format!(
                "frame {i}: payload of {payload_len} bytes announced, more than any frame within the limit of {} pixels ({} bytes)",
                limits.max_pixels,
                limits.max_payload()
            )));
        }
        let frame = |p: FrameProblem, r: String| Err(Rejection::Frame(p, format!("frame {i}: {r}")));
        let Some(pixel_format) = PixelFormat::from_u8(self.pixel_format) else {
            return frame(
                FrameProblem::UnknownFormat,
                format!(
                    "unknown pixel format {} (1 rgb_f16, 2 rgb_f32, 3 rgb8_srgb)",
                    self.pixel_format
                ),
            );
        };
        let Some(depth_format) = DepthFormat::from_u8(self.depth_format) else {
            return frame(
                FrameProblem::UnknownFormat,
                format!("unknown depth format {} (0 none, 1 f32_m, 2 u16_mm)", self.depth_format),
            );
        };
        let pixels = self.width as u64 * self.height as u64;
        if pixels == 0 || pixels > limits.max_pixels {
            return frame(
                FrameProblem::WrongSize,
                format!(
                    "size {}x{} outside 1..={} pixels",
                    self.width, self.height, limits.max_pixels
                ),
            );
        }
        let expected = pixels * (pixel_format.bytes_per_pixel() + depth_format.bytes_per_pixel());
        if payload_len != expected {
            return frame(
                FrameProblem::WrongSize,
                format!(
                    "payload is {payload_len} bytes, {}x{} {pixel_format:?} with depth {depth_format:?} needs {expected}",
                    self.width, self.height
                ),
            );
        }
        let intrinsics = Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx as f32,
            fy: self.fy as f32,
            cx: self.cx as f32,
            cy: self.cy as f32,
        };
        if let Err(e) = intrinsics.validate() {
            return frame(FrameProblem::WrongSize, format!("intrinsics: {e}"));
        }
        let pose = match Pose::from_row_major(&self.camera_to_world) {
            Ok(p) => p,
            Err(e) => return frame(FrameProblem::BadPose, e.to_string()),
        };
        if !self.timestamp_s.is_finite() {
            return frame(FrameProblem::BadPose, "timestamp is not finite".into());
        }
        Ok(ValidHeader {
            raw: *self,
            pose,
            intrinsics,
            pixel_format,
            depth_format,
        })
    }
}

/// The header of a frame of `intrinsics` and `pose` (for clients and tests).
pub fn frame_header(
    frame_index: u64,
    timestamp_s: f64,
    pose: &Pose,
    intrinsics: &Intrinsics,
    pixel_format: PixelFormat,
    depth_format: DepthFormat,
) -> FrameHeader {
    FrameHeader {
        frame_index,
        timestamp_s,
        camera_to_world: pose.to_row_major(),
        fx: intrinsics.fx as f64,
        fy: intrinsics.fy as f64,
        cx: intrinsics.cx as f64,
        cy: intrinsics.cy as f64,
        width: intrinsics.width,
        height: intrinsics.height,
        pixel_format: pixel_format as u8,
        depth_format: depth_format as u8,
    }
}

/// Whether every channel of `img` survives a round trip through a half float (then
/// [`PixelFormat::RgbF16`] sends it exactly).
pub fn fits_half(img: &HdrImage) -> bool {
    img.pixels.iter().all(|p| {
        p.to_array().iter().all(|&c| {
            let h = half::f16::from_f32(c).to_f32();
            h == c || (h.is_nan() && c.is_nan())
        })
    })
}

/// The payload of `img` (and `depth`, when its size matches) in `pixel_format`. 8-bit sRGB
/// encodes with the sRGB OETF, rounding.
pub fn encode_payload(img: &HdrImage, pixel_format: PixelFormat, depth: Option<&DepthMap>) -> Vec<u8> {
    let n = img.pixels.len();
    let depth = depth.filter(|d| d.width == img.width && d.height == img.height);
    let mut out = Vec::with_capacity(n * pixel_format.bytes_per_pixel() as usize + depth.map_or(0, |_| 4 * n));
    for p in &img.pixels {
        for c in p.to_array() {
            match pixel_format {
                PixelFormat::RgbF16 => out.extend_from_slice(&half::f16::from_f32(c).to_le_bytes()),
                PixelFormat::RgbF32 => out.extend_from_slice(&c.to_le_bytes()),
                PixelFormat::Rgb8Srgb => out.push((linear_to_srgb(c) * 255.0).round().clamp(0.0, 255.0) as u8),
            }
        }
    }
    if let Some(d) = depth {
        for v in &d.depth_m {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// The sRGB code value of a linear value on the wire's 8-bit path: NaN is 0, values above 1
/// clip to 1.
fn linear_to_srgb(c: f32) -> f32 {
    if c.is_nan() {
        0.0
    } else {
        crate::color::linear_to_srgb(c.min(1.0))
    }
}

/// Decodes a received frame into a [`Frame`] with index `index` (the pipeline's). Colour
/// is linear radiance; as the file readers do, a half at 65504 or an infinity is flagged
/// [`pixel_flags::CLIPPED`], NaN, negative and infinite values [`pixel_flags::INVALID`],
/// an 8-bit value of 255 clipped. With `rows` (ascending), only those rows are converted and
/// the others flagged [`pixel_flags::NOT_DECODED`]. `payload` must have the length the
/// header was validated against.
pub fn decode_frame(index: u64, h: &ValidHeader, payload: &[u8], rows: Option<&[u32]>) -> Frame {
    let (w, ht) = (h.raw.width as usize, h.raw.height as usize);
    let n = w * ht;
    let mut decoded = vec![rows.is_none(); ht];
    if let Some(rows) = rows {
        for &r in rows {
            if let Some(d) = decoded.get_mut(r as usize) {
                *d = true;
            }
        }
    }
    let mut pixels = vec![Rgb::ZERO; n];
    let bpp = h.pixel_format.bytes_per_pixel() as usize;
    let mut clipped8 = Vec::new();
    for (y, row) in pixels.chunks_exact_mut(w).enumerate() {
        if !decoded[y] {
            continue;
        }
        let src = &payload[y * w * bpp..(y + 1) * w * bpp];
        match h.pixel_format {
            PixelFormat::RgbF16 => {
                for (p, b) in row.iter_mut().zip(src.chunks_exact(6)) {
                    let c = |k: usize| half::f16::from_le_bytes([b[k], b[k + 1]]).to_f32();
                    *p = Rgb::new(c(0), c(2), c(4));
                }
            }
            PixelFormat::RgbF32 => {
                for (p, b) in row.iter_mut().zip(src.chunks_exact(12)) {
                    let c = |k: usize| f32::from_le_bytes(b[k..k + 4].try_into().expect("4 bytes"));
                    *p = Rgb::new(c(0), c(4), c(8));
                }
            }
            PixelFormat::Rgb8Srgb => {
                let t = crate::io::image::srgb8_table();
                for (x, (p, b)) in row.iter_mut().zip(src.chunks_exact(3)).enumerate() {
                    *p = Rgb::new(t[b[0] as usize], t[b[1] as usize], t[b[2] as usize]);
                    if b.contains(&255) {
                        clipped8.push(y * w + x);
                    }
                }
            }
        }
    }
    let mut image = HdrImage {
        width: h.raw.width,
        height: h.raw.height,
        pixels,
        flags: Vec::new(),
    };
    let all: &[bool] = if rows.is_none() { &[] } else { &decoded };
    crate::io::image::flag_exr(&mut image, h.pixel_format == PixelFormat::RgbF16, all);
    let need_flags = !clipped8.is_empty() || decoded.iter().any(|d| !d);
    if need_flags && image.flags.is_empty() {
        image.flags = vec![0; n];
    }
    for i in clipped8 {
        image.flags[i] |= pixel_flags::CLIPPED;
    }
    for (y, _) in decoded.iter().enumerate().filter(|(_, d)| !**d) {
        image.flags[y * w..(y + 1) * w]
            .iter_mut()
            .for_each(|f| *f |= pixel_flags::NOT_DECODED);
    }
    let colour_len = n * bpp;
    let depth = match h.depth_format {
        DepthFormat::None => None,
        DepthFormat::F32Metres => Some(
            payload[colour_len..]
                .chunks_exact(4)
                .map(|b| {
                    let v = f32::from_le_bytes(b.try_into().expect("4 bytes"));
                    if v.is_finite() && v > 0.0 {
                        v
                    } else {
                        0.0
                    }
                })
                .collect(),
        ),
        DepthFormat::U16Millimetres => Some(
            payload[colour_len..]
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]) as f32 / 1000.0)
                .collect(),
        ),
    };
    Frame {
        index,
        timestamp: h.raw.timestamp_s,
        pose: h.pose,
        intrinsics: h.intrinsics,
        image,
        depth: depth.map(|depth_m| DepthMap {
            width: h.raw.width,
            height: h.raw.height,
            depth_m,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(w: u32, h: u32) -> FrameHeader {
        let k = Intrinsics::from_fov_x(w, h, 60.0);
        frame_header(7, 0.25, &Pose::IDENTITY, &k, PixelFormat::RgbF16, DepthFormat::None)
    }

    #[test]
    fn prefix_and_header_round_trip() {
        let h = header(4, 3);
        let bytes = h.encode();
        assert_eq!(FrameHeader::parse(&bytes), Some(h));
        let msg = encode_message(Kind::Frame, &bytes, &[0u8; 72]);
        let (kind, p) = Prefix::parse(msg[..PREFIX_LEN].try_into().unwrap()).unwrap();
        assert_eq!((kind, p.header_len, p.payload_len), (Kind::Frame, 192, 72));
        let v = h.validate(72, &Limits::default()).unwrap();
        assert_eq!(v.pose, Pose::IDENTITY);
        assert_eq!((v.intrinsics.width, v.intrinsics.height), (4, 3));
    }

    #[test]
    fn prefix_errors_are_fatal_and_say_why() {
        let mut b = Prefix {
            kind: 2,
            header_len: 191,
            payload_len: 0,
        }
        .encode();
        let Err(Rejection::Fatal(r)) = Prefix::parse(&b) else {
            panic!()
        };
        assert!(r.contains("191") && r.contains("192"), "{r}");
        b[0] = b'X';
        let Err(Rejection::Fatal(r)) = Prefix::parse(&b) else {
            panic!()
        };
        assert!(r.contains("magic"), "{r}");
        let b = Prefix {
            kind: 99,
            header_len: 0,
            payload_len: 0,
        }
        .encode();
        let Err(Rejection::Fatal(r)) = Prefix::parse(&b) else {
            panic!()
        };
        assert!(r.contains("99"), "{r}");
    }

    #[test]
    fn frame_problems_are_categorised() {
        let lim = Limits::default();
        let mut h = header(4, 3);
        h.camera_to_world[0] = f64::NAN;
        assert!(matches!(
            h.validate(72, &lim),
            Err(Rejection::Frame(FrameProblem::BadPose, _))
        ));
        let mut h = header(4, 3);
        h.camera_to_world[0] = 2.0; // scaled, not rigid
        assert!(matches!(
            h.validate(72, &lim),
            Err(Rejection::Frame(FrameProblem::BadPose, _))
        ));
        let mut h = header(4, 3);
        h.pixel_format = 9;
        assert!(matches!(
            h.validate(72, &lim),
            Err(Rejection::Frame(FrameProblem::UnknownFormat, _))
        ));
        let h = header(4, 3);
        assert!(matches!(
            h.validate(71, &lim),
            Err(Rejection::Frame(FrameProblem::WrongSize, _))
        ));
        assert!(matches!(h.validate(u64::MAX, &lim), Err(Rejection::Fatal(_))));
        let h = header(0, 3);
        assert!(matches!(
            h.validate(0, &lim),
            Err(Rejection::Frame(FrameProblem::WrongSize, _))
        ));
    }

    #[test]
    fn payload_round_trips_and_flags_like_the_file_readers() {
        let mut img = HdrImage::new(3, 2);
        img.pixels = vec![
            Rgb::new(0.5, 1.0, 2.0),
            Rgb::new(65504.0, 0.0, 0.0),
            Rgb::new(f32::NAN, 0.0, 0.0),
            Rgb::new(-1.0, 0.0, 0.0),
            Rgb::new(f32::INFINITY, 0.0, 0.0),
            Rgb::new(0.25, 0.125, 3.0),
        ];
        assert!(fits_half(&img));
        for pf in [PixelFormat::RgbF16, PixelFormat::RgbF32] {
            let payload = encode_payload(&img, pf, None);
            let k = Intrinsics::from_fov_x(3, 2, 60.0);
            let h = frame_header(0, 0.0, &Pose::IDENTITY, &k, pf, DepthFormat::None);
            let v = h.validate(payload.len() as u64, &Limits::default()).unwrap();
            let f = decode_frame(5, &v, &payload, None);
            assert_eq!(f.index, 5);
            assert_eq!(f.image.pixels[0], img.pixels[0]);
            assert_eq!(f.image.pixels[5], img.pixels[5]);
            let clipped_half = if pf == PixelFormat::RgbF16 {
                pixel_flags::CLIPPED
            } else {
                0
            };
            assert_eq!(
                f.image.flags,
                vec![
                    0,
                    clipped_half,
                    pixel_flags::INVALID,
                    pixel_flags::INVALID,
                    pixel_flags::CLIPPED | pixel_flags::INVALID,
                    0
                ],
                "{pf:?}"
            );
            // Only row 1 asked for: row 0 is not decoded.
            let f = decode_frame(5, &v, &payload, Some(&[1]));
            assert_eq!(f.image.flags[0], pixel_flags::NOT_DECODED);
            assert_eq!(f.image.pixels[0], Rgb::ZERO);
            assert_eq!(f.image.pixels[5], img.pixels[5]);
        }
        img.pixels[0].x = 0.1; // not a half
        assert!(!fits_half(&img));
    }

    #[test]
    fn srgb8_and_depth() {
        let k = Intrinsics::from_fov_x(2, 1, 60.0);
        let h = frame_header(
            0,
            0.0,
            &Pose::IDENTITY,
            &k,
            PixelFormat::Rgb8Srgb,
            DepthFormat::U16Millimetres,
        );
        let mut payload = vec![0, 128, 255, 10, 20, 30];
        payload.extend_from_slice(&1500u16.to_le_bytes());
        payload.extend_from_slice(&0u16.to_le_bytes());
        let v = h.validate(payload.len() as u64, &Limits::default()).unwrap();
        let f = decode_frame(0, &v, &payload, None);
        assert_eq!(f.image.flags, vec![pixel_flags::CLIPPED, 0]);
        assert!((f.image.pixels[0].y - crate::io::image::srgb_to_linear(128.0 / 255.0)).abs() < 1e-6);
        assert_eq!(f.depth.unwrap().depth_m, vec![1.5, 0.0]);
    }
}
