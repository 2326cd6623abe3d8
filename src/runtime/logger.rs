//! Turns a tick into session records and the loop's events into event records, without
//! allocating: records go by value into the session writer's queues (`session::SessionSink`).
//!
//! With the wall clock a full queue drops the record (and counts it): the control loop never
//! waits for the disk. With simulated time the logger waits for room, so the session is
//! independent of thread timing.

use crate::can::Bus;
use crate::control::controller::{BusStats, TickReport};
use crate::control::safety::SafeReason;
use crate::control::tap::{Tap, TAP_CAPACITY};
use crate::rt::Timing;
use crate::session::{self, Event, Reason, Record, SessionSink};
use crate::sim::bus::Truth;

/// The session side of the loop.
pub struct Logger {
    sink: SessionSink,
    /// Never wait for the writer (the wall-clock loop).
    realtime: bool,
}

impl Logger {
    /// A logger into `sink`; `realtime` drops records on a full queue instead of waiting.
    pub fn new(sink: SessionSink, realtime: bool) -> Self {
        Self { sink, realtime }
    }

    /// The session writer's side of the queues (drop counts, failure).
    pub fn sink(&self) -> &SessionSink {
        &self.sink
    }

    /// Whether the session writer has failed (disk full): the stop policy stops the run.
    pub fn writer_failed(&self) -> bool {
        self.sink.writer_failed()
    }

    /// Queues one record.
    pub fn push(&mut self, r: Record) {
        if self.realtime {
            self.sink.push(r);
        } else {
            self.sink.push_or_wait(r);
        }
    }

    /// Queues one event.
    pub fn push_event(&mut self, e: Event) {
        if self.realtime {
            self.sink.push_event(e);
        } else {
            self.sink.push_event_or_wait(e);
        }
    }

    /// A tick's joint states, heel strikes and (simulated) pilot truth.
    pub fn tick(&mut self, r: &TickReport, truth: Option<&Truth>) {
        for i in 0..r.n {
            self.push(Record::JointState(
                r.joint_state(i, truth.map(|t| t.strap_torque_nm[i])),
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
        if let Some(truth) = truth {
            let mut pt = session::PilotTruth::new(r.t_ns);
            for i in 0..r.n {
                pt.push(i as u8, truth.pilot.angle[i], truth.pilot.velocity[i]);
            }
            self.push(Record::PilotTruth(pt));
        }
    }

    /// Moves the CAN frames the tap saw into the session (with `--log-can`; else the tap holds
    /// none).
    pub fn frames<B: Bus>(&mut self, tap: &mut Tap<B>) {
        let mut frames = [None; TAP_CAPACITY];
        let mut n = 0;
        tap.drain(|t| {
            frames[n] = Some(*t);
            n += 1;
        });
        for t in frames[..n].iter().flatten() {
            self.can_frame(t);
        }
    }

    /// Queues the wire frames a drive layer recorded (`World::log_wire`).
    pub fn wire_frames<W: super::World>(&mut self, bus: &mut W) {
        let mut frames = [None; TAP_CAPACITY];
        let mut n = 0;
        bus.drain_wire(&mut |t| {
            if n < frames.len() {
                frames[n] = Some(*t);
                n += 1;
            }
        });
        for t in frames[..n].iter().flatten() {
            self.can_frame(t);
        }
    }

    fn can_frame(&mut self, t: &crate::control::tap::Tapped) {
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
            bus: t.bus,
        }));
    }

    /// A safety event (its reason formatted into a fixed buffer: no allocation).
    pub fn safety(&mut self, t_ns: u64, reason: &SafeReason, state: &'static str) {
        self.push_event(Event::Safety {
            t_ns,
            kind: reason.kind(),
            joint: reason.joint().and_then(|j| u8::try_from(j).ok()),
            reason: Reason::of(reason),
            safe_state: state,
        });
    }

    /// One second of loop timing on `/rt/timing`, with the link counters so far.
    pub fn timing(&mut self, t_ns: u64, t: &Timing, link: &BusStats) {
        self.push_event(Event::Timing {
            t_ns,
            ticks: t.wake.count(),
            wake_us: t.wake.p50_p99_max_us(),
            compute_us: t.compute.p50_p99_max_us(),
            control_us: t.control.p50_p99_max_us(),
            bus_us: t.bus.p50_p99_max_us(),
            overruns: t.overruns,
            longest_overrun_us: t.longest_overrun_ns as f64 / 1000.0,
            link: [
                link.rx_frames,
                link.unknown_frames,
                link.bad_frames,
                link.lost,
                link.repeated,
                link.wrong_sequence,
                link.rx_errors,
                link.tx_errors,
            ],
        });
    }
}
