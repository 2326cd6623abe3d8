//! `ccp run` over the simulated knee bus: the three controllers, sessions read by the Python
//! `mcap` package and validated against the schemas, determinism, bad input, Ctrl-C, safe state.

use crate::common::{repo, validate, Workdir};

/// Mean |physical strap torque| per cycle (1-based index = position + 1), from a session.
pub(crate) fn mean_torque_per_cycle(path: &std::path::Path) -> Vec<f64> {
    let bytes = std::fs::read(path).unwrap();
    let t = ccp::session::Trajectories::from_bytes(&bytes).unwrap();
    let states = t.joint("knee").expect("knee states");
    let truth_cycles = {
        // Cycles by the pilot's truth: recompute from the protocol's cycle starts.
        let p = ccp::sim::pilot::Pilot::new(
            ccp::sim::pilot::Protocol::paper_sine(),
            ccp::sim::pilot::Layout::Knee,
        )
        .unwrap();
        p.cycle_starts().to_vec()
    };
    let mut sums = vec![(0.0, 0usize); truth_cycles.len() - 1];
    for s in states {
        let t = s.t_ns as f64 * 1e-9;
        let c = truth_cycles
            .partition_point(|&x| x <= t)
            .saturating_sub(1)
            .min(sums.len() - 1);
        sums[c].0 += s.torque_interaction_nm.unwrap().abs();
        sums[c].1 += 1;
    }
    sums.iter().map(|(s, n)| s / *n as f64).collect()
}

#[test]
fn the_three_controllers_run_and_their_sessions_validate() {
    let wd = Workdir::new();
    for c in ["dmp", "ccp", "feedback"] {
        let out = format!("{c}.mcap");
        let r = wd
            .run(&[
                "run",
                "--controller",
                c,
                "--protocol",
                "paper-sine",
                "-o",
                &out,
            ])
            .ok();
        assert!(r.stderr().contains("   5* "), "{}", r.stderr());
        assert!(r.stderr().contains("   9* "), "{}", r.stderr());
        let v = validate(&wd, &out);
        let ticks = v["metadata"]["ccp_end"]["ticks"]
            .as_str()
            .unwrap()
            .parse::<u64>()
            .unwrap();
        assert_eq!(v["channels"]["/joint/knee/state"].as_u64(), Some(ticks));
        assert_eq!(v["channels"]["/pilot/truth"].as_u64(), Some(ticks));
        assert_eq!(v["channels"]["/gait/event"].as_u64(), Some(11));
        assert_eq!(v["metadata"]["ccp"]["controller"].as_str(), Some(c));
        assert!(v["attachments"]["model.ron"]["bytes"].as_u64().unwrap() > 1000);
    }
    // The paper's claim, in this model: the CCP's mean interaction torque in the transition
    // cycles 5 and 9 is far below DMP-HIL's. Measured CCP / DMP-HIL over seeds 1-5: cycle 5
    // 0.376-0.384, cycle 9 0.118-0.192 (seed 1: 0.376, 0.191; the paper has 0.08-0.14, which
    // the paper's coupling does not reach in this model).
    // Bounds: the largest over the seeds plus 10 % (cycle 5) and 15 % (cycle 9, the wider
    // spread), so a change of the model that loses a tenth of the gain fails here.
    let dmp = mean_torque_per_cycle(&wd.path("dmp.mcap"));
    let ccp = mean_torque_per_cycle(&wd.path("ccp.mcap"));
    for (c, bound) in [(4, 0.42), (8, 0.22)] {
        assert!(
            ccp[c] < bound * dmp[c],
            "cycle {}: ccp {} vs dmp {} (ratio {:.3}, bound {bound})",
            c + 1,
            ccp[c],
            dmp[c],
            ccp[c] / dmp[c]
        );
    }
    // Steady DMP-HIL cycles are far below its transition cycles: it adapts after one cycle.
    // Measured over seeds 1-5: cycle 4 / 5 0.132-0.139, cycle 8 / 9 0.170-0.245; bounds the
    // largest plus 10-15 %.
    assert!(
        dmp[3] < 0.155 * dmp[4] && dmp[7] < 0.275 * dmp[8],
        "{dmp:?}"
    );
}

