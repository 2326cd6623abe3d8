//! The library runtime (`ccp::runtime`) driven directly, without the command: a whole
//! `Runtime::step` — hand-off, tick, learning and logging — allocates nothing; the same set-up
//! run twice writes the same session; and the stop policy's effect on the wire (the ramp to
//! zero torque, the final zero command, the safe state held on a field bus) is read off the
//! frames the controller sent.

mod common;

use ccp::can::protocol::{Foot, Message, Mode};
use ccp::can::{Bus, BusError, Frame};
use ccp::control::controller::JointSetup;
use ccp::control::lowlevel::LowLevelParams;
use ccp::control::primitive::{Kind, Motion, MotionParams, Theta};
use ccp::control::safety::SafetyParams;
use ccp::dmp::{Dmp, DmpParams, Kernels};
use ccp::drive::plan::DriveEntry;
use ccp::drive::{DriveBus, DriveKind};
use ccp::runtime::stop::{StopCause, StopPolicy, SHUTDOWN_RAMP_NS};
use ccp::runtime::{Clock, End, LearnPlan, Runtime, Setup, SimClock, World};
use ccp::session::{self, schema, Header, Output, SessionWriter, WriterOptions};
use ccp::sim::bus::{SimHualexBus, SimKneeBus, Truth};
use ccp::sim::drives::DriveEmulator;
use ccp::sim::faults::{Fault, FaultSpec};
use ccp::sim::hualex::{HualexParams, HualexPlant};
use ccp::sim::knee::{KneeParams, KneePlant};
use ccp::sim::pilot::{CycleSpec, Layout, Pilot, PilotBody, Protocol};
use ccp::sim::sensors::SensorParams;
use common::counting::allocations as count;
use common::SharedBuf;

#[global_allocator]
static GLOBAL: common::counting::Counting = common::counting::Counting;

const DT_NS: u64 = 1_000_000;

/// A bus that keeps every frame the controller sent (room reserved up front: no allocation).
struct Recording<B> {
    inner: B,
    sent: Vec<(u64, Frame)>,
}

impl<B> Recording<B> {
    fn new(inner: B) -> Self {
        Self {
            inner,
            sent: Vec::with_capacity(200_000),
        }
    }
}

impl<B: Bus> Bus for Recording<B> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        self.inner.receive(now_ns, out)
    }
    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        if self.sent.len() < self.sent.capacity() {
            self.sent.push((now_ns, *frame));
        }
        self.inner.send(now_ns, frame)
    }
}

impl<B: World> World for Recording<B> {
    fn ground_truth(&self) -> Option<Truth> {
        self.inner.ground_truth()
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        self.inner.cycle_specs()
    }
    fn link(&self) -> Option<String> {
        self.inner.link()
    }
    fn prepare(&mut self, now_ns: u64) -> Option<(usize, ccp::drive::DriveFault)> {
        self.inner.prepare(now_ns)
    }
    fn shutdown(&mut self, now_ns: u64) {
        self.inner.shutdown(now_ns)
    }
}

/// A field bus on which no node answers (a real pilot behind it: no ground truth).
struct Silent;

impl Bus for Silent {
    fn receive(&mut self, _: u64, _: &mut [Frame]) -> Result<usize, BusError> {
        Ok(0)
    }
    fn send(&mut self, _: u64, _: &Frame) -> Result<(), BusError> {
        Ok(())
    }
}

impl World for Silent {
    fn ground_truth(&self) -> Option<Truth> {
        None
    }
    fn cycle_specs(&self) -> &[CycleSpec] {
        &[]
    }
    fn link(&self) -> Option<String> {
        None
    }
}

fn dmp(seed: usize, period_s: f64) -> Dmp {
    let w: Vec<f64> = (0..25).map(|i| (i as f64 + seed as f64).sin()).collect();
    Dmp::new(
        DmpParams::default(),
        Kernels::paper(25, 2.0).unwrap(),
        w,
        0.2,
        0.2,
        period_s,
    )
    .unwrap()
}

