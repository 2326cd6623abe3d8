//! The session writer: the realtime sink, the JSON side path, and the handle that finishes.
//!
//! [`SessionWriter::create`] writes the header (metadata, attachments, schemas, every channel)
//! at once, so that a bad destination or header fails before the control loop starts, then
//! hands the MCAP writer to a thread (`session::worker`). The control loop owns the
//! [`SessionSink`], the producer end of a bounded lock-free SPSC queue: [`SessionSink::push`]
//! neither blocks nor allocates; a record the queue cannot take is dropped and counted in an
//! atomic, and the counts are returned by [`SessionWriter::finish`] and written into the file.
//! Messages written outside the tick (at gait-cycle boundaries) go through [`JsonSink`], a
//! std mpsc channel, on channels registered in the header.
//!
//! A file is written to `<target>.partial` beside the target and renamed over it by `finish`;
//! a writer dropped without `finish` (a failed run) leaves no file; a process killed leaves
//! the partial file, which `ccp recover` rebuilds; a write error (disk full) keeps it too, and
//! `finish` reports what it holds and what was lost ([`Loss`]). Standard output and other
//! streams are written without seeking (the MCAP writer buffers each chunk and writes it whole).

use super::event::Event;
use super::header::{Header, JsonChannel};
use super::mcap_out::{session_zstd_level, McapWriter};
use super::options::{Compression, Encoding, Output, TapChannel, WriterOptions};
use super::proto;
use super::record::{Record, RecordKind};
use super::schema::{self, SchemaDef};
use super::worker::{self, Control, Failure, Outcome, Worker};
use super::SessionError;
use std::collections::{BTreeMap, HashMap};
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

/// Per-kind counters of records that never reached the file.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct KindCounts(pub [u64; 4]);

impl KindCounts {
    /// The count for `kind`.
    pub fn get(&self, kind: RecordKind) -> u64 {
        self.0[kind.index()]
    }

    /// All kinds together.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
}

/// What a finished session holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stats {
    /// Messages written per topic (every channel, also those with none).
    pub written: BTreeMap<String, u64>,
    /// Records the queue could not take (full, or the writer had stopped), per kind.
    pub dropped: KindCounts,
    /// Records refused as invalid (a joint index out of range, a channel the header did not
    /// create, a malformed CAN frame or truth), per kind.
    pub rejected: KindCounts,
    /// Loop events lost: dropped by a full event queue, or a roll-out that lost a step and so
    /// was not written (see `session::event`).
    pub events_dropped: u64,
    /// Size of the session, bytes.
    pub bytes: u64,
    /// Chunks written.
    pub chunks: u32,
}

impl Stats {
    /// All messages written.
    pub fn messages(&self) -> u64 {
        self.written.values().sum()
    }
}

/// What a session whose writer failed (disk full, an I/O error) holds, and what it lost.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Loss {
    /// Messages in the chunks flushed before the failure: `ccp recover` gets at least these
    /// back from the partial file (more when the write that failed came after a chunk's end).
    pub kept_messages: u64,
    /// Latest log time among them, ns.
    pub kept_until_t_ns: Option<u64>,
    /// Records and messages not in the flushed chunks: written into the chunk that failed,
    /// waiting in the queue, pushed or logged after the failure, or dropped earlier.
    /// `kept_messages + lost` is everything the run sent.
    pub lost: u64,
    /// The partial file kept for `ccp recover` (a file output; a stream keeps what it got).
    pub partial: Option<PathBuf>,
}

impl std::fmt::Display for Loss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at most {} records lost; ", self.lost)?;
        match &self.partial {
            Some(p) => write!(f, "{} keeps", p.display())?,
            None => write!(f, "the output received")?,
        }
        write!(f, " at least the {} messages", self.kept_messages)?;
        if let Some(t) = self.kept_until_t_ns {
            write!(f, " up to t = {:.3} s", t as f64 * 1e-9)?;
        }
        if let Some(p) = &self.partial {
            write!(
                f,
                " (`ccp recover {} -o FIXED.mcap` rebuilds them into a session)",
                p.display()
            )?;
        }
        Ok(())
    }
}

