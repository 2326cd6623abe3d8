//! `ccp run`: the controller over a bus, recording an MCAP session.
//!
//! Parse, validate, compute: the configuration (defaults, `--config`, then flags) is validated,
//! the model and Θ are read, the session file is opened (so an unwritable output is reported
//! before the run starts), and only then does the loop run. With `--clock sim` the loop runs as
//! fast as the machine goes and is deterministic; with `--clock wall` each tick waits for its
//! absolute deadline. Ctrl-C ends the loop early; the session is still finalised. At the end a
//! summary goes to standard error. Exit code 1 means the run ended in the safe state (0: a normal end or a signal, 2: bad input).
//!
//! A file session is written to `SESSION.mcap.partial` and renamed at the end: a killed run
//! leaves that file for `ccp recover`. When the session cannot be written (disk full) the loop
//! stops as on a signal (the ramp to zero torque, a zero command), the partial file is kept,
//! and the run fails (exit code 2) saying what the file holds and how many records were lost.

use super::io::read_artifact;
use super::{warn, ChoiceParser};
use anyhow::{anyhow, bail, Context, Result};
use ccp::can::field::FieldBus;
use ccp::can::spec::BusSpec;
use ccp::can::split::SplitBus;
use ccp::config::{Choices, ClockKind, ControllerKind, RunConfig};
use ccp::control::controller::JointSetup;
use ccp::control::primitive::Kind;
use ccp::control::tap::Tap;
use ccp::dmp::Dmp;
use ccp::drive::DriveBus;
use ccp::learn::pi2::Algorithm;
use ccp::model::ModelFile;
use ccp::platform::{JointPlan, Platform};
use ccp::runtime::plan;
use ccp::runtime::stop::StopCause;
use ccp::runtime::world::SplitWorld;
use ccp::runtime::{clock, Clock, End, LearnPlan, Runtime, RuntimeError, Setup, SimClock};
use ccp::runtime::{WallClock, World};
use ccp::session::{self, schema, SessionWriter, WriterOptions};
use ccp::sim::bus::{Plant, SimBus};
use ccp::sim::drives::DriveEmulator;
use ccp::sim::hualex::HualexPlant;
use ccp::sim::knee::KneePlant;
use ccp::sim::pilot::{Pilot, PilotBody, Protocol};
use ccp::sim::profile::PilotProfile;
use ccp::theta::ParamsFile;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Arguments of `ccp run`.
#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Bus: sim or sim:knee (the simulated single-DOF knee platform), sim:hualex (4 joints),
    /// or a field bus with --clock wall: `slcan:<device>[@bitrate]`, `socketcan:<iface>`; one
    /// per leg: `left=<bus>,right=<bus>`, or per group of joints `NAME(JOINT,…)=<bus>,…`.
    #[arg(long)]
    pub bus: Option<String>,
    /// Joints behind a field bus: knee (1 joint, the default) or hualex (4 joints).
    #[arg(long, value_name = "knee|hualex")]
    pub plant: Option<String>,
    /// The joints' drives: ccp (the node protocol, the default), ak-mit (CubeMars AK in MIT
    /// mode, ids 1…) or cia402 (CANopen CST, node ids 1…), the same for every joint; the
    /// configuration's `drives` sets them per joint (docs/field.md, Drives).
    #[arg(long, value_name = "ccp|ak-mit|cia402", value_parser = ["ccp", "ak-mit", "cia402"])]
    pub drive: Option<String>,
    /// The pilot's sensors beside the drives, STRAP[+HEEL] for every joint: STRAP joint (none),
    /// node (our sensor nodes' STATE_j) or dbc (data/config/pilot-sensors.dbc); HEEL none,
    /// node (our shoes), dbc or angles (detected from the knees); `none` is joint+none
    /// [default with --drive: node for ak-mit, dbc for cia402] (docs/field.md, Drives).
    #[arg(long, value_name = "STRAP[+HEEL]")]
    pub pilot_sensors: Option<String>,
    /// Each joint's zero and direction from `ccp calibrate` (`kind: "calibration"`), applied to
    /// the drives' zero_offset_rad and invert and attached to the session.
    #[arg(long, value_name = "CALIBRATION.ron")]
    pub calibration: Option<PathBuf>,
    /// Length of a run on a field bus, s [default: until Ctrl-C].
    #[arg(long, value_name = "S", value_parser = super::positive_f64)]
    pub duration: Option<f64>,
    /// Run configuration (RON, `kind: "run_config"`); flags override it, and a field it leaves
    /// out takes the paper's value (data/config/paper.ron) [default: the best known set-up,
    /// data/config/default-knee.ron or default-exoskeleton.ron].
    #[arg(long, value_name = "RUN.ron")]
    pub config: Option<PathBuf>,
    /// DMP model from `ccp fit-dmp` [default: fitted from the shipped free-walking curves].
    #[arg(long, value_name = "DMP.ron")]
    pub model: Option<PathBuf>,
    /// Θ per joint (`kind: "ccp_params"`) for the ccp controller.
    #[arg(long, value_name = "THETA.ron")]
    pub params: Option<PathBuf>,
    /// Motion hierarchy: dmp (DMP-HIL), ccp (eqs 6–8) or feedback [default: the
    /// configuration's; ccp without --config, dmp in a file that leaves it out].
    #[arg(long, value_parser = ChoiceParser::<ControllerKind>::new())]
    pub controller: Option<ControllerKind>,
    /// Pilot protocol: paper-sine, irregular, learning or learning:N (N cycles),
    /// `walk:SPEED[@TERRAIN]*N,…` (sim:hualex), or a FILE.ron (`kind: "pilot_protocol"`).
    #[arg(long)]
    pub protocol: Option<String>,
    /// Pilot A, B or C, or a pilot FILE.ron (`kind: "pilot"`, schemas/pilot.md).
    #[arg(long)]
    pub pilot: Option<String>,
    /// Source of the primitives' phase and period: heel-strike (the paper's) or oscillator
    /// (an adaptive oscillator on the hip angle) [default: the configuration's, heel-strike].
    #[arg(long, value_parser = ChoiceParser::<ccp::phase::PhaseSource>::new())]
    pub phase: Option<ccp::phase::PhaseSource>,
    /// Gait cycles to run (at most the protocol's).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub cycles: Option<u32>,
    /// Seed of the sensor noise and the seeded protocols.
    #[arg(long)]
    pub seed: Option<u64>,
    /// sim (as fast as possible, deterministic) or wall (real time) [default: the
    /// configuration's, sim].
    #[arg(long, value_parser = ChoiceParser::<ClockKind>::new())]
    pub clock: Option<ClockKind>,
    /// Control rate, Hz.
    #[arg(long, value_name = "HZ", value_parser = super::positive_f64, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// Also record every CAN frame on /can/frames.
    #[arg(long)]
    pub log_can: bool,
    /// An SLCAN adapter's status flags (its reply to `F`): lawicel (no bus-off bit; bit 7 a
    /// bus error) or usbtin (bit 7 bus-off). docs/field.md, "Bus-off from the adapters".
    #[arg(long, value_name = "lawicel|usbtin", default_value = "lawicel")]
    pub slcan_flags: ccp::can::status::FlagProfile,
    /// How often to ask an SLCAN adapter for its status flags, ms (0: never; state lines are
    /// read either way).
    #[arg(long, value_name = "MS", default_value_t = 100.0)]
    pub slcan_poll_ms: f64,
    /// Learn Θ online during the walk (Table I; without --config PI^BB in the reduced
    /// parameterisation from Θ = (0, 0, 1, 0)); needs the ccp controller (the default with
    /// --learn).
    #[arg(long)]
    pub learn: bool,
    /// Walk the learning schedule around the given Θ without updating it (K noisy roll-outs
    /// and one noiseless cycle, again and again), for `ccp learn-ccp --mode update`.
    #[arg(long, conflicts_with = "learn")]
    pub explore: bool,
    /// Update rule with --learn: pi2 (the paper's) or pibb.
    #[arg(long, value_parser = ChoiceParser::<Algorithm>::new())]
    pub algorithm: Option<Algorithm>,
    /// Write the learned Θ here (`kind: "ccp_params"`), atomically, at the end of the run.
    #[arg(long, value_name = "THETA.ron")]
    pub params_out: Option<PathBuf>,
    /// With --clock wall: lock memory and ask for SCHED_FIFO (falls back, with a warning, to
    /// normal scheduling with a minimal timer slack).
    #[arg(long)]
    pub rt: bool,
    /// With --clock wall: pin the control loop to this CPU.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
    /// Print the full configuration (defaults, --config and flags merged) as commented RON and exit.
    #[arg(long)]
    pub print_config: bool,
    /// The session (MCAP); `-` streams it to standard output. `{date}`, `{time}` (UTC) and
    /// `{seq}` make a new name each run, never an existing one: `sessions/{date}-{seq}.mcap`.
    #[arg(short = 'o', long, value_name = "SESSION.mcap")]
    pub output: Option<PathBuf>,
    /// Session message encoding: protobuf (a FileDescriptorSet per channel, derived from the
    /// JSON Schemas; Foxglove's native encoding), json (a JSON Schema per channel), or, for
    /// long field sessions, protobuf-block (the joint states 256 ticks a message, as columns,
    /// bit for bit) or protobuf-block-f32 (the same with f32 floats; `learn-ccp --mode replay`
    /// refuses it) [default: protobuf].
    #[arg(
        long,
        value_name = "protobuf|json|protobuf-block|protobuf-block-f32",
        value_parser = parse_encoding
    )]
    pub encoding: Option<session::Encoding>,
    /// Chunk compression: zstd (smallest files), lz4 (less CPU, larger files) or none (least
    /// CPU, largest files); every choice is plain MCAP that Foxglove and the Python readers
    /// read [default: zstd].
    #[arg(long, value_name = "zstd|lz4|none", value_parser = parse_compression)]
    pub compression: Option<session::Compression>,
    /// Serve the session's channels live over the Foxglove WebSocket protocol while it runs
    /// [default address: 127.0.0.1:8765]; open it in Foxglove (data/foxglove/ccp-layout.json).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = session::live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// With --live: per-tick channels (joint states, truth, CAN) at most this often per channel,
    /// Hz of log time [default: 50].
    #[arg(long, value_name = "HZ", value_parser = super::positive_f64, requires = "live")]
    pub live_rate: Option<f64>,
    /// Add KEY=VALUE to the session's metadata (repeatable): subject, trial, operator, …
    #[arg(long = "meta", value_name = "KEY=VALUE", value_parser = session::provenance::parse_meta)]
    pub meta: Vec<(String, String)>,
}

