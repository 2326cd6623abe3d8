//! The JSON form of the realtime records: encoding on the writer thread, decoding in the reader.
//!
//! Field names and units are those of `schemas/session/*.json`. Joint indices become names
//! here (the session's joint list is the dictionary). JSON has no NaN or infinity:
//! `serde_json` writes a non-finite float as `null`, and the decoder turns `null` back into
//! NaN, so a controller fault stays visible in the log instead of making the file unwritable.
//! Unknown fields are refused when decoding, as everywhere in the toolkit.
//!
//! Decoding is exact: `serde_json` without its `float_roundtrip` feature rounds the last bit
//! of about one float in six wrongly, so decimal numbers are first marked as strings
//! ([`mark_decimals`]) and then read by the standard library's correctly rounded parser.

use super::record::{
    CanDir, CanFrame, Foot, GaitEvent, GaitEventKind, JointState, PilotTruth, Record, MAX_JOINTS,
};
use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use std::fmt;

/// Starts a decimal number turned into a string by [`mark_decimals`]; a private-use
/// character, so that a genuine string in a float field is still refused.
const DECIMAL_MARK: char = '\u{E000}';

/// Appends the JSON of `record` to `out`; `joints` names the joint indices.
///
/// The caller has checked the indices (the sink refuses records with unknown joints), so an
/// out-of-range index here is a bug reported as an error rather than a panic.
pub(crate) fn encode(
    record: &Record,
    joints: &[String],
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    let name = |j: u8| {
        joints
            .get(usize::from(j))
            .map(String::as_str)
            .ok_or(EncodeError::JointIndex {
                joint: j,
                joints: joints.len(),
            })
    };
    let written = match record {
        Record::JointState(s) => {
            serde_json::to_writer(&mut *out, &JointStateOut::new(s, name(s.joint)?))
        }
        Record::GaitEvent(e) => serde_json::to_writer(&mut *out, &GaitEventWire::from(*e)),
        Record::PilotTruth(t) => {
            let joints = t
                .entries()
                .map(|(j, theta, dtheta)| {
                    Ok(TruthEntryOut {
                        joint: name(j)?,
                        theta_h_rad: theta,
                        dtheta_h_rad_s: dtheta,
                    })
                })
                .collect::<Result<Vec<_>, EncodeError>>()?;
            serde_json::to_writer(
                &mut *out,
                &PilotTruthOut {
                    t_ns: t.t_ns,
                    joints,
                },
            )
        }
        Record::CanFrame(f) => serde_json::to_writer(&mut *out, &CanFrameWire::from(*f)),
    };
    Ok(written?)
}

/// Why a message could not be encoded (a bug: the sink checks records before they are
/// queued).
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// The session has no channel for the record.
    #[error("no channel for this record in the session")]
    NoChannel,
    /// A record names a joint the session does not have.
    #[error("joint index {joint} is not one of the {joints} joints")]
    JointIndex {
        /// The record's joint.
        joint: u8,
        /// The session's joints.
        joints: usize,
    },
    /// The JSON writer failed.
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// The protobuf encoding failed.
    #[error(transparent)]
    Proto(#[from] super::proto::ProtoError),
}

/// The index of the joint `name` in the session's `joints`, as a record carries it; a name the
/// session does not have is [`DecodeError::UnknownJoint`].
pub(crate) fn joint_index(joints: &[String], name: &str) -> Result<u8, DecodeError> {
    joints
        .iter()
        .position(|j| j == name)
        .and_then(|i| u8::try_from(i).ok())
        .ok_or_else(|| DecodeError::UnknownJoint {
            name: name.to_string(),
            joints: joints.to_vec(),
        })
}