/// State shared by the sink, the JSON sinks, the handle and the thread.
pub(crate) struct Shared {
    /// Set by `finish` and when the thread fails: pushes are refused from then on.
    pub closed: AtomicBool,
    /// Set when the handle is dropped without `finish`: the thread discards the session.
    pub abandoned: AtomicBool,
    /// Set when the thread failed.
    pub failed: AtomicBool,
    pub dropped: [AtomicU64; 4],
    pub rejected: [AtomicU64; 4],
    /// JSON messages refused because the writer had stopped.
    pub json_refused: AtomicU64,
    /// Loop events lost: the event queue full or the writer stopped (counted by the sink),
    /// a topic the header did not register, or a roll-out missing a step (by the thread).
    pub events_dropped: AtomicU64,
}

impl Shared {
    fn new() -> Self {
        Self {
            closed: AtomicBool::new(false),
            abandoned: AtomicBool::new(false),
            failed: AtomicBool::new(false),
            dropped: Default::default(),
            rejected: Default::default(),
            json_refused: AtomicU64::new(0),
            events_dropped: AtomicU64::new(0),
        }
    }

    fn counts(a: &[AtomicU64; 4]) -> KindCounts {
        KindCounts(std::array::from_fn(|i| a[i].load(Ordering::Relaxed)))
    }

    pub(crate) fn dropped_counts(&self) -> KindCounts {
        Self::counts(&self.dropped)
    }

    pub(crate) fn rejected_counts(&self) -> KindCounts {
        Self::counts(&self.rejected)
    }
}

/// The control loop's end of the session: push records, never blocking, never allocating.
pub struct SessionSink {
    producer: rtrb::Producer<Record>,
    events: rtrb::Producer<Event>,
    shared: Arc<Shared>,
    n_joints: usize,
    pilot_truth: bool,
    can_frames: bool,
    /// The buses of a session on one bus per group (0: one bus, `bus` is not looked at).
    can_buses: usize,
}

impl SessionSink {
    /// Queues `record`; false when it was dropped (queue full, writer stopped) or rejected
    /// (invalid for this session). Either is counted; neither blocks or allocates.
    pub fn push(&mut self, record: Record) -> bool {
        let kind = record.kind().index();
        if !self.accepts(&record) {
            self.shared.rejected[kind].fetch_add(1, Ordering::Relaxed);
            return false;
        }
        if self.shared.closed.load(Ordering::Relaxed) || self.producer.push(record).is_err() {
            self.shared.dropped[kind].fetch_add(1, Ordering::Relaxed);
            return false;
        }
        true
    }

    /// Like [`push`](Self::push), but waits while the queue is full: for a simulation running
    /// faster than real time, where a drop would make the output depend on thread timing.
    /// Never use it in a realtime tick. False only when the record was rejected or the writer
    /// has stopped.
    pub fn push_or_wait(&mut self, record: Record) -> bool {
        while self.producer.is_full() && !self.shared.closed.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_micros(50));
        }
        self.push(record)
    }

    fn accepts(&self, record: &Record) -> bool {
        match record {
            Record::JointState(s) => usize::from(s.joint) < self.n_joints,
            Record::GaitEvent(_) => true,
            Record::PilotTruth(t) => self.pilot_truth && t.is_valid_for(self.n_joints),
            Record::CanFrame(f) => {
                self.can_frames
                    && f.is_valid()
                    && (self.can_buses == 0 || usize::from(f.bus) < self.can_buses)
            }
        }
    }

    /// Queues a loop event (a roll-out step or end, an update, a second of timing, a safety
    /// event) on the event queue; false when it was dropped (queue full, writer stopped),
    /// which is counted. Neither blocks nor allocates.
    ///
    /// Placement: as a [`JsonSink`] message logged by the loop itself, the event's message is
    /// written after every record with a log time up to its own and before any later one.
    pub fn push_event(&mut self, event: Event) -> bool {
        if self.shared.closed.load(Ordering::Relaxed) || self.events.push(event).is_err() {
            self.shared.events_dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        true
    }

    /// Like [`push_event`](Self::push_event), but waits while the event queue is full (a
    /// simulation running faster than real time; never in a realtime tick).
    pub fn push_event_or_wait(&mut self, event: Event) -> bool {
        while self.events.is_full() && !self.shared.closed.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_micros(50));
        }
        self.push_event(event)
    }

    /// Records dropped so far (queue full or writer stopped), all kinds.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped_counts().total()
    }

    /// Loop events lost so far (see [`Stats::events_dropped`]).
    pub fn events_dropped(&self) -> u64 {
        self.shared.events_dropped.load(Ordering::Relaxed)
    }

    /// Records rejected so far, all kinds.
    pub fn rejected(&self) -> u64 {
        self.shared.rejected_counts().total()
    }

    /// The writer thread failed (I/O error): stop the run; `finish` says why.
    pub fn writer_failed(&self) -> bool {
        self.shared.failed.load(Ordering::Relaxed)
    }

    /// Free places in the queue.
    pub fn free_slots(&self) -> usize {
        self.producer.slots()
    }
}

