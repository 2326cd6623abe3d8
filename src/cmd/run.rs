//! `ccp run`: the controller over a bus, recording an MCAP session.
//!
//! Parse, validate, compute: the configuration (defaults, `--config`, then flags) is validated,
//! the model and Θ are read, the session file is opened (so an unwritable output is reported
//! before the run starts), and only then does the loop run. With `--clock sim` the loop runs as
//! fast as the machine goes and is deterministic; with `--clock wall` each tick waits for its
//! absolute deadline. Ctrl-C ends the loop early; the session is still finalised. At the end a
//! summary goes to standard error. Exit code 3 means the run ended in the safe state.

use super::io::read_input;
use super::warn;
use crate::can::protocol::Foot;
use crate::config::RunConfig;
use crate::control::primitive::{Kind, Motion, Theta};
use crate::control::runner::{Controller, JointSetup, TickReport};
use crate::control::tap::Tap;
use crate::dmp::{self, Dmp, FitOptions, Kernels, Solver};
use crate::gait::conditions::Speed;
use crate::model::ModelFile;
use crate::session::{self, Header, Record, SessionWriter, WriterOptions};
use crate::sim::bus::SimKneeBus;
use crate::sim::knee::KneePlant;
use crate::sim::pilot::{Layout, Pilot, PilotBody, Protocol};
use crate::theta::ParamsFile;
use anyhow::{anyhow, bail, Context, Result};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Arguments of `ccp run`.
#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Bus: sim or sim:knee (the simulated single-DOF knee platform).
    #[arg(long)]
    pub bus: Option<String>,
    /// Run configuration (RON, `kind: "run_config"`); flags override it.
    #[arg(long, value_name = "RUN.ron")]
    pub config: Option<PathBuf>,
    /// DMP model from `ccp fit-dmp` [default: fitted from the shipped free-walking curves].
    #[arg(long, value_name = "DMP.ron")]
    pub model: Option<PathBuf>,
    /// Θ per joint (`kind: "ccp_params"`) for the ccp controller.
    #[arg(long, value_name = "CCP.ron")]
    pub params: Option<PathBuf>,
    /// Motion hierarchy: dmp (DMP-HIL), ccp (eqs 6–8) or feedback.
    #[arg(long)]
    pub controller: Option<String>,
    /// Pilot protocol: paper-sine, irregular, learning or learning:N (N cycles).
    #[arg(long)]
    pub protocol: Option<String>,
    /// Pilot A, B or C.
    #[arg(long)]
    pub pilot: Option<String>,
    /// Gait cycles to run (at most the protocol's).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub cycles: Option<u32>,
    /// Seed of the sensor noise and the seeded protocols.
    #[arg(long)]
    pub seed: Option<u64>,
    /// sim (as fast as possible, deterministic) or wall (real time).
    #[arg(long)]
    pub clock: Option<String>,
    /// Control rate, Hz.
    #[arg(long, value_name = "HZ", value_parser = super::positive_f64, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// Also record every CAN frame on /can/frames.
    #[arg(long)]
    pub log_can: bool,
    /// Print the full configuration (defaults, --config and flags merged) as commented RON and exit.
    #[arg(long)]
    pub print_config: bool,
    /// The session (MCAP); `-` streams it to standard output.
    #[arg(short = 'o', long, value_name = "SESSION.mcap")]
    pub output: Option<PathBuf>,
}

/// A run that ended in the safe state (exit code 3).
#[derive(Debug)]
pub struct SafeStateExit(pub String);

impl std::fmt::Display for SafeStateExit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "the run ended in the safe state: {}", self.0)
    }
}

