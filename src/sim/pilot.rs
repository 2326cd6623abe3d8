//! The pilot: who wears the exoskeleton and how they move.
//!
//! As in the paper's Simulink/ADAMS set-up, the pilot's joint motion is *imposed* by a motion
//! generator (the pilot is a kinematic source); it reaches the exoskeleton only through the
//! compliant straps. A [`Protocol`] is a list of gait cycles, each with a period and a shape;
//! [`Pilot`] evaluates it at any time for every joint of a plant, with velocity and acceleration.
//!
//! # Protocols (all values are our choices; the paper gives none)
//! - `paper-sine` — the paper's single-DOF test (Sec. III-A3, Fig. 5): 11 cycles of sine-shaped
//!   knee flexion θ = θ₀ + A(1 − cos 2πφ)/2, θ₀ = 5°; cycles 1–4: T = 1.1 s, A = 55°; the pattern
//!   changes at cycle 5 (T = 0.85 s, A = 65°) and again at cycle 9 (T = 1.3 s, A = 45°).
//! - `irregular` — Fig. 6: 6 cycles, each slightly different: T = 1.1 s (1 + 0.04u),
//!   A = 55° (1 + 0.06u), u ~ N(0, 1) clamped to ±2, seeded.
//! - `learning` — a long walk for PI² (issue 4): 150 cycles by default; the base pattern switches
//!   among three (T, A) pairs — (1.1 s, 55°), (0.85 s, 65°), (1.3 s, 45°) — every 5 to 15 cycles,
//!   and every cycle varies around its pattern by ±3 % (1 SD), seeded. The pattern changes are
//!   what the coupling is for: without them there is nothing to learn.
//! - `walk:<schedule>` — clinical curves of Schwartz et al. (2008) for the hip and knee of both
//!   legs (right half a cycle behind left), e.g. `walk:free*10,fast*5,slow*5`; a segment may name a
//!   terrain, `free@slope*5`, `slow@stairs*4`. The stride period comes from the pilot's leg length
//!   and the speed group's dimensionless cadence. Terrains are *modelled* changes of the flat
//!   curves, not measurements: `slope` (uphill, about 10 %) adds 6° of hip flexion and 4° of knee
//!   flexion throughout; `stairs` (ascent) scales hip flexion about its minimum by 1.6 and knee
//!   flexion by 1.5, the larger ranges of stair ascent.
//!
//! Where consecutive cycles differ, the new cycle starts where the old one ended: its offset
//! from the old end decays to zero over the cycle with a smoothstep, so angles are continuous.

use crate::gait::conditions::Speed;
use crate::gait::parse_csv;
use crate::invalid::{ArtifactError, InvalidValue};
use crate::numeric::spline::{CubicSpline, SplineError};
use crate::ron_error::RonError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::TAU;

/// Most joints any plant has.
pub const MAX_JOINTS: usize = 4;

/// Anthropometry of a pilot (height and mass; segments follow from Winter's fractions).
#[derive(Debug, Clone, PartialEq)]
pub struct PilotBody {
    /// Name (A, B, C or custom).
    pub name: std::borrow::Cow<'static, str>,
    /// Height, m.
    pub height_m: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Translational stiffness of each strap cuff between this pilot's leg and the
    /// exoskeleton, N/m (the plant's secret; see `sim::hualex`).
    pub cuff_stiffness_n_per_m: f64,
    /// Translational damping of each cuff, N·s/m.
    pub cuff_damping_ns_per_m: f64,
}

/// One body segment from Winter's anthropometric tables (Winter 2009, Table 4.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Length, m.
    pub length_m: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass from the proximal joint, m.
    pub com_m: f64,
    /// Moment of inertia about the centre of mass, kg·m².
    pub inertia_kgm2: f64,
}

impl Segment {
    fn winter(
        height_m: f64,
        mass_kg: f64,
        length_frac: f64,
        mass_frac: f64,
        gyration_frac: f64,
    ) -> Self {
        let length_m = length_frac * height_m;
        let mass = mass_frac * mass_kg;
        let r = gyration_frac * length_m;
        Self {
            length_m,
            mass_kg: mass,
            com_m: 0.433 * length_m,
            inertia_kgm2: mass * r * r,
        }
    }
}

impl PilotBody {
    /// The paper's three pilots (Sec. III-B2): A 1.70 m / 75 kg, B 1.76 m / 85 kg, C 1.80 m / 100 kg.
    /// Cuff stiffness is our assumption (the paper gives none): a padded strap of about
    /// 3 kN/m on the lightest pilot, softer on heavier ones (more soft tissue under the cuff):
    /// 3.0, 2.6 and 2.2 kN/m, with damping 30, 28 and 26 N·s/m.
    pub const ALL: [PilotBody; 3] = [
        PilotBody {
            name: std::borrow::Cow::Borrowed("A"),
            height_m: 1.70,
            mass_kg: 75.0,
            cuff_stiffness_n_per_m: 3000.0,
            cuff_damping_ns_per_m: 30.0,
        },
        PilotBody {
            name: std::borrow::Cow::Borrowed("B"),
            height_m: 1.76,
            mass_kg: 85.0,
            cuff_stiffness_n_per_m: 2600.0,
            cuff_damping_ns_per_m: 28.0,
        },
        PilotBody {
            name: std::borrow::Cow::Borrowed("C"),
            height_m: 1.80,
            mass_kg: 100.0,
            cuff_stiffness_n_per_m: 2200.0,
            cuff_damping_ns_per_m: 26.0,
        },
    ];

    /// Looks a pilot up by name.
    pub fn parse(name: &str) -> Result<Self, InvalidValue> {
        Self::ALL
            .into_iter()
            .find(|p| p.name == name)
            .ok_or_else(|| InvalidValue::UnknownName {
                what: "pilot",
                value: name.to_string(),
                expected: "one of: A, B, C",
            })
    }

    /// Leg length, m: thigh + shank (0.245 H + 0.246 H) plus ankle height (0.039 H), Winter (2009).
    pub fn leg_length_m(&self) -> f64 {
        0.530 * self.height_m
    }

    /// Thigh: 0.100 M, 0.245 H, centre of mass at 0.433 L, radius of gyration 0.323 L.
    pub fn thigh(&self) -> Segment {
        Segment::winter(self.height_m, self.mass_kg, 0.245, 0.100, 0.323)
    }