fn joints(names: &[&str], period_s: f64) -> Vec<JointSetup> {
    let theta = Theta {
        c_k: 1.0,
        c_d: 0.2,
        k_p: 20.0,
        k_d: 0.5,
    };
    names
        .iter()
        .enumerate()
        .map(|(j, name)| {
            let hip = name.ends_with("hip");
            JointSetup {
                name: (*name).into(),
                motion: Motion::new(Kind::Ccp(theta), dmp(j, period_s), MotionParams::default())
                    .unwrap(),
                low_level: if hip {
                    LowLevelParams::hip()
                } else {
                    LowLevelParams::default()
                },
                safety: if hip {
                    SafetyParams::hip()
                } else {
                    SafetyParams::default()
                },
                foot: if name.starts_with("right") {
                    Foot::Right
                } else {
                    Foot::Left
                },
            }
        })
        .collect()
}

fn header(names: &[&str], learning: bool) -> Header {
    let mut h = Header::new(names, "()");
    h.pilot_truth = true;
    h.can_frames = true;
    h.json_channels.push(session::JsonChannel::new(
        schema::SAFETY_EVENT_TOPIC,
        &schema::SAFETY_EVENT,
    ));
    if learning {
        h.json_channels.push(session::JsonChannel::new(
            schema::CCP_ROLLOUT_TOPIC,
            &schema::CCP_ROLLOUT,
        ));
        h.json_channels.push(session::JsonChannel::new(
            schema::CCP_UPDATE_TOPIC,
            &schema::CCP_UPDATE,
        ));
    }
    h
}

const EXO: [&str; 4] = ["left_hip", "left_knee", "right_hip", "right_knee"];

/// The exoskeleton walking `walk` with pilot C, learning online, every frame logged.
fn exoskeleton(walk: &str, buf: SharedBuf) -> (Runtime<SimHualexBus, SimClock>, SessionWriter) {
    let body = PilotBody::parse("C").unwrap();
    let protocol = Protocol::walk(walk, body.leg_length_m()).unwrap();
    let period = protocol.cycles[0].period_s;
    let duration_ns = Some((protocol.duration_s() * 1e9).round() as u64);
    let pilot = Pilot::new(protocol, Layout::TwoLegs).unwrap();
    let plant = HualexPlant::new(HualexParams::default(), &body, &pilot.sample(0.0));
    let bus = SimHualexBus::new(plant, pilot, &SensorParams::default(), DT_NS, 3);
    let (writer, sink) = SessionWriter::create(
        &header(&EXO, true),
        Output::Stream(Box::new(buf)),
        WriterOptions::default(),
    )
    .unwrap();
    let learning = LearnPlan {
        params: ccp::config::RunConfig::default().learning,
        explorations: vec![None; 4],
        explore_only: false,
    };
    let setup = Setup {
        bus,
        joints: joints(&EXO, period),
        sink,
        dt_ns: DT_NS,
        seed: 7,
        log_can: true,
        learning: Some(learning),
        period_s: period,
        duration_ns,
    };
    (Runtime::new(setup, SimClock).unwrap(), writer)
}

/// The knee walking paper-sine, every frame the controller sends kept.
fn knee(buf: SharedBuf) -> (Runtime<Recording<SimKneeBus>, SimClock>, SessionWriter) {
    let pilot = Pilot::new(Protocol::paper_sine(), Layout::Knee).unwrap();
    let duration_ns = Some((pilot.duration_s() * 1e9).round() as u64);
    let plant = KneePlant::new(KneeParams::default(), pilot.sample(0.0).angle[0]);
    let bus = SimKneeBus::new(plant, pilot, &SensorParams::default(), DT_NS, 1);
    knee_over(bus, duration_ns, buf)
}

/// The knee's controller over `bus` for `duration_ns` (`None`: until a signal), every frame it
/// sends kept.
fn knee_over<B: World>(
    bus: B,
    duration_ns: Option<u64>,
    buf: SharedBuf,
) -> (Runtime<Recording<B>, SimClock>, SessionWriter) {
    let (writer, sink) = SessionWriter::create(
        &header(&["knee"], false),
        Output::Stream(Box::new(buf)),
        WriterOptions::default(),
    )
    .unwrap();
    let setup = Setup {
        bus: Recording::new(bus),
        joints: joints(&["knee"], 1.1),
        sink,
        dt_ns: DT_NS,
        seed: 1,
        log_can: false,
        learning: None,
        period_s: 1.1,
        duration_ns,
    };
    (Runtime::new(setup, SimClock).unwrap(), writer)
}

