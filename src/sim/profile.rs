//! The `pilot` artifact: everything that makes one simulated pilot this pilot — body, gait
//! curves per speed, step-to-step variability, straps, sensor lag — as a versioned RON file
//! (`kind: "pilot"`, `schemas/pilot.md`, `data/pilots/{A,B,C}.ron`).
//!
//! - **body**: height and mass; the segments follow from Winter's (2009) fractions
//!   ([`PilotBody::thigh`], [`PilotBody::shank`]), the leg length, and so the stride period of
//!   each speed group, from the height.
//! - **gait**: `Shipped` (the clinical curves of Schwartz et al. 2008 shipped in `data/gait/`,
//!   what A, B and C walk) or `Curves`: per speed group, hip and knee flexion over the cycle
//!   (percent 0–100, degrees). A speed without its own curves walks the `free` ones (or the
//!   first given) at its own cadence.
//! - **variability**: each cycle's period and amplitude scaled by 1 + SD·u, u ~ N(0, 1)
//!   clamped to ±2, seeded by the run's seed (0 for A, B and C: every cycle as the curves).
//! - **straps**: the cuffs' stiffness and damping on the exoskeleton; optionally where the
//!   cuffs sit and the knee platform's strap stiffness (`None`: the run configuration's).
//! - **sensors**: optionally the inclinometers' lag (`None`: the configuration's).
//!
//! A, B and C as files ([`PilotProfile::named`] written out) give the same runs as the names.

use super::pilot::PilotBody;
use crate::gait::conditions::Speed;
use crate::invalid::ArtifactError;
use std::borrow::Cow;

/// The `kind` of a pilot file.
pub const PILOT_KIND: &str = "pilot";
/// The `format_version` this toolkit reads and writes.
pub const PILOT_FORMAT_VERSION: u32 = 1;

/// One speed group's curves, on a percent-of-cycle grid from 0 to 100.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedCurves {
    /// The speed group.
    pub speed: Speed,
    /// Percent of the cycle, increasing from 0 to 100.
    pub percent: Vec<f64>,
    /// Hip flexion, rad.
    pub hip_rad: Vec<f64>,
    /// Knee flexion, rad.
    pub knee_rad: Vec<f64>,
}

/// Where the pilot's gait curves come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Gait {
    /// The shipped clinical curves (Schwartz et al. 2008).
    Shipped,
    /// The pilot's own, per speed group.
    Curves(Vec<SpeedCurves>),
}

impl Gait {
    /// The curves a cycle of `speed` walks: its own, else `free`'s, else the first
    /// (`None`: the shipped curves).
    pub fn for_speed(&self, speed: Speed) -> Option<&SpeedCurves> {
        match self {
            Gait::Shipped => None,
            Gait::Curves(c) => c
                .iter()
                .find(|s| s.speed == speed)
                .or_else(|| c.iter().find(|s| s.speed == Speed::Free))
                .or_else(|| c.first()),
        }
    }
}

/// Step-to-step variability: relative SDs of each cycle's period and amplitude.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variability {
    /// SD of a cycle's period, fraction of the nominal.
    pub period_sd_frac: f64,
    /// SD of a cycle's amplitude about the curve's mean, fraction.
    pub amplitude_sd_frac: f64,
}

/// What the pilot overrides of the run configuration (`None`: the configuration's).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Overrides {
    /// Thigh cuff position, fraction of the thigh from the hip.
    pub thigh_cuff_frac: Option<f64>,
    /// Shank cuff position, fraction of the shank from the knee.
    pub shank_cuff_frac: Option<f64>,
    /// The knee platform's strap stiffness, N·m/rad.
    pub knee_strap_stiffness_nm_per_rad: Option<f64>,
    /// The inclinometers' first-order lag, s.
    pub inclinometer_lag_s: Option<f64>,
}

/// Where a pilot file came from.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Provenance {
    /// The tool and version that wrote it.
    pub made_by: String,
    /// What it was made from (a gait file, a generator and its seed, the paper).
    pub source: String,
    /// Free text.
    pub notes: String,
}