    /// Shank: 0.0465 M, 0.246 H, centre of mass at 0.433 L, radius of gyration 0.302 L.
    pub fn shank(&self) -> Segment {
        Segment::winter(self.height_m, self.mass_kg, 0.246, 0.0465, 0.302)
    }

    /// Thigh length, m (0.245 H).
    pub fn thigh_m(&self) -> f64 {
        0.245 * self.height_m
    }

    /// Shank length, m (0.246 H).
    pub fn shank_m(&self) -> f64 {
        0.246 * self.height_m
    }
}

/// Ground the cycle is walked on (modelled, see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Terrain {
    /// Level ground: the clinical curves as measured.
    Flat,
    /// Uphill slope.
    Slope,
    /// Stair ascent.
    Stairs,
}

impl Terrain {
    /// The terrain called `name` (`flat`, `slope`, `stairs`).
    pub fn parse(name: &str) -> Result<Self, InvalidValue> {
        match name {
            "flat" => Ok(Terrain::Flat),
            "slope" => Ok(Terrain::Slope),
            "stairs" => Ok(Terrain::Stairs),
            t => Err(InvalidValue::UnknownName {
                what: "terrain",
                value: t.to_string(),
                expected: "flat, slope, stairs",
            }),
        }
    }
}

/// A protocol that does not parse: a name, a walk schedule, recorded cycles or a
/// `pilot_protocol` file.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ProtocolError {
    /// A walk segment's count is not a number.
    #[error("walk segment `{segment}`: `{count}` is not a number of cycles")]
    SegmentCount {
        /// The segment (`free*x`).
        segment: String,
        /// Its count.
        count: String,
    },
    /// A walk segment names no speed group or terrain.
    #[error("walk segment `{segment}`: {source}")]
    Segment {
        /// The segment.
        segment: String,
        /// The name and the valid ones.
        #[source]
        source: InvalidValue,
    },
    /// The walk schedule has no cycles.
    #[error("walk: the schedule has no cycles")]
    EmptyWalk,
    /// `learning:<n>` with an `n` that is not a positive number.
    #[error("protocol `{name}`: `{count}` is not a positive number of cycles")]
    LearningCycles {
        /// The protocol's name.
        name: String,
        /// Its count.
        count: String,
    },
    /// No protocol has this name.
    #[error("unknown protocol `{name}` (expected one of: {})", Protocol::NAMES)]
    Unknown {
        /// The name.
        name: String,
    },
    /// Recorded cycles of neither 1 nor 4 curves.
    #[error(
        "recorded cycles need 1 (knee) or {} (both legs) curves, got {joints}",
        MAX_JOINTS
    )]
    RecordedJoints {
        /// Curves per cycle.
        joints: usize,
    },
    /// A recorded cycle's period is not positive.
    #[error("recorded cycle {cycle}: period {period_s} s is not positive")]
    RecordedPeriod {
        /// The cycle.
        cycle: usize,
        /// Its period, s.
        period_s: f64,
    },
    /// A recorded cycle has another number of curves than the first.
    #[error("recorded cycle {cycle}: {curves} curves, the first cycle has {joints}")]
    RecordedCurves {
        /// The cycle.
        cycle: usize,
        /// Its curves.
        curves: usize,
        /// The first cycle's.
        joints: usize,
    },
    /// A recorded curve of fewer than 4 samples, or with one not finite.
    #[error("recorded cycle {cycle}: needs at least 4 finite samples, got {samples}")]
    RecordedSamples {
        /// The cycle.
        cycle: usize,
        /// Its samples.
        samples: usize,
    },
    /// The file does not parse.
    #[error(transparent)]
    Syntax(#[from] RonError),
    /// Another kind of artifact, or another format version.
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
    /// The file's cycles add up to none, or to too many.
    #[error(
        "the protocol has {total} cycles; expected 1 to {}",
        MAX_PROTOCOL_CYCLES
    )]
    CycleCount {
        /// The cycles it has.
        total: usize,
    },
    /// A cycle of the file.
    #[error("cycles[{index}]: {problem}")]
    Cycle {
        /// Its index in `cycles`.
        index: usize,
        /// What is wrong with it.
        #[source]
        problem: CycleProblem,
    },
}

/// What is wrong with a cycle of a `pilot_protocol` file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CycleProblem {
    /// A sine's offset or amplitude is not finite.
    #[error("offset_deg {offset_deg} and amplitude_deg {amplitude_deg} must be finite")]
    SineNotFinite {
        /// `offset_deg`.
        offset_deg: f64,
        /// `amplitude_deg`.
        amplitude_deg: f64,
    },
    /// A sine without `period_s`.
    #[error("a Sine cycle needs period_s")]
    SinePeriod,
    /// An unknown speed group or terrain.
    #[error(transparent)]
    Name(InvalidValue),
    /// A period outside (0, 10] s.
    #[error("period_s must be a number in (0, 10] s, got {0}")]
    Period(f64),
}

/// Why a [`Pilot`] could not walk a protocol.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PilotError {
    /// Amplitude factors, but not one per cycle.
    #[error("{factors} amplitude factors for {cycles} cycles")]
    Gains {
        /// The factors given.
        factors: usize,
        /// The protocol's cycles.
        cycles: usize,
    },
    /// The protocol has no cycles.
    #[error("the protocol has no cycles")]
    NoCycles,
    /// A knee-only protocol for a plant with hips.
    #[error("protocol `{protocol}` moves only a knee; a plant with hips needs a walk:<schedule> protocol")]
    KneeOnly {
        /// The protocol's name.
        protocol: String,
    },
    /// A speed group's curves (from the pilot's file) give no spline.
    #[error("the pilot's {} curves: {source}", speed.name())]
    Curves {
        /// The speed group.
        speed: Speed,
        /// Why the spline failed.
        #[source]
        source: SplineError,
    },
    /// A recorded curve gives no spline.
    #[error("recorded cycle {cycle}: {source}")]
    Recorded {
        /// The cycle.
        cycle: usize,
        /// Why the spline failed.
        #[source]
        source: SplineError,
    },
    /// A cycle replays a recorded curve the protocol does not have.
    #[error("cycle {cycle} replays recorded curve {index}, the protocol has {recorded}")]
    RecordedIndex {
        /// The cycle.
        cycle: usize,
        /// The curve it replays.
        index: usize,
        /// The recorded curves.
        recorded: usize,
    },
}

