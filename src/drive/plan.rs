//! The `drives` of a run configuration: one entry per joint, validated into [`DrivePlan`]s.
//!
//! ```ron
//! drives: {
//!   "knee": (kind: "ak-mit", can_id: 1, model: "AK80-9"),
//! }
//! ```
//!
//! Empty (the default) is the node protocol. `ccp run --drive ak-mit|cia402` fills it with
//! [`DriveEntry::uniform`] for every joint (AK10-9 drives with ids 1…; CiA 402 nodes 1…).

use super::ak_mit::AkError;
use super::ak_mit::{AkCodec, AkMode, AkModelTable, Firmware};
use super::cia402::Cia402Error;
use super::cia402::{AbortConnection, NodeId, StartupConfig, VelocityUnit};
use super::host::{AkPlan, Cia402Plan, CurrentPlan, DriveKind, DrivePlan, ProtocolPlan};
use crate::can::protocol::Foot;
use crate::invalid::InvalidValue;
use crate::platform::JointPlan;
use crate::sensor::{HeelSource, SensorEntry, SensorError, StrapSource};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Drive kinds `run` accepts.
pub const KINDS: &str = "ak-mit, cia402";

/// Why the `drives` of a configuration, or the `--drive` / `--pilot-sensors` flags, are
/// refused. `at` is the entry (`drives."knee"`); joints are named as the platform names them.
#[derive(Debug, thiserror::Error)]
pub enum DrivePlanError {
    /// A number outside its range (`drives."knee".gear_ratio must be a finite number > 0`).
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    /// The entry's pilot-side sensors.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// `kind` is not a drive kind.
    #[error("{at}.kind: unknown drive kind `{kind}` (expected one of: {KINDS})")]
    UnknownKind {
        /// The entry.
        at: String,
        /// The kind given.
        kind: String,
    },
    /// A closed-set field (`firmware`, `mode`, `velocity_unit`, `abort_connection`) with a
    /// name outside its set: ``{at}.{field}: unknown {what} `{value}` (expected {expected})``.
    #[error("{at}.{field}: unknown {what} `{value}` (expected {expected})")]
    UnknownName {
        /// The entry.
        at: String,
        /// The field.
        field: &'static str,
        /// What the name names (`unit`).
        what: &'static str,
        /// The name given.
        value: String,
        /// The names accepted.
        expected: &'static str,
    },
    /// `max_current_a` without what turns the drive's report into a current.
    #[error("{at}.max_current_a needs {}", match kind {
        super::host::DriveKind::AkMit => "torque_constant_nm_per_a (N·m per A at the output shaft): the torque firmware reports torque, and the current is torque / constant",
        super::host::DriveKind::Cia402 => "rated_current_a (0x6075, A): the drive reports its torque in ‰ of the rated torque, and the current is that ‰ of the rated current",
    })]
    CurrentUnknown {
        /// The entry.
        at: String,
        /// The drive's kind.
        kind: DriveKind,
    },
    /// `firmware: "current"` without `torque_constant_nm_per_a`.
    #[error(
        "{at}.firmware `current` needs torque_constant_nm_per_a (N·m per A at the output shaft)"
    )]
    NoTorqueConstant {
        /// The entry.
        at: String,
    },
    /// `mode: "drive-pd"` with a `drive_kp` / `drive_kd` outside the model's MIT range.
    #[error("{at}.{field} = {value} is outside the {model}'s MIT range 0-{max} ({unit}; schemas/ak_models.ron)")]
    DriveGain {
        /// The entry.
        at: String,
        /// `drive_kp` or `drive_kd`.
        field: &'static str,
        /// The gain given.
        value: f64,
        /// The model.
        model: String,
        /// The model's maximum.
        max: f64,
        /// The gain's unit.
        unit: &'static str,
    },
    /// An AK `model` or `can_id` the codec refuses.
    #[error("{at}.{field}: {source}")]
    Ak {
        /// The entry.
        at: String,
        /// `model` or `can_id`.
        field: &'static str,
        /// The codec's error.
        #[source]
        source: AkError,
    },
    /// A CiA 402 `can_id` outside the node ids.
    #[error("{at}.can_id: CANopen node id {can_id} is outside 1..=127")]
    NodeId {
        /// The entry.
        at: String,
        /// The id given.
        can_id: u16,
    },
    /// A `host_node` that is no node id.
    #[error("{at}.host_node: {source}")]
    HostNode {
        /// The entry.
        at: String,
        /// The codec's error.
        #[source]
        source: Cia402Error,
    },
    /// `host_node` is the drive's own id.
    #[error("{at}.host_node {host_node} is the drive's own node id")]
    HostIsDrive {
        /// The entry.
        at: String,
        /// The id given.
        host_node: u8,
    },
    /// The control rate gives no CiA 402 interpolation period.
    #[error("{at}: a CiA 402 drive's interpolation period is 1 to 255 ms, and rate_hz {rate_hz} gives {period_ms} ms")]
    InterpolationPeriod {
        /// The entry.
        at: String,
        /// The control rate.
        rate_hz: f64,
        /// The period it gives, ms.
        period_ms: f64,
    },
    /// A heartbeat consumer time at or below the host's heartbeat period.
    #[error("{at}.heartbeat_timeout_ms {timeout_ms} must exceed the host's heartbeat period ({host_ms} ms)")]
    HeartbeatTimeout {
        /// The entry.
        at: String,
        /// The time given, ms.
        timeout_ms: u16,
        /// The host's period, ms.
        host_ms: u64,
    },
    /// `--pilot-sensors SPEC` does not apply (`source`: its spec).
    #[error("--pilot-sensors: {0}")]
    PilotSensors(#[source] SensorError),
    /// `--pilot-sensors` without drives.
    #[error("--pilot-sensors: the pilot's sensors beside commercial drives need drives (--drive or the configuration's `drives`): with the node protocol our nodes measure them")]
    PilotSensorsNeedDrives,
    /// An entry for a joint the platform does not have.
    #[error("drives: no joint `{joint}` on this platform (its joints: {joints})")]
    NoJoint {
        /// The entry's name.
        joint: String,
        /// The platform's joints, joined with `, `.
        joints: String,
    },
    /// A joint without an entry.
    #[error("drives: joint `{joint}` has no drive (give every joint one: {joints})")]
    NoDrive {
        /// The joint.
        joint: &'static str,
        /// The platform's joints, joined with `, `.
        joints: String,
    },
    /// Two protocols on one bus.
    #[error("drives: joint `{first}` is {} but `{other}` is {}: one bus carries one protocol (AK replies come on id 0x000, which is CANopen's NMT, and the drives' ids overlap)", first_kind.name(), other_kind.name())]
    MixedKinds {
        /// The first joint.
        first: &'static str,
        /// Its kind.
        first_kind: DriveKind,
        /// The first joint of another kind.
        other: &'static str,
        /// Its kind.
        other_kind: DriveKind,
    },
    /// Two drives with one id.
    #[error("drives: joints `{first}` and `{second}` both have can_id {can_id} (each drive needs its own)")]
    SharedCanId {
        /// The earlier joint.
        first: &'static str,
        /// The later joint.
        second: &'static str,
        /// The id.
        can_id: u16,
    },
    /// Our node frames on a CiA 402 bus.
    #[error("drives.\"{joint}\": a `Node` strap or heel source sends our node frames, and on a CiA 402 bus their ids are CANopen's (STATE_1 0x181 is node 1's TPDO1, GAIT_EVENT 0x281 its TPDO2, heartbeats 0x700 + id): use `Dbc` or `Angles` sources, or the node protocol")]
    NodeFramesOnCia402 {
        /// The joint.
        joint: &'static str,
    },
    /// Two heel sources for one foot.
    #[error("drives: `{first}` and `{second}` both name a heel source for the {foot:?} foot (name it on one joint of each leg, the knee)")]
    TwoHeelSources {
        /// The earlier joint.
        first: &'static str,
        /// The later joint.
        second: &'static str,
        /// The foot.
        foot: Foot,
    },
    /// A DBC sensor on a drive's id.
    #[error("drives.\"{joint}\": the DBC sensor's id 0x{id:03X} is one of `{drive_joint}`'s drive ids ({} id {drive_id})", drive_kind.name())]
    DbcIdIsDriveId {
        /// The sensor's joint.
        joint: &'static str,
        /// The sensor's id.
        id: u16,
        /// The drive's joint.
        drive_joint: &'static str,
        /// The drive's kind.
        drive_kind: DriveKind,
        /// The drive's id.
        drive_id: u16,
    },
}

