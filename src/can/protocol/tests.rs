//! Unit tests of the protocol: ids, codes, saturation, errors and the totality of decode.

use super::*;
use rand::{Rng, SeedableRng};

/// The message kinds built from the pieces, to check [`MessageKind::ALL`] against.
fn all_kinds() -> Vec<MessageKind> {
    let joints = (0..MAX_JOINTS).filter_map(Joint::new);
    let mut kinds = vec![MessageKind::EStop];
    kinds.extend(joints.clone().map(MessageKind::Command));
    kinds.extend(joints.clone().map(MessageKind::State));
    kinds.extend(joints.map(MessageKind::Diagnostic));
    kinds.extend([Foot::Left, Foot::Right].map(MessageKind::GaitEvent));
    kinds.extend(
        (0..=255)
            .filter_map(Node::from_code)
            .map(MessageKind::Heartbeat),
    );
    kinds
}

fn state(angle_rad: f64) -> State {
    State {
        joint: Joint::RIGHT_KNEE,
        angle_rad,
        velocity_rad_s: -1.5,
        pilot_angle_rad: 0.25,
        flags: StatusFlags::CALIBRATED.with(StatusFlags::LIMIT),
    }
}

/// A frame with a valid E2E header around arbitrary content.
fn protected(id: u16, mut data: Vec<u8>) -> Frame {
    e2e::protect(&mut data, id, AliveCounter::ZERO).unwrap();
    Frame::new(id, &data).unwrap()
}

#[test]
fn ids_and_kinds_correspond() {
    let kinds = all_kinds();
    assert_eq!(kinds, MessageKind::ALL);
    assert!(kinds.windows(2).all(|w| w[0].can_id() < w[1].can_id()));
    for k in &kinds {
        assert_eq!(MessageKind::from_id(k.can_id()), Some(*k), "{k:?}");
    }
    let used: Vec<u16> = kinds.iter().map(|k| k.can_id()).collect();
    for id in 0..=0x7FF {
        assert_eq!(
            MessageKind::from_id(id).is_some(),
            used.contains(&id),
            "0x{id:03X}"
        );
    }
    assert_eq!(
        MessageKind::Heartbeat(Node::Shoe(Foot::Right)).can_id(),
        0x721
    );
    assert_eq!(MessageKind::State(Joint::KNEE).can_id(), 0x180);
}

#[test]
fn node_codes_round_trip() {
    for code in 0..=255u8 {
        if let Some(n) = Node::from_code(code) {
            assert_eq!(n.code(), code);
        }
    }
    assert_eq!(Node::Joint(Joint::LEFT_KNEE).code(), 0x11);
    assert!(Joint::new(MAX_JOINTS).is_none());
}

#[test]
fn out_of_range_values_saturate_and_are_counted() {
    let e = state(4.0).encode(AliveCounter::ZERO).unwrap();
    assert_eq!(e.saturated, 1);
    let Ok(Message::State(s)) = decode(&e.frame) else {
        panic!("a saturated frame still decodes")
    };
    assert!((s.angle_rad - 3.2767).abs() < 1e-12, "{}", s.angle_rad);
    let mut both = state(-10.0);
    both.velocity_rad_s = 1e9;
    assert_eq!(both.encode(AliveCounter::ZERO).unwrap().saturated, 2);
    assert_eq!(
        state(3.2767).encode(AliveCounter::ZERO).unwrap().saturated,
        0
    );
}

#[test]
fn non_finite_values_are_refused_by_name() {
    let err = state(f64::NAN).encode(AliveCounter::ZERO).unwrap_err();
    assert!(matches!(
        err,
        EncodeError::NotFinite {
            signal: "angle_rad",
            ..
        }
    ));
    assert_eq!(err.to_string(), "State: angle_rad must be finite, got NaN");
    let c = Command {
        joint: Joint::KNEE,
        mode: Mode::Torque,
        torque_nm: f64::INFINITY,
    };
    assert!(Message::Command(c).encode(AliveCounter::ZERO).is_err());
}

#[test]
fn decode_names_what_is_wrong() {
    let good = state(0.5).encode(AliveCounter::ZERO).unwrap().frame;
    assert!(decode(&good).is_ok());
    assert_eq!(
        decode(&Frame::new(0x184, good.bytes()).unwrap()),
        Err(DecodeError::UnknownId(0x184))
    );
    let short = Frame::new(0x183, &good.bytes()[..6]).unwrap();
    let err = decode(&short).unwrap_err();
    assert_eq!(err.to_string(), "State (id 0x183): dlc 6, expected 8");
    let mut flipped = good.bytes().to_vec();
    flipped[5] ^= 0x01;
    let err = decode(&Frame::new(0x183, &flipped).unwrap()).unwrap_err();
    assert!(
        matches!(err, DecodeError::BadCrc { id: 0x183, .. }),
        "{err}"
    );
    let bad_mode = protected(0x100, vec![0, 0x30, 0, 0]);
    assert_eq!(
        decode(&bad_mode),
        Err(DecodeError::BadValue {
            id: 0x100,
            message: "Command",
            field: "mode",
            value: 3
        })
    );
}

#[test]
fn another_id_fails_the_e2e_check() {
    // The same bytes on the wrong joint's id must not be taken for that joint's state.
    let f = state(0.5).encode(AliveCounter::ZERO).unwrap().frame;
    let moved = Frame::new(0x182, f.bytes()).unwrap();
    assert!(matches!(decode(&moved), Err(DecodeError::BadCrc { .. })));
}

#[test]
fn an_estop_acts_whatever_its_content() {
    let f = protected(ESTOP_ID, vec![0, 0xF0, 0x99, 0xEE]);
    let Ok(Message::EStop(e)) = decode(&f) else {
        panic!("an e-stop with unknown source and reason must decode")
    };
    assert_eq!((e.source_node, e.reason), (0x99, EStopReason::Other(0xEE)));
    assert_eq!(EStopReason::from_code(4), EStopReason::CommLoss);
}

#[test]
fn decode_is_total_on_arbitrary_frames() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for id in 0..=0x7FFu16 {
        for dlc in 0..=MAX_DLC {
            let mut data = [0u8; MAX_DLC];
            rng.fill(&mut data[..]);
            let raw = Frame::new(id, &data[..dlc]).unwrap();
            let _ = decode(&raw);
            if dlc >= 2 {
                // Also with a valid E2E header, so that the field readers run.
                let _ = decode(&protected(id, data[..dlc].to_vec()));
            }
        }
    }
}

#[test]
fn enumeration_codes_round_trip_and_stop_at_the_last() {
    for code in 0..=15u8 {
        assert_eq!(
            Mode::from_code(code).map(Mode::code),
            (code < 3).then_some(code)
        );
        let kind = GaitEventKind::from_code(code).map(GaitEventKind::code);
        assert_eq!(kind, (code < 2).then_some(code));
        let state = NodeState::from_code(code).map(NodeState::code);
        assert_eq!(state, (code < 4).then_some(code));
    }
    for code in 0..=255u8 {
        assert_eq!(EStopReason::from_code(code).code(), code);
    }
    assert_eq!(StatusFlags::from_bits(0xFF).bits(), 0x0F);
}
