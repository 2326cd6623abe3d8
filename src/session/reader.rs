//! Reading sessions back: the summary for `ccp inspect`, decoded records for the later stages.
//!
//! Everything is built on one linear scan (`session::scan`): the `ccp` metadata record comes
//! first and gives the format version and the joint list; channels are recognised by their
//! schema name ([`super::schema::CATALOGUE`]). Errors are typed ([`ReadError`]): not an MCAP
//! file, truncated (with how much was readable), not a ccp session or another format version,
//! an unknown schema, a message that does not parse.
//!
//! A block session's joint-state messages (`session::block`) are expanded into the same
//! records as the default's, and yielded in the default's order: the writer puts every joint
//! state up to a message's log time before that message, and writes the messages it held
//! behind a set of blocks before the next set, so a record of a block is held until a message
//! of another channel at a later or equal time, or a block starting after it, shows that
//! nothing earlier can follow (the records of one tick in joint order, before the tick's other
//! messages; a CAN frame stamped before the tick's joint states but logged after them comes
//! after them here).

use super::block::Precision;
use super::header::{is_joint_name, BLOCK_FORMAT_VERSION, FORMAT_VERSION, METADATA_NAME};
use super::json;
use super::record::{CanFrame, GaitEvent, JointState, Record, RecordKind, MAX_JOINTS};
use super::scan::Scanner;
use super::schema::{self, MESSAGE_ENCODING, SCHEMA_ENCODING};
use super::ReadError;
use mcap::records::Record as McapRecord;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::Path;

/// One channel of a session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSummary {
    /// Topic, e.g. `/joint/knee_right/state`.
    pub topic: String,
    /// Schema name, e.g. `ccp.JointState` (empty when the channel has none).
    pub schema: String,
    /// Messages on it.
    pub messages: u64,
    /// First and last log time, ns.
    pub time_range_ns: Option<(u64, u64)>,
}

/// One attachment of a session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentSummary {
    /// Name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Size, bytes.
    pub bytes: u64,
}

/// What a session holds, without its messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Summary {
    /// `format_version` of the `ccp` metadata.
    pub format_version: u32,
    /// Version of the `ccp` that wrote it.
    pub toolkit_version: String,
    /// Joint names.
    pub joints: Vec<String>,
    /// Every metadata record, by name (`ccp`, and `ccp_end` when the session was finished).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Channels, in channel-id order.
    pub channels: Vec<ChannelSummary>,
    /// Attachments, in file order.
    pub attachments: Vec<AttachmentSummary>,
    /// All messages.
    pub messages: u64,
    /// First and last log time over all messages, ns.
    pub time_range_ns: Option<(u64, u64)>,
    /// Chunks.
    pub chunks: u64,
    /// Size of the file, bytes.
    pub bytes: u64,
}

impl Summary {
    /// Summarises a complete session.
    pub fn from_bytes(bytes: &[u8]) -> Result<Summary, ReadError> {
        let (summary, truncation) = Self::from_readable_bytes(bytes)?;
        match truncation {
            Some(e) => Err(e),
            None => Ok(summary),
        }
    }

    /// Summarises what is readable: a truncated session gives the summary of its complete
    /// records and the [`ReadError::Truncated`] saying where it ends. Other errors fail.
    pub fn from_readable_bytes(bytes: &[u8]) -> Result<(Summary, Option<ReadError>), ReadError> {
        let mut scan = Session::new(bytes);
        let mut attachments = Vec::new();
        let mut truncation = None;
        while let Some(item) = scan.next_item() {
            match item {
                Ok(Item::Attachment(a)) => attachments.push(a),
                Ok(_) => {}
                Err(e @ ReadError::Truncated { .. }) => truncation = Some(e),
                Err(e) => return Err(e),
            }
        }
        match (scan.into_summary(attachments), truncation) {
            (Ok(summary), truncation) => Ok((summary, truncation)),
            // Cut before its `ccp` metadata: being truncated is the news, not "not a session".
            (Err(ReadError::NotASession(_)), Some(t)) => Err(t),
            (Err(e), _) => Err(e),
        }
    }

