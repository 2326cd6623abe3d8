//! Simulated commercial drives: the drive side of `drive::host`, in front of the simulated
//! nodes and plant ([`super::bus::SimBus`]), so that `ccp sim-nodes --drive ak-mit|cia402`
//! (and `run --bus sim --drive …` in one process) plays the drives a lab would wire.
//!
//! [`DriveEmulator`] is a [`Bus`] for the host's drive layer over the node side `B`: the
//! host's drive frames go to emulated drives (their state machines, their own timeouts), each
//! tick every drive hands its torque to its simulated node as a node-protocol command, and
//! the node's state frame becomes the drive's reply:
//!
//! - **AK MIT**: enter / exit motor mode, set zero (the position then becomes 0), the MIT law
//!   `τ = kp·(p_des − p) + kd·(v_des − v) + τ_ff` on the node's encoder reading, one reply
//!   (id 0x000, the manual's master id; byte 0 the drive id) per frame received, the drive's
//!   CAN timeout (no command for `AK_CAN_TIMEOUT_NS` in motor mode: zero torque);
//! - **CiA 402**: NMT (pre-operational, start, stop, resets), expedited SDOs on the objects
//!   the start-up writes (others are aborted with 0x06020000, "object does not exist"), the
//!   drive state machine driven by the controlword, CST torque in ‰ of the rated torque
//!   (`CIA402_RATED_MNM`, answered on 0x6076), TPDO1 and TPDO2 at each SYNC, the heartbeat
//!   consumer of 0x1016 with the reaction of 0x6007 (quick stop brakes the joint, as the
//!   node's safe mode does) and EMCY 0x8130 when the host falls silent.
//!
//! The pilot's sensors beside each drive (`sensor`, the plan's `sensors`): a `Node` strap
//! forwards the node's `STATE_j` (a sensor node's frame), a `Dbc` strap sends its DBC message
//! with the pilot's strap angle at each node state; a `Node` heel forwards the shoe's
//! `GAIT_EVENT`, a `Dbc` heel sends its message every tick, [`SHOE_LOADED_N`] for
//! [`SHOE_CONTACT_NS`] after each heel strike and 0 otherwise; `Angles` needs nothing.
//!
//! Faults: `DriveError { joint, code }` (`sim::faults`) makes an AK drive report `code` in its
//! replies and stop driving, and a CiA 402 drive send EMCY `code` and go to Fault; the nodes'
//! `Silence` silences the drive (no state, no reply). Nothing here allocates after
//! [`DriveEmulator::new`].

use super::faults::{Fault, FaultSpec};
use crate::can::protocol::{self, Command, GaitEventKind, Joint, Message, Mode};
use crate::can::{AliveCounter, Bus, BusError, Frame};
use crate::drive::ak_mit::Firmware;
use crate::drive::ak_mit::{MitCommand, MitFrame, MitReply};
use crate::drive::cia402::{
    self, AbortCode, Emcy, NmtState, NodeId, Scaling, SdoRequest, SdoResponse, State, Tpdo1, Tpdo2,
};
use crate::drive::host::{CurrentPlan, DrivePlan, ProtocolPlan};
use crate::runtime::bridge::Side;
use crate::sensor::{HeelPlan, StrapPlan};

/// An AK drive's CAN timeout, ns (set with R-Link on a real drive).
pub const AK_CAN_TIMEOUT_NS: u64 = 100_000_000;
/// The emulated CiA 402 motor's rated torque 0x6076, mN·m.
pub const CIA402_RATED_MNM: u32 = 500;
/// The AK replies' CAN id (the manual's master id).
pub const AK_REPLY_ID: u16 = 0x000;
/// Emulated drive temperature, °C.
pub const TEMPERATURE_C: u8 = 35;
/// How long a simulated DBC shoe reads loaded after a heel strike, ns.
pub const SHOE_CONTACT_NS: u64 = 300_000_000;
/// A loaded shoe's force, N (above the shipped threshold `sensor::SHOE_CONTACT_N`).
pub const SHOE_LOADED_N: f64 = 600.0;
/// The emulated CiA 402 drive's own temperature protection, °C.
pub const CIA402_MAX_TEMPERATURE_C: f64 = 80.0;
/// Most injected drive errors.
const MAX_ERRORS: usize = 8;

