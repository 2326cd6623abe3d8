//! The safety supervisor: part of the controller, not an option. Every tick it checks the
//! measured state of every joint against its limits — the encoder angle and velocity, the
//! strap inclinometer (finite and within the joint's range widened by `pilot_margin_rad`), the
//! age of its last valid state frame (the watchdog), the node's fault flag, and the number of
//! state frames in a row that failed the E2E check (CRC or alive counter) — and it latches the
//! *safe state* on the first violation or on an emergency stop from any node, in the tick that
//! sees it: from then on every joint is commanded to the configured safe state
//! (`safe_state: damping`, the nodes' safe mode with the windings shorted for passive damping,
//! or `zero_torque`, motor off) until the run ends. The commanded torque is zero from that
//! very tick, so the safe state is reached within one control period (the issue asks for two).
//! The latched reason and time are reported and logged (`/safety/event`), and `run` exits with
//! code 1 after a controlled stop.
//!
//! Checks are written so that NaN fails them. Nothing here allocates.

use crate::invalid::InvalidValue;
use std::fmt;

/// Limits of one joint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyParams {
    /// Lowest allowed joint angle, rad.
    pub angle_min_rad: f64,
    /// Highest allowed joint angle, rad.
    pub angle_max_rad: f64,
    /// Largest allowed |velocity|, rad/s.
    pub velocity_limit_rad_s: f64,
    /// Longest time without a valid state frame from a node, s (the watchdog).
    pub state_timeout_s: f64,
    /// State frames in a row that fail the E2E check (CRC, repeated or jumping alive counter)
    /// before the link counts as broken.
    pub max_link_errors: u32,
    /// How far outside the joint's angle range the strap inclinometer may read, rad (the
    /// pilot's limb is strapped to the link: a reading far outside is a broken sensor).
    pub pilot_margin_rad: f64,
    /// What every joint is commanded to in the safe state.
    pub safe_state: SafeState,
    /// Start-up: every node must have sent a heartbeat and a valid state frame within this
    /// time of the first tick, or the run faults, s.
    pub startup_timeout_s: f64,
    /// Start-up: once every node is up, the commanded torque ramps in over this time, s.
    pub ramp_in_s: f64,
    /// Soft angle limit: within this of either angle limit, torque that pushes towards it
    /// ramps down linearly to zero at the limit, rad (0: none).
    pub soft_angle_rad: f64,
    /// Soft velocity limit: above this fraction of `velocity_limit_rad_s`, torque in the
    /// direction of motion ramps down linearly to zero at the limit (1: none).
    pub soft_velocity_frac: f64,
    /// Encoder plausibility: over every window of this length the angle's change must match
    /// the integral of the reported velocity, s (0: no check). A stuck or slipping angle
    /// sensor whose velocity channel (motor side) still moves is caught here.
    pub encoder_window_s: f64,
    /// Allowed mismatch over a window: this much, rad, plus `encoder_tolerance_frac` of the
    /// integrated motion.
    pub encoder_tolerance_rad: f64,
    /// See `encoder_tolerance_rad`.
    pub encoder_tolerance_frac: f64,
    /// Inclinometer plausibility, over the same windows: a strap inclinometer whose reading
    /// does not change at all during a window in which the joint travels more than this
    /// (∫ |velocity|), rad, is stuck (0: no check). The pilot's limb is strapped to the link,
    /// so it moves with it; a live sensor's noise and the frame's 10⁻⁴ rad resolution change
    /// the reading many times over such a travel, while a constant, in-range reading passes
    /// every other rule. The sensor must report a new value at least once per window.
    pub pilot_freeze_travel_rad: f64,
}

/// The safe state's command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeState {
    /// The node's safe mode: motor off, windings shorted (passive damping).
    Damping,
    /// Motor off, no damping (the joint swings freely).
    ZeroTorque,
}

impl Default for SafetyParams {
    /// Knee limits: −10° to 130° of flexion (a knee orthosis' mechanical range), 20 rad/s
    /// (twice the fastest gait knee velocity), 20 ms watchdog (20 ticks at 1 kHz).
    fn default() -> Self {
        Self {
            angle_min_rad: (-10f64).to_radians(),
            angle_max_rad: 130f64.to_radians(),
            velocity_limit_rad_s: 20.0,
            state_timeout_s: 0.02,
            max_link_errors: 3,
            pilot_margin_rad: 30f64.to_radians(),
            safe_state: SafeState::Damping,
            startup_timeout_s: 1.0,
            ramp_in_s: 0.2,
            soft_angle_rad: 5f64.to_radians(),
            soft_velocity_frac: 0.8,
            encoder_window_s: 0.05,
            encoder_tolerance_rad: 0.02,
            encoder_tolerance_frac: 0.2,
            pilot_freeze_travel_rad: 2f64.to_radians(),
        }
    }
}

