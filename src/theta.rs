//! The `ccp_params` artifact: Θ = [c_k, c_d, k_p, k_d] of eqs (6)–(8) per joint, as versioned RON.
//!
//! Read by `ccp run --params FILE` (and `learn-ccp --params`); written by hand, by `ccp run --learn
//! --params-out` and by `ccp learn-ccp`, which also keep the learning history and where exploration
//! left off.
//! Like every artifact it has `format_version` and `kind`, and a reader refuses other versions
//! and kinds by name before reading further. Documented in `schemas/ccp_params.ron`.

use crate::control::ccp::ThetaError;
use crate::control::primitive::Theta;
use crate::invalid::ArtifactError;
use crate::learn::noise::ExplorationError;
use crate::model::ModelError;
use crate::ron_error::RonError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The `format_version` written and read.
pub const FORMAT_VERSION: u32 = 1;
/// The `kind`.
pub const KIND: &str = "ccp_params";

/// Θ per joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamsFile {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// [`KIND`].
    pub kind: String,
    /// Θ by plant joint name (`knee`; `left_hip`, `left_knee`, `right_hip`, `right_knee`).
    pub joints: BTreeMap<String, Theta>,
    /// Free text: where these values come from.
    #[serde(default)]
    pub note: String,
    /// The update rule that learned them (`pi2`, `pibb`), if learned.
    #[serde(default)]
    pub algorithm: Option<String>,
    /// Per joint, the trajectory cost R (eq 17) of every noiseless evaluation while learning.
    #[serde(default)]
    pub history: BTreeMap<String, Vec<f64>>,
    /// Per joint, the effective products [c_k·k_p, c_k·k_d, c_d·k_p, c_d·k_d] — what enters
    /// eqs (6)–(8); Θ itself is not unique (informational, written by [`ParamsFile::with_products`]).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub products: BTreeMap<String, [f64; 4]>,
    /// The learning settings that produced Θ, if learned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<crate::learn::schedule::LearnParams>,
    /// Where the learning data came from: session files and their SHA-256, if learned offline.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sources: Vec<String>,
    /// Per joint, the exploration distribution learning left off at, so that the next
    /// `run --explore --params` / `run --learn --params` continues from it (learn::noise).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub exploration: BTreeMap<String, crate::learn::noise::ExplorationState>,
}

#[derive(Deserialize)]
struct Header {
    format_version: Option<u32>,
    kind: Option<String>,
}

