//! Where a session goes and how it is flushed: [`Output`], [`WriterOptions`], [`WallClock`].

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where the session goes.
pub enum Output {
    /// A file, replaced atomically by [`SessionWriter::finish`](super::SessionWriter::finish).
    File(PathBuf),
    /// A path that exists and is not a regular file (`/dev/null`, a FIFO, a terminal):
    /// opened and streamed into as standard output is. Renaming a file over it would replace
    /// the device (as root, `-o /dev/null` would have deleted `/dev/null`).
    Device(PathBuf),
    /// Standard output (`-`), streamed without seeking.
    Stdout,
    /// Any stream, written exactly as standard output is (tests pass a buffer).
    Stream(Box<dyn Write + Send>),
}

impl Output {
    /// `-` is standard output, an existing path that is not a regular file or a directory a
    /// device, anything else a file.
    pub fn from_arg(path: &Path) -> Self {
        if path.as_os_str() == "-" {
            Output::Stdout
        } else if is_device(path) {
            Output::Device(path.to_path_buf())
        } else {
            Output::File(path.to_path_buf())
        }
    }

    pub(crate) fn describe(&self) -> String {
        match self {
            Output::File(p) | Output::Device(p) => p.display().to_string(),
            Output::Stdout => "standard output".to_string(),
            Output::Stream(_) => "the output stream".to_string(),
        }
    }
}

/// Whether `path` exists and is neither a regular file nor a directory (a character device, a
/// FIFO, a socket): an output there is written in place, never replaced by a rename.
pub fn is_device(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

/// A monotonic clock for the wall-time flush, injected so that tests can drive it.
pub trait WallClock: Send {
    /// Time since some fixed start.
    fn elapsed(&mut self) -> Duration;
}

/// [`WallClock`] from [`Instant`].
pub struct MonotonicClock(Instant);

impl MonotonicClock {
    /// Starts now.
    pub fn new() -> Self {
        Self(Instant::now())
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl WallClock for MonotonicClock {
    fn elapsed(&mut self) -> Duration {
        self.0.elapsed()
    }
}

/// How the writer buffers and flushes.
pub struct WriterOptions {
    /// Records the queue holds, at least 1. At 1 kHz with four joints (plus events and
    /// truth) the default holds about three seconds.
    pub queue_capacity: usize,
    /// Loop events ([`Event`](super::Event)) the event queue holds (default 4096): a heel
    /// strike of four learning joints sends 4 × (ρ + 2), 208 with ρ = 50.
    pub event_capacity: usize,
    /// A chunk is closed once it spans this much log time, ns (default 1 s).
    pub chunk_period_ns: u64,
    /// With a clock, the writer also flushes at least every `wall_flush_period` while records
    /// flow. Without one (the default), the output depends only on the records: byte-identical
    /// for identical input.
    pub wall_clock: Option<Box<dyn WallClock>>,
    /// See `wall_clock` (default 1 s).
    pub wall_flush_period: Duration,
    /// How messages are encoded (default protobuf).
    pub encoding: Encoding,
    /// How chunks are compressed (default zstd).
    pub compression: Compression,
    /// Shown every message the writer thread writes, after it is written (the live view,
    /// `session::live`); `None` by default. It runs on the writer thread, never in the control
    /// tick, and cannot change the file: it sees the bytes, it does not return any.
    pub tap: Option<Box<dyn Tap>>,
}

/// The session's message encoding (`run --encoding`).
///
/// Protobuf is the default: against JSON it halves the writer's CPU, is read 2.2× faster and
/// makes 5–12 % smaller files (docs/performance.md, "Logging"), and Foxglove and the Python
/// readers (`mcap-protobuf-support`) decode it from the FileDescriptorSet in the file alone.
/// The two block encodings are opt-in, for long field sessions: protobuf, with the joint
/// states as blocks of 256 ticks a message in columns (`session::block`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Encoding {
    /// JSON messages, a JSON Schema per channel (`schema_encoding: jsonschema`).
    Json,
    /// Protobuf messages, a `FileDescriptorSet` per channel derived from the same JSON Schema
    /// (`session::proto`).
    #[default]
    Protobuf,
    /// As `Protobuf`, but the joint states in blocks (`ccp.JointStateBlock`, f64 columns:
    /// read back bit for bit).
    ProtobufBlock,
    /// As `ProtobufBlock` with f32 columns (`ccp.JointStateBlockF32`): about 7 significant
    /// digits, refused where replay must be exact (`learn-ccp`).
    ProtobufBlockF32,
}

impl Encoding {
    /// Every encoding, in the order `--help` lists them.
    pub const ALL: [Encoding; 4] = [
        Encoding::Protobuf,
        Encoding::Json,
        Encoding::ProtobufBlock,
        Encoding::ProtobufBlockF32,
    ];

    /// `json`, `protobuf`, `protobuf-block` or `protobuf-block-f32`.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.name() == s)
    }

    /// Its name, as `parse` takes it (a block session's `ccp` metadata records it as
    /// `encoding`).
    pub fn name(self) -> &'static str {
        match self {
            Encoding::Json => "json",
            Encoding::Protobuf => "protobuf",
            Encoding::ProtobufBlock => "protobuf-block",
            Encoding::ProtobufBlockF32 => "protobuf-block-f32",
        }
    }

    /// The precision of the joint-state blocks; `None` for one message per joint and tick.
    pub fn block(self) -> Option<super::block::Precision> {
        match self {
            Encoding::ProtobufBlock => Some(super::block::Precision::F64),
            Encoding::ProtobufBlockF32 => Some(super::block::Precision::F32),
            Encoding::Json | Encoding::Protobuf => None,
        }
    }
}

