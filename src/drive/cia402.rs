//! CANopen drives (CiA 301 communication, CiA 402 drive profile) in cyclic synchronous torque
//! (CST, mode of operation 10): the frames, the start-up configuration as data, the
//! controlword / statusword state machine, and the scaling to SI.
//!
//! A tick of a CST drive: the host sends the RPDO (controlword, target torque) and then SYNC;
//! at SYNC the drive applies the torque and answers with its TPDOs (statusword and position;
//! velocity and actual torque). Torques are in per mille of the motor's rated torque (0x6076),
//! positions in encoder increments, at the motor side of the gear.
//!
//! | COB id | direction | what |
//! |---|---|---|
//! | 0x000 | host → all | NMT command (`[command, node]`) |
//! | 0x080 | host → all | SYNC (no data) |
//! | 0x080 + node | drive → host | EMCY (error code, error register, 5 vendor bytes) |
//! | 0x180 + node | drive → host | TPDO1: statusword 0x6041 (u16), position actual 0x6064 (i32) |
//! | 0x280 + node | drive → host | TPDO2: velocity actual 0x606C (i32), torque actual 0x6077 (i16) |
//! | 0x200 + node | host → drive | RPDO1: controlword 0x6040 (u16), target torque 0x6071 (i16) |
//! | 0x580 + node | drive → host | SDO response |
//! | 0x600 + node | host → drive | SDO request |
//! | 0x700 + node | either | heartbeat (NMT state) |
//!
//! All multi-byte values are little-endian. Nothing here allocates per frame; the start-up
//! sequence ([`startup_sequence`]) is built once at construction.
//!
//! # References
//! - CiA 301 v4.2, *CANopen application layer and communication profile* (NMT, SYNC, EMCY,
//!   SDO, PDO, heartbeat, SDO abort codes).
//! - CiA 402-2 v4.1 / IEC 61800-7-201, *drive profile* (0x6040/0x6041 state machine, 0x6060,
//!   0x6071, 0x6076, 0x6077, 0x6007, 0x60C2).
//! - The 0x1016 layout (node id in bits 16–23, time in ms in bits 0–15; the consumer time must
//!   exceed the producer's period; a timeout raises EMCY 0x8130) as drive vendors' manuals
//!   document it (Lenze, ifm). Which reaction codes of 0x6007 a given drive supports (maxon
//!   EPOS4 and others) is to be checked in its firmware specification: not read here.

use thiserror::Error;

use crate::can::load::Traffic;
use crate::can::{Frame, MAX_DLC};

/// COB id of NMT commands.
pub const NMT_ID: u16 = 0x000;
/// COB id of SYNC.
pub const SYNC_ID: u16 = 0x080;
/// Mode of operation 0x6060 value for cyclic synchronous torque.
pub const MODE_CST: i8 = 10;

/// Errors of the CiA 402 codec.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Cia402Error {
    /// A node id outside 1..=127.
    #[error("CANopen node id {0} is outside 1..=127")]
    BadNodeId(u8),
    /// A frame on a known id with a length the protocol does not allow.
    #[error("{what} on id 0x{id:03X} has {len} bytes (expected {expected})")]
    Length {
        what: &'static str,
        id: u16,
        len: usize,
        expected: &'static str,
    },
    /// An SDO response whose command specifier is not one an expedited transfer answers with.
    #[error("SDO response on id 0x{id:03X} has command byte 0x{command:02X} (expected an expedited upload, download or abort response)")]
    SdoCommand { id: u16, command: u8 },
    /// An SDO payload of 0 or more than 4 bytes for an expedited download.
    #[error("an expedited SDO download carries 1 to 4 bytes, got {0}")]
    SdoSize(usize),
    /// A scaling parameter that is not a positive finite number.
    #[error("CiA 402 scaling: {field} = {value} (expected a positive finite number)")]
    BadScaling { field: &'static str, value: f64 },
    /// A torque command that is NaN or infinite.
    #[error("CiA 402 target torque {0} N·m is not a finite number")]
    NonFiniteTorque(f64),
    /// A start-up parameter outside what the objects can carry.
    #[error("CiA 402 start-up: {field} = {value} (expected {expected})")]
    BadStartup {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
}

/// A CANopen node id, 1..=127.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeId(u8);

impl NodeId {
    pub fn new(id: u8) -> Result<Self, Cia402Error> {
        if (1..=127).contains(&id) {
            Ok(Self(id))
        } else {
            Err(Cia402Error::BadNodeId(id))
        }
    }
    pub fn get(self) -> u8 {
        self.0
    }
    fn cob(self, base: u16) -> u16 {
        base + u16::from(self.0)
    }
    pub fn emcy_id(self) -> u16 {
        self.cob(0x080)
    }
    pub fn tpdo1_id(self) -> u16 {
        self.cob(0x180)
    }
    pub fn rpdo1_id(self) -> u16 {
        self.cob(0x200)
    }
    pub fn tpdo2_id(self) -> u16 {
        self.cob(0x280)
    }
    pub fn sdo_tx_id(self) -> u16 {
        self.cob(0x580)
    }
    pub fn sdo_rx_id(self) -> u16 {
        self.cob(0x600)
    }
    pub fn heartbeat_id(self) -> u16 {
        self.cob(0x700)
    }
}

fn frame(id: u16, data: &[u8]) -> Frame {
    let mut bytes = [0u8; MAX_DLC];
    bytes[..data.len()].copy_from_slice(data);
    Frame::from_protocol(id, data.len(), bytes)
}

fn length(what: &'static str, f: &Frame, expected: &'static str) -> Cia402Error {
    Cia402Error::Length {
        what,
        id: f.can_id(),
        len: f.len(),
        expected,
    }
}

// ---------------------------------------------------------------------------------------------
// NMT, SYNC, heartbeat

/// NMT commands (CiA 301 sec. 7.2.8.3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    Start = 0x01,
    Stop = 0x02,
    EnterPreOperational = 0x80,
    ResetNode = 0x81,
    ResetCommunication = 0x82,
}

/// An NMT command to `node`, or to every node with `None`.
pub fn nmt(command: NmtCommand, node: Option<NodeId>) -> Frame {
    frame(NMT_ID, &[command as u8, node.map_or(0, NodeId::get)])
}

/// The SYNC frame (no counter).
pub fn sync() -> Frame {
    frame(SYNC_ID, &[])
}

