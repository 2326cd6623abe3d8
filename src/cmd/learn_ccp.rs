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
use ccp::learn::offline::{self, GivenTheta, LoggedRollout};
use ccp::learn::pi2::{Algorithm, N_THETA};
use ccp::learn::schedule::LearnParams;
use ccp::model::sha256_hex;
use ccp::platform::Platform;
use ccp::runtime::plan;
use ccp::session::{self, rollouts};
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
    #[arg(long, default_value = "update", value_parser = super::ChoiceParser::<Mode>::new())]
    pub mode: Mode,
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

/// What `learn-ccp` does with the sessions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// One update from the last logged batch of roll-outs.
    Update,
    /// A whole learning run in simulation over the recorded pilot motion.
    Replay,
}

impl ccp::config::Choice for Mode {
    const ALL: &'static [Self] = &[Mode::Update, Mode::Replay];
    fn name(self) -> &'static str {
        match self {
            Mode::Update => "update",
            Mode::Replay => "replay",
        }
    }
    fn parse(s: &str) -> Result<Self, ccp::invalid::InvalidValue> {
        Self::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| ccp::invalid::InvalidValue::UnknownName {
                what: "mode",
                value: s.into(),
                expected: "update or replay",
            })
    }
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    if args.mode == Mode::Replay {
        return replay(args);
    }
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
    let output = output(args)?;
    let mut params: Option<LearnParams> = None;
    let mut noisy: BTreeMap<String, Vec<LoggedRollout>> = BTreeMap::new();
    let mut sources = Vec::new();
    for path in &args.sessions {
        let input = read_input(path)?;
        let logged = rollouts::read(&input.bytes).with_context(|| input.name.clone())?;
        if let Some(t) = &logged.truncation {
            eprintln!("warning: {t}; the roll-outs before the cut are used, the rest is dropped");
        }
        if let Some((read, e)) = &logged.damaged {
            eprintln!(
                "warning: the session is damaged after {read} complete records ({e}); \
                 the roll-outs before it are used, the rest is dropped"
            );
        }
        params.get_or_insert(logged.learning);
        for (j, v) in logged.joints {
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
            Some((input.name, file))
        }
        None => None,
    };
    let given = given.as_ref().map(|(name, file)| GivenTheta { name, file });
    if let Some(g) = given {
        offline::check_joints(g, noisy.keys())?;
    }
    let mut joints = BTreeMap::new();
    let mut exploration = BTreeMap::new();
    for (joint, logged) in &noisy {
        let u = offline::update_joint(joint, logged, given, &p)?;
        exploration.insert(joint.clone(), u.exploration);
        joints.insert(
            joint.clone(),
            ccp::control::primitive::Theta::from_array(u.next),
        );
        eprintln!(
            "{joint}: Θ {:?} → {:?} from {} roll-outs",
            u.from, u.next, u.rollouts
        );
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
            let params = plan::ParamsInput {
                name: &input.name,
                file: &file,
            };
            plan::thetas(params, plan)?
                .iter()
                .map(|t| t.to_array())
                .collect()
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
            let (low_level, safety) = plan::joint_params(&config, j);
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