struct Emu {
    plan: DrivePlan,
    // Latest node reading (joint side).
    angle: f64,
    velocity: f64,
    have_state: bool,
    last_state_ns: Option<u64>,
    torque_nm: f64,
    // AK
    motor_mode: bool,
    cmd: MitCommand,
    last_cmd_ns: u64,
    replies_due: u32,
    zero: f64,
    error: u8,
    // CiA 402
    nmt: NmtState,
    state: State,
    target_pm: i16,
    /// Ticks (receives) since the drive first reached operation enabled (its start-up).
    ticks_enabled: Option<u32>,
    sync_due: u32,
    hb_consumer: Option<(u8, u16)>,
    abort_option: i16,
    last_host_hb_ns: Option<u64>,
    scaling: Option<Scaling>,
    emcy: Option<Emcy>,
    counter: AliveCounter,
    /// The strap's and the DBC shoe's frames of the last node state, sent at the next receive.
    sensor_out: [Option<Frame>; 2],
    /// Injected: reported temperature (°C) and current (A).
    temperature_c: Option<f64>,
    current_a: Option<f64>,
}

/// The simulated drives in front of the node side `B`.
pub struct DriveEmulator<B: Bus> {
    nodes: B,
    drives: Vec<Emu>,
    out: [Frame; 256],
    nout: usize,
    rx: [Frame; 64],
    errors: [(u64, u8, u16); MAX_ERRORS],
    nerrors: usize,
    unexpected: u64,
    contact_until_ns: [u64; 2],
    reports: [(u64, u8, Report); MAX_ERRORS],
    nreports: usize,
    bus_off_at: Option<u64>,
    /// The platform's joint index of each drive (identity unless [`DriveEmulator::with_joints`]).
    joints: [u8; 4],
    /// The time [`Bus::stage`] handed the nodes this tick's commands at (the next `receive` at
    /// that time does not hand them again).
    staged_at: Option<u64>,
    /// Start-up frames came since [`Side::take_start_up`] (NMT, SDO requests, controlwords
    /// before enable operation, AK enter motor mode and set zero).
    start_up_seen: bool,
}

/// An injected change of what a drive reports.
#[derive(Clone, Copy)]
enum Report {
    Temperature(f64),
    Current(f64),
}

