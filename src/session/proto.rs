//! The protobuf session encoding (`run --encoding protobuf`): every channel's message type
//! derived from its JSON Schema, a `FileDescriptorSet` per channel, and the messages.
//!
//! One rule maps a channel's JSON Schema (`schemas/session/*.json`) to a proto2 message, so
//! the two encodings carry the same fields with the same names and a newcomer needs no
//! `.proto` file besides the schema: package and message name from the schema's `title`
//! (`ccp.JointState` → package `ccp`, message `JointState`); the properties sorted by name
//! are fields 1, 2, 3, …; `integer` (every one is ≥ 0) → `uint64`, `number` → `double`,
//! `string` and an enum of strings → `string`, an enum of integers → `uint64`, `boolean` →
//! `bool`, an object → a nested message named after the property in CamelCase, an array →
//! a `repeated` field of its items, an array of arrays of numbers → `repeated` nested message
//! with one `repeated double v = 1`. All fields are `optional` or `repeated` (proto2).
//!
//! Values: a number that JSON writes as `null` (not finite) is the double itself (NaN stays
//! NaN); a property absent from the JSON message is absent from the protobuf one; a `null`
//! string (`SafetyEvent.joint`) is absent, and read back as `null`. Decoding gives the JSON
//! value the JSON encoding would have written, so everything downstream (the records, the
//! report, export) is the same for both encodings.
//!
//! The realtime records are encoded without a JSON value in between and without allocating
//! (`encode_record`); the channels written outside the tick go through their JSON value
//! (`encode_value`). Both run on the writer thread.

use super::json::DecodeError;
use super::record::{
    CanDir, Foot, GaitEvent, GaitEventKind, JointState, PilotTruth, Record, RecordKind, MAX_JOINTS,
};
use serde_json::{Map, Value};

/// MCAP schema and message encoding of a protobuf session.
pub const ENCODING: &str = "protobuf";

/// A field's type.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Ty {
    U64,
    F64,
    /// A `number` with `"format": "float"` (the block encoding's f32 columns): protobuf
    /// `float`.
    F32,
    Str,
    Bool,
    /// A nested message.
    Msg(Box<Desc>),
    /// An array of arrays of numbers: a nested message `{ repeated double v = 1; }`.
    Row(String),
}

/// One field of a message.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Field {
    pub name: String,
    pub number: u32,
    pub ty: Ty,
    pub repeated: bool,
    /// The schema allows `null` (written as absent for strings, NaN for numbers).
    pub nullable: bool,
    /// The schema requires it (absent on the wire then reads as `null` or the default).
    pub required: bool,
    /// A repeated number declared `[packed = true]` (the block schemas' columns).
    pub packed: bool,
}

/// A message type derived from a JSON Schema object.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Desc {
    pub name: String,
    pub fields: Vec<Field>,
}

impl Desc {
    fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
    fn by_number(&self, n: u32) -> Option<&Field> {
        self.fields.iter().find(|f| f.number == n)
    }
}

/// A channel's message type: package, the message, and its `FileDescriptorSet`.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageType {
    pub(crate) package: String,
    pub(crate) desc: Desc,
    /// The serialized `google.protobuf.FileDescriptorSet` (the MCAP schema data).
    pub descriptor_set: Vec<u8>,
    /// Field numbers of the realtime records' fields, in [`Numbers`]' order.
    pub(crate) numbers: Numbers,
}

/// Why a schema has no protobuf message type, or a message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum ProtoError {
    /// The schema is not JSON.
    #[error("{file}: {source}")]
    Schema {
        /// The schema's file.
        file: &'static str,
        /// The JSON reader's error.
        #[source]
        source: serde_json::Error,
    },
    /// The schema's title has no package (`ccp.JointState`).
    #[error("{file}: title {title:?} has no package")]
    NoPackage {
        /// The schema's file.
        file: &'static str,
        /// Its title.
        title: &'static str,
    },
    /// A part of the schema has no protobuf mapping.
    #[error("{file}: {source}")]
    Mapping {
        /// The schema's file.
        file: &'static str,
        /// What does not map.
        #[source]
        source: Box<ProtoError>,
    },
    /// An object schema without properties.
    #[error("{0}: an object without properties")]
    NoProperties(String),
    /// A property whose JSON types map to no protobuf type.
    #[error("{field}: type {types:?} has no protobuf mapping")]
    NoMapping {
        /// `Message.property`.
        field: String,
        /// Its JSON types.
        types: Vec<String>,
    },
    /// A record names a joint the session does not have.
    #[error("joint index {joint} is not one of the {joints} joints")]
    JointIndex {
        /// The record's joint.
        joint: u8,
        /// The session's joints.
        joints: usize,
    },
    /// The channel's message type is another record's.
    #[error("the channel's message type does not fit this record")]
    WrongType,
    /// A message that is not a JSON object.
    #[error("{0}: not a JSON object")]
    NotObject(String),
    /// A key the message type does not have.
    #[error("{message}: no field {field:?} in the schema")]
    NoField {
        /// The message type.
        message: String,
        /// The key.
        field: String,
    },
    /// A repeated field whose value is not an array.
    #[error("{message}.{field}: expected an array")]
    NotArray {
        /// The message type.
        message: String,
        /// The field.
        field: String,
    },
    /// A value of another type than its field's.
    #[error("{field}: {value} does not fit {ty}")]
    DoesNotFit {
        /// `Message.field`.
        field: String,
        /// The value.
        value: Value,
        /// The field's type.
        ty: String,
    },
    /// The message ends inside a varint.
    #[error("the message ends inside a varint")]
    VarintEnd,
    /// A varint of more than 10 bytes.
    #[error("a varint longer than 10 bytes")]
    VarintLong,
    /// A length or fixed-size field runs past the end.
    #[error("a field runs past the end of the message")]
    PastEnd,
    /// An unknown field of a wire type that cannot be skipped.
    #[error("wire type {wire} of field {number} is not supported")]
    UnsupportedWire {
        /// The wire type.
        wire: u32,
        /// The field number.
        number: u32,
    },
    /// A known field with another wire type than its type's.
    #[error("{field}: wire type {wire}")]
    WrongWire {
        /// `Message.field`.
        field: String,
        /// The wire type.
        wire: u32,
    },
    /// A string field that is not UTF-8.
    #[error("{field}: not UTF-8")]
    NotUtf8 {
        /// `Message.field`.
        field: String,
    },
}