impl std::error::Error for SafeStateExit {}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    let config = configuration(args)?;
    if args.print_config {
        print!("{}", config.to_commented_ron());
        return Ok(());
    }
    let output = args.output.as_deref().ok_or_else(|| {
        anyhow!("no session file: give -o SESSION.mcap (or -o - for standard output)")
    })?;
    let body = PilotBody::parse(&config.pilot).map_err(|e| anyhow!("--pilot: {e}"))?;
    let mut protocol = Protocol::parse(&config.protocol, config.seed, body.leg_length_m())
        .map_err(|e| anyhow!("--protocol: {e}"))?;
    if let Some(n) = config.cycles {
        if n > protocol.cycles.len() {
            bail!(
                "--cycles {n}: protocol `{}` has only {} cycles",
                protocol.name,
                protocol.cycles.len()
            );
        }
        protocol.cycles.truncate(n);
    }
    let pilot = Pilot::new(protocol, Layout::Knee).map_err(|e| anyhow!("--protocol: {e}"))?;
    let (model, model_ron) = knee_model(args, &body)?;
    let (kind, params_ron) = motion_kind(args, &config)?;
    let mut header = Header::new(&["knee"], config.to_commented_ron());
    header.pilot_truth = true;
    header.can_frames = args.log_can;
    for (k, v) in [
        ("bus", config.bus.clone()),
        ("controller", config.controller.clone()),
        ("protocol", pilot.protocol().name.clone()),
        ("pilot", config.pilot.clone()),
        ("seed", config.seed.to_string()),
    ] {
        header.metadata.insert(k.into(), v);
    }
    header.attachments.push(session::Attachment {
        name: "model.ron".into(),
        media_type: session::RON_MEDIA_TYPE.into(),
        data: model_ron.into_bytes(),
    });
    if let Some(p) = params_ron {
        header.attachments.push(session::Attachment {
            name: "params.ron".into(),
            media_type: session::RON_MEDIA_TYPE.into(),
            data: p.into_bytes(),
        });
    }
    let options = if config.clock == "wall" {
        WriterOptions::realtime()
    } else {
        WriterOptions::default()
    };
    let (writer, sink) = SessionWriter::create(&header, session::Output::from_arg(output), options)
        .with_context(|| format!("{}: cannot write the session", output.display()))?;
    let dt_ns = (1e9 / config.rate_hz).round() as u64;
    let mut motion_params = config.motion;
    motion_params.dt_s = dt_ns as f64 * 1e-9;
    let motion = Motion::new(kind, model, motion_params)?;
    let plant = KneePlant::new(config.knee, pilot.sample(0.0).angle[0]);
    let duration_ns = (pilot.duration_s() * 1e9).round() as u64;
    let bus = Tap::new(
        SimKneeBus::new(plant, pilot, &config.sensors, dt_ns, config.seed),
        args.log_can,
    );
    let setup = JointSetup {
        name: "knee".into(),
        motion,
        low_level: config.low_level,
        safety: config.safety,
        foot: Foot::Left,
    };
    let controller = Controller::new(bus, vec![setup]).map_err(|e| anyhow!(e))?;
    let mut run = Loop {
        controller,
        sink,
        summary: Summary::new(),
        wall: config.clock == "wall",
    };
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop))
        .context("installing the Ctrl-C handler")?;
    let ticks = duration_ns / dt_ns;
    let progress = progress_bar(ticks);
    let interrupted = run.run(ticks, dt_ns, &stop, &progress);
    progress.finish_and_clear();
    let dropped_tap = run.controller.bus().dropped();
    let mut extra = std::collections::BTreeMap::new();
    extra.insert("ticks".into(), run.summary.ticks.to_string());
    extra.insert("interrupted".into(), interrupted.to_string());
    let stats = writer
        .finish_with(extra)
        .with_context(|| format!("{}: finishing the session", output.display()))?;
    run.summary.print(
        &run.controller,
        stats.dropped.total() + dropped_tap,
        interrupted,
    );
    if let Some((t, reason)) = run.controller.safe_reason() {
        return Err(SafeStateExit(format!("{reason} at t = {:.3} s", t as f64 * 1e-9)).into());
    }
    Ok(())
}

fn configuration(args: &Args) -> Result<RunConfig> {
    let mut c = match &args.config {
        Some(p) => {
            let input = read_input(p)?;
            RunConfig::parse(input.text()?).map_err(|e| anyhow!("{}:{e}", input.name))?
        }
        None => RunConfig::default(),
    };
    let set = |dst: &mut String, v: &Option<String>| {
        if let Some(v) = v {
            dst.clone_from(v);
        }
    };
    set(&mut c.bus, &args.bus);
    set(&mut c.controller, &args.controller);
    set(&mut c.protocol, &args.protocol);
    set(&mut c.pilot, &args.pilot);
    set(&mut c.clock, &args.clock);
    if let Some(n) = args.cycles {
        c.cycles = Some(n as usize);
    }
    if let Some(s) = args.seed {
        c.seed = s;
    }
    if let Some(r) = args.rate {
        c.rate_hz = r;
    }
    c.motion.dt_s = 1.0 / c.rate_hz;
    c.validate().map_err(|e| match &args.config {
        Some(p) => anyhow!("{}: {e}", p.display()),
        None => anyhow!("{e}"),
    })?;
    Ok(c)
}

/// The knee's primitive: from `--model` (joint `knee_flexion` or `knee`), or fitted from the
/// shipped free-walking knee curve with the pilot's free-walking period. Returns it with the
/// model's RON text (attached to the session).
fn knee_model(args: &Args, body: &PilotBody) -> Result<(Dmp, String)> {
    let Some(path) = &args.model else {
        return default_model(body);
    };
    let input = read_input(path)?;
    let text = input.text()?.to_string();
    let m = ModelFile::parse(&text).map_err(|e| anyhow!("{}: {e}", input.name))?;
    let prims = m.primitives().map_err(|e| anyhow!("{}: {e}", input.name))?;
    let names: Vec<&str> = prims.iter().map(|(n, _)| n.as_str()).collect();
    let found = prims
        .iter()
        .find(|(n, _)| n == "knee_flexion" || n == "knee")
        .map(|(_, d)| d.clone());
    let d = found.ok_or_else(|| {
        anyhow!(
            "{}: the knee platform needs a joint `knee_flexion` (or `knee`); the model has: {}",
            input.name,
            names.join(", ")
        )
    })?;
    Ok((d, text))
}

