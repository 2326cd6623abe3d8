//! The MCAP session format end to end: a synthetic session written through the real writer
//! (file and stream), read back by our reader (values exact) and by the Python `mcap` package
//! with every message validated against its JSON Schema; determinism; counted drops; the
//! allocation-free push; the reader's typed errors.

mod common;

use ccp::session::{
    self, schema, Attachment, CanDir, CanFrame, Decoded, Foot, GaitEvent, GaitEventKind, Header,
    JointState, JsonChannel, Output, PilotTruth, ReadError, Record, RecordKind, SessionError,
    SessionWriter, Stats, Summary, Trajectories, WallClock, WriterOptions,
};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::time::Duration;

// ---------------------------------------------------------------- counting allocator

#[global_allocator]
static GLOBAL: common::counting::Counting = common::counting::Counting;
use common::counting::allocations;
use common::SharedBuf;

// ---------------------------------------------------------------- synthetic session

const JOINTS: [&str; 4] = ["hip_left", "knee_left", "hip_right", "knee_right"];
const TICK_NS: u64 = 1_000_000;
const TICKS: u64 = 2500;
const CYCLE_TICKS: u64 = 1100;
const LOG_TOPIC: &str = schema::LOG_TOPIC;

fn header() -> Header {
    let mut h = Header::new(&JOINTS, "(period_s: 1.1, seed: 42)");
    h.metadata.insert("seed".into(), "42".into());
    h.pilot_truth = true;
    h.can_frames = true;
    h.json_channels
        .push(JsonChannel::new(LOG_TOPIC, &schema::LOG));
    h.attachments = vec![
        Attachment {
            name: "model.ron".into(),
            media_type: session::RON_MEDIA_TYPE.into(),
            data: b"(joints: [])".to_vec(),
        },
        Attachment {
            name: "params.ron".into(),
            media_type: session::RON_MEDIA_TYPE.into(),
            data: vec![b'x'; 3000],
        },
    ];
    h
}

fn joint_state(tick: u64, joint: u8) -> JointState {
    let t = tick as f64 * 1e-3 + f64::from(joint);
    JointState {
        t_ns: tick * TICK_NS,
        seq: tick,
        joint,
        cycle: (tick / CYCLE_TICKS) as u32,
        phase: (-2.0 * (tick % CYCLE_TICKS) as f64 / CYCLE_TICKS as f64).exp(),
        theta_e_rad: t.sin(),
        dtheta_e_rad_s: t.cos(),
        theta_h_meas_rad: 1.01 * t.sin(),
        dtheta_h_meas_rad_s: 1.01 * t.cos(),
        y_rad: 0.99 * t.sin(),
        dy_rad_s: 0.99 * t.cos(),
        coupling: 1e-3 * t,
        torque_cmd_nm: 10.0 * (3.0 * t).sin(),
        torque_interaction_nm: joint.is_multiple_of(2).then_some(0.1 * t.cos()),
        cost: 1.0 / 3.0 + t,
    }
}

/// The records of one tick, in push order.
fn tick_records(tick: u64) -> Vec<Record> {
    let t_ns = tick * TICK_NS;
    let mut v: Vec<Record> = (0..4)
        .map(|j| Record::JointState(joint_state(tick, j)))
        .collect();
    let mut truth = PilotTruth::new(t_ns);
    for j in 0..4u8 {
        truth.push(j, tick as f64 * 1e-4, -f64::from(j));
    }
    v.push(Record::PilotTruth(truth));
    for (foot, offset) in [(Foot::Left, 0), (Foot::Right, CYCLE_TICKS / 2)] {
        let cycle = (tick / CYCLE_TICKS) as u32;
        if tick % CYCLE_TICKS == offset {
            v.push(Record::GaitEvent(GaitEvent {
                t_ns,
                foot,
                kind: GaitEventKind::HeelStrike,
                cycle,
            }));
        }
        if tick % CYCLE_TICKS == (offset + 660) % CYCLE_TICKS {
            v.push(Record::GaitEvent(GaitEvent {
                t_ns,
                foot,
                kind: GaitEventKind::ToeOff,
                cycle,
            }));
        }
    }
    if tick.is_multiple_of(5) {
        let b = (tick % 256) as u8;
        v.push(Record::CanFrame(CanFrame {
            t_ns,
            dir: CanDir::Tx,
            id: 0x101,
            extended: false,
            dlc: 8,
            data: [b; 8],
            bus: 0,
        }));
        v.push(Record::CanFrame(CanFrame {
            t_ns,
            dir: CanDir::Rx,
            id: 0x1abc_def0,
            extended: true,
            dlc: 3,
            data: [1, 2, b, 0, 0, 0, 0, 0],
            bus: 0,
        }));
    }
    v
}

fn log_line(t_ns: u64, cycle: u64) -> serde_json::Value {
    ccp::session::log_message(
        t_ns,
        0,
        ccp::session::LogLevel::Info,
        "test",
        &format!("cycle {cycle} starts"),
    )
}

/// The writer's options with JSON messages: the synthetic session is checked against its
/// JSON Schemas (`validate_session.py`), where the default encoding is protobuf.
fn json_options() -> WriterOptions {
    WriterOptions {
        encoding: session::Encoding::Json,
        ..WriterOptions::default()
    }
}

