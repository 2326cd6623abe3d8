//! The worst control tick of a simulated exoskeleton walk with learning on, in instructions.
//!
//! The walk: pilot B on the 4-joint exoskeleton (sim:hualex, 1 kHz), 8 free, 8 fast and 8 free
//! cycles, CCP from Θ = (0, 0, 1, 0) with the shipped free-walking hip and knee primitives,
//! learning online per joint with the settings of data/config/hualex-learn.ron (PI^BB, K = 4
//! roll-outs and an evaluation cycle per update). A tick is what `run --learn` does every
//! period on the control thread, less the session: each learner's Θ into its joint, the
//! controller's tick (receive and decode the state frames, E2E checks, the safety supervisor,
//! the motion hierarchies with their refits at the heel strikes, the low level, encoding and
//! sending the commands) and the learners' step costs and heel strikes (roll-out ends and
//! updates). The simulated world behind the bus (nodes, sensors, plant) is not counted.
//!
//! Run natively (`cargo bench --bench worst_tick`) it times every tick with the wall clock and
//! prints the distribution (on a shared machine the maximum is mostly the machine). With
//! `--count` it runs itself under `valgrind --tool=callgrind` with collection only inside the
//! ticks and a dump after each (client requests, `common::callgrind`), and reports the
//! instructions of every tick: the worst, by kind of tick, and the budget on a Cortex-A72/A76
//! (docs/performance.md). `make bench-worst-tick` runs that. `--profile-tick K` counts only
//! tick K and keeps callgrind's file of it (target/worst-tick-K.callgrind) for
//! `callgrind_annotate`: where that tick's instructions go, function by function. `--fits`
//! counts only the fits of `fit-dmp` (`make bench-fits`) and keeps target/fits.callgrind.

use ccp::can::{Bus, BusError, Frame};
use ccp::control::primitive::{Kind, Motion, MotionParams, Theta};
use ccp::control::runner::Controller;
use ccp::dmp::{self, Dmp, FitOptions, Kernels, Solver};
use ccp::gait::conditions::Speed;
use ccp::gait::{cycles::demonstration, parse_csv};
use ccp::learn::schedule::{CostSample, LearnParams, Learner};
use ccp::sim::bus::SimHualexBus;
use ccp::sim::hualex::{HualexParams, HualexPlant};
use ccp::sim::pilot::{Layout, Pilot, PilotBody, Protocol};
use ccp::sim::sensors::SensorParams;
use std::cell::Cell;
use std::ffi::CString;
use std::rc::Rc;
use std::time::Instant;

mod common;
use common::callgrind;

const DT_NS: u64 = 1_000_000;
const WALK: &str = "free*8,fast*8,free*8";
/// Where `--count` has callgrind write its dumps.
const OUT_FILE: &str = "target/worst-tick.callgrind";

/// The simulated bus, its calls left out of the count: collection is switched off on entry and
/// back on at exit (only while counting, under valgrind).
struct Uncounted {
    bus: SimHualexBus,
    /// Whether the current tick is counted (collection is on around the bus calls).
    counting: Rc<Cell<bool>>,
}

impl Uncounted {
    fn outside<T>(&mut self, f: impl FnOnce(&mut SimHualexBus) -> T) -> T {
        let counting = self.counting.get();
        if counting {
            callgrind::toggle_collect();
        }
        let r = f(&mut self.bus);
        if counting {
            callgrind::toggle_collect();
        }
        r
    }
}

impl Bus for Uncounted {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, BusError> {
        self.outside(|b| b.receive(now_ns, out))
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), BusError> {
        self.outside(|b| b.send(now_ns, frame))
    }
}

/// The shipped free-walking hip and knee primitives for a stride of `period` s (what `run`
/// fits by default).
fn shipped_models(period: f64) -> [Dmp; 2] {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/gait/schwartz2008_free.csv"
    );
    let bytes = std::fs::read(path).expect("shipped gait curve");
    let cols = ["hip_flexion_mean_deg", "knee_flexion_mean_deg"].map(String::from);
    let data = parse_csv(&bytes[..], "free", &cols).unwrap();
    let demo = demonstration(&data, Some(period)).unwrap();
    let opts = FitOptions {
        params: Default::default(),
        kernels: Kernels::paper(25, 2.0).unwrap(),
        solver: Solver::Ls,
    };
    [0, 1].map(|j| dmp::fit(&opts, &demo.times_s, &demo.joints[j].y_rad).unwrap())
}

