//! The `dmp_model` artifact: fitted primitives of one or more joints, as versioned RON.
//!
//! Written by `ccp fit-dmp`, read by `ccp rollout` and the later stages. The format is
//! documented with an annotated example in `schemas/dmp_model.ron` and in `schemas/README.md`.
//! A reader first looks only at `format_version` and `kind`, so that a file of another version
//! or kind is refused with a message saying what was found and what is supported, before any
//! field-level error about a format it does not know; then the whole file is read with unknown
//! fields refused, and every value is validated ([`ModelFile::primitives`]).

use crate::dmp::{Dmp, DmpError, DmpParams, Kernels};
use serde::{Deserialize, Serialize};
use std::fmt;

/// The `format_version` this toolkit writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The `kind` of a model artifact.
pub const KIND: &str = "dmp_model";

/// A fitted model: one primitive per joint, sharing the gait-cycle period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always [`FORMAT_VERSION`] when written by this toolkit.
    pub format_version: u32,
    /// Always [`KIND`].
    pub kind: String,
    /// Version of the `ccp` that wrote the file.
    pub toolkit_version: String,
    /// τ: the gait-cycle period, s.
    pub period_s: f64,
    /// What the model was fitted from.
    pub source: Source,
    /// One entry per joint.
    pub joints: Vec<JointModel>,
}

/// Provenance: the input file and how its cycle was obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Source {
    /// The input file as named on the command line (`-` for standard input).
    pub file: String,
    /// SHA-256 of the input file's bytes, lowercase hex.
    pub sha256: String,
    /// `percent_cycle` or `time_series`.
    pub shape: String,
    /// How the period was obtained, e.g. `--period 1.1` or `--speed free --leg-length 0.9`.
    pub period_from: String,
    /// Cycles averaged into the demonstration.
    pub cycles: usize,
    /// Standard deviation of the cycle periods, s.
    pub period_sd_s: f64,
    /// Samples of the input that were outside every complete cycle.
    pub dropped_samples: usize,
}

/// One joint's primitive and the quality of its fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointModel {
    /// Joint name (the column name without `_mean_deg`, `_deg`, `_rad`).
    pub name: String,
    /// The input column.
    pub column: String,
    /// α_z of eq (1).
    pub alpha_z: f64,
    /// β_z of eq (1).
    pub beta_z: f64,
    /// α_x of eq (5).
    pub alpha_x: f64,
    /// Kernel standard deviation in normalised time t/τ (Table II's σ_i, see `dmp::kernels`).
    pub kernel_sigma: f64,
    /// Kernel centres c_i in phase, eq (4).
    pub centres: Vec<f64>,
    /// Kernel widths h_i, eq (4).
    pub widths: Vec<f64>,
    /// Kernel weights w_i, eq (3).
    pub weights: Vec<f64>,
    /// y₀, rad.
    pub start_rad: f64,
    /// g, rad.
    pub goal_rad: f64,
    /// `lwr` or `ls`.
    pub solver: String,
    /// How well the primitive reproduces its demonstration.
    pub fit: FitReport,
}

impl JointModel {
    /// The artifact entry of a fitted primitive.
    pub fn from_dmp(
        name: &str,
        column: &str,
        dmp: &Dmp,
        solver: &str,
        kernel_sigma: f64,
        fit: FitReport,
    ) -> Self {
        let p = dmp.params();
        Self {
            name: name.into(),
            column: column.into(),
            alpha_z: p.alpha_z,
            beta_z: p.beta_z,
            alpha_x: p.alpha_x,
            kernel_sigma,
            centres: dmp.kernels().centres().to_vec(),
            widths: dmp.kernels().widths().to_vec(),
            weights: dmp.weights().to_vec(),
            start_rad: dmp.start_rad(),
            goal_rad: dmp.goal_rad(),
            solver: solver.into(),
            fit,
        }
    }
}

/// Reproduction quality of a fit, measured by integrating at 1 kHz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitReport {
    /// Samples of the demonstration.
    pub samples: usize,
    /// MSE / variance of the demonstration.
    pub nmse: f64,
    /// Largest absolute error, degrees.
    pub max_error_deg: f64,
    /// Root mean squared error, degrees.
    pub rmse_deg: f64,
    /// Mean across-cycle standard deviation of the demonstration, degrees (0 for one cycle).
    pub spread_mean_deg: f64,
    /// Largest across-cycle standard deviation, degrees.
    pub spread_max_deg: f64,
}