impl<B: Bus> DriveEmulator<B> {
    /// Drives `plans` (joint order) in front of `nodes`, with the drive faults of `faults`.
    pub fn new(nodes: B, plans: &[DrivePlan], faults: &[FaultSpec]) -> Self {
        let drives = plans
            .iter()
            .map(|&plan| {
                let scaling = match plan.protocol {
                    ProtocolPlan::Cia402(c) => Scaling::new(
                        c.increments_per_rev,
                        c.gear_ratio,
                        f64::from(CIA402_RATED_MNM) / 1000.0,
                        c.velocity,
                    )
                    .ok(),
                    ProtocolPlan::AkMit(_) => None,
                };
                Emu {
                    plan,
                    angle: 0.0,
                    velocity: 0.0,
                    have_state: false,
                    last_state_ns: None,
                    torque_nm: 0.0,
                    motor_mode: false,
                    cmd: MitCommand::default(),
                    last_cmd_ns: 0,
                    replies_due: 0,
                    zero: 0.0,
                    error: 0,
                    nmt: NmtState::PreOperational,
                    state: State::SwitchOnDisabled,
                    target_pm: 0,
                    ticks_enabled: None,
                    sync_due: 0,
                    hb_consumer: None,
                    abort_option: 1,
                    last_host_hb_ns: None,
                    scaling,
                    emcy: None,
                    counter: AliveCounter::new(0).expect("0 is a valid alive counter"),
                    sensor_out: [None; 2],
                    temperature_c: None,
                    current_a: None,
                }
            })
            .collect();
        let mut errors = [(0, 0, 0); MAX_ERRORS];
        let mut nerrors = 0;
        let mut reports = [(0, 0, Report::Current(0.0)); MAX_ERRORS];
        let mut nreports = 0;
        let mut bus_off_at = None;
        for f in faults {
            let at = (f.at_s * 1e9).round() as u64;
            let report = match f.fault {
                Fault::DriveError { joint, code } => {
                    if nerrors < MAX_ERRORS {
                        errors[nerrors] = (at, joint, code);
                        nerrors += 1;
                    }
                    None
                }
                Fault::DriveTemperature { joint, celsius } => {
                    Some((joint, Report::Temperature(celsius)))
                }
                Fault::DriveCurrent { joint, amps } => Some((joint, Report::Current(amps))),
                Fault::BusOff => {
                    bus_off_at = Some(bus_off_at.map_or(at, |b: u64| b.min(at)));
                    None
                }
                _ => None,
            };
            if let (Some((joint, r)), true) = (report, nreports < MAX_ERRORS) {
                reports[nreports] = (at, joint, r);
                nreports += 1;
            }
        }
        Self {
            nodes,
            drives,
            out: [Frame::default(); 256],
            nout: 0,
            rx: [Frame::default(); 64],
            errors,
            nerrors,
            unexpected: 0,
            contact_until_ns: [0; 2],
            reports,
            nreports,
            bus_off_at,
            joints: [0, 1, 2, 3],
            staged_at: None,
            start_up_seen: false,
        }
    }

    /// The same drives standing for joints `joints` of the platform (per drive, in `plans`
    /// order; at most 4): their commands to the nodes and the node states they read are those
    /// joints', and a fault `joint` in the configuration is the platform's index. For one bus
    /// per group of joints (`sim-nodes --bus left=…,right=…`).
    pub fn with_joints(mut self, joints: &[usize]) -> Self {
        for (k, &j) in joints.iter().enumerate().take(self.joints.len()) {
            self.joints[k] = j.min(3) as u8;
        }
        self
    }

    /// The drive standing for the platform's joint `joint`.
    fn local(&self, joint: u8) -> Option<usize> {
        self.joints[..self.drives.len().min(4)]
            .iter()
            .position(|&j| j == joint)
    }

    /// The simulated nodes behind the drives.
    pub fn nodes(&self) -> &B {
        &self.nodes
    }

    /// Frames sent to the drives that no drive understood.
    pub fn unexpected_frames(&self) -> u64 {
        self.unexpected
    }

    fn push(&mut self, f: Frame) {
        if self.nout < self.out.len() {
            self.out[self.nout] = f;
            self.nout += 1;
        }
    }

    fn on_ak(&mut self, j: usize, now_ns: u64, f: &Frame) -> bool {
        let ProtocolPlan::AkMit(a) = self.drives[j].plan.protocol else {
            return false;
        };
        if f.can_id() != a.codec.can_id() {
            return false;
        }
        let d = &mut self.drives[j];
        match a.codec.decode_command(f) {
            Ok(MitFrame::EnterMotorMode) => {
                d.motor_mode = true;
                self.start_up_seen = true;
            }
            Ok(MitFrame::ExitMotorMode) => d.motor_mode = false,
            Ok(MitFrame::SetZero) => {
                d.zero = d.raw_angle();
                self.start_up_seen = true;
            }
            Ok(MitFrame::Command(c)) => {
                d.cmd = c;
                d.last_cmd_ns = now_ns;
            }
            Err(_) => return true,
        }
        // A drive answers every frame at once, with its state now (the last node reading).
        if d.have_state {
            if let Some(f) = d.ak_reply() {
                self.push(f);
            }
        } else {
            d.replies_due += 1;
        }
        true
    }

