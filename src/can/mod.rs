//! CAN frames, the [`Bus`] trait, AUTOSAR E2E profile 1 protection and the node protocol.
//!
//! HUALEX (paper Sec. III-B1, Fig. 7) is a distributed system: a main controller in the
//! backpack and one node controller next to each active joint (hips and knees), which collect
//! the joint's sensors and execute the main controller's commands over a controller area
//! network; the smart shoes report gait events. This module is the wire between them:
//!
//! | module | what |
//! |---|---|
//! | this file | [`Frame`] (classic CAN 2.0A data frame), the [`Bus`] trait and [`BusError`] |
//! | [`queue`] | [`FrameQueue`], a fixed-capacity ring of timestamped frames, and [`LoopbackBus`] |
//! | [`e2e`] | CRC-8/SAE-J1850 and AUTOSAR E2E profile 1 protect / check, [`E2eChecker`] |
//! | [`protocol`] | the typed messages, their encoders and the total decoder |
//! | [`load`] | worst-case frame length with bit stuffing and the bus load of a message set |
//! | [`spec`] | bus specs: `sim:knee`, `sim:hualex`, `slcan:<device>[@bitrate]`, `socketcan:<iface>`, `left=…,right=…` |
//! | [`slcan`] | the serial-line CAN (Lawicel) codec, and [`SlcanBus`](slcan::SlcanBus) over a serial port (I/O, never blocks) |
//! | [`socketcan`] | [`SocketCanBus`](socketcan::SocketCanBus) over a Linux CAN socket (I/O, never blocks), frame conversion, id filter |
//! | [`field`] | [`FieldBus`](field::FieldBus): the field bus a spec names, opened |
//! | [`split`] | [`SplitBus`](split::SplitBus): one bus per group of joints, presented as one |
//!
//! The wire format is documented for people in `schemas/can.md` and for tools (cantools,
//! SavvyCAN, …) in `schemas/ccp_node.dbc`; the integration tests check both against our codec.
//!
//! Nothing here blocks, allocates after construction, or does I/O: a field bus (SocketCAN,
//! SLCAN) is another implementation of [`Bus`], written where I/O is allowed.

pub mod e2e;
pub mod field;
pub mod load;
pub mod protocol;
pub mod queue;
pub mod slcan;
pub mod socketcan;
pub mod spec;
pub mod split;
pub mod status;

pub use e2e::{AliveCounter, E2eChecker, E2eCounts, E2eStatus};
pub use protocol::{decode, DecodeError, EncodeError, Encoded, Message};
pub use queue::{FrameQueue, LoopbackBus, QueueError};

use embedded_can::{Id, StandardId};
use thiserror::Error;

/// Largest payload of a classic CAN frame, bytes.
pub const MAX_DLC: usize = 8;

/// One classic CAN 2.0A data frame: an 11-bit identifier and 0–8 data bytes.
///
/// Plain `Copy` data so that queues and buses move frames without allocating. Bytes past
/// the DLC are always zero, so two frames with the same id and payload compare equal.
/// Extended (29-bit) identifiers and remote frames are not part of the node protocol and
/// cannot be represented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    id: StandardId,
    dlc: u8,
    data: [u8; MAX_DLC],
}

/// Why a [`Frame`] could not be built.
#[derive(Debug, Clone, Copy, Error, PartialEq, Eq)]
pub enum FrameError {
    /// The identifier does not fit in 11 bits.
    #[error("CAN id 0x{0:X} does not fit in 11 bits (largest standard id is 0x7FF)")]
    IdTooLarge(u32),
    /// More than eight data bytes.
    #[error("a classic CAN frame carries at most 8 data bytes, got {0}")]
    TooLong(usize),
}

impl Frame {
    /// A data frame with standard identifier `id` and payload `data` (at most 8 bytes).
    pub fn new(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        let id = StandardId::new(id).ok_or(FrameError::IdTooLarge(u32::from(id)))?;
        Self::with_id(id, data)
    }

    fn with_id(id: StandardId, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > MAX_DLC {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut bytes = [0u8; MAX_DLC];
        bytes[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            dlc: data.len() as u8,
            data: bytes,
        })
    }

    /// A frame of the node protocol, whose ids are below 0x780 by construction; the mask
    /// only keeps a wrong id from becoming a panic.
    pub(crate) fn from_protocol(id: u16, dlc: usize, data: [u8; MAX_DLC]) -> Self {
        debug_assert!(id <= 0x7FF && dlc <= MAX_DLC);
        let dlc = dlc.min(MAX_DLC);
        let mut bytes = [0u8; MAX_DLC];
        bytes[..dlc].copy_from_slice(&data[..dlc]);
        Self {
            id: StandardId::new(id & 0x7FF).unwrap_or(StandardId::MAX),
            dlc: dlc as u8,
            data: bytes,
        }
    }

    /// The 11-bit identifier as a number (lower is higher priority on the bus).
    pub fn can_id(&self) -> u16 {
        self.id.as_raw()
    }

    /// Number of data bytes, 0–8.
    pub fn len(&self) -> usize {
        usize::from(self.dlc)
    }

    /// True for a frame without data bytes.
    pub fn is_empty(&self) -> bool {
        self.dlc == 0
    }

    /// The data bytes (exactly [`Frame::len`] of them).
    pub fn bytes(&self) -> &[u8] {
        &self.data[..self.len()]
    }
}

