//! `ccp calibrate`: each joint's zero and direction, measured through its drive, written to a
//! versioned `calibration` artifact (`schemas/calibration.md`) that `run --calibration FILE`
//! applies to the drives' `zero_offset_rad` and `invert`.
//!
//! The procedure ([`calibrate`]), on a [`DriveBus`] already built from the drives' plans
//! (calibration plans: no offset, no inversion; AK with `set_zero`):
//!
//! 1. the drives start as for a run (AK: enter motor mode, then the **set-zero** frame: the
//!    drive's own zero becomes the present position; CiA 402: the SDO sequence and enable,
//!    commanded 0 torque throughout);
//! 2. **hold** (`hold_s`): the pilot stands in the zero pose (straight leg); the mean angle
//!    each drive reports is the joint's zero (AK: ≈ 0 after set-zero, kept as a residual
//!    offset; CiA 402: the **stored offset** in joint coordinates, as the drive's own position
//!    is not changed);
//! 3. **flex** (`flex_s`): the pilot flexes each joint; the sign of its largest excursion
//!    from the zero gives the direction (`invert` when the drive counts flexion negative). A
//!    joint that moves less than `min_travel_rad` is an error that names it.
//!
//! Zero torque is commanded to every joint on every tick (an AK drive answers each command;
//! a CiA 402 drive each SYNC); the drives are shut down at the end (AK exit motor mode, CiA
//! 402 disable voltage).

use super::host::{DriveBus, DriveStartError};
use super::plan::DriveEntry;
use crate::can::protocol::{Command, Joint, Message, Mode};
use crate::can::{AliveCounter, Bus};
use crate::runtime::Clock;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `kind` of a calibration file.
pub const KIND: &str = "calibration";
/// Its format version.
pub const FORMAT_VERSION: u32 = 1;

/// A calibration artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// [`KIND`].
    pub kind: String,
    /// Per joint (its name).
    pub joints: BTreeMap<String, JointCalibration>,
}

/// One joint's calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointCalibration {
    /// The drive kind it was measured with (`ak-mit`, `cia402`).
    pub drive: String,
    /// The drive's id.
    pub can_id: u16,
    /// `set-zero` (AK: the drive's own zero was set; the offset is the residual) or
    /// `stored-offset` (CiA 402: the host subtracts it).
    pub method: String,
    /// Joint angle = sign · drive angle − this, rad.
    pub zero_offset_rad: f64,
    /// The drive counts flexion negative.
    pub invert: bool,
    /// The largest excursion seen in the flex phase, rad (joint coordinates).
    pub travel_rad: f64,
}

/// Why a calibration failed.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// The drives did not start.
    #[error("{0}")]
    Start(#[from] DriveStartError),
    /// A joint's drive sent nothing in the hold phase.
    #[error("joint `{0}`: its drive reported no position while it was held")]
    NoReading(String),
    /// A joint did not move enough in the flex phase.
    #[error("joint `{name}` moved {moved_deg:.1}° in the {flex_s} s flex phase, less than the {min_deg:.1}° needed to tell its direction: flex it (to about 30°) while `ccp calibrate` says so")]
    NoTravel {
        name: String,
        moved_deg: f64,
        min_deg: f64,
        flex_s: f64,
    },
    /// A drive faulted.
    #[error("joint `{name}`: {fault}")]
    Fault { name: String, fault: String },
}

