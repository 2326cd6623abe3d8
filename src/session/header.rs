//! What a session records before its first tick: joints, configuration, attachments, channels.
//!
//! The header makes a session self-contained (the run configuration as RON text and the model
//! and parameter files as attachments) and fixes every channel up front, so that the writer
//! never has to register a channel while the control loop runs. [`Header::validate`] checks it
//! before any byte is written.

use super::record::MAX_JOINTS;
use super::schema::{self, SchemaDef};
use super::SessionError;
use std::collections::{BTreeMap, BTreeSet};

/// The `format_version` this toolkit writes (one message per record) and reads, in the `ccp`
/// metadata record; a block session has [`BLOCK_FORMAT_VERSION`].
pub const FORMAT_VERSION: u32 = 1;

/// Name of the metadata record written at the start of a session.
pub const METADATA_NAME: &str = "ccp";
/// Name of the metadata record written by `finish` (absent when a session was cut short).
pub const END_METADATA_NAME: &str = "ccp_end";

/// Keys of the `ccp` metadata record that the toolkit sets itself.
pub const RESERVED_KEYS: [&str; 5] = [
    "format_version",
    "toolkit_version",
    "joints",
    "config_ron",
    ENCODING_KEY,
];

/// The `ccp` metadata key naming a block session's encoding (`protobuf-block`,
/// `protobuf-block-f32`); absent in a session of one message per record.
pub const ENCODING_KEY: &str = "encoding";

/// `format_version` of a session whose joint states are blocks (`session::block`): a reader
/// of only [`FORMAT_VERSION`] refuses it by its version instead of by an unknown schema.
pub const BLOCK_FORMAT_VERSION: u32 = 2;

/// The session header: everything known before the control loop starts.
#[derive(Debug, Clone, Default)]
pub struct Header {
    /// Joint names, 1 to [`MAX_JOINTS`], lowercase `[a-z][a-z0-9_]*`, unique. A record's
    /// joint index points into this list.
    pub joints: Vec<String>,
    /// The full run configuration as RON text.
    pub config_ron: String,
    /// Extra key/values for the `ccp` metadata record (not one of [`RESERVED_KEYS`]).
    pub metadata: BTreeMap<String, String>,
    /// Files stored in the session (the model and params RON files), unique names.
    pub attachments: Vec<Attachment>,
    /// Create `/pilot/truth` (simulation).
    pub pilot_truth: bool,
    /// Create `/can/frames` (`--log-can`).
    pub can_frames: bool,
    /// With `can_frames`, the names of the buses of a run on one bus per group of joints
    /// (`--bus left=…,right=…`): one channel `/can/<name>/frames` per bus instead of
    /// `/can/frames` (a [`CanFrame`](super::CanFrame)'s `bus` is the index here). Empty: one
    /// bus. Names are letters, digits, `_` and `-` (as `--bus` groups), unique, at most 4.
    pub can_buses: Vec<String>,
    /// Channels written outside the tick through [`crate::session::JsonSink`].
    pub json_channels: Vec<JsonChannel>,
    /// Log time and creation time of the attachments, ns. Injected rather than read from a
    /// clock so that a simulated session is reproducible byte for byte.
    pub start_t_ns: u64,
}

/// A file stored in the session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// Name, e.g. the file name as given on the command line.
    pub name: String,
    /// Media type, e.g. `text/x-ron` (see [`RON_MEDIA_TYPE`]).
    pub media_type: String,
    /// The bytes.
    pub data: Vec<u8>,
}

/// Most buses of a session ([`Header::can_buses`]).
pub const MAX_CAN_BUSES: usize = 4;

/// The media type used for RON attachments.
pub const RON_MEDIA_TYPE: &str = "text/x-ron";

/// A channel written through [`crate::session::JsonSink`]: its topic and catalogued schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JsonChannel {
    /// Topic, starting with `/`.
    pub topic: String,
    /// Its schema, from [`schema::CATALOGUE`].
    pub schema: &'static SchemaDef,
}

impl JsonChannel {
    /// A channel `topic` with `schema`.
    pub fn new(topic: impl Into<String>, schema: &'static SchemaDef) -> Self {
        Self {
            topic: topic.into(),
            schema,
        }
    }
}

fn invalid(field: &'static str, message: impl Into<String>) -> SessionError {
    SessionError::Header {
        field,
        message: message.into(),
    }
}

/// A joint name is used in a topic and a JSON field: keep it to a safe alphabet.
pub(crate) fn is_joint_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

impl Header {
    /// A header for `joints` with `config_ron`, nothing else.
    pub fn new(joints: &[&str], config_ron: impl Into<String>) -> Self {
        Self {
            joints: joints.iter().map(|j| j.to_string()).collect(),
            config_ron: config_ron.into(),
            ..Self::default()
        }
    }

    /// Checks every field; the error names the field and the value.
    pub fn validate(&self) -> Result<(), SessionError> {
        self.validate_joints()?;
        self.validate_metadata()?;
        self.validate_attachments()?;
        self.validate_json_channels()?;
        self.validate_can_buses()
    }

    fn validate_can_buses(&self) -> Result<(), SessionError> {
        if self.can_buses.len() > MAX_CAN_BUSES {
            return Err(invalid(
                "can_buses",
                format!(
                    "{} buses given, expected at most {MAX_CAN_BUSES}",
                    self.can_buses.len()
                ),
            ));
        }
        let mut seen = BTreeSet::new();
        for b in &self.can_buses {
            let ok = !b.is_empty()
                && b.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !ok {
                return Err(invalid(
                    "can_buses",
                    format!("{b:?} is not a bus name (letters, digits, _ and -)"),
                ));
            }
            if !seen.insert(b) {
                return Err(invalid("can_buses", format!("{b:?} appears twice")));
            }
        }
        Ok(())
    }

