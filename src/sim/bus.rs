//! The simulated bus: the joint node controllers, the plantar sensors and the plant behind the
//! same CAN frames a real exoskeleton carries. To the controller it is just a [`Bus`].
//!
//! One bus serves every plant ([`Plant`]: the knee platform, the 4-joint exoskeleton): a node
//! per joint, two shoes, the plant.
//!
//! Timing: `receive(now)` advances the plant from the previous tick to `now` with the torque
//! commanded at the previous tick (zero-order hold, as a node applies a command until the next),
//! samples the sensors at `now` and delivers a `State` frame per joint, a `GaitEvent` frame for
//! every heel strike in the interval, a `Diagnostic` frame per joint every 10 ms and a
//! `Heartbeat` per node every 100 ms. `send` decodes commands; a node applies its command from
//! then on. A node that receives no valid command for 20 ms goes to its safe mode by itself
//! (its own watchdog), as does every node on an emergency stop.
//!
//! In the nodes' safe mode the motor windings are shorted: a passive damping of
//! `SAFE_DAMPING_NMS_PER_RAD`. The bus also exposes the simulation's ground truth (the pilot's
//! true motion and the physical strap torque), which no real bus has: the controller never
//! reads it; `run` logs it.

use super::faults::{FaultSpec, Faults, Injected, Link, Sensor};
use super::hualex::HualexPlant;
use super::knee::KneePlant;
use super::pilot::{Pilot, PilotSample};
use super::sensors::{Encoder, Inclinometer, SensorParams};
use crate::can::protocol::{
    self, Diagnostic, Foot, GaitEvent, GaitEventKind, Heartbeat, Joint, Message, Mode, Node,
    NodeState, State, StatusFlags,
};
use crate::can::{AliveCounter, Bus, BusError, Frame, FrameQueue};

/// Passive damping of a node in safe mode (shorted motor windings), N·m·s/rad.
pub const SAFE_DAMPING_NMS_PER_RAD: f64 = 2.0;
/// A node's own command watchdog, ns.
pub const NODE_WATCHDOG_NS: u64 = 20_000_000;
/// Diagnostic frame period, ns.
pub const DIAGNOSTIC_PERIOD_NS: u64 = 10_000_000;
/// Frames the receive queue holds: `faults::MAX_DELAY_S` of the 4-joint exoskeleton's traffic
/// at 1 kHz (about 4.5 frames per ms) fits.
pub const RX_QUEUE_FRAMES: usize = 1024;
/// Heartbeat period, ns.
pub const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;
/// Motor torque constant times gear ratio, N·m/A: a 90 W dc motor of k_t ≈ 27.6 mN·m/A (the
/// Maxon RE 35 class) behind HUALEX's 150:1 gear. Only the diagnostic current uses it.
pub const TORQUE_PER_AMP_NM: f64 = 0.0276 * 150.0;

/// Ground truth at the last tick, for logging.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// Time, ns.
    pub t_ns: u64,
    /// The pilot's true motion.
    pub pilot: PilotSample,
    /// Physical strap torque on each joint, N·m.
    pub strap_torque_nm: [f64; 4],
    /// Exoskeleton true angle, rad.
    pub exo_angle_rad: [f64; 4],
    /// Torque the motor actually applied, N·m.
    pub applied_torque_nm: [f64; 4],
}

/// A simulated plant as the bus sees it: joints that take a torque and have an angle.
pub trait Plant {
    /// Number of joints (1 to 4, in protocol joint order).
    fn joints(&self) -> usize;
    /// Advances by `dt` with these motor torques (saturated by the plant), the pilot sampled at
    /// the step's start, middle and end (the middle one's accelerations may be left 0:
    /// [`Pilot::sample_motion`]); returns the torques applied.
    fn step(&mut self, dt: f64, torque: [f64; 4], pilot: [&PilotSample; 3]) -> [f64; 4];
    /// True angle and velocity of joint `j`.
    fn joint(&self, j: usize) -> (f64, f64);
    /// Physical interaction (strap) torque on every joint for the pilot's motion `p`.
    fn interaction(&self, p: &PilotSample) -> [f64; 4];
}

