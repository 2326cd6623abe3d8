//! The node protocol: typed messages between the main controller, the joint node controllers
//! and the smart shoes, their fixed-point encoding and a total decoder.
//!
//! # Frame layout
//! Every frame starts with the AUTOSAR E2E profile 1 header ([`super::e2e`]): the CRC in byte
//! 0 and the alive counter in the low nibble of byte 1. The data ID of a message is its CAN
//! id. The high nibble of byte 1 carries a small field of the message, so that a 16-bit
//! signal starts on byte 2. Multi-byte signals are little-endian (Intel order, `@1` in the
//! DBC), the native order of the node controllers' ARM cores.
//!
//! | message | id | dlc | byte 1 high nibble | bytes 2.. |
//! |---|---|---|---|---|
//! | [`EStop`] | 0x000 | 4 | reserved (0) | 2: source node code, 3: reason code |
//! | [`Command`] | 0x100 + j | 4 | mode | 2–3: torque, i16 × 0.01 N·m |
//! | [`State`] | 0x180 + j | 8 | status flags | 2–3: joint angle, i16 × 1e-4 rad; 4–5: joint velocity, i16 × 1e-3 rad/s; 6–7: pilot joint angle, i16 × 1e-4 rad |
//! | [`Diagnostic`] | 0x200 + j | 8 | reserved (0) | 2–3: motor current, i16 × 0.01 A; 4–5: proximal strap inclinometer, 6–7: distal strap inclinometer, i16 × 1e-4 rad |
//! | [`GaitEvent`] | 0x280 + foot | 4 | kind | 2–3: event counter, u16 |
//! | [`Heartbeat`] | 0x700 + node code | 6 | node state | 2–5: uptime, u32 ms |
//!
//! Lower ids win arbitration, so the order of the table is the order of priority: an e-stop
//! beats everything, commands beat the states they answer, and housekeeping comes last.
//! Joint index j: the knee platform has one joint, `knee` = 0; the exoskeleton has left hip 0,
//! left knee 1, right hip 2, right knee 3. Node codes: main 0x01, joint node j 0x10 + j, shoe
//! 0x20 + foot (left 0, right 1). Angles and torques are positive in flexion.
//!
//! # Why these scales
//! The quantisation error of a signal is at most half an LSB (RMS LSB/√12), and each scale
//! keeps it below what the sensor behind it can resolve:
//! - angles, 1e-4 rad (range ±3.28 rad): a strap inclinometer's noise is 0.1–0.5°
//!   (1.7e-3–8.7e-3 rad), 17–87 LSB; a 14-bit-per-revolution joint encoder resolves
//!   2π/2¹⁴ = 3.8e-4 rad, so the wire (≤ 5e-5 rad error) does not coarsen it;
//! - velocity, 1e-3 rad/s (range ±32.8 rad/s; gait peaks near 7 rad/s): one encoder count per
//!   1 ms tick is already 0.38 rad/s of velocity;
//! - torque, 0.01 N·m (range ±327 N·m): HUALEX's 90 W motors behind a 150:1 gear deliver tens
//!   of N·m at the joint; with a torque constant of about 30 mN·m/A (our assumption: the paper
//!   does not give the motor) a 10 mA step of the current loop is 0.045 N·m, 4.5 LSB;
//! - current, 0.01 A (range ±327 A): the driver's own current resolution is of this order.
//!
//! # Encoding and decoding
//! Encoding a non-finite value is an error; a finite value outside a signal's range is
//! clamped to the range, and [`Encoded::saturated`] says how many signals were, so that the
//! controller can count it. Decoding is total: any id, dlc and bytes give a message or a
//! [`DecodeError`], never a panic. Neither allocates. Reserved bits are written as 0 and
//! ignored on reading. An e-stop is never refused for its content (an unknown reason or
//! source still stops the machine), only for a bad dlc or E2E check.

mod fields;

pub use fields::{EStopReason, Foot, GaitEventKind, Joint, Mode, Node, NodeState, StatusFlags};

use super::e2e::{self, AliveCounter};
use super::{Frame, MAX_DLC};
use thiserror::Error;

/// CAN id of [`EStop`].
pub const ESTOP_ID: u16 = 0x000;
/// CAN id of [`Command`] for joint 0 (joint j: + j).
pub const COMMAND_BASE: u16 = 0x100;
/// CAN id of [`State`] for joint 0.
pub const STATE_BASE: u16 = 0x180;
/// CAN id of [`Diagnostic`] for joint 0.
pub const DIAGNOSTIC_BASE: u16 = 0x200;
/// CAN id of [`GaitEvent`] for the left foot (right: + 1).
pub const GAIT_EVENT_BASE: u16 = 0x280;
/// CAN id of [`Heartbeat`] for node code 0 (node n: + n, CANopen style).
pub const HEARTBEAT_BASE: u16 = 0x700;
/// Active joints the protocol addresses.
pub const MAX_JOINTS: u8 = 4;

