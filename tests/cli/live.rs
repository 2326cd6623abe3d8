//! `ccp run --live`: a WebSocket client that is not ccp's code (`tests/python/live_client.py`,
//! `websocket-client`) speaks the Foxglove WebSocket protocol to the run, subscribes to a
//! joint's state and decodes what it receives; the session is byte for byte what the same run
//! writes without the live view.

use crate::common::{python, repo, validate, wait_for_line, Workdir};
use std::process::Stdio;

/// Starts `ccp args…` (with `--live 127.0.0.1:0`), reads the port from its `live:` line, runs
/// the Python client for `count` messages on `topic`, waits for the run; returns the client's
/// report and the run's standard error.
fn run_with_client(
    wd: &Workdir,
    args: &[&str],
    topic: &str,
    count: usize,
) -> (serde_json::Value, String) {
    let mut child = wd
        .command(args)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("start ccp");
    let mut stderr = child.stderr.take().unwrap();
    let seen = wait_for_line(&mut stderr, "live: ws://", "ccp run --live");
    let line = seen.lines().last().unwrap();
    let url = line
        .strip_prefix("live: ")
        .and_then(|l| l.split_whitespace().next())
        .expect("the live line names the URL")
        .to_string();
    let client = std::process::Command::new(python())
        .arg(repo().join("tests/python/live_client.py"))
        .args([url.as_str(), topic, &count.to_string(), "60"])
        .output()
        .expect("run the client");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    let status = child.wait().unwrap();
    assert!(
        client.status.success(),
        "the client failed: {}\n{}\n--- ccp stderr\n{seen}{rest}",
        client.status,
        String::from_utf8_lossy(&client.stderr)
    );
    assert!(status.success(), "ccp failed: {status}\n{seen}{rest}");
    let report = String::from_utf8_lossy(&client.stdout);
    let report = serde_json::from_str(report.lines().last().expect("a report")).expect("JSON");
    (report, format!("{seen}{rest}"))
}

#[test]
fn a_foxglove_client_decodes_joint_states_and_the_session_is_the_same_without_it() {
    let wd = Workdir::new();
    // JSON messages: the client validates them against their JSON Schemas.
    let common = [
        "run",
        "--protocol",
        "learning:15",
        "--seed",
        "3",
        "--encoding",
        "json",
    ];
    let mut live: Vec<&str> = common.to_vec();
    live.extend(["--live", "127.0.0.1:0", "-o", "live.mcap"]);
    let (report, stderr) = run_with_client(&wd, &live, "/joint/knee/state", 25);
    assert!(stderr.contains("per-tick channels at 50 Hz"), "{stderr}");
    assert_eq!(
        report["channels"]["/joint/knee/state"]["schemaName"],
        "ccp.JointState"
    );
    assert_eq!(report["channels"]["/joint/knee/state"]["encoding"], "json");
    for topic in ["/gait/event", "/pilot/truth", "/safety/event"] {
        assert!(
            report["channels"].get(topic).is_some(),
            "{topic} not advertised: {report}"
        );
    }
    let messages = report["messages"].as_array().unwrap();
    assert_eq!(messages.len(), 25);
    // A simulation's log times start at 0: on the wire they are the session's, decimated to
    // 50 Hz of log time (1 kHz ticks: every 20th, on the 20 ms grid).
    let mut last: Option<u64> = None;
    for m in messages {
        let (t, log) = (m["t_ns"].as_u64().unwrap(), m["log_time"].as_u64().unwrap());
        assert_eq!(t, log, "{m}");
        assert_eq!(m["joint"], "knee");
        assert_eq!(m["seq"].as_u64().unwrap() * 1_000_000, t, "{m}");
        assert_eq!(t % 20_000_000, 0, "not on the 50 Hz grid: {m}");
        if let Some(l) = last {
            assert!(t >= l + 20_000_000, "closer than 1/50 s to the last: {m}");
        }
        last = Some(t);
    }
    let mut plain: Vec<&str> = common.to_vec();
    plain.extend(["-o", "plain.mcap"]);
    wd.run(&plain).ok();
    let (a, b) = (
        std::fs::read(wd.path("live.mcap")).unwrap(),
        std::fs::read(wd.path("plain.mcap")).unwrap(),
    );
    assert!(
        a == b,
        "the session with a live client differs from the one without"
    );
}

#[test]
fn a_wall_clock_run_serves_utc_log_times_and_logs_its_warnings_in_the_session() {
    let wd = Workdir::new();
    let args = [
        "run",
        "--encoding",
        "json",
        "--clock",
        "wall",
        "--cycles",
        "6",
        "--live",
        "127.0.0.1:0",
        "--live-rate",
        "10",
        "-o",
        "w.mcap",
    ];
    // Six cycles (6.6 s) leave a loaded machine seconds to start the client.
    let (report, stderr) = run_with_client(&wd, &args, "/joint/knee/state", 5);
    assert!(stderr.contains("per-tick channels at 10 Hz"), "{stderr}");
    let s = ccp::session::Summary::from_path(&wd.path("w.mcap")).unwrap();
    let start = &s.metadata["ccp"]["start_utc"];
    let epoch = ccp::session::provenance::parse_rfc3339_utc(start).unwrap() as u64;
    for m in report["messages"].as_array().unwrap() {
        let (t, log) = (m["t_ns"].as_u64().unwrap(), m["log_time"].as_u64().unwrap());
        assert_eq!(
            log,
            epoch + t,
            "the wire's log time is start_utc + t_ns: {m}"
        );
        assert_eq!(t % 100_000_000, 0, "not on the 10 Hz grid: {m}");
    }
    assert!(
        s.channel("/session/log").is_some(),
        "a wall-clock session has /session/log"
    );
    validate(&wd, "w.mcap");
}

