//! The drive codecs against implementations that are not ours.
//!
//! - CubeMars AK MIT mode: TMotorCANControl (PyPI) decodes our commands with its own
//!   `uint_to_float`, packs the same floats with its own `MIT_controller`, and parses the
//!   replies that the manual's formulas (written independently in `tests/python/ak_mit_peer.py`)
//!   encode; our decoder reads those replies.
//! - CiA 402: a drive made of the Python `canopen` package (`tests/python/cia402_peer.py`, a
//!   `LocalNode` with an object dictionary) answers our start-up SDO sequence, reads its PDO
//!   maps back from what we wrote, decodes our RPDO, encodes TPDOs and EMCYs for our decoders,
//!   and gives its CiA 402 state of every statusword and controlword of each transition.
//!
//! - The pilot's DBC sensors (`sensor::dbc`): `cantools` packs and reads the frames of the
//!   shipped `data/config/pilot-sensors.dbc` against our codec, both byte orders.
//!
//! A last test proves with a counting allocator that one tick's encoding and decoding, for
//! either drive, allocates nothing.
//!
//! Where a peer and the manual differ (TMotorCANControl's packing, one LSB), the test says so
//! and asserts the bound; `schemas/ak_models.ron` documents it.

mod common;

use ccp::can::Frame;
use ccp::drive::ak_mit::{AkCodec, AkModelTable, Firmware, MitCommand, MitReply};
use ccp::drive::cia402::{
    self, AbortCode, AbortConnection, Controlword, Emcy, EmcyClass, Enabler, NodeId, SdoRequest,
    SdoResponse, StartupConfig, State, Target, Tpdo1, Tpdo2,
};
use common::counting::allocations;
use common::{run_python, Workdir};
use rand::{Rng, SeedableRng};
use serde_json::{json, Value};

#[global_allocator]
static GLOBAL: common::counting::Counting = common::counting::Counting;

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn peer(script: &str, case: &Value) -> Value {
    let wd = Workdir::new();
    let path = wd.write("case.json", case.to_string());
    let out = run_python(script, &[path.as_os_str()]);
    serde_json::from_str(out.lines().last().expect("a JSON line")).expect("JSON from the peer")
}

/// Random commands over (and a little past) each field's range, plus the corners.
fn commands(codec: &AkCodec, n: usize, seed: u64) -> Vec<MitCommand> {
    let r = codec.ranges();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut v: Vec<MitCommand> = (0..n)
        .map(|_| MitCommand {
            position_rad: rng.gen_range(-1.05..1.05) * r.position_rad.max,
            velocity_rad_s: rng.gen_range(-1.05..1.05) * r.velocity_rad_s.max,
            kp_nm_per_rad: rng.gen_range(0.0..1.0) * r.kp.max,
            kd_nm_s_per_rad: rng.gen_range(0.0..1.0) * r.kd.max,
            torque_ff_nm: rng.gen_range(-1.05..1.05) * r.torque.max,
        })
        .collect();
    v.push(MitCommand::default());
    v.push(MitCommand::torque(r.torque.min));
    v.push(MitCommand {
        position_rad: r.position_rad.min,
        velocity_rad_s: r.velocity_rad_s.min,
        ..MitCommand::default()
    });
    v
}

