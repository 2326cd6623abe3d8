//! The pilot's side beside a commercial drive: where a joint's strap angle θ_h and a foot's
//! heel strikes come from when the joint is driven by a drive (`drive`) rather than by one of
//! our nodes (whose `STATE_j` carries θ_h beside the joint angle).
//!
//! Per joint, in the run configuration's `drives` entry (`drive::plan`):
//!
//! | field | values | what |
//! |---|---|---|
//! | `strap` | `Joint` | no strap sensor: θ_h is the joint angle (no interaction measured; the behaviour before this module) |
//! | | `Node` | a sensor-only node of ours sends `STATE_j` (0x180 + j); its `PilotAngle` is θ_h, its joint fields are ignored |
//! | | `Dbc((message: "…", signal: "…", scale: …, offset: …))` | a CAN inclinometer or IMU described by the lab's DBC file: θ_h = scale · value + offset (value in the DBC's physical unit) |
//! | `heel` | `None` | no heel strikes from this joint |
//! | | `Node` | our shoe's `GAIT_EVENT` frames (0x280 + foot) |
//! | | `Dbc((message, signal, scale, offset, threshold))` | a contact or force signal of the DBC file: a heel strike at each rise of scale · value + offset above `threshold` |
//! | | `Angles` | detected from this knee's angle ([`heel::HeelDetector`], `heel_arm_rad`, `heel_velocity_rad_s`) |
//! | `dbc` | a path | the DBC file (None: the shipped `data/config/pilot-sensors.dbc`) |
//!
//! A strap or DBC shoe that sends nothing for the drive's timeout is a safety fault
//! ([`crate::drive::DriveFault::SensorSilent`]), as a silent node is. A `Node` shoe sends only
//! at heel strikes, so its silence cannot be told from standing still (as with the node
//! protocol). Node frames are refused on a CiA 402 bus: their ids are CANopen's (`STATE_1`
//! 0x181 is node 1's TPDO1, `GAIT_EVENT` 0x281 its TPDO2).
//!
//! [`SensorPlan`] is the validated, `Copy` form that the drive layer (`drive::host`) and the
//! simulated drives (`sim::drives`) use per tick without allocating.

pub mod dbc;
pub mod heel;

use crate::can::protocol::Foot;
use crate::invalid::InvalidValue;
use crate::platform::JointPlan;
use dbc::SignalCodec;
use heel::HeelDetector;
use serde::{Deserialize, Serialize};

/// The DBC file used when an entry names none (`data/config/pilot-sensors.dbc`).
pub const SHIPPED_DBC: &str = include_str!("../../data/config/pilot-sensors.dbc");
/// Its name in messages.
pub const SHIPPED_DBC_NAME: &str = "data/config/pilot-sensors.dbc";

/// Why a joint's pilot-side sensors are refused (`at` is the configuration entry, `drives."knee"`).
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// A scaling out of range (`scale` finite and non-zero, `offset`, `threshold` finite) or a
    /// heel detector's setting not a finite number > 0.
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    /// The entry's DBC file cannot be read.
    #[error("{at}.dbc: cannot read `{path}`: {source}")]
    ReadDbc {
        /// The entry.
        at: String,
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A DBC source's signal cannot be read (`field`: `drives."knee".strap`).
    #[error("{field}: {source}")]
    Signal {
        /// The source's field.
        field: String,
        /// Why (boxed: it names the file, message and signal, and errors travel in `Result`s).
        #[source]
        source: Box<dbc::SignalError>,
    },
    /// `heel: Angles` on a hip.
    #[error("{at}.heel `Angles` detects heel strikes from a knee's angle, and `{joint}` is a hip (name it on the knee of that leg)")]
    AnglesOnHip {
        /// The entry.
        at: String,
        /// The joint.
        joint: &'static str,
    },
    /// `--pilot-sensors`: a strap source outside the set.
    #[error("unknown strap source `{value}` in `{spec}` (expected joint, node or dbc)")]
    UnknownStrap {
        /// The name given.
        value: String,
        /// The whole spec.
        spec: String,
    },
    /// `--pilot-sensors`: a heel-strike source outside the set.
    #[error(
        "unknown heel-strike source `{value}` in `{spec}` (expected none, node, dbc or angles)"
    )]
    UnknownHeel {
        /// The name given.
        value: String,
        /// The whole spec.
        spec: String,
    },
}