/// Writes messages on the channels registered in [`Header::json_channels`], from any thread,
/// outside the realtime tick (each call allocates).
#[derive(Clone)]
pub struct JsonSink {
    tx: mpsc::Sender<Control>,
    topics: Arc<HashMap<String, u16>>,
    shared: Arc<Shared>,
}

impl JsonSink {
    /// Queues `value` on `topic` with log time `t_ns`.
    ///
    /// Placement: it is written after every realtime record with `t_ns` up to its own and
    /// before any later one, provided it is logged before the control loop pushes a later
    /// record (true when the control loop logs it itself at a cycle boundary).
    pub fn log(
        &self,
        topic: &str,
        t_ns: u64,
        value: serde_json::Value,
    ) -> Result<(), SessionError> {
        let Some(&channel) = self.topics.get(topic) else {
            let mut known: Vec<&str> = self.topics.keys().map(String::as_str).collect();
            known.sort_unstable();
            return Err(SessionError::UnknownChannel {
                topic: topic.to_string(),
                registered: known.join(", "),
            });
        };
        if self.shared.closed.load(Ordering::Relaxed) {
            self.shared.json_refused.fetch_add(1, Ordering::Relaxed);
            return Err(SessionError::Stopped);
        }
        self.tx
            .send(Control::Json {
                channel,
                t_ns,
                value,
            })
            .map_err(|_| SessionError::Stopped)
    }
}

/// The handle of a running session: finish it, or drop it to discard it.
pub struct SessionWriter {
    shared: Arc<Shared>,
    json: JsonSink,
    thread: Option<JoinHandle<Result<Outcome, Box<Failure>>>>,
}

/// The channel ids the worker writes to.
pub(crate) struct ChannelIds {
    pub joints: Vec<u16>,
    pub gait_event: u16,
    pub pilot_truth: Option<u16>,
    pub can_frame: Option<u16>,
    /// `/can/<bus>/frames` of each of [`Header::can_buses`], in order (then `can_frame` is
    /// `None`).
    pub can_buses: Vec<u16>,
    /// Topic of every channel, by id.
    pub topics: BTreeMap<u16, String>,
    /// Every channel as a [`Tap`](super::options::Tap) is shown it.
    pub described: Vec<TapChannel>,
    /// With the protobuf encoding, each channel's message type (a block encoding's joint
    /// channels: the block type).
    pub proto: BTreeMap<u16, proto::MessageType>,
    /// With a block encoding: its precision and the per-tick types, in which a tap (the live
    /// view) is shown every tick.
    pub block: Option<BlockTypes>,
}

/// A block encoding's precision and the per-tick message types of its block channels.
#[derive(Clone)]
pub(crate) struct BlockTypes {
    pub precision: super::block::Precision,
    /// `ccp.JointState`.
    pub joint_state: proto::MessageType,
    /// `ccp.PilotTruth`.
    pub pilot_truth: proto::MessageType,
}

