//! The realtime records: what the control tick hands to the session writer.
//!
//! Every record is a plain `Copy` value with no heap data (joint names are indices into the
//! session's joint list, the pilot truth and CAN payload are fixed arrays), so the tick can push
//! one into the lock-free queue without allocating. Their JSON form and the channel each goes to
//! are documented in `schemas/session.md`; the conversion lives in `session::json`.

use serde::{Deserialize, Serialize};

/// The most joints a session can have: HUALEX has four active joints (both hips and knees).
pub const MAX_JOINTS: usize = 4;

/// The largest classic CAN payload, bytes.
pub const CAN_MAX_DLC: u8 = 8;

/// The largest 11-bit (standard) CAN identifier.
pub const CAN_MAX_STANDARD_ID: u32 = 0x7FF;

/// The largest 29-bit (extended) CAN identifier.
pub const CAN_MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// One joint at one control tick (`/joint/<joint>/state`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState {
    /// Time of the control tick, ns (also the MCAP log time).
    pub t_ns: u64,
    /// Control tick number, contiguous.
    pub seq: u64,
    /// Index into the session's joint names.
    pub joint: u8,
    /// Gait cycle number.
    pub cycle: u32,
    /// Canonical phase x of eq (5).
    pub phase: f64,
    /// Exoskeleton angle θ_e (encoder), rad.
    pub theta_e_rad: f64,
    /// Exoskeleton velocity, rad/s.
    pub dtheta_e_rad_s: f64,
    /// Pilot angle θ_h measured by the inclinometers, rad.
    pub theta_h_meas_rad: f64,
    /// Pilot velocity as measured, rad/s.
    pub dtheta_h_meas_rad_s: f64,
    /// Primitive output y, rad.
    pub y_rad: f64,
    /// Primitive velocity, rad/s.
    pub dy_rad_s: f64,
    /// Coupling term I of eq (6), N·m.
    pub coupling: f64,
    /// Commanded torque, N·m.
    pub torque_cmd_nm: f64,
    /// Physical strap torque, N·m; `None` where it is not measured (in the field).
    pub torque_interaction_nm: Option<f64>,
    /// Immediate cost r_t of eq (11).
    pub cost: f64,
}

/// Which foot a gait event belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Foot {
    /// `"left"`.
    Left,
    /// `"right"`.
    Right,
}

/// What happened at a gait event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaitEventKind {
    /// `"heel_strike"`: the foot touches the ground; a cycle starts.
    HeelStrike,
    /// `"toe_off"`: the foot leaves the ground.
    ToeOff,
}

/// A heel strike or toe off (`/gait/event`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GaitEvent {
    /// Time of the event, ns.
    pub t_ns: u64,
    /// Which foot.
    pub foot: Foot,
    /// What happened.
    pub kind: GaitEventKind,
    /// Gait cycle number.
    pub cycle: u32,
}

/// The simulated pilot's true joint angles and velocities (`/pilot/truth`, simulation only).
///
/// Entry `i < count` gives joint `joint[i]`; the entries past `count` are ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PilotTruth {
    /// Simulation time, ns.
    pub t_ns: u64,
    /// How many entries are used.
    pub count: u8,
    /// Joint index of each entry.
    pub joint: [u8; MAX_JOINTS],
    /// True pilot angle θ_h, rad.
    pub theta_h_rad: [f64; MAX_JOINTS],
    /// True pilot velocity, rad/s.
    pub dtheta_h_rad_s: [f64; MAX_JOINTS],
}

impl PilotTruth {
    /// No entries yet, at time `t_ns`.
    pub const fn new(t_ns: u64) -> Self {
        Self {
            t_ns,
            count: 0,
            joint: [0; MAX_JOINTS],
            theta_h_rad: [0.0; MAX_JOINTS],
            dtheta_h_rad_s: [0.0; MAX_JOINTS],
        }
    }

    /// Adds one joint's truth; false (and nothing changed) when all entries are used.
    pub fn push(&mut self, joint: u8, theta_h_rad: f64, dtheta_h_rad_s: f64) -> bool {
        let i = usize::from(self.count);
        if i >= MAX_JOINTS {
            return false;
        }
        self.joint[i] = joint;
        self.theta_h_rad[i] = theta_h_rad;
        self.dtheta_h_rad_s[i] = dtheta_h_rad_s;
        self.count += 1;
        true
    }

    /// The used entries as (joint index, angle rad, velocity rad/s).
    pub fn entries(&self) -> impl Iterator<Item = (u8, f64, f64)> + '_ {
        let n = usize::from(self.count).min(MAX_JOINTS);
        (0..n).map(|i| (self.joint[i], self.theta_h_rad[i], self.dtheta_h_rad_s[i]))
    }

    /// The entries are at most [`MAX_JOINTS`], name joints below `n_joints`, each at most once.
    pub fn is_valid_for(&self, n_joints: usize) -> bool {
        if usize::from(self.count) > MAX_JOINTS {
            return false;
        }
        let mut seen = [false; MAX_JOINTS];
        self.entries().all(|(j, _, _)| {
            let j = usize::from(j);
            j < n_joints && !std::mem::replace(&mut seen[j], true)
        })
    }
}

