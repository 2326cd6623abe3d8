//! The configuration of a `ccp run`: plant, pilot, protocol, sensors, controller, gains,
//! limits, seed — everything a run depends on, as one RON document (`kind: "run_config"`).
//! Command-line flags override it; the session records the configuration it ran with.
//!
//! Two sets of defaults. With no `--config`, `run` starts from the project's best known set-up
//! for the platform, shipped as `data/config/default-knee.ron` and
//! `data/config/default-exoskeleton.ron` ([`RunConfig::shipped_default`]: the CCP with
//! lag-matched coupling, learning in the reduced parameterisation). A configuration file is
//! read over the paper's set-up ([`RunConfig::default`], written out in full as
//! `data/config/paper.ron`): a field it leaves out takes the paper's value, so a file written
//! for an earlier `ccp` runs as it did. `ccp run --print-config` prints every field of the
//! configuration a run would use, commented; unknown fields are refused, and
//! [`RunConfig::validate`] names the field and value that is wrong.

use crate::control::ccp::ThetaError;
use crate::control::lowlevel::LowLevelParams;
use crate::control::primitive::{MotionParams, Theta};
use crate::control::safety::SafetyParams;
use crate::control::safety::SafetyParamsError;
use crate::invalid::{ArtifactError, InvalidValue};
use crate::learn::params::LearnParamsError;
use crate::learn::schedule::LearnParams;
use crate::ron_error::RonError;
use crate::sim::faults::FaultError;
use crate::sim::hualex::HualexParams;
use crate::sim::knee::KneeParams;
use crate::sim::sensors::SensorParams;
use serde::{Deserialize, Serialize};

/// The `format_version` of run configurations.
pub const FORMAT_VERSION: u32 = 1;
/// The `kind` of run configurations.
pub const KIND: &str = "run_config";

/// Buses `run` accepts.
pub const BUSES: &str = crate::can::spec::FORMS;
/// Controllers `run` accepts.
pub const CONTROLLERS: &str = "dmp, ccp, feedback";

/// A closed set of named values: a configuration field or a flag whose value is one of a
/// list (the command line lists them in `--help` and completions; the library parses them with
/// the messages the user sees).
pub trait Choice: Sized + Copy + PartialEq + Send + Sync + 'static {
    /// Every value, in the order help lists them.
    const ALL: &'static [Self];
    /// The value's name in files and on the command line.
    fn name(self) -> &'static str;
    /// The value called `s`, or an error that names it and lists the valid ones.
    fn parse(s: &str) -> Result<Self, InvalidValue>;
}

/// The loop's time source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockKind {
    /// As fast as the machine goes, deterministic.
    Sim,
    /// Real time: each tick waits for its absolute deadline.
    Wall,
}

impl Choice for ClockKind {
    const ALL: &'static [Self] = &[ClockKind::Sim, ClockKind::Wall];
    fn name(self) -> &'static str {
        match self {
            ClockKind::Sim => "sim",
            ClockKind::Wall => "wall",
        }
    }
    fn parse(s: &str) -> Result<Self, InvalidValue> {
        match s {
            "sim" => Ok(ClockKind::Sim),
            "wall" => Ok(ClockKind::Wall),
            _ => Err(InvalidValue::UnknownName {
                what: "clock",
                value: s.to_string(),
                expected: "sim or wall",
            }),
        }
    }
}

/// The motion hierarchy of every joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// DMP-HIL, the paper's baseline (Sec. III-A2).
    Dmp,
    /// The coupled cooperative primitive, eqs (6)–(8).
    Ccp,
    /// Follow the inclinometer.
    Feedback,
}

impl Choice for ControllerKind {
    const ALL: &'static [Self] = &[
        ControllerKind::Dmp,
        ControllerKind::Ccp,
        ControllerKind::Feedback,
    ];
    fn name(self) -> &'static str {
        match self {
            ControllerKind::Dmp => "dmp",
            ControllerKind::Ccp => "ccp",
            ControllerKind::Feedback => "feedback",
        }
    }
    fn parse(s: &str) -> Result<Self, InvalidValue> {
        Self::ALL
            .iter()
            .copied()
            .find(|c| c.name() == s)
            .ok_or_else(|| InvalidValue::UnknownName {
                what: "controller",
                value: s.to_string(),
                expected: "one of: dmp, ccp, feedback",
            })
    }
}

impl Choice for crate::phase::PhaseSource {
    const ALL: &'static [Self] = crate::phase::PhaseSource::ALL;
    fn name(self) -> &'static str {
        crate::phase::PhaseSource::name(self)
    }
    fn parse(s: &str) -> Result<Self, InvalidValue> {
        crate::phase::PhaseSource::parse(s)
    }
}

