//! `ccp learn-ccp`: learning Θ offline from logged MCAP sessions.
//!
//! `--mode update` (the only mode so far) performs one PI² update from the last K noisy
//! roll-outs of each joint logged on `/ccp/rollout` (by `ccp run --learn`), with the learning
//! settings recorded in the session's configuration — the on-disk step of a robot-in-the-loop
//! optimisation. Because the roll-outs are logged exactly (ε, r per step, Θ), the update equals
//! the one the online learner computed from the same roll-outs, to the bit.

use super::io::{read_input, Output};
use crate::config::RunConfig;
use crate::learn::pi2::{Algorithm, Rollout, N_THETA};
use crate::learn::schedule::{apply_update, LearnParams};
use crate::model::sha256_hex;
use crate::session::{self, Decoded, Summary};
use crate::theta::ParamsFile;
use anyhow::{anyhow, bail, Context, Result};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `ccp learn-ccp`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Sessions recorded by `ccp run --learn` (`-` for standard input, once).
    #[arg(required = true)]
    pub sessions: Vec<PathBuf>,
    /// `update`: one update from the last logged batch of roll-outs.
    #[arg(long, default_value = "update")]
    pub mode: String,
    /// The Θ the roll-outs explored around (`kind: "ccp_params"`), checked against the sessions:
    /// the same joints and the same Θ.
    #[arg(long, value_name = "THETA.ron")]
    pub params: Option<PathBuf>,
    /// Update rule [default: the one the session was recorded with].
    #[arg(long, value_name = "pi2|pibb")]
    pub algorithm: Option<String>,
    /// The learned Θ (`kind: "ccp_params"`); `-` or absent: standard output.
    #[arg(short = 'o', long, value_name = "THETA.ron")]
    pub output: Option<PathBuf>,
}

/// One logged roll-out.
struct Logged {
    theta: [f64; N_THETA],
    rollout: Rollout,
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    if args.mode != "update" {
        bail!(
            "--mode: unknown mode `{}` (expected update; replay is not implemented yet)",
            args.mode
        );
    }
    let inputs: Vec<&std::path::Path> = args
        .sessions
        .iter()
        .chain(&args.params)
        .map(PathBuf::as_path)
        .collect();
    let output = Output::create(args.output.as_deref(), &inputs)?;
    let mut params: Option<LearnParams> = None;
    let mut noisy: BTreeMap<String, Vec<Logged>> = BTreeMap::new();
    let mut sources = Vec::new();
    for path in &args.sessions {
        let input = read_input(path)?;
        let (p, per_joint) = read_session(&input.bytes).with_context(|| input.name.clone())?;
        params.get_or_insert(p);
        for (j, v) in per_joint {
            noisy.entry(j).or_default().extend(v);
        }
        sources.push(format!(
            "{} (sha256 {})",
            input.name,
            sha256_hex(&input.bytes)
        ));
    }
    let mut p = params.ok_or_else(|| anyhow!("no session given"))?;
    if let Some(a) = &args.algorithm {
        p.algorithm = match a.as_str() {
            "pi2" => Algorithm::Pi2,
            "pibb" => Algorithm::PiBB,
            other => bail!("--algorithm: unknown update rule `{other}` (expected pi2, pibb)"),
        };
    }
    if noisy.is_empty() {
        bail!("the sessions hold no noisy roll-outs on /ccp/rollout: record them with `ccp run --learn`");
    }
    let given = match &args.params {
        Some(path) => {
            let input = read_input(path)?;
            let text = std::str::from_utf8(&input.bytes)
                .map_err(|_| anyhow!("{}: not UTF-8 text", input.name))?;
            let file = ParamsFile::parse(text).map_err(|e| anyhow!("{}: {e}", input.name))?;
            let (have, want): (Vec<&String>, Vec<&String>) =
                (file.joints.keys().collect(), noisy.keys().collect());
            if have != want {
                bail!(
                    "{}: Θ for joints {have:?}, but the sessions explored joints {want:?}",
                    input.name
                );
            }
            Some((input.name, file))
        }
        None => None,
    };
    let mut joints = BTreeMap::new();
    for (joint, logged) in &noisy {
        let k = p.update.rollouts;
        if logged.len() < k {
            bail!(
                "joint {joint}: an update needs K = {k} noisy roll-outs, the sessions log {}",
                logged.len()
            );
        }
        let batch = &logged[logged.len() - k..];
        let theta = batch[0].theta;
        if batch.iter().any(|l| l.theta != theta) {
            bail!("joint {joint}: the last {k} noisy roll-outs explored around different Θ; record a complete batch");
        }
        if let Some((name, file)) = &given {
            let t = file.joints[joint];
            let want = [t.c_k, t.c_d, t.k_p, t.k_d];
            if want != theta {
                bail!("{name}: joint {joint}: Θ {want:?}, but the last roll-outs explored around {theta:?}");
            }
        }
        let rollouts: Vec<Rollout> = batch.iter().map(|l| l.rollout.clone()).collect();
        let next =
            apply_update(&theta, &rollouts, &p).map_err(|e| anyhow!("joint {joint}: {e}"))?;
        joints.insert(
            joint.clone(),
            crate::control::primitive::Theta {
                c_k: next[0],
                c_d: next[1],
                k_p: next[2],
                k_d: next[3],
            },
        );
        eprintln!("{joint}: Θ {theta:?} → {next:?} from {k} roll-outs");
    }
    let alg = match p.algorithm {
        Algorithm::Pi2 => "pi2",
        Algorithm::PiBB => "pibb",
    };
    let file = ParamsFile {
        format_version: crate::theta::FORMAT_VERSION,
        kind: crate::theta::KIND.into(),
        joints,
        note: format!(
            "ccp learn-ccp --mode update ({alg}) from {}",
            sources.join(", ")
        ),
        algorithm: Some(alg.into()),
        history: BTreeMap::new(),
    };
    output.commit(file.to_ron().as_bytes())
}

