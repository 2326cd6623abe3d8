//! The drive layer of `run`: between the controller and the bus, one drive task per joint that
//! turns the controller's torque commands into the drive's frames and the drive's replies into
//! joint state.
//!
//! The controller keeps speaking the node protocol ([`crate::can::protocol`]) and never learns
//! which drive is behind its bus, nor whether it is simulated: [`DriveBus`] is a [`Bus`] for
//! the controller over another [`Bus`] (the field bus, or a simulated drive). A node-protocol
//! `Command` from the controller becomes, per joint,
//!
//! - **`ak-mit`** (CubeMars AK, [`super::ak_mit`]): an MIT-mode frame. Torque-only by default
//!   (kp = kd = 0, the feed-forward field carries the torque): the paper's low level
//!   (`control::lowlevel`) closes the loop on the host at the control rate with the gains the
//!   experiments were tuned with, and the safety supervisor sees every torque that reaches the
//!   joint. With `mode: "drive-pd"` the controller's reference for the command
//!   ([`Bus::reference`], the same tick) becomes p_des, v_des, the drive's gains kp, kd, and
//!   the rest of the command t_ff (`control::lowlevel::drive_pd`); a command without this
//!   tick's reference is sent torque-only. The reply's torque beyond 1.1 × τ_max and a
//!   reference outside the model's ranges are faults. The safe state is damping (kp = 0, kd =
//!   `damping_nms_per_rad`) while the drive is healthy: the joint is braked but back-drivable,
//!   as the node protocol's safe mode; after a drive fault the task sends exit motor mode once
//!   and nothing more (a faulted drive is not trusted to damp);
//! - **`cia402`** (CANopen CST, [`super::cia402`]): RPDO1 (controlword from the state machine,
//!   target torque in ‰ of the rated torque) and, after the last joint, one SYNC; the host's
//!   heartbeat every [`HOST_HEARTBEAT_NS`]. The safe state is quick stop; the drive's heartbeat
//!   consumer with abort-connection option 3 (quick stop) makes the drive stop by itself when
//!   the host goes silent.
//!
//! Each reply becomes a node-protocol `State` frame (E2E-protected, with its own alive counter)
//! and, while the drive is up, a `Heartbeat` every 100 ms, so that the controller's checks
//! (watchdog, start-up, limits, plausibility) apply unchanged. A drive has no strap sensor: the
//! state's pilot angle is the joint angle (no interaction measured) until the pilot's sensors
//! are wired as devices of their own.
//!
//! Faults ([`DriveFault`]: a silent drive, an error code, an EMCY, over-temperature, a CiA 402
//! drive that left operation enabled) are found in [`DriveBus::prepare`], which the runtime
//! calls before each controller tick and which latches them into the supervisor as
//! `SafeReason::Drive` in the same tick.
//!
//! Start-up ([`DriveBus::start_up`]: enter motor mode, optional set-zero; NMT, the SDO
//! sequence, enable through the state machine) happens before the first control tick; the
//! soft start is the controller's torque ramp (`safety.ramp_in_s`) from the first tick at
//! which every drive is up. [`DriveBus::shutdown`] ends a run (AK: exit motor mode; CiA 402:
//! disable voltage). Nothing in [`Bus::receive`], [`Bus::send`] or [`DriveBus::prepare`]
//! allocates.

use super::ak_mit::{AkCodec, AkFault, AkMode, MitCommand};
use super::cia402::{
    self, Controlword, Emcy, Enabler, NmtCommand, NmtState, NodeId, Scaling, SdoRequest,
    SdoResponse, StartupConfig, Target, Tpdo1, Tpdo2,
};
use crate::can::protocol::{
    self, Foot, GaitEvent, GaitEventKind, Heartbeat, Joint, Message, Mode, Node, NodeState, State,
    StatusFlags,
};
use crate::can::{AliveCounter, Bus, BusError, DriveReference, Frame};
use crate::control::tap::{Tapped, TAP_CAPACITY};
use crate::runtime::Clock;
use crate::sensor::{Claimed, SensorKind, SensorPlan, SensorState};

/// The CAN id AK replies come on: the drives' master id, set to 0 with CubeMars' tool.
pub const AK_REPLY_ID: u16 = 0x000;
/// Most drives on one drive bus.
pub const MAX_DRIVES: usize = 4;
/// The host's CANopen heartbeat period, ns.
pub const HOST_HEARTBEAT_NS: u64 = 20_000_000;
/// Period of the synthesized node heartbeats, ns.
pub const NODE_HEARTBEAT_NS: u64 = 100_000_000;
/// Frames read from the drive bus per tick at most.
pub const RX_BATCH: usize = 64;
/// How often start-up looks for an answer, ns.
pub const STARTUP_POLL_NS: u64 = 1_000_000;

/// Why a drive put the joint into the safe state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveFault {
    /// No reply for longer than the drive's timeout.
    Timeout {
        /// Time since the last reply, ms.
        silent_ms: u32,
    },
    /// An AK reply's error code (byte 7).
    ErrorCode {
        /// The code (1 over-temperature, 2 over-current, … see `schemas/drives.md`).
        code: u8,
    },
    /// The reported temperature is above the configured limit.
    OverTemperature {
        /// The reading, °C.
        celsius: f64,
        /// The limit, °C.
        limit: f64,
    },
    /// A CiA 402 emergency message with an error code.
    Emcy {
        /// The EMCY error code (CiA 301).
        code: u16,
        /// The error register 0x1001.
        register: u8,
    },
    /// A CiA 402 drive left operation enabled on its own (fault, quick stop, disabled).
    StateLost {
        /// Its statusword.
        statusword: u16,
    },
    /// The drive's current (reported, or derived from its torque) is above the configured
    /// limit.
    OverCurrent {
        /// The current, A.
        amps: f64,
        /// The limit, A.
        limit: f64,
    },
    /// The drives' bus is off (the CAN controller left the bus after transmit errors, or the
    /// interface went away): no drive hears the host.
    BusOff,
    /// A pilot-side sensor of the joint (`sensor`) sent nothing for longer than the drive's
    /// timeout.
    SensorSilent {
        /// Which.
        sensor: SensorKind,
        /// Time since its last frame, ms.
        silent_ms: u32,
    },
    /// AK `drive-pd`: the drive reports more torque than the joint's limit (its own PD,
    /// between the host's samples, is not bounded by the host's saturation).
    TorqueAboveLimit {
        /// The reported torque, N·m (joint side).
        torque_nm: f64,
        /// The joint's τ_max, N·m.
        limit_nm: f64,
    },
    /// AK `drive-pd`: the reference to send lies outside the model's position or velocity
    /// range (packed, it would be clamped into another reference).
    ReferenceOutOfRange {
        /// p_des, rad (drive side).
        position_rad: f64,
        /// v_des, rad/s (drive side).
        velocity_rad_s: f64,
    },
}

impl DriveFault {
    /// The `/safety/event` kind. The kinds are an enum of the session's schema, embedded in
    /// every session: the newer faults use the nearest existing kind (their `reason` says which
    /// it was) so that sessions of the default set-up stay byte for byte as they were — an
    /// over-current is a `drive_error` (as the AK's own over-current code 2), a bus-off a
    /// `link_errors`, a silent pilot sensor a `pilot_sensor`.
    pub fn kind(&self) -> &'static str {
        match self {
            DriveFault::Timeout { .. } => "drive_timeout",
            DriveFault::ErrorCode { .. } => "drive_error",
            DriveFault::OverTemperature { .. } => "drive_over_temperature",
            DriveFault::Emcy { .. } => "drive_emcy",
            DriveFault::StateLost { .. } => "drive_state",
            DriveFault::SensorSilent { .. } => "pilot_sensor",
            DriveFault::OverCurrent { .. } => "drive_error",
            DriveFault::TorqueAboveLimit { .. } => "drive_error",
            DriveFault::ReferenceOutOfRange { .. } => "drive_error",
            DriveFault::BusOff => "link_errors",
        }
    }
}