/// data/config/hualex-learn.ron's learning settings, read from the shipped file.
fn learn_params() -> LearnParams {
    ccp::config::RunConfig::parse(include_str!("../data/config/hualex-learn.ron"))
        .expect("the shipped hualex-learn.ron parses")
        .learning
}

struct Walk {
    controller: Controller<Uncounted>,
    /// Whether the tick being run is counted (shared with the bus).
    counting: Rc<Cell<bool>>,
    learners: Vec<Learner>,
    ticks: u64,
}

fn walk(counting: bool) -> Walk {
    let body = PilotBody::parse("B").unwrap();
    let protocol = Protocol::walk(WALK, body.leg_length_m()).unwrap();
    let ticks = (protocol.duration_s() * 1e9 / DT_NS as f64) as u64;
    let pilot = Pilot::new(protocol, Layout::TwoLegs).unwrap();
    let plant = HualexPlant::new(HualexParams::default(), &body, &pilot.sample(0.0));
    let bus = SimHualexBus::new(plant, pilot, &SensorParams::default(), DT_NS, 1);
    let period = Speed::Free.stride_period_s(body.leg_length_m());
    let models = shipped_models(period);
    let start = Theta {
        c_k: 0.0,
        c_d: 0.0,
        k_p: 1.0,
        k_d: 0.0,
    };
    let motion = MotionParams {
        coupling_lag_s: 0.025,
        ..MotionParams::default()
    };
    let setups = common::hualex_joints(|j| {
        Motion::new(Kind::Ccp(start), models[j % 2].clone(), motion).unwrap()
    });
    let learners = (0..4)
        .map(|j| {
            let seed = j as u64 + 1;
            let mut l = Learner::new(learn_params(), start, DT_NS as f64 * 1e-9, period, seed);
            l.reserve_cycles(200);
            l
        })
        .collect();
    let counting = Rc::new(Cell::new(counting));
    let bus = Uncounted {
        bus,
        counting: Rc::clone(&counting),
    };
    Walk {
        controller: Controller::new(bus, setups).unwrap(),
        counting,
        learners,
        ticks,
    }
}

/// What happened in a tick, as the label of its dump.
#[derive(Default, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Class {
    heel_strikes: u8,
    updates: u8,
    safe: bool,
}

impl Class {
    fn name(self) -> String {
        match (self.heel_strikes, self.updates) {
            (0, _) => "ordinary".into(),
            (h, 0) => format!("heel strike ({h} joints refit)"),
            (h, u) => format!("heel strike ({h} joints refit, {u} learning updates)"),
        }
    }
}

impl Walk {
    /// One tick of the control thread; what happened in it.
    fn tick(&mut self, k: u64) -> Class {
        let c = &mut self.controller;
        for (j, l) in self.learners.iter().enumerate() {
            c.motion_mut(j).set_theta(l.tick_theta());
        }
        let r = c.tick(k * DT_NS);
        let mut class = Class {
            safe: r.safe,
            ..Class::default()
        };
        for (j, l) in self.learners.iter_mut().enumerate() {
            let t = &r.joints[j];
            if t.heel_strike {
                class.heel_strikes += 1;
                if l.heel_strike().1.is_some() {
                    class.updates += 1;
                }
            }
            l.tick(CostSample::of(t));
        }
        class
    }
}

/// Under callgrind: every tick counted on its own (or only tick `only`), dumped with its index
/// and class.
fn counted(only: Option<u64>) {
    let mut w = walk(true);
    for k in 0..w.ticks {
        let counted = only.is_none_or(|o| o == k);
        w.counting.set(counted);
        if counted {
            callgrind::toggle_collect();
        }
        let class = w.tick(k);
        if counted {
            callgrind::toggle_collect();
            let c = class;
            dump(&format!(
                "tick {k} {} {} {}",
                c.heel_strikes, c.updates, c.safe as u8
            ));
            if only.is_some() {
                break;
            }
        }
    }
}