/// Starts `rt`, steps it 10 times (the warm-up may allocate), then runs it to its end:
/// (its steps, the allocations after the warm-up).
fn run_to_end_counting<W: World, C: Clock>(rt: &mut Runtime<W, C>) -> (u64, usize) {
    rt.start();
    for _ in 0..10 {
        assert_eq!(rt.step(0), None);
    }
    let before = count();
    let mut steps = 10u64;
    while rt.step(0).is_none() {
        steps += 1;
    }
    (steps, count() - before)
}

#[test]
fn a_whole_runtime_step_with_learning_and_logging_does_not_allocate() {
    let (mut rt, writer) = exoskeleton("free*4,fast*2", SharedBuf::default());
    let (steps, allocations) = run_to_end_counting(&mut rt);
    assert_eq!(
        allocations, 0,
        "allocations in {steps} runtime steps (tick, learning, logging, summary)"
    );
    assert_eq!(rt.ended(), Some(End::Completed));
    // Learning ran: every joint finished roll-outs and at least one update.
    for l in rt.learning().learners() {
        assert!(!l.history().is_empty(), "no update: {:?}", l.evaluations());
    }
    let refits: u32 = (0..4).map(|j| rt.controller().motion(j).refits()).sum();
    assert!(refits >= 8, "refits: {refits}");
    let stats = writer.finish().unwrap();
    assert_eq!(stats.dropped.total(), 0);
}

#[test]
fn the_same_setup_run_twice_writes_the_same_session() {
    let run = || {
        let buf = SharedBuf::default();
        let (mut rt, writer) = exoskeleton("free*2", buf.clone());
        let end = rt.run(&Default::default(), |_| {});
        assert_eq!(end, End::Completed);
        writer.finish().unwrap();
        let theta = rt.params_file().to_ron();
        let bytes = buf.bytes();
        (bytes, theta)
    };
    let (a, theta_a) = run();
    let (b, theta_b) = run();
    assert!(a.len() > 100_000, "session of {} bytes", a.len());
    assert!(
        a == b,
        "two runs of the same set-up wrote different sessions"
    );
    assert_eq!(theta_a, theta_b);
}

/// The command torque the knee's node was sent in each frame from `from_ns` on, with its mode.
fn commands(sent: &[(u64, Frame)], from_ns: u64) -> Vec<(u64, Mode, f64)> {
    sent.iter()
        .filter(|(t, _)| *t >= from_ns)
        .filter_map(|(t, f)| match ccp::can::decode(f) {
            Ok(Message::Command(c)) => Some((*t, c.mode, c.torque_nm)),
            _ => None,
        })
        .collect()
}

fn inner<B>(rt: &Runtime<Recording<B>, SimClock>) -> &Recording<B>
where
    Recording<B>: World,
{
    rt.controller().bus().inner()
}

