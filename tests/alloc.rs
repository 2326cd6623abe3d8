//! The primitive's per-tick step allocates nothing (a counting global allocator proves it).

use ccp::dmp::{Dmp, DmpParams, Integrator, Kernels};
mod common;

use common::counting::allocations as count;

#[global_allocator]
static GLOBAL: common::counting::Counting = common::counting::Counting;

#[test]
fn the_counter_sees_allocations() {
    let before = count();
    let v = std::hint::black_box(vec![1u8; 10]);
    assert!(count() > before, "{v:?}");
}

#[test]
fn dmp_step_does_not_allocate() {
    let n = 25;
    let w: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
    let dmp = Dmp::new(
        DmpParams::default(),
        Kernels::paper(n, 2.0).unwrap(),
        w,
        0.1,
        0.1,
        1.1,
    )
    .unwrap();
    let mut it = Integrator::new(dmp, 0.001).unwrap();
    it.step(); // the first step may set up the cached discretisation
    let before = count();
    let mut acc = 0.0;
    for k in 0..5000 {
        acc += it.step().y;
        acc += it.step_coupled(0.01 * k as f64, -0.02).dy;
    }
    it.reset();
    acc += it.state().ddy;
    let after = count();
    assert!(acc.is_finite());
    assert_eq!(after - before, 0, "allocations during 10 000 steps");
    // Changing the step size recomputes the discretisation, still without allocating.
    let before = count();
    it.step_by(0.01);
    it.step_by(0.002);
    assert_eq!(count() - before, 0, "allocations on a Δt change");
}

#[test]
fn a_control_tick_over_the_simulated_bus_does_not_allocate() {
    use ccp::can::protocol::Foot;
    use ccp::control::lowlevel::LowLevelParams;
    use ccp::control::primitive::{Kind, Motion, MotionParams, Theta};
    use ccp::control::runner::{Controller, JointSetup};
    use ccp::control::safety::SafetyParams;
    use ccp::sim::bus::SimKneeBus;
    use ccp::sim::knee::{KneeParams, KneePlant};
    use ccp::sim::pilot::{Layout, Pilot, Protocol};
    use ccp::sim::sensors::SensorParams;

    let w: Vec<f64> = (0..25).map(|i| (i as f64).sin()).collect();
    let dmp = Dmp::new(
        DmpParams::default(),
        Kernels::paper(25, 2.0).unwrap(),
        w,
        0.1,
        0.1,
        1.1,
    )
    .unwrap();
    let theta = Theta {
        c_k: 2.0,
        c_d: 0.5,
        k_p: 40.0,
        k_d: 1.0,
    };
    let motion = Motion::new(Kind::Ccp(theta), dmp, MotionParams::default()).unwrap();
    let pilot = Pilot::new(Protocol::paper_sine(), Layout::Knee).unwrap();
    let plant = KneePlant::new(KneeParams::default(), pilot.sample(0.0).angle[0]);
    let bus = SimKneeBus::new(plant, pilot, &SensorParams::default(), 1_000_000, 1);
    let setup = JointSetup {
        name: "knee".into(),
        motion,
        low_level: LowLevelParams::default(),
        safety: SafetyParams::default(),
        foot: Foot::Left,
    };
    let mut c = Controller::new(bus, vec![setup]).unwrap();
    for k in 0..10 {
        c.tick(k * 1_000_000);
    }
    // Ticks 10 ms to 1.09 s lie inside the first gait cycle (no heel strike, so no refit).
    let before = count();
    for k in 10..1090 {
        c.tick(k * 1_000_000);
    }
    assert_eq!(count() - before, 0, "allocations in 1080 control ticks");
}