    /// Reads and summarises the session at `path`.
    pub fn from_path(path: &Path) -> Result<Summary, ReadError> {
        let bytes = read_file(path)?;
        Self::from_bytes(&bytes).map_err(|e| e.in_file(path))
    }

    /// The channel on `topic`.
    pub fn channel(&self, topic: &str) -> Option<&ChannelSummary> {
        self.channels.iter().find(|c| c.topic == topic)
    }
}

/// Reads a whole session file.
pub fn read_file(path: &Path) -> Result<Vec<u8>, ReadError> {
    std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A decoded message.
#[derive(Debug, Clone, PartialEq)]
pub enum Decoded {
    /// A realtime record.
    Record(Record),
    /// A message of a JSON channel (one registered through `Header::json_channels`).
    Json {
        /// Its topic.
        topic: String,
        /// Log time, ns.
        t_ns: u64,
        /// The message.
        value: serde_json::Value,
    },
}

/// The decoded messages of a session, in file order (a block session's joint states expanded
/// and in the order of the default's file: see the module's documentation).
pub struct Records<'a> {
    session: Session<'a>,
    only: Option<[bool; 4]>,
    /// With `only`: the JSON channels still wanted.
    json: Vec<String>,
    blocks: Expanded,
}

/// A block session's records read from blocks but not yet yielded.
#[derive(Default)]
struct Expanded {
    /// In [`Expanded::key`] order.
    queue: VecDeque<Record>,
    /// What is ready to be yielded, in order.
    ready: VecDeque<Result<Decoded, ReadError>>,
    /// A block's records, as decoded.
    states: Vec<JointState>,
    truths: Vec<super::record::PilotTruth>,
    ended: bool,
}

impl Expanded {
    fn new() -> Self {
        Self::default()
    }

    /// A tick's joint states (in joint order) before its pilot truth, as the loop logs them.
    fn key(r: &Record) -> (u64, u8, u8) {
        match r {
            Record::JointState(s) => (s.t_ns, 0, s.joint),
            other => (other.t_ns(), 1, 0),
        }
    }

    /// Makes every queued record before `key` ready.
    fn release_before(&mut self, key: (u64, u8, u8)) {
        while self.queue.front().is_some_and(|r| Self::key(r) < key) {
            let r = self.queue.pop_front().expect("checked");
            self.ready.push_back(Ok(Decoded::Record(r)));
        }
    }

    /// Makes every queued record up to `t_ns` ready.
    fn release(&mut self, t_ns: u64) {
        match t_ns.checked_add(1) {
            Some(t) => self.release_before((t, 0, 0)),
            None => self.release_before((u64::MAX, u8::MAX, u8::MAX)),
        }
        if t_ns == u64::MAX {
            let rest: Vec<Record> = self.queue.drain(..).collect();
            self.ready
                .extend(rest.into_iter().map(|r| Ok(Decoded::Record(r))));
        }
    }

    /// Before a message of another channel at `t_ns`: the records logged before it. A gait
    /// event comes after its tick's joint states and before its tick's truth.
    fn release_for(&mut self, t_ns: u64, gait_event: bool) {
        match gait_event {
            true => self.release_before((t_ns, 1, 0)),
            false => self.release(t_ns),
        }
    }

    /// Releases the records before a block's first tick (the messages held behind the blocks
    /// before it have been read), then merges the block's records (`states` or `truths`, in
    /// tick order) into the queue.
    fn take_block(&mut self) {
        let block: Vec<Record> = self
            .states
            .drain(..)
            .map(Record::JointState)
            .chain(self.truths.drain(..).map(Record::PilotTruth))
            .collect();
        if let Some(first) = block.first() {
            self.release_before((first.t_ns(), 0, 0));
        }
        let in_order = match (self.queue.back(), block.first()) {
            (Some(b), Some(f)) => Self::key(b) <= Self::key(f),
            _ => true,
        };
        if in_order {
            self.queue.extend(block);
        } else {
            let old = std::mem::take(&mut self.queue);
            let mut a = old.into_iter().peekable();
            let mut b = block.into_iter().peekable();
            loop {
                let take_a = match (a.peek(), b.peek()) {
                    (Some(x), Some(y)) => Self::key(x) <= Self::key(y),
                    (Some(_), None) => true,
                    (None, Some(_)) => false,
                    (None, None) => break,
                };
                let next = if take_a { a.next() } else { b.next() };
                self.queue.extend(next);
            }
        }
    }
}