#[test]
fn a_signal_ramps_the_commanded_torque_to_zero_then_disables_the_motor() {
    let (mut rt, writer) = knee(SharedBuf::default());
    rt.start();
    let signal_at = 2_000u64;
    for _ in 0..signal_at {
        assert_eq!(rt.step(0), None);
    }
    let mut end = None;
    let mut steps = 0;
    while end.is_none() {
        end = rt.step(1);
        steps += 1;
    }
    assert_eq!(end, Some(End::Stopped(StopCause::Signal)));
    let ramp_ticks = SHUTDOWN_RAMP_NS / DT_NS;
    assert_eq!(steps, ramp_ticks + 1, "ramp ticks, then the zero command");
    let t0 = signal_at * DT_NS;
    let cmds = commands(&inner(&rt).sent, t0);
    let (last_t, last_mode, last_tau) = *cmds.last().unwrap();
    assert_eq!(last_mode, Mode::Disabled);
    assert_eq!(last_tau, 0.0);
    assert_eq!(last_t, t0 + SHUTDOWN_RAMP_NS);
    // The same run without the signal: at the ramp's first ticks the plant is still where the
    // twin's is, so the command is the twin's scaled by 1 − elapsed / ramp (to a wire LSB);
    // later the two part, and the command stays inside the scaled envelope of the twin's.
    let (mut twin, twin_writer) = knee(SharedBuf::default());
    twin.start();
    for _ in 0..signal_at + ramp_ticks {
        twin.step(0);
    }
    let free = commands(&inner(&twin).sent, t0);
    let lsb = ccp::can::protocol::TORQUE_LSB_NM;
    for i in 0..2 {
        let scale = 1.0 - i as f64 * DT_NS as f64 / SHUTDOWN_RAMP_NS as f64;
        assert_eq!(cmds[i].0, free[i].0);
        assert!(
            (cmds[i].2 - scale * free[i].2).abs() <= lsb,
            "tick {i} of the ramp: {} vs {scale} × {}",
            cmds[i].2,
            free[i].2
        );
    }
    // The ramp scales the low level's torque (which feedback may raise as the plant parts from
    // the twin's): the command stays inside the scaled torque limit all along.
    let limit = LowLevelParams::default().torque_limit_nm;
    for (t, mode, tau) in &cmds[..cmds.len() - 1] {
        assert_eq!(*mode, Mode::Torque);
        let scale = 1.0 - (t - t0) as f64 / SHUTDOWN_RAMP_NS as f64;
        assert!(
            tau.abs() <= scale * limit + lsb,
            "t {t}: |τ| {tau} above the ramp's {}",
            scale * limit
        );
    }
    assert!(
        cmds[0].2.abs() > 1.0,
        "the torque at the signal {}",
        cmds[0].2
    );
    twin_writer.finish().unwrap();
    let stats = writer.finish().unwrap();
    assert_eq!(stats.dropped.total(), 0);
}

#[test]
fn a_second_signal_disables_the_motor_at_once() {
    let (mut rt, writer) = knee(SharedBuf::default());
    rt.start();
    for _ in 0..1_000 {
        rt.step(0);
    }
    assert_eq!(rt.step(1), None);
    assert_eq!(rt.step(1), None);
    assert_eq!(rt.step(2), Some(End::Stopped(StopCause::Signal)));
    let t = 1_002 * DT_NS;
    let cmds = commands(&inner(&rt).sent, t);
    assert_eq!(cmds, vec![(t, Mode::Disabled, 0.0)]);
    assert_eq!(rt.step(0), Some(End::Stopped(StopCause::Signal)), "ended");
    writer.finish().unwrap();
}

#[test]
fn a_field_run_holds_the_safe_state_then_stops_with_the_zero_command() {
    let (rt, writer) = knee_over(Silent, None, SharedBuf::default());
    let hold_ns = 50 * DT_NS;
    let mut rt = rt.with_stop_policy(StopPolicy::with_times(true, SHUTDOWN_RAMP_NS, hold_ns));
    let end = rt.run(&Default::default(), |_| {});
    assert_eq!(end, End::SafeHeld);
    let (latched, reason) = rt.controller().safe_reason().expect("the watchdog latched");
    assert!(
        reason.to_string().contains("silent") || reason.to_string().contains("watchdog"),
        "{reason}"
    );
    let cmds = commands(&inner(&rt).sent, 0);
    let (t_end, mode, tau) = *cmds.last().unwrap();
    assert_eq!((mode, tau), (Mode::Disabled, 0.0));
    assert_eq!(
        t_end,
        latched + hold_ns,
        "stopped after exactly the hold time"
    );
    // While held, the node got motor-off (a node never heard from gets no torque, whatever
    // the configured safe state), never a torque.
    let held: Vec<_> = cmds
        .iter()
        .filter(|(t, _, _)| *t > latched && *t < t_end)
        .collect();
    assert!(held.len() >= 40, "{} commands while held", held.len());
    assert!(
        held.iter()
            .all(|(_, m, tau)| *m == Mode::Disabled && *tau == 0.0),
        "{held:?}"
    );
    writer.finish().unwrap();
}