#[test]
fn the_same_seed_gives_a_byte_identical_session() {
    let wd = Workdir::new();
    for (name, seed) in [("a.mcap", "7"), ("b.mcap", "7"), ("c.mcap", "8")] {
        wd.run(&[
            "run",
            "--controller",
            "ccp",
            "--protocol",
            "irregular",
            "--seed",
            seed,
            "--log-can",
            "-o",
            name,
        ])
        .ok();
    }
    let (a, b, c) = (
        std::fs::read(wd.path("a.mcap")).unwrap(),
        std::fs::read(wd.path("b.mcap")).unwrap(),
        std::fs::read(wd.path("c.mcap")).unwrap(),
    );
    assert!(a == b, "same seed, different bytes");
    assert!(a != c, "another seed must change the session");
    let v = validate(&wd, "a.mcap");
    assert!(v["channels"]["/can/frames"].as_u64().unwrap() > 10_000);
}

#[test]
fn a_session_streams_to_standard_output() {
    let wd = Workdir::new();
    let r = wd
        .run(&[
            "run",
            "--controller",
            "feedback",
            "--cycles",
            "2",
            "-o",
            "-",
        ])
        .ok();
    wd.write("s.mcap", &r.out.stdout);
    let v = validate(&wd, "s.mcap");
    assert!(v["channels"]["/joint/knee/state"].as_u64().unwrap() > 1000);
}

/// An output path that is a device or a FIFO is written in place: a session, a model and an
/// export to `/dev/null` leave `/dev/null` a character device (renaming a file over it, as a
/// regular output is replaced, would have deleted the device when run as root), and a session
/// into a FIFO arrives whole.
#[test]
fn outputs_to_a_device_or_a_fifo_are_written_in_place() {
    use std::os::unix::fs::FileTypeExt;
    let wd = Workdir::new();
    let null = || std::fs::metadata("/dev/null").unwrap().file_type();
    assert!(null().is_char_device());
    wd.run(&["run", "--cycles", "1", "-o", "/dev/null"]).ok();
    assert!(null().is_char_device(), "ccp run -o /dev/null replaced it");
    let gait = repo().join("data/gait/schwartz2008_free.csv");
    wd.run(&[
        "fit-dmp",
        gait.to_str().unwrap(),
        "--period",
        "1.1",
        "-o",
        "/dev/null",
    ])
    .ok();
    assert!(
        null().is_char_device(),
        "ccp fit-dmp -o /dev/null replaced it"
    );
    wd.run(&["run", "--cycles", "1", "-o", "s.mcap"]).ok();
    wd.run(&["export", "s.mcap", "-o", "/dev/null"]).ok();
    assert!(
        null().is_char_device(),
        "ccp export -o /dev/null replaced it"
    );

    let fifo = wd.path("session.fifo");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    wd.run(&["run", "--cycles", "2", "-o", fifo.to_str().unwrap()])
        .ok();
    let bytes = reader.join().unwrap();
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    wd.write("from-fifo.mcap", &bytes);
    let v = validate(&wd, "from-fifo.mcap");
    assert!(v["channels"]["/joint/knee/state"].as_u64().unwrap() > 1000);
}

#[test]
fn print_config_round_trips_through_config() {
    let wd = Workdir::new();
    let r = wd
        .run(&[
            "run",
            "--print-config",
            "--controller",
            "feedback",
            "--seed",
            "42",
        ])
        .ok();
    assert!(r.stdout().contains("controller: \"feedback\", //"));
    wd.write("run.ron", r.stdout());
    let again = wd
        .run(&["run", "--config", "run.ron", "--print-config"])
        .ok();
    assert_eq!(r.stdout(), again.stdout());
    wd.run(&[
        "run", "--config", "run.ron", "--cycles", "1", "-o", "s.mcap",
    ])
    .ok();
}