/// How the session's chunks are compressed (`run --compression`). Every choice is plain MCAP
/// that the `mcap` crate, the Python `mcap` reader (with its `lz4` and `zstandard` packages)
/// and Foxglove read; the messages in the chunks are the same bytes whichever is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// zstd, one frame per chunk: the smallest files. Level −3 for the default's protobuf
    /// records (`mcap_out::SESSION_ZSTD_LEVEL`), level 1 for JSON and the block encodings
    /// (`mcap_out::BLOCK_ZSTD_LEVEL`).
    #[default]
    Zstd,
    /// LZ4 frames (fast mode): larger files for much less of the writer's and the reader's CPU.
    Lz4,
    /// Uncompressed chunks: the largest files, the least CPU.
    None,
}

impl Compression {
    /// Every choice, in the order `--help` lists them.
    pub const ALL: [Compression; 3] = [Compression::Zstd, Compression::Lz4, Compression::None];

    /// `zstd`, `lz4` or `none`.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == s)
    }

    /// Its name, as `parse` takes it (MCAP's chunk records name zstd and lz4 the same way,
    /// and no compression as the empty string).
    pub fn name(self) -> &'static str {
        match self {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "none",
        }
    }

    /// The chunk records' `compression` field: `zstd`, `lz4`, or empty for none.
    pub(crate) fn mcap_name(self) -> &'static str {
        match self {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "",
        }
    }

    /// The `mcap` crate's setting.
    pub(crate) fn mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        }
    }
}

/// A second consumer of what the writer thread writes: the channels once, then every message
/// with its encoded bytes, in file order. Called on the writer thread: a slow tap slows the
/// writer (a simulation then waits; a realtime run's queue fills), so it must only hand the
/// bytes on (and may drop them), never wait for a client.
pub trait Tap: Send {
    /// The session's channels, before any message.
    fn channels(&mut self, channels: &[TapChannel]);
    /// A message of channel `id` with log time `t_ns`, as written into the file.
    fn message(&mut self, id: u16, t_ns: u64, data: &[u8]);
    /// The session is finished (or failed): no more messages.
    fn close(&mut self) {}
}

/// A channel of the session, as a [`Tap`] sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TapChannel {
    /// The MCAP channel id (the `id` of [`Tap::message`]).
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Schema name, e.g. `ccp.JointState`.
    pub schema_name: String,
    /// Schema encoding (`jsonschema`).
    pub schema_encoding: String,
    /// The schema itself.
    pub schema_data: Vec<u8>,
    /// Message encoding (`json`).
    pub message_encoding: String,
    /// Channel metadata (`joint`, `joint_index` on joint states).
    pub metadata: std::collections::BTreeMap<String, String>,
    /// Written every control tick (joint states, pilot truth, CAN frames): worth decimating
    /// for a viewer. Events, logs and learning messages are not.
    pub per_tick: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            queue_capacity: 1 << 14,
            event_capacity: 1 << 12,
            chunk_period_ns: 1_000_000_000,
            wall_clock: None,
            wall_flush_period: Duration::from_secs(1),
            encoding: Encoding::default(),
            compression: Compression::Zstd,
            tap: None,
        }
    }
}

impl WriterOptions {
    /// For hardware runs: the default plus a [`MonotonicClock`] for the wall-time flush.
    pub fn realtime() -> Self {
        Self {
            wall_clock: Some(Box::new(MonotonicClock::new())),
            ..Self::default()
        }
    }
}

// Debug by hand: a stream and a clock have none worth printing.
impl std::fmt::Debug for Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Output({})", self.describe())
    }
}

impl std::fmt::Debug for WriterOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WriterOptions")
            .field("queue_capacity", &self.queue_capacity)
            .field("event_capacity", &self.event_capacity)
            .field("chunk_period_ns", &self.chunk_period_ns)
            .field("wall_clock", &self.wall_clock.is_some())
            .field("wall_flush_period", &self.wall_flush_period)
            .field("encoding", &self.encoding)
            .field("compression", &self.compression)
            .field("tap", &self.tap.is_some())
            .finish()
    }
}