/// The learning settings a session ran with, and its noisy roll-outs per joint, in order.
fn read_session(bytes: &[u8]) -> Result<(LearnParams, BTreeMap<String, Vec<Logged>>)> {
    // A session cut short (power lost, disk full) still holds its complete records.
    let (summary, truncation) = Summary::from_readable_bytes(bytes)?;
    if let Some(t) = &truncation {
        eprintln!("warning: {t}; the roll-outs before the cut are used, the rest is dropped");
    }
    let config = summary
        .metadata
        .get(session::METADATA_NAME)
        .and_then(|m| m.get("config_ron"))
        .ok_or_else(|| anyhow!("no run configuration in the session's metadata"))?;
    let config = RunConfig::parse(config).map_err(|e| anyhow!("its configuration: {e}"))?;
    let mut out: BTreeMap<String, Vec<Logged>> = BTreeMap::new();
    for (read, item) in session::records(bytes).enumerate() {
        let item = match item {
            Ok(item) => item,
            Err(e) => {
                if truncation.is_none() {
                    eprintln!(
                        "warning: the session is damaged after {read} complete records ({e}); \
                         the roll-outs before it are used, the rest is dropped"
                    );
                }
                break;
            }
        };
        let Decoded::Json { topic, value, .. } = item else {
            continue;
        };
        if topic != session::schema::CCP_ROLLOUT_TOPIC || value["kind"] != "noisy" {
            continue;
        }
        let joint = value["joint"].as_str().unwrap_or("?").to_string();
        let theta: [f64; N_THETA] =
            serde_json::from_value(value["theta"].clone()).context("a roll-out's theta")?;
        let eps: Vec<[f64; N_THETA]> =
            serde_json::from_value(value["eps"].clone()).context("a roll-out's eps")?;
        let cost: Vec<f64> = serde_json::from_value(value["cost"].clone()).with_context(|| {
            format!(
                "joint {joint}: a roll-out's cost is not a list of finite numbers: {}",
                value["cost"]
            )
        })?;
        if let Some((k, c)) = cost.iter().enumerate().find(|(_, c)| !c.is_finite()) {
            bail!("joint {joint}: a roll-out's cost at step {k} is {c}, not a finite number");
        }
        if cost.len() != eps.len() {
            bail!(
                "joint {joint}: a roll-out has {} costs but {} exploration steps",
                cost.len(),
                eps.len()
            );
        }
        // The comparable-roll-out factor the online learner applied (absent: 1).
        let weight = value.get("weight").and_then(|w| w.as_f64()).unwrap_or(1.0);
        let cost = cost.iter().map(|c| c * weight).collect();
        out.entry(joint).or_default().push(Logged {
            theta,
            rollout: Rollout { eps, cost },
        });
    }
    Ok((config.learning, out))
}