#[test]
fn ak_mit_commands_and_replies_agree_with_tmotorcancontrol_and_the_manual() {
    let table = AkModelTable::shipped();
    // TMotorCANControl's table has these models; AK60-6 differs from the manual in velocity
    // (±50 there, ±45 here), so its TMotorCANControl comparison is on the other fields only.
    for (model, same_velocity_range) in [
        ("AK80-9", true),
        ("AK10-9", true),
        ("AK70-10", true),
        ("AK80-64", true),
        ("AK60-6", false),
    ] {
        let codec = AkCodec::new(5, table.get(model).unwrap().ranges(), Firmware::Torque).unwrap();
        let cmds = commands(&codec, 200, 16);
        let cases: Vec<Value> = cmds
            .iter()
            .map(|c| {
                json!({"can_id": 5, "p": c.position_rad, "v": c.velocity_rad_s, "kp": c.kp_nm_per_rad,
                       "kd": c.kd_nm_s_per_rad, "t": c.torque_ff_nm,
                       "frame": hex(codec.encode_command(c).unwrap().bytes())})
            })
            .collect();
        let r = *codec.ranges();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let replies: Vec<Value> = (0..200)
            .map(|_| {
                json!({"id": 5, "p": rng.gen_range(-1.0..1.0) * r.position_rad.max,
                       "v": rng.gen_range(-1.0..1.0) * r.velocity_rad_s.max,
                       "t": rng.gen_range(-1.0..1.0) * r.torque.max,
                       "temp": rng.gen_range(0..=127), "err": rng.gen_range(0..=6)})
            })
            .collect();
        let m = table.get(model).unwrap();
        let manual_ranges = json!({
            "P_min": -m.position_rad, "P_max": m.position_rad,
            "V_min": -m.velocity_rad_s, "V_max": m.velocity_rad_s,
            "T_min": -m.torque_nm, "T_max": m.torque_nm,
            "Kp_min": 0.0, "Kp_max": m.kp_max, "Kd_min": 0.0, "Kd_max": m.kd_max,
        });
        let out = peer(
            "ak_mit_peer.py",
            &json!({"model": model, "manual_ranges": manual_ranges, "commands": cases,
                    "replies": replies}),
        );

        for (c, o) in cmds.iter().zip(out["commands"].as_array().unwrap()) {
            // The manual's formulas, written independently: the same integers, exactly.
            assert_eq!(o["ours"], o["manual"], "{model}: {c:?}");
            // TMotorCANControl decodes our frame to the commanded values within one LSB
            // (values past the range come back clamped).
            let fields = [
                ("p", c.position_rad, r.position_rad, 16),
                ("v", c.velocity_rad_s, r.velocity_rad_s, 12),
                ("kp", c.kp_nm_per_rad, r.kp, 12),
                ("kd", c.kd_nm_s_per_rad, r.kd, 12),
                ("t", c.torque_ff_nm, r.torque, 12),
            ];
            for (k, x, range, bits) in fields {
                if k == "v" && !same_velocity_range {
                    continue;
                }
                let got = o["decoded"][k].as_f64().unwrap();
                let want = x.clamp(range.min, range.max);
                assert!(
                    (got - want).abs() <= range.lsb(bits) * 1.0001,
                    "{model} {k}: TMotorCANControl reads {got}, we sent {want}"
                );
                // TMotorCANControl's own packing scales by 2^bits instead of 2^bits − 1 and
                // clamps to max − 2 of its LSBs: its integers differ from the manual's by one.
                let ours = o["ours"][k].as_i64().unwrap();
                let theirs = o["tmotor"][k].as_i64().unwrap();
                assert!(
                    (ours - theirs).abs() <= 1,
                    "{model} {k}: ours {ours}, TMotorCANControl {theirs}"
                );
            }
            assert_eq!(o["tmotor_id"], 5);
        }

        for (want, o) in replies.iter().zip(out["replies"].as_array().unwrap()) {
            let f = Frame::new(0, &unhex(o["frame"].as_str().unwrap())).unwrap();
            let got: MitReply = codec.decode_reply(&f).unwrap().expect("our drive id");
            let t = &o["tmotor"];
            if same_velocity_range {
                // TMotorCANControl's parser and ours read the same frame to the same numbers.
                assert!((got.velocity_rad_s - t["v"].as_f64().unwrap()).abs() < 1e-9);
            }
            assert!((got.position_rad - t["p"].as_f64().unwrap()).abs() < 1e-9);
            assert!((got.torque_nm - t["t"].as_f64().unwrap()).abs() < 1e-9);
            assert_eq!(
                i64::from(got.temperature_c.unwrap()),
                t["temp"].as_i64().unwrap()
            );
            assert_eq!(
                i64::from(got.error_code.unwrap()),
                t["err"].as_i64().unwrap()
            );
            // And the numbers the manual's encoder was given, within one LSB.
            assert!(
                (got.position_rad - want["p"].as_f64().unwrap()).abs() <= r.position_rad.lsb(16)
            );
            assert!((got.torque_nm - want["t"].as_f64().unwrap()).abs() <= r.torque.lsb(12));
            // A reply for another drive on the same bus is not ours.
            let other = AkCodec::new(6, r, Firmware::Torque).unwrap();
            assert_eq!(other.decode_reply(&f).unwrap(), None);
        }
    }
}

