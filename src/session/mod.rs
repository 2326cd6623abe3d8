//! MCAP sessions: records, the writer thread, the reader.
//!
//! `ccp run` records everything a run did into one MCAP file (`schemas/session.md` documents
//! the format): per joint and control tick a [`JointState`], the [`GaitEvent`]s, in simulation
//! the [`PilotTruth`], with `--log-can` every [`CanFrame`]; and, written outside the tick,
//! messages of JSON channels registered in the [`Header`]. The header also stores the run
//! configuration (RON text, in the `ccp` metadata record) and the model and parameter files
//! (attachments), so a session is self-contained.
//!
//! | file | what |
//! |---|---|
//! | `record` | the `Copy` records the tick pushes |
//! | `schema` | the catalogue of channel schemas (`schemas/session/*.json`, embedded) and topics |
//! | `json` | records ⇄ JSON messages |
//! | `header` | the session header and its validation, metadata keys |
//! | `options` | [`Output`] (file or stream), [`WriterOptions`], the injectable [`WallClock`] |
//! | `event` | the loop's [`Event`]s (roll-outs, updates, timing, safety) and their JSON form |
//! | `writer` | [`SessionWriter`], [`SessionSink`] (lock-free, allocation-free), [`JsonSink`] |
//! | `worker` | the writer thread: ordering and flushing rules |
//! | `mcap_out` | the MCAP file the writer thread writes: a chunk's records in one buffer, compressed in one call, its indexes and the summary |
//! | `scan`, `reader` | [`Summary`], [`records`], [`Trajectories`], [`attachment`] |
//! | `recover` | [`recover`]: a valid, indexed file from the readable part of a broken one |
//! | `export` | [`export::export`]: a session as a CSV table, streamed |
//! | `live` | the live view: the writer's messages over the Foxglove WebSocket protocol (`run --live`, feature `live`) |
//! | [`block`] | the block encoding of the joint states (`--encoding protobuf-block`, `-f32`): 256 ticks of a joint a message, as columns |
//! | `proto` | the protobuf encoding: message types from the JSON Schemas, FileDescriptorSets, encode and decode |
//! | `provenance` | `start_utc`, `--meta` pairs, output name templates |
//! | [`walk`] | a recorded walk for replay learning: platform, configuration, inclinometer angles, heel strikes, primitives |
//!
//! # Example
//!
//! ```
//! use ccp::session::{Header, JointState, Output, Record, SessionWriter, Summary, WriterOptions};
//! use std::sync::{Arc, Mutex};
//!
//! # struct Buf(Arc<Mutex<Vec<u8>>>);
//! # impl std::io::Write for Buf {
//! #     fn write(&mut self, b: &[u8]) -> std::io::Result<usize> { self.0.lock().unwrap().extend_from_slice(b); Ok(b.len()) }
//! #     fn flush(&mut self) -> std::io::Result<()> { Ok(()) }
//! # }
//! let bytes = Arc::new(Mutex::new(Vec::new()));
//! let header = Header::new(&["knee_right"], "(period_s: 1.1)");
//! let output = Output::Stream(Box::new(Buf(bytes.clone())));
//! let (writer, mut sink) = SessionWriter::create(&header, output, WriterOptions::default())?;
//! for seq in 0..1000u64 {
//!     let s = JointState {
//!         t_ns: seq * 1_000_000, seq, joint: 0, cycle: 0, phase: 1.0,
//!         theta_e_rad: 0.1, dtheta_e_rad_s: 0.0, theta_h_meas_rad: 0.1, dtheta_h_meas_rad_s: 0.0,
//!         y_rad: 0.1, dy_rad_s: 0.0, coupling: 0.0, torque_cmd_nm: 0.0,
//!         torque_interaction_nm: None, cost: 0.0,
//!     };
//!     assert!(sink.push_or_wait(Record::JointState(s)));
//! }
//! let stats = writer.finish()?;
//! assert_eq!(stats.written["/joint/knee_right/state"], 1000);
//!
//! let summary = Summary::from_bytes(&bytes.lock().unwrap())?;
//! assert_eq!(summary.channel("/joint/knee_right/state").unwrap().messages, 1000);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod block;
mod event;
pub mod export;
mod header;
mod json;
#[cfg(feature = "live")]
pub mod live;
mod mcap_out;
mod options;
pub mod proto;
pub mod provenance;
mod reader;
mod record;
mod recover;
pub mod rollouts;
mod scan;
pub mod schema;
pub mod walk;
mod worker;
mod writer;

