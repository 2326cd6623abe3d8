//! The CAN layer against independent references: E2E profile 1 vectors made with the
//! `autosar-e2e` package, the DBC read by `cantools`, seeded random round trips, and a
//! counting allocator for the no-allocation promise of the per-tick path.

mod common;

use ccp::can::e2e::{self, AliveCounter, E2eChecker, E2eStatus};
use ccp::can::protocol::{
    Command, Diagnostic, EStop, EStopReason, GaitEvent, GaitEventKind, Heartbeat, MessageKind,
    Mode, NodeState, State, StatusFlags, ANGLE_LSB_RAD, CURRENT_LSB_A, TORQUE_LSB_NM,
    VELOCITY_LSB_RAD_S,
};
use ccp::can::{decode, Bus, Frame, FrameQueue, LoopbackBus, Message};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use std::collections::BTreeMap;

// ---------------------------------------------------------------------------------------------
// The counting allocator of the allocation tests.
#[global_allocator]
static GLOBAL: common::counting::Counting = common::counting::Counting;
use common::counting::allocations;

// ---------------------------------------------------------------------------------------------
// E2E profile 1 against the autosar-e2e vectors.

const VECTORS: &str = "tests/data/e2e_p01_vectors.csv";

struct Vector {
    line: usize,
    data_id: u16,
    counter: u8,
    unprotected: Vec<u8>,
    protected: Vec<u8>,
    check: bool,
}

fn hex(s: &str) -> Vec<u8> {
    assert!(s.len().is_multiple_of(2), "odd hex string {s:?}");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex byte"))
        .collect()
}

fn parse_vector(line: usize, text: &str) -> Vector {
    let f: Vec<&str> = text.split(',').collect();
    assert_eq!(f.len(), 6, "{VECTORS}:{line}: expected 6 columns: {text}");
    let id = f[0].trim_start_matches("0x");
    let v = Vector {
        line,
        data_id: u16::from_str_radix(id, 16).expect("data_id"),
        counter: f[1].parse().expect("counter"),
        unprotected: hex(f[3]),
        protected: hex(f[4]),
        check: f[5] == "1",
    };
    assert_eq!(
        v.protected.len(),
        f[2].parse::<usize>().expect("length"),
        "line {line}"
    );
    v
}

fn vectors() -> Vec<Vector> {
    let text = std::fs::read_to_string(common::repo().join(VECTORS)).expect("read vectors");
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#') && !l.starts_with("data_id"))
        .map(|(i, l)| parse_vector(i + 1, l))
        .collect()
}

#[test]
fn e2e_vectors_cover_the_profile() {
    let v = vectors();
    assert!(v.len() >= 24, "only {} vectors", v.len());
    let ids: Vec<u16> = v.iter().map(|x| x.data_id).collect();
    assert!(ids.contains(&0x0000) && ids.contains(&0xFFFF));
    for c in 0..16 {
        assert!(
            v.iter().any(|x| x.counter == c),
            "no vector with counter {c}"
        );
    }
    for len in 2..=8 {
        assert!(
            v.iter().any(|x| x.protected.len() == len),
            "no vector of {len} bytes"
        );
    }
}

#[test]
fn our_protect_reproduces_every_committed_vector() {
    for v in vectors() {
        let at = format!("{VECTORS}:{}", v.line);
        assert_eq!(
            e2e::crc(v.data_id, &v.protected),
            v.protected[0],
            "{at}: CRC"
        );
        assert_eq!(e2e::check(&v.protected, v.data_id), v.check, "{at}: check");
        match AliveCounter::new(v.counter) {
            Some(counter) => {
                let mut ours = v.unprotected.clone();
                e2e::protect(&mut ours, v.data_id, counter).expect("protect");
                assert_eq!(ours, v.protected, "{at}: protected frame");
            }
            None => assert!(!v.check, "{at}: counter 15 must fail the check"),
        }
    }
}

#[test]
fn the_generator_gives_exactly_the_committed_vectors() {
    let committed = std::fs::read_to_string(common::repo().join(VECTORS)).expect("read vectors");
    let fresh = common::run_python("gen_e2e_vectors.py", &[]);
    assert_eq!(
        fresh, committed,
        "tests/python/gen_e2e_vectors.py no longer gives {VECTORS}"
    );
}

fn state_frame(counter: AliveCounter) -> Frame {
    let s = State {
        joint: ccp::can::protocol::Joint::LEFT_KNEE,
        angle_rad: 0.7,
        velocity_rad_s: -2.0,
        pilot_angle_rad: 0.68,
        flags: StatusFlags::CALIBRATED,
    };
    s.encode(counter).expect("encode").frame
}