fn default_model(body: &PilotBody) -> Result<(Dmp, String)> {
    let speed = Speed::Free;
    let file = crate::gait::shipped::file_name(speed);
    let csv = crate::gait::shipped::csv(speed);
    let data = crate::gait::parse_csv(
        csv.as_bytes(),
        &file,
        &["knee_flexion_mean_deg".to_string()],
    )?;
    let period = speed.stride_period_s(body.leg_length_m());
    let demo = crate::gait::cycles::demonstration(&data, Some(period)).map_err(|e| anyhow!(e))?;
    let sigma = dmp::kernels::paper_sigma(25);
    let opts = FitOptions {
        params: Default::default(),
        kernels: Kernels::evenly_in_time(25, 2.0, sigma)?,
        solver: Solver::Ls,
    };
    let y = &demo.joints[0].y_rad;
    let d = dmp::fit(&opts, &demo.times_s, y)?;
    let q = dmp::fit::reproduction(&d, &demo.times_s, y)?;
    let report = crate::model::FitReport {
        samples: demo.times_s.len(),
        nmse: q.nmse,
        max_error_deg: q.max_error_rad.to_degrees(),
        rmse_deg: q.rmse_rad.to_degrees(),
        spread_mean_deg: 0.0,
        spread_max_deg: 0.0,
    };
    let file_model = ModelFile {
        format_version: crate::model::FORMAT_VERSION,
        kind: crate::model::KIND.into(),
        toolkit_version: crate::VERSION.into(),
        period_s: period,
        source: crate::model::Source {
            file: file.clone(),
            sha256: crate::model::sha256_hex(csv.as_bytes()),
            shape: "percent_cycle".into(),
            period_from: format!(
                "ccp run default: --speed free --leg-length {:.4} (pilot {})",
                body.leg_length_m(),
                body.name
            ),
            cycles: 1,
            period_sd_s: 0.0,
            dropped_samples: 0,
        },
        joints: vec![crate::model::JointModel::from_dmp(
            "knee_flexion",
            "knee_flexion_mean_deg",
            &d,
            "ls",
            sigma,
            report,
        )],
    };
    Ok((d, file_model.to_ron()))
}

fn motion_kind(args: &Args, c: &RunConfig) -> Result<(Kind, Option<String>)> {
    match c.controller.as_str() {
        "dmp" => Ok((Kind::Dmp, None)),
        "feedback" => Ok((Kind::Feedback, None)),
        _ => {
            let Some(path) = &args.params else {
                return Ok((Kind::Ccp(c.theta), None));
            };
            let input = read_input(path)?;
            let text = input.text()?.to_string();
            let p = ParamsFile::parse(&text).map_err(|e| anyhow!("{}: {e}", input.name))?;
            let th: Theta = *p.joints.get("knee").ok_or_else(|| {
                let names: Vec<&str> = p.joints.keys().map(String::as_str).collect();
                anyhow!(
                    "{}: no Θ for joint `knee` (the file has: {})",
                    input.name,
                    names.join(", ")
                )
            })?;
            Ok((Kind::Ccp(th), Some(text)))
        }
    }
}

fn progress_bar(ticks: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(ticks)
    } else {
        indicatif::ProgressBar::hidden()
    }
}

struct Loop {
    controller: Controller<Tap<SimKneeBus>>,
    sink: session::SessionSink,
    summary: Summary,
    wall: bool,
}

