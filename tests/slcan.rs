//! The field buses end to end. SLCAN over pseudo-terminal pairs made by `socat`: frames across
//! a pair both ways and malformed input counted; `ccp run` against `ccp sim-nodes` in two
//! processes with real timing; `ccp run` against a Python node built on python-can, cantools
//! and autosar-e2e only. Then the `candump -l` export read by python-can and cantools, SocketCAN
//! where the kernel has it (this machine's has not: skipped with a message), and bad bus input.
//!
//! The timing tests run one at a time (a lock) so that they do not load the 2-core machine for
//! each other, and with a relaxed watchdog (`state_timeout_s` 0.5 s instead of 20 ms): a shared
//! machine without realtime scheduling can stall a process for tens of milliseconds, and these
//! tests are about the wire, not the scheduler. The wire claims are strict: every command
//! arrives, no state frame is lost (alive counters contiguous), no line is malformed.

mod common;

use ccp::can::slcan::{SlcanBus, DEFAULT_BITRATE};
use ccp::can::socketcan::{SocketCanBus, SocketCanOpenError};
use ccp::can::{Bus, BusError, Frame};
use common::{repo, run_python, validate, Workdir};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::sync::Mutex;
use std::time::{Duration, Instant};

// The counting allocator of the allocation test (counts per thread).
#[global_allocator]
static GLOBAL: common::counting::Counting = common::counting::Counting;

/// One timing-sensitive test at a time.
static TIMING: Mutex<()> = Mutex::new(());

fn timing() -> std::sync::MutexGuard<'static, ()> {
    TIMING.lock().unwrap_or_else(|e| e.into_inner())
}

/// A run configuration with the watchdog relaxed for a machine without realtime scheduling.
const RELAXED: &str = "(format_version: 1, kind: \"run_config\", safety: (state_timeout_s: 0.5))\n";

// ---------------------------------------------------------------------------------------------
// Child processes and their output.

/// The lines a child writes on one stream, read by a thread as they come.
struct Lines {
    rx: Receiver<String>,
    seen: Vec<String>,
}

impl Lines {
    fn new(stream: impl Read + Send + 'static) -> Self {
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            rx,
            seen: Vec::new(),
        }
    }

    /// Waits up to `timeout` for a line containing `needle`.
    fn wait_for(&mut self, needle: &str, timeout: Duration) -> Option<String> {
        let end = Instant::now() + timeout;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.rx.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(needle) {
                        return Some(line);
                    }
                }
                Err(_) => return None,
            }
        }
        None
    }

    /// Everything written so far and until the stream closes (the child has exited).
    fn all(&mut self) -> String {
        while let Ok(line) = self.rx.recv_timeout(Duration::from_secs(5)) {
            self.seen.push(line);
        }
        self.seen.join("\n")
    }
}