impl SafetyParams {
    /// The soft limits applied to a torque command `tau` at `angle` and `velocity`: torque
    /// pushing towards an angle limit within `soft_angle_rad` of it, or along the motion above
    /// `soft_velocity_frac` of the velocity limit, is scaled down linearly to zero at the hard
    /// limit (which faults). Torque away from the limit passes unchanged.
    pub fn soften(&self, tau: f64, angle: f64, velocity: f64) -> f64 {
        let mut k: f64 = 1.0;
        if self.soft_angle_rad > 0.0 {
            if tau > 0.0 {
                k = k.min((self.angle_max_rad - angle) / self.soft_angle_rad);
            } else if tau < 0.0 {
                k = k.min((angle - self.angle_min_rad) / self.soft_angle_rad);
            }
        }
        let soft = self.soft_velocity_frac * self.velocity_limit_rad_s;
        if tau * velocity > 0.0 && velocity.abs() > soft && self.soft_velocity_frac < 1.0 {
            k = k.min(
                (self.velocity_limit_rad_s - velocity.abs()) / (self.velocity_limit_rad_s - soft),
            );
        }
        tau * k.clamp(0.0, 1.0)
    }

    /// Hip limits: −30° to 120° of flexion.
    pub fn hip() -> Self {
        Self {
            angle_min_rad: (-30f64).to_radians(),
            angle_max_rad: 120f64.to_radians(),
            ..Self::default()
        }
    }

    /// Checks the values.
    pub fn validate(&self, joint: &str) -> Result<(), SafetyParamsError> {
        let joint_name = || joint.to_string();
        if !(self.angle_min_rad < self.angle_max_rad)
            || !self.angle_min_rad.is_finite()
            || !self.angle_max_rad.is_finite()
        {
            return Err(SafetyParamsError::AngleRange {
                joint: joint_name(),
                min: self.angle_min_rad,
                max: self.angle_max_rad,
            });
        }
        InvalidValue::non_negative(format_args!("safety.{joint}.ramp_in_s"), self.ramp_in_s)?;
        if !(self.soft_angle_rad >= 0.0
            && 2.0 * self.soft_angle_rad < self.angle_max_rad - self.angle_min_rad)
        {
            return Err(InvalidValue::out_of_range(
                format!("safety.{joint}.soft_angle_rad"),
                self.soft_angle_rad,
                "≥ 0 and less than half the angle range",
            )
            .into());
        }
        InvalidValue::unit(
            format_args!("safety.{joint}.soft_velocity_frac"),
            self.soft_velocity_frac,
        )?;
        if !(self.encoder_window_s >= 0.0
            && self.encoder_window_s.is_finite()
            && self.encoder_tolerance_rad > 0.0
            && self.encoder_tolerance_rad.is_finite()
            && self.encoder_tolerance_frac >= 0.0
            && self.encoder_tolerance_frac.is_finite())
        {
            return Err(SafetyParamsError::EncoderCheck {
                joint: joint_name(),
                window_s: self.encoder_window_s,
                tolerance_frac: self.encoder_tolerance_frac,
                tolerance_rad: self.encoder_tolerance_rad,
            });
        }
        InvalidValue::non_negative(
            format_args!("safety.{joint}.pilot_freeze_travel_rad"),
            self.pilot_freeze_travel_rad,
        )?;
        if self.max_link_errors == 0 {
            return Err(InvalidValue::CountOutOfRange {
                field: format!("safety.{joint}.max_link_errors"),
                value: 0,
                expected: "at least 1",
            }
            .into());
        }
        for (n, v) in [
            ("velocity_limit_rad_s", self.velocity_limit_rad_s),
            ("state_timeout_s", self.state_timeout_s),
            ("pilot_margin_rad", self.pilot_margin_rad),
            ("startup_timeout_s", self.startup_timeout_s),
        ] {
            InvalidValue::positive(format_args!("safety.{joint}.{n}"), v)?;
        }
        Ok(())
    }
}

