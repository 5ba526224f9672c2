//! Where a run's frames come from: a recorded sequence (read by the source and decode
//! stages) or frames received live over the network ([`crate::live`]), handed over as
//! [`LiveMessage`]s.

use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::Receiver;

use super::metrics::IngestMetrics;
use crate::io::sequence::SequenceReader;

/// Where a run's frames come from.
pub(super) enum Input {
    /// A recorded sequence, read by the source and decode stages.
    Sequence(Box<dyn SequenceReader>),
    /// Frames received over the network ([`crate::live`]).
    Live(LiveInput),
}

/// The receiving end of a live stream: what the network reader hands the pipeline, and
/// the counts it keeps (merged into `metrics.json` when the run ends).
pub struct LiveInput {
    /// Messages from the network reader, in arrival order. The run ends when every sender
    /// is dropped.
    pub messages: Receiver<LiveMessage>,
    /// What the network reader counted; read once the channel has disconnected.
    pub ingest: Arc<std::sync::Mutex<IngestMetrics>>,
}

/// A message from the network reader to the pipeline.
pub enum LiveMessage {
    /// A frame, validated ([`crate::io::wire::FrameHeader::validate`]) but not yet decoded.
    Frame(Box<ReceivedFrame>),
    /// A producer's stream ended (end-of-stream message, disconnect or shutdown): publish
    /// what was estimated so far.
    EndOfStream,
}

/// A frame as it came off the wire.
pub struct ReceivedFrame {
    /// The pipeline's frame index (the producer's, offset past earlier streams').
    pub index: u64,
    /// The validated header.
    pub header: crate::io::wire::ValidHeader,
    /// Colour then depth, as sent.
    pub payload: Vec<u8>,
    /// When the last payload byte was in memory: the start of the latency window.
    pub received_at: Instant,
}