#[test]
fn checker_flags_every_flipped_bit() {
    let id = MessageKind::State(ccp::can::protocol::Joint::LEFT_KNEE).can_id();
    let good = state_frame(AliveCounter::ZERO);
    for bit in 0..64 {
        let mut ch = E2eChecker::new(id, 1).expect("checker");
        let mut bytes = good.bytes().to_vec();
        bytes[bit / 8] ^= 1 << (bit % 8);
        assert_eq!(ch.check(&bytes), E2eStatus::WrongCrc, "bit {bit}");
        assert_eq!(ch.counts().wrong_crc, 1);
    }
}

#[test]
fn checker_flags_a_repeated_counter_and_a_skipped_sequence() {
    let id = MessageKind::State(ccp::can::protocol::Joint::LEFT_KNEE).can_id();
    let mut ch = E2eChecker::new(id, 2).expect("checker");
    let c = |v| AliveCounter::new(v).expect("counter");
    let statuses: Vec<E2eStatus> = [0, 1, 1, 3, 9, 10]
        .into_iter()
        .map(|v| ch.check(state_frame(c(v)).bytes()))
        .collect();
    use E2eStatus::*;
    assert_eq!(
        statuses,
        [Ok, Ok, Repeated, OkSomeLost, WrongSequence, Ok],
        "max delta 2: 1→3 loses one frame, 3→9 is a wrong sequence"
    );
    let n = ch.counts();
    assert_eq!(
        (n.ok, n.repeated, n.ok_some_lost, n.lost, n.wrong_sequence),
        (3, 1, 1, 1, 1)
    );
}

// ---------------------------------------------------------------------------------------------
// Random messages, round trips and the DBC.

/// The message's signals under their DBC names, CRC and counter excepted, in physical units.
/// Written from the DBC (VAL_ tables), not from the codec, so that the two are compared.
fn dbc_signals(m: &Message) -> Vec<(&'static str, f64)> {
    let b = |v: bool| f64::from(u8::from(v));
    match m {
        Message::EStop(e) => vec![
            ("SourceNode", f64::from(e.source_node)),
            ("Reason", f64::from(e.reason.code())),
        ],
        Message::Command(c) => {
            let mode = match c.mode {
                Mode::Disabled => 0.0,
                Mode::Torque => 1.0,
                Mode::SafeDamping => 2.0,
            };
            vec![("Mode", mode), ("Torque", c.torque_nm)]
        }
        Message::State(s) => vec![
            ("Fault", b(s.flags.contains(StatusFlags::FAULT))),
            ("Limit", b(s.flags.contains(StatusFlags::LIMIT))),
            (
                "EStopLatched",
                b(s.flags.contains(StatusFlags::ESTOP_LATCHED)),
            ),
            ("Calibrated", b(s.flags.contains(StatusFlags::CALIBRATED))),
            ("Angle", s.angle_rad),
            ("Velocity", s.velocity_rad_s),
            ("PilotAngle", s.pilot_angle_rad),
        ],
        Message::Diagnostic(d) => vec![
            ("Current", d.current_a),
            ("ProximalIncl", d.proximal_incl_rad),
            ("DistalIncl", d.distal_incl_rad),
        ],
        Message::GaitEvent(g) => {
            let kind = match g.kind {
                GaitEventKind::HeelStrike => 0.0,
                GaitEventKind::ToeOff => 1.0,
            };
            vec![("Kind", kind), ("EventCount", f64::from(g.count))]
        }
        Message::Heartbeat(h) => {
            let state = match h.state {
                NodeState::Boot => 0.0,
                NodeState::Operational => 1.0,
                NodeState::Fault => 2.0,
                NodeState::Safe => 3.0,
            };
            vec![("State", state), ("Uptime", f64::from(h.uptime_ms))]
        }
    }
}

/// The LSB of each DBC signal (1 for integers and enumerations).
fn lsb(signal: &str) -> f64 {
    match signal {
        "Torque" => TORQUE_LSB_NM,
        "Angle" | "PilotAngle" | "ProximalIncl" | "DistalIncl" => ANGLE_LSB_RAD,
        "Velocity" => VELOCITY_LSB_RAD_S,
        "Current" => CURRENT_LSB_A,
        _ => 1.0,
    }
}

fn fixed(rng: &mut ChaCha8Rng, lsb: f64) -> f64 {
    rng.gen_range(-32768.0 * lsb..=32767.0 * lsb)
}

