//! The writer thread: drains the realtime queue and the JSON channel into the MCAP file.
//!
//! Determinism rules (the same records give the same bytes):
//! - a chunk is closed before a message whose log time is a chunk period (1 s) or more past
//!   the chunk's first message: chunk boundaries follow log time, not wall time;
//! - a JSON message with log time T waits until a realtime record later than T is written (or
//!   the session finishes), and pending JSON messages go out in (T, order of submission), so
//!   the interleaving does not depend on when the thread happened to look at each queue;
//! - with a wall clock configured, the writer also flushes (and writes pending JSON) once per
//!   wall period while messages flow; that trades byte-identity for bounded data loss.
//!
//! On a write error (disk full) the thread keeps the partial output (a file's `.partial`),
//! marks the session failed (the control loop sees it through the sink and stops), and counts
//! what the run still sends until it finishes, so that `finish` can say what was lost.
//!
//! With a block encoding (`session::block`) the joint states of each joint (and the pilot
//! truth) gather in an open block, closed for every channel at once when one is full (256
//! ticks) or a tick's strap torque presence (the truth's joints) differs from its block's, at
//! a wall flush, and at the end. While blocks are open,
//! every other message is held and written after them, so that the file's order keeps the
//! rule a reader relies on: every joint state up to a message's log time precedes it. A tap
//! is shown each tick's `ccp.JointState` as it comes, and a held message when it is held.
//!
//! When the queue is empty the thread sleeps 1 ms: the producer never signals it (a wake-up
//! would be a system call in the tick), and a 16 k-record queue covers seconds of data.

use super::block::{Columns, Precision, TruthColumns};
use super::event::{Assembler, Event};
use super::header::END_METADATA_NAME;
use super::json;
use super::mcap_out::{McapWriter, Written, MESSAGE_RECORD_OVERHEAD};
use super::options::{Tap, WallClock, WriterOptions};
use super::proto;
use super::record::{Record, RecordKind};
use super::writer::{ChannelIds, Shared};
use super::SessionError;
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{mpsc, Arc};
use std::time::Duration;

/// What the handle sends to the thread.
pub(crate) enum Control {
    /// A message for a JSON channel.
    Json {
        channel: u16,
        t_ns: u64,
        value: serde_json::Value,
    },
    /// Write what is queued and close the session.
    Finish { extra: Extra },
}

/// The metadata entries a `Finish` adds to the session's end (`extra`).
type Extra = BTreeMap<String, String>;

/// What the thread reports when it has closed the session.
pub(crate) struct Outcome {
    pub written: BTreeMap<String, u64>,
    pub bytes: u64,
    pub chunks: u32,
}

/// Why the thread stopped without a finished session, and what its output holds.
pub(crate) struct Failure {
    pub error: SessionError,
    /// False when there is nothing to report beyond the error (abandoned, commit failed).
    pub wrote: bool,
    /// Messages in the chunks flushed before the failure, and their latest log time.
    pub kept_messages: u64,
    pub kept_until_t_ns: Option<u64>,
    /// Messages written into the chunk that failed, records left in the queue or sent after
    /// the failure, JSON messages never written.
    pub unwritten: u64,
    /// The partial file kept.
    pub partial: Option<PathBuf>,
}

impl Failure {
    pub(crate) fn bare(error: SessionError) -> Box<Self> {
        Box::new(Self {
            error,
            wrote: false,
            kept_messages: 0,
            kept_until_t_ns: None,
            unwritten: 0,
            partial: None,
        })
    }
}

/// After a write error: keeps what was written (a file's partial file), returns its path.
pub(crate) type Keep<W> = Box<dyn FnOnce(W) -> Option<PathBuf> + Send>;

/// Puts the finished output in place (rename a temporary file, flush a stream); returns its
/// size in bytes.
pub(crate) type Commit<W> = Box<dyn FnOnce(W) -> Result<u64, SessionError> + Send>;