/// One joint's drive as written in the configuration; every field but `kind` and `can_id` has
/// a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveEntry {
    /// `ak-mit` or `cia402`.
    pub kind: String,
    /// AK: the drive id (1–255, its command id); CiA 402: the node id (1–127).
    pub can_id: u16,
    /// AK: the model (`schemas/ak_models.ron`).
    pub model: String,
    /// AK: `torque` (N·m in the torque field) or `current` (A; needs the torque constant).
    pub firmware: String,
    /// AK with `firmware: "current"`: N·m per A at the output shaft.
    pub torque_constant_nm_per_a: Option<f64>,
    /// AK: `torque` (the default: kp = kd = 0, the host's low level closes the loop and the
    /// supervisor sees every torque) or `drive-pd` (the drive's own PD with `drive_kp`,
    /// `drive_kd` on the reference; the rest of the host's law as feed-forward torque).
    pub mode: String,
    /// AK `drive-pd`: the drive's kp, N·m/rad (0 to the model's kp_max, 500 for every shipped
    /// model). Default 300, the knee low level's K_p.
    pub drive_kp: f64,
    /// AK `drive-pd`: the drive's kd, N·m·s/rad (0 to the model's kd_max, 5). Default 5: the
    /// knee low level's K_d of 10 is beyond the AK's range, so the drive runs 5 and the other
    /// 5 stays on the host, in the feed-forward torque.
    pub drive_kd: f64,
    /// AK: the safe state's damping, sent as kd with kp = 0, N·m·s/rad.
    pub damping_nms_per_rad: f64,
    /// AK: send set-zero at start (the position then is the joint's zero).
    pub set_zero: bool,
    /// CiA 402: encoder increments per motor revolution.
    pub increments_per_rev: f64,
    /// CiA 402: motor turns per joint turn.
    pub gear_ratio: f64,
    /// CiA 402: unit of velocity actual 0x606C, `rpm` or `increments`.
    pub velocity_unit: String,
    /// CiA 402: rated torque, N·m (None: read 0x6076 at start).
    pub rated_torque_nm: Option<f64>,
    /// CiA 402: target torque limit, ‰ of the rated torque.
    pub torque_limit_permille: i16,
    /// CiA 402: the host's node id (the drive's heartbeat consumer watches it).
    pub host_node: u8,
    /// CiA 402: the drive's heartbeat consumer time 0x1016, ms.
    pub heartbeat_timeout_ms: u16,
    /// CiA 402: reaction to a silent host 0x6007: `quick-stop`, `fault`, `disable-voltage`.
    pub abort_connection: String,
    /// No reply for this long is a drive timeout, ms (None: the joint's
    /// `safety.state_timeout_s`, the node protocol's watchdog).
    pub timeout_ms: Option<f64>,
    /// A reported temperature above this is a fault, °C.
    pub max_temperature_c: f64,
    /// A current above this is a fault, A (None: not checked). AK: the reply's current
    /// (`firmware: "current"`) or |torque| / `torque_constant_nm_per_a`; CiA 402:
    /// |torque ‰| / 1000 · `rated_current_a`.
    pub max_current_a: Option<f64>,
    /// CiA 402: the motor's rated current 0x6075, A (for `max_current_a`).
    pub rated_current_a: Option<f64>,
    /// Joint angle = drive angle − this, rad (after `invert`).
    pub zero_offset_rad: f64,
    /// The drive turns against the joint's flexion.
    pub invert: bool,
    /// Where the pilot's strap angle θ_h comes from (`sensor`): `Joint` (none: θ_h is the
    /// joint angle), `Node`, `Dbc((message: "…", signal: "…", scale: …, offset: …))`.
    pub strap: StrapSource,
    /// Where the heel strikes of this joint's foot come from: `None`, `Node`, `Dbc((…,
    /// threshold: …))`, `Angles` (a knee only).
    pub heel: HeelSource,
    /// The DBC file of the `Dbc` sources (None: the shipped `data/config/pilot-sensors.dbc`).
    pub dbc: Option<String>,
    /// `heel: Angles`: the detector arms when the knee flexes beyond this, rad.
    pub heel_arm_rad: f64,
    /// `heel: Angles`: and fires when, below it again, the knee flexes faster than this, rad/s.
    pub heel_velocity_rad_s: f64,
}