/// The shape of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// θ = θ₀ + A(1 − cos 2πφ)/2 on the knee.
    Sine {
        /// θ₀, rad.
        offset_rad: f64,
        /// A, rad.
        amplitude_rad: f64,
    },
    /// Clinical hip and knee curves of a walking-speed group.
    Clinical {
        /// Speed group.
        speed: Speed,
        /// Terrain.
        terrain: Terrain,
    },
    /// A recorded cycle: curve set `index` of [`Protocol::recorded`] (`learn-ccp --mode
    /// replay`), the knee alone or the four joints of both legs.
    Recorded {
        /// Index into the protocol's recorded curve sets.
        index: usize,
    },
}

/// One gait cycle of a protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleSpec {
    /// Duration, s.
    pub period_s: f64,
    /// Shape.
    pub shape: Shape,
}

/// A named sequence of gait cycles.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// As given (`paper-sine`, `walk:free*10`, …).
    pub name: String,
    /// The cycles, in order.
    pub cycles: Vec<CycleSpec>,
    /// Recorded curves for [`Shape::Recorded`] cycles, empty otherwise: per cycle one curve
    /// per joint in plant order (the knee alone, or left_hip, left_knee, right_hip,
    /// right_knee), rad, each sampled evenly over the cycle phase 0..=1 (at least 4 samples).
    /// The right leg walks half a first cycle behind the left (as every two-leg protocol), so
    /// a right-leg curve of cycle k spans the cycle's window shifted by half the first
    /// cycle's period.
    pub recorded: Vec<Vec<Vec<f64>>>,
}

fn sine(period_s: f64, amp_deg: f64) -> CycleSpec {
    CycleSpec {
        period_s,
        shape: Shape::Sine {
            offset_rad: 5f64.to_radians(),
            amplitude_rad: amp_deg.to_radians(),
        },
    }
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = StandardNormal.sample(rng);
    u.clamp(-2.0, 2.0)
}

impl Protocol {
    /// Names accepted by [`Protocol::parse`].
    pub const NAMES: &'static str =
        "paper-sine, irregular, learning, learning:<cycles>, walk:<speed>[@terrain]*<n>,…";

    /// The paper's 11-cycle single-DOF walk with pattern changes at cycles 5 and 9.
    pub fn paper_sine() -> Self {
        let mut cycles = Vec::new();
        for c in 1..=11 {
            cycles.push(match c {
                1..=4 => sine(1.1, 55.0),
                5..=8 => sine(0.85, 65.0),
                _ => sine(1.3, 45.0),
            });
        }
        Self {
            name: "paper-sine".into(),
            cycles,
            recorded: Vec::new(),
        }
    }

    /// Six slightly different cycles (Fig. 6).
    pub fn irregular(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1e6_0001);
        let cycles = (0..6)
            .map(|_| {
                sine(
                    1.1 * (1.0 + 0.04 * normal(&mut rng)),
                    55.0 * (1.0 + 0.06 * normal(&mut rng)),
                )
            })
            .collect();
        Self {
            name: "irregular".into(),
            cycles,
            recorded: Vec::new(),
        }
    }

    /// A long walk with pattern changes, for learning.
    pub fn learning(seed: u64, n: usize) -> Self {
        const PATTERNS: [(f64, f64); 3] = [(1.1, 55.0), (0.85, 65.0), (1.3, 45.0)];
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1ea_0002);
        let (mut pattern, mut left) = (0usize, rng.gen_range(5..=15));
        let mut cycles = Vec::with_capacity(n);
        for _ in 0..n {
            if left == 0 {
                pattern = (pattern + rng.gen_range(1..=2)) % 3;
                left = rng.gen_range(5..=15);
            }
            left -= 1;
            let (t, a) = PATTERNS[pattern];
            cycles.push(sine(
                t * (1.0 + 0.03 * normal(&mut rng)),
                a * (1.0 + 0.03 * normal(&mut rng)),
            ));
        }
        Self {
            name: format!("learning:{n}"),
            cycles,
            recorded: Vec::new(),
        }
    }

    /// A walk over clinical curves: `free*10,fast@slope*5,…`, periods for `leg_length_m`.
    pub fn walk(schedule: &str, leg_length_m: f64) -> Result<Self, ProtocolError> {
        let mut cycles = Vec::new();
        for seg in schedule.split(',') {
            let (what, count) = seg.split_once('*').unwrap_or((seg, "1"));
            let count: usize = count
                .trim()
                .parse()
                .map_err(|_| ProtocolError::SegmentCount {
                    segment: seg.to_string(),
                    count: count.to_string(),
                })?;
            let segment = |source| ProtocolError::Segment {
                segment: seg.to_string(),
                source,
            };
            let (speed, terrain) = what.split_once('@').unwrap_or((what, "flat"));
            let speed = Speed::parse(speed.trim()).map_err(segment)?;
            let terrain = Terrain::parse(terrain.trim()).map_err(segment)?;
            let period_s = speed.stride_period_s(leg_length_m);
            cycles.extend(std::iter::repeat_n(
                CycleSpec {
                    period_s,
                    shape: Shape::Clinical { speed, terrain },
                },
                count,
            ));
        }
        if cycles.is_empty() {
            return Err(ProtocolError::EmptyWalk);
        }
        Ok(Self {
            name: format!("walk:{schedule}"),
            cycles,
            recorded: Vec::new(),
        })
    }

    /// A protocol by name (see [`Protocol::NAMES`]).
    pub fn parse(name: &str, seed: u64, leg_length_m: f64) -> Result<Self, ProtocolError> {
        match name {
            "paper-sine" => Ok(Self::paper_sine()),
            "irregular" => Ok(Self::irregular(seed)),
            "learning" => Ok(Self::learning(seed, 150)),
            _ => {
                if let Some(n) = name.strip_prefix("learning:") {
                    let n: usize = n.parse().ok().filter(|&n| n > 0).ok_or_else(|| {
                        ProtocolError::LearningCycles {
                            name: name.to_string(),
                            count: n.to_string(),
                        }
                    })?;
                    return Ok(Self::learning(seed, n));
                }
                if let Some(s) = name.strip_prefix("walk:") {
                    return Self::walk(s, leg_length_m);
                }
                Err(ProtocolError::Unknown {
                    name: name.to_string(),
                })
            }
        }
    }

    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        self.cycles.iter().map(|c| c.period_s).sum()
    }

    /// A walk replaying recorded cycles: `(period, curves)` per cycle, one curve per joint
    /// (1: the knee; 4: left_hip, left_knee, right_hip, right_knee, see
    /// [`Protocol::recorded`](field@Protocol::recorded)), the samples evenly spaced over the
    /// cycle phase 0..=1, rad.
    pub fn recorded(name: &str, cycles: Vec<(f64, Vec<Vec<f64>>)>) -> Result<Self, ProtocolError> {
        let mut specs = Vec::with_capacity(cycles.len());
        let mut recorded = Vec::with_capacity(cycles.len());
        let joints = cycles.first().map_or(1, |c| c.1.len());
        if joints != 1 && joints != MAX_JOINTS {
            return Err(ProtocolError::RecordedJoints { joints });
        }
        for (k, (period_s, curves)) in cycles.into_iter().enumerate() {
            if !(period_s > 0.0 && period_s.is_finite()) {
                return Err(ProtocolError::RecordedPeriod { cycle: k, period_s });
            }
            if curves.len() != joints {
                return Err(ProtocolError::RecordedCurves {
                    cycle: k,
                    curves: curves.len(),
                    joints,
                });
            }
            for samples in &curves {
                if samples.len() < 4 || samples.iter().any(|v| !v.is_finite()) {
                    return Err(ProtocolError::RecordedSamples {
                        cycle: k,
                        samples: samples.len(),
                    });
                }
            }
            specs.push(CycleSpec {
                period_s,
                shape: Shape::Recorded { index: k },
            });
            recorded.push(curves);
        }
        Ok(Self {
            name: name.into(),
            cycles: specs,
            recorded,
        })
    }

    /// Whether every cycle moves the hips too (clinical, or recorded on both legs): needed
    /// by a plant with hips.
    pub fn has_hips(&self) -> bool {
        self.cycles.iter().all(|c| match c.shape {
            Shape::Clinical { .. } => true,
            Shape::Recorded { index } => self.recorded.get(index).map(Vec::len) == Some(MAX_JOINTS),
            Shape::Sine { .. } => false,
        })
    }
}