/// One bus per group of joints: `--print-config` prints the `bus` text as given (the grouped
/// form, each group's bitrate as written), which a `--config` reads back to the same text.
/// (Its comment is left as it is: every session embeds the commented configuration, and the
/// paper's sessions stay byte for byte.)
#[test]
fn print_config_shows_a_grouped_bus_as_given_and_round_trips() {
    let wd = Workdir::new();
    let bus = "legA(left_hip,left_knee)=slcan:/dev/ttyACM0@500000,legB(right_hip,right_knee)=slcan:/dev/ttyACM1";
    let r = wd
        .run(&["run", "--print-config", "--clock", "wall", "--bus", bus])
        .ok();
    let out = r.stdout();
    let line = out
        .lines()
        .find(|l| l.trim_start().starts_with("bus:"))
        .unwrap_or_else(|| panic!("no bus line in:\n{out}"));
    assert!(line.contains(&format!("bus: \"{bus}\", //")), "{line}");
    wd.write("run.ron", &out);
    let again = wd
        .run(&["run", "--config", "run.ron", "--print-config"])
        .ok();
    assert_eq!(out, again.stdout());
}

#[test]
fn print_config_with_drive_shows_the_drives_run_would_use_and_round_trips() {
    let wd = Workdir::new();
    let r = wd
        .run(&[
            "run",
            "--print-config",
            "--bus",
            "sim:hualex",
            "--drive",
            "cia402",
        ])
        .ok();
    let out = r.stdout();
    for joint in ["left_hip", "left_knee", "right_hip", "right_knee"] {
        assert!(
            out.contains(&format!("\"{joint}\": (")),
            "no {joint} in:\n{out}"
        );
    }
    let kinds: Vec<&str> = out
        .lines()
        .filter(|l| l.trim_start().starts_with("kind: \"cia402\""))
        .collect();
    assert_eq!(kinds.len(), 4, "{out}");
    // A drive's fields are not the configuration's own: no comment of the top-level `kind`.
    for l in &kinds {
        assert!(!l.contains("//"), "{l}");
    }
    wd.write("run.ron", &out);
    let again = wd
        .run(&[
            "run",
            "--config",
            "run.ron",
            "--bus",
            "sim:hualex",
            "--print-config",
        ])
        .ok();
    assert_eq!(out, again.stdout());
}

#[test]
fn params_files_set_theta() {
    let wd = Workdir::new();
    let example = repo().join("schemas/ccp_params.ron");
    wd.run(&[
        "run",
        "--controller",
        "ccp",
        "--params",
        example.to_str().unwrap(),
        "--cycles",
        "1",
        "-o",
        "e.mcap",
    ])
    .ok();
    wd.write(
        "theta.ron",
        "(format_version: 1, kind: \"ccp_params\", joints: {\"knee\": (c_k: 3.0, c_d: 0.0, k_p: 40.0, k_d: 0.0)})",
    );
    wd.run(&[
        "run",
        "--controller",
        "ccp",
        "--params",
        "theta.ron",
        "--cycles",
        "2",
        "-o",
        "s.mcap",
    ])
    .ok();
    let v = validate(&wd, "s.mcap");
    assert!(v["attachments"]["params.ron"].is_object());
    wd.write("bad.ron", "(format_version: 1, kind: \"ccp_params\", joints: {\"knee\": (c_k: inf, c_d: 0.0, k_p: 40.0, k_d: 0.0)})");
    wd.run(&[
        "run",
        "--controller",
        "ccp",
        "--params",
        "bad.ron",
        "-o",
        "x.mcap",
    ])
    .fails_with("joint knee: Θ.c_k must be finite");
    wd.write("hip.ron", "(format_version: 1, kind: \"ccp_params\", joints: {\"hip\": (c_k: 1.0, c_d: 0.0, k_p: 1.0, k_d: 0.0)})");
    wd.run(&[
        "run",
        "--controller",
        "ccp",
        "--params",
        "hip.ron",
        "-o",
        "x.mcap",
    ])
    .fails_with("no Θ for joint `knee` (the file has: hip)");
    assert!(!wd.exists("x.mcap"));
}