fn startup() -> (StartupConfig, Vec<cia402::SdoStep>) {
    let cfg = StartupConfig {
        node: NodeId::new(2).unwrap(),
        host: NodeId::new(0x7F).unwrap(),
        period_ms: 1,
        heartbeat_timeout_ms: 3,
        abort_connection: AbortConnection::QuickStop,
    };
    let seq = cia402::startup_sequence(&cfg).unwrap();
    (cfg, seq)
}

fn state_name(s: State) -> &'static str {
    match s {
        State::NotReadyToSwitchOn => "NOT READY TO SWITCH ON",
        State::SwitchOnDisabled => "SWITCH ON DISABLED",
        State::ReadyToSwitchOn => "READY TO SWITCH ON",
        State::SwitchedOn => "SWITCHED ON",
        State::OperationEnabled => "OPERATION ENABLED",
        State::QuickStopActive => "QUICK STOP ACTIVE",
        State::FaultReactionActive => "FAULT REACTION ACTIVE",
        State::Fault => "FAULT",
        State::Unknown => "UNKNOWN",
    }
}

fn emcy_class_name(c: EmcyClass) -> &'static str {
    match c {
        EmcyClass::NoError => "Error Reset / No Error",
        EmcyClass::Generic => "Generic Error",
        EmcyClass::Current => "Current",
        EmcyClass::Voltage => "Voltage",
        EmcyClass::Temperature => "Temperature",
        EmcyClass::DeviceHardware => "Device Hardware",
        EmcyClass::DeviceSoftware => "Device Software",
        EmcyClass::AdditionalModules => "Additional Modules",
        EmcyClass::Monitoring => "Monitoring",
        EmcyClass::External => "External Error",
        EmcyClass::AdditionalFunctions => "Additional Functions",
        EmcyClass::DeviceSpecific => "Device Specific",
        EmcyClass::Other => "",
    }
}