impl Choice for crate::learn::pi2::Algorithm {
    const ALL: &'static [Self] = &[
        crate::learn::pi2::Algorithm::Pi2,
        crate::learn::pi2::Algorithm::PiBB,
    ];
    fn name(self) -> &'static str {
        crate::learn::pi2::Algorithm::name(self)
    }
    fn parse(s: &str) -> Result<Self, InvalidValue> {
        crate::learn::pi2::Algorithm::parse(s)
    }
}

/// A run configuration's choices, typed: what [`RunConfig::validate`] checked, so that no
/// command compares strings.
#[derive(Debug, Clone, PartialEq)]
pub struct Choices {
    /// The bus.
    pub bus: crate::can::spec::BusSpec,
    /// The time source.
    pub clock: ClockKind,
    /// The motion hierarchy.
    pub controller: ControllerKind,
    /// The simulated pilot's body: A, B or C (`None`: a pilot file, `kind: "pilot"`, which
    /// the command reads).
    pub pilot: Option<crate::sim::pilot::PilotBody>,
    /// The primitives' phase source.
    pub phase: crate::phase::PhaseSource,
}

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// [`KIND`].
    pub kind: String,
    /// Bus: `sim:knee` (`sim` is the same), `sim:hualex`, or a field bus
    /// (`slcan:<device>[@bitrate]`, `socketcan:<iface>`; see `can::spec`).
    pub bus: String,
    /// `sim` (as fast as possible, deterministic) or `wall`.
    pub clock: String,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Seed of every random source (sensor noise, seeded protocols).
    pub seed: u64,
    /// Gait cycles to run (None: the whole protocol).
    pub cycles: Option<usize>,
    /// `dmp`, `ccp` or `feedback`.
    pub controller: String,
    /// Pilot protocol (see `sim::pilot`).
    pub protocol: String,
    /// Pilot A, B or C, or a pilot file (`kind: "pilot"`, `schemas/pilot.md`).
    pub pilot: String,
    /// Θ of the CCP when no `--params` file is given.
    pub theta: Theta,
    /// Θ a `--learn` run starts from when no `--params` file is given; `None`: `theta` (the
    /// paper's runs learn from their hand-set Θ; the reduced parameterisation's bounds pin
    /// k_p = 1, so its learning starts elsewhere than the hand-set Θ of a run without learning).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_start: Option<Theta>,
    /// The knee platform.
    pub knee: KneeParams,
    /// The 4-joint exoskeleton's legs (lengths come from the pilot).
    pub hualex: HualexParams,
    /// Sensors.
    pub sensors: SensorParams,
    /// Motion hierarchy settings (its `dt_s` is set from `rate_hz`).
    pub motion: MotionParams,
    /// Low-level controller of a knee (the platform's, and the exoskeleton's knees).
    pub low_level: LowLevelParams,
    /// Safety limits of a knee.
    pub safety: SafetyParams,
    /// Low-level controller of the exoskeleton's hips (a field it leaves out takes the hips'
    /// default, not the knee's).
    #[serde(with = "HipLowLevel")]
    pub hip_low_level: LowLevelParams,
    /// Safety limits of the exoskeleton's hips (a field it leaves out takes the hips' default,
    /// −30° to 120°, not the knee's −10° to 130°).
    #[serde(with = "HipSafety")]
    pub hip_safety: SafetyParams,
    /// Online learning of Θ (`run --learn`).
    pub learning: LearnParams,
    /// Faults injected into the simulated nodes and link (`sim::faults`); none by default.
    /// Their randomness is seeded by `seed`.
    pub faults: Vec<crate::sim::faults::FaultSpec>,
    /// Where the primitives' phase and period come from: `heel-strike` (the paper's) or
    /// `oscillator` (`phase`). Written only when not the default, so that a default
    /// configuration, and every session made with one, reads as before.
    #[serde(skip_serializing_if = "is_heel_strike")]
    pub phase: String,
    /// Commercial drives per joint (`drive::plan`); empty: the node protocol. Not written
    /// when empty, so the default configuration reads as before.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub drives: std::collections::BTreeMap<String, crate::drive::plan::DriveEntry>,
}

/// `hip_low_level` as written in a file: the fields of [`LowLevelParams`], each left out taking
/// [`LowLevelParams::hip`]'s value (a plain `LowLevelParams` would take the knee's defaults).
#[derive(Serialize, Deserialize)]
#[serde(
    remote = "LowLevelParams",
    rename = "LowLevelParams",
    deny_unknown_fields,
    default = "LowLevelParams::hip"
)]
struct HipLowLevel {
    kp_nm_per_rad: f64,
    kd_nms_per_rad: f64,
    inertia_kgm2: f64,
    gravity_nm: f64,
    viscous_nms_per_rad: f64,
    torque_limit_nm: f64,
}