    fn on_cia(&mut self, j: usize, now_ns: u64, f: &Frame) -> bool {
        let ProtocolPlan::Cia402(c) = self.drives[j].plan.protocol else {
            return false;
        };
        let node = c.startup.node;
        let id = f.can_id();
        let b = f.bytes();
        let d = &mut self.drives[j];
        if id == cia402::NMT_ID && b.len() == 2 && (b[1] == 0 || b[1] == node.get()) {
            self.start_up_seen = true;
            d.nmt = match b[0] {
                0x01 => NmtState::Operational,
                0x02 => NmtState::Stopped,
                0x80..=0x82 => NmtState::PreOperational,
                _ => d.nmt,
            };
            return false; // an NMT frame may address every drive
        }
        if id == cia402::SYNC_ID && b.is_empty() {
            if d.nmt == NmtState::Operational {
                if d.have_state {
                    if let Some((t2, t1)) = d.tpdos() {
                        self.push(t2);
                        self.push(t1);
                    }
                } else {
                    d.sync_due += 1;
                }
            }
            return false;
        }
        if let Some((host, _)) = d.hb_consumer {
            if id == 0x700 + u16::from(host) {
                d.last_host_hb_ns = Some(now_ns);
                return false;
            }
        }
        if id == node.rpdo1_id() && d.nmt == NmtState::Operational {
            if let Ok((cw, pm)) = cia402::decode_rpdo1(f) {
                // The state machine's way up to the first operation enabled is start-up, and
                // so are the host's polls before the drive's next tick (which reports it).
                self.start_up_seen |= d.ticks_enabled.is_none_or(|n| n < 1);
                d.state = transition(d.state, cw);
                if d.state == State::OperationEnabled && d.ticks_enabled.is_none() {
                    d.ticks_enabled = Some(0);
                }
                d.target_pm = pm;
            }
            return true;
        }
        if id == node.sdo_rx_id() {
            self.start_up_seen = true;
            let resp = match SdoRequest::decode(f) {
                Ok(Some(req)) => d.sdo(req),
                _ => return true,
            };
            let frame = resp.encode(node);
            self.push(frame);
            return true;
        }
        false
    }

    fn inject(&mut self, now_ns: u64) {
        for k in 0..self.nreports {
            let (at, joint, r) = self.reports[k];
            let Some(d) = self.local(joint).and_then(|j| self.drives.get_mut(j)) else {
                continue;
            };
            if now_ns < at {
                continue;
            }
            match r {
                Report::Temperature(c) => {
                    let first = d.temperature_c.is_none();
                    d.temperature_c = Some(c);
                    // A CiA 402 drive's PDOs carry no temperature: its own protection trips.
                    if let (ProtocolPlan::Cia402(_), true, true) =
                        (d.plan.protocol, first, c > CIA402_MAX_TEMPERATURE_C)
                    {
                        d.state = State::Fault;
                        d.emcy = Some(Emcy {
                            code: 0x4310,
                            register: 0x09,
                            vendor: [0; 5],
                        });
                    }
                }
                Report::Current(a) => d.current_a = Some(a),
            }
        }
        for k in 0..self.nerrors {
            let (at, joint, code) = self.errors[k];
            let Some(d) = self.local(joint).and_then(|j| self.drives.get_mut(j)) else {
                continue;
            };
            if now_ns < at || d.error != 0 || d.state == State::Fault {
                continue;
            }
            match d.plan.protocol {
                ProtocolPlan::AkMit(_) => d.error = code.min(255) as u8,
                ProtocolPlan::Cia402(_) => {
                    d.state = State::Fault;
                    d.error = 1;
                    d.emcy = Some(Emcy {
                        code,
                        register: 0x01,
                        vendor: [0; 5],
                    });
                }
            }
        }
    }