#[test]
fn cia402_canopen_local_node_is_configured_driven_and_read_by_our_frames() {
    let (cfg, seq) = startup();
    let node = cfg.node;
    let rated_mnm = 1234u32;
    let ours_emcy = Emcy {
        code: 0x8130,
        register: 0x11,
        vendor: [1, 2, 3, 4, 5],
    };
    let case = json!({
        "node": node.get(),
        "rated_torque_mnm": rated_mnm,
        "startup": seq.iter().map(|s| hex(s.request.encode(node).bytes())).collect::<Vec<_>>(),
        "bad_sdo": hex(SdoRequest::write(0x2000, 0, &[1]).unwrap().encode(node).bytes()),
        "rpdo": hex(cia402::rpdo1(node, Controlword::EnableOperation, -321).bytes()),
        "tpdo_values": {"statusword": 0x1637, "position": -123_456, "velocity": 2500, "torque": -42},
        "emcy": [[0x4210, 0x09, "0102030405"], [0x2310, 0x03, "0000000000"], [0x0000, 0x00, "0000000000"]],
        "emcy_ours": [hex(ours_emcy.encode(node).bytes())],
    });
    let out = peer("cia402_peer.py", &case);

    // Every start-up step is acknowledged by canopen's SDO server, on 0x580 + node, and the
    // rated torque read back is the drive's.
    let answers = out["startup"].as_array().unwrap();
    assert_eq!(answers.len(), seq.len());
    for (step, a) in seq.iter().zip(answers) {
        let [frame] = a.as_array().unwrap().as_slice() else {
            panic!("one answer to {:?}: {a}", step.request)
        };
        assert_eq!(frame["id"], i64::from(node.sdo_tx_id()));
        let f = Frame::new(node.sdo_tx_id(), &unhex(frame["data"].as_str().unwrap())).unwrap();
        let (index, subindex) = step.request.object();
        match (step.request, SdoResponse::decode(&f).unwrap()) {
            (
                SdoRequest::Download { .. },
                SdoResponse::DownloadDone {
                    index: i,
                    subindex: s,
                },
            ) => {
                assert_eq!((i, s), (index, subindex))
            }
            (
                SdoRequest::Upload { .. },
                SdoResponse::Uploaded {
                    index: i,
                    data,
                    len,
                    ..
                },
            ) => {
                assert_eq!((i, len), (0x6076, 4));
                assert_eq!(u32::from_le_bytes(data), rated_mnm);
            }
            (req, resp) => panic!("{} ({req:?}) answered {resp:?}", step.why),
        }
    }
    // The values canopen's object dictionary holds afterwards.
    let o = &out["objects"];
    assert_eq!(o["0x6060"], 10);
    assert_eq!(
        (o["0x60C2:1"].clone(), o["0x60C2:2"].clone()),
        (json!(1), json!(-3))
    );
    assert_eq!(o["0x1016:1"], 0x007F_0003);
    assert_eq!(o["0x6007"], 3);
    // A write to an object the drive does not have is aborted with 0x06020000.
    let abort = &out["abort"][0];
    let f = Frame::new(node.sdo_tx_id(), &unhex(abort["data"].as_str().unwrap())).unwrap();
    assert_eq!(
        SdoResponse::decode(&f).unwrap(),
        SdoResponse::Abort {
            index: 0x2000,
            subindex: 0,
            code: AbortCode::NoObject
        }
    );

    // canopen reads the PDO maps we wrote: ids, every SYNC, the objects and their widths.
    let m = &out["maps"];
    let map = |v: &[(u16, u8, u8)]| -> Value {
        json!(v
            .iter()
            .map(|&(i, s, b)| json!([i, s, b]))
            .collect::<Vec<_>>())
    };
    assert_eq!(m["rpdo1"]["cob_id"], i64::from(node.rpdo1_id()));
    assert_eq!(m["rpdo1"]["vars"], map(&cia402::RPDO1_MAP));
    assert_eq!(m["tpdo1"]["vars"], map(&cia402::TPDO1_MAP));
    assert_eq!(m["tpdo2"]["vars"], map(&cia402::TPDO2_MAP));
    for k in ["rpdo1", "tpdo1", "tpdo2"] {
        assert_eq!(
            (m[k]["enabled"].clone(), m[k]["trans_type"].clone()),
            (json!(true), json!(1)),
            "{k}"
        );
    }
    // Our RPDO through canopen's RPDO map.
    assert_eq!(out["rpdo_values"], json!({"0x6040": 0x0F, "0x6071": -321}));
    // canopen's TPDOs through our decoders.
    let frames = out["tpdo_frames"].as_array().unwrap();
    let tf = |k: usize| {
        Frame::new(
            frames[k]["id"].as_u64().unwrap() as u16,
            &unhex(frames[k]["data"].as_str().unwrap()),
        )
        .unwrap()
    };
    assert_eq!(tf(0).can_id(), node.tpdo1_id());
    assert_eq!(
        Tpdo1::decode(&tf(0)).unwrap(),
        Tpdo1 {
            statusword: 0x1637,
            position_inc: -123_456
        }
    );
    assert_eq!(tf(1).can_id(), node.tpdo2_id());
    assert_eq!(
        Tpdo2::decode(&tf(1)).unwrap(),
        Tpdo2 {
            velocity_raw: 2500,
            torque_pm: -42
        }
    );

    // canopen's EMCY producer through our decoder, and ours through its consumer.
    let emcy: Vec<Emcy> = out["emcy_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            assert_eq!(e["id"], i64::from(node.emcy_id()));
            Emcy::decode(&Frame::new(node.emcy_id(), &unhex(e["data"].as_str().unwrap())).unwrap())
                .unwrap()
        })
        .collect();
    assert_eq!(
        (
            emcy[0].code,
            emcy[0].register,
            emcy[0].vendor,
            emcy[0].class()
        ),
        (0x4210, 0x09, [1, 2, 3, 4, 5], EmcyClass::Temperature)
    );
    assert_eq!(
        (emcy[1].class(), emcy[2].is_error()),
        (EmcyClass::Current, false)
    );
    assert_eq!(out["emcy_decoded"], json!([[0x8130, 0x11, "0102030405"]]));
    // The class of every code as canopen describes it.
    let classes = out["emcy_classes"].as_array().unwrap();
    for code in 0..=u16::MAX {
        let ours = Emcy {
            code,
            register: 0,
            vendor: [0; 5],
        }
        .class();
        assert_eq!(
            classes[usize::from(code)],
            emcy_class_name(ours),
            "EMCY 0x{code:04X}"
        );
    }

    // The state of every statusword, as canopen's CiA 402 profile reads it.
    let states = out["states"].as_array().unwrap();
    for sw in 0..=u16::MAX {
        assert_eq!(
            states[usize::from(sw)],
            state_name(State::from_statusword(sw)),
            "statusword 0x{sw:04X}"
        );
    }
    // Each transition our enabler makes uses canopen's controlword for it.
    let table: Vec<(String, String, u64)> = out["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t[0].as_str().unwrap().to_string(),
                t[1].as_str().unwrap().to_string(),
                t[2].as_u64().unwrap(),
            )
        })
        .collect();
    let canopen_cw = |from: &str, to: &str| -> u64 {
        table
            .iter()
            .find(|(a, b, _)| a == from && b == to)
            .unwrap_or_else(|| panic!("canopen has no transition {from} → {to}"))
            .2
    };
    let sw_of = |name: &str| -> u16 {
        (0..=u16::MAX)
            .find(|&sw| states[usize::from(sw)] == name)
            .unwrap()
    };
    for (target, from, to) in [
        (Target::Enabled, "SWITCH ON DISABLED", "READY TO SWITCH ON"),
        (Target::Enabled, "READY TO SWITCH ON", "SWITCHED ON"),
        (Target::Enabled, "SWITCHED ON", "OPERATION ENABLED"),
        (Target::QuickStop, "OPERATION ENABLED", "QUICK STOP ACTIVE"),
        (Target::Enabled, "QUICK STOP ACTIVE", "SWITCH ON DISABLED"),
        (Target::Disabled, "OPERATION ENABLED", "SWITCH ON DISABLED"),
        (Target::Disabled, "SWITCHED ON", "SWITCH ON DISABLED"),
    ] {
        let mut e = Enabler::new(target);
        let cw = e.step(sw_of(from)) as u64;
        assert_eq!(cw, canopen_cw(from, to), "{target:?}: {from} → {to}");
    }
    let mut e = Enabler::new(Target::Enabled);
    e.request_fault_reset();
    assert_eq!(
        e.step(sw_of("FAULT")) as u64,
        canopen_cw("FAULT", "SWITCH ON DISABLED")
    );
}

