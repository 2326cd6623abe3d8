//! What the benchmarks share: a primitive fitted to one sine-shaped cycle, and the knee
//! platform's controller on the simulated bus.

use ccp::can::protocol::Foot;
use ccp::control::lowlevel::LowLevelParams;
use ccp::control::primitive::Motion;
use ccp::control::runner::{Controller, JointSetup};
use ccp::control::safety::SafetyParams;
use ccp::dmp::{self, Dmp, FitOptions, Kernels, Solver};
use ccp::sim::bus::SimKneeBus;
use ccp::sim::knee::{KneeParams, KneePlant};
use ccp::sim::pilot::{Layout, Pilot, Protocol};
use ccp::sim::sensors::SensorParams;

/// A 25-kernel primitive fitted to one cycle of `period` seconds of `curve(phase)` (rad),
/// sampled at 51 phases.
pub fn cycle_model(period: f64, curve: impl Fn(f64) -> f64) -> Dmp {
    let t: Vec<f64> = (0..=50).map(|i| period * i as f64 / 50.0).collect();
    let y: Vec<f64> = t.iter().map(|t| curve(t / period)).collect();
    let opts = FitOptions {
        params: Default::default(),
        kernels: Kernels::paper(25, 2.0).unwrap(),
        solver: Solver::Ls,
    };
    dmp::fit(&opts, &t, &y).unwrap()
}

/// The knee platform walking `protocol` at 1 kHz under `motion`, sensors seeded 1.
pub fn knee_controller(protocol: Protocol, motion: Motion) -> Controller<SimKneeBus> {
    let pilot = Pilot::new(protocol, Layout::Knee).unwrap();
    let plant = KneePlant::new(KneeParams::default(), pilot.sample(0.0).angle[0]);
    let bus = SimKneeBus::new(plant, pilot, &SensorParams::default(), 1_000_000, 1);
    let setup = JointSetup {
        name: "knee".into(),
        motion,
        low_level: LowLevelParams::default(),
        safety: SafetyParams::default(),
        foot: Foot::Left,
    };
    Controller::new(bus, vec![setup]).unwrap()
}