/// A pilot: body, gait, variability, straps and sensors.
#[derive(Debug, Clone, PartialEq)]
pub struct PilotProfile {
    /// Body and cuffs.
    pub body: PilotBody,
    /// Gait curves.
    pub gait: Gait,
    /// Step-to-step variability.
    pub variability: Variability,
    /// Straps and sensors that differ from the configuration.
    pub overrides: Overrides,
    /// Where it came from.
    pub provenance: Provenance,
}

impl PilotProfile {
    /// A, B or C as they always were: shipped curves, no variability, no overrides.
    pub fn named(body: PilotBody) -> Self {
        let source = format!(
            "pilot {} of the paper (Sec. III-B2); cuff stiffness and damping: our assumption (sim::pilot)",
            body.name
        );
        Self {
            body,
            gait: Gait::Shipped,
            variability: Variability::default(),
            overrides: Overrides::default(),
            provenance: Provenance {
                made_by: format!("ccp {}", crate::VERSION),
                source,
                notes: String::new(),
            },
        }
    }

    /// A pilot of `height_m` and `mass_kg` walking the given curves (one speed group or
    /// more), cuffs as [`cuffs_for_mass`], no variability; validated as a file is.
    pub fn from_curves(
        name: &str,
        height_m: f64,
        mass_kg: f64,
        curves: Vec<SpeedCurves>,
        source: String,
    ) -> Result<Self, ProfileError> {
        let (k, c) = cuffs_for_mass(mass_kg);
        let p = Self {
            body: PilotBody {
                name: Cow::Owned(name.to_string()),
                height_m,
                mass_kg,
                cuff_stiffness_n_per_m: k,
                cuff_damping_ns_per_m: c,
            },
            gait: Gait::Curves(curves),
            variability: Variability::default(),
            overrides: Overrides::default(),
            provenance: Provenance {
                made_by: format!("ccp {}", crate::VERSION),
                source,
                notes: String::new(),
            },
        };
        // The file's checks are the one place the ranges live.
        Self::from_ron(&p.to_ron())
    }

    /// Parses and validates a pilot file.
    pub fn from_ron(text: &str) -> Result<Self, ProfileError> {
        #[derive(serde::Deserialize)]
        struct Kind {
            #[serde(default)]
            kind: String,
        }
        if let Ok(Kind { kind: k }) = ron::from_str::<Kind>(text) {
            if !k.is_empty() && k != PILOT_KIND {
                return Err(ArtifactError::wrong_kind(k, PILOT_KIND).into());
            }
        }
        let f: file::PilotFile =
            ron::from_str(text).map_err(|e| crate::ron_error::RonError::new(text, e))?;
        f.into_profile()
    }

    /// The pilot as a RON file (parses back to the same pilot).
    pub fn to_ron(&self) -> String {
        let cfg = ron::ser::PrettyConfig::new()
            .struct_names(false)
            .indentor("  ");
        let mut out = String::from("// a ccp pilot (schemas/pilot.md)\n");
        out.push_str(
            &ron::ser::to_string_pretty(&file::PilotFile::from_profile(self), cfg)
                .expect("a pilot always serialises"),
        );
        out.push('\n');
        out
    }
}