/// A run that ended in the safe state (exit code 1).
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
        let mut config = config;
        // `--drive` and `--pilot-sensors` fill the drives' table as `run` would (without them
        // the configuration is printed as it was read).
        if args.drive.is_some() || args.pilot_sensors.is_some() {
            let platform = platform_of(args, &config.choices()?.bus)?;
            plan::drive_entries(
                &mut config.drives,
                args.drive.as_deref(),
                args.pilot_sensors.as_deref(),
                platform.joints(),
            )?;
        }
        print!("{}", config.to_commented_ron());
        return Ok(());
    }
    let output = args.output.as_deref().ok_or_else(|| {
        anyhow!("no session file: give -o SESSION.mcap (or -o - for standard output)")
    })?;
    let output = &session::provenance::session_output(output)?;
    if args.output.as_deref() != Some(output.as_path()) {
        eprintln!("session: {}", output.display());
    }
    let choices = config.choices()?;
    let wall = choices.clock == ClockKind::Wall;
    check_flags(args, wall)?;
    // Neither the session nor the learned Θ may overwrite a file the run reads.
    let protocol_file = args.protocol.as_deref().map(std::path::Path::new);
    let pilot_file =
        Some(std::path::Path::new(&config.pilot)).filter(|_| config.pilot.ends_with(".ron"));
    let inputs: Vec<&std::path::Path> = [args.config.as_deref(), args.model.as_deref()]
        .into_iter()
        .chain([args.params.as_deref(), protocol_file, pilot_file])
        .chain([args.calibration.as_deref()])
        .flatten()
        .collect();
    super::io::refuse_inputs(output, &inputs)?;
    if let Some(out) = &args.params_out {
        super::io::refuse_inputs(out, &inputs)?;
        super::io::refuse_inputs(out, &[output])?;
    }
    let spec = choices.bus.clone();
    let platform = platform_of(args, &spec)?;
    let joints = platform.joints();
    let (profile, pilot_ron) = super::pilot::resolve(&config.pilot)?;
    let mut config = config;
    profile.apply(&mut config);
    let body = profile.body.clone();
    let names: Vec<&str> = joints.iter().map(|j| j.name).collect();
    plan::drive_entries(
        &mut config.drives,
        args.drive.as_deref(),
        args.pilot_sensors.as_deref(),
        joints,
    )?;
    let calibration = match &args.calibration {
        Some(p) => {
            let input = super::io::read_artifact(p)?;
            let text = input.text()?.to_string();
            ccp::drive::calibrate::Calibration::parse(&text, &input.name)
                .and_then(|c| c.apply(&mut config.drives, &input.name))?;
            Some((input.name.clone(), text))
        }
        None => None,
    };
    // One bus, or one per group of joints (`--bus left=…,right=…`): every joint on one.
    let buses = plan::bus_groups(&spec, joints)?;
    let grouped = matches!(spec, BusSpec::Groups(_));
    let bus_joints: Vec<&[usize]> = buses.iter().map(|b| b.joints.as_slice()).collect();
    let drives = ccp::drive::plan::plans_on_buses(
        &config.drives,
        joints,
        &plan::state_timeouts(&config, joints),
        config.rate_hz,
        &bus_joints,
    )
    .map_err(|e| match &args.config {
        Some(p) => anyhow!("{}: {e}", p.display()),
        None => anyhow!("{e}"),
    })?;
    match (spec.is_field(), grouped, &drives) {
        (false, ..) => {}
        (true, true, d) => plan::check_group_loads(&buses, joints, d.as_deref(), config.rate_hz)?,
        (true, false, None) => plan::check_bus_load(platform, config.rate_hz)?,
        (true, false, Some(d)) => plan::check_drive_load(d, config.rate_hz)?,
    }
    // A field bus has a real pilot: no simulated one, no protocol.
    let (pilot, protocol_ron) = match spec.is_field() {
        false => pilot(&config, &profile, platform).map(|(p, r)| (Some(p), r))?,
        true => (None, None),
    };
    let duration_ns = duration_ns(args, pilot.as_ref())?;
    let (models, model_ron) = models(args, &body, platform)?;
    let (kinds, params_ron, explorations) = motion_kinds(args, &config, &choices, joints)?;
    // The learners' expected first period: the protocol's, else the primitive's.
    let period_s = match &pilot {
        Some(p) => p.protocol().cycles[0].period_s,
        None => models[0].period_s(),
    };
    let poll = ccp::can::slcan::StatusPoll::new(args.slcan_poll_ms, args.slcan_flags)
        .context("--slcan-poll-ms")?;
    // Every bus (one, or one per group), opened before the session, so that a bus that is not
    // there leaves no file behind.
    let field = match spec.is_field() {
        true => Some(Field::open(&buses, grouped, drives.as_deref(), poll)?),
        false => None,
    };
    let learning = args.learn || args.explore;
    let recording = plan::Recording {
        joints: &names,
        protocol: pilot.as_ref().map(|p| p.protocol().name.as_str()),
        wall,
        can_frames: args.log_can,
        can_buses: match grouped {
            true => buses.iter().map(|b| b.name.clone()).collect(),
            false => Vec::new(),
        },
        learning,
        meta: &args.meta,
        buses: grouped.then(|| plan::describe_buses(&buses, joints)),
    };
    let files = plan::Attachments {
        model: model_ron,
        protocol: protocol_ron,
        pilot: pilot_ron,
        calibration,
        params: params_ron,
    };
    let header = plan::session_header(&config, recording, files)?;
    let epoch_ns = plan::epoch_ns(&header);
    let learning = if learning {
        let out = super::io::Output::create(args.params_out.as_deref(), &[])?;
        let learn = LearnPlan {
            params: config.learning,
            explorations,
            explore_only: args.explore,
        };
        Some((learn, args.params_out.is_some().then_some(out)))
    } else {
        None
    };
    let mut options = if wall {
        WriterOptions::realtime()
    } else {
        WriterOptions::default()
    };
    options.encoding = args.encoding.unwrap_or_default();
    options.compression = args.compression.unwrap_or_default();
    // Bound before the session is opened: a bad address or a port in use leaves no file.
    // Kept until the run has finished the session (dropping it closes the connections).
    let _live = match &args.live {
        Some(addr) => {
            let mut o = session::live::LiveOptions::parse_addr(addr)?;
            o.rate_hz = args.live_rate.unwrap_or(session::live::DEFAULT_RATE_HZ);
            o.epoch_ns = epoch_ns;
            let (view, tap) = session::live::LiveView::start(&o)?;
            eprintln!(
                "live: ws://{}:{} (Foxglove WebSocket; layout data/foxglove/ccp-layout.json), per-tick channels at {} Hz",
                o.host,
                view.port(),
                o.rate_hz
            );
            options.tap = Some(Box::new(tap));
            Some(view)
        }
        None => None,
    };
    // The error names the target (and the partial file); each cause once.
    let (writer, sink) = SessionWriter::create(&header, session::Output::from_arg(output), options)
        .map_err(|e| anyhow!("{}", session::with_causes(&e)))?;
    let dt_ns = (1e9 / config.rate_hz).round() as u64;
    let setups = plan::joint_setups(&config, &choices, joints, models, kinds, dt_ns)?;
    let (learning, params_out) = match learning {
        Some((learn, out)) => (Some(learn), out),
        None => (None, None),
    };
    let parts = Parts {
        setups,
        sink,
        writer,
        output,
        dt_ns,
        seed: config.seed,
        wall,
        log_can: args.log_can,
        learning,
        params_out,
        rt: args.rt,
        cpu: args.cpu,
        period_s,
        duration_ns,
        epoch_ns,
    };
    let limits = plan::joint_limits(&config, joints);
    match (field, pilot) {
        (Some(field), _) => field.execute(&buses, grouped, &limits, &config, parts),
        (None, Some(pilot)) => {
            let sim = Simulated {
                config: &config,
                pilot,
                drives: drives.as_deref(),
                limits: &limits,
            };
            match platform.is_exoskeleton() {
                true => {
                    let start = sim.pilot.sample(0.0);
                    sim.run(HualexPlant::new(config.hualex, &body, &start), parts)
                }
                false => {
                    let start = sim.pilot.sample(0.0).angle[0];
                    sim.run(KneePlant::new(config.knee, start), parts)
                }
            }
        }
        (None, None) => bail!("{}: neither a simulated nor a field bus", config.bus),
    }
}

