//! The vocabulary of the node protocol: joints, feet, stations, and the small enumerations
//! and flags that frames carry, each with its code on the wire.
//!
//! Codes are written out here, one `code` / `from_code` pair per type, so that the numbers of
//! `schemas/ccp_node.dbc` (its `VAL_` tables) and `schemas/can.md` have one home in the code.

use super::MAX_JOINTS;

/// An active joint, 0 to [`MAX_JOINTS`] − 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Joint(u8);

impl Joint {
    /// The knee platform's only joint.
    pub const KNEE: Self = Self(0);
    /// Exoskeleton: left hip.
    pub const LEFT_HIP: Self = Self(0);
    /// Exoskeleton: left knee.
    pub const LEFT_KNEE: Self = Self(1);
    /// Exoskeleton: right hip.
    pub const RIGHT_HIP: Self = Self(2);
    /// Exoskeleton: right knee.
    pub const RIGHT_KNEE: Self = Self(3);

    /// Joint `index`, or `None` past the last joint.
    pub fn new(index: u8) -> Option<Self> {
        (index < MAX_JOINTS).then_some(Self(index))
    }

    /// Joint `index` for the parent's constant tables, which only name joints 0–3.
    pub(super) const fn of(index: u8) -> Self {
        Self(index)
    }

    /// The joint's index.
    pub fn index(self) -> u8 {
        self.0
    }
}

/// A smart shoe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Foot {
    /// Left shoe, index 0.
    Left,
    /// Right shoe, index 1.
    Right,
}

impl Foot {
    /// 0 for left, 1 for right.
    pub fn index(self) -> u8 {
        match self {
            Foot::Left => 0,
            Foot::Right => 1,
        }
    }

    /// The foot with `index`, if there is one.
    pub fn from_index(i: u8) -> Option<Self> {
        match i {
            0 => Some(Foot::Left),
            1 => Some(Foot::Right),
            _ => None,
        }
    }
}

/// A station on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    /// The main controller in the backpack.
    Main,
    /// The node controller of a joint.
    Joint(Joint),
    /// The plantar sensors of a shoe.
    Shoe(Foot),
}

impl Node {
    /// The node's code: main 0x01, joint node j 0x10 + j, shoe 0x20 + foot.
    pub fn code(self) -> u8 {
        match self {
            Node::Main => 0x01,
            Node::Joint(j) => 0x10 + j.index(),
            Node::Shoe(f) => 0x20 + f.index(),
        }
    }

    /// The node with `code`, if there is one.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0x01 => Some(Node::Main),
            0x10..=0x1F => Joint::new(code - 0x10).map(Node::Joint),
            0x20..=0x2F => Foot::from_index(code - 0x20).map(Node::Shoe),
            _ => None,
        }
    }
}

/// What a node does with its motor ([`Command`](super::Command)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Motor off (0).
    Disabled,
    /// Apply the commanded torque (1).
    Torque,
    /// Ignore the torque and brake the joint with the node's safe damping (2).
    SafeDamping,
}

impl Mode {
    /// The mode's code on the wire.
    pub fn code(self) -> u8 {
        match self {
            Mode::Disabled => 0,
            Mode::Torque => 1,
            Mode::SafeDamping => 2,
        }
    }

    /// The mode with `code`, if there is one.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Mode::Disabled),
            1 => Some(Mode::Torque),
            2 => Some(Mode::SafeDamping),
            _ => None,
        }
    }
}

/// Why an e-stop was raised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EStopReason {
    /// The pilot or an operator pressed the stop (1).
    Operator,
    /// A node detected a fault in its drive or sensors (2).
    NodeFault,
    /// A joint passed its mechanical safety limit (3).
    JointLimit,
    /// Frames of a stream stopped arriving (4).
    CommLoss,
    /// Frames of a stream kept failing the E2E check (5).
    E2eFailure,
    /// Any other code (kept, because an e-stop must act whatever its reason).
    Other(u8),
}

impl EStopReason {
    /// The reason's code on the wire.
    pub fn code(self) -> u8 {
        match self {
            EStopReason::Operator => 1,
            EStopReason::NodeFault => 2,
            EStopReason::JointLimit => 3,
            EStopReason::CommLoss => 4,
            EStopReason::E2eFailure => 5,
            EStopReason::Other(c) => c,
        }
    }

    /// The reason with `code` (unknown codes give [`EStopReason::Other`]).
    pub fn from_code(code: u8) -> Self {
        match code {
            1 => EStopReason::Operator,
            2 => EStopReason::NodeFault,
            3 => EStopReason::JointLimit,
            4 => EStopReason::CommLoss,
            5 => EStopReason::E2eFailure,
            c => EStopReason::Other(c),
        }
    }
}

/// The four status flags of a [`State`](super::State) frame (high nibble of byte 1).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct StatusFlags(u8);

impl StatusFlags {
    /// The node has a drive or sensor fault (bit 0 of the nibble).
    pub const FAULT: Self = Self(0b0001);
    /// The joint is at a software limit (bit 1).
    pub const LIMIT: Self = Self(0b0010);
    /// The node has latched an e-stop and holds safe damping until reset (bit 2).
    pub const ESTOP_LATCHED: Self = Self(0b0100);
    /// The encoder and inclinometers are calibrated (bit 3).
    pub const CALIBRATED: Self = Self(0b1000);

    /// Flags from the nibble `bits`; bits above the fourth are dropped.
    pub fn from_bits(bits: u8) -> Self {
        Self(bits & 0x0F)
    }

    /// The nibble.
    pub fn bits(self) -> u8 {
        self.0
    }

    /// True if every flag of `other` is set.
    pub fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// These flags and those of `other`.
    #[must_use]
    pub fn with(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

/// A plantar-sensor event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GaitEventKind {
    /// Initial contact: the gait cycle starts (0).
    HeelStrike,
    /// The foot leaves the ground: swing starts (1).
    ToeOff,
}

impl GaitEventKind {
    /// The kind's code on the wire.
    pub fn code(self) -> u8 {
        match self {
            GaitEventKind::HeelStrike => 0,
            GaitEventKind::ToeOff => 1,
        }
    }

    /// The kind with `code`, if there is one.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(GaitEventKind::HeelStrike),
            1 => Some(GaitEventKind::ToeOff),
            _ => None,
        }
    }
}

/// A node's life-cycle state ([`Heartbeat`](super::Heartbeat)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeState {
    /// Starting up, not yet accepting commands (0).
    Boot,
    /// Running normally (1).
    Operational,
    /// Faulted; the motor is off (2).
    Fault,
    /// In safe damping after an e-stop or a communication loss (3).
    Safe,
}

impl NodeState {
    /// The state's code on the wire.
    pub fn code(self) -> u8 {
        match self {
            NodeState::Boot => 0,
            NodeState::Operational => 1,
            NodeState::Fault => 2,
            NodeState::Safe => 3,
        }
    }

    /// The state with `code`, if there is one.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(NodeState::Boot),
            1 => Some(NodeState::Operational),
            2 => Some(NodeState::Fault),
            3 => Some(NodeState::Safe),
            _ => None,
        }
    }
}