impl SessionWriter {
    /// Validates `header`, opens `output`, writes the header and starts the writer thread.
    /// Returns the handle and the control loop's sink.
    pub fn create(
        header: &Header,
        output: Output,
        options: WriterOptions,
    ) -> Result<(SessionWriter, SessionSink), SessionError> {
        header.validate()?;
        if options.queue_capacity == 0 {
            return Err(SessionError::Header {
                field: "queue_capacity",
                message: "0 given, expected at least 1".to_string(),
            });
        }
        let target = output.describe();
        match output {
            Output::File(path) => {
                let tmp = partial_file_beside(&path)?;
                Self::start(
                    header,
                    BufWriter::new(tmp),
                    options,
                    target,
                    worker::commit_file(path.clone()),
                    worker::keep_file(partial_path(&path)),
                )
            }
            Output::Device(path) => {
                let device = std::fs::OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(|source| SessionError::Create {
                        path: path.clone(),
                        source,
                    })?;
                Self::start_stream(header, Box::new(device), options, target)
            }
            Output::Stdout => {
                Self::start_stream(header, Box::new(std::io::stdout()), options, target)
            }
            Output::Stream(w) => Self::start_stream(header, w, options, target),
        }
    }

    /// Standard output and any other stream take this one path: no seeking, buffered.
    fn start_stream(
        header: &Header,
        w: Box<dyn Write + Send>,
        options: WriterOptions,
        target: String,
    ) -> Result<(SessionWriter, SessionSink), SessionError> {
        let out: worker::StreamOut = mcap::write::NoSeek::new(BufWriter::new(w));
        Self::start(
            header,
            out,
            options,
            target,
            worker::commit_stream(),
            Box::new(|_| None),
        )
    }

    fn start<W: Write + Seek + Send + 'static>(
        header: &Header,
        out: W,
        options: WriterOptions,
        target: String,
        commit: worker::Commit<W>,
        keep: worker::Keep<W>,
    ) -> Result<(SessionWriter, SessionSink), SessionError> {
        let io_err = |e| SessionError::Write {
            target: target.clone(),
            source: e,
        };
        let level = session_zstd_level(options.encoding);
        let mut mcap =
            McapWriter::new(out, options.compression, level, &library()).map_err(io_err)?;
        write_header(&mut mcap, header, options.encoding).map_err(io_err)?;
        let ids = add_channels(&mut mcap, header, options.encoding).map_err(io_err)?;
        // Closes the chunk holding the channel records, so a streaming reader knows every
        // channel before the first message arrives.
        mcap.flush().map_err(io_err)?;

        let shared = Arc::new(Shared::new());
        let (producer, consumer) = rtrb::RingBuffer::new(options.queue_capacity);
        let (events, event_consumer) = rtrb::RingBuffer::new(options.event_capacity.max(1));
        let (tx, rx) = mpsc::channel();
        let json = JsonSink {
            tx,
            topics: Arc::new(json_topics(header, &ids)),
            shared: shared.clone(),
        };
        let worker = Worker::new(
            mcap,
            ids,
            header.joints.clone(),
            (consumer, event_consumer),
            rx,
            shared.clone(),
            options,
            target,
            (commit, keep),
        );
        let thread = std::thread::Builder::new()
            .name("ccp-session".to_string())
            .spawn(move || worker.run())
            .map_err(SessionError::Spawn)?;
        let sink = SessionSink {
            producer,
            events,
            shared: shared.clone(),
            n_joints: header.joints.len(),
            pilot_truth: header.pilot_truth,
            can_frames: header.can_frames,
            can_buses: header.can_buses.len(),
        };
        Ok((
            SessionWriter {
                shared,
                json,
                thread: Some(thread),
            },
            sink,
        ))
    }

    /// A sender for the channels of [`Header::json_channels`], for another thread.
    pub fn json_sink(&self) -> JsonSink {
        self.json.clone()
    }

    /// Queues `value` on the registered `topic` (see [`JsonSink::log`]).
    pub fn log_json(
        &self,
        topic: &str,
        t_ns: u64,
        value: serde_json::Value,
    ) -> Result<(), SessionError> {
        self.json.log(topic, t_ns, value)
    }

    /// Records dropped so far, all kinds.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped_counts().total()
    }

    /// Writes what is queued, the `ccp_end` metadata, the summary and footer; for a file,
    /// renames it into place. Call it after the control loop has stopped pushing (also after
    /// an interrupt: the result is a complete, valid session).
    pub fn finish(self) -> Result<Stats, SessionError> {
        self.finish_with(BTreeMap::new())
    }

    /// [`finish`](Self::finish), adding `extra` key/values to the `ccp_end` metadata record
    /// (say, `stopped_by = "interrupt"`).
    pub fn finish_with(mut self, extra: BTreeMap<String, String>) -> Result<Stats, SessionError> {
        self.shared.closed.store(true, Ordering::Release);
        // A send error means the thread has already stopped; joining tells why.
        let _ = self.json.tx.send(Control::Finish { extra });
        let outcome = match self.join() {
            Ok(o) => o,
            Err(f) => return Err(self.failed(*f)),
        };
        Ok(Stats {
            written: outcome.written,
            dropped: self.shared.dropped_counts(),
            rejected: self.shared.rejected_counts(),
            events_dropped: self.shared.events_dropped.load(Ordering::Relaxed),
            bytes: outcome.bytes,
            chunks: outcome.chunks,
        })
    }

    fn join(&mut self) -> Result<Outcome, Box<Failure>> {
        let thread = self
            .thread
            .take()
            .ok_or_else(|| Failure::bare(SessionError::Stopped))?;
        thread
            .join()
            .map_err(|_| Failure::bare(SessionError::Panicked))?
    }

    /// The error of a writer that failed, with what its output holds and what was lost: the
    /// records it could not write plus every record dropped or refused.
    fn failed(&self, f: Failure) -> SessionError {
        if !f.wrote {
            return f.error;
        }
        let refused = self.shared.json_refused.load(Ordering::Relaxed);
        SessionError::Failed {
            error: Box::new(f.error),
            loss: Loss {
                kept_messages: f.kept_messages,
                kept_until_t_ns: f.kept_until_t_ns,
                lost: f.unwritten
                    + self.shared.dropped_counts().total()
                    + refused
                    + self.shared.events_dropped.load(Ordering::Relaxed),
                partial: f.partial,
            },
        }
    }
}

