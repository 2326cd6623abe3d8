//! The run plan: what `ccp run` (and `sim-nodes`) make of the command line and the run
//! configuration before anything is opened — the flags over the configuration, the platform,
//! the simulated pilot, each joint's motion hierarchy and Θ, the joints' set-ups, the session's
//! header, and the bus-load check of a field run.
//!
//! Every function here is pure (no file, no device, no clock): the command reads the files and
//! hands their text in, so a flag combination that makes no sense, a Θ file without a joint's
//! entry or a rate the bus cannot carry is reported before a device or an output is opened.

use crate::can::load::{bus_load, node_traffic, LoadError, BITRATE_BPS, TARGET_LOAD};
use crate::can::spec::{BusSpec, SimPlant};
use crate::config::{Choice, Choices, ClockKind, ControllerKind, RunConfig};
use crate::control::controller::JointSetup;
use crate::control::lowlevel::LowLevelParams;
use crate::control::primitive::{Kind, Motion, Theta};
use crate::control::safety::SafetyParams;
use crate::dmp::{Dmp, DmpError};
use crate::drive::plan::DriveEntry;
use crate::drive::{DriveKind, DrivePlan};
use crate::invalid::InvalidValue;
use crate::learn::noise::{Exploration, ExplorationState};
use crate::learn::pi2::Algorithm;
use crate::phase::PhaseSource;
use crate::platform::{JointPlan, Platform, UnknownPlatform};
use crate::session::{self, schema, Attachment, Header, JsonChannel};
use crate::sim::pilot::{Layout, Pilot, Protocol};
use crate::sim::profile::PilotProfile;
use crate::theta::ParamsFile;
use std::collections::BTreeMap;

/// A cause carried as an error, whatever its module's error type.
type Cause = Box<dyn std::error::Error + Send + Sync>;