/// NMT states as a heartbeat reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    BootUp,
    Stopped,
    Operational,
    PreOperational,
    Unknown(u8),
}

impl NmtState {
    pub fn from_byte(b: u8) -> Self {
        match b & 0x7F {
            0x00 => Self::BootUp,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            x => Self::Unknown(x),
        }
    }
    pub fn byte(self) -> u8 {
        match self {
            Self::BootUp => 0x00,
            Self::Stopped => 0x04,
            Self::Operational => 0x05,
            Self::PreOperational => 0x7F,
            Self::Unknown(x) => x,
        }
    }
}

/// A heartbeat of `producer` (the host produces one for the drive's heartbeat consumer).
pub fn heartbeat(producer: NodeId, state: NmtState) -> Frame {
    frame(producer.heartbeat_id(), &[state.byte()])
}

// ---------------------------------------------------------------------------------------------
// SDO (expedited transfers only: every object the start-up writes fits in 4 bytes)

/// An SDO request from the host (client) to the drive (server).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoRequest {
    /// Expedited download (write) of `len` (1–4) bytes of `data`.
    Download {
        index: u16,
        subindex: u8,
        data: [u8; 4],
        len: u8,
    },
    /// Upload (read) request.
    Upload { index: u16, subindex: u8 },
}

/// An SDO response from the drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoResponse {
    /// The download was done.
    DownloadDone { index: u16, subindex: u8 },
    /// Expedited upload: `len` bytes of `data` (4 when the drive did not give the size).
    Uploaded {
        index: u16,
        subindex: u8,
        data: [u8; 4],
        len: u8,
    },
    /// The transfer was aborted with `code`.
    Abort {
        index: u16,
        subindex: u8,
        code: AbortCode,
    },
}

impl SdoRequest {
    /// A write of `value`'s little-endian bytes (`u8`, `i8`, `u16`, `i16`, `u32`, `i32`).
    pub fn write(index: u16, subindex: u8, bytes: &[u8]) -> Result<Self, Cia402Error> {
        if bytes.is_empty() || bytes.len() > 4 {
            return Err(Cia402Error::SdoSize(bytes.len()));
        }
        let mut data = [0u8; 4];
        data[..bytes.len()].copy_from_slice(bytes);
        Ok(Self::Download {
            index,
            subindex,
            data,
            len: bytes.len() as u8,
        })
    }

    /// The request's object.
    pub fn object(&self) -> (u16, u8) {
        match *self {
            Self::Download {
                index, subindex, ..
            }
            | Self::Upload { index, subindex } => (index, subindex),
        }
    }

    /// The frame to `node` (COB id 0x600 + node).
    pub fn encode(&self, node: NodeId) -> Frame {
        let (index, subindex) = self.object();
        let [i0, i1] = index.to_le_bytes();
        let (command, data) = match *self {
            // ccs = 1, e = 1, s = 1, n = 4 − len
            Self::Download { data, len, .. } => (0x23 | ((4 - len) << 2), data),
            Self::Upload { .. } => (0x40, [0; 4]),
        };
        frame(
            node.sdo_rx_id(),
            &[
                command, i0, i1, subindex, data[0], data[1], data[2], data[3],
            ],
        )
    }

    /// Decodes a request (the simulated drive's side). `None` for a segmented or block
    /// transfer, which the drive answers with an abort.
    pub fn decode(f: &Frame) -> Result<Option<Self>, Cia402Error> {
        let b: [u8; 8] = f
            .bytes()
            .try_into()
            .map_err(|_| length("SDO request", f, "8"))?;
        let index = u16::from_le_bytes([b[1], b[2]]);
        let subindex = b[3];
        let data = [b[4], b[5], b[6], b[7]];
        Ok(match b[0] >> 5 {
            1 if b[0] & 0x02 != 0 => Some(Self::Download {
                index,
                subindex,
                data,
                len: if b[0] & 0x01 != 0 {
                    4 - ((b[0] >> 2) & 0x03)
                } else {
                    4
                },
            }),
            2 => Some(Self::Upload { index, subindex }),
            _ => None,
        })
    }
}

impl SdoResponse {
    /// Decodes a response (COB id 0x580 + node).
    pub fn decode(f: &Frame) -> Result<Self, Cia402Error> {
        let b: [u8; 8] = f
            .bytes()
            .try_into()
            .map_err(|_| length("SDO response", f, "8"))?;
        let index = u16::from_le_bytes([b[1], b[2]]);
        let subindex = b[3];
        let data = [b[4], b[5], b[6], b[7]];
        match b[0] {
            0x60 => Ok(Self::DownloadDone { index, subindex }),
            c if c >> 5 == 2 && c & 0x02 != 0 => Ok(Self::Uploaded {
                index,
                subindex,
                data,
                len: if c & 0x01 != 0 {
                    4 - ((c >> 2) & 0x03)
                } else {
                    4
                },
            }),
            0x80 => Ok(Self::Abort {
                index,
                subindex,
                code: AbortCode::from_u32(u32::from_le_bytes(data)),
            }),
            command => Err(Cia402Error::SdoCommand {
                id: f.can_id(),
                command,
            }),
        }
    }

    /// Encodes a response from `node` (the simulated drive's side).
    pub fn encode(&self, node: NodeId) -> Frame {
        let (command, index, subindex, data) = match *self {
            Self::DownloadDone { index, subindex } => (0x60, index, subindex, [0; 4]),
            Self::Uploaded {
                index,
                subindex,
                data,
                len,
            } => (0x43 | ((4 - len.clamp(1, 4)) << 2), index, subindex, data),
            Self::Abort {
                index,
                subindex,
                code,
            } => (0x80, index, subindex, code.to_u32().to_le_bytes()),
        };
        let [i0, i1] = index.to_le_bytes();
        frame(
            node.sdo_tx_id(),
            &[
                command, i0, i1, subindex, data[0], data[1], data[2], data[3],
            ],
        )
    }
}

/// SDO abort codes (CiA 301 table 22), the ones a drive answers a start-up with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AbortCode {
    Timeout,
    CommandSpecifier,
    UnsupportedAccess,
    WriteOnly,
    ReadOnly,
    NoObject,
    NotMappable,
    PdoLengthExceeded,
    ParameterIncompatible,
    DeviceIncompatible,
    HardwareError,
    LengthMismatch,
    NoSubindex,
    ValueRange,
    ValueTooHigh,
    ValueTooLow,
    General,
    StoreFailed,
    StoreLocalControl,
    StoreDeviceState,
    Other(u32),
}