/// The `kind` of a protocol file.
pub const PROTOCOL_KIND: &str = "pilot_protocol";
/// Most cycles a protocol file may describe (bounds what a file can make the toolkit allocate).
pub const MAX_PROTOCOL_CYCLES: usize = 100_000;

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ProtocolFile {
    format_version: u32,
    kind: String,
    name: String,
    cycles: Vec<CycleFile>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CycleFile {
    #[serde(default)]
    period_s: Option<f64>,
    #[serde(default = "one")]
    repeat: usize,
    shape: ShapeFile,
}

fn one() -> usize {
    1
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
enum ShapeFile {
    Sine {
        offset_deg: f64,
        amplitude_deg: f64,
    },
    Clinical {
        speed: String,
        #[serde(default)]
        terrain: Option<String>,
    },
}

impl Protocol {
    /// A protocol from RON (`kind: "pilot_protocol"`, documented in `schemas/pilot_protocol.ron`):
    /// a list of cycles, each a sine (`period_s` required) or a clinical curve (`period_s`
    /// optional: from the speed group's cadence and `leg_length_m`), repeated `repeat` times.
    pub fn from_ron(text: &str, leg_length_m: f64) -> Result<Self, ProtocolError> {
        let f: ProtocolFile = ron::from_str(text).map_err(|e| RonError::new(text, e))?;
        if f.kind != PROTOCOL_KIND {
            return Err(ArtifactError::wrong_kind(f.kind, PROTOCOL_KIND).into());
        }
        if f.format_version != 1 {
            return Err(ArtifactError::Version {
                found: f.format_version,
                supported: 1,
                ccp: None,
            }
            .into());
        }
        let total: usize = f
            .cycles
            .iter()
            .map(|c| c.repeat)
            .fold(0, usize::saturating_add);
        if total == 0 || total > MAX_PROTOCOL_CYCLES {
            return Err(ProtocolError::CycleCount { total });
        }
        let mut cycles = Vec::with_capacity(total);
        for (i, c) in f.cycles.iter().enumerate() {
            let at = |problem| ProtocolError::Cycle { index: i, problem };
            let (period, shape) = match &c.shape {
                ShapeFile::Sine {
                    offset_deg,
                    amplitude_deg,
                } => {
                    if !(offset_deg.is_finite() && amplitude_deg.is_finite()) {
                        return Err(at(CycleProblem::SineNotFinite {
                            offset_deg: *offset_deg,
                            amplitude_deg: *amplitude_deg,
                        }));
                    }
                    let p = c.period_s.ok_or_else(|| at(CycleProblem::SinePeriod))?;
                    (
                        p,
                        Shape::Sine {
                            offset_rad: offset_deg.to_radians(),
                            amplitude_rad: amplitude_deg.to_radians(),
                        },
                    )
                }
                ShapeFile::Clinical { speed, terrain } => {
                    let name = |e| at(CycleProblem::Name(e));
                    let speed = Speed::parse(speed).map_err(name)?;
                    let terrain =
                        Terrain::parse(terrain.as_deref().unwrap_or("flat")).map_err(name)?;
                    (
                        c.period_s
                            .unwrap_or_else(|| speed.stride_period_s(leg_length_m)),
                        Shape::Clinical { speed, terrain },
                    )
                }
            };
            if !(period > 0.0 && period.is_finite() && period <= 10.0) {
                return Err(at(CycleProblem::Period(period)));
            }
            cycles.extend(std::iter::repeat_n(
                CycleSpec {
                    period_s: period,
                    shape,
                },
                c.repeat,
            ));
        }
        Ok(Self {
            name: f.name,
            cycles,
            recorded: Vec::new(),
        })
    }
}

/// Hip and knee curves of one speed group as periodic splines of the cycle phase.
#[derive(Debug, Clone)]
struct Clinical {
    hip: CubicSpline,
    knee: CubicSpline,
    /// Means of the hip and knee samples over the cycle, rad (the centre a cycle's amplitude
    /// variability scales about).
    mean: [f64; 2],
}

impl Clinical {
    fn load(speed: Speed) -> Self {
        let cols = [
            "hip_flexion_mean_deg".to_string(),
            "knee_flexion_mean_deg".to_string(),
        ];
        let data = parse_csv(
            crate::gait::shipped::csv(speed).as_bytes(),
            "shipped",
            &cols,
        )
        .expect("the shipped curves are valid");
        let phase: Vec<f64> = data.abscissa.iter().map(|p| p / 100.0).collect();
        Self::from_samples(
            &phase,
            &data.columns[0].values_rad,
            &data.columns[1].values_rad,
        )
        .expect("the shipped curves are valid")
    }

    /// From samples at increasing phases 0..=1 (the last the next cycle's first).
    fn from_samples(phase: &[f64], hip: &[f64], knee: &[f64]) -> Result<Self, SplineError> {
        let periodic = |y: &[f64]| {
            // Drop the 100 % sample (the next cycle's 0 %) and wrap three samples each side.
            let n = phase.len() - 1;
            let (mut x, mut v) = (Vec::new(), Vec::new());
            for k in -3i64..(n as i64 + 3) {
                let i = k.rem_euclid(n as i64) as usize;
                x.push(phase[i] + k.div_euclid(n as i64) as f64);
                v.push(y[i]);
            }
            CubicSpline::not_a_knot(&x, &v)
        };
        let n = (phase.len() - 1) as f64;
        let mean = |y: &[f64]| y[..y.len() - 1].iter().sum::<f64>() / n;
        Ok(Self {
            hip: periodic(hip)?,
            knee: periodic(knee)?,
            mean: [mean(hip), mean(knee)],
        })
    }
}

/// The pilot's true motion at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PilotSample {
    /// Joint angles, rad (plant joint order).
    pub angle: [f64; MAX_JOINTS],
    /// Joint velocities, rad/s.
    pub velocity: [f64; MAX_JOINTS],
    /// Joint accelerations, rad/s².
    pub acceleration: [f64; MAX_JOINTS],
    /// Index of the (left leg's) gait cycle, from 0.
    pub cycle: usize,
    /// Phase within that cycle, 0–1.
    pub phase: f64,
}

/// Which joints the pilot drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// One knee (the single-DOF platform).
    Knee,
    /// left_hip, left_knee, right_hip, right_knee.
    TwoLegs,
}

