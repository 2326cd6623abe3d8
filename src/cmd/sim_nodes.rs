//! `ccp sim-nodes`: the simulated joint node controllers, shoes and plant of `run`'s simulated
//! bus as a process of their own on a field bus (SLCAN, SocketCAN), so that `ccp run --bus …`
//! can be tested end to end across processes, with real timing and a real wire.
//!
//! One [`SimBus`] plays the node side, as inside `run`, bridged onto the field bus by the
//! library's [`Bridge`] (`runtime::bridge`: frames both ways every tick, absolute deadlines on
//! the wall clock, the nodes' clock starting at the controller's first frame). The process
//! ends at the end of the protocol or of `--duration`, at Ctrl-C or SIGTERM, or when the bus
//! closes, and prints its counts. With one bus per group of joints (`--bus left=…,right=…`)
//! one simulated machine is split into a port per bus (`sim::split`), each bridged onto its
//! bus, all ticked together (every bus's simulated drives hand the machine their torques
//! before any bus reads it: `Bus::stage`). With simulated drives the bridge follows the
//! controller's ticks, holds the machine's time during their start-up and answers a request
//! (an AK command, a CiA 402 SYNC) when it arrives (`Bridge::following`,
//! `Bridge::holding_start_up`, `Bridge::answering`).

