//! Learning speed: (1) a whole 100-cycle online learning run on the knee platform in simulated
//! time, without logging (the goal: ≤ 0.2 s wall); (2) the work a heel strike adds to
//! the control tick when it completes a batch — one PI² / PI^BB update from K = 4 roll-outs of
//! ρ = 50 steps — against the 1 ms control period, with a fresh workspace per call (what
//! `learn-ccp --mode update` does) and in a reused one (what the online learner does); (3) the
//! heel strike itself as the runtime calls it (`Learner::heel_strike`: the cycle's costs, the
//! roll-out record and, at the end of a batch, the update and the next cycle's exploration),
//! for an ordinary cycle end and for the one that completes a batch; (4) one replay roll-out
//! over 10 recorded cycles (`learn-ccp --mode replay` runs K + 1 of them per iteration).
//! A whole `ccp run --learn` with its session is timed by `make bench-logging`.

use ccp::control::controller::Controller;
use ccp::control::lowlevel::LowLevelParams;
use ccp::control::primitive::{Kind, Motion, MotionParams, Theta};
use ccp::control::safety::SafetyParams;
use ccp::learn::pi2::Workspace;
use ccp::learn::pi2::{Algorithm, Rollout};
use ccp::learn::schedule::{apply_update, apply_update_in, CostSample, LearnParams, Learner};
use ccp::sim::bus::SimKneeBus;
use ccp::sim::knee::KneeParams;
use ccp::sim::pilot::Protocol;
use ccp::sim::sensors::SensorParams;
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

mod common;

/// A 25-kernel primitive fitted to one knee-like sine cycle (5° to 60°) of `period` seconds.
fn sine_model(period: f64) -> ccp::dmp::Dmp {
    common::cycle_model(period, |p| {
        (5.0 + 27.5 * (1.0 - (std::f64::consts::TAU * p).cos())).to_radians()
    })
}

/// The shipped learning set-up (data/config/knee-learn.ron) as library values.
fn learn_params() -> LearnParams {
    let mut p = LearnParams {
        algorithm: Algorithm::PiBB,
        baseline: 100.0,
        sigma: [40.0, 4.0, 0.0, 0.01],
        theta_min: [0.0, 0.0, 1.0, 0.0],
        theta_max: [200.0, 100.0, 1.0, 0.2],
        ..LearnParams::default()
    };
    p.update.temperature_h = 10.0;
    p
}

fn controller(protocol: Protocol, theta: Theta) -> Controller<SimKneeBus> {
    let motion = MotionParams {
        coupling_lag_s: 0.025,
        ..MotionParams::default()
    };
    let motion = Motion::new(Kind::Ccp(theta), sine_model(1.1), motion).unwrap();
    common::knee_controller(protocol, motion)
}

/// What `run --learn` does per tick, without the session.
fn learning_run(cycles: usize) -> Theta {
    let protocol = Protocol::learning(1, cycles);
    let ticks = (protocol.duration_s() * 1000.0) as u64;
    let period = protocol.cycles[0].period_s;
    let start = Theta {
        c_k: 0.0,
        c_d: 0.0,
        k_p: 1.0,
        k_d: 0.0,
    };
    let mut c = controller(protocol, start);
    let mut l = Learner::new(learn_params(), start, 0.001, period, 1);
    for k in 0..ticks {
        c.motion_mut(0).set_theta(l.tick_theta());
        let r = c.tick(k * 1_000_000);
        if r.joints[0].heel_strike {
            l.heel_strike();
        }
        l.tick(CostSample::of(&r.joints[0]));
    }
    l.theta()
}

fn online(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("learn_knee_online");
    g.sample_size(10);
    g.bench_function("100_cycles_no_logging", |b| b.iter(|| learning_run(100)));
    g.finish();
}