/// The buses of a field run, opened (`buses` order): our nodes on each, or each bus's drives.
/// One bus is the case of one group: run as the bus itself, where several are presented to
/// the controller as one (`SplitWorld`).
enum Field {
    /// Our node protocol.
    Nodes(Vec<FieldBus>),
    /// Each bus's drives (not started yet).
    Drives(Vec<DriveBus<FieldBus>>),
}

impl Field {
    /// Opens every bus of `buses` (with its drives, if any), before the session.
    fn open(
        buses: &[plan::BusPlan],
        grouped: bool,
        drives: Option<&[ccp::drive::DrivePlan]>,
        poll: ccp::can::slcan::StatusPoll,
    ) -> Result<Self> {
        let mut fields = Vec::with_capacity(buses.len());
        for b in buses {
            let mut f = FieldBus::open(&b.spec).with_context(|| match grouped {
                true => format!("--bus: group `{}`", b.name),
                false => "--bus".to_string(),
            })?;
            f.set_status_poll(poll);
            fields.push(f);
        }
        let Some(plans) = drives else {
            return Ok(Field::Nodes(fields));
        };
        let mut out = Vec::with_capacity(buses.len());
        for (b, f) in buses.iter().zip(fields) {
            let bus = match grouped {
                // Each group's drives, named by the platform's joints.
                true => {
                    let mine: Vec<_> = b.joints.iter().map(|&j| plans[j]).collect();
                    DriveBus::new(f, &mine)
                        .and_then(|d| d.with_joints(&b.joints))
                        .with_context(|| format!("drives on bus `{}`", b.name))?
                }
                false => DriveBus::new(f, plans).context("drives")?,
            };
            out.push(bus);
        }
        Ok(Field::Drives(out))
    }