/// One signal of the DBC file and how it becomes the measured quantity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DbcSignal {
    /// The message's name (`BO_`).
    pub message: String,
    /// The signal's name (`SG_`).
    pub signal: String,
    /// Multiplies the signal's physical value (e.g. 0.0174533 for degrees to rad).
    #[serde(default = "one")]
    pub scale: f64,
    /// Added after the scale.
    #[serde(default)]
    pub offset: f64,
    /// Heel: a strike when the scaled value rises above this.
    #[serde(default = "half")]
    pub threshold: f64,
}

fn one() -> f64 {
    1.0
}
fn half() -> f64 {
    0.5
}

/// Where a joint's strap angle θ_h comes from (see the module's table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub enum StrapSource {
    /// None: θ_h is the joint angle.
    #[default]
    Joint,
    /// A sensor-only node's `STATE_j`.
    Node,
    /// A DBC signal.
    Dbc(DbcSignal),
}

/// Where the heel strikes of a joint's foot come from (see the module's table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub enum HeelSource {
    /// None from this joint.
    #[default]
    None,
    /// Our shoe's `GAIT_EVENT` frames.
    Node,
    /// A DBC contact or force signal.
    Dbc(DbcSignal),
    /// Detected from this knee's angle.
    Angles,
}

/// A DBC signal, resolved: the codec and the scaling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DbcPlan {
    /// The signal's codec.
    pub codec: SignalCodec,
    /// See [`DbcSignal::scale`].
    pub scale: f64,
    /// See [`DbcSignal::offset`].
    pub offset: f64,
    /// See [`DbcSignal::threshold`].
    pub threshold: f64,
}

impl DbcPlan {
    /// The measured quantity in `frame`, if it is this signal's message.
    pub fn read(&self, frame: &crate::can::Frame) -> Option<f64> {
        self.codec
            .decode(frame)
            .map(|v| self.scale * v + self.offset)
    }

    /// A frame carrying the measured quantity `q` (the simulated sensor's side).
    pub fn frame(&self, q: f64) -> crate::can::Frame {
        self.codec.encode((q - self.offset) / self.scale)
    }
}

/// A validated strap source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StrapPlan {
    /// θ_h = joint angle.
    Joint,
    /// `STATE_j` of a sensor node.
    Node,
    /// A DBC signal.
    Dbc(DbcPlan),
}

/// A validated heel-strike source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeelPlan {
    /// None.
    None,
    /// Our shoe's frames.
    Node,
    /// A DBC signal.
    Dbc(DbcPlan),
    /// Detection from the knee's angle.
    Angles(HeelDetector),
}

/// One joint's pilot-side sensors, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorPlan {
    /// θ_h.
    pub strap: StrapPlan,
    /// Heel strikes of `foot`.
    pub heel: HeelPlan,
    /// The joint's foot.
    pub foot: Foot,
}

impl SensorPlan {
    /// No pilot-side sensor (θ_h = joint angle, no heel strikes).
    pub fn none(foot: Foot) -> Self {
        Self {
            strap: StrapPlan::Joint,
            heel: HeelPlan::None,
            foot,
        }
    }

    /// Whether any source sends our node protocol's frames.
    pub fn uses_node_frames(&self) -> bool {
        self.strap == StrapPlan::Node || self.heel == HeelPlan::Node
    }

    /// The CAN ids this joint's DBC sensors send on.
    pub fn dbc_ids(&self) -> [Option<u16>; 2] {
        let s = match self.strap {
            StrapPlan::Dbc(d) => Some(d.codec.id),
            _ => None,
        };
        let h = match self.heel {
            HeelPlan::Dbc(d) => Some(d.codec.id),
            _ => None,
        };
        [s, h]
    }
}

/// The settings of a joint's sensors as the configuration gives them.
#[derive(Debug, Clone, Copy)]
pub struct SensorEntry<'a> {
    /// `strap`.
    pub strap: &'a StrapSource,
    /// `heel`.
    pub heel: &'a HeelSource,
    /// `dbc` (None: the shipped file).
    pub dbc: Option<&'a str>,
    /// `heel_arm_rad`.
    pub heel_arm_rad: f64,
    /// `heel_velocity_rad_s`.
    pub heel_velocity_rad_s: f64,
}