const ABORT_CODES: [(AbortCode, u32, &str); 20] = [
    (AbortCode::Timeout, 0x0504_0000, "SDO protocol timed out"),
    (
        AbortCode::CommandSpecifier,
        0x0504_0001,
        "command specifier not valid or unknown",
    ),
    (
        AbortCode::UnsupportedAccess,
        0x0601_0000,
        "unsupported access to an object",
    ),
    (
        AbortCode::WriteOnly,
        0x0601_0001,
        "attempt to read a write-only object",
    ),
    (
        AbortCode::ReadOnly,
        0x0601_0002,
        "attempt to write a read-only object",
    ),
    (
        AbortCode::NoObject,
        0x0602_0000,
        "object does not exist in the object dictionary",
    ),
    (
        AbortCode::NotMappable,
        0x0604_0041,
        "object cannot be mapped to the PDO",
    ),
    (
        AbortCode::PdoLengthExceeded,
        0x0604_0042,
        "the mapped objects exceed the PDO length",
    ),
    (
        AbortCode::ParameterIncompatible,
        0x0604_0043,
        "general parameter incompatibility",
    ),
    (
        AbortCode::DeviceIncompatible,
        0x0604_0047,
        "general internal incompatibility in the device",
    ),
    (
        AbortCode::HardwareError,
        0x0606_0000,
        "access failed due to a hardware error",
    ),
    (
        AbortCode::LengthMismatch,
        0x0607_0010,
        "data type does not match, length of service parameter does not match",
    ),
    (
        AbortCode::NoSubindex,
        0x0609_0011,
        "sub-index does not exist",
    ),
    (
        AbortCode::ValueRange,
        0x0609_0030,
        "value range of parameter exceeded",
    ),
    (
        AbortCode::ValueTooHigh,
        0x0609_0031,
        "value of parameter written too high",
    ),
    (
        AbortCode::ValueTooLow,
        0x0609_0032,
        "value of parameter written too low",
    ),
    (AbortCode::General, 0x0800_0000, "general error"),
    (
        AbortCode::StoreFailed,
        0x0800_0020,
        "data cannot be transferred or stored to the application",
    ),
    (
        AbortCode::StoreLocalControl,
        0x0800_0021,
        "data cannot be transferred or stored because of local control",
    ),
    (
        AbortCode::StoreDeviceState,
        0x0800_0022,
        "data cannot be transferred or stored in the present device state",
    ),
];

impl AbortCode {
    pub fn from_u32(code: u32) -> Self {
        ABORT_CODES
            .iter()
            .find(|(_, c, _)| *c == code)
            .map_or(Self::Other(code), |(a, _, _)| *a)
    }
    pub fn to_u32(self) -> u32 {
        match self {
            Self::Other(c) => c,
            a => ABORT_CODES
                .iter()
                .find(|(k, _, _)| *k == a)
                .map_or(0, |(_, c, _)| *c),
        }
    }
    /// CiA 301's description of the code.
    pub fn describe(self) -> &'static str {
        ABORT_CODES
            .iter()
            .find(|(k, _, _)| *k == self)
            .map_or("unknown abort code", |(_, _, d)| d)
    }
}

impl std::fmt::Display for AbortCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:08X} ({})", self.to_u32(), self.describe())
    }
}

// ---------------------------------------------------------------------------------------------
// Start-up configuration

/// What the drive does when the host's heartbeat stops (0x6007, abort connection option code).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AbortConnection {
    /// 1: go to Fault.
    Fault = 1,
    /// 2: Disable voltage (the motor coasts).
    DisableVoltage = 2,
    /// 3: Quick stop (the drive brakes with its quick-stop deceleration).
    QuickStop = 3,
}

/// The drive settings `run` writes at start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartupConfig {
    /// The drive's node id.
    pub node: NodeId,
    /// The host's node id: the drive's heartbeat consumer watches it.
    pub host: NodeId,
    /// Control period = interpolation period 0x60C2, ms (1–255).
    pub period_ms: u8,
    /// Heartbeat consumer time 0x1016, ms: the drive reacts after this much silence.
    pub heartbeat_timeout_ms: u16,
    /// Reaction to a lost host heartbeat 0x6007.
    pub abort_connection: AbortConnection,
}

/// One step of the start-up: write an object or read one back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SdoStep {
    pub request: SdoRequest,
    /// Why the step is there (for messages: "… failed: {why}: {abort}").
    pub why: &'static str,
}

/// PDO mapping entry: index, subindex, bit length.
const fn map_entry(index: u16, subindex: u8, bits: u8) -> u32 {
    (index as u32) << 16 | (subindex as u32) << 8 | bits as u32
}

/// One mapped object: index, subindex, bit length.
pub type Mapped = (u16, u8, u8);

/// The objects the PDOs carry (index, subindex, bits), in order.
pub const RPDO1_MAP: [(u16, u8, u8); 2] = [(0x6040, 0, 16), (0x6071, 0, 16)];
pub const TPDO1_MAP: [(u16, u8, u8); 2] = [(0x6041, 0, 16), (0x6064, 0, 32)];
pub const TPDO2_MAP: [(u16, u8, u8); 2] = [(0x606C, 0, 32), (0x6077, 0, 16)];