    /// Starts each bus's drives in turn and runs `parts` over the buses (`grouped`: a spec of
    /// one bus per group of joints, even of one group).
    fn execute(
        self,
        buses: &[plan::BusPlan],
        grouped: bool,
        limits: &[(&str, f64, f64)],
        config: &RunConfig,
        parts: Parts,
    ) -> Result<()> {
        let joints = |k: usize| buses[k].joints.clone();
        let name = |k: usize| buses[k].name.clone();
        match self {
            // Each group's bus records its own frames for `--log-can` (`/can/<group>/frames`).
            Field::Nodes(fields) if grouped => on_buses(
                fields
                    .into_iter()
                    .enumerate()
                    .map(|(k, f)| (name(k), Tap::new(f, false), joints(k)))
                    .collect(),
                grouped,
                parts,
            ),
            Field::Nodes(fields) => on_buses(
                fields
                    .into_iter()
                    .enumerate()
                    .map(|(k, f)| (name(k), f, joints(k)))
                    .collect(),
                grouped,
                parts,
            ),
            Field::Drives(drives) => {
                let mut started = Vec::with_capacity(drives.len());
                for (k, mut bus) in drives.into_iter().enumerate() {
                    // The drives start (motor mode; NMT, SDO, enable) just before the first
                    // tick, so that the host's silence in between stays short (a CiA 402
                    // drive's heartbeat consumer is watching); a drive that does not answer
                    // fails the run, and the session writer, dropped, leaves no file behind.
                    let b = &buses[k];
                    bus.start_up_within(&mut WallClock::new(0), DRIVE_STARTUP_NS, limits)
                        .map_err(|e| match grouped {
                            true => anyhow!(
                                "{}: starting the drives on bus `{}` ({}): {e}",
                                config.bus,
                                b.name,
                                b.spec
                            ),
                            false => anyhow!("{}: starting the drives: {e}", config.bus),
                        })?;
                    match grouped {
                        true => eprintln!(
                            "drives: {} {} drive(s) started on bus `{}` ({})",
                            b.joints.len(),
                            bus.kind().name(),
                            b.name,
                            b.spec
                        ),
                        false => eprintln!(
                            "drives: {} {} drive(s) started on {}",
                            b.joints.len(),
                            bus.kind().name(),
                            config.bus
                        ),
                    }
                    started.push((name(k), bus, joints(k)));
                }
                on_buses(started, grouped, parts)
            }
        }
    }
}