impl std::fmt::Display for DriveFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            DriveFault::Timeout { silent_ms } => {
                write!(f, "the drive sent no reply for {silent_ms} ms")
            }
            DriveFault::ErrorCode { code } => {
                let what = match AkFault::from_code(code) {
                    Some(AkFault::OverTemperature) => "over-temperature",
                    Some(AkFault::OverCurrent) => "over-current",
                    Some(AkFault::OverVoltage) => "over-voltage",
                    Some(AkFault::UnderVoltage) => "under-voltage",
                    Some(AkFault::Encoder) => "encoder",
                    Some(AkFault::PhaseCurrentUnbalance) => "phase-current unbalance",
                    _ => "unknown",
                };
                write!(f, "the drive reports error code {code} ({what})")
            }
            DriveFault::OverTemperature { celsius, limit } => write!(
                f,
                "the drive is at {celsius:.0} °C, above its {limit:.0} °C limit"
            ),
            DriveFault::Emcy { code, register } => write!(
                f,
                "the drive sent EMCY 0x{code:04X} (error register 0x{register:02X})"
            ),
            DriveFault::StateLost { statusword } => write!(
                f,
                "the drive left operation enabled (statusword 0x{statusword:04X}, {:?})",
                cia402::State::from_statusword(statusword)
            ),
            DriveFault::OverCurrent { amps, limit } => write!(
                f,
                "the drive draws {amps:.1} A, above its {limit:.1} A limit"
            ),
            DriveFault::BusOff => write!(f, "the drives' CAN bus is off"),
            DriveFault::TorqueAboveLimit {
                torque_nm,
                limit_nm,
            } => write!(
                f,
                "the drive reports {torque_nm:.1} N·m, beyond the joint's {limit_nm:.1} N·m limit (drive-pd)"
            ),
            DriveFault::ReferenceOutOfRange {
                position_rad,
                velocity_rad_s,
            } => write!(
                f,
                "the reference p_des {position_rad:.3} rad, v_des {velocity_rad_s:.3} rad/s is outside the drive model's ranges (drive-pd)"
            ),
            DriveFault::SensorSilent { sensor, silent_ms } => write!(
                f,
                "the pilot's {} sent nothing for {silent_ms} ms",
                sensor.name()
            ),
        }
    }
}

/// Which drive protocol, for messages and the load check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveKind {
    /// CubeMars AK in MIT mode.
    AkMit,
    /// CANopen CiA 402 in CST.
    Cia402,
}

impl DriveKind {
    /// The name in configurations and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            DriveKind::AkMit => "ak-mit",
            DriveKind::Cia402 => "cia402",
        }
    }
}

/// An AK drive's plan, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AkPlan {
    /// The codec (id, model ranges, firmware).
    pub codec: AkCodec,
    /// Safe-state damping sent as kd with kp = 0, N·m·s/rad.
    pub damping_nms_per_rad: f64,
    /// Send set-zero at start (the joint's position then is its zero).
    pub set_zero: bool,
    /// Torque only, or the drive's own PD (`super::ak_mit::AkMode`).
    pub mode: AkMode,
}

/// A CiA 402 drive's plan, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cia402Plan {
    /// Its start-up settings (node, host, period, heartbeat consumer, abort option).
    pub startup: StartupConfig,
    /// Encoder increments per motor revolution.
    pub increments_per_rev: f64,
    /// Motor turns per joint turn.
    pub gear_ratio: f64,
    /// Unit of velocity actual.
    pub velocity: cia402::VelocityUnit,
    /// Rated torque, N·m (None: read 0x6076 at start).
    pub rated_torque_nm: Option<f64>,
    /// Target torque limit, ‰ of the rated torque.
    pub torque_limit_pm: i16,
}

/// One joint's drive, validated: the protocol's part and what every drive has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrivePlan {
    /// The protocol and its settings.
    pub protocol: ProtocolPlan,
    /// The pilot's sensors beside the drive (`sensor`).
    pub sensors: SensorPlan,
    /// No reply for this long is a [`DriveFault::Timeout`], ns.
    pub timeout_ns: u64,
    /// A temperature above this is [`DriveFault::OverTemperature`], °C.
    pub max_temperature_c: f64,
    /// A current above this is [`DriveFault::OverCurrent`], A (None: not checked).
    pub max_current_a: Option<f64>,
    /// How the current is known from a reply.
    pub current: CurrentPlan,
    /// Joint angle = sign · drive angle − zero offset, rad.
    pub zero_offset_rad: f64,
    /// The drive turns the other way than the joint's flexion.
    pub invert: bool,
}

/// How a drive's current is known from its replies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CurrentPlan {
    /// Not known (no limit configured).
    Unknown,
    /// The reply carries it (AK current firmware).
    Reported,
    /// |torque| · this (AK torque firmware: 1 / the torque constant at the output shaft), A/(N·m).
    PerNm(f64),
    /// |target-torque ‰| · this (CiA 402: rated current 0x6075 / 1000; current ∝ torque), A/‰.
    PerPermille(f64),
}

/// The protocol part of a [`DrivePlan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProtocolPlan {
    /// See [`AkPlan`].
    AkMit(AkPlan),
    /// See [`Cia402Plan`].
    Cia402(Cia402Plan),
}

impl DrivePlan {
    /// The protocol.
    pub fn kind(&self) -> DriveKind {
        match self.protocol {
            ProtocolPlan::AkMit(_) => DriveKind::AkMit,
            ProtocolPlan::Cia402(_) => DriveKind::Cia402,
        }
    }
    /// The drive's id (AK: its command id; CiA 402: its node id).
    pub fn id(&self) -> u16 {
        match self.protocol {
            ProtocolPlan::AkMit(a) => a.codec.can_id(),
            ProtocolPlan::Cia402(c) => u16::from(c.startup.node.get()),
        }
    }

    /// Whether frames with `id` are this drive's (or its protocol's broadcasts).
    pub fn claims(&self, id: u16) -> bool {
        match self.protocol {
            ProtocolPlan::AkMit(a) => id == a.codec.can_id() || id == 0x000,
            ProtocolPlan::Cia402(c) => {
                let n = u16::from(c.startup.node.get());
                let host = u16::from(c.startup.host.get());
                id == cia402::NMT_ID
                    || id == cia402::SYNC_ID
                    || id == 0x700 + host
                    || (id & 0x7F == n && (0x080..=0x700).contains(&(id & !0x7F)))
            }
        }
    }

    fn sign(&self) -> f64 {
        if self.invert {
            -1.0
        } else {
            1.0
        }
    }
}

/// Why the drives did not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveStartError {
    /// No answer in time.
    #[error("joint {joint} ({kind} id {id}): no answer to {what} within {ms} ms")]
    Silent {
        joint: usize,
        kind: &'static str,
        id: u16,
        what: &'static str,
        ms: u64,
    },
    /// An SDO was refused.
    #[error("joint {joint} (cia402 node {node}): SDO 0x{index:04X}:{subindex:02X} ({why}) refused: {abort}")]
    Sdo {
        joint: usize,
        node: u8,
        index: u16,
        subindex: u8,
        why: &'static str,
        abort: String,
    },
    /// The drive reported a fault at start.
    #[error("joint {joint} ({kind} id {id}) at start: {fault}")]
    Fault {
        joint: usize,
        kind: &'static str,
        id: u16,
        fault: DriveFault,
    },
    /// A value read at start is unusable.
    #[error("joint {joint}: {what}")]
    Bad { joint: usize, what: String },
    /// A joint stands outside its angle limits once its drive is up: the run does not start.
    #[error("joint {joint} (`{name}`) is at {angle_deg:.1}° after the drives started, outside its limits {min_deg:.1}°..{max_deg:.1}° (safety.angle_min_rad / angle_max_rad; check zero_offset_rad and invert, or move the joint)")]
    OutsideLimits {
        joint: usize,
        name: String,
        angle_deg: f64,
        min_deg: f64,
        max_deg: f64,
    },
    /// The bus failed.
    #[error("the drive bus: {0}")]
    Bus(String),
}