/// Writes the synthetic session (JSON messages); a log line at each cycle start, logged after
/// that tick.
fn write_session(output: Output) -> Stats {
    let (writer, mut sink) =
        SessionWriter::create(&header(), output, json_options()).expect("create");
    for tick in 0..TICKS {
        for r in tick_records(tick) {
            assert!(sink.push_or_wait(r), "tick {tick}: {r:?}");
        }
        if tick % CYCLE_TICKS == 0 {
            writer
                .log_json(
                    LOG_TOPIC,
                    tick * TICK_NS,
                    log_line(tick * TICK_NS, tick / CYCLE_TICKS),
                )
                .unwrap();
        }
    }
    writer
        .finish_with(BTreeMap::from([(
            "stopped_by".to_string(),
            "end_of_test".to_string(),
        )]))
        .expect("finish")
}

/// Writes the synthetic session through the path standard output takes.
fn streamed_session() -> (Vec<u8>, Stats) {
    let buf = SharedBuf::default();
    let stats = write_session(Output::Stream(Box::new(buf.clone())));
    (buf.bytes(), stats)
}

fn file_session(dir: &Path) -> (std::path::PathBuf, Stats) {
    let path = dir.join("run.mcap");
    let stats = write_session(Output::File(path.clone()));
    (path, stats)
}

fn expected_counts() -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for tick in 0..TICKS {
        for r in tick_records(tick) {
            let topic = match r {
                Record::JointState(s) => schema::joint_topic(JOINTS[usize::from(s.joint)]),
                Record::GaitEvent(_) => schema::GAIT_EVENT_TOPIC.to_string(),
                Record::PilotTruth(_) => schema::PILOT_TRUTH_TOPIC.to_string(),
                Record::CanFrame(_) => schema::CAN_FRAME_TOPIC.to_string(),
            };
            *m.entry(topic).or_insert(0) += 1;
        }
    }
    m.insert(LOG_TOPIC.to_string(), TICKS.div_ceil(CYCLE_TICKS));
    m
}

// ---------------------------------------------------------------- round trip

#[test]
fn a_file_session_reads_back_with_exact_counts_and_values() {
    let dir = tempfile::tempdir().unwrap();
    let (path, stats) = file_session(dir.path());
    assert_eq!(stats.written, expected_counts());
    assert_eq!(stats.dropped.total() + stats.rejected.total(), 0);
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(stats.bytes, bytes.len() as u64);

    let summary = Summary::from_path(&path).unwrap();
    assert_eq!(summary.joints, JOINTS);
    assert_eq!(summary.format_version, 1);
    assert_eq!(summary.toolkit_version, ccp::FULL_VERSION);
    let counts: BTreeMap<String, u64> = summary
        .channels
        .iter()
        .map(|c| (c.topic.clone(), c.messages))
        .collect();
    assert_eq!(counts, expected_counts());
    assert_eq!(
        summary.channel("/joint/knee_right/state").unwrap().schema,
        "ccp.JointState"
    );
    assert_eq!(summary.time_range_ns, Some((0, (TICKS - 1) * TICK_NS)));
    assert_eq!(summary.metadata["ccp"]["seed"], "42");
    assert_eq!(
        summary.metadata["ccp"]["config_ron"],
        "(period_s: 1.1, seed: 42)"
    );
    assert_eq!(summary.metadata["ccp_end"]["stopped_by"], "end_of_test");
    assert_eq!(summary.metadata["ccp_end"]["records_dropped"], "0");
    let attachments: Vec<(&str, u64)> = summary
        .attachments
        .iter()
        .map(|a| (a.name.as_str(), a.bytes))
        .collect();
    assert_eq!(attachments, [("model.ron", 12), ("params.ron", 3000)]);
    assert_eq!(
        session::attachment(&bytes, "model.ron").unwrap().unwrap(),
        b"(joints: [])"
    );
    assert_eq!(session::attachment(&bytes, "nope").unwrap(), None);
    // One chunk per second of log time at least, plus the one holding the channel records.
    let least = (TICKS * TICK_NS).div_ceil(1_000_000_000) + 1;
    assert!(summary.chunks >= least, "{} chunks", summary.chunks);
}

#[test]
fn joint_states_and_gait_events_come_back_exactly() {
    let (bytes, _) = streamed_session();
    let t = Trajectories::from_bytes(&bytes).unwrap();
    assert_eq!(t.joints, JOINTS);
    for (j, states) in t.states.iter().enumerate() {
        let expected: Vec<JointState> = (0..TICKS).map(|tick| joint_state(tick, j as u8)).collect();
        assert!(
            *states == expected,
            "joint {j}: values differ (exact comparison)"
        );
    }
    assert_eq!(t.joint("knee_right").unwrap().len(), TICKS as usize);
    let events: Vec<GaitEvent> = (0..TICKS)
        .flat_map(tick_records)
        .filter_map(|r| match r {
            Record::GaitEvent(e) => Some(e),
            _ => None,
        })
        .collect();
    assert_eq!(t.gait_events, events);
}

#[test]
fn every_record_and_log_line_comes_back_in_order() {
    let (bytes, _) = streamed_session();
    let mut realtime = Vec::new();
    let mut order = Vec::new();
    for item in session::records(&bytes) {
        match item.unwrap() {
            Decoded::Record(r) => {
                order.push((r.t_ns(), false));
                realtime.push(r);
            }
            Decoded::Json { topic, t_ns, value } => {
                assert_eq!(topic, LOG_TOPIC);
                assert_eq!(value, log_line(t_ns, t_ns / (CYCLE_TICKS * TICK_NS)));
                order.push((t_ns, true));
            }
        }
    }
    let expected: Vec<Record> = (0..TICKS).flat_map(tick_records).collect();
    assert!(realtime == expected, "realtime records differ");
    // A log line of time T follows every record up to T and precedes the later ones.
    for (i, &(t, json)) in order.iter().enumerate().filter(|(_, (_, json))| *json) {
        assert!(
            order[..i].iter().all(|&(u, _)| u <= t),
            "log line at {t} too early"
        );
        assert!(
            order[i + 1..].iter().all(|&(u, j)| u > t || j),
            "log line at {t} too late"
        );
        assert!(json);
    }
}

