//! The node side of a field bus: the simulated joint nodes, shoes and plant of `run`'s simulated
//! bus ([`SimBus`](crate::sim::bus::SimBus), or the simulated drives of
//! [`DriveEmulator`](crate::sim::drives::DriveEmulator) in front of it) bridged onto another bus, tick by tick — `ccp sim-nodes`, so that
//! `ccp run --bus …` can be tested end to end across processes, with real timing and a real
//! wire.
//!
//! Every tick the frames that arrived from the field bus go to the nodes (`SimBus::send`), and
//! the frames the nodes produce at that tick (`SimBus::receive`) go out on the field bus. Tick k
//! is due at start + k·period on the injected [`Clock`] (absolute deadlines: a late tick does
//! not delay the next). The nodes start silent and their clock starts at the controller's first
//! frame, so a bus whose other end is not open yet (a pseudo-terminal pair buffers what nobody
//! reads) holds no stale states when the controller starts. A bridge of simulated drives
//! (`sim-nodes --drive`) also follows the controller's ticks, half a period apart
//! ([`Bridge::following`]), and holds the machine's time while the drives start up
//! ([`Bridge::holding_start_up`]), and answers the controller's requests as they arrive
//! ([`Bridge::answering`]), so that a run over the wire is the run in one process until a
//! reply misses its tick.

use super::clock::Clock;
use crate::can::field::FieldBus;
use crate::can::{Bus, BusError, Frame};
use std::os::fd::RawFd;
use std::sync::atomic::{AtomicBool, Ordering};

/// Frames moved per tick at most in each direction (more wait for the next tick).
pub const BATCH: usize = 256;

/// How often the bridge looks for the controller's first frame, ns.
pub const FIRST_FRAME_POLL_NS: u64 = 200_000;

/// The node side of a bridge: a [`Bus`] for the field bus's frames (whose [`Bus::stage`] the
/// bridge calls on every side before it reads any), with the start-up a bridge of simulated
/// drives holds for (nothing by default: our simulated nodes and the ports of a split machine
/// have none).
pub trait Side: Bus {
    /// Whether start-up frames (a drive's configuration before it operates: CiA 402 NMT and
    /// SDO requests and the controlwords before the first enable operation, AK enter motor
    /// mode and set zero) came since the last call ([`Bridge::holding_start_up`]).
    fn take_start_up(&mut self) -> bool {
        false
    }

    /// Frames the side produced as frames came in, to go out at once (an answering bridge,
    /// [`Bridge::answering`]): a simulated drive's replies to an AK command, a CiA 402 SYNC or
    /// an SDO request. Writes at most `out.len()`; the rest waits for the next call or the
    /// tick's `receive`. Nothing by default: our simulated nodes send at their ticks only.
    fn take_replies(&mut self, _out: &mut [Frame]) -> usize {
        0
    }
}

/// The field side of a bridge: a [`Bus`] whose incoming frames the bridge can wait for
/// between ticks ([`Bridge::answering`]).
pub trait Field: Bus {
    /// A descriptor that is readable when frames (or bytes of them) arrived; `None`: the
    /// bridge looks every [`ANSWER_POLL_NS`] instead.
    fn readable_fd(&self) -> Option<RawFd> {
        None
    }
}

impl Field for FieldBus {
    fn readable_fd(&self) -> Option<RawFd> {
        Some(self.raw_fd())
    }
}

/// How often an answering bridge ([`Bridge::answering`]) whose field buses have no descriptor
/// (or whose clock is not the wall clock) looks for frames between ticks, ns.
pub const ANSWER_POLL_NS: u64 = 100_000;

/// How long a bridge holding the start-up ([`Bridge::holding_start_up`]) waits at most, after
/// the last start-up frame, for the controller's first tick, ns.
pub const START_GAP_NS: u64 = 1_000_000_000;

/// A following bridge ([`Bridge::following`]) moves its ticks by a period over this many
/// steps at most.
pub const FOLLOW_STEPS: i64 = 64;

/// What ended the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeEnd {
    /// The run's duration passed.
    Done,
    /// A signal.
    Signal,
    /// The field bus closed.
    Closed,
}

/// Why the bridge did not start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StartError {
    /// The field bus closed before the controller spoke.
    #[error("the bus closed before the controller spoke")]
    Closed,
    /// No frame came within the wait.
    #[error("no frame from the controller within {:.1} s", *.0 as f64 * 1e-9)]
    Silent(u64),
}