fn random_message(rng: &mut ChaCha8Rng, kind: MessageKind) -> Message {
    let pick = |rng: &mut ChaCha8Rng, n: usize| rng.gen_range(0..n);
    match kind {
        MessageKind::EStop => Message::EStop(EStop {
            source_node: [0x01, 0x10, 0x13, 0x21][pick(rng, 4)],
            reason: EStopReason::from_code(rng.gen_range(1..=5)),
        }),
        MessageKind::Command(joint) => Message::Command(Command {
            joint,
            mode: [Mode::Disabled, Mode::Torque, Mode::SafeDamping][pick(rng, 3)],
            torque_nm: fixed(rng, TORQUE_LSB_NM),
        }),
        MessageKind::State(joint) => Message::State(State {
            joint,
            angle_rad: fixed(rng, ANGLE_LSB_RAD),
            velocity_rad_s: fixed(rng, VELOCITY_LSB_RAD_S),
            pilot_angle_rad: fixed(rng, ANGLE_LSB_RAD),
            flags: StatusFlags::from_bits(rng.gen_range(0..16)),
        }),
        MessageKind::Diagnostic(joint) => Message::Diagnostic(Diagnostic {
            joint,
            current_a: fixed(rng, CURRENT_LSB_A),
            proximal_incl_rad: fixed(rng, ANGLE_LSB_RAD),
            distal_incl_rad: fixed(rng, ANGLE_LSB_RAD),
        }),
        MessageKind::GaitEvent(foot) => Message::GaitEvent(GaitEvent {
            foot,
            kind: [GaitEventKind::HeelStrike, GaitEventKind::ToeOff][pick(rng, 2)],
            count: rng.gen(),
        }),
        MessageKind::Heartbeat(node) => Message::Heartbeat(Heartbeat {
            node,
            state: [
                NodeState::Boot,
                NodeState::Operational,
                NodeState::Fault,
                NodeState::Safe,
            ][pick(rng, 4)],
            uptime_ms: rng.gen(),
        }),
    }
}

/// Asserts that `got` carries `want`'s signals within `lsbs` LSB each.
fn assert_signals_close(got: &Message, want: &[(&str, f64)], lsbs: f64, what: &str) {
    for ((name, g), (_, w)) in dbc_signals(got).into_iter().zip(want) {
        let tol = lsbs * lsb(name) + 1e-12;
        assert!(
            (g - w).abs() <= tol,
            "{what}: {name} = {g}, expected {w} ± {tol}"
        );
    }
}

/// Tolerance of the round trip: half an LSB (the rounding), plus 1e-12 for the float products.
#[test]
fn random_messages_round_trip_within_half_an_lsb() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut counter = AliveCounter::ZERO;
    for kind in MessageKind::ALL {
        for _ in 0..500 {
            let m = random_message(&mut rng, kind);
            let enc = m.encode(counter).expect("encode");
            assert_eq!(enc.saturated, 0, "{m:?} is in range");
            assert_eq!(enc.frame.can_id(), kind.can_id());
            assert_eq!(e2e::counter_of(enc.frame.bytes()), Some(counter.get()));
            let back = decode(&enc.frame).unwrap_or_else(|e| panic!("{m:?}: {e}"));
            assert_eq!(back.kind(), kind);
            assert_signals_close(&back, &dbc_signals(&m), 0.5, &format!("{m:?}"));
            counter = counter.next();
        }
    }
}

#[test]
fn the_dbc_describes_our_wire_format_both_ways() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let ours = dir.path().join("rust_frames.jsonl");
    let theirs = dir.path().join("cantools_frames.jsonl");
    std::fs::write(&ours, rust_frames_jsonl()).expect("write frames");
    let dbc = common::repo().join("schemas/ccp_node.dbc");
    let args = [
        dbc.as_os_str(),
        "--rust".as_ref(),
        ours.as_os_str(),
        "--emit".as_ref(),
        theirs.as_os_str(),
    ];
    let out = common::run_python("check_dbc.py", &args);
    assert!(out.contains("checked"), "{out}");
    let text = std::fs::read_to_string(&theirs).expect("read cantools frames");
    let mut seen = BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        let id = check_cantools_frame(line, n + 1);
        *seen.entry(id).or_insert(0) += 1;
    }
    assert_eq!(
        seen.len(),
        MessageKind::ALL.len(),
        "every message came back: {seen:?}"
    );
}