impl DriveStartError {
    /// The same error with the bus's joint index `j` replaced by `map[j]` (the platform's
    /// joint index of a bus that carries some of the joints).
    fn on_joints(mut self, map: &[u8]) -> Self {
        match &mut self {
            DriveStartError::Silent { joint, .. }
            | DriveStartError::Sdo { joint, .. }
            | DriveStartError::Fault { joint, .. }
            | DriveStartError::Bad { joint, .. }
            | DriveStartError::OutsideLimits { joint, .. } => {
                *joint = map.get(*joint).map_or(*joint, |&g| usize::from(g));
            }
            DriveStartError::Bus(_) => {}
        }
        self
    }
}

/// The latest reading of a drive, in joint coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveReading {
    /// Joint angle, rad.
    pub angle_rad: f64,
    /// Joint velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Torque the drive reports, N·m.
    pub torque_nm: f64,
    /// Temperature, °C, where the drive reports it.
    pub temperature_c: Option<f64>,
    /// Current, A, where it is known (`CurrentPlan`).
    pub current_a: Option<f64>,
}

/// Counts of a drive bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveCounts {
    /// Replies used (AK replies, TPDO1s).
    pub replies: u64,
    /// Frames on the drive bus no drive claimed.
    pub unclaimed: u64,
    /// Frames of a drive that failed to decode.
    pub bad: u64,
    /// Frames the drive bus refused.
    pub tx_errors: u64,
    /// Receive errors.
    pub rx_errors: u64,
    /// Commands from the controller that were not a command of a configured joint.
    pub unexpected_commands: u64,
    /// Wire frames `--log-can` had no room for (between two drains).
    pub wire_dropped: u64,
}

struct Task {
    plan: DrivePlan,
    sensor: SensorState,
    /// CiA 402 scaling (fixed at start once the rated torque is known).
    scaling: Option<Scaling>,
    enabler: Enabler,
    statusword: u16,
    /// Raw velocity and torque of the last TPDO2.
    tpdo2: Tpdo2,
    reading: DriveReading,
    fresh: bool,
    last_reply_ns: Option<u64>,
    fault: Option<DriveFault>,
    reported: bool,
    exit_sent: bool,
    counter: AliveCounter,
    hb_counter: AliveCounter,
    next_hb_ns: u64,
    started_ns: Option<u64>,
    /// The controller's reference for this tick's command (AK drive-pd) and when it came.
    reference: Option<(u64, DriveReference)>,
}

impl Task {
    fn new(plan: DrivePlan) -> Self {
        Self {
            plan,
            sensor: SensorState::new(plan.sensors),
            scaling: None,
            enabler: Enabler::new(Target::Enabled),
            statusword: 0,
            tpdo2: Tpdo2 {
                velocity_raw: 0,
                torque_pm: 0,
            },
            reading: DriveReading::default(),
            fresh: false,
            last_reply_ns: None,
            fault: None,
            reported: false,
            exit_sent: false,
            counter: AliveCounter::new(0).expect("0 is a valid alive counter"),
            hb_counter: AliveCounter::new(0).expect("0 is a valid alive counter"),
            next_hb_ns: 0,
            started_ns: None,
            reference: None,
        }
    }

    fn id(&self) -> u16 {
        match self.plan.protocol {
            ProtocolPlan::AkMit(a) => a.codec.can_id(),
            ProtocolPlan::Cia402(c) => u16::from(c.startup.node.get()),
        }
    }

    fn set_fault(&mut self, f: DriveFault) {
        if self.fault.is_none() {
            self.fault = Some(f);
        }
    }

    /// Offers a frame; true when it was this drive's.
    fn on_frame(&mut self, now_ns: u64, f: &Frame, counts: &mut DriveCounts) -> bool {
        let sign = self.plan.sign();
        match self.plan.protocol {
            ProtocolPlan::AkMit(a) => {
                // Replies come on the master id (0x000, docs/field.md), the drive's id in byte 0:
                // an 8-byte frame of another device whose first byte happens to be the id is
                // not a reply.
                if f.can_id() != AK_REPLY_ID || (f.len() != 6 && f.len() != 8) {
                    return false;
                }
                match a.codec.decode_reply(f) {
                    Ok(Some(r)) => {
                        self.reading = DriveReading {
                            angle_rad: sign * r.position_rad - self.plan.zero_offset_rad,
                            velocity_rad_s: sign * r.velocity_rad_s,
                            torque_nm: sign * r.torque_nm,
                            temperature_c: r.temperature_c.map(f64::from),
                            current_a: match self.plan.current {
                                CurrentPlan::Reported => r.current_a.map(f64::abs),
                                CurrentPlan::PerNm(k) => Some(r.torque_nm.abs() * k),
                                _ => None,
                            },
                        };
                        if let Some(code) = r.error_code.filter(|&c| c != 0) {
                            self.set_fault(DriveFault::ErrorCode { code });
                        }
                        if let Some(f) = super::ak_mit::drive_pd_torque_check(
                            a.mode,
                            self.reading.torque_nm,
                            self.reference.map(|(_, r)| r.torque_limit_nm),
                        ) {
                            self.set_fault(f);
                        }
                        self.reply(now_ns, counts);
                        true
                    }
                    Ok(None) => false,
                    Err(_) => {
                        counts.bad += 1;
                        true
                    }
                }
            }
            ProtocolPlan::Cia402(c) => {
                let node = c.startup.node;
                let id = f.can_id();
                if id == node.tpdo1_id() {
                    match Tpdo1::decode(f) {
                        Ok(t) => {
                            self.statusword = t.statusword;
                            if let Some(s) = &self.scaling {
                                self.reading.angle_rad = sign * s.position_rad(t.position_inc)
                                    - self.plan.zero_offset_rad;
                                self.reading.velocity_rad_s =
                                    sign * s.velocity_rad_s(self.tpdo2.velocity_raw);
                                self.reading.torque_nm = sign * s.torque_nm(self.tpdo2.torque_pm);
                            }
                            if let CurrentPlan::PerPermille(k) = self.plan.current {
                                self.reading.current_a =
                                    Some(f64::from(self.tpdo2.torque_pm).abs() * k);
                            }
                            self.reply(now_ns, counts);
                        }
                        Err(_) => counts.bad += 1,
                    }
                    true
                } else if id == node.tpdo2_id() {
                    match Tpdo2::decode(f) {
                        Ok(t) => self.tpdo2 = t,
                        Err(_) => counts.bad += 1,
                    }
                    true
                } else if id == node.emcy_id() {
                    match Emcy::decode(f) {
                        Ok(e) if e.is_error() => self.set_fault(DriveFault::Emcy {
                            code: e.code,
                            register: e.register,
                        }),
                        Ok(_) => {}
                        Err(_) => counts.bad += 1,
                    }
                    true
                } else {
                    // SDO responses and heartbeats of the drive: start-up's business.
                    id == node.sdo_tx_id() || id == node.heartbeat_id()
                }
            }
        }
    }

    fn reply(&mut self, now_ns: u64, counts: &mut DriveCounts) {
        counts.replies += 1;
        self.fresh = true;
        self.last_reply_ns = Some(now_ns);
        if let Some(t) = self.reading.temperature_c {
            if t > self.plan.max_temperature_c {
                self.set_fault(DriveFault::OverTemperature {
                    celsius: t,
                    limit: self.plan.max_temperature_c,
                });
            }
        }
        if let (Some(a), Some(limit)) = (self.reading.current_a, self.plan.max_current_a) {
            if a > limit {
                self.set_fault(DriveFault::OverCurrent { amps: a, limit });
            }
        }
    }