/// Counts of one bridge run.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct BridgeCounts {
    /// Ticks run.
    pub ticks: u64,
    /// Frames from the field bus to the nodes.
    pub frames_in: u64,
    /// Frames from the nodes onto the field bus.
    pub frames_out: u64,
    /// Frames the field bus had no room for.
    pub tx_full: u64,
    /// Other send errors.
    pub tx_errors: u64,
    /// Receive errors.
    pub rx_errors: u64,
    /// Ticks that started more than a period after their deadline.
    pub late_ticks: u64,
    /// Ticks run at the last tick's time while the drives started
    /// ([`Bridge::holding_start_up`]).
    pub held_ticks: u64,
}

/// The simulated nodes `S` (a `SimBus`, or simulated drives in front of one) on a field bus.
pub struct Bridge<F: Field, S: Side> {
    /// Each field bus with the node side behind it (one pair, or one per group of joints).
    links: Vec<(F, S)>,
    dt_ns: u64,
    duration_ns: u64,
    /// Whether the ticks follow the controller's (see [`Bridge::following`]).
    follow: bool,
    /// Whether the machine's time stands still during start-up ([`Bridge::holding_start_up`]).
    hold: bool,
    /// Whether frames are taken in, and answered, as they arrive ([`Bridge::answering`]).
    answer: bool,
    counts: BridgeCounts,
}

impl<F: Field, S: Side> Bridge<F, S> {
    /// The nodes of `sim` on `field`, ticking every `dt_ns` for `duration_ns`.
    pub fn new(field: F, sim: S, dt_ns: u64, duration_ns: u64) -> Self {
        Self::grouped(vec![(field, sim)], dt_ns, duration_ns)
    }

    /// Several field buses, each with its node side (`sim::split`'s ports of one machine),
    /// ticked together: every tick all frames in first, then all frames out, so that every
    /// bus's commands reach the machine before it steps.
    pub fn grouped(links: Vec<(F, S)>, dt_ns: u64, duration_ns: u64) -> Self {
        Self {
            links,
            dt_ns,
            duration_ns,
            follow: false,
            hold: false,
            answer: false,
            counts: BridgeCounts::default(),
        }
    }

    /// The same bridge with its ticks following the controller's: half a period after each
    /// tick it looks at the field bus again, and moves its next ticks by 1/[`FOLLOW_STEPS`] of
    /// a period, earlier when the controller's frames had come in that first half and later
    /// when they came in the second, so that they come half a period before a tick.
    ///
    /// Simulated drives answer a request (an AK command, a CiA 402 SYNC) with the state of the
    /// bridge's last tick; without [`Bridge::answering`] the answer goes out at the tick after
    /// the request arrived. Ticking at a fixed offset from the first frame the controller sent (the
    /// default; for drives, the start-up's, at no fixed place in its control period) can put
    /// the controller's frames of one period right at a tick, before or after it by the jitter
    /// of its compute time: then some replies miss its next tick (it reads a state twice) and
    /// two commands meet in one tick (one is lost). Half a period away from both sides' ticks,
    /// requests and replies each have half a period to arrive. `sim-nodes --drive` follows;
    /// our nodes, which send their states every tick unasked, do not.
    pub fn following(mut self) -> Self {
        self.follow = true;
        self
    }

    /// The same bridge with the machine's time standing still while the controller starts
    /// its drives: a tick after start-up frames came ([`Side::take_start_up`]) runs again at
    /// the last tick's time (the plant does not step, the pilot does not walk), and so do the
    /// silent ticks after them until the controller's first tick (frames, none of start-up;
    /// at most [`START_GAP_NS`]: the controller prepares its loop after its start-up). Every
    /// frame is handed to the nodes at the last tick's time, before the tick decides. `run` in one
    /// process starts its drives at t = 0 of a simulated clock that does not move meanwhile;
    /// over a field bus the start-up takes wall time (a CiA 402 drive's SDO sequence, one SDO
    /// a tick, and its state machine: about 0.12 s a bus at 500 Hz), which without the hold
    /// the pilot would walk before the controller's first tick. `sim-nodes --drive` holds.
    pub fn holding_start_up(mut self) -> Self {
        self.hold = true;
        self
    }