pub use event::{Event, Reason, REASON_BYTES};
pub use header::{
    Attachment, Header, JsonChannel, BLOCK_FORMAT_VERSION, ENCODING_KEY, END_METADATA_NAME,
    FORMAT_VERSION, METADATA_NAME, RESERVED_KEYS, RON_MEDIA_TYPE,
};
pub use json::{log_message, DecodeError, EncodeError, LogLevel};
pub use options::{
    is_device, Compression, Encoding, MonotonicClock, Output, Tap, TapChannel, WallClock,
    WriterOptions,
};
pub use reader::{
    attachment, read_file, records, records_from_reader, AttachmentSummary, ChannelSummary,
    Decoded, RecordMismatch, Records, Summary, Trajectories,
};
pub use record::{
    CanDir, CanFrame, Foot, GaitEvent, GaitEventKind, JointState, PilotTruth, Record, RecordKind,
    CAN_MAX_DLC, CAN_MAX_EXTENDED_ID, CAN_MAX_STANDARD_ID, MAX_JOINTS,
};
pub use recover::{recover, ChannelRecovered, RecoverError, Recovered};
pub use writer::{partial_path, JsonSink, KindCounts, Loss, SessionSink, SessionWriter, Stats};

use std::path::{Path, PathBuf};

/// Why a session could not be created or written.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// A header field (or writer option) is invalid.
    #[error("session header: {field}: {message}")]
    Header {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// The output file cannot be created.
    #[error("{}: cannot write here: {source}", path.display())]
    Create {
        /// The target.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Writing the MCAP data failed.
    #[error("{target}: cannot write the session: {source}")]
    Write {
        /// The file, or `standard output`.
        target: String,
        /// What the MCAP writer said.
        source: mcap::McapError,
    },
    /// Flushing, syncing or renaming the output failed.
    #[error("{target}: cannot write: {source}")]
    Io {
        /// The file, or the stream.
        target: String,
        /// Why.
        source: std::io::Error,
    },
    /// A message could not be encoded (a bug: the sink checks records).
    #[error("channel {topic}: cannot encode a message: {source}")]
    Encode {
        /// The channel.
        topic: String,
        /// Why.
        #[source]
        source: json::EncodeError,
    },
    /// `log_json` on a topic the header did not register.
    #[error(
        "channel {topic:?} is not registered in the session header (registered: {registered})"
    )]
    UnknownChannel {
        /// The topic asked for.
        topic: String,
        /// The registered JSON topics.
        registered: String,
    },
    /// The partial file of the target exists: a run to it was killed, or one is writing.
    #[error(
        "{} exists: a run to this output was killed (or one is still writing); rebuild it with \
         `ccp recover {} -o FIXED.mcap`, or delete it",
        path.display(), path.display()
    )]
    PartialExists {
        /// The partial file.
        path: PathBuf,
    },
    /// The writer failed during the run (disk full, an I/O error).
    #[error("{}; {loss}", with_causes(error.as_ref()))]
    Failed {
        /// What failed.
        error: Box<SessionError>,
        /// What the output holds, and what was lost.
        loss: Loss,
    },
    /// The writer has finished or stopped.
    #[error("the session writer has stopped")]
    Stopped,
    /// The writer thread panicked.
    #[error("the session writer thread panicked")]
    Panicked,
    /// The writer thread could not be started.
    #[error("cannot start the session writer thread: {0}")]
    Spawn(std::io::Error),
}