/// Waits up to `timeout` for `child` to exit; kills it and fails the test otherwise.
fn wait_exit(child: &mut Child, what: &str, timeout: Duration) -> std::process::ExitStatus {
    let end = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if Instant::now() > end {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A pair of connected pseudo-terminals made by socat; killed on drop.
struct PtyPair {
    child: Child,
    a: PathBuf,
    b: PathBuf,
}

impl PtyPair {
    fn new() -> Self {
        let mut child = Command::new("socat")
            .args(["-d", "-d", "pty,raw,echo=0", "pty,raw,echo=0"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| {
                panic!(
                    "cannot run socat ({e}): the SLCAN tests make pseudo-terminal pairs with it; \
                     `make test` installs it (apt-get install socat)"
                )
            });
        let mut lines = Lines::new(child.stderr.take().expect("socat stderr"));
        let mut ptys = Vec::new();
        while ptys.len() < 2 {
            match lines.wait_for("PTY is ", Duration::from_secs(5)) {
                Some(l) => ptys.push(PathBuf::from(l.rsplit("PTY is ").next().unwrap().trim())),
                None => panic!("socat printed no pty names:\n{}", lines.seen.join("\n")),
            }
        }
        // Keep reading socat's log so that it never blocks on a full pipe.
        std::thread::spawn(move || while lines.rx.recv().is_ok() {});
        Self {
            child,
            b: ptys.pop().unwrap(),
            a: ptys.pop().unwrap(),
        }
    }

    /// Asks for SCHED_FIFO for the socat relay (as `--rt` does for `run` and `sim-nodes`): on a
    /// loaded machine the relay, at normal priority, delays frames by periods whatever the two
    /// ends do. True when granted.
    fn realtime(&self) -> bool {
        let param = libc::sched_param { sched_priority: 80 };
        // SAFETY: sched_setscheduler reads `param` only; the pid is our child's.
        unsafe { libc::sched_setscheduler(self.child.id() as i32, libc::SCHED_FIFO, &param) == 0 }
    }

    fn spec(path: &std::path::Path) -> String {
        format!("slcan:{}", path.display())
    }

    /// `--bus` for one bus per leg on two pairs: the `b` ends (`sim-nodes`' side), then the
    /// `a` ends (`run`'s side).
    fn legs(left: &PtyPair, right: &PtyPair) -> (String, String) {
        let bus = |l: &std::path::Path, r: &std::path::Path| {
            format!("left={},right={}", Self::spec(l), Self::spec(r))
        };
        (bus(&left.b, &right.b), bus(&left.a, &right.a))
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The longest overrun `run` reported on its `timing:` line, µs (0 without one).
fn longest_overrun_us(text: &str) -> u64 {
    text.lines()
        .filter(|l| l.starts_with("timing:"))
        .find_map(|l| {
            let rest = &l[l.find("(longest ")? + "(longest ".len()..];
            rest.split_whitespace().next()?.parse::<f64>().ok()
        })
        .map_or(0, |us| us.ceil() as u64)
}

/// The number just before `label` on the first line of `text` that starts with `prefix` and
/// holds `label`.
fn count(text: &str, prefix: &str, label: &str) -> u64 {
    let (line, at) = text
        .lines()
        .filter(|l| l.starts_with(prefix))
        .find_map(|l| l.find(label).map(|at| (l, at)))
        .unwrap_or_else(|| {
            panic!("no line starting with {prefix:?} and holding {label:?} in:\n{text}")
        });
    let token = line[..at].split_whitespace().last().unwrap_or("");
    token
        .trim_matches(|c: char| !c.is_ascii_digit())
        .parse()
        .unwrap_or_else(|_| panic!("no number before {label:?} in {line:?}"))
}

// ---------------------------------------------------------------------------------------------
// SlcanBus across a pty pair.

fn test_frames(n: usize) -> Vec<Frame> {
    (0..n)
        .map(|k| {
            let data: Vec<u8> = (0..k % 9).map(|i| (k * 7 + i * 31) as u8).collect();
            Frame::new(((k * 37) % 0x800) as u16, &data).unwrap()
        })
        .collect()
}

/// Sends `frames` on `from` and collects what `to` receives, within 5 s.
fn exchange(from: &mut SlcanBus, to: &mut SlcanBus, frames: &[Frame]) -> Vec<Frame> {
    let mut got = Vec::new();
    let mut buf = [Frame::default(); 16];
    let mut pump = |to: &mut SlcanBus, got: &mut Vec<Frame>| {
        let n = to.receive(0, &mut buf).expect("receive");
        got.extend_from_slice(&buf[..n]);
    };
    for f in frames {
        let end = Instant::now() + Duration::from_secs(5);
        loop {
            match from.send(0, f) {
                Ok(()) => break,
                Err(BusError::TxFull) if Instant::now() < end => pump(to, &mut got),
                Err(e) => panic!("send: {e}"),
            }
        }
    }
    let end = Instant::now() + Duration::from_secs(5);
    while got.len() < frames.len() && Instant::now() < end {
        let _ = from.receive(0, &mut []);
        pump(to, &mut got);
        std::thread::sleep(Duration::from_millis(1));
    }
    got
}

#[test]
fn slcan_frames_cross_a_pty_pair_both_ways() {
    let _t = timing();
    let pair = PtyPair::new();
    let mut a = SlcanBus::open(&pair.a, DEFAULT_BITRATE).expect("open a");
    let mut b = SlcanBus::open(&pair.b, DEFAULT_BITRATE).expect("open b");
    let frames = test_frames(400);
    assert_eq!(exchange(&mut a, &mut b, &frames), frames, "a → b");
    let back: Vec<Frame> = frames.iter().rev().copied().collect();
    assert_eq!(exchange(&mut b, &mut a, &back), back, "b → a");
    let (ca, cb) = (a.counts(), b.counts());
    assert_eq!((ca.tx_frames, ca.rx_frames), (400, 400));
    assert_eq!((cb.tx_frames, cb.rx_frames), (400, 400));
    // a was open when b sent its open sequence C, S8, O and its first status poll F (the
    // clock here stays at 0: one poll each); b discarded a's open sequence when it opened.
    assert_eq!(ca.control, 4, "{ca}");
    assert_eq!((ca.polls, cb.polls), (1, 1), "{ca} / {cb}");
    // Two hosts: neither answers the other's poll.
    assert_eq!(ca.status.reports + cb.status.reports, 0, "{ca} / {cb}");
    assert_eq!(ca.lines.malformed + cb.lines.malformed, 0, "{ca} / {cb}");
    assert_eq!(ca.io_errors + cb.io_errors, 0);
}

#[test]
fn slcan_send_and_receive_do_not_allocate() {
    use common::counting::allocations;
    let _t = timing();
    let pair = PtyPair::new();
    let mut a = SlcanBus::open(&pair.a, DEFAULT_BITRATE).expect("open a");
    let mut b = SlcanBus::open(&pair.b, DEFAULT_BITRATE).expect("open b");
    let frames = test_frames(64);
    let mut buf = [Frame::default(); 16];
    let mut got = 0;
    let before = allocations();
    for round in 0..20 {
        for f in &frames {
            a.send(round, f).expect("send");
        }
        // Receives with nothing there (would block) and with frames there.
        let end = Instant::now() + Duration::from_secs(5);
        while got < (round as usize + 1) * frames.len() && Instant::now() < end {
            got += b.receive(round, &mut buf).expect("receive");
            let _ = a.receive(round, &mut buf).expect("receive");
        }
    }
    let allocated = allocations() - before;
    assert_eq!(got, 20 * frames.len());
    assert_eq!(allocated, 0, "SlcanBus send/receive allocated");
}

#[test]
fn slcan_counts_malformed_refused_and_overlong_lines_from_the_wire() {
    let _t = timing();
    let pair = PtyPair::new();
    let mut bus = SlcanBus::open(&pair.b, DEFAULT_BITRATE).expect("open");
    let mut raw = std::fs::OpenOptions::new()
        .write(true)
        .open(&pair.a)
        .expect("open the other end");
    let mut stream = b"t1801AA\rnonsense\rT123456780\rt18\x07r1802\rt7FF0\r".to_vec();
    stream.extend_from_slice(&[b'x'; 40]);
    stream.extend_from_slice(b"\rt1234DEADBEEF\r");
    raw.write_all(&stream).expect("write");
    let mut got = Vec::new();
    let mut buf = [Frame::default(); 8];
    let end = Instant::now() + Duration::from_secs(5);
    while got.len() < 3 && Instant::now() < end {
        let n = bus.receive(0, &mut buf).expect("receive");
        got.extend_from_slice(&buf[..n]);
        std::thread::sleep(Duration::from_millis(1));
    }
    let want = [
        Frame::new(0x180, &[0xAA]).unwrap(),
        Frame::new(0x7FF, &[]).unwrap(),
        Frame::new(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
    ];
    assert_eq!(got, want);
    let c = bus.counts();
    // "nonsense" and the "t18" a bell cut off are malformed; the extended frame is refused.
    assert_eq!(c.lines.malformed, 2, "{c}");
    assert_eq!(c.lines.refused, 1, "{c}");
    assert_eq!(c.lines.overflows, 1, "{c}");
    assert_eq!((c.bells, c.remote, c.rx_frames), (1, 1, 3), "{c}");
}

// ---------------------------------------------------------------------------------------------
// `ccp run` against `ccp sim-nodes`.

/// The alive counters (low nibble of byte 1) of the state frames of joint 0 the controller
/// received, from the session's `/can/frames`.
fn received_state_counters(session: &std::path::Path) -> Vec<u8> {
    use ccp::session::{records, CanDir, Decoded, Record, RecordKind};
    let bytes = std::fs::read(session).expect("read session");
    records(&bytes)
        .only(&[RecordKind::CanFrame])
        .filter_map(|r| match r.expect("a record") {
            Decoded::Record(Record::CanFrame(f)) if f.dir == CanDir::Rx && f.id == 0x180 => {
                Some(f.data[1] & 0x0F)
            }
            _ => None,
        })
        .collect()
}

/// Starts the Python peer `tests/python/SCRIPT` with `args` and waits (30 s at most) for its
/// `ready` line; returns it with its standard output and error. `what` names it in the panic.
fn start_python(script: &str, args: &[&std::ffi::OsStr], what: &str) -> (Child, Lines, Lines) {
    let mut peer = Command::new(common::python())
        .arg(repo().join("tests/python").join(script))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn the python {what}: {e}"));
    let mut out = Lines::new(peer.stdout.take().unwrap());
    let mut perr = Lines::new(peer.stderr.take().unwrap());
    if out.wait_for("ready", Duration::from_secs(30)).is_none() {
        let _ = peer.kill();
        panic!("the python {what} did not start:\n{}", perr.all());
    }
    (peer, out, perr)
}

/// `ccp run` over the pair's `a` side with the wall clock, then `args`.
fn wall_run(wd: &Workdir, pair: &PtyPair, args: &[&str]) -> common::Run {
    let bus = PtyPair::spec(&pair.a);
    let mut all = vec!["run", "--bus", &bus, "--clock", "wall"];
    all.extend_from_slice(args);
    wd.run(&all)
}

/// Starts `ccp sim-nodes` on the pair's end b for 4 s with `extra` arguments and waits until
/// it listens for the controller.
fn start_sim_nodes(wd: &Workdir, pair: &PtyPair, extra: &[&str]) -> (Child, Lines) {
    start_sim_nodes_on(wd, &PtyPair::spec(&pair.b), extra)
}

/// [`start_sim_nodes`] on the bus spec `bus`.
fn start_sim_nodes_on(wd: &Workdir, bus: &str, extra: &[&str]) -> (Child, Lines) {
    let mut args = vec!["sim-nodes", "--bus", bus, "--duration", "4", "--wait", "20"];
    args.extend_from_slice(extra);
    let mut nodes = wd
        .command(&args)
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn sim-nodes");
    let mut err = Lines::new(nodes.stderr.take().unwrap());
    assert!(
        err.wait_for("waiting for the controller", Duration::from_secs(20))
            .is_some(),
        "sim-nodes did not start:\n{}",
        err.seen.join("\n")
    );
    (nodes, err)
}

#[test]
fn run_against_sim_nodes_across_processes_misses_no_state_frame() {
    let _t = timing();
    let wd = Workdir::new();
    wd.write("relaxed.ron", RELAXED);
    let pair = PtyPair::new();
    let (mut nodes, mut nodes_err) = start_sim_nodes(&wd, &pair, &[]);
    let run = wall_run(
        &wd,
        &pair,
        &[
            "--duration",
            "3",
            "--config",
            "relaxed.ron",
            "--log-can",
            "-o",
            "s.mcap",
        ],
    )
    .ok();
    let status = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
    let nodes_text = nodes_err.all();
    assert!(status.success(), "sim-nodes failed: {status}\n{nodes_text}");
    let err = run.stderr();
    let ticks = count(&err, "knee:", "ticks");
    assert_eq!(ticks, 3001, "{err}");
    // Every command reached the nodes, and every frame the controller got was sound.
    // One command per tick, and the final zero command at the end.
    assert_eq!(
        count(&nodes_text, "sim-nodes:", "in,"),
        ticks + 1,
        "{nodes_text}"
    );
    assert_eq!(
        count(&nodes_text, "sim-nodes:", "malformed"),
        0,
        "{nodes_text}"
    );
    for label in ["unknown", "bad", "lost", "tx errors"] {
        assert_eq!(count(&err, "bus:", label), 0, "{label}: {err}");
    }
    assert_eq!(count(&err, "link:", "malformed"), 0, "{err}");
    // No state frame missed: the alive counters the controller received are contiguous, and
    // (after the nodes' start, one tick behind) there is one per tick.
    let counters = received_state_counters(&wd.path("s.mcap"));
    // The answers to the last commands come after the last tick: a few, and as many more as
    // the ticks a host stall made run late (the loop catches up, commands go out back to back).
    let late_ticks = longest_overrun_us(&err) / 1000;
    assert!(
        counters.len() as u64 + 5 + late_ticks >= ticks,
        "{} state frames in {ticks} ticks ({late_ticks} ticks of overrun)\n{err}",
        counters.len()
    );
    let gaps = counters
        .windows(2)
        .filter(|w| w[1] != (w[0] + 1) % 15)
        .count();
    assert_eq!(
        gaps,
        0,
        "alive counter gaps in {} state frames",
        counters.len()
    );
    // The session: valid for the Python reader, a field run without ground truth.
    let v = validate(&wd, "s.mcap");
    assert_eq!(v["channels"]["/joint/knee/state"], ticks, "{v}");
    assert!(v["channels"].get("/pilot/truth").is_none(), "{v}");
    assert!(
        v["channels"]["/can/frames"].as_u64().unwrap() > 2 * ticks,
        "{v}"
    );
    assert_eq!(v["metadata"]["ccp"]["bus"], PtyPair::spec(&pair.a), "{v}");
}

#[test]
fn a_node_falling_silent_in_another_process_trips_the_controllers_watchdog() {
    let _t = timing();
    let wd = Workdir::new();
    wd.write("relaxed.ron", RELAXED);
    // The nodes' process stops sending states 1 s into the run, for 1 s: longer than the
    // relaxed 0.5 s watchdog.
    wd.write(
        "silent.ron",
        "(faults: [(at_s: 1.0, fault: Silence(joint: 0, duration_s: 1.0))])",
    );
    let pair = PtyPair::new();
    let (mut nodes, _) = start_sim_nodes(&wd, &pair, &["--config", "silent.ron"]);
    let run = wall_run(
        &wd,
        &pair,
        &["--duration", "3", "--config", "relaxed.ron", "-o", "s.mcap"],
    );
    let _ = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
    assert_eq!(run.code(), Some(1), "{}", run.stderr());
    assert!(
        run.stderr()
            .contains("no valid state frame within the watchdog timeout"),
        "{}",
        run.stderr()
    );
    let v = validate(&wd, "s.mcap");
    assert_eq!(v["channels"]["/safety/event"], 1, "{v}");
}

#[test]
fn sim_nodes_give_up_when_no_controller_speaks() {
    let _t = timing();
    let wd = Workdir::new();
    let pair = PtyPair::new();
    wd.run(&[
        "sim-nodes",
        "--bus",
        &PtyPair::spec(&pair.b),
        "--wait",
        "0.3",
    ])
    .fails_with("no frame from the controller within 0.3 s");
}

// ---------------------------------------------------------------------------------------------
// An external node: python-can, cantools and autosar-e2e.

#[test]
fn a_python_node_speaks_the_protocol_the_dbc_describes() {
    let _t = timing();
    let wd = Workdir::new();
    wd.write("relaxed.ron", RELAXED);
    let pair = PtyPair::new();
    let dbc = repo().join("schemas/ccp_node.dbc");
    let (mut peer, mut out, mut perr) = start_python(
        "slcan_peer.py",
        &[pair.b.as_os_str(), dbc.as_os_str()],
        "peer",
    );
    let run = wall_run(
        &wd,
        &pair,
        &[
            "--rate",
            "250",
            "--duration",
            "2",
            "--config",
            "relaxed.ron",
            "--log-can",
            "-o",
            "p.mcap",
        ],
    )
    .ok();
    let status = wait_exit(&mut peer, "the python peer", Duration::from_secs(30));
    let text = out.all();
    assert!(
        status.success(),
        "python peer: {status}\n{text}\n{}",
        perr.all()
    );
    let report: serde_json::Value =
        serde_json::from_str(text.lines().last().unwrap()).expect("the peer's JSON report");
    let err = run.stderr();
    let ticks = count(&err, "knee:", "ticks");
    assert_eq!(ticks, 501, "{err}");
    // The peer decoded every command with the DBC (one per tick and the final zero command):
    // E2E sound, counters in sequence.
    assert_eq!(report["commands"], ticks + 1, "{report}");
    assert!(
        report["heartbeats_sent"].as_u64().unwrap() >= 10,
        "{report}"
    );
    assert_eq!(report["e2e_failures"], 0, "{report}");
    assert_eq!(report["counter_errors"], 0, "{report}");
    assert_eq!(
        report["signals"],
        serde_json::json!(["Counter", "Crc", "Mode", "Torque"])
    );
    // Disabled until the first state came back, torque mode from then on, never the safe
    // state's damping.
    let mode = |m: &str| report["modes"][m].as_u64().unwrap_or(0);
    assert_eq!(mode("0") + mode("1"), ticks + 1, "{report}");
    assert!(mode("1") > ticks / 2, "{report}");
    let all = report["torques"].as_array().unwrap();
    let (last, torques) = all.split_last().unwrap();
    assert_eq!(last.as_f64(), Some(0.0), "the final zero command");
    let first_torque = torques
        .iter()
        .position(|t| t != 0.0)
        .unwrap_or(torques.len());
    // Disabled only at the start (until the node's heartbeat and first state) and at the end;
    // then the torque ramps in from zero (safety.ramp_in_s), its first command zero.
    assert_eq!(
        first_torque as u64,
        mode("0") - 1 + 1,
        "disabled commands only at the start and at the end: {report}"
    );
    // The torques it decoded are those the controller logged, to half an LSB (0.005 N·m).
    let bytes = std::fs::read(wd.path("p.mcap")).unwrap();
    let traj = ccp::session::Trajectories::from_bytes(&bytes).expect("session");
    let logged = traj.joint("knee").expect("knee states");
    let decoded = torques;
    assert_eq!(decoded.len(), logged.len());
    for (k, (d, s)) in decoded.iter().zip(logged).enumerate() {
        let d = d.as_f64().unwrap();
        assert!(
            (d - s.torque_cmd_nm).abs() <= 0.005 + 1e-9,
            "tick {k}: DBC {d}, logged {}",
            s.torque_cmd_nm
        );
    }
    // The controller took every state, gait event and heartbeat the peer sent (all but what came after its
    // last tick), with no CRC or counter error.
    for label in ["unknown", "bad", "lost"] {
        assert_eq!(count(&err, "bus:", label), 0, "{label}: {err}");
    }
    let sent = report["states_sent"].as_u64().unwrap()
        + report["heel_strikes_sent"].as_u64().unwrap()
        + report["heartbeats_sent"].as_u64().unwrap();
    let received = count(&err, "bus:", "frames received");
    // Frame for frame (the session logs every received frame, --log-can): what the controller
    // received is what the peer sent, in order, up to the frames that came after its last
    // tick. (Counting alone allowed two of those; a host stall before the last ticks leaves
    // more answers unread, and the count failed a healthy run.)
    assert_eq!(count(&err, "bus:", "records dropped"), 0, "{err}");
    let rx: Vec<(u64, String)> = ccp::session::records(&bytes)
        .filter_map(|d| match d.unwrap() {
            ccp::session::Decoded::Record(ccp::session::Record::CanFrame(f))
                if f.dir == ccp::session::CanDir::Rx =>
            {
                let hex: String = f.payload().iter().map(|b| format!("{b:02x}")).collect();
                Some((u64::from(f.id), hex))
            }
            _ => None,
        })
        .collect();
    let sent_frames: Vec<(u64, String)> = report["sent_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| (f[0].as_u64().unwrap(), f[1].as_str().unwrap().to_string()))
        .collect();
    assert_eq!(sent_frames.len() as u64, sent, "{report}");
    assert_eq!(rx.len() as u64, received, "{err}");
    assert!(
        rx.len() <= sent_frames.len() && rx[..] == sent_frames[..rx.len()],
        "received {received} of {sent}, not a prefix of what the peer sent\n{err}"
    );
    // What it did not receive came after its last tick: at least the answer to the final
    // zero command, and not a whole cycle of frames.
    assert!(
        received < sent && sent - received < 100,
        "received {received} of {sent}\n{err}"
    );
    let heel = report["heel_strikes_sent"].as_u64().unwrap();
    assert!(
        heel >= 2 && count(&err, "knee:", "cycles") + 1 >= heel,
        "{report}\n{err}"
    );
    let v = validate(&wd, "p.mcap");
    assert_eq!(v["channels"]["/joint/knee/state"], ticks, "{v}");
}

// ---------------------------------------------------------------------------------------------
// candump export.

#[test]
fn candump_export_is_read_by_python_can_and_decoded_by_cantools() {
    let wd = Workdir::new();
    wd.run(&["run", "--cycles", "1", "--log-can", "-o", "s.mcap"])
        .ok();
    wd.run(&["inspect", "--candump", "s.mcap", "-o", "s.log"])
        .ok();
    let stdout = wd.run(&["inspect", "--candump", "s.mcap"]).ok().stdout();
    assert_eq!(stdout, wd.read("s.log"));
    // `(0000000000.001000) can0 180#52816A… R`: 10.6 digits of time, 3 hex digits of id, the
    // direction.
    for line in stdout.lines() {
        let (time, rest) = line
            .split_once(") can0 ")
            .unwrap_or_else(|| panic!("{line}"));
        let (rest, dir) = rest.rsplit_once(' ').unwrap_or_else(|| panic!("{line}"));
        assert!(dir == "R" || dir == "T", "{line}");
        let (sec, usec) = time.trim_start_matches('(').split_once('.').unwrap();
        let (id, data) = rest.split_once('#').unwrap_or_else(|| panic!("{line}"));
        let hex = |s: &str| {
            s.bytes()
                .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_lowercase())
        };
        assert!(
            sec.len() == 10 && usec.len() == 6 && id.len() == 3,
            "{line}"
        );
        assert!(
            hex(id) && hex(data) && data.len() % 2 == 0 && data.len() <= 16,
            "{line}"
        );
    }
    let v = validate(&wd, "s.mcap");
    let frames = v["channels"]["/can/frames"].as_u64().unwrap();
    assert_eq!(stdout.lines().count() as u64, frames);
    let out = run_python(
        "read_candump.py",
        &[
            wd.path("s.log").as_os_str(),
            repo().join("schemas/ccp_node.dbc").as_os_str(),
        ],
    );
    let r: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(r["frames"], frames, "{r}");
    assert!(
        r["rx"].as_u64().unwrap() > 0 && r["tx"].as_u64().unwrap() > 0,
        "{r}"
    );
    assert_eq!(
        (r["unknown"].as_u64(), r["undecodable"].as_u64()),
        (Some(0), Some(0)),
        "{r}"
    );
    for m in [
        "COMMAND_0",
        "STATE_0",
        "DIAGNOSTIC_0",
        "HEARTBEAT_NODE0",
        "GAIT_EVENT_L",
    ] {
        assert!(r["by_message"][m].as_u64().unwrap_or(0) > 0, "{m}: {r}");
    }
    // The first frames are the session's, byte for byte, at the session's times.
    use ccp::session::{records, Decoded, Record, RecordKind};
    let bytes = std::fs::read(wd.path("s.mcap")).unwrap();
    let session: Vec<_> = records(&bytes)
        .only(&[RecordKind::CanFrame])
        .filter_map(|r| match r.unwrap() {
            Decoded::Record(Record::CanFrame(f)) => Some(f),
            _ => None,
        })
        .take(50)
        .collect();
    for (f, p) in session.iter().zip(r["first"].as_array().unwrap()) {
        let hex: String = f.payload().iter().map(|b| format!("{b:02X}")).collect();
        assert_eq!(p[1], f.id);
        assert_eq!(p[2], false);
        assert_eq!(p[3], hex);
        assert_eq!(p[4], f.dir == ccp::session::CanDir::Rx);
        assert!((p[0].as_f64().unwrap() - f.t_ns as f64 * 1e-9).abs() < 1e-6);
    }
    // On an absolute time base: the origin given (a simulation has none of its own) plus the
    // log time, to the microsecond.
    let start = "2026-12-17T11:30:04.123456Z";
    let log = wd
        .run(&["inspect", "--candump", "s.mcap", "--start-utc", start])
        .ok()
        .stdout();
    assert_eq!(log.lines().count(), stdout.lines().count());
    for (f, line) in session.iter().zip(log.lines()) {
        let t = 1_797_507_004_123_456_000u64 + f.t_ns;
        let expected = format!(
            "({}.{:06}) can0 ",
            t / 1_000_000_000,
            t % 1_000_000_000 / 1000
        );
        assert!(line.starts_with(&expected), "{line}, expected {expected}");
    }
}

#[test]
fn candump_needs_a_session_with_can_frames() {
    let wd = Workdir::new();
    wd.run(&["run", "--cycles", "1", "-o", "s.mcap"]).ok();
    wd.run(&["inspect", "--candump", "s.mcap", "-o", "s.log"])
        .fails_with("s.mcap: no /can/frames channel: record the session with `ccp run --log-can`");
    wd.write("m.ron", "(kind: \"dmp_model\")");
    wd.run(&["inspect", "--candump", "m.ron", "-o", "s.log"])
        .fails_with("m.ron: not an MCAP session");
    wd.run(&["inspect", "--candump", "s.mcap", "--iface", "can 0"])
        .fails_with("--iface: `can 0` is not an interface name");
    wd.run(&[
        "inspect",
        "--candump",
        "s.mcap",
        "--start-utc",
        "17.12.2026 11:30",
    ])
    .fails_with("\"17.12.2026 11:30\" is not an RFC 3339 UTC time");
    wd.run(&["inspect", "s.mcap", "-o", "x.log"])
        .fails_with("--candump");
    assert_eq!(wd.files(), ["m.ron", "s.mcap"]);
}

// ---------------------------------------------------------------------------------------------
// SocketCAN.

#[test]
fn socketcan_round_trip_on_vcan0_or_skip() {
    let mut a = match SocketCanBus::open("vcan0", None) {
        Ok(bus) => bus,
        Err(
            e @ (SocketCanOpenError::NoKernelSupport { .. }
            | SocketCanOpenError::NoSuchInterface { .. }),
        ) => {
            common::skip("socketcan_round_trip_on_vcan0_or_skip", &e.to_string());
            return;
        }
        Err(e) => panic!("{e}"),
    };
    let mut b = SocketCanBus::open("vcan0", None).expect("a second socket");
    let frames = test_frames(50);
    for f in &frames {
        a.send(0, f).expect("send");
    }
    let mut got = Vec::new();
    let mut buf = [Frame::default(); 16];
    let end = Instant::now() + Duration::from_secs(2);
    while got.len() < frames.len() && Instant::now() < end {
        let n = b.receive(0, &mut buf).expect("receive");
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, frames);
}

// ---------------------------------------------------------------------------------------------
// Bad bus input: a clear message, exit code 2, no panic, no file.

#[test]
fn bad_field_buses_are_refused_with_what_is_wrong_and_write_nothing() {
    let wd = Workdir::new();
    let run = |bus: &str, extra: &[&str]| {
        let mut args = vec!["run", "--bus", bus, "-o", "x.mcap"];
        args.extend_from_slice(extra);
        wd.run(&args)
    };
    let wall = ["--clock", "wall"];
    run("slcan:/dev/ccp-no-such-tty", &wall)
        .fails_with("--bus: slcan:/dev/ccp-no-such-tty: no such device (expected a serial port");
    run("slcan:/dev/null", &wall).fails_with("slcan:/dev/null: not a serial port (not a tty)");
    let plain = wd.write("plain.txt", "not a tty");
    run(&format!("slcan:{}", plain.display()), &wall).fails_with("not a serial port (not a tty)");
    run("slcan:/dev/ttyS0@12345", &wall)
        .fails_with("bus `slcan:/dev/ttyS0@12345`: bitrate 12345 bit/s has no SLCAN code (expected one of 10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000, 1000000)");
    run("slcan:/dev/null", &[])
        .fails_with("clock: a field bus (slcan:/dev/null@1000000) runs in real time: clock must be wall (--clock wall), not `sim`");
    run("socketcan:can0", &wall).fails_with("--bus: socketcan:can0: ");
    run("socketcan:", &wall).fails_with("bus `socketcan:`: no interface name");
    run("slcan:/dev/null", &["--clock", "wall", "--plant", "ankle"])
        .fails_with("--plant: unknown plant `ankle` (expected knee or hualex)");
    run("slcan:/dev/null", &["--clock", "wall", "--cycles", "2"]).fails_with(
        "--cycles and --protocol drive the simulated pilot: on a field bus the pilot is real",
    );
    run(
        "slcan:/dev/null",
        &["--clock", "wall", "--protocol", "irregular"],
    )
    .fails_with("--cycles and --protocol drive the simulated pilot");
    run("sim", &["--duration", "3"]).fails_with("--duration is for field buses");
    run("sim", &["--plant", "hualex"]).fails_with("--plant is for field buses");
    wd.run(&["sim-nodes", "--bus", "sim:knee"])
        .fails_with("sim-nodes puts the simulated nodes on a field bus");
    wd.run(&["sim-nodes", "--bus", "slcan:/dev/null"])
        .fails_with("--bus: slcan:/dev/null: not a serial port (not a tty)");
    wd.run(&["sim-nodes", "--bus", "slcan:/dev/null", "--plant", "ankle"])
        .fails_with("--plant: unknown plant `ankle`");
    wd.run(&["sim-nodes", "--bus", "socketcan:can0"])
        .fails_with("socketcan:can0: ");
    assert_eq!(wd.files(), ["plain.txt"]);
}

/// `ccp run` with each commercial drive against `ccp sim-nodes --drive` emulating it, across
/// processes over a pseudo-terminal pair: the start-up (enter motor mode; NMT, SDO sequence,
/// enable), 3 s of the knee, the drive replies turned into joint state, the pilot's strap and
/// shoe beside the drive (our node frames beside AK, DBC frames beside CiA 402) into θ_h and
/// heel strikes.
#[test]
fn run_drives_each_simulated_drive_across_processes() {
    let _t = timing();
    for (kind, entry) in [
        (
            "ak-mit",
            "(kind: \"ak-mit\", can_id: 1, model: \"AK10-9\", timeout_ms: Some(500.0), strap: Node, heel: Node)",
        ),
        // The drive's own PD: the emulated drive runs the MIT law on the reference and gains
        // it is sent (sim-nodes needs no setting: the law is the drive's).
        (
            "ak-mit",
            "(kind: \"ak-mit\", can_id: 1, model: \"AK10-9\", timeout_ms: Some(500.0), strap: Node, heel: Node, mode: \"drive-pd\")",
        ),
        (
            "cia402",
            "(kind: \"cia402\", can_id: 1, timeout_ms: Some(500.0), heartbeat_timeout_ms: 1000, \
             strap: Dbc((message: \"STRAP_0\", signal: \"Pitch\", scale: 0.017453292519943295)), \
             heel: Dbc((message: \"SHOE_L\", signal: \"Force\", threshold: 200.0)))",
        ),
    ] {
        eprintln!("case: {kind} {entry}");
        let wd = Workdir::new();
        // Besides the relaxed watchdog, no encoder plausibility check (`encoder_window_s` 0): a
        // host stall of tens of milliseconds delivers the drive's replies late and in a burst,
        // and the angle then outruns the integral of the velocity the loop saw (a loaded machine
        // tripped it once: a 51 ms stall at t = 1.37 s). The check itself is tested in-process
        // (control::safety's unit tests, tests/cli/faults.rs); this test is about the wire.
        wd.write(
            "drive.ron",
            format!("(format_version: 1, kind: \"run_config\", safety: (state_timeout_s: 0.5, encoder_window_s: 0.0), drives: {{\"knee\": {entry}}})\n"),
        );
        let pair = PtyPair::new();
        // sim-nodes' uniform set-up sends the same sensors: node frames beside an AK drive,
        // the shipped DBC's beside a CiA 402 one.
        let (mut nodes, mut nodes_err) = start_sim_nodes(&wd, &pair, &["--drive", kind]);
        let run = wall_run(
            &wd,
            &pair,
            &["--duration", "3", "--config", "drive.ron", "-o", "s.mcap"],
        )
        .ok();
        let status = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
        let nodes_text = nodes_err.all();
        assert!(
            status.success(),
            "{kind}: sim-nodes failed: {status}\n{nodes_text}"
        );
        assert!(
            nodes_text.contains(&format!("emulating 1 {kind} drive")),
            "{nodes_text}"
        );
        let err = run.stderr();
        assert!(err.contains(&format!("1 {kind} drive(s) started")), "{err}");
        let ticks = count(&err, "knee:", "ticks");
        assert_eq!(ticks, 3001, "{kind}: {err}");
        // The shoe's heel strikes (1.1 s and 2.2 s) reached the controller: its cycles.
        assert!(count(&err, "knee:", "cycles") >= 2, "{kind}: {err}");
        for label in ["bad", "unclaimed frames", "tx errors"] {
            assert_eq!(
                count(&err, "link: drives", label),
                0,
                "{kind} {label}: {err}"
            );
        }
        assert_eq!(
            count(&nodes_text, "sim-nodes:", "unexpected frames"),
            0,
            "{nodes_text}"
        );
        // A reply (AK) or TPDO1 (CiA 402) for every tick's command, less those still on the
        // wire at the end and the ticks a host stall made run late.
        let replies = count(&err, "link: drives", "replies");
        let late_ticks = longest_overrun_us(&err) / 1000;
        assert!(
            replies + 5 + late_ticks >= ticks,
            "{kind}: {replies} replies in {ticks} ticks ({late_ticks} ticks of overrun)\n{err}"
        );
        let v = validate(&wd, "s.mcap");
        assert_eq!(v["channels"]["/joint/knee/state"], ticks, "{v}");
    }
}

/// The seconds after `label` (`bus-off at 1.234 s`, `is off at t = 1.235 s`) in `text`.
fn seconds_after(text: &str, label: &str) -> f64 {
    let at = text
        .find(label)
        .unwrap_or_else(|| panic!("no {label:?} in:\n{text}"));
    text[at + label.len()..]
        .split_whitespace()
        .next()
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no seconds after {label:?} in:\n{text}"))
}

/// Bus-off reported by the adapter: `sim-nodes --drive ak-mit` plays the SLCAN adapter and,
/// when its drives' bus goes off (`BusOff` at 1.0 s), sends the state line `sb256256` and
/// answers the host's `F` polls with the error-passive and bus-error flags; `run` reads the
/// line as it comes with the frames and reaches the safe state (`link_errors`, "the drives'
/// CAN bus is off") within 2 control periods of it, on its own clock.
#[test]
fn run_reaches_the_safe_state_within_2_periods_of_the_adapters_bus_off_report() {
    let _t = timing();
    let wd = Workdir::new();
    wd.write(
        "drive.ron",
        "(format_version: 1, kind: \"run_config\", safety: (state_timeout_s: 0.5, encoder_window_s: 0.0), \
         drives: {\"knee\": (kind: \"ak-mit\", can_id: 1, timeout_ms: Some(500.0), strap: Node, heel: Node)})\n",
    );
    wd.write(
        "nodes.ron",
        "(format_version: 1, kind: \"run_config\", faults: [(at_s: 1.0, fault: BusOff)])\n",
    );
    let pair = PtyPair::new();
    let (mut nodes, mut nodes_err) =
        start_sim_nodes(&wd, &pair, &["--drive", "ak-mit", "--config", "nodes.ron"]);
    let run = wall_run(
        &wd,
        &pair,
        &["--duration", "3", "--config", "drive.ron", "-o", "s.mcap"],
    );
    let status = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
    let nodes_text = nodes_err.all();
    assert!(status.success(), "sim-nodes failed: {status}\n{nodes_text}");
    let err = run.stderr();
    assert_eq!(run.code(), Some(1), "{err}");
    // The host polled the adapter's flags (every 100 ms) and the adapter answered.
    assert!(count(&err, "link:", "status polls") >= 5, "{err}");
    assert!(
        count(&nodes_text, "link: slcan", "status polls") >= 5,
        "{nodes_text}"
    );
    // It read no error before the bus went off, then the bus-off line.
    assert!(err.contains("state BusOff"), "{err}");
    let reported = seconds_after(&err, "bus-off at ");
    let safe = seconds_after(&err, "the drives' CAN bus is off at t = ");
    // The nodes' clock starts at the controller's first frame, and a host stall (hundreds of
    // milliseconds on a loaded VM) shifts the two clocks: only roughly 1 s on the run's.
    assert!(
        (0.3..2.5).contains(&reported),
        "bus-off reported at {reported} s\n{err}"
    );
    assert!(
        safe >= reported && safe - reported <= 0.002 + 1e-9,
        "safe state at {safe} s, bus-off reported at {reported} s\n{err}"
    );
    let v = validate(&wd, "s.mcap");
    assert!(v["channels"]["/safety/event"].as_u64().unwrap() >= 1, "{v}");
}

/// `ccp calibrate` against `ccp sim-nodes --drive` over a pseudo-terminal pair, the simulated
/// pilot standing at 5° and then flexing slowly (a 4 s sine cycle of 40°): each drive kind's
/// zero (AK: the set-zero frame, a small residual; CiA 402: the stored offset, the standing
/// angle) and direction; then `run --calibration` applies the file and records it in the
/// session, and refuses one measured with another drive.
#[test]
fn calibrate_measures_zero_and_direction_through_each_simulated_drive() {
    let _t = timing();
    let wd = Workdir::new();
    wd.write(
        "stand-flex.ron",
        "(format_version: 1, kind: \"pilot_protocol\", name: \"stand-then-flex\", \
         cycles: [(period_s: Some(4.0), shape: Sine(offset_deg: 5.0, amplitude_deg: 40.0))])\n",
    );
    for kind in ["ak-mit", "cia402"] {
        let pair = PtyPair::new();
        let (mut nodes, mut nodes_err) = start_sim_nodes(
            &wd,
            &pair,
            &["--drive", kind, "--protocol", "stand-flex.ron"],
        );
        let bus = PtyPair::spec(&pair.a);
        let out = format!("cal-{kind}.ron");
        let r = wd
            .run(&[
                "calibrate",
                "--bus",
                &bus,
                "--drive",
                kind,
                "--hold",
                "0.4",
                "--flex",
                "1.0",
                "-o",
                &out,
            ])
            .ok();
        let status = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
        assert!(status.success(), "{kind}: {}", nodes_err.all());
        assert!(r.stderr().contains("now flex each joint"), "{}", r.stderr());
        let c = ccp::drive::calibrate::Calibration::parse(&wd.read(&out), &out).unwrap();
        let k = &c.joints["knee"];
        assert_eq!(
            (k.drive.as_str(), k.can_id, k.invert),
            (kind, 1, false),
            "{k:?}"
        );
        assert!(k.travel_rad > 20f64.to_radians(), "{k:?}");
        match kind {
            "ak-mit" => {
                assert_eq!(k.method, "set-zero");
                assert!(k.zero_offset_rad.abs() < 5f64.to_radians(), "{k:?}");
            }
            _ => {
                assert_eq!(k.method, "stored-offset");
                let deg = k.zero_offset_rad.to_degrees();
                assert!((4.0..15.0).contains(&deg), "{k:?}");
            }
        }
        let s = format!("s-{kind}.mcap");
        wd.run(&[
            "run",
            "--drive",
            kind,
            "--cycles",
            "1",
            "--calibration",
            &out,
            "-o",
            &s,
        ])
        .ok();
        let v = validate(&wd, &s);
        assert_eq!(
            v["metadata"]["ccp"]["calibration"].as_str(),
            Some(out.as_str()),
            "{v}"
        );
        assert!(v["attachments"]["calibration.ron"].is_object(), "{v}");
    }
    wd.run(&[
        "run",
        "--drive",
        "ak-mit",
        "--calibration",
        "cal-cia402.ron",
        "-o",
        "x.mcap",
    ])
    .fails_with("joint `knee` was calibrated with cia402 id 1, and its drive is ak-mit id 1");
    assert!(!wd.exists("x.mcap"));
}

/// `ccp run --drive` against drives that are not our code, over a pseudo-terminal pair:
/// `tests/python/drive_peer.py` plays an AK drive (TMotorCANControl's decoding, the manual's
/// reply packing) and a CiA 402 drive (a `canopen` LocalNode whose own SDO server, NMT slave
/// and PDO code take our start-up, our NMT commands and our RPDO). The peer's 1-DOF joint is a
/// toy without a pilot: the run may end in the safe state; the wire is what is checked.
#[test]
fn run_drives_drives_that_are_not_ours_across_processes() {
    let _t = timing();
    for kind in ["ak", "cia402"] {
        let wd = Workdir::new();
        let entry = match kind {
            "ak" => "(kind: \"ak-mit\", can_id: 1, model: \"AK10-9\", timeout_ms: Some(500.0))",
            _ => {
                "(kind: \"cia402\", can_id: 1, timeout_ms: Some(500.0), heartbeat_timeout_ms: 1000)"
            }
        };
        wd.write(
            "drive.ron",
            format!("(format_version: 1, kind: \"run_config\", safety: (state_timeout_s: 0.5), drives: {{\"knee\": {entry}}})\n"),
        );
        let pair = PtyPair::new();
        let args = [
            kind.as_ref(),
            pair.b.as_os_str(),
            "--idle".as_ref(),
            "5".as_ref(),
        ];
        let (mut peer, mut out, mut perr) = start_python("drive_peer.py", &args, "drive");
        let run = wall_run(
            &wd,
            &pair,
            &[
                "--rate",
                "250",
                "--duration",
                "2",
                "--config",
                "drive.ron",
                "-o",
                "p.mcap",
            ],
        );
        let status = wait_exit(&mut peer, "the python drive", Duration::from_secs(30));
        let text = out.all();
        assert!(
            status.success(),
            "python drive: {status}\n{text}\n{}",
            perr.all()
        );
        let r: serde_json::Value =
            serde_json::from_str(text.lines().last().unwrap()).expect("the peer's JSON report");
        let err = run.stderr();
        assert!(matches!(run.code(), Some(0 | 1)), "{kind}: {err}");
        assert!(err.contains("drive(s) started"), "{kind}: {err}");
        let ticks = count(&err, "knee:", "ticks");
        assert!(ticks > 50, "{kind}: {err}");
        match kind {
            "ak" => {
                // Entered motor mode once; a command per tick; torque only (kp = 0) with the
                // safe state's damping at most; exit motor mode at the end.
                assert_eq!(r["enter"], 1, "{r}");
                let late_ticks = longest_overrun_us(&err) / 4000;
                assert!(
                    r["commands"].as_u64().unwrap() + 5 + late_ticks >= ticks,
                    "{r}\n{err}"
                );
                assert_eq!(r["max_kp"], 0.0, "{r}");
                assert!(r["max_kd"].as_f64().unwrap() <= 2.0 + 1e-3, "{r}");
                assert!(r["exit"].as_u64().unwrap() >= 1, "{r}");
                let torques = r["torques"].as_array().unwrap();
                assert!(
                    torques.iter().any(|t| t.as_f64().unwrap().abs() > 0.1),
                    "{r}"
                );
                assert!(count(&err, "link: drives", "replies") > 0, "{err}");
            }
            _ => {
                // canopen's SDO server took our start-up: CST, 4 ms, the host's heartbeat
                // (node 127, 1000 ms), quick stop on a silent host, the PDO maps.
                let w = &r["sdo_writes"];
                assert_eq!(w["0x6060:0"], "0a", "{r}");
                assert_eq!(w["0x60C2:1"], "04", "{r}");
                assert_eq!(w["0x1016:1"], "e8037f00", "{r}");
                assert_eq!(w["0x6007:0"], "0300", "{r}");
                assert_eq!(
                    r["rpdo_map"]["vars"],
                    serde_json::json!([[0x6040, 0, 16], [0x6071, 0, 16]]),
                    "{r}"
                );
                assert_eq!(
                    r["tpdo_maps"][0]["vars"],
                    serde_json::json!([[0x6041, 0, 16], [0x6064, 0, 32]]),
                    "{r}"
                );
                assert_eq!(r["nmt"], serde_json::json!(["8001", "0101"]), "{r}");
                let states: Vec<&str> = r["states"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|s| s.as_str().unwrap())
                    .collect();
                assert_eq!(
                    &states[..3],
                    ["READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"],
                    "{r}"
                );
                assert_eq!(states.last(), Some(&"SWITCH ON DISABLED"), "{r}");
                let late_ticks = longest_overrun_us(&err) / 4000;
                assert!(
                    r["syncs"].as_u64().unwrap() + 5 + late_ticks >= ticks,
                    "{r}\n{err}"
                );
                assert!(r["host_heartbeats"].as_u64().unwrap() >= 10, "{r}");
                assert!(count(&err, "link: drives", "replies") > 0, "{err}");
            }
        }
    }
}

/// The test walk's configuration on one bus per leg: the exoskeleton's shipped set-up (CCP,
/// coupling lag 25 ms) with the relaxed watchdog of the node tests above; with the drives,
/// no encoder plausibility check either, as in the drive test above.
const LEGS: &str = "(format_version: 1, kind: \"run_config\", controller: \"ccp\", motion: (coupling_lag_s: 0.025), \
    safety: (state_timeout_s: 0.5, encoder_window_s: 0.0), hip_safety: (state_timeout_s: 0.5, encoder_window_s: 0.0))\n";

/// The number before `label` in the segment of `run`'s link line about bus `name`.
fn on_bus(err: &str, name: &str, label: &str) -> u64 {
    let line = err
        .lines()
        .find(|l| l.starts_with("link: bus "))
        .unwrap_or_else(|| panic!("no link line of a split bus in:\n{err}"));
    let seg = line
        .trim_start_matches("link: ")
        .split(" | ")
        .find(|s| s.starts_with(&format!("bus {name}:")))
        .unwrap_or_else(|| panic!("no bus {name} in {line:?}"));
    count(seg, "bus", label)
}

/// `ccp calibrate` on one bus per leg: each leg's AK drives are calibrated on their own bus in
/// turn (against one `sim-nodes` serving both pty pairs while the pilot walks), into one file
/// with all four joints, the right leg's drives named by the platform's joints.
#[test]
fn calibrate_on_one_bus_per_leg_measures_every_joint_into_one_file() {
    let _t = timing();
    let wd = Workdir::new();
    let (left, right) = (PtyPair::new(), PtyPair::new());
    let common = ["--plant", "hualex", "--drive", "ak-mit", "--rate", "500"];
    let mut extra = common.to_vec();
    extra.extend(["--pilot-sensors", "node", "--protocol", "walk:free*4"]);
    let (nodes_bus, bus) = PtyPair::legs(&left, &right);
    let (mut nodes, mut nodes_err) = start_sim_nodes_on(&wd, &nodes_bus, &extra);
    let mut args = vec!["calibrate", "--bus", &bus];
    args.extend(common.iter().filter(|a| **a != "--rate" && **a != "500"));
    args.extend(["--hold", "0.4", "--flex", "0.8", "-o", "cal.ron"]);
    let r = wd.run(&args);
    let status = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
    let err = r.stderr();
    assert_eq!(
        r.code(),
        Some(0),
        "{err}\n--- sim-nodes\n{}",
        nodes_err.all()
    );
    assert!(status.success(), "{}", nodes_err.all());
    for b in ["left", "right"] {
        assert!(err.contains(&format!("calibrate: bus `{b}`")), "{err}");
    }
    let c = ccp::drive::calibrate::Calibration::parse(&wd.read("cal.ron"), "cal.ron").unwrap();
    let names: Vec<&str> = c.joints.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        ["left_hip", "left_knee", "right_hip", "right_knee"],
        "{err}"
    );
    for (name, j) in &c.joints {
        assert_eq!(
            (j.drive.as_str(), j.method.as_str()),
            ("ak-mit", "set-zero"),
            "{name}"
        );
        assert!(j.travel_rad > 10f64.to_radians(), "{name}: {j:?}\n{err}");
    }
}

/// The exoskeleton on one bus per leg, across processes: `run --bus left=…,right=…` against
/// one `sim-nodes --bus left=…,right=…` (one simulated machine behind two pty pairs). With our
/// node protocol at 1 kHz (98 % of one bus, about 49 % per leg) and with four AK drives (at
/// 1 kHz 108 % of one bus even without strap sensors, refused; with our strap nodes and shoes
/// at 500 Hz 40.5 % per leg): both buses' drives
/// start and answer, the frames are counted per bus, every tick is in the session, and a run
/// that ends normally has the 3 s and both legs' heel strikes. The safe state is not asserted
/// absent: over a pty on this loaded 2-core VM, the exoskeleton (4 joints, each leg's host
/// low level behind the wire) reaches it after a stall of tens of milliseconds within 0.2–2 s
/// in some runs, on one bus at 500 Hz as on two at 1 kHz (docs/field.md).
#[test]
fn run_drives_the_exoskeleton_on_one_bus_per_leg_across_processes() {
    let _t = timing();
    for drive in ["ccp", "ak-mit"] {
        let wd = Workdir::new();
        wd.write("legs.ron", LEGS);
        let (left, right) = (PtyPair::new(), PtyPair::new());
        let (nodes_bus, run_bus) = PtyPair::legs(&left, &right);
        let mut common = vec!["--plant", "hualex", "--drive", drive];
        if drive == "ak-mit" {
            // One bus for the four drives at 1 kHz is refused before anything is opened, even
            // without strap sensors.
            let one = PtyPair::spec(&left.a);
            let mut args = vec!["run", "--bus", &one, "--clock", "wall", "--duration", "3"];
            args.extend(&common);
            args.extend(["--pilot-sensors", "joint+angles", "-o", "one.mcap"]);
            wd.run(&args).fails_with(
                "4 ak-mit drives with their pilot sensors would load the 1 Mbit/s bus to 108.0 %",
            );
            assert!(!wd.path("one.mcap").exists());
            // Per leg: the drives with our strap nodes and shoes at 500 Hz (40.5 % per bus;
            // 81 % at 1 kHz, refused). Without strap sensors (`joint+angles`) the CCP has no
            // interaction to couple to and the exoskeleton leaves its limits even in one
            // process (docs/field.md, §8).
            common.extend(["--pilot-sensors", "node", "--rate", "500"]);
        }
        let mut extra = common.clone();
        extra.extend(["--protocol", "walk:free*4"]);
        let (mut nodes, mut nodes_err) = start_sim_nodes_on(&wd, &nodes_bus, &extra);
        let mut args = vec![
            "run",
            "--bus",
            &run_bus,
            "--clock",
            "wall",
            "--duration",
            "3",
        ];
        args.extend(&common);
        args.extend(["--config", "legs.ron", "--log-can", "-o", "s.mcap"]);
        let run = wd.run(&args);
        let status = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
        let nodes_text = nodes_err.all();
        let err = run.stderr();
        assert!(
            status.success(),
            "{drive}: sim-nodes failed: {status}\n{nodes_text}"
        );
        let ticks = count(&err, "left_hip:", "ticks");
        let late_ticks = longest_overrun_us(&err) / 1000;
        // 0: a normal end, every tick of the 3 s; 1: the safe state, held, then the end (see
        // above: a stall of tens of milliseconds on this VM lets a joint run away). Either way
        // the session has every tick the loop ran, and the buses carried both legs throughout.
        assert!(
            matches!(run.code(), Some(0 | 1)),
            "{drive}: run failed\n{err}\n--- sim-nodes\n{nodes_text}"
        );
        if run.code() == Some(0) {
            // 3 s at 1 kHz (our nodes) or at 500 Hz (the AK drives).
            let want = if drive == "ak-mit" { 1501 } else { 3001 };
            assert_eq!(ticks, want, "{drive}: {err}");
            for j in ["left_knee", "right_knee"] {
                assert!(
                    count(&err, &format!("{j}:"), "cycles") >= 2,
                    "{drive}: {err}"
                );
            }
        } else {
            assert!(ticks > 100, "{drive}: {err}");
        }
        for bus in ["left", "right"] {
            if drive == "ak-mit" {
                assert!(
                    err.contains(&format!("2 ak-mit drive(s) started on bus `{bus}`")),
                    "{err}"
                );
                // Two replies per tick (one per drive) on both buses, less those on the wire at
                // the end and the ticks a host stall made run late; a stall of hundreds of
                // milliseconds (seen here: 651 ms) also overflows the node side's transmit
                // buffer. At least one per tick, on each bus.
                let replies = on_bus(&err, bus, "replies");
                assert!(
                    replies + 10 + 2 * late_ticks >= ticks,
                    "{bus}: {replies} replies in {ticks} ticks\n{err}"
                );
                for label in ["bad", "unclaimed frames"] {
                    assert_eq!(on_bus(&err, bus, label), 0, "{bus} {label}: {err}");
                }
            } else {
                // Two states per tick (one per joint node) and the shoe's and nodes' frames; at
                // least one per tick on each bus (as the replies above).
                let frames = on_bus(&err, bus, "frames in");
                assert!(
                    frames + 10 + 2 * late_ticks >= ticks,
                    "{bus}: {frames} frames in {ticks} ticks\n{err}"
                );
            }
            assert_eq!(on_bus(&err, bus, "tx errors"), 0, "{bus}: {err}");
        }
        assert_eq!(
            count(&nodes_text, "sim-nodes:", "unexpected frames"),
            0,
            "{nodes_text}"
        );
        let per_bus = |b: &str| match drive {
            "ak-mit" => format!("{} replies", on_bus(&err, b, "replies")),
            _ => format!("{} frames in", on_bus(&err, b, "frames in")),
        };
        eprintln!(
            "{drive} on two buses: {ticks} ticks, exit {:?}; bus left {}, bus right {}; {}",
            run.code(),
            per_bus("left"),
            per_bus("right"),
            err.lines().find(|l| l.starts_with("timing:")).unwrap_or("")
        );
        let info = wd.run(&["inspect", "s.mcap"]).ok().stdout();
        for j in ["left_hip", "left_knee", "right_hip", "right_knee"] {
            let topic = format!("/joint/{j}/state");
            assert_eq!(
                count(&info, &format!("  {topic}"), "messages"),
                ticks,
                "{drive}: {info}"
            );
        }
        // (No `validate_session.py` here: its range checks assume a walk, and a run that a
        // stall threw off its walk can hold a DMP reference beyond ±π before any check trips.)
        assert!(
            info.contains("buses: left: left_hip, left_knee on slcan:"),
            "{info}"
        );
        assert!(
            info.contains("; right: right_hip, right_knee on slcan:"),
            "{info}"
        );
        can_frames_per_bus(&wd, drive);
    }
}

/// `--log-can` on one bus per leg: each bus's frames on `/can/<group>/frames` (no
/// `/can/frames`), as the Python `mcap` reader decodes them: our nodes' commands (0x100 + j)
/// and states (0x180 + j) of the leg's joints only; each leg's AK drives' commands (`--drive`
/// numbers them by joint: ids 1, 2 on the left bus, 3, 4 on the right) and replies (0x000),
/// and its strap nodes' states. `inspect --candump` names each frame's bus.
fn can_frames_per_bus(wd: &Workdir, drive: &str) {
    let out = run_python("can_channels.py", &[wd.path("s.mcap").as_os_str()]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let topics: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(topics, ["/can/left/frames", "/can/right/frames"], "{out}");
    for (k, bus) in ["left", "right"].iter().enumerate() {
        let c = &v[format!("/can/{bus}/frames")];
        assert_eq!(c["metadata"]["bus"], *bus, "{c}");
        assert_eq!(c["metadata"]["bus_index"], k.to_string(), "{c}");
        let n = |key: &str| c["frames"][key].as_u64().unwrap_or(0);
        let (mine, theirs) = match k {
            0 => ([0, 1], [2, 3]),
            _ => ([2, 3], [0, 1]),
        };
        match drive {
            "ak-mit" => {
                for j in mine {
                    assert!(n(&format!("tx:{:03x}", j + 1)) > 100, "{bus} {j}: {c}");
                    assert!(n(&format!("rx:{:03x}", 0x180 + j)) > 100, "{bus} {j}: {c}");
                }
                for j in theirs {
                    assert_eq!(n(&format!("tx:{:03x}", j + 1)), 0, "{bus} {j}: {c}");
                }
                assert!(n("rx:000") > 200, "{bus}: {c}");
            }
            _ => {
                for j in mine {
                    assert!(n(&format!("tx:{:03x}", 0x100 + j)) > 100, "{bus} {j}: {c}");
                    assert!(n(&format!("rx:{:03x}", 0x180 + j)) > 100, "{bus} {j}: {c}");
                }
                for j in theirs {
                    assert_eq!(n(&format!("tx:{:03x}", 0x100 + j)), 0, "{bus} {j}: {c}");
                    assert_eq!(n(&format!("rx:{:03x}", 0x180 + j)), 0, "{bus} {j}: {c}");
                }
            }
        }
    }
    let log = wd.run(&["inspect", "--candump", "s.mcap"]).ok().stdout();
    for bus in ["left", "right"] {
        assert!(log.contains(&format!(") {bus} ")), "{bus}");
    }
    assert!(!log.contains(") can0 "), "every line names its bus");
}

/// The rows of `ccp export`'s table of `session` (every joint side by side), as text: the
/// header, then one row per tick.
fn exported(wd: &Workdir, session: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let csv = format!("{session}.csv");
    wd.run(&["export", session, "-o", &csv]).ok();
    let text = wd.read(&csv);
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect());
    let header: Vec<String> = lines.next().expect("a header");
    (header, lines.collect())
}

/// CiA 402 on one bus per leg, across processes: `run --bus left=…,right=… --drive cia402`
/// against one `sim-nodes` serving both pty pairs (at 500 Hz: at 1 kHz the load check refuses
/// it). Each leg's two drives are configured by SDO, enabled and driven by PDO on their own
/// bus; the session is the one `run` makes in one process over the same simulated drives
/// (`--bus sim:hualex`), tick for tick and bit for bit, until the first reply that missed its
/// tick (a stall of either process): the simulated machine steps with both legs' torques of a
/// tick (`Bus::stage`), holds its time while the drives start (the pilot does not walk before
/// the controller's first tick), and ticks half a period from the controller's ticks
/// (`Bridge::following`), and answers each SYNC when it arrives (`Bridge::answering`: a `run`
/// tick late in its period keeps its replies). Both processes run with `--rt`, and the socat
/// relays at SCHED_FIFO too; all granted it, the walk must end normally (exit 0: in one
/// process its joints stay 20° or more inside their limits, docs/field.md). Refused it, a
/// stall of any of them on a loaded
/// machine can still cost replies for periods, so exit 1 is then accepted after the start,
/// and the wire is checked either way.
#[test]
fn run_drives_cia402_on_one_bus_per_leg_across_processes_as_in_one_process() {
    let _t = timing();
    let wd = Workdir::new();
    wd.write("legs.ron", LEGS);
    let (left, right) = (PtyPair::new(), PtyPair::new());
    // The relays too (see `realtime` below).
    let relays = left.realtime() & right.realtime();
    let (nodes_bus, run_bus) = PtyPair::legs(&left, &right);
    let common = [
        "--plant",
        "hualex",
        "--drive",
        "cia402",
        "--pilot-sensors",
        "dbc",
    ];
    // At 1 kHz one leg's two drives with their strap sensors and shoe load a bus beyond the
    // target: refused before anything is opened.
    // `run`'s arguments on the wall clock for 3 s, the drives' options after them.
    let mut base = vec![
        "run",
        "--bus",
        &run_bus,
        "--clock",
        "wall",
        "--duration",
        "3",
    ];
    base.extend(common);
    let mut args = base.clone();
    args.extend(["-o", "k.mcap"]);
    wd.run(&args)
        .fails_with("with 2 cia402 drive(s) and their pilot sensors would be loaded to 97.3 %");
    assert!(!wd.path("k.mcap").exists());
    // Both processes ask for SCHED_FIFO (`--rt`), and the test for the socat relays: on a
    // machine whose other load delays any of them by periods, replies miss their ticks and a
    // knee driven on stale states leaves its limits.
    let mut extra = common.to_vec();
    extra.extend(["--rate", "500", "--protocol", "walk:free*4", "--rt"]);
    let (mut nodes, mut nodes_err) = start_sim_nodes_on(&wd, &nodes_bus, &extra);
    let mut args = base;
    args.extend([
        "--rate", "500", "--config", "legs.ron", "--rt", "-o", "s.mcap",
    ]);
    let run = wd.run(&args);
    let status = wait_exit(&mut nodes, "sim-nodes", Duration::from_secs(20));
    let nodes_text = nodes_err.all();
    let err = run.stderr();
    assert!(status.success(), "sim-nodes failed: {status}\n{nodes_text}");
    assert!(
        matches!(run.code(), Some(0 | 1)),
        "run failed\n{err}\n--- sim-nodes\n{nodes_text}"
    );
    let ticks = count(&err, "left_hip:", "ticks");
    let late_ticks = longest_overrun_us(&err) / 1000;
    for bus in ["left", "right"] {
        assert!(
            err.contains(&format!("2 cia402 drive(s) started on bus `{bus}`")),
            "{err}"
        );
        // A TPDO1 per drive and tick (two per tick), less those a stall made late.
        let replies = on_bus(&err, bus, "replies");
        assert!(
            replies + 10 + 2 * late_ticks >= 2 * ticks,
            "{bus}: {replies} replies in {ticks} ticks\n{err}"
        );
        for label in ["bad", "unclaimed frames", "tx errors"] {
            assert_eq!(on_bus(&err, bus, label), 0, "{bus} {label}: {err}");
        }
    }
    assert_eq!(
        count(&nodes_text, "sim-nodes:", "unexpected frames"),
        0,
        "{nodes_text}"
    );
    // Both buses' start-up (the SDO sequences, one SDO a tick, and the state machines).
    let held = count(&nodes_text, "sim-nodes:", "held for the drives' start-up");
    assert!(held > 20, "{held} ticks held\n{nodes_text}");
    // The same walk in one process.
    let mut args = vec!["run", "--bus", "sim:hualex", "--protocol", "walk:free*4"];
    args.extend(
        common
            .iter()
            .filter(|a| **a != "--plant" && **a != "hualex"),
    );
    args.extend(["--rate", "500", "--config", "legs.ron", "-o", "one.mcap"]);
    wd.run(&args).ok();
    let (head, two) = exported(&wd, "s.mcap");
    let (head1, one) = exported(&wd, "one.mcap");
    // Each joint's measured state and commanded torque (the one-process table also has the
    // truth, the field run's the wall clock).
    let names: Vec<&String> = head
        .iter()
        .filter(|h| {
            [
                "theta_e_rad",
                "dtheta_e_rad_s",
                "theta_h_meas_rad",
                "torque_cmd_nm",
            ]
            .iter()
            .any(|c| h.ends_with(c))
        })
        .collect();
    assert_eq!(names.len(), 16, "{head:?}");
    let at = |h: &[String]| -> Vec<usize> {
        names
            .iter()
            .map(|n| {
                h.iter()
                    .position(|x| x == *n)
                    .expect("the column in both tables")
            })
            .collect()
    };
    let (cols, cols1) = (at(&head), at(&head1));
    let pick = |r: &[String], c: &[usize]| c.iter().map(|&i| r[i].clone()).collect::<Vec<_>>();
    let same = two
        .iter()
        .zip(&one)
        .take_while(|(a, b)| pick(a, &cols) == pick(b, &cols1))
        .count();
    // With realtime scheduling granted to both, the walk ends normally (in one process its
    // joints stay 20° or more inside their limits). Without it (no CAP_SYS_NICE or rtprio
    // limit) a loaded machine may still stall a process for periods: then a safe state after
    // the start is accepted, and the wire is checked as above.
    let realtime = relays
        && !err.contains("--rt: SCHED_FIFO refused")
        && !nodes_text.contains("--rt: SCHED_FIFO refused");
    if realtime || run.code() == Some(0) {
        assert_eq!(
            run.code(),
            Some(0),
            "run failed\n{err}\n--- sim-nodes\n{nodes_text}"
        );
        assert_eq!(ticks, 1501, "{err}");
        for j in ["left_knee", "right_knee"] {
            assert!(count(&err, &format!("{j}:"), "cycles") >= 2, "{err}");
        }
    } else {
        assert!(ticks > 100, "{err}");
    }
    // The pilot (the strap inclinometers' readings: the pilot's walk and the seeded sensor
    // noise, whatever the exoskeleton does) is the one-process run's at the same tick, give or
    // take one, wherever the controller read a fresh reply (a stall leaves it the tick
    // before's; exact equality: two different ticks' noisy readings never match, so even a
    // tenth of the ticks fixes the alignment): the machine held its time while the drives
    // started. (Without the hold the
    // pilot had walked the start-up's 0.25 s, and the 26-38 ms without frames after it,
    // before the controller's first tick.)
    let pilot_cols = |h: &[String]| -> Vec<usize> {
        h.iter()
            .enumerate()
            .filter(|(_, x)| x.ends_with("_theta_h_meas_rad"))
            .map(|(i, _)| i)
            .collect()
    };
    let (p2, p1) = (pilot_cols(&head), pilot_cols(&head1));
    let matching = |shift: isize| {
        let (a, b) = (shift.min(0).unsigned_abs(), shift.max(0).unsigned_abs());
        two.iter()
            .skip(a)
            .zip(one.iter().skip(b))
            .filter(|(x, y)| pick(x, &p2) == pick(y, &p1))
            .count()
    };
    let (shift, matched) = (-4..=16)
        .map(|s| (s, matching(s)))
        .max_by_key(|m| m.1)
        .unwrap();
    // Give or take a few ticks more when the machine stalled while the drives started (seen:
    // 5 ticks, 10 ms, with another test suite building on both cores); without the hold the
    // shift is over 130 ticks, outside the search.
    assert!(
        shift.abs() <= 8 && 10 * matched > two.len(),
        "the pilot at the controller's ticks is the one-process run's {shift} ticks on, in {matched} of {} ticks\n{err}",
        two.len()
    );
    eprintln!(
        "cia402 on two buses (realtime scheduling: {realtime}): {ticks} ticks, exit {:?}; replies: left {}, right {}; {held} ticks held for start-up; the same as in one process for the first {same} of {} ticks, the pilot {shift} ticks apart in {matched}; {}",
        run.code(),
        on_bus(&err, "left", "replies"),
        on_bus(&err, "right", "replies"),
        two.len(),
        err.lines().find(|l| l.starts_with("timing:")).unwrap_or("")
    );
}