use super::io::read_artifact;
use anyhow::{anyhow, bail, Context, Result};
use ccp::can::field::FieldBus;
use ccp::can::spec::BusSpec;
use ccp::config::RunConfig;
use ccp::platform::Platform;
use ccp::runtime::bridge::{Bridge, BridgeEnd, StartError};
use ccp::runtime::plan;
use ccp::runtime::WallClock;
use ccp::sim::bus::{Plant, SimBus};
use ccp::sim::drives::DriveEmulator;
use ccp::sim::hualex::HualexPlant;
use ccp::sim::knee::KneePlant;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Arguments of `ccp sim-nodes`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Field bus: `slcan:<device>[@bitrate]` or `socketcan:<iface>`; one per leg
    /// `left=<bus>,right=<bus>` or per group `NAME(JOINT,…)=<bus>,…` (as `run --bus`).
    #[arg(long)]
    pub bus: String,
    /// Plant: knee (the single-DOF platform) or hualex (the 4-joint exoskeleton).
    #[arg(long, default_value = "knee", value_name = "knee|hualex")]
    pub plant: String,
    /// Run configuration (RON, `kind: "run_config"`) for the plant, sensor and pilot
    /// parameters, and `faults` to inject into the nodes (`sim::faults`: a controller's
    /// supervisor tested across processes); its bus and controller are not used. Flags
    /// override it.
    #[arg(long, value_name = "RUN.ron")]
    pub config: Option<PathBuf>,
    /// Pilot A, B or C, or a pilot FILE.ron (`kind: "pilot"`, schemas/pilot.md).
    #[arg(long)]
    pub pilot: Option<String>,
    /// Pilot protocol, as for `run`.
    #[arg(long)]
    pub protocol: Option<String>,
    /// Node tick rate, Hz (the controller's rate).
    #[arg(long, value_name = "HZ", value_parser = super::positive_f64)]
    pub rate: Option<f64>,
    /// Seed of the sensor noise and the seeded protocols.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop after this long, s [default: the end of the protocol].
    #[arg(long, value_name = "S", value_parser = super::positive_f64)]
    pub duration: Option<f64>,
    /// The joints' drives to emulate: ccp (the node protocol, the default), ak-mit or cia402
    /// (the same uniform set-up as `run --drive`); the configuration's `drives` sets them per
    /// joint.
    #[arg(long, value_name = "ccp|ak-mit|cia402", value_parser = ["ccp", "ak-mit", "cia402"])]
    pub drive: Option<String>,
    /// The pilot's sensors the simulated drives' bus carries, as `run --pilot-sensors`.
    #[arg(long, value_name = "STRAP[+HEEL]")]
    pub pilot_sensors: Option<String>,
    /// Lock memory and ask for SCHED_FIFO, as `run --rt` (falls back, with a warning, to normal
    /// scheduling with a minimal timer slack): a simulated machine whose ticks a loaded
    /// machine delays misses replies as a late drive would.
    #[arg(long)]
    pub rt: bool,
    /// Give up when the controller has not sent a frame within this long, s.
    #[arg(long, value_name = "S", default_value_t = 30.0, value_parser = super::positive_f64)]
    pub wait: f64,
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    let spec = BusSpec::parse(&args.bus).context("--bus")?;
    if !spec.is_field() {
        bail!("--bus: sim-nodes puts the simulated nodes on a field bus: expected slcan:<device>[@bitrate] or socketcan:<iface>, not `{}`", args.bus);
    }
    let platform = Platform::parse(&args.plant).context("--plant")?;
    let config = configuration(args, platform)?;
    let (profile, _) = super::pilot::resolve(&config.pilot)?;
    let mut config = config;
    profile.apply(&mut config);
    let body = profile.body.clone();
    let (pilot, _) = super::run::pilot(&config, &profile, platform)?;
    let dt_ns = (1e9 / config.rate_hz).round() as u64;
    let protocol_ns = (pilot.duration_s() * 1e9).round() as u64;
    let duration_ns = match args.duration {
        Some(s) => ((s * 1e9).round() as u64).min(protocol_ns),
        None => protocol_ns,
    };
    let buses = plan::bus_groups(&spec, platform.joints())?;
    let grouped = matches!(spec, BusSpec::Groups(_));
    let mut fields = Vec::with_capacity(buses.len());
    for b in &buses {
        let mut f = FieldBus::open(&b.spec).map_err(|e| match grouped {
            true => anyhow!("--bus: group `{}`: {e}", b.name),
            false => anyhow!("--bus: {e}"),
        })?;
        // `sim-nodes` plays the adapter: it answers the host's status polls.
        f.act_as_adapter();
        fields.push(f);
    }
    let node = Node {
        spec: spec.to_string(),
        dt_ns,
        wait_ns: (args.wait * 1e9).round() as u64,
        rt: args.rt,
    };
    let start = pilot.sample(0.0);
    let mut entries = config.drives.clone();
    plan::drive_entries(
        &mut entries,
        args.drive.as_deref(),
        args.pilot_sensors.as_deref(),
        platform.joints(),
    )?;
    let bus_joints: Vec<&[usize]> = buses.iter().map(|b| b.joints.as_slice()).collect();
    let drives = ccp::drive::plan::plans_on_buses(
        &entries,
        platform.joints(),
        &plan::state_timeouts(&config, platform.joints()),
        config.rate_hz,
        &bus_joints,
    )?;
    if let Some(plans) = &drives {
        eprintln!(
            "sim-nodes: emulating {} {} drive(s)",
            plans.len(),
            plans[0].kind().name()
        );
    }
    let sim = Simulated {
        config: &config,
        pilot,
        drives: drives.as_deref(),
        fields,
        buses: grouped.then_some(buses),
        feet: platform.joints().iter().map(|j| j.foot).collect(),
        duration_ns,
    };
    match platform.is_exoskeleton() {
        true => node.serve_plant(HualexPlant::new(config.hualex, &body, &start), sim),
        false => node.serve_plant(KneePlant::new(config.knee, start.angle[0]), sim),
    }
}

/// The simulated side: the pilot, the plant's sensors and faults, the drives to emulate (if
/// any), and the bus to serve them on.
struct Simulated<'a> {
    config: &'a RunConfig,
    pilot: ccp::sim::pilot::Pilot,
    drives: Option<&'a [ccp::drive::DrivePlan]>,
    /// One field bus, or one per group (in `buses` order).
    fields: Vec<FieldBus>,
    /// The groups of a grouped `--bus` (`None`: one bus).
    buses: Option<Vec<plan::BusPlan>>,
    /// Each joint's foot (a shoe's frames go to the bus of its leg).
    feet: Vec<ccp::can::protocol::Foot>,
    duration_ns: u64,
}