impl PilotProfile {
    /// Draws the step-to-step variability into `protocol` (each cycle's period scaled) and
    /// returns each cycle's amplitude factor for [`super::pilot::Pilot::with_gait`]; with no
    /// variability the protocol is untouched and the factors are empty (every cycle as the
    /// curves). Seeded by `seed`, a stream of its own.
    pub fn vary(&self, protocol: &mut super::pilot::Protocol, seed: u64) -> Vec<f64> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let v = self.variability;
        if v.period_sd_frac == 0.0 && v.amplitude_sd_frac == 0.0 {
            return Vec::new();
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x9170_7a11);
        let mut normal = || {
            let u: f64 = StandardNormal.sample(&mut rng);
            u.clamp(-2.0, 2.0)
        };
        protocol
            .cycles
            .iter_mut()
            .map(|c| {
                c.period_s *= 1.0 + v.period_sd_frac * normal();
                1.0 + v.amplitude_sd_frac * normal()
            })
            .collect()
    }

    /// Sets what the pilot overrides in a run configuration (straps, cuff placement, sensor
    /// lag); a pilot without overrides leaves it as it is.
    pub fn apply(&self, config: &mut crate::config::RunConfig) {
        let o = self.overrides;
        if let Some(v) = o.thigh_cuff_frac {
            config.hualex.thigh_cuff_frac = v;
        }
        if let Some(v) = o.shank_cuff_frac {
            config.hualex.shank_cuff_frac = v;
        }
        if let Some(v) = o.knee_strap_stiffness_nm_per_rad {
            config.knee.strap_stiffness_nm_per_rad = v;
        }
        if let Some(v) = o.inclinometer_lag_s {
            config.sensors.inclinometer_lag_s = v;
        }
    }
}

/// Cuff stiffness (N/m) and damping (N·s/m) for a pilot of `mass_kg`: linear between the
/// paper's pilots' values (A 75 kg: 3.0 kN/m, 30; B 85 kg: 2.6 kN/m, 28; C 100 kg: 2.2 kN/m,
/// 26 — our assumption, `sim::pilot`: more soft tissue under the cuff, softer), extended at the
/// end slopes and held within 1.5–3.5 kN/m and 20–35 N·s/m.
pub fn cuffs_for_mass(mass_kg: f64) -> (f64, f64) {
    let pts =
        PilotBody::ALL.map(|b| (b.mass_kg, b.cuff_stiffness_n_per_m, b.cuff_damping_ns_per_m));
    let seg = if mass_kg <= pts[1].0 {
        (pts[0], pts[1])
    } else {
        (pts[1], pts[2])
    };
    let f = (mass_kg - seg.0 .0) / (seg.1 .0 - seg.0 .0);
    let k = seg.0 .1 + f * (seg.1 .1 - seg.0 .1);
    let c = seg.0 .2 + f * (seg.1 .2 - seg.0 .2);
    (k.clamp(1500.0, 3500.0), c.clamp(20.0, 35.0))
}

/// Checks a value is finite and within [lo, hi], naming the field.
fn within(field: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), ProfileError> {
    if v >= lo && v <= hi {
        Ok(())
    } else {
        Err(ProfileError::Range {
            field,
            value: v,
            min: lo,
            max: hi,
        })
    }
}

/// A pilot file that does not parse or whose values are out of range.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ProfileError {
    /// The RON does not parse.
    #[error(transparent)]
    Syntax(#[from] crate::ron_error::RonError),
    /// Another kind of artifact, or another format version.
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
    /// The name is empty or longer than 64 characters.
    #[error("name: `{name}` must be 1 to 64 characters")]
    Name {
        /// The name given.
        name: String,
    },
    /// A value outside its range (or NaN).
    #[error("{field}: {value} is outside [{min}, {max}]")]
    Range {
        /// The field's path (`body.height_m`).
        field: &'static str,
        /// The value given.
        value: f64,
        /// The lowest value accepted.
        min: f64,
        /// The highest.
        max: f64,
    },
    /// `gait: Curves([])`.
    #[error("gait: Curves needs at least one speed group")]
    NoCurves,
    /// A speed group's curves.
    #[error("gait[{index}]: {problem}")]
    Curves {
        /// Its index in `gait`.
        index: usize,
        /// What is wrong with them.
        #[source]
        problem: CurvesProblem,
    },
}