impl Loop {
    /// Runs `ticks` ticks; returns whether Ctrl-C cut it short.
    fn run(
        &mut self,
        ticks: u64,
        dt_ns: u64,
        stop: &AtomicBool,
        progress: &indicatif::ProgressBar,
    ) -> bool {
        let start = std::time::Instant::now();
        for k in 0..=ticks {
            if stop.load(Ordering::Relaxed) {
                return true;
            }
            let t_ns = k * dt_ns;
            if self.wall {
                let deadline = start + std::time::Duration::from_nanos(t_ns);
                if let Some(wait) = deadline.checked_duration_since(std::time::Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            let report = self.controller.tick(t_ns);
            self.log(&report);
            if k % 1024 == 0 {
                progress.set_position(k);
            }
        }
        false
    }

    fn push(&mut self, r: Record) {
        if self.wall {
            self.sink.push(r);
        } else {
            // Simulated time: waiting keeps the output independent of thread timing.
            self.sink.push_or_wait(r);
        }
    }

    fn log(&mut self, r: &TickReport) {
        let truth = *self.controller.bus().inner().truth();
        for i in 0..r.n {
            self.push(Record::JointState(
                r.joint_state(i, Some(truth.strap_torque_nm[i])),
            ));
        }
        for (foot, hit) in r.heel_strikes.iter().enumerate() {
            if *hit {
                let f = if foot == 0 {
                    session::Foot::Left
                } else {
                    session::Foot::Right
                };
                self.push(Record::GaitEvent(session::GaitEvent {
                    t_ns: r.t_ns,
                    foot: f,
                    kind: session::GaitEventKind::HeelStrike,
                    cycle: r.joints[0].cycle,
                }));
            }
        }
        let mut pt = session::PilotTruth::new(r.t_ns);
        for i in 0..r.n {
            pt.push(i as u8, truth.pilot.angle[i], truth.pilot.velocity[i]);
        }
        self.push(Record::PilotTruth(pt));
        let mut frames = [None; crate::control::tap::TAP_CAPACITY];
        let mut n = 0;
        self.controller.bus_mut().drain(|t| {
            frames[n] = Some(*t);
            n += 1;
        });
        for t in frames[..n].iter().flatten() {
            let mut data = [0u8; 8];
            data[..t.frame.len()].copy_from_slice(t.frame.bytes());
            self.push(Record::CanFrame(session::CanFrame {
                t_ns: t.t_ns,
                dir: if t.tx {
                    session::CanDir::Tx
                } else {
                    session::CanDir::Rx
                },
                id: u32::from(t.frame.can_id()),
                extended: false,
                dlc: t.frame.len() as u8,
                data,
            }));
        }
        self.summary.add(r, &truth);
    }
}

/// Per-cycle interaction torque and trajectory error, for the end-of-run summary.
struct Summary {
    ticks: u64,
    cycles: Vec<CycleStats>,
    err2: f64,
    h_sum: f64,
    h2_sum: f64,
}

#[derive(Default, Clone, Copy)]
struct CycleStats {
    max_nm: f64,
    sum_nm: f64,
    n: u64,
    changed: bool,
}

impl Summary {
    fn new() -> Self {
        Self {
            ticks: 0,
            cycles: Vec::new(),
            err2: 0.0,
            h_sum: 0.0,
            h2_sum: 0.0,
        }
    }

    fn add(&mut self, _r: &TickReport, truth: &crate::sim::bus::Truth) {
        self.ticks += 1;
        let c = truth.pilot.cycle;
        if self.cycles.len() <= c {
            self.cycles.resize(c + 1, CycleStats::default());
        }
        let tau = truth.strap_torque_nm[0].abs();
        let s = &mut self.cycles[c];
        s.max_nm = s.max_nm.max(tau);
        s.sum_nm += tau;
        s.n += 1;
        let e = truth.exo_angle_rad[0] - truth.pilot.angle[0];
        self.err2 += e * e;
        self.h_sum += truth.pilot.angle[0];
        self.h2_sum += truth.pilot.angle[0] * truth.pilot.angle[0];
    }

    fn print(&mut self, c: &Controller<Tap<SimKneeBus>>, dropped: u64, interrupted: bool) {
        let specs = &c.bus().inner().pilot().protocol().cycles;
        for (i, s) in self.cycles.iter_mut().enumerate() {
            s.changed = i > 0 && i < specs.len() && specs[i] != specs[i - 1];
        }
        eprintln!("cycle  interaction torque |N·m| (physical strap)   * = pattern change");
        eprintln!("         max      mean");
        for (i, s) in self.cycles.iter().enumerate() {
            let mark = if s.changed { "*" } else { " " };
            eprintln!(
                "{:>4}{mark} {:>7.2}  {:>7.2}",
                i + 1,
                s.max_nm,
                s.sum_nm / s.n.max(1) as f64
            );
        }
        let n = self.ticks.max(1) as f64;
        let var = self.h2_sum / n - (self.h_sum / n).powi(2);
        let st = c.stats();
        eprintln!(
            "knee: {} cycles, {} ticks, trajectory nMSE {:.4} (exo vs pilot, truth); {} refits",
            self.cycles.len(),
            self.ticks,
            self.err2 / n / var,
            c.motion(0).refits()
        );
        eprintln!(
            "bus: {} frames received, {} unknown, {} bad, {} lost, {} tx errors; session: {} records dropped",
            st.rx_frames, st.unknown_frames, st.bad_frames, st.lost, st.tx_errors, dropped
        );
        if dropped > 0 {
            warn(&format!(
                "{dropped} session records were dropped (the writer could not keep up)"
            ));
        }
        if interrupted {
            warn("interrupted: the session holds the run up to the interruption");
        }
    }
}