/// The message type of the schema `def`.
pub fn message_type(def: &super::schema::SchemaDef) -> Result<MessageType, ProtoError> {
    let schema: Value = serde_json::from_str(def.text).map_err(|source| ProtoError::Schema {
        file: def.file,
        source,
    })?;
    let (package, name) = def.name.rsplit_once('.').ok_or(ProtoError::NoPackage {
        file: def.file,
        title: def.name,
    })?;
    let block = super::schema::block_precision(def).is_some();
    let desc = object_desc(name, &schema, block).map_err(|source| ProtoError::Mapping {
        file: def.file,
        source: Box::new(source),
    })?;
    let descriptor_set = file_descriptor_set(package, &desc, def.file);
    let numbers = match (block, def.kind) {
        (true, Some(RecordKind::PilotTruth)) => Numbers::truth_block(&desc),
        (true, _) => Numbers::top(&desc, &super::block::BLOCK_FIELDS),
        (false, kind) => Numbers::of(&desc, kind),
    };
    Ok(MessageType {
        package: package.to_string(),
        desc,
        descriptor_set,
        numbers,
    })
}

fn camel(name: &str) -> String {
    name.split('_')
        .map(|p| {
            let mut c = p.chars();
            c.next()
                .map(|f| f.to_uppercase().chain(c).collect::<String>())
                .unwrap_or_default()
        })
        .collect()
}

/// The JSON types a property allows, and whether `null` is one.
fn types_of(v: &Value) -> (Vec<String>, bool) {
    let mut types: Vec<String> = match &v["type"] {
        Value::String(s) => vec![s.clone()],
        Value::Array(a) => a
            .iter()
            .filter_map(|t| t.as_str().map(String::from))
            .collect(),
        _ => Vec::new(),
    };
    if let Some(e) = v["enum"].as_array() {
        for x in e {
            types.push(
                match x {
                    Value::String(_) => "string",
                    Value::Number(_) => "integer",
                    Value::Null => "null",
                    _ => "other",
                }
                .to_string(),
            );
        }
    }
    let nullable = types.iter().any(|t| t == "null");
    types.retain(|t| t != "null");
    types.dedup();
    (types, nullable)
}

/// The type of a scalar schema `v` whose JSON type is `t`: `number` is `double`, or `float`
/// with `"format": "float"` (as OpenAPI has it).
fn scalar(t: &str, v: &Value) -> Option<Ty> {
    Some(match t {
        "integer" => Ty::U64,
        "number" if v["format"] == "float" => Ty::F32,
        "number" => Ty::F64,
        "string" => Ty::Str,
        "boolean" => Ty::Bool,
        _ => return None,
    })
}