/// The start-up SDO sequence, in order: mode CST, interpolation period, the host heartbeat
/// consumer and the reaction to its loss, the PDO mappings (each disabled, transmission type
/// 1 = every SYNC, mapped, enabled again — CiA 301's order), and a read of the motor's rated
/// torque 0x6076 that the torque scaling needs. Built once, before the loop.
pub fn startup_sequence(cfg: &StartupConfig) -> Result<Vec<SdoStep>, Cia402Error> {
    if cfg.period_ms == 0 {
        return Err(Cia402Error::BadStartup {
            field: "period_ms",
            value: 0.0,
            expected: "1 to 255 ms",
        });
    }
    if cfg.heartbeat_timeout_ms == 0 {
        return Err(Cia402Error::BadStartup {
            field: "heartbeat_timeout_ms",
            value: 0.0,
            expected: "1 to 65535 ms (0 would switch the watchdog off)",
        });
    }
    let n = cfg.node;
    let mut s = Vec::with_capacity(32);
    let mut w = |index: u16, sub: u8, bytes: &[u8], why: &'static str| -> Result<(), Cia402Error> {
        s.push(SdoStep {
            request: SdoRequest::write(index, sub, bytes)?,
            why,
        });
        Ok(())
    };
    w(
        0x6060,
        0,
        &MODE_CST.to_le_bytes(),
        "mode of operation: cyclic synchronous torque",
    )?;
    w(0x60C2, 1, &[cfg.period_ms], "interpolation period value")?;
    w(
        0x60C2,
        2,
        &(-3i8).to_le_bytes(),
        "interpolation period index (10^-3 s)",
    )?;
    let hb = u32::from(cfg.host.get()) << 16 | u32::from(cfg.heartbeat_timeout_ms);
    w(0x1016, 1, &hb.to_le_bytes(), "heartbeat consumer: the host")?;
    w(
        0x6007,
        0,
        &(cfg.abort_connection as i16).to_le_bytes(),
        "abort connection option: reaction to a silent host",
    )?;
    let pdos: [(u16, u16, u16, &[Mapped]); 3] = [
        (0x1400, 0x1600, n.rpdo1_id(), &RPDO1_MAP),
        (0x1800, 0x1A00, n.tpdo1_id(), &TPDO1_MAP),
        (0x1801, 0x1A01, n.tpdo2_id(), &TPDO2_MAP),
    ];
    for (com, map, cob, entries) in pdos {
        let cob = u32::from(cob);
        w(
            com,
            1,
            &(cob | 0x8000_0000).to_le_bytes(),
            "PDO disabled while mapped",
        )?;
        w(com, 2, &[1], "PDO transmission type: every SYNC")?;
        w(map, 0, &[0], "PDO mapping cleared")?;
        for (k, &(index, sub, bits)) in entries.iter().enumerate() {
            let e = map_entry(index, sub, bits);
            w(map, k as u8 + 1, &e.to_le_bytes(), "PDO mapping entry")?;
        }
        w(map, 0, &[entries.len() as u8], "PDO mapping count")?;
        w(com, 1, &cob.to_le_bytes(), "PDO enabled")?;
    }
    s.push(SdoStep {
        request: SdoRequest::Upload {
            index: 0x6076,
            subindex: 0,
        },
        why: "motor rated torque (the unit of target torque)",
    });
    Ok(s)
}

// ---------------------------------------------------------------------------------------------
// The drive state machine

/// CiA 402 states, decoded from the statusword (0x6041 bits 0–3, 5, 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
    /// A bit pattern the profile does not define.
    Unknown,
}

impl State {
    /// The state a statusword reports (CiA 402-2 table 30).
    pub fn from_statusword(sw: u16) -> Self {
        match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => Self::NotReadyToSwitchOn,
            (0x40, _) => Self::SwitchOnDisabled,
            (0x08, _) => Self::Fault,
            (0x0F, _) => Self::FaultReactionActive,
            (_, 0x21) => Self::ReadyToSwitchOn,
            (_, 0x23) => Self::SwitchedOn,
            (_, 0x27) => Self::OperationEnabled,
            (_, 0x07) => Self::QuickStopActive,
            _ => Self::Unknown,
        }
    }
}

/// Statusword bit 7: warning.
pub const SW_WARNING: u16 = 1 << 7;
/// Statusword bit 4: voltage enabled.
pub const SW_VOLTAGE_ENABLED: u16 = 1 << 4;

/// Controlword commands (CiA 402-2 table 28).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Controlword {
    Shutdown = 0x0006,
    SwitchOn = 0x0007,
    EnableOperation = 0x000F,
    DisableVoltage = 0x0000,
    QuickStop = 0x0002,
    /// Bit 7; the drive resets its fault on the rising edge.
    FaultReset = 0x0080,
}

/// What the host wants the drive to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// Operation enabled: torque follows the target torque.
    Enabled,
    /// Quick stop: the drive brakes to standstill and holds quick stop active.
    QuickStop,
    /// Voltage disabled: the motor coasts.
    Disabled,
}

/// The host's side of the state machine: each tick, the statusword in, the controlword out.
/// Pure and allocation-free. A fault is never reset on its own: the caller asks for one reset
/// with [`Enabler::request_fault_reset`] (the runtime decides whether a fault may be cleared).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Enabler {
    target: Target,
    reset_requested: bool,
    /// The previous controlword had bit 7 low (a reset needs a rising edge).
    last_was_low: bool,
}

impl Enabler {
    pub fn new(target: Target) -> Self {
        Self {
            target,
            reset_requested: false,
            last_was_low: true,
        }
    }

    pub fn target(&self) -> Target {
        self.target
    }

    pub fn set_target(&mut self, target: Target) {
        self.target = target;
    }

    /// Asks for one fault reset: the next ticks in Fault send 0x00 then 0x80 (a rising edge).
    pub fn request_fault_reset(&mut self) {
        self.reset_requested = true;
    }

    /// The controlword for this tick, given the drive's statusword.
    pub fn step(&mut self, statusword: u16) -> Controlword {
        let state = State::from_statusword(statusword);
        let cw = self.command(state);
        self.last_was_low = cw != Controlword::FaultReset;
        cw
    }

