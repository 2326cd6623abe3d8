//! The controller: one tick reads the CAN frames that arrived, updates every joint's measured
//! state, lets the safety supervisor judge it, steps each joint's motion hierarchy and low-level
//! controller, and sends the command frames. It never knows whether a simulation or hardware is
//! behind its [`Bus`].
//!
//! Lifecycle (copper-rs style): [`Controller::new`] allocates everything; [`Controller::tick`]
//! is short and allocation-free (a counting-allocator test proves it; the DMP refit at a heel
//! strike is the documented exception, see `primitive`). Frames are E2E-checked: a bad CRC is
//! dropped and counted, a repeated alive counter is not fresh data (the watchdog keeps
//! counting), lost frames are counted; frames of identifiers the protocol does not expect are
//! counted and ignored, never acted on.

use super::lowlevel::LowLevelParams;
use super::primitive::{Measurement, Motion, Reference};
use super::safety::{JointView, SafeReason, SafeState, SafetyParams, Supervisor};
use crate::can::protocol::{self, Command, Foot, GaitEventKind, Joint, Message, Mode, StatusFlags};
use crate::can::DriveReference;
use crate::can::{AliveCounter, Bus, E2eChecker, E2eStatus, Frame};

/// Most joints a controller drives.
pub const MAX_JOINTS: usize = 4;
/// Frames read per tick at most (more wait for the next tick).
pub const RX_CAPACITY: usize = 64;

/// One joint as configured.
#[derive(Debug, Clone)]
pub struct JointSetup {
    /// Plant joint name (`knee`, `left_hip`, …).
    pub name: String,
    /// Its motion hierarchy.
    pub motion: Motion,
    /// Its low-level controller.
    pub low_level: LowLevelParams,
    /// Its limits.
    pub safety: SafetyParams,
    /// The leg whose heel strikes end its gait cycles.
    pub foot: Foot,
}

/// What happened to one joint in one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JointTick {
    /// Measurements used.
    pub meas: Measurement,
    /// Motion hierarchy output.
    pub out: Reference,
    /// Torque commanded, N·m (0 in the safe state).
    pub torque_nm: f64,
    /// The low level saturated.
    pub saturated: bool,
    /// Gait cycle of this joint's leg (0 before the first heel strike).
    pub cycle: u32,
    /// A heel strike ended a cycle in this tick.
    pub heel_strike: bool,
    /// Immediate cost r_t of eq (11), from the measurements.
    pub cost: f64,
}

impl TickReport {
    /// The session record of joint `i` in this tick; `interaction_nm` is the physical strap
    /// torque where it is known (simulation), `None` in the field.
    pub fn joint_state(&self, i: usize, interaction_nm: Option<f64>) -> crate::session::JointState {
        let j = &self.joints[i];
        crate::session::JointState {
            t_ns: self.t_ns,
            seq: self.seq,
            joint: i as u8,
            cycle: j.cycle,
            phase: j.out.phase,
            theta_e_rad: j.meas.theta_e,
            dtheta_e_rad_s: j.meas.dtheta_e,
            theta_h_meas_rad: j.meas.theta_h,
            dtheta_h_meas_rad_s: j.out.dtheta_h,
            y_rad: j.out.y,
            dy_rad_s: j.out.dy,
            coupling: j.out.coupling,
            torque_cmd_nm: j.torque_nm,
            torque_interaction_nm: interaction_nm,
            cost: j.cost,
        }
    }
}

/// What happened in one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TickReport {
    /// Tick time, ns.
    pub t_ns: u64,
    /// Tick number, from 0, contiguous.
    pub seq: u64,
    /// Per joint (the first `joints` entries are valid).
    pub joints: [JointTick; MAX_JOINTS],
    /// Number of joints.
    pub n: usize,
    /// Heel strikes seen this tick (left, right).
    pub heel_strikes: [bool; 2],
    /// The safe state is active.
    pub safe: bool,
}

/// Counts of everything unusual on the bus.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames received.
    pub rx_frames: u64,
    /// Frames the protocol does not define (ignored).
    pub unknown_frames: u64,
    /// Frames that failed decoding (wrong length, bad CRC, undefined value).
    pub bad_frames: u64,
    /// State frames with a repeated alive counter (not fresh).
    pub repeated: u64,
    /// State frames lost, by the alive counter.
    pub lost: u64,
    /// State frames whose alive counter jumped too far (a reordering, a long gap): the checker
    /// re-synchronises on them, each a link error.
    pub wrong_sequence: u64,
    /// Receive errors of the bus.
    pub rx_errors: u64,
    /// Command frames the bus refused.
    pub tx_errors: u64,
    /// Command values clamped by the encoder.
    pub saturated_signals: u64,
    /// DMP refits that failed (the old primitive is kept).
    pub refit_errors: u64,
}