#[test]
fn identical_records_give_identical_bytes() {
    let (a, _) = streamed_session();
    let (b, _) = streamed_session();
    assert!(
        a == b,
        "two streamed sessions differ ({} and {} bytes)",
        a.len(),
        b.len()
    );
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = file_session(dir.path());
    let c = std::fs::read(path).unwrap();
    let (path, _) = file_session(dir.path());
    let d = std::fs::read(path).unwrap();
    assert!(c == d, "two file sessions differ");
    // The seeking and the streaming writer lay out the same records the same way.
    assert!(
        a == c,
        "file and stream differ ({} and {} bytes)",
        c.len(),
        a.len()
    );
}

// ---------------------------------------------------------------- the Python reference reader

fn python_validates(path: &Path, stats: &Stats) {
    let schemas = common::repo().join("schemas/session");
    let out = common::run_python(
        "validate_session.py",
        &[path.as_os_str(), schemas.as_os_str()],
    );
    let v: serde_json::Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    let counts: BTreeMap<String, u64> = serde_json::from_value(v["channels"].clone()).unwrap();
    assert_eq!(counts, stats.written);
    assert_eq!(counts, expected_counts());
    assert_eq!(
        v["metadata"]["ccp"]["joints"],
        r#"["hip_left","knee_left","hip_right","knee_right"]"#
    );
    assert_eq!(
        v["metadata"]["ccp_end"]["messages_written"],
        stats.messages().to_string()
    );
    assert_eq!(v["attachments"]["params.ron"]["bytes"], 3000);
    assert_eq!(v["attachments"]["model.ron"]["media_type"], "text/x-ron");
}

#[test]
fn python_mcap_validates_a_file_session() {
    let dir = tempfile::tempdir().unwrap();
    let (path, stats) = file_session(dir.path());
    python_validates(&path, &stats);
}

#[test]
fn python_mcap_validates_a_streamed_session() {
    let (bytes, stats) = streamed_session();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("streamed.mcap");
    std::fs::write(&path, bytes).unwrap();
    python_validates(&path, &stats);
}

// ---------------------------------------------------------------- drops, rejects, no allocation

/// A stream whose writes block while the gate is shut; it says when a write is waiting.
struct Gate {
    inner: SharedBuf,
    open: Arc<(Mutex<bool>, Condvar)>,
    waiting: mpsc::Sender<()>,
}