/// LSB of torques, N·m.
pub const TORQUE_LSB_NM: f64 = 0.01;
/// LSB of angles, rad.
pub const ANGLE_LSB_RAD: f64 = 1e-4;
/// LSB of angular velocities, rad/s.
pub const VELOCITY_LSB_RAD_S: f64 = 1e-3;
/// LSB of motor currents, A.
pub const CURRENT_LSB_A: f64 = 0.01;

/// Emergency stop, from any node to all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EStop {
    /// Code of the node that raised it ([`Node::code`]); kept raw so that an e-stop from an
    /// unknown node still acts.
    pub source_node: u8,
    /// Why.
    pub reason: EStopReason,
}

/// Main controller → joint node: what to do with the motor this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Addressed joint.
    pub joint: Joint,
    /// Motor mode.
    pub mode: Mode,
    /// Joint torque, N·m (used in [`Mode::Torque`]).
    pub torque_nm: f64,
}

/// Joint node → main controller, every tick: the joint's and the pilot's angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Reporting joint.
    pub joint: Joint,
    /// Exoskeleton joint angle θ_e from the encoder, rad.
    pub angle_rad: f64,
    /// Exoskeleton joint velocity from the encoder, rad/s.
    pub velocity_rad_s: f64,
    /// Pilot's joint angle θ_h from the node's two strap inclinometers, rad.
    pub pilot_angle_rad: f64,
    /// Node status.
    pub flags: StatusFlags,
}

/// Joint node → main controller, at a slower rate: the raw sensors behind [`State`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diagnostic {
    /// Reporting joint.
    pub joint: Joint,
    /// Motor current, A.
    pub current_a: f64,
    /// Inclination of the proximal strap (thigh for a knee, trunk for a hip), rad.
    pub proximal_incl_rad: f64,
    /// Inclination of the distal strap (shank for a knee, thigh for a hip), rad.
    pub distal_incl_rad: f64,
}

/// Shoe → main controller: a heel strike or toe off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitEvent {
    /// Which shoe.
    pub foot: Foot,
    /// Which event.
    pub kind: GaitEventKind,
    /// Events of this shoe so far, wrapping at 65535 (a receiver sees missed events).
    pub count: u16,
}

/// Any node → all: the node is alive, and in which state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    /// Sending node (its code is in the CAN id).
    pub node: Node,
    /// Life-cycle state.
    pub state: NodeState,
    /// Time since the node booted, ms (wraps after 49.7 days).
    pub uptime_ms: u32,
}

/// Any message of the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// See [`EStop`].
    EStop(EStop),
    /// See [`Command`].
    Command(Command),
    /// See [`State`].
    State(State),
    /// See [`Diagnostic`].
    Diagnostic(Diagnostic),
    /// See [`GaitEvent`].
    GaitEvent(GaitEvent),
    /// See [`Heartbeat`].
    Heartbeat(Heartbeat),
}

/// Which message a CAN id carries, and for whom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// Id 0x000.
    EStop,
    /// Id 0x100 + j.
    Command(Joint),
    /// Id 0x180 + j.
    State(Joint),
    /// Id 0x200 + j.
    Diagnostic(Joint),
    /// Id 0x280 + foot.
    GaitEvent(Foot),
    /// Id 0x700 + node code.
    Heartbeat(Node),
}

impl MessageKind {
    /// Every message of the protocol, in order of CAN id (the exoskeleton's full set; the knee
    /// platform uses those of joint 0, the left shoe and its three nodes).
    pub const ALL: [Self; 22] = [
        Self::EStop,
        Self::Command(Joint::of(0)),
        Self::Command(Joint::of(1)),
        Self::Command(Joint::of(2)),
        Self::Command(Joint::of(3)),
        Self::State(Joint::of(0)),
        Self::State(Joint::of(1)),
        Self::State(Joint::of(2)),
        Self::State(Joint::of(3)),
        Self::Diagnostic(Joint::of(0)),
        Self::Diagnostic(Joint::of(1)),
        Self::Diagnostic(Joint::of(2)),
        Self::Diagnostic(Joint::of(3)),
        Self::GaitEvent(Foot::Left),
        Self::GaitEvent(Foot::Right),
        Self::Heartbeat(Node::Main),
        Self::Heartbeat(Node::Joint(Joint::of(0))),
        Self::Heartbeat(Node::Joint(Joint::of(1))),
        Self::Heartbeat(Node::Joint(Joint::of(2))),
        Self::Heartbeat(Node::Joint(Joint::of(3))),
        Self::Heartbeat(Node::Shoe(Foot::Left)),
        Self::Heartbeat(Node::Shoe(Foot::Right)),
    ];