/// Frames of every message, encoded by us, with the physical values they should decode to.
fn rust_frames_jsonl() -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut lines = String::new();
    for kind in MessageKind::ALL {
        for k in 0..20u8 {
            let m = random_message(&mut rng, kind);
            let counter = AliveCounter::new(k % 15).expect("counter");
            let frame = m.encode(counter).expect("encode").frame;
            let mut signals: BTreeMap<&str, f64> = dbc_signals(&m).into_iter().collect();
            signals.insert("Crc", f64::from(frame.bytes()[0]));
            signals.insert("Counter", f64::from(counter.get()));
            let data: String = frame.bytes().iter().map(|b| format!("{b:02x}")).collect();
            let line = json!({"id": frame.can_id(), "data": data, "signals": signals});
            lines.push_str(&format!("{line}\n"));
        }
    }
    lines
}

/// Decodes one frame written by cantools and compares it with the values cantools was given
/// (within one LSB: cantools rounds its own way). Returns the CAN id.
fn check_cantools_frame(line: &str, n: usize) -> u16 {
    let v: Value = serde_json::from_str(line).expect("a JSON line");
    let id = v["id"]
        .as_u64()
        .and_then(|i| u16::try_from(i).ok())
        .expect("id");
    let data = hex(v["data"].as_str().expect("data"));
    let frame = Frame::new(id, &data).expect("frame");
    let what = format!("cantools frame {n} (id 0x{id:03X})");
    let m = decode(&frame).unwrap_or_else(|e| panic!("{what}: {e}"));
    let sig = |name: &str| v["signals"][name].as_f64().unwrap_or(f64::NAN);
    let want: Vec<(&str, f64)> = dbc_signals(&m).iter().map(|(k, _)| (*k, sig(k))).collect();
    assert_signals_close(&m, &want, 1.0, &what);
    assert_eq!(f64::from(data[1] & 0x0F), sig("Counter"), "{what}: counter");
    id
}

// ---------------------------------------------------------------------------------------------
// The per-tick path allocates nothing.

#[test]
fn the_allocation_counter_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![0u8; 16]);
    assert!(allocations() > before, "{v:?}");
}

#[test]
fn encode_decode_check_and_bus_do_not_allocate() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let messages: Vec<Message> = MessageKind::ALL
        .iter()
        .map(|&k| random_message(&mut rng, k))
        .collect();
    let mut checkers: Vec<E2eChecker> = MessageKind::ALL
        .iter()
        .map(|k| E2eChecker::new(k.can_id(), 3).expect("checker"))
        .collect();
    let mut bus = LoopbackBus::new(64, 100).expect("bus");
    let mut queue = FrameQueue::new(4).expect("queue");
    let mut inbox = [Frame::default(); 32];
    let mut counter = AliveCounter::ZERO;

    let before = allocations();
    for tick in 0..100u64 {
        let now = tick * 1_000_000;
        for m in &messages {
            let enc = m.encode(counter).expect("encode");
            bus.send(now, &enc.frame).expect("send");
            queue.push(now, enc.frame);
            queue.pop_ready(now);
        }
        let n = bus.receive(now + 100, &mut inbox).expect("receive");
        for (frame, checker) in inbox[..n].iter().zip(checkers.iter_mut()) {
            assert_eq!(checker.check(frame.bytes()), E2eStatus::Ok);
            std::hint::black_box(decode(frame).expect("decode"));
        }
        counter = counter.next();
    }
    assert_eq!(allocations() - before, 0, "the per-tick CAN path allocated");
}

// ---------------------------------------------------------------------------------------------
// Frames nobody asked for.

/// The simulated knee bus, plus every tick a frame with an identifier the protocol does not
/// define and a well-formed state frame from joint 3, which the knee platform does not have.
struct Intruded<B: Bus> {
    inner: B,
    counter: AliveCounter,
}

impl<B: Bus> Bus for Intruded<B> {
    fn receive(&mut self, now_ns: u64, out: &mut [Frame]) -> Result<usize, ccp::can::BusError> {
        let mut n = self.inner.receive(now_ns, out)?;
        let stranger = Frame::new(0x7A5, &[0xDE, 0xAD, 0xBE, 0xEF]).expect("frame");
        let ghost = Message::State(State {
            joint: ccp::can::protocol::Joint::new(3).expect("joint 3"),
            angle_rad: 1.0,
            velocity_rad_s: 5.0,
            pilot_angle_rad: -1.0,
            flags: StatusFlags::FAULT,
        })
        .encode(self.counter)
        .expect("encode")
        .frame;
        self.counter = self.counter.next();
        for f in [stranger, ghost] {
            if n < out.len() {
                out[n] = f;
                n += 1;
            }
        }
        Ok(n)
    }

    fn send(&mut self, now_ns: u64, frame: &Frame) -> Result<(), ccp::can::BusError> {
        self.inner.send(now_ns, frame)
    }
}