/// Safety settings that [`SafetyParams::validate`] refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyParamsError {
    /// One value out of its range.
    #[error(transparent)]
    Value(#[from] InvalidValue),
    /// The angle limits are not finite, or not in order.
    #[error(
        "safety.{joint}: angle_min_rad ({min}) must be finite and below angle_max_rad ({max})"
    )]
    AngleRange {
        /// The joint's name.
        joint: String,
        /// `angle_min_rad`.
        min: f64,
        /// `angle_max_rad`.
        max: f64,
    },
    /// The encoder plausibility check's window or tolerances are out of range.
    #[error("safety.{joint}: encoder_window_s ({window_s}) and encoder_tolerance_frac ({tolerance_frac}) must be finite and ≥ 0, encoder_tolerance_rad ({tolerance_rad}) finite and > 0")]
    EncoderCheck {
        /// The joint's name.
        joint: String,
        /// `encoder_window_s`.
        window_s: f64,
        /// `encoder_tolerance_frac`.
        tolerance_frac: f64,
        /// `encoder_tolerance_rad`.
        tolerance_rad: f64,
    },
}

/// Why the safe state was entered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SafeReason {
    /// An emergency-stop frame from a node.
    EStop {
        /// Sending node.
        source: u8,
        /// Its reason code.
        code: u8,
    },
    /// No valid state frame for longer than the timeout.
    Watchdog {
        /// Joint index.
        joint: usize,
    },
    /// Angle outside its range.
    AngleLimit {
        /// Joint index.
        joint: usize,
        /// Measured angle, rad.
        value: f64,
    },
    /// Velocity above its limit.
    VelocityLimit {
        /// Joint index.
        joint: usize,
        /// Measured velocity, rad/s.
        value: f64,
    },
    /// A node reported a fault.
    NodeFault {
        /// Joint index.
        joint: usize,
    },
    /// Too many state frames in a row failed the E2E check.
    LinkErrors {
        /// Joint index.
        joint: usize,
        /// Failed frames in a row.
        count: u32,
    },
    /// The strap inclinometer is not finite or far outside the joint's range.
    PilotSensor {
        /// Joint index.
        joint: usize,
        /// The reading, rad.
        value: f64,
    },
    /// Over a plausibility window the encoder angle moved otherwise than its velocity says.
    EncoderMismatch {
        /// Joint index.
        joint: usize,
        /// The angle's change over the window, rad.
        moved: f64,
        /// The integral of the reported velocity over it, rad.
        integrated: f64,
    },
    /// Over a plausibility window the joint travelled while the strap inclinometer's reading
    /// did not change at all.
    PilotSensorStuck {
        /// Joint index.
        joint: usize,
        /// The frozen reading, rad.
        value: f64,
        /// The joint's travel over the window (∫ |velocity|), rad.
        travel: f64,
    },
    /// A node was not up (heartbeat and valid state) within the start-up timeout.
    Startup {
        /// Joint index.
        joint: usize,
    },
    /// A commercial drive reported a fault, or fell silent (`drive::host`).
    Drive {
        /// Joint index.
        joint: usize,
        /// What the drive layer saw.
        fault: crate::drive::DriveFault,
    },
    /// The operator stopped the run (Ctrl-C, SIGTERM): not a fault, but the same stop.
    Signal,
}

impl SafeReason {
    /// A short machine-readable name (`/safety/event` `kind`).
    pub fn kind(&self) -> &'static str {
        match self {
            SafeReason::EStop { .. } => "estop",
            SafeReason::Watchdog { .. } => "watchdog",
            SafeReason::AngleLimit { .. } => "angle_limit",
            SafeReason::VelocityLimit { .. } => "velocity_limit",
            SafeReason::NodeFault { .. } => "node_fault",
            SafeReason::LinkErrors { .. } => "link_errors",
            SafeReason::PilotSensor { .. } => "pilot_sensor",
            SafeReason::EncoderMismatch { .. } => "encoder_mismatch",
            SafeReason::PilotSensorStuck { .. } => "pilot_sensor_stuck",
            SafeReason::Startup { .. } => "startup",
            SafeReason::Drive { fault, .. } => fault.kind(),
            SafeReason::Signal => "signal",
        }
    }

    /// The joint concerned, if one is.
    pub fn joint(&self) -> Option<usize> {
        match *self {
            SafeReason::Watchdog { joint }
            | SafeReason::AngleLimit { joint, .. }
            | SafeReason::VelocityLimit { joint, .. }
            | SafeReason::NodeFault { joint }
            | SafeReason::LinkErrors { joint, .. }
            | SafeReason::PilotSensor { joint, .. }
            | SafeReason::EncoderMismatch { joint, .. }
            | SafeReason::PilotSensorStuck { joint, .. }
            | SafeReason::Startup { joint }
            | SafeReason::Drive { joint, .. } => Some(joint),
            SafeReason::EStop { .. } | SafeReason::Signal => None,
        }
    }
}