    /// The message kind of CAN id `id`, or `None` if the protocol does not use it.
    pub fn from_id(id: u16) -> Option<Self> {
        let joint = |base: u16| u8::try_from(id - base).ok().and_then(Joint::new);
        match id {
            ESTOP_ID => Some(Self::EStop),
            0x100..=0x17F => joint(COMMAND_BASE).map(Self::Command),
            0x180..=0x1FF => joint(STATE_BASE).map(Self::State),
            0x200..=0x27F => joint(DIAGNOSTIC_BASE).map(Self::Diagnostic),
            0x280..=0x2FF => Foot::from_index((id - GAIT_EVENT_BASE) as u8).map(Self::GaitEvent),
            0x700..=0x77F => Node::from_code((id - HEARTBEAT_BASE) as u8).map(Self::Heartbeat),
            _ => None,
        }
    }

    /// The CAN id (and E2E data ID).
    pub fn can_id(self) -> u16 {
        match self {
            Self::EStop => ESTOP_ID,
            Self::Command(j) => COMMAND_BASE + u16::from(j.index()),
            Self::State(j) => STATE_BASE + u16::from(j.index()),
            Self::Diagnostic(j) => DIAGNOSTIC_BASE + u16::from(j.index()),
            Self::GaitEvent(f) => GAIT_EVENT_BASE + u16::from(f.index()),
            Self::Heartbeat(n) => HEARTBEAT_BASE + u16::from(n.code()),
        }
    }

    /// The data length every frame of this kind has.
    pub fn dlc(self) -> usize {
        match self {
            Self::EStop | Self::Command(_) | Self::GaitEvent(_) => 4,
            Self::State(_) | Self::Diagnostic(_) => 8,
            Self::Heartbeat(_) => 6,
        }
    }

    /// The message's name, for errors and logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::EStop => "EStop",
            Self::Command(_) => "Command",
            Self::State(_) => "State",
            Self::Diagnostic(_) => "Diagnostic",
            Self::GaitEvent(_) => "GaitEvent",
            Self::Heartbeat(_) => "Heartbeat",
        }
    }
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, Error, PartialEq)]
pub enum EncodeError {
    /// A signal is NaN or infinite.
    #[error("{message}: {signal} must be finite, got {value}")]
    NotFinite {
        /// The message.
        message: &'static str,
        /// The signal.
        signal: &'static str,
        /// Its value.
        value: f64,
    },
}

/// Why a frame is not a valid protocol message.
#[derive(Debug, Clone, Copy, Error, PartialEq, Eq)]
pub enum DecodeError {
    /// The protocol does not use this id.
    #[error("CAN id 0x{0:03X} is not a message of the node protocol")]
    UnknownId(u16),
    /// The frame has the wrong number of bytes for its message.
    #[error("{message} (id 0x{id:03X}): dlc {got}, expected {expected}")]
    WrongDlc {
        /// CAN id.
        id: u16,
        /// Message name.
        message: &'static str,
        /// The frame's dlc.
        got: usize,
        /// The message's dlc.
        expected: usize,
    },
    /// The E2E check failed: CRC mismatch (or the reserved counter value 15).
    #[error("{message} (id 0x{id:03X}): E2E check failed (CRC 0x{crc:02X} does not match, or counter 15)")]
    BadCrc {
        /// CAN id.
        id: u16,
        /// Message name.
        message: &'static str,
        /// The CRC byte the frame carried.
        crc: u8,
    },
    /// A field holds a value the protocol does not define.
    #[error("{message} (id 0x{id:03X}): {field} has the undefined value {value}")]
    BadValue {
        /// CAN id.
        id: u16,
        /// Message name.
        message: &'static str,
        /// Field name.
        field: &'static str,
        /// The value found.
        value: u8,
    },
}

/// An encoded frame and how many of its signals had to be clamped to their range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encoded {
    /// The protected frame, ready to send.
    pub frame: Frame,
    /// Signals clamped to their range (0 when every value fitted).
    pub saturated: u8,
}

