//! The noisy roll-outs a learning session logged on `/ccp/rollout`, decoded for
//! `learn-ccp --mode update`: per joint and in order, the Θ each explored around, its ε and
//! cost per step (with the comparable-roll-out weight applied, as the online learner did), and
//! the exploration as drawn. Also the learning settings the session ran with (its
//! configuration's `learning`).
//!
//! A session cut short (power lost, disk full) still gives its complete records: the
//! truncation, or the damage the records stopped at, is returned for the caller to report.

use super::{records, Decoded, ReadError, Summary, METADATA_NAME};
use crate::config::RunConfig;
pub use crate::learn::offline::LoggedRollout;
use crate::learn::pi2::{Rollout, N_THETA};
use crate::learn::schedule::LearnParams;
use std::collections::BTreeMap;

/// A session's learning settings and noisy roll-outs.
#[derive(Debug)]
pub struct LoggedRollouts {
    /// The configuration's `learning`.
    pub learning: LearnParams,
    /// Per joint, in order.
    pub joints: BTreeMap<String, Vec<LoggedRollout>>,
    /// The file was cut short here (the roll-outs before the cut are returned).
    pub truncation: Option<ReadError>,
    /// The records stopped decoding after this many, for this reason (the roll-outs before
    /// it are returned).
    pub damaged: Option<(usize, ReadError)>,
}

/// Why a session's roll-outs cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RolloutsError {
    /// The file is not a readable session.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// No `config_ron` in the `ccp` metadata.
    #[error("no run configuration in the session's metadata")]
    NoConfiguration,
    /// The recorded configuration does not parse.
    #[error("its configuration")]
    Configuration(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// A field of a roll-out is not what the schema says.
    #[error("a roll-out's {field}")]
    Field {
        /// `theta`, `eps` or `draws`.
        field: &'static str,
        /// The decoding error.
        #[source]
        source: serde_json::Error,
    },
    /// A roll-out's cost is not a list of numbers.
    #[error("joint {joint}: a roll-out's cost is not a list of finite numbers: {value}")]
    CostNotNumbers {
        /// The joint.
        joint: String,
        /// The value found.
        value: String,
        /// The decoding error.
        #[source]
        source: serde_json::Error,
    },
    /// A roll-out's cost at a step is not finite.
    #[error("joint {joint}: a roll-out's cost at step {step} is {cost}, not a finite number")]
    CostNotFinite {
        /// The joint.
        joint: String,
        /// The step.
        step: usize,
        /// The cost.
        cost: f64,
    },
    /// A roll-out's lists differ in length.
    #[error("joint {joint}: a roll-out has {got} {what} but {steps} exploration steps")]
    Length {
        /// The joint.
        joint: String,
        /// `costs` or `draws`.
        what: &'static str,
        /// Their number.
        got: usize,
        /// The number of ε.
        steps: usize,
    },
}

/// The learning settings of the session `bytes` and its noisy roll-outs per joint.
pub fn read(bytes: &[u8]) -> Result<LoggedRollouts, RolloutsError> {
    let (summary, truncation) = Summary::from_readable_bytes(bytes)?;
    let config = summary
        .metadata
        .get(METADATA_NAME)
        .and_then(|m| m.get("config_ron"))
        .ok_or(RolloutsError::NoConfiguration)?;
    let config = RunConfig::parse(config).map_err(|e| RolloutsError::Configuration(e.into()))?;
    let mut joints: BTreeMap<String, Vec<LoggedRollout>> = BTreeMap::new();
    let mut damaged = None;
    for (read, item) in records(bytes).enumerate() {
        let item = match item {
            Ok(item) => item,
            Err(e) => {
                if truncation.is_none() {
                    damaged = Some((read, e));
                }
                break;
            }
        };
        let Decoded::Json { topic, value, .. } = item else {
            continue;
        };
        if topic != super::schema::CCP_ROLLOUT_TOPIC || value["kind"] != "noisy" {
            continue;
        }
        let joint = value["joint"].as_str().unwrap_or("?").to_string();
        let field = |field: &'static str| move |source| RolloutsError::Field { field, source };
        let theta: [f64; N_THETA] =
            serde_json::from_value(value["theta"].clone()).map_err(field("theta"))?;
        let eps: Vec<[f64; N_THETA]> =
            serde_json::from_value(value["eps"].clone()).map_err(field("eps"))?;
        let cost: Vec<f64> = serde_json::from_value(value["cost"].clone()).map_err(|source| {
            RolloutsError::CostNotNumbers {
                joint: joint.clone(),
                value: value["cost"].to_string(),
                source,
            }
        })?;
        if let Some((step, &cost)) = cost.iter().enumerate().find(|(_, c)| !c.is_finite()) {
            return Err(RolloutsError::CostNotFinite { joint, step, cost });
        }
        let length = |what, got| RolloutsError::Length {
            joint: joint.clone(),
            what,
            got,
            steps: eps.len(),
        };
        if cost.len() != eps.len() {
            return Err(length("costs", cost.len()));
        }
        let draws: Vec<[f64; N_THETA]> = match value.get("draws") {
            Some(d) => serde_json::from_value(d.clone()).map_err(field("draws"))?,
            None => eps.clone(),
        };
        if draws.len() != eps.len() {
            return Err(length("draws", draws.len()));
        }
        // The comparable-roll-out factor the online learner applied (absent: 1).
        let weight = value.get("weight").and_then(|w| w.as_f64()).unwrap_or(1.0);
        let cost = cost.iter().map(|c| c * weight).collect();
        joints.entry(joint).or_default().push(LoggedRollout {
            theta,
            rollout: Rollout { eps, cost },
            draws,
        });
    }
    Ok(LoggedRollouts {
        learning: config.learning,
        joints,
        truncation,
        damaged,
    })
}