impl Layout {
    /// The simulated joints of a platform.
    pub fn of(platform: crate::platform::Platform) -> Layout {
        match platform {
            crate::platform::Platform::Knee => Layout::Knee,
            crate::platform::Platform::Exoskeleton => Layout::TwoLegs,
        }
    }
}

/// Evaluates a protocol in time. Allocates only on construction.
#[derive(Debug, Clone)]
pub struct Pilot {
    protocol: Protocol,
    layout: Layout,
    starts: Vec<f64>,
    clinical: Vec<Option<Clinical>>,
    /// Per recorded cycle, one spline per joint (as [`Protocol::recorded`](field@Protocol::recorded)).
    recorded: Vec<Vec<CubicSpline>>,
    /// Per cycle, leg (left, right) and joint (hip, knee): the continuity offset at the
    /// cycle's start (rad).
    offsets: Vec<[[f64; 2]; 2]>,
    /// Per cycle, the amplitude factor of a clinical cycle about the curve's mean (empty: 1).
    gains: Vec<f64>,
}

impl Pilot {
    /// A pilot walking `protocol` on the joints of `layout`, with the shipped clinical curves.
    pub fn new(protocol: Protocol, layout: Layout) -> Result<Self, PilotError> {
        Self::with_gait(protocol, layout, &super::profile::Gait::Shipped, Vec::new())
    }

    /// A pilot walking `protocol` with the clinical cycles' curves from `gait`, each clinical
    /// cycle k's amplitude scaled by `gains[k]` about the curve's mean (empty: every 1).
    pub fn with_gait(
        protocol: Protocol,
        layout: Layout,
        gait: &super::profile::Gait,
        gains: Vec<f64>,
    ) -> Result<Self, PilotError> {
        if !gains.is_empty() && gains.len() != protocol.cycles.len() {
            return Err(PilotError::Gains {
                factors: gains.len(),
                cycles: protocol.cycles.len(),
            });
        }
        if protocol.cycles.is_empty() {
            return Err(PilotError::NoCycles);
        }
        if layout == Layout::TwoLegs && !protocol.has_hips() {
            return Err(PilotError::KneeOnly {
                protocol: protocol.name.clone(),
            });
        }
        let mut clinical: Vec<Option<Clinical>> = vec![None, None, None, None, None];
        for c in &protocol.cycles {
            if let Shape::Clinical { speed, .. } = c.shape {
                let i = Speed::ALL.iter().position(|s| *s == speed).unwrap_or(2);
                if clinical[i].is_none() {
                    clinical[i] = Some(match gait.for_speed(speed) {
                        None => Clinical::load(speed),
                        Some(c) => {
                            let phase: Vec<f64> = c.percent.iter().map(|p| p / 100.0).collect();
                            Clinical::from_samples(&phase, &c.hip_rad, &c.knee_rad)
                                .map_err(|source| PilotError::Curves { speed, source })?
                        }
                    });
                }
            }
        }
        let mut starts = vec![0.0];
        for c in &protocol.cycles {
            starts.push(starts[starts.len() - 1] + c.period_s);
        }
        let mut recorded = Vec::with_capacity(protocol.recorded.len());
        for (k, curves) in protocol.recorded.iter().enumerate() {
            let mut splines = Vec::with_capacity(curves.len());
            for y in curves {
                let x: Vec<f64> = (0..y.len())
                    .map(|i| i as f64 / (y.len() - 1) as f64)
                    .collect();
                splines.push(
                    CubicSpline::not_a_knot(&x, y)
                        .map_err(|source| PilotError::Recorded { cycle: k, source })?,
                );
            }
            recorded.push(splines);
        }
        for (k, c) in protocol.cycles.iter().enumerate() {
            if let Shape::Recorded { index } = c.shape {
                if index >= recorded.len() {
                    return Err(PilotError::RecordedIndex {
                        cycle: k,
                        index,
                        recorded: recorded.len(),
                    });
                }
            }
        }
        let mut p = Self {
            protocol,
            layout,
            starts,
            clinical,
            recorded,
            offsets: Vec::new(),
            gains,
        };
        p.offsets = p.continuity_offsets();
        Ok(p)
    }

