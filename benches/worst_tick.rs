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
//! `--count --refits` counts only the heel-strike refits of the lines above the walk (a quick
//! check of a change to the refit: seconds instead of the walk's minutes).
//!
//! Built for aarch64, `--count` runs itself under `qemu-aarch64` with the counting plugin
//! benches/qemu/insn_count.c (named by `CCP_QEMU_INSN_PLUGIN`) instead, and reports AArch64
//! instructions; `--summary FILE` writes the numbers for `--compare A B`, which prints two
//! builds side by side (`make bench-worst-tick-aarch64`: portable and NEON).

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

/// The distribution of per-tick costs, overall and by class; the table's rows (name, n,
/// p50, p99, max).
fn report(costs: &[(f64, Class)], unit: &str) -> Vec<(String, usize, f64, f64, f64)> {
    let mut classes: Vec<Class> = costs.iter().map(|c| c.1).collect();
    classes.sort();
    classes.dedup();
    println!("| ticks | n | p50 | p99 | max ({unit}) |\n|---|---|---|---|---|");
    let mut rows = Vec::new();
    let mut row = |name: &str, mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        println!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} |",
            v.len(),
            q(0.5),
            q(0.99),
            q(1.0)
        );
        rows.push((name.to_string(), v.len(), q(0.5), q(0.99), q(1.0)));
    };
    row("all", costs.iter().map(|c| c.0).collect());
    for class in classes {
        let v = costs.iter().filter(|c| c.1 == class).map(|c| c.0).collect();
        let safe = if class.safe { ", safe state" } else { "" };
        row(&format!("{}{safe}", class.name()), v);
    }
    rows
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

/// What this build runs: the architecture and, on AArch64, whether the NEON or the portable
/// build of the refit's loops.
fn build_name() -> &'static str {
    if cfg!(target_arch = "aarch64") {
        if cfg!(feature = "portable-aarch64") {
            "aarch64, portable"
        } else {
            "aarch64, NEON"
        }
    } else if cfg!(target_arch = "x86_64") {
        "x86-64, AVX2 where the CPU has it"
    } else {
        "portable"
    }
}

/// The counted run's dumps as (label, instructions), in order: callgrind's combined dump file
/// on x86-64, the QEMU plugin's counts beside the labels the run wrote on AArch64.
fn counted_dumps(extra: &[&str]) -> (&'static str, Vec<(String, u64)>) {
    if cfg!(target_arch = "aarch64") {
        let (counts_file, labels_file) = ("target/worst-tick.counts", "target/worst-tick.labels");
        run_qemu(counts_file, labels_file, extra);
        let read = |p: &str| std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{p}: {e}"));
        let (c, l) = (read(counts_file), read(labels_file));
        let counts: Vec<u64> = c.lines().map(|v| v.trim().parse().unwrap()).collect();
        let labels: Vec<String> = l.lines().map(String::from).collect();
        assert_eq!(
            counts.len(),
            labels.len(),
            "{counts:?} counts and {labels:?} labels: the plugin and the run disagree"
        );
        let _ = (
            std::fs::remove_file(counts_file),
            std::fs::remove_file(labels_file),
        );
        (
            "AArch64 instructions, qemu plugin",
            labels.into_iter().zip(counts).collect(),
        )
    } else {
        run_callgrind(OUT_FILE, &[&["--counted"], extra].concat());
        let text = std::fs::read_to_string(OUT_FILE).unwrap();
        let _ = std::fs::remove_file(OUT_FILE);
        ("instructions, callgrind", parse_dumps(&text))
    }
}

