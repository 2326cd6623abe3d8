//! The runtime: the control loop of `ccp run` as a library type, the same over a simulated bus
//! and over a field bus.
//!
//! The shape follows copper-rs: the algorithms are plain code (`dmp`, `control`, `learn`), the
//! controller is a thin task around them (`control::controller::Controller`), and the [`Runtime`]
//! owns the loop and its lifecycle — the tick, the hand-off of Θ from each joint's learner into
//! its primitive, the [stop policy](stop), the [logger] that turns a tick into session
//! records, and the [summary]. The clock is injected ([`clock::SimClock`],
//! [`clock::WallClock`]), and so are the signals (a counter the command's signal thread
//! increments), so the whole loop runs deterministically in tests. The command (`ccp run`)
//! only reads files, builds the validated plan, opens the bus and the session, and calls
//! [`Runtime::run`].
//!
//! One tick ([`Runtime::step`]), in order:
//! 1. the stop policy decides (a signal or a failed writer starts the 100 ms torque ramp; at
//!    its end, or at a second signal, the zero command ends the run);
//! 2. with the wall clock, the tick waits for its absolute deadline;
//! 3. each learner hands its Θ for this tick to its joint's primitive;
//! 4. the controller ticks: frames in, motion hierarchy, low level, supervisor, frames out;
//! 5. the learners take the tick's costs (at a heel strike: roll-out and update, as events);
//! 6. the tick is logged (joint states, heel strikes, pilot truth, CAN frames) and summed;
//! 7. a newly latched safe state is logged; a field run ends after holding it;
//! 8. with the wall clock, the tick's timing is recorded (and each second logged).
//!
//! [`Runtime::step`] allocates nothing (`tests/alloc.rs`): every buffer is sized in
//! [`Runtime::new`].

pub mod bridge;
pub mod clock;
pub mod learning;
pub mod logger;
pub mod plan;
pub mod stop;
pub mod summary;
pub mod world;

pub use clock::{Clock, SimClock, WallClock};
pub use learning::{LearnPlan, Learning};
pub use logger::Logger;
pub use stop::{StopCause, StopPolicy};
pub use summary::{RunSummary, SummaryText};
pub use world::World;

use crate::control::controller::{Controller, JointSetup};
use crate::control::safety::{SafeReason, SafeState};
use crate::control::tap::Tap;
use crate::rt::Timing;
use crate::session::SessionSink;
use std::sync::atomic::{AtomicUsize, Ordering};
use stop::Before;

/// Everything a run needs, validated: the bus (and the world behind it), the joints, the
/// session's queues and the loop's settings.
pub struct Setup<W: World> {
    /// The bus, simulated or field.
    pub bus: W,
    /// Per joint: name, motion hierarchy, low level, safety, foot.
    pub joints: Vec<JointSetup>,
    /// The session writer's queues.
    pub sink: SessionSink,
    /// The control period, ns.
    pub dt_ns: u64,
    /// Seed of the learners' exploration (each joint's is derived from it).
    pub seed: u64,
    /// Record every CAN frame (`--log-can`).
    pub log_can: bool,
    /// Online learning (`--learn`, `--explore`), else `None`.
    pub learning: Option<LearnPlan>,
    /// The first gait cycle's expected period, s (the learners' start).
    pub period_s: f64,
    /// How long to run, ns (`None`: until a signal).
    pub duration_ns: Option<u64>,
}