    fn watchdogs(&mut self, now_ns: u64) {
        for d in &mut self.drives {
            if let (ProtocolPlan::Cia402(_), Some((_, ms))) = (d.plan.protocol, d.hb_consumer) {
                let Some(last) = d.last_host_hb_ns else {
                    continue;
                };
                let lost = now_ns.saturating_sub(last) > u64::from(ms) * 1_000_000;
                if lost && d.state == State::OperationEnabled {
                    d.state = match d.abort_option {
                        2 => State::SwitchOnDisabled,
                        3 => State::QuickStopActive,
                        _ => State::Fault,
                    };
                    d.emcy = Some(Emcy {
                        code: 0x8130,
                        register: 0x11,
                        vendor: [0; 5],
                    });
                }
            }
        }
    }
}

impl<B: Bus> DriveEmulator<B> {
    /// The first half of a tick (`receive`, or [`Bus::stage`] before it): the injected faults
    /// and the drives' watchdogs, the sensors' frames of the last node state queued, and each
    /// drive's torque handed to its node.
    fn hand_commands(&mut self, now_ns: u64) {
        self.inject(now_ns);
        self.watchdogs(now_ns);
        // The sensors' frames of the last node state, a tick after it as the drives' replies
        // to it (a sensor and its drive sample the same instant; neither is read earlier).
        for j in 0..self.drives.len() {
            for k in 0..2 {
                if let Some(f) = self.drives[j].sensor_out[k].take() {
                    self.push(f);
                }
            }
        }
        for j in 0..self.drives.len() {
            let (mode, torque_nm) = self.drives[j].node_command(now_ns);
            let d = &mut self.drives[j];
            d.counter = d.counter.next();
            let Some(joint) = self.joints.get(j).and_then(|&g| Joint::new(g)) else {
                continue;
            };
            let cmd = Message::Command(Command {
                joint,
                mode,
                torque_nm,
            });
            if let Ok(enc) = cmd.encode(d.counter) {
                let _ = self.nodes.send(now_ns, &enc.frame);
            }
        }
    }
}

/// The CiA 402 state after a controlword (CiA 402-2 fig. 30, the transitions a host uses).
fn transition(s: State, cw: u16) -> State {
    use State as S;
    if s == S::Fault {
        return if cw & 0x80 != 0 {
            S::SwitchOnDisabled
        } else {
            S::Fault
        };
    }
    let low = cw & 0x0F;
    if low & 0x02 == 0 {
        return S::SwitchOnDisabled; // disable voltage
    }
    if low & 0x04 == 0 {
        // quick stop
        return match s {
            S::OperationEnabled | S::QuickStopActive => S::QuickStopActive,
            _ => S::SwitchOnDisabled,
        };
    }
    if s == S::QuickStopActive {
        return s;
    }
    match low {
        0x06 | 0x0E => S::ReadyToSwitchOn,
        0x07 => match s {
            S::ReadyToSwitchOn | S::SwitchedOn | S::OperationEnabled => S::SwitchedOn,
            _ => s,
        },
        0x0F => match s {
            S::SwitchedOn | S::OperationEnabled => S::OperationEnabled,
            S::ReadyToSwitchOn => S::SwitchedOn,
            _ => s,
        },
        _ => s,
    }
}

fn statusword(s: State) -> u16 {
    match s {
        State::NotReadyToSwitchOn => 0x0000,
        State::SwitchOnDisabled => 0x0040,
        State::ReadyToSwitchOn => 0x0021,
        State::SwitchedOn => 0x0023,
        State::OperationEnabled => 0x0027,
        State::QuickStopActive => 0x0007,
        State::FaultReactionActive => 0x000F,
        State::Fault | State::Unknown => 0x0008,
    }
}

impl Emu {
    fn sign(&self) -> f64 {
        if self.plan.invert {
            -1.0
        } else {
            1.0
        }
    }

    /// The drive's own position (before its zero), rad.
    fn raw_angle(&self) -> f64 {
        self.sign() * (self.angle + self.plan.zero_offset_rad)
    }