impl Plant for KneePlant {
    fn joints(&self) -> usize {
        1
    }
    fn step(&mut self, dt: f64, torque: [f64; 4], pilot: [&PilotSample; 3]) -> [f64; 4] {
        [
            KneePlant::step_sampled(self, dt, torque[0], pilot),
            0.0,
            0.0,
            0.0,
        ]
    }
    fn joint(&self, _j: usize) -> (f64, f64) {
        (self.theta, self.omega)
    }
    fn interaction(&self, p: &PilotSample) -> [f64; 4] {
        let k = self
            .params
            .strap_torque(p.angle[0], p.velocity[0], self.theta, self.omega);
        [k, 0.0, 0.0, 0.0]
    }
}

impl Plant for HualexPlant {
    fn joints(&self) -> usize {
        4
    }
    fn step(&mut self, dt: f64, torque: [f64; 4], pilot: [&PilotSample; 3]) -> [f64; 4] {
        HualexPlant::step_sampled(self, dt, torque, pilot)
    }
    fn joint(&self, j: usize) -> (f64, f64) {
        HualexPlant::joint(self, j)
    }
    fn interaction(&self, p: &PilotSample) -> [f64; 4] {
        HualexPlant::interaction(self, p)
    }
}

struct NodeSim {
    joint: Joint,
    mode: Mode,
    torque_nm: f64,
    last_cmd_ns: Option<u64>,
    counter: AliveCounter,
    diag_counter: AliveCounter,
    hb_counter: AliveCounter,
    encoder: Encoder,
    incl: Inclinometer,
    safe: bool,
}

/// The pilot's sample at the last instant asked for. The pilot is a pure function of time, so
/// an instant asked for again (bit for bit the same f64) gives the same sample without
/// re-evaluating it: each tick's RK4 start is the previous tick's sensor instant, and its end
/// usually rounds to the same f64 as the next sensor instant.
struct PilotCache {
    t: f64,
    sample: PilotSample,
}

impl PilotCache {
    fn new() -> Self {
        Self {
            t: f64::NAN,
            sample: PilotSample::default(),
        }
    }

    fn at(&mut self, pilot: &Pilot, t: f64) -> &PilotSample {
        if t.to_bits() != self.t.to_bits() {
            self.sample = pilot.sample(t);
            self.t = t;
        }
        &self.sample
    }
}

/// The simulated nodes, shoes and plant `P` on a bus.
pub struct SimBus<P: Plant> {
    plant: P,
    pilot: Pilot,
    pilot_cache: PilotCache,
    nodes: Vec<NodeSim>,
    dt_ns: u64,
    t_ns: u64,
    started: bool,
    rx: FrameQueue,
    shoe_counter: [AliveCounter; 2],
    shoe_events: [u16; 2],
    truth: Truth,
    estopped: bool,
    unexpected: u64,
    faults: Faults,
    seed: u64,
    /// A state frame held back by `Reorder`, per joint (sent after the next one).
    held: [Option<Frame>; 4],
}

/// The single-DOF knee platform on a bus.
pub type SimKneeBus = SimBus<KneePlant>;
/// The 4-joint exoskeleton on a bus.
pub type SimHualexBus = SimBus<HualexPlant>;

fn counter0() -> AliveCounter {
    AliveCounter::new(0).expect("0 is a valid alive counter")
}