    /// Checks made once per tick, after the replies: timeout, the CiA 402 state.
    fn check(&mut self, now_ns: u64) {
        let started = *self.started_ns.get_or_insert(now_ns);
        let since = self.last_reply_ns.unwrap_or(started);
        let silent = now_ns.saturating_sub(since);
        if silent > self.plan.timeout_ns {
            self.set_fault(DriveFault::Timeout {
                silent_ms: (silent / 1_000_000).min(u64::from(u32::MAX)) as u32,
            });
        }
        if let Some((sensor, silent)) = self.sensor.silent(now_ns, started, self.plan.timeout_ns) {
            self.set_fault(DriveFault::SensorSilent {
                sensor,
                silent_ms: (silent / 1_000_000).min(u64::from(u32::MAX)) as u32,
            });
        }
        if let ProtocolPlan::Cia402(_) = self.plan.protocol {
            if self.enabler.target() == Target::Enabled && self.last_reply_ns.is_some() {
                let st = cia402::State::from_statusword(self.statusword);
                if st != cia402::State::OperationEnabled {
                    self.set_fault(DriveFault::StateLost {
                        statusword: self.statusword,
                    });
                }
            }
        }
    }

    /// The drive frame for the controller's command; `None` when nothing is to be sent.
    fn command(&mut self, now_ns: u64, mode: Mode, torque_nm: f64) -> Option<Frame> {
        let tau = self.plan.sign() * torque_nm;
        match self.plan.protocol {
            ProtocolPlan::AkMit(a) => {
                if self.fault.is_some() {
                    if self.exit_sent {
                        return None;
                    }
                    self.exit_sent = true;
                    return Some(a.codec.exit_motor_mode());
                }
                let cmd = match mode {
                    Mode::Torque => match (a.mode, self.reference) {
                        (AkMode::DrivePd { .. }, Some((at, r))) if at == now_ns => {
                            let c = super::ak_mit::drive_pd_command(
                                a.mode,
                                torque_nm,
                                &r,
                                self.plan.sign(),
                                self.plan.zero_offset_rad,
                            );
                            if !a.codec.ranges().holds_reference(&c) {
                                self.set_fault(DriveFault::ReferenceOutOfRange {
                                    position_rad: c.position_rad,
                                    velocity_rad_s: c.velocity_rad_s,
                                });
                                self.exit_sent = true;
                                return Some(a.codec.exit_motor_mode());
                            }
                            c
                        }
                        _ => MitCommand::torque(tau),
                    },
                    Mode::SafeDamping => MitCommand {
                        kd_nm_s_per_rad: a.damping_nms_per_rad,
                        ..MitCommand::default()
                    },
                    Mode::Disabled => MitCommand::torque(0.0),
                };
                a.codec.encode_command(&cmd).ok()
            }
            ProtocolPlan::Cia402(c) => {
                let scaling = self.scaling?;
                let pm = match mode {
                    Mode::Torque if self.fault.is_none() => scaling
                        .target_torque_pm(tau, c.torque_limit_pm)
                        .unwrap_or(0),
                    _ => 0,
                };
                if self.fault.is_some() || mode == Mode::SafeDamping {
                    self.enabler.set_target(Target::QuickStop);
                }
                let cw = self.enabler.step(self.statusword);
                Some(cia402::rpdo1(c.startup.node, cw, pm))
            }
        }
    }

    /// The node-protocol frames for the controller this tick: a state when a reply came, a
    /// heartbeat every [`NODE_HEARTBEAT_NS`] while the drive answers.
    fn node_frames(&mut self, joint: Joint, now_ns: u64, out: &mut Pending) {
        if !self.fresh {
            return;
        }
        self.fresh = false;
        self.counter = self.counter.next();
        let st = Message::State(State {
            joint,
            angle_rad: self.reading.angle_rad,
            velocity_rad_s: self.reading.velocity_rad_s,
            pilot_angle_rad: self.sensor.pilot_angle(self.reading.angle_rad),
            flags: StatusFlags::CALIBRATED,
        });
        if let Ok(enc) = st.encode(self.counter) {
            out.push(enc.frame);
        }
        if now_ns >= self.next_hb_ns {
            self.next_hb_ns = now_ns + NODE_HEARTBEAT_NS;
            self.hb_counter = self.hb_counter.next();
            let state = if self.fault.is_some() {
                NodeState::Safe
            } else {
                NodeState::Operational
            };
            let hb = Message::Heartbeat(Heartbeat {
                node: Node::Joint(joint),
                state,
                uptime_ms: (now_ns / 1_000_000) as u32,
            });
            if let Ok(enc) = hb.encode(self.hb_counter) {
                out.push(enc.frame);
            }
        }
    }
}

/// Frames waiting for the controller: per drive a state and a heartbeat, per foot a heel strike.
struct Pending {
    frames: [Frame; 2 * MAX_DRIVES + 2],
    len: usize,
    read: usize,
}

impl Pending {
    fn push(&mut self, f: Frame) {
        if self.len < self.frames.len() {
            self.frames[self.len] = f;
            self.len += 1;
        }
    }
}

/// A foot's heel strikes towards the controller, as our shoe would send them.
#[derive(Clone, Copy)]
struct FootOut {
    strike: bool,
    count: u16,
    counter: AliveCounter,
}

impl FootOut {
    fn new() -> Self {
        Self {
            strike: false,
            count: 0,
            counter: AliveCounter::new(0).expect("0 is a valid alive counter"),
        }
    }
}

/// The drive layer: a node-protocol [`Bus`] for the controller over the drives' bus `B`.
pub struct DriveBus<B: Bus> {
    inner: B,
    tasks: Vec<Task>,
    rx: [Frame; RX_BATCH],
    pending: Pending,
    prepared_at: Option<u64>,
    host: Option<NodeId>,
    next_host_hb_ns: u64,
    counts: DriveCounts,
    /// Per foot (left, right): a heel strike to hand to the controller this tick.
    feet: [FootOut; 2],
    /// The drives' bus reported bus-off (or closed).
    bus_off: bool,
    /// The wire's frames for `--log-can` (capacity reserved by [`DriveBus::log_wire`]).
    wire: Vec<Tapped>,
    wire_on: bool,
    /// The platform's joint index of each drive (identity on a bus with every joint).
    joints: [u8; MAX_DRIVES],
}

/// Why a [`DriveBus`] could not be built (`config` reports both with the joints first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DriveBusError {
    /// No drive, or more than [`MAX_DRIVES`].
    #[error("a drive bus has 1 to {} drives, got {got}", MAX_DRIVES)]
    DriveCount {
        /// The drives given.
        got: usize,
    },
    /// Drives of two protocols.
    #[error("a drive bus carries one drive protocol")]
    MixedProtocols,
    /// A joint map that does not give each drive its own joint of the platform.
    #[error("a drive bus's joint map gives {got} joints for {drives} drives, or a joint beyond the protocol's 4 or twice")]
    JointMap {
        /// The joints given.
        got: usize,
        /// The drives.
        drives: usize,
    },
}