impl Write for Gate {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let (lock, cv) = &*self.open;
        let mut open = lock.lock().unwrap();
        if !*open {
            let _ = self.waiting.send(());
        }
        while !*open {
            open = cv.wait(open).unwrap();
        }
        self.inner.write(b)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn set_gate(open: &(Mutex<bool>, Condvar), value: bool) {
    *open.0.lock().unwrap() = value;
    open.1.notify_all();
}

/// Opens the gate when told to, and at the latest when dropped: a failed assertion while the
/// writer is stalled must fail the test, not leave it waiting at the gate for ever.
struct GateKey(Arc<(Mutex<bool>, Condvar)>);

impl GateKey {
    fn open(&self) {
        set_gate(&self.0, true);
    }
}

impl Drop for GateKey {
    fn drop(&mut self) {
        self.open();
    }
}

/// A session of `header` on a gated stream whose writer is stalled: two records, a second
/// apart, are pushed, so the writer closes the first chunk and blocks on the shut gate holding
/// both; the queues are then empty. Returns the writer, the sink, the written bytes and the
/// key of the gate (declare it after the writer, so that it is dropped first).
fn stalled_writer(
    header: &Header,
    options: WriterOptions,
) -> (SessionWriter, session::SessionSink, SharedBuf, GateKey) {
    let buf = SharedBuf::default();
    let open = Arc::new((Mutex::new(true), Condvar::new()));
    let (tx, waiting) = mpsc::channel();
    let gate = Gate {
        inner: buf.clone(),
        open: open.clone(),
        waiting: tx,
    };
    let (writer, mut sink) =
        SessionWriter::create(header, Output::Stream(Box::new(gate)), options).unwrap();
    set_gate(&open, false);
    assert!(sink.push(knee_state(0, 0)));
    assert!(sink.push(knee_state(1, 2_000_000_000)));
    waiting
        .recv_timeout(Duration::from_secs(30))
        .expect("the writer never reached the gate");
    (writer, sink, buf, GateKey(open))
}

/// Joint 0's state at tick `seq`, logged at `t_ns`.
fn knee_state(seq: u64, t_ns: u64) -> Record {
    Record::JointState(JointState {
        seq,
        t_ns,
        ..joint_state(seq, 0)
    })
}

#[test]
fn a_full_queue_drops_and_counts_records_never_silently() {
    let options = WriterOptions {
        queue_capacity: 4,
        ..WriterOptions::default()
    };
    // The queue is then empty with room for four.
    let (writer, mut sink, buf, open) = stalled_writer(&Header::new(&["knee"], "()"), options);
    let state = knee_state;
    let accepted: Vec<bool> = (2..12)
        .map(|seq| sink.push(state(seq, 2_000_000_000 + seq)))
        .collect();
    assert_eq!(
        accepted,
        [true, true, true, true, false, false, false, false, false, false]
    );
    assert_eq!(sink.dropped(), 6);
    open.open();
    let stats = writer.finish().unwrap();
    assert_eq!(stats.dropped.get(RecordKind::JointState), 6);
    assert_eq!(stats.written["/joint/knee/state"], 6);

    let bytes = buf.bytes();
    let summary = Summary::from_bytes(&bytes).unwrap();
    assert_eq!(summary.metadata["ccp_end"]["records_dropped"], "6");
    assert_eq!(summary.metadata["ccp_end"]["dropped_joint_state"], "6");
    let seqs: Vec<u64> = Trajectories::from_bytes(&bytes).unwrap().states[0]
        .iter()
        .map(|s| s.seq)
        .collect();
    assert_eq!(
        seqs,
        [0, 1, 2, 3, 4, 5],
        "the gap after seq 5 shows the drop"
    );
}

#[test]
fn invalid_records_are_rejected_and_counted() {
    let buf = SharedBuf::default();
    let (writer, mut sink) = SessionWriter::create(
        &Header::new(&["knee"], "()"),
        Output::Stream(Box::new(buf.clone())),
        WriterOptions::default(),
    )
    .unwrap();
    assert!(
        !sink.push(Record::JointState(joint_state(0, 1))),
        "joint 1 of a one-joint session"
    );
    assert!(
        !sink.push(Record::PilotTruth(PilotTruth::new(0))),
        "truth without the channel"
    );
    let frame = CanFrame {
        t_ns: 0,
        dir: CanDir::Rx,
        id: 1,
        extended: false,
        dlc: 1,
        data: [0; 8],
        bus: 0,
    };
    assert!(!sink.push(Record::CanFrame(frame)), "CAN without --log-can");
    assert!(sink.push(Record::JointState(joint_state(0, 0))));
    assert_eq!(sink.rejected(), 3);
    let stats = writer.finish().unwrap();
    assert_eq!(stats.rejected.total(), 3);
    assert_eq!(stats.rejected.get(RecordKind::CanFrame), 1);
    assert_eq!(stats.messages(), 1);
    assert_eq!(
        Summary::from_bytes(&buf.bytes()).unwrap().metadata["ccp_end"]["records_rejected"],
        "3"
    );
}

/// One bus per group of joints: each bus's frames on `/can/<bus>/frames` (no `/can/frames`),
/// read back with their bus, in both encodings; a frame of a bus the session does not have is
/// rejected.
#[test]
fn a_grouped_sessions_frames_go_to_their_buses_channels_and_come_back_with_their_bus() {
    for encoding in [session::Encoding::Json, session::Encoding::Protobuf] {
        let buf = SharedBuf::default();
        let mut header = Header::new(&["knee"], "()");
        header.can_frames = true;
        header.can_buses = vec!["left".into(), "right".into()];
        let options = WriterOptions {
            encoding,
            ..WriterOptions::default()
        };
        let (writer, mut sink) =
            SessionWriter::create(&header, Output::Stream(Box::new(buf.clone())), options).unwrap();
        let frame = |bus: u8, id: u32| CanFrame {
            t_ns: u64::from(id),
            dir: CanDir::Rx,
            id,
            extended: false,
            dlc: 1,
            data: [bus, 0, 0, 0, 0, 0, 0, 0],
            bus,
        };
        for f in [frame(0, 0x181), frame(1, 0x182), frame(0, 0x201)] {
            assert!(sink.push(Record::CanFrame(f)));
        }
        assert!(
            !sink.push(Record::CanFrame(frame(2, 0x183))),
            "no third bus"
        );
        writer.finish().unwrap();
        let bytes = buf.bytes();
        let summary = Summary::from_bytes(&bytes).unwrap();
        let topics: Vec<&str> = summary.channels.iter().map(|c| c.topic.as_str()).collect();
        assert!(!topics.contains(&schema::CAN_FRAME_TOPIC), "{topics:?}");
        for (bus, n) in [("left", 2), ("right", 1)] {
            let c = summary
                .channel(&schema::can_bus_topic(bus))
                .unwrap_or_else(|| panic!("no channel of bus {bus}: {topics:?}"));
            assert_eq!(c.messages, n, "{bus}");
        }
        let back: Vec<CanFrame> = session::records(&bytes)
            .only(&[RecordKind::CanFrame])
            .filter_map(|r| match r.unwrap() {
                Decoded::Record(Record::CanFrame(f)) => Some(f),
                _ => None,
            })
            .collect();
        assert_eq!(
            back,
            [frame(0, 0x181), frame(1, 0x182), frame(0, 0x201)],
            "{encoding:?}"
        );
    }
}

#[test]
fn pushing_allocates_nothing_even_when_dropping() {
    let options = WriterOptions {
        queue_capacity: 64,
        ..WriterOptions::default()
    };
    let (writer, mut sink) = SessionWriter::create(
        &header(),
        Output::Stream(Box::new(SharedBuf::default())),
        options,
    )
    .unwrap();
    let records: Vec<Record> = (0..200).flat_map(tick_records).collect();
    let invalid = Record::JointState(joint_state(0, 7));
    let before = allocations();
    let mut accepted = 0;
    for r in &records {
        accepted += usize::from(sink.push(*r));
    }
    sink.push(invalid);
    let after = allocations();
    assert_eq!(
        after - before,
        0,
        "allocations while pushing {} records",
        records.len()
    );
    let stats = writer.finish().unwrap();
    assert_eq!(stats.messages(), accepted as u64);
    assert_eq!(stats.dropped.total(), (records.len() - accepted) as u64);
    assert_eq!(stats.rejected.total(), 1);
}

// ---------------------------------------------------------------- flushing

/// A clock that moves 1.5 s each time it is read, and counts the reads.
struct FastClock(Arc<AtomicUsize>);

impl WallClock for FastClock {
    fn elapsed(&mut self) -> Duration {
        let n = self.0.fetch_add(1, Ordering::SeqCst) + 1;
        Duration::from_millis(1500 * n as u64)
    }
}

fn chunks_with(clock: Option<Arc<AtomicUsize>>, bursts: u64) -> u64 {
    let buf = SharedBuf::default();
    let options = WriterOptions {
        queue_capacity: 1024,
        wall_clock: clock
            .clone()
            .map(|c| Box::new(FastClock(c)) as Box<dyn WallClock>),
        ..WriterOptions::default()
    };
    let (writer, mut sink) = SessionWriter::create(
        &Header::new(&["knee"], "()"),
        Output::Stream(Box::new(buf.clone())),
        options,
    )
    .unwrap();
    for burst in 0..bursts {
        for i in 0..100 {
            let seq = burst * 100 + i;
            // All within 0.1 s of log time: only the wall clock can close chunks here.
            assert!(sink.push(Record::JointState(JointState {
                t_ns: seq * 100_000,
                ..joint_state(seq, 0)
            })));
        }
        if let Some(c) = &clock {
            // Wait until the writer has taken the burst and looked at its clock twice since,
            // so that each burst is flushed on its own.
            while sink.free_slots() < 1024 {
                std::thread::sleep(Duration::from_millis(1));
            }
            let seen = c.load(Ordering::SeqCst);
            while c.load(Ordering::SeqCst) < seen + 2 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    writer.finish().unwrap();
    Summary::from_bytes(&buf.bytes()).unwrap().chunks
}

#[test]
fn chunks_follow_log_time_without_a_wall_clock_and_wall_time_with_one() {
    // The channel records' chunk and one data chunk: 0.1 s of log time fits in one.
    assert_eq!(chunks_with(None, 5), 2);
    let chunks = chunks_with(Some(Arc::new(AtomicUsize::new(0))), 5);
    // One per burst at least, plus the one holding the channel records.
    let least = 5 + 1;
    assert!(
        chunks >= least,
        "{chunks} chunks with a wall flush per burst"
    );
}

// ---------------------------------------------------------------- cut short, failed, discarded

#[test]
fn a_dropped_writer_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    {
        let (_writer, mut sink) = SessionWriter::create(
            &header(),
            Output::File(path.clone()),
            WriterOptions::default(),
        )
        .unwrap();
        for r in (0..1500).flat_map(tick_records) {
            sink.push_or_wait(r);
        }
    }
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn an_abandoned_stream_reads_as_truncated_with_its_complete_chunks() {
    let buf = SharedBuf::default();
    {
        let (_writer, mut sink) = SessionWriter::create(
            &header(),
            Output::Stream(Box::new(buf.clone())),
            WriterOptions::default(),
        )
        .unwrap();
        for r in (0..2500).flat_map(tick_records) {
            sink.push_or_wait(r);
        }
        // Give the writer time to take the queue, so that whole chunks reach the stream.
        while sink.free_slots() < (1 << 14) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let bytes = buf.bytes();
    let err = Summary::from_bytes(&bytes).unwrap_err();
    assert!(matches!(err, ReadError::Truncated { .. }), "{err}");
    let (partial, truncation) = Summary::from_readable_bytes(&bytes).unwrap();
    assert!(truncation.is_some());
    assert!(partial.messages > 0, "no complete chunk was readable");
    assert!(!partial.metadata.contains_key("ccp_end"));
}

#[test]
fn a_session_stopped_early_by_finish_is_complete() {
    // What `run` does on Ctrl-C: stop pushing mid-cycle, then finish.
    let buf = SharedBuf::default();
    let (writer, mut sink) = SessionWriter::create(
        &header(),
        Output::Stream(Box::new(buf.clone())),
        WriterOptions::default(),
    )
    .unwrap();
    for r in (0..777).flat_map(tick_records) {
        sink.push(r);
    }
    let extra = BTreeMap::from([("stopped_by".to_string(), "interrupt".to_string())]);
    let stats = writer.finish_with(extra).unwrap();
    let summary = Summary::from_bytes(&buf.bytes()).unwrap();
    assert_eq!(summary.messages, stats.messages());
    assert_eq!(summary.metadata["ccp_end"]["stopped_by"], "interrupt");
    assert!(
        !sink.push(Record::JointState(joint_state(777, 0))),
        "a push after finish is refused"
    );
}

#[test]
fn truncating_a_session_anywhere_is_reported_with_what_is_readable() {
    let (bytes, _) = streamed_session();
    for cut in [
        0,
        5,
        8,
        100,
        bytes.len() / 3,
        bytes.len() / 2,
        bytes.len() - 30,
        bytes.len() - 1,
    ] {
        match Summary::from_bytes(&bytes[..cut]) {
            Err(ReadError::Truncated {
                readable_bytes,
                total_bytes,
                ..
            }) => {
                assert!(
                    readable_bytes <= cut as u64 && total_bytes == cut as u64,
                    "cut {cut}"
                );
            }
            other => panic!("cut at {cut}: {other:?}"),
        }
    }
    let err = Trajectories::from_bytes(&bytes[..bytes.len() / 2]).unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with("truncated session") && text.contains("readable"),
        "{text}"
    );
}

/// A reader that hands out at most 7 bytes a call, as a pipe may.
struct Trickle<'a>(&'a [u8]);

impl std::io::Read for Trickle<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = buf.len().min(self.0.len()).min(7);
        buf[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        Ok(n)
    }
}

/// Every item of a session as text (a read error is not `PartialEq`).
fn items(it: session::Records<'_>) -> Vec<String> {
    it.map(|item| format!("{item:?}")).collect()
}

#[test]
fn a_streamed_read_gives_what_reading_the_whole_file_gives_also_when_cut() {
    let (bytes, _) = streamed_session();
    let name = Path::new("s.mcap");
    let whole = items(session::records(&bytes));
    assert!(whole.len() > 10_000 && whole.iter().all(|i| i.starts_with("Ok(")));
    assert_eq!(
        items(session::records_from_reader(Trickle(&bytes), name)),
        whole
    );
    let step = bytes.len() / 11;
    for cut in (0..bytes.len())
        .step_by(step)
        .chain([5, 8, 9, bytes.len() - 1])
    {
        let part = &bytes[..cut];
        let streamed = items(session::records_from_reader(Trickle(part), name));
        assert_eq!(streamed, items(session::records(part)), "cut at {cut}");
        assert!(
            streamed.last().is_some_and(|e| e.starts_with("Err(")),
            "cut at {cut}"
        );
    }
    let mut it = session::records_from_reader(Trickle(&bytes), name);
    it.next();
    assert_eq!(it.joints(), JOINTS);
    assert!(it.metadata()["ccp"].contains_key("config_ron"));
}

#[test]
fn a_record_length_near_u64_max_is_a_truncation_not_an_overflow() {
    // What a killed run's half-written tail can hold: a record prefix with a wild length.
    let (bytes, _) = streamed_session();
    let cut = bytes[..bytes.len() / 2].to_vec();
    for len in [u64::MAX, u64::MAX - 8, 1 << 63] {
        let mut broken = cut.clone();
        broken.push(mcap::records::op::CHUNK);
        broken.extend_from_slice(&len.to_le_bytes());
        let whole = items(session::records(&broken));
        let streamed = items(session::records_from_reader(
            Trickle(&broken),
            Path::new("s"),
        ));
        assert_eq!(whole, streamed);
        assert!(
            whole.last().unwrap().contains("Truncated"),
            "{len}: {:?}",
            whole.last()
        );
    }
}

#[test]
fn unwritable_destinations_and_bad_headers_fail_at_creation() {
    let dir = tempfile::tempdir().unwrap();
    let err = SessionWriter::create(
        &header(),
        Output::File(dir.path().to_path_buf()),
        WriterOptions::default(),
    )
    .err()
    .unwrap();
    assert!(matches!(err, SessionError::Create { .. }), "{err}");
    let missing = dir.path().join("no/such/dir/run.mcap");
    let err = SessionWriter::create(&header(), Output::File(missing), WriterOptions::default())
        .err()
        .unwrap();
    assert!(err.to_string().contains("cannot write here"), "{err}");
    let err = SessionWriter::create(
        &Header::new(&["Knee"], "()"),
        Output::Stream(Box::new(SharedBuf::default())),
        WriterOptions::default(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("session header: joints"), "{err}");
}

#[test]
fn log_json_refuses_an_unregistered_channel() {
    let (writer, _sink) = SessionWriter::create(
        &header(),
        Output::Stream(Box::new(SharedBuf::default())),
        WriterOptions::default(),
    )
    .unwrap();
    let err = writer
        .log_json("/rt/timing", 0, serde_json::json!({}))
        .unwrap_err();
    assert!(err.to_string().contains("/session/log"), "{err}");
    let sink = writer.json_sink();
    sink.log(LOG_TOPIC, 0, log_line(0, 0)).unwrap();
    let stats = writer.finish().unwrap();
    assert_eq!(stats.written[LOG_TOPIC], 1);
    assert!(matches!(
        sink.log(LOG_TOPIC, 1, log_line(1, 0)),
        Err(SessionError::Stopped)
    ));
}

// ---------------------------------------------------------------- the reader's typed errors

/// An MCAP file made with the `mcap` crate directly: `metadata` (if any) and one message on
/// `topic` with schema `schema_name`.
fn foreign(
    metadata: Option<BTreeMap<String, String>>,
    topic: &str,
    schema_name: &str,
    message: &[u8],
) -> Vec<u8> {
    let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
    if let Some(m) = metadata {
        w.write_metadata(&mcap::records::Metadata {
            name: "ccp".into(),
            metadata: m,
        })
        .unwrap();
    }
    let schema = w.add_schema(schema_name, "jsonschema", b"{}").unwrap();
    let channel = w
        .add_channel(schema, topic, "json", &BTreeMap::new())
        .unwrap();
    let header = mcap::records::MessageHeader {
        channel_id: channel,
        sequence: 0,
        log_time: 1,
        publish_time: 1,
    };
    w.write_to_known_channel(&header, message).unwrap();
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn ccp_metadata(version: &str) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("format_version".to_string(), version.to_string()),
        ("toolkit_version".to_string(), "0.0.0".to_string()),
        ("joints".to_string(), r#"["knee"]"#.to_string()),
        ("config_ron".to_string(), "()".to_string()),
    ])
}

#[test]
fn the_reader_names_what_is_wrong() {
    let err = Summary::from_bytes(b"hello, world").unwrap_err();
    assert!(matches!(err, ReadError::NotMcap), "{err}");

    let err = Summary::from_bytes(&foreign(None, "/x", "ccp.Log", b"{}")).unwrap_err();
    assert!(matches!(err, ReadError::NotASession(_)), "{err}");

    let err =
        Summary::from_bytes(&foreign(Some(ccp_metadata("7")), "/x", "ccp.Log", b"{}")).unwrap_err();
    assert!(
        err.to_string()
            .contains("format_version 7 is not supported"),
        "{err}"
    );

    let unknown = foreign(Some(ccp_metadata("1")), "/imu", "acme.Imu", b"{}");
    assert_eq!(
        Summary::from_bytes(&unknown)
            .unwrap()
            .channel("/imu")
            .unwrap()
            .schema,
        "acme.Imu"
    );
    let err = session::records(&unknown).next().unwrap().unwrap_err();
    assert!(
        matches!(&err, ReadError::UnknownSchema { schema, .. } if schema == "acme.Imu"),
        "{err}"
    );
    assert!(
        Trajectories::from_bytes(&unknown).unwrap().states[0].is_empty(),
        "skipped by the collector"
    );

    let bad = foreign(
        Some(ccp_metadata("1")),
        "/joint/knee/state",
        "ccp.JointState",
        br#"{"t_ns": 1}"#,
    );
    let err = Trajectories::from_bytes(&bad).unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with("channel /joint/knee/state: message 0 (log time 1 ns): missing field"),
        "{text}"
    );