impl<P: Plant> SimBus<P> {
    /// A plant whose pilot walks `pilot`, ticking every `dt_ns`; sensors seeded by `seed`.
    pub fn new(plant: P, pilot: Pilot, sensors: &SensorParams, dt_ns: u64, seed: u64) -> Self {
        let nodes = (0..plant.joints())
            .map(|j| {
                let s = seed.wrapping_mul(31).wrapping_add(2 * j as u64);
                NodeSim {
                    joint: Joint::new(j as u8).expect("at most 4 joints"),
                    mode: Mode::Disabled,
                    torque_nm: 0.0,
                    last_cmd_ns: None,
                    counter: counter0(),
                    diag_counter: counter0(),
                    hb_counter: counter0(),
                    encoder: Encoder::new(sensors, s + 1),
                    incl: Inclinometer::new(sensors, s + 2),
                    safe: false,
                }
            })
            .collect();
        Self {
            plant,
            pilot,
            pilot_cache: PilotCache::new(),
            nodes,
            dt_ns,
            t_ns: 0,
            started: false,
            rx: FrameQueue::new(RX_QUEUE_FRAMES).expect("a queue of frames"),
            shoe_counter: [counter0(); 2],
            shoe_events: [0; 2],
            truth: Truth::default(),
            estopped: false,
            unexpected: 0,
            faults: Faults::default(),
            seed,
            held: [None; 4],
        }
    }

    /// The same bus with `faults` injected into its nodes and link ([`super::faults`]),
    /// their randomness seeded by the bus's seed.
    pub fn with_faults(mut self, faults: &[FaultSpec]) -> Self {
        self.faults = Faults::new(faults, self.seed);
        self
    }

    /// What the injected faults did so far (frames lost, delayed, reordered, corrupted).
    pub fn injected(&self) -> Injected {
        self.faults.injected()
    }

    /// The injected faults' counts as one line, or None when no fault is configured.
    pub fn fault_report(&self) -> Option<String> {
        let i = self.faults.injected();
        self.faults.any().then(|| {
            format!(
                "faults injected: {} frames lost, {} delayed, {} reordered, {} corrupted",
                i.lost, i.delayed, i.reordered, i.corrupted
            )
        })
    }