    fn sdo(&mut self, req: SdoRequest) -> SdoResponse {
        match req {
            SdoRequest::Upload { index, subindex } => match (index, subindex) {
                (0x6076, 0) => SdoResponse::Uploaded {
                    index,
                    subindex,
                    data: CIA402_RATED_MNM.to_le_bytes(),
                    len: 4,
                },
                _ => SdoResponse::Abort {
                    index,
                    subindex,
                    code: AbortCode::from_u32(0x0602_0000),
                },
            },
            SdoRequest::Download {
                index,
                subindex,
                data,
                ..
            } => {
                let v = u32::from_le_bytes(data);
                match index {
                    0x6060 if data[0] as i8 != cia402::MODE_CST => {
                        return SdoResponse::Abort {
                            index,
                            subindex,
                            code: AbortCode::from_u32(0x0609_0030),
                        }
                    }
                    0x1016 => self.hb_consumer = Some(((v >> 16) as u8, v as u16)),
                    0x6007 => self.abort_option = v as u16 as i16,
                    0x6060 | 0x60C2 | 0x1400 | 0x1600 | 0x1800 | 0x1801 | 0x1A00 | 0x1A01 => {}
                    _ => {
                        return SdoResponse::Abort {
                            index,
                            subindex,
                            code: AbortCode::from_u32(0x0602_0000),
                        }
                    }
                }
                SdoResponse::DownloadDone { index, subindex }
            }
        }
    }

    /// The AK reply to a frame: the drive's state now.
    fn ak_reply(&self) -> Option<Frame> {
        let ProtocolPlan::AkMit(a) = self.plan.protocol else {
            return None;
        };
        // An injected current shows as the torque it gives (the codec turns torque into the
        // current field for current firmware).
        let torque_nm = match (self.current_a, self.plan.current) {
            (Some(amps), CurrentPlan::PerNm(k)) => amps / k,
            (Some(amps), CurrentPlan::Reported) => match a.codec.firmware() {
                Firmware::Current {
                    torque_constant_nm_per_a: kt,
                } => amps * kt,
                Firmware::Torque => self.torque_nm,
            },
            _ => self.torque_nm,
        };
        let temperature = self
            .temperature_c
            .map_or(TEMPERATURE_C, |c| c.round().clamp(0.0, 255.0) as u8);
        let reply = MitReply {
            drive_id: a.codec.can_id() as u8,
            position_rad: self.raw_angle() - self.zero,
            velocity_rad_s: self.sign() * self.velocity,
            torque_nm,
            current_a: None,
            temperature_c: Some(temperature),
            error_code: Some(self.error),
        };
        a.codec.encode_reply(AK_REPLY_ID, &reply).ok()
    }

    /// TPDO2 and TPDO1 at a SYNC (TPDO2 first: the host takes a state at TPDO1).
    fn tpdos(&self) -> Option<(Frame, Frame)> {
        let ProtocolPlan::Cia402(c) = self.plan.protocol else {
            return None;
        };
        let s = self.scaling?;
        let node: NodeId = c.startup.node;
        let vel = self.sign() * self.velocity;
        let motor_rev_s = vel / std::f64::consts::TAU * c.gear_ratio;
        let velocity_raw = match c.velocity {
            cia402::VelocityUnit::Rpm => motor_rev_s * 60.0,
            cia402::VelocityUnit::IncrementsPerSecond => motor_rev_s * c.increments_per_rev,
        };
        let t1 = Tpdo1 {
            statusword: statusword(self.state),
            position_inc: s.increments(self.raw_angle()),
        }
        .encode(node);
        let torque_pm = match (self.current_a, self.plan.current) {
            (Some(amps), CurrentPlan::PerPermille(k)) => {
                (amps / k).round().clamp(0.0, f64::from(i16::MAX)) as i16
            }
            _ => s.target_torque_pm(self.torque_nm, i16::MAX).unwrap_or(0),
        };
        let t2 = Tpdo2 {
            velocity_raw: velocity_raw.round() as i32,
            torque_pm,
        }
        .encode(node);
        Some((t2, t1))
    }