/// Builds one frame's payload; counts saturated signals.
struct Writer {
    kind: MessageKind,
    data: [u8; MAX_DLC],
    saturated: u8,
}

impl Writer {
    fn new(kind: MessageKind, nibble: u8) -> Self {
        let mut data = [0; MAX_DLC];
        data[1] = (nibble & 0x0F) << 4;
        Self {
            kind,
            data,
            saturated: 0,
        }
    }

    fn bytes<const N: usize>(mut self, at: usize, b: [u8; N]) -> Self {
        self.data[at..at + N].copy_from_slice(&b);
        self
    }

    fn fixed(
        self,
        at: usize,
        signal: &'static str,
        value: f64,
        lsb: f64,
    ) -> Result<Self, EncodeError> {
        if !value.is_finite() {
            let message = self.kind.name();
            return Err(EncodeError::NotFinite {
                message,
                signal,
                value,
            });
        }
        let q = (value / lsb).round();
        let raw = q.clamp(f64::from(i16::MIN), f64::from(i16::MAX));
        let mut w = self.bytes(at, (raw as i16).to_le_bytes());
        w.saturated += u8::from(raw != q);
        Ok(w)
    }

    fn finish(mut self, counter: AliveCounter) -> Encoded {
        let (id, dlc) = (self.kind.can_id(), self.kind.dlc());
        self.data[1] |= counter.get();
        self.data[0] = e2e::crc(id, &self.data[..dlc]);
        Encoded {
            frame: Frame::from_protocol(id, dlc, self.data),
            saturated: self.saturated,
        }
    }
}

impl EStop {
    /// The protected frame carrying this message with alive counter `counter`.
    pub fn encode(&self, counter: AliveCounter) -> Encoded {
        Writer::new(MessageKind::EStop, 0)
            .bytes(2, [self.source_node, self.reason.code()])
            .finish(counter)
    }
}

impl Command {
    /// The protected frame carrying this message with alive counter `counter`.
    pub fn encode(&self, counter: AliveCounter) -> Result<Encoded, EncodeError> {
        Ok(
            Writer::new(MessageKind::Command(self.joint), self.mode.code())
                .fixed(2, "torque_nm", self.torque_nm, TORQUE_LSB_NM)?
                .finish(counter),
        )
    }
}

impl State {
    /// The protected frame carrying this message with alive counter `counter`.
    pub fn encode(&self, counter: AliveCounter) -> Result<Encoded, EncodeError> {
        Ok(
            Writer::new(MessageKind::State(self.joint), self.flags.bits())
                .fixed(2, "angle_rad", self.angle_rad, ANGLE_LSB_RAD)?
                .fixed(4, "velocity_rad_s", self.velocity_rad_s, VELOCITY_LSB_RAD_S)?
                .fixed(6, "pilot_angle_rad", self.pilot_angle_rad, ANGLE_LSB_RAD)?
                .finish(counter),
        )
    }
}

impl Diagnostic {
    /// The protected frame carrying this message with alive counter `counter`.
    pub fn encode(&self, counter: AliveCounter) -> Result<Encoded, EncodeError> {
        Ok(Writer::new(MessageKind::Diagnostic(self.joint), 0)
            .fixed(2, "current_a", self.current_a, CURRENT_LSB_A)?
            .fixed(
                4,
                "proximal_incl_rad",
                self.proximal_incl_rad,
                ANGLE_LSB_RAD,
            )?
            .fixed(6, "distal_incl_rad", self.distal_incl_rad, ANGLE_LSB_RAD)?
            .finish(counter))
    }
}

impl GaitEvent {
    /// The protected frame carrying this message with alive counter `counter`.
    pub fn encode(&self, counter: AliveCounter) -> Encoded {
        Writer::new(MessageKind::GaitEvent(self.foot), self.kind.code())
            .bytes(2, self.count.to_le_bytes())
            .finish(counter)
    }
}

impl Heartbeat {
    /// The protected frame carrying this message with alive counter `counter`.
    pub fn encode(&self, counter: AliveCounter) -> Encoded {
        Writer::new(MessageKind::Heartbeat(self.node), self.state.code())
            .bytes(2, self.uptime_ms.to_le_bytes())
            .finish(counter)
    }
}