impl Default for DriveEntry {
    fn default() -> Self {
        Self {
            kind: "ak-mit".into(),
            can_id: 1,
            model: "AK10-9".into(),
            firmware: "torque".into(),
            torque_constant_nm_per_a: None,
            mode: "torque".into(),
            drive_kp: 300.0,
            drive_kd: 5.0,
            damping_nms_per_rad: 2.0,
            set_zero: false,
            increments_per_rev: 4096.0,
            gear_ratio: 100.0,
            velocity_unit: "rpm".into(),
            rated_torque_nm: None,
            torque_limit_permille: 3000,
            host_node: 127,
            heartbeat_timeout_ms: 200,
            abort_connection: "quick-stop".into(),
            timeout_ms: None,
            max_temperature_c: 80.0,
            max_current_a: None,
            rated_current_a: None,
            zero_offset_rad: 0.0,
            invert: false,
            strap: StrapSource::Joint,
            heel: HeelSource::None,
            dbc: None,
            heel_arm_rad: 0.5,
            heel_velocity_rad_s: 0.1,
        }
    }
}

impl DriveEntry {
    /// The uniform set-up of `--drive KIND`: joint `j` (protocol order) gets id j + 1.
    pub fn uniform(kind: DriveKind, j: usize) -> Self {
        Self {
            kind: kind.name().into(),
            can_id: j as u16 + 1,
            ..Self::default()
        }
    }

    fn kind(&self, at: &str) -> Result<DriveKind, DrivePlanError> {
        match self.kind.as_str() {
            "ak-mit" => Ok(DriveKind::AkMit),
            "cia402" => Ok(DriveKind::Cia402),
            k => Err(DrivePlanError::UnknownKind {
                at: at.into(),
                kind: k.into(),
            }),
        }
    }

    /// The same entry with the pilot-side sources of `--pilot-sensors SPEC` (`sensor::uniform`)
    /// for joint `j` of the platform.
    pub fn with_pilot_sensors(
        mut self,
        spec: &str,
        j: usize,
        joint: &JointPlan,
    ) -> Result<Self, SensorError> {
        let (strap, heel) = crate::sensor::uniform(spec, j, joint)?;
        self.strap = strap;
        self.heel = heel;
        Ok(self)
    }

    /// The validated plan of the knee platform's knee (see [`DriveEntry::plan_for`]).
    pub fn plan(
        &self,
        at: &str,
        rate_hz: f64,
        default_timeout_s: f64,
    ) -> Result<DrivePlan, DrivePlanError> {
        self.plan_for(
            at,
            rate_hz,
            default_timeout_s,
            &crate::platform::Platform::Knee.joints()[0],
        )
    }