/// Why a calibration file is not read, or does not apply to the drives (`file` names it).
#[derive(Debug, thiserror::Error)]
pub enum CalibrationFileError {
    /// Not RON, or fields of the wrong type.
    #[error("{file}: {source}")]
    Ron {
        /// The file.
        file: String,
        /// The reader's error.
        #[source]
        source: crate::ron_error::RonError,
    },
    /// Its `kind` is another artifact's.
    #[error("{file}: kind is `{kind}`, expected `{KIND}`")]
    WrongKind {
        /// The file.
        file: String,
        /// Its `kind`.
        kind: String,
    },
    /// A `format_version` this ccp does not read.
    #[error("{file}: format_version {found} (this ccp reads {FORMAT_VERSION})")]
    Version {
        /// The file.
        file: String,
        /// Its `format_version`.
        found: u32,
    },
    /// A joint's offset is not finite.
    #[error("{file}: {source}")]
    Invalid {
        /// The file.
        file: String,
        /// The field (`joints."knee".zero_offset_rad`) and its value.
        #[source]
        source: crate::invalid::InvalidValue,
    },
    /// `--calibration` without drives.
    #[error("--calibration {file}: a calibration is for commercial drives (--drive or the configuration's `drives`)")]
    NoDrives {
        /// The file.
        file: String,
    },
    /// A driven joint the file does not calibrate.
    #[error("--calibration {file}: no joint `{joint}` (it calibrates: {calibrated})")]
    NoJoint {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// The joints it calibrates, joined with `, `.
        calibrated: String,
    },
    /// A joint calibrated with another drive than it has.
    #[error("--calibration {file}: joint `{joint}` was calibrated with {calibrated_kind} id {calibrated_id}, and its drive is {kind} id {id}")]
    OtherDrive {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// The drive kind in the file.
        calibrated_kind: String,
        /// The drive id in the file.
        calibrated_id: u16,
        /// The configured drive's kind.
        kind: String,
        /// The configured drive's id.
        id: u16,
    },
}

/// How long each phase takes, and the travel that tells a direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Procedure {
    /// The hold phase, s.
    pub hold_s: f64,
    /// The flex phase, s.
    pub flex_s: f64,
    /// Least excursion in the flex phase, rad.
    pub min_travel_rad: f64,
    /// The command period, ns.
    pub dt_ns: u64,
    /// How long each start-up step may take, ns.
    pub startup_timeout_ns: u64,
}

/// A drive's reply timeout during a calibration, ms (no torque is commanded).
pub const CALIBRATION_TIMEOUT_MS: f64 = 500.0;

/// The drives' entries as a calibration runs them: no offset, no inversion, AK drives zeroed,
/// no pilot sensors (the calibration reads the drives only), timeouts of at least
/// [`CALIBRATION_TIMEOUT_MS`] (and 1 s for a CiA 402 drive's heartbeat consumer).
pub fn calibration_entries(drives: &BTreeMap<String, DriveEntry>) -> BTreeMap<String, DriveEntry> {
    drives
        .iter()
        .map(|(k, e)| {
            let mut e = e.clone();
            e.zero_offset_rad = 0.0;
            e.invert = false;
            e.set_zero = e.kind == "ak-mit";
            // Nothing is driven: a host stall must not end the measurement.
            e.timeout_ms = Some(e.timeout_ms.unwrap_or(0.0).max(CALIBRATION_TIMEOUT_MS));
            e.heartbeat_timeout_ms = e.heartbeat_timeout_ms.max(1000);
            e.strap = crate::sensor::StrapSource::Joint;
            e.heel = crate::sensor::HeelSource::None;
            (k.clone(), e)
        })
        .collect()
}