/// `packed`: repeated numbers are declared `[packed = true]` (the block schemas).
fn object_desc(name: &str, schema: &Value, packed: bool) -> Result<Desc, ProtoError> {
    let props = schema["properties"]
        .as_object()
        .ok_or_else(|| ProtoError::NoProperties(name.to_string()))?;
    let required: Vec<&str> = schema["required"]
        .as_array()
        .map(|r| r.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let mut names: Vec<&String> = props.keys().collect();
    names.sort();
    let mut fields = Vec::new();
    for (i, prop) in names.into_iter().enumerate() {
        let v = &props[prop];
        let (types, nullable) = types_of(v);
        let what = || ProtoError::NoMapping {
            field: format!("{name}.{prop}"),
            types: types.clone(),
        };
        let [t] = types.as_slice() else {
            return Err(what());
        };
        let (ty, repeated) = match t.as_str() {
            "object" => (
                Ty::Msg(Box::new(object_desc(&camel(prop), v, packed)?)),
                false,
            ),
            "array" => {
                let items = &v["items"];
                let (it, _) = types_of(items);
                match it.first().map(String::as_str) {
                    Some("object") => (
                        Ty::Msg(Box::new(object_desc(&camel(prop), items, packed)?)),
                        true,
                    ),
                    Some("array") => (Ty::Row(format!("{}Row", camel(prop))), true),
                    Some(s) => (scalar(s, items).ok_or_else(what)?, true),
                    None => return Err(what()),
                }
            }
            s => (scalar(s, v).ok_or_else(what)?, false),
        };
        let packed = packed && repeated && matches!(ty, Ty::U64 | Ty::F64 | Ty::F32 | Ty::Bool);
        fields.push(Field {
            name: prop.clone(),
            number: i as u32 + 1,
            ty,
            repeated,
            nullable,
            required: required.contains(&prop.as_str()),
            packed,
        });
    }
    Ok(Desc {
        name: name.to_string(),
        fields,
    })
}

// --- wire format -------------------------------------------------------------------------

pub(crate) const VARINT: u32 = 0;
pub(crate) const FIXED64: u32 = 1;
pub(crate) const LEN: u32 = 2;
pub(crate) const FIXED32: u32 = 5;

pub(crate) fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

pub(crate) fn put_tag(out: &mut Vec<u8>, number: u32, wire: u32) {
    put_varint(out, u64::from(number << 3 | wire));
}

pub(crate) fn put_u64(out: &mut Vec<u8>, number: u32, v: u64) {
    put_tag(out, number, VARINT);
    put_varint(out, v);
}

fn put_f64(out: &mut Vec<u8>, number: u32, v: f64) {
    put_tag(out, number, FIXED64);
    out.extend_from_slice(&v.to_le_bytes());
}

pub(crate) fn put_f32(out: &mut Vec<u8>, number: u32, v: f32) {
    put_tag(out, number, FIXED32);
    out.extend_from_slice(&v.to_le_bytes());
}

pub(crate) fn put_bytes(out: &mut Vec<u8>, number: u32, v: &[u8]) {
    put_tag(out, number, LEN);
    put_varint(out, v.len() as u64);
    out.extend_from_slice(v);
}

/// Writes a length-delimited field whose body `body` appends (the length is patched in:
/// bodies here are below 16 KiB, so two bytes of varint are reserved and shrunk if one
/// suffices).
pub(crate) fn put_nested(out: &mut Vec<u8>, number: u32, body: impl FnOnce(&mut Vec<u8>)) {
    put_tag(out, number, LEN);
    let at = out.len();
    out.extend_from_slice(&[0, 0]);
    body(out);
    let len = out.len() - at - 2;
    if len < 0x80 {
        out[at] = len as u8;
        out.remove(at + 1);
    } else if len < 0x4000 {
        out[at] = (len as u8) | 0x80;
        out[at + 1] = (len >> 7) as u8;
    } else {
        let tail = out.split_off(at + 2);
        out.truncate(at);
        put_varint(out, len as u64);
        out.extend_from_slice(&tail);
    }
}

/// Field numbers of the realtime records' fields, looked up once per channel.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Numbers(pub(crate) Vec<u32>);

/// The realtime records' fields in the order [`encode_record`] writes them.
const JOINT_FIELDS: [&str; 15] = [
    "t_ns",
    "seq",
    "joint",
    "cycle",
    "phase",
    "theta_e_rad",
    "dtheta_e_rad_s",
    "theta_h_meas_rad",
    "dtheta_h_meas_rad_s",
    "y_rad",
    "dy_rad_s",
    "coupling",
    "torque_cmd_nm",
    "torque_interaction_nm",
    "cost",
];
const GAIT_FIELDS: [&str; 4] = ["t_ns", "foot", "kind", "cycle"];
const TRUTH_FIELDS: [&str; 5] = ["t_ns", "joints", "joint", "theta_h_rad", "dtheta_h_rad_s"];
const CAN_FIELDS: [&str; 6] = ["t_ns", "dir", "id", "extended", "dlc", "data"];

impl Numbers {
    /// The numbers of the top-level fields `names` of `desc`; empty if one is missing.
    fn top(desc: &Desc, names: &[&str]) -> Self {
        let numbers: Option<Vec<u32>> = names
            .iter()
            .map(|f| desc.field(f).map(|x| x.number))
            .collect();
        Numbers(numbers.unwrap_or_default())
    }

    /// The numbers of a truth block's fields ([`super::block::TRUTH_BLOCK_FIELDS`]: the outer
    /// ones, then those of `joints`' entries); empty if one is missing.
    fn truth_block(desc: &Desc) -> Self {
        use super::block::TRUTH_BLOCK_FIELDS as F;
        let outer = Self::top(desc, &F[..3]).0;
        let inner = match desc.field("joints").map(|f| &f.ty) {
            Some(Ty::Msg(d)) => Self::top(d, &F[3..]).0,
            _ => Vec::new(),
        };
        match outer.len() == 3 && inner.len() == 3 {
            true => Numbers([outer, inner].concat()),
            false => Numbers::default(),
        }
    }

    /// The numbers of `kind`'s fields in `desc`; empty for a channel of no realtime record.
    fn of(desc: &Desc, kind: Option<RecordKind>) -> Self {
        let top = |names: &[&str]| -> Option<Vec<u32>> {
            names
                .iter()
                .map(|f| desc.field(f).map(|x| x.number))
                .collect()
        };
        let numbers = match kind {
            Some(RecordKind::JointState) => top(&JOINT_FIELDS),
            Some(RecordKind::GaitEvent) => top(&GAIT_FIELDS),
            Some(RecordKind::CanFrame) => top(&CAN_FIELDS),
            Some(RecordKind::PilotTruth) => {
                let outer = top(&TRUTH_FIELDS[..2]);
                let inner = match desc.field("joints").map(|f| &f.ty) {
                    Some(Ty::Msg(d)) => TRUTH_FIELDS[2..]
                        .iter()
                        .map(|f| d.field(f).map(|x| x.number))
                        .collect::<Option<Vec<u32>>>(),
                    _ => None,
                };
                outer.zip(inner).map(|(mut o, i)| {
                    o.extend(i);
                    o
                })
            }
            None => None,
        };
        Numbers(numbers.unwrap_or_default())
    }
}

/// Appends the protobuf of a realtime record; `numbers` are its channel's
/// ([`MessageType`]), `joints` names the joint indices. Allocates nothing once `out` has room.
pub(crate) fn encode_record(
    record: &Record,
    numbers: &Numbers,
    joints: &[String],
    out: &mut Vec<u8>,
) -> Result<(), ProtoError> {
    let n = &numbers.0;
    let name = |j: u8| {
        joints
            .get(usize::from(j))
            .map(String::as_str)
            .ok_or(ProtoError::JointIndex {
                joint: j,
                joints: joints.len(),
            })
    };
    let need = |len: usize| {
        if n.len() == len {
            Ok(())
        } else {
            Err(ProtoError::WrongType)
        }
    };
    match record {
        Record::JointState(s) => {
            need(JOINT_FIELDS.len())?;
            put_u64(out, n[0], s.t_ns);
            put_u64(out, n[1], s.seq);
            put_bytes(out, n[2], name(s.joint)?.as_bytes());
            put_u64(out, n[3], u64::from(s.cycle));
            let values = [
                s.phase,
                s.theta_e_rad,
                s.dtheta_e_rad_s,
                s.theta_h_meas_rad,
                s.dtheta_h_meas_rad_s,
                s.y_rad,
                s.dy_rad_s,
                s.coupling,
                s.torque_cmd_nm,
            ];
            for (k, v) in values.into_iter().enumerate() {
                put_f64(out, n[4 + k], v);
            }
            if let Some(v) = s.torque_interaction_nm {
                put_f64(out, n[13], v);
            }
            put_f64(out, n[14], s.cost);
        }
        Record::GaitEvent(e) => {
            need(GAIT_FIELDS.len())?;
            put_u64(out, n[0], e.t_ns);
            let foot: &[u8] = match e.foot {
                Foot::Left => b"left",
                Foot::Right => b"right",
            };
            let kind: &[u8] = match e.kind {
                GaitEventKind::HeelStrike => b"heel_strike",
                GaitEventKind::ToeOff => b"toe_off",
            };
            put_bytes(out, n[1], foot);
            put_bytes(out, n[2], kind);
            put_u64(out, n[3], u64::from(e.cycle));
        }
        Record::PilotTruth(t) => {
            need(TRUTH_FIELDS.len())?;
            put_u64(out, n[0], t.t_ns);
            for (j, theta, dtheta) in t.entries() {
                let joint = name(j)?;
                put_nested(out, n[1], |o| {
                    put_bytes(o, n[2], joint.as_bytes());
                    put_f64(o, n[3], theta);
                    put_f64(o, n[4], dtheta);
                });
            }
        }
        Record::CanFrame(f) => {
            need(CAN_FIELDS.len())?;
            put_u64(out, n[0], f.t_ns);
            let dir: &[u8] = match f.dir {
                CanDir::Rx => b"rx",
                CanDir::Tx => b"tx",
            };
            put_bytes(out, n[1], dir);
            put_u64(out, n[2], u64::from(f.id));
            put_u64(out, n[3], u64::from(f.extended));
            put_u64(out, n[4], u64::from(f.dlc));
            const HEX: &[u8; 16] = b"0123456789abcdef";
            let data = &f.data[..usize::from(f.dlc.min(8))];
            put_tag(out, n[5], LEN);
            put_varint(out, 2 * data.len() as u64);
            for b in data {
                out.push(HEX[usize::from(b >> 4)]);
                out.push(HEX[usize::from(b & 15)]);
            }
        }
    }
    Ok(())
}

/// Appends the protobuf of a JSON message of the channel's type.
pub(crate) fn encode_value(
    value: &Value,
    desc: &Desc,
    out: &mut Vec<u8>,
) -> Result<(), ProtoError> {
    let obj = value
        .as_object()
        .ok_or_else(|| ProtoError::NotObject(desc.name.clone()))?;
    for (k, v) in obj {
        let f = desc.field(k).ok_or_else(|| ProtoError::NoField {
            message: desc.name.clone(),
            field: k.clone(),
        })?;
        if f.repeated {
            let items = v.as_array().ok_or_else(|| ProtoError::NotArray {
                message: desc.name.clone(),
                field: k.clone(),
            })?;
            for item in items {
                encode_one(item, f, desc, out)?;
            }
        } else {
            encode_one(v, f, desc, out)?;
        }
    }
    Ok(())
}

fn encode_one(v: &Value, f: &Field, desc: &Desc, out: &mut Vec<u8>) -> Result<(), ProtoError> {
    let bad = || ProtoError::DoesNotFit {
        field: format!("{}.{}", desc.name, f.name),
        value: v.clone(),
        ty: format!("{:?}", f.ty),
    };
    match (&f.ty, v) {
        (Ty::F64, Value::Null) => put_f64(out, f.number, f64::NAN),
        (Ty::F32, Value::Null) => put_f32(out, f.number, f32::NAN),
        (_, Value::Null) => {}
        (Ty::U64, _) => put_u64(out, f.number, v.as_u64().ok_or_else(bad)?),
        (Ty::F64, _) => put_f64(out, f.number, v.as_f64().ok_or_else(bad)?),
        (Ty::F32, _) => put_f32(out, f.number, v.as_f64().ok_or_else(bad)? as f32),
        (Ty::Str, Value::String(s)) => put_bytes(out, f.number, s.as_bytes()),
        (Ty::Bool, Value::Bool(b)) => put_u64(out, f.number, u64::from(*b)),
        (Ty::Msg(d), Value::Object(_)) => {
            let mut body = Vec::new();
            encode_value(v, d, &mut body)?;
            put_bytes(out, f.number, &body);
        }
        (Ty::Row(_), Value::Array(a)) => {
            let mut body = Vec::new();
            for x in a {
                put_f64(&mut body, 1, x.as_f64().unwrap_or(f64::NAN));
            }
            put_bytes(out, f.number, &body);
        }
        _ => return Err(bad()),
    }
    Ok(())
}

// --- decoding --------------------------------------------------------------------------------

pub(crate) struct Reader<'a> {
    pub(crate) data: &'a [u8],
    pub(crate) at: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn varint(&mut self) -> Result<u64, ProtoError> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.data.get(self.at).ok_or(ProtoError::VarintEnd)?;
            self.at += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err(ProtoError::VarintLong)
    }
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or(ProtoError::PastEnd)?;
        let s = &self.data[self.at..end];
        self.at = end;
        Ok(s)
    }
}