/// Runs `parts` over one bus (the bus itself), or over one bus per group of joints (`grouped`)
/// as one (`SplitWorld`: each bus's joints in the platform's joint order).
fn on_buses<W: World>(
    mut buses: Vec<(String, W, Vec<usize>)>,
    grouped: bool,
    parts: Parts,
) -> Result<()> {
    if !grouped {
        let (_, bus, _) = buses.pop().expect("one bus");
        return execute(bus, parts);
    }
    let joints = parts.setups.len();
    let split = SplitBus::new(buses, joints).context("--bus")?;
    execute(SplitWorld::new(split), parts)
}

/// A simulated run: the pilot, the plant and its sensors behind the simulated nodes — or
/// behind simulated drives (in this process) when the configuration names drives.
struct Simulated<'a> {
    config: &'a RunConfig,
    pilot: Pilot,
    drives: Option<&'a [ccp::drive::DrivePlan]>,
    limits: &'a [(&'a str, f64, f64)],
}

impl Simulated<'_> {
    /// Runs `parts` over `plant`.
    fn run<P: Plant>(self, plant: P, parts: Parts) -> Result<()> {
        let c = self.config;
        let sim =
            SimBus::new(plant, self.pilot, &c.sensors, parts.dt_ns, c.seed).with_faults(&c.faults);
        let Some(plans) = self.drives else {
            return execute(sim, parts);
        };
        let mut bus =
            DriveBus::new(DriveEmulator::new(sim, plans, &c.faults), plans).context("drives")?;
        bus.start_up_within(&mut SimClock, DRIVE_STARTUP_NS, self.limits)
            .context("starting the simulated drives")?;
        execute(bus, parts)
    }
}