    fn command(&mut self, state: State) -> Controlword {
        use Controlword as C;
        if state == State::Fault {
            if self.reset_requested && self.last_was_low {
                self.reset_requested = false;
                return C::FaultReset;
            }
            return C::DisableVoltage;
        }
        match (self.target, state) {
            (Target::Disabled, _) => C::DisableVoltage,
            (Target::QuickStop, State::OperationEnabled | State::QuickStopActive) => C::QuickStop,
            (Target::QuickStop, _) => C::DisableVoltage,
            (Target::Enabled, State::SwitchOnDisabled) => C::Shutdown,
            (Target::Enabled, State::ReadyToSwitchOn) => C::SwitchOn,
            (Target::Enabled, State::SwitchedOn | State::OperationEnabled) => C::EnableOperation,
            // A quick stop is left only through switch on disabled (transition 12), never
            // straight back to operation (16): after a quick stop the host starts over.
            (Target::Enabled, State::QuickStopActive) => C::DisableVoltage,
            (Target::Enabled, _) => C::DisableVoltage,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// PDOs, EMCY

/// RPDO1: controlword and target torque (per mille of the rated torque).
pub fn rpdo1(node: NodeId, controlword: Controlword, target_torque_pm: i16) -> Frame {
    let [c0, c1] = (controlword as u16).to_le_bytes();
    let [t0, t1] = target_torque_pm.to_le_bytes();
    frame(node.rpdo1_id(), &[c0, c1, t0, t1])
}

/// RPDO1 decoded (the simulated drive's side): controlword, target torque ‰.
pub fn decode_rpdo1(f: &Frame) -> Result<(u16, i16), Cia402Error> {
    let b = f.bytes();
    if b.len() != 4 {
        return Err(length("RPDO1", f, "4"));
    }
    Ok((
        u16::from_le_bytes([b[0], b[1]]),
        i16::from_le_bytes([b[2], b[3]]),
    ))
}

/// TPDO1: statusword and position actual (increments).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tpdo1 {
    pub statusword: u16,
    pub position_inc: i32,
}

/// TPDO2: velocity actual (drive velocity units) and torque actual (‰ of rated torque).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tpdo2 {
    pub velocity_raw: i32,
    pub torque_pm: i16,
}

impl Tpdo1 {
    pub fn decode(f: &Frame) -> Result<Self, Cia402Error> {
        let b = f.bytes();
        if b.len() != 6 {
            return Err(length("TPDO1", f, "6"));
        }
        Ok(Self {
            statusword: u16::from_le_bytes([b[0], b[1]]),
            position_inc: i32::from_le_bytes([b[2], b[3], b[4], b[5]]),
        })
    }
    pub fn encode(&self, node: NodeId) -> Frame {
        let [s0, s1] = self.statusword.to_le_bytes();
        let [p0, p1, p2, p3] = self.position_inc.to_le_bytes();
        frame(node.tpdo1_id(), &[s0, s1, p0, p1, p2, p3])
    }
}

impl Tpdo2 {
    pub fn decode(f: &Frame) -> Result<Self, Cia402Error> {
        let b = f.bytes();
        if b.len() != 6 {
            return Err(length("TPDO2", f, "6"));
        }
        Ok(Self {
            velocity_raw: i32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            torque_pm: i16::from_le_bytes([b[4], b[5]]),
        })
    }
    pub fn encode(&self, node: NodeId) -> Frame {
        let [v0, v1, v2, v3] = self.velocity_raw.to_le_bytes();
        let [t0, t1] = self.torque_pm.to_le_bytes();
        frame(node.tpdo2_id(), &[v0, v1, v2, v3, t0, t1])
    }
}

/// The class of an emergency error code (its high byte, CiA 301 table 21).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmcyClass {
    /// 0x0000: error reset or no error (the drive left its error state).
    NoError,
    Generic,
    Current,
    Voltage,
    Temperature,
    DeviceHardware,
    DeviceSoftware,
    AdditionalModules,
    /// 0x8xxx, e.g. 0x8130 life guard / heartbeat error, 0x8611 following error.
    Monitoring,
    External,
    AdditionalFunctions,
    DeviceSpecific,
    Other,
}

/// One EMCY message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emcy {
    pub code: u16,
    /// Error register 0x1001.
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

impl Emcy {
    /// Decodes an EMCY frame (COB id 0x080 + node, 8 bytes).
    pub fn decode(f: &Frame) -> Result<Self, Cia402Error> {
        let b: [u8; 8] = f.bytes().try_into().map_err(|_| length("EMCY", f, "8"))?;
        Ok(Self {
            code: u16::from_le_bytes([b[0], b[1]]),
            register: b[2],
            vendor: [b[3], b[4], b[5], b[6], b[7]],
        })
    }

    /// Encodes it (the simulated drive's side).
    pub fn encode(&self, node: NodeId) -> Frame {
        let [c0, c1] = self.code.to_le_bytes();
        let v = self.vendor;
        frame(
            node.emcy_id(),
            &[c0, c1, self.register, v[0], v[1], v[2], v[3], v[4]],
        )
    }

    /// The class of the code: the high byte for 0x00, 0x10, 0x50, 0x70, 0x90, 0xF0, 0xFF, the
    /// high nibble for 0x2…, 0x3…, 0x4…, 0x6…, 0x8… (their sub-classes share the class).
    pub fn class(&self) -> EmcyClass {
        match (self.code >> 12, self.code >> 8) {
            (_, 0x00) => EmcyClass::NoError,
            (_, 0x10) => EmcyClass::Generic,
            (0x2, _) => EmcyClass::Current,
            (0x3, _) => EmcyClass::Voltage,
            (0x4, _) => EmcyClass::Temperature,
            (_, 0x50) => EmcyClass::DeviceHardware,
            (0x6, _) => EmcyClass::DeviceSoftware,
            (_, 0x70) => EmcyClass::AdditionalModules,
            (0x8, _) => EmcyClass::Monitoring,
            (_, 0x90) => EmcyClass::External,
            (_, 0xF0) => EmcyClass::AdditionalFunctions,
            (_, 0xFF) => EmcyClass::DeviceSpecific,
            _ => EmcyClass::Other,
        }
    }

    /// True for an EMCY that reports an error (every code but 0x0000).
    pub fn is_error(&self) -> bool {
        self.code != 0
    }
}

/// The frames `joints` CST drives and their host put on one bus at `tick_hz`: one SYNC, and per
/// joint the RPDO (4 bytes) and both TPDOs (6 bytes each) every tick, plus the host's heartbeat
/// (1 byte) at `host_heartbeat_hz` (for [`crate::can::load::bus_load`]).
pub fn traffic(joints: usize, tick_hz: f64, host_heartbeat_hz: f64) -> [Traffic; 5] {
    let per_s = joints as f64 * tick_hz;
    let t = |name, dlc, frames_per_s| Traffic {
        name,
        dlc,
        frames_per_s,
    };
    [
        t("SYNC", 0, tick_hz),
        t("RPDO1 controlword, target torque", 4, per_s),
        t("TPDO1 statusword, position", 6, per_s),
        t("TPDO2 velocity, torque", 6, per_s),
        t("host heartbeat", 1, host_heartbeat_hz),
    ]
}

// ---------------------------------------------------------------------------------------------
// Scaling to SI

/// The unit of velocity actual 0x606C.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VelocityUnit {
    /// Motor revolutions per minute.
    Rpm,
    /// Encoder increments per second.
    IncrementsPerSecond,
}

/// Motor-side drive units to joint-side SI: encoder increments, gear ratio, rated torque.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scaling {
    increments_per_rev: f64,
    gear_ratio: f64,
    rated_torque_nm: f64,
    velocity: VelocityUnit,
}

