//! Fault injection on the simulated bus (issue 7): each scenario of `data/faults/` run through
//! the real binary. Every scenario checks what must hold whatever the fault — every control
//! tick logged (contiguous `seq` on every joint), |torque| never above the joint's limit, zero
//! torque from the safe state's tick on — and the outcome its file states in its header
//! (`// expect: none` or `// expect: <kind> ms=<from>..<to>`: the exit code, the one
//! `/safety/event`, its kind and its time after the fault). The tests add what is particular
//! to a fault: losses counted, bad frames counted, Θ within its bounds.

use crate::common::{repo, validate, Workdir};
use ccp::session::{self, Decoded, Record};

/// Every scenario in `data/faults/`; a new file without a test fails
/// `every_scenario_has_a_test`.
const SCENARIOS: &[&str] = &[
    "ak-bus-off",
    "ak-error",
    "ak-over-current",
    "ak-over-temperature",
    "ak-silent",
    "bitflip-2",
    "bitflip-5",
    "burst-10",
    "burst-30",
    "cia402-bus-off",
    "cia402-emcy",
    "cia402-over-current",
    "cia402-over-temperature",
    "cia402-silent",
    "corrupt-crc",
    "delay-30ms",
    "delay-5ms",
    "estop",
    "hualex-loss-10pct",
    "inclinometer-range",
    "learner-diverging",
    "loss-10pct",
    "loss-1pct",
    "loss-50pct",
    "nan-encoder",
    "nan-inclinometer",
    "noisy-encoder",
    "noisy-inclinometer",
    "noisy-inclinometer-large",
    "reorder",
    "silence",
    "stuck-encoder",
    "stuck-inclinometer",
];

/// The outcome a scenario's header promises.
#[derive(Debug, PartialEq)]
enum Expect {
    /// No safe state: exit 0, no event.
    None,
    /// Either outcome (the checks that hold whatever happens still apply).
    Any,
    /// A safety stop of this kind, `from_ms..=to_ms` after the fault's start.
    Stop {
        kind: String,
        from_ms: u64,
        to_ms: u64,
    },
}

/// A scenario's file: its header and configuration.
struct Scenario {
    name: String,
    text: String,
    expect: Expect,
    args: Vec<String>,
    config: ccp::config::RunConfig,
}

fn header<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines()
        .find_map(|l| l.strip_prefix("// ")?.strip_prefix(key)?.strip_prefix(": "))
}

fn load(name: &str) -> Scenario {
    let path = repo().join("data/faults").join(format!("{name}.ron"));
    let text = std::fs::read_to_string(&path).unwrap();
    let line = header(&text, "expect").unwrap_or_else(|| panic!("{name}: no `// expect:`"));
    let mut words = line.split_whitespace();
    let expect = match words.next().unwrap() {
        "none" => Expect::None,
        "any" => Expect::Any,
        kind => {
            let ms = words.next().and_then(|w| w.strip_prefix("ms=")).unwrap();
            let (a, b) = ms.split_once("..").unwrap();
            Expect::Stop {
                kind: kind.into(),
                from_ms: a.parse().unwrap(),
                to_ms: b.parse().unwrap(),
            }
        }
    };
    let args = header(&text, "args")
        .map(|a| a.split_whitespace().map(str::to_string).collect())
        .unwrap_or_default();
    assert!(header(&text, "fault").is_some() && header(&text, "expected").is_some());
    let config = ccp::config::RunConfig::parse(&text).unwrap();
    config.validate().unwrap();
    Scenario {
        name: name.into(),
        text,
        expect,
        args,
        config,
    }
}

/// What one scenario's run gave.
struct Outcome {
    code: Option<i32>,
    stderr: String,
    bytes: Vec<u8>,
    events: Vec<serde_json::Value>,
    /// (joint, t_ns, seq, torque_cmd_nm) of every joint-state record.
    ticks: Vec<(u8, u64, u64, f64)>,
}

impl Outcome {
    /// A count of the end-of-run `bus:` line (`received`, `bad`, `lost`, …).
    fn bus(&self, what: &str) -> u64 {
        self.count(|l| l.starts_with("bus: "), what)
    }

    /// A count of the `faults injected:` line.
    fn injected(&self, what: &str) -> u64 {
        self.count(|l| l.contains("faults injected: "), what)
    }