/// The simulated pilot `profile` walking the configured protocol (cut to `cycles`, with the
/// pilot's step-to-step variability), for the joints of `platform`; with the protocol file's
/// text when it came from one.
pub(crate) fn pilot(
    config: &RunConfig,
    profile: &PilotProfile,
    platform: Platform,
) -> Result<(Pilot, Option<String>)> {
    let (protocol, protocol_ron) = protocol(config, &profile.body)?;
    let pilot = plan::simulated_pilot(config, profile, platform, protocol)?;
    Ok((pilot, protocol_ron))
}

/// How long each start-up step of the drives may take, ns.
const DRIVE_STARTUP_NS: u64 = 2_000_000_000;

/// Flag combinations that make no sense, refused before any file or device is opened.
fn check_flags(args: &Args, wall: bool) -> Result<()> {
    if (args.rt || args.cpu.is_some()) && !wall {
        bail!("--rt and --cpu are for the realtime loop: add --clock wall");
    }
    match (args.learn, args.explore, args.params_out.is_some()) {
        (_, true, true) => {
            bail!("--params-out is written by --learn; --explore does not change Θ")
        }
        (false, false, true) => bail!("--params-out is written by --learn; add --learn"),
        _ => Ok(()),
    }
}

/// The platform the run drives: a simulated bus names its plant, a field bus takes `--plant`.
fn platform_of(args: &Args, spec: &BusSpec) -> Result<Platform> {
    Ok(plan::platform_of(spec, args.plant.as_deref())?)
}

/// How long the loop runs: the simulated pilot's protocol, or `--duration` on a field bus
/// (`None`: until Ctrl-C).
fn duration_ns(args: &Args, pilot: Option<&Pilot>) -> Result<Option<u64>> {
    match (pilot, args.duration) {
        (Some(p), None) => Ok(Some((p.duration_s() * 1e9).round() as u64)),
        (Some(_), Some(_)) => {
            bail!(
                "--duration is for field buses: a simulated run lasts its protocol (see --cycles)"
            )
        }
        (None, _) if args.cycles.is_some() || args.protocol.is_some() => {
            bail!("--cycles and --protocol drive the simulated pilot: on a field bus the pilot is real (use --duration)")
        }
        (None, d) => Ok(d.map(|s| (s * 1e9).round() as u64)),
    }
}

/// Everything a run needs besides its bus, prepared and validated by [`run`].
struct Parts<'a> {
    setups: Vec<JointSetup>,
    sink: session::SessionSink,
    writer: SessionWriter,
    output: &'a std::path::Path,
    dt_ns: u64,
    seed: u64,
    wall: bool,
    log_can: bool,
    learning: Option<LearnPlan>,
    /// Where the learned Θ goes (`--params-out`).
    params_out: Option<super::io::Output>,
    rt: bool,
    cpu: Option<usize>,
    /// The first gait cycle's expected period, s (the learners' start).
    period_s: f64,
    /// How long to run (`None`: until Ctrl-C).
    duration_ns: Option<u64>,
    /// UTC time of the session's origin, ns since the epoch (`start_utc`; 0 in a simulation).
    epoch_ns: u64,
}

/// Runs the loop over `bus` with the wall or the simulated clock.
fn execute<W: World>(bus: W, parts: Parts) -> Result<()> {
    if parts.wall {
        let spin = if parts.rt { clock::RT_SPIN_NS } else { 0 };
        execute_with(bus, parts, WallClock::new(spin))
    } else {
        execute_with(bus, parts, SimClock)
    }
}