/// A knee-like cycle as a controller records it at `rate_hz`: tick times accumulated and a
/// noisy pilot angle (rad).
fn recorded_cycle(rate_hz: f64, period_s: f64) -> (Vec<f64>, Vec<f64>) {
    let n = (period_s * rate_hz).round() as usize;
    let (mut t, mut tick) = (Vec::with_capacity(n), 0.0);
    for _ in 0..n {
        t.push(tick);
        tick += 1.0 / rate_hz;
    }
    let y = t
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let p = std::f64::consts::TAU * t / period_s;
            0.5 - 0.45 * p.cos() + 0.1 * (2.0 * p).sin() + 0.002 * (i as f64 * 1.7).sin()
        })
        .collect();
    (t, y)
}

/// Under callgrind: one heel-strike refit of a 25-kernel primitive on its own, from the
/// cycle's samples (`Rls::update_cycle`), after four warm-up cycles; 1.1 s cycles at 1 kHz
/// and 500 Hz.
fn counted_refits() {
    use ccp::dmp::{DmpParams, Rls};
    for rate in [1000.0, 500.0] {
        let (t, y) = recorded_cycle(rate, 1.1);
        let mut rls =
            Rls::new(DmpParams::default(), Kernels::paper(25, 2.0).unwrap(), 0.1).unwrap();
        rls.reserve(t.len());
        for _ in 0..4 {
            rls.update_cycle(&t, &y).unwrap();
        }
        callgrind::toggle_collect();
        rls.update_cycle(&t, &y).unwrap();
        callgrind::toggle_collect();
        dump(&format!(
            "refit, 25 kernels, {} samples ({rate} Hz), from the cycle's samples (Rls::update_cycle)",
            t.len()
        ));
        // As `Motion` does it: the spline eliminated sample by sample during the cycle (not
        // counted here: it is in the ordinary ticks), the rest at the heel strike.
        let mut cycle = ccp::numeric::spline::SplineBuilder::with_capacity(t.len());
        for (&t, &y) in t.iter().zip(&y) {
            cycle.push(t, y);
        }
        callgrind::toggle_collect();
        rls.update_built(&mut cycle).unwrap();
        callgrind::toggle_collect();
        dump(&format!(
            "refit, 25 kernels, {} samples ({rate} Hz), at the heel strike, the spline built during the cycle (Rls::update_built)",
            t.len()
        ));
    }
}

/// Under callgrind: `fit-dmp`'s fits of the shipped free-walking curves (25 kernels, 51
/// samples), each solver: one fit from scratch of the knee curve (`dmp::fit`: the grid's
/// work and the fit) after a warm-up fit; a following fit with a kept `Fitter` (what every
/// curve after the first costs); the whole of `fit-dmp`'s fits of the file (a `Fitter` and
/// every angle column); the plain fit of before the first `h-worst` branch.
fn counted_fits() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/gait/schwartz2008_free.csv"
    );
    let bytes = std::fs::read(path).expect("shipped gait curve");
    let cols = ["knee_flexion_mean_deg".to_string()];
    let data = parse_csv(&bytes[..], "free", &cols).unwrap();
    let demo = demonstration(&data, Some(1.1)).unwrap();
    // Every angle column, as `fit-dmp` chooses them by default.
    let all = parse_csv(&bytes[..], "free", &[]).unwrap();
    let all = demonstration(&all, Some(1.1)).unwrap();
    // `CCP_FITS=lwr` (or `ls`): that solver's fits only, so that callgrind's first dump is its
    // fit from scratch (callgrind_annotate reads the functions of the first part only).
    let only = std::env::var("CCP_FITS").ok();
    for solver in [Solver::Ls, Solver::Lwr] {
        if only.as_deref().is_some_and(|s| s != solver.name()) {
            continue;
        }
        let opts = FitOptions {
            params: Default::default(),
            kernels: Kernels::paper(25, 2.0).unwrap(),
            solver,
        };
        let (t, y) = (&demo.times_s, &demo.joints[0].y_rad);
        std::hint::black_box(dmp::fit(&opts, t, y).unwrap());
        callgrind::toggle_collect();
        std::hint::black_box(dmp::fit(&opts, t, y).unwrap());
        callgrind::toggle_collect();
        dump(&format!(
            "fit-dmp {} fit, 25 kernels, 51 samples of the shipped knee curve (dmp::fit: the grid's work and the fit)",
            solver.name()
        ));
        let mut fitter = dmp::Fitter::new(&opts).unwrap();
        std::hint::black_box(fitter.fit(t, y).unwrap());
        callgrind::toggle_collect();
        std::hint::black_box(fitter.fit(t, y).unwrap());
        callgrind::toggle_collect();
        dump(&format!(
            "fit-dmp {} fit of a following curve, the same (Fitter::fit with the grid's work kept)",
            solver.name()
        ));
        callgrind::toggle_collect();
        let mut fitter = dmp::Fitter::new(&opts).unwrap();
        for j in &all.joints {
            std::hint::black_box(fitter.fit(&all.times_s, &j.y_rad).unwrap());
        }
        callgrind::toggle_collect();
        dump(&format!(
            "fit-dmp {} fits of the {} angle curves of the shipped free-walking file (Fitter::new, then Fitter::fit each)",
            solver.name(),
            all.joints.len()
        ));
        // The same fit as before this branch: the targets as `dmp::fit` forms them, then the
        // plain regression.
        callgrind::toggle_collect();
        let ft = dmp::ForcingTargets::from_cycle(&opts.params, t, y).unwrap();
        std::hint::black_box(match solver {
            Solver::Ls => dmp::fit::plain::least_squares(&opts.kernels, &ft),
            Solver::Lwr => dmp::fit::plain::lwr(&opts.kernels, &ft),
        });
        callgrind::toggle_collect();
        dump(&format!(
            "the same {} fit as before this branch (every kernel, f64::exp, dense normal equations)",
            solver.name()
        ));
    }
}