    /// The number before ` what` on the first stderr line that `line` picks.
    fn count(&self, line: impl Fn(&str) -> bool, what: &str) -> u64 {
        let line = self.stderr.lines().find(|l| line(l)).unwrap();
        let at = line.find(&format!(" {what}")).unwrap();
        line[..at]
            .rsplit([' ', ','])
            .next()
            .unwrap()
            .parse()
            .unwrap()
    }

    /// The records of a JSON channel.
    fn json(&self, channel: &str) -> Vec<serde_json::Value> {
        session::records(&self.bytes)
            .filter_map(|d| match d.unwrap() {
                Decoded::Json { topic, value, .. } if topic == channel => Some(value),
                _ => None,
            })
            .collect()
    }
}

fn execute(wd: &Workdir, s: &Scenario, extra: &[&str], out: &str) -> Outcome {
    let cfg = format!("{}.ron", s.name);
    wd.write(&cfg, &s.text);
    let mut args = vec!["run", "--config", &cfg, "-o", out];
    args.extend(s.args.iter().map(String::as_str));
    args.extend_from_slice(extra);
    let r = wd.run(&args);
    assert!(!r.stderr().contains("panicked"), "{}", r.stderr());
    let bytes = std::fs::read(wd.path(out)).unwrap();
    let mut ticks = Vec::new();
    let mut events = Vec::new();
    for d in session::records(&bytes) {
        match d.unwrap() {
            Decoded::Record(Record::JointState(j)) => {
                ticks.push((j.joint, j.t_ns, j.seq, j.torque_cmd_nm))
            }
            Decoded::Json { topic, value, .. } if topic == "/safety/event" => events.push(value),
            _ => {}
        }
    }
    Outcome {
        code: r.code(),
        stderr: r.stderr(),
        bytes,
        events,
        ticks,
    }
}

/// Runs scenario `name` and checks what holds whatever the fault, and its stated outcome.
fn scenario(name: &str) -> Outcome {
    let s = load(name);
    let wd = Workdir::new();
    let o = execute(&wd, &s, &[], "s.mcap");
    let c = &s.config;
    let joints = if c.bus == "sim:hualex" { 4 } else { 1 };
    // Every control tick logged, on every joint, from 0 without a gap.
    for j in 0..joints {
        let seq: Vec<u64> = o.ticks.iter().filter(|t| t.0 == j).map(|t| t.2).collect();
        assert!(seq.len() > 1000, "{name}: joint {j}: {} ticks", seq.len());
        assert!(
            seq.iter().enumerate().all(|(k, &q)| q == k as u64),
            "{name}: joint {j}: seq not contiguous"
        );
    }
    // The torque limit on every tick (the hips' is the exoskeleton's hip limit).
    for &(j, t, _, tau) in &o.ticks {
        let hip = joints == 4 && j % 2 == 0;
        let limit = if hip { c.hip_low_level } else { c.low_level }.torque_limit_nm;
        assert!(tau.abs() <= limit, "{name}: joint {j} at {t} ns: {tau} N·m");
    }
    // The learner's scenario injects nothing on the bus: its "fault" runs from the start.
    let at_ns = c
        .faults
        .first()
        .map_or(0, |f| (f.at_s * 1e9).round() as u64);
    let stop = |o: &Outcome| {
        assert_eq!(o.code, Some(1), "{name}: {}", o.stderr);
        assert_eq!(o.events.len(), 1, "{name}: {:?}", o.events);
        let t = o.events[0]["t_ns"].as_u64().unwrap();
        // The safe state from the very tick that saw the fault: zero torque on every joint.
        assert!(o.ticks.iter().filter(|x| x.1 >= t).all(|x| x.3 == 0.0));
        t
    };
    match &s.expect {
        Expect::None => {
            assert_eq!(o.code, Some(0), "{name}: {}", o.stderr);
            assert!(o.events.is_empty(), "{name}: {:?}", o.events);
        }
        Expect::Any if o.events.is_empty() => assert_eq!(o.code, Some(0), "{}", o.stderr),
        Expect::Any => {
            stop(&o);
        }
        Expect::Stop {
            kind,
            from_ms,
            to_ms,
        } => {
            let t = stop(&o);
            assert_eq!(o.events[0]["kind"], kind.as_str(), "{name}: {:?}", o.events);
            let (lo, hi) = (at_ns + from_ms * 1_000_000, at_ns + to_ms * 1_000_000);
            assert!(
                (lo..=hi).contains(&t),
                "{name}: {kind} at {t} ns, not in {lo}..={hi}"
            );
        }
    }
    o
}