/// Why a message of a realtime channel could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// It is not the JSON of its record kind.
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// It names a joint the session does not have.
    #[error("joint {name:?} is not one of the session's joints {joints:?}")]
    UnknownJoint {
        /// The joint named.
        name: String,
        /// The session's joints.
        joints: Vec<String>,
    },
    /// A pilot truth of more joints than a plant has.
    #[error("{joints} joints, at most {} expected", MAX_JOINTS)]
    TooManyJoints {
        /// The joints it names.
        joints: usize,
    },
    /// A pilot truth naming a joint twice.
    #[error("a joint appears more than once")]
    DuplicateJoint,
    /// A CAN frame's id, `extended` and `dlc` are not a classic CAN frame.
    #[error("id {id:#x} (extended: {extended}) with dlc {dlc} is not a classic CAN frame")]
    NotClassicCan {
        /// The identifier.
        id: u32,
        /// Whether it is a 29-bit one.
        extended: bool,
        /// The data length code.
        dlc: u8,
    },
    /// A CAN frame's data is not `dlc` bytes of hex.
    #[error("data {data:?} is not {dlc} bytes of hex (dlc)")]
    DataLength {
        /// The data.
        data: String,
        /// The data length code.
        dlc: u8,
    },
    /// A CAN frame's data is not lowercase hex.
    #[error("data {0:?} is not lowercase hex")]
    NotHex(String),
    /// The protobuf message does not decode (`proto::decode_record`: a cut varint, a field
    /// past the end, the channel's message type another record's, a string not UTF-8; boxed:
    /// the reader's errors stay small).
    #[error(transparent)]
    Wire(Box<super::proto::ProtoError>),
    /// A protobuf field of another wire type than its type's.
    #[error("{field}: wire type {wire} does not fit the field")]
    WireType {
        /// The field.
        field: &'static str,
        /// The wire type found.
        wire: u32,
    },
    /// A required protobuf field is absent.
    #[error("missing field `{0}`")]
    Missing(&'static str),
    /// A column of a joint-state block (`session::block`) that is not one entry per tick.
    #[error("column {field} has {len} entries, the block's dt_ns has {ticks} (one per tick)")]
    BlockColumn {
        /// The column.
        field: &'static str,
        /// Its entries.
        len: usize,
        /// The block's ticks.
        ticks: usize,
    },
    /// An integer beyond its field's type (`cycle` beyond u32).
    #[error("{field}: {value} is out of range for {ty}")]
    IntOutOfRange {
        /// The field.
        field: &'static str,
        /// The value found.
        value: u64,
        /// The field's type (`u32`).
        ty: &'static str,
    },
    /// A name outside its field's closed set (`foot`, `kind`, `dir`).
    #[error("{field} {value:?} is not one of {expected}")]
    UnknownName {
        /// The field.
        field: &'static str,
        /// The name found.
        value: String,
        /// The names accepted.
        expected: &'static str,
    },
}

impl From<super::proto::ProtoError> for DecodeError {
    fn from(e: super::proto::ProtoError) -> Self {
        DecodeError::Wire(Box::new(e))
    }
}

/// Decodes one message of a realtime channel; `joints` maps names back to indices.
pub(crate) fn decode(
    kind: super::RecordKind,
    data: &[u8],
    joints: &[String],
) -> Result<Record, DecodeError> {
    use super::RecordKind as K;
    let index = |name: &str| joint_index(joints, name);
    let parse_err = DecodeError::Json;
    let marked = mark_decimals(data);
    let data = marked.as_slice();
    Ok(match kind {
        K::JointState => {
            let w: JointStateIn = serde_json::from_slice(data).map_err(parse_err)?;
            let joint = index(&w.joint)?;
            Record::JointState(w.into_record(joint))
        }
        K::GaitEvent => {
            let w: GaitEventWire = serde_json::from_slice(data).map_err(parse_err)?;
            Record::GaitEvent(w.into())
        }
        K::PilotTruth => {
            let w: PilotTruthIn = serde_json::from_slice(data).map_err(parse_err)?;
            Record::PilotTruth(w.into_record(index, joints.len())?)
        }
        K::CanFrame => {
            let w: CanFrameWire = serde_json::from_slice(data).map_err(parse_err)?;
            Record::CanFrame(w.try_into()?)
        }
    })
}