// ---------------------------------------------------------------------------------------------
// Commercial drives (`drive::host`) in front of the simulated knee (`sim::drives`)

type DriveKnee = DriveBus<DriveEmulator<SimKneeBus>>;

/// The knee walking paper-sine behind simulated drives of `kind` (the uniform `--drive` set-up,
/// with its pilot sensors), with `faults`, started up; every frame the controller sends kept.
fn knee_drive(
    kind: DriveKind,
    faults: &[FaultSpec],
) -> (Runtime<Recording<DriveKnee>, SimClock>, SessionWriter) {
    let pilot = Pilot::new(Protocol::paper_sine(), Layout::Knee).unwrap();
    let duration_ns = Some((pilot.duration_s() * 1e9).round() as u64);
    let plant = KneePlant::new(KneeParams::default(), pilot.sample(0.0).angle[0]);
    let sim = SimKneeBus::new(plant, pilot, &SensorParams::default(), DT_NS, 1).with_faults(faults);
    // The pilot's sensors beside the drives, as `--drive` sets them up.
    let knee = &ccp::platform::Platform::Knee.joints()[0];
    let sensors = if kind == DriveKind::AkMit {
        "node"
    } else {
        "dbc"
    };
    let plans = [DriveEntry::uniform(kind, 0)
        .with_pilot_sensors(sensors, 0, knee)
        .unwrap()
        .plan("drives.knee", 1000.0, 0.02)
        .unwrap()];
    let mut bus = DriveBus::new(DriveEmulator::new(sim, &plans, faults), &plans).unwrap();
    bus.start_up(&mut SimClock, 1_000_000_000).unwrap();
    knee_over(bus, duration_ns, SharedBuf::default())
}

#[test]
fn the_knee_walks_behind_each_simulated_drive_and_a_tick_with_a_drive_does_not_allocate() {
    for kind in [DriveKind::AkMit, DriveKind::Cia402] {
        let (mut rt, writer) = knee_drive(kind, &[]);
        let (steps, allocations) = run_to_end_counting(&mut rt);
        assert_eq!(
            allocations, 0,
            "{kind:?}: allocations in {steps} runtime steps over a drive"
        );
        assert_eq!(rt.ended(), Some(End::Completed), "{kind:?}");
        assert_eq!(rt.controller().safe_reason(), None, "{kind:?}");
        let rec = rt.controller().bus().inner();
        let drives = &rec.inner;
        let c = drives.counts();
        // One reply per tick (the first tick's command is answered at the second), and the
        // few of the start-up.
        assert!(
            c.replies + 2 >= steps && c.replies <= steps + 10,
            "{kind:?}: {c:?}, {steps} steps"
        );
        assert_eq!(
            (c.bad, c.unclaimed, c.tx_errors),
            (0, 0, 0),
            "{kind:?}: {c:?}"
        );
        // The drive applied the controller's torque to the plant: commanded and applied agree.
        let truth = rec.ground_truth().unwrap();
        let sent = rec
            .sent
            .iter()
            .rev()
            .find_map(|(_, f)| match ccp::can::protocol::decode(f) {
                Ok(Message::Command(c)) if c.mode == Mode::Torque => Some(c.torque_nm),
                _ => None,
            });
        assert!(
            sent.is_some_and(|t| t != 0.0),
            "{kind:?}: no torque command"
        );
        assert!(truth.t_ns > 9_000_000_000, "{kind:?}: {}", truth.t_ns);
        drop(writer);
    }
}