    /// This tick's command to the simulated node: mode and joint torque.
    fn node_command(&mut self, now_ns: u64) -> (Mode, f64) {
        match self.plan.protocol {
            ProtocolPlan::AkMit(a) => {
                let timed_out = now_ns.saturating_sub(self.last_cmd_ns) > AK_CAN_TIMEOUT_NS;
                if !self.motor_mode || self.error != 0 || timed_out {
                    self.torque_nm = 0.0;
                    return (Mode::Disabled, 0.0);
                }
                let p = self.raw_angle() - self.zero;
                let v = self.sign() * self.velocity;
                let c = self.cmd;
                let tau = c.kp_nm_per_rad * (c.position_rad - p)
                    + c.kd_nm_s_per_rad * (c.velocity_rad_s - v)
                    + c.torque_ff_nm;
                // The drive's own limit: its torque range (the current it can drive). With
                // kp = kd = 0 the feed-forward is already inside it.
                let limit = match a.codec.firmware() {
                    Firmware::Torque => a.codec.ranges().torque.max,
                    Firmware::Current {
                        torque_constant_nm_per_a,
                    } => a.codec.ranges().torque.max * torque_constant_nm_per_a,
                };
                let tau = tau.clamp(-limit, limit);
                self.torque_nm = tau;
                (Mode::Torque, self.sign() * tau)
            }
            ProtocolPlan::Cia402(_) => match (self.state, &self.scaling) {
                (State::OperationEnabled, Some(s)) => {
                    self.torque_nm = s.torque_nm(self.target_pm);
                    (Mode::Torque, self.sign() * self.torque_nm)
                }
                (State::QuickStopActive, _) => {
                    self.torque_nm = 0.0;
                    (Mode::SafeDamping, 0.0)
                }
                _ => {
                    self.torque_nm = 0.0;
                    (Mode::Disabled, 0.0)
                }
            },
        }
    }
}