/// Why a run cannot be planned. Each message names the flag or the file it is about.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// `--learn` or `--explore` with another controller than the CCP.
    #[error("{flag} the CCP's Θ: it needs --controller ccp, not `{controller}`")]
    LearnNeedsCcp {
        /// `--learn learns` or `--explore explores`.
        flag: &'static str,
        /// The controller asked for.
        controller: &'static str,
    },
    /// `--algorithm` without `--learn` or `--explore`.
    #[error("--algorithm chooses the update rule of --learn; add --learn")]
    AlgorithmWithoutLearn,
    /// `--plant` with a simulated bus.
    #[error("--plant is for field buses: a simulated bus names its plant (sim:knee, sim:hualex)")]
    PlantOnSimBus,
    /// `--plant` names no platform.
    #[error("--plant: {0}")]
    Plant(#[source] UnknownPlatform),
    /// `--cycles` beyond the protocol's length.
    #[error("--cycles {asked}: protocol `{protocol}` has only {has} cycles")]
    CyclesBeyondProtocol {
        /// Cycles asked for.
        asked: usize,
        /// The protocol's name.
        protocol: String,
        /// Its cycles.
        has: usize,
    },
    /// The protocol cannot be walked by the pilot.
    #[error("--protocol: {0}")]
    Protocol(#[source] Cause),
    /// The steady traffic of a field run would load the bus above the target.
    #[error(
        "--rate {rate_hz}: the {nodes} would load the 1 Mbit/s bus to {:.1} %, above the {:.0} % target \
         (schemas/can.md, Bus load); use --rate {fits} or lower",
        100.0 * load,
        100.0 * TARGET_LOAD
    )]
    BusLoad {
        /// The rate asked for, Hz.
        rate_hz: f64,
        /// The platform's nodes, by name.
        nodes: &'static str,
        /// The load at that rate, 0–1.
        load: f64,
        /// The highest usual rate that fits, Hz.
        fits: f64,
    },
    /// The steady traffic of a field run's drives and pilot sensors would load the bus above
    /// the target.
    #[error(
        "--rate {rate_hz}: {drives} {kind} drives with their pilot sensors would load the 1 Mbit/s bus to {:.1} %, above the {:.0} % target \
         (schemas/drives.md, Bus load); use --rate {fits} or lower, or one bus per leg (--bus left=…,right=…, docs/field.md)",
        100.0 * load,
        100.0 * TARGET_LOAD
    )]
    DriveLoad {
        /// The rate asked for, Hz.
        rate_hz: f64,
        /// The drives.
        drives: usize,
        /// Their kind, by name.
        kind: &'static str,
        /// The load at that rate, 0–1.
        load: f64,
        /// The highest usual rate that fits, Hz.
        fits: f64,
    },
    /// The steady traffic of one group's bus would load it above the target.
    #[error(
        "--rate {rate_hz}: bus `{group}` ({spec}) with {what} would be loaded to {:.1} %, above the {:.0} % target \
         (schemas/drives.md, Bus load); use --rate {fits} or lower, or move joints to another bus",
        100.0 * load,
        100.0 * TARGET_LOAD
    )]
    GroupLoad {
        /// The rate asked for, Hz.
        rate_hz: f64,
        /// The group.
        group: String,
        /// Its bus, canonical.
        spec: String,
        /// What the bus carries (`2 ak-mit drives and their pilot sensors`).
        what: String,
        /// The load at that rate, 0–1.
        load: f64,
        /// The highest usual rate that fits, Hz.
        fits: f64,
    },
    /// A group names a joint the platform does not have.
    #[error("bus: group `{group}`: no joint `{joint}` on this platform (its joints: {joints}; or their indices 0..{count})")]
    GroupJoint {
        /// The group.
        group: String,
        /// The joint as written.
        joint: String,
        /// The platform's joints, joined with `, `.
        joints: String,
        /// How many joints the platform has.
        count: usize,
    },
    /// A joint on two buses.
    #[error("bus: joint `{joint}` is on two buses, `{first}` and `{second}` (each joint is on exactly one)")]
    JointOnTwoBuses {
        /// The joint.
        joint: &'static str,
        /// The first group.
        first: String,
        /// The second group.
        second: String,
    },
    /// A joint on no bus.
    #[error("bus: joint `{joint}` is on no bus (groups: {groups}; each joint is on exactly one)")]
    JointOnNoBus {
        /// The joint.
        joint: &'static str,
        /// The groups, joined with `, `.
        groups: String,
    },
    /// A group without joints.
    #[error("bus: group `{group}` holds no joint of this platform (its joints: {joints}; a leg group needs the exoskeleton, --plant hualex)")]
    EmptyGroup {
        /// The group.
        group: String,
        /// The platform's joints, joined with `, `.
        joints: String,
    },
    /// `--drive` names no drive kind.
    #[error("--drive: {0}")]
    Drive(#[source] InvalidValue),
    /// The drives' set-up from the flags is refused.
    #[error(transparent)]
    Drives(#[from] crate::drive::plan::DrivePlanError),
    /// The bus load could not be computed (a rate out of range).
    #[error(transparent)]
    Load(#[from] LoadError),
    /// A Θ file without an entry for a joint.
    #[error("{file}: no Θ for joint `{joint}` (the file has: {has})")]
    NoTheta {
        /// The Θ file, as given.
        file: String,
        /// The joint.
        joint: &'static str,
        /// The joints the file has, comma-separated.
        has: String,
    },
    /// A Θ file's exploration state that the configuration's learning cannot resume.
    #[error("{file}: joint {joint}: {source}")]
    Resume {
        /// The Θ file, as given.
        file: String,
        /// The joint.
        joint: &'static str,
        /// Why.
        source: Cause,
    },
    /// A joint's primitive cannot be built.
    #[error(transparent)]
    Motion(#[from] DmpError),
    /// The phase source cannot drive a joint's primitive.
    #[error("phase: {0}")]
    Phase(#[source] Cause),
}

/// What the command line sets over a run configuration; `None` (or `false`) leaves the
/// configuration's value.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `--bus`.
    pub bus: Option<String>,
    /// `--controller`.
    pub controller: Option<ControllerKind>,
    /// `--protocol`.
    pub protocol: Option<String>,
    /// `--pilot`.
    pub pilot: Option<String>,
    /// `--clock`.
    pub clock: Option<ClockKind>,
    /// `--phase`.
    pub phase: Option<PhaseSource>,
    /// `--cycles`.
    pub cycles: Option<u32>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--rate`, Hz.
    pub rate_hz: Option<f64>,
    /// `--learn`: learning needs the CCP, which it selects.
    pub learn: bool,
    /// `--explore`: likewise.
    pub explore: bool,
    /// `--algorithm`, with `--learn` or `--explore` only.
    pub algorithm: Option<Algorithm>,
}

impl Overrides {
    /// Sets the flags over `c` (the caller validates the result). Learning selects the CCP;
    /// a flag that makes no sense with the others is refused.
    pub fn apply(&self, c: &mut RunConfig) -> Result<(), PlanError> {
        let set = |dst: &mut String, v: &Option<String>| {
            if let Some(v) = v {
                dst.clone_from(v);
            }
        };
        set(&mut c.bus, &self.bus);
        if let Some(v) = self.controller {
            c.controller = v.name().into();
        }
        set(&mut c.protocol, &self.protocol);
        set(&mut c.pilot, &self.pilot);
        if let Some(v) = self.clock {
            c.clock = v.name().into();
        }
        if let Some(v) = self.phase {
            c.phase = v.name().into();
        }
        if let Some(n) = self.cycles {
            c.cycles = Some(n as usize);
        }
        if let Some(s) = self.seed {
            c.seed = s;
        }
        if let Some(r) = self.rate_hz {
            c.rate_hz = r;
        }
        if self.learn || self.explore {
            let flag = match self.learn {
                true => "--learn learns",
                false => "--explore explores",
            };
            match self.controller {
                Some(other) if other != ControllerKind::Ccp => {
                    return Err(PlanError::LearnNeedsCcp {
                        flag,
                        controller: other.name(),
                    })
                }
                _ => c.controller = ControllerKind::Ccp.name().into(),
            }
        }
        if let Some(a) = self.algorithm {
            if !self.learn && !self.explore {
                return Err(PlanError::AlgorithmWithoutLearn);
            }
            c.learning.algorithm = a;
        }
        c.motion.dt_s = 1.0 / c.rate_hz;
        Ok(())
    }
}

/// The platform a run drives: a simulated bus names its plant, a field bus takes `plant`
/// (`--plant`; the knee without it).
pub fn platform_of(spec: &BusSpec, plant: Option<&str>) -> Result<Platform, PlanError> {
    match (spec, plant) {
        (BusSpec::Sim(SimPlant::Hualex), None) => Ok(Platform::Exoskeleton),
        (BusSpec::Sim(_), None) => Ok(Platform::Knee),
        (BusSpec::Sim(_), Some(_)) => Err(PlanError::PlantOnSimBus),
        (BusSpec::Groups(_), None) => Ok(Platform::Exoskeleton),
        (_, None) => Ok(Platform::Knee),
        (_, Some(p)) => Platform::parse(p).map_err(PlanError::Plant),
    }
}

/// One field bus of a run and the joints it carries (indices in joint order, ascending).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusPlan {
    /// The group's name (`left`; the spec itself for a run on one bus).
    pub name: String,
    /// Its bus.
    pub spec: BusSpec,
    /// Its joints, indices into the platform's joints, ascending.
    pub joints: Vec<usize>,
}

/// The buses of a field run: one bus with every joint, or one per group of a grouped spec
/// (`--bus left=…,right=…`): a leg group holds the joints of that leg's foot, an explicit one
/// the joints it names (by name or index). Every joint is on exactly one bus.
pub fn bus_groups(spec: &BusSpec, joints: &[JointPlan]) -> Result<Vec<BusPlan>, PlanError> {
    let BusSpec::Groups(groups) = spec else {
        return Ok(vec![BusPlan {
            name: spec.to_string(),
            spec: spec.clone(),
            joints: (0..joints.len()).collect(),
        }]);
    };
    let names = || joints.iter().map(|j| j.name).collect::<Vec<_>>().join(", ");
    let mut owner: Vec<Option<usize>> = vec![None; joints.len()];
    let mut out = Vec::with_capacity(groups.len());
    for (g, group) in groups.iter().enumerate() {
        let mine: Vec<usize> = match &group.joints {
            None => {
                let foot = match group.name.as_str() {
                    "left" => crate::can::protocol::Foot::Left,
                    _ => crate::can::protocol::Foot::Right,
                };
                (0..joints.len())
                    .filter(|&j| joints[j].foot == foot)
                    .collect()
            }
            Some(list) => {
                let mut v = Vec::with_capacity(list.len());
                for name in list {
                    let j = joints
                        .iter()
                        .position(|j| j.name == name)
                        .or_else(|| name.parse::<usize>().ok().filter(|&i| i < joints.len()))
                        .ok_or_else(|| PlanError::GroupJoint {
                            group: group.name.clone(),
                            joint: name.clone(),
                            joints: names(),
                            count: joints.len(),
                        })?;
                    v.push(j);
                }
                v
            }
        };
        if mine.is_empty() {
            return Err(PlanError::EmptyGroup {
                group: group.name.clone(),
                joints: names(),
            });
        }
        let mut sorted = Vec::with_capacity(mine.len());
        for j in mine {
            match owner[j] {
                Some(first) => {
                    return Err(PlanError::JointOnTwoBuses {
                        joint: joints[j].name,
                        first: groups[first].name.clone(),
                        second: group.name.clone(),
                    })
                }
                None => owner[j] = Some(g),
            }
            sorted.push(j);
        }
        sorted.sort_unstable();
        out.push(BusPlan {
            name: group.name.clone(),
            spec: group.bus.clone(),
            joints: sorted,
        });
    }
    if let Some(j) = owner.iter().position(Option::is_none) {
        return Err(PlanError::JointOnNoBus {
            joint: joints[j].name,
            groups: groups
                .iter()
                .map(|g| g.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    Ok(out)
}

/// A bus's load at a rate, Hz.
type LoadAt = Box<dyn Fn(f64) -> Result<f64, LoadError>>;

/// Which joints are on which bus, for the session's `buses` metadata:
/// `left: left_hip, left_knee on slcan:/dev/ttyACM0@1000000; right: …`.
pub fn describe_buses(buses: &[BusPlan], joints: &[JointPlan]) -> String {
    buses
        .iter()
        .map(|b| {
            let names: Vec<&str> = b.joints.iter().map(|&j| joints[j].name).collect();
            format!("{}: {} on {}", b.name, names.join(", "), b.spec)
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The load check of each bus of a grouped field run: the node protocol's traffic of the
/// group's joints and shoes (the main controller's heartbeat on every bus), or the group's
/// drives with their pilot sensors.
pub fn check_group_loads(
    buses: &[BusPlan],
    joints: &[JointPlan],
    drives: Option<&[DrivePlan]>,
    rate_hz: f64,
) -> Result<(), PlanError> {
    for b in buses {
        let (what, load): (String, LoadAt) = match drives {
            Some(d) => {
                let mine: Vec<DrivePlan> = b.joints.iter().map(|&j| d[j]).collect();
                let what = format!(
                    "{} {} drive(s) and their pilot sensors",
                    mine.len(),
                    mine[0].kind().name()
                );
                let f = move |r: f64| bus_load(&crate::drive::plan::traffic(&mine, r), BITRATE_BPS);
                (what, Box::new(f))
            }
            None => {
                let mut feet: Vec<_> = b.joints.iter().map(|&j| joints[j].foot).collect();
                feet.dedup();
                let nodes = crate::can::load::Nodes {
                    name: "group",
                    joints: b.joints.len() as u8,
                    shoes: feet.len() as u8,
                };
                let what = format!("{} joint node(s) and {} shoe(s)", nodes.joints, nodes.shoes);
                let f = move |r: f64| bus_load(&node_traffic(&nodes, r)?, BITRATE_BPS);
                (what, Box::new(f))
            }
        };
        let l = load(rate_hz)?;
        if l > TARGET_LOAD {
            let fits = [1000.0, 500.0, 250.0, 200.0, 100.0]
                .into_iter()
                .find(|&r| load(r).is_ok_and(|l| l <= TARGET_LOAD))
                .unwrap_or(100.0);
            return Err(PlanError::GroupLoad {
                rate_hz,
                group: b.name.clone(),
                spec: b.spec.to_string(),
                what,
                load: l,
                fits,
            });
        }
    }
    Ok(())
}

/// The simulated pilot `profile` walking `protocol` for the joints of `platform`: cut to the
/// configuration's `cycles`, with the pilot's step-to-step variability (seeded).
pub fn simulated_pilot(
    config: &RunConfig,
    profile: &PilotProfile,
    platform: Platform,
    mut protocol: Protocol,
) -> Result<Pilot, PlanError> {
    if let Some(n) = config.cycles {
        if n > protocol.cycles.len() {
            return Err(PlanError::CyclesBeyondProtocol {
                asked: n,
                protocol: protocol.name,
                has: protocol.cycles.len(),
            });
        }
        protocol.cycles.truncate(n);
    }
    let gains = profile.vary(&mut protocol, config.seed);
    Pilot::with_gait(protocol, Layout::of(platform), &profile.gait, gains)
        .map_err(|e| PlanError::Protocol(e.into()))
}

/// Refuses a field run whose steady CAN traffic would load a 1 Mbit/s bus above the target
/// (`can::load`, `schemas/can.md`): the 4-joint exoskeleton at 1 kHz would take 98 %; at
/// 500 Hz it takes 52 %.
pub fn check_bus_load(platform: Platform, rate_hz: f64) -> Result<(), PlanError> {
    let nodes = platform.nodes();
    let load = bus_load(&node_traffic(&nodes, rate_hz)?, BITRATE_BPS)?;
    if load <= TARGET_LOAD {
        return Ok(());
    }
    let fits = [1000.0, 500.0, 250.0, 200.0, 100.0]
        .into_iter()
        .find(|&r| {
            node_traffic(&nodes, r)
                .and_then(|t| bus_load(&t, BITRATE_BPS))
                .is_ok_and(|l| l <= TARGET_LOAD)
        })
        .unwrap_or(100.0);
    Err(PlanError::BusLoad {
        rate_hz,
        nodes: nodes.name,
        load,
        fits,
    })
}

/// Each joint's `safety.state_timeout_s`: its drive's default timeout.
pub fn state_timeouts(config: &RunConfig, joints: &[JointPlan]) -> Vec<f64> {
    joints
        .iter()
        .map(|j| joint_params(config, j).1.state_timeout_s)
        .collect()
}

/// Each joint's name and angle limits, for the drives' start-up check.
pub fn joint_limits<'a>(config: &RunConfig, joints: &'a [JointPlan]) -> Vec<(&'a str, f64, f64)> {
    joints
        .iter()
        .map(|j| {
            let s = joint_params(config, j).1;
            (j.name, s.angle_min_rad, s.angle_max_rad)
        })
        .collect()
}

/// `--drive`: `ccp` (`None`: the node protocol) or a drive kind.
pub fn drive_kind(s: &str) -> Result<Option<DriveKind>, PlanError> {
    match s {
        "ccp" => Ok(None),
        "ak-mit" => Ok(Some(DriveKind::AkMit)),
        "cia402" => Ok(Some(DriveKind::Cia402)),
        _ => Err(PlanError::Drive(InvalidValue::UnknownName {
            what: "drive",
            value: s.into(),
            expected: "ccp, ak-mit or cia402",
        })),
    }
}

/// `--drive` and `--pilot-sensors` applied to the configuration's `drives` (see
/// [`crate::drive::plan::apply_flags`]).
pub fn drive_entries(
    drives: &mut BTreeMap<String, DriveEntry>,
    drive: Option<&str>,
    pilot_sensors: Option<&str>,
    joints: &[JointPlan],
) -> Result<(), PlanError> {
    let kind = drive.map(drive_kind).transpose()?;
    crate::drive::plan::apply_flags(drives, kind, pilot_sensors, joints).map_err(PlanError::Drives)
}

/// Refuses a field run whose drives' steady traffic, with the pilot's sensors beside them,
/// would load the 1 Mbit/s bus above the target (`schemas/drives.md`, Bus load).
pub fn check_drive_load(plans: &[DrivePlan], rate_hz: f64) -> Result<(), PlanError> {
    let load = |r: f64| bus_load(&crate::drive::plan::traffic(plans, r), BITRATE_BPS);
    let l = load(rate_hz)?;
    if l <= TARGET_LOAD {
        return Ok(());
    }
    let fits = [1000.0, 500.0, 250.0, 200.0, 100.0]
        .into_iter()
        .find(|&r| load(r).is_ok_and(|l| l <= TARGET_LOAD))
        .unwrap_or(100.0);
    Err(PlanError::DriveLoad {
        rate_hz,
        drives: plans.len(),
        kind: plans[0].kind().name(),
        load: l,
        fits,
    })
}

/// A Θ file as the command read it: its name in messages, and its content.
#[derive(Debug, Clone, Copy)]
pub struct ParamsInput<'a> {
    /// The file, as given (`--params`).
    pub name: &'a str,
    /// Its content.
    pub file: &'a ParamsFile,
}

/// Θ of every joint of `plan` from a Θ file: the joint's own entry, else the generic one of
/// its kind (`hip`, `knee`).
pub fn thetas(params: ParamsInput, plan: &[JointPlan]) -> Result<Vec<Theta>, PlanError> {
    let joints = &params.file.joints;
    plan.iter()
        .map(|j| {
            let theta = joints.get(j.name).or_else(|| joints.get(j.kind_name()));
            theta.copied().ok_or_else(|| PlanError::NoTheta {
                file: params.name.into(),
                joint: j.name,
                has: joints
                    .keys()
                    .map(String::as_str)
                    .collect::<Vec<_>>()
                    .join(", "),
            })
        })
        .collect()
}

/// Per joint, the exploration distribution a Θ file kept for learning to continue from.
pub type Explorations = Vec<Option<ExplorationState>>;

/// The motion hierarchy of every joint of `plan`. Θ of a CCP joint comes from `params` (its
/// own name, else the generic `hip` or `knee` entry) or the configuration: `theta`, or
/// `learning_start` when `learn`. With `explore` the exploration distribution learning left
/// off at comes from the Θ file too (checked against the configuration's
/// `learning.adaptation`): an offline step continues the optimisation. `learn` with a Θ file
/// starts a new learning run (another pilot, as in the paper's transfer) with the
/// configuration's σ.
pub fn motion_kinds(
    choices: &Choices,
    c: &RunConfig,
    learn: bool,
    explore: bool,
    params: Option<ParamsInput>,
    plan: &[JointPlan],
) -> Result<(Vec<Kind>, Explorations), PlanError> {
    let none = vec![None; plan.len()];
    let kind = match choices.controller {
        ControllerKind::Dmp => Kind::Dmp,
        ControllerKind::Feedback => Kind::Feedback,
        ControllerKind::Ccp => {
            let Some(p) = params else {
                let theta = match learn {
                    true => c.learning_start_theta(),
                    false => c.theta,
                };
                return Ok((vec![Kind::Ccp(theta); plan.len()], none));
            };
            let kinds = thetas(p, plan)?.into_iter().map(Kind::Ccp).collect();
            let mut explorations = none;
            if explore {
                for (e, j) in explorations.iter_mut().zip(plan) {
                    let Some(state) = p.file.exploration.get(j.name) else {
                        continue;
                    };
                    Exploration::resume(&c.learning, state).map_err(|m| PlanError::Resume {
                        file: p.name.into(),
                        joint: j.name,
                        source: m.into(),
                    })?;
                    *e = Some(*state);
                }
            }
            return Ok((kinds, explorations));
        }
    };
    Ok((vec![kind; plan.len()], none))
}

/// The low level and the limits of joint `j`: the configuration's hip or knee values.
pub fn joint_params(config: &RunConfig, j: &JointPlan) -> (LowLevelParams, SafetyParams) {
    match j.hip {
        true => (config.hip_low_level, config.hip_safety),
        false => (config.low_level, config.safety),
    }
}

/// Each joint's set-up: its primitive (`models`, `kinds`, with the configuration's motion
/// parameters at the period `dt_ns` and the phase source of `choices`), the low level and the
/// limits of a hip or a knee, and its foot.
pub fn joint_setups(
    config: &RunConfig,
    choices: &Choices,
    plan: &[JointPlan],
    models: Vec<Dmp>,
    kinds: Vec<Kind>,
    dt_ns: u64,
) -> Result<Vec<JointSetup>, PlanError> {
    let mut motion_params = config.motion;
    motion_params.dt_s = dt_ns as f64 * 1e-9;
    let mut setups = Vec::with_capacity(plan.len());
    for ((j, model), kind) in plan.iter().zip(models).zip(kinds) {
        let (low_level, safety) = joint_params(config, j);
        let motion = Motion::new(kind, model, motion_params)?
            .with_phase_source(choices.phase)
            .map_err(|e| PlanError::Phase(e.into()))?;
        setups.push(JointSetup {
            name: j.name.into(),
            motion,
            low_level,
            safety,
            foot: j.foot,
        });
    }
    Ok(setups)
}

/// The RON files a session stores, by their attachment name.
#[derive(Debug, Clone, Default)]
pub struct Attachments {
    /// The DMP model (`model.ron`), always.
    pub model: String,
    /// The protocol file (`protocol.ron`), when the protocol came from one.
    pub protocol: Option<String>,
    /// The pilot file (`pilot.ron`), when the pilot came from one.
    pub pilot: Option<String>,
    /// The calibration file (`calibration.ron`, its name also in the metadata), when
    /// `--calibration` gave one: (name as given, text).
    pub calibration: Option<(String, String)>,
    /// The Θ file (`params.ron`), when `--params` gave one.
    pub params: Option<String>,
}

/// What the session of a run records besides the ticks.
#[derive(Debug, Clone)]
pub struct Recording<'a> {
    /// The run's joints.
    pub joints: &'a [&'a str],
    /// The simulated pilot's protocol, by name (`None`: a field run, no pilot truth).
    pub protocol: Option<&'a str>,
    /// With the wall clock: `/rt/timing`, `/session/log` and the UTC start time.
    pub wall: bool,
    /// `/can/frames` (`--log-can`), or with `can_buses` one `/can/<bus>/frames` per bus.
    pub can_frames: bool,
    /// The names of the buses of a run on one bus per group of joints (empty: one bus).
    pub can_buses: Vec<String>,
    /// The learning channels (`--learn`, `--explore`).
    pub learning: bool,
    /// `--meta KEY=VALUE`.
    pub meta: &'a [(String, String)],
    /// The buses of a run on one bus per group of joints ([`describe_buses`]), recorded as
    /// the `buses` metadata (`None`: one bus, no such key).
    pub buses: Option<String>,
}

/// The session header of a run of `config`: its joints and configuration, the metadata
/// (bus, controller, pilot, seed, protocol, provenance and `--meta`), the attached RON files and
/// the channels written outside the tick.
pub fn session_header(
    config: &RunConfig,
    rec: Recording,
    files: Attachments,
) -> Result<Header, session::provenance::ProvenanceError> {
    let mut header = Header::new(rec.joints, config.to_commented_ron());
    header.pilot_truth = rec.protocol.is_some();
    header.can_frames = rec.can_frames;
    header.can_buses = rec.can_buses;
    for (k, v) in [
        ("bus", config.bus.clone()),
        ("controller", config.controller.clone()),
        ("pilot", config.pilot.clone()),
        ("seed", config.seed.to_string()),
    ] {
        header.metadata.insert(k.into(), v);
    }
    if let Some(p) = rec.protocol {
        header.metadata.insert("protocol".into(), p.into());
    }
    if let Some(b) = &rec.buses {
        header.metadata.insert("buses".into(), b.clone());
    }
    session::provenance::stamp_run(&mut header.metadata, rec.wall, rec.meta)?;
    let calibration = files.calibration.map(|(name, text)| {
        header.metadata.insert("calibration".into(), name);
        text
    });
    let files = [
        ("model.ron", Some(files.model)),
        ("protocol.ron", files.protocol),
        ("pilot.ron", files.pilot),
        ("calibration.ron", calibration),
        ("params.ron", files.params),
    ];
    for (name, text) in files {
        if let Some(text) = text {
            header.attachments.push(Attachment {
                name: name.into(),
                media_type: session::RON_MEDIA_TYPE.into(),
                data: text.into_bytes(),
            });
        }
    }
    // Every warning `run` prints also goes into a wall-clock session (`/session/log`); a
    // simulated session stays as it was, byte for byte: its warnings are on standard error only.
    let channels = [
        (true, schema::SAFETY_EVENT_TOPIC, &schema::SAFETY_EVENT),
        (rec.wall, schema::RT_TIMING_TOPIC, &schema::RT_TIMING),
        (rec.wall, schema::LOG_TOPIC, &schema::LOG),
        (
            rec.learning,
            schema::CCP_ROLLOUT_TOPIC,
            &schema::CCP_ROLLOUT,
        ),
        (rec.learning, schema::CCP_UPDATE_TOPIC, &schema::CCP_UPDATE),
    ];
    for (_, topic, def) in channels.into_iter().filter(|c| c.0) {
        header.json_channels.push(JsonChannel::new(topic, def));
    }
    Ok(header)
}

/// The UTC time of the session's origin, ns since the epoch: `start_utc` of a wall-clock run
/// (stamped by [`session_header`]), 0 without one.
pub fn epoch_ns(header: &Header) -> u64 {
    header
        .metadata
        .get(session::provenance::START_UTC_KEY)
        .and_then(|s| session::provenance::parse_rfc3339_utc(s).ok())
        .and_then(|t| u64::try_from(t).ok())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn knee_choices(c: &RunConfig) -> Choices {
        c.choices().expect("valid choices")
    }

    #[test]
    fn learning_selects_the_ccp_and_refuses_another_controller() {
        let mut c = RunConfig::default();
        let o = Overrides {
            learn: true,
            ..Overrides::default()
        };
        o.apply(&mut c).expect("--learn alone");
        assert_eq!(c.controller, "ccp");
        let o = Overrides {
            explore: true,
            controller: Some(ControllerKind::Feedback),
            ..Overrides::default()
        };
        let e = o.apply(&mut RunConfig::default()).unwrap_err();
        assert!(matches!(
            e,
            PlanError::LearnNeedsCcp {
                flag: "--explore explores",
                controller: "feedback"
            }
        ));
        let o = Overrides {
            algorithm: Some(Algorithm::PiBB),
            ..Overrides::default()
        };
        assert!(matches!(
            o.apply(&mut RunConfig::default()),
            Err(PlanError::AlgorithmWithoutLearn)
        ));
    }

    #[test]
    fn flags_override_the_configuration_and_set_the_step() {
        let mut c = RunConfig::default();
        let o = Overrides {
            rate_hz: Some(500.0),
            seed: Some(7),
            cycles: Some(3),
            clock: Some(ClockKind::Wall),
            ..Overrides::default()
        };
        o.apply(&mut c).unwrap();
        assert_eq!((c.rate_hz, c.seed, c.cycles), (500.0, 7, Some(3)));
        assert_eq!(c.clock, "wall");
        assert_eq!(c.motion.dt_s, 1.0 / 500.0);
    }

    #[test]
    fn a_simulated_bus_names_its_platform_and_refuses_plant() {
        let hualex = BusSpec::parse("sim:hualex").unwrap();
        assert_eq!(platform_of(&hualex, None).unwrap(), Platform::Exoskeleton);
        assert!(matches!(
            platform_of(&hualex, Some("knee")),
            Err(PlanError::PlantOnSimBus)
        ));
        let field = BusSpec::parse("socketcan:can0").unwrap();
        assert_eq!(
            platform_of(&field, Some("hualex")).unwrap(),
            Platform::Exoskeleton
        );
        assert!(matches!(
            platform_of(&field, Some("ankle")),
            Err(PlanError::Plant(_))
        ));
    }

    #[test]
    fn the_exoskeleton_at_1_khz_overloads_one_bus_and_500_hz_fits() {
        match check_bus_load(Platform::Exoskeleton, 1000.0) {
            Err(PlanError::BusLoad { load, fits, .. }) => {
                assert!(load > TARGET_LOAD, "{load}");
                assert_eq!(fits, 500.0);
            }
            other => panic!("expected a bus-load refusal, got {other:?}"),
        }
        check_bus_load(Platform::Exoskeleton, 500.0).expect("500 Hz fits");
        check_bus_load(Platform::Knee, 1000.0).expect("the knee fits at 1 kHz");
    }

    #[test]
    fn a_theta_file_without_the_joint_is_refused_by_name() {
        let c = RunConfig {
            controller: "ccp".into(),
            ..RunConfig::default()
        };
        let choices = knee_choices(&c);
        let mut file = ParamsFile::parse(include_str!("../../schemas/ccp_params.ron")).unwrap();
        file.joints.clear();
        file.joints.insert("left_hip".into(), c.theta);
        let input = ParamsInput {
            name: "theta.ron",
            file: &file,
        };
        let e = motion_kinds(
            &choices,
            &c,
            false,
            false,
            Some(input),
            Platform::Knee.joints(),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "theta.ron: no Θ for joint `knee` (the file has: left_hip)"
        );
        // The generic entry of the joint's kind serves every joint of that kind.
        file.joints.insert("knee".into(), c.theta);
        let input = ParamsInput {
            name: "theta.ron",
            file: &file,
        };
        let (kinds, _) = motion_kinds(
            &choices,
            &c,
            false,
            false,
            Some(input),
            Platform::Knee.joints(),
        )
        .expect("the knee's entry");
        assert_eq!(kinds, vec![Kind::Ccp(c.theta)]);
    }

    #[test]
    fn learning_without_a_theta_file_starts_from_learning_start() {
        let mut c = RunConfig::shipped_default(Platform::Knee);
        c.controller = "ccp".into();
        let choices = knee_choices(&c);
        let plan = Platform::Knee.joints();
        let (walk, _) = motion_kinds(&choices, &c, false, false, None, plan).unwrap();
        let (learn, _) = motion_kinds(&choices, &c, true, false, None, plan).unwrap();
        assert_eq!(walk, vec![Kind::Ccp(c.theta)]);
        assert_eq!(learn, vec![Kind::Ccp(c.learning_start_theta())]);
        assert_ne!(walk, learn, "the shipped default learns from another Θ");
    }

    #[test]
    fn the_header_records_what_the_run_records() {
        let c = RunConfig::default();
        let rec = Recording {
            joints: &["knee"],
            protocol: Some("paper-sine"),
            wall: false,
            can_frames: true,
            can_buses: Vec::new(),
            learning: true,
            meta: &[("subject".into(), "S01".into())],
            buses: None,
        };
        let files = Attachments {
            model: "(model)".into(),
            params: Some("(params)".into()),
            ..Attachments::default()
        };
        let h = session_header(&c, rec, files).unwrap();
        assert!(h.pilot_truth && h.can_frames);
        assert_eq!(h.metadata["protocol"], "paper-sine");
        assert_eq!(h.metadata["subject"], "S01");
        let names: Vec<&str> = h.attachments.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["model.ron", "params.ron"]);
        let topics: Vec<&str> = h.json_channels.iter().map(|c| c.topic.as_str()).collect();
        assert_eq!(
            topics,
            [
                schema::SAFETY_EVENT_TOPIC,
                schema::CCP_ROLLOUT_TOPIC,
                schema::CCP_UPDATE_TOPIC
            ]
        );
        assert_eq!(epoch_ns(&h), 0, "a simulated session has no UTC origin");
    }
}

#[cfg(test)]
mod group_tests {
    use super::*;
    use crate::can::load::{bus_load, BITRATE_BPS};

    fn legs() -> Vec<BusPlan> {
        let spec = BusSpec::parse("left=slcan:/dev/a,right=slcan:/dev/b").unwrap();
        bus_groups(&spec, Platform::Exoskeleton.joints()).unwrap()
    }

    #[test]
    fn leg_groups_hold_their_legs_joints_and_explicit_groups_name_them() {
        let b = legs();
        assert_eq!(
            (b[0].name.as_str(), b[0].joints.as_slice()),
            ("left", &[0, 1][..])
        );
        assert_eq!(
            (b[1].name.as_str(), b[1].joints.as_slice()),
            ("right", &[2, 3][..])
        );
        let joints = Platform::Exoskeleton.joints();
        assert_eq!(
            describe_buses(&b, joints),
            "left: left_hip, left_knee on slcan:/dev/a@1000000; right: right_hip, right_knee on slcan:/dev/b@1000000"
        );
        let spec = BusSpec::parse("hips(left_hip,2)=slcan:/dev/a,knees(3,left_knee)=slcan:/dev/b")
            .unwrap();
        let b = bus_groups(&spec, joints).unwrap();
        assert_eq!(
            (b[0].joints.as_slice(), b[1].joints.as_slice()),
            (&[0, 2][..], &[1, 3][..])
        );
        let spec = BusSpec::parse("a(0,1,2)=slcan:/dev/a,b(2,3)=slcan:/dev/b").unwrap();
        assert!(matches!(
            bus_groups(&spec, joints),
            Err(PlanError::JointOnTwoBuses {
                joint: "right_hip",
                ..
            })
        ));
        let spec = BusSpec::parse("a(0,1,9)=slcan:/dev/a").unwrap();
        assert!(
            matches!(bus_groups(&spec, joints), Err(PlanError::GroupJoint { joint, .. }) if joint == "9")
        );
        let one = BusSpec::parse("slcan:/dev/a").unwrap();
        assert_eq!(bus_groups(&one, joints).unwrap()[0].joints, [0, 1, 2, 3]);
    }

    /// The per-bus loads of docs/field.md's table, to 0.1 %.
    #[test]
    fn per_leg_loads_match_the_documented_table() {
        let joints = Platform::Exoskeleton.joints();
        let leg = |kind: Option<DriveKind>, sensors: &str, hz: f64| -> f64 {
            let Some(kind) = kind else {
                let nodes = crate::can::load::Nodes {
                    name: "leg",
                    joints: 2,
                    shoes: 1,
                };
                return bus_load(&node_traffic(&nodes, hz).unwrap(), BITRATE_BPS).unwrap();
            };
            let plans: Vec<DrivePlan> = joints[..2]
                .iter()
                .enumerate()
                .map(|(j, joint)| {
                    DriveEntry::uniform(kind, j)
                        .with_pilot_sensors(sensors, j, joint)
                        .unwrap()
                        .plan_for("d", hz, 0.02, joint)
                        .unwrap()
                })
                .collect();
            bus_load(&crate::drive::plan::traffic(&plans, hz), BITRATE_BPS).unwrap()
        };
        let cases = [
            (None, "", 1000.0, 0.4920),
            (None, "", 500.0, 0.2620),
            (Some(DriveKind::AkMit), "none", 1000.0, 0.5400),
            (Some(DriveKind::AkMit), "node", 1000.0, 0.8103),
            (Some(DriveKind::AkMit), "node", 500.0, 0.4053),
            (Some(DriveKind::Cia402), "none", 1000.0, 0.7083),
            (Some(DriveKind::Cia402), "dbc", 1000.0, 0.9732),
            (Some(DriveKind::Cia402), "dbc", 500.0, 0.4883),
        ];
        for (kind, sensors, hz, expected) in cases {
            let l = leg(kind, sensors, hz);
            assert!(
                (l - expected).abs() < 1e-3,
                "{kind:?} {sensors} {hz} Hz: {l}"
            );
        }
        // The grouped check accepts 54 % per leg and refuses 81 %.
        let b = legs();
        let plans = |s: &str| -> Vec<DrivePlan> {
            joints
                .iter()
                .enumerate()
                .map(|(j, joint)| {
                    DriveEntry::uniform(DriveKind::AkMit, j)
                        .with_pilot_sensors(s, j, joint)
                        .unwrap()
                        .plan_for("d", 1000.0, 0.02, joint)
                        .unwrap()
                })
                .collect()
        };
        check_group_loads(&b, joints, Some(&plans("none")), 1000.0).unwrap();
        match check_group_loads(&b, joints, Some(&plans("node")), 1000.0) {
            Err(PlanError::GroupLoad {
                group, load, fits, ..
            }) => {
                assert_eq!((group.as_str(), fits), ("left", 500.0));
                assert!((load - 0.81).abs() < 1e-3, "{load}");
            }
            other => panic!("{other:?}"),
        }
        check_group_loads(&b, joints, None, 1000.0).unwrap();
    }
}
