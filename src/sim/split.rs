//! The simulated node side of one bus per group of joints: one simulated machine (the plant,
//! its nodes and shoes: [`super::bus::SimBus`]) split into [`NodePort`]s, one per bus, so
//! that `ccp sim-nodes --bus left=…,right=…` serves the exoskeleton behind two adapters.
//!
//! Every frame a port is sent goes to the machine. The machine's frames are routed by their
//! node-protocol id ([`crate::can::protocol::MessageKind`]): a joint's state, diagnostic and
//! heartbeat to the port that carries the joint, a shoe's gait events and heartbeat to the
//! port of the first joint of that foot, anything else to the first port. Whichever port reads
//! first pulls every frame that is due from the machine and queues the other ports' frames
//! for them, so that the order in which the ports are read does not matter. A port is a
//! [`Bus`] on its own: a drive emulator ([`super::drives::DriveEmulator::with_joints`]) or the
//! bridge to a field bus can stand in front of it. Single-threaded (`Rc<RefCell<…>>`: the ports
//! of one machine live in one loop); nothing allocates after [`split`].

use crate::can::protocol::{Foot, MessageKind, Node, MAX_JOINTS};
use crate::can::{Bus, BusError, Frame, FrameQueue};
use crate::runtime::World;
use crate::sim::bus::Truth;
use crate::sim::pilot::CycleSpec;
use std::cell::RefCell;
use std::rc::Rc;

/// Frames each port can hold between two reads.
pub const PORT_CAPACITY: usize = 256;

struct Shared<B: Bus> {
    nodes: B,
    queues: Vec<FrameQueue>,
    joint_port: [u8; MAX_JOINTS as usize],
    foot_port: [u8; 2],
    rx: [Frame; 64],
}

impl<B: Bus> Shared<B> {
    fn port_of(&self, f: &Frame) -> usize {
        let joint =
            |j: crate::can::protocol::Joint| usize::from(self.joint_port[usize::from(j.index())]);
        let foot = |ft: Foot| usize::from(self.foot_port[usize::from(ft.index())]);
        match MessageKind::from_id(f.can_id()) {
            Some(MessageKind::State(j) | MessageKind::Diagnostic(j) | MessageKind::Command(j)) => {
                joint(j)
            }
            Some(MessageKind::Heartbeat(Node::Joint(j))) => joint(j),
            Some(MessageKind::GaitEvent(ft) | MessageKind::Heartbeat(Node::Shoe(ft))) => foot(ft),
            _ => 0,
        }
    }

    /// Pulls every frame due at `now_ns` from the machine into the ports' queues.
    fn pull(&mut self, now_ns: u64) -> Result<(), BusError> {
        loop {
            let n = self.nodes.receive(now_ns, &mut self.rx)?;
            for i in 0..n {
                let f = self.rx[i];
                let k = self.port_of(&f);
                // A full queue counts the loss itself (`FrameQueue::overflows`).
                let _ = self.queues[k].push(now_ns, f);
            }
            if n < self.rx.len() {
                return Ok(());
            }
        }
    }
}

/// One bus's share of a simulated machine (see the module doc).
pub struct NodePort<B: Bus> {
    shared: Rc<RefCell<Shared<B>>>,
    k: usize,
    /// The machine's protocol cycles (a copy: they cannot be lent out of the `RefCell`).
    cycles: Rc<[CycleSpec]>,
}

/// Splits `nodes` into one port per group (`groups`: each group's joint indices; `feet`: the
/// foot of each joint of the platform).
pub fn split<B: Bus>(nodes: B, groups: &[Vec<usize>], feet: &[Foot]) -> Vec<NodePort<B>> {
    let mut joint_port = [0u8; MAX_JOINTS as usize];
    let mut foot_port = [u8::MAX; 2];
    for (k, g) in groups.iter().enumerate() {
        for &j in g {
            if let Some(slot) = joint_port.get_mut(j) {
                *slot = k as u8;
            }
            if let Some(ft) = feet.get(j) {
                let slot = &mut foot_port[usize::from(ft.index())];
                if *slot == u8::MAX {
                    *slot = k as u8;
                }
            }
        }
    }
    for slot in &mut foot_port {
        if *slot == u8::MAX {
            *slot = 0;
        }
    }
    let queues = groups
        .iter()
        .map(|_| FrameQueue::new(PORT_CAPACITY).expect("a non-zero capacity"))
        .collect();
    let shared = Rc::new(RefCell::new(Shared {
        nodes,
        queues,
        joint_port,
        foot_port,
        rx: [Frame::default(); 64],
    }));
    (0..groups.len())
        .map(|k| NodePort {
            shared: Rc::clone(&shared),
            k,
            cycles: Rc::from(Vec::new()),
        })
        .collect()
}

