//! Simulation speed: simulated seconds per wall second of the knee platform under the CCP
//! controller (one control tick = bus receive, decode, supervisor, CCP step, low level, encode,
//! send, plant RK4 step, sensors), without logging and with full session logging (into a
//! discarding stream, so the disk is not measured). Criterion reports the time for one
//! simulated second; real-time factor = 1 s / that time.

use ccp::can::protocol::Foot;
use ccp::control::lowlevel::LowLevelParams;
use ccp::control::primitive::{Kind, Motion, MotionParams, Theta};
use ccp::control::runner::{Controller, JointSetup};
use ccp::control::safety::SafetyParams;
use ccp::session::{self, Header, Record, SessionWriter, WriterOptions};
use ccp::sim::bus::SimKneeBus;
use ccp::sim::pilot::{Layout, Pilot, Protocol};
use ccp::sim::sensors::SensorParams;
use criterion::{criterion_group, criterion_main, Criterion};

mod common;

/// The hand-set Θ of the benchmarks.
const THETA: Theta = Theta {
    c_k: 2.0,
    c_d: 0.0,
    k_p: 40.0,
    k_d: 0.0,
};

/// A 25-kernel primitive fitted to one sine-shaped cycle of `period` seconds.
fn sine_model(period: f64) -> ccp::dmp::Dmp {
    common::cycle_model(period, |p| 0.5 - 0.45 * (std::f64::consts::TAU * p).cos())
}

fn controller() -> Controller<SimKneeBus> {
    let motion = Motion::new(Kind::Ccp(THETA), sine_model(1.1), MotionParams::default()).unwrap();
    common::knee_controller(Protocol::learning(1, 200), motion)
}

fn one_second(
    c: &mut Controller<SimKneeBus>,
    k: &mut u64,
    mut log: impl FnMut(&ccp::control::runner::TickReport, &ccp::sim::bus::Truth),
) {
    for _ in 0..1000 {
        let r = c.tick(*k * 1_000_000);
        log(&r, c.bus().truth());
        *k += 1;
    }
}

fn knee(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("sim_knee_one_simulated_second");
    g.sample_size(20);
    g.bench_function("no_logging", |b| {
        let (mut c, mut k) = (controller(), 0u64);
        b.iter(|| one_second(&mut c, &mut k, |_, _| {}))
    });
    g.bench_function("full_logging", |b| {
        let header = Header {
            pilot_truth: true,
            ..Header::new(&["knee"], "()")
        };
        let (writer, mut sink) = SessionWriter::create(
            &header,
            session::Output::Stream(Box::new(std::io::sink())),
            WriterOptions::default(),
        )
        .unwrap();
        let (mut c, mut k) = (controller(), 0u64);
        b.iter(|| {
            one_second(&mut c, &mut k, |r, truth| {
                sink.push_or_wait(Record::JointState(
                    r.joint_state(0, Some(truth.strap_torque_nm[0])),
                ));
                let mut pt = session::PilotTruth::new(r.t_ns);
                pt.push(0, truth.pilot.angle[0], truth.pilot.velocity[0]);
                sink.push_or_wait(Record::PilotTruth(pt));
            })
        });
        drop(sink);
        writer.finish().unwrap();
    });
    g.finish();
}

fn hualex_controller() -> Controller<ccp::sim::bus::SimHualexBus> {
    use ccp::sim::hualex::{HualexParams, HualexPlant};
    use ccp::sim::pilot::PilotBody;
    let body = PilotBody::parse("B").unwrap();
    let protocol = Protocol::walk("free*100,fast*100", body.leg_length_m()).unwrap();
    let period = protocol.cycles[0].period_s;
    let pilot = Pilot::new(protocol, Layout::TwoLegs).unwrap();
    let plant = HualexPlant::new(HualexParams::default(), &body, &pilot.sample(0.0));
    let bus =
        ccp::sim::bus::SimHualexBus::new(plant, pilot, &SensorParams::default(), 1_000_000, 1);
    let (model, theta) = (sine_model(period), THETA);
    let setups = (0..4)
        .map(|j| JointSetup {
            name: ["left_hip", "left_knee", "right_hip", "right_knee"][j].into(),
            motion: Motion::new(Kind::Ccp(theta), model.clone(), MotionParams::default()).unwrap(),
            low_level: if j % 2 == 0 {
                LowLevelParams::hip()
            } else {
                LowLevelParams::default()
            },
            safety: if j % 2 == 0 {
                SafetyParams::hip()
            } else {
                SafetyParams::default()
            },
            foot: if j < 2 { Foot::Left } else { Foot::Right },
        })
        .collect();
    Controller::new(bus, setups).unwrap()
}

fn hualex(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("sim_hualex_one_simulated_second");
    g.sample_size(20);
    g.bench_function("no_logging", |b| {
        let (mut c, mut k) = (hualex_controller(), 0u64);
        b.iter(|| {
            for _ in 0..1000 {
                c.tick(k * 1_000_000);
                k += 1;
            }
        })
    });
    g.bench_function("full_logging", |b| {
        let names = ["left_hip", "left_knee", "right_hip", "right_knee"];
        let header = Header {
            pilot_truth: true,
            ..Header::new(&names, "()")
        };
        let (writer, mut sink) = SessionWriter::create(
            &header,
            session::Output::Stream(Box::new(std::io::sink())),
            WriterOptions::default(),
        )
        .unwrap();
        let (mut c, mut k) = (hualex_controller(), 0u64);
        b.iter(|| {
            for _ in 0..1000 {
                let r = c.tick(k * 1_000_000);
                let truth = *c.bus().truth();
                let mut pt = session::PilotTruth::new(r.t_ns);
                for j in 0..4 {
                    sink.push_or_wait(Record::JointState(
                        r.joint_state(j, Some(truth.strap_torque_nm[j])),
                    ));
                    pt.push(j as u8, truth.pilot.angle[j], truth.pilot.velocity[j]);
                }
                sink.push_or_wait(Record::PilotTruth(pt));
                k += 1;
            }
        });
        drop(sink);
        writer.finish().unwrap();
    });
    g.finish();
}

criterion_group!(benches, knee, hualex);
criterion_main!(benches);