    /// The same bridge taking the controller's frames in as they arrive, between its ticks
    /// too, and sending at once what the side answers to them ([`Side::take_replies`]): a
    /// simulated drive answers an AK command or a CiA 402 SYNC when it arrives, with the
    /// machine's state at the bridge's last tick, rather than at the bridge's next tick. A
    /// controller tick that sends late in its period (a heel strike's refit in a debug build
    /// took up to 1.87 ms of a 2 ms period) then still has its replies before its next tick,
    /// where they missed it before (the SYNC was answered half a period after it arrived). The
    /// frames are handed to the side at the time they would have been at the tick or the look
    /// half a period on ([`Bridge::following`]), and counted for following in the half they
    /// arrived in, so that a controller on time sees the same replies, only sooner. Between
    /// ticks the bridge waits on the field buses' descriptors ([`Field::readable_fd`]), or
    /// looks every [`ANSWER_POLL_NS`]. `sim-nodes --drive` answers; our nodes, which send at
    /// their ticks, do not.
    pub fn answering(mut self) -> Self {
        self.answer = true;
        self
    }

    /// Waits (polling every [`FIRST_FRAME_POLL_NS`]) for the controller's first frame and
    /// hands it to the nodes at t = 0; `Ok(Some(Signal))` when a signal came first.
    pub fn first_frame<C: Clock>(
        &mut self,
        clock: &mut C,
        stop: &AtomicBool,
        wait_ns: u64,
    ) -> Result<Option<BridgeEnd>, StartError> {
        let give_up = clock.now_ns().saturating_add(wait_ns);
        while !stop.load(Ordering::Relaxed) {
            match self.forward_in(0) {
                Ok(0) => {}
                Ok(_) => return Ok(None),
                Err(_) => return Err(StartError::Closed),
            }
            let now = clock.now_ns();
            if now > give_up {
                return Err(StartError::Silent(wait_ns));
            }
            clock.wait_until(now + FIRST_FRAME_POLL_NS);
        }
        Ok(Some(BridgeEnd::Signal))
    }

    /// Ticks until the end (the duration, a signal, or the bus closing).
    pub fn run<C: Clock>(&mut self, clock: &mut C, stop: &AtomicBool) -> BridgeEnd {
        let dt = self.dt_ns as i64;
        // The ticks' shift from the grid (`following`), within ±1 period: a full period either
        // way is the same grid.
        let start = clock.now_ns() + self.dt_ns;
        let mut shift = -dt;
        let step = (dt / FOLLOW_STEPS).max(1);
        // Wall ticks run (`w`) and the machine's ticks (`k`: fewer while `holding_start_up`).
        let (mut w, mut k) = (0u64, 0u64);
        // Before the controller's first tick (`holding_start_up`), and the frames that came
        // at the last look half a period on (`following`).
        let (mut starting, mut early_half, mut silent_ns) = (true, 0, 0u64);
        loop {
            if (k + u64::from(w > 0)) * self.dt_ns > self.duration_ns {
                return BridgeEnd::Done;
            }
            let deadline = (start + w * self.dt_ns).saturating_add_signed(shift);
            // Answering, the frames of the second half of the period (before the tick) come in
            // as they arrive: at the tick's time, as at the tick.
            let late_wait = match self.wait(clock, deadline, k) {
                Ok(n) => n,
                Err(_) => return BridgeEnd::Closed,
            };
            if clock.now_ns().saturating_sub(deadline) > self.dt_ns {
                self.counts.late_ticks += 1;
            }
            if stop.load(Ordering::Relaxed) {
                return BridgeEnd::Signal;
            }
            let mut late_half = late_wait;
            if w > 0 {
                // Holding: the frames at the last tick's time, then whether the machine steps.
                late_half += match self.forward_in_tick(k) {
                    Ok(n) => n,
                    Err(_) => return BridgeEnd::Closed,
                };
                let start_up = self
                    .links
                    .iter_mut()
                    .fold(false, |any, (_, s)| s.take_start_up() | any);
                // Until the controller's first tick (frames, none of start-up) its silence
                // holds too: it prepares its loop after the start-up.
                let frames = early_half + late_half;
                if starting && !start_up {
                    silent_ns += self.dt_ns;
                    if frames > 0 || silent_ns > START_GAP_NS {
                        starting = false;
                    }
                }
                let held = self.hold && (start_up || starting);
                match held {
                    true => self.counts.held_ticks += 1,
                    false => k += 1,
                }
            }
            if self.forward_out(k * self.dt_ns).is_err() {
                return BridgeEnd::Closed;
            }
            self.counts.ticks += 1;
            w += 1;
            if self.follow {
                // The frames of the next tick that are here half a period on.
                early_half = match self.wait(clock, deadline + self.dt_ns / 2, k) {
                    Ok(n) => n,
                    Err(_) => return BridgeEnd::Closed,
                };
                early_half += match self.forward_in_tick(k) {
                    Ok(n) => n,
                    Err(_) => return BridgeEnd::Closed,
                };
                if early_half > 0 {
                    shift -= step;
                } else if late_half > 0 {
                    shift += step;
                }
                if shift < -dt {
                    shift += dt;
                } else if shift > dt {
                    shift -= dt;
                }
            }
        }
    }

