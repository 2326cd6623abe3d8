//! One bus per group of joints behind one [`Bus`]: [`SplitBus`] presents the joints of every
//! inner bus, in the platform's joint order, to the controller, which never learns that there
//! are several (`--bus left=slcan:…,right=slcan:…`, docs/field.md).
//!
//! The inner buses speak the node protocol towards the controller: a field bus of our nodes
//! ([`super::field::FieldBus`]), or a drive layer ([`crate::drive::DriveBus`] with its joint
//! map) over a field bus of commercial drives. Routing is by the node protocol's CAN ids
//! ([`super::protocol::MessageKind`]):
//!
//! - a `Command` of joint j goes to the bus that carries j;
//! - every other frame of the controller (its heartbeat, an e-stop) goes to every bus;
//! - each tick every bus is read, in group order, into the controller's receive buffer.
//!
//! A bus that fails to send or receive is counted per bus ([`SplitCounts`]); its joints then
//! fall silent, which the controller's watchdog (or the drive layer's bus-off and timeout
//! checks) turns into the safe state of the whole machine. Nothing here allocates after
//! [`SplitBus::new`].

use super::protocol::{MessageKind, MAX_JOINTS};
use super::{Bus, BusError, Frame};

/// Most buses of one run.
pub const MAX_BUSES: usize = 4;

/// Counts of one inner bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SplitCounts {
    /// Frames read from it.
    pub rx_frames: u64,
    /// Frames sent to it.
    pub tx_frames: u64,
    /// Receive errors.
    pub rx_errors: u64,
    /// Send errors.
    pub tx_errors: u64,
}

/// Why a [`SplitBus`] could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SplitError {
    /// No bus, or more than [`MAX_BUSES`].
    #[error("a split bus has 1 to {MAX_BUSES} buses, got {0}")]
    BusCount(usize),
    /// A joint on no bus or on two, or beyond the protocol's joints.
    #[error("joint {joint}: {problem} (each of the {joints} joints on exactly one bus)")]
    Joint {
        /// The joint index.
        joint: usize,
        /// What is wrong.
        problem: &'static str,
        /// The platform's joints.
        joints: usize,
    },
}

/// Several buses, each carrying some of the joints, as one node-protocol [`Bus`].
pub struct SplitBus<B: Bus> {
    buses: Vec<(String, B)>,
    /// The bus of each joint.
    joint_bus: [u8; MAX_JOINTS as usize],
    joints: usize,
    counts: [SplitCounts; MAX_BUSES],
}

impl<B: Bus> SplitBus<B> {
    /// `buses` (name, bus, the platform's joint indices it carries) for a platform of `joints`
    /// joints: every joint on exactly one bus.
    pub fn new(buses: Vec<(String, B, Vec<usize>)>, joints: usize) -> Result<Self, SplitError> {
        if buses.is_empty() || buses.len() > MAX_BUSES {
            return Err(SplitError::BusCount(buses.len()));
        }
        let mut owner = [None::<u8>; MAX_JOINTS as usize];
        let joint_err = |joint, problem| SplitError::Joint {
            joint,
            problem,
            joints,
        };
        for (b, (_, _, js)) in buses.iter().enumerate() {
            for &j in js {
                if j >= joints || j >= owner.len() {
                    return Err(joint_err(j, "beyond the platform's joints"));
                }
                if owner[j].is_some() {
                    return Err(joint_err(j, "on two buses"));
                }
                owner[j] = Some(b as u8);
            }
        }
        let mut joint_bus = [0u8; MAX_JOINTS as usize];
        for (j, o) in owner.iter().enumerate().take(joints) {
            joint_bus[j] = o.ok_or_else(|| joint_err(j, "on no bus"))?;
        }
        Ok(Self {
            buses: buses.into_iter().map(|(n, b, _)| (n, b)).collect(),
            joint_bus,
            joints,
            counts: [SplitCounts::default(); MAX_BUSES],
        })
    }

    /// The buses, with their names, in group order.
    pub fn buses(&self) -> impl Iterator<Item = (&str, &B)> {
        self.buses.iter().map(|(n, b)| (n.as_str(), b))
    }

    /// Mutable access to the buses, in group order.
    pub fn buses_mut(&mut self) -> impl Iterator<Item = &mut B> {
        self.buses.iter_mut().map(|(_, b)| b)
    }

    /// The counts of bus `k`.
    pub fn counts(&self, k: usize) -> SplitCounts {
        self.counts.get(k).copied().unwrap_or_default()
    }

