//! The catalogue of channel schemas and the topic names.
//!
//! Each schema is the JSON Schema file of `schemas/session/`, embedded with `include_str!` so
//! that the schema stored in every session is byte for byte the documented one (the Python
//! validator checks this). The reader recognises a channel by its schema name, so a schema
//! that is not in [`CATALOGUE`] cannot be decoded.
//!
//! Adding a channel written outside the tick (`/rt/timing`, `/ccp/rollout`, …): add its schema
//! file, add one [`SchemaDef`] constant here and list it in [`CATALOGUE`], then register it in
//! the session header with [`crate::session::JsonChannel::new`].

use super::record::RecordKind;

/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

/// One channel schema: its name in the MCAP file and the JSON Schema text.
#[derive(Debug, PartialEq, Eq)]
pub struct SchemaDef {
    /// MCAP schema name (the schema's `title`), e.g. `ccp.JointState`.
    pub name: &'static str,
    /// File name in `schemas/session/`.
    pub file: &'static str,
    /// The JSON Schema (draft 2020-12).
    pub text: &'static str,
    /// The realtime record it describes; `None` for channels written through
    /// [`crate::session::JsonSink`].
    pub kind: Option<RecordKind>,
}

/// `/joint/<joint>/state`.
pub const JOINT_STATE: SchemaDef = SchemaDef {
    name: "ccp.JointState",
    file: "joint_state.json",
    text: include_str!("../../schemas/session/joint_state.json"),
    kind: Some(RecordKind::JointState),
};

/// `/joint/<joint>/state` with `--encoding protobuf-block`: 256 ticks a message, f64 columns
/// (`session::block`).
pub const JOINT_STATE_BLOCK: SchemaDef = SchemaDef {
    name: "ccp.JointStateBlock",
    file: "joint_state_block.json",
    text: include_str!("../../schemas/session/joint_state_block.json"),
    kind: Some(RecordKind::JointState),
};

/// `/joint/<joint>/state` with `--encoding protobuf-block-f32`: as [`JOINT_STATE_BLOCK`], the
/// floats rounded to f32.
pub const JOINT_STATE_BLOCK_F32: SchemaDef = SchemaDef {
    name: "ccp.JointStateBlockF32",
    file: "joint_state_block_f32.json",
    text: include_str!("../../schemas/session/joint_state_block_f32.json"),
    kind: Some(RecordKind::JointState),
};

/// `/pilot/truth` with `--encoding protobuf-block`: 256 ticks a message, f64 columns.
pub const PILOT_TRUTH_BLOCK: SchemaDef = SchemaDef {
    name: "ccp.PilotTruthBlock",
    file: "pilot_truth_block.json",
    text: include_str!("../../schemas/session/pilot_truth_block.json"),
    kind: Some(RecordKind::PilotTruth),
};

/// `/pilot/truth` with `--encoding protobuf-block-f32`: f32 columns.
pub const PILOT_TRUTH_BLOCK_F32: SchemaDef = SchemaDef {
    name: "ccp.PilotTruthBlockF32",
    file: "pilot_truth_block_f32.json",
    text: include_str!("../../schemas/session/pilot_truth_block_f32.json"),
    kind: Some(RecordKind::PilotTruth),
};

/// `/gait/event`.
pub const GAIT_EVENT: SchemaDef = SchemaDef {
    name: "ccp.GaitEvent",
    file: "gait_event.json",
    text: include_str!("../../schemas/session/gait_event.json"),
    kind: Some(RecordKind::GaitEvent),
};

/// `/pilot/truth`.
pub const PILOT_TRUTH: SchemaDef = SchemaDef {
    name: "ccp.PilotTruth",
    file: "pilot_truth.json",
    text: include_str!("../../schemas/session/pilot_truth.json"),
    kind: Some(RecordKind::PilotTruth),
};

/// `/can/frames`.
pub const CAN_FRAME: SchemaDef = SchemaDef {
    name: "ccp.CanFrame",
    file: "can_frame.json",
    text: include_str!("../../schemas/session/can_frame.json"),
    kind: Some(RecordKind::CanFrame),
};

/// `/session/log`: the session's event log, written through [`crate::session::JsonSink`].
pub const LOG: SchemaDef = SchemaDef {
    name: "foxglove.Log",
    file: "log.json",
    text: include_str!("../../schemas/session/log.json"),
    kind: None,
};

/// `/ccp/rollout`: a cycle of the learning schedule.
pub const CCP_ROLLOUT: SchemaDef = SchemaDef {
    name: "ccp.Rollout",
    file: "ccp_rollout.json",
    text: include_str!("../../schemas/session/ccp_rollout.json"),
    kind: None,
};

/// `/ccp/update`: an update of Θ.
pub const CCP_UPDATE: SchemaDef = SchemaDef {
    name: "ccp.Update",
    file: "ccp_update.json",
    text: include_str!("../../schemas/session/ccp_update.json"),
    kind: None,
};

/// `/safety/event`: the supervisor latching the safe state, or a signal's controlled stop.
pub const SAFETY_EVENT: SchemaDef = SchemaDef {
    name: "ccp.SafetyEvent",
    file: "safety_event.json",
    text: include_str!("../../schemas/session/safety_event.json"),
    kind: None,
};