/// Dumps the events collected since the last dump, labelled.
fn dump(label: &str) {
    callgrind::dump_stats_at(&CString::new(label).unwrap());
}

/// Natively: the wall time of every tick.
fn timed() {
    let mut w = walk(false);
    let mut times: Vec<(f64, Class)> = Vec::with_capacity(w.ticks as usize);
    for k in 0..w.ticks {
        let start = Instant::now();
        let class = w.tick(k);
        times.push((start.elapsed().as_secs_f64() * 1e6, class));
    }
    println!(
        "worst_tick (wall clock, {} ticks of {WALK}, pilot B, learning on)",
        w.ticks
    );
    report(&times, "µs");
}

/// The distribution of per-tick costs, overall and by class.
fn report(costs: &[(f64, Class)], unit: &str) {
    let mut classes: Vec<Class> = costs.iter().map(|c| c.1).collect();
    classes.sort();
    classes.dedup();
    println!("| ticks | n | p50 | p99 | max ({unit}) |\n|---|---|---|---|---|");
    let row = |name: &str, mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        println!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} |",
            v.len(),
            q(0.5),
            q(0.99),
            q(1.0)
        );
    };
    row("all", costs.iter().map(|c| c.0).collect());
    for class in classes {
        let v = costs.iter().filter(|c| c.1 == class).map(|c| c.0).collect();
        let safe = if class.safe { ", safe state" } else { "" };
        row(&format!("{}{safe}", class.name()), v);
    }
}

/// Runs the walk under callgrind counting only tick `k`, and keeps callgrind's file of it
/// for `callgrind_annotate` (where that tick's instructions go, function by function).
fn profile(k: u64) {
    let out = format!("target/worst-tick-{k}.callgrind");
    run_callgrind(&out, &["--counted", "--only-tick", &k.to_string()]);
    println!("tick {k}: callgrind_annotate {out}");
}

/// This benchmark under valgrind's callgrind with `args`, its dumps combined into `out`.
fn run_callgrind(out: &str, args: &[&str]) {
    let exe = std::env::current_exe().unwrap();
    let status = std::process::Command::new("valgrind")
        .args([
            "--tool=callgrind",
            "--collect-atstart=no",
            "--combine-dumps=yes",
            "--dump-instr=no",
            "--dump-line=no",
            &format!("--callgrind-out-file={out}"),
        ])
        .arg(exe)
        .args(args)
        .stderr(std::process::Stdio::null())
        .status()
        .expect("valgrind (install it: apt-get install valgrind)");
    assert!(status.success(), "valgrind: {status}");
}