/// What a drive task does each tick, for both drives: no allocation (STYLE.md practice 4).
/// The shipped pilot-sensor DBC read by our codec and by cantools: each packs frames the other
/// decodes, in both byte orders (the strap's little-endian signed pitch, the shoe's big-endian
/// 12-bit force beside a 4-bit status), at the ranges' ends and between.
#[test]
fn pilot_sensor_dbc_signals_agree_with_cantools_both_ways() {
    use ccp::sensor::dbc::SignalCodec;
    let dbc = ccp::sensor::SHIPPED_DBC;
    let name = ccp::sensor::SHIPPED_DBC_NAME;
    let pitch = |m: &str| SignalCodec::find(dbc, name, m, "Pitch").unwrap();
    let force = |m: &str| SignalCodec::find(dbc, name, m, "Force").unwrap();
    let cases: Vec<(&str, &str, f64)> = vec![
        ("STRAP_0", "Pitch", -12.34),
        ("STRAP_0", "Pitch", 0.0),
        ("STRAP_1", "Pitch", 179.99),
        ("STRAP_2", "Pitch", -180.0),
        ("STRAP_3", "Pitch", 0.01),
        ("SHOE_L", "Force", 0.0),
        ("SHOE_L", "Force", 600.0),
        ("SHOE_R", "Force", 4095.0),
        ("SHOE_R", "Force", 201.0),
    ];
    let codec = |m: &str, s: &str| if s == "Pitch" { pitch(m) } else { force(m) };
    let ours: Vec<(String, String)> = cases
        .iter()
        .map(|(m, s, v)| (m.to_string(), hex(codec(m, s).encode(*v).bytes())))
        .collect();
    let case = json!({
        "dbc": common::repo().join(name),
        "encode": cases.iter().map(|(m, s, v)| json!([m, {*s: v}])).collect::<Vec<_>>(),
        "decode": ours.iter().map(|(m, h)| json!([m, h])).collect::<Vec<_>>(),
    });
    let out = peer("dbc_sensor_peer.py", &case);
    for (k, (m, s, v)) in cases.iter().enumerate() {
        let c = codec(m, s);
        assert_eq!(out["ids"][m].as_u64(), Some(u64::from(c.id)), "{m}");
        let theirs = unhex(out["encoded"][k].as_str().unwrap());
        assert_eq!(
            hex(&theirs),
            ours[k].1,
            "{m}.{s} = {v}: cantools and we pack alike"
        );
        let f = Frame::new(c.id, &theirs).unwrap();
        let back = c.decode(&f).unwrap();
        assert!(
            (back - v).abs() < 1e-9,
            "{m}.{s}: we read {back} from cantools' {v}"
        );
        let read = out["decoded"][k][s].as_f64().unwrap();
        assert!(
            (read - v).abs() < 1e-9,
            "{m}.{s}: cantools reads {read} from our {v}"
        );
    }
}