    /// The protocol.
    pub fn protocol(&self) -> &Protocol {
        &self.protocol
    }

    /// Start times of every cycle and the end of the last, s.
    pub fn cycle_starts(&self) -> &[f64] {
        &self.starts
    }

    /// Number of joints driven.
    pub fn joints(&self) -> usize {
        match self.layout {
            Layout::Knee => 1,
            Layout::TwoLegs => 4,
        }
    }

    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        self.starts[self.starts.len() - 1]
    }

    fn continuity_offsets(&self) -> Vec<[[f64; 2]; 2]> {
        let mut out = vec![[[0.0; 2]; 2]];
        for k in 1..self.protocol.cycles.len() {
            out.push(std::array::from_fn(|leg| {
                let prev = self.shape_at::<true>(k - 1, 1.0, leg);
                let next = self.shape_at::<true>(k, 0.0, leg);
                [prev[0].0 - next[0].0, prev[1].0 - next[1].0]
            }));
        }
        out
    }

    /// (value, d/dφ, d²/dφ²) of [hip, knee] of `leg` (0 left, 1 right) in cycle `k` at phase
    /// φ, without continuity offsets; without `SECOND`, d²/dφ² of a spline is not evaluated
    /// (0: the value and d/dφ are the same bits, `CubicSpline::eval2` being `eval` and the
    /// second derivative).
    fn shape_at<const SECOND: bool>(&self, k: usize, phi: f64, leg: usize) -> [(f64, f64, f64); 2] {
        let eval = |s: &CubicSpline| {
            if SECOND {
                s.eval2(phi)
            } else {
                let (v, d) = s.eval(phi);
                (v, d, 0.0)
            }
        };
        match self.protocol.cycles[k].shape {
            Shape::Sine {
                offset_rad,
                amplitude_rad,
            } => {
                let a = amplitude_rad / 2.0;
                let (sin, cos) = (TAU * phi).sin_cos();
                let knee = (
                    offset_rad + a * (1.0 - cos),
                    a * TAU * sin,
                    a * TAU * TAU * cos,
                );
                [(0.0, 0.0, 0.0), knee]
            }
            Shape::Clinical { speed, terrain } => {
                let i = Speed::ALL.iter().position(|s| *s == speed).unwrap_or(2);
                let c = self.clinical[i]
                    .as_ref()
                    .expect("curves loaded for every clinical cycle");
                let (mut hip, mut knee) = (eval(&c.hip), eval(&c.knee));
                if let Some(&g) = self.gains.get(k) {
                    let scale = |v: (f64, f64, f64), m: f64| (m + g * (v.0 - m), g * v.1, g * v.2);
                    (hip, knee) = (scale(hip, c.mean[0]), scale(knee, c.mean[1]));
                }
                match terrain {
                    Terrain::Flat => {}
                    Terrain::Slope => {
                        hip.0 += 6f64.to_radians();
                        knee.0 += 4f64.to_radians();
                    }
                    Terrain::Stairs => {
                        let (hmin, kmin) = ((-10f64).to_radians(), 0.0);
                        hip = (hmin + 1.6 * (hip.0 - hmin), 1.6 * hip.1, 1.6 * hip.2);
                        knee = (kmin + 1.5 * (knee.0 - kmin), 1.5 * knee.1, 1.5 * knee.2);
                    }
                }
                [hip, knee]
            }
            Shape::Recorded { index } => match self.recorded[index].as_slice() {
                [knee] => [(0.0, 0.0, 0.0), eval(knee)],
                legs => [eval(&legs[2 * leg]), eval(&legs[2 * leg + 1])],
            },
        }
    }

    /// Leg `leg`'s `(hip, knee)` at time `t`, its cycles starting `shift` first cycles late
    /// (accelerations 0 without `SECOND`).
    fn leg<const SECOND: bool>(
        &self,
        t: f64,
        shift: f64,
        leg: usize,
    ) -> ([(f64, f64, f64); 2], usize, f64) {
        let first = self.protocol.cycles[0].period_s;
        let t = t - shift * first;
        // Before the first (shifted) start the leg walks the first cycle's end, periodically.
        let (k, phi) = if t < 0.0 {
            (0, (t / first).rem_euclid(1.0))
        } else {
            let k = match self.starts.partition_point(|&s| s <= t) {
                0 => 0,
                i => (i - 1).min(self.protocol.cycles.len() - 1),
            };
            (
                k,
                ((t - self.starts[k]) / self.protocol.cycles[k].period_s).min(1.0),
            )
        };
        let period = self.protocol.cycles[k].period_s;
        let mut out = self.shape_at::<SECOND>(k, phi, leg);
        let s = phi * phi * (3.0 - 2.0 * phi);
        let ds = 6.0 * phi * (1.0 - phi);
        let dds = 6.0 - 12.0 * phi;
        for (j, o) in out.iter_mut().enumerate() {
            let off = self.offsets[k][leg][j];
            *o = (
                o.0 + off * (1.0 - s),
                (o.1 - off * ds) / period,
                if SECOND {
                    (o.2 - off * dds) / (period * period)
                } else {
                    0.0
                },
            );
        }
        (out, k, phi)
    }

    /// The pilot's joints at time `t` ≥ 0 (after the end the last cycle's end is held).
    pub fn sample(&self, t: f64) -> PilotSample {
        self.sample_with::<true>(t)
    }

    /// [`Pilot::sample`] without the accelerations (left 0): the angles, velocities, cycle and
    /// phase are the same bits, for a little over half the work (a plant's RK4 midpoint needs
    /// no more).
    pub fn sample_motion(&self, t: f64) -> PilotSample {
        self.sample_with::<false>(t)
    }

    fn sample_with<const SECOND: bool>(&self, t: f64) -> PilotSample {
        let mut s = PilotSample::default();
        let t = t.min(self.duration_s());
        let (left, k, phi) = self.leg::<SECOND>(t, 0.0, 0);
        s.cycle = k;
        s.phase = phi;
        match self.layout {
            Layout::Knee => set(&mut s, 0, left[1]),
            Layout::TwoLegs => {
                let (right, _, _) = self.leg::<SECOND>(t, 0.5, 1);
                set(&mut s, 0, left[0]);
                set(&mut s, 1, left[1]);
                set(&mut s, 2, right[0]);
                set(&mut s, 3, right[1]);
            }
        }
        s
    }

    /// Heel strikes in (t0, t1]: left leg (false) at its cycle starts, right (true) half a
    /// first-cycle later; calls `f(time, is_right, cycle)`.
    pub fn heel_strikes(&self, t0: f64, t1: f64, mut f: impl FnMut(f64, bool, usize)) {
        let shift = 0.5 * self.protocol.cycles[0].period_s;
        let last = self.starts.len() - 1;
        // Only cycle starts in (t0 − shift, t1] can give a strike in (t0, t1]: a binary search
        // keeps this O(log n) per tick however long the protocol. The test is the one below,
        // s + shift > t0, not s > t0 − shift: the two round differently, and a right strike
        // that lands on a window's end by one rounding and past it by the other was lost
        // (found replaying a recorded walk: s = 2.184, shift = 0.546, t0 = 2.73).
        let first = self.starts.partition_point(|&s| s + shift <= t0);
        for (k, &s) in self.starts.iter().enumerate().skip(first) {
            if s > t1 {
                break;
            }
            if s > t0 {
                f(s, false, k);
            }
            let r = s + shift;
            if self.layout == Layout::TwoLegs && k < last && r > t0 && r <= t1 {
                f(r, true, k);
            }
        }
    }
}