#[test]
fn a_drive_error_code_an_emcy_and_a_silent_drive_reach_the_safe_state_within_two_periods() {
    let error = |code| FaultSpec {
        at_s: 1.0,
        fault: Fault::DriveError { joint: 0, code },
    };
    let silence = FaultSpec {
        at_s: 1.0,
        fault: Fault::Silence {
            joint: 0,
            duration_s: 0.5,
        },
    };
    let cases = [
        (DriveKind::AkMit, error(2), "drive_error", 1_000_000_000),
        (
            DriveKind::Cia402,
            error(0x4310),
            "drive_emcy",
            1_000_000_000,
        ),
        (DriveKind::AkMit, silence, "drive_timeout", 1_020_000_000),
        (DriveKind::Cia402, silence, "drive_timeout", 1_020_000_000),
    ];
    for (kind, fault, expect, from_ns) in cases {
        let (mut rt, _writer) = knee_drive(kind, &[fault]);
        rt.start();
        while rt.step(0).is_none() && rt.controller().safe_reason().is_none() {}
        let (t, reason) = rt.controller().safe_reason().expect("a safe state");
        assert_eq!(reason.kind(), expect, "{kind:?}: {reason}");
        assert_eq!(reason.joint(), Some(0));
        // The fault shows in the replies of the tick after it (≤ 1 period), the latch is in
        // the tick that reads them, before its command: within 2 periods of the fault.
        assert!(
            t >= from_ns && t <= from_ns + 2 * DT_NS,
            "{kind:?} {expect}: latched at {t} ns"
        );
        // The next command the controller sent is the safe state's.
        let next = rt
            .controller()
            .bus()
            .inner()
            .sent
            .iter()
            .find_map(|(at, f)| match ccp::can::protocol::decode(f) {
                Ok(Message::Command(c)) if *at >= t => Some(c.mode),
                _ => None,
            });
        assert_eq!(next, Some(Mode::SafeDamping), "{kind:?} {expect}");
    }
}

/// The soft start with a drive: from the first tick at which the drive answers, the commanded
/// torque ramps in over `safety.ramp_in_s` (0.2 s): |τ| ≤ ramp · the low level's 60 N·m
/// limit, and after the ramp the torque reaches well beyond what the ramp's first ticks allow.
#[test]
fn the_torque_ramps_in_over_ramp_in_s_once_the_drive_answers() {
    let limit = ccp::control::lowlevel::LowLevelParams::default().torque_limit_nm;
    let ramp_s = ccp::control::safety::SafetyParams::default().ramp_in_s;
    for kind in [DriveKind::AkMit, DriveKind::Cia402] {
        let (mut rt, _writer) = knee_drive(kind, &[]);
        rt.start();
        for _ in 0..1000 {
            assert_eq!(rt.step(0), None);
        }
        let torques: Vec<(u64, f64)> = rt
            .controller()
            .bus()
            .inner()
            .sent
            .iter()
            .filter_map(|(at, f)| match ccp::can::protocol::decode(f) {
                Ok(Message::Command(c)) if c.mode == Mode::Torque => Some((*at, c.torque_nm)),
                _ => None,
            })
            .collect();
        let t0 = torques[0].0;
        let mut late_max = 0.0f64;
        for &(t, tau) in &torques {
            let ramp = ((t - t0) as f64 * 1e-9 + 1e-3) / ramp_s;
            if ramp < 1.0 {
                assert!(
                    tau.abs() <= ramp * limit + 0.01,
                    "{kind:?}: {tau} N·m at {} ms into the ramp",
                    (t - t0) / 1_000_000
                );
            } else {
                late_max = late_max.max(tau.abs());
            }
        }
        assert!(
            late_max > 0.05 * limit * 2.0,
            "{kind:?}: the torque never grew past the ramp's first 10 ms ({late_max} N·m)"
        );
    }
}

/// The exoskeleton walking `walk` behind four simulated AK drives (the uniform `--drive ak-mit`
/// set-up with node sensors), on one bus or on one bus per leg (`SplitWorld` over two drive
/// buses, each over its port of the one machine), with `faults`; the session goes to `buf`.
fn exo_drives<W: World>(
    bus: W,
    walk_s: f64,
    buf: SharedBuf,
) -> (Runtime<W, SimClock>, SessionWriter) {
    let (writer, sink) = SessionWriter::create(
        &header(&EXO, false),
        Output::Stream(Box::new(buf)),
        WriterOptions::default(),
    )
    .unwrap();
    let setup = Setup {
        bus,
        joints: joints(&EXO, 1.1),
        sink,
        dt_ns: DT_NS,
        seed: 3,
        log_can: false,
        learning: None,
        period_s: 1.1,
        duration_ns: Some((walk_s * 1e9).round() as u64),
    };
    (Runtime::new(setup, SimClock).unwrap(), writer)
}

