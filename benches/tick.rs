//! The control tick alone, without the plant: one joint (knee) and all four joints (hualex).
//! A tick is what `run` does every period: receive and decode the state frames with their E2E
//! check, the safety supervisor, the motion hierarchy (CCP: primitive + coupling, a refit at a
//! heel strike), the low-level controller, and encode and send the command frames.
//!
//! The frames come from a replay bus: 60 s of what the simulated nodes sent a CCP controller
//! walking (recorded once, before timing), played back by tick, so the measured time is the
//! controller's and not the simulation's. Commands go nowhere (the replay is open-loop), which
//! the controller cannot tell: it reads the same frames with the same counters and times.

use ccp::can::{Bus, BusError, Frame};
use ccp::control::controller::{Controller, JointSetup};
use ccp::control::tap::Tap;
use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};

mod common;

/// Ticks recorded: 60 s at 1 kHz.
const TICKS: usize = 60_000;

/// Frames received per tick, recorded from a simulated run.
struct Replay {
    frames: Vec<Frame>,
    /// `frames[starts[k]..starts[k + 1]]` arrived in tick k.
    starts: Vec<usize>,
}

impl Replay {
    fn record<B: Bus>(bus: B, setups: Vec<JointSetup>) -> Self {
        let mut c = Controller::new(Tap::new(bus, true), setups).unwrap();
        let (mut frames, mut starts) = (Vec::new(), vec![0]);
        for k in 0..TICKS as u64 {
            let r = c.tick(k * 1_000_000);
            assert!(
                !r.safe,
                "the recorded run went to the safe state at tick {k}"
            );
            c.bus_mut().drain(|t| {
                if !t.tx {
                    frames.push(t.frame);
                }
            });
            starts.push(frames.len());
        }
        assert_eq!(c.bus().dropped(), 0, "the tap dropped frames");
        Self { frames, starts }
    }
}

/// Plays a [`Replay`] back: the frames of tick k at k ms.
struct ReplayBus<'a> {
    replay: &'a Replay,
}

impl Bus for ReplayBus<'_> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        let k = (now_ns / 1_000_000) as usize;
        let (a, b) = (self.replay.starts[k], self.replay.starts[k + 1]);
        let n = (b - a).min(out.len());
        out[..n].copy_from_slice(&self.replay.frames[a..a + n]);
        Ok(n)
    }

    fn send(&mut self, _now_ns: u64, _frame: &Frame) -> Result<(), BusError> {
        Ok(())
    }
}

/// Times `iters` ticks; a fresh controller (outside the timing) when the replay runs out.
fn ticks(iters: u64, replay: &Replay, setups: &[JointSetup]) -> Duration {
    let make = || Controller::new(ReplayBus { replay }, setups.to_vec()).unwrap();
    let (mut c, mut k, mut left, mut total) = (make(), 0u64, iters, Duration::ZERO);
    while left > 0 {
        if k as usize == TICKS {
            (c, k) = (make(), 0);
        }
        let n = left.min(TICKS as u64 - k);
        let start = Instant::now();
        for t in k..k + n {
            std::hint::black_box(c.tick(t * 1_000_000));
        }
        total += start.elapsed();
        (k, left) = (k + n, left - n);
    }
    total
}

fn tick(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("control_tick");
    let motion = || {
        use ccp::control::primitive::{Kind, Motion, MotionParams};
        Motion::new(
            Kind::Ccp(common::THETA),
            common::sine_model(1.1),
            MotionParams::default(),
        )
        .unwrap()
    };
    let knee = vec![common::knee_setup(motion())];
    let protocol = ccp::sim::pilot::Protocol::learning(1, 200);
    let replay = Replay::record(common::knee_bus(protocol), knee.clone());
    g.bench_function("knee_1_joint", |b| {
        b.iter_custom(|n| ticks(n, &replay, &knee))
    });
    let (bus, period, _) = common::hualex_bus();
    let four = common::hualex_setups(period);
    let replay = Replay::record(bus, four.clone());
    g.bench_function("hualex_4_joints", |b| {
        b.iter_custom(|n| ticks(n, &replay, &four))
    });
    g.finish();
}

criterion_group!(benches, tick);
criterion_main!(benches);