#[test]
fn one_tick_of_either_codec_allocates_nothing() {
    let table = AkModelTable::shipped();
    let ak = AkCodec::new(1, table.get("AK80-9").unwrap().ranges(), Firmware::Torque).unwrap();
    let reply = Frame::new(0, &[0x01, 0x8A, 0x3C, 0x80, 0x08, 0xE3, 40, 0]).unwrap();
    let node = NodeId::new(1).unwrap();
    let scaling = cia402::Scaling::new(4096.0, 50.0, 0.2, cia402::VelocityUnit::Rpm).unwrap();
    let tpdo1 = Tpdo1 {
        statusword: 0x0237,
        position_inc: 4096,
    }
    .encode(node);
    let tpdo2 = Tpdo2 {
        velocity_raw: 3000,
        torque_pm: 100,
    }
    .encode(node);
    let emcy = Emcy {
        code: 0x4210,
        register: 9,
        vendor: [0; 5],
    }
    .encode(node);
    let mut enabler = Enabler::new(Target::Enabled);
    let before = allocations();
    let mut sum = 0.0;
    for k in 0..1000 {
        let tau = f64::from(k) * 0.01;
        let f = ak.encode_command(&MitCommand::torque(tau)).unwrap();
        sum += f.len() as f64;
        let r = ak.decode_reply(&reply).unwrap().unwrap();
        sum += r.torque_nm + r.position_rad;
        assert!(ak.encode_command(&MitCommand::torque(f64::NAN)).is_err());

        let t1 = Tpdo1::decode(&tpdo1).unwrap();
        let t2 = Tpdo2::decode(&tpdo2).unwrap();
        let cw = enabler.step(t1.statusword);
        let pm = scaling.target_torque_pm(tau, 1500).unwrap();
        let out = cia402::rpdo1(node, cw, pm);
        sum += out.len() as f64 + cia402::sync().len() as f64;
        sum += scaling.position_rad(t1.position_inc) + scaling.velocity_rad_s(t2.velocity_raw);
        sum += scaling.torque_nm(t2.torque_pm);
        sum += f64::from(Emcy::decode(&emcy).unwrap().code);
    }
    assert_eq!(
        allocations() - before,
        0,
        "allocations in the per-tick codec calls"
    );
    assert!(sum.is_finite());
}

/// A bus that keeps what the drive layer sends.
struct Capture(Vec<Frame>);

impl ccp::can::Bus for Capture {
    fn receive(&mut self, _: u64, _: &mut [Frame]) -> Result<usize, ccp::can::BusError> {
        Ok(0)
    }
    fn send(&mut self, _: u64, f: &Frame) -> Result<(), ccp::can::BusError> {
        self.0.push(*f);
        Ok(())
    }
}