/// The messages of `bytes`, decoded; an unknown schema is an error.
pub fn records(bytes: &[u8]) -> Records<'_> {
    Records {
        session: Session::new(bytes),
        only: None,
        json: Vec::new(),
        blocks: Expanded::new(),
    }
}

/// The messages of the session `reader` gives, decoded, read as they come: memory holds one
/// chunk at a time (about 1 MiB), not the file. `name` (the file) names it in an I/O error.
/// A truncated stream ends with [`ReadError::Truncated`], whose `total_bytes` is what was read.
pub fn records_from_reader<'a>(reader: impl std::io::Read + 'a, name: &Path) -> Records<'a> {
    let reader = std::io::BufReader::with_capacity(1 << 16, reader);
    Records {
        session: Session::with_scanner(Scanner::from_reader(reader, name.to_path_buf()), 0),
        only: None,
        json: Vec::new(),
        blocks: Expanded::new(),
    }
}

impl Records<'_> {
    /// Only the records of `kinds`; messages of other channels, also of unknown schemas, are
    /// skipped without decoding.
    pub fn only(mut self, kinds: &[RecordKind]) -> Self {
        let mut set = [false; 4];
        for k in kinds {
            set[k.index()] = true;
        }
        self.only = Some(set);
        self
    }

    /// With [`only`](Self::only): also the messages of these JSON channels.
    pub fn and_json(mut self, topics: &[&str]) -> Self {
        self.json = topics.iter().map(|t| t.to_string()).collect();
        self
    }

    /// Whether the session has a channel on `topic` (every channel of a ccp session is
    /// known once its first message has been read).
    pub fn has_channel(&self, topic: &str) -> bool {
        self.session.channels.values().any(|c| c.topic == topic)
    }

    /// The joint names (known once the first item has been read).
    pub fn joints(&self) -> &[String] {
        &self.session.joints
    }

    /// The metadata records read so far, by name (the `ccp` record precedes every message).
    pub fn metadata(&self) -> &BTreeMap<String, BTreeMap<String, String>> {
        &self.session.metadata
    }

    /// Keeps the data of the first attachment called `name` as it is read (attachments
    /// precede the messages in a ccp session): [`attachment`](Self::attachment). For one pass
    /// over a session where [`attachment`](super::attachment) and [`Summary`] would each scan
    /// it again.
    pub fn keep_attachment(mut self, name: &str) -> Self {
        self.session.keep = Some(name.to_string());
        self
    }

    /// The attachment [`keep_attachment`](Self::keep_attachment) asked for, once read.
    pub fn attachment(&self) -> Option<&[u8]> {
        self.session.kept.as_deref()
    }

    /// The toolkit version of the `ccp` metadata; an error if none was read (not a ccp
    /// session, as [`Summary::from_bytes`] says it).
    pub fn toolkit_version(&self) -> Result<&str, ReadError> {
        self.session.require_ccp()?;
        Ok(self.session.ccp.as_ref().map_or("", |c| c.1.as_str()))
    }

    /// The precision of the joint-state blocks, if the channels read so far include a block
    /// channel (`None`: one message per joint and tick, every float as written).
    pub fn block_precision(&self) -> Option<Precision> {
        self.session.channels.values().find_map(|c| c.block)
    }

    fn wanted(&self, channel: &Channel) -> bool {
        match (self.only, channel.kind) {
            (None, _) => true,
            (Some(set), ChannelKind::Realtime(k)) => set[k.index()],
            (Some(_), ChannelKind::Json) => self.json.contains(&channel.topic),
            (Some(_), _) => false,
        }
    }
}