    /// The bus that carries joint `j`.
    pub fn bus_of(&self, j: usize) -> Option<usize> {
        (j < self.joints).then(|| usize::from(self.joint_bus[j]))
    }

    fn send_to(&mut self, k: usize, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        let r = self.buses[k].1.send(now_ns, frame);
        match &r {
            Ok(()) => self.counts[k].tx_frames += 1,
            Err(_) => self.counts[k].tx_errors += 1,
        }
        r
    }
}

impl<B: Bus> Bus for SplitBus<B> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        let mut total = 0;
        let mut error = None;
        for k in 0..self.buses.len() {
            if total == out.len() {
                break;
            }
            match self.buses[k].1.receive(now_ns, &mut out[total..]) {
                Ok(n) => {
                    self.counts[k].rx_frames += n as u64;
                    total += n;
                }
                Err(e) => {
                    self.counts[k].rx_errors += 1;
                    error.get_or_insert(e);
                }
            }
        }
        match error {
            Some(e) if total == 0 => Err(e),
            _ => Ok(total),
        }
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        if let Some(MessageKind::Command(j)) = MessageKind::from_id(frame.can_id()) {
            if let Some(k) = self.bus_of(usize::from(j.index())) {
                return self.send_to(k, now_ns, frame);
            }
        }
        let mut first = Ok(());
        for k in 0..self.buses.len() {
            if let Err(e) = self.send_to(k, now_ns, frame) {
                if first.is_ok() {
                    first = Err(e);
                }
            }
        }
        first
    }

    /// To every bus, in group order.
    fn stage(&mut self, now_ns: u64) {
        for (_, b) in &mut self.buses {
            b.stage(now_ns);
        }
    }

    /// To the bus that carries `joint` (its drive layer uses it; a node bus ignores it).
    fn reference(&mut self, now_ns: u64, joint: usize, reference: &super::DriveReference) {
        if let Some(k) = self.bus_of(joint) {
            self.buses[k].1.reference(now_ns, joint, reference);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::protocol::{Command, Joint, Message, Mode};
    use crate::can::{AliveCounter, LoopbackBus};

    fn command(j: u8) -> Frame {
        Message::Command(Command {
            joint: Joint::new(j).unwrap(),
            mode: Mode::Torque,
            torque_nm: 1.0,
        })
        .encode(AliveCounter::new(1).unwrap())
        .unwrap()
        .frame
    }

    #[test]
    fn commands_go_to_their_joints_bus_and_the_rest_to_every_bus() {
        let bus = |_| LoopbackBus::new(16, 0).unwrap();
        let mut s = SplitBus::new(
            vec![
                ("left".into(), bus(0), vec![0, 1]),
                ("right".into(), bus(1), vec![2, 3]),
            ],
            4,
        )
        .unwrap();
        for j in 0..4 {
            s.send(0, &command(j)).unwrap();
        }
        let hb = Frame::new(0x701, &[0; 6]).unwrap();
        s.send(0, &hb).unwrap();
        assert_eq!((s.counts(0).tx_frames, s.counts(1).tx_frames), (3, 3));
        let mut out = [Frame::default(); 16];
        let n = s.receive(0, &mut out).unwrap();
        let ids: Vec<u16> = out[..n].iter().map(Frame::can_id).collect();
        // The loopback returns what was sent: bus left first, then right.
        assert_eq!(ids, [0x100, 0x101, 0x701, 0x102, 0x103, 0x701]);
        assert_eq!((s.counts(0).rx_frames, s.counts(1).rx_frames), (3, 3));
    }

    #[test]
    fn every_joint_on_exactly_one_bus() {
        let b = || LoopbackBus::new(4, 0).unwrap();
        let e = SplitBus::new(
            vec![
                ("l".into(), b(), vec![0, 1]),
                ("r".into(), b(), vec![1, 2, 3]),
            ],
            4,
        )
        .err()
        .unwrap();
        assert_eq!(
            e,
            SplitError::Joint {
                joint: 1,
                problem: "on two buses",
                joints: 4
            }
        );
        let e = SplitBus::new(vec![("l".into(), b(), vec![0, 1])], 4)
            .err()
            .unwrap();
        assert_eq!(
            e,
            SplitError::Joint {
                joint: 2,
                problem: "on no bus",
                joints: 4
            }
        );
        let e = SplitBus::<LoopbackBus>::new(vec![], 4).err().unwrap();
        assert_eq!(e, SplitError::BusCount(0));
    }
}