/// Defaults, then `--config`, then the flags, validated.
fn configuration(args: &Args, platform: Platform) -> Result<RunConfig> {
    let mut c = match &args.config {
        Some(p) => {
            let input = read_artifact(p)?;
            RunConfig::parse(input.text()?)
                .map_err(|e| anyhow!(super::io::located(&input.name, &e)))?
        }
        None => RunConfig::default(),
    };
    c.bus = match platform {
        Platform::Knee => "sim:knee",
        Platform::Exoskeleton => "sim:hualex",
    }
    .into();
    let overrides = plan::Overrides {
        pilot: args.pilot.clone(),
        protocol: args.protocol.clone(),
        seed: args.seed,
        rate_hz: args.rate,
        ..plan::Overrides::default()
    };
    overrides.apply(&mut c)?;
    c.validate().map_err(|e| match &args.config {
        Some(p) => anyhow!("{}: {e}", p.display()),
        None => anyhow!("{e}"),
    })?;
    Ok(c)
}

/// The node process's settings, for its messages.
struct Node {
    spec: String,
    dt_ns: u64,
    wait_ns: u64,
    /// `--rt`.
    rt: bool,
}

impl Node {
    /// Serves `plant` behind the simulated nodes, or behind the simulated drives.
    fn serve_plant<P: Plant>(self, plant: P, s: Simulated) -> Result<()> {
        let (c, dt_ns) = (s.config, self.dt_ns);
        let sim = SimBus::new(plant, s.pilot, &c.sensors, dt_ns, c.seed).with_faults(&c.faults);
        if let Some(buses) = &s.buses {
            // One machine, one port per bus (`sim::split`), each bridged onto its field bus.
            let groups: Vec<Vec<usize>> = buses.iter().map(|b| b.joints.clone()).collect();
            let ports = ccp::sim::split::split(sim, &groups, &s.feet);
            let fields = s.fields.into_iter();
            return match s.drives {
                Some(plans) => {
                    let links = fields
                        .zip(ports)
                        .zip(buses)
                        .map(|((f, p), b)| {
                            let mine: Vec<_> = b.joints.iter().map(|&j| plans[j]).collect();
                            let emu =
                                DriveEmulator::new(p, &mine, &c.faults).with_joints(&b.joints);
                            (f, emu)
                        })
                        .collect();
                    self.serve(
                        Bridge::grouped(links, dt_ns, s.duration_ns)
                            .following()
                            .holding_start_up()
                            .answering(),
                    )
                }
                None => {
                    let links = fields.zip(ports).collect();
                    self.serve(Bridge::grouped(links, dt_ns, s.duration_ns))
                }
            };
        }
        let field = s.fields.into_iter().next().expect("one field bus");
        match s.drives {
            Some(plans) => {
                let emu = DriveEmulator::new(sim, plans, &c.faults);
                self.serve(
                    Bridge::new(field, emu, dt_ns, s.duration_ns)
                        .following()
                        .holding_start_up()
                        .answering(),
                )
            }
            None => self.serve(Bridge::new(field, sim, dt_ns, s.duration_ns)),
        }
    }