    /// The validated plan of `joint`'s drive (`at` names the entry in messages; `rate_hz` is
    /// the control rate).
    pub fn plan_for(
        &self,
        at: &str,
        rate_hz: f64,
        default_timeout_s: f64,
        joint: &JointPlan,
    ) -> Result<DrivePlan, DrivePlanError> {
        let positive =
            |field: &str, v: f64| InvalidValue::positive(format_args!("{at}.{field}"), v);
        let unknown = |field, what, value: &str, expected| DrivePlanError::UnknownName {
            at: at.into(),
            field,
            what,
            value: value.into(),
            expected,
        };
        let timeout_ms = self.timeout_ms.unwrap_or(default_timeout_s * 1e3);
        positive("timeout_ms", timeout_ms)?;
        positive("max_temperature_c", self.max_temperature_c)?;
        if !self.zero_offset_rad.is_finite() {
            return Err(InvalidValue::out_of_range(
                format!("{at}.zero_offset_rad"),
                self.zero_offset_rad,
                "finite",
            )
            .into());
        }
        if let Some(a) = self.max_current_a {
            positive("max_current_a", a)?;
        }
        if let Some(a) = self.rated_current_a {
            positive("rated_current_a", a)?;
        }
        let kind = self.kind(at)?;
        let current = match (self.max_current_a, kind) {
            (None, _) => CurrentPlan::Unknown,
            (Some(_), DriveKind::AkMit) => {
                match (self.firmware.as_str(), self.torque_constant_nm_per_a) {
                    ("current", _) => CurrentPlan::Reported,
                    (_, Some(kt)) if kt > 0.0 && kt.is_finite() => CurrentPlan::PerNm(1.0 / kt),
                    _ => {
                        return Err(DrivePlanError::CurrentUnknown {
                            at: at.into(),
                            kind,
                        })
                    }
                }
            }
            (Some(_), DriveKind::Cia402) => match self.rated_current_a {
                Some(r) => CurrentPlan::PerPermille(r / 1000.0),
                None => {
                    return Err(DrivePlanError::CurrentUnknown {
                        at: at.into(),
                        kind,
                    })
                }
            },
        };
        let protocol = match kind {
            DriveKind::AkMit => {
                let table = AkModelTable::shipped();
                let model = table
                    .get(&self.model)
                    .map_err(|source| DrivePlanError::Ak {
                        at: at.into(),
                        field: "model",
                        source,
                    })?;
                let firmware = match (self.firmware.as_str(), self.torque_constant_nm_per_a) {
                    ("torque", _) => Firmware::Torque,
                    ("current", Some(kt)) => Firmware::Current {
                        torque_constant_nm_per_a: kt,
                    },
                    ("current", None) => {
                        return Err(DrivePlanError::NoTorqueConstant { at: at.into() })
                    }
                    (f, _) => return Err(unknown("firmware", "firmware", f, "torque or current")),
                };
                let mode = match self.mode.as_str() {
                    "torque" => AkMode::Torque,
                    "drive-pd" => {
                        let ranges = model.ranges();
                        for (field, value, max, unit) in [
                            ("drive_kp", self.drive_kp, ranges.kp.max, "N·m/rad"),
                            ("drive_kd", self.drive_kd, ranges.kd.max, "N·m·s/rad"),
                        ] {
                            // Written so that NaN fails.
                            if !(value >= 0.0 && value <= max) {
                                return Err(DrivePlanError::DriveGain {
                                    at: at.into(),
                                    field,
                                    value,
                                    model: self.model.clone(),
                                    max,
                                    unit,
                                });
                            }
                        }
                        AkMode::DrivePd {
                            kp_nm_per_rad: self.drive_kp,
                            kd_nms_per_rad: self.drive_kd,
                        }
                    }
                    m => return Err(unknown("mode", "mode", m, "torque or drive-pd")),
                };
                positive("damping_nms_per_rad", self.damping_nms_per_rad)?;
                let codec =
                    AkCodec::new(self.can_id, model.ranges(), firmware).map_err(|source| {
                        DrivePlanError::Ak {
                            at: at.into(),
                            field: "can_id",
                            source,
                        }
                    })?;
                ProtocolPlan::AkMit(AkPlan {
                    codec,
                    damping_nms_per_rad: self.damping_nms_per_rad,
                    set_zero: self.set_zero,
                    mode,
                })
            }
            DriveKind::Cia402 => {
                let node = u8::try_from(self.can_id)
                    .ok()
                    .and_then(|n| NodeId::new(n).ok())
                    .ok_or_else(|| DrivePlanError::NodeId {
                        at: at.into(),
                        can_id: self.can_id,
                    })?;
                let host =
                    NodeId::new(self.host_node).map_err(|source| DrivePlanError::HostNode {
                        at: at.into(),
                        source,
                    })?;
                if host == node {
                    return Err(DrivePlanError::HostIsDrive {
                        at: at.into(),
                        host_node: self.host_node,
                    });
                }
                positive("increments_per_rev", self.increments_per_rev)?;
                positive("gear_ratio", self.gear_ratio)?;
                if let Some(r) = self.rated_torque_nm {
                    positive("rated_torque_nm", r)?;
                }
                if self.torque_limit_permille <= 0 {
                    return Err(InvalidValue::out_of_range(
                        format!("{at}.torque_limit_permille"),
                        f64::from(self.torque_limit_permille),
                        "> 0",
                    )
                    .into());
                }
                let velocity = match self.velocity_unit.as_str() {
                    "rpm" => VelocityUnit::Rpm,
                    "increments" => VelocityUnit::IncrementsPerSecond,
                    u => return Err(unknown("velocity_unit", "unit", u, "rpm or increments")),
                };
                let abort_connection = match self.abort_connection.as_str() {
                    "quick-stop" => AbortConnection::QuickStop,
                    "fault" => AbortConnection::Fault,
                    "disable-voltage" => AbortConnection::DisableVoltage,
                    a => {
                        return Err(unknown(
                            "abort_connection",
                            "reaction",
                            a,
                            "quick-stop, fault or disable-voltage",
                        ))
                    }
                };
                let period_ms = (1000.0 / rate_hz).round();
                if !(1.0..=255.0).contains(&period_ms) {
                    return Err(DrivePlanError::InterpolationPeriod {
                        at: at.into(),
                        rate_hz,
                        period_ms,
                    });
                }
                let hb_ms = f64::from(self.heartbeat_timeout_ms);
                if hb_ms <= super::host::HOST_HEARTBEAT_NS as f64 * 1e-6 {
                    return Err(DrivePlanError::HeartbeatTimeout {
                        at: at.into(),
                        timeout_ms: self.heartbeat_timeout_ms,
                        host_ms: super::host::HOST_HEARTBEAT_NS / 1_000_000,
                    });
                }
                ProtocolPlan::Cia402(Cia402Plan {
                    startup: StartupConfig {
                        node,
                        host,
                        period_ms: period_ms as u8,
                        heartbeat_timeout_ms: self.heartbeat_timeout_ms,
                        abort_connection,
                    },
                    increments_per_rev: self.increments_per_rev,
                    gear_ratio: self.gear_ratio,
                    velocity,
                    rated_torque_nm: self.rated_torque_nm,
                    torque_limit_pm: self.torque_limit_permille,
                })
            }
        };
        let sensors = SensorEntry {
            strap: &self.strap,
            heel: &self.heel,
            dbc: self.dbc.as_deref(),
            heel_arm_rad: self.heel_arm_rad,
            heel_velocity_rad_s: self.heel_velocity_rad_s,
        }
        .plan(at, joint)?;
        Ok(DrivePlan {
            protocol,
            sensors,
            timeout_ns: (timeout_ms * 1e6).round() as u64,
            max_temperature_c: self.max_temperature_c,
            max_current_a: self.max_current_a,
            current,
            zero_offset_rad: self.zero_offset_rad,
            invert: self.invert,
        })
    }
}