impl Default for Frame {
    /// An empty frame with id 0: a filler for receive buffers such as `[Frame::default(); 16]`.
    fn default() -> Self {
        Self {
            id: StandardId::ZERO,
            dlc: 0,
            data: [0; MAX_DLC],
        }
    }
}

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        match id.into() {
            Id::Standard(id) => Self::with_id(id, data).ok(),
            Id::Extended(_) => None,
        }
    }

    /// Remote frames are not used by the node protocol: always `None`.
    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        Id::Standard(self.id)
    }

    fn dlc(&self) -> usize {
        self.len()
    }

    fn data(&self) -> &[u8] {
        self.bytes()
    }
}

/// What went wrong on a bus.
#[derive(Debug, Clone, Error, PartialEq, Eq)]
pub enum BusError {
    /// The transmit queue is full; the frame was not queued (the caller counts the loss).
    #[error("the CAN transmit queue is full")]
    TxFull,
    /// The interface reported an error (field buses: SocketCAN, SLCAN).
    #[error("CAN interface error: {0}")]
    Io(String),
    /// The bus was closed and will not carry frames any more.
    #[error("the CAN bus is closed")]
    Closed,
    /// The CAN controller is bus-off (it left the bus after too many transmit errors).
    #[error("the CAN controller is bus-off")]
    BusOff,
}

/// A CAN bus as the controller sees it, whatever is behind it (simulation, SocketCAN, SLCAN).
///
/// Time is injected (`now_ns`) so that a simulated bus is deterministic and a field bus can
/// ignore it; both methods are called from the control step, so implementations must neither
/// block nor allocate.
pub trait Bus {
    /// Frames that have arrived by `now_ns`, written into `out` (at most out.len()); returns how
    /// many. Never blocks, never allocates.
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError>;
    /// Queues one frame for transmission at `now_ns`. Never blocks, never allocates.
    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError>;
    /// The tracking reference behind the torque command the controller sends next, at the
    /// same `now_ns`, for joint `joint` (protocol order). Only a drive layer whose drive
    /// closes its own PD (`drive::host`, AK `mode: "drive-pd"`) uses it; every other bus
    /// ignores it (the default). Never blocks, never allocates.
    fn reference(&mut self, now_ns: u64, joint: usize, reference: &DriveReference) {
        let _ = (now_ns, joint, reference);
    }
    /// The device's side of a field bus (`sim-nodes` playing an adapter): tells the host that
    /// the CAN controller is bus-off, as the adapter would (SLCAN: a state line and the status
    /// flags it answers `F` with). Every other bus ignores it (the default). Never blocks,
    /// never allocates.
    fn report_bus_off(&mut self, now_ns: u64) {
        let _ = now_ns;
    }
    /// The device's side of one of several buses to one simulated machine (`sim::split`: one
    /// bus per leg, in `sim-nodes` or in one process): hands the machine what this side has
    /// for it at `now_ns` (a simulated drive's torque for its node) before any bus is read at
    /// `now_ns`, so that the machine steps with every bus's commands and not with the first
    /// bus's only; the `receive` at the same `now_ns` that follows does not hand them again. A
    /// drive layer passes it to the bus behind it, a split bus to each of its buses
    /// (`runtime::world::SplitWorld` calls it before it prepares them, `runtime::bridge`
    /// before it reads them); every other bus ignores it (the default). Never blocks, never
    /// allocates.
    fn stage(&mut self, now_ns: u64) {
        let _ = now_ns;
    }
}

/// What the controller hands a drive layer beside a torque command, so that a drive that runs
/// its own PD can be given the reference instead of the whole torque
/// (`control::lowlevel::LowLevelParams::drive_pd`). Joint coordinates, SI.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveReference {
    /// The reference angle y, rad.
    pub angle_rad: f64,
    /// Its velocity ẏ, rad/s.
    pub velocity_rad_s: f64,
    /// The measured angle θ_e the command was computed from, rad.
    pub measured_angle_rad: f64,
    /// The measured velocity θ̇_e, rad/s.
    pub measured_velocity_rad_s: f64,
    /// The factor the command was scaled by (soft start × shutdown ramp, 0..=1): the drive's
    /// gains are scaled by it too.
    pub scale: f64,
    /// The joint's torque limit τ_max, N·m (the supervisor's bound on the torque the drive
    /// reports).
    pub torque_limit_nm: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::Frame as _;

    #[test]
    fn a_frame_keeps_id_and_payload_and_zeroes_the_rest() {
        let f = Frame::new(0x181, &[1, 2, 3]).unwrap();
        assert_eq!(f.can_id(), 0x181);
        assert_eq!(f.len(), 3);
        assert_eq!(f.bytes(), &[1, 2, 3]);
        assert_eq!(f, Frame::new(0x181, &[1, 2, 3]).unwrap());
        assert!(Frame::new(0x181, &[]).unwrap().is_empty());
    }

    #[test]
    fn a_frame_refuses_a_long_id_or_payload() {
        assert_eq!(Frame::new(0x800, &[]), Err(FrameError::IdTooLarge(0x800)));
        assert_eq!(Frame::new(0x7FF, &[0; 9]), Err(FrameError::TooLong(9)));
        assert!(Frame::new(0x7FF, &[0; 8]).is_ok());
    }

    #[test]
    fn embedded_can_view_matches() {
        let id = StandardId::new(0x2A0).unwrap();
        let f = <Frame as embedded_can::Frame>::new(id, &[9, 8]).unwrap();
        assert_eq!(f.id(), Id::Standard(id));
        assert_eq!(f.dlc(), 2);
        assert_eq!(f.data(), &[9, 8]);
        assert!(f.is_standard() && f.is_data_frame());
        let ext = embedded_can::ExtendedId::new(0x1234).unwrap();
        assert!(<Frame as embedded_can::Frame>::new(ext, &[]).is_none());
        assert!(Frame::new_remote(id, 0).is_none());
    }
}