impl<B: Bus> DriveBus<B> {
    /// The drives `plans` (joint order) on `inner`. Every plan must be of one protocol (a bus
    /// carries one: `config` checks it with the reason).
    pub fn new(inner: B, plans: &[DrivePlan]) -> Result<Self, DriveBusError> {
        if plans.is_empty() || plans.len() > MAX_DRIVES {
            return Err(DriveBusError::DriveCount { got: plans.len() });
        }
        if plans.iter().any(|p| p.kind() != plans[0].kind()) {
            return Err(DriveBusError::MixedProtocols);
        }
        let host = plans.iter().find_map(|p| match p.protocol {
            ProtocolPlan::Cia402(c) => Some(c.startup.host),
            ProtocolPlan::AkMit(_) => None,
        });
        let tasks = plans
            .iter()
            .map(|&p| {
                let mut t = Task::new(p);
                if let ProtocolPlan::Cia402(c) = p.protocol {
                    t.scaling = c.rated_torque_nm.and_then(|r| {
                        Scaling::new(c.increments_per_rev, c.gear_ratio, r, c.velocity).ok()
                    });
                }
                t
            })
            .collect();
        Ok(Self {
            inner,
            tasks,
            rx: [Frame::default(); RX_BATCH],
            pending: Pending {
                frames: [Frame::default(); 2 * MAX_DRIVES + 2],
                len: 0,
                read: 0,
            },
            prepared_at: None,
            host,
            next_host_hb_ns: 0,
            counts: DriveCounts::default(),
            feet: [FootOut::new(); 2],
            bus_off: false,
            wire: Vec::new(),
            wire_on: false,
            joints: [0, 1, 2, 3],
        })
    }

    /// The same drive bus carrying joints `joints` of the platform (per drive, in `plans`
    /// order): its states, heartbeats and faults name those joints, it takes the commands of
    /// those joints only, and a `Node` strap listens for their `STATE_j`. For a run with one
    /// bus per group of joints (`can::split::SplitBus`).
    pub fn with_joints(mut self, joints: &[usize]) -> Result<Self, DriveBusError> {
        let bad = joints.len() != self.tasks.len()
            || joints
                .iter()
                .any(|&j| j >= usize::from(protocol::MAX_JOINTS))
            || joints
                .iter()
                .enumerate()
                .any(|(i, j)| joints[..i].contains(j));
        if bad {
            return Err(DriveBusError::JointMap {
                got: joints.len(),
                drives: self.tasks.len(),
            });
        }
        for (k, &j) in joints.iter().enumerate() {
            self.joints[k] = j as u8;
        }
        Ok(self)
    }

    /// The platform's joint index of each drive.
    pub fn joints(&self) -> &[u8] {
        &self.joints[..self.tasks.len()]
    }

    /// The drives' bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// Mutable access to the drives' bus.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// The counts so far.
    pub fn counts(&self) -> DriveCounts {
        self.counts
    }

    /// Joint `j`'s latest reading.
    pub fn reading(&self, j: usize) -> Option<DriveReading> {
        self.tasks.get(j).map(|t| t.reading)
    }

    /// Joint `j`'s fault, if it has one.
    pub fn fault(&self, j: usize) -> Option<DriveFault> {
        self.tasks.get(j).and_then(|t| t.fault)
    }

    /// The protocol of the drives.
    pub fn kind(&self) -> DriveKind {
        self.tasks[0].plan.kind()
    }

    fn send_inner(&mut self, now_ns: u64, f: &Frame) {
        self.record(now_ns, true, f);
        match self.inner.send(now_ns, f) {
            Ok(()) => {}
            Err(e) => {
                self.counts.tx_errors += 1;
                self.bus_off |= matches!(e, BusError::BusOff | BusError::Closed);
            }
        }
    }

    fn record(&mut self, t_ns: u64, tx: bool, f: &Frame) {
        if self.wire_on {
            if self.wire.len() < self.wire.capacity() {
                self.wire.push(Tapped {
                    t_ns,
                    tx,
                    frame: *f,
                    bus: 0,
                });
            } else {
                self.counts.wire_dropped += 1;
            }
        }
    }

    /// Records every frame on the drives' bus from now on (`--log-can`), for
    /// [`DriveBus::drain_wire`]; allocates the buffer once, here.
    pub fn log_wire(&mut self) {
        self.wire = Vec::with_capacity(TAP_CAPACITY);
        self.wire_on = true;
    }

    /// Hands every recorded wire frame to `f` and empties the buffer.
    pub fn drain_wire(&mut self, f: &mut dyn FnMut(&Tapped)) {
        self.wire.iter().for_each(&mut *f);
        self.wire.clear();
    }

    /// Reads what the drives sent by `now_ns`, checks each drive, and prepares the controller's
    /// frames for this tick; returns a drive's fault the first time it is seen (joint index
    /// and fault), for the supervisor. Called by the runtime before the controller's tick;
    /// [`Bus::receive`] calls it when nobody did.
    pub fn prepare(&mut self, now_ns: u64) -> Option<(usize, DriveFault)> {
        self.prepared_at = Some(now_ns);
        self.pending.len = 0;
        self.pending.read = 0;
        self.drain(now_ns);
        let mut first = None;
        for (j, t) in self.tasks.iter_mut().enumerate() {
            if self.bus_off {
                t.set_fault(DriveFault::BusOff);
            }
            t.check(now_ns);
            if let (Some(f), false) = (t.fault, t.reported) {
                t.reported = true;
                first = first.or(Some((usize::from(self.joints[j]), f)));
            }
            if t.fresh
                && t.sensor
                    .on_joint(t.reading.angle_rad, t.reading.velocity_rad_s)
            {
                self.feet[usize::from(t.plan.sensors.foot.index())].strike = true;
            }
            let joint = Joint::new(self.joints[j]).expect("at most 4 joints (with_joints)");
            t.node_frames(joint, now_ns, &mut self.pending);
        }
        for (i, foot) in [Foot::Left, Foot::Right].into_iter().enumerate() {
            let out = &mut self.feet[i];
            if !std::mem::take(&mut out.strike) {
                continue;
            }
            out.count = out.count.wrapping_add(1);
            out.counter = out.counter.next();
            let ev = Message::GaitEvent(GaitEvent {
                foot,
                kind: GaitEventKind::HeelStrike,
                count: out.count,
            });
            if let Ok(enc) = ev.encode(out.counter) {
                self.pending.push(enc.frame);
            }
        }
        first
    }

    /// Offers every frame that arrived to the drives.
    fn drain(&mut self, now_ns: u64) -> usize {
        let mut total = 0;
        loop {
            let n = match self.inner.receive(now_ns, &mut self.rx) {
                Ok(n) => n,
                Err(e) => {
                    self.counts.rx_errors += 1;
                    self.bus_off |= matches!(e, BusError::BusOff | BusError::Closed);
                    0
                }
            };
            for i in 0..n {
                let f = self.rx[i];
                self.record(now_ns, false, &f);
                if !self.offer(now_ns, &f) {
                    self.counts.unclaimed += 1;
                }
            }
            total += n;
            if n < self.rx.len() {
                return total;
            }
        }
    }

    /// Offers a frame to the pilot's sensors, then to the drives; true when one took it.
    fn offer(&mut self, now_ns: u64, f: &Frame) -> bool {
        // The pilot's sensors first: an AK reply is recognised by its id and payload only.
        let mut claimed = false;
        for (j, t) in self.tasks.iter_mut().enumerate() {
            match t.sensor.on_frame(now_ns, self.joints[j], f) {
                Claimed::No => {}
                Claimed::Yes => claimed = true,
                Claimed::HeelStrike => {
                    claimed = true;
                    self.feet[usize::from(t.plan.sensors.foot.index())].strike = true;
                }
            }
        }
        if !claimed {
            for t in self.tasks.iter_mut() {
                if t.on_frame(now_ns, f, &mut self.counts) {
                    return true;
                }
            }
        }
        claimed
    }

    /// Sends the host's heartbeat when it is due (CiA 402).
    fn host_heartbeat(&mut self, now_ns: u64) {
        if let Some(host) = self.host {
            if now_ns >= self.next_host_hb_ns {
                self.next_host_hb_ns = now_ns + HOST_HEARTBEAT_NS;
                let f = cia402::heartbeat(host, NmtState::Operational);
                self.send_inner(now_ns, &f);
            }
        }
    }