/// Why the runtime could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RuntimeError {
    /// The controller refused its joints.
    #[error(transparent)]
    Controller(#[from] crate::control::controller::ControllerError),
    /// A joint's kept exploration does not fit the configuration.
    #[error(transparent)]
    Resume(#[from] learning::ResumeError),
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// Every tick ran (the protocol's end, or `--duration`).
    Completed,
    /// A controlled stop ended it early (a signal, or the session writer failed).
    Stopped(StopCause),
    /// A field run held the latched safe state for its hold time.
    SafeHeld,
}

/// The control loop over `W`, timed by `C`.
pub struct Runtime<W: World, C: Clock> {
    controller: Controller<Tap<W>>,
    learning: Learning,
    logger: Logger,
    summary: RunSummary,
    stop: StopPolicy,
    clock: C,
    /// The wall-clock loop's timing over the whole run, and over the current second.
    timing: Option<(Timing, Timing)>,
    dt_ns: u64,
    /// The last tick's index (the run has `ticks + 1` ticks).
    ticks: u64,
    start_ns: u64,
    /// The next tick's index.
    k: u64,
    ended: Option<End>,
    write_failed_at: Option<u64>,
}

impl<W: World, C: Clock> Runtime<W, C> {
    /// Builds the controller and the learners; allocates everything the loop will need.
    pub fn new(setup: Setup<W>, clock: C) -> Result<Self, RuntimeError> {
        let Setup {
            bus,
            joints,
            sink,
            dt_ns,
            seed,
            log_can,
            learning,
            period_s,
            duration_ns,
        } = setup;
        let wall = clock.is_wall();
        let learning = match &learning {
            Some(plan) => Learning::new(plan, &joints, dt_ns, period_s, seed, duration_ns)?,
            None => Learning::off(),
        };
        let field = bus.is_field();
        let cycles = bus.cycle_specs().len() + 2;
        let mut bus = bus;
        // A drive layer records its own wire (the drives' frames) for --log-can.
        let wire = log_can && bus.log_wire();
        let controller = Controller::new(Tap::new(bus, log_can && !wire).timed(wall), joints)
            .map_err(RuntimeError::Controller)?;
        // Until a signal: as many ticks as a u64 of nanoseconds holds.
        let ticks = duration_ns.unwrap_or(u64::MAX - dt_ns) / dt_ns;
        Ok(Self {
            controller,
            learning,
            logger: Logger::new(sink, wall),
            summary: RunSummary::with_cycles(cycles),
            stop: StopPolicy::new(field),
            clock,
            timing: wall.then(|| (Timing::new(), Timing::new())),
            dt_ns,
            ticks,
            start_ns: 0,
            k: 0,
            ended: None,
            write_failed_at: None,
        })
    }

    /// Replaces the stop policy (tests: shorter ramp or hold times).
    pub fn with_stop_policy(mut self, stop: StopPolicy) -> Self {
        self.stop = stop;
        self
    }

    /// Starts the clock: tick k is due at start + k·period.
    pub fn start(&mut self) {
        self.start_ns = self.clock.now_ns();
    }

    /// Runs the loop to its end: `signals` counts Ctrl-C / SIGTERM, `progress` hears the tick
    /// index every 1024 ticks.
    pub fn run(&mut self, signals: &AtomicUsize, mut progress: impl FnMut(u64)) -> End {
        self.start();
        loop {
            let k = self.k;
            if let Some(end) = self.step(signals.load(Ordering::Relaxed)) {
                return end;
            }
            if k.is_multiple_of(1024) {
                progress(k);
            }
        }
    }

    /// One tick (see the module's documentation), given how many signals have arrived; the
    /// run's end once it has ended.
    pub fn step(&mut self, signals: usize) -> Option<End> {
        if let Some(end) = self.ended {
            return Some(end);
        }
        if self.k > self.ticks {
            return self.end(self.ticks * self.dt_ns, End::Completed);
        }
        let t_ns = self.k * self.dt_ns;
        let wall = self.clock.is_wall();
        let b = self
            .stop
            .before_tick(t_ns, signals, self.logger.writer_failed());
        match b.started {
            Some(StopCause::Signal) => self.logger.safety(t_ns, &SafeReason::Signal, "ramp_down"),
            Some(StopCause::WriteFailed) => self.write_failed_at = Some(t_ns),
            None => {}
        }
        match b.action {
            Before::Zero => {
                let cause = self.stop.stopping().map_or(StopCause::Signal, |(_, c)| c);
                return self.end(t_ns, End::Stopped(cause));
            }
            Before::Tick {
                torque_scale: Some(s),
            } => self.controller.set_torque_scale(s),
            Before::Tick { torque_scale: None } => {}
        }
        let deadline = self.start_ns + t_ns;
        if wall {
            self.clock.wait_until(deadline);
        }
        let woke = if wall { self.clock.now_ns() } else { 0 };
        self.learning.hand_off(&mut self.controller);
        if let Some((joint, fault)) = self.controller.bus_mut().inner_mut().prepare(t_ns) {
            self.controller
                .latch(t_ns, SafeReason::Drive { joint, fault });
        }
        let report = self.controller.tick(t_ns);
        self.learning.after_tick(&report, &mut self.logger);
        let truth = self.controller.bus().inner().ground_truth();
        self.logger.tick(&report, truth.as_ref());
        self.logger.frames(self.controller.bus_mut());
        self.logger
            .wire_frames(self.controller.bus_mut().inner_mut());
        self.summary.add(&report, truth.as_ref());
        let safe = self.controller.safe_reason();
        let a = self.stop.after_tick(t_ns, safe.as_ref().map(|(t, _)| *t));
        if let (Some(t), Some((_, reason))) = (a.latched, &safe) {
            let state = match self.controller.safe_state() {
                SafeState::Damping => "damping",
                SafeState::ZeroTorque => "zero_torque",
            };
            self.logger.safety(t, reason, state);
        }
        if a.end {
            return self.end(t_ns, End::SafeHeld);
        }
        if wall {
            self.record_timing(t_ns, deadline, woke);
        }
        self.k += 1;
        None
    }

    /// The end of every run: a zero command to every joint (motor off), logged like any frame.
    fn end(&mut self, t_ns: u64, end: End) -> Option<End> {
        self.controller.send_zero(t_ns);
        self.controller.bus_mut().inner_mut().shutdown(t_ns);
        self.logger.frames(self.controller.bus_mut());
        self.logger
            .wire_frames(self.controller.bus_mut().inner_mut());
        self.ended = Some(end);
        Some(end)
    }

    fn record_timing(&mut self, t_ns: u64, deadline: u64, woke: u64) {
        let done = self.clock.now_ns();
        let bus_ns = self.controller.bus_mut().take_bus_ns();
        let dt_ns = self.dt_ns;
        let Some((run, second)) = &mut self.timing else {
            return;
        };
        run.record(deadline, woke, done, bus_ns, dt_ns);
        second.record(deadline, woke, done, bus_ns, dt_ns);
        if second.wake.count() >= 1_000_000_000 / dt_ns.max(1) {
            self.logger.timing(t_ns, second, &self.controller.stats());
            second.clear();
        }
    }

    /// The controller (its bus, joints, counts and safe state).
    pub fn controller(&self) -> &Controller<Tap<W>> {
        &self.controller
    }

    /// The learners.
    pub fn learning(&self) -> &Learning {
        &self.learning
    }

    /// The run's summary so far.
    pub fn summary(&self) -> &RunSummary {
        &self.summary
    }

    /// The session side (its drop counts).
    pub fn logger(&self) -> &Logger {
        &self.logger
    }

    /// The wall-clock loop's timing over the whole run (`None` with simulated time).
    pub fn timing(&self) -> Option<&Timing> {
        self.timing.as_ref().map(|(run, _)| run)
    }

    /// The run's end, once it has ended.
    pub fn ended(&self) -> Option<End> {
        self.ended
    }

    /// The tick time at which the loop saw that the session writer had failed.
    pub fn write_failed_at(&self) -> Option<u64> {
        self.write_failed_at
    }

    /// How the loop reacted to a failed session writer, for the error message (empty when it
    /// did not see the failure).
    pub fn write_failure_stop(&self) -> String {
        match self.write_failed_at {
            Some(t) => format!(
                "; the controller saw it at t = {:.3} s and stopped with the {} ms ramp to zero torque",
                t as f64 * 1e-9,
                self.stop.ramp_ns() / 1_000_000
            ),
            None => String::new(),
        }
    }

    /// The end-of-run summary (`dropped` session records lost; whether it was interrupted).
    pub fn summary_text(&self, dropped: u64, interrupted: bool) -> SummaryText {
        self.summary.text(
            &self.controller,
            dropped,
            interrupted,
            crate::rt::peak_rss_kib(),
        )
    }

    /// One line per learning joint on what learning did.
    pub fn learning_lines(&self) -> Vec<String> {
        self.learning.lines(self.controller.joint_names())
    }

    /// The learned Θ as a `ccp_params` artifact.
    pub fn params_file(&self) -> crate::theta::ParamsFile {
        self.learning.params_file(self.controller.joint_names())
    }
}