/// Why a model file could not be used.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelError {
    /// Not RON, or not of this format (with the position of the problem).
    Syntax {
        /// Line, 1-based.
        line: usize,
        /// Column, 1-based.
        col: usize,
        /// What the RON reader said.
        message: String,
    },
    /// `kind` is not [`KIND`].
    WrongKind(String),
    /// `format_version` is not [`FORMAT_VERSION`].
    WrongVersion(u32),
    /// A field is missing from the header.
    MissingHeader(&'static str),
    /// A value is invalid.
    Invalid {
        /// Joint, if the problem is in one.
        joint: Option<String>,
        /// What is wrong.
        error: DmpError,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::Syntax { line, col, message } => write!(f, "{line}:{col}: {message}"),
            ModelError::WrongKind(k) => {
                write!(f, "this is a `{k}` artifact, not a `{KIND}` (a model written by `ccp fit-dmp`)")
            }
            ModelError::WrongVersion(v) => write!(
                f,
                "format_version {v} is not supported (this ccp {} reads format_version {FORMAT_VERSION})",
                crate::VERSION
            ),
            ModelError::MissingHeader(field) => {
                write!(f, "no `{field}` field: not a ccp artifact (expected `{field}` at the top level)")
            }
            ModelError::Invalid { joint: Some(j), error } => write!(f, "joint {j}: {error}"),
            ModelError::Invalid { joint: None, error } => write!(f, "{error}"),
        }
    }
}

impl std::error::Error for ModelError {}

#[derive(Deserialize)]
struct Header {
    format_version: Option<u32>,
    kind: Option<String>,
}

fn syntax(text: &str, e: ron::error::SpannedError) -> ModelError {
    let full = crate::ron_error::describe(text, &e);
    let prefix = format!("{}:{}: ", e.span.end.line, e.span.end.col);
    ModelError::Syntax {
        line: e.span.end.line,
        col: e.span.end.col,
        message: full.strip_prefix(&prefix).unwrap_or(&full).to_string(),
    }
}

impl ModelFile {
    /// Parses and checks the header (kind, version) and every field.
    pub fn parse(text: &str) -> Result<Self, ModelError> {
        let header: Header = ron::Options::default()
            .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
            .from_str(text)
            .map_err(|e| syntax(text, e))?;
        let kind = header.kind.ok_or(ModelError::MissingHeader("kind"))?;
        if kind != KIND {
            return Err(ModelError::WrongKind(kind));
        }
        let version = header
            .format_version
            .ok_or(ModelError::MissingHeader("format_version"))?;
        if version != FORMAT_VERSION {
            return Err(ModelError::WrongVersion(version));
        }
        let m: ModelFile = ron::from_str(text).map_err(|e| syntax(text, e))?;
        m.primitives()?;
        Ok(m)
    }

    /// The RON text, with a comment line pointing at the format's documentation.
    pub fn to_ron(&self) -> String {
        let cfg = ron::ser::PrettyConfig::new()
            .struct_names(false)
            .compact_arrays(true)
            .indentor("  ");
        let body = ron::ser::to_string_pretty(self, cfg).expect("a model always serialises");
        format!("// ccp dmp_model artifact; format: schemas/dmp_model.ron\n{body}\n")
    }

    /// The validated primitive of every joint, in file order.
    pub fn primitives(&self) -> Result<Vec<(String, Dmp)>, ModelError> {
        let period = crate::dmp::positive("period_s", self.period_s)
            .map_err(|error| ModelError::Invalid { joint: None, error })?;
        self.joints
            .iter()
            .map(|j| {
                let invalid = |error| ModelError::Invalid {
                    joint: Some(j.name.clone()),
                    error,
                };
                let params = DmpParams {
                    alpha_z: j.alpha_z,
                    beta_z: j.beta_z,
                    alpha_x: j.alpha_x,
                };
                let kernels =
                    Kernels::from_parts(j.centres.clone(), j.widths.clone()).map_err(invalid)?;
                let dmp = Dmp::new(
                    params,
                    kernels,
                    j.weights.clone(),
                    j.start_rad,
                    j.goal_rad,
                    period,
                )
                .map_err(invalid)?;
                Ok((j.name.clone(), dmp))
            })
            .collect()
    }
}