/// Records handled between two looks at the control channel and the wall clock.
const BATCH: usize = 1024;
const IDLE: Duration = Duration::from_millis(1);
/// A chunk is closed before a message once it holds more than this, uncompressed: the `mcap`
/// crate's default, applied here so that every chunk is closed by [`Worker::flush`].
const CHUNK_MAX_BYTES: u64 = mcap::WriteOptions::DEFAULT_CHUNK_SIZE;

struct WallFlush {
    clock: Box<dyn WallClock>,
    period: Duration,
    last: Duration,
}

pub(crate) struct Worker<W: Write + Seek> {
    mcap: McapWriter<W>,
    ids: ChannelIds,
    joints: Vec<String>,
    consumer: rtrb::Consumer<Record>,
    events: rtrb::Consumer<Event>,
    assembler: Assembler,
    /// The channel of each registered JSON topic.
    topics: BTreeMap<String, u16>,
    rx: mpsc::Receiver<Control>,
    shared: Arc<Shared>,
    target: String,
    commit: Commit<W>,
    keep: Keep<W>,
    /// Messages written, and the latest log time among them.
    written: u64,
    last_t_ns: Option<u64>,
    /// `written` and `last_t_ns` at the last successful flush: what the output surely holds.
    kept: (u64, Option<u64>),
    /// Records and messages taken for writing when a write failed.
    in_flight: u64,
    /// MCAP sequence number per channel id: the message's index in its channel.
    sequence: BTreeMap<u16, u32>,
    buf: Vec<u8>,
    chunk_period_ns: u64,
    chunk_start_ns: Option<u64>,
    /// Uncompressed bytes in the open chunk.
    chunk_bytes: u64,
    /// JSON messages waiting for their turn, by (log time, submission number).
    pending: BTreeMap<(u64, u64), (u16, serde_json::Value)>,
    submitted: u64,
    wall: Option<WallFlush>,
    /// Messages written since the last flush.
    dirty: bool,
    finish: Option<Extra>,
    /// Shown every message written (the live view).
    tap: Option<Box<dyn Tap>>,
    /// With a block encoding: the open blocks and the messages held behind them.
    blocks: Option<Blocks>,
}

/// The open joint-state blocks of a block encoding, and the messages held until they close.
struct Blocks {
    precision: Precision,
    /// The per-tick `ccp.JointState` and `ccp.PilotTruth` types, for the tap.
    tick: super::writer::BlockTypes,
    /// One open block per joint.
    open: Vec<Columns>,
    /// The open block of `/pilot/truth`.
    truth: TruthColumns,
    /// Held messages: channel, log time, and their bytes' end in `held_bytes`.
    held: Vec<(u16, u64, usize)>,
    held_bytes: Vec<u8>,
}

impl Blocks {
    fn any_open(&self) -> bool {
        !self.truth.is_empty() || self.open.iter().any(|c| !c.is_empty())
    }

    /// Records in the open blocks and messages held: what a failure loses besides.
    fn unwritten(&self) -> u64 {
        let records: usize = self.open.iter().map(Columns::len).sum();
        (records + self.truth.len() + self.held.len()) as u64
    }
}

enum Step {
    Busy,
    Idle,
    Finish,
    Abandon,
}