    fn validate_joints(&self) -> Result<(), SessionError> {
        if self.joints.is_empty() || self.joints.len() > MAX_JOINTS {
            return Err(invalid(
                "joints",
                format!(
                    "{} joints given, expected 1 to {MAX_JOINTS}",
                    self.joints.len()
                ),
            ));
        }
        let mut seen = BTreeSet::new();
        for j in &self.joints {
            if !is_joint_name(j) {
                return Err(invalid(
                    "joints",
                    format!("{j:?} is not a joint name (expected [a-z][a-z0-9_]*)"),
                ));
            }
            if !seen.insert(j) {
                return Err(invalid("joints", format!("{j:?} appears twice")));
            }
        }
        Ok(())
    }

    fn validate_metadata(&self) -> Result<(), SessionError> {
        for key in self.metadata.keys() {
            if key.is_empty() || RESERVED_KEYS.contains(&key.as_str()) {
                return Err(invalid(
                    "metadata",
                    format!(
                        "key {key:?} is empty or reserved (reserved: {})",
                        RESERVED_KEYS.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_attachments(&self) -> Result<(), SessionError> {
        let mut seen = BTreeSet::new();
        for a in &self.attachments {
            if a.name.is_empty() || !seen.insert(&a.name) {
                return Err(invalid(
                    "attachments",
                    format!("name {:?} is empty or used twice", a.name),
                ));
            }
        }
        Ok(())
    }

    fn validate_json_channels(&self) -> Result<(), SessionError> {
        let mut seen: BTreeSet<String> = self.realtime_topics().into_iter().collect();
        for c in &self.json_channels {
            if !c.topic.starts_with('/') || !seen.insert(c.topic.clone()) {
                return Err(invalid(
                    "json_channels",
                    format!(
                        "topic {:?} does not start with / or is already used",
                        c.topic
                    ),
                ));
            }
            if c.schema.kind.is_some() || schema::by_name(c.schema.name) != Some(c.schema) {
                return Err(invalid(
                    "json_channels",
                    format!(
                        "{}: schema {} is a realtime record's or not catalogued",
                        c.topic, c.schema.name
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Every topic of a realtime record kind this header creates.
    pub fn realtime_topics(&self) -> Vec<String> {
        let mut topics: Vec<String> = self.joints.iter().map(|j| schema::joint_topic(j)).collect();
        topics.push(schema::GAIT_EVENT_TOPIC.to_string());
        if self.pilot_truth {
            topics.push(schema::PILOT_TRUTH_TOPIC.to_string());
        }
        if self.can_frames && self.can_buses.is_empty() {
            topics.push(schema::CAN_FRAME_TOPIC.to_string());
        }
        if self.can_frames {
            topics.extend(self.can_buses.iter().map(|b| schema::can_bus_topic(b)));
        }
        topics
    }

    /// The `ccp` metadata record: the reserved keys and the extra ones.
    pub fn metadata_record(&self) -> BTreeMap<String, String> {
        let mut m = self.metadata.clone();
        m.insert("format_version".into(), FORMAT_VERSION.to_string());
        m.insert("toolkit_version".into(), crate::FULL_VERSION.to_string());
        // A JSON array rather than a comma list, so that the reader needs no escaping rules.
        m.insert(
            "joints".into(),
            serde_json::Value::from(self.joints.clone()).to_string(),
        );
        m.insert("config_ron".into(), self.config_ron.clone());
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> Header {
        Header::new(&["hip_right", "knee_right"], "()")
    }

    fn field(h: &Header) -> &'static str {
        match h.validate() {
            Err(SessionError::Header { field, .. }) => field,
            other => panic!("expected a header error, got {other:?}"),
        }
    }

    #[test]
    fn a_plain_header_is_valid() {
        good().validate().unwrap();
    }

    #[test]
    fn joints_are_checked() {
        assert_eq!(field(&Header::new(&[], "")), "joints");
        assert_eq!(
            field(&Header::new(&["a", "b", "c", "d", "e"], "")),
            "joints"
        );
        assert_eq!(field(&Header::new(&["Knee"], "")), "joints");
        assert_eq!(field(&Header::new(&["knee/x"], "")), "joints");
        assert_eq!(field(&Header::new(&["knee", "knee"], "")), "joints");
    }

    #[test]
    fn reserved_metadata_keys_and_duplicate_attachments_are_refused() {
        let mut h = good();
        h.metadata.insert("joints".into(), "x".into());
        assert_eq!(field(&h), "metadata");
        let mut h = good();
        let a = Attachment {
            name: "m.ron".into(),
            media_type: RON_MEDIA_TYPE.into(),
            data: vec![],
        };
        h.attachments = vec![a.clone(), a];
        assert_eq!(field(&h), "attachments");
    }

    #[test]
    fn json_channels_need_a_fresh_topic_and_a_non_realtime_schema() {
        let mut h = good();
        h.json_channels
            .push(JsonChannel::new("/gait/event", &schema::GAIT_EVENT));
        assert_eq!(field(&h), "json_channels");
    }

    #[test]
    fn metadata_record_carries_the_reserved_keys() {
        let m = good().metadata_record();
        assert_eq!(m["format_version"], "1");
        assert_eq!(m["joints"], r#"["hip_right","knee_right"]"#);
        assert_eq!(m["config_ron"], "()");
    }
}