fn set(s: &mut PilotSample, j: usize, v: (f64, f64, f64)) {
    s.angle[j] = v.0;
    s.velocity[j] = v.1;
    s.acceleration[j] = v.2;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_motion_is_sample_without_the_accelerations_bit_for_bit() {
        let recorded = Protocol::recorded(
            "rec",
            vec![(
                1.1,
                (0..4)
                    .map(|j| {
                        (0..21)
                            .map(|i| ((i * (j + 1)) as f64 * 0.3).sin())
                            .collect()
                    })
                    .collect(),
            )],
        )
        .unwrap();
        let cases = [
            (
                Protocol::parse("walk:free*2,fast*1,free@slope*1,slow@stairs*1", 3, 0.9).unwrap(),
                Layout::TwoLegs,
            ),
            (Protocol::parse("learning:6", 3, 0.9).unwrap(), Layout::Knee),
            (Protocol::paper_sine(), Layout::Knee),
            (recorded, Layout::TwoLegs),
        ];
        for (protocol, layout) in cases {
            let gains = vec![1.05; protocol.cycles.len()];
            let name = protocol.name.clone();
            let p = Pilot::with_gait(protocol, layout, &crate::sim::profile::Gait::Shipped, gains)
                .unwrap();
            let mut moving = 0;
            for k in 0..3000 {
                let t = p.duration_s() * 1.01 * k as f64 / 3000.0;
                let (full, motion) = (p.sample(t), p.sample_motion(t));
                let b = |x: [f64; MAX_JOINTS]| x.map(f64::to_bits);
                assert_eq!(b(full.angle), b(motion.angle), "{name} at {t}");
                assert_eq!(b(full.velocity), b(motion.velocity), "{name} at {t}");
                assert_eq!(
                    (full.cycle, full.phase.to_bits()),
                    (motion.cycle, motion.phase.to_bits())
                );
                assert_eq!(motion.acceleration, [0.0; MAX_JOINTS]);
                moving += usize::from(full.acceleration.iter().any(|a| *a != 0.0));
            }
            assert!(
                moving > 2000,
                "{name}: the full samples' accelerations are 0 {moving}"
            );
        }
    }

    fn fd_check(p: &Pilot, joints: usize) {
        let h = 1e-6;
        for k in 1..400 {
            let t = p.duration_s() * k as f64 / 400.0;
            let (a, b, c) = (p.sample(t - h), p.sample(t), p.sample(t + h));
            for j in 0..joints {
                let v = (c.angle[j] - a.angle[j]) / (2.0 * h);
                let acc = (c.velocity[j] - a.velocity[j]) / (2.0 * h);
                assert!(
                    (v - b.velocity[j]).abs() < 1e-4 * (1.0 + v.abs()),
                    "t {t} j {j}: v {v} vs {}",
                    b.velocity[j]
                );
                assert!(
                    (acc - b.acceleration[j]).abs() < 1e-2 * (1.0 + acc.abs()),
                    "t {t} j {j}: a {acc} vs {}",
                    b.acceleration[j]
                );
            }
        }
    }

    #[test]
    fn paper_sine_has_11_cycles_with_changes_at_5_and_9() {
        let p = Protocol::paper_sine();
        assert_eq!(p.cycles.len(), 11);
        assert_ne!(p.cycles[3], p.cycles[4]);
        assert_eq!(p.cycles[4], p.cycles[7]);
        assert_ne!(p.cycles[7], p.cycles[8]);
        let pilot = Pilot::new(p, Layout::Knee).unwrap();
        fd_check(&pilot, 1);
        let peak = pilot.sample(0.55).angle[0].to_degrees();
        assert!((peak - 60.0).abs() < 1e-9, "{peak}");
    }

    #[test]
    fn no_heel_strike_is_lost_between_windows() {
        // Recorded periods whose sums round awkwardly (the case that lost a right strike:
        // start 2.184, shift 0.546, a window ending at 2.73 in nanoseconds).
        let cycles = [1.092, 1.092, 1.092, 1.092, 0.932, 0.931]
            .iter()
            .map(|&p| (p, vec![vec![0.1, 0.2, 0.3, 0.2, 0.1]; 4]))
            .collect();
        let pilot = Pilot::new(Protocol::recorded("r", cycles).unwrap(), Layout::TwoLegs).unwrap();
        let mut all = Vec::new();
        pilot.heel_strikes(0.0, pilot.duration_s(), |t, r, _| all.push((t, r)));
        let mut ticked = Vec::new();
        let end_ns = (pilot.duration_s() * 1e9) as u64;
        for k in 0..end_ns / 1_000_000 {
            let (a, b) = (k * 1_000_000, (k + 1) * 1_000_000);
            pilot.heel_strikes(a as f64 * 1e-9, b as f64 * 1e-9, |t, r, _| {
                ticked.push((t, r))
            });
        }
        assert_eq!(ticked, all);
        assert_eq!(all.iter().filter(|s| s.1).count(), 6, "{all:?}");
    }

    #[test]
    fn walks_are_continuous_and_differentiable() {
        let p = Protocol::walk("free*2,fast@slope*2,slow@stairs*2", 0.9).unwrap();
        let pilot = Pilot::new(p, Layout::TwoLegs).unwrap();
        fd_check(&pilot, 4);
        for &s in &pilot.cycle_starts()[1..6] {
            let (a, b) = (pilot.sample(s - 1e-9), pilot.sample(s + 1e-9));
            for j in 0..4 {
                assert!(
                    (a.angle[j] - b.angle[j]).abs() < 1e-6,
                    "jump at {s} joint {j}"
                );
            }
        }
    }

    #[test]
    fn right_leg_is_half_a_cycle_behind() {
        let p = Protocol::walk("free*4", 0.9).unwrap();
        let t = p.cycles[0].period_s;
        let pilot = Pilot::new(p, Layout::TwoLegs).unwrap();
        let a = pilot.sample(1.3 * t);
        let b = pilot.sample(1.8 * t);
        assert!((a.angle[0] - b.angle[2]).abs() < 1e-9);
        assert!((a.angle[1] - b.angle[3]).abs() < 1e-9);
        let mut strikes = Vec::new();
        pilot.heel_strikes(0.0, 2.0 * t, |time, right, _| strikes.push((time, right)));
        assert_eq!(strikes.len(), 4, "{strikes:?}");
    }

    #[test]
    fn seeded_protocols_repeat_and_differ_by_seed() {
        assert_eq!(Protocol::irregular(3), Protocol::irregular(3));
        assert_ne!(Protocol::irregular(3), Protocol::irregular(4));
        let l = Protocol::learning(1, 100);
        assert_eq!(l.cycles.len(), 100);
        let distinct: std::collections::BTreeSet<i64> = l
            .cycles
            .iter()
            .map(|c| (c.period_s * 10.0).round() as i64)
            .collect();
        assert!(
            distinct.len() >= 3,
            "pattern changes expected: {distinct:?}"
        );
    }

    #[test]
    fn bad_names_list_the_valid_ones() {
        assert!(Protocol::parse("sine", 0, 0.9)
            .unwrap_err()
            .to_string()
            .contains("paper-sine"));
        assert!(Protocol::parse("walk:brisk*3", 0, 0.9)
            .unwrap_err()
            .to_string()
            .contains("very_slow"));
        assert!(Protocol::parse("walk:free@mud*3", 0, 0.9)
            .unwrap_err()
            .to_string()
            .contains("unknown terrain"));
        assert!(Pilot::new(Protocol::paper_sine(), Layout::TwoLegs)
            .unwrap_err()
            .to_string()
            .contains("walk:"));
        assert!(PilotBody::parse("D")
            .unwrap_err()
            .to_string()
            .contains("A, B, C"));
    }

    #[test]
    fn protocols_load_from_ron() {
        let text = r#"(format_version: 1, kind: "pilot_protocol", name: "mine", cycles: [
            (period_s: Some(1.0), repeat: 3, shape: Sine(offset_deg: 5.0, amplitude_deg: 50.0)),
            (shape: Clinical(speed: "fast", terrain: Some("slope"))),
        ])"#;
        let p = Protocol::from_ron(text, 0.9).unwrap();
        assert_eq!(p.name, "mine");
        assert_eq!(p.cycles.len(), 4);
        assert_eq!(p.cycles[2], sine(1.0, 50.0));
        assert!((p.cycles[3].period_s - Speed::Fast.stride_period_s(0.9)).abs() < 1e-12);
        let bad = text.replace("Some(1.0)", "Some(-1.0)");
        assert!(Protocol::from_ron(&bad, 0.9)
            .unwrap_err()
            .to_string()
            .contains("cycles[0]: period_s must be"));
        let bad = text.replace("repeat: 3", "repeat: 3000000");
        assert!(Protocol::from_ron(&bad, 0.9)
            .unwrap_err()
            .to_string()
            .contains("expected 1 to 100000"));
        let bad = text.replace("period_s: Some(1.0), ", "");
        assert!(Protocol::from_ron(&bad, 0.9)
            .unwrap_err()
            .to_string()
            .contains("a Sine cycle needs period_s"));
        assert!(Protocol::from_ron(&text.replace("repeat", "repaet"), 0.9)
            .unwrap_err()
            .to_string()
            .contains("repaet"));
    }

    #[test]
    fn winter_segments_by_hand() {
        let a = PilotBody::parse("A").unwrap();
        let t = a.thigh();
        // 0.245 · 1.70 = 0.4165 m; 7.5 kg; COM 0.1803 m; I = 7.5 · (0.323 · 0.4165)² = 0.1357.
        assert!((t.length_m - 0.4165).abs() < 1e-12 && (t.mass_kg - 7.5).abs() < 1e-12);
        assert!((t.com_m - 0.18034).abs() < 1e-5 && (t.inertia_kgm2 - 0.13574).abs() < 1e-4);
        let s = PilotBody::parse("C").unwrap().shank();
        assert!((s.mass_kg - 4.65).abs() < 1e-12 && (s.length_m - 0.4428).abs() < 1e-12);
    }

    #[test]
    fn protocol_errors_carry_the_segment_and_the_name() {
        let e = Protocol::parse("walk:free*x", 0, 0.9).unwrap_err();
        assert!(
            matches!(&e, ProtocolError::SegmentCount { segment, count } if segment == "free*x" && count == "x"),
            "{e:?}"
        );
        let e = Protocol::parse("walk:free@ice", 0, 0.9).unwrap_err();
        assert!(
            matches!(&e, ProtocolError::Segment { source: InvalidValue::UnknownName { what: "terrain", value, .. }, .. } if value == "ice"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "walk segment `free@ice`: unknown terrain `ice` (expected flat, slope, stairs)"
        );
        let e = Protocol::parse("nope", 0, 0.9).unwrap_err();
        assert!(matches!(&e, ProtocolError::Unknown { name } if name == "nope"));
        assert_eq!(
            e.to_string(),
            format!(
                "unknown protocol `nope` (expected one of: {})",
                Protocol::NAMES
            )
        );
        let e = Pilot::new(Protocol::paper_sine(), Layout::TwoLegs).unwrap_err();
        assert!(matches!(e, PilotError::KneeOnly { .. }), "{e:?}");
    }
}