/// AK `mode: "drive-pd"` through the drive layer (`drive::host`): TMotorCANControl decodes the
/// frames our host sends for the controller's command and reference, and finds p_des, v_des
/// mapped to the drive (inverted, zero offset), the configured gains scaled by the soft start,
/// and t_ff = the command less the drive's PD on the host's reading.
#[test]
fn ak_drive_pd_commands_decode_in_tmotorcancontrol_as_the_split_of_the_hosts_law() {
    use ccp::can::protocol::{Command, Joint, Message, Mode};
    use ccp::can::{AliveCounter, Bus, DriveReference};
    use ccp::drive::host::{DriveBus, DriveKind};
    use ccp::drive::plan::DriveEntry;

    let entry = DriveEntry {
        mode: "drive-pd".into(),
        invert: true,
        zero_offset_rad: 0.1,
        drive_kp: 300.0,
        drive_kd: 5.0,
        ..DriveEntry::uniform(DriveKind::AkMit, 0)
    };
    let plan = entry.plan("drives.knee", 1000.0, 0.02).unwrap();
    let mut bus = DriveBus::new(Capture(Vec::new()), &[plan]).unwrap();
    // (y, ẏ, θ_e, θ̇_e, scale, τ): torques on the node protocol's 0.01 N·m grid.
    let cases = [
        (0.40, 1.5, 0.35, 1.2, 1.0, 12.34),
        (-0.20, -0.8, -0.25, -0.5, 1.0, -7.5),
        (1.10, 0.0, 1.00, 0.3, 0.5, 20.0),
        (0.00, 2.0, 0.05, 1.9, 0.25, 0.0),
    ];
    let mut counter = AliveCounter::new(0).unwrap();
    for (k, &(y, dy, th, dth, scale, tau)) in cases.iter().enumerate() {
        let now = k as u64 * 1_000_000;
        let r = DriveReference {
            angle_rad: y,
            velocity_rad_s: dy,
            measured_angle_rad: th,
            measured_velocity_rad_s: dth,
            scale,
            torque_limit_nm: 60.0,
        };
        bus.reference(now, 0, &r);
        counter = counter.next();
        let cmd = Message::Command(Command {
            joint: Joint::new(0).unwrap(),
            mode: Mode::Torque,
            torque_nm: tau,
        });
        bus.send(now, &cmd.encode(counter).unwrap().frame).unwrap();
    }
    // A command without this tick's reference is torque only.
    counter = counter.next();
    let cmd = Message::Command(Command {
        joint: Joint::new(0).unwrap(),
        mode: Mode::Torque,
        torque_nm: 3.0,
    });
    bus.send(99_000_000, &cmd.encode(counter).unwrap().frame)
        .unwrap();
    let sent = bus.inner().0.clone();
    assert_eq!(sent.len(), cases.len() + 1);

    let m = AkModelTable::shipped().get("AK10-9").unwrap().clone();
    let manual_ranges = json!({
        "P_min": -m.position_rad, "P_max": m.position_rad,
        "V_min": -m.velocity_rad_s, "V_max": m.velocity_rad_s,
        "T_min": -m.torque_nm, "T_max": m.torque_nm,
        "Kp_min": 0.0, "Kp_max": m.kp_max, "Kd_min": 0.0, "Kd_max": m.kd_max,
    });
    // Expected values, independently of `control::lowlevel`: the drive's law kp·(p_des − p)
    // + kd·(v_des − v) + t_ff at the host's reading, in drive coordinates, is −τ.
    let mut want: Vec<[f64; 5]> = cases
        .iter()
        .map(|&(y, dy, th, dth, s, tau)| {
            let (kp, kd) = (300.0 * s, 5.0 * s);
            let ff = tau - kp * (y - th) - kd * (dy - dth);
            [-(y + 0.1), -dy, kp, kd, -ff]
        })
        .collect();
    want.push([0.0, 0.0, 0.0, 0.0, -3.0]);
    let cases_json: Vec<Value> = sent
        .iter()
        .zip(&want)
        .map(|(f, w)| {
            assert_eq!(f.can_id(), 1);
            json!({"can_id": 1, "p": w[0], "v": w[1], "kp": w[2], "kd": w[3], "t": w[4],
                   "frame": hex(f.bytes())})
        })
        .collect();
    let out = peer(
        "ak_mit_peer.py",
        &json!({"model": "AK10-9", "manual_ranges": manual_ranges, "commands": cases_json,
                "replies": []}),
    );
    let r = *AkCodec::new(1, m.ranges(), Firmware::Torque)
        .unwrap()
        .ranges();
    let lsb = [
        r.position_rad.lsb(16),
        r.velocity_rad_s.lsb(12),
        r.kp.lsb(12),
        r.kd.lsb(12),
        r.torque.lsb(12),
    ];
    for (i, (o, w)) in out["commands"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&want)
        .enumerate()
    {
        // Our integers are the manual's for the expected floats (within one LSB: the
        // expected floats are computed in another order).
        for (j, k) in ["p", "v", "kp", "kd", "t"].into_iter().enumerate() {
            let got = o["decoded"][k].as_f64().unwrap();
            assert!(
                (got - w[j]).abs() <= lsb[j] * 1.01,
                "case {i}: {k} decoded {got}, expected {} (LSB {})",
                w[j],
                lsb[j]
            );
        }
    }

    // A reference outside the model's position range is a fault: exit motor mode, once.
    let mut bus = DriveBus::new(Capture(Vec::new()), &[plan]).unwrap();
    let r = DriveReference {
        angle_rad: 20.0,
        scale: 1.0,
        torque_limit_nm: 60.0,
        ..DriveReference::default()
    };
    bus.reference(0, 0, &r);
    let cmd = Message::Command(Command {
        joint: Joint::new(0).unwrap(),
        mode: Mode::Torque,
        torque_nm: 1.0,
    });
    bus.send(0, &cmd.encode(AliveCounter::new(1).unwrap()).unwrap().frame)
        .unwrap();
    let codec = AkCodec::new(1, m.ranges(), Firmware::Torque).unwrap();
    assert_eq!(bus.inner().0, vec![codec.exit_motor_mode()]);
    assert!(
        matches!(
            bus.fault(0),
            Some(ccp::drive::host::DriveFault::ReferenceOutOfRange { .. })
        ),
        "{:?}",
        bus.fault(0)
    );
}