/// Runs this benchmark under callgrind and reports the instructions of every tick.
fn count() {
    run_callgrind(OUT_FILE, &["--counted"]);
    let text = std::fs::read_to_string(OUT_FILE).unwrap();
    let (labelled, costs) = parse_dumps(&text);
    for (label, i) in labelled {
        println!("{label}: {i} instructions");
    }
    let walk_ticks = costs.len();
    println!(
        "worst_tick (instructions, callgrind, {walk_ticks} ticks of {WALK}, pilot B, learning on)"
    );
    let thousands: Vec<(f64, Class)> = costs.iter().map(|&(_, i, c)| (i as f64 / 1e3, c)).collect();
    report(&thousands, "thousand instructions");
    let mut worst = costs.clone();
    worst.sort_by_key(|c| std::cmp::Reverse(c.1));
    println!("\nThe ten worst ticks:");
    for (k, i, c) in worst.iter().take(10) {
        println!(
            "- tick {k} ({:.3} s): {i} instructions, {}",
            *k as f64 * 1e-3,
            c.name()
        );
    }
    let max = worst[0].1 as f64;
    println!("\nCortex-A72 at 1.5 GHz (Raspberry Pi 4), 1 instruction per cycle: {:.0} µs; Cortex-A76 at 2.4 GHz (Raspberry Pi 5), 1.5 instructions per cycle: {:.0} µs", max / 1.5e3, max / (1.5 * 2.4e3));
    let _ = std::fs::remove_file(OUT_FILE);
}

/// Runs only the fits under callgrind and reports their instructions; keeps callgrind's file
/// (target/fits.callgrind) for `callgrind_annotate`: where a fit's instructions go.
fn count_fits() {
    let out = "target/fits.callgrind";
    run_callgrind(out, &["--counted", "--fits"]);
    let text = std::fs::read_to_string(out).unwrap();
    for (label, i) in parse_dumps(&text).0 {
        println!("{label}: {i} instructions");
    }
    println!("callgrind_annotate {out}");
}

/// The dumps: (label, instructions) of every labelled one, and (tick, instructions, class)
/// of every `tick K h u s`.
type Dumps = (Vec<(String, u64)>, Vec<(u64, u64, Class)>);

fn parse_dumps(text: &str) -> Dumps {
    let (mut labelled, mut ticks) = (Vec::new(), Vec::new());
    let mut label: Option<&str> = None;
    for line in text.lines() {
        if let Some(desc) = line.strip_prefix("desc: Trigger: Client Request: ") {
            label = Some(desc);
        } else if let Some(total) = line.strip_prefix("totals: ") {
            let total = total.trim().parse().unwrap();
            match label.take() {
                Some(desc) if desc.starts_with("tick ") => {
                    let f: Vec<u64> = desc[5..].split(' ').map(|v| v.parse().unwrap()).collect();
                    let class = Class {
                        heel_strikes: f[1] as u8,
                        updates: f[2] as u8,
                        safe: f[3] == 1,
                    };
                    ticks.push((f[0], total, class));
                }
                Some(desc) => labelled.push((desc.to_string(), total)),
                None => {}
            }
        }
    }
    (labelled, ticks)
}

/// The value after `flag` on the command line, as a tick index.
fn tick_arg(args: &[String], flag: &str) -> Option<u64> {
    let at = args.iter().position(|a| a == flag)?;
    let value = args.get(at + 1).and_then(|v| v.parse().ok());
    Some(value.unwrap_or_else(|| panic!("{flag} takes a tick index")))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--counted") {
        assert!(
            callgrind::running_on_valgrind(),
            "--counted runs under valgrind"
        );
        if args.iter().any(|a| a == "--fits") {
            counted_fits();
            return;
        }
        let only = tick_arg(&args, "--only-tick");
        if only.is_none() {
            counted_fits();
            counted_refits();
        }
        counted(only);
    } else if args.iter().any(|a| a == "--fits") {
        count_fits();
    } else if let Some(k) = tick_arg(&args, "--profile-tick") {
        profile(k);
    } else if args.iter().any(|a| a == "--count") {
        count();
    } else {
        timed();
    }
}