    /// The pilot.
    pub fn pilot(&self) -> &Pilot {
        &self.pilot
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// Ground truth at the last tick.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// Frames sent to the nodes that they did not expect (counted, ignored).
    pub fn unexpected_frames(&self) -> u64 {
        self.unexpected
    }

    /// Frames dropped because the controller did not read them in time.
    pub fn rx_overflows(&self) -> u64 {
        self.rx.overflows()
    }

    fn applied_torque(&self) -> [f64; 4] {
        let mut tau = [0.0; 4];
        for (j, n) in self.nodes.iter().enumerate() {
            let (_, w) = self.plant.joint(j);
            tau[j] = if n.safe || self.estopped {
                -SAFE_DAMPING_NMS_PER_RAD * w
            } else {
                match n.mode {
                    Mode::Torque => n.torque_nm,
                    Mode::SafeDamping => -SAFE_DAMPING_NMS_PER_RAD * w,
                    Mode::Disabled => 0.0,
                }
            };
        }
        tau
    }

    fn advance(&mut self, now_ns: u64) {
        while self.t_ns < now_ns {
            let step = self.dt_ns.min(now_ns - self.t_ns);
            let (t, dt) = (self.t_ns as f64 * 1e-9, step as f64 * 1e-9);
            let tau = self.applied_torque();
            // The start of this step is the end of the last one: sampled once, kept.
            let p0 = *self.pilot_cache.at(&self.pilot, t);
            // The midpoint is asked for once and only its angles and velocities are used.
            let pm = self.pilot.sample_motion(t + dt / 2.0);
            let p1 = self.pilot_cache.at(&self.pilot, t + dt);
            self.truth.applied_torque_nm = self.plant.step(dt, tau, [&p0, &pm, p1]);
            let prev = self.t_ns;
            self.t_ns += step;
            self.node_watchdog();
            self.heel_strikes(prev, self.t_ns);
        }
    }

    fn node_watchdog(&mut self) {
        for n in &mut self.nodes {
            let since = n.last_cmd_ns.unwrap_or(0);
            if self.started && self.t_ns.saturating_sub(since) > NODE_WATCHDOG_NS {
                n.safe = true;
            }
        }
    }

    fn heel_strikes(&mut self, from_ns: u64, to_ns: u64) {
        let (a, b) = (from_ns as f64 * 1e-9, to_ns as f64 * 1e-9);
        let mut strikes = [false; 2];
        self.pilot
            .heel_strikes(a, b, |_, right, _| strikes[right as usize] = true);
        for (i, hit) in strikes.iter().enumerate() {
            if *hit {
                self.shoe_events[i] = self.shoe_events[i].wrapping_add(1);
                let foot = if i == 0 { Foot::Left } else { Foot::Right };
                let ev = Message::GaitEvent(GaitEvent {
                    foot,
                    kind: GaitEventKind::HeelStrike,
                    count: self.shoe_events[i],
                });
                self.shoe_counter[i] = self.shoe_counter[i].next();
                self.queue(None, ev, self.shoe_counter[i]);
            }
        }
    }

    /// Encodes `msg` from `sender` (a joint index; None: a shoe) and puts it on the link.
    fn queue(&mut self, sender: Option<usize>, msg: Message, counter: AliveCounter) {
        if let Ok(enc) = msg.encode(counter) {
            self.emit(sender, enc.frame);
        }
    }

    /// Puts a frame from `sender` on the link: lost, or queued for its arrival time.
    fn emit(&mut self, sender: Option<usize>, frame: Frame) {
        if let Link::Arrives(at_ns) = self.faults.link(sender, self.t_ns) {
            self.rx.insert(at_ns, frame);
        }
    }

    /// Sends joint `j`'s state frame, in swapped pairs while a `Reorder` is active.
    fn emit_state(&mut self, j: usize, frame: Frame) {
        let t_s = self.t_ns as f64 * 1e-9;
        if self.faults.reorder(j, t_s) {
            match self.held[j].take() {
                None => {
                    self.held[j] = Some(frame);
                    self.faults.count_reordered();
                }
                Some(older) => {
                    self.emit(Some(j), frame);
                    self.emit(Some(j), older);
                }
            }
        } else {
            if let Some(older) = self.held[j].take() {
                self.emit(Some(j), older);
            }
            self.emit(Some(j), frame);
        }
    }

    /// The state frame of `state`, with its CRC corrupted or a payload bit flipped when a
    /// fault says so (the frame is otherwise sound).
    fn state_frame(&mut self, j: usize, state: Message, c: AliveCounter) -> Option<Frame> {
        let t_s = self.t_ns as f64 * 1e-9;
        let enc = state.encode(c).ok()?;
        let n = enc.frame.len();
        let mut data = [0u8; 8];
        data[..n].copy_from_slice(enc.frame.bytes());
        if self.faults.corrupt(j, t_s) {
            // The CRC (byte 0 of the E2E header) is flipped; everything else is sound.
            data[0] ^= 0xFF;
        } else if let Some(bit) = self.faults.bit_flip(j, t_s, n) {
            data[bit / 8] ^= 1 << (bit % 8);
        } else {
            return Some(enc.frame);
        }
        Frame::new(enc.frame.can_id(), &data[..n]).ok()
    }

    fn sample(&mut self) {
        let t = self.t_ns as f64 * 1e-9;
        let p = *self.pilot_cache.at(&self.pilot, t);
        let dt = self.dt_ns as f64 * 1e-9;
        let interaction = self.plant.interaction(&p);
        let mut exo = [0.0; 4];
        for (j, e) in exo.iter_mut().enumerate().take(self.nodes.len()) {
            let (theta, omega) = self.plant.joint(j);
            *e = theta;
            self.sample_node(j, theta, omega, p.angle[j], dt);
        }
        self.truth = Truth {
            t_ns: self.t_ns,
            pilot: p,
            strap_torque_nm: interaction,
            exo_angle_rad: exo,
            applied_torque_nm: self.truth.applied_torque_nm,
        };
    }

    fn sample_node(&mut self, j: usize, theta: f64, omega: f64, pilot_angle: f64, dt: f64) {
        let t_s = self.t_ns as f64 * 1e-9;
        if j == 0 {
            if let Some(node) = self.faults.estop(t_s) {
                let e = Message::EStop(crate::can::protocol::EStop {
                    source_node: node,
                    reason: crate::can::protocol::EStopReason::Operator,
                });
                let sender = node.checked_sub(0x10).map(usize::from).filter(|&k| k < 4);
                self.queue(sender, e, counter0());
            }
        }
        let safe = self.nodes[j].safe || self.estopped;
        let silent = self.faults.silent(j, t_s);
        let fixed = self.faults.inclinometer(j, t_s);
        let n = &mut self.nodes[j];
        let (angle, vel) = n.encoder.read(theta, omega);
        let measured = n.incl.read(dt, pilot_angle);
        let measured = fixed.unwrap_or(measured);
        let angle = self.faults.sensor(j, Sensor::Encoder, t_s, angle);
        let measured = self.faults.sensor(j, Sensor::Inclinometer, t_s, measured);
        let mut flags = StatusFlags::CALIBRATED;
        if safe {
            flags = flags.with(StatusFlags::ESTOP_LATCHED);
        }
        // A non-finite reading has no fixed-point code: the node flags a sensor fault (the
        // DBC's `Fault`) and sends the signal at its full scale (the encoder clamps it).
        let (angle, measured) = if angle.is_finite() && measured.is_finite() {
            (angle, measured)
        } else {
            flags = flags.with(StatusFlags::FAULT);
            let full = |v: f64| if v.is_finite() { v } else { f64::MAX };
            (full(angle), full(measured))
        };
        let n = &mut self.nodes[j];
        n.counter = n.counter.next();
        let joint = n.joint;
        let (c, dc, hc) = (n.counter, n.diag_counter.next(), n.hb_counter.next());
        if silent {
            return;
        }
        let state = Message::State(State {
            joint,
            angle_rad: angle,
            velocity_rad_s: vel,
            pilot_angle_rad: measured,
            flags,
        });
        if let Some(frame) = self.state_frame(j, state, c) {
            self.emit_state(j, frame);
        }
        if self.t_ns.is_multiple_of(DIAGNOSTIC_PERIOD_NS) {
            self.nodes[j].diag_counter = dc;
            let current = self.truth.applied_torque_nm[j] / TORQUE_PER_AMP_NM;
            let d = Diagnostic {
                joint,
                current_a: current,
                proximal_incl_rad: 0.0,
                distal_incl_rad: measured,
            };
            self.queue(Some(j), Message::Diagnostic(d), dc);
        }
        if self.t_ns.is_multiple_of(HEARTBEAT_PERIOD_NS) {
            self.nodes[j].hb_counter = hc;
            let state = if safe {
                NodeState::Safe
            } else {
                NodeState::Operational
            };
            let hb = Heartbeat {
                node: Node::Joint(joint),
                state,
                uptime_ms: (self.t_ns / 1_000_000) as u32,
            };
            self.queue(Some(j), Message::Heartbeat(hb), hc);
        }
    }
}

impl<P: Plant> Bus for SimBus<P> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        if !self.started || now_ns > self.t_ns {
            self.advance(now_ns);
            self.sample();
            self.started = true;
        }
        let mut n = 0;
        while n < out.len() {
            match self.rx.pop_ready(now_ns) {
                Some(f) => {
                    out[n] = f;
                    n += 1;
                }
                None => break,
            }
        }
        Ok(n)
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        match protocol::decode(frame) {
            Ok(Message::Command(c)) if (c.joint.index() as usize) < self.nodes.len() => {
                let n = &mut self.nodes[c.joint.index() as usize];
                n.mode = c.mode;
                n.torque_nm = c.torque_nm;
                n.last_cmd_ns = Some(now_ns);
            }
            Ok(Message::EStop(_)) => self.estopped = true,
            _ => self.unexpected += 1,
        }
        Ok(())
    }
}

/// Our simulated nodes behind `sim-nodes`' bridge: they need neither hook.
impl<P: Plant> crate::runtime::bridge::Side for SimBus<P> {}