fn exo_machine(faults: &[FaultSpec]) -> (SimHualexBus, Vec<ccp::drive::DrivePlan>, f64) {
    let body = PilotBody::parse("C").unwrap();
    let protocol = Protocol::walk("free*2", body.leg_length_m()).unwrap();
    let walk_s = protocol.duration_s();
    let pilot = Pilot::new(protocol, Layout::TwoLegs).unwrap();
    let plant = HualexPlant::new(HualexParams::default(), &body, &pilot.sample(0.0));
    let sim =
        SimHualexBus::new(plant, pilot, &SensorParams::default(), DT_NS, 3).with_faults(faults);
    let joints = ccp::platform::Platform::Exoskeleton.joints();
    let plans = joints
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            DriveEntry::uniform(DriveKind::AkMit, j)
                .with_pilot_sensors("node", j, joint)
                .unwrap()
                .plan_for("drives", 1000.0, 0.02, joint)
                .unwrap()
        })
        .collect();
    (sim, plans, walk_s)
}

type LegBus = DriveBus<DriveEmulator<ccp::sim::split::NodePort<SimHualexBus>>>;

/// One drive bus per leg over the ports of one machine, started up, as `SplitWorld`.
fn two_legs(faults: &[FaultSpec]) -> (ccp::runtime::world::SplitWorld<LegBus>, f64) {
    let (sim, plans, walk_s) = exo_machine(faults);
    let feet = [Foot::Left, Foot::Left, Foot::Right, Foot::Right];
    let groups = [vec![0, 1], vec![2, 3]];
    let ports = ccp::sim::split::split_world(sim, &groups, &feet);
    let inner = ports
        .into_iter()
        .zip(&groups)
        .zip(["left", "right"])
        .map(|((port, g), name)| {
            let mine: Vec<_> = g.iter().map(|&j| plans[j]).collect();
            let emu = DriveEmulator::new(port, &mine, faults).with_joints(g);
            let mut bus = DriveBus::new(emu, &mine).unwrap().with_joints(g).unwrap();
            bus.start_up(&mut SimClock, 1_000_000_000).unwrap();
            (name.to_string(), bus, g.clone())
        })
        .collect();
    let split = ccp::can::split::SplitBus::new(inner, 4).unwrap();
    (ccp::runtime::world::SplitWorld::new(split), walk_s)
}