/// `--drive KIND` (Some(None) is `ccp`: no drives) and `--pilot-sensors SPEC` applied to the
/// configuration's `drives`: `--drive` replaces them with the uniform set-up, whose pilot
/// sensors are SPEC, else `node` for AK drives and `dbc` for CiA 402 (whose bus cannot carry
/// our node frames); `--pilot-sensors` alone sets the sensors of every configured entry.
pub fn apply_flags(
    drives: &mut BTreeMap<String, DriveEntry>,
    kind: Option<Option<DriveKind>>,
    pilot_sensors: Option<&str>,
    joints: &[JointPlan],
) -> Result<(), DrivePlanError> {
    let at = DrivePlanError::PilotSensors;
    match kind {
        Some(None) => drives.clear(),
        Some(Some(k)) => {
            let spec = pilot_sensors.unwrap_or(match k {
                DriveKind::AkMit => "node",
                DriveKind::Cia402 => "dbc",
            });
            *drives = BTreeMap::new();
            for (j, joint) in joints.iter().enumerate() {
                let e = DriveEntry::uniform(k, j)
                    .with_pilot_sensors(spec, j, joint)
                    .map_err(at)?;
                drives.insert(joint.name.to_string(), e);
            }
        }
        None => {}
    }
    if let (None, Some(spec)) = (kind, pilot_sensors) {
        if drives.is_empty() {
            return Err(DrivePlanError::PilotSensorsNeedDrives);
        }
        for (j, joint) in joints.iter().enumerate() {
            if let Some(e) = drives.get_mut(joint.name) {
                *e = e.clone().with_pilot_sensors(spec, j, joint).map_err(at)?;
            }
        }
    }
    Ok(())
}

/// The plans of `drives` for the platform's `joints` (protocol order; `timeouts_s` their
/// `safety.state_timeout_s`, the default drive timeout); `None` when `drives` is empty (the
/// node protocol). Every joint needs an entry and every entry a joint; one bus carries one
/// protocol; ids are unique; a foot's heel strikes come from one joint; our node frames are
/// not mixed with CANopen, and a DBC sensor's id is no drive's.
pub fn plans(
    drives: &BTreeMap<String, DriveEntry>,
    joints: &[JointPlan],
    timeouts_s: &[f64],
    rate_hz: f64,
) -> Result<Option<Vec<DrivePlan>>, DrivePlanError> {
    let all: Vec<usize> = (0..joints.len()).collect();
    plans_on_buses(drives, joints, timeouts_s, rate_hz, &[&all])
}