fn number(x: f64) -> Value {
    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
}

/// The message type of an array of arrays' inner array (`Ty::Row`): one repeated, nullable
/// `double v = 1`.
fn row_desc(name: String) -> Desc {
    Desc {
        name,
        fields: vec![Field {
            name: "v".into(),
            number: 1,
            ty: Ty::F64,
            repeated: true,
            nullable: true,
            required: false,
            packed: false,
        }],
    }
}

/// Decodes a protobuf message of type `desc` into the JSON value the JSON encoding writes.
pub(crate) fn decode_value(data: &[u8], desc: &Desc) -> Result<Value, ProtoError> {
    let mut r = Reader { data, at: 0 };
    let mut obj = Map::new();
    while r.at < data.len() {
        let key = r.varint()?;
        let (num, wire) = ((key >> 3) as u32, (key & 7) as u32);
        let Some(f) = desc.by_number(num) else {
            // An unknown field: skipped, as protobuf readers do.
            match wire {
                VARINT => {
                    r.varint()?;
                }
                FIXED64 => {
                    r.take(8)?;
                }
                LEN => {
                    let n = r.varint()? as usize;
                    r.take(n)?;
                }
                5 => {
                    r.take(4)?;
                }
                w => {
                    return Err(ProtoError::UnsupportedWire {
                        wire: w,
                        number: num,
                    })
                }
            }
            continue;
        };
        let field = || format!("{}.{}", desc.name, f.name);
        let bad_wire = || ProtoError::WrongWire {
            field: field(),
            wire,
        };
        let mut values = Vec::new();
        match (&f.ty, wire) {
            (Ty::U64, VARINT) => values.push(Value::from(r.varint()?)),
            (Ty::Bool, VARINT) => values.push(Value::Bool(r.varint()? != 0)),
            (Ty::F64, FIXED64) => {
                let b: [u8; 8] = r.take(8)?.try_into().map_err(|_| bad_wire())?;
                values.push(number(f64::from_le_bytes(b)));
            }
            (Ty::F32, FIXED32) => {
                let b: [u8; 4] = r.take(4)?.try_into().map_err(|_| bad_wire())?;
                values.push(number(f64::from(f32::from_le_bytes(b))));
            }
            (Ty::F64 | Ty::F32 | Ty::U64 | Ty::Bool, LEN) if f.repeated => {
                // A packed repeated field.
                let n = r.varint()? as usize;
                let mut p = Reader {
                    data: r.take(n)?,
                    at: 0,
                };
                while p.at < p.data.len() {
                    values.push(match f.ty {
                        Ty::F64 => {
                            let b: [u8; 8] = p.take(8)?.try_into().map_err(|_| bad_wire())?;
                            number(f64::from_le_bytes(b))
                        }
                        Ty::F32 => {
                            let b: [u8; 4] = p.take(4)?.try_into().map_err(|_| bad_wire())?;
                            number(f64::from(f32::from_le_bytes(b)))
                        }
                        Ty::Bool => Value::Bool(p.varint()? != 0),
                        _ => Value::from(p.varint()?),
                    });
                }
            }
            (Ty::Str, LEN) => {
                let n = r.varint()? as usize;
                let s = std::str::from_utf8(r.take(n)?)
                    .map_err(|_| ProtoError::NotUtf8 { field: field() })?;
                values.push(Value::String(s.to_string()));
            }
            (Ty::Msg(d), LEN) => {
                let n = r.varint()? as usize;
                values.push(decode_value(r.take(n)?, d)?);
            }
            (Ty::Row(_), LEN) => {
                let n = r.varint()? as usize;
                let v = decode_value(r.take(n)?, &row_desc("Row".into()))?;
                values.push(v.get("v").cloned().unwrap_or(Value::Array(Vec::new())));
            }
            _ => return Err(bad_wire()),
        }
        if f.repeated {
            let slot = obj
                .entry(f.name.clone())
                .or_insert_with(|| Value::Array(Vec::new()));
            if let Value::Array(a) = slot {
                a.extend(values);
            }
        } else if let Some(v) = values.pop() {
            obj.insert(f.name.clone(), v);
        }
    }
    for f in &desc.fields {
        if obj.contains_key(&f.name) {
            continue;
        }
        if f.repeated && f.required {
            obj.insert(f.name.clone(), Value::Array(Vec::new()));
        } else if f.nullable && (f.required || !matches!(f.ty, Ty::F64 | Ty::F32)) {
            // A null string is written as absent; a null number is NaN, so an absent number
            // of an optional field stays absent (`torque_interaction_nm` in the field).
            obj.insert(f.name.clone(), Value::Null);
        }
    }
    Ok(Value::Object(obj))
}