/// What is wrong with one speed group's curves in a pilot file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CurvesProblem {
    /// No such speed group.
    #[error(transparent)]
    Speed(crate::invalid::InvalidValue),
    /// The speed group is given twice.
    #[error("speed `{0}` is given twice")]
    Twice(String),
    /// Too few or too many samples.
    #[error("percent has {0} samples; expected 8 to 1001")]
    Samples(usize),
    /// The angle columns differ in length from `percent`.
    #[error(
        "hip_flexion_deg has {hip} and knee_flexion_deg {knee} samples; percent has {percent}"
    )]
    Lengths {
        /// `hip_flexion_deg`'s samples.
        hip: usize,
        /// `knee_flexion_deg`'s.
        knee: usize,
        /// `percent`'s.
        percent: usize,
    },
    /// `percent` does not start at 0 and end at 100.
    #[error("percent must run from 0 to 100, got {first} to {last}")]
    PercentEnds {
        /// The first value.
        first: f64,
        /// The last.
        last: f64,
    },
    /// `percent` does not increase.
    #[error("percent must increase")]
    PercentOrder,
    /// An angle beyond ±150°.
    #[error("{curve}[{index}]: {value} is not an angle in [-150, 150] degrees")]
    Angle {
        /// `hip_flexion_deg` or `knee_flexion_deg`.
        curve: &'static str,
        /// The sample.
        index: usize,
        /// Its value, degrees.
        value: f64,
    },
}

mod file {
    //! The serialised form (units in names, degrees at the edge).
    use super::*;