/// `hip_safety` as written in a file: the fields of [`SafetyParams`], each left out taking
/// [`SafetyParams::hip`]'s value (a plain `SafetyParams` would take the knee's limits, −10°
/// to 130°, for a hip whose range is −30° to 120°).
#[derive(Serialize, Deserialize)]
#[serde(
    remote = "SafetyParams",
    rename = "SafetyParams",
    deny_unknown_fields,
    default = "SafetyParams::hip"
)]
struct HipSafety {
    angle_min_rad: f64,
    angle_max_rad: f64,
    velocity_limit_rad_s: f64,
    state_timeout_s: f64,
    max_link_errors: u32,
    pilot_margin_rad: f64,
    safe_state: crate::control::safety::SafeState,
    startup_timeout_s: f64,
    ramp_in_s: f64,
    soft_angle_rad: f64,
    soft_velocity_frac: f64,
    encoder_window_s: f64,
    encoder_tolerance_rad: f64,
    encoder_tolerance_frac: f64,
    pilot_freeze_travel_rad: f64,
}

fn is_heel_strike(s: &str) -> bool {
    s == crate::phase::PhaseSource::HeelStrike.name()
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            format_version: FORMAT_VERSION,
            kind: KIND.into(),
            bus: "sim:knee".into(),
            clock: "sim".into(),
            rate_hz: 1000.0,
            seed: 1,
            cycles: None,
            controller: "dmp".into(),
            protocol: "paper-sine".into(),
            pilot: "A".into(),
            theta: Theta {
                c_k: 2.0,
                c_d: 0.0,
                k_p: 40.0,
                k_d: 0.0,
            },
            learning_start: None,
            knee: KneeParams::default(),
            hualex: HualexParams::default(),
            sensors: SensorParams::default(),
            motion: MotionParams::default(),
            low_level: LowLevelParams::default(),
            safety: SafetyParams::default(),
            hip_low_level: LowLevelParams::hip(),
            hip_safety: SafetyParams::hip(),
            learning: LearnParams::default(),
            faults: Vec::new(),
            phase: crate::phase::PhaseSource::HeelStrike.name().into(),
            drives: std::collections::BTreeMap::new(),
        }
    }
}