#[test]
fn bad_live_addresses_and_a_port_in_use_are_refused_before_the_run() {
    let wd = Workdir::new();
    wd.run(&["run", "--cycles", "1", "--live", "nonsense", "-o", "s.mcap"])
        .fails_with("--live \"nonsense\": expected HOST:PORT");
    wd.run(&[
        "run",
        "--cycles",
        "1",
        "--live",
        "127.0.0.1:70000",
        "-o",
        "s.mcap",
    ])
    .fails_with("the port is not a number from 0 to 65535");
    wd.run(&["run", "--cycles", "1", "--live-rate", "10", "-o", "s.mcap"])
        .fails_with("--live");
    wd.run(&[
        "run",
        "--cycles",
        "1",
        "--live",
        "--live-rate",
        "0",
        "-o",
        "s.mcap",
    ])
    .fails_with("--live-rate");
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap().to_string();
    wd.run(&["run", "--cycles", "1", "--live", &addr, "-o", "s.mcap"])
        .fails_with("cannot serve there");
    assert!(
        wd.files().is_empty(),
        "a refused run leaves no file: {:?}",
        wd.files()
    );
}

/// Every topic and field the shipped Foxglove layout plots is one a session has: the layout
/// cannot silently go stale when a schema changes.
#[test]
fn the_shipped_foxglove_layout_names_only_channels_and_fields_of_the_schemas() {
    use ccp::session::schema;
    let text = std::fs::read_to_string(repo().join("data/foxglove/ccp-layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).expect("the layout is JSON");
    let mut paths = Vec::new();
    fn collect(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    match (k.as_str(), x.as_str()) {
                        ("value" | "topicPath" | "topicToRender", Some(s)) => out.push(s.into()),
                        _ => collect(x, out),
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|x| collect(x, out)),
            _ => {}
        }
    }
    collect(&layout["configById"], &mut paths);
    assert!(paths.len() > 20, "{paths:?}");
    let joints = ["knee", "left_hip", "left_knee", "right_hip", "right_knee"];
    let schema_of = |topic: &str| -> Option<&'static schema::SchemaDef> {
        if let Some(j) = topic
            .strip_prefix("/joint/")
            .and_then(|t| t.strip_suffix("/state"))
        {
            return joints.contains(&j).then_some(&schema::JOINT_STATE);
        }
        Some(match topic {
            schema::GAIT_EVENT_TOPIC => &schema::GAIT_EVENT,
            schema::SAFETY_EVENT_TOPIC => &schema::SAFETY_EVENT,
            schema::RT_TIMING_TOPIC => &schema::RT_TIMING,
            schema::LOG_TOPIC => &schema::LOG,
            _ => return None,
        })
    };
    let mut plotted = std::collections::BTreeSet::new();
    for p in &paths {
        let (topic, field) = p.split_once('.').unwrap_or((p, ""));
        let def = schema_of(topic).unwrap_or_else(|| panic!("{p}: no session has {topic}"));
        if !field.is_empty() {
            let s: serde_json::Value = serde_json::from_str(def.text).unwrap();
            assert!(
                s["properties"].get(field).is_some(),
                "{p}: {} has no field {field}",
                def.name
            );
            plotted.insert(field.to_string());
        }
    }
    for f in [
        "theta_e_rad",
        "theta_h_meas_rad",
        "y_rad",
        "torque_cmd_nm",
        "torque_interaction_nm",
        "phase",
        "kind",
        "bad_frames",
        "lost_frames",
        "compute_p99_us",
    ] {
        assert!(plotted.contains(f), "the layout does not plot {f}");
    }
}

/// A block session (`--encoding protobuf-block`) still serves one `ccp.JointState` per tick:
/// the client decodes them with `mcap-protobuf-support` from the advertised schema; the file
/// has the blocks, the same as without the client.
#[test]
fn a_block_session_serves_one_joint_state_per_tick_to_a_live_client() {
    let wd = Workdir::new();
    let common = [
        "run",
        "--protocol",
        "learning:60",
        "--seed",
        "3",
        "--encoding",
        "protobuf-block",
    ];
    let mut live: Vec<&str> = common.to_vec();
    live.extend(["--live", "127.0.0.1:0", "-o", "live.mcap"]);
    let (report, _) = run_with_client(&wd, &live, "/joint/knee/state", 25);
    let channel = &report["channels"]["/joint/knee/state"];
    assert_eq!(channel["schemaName"], "ccp.JointState", "{report}");
    assert_eq!(channel["encoding"], "protobuf", "{report}");
    assert_eq!(
        report["channels"]["/pilot/truth"]["schemaName"],
        "ccp.PilotTruth"
    );
    let messages = report["messages"].as_array().unwrap();
    assert_eq!(messages.len(), 25);
    for m in messages {
        let (t, log) = (m["t_ns"].as_u64().unwrap(), m["log_time"].as_u64().unwrap());
        assert_eq!(t, log, "{m}");
        assert_eq!(m["seq"].as_u64().unwrap() * 1_000_000, t, "{m}");
        assert_eq!(t % 20_000_000, 0, "not on the 50 Hz grid: {m}");
    }
    let mut plain: Vec<&str> = common.to_vec();
    plain.extend(["-o", "plain.mcap"]);
    wd.run(&plain).ok();
    assert!(
        std::fs::read(wd.path("live.mcap")).unwrap()
            == std::fs::read(wd.path("plain.mcap")).unwrap(),
        "the block session with a live client differs from the one without"
    );
    let v = validate(&wd, "live.mcap");
    assert_eq!(v["metadata"]["ccp"]["encoding"], "protobuf-block");
}