impl<W: Write + Seek> Worker<W> {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        mcap: McapWriter<W>,
        ids: ChannelIds,
        joints: Vec<String>,
        (consumer, events): (rtrb::Consumer<Record>, rtrb::Consumer<Event>),
        rx: mpsc::Receiver<Control>,
        shared: Arc<Shared>,
        options: WriterOptions,
        target: String,
        (commit, keep): (Commit<W>, Keep<W>),
    ) -> Self {
        let mut tap = options.tap;
        if let Some(t) = &mut tap {
            t.channels(&ids.described);
        }
        let wall = options.wall_clock.map(|mut clock| WallFlush {
            last: clock.elapsed(),
            clock,
            period: options.wall_flush_period,
        });
        let topics = ids.topics.iter().map(|(&id, t)| (t.clone(), id)).collect();
        let blocks = ids.block.clone().map(|tick| Blocks {
            precision: tick.precision,
            tick,
            open: ids.joints.iter().map(|_| Columns::new()).collect(),
            truth: TruthColumns::new(),
            held: Vec::new(),
            held_bytes: Vec::new(),
        });
        Self {
            mcap,
            ids,
            joints,
            consumer,
            events,
            assembler: Assembler::default(),
            topics,
            rx,
            shared,
            target,
            commit,
            keep,
            written: 0,
            last_t_ns: None,
            kept: (0, None),
            in_flight: 0,
            sequence: BTreeMap::new(),
            buf: Vec::with_capacity(1024),
            chunk_period_ns: options.chunk_period_ns,
            chunk_start_ns: None,
            chunk_bytes: 0,
            pending: BTreeMap::new(),
            submitted: 0,
            wall,
            dirty: false,
            finish: None,
            tap,
            blocks,
        }
    }

    /// Runs until finished or abandoned. Abandoned, the output is discarded; after a write
    /// error it is kept (see [`Self::fail`]).
    pub(crate) fn run(mut self) -> Result<Outcome, Box<Failure>> {
        let result = self.write_all();
        if let Some(t) = &mut self.tap {
            t.close();
        }
        match result {
            Ok(Some(extra)) => self.close(extra),
            Ok(None) => {
                self.discard();
                Err(Failure::bare(SessionError::Stopped))
            }
            Err(e) => Err(self.fail(e)),
        }
    }

    /// A write failed: refuse further records, count what the run still sends until it
    /// finishes, keep the partial output.
    fn fail(mut self, error: SessionError) -> Box<Failure> {
        self.shared.failed.store(true, Ordering::Release);
        self.shared.closed.store(true, Ordering::Release);
        let in_blocks = self.blocks.as_ref().map_or(0, Blocks::unwritten);
        let unwritten = self.written - self.kept.0 + self.in_flight + in_blocks + self.drain();
        let keep = std::mem::replace(&mut self.keep, Box::new(|_| None));
        let partial = keep(self.mcap.into_inner());
        Box::new(Failure {
            error,
            wrote: true,
            kept_messages: self.kept.0,
            kept_until_t_ns: self.kept.1,
            unwritten,
            partial,
        })
    }

    /// After a failure: takes and counts every record and JSON message until `finish` (or the
    /// handle is dropped). Pushes after the failure are refused and counted by the sink.
    fn drain(&mut self) -> u64 {
        let mut n = 0u64;
        loop {
            while self.consumer.pop().is_ok() {
                n += 1;
            }
            self.receive();
            if self.finish.is_some() || self.shared.abandoned.load(Ordering::Acquire) {
                break;
            }
            std::thread::sleep(IDLE);
        }
        // Everything pushed before `finish` is visible now.
        while self.consumer.pop().is_ok() {
            n += 1;
        }
        self.receive();
        n + self.pending.len() as u64
    }

    /// The main loop: `Some(extra)` when finishing, `None` when abandoned.
    fn write_all(&mut self) -> Result<Option<Extra>, SessionError> {
        loop {
            match self.step()? {
                Step::Busy => {}
                Step::Idle => std::thread::sleep(IDLE),
                Step::Abandon => return Ok(None),
                Step::Finish => break,
            }
        }
        // Everything pushed before `finish` is visible now: the Finish message was sent after it.
        while let Ok(record) = self.consumer.pop() {
            self.write_realtime(record)?;
        }
        self.receive();
        self.write_pending(u64::MAX, true)?;
        self.close_blocks()?;
        Ok(self.finish.take())
    }

    fn step(&mut self) -> Result<Step, SessionError> {
        if self.shared.abandoned.load(Ordering::Acquire) {
            return Ok(Step::Abandon);
        }
        let mut n = 0;
        while n < BATCH {
            let Ok(record) = self.consumer.pop() else {
                break;
            };
            self.write_realtime(record)?;
            n += 1;
        }
        self.receive();
        self.wall_flush()?;
        Ok(match (self.finish.is_some(), n) {
            (true, _) => Step::Finish,
            (false, 0) => Step::Idle,
            (false, _) => Step::Busy,
        })
    }

    /// Moves what the event queue and the control channel hold into `pending` (or notes the
    /// finish request). Events first: the loop's own messages keep their order whatever the
    /// moment the thread looks (a JSON message from another thread has no place among them).
    fn receive(&mut self) {
        while let Ok(e) = self.events.pop() {
            let before = self.assembler.incomplete;
            let message = self.assembler.take(e, &self.joints);
            let lost = self.assembler.incomplete - before;
            if lost > 0 {
                self.shared
                    .events_dropped
                    .fetch_add(lost, Ordering::Relaxed);
            }
            let Some(m) = message else { continue };
            match self.topics.get(m.topic) {
                Some(&channel) => {
                    self.pending
                        .insert((m.t_ns, self.submitted), (channel, m.value));
                    self.submitted += 1;
                }
                None => {
                    self.shared.events_dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        while let Ok(c) = self.rx.try_recv() {
            match c {
                Control::Json {
                    channel,
                    t_ns,
                    value,
                } => {
                    self.pending
                        .insert((t_ns, self.submitted), (channel, value));
                    self.submitted += 1;
                }
                Control::Finish { extra } => self.finish = Some(extra),
            }
        }
    }

    fn write_realtime(&mut self, record: Record) -> Result<(), SessionError> {
        // A JSON message sent before this record was pushed is visible now (the queue's
        // release/acquire orders them), so the placement rule does not depend on timing.
        self.receive();
        let result = match self.write_pending(record.t_ns(), false) {
            Ok(()) => self.write_record(record),
            Err(e) => Err(e),
        };
        if result.is_err() {
            // Taken from the queue, never written.
            self.in_flight += 1;
        }
        result
    }

    fn write_record(&mut self, record: Record) -> Result<(), SessionError> {
        let channel = self.channel_of(&record)?;
        match (&self.blocks, &record) {
            (Some(_), Record::JointState(s)) => {
                self.block_record(s)?;
                return self.show_tap(channel, &record);
            }
            (Some(_), Record::PilotTruth(t)) => {
                self.truth_record(t)?;
                return self.show_tap(channel, &record);
            }
            _ => {}
        }
        self.buf.clear();
        let encoded = match self.ids.proto.get(&channel) {
            Some(t) => proto::encode_record(&record, &t.numbers, &self.joints, &mut self.buf)
                .map_err(json::EncodeError::from),
            None => json::encode(&record, &self.joints, &mut self.buf),
        };
        encoded.map_err(|message| self.encode_err(channel, message))?;
        self.write_message(channel, record.t_ns())
    }

    /// A joint state into its joint's open block (closing every block first when it does not
    /// fit).
    fn block_record(&mut self, s: &super::record::JointState) -> Result<(), SessionError> {
        let j = usize::from(s.joint);
        let fits = self
            .blocks
            .as_ref()
            .and_then(|b| b.open.get(j))
            .is_some_and(|c| c.fits(s));
        if !fits {
            self.close_blocks()?;
        }
        let Some(b) = &mut self.blocks else {
            return Ok(());
        };
        match b.open.get_mut(j) {
            Some(c) => c.push(s),
            // `channel_of` found the joint's channel, so it has a block.
            None => {
                return Err(SessionError::Encode {
                    topic: RecordKind::JointState.name().to_string(),
                    source: json::EncodeError::NoChannel,
                })
            }
        }
        Ok(())
    }

    /// A pilot truth into the open truth block (closing every block first when it does not
    /// fit).
    fn truth_record(&mut self, t: &super::record::PilotTruth) -> Result<(), SessionError> {
        if !self.blocks.as_ref().is_some_and(|b| b.truth.fits(t)) {
            self.close_blocks()?;
        }
        let Some(b) = &mut self.blocks else {
            return Ok(());
        };
        b.truth.push(t);
        Ok(())
    }

    /// A block session's record shown to the live tap, if any, as its per-tick message (the
    /// tap is shown one message per record whatever the file's encoding).
    fn show_tap(&mut self, channel: u16, record: &Record) -> Result<(), SessionError> {
        let (Some(b), true) = (&self.blocks, self.tap.is_some()) else {
            return Ok(());
        };
        let numbers = match record {
            Record::PilotTruth(_) => &b.tick.pilot_truth.numbers,
            _ => &b.tick.joint_state.numbers,
        };
        self.buf.clear();
        if let Err(e) = proto::encode_record(record, numbers, &self.joints, &mut self.buf) {
            return Err(self.encode_err(channel, e.into()));
        }
        if let Some(tap) = &mut self.tap {
            tap.message(channel, record.t_ns(), &self.buf);
        }
        Ok(())
    }

    /// Writes every open block (the joints in order, then the truth), then the messages held
    /// behind them.
    fn close_blocks(&mut self) -> Result<(), SessionError> {
        let Some(mut b) = self.blocks.take() else {
            return Ok(());
        };
        let result = self.write_blocks(&mut b);
        self.blocks = Some(b);
        result
    }

    fn write_blocks(&mut self, b: &mut Blocks) -> Result<(), SessionError> {
        for j in 0..b.open.len() {
            let Some(t0) = b.open[j].first_t_ns() else {
                continue;
            };
            let channel = self.ids.joints[j];
            self.buf.clear();
            let encoded = match self.ids.proto.get(&channel) {
                Some(t) => {
                    b.open[j].encode(&t.numbers, &self.joints[j], b.precision, &mut self.buf)
                }
                None => Err(proto::ProtoError::WrongType),
            };
            encoded.map_err(|e| self.encode_err(channel, e.into()))?;
            let ticks = b.open[j].len() as u64;
            b.open[j].clear();
            if let Err(e) = self.put_message(channel, t0, false) {
                self.in_flight += ticks;
                return Err(e);
            }
        }
        if let (Some(t0), Some(channel)) = (b.truth.first_t_ns(), self.ids.pilot_truth) {
            self.buf.clear();
            let encoded = match self.ids.proto.get(&channel) {
                Some(t) => b
                    .truth
                    .encode(&t.numbers, &self.joints, b.precision, &mut self.buf),
                None => Err(proto::ProtoError::WrongType),
            };
            encoded.map_err(|e| self.encode_err(channel, e.into()))?;
            let ticks = b.truth.len() as u64;
            b.truth.clear();
            if let Err(e) = self.put_message(channel, t0, false) {
                self.in_flight += ticks;
                return Err(e);
            }
        }
        let mut start = 0;
        for (k, &(channel, t, end)) in b.held.iter().enumerate() {
            self.buf.clear();
            self.buf.extend_from_slice(&b.held_bytes[start..end]);
            start = end;
            if let Err(e) = self.put_message(channel, t, false) {
                self.in_flight += (b.held.len() - k) as u64;
                b.held.clear();
                return Err(e);
            }
        }
        b.held.clear();
        b.held_bytes.clear();
        Ok(())
    }

    /// Writes the pending JSON messages logged before `t_ns` (`all`: every one).
    fn write_pending(&mut self, t_ns: u64, all: bool) -> Result<(), SessionError> {
        while let Some(entry) = self.pending.first_entry() {
            if !all && entry.key().0 >= t_ns {
                break;
            }
            let ((t, _), (channel, value)) = entry.remove_entry();
            self.buf.clear();
            let encoded = match self.ids.proto.get(&channel) {
                Some(m) => proto::encode_value(&value, &m.desc, &mut self.buf)
                    .map_err(json::EncodeError::from),
                None => {
                    serde_json::to_writer(&mut self.buf, &value).map_err(json::EncodeError::from)
                }
            };
            let result = match encoded {
                Ok(()) => self.write_message(channel, t),
                Err(e) => Err(self.encode_err(channel, e)),
            };
            if result.is_err() {
                // Taken from `pending`, never written.
                self.in_flight += 1;
                return result;
            }
        }
        Ok(())
    }

    fn channel_of(&self, record: &Record) -> Result<u16, SessionError> {
        let id = match record {
            Record::JointState(s) => self.ids.joints.get(usize::from(s.joint)).copied(),
            Record::GaitEvent(_) => Some(self.ids.gait_event),
            Record::PilotTruth(_) => self.ids.pilot_truth,
            Record::CanFrame(f) => match self.ids.can_buses.is_empty() {
                true => self.ids.can_frame,
                false => self.ids.can_buses.get(usize::from(f.bus)).copied(),
            },
        };
        // The sink refuses such records, so reaching this is a bug; report it, do not panic.
        id.ok_or_else(|| SessionError::Encode {
            topic: record.kind().name().to_string(),
            source: json::EncodeError::NoChannel,
        })
    }

    /// Writes the message in `buf`, or holds it behind the open blocks.
    fn write_message(&mut self, channel: u16, t_ns: u64) -> Result<(), SessionError> {
        if let Some(b) = self.blocks.as_mut().filter(|b| b.any_open()) {
            b.held_bytes.extend_from_slice(&self.buf);
            b.held.push((channel, t_ns, b.held_bytes.len()));
            if let Some(t) = &mut self.tap {
                t.message(channel, t_ns, &self.buf);
            }
            return Ok(());
        }
        self.put_message(channel, t_ns, true)
    }

    /// Writes the message in `buf` into the file (closing the chunk first by the chunk rules);
    /// `tap`: shows it to the tap.
    fn put_message(&mut self, channel: u16, t_ns: u64, tap: bool) -> Result<(), SessionError> {
        let late = self
            .chunk_start_ns
            .is_some_and(|start| t_ns >= start.saturating_add(self.chunk_period_ns));
        if late {
            self.flush()?;
        } else if self.chunk_bytes > CHUNK_MAX_BYTES {
            // The log-time rule still counts from the first chunk of the second, as it did
            // when the crate closed such chunks: chunks end on whole seconds of log time.
            let start = self.chunk_start_ns;
            self.flush()?;
            self.chunk_start_ns = start;
        }
        let sequence = self.sequence.entry(channel).or_insert(0);
        let this = *sequence;
        *sequence = sequence.wrapping_add(1);
        self.mcap
            .write_message(channel, this, t_ns, t_ns, &self.buf)
            .map_err(|e| self.write_err(e))?;
        if let Some(t) = self.tap.as_mut().filter(|_| tap) {
            t.message(channel, t_ns, &self.buf);
        }
        self.chunk_start_ns.get_or_insert(t_ns);
        self.chunk_bytes += (MESSAGE_RECORD_OVERHEAD + self.buf.len()) as u64;
        self.dirty = true;
        self.written += 1;
        self.last_t_ns = Some(self.last_t_ns.map_or(t_ns, |t| t.max(t_ns)));
        Ok(())
    }

    /// Closes the current chunk and flushes the output.
    fn flush(&mut self) -> Result<(), SessionError> {
        self.mcap.flush().map_err(|e| self.write_err(e))?;
        self.kept = (self.written, self.last_t_ns);
        self.chunk_start_ns = None;
        self.chunk_bytes = 0;
        self.dirty = false;
        if let Some(w) = &mut self.wall {
            w.last = w.clock.elapsed();
        }
        Ok(())
    }

    fn wall_flush(&mut self) -> Result<(), SessionError> {
        let Some(w) = &mut self.wall else {
            return Ok(());
        };
        let due = w.clock.elapsed().saturating_sub(w.last) >= w.period;
        let open = self.blocks.as_ref().is_some_and(Blocks::any_open);
        if due && (self.dirty || open || !self.pending.is_empty()) {
            self.write_pending(u64::MAX, true)?;
            // The blocks too, so that a kill loses no more than without them.
            self.close_blocks()?;
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the `ccp_end` record, the summary and footer, and commits the output.
    fn close(mut self, extra: Extra) -> Result<Outcome, Box<Failure>> {
        let stats = match self.write_end(extra) {
            Ok(s) => s,
            Err(e) => return Err(self.fail(e)),
        };
        let written = self
            .ids
            .topics
            .iter()
            .map(|(id, topic)| {
                (
                    topic.clone(),
                    stats.channel_message_counts.get(id).copied().unwrap_or(0),
                )
            })
            .collect();
        let commit = std::mem::replace(&mut self.commit, Box::new(|_| Ok(0)));
        let bytes = commit(self.mcap.into_inner()).map_err(Failure::bare)?;
        Ok(Outcome {
            written,
            bytes,
            chunks: stats.chunk_count,
        })
    }

    fn write_end(&mut self, extra: BTreeMap<String, String>) -> Result<Written, SessionError> {
        let metadata = self.end_metadata(extra);
        self.mcap
            .write_metadata(END_METADATA_NAME, &metadata)
            .map_err(|e| self.write_err(e))?;
        self.mcap.finish().map_err(|e| self.write_err(e))
    }

    fn end_metadata(&self, extra: Extra) -> BTreeMap<String, String> {
        let dropped = self.shared.dropped_counts();
        let rejected = self.shared.rejected_counts();
        let mut m = extra;
        let messages: u64 = self.sequence.values().map(|&n| u64::from(n)).sum();
        m.insert("messages_written".into(), messages.to_string());
        m.insert("records_dropped".into(), dropped.total().to_string());
        m.insert("records_rejected".into(), rejected.total().to_string());
        m.insert(
            "events_dropped".into(),
            self.shared
                .events_dropped
                .load(Ordering::Relaxed)
                .to_string(),
        );
        for kind in RecordKind::ALL {
            m.insert(
                format!("dropped_{}", kind.name()),
                dropped.get(kind).to_string(),
            );
            m.insert(
                format!("rejected_{}", kind.name()),
                rejected.get(kind).to_string(),
            );
        }
        m
    }

    /// Drops the output without writing a summary (for a file: the temporary file goes).
    fn discard(self) {
        // No summary: an abandoned stream must not look complete.
        drop(self.mcap.into_inner());
    }

    fn write_err(&self, source: mcap::McapError) -> SessionError {
        SessionError::Write {
            target: self.target.clone(),
            source,
        }
    }

    fn encode_err(&self, channel: u16, source: json::EncodeError) -> SessionError {
        let topic = self.ids.topics.get(&channel).cloned().unwrap_or_default();
        SessionError::Encode { topic, source }
    }
}

/// Commit for a file: flush, sync, rename the temporary file over the target.
pub(crate) fn commit_file(path: PathBuf) -> Commit<std::io::BufWriter<tempfile::NamedTempFile>> {
    Box::new(move |mut w| {
        let io_err = |source| SessionError::Io {
            target: path.display().to_string(),
            source,
        };
        let bytes = w.stream_position().map_err(io_err)?;
        let tmp = w.into_inner().map_err(|e| io_err(e.into_error()))?;
        tmp.as_file().sync_all().map_err(io_err)?;
        tmp.persist(&path).map_err(|e| io_err(e.error))?;
        Ok(bytes)
    })
}

/// Keep for a file: the partial file stays for `ccp recover` (the bytes still buffered are
/// the start of the chunk that failed, of no use).
/// `name` is the partial file as the user would write it (relative if the target was).
pub(crate) fn keep_file(name: PathBuf) -> Keep<std::io::BufWriter<tempfile::NamedTempFile>> {
    Box::new(move |w| {
        let (tmp, _) = w.into_parts();
        tmp.keep().ok().map(|_| name)
    })
}

/// The writer a stream is wrapped in: no seeking, buffered.
pub(crate) type StreamOut = mcap::write::NoSeek<std::io::BufWriter<Box<dyn Write + Send>>>;

/// Commit for a stream: flush it.
pub(crate) fn commit_stream() -> Commit<StreamOut> {
    Box::new(|mut w| {
        let io_err = |source| SessionError::Io {
            target: "the output stream".to_string(),
            source,
        };
        w.flush().map_err(io_err)?;
        w.stream_position().map_err(io_err)
    })
}