/// One comment per field, for `--print-config`.
const COMMENTS: &[(&str, &str)] = &[
    ("format_version", "format of this file"),
    ("kind", "always \"run_config\""),
    (
        "bus",
        "sim:knee (the single-DOF platform), sim:hualex (4 joints); field buses (clock wall): slcan:<device>[@bitrate], socketcan:<iface>",
    ),
    (
        "clock",
        "sim: as fast as possible, deterministic; wall: real time",
    ),
    ("rate_hz", "control rate, Hz"),
    ("seed", "seed of sensor noise and seeded protocols"),
    ("cycles", "gait cycles to run; None = the whole protocol"),
    (
        "controller",
        "dmp (DMP-HIL), ccp (eqs 6-8), feedback (follow the inclinometer)",
    ),
    (
        "protocol",
        "paper-sine, irregular, learning[:N], walk:<speed>[@terrain]*<n>,...",
    ),
    (
        "pilot",
        "A (1.70 m, 75 kg), B (1.76 m, 85 kg), C (1.80 m, 100 kg)",
    ),
    ("theta", "Θ of the CCP when no --params file is given"),
    (
        "learning_start",
        "Θ a --learn run starts from when no --params file is given (absent: theta)",
    ),
    ("c_k", "eq (8): scaling of I at velocity level"),
    ("c_d", "eq (7): scaling of dI/dt at acceleration level"),
    ("k_p", "eq (6): stiffness of the impedance model, 1/rad"),
    ("k_d", "eq (6): damping of the impedance model, s/rad"),
    (
        "knee",
        "the knee platform (sim::knee); the controller never sees these",
    ),
    ("mass_kg", "exo shank link mass"),
    ("com_m", "knee to the link's centre of mass"),
    ("inertia_kgm2", "inertia about the knee"),
    ("viscous_nms_per_rad", "viscous friction"),
    ("coulomb_nm", "Coulomb friction"),
    ("torque_limit_nm", "motor / command torque limit"),
    (
        "strap_stiffness_nm_per_rad",
        "true strap stiffness (unknown to the controller)",
    ),
    (
        "strap_damping_nms_per_rad",
        "true strap damping (unknown to the controller)",
    ),
    (
        "hualex",
        "the 4-joint exoskeleton (sim::hualex); cuff stiffness belongs to the pilot",
    ),
    ("thigh_mass_kg", "exo thigh link mass"),
    (
        "thigh_com_frac",
        "its centre of mass, fraction of the length from the hip",
    ),
    (
        "thigh_gyration_frac",
        "its radius of gyration, fraction of the length",
    ),
    ("shank_mass_kg", "exo shank link mass"),
    (
        "shank_com_frac",
        "its centre of mass, fraction of the length from the knee",
    ),
    (
        "shank_gyration_frac",
        "its radius of gyration, fraction of the length",
    ),
    ("hip_torque_limit_nm", "hip motor torque limit"),
    ("knee_torque_limit_nm", "knee motor torque limit"),
    (
        "thigh_cuff_frac",
        "thigh cuff position, fraction from the hip",
    ),
    (
        "shank_cuff_frac",
        "shank cuff position, fraction from the knee",
    ),
    ("hip_low_level", "the exoskeleton hips' low level"),
    ("hip_safety", "the exoskeleton hips' limits"),
    (
        "learning",
        "online learning of Θ with --learn (learn::schedule, Table I)",
    ),
    ("algorithm", "pi2 (the paper's, eqs 12-16) or pibb"),
    (
        "cost_signal",
        "eq (11) per step: step (on step-mean angles) or tick (per-tick filtered derivatives)",
    ),
    (
        "baseline",
        "b: costs weighted 1/(1 + S/b), S the pilot's surprise; 0 = raw costs (the paper)",
    ),
    ("update", "the update rule's settings (learn::pi2)"),
    ("steps", "ρ: normalised time steps per cycle (Table II: 50)"),
    ("rollouts", "K: noisy cycles per update (Table II: 4)"),
    (
        "temperature_h",
        "h of eq (14); 1/λ with the paper's λ = 0.9",
    ),
    ("control_cost", "c of H = c·I in eq (13)"),
    ("sigma", "exploration SD of [c_k, c_d, k_p, k_d]"),
    ("sigma_decay", "σ is multiplied by this after each update"),
    (
        "adaptation",
        "decay (σ × sigma_decay) or cma (covariance matrix adaptation, learn::noise)",
    ),
    ("cma_rate", "cma: C ← (1 − rate) C + rate · weighted covariance"),
    ("sigma_floor", "cma: no SD below this fraction of its initial σ"),
    ("sigma_ceiling", "cma: no SD above this multiple of its initial σ"),
    ("theta_min", "lower bounds of Θ"),
    ("theta_max", "upper bounds of Θ"),
    ("eta", "η: an evaluation with R below it ends learning"),
    (
        "tolerance",
        "converged when the last 3 evaluations are within this of the best",
    ),
    (
        "min_updates",
        "no convergence by the tolerance rule before this many updates (0: the paper's)",
    ),
    (
        "converge_on_steady",
        "only evaluations with surprise S ≤ baseline count for convergence",
    ),
    (
        "guard_factor",
        "an evaluation worse than this × the best reverts Θ to the best (0: off)",
    ),
    (
        "guard_shrink",
        "σ is multiplied by this when the guard reverts",
    ),
    ("sensors", "sensor imperfections (sim::sensors)"),
    (
        "encoder_counts_per_rev",
        "absolute joint encoder resolution",
    ),
    ("encoder_velocity_noise_rad_s", "velocity noise, 1 SD"),
    (
        "inclinometer_noise_deg",
        "pilot-angle noise of the strap inclinometers, 1 SD",
    ),
    ("inclinometer_lag_s", "first-order lag of the inclinometers"),
    ("heel_strike_jitter_s", "plantar-sensor timing jitter, 1 SD"),
    ("motion", "motion hierarchy (control::primitive)"),
    ("dt_s", "set from rate_hz"),
    (
        "derivative_filter_s",
        "time constant of the filtered derivatives of θ_h and I",
    ),
    (
        "refit_forgetting",
        "RLS forgetting per cycle when the DMP is refitted",
    ),
    ("max_cycle_s", "longest cycle the refit buffer holds"),
    (
        "min_cycle_s",
        "shorter cycles are not refitted (spurious heel strikes)",
    ),
    (
        "coupling_lag_s",
        "0: eq (6) as in the paper; > 0: the encoder lagged like the inclinometer",
    ),
    ("low_level", "computed torque + PD (control::lowlevel)"),
    ("kp_nm_per_rad", "PD stiffness"),
    ("kd_nms_per_rad", "PD damping"),
    ("gravity_nm", "nominal m g l of the link"),
    (
        "safety",
        "limits, watchdog; the safe state latches (control::safety)",
    ),
    ("angle_min_rad", "lowest allowed joint angle"),
    ("angle_max_rad", "highest allowed joint angle"),
    ("velocity_limit_rad_s", "largest allowed |velocity|"),
    (
        "state_timeout_s",
        "watchdog: longest time without a valid state frame",
    ),
    (
        "max_link_errors",
        "state frames in a row failing the E2E check (CRC, alive counter) before a fault",
    ),
    (
        "pilot_margin_rad",
        "how far outside the angle range the inclinometer may read before a fault",
    ),
    (
        "safe_state",
        "the safe state's command: damping (node safe mode) or zero_torque (motor off)",
    ),
    (
        "startup_timeout_s",
        "start-up: every node's heartbeat and first valid state within this, or a fault",
    ),
    (
        "ramp_in_s",
        "start-up: the commanded torque ramps in over this once every node is up",
    ),
    (
        "faults",
        "faults injected into the simulated nodes and link (sim::faults, docs/faults.md): FrameLoss, LossBurst, Delay, Reorder, BitFlip, CorruptCrc, Silence, EStop, Stuck, NoisySensor, NanSensor, Inclinometer",
    ),
    (
        "drives",
        "commercial drives per joint (drive::plan, docs/field.md): {\"knee\": (kind: \"ak-mit\", can_id: 1, model: \"AK80-9\")}; empty: the node protocol",
    ),
    (
        "soft_angle_rad",
        "soft limit: torque towards an angle limit ramps to 0 within this of it",
    ),
    (
        "soft_velocity_frac",
        "soft limit: torque along the motion ramps to 0 above this fraction of the velocity limit",
    ),
    (
        "encoder_window_s",
        "encoder plausibility: the angle's change over each window must match ∫ velocity (0: off)",
    ),
    (
        "encoder_tolerance_rad",
        "allowed mismatch per window: this plus encoder_tolerance_frac of the integrated motion",
    ),
    ("encoder_tolerance_frac", "see encoder_tolerance_rad"),
    (
        "pilot_freeze_travel_rad",
        "inclinometer plausibility: a reading unchanged over an encoder window in which the joint travels more than this is stuck (0: off)",
    ),
];