impl fmt::Display for SafeReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SafeReason::EStop { source, code } => {
                write!(f, "emergency stop from node {source} (code {code})")
            }
            SafeReason::Watchdog { joint } => write!(
                f,
                "joint {joint}: no valid state frame within the watchdog timeout"
            ),
            SafeReason::AngleLimit { joint, value } => write!(
                f,
                "joint {joint}: angle {:.1}° outside its limits",
                value.to_degrees()
            ),
            SafeReason::VelocityLimit { joint, value } => write!(
                f,
                "joint {joint}: velocity {value:.2} rad/s above its limit"
            ),
            SafeReason::NodeFault { joint } => {
                write!(f, "joint {joint}: the node reported a fault")
            }
            SafeReason::LinkErrors { joint, count } => write!(
                f,
                "joint {joint}: {count} state frames in a row failed the E2E check (CRC or alive counter)"
            ),
            SafeReason::PilotSensor { joint, value } => write!(
                f,
                "joint {joint}: strap inclinometer reads {:.1}°, not a plausible pilot angle",
                value.to_degrees()
            ),
            SafeReason::EncoderMismatch {
                joint,
                moved,
                integrated,
            } => write!(
                f,
                "joint {joint}: the encoder angle moved {:.2}° while its velocity integrates to {:.2}° (stuck or slipping angle sensor)",
                moved.to_degrees(),
                integrated.to_degrees()
            ),
            SafeReason::PilotSensorStuck {
                joint,
                value,
                travel,
            } => write!(
                f,
                "joint {joint}: strap inclinometer stuck at {:.2}° while the joint travelled {:.1}° (a frozen pilot-angle sensor)",
                value.to_degrees(),
                travel.to_degrees()
            ),
            SafeReason::Startup { joint } => write!(
                f,
                "joint {joint}: its node sent no heartbeat and valid state within the start-up timeout"
            ),
            SafeReason::Drive { joint, fault } => write!(f, "joint {joint}: {fault}"),
            SafeReason::Signal => write!(f, "stopped by a signal"),
        }
    }
}

/// One joint as the supervisor sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointView {
    /// Encoder angle, rad.
    pub angle_rad: f64,
    /// Encoder velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Time of the last valid state frame, ns (None: never).
    pub last_state_ns: Option<u64>,
    /// The node's fault flag.
    pub fault: bool,
    /// The strap inclinometer's pilot angle, rad.
    pub pilot_rad: f64,
    /// State frames in a row that failed the E2E check.
    pub link_errors: u32,
    /// The node is up: a heartbeat and a valid state frame have arrived.
    pub up: bool,
}

/// Latches the first violation.
#[derive(Debug, Clone)]
pub struct Supervisor {
    latched: Option<(u64, SafeReason)>,
    start_ns: Option<u64>,
    windows: [PlausibilityWindow; MAX_JOINTS],
}

/// The most joints a supervisor watches.
const MAX_JOINTS: usize = 4;

/// One joint's encoder plausibility window: where the angle was at its start, and the
/// velocity integrated since.
#[derive(Debug, Clone, Copy, Default)]
struct PlausibilityWindow {
    /// Start time and angle; `None` until a state frame has arrived.
    start: Option<(u64, f64)>,
    last_ns: u64,
    integrated: f64,
    /// ∫ |velocity| over the window.
    travel: f64,
    /// The inclinometer's reading at the window's start, and whether it has changed since.
    pilot0: f64,
    pilot_changed: bool,
}

/// The longest gap between two state frames that a plausibility window bridges by integrating
/// the later frame's velocity over it, ns: a few lost frames at 1 kHz or 500 Hz. A longer gap
/// (a stalled host: measured on this project's VM, 57 ms, which once tripped `encoder_mismatch`
/// on a healthy run over SLCAN) starts a new window.
const MAX_BRIDGE_NS: u64 = 5_000_000;