/// [`plans`] with the joints on several buses (`buses`: each bus's joint indices): one
/// protocol, unique ids and DBC ids that are no drive's, per bus (the same AK id may appear
/// on two buses); a foot's heel strikes from one joint, across buses.
pub fn plans_on_buses(
    drives: &BTreeMap<String, DriveEntry>,
    joints: &[JointPlan],
    timeouts_s: &[f64],
    rate_hz: f64,
    buses: &[&[usize]],
) -> Result<Option<Vec<DrivePlan>>, DrivePlanError> {
    if drives.is_empty() {
        return Ok(None);
    }
    let names: Vec<&str> = joints.iter().map(|j| j.name).collect();
    if let Some(k) = drives.keys().find(|k| !names.contains(&k.as_str())) {
        return Err(DrivePlanError::NoJoint {
            joint: k.clone(),
            joints: names.join(", "),
        });
    }
    let mut out = Vec::with_capacity(names.len());
    for (k, joint) in joints.iter().enumerate() {
        let name = joint.name;
        let e = drives.get(name).ok_or_else(|| DrivePlanError::NoDrive {
            joint: name,
            joints: names.join(", "),
        })?;
        let timeout_s = timeouts_s.get(k).copied().unwrap_or(0.02);
        out.push(e.plan_for(&format!("drives.\"{name}\""), rate_hz, timeout_s, joint)?);
    }
    for bus in buses {
        let Some(&b0) = bus.first() else { continue };
        let first = out[b0].kind();
        if let Some(&i) = bus.iter().find(|&&i| out[i].kind() != first) {
            return Err(DrivePlanError::MixedKinds {
                first: names[b0],
                first_kind: first,
                other: names[i],
                other_kind: out[i].kind(),
            });
        }
        for (k, &i) in bus.iter().enumerate() {
            let id = drives[names[i]].can_id;
            if let Some(&other) = bus[..k].iter().find(|&&o| drives[names[o]].can_id == id) {
                return Err(DrivePlanError::SharedCanId {
                    first: names[other],
                    second: names[i],
                    can_id: id,
                });
            }
        }
    }
    check_sensors(&out, &names, buses)?;
    Ok(Some(out))
}

/// The steady traffic of one bus's drives `plans` at `tick_hz`, with the pilot's sensors beside
/// them: the drives' own frames (`ak_mit::traffic`, `cia402::traffic` with the host heartbeat),
/// per `Node` strap a `STATE_j` per tick, per DBC strap or shoe its message per tick (the
/// simulated sensors' rate; a slower device loads less), per `Node` shoe two events a second.
pub fn traffic(plans: &[DrivePlan], tick_hz: f64) -> Vec<crate::can::load::Traffic> {
    use crate::can::load::Traffic;
    use crate::sensor::{HeelPlan, StrapPlan};
    let n = plans.len();
    let mut out: Vec<Traffic> = match plans.first().map(DrivePlan::kind) {
        Some(DriveKind::AkMit) => super::ak_mit::traffic(n, tick_hz).to_vec(),
        Some(DriveKind::Cia402) => {
            let hb = 1e9 / super::host::HOST_HEARTBEAT_NS as f64;
            super::cia402::traffic(n, tick_hz, hb).to_vec()
        }
        None => Vec::new(),
    };
    for p in plans {
        match p.sensors.strap {
            StrapPlan::Joint => {}
            StrapPlan::Node => out.push(Traffic {
                name: "strap STATE_j",
                dlc: crate::can::MAX_DLC,
                frames_per_s: tick_hz,
            }),
            StrapPlan::Dbc(d) => out.push(Traffic {
                name: "strap DBC message",
                dlc: usize::from(d.codec.dlc),
                frames_per_s: tick_hz,
            }),
        }
        match p.sensors.heel {
            HeelPlan::None | HeelPlan::Angles(_) => {}
            HeelPlan::Node => out.push(Traffic {
                name: "shoe GAIT_EVENT",
                dlc: crate::can::MAX_DLC,
                frames_per_s: 2.0,
            }),
            HeelPlan::Dbc(d) => out.push(Traffic {
                name: "shoe DBC message",
                dlc: usize::from(d.codec.dlc),
                frames_per_s: tick_hz,
            }),
        }
    }
    out
}