impl SensorEntry<'_> {
    /// The validated plan of joint `joint` (`at` names the entry in messages). Reads the DBC
    /// file once when a source needs it.
    pub fn plan(&self, at: &str, joint: &JointPlan) -> Result<SensorPlan, SensorError> {
        let needs_dbc =
            matches!(self.strap, StrapSource::Dbc(_)) || matches!(self.heel, HeelSource::Dbc(_));
        let text = match (needs_dbc, self.dbc) {
            (false, _) => None,
            (true, None) => Some((SHIPPED_DBC.to_string(), SHIPPED_DBC_NAME.to_string())),
            (true, Some(p)) => Some((
                std::fs::read_to_string(p).map_err(|source| SensorError::ReadDbc {
                    at: at.into(),
                    path: p.into(),
                    source,
                })?,
                p.to_string(),
            )),
        };
        let resolve = |field: &str, s: &DbcSignal| -> Result<DbcPlan, SensorError> {
            let (text, name) = text.as_ref().expect("read above when a source needs it");
            for (what, v) in [
                ("scale", s.scale),
                ("offset", s.offset),
                ("threshold", s.threshold),
            ] {
                if !v.is_finite() || (what == "scale" && v == 0.0) {
                    return Err(InvalidValue::out_of_range(
                        format!("{at}.{field}.{what}"),
                        v,
                        if what == "scale" {
                            "finite and non-zero"
                        } else {
                            "finite"
                        },
                    )
                    .into());
                }
            }
            let codec = SignalCodec::find(text, name, &s.message, &s.signal).map_err(|source| {
                SensorError::Signal {
                    field: format!("{at}.{field}"),
                    source: Box::new(source),
                }
            })?;
            Ok(DbcPlan {
                codec,
                scale: s.scale,
                offset: s.offset,
                threshold: s.threshold,
            })
        };
        let strap = match self.strap {
            StrapSource::Joint => StrapPlan::Joint,
            StrapSource::Node => StrapPlan::Node,
            StrapSource::Dbc(s) => StrapPlan::Dbc(resolve("strap", s)?),
        };
        let heel = match self.heel {
            HeelSource::None => HeelPlan::None,
            HeelSource::Node => HeelPlan::Node,
            HeelSource::Dbc(s) => HeelPlan::Dbc(resolve("heel", s)?),
            HeelSource::Angles => {
                if joint.hip {
                    return Err(SensorError::AnglesOnHip {
                        at: at.into(),
                        joint: joint.name,
                    });
                }
                for (f, v) in [
                    ("heel_arm_rad", self.heel_arm_rad),
                    ("heel_velocity_rad_s", self.heel_velocity_rad_s),
                ] {
                    InvalidValue::positive(format_args!("{at}.{f}"), v)?;
                }
                HeelPlan::Angles(HeelDetector::new(
                    self.heel_arm_rad,
                    self.heel_velocity_rad_s,
                ))
            }
        };
        Ok(SensorPlan {
            strap,
            heel,
            foot: joint.foot,
        })
    }
}

/// The sources `--pilot-sensors STRAP[+HEEL]` names for every joint (`none` is `joint+none`);
/// the DBC sources use the shipped file's messages (`STRAP_j`, `SHOE_L`, `SHOE_R`).
pub fn uniform(
    spec: &str,
    j: usize,
    joint: &JointPlan,
) -> Result<(StrapSource, HeelSource), SensorError> {
    let (s, h) = match spec.split_once('+') {
        Some((s, h)) => (s, h),
        None if spec == "none" => ("joint", "none"),
        None => (spec, spec),
    };
    let strap = match s {
        "joint" => StrapSource::Joint,
        "node" => StrapSource::Node,
        "dbc" => StrapSource::Dbc(DbcSignal {
            message: format!("STRAP_{j}"),
            signal: "Pitch".into(),
            scale: std::f64::consts::PI / 180.0,
            offset: 0.0,
            threshold: 0.5,
        }),
        _ => {
            return Err(SensorError::UnknownStrap {
                value: s.into(),
                spec: spec.into(),
            })
        }
    };
    // The heel strikes of a foot come from one joint of it: the knee.
    let heel = match (h, joint.hip) {
        ("none", _) | (_, true) => HeelSource::None,
        ("node", false) => HeelSource::Node,
        ("angles", false) => HeelSource::Angles,
        ("dbc", false) => HeelSource::Dbc(DbcSignal {
            message: match joint.foot {
                Foot::Left => "SHOE_L".into(),
                Foot::Right => "SHOE_R".into(),
            },
            signal: "Force".into(),
            scale: 1.0,
            offset: 0.0,
            threshold: SHOE_CONTACT_N,
        }),
        _ => {
            return Err(SensorError::UnknownHeel {
                value: h.into(),
                spec: spec.into(),
            })
        }
    };
    Ok((strap, heel))
}

/// The shipped shoes' contact threshold, N.
pub const SHOE_CONTACT_N: f64 = 200.0;