// --- decoding a realtime record directly ----------------------------------------------------

/// One field's value on the wire.
#[derive(Clone, Copy)]
pub(crate) enum Wire<'a> {
    Varint(u64),
    Fixed64(f64),
    Len(&'a [u8]),
    /// A `float` (the block encoding's f32 columns, unpacked); no other field has this
    /// wire type: an error on a known field, skipped on another.
    Fixed32(f32),
}

impl Wire<'_> {
    pub(crate) fn code(self) -> u32 {
        match self {
            Wire::Varint(_) => VARINT,
            Wire::Fixed64(_) => FIXED64,
            Wire::Len(_) => LEN,
            Wire::Fixed32(_) => FIXED32,
        }
    }
}

/// Calls `f` with the number and value of every field of `data`, in wire order.
pub(crate) fn each_field<'a>(
    data: &'a [u8],
    mut f: impl FnMut(u32, Wire<'a>) -> Result<(), DecodeError>,
) -> Result<(), DecodeError> {
    let mut r = Reader { data, at: 0 };
    while r.at < data.len() {
        let key = r.varint()?;
        let (num, wire) = ((key >> 3) as u32, (key & 7) as u32);
        let value = match wire {
            VARINT => Wire::Varint(r.varint()?),
            FIXED64 => {
                let b: [u8; 8] = r.take(8)?.try_into().map_err(|_| ProtoError::PastEnd)?;
                Wire::Fixed64(f64::from_le_bytes(b))
            }
            LEN => {
                let n = r.varint()? as usize;
                Wire::Len(r.take(n)?)
            }
            FIXED32 => {
                let b: [u8; 4] = r.take(4)?.try_into().map_err(|_| ProtoError::PastEnd)?;
                Wire::Fixed32(f32::from_le_bytes(b))
            }
            w => {
                return Err(ProtoError::UnsupportedWire {
                    wire: w,
                    number: num,
                }
                .into())
            }
        };
        f(num, value)?;
    }
    Ok(())
}

/// A value as the JSON encoding reads it back: a float that is not finite is written as
/// `null` there and read as NaN, so it is NaN here too (the same record from both encodings).
pub(crate) fn json_float(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        f64::NAN
    }
}

/// The fields of one message, by their slot in a `*_FIELDS` list: what [`decode_record`]
/// fills before it builds the record. Allocates nothing.
struct Slots<'a, const N: usize> {
    names: &'a [&'static str; N],
    numbers: &'a [u32],
    values: [Option<Wire<'a>>; N],
}

impl<'a, const N: usize> Slots<'a, N> {
    fn read(
        names: &'a [&'static str; N],
        numbers: &'a [u32],
        data: &'a [u8],
    ) -> Result<Self, DecodeError> {
        let mut s = Self {
            names,
            numbers,
            values: [None; N],
        };
        each_field(data, |num, w| {
            // An unknown field is skipped, as protobuf readers do; a repeated one (the truth's
            // `joints`) is read by its caller, so only the last value of a field stays here.
            if let Some(k) = s.numbers.iter().position(|&x| x == num) {
                s.values[k] = Some(w);
            }
            Ok(())
        })?;
        Ok(s)
    }

    fn wrong(&self, k: usize, w: Wire<'_>) -> DecodeError {
        DecodeError::WireType {
            field: self.names[k],
            wire: w.code(),
        }
    }

    fn missing(&self, k: usize) -> DecodeError {
        DecodeError::Missing(self.names[k])
    }

    fn u64(&self, k: usize) -> Result<u64, DecodeError> {
        match self.values[k] {
            Some(Wire::Varint(v)) => Ok(v),
            Some(w) => Err(self.wrong(k, w)),
            None => Err(self.missing(k)),
        }
    }

    fn narrow<T: TryFrom<u64>>(&self, k: usize) -> Result<T, DecodeError> {
        let v = self.u64(k)?;
        T::try_from(v).map_err(|_| DecodeError::IntOutOfRange {
            field: self.names[k],
            value: v,
            ty: std::any::type_name::<T>(),
        })
    }

    /// A nullable float: absent (or not finite) is NaN, as the JSON encoding's `null`.
    fn f64(&self, k: usize) -> Result<f64, DecodeError> {
        Ok(self.f64_opt(k)?.unwrap_or(f64::NAN))
    }

    fn f64_opt(&self, k: usize) -> Result<Option<f64>, DecodeError> {
        match self.values[k] {
            Some(Wire::Fixed64(v)) => Ok(Some(json_float(v))),
            Some(w) => Err(self.wrong(k, w)),
            None => Ok(None),
        }
    }

    fn str(&self, k: usize) -> Result<&'a str, DecodeError> {
        match self.values[k] {
            Some(Wire::Len(b)) => std::str::from_utf8(b).map_err(|_| {
                ProtoError::NotUtf8 {
                    field: self.names[k].to_string(),
                }
                .into()
            }),
            Some(w) => Err(self.wrong(k, w)),
            None => Err(self.missing(k)),
        }
    }
}