/// This benchmark (the aarch64 build) under qemu-aarch64 with the counting plugin
/// (benches/qemu/insn_count.c, built by `make bench-worst-tick-aarch64`, named by
/// `CCP_QEMU_INSN_PLUGIN`): the counts into `counts`, the labels into `labels`.
fn run_qemu(counts: &str, labels: &str, extra: &[&str]) {
    let plugin = std::env::var("CCP_QEMU_INSN_PLUGIN").unwrap_or_else(|_| {
        panic!(
            "CCP_QEMU_INSN_PLUGIN must name the plugin (make bench-worst-tick-aarch64 builds it)"
        )
    });
    let exe = std::env::current_exe().unwrap();
    let status = std::process::Command::new("qemu-aarch64")
        .arg("-plugin")
        .arg(format!("{plugin},out={counts}"))
        .arg(exe)
        .args(["--counted", "--labels", labels])
        .args(extra)
        .status()
        .expect("qemu-aarch64 (make aarch64-tools installs it)");
    assert!(status.success(), "qemu-aarch64: {status}");
}

/// Runs this benchmark under an instruction counter (callgrind, or on AArch64 QEMU's plugin)
/// and reports the instructions of every tick; with `summary`, also writes the numbers to
/// that file for `--compare`.
fn count(summary: Option<&str>, refits_only: bool) {
    let extra: &[&str] = if refits_only { &["--refits"] } else { &[] };
    let (counter, dumps) = counted_dumps(extra);
    let (labelled, costs) = classify(dumps);
    let mut lines = vec![format!("build\t{}", build_name())];
    println!("build: {}", build_name());
    for (label, i) in &labelled {
        println!("{label}: {i} instructions");
        lines.push(format!("{label}\t{i}"));
    }
    if costs.is_empty() {
        // `--refits`: the refits only, no walk.
        if let Some(path) = summary {
            std::fs::write(path, lines.join("\n") + "\n").unwrap_or_else(|e| panic!("{path}: {e}"));
        }
        return;
    }
    let walk_ticks = costs.len();
    println!("worst_tick ({counter}, {walk_ticks} ticks of {WALK}, pilot B, learning on)");
    let thousands: Vec<(f64, Class)> = costs.iter().map(|&(_, i, c)| (i as f64 / 1e3, c)).collect();
    for (name, n, p50, p99, max) in report(&thousands, "thousand instructions") {
        lines.push(format!(
            "ticks: {name} (n = {n}): p50, p99, max\t{:.0}, {:.0}, {:.0}",
            p50 * 1e3,
            p99 * 1e3,
            max * 1e3
        ));
    }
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
    let (a72, a76) = (max / 1.5e3, max / (1.5 * 2.4e3));
    println!("\nCortex-A72 at 1.5 GHz (Raspberry Pi 4), 1 instruction per cycle: {a72:.0} µs; Cortex-A76 at 2.4 GHz (Raspberry Pi 5), 1.5 instructions per cycle: {a76:.0} µs");
    lines.push(format!(
        "worst tick on a Cortex-A72 at 1.5 GHz, 1 instruction a cycle (µs)\t{a72:.0}"
    ));
    lines.push(format!(
        "worst tick on a Cortex-A76 at 2.4 GHz, 1.5 instructions a cycle (µs)\t{a76:.0}"
    ));
    if let Some(path) = summary {
        std::fs::write(path, lines.join("\n") + "\n").unwrap_or_else(|e| panic!("{path}: {e}"));
    }
}

/// Prints the summaries of two `--count --summary` runs side by side (a Markdown table).
fn compare(a: &str, b: &str) {
    let read = |p: &str| -> Vec<(String, String)> {
        std::fs::read_to_string(p)
            .unwrap_or_else(|e| panic!("{p}: {e}"))
            .lines()
            .filter_map(|l| l.split_once('\t'))
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    };
    let (a, b) = (read(a), read(b));
    let get = |v: &[(String, String)], k: &str| {
        v.iter()
            .find(|(key, _)| key == k)
            .map_or("—".to_string(), |(_, v)| v.clone())
    };
    println!(
        "| | {} | {} |\n|---|---|---|",
        get(&a, "build"),
        get(&b, "build")
    );
    let mut keys: Vec<&String> = a.iter().map(|(k, _)| k).collect();
    keys.extend(
        b.iter()
            .map(|(k, _)| k)
            .filter(|k| !a.iter().any(|(ka, _)| ka == *k)),
    );
    for k in keys.into_iter().filter(|k| k.as_str() != "build") {
        println!("| {k} | {} | {} |", get(&a, k), get(&b, k));
    }
}