impl Drop for SessionWriter {
    /// Without `finish` the session is discarded: the thread stops, a temporary file is
    /// removed, a stream is left unterminated (a reader reports it truncated).
    fn drop(&mut self) {
        if self.thread.is_some() {
            self.shared.closed.store(true, Ordering::Release);
            self.shared.abandoned.store(true, Ordering::Release);
            let _ = self.join();
        }
    }
}

/// `<path>.partial`, created new: an existing one is the data of a run that was killed (or of
/// one still writing), which is never overwritten.
fn partial_file_beside(path: &Path) -> Result<tempfile::NamedTempFile, SessionError> {
    if path.is_dir() {
        return Err(SessionError::Create {
            path: path.to_path_buf(),
            source: std::io::Error::other("is a directory, expected an output file name"),
        });
    }
    let partial = partial_path(path);
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&partial);
    let file = match file {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            return Err(SessionError::PartialExists { path: partial })
        }
        Err(source) => {
            return Err(SessionError::Create {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    // Only now that the file is ours may a guard delete it (a guard over an existing partial
    // file would remove another run's data).
    match tempfile::TempPath::try_from_path(&partial) {
        Ok(guard) => Ok(tempfile::NamedTempFile::from_parts(file, guard)),
        Err(source) => {
            let _ = std::fs::remove_file(&partial);
            Err(SessionError::Create {
                path: path.to_path_buf(),
                source,
            })
        }
    }
}

/// Where a session to `path` is written until `finish` renames it: `<path>.partial`.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(".partial");
    PathBuf::from(name)
}

/// The zstd level of the chunks the `mcap` crate writes (`ccp recover`; see `mcap_options`):
/// the session writer's own chunks use `mcap_out::session_zstd_level`.
pub const ZSTD_LEVEL: u32 = 1;

pub(crate) fn mcap_options(streaming: bool, compression: Compression) -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(compression.mcap())
        // zstd level 1 ("fast"): zstd is most of the writer thread's work; on a 4-joint
        // simulated session level 1 takes 16 % fewer instructions than the default level 3
        // (callgrind of `cargo bench --bench sim`) for a file of about the same size. For lz4
        // the crate passes the same number on: levels below 3 are LZ4's fast mode.
        .compression_level(ZSTD_LEVEL)
        // Multithreaded zstd output depends on the worker count (the default is the number of
        // physical CPUs): single-threaded keeps the bytes identical on every machine.
        .compression_threads(0)
        // The worker closes chunks itself (at 1 s of log time and at the same 1 MiB the crate
        // would), so that it knows what each flush made durable.
        .chunk_size(None)
        .library(library())
        .disable_seeking(streaming)
}