/// Decodes a protobuf message of a realtime channel straight into its record (no JSON value
/// in between); `numbers` are the channel's ([`MessageType`]), `joints` maps names back to
/// indices. The record is the one the JSON encoding of the same record reads back as, bit for
/// bit: a float that is not finite is NaN, an absent float is NaN (JSON's `null`) but for the
/// optional `torque_interaction_nm`, which stays absent.
pub(crate) fn decode_record(
    kind: RecordKind,
    data: &[u8],
    numbers: &Numbers,
    joints: &[String],
) -> Result<Record, DecodeError> {
    let n = numbers.0.as_slice();
    let index = |name: &str| super::json::joint_index(joints, name);
    let need = |len: usize| {
        if n.len() == len {
            Ok(())
        } else {
            Err(DecodeError::from(ProtoError::WrongType))
        }
    };
    let unknown = |field: &'static str, value: &str, expected: &'static str| {
        Err(DecodeError::UnknownName {
            field,
            value: value.to_string(),
            expected,
        })
    };
    Ok(match kind {
        RecordKind::JointState => {
            need(JOINT_FIELDS.len())?;
            let s = Slots::read(&JOINT_FIELDS, n, data)?;
            Record::JointState(JointState {
                t_ns: s.u64(0)?,
                seq: s.u64(1)?,
                joint: index(s.str(2)?)?,
                cycle: s.narrow(3)?,
                phase: s.f64(4)?,
                theta_e_rad: s.f64(5)?,
                dtheta_e_rad_s: s.f64(6)?,
                theta_h_meas_rad: s.f64(7)?,
                dtheta_h_meas_rad_s: s.f64(8)?,
                y_rad: s.f64(9)?,
                dy_rad_s: s.f64(10)?,
                coupling: s.f64(11)?,
                torque_cmd_nm: s.f64(12)?,
                torque_interaction_nm: s.f64_opt(13)?,
                cost: s.f64(14)?,
            })
        }
        RecordKind::GaitEvent => {
            need(GAIT_FIELDS.len())?;
            let s = Slots::read(&GAIT_FIELDS, n, data)?;
            let foot = match s.str(1)? {
                "left" => Foot::Left,
                "right" => Foot::Right,
                x => return unknown("foot", x, "left, right"),
            };
            let kind = match s.str(2)? {
                "heel_strike" => GaitEventKind::HeelStrike,
                "toe_off" => GaitEventKind::ToeOff,
                x => return unknown("kind", x, "heel_strike, toe_off"),
            };
            Record::GaitEvent(GaitEvent {
                t_ns: s.u64(0)?,
                foot,
                kind,
                cycle: s.narrow(3)?,
            })
        }
        RecordKind::PilotTruth => {
            need(TRUTH_FIELDS.len())?;
            const OUTER: [&str; 2] = [TRUTH_FIELDS[0], TRUTH_FIELDS[1]];
            const INNER: [&str; 3] = [TRUTH_FIELDS[2], TRUTH_FIELDS[3], TRUTH_FIELDS[4]];
            let s = Slots::read(&OUTER, &n[..2], data)?;
            let mut t = PilotTruth::new(s.u64(0)?);
            let (mut entries, mut over) = (0usize, false);
            let mut bad = None;
            // `joints` is repeated: every occurrence is an entry, in wire order.
            each_field(data, |num, w| {
                if num != n[1] {
                    return Ok(());
                }
                let Wire::Len(body) = w else {
                    return Err(s.wrong(1, w));
                };
                // Counted first: too many entries is the error, whatever their joints.
                entries += 1;
                if bad.is_some() {
                    return Ok(());
                }
                let e = Slots::read(&INNER, &n[2..], body)?;
                let joint = e.str(0)?;
                let (theta, dtheta) = (e.f64(1)?, e.f64(2)?);
                match index(joint) {
                    Ok(j) => over |= !t.push(j, theta, dtheta),
                    Err(x) => bad = Some(x),
                }
                Ok(())
            })?;
            if entries > MAX_JOINTS || over {
                return Err(DecodeError::TooManyJoints { joints: entries });
            }
            if let Some(x) = bad {
                return Err(x);
            }
            if !t.is_valid_for(joints.len()) {
                return Err(DecodeError::DuplicateJoint);
            }
            Record::PilotTruth(t)
        }
        RecordKind::CanFrame => {
            need(CAN_FIELDS.len())?;
            let s = Slots::read(&CAN_FIELDS, n, data)?;
            let dir = match s.str(1)? {
                "rx" => CanDir::Rx,
                "tx" => CanDir::Tx,
                x => return unknown("dir", x, "rx, tx"),
            };
            let extended = s.u64(3)? != 0;
            Record::CanFrame(super::json::can_frame(
                s.u64(0)?,
                dir,
                s.narrow(2)?,
                extended,
                s.narrow(4)?,
                s.str(5)?,
            )?)
        }
    })
}

// --- descriptors ---------------------------------------------------------------------------

/// `google.protobuf.FieldDescriptorProto.Type`.
fn type_code(ty: &Ty) -> u64 {
    match ty {
        Ty::F64 => 1,
        Ty::F32 => 2,
        Ty::U64 => 4,
        Ty::Bool => 8,
        Ty::Str => 9,
        Ty::Msg(_) | Ty::Row(_) => 11,
    }
}

/// A `DescriptorProto` of `desc`; `path` is its full name (`.ccp.PilotTruth`).
fn descriptor_proto(desc: &Desc, path: &str, out: &mut Vec<u8>) {
    put_bytes(out, 1, desc.name.as_bytes());
    for f in &desc.fields {
        let mut fd = Vec::new();
        put_bytes(&mut fd, 1, f.name.as_bytes());
        put_u64(&mut fd, 3, u64::from(f.number));
        put_u64(&mut fd, 4, if f.repeated { 3 } else { 1 });
        put_u64(&mut fd, 5, type_code(&f.ty));
        match &f.ty {
            Ty::Msg(d) => put_bytes(&mut fd, 6, format!("{path}.{}", d.name).as_bytes()),
            Ty::Row(name) => put_bytes(&mut fd, 6, format!("{path}.{name}").as_bytes()),
            _ => {}
        }
        if f.packed {
            // `options { packed: true }`: FieldOptions.packed is field 2.
            put_bytes(&mut fd, 8, &[2 << 3, 1]);
        }
        put_bytes(out, 2, &fd);
    }
    for f in &desc.fields {
        let mut nested = Vec::new();
        match &f.ty {
            Ty::Msg(d) => descriptor_proto(d, &format!("{path}.{}", d.name), &mut nested),
            Ty::Row(name) => {
                descriptor_proto(
                    &row_desc(name.clone()),
                    &format!("{path}.{name}"),
                    &mut nested,
                );
            }
            _ => continue,
        }
        put_bytes(out, 3, &nested);
    }
}