/// Runs only the fits under callgrind and reports their instructions; keeps callgrind's file
/// (target/fits.callgrind) for `callgrind_annotate`: where a fit's instructions go.
fn count_fits() {
    let out = "target/fits.callgrind";
    run_callgrind(out, &["--counted", "--fits"]);
    let text = std::fs::read_to_string(out).unwrap();
    for (label, i) in parse_dumps(&text) {
        println!("{label}: {i} instructions");
    }
    println!("callgrind_annotate {out}");
}

/// The dumps of callgrind's combined file as (label, instructions), in order.
fn parse_dumps(text: &str) -> Vec<(String, u64)> {
    let mut dumps = Vec::new();
    let mut label: Option<&str> = None;
    for line in text.lines() {
        if let Some(desc) = line.strip_prefix("desc: Trigger: Client Request: ") {
            label = Some(desc);
        } else if let Some(total) = line.strip_prefix("totals: ") {
            let total = total.trim().parse().unwrap();
            if let Some(desc) = label.take() {
                dumps.push((desc.to_string(), total));
            }
        }
    }
    dumps
}

/// The dumps: (label, instructions) of every labelled one, and (tick, instructions, class)
/// of every `tick K h u s`.
type Dumps = (Vec<(String, u64)>, Vec<(u64, u64, Class)>);

fn classify(dumps: Vec<(String, u64)>) -> Dumps {
    let (mut labelled, mut ticks) = (Vec::new(), Vec::new());
    for (desc, total) in dumps {
        match desc.strip_prefix("tick ") {
            Some(fields) => {
                let f: Vec<u64> = fields.split(' ').map(|v| v.parse().unwrap()).collect();
                let class = Class {
                    heel_strikes: f[1] as u8,
                    updates: f[2] as u8,
                    safe: f[3] == 1,
                };
                ticks.push((f[0], total, class));
            }
            None => labelled.push((desc, total)),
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

/// The value after `flag` on the command line.
fn str_arg<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    let at = args.iter().position(|a| a == flag)?;
    let value = args.get(at + 1).map(String::as_str);
    Some(value.unwrap_or_else(|| panic!("{flag} takes a value")))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--counted") {
        let labels = str_arg(&args, "--labels");
        assert!(
            callgrind::running_on_valgrind() || (cfg!(target_arch = "aarch64") && labels.is_some()),
            "--counted runs under valgrind (or on AArch64 under qemu with the plugin, --labels FILE)"
        );
        if args.iter().any(|a| a == "--fits") {
            counted_fits();
            return;
        }
        let only = tick_arg(&args, "--only-tick");
        if args.iter().any(|a| a == "--refits") {
            counted_refits();
        } else {
            if only.is_none() {
                counted_fits();
                counted_refits();
            }
            counted(only);
        }
        if let Some(path) = labels {
            let text: String = callgrind::take_labels()
                .iter()
                .map(|l| l.clone() + "\n")
                .collect();
            std::fs::write(path, text).unwrap_or_else(|e| panic!("{path}: {e}"));
        }
    } else if args.iter().any(|a| a == "--fits") {
        count_fits();
    } else if let Some(k) = tick_arg(&args, "--profile-tick") {
        profile(k);
    } else if let Some(at) = args.iter().position(|a| a == "--compare") {
        match (args.get(at + 1), args.get(at + 2)) {
            (Some(a), Some(b)) => compare(a, b),
            _ => panic!("--compare takes two summary files"),
        }
    } else if args.iter().any(|a| a == "--count") {
        let refits_only = args.iter().any(|a| a == "--refits");
        count(str_arg(&args, "--summary"), refits_only);
    } else {
        timed();
    }
}