/// `/rt/timing`: one second of the wall-clock loop's timing.
pub const RT_TIMING: SchemaDef = SchemaDef {
    name: "ccp.RtTiming",
    file: "rt_timing.json",
    text: include_str!("../../schemas/session/rt_timing.json"),
    kind: None,
};

/// Every schema this toolkit writes and reads.
pub const CATALOGUE: &[&SchemaDef] = &[
    &JOINT_STATE,
    &GAIT_EVENT,
    &PILOT_TRUTH,
    &CAN_FRAME,
    &LOG,
    &CCP_ROLLOUT,
    &CCP_UPDATE,
    &SAFETY_EVENT,
    &RT_TIMING,
    &JOINT_STATE_BLOCK,
    &JOINT_STATE_BLOCK_F32,
    &PILOT_TRUTH_BLOCK,
    &PILOT_TRUTH_BLOCK_F32,
];

/// The precision of a block schema's floats; `None` for a schema of one message per record.
pub fn block_precision(def: &SchemaDef) -> Option<super::block::Precision> {
    use super::block::Precision;
    match def.name {
        n if n == JOINT_STATE_BLOCK.name || n == PILOT_TRUTH_BLOCK.name => Some(Precision::F64),
        n if n == JOINT_STATE_BLOCK_F32.name || n == PILOT_TRUTH_BLOCK_F32.name => {
            Some(Precision::F32)
        }
        _ => None,
    }
}

/// The block schema of a realtime record `kind` in `precision`; `None` for a kind written one
/// message per record in every encoding (gait events, CAN frames).
pub fn block_for_kind(
    kind: RecordKind,
    precision: super::block::Precision,
) -> Option<&'static SchemaDef> {
    use super::block::Precision::{F32, F64};
    match (kind, precision) {
        (RecordKind::JointState, F64) => Some(&JOINT_STATE_BLOCK),
        (RecordKind::JointState, F32) => Some(&JOINT_STATE_BLOCK_F32),
        (RecordKind::PilotTruth, F64) => Some(&PILOT_TRUTH_BLOCK),
        (RecordKind::PilotTruth, F32) => Some(&PILOT_TRUTH_BLOCK_F32),
        _ => None,
    }
}

/// The schema of a realtime record kind.
pub const fn for_kind(kind: RecordKind) -> &'static SchemaDef {
    match kind {
        RecordKind::JointState => &JOINT_STATE,
        RecordKind::GaitEvent => &GAIT_EVENT,
        RecordKind::PilotTruth => &PILOT_TRUTH,
        RecordKind::CanFrame => &CAN_FRAME,
    }
}

/// The catalogued schema called `name`.
pub fn by_name(name: &str) -> Option<&'static SchemaDef> {
    CATALOGUE.iter().copied().find(|s| s.name == name)
}

/// Topic of the gait events.
pub const GAIT_EVENT_TOPIC: &str = "/gait/event";
/// Topic of the pilot truth.
pub const PILOT_TRUTH_TOPIC: &str = "/pilot/truth";
/// Topic of the CAN frames.
pub const CAN_FRAME_TOPIC: &str = "/can/frames";

/// Topic of the CAN frames of bus `name` of a session on one bus per group of joints
/// (`/can/left/frames`).
pub fn can_bus_topic(name: &str) -> String {
    format!("/can/{name}/frames")
}

/// The bus a topic `/can/<name>/frames` names (`None` for any other topic, `/can/frames`
/// included).
pub fn bus_of_topic(topic: &str) -> Option<&str> {
    let name = topic.strip_prefix("/can/")?.strip_suffix("/frames")?;
    (!name.is_empty() && !name.contains('/')).then_some(name)
}
/// Topic of the event log ([`LOG`]).
pub const LOG_TOPIC: &str = "/session/log";
/// Topic of the learning roll-outs.
pub const CCP_ROLLOUT_TOPIC: &str = "/ccp/rollout";
/// Topic of the updates of Θ.
pub const CCP_UPDATE_TOPIC: &str = "/ccp/update";
/// Topic of the loop timing.
pub const RT_TIMING_TOPIC: &str = "/rt/timing";
/// Topic of the safety events.
pub const SAFETY_EVENT_TOPIC: &str = "/safety/event";

/// Topic of a joint's states.
pub fn joint_topic(joint: &str) -> String {
    format!("/joint/{joint}/state")
}

/// The joint name in a joint-state topic.
pub fn joint_of_topic(topic: &str) -> Option<&str> {
    topic.strip_prefix("/joint/")?.strip_suffix("/state")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_titled_with_its_name_and_closed() {
        for s in CATALOGUE {
            let v: serde_json::Value = serde_json::from_str(s.text).expect(s.file);
            assert_eq!(v["title"], s.name, "{}", s.file);
            assert_eq!(v["additionalProperties"], false, "{}", s.file);
            assert_eq!(
                v["$schema"], "https://json-schema.org/draft/2020-12/schema",
                "{}",
                s.file
            );
        }
    }

    #[test]
    fn realtime_kinds_map_to_their_schema() {
        for kind in RecordKind::ALL {
            assert_eq!(for_kind(kind).kind, Some(kind));
            assert_eq!(for_kind(kind).file, format!("{}.json", kind.name()));
        }
    }

    #[test]
    fn joint_topics_round_trip() {
        assert_eq!(
            joint_of_topic(&joint_topic("knee_right")),
            Some("knee_right")
        );
        assert_eq!(joint_of_topic("/gait/event"), None);
    }
}