/// Runs the procedure on `bus` for the joints `names` (protocol order; `entries` their drives'
/// entries as configured); `phase` is told when each phase begins (`"hold"`, `"flex"`).
pub fn calibrate<B: Bus, C: Clock>(
    bus: &mut DriveBus<B>,
    clock: &mut C,
    names: &[&str],
    entries: &BTreeMap<String, DriveEntry>,
    p: &Procedure,
    phase: &mut dyn FnMut(&str),
) -> Result<Calibration, CalibrateError> {
    bus.start_up(clock, p.startup_timeout_ns)?;
    let n = names.len();
    // The platform's joint of each of the bus's drives (`DriveBus::with_joints`: on one bus
    // per leg, the right leg's drives are joints 2 and 3); commands and faults name those.
    let map: Vec<u8> = (0..n)
        .map(|j| bus.joints().get(j).copied().unwrap_or(j as u8))
        .collect();
    let local = |pj: usize| map.iter().position(|&m| usize::from(m) == pj).unwrap_or(0);
    let start = clock.now_ns();
    let hold_ns = (p.hold_s * 1e9) as u64;
    let flex_ns = (p.flex_s * 1e9) as u64;
    let mut counter = AliveCounter::new(0).expect("0 is a valid alive counter");
    let mut sum = vec![0.0; n];
    let mut count = vec![0u64; n];
    let mut zero = vec![0.0; n];
    let mut excursion = vec![0.0f64; n];
    let mut k = 0u64;
    phase("hold");
    let mut flexing = false;
    loop {
        let t = k * p.dt_ns;
        if t > hold_ns + flex_ns {
            break;
        }
        clock.wait_until(start + t);
        let now = clock.now_ns().saturating_sub(start);
        if let Some((j, fault)) = bus.prepare(now) {
            bus.shutdown(now);
            return Err(CalibrateError::Fault {
                name: names[local(j)].to_string(),
                fault: fault.to_string(),
            });
        }
        if !flexing && t >= hold_ns {
            for j in 0..n {
                if count[j] == 0 {
                    bus.shutdown(now);
                    return Err(CalibrateError::NoReading(names[j].to_string()));
                }
                zero[j] = sum[j] / count[j] as f64;
            }
            flexing = true;
            phase("flex");
        }
        for j in 0..n {
            if let Some(r) = bus.reading(j) {
                if flexing {
                    let d = r.angle_rad - zero[j];
                    if d.abs() > excursion[j].abs() {
                        excursion[j] = d;
                    }
                } else if t >= hold_ns / 2 {
                    // The second half of the hold: the pilot has settled.
                    sum[j] += r.angle_rad;
                    count[j] += 1;
                }
            }
            counter = counter.next();
            let cmd = Message::Command(Command {
                joint: Joint::new(map[j]).expect("at most 4 drives"),
                mode: Mode::Disabled,
                torque_nm: 0.0,
            });
            if let Ok(enc) = cmd.encode(counter) {
                let _ = bus.send(now, &enc.frame);
            }
        }
        k += 1;
    }
    let end = clock.now_ns().saturating_sub(start);
    bus.shutdown(end);
    let mut joints = BTreeMap::new();
    for (j, name) in names.iter().enumerate() {
        let travel = excursion[j];
        if travel.abs() < p.min_travel_rad {
            return Err(CalibrateError::NoTravel {
                name: name.to_string(),
                moved_deg: travel.abs().to_degrees(),
                min_deg: p.min_travel_rad.to_degrees(),
                flex_s: p.flex_s,
            });
        }
        let invert = travel < 0.0;
        let sign = if invert { -1.0 } else { 1.0 };
        let e = &entries[*name];
        joints.insert(
            name.to_string(),
            JointCalibration {
                drive: e.kind.clone(),
                can_id: e.can_id,
                method: if e.kind == "ak-mit" {
                    "set-zero".into()
                } else {
                    "stored-offset".into()
                },
                zero_offset_rad: sign * zero[j],
                invert,
                travel_rad: travel.abs(),
            },
        );
    }
    Ok(Calibration {
        format_version: FORMAT_VERSION,
        kind: KIND.into(),
        joints,
    })
}

impl Calibration {
    /// Parses a calibration file's text (`file` names it in messages).
    pub fn parse(text: &str, file: &str) -> Result<Self, CalibrationFileError> {
        let c: Self = ron::from_str(text).map_err(|e| CalibrationFileError::Ron {
            file: file.into(),
            source: crate::ron_error::RonError::new(text, e),
        })?;
        if c.kind != KIND {
            return Err(CalibrationFileError::WrongKind {
                file: file.into(),
                kind: c.kind,
            });
        }
        if c.format_version != FORMAT_VERSION {
            return Err(CalibrationFileError::Version {
                file: file.into(),
                found: c.format_version,
            });
        }
        for (name, j) in &c.joints {
            if !j.zero_offset_rad.is_finite() {
                return Err(CalibrationFileError::Invalid {
                    file: file.into(),
                    source: crate::invalid::InvalidValue::out_of_range(
                        format!("joints.\"{name}\".zero_offset_rad"),
                        j.zero_offset_rad,
                        "finite",
                    ),
                });
            }
        }
        Ok(c)
    }