fn update(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("learn_update_k4_rho50");
    let rollouts: Vec<Rollout> = (0..4)
        .map(|k| Rollout {
            eps: (0..50)
                .map(|i| [0.1 * k as f64, 0.01 * i as f64, 1.0, 0.01])
                .collect(),
            cost: (0..50).map(|i| (i * (k + 1)) as f64).collect(),
        })
        .collect();
    let theta = [1.0, 0.1, 1.0, 0.01];
    for alg in [Algorithm::Pi2, Algorithm::PiBB] {
        let p = LearnParams {
            algorithm: alg,
            ..learn_params()
        };
        g.bench_function(format!("{alg:?}"), |b| {
            b.iter(|| apply_update(&theta, &rollouts, &p).unwrap())
        });
        let mut ws = Workspace::new(p.update.steps, rollouts.len());
        g.bench_function(format!("{alg:?}_reused_workspace"), |b| {
            b.iter(|| apply_update_in(&mut ws, &theta, &rollouts, &p).unwrap())
        });
    }
    g.finish();
}

/// A knee learner fed `cycles` synthetic gait cycles of `period` seconds (a cost that varies
/// with the step, angles a few degrees apart), each ended by its heel strike; returns it just
/// before the next heel strike, and whether that one ended the batch with an update.
fn learner_before_heel_strike(cycles: usize, period: f64) -> (Learner, bool) {
    let start = Theta {
        c_k: 0.0,
        c_d: 0.0,
        k_p: 1.0,
        k_d: 0.0,
    };
    let mut l = Learner::new(learn_params(), start, 0.001, period, 1);
    let ticks = (period * 1000.0) as usize;
    let feed = |l: &mut Learner, c: usize| {
        for i in 0..ticks {
            let phase = i as f64 / ticks as f64;
            let theta_h = (30.0 * (std::f64::consts::TAU * phase).sin()).to_radians();
            l.tick(CostSample {
                r: 1.0 + (c + i % 7) as f64,
                theta_e: theta_h + 0.02 * (1.0 + phase),
                theta_h,
            });
        }
    };
    for c in 0..cycles {
        feed(&mut l, c);
        l.heel_strike();
    }
    feed(&mut l, cycles);
    let updates = l.clone().heel_strike().1.is_some();
    (l, updates)
}

fn heel_strike(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("learn_heel_strike");
    let period = 1.1;
    // The first cycle end that completes a batch (warm-up and K noisy roll-outs before it),
    // and an ordinary one (the first noisy roll-out's end).
    let update_at = (1..20)
        .find(|&n| learner_before_heel_strike(n, period).1)
        .expect("a batch completes within 20 cycles");
    for (name, cycles) in [("cycle_end", 1), ("batch_end_update", update_at)] {
        let (l, updates) = learner_before_heel_strike(cycles, period);
        assert_eq!(updates, name == "batch_end_update", "{name}");
        g.bench_function(name, |b| {
            // The learner is returned, so that its drop (a free of its buffers) is not timed.
            b.iter_batched(
                || l.clone(),
                |mut l| {
                    let r = l.heel_strike();
                    (l, r)
                },
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

fn replay(cr: &mut Criterion) {
    use ccp::learn::replay::{PlantModel, ReplayJoint, ReplaySetup};
    use ccp::learn::schedule::CostSignal;
    // Ten recorded cycles: sine cycles of 1.1 s sampled at 51 phases.
    let cycles = (0..10)
        .map(|_| {
            let y = (0..51)
                .map(|i| {
                    let phi = i as f64 / 50.0;
                    (5.0 + 27.5 * (1.0 - (std::f64::consts::TAU * phi).cos())).to_radians()
                })
                .collect();
            (1.1, vec![y])
        })
        .collect();
    let world = ReplaySetup {
        plant: PlantModel::Knee(KneeParams::default()),
        sensors: SensorParams::default(),
        motion: MotionParams {
            coupling_lag_s: 0.025,
            ..MotionParams::default()
        },
        joints: vec![ReplayJoint {
            name: "knee".into(),
            model: sine_model(1.1),
            low_level: LowLevelParams::default(),
            safety: SafetyParams::default(),
            foot: ccp::can::protocol::Foot::Left,
        }],
        protocol: Protocol::recorded("bench", cycles).unwrap(),
        dt_ns: 1_000_000,
    };
    let eps = vec![vec![[0.0; 4]; 50]];
    let mut g = cr.benchmark_group("learn_replay");
    g.sample_size(10);
    g.bench_function("one_rollout_10_cycles", |b| {
        b.iter(|| {
            world
                .rollout(&[[80.0, 0.0, 1.0, 0.02]], &eps, CostSignal::Step, 1)
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, online, update, heel_strike, replay);
criterion_main!(benches);
