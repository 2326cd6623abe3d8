//! Reading sessions back: the summary for `ccp inspect`, decoded records for the later stages.
//!
//! Everything is built on one linear scan (`session::scan`): the `ccp` metadata record comes
//! first and gives the format version and the joint list; channels are recognised by their
//! schema name ([`super::schema::CATALOGUE`]). Errors are typed ([`ReadError`]): not an MCAP
//! file, truncated (with how much was readable), not a ccp session or another format version,
//! an unknown schema, a message that does not parse.

use super::header::{is_joint_name, FORMAT_VERSION, METADATA_NAME};
use super::json;
use super::record::{CanFrame, GaitEvent, JointState, Record, RecordKind, MAX_JOINTS};
use super::scan::Scanner;
use super::schema::{self, MESSAGE_ENCODING, SCHEMA_ENCODING};
use super::ReadError;
use mcap::records::Record as McapRecord;
use std::collections::{BTreeMap, HashMap};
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

/// The decoded messages of a session, in file order.
pub struct Records<'a> {
    session: Session<'a>,
    only: Option<[bool; 4]>,
    /// With `only`: the JSON channels still wanted.
    json: Vec<String>,
}

/// The messages of `bytes`, decoded; an unknown schema is an error.
pub fn records(bytes: &[u8]) -> Records<'_> {
    Records {
        session: Session::new(bytes),
        only: None,
        json: Vec::new(),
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
            let message = match self.session.next_item()? {
                Ok(Item::Message(m)) => m,
                Ok(_) => continue,
                Err(e) => return Some(Err(e)),
            };
            let Some(channel) = self.session.channels.get(&message.channel) else {
                return Some(Err(ReadError::UnknownChannel {
                    id: message.channel,
                }));
            };
            if self.wanted(channel) {
                return Some(self.session.decode(&message));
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
        .filter(|&v| v == FORMAT_VERSION)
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