#[test]
fn the_exoskeleton_on_one_bus_per_leg_walks_as_on_one_bus_and_a_tick_does_not_allocate() {
    // One bus with the four drives.
    let one = SharedBuf::default();
    let (sim, plans, walk_s) = exo_machine(&[]);
    let mut bus = DriveBus::new(DriveEmulator::new(sim, &plans, &[]), &plans).unwrap();
    bus.start_up(&mut SimClock, 1_000_000_000).unwrap();
    let (mut rt, writer) = exo_drives(bus, walk_s, one.clone());
    assert_eq!(rt.run(&Default::default(), |_| {}), End::Completed);
    assert_eq!(rt.controller().safe_reason(), None);
    writer.finish().unwrap();
    // One bus per leg: the same ticks, commands and states, frame for frame.
    let two = SharedBuf::default();
    let (split, walk_s) = two_legs(&[]);
    let (mut rt, writer) = exo_drives(split, walk_s, two.clone());
    let (steps, allocations) = run_to_end_counting(&mut rt);
    assert_eq!(
        allocations, 0,
        "allocations in {steps} steps over two buses"
    );
    assert_eq!(rt.ended(), Some(End::Completed));
    assert_eq!(rt.controller().safe_reason(), None);
    let world = rt.controller().bus().inner();
    for (k, (name, b)) in world.split().buses().enumerate() {
        let c = b.counts();
        assert!(
            c.replies + 4 >= 2 * steps,
            "bus {name}: {c:?} in {steps} steps"
        );
        assert_eq!(
            (c.bad, c.unclaimed, c.unexpected_commands),
            (0, 0, 0),
            "bus {name}: {c:?}"
        );
        assert_eq!(b.joints(), [2 * k as u8, 2 * k as u8 + 1]);
    }
    let link = world.link().unwrap();
    assert!(
        link.starts_with("bus left: ") && link.contains(" | bus right: "),
        "{link}"
    );
    writer.finish().unwrap();
    assert!(one.bytes().len() > 100_000);
    // Every bus's simulated drives hand their torques to the one machine before either bus
    // reads it (`Bus::stage`, called by `SplitWorld::prepare`), so that it steps with both
    // legs' commands of the tick, as on one bus: the same states, bit for bit. (Without it
    // the right leg's torques reached the machine a tick late: 0.0115 rad apart at most.)
    use ccp::session::{records, Decoded, Record};
    let states = |b: &[u8]| -> Vec<(u64, u64, usize, u32, f64)> {
        records(b)
            .filter_map(|r| match r.unwrap() {
                Decoded::Record(Record::JointState(s)) => {
                    Some((s.t_ns, s.seq, s.joint as usize, s.cycle, s.theta_e_rad))
                }
                _ => None,
            })
            .collect()
    };
    let (a, b) = (states(&one.bytes()), states(&two.bytes()));
    assert_eq!(a.len(), b.len());
    assert!(
        a.len() as u64 >= 4 * (steps - 2),
        "{} joint states in {steps} steps",
        a.len()
    );
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            (x.0, x.1, x.2, x.3, x.4.to_bits()),
            (y.0, y.1, y.2, y.3, y.4.to_bits()),
            "tick, joint, cycle or angle"
        );
    }
}

#[test]
fn a_drive_fault_on_one_leg_s_bus_puts_the_whole_exoskeleton_in_the_safe_state() {
    // (fault, event kind, joint, from when it must latch: the fault, or the 20 ms timeout after a
    // silence; within 2 periods of that)
    for (fault, kind, joint, from_ns) in [
        (
            Fault::DriveError { joint: 3, code: 2 },
            "drive_error",
            3,
            1_000_000_000,
        ),
        (
            Fault::Silence {
                joint: 2,
                duration_s: 0.5,
            },
            "drive_timeout",
            2,
            1_020_000_000,
        ),
    ] {
        let spec = FaultSpec { at_s: 1.0, fault };
        let (split, walk_s) = two_legs(&[spec]);
        let (mut rt, _writer) = exo_drives(Recording::new(split), walk_s, SharedBuf::default());
        rt.start();
        while rt.step(0).is_none() && rt.controller().safe_reason().is_none() {}
        let (t, reason) = rt.controller().safe_reason().expect("a safe state");
        assert_eq!(
            (reason.kind(), reason.joint()),
            (kind, Some(joint)),
            "{reason}"
        );
        assert!(
            (from_ns..=from_ns + 2 * DT_NS).contains(&t),
            "{kind}: latched at {t} ns"
        );
        // Every joint, on both buses, is in the safe state from then on: each of the four
        // joints' next commands (routed to its own bus) are the safe state's.
        for _ in 0..3 {
            rt.step(0);
        }
        let rec = rt.controller().bus().inner();
        for j in 0..4u8 {
            let mode =
                rec.sent
                    .iter()
                    .rev()
                    .find_map(|(_, f)| match ccp::can::protocol::decode(f) {
                        Ok(Message::Command(c)) if c.joint.index() == j => Some(c.mode),
                        _ => None,
                    });
            assert_eq!(mode, Some(Mode::SafeDamping), "{kind}: joint {j}");
        }
        for (name, b) in rec.inner.split().buses() {
            assert!(b.counts().replies > 0, "bus {name}");
            assert_eq!(b.counts().unexpected_commands, 0, "bus {name}");
        }
        assert!(rt.controller().safe_reason().is_some());
    }
}