impl Message {
    /// Which message this is, and for whom.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::EStop(_) => MessageKind::EStop,
            Message::Command(m) => MessageKind::Command(m.joint),
            Message::State(m) => MessageKind::State(m.joint),
            Message::Diagnostic(m) => MessageKind::Diagnostic(m.joint),
            Message::GaitEvent(m) => MessageKind::GaitEvent(m.foot),
            Message::Heartbeat(m) => MessageKind::Heartbeat(m.node),
        }
    }

    /// The CAN id (and E2E data ID).
    pub fn can_id(&self) -> u16 {
        self.kind().can_id()
    }

    /// The protected frame carrying this message with alive counter `counter`.
    pub fn encode(&self, counter: AliveCounter) -> Result<Encoded, EncodeError> {
        match self {
            Message::EStop(m) => Ok(m.encode(counter)),
            Message::Command(m) => m.encode(counter),
            Message::State(m) => m.encode(counter),
            Message::Diagnostic(m) => m.encode(counter),
            Message::GaitEvent(m) => Ok(m.encode(counter)),
            Message::Heartbeat(m) => Ok(m.encode(counter)),
        }
    }
}

/// Reads the fields of a frame that passed the id, dlc and E2E checks.
struct Reader<'a> {
    kind: MessageKind,
    data: &'a [u8],
}

impl Reader<'_> {
    fn nibble(&self) -> u8 {
        self.data[1] >> 4
    }

    fn u8_at(&self, at: usize) -> u8 {
        self.data[at]
    }

    fn raw16(&self, at: usize) -> [u8; 2] {
        [self.data[at], self.data[at + 1]]
    }

    fn fixed(&self, at: usize, lsb: f64) -> f64 {
        f64::from(i16::from_le_bytes(self.raw16(at))) * lsb
    }

    fn u16_at(&self, at: usize) -> u16 {
        u16::from_le_bytes(self.raw16(at))
    }

    fn u32_at(&self, at: usize) -> u32 {
        let d = self.data;
        u32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
    }

    /// The nibble decoded by `from_code`, or a [`DecodeError::BadValue`] naming `field`.
    fn code<T>(
        &self,
        field: &'static str,
        from_code: fn(u8) -> Option<T>,
    ) -> Result<T, DecodeError> {
        let value = self.nibble();
        from_code(value).ok_or(DecodeError::BadValue {
            id: self.kind.can_id(),
            message: self.kind.name(),
            field,
            value,
        })
    }
}

/// The message a frame carries: checks the id, the dlc and the E2E protection, then reads the
/// fields. Total: any frame gives a message or an error.
pub fn decode(frame: &Frame) -> Result<Message, DecodeError> {
    let id = frame.can_id();
    let kind = MessageKind::from_id(id).ok_or(DecodeError::UnknownId(id))?;
    let (message, data) = (kind.name(), frame.bytes());
    if data.len() != kind.dlc() {
        let (got, expected) = (data.len(), kind.dlc());
        return Err(DecodeError::WrongDlc {
            id,
            message,
            got,
            expected,
        });
    }
    if !e2e::check(data, id) {
        return Err(DecodeError::BadCrc {
            id,
            message,
            crc: data[0],
        });
    }
    read(&Reader { kind, data })
}

fn read(r: &Reader) -> Result<Message, DecodeError> {
    Ok(match r.kind {
        MessageKind::EStop => Message::EStop(EStop {
            source_node: r.u8_at(2),
            reason: EStopReason::from_code(r.u8_at(3)),
        }),
        MessageKind::Command(joint) => Message::Command(Command {
            joint,
            mode: r.code("mode", Mode::from_code)?,
            torque_nm: r.fixed(2, TORQUE_LSB_NM),
        }),
        MessageKind::State(joint) => Message::State(State {
            joint,
            angle_rad: r.fixed(2, ANGLE_LSB_RAD),
            velocity_rad_s: r.fixed(4, VELOCITY_LSB_RAD_S),
            pilot_angle_rad: r.fixed(6, ANGLE_LSB_RAD),
            flags: StatusFlags::from_bits(r.nibble()),
        }),
        MessageKind::Diagnostic(joint) => Message::Diagnostic(Diagnostic {
            joint,
            current_a: r.fixed(2, CURRENT_LSB_A),
            proximal_incl_rad: r.fixed(4, ANGLE_LSB_RAD),
            distal_incl_rad: r.fixed(6, ANGLE_LSB_RAD),
        }),
        MessageKind::GaitEvent(foot) => Message::GaitEvent(GaitEvent {
            foot,
            kind: r.code("kind", GaitEventKind::from_code)?,
            count: r.u16_at(2),
        }),
        MessageKind::Heartbeat(node) => Message::Heartbeat(Heartbeat {
            node,
            state: r.code("state", NodeState::from_code)?,
            uptime_ms: r.u32_at(2),
        }),
    })
}

#[cfg(test)]
mod tests;
