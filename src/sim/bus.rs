//! The simulated bus: the joint node controllers, the plantar sensors and the plant behind the
//! same CAN frames a real exoskeleton carries. To the controller it is just a [`Bus`].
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

struct NodeSim {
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

/// The simulated single-DOF knee platform on a bus.
pub struct SimKneeBus {
    plant: KneePlant,
    pilot: Pilot,
    node: NodeSim,
    dt_ns: u64,
    t_ns: u64,
    started: bool,
    rx: FrameQueue,
    shoe_counter: AliveCounter,
    shoe_events: u16,
    truth: Truth,
    estopped: bool,
    unexpected: u64,
}

fn counter0() -> AliveCounter {
    AliveCounter::new(0).expect("0 is a valid alive counter")
}

impl SimKneeBus {
    /// A knee platform whose pilot walks `pilot`, ticking every `dt_ns`; sensors seeded by `seed`.
    pub fn new(
        plant: KneePlant,
        pilot: Pilot,
        sensors: &SensorParams,
        dt_ns: u64,
        seed: u64,
    ) -> Self {
        let node = NodeSim {
            mode: Mode::Disabled,
            torque_nm: 0.0,
            last_cmd_ns: None,
            counter: counter0(),
            diag_counter: counter0(),
            hb_counter: counter0(),
            encoder: Encoder::new(sensors, seed.wrapping_mul(31).wrapping_add(1)),
            incl: Inclinometer::new(sensors, seed.wrapping_mul(31).wrapping_add(2)),
            safe: false,
        };
        Self {
            plant,
            pilot,
            node,
            dt_ns,
            t_ns: 0,
            started: false,
            rx: FrameQueue::new(256).expect("a queue of 256 frames"),
            shoe_counter: counter0(),
            shoe_events: 0,
            truth: Truth::default(),
            estopped: false,
            unexpected: 0,
        }
    }

    /// The pilot.
    pub fn pilot(&self) -> &Pilot {
        &self.pilot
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

    fn applied_torque(&self) -> f64 {
        if self.node.safe || self.estopped {
            return -SAFE_DAMPING_NMS_PER_RAD * self.plant.omega;
        }
        match self.node.mode {
            Mode::Torque => self.node.torque_nm,
            Mode::SafeDamping => -SAFE_DAMPING_NMS_PER_RAD * self.plant.omega,
            Mode::Disabled => 0.0,
        }
    }

    fn advance(&mut self, now_ns: u64) {
        while self.t_ns < now_ns {
            let step = self.dt_ns.min(now_ns - self.t_ns);
            let (t, dt) = (self.t_ns as f64 * 1e-9, step as f64 * 1e-9);
            let tau = self.applied_torque();
            let pilot = &self.pilot;
            self.truth.applied_torque_nm[0] = self.plant.step(t, dt, tau, |s| pilot.sample(s));
            let prev = self.t_ns;
            self.t_ns += step;
            self.node_watchdog();
            self.heel_strikes(prev, self.t_ns);
        }
    }

    fn node_watchdog(&mut self) {
        let since = self.node.last_cmd_ns.unwrap_or(0);
        if self.started && self.t_ns.saturating_sub(since) > NODE_WATCHDOG_NS {
            self.node.safe = true;
        }
    }

    fn heel_strikes(&mut self, from_ns: u64, to_ns: u64) {
        let (a, b) = (from_ns as f64 * 1e-9, to_ns as f64 * 1e-9);
        let mut strikes = [false; 2];
        self.pilot
            .heel_strikes(a, b, |_, right, _| strikes[right as usize] = true);
        for (i, hit) in strikes.iter().enumerate() {
            if *hit {
                self.shoe_events = self.shoe_events.wrapping_add(1);
                let foot = if i == 0 { Foot::Left } else { Foot::Right };
                let ev = Message::GaitEvent(GaitEvent {
                    foot,
                    kind: GaitEventKind::HeelStrike,
                    count: self.shoe_events,
                });
                self.shoe_counter = self.shoe_counter.next();
                self.queue(ev, self.shoe_counter);
            }
        }
    }

    fn queue(&mut self, msg: Message, counter: AliveCounter) {
        if let Ok(enc) = msg.encode(counter) {
            self.rx.push(self.t_ns, enc.frame);
        }
    }

    fn sample(&mut self) {
        let t = self.t_ns as f64 * 1e-9;
        let p = self.pilot.sample(t);
        let dt = self.dt_ns as f64 * 1e-9;
        let (angle, vel) = self.node.encoder.read(self.plant.theta, self.plant.omega);
        let pilot_angle = self.node.incl.read(dt, p.angle[0]);
        let mut flags = StatusFlags::CALIBRATED;
        if self.node.safe || self.estopped {
            flags = flags.with(StatusFlags::ESTOP_LATCHED);
        }
        self.node.counter = self.node.counter.next();
        let st = Message::State(State {
            joint: Joint::KNEE,
            angle_rad: angle,
            velocity_rad_s: vel,
            pilot_angle_rad: pilot_angle,
            flags,
        });
        self.queue(st, self.node.counter);
        if self.t_ns % DIAGNOSTIC_PERIOD_NS == 0 {
            self.node.diag_counter = self.node.diag_counter.next();
            let current = self.truth.applied_torque_nm[0] / TORQUE_PER_AMP_NM;
            let d = Message::Diagnostic(Diagnostic {
                joint: Joint::KNEE,
                current_a: current,
                proximal_incl_rad: 0.0,
                distal_incl_rad: pilot_angle,
            });
            self.queue(d, self.node.diag_counter);
        }
        if self.t_ns % HEARTBEAT_PERIOD_NS == 0 {
            self.node.hb_counter = self.node.hb_counter.next();
            let state = if self.node.safe || self.estopped {
                NodeState::Safe
            } else {
                NodeState::Operational
            };
            let hb = Message::Heartbeat(Heartbeat {
                node: Node::Joint(Joint::KNEE),
                state,
                uptime_ms: (self.t_ns / 1_000_000) as u32,
            });
            self.queue(hb, self.node.hb_counter);
        }
        let k = self.plant.params;
        self.truth = Truth {
            t_ns: self.t_ns,
            pilot: p,
            strap_torque_nm: [
                k.strap_torque(
                    p.angle[0],
                    p.velocity[0],
                    self.plant.theta,
                    self.plant.omega,
                ),
                0.0,
                0.0,
                0.0,
            ],
            exo_angle_rad: [self.plant.theta, 0.0, 0.0, 0.0],
            applied_torque_nm: self.truth.applied_torque_nm,
        };
    }
}

impl Bus for SimKneeBus {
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
            Ok(Message::Command(c)) if c.joint == Joint::KNEE => {
                self.node.mode = c.mode;
                self.node.torque_nm = c.torque_nm;
                self.node.last_cmd_ns = Some(now_ns);
            }
            Ok(Message::EStop(_)) => self.estopped = true,
            _ => self.unexpected += 1,
        }
        Ok(())
    }
}