#[test]
fn bad_names_list_the_valid_ones_and_write_nothing() {
    let wd = Workdir::new();
    wd.run(&["run", "--bus", "can0", "-o", "x.mcap"])
        .fails_with("bus `can0`: unknown kind of bus; did you mean socketcan:can0? (expected sim, sim:knee, sim:hualex, slcan:<device>[@bitrate] or socketcan:<iface>)");
    wd.run(&["run", "--controller", "pid", "-o", "x.mcap"])
        .fails_with("unknown controller `pid` (expected one of: dmp, ccp, feedback)");
    wd.run(&["run", "--protocol", "jog", "-o", "x.mcap"])
        .fails_with("unknown protocol `jog` (expected one of: paper-sine");
    wd.run(&["run", "--pilot", "D", "-o", "x.mcap"])
        .fails_with("unknown pilot `D` (expected one of: A, B, C)");
    wd.run(&["run", "--clock", "gps", "-o", "x.mcap"])
        .fails_with("unknown clock `gps`");
    wd.run(&["run", "--cycles", "0", "-o", "x.mcap"])
        .fails_with("--cycles");
    wd.run(&["run", "--cycles", "20", "-o", "x.mcap"])
        .fails_with("--cycles 20: protocol `paper-sine` has only 11 cycles");
    wd.run(&["run"])
        .fails_with("no session file: give -o SESSION.mcap");
    wd.run(&["run", "-o", "no/such/dir/x.mcap"])
        .fails_with("no/such/dir/x.mcap");
    assert_eq!(wd.files(), Vec::<String>::new());
}

/// `run` refuses to start when a drive reports a fault while it is started (AK: an error code
/// in the reply to enter motor mode; CiA 402: an EMCY during the SDO configuration), naming
/// the joint, the drive and why; exit code 2 and no session file, as for other bad input.
#[test]
fn a_drive_fault_at_start_refuses_the_run_and_names_the_joint() {
    let wd = Workdir::new();
    wd.write(
        "hot.ron",
        "(faults: [(at_s: 0.0, fault: DriveError(joint: 0, code: 1))])\n",
    );
    wd.write(
        "emcy.ron",
        "(faults: [(at_s: 0.0, fault: DriveError(joint: 0, code: 0x4210))])\n",
    );
    wd.run(&["run", "--drive", "ak-mit", "--config", "hot.ron", "-o", "x.mcap"])
        .fails_with("starting the simulated drives: joint 0 (ak-mit id 1) at start: the drive reports error code 1 (over-temperature)");
    wd.run(&[
        "run", "--drive", "cia402", "--config", "emcy.ron", "-o", "x.mcap",
    ])
    .fails_with(
        "starting the simulated drives: joint 0 (cia402 id 1) at start: the drive sent EMCY 0x4210",
    );
    assert_eq!(wd.files(), ["emcy.ron", "hot.ron"]);
}

#[test]
fn a_config_with_an_unknown_or_mistyped_field_is_refused_with_its_line() {
    let wd = Workdir::new();
    wd.write("run.ron", "(\n  controller: \"ccp\",\n  sead: 3,\n)\n");
    wd.run(&["run", "--config", "run.ron", "-o", "x.mcap"])
        .fails_with("run.ron:3:");
    wd.write("run.ron", "(\n  rate_hz: \"fast\",\n)\n");
    wd.run(&["run", "--config", "run.ron", "-o", "x.mcap"])
        .fails_with("run.ron:2:");
    wd.write("run.ron", "(knee: (mass_kg: -2.0))");
    wd.run(&["run", "--config", "run.ron", "-o", "x.mcap"])
        .fails_with("plant.mass_kg must be a finite number > 0, got -2");
    assert!(!wd.exists("x.mcap"));
}