    /// Ends the drives' run: AK exit motor mode, CiA 402 disable voltage (then SYNC).
    pub fn shutdown(&mut self, now_ns: u64) {
        for j in 0..self.tasks.len() {
            let f = match self.tasks[j].plan.protocol {
                ProtocolPlan::AkMit(a) => a.codec.exit_motor_mode(),
                ProtocolPlan::Cia402(c) => {
                    self.tasks[j].enabler.set_target(Target::Disabled);
                    cia402::rpdo1(c.startup.node, Controlword::DisableVoltage, 0)
                }
            };
            self.send_inner(now_ns, &f);
        }
        if self.host.is_some() {
            self.send_inner(now_ns, &cia402::sync());
        }
    }

    /// Starts every drive before the first control tick: AK enter motor mode (and set-zero if
    /// planned), waiting for each drive's reply; CiA 402 pre-operational, the SDO sequence
    /// (`cia402::startup_sequence`, each step answered before the next), NMT start and the
    /// state machine up to operation enabled. `timeout_ns` bounds each wait; `clock` paces
    /// the polls (a simulated clock polls without waiting, the same number of times).
    pub fn start_up<C: Clock>(
        &mut self,
        clock: &mut C,
        timeout_ns: u64,
    ) -> Result<(), DriveStartError> {
        let map = self.joints;
        self.start_up_local(clock, timeout_ns)
            .map_err(|e| e.on_joints(&map))
    }

    fn start_up_local<C: Clock>(
        &mut self,
        clock: &mut C,
        timeout_ns: u64,
    ) -> Result<(), DriveStartError> {
        let polls = (timeout_ns / STARTUP_POLL_NS).max(1);
        for j in 0..self.tasks.len() {
            match self.tasks[j].plan.protocol {
                ProtocolPlan::AkMit(a) => self.start_ak(j, a, clock, polls)?,
                ProtocolPlan::Cia402(c) => self.configure_cia402(j, c, clock, polls)?,
            }
        }
        if self.host.is_some() {
            self.enable_cia402(clock, polls)?;
        }
        for t in &mut self.tasks {
            t.last_reply_ns = None;
            t.started_ns = None;
            t.fresh = false;
            t.sensor.last_strap_ns = None;
            t.sensor.last_shoe_ns = None;
        }
        // A heel strike seen while the drives started (the walk's first, at t = 0) reaches the
        // controller at its first tick, as our shoe's frame would.
        Ok(())
    }

    /// [`DriveBus::start_up`], then the start-up check of the joints' angles: each joint's
    /// angle as its drive last reported it must be within `limits` (per joint of the platform:
    /// name, lowest, highest angle, rad).
    pub fn start_up_within<C: Clock>(
        &mut self,
        clock: &mut C,
        timeout_ns: u64,
        limits: &[(&str, f64, f64)],
    ) -> Result<(), DriveStartError> {
        self.start_up(clock, timeout_ns)?;
        for (j, t) in self.tasks.iter().enumerate() {
            let j = usize::from(self.joints[j]);
            let Some(&(name, lo, hi)) = limits.get(j) else {
                continue;
            };
            let a = t.reading.angle_rad;
            if !(lo..=hi).contains(&a) {
                return Err(DriveStartError::OutsideLimits {
                    joint: j,
                    name: name.to_string(),
                    angle_deg: a.to_degrees(),
                    min_deg: lo.to_degrees(),
                    max_deg: hi.to_degrees(),
                });
            }
        }
        Ok(())
    }

    fn wait<C: Clock>(&mut self, clock: &mut C) {
        let now = clock.now_ns();
        clock.wait_until(now + STARTUP_POLL_NS);
    }

