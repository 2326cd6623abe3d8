//! `ccp learn-ccp`: learning Θ offline from logged MCAP sessions.
//!
//! - `--mode update` performs one PI² update from the last K noisy roll-outs of each joint
//!   logged on `/ccp/rollout` (by `ccp run --learn` or `--explore`), with the learning settings
//!   recorded in the session's configuration — the on-disk step of a robot-in-the-loop
//!   optimisation. Because the roll-outs are logged exactly (ε, r per step, Θ), the update
//!   equals the one the online learner computed from the same roll-outs, to the bit.
//! - `--mode replay` runs a whole learning run in simulation over the pilot motion the
//!   sessions measured ([`ccp::learn::replay`]): every roll-out walks the same recorded
//!   stretch, so the costs compare Θ and not the pilot's cycles; the knee platform's sessions
//!   and the exoskeleton's (all four joints learn together).

use super::io::{read_artifact, read_input, Output};
use anyhow::{anyhow, bail, Context, Result};
use ccp::config::RunConfig;
use ccp::learn::noise::Exploration;
use ccp::learn::pi2::{Algorithm, Rollout, Workspace, N_THETA};
use ccp::learn::schedule::{apply_update, LearnParams};
use ccp::model::sha256_hex;
use ccp::platform::Platform;
use ccp::session::{self, Decoded, Summary};
use ccp::theta::ParamsFile;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `ccp learn-ccp`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Sessions recorded by `ccp run --learn` (`-` for standard input, once).
    #[arg(required = true)]
    pub sessions: Vec<PathBuf>,
    /// `update`: one update from the last logged batch of roll-outs; `replay`: a whole
    /// learning run in simulation over the pilot motion recorded in the sessions.
    #[arg(long, default_value = "update")]
    pub mode: String,
    /// `replay`: most updates [default: 20].
    #[arg(long, value_name = "N")]
    pub iterations: Option<usize>,
    /// `replay`: seed of the exploration and of the simulated sensors' noise [default: 1].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// `replay`: the N cheapest earlier roll-outs join every update (elitism) [default: 0].
    #[arg(long, value_name = "N")]
    pub elites: Option<usize>,
    /// `replay`: replay only the first N complete recorded cycles [default: all].
    #[arg(long, value_name = "N")]
    pub cycles: Option<usize>,
    /// `update`: the Θ the roll-outs explored around (`kind: "ccp_params"`), checked against
    /// the sessions: the same joints and the same Θ. `replay`: the Θ to start from [default:
    /// the session configuration's `learning_start`, else its `theta`].
    #[arg(long, value_name = "THETA.ron")]
    pub params: Option<PathBuf>,
    /// Update rule [default: the one the session was recorded with].
    #[arg(long, value_parser = super::ChoiceParser::<Algorithm>::new())]
    pub algorithm: Option<Algorithm>,
    /// The learned Θ (`kind: "ccp_params"`); `-` or absent: standard output.
    #[arg(short = 'o', long, value_name = "THETA.ron")]
    pub output: Option<PathBuf>,
}

/// One logged roll-out.
struct Logged {
    theta: [f64; N_THETA],
    rollout: Rollout,
    /// The exploration as drawn, before clamping (ε where the session has no `draws`).
    draws: Vec<[f64; N_THETA]>,
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    match args.mode.as_str() {
        "update" => {
            for (set, flag) in [
                (args.iterations.is_some(), "--iterations"),
                (args.seed.is_some(), "--seed"),
                (args.cycles.is_some(), "--cycles"),
                (args.elites.is_some(), "--elites"),
            ] {
                if set {
                    bail!("{flag} belongs to --mode replay");
                }
            }
        }
        "replay" => return replay(args),
        other => bail!("--mode: unknown mode `{other}` (expected update or replay)"),
    }
    let output = output(args)?;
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
    if let Some(a) = algorithm(args)? {
        p.algorithm = a;
    }
    if noisy.is_empty() {
        bail!("the sessions hold no noisy roll-outs on /ccp/rollout: record them with `ccp run --learn`");
    }
    let given = match &args.params {
        Some(path) => {
            let input = read_artifact(path)?;
            let text = std::str::from_utf8(&input.bytes)
                .map_err(|_| anyhow!("{}: not UTF-8 text", input.name))?;
            let file = ParamsFile::parse(text).with_context(|| input.name.clone())?;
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
    let mut exploration = BTreeMap::new();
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
            let want = t.to_array();
            if want != theta {
                bail!("{name}: joint {joint}: Θ {want:?}, but the last roll-outs explored around {theta:?}");
            }
        }
        let rollouts: Vec<Rollout> = batch.iter().map(|l| l.rollout.clone()).collect();
        let draws: Vec<_> = batch.iter().map(|l| l.draws.clone()).collect();
        let next = apply_update(&theta, &rollouts, &p).with_context(|| format!("joint {joint}"))?;
        // The exploration continues from the one the roll-outs were drawn from: the Θ file's,
        // else the configuration's σ (as the online learner's first batch).
        let mut noise = match given
            .as_ref()
            .and_then(|(n, f)| f.exploration.get(joint).map(|e| (n, e)))
        {
            Some((name, state)) => {
                Exploration::resume(&p, state).with_context(|| format!("{name}: joint {joint}"))?
            }
            None => Exploration::new(&p),
        };
        noise
            .adapt(&mut Workspace::default(), &theta, &rollouts, &draws, &p)
            .with_context(|| format!("joint {joint}"))?;
        exploration.insert(joint.clone(), noise.state());
        joints.insert(
            joint.clone(),
            ccp::control::primitive::Theta::from_array(next),
        );
        eprintln!("{joint}: Θ {theta:?} → {next:?} from {k} roll-outs");
    }
    let alg = p.algorithm.name();
    let file = ParamsFile {
        format_version: ccp::theta::FORMAT_VERSION,
        kind: ccp::theta::KIND.into(),
        joints,
        note: format!(
            "ccp learn-ccp --mode update ({alg}) from {}",
            sources.join(", ")
        ),
        algorithm: Some(alg.into()),
        history: BTreeMap::new(),
        products: BTreeMap::new(),
        settings: Some(p),
        sources,
        exploration,
    }
    .with_products();
    output.commit(file.to_ron().as_bytes())
}