    let path = Path::new("/no/such/session.mcap");
    let err = Summary::from_path(path).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("/no/such/session.mcap: cannot read"),
        "{err}"
    );
}

// ---------------------------------------------------------------- schemas and their doc

#[test]
fn every_schema_file_is_catalogued_embedded_and_documented() {
    let dir = common::repo().join("schemas/session");
    let doc = std::fs::read_to_string(common::repo().join("schemas/session.md")).unwrap();
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let mut catalogued: Vec<String> = schema::CATALOGUE
        .iter()
        .map(|s| s.file.to_string())
        .collect();
    catalogued.sort();
    assert_eq!(
        files, catalogued,
        "schemas/session/ and schema::CATALOGUE differ"
    );
    for s in schema::CATALOGUE {
        let on_disk = std::fs::read_to_string(dir.join(s.file)).unwrap();
        assert_eq!(on_disk, s.text, "{} is not the embedded text", s.file);
        assert!(
            doc.contains(&format!("— `{}`", s.name)),
            "schemas/session.md has no section for {}",
            s.name
        );
    }
}

// ---------------------------------------------------------------- crashes and write errors

/// A stream that takes `limit` bytes, then fails as a full disk does (ENOSPC).
struct FullAfter {
    buf: SharedBuf,
    limit: usize,
}