/// What a plausibility window found.
#[derive(Debug, Clone, Copy, PartialEq)]
enum WindowFault {
    /// The encoder angle moved (first) otherwise than its velocity integrates to (second).
    Encoder(f64, f64),
    /// The inclinometer read this all window long while the joint travelled this far.
    PilotStuck(f64, f64),
}

impl PlausibilityWindow {
    /// Takes in the joint's latest state frame (its time `t_ns`, angle and velocity): the
    /// velocity is integrated over the time since the previous frame, so a lost frame is
    /// bridged and a stale one (no new frame since the last tick: the watchdog's case) adds
    /// nothing. At the end of a window, the encoder mismatch if it is beyond the tolerance, or
    /// else a stuck inclinometer (and a new window begins).
    fn check(&mut self, t_ns: u64, v: &JointView, l: &SafetyParams) -> Option<WindowFault> {
        let Some((t0, a0)) = self.start else {
            self.restart(t_ns, v);
            return None;
        };
        if t_ns <= self.last_ns {
            return None;
        }
        if t_ns - self.last_ns > MAX_BRIDGE_NS {
            // Over a longer gap the velocity of one frame says little about the motion: start
            // afresh rather than fault on it (the watchdog judges gaps).
            self.restart(t_ns, v);
            return None;
        }
        let dt = (t_ns - self.last_ns) as f64 * 1e-9;
        self.integrated += v.velocity_rad_s * dt;
        self.travel += v.velocity_rad_s.abs() * dt;
        self.pilot_changed |= v.pilot_rad != self.pilot0;
        self.last_ns = t_ns;
        if (t_ns.saturating_sub(t0) as f64) < l.encoder_window_s * 1e9 {
            return None;
        }
        let (moved, integrated, travel) = (v.angle_rad - a0, self.integrated, self.travel);
        let (pilot, changed) = (self.pilot0, self.pilot_changed);
        self.restart(t_ns, v);
        let tolerance = l.encoder_tolerance_rad + l.encoder_tolerance_frac * integrated.abs();
        if (moved - integrated).abs() > tolerance {
            Some(WindowFault::Encoder(moved, integrated))
        } else if l.pilot_freeze_travel_rad > 0.0 && travel > l.pilot_freeze_travel_rad && !changed
        {
            Some(WindowFault::PilotStuck(pilot, travel))
        } else {
            None
        }
    }

    /// A new window from this frame.
    fn restart(&mut self, t_ns: u64, v: &JointView) {
        *self = Self {
            start: Some((t_ns, v.angle_rad)),
            last_ns: t_ns,
            integrated: 0.0,
            travel: 0.0,
            pilot0: v.pilot_rad,
            pilot_changed: false,
        };
    }
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::new()
    }
}

impl Supervisor {
    /// A supervisor with nothing latched.
    pub fn new() -> Self {
        Self {
            latched: None,
            start_ns: None,
            windows: [PlausibilityWindow::default(); MAX_JOINTS],
        }
    }

    /// The latched reason and when, if any.
    pub fn latched(&self) -> Option<(u64, SafeReason)> {
        self.latched
    }

    /// Whether the safe state is active.
    pub fn safe(&self) -> bool {
        self.latched.is_some()
    }

    /// Latches an emergency stop.
    pub fn estop(&mut self, now_ns: u64, source: u8, code: u8) {
        self.latch(now_ns, SafeReason::EStop { source, code });
    }

    /// Latches the safe state for `reason` (the first reason wins).
    pub fn latch(&mut self, now_ns: u64, r: SafeReason) {
        if self.latched.is_none() {
            self.latched = Some((now_ns, r));
        }
    }