/// Runs the loop over `bus`, finishes the session, prints the summary.
fn execute_with<W: World, C: Clock>(bus: W, parts: Parts, clock: C) -> Result<()> {
    let Parts {
        setups,
        sink,
        writer,
        output,
        dt_ns,
        seed,
        wall,
        log_can,
        learning,
        params_out,
        rt,
        cpu,
        period_s,
        duration_ns,
        epoch_ns,
    } = parts;
    // Warnings go to standard error and, with the wall clock, into `/session/log` too.
    let log = writer.json_sink();
    let warn_at = |t_ns: u64, message: &str| {
        warn(message);
        if wall {
            let line =
                session::log_message(t_ns, epoch_ns, session::LogLevel::Warning, "run", message);
            // The session may have stopped (a write error): standard error has it anyway.
            let _ = log.log(schema::LOG_TOPIC, t_ns, line);
        }
    };
    let setup = Setup {
        bus,
        joints: setups,
        sink,
        dt_ns,
        seed,
        log_can,
        learning,
        period_s,
        duration_ns,
    };
    let mut run = Runtime::new(setup, clock).map_err(|e| match e {
        // Checked by `motion_kinds` before the session was opened.
        RuntimeError::Resume(e) => anyhow!("--params: {e}"),
        e => anyhow!(e),
    })?;
    // Ctrl-C and SIGTERM are counted by a thread of their own: the first starts the controlled
    // stop (a 100 ms ramp to zero torque), a second sends zero torque at once.
    let signals = Arc::new(AtomicUsize::new(0));
    {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let mut it = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
            .context("installing the Ctrl-C / SIGTERM handlers")?;
        let n = Arc::clone(&signals);
        std::thread::spawn(move || {
            for _ in it.forever() {
                n.fetch_add(1, Ordering::SeqCst);
            }
        });
    }
    if wall {
        if let Some(cpu) = cpu {
            ccp::rt::pin_to_cpu(cpu)?;
        }
        if rt {
            let got = ccp::rt::enter_realtime(80);
            for w in &got.warnings {
                warn_at(0, w);
            }
        }
    }
    // Until Ctrl-C: as many ticks as a u64 of nanoseconds holds.
    let ticks = duration_ns.unwrap_or(u64::MAX - dt_ns) / dt_ns;
    let progress = progress_bar(ticks, wall);
    if wall && output.as_os_str() != "-" {
        eprintln!(
            "session: writing {} (renamed to {} at the end; if the run is killed, `ccp recover` rebuilds it)",
            session::partial_path(output).display(),
            output.display()
        );
    }
    let end = run.run(&signals, |k| progress.set_position(k));
    progress.finish_and_clear();
    let interrupted = end == End::Stopped(StopCause::Signal);
    let dropped_tap = run.controller().bus().dropped();
    let mut extra = std::collections::BTreeMap::new();
    extra.insert("ticks".into(), run.summary().ticks().to_string());
    extra.insert("interrupted".into(), interrupted.to_string());
    // The loop has stopped pushing: the drop count is final, and the summary's warnings can
    // still go into the session (at the last tick's time) before it is finished.
    let text = run.summary_text(writer.dropped() + dropped_tap, interrupted);
    let end_t_ns = run.summary().ticks().saturating_sub(1) * dt_ns;
    for line in &text.lines {
        eprintln!("{line}");
    }
    for w in &text.warnings {
        warn_at(end_t_ns, w);
    }
    let stats = match writer.finish_with(extra) {
        Ok(stats) => stats,
        Err(e @ session::SessionError::Failed { .. }) => {
            bail!("{e}{}", run.write_failure_stop())
        }
        Err(e) => bail!(
            "{}: finishing the session: {}",
            output.display(),
            session::with_causes(&e)
        ),
    };
    if let Some(t) = run.timing() {
        eprintln!("{}", t.summary());
    }
    if stats.events_dropped > 0 {
        warn(&format!(
            "{} loop events were lost (roll-outs, updates, timing or safety messages: the event queue was full or a roll-out lost a step); `learn-ccp` sees only the roll-outs written",
            stats.events_dropped
        ));
    }
    for line in run.learning_lines() {
        eprintln!("{line}");
    }
    if let Some(out) = params_out {
        out.commit(run.params_file().to_ron().as_bytes())?;
    }
    if let Some((t, reason)) = run.controller().safe_reason() {
        return Err(SafeStateExit(format!("{reason} at t = {:.3} s", t as f64 * 1e-9)).into());
    }
    Ok(())
}

/// The pilot's protocol: a name (see `sim::pilot`), or a `.ron` file (returned with its text,
/// which the session attaches).
fn protocol(config: &RunConfig, body: &PilotBody) -> Result<(Protocol, Option<String>)> {
    if config.protocol.ends_with(".ron") {
        let input = read_artifact(std::path::Path::new(&config.protocol))?;
        let text = input.text()?.to_string();
        let p = Protocol::from_ron(&text, body.leg_length_m())
            .map_err(|e| anyhow!("{}:{e}", input.name))?;
        return Ok((p, Some(text)));
    }
    let p = Protocol::parse(&config.protocol, config.seed, body.leg_length_m())
        .context("--protocol")?;
    Ok((p, None))
}