fn knee<B: Bus>(
    wrap: impl FnOnce(ccp::sim::bus::SimKneeBus) -> B,
) -> ccp::control::controller::Controller<B> {
    use ccp::control::primitive::{Kind, Motion, MotionParams};
    use ccp::sim::knee::{KneeParams, KneePlant};
    use ccp::sim::pilot::{Layout, Pilot, Protocol};
    let text = std::fs::read_to_string(common::repo().join("schemas/dmp_model.ron")).unwrap();
    let (_, dmp) = ccp::model::ModelFile::parse(&text)
        .unwrap()
        .primitives()
        .unwrap()
        .remove(0);
    let pilot = Pilot::new(Protocol::paper_sine(), Layout::Knee).unwrap();
    let plant = KneePlant::new(KneeParams::default(), pilot.sample(0.0).angle[0]);
    let bus = ccp::sim::bus::SimKneeBus::new(
        plant,
        pilot,
        &ccp::sim::sensors::SensorParams::default(),
        1_000_000,
        1,
    );
    let setup = ccp::control::controller::JointSetup {
        name: "knee".into(),
        motion: Motion::new(Kind::Dmp, dmp, MotionParams::default()).unwrap(),
        low_level: Default::default(),
        safety: Default::default(),
        foot: ccp::can::protocol::Foot::Left,
    };
    ccp::control::controller::Controller::new(wrap(bus), vec![setup]).unwrap()
}

#[test]
fn frames_the_protocol_does_not_expect_are_counted_and_never_acted_on() {
    let mut plain = knee(|b| b);
    let mut intruded = knee(|b| Intruded {
        inner: b,
        counter: AliveCounter::ZERO,
    });
    for k in 0..3000u64 {
        let (a, b) = (plain.tick(k * 1_000_000), intruded.tick(k * 1_000_000));
        assert_eq!(
            a.joints[0], b.joints[0],
            "tick {k}: the intruders changed the control"
        );
        assert_eq!(a.safe, b.safe, "tick {k}");
    }
    let (p, i) = (plain.stats(), intruded.stats());
    assert_eq!(p.unknown_frames, 0);
    assert_eq!(
        i.unknown_frames,
        2 * 3000,
        "both intruders counted every tick"
    );
    assert_eq!(i.rx_frames, p.rx_frames + 2 * 3000);
    assert_eq!((i.bad_frames, i.lost), (p.bad_frames, p.lost));
}

// ---------------------------------------------------------------------------------------------
// schemas/can.md against the DBC: the codec = DBC checks above do not cover the document.

#[test]
fn the_message_table_of_can_md_is_the_dbc() {
    let doc = common::repo().join("schemas/can.md");
    let dbc = common::repo().join("schemas/ccp_node.dbc");
    let out = common::run_python("check_can_doc.py", &[doc.as_os_str(), dbc.as_os_str()]);
    assert_eq!(
        out.trim(),
        format!("{} messages agree", MessageKind::ALL.len())
    );
    // A document that drifted is caught: each change to a copy of it, found by the checker.
    let text = std::fs::read_to_string(&doc).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (from, to, needle) in [
        ("| `STATE_j` | 0x180 + j", "| `STATE_j` | 0x190 + j", "STATE_0 (can.md row `STATE_j`): id 0x190, the DBC's 0x180"),
        ("torque, i16 × 0.01 N·m", "torque, i16 × 0.001 N·m", "COMMAND_3 (can.md row `COMMAND_j`): can.md has a signal (start bit, bits, signed, scale) (16, 16, True, 0.001)"),
        (", 7 calibrated", "", "STATE_2 (can.md row `STATE_j`): the DBC has a signal (start bit, bits, signed, scale) (15, 1, False, 1.0)"),
        ("| 100 Hz | 8 |", "| 100 Hz | 6 |", "DIAGNOSTIC_1 (can.md row `DIAGNOSTIC_j`): dlc 6, the DBC's 8"),
        ("0x20, 0x21", "0x20, 0x22", "HEARTBEAT_SHOE_R (can.md row `HEARTBEAT_<node>`): id 0x722"),
    ] {
        assert!(text.contains(from), "{from}");
        let changed = dir.path().join("can.md");
        std::fs::write(&changed, text.replacen(from, to, 1)).unwrap();
        let out = std::process::Command::new(common::python())
            .arg(common::repo().join("tests/python/check_can_doc.py"))
            .args([changed.as_os_str(), dbc.as_os_str()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{from} → {to}: {err}");
        assert!(err.contains(needle), "{from} → {to}: {err}");
    }
}