/// Whether a CAN frame came in or went out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CanDir {
    /// `"rx"`: received by the controller.
    Rx,
    /// `"tx"`: sent by the controller.
    Tx,
}

/// One classic CAN frame (`/can/frames`, or `/can/<group>/frames` with one bus per group of
/// joints; only with `--log-can`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// Time the frame was received or queued, ns.
    pub t_ns: u64,
    /// In or out.
    pub dir: CanDir,
    /// Identifier: 11 bits unless `extended`, then 29.
    pub id: u32,
    /// A 29-bit identifier.
    pub extended: bool,
    /// Payload length, 0–8 bytes.
    pub dlc: u8,
    /// Payload; bytes past `dlc` are not recorded.
    pub data: [u8; 8],
    /// The bus, by its index in [`Header::can_buses`](super::Header::can_buses) (a session of
    /// one bus per group of joints: its channel `/can/<group>/frames` says which); 0 with one
    /// bus. Not in the message: the channel carries it.
    pub bus: u8,
}

impl CanFrame {
    /// The payload bytes actually carried (`dlc` of them, at most 8).
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.dlc.min(CAN_MAX_DLC))]
    }

    /// The identifier fits its width and the length is at most 8.
    pub fn is_valid(&self) -> bool {
        let max_id = if self.extended {
            CAN_MAX_EXTENDED_ID
        } else {
            CAN_MAX_STANDARD_ID
        };
        self.id <= max_id && self.dlc <= CAN_MAX_DLC
    }
}

/// Anything the control tick records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    /// `/joint/<joint>/state`.
    JointState(JointState),
    /// `/gait/event`.
    GaitEvent(GaitEvent),
    /// `/pilot/truth`.
    PilotTruth(PilotTruth),
    /// `/can/frames`.
    CanFrame(CanFrame),
}

/// The kind of a [`Record`], for counters and filters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RecordKind {
    /// [`Record::JointState`].
    JointState,
    /// [`Record::GaitEvent`].
    GaitEvent,
    /// [`Record::PilotTruth`].
    PilotTruth,
    /// [`Record::CanFrame`].
    CanFrame,
}

impl RecordKind {
    /// Every kind, in [`RecordKind::index`] order.
    pub const ALL: [RecordKind; 4] = [
        RecordKind::JointState,
        RecordKind::GaitEvent,
        RecordKind::PilotTruth,
        RecordKind::CanFrame,
    ];

    /// Position in [`RecordKind::ALL`], for per-kind arrays.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Snake-case name, as in `schemas/session/<name>.json`.
    pub const fn name(self) -> &'static str {
        match self {
            RecordKind::JointState => "joint_state",
            RecordKind::GaitEvent => "gait_event",
            RecordKind::PilotTruth => "pilot_truth",
            RecordKind::CanFrame => "can_frame",
        }
    }
}

impl Record {
    /// Log time, ns.
    pub const fn t_ns(&self) -> u64 {
        match self {
            Record::JointState(r) => r.t_ns,
            Record::GaitEvent(r) => r.t_ns,
            Record::PilotTruth(r) => r.t_ns,
            Record::CanFrame(r) => r.t_ns,
        }
    }

    /// Which kind of record this is.
    pub const fn kind(&self) -> RecordKind {
        match self {
            Record::JointState(_) => RecordKind::JointState,
            Record::GaitEvent(_) => RecordKind::GaitEvent,
            Record::PilotTruth(_) => RecordKind::PilotTruth,
            Record::CanFrame(_) => RecordKind::CanFrame,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_small_enough_to_copy_every_tick() {
        // Why a bound: the queue holds them by value; a record that grew (say, a Vec slipped in)
        // would fail to be Copy, and one that grew a lot would bloat the queue.
        assert!(
            std::mem::size_of::<Record>() <= 160,
            "{}",
            std::mem::size_of::<Record>()
        );
    }

    #[test]
    fn pilot_truth_holds_at_most_four_entries() {
        let mut t = PilotTruth::new(5);
        for j in 0..4 {
            assert!(t.push(j, f64::from(j), -f64::from(j)));
        }
        assert!(!t.push(0, 0.0, 0.0));
        assert_eq!(t.entries().count(), 4);
        assert!(t.is_valid_for(4));
        assert!(!t.is_valid_for(3));
    }

    #[test]
    fn pilot_truth_refuses_a_joint_twice() {
        let mut t = PilotTruth::new(0);
        t.push(1, 0.0, 0.0);
        t.push(1, 0.0, 0.0);
        assert!(!t.is_valid_for(4));
    }

    #[test]
    fn can_frame_validity_follows_the_identifier_width() {
        let mut f = CanFrame {
            t_ns: 0,
            dir: CanDir::Rx,
            id: 0x800,
            extended: false,
            dlc: 8,
            data: [0; 8],
            bus: 0,
        };
        assert!(!f.is_valid());
        f.extended = true;
        assert!(f.is_valid());
        f.dlc = 9;
        assert!(!f.is_valid());
        assert_eq!(f.payload().len(), 8);
    }
}