/// The pilot-side checks of [`plans`] across joints.
fn check_sensors(
    out: &[DrivePlan],
    names: &[&'static str],
    buses: &[&[usize]],
) -> Result<(), DrivePlanError> {
    use crate::sensor::HeelPlan;
    for (i, p) in out.iter().enumerate() {
        if p.kind() == DriveKind::Cia402 && p.sensors.uses_node_frames() {
            return Err(DrivePlanError::NodeFramesOnCia402 { joint: names[i] });
        }
        if p.sensors.heel != HeelPlan::None {
            if let Some(k) = out[..i]
                .iter()
                .position(|q| q.sensors.heel != HeelPlan::None && q.sensors.foot == p.sensors.foot)
            {
                return Err(DrivePlanError::TwoHeelSources {
                    first: names[k],
                    second: names[i],
                    foot: p.sensors.foot,
                });
            }
        }
        let bus = buses
            .iter()
            .find(|b| b.contains(&i))
            .copied()
            .unwrap_or(&[]);
        for id in p.sensors.dbc_ids().into_iter().flatten() {
            if let Some(&k) = bus.iter().find(|&&k| out[k].claims(id)) {
                return Err(DrivePlanError::DbcIdIsDriveId {
                    joint: names[i],
                    id,
                    drive_joint: names[k],
                    drive_kind: out[k].kind(),
                    drive_id: out[k].id(),
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platform::Platform;

    fn map(entries: &[(&str, DriveEntry)]) -> BTreeMap<String, DriveEntry> {
        entries
            .iter()
            .map(|(k, v)| ((*k).to_string(), v.clone()))
            .collect()
    }

    #[test]
    fn every_joint_needs_a_drive_and_every_drive_a_joint_and_bad_values_are_named() {
        let ak = DriveEntry::uniform(DriveKind::AkMit, 0);
        let knee = Platform::Knee.joints();
        assert!(plans(&BTreeMap::new(), knee, &[0.02], 1000.0)
            .unwrap()
            .is_none());
        assert!(plans(&map(&[("knee", ak.clone())]), knee, &[0.02], 1000.0)
            .unwrap()
            .is_some());
        let e = plans(&map(&[("ankle", ak.clone())]), knee, &[0.02], 1000.0).unwrap_err();
        assert!(
            matches!(&e, DrivePlanError::NoJoint { joint, .. } if joint == "ankle"),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(e.contains("no joint `ankle`"), "{e}");
        let two = &Platform::Exoskeleton.joints()[..2];
        let e = plans(&map(&[("left_hip", ak.clone())]), two, &[0.02; 2], 1000.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("joint `left_knee` has no drive"), "{e}");
        let bad = |f: fn(&mut DriveEntry), needle: &str| {
            let mut e = DriveEntry::uniform(DriveKind::Cia402, 0);
            f(&mut e);
            let msg = e.plan("drives.knee", 1000.0, 0.02).unwrap_err().to_string();
            assert!(msg.contains(needle), "{msg}");
        };
        bad(|e| e.can_id = 200, "node id 200 is outside 1..=127");
        bad(|e| e.host_node = 1, "is the drive's own node id");
        bad(
            |e| e.gear_ratio = 0.0,
            "gear_ratio must be a finite number > 0",
        );
        bad(
            |e| e.heartbeat_timeout_ms = 10,
            "must exceed the host's heartbeat period",
        );
        bad(|e| e.velocity_unit = "rad".into(), "unknown unit `rad`");
        let mut e = DriveEntry::uniform(DriveKind::AkMit, 0);
        e.mode = "drive-pd".into();
        let p = e.plan("drives.knee", 1000.0, 0.02).unwrap();
        let ProtocolPlan::AkMit(a) = p.protocol else {
            panic!("an AK plan")
        };
        assert_eq!(
            a.mode,
            AkMode::DrivePd {
                kp_nm_per_rad: 300.0,
                kd_nms_per_rad: 5.0
            }
        );
        e.drive_kd = 10.0;
        let err = e.plan("drives.knee", 1000.0, 0.02).unwrap_err();
        assert!(
            matches!(&err, DrivePlanError::DriveGain { field: "drive_kd", value, .. } if *value == 10.0),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            "drives.knee.drive_kd = 10 is outside the AK10-9's MIT range 0-5 (N·m·s/rad; schemas/ak_models.ron)"
        );
        e.drive_kd = 5.0;
        e.drive_kp = f64::NAN;
        let msg = e.plan("drives.knee", 1000.0, 0.02).unwrap_err().to_string();
        assert!(msg.contains("drives.knee.drive_kp = NaN"), "{msg}");
        e.drive_kp = 300.0;
        e.mode = "torque".into();
        e.firmware = "current".into();
        let msg = e.plan("drives.knee", 1000.0, 0.02).unwrap_err().to_string();
        assert!(msg.contains("needs torque_constant_nm_per_a"), "{msg}");
        e.can_id = 0;
        e.firmware = "torque".into();
        let msg = e.plan("drives.knee", 1000.0, 0.02).unwrap_err().to_string();
        assert!(msg.contains("drives.knee.can_id"), "{msg}");
    }

    #[test]
    fn the_errors_carry_the_entry_field_and_value() {
        let mut e = DriveEntry::uniform(DriveKind::Cia402, 0);
        e.gear_ratio = -1.0;
        let err = e.plan("drives.knee", 1000.0, 0.02).unwrap_err();
        assert!(
            matches!(&err, DrivePlanError::Invalid(v) if v.field() == Some("drives.knee.gear_ratio")),
            "{err:?}"
        );
        e.gear_ratio = 100.0;
        e.torque_limit_permille = -5;
        let err = e.plan("drives.knee", 1000.0, 0.02).unwrap_err();
        assert_eq!(
            err.to_string(),
            "drives.knee.torque_limit_permille must be > 0, got -5"
        );
        e.torque_limit_permille = 3000;
        e.abort_connection = "stop".into();
        let err = e.plan("drives.knee", 1000.0, 0.02).unwrap_err();
        assert!(
            matches!(&err, DrivePlanError::UnknownName { field: "abort_connection", value, .. } if value == "stop"),
            "{err:?}"
        );
        e.abort_connection = "fault".into();
        let err = e.plan("drives.knee", 2.0, 0.02).unwrap_err();
        assert!(
            matches!(err, DrivePlanError::InterpolationPeriod { period_ms, .. } if period_ms == 500.0),
            "{err:?}"
        );
        e.max_current_a = Some(10.0);
        let err = e.plan("drives.knee", 1000.0, 0.02).unwrap_err();
        assert!(matches!(
            err,
            DrivePlanError::CurrentUnknown {
                kind: DriveKind::Cia402,
                ..
            }
        ));
        let mut ak = DriveEntry::uniform(DriveKind::AkMit, 0);
        ak.model = "AK99".into();
        let err = ak.plan("drives.knee", 1000.0, 0.02).unwrap_err();
        assert!(
            matches!(
                &err,
                DrivePlanError::Ak {
                    field: "model",
                    source: AkError::UnknownModel { .. },
                    ..
                }
            ),
            "{err:?}"
        );
        let knee = Platform::Knee.joints();
        let mut d = BTreeMap::new();
        let err = apply_flags(&mut d, None, Some("node"), knee).unwrap_err();
        assert!(matches!(err, DrivePlanError::PilotSensorsNeedDrives));
        let err = apply_flags(&mut d, Some(Some(DriveKind::AkMit)), Some("imu"), knee).unwrap_err();
        assert!(
            matches!(&err, DrivePlanError::PilotSensors(SensorError::UnknownStrap { value, .. }) if value == "imu"),
            "{err:?}"
        );
        let exo = &Platform::Exoskeleton.joints()[..2];
        let two = map(&[
            ("left_hip", DriveEntry::uniform(DriveKind::AkMit, 0)),
            ("left_knee", DriveEntry::uniform(DriveKind::AkMit, 0)),
        ]);
        let err = plans(&two, exo, &[0.02; 2], 1000.0).unwrap_err();
        assert!(
            matches!(
                err,
                DrivePlanError::SharedCanId {
                    first: "left_hip",
                    second: "left_knee",
                    can_id: 1
                }
            ),
            "{err:?}"
        );
        let mut hip = DriveEntry::uniform(DriveKind::AkMit, 0);
        hip.heel = HeelSource::Angles;
        let err = hip
            .plan_for("drives.\"left_hip\"", 1000.0, 0.02, &exo[0])
            .unwrap_err();
        assert!(
            matches!(
                err,
                DrivePlanError::Sensor(SensorError::AnglesOnHip {
                    joint: "left_hip",
                    ..
                })
            ),
            "{err:?}"
        );
    }

    #[test]
    fn pilot_sensor_flags_and_their_checks_name_what_is_wrong_and_the_load_counts_them() {
        let knee = Platform::Knee.joints();
        let exo = Platform::Exoskeleton.joints();
        let mut d = BTreeMap::new();
        let e = apply_flags(&mut d, None, Some("node"), knee)
            .unwrap_err()
            .to_string();
        assert!(e.contains("need drives"), "{e}");
        let e = apply_flags(&mut d, Some(Some(DriveKind::AkMit)), Some("imu"), knee)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown strap source `imu`"), "{e}");
        let e = apply_flags(
            &mut d,
            Some(Some(DriveKind::AkMit)),
            Some("node+shoe"),
            knee,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("unknown heel-strike source `shoe`"), "{e}");
        // Our node frames on a CiA 402 bus are refused.
        apply_flags(&mut d, Some(Some(DriveKind::Cia402)), Some("node"), knee).unwrap();
        let e = plans(&d, knee, &[0.02], 1000.0).unwrap_err().to_string();
        assert!(e.contains("their ids are CANopen's"), "{e}");
        // The uniform set-up names the heel source on the knees only; two on one foot are refused.
        apply_flags(&mut d, Some(Some(DriveKind::AkMit)), Some("node"), exo).unwrap();
        assert_eq!(d["left_hip"].heel, HeelSource::None);
        assert_eq!(d["left_knee"].heel, HeelSource::Node);
        assert!(plans(&d, exo, &[0.02; 4], 250.0).unwrap().is_some());
        d.get_mut("left_hip").unwrap().heel = HeelSource::Node;
        let e = plans(&d, exo, &[0.02; 4], 250.0).unwrap_err().to_string();
        assert!(
            e.contains("`left_hip` and `left_knee` both name a heel source"),
            "{e}"
        );
        d.get_mut("left_hip").unwrap().heel = HeelSource::Angles;
        let e = plans(&d, exo, &[0.02; 4], 250.0).unwrap_err().to_string();
        assert!(e.contains("`left_hip` is a hip"), "{e}");
        // A DBC message on a drive's id, and a missing signal.
        let mut d = BTreeMap::new();
        apply_flags(&mut d, Some(Some(DriveKind::Cia402)), Some("dbc"), knee).unwrap();
        let mut e = d["knee"].clone();
        e.can_id = 0x70; // TPDO3 of node 0x70 is 0x3F0, the shipped STRAP_0
        let msg = e.plan("drives.knee", 1000.0, 0.02).map(plans_one).unwrap();
        assert!(msg.contains("is one of `knee`'s drive ids"), "{msg}");
        if let crate::sensor::StrapSource::Dbc(s) = &mut e.strap {
            s.signal = "Yaw".into();
        }
        let msg = e.plan("drives.knee", 1000.0, 0.02).unwrap_err().to_string();
        assert!(
            msg.contains("drives.knee.strap: data/config/pilot-sensors.dbc: message `STRAP_0` has no signal `Yaw`"),
            "{msg}"
        );
        // The load: a knee with a CiA 402 drive and DBC sensors at 1 kHz fits (55 %), the
        // same without sensors is 38.5 %; four AK drives with node sensors do not.
        use crate::can::load::{bus_load, BITRATE_BPS};
        let p = plans(&d, knee, &[0.02], 1000.0).unwrap().unwrap();
        let with = bus_load(&traffic(&p, 1000.0), BITRATE_BPS).unwrap();
        let none = DriveEntry::uniform(DriveKind::Cia402, 0)
            .plan("k", 1000.0, 0.02)
            .unwrap();
        let without = bus_load(&traffic(&[none], 1000.0), BITRATE_BPS).unwrap();
        assert!(with > without + 0.15 && with < 0.6, "{with} {without}");
    }

    /// The cross-joint checks of one plan, as a message (empty when it passes).
    fn plans_one(p: DrivePlan) -> String {
        check_sensors(&[p], &["knee"], &[&[0]])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    }
}