/// [`split`] of a simulated world: each port also answers for the machine's ground truth and
/// protocol (`runtime::World`), so that a run over the ports logs and summarises as over the
/// machine itself.
pub fn split_world<B: World>(nodes: B, groups: &[Vec<usize>], feet: &[Foot]) -> Vec<NodePort<B>> {
    let cycles: Rc<[CycleSpec]> = Rc::from(nodes.cycle_specs().to_vec());
    let mut ports = split(nodes, groups, feet);
    for p in &mut ports {
        p.cycles = Rc::clone(&cycles);
    }
    ports
}

impl<B: World> World for NodePort<B> {
    fn ground_truth(&self) -> Option<Truth> {
        self.shared.borrow().nodes.ground_truth()
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        &self.cycles
    }
    fn link(&self) -> Option<String> {
        match self.k {
            0 => self.shared.borrow().nodes.link(),
            _ => None,
        }
    }
    fn is_field(&self) -> bool {
        self.shared.borrow().nodes.is_field()
    }
}

impl<B: Bus> NodePort<B> {
    /// Reads the machine behind every port.
    pub fn with_nodes<T>(&self, f: impl FnOnce(&B) -> T) -> T {
        f(&self.shared.borrow().nodes)
    }

    /// The port's index (its group's, in order).
    pub fn index(&self) -> usize {
        self.k
    }

    /// Frames this port's queue had no room for.
    pub fn overflows(&self) -> u64 {
        self.shared.borrow().queues[self.k].overflows()
    }
}

impl<B: Bus> Bus for NodePort<B> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        let mut s = self.shared.borrow_mut();
        s.pull(now_ns)?;
        let q = &mut s.queues[self.k];
        let mut n = 0;
        while n < out.len() {
            match q.pop_ready(now_ns) {
                Some(f) => out[n] = f,
                None => break,
            }
            n += 1;
        }
        Ok(n)
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        self.shared.borrow_mut().nodes.send(now_ns, frame)
    }
}

/// A port behind `sim-nodes`' bridge: the machine steps when a port is first read at a new
/// time (a drive emulator in front of a port stages its commands first).
impl<B: Bus> crate::runtime::bridge::Side for NodePort<B> {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::LoopbackBus;

    #[test]
    fn each_port_gets_its_joints_and_feet_whichever_reads_first() {
        let nodes = LoopbackBus::new(64, 0).unwrap();
        let feet = [Foot::Left, Foot::Left, Foot::Right, Foot::Right];
        let mut ports = split(nodes, &[vec![0, 1], vec![2, 3]], &feet);
        // What the machine sends: states of joints 0 and 3, the right shoe's gait event, the
        // left shoe's heartbeat (the loopback hands back what it was sent).
        for id in [0x180, 0x183, 0x281, 0x720] {
            ports[0].send(0, &Frame::new(id, &[0; 8]).unwrap()).unwrap();
        }
        let mut out = [Frame::default(); 8];
        let n = ports[1].receive(0, &mut out).unwrap();
        let ids: Vec<u16> = out[..n].iter().map(Frame::can_id).collect();
        assert_eq!(ids, [0x183, 0x281]);
        let n = ports[0].receive(0, &mut out).unwrap();
        let ids: Vec<u16> = out[..n].iter().map(Frame::can_id).collect();
        assert_eq!(ids, [0x180, 0x720]);
        assert_eq!(ports[0].receive(0, &mut out).unwrap(), 0);
    }
}