impl Iterator for Records<'_> {
    type Item = Result<Decoded, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(x) = self.blocks.ready.pop_front() {
                return Some(x);
            }
            if self.blocks.ended {
                return None;
            }
            let message = match self.session.next_item() {
                Some(Ok(Item::Message(m))) => m,
                Some(Ok(_)) => continue,
                Some(Err(e)) => {
                    // What was read before the error comes first.
                    self.blocks.release(u64::MAX);
                    self.blocks.ready.push_back(Err(e));
                    continue;
                }
                None => {
                    self.blocks.release(u64::MAX);
                    self.blocks.ended = true;
                    continue;
                }
            };
            let Some(channel) = self.session.channels.get(&message.channel) else {
                self.blocks.release(u64::MAX);
                self.blocks.ready.push_back(Err(ReadError::UnknownChannel {
                    id: message.channel,
                }));
                continue;
            };
            let wanted = self.wanted(channel);
            if let Some(precision) = channel.block {
                if !wanted {
                    continue;
                }
                let blocks = &mut self.blocks;
                blocks.states.clear();
                blocks.truths.clear();
                let decoded = self.session.decode_block(
                    &message,
                    precision,
                    &mut blocks.states,
                    &mut blocks.truths,
                );
                match decoded {
                    Ok(()) => blocks.take_block(),
                    Err(e) => {
                        blocks.release(u64::MAX);
                        blocks.ready.push_back(Err(e));
                    }
                }
                continue;
            }
            // Every block record up to this message's time precedes it in the file.
            let gait = channel.kind == ChannelKind::Realtime(RecordKind::GaitEvent);
            self.blocks.release_for(message.log_time, gait);
            if wanted {
                let decoded = self.session.decode(&message);
                self.blocks.ready.push_back(decoded);
            }
        }
    }
}

/// The joint states per joint and the gait events of a session: what `learn-ccp` and
/// `report` work on.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectories {
    /// Joint names; `states[i]` belongs to `joints[i]`.
    pub joints: Vec<String>,
    /// Joint states of each joint, in file (tick) order.
    pub states: Vec<Vec<JointState>>,
    /// Gait events, in file order.
    pub gait_events: Vec<GaitEvent>,
}

impl Trajectories {
    /// Reads the joint states and gait events of a complete session; other channels are
    /// skipped.
    pub fn from_bytes(bytes: &[u8]) -> Result<Trajectories, ReadError> {
        let mut it = records(bytes).only(&[RecordKind::JointState, RecordKind::GaitEvent]);
        let mut t = Trajectories::default();
        for item in it.by_ref() {
            match item? {
                Decoded::Record(Record::JointState(s)) => {
                    let j = usize::from(s.joint);
                    if t.states.len() <= j {
                        t.states.resize_with(j + 1, Vec::new);
                    }
                    t.states[j].push(s);
                }
                Decoded::Record(Record::GaitEvent(e)) => t.gait_events.push(e),
                _ => {}
            }
        }
        t.joints = it.joints().to_vec();
        t.states.resize_with(t.joints.len(), Vec::new);
        Ok(t)
    }

    /// The states of the joint called `name`.
    pub fn joint(&self, name: &str) -> Option<&[JointState]> {
        let i = self.joints.iter().position(|j| j == name)?;
        self.states.get(i).map(Vec::as_slice)
    }
}

/// The bytes of the attachment called `name`, if the session has one.
pub fn attachment(bytes: &[u8], name: &str) -> Result<Option<Vec<u8>>, ReadError> {
    let mut scan = Scanner::new(bytes);
    for record in scan.by_ref() {
        if let McapRecord::Attachment { header, data, .. } = record? {
            if header.name == name {
                return Ok(Some(data.into_owned()));
            }
        }
    }
    Ok(None)
}

/// How a channel's messages are decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ChannelKind {
    Realtime(RecordKind),
    Json,
    Unknown,
}

struct Channel {
    topic: String,
    schema: String,
    encoding: String,
    kind: ChannelKind,
    /// A protobuf channel's message type (`None`: JSON).
    proto: Option<super::proto::MessageType>,
    /// A joint-state block channel's precision (`session::block`).
    block: Option<Precision>,
    /// For a joint-state channel: the joint index its topic names.
    joint: Option<u8>,
    /// For a CAN channel of one bus of several (`/can/<bus>/frames`): its `bus_index`.
    bus: u8,
    messages: u64,
    time_range_ns: Option<(u64, u64)>,
}