    /// Checks every joint against its limits; returns whether the safe state is active.
    pub fn check(&mut self, now_ns: u64, joints: &[JointView], limits: &[SafetyParams]) -> bool {
        let start = *self.start_ns.get_or_insert(now_ns);
        for (j, (v, l)) in joints.iter().zip(limits).enumerate() {
            if !v.up && now_ns.saturating_sub(start) > (l.startup_timeout_s * 1e9) as u64 {
                self.latch(now_ns, SafeReason::Startup { joint: j });
            }
            let timeout_ns = (l.state_timeout_s * 1e9) as u64;
            let since = v.last_state_ns.unwrap_or(start);
            if now_ns.saturating_sub(since) > timeout_ns {
                self.latch(now_ns, SafeReason::Watchdog { joint: j });
            } else if v.fault {
                self.latch(now_ns, SafeReason::NodeFault { joint: j });
            } else if v.link_errors >= l.max_link_errors {
                self.latch(
                    now_ns,
                    SafeReason::LinkErrors {
                        joint: j,
                        count: v.link_errors,
                    },
                );
            } else if v.last_state_ns.is_some()
                && !(v.pilot_rad >= l.angle_min_rad - l.pilot_margin_rad
                    && v.pilot_rad <= l.angle_max_rad + l.pilot_margin_rad)
            {
                self.latch(
                    now_ns,
                    SafeReason::PilotSensor {
                        joint: j,
                        value: v.pilot_rad,
                    },
                );
            } else if v.last_state_ns.is_some()
                && !(v.angle_rad >= l.angle_min_rad && v.angle_rad <= l.angle_max_rad)
            {
                self.latch(
                    now_ns,
                    SafeReason::AngleLimit {
                        joint: j,
                        value: v.angle_rad,
                    },
                );
            } else if v.last_state_ns.is_some()
                && !(v.velocity_rad_s.abs() <= l.velocity_limit_rad_s)
            {
                self.latch(
                    now_ns,
                    SafeReason::VelocityLimit {
                        joint: j,
                        value: v.velocity_rad_s,
                    },
                );
            } else if let (true, Some(t), true) = (v.up, v.last_state_ns, l.encoder_window_s > 0.0)
            {
                match self.windows.get_mut(j).and_then(|w| w.check(t, v, l)) {
                    Some(WindowFault::Encoder(moved, integrated)) => self.latch(
                        now_ns,
                        SafeReason::EncoderMismatch {
                            joint: j,
                            moved,
                            integrated,
                        },
                    ),
                    Some(WindowFault::PilotStuck(value, travel)) => self.latch(
                        now_ns,
                        SafeReason::PilotSensorStuck {
                            joint: j,
                            value,
                            travel,
                        },
                    ),
                    None => {}
                }
            }
        }
        self.safe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A knee at `angle` with `velocity`, fresh every tick.
    fn view(now_ns: u64, angle: f64, velocity: f64) -> JointView {
        JointView {
            angle_rad: angle,
            velocity_rad_s: velocity,
            last_state_ns: Some(now_ns),
            fault: false,
            pilot_rad: angle,
            link_errors: 0,
            up: true,
        }
    }

    fn ok(t: u64) -> JointView {
        JointView {
            angle_rad: 0.3,
            velocity_rad_s: 0.0,
            last_state_ns: Some(t),
            fault: false,
            pilot_rad: 0.3,
            link_errors: 0,
            up: true,
        }
    }

    /// The knee of these tests, tick k at 1 kHz: a sine of 3 rad/s amplitude, (angle, velocity).
    fn sine(k: u64) -> (f64, f64) {
        let t = k as f64 * 1e-3;
        (0.5 + 0.5 * (6.0 * t).sin(), 3.0 * (6.0 * t).cos())
    }

    /// Velocity noise of the simulated encoder at tick k, rad/s.
    fn encoder_noise(k: u64) -> f64 {
        0.005 * ((k * 7919 % 13) as f64 / 6.0 - 1.0)
    }

    /// Checks a fresh supervisor every tick of `ticks` (time and view) and asserts it never
    /// latches.
    fn never_latches(l: &[SafetyParams], ticks: impl Iterator<Item = (u64, JointView)>) {
        let mut s = Supervisor::new();
        for (now_ns, v) in ticks {
            assert!(
                !s.check(now_ns, &[v], l),
                "at {now_ns} ns: {:?}",
                s.latched()
            );
        }
    }

    /// Checks a fresh supervisor over 2000 ticks of `at(k)` until it latches: when and why.
    fn first_latch(
        l: &[SafetyParams],
        mut at: impl FnMut(u64) -> JointView,
    ) -> Option<(u64, SafeReason)> {
        let mut s = Supervisor::new();
        (0..2000u64).any(|k| s.check(k * 1_000_000, &[at(k)], l));
        s.latched()
    }

    #[test]
    fn an_inclinometer_that_freezes_while_the_joint_moves_is_stuck() {
        let l = [SafetyParams::default()];
        // The reading freezes at 1 s while the joint walks on: caught within two windows.
        let mut frozen = None;
        let (at, reason) = first_latch(&l, |k| {
            let (angle, velocity) = sine(k);
            let mut v = view(k * 1_000_000, angle, velocity);
            if k >= 1000 {
                v.pilot_rad = *frozen.get_or_insert(angle);
            }
            v
        })
        .expect("a fault");
        assert_eq!(reason.kind(), "pilot_sensor_stuck", "{reason}");
        assert!(
            (1_000_000_000..=1_100_000_000).contains(&at),
            "latched at {at} ns"
        );
        // The same walk with a live reading quantised to the frame's 10⁻⁴ rad: no fault.
        never_latches(
            &l,
            (0..2000u64).map(|k| {
                let (angle, velocity) = sine(k);
                let mut v = view(k * 1_000_000, angle, velocity);
                v.pilot_rad = (angle * 1e4).round() * 1e-4;
                (k * 1_000_000, v)
            }),
        );
        // Standing still, the reading constant and the velocity only noise: no fault; nor with
        // the check off while the frozen reading walks on.
        never_latches(
            &l,
            (0..2000u64).map(|k| {
                let noise = encoder_noise(k);
                let mut v = view(k * 1_000_000, 0.3 + noise * 1e-3, noise);
                v.pilot_rad = 0.3;
                (k * 1_000_000, v)
            }),
        );
        let off = [SafetyParams {
            pilot_freeze_travel_rad: 0.0,
            ..SafetyParams::default()
        }];
        never_latches(
            &off,
            (0..2000u64).map(|k| {
                let (angle, velocity) = sine(k);
                let mut v = view(k * 1_000_000, angle, velocity);
                v.pilot_rad = 0.5;
                (k * 1_000_000, v)
            }),
        );
    }

    #[test]
    fn an_angle_that_stops_while_the_velocity_moves_is_an_encoder_mismatch() {
        let l = [SafetyParams::default()];
        // Angle and velocity agree: no fault in 2 s.
        never_latches(
            &l,
            (0..2000u64).map(|k| {
                let (angle, velocity) = sine(k);
                (k * 1_000_000, view(k * 1_000_000, angle, velocity))
            }),
        );
        // The angle freezes at 1 s while the velocity goes on: caught within two windows.
        let mut frozen = None;
        let (at, reason) = first_latch(&l, |k| {
            let (live, velocity) = sine(k);
            let angle = if k >= 1000 {
                *frozen.get_or_insert(live)
            } else {
                live
            };
            view(k * 1_000_000, angle, velocity)
        })
        .expect("a fault");
        assert_eq!(reason.kind(), "encoder_mismatch", "{reason}");
        assert!(
            (1_000_000_000..=1_100_000_000).contains(&at),
            "latched at {at} ns"
        );
        // A node falling silent while moving: its last frame goes stale and nothing more is
        // integrated (the watchdog's case, not a mismatch).
        let relaxed = [SafetyParams {
            state_timeout_s: 10.0,
            ..SafetyParams::default()
        }];
        never_latches(
            &relaxed,
            (0..2000u64).map(|k| {
                let f = k.min(500);
                (
                    k * 1_000_000,
                    view(f * 1_000_000, 0.4 + 3.0 * f as f64 * 1e-3, 3.0),
                )
            }),
        );
        // Standing still with velocity noise of the simulated encoder: no fault.
        never_latches(
            &l,
            (0..2000u64).map(|k| (k * 1_000_000, view(k * 1_000_000, 0.3, encoder_noise(k)))),
        );
        // A host that stalls for 57 ms now and then (frames arrive after the gap): the healthy
        // sine is no fault, since a gap longer than MAX_BRIDGE_NS starts a new window. Bridged,
        // the last frame's velocity times the gap misses the angle's change by degrees.
        let stalled = std::iter::successors(Some(0u64), |&k| {
            Some(k + if k % 300 == 150 { 57 } else { 1 })
        })
        .take_while(|&k| k < 2000);
        never_latches(
            &l,
            stalled.map(|k| {
                let (angle, velocity) = sine(k);
                (k * 1_000_000, view(k * 1_000_000, angle, velocity))
            }),
        );
    }

    #[test]
    fn a_healthy_joint_stays_operational() {
        let mut s = Supervisor::new();
        for k in 0..100u64 {
            assert!(!s.check(
                k * 1_000_000,
                &[ok(k * 1_000_000)],
                &[SafetyParams::default()]
            ));
        }
    }

    #[test]
    fn the_watchdog_fires_after_its_timeout_and_latches() {
        let mut s = Supervisor::new();
        let l = [SafetyParams::default()];
        assert!(!s.check(0, &[ok(0)], &l));
        assert!(!s.check(20_000_000, &[ok(0)], &l));
        assert!(s.check(20_000_001, &[ok(0)], &l));
        assert_eq!(
            s.latched(),
            Some((20_000_001, SafeReason::Watchdog { joint: 0 }))
        );
        // Fresh frames afterwards do not clear it.
        assert!(s.check(30_000_000, &[ok(30_000_000)], &l));
    }

    #[test]
    fn limits_and_nan_latch_with_the_first_reason() {
        let l = [SafetyParams::default()];
        let mut s = Supervisor::new();
        let mut v = ok(0);
        v.angle_rad = f64::NAN;
        assert!(s.check(0, &[v], &l));
        assert!(matches!(
            s.latched(),
            Some((0, SafeReason::AngleLimit { joint: 0, .. }))
        ));
        let mut s = Supervisor::new();
        let mut v = ok(0);
        v.velocity_rad_s = -25.0;
        assert!(s.check(0, &[v], &l));
        s.estop(1, 3, 9);
        assert!(matches!(
            s.latched(),
            Some((0, SafeReason::VelocityLimit { .. }))
        ));
    }

    #[test]
    fn an_estop_latches() {
        let mut s = Supervisor::new();
        s.estop(5, 2, 1);
        assert!(s.check(6, &[ok(6)], &[SafetyParams::default()]));
        assert_eq!(
            s.latched().unwrap().1.to_string(),
            "emergency stop from node 2 (code 1)"
        );
    }

    #[test]
    fn link_errors_in_a_row_and_a_broken_inclinometer_latch() {
        let l = [SafetyParams::default()];
        let mut s = Supervisor::new();
        let mut v = ok(0);
        v.link_errors = 2;
        assert!(!s.check(0, &[v], &l), "two in a row are tolerated");
        v.link_errors = 3;
        assert!(s.check(1, &[v], &l));
        assert_eq!(s.latched().unwrap().1.kind(), "link_errors");
        for bad in [f64::NAN, 3.5, -1.0] {
            let mut s = Supervisor::new();
            let mut v = ok(0);
            v.pilot_rad = bad;
            assert!(s.check(0, &[v], &l), "{bad}");
            assert_eq!(s.latched().unwrap().1.joint(), Some(0));
        }
        let mut v = ok(0);
        v.pilot_rad = -0.6; // −34°: within −10° − 30° of the range
        assert!(!Supervisor::new().check(0, &[v], &l));
        assert!(SafetyParams {
            max_link_errors: 0,
            ..SafetyParams::default()
        }
        .validate("knee")
        .is_err());
    }

    #[test]
    fn a_node_that_never_comes_up_latches_after_the_start_up_timeout() {
        let l = [SafetyParams::default()];
        let mut s = Supervisor::new();
        let mut v = ok(0);
        v.up = false;
        assert!(!s.check(0, &[v], &l));
        v.last_state_ns = Some(1_000_000_000);
        assert!(!s.check(1_000_000_000, &[v], &l));
        assert!(s.check(1_000_000_001, &[v], &l));
        assert_eq!(s.latched().unwrap().1.kind(), "startup");
    }

    #[test]
    fn soft_limits_ramp_down_only_the_torque_towards_the_limit() {
        let l = SafetyParams::default(); // −10°..130°, soft 5°; 20 rad/s, soft above 16
        let deg = f64::to_radians;
        assert_eq!(l.soften(10.0, deg(60.0), 1.0), 10.0);
        assert!((l.soften(10.0, deg(127.5), 1.0) - 5.0).abs() < 1e-9);
        assert_eq!(
            l.soften(-10.0, deg(127.5), 1.0),
            -10.0,
            "away from the limit"
        );
        assert!((l.soften(-10.0, deg(-7.5), 1.0) + 5.0).abs() < 1e-9);
        assert_eq!(l.soften(10.0, deg(131.0), 1.0), 0.0);
        assert!((l.soften(10.0, deg(60.0), 18.0) - 5.0).abs() < 1e-9);
        assert_eq!(l.soften(-10.0, deg(60.0), 18.0), -10.0, "braking passes");
        assert!(SafetyParams {
            soft_velocity_frac: 0.0,
            ..l
        }
        .validate("knee")
        .is_err());
    }
}