/// Copies `data` with every number that has a fraction or an exponent turned into a string
/// starting with [`DECIMAL_MARK`]; integers and strings are left alone. A malformed token is
/// copied as it is, for the float parser to refuse.
fn mark_decimals(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() + data.len() / 8);
    let (mut i, mut in_string) = (0, false);
    while i < data.len() {
        let c = data[i];
        let token_end = |from: usize| {
            data[from..]
                .iter()
                .position(|b| !matches!(b, b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E'))
                .map_or(data.len(), |p| from + p)
        };
        if in_string {
            // An escaped character is copied with its backslash, so `\"` does not end the string.
            let n = if c == b'\\' { 2 } else { 1 };
            out.extend_from_slice(&data[i..(i + n).min(data.len())]);
            in_string = c != b'"';
            i += n;
        } else if c == b'-' || c.is_ascii_digit() {
            let end = token_end(i);
            let token = &data[i..end];
            if token.iter().any(|b| matches!(b, b'.' | b'e' | b'E')) {
                out.push(b'"');
                out.extend_from_slice(DECIMAL_MARK.encode_utf8(&mut [0; 4]).as_bytes());
                out.extend_from_slice(token);
                out.push(b'"');
            } else {
                out.extend_from_slice(token);
            }
            i = end;
        } else {
            in_string = c == b'"';
            out.push(c);
            i += 1;
        }
    }
    out
}

/// A float field: a marked decimal (parsed exactly), an integer, or `null` (a value that was
/// not finite when written) as NaN.
fn nullable<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    struct Float;
    impl<'de> Visitor<'de> for Float {
        type Value = f64;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a number or null")
        }
        fn visit_str<E: de::Error>(self, s: &str) -> Result<f64, E> {
            let text = s
                .strip_prefix(DECIMAL_MARK)
                .ok_or_else(|| E::invalid_type(de::Unexpected::Str(s), &self))?;
            text.parse()
                .map_err(|_| E::custom(format!("{text} is not a number")))
        }
        fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
            Ok(v as f64)
        }
        fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
            Ok(v as f64)
        }
        fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
            Ok(v)
        }
        fn visit_unit<E: de::Error>(self) -> Result<f64, E> {
            Ok(f64::NAN)
        }
    }
    d.deserialize_any(Float)
}

/// For an optional field: absent is `None` (through `#[serde(default)]`), `null` is NaN.
fn nullable_present<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    Ok(Some(nullable(d)?))
}

#[derive(Serialize)]
struct JointStateOut<'a> {
    t_ns: u64,
    seq: u64,
    joint: &'a str,
    cycle: u32,
    phase: f64,
    theta_e_rad: f64,
    dtheta_e_rad_s: f64,
    theta_h_meas_rad: f64,
    dtheta_h_meas_rad_s: f64,
    y_rad: f64,
    dy_rad_s: f64,
    coupling: f64,
    torque_cmd_nm: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    torque_interaction_nm: Option<f64>,
    cost: f64,
}