    #[derive(serde::Serialize, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    pub(super) struct PilotFile {
        format_version: u32,
        kind: String,
        name: String,
        #[serde(default)]
        provenance: Provenance,
        body: BodyFile,
        straps: StrapsFile,
        #[serde(default)]
        sensors: SensorsFile,
        #[serde(default)]
        variability: Variability,
        gait: GaitFile,
    }

    #[derive(serde::Serialize, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct BodyFile {
        height_m: f64,
        mass_kg: f64,
    }

    #[derive(serde::Serialize, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct StrapsFile {
        cuff_stiffness_n_per_m: f64,
        cuff_damping_ns_per_m: f64,
        #[serde(default)]
        thigh_cuff_frac: Option<f64>,
        #[serde(default)]
        shank_cuff_frac: Option<f64>,
        #[serde(default)]
        knee_strap_stiffness_nm_per_rad: Option<f64>,
    }

    #[derive(serde::Serialize, serde::Deserialize, Default)]
    #[serde(deny_unknown_fields)]
    struct SensorsFile {
        #[serde(default)]
        inclinometer_lag_s: Option<f64>,
    }

    #[derive(serde::Serialize, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    enum GaitFile {
        Shipped,
        Curves(Vec<CurvesFile>),
    }

    #[derive(serde::Serialize, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct CurvesFile {
        speed: String,
        percent: Vec<f64>,
        hip_flexion_deg: Vec<f64>,
        knee_flexion_deg: Vec<f64>,
    }

    impl PilotFile {
        pub(super) fn from_profile(p: &PilotProfile) -> Self {
            let gait = match &p.gait {
                Gait::Shipped => GaitFile::Shipped,
                Gait::Curves(c) => GaitFile::Curves(
                    c.iter()
                        .map(|s| CurvesFile {
                            speed: s.speed.name().into(),
                            percent: s.percent.clone(),
                            hip_flexion_deg: s.hip_rad.iter().map(|v| v.to_degrees()).collect(),
                            knee_flexion_deg: s.knee_rad.iter().map(|v| v.to_degrees()).collect(),
                        })
                        .collect(),
                ),
            };
            Self {
                format_version: PILOT_FORMAT_VERSION,
                kind: PILOT_KIND.into(),
                name: p.body.name.to_string(),
                provenance: p.provenance.clone(),
                body: BodyFile {
                    height_m: p.body.height_m,
                    mass_kg: p.body.mass_kg,
                },
                straps: StrapsFile {
                    cuff_stiffness_n_per_m: p.body.cuff_stiffness_n_per_m,
                    cuff_damping_ns_per_m: p.body.cuff_damping_ns_per_m,
                    thigh_cuff_frac: p.overrides.thigh_cuff_frac,
                    shank_cuff_frac: p.overrides.shank_cuff_frac,
                    knee_strap_stiffness_nm_per_rad: p.overrides.knee_strap_stiffness_nm_per_rad,
                },
                sensors: SensorsFile {
                    inclinometer_lag_s: p.overrides.inclinometer_lag_s,
                },
                variability: p.variability,
                gait,
            }
        }

        pub(super) fn into_profile(self) -> Result<PilotProfile, ProfileError> {
            if self.kind != PILOT_KIND {
                return Err(ArtifactError::wrong_kind(self.kind, PILOT_KIND).into());
            }
            if self.format_version != PILOT_FORMAT_VERSION {
                return Err(ArtifactError::Version {
                    found: self.format_version,
                    supported: PILOT_FORMAT_VERSION,
                    ccp: None,
                }
                .into());
            }
            if self.name.is_empty() || self.name.len() > 64 {
                return Err(ProfileError::Name { name: self.name });
            }
            within("body.height_m", self.body.height_m, 1.0, 2.3)?;
            within("body.mass_kg", self.body.mass_kg, 30.0, 200.0)?;
            let s = &self.straps;
            within(
                "straps.cuff_stiffness_n_per_m",
                s.cuff_stiffness_n_per_m,
                100.0,
                100_000.0,
            )?;
            within(
                "straps.cuff_damping_ns_per_m",
                s.cuff_damping_ns_per_m,
                0.0,
                10_000.0,
            )?;
            for (n, v, lo, hi) in [
                ("straps.thigh_cuff_frac", s.thigh_cuff_frac, 0.05, 1.0),
                ("straps.shank_cuff_frac", s.shank_cuff_frac, 0.05, 1.0),
                (
                    "straps.knee_strap_stiffness_nm_per_rad",
                    s.knee_strap_stiffness_nm_per_rad,
                    1.0,
                    10_000.0,
                ),
                (
                    "sensors.inclinometer_lag_s",
                    self.sensors.inclinometer_lag_s,
                    0.0,
                    0.5,
                ),
            ] {
                if let Some(v) = v {
                    within(n, v, lo, hi)?;
                }
            }
            within(
                "variability.period_sd_frac",
                self.variability.period_sd_frac,
                0.0,
                0.2,
            )?;
            within(
                "variability.amplitude_sd_frac",
                self.variability.amplitude_sd_frac,
                0.0,
                0.3,
            )?;
            let gait = match self.gait {
                GaitFile::Shipped => Gait::Shipped,
                GaitFile::Curves(c) => Gait::Curves(curves(c)?),
            };
            Ok(PilotProfile {
                body: PilotBody {
                    name: Cow::Owned(self.name),
                    height_m: self.body.height_m,
                    mass_kg: self.body.mass_kg,
                    cuff_stiffness_n_per_m: s.cuff_stiffness_n_per_m,
                    cuff_damping_ns_per_m: s.cuff_damping_ns_per_m,
                },
                gait,
                variability: self.variability,
                overrides: Overrides {
                    thigh_cuff_frac: s.thigh_cuff_frac,
                    shank_cuff_frac: s.shank_cuff_frac,
                    knee_strap_stiffness_nm_per_rad: s.knee_strap_stiffness_nm_per_rad,
                    inclinometer_lag_s: self.sensors.inclinometer_lag_s,
                },
                provenance: self.provenance,
            })
        }
    }

    fn curves(c: Vec<CurvesFile>) -> Result<Vec<SpeedCurves>, ProfileError> {
        if c.is_empty() {
            return Err(ProfileError::NoCurves);
        }
        let mut out: Vec<SpeedCurves> = Vec::with_capacity(c.len());
        for (i, s) in c.into_iter().enumerate() {
            let at = |problem| ProfileError::Curves { index: i, problem };
            let speed = Speed::parse(&s.speed).map_err(|e| at(CurvesProblem::Speed(e)))?;
            if out.iter().any(|o| o.speed == speed) {
                return Err(at(CurvesProblem::Twice(s.speed)));
            }
            let n = s.percent.len();
            if !(8..=1001).contains(&n) {
                return Err(at(CurvesProblem::Samples(n)));
            }
            if s.hip_flexion_deg.len() != n || s.knee_flexion_deg.len() != n {
                return Err(at(CurvesProblem::Lengths {
                    hip: s.hip_flexion_deg.len(),
                    knee: s.knee_flexion_deg.len(),
                    percent: n,
                }));
            }
            if s.percent[0] != 0.0 || s.percent[n - 1] != 100.0 {
                return Err(at(CurvesProblem::PercentEnds {
                    first: s.percent[0],
                    last: s.percent[n - 1],
                }));
            }
            if s.percent.windows(2).any(|w| !(w[1] > w[0])) {
                return Err(at(CurvesProblem::PercentOrder));
            }
            for (name, v) in [
                ("hip_flexion_deg", &s.hip_flexion_deg),
                ("knee_flexion_deg", &s.knee_flexion_deg),
            ] {
                if let Some((k, x)) = v.iter().enumerate().find(|(_, x)| !(x.abs() <= 150.0)) {
                    return Err(at(CurvesProblem::Angle {
                        curve: name,
                        index: k,
                        value: *x,
                    }));
                }
            }
            out.push(SpeedCurves {
                speed,
                percent: s.percent,
                hip_rad: s.hip_flexion_deg.iter().map(|v| v.to_radians()).collect(),
                knee_rad: s.knee_flexion_deg.iter().map(|v| v.to_radians()).collect(),
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_named_pilot_round_trips_through_its_file() {
        for name in ["A", "B", "C"] {
            let p = PilotProfile::named(PilotBody::parse(name).unwrap());
            let back = PilotProfile::from_ron(&p.to_ron()).unwrap();
            assert_eq!(back.body.name, p.body.name);
            assert_eq!(back, p);
        }
    }

    /// The shipped files are A, B and C as the names give them (provenance aside).
    #[test]
    fn the_shipped_files_are_the_named_pilots() {
        for name in ["A", "B", "C"] {
            let path = format!("{}/data/pilots/{name}.ron", env!("CARGO_MANIFEST_DIR"));
            let f = PilotProfile::from_ron(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let n = PilotProfile::named(PilotBody::parse(name).unwrap());
            assert_eq!(
                (&f.body, &f.gait, f.variability, f.overrides),
                (&n.body, &n.gait, n.variability, n.overrides),
                "{path}"
            );
        }
    }

    #[test]
    fn bad_files_name_the_field() {
        let p = PilotProfile::named(PilotBody::parse("A").unwrap()).to_ron();
        for (from, to, message) in [
            ("height_m: 1.7", "height_m: 17.0", "body.height_m: 17"),
            ("format_version: 1", "format_version: 9", "format_version 9"),
            ("kind: \"pilot\"", "kind: \"dmp_model\"", "dmp_model"),
            ("mass_kg", "mass_lb", "mass_lb"),
        ] {
            let e = PilotProfile::from_ron(&p.replace(from, to))
                .unwrap_err()
                .to_string();
            assert!(e.contains(message), "{from} -> {to}: {e}");
        }
    }

    #[test]
    fn curves_are_checked_and_fall_back_to_free() {
        let c = SpeedCurves {
            speed: Speed::Fast,
            percent: (0..=10).map(|k| k as f64 * 10.0).collect(),
            hip_rad: vec![0.1; 11],
            knee_rad: vec![0.2; 11],
        };
        let mut p = PilotProfile::named(PilotBody::parse("A").unwrap());
        p.gait = Gait::Curves(vec![c]);
        let back = PilotProfile::from_ron(&p.to_ron()).unwrap();
        assert_eq!(back.gait.for_speed(Speed::Slow).unwrap().speed, Speed::Fast);
        let bad = p.to_ron().replacen("100.0", "90.0", 1);
        assert!(
            PilotProfile::from_ron(&bad)
                .unwrap_err()
                .to_string()
                .contains("0 to 100"),
            "{bad}"
        );
    }
}