struct Slot {
    setup: JointSetup,
    joint: Joint,
    meas: Measurement,
    last_state_ns: Option<u64>,
    fault: bool,
    checker: E2eChecker,
    counter: AliveCounter,
    cycle: u32,
    /// State frames in a row that failed the E2E check.
    link_errors: u32,
    /// A heartbeat from the joint's node has arrived.
    heartbeat: bool,
    /// The joint whose pilot angle an oscillator phase follows: the hip of the same leg, else
    /// this joint (`phase`).
    phase_from: usize,
}

/// The controller over a bus `B`.
pub struct Controller<B: Bus> {
    bus: B,
    slots: Vec<Slot>,
    rx: [Frame; RX_CAPACITY],
    supervisor: Supervisor,
    limits: [SafetyParams; MAX_JOINTS],
    seq: u64,
    stats: BusStats,
    torque_scale: f64,
    /// When every node was up (heartbeat and valid state): torque ramps in from then.
    armed_ns: Option<u64>,
}

/// Why a [`Controller`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// No joint, or more than [`MAX_JOINTS`].
    #[error("a controller drives 1 to {} joints, got {got}", MAX_JOINTS)]
    JointCount {
        /// How many joints were given.
        got: usize,
    },
    /// A joint's index has no protocol joint.
    #[error("joint index out of range")]
    JointIndex(usize),
    /// A joint's E2E checker could not be set up.
    #[error("{0}")]
    E2e(#[from] crate::can::e2e::E2eError),
    /// The alive counter could not be set up.
    #[error("alive counter")]
    AliveCounter,
}