impl<'a> JointStateOut<'a> {
    fn new(s: &JointState, joint: &'a str) -> Self {
        Self {
            t_ns: s.t_ns,
            seq: s.seq,
            joint,
            cycle: s.cycle,
            phase: s.phase,
            theta_e_rad: s.theta_e_rad,
            dtheta_e_rad_s: s.dtheta_e_rad_s,
            theta_h_meas_rad: s.theta_h_meas_rad,
            dtheta_h_meas_rad_s: s.dtheta_h_meas_rad_s,
            y_rad: s.y_rad,
            dy_rad_s: s.dy_rad_s,
            coupling: s.coupling,
            torque_cmd_nm: s.torque_cmd_nm,
            torque_interaction_nm: s.torque_interaction_nm,
            cost: s.cost,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointStateIn {
    t_ns: u64,
    seq: u64,
    joint: String,
    cycle: u32,
    #[serde(deserialize_with = "nullable")]
    phase: f64,
    #[serde(deserialize_with = "nullable")]
    theta_e_rad: f64,
    #[serde(deserialize_with = "nullable")]
    dtheta_e_rad_s: f64,
    #[serde(deserialize_with = "nullable")]
    theta_h_meas_rad: f64,
    #[serde(deserialize_with = "nullable")]
    dtheta_h_meas_rad_s: f64,
    #[serde(deserialize_with = "nullable")]
    y_rad: f64,
    #[serde(deserialize_with = "nullable")]
    dy_rad_s: f64,
    #[serde(deserialize_with = "nullable")]
    coupling: f64,
    #[serde(deserialize_with = "nullable")]
    torque_cmd_nm: f64,
    #[serde(default, deserialize_with = "nullable_present")]
    torque_interaction_nm: Option<f64>,
    #[serde(deserialize_with = "nullable")]
    cost: f64,
}

impl JointStateIn {
    fn into_record(self, joint: u8) -> JointState {
        JointState {
            t_ns: self.t_ns,
            seq: self.seq,
            joint,
            cycle: self.cycle,
            phase: self.phase,
            theta_e_rad: self.theta_e_rad,
            dtheta_e_rad_s: self.dtheta_e_rad_s,
            theta_h_meas_rad: self.theta_h_meas_rad,
            dtheta_h_meas_rad_s: self.dtheta_h_meas_rad_s,
            y_rad: self.y_rad,
            dy_rad_s: self.dy_rad_s,
            coupling: self.coupling,
            torque_cmd_nm: self.torque_cmd_nm,
            torque_interaction_nm: self.torque_interaction_nm,
            cost: self.cost,
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GaitEventWire {
    t_ns: u64,
    foot: Foot,
    kind: GaitEventKind,
    cycle: u32,
}

impl From<GaitEvent> for GaitEventWire {
    fn from(e: GaitEvent) -> Self {
        Self {
            t_ns: e.t_ns,
            foot: e.foot,
            kind: e.kind,
            cycle: e.cycle,
        }
    }
}

impl From<GaitEventWire> for GaitEvent {
    fn from(w: GaitEventWire) -> Self {
        Self {
            t_ns: w.t_ns,
            foot: w.foot,
            kind: w.kind,
            cycle: w.cycle,
        }
    }
}

#[derive(Serialize)]
struct PilotTruthOut<'a> {
    t_ns: u64,
    joints: Vec<TruthEntryOut<'a>>,
}

#[derive(Serialize)]
struct TruthEntryOut<'a> {
    joint: &'a str,
    theta_h_rad: f64,
    dtheta_h_rad_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PilotTruthIn {
    t_ns: u64,
    joints: Vec<TruthEntryIn>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TruthEntryIn {
    joint: String,
    #[serde(deserialize_with = "nullable")]
    theta_h_rad: f64,
    #[serde(deserialize_with = "nullable")]
    dtheta_h_rad_s: f64,
}

impl PilotTruthIn {
    fn into_record(
        self,
        index: impl Fn(&str) -> Result<u8, DecodeError>,
        n_joints: usize,
    ) -> Result<PilotTruth, DecodeError> {
        if self.joints.len() > MAX_JOINTS {
            return Err(DecodeError::TooManyJoints {
                joints: self.joints.len(),
            });
        }
        let mut t = PilotTruth::new(self.t_ns);
        for e in &self.joints {
            t.push(index(&e.joint)?, e.theta_h_rad, e.dtheta_h_rad_s);
        }
        if !t.is_valid_for(n_joints) {
            return Err(DecodeError::DuplicateJoint);
        }
        Ok(t)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CanFrameWire {
    t_ns: u64,
    dir: CanDir,
    id: u32,
    extended: bool,
    dlc: u8,
    data: String,
}

impl From<CanFrame> for CanFrameWire {
    fn from(f: CanFrame) -> Self {
        let data = f.payload().iter().map(|b| format!("{b:02x}")).collect();
        Self {
            t_ns: f.t_ns,
            dir: f.dir,
            id: f.id,
            extended: f.extended,
            dlc: f.dlc,
            data,
        }
    }
}

impl TryFrom<CanFrameWire> for CanFrame {
    type Error = DecodeError;

    fn try_from(w: CanFrameWire) -> Result<Self, DecodeError> {
        can_frame(w.t_ns, w.dir, w.id, w.extended, w.dlc, &w.data)
    }
}

/// A CAN frame from its fields as both encodings carry them (`data` in lowercase hex), checked:
/// a classic frame whose payload is `dlc` bytes.
pub(crate) fn can_frame(
    t_ns: u64,
    dir: CanDir,
    id: u32,
    extended: bool,
    dlc: u8,
    data: &str,
) -> Result<CanFrame, DecodeError> {
    let mut f = CanFrame {
        t_ns,
        dir,
        id,
        extended,
        dlc,
        data: [0; 8],
        bus: 0,
    };
    if !f.is_valid() {
        return Err(DecodeError::NotClassicCan { id, extended, dlc });
    }
    let digits = data.as_bytes();
    if digits.len() != 2 * usize::from(dlc) {
        return Err(DecodeError::DataLength {
            data: data.into(),
            dlc,
        });
    }
    for (byte, pair) in f.data.iter_mut().zip(digits.chunks_exact(2)) {
        *byte = hex_byte(pair).ok_or_else(|| DecodeError::NotHex(data.into()))?;
    }
    Ok(f)
}

fn hex_byte(pair: &[u8]) -> Option<u8> {
    let digit = |c: u8| match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        _ => None,
    };
    Some(digit(pair[0])? << 4 | digit(*pair.get(1)?)?)
}

#[cfg(test)]
mod tests {
    use super::super::RecordKind;
    use super::*;

    fn joints() -> Vec<String> {
        ["hip_left", "knee_left"].map(String::from).to_vec()
    }

    fn state() -> JointState {
        JointState {
            t_ns: 1_000_000,
            seq: 1,
            joint: 1,
            cycle: 2,
            phase: 0.5,
            theta_e_rad: 0.1,
            dtheta_e_rad_s: -0.2,
            theta_h_meas_rad: 0.11,
            dtheta_h_meas_rad_s: -0.21,
            y_rad: 0.12,
            dy_rad_s: -0.22,
            coupling: 0.3,
            torque_cmd_nm: 4.5,
            torque_interaction_nm: None,
            cost: 0.01,
        }
    }

    fn round_trip(r: Record) -> Record {
        let mut out = Vec::new();
        encode(&r, &joints(), &mut out).unwrap();
        decode(r.kind(), &out, &joints()).unwrap()
    }

    #[test]
    fn joint_state_round_trips_exactly_and_omits_an_absent_strap_torque() {
        let mut out = Vec::new();
        encode(&Record::JointState(state()), &joints(), &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains(r#""joint":"knee_left""#), "{text}");
        assert!(!text.contains("torque_interaction_nm"), "{text}");
        assert_eq!(
            round_trip(Record::JointState(state())),
            Record::JointState(state())
        );
        let with = JointState {
            torque_interaction_nm: Some(-0.0),
            ..state()
        };
        assert_eq!(
            round_trip(Record::JointState(with)),
            Record::JointState(with)
        );
    }

    #[test]
    fn non_finite_values_are_written_as_null_and_read_as_nan() {
        let s = JointState {
            cost: f64::INFINITY,
            torque_interaction_nm: Some(f64::NAN),
            ..state()
        };
        let mut out = Vec::new();
        encode(&Record::JointState(s), &joints(), &mut out).unwrap();
        let text = String::from_utf8(out.clone()).unwrap();
        assert!(
            text.contains(r#""cost":null"#) && text.contains(r#""torque_interaction_nm":null"#)
        );
        let Record::JointState(back) = decode(RecordKind::JointState, &out, &joints()).unwrap()
        else {
            panic!("not a joint state")
        };
        assert!(back.cost.is_nan() && back.torque_interaction_nm.is_some_and(f64::is_nan));
    }

    #[test]
    fn unknown_fields_and_joints_are_refused() {
        let mut out = Vec::new();
        encode(&Record::JointState(state()), &joints(), &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let extra = text.replacen('{', r#"{"extra":1,"#, 1);
        let err = decode(RecordKind::JointState, extra.as_bytes(), &joints())
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `extra`"), "{err}");
        let other = text.replace("knee_left", "ankle");
        let err = decode(RecordKind::JointState, other.as_bytes(), &joints())
            .unwrap_err()
            .to_string();
        assert!(err.contains("\"ankle\""), "{err}");
    }

    #[test]
    fn gait_truth_and_can_round_trip() {
        let e = Record::GaitEvent(GaitEvent {
            t_ns: 7,
            foot: Foot::Right,
            kind: GaitEventKind::ToeOff,
            cycle: 3,
        });
        assert_eq!(round_trip(e), e);
        let mut t = PilotTruth::new(9);
        t.push(1, 0.5, -1.5);
        t.push(0, 0.25, 2.0);
        assert_eq!(round_trip(Record::PilotTruth(t)), Record::PilotTruth(t));
        let f = CanFrame {
            t_ns: 3,
            dir: CanDir::Tx,
            id: 0x1234_5678,
            extended: true,
            dlc: 3,
            data: [0xab, 0x01, 0xff, 0, 0, 0, 0, 0],
            bus: 0,
        };
        assert_eq!(round_trip(Record::CanFrame(f)), Record::CanFrame(f));
    }

    #[test]
    fn floats_come_back_bit_for_bit() {
        // Values serde_json's default parser rounds wrongly (its last bit).
        for x in [
            0.9009700062878643,
            0.9031281420232039,
            1e-300,
            -2.5e300,
            5e-324,
            0.1 + 0.2,
        ] {
            let s = JointState {
                phase: x,
                cost: -x,
                ..state()
            };
            assert_eq!(
                round_trip(Record::JointState(s)),
                Record::JointState(s),
                "{x:e}"
            );
        }
    }

    #[test]
    fn decimal_marking_leaves_strings_and_integers_alone() {
        let marked = mark_decimals(br#"{"a":"x\"1.5","b":-12,"c":[1e3,-0.5]}"#);
        let expect = format!(
            r#"{{"a":"x\"1.5","b":-12,"c":["{m}1e3","{m}-0.5"]}}"#,
            m = DECIMAL_MARK
        );
        assert_eq!(String::from_utf8(marked).unwrap(), expect);
    }

    #[test]
    fn a_string_in_a_float_field_is_refused() {
        let mut out = Vec::new();
        encode(&Record::JointState(state()), &joints(), &mut out).unwrap();
        let text = String::from_utf8(out)
            .unwrap()
            .replace(r#""cost":0.01"#, r#""cost":"0.01""#);
        let err = decode(RecordKind::JointState, text.as_bytes(), &joints())
            .unwrap_err()
            .to_string();
        assert!(err.contains("expected a number or null"), "{err}");
    }

    #[test]
    fn can_payload_is_hex_of_dlc_bytes() {
        let f = CanFrame {
            t_ns: 3,
            dir: CanDir::Rx,
            id: 0x123,
            extended: false,
            dlc: 2,
            data: [0xde, 0xad, 9, 9, 9, 9, 9, 9],
            bus: 0,
        };
        let mut out = Vec::new();
        encode(&Record::CanFrame(f), &joints(), &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains(r#""data":"dead""#), "{text}");
        let bad = text.replace("dead", "DEAD");
        assert!(decode(RecordKind::CanFrame, bad.as_bytes(), &joints()).is_err());
        let short = text.replace("dead", "de");
        assert!(decode(RecordKind::CanFrame, short.as_bytes(), &joints()).is_err());
    }
}

/// Severity of a `/session/log` line: the values of `foxglove.LogLevel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    /// 2.
    Info = 2,
    /// 3.
    Warning = 3,
    /// 4.
    Error = 4,
}

/// A `/session/log` message (`schemas/session/log.json`, shaped like `foxglove.Log`): log time
/// `t_ns`; its `timestamp` is `epoch_ns + t_ns` (the UTC time with `--clock wall`, where
/// `epoch_ns` is `start_utc`; 0 otherwise).
pub fn log_message(
    t_ns: u64,
    epoch_ns: u64,
    level: LogLevel,
    name: &str,
    message: &str,
) -> serde_json::Value {
    let t = epoch_ns.saturating_add(t_ns);
    serde_json::json!({
        "t_ns": t_ns,
        "timestamp": {"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000},
        "level": level as u8,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    })
}