/// The platform whose shipped default configuration a run without `--config` starts from:
/// the one `--bus` (and `--plant`) name, else the knee. A value that does not parse is
/// reported later, with the configuration's other checks.
fn default_platform(args: &Args) -> Platform {
    args.bus
        .as_deref()
        .and_then(|b| BusSpec::parse(b).ok())
        .and_then(|spec| platform_of(args, &spec).ok())
        .unwrap_or(Platform::Knee)
}

fn configuration(args: &Args) -> Result<RunConfig> {
    let mut c = match &args.config {
        Some(p) => {
            let input = read_artifact(p)?;
            RunConfig::parse(input.text()?)
                .map_err(|e| anyhow!(super::io::located(&input.name, &e)))?
        }
        None => RunConfig::shipped_default(default_platform(args)),
    };
    let overrides = plan::Overrides {
        bus: args.bus.clone(),
        controller: args.controller,
        protocol: args.protocol.clone(),
        pilot: args.pilot.clone(),
        clock: args.clock,
        phase: args.phase,
        cycles: args.cycles,
        seed: args.seed,
        rate_hz: args.rate,
        learn: args.learn,
        explore: args.explore,
        algorithm: args.algorithm,
    };
    overrides.apply(&mut c)?;
    c.validate().map_err(|e| match &args.config {
        Some(p) => anyhow!("{}: {e}", p.display()),
        None => anyhow!("{e}"),
    })?;
    Ok(c)
}

/// One primitive per joint of `platform`: from `--model` (hips take `hip_flexion` or `hip`,
/// knees `knee_flexion` or `knee`), or fitted from the shipped free-walking curves with the
/// pilot's free-walking period. Returns them with the model's RON text (attached to the session).
fn models(args: &Args, body: &PilotBody, platform: Platform) -> Result<(Vec<Dmp>, String)> {
    let (prims, text, name) = match &args.model {
        Some(path) => {
            let input = read_artifact(path)?;
            let text = input.text()?.to_string();
            let m = ModelFile::parse(&text).with_context(|| input.name.clone())?;
            let prims = m.primitives().with_context(|| input.name.clone())?;
            (prims, text, input.name)
        }
        None => default_model(body)?,
    };
    let models = platform.pick_models(&prims).with_context(|| name.clone())?;
    Ok((models, text))
}

/// Named primitives, the RON text they came from, and how to name that source in messages.
type Primitives = (Vec<(String, Dmp)>, String, String);

/// Hip and knee primitives fitted from the shipped free-walking curves with the pilot's
/// free-walking period.
fn default_model(body: &PilotBody) -> Result<Primitives> {
    let (prims, file) = ccp::model::shipped_free_walking(body.leg_length_m(), &body.name)
        .context("the default model")?;
    Ok((prims, file.to_ron(), "the default model".into()))
}

/// The motion hierarchy of every joint (`plan::motion_kinds`), with the `--params` file's
/// text (attached to the session) when it gave Θ.
fn motion_kinds(
    args: &Args,
    c: &RunConfig,
    choices: &Choices,
    joints: &[JointPlan],
) -> Result<(Vec<Kind>, Option<String>, plan::Explorations)> {
    let read = match (&args.params, choices.controller) {
        (Some(path), ControllerKind::Ccp) => {
            let input = read_artifact(path)?;
            let text = input.text()?.to_string();
            let file = ParamsFile::parse(&text).with_context(|| input.name.clone())?;
            Some((input.name, text, file))
        }
        _ => None,
    };
    let params = read
        .as_ref()
        .map(|(name, _, file)| plan::ParamsInput { name, file });
    let (kinds, explorations) =
        plan::motion_kinds(choices, c, args.learn, args.explore, params, joints)?;
    Ok((kinds, read.map(|(_, text, _)| text), explorations))
}

/// A progress bar on a terminal for a simulated-clock run. Never with the wall clock: drawing
/// locks, formats and writes to the terminal from the control loop's thread.
fn progress_bar(ticks: u64, wall: bool) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !wall && std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(ticks)
    } else {
        indicatif::ProgressBar::hidden()
    }
}

/// `--compression`: zstd, lz4 or none.
fn parse_compression(s: &str) -> std::result::Result<session::Compression, String> {
    session::Compression::parse(s).ok_or_else(|| format!("{s:?}: expected zstd, lz4 or none"))
}

/// `--encoding`: protobuf, json, protobuf-block or protobuf-block-f32.
fn parse_encoding(s: &str) -> std::result::Result<session::Encoding, String> {
    session::Encoding::parse(s).ok_or_else(|| {
        let names: Vec<&str> = session::Encoding::ALL.iter().map(|e| e.name()).collect();
        format!("{s:?}: expected one of {}", names.join(", "))
    })
}
