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
use super::ak_mit::{AkCodec, AkModelTable, Firmware};
use super::cia402::Cia402Error;
use super::cia402::{AbortConnection, NodeId, StartupConfig, VelocityUnit};
use super::host::{AkPlan, Cia402Plan, DriveKind, DrivePlan, ProtocolPlan};
use crate::invalid::InvalidValue;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Drive kinds `run` accepts.
pub const KINDS: &str = "ak-mit, cia402";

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
    /// AK: `torque` (kp = kd = 0, the host's low level closes the loop). The drive's own PD
    /// is not offered yet: the node protocol's command carries no reference.
    pub mode: String,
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
    /// Joint angle = drive angle − this, rad (after `invert`).
    pub zero_offset_rad: f64,
    /// The drive turns against the joint's flexion.
    pub invert: bool,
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
            zero_offset_rad: 0.0,
            invert: false,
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
            k => Err(DrivePlanError::name(
                at,
                "kind",
                "drive kind",
                k,
                "one of: ak-mit, cia402",
            )),
        }
    }

    /// The validated plan (`at` names the entry in messages; `rate_hz` is the control rate).
    pub fn plan(
        &self,
        at: &str,
        rate_hz: f64,
        default_timeout_s: f64,
    ) -> Result<DrivePlan, DrivePlanError> {
        let positive =
            |field: &str, v: f64| InvalidValue::positive(format_args!("{at}.{field}"), v);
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
        let protocol = match self.kind(at)? {
            DriveKind::AkMit => {
                let table = AkModelTable::shipped();
                let model = table
                    .get(&self.model)
                    .map_err(|source| DrivePlanError::Model {
                        at: at.to_string(),
                        source,
                    })?;
                let firmware = match (self.firmware.as_str(), self.torque_constant_nm_per_a) {
                    ("torque", _) => Firmware::Torque,
                    ("current", Some(kt)) => Firmware::Current {
                        torque_constant_nm_per_a: kt,
                    },
                    ("current", None) => {
                        return Err(DrivePlanError::TorqueConstant { at: at.to_string() })
                    }
                    (f, _) => {
                        return Err(DrivePlanError::name(
                            at,
                            "firmware",
                            "firmware",
                            f,
                            "torque or current",
                        ))
                    }
                };
                match self.mode.as_str() {
                    "torque" => {}
                    "drive-pd" => return Err(DrivePlanError::DrivePd { at: at.to_string() }),
                    m => return Err(DrivePlanError::name(at, "mode", "mode", m, "torque")),
                }
                positive("damping_nms_per_rad", self.damping_nms_per_rad)?;
                let codec =
                    AkCodec::new(self.can_id, model.ranges(), firmware).map_err(|source| {
                        DrivePlanError::AkCanId {
                            at: at.to_string(),
                            source,
                        }
                    })?;
                ProtocolPlan::AkMit(AkPlan {
                    codec,
                    damping_nms_per_rad: self.damping_nms_per_rad,
                    set_zero: self.set_zero,
                })
            }
            DriveKind::Cia402 => {
                let node = u8::try_from(self.can_id)
                    .ok()
                    .and_then(|n| NodeId::new(n).ok())
                    .ok_or_else(|| DrivePlanError::NodeId {
                        at: at.to_string(),
                        can_id: self.can_id,
                    })?;
                let host =
                    NodeId::new(self.host_node).map_err(|source| DrivePlanError::HostNode {
                        at: at.to_string(),
                        source,
                    })?;
                if host == node {
                    return Err(DrivePlanError::HostIsDrive {
                        at: at.to_string(),
                        host_node: self.host_node,
                    });
                }
                positive("increments_per_rev", self.increments_per_rev)?;
                positive("gear_ratio", self.gear_ratio)?;
                if let Some(r) = self.rated_torque_nm {
                    positive("rated_torque_nm", r)?;
                }
                if self.torque_limit_permille <= 0 {
                    return Err(DrivePlanError::TorqueLimit {
                        at: at.to_string(),
                        permille: self.torque_limit_permille,
                    });
                }
                let velocity = match self.velocity_unit.as_str() {
                    "rpm" => VelocityUnit::Rpm,
                    "increments" => VelocityUnit::IncrementsPerSecond,
                    u => {
                        return Err(DrivePlanError::name(
                            at,
                            "velocity_unit",
                            "unit",
                            u,
                            "rpm or increments",
                        ))
                    }
                };
                let abort_connection = match self.abort_connection.as_str() {
                    "quick-stop" => AbortConnection::QuickStop,
                    "fault" => AbortConnection::Fault,
                    "disable-voltage" => AbortConnection::DisableVoltage,
                    a => {
                        return Err(DrivePlanError::name(
                            at,
                            "abort_connection",
                            "reaction",
                            a,
                            "quick-stop, fault or disable-voltage",
                        ))
                    }
                };
                let period_ms = (1000.0 / rate_hz).round();
                if !(1.0..=255.0).contains(&period_ms) {
                    return Err(DrivePlanError::Period {
                        at: at.to_string(),
                        rate_hz,
                        period_ms,
                    });
                }
                let hb_ms = f64::from(self.heartbeat_timeout_ms);
                if hb_ms <= super::host::HOST_HEARTBEAT_NS as f64 * 1e-6 {
                    return Err(DrivePlanError::Heartbeat {
                        at: at.to_string(),
                        timeout_ms: self.heartbeat_timeout_ms,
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
        Ok(DrivePlan {
            protocol,
            timeout_ns: (timeout_ms * 1e6).round() as u64,
            max_temperature_c: self.max_temperature_c,
            zero_offset_rad: self.zero_offset_rad,
            invert: self.invert,
        })
    }
}

/// The plans of `drives` for the joints `names` (protocol order; `timeouts_s` their
/// `safety.state_timeout_s`, the default drive timeout); `None` when `drives` is empty (the
/// node protocol). Every joint needs an entry and every entry a joint; one bus carries one
/// protocol; ids are unique.
pub fn plans(
    drives: &BTreeMap<String, DriveEntry>,
    names: &[&str],
    timeouts_s: &[f64],
    rate_hz: f64,
) -> Result<Option<Vec<DrivePlan>>, DrivePlanError> {
    if drives.is_empty() {
        return Ok(None);
    }
    let joints = || names.iter().map(|n| n.to_string()).collect();
    if let Some(k) = drives.keys().find(|k| !names.contains(&k.as_str())) {
        return Err(DrivePlanError::UnknownJoint {
            joint: k.clone(),
            joints: joints(),
        });
    }
    let mut out = Vec::with_capacity(names.len());
    for (k, name) in names.iter().enumerate() {
        let e = drives.get(*name).ok_or_else(|| DrivePlanError::NoDrive {
            joint: name.to_string(),
            joints: joints(),
        })?;
        let timeout_s = timeouts_s.get(k).copied().unwrap_or(0.02);
        out.push(e.plan(&format!("drives.\"{name}\""), rate_hz, timeout_s)?);
    }
    let first = out[0].kind();
    if let Some(i) = out.iter().position(|p| p.kind() != first) {
        return Err(DrivePlanError::MixedProtocols {
            first: names[0].to_string(),
            first_kind: first,
            other: names[i].to_string(),
            other_kind: out[i].kind(),
        });
    }
    for (i, e) in names.iter().enumerate() {
        let id = drives[*e].can_id;
        if let Some(other) = names[..i].iter().find(|o| drives[**o].can_id == id) {
            return Err(DrivePlanError::SameId {
                first: other.to_string(),
                second: e.to_string(),
                can_id: id,
            });
        }
    }
    Ok(Some(out))
}

/// A `drives` entry (or the table as a whole) that does not give a drive plan; `at` names
/// the entry (`drives."knee"`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DrivePlanError {
    /// A number out of its range (`{at}.timeout_ms`, `{at}.gear_ratio`, …).
    #[error(transparent)]
    Value(#[from] InvalidValue),
    /// A name outside its set (`kind`, `firmware`, `mode`, `velocity_unit`,
    /// `abort_connection`).
    #[error("{at}.{field}: {source}")]
    Name {
        /// The entry.
        at: String,
        /// The field.
        field: &'static str,
        /// The name and the valid ones.
        #[source]
        source: InvalidValue,
    },
    /// The AK model is not in the table.
    #[error("{at}.model: {source}")]
    Model {
        /// The entry.
        at: String,
        /// Why.
        #[source]
        source: AkError,
    },
    /// Current firmware without its torque constant.
    #[error(
        "{at}.firmware `current` needs torque_constant_nm_per_a (N·m per A at the output shaft)"
    )]
    TorqueConstant {
        /// The entry.
        at: String,
    },
    /// The drive's own PD, which the controller's command cannot feed.
    #[error("{at}.mode `drive-pd` is not offered yet: the controller's command carries a torque, not the reference the drive's PD would track; use `torque`")]
    DrivePd {
        /// The entry.
        at: String,
    },
    /// The AK codec refuses the CAN id.
    #[error("{at}.can_id: {source}")]
    AkCanId {
        /// The entry.
        at: String,
        /// Why.
        #[source]
        source: AkError,
    },
    /// A CANopen node id outside 1..=127.
    #[error("{at}.can_id: CANopen node id {can_id} is outside 1..=127")]
    NodeId {
        /// The entry.
        at: String,
        /// The id given.
        can_id: u16,
    },
    /// The host's node id is not a CANopen node id.
    #[error("{at}.host_node: {source}")]
    HostNode {
        /// The entry.
        at: String,
        /// Why.
        #[source]
        source: Cia402Error,
    },
    /// The host's node id is the drive's.
    #[error("{at}.host_node {host_node} is the drive's own node id")]
    HostIsDrive {
        /// The entry.
        at: String,
        /// The host's node id.
        host_node: u8,
    },
    /// A torque limit ≤ 0.
    #[error("{at}.torque_limit_permille must be > 0, got {permille}")]
    TorqueLimit {
        /// The entry.
        at: String,
        /// The limit given, ‰ of the rated torque.
        permille: i16,
    },
    /// A control rate whose period a CiA 402 drive cannot interpolate.
    #[error("{at}: a CiA 402 drive's interpolation period is 1 to 255 ms, and rate_hz {rate_hz} gives {period_ms} ms")]
    Period {
        /// The entry.
        at: String,
        /// The control rate.
        rate_hz: f64,
        /// Its period, rounded to ms.
        period_ms: f64,
    },
    /// A heartbeat timeout within the host's heartbeat period.
    #[error("{at}.heartbeat_timeout_ms {timeout_ms} must exceed the host's heartbeat period ({} ms)", super::host::HOST_HEARTBEAT_NS / 1_000_000)]
    Heartbeat {
        /// The entry.
        at: String,
        /// The timeout given, ms.
        timeout_ms: u16,
    },
    /// A drive for a joint the platform does not have.
    #[error("drives: no joint `{joint}` on this platform (its joints: {})", joints.join(", "))]
    UnknownJoint {
        /// The joint named.
        joint: String,
        /// The platform's joints.
        joints: Vec<String>,
    },
    /// A joint without a drive.
    #[error("drives: joint `{joint}` has no drive (give every joint one: {})", joints.join(", "))]
    NoDrive {
        /// The joint.
        joint: String,
        /// The platform's joints.
        joints: Vec<String>,
    },
    /// Drives of two protocols on one bus.
    #[error("drives: joint `{first}` is {} but `{other}` is {}: one bus carries one protocol (AK replies come on id 0x000, which is CANopen's NMT, and the drives' ids overlap)", first_kind.name(), other_kind.name())]
    MixedProtocols {
        /// The first joint.
        first: String,
        /// Its drive's protocol.
        first_kind: DriveKind,
        /// The first joint of another protocol.
        other: String,
        /// Its drive's protocol.
        other_kind: DriveKind,
    },
    /// Two drives with one CAN id.
    #[error("drives: joints `{first}` and `{second}` both have can_id {can_id} (each drive needs its own)")]
    SameId {
        /// The first joint.
        first: String,
        /// The second.
        second: String,
        /// Their id.
        can_id: u16,
    },
}

impl DrivePlanError {
    fn name(
        at: &str,
        field: &'static str,
        what: &'static str,
        value: &str,
        expected: &'static str,
    ) -> Self {
        DrivePlanError::Name {
            at: at.to_string(),
            field,
            source: InvalidValue::UnknownName {
                what,
                value: value.to_string(),
                expected,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(entries: &[(&str, DriveEntry)]) -> BTreeMap<String, DriveEntry> {
        entries
            .iter()
            .map(|(k, v)| ((*k).to_string(), v.clone()))
            .collect()
    }

    #[test]
    fn every_joint_needs_a_drive_and_every_drive_a_joint_and_bad_values_are_named() {
        let ak = DriveEntry::uniform(DriveKind::AkMit, 0);
        assert_eq!(
            plans(&BTreeMap::new(), &["knee"], &[0.02], 1000.0),
            Ok(None)
        );
        assert!(
            plans(&map(&[("knee", ak.clone())]), &["knee"], &[0.02], 1000.0)
                .unwrap()
                .is_some()
        );
        let e = plans(&map(&[("ankle", ak.clone())]), &["knee"], &[0.02], 1000.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no joint `ankle`"), "{e}");
        let two = ["left_hip", "left_knee"];
        let e = plans(&map(&[("left_hip", ak.clone())]), &two, &[0.02; 2], 1000.0)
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
        let msg = e.plan("drives.knee", 1000.0, 0.02).unwrap_err().to_string();
        assert!(msg.contains("not offered yet"), "{msg}");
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
    fn plan_errors_are_typed() {
        let ak = DriveEntry::uniform(DriveKind::AkMit, 0);
        let two = ["left_hip", "left_knee"];
        let e = plans(
            &map(&[("left_hip", ak.clone()), ("left_knee", ak.clone())]),
            &two,
            &[0.02; 2],
            1000.0,
        )
        .unwrap_err();
        assert!(
            matches!(&e, DrivePlanError::SameId { first, second, can_id: 1 } if first == "left_hip" && second == "left_knee"),
            "{e:?}"
        );
        let mut bad = ak.clone();
        bad.kind = "maxon".into();
        let e = bad.plan("drives.knee", 1000.0, 0.02).unwrap_err();
        assert!(
            matches!(&e, DrivePlanError::Name { field: "kind", source: InvalidValue::UnknownName { value, .. }, .. } if value == "maxon"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            format!("drives.knee.kind: unknown drive kind `maxon` (expected one of: {KINDS})")
        );
    }
}