/// A Θ file that [`ParamsFile::parse`] refuses.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ThetaFileError {
    /// The RON does not parse.
    #[error(transparent)]
    Syntax(#[from] RonError),
    /// Another kind of artifact, or another format version.
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
    /// The header lacks `kind` or `format_version` (worded as a model's).
    #[error("{}", ModelError::MissingHeader(.0))]
    MissingHeader(&'static str),
    /// A joint's Θ is not usable.
    #[error("joint {joint}: {source}")]
    Theta {
        /// The joint.
        joint: String,
        /// Which component, and its value.
        #[source]
        source: ThetaError,
    },
    /// An exploration state for a joint without Θ.
    #[error("exploration for joint {joint}, which has no Θ")]
    ExplorationWithoutTheta {
        /// The joint.
        joint: String,
    },
    /// A joint's exploration state is not valid.
    #[error("joint {joint}: {source}")]
    Exploration {
        /// The joint.
        joint: String,
        /// Why.
        #[source]
        source: ExplorationError,
    },
}

impl ParamsFile {
    /// Parses and validates (header first, then every field, then every Θ finite).
    pub fn parse(text: &str) -> Result<Self, ThetaFileError> {
        let syntax = |e: ron::error::SpannedError| RonError::new(text, e);
        let h: Header = ron::Options::default()
            .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
            .from_str(text)
            .map_err(syntax)?;
        match h.kind.as_deref() {
            Some(KIND) => {}
            Some(k) => {
                return Err(ArtifactError::WrongKind {
                    found: k.to_string(),
                    expected: KIND,
                    note: " (a Θ file)",
                }
                .into())
            }
            None => return Err(ThetaFileError::MissingHeader("kind")),
        }
        match h.format_version {
            Some(FORMAT_VERSION) => {}
            Some(v) => return Err(ArtifactError::version(v, FORMAT_VERSION).into()),
            None => return Err(ThetaFileError::MissingHeader("format_version")),
        }
        let f: ParamsFile = ron::from_str(text).map_err(syntax)?;
        for (joint, th) in &f.joints {
            th.validate().map_err(|source| ThetaFileError::Theta {
                joint: joint.clone(),
                source,
            })?;
        }
        for (joint, e) in &f.exploration {
            if !f.joints.contains_key(joint) {
                return Err(ThetaFileError::ExplorationWithoutTheta {
                    joint: joint.clone(),
                });
            }
            e.validate().map_err(|source| ThetaFileError::Exploration {
                joint: joint.clone(),
                source,
            })?;
        }
        Ok(f)
    }

    /// The same file with [`ParamsFile::products`] computed from its Θ.
    pub fn with_products(mut self) -> Self {
        self.products = self
            .joints
            .iter()
            .map(|(j, t)| {
                (
                    j.clone(),
                    [t.c_k * t.k_p, t.c_k * t.k_d, t.c_d * t.k_p, t.c_d * t.k_d],
                )
            })
            .collect();
        self
    }

    /// The RON text.
    pub fn to_ron(&self) -> String {
        let cfg = ron::ser::PrettyConfig::new()
            .struct_names(false)
            .indentor("  ");
        let body = ron::ser::to_string_pretty(self, cfg).expect("params always serialise");
        format!(
            "// ccp ccp_params artifact (Θ per joint); format: schemas/ccp_params.ron\n{body}\n"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> ParamsFile {
        let mut joints = BTreeMap::new();
        joints.insert(
            "knee".to_string(),
            Theta {
                c_k: 2.0,
                c_d: 0.5,
                k_p: 40.0,
                k_d: 1.0,
            },
        );
        ParamsFile {
            format_version: 1,
            kind: KIND.into(),
            joints,
            note: "hand-set".into(),
            algorithm: None,
            history: BTreeMap::new(),
            products: BTreeMap::new(),
            settings: None,
            sources: Vec::new(),
            exploration: BTreeMap::new(),
        }
    }

    #[test]
    fn round_trips() {
        assert_eq!(ParamsFile::parse(&sample().to_ron()).unwrap(), sample());
        let learned = ParamsFile {
            settings: Some(crate::learn::schedule::LearnParams::default()),
            sources: vec!["s.mcap (sha256 00)".into()],
            ..sample()
        }
        .with_products();
        assert_eq!(learned.products["knee"], [80.0, 2.0, 20.0, 0.5]);
        assert_eq!(ParamsFile::parse(&learned.to_ron()).unwrap(), learned);
    }

    /// ron 0.12 writes very small and very large floats in exponent notation
    /// (`3.8758891677494764e-5`, where 0.8 wrote `0.000038758891677494764`): read back the same,
    /// bit for bit.
    #[test]
    fn tiny_and_large_values_round_trip_bit_for_bit() {
        let mut f = sample();
        let t = f.joints.get_mut("knee").unwrap();
        (t.c_k, t.c_d, t.k_p, t.k_d) = (
            3.8758891677494764e-5,
            5e-324,
            123456.789,
            1.8720996933642177e-6,
        );
        let f = f.with_products();
        let text = f.to_ron();
        assert!(text.contains("3.8758891677494764e-5"), "{text}");
        let back = ParamsFile::parse(&text).unwrap();
        let bits = |p: &ParamsFile| {
            let t = &p.joints["knee"];
            let mut v: Vec<u64> = [t.c_k, t.c_d, t.k_p, t.k_d].map(f64::to_bits).to_vec();
            v.extend(p.products["knee"].map(f64::to_bits));
            v
        };
        assert_eq!(bits(&back), bits(&f));
    }

    #[test]
    fn refuses_other_kinds_versions_and_non_finite_values() {
        let t = sample().to_ron();
        assert!(
            ParamsFile::parse(&t.replace("\"ccp_params\"", "\"dmp_model\""))
                .unwrap_err()
                .to_string()
                .contains("`dmp_model` artifact")
        );
        assert!(
            ParamsFile::parse(&t.replace("format_version: 1", "format_version: 9"))
                .unwrap_err()
                .to_string()
                .contains("format_version 9")
        );
        assert!(ParamsFile::parse(&t.replace("40.0", "inf"))
            .unwrap_err()
            .to_string()
            .contains("joint knee: Θ.k_p must be finite"));
        assert!(ParamsFile::parse(&t.replace("c_d:", "c_x: 1.0, c_d:"))
            .unwrap_err()
            .to_string()
            .contains("c_x"));
    }

    #[test]
    fn errors_name_the_joint_and_the_component() {
        let mut f = sample();
        f.joints.get_mut("knee").unwrap().k_p = 2e7;
        let text = f.to_ron();
        let e = ParamsFile::parse(&text).unwrap_err();
        assert!(
            matches!(&e, ThetaFileError::Theta { joint, source: ThetaError::BeyondUsable { component: "k_p", .. } } if joint == "knee"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "joint knee: Θ.k_p = 2e7 is beyond any usable gain (expected |Θ.k_p| ≤ 1e6)"
        );
        let e = ParamsFile::parse("(format_version: 1)").unwrap_err();
        assert!(matches!(e, ThetaFileError::MissingHeader("kind")), "{e:?}");
        assert_eq!(e.to_string(), ModelError::MissingHeader("kind").to_string());
    }
}