/// `e` and its causes, each once: a message that already shows its cause (as
/// [`SessionError::Write`] does) does not repeat it.
pub fn with_causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let m = c.to_string();
        if !text.contains(&m) {
            text.push_str(": ");
            text.push_str(&m);
        }
        cause = c.source();
    }
    text
}

/// What is wrong with a message that does not parse as its schema says.
#[derive(Debug, thiserror::Error)]
pub enum MessageProblem {
    /// The protobuf does not decode.
    #[error(transparent)]
    Proto(#[from] proto::ProtoError),
    /// The JSON is not the record its channel carries.
    #[error(transparent)]
    Record(#[from] DecodeError),
    /// The record does not belong where it was logged.
    #[error(transparent)]
    Mismatch(#[from] RecordMismatch),
    /// The JSON does not parse (or the decoded protobuf does not serialise).
    #[error("{0}")]
    Json(#[from] serde_json::Error),
}

/// Why a session could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// It does not start with the MCAP magic.
    #[error("not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap,
    /// It ends early.
    #[error(
        "truncated session: {detail}; of its {total_bytes} bytes the first {readable_bytes} are readable \
         ({messages} messages{})",
        last_t_ns.map(|t| format!(", up to t = {:.3} s", t as f64 * 1e-9)).unwrap_or_default()
    )]
    Truncated {
        /// Where it ends.
        detail: &'static str,
        /// Bytes up to the end of the last complete record.
        readable_bytes: u64,
        /// The size of the input.
        total_bytes: u64,
        /// Messages in the readable part.
        messages: u64,
        /// Latest log time in the readable part, ns.
        last_t_ns: Option<u64>,
    },
    /// A record is malformed.
    #[error("corrupt MCAP record at byte {offset}: {source}")]
    Corrupt {
        /// Offset of the record.
        offset: u64,
        /// What the MCAP parser said.
        source: mcap::McapError,
    },
    /// A valid MCAP file, but not a ccp session.
    #[error("not a ccp session: {0}")]
    NotASession(String),
    /// A session of another format version.
    #[error(
        "session format_version {found} is not supported (this ccp {} reads format_version {FORMAT_VERSION}, and {BLOCK_FORMAT_VERSION} for a block session)",
        crate::VERSION
    )]
    WrongVersion {
        /// The version found.
        found: String,
    },
    /// A channel whose schema this toolkit does not know.
    #[error(
        "channel {topic}: unknown schema {schema:?} (message encoding {encoding:?}); this ccp reads {}",
        schema::CATALOGUE.iter().map(|s| s.name).collect::<Vec<_>>().join(", ")
    )]
    UnknownSchema {
        /// The channel.
        topic: String,
        /// Its schema name.
        schema: String,
        /// Its message encoding.
        encoding: String,
    },
    /// A message referring to a channel no record defines.
    #[error("a message refers to channel id {id}, which no channel record defines")]
    UnknownChannel {
        /// The channel id.
        id: u16,
    },
    /// A message that does not parse as its schema says.
    #[error("channel {topic}: message {index} (log time {t_ns} ns): {reason}")]
    BadMessage {
        /// The channel.
        topic: String,
        /// Index of the message in its channel, from 0.
        index: u64,
        /// Its log time, ns.
        t_ns: u64,
        /// What is wrong.
        #[source]
        reason: MessageProblem,
    },
    /// The file cannot be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// An error in a named file.
    #[error("{}: {source}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// The error.
        source: Box<ReadError>,
    },
}

impl ReadError {
    /// This error, located in `path`.
    pub fn in_file(self, path: &Path) -> ReadError {
        ReadError::InFile {
            path: path.to_path_buf(),
            source: Box::new(self),
        }
    }
}