impl Scaling {
    /// `increments_per_rev` of the motor encoder (quadrature counts), `gear_ratio` motor
    /// turns per joint turn, `rated_torque_nm` the motor's rated torque (0x6076 is in mN·m:
    /// divide by 1000), `velocity` the unit of 0x606C.
    pub fn new(
        increments_per_rev: f64,
        gear_ratio: f64,
        rated_torque_nm: f64,
        velocity: VelocityUnit,
    ) -> Result<Self, Cia402Error> {
        for (field, value) in [
            ("increments_per_rev", increments_per_rev),
            ("gear_ratio", gear_ratio),
            ("rated_torque_nm", rated_torque_nm),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(Cia402Error::BadScaling { field, value });
            }
        }
        Ok(Self {
            increments_per_rev,
            gear_ratio,
            rated_torque_nm,
            velocity,
        })
    }

    /// Joint angle, rad.
    pub fn position_rad(&self, increments: i32) -> f64 {
        f64::from(increments) / self.increments_per_rev / self.gear_ratio * std::f64::consts::TAU
    }

    /// Joint velocity, rad/s.
    pub fn velocity_rad_s(&self, raw: i32) -> f64 {
        let motor_rev_s = match self.velocity {
            VelocityUnit::Rpm => f64::from(raw) / 60.0,
            VelocityUnit::IncrementsPerSecond => f64::from(raw) / self.increments_per_rev,
        };
        motor_rev_s / self.gear_ratio * std::f64::consts::TAU
    }

    /// Joint torque, N·m, from a torque in ‰ of the motor's rated torque (losses in the gear
    /// are not modelled).
    pub fn torque_nm(&self, per_mille: i16) -> f64 {
        f64::from(per_mille) / 1000.0 * self.rated_torque_nm * self.gear_ratio
    }

    /// Target torque ‰ for a joint torque, rounded and saturated to ±`limit_pm` (the drive's
    /// max torque 0x6072 in ‰, or i16::MAX). NaN and infinities are refused.
    pub fn target_torque_pm(&self, joint_nm: f64, limit_pm: i16) -> Result<i16, Cia402Error> {
        if !joint_nm.is_finite() {
            return Err(Cia402Error::NonFiniteTorque(joint_nm));
        }
        let pm = (joint_nm / self.gear_ratio / self.rated_torque_nm * 1000.0).round();
        let lim = f64::from(limit_pm.unsigned_abs().min(i16::MAX as u16));
        Ok(pm.clamp(-lim, lim) as i16)
    }

    /// Joint position as increments (the simulated drive's side), rounded and saturated.
    pub fn increments(&self, joint_rad: f64) -> i32 {
        let inc = joint_rad / std::f64::consts::TAU * self.gear_ratio * self.increments_per_rev;
        inc.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(n: u8) -> NodeId {
        NodeId::new(n).unwrap()
    }

    #[test]
    fn ids_nmt_sync_heartbeat() {
        let n = node(3);
        assert_eq!(
            [
                n.emcy_id(),
                n.tpdo1_id(),
                n.rpdo1_id(),
                n.tpdo2_id(),
                n.sdo_tx_id(),
                n.sdo_rx_id(),
                n.heartbeat_id()
            ],
            [0x083, 0x183, 0x203, 0x283, 0x583, 0x603, 0x703]
        );
        let f = nmt(NmtCommand::Start, Some(n));
        assert_eq!((f.can_id(), f.bytes()), (0, &[0x01, 0x03][..]));
        assert_eq!(nmt(NmtCommand::ResetNode, None).bytes(), &[0x81, 0]);
        assert_eq!((sync().can_id(), sync().len()), (0x080, 0));
        let hb = heartbeat(node(0x7F), NmtState::Operational);
        assert_eq!((hb.can_id(), hb.bytes()), (0x77F, &[5][..]));
        assert_eq!(NmtState::from_byte(0x85), NmtState::Operational); // toggle bit ignored
        assert!(NodeId::new(0).is_err() && NodeId::new(128).is_err());
    }

    #[test]
    fn sdo_expedited_frames_by_hand() {
        // Write 0x6060:00 = 10 (one byte): 2F 60 60 00 0A 00 00 00.
        let f = SdoRequest::write(0x6060, 0, &[10]).unwrap().encode(node(1));
        assert_eq!(f.can_id(), 0x601);
        assert_eq!(f.bytes(), &[0x2F, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0]);
        // Write 0x1016:01 = 0x007F0064 (4 bytes): 23 16 10 01 64 00 7F 00.
        let f = SdoRequest::write(0x1016, 1, &0x007F_0064u32.to_le_bytes())
            .unwrap()
            .encode(node(1));
        assert_eq!(f.bytes(), &[0x23, 0x16, 0x10, 0x01, 0x64, 0x00, 0x7F, 0x00]);
        // Two bytes: 2B.
        let f = SdoRequest::write(0x6007, 0, &3i16.to_le_bytes())
            .unwrap()
            .encode(node(1));
        assert_eq!(f.bytes()[0], 0x2B);
        assert_eq!(
            SdoRequest::decode(&f).unwrap(),
            Some(SdoRequest::write(0x6007, 0, &[3, 0]).unwrap())
        );
        assert!(SdoRequest::write(0x6007, 0, &[]).is_err());
        // Upload request 40 76 60 00.
        let up = SdoRequest::Upload {
            index: 0x6076,
            subindex: 0,
        }
        .encode(node(1));
        assert_eq!(up.bytes(), &[0x40, 0x76, 0x60, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn sdo_responses_and_aborts() {
        let ok = Frame::new(0x581, &[0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            SdoResponse::decode(&ok).unwrap(),
            SdoResponse::DownloadDone {
                index: 0x6060,
                subindex: 0
            }
        );
        // Upload of 4 bytes, size indicated: 43; rated torque 1234 mN·m.
        let up = Frame::new(0x581, &[0x43, 0x76, 0x60, 0x00, 0xD2, 0x04, 0, 0]).unwrap();
        let SdoResponse::Uploaded { data, len, .. } = SdoResponse::decode(&up).unwrap() else {
            panic!()
        };
        assert_eq!((u32::from_le_bytes(data), len), (1234, 4));
        let two = Frame::new(0x581, &[0x4B, 0x41, 0x60, 0x00, 0x37, 0x02, 0, 0]).unwrap();
        assert!(matches!(
            SdoResponse::decode(&two).unwrap(),
            SdoResponse::Uploaded { len: 2, .. }
        ));
        let abort = Frame::new(0x581, &[0x80, 0x60, 0x60, 0x00, 0x00, 0x00, 0x02, 0x06]).unwrap();
        let r = SdoResponse::decode(&abort).unwrap();
        assert_eq!(
            r,
            SdoResponse::Abort {
                index: 0x6060,
                subindex: 0,
                code: AbortCode::NoObject
            }
        );
        assert_eq!(SdoResponse::decode(&r.encode(node(1))).unwrap(), r);
        assert_eq!(
            AbortCode::from_u32(0x1234_5678),
            AbortCode::Other(0x1234_5678)
        );
        assert!(AbortCode::ValueTooHigh.to_string().contains("0x06090031"));
        let bad = Frame::new(0x581, &[0x20, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(matches!(
            SdoResponse::decode(&bad),
            Err(Cia402Error::SdoCommand { command: 0x20, .. })
        ));
        let short = Frame::new(0x581, &[0x60]).unwrap();
        assert!(matches!(
            SdoResponse::decode(&short),
            Err(Cia402Error::Length { len: 1, .. })
        ));
    }

    #[test]
    fn startup_sequence_writes_the_issue_objects_in_order() {
        let cfg = StartupConfig {
            node: node(2),
            host: node(0x7F),
            period_ms: 1,
            heartbeat_timeout_ms: 3,
            abort_connection: AbortConnection::QuickStop,
        };
        let seq = startup_sequence(&cfg).unwrap();
        let objects: Vec<(u16, u8)> = seq.iter().map(|s| s.request.object()).collect();
        assert_eq!(
            &objects[..5],
            &[
                (0x6060, 0),
                (0x60C2, 1),
                (0x60C2, 2),
                (0x1016, 1),
                (0x6007, 0)
            ]
        );
        assert_eq!(
            seq.last().unwrap().request,
            SdoRequest::Upload {
                index: 0x6076,
                subindex: 0
            }
        );
        let value = |i: u16, s: u8| -> Vec<u32> {
            seq.iter()
                .filter_map(|st| match st.request {
                    SdoRequest::Download {
                        index,
                        subindex,
                        data,
                        ..
                    } if (index, subindex) == (i, s) => Some(u32::from_le_bytes(data)),
                    _ => None,
                })
                .collect()
        };
        assert_eq!(value(0x1016, 1), [0x007F_0003]);
        assert_eq!(value(0x6007, 0), [3]);
        assert_eq!(value(0x60C2, 2), [0xFD]);
        assert_eq!(value(0x1400, 1), [0x8000_0202, 0x202]);
        assert_eq!(value(0x1600, 1), [0x6040_0010]);
        assert_eq!(value(0x1A00, 2), [0x6064_0020]);
        assert_eq!(value(0x1A01, 0), [0, 2]);
        let mut bad = cfg;
        bad.heartbeat_timeout_ms = 0;
        assert!(startup_sequence(&bad).is_err());
    }

    #[test]
    fn statusword_states() {
        for (sw, state) in [
            (0x0000, State::NotReadyToSwitchOn),
            (0x0250, State::SwitchOnDisabled),
            (0x0231, State::ReadyToSwitchOn),
            (0x0233, State::SwitchedOn),
            (0x0237, State::OperationEnabled),
            (0x1637, State::OperationEnabled), // target reached, internal limit: other bits
            (0x0217, State::QuickStopActive),
            (0x021F, State::FaultReactionActive),
            (0x0218, State::Fault),
        ] {
            assert_eq!(State::from_statusword(sw), state, "0x{sw:04X}");
        }
    }

    /// The drive as CiA 402 describes it, reduced to the transitions the host drives: enough
    /// to check that the enabler walks it to operation enabled, quick stops and resets faults.
    fn drive_step(state: State, cw: u16) -> State {
        use State as S;
        match (state, cw) {
            (S::Fault, 0x80) => S::SwitchOnDisabled,
            (S::Fault, _) => S::Fault,
            (_, c) if c & 0x02 == 0 => S::SwitchOnDisabled, // disable voltage
            (S::OperationEnabled, c) if c & 0x07 == 0x02 => S::QuickStopActive,
            (S::QuickStopActive, c) if c & 0x04 == 0 => S::QuickStopActive,
            (S::SwitchOnDisabled, 0x06) => S::ReadyToSwitchOn,
            (S::ReadyToSwitchOn, 0x07) => S::SwitchedOn,
            (S::SwitchedOn, 0x0F) => S::OperationEnabled,
            (s, _) => s,
        }
    }

    fn sw(state: State) -> u16 {
        match state {
            State::NotReadyToSwitchOn => 0x00,
            State::SwitchOnDisabled => 0x40,
            State::ReadyToSwitchOn => 0x21,
            State::SwitchedOn => 0x23,
            State::OperationEnabled => 0x27,
            State::QuickStopActive => 0x07,
            State::FaultReactionActive => 0x0F,
            State::Fault => 0x08,
            State::Unknown => 0xFF,
        }
    }

    #[test]
    fn enabler_walks_to_operation_enabled_in_three_commands() {
        let mut e = Enabler::new(Target::Enabled);
        let mut s = State::SwitchOnDisabled;
        let mut sent = Vec::new();
        for _ in 0..5 {
            let cw = e.step(sw(s));
            sent.push(cw);
            s = drive_step(s, cw as u16);
        }
        assert_eq!(s, State::OperationEnabled);
        use Controlword as C;
        assert_eq!(
            sent,
            [
                C::Shutdown,
                C::SwitchOn,
                C::EnableOperation,
                C::EnableOperation,
                C::EnableOperation
            ]
        );
    }

    #[test]
    fn enabler_quick_stops_and_stays_stopped() {
        let mut e = Enabler::new(Target::QuickStop);
        assert_eq!(e.step(sw(State::OperationEnabled)), Controlword::QuickStop);
        assert_eq!(e.step(sw(State::QuickStopActive)), Controlword::QuickStop);
        // Asked to enable again after a quick stop, it goes through switch on disabled.
        e.set_target(Target::Enabled);
        assert_eq!(
            e.step(sw(State::QuickStopActive)),
            Controlword::DisableVoltage
        );
        assert_eq!(e.step(sw(State::SwitchOnDisabled)), Controlword::Shutdown);
    }

    #[test]
    fn enabler_resets_a_fault_only_when_asked_with_a_rising_edge() {
        let mut e = Enabler::new(Target::Enabled);
        for _ in 0..3 {
            assert_eq!(e.step(sw(State::Fault)), Controlword::DisableVoltage);
        }
        e.request_fault_reset();
        assert_eq!(e.step(sw(State::Fault)), Controlword::FaultReset);
        // One reset per request: still faulted, it does not keep toggling.
        assert_eq!(e.step(sw(State::Fault)), Controlword::DisableVoltage);
        assert_eq!(e.step(sw(State::Fault)), Controlword::DisableVoltage);
        // A request right after a reset waits one tick low for the edge.
        e.request_fault_reset();
        assert_eq!(e.step(sw(State::Fault)), Controlword::FaultReset);
        e.request_fault_reset();
        assert_eq!(e.step(sw(State::Fault)), Controlword::DisableVoltage);
        assert_eq!(e.step(sw(State::Fault)), Controlword::FaultReset);
        assert_eq!(e.step(sw(State::SwitchOnDisabled)), Controlword::Shutdown);
    }

    #[test]
    fn pdos_by_hand() {
        let n = node(1);
        let f = rpdo1(n, Controlword::EnableOperation, -250);
        assert_eq!(
            (f.can_id(), f.bytes()),
            (0x201, &[0x0F, 0x00, 0x06, 0xFF][..])
        );
        assert_eq!(decode_rpdo1(&f).unwrap(), (0x0F, -250));
        let t1 = Tpdo1::decode(&Frame::new(0x181, &[0x37, 0x02, 0x00, 0x10, 0x00, 0x00]).unwrap())
            .unwrap();
        assert_eq!(
            t1,
            Tpdo1 {
                statusword: 0x0237,
                position_inc: 4096
            }
        );
        assert_eq!(Tpdo1::decode(&t1.encode(n)).unwrap(), t1);
        let t2 = Tpdo2 {
            velocity_raw: -1500,
            torque_pm: 321,
        };
        assert_eq!(Tpdo2::decode(&t2.encode(n)).unwrap(), t2);
        assert!(Tpdo2::decode(&Frame::new(0x281, &[0; 4]).unwrap()).is_err());
    }

    #[test]
    fn emcy_decoding() {
        let f = Frame::new(0x081, &[0x10, 0x42, 0x09, 1, 2, 3, 4, 5]).unwrap();
        let e = Emcy::decode(&f).unwrap();
        assert_eq!(
            (e.code, e.register, e.vendor),
            (0x4210, 0x09, [1, 2, 3, 4, 5])
        );
        assert_eq!(e.class(), EmcyClass::Temperature);
        assert_eq!(Emcy::decode(&e.encode(node(1))).unwrap(), e);
        let hb = Emcy {
            code: 0x8130,
            register: 0x11,
            vendor: [0; 5],
        };
        assert_eq!(hb.class(), EmcyClass::Monitoring);
        assert!(!Emcy {
            code: 0,
            register: 0,
            vendor: [0; 5]
        }
        .is_error());
        assert!(Emcy::decode(&Frame::new(0x081, &[0; 3]).unwrap()).is_err());
    }

    /// Worst-case frame bits (`can::load`): SYNC 55, RPDO 95, TPDO 115, heartbeat 65. With a
    /// host heartbeat every tick: four joints at 1 kHz need 142 % of a 1 Mbit/s bus, one leg
    /// 77 %, one leg at 500 Hz 38.5 %.
    #[test]
    fn bus_load_of_four_joints_and_of_one_leg() {
        use crate::can::load::bus_load;
        let load = |j, hz| bus_load(&traffic(j, hz, hz), 1e6).unwrap();
        assert!(
            (load(4, 1000.0) - 1.42).abs() < 1e-12,
            "{}",
            load(4, 1000.0)
        );
        assert!(
            (load(2, 1000.0) - 0.77).abs() < 1e-12,
            "{}",
            load(2, 1000.0)
        );
        assert!((load(2, 500.0) - 0.385).abs() < 1e-12, "{}", load(2, 500.0));
        // With the host's heartbeat every `HOST_HEARTBEAT_NS` (20 ms), as `run` sends it and
        // its load check counts it (schemas/drives.md's table): 65 bits at 50 Hz.
        let hb = 1e9 / crate::drive::host::HOST_HEARTBEAT_NS as f64;
        let run = |j, hz| bus_load(&traffic(j, hz, hb), 1e6).unwrap();
        for (j, hz, want) in [
            (4, 1000.0, 1.35825),
            (2, 1000.0, 0.70825),
            (2, 500.0, 0.35575),
            (4, 500.0, 0.68075),
        ] {
            assert!(
                (run(j, hz) - want).abs() < 1e-12,
                "{j} at {hz}: {}",
                run(j, hz)
            );
        }
    }

    #[test]
    fn scaling_worked_example() {
        // 4096 increments per motor turn, 50:1 gear, 0.2 N·m rated, rpm.
        let s = Scaling::new(4096.0, 50.0, 0.2, VelocityUnit::Rpm).unwrap();
        // One motor turn is 1/50 of a joint turn.
        assert!((s.position_rad(4096) - std::f64::consts::TAU / 50.0).abs() < 1e-12);
        // 3000 rpm = 50 rev/s at the motor = 1 rev/s at the joint.
        assert!((s.velocity_rad_s(3000) - std::f64::consts::TAU).abs() < 1e-12);
        // 5 N·m at the joint = 0.1 N·m at the motor = 500 ‰.
        assert_eq!(s.target_torque_pm(5.0, i16::MAX).unwrap(), 500);
        assert_eq!(s.target_torque_pm(-50.0, 1500).unwrap(), -1500);
        assert!((s.torque_nm(500) - 5.0).abs() < 1e-12);
        assert!(s.target_torque_pm(f64::NAN, 1000).is_err());
        assert_eq!(s.increments(std::f64::consts::TAU / 50.0), 4096);
        let inc = Scaling::new(4096.0, 50.0, 0.2, VelocityUnit::IncrementsPerSecond).unwrap();
        assert!((inc.velocity_rad_s(4096 * 50) - std::f64::consts::TAU).abs() < 1e-12);
        assert!(Scaling::new(0.0, 50.0, 0.2, VelocityUnit::Rpm).is_err());
        assert!(Scaling::new(4096.0, f64::NAN, 0.2, VelocityUnit::Rpm).is_err());
    }
}