impl<B: Bus> Bus for DriveEmulator<B> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        if self.bus_off_at.is_some_and(|at| now_ns >= at) {
            return Err(BusError::BusOff);
        }
        if self.staged_at.take() != Some(now_ns) {
            self.hand_commands(now_ns);
        }
        for d in &mut self.drives {
            if let Some(n) = &mut d.ticks_enabled {
                *n = n.saturating_add(1);
            }
        }
        // A drive answers from its encoder: with a new node state, or again at the same
        // instant (start-up exchanges many frames at one simulated time).
        for d in &mut self.drives {
            d.have_state = d.last_state_ns == Some(now_ns);
        }
        loop {
            let n = self.nodes.receive(now_ns, &mut self.rx)?;
            for i in 0..n {
                let f = self.rx[i];
                match protocol::decode(&f) {
                    Ok(Message::State(st)) => {
                        let local = self.local(st.joint.index());
                        let Some(d) = local.and_then(|j| self.drives.get_mut(j)) else {
                            continue;
                        };
                        d.angle = st.angle_rad;
                        d.velocity = st.velocity_rad_s;
                        d.have_state = true;
                        d.last_state_ns = Some(now_ns);
                        // The strap sensor beside the drive: a sensor node sends the node's
                        // state (its PilotAngle is read), a DBC inclinometer its own frame.
                        d.sensor_out[0] = match d.plan.sensors.strap {
                            StrapPlan::Node => Some(f),
                            StrapPlan::Dbc(p) => Some(p.frame(st.pilot_angle_rad)),
                            StrapPlan::Joint => None,
                        };
                    }
                    Ok(Message::GaitEvent(ev)) if ev.kind == GaitEventKind::HeelStrike => {
                        let foot = usize::from(ev.foot.index());
                        let heel = self
                            .drives
                            .iter()
                            .map(|d| (d.plan.sensors.foot, d.plan.sensors.heel))
                            .find(|(ft, h)| *ft == ev.foot && *h != HeelPlan::None);
                        match heel {
                            Some((_, HeelPlan::Node)) => self.push(f),
                            Some((_, HeelPlan::Dbc(_))) => {
                                self.contact_until_ns[foot] = now_ns + SHOE_CONTACT_NS
                            }
                            _ => {}
                        }
                    }
                    _ => {}
                }
            }
            if n < self.rx.len() {
                break;
            }
        }
        // The DBC shoes send every tick: the force of a loaded heel after a strike, else 0.
        for j in 0..self.drives.len() {
            let d = &mut self.drives[j];
            if let (HeelPlan::Dbc(p), true) = (d.plan.sensors.heel, d.have_state) {
                let foot = usize::from(d.plan.sensors.foot.index());
                let force = if now_ns < self.contact_until_ns[foot] {
                    SHOE_LOADED_N
                } else {
                    0.0
                };
                d.sensor_out[1] = Some(p.frame(force));
            }
        }
        for j in 0..self.drives.len() {
            let d = &mut self.drives[j];
            let mut frames = [Frame::default(); 33];
            let mut k = 0;
            if let Some(e) = d.emcy.take() {
                if let ProtocolPlan::Cia402(c) = d.plan.protocol {
                    frames[k] = e.encode(c.startup.node);
                    k += 1;
                }
            }
            if d.have_state {
                // Frames that came before the drive had a state (the first ones) are answered
                // now; later ones were answered as they came (`send`).
                if d.replies_due > 0 {
                    let times = d.replies_due.min(16) as usize;
                    d.replies_due = 0;
                    if let Some(f) = d.ak_reply() {
                        for _ in 0..times {
                            frames[k] = f;
                            k += 1;
                        }
                    }
                }
                if d.sync_due > 0 {
                    let times = d.sync_due.min(16) as usize;
                    d.sync_due = 0;
                    if let Some((t2, t1)) = d.tpdos() {
                        for _ in 0..times {
                            frames[k] = t2;
                            frames[k + 1] = t1;
                            k += 2;
                        }
                    }
                }
            } else {
                // A silent drive answers nothing.
                d.replies_due = 0;
                d.sync_due = 0;
            }
            for f in &frames[..k] {
                self.push(*f);
            }
        }
        Ok(self.drain(out))
    }

    fn stage(&mut self, now_ns: u64) {
        if self.bus_off_at.is_some_and(|at| now_ns >= at) {
            return;
        }
        self.hand_commands(now_ns);
        self.staged_at = Some(now_ns);
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        if self.bus_off_at.is_some_and(|at| now_ns >= at) {
            return Err(BusError::BusOff);
        }
        let mut claimed = false;
        for j in 0..self.drives.len() {
            let c = match self.drives[j].plan.protocol {
                ProtocolPlan::AkMit(_) => self.on_ak(j, now_ns, frame),
                ProtocolPlan::Cia402(_) => self.on_cia(j, now_ns, frame),
            };
            claimed |= c;
            if c {
                break;
            }
        }
        let broadcast = matches!(frame.can_id(), 0x000 | 0x080) || frame.can_id() >= 0x700;
        if !claimed && !broadcast {
            self.unexpected += 1;
        }
        Ok(())
    }
}

/// The side of `sim-nodes --drive`'s bridge (`runtime::bridge`): the drives' start-up seen.
impl<B: Bus> Side for DriveEmulator<B> {
    fn take_start_up(&mut self) -> bool {
        std::mem::take(&mut self.start_up_seen)
    }

    /// The replies queued as frames came (`send`: AK replies, TPDOs at a SYNC, SDO responses);
    /// between ticks nothing else is queued (a tick's `receive` hands out everything).
    fn take_replies(&mut self, out: &mut [Frame]) -> usize {
        self.drain(out)
    }
}

impl<B: Bus> DriveEmulator<B> {
    /// Hands out the queued frames, oldest first, as many as fit in `out`.
    fn drain(&mut self, out: &mut [Frame]) -> usize {
        let n = self.nout.min(out.len());
        out[..n].copy_from_slice(&self.out[..n]);
        self.out.copy_within(n..self.nout, 0);
        self.nout -= n;
        n
    }
}