impl Write for FullAfter {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        if self.buf.0.lock().unwrap().len() + b.len() > self.limit {
            return Err(std::io::Error::from_raw_os_error(28));
        }
        self.buf.write(b)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_write_error_keeps_what_was_flushed_and_counts_every_record_lost() {
    let (complete, _) = streamed_session();
    let buf = SharedBuf::default();
    let out = FullAfter {
        buf: buf.clone(),
        limit: complete.len() / 2,
    };
    let (writer, mut sink) = SessionWriter::create(
        &header(),
        Output::Stream(Box::new(out)),
        WriterOptions::default(),
    )
    .unwrap();
    let mut sent = 0u64;
    for tick in 0..TICKS {
        for r in tick_records(tick) {
            sink.push_or_wait(r);
            sent += 1;
        }
        if tick % CYCLE_TICKS == 0 {
            let t = tick * TICK_NS;
            let _ = writer.log_json(LOG_TOPIC, t, log_line(t, tick / CYCLE_TICKS));
            sent += 1;
        }
    }
    let err = writer.finish().unwrap_err();
    assert!(sink.writer_failed());
    let SessionError::Failed { loss, .. } = &err else {
        panic!("expected a failure with its loss: {err}");
    };
    let (readable, cut) = Summary::from_readable_bytes(&buf.bytes()).unwrap();
    assert!(cut.is_some(), "the stream was cut");
    assert!(readable.messages > 0);
    // The flushed chunks are readable; a chunk completed by the write that failed may be too.
    assert!(loss.kept_messages <= readable.messages, "{err}");
    assert!(loss.kept_until_t_ns <= readable.time_range_ns.map(|r| r.1));
    assert_eq!(loss.kept_messages + loss.lost, sent, "{err}");
    assert_eq!(loss.partial, None);
    assert!(err.to_string().contains("No space left on device"), "{err}");
}

#[test]
fn recover_rebuilds_a_cut_stream_into_a_complete_session_of_its_readable_part() {
    let (complete, stats) = streamed_session();
    // Cut anywhere after the first message chunk: inside a chunk, between records.
    for cut in [complete.len() / 3, complete.len() / 2, complete.len() - 100] {
        let bytes = &complete[..cut];
        let (readable, _) = Summary::from_readable_bytes(bytes).unwrap();
        let (rec, out) = session::recover(bytes, std::io::Cursor::new(Vec::new())).unwrap();
        assert!(rec.cut.is_some());
        assert_eq!(rec.input_bytes, cut as u64);
        assert!(rec.discarded_bytes() > 0 && rec.discarded_bytes() < cut as u64);
        let fixed = Summary::from_bytes(out.get_ref()).expect("a complete session");
        assert_eq!(fixed.messages, readable.messages);
        assert_eq!(rec.messages(), readable.messages);
        assert_eq!(fixed.channels, readable.channels);
        assert_eq!(fixed.attachments, readable.attachments);
        assert_eq!(fixed.metadata, readable.metadata);
        assert!(fixed.messages <= stats.messages());
        // The same records, in the same order, as far as the cut.
        let a: Vec<_> = session::records(out.get_ref())
            .map(Result::unwrap)
            .collect();
        let b: Vec<_> = session::records(bytes).map_while(Result::ok).collect();
        assert_eq!(a, b);
    }
    let (rec, out) = session::recover(&complete, std::io::Cursor::new(Vec::new())).unwrap();
    assert!(rec.cut.is_none());
    assert_eq!(rec.discarded_bytes(), 0);
    // The same records in the same chunks; not the same bytes: `run` compresses its chunks at
    // zstd level −3 in one call each, `recover` through the `mcap` crate at level 1.
    let out = out.into_inner();
    let a: Vec<_> = session::records(&out).map(Result::unwrap).collect();
    let b: Vec<_> = session::records(&complete).map(Result::unwrap).collect();
    assert!(!b.is_empty());
    assert!(a == b, "a complete session comes out with other records");
    let (x, y) = (
        Summary::from_bytes(&out).unwrap(),
        Summary::from_bytes(&complete).unwrap(),
    );
    assert_eq!(
        (
            x.messages,
            &x.channels,
            &x.attachments,
            &x.metadata,
            x.chunks
        ),
        (
            y.messages,
            &y.channels,
            &y.attachments,
            &y.metadata,
            y.chunks
        )
    );
    assert!(matches!(
        session::recover(b"not mcap", std::io::Cursor::new(Vec::new())),
        Err(session::RecoverError::Read(ReadError::NotMcap))
    ));
}

#[test]
fn loop_events_become_their_messages_and_a_full_event_queue_counts_its_drops() {
    use ccp::session::{Event, Reason};
    let mut h = Header::new(&["knee"], "()");
    for (topic, def) in [
        (schema::CCP_ROLLOUT_TOPIC, &schema::CCP_ROLLOUT),
        (schema::CCP_UPDATE_TOPIC, &schema::CCP_UPDATE),
        (schema::RT_TIMING_TOPIC, &schema::RT_TIMING),
        (schema::SAFETY_EVENT_TOPIC, &schema::SAFETY_EVENT),
    ] {
        h.json_channels.push(JsonChannel::new(topic, def));
    }
    let options = WriterOptions {
        event_capacity: 8,
        ..json_options()
    };
    let (writer, mut sink, buf, open) = stalled_writer(&h, options);
    let state = knee_state;
    let t = 2_000_000_000;
    let step = |i: u16| Event::RolloutStep {
        joint: 0,
        step: i,
        eps: [f64::from(i), 0.0, 1.0, 0.0],
        draw: [-f64::from(i), 0.0, 1.0, 0.0],
        cost: 10.0 * f64::from(i),
    };
    let end = Event::RolloutEnd {
        t_ns: t,
        joint: 0,
        noisy: true,
        index: 1,
        steps: 3,
        theta: [2.0, 0.0, 1.0, 0.0],
        total: 30.0,
        surprise: 4.0,
        weight: 0.5,
    };
    let reason = Reason::of(&format_args!("no valid state frame within {} ms", 20));
    let events = [
        step(0),
        step(1),
        step(2),
        end,
        Event::Update {
            t_ns: t,
            joint: 0,
            iteration: 3,
            algorithm: "pibb",
            before: [1.0; 4],
            after: [2.0; 4],
            guard: false,
        },
        Event::Timing {
            t_ns: t,
            ticks: 1000,
            wake_us: [1.0, 2.0, 3.0],
            compute_us: [4.0, 5.0, 6.0],
            control_us: [1.0, 2.0, 3.0],
            bus_us: [3.0, 3.0, 3.0],
            overruns: 0,
            longest_overrun_us: 0.0,
            link: [1000, 0, 1, 2, 0, 0, 0, 0],
        },
        Event::Safety {
            t_ns: t,
            kind: "watchdog",
            joint: Some(0),
            reason,
            safe_state: "damping",
        },
        // The queue holds 8: the second roll-out's first step fits, the rest is dropped.
        step(0),
        step(1),
        step(2),
        end,
    ];
    let mut accepted = [false; 11];
    let before = allocations();
    for (a, e) in accepted.iter_mut().zip(&events) {
        *a = sink.push_event(*e);
    }
    let allocated = allocations() - before;
    open.open();
    assert_eq!(allocated, 0, "allocations while pushing events");
    assert_eq!(
        accepted,
        [true, true, true, true, true, true, true, true, false, false, false]
    );
    assert_eq!(sink.events_dropped(), 3);
    assert!(sink.push(state(2, 3_000_000_000)));
    let stats = writer.finish().unwrap();
    assert_eq!(stats.events_dropped, 3);
    let bytes = buf.bytes();
    let summary = Summary::from_bytes(&bytes).unwrap();
    assert_eq!(summary.metadata["ccp_end"]["events_dropped"], "3");
    let mut got: BTreeMap<String, Vec<serde_json::Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic.starts_with("/joint") {
            continue;
        }
        got.entry(m.channel.topic.clone())
            .or_default()
            .push(serde_json::from_slice(&m.data).unwrap());
    }
    let rollout = &got[schema::CCP_ROLLOUT_TOPIC];
    assert_eq!(rollout.len(), 1, "the incomplete roll-out is not written");
    assert_eq!(
        rollout[0],
        serde_json::json!({"t_ns": t, "joint": "knee", "kind": "noisy", "index": 1,
            "theta": [2.0, 0.0, 1.0, 0.0], "total": 30.0, "surprise": 4.0, "weight": 0.5,
            "eps": [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 1.0, 0.0], [2.0, 0.0, 1.0, 0.0]],
            "draws": [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 1.0, 0.0], [-2.0, 0.0, 1.0, 0.0]],
            "cost": [0.0, 10.0, 20.0]})
    );
    assert_eq!(
        got[schema::CCP_UPDATE_TOPIC][0]["theta_after"],
        serde_json::json!([2.0, 2.0, 2.0, 2.0])
    );
    assert_eq!(got[schema::RT_TIMING_TOPIC][0]["compute_p99_us"], 5.0);
    let safety = &got[schema::SAFETY_EVENT_TOPIC][0];
    assert_eq!(safety["reason"], "no valid state frame within 20 ms");
    assert_eq!(
        (&safety["joint"], &safety["safe_state"]),
        (&serde_json::json!("knee"), &serde_json::json!("damping"))
    );
}