/// AK `drive-pd` with one bus per leg: the controller's reference for a platform joint
/// reaches the drive at that joint's place in its bus's map (`can::split::SplitBus` to the
/// right leg's `DriveBus::with_joints`), so the right knee's command is the drive-PD frame the
/// same reference and torque give on one bus, and not a torque-only one.
#[test]
fn ak_drive_pd_reference_reaches_its_joints_drive_on_one_bus_per_leg() {
    use ccp::can::protocol::{Command, Joint, Message, Mode};
    use ccp::can::split::SplitBus;
    use ccp::can::{AliveCounter, Bus, DriveReference};
    use ccp::drive::host::{DriveBus, DriveKind};
    use ccp::drive::plan::DriveEntry;

    let plan = |j: usize, mode: &str| {
        DriveEntry {
            mode: mode.into(),
            drive_kp: 300.0,
            drive_kd: 5.0,
            ..DriveEntry::uniform(DriveKind::AkMit, j)
        }
        .plan("drives.knee", 1000.0, 0.02)
        .unwrap()
    };
    let r = DriveReference {
        angle_rad: 0.4,
        velocity_rad_s: 1.5,
        measured_angle_rad: 0.35,
        measured_velocity_rad_s: 1.2,
        scale: 1.0,
        torque_limit_nm: 60.0,
    };
    let drive = |bus: &mut dyn Bus, joint: u8| {
        bus.reference(0, usize::from(joint), &r);
        let cmd = Message::Command(Command {
            joint: Joint::new(joint).unwrap(),
            mode: Mode::Torque,
            torque_nm: 12.34,
        });
        let counter = AliveCounter::new(0).unwrap().next();
        bus.send(0, &cmd.encode(counter).unwrap().frame).unwrap();
    };
    // One bus: joint 1 (drive id 2) in drive-pd, and in torque mode for contrast.
    let mut one = DriveBus::new(
        Capture(Vec::new()),
        &[plan(0, "drive-pd"), plan(1, "drive-pd")],
    )
    .unwrap();
    drive(&mut one, 1);
    let want = one.inner().0.clone();
    let mut torque =
        DriveBus::new(Capture(Vec::new()), &[plan(0, "torque"), plan(1, "torque")]).unwrap();
    drive(&mut torque, 1);
    assert_eq!(want.len(), 1);
    assert_ne!(
        want[0].bytes(),
        torque.inner().0[0].bytes(),
        "drive-pd frame = torque frame"
    );

    // One bus per leg: the right leg's joints 2, 3 on drive ids 1, 2.
    let leg = |joints: &[usize]| {
        DriveBus::new(
            Capture(Vec::new()),
            &[plan(0, "drive-pd"), plan(1, "drive-pd")],
        )
        .unwrap()
        .with_joints(joints)
        .unwrap()
    };
    let mut split = SplitBus::new(
        vec![
            ("left".to_string(), leg(&[0, 1]), vec![0, 1]),
            ("right".to_string(), leg(&[2, 3]), vec![2, 3]),
        ],
        4,
    )
    .unwrap();
    drive(&mut split, 3);
    let sent: Vec<(String, Vec<Frame>)> = split
        .buses()
        .map(|(name, b)| (name.to_string(), b.inner().0.clone()))
        .collect();
    assert!(sent[0].1.is_empty(), "the left bus got {:?}", sent[0].1);
    assert_eq!(sent[1].1.len(), 1);
    assert_eq!(sent[1].1[0].can_id(), 2);
    assert_eq!(sent[1].1[0].bytes(), want[0].bytes());
}