/// The `FileDescriptorSet` of one message type: one proto2 file `<schema file>.proto`.
fn file_descriptor_set(package: &str, desc: &Desc, file: &str) -> Vec<u8> {
    let mut fdp = Vec::new();
    let name = format!("{}.proto", file.trim_end_matches(".json"));
    put_bytes(&mut fdp, 1, name.as_bytes());
    put_bytes(&mut fdp, 2, package.as_bytes());
    let mut msg = Vec::new();
    descriptor_proto(desc, &format!(".{package}.{}", desc.name), &mut msg);
    put_bytes(&mut fdp, 4, &msg);
    put_bytes(&mut fdp, 12, b"proto2");
    let mut set = Vec::new();
    put_bytes(&mut set, 1, &fdp);
    set
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::record::{GaitEvent, JointState};
    use crate::session::schema;

    fn joint_state(torque_interaction_nm: Option<f64>) -> JointState {
        JointState {
            t_ns: 1_234_000_000,
            seq: 1234,
            joint: 1,
            cycle: 3,
            phase: 0.25,
            theta_e_rad: 0.1 + 0.2,
            dtheta_e_rad_s: -1.5e-300,
            theta_h_meas_rad: f64::NAN,
            dtheta_h_meas_rad_s: 2.0,
            y_rad: 0.3,
            dy_rad_s: -0.0,
            coupling: 1.0 / 3.0,
            torque_cmd_nm: 12.5,
            torque_interaction_nm,
            cost: 0.0,
        }
    }

    /// The JSON the JSON encoding writes, as a value.
    fn json_of(r: &Record, joints: &[String]) -> Value {
        let mut buf = Vec::new();
        crate::session::json::encode(r, joints, &mut buf).unwrap();
        serde_json::from_slice(&buf).unwrap()
    }

    #[test]
    fn every_catalogued_schema_maps_to_a_message_type() {
        for def in schema::CATALOGUE {
            let t = message_type(def).unwrap_or_else(|e| panic!("{e}"));
            assert!(!t.descriptor_set.is_empty());
            assert_eq!(format!("{}.{}", t.package, t.desc.name), def.name);
        }
    }

    #[test]
    fn records_decode_to_the_json_encodings_value_bit_for_bit() {
        let joints: Vec<String> = vec!["left_hip".into(), "left_knee".into()];
        let t = message_type(&schema::JOINT_STATE).unwrap();
        for r in [
            Record::JointState(joint_state(None)),
            Record::JointState(joint_state(Some(-3.25))),
        ] {
            let mut buf = Vec::new();
            encode_record(&r, &t.numbers, &joints, &mut buf).unwrap();
            let back = decode_value(&buf, &t.desc).unwrap();
            assert_eq!(back, json_of(&r, &joints));
            let Value::Object(m) = &back else { panic!() };
            assert_eq!(
                m["theta_e_rad"].as_f64().unwrap().to_bits(),
                (0.1f64 + 0.2).to_bits()
            );
        }
        let g = message_type(&schema::GAIT_EVENT).unwrap();
        let e = Record::GaitEvent(GaitEvent {
            t_ns: 5,
            foot: Foot::Right,
            kind: GaitEventKind::ToeOff,
            cycle: 2,
        });
        let mut buf = Vec::new();
        encode_record(&e, &g.numbers, &joints, &mut buf).unwrap();
        assert_eq!(decode_value(&buf, &g.desc).unwrap(), json_of(&e, &joints));
    }

    #[test]
    fn json_messages_round_trip_through_their_message_type() {
        let log = message_type(&schema::LOG).unwrap();
        let v = crate::session::log_message(
            7,
            1_000_000_000,
            crate::session::LogLevel::Warning,
            "run",
            "x ≥ y",
        );
        let mut buf = Vec::new();
        encode_value(&v, &log.desc, &mut buf).unwrap();
        assert_eq!(decode_value(&buf, &log.desc).unwrap(), v);
        let safety = message_type(&schema::SAFETY_EVENT).unwrap();
        let v = serde_json::json!({"t_ns": 3, "kind": "signal", "joint": null, "reason": "SIGINT", "safe_state": "ramp_down"});
        let mut buf = Vec::new();
        encode_value(&v, &safety.desc, &mut buf).unwrap();
        assert_eq!(decode_value(&buf, &safety.desc).unwrap(), v);
        let rollout = message_type(&schema::CCP_ROLLOUT).unwrap();
        let v = serde_json::json!({"t_ns": 3, "joint": "knee", "kind": "noisy", "index": 1,
            "theta": [1.0, 2.0, 3.0, 4.0], "eps": [[0.5, 0.25, 0.0, -1.0], [1.0, 1.0, 1.0, 1.0]],
            "cost": [0.1, 0.2], "total": 0.30000000000000004, "surprise": 0.0});
        let mut buf = Vec::new();
        encode_value(&v, &rollout.desc, &mut buf).unwrap();
        let back = decode_value(&buf, &rollout.desc).unwrap();
        for k in ["theta", "eps", "cost", "total", "joint", "kind", "index"] {
            assert_eq!(back[k], v[k], "{k}");
        }
    }

    /// The reader's former protobuf path: the message decoded into the JSON value, written as
    /// JSON and read by the JSON decoder.
    fn via_json(
        kind: RecordKind,
        data: &[u8],
        desc: &Desc,
        joints: &[String],
    ) -> Result<Record, DecodeError> {
        let v = decode_value(data, desc)?;
        crate::session::json::decode(kind, &serde_json::to_vec(&v).unwrap(), joints)
    }

    /// Both decoders, compared bit for bit (`Debug` shows -0.0 and NaN; the floats' bits are
    /// compared as well).
    fn assert_same(r: &Record, t: &MessageType, joints: &[String]) {
        let mut buf = Vec::new();
        encode_record(r, &t.numbers, joints, &mut buf).unwrap();
        let direct = decode_record(r.kind(), &buf, &t.numbers, joints).unwrap();
        let old = via_json(r.kind(), &buf, &t.desc, joints).unwrap();
        assert_eq!(format!("{direct:?}"), format!("{old:?}"));
        if let (Record::JointState(a), Record::JointState(b)) = (&direct, &old) {
            let bits = |s: &JointState| {
                [
                    s.phase,
                    s.theta_e_rad,
                    s.dtheta_e_rad_s,
                    s.theta_h_meas_rad,
                    s.dtheta_h_meas_rad_s,
                    s.y_rad,
                    s.dy_rad_s,
                    s.coupling,
                    s.torque_cmd_nm,
                    s.torque_interaction_nm.unwrap_or(0.5),
                    s.cost,
                ]
                .map(f64::to_bits)
            };
            assert_eq!(bits(a), bits(b));
        }
    }

    #[test]
    fn the_direct_decoder_gives_the_json_paths_records_bit_for_bit() {
        let joints: Vec<String> = vec!["left_hip".into(), "left_knee".into(), "right_hip".into()];
        let js = message_type(&schema::JOINT_STATE).unwrap();
        for torque in [None, Some(-3.25), Some(f64::NAN), Some(f64::INFINITY)] {
            let mut s = joint_state(torque);
            assert_same(&Record::JointState(s), &js, &joints);
            // Not finite, subnormal, signed zero, the largest and smallest: as JSON reads them.
            s.phase = f64::NEG_INFINITY;
            s.theta_e_rad = f64::from_bits(1);
            s.y_rad = f64::MAX;
            s.dy_rad_s = -f64::MIN_POSITIVE;
            s.cost = f64::from_bits(0x7ff8_0000_dead_beef);
            s.cycle = u32::MAX;
            s.t_ns = u64::MAX;
            assert_same(&Record::JointState(s), &js, &joints);
        }
        let g = message_type(&schema::GAIT_EVENT).unwrap();
        for (foot, kind) in [
            (Foot::Left, GaitEventKind::HeelStrike),
            (Foot::Right, GaitEventKind::ToeOff),
        ] {
            let e = Record::GaitEvent(GaitEvent {
                t_ns: 5,
                foot,
                kind,
                cycle: 2,
            });
            assert_same(&e, &g, &joints);
        }
        let truth = message_type(&schema::PILOT_TRUTH).unwrap();
        let mut t = PilotTruth::new(77);
        assert_same(&Record::PilotTruth(t), &truth, &joints);
        t.push(2, 0.1 + 0.2, f64::NAN);
        t.push(0, -0.0, 1e-310);
        assert_same(&Record::PilotTruth(t), &truth, &joints);
        let can = message_type(&schema::CAN_FRAME).unwrap();
        for (id, extended, dlc) in [(0x123, false, 8), (0x1FFF_FFFF, true, 0), (0x7FF, false, 3)] {
            let f = crate::session::record::CanFrame {
                t_ns: 9,
                dir: CanDir::Tx,
                id,
                extended,
                dlc,
                data: [0xde, 0xad, 0xbe, 0xef, 0, 1, 0x7f, 0xff],
                bus: 0,
            };
            assert_same(&Record::CanFrame(f), &can, &joints);
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(512))]
        /// Any bit pattern of the floats, any integers: the two decoders agree.
        #[test]
        fn the_two_decoders_agree_on_any_joint_state(
            bits in proptest::array::uniform11(proptest::prelude::any::<u64>()),
            ints in (proptest::prelude::any::<u64>(), proptest::prelude::any::<u64>(), proptest::prelude::any::<u32>(), 0u8..3),
            torque in proptest::prelude::any::<bool>(),
        ) {
            let joints: Vec<String> = vec!["a".into(), "b".into(), "c".into()];
            let f = bits.map(f64::from_bits);
            let s = JointState {
                t_ns: ints.0, seq: ints.1, joint: ints.3, cycle: ints.2,
                phase: f[0], theta_e_rad: f[1], dtheta_e_rad_s: f[2], theta_h_meas_rad: f[3],
                dtheta_h_meas_rad_s: f[4], y_rad: f[5], dy_rad_s: f[6], coupling: f[7],
                torque_cmd_nm: f[8], torque_interaction_nm: torque.then_some(f[9]), cost: f[10],
            };
            assert_same(&Record::JointState(s), &message_type(&schema::JOINT_STATE).unwrap(), &joints);
        }
    }

    #[test]
    fn the_direct_decoder_refuses_what_the_json_path_refuses() {
        let joints: Vec<String> = vec!["a".into(), "b".into()];
        let t = message_type(&schema::JOINT_STATE).unwrap();
        let mut buf = Vec::new();
        encode_record(
            &Record::JointState(joint_state(None)),
            &t.numbers,
            &joints,
            &mut buf,
        )
        .unwrap();
        for cut in 0..buf.len() {
            let direct = decode_record(RecordKind::JointState, &buf[..cut], &t.numbers, &joints);
            let old = via_json(RecordKind::JointState, &buf[..cut], &t.desc, &joints);
            assert_eq!(
                direct.is_ok(),
                old.is_ok(),
                "cut at {cut}: {direct:?} against {old:?}"
            );
        }
        // A joint the session does not have, a cycle beyond u32, a wrong wire type.
        let mut other = Vec::new();
        encode_record(
            &Record::JointState(joint_state(None)),
            &t.numbers,
            &["a".into(), "zz".into()],
            &mut other,
        )
        .unwrap();
        let e = decode_record(RecordKind::JointState, &other, &t.numbers, &joints).unwrap_err();
        assert!(
            matches!(&e, DecodeError::UnknownJoint { name, .. } if name == "zz"),
            "{e:?}"
        );
        assert!(
            e.to_string()
                .contains("\"zz\" is not one of the session's joints"),
            "{e}"
        );
        let n = &t.numbers.0;
        let mut big = Vec::new();
        put_u64(&mut big, n[3], u64::from(u32::MAX) + 1);
        let e = decode_record(
            RecordKind::JointState,
            &[buf.clone(), big].concat(),
            &t.numbers,
            &joints,
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                DecodeError::IntOutOfRange {
                    field: "cycle",
                    value: 4294967296,
                    ty: "u32"
                }
            ),
            "{e:?}"
        );
        assert!(
            e.to_string()
                .starts_with("cycle: 4294967296 is out of range"),
            "{e}"
        );
        let mut wrong = Vec::new();
        put_u64(&mut wrong, n[5], 1);
        let e = decode_record(
            RecordKind::JointState,
            &[buf, wrong].concat(),
            &t.numbers,
            &joints,
        )
        .unwrap_err();
        assert!(matches!(
            e,
            DecodeError::WireType {
                field: "theta_e_rad",
                wire: 0
            }
        ));
        assert_eq!(
            e.to_string(),
            "theta_e_rad: wire type 0 does not fit the field"
        );
        let e = decode_record(RecordKind::GaitEvent, &[], &t.numbers, &joints).unwrap_err();
        assert!(
            matches!(&e, DecodeError::Wire(w) if matches!(**w, ProtoError::WrongType)),
            "{e:?}"
        );
        // A truth with more entries than joints can be, or a joint twice: both refuse.
        let truth = message_type(&schema::PILOT_TRUTH).unwrap();
        let n = &truth.numbers.0;
        for names in [&["a", "b", "zz", "a", "b"][..], &["a", "a"][..]] {
            let mut m = Vec::new();
            put_u64(&mut m, n[0], 5);
            for name in names {
                put_nested(&mut m, n[1], |o| {
                    put_bytes(o, n[2], name.as_bytes());
                    put_f64(o, n[3], 1.0);
                    put_f64(o, n[4], 2.0);
                });
            }
            let direct = decode_record(RecordKind::PilotTruth, &m, &truth.numbers, &joints)
                .map_err(|e| e.to_string());
            let old = via_json(RecordKind::PilotTruth, &m, &truth.desc, &joints)
                .map_err(|e| e.to_string());
            assert_eq!(direct, old, "{names:?}");
            assert!(direct.is_err());
        }
    }

    #[test]
    fn a_truncated_or_mistyped_message_is_an_error_not_a_panic() {
        let t = message_type(&schema::JOINT_STATE).unwrap();
        let mut buf = Vec::new();
        encode_record(
            &Record::JointState(joint_state(None)),
            &t.numbers,
            &["a".into(), "b".into()],
            &mut buf,
        )
        .unwrap();
        for cut in 1..buf.len() {
            let _ = decode_value(&buf[..cut], &t.desc);
        }
        assert!(decode_value(&buf[..buf.len() - 3], &t.desc).is_err());
        assert!(decode_value(&[0x0b], &t.desc).is_err());
    }
}