impl<B: Bus> Controller<B> {
    /// A controller for `joints` (1 to 4, in protocol joint order) on `bus`.
    pub fn new(bus: B, joints: Vec<JointSetup>) -> Result<Self, ControllerError> {
        if joints.is_empty() || joints.len() > MAX_JOINTS {
            return Err(ControllerError::JointCount { got: joints.len() });
        }
        let mut limits = [SafetyParams::default(); MAX_JOINTS];
        let mut slots = Vec::with_capacity(joints.len());
        let hips: Vec<(usize, Foot)> = joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.name.contains("hip"))
            .map(|(i, j)| (i, j.foot))
            .collect();
        for (i, setup) in joints.into_iter().enumerate() {
            let phase_from = hips
                .iter()
                .find(|(_, f)| *f == setup.foot)
                .map_or(i, |(h, _)| *h);
            let joint = Joint::new(i as u8).ok_or(ControllerError::JointIndex(i))?;
            limits[i] = setup.safety;
            let id = protocol::MessageKind::State(joint).can_id();
            slots.push(Slot {
                setup,
                joint,
                meas: Measurement::default(),
                last_state_ns: None,
                fault: false,
                checker: E2eChecker::new(id, 3)?,
                counter: AliveCounter::new(0).ok_or(ControllerError::AliveCounter)?,
                cycle: 0,
                link_errors: 0,
                heartbeat: false,
                phase_from,
            });
        }
        Ok(Self {
            bus,
            slots,
            rx: [Frame::default(); RX_CAPACITY],
            supervisor: Supervisor::new(),
            limits,
            seq: 0,
            stats: BusStats::default(),
            torque_scale: 1.0,
            armed_ns: None,
        })
    }

    /// The bus (a simulation exposes its ground truth through it).
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// Mutable access to the bus.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// Bus statistics so far.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// The latched safe-state reason, if any, and when (ns).
    pub fn safe_reason(&self) -> Option<(u64, SafeReason)> {
        self.supervisor.latched()
    }

    /// The safe state's command (the first joint's `safe_state`; validation makes every
    /// joint's the same).
    pub fn safe_state(&self) -> SafeState {
        self.slots[0].setup.safety.safe_state
    }

    /// Latches the safe state for `reason` now (the first reason wins).
    pub fn latch(&mut self, now_ns: u64, reason: SafeReason) {
        self.supervisor.latch(now_ns, reason);
    }

    /// Scales every torque command by `scale` (clamped to 0..=1): the shutdown ramp.
    pub fn set_torque_scale(&mut self, scale: f64) {
        self.torque_scale = if scale.is_nan() {
            0.0
        } else {
            scale.clamp(0.0, 1.0)
        };
    }

    /// Sends every joint a final command: motor off, zero torque. For the end of a run.
    pub fn send_zero(&mut self, now_ns: u64) {
        for i in 0..self.slots.len() {
            self.send_command(i, now_ns, Mode::Disabled, 0.0);
        }
    }

    /// Joint names in order.
    pub fn joint_names(&self) -> impl Iterator<Item = &str> {
        self.slots.iter().map(|s| s.setup.name.as_str())
    }

    /// Each joint's motion hierarchy.
    pub fn motion(&self, joint: usize) -> &Motion {
        &self.slots[joint].setup.motion
    }

    /// Mutable access to a joint's motion hierarchy (for a learner between cycles).
    pub fn motion_mut(&mut self, joint: usize) -> &mut Motion {
        &mut self.slots[joint].setup.motion
    }

    /// One control tick at `now_ns`.
    pub fn tick(&mut self, now_ns: u64) -> TickReport {
        let mut report = TickReport {
            t_ns: now_ns,
            seq: self.seq,
            n: self.slots.len(),
            ..TickReport::default()
        };
        self.seq += 1;
        let n = match self.bus.receive(now_ns, &mut self.rx) {
            Ok(n) => n,
            Err(_) => {
                self.stats.rx_errors += 1;
                0
            }
        };
        for i in 0..n {
            let frame = self.rx[i];
            self.handle(&frame, now_ns, &mut report);
        }
        let mut views = [JointView {
            angle_rad: 0.0,
            velocity_rad_s: 0.0,
            last_state_ns: None,
            fault: false,
            pilot_rad: 0.0,
            link_errors: 0,
            up: false,
        }; MAX_JOINTS];
        for (v, s) in views.iter_mut().zip(&self.slots) {
            *v = JointView {
                angle_rad: s.meas.theta_e,
                velocity_rad_s: s.meas.dtheta_e,
                last_state_ns: s.last_state_ns,
                fault: s.fault,
                pilot_rad: s.meas.theta_h,
                link_errors: s.link_errors,
                up: s.heartbeat && s.last_state_ns.is_some(),
            };
        }
        let k = self.slots.len();
        if self.armed_ns.is_none() && views[..k].iter().all(|v| v.up) {
            self.armed_ns = Some(now_ns);
        }
        report.safe = self
            .supervisor
            .check(now_ns, &views[..k], &self.limits[..k]);
        for i in 0..k {
            report.joints[i] = self.step_joint(i, now_ns, &report);
        }
        report
    }

    fn handle(&mut self, frame: &Frame, now_ns: u64, report: &mut TickReport) {
        self.stats.rx_frames += 1;
        let msg = match protocol::decode(frame) {
            Ok(m) => m,
            Err(protocol::DecodeError::UnknownId(_)) => {
                self.stats.unknown_frames += 1;
                return;
            }
            Err(_) => {
                self.stats.bad_frames += 1;
                // A joint's state frame that fails the check counts against its link.
                let id = frame.can_id();
                if let Some(slot) = self
                    .slots
                    .iter_mut()
                    .find(|s| protocol::MessageKind::State(s.joint).can_id() == id)
                {
                    slot.link_errors += 1;
                }
                return;
            }
        };
        match msg {
            Message::State(st) => {
                let Some(slot) = self.slots.get_mut(st.joint.index() as usize) else {
                    self.stats.unknown_frames += 1;
                    return;
                };
                let before = slot.checker.counts().lost;
                match slot.checker.check(frame.bytes()) {
                    E2eStatus::Repeated => {
                        self.stats.repeated += 1;
                        slot.link_errors += 1;
                        return;
                    }
                    E2eStatus::WrongCrc => {
                        self.stats.bad_frames += 1;
                        slot.link_errors += 1;
                        return;
                    }
                    // The checker re-synchronises on it: the data is used, the jump counted.
                    E2eStatus::WrongSequence => {
                        self.stats.wrong_sequence += 1;
                        slot.link_errors += 1;
                    }
                    E2eStatus::Ok | E2eStatus::OkSomeLost => slot.link_errors = 0,
                }
                self.stats.lost += slot.checker.counts().lost - before;
                slot.meas.theta_e = st.angle_rad;
                slot.meas.dtheta_e = st.velocity_rad_s;
                slot.meas.theta_h = st.pilot_angle_rad;
                slot.fault = st.flags.contains(StatusFlags::FAULT);
                slot.last_state_ns = Some(now_ns);
            }
            Message::GaitEvent(ev) if ev.kind == GaitEventKind::HeelStrike => {
                report.heel_strikes[ev.foot.index() as usize] = true;
            }
            Message::EStop(e) => self
                .supervisor
                .estop(now_ns, e.source_node, e.reason.code()),
            Message::Heartbeat(hb) => {
                if let protocol::Node::Joint(j) = hb.node {
                    if let Some(slot) = self.slots.get_mut(j.index() as usize) {
                        slot.heartbeat = true;
                    }
                }
            }
            // Commands are ours; diagnostics, heartbeats and toe-offs are not used by the control law.
            _ => {}
        }
    }

    fn step_joint(&mut self, i: usize, now_ns: u64, report: &TickReport) -> JointTick {
        let hip_angle = self.slots[self.slots[i].phase_from].meas.theta_h;
        let slot = &mut self.slots[i];
        if slot.setup.motion.uses_oscillator() {
            slot.setup.motion.set_phase_signal(hip_angle);
        }
        let heel = report.heel_strikes[slot.setup.foot.index() as usize];
        if heel {
            slot.cycle += 1;
            if slot.setup.motion.heel_strike().is_err() {
                self.stats.refit_errors += 1;
            }
        }
        let mut t = JointTick {
            meas: slot.meas,
            cycle: slot.cycle,
            heel_strike: heel,
            ..JointTick::default()
        };
        let mut reference = None;
        let (mode, torque) = if slot.last_state_ns.is_none() {
            (Mode::Disabled, 0.0)
        } else {
            t.out = slot.setup.motion.step(&slot.meas);
            t.cost = super::primitive::immediate_cost(&slot.meas, &t.out);
            let (tau, sat) =
                slot.setup
                    .low_level
                    .torque(&t.out, slot.meas.theta_e, slot.meas.dtheta_e);
            t.saturated = sat;
            if report.safe {
                match slot.setup.safety.safe_state {
                    SafeState::Damping => (Mode::SafeDamping, 0.0),
                    SafeState::ZeroTorque => (Mode::Disabled, 0.0),
                }
            } else if let Some(armed) = self.armed_ns {
                // Start-up: the torque ramps in once every node is up.
                let ramp_ns = slot.setup.safety.ramp_in_s * 1e9;
                let ramp = if ramp_ns > 0.0 {
                    (now_ns.saturating_sub(armed) as f64 / ramp_ns).min(1.0)
                } else {
                    1.0
                };
                let tau = slot.setup.safety.soften(
                    tau * ramp * self.torque_scale,
                    slot.meas.theta_e,
                    slot.meas.dtheta_e,
                );
                reference = Some(DriveReference {
                    angle_rad: t.out.y,
                    velocity_rad_s: t.out.dy,
                    measured_angle_rad: slot.meas.theta_e,
                    measured_velocity_rad_s: slot.meas.dtheta_e,
                    scale: ramp * self.torque_scale,
                    torque_limit_nm: slot.setup.low_level.torque_limit_nm,
                });
                (Mode::Torque, tau)
            } else {
                (Mode::Disabled, 0.0)
            }
        };
        t.torque_nm = torque;
        if let Some(r) = &reference {
            self.bus.reference(now_ns, i, r);
        }
        self.send_command(i, now_ns, mode, torque);
        t
    }

    fn send_command(&mut self, i: usize, now_ns: u64, mode: Mode, torque_nm: f64) {
        let slot = &mut self.slots[i];
        let cmd = Message::Command(Command {
            joint: slot.joint,
            mode,
            torque_nm,
        });
        slot.counter = slot.counter.next();
        match cmd.encode(slot.counter) {
            Ok(enc) => {
                self.stats.saturated_signals += u64::from(enc.saturated);
                if self.bus.send(now_ns, &enc.frame).is_err() {
                    self.stats.tx_errors += 1;
                }
            }
            Err(_) => self.stats.tx_errors += 1,
        }
    }
}