/// The header record's `library`: this toolkit's version and the `mcap` crate's (which
/// `ccp recover` writes with, and whose files `session::mcap_out` writes the same bytes as).
pub(crate) fn library() -> String {
    format!("ccp {} ({})", crate::FULL_VERSION, mcap::LIBRARY_IDENTIFIER)
}

fn write_header<W: Write>(
    w: &mut McapWriter<W>,
    header: &Header,
    encoding: Encoding,
) -> mcap::McapResult<()> {
    let mut metadata = header.metadata_record();
    if encoding.block().is_some() {
        // A block session says so in its version and names its encoding (the header refuses
        // these keys from the caller).
        metadata.insert(
            "format_version".into(),
            super::header::BLOCK_FORMAT_VERSION.to_string(),
        );
        metadata.insert(super::header::ENCODING_KEY.into(), encoding.name().into());
    }
    w.write_metadata(super::header::METADATA_NAME, &metadata)?;
    for a in &header.attachments {
        w.attach(
            header.start_t_ns,
            header.start_t_ns,
            &a.name,
            &a.media_type,
            &a.data,
        )?;
    }
    Ok(())
}

/// The channels added so far: topics by id, and their descriptions for a tap.
#[derive(Default)]
struct Added {
    encoding: Encoding,
    topics: BTreeMap<u16, String>,
    described: Vec<TapChannel>,
    proto: BTreeMap<u16, proto::MessageType>,
}

/// The message type of a catalogued schema (they all map: a unit test of `session::proto`).
fn message_type(def: &SchemaDef) -> mcap::McapResult<proto::MessageType> {
    proto::message_type(def).map_err(|e| mcap::McapError::Io(std::io::Error::other(e)))
}

fn add_channel<W: Write>(
    w: &mut McapWriter<W>,
    added: &mut Added,
    topic: &str,
    def: &SchemaDef,
    metadata: BTreeMap<String, String>,
) -> mcap::McapResult<u16> {
    // A block encoding writes the joint states as blocks; a tap still sees one `ccp.JointState`
    // per tick (the live view plots them), so it is shown the per-tick schema.
    let block = added
        .encoding
        .block()
        .zip(def.kind)
        .and_then(|(p, kind)| schema::block_for_kind(kind, p));
    let (file_def, tap_def) = match block {
        Some(b) => (b, def),
        None => (def, def),
    };
    let (schema_encoding, schema_data, message_encoding, file_type) = match added.encoding {
        Encoding::Json => (
            schema::SCHEMA_ENCODING,
            def.text.as_bytes().to_vec(),
            schema::MESSAGE_ENCODING,
            None,
        ),
        Encoding::Protobuf | Encoding::ProtobufBlock | Encoding::ProtobufBlockF32 => {
            let t = message_type(file_def)?;
            (
                proto::ENCODING,
                t.descriptor_set.clone(),
                proto::ENCODING,
                Some(t),
            )
        }
    };
    let schema_id = w.add_schema(file_def.name, schema_encoding, &schema_data)?;
    let id = w.add_channel(schema_id, topic, message_encoding, &metadata)?;
    added.topics.insert(id, topic.to_string());
    if let Some(t) = file_type {
        added.proto.insert(id, t);
    }
    let tap_schema = match std::ptr::eq(file_def, tap_def) {
        true => schema_data,
        false => message_type(tap_def)?.descriptor_set,
    };
    added.described.push(TapChannel {
        id,
        topic: topic.to_string(),
        schema_name: tap_def.name.to_string(),
        schema_encoding: schema_encoding.to_string(),
        schema_data: tap_schema,
        message_encoding: message_encoding.to_string(),
        metadata,
        per_tick: matches!(
            def.kind,
            Some(RecordKind::JointState | RecordKind::PilotTruth | RecordKind::CanFrame)
        ),
    });
    Ok(id)
}