struct Message {
    channel: u16,
    log_time: u64,
    data: Vec<u8>,
}

enum Item {
    Message(Message),
    Attachment(AttachmentSummary),
    Other,
}

/// The scan plus what it has learnt: metadata, schemas, channels.
struct Session<'a> {
    scan: Scanner<'a>,
    bytes: u64,
    ccp: Option<(u32, String)>,
    joints: Vec<String>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    schemas: HashMap<u16, (String, String)>,
    channels: BTreeMap<u16, Channel>,
    /// The attachment whose data is kept ([`Records::keep_attachment`]), and its data.
    keep: Option<String>,
    kept: Option<Vec<u8>>,
}

impl<'a> Session<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self::with_scanner(Scanner::new(bytes), bytes.len() as u64)
    }

    fn with_scanner(scan: Scanner<'a>, bytes: u64) -> Self {
        Self {
            scan,
            bytes,
            ccp: None,
            joints: Vec::new(),
            metadata: BTreeMap::new(),
            schemas: HashMap::new(),
            channels: BTreeMap::new(),
            keep: None,
            kept: None,
        }
    }

    fn next_item(&mut self) -> Option<Result<Item, ReadError>> {
        let record = match self.scan.next()? {
            Ok(r) => r,
            Err(e) => return Some(Err(e)),
        };
        Some(self.absorb(record))
    }

    fn absorb(&mut self, record: McapRecord<'_>) -> Result<Item, ReadError> {
        match record {
            McapRecord::Metadata(m) => self.absorb_metadata(m)?,
            McapRecord::Schema { header, .. } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding));
            }
            McapRecord::Channel(c) => self.absorb_channel(c)?,
            McapRecord::Attachment { header, data, .. } => {
                if self.kept.is_none() && self.keep.as_deref() == Some(header.name.as_str()) {
                    self.kept = Some(data.to_vec());
                }
                return Ok(Item::Attachment(AttachmentSummary {
                    name: header.name,
                    media_type: header.media_type,
                    bytes: data.len() as u64,
                }));
            }
            McapRecord::Message { header, data } => {
                return self.absorb_message(header, data.into_owned())
            }
            _ => {}
        }
        Ok(Item::Other)
    }

    fn absorb_metadata(&mut self, m: mcap::records::Metadata) -> Result<(), ReadError> {
        if m.name == METADATA_NAME && self.ccp.is_none() {
            let (version, toolkit, joints) = parse_ccp_metadata(&m.metadata)?;
            self.ccp = Some((version, toolkit));
            self.joints = joints;
        }
        self.metadata.insert(m.name, m.metadata);
        Ok(())
    }

    /// A session's `ccp` metadata precedes its channels: anything else is not ours.
    fn require_ccp(&self) -> Result<(), ReadError> {
        match self.ccp {
            Some(_) => Ok(()),
            None => Err(ReadError::NotASession(format!(
                "no `{METADATA_NAME}` metadata record before the first channel"
            ))),
        }
    }

    fn absorb_channel(&mut self, c: mcap::records::Channel) -> Result<(), ReadError> {
        self.require_ccp()?;
        let (schema, encoding) = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
        // The reader dispatches on the channel's encoding: JSON with a JSON Schema, or
        // protobuf whose message type is the one `session::proto` derives from the same schema.
        let mut proto = None;
        let kind = match schema::by_name(&schema) {
            Some(def) if encoding == SCHEMA_ENCODING && c.message_encoding == MESSAGE_ENCODING => {
                def.kind.map_or(ChannelKind::Json, ChannelKind::Realtime)
            }
            Some(def)
                if encoding == super::proto::ENCODING
                    && c.message_encoding == super::proto::ENCODING =>
            {
                match super::proto::message_type(def) {
                    Ok(t) => {
                        proto = Some(t);
                        def.kind.map_or(ChannelKind::Json, ChannelKind::Realtime)
                    }
                    Err(_) => ChannelKind::Unknown,
                }
            }
            _ => ChannelKind::Unknown,
        };
        let joint = schema::joint_of_topic(&c.topic)
            .and_then(|name| self.joints.iter().position(|j| j == name))
            .and_then(|i| u8::try_from(i).ok());
        if kind == ChannelKind::Realtime(RecordKind::JointState) && joint.is_none() {
            return Err(ReadError::NotASession(format!(
                "channel {} carries joint states but names none of the joints {:?}",
                c.topic, self.joints
            )));
        }
        let block = match (&proto, schema::by_name(&schema)) {
            (Some(_), Some(def)) => schema::block_precision(def),
            _ => None,
        };
        let bus = c
            .metadata
            .get("bus_index")
            .and_then(|b| b.parse().ok())
            .unwrap_or(0);
        let channel = Channel {
            topic: c.topic,
            schema,
            encoding: c.message_encoding,
            kind,
            proto,
            block,
            joint,
            bus,
            messages: 0,
            time_range_ns: None,
        };
        self.channels.insert(c.id, channel);
        Ok(())
    }

    fn absorb_message(
        &mut self,
        header: mcap::records::MessageHeader,
        data: Vec<u8>,
    ) -> Result<Item, ReadError> {
        let channel =
            self.channels
                .get_mut(&header.channel_id)
                .ok_or(ReadError::UnknownChannel {
                    id: header.channel_id,
                })?;
        channel.messages += 1;
        widen(&mut channel.time_range_ns, header.log_time);
        Ok(Item::Message(Message {
            channel: header.channel_id,
            log_time: header.log_time,
            data,
        }))
    }

    fn decode(&self, m: &Message) -> Result<Decoded, ReadError> {
        let channel = &self.channels[&m.channel];
        let bad = |reason: super::MessageProblem| ReadError::BadMessage {
            topic: channel.topic.clone(),
            index: channel.messages - 1,
            t_ns: m.log_time,
            reason,
        };
        // A protobuf message is decoded straight into its record (`proto::decode_record`), or
        // into the JSON value the JSON encoding writes for the other channels: the same
        // records and values, bit for bit, from either encoding.
        match (channel.kind, &channel.proto) {
            (ChannelKind::Realtime(kind), proto) => {
                let record = match proto {
                    Some(t) => super::proto::decode_record(kind, &m.data, &t.numbers, &self.joints)
                        .map_err(Into::into),
                    None => json::decode(kind, &m.data, &self.joints).map_err(Into::into),
                }
                .map_err(&bad)?;
                check_record(&record, m.log_time, channel.joint).map_err(|e| bad(e.into()))?;
                let record = match record {
                    Record::CanFrame(f) => Record::CanFrame(CanFrame {
                        bus: channel.bus,
                        ..f
                    }),
                    r => r,
                };
                Ok(Decoded::Record(record))
            }
            (ChannelKind::Json, proto) => {
                let value = match proto {
                    Some(t) => {
                        super::proto::decode_value(&m.data, &t.desc).map_err(|e| bad(e.into()))?
                    }
                    None => serde_json::from_slice(&m.data).map_err(|e| bad(e.into()))?,
                };
                Ok(Decoded::Json {
                    topic: channel.topic.clone(),
                    t_ns: m.log_time,
                    value,
                })
            }
            (ChannelKind::Unknown, _) => Err(ReadError::UnknownSchema {
                topic: channel.topic.clone(),
                schema: channel.schema.clone(),
                encoding: channel.encoding.clone(),
            }),
        }
    }

    /// Expands a block message of a joint-state channel into `states`, of the truth channel
    /// into `truths`.
    fn decode_block(
        &self,
        m: &Message,
        precision: Precision,
        states: &mut Vec<JointState>,
        truths: &mut Vec<super::record::PilotTruth>,
    ) -> Result<(), ReadError> {
        let channel = &self.channels[&m.channel];
        let bad = |reason: super::MessageProblem| ReadError::BadMessage {
            topic: channel.topic.clone(),
            index: channel.messages - 1,
            t_ns: m.log_time,
            reason,
        };
        let Some(t) = &channel.proto else {
            return Err(bad(super::proto::ProtoError::WrongType.into()));
        };
        let first = match channel.kind {
            ChannelKind::Realtime(RecordKind::PilotTruth) => {
                super::block::decode_truth_block(
                    &m.data,
                    &t.numbers,
                    precision,
                    &self.joints,
                    truths,
                )
                .map_err(|e| bad(e.into()))?;
                truths.first().copied().map(Record::PilotTruth)
            }
            _ => {
                super::block::decode_block(&m.data, &t.numbers, precision, &self.joints, states)
                    .map_err(|e| bad(e.into()))?;
                states.first().copied().map(Record::JointState)
            }
        };
        if let Some(first) = first {
            check_record(&first, m.log_time, channel.joint).map_err(|e| bad(e.into()))?;
        }
        Ok(())
    }

    fn into_summary(self, attachments: Vec<AttachmentSummary>) -> Result<Summary, ReadError> {
        self.require_ccp()?;
        let progress = self.scan.progress();
        let (format_version, toolkit_version) = self.ccp.unwrap_or_default();
        let time_range_ns = self
            .channels
            .values()
            .filter_map(|c| c.time_range_ns)
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)));
        let channels = self
            .channels
            .into_values()
            .map(|c| ChannelSummary {
                topic: c.topic,
                schema: c.schema,
                messages: c.messages,
                time_range_ns: c.time_range_ns,
            })
            .collect();
        Ok(Summary {
            format_version,
            toolkit_version,
            joints: self.joints,
            metadata: self.metadata,
            channels,
            attachments,
            messages: progress.messages,
            time_range_ns,
            chunks: progress.chunks,
            bytes: self.bytes,
        })
    }
}