/// The shipped default configurations, per platform (`data/config/default-<platform>.ron`).
const SHIPPED_DEFAULTS: [(crate::platform::Platform, &str, &str); 2] = [
    (
        crate::platform::Platform::Knee,
        "data/config/default-knee.ron",
        include_str!("../data/config/default-knee.ron"),
    ),
    (
        crate::platform::Platform::Exoskeleton,
        "data/config/default-exoskeleton.ron",
        include_str!("../data/config/default-exoskeleton.ron"),
    ),
];

/// Why a run configuration was refused: it does not parse, is another artifact, or a field
/// is out of range (the variant names the field and carries the value).
#[derive(Debug, Clone, thiserror::Error)]
pub enum ConfigError {
    /// The RON does not parse, or a field has the wrong type or is unknown.
    #[error(transparent)]
    Syntax(#[from] RonError),
    /// Another kind of artifact, or another format version.
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
    /// `bus` is not a bus spec.
    #[error(transparent)]
    Bus(#[from] crate::can::spec::SpecError),
    /// `clock`, `controller` or `phase` names no value of its set.
    #[error("{field}: {source}")]
    Choice {
        /// The field.
        field: &'static str,
        /// The name and the valid ones.
        #[source]
        source: InvalidValue,
    },
    /// A field bus with the simulated clock.
    #[error("clock: a field bus ({bus}) runs in real time: clock must be wall (--clock wall), not `{clock}`")]
    FieldBusClock {
        /// The bus.
        bus: crate::can::spec::BusSpec,
        /// The clock given.
        clock: String,
    },
    /// `pilot` is neither a built-in pilot nor a file.
    #[error("pilot: {source} or a FILE.ron")]
    Pilot {
        /// The name and the built-in ones.
        #[source]
        source: InvalidValue,
    },
    /// A number (or count) out of its range: `rate_hz`, `cycles`, `plant.*`, `sensors.*`,
    /// `hualex.*`, `low_level.*`, `motion.*`.
    #[error(transparent)]
    Value(#[from] InvalidValue),
    /// `theta` or `learning_start` is not a usable Θ.
    #[error("{field}: {source}")]
    Theta {
        /// `theta` or `learning_start`.
        field: &'static str,
        /// The component and its value.
        #[source]
        source: ThetaError,
    },
    /// A `safety` or `hip_safety` value.
    #[error(transparent)]
    Safety(#[from] SafetyParamsError),
    /// The knee's and the hip's safe states differ.
    #[error("safety.safe_state ({knee:?}) and hip_safety.safe_state ({hip:?}) differ: the safe state is one for the whole exoskeleton")]
    SafeStates {
        /// `safety.safe_state`.
        knee: crate::control::safety::SafeState,
        /// `hip_safety.safe_state`.
        hip: crate::control::safety::SafeState,
    },
    /// A `learning` value.
    #[error(transparent)]
    Learning(#[from] LearnParamsError),
    /// Faults with a field bus.
    #[error("faults are injected into the simulated nodes; bus `{bus}` is a field bus")]
    FaultsOnFieldBus {
        /// The bus given.
        bus: String,
    },
    /// A fault's values, or its joint.
    #[error(transparent)]
    Fault(#[from] FaultError),
}

impl ConfigError {
    /// The field a range error names (`rate_hz`, `low_level.knee.kp_nm_per_rad`), if it is
    /// one.
    pub fn field(&self) -> Option<&str> {
        match self {
            ConfigError::Value(v) => v.field(),
            ConfigError::Safety(SafetyParamsError::Value(v)) => v.field(),
            ConfigError::Learning(LearnParamsError::Value(v)) => v.field(),
            ConfigError::Choice { field, .. } | ConfigError::Theta { field, .. } => Some(field),
            _ => None,
        }
    }
}

/// The paper's set-up for the CCP, every field written out (`data/config/paper.ron`).
pub const PAPER: &str = include_str!("../data/config/paper.ron");

impl RunConfig {
    /// The configuration `run` uses on `platform` when no `--config` is given: the project's
    /// best known set-up (`data/config/default-<platform>.ron`, read over the paper's values
    /// like any configuration file). The CCP with lag-matched coupling (eq 6 compares the
    /// inclinometer with the encoder lagged alike) and the hand-set Θ; `--learn` learns in
    /// the reduced parameterisation (k_p pinned at 1) from Θ = (0, 0, 1, 0), with the
    /// platform's exploration and bounds. README's Table III and docs/learning.md measure both
    /// against the paper's set-up.
    pub fn shipped_default(platform: crate::platform::Platform) -> RunConfig {
        let (_, name, text) = SHIPPED_DEFAULTS
            .iter()
            .find(|(p, _, _)| *p == platform)
            .expect("every platform has a shipped default");
        Self::parse(text).unwrap_or_else(|e| panic!("{name} does not parse: {e}"))
    }

    /// Θ a `--learn` run starts from when no `--params` file is given.
    pub fn learning_start_theta(&self) -> Theta {
        self.learning_start.unwrap_or(self.theta)
    }

    /// Parses a RON configuration (every field optional, unknown fields refused).
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        // The kind first, so that another artifact is named as such rather than by the first
        // of its fields that a configuration does not have.
        #[derive(serde::Deserialize)]
        struct Kind {
            #[serde(default)]
            kind: String,
        }
        if let Ok(Kind { kind: k }) = ron::from_str::<Kind>(text) {
            if !k.is_empty() && k != KIND {
                return Err(ArtifactError::wrong_kind(k, KIND).into());
            }
        }
        let c: RunConfig = ron::from_str(text).map_err(|e| RonError::new(text, e))?;
        if c.kind != KIND {
            return Err(ArtifactError::wrong_kind(c.kind, KIND).into());
        }
        if c.format_version != FORMAT_VERSION {
            return Err(ArtifactError::version(c.format_version, FORMAT_VERSION).into());
        }
        Ok(c)
    }

    /// The configuration's choices, typed (checked as [`validate`](Self::validate) checks
    /// them, with the same messages).
    pub fn choices(&self) -> Result<Choices, ConfigError> {
        let choice = |field: &'static str| move |source| ConfigError::Choice { field, source };
        let bus = crate::can::spec::BusSpec::parse(&self.bus)?;
        let clock = ClockKind::parse(&self.clock).map_err(choice("clock"))?;
        if bus.is_field() && clock != ClockKind::Wall {
            return Err(ConfigError::FieldBusClock {
                bus,
                clock: self.clock.clone(),
            });
        }
        let controller = ControllerKind::parse(&self.controller).map_err(choice("controller"))?;
        let pilot = match self.pilot.ends_with(".ron") {
            true => None,
            false => Some(
                crate::sim::pilot::PilotBody::parse(&self.pilot)
                    .map_err(|source| ConfigError::Pilot { source })?,
            ),
        };
        let phase = crate::phase::PhaseSource::parse(&self.phase).map_err(choice("phase"))?;
        Ok(Choices {
            bus,
            clock,
            controller,
            pilot,
            phase,
        })
    }

    /// Checks every value, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let choices = self.choices()?;
        if !(self.rate_hz >= 10.0 && self.rate_hz <= 100_000.0) {
            return Err(InvalidValue::out_of_range(
                "rate_hz",
                self.rate_hz,
                "between 10 and 100000",
            )
            .into());
        }
        if self.cycles == Some(0) {
            return Err(InvalidValue::AtLeastOne {
                field: "cycles".into(),
            }
            .into());
        }
        let theta = |field: &'static str| move |source| ConfigError::Theta { field, source };
        self.theta.validate().map_err(theta("theta"))?;
        if let Some(t) = &self.learning_start {
            t.validate().map_err(theta("learning_start"))?;
        }
        self.knee.validate()?;
        self.sensors.validate()?;
        self.hualex.validate()?;
        self.low_level.validate("knee")?;
        self.safety.validate("knee")?;
        self.hip_low_level.validate("hip")?;
        self.hip_safety.validate("hip")?;
        if self.hip_safety.safe_state != self.safety.safe_state {
            return Err(ConfigError::SafeStates {
                knee: self.safety.safe_state,
                hip: self.hip_safety.safe_state,
            });
        }
        self.learning.validate()?;
        if !self.faults.is_empty() && choices.bus.is_field() {
            return Err(ConfigError::FaultsOnFieldBus {
                bus: self.bus.clone(),
            });
        }
        let joints = match choices.bus {
            crate::can::spec::BusSpec::Sim(crate::can::spec::SimPlant::Hualex) => 4,
            _ => 1,
        };
        for (k, f) in self.faults.iter().enumerate() {
            f.validate(k, joints)?;
        }
        for (n, v) in [
            ("derivative_filter_s", self.motion.derivative_filter_s),
            ("max_cycle_s", self.motion.max_cycle_s),
            ("min_cycle_s", self.motion.min_cycle_s),
            ("coupling_lag_s", self.motion.coupling_lag_s),
        ] {
            InvalidValue::non_negative(format_args!("motion.{n}"), v)?;
        }
        InvalidValue::unit("motion.refit_forgetting", self.motion.refit_forgetting)?;
        Ok(())
    }

    /// The configuration as RON with a comment on every field.
    pub fn to_commented_ron(&self) -> String {
        let cfg = ron::ser::PrettyConfig::new()
            .struct_names(false)
            .indentor("  ");
        let body =
            ron::ser::to_string_pretty(self, cfg).expect("a configuration always serialises");
        let mut out =
            String::from("// ccp run configuration; every field is optional (defaults shown).\n");
        // The entries of a map (the drives per joint) are the user's data: their fields are
        // not the configuration's own, so a comment keyed by a field's name (`kind`) would be
        // the wrong one there. `map` is the indentation of the open map's line.
        let mut map: Option<usize> = None;
        for line in body.lines() {
            let indent = line.len() - line.trim_start().len();
            if let Some(m) = map {
                if indent <= m {
                    map = None;
                } else {
                    out.push_str(line);
                    out.push('\n');
                    continue;
                }
            }
            let key = line.trim_start().split(':').next().unwrap_or("");
            if line.trim_end().ends_with('{') {
                map = Some(indent);
            }
            match COMMENTS.iter().find(|(k, _)| *k == key) {
                Some((_, c)) if line.contains(':') => out.push_str(&format!("{line} // {c}\n")),
                _ => {
                    out.push_str(line);
                    out.push('\n');
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_commented_default_parses_back_and_every_field_has_a_comment() {
        let c = RunConfig::default();
        let text = c.to_commented_ron();
        assert_eq!(RunConfig::parse(&text).unwrap(), c);
        for line in text.lines().skip(1) {
            if line.contains(':') && !line.trim_start().starts_with("//") {
                assert!(line.contains(" // "), "no comment: {line}");
            }
        }
        c.validate().unwrap();
    }

    #[test]
    fn paper_ron_is_the_paper_set_up_that_files_are_read_over() {
        let paper = RunConfig::parse(PAPER).unwrap();
        assert_eq!(
            paper,
            RunConfig {
                controller: "ccp".into(),
                ..RunConfig::default()
            }
        );
        assert_eq!(paper.motion.coupling_lag_s, 0.0);
        assert_eq!(paper.learning_start_theta(), paper.theta);
    }

    #[test]
    fn the_shipped_defaults_are_the_best_known_set_ups() {
        use crate::platform::Platform;
        let shipped = |name: &str| {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(name);
            RunConfig::parse(&std::fs::read_to_string(path).unwrap()).unwrap()
        };
        for (platform, learn) in [
            (Platform::Knee, "data/config/knee-learn.ron"),
            (Platform::Exoskeleton, "data/config/hualex-learn.ron"),
        ] {
            let c = RunConfig::shipped_default(platform);
            c.validate().unwrap();
            let learn = shipped(learn);
            assert_eq!(c.controller, "ccp");
            assert_eq!(c.motion.coupling_lag_s, 0.025);
            // Without learning: the hand-set Θ; --learn starts where the shipped learning
            // set-up does, with its parameters.
            assert_eq!(c.theta, RunConfig::default().theta);
            assert_eq!(c.learning_start_theta(), learn.theta);
            assert_eq!(c.learning, learn.learning, "{platform:?}");
            assert_eq!(c.bus, learn.bus);
            let back = RunConfig::parse(&c.to_commented_ron()).unwrap();
            assert_eq!(back, c);
        }
        let lag = shipped("data/config/knee-lag-matched.ron");
        assert_eq!(
            RunConfig {
                learning_start: None,
                learning: lag.learning,
                ..RunConfig::shipped_default(Platform::Knee)
            },
            lag
        );
    }

    #[test]
    fn a_hip_field_left_out_takes_the_hips_default_not_the_knees() {
        let c = RunConfig::parse(
            "(hip_safety: (state_timeout_s: 0.5), hip_low_level: (kp_nm_per_rad: 700.0),\n safety: (state_timeout_s: 0.4))",
        )
        .unwrap();
        assert_eq!(
            c.hip_safety,
            SafetyParams {
                state_timeout_s: 0.5,
                ..SafetyParams::hip()
            }
        );
        assert_eq!(c.hip_safety.angle_min_rad, (-30f64).to_radians());
        assert_eq!(
            c.hip_low_level,
            LowLevelParams {
                kp_nm_per_rad: 700.0,
                ..LowLevelParams::hip()
            }
        );
        // The knee's stay the knee's.
        assert_eq!(c.safety.angle_min_rad, (-10f64).to_radians());
        assert_eq!(c.low_level, LowLevelParams::default());
        // Unknown fields are still refused, with a position.
        let e = RunConfig::parse("(hip_safety: (\n angle_mn_rad: 0.0))")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("2:") && e.contains("angle_mn_rad"), "{e}");
    }

    #[test]
    fn unknown_and_mistyped_fields_are_refused_with_a_position() {
        let e = RunConfig::parse("(rate_hz: 1000.0,\n seeed: 3)")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("2:") && e.contains("seeed"), "{e}");
        let e = RunConfig::parse("(rate_hz: \"fast\")")
            .unwrap_err()
            .to_string();
        assert!(e.contains("1:"), "{e}");
    }

    #[test]
    fn validation_names_the_field() {
        let c = RunConfig {
            controller: "pid".into(),
            ..RunConfig::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("expected one of: dmp, ccp, feedback"));
        let c = RunConfig {
            cycles: Some(0),
            ..RunConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("cycles"));
        let mut c = RunConfig::default();
        c.theta.c_k = f64::NAN;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("theta: Θ.c_k must be finite"));
    }

    #[test]
    fn errors_are_typed_and_word_as_before() {
        use crate::control::ccp::ThetaError;
        use crate::sim::faults::{Fault, FaultSpec};
        let refused = |c: RunConfig| c.validate().unwrap_err();
        // A number out of range names its field and carries the value.
        let e = refused(RunConfig {
            rate_hz: 5.0,
            ..RunConfig::default()
        });
        assert!(
            matches!(&e, ConfigError::Value(InvalidValue::OutOfRange { field, value, .. }) if field == "rate_hz" && *value == 5.0),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "rate_hz must be between 10 and 100000, got 5"
        );
        assert_eq!(e.field(), Some("rate_hz"));
        let mut c = RunConfig::default();
        c.hip_low_level.kp_nm_per_rad = -1.0;
        let e = refused(c);
        assert_eq!(e.field(), Some("low_level.hip.kp_nm_per_rad"));
        assert_eq!(
            e.to_string(),
            "low_level.hip.kp_nm_per_rad must be a finite number ≥ 0, got -1"
        );
        // A name outside its set: the field, the name and the valid ones.
        let e = refused(RunConfig {
            clock: "fast".into(),
            ..RunConfig::default()
        });
        assert!(
            matches!(&e, ConfigError::Choice { field: "clock", source: InvalidValue::UnknownName { value, .. } } if value == "fast"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "clock: unknown clock `fast` (expected sim or wall)"
        );
        // The pilot's message keeps its own wording around the cause.
        let e = refused(RunConfig {
            pilot: "Z".into(),
            ..RunConfig::default()
        });
        assert!(matches!(e, ConfigError::Pilot { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            "pilot: unknown pilot `Z` (expected one of: A, B, C) or a FILE.ron"
        );
        // Θ: which field, which component.
        let mut c = RunConfig::default();
        c.theta.k_d = f64::INFINITY;
        assert!(matches!(
            refused(c),
            ConfigError::Theta {
                field: "theta",
                source: ThetaError::NotFinite {
                    component: "k_d",
                    ..
                }
            }
        ));
        // Safety limits of the knee, and faults by index.
        let mut c = RunConfig::default();
        c.safety.angle_min_rad = c.safety.angle_max_rad;
        assert!(
            matches!(refused(c), ConfigError::Safety(SafetyParamsError::AngleRange { joint, .. }) if joint == "knee")
        );
        let e = refused(RunConfig {
            faults: vec![FaultSpec {
                at_s: 1.0,
                fault: Fault::Silence {
                    joint: 3,
                    duration_s: 1.0,
                },
            }],
            ..RunConfig::default()
        });
        assert!(
            matches!(
                e,
                ConfigError::Fault(FaultError::Joint {
                    index: 0,
                    joint: 3,
                    joints: 1
                })
            ),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "faults[0]: joint 3, but the plant has 1 joint(s) (0 to 0)"
        );
        // Another artifact, and a syntax error with its position.
        let e = RunConfig::parse("(kind: \"dmp_model\")").unwrap_err();
        assert!(
            matches!(&e, ConfigError::Artifact(ArtifactError::WrongKind { found, .. }) if found == "dmp_model"),
            "{e:?}"
        );
        let e = RunConfig::parse("(rate_hz: \"fast\")").unwrap_err();
        assert!(
            matches!(&e, ConfigError::Syntax(RonError { line: 1, .. })),
            "{e:?}"
        );
        // Each cause is in the message once: the binary prints the chain without repeats.
        assert_eq!(crate::session::with_causes(&e), e.to_string());
    }

    #[test]
    fn the_controller_names_in_the_message_are_the_controllers() {
        let e = ControllerKind::parse("pid").unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("unknown controller `pid` (expected one of: {CONTROLLERS})")
        );
        let names: Vec<_> = ControllerKind::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(names.join(", "), CONTROLLERS);
    }
}