    fn start_ak<C: Clock>(
        &mut self,
        j: usize,
        a: AkPlan,
        clock: &mut C,
        polls: u64,
    ) -> Result<(), DriveStartError> {
        let id = a.codec.can_id();
        let silent = |what| DriveStartError::Silent {
            joint: j,
            kind: "ak-mit",
            id,
            what,
            ms: polls * STARTUP_POLL_NS / 1_000_000,
        };
        let steps: &[(Frame, &'static str)] = if a.set_zero {
            &[
                (a.codec.enter_motor_mode(), "enter motor mode"),
                (a.codec.set_zero(), "set zero"),
            ]
        } else {
            &[(a.codec.enter_motor_mode(), "enter motor mode")]
        };
        for &(frame, what) in steps {
            self.tasks[j].fresh = false;
            let mut answered = false;
            for k in 0..polls {
                if k % 100 == 0 {
                    self.send_inner(0, &frame);
                }
                self.wait(clock);
                self.drain(0);
                if self.tasks[j].fresh {
                    answered = true;
                    break;
                }
            }
            if !answered {
                return Err(silent(what));
            }
            if let Some(fault) = self.tasks[j].fault {
                return Err(DriveStartError::Fault {
                    joint: j,
                    kind: "ak-mit",
                    id,
                    fault,
                });
            }
        }
        Ok(())
    }

    fn sdo<C: Clock>(
        &mut self,
        j: usize,
        node: NodeId,
        req: SdoRequest,
        why: &'static str,
        clock: &mut C,
        polls: u64,
    ) -> Result<Option<u32>, DriveStartError> {
        let (index, subindex) = req.object();
        self.send_inner(0, &req.encode(node));
        let mut answer = None;
        for _ in 0..polls {
            self.wait(clock);
            let n = match self.inner.receive(0, &mut self.rx) {
                Ok(n) => n,
                Err(e) => return Err(DriveStartError::Bus(e.to_string())),
            };
            for i in 0..n {
                let f = self.rx[i];
                if f.can_id() != node.sdo_tx_id() {
                    // An EMCY (a drive that faults while being configured) is kept for the
                    // start-up's fault check, a heel strike for the first tick.
                    self.offer(0, &f);
                    continue;
                }
                let refused = |abort: String| DriveStartError::Sdo {
                    joint: j,
                    node: node.get(),
                    index,
                    subindex,
                    why,
                    abort,
                };
                if answer.is_some() {
                    continue;
                }
                answer = Some(match SdoResponse::decode(&f) {
                    Ok(SdoResponse::Abort { code, .. }) => Err(refused(code.to_string())),
                    Ok(SdoResponse::DownloadDone { .. }) => Ok(None),
                    Ok(SdoResponse::Uploaded { data, .. }) => Ok(Some(u32::from_le_bytes(data))),
                    Err(e) => Err(refused(e.to_string())),
                });
            }
            // The rest of the batch was offered to the drives above: the answer now.
            if let Some(a) = answer {
                return a;
            }
        }
        Err(DriveStartError::Silent {
            joint: j,
            kind: "cia402",
            id: u16::from(node.get()),
            what: why,
            ms: polls * STARTUP_POLL_NS / 1_000_000,
        })
    }

    fn configure_cia402<C: Clock>(
        &mut self,
        j: usize,
        c: Cia402Plan,
        clock: &mut C,
        polls: u64,
    ) -> Result<(), DriveStartError> {
        let node = c.startup.node;
        let steps = cia402::startup_sequence(&c.startup).map_err(|e| DriveStartError::Bad {
            joint: j,
            what: e.to_string(),
        })?;
        self.send_inner(0, &cia402::nmt(NmtCommand::EnterPreOperational, Some(node)));
        let mut rated_mnm = None;
        for step in &steps {
            if let Some(v) = self.sdo(j, node, step.request, step.why, clock, polls)? {
                rated_mnm = Some(v);
            }
        }
        let rated = match (c.rated_torque_nm, rated_mnm) {
            (Some(r), _) => r,
            (None, Some(v)) => f64::from(v) / 1000.0,
            (None, None) => {
                return Err(DriveStartError::Bad {
                    joint: j,
                    what: "the drive did not return its rated torque 0x6076".into(),
                })
            }
        };
        let scaling =
            Scaling::new(c.increments_per_rev, c.gear_ratio, rated, c.velocity).map_err(|e| {
                DriveStartError::Bad {
                    joint: j,
                    what: format!("{e} (0x6076 read {rated_mnm:?} mN·m)"),
                }
            })?;
        self.tasks[j].scaling = Some(scaling);
        self.send_inner(0, &cia402::nmt(NmtCommand::Start, Some(node)));
        Ok(())
    }

    fn enable_cia402<C: Clock>(
        &mut self,
        clock: &mut C,
        polls: u64,
    ) -> Result<(), DriveStartError> {
        for _ in 0..polls {
            self.next_host_hb_ns = 0;
            self.host_heartbeat(0);
            for j in 0..self.tasks.len() {
                if let ProtocolPlan::Cia402(c) = self.tasks[j].plan.protocol {
                    let sw = self.tasks[j].statusword;
                    let cw = self.tasks[j].enabler.step(sw);
                    let f = cia402::rpdo1(c.startup.node, cw, 0);
                    self.send_inner(0, &f);
                }
            }
            self.send_inner(0, &cia402::sync());
            self.wait(clock);
            self.drain(0);
            for (j, t) in self.tasks.iter().enumerate() {
                if let Some(fault) = t.fault {
                    return Err(DriveStartError::Fault {
                        joint: j,
                        kind: "cia402",
                        id: t.id(),
                        fault,
                    });
                }
                if cia402::State::from_statusword(t.statusword) == cia402::State::Fault {
                    return Err(DriveStartError::Fault {
                        joint: j,
                        kind: "cia402",
                        id: t.id(),
                        fault: DriveFault::StateLost {
                            statusword: t.statusword,
                        },
                    });
                }
            }
            if self.tasks.iter().all(|t| {
                cia402::State::from_statusword(t.statusword) == cia402::State::OperationEnabled
            }) {
                return Ok(());
            }
        }
        let t = self
            .tasks
            .iter()
            .enumerate()
            .find(|(_, t)| {
                cia402::State::from_statusword(t.statusword) != cia402::State::OperationEnabled
            })
            .map(|(j, t)| (j, t.id()))
            .unwrap_or((0, 0));
        Err(DriveStartError::Silent {
            joint: t.0,
            kind: "cia402",
            id: t.1,
            what: "enable operation (shutdown, switch on, enable)",
            ms: polls * STARTUP_POLL_NS / 1_000_000,
        })
    }
}

impl<B: Bus> Bus for DriveBus<B> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        if self.prepared_at != Some(now_ns) {
            self.prepare(now_ns);
        }
        let p = &mut self.pending;
        let n = (p.len - p.read).min(out.len());
        out[..n].copy_from_slice(&p.frames[p.read..p.read + n]);
        p.read += n;
        Ok(n)
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        let n = self.tasks.len();
        let (cmd, j) = match protocol::decode(frame) {
            Ok(Message::Command(c)) => {
                match self.joints[..n].iter().position(|&j| j == c.joint.index()) {
                    Some(j) => (c, j),
                    None => {
                        self.counts.unexpected_commands += 1;
                        return Ok(());
                    }
                }
            }
            _ => {
                self.counts.unexpected_commands += 1;
                return Ok(());
            }
        };
        if let Some(f) = self.tasks[j].command(now_ns, cmd.mode, cmd.torque_nm) {
            self.send_inner(now_ns, &f);
        }
        if j + 1 == self.tasks.len() && self.host.is_some() {
            self.send_inner(now_ns, &cia402::sync());
            self.host_heartbeat(now_ns);
        }
        Ok(())
    }

    fn stage(&mut self, now_ns: u64) {
        self.inner.stage(now_ns);
    }

    fn reference(&mut self, now_ns: u64, joint: usize, reference: &DriveReference) {
        // `joint` is the platform's joint (protocol order); on one bus of several
        // (`with_joints`) it is this bus's drive at that joint's place in the map.
        let n = self.tasks.len();
        if let Some(j) = self.joints[..n]
            .iter()
            .position(|&j| usize::from(j) == joint)
        {
            self.tasks[j].reference = Some((now_ns, *reference));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::plan::DriveEntry;
    use crate::runtime::SimClock;

    /// A CiA 402 drive that refuses every SDO with `code`, and an AK drive that never answers.
    struct Refusing {
        code: u32,
        out: Option<Frame>,
    }

    impl Bus for Refusing {
        fn receive(&mut self, _: u64, out: &mut [Frame]) -> Result<usize, BusError> {
            match self.out.take() {
                Some(f) => {
                    out[0] = f;
                    Ok(1)
                }
                None => Ok(0),
            }
        }
        fn send(&mut self, _: u64, f: &Frame) -> Result<(), BusError> {
            if let Ok(Some(req)) = SdoRequest::decode(f) {
                let (index, subindex) = req.object();
                let node = NodeId::new((f.can_id() - 0x600) as u8).unwrap();
                let abort = SdoResponse::Abort {
                    index,
                    subindex,
                    code: cia402::AbortCode::from_u32(self.code),
                };
                self.out = Some(abort.encode(node));
            }
            Ok(())
        }
    }

    fn plan(kind: DriveKind) -> DrivePlan {
        DriveEntry::uniform(kind, 0)
            .plan("drives.knee", 1000.0, 0.02)
            .unwrap()
    }

    #[test]
    fn a_refused_sdo_names_the_object_and_why_and_a_silent_drive_names_the_step() {
        let bus = Refusing {
            code: 0x0601_0002,
            out: None,
        };
        let mut d = DriveBus::new(bus, &[plan(DriveKind::Cia402)]).unwrap();
        let e = d
            .start_up(&mut SimClock, 50_000_000)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("joint 0 (cia402 node 1): SDO 0x6060:00 (mode of operation: cyclic synchronous torque) refused: "),
            "{e}"
        );
        let bus = Refusing { code: 0, out: None };
        let mut d = DriveBus::new(bus, &[plan(DriveKind::AkMit)]).unwrap();
        let e = d
            .start_up(&mut SimClock, 50_000_000)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "joint 0 (ak-mit id 1): no answer to enter motor mode within 50 ms"
        );
    }

    /// An AK drive that answers every frame with the joint at `position_rad`.
    struct StandingAt {
        codec: AkCodec,
        position_rad: f64,
        out: Option<Frame>,
    }

    impl Bus for StandingAt {
        fn receive(&mut self, _: u64, out: &mut [Frame]) -> Result<usize, BusError> {
            Ok(self.out.take().map_or(0, |f| {
                out[0] = f;
                1
            }))
        }
        fn send(&mut self, _: u64, f: &Frame) -> Result<(), BusError> {
            if f.can_id() == self.codec.can_id() {
                let reply = super::super::ak_mit::MitReply {
                    drive_id: 1,
                    position_rad: self.position_rad,
                    velocity_rad_s: 0.0,
                    torque_nm: 0.0,
                    current_a: None,
                    temperature_c: Some(30),
                    error_code: Some(0),
                };
                self.out = self.codec.encode_reply(AK_REPLY_ID, &reply).ok();
            }
            Ok(())
        }
    }

    #[test]
    fn a_joint_outside_its_limits_after_start_up_refuses_the_run_and_says_which() {
        let p = plan(DriveKind::AkMit);
        let ProtocolPlan::AkMit(a) = p.protocol else {
            unreachable!()
        };
        let limits = [("knee", (-10f64).to_radians(), 130f64.to_radians())];
        for (position, ok) in [(0.5, true), (2.5, false), (-0.5, false)] {
            let bus = StandingAt {
                codec: a.codec,
                position_rad: position,
                out: None,
            };
            let mut d = DriveBus::new(bus, &[p]).unwrap();
            let r = d.start_up_within(&mut SimClock, 50_000_000, &limits);
            assert_eq!(r.is_ok(), ok, "{position} rad: {r:?}");
            if let Err(e) = r {
                let e = e.to_string();
                // The angle as the drive reports it (16-bit position: within 0.05°).
                let deg: f64 = e
                    .strip_prefix("joint 0 (`knee`) is at ")
                    .and_then(|r| r.split('°').next())
                    .and_then(|d| d.parse().ok())
                    .unwrap_or(f64::NAN);
                assert!((deg - position.to_degrees()).abs() < 0.06, "{e}");
                assert!(
                    e.contains("° after the drives started, outside its limits -10.0°..130.0°"),
                    "{e}"
                );
            }
        }
    }

    #[test]
    fn the_safe_state_is_damping_for_a_healthy_ak_drive_exit_after_a_fault_and_quick_stop_for_cia402(
    ) {
        let mut t = Task::new(plan(DriveKind::AkMit));
        let ProtocolPlan::AkMit(a) = t.plan.protocol else {
            unreachable!()
        };
        let f = t.command(0, Mode::SafeDamping, 5.0).unwrap();
        let MitFrameView(c) = MitFrameView::of(&a, &f);
        assert_eq!(c.kp_nm_per_rad, 0.0);
        assert!((c.kd_nm_s_per_rad - 2.0).abs() < 5e-3, "{c:?}");
        assert!(c.torque_ff_nm.abs() < 0.02, "{c:?}");
        let f = t.command(0, Mode::Torque, 5.0).unwrap();
        let MitFrameView(c) = MitFrameView::of(&a, &f);
        assert_eq!((c.kp_nm_per_rad, c.kd_nm_s_per_rad), (0.0, 0.0));
        assert!((c.torque_ff_nm - 5.0).abs() < 0.02, "{c:?}");
        t.set_fault(DriveFault::ErrorCode { code: 1 });
        assert_eq!(
            t.command(0, Mode::SafeDamping, 0.0),
            Some(a.codec.exit_motor_mode())
        );
        assert_eq!(
            t.command(0, Mode::SafeDamping, 0.0),
            None,
            "exit is sent once"
        );

        let mut t = Task::new(plan(DriveKind::Cia402));
        t.scaling = Some(Scaling::new(4096.0, 100.0, 0.5, cia402::VelocityUnit::Rpm).unwrap());
        t.statusword = 0x0027; // operation enabled
        let f = t.command(0, Mode::Torque, 10.0).unwrap();
        // 10 N·m at the joint = 0.1 N·m at the motor = 200 ‰ of 0.5 N·m.
        assert_eq!(cia402::decode_rpdo1(&f).unwrap(), (0x000F, 200));
        let f = t.command(0, Mode::SafeDamping, 0.0).unwrap();
        assert_eq!(cia402::decode_rpdo1(&f).unwrap(), (0x0002, 0));
    }

    /// An AK command frame read back through the codec.
    struct MitFrameView(MitCommand);

    impl MitFrameView {
        fn of(a: &AkPlan, f: &Frame) -> Self {
            match a.codec.decode_command(f).unwrap() {
                super::super::ak_mit::MitFrame::Command(c) => Self(c),
                other => panic!("not a command: {other:?}"),
            }
        }
    }

    #[test]
    fn a_silent_strap_sensor_is_a_fault_and_node_and_dbc_sensors_feed_the_controller() {
        use crate::sensor::{HeelPlan, StrapPlan};
        let knee = &crate::platform::Platform::Knee.joints()[0];
        let entry = DriveEntry::uniform(DriveKind::AkMit, 0);
        let p = entry
            .clone()
            .with_pilot_sensors("node", 0, knee)
            .unwrap()
            .plan("drives.knee", 1000.0, 0.02)
            .unwrap();
        assert_eq!(
            (p.sensors.strap, p.sensors.heel),
            (StrapPlan::Node, HeelPlan::Node)
        );
        let mut t = Task::new(p);
        let ProtocolPlan::AkMit(a) = t.plan.protocol else {
            unreachable!()
        };
        let reply = super::super::ak_mit::MitReply {
            drive_id: 1,
            position_rad: 0.3,
            velocity_rad_s: 0.0,
            torque_nm: 0.0,
            current_a: None,
            temperature_c: Some(30),
            error_code: Some(0),
        };
        let f = a.codec.encode_reply(0, &reply).unwrap();
        let mut counts = DriveCounts::default();
        // The drive answers every millisecond; the strap sends until 10 ms, then nothing.
        let strap = Message::State(State {
            joint: Joint::new(0).unwrap(),
            angle_rad: 0.0,
            velocity_rad_s: 0.0,
            pilot_angle_rad: 0.25,
            flags: StatusFlags::CALIBRATED,
        })
        .encode(AliveCounter::new(1).unwrap())
        .unwrap()
        .frame;
        for ms in 0..=40u64 {
            let now = ms * 1_000_000;
            assert!(t.on_frame(now, &f, &mut counts));
            if ms <= 10 {
                assert_eq!(t.sensor.on_frame(now, 0, &strap), Claimed::Yes);
            }
            t.check(now);
            if ms <= 30 {
                assert_eq!(t.fault, None, "{ms} ms");
                assert_eq!(t.sensor.pilot_angle(t.reading.angle_rad), 0.25);
            }
        }
        assert_eq!(
            t.fault,
            Some(DriveFault::SensorSilent {
                sensor: SensorKind::Strap,
                silent_ms: 21
            })
        );
        assert_eq!(
            t.fault.unwrap().to_string(),
            "the pilot's strap sensor sent nothing for 21 ms"
        );
        // A DBC strap in degrees and a DBC shoe: the value scaled, a strike at each rise.
        let p = entry
            .with_pilot_sensors("dbc", 0, knee)
            .unwrap()
            .plan("drives.knee", 1000.0, 0.02)
            .unwrap();
        let mut st = SensorState::new(p.sensors);
        let (StrapPlan::Dbc(sd), HeelPlan::Dbc(hd)) = (p.sensors.strap, p.sensors.heel) else {
            panic!("{:?}", p.sensors)
        };
        assert_eq!(st.on_frame(0, 0, &sd.frame(0.5)), Claimed::Yes);
        assert!((st.pilot_angle(0.0) - 0.5).abs() < 2e-4, "{st:?}");
        let strikes: Vec<Claimed> = [0.0, 600.0, 600.0, 0.0, 600.0]
            .iter()
            .map(|&n| st.on_frame(0, 0, &hd.frame(n)))
            .collect();
        use Claimed::{HeelStrike as H, Yes as Y};
        assert_eq!(strikes, [Y, H, Y, Y, H]);
    }

    #[test]
    fn over_temperature_and_a_cia402_drive_leaving_operation_are_faults() {
        let mut t = Task::new(plan(DriveKind::AkMit));
        let ProtocolPlan::AkMit(a) = t.plan.protocol else {
            unreachable!()
        };
        let reply = super::super::ak_mit::MitReply {
            drive_id: 1,
            position_rad: 0.1,
            velocity_rad_s: 0.0,
            torque_nm: 0.0,
            current_a: None,
            temperature_c: Some(90),
            error_code: Some(0),
        };
        let f = a.codec.encode_reply(0, &reply).unwrap();
        let mut counts = DriveCounts::default();
        assert!(t.on_frame(0, &f, &mut counts));
        assert_eq!(
            t.fault,
            Some(DriveFault::OverTemperature {
                celsius: 90.0,
                limit: 80.0
            })
        );
        let mut t = Task::new(plan(DriveKind::Cia402));
        t.scaling = Some(Scaling::new(4096.0, 100.0, 0.5, cia402::VelocityUnit::Rpm).unwrap());
        let node = NodeId::new(1).unwrap();
        let tp = Tpdo1 {
            statusword: 0x0007, // quick stop active: the drive stopped on its own
            position_inc: 0,
        };
        assert!(t.on_frame(0, &tp.encode(node), &mut counts));
        t.check(0);
        assert_eq!(t.fault, Some(DriveFault::StateLost { statusword: 7 }));
        assert!(t.fault.unwrap().to_string().contains("QuickStopActive"));
    }
}
