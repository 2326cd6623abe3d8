//! The block encoding of the joint states (`run --encoding protobuf-block`, `protobuf-block-f32`):
//! up to [`BLOCK_TICKS`] consecutive ticks of one joint in one protobuf message, as columns.
//!
//! A [`JointState`] per joint and tick costs 132–162 bytes in the default encoding (one
//! message each, docs/performance.md, "Logging"); as columns the fields that barely change
//! (the joint, the cycle, the times' and sequence numbers' steps) compress to almost nothing
//! and the MCAP record and message-index overhead is paid once a block. The message type
//! `ccp.JointStateBlock` (f64 columns: read back bit for bit) or `ccp.JointStateBlockF32` (f32
//! columns: each value rounded to the nearest `f32`) is derived from its JSON Schema
//! (`schemas/session/joint_state_block*.json`) by `session::proto`'s one rule, its repeated
//! numbers `[packed = true]`, so Foxglove and `mcap-protobuf-support` decode it from the file.
//!
//! Tick `i` of a block is the `JointState` whose fields are the `i`-th entries of the
//! columns, with `t_ns` = `t_ns + dt_ns[0] + … + dt_ns[i]` and `seq` = `seq + dseq[0] + … +
//! dseq[i]` (wrapping, so any `u64`s round-trip; `dt_ns[0]` = `dseq[0]` = 0). A block holds
//! either every tick's `torque_interaction_nm` or none: a tick whose presence differs starts
//! a new block.
//!
//! The simulation's `/pilot/truth` is written the same way (`ccp.PilotTruthBlock`,
//! `ccp.PilotTruthBlockF32`): a block's ticks have the same joints in the same order, each
//! joint's angles and velocities a column.
//!
//! `Columns` and `TruthColumns` are the writer thread's open blocks (`session::worker`
//! decides when blocks close), `decode_block` and `decode_truth_block` the reader's
//! expansion back into records.

use super::json::{joint_index, DecodeError};
use super::proto::{self, Numbers, ProtoError, Reader, Wire};
use super::record::{JointState, PilotTruth, MAX_JOINTS};

/// Ticks in a full block: 0.256 s at 1 kHz, 0.512 s at 500 Hz.
pub const BLOCK_TICKS: usize = 256;

/// The precision of a block session's float columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// `double`: every value bit for bit (`--encoding protobuf-block`).
    F64,
    /// `float`: every value rounded to the nearest `f32`, about 7 significant digits
    /// (`--encoding protobuf-block-f32`); a finite value beyond `f32`'s range becomes infinite
    /// and reads back as NaN, as any value that is not finite does.
    F32,
}

/// The block message's fields in the order [`Columns::encode`] writes them (the field numbers
/// come from the message type: the properties sorted by name).
pub(crate) const BLOCK_FIELDS: [&str; 17] = [
    "t_ns",
    "seq",
    "joint",
    "dt_ns",
    "dseq",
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

/// A truth block's fields: `t_ns`, `dt_ns`, `joints`, then those of a `joints` entry.
pub(crate) const TRUTH_BLOCK_FIELDS: [&str; 6] = [
    "t_ns",
    "dt_ns",
    "joints",
    "joint",
    "theta_h_rad",
    "dtheta_h_rad_s",
];

/// The float columns, in [`BLOCK_FIELDS`]' order from `phase`.
const FLOATS: usize = 11;
/// The first float column's slot in [`BLOCK_FIELDS`].
const FIRST_FLOAT: usize = 6;
/// `torque_interaction_nm`'s column among the floats.
const TORQUE_INTERACTION: usize = 9;

fn floats(s: &JointState) -> [f64; FLOATS] {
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
        s.torque_interaction_nm.unwrap_or(0.0),
        s.cost,
    ]
}

/// One joint's open block on the writer thread: the columns of up to [`BLOCK_TICKS`] ticks.
/// Allocated once (for a full block), reused.
#[derive(Debug)]
pub(crate) struct Columns {
    t_ns: Vec<u64>,
    seq: Vec<u64>,
    cycle: Vec<u32>,
    floats: [Vec<f64>; FLOATS],
    /// Whether the block's ticks carry `torque_interaction_nm`.
    torque_interaction: bool,
}