#[test]
fn a_model_without_a_knee_names_what_it_has() {
    let wd = Workdir::new();
    wd.copy_data("gait/schwartz2008_free.csv");
    wd.run(&[
        "fit-dmp",
        "schwartz2008_free.csv",
        "--period",
        "1.1",
        "--column",
        "hip_flexion_mean_deg",
        "-o",
        "hip.ron",
    ])
    .ok();
    wd.run(&["run", "--model", "hip.ron", "-o", "x.mcap"])
        .fails_with("hip.ron: joint `knee` needs a primitive `knee_flexion` (or `knee`); the model has: hip_flexion");
    wd.run(&[
        "fit-dmp",
        "schwartz2008_free.csv",
        "--period",
        "1.1",
        "-o",
        "m.ron",
    ])
    .ok();
    wd.run(&["run", "--model", "m.ron", "--cycles", "1", "-o", "x.mcap"])
        .ok();
}

#[test]
fn ctrl_c_finalises_a_readable_session() {
    let wd = Workdir::new();
    let (code, err) = wd.run_then_signal(
        &[
            "run",
            "--clock",
            "wall",
            "--protocol",
            "paper-sine",
            "-o",
            "s.mcap",
        ],
        "INT",
        std::time::Duration::from_millis(1500),
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let v = validate(&wd, "s.mcap");
    assert_eq!(
        v["metadata"]["ccp_end"]["interrupted"].as_str(),
        Some("true")
    );
    // The signal comes 1.5 s after the first tick (run_then_signal waits for the run to be
    // ready); the loop keeps to its absolute deadlines, running late ticks after a stall, so
    // about 1500 ticks run. Tolerated: 0.5 s of stall still unmade when the signal lands (this
    // VM stalls for up to 94 ms, docs/field.md; with both cores busy with `stress` the test
    // passed, docs/testing.md), and the protocol's end (11 cycles) as the upper bound.
    let n = v["channels"]["/joint/knee/state"].as_u64().unwrap();
    assert!(
        (1000..11_000).contains(&n),
        "{n} ticks before the interruption"
    );
}

#[test]
fn inspect_describes_sessions_and_artifacts() {
    let wd = Workdir::new();
    wd.run(&[
        "run",
        "--controller",
        "ccp",
        "--cycles",
        "2",
        "-o",
        "s.mcap",
    ])
    .ok();
    let r = wd.run(&["inspect", "s.mcap"]).ok();
    for needle in [
        "kind: session (MCAP), format_version 1",
        "/joint/knee/state",
        "/gait/event",
        "controller: ccp",
        "model.ron (text/x-ron",
    ] {
        assert!(r.stdout().contains(needle), "{needle}\n{}", r.stdout());
    }
    let bytes = std::fs::read(wd.path("s.mcap")).unwrap();
    let r = wd.run_stdin(&["inspect", "-"], &bytes).ok();
    assert!(
        r.stdout().contains("2 messages  (ccp.GaitEvent)"),
        "{}",
        r.stdout()
    );
    let schema = repo().join("schemas/dmp_model.ron");
    let r = wd.run(&["inspect", schema.to_str().unwrap()]).ok();
    assert!(
        r.stdout().contains("kind: dmp_model") && r.stdout().contains("knee_flexion: 5 kernels")
    );
    wd.run(&["run", "--print-config", "-o", "unused"]).ok();
    wd.write("garbage.bin", [1u8, 2, 3, 255]);
    wd.run(&["inspect", "garbage.bin"])
        .fails_with("garbage.bin");
    wd.write("t.ron", "(kind: \"mystery\")");
    wd.run(&["inspect", "t.ron"])
        .fails_with("unknown artifact kind `mystery`");
}

#[test]
fn the_four_joint_exoskeleton_runs_a_walk_for_every_controller() {
    let wd = Workdir::new();
    let mut digests = Vec::new();
    for c in ["dmp", "ccp", "feedback"] {
        let out = format!("h-{c}.mcap");
        let r = wd
            .run(&[
                "run",
                "--bus",
                "sim:hualex",
                "--pilot",
                "B",
                "--protocol",
                "walk:free*10,fast*5",
                "--controller",
                c,
                "-o",
                &out,
            ])
            .ok();
        for j in ["left_hip", "left_knee", "right_hip", "right_knee"] {
            assert!(
                r.stderr().contains(&format!("{j}: 15 cycles")),
                "{}",
                r.stderr()
            );
        }
        assert!(
            r.stderr().contains("  11* "),
            "the change to fast walking is marked\n{}",
            r.stderr()
        );
        let v = validate(&wd, &out);
        let ticks = v["channels"]["/joint/left_knee/state"].as_u64().unwrap();
        for j in ["left_hip", "right_hip", "right_knee"] {
            assert_eq!(
                v["channels"][format!("/joint/{j}/state")].as_u64(),
                Some(ticks)
            );
        }
        // Heel strikes of both feet: 15 right (half a cycle after each left one) and 14 or 15
        // left (the last, at the end of the walk, falls after the last whole tick).
        let events = v["channels"]["/gait/event"].as_u64().unwrap();
        assert!((29..=30).contains(&events), "{events} gait events");
        digests.push(digest_of(&wd, &out));
    }
    // What the controllers do, not only how much they logged (pilot B, this walk, measured
    // over seeds 1-3 with the report's digest: trajectory nMSE of the right knee DMP-HIL
    // 0.302-0.323, CCP 0.062, feedback 0.055; right hip 0.047-0.049, 0.025, 0.014).
    let nmse = |d: &ccp::report::digest::Digest, j: &str| d.joint(j).unwrap().nmse;
    let (dmp, ccp, feedback) = (&digests[0], &digests[1], &digests[2]);
    // The coupling corrects the primitive within the cycle: CCP tracks the pilot's right knee
    // at 0.19-0.21 × DMP-HIL's nMSE and the hip at 0.51-0.52 × (bounds: plus a fifth).
    assert!(nmse(ccp, "right_knee") < 0.25 * nmse(dmp, "right_knee"));
    assert!(nmse(ccp, "right_hip") < 0.62 * nmse(dmp, "right_hip"));
    assert!(
        nmse(dmp, "right_knee") > 0.2,
        "DMP-HIL adapts only after a cycle"
    );
    // Feedback drives the four joints alike: each leg's mean strap torque within 2 % of the
    // other's (measured 0.1-0.2 %), so no joint is left out or mapped to another's node.
    for (l, r) in [("left_hip", "right_hip"), ("left_knee", "right_knee")] {
        let (a, b) = (
            feedback.joint(l).unwrap().mean_nm,
            feedback.joint(r).unwrap().mean_nm,
        );
        assert!((a - b).abs() < 0.02 * b, "{l} {a} vs {r} {b}");
        assert!(nmse(feedback, l) < 0.08 && nmse(feedback, r) < 0.08);
    }
}

/// The report's digest of the session `name` of `wd`.
fn digest_of(wd: &Workdir, name: &str) -> ccp::report::digest::Digest {
    ccp::report::digest::digest(&std::fs::read(wd.path(name)).unwrap(), |_| Ok(())).unwrap()
}

#[test]
fn the_exoskeleton_needs_a_walk_and_hip_primitives() {
    let wd = Workdir::new();
    wd.run(&[
        "run",
        "--bus",
        "sim:hualex",
        "--protocol",
        "paper-sine",
        "-o",
        "x.mcap",
    ])
    .fails_with("moves only a knee; a plant with hips needs a walk:<schedule> protocol");
    wd.copy_data("gait/schwartz2008_free.csv");
    wd.run(&[
        "fit-dmp",
        "schwartz2008_free.csv",
        "--period",
        "1.1",
        "--column",
        "knee_flexion_mean_deg",
        "-o",
        "k.ron",
    ])
    .ok();
    wd.run(&["run", "--bus", "sim:hualex", "--protocol", "walk:free*2", "--model", "k.ron", "-o", "x.mcap"])
        .fails_with("k.ron: joint `left_hip` needs a primitive `hip_flexion` (or `hip`); the model has: knee_flexion");
    wd.write("t.ron", "(format_version: 1, kind: \"ccp_params\", joints: {\"knee\": (c_k: 1.0, c_d: 0.0, k_p: 1.0, k_d: 0.0)})");
    wd.run(&[
        "run",
        "--bus",
        "sim:hualex",
        "--protocol",
        "walk:free*2",
        "--controller",
        "ccp",
        "--params",
        "t.ron",
        "-o",
        "x.mcap",
    ])
    .fails_with("no Θ for joint `left_hip` (the file has: knee)");
    assert!(!wd.exists("x.mcap"));
}

#[test]
fn a_protocol_file_drives_the_pilot_and_is_attached() {
    let wd = Workdir::new();
    let example = repo().join("schemas/pilot_protocol.ron");
    let r = wd
        .run(&[
            "run",
            "--protocol",
            example.to_str().unwrap(),
            "-o",
            "s.mcap",
        ])
        .ok();
    assert!(
        r.stderr().contains("   4* "),
        "the change at cycle 4 is marked\n{}",
        r.stderr()
    );
    let v = validate(&wd, "s.mcap");
    assert_eq!(
        v["metadata"]["ccp"]["protocol"].as_str(),
        Some("slow-then-brisk")
    );
    assert!(v["attachments"]["protocol.ron"].is_object());
    assert_eq!(v["channels"]["/gait/event"].as_u64(), Some(5));
    wd.write("bad.ron", "(format_version: 1, kind: \"pilot_protocol\", name: \"x\", cycles: [(shape: Sine(offset_deg: 5.0, amplitude_deg: 50.0))])");
    wd.run(&["run", "--protocol", "bad.ron", "-o", "x.mcap"])
        .fails_with("bad.ron:cycles[0]: a Sine cycle needs period_s");
    wd.run(&["run", "--protocol", "missing.ron", "-o", "x.mcap"])
        .fails_with("missing.ron: cannot read");
    assert!(!wd.exists("x.mcap"));
}

#[test]
fn lag_matched_coupling_lowers_the_interaction_torque() {
    let wd = Workdir::new();
    let config = repo().join("data/config/knee-lag-matched.ron");
    wd.run(&[
        "run",
        "--config",
        config.to_str().unwrap(),
        "-o",
        "lag.mcap",
    ])
    .ok();
    let paper_ron = repo().join("data/config/paper.ron");
    let paper_ron = paper_ron.to_str().unwrap();
    wd.run(&[
        "run",
        "--config",
        paper_ron,
        "--controller",
        "ccp",
        "-o",
        "paper.mcap",
    ])
    .ok();
    wd.run(&[
        "run",
        "--config",
        paper_ron,
        "--controller",
        "dmp",
        "-o",
        "dmp.mcap",
    ])
    .ok();
    // The plain command is the lag-matched CCP (data/config/default-knee.ron).
    wd.run(&["run", "-o", "default.mcap"]).ok();
    let lag = mean_torque_per_cycle(&wd.path("lag.mcap"));
    let paper = mean_torque_per_cycle(&wd.path("paper.mcap"));
    let dmp = mean_torque_per_cycle(&wd.path("dmp.mcap"));
    assert_eq!(mean_torque_per_cycle(&wd.path("default.mcap")), lag);
    // Steady cycle 4 and the transition cycles 5 and 9: below the paper's coupling (measured:
    // 0.70 / 3.89 / 3.74 against 6.32 / 12.21 / 5.98 N·m), in steady walking by far, and in the
    // transitions at most the paper's CCP/DMP-HIL ratio of mean torque (0.14).
    assert!(
        lag[3] < 0.2 * paper[3],
        "steady: {} vs {}",
        lag[3],
        paper[3]
    );
    for c in [3, 4, 8] {
        assert!(
            lag[c] < paper[c],
            "cycle {}: lag-matched {} vs paper {}",
            c + 1,
            lag[c],
            paper[c]
        );
    }
    for c in [4, 8] {
        assert!(
            lag[c] < 0.14 * dmp[c],
            "cycle {}: lag-matched {} vs DMP-HIL {}",
            c + 1,
            lag[c],
            dmp[c]
        );
    }
}