fn add_channels<W: Write>(
    w: &mut McapWriter<W>,
    header: &Header,
    encoding: Encoding,
) -> mcap::McapResult<ChannelIds> {
    let mut topics = Added {
        encoding,
        ..Added::default()
    };
    let mut joints = Vec::new();
    for (i, name) in header.joints.iter().enumerate() {
        let meta = BTreeMap::from([
            ("joint".to_string(), name.clone()),
            ("joint_index".to_string(), i.to_string()),
        ]);
        joints.push(add_channel(
            w,
            &mut topics,
            &schema::joint_topic(name),
            &schema::JOINT_STATE,
            meta,
        )?);
    }
    let gait_event = add_channel(
        w,
        &mut topics,
        schema::GAIT_EVENT_TOPIC,
        &schema::GAIT_EVENT,
        BTreeMap::new(),
    )?;
    let pilot_truth = match header.pilot_truth {
        true => Some(add_channel(
            w,
            &mut topics,
            schema::PILOT_TRUTH_TOPIC,
            &schema::PILOT_TRUTH,
            BTreeMap::new(),
        )?),
        false => None,
    };
    let can_frame = match header.can_frames && header.can_buses.is_empty() {
        true => Some(add_channel(
            w,
            &mut topics,
            schema::CAN_FRAME_TOPIC,
            &schema::CAN_FRAME,
            BTreeMap::new(),
        )?),
        false => None,
    };
    let mut can_buses = Vec::new();
    for (i, name) in header.can_buses.iter().enumerate() {
        if !header.can_frames {
            break;
        }
        let meta = BTreeMap::from([
            ("bus".to_string(), name.clone()),
            ("bus_index".to_string(), i.to_string()),
        ]);
        can_buses.push(add_channel(
            w,
            &mut topics,
            &schema::can_bus_topic(name),
            &schema::CAN_FRAME,
            meta,
        )?);
    }
    for JsonChannel { topic, schema } in &header.json_channels {
        add_channel(w, &mut topics, topic, schema, BTreeMap::new())?;
    }
    Ok(ChannelIds {
        joints,
        gait_event,
        pilot_truth,
        can_frame,
        can_buses,
        topics: topics.topics,
        described: topics.described,
        proto: topics.proto,
        block: match encoding.block() {
            Some(precision) => Some(BlockTypes {
                precision,
                joint_state: message_type(&schema::JOINT_STATE)?,
                pilot_truth: message_type(&schema::PILOT_TRUTH)?,
            }),
            None => None,
        },
    })
}

fn json_topics(header: &Header, ids: &ChannelIds) -> HashMap<String, u16> {
    let wanted: Vec<&str> = header
        .json_channels
        .iter()
        .map(|c| c.topic.as_str())
        .collect();
    ids.topics
        .iter()
        .filter(|(_, t)| wanted.contains(&t.as_str()))
        .map(|(&id, t)| (t.clone(), id))
        .collect()
}

// Debug by hand: the queue and the thread have none worth printing.
impl std::fmt::Debug for SessionSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SessionSink")
            .field("free_slots", &self.producer.slots())
            .field("dropped", &self.dropped())
            .field("rejected", &self.rejected())
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for JsonSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut topics: Vec<&String> = self.topics.keys().collect();
        topics.sort_unstable();
        f.debug_struct("JsonSink")
            .field("topics", &topics)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for SessionWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SessionWriter")
            .field("dropped", &self.dropped())
            .field("running", &self.thread.is_some())
            .finish_non_exhaustive()
    }
}