impl Columns {
    pub(crate) fn new() -> Self {
        Self {
            t_ns: Vec::with_capacity(BLOCK_TICKS),
            seq: Vec::with_capacity(BLOCK_TICKS),
            cycle: Vec::with_capacity(BLOCK_TICKS),
            floats: std::array::from_fn(|_| Vec::with_capacity(BLOCK_TICKS)),
            torque_interaction: false,
        }
    }

    /// Ticks in the block.
    pub(crate) fn len(&self) -> usize {
        self.t_ns.len()
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.t_ns.is_empty()
    }

    /// The time of the block's first tick (its message's log time).
    pub(crate) fn first_t_ns(&self) -> Option<u64> {
        self.t_ns.first().copied()
    }

    /// Whether `s` can join the block: there is room, and it has `torque_interaction_nm` if
    /// and only if the block's ticks do.
    pub(crate) fn fits(&self, s: &JointState) -> bool {
        self.is_empty()
            || (self.len() < BLOCK_TICKS
                && self.torque_interaction == s.torque_interaction_nm.is_some())
    }

    /// Adds a tick (the caller checked [`fits`](Self::fits)).
    pub(crate) fn push(&mut self, s: &JointState) {
        if self.is_empty() {
            self.torque_interaction = s.torque_interaction_nm.is_some();
        }
        self.t_ns.push(s.t_ns);
        self.seq.push(s.seq);
        self.cycle.push(s.cycle);
        for (column, v) in self.floats.iter_mut().zip(floats(s)) {
            column.push(v);
        }
    }

    pub(crate) fn clear(&mut self) {
        self.t_ns.clear();
        self.seq.clear();
        self.cycle.clear();
        for c in &mut self.floats {
            c.clear();
        }
    }

    /// Appends the block's protobuf message; `numbers` are the block type's field numbers
    /// ([`BLOCK_FIELDS`]' order), `joint` the joint's name. An empty block writes nothing.
    pub(crate) fn encode(
        &self,
        numbers: &Numbers,
        joint: &str,
        precision: Precision,
        out: &mut Vec<u8>,
    ) -> Result<(), ProtoError> {
        let n = numbers.0.as_slice();
        if n.len() != BLOCK_FIELDS.len() {
            return Err(ProtoError::WrongType);
        }
        let (Some(&t0), Some(&seq0)) = (self.t_ns.first(), self.seq.first()) else {
            return Ok(());
        };
        proto::put_u64(out, n[0], t0);
        proto::put_u64(out, n[1], seq0);
        proto::put_bytes(out, n[2], joint.as_bytes());
        put_packed_deltas(out, n[3], &self.t_ns);
        put_packed_deltas(out, n[4], &self.seq);
        put_packed_varints(out, n[5], self.cycle.iter().map(|&c| u64::from(c)));
        for (k, column) in self.floats.iter().enumerate() {
            if k == TORQUE_INTERACTION && !self.torque_interaction {
                continue;
            }
            let number = n[FIRST_FLOAT + k];
            proto::put_tag(out, number, proto::LEN);
            match precision {
                Precision::F64 => {
                    proto::put_varint(out, 8 * column.len() as u64);
                    for v in column {
                        out.extend_from_slice(&v.to_le_bytes());
                    }
                }
                Precision::F32 => {
                    proto::put_varint(out, 4 * column.len() as u64);
                    for &v in column {
                        out.extend_from_slice(&(v as f32).to_le_bytes());
                    }
                }
            }
        }
        Ok(())
    }
}

fn varint_len(v: u64) -> u64 {
    u64::from((64 - (v | 1).leading_zeros()).div_ceil(7))
}

fn put_packed_varints(out: &mut Vec<u8>, number: u32, values: impl Iterator<Item = u64> + Clone) {
    let len: u64 = values.clone().map(varint_len).sum();
    proto::put_tag(out, number, proto::LEN);
    proto::put_varint(out, len);
    for v in values {
        proto::put_varint(out, v);
    }
}