    fn serve<S: NodeSide>(self, mut bridge: Bridge<FieldBus, S>) -> Result<()> {
        let stop = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(sig, Arc::clone(&stop))
                .context("installing the signal handlers")?;
        }
        eprintln!(
            "sim-nodes: {} joint node(s) on {}, {} Hz; waiting for the controller's first frame",
            bridge.sim().joints(),
            self.spec,
            1e9 / self.dt_ns as f64
        );
        let mut clock = WallClock::new(0);
        if self.rt {
            for w in &ccp::rt::enter_realtime(80).warnings {
                super::warn(w);
            }
            clock = WallClock::new(ccp::runtime::clock::RT_SPIN_NS);
        }
        let end = match bridge.first_frame(&mut clock, &stop, self.wait_ns) {
            Ok(Some(end)) => end,
            Ok(None) => bridge.run(&mut clock, &stop),
            Err(e @ StartError::Closed) => bail!("{}: {e}", self.spec),
            Err(e @ StartError::Silent(_)) => bail!(
                "{}: {e} (start `ccp run --bus …` on the other end, or raise --wait)",
                self.spec
            ),
        };
        self.report(&bridge, end);
        Ok(())
    }

    fn report<S: NodeSide>(&self, bridge: &Bridge<FieldBus, S>, end: BridgeEnd) {
        let why = match end {
            BridgeEnd::Done => "end of the run",
            BridgeEnd::Signal => "interrupted",
            BridgeEnd::Closed => "the bus closed",
        };
        let c = bridge.counts();
        let malformed: u64 = bridge.links().iter().map(|(f, _)| f.malformed()).sum();
        let overflows: u64 = bridge.links().iter().map(|(_, s)| s.overflows()).sum();
        let unexpected: u64 = bridge.links().iter().map(|(_, s)| s.unexpected()).sum();
        eprintln!(
            "sim-nodes: {} ticks ({:.3} s), {why}; frames: {} in, {} out, {} tx full, {} tx errors, {} rx errors; nodes: {} unexpected frames, {} queue overflows; {} late ticks, {} held for the drives' start-up; {} malformed",
            c.ticks,
            c.ticks as f64 * self.dt_ns as f64 * 1e-9,
            c.frames_in,
            c.frames_out,
            c.tx_full,
            c.tx_errors,
            c.rx_errors,
            unexpected,
            overflows,
            c.late_ticks,
            c.held_ticks,
            malformed
        );
        for (field, _) in bridge.links() {
            eprintln!("link: {}", field.report());
        }
    }
}

/// What the report reads off the node side: the simulated nodes, or drives in front of them.
trait NodeSide: ccp::runtime::bridge::Side {
    fn joints(&self) -> usize;
    fn unexpected(&self) -> u64;
    fn overflows(&self) -> u64;
}

impl<P: Plant> NodeSide for SimBus<P> {
    fn joints(&self) -> usize {
        self.plant().joints()
    }
    fn unexpected(&self) -> u64 {
        self.unexpected_frames()
    }
    fn overflows(&self) -> u64 {
        self.rx_overflows()
    }
}

impl<P: Plant> NodeSide for DriveEmulator<SimBus<P>> {
    fn joints(&self) -> usize {
        self.nodes().plant().joints()
    }
    fn unexpected(&self) -> u64 {
        self.unexpected_frames()
    }
    fn overflows(&self) -> u64 {
        self.nodes().rx_overflows()
    }
}

impl<P: Plant> NodeSide for ccp::sim::split::NodePort<SimBus<P>> {
    fn joints(&self) -> usize {
        self.with_nodes(|n| n.plant().joints())
    }
    fn unexpected(&self) -> u64 {
        // The machine's count, once (the report sums the ports): the first port has it.
        match self.index() {
            0 => self.with_nodes(|n| n.unexpected_frames()),
            _ => 0,
        }
    }
    fn overflows(&self) -> u64 {
        let machine = match self.index() {
            0 => self.with_nodes(|n| n.rx_overflows()),
            _ => 0,
        };
        machine + ccp::sim::split::NodePort::overflows(self)
    }
}

impl<P: Plant> NodeSide for DriveEmulator<ccp::sim::split::NodePort<SimBus<P>>> {
    fn joints(&self) -> usize {
        self.nodes().with_nodes(|n| n.plant().joints())
    }
    fn unexpected(&self) -> u64 {
        self.unexpected_frames()
    }
    fn overflows(&self) -> u64 {
        self.nodes().overflows()
    }
}