    /// The artifact's text.
    pub fn to_ron(&self) -> String {
        let mut s = String::from(
            "// ccp calibration: each joint's zero and direction through its drive (schemas/calibration.md)\n",
        );
        s.push_str(
            &ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default())
                .unwrap_or_default(),
        );
        s.push('\n');
        s
    }

    /// Applies the calibration to the drives' entries: every joint with a drive needs its
    /// calibration, measured with the same kind of drive and id; its `zero_offset_rad` and
    /// `invert` are replaced (and an AK drive is not zeroed again at start: its zero is set).
    pub fn apply(
        &self,
        drives: &mut BTreeMap<String, DriveEntry>,
        file: &str,
    ) -> Result<(), CalibrationFileError> {
        if drives.is_empty() {
            return Err(CalibrationFileError::NoDrives { file: file.into() });
        }
        for (name, e) in drives.iter_mut() {
            let Some(c) = self.joints.get(name) else {
                return Err(CalibrationFileError::NoJoint {
                    file: file.into(),
                    joint: name.clone(),
                    calibrated: self.joints.keys().cloned().collect::<Vec<_>>().join(", "),
                });
            };
            if c.drive != e.kind || c.can_id != e.can_id {
                return Err(CalibrationFileError::OtherDrive {
                    file: file.into(),
                    joint: name.clone(),
                    calibrated_kind: c.drive.clone(),
                    calibrated_id: c.can_id,
                    kind: e.kind.clone(),
                    id: e.can_id,
                });
            }
            e.zero_offset_rad = c.zero_offset_rad;
            e.invert = c.invert;
            e.set_zero = false;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::host::DriveKind;

    fn file(kind: &str, version: u32, offset: &str) -> String {
        format!(
            "(format_version: {version}, kind: \"{kind}\", joints: {{\"knee\": (drive: \"ak-mit\", can_id: 1, method: \"set-zero\", zero_offset_rad: {offset}, invert: false, travel_rad: 0.5)}})"
        )
    }

    #[test]
    fn a_bad_file_or_one_for_other_drives_is_refused_naming_it() {
        let e = Calibration::parse(&file("theta", 1, "0.0"), "c.ron").unwrap_err();
        assert!(
            matches!(&e, CalibrationFileError::WrongKind { kind, .. } if kind == "theta"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "c.ron: kind is `theta`, expected `calibration`"
        );
        let e = Calibration::parse(&file(KIND, 2, "0.0"), "c.ron").unwrap_err();
        assert!(matches!(e, CalibrationFileError::Version { found: 2, .. }));
        assert_eq!(e.to_string(), "c.ron: format_version 2 (this ccp reads 1)");
        let e = Calibration::parse(&file(KIND, 1, "NaN"), "c.ron").unwrap_err();
        assert!(matches!(e, CalibrationFileError::Invalid { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            "c.ron: joints.\"knee\".zero_offset_rad must be finite, got NaN"
        );
        let e = Calibration::parse("(format_version: 1,", "c.ron").unwrap_err();
        assert!(matches!(&e, CalibrationFileError::Ron { file, .. } if file == "c.ron"));
        let c = Calibration::parse(&file(KIND, 1, "0.25"), "c.ron").unwrap();
        let mut drives = BTreeMap::new();
        let e = c.apply(&mut drives, "c.ron").unwrap_err();
        assert!(matches!(e, CalibrationFileError::NoDrives { .. }));
        drives.insert(
            "knee".to_string(),
            DriveEntry::uniform(DriveKind::Cia402, 0),
        );
        let e = c.apply(&mut drives, "c.ron").unwrap_err();
        assert!(
            matches!(&e, CalibrationFileError::OtherDrive { kind, id: 1, .. } if kind == "cia402"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "--calibration c.ron: joint `knee` was calibrated with ak-mit id 1, and its drive is cia402 id 1"
        );
        drives.insert("knee".to_string(), DriveEntry::uniform(DriveKind::AkMit, 0));
        c.apply(&mut drives, "c.ron").unwrap();
        assert_eq!(drives["knee"].zero_offset_rad, 0.25);
        drives.insert("hip".to_string(), DriveEntry::uniform(DriveKind::AkMit, 1));
        let e = c.apply(&mut drives, "c.ron").unwrap_err();
        assert!(matches!(&e, CalibrationFileError::NoJoint { joint, .. } if joint == "hip"));
    }
}