    /// Returns at `until`; answering ([`Bridge::answering`]), takes the frames in meanwhile as
    /// they arrive (at the time of the frames of the machine's tick `k`) and sends the side's
    /// answers at once. The frames taken in; `Err` when a bus closed.
    fn wait<C: Clock>(&mut self, clock: &mut C, until: u64, k: u64) -> Result<usize, BusError> {
        if !self.answer {
            clock.wait_until(until);
            return Ok(0);
        }
        let mut fds = [0; crate::rt::MAX_WAIT_FDS];
        let mut nfds = 0;
        for (f, _) in &self.links {
            if let (Some(fd), true) = (f.readable_fd(), nfds < fds.len()) {
                fds[nfds] = fd;
                nfds += 1;
            }
        }
        let on_fds = clock.is_wall() && nfds == self.links.len();
        let mut total = 0;
        loop {
            let now = clock.now_ns();
            if now >= until {
                return Ok(total);
            }
            match on_fds {
                // The wall clock is the monotonic clock `rt` waits on.
                true => crate::rt::wait_readable(&fds[..nfds], until),
                false => clock.wait_until(until.min(now + ANSWER_POLL_NS)),
            }
            total += self.forward_in_tick(k)?;
            self.forward_replies(k)?;
        }
    }

    /// Sends the sides' answers to the frames taken in ([`Side::take_replies`]) at the time of
    /// the machine's tick `k`'s frames.
    fn forward_replies(&mut self, k: u64) -> Result<(), BusError> {
        let t_ns = (k + u64::from(!self.hold)) * self.dt_ns;
        let mut buf = [Frame::default(); BATCH];
        for (field, sim) in &mut self.links {
            loop {
                let n = sim.take_replies(&mut buf);
                put(field, &mut self.counts, t_ns, &buf[..n])?;
                if n < buf.len() {
                    break;
                }
            }
        }
        Ok(())
    }

    /// [`Bridge::forward_in`] at the time of the frames of the machine's tick `k`: the next
    /// tick's, or, holding the start-up, the last tick's (the tick decides then whether the
    /// machine steps).
    fn forward_in_tick(&mut self, k: u64) -> Result<usize, BusError> {
        self.forward_in((k + u64::from(!self.hold)) * self.dt_ns)
    }

    /// Moves every frame that arrived from the field bus to the nodes; `Err` when the bus
    /// closed.
    fn forward_in(&mut self, t_ns: u64) -> Result<usize, BusError> {
        let mut total = 0;
        for k in 0..self.links.len() {
            total += self.forward_in_link(k, t_ns)?;
        }
        Ok(total)
    }

    fn forward_in_link(&mut self, k: usize, t_ns: u64) -> Result<usize, BusError> {
        let mut buf = [Frame::default(); BATCH];
        let mut total = 0;
        let (field, sim) = &mut self.links[k];
        loop {
            let n = match field.receive(t_ns, &mut buf) {
                Ok(n) => n,
                Err(BusError::Closed) => return Err(BusError::Closed),
                Err(_) => {
                    self.counts.rx_errors += 1;
                    0
                }
            };
            for f in &buf[..n] {
                // A simulated node takes every frame (unexpected ones are counted by SimBus).
                let _ = sim.send(t_ns, f);
            }
            self.counts.frames_in += n as u64;
            total += n;
            if n < buf.len() {
                return Ok(total);
            }
        }
    }

    /// Sends what the nodes produce at `t_ns`; `Err` when the bus closed.
    fn forward_out(&mut self, t_ns: u64) -> Result<(), BusError> {
        // Every side hands the machine its commands first (`Bus::stage`): the machine steps
        // when the first side reads it, with every bus's torques.
        for (_, sim) in &mut self.links {
            sim.stage(t_ns);
        }
        for k in 0..self.links.len() {
            self.forward_out_link(k, t_ns)?;
        }
        Ok(())
    }

    fn forward_out_link(&mut self, k: usize, t_ns: u64) -> Result<(), BusError> {
        let mut buf = [Frame::default(); BATCH];
        let (field, sim) = &mut self.links[k];
        let n = match sim.receive(t_ns, &mut buf) {
            Ok(n) => n,
            // The simulated drives' bus went off (`sim::faults` `BusOff`): the adapter says so.
            Err(BusError::BusOff) => {
                field.report_bus_off(t_ns);
                0
            }
            Err(_) => 0,
        };
        put(field, &mut self.counts, t_ns, &buf[..n])
    }