/// A joint's sensor readings in the drive layer: the latest θ_h, the last frames' times, the
/// heel detector's state, the shoe's contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorState {
    /// The plan.
    pub plan: SensorPlan,
    /// The latest θ_h, rad.
    pub strap_rad: Option<f64>,
    /// When the strap last sent.
    pub last_strap_ns: Option<u64>,
    /// When the DBC shoe last sent.
    pub last_shoe_ns: Option<u64>,
    contact: bool,
    detector: Option<HeelDetector>,
}

/// What a frame was to a joint's sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claimed {
    /// Not theirs.
    No,
    /// A reading (or a frame of theirs that failed to decode).
    Yes,
    /// A heel strike of the joint's foot.
    HeelStrike,
}

impl SensorState {
    /// No reading yet.
    pub fn new(plan: SensorPlan) -> Self {
        let detector = match plan.heel {
            HeelPlan::Angles(d) => Some(d),
            _ => None,
        };
        Self {
            plan,
            strap_rad: None,
            last_strap_ns: None,
            last_shoe_ns: None,
            contact: false,
            detector,
        }
    }

    /// Offers a frame of the bus (`joint`: this joint's protocol index).
    pub fn on_frame(&mut self, now_ns: u64, joint: u8, f: &crate::can::Frame) -> Claimed {
        use crate::can::protocol::{self, GaitEventKind, Message, MessageKind};
        let mut claimed = Claimed::No;
        match self.plan.strap {
            StrapPlan::Node => {
                if let Some(j) = crate::can::protocol::Joint::new(joint) {
                    if f.can_id() == MessageKind::State(j).can_id() {
                        if let Ok(Message::State(st)) = protocol::decode(f) {
                            self.strap_rad = Some(st.pilot_angle_rad);
                            self.last_strap_ns = Some(now_ns);
                        }
                        return Claimed::Yes;
                    }
                }
            }
            StrapPlan::Dbc(d) => {
                if let Some(v) = d.read(f) {
                    self.strap_rad = Some(v);
                    self.last_strap_ns = Some(now_ns);
                    claimed = Claimed::Yes;
                }
            }
            StrapPlan::Joint => {}
        }
        match self.plan.heel {
            HeelPlan::Node if f.can_id() == MessageKind::GaitEvent(self.plan.foot).can_id() => {
                return match protocol::decode(f) {
                    Ok(Message::GaitEvent(ev)) if ev.kind == GaitEventKind::HeelStrike => {
                        Claimed::HeelStrike
                    }
                    _ => Claimed::Yes,
                };
            }
            HeelPlan::Dbc(d) => {
                if let Some(v) = d.read(f) {
                    self.last_shoe_ns = Some(now_ns);
                    let contact = v > d.threshold;
                    let rise = contact && !self.contact;
                    self.contact = contact;
                    return if rise {
                        Claimed::HeelStrike
                    } else {
                        Claimed::Yes
                    };
                }
            }
            _ => {}
        }
        claimed
    }

    /// A new joint reading (angle, velocity): true at a heel strike detected from it.
    pub fn on_joint(&mut self, angle_rad: f64, velocity_rad_s: f64) -> bool {
        self.detector
            .as_mut()
            .is_some_and(|d| d.step(angle_rad, velocity_rad_s))
    }

    /// θ_h for the controller: the strap's reading, else (none configured, or none yet) the
    /// joint angle.
    pub fn pilot_angle(&self, joint_angle_rad: f64) -> f64 {
        match self.plan.strap {
            StrapPlan::Joint => joint_angle_rad,
            _ => self.strap_rad.unwrap_or(joint_angle_rad),
        }
    }

    /// The silent sensor and for how long, when one has been silent longer than `timeout_ns`
    /// (`since_ns`: when watching began).
    pub fn silent(&self, now_ns: u64, since_ns: u64, timeout_ns: u64) -> Option<(SensorKind, u64)> {
        let check = |last: Option<u64>| {
            let s = now_ns.saturating_sub(last.unwrap_or(since_ns));
            (s > timeout_ns).then_some(s)
        };
        if !matches!(self.plan.strap, StrapPlan::Joint) {
            if let Some(s) = check(self.last_strap_ns) {
                return Some((SensorKind::Strap, s));
            }
        }
        if let HeelPlan::Dbc(_) = self.plan.heel {
            if let Some(s) = check(self.last_shoe_ns) {
                return Some((SensorKind::Shoe, s));
            }
        }
        None
    }
}

/// Which pilot-side sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorKind {
    /// The strap's inclinometer or IMU.
    Strap,
    /// The shoe.
    Shoe,
}

impl SensorKind {
    /// For messages.
    pub fn name(self) -> &'static str {
        match self {
            SensorKind::Strap => "strap sensor",
            SensorKind::Shoe => "shoe sensor",
        }
    }
}