/// The log time is the record's own time, and a joint state is on its joint's channel.
fn check_record(record: &Record, log_time: u64, joint: Option<u8>) -> Result<(), RecordMismatch> {
    if record.t_ns() != log_time {
        return Err(RecordMismatch::Time {
            t_ns: record.t_ns(),
            log_time,
        });
    }
    if let (Record::JointState(s), Some(j)) = (record, joint) {
        if s.joint != j {
            return Err(RecordMismatch::Joint {
                record: s.joint,
                channel: j,
            });
        }
    }
    Ok(())
}

/// A decoded record that does not belong where it was logged.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RecordMismatch {
    /// Its time is not the message's log time.
    #[error("t_ns {t_ns} differs from the log time {log_time}")]
    Time {
        /// The record's `t_ns`.
        t_ns: u64,
        /// The message's log time.
        log_time: u64,
    },
    /// A joint state on another joint's channel.
    #[error("joint index {record} on the channel of joint index {channel}")]
    Joint {
        /// The record's joint.
        record: u8,
        /// The channel's joint.
        channel: u8,
    },
}

fn parse_ccp_metadata(
    m: &BTreeMap<String, String>,
) -> Result<(u32, String, Vec<String>), ReadError> {
    let get = |key: &str| {
        m.get(key).ok_or_else(|| {
            ReadError::NotASession(format!("the `{METADATA_NAME}` metadata has no `{key}`"))
        })
    };
    let found = get("format_version")?;
    let version = found
        .parse::<u32>()
        .ok()
        .filter(|&v| v == FORMAT_VERSION || v == BLOCK_FORMAT_VERSION)
        .ok_or_else(|| ReadError::WrongVersion {
            found: found.clone(),
        })?;
    let toolkit = get("toolkit_version")?.clone();
    let joints_text = get("joints")?;
    let joints: Vec<String> = serde_json::from_str(joints_text).map_err(|e| {
        ReadError::NotASession(format!(
            "`joints` {joints_text:?} is not a JSON list of names: {e}"
        ))
    })?;
    if joints.is_empty() || joints.len() > MAX_JOINTS || !joints.iter().all(|j| is_joint_name(j)) {
        return Err(ReadError::NotASession(format!(
            "`joints` {joints_text:?}: expected 1 to {MAX_JOINTS} names [a-z][a-z0-9_]*"
        )));
    }
    Ok((version, toolkit, joints))
}

/// Widens a channel's (first, last) log time to include `t`.
pub(crate) fn widen(range: &mut Option<(u64, u64)>, t: u64) {
    *range = Some(range.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
}