    /// The counts so far.
    pub fn counts(&self) -> BridgeCounts {
        self.counts
    }

    /// The simulated nodes (of the first link).
    pub fn sim(&self) -> &S {
        &self.links[0].1
    }

    /// The field bus (of the first link).
    pub fn field(&self) -> &F {
        &self.links[0].0
    }

    /// Every field bus with its node side.
    pub fn links(&self) -> &[(F, S)] {
        &self.links
    }
}

/// Sends `frames` on `field`, counting them; `Err` when the bus closed.
fn put<F: Bus>(
    field: &mut F,
    counts: &mut BridgeCounts,
    t_ns: u64,
    frames: &[Frame],
) -> Result<(), BusError> {
    for f in frames {
        match field.send(t_ns, f) {
            Ok(()) => counts.frames_out += 1,
            Err(BusError::TxFull) => counts.tx_full += 1,
            Err(BusError::Closed) => return Err(BusError::Closed),
            Err(_) => counts.tx_errors += 1,
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::bus::SimKneeBus;
    use crate::sim::knee::{KneeParams, KneePlant};
    use crate::sim::pilot::{Layout, Pilot, Protocol};
    use crate::sim::sensors::SensorParams;

    /// A clock whose waits return at once, having moved time to the deadline.
    #[derive(Default)]
    struct Stepping(u64);

    impl Clock for Stepping {
        fn is_wall(&self) -> bool {
            true
        }
        fn now_ns(&mut self) -> u64 {
            self.0
        }
        fn wait_until(&mut self, deadline_ns: u64) {
            self.0 = self.0.max(deadline_ns);
        }
    }

    /// A controller's end: `frames` frames arrive at the first look, later ones are counted as
    /// they go out; closes after `close_after` receives.
    struct Controller {
        frames: usize,
        receives: usize,
        close_after: usize,
        got: u64,
    }

    impl Field for Controller {}

    impl Bus for Controller {
        fn receive(&mut self, _: u64, out: &mut [Frame]) -> Result<usize, BusError> {
            self.receives += 1;
            if self.receives > self.close_after {
                return Err(BusError::Closed);
            }
            let n = self.frames.min(out.len());
            for f in &mut out[..n] {
                *f = Frame::new(0x7FF, &[1]).unwrap();
            }
            self.frames -= n;
            Ok(n)
        }
        fn send(&mut self, _: u64, _: &Frame) -> Result<(), BusError> {
            self.got += 1;
            Ok(())
        }
    }

    fn knee() -> SimKneeBus {
        let pilot = Pilot::new(Protocol::paper_sine(), Layout::Knee).unwrap();
        let plant = KneePlant::new(KneeParams::default(), pilot.sample(0.0).angle[0]);
        SimKneeBus::new(plant, pilot, &SensorParams::default(), 1_000_000, 1)
    }

    fn controller(frames: usize, close_after: usize) -> Controller {
        Controller {
            frames,
            receives: 0,
            close_after,
            got: 0,
        }
    }

    #[test]
    fn the_nodes_start_at_the_first_frame_and_tick_on_absolute_deadlines_to_the_end() {
        let mut b = Bridge::new(controller(300, usize::MAX), knee(), 1_000_000, 99_000_000);
        let (mut clock, stop) = (Stepping::default(), AtomicBool::new(false));
        assert_eq!(b.first_frame(&mut clock, &stop, 1_000_000_000), Ok(None));
        // 300 frames came: a full batch and the rest, all handed to the nodes at t = 0.
        assert_eq!(b.counts().frames_in, 300);
        assert_eq!(b.run(&mut clock, &stop), BridgeEnd::Done);
        let c = b.counts();
        assert_eq!(c.ticks, 100, "t = 0 … 99 ms");
        assert_eq!(c.late_ticks, 0);
        assert!(c.frames_out >= 100, "{c:?}");
        assert_eq!(c.frames_out, b.field().got);
        assert_eq!(b.sim().unexpected_frames(), 300);
    }

    #[test]
    fn a_silent_controller_or_a_closed_bus_is_named_and_a_signal_ends_the_wait() {
        let (mut clock, stop) = (Stepping::default(), AtomicBool::new(false));
        let mut b = Bridge::new(controller(0, usize::MAX), knee(), 1_000_000, 1);
        assert_eq!(
            b.first_frame(&mut clock, &stop, 50_000_000),
            Err(StartError::Silent(50_000_000))
        );
        assert!(clock.0 > 50_000_000 && clock.0 <= 50_000_000 + FIRST_FRAME_POLL_NS);
        let mut b = Bridge::new(controller(0, 3), knee(), 1_000_000, 1);
        assert_eq!(
            b.first_frame(&mut clock, &stop, 50_000_000),
            Err(StartError::Closed)
        );
        stop.store(true, Ordering::Relaxed);
        let mut b = Bridge::new(controller(0, usize::MAX), knee(), 1_000_000, 1);
        assert_eq!(
            b.first_frame(&mut clock, &stop, 50_000_000),
            Ok(Some(BridgeEnd::Signal))
        );
    }

    #[test]
    fn late_ticks_are_counted_and_a_closing_bus_ends_the_run() {
        /// A clock that loses 3 ms at every fifth wait.
        struct Stalling(u64, u32);
        impl Clock for Stalling {
            fn is_wall(&self) -> bool {
                true
            }
            fn now_ns(&mut self) -> u64 {
                self.0
            }
            fn wait_until(&mut self, deadline_ns: u64) {
                self.1 += 1;
                self.0 = self.0.max(deadline_ns)
                    + if self.1.is_multiple_of(5) {
                        3_000_000
                    } else {
                        0
                    };
            }
        }
        let stop = AtomicBool::new(false);
        let mut b = Bridge::new(controller(1, 40), knee(), 1_000_000, 1_000_000_000);
        let mut clock = Stalling(0, 0);
        assert_eq!(b.first_frame(&mut clock, &stop, 10_000_000), Ok(None));
        assert_eq!(b.run(&mut clock, &stop), BridgeEnd::Closed);
        let c = b.counts();
        // One receive waited for the first frame, ticks 1-39 each received once, tick 40's
        // receive found the bus closed.
        assert_eq!(c.ticks, 40, "{c:?}");
        // A stall every fifth wait (8 in 41 ticks): the stalled tick starts 3 ms late and the next
        // 2 ms (both late: more than a period), the one after 1 ms (not counted).
        assert_eq!(c.late_ticks, 16, "{c:?}");
    }

    /// What a node side was asked, in order: (link, "stage" or "receive" or "send", now).
    type Log = std::rc::Rc<std::cell::RefCell<Vec<(usize, &'static str, u64)>>>;

    /// A node side that logs its calls, answers nothing and reports start-up frames for the
    /// first `start_up` looks.
    struct Logged {
        k: usize,
        log: Log,
        start_up: u32,
    }

    impl Bus for Logged {
        fn receive(&mut self, now_ns: u64, _: &mut [Frame]) -> Result<usize, BusError> {
            self.log.borrow_mut().push((self.k, "receive", now_ns));
            Ok(0)
        }
        fn send(&mut self, now_ns: u64, _: &Frame) -> Result<(), BusError> {
            self.log.borrow_mut().push((self.k, "send", now_ns));
            Ok(())
        }
        fn stage(&mut self, now_ns: u64) {
            self.log.borrow_mut().push((self.k, "stage", now_ns));
        }
    }

    impl Side for Logged {
        fn take_start_up(&mut self) -> bool {
            let seen = self.start_up > 0;
            self.start_up = self.start_up.saturating_sub(1);
            seen
        }
    }

    #[test]
    fn every_side_hands_the_machine_its_commands_before_any_side_reads_it() {
        let log = Log::default();
        let side = |k| Logged {
            k,
            log: log.clone(),
            start_up: 0,
        };
        let links = vec![
            (controller(1, usize::MAX), side(0)),
            (controller(0, usize::MAX), side(1)),
        ];
        let mut b = Bridge::grouped(links, 1_000_000, 2_000_000);
        let (mut clock, stop) = (Stepping::default(), AtomicBool::new(false));
        assert_eq!(b.first_frame(&mut clock, &stop, 1_000_000), Ok(None));
        assert_eq!(b.run(&mut clock, &stop), BridgeEnd::Done);
        let calls: Vec<_> = log
            .borrow()
            .iter()
            .map(|&(k, what, t)| (k, what, t / 1_000_000))
            .collect();
        // The first frame went to link 0 at t = 0; then per tick both stages, then both reads.
        let mut want = vec![(0, "send", 0)];
        for t in 0..3 {
            want.extend([
                (0, "stage", t),
                (1, "stage", t),
                (0, "receive", t),
                (1, "receive", t),
            ]);
        }
        assert_eq!(calls, want);
    }

    #[test]
    fn holding_start_up_keeps_the_machine_at_the_last_ticks_time() {
        const DT: u64 = 1_000_000;
        let log = Log::default();
        let side = Logged {
            k: 0,
            log: log.clone(),
            start_up: 3,
        };
        // The controller: its start-up frame, then silence until 5.5 ms (it prepares its
        // loop), then a frame every period.
        let now = std::rc::Rc::new(std::cell::Cell::new(0));
        let ctl = Periodic {
            now: now.clone(),
            next: 0,
            period: DT,
            sent_at: Vec::new(),
        };
        let mut b = Bridge::new(ctl, side, DT, 2 * DT).holding_start_up();
        let (mut clock, stop) = (Shared(now.clone()), AtomicBool::new(false));
        assert_eq!(b.first_frame(&mut clock, &stop, DT), Ok(None));
        b.links[0].0.next = 5_500_000;
        assert_eq!(b.run(&mut clock, &stop), BridgeEnd::Done);
        let reads: Vec<u64> = log
            .borrow()
            .iter()
            .filter(|c| c.1 == "receive")
            .map(|c| c.2 / 1_000_000)
            .collect();
        // Tick 0 at t = 0; held there by three ticks of start-up frames and the silence after
        // them; the controller's first frame (at 5.5 ms) lets the machine step: 1, then 2 ms.
        assert_eq!(reads, [0, 0, 0, 0, 0, 0, 1, 2]);
        let c = b.counts();
        assert_eq!((c.ticks, c.held_ticks), (8, 5), "{c:?}");
        // A controller silent for good holds the machine no longer than `START_GAP_NS`.
        let side = Logged {
            k: 0,
            log: Log::default(),
            start_up: 1,
        };
        let mut b = Bridge::new(controller(1, usize::MAX), side, DT, 2 * DT).holding_start_up();
        let mut clock = Stepping::default();
        assert_eq!(b.first_frame(&mut clock, &stop, DT), Ok(None));
        assert_eq!(b.run(&mut clock, &stop), BridgeEnd::Done);
        let held = b.counts().held_ticks;
        assert_eq!(held, START_GAP_NS / DT + 1, "{:?}", b.counts());
    }

    /// The controller's end of a field bus on the wall clock `now`: one frame every `period`
    /// from `first` on; records when it is sent to.
    struct Periodic {
        now: std::rc::Rc<std::cell::Cell<u64>>,
        next: u64,
        period: u64,
        sent_at: Vec<u64>,
    }

    impl Field for Periodic {}

    impl Bus for Periodic {
        fn receive(&mut self, _: u64, out: &mut [Frame]) -> Result<usize, BusError> {
            let now = self.now.get();
            let mut n = 0;
            while self.next <= now && n < out.len() {
                out[n] = Frame::new(0x7FF, &[1]).unwrap();
                self.next += self.period;
                n += 1;
            }
            Ok(n)
        }
        fn send(&mut self, _: u64, _: &Frame) -> Result<(), BusError> {
            self.sent_at.push(self.now.get());
            Ok(())
        }
    }

    /// [`Stepping`] on a shared cell.
    struct Shared(std::rc::Rc<std::cell::Cell<u64>>);

    impl Clock for Shared {
        fn is_wall(&self) -> bool {
            true
        }
        fn now_ns(&mut self) -> u64 {
            self.0.get()
        }
        fn wait_until(&mut self, deadline_ns: u64) {
            self.0.set(self.0.get().max(deadline_ns));
        }
    }

    #[test]
    fn a_following_bridge_ticks_half_a_period_after_the_controllers_frames() {
        const DT: u64 = 2_000_000;
        // The bridge starts when it has seen the first frame (0.1 ms on), and the controller's
        // frames come every period from then on: without following, each tick falls on the
        // instant its frames arrive (a jitter of either sign puts them on either side of it);
        // following, the ticks move to half a period after them.
        for follow in [false, true] {
            let now = std::rc::Rc::new(std::cell::Cell::new(0));
            let ctl = Periodic {
                now: now.clone(),
                next: 0,
                period: DT,
                sent_at: Vec::new(),
            };
            let mut b = Bridge::new(ctl, knee(), DT, 400 * DT);
            if follow {
                b = b.following();
            }
            let (mut clock, stop) = (Shared(now.clone()), AtomicBool::new(false));
            assert_eq!(b.first_frame(&mut clock, &stop, DT), Ok(None));
            now.set(100_000);
            b.links[0].0.next = 100_000 + DT;
            assert_eq!(b.run(&mut clock, &stop), BridgeEnd::Done);
            // Where the last ticks fall in the controller's period (its frames at 0.1 ms).
            let sent = &b.links[0].0.sent_at;
            let phases: Vec<u64> = sent[sent.len() - 20..]
                .iter()
                .map(|t| (t + DT - 100_000) % DT)
                .collect();
            let step = DT / FOLLOW_STEPS as u64;
            for p in phases {
                match follow {
                    false => assert_eq!(p, 0),
                    true => assert!(p.abs_diff(DT / 2) <= step, "{p} ns after the frames"),
                }
            }
        }
    }

    /// A controller's requests at given times (wall clock `now`); records when answers come.
    struct Requests {
        now: std::rc::Rc<std::cell::Cell<u64>>,
        at: Vec<u64>,
        next: usize,
        answered_at: Vec<u64>,
    }

    impl Field for Requests {}

    impl Bus for Requests {
        fn receive(&mut self, _: u64, out: &mut [Frame]) -> Result<usize, BusError> {
            let mut n = 0;
            while self.next < self.at.len() && self.at[self.next] <= self.now.get() && n < out.len()
            {
                out[n] = Frame::new(0x080, &[]).unwrap();
                self.next += 1;
                n += 1;
            }
            Ok(n)
        }
        fn send(&mut self, _: u64, _: &Frame) -> Result<(), BusError> {
            self.answered_at.push(self.now.get());
            Ok(())
        }
    }

    /// A drive that answers every request with one frame, queued as it comes (handed out by a
    /// tick's `receive`, or at once by [`Side::take_replies`]).
    #[derive(Default)]
    struct Echo {
        queued: usize,
        /// The machine's time of each request.
        seen_at: Vec<u64>,
    }

    impl Bus for Echo {
        fn receive(&mut self, _: u64, out: &mut [Frame]) -> Result<usize, BusError> {
            Ok(self.take_replies(out))
        }
        fn send(&mut self, now_ns: u64, _: &Frame) -> Result<(), BusError> {
            self.queued += 1;
            self.seen_at.push(now_ns);
            Ok(())
        }
    }

    impl Side for Echo {
        fn take_replies(&mut self, out: &mut [Frame]) -> usize {
            let n = self.queued.min(out.len());
            for f in &mut out[..n] {
                *f = Frame::new(0x181, &[0]).unwrap();
            }
            self.queued -= n;
            n
        }
    }

    #[test]
    fn an_answering_bridge_answers_a_request_when_it_arrives_even_late_in_the_period() {
        const DT: u64 = 2_000_000;
        // Requests every period at 0.1 ms, but the 50th at 1.9 ms (a controller tick that
        // computed for most of its period).
        let at: Vec<u64> = (1..100u64)
            .map(|k| k * DT + if k == 50 { 1_900_000 } else { 100_000 })
            .collect();
        for answer in [false, true] {
            let now = std::rc::Rc::new(std::cell::Cell::new(100_000));
            let ctl = Requests {
                now: now.clone(),
                at: at.clone(),
                next: 0,
                answered_at: Vec::new(),
            };
            let mut b = Bridge::new(ctl, Echo::default(), DT, 95 * DT).following();
            if answer {
                b = b.answering();
            }
            let (mut clock, stop) = (Shared(now.clone()), AtomicBool::new(false));
            assert_eq!(b.run(&mut clock, &stop), BridgeEnd::Done);
            let (field, side) = (&b.links[0].0, &b.links[0].1);
            let n = field.answered_at.len();
            assert!(n >= 90, "{n} answers");
            // Once the ticks follow (after 64 steps at most), how long each answer took.
            let delays: Vec<u64> = (70..n)
                .map(|i| field.answered_at[i] - field.at[i])
                .collect();
            let late = field.answered_at[49] - field.at[49];
            match answer {
                // At the bridge's next tick, half a period on; the late request's answer after
                // the controller's next tick (its frames came after the bridge's tick).
                false => {
                    assert!(delays.iter().all(|&d| d >= DT / 4), "{delays:?}");
                    assert!(late > DT - 1_900_000 + 100_000, "{late} ns");
                }
                // Within a look, and the late one before the controller's next tick.
                true => {
                    assert!(delays.iter().all(|&d| d <= ANSWER_POLL_NS), "{delays:?}");
                    assert!(late <= ANSWER_POLL_NS, "{late} ns");
                }
            }
            // Each request reached the machine at the time it does without answering: the
            // tick's (0, 1, 2 … periods; the hold is off, so the next tick's).
            assert!(
                side.seen_at.iter().all(|t| t % DT == 0),
                "{:?}",
                side.seen_at
            );
        }
    }
}