/// SHA-256 of `bytes`, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> ModelFile {
        ModelFile {
            format_version: FORMAT_VERSION,
            kind: KIND.into(),
            toolkit_version: crate::VERSION.into(),
            period_s: 1.1,
            source: Source {
                file: "g.csv".into(),
                sha256: sha256_hex(b"abc"),
                shape: "percent_cycle".into(),
                period_from: "--period 1.1".into(),
                cycles: 1,
                period_sd_s: 0.0,
                dropped_samples: 0,
            },
            joints: vec![JointModel {
                name: "knee_flexion".into(),
                column: "knee_flexion_mean_deg".into(),
                alpha_z: 4.0,
                beta_z: 1.0,
                alpha_x: 2.0,
                kernel_sigma: 0.0386,
                centres: vec![1.0, 0.5],
                widths: vec![80.0, 300.0],
                weights: vec![0.1, -0.25],
                start_rad: 0.1,
                goal_rad: 0.1,
                solver: "ls".into(),
                fit: FitReport {
                    samples: 51,
                    nmse: 1e-5,
                    max_error_deg: 0.1,
                    rmse_deg: 0.05,
                    spread_mean_deg: 0.0,
                    spread_max_deg: 0.0,
                },
            }],
        }
    }

    #[test]
    fn round_trips_exactly() {
        let m = sample();
        assert_eq!(ModelFile::parse(&m.to_ron()).unwrap(), m);
    }

    #[test]
    fn sha256_of_abc() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn refuses_other_versions_and_kinds_by_name() {
        let text = sample()
            .to_ron()
            .replace("format_version: 1", "format_version: 7");
        let e = ModelFile::parse(&text).unwrap_err();
        assert_eq!(e, ModelError::WrongVersion(7));
        assert!(e.to_string().contains("format_version 7 is not supported"));
        assert!(e.to_string().contains("reads format_version 1"));
        let text = sample().to_ron().replace("\"dmp_model\"", "\"ccp_params\"");
        assert!(ModelFile::parse(&text)
            .unwrap_err()
            .to_string()
            .contains("`ccp_params` artifact"));
    }

    #[test]
    fn refuses_unknown_fields_with_a_position() {
        let text = sample()
            .to_ron()
            .replace("period_s:", "period_z: 1.0,\n  period_s:");
        match ModelFile::parse(&text).unwrap_err() {
            ModelError::Syntax { line, message, .. } => {
                assert!(line > 1);
                assert!(message.contains("period_z"), "{message}");
            }
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn refuses_invalid_values() {
        let text = sample().to_ron().replace("-0.25", "NaN");
        let e = ModelFile::parse(&text).unwrap_err();
        assert!(
            e.to_string()
                .contains("joint knee_flexion: weight must be finite"),
            "{e}"
        );
    }
}

/// The hip and knee primitives `ccp run` drives when no model is given: 25 kernels fitted by
/// least squares to the shipped free-walking curves (Schwartz 2008), at the free-walking
/// period of a pilot of leg length `leg_length_m` (named `pilot` in the model's provenance).
pub fn shipped_free_walking(
    leg_length_m: f64,
    pilot: &str,
) -> Result<(Vec<(String, Dmp)>, ModelFile), ShippedModelError> {
    let speed = crate::gait::conditions::Speed::Free;
    let file = crate::gait::shipped::file_name(speed);
    let csv = crate::gait::shipped::csv(speed);
    let cols = [
        "hip_flexion_mean_deg".to_string(),
        "knee_flexion_mean_deg".to_string(),
    ];
    let data = crate::gait::parse_csv(csv.as_bytes(), &file, &cols)?;
    let period = speed.stride_period_s(leg_length_m);
    let demo = crate::gait::cycles::demonstration(&data, Some(period))
        .map_err(ShippedModelError::Cycles)?;
    let sigma = crate::dmp::kernels::paper_sigma(25);
    let opts = crate::dmp::FitOptions {
        params: Default::default(),
        kernels: Kernels::evenly_in_time(25, 2.0, sigma)?,
        solver: crate::dmp::Solver::Ls,
    };
    let mut fitter = crate::dmp::Fitter::new(&opts)?;
    let mut prims = Vec::new();
    let mut joints = Vec::new();
    for j in &demo.joints {
        let d = fitter.fit(&demo.times_s, &j.y_rad)?;
        let q = crate::dmp::fit::reproduction(&d, &demo.times_s, &j.y_rad)?;
        let report = FitReport {
            samples: demo.times_s.len(),
            nmse: q.nmse,
            max_error_deg: q.max_error_rad.to_degrees(),
            rmse_deg: q.rmse_rad.to_degrees(),
            spread_mean_deg: 0.0,
            spread_max_deg: 0.0,
        };
        joints.push(JointModel::from_dmp(
            &j.joint, &j.column, &d, "ls", sigma, report,
        ));
        prims.push((j.joint.clone(), d));
    }
    let file_model = ModelFile {
        format_version: FORMAT_VERSION,
        kind: KIND.into(),
        toolkit_version: crate::VERSION.into(),
        period_s: period,
        source: Source {
            file: file.clone(),
            sha256: sha256_hex(csv.as_bytes()),
            shape: "percent_cycle".into(),
            period_from: format!(
                "ccp run default: --speed free --leg-length {:.4} (pilot {})",
                leg_length_m, pilot
            ),
            cycles: 1,
            period_sd_s: 0.0,
            dropped_samples: 0,
        },
        joints,
    };
    Ok((prims, file_model))
}

/// The shipped curves could not be fitted (a broken build: they are embedded and tested).
#[derive(Debug, thiserror::Error)]
pub enum ShippedModelError {
    /// The embedded CSV does not parse.
    #[error(transparent)]
    Gait(#[from] crate::gait::GaitError),
    /// Its cycle could not be cut.
    #[error("{0}")]
    Cycles(#[source] crate::gait::cycles::CycleError),
    /// A fit failed.
    #[error(transparent)]
    Dmp(#[from] DmpError),
}