/// The Θ file being written, refused if it names one of the inputs.
fn output(args: &Args) -> Result<Output> {
    let inputs: Vec<&std::path::Path> = args
        .sessions
        .iter()
        .chain(&args.params)
        .map(PathBuf::as_path)
        .collect();
    Output::create(args.output.as_deref(), &inputs)
}

/// The update rule named by `--algorithm`, if any.
fn algorithm(args: &Args) -> Result<Option<Algorithm>> {
    Ok(args.algorithm)
}

/// `--mode replay`: a whole learning run over the recorded pilot motion.
fn replay(args: &Args) -> Result<()> {
    use ccp::learn::replay::{learn, recorded_cycles, PlantModel, ReplayJoint, ReplaySetup};
    let output = output(args)?;
    let mut cycles = Vec::new();
    // The first session's configuration, joint names and primitives, and the right leg's
    // shift (half the first replayed cycle, `learn::replay`).
    let mut first: Option<(RunConfig, Vec<String>, Vec<ccp::dmp::Dmp>, f64)> = None;
    let mut sources = Vec::new();
    for path in &args.sessions {
        let input = read_input(path)?;
        let name = input.name.clone();
        let bytes = &input.bytes;
        let walk = session::walk::read(bytes).with_context(|| name.clone())?;
        if let Some(t) = &walk.truncation {
            eprintln!("warning: {name}: {t}; the cycles before the cut are used");
        }
        let platform = walk.platform;
        let hualex = platform.is_exoskeleton();
        let plan = platform.joints();
        if let Some((_, names, _, _)) = &first {
            if *names != walk.joints {
                bail!(
                    "{name}: joints {:?}, but the first session's are {names:?}; replay one plant's sessions",
                    walk.joints
                );
            }
        }
        let (config, t_s, theta, strikes) =
            (walk.config, walk.t_s, walk.theta_h, walk.left_strikes_s);
        let shift = match &first {
            Some((_, _, _, shift)) => *shift,
            None => strikes
                .windows(2)
                .next()
                .map_or(0.0, |w| 0.5 * (w[1] - w[0])),
        };
        let series: Vec<(&[f64], f64)> = theta
            .iter()
            .zip(plan)
            .map(|(v, j)| {
                let right = hualex && j.foot == ccp::can::protocol::Foot::Right;
                (v.as_slice(), if right { shift } else { 0.0 })
            })
            .collect();
        let got = recorded_cycles(
            &t_s,
            &series,
            &strikes,
            config.sensors.inclinometer_lag_s,
            51,
        );
        eprintln!(
            "{name}: {} complete cycles recorded between {} heel strikes",
            got.len(),
            strikes.len()
        );
        cycles.extend(got);
        if first.is_none() {
            let models =
                session::walk::primitives(bytes, platform).with_context(|| name.clone())?;
            first = Some((config, walk.joints.clone(), models, shift));
        }
        sources.push(format!("{name} (sha256 {})", sha256_hex(bytes)));
    }
    let (config, names, models, _) = first.ok_or_else(|| anyhow!("no session given"))?;
    let platform = Platform::of_joint_names(&names).unwrap_or_default();
    let hualex = platform.is_exoskeleton();
    let plan = platform.joints();
    if let Some(n) = args.cycles {
        cycles.truncate(n);
    }
    let mut p = config.learning;
    if let Some(a) = algorithm(args)? {
        p.algorithm = a;
    }
    let start: Vec<[f64; N_THETA]> = match &args.params {
        Some(path) => {
            let input = read_artifact(path)?;
            let file = ParamsFile::parse(input.text()?).with_context(|| input.name.clone())?;
            plan.iter()
                .map(|j| {
                    let t = file
                        .joints
                        .get(j.name)
                        .or_else(|| file.joints.get(j.kind_name()))
                        .ok_or_else(|| {
                            anyhow!(
                                "{}: no Θ for joint `{}` (it has {:?})",
                                input.name,
                                j.name,
                                file.joints.keys().collect::<Vec<_>>()
                            )
                        })?;
                    Ok(t.to_array())
                })
                .collect::<Result<_>>()?
        }
        None => {
            vec![config.learning_start_theta().to_array(); plan.len()]
        }
    };
    let n_cycles = cycles.len();
    let protocol =
        ccp::sim::pilot::Protocol::recorded("replay", cycles).context("the recorded walk")?;
    let plant = if hualex {
        let body = super::pilot::resolve(&config.pilot)
            .context("the session's pilot")?
            .0
            .body;
        PlantModel::Hualex {
            params: config.hualex,
            body,
        }
    } else {
        PlantModel::Knee(config.knee)
    };
    let joints = plan
        .iter()
        .zip(models)
        .map(|(j, model)| {
            let (low_level, safety) = if j.hip {
                (config.hip_low_level, config.hip_safety)
            } else {
                (config.low_level, config.safety)
            };
            ReplayJoint {
                name: j.name.into(),
                model,
                low_level,
                safety,
                foot: j.foot,
            }
        })
        .collect();
    let world = ReplaySetup {
        plant,
        sensors: config.sensors,
        motion: config.motion,
        joints,
        protocol,
        dt_ns: (1e9 / config.rate_hz).round() as u64,
    };
    let iterations = args.iterations.unwrap_or(20);
    let seed = args.seed.unwrap_or(1);
    eprintln!(
        "replaying {n_cycles} cycles; iteration: R, mean / max strap torque N·m, Θ (per joint)"
    );
    let its = learn(
        &world,
        &start,
        &p,
        iterations,
        args.elites.unwrap_or(0),
        seed,
        |it| {
            for (j, (e, th)) in it.eval.iter().zip(&it.theta).enumerate() {
                let label = if hualex {
                    format!("{:>10} ", plan[j].name)
                } else {
                    String::new()
                };
                eprintln!(
                    "{:4}: {label}R {:10.1}  {:6.2} / {:6.2}{}{}  Θ {:?}",
                    it.iteration,
                    e.total,
                    e.mean_torque_nm,
                    e.max_torque_nm,
                    if e.safe_stop { " (safe stop)" } else { "" },
                    if it.converged[j] { " (converged)" } else { "" },
                    th
                )
            }
        },
    )?;
    // Evaluations compare (the same walk, the same noise): the best evaluated Θ is the result,
    // by the sum of the joints' R (the joints were evaluated together: their legs couple).
    let best = its
        .iter()
        .filter(|i| !i.safe_stop())
        .min_by(|a, b| a.total().total_cmp(&b.total()))
        .ok_or_else(|| anyhow!("every evaluation ended in the safe state; no Θ is safe"))?;
    for (j, joint) in plan.iter().enumerate() {
        eprintln!(
            "{}: best Θ = {:?} (iteration {}), R {:.1} → {:.1}",
            joint.name, best.theta[j], best.iteration, its[0].eval[j].total, best.eval[j].total
        );
    }
    let alg = p.algorithm.name();
    let mut joints = BTreeMap::new();
    let mut history = BTreeMap::new();
    for (j, joint) in plan.iter().enumerate() {
        let b = best.theta[j];
        joints.insert(
            joint.name.to_string(),
            ccp::control::primitive::Theta::from_array(b),
        );
        history.insert(
            joint.name.to_string(),
            its.iter().map(|i| i.eval[j].total).collect::<Vec<f64>>(),
        );
    }
    let file = ParamsFile {
        format_version: ccp::theta::FORMAT_VERSION,
        kind: ccp::theta::KIND.into(),
        joints,
        note: format!(
            "ccp learn-ccp --mode replay ({alg}, {} iterations, {} elites, seed {seed}, {n_cycles} cycles; the best evaluated Θ) from {}",
            its.len() - 1,
            args.elites.unwrap_or(0),
            sources.join(", ")
        ),
        algorithm: Some(alg.into()),
        history,
        products: BTreeMap::new(),
        settings: Some(p),
        sources,
        exploration: BTreeMap::new(),
    }
    .with_products();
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
    let config = RunConfig::parse(config).context("its configuration")?;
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
        let draws: Vec<[f64; N_THETA]> = match value.get("draws") {
            Some(d) => serde_json::from_value(d.clone()).context("a roll-out's draws")?,
            None => eps.clone(),
        };
        if draws.len() != eps.len() {
            bail!(
                "joint {joint}: a roll-out has {} draws but {} exploration steps",
                draws.len(),
                eps.len()
            );
        }
        // The comparable-roll-out factor the online learner applied (absent: 1).
        let weight = value.get("weight").and_then(|w| w.as_f64()).unwrap_or(1.0);
        let cost = cost.iter().map(|c| c * weight).collect();
        out.entry(joint).or_default().push(Logged {
            theta,
            rollout: Rollout { eps, cost },
            draws,
        });
    }
    Ok((config.learning, out))
}