/// `values` as their steps: 0, then each value less the one before (wrapping).
fn put_packed_deltas(out: &mut Vec<u8>, number: u32, values: &[u64]) {
    let deltas = values
        .iter()
        .scan(values.first().copied().unwrap_or(0), |prev, &v| {
            let d = v.wrapping_sub(*prev);
            *prev = v;
            Some(d)
        });
    put_packed_varints(out, number, deltas);
}

/// The writer thread's open block of `/pilot/truth`: up to [`BLOCK_TICKS`] ticks of the same
/// joints. Allocated once, reused.
#[derive(Debug)]
pub(crate) struct TruthColumns {
    t_ns: Vec<u64>,
    count: u8,
    joint: [u8; MAX_JOINTS],
    theta: [Vec<f64>; MAX_JOINTS],
    dtheta: [Vec<f64>; MAX_JOINTS],
}

impl TruthColumns {
    pub(crate) fn new() -> Self {
        Self {
            t_ns: Vec::with_capacity(BLOCK_TICKS),
            count: 0,
            joint: [0; MAX_JOINTS],
            theta: std::array::from_fn(|_| Vec::with_capacity(BLOCK_TICKS)),
            dtheta: std::array::from_fn(|_| Vec::with_capacity(BLOCK_TICKS)),
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.t_ns.len()
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.t_ns.is_empty()
    }

    pub(crate) fn first_t_ns(&self) -> Option<u64> {
        self.t_ns.first().copied()
    }

    fn entries(t: &PilotTruth) -> usize {
        usize::from(t.count).min(MAX_JOINTS)
    }

    /// Whether `t` can join: there is room and it has the block's joints in its order.
    pub(crate) fn fits(&self, t: &PilotTruth) -> bool {
        let n = Self::entries(t);
        self.is_empty()
            || (self.len() < BLOCK_TICKS
                && usize::from(self.count) == n
                && self.joint[..n] == t.joint[..n])
    }

    /// Adds a tick (the caller checked [`fits`](Self::fits)).
    pub(crate) fn push(&mut self, t: &PilotTruth) {
        let n = Self::entries(t);
        if self.is_empty() {
            self.count = n as u8;
            self.joint = t.joint;
        }
        self.t_ns.push(t.t_ns);
        for k in 0..n {
            self.theta[k].push(t.theta_h_rad[k]);
            self.dtheta[k].push(t.dtheta_h_rad_s[k]);
        }
    }

    pub(crate) fn clear(&mut self) {
        self.t_ns.clear();
        for c in self.theta.iter_mut().chain(self.dtheta.iter_mut()) {
            c.clear();
        }
    }

    /// Appends the block's protobuf message; `numbers` in [`TRUTH_BLOCK_FIELDS`]' order,
    /// `joints` names the joint indices.
    pub(crate) fn encode(
        &self,
        numbers: &Numbers,
        joints: &[String],
        precision: Precision,
        out: &mut Vec<u8>,
    ) -> Result<(), ProtoError> {
        let n = numbers.0.as_slice();
        if n.len() != TRUTH_BLOCK_FIELDS.len() {
            return Err(ProtoError::WrongType);
        }
        let Some(&t0) = self.t_ns.first() else {
            return Ok(());
        };
        proto::put_u64(out, n[0], t0);
        put_packed_deltas(out, n[1], &self.t_ns);
        for k in 0..usize::from(self.count) {
            let j = self.joint[k];
            let name = joints.get(usize::from(j)).ok_or(ProtoError::JointIndex {
                joint: j,
                joints: joints.len(),
            })?;
            proto::put_nested(out, n[2], |o| {
                proto::put_bytes(o, n[3], name.as_bytes());
                put_packed_floats(o, n[4], &self.theta[k], precision);
                put_packed_floats(o, n[5], &self.dtheta[k], precision);
            });
        }
        Ok(())
    }
}

fn put_packed_floats(out: &mut Vec<u8>, number: u32, column: &[f64], precision: Precision) {
    proto::put_tag(out, number, proto::LEN);
    match precision {
        Precision::F64 => {
            proto::put_varint(out, 8 * column.len() as u64);
            for v in column {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        Precision::F32 => {
            proto::put_varint(out, 4 * column.len() as u64);
            for &v in column {
                out.extend_from_slice(&(v as f32).to_le_bytes());
            }
        }
    }
}

/// The floats of a float column's field `w` (packed or one value), appended to `out`; `None`
/// when the wire type does not fit the precision.
fn read_floats(
    w: Wire<'_>,
    precision: Precision,
    out: &mut Vec<f64>,
) -> Option<Result<(), ProtoError>> {
    match (w, precision) {
        (Wire::Fixed64(v), Precision::F64) => out.push(v),
        (Wire::Fixed32(v), Precision::F32) => out.push(f64::from(v)),
        (Wire::Len(b), _) => {
            let size = match precision {
                Precision::F64 => 8,
                Precision::F32 => 4,
            };
            if b.len() % size != 0 {
                return Some(Err(ProtoError::PastEnd));
            }
            out.extend(b.chunks_exact(size).map(|x| match precision {
                Precision::F64 => f64::from_le_bytes(x.try_into().expect("8 bytes")),
                Precision::F32 => f64::from(f32::from_le_bytes(x.try_into().expect("4 bytes"))),
            }));
        }
        _ => return None,
    }
    Some(Ok(()))
}

/// The varints of an integer column's field `w` (packed or one value), appended to `out`.
fn read_varints(w: Wire<'_>, out: &mut Vec<u64>) -> Option<Result<(), ProtoError>> {
    match w {
        Wire::Varint(v) => out.push(v),
        Wire::Len(b) => {
            let mut r = Reader { data: b, at: 0 };
            while r.at < b.len() {
                match r.varint() {
                    Ok(v) => out.push(v),
                    Err(e) => return Some(Err(e)),
                }
            }
        }
        _ => return None,
    }
    Some(Ok(()))
}

/// Expands a `/pilot/truth` block into its records, appended to `out` in tick order (floats
/// read as [`decode_block`] reads them). Refused as the per-tick truth is (more joints than a
/// plant has, a joint twice, a joint the session does not have), and a column whose length is
/// not the block's tick count.
pub(crate) fn decode_truth_block(
    data: &[u8],
    numbers: &Numbers,
    precision: Precision,
    joints: &[String],
    out: &mut Vec<PilotTruth>,
) -> Result<(), DecodeError> {
    let n = numbers.0.as_slice();
    if n.len() != TRUTH_BLOCK_FIELDS.len() {
        return Err(ProtoError::WrongType.into());
    }
    let wrong = |k: usize, w: Wire<'_>| DecodeError::WireType {
        field: TRUTH_BLOCK_FIELDS[k],
        wire: w.code(),
    };
    let mut t0 = None;
    let mut dt = Vec::new();
    let mut entries: Vec<(u8, Vec<f64>, Vec<f64>)> = Vec::new();
    proto::each_field(data, |num, w| {
        if num == n[0] {
            match w {
                Wire::Varint(v) => t0 = Some(v),
                w => return Err(wrong(0, w)),
            }
        } else if num == n[1] {
            read_varints(w, &mut dt).ok_or_else(|| wrong(1, w))??;
        } else if num == n[2] {
            let Wire::Len(body) = w else {
                return Err(wrong(2, w));
            };
            if entries.len() == MAX_JOINTS {
                return Err(DecodeError::TooManyJoints {
                    joints: MAX_JOINTS + 1,
                });
            }
            let (mut name, mut theta, mut dtheta) = (None, Vec::new(), Vec::new());
            proto::each_field(body, |num, w| {
                if num == n[3] {
                    let Wire::Len(b) = w else {
                        return Err(wrong(3, w));
                    };
                    name = Some(std::str::from_utf8(b).map_err(|_| ProtoError::NotUtf8 {
                        field: TRUTH_BLOCK_FIELDS[3].to_string(),
                    })?);
                } else if num == n[4] {
                    read_floats(w, precision, &mut theta).ok_or_else(|| wrong(4, w))??;
                } else if num == n[5] {
                    read_floats(w, precision, &mut dtheta).ok_or_else(|| wrong(5, w))??;
                }
                Ok(())
            })?;
            let name = name.ok_or(DecodeError::Missing(TRUTH_BLOCK_FIELDS[3]))?;
            let j = joint_index(joints, name)?;
            if entries.iter().any(|e| e.0 == j) {
                return Err(DecodeError::DuplicateJoint);
            }
            entries.push((j, theta, dtheta));
        }
        Ok(())
    })?;
    let t0 = t0.ok_or(DecodeError::Missing(TRUTH_BLOCK_FIELDS[0]))?;
    let ticks = dt.len();
    if ticks == 0 {
        return Err(DecodeError::Missing(TRUTH_BLOCK_FIELDS[1]));
    }
    for (_, theta, dtheta) in &entries {
        for (k, c) in [(4, theta), (5, dtheta)] {
            if c.len() != ticks {
                return Err(DecodeError::BlockColumn {
                    field: TRUTH_BLOCK_FIELDS[k],
                    len: c.len(),
                    ticks,
                });
            }
        }
    }
    out.reserve(ticks);
    let mut t = t0;
    for (i, d) in dt.iter().enumerate() {
        t = t.wrapping_add(*d);
        let mut truth = PilotTruth::new(t);
        for (j, theta, dtheta) in &entries {
            truth.push(
                *j,
                proto::json_float(theta[i]),
                proto::json_float(dtheta[i]),
            );
        }
        out.push(truth);
    }
    Ok(())
}

/// One column as it is read: integers, or floats widened to `f64`.
#[derive(Default)]
struct Column {
    ints: Vec<u64>,
    floats: Vec<f64>,
}

/// Expands a block message into its records, appended to `out` in tick order; `joints` maps
/// the joint's name back to its index. Each float is read as the default encoding reads it
/// (a value that is not finite is NaN); with [`Precision::F32`] widened from `f32`. Refused:
/// a column whose length is not the block's tick count (`dt_ns`'s; `torque_interaction_nm`
/// may be empty), an empty block, a field of the wrong wire type, a cycle beyond `u32`.
pub(crate) fn decode_block(
    data: &[u8],
    numbers: &Numbers,
    precision: Precision,
    joints: &[String],
    out: &mut Vec<JointState>,
) -> Result<(), DecodeError> {
    let n = numbers.0.as_slice();
    if n.len() != BLOCK_FIELDS.len() {
        return Err(ProtoError::WrongType.into());
    }
    let mut t0 = None;
    let mut seq0 = None;
    let mut joint = None;
    let mut columns: [Column; BLOCK_FIELDS.len()] = std::array::from_fn(|_| Column::default());
    let wrong = |k: usize, w: Wire<'_>| DecodeError::WireType {
        field: BLOCK_FIELDS[k],
        wire: w.code(),
    };
    proto::each_field(data, |num, w| {
        // An unknown field is skipped, as protobuf readers do.
        let Some(k) = n.iter().position(|&x| x == num) else {
            return Ok(());
        };
        let c = &mut columns[k];
        match (k, w) {
            (0, Wire::Varint(v)) => t0 = Some(v),
            (1, Wire::Varint(v)) => seq0 = Some(v),
            (2, Wire::Len(b)) => {
                joint = Some(std::str::from_utf8(b).map_err(|_| ProtoError::NotUtf8 {
                    field: BLOCK_FIELDS[2].to_string(),
                })?)
            }
            (3..=5, Wire::Varint(v)) => c.ints.push(v),
            (3..=5, Wire::Len(b)) => {
                let mut r = Reader { data: b, at: 0 };
                while r.at < b.len() {
                    c.ints.push(r.varint()?);
                }
            }
            (FIRST_FLOAT.., Wire::Fixed64(v)) if precision == Precision::F64 => c.floats.push(v),
            (FIRST_FLOAT.., Wire::Fixed32(v)) if precision == Precision::F32 => {
                c.floats.push(f64::from(v))
            }
            (FIRST_FLOAT.., Wire::Len(b)) => {
                let size = match precision {
                    Precision::F64 => 8,
                    Precision::F32 => 4,
                };
                if b.len() % size != 0 {
                    return Err(ProtoError::PastEnd.into());
                }
                c.floats
                    .extend(b.chunks_exact(size).map(|x| match precision {
                        Precision::F64 => f64::from_le_bytes(x.try_into().expect("8 bytes")),
                        Precision::F32 => {
                            f64::from(f32::from_le_bytes(x.try_into().expect("4 bytes")))
                        }
                    }));
            }
            (k, w) => return Err(wrong(k, w)),
        }
        Ok(())
    })?;
    let t0 = t0.ok_or(DecodeError::Missing(BLOCK_FIELDS[0]))?;
    let seq0 = seq0.ok_or(DecodeError::Missing(BLOCK_FIELDS[1]))?;
    let name = joint.ok_or(DecodeError::Missing(BLOCK_FIELDS[2]))?;
    let joint = joint_index(joints, name)?;
    let ticks = columns[3].ints.len();
    if ticks == 0 {
        return Err(DecodeError::Missing(BLOCK_FIELDS[3]));
    }
    for (k, c) in columns.iter().enumerate().skip(4) {
        let len = c.ints.len() + c.floats.len();
        let optional = k == FIRST_FLOAT + TORQUE_INTERACTION && len == 0;
        if len != ticks && !optional {
            return Err(DecodeError::BlockColumn {
                field: BLOCK_FIELDS[k],
                len,
                ticks,
            });
        }
    }
    let torque_interaction = !columns[FIRST_FLOAT + TORQUE_INTERACTION].floats.is_empty();
    let f = |k: usize, i: usize| proto::json_float(columns[FIRST_FLOAT + k].floats[i]);
    out.reserve(ticks);
    let (mut t, mut seq) = (t0, seq0);
    for i in 0..ticks {
        t = t.wrapping_add(columns[3].ints[i]);
        seq = seq.wrapping_add(columns[4].ints[i]);
        let cycle = columns[5].ints[i];
        out.push(JointState {
            t_ns: t,
            seq,
            joint,
            cycle: u32::try_from(cycle).map_err(|_| DecodeError::IntOutOfRange {
                field: "cycle",
                value: cycle,
                ty: "u32",
            })?,
            phase: f(0, i),
            theta_e_rad: f(1, i),
            dtheta_e_rad_s: f(2, i),
            theta_h_meas_rad: f(3, i),
            dtheta_h_meas_rad_s: f(4, i),
            y_rad: f(5, i),
            dy_rad_s: f(6, i),
            coupling: f(7, i),
            torque_cmd_nm: f(8, i),
            torque_interaction_nm: torque_interaction.then(|| f(TORQUE_INTERACTION, i)),
            cost: f(10, i),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::proto::message_type;
    use crate::session::schema;

    fn state(i: u64, torque: Option<f64>) -> JointState {
        let x = i as f64;
        JointState {
            t_ns: 1_000_000 * i + 7,
            seq: i,
            joint: 1,
            cycle: (i / 100) as u32,
            phase: (-x / 300.0).exp(),
            theta_e_rad: (x * 0.01).sin() * 0.3 + 0.1,
            dtheta_e_rad_s: (x * 0.01).cos() * 3.0,
            theta_h_meas_rad: 0.1 + 0.2,
            dtheta_h_meas_rad_s: -1.5e-300,
            y_rad: f64::NAN,
            dy_rad_s: -0.0,
            coupling: 1.0 / 3.0,
            torque_cmd_nm: 1e40,
            torque_interaction_nm: torque,
            cost: f64::INFINITY,
        }
    }

    fn bits(s: &JointState) -> Vec<u64> {
        let mut v: Vec<u64> = floats(s).map(f64::to_bits).to_vec();
        v.extend([s.t_ns, s.seq, u64::from(s.cycle), u64::from(s.joint)]);
        v.push(u64::from(s.torque_interaction_nm.is_some()));
        v
    }

    /// What the default encoding reads back: NaN for a value that is not finite.
    fn as_read(mut s: JointState, precision: Precision) -> JointState {
        let read = |v: f64| {
            let v = match precision {
                Precision::F64 => v,
                Precision::F32 => f64::from(v as f32),
            };
            proto::json_float(v)
        };
        s.phase = read(s.phase);
        s.theta_e_rad = read(s.theta_e_rad);
        s.dtheta_e_rad_s = read(s.dtheta_e_rad_s);
        s.theta_h_meas_rad = read(s.theta_h_meas_rad);
        s.dtheta_h_meas_rad_s = read(s.dtheta_h_meas_rad_s);
        s.y_rad = read(s.y_rad);
        s.dy_rad_s = read(s.dy_rad_s);
        s.coupling = read(s.coupling);
        s.torque_cmd_nm = read(s.torque_cmd_nm);
        s.torque_interaction_nm = s.torque_interaction_nm.map(read);
        s.cost = read(s.cost);
        s
    }

    fn round_trip(states: &[JointState], precision: Precision) -> Vec<JointState> {
        let def = match precision {
            Precision::F64 => &schema::JOINT_STATE_BLOCK,
            Precision::F32 => &schema::JOINT_STATE_BLOCK_F32,
        };
        let t = message_type(def).unwrap();
        let mut c = Columns::new();
        for s in states {
            assert!(c.fits(s));
            c.push(s);
        }
        let mut buf = Vec::new();
        c.encode(&t.numbers, "b", precision, &mut buf).unwrap();
        let mut out = Vec::new();
        decode_block(
            &buf,
            &t.numbers,
            precision,
            &["a".into(), "b".into()],
            &mut out,
        )
        .unwrap();
        out
    }

    #[test]
    fn a_block_reads_back_bit_for_bit_in_f64_and_rounded_in_f32() {
        for torque in [None, Some(-3.25)] {
            let states: Vec<JointState> = (0..BLOCK_TICKS as u64)
                .map(|i| state(i, torque.map(|t| t * i as f64)))
                .collect();
            for precision in [Precision::F64, Precision::F32] {
                let back = round_trip(&states, precision);
                assert_eq!(back.len(), states.len());
                for (a, b) in states.iter().zip(&back) {
                    assert_eq!(bits(&as_read(*a, precision)), bits(b), "{precision:?}");
                }
            }
        }
    }

    #[test]
    fn times_and_sequence_numbers_of_any_u64_round_trip() {
        let mut states: Vec<JointState> = (0..5).map(|i| state(i, None)).collect();
        states[1].t_ns = u64::MAX;
        states[2].t_ns = 0;
        states[3].seq = u64::MAX;
        states[4].seq = 3;
        states[4].cycle = u32::MAX;
        let back = round_trip(&states, Precision::F64);
        for (a, b) in states.iter().zip(&back) {
            assert_eq!((a.t_ns, a.seq, a.cycle), (b.t_ns, b.seq, b.cycle));
        }
    }

    #[test]
    fn a_block_is_full_at_block_ticks_and_holds_one_presence_of_the_strap_torque() {
        let mut c = Columns::new();
        for i in 0..BLOCK_TICKS as u64 {
            assert!(c.fits(&state(i, None)));
            c.push(&state(i, None));
        }
        assert!(!c.fits(&state(999, None)));
        c.clear();
        c.push(&state(0, None));
        assert!(!c.fits(&state(1, Some(1.0))));
        assert!(c.fits(&state(1, None)));
    }

    #[test]
    fn a_bad_block_is_an_error_naming_the_column_not_a_panic() {
        let t = message_type(&schema::JOINT_STATE_BLOCK).unwrap();
        let joints: Vec<String> = vec!["a".into(), "b".into()];
        let mut c = Columns::new();
        for i in 0..3 {
            c.push(&state(i, Some(1.0)));
        }
        let mut buf = Vec::new();
        c.encode(&t.numbers, "b", Precision::F64, &mut buf).unwrap();
        for cut in 0..buf.len() {
            let mut out = Vec::new();
            let _ = decode_block(&buf[..cut], &t.numbers, Precision::F64, &joints, &mut out);
        }
        // One more `cost` than ticks.
        let mut longer = buf.clone();
        let cost = t.numbers.0[FIRST_FLOAT + 10];
        proto::put_tag(&mut longer, cost, proto::FIXED64);
        longer.extend_from_slice(&1.0f64.to_le_bytes());
        let e = decode_block(
            &longer,
            &t.numbers,
            Precision::F64,
            &joints,
            &mut Vec::new(),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "column cost has 4 entries, the block's dt_ns has 3 (one per tick)"
        );
        // An f32 column in an f64 block.
        let mut f32s = Vec::new();
        c.encode(&t.numbers, "b", Precision::F32, &mut f32s)
            .unwrap();
        assert!(decode_block(&f32s, &t.numbers, Precision::F64, &joints, &mut Vec::new()).is_err());
        // A joint the session does not have.
        let e = decode_block(
            &buf,
            &t.numbers,
            Precision::F64,
            &joints[..1],
            &mut Vec::new(),
        )
        .unwrap_err();
        assert!(matches!(e, DecodeError::UnknownJoint { .. }), "{e:?}");
    }

    #[test]
    fn a_truth_block_reads_back_as_its_ticks() {
        let joints: Vec<String> = vec!["a".into(), "b".into(), "c".into()];
        for (precision, def) in [
            (Precision::F64, &schema::PILOT_TRUTH_BLOCK),
            (Precision::F32, &schema::PILOT_TRUTH_BLOCK_F32),
        ] {
            let t = message_type(def).unwrap();
            let mut c = TruthColumns::new();
            let mut ticks = Vec::new();
            for i in 0..BLOCK_TICKS as u64 {
                let mut p = PilotTruth::new(1_000_000 * i);
                p.push(2, 0.1 + 0.2 * i as f64, f64::NAN);
                p.push(0, -0.0, 1e-310 * i as f64);
                assert!(c.fits(&p));
                c.push(&p);
                ticks.push(p);
            }
            let mut other = PilotTruth::new(0);
            other.push(0, 1.0, 1.0);
            assert!(!c.fits(&other));
            let mut buf = Vec::new();
            c.encode(&t.numbers, &joints, precision, &mut buf).unwrap();
            let mut back = Vec::new();
            decode_truth_block(&buf, &t.numbers, precision, &joints, &mut back).unwrap();
            assert_eq!(back.len(), ticks.len());
            let read = |v: f64| match precision {
                Precision::F64 => proto::json_float(v),
                Precision::F32 => proto::json_float(f64::from(v as f32)),
            };
            for (a, b) in ticks.iter().zip(&back) {
                assert_eq!((a.t_ns, a.count, a.joint), (b.t_ns, b.count, b.joint));
                for k in 0..2 {
                    assert_eq!(read(a.theta_h_rad[k]).to_bits(), b.theta_h_rad[k].to_bits());
                    assert_eq!(
                        read(a.dtheta_h_rad_s[k]).to_bits(),
                        b.dtheta_h_rad_s[k].to_bits()
                    );
                }
            }
            for cut in 0..buf.len() {
                let _ = decode_truth_block(&buf[..cut], &t.numbers, precision, &joints, &mut back);
            }
            let e = decode_truth_block(&buf, &t.numbers, precision, &joints[..1], &mut back)
                .unwrap_err();
            assert!(matches!(e, DecodeError::UnknownJoint { .. }), "{e:?}");
        }
    }

    #[test]
    fn the_block_message_types_have_packed_columns_and_f32_floats() {
        let f64s = message_type(&schema::JOINT_STATE_BLOCK).unwrap();
        let f32s = message_type(&schema::JOINT_STATE_BLOCK_F32).unwrap();
        for (t, ty) in [(&f64s, proto::Ty::F64), (&f32s, proto::Ty::F32)] {
            let cost = t.desc.fields.iter().find(|f| f.name == "cost").unwrap();
            assert!(cost.repeated && cost.packed);
            assert_eq!(cost.ty, ty);
            let joint = t.desc.fields.iter().find(|f| f.name == "joint").unwrap();
            assert!(!joint.repeated && !joint.packed);
        }
        // The per-tick type is unchanged: nothing packed, doubles.
        let tick = message_type(&schema::JOINT_STATE).unwrap();
        assert!(tick.desc.fields.iter().all(|f| !f.packed));
    }
}