#[test]
fn every_scenario_has_a_test() {
    let mut files: Vec<String> = std::fs::read_dir(repo().join("data/faults"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter_map(|f| f.strip_suffix(".ron").map(str::to_string))
        .collect();
    files.sort();
    assert_eq!(files, SCENARIOS);
}

#[test]
fn loss_of_1_and_10_percent_is_counted_and_tolerated() {
    for name in ["loss-1pct", "loss-10pct"] {
        let o = scenario(name);
        let injected = o.injected("frames lost");
        let p = if name == "loss-1pct" { 0.01 } else { 0.1 };
        // About p of the ~1200 frames a second; every one missing from what arrived.
        assert!(injected > 0, "{name}");
        assert!((injected as f64) < 3.0 * p * 1300.0, "{name}: {injected}");
        // The alive counter counts the state frames lost (not diagnostics, heartbeats).
        let lost = o.bus("lost");
        assert!(lost > 0 && lost <= injected, "{name}: {lost} of {injected}");
    }
}

#[test]
fn loss_of_50_percent_is_a_link_fault() {
    let o = scenario("loss-50pct");
    assert_eq!(o.events[0]["joint"], "knee");
}

#[test]
fn a_short_burst_is_tolerated_and_a_long_one_trips_the_watchdog() {
    let o = scenario("burst-10");
    assert_eq!(o.injected("frames lost"), 10);
    let o = scenario("burst-30");
    assert_eq!(o.injected("frames lost"), 30);
}

#[test]
fn a_delay_within_the_watchdog_is_not_seen_and_one_beyond_it_is() {
    let o = scenario("delay-5ms");
    assert!(o.injected("delayed") > 1000);
    assert_eq!((o.bus("bad"), o.bus("lost")), (0, 0));
    scenario("delay-30ms");
}

#[test]
fn reordered_states_are_counted_as_losses_but_not_a_fault() {
    let o = scenario("reorder");
    let pairs = o.injected("reordered");
    assert!(pairs >= 400, "{pairs}");
    // Each pair: the newer frame is a jump of 2 (1 lost), the older a wrong sequence from
    // which the next pair's newer is a jump of 3 (2 lost).
    assert!(o.bus("lost") >= pairs, "{}", o.stderr);
    // The older frame of every pair is out of sequence, and the summary says so.
    let out_of_sequence = o.count(|l| l.contains(" out of sequence"), "out of sequence");
    assert_eq!(out_of_sequence, pairs, "{}", o.stderr);
}

#[test]
fn flipped_bits_are_caught_by_the_crc_and_three_in_a_row_are_a_link_fault() {
    let o = scenario("bitflip-2");
    assert_eq!(o.bus("bad"), 2);
    assert_eq!(o.injected("corrupted"), 2);
    let o = scenario("bitflip-5");
    assert!(o.bus("bad") >= 3);
    scenario("corrupt-crc");
}

#[test]
fn silence_estop_and_an_implausible_inclinometer_stop_the_run() {
    for name in ["silence", "estop", "inclinometer-range"] {
        scenario(name);
    }
}

#[test]
fn a_drive_error_an_emcy_and_a_silent_drive_stop_the_run_within_two_periods() {
    for name in ["ak-error", "cia402-emcy", "ak-silent", "cia402-silent"] {
        let o = scenario(name);
        assert!(o.stderr.contains("link: drives"), "{name}: {}", o.stderr);
    }
}

/// Over-temperature and over-current from the drives' replies against their configured limits,
/// and a bus that goes bus-off: each latched within 2 periods of the first reply that shows it
/// (the scenarios' `// expect:` lines), and the run ends in the safe state.
#[test]
fn over_temperature_over_current_and_bus_off_stop_the_run_within_two_periods() {
    for name in [
        "ak-over-temperature",
        "ak-over-current",
        "cia402-over-current",
        // A CiA 402 drive's PDOs carry no temperature: its own protection trips (EMCY).
        "cia402-over-temperature",
        "ak-bus-off",
        "cia402-bus-off",
    ] {
        let o = scenario(name);
        assert!(o.stderr.contains("link: drives"), "{name}: {}", o.stderr);
        assert_eq!(o.events[0]["joint"], "knee", "{name}");
    }
}

#[test]
fn a_nan_reading_is_a_node_fault() {
    for name in ["nan-inclinometer", "nan-encoder"] {
        let o = scenario(name);
        assert_eq!(o.events[0]["joint"], "knee");
    }
}

#[test]
fn a_stuck_encoder_is_caught_by_its_velocity_and_a_stuck_inclinometer_by_the_joint_s_travel() {
    for name in ["stuck-encoder", "stuck-inclinometer"] {
        scenario(name);
    }
}

#[test]
fn sensor_noise_is_tolerated_when_small_and_a_fault_when_implausible() {
    scenario("noisy-inclinometer");
    scenario("noisy-inclinometer-large");
    scenario("noisy-encoder");
}

#[test]
fn frame_loss_on_the_exoskeleton_is_counted_on_every_joint() {
    let o = scenario("hualex-loss-10pct");
    assert!(o.bus("lost") > 100, "{}", o.stderr);
}

#[test]
fn a_diverging_learner_stays_within_its_bounds_and_the_torque_limit() {
    let o = scenario("learner-diverging");
    let s = load("learner-diverging");
    let (lo, hi) = (s.config.learning.theta_min, s.config.learning.theta_max);
    let rollouts = o.json("/ccp/rollout");
    assert!(rollouts.len() >= 2, "{}", o.stderr);
    let mut widest: f64 = 0.0;
    for r in &rollouts {
        let theta: Vec<f64> = serde_json::from_value(r["theta"].clone()).unwrap();
        // ε per normalised time step of the roll-out.
        let eps: Vec<Vec<f64>> = serde_json::from_value(r["eps"].clone()).unwrap();
        for e in &eps {
            for j in 0..4 {
                let x = theta[j] + e[j];
                assert!(x >= lo[j] - 1e-9 && x <= hi[j] + 1e-9, "Θ+ε[{j}] = {x}");
            }
            widest = widest.max(e[0].abs());
        }
    }
    for u in o.json("/ccp/update") {
        let after: Vec<f64> = serde_json::from_value(u["theta_after"].clone()).unwrap();
        assert!(
            (0..4).all(|j| after[j] >= lo[j] && after[j] <= hi[j]),
            "{after:?}"
        );
    }
    // It explored far beyond the shipped bounds (c_k ≤ 200): the divergence the scenario is
    // about.
    assert!(widest > 1000.0, "{widest}");
}

#[test]
fn the_same_seed_gives_the_same_faulty_session_byte_for_byte() {
    let s = load("loss-10pct");
    let wd = Workdir::new();
    let a = execute(&wd, &s, &[], "a.mcap").bytes;
    let b = execute(&wd, &s, &[], "b.mcap").bytes;
    assert!(a == b, "same seed, different sessions");
    let c = execute(&wd, &s, &["--seed", "2"], "c.mcap").bytes;
    assert!(a != c);
    validate(&wd, "a.mcap");
}

#[test]
fn faults_are_validated_before_the_run() {
    let wd = Workdir::new();
    for (config, needle) in [
        (
            "(faults: [(at_s: 1.0, fault: FrameLoss(probability: 2.0, duration_s: 1.0))])",
            "faults[0]: FrameLoss.probability must be in [0, 1], got 2",
        ),
        (
            "(faults: [(at_s: 1.0, fault: Delay(delay_s: 0.5, duration_s: 1.0))])",
            "faults[0]: Delay.delay_s (0.5) and jitter_s (0) must be ≥ 0 with a sum of at most 0.1 s",
        ),
        (
            "(faults: [(at_s: 1.0, fault: LossBurst(joint: Some(1), frames: 3))])",
            "faults[0]: joint 1, but the plant has 1 joint(s)",
        ),
        (
            "(faults: [(at_s: 1.0, fault: NoisySensor(joint: 0, sensor: gyro, sd_rad: 1.0))])",
            "gyro",
        ),
    ] {
        wd.write("bad.ron", config);
        wd.run(&["run", "--config", "bad.ron", "-o", "s.mcap"])
            .fails_with(needle);
    }
    assert!(!wd.exists("s.mcap"));
}
