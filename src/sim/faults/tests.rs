use super::*;

fn spec(at_s: f64, fault: Fault) -> FaultSpec {
    FaultSpec { at_s, fault }
}

#[test]
fn each_fault_acts_from_its_time() {
    let specs = [
        spec(
            1.0,
            Fault::Silence {
                joint: 0,
                duration_s: 0.5,
            },
        ),
        spec(
            2.0,
            Fault::CorruptCrc {
                joint: 1,
                frames: 2,
            },
        ),
        spec(3.0, Fault::EStop { node: 0x10 }),
        spec(
            4.0,
            Fault::Inclinometer {
                joint: 0,
                value_rad: 3.5,
            },
        ),
    ];
    let mut f = Faults::new(&specs, 1);
    assert!(!f.silent(0, 0.99) && f.silent(0, 1.0) && f.silent(0, 1.49) && !f.silent(0, 1.5));
    assert!(!f.silent(1, 1.2));
    assert!(!f.corrupt(1, 1.9));
    assert!(f.corrupt(1, 2.0) && f.corrupt(1, 2.001) && !f.corrupt(1, 2.002));
    assert_eq!(f.estop(2.9), None);
    assert_eq!(f.estop(3.0), Some(0x10));
    assert_eq!(f.estop(3.1), None, "once");
    assert_eq!(f.inclinometer(0, 3.9), None);
    assert_eq!(f.inclinometer(0, 4.0), Some(3.5));
    assert!(specs[0].validate(0, 1).is_ok());
    assert!(specs[1]
        .validate(1, 1)
        .unwrap_err()
        .to_string()
        .contains("joint 1, but the plant has 1"));
}

fn losses(seed: u64, probability: f64, n: u64) -> Vec<bool> {
    let s = [spec(
        0.0,
        Fault::FrameLoss {
            joint: None,
            probability,
            duration_s: 1000.0,
        },
    )];
    let mut f = Faults::new(&s, seed);
    (0..n)
        .map(|k| f.link(Some(0), k * 1_000_000) == Link::Lost)
        .collect()
}

#[test]
fn frame_loss_has_its_rate_and_is_the_same_for_the_same_seed() {
    for p in [0.01, 0.1, 0.5] {
        let n = 100_000;
        let lost = losses(7, p, n).iter().filter(|&&l| l).count() as f64;
        // Binomial: 4 SD either side.
        let sd = (n as f64 * p * (1.0 - p)).sqrt();
        assert!((lost - n as f64 * p).abs() < 4.0 * sd, "{p}: {lost}");
    }
    assert_eq!(losses(3, 0.1, 1000), losses(3, 0.1, 1000));
    assert_ne!(losses(3, 0.1, 1000), losses(4, 0.1, 1000));
}

#[test]
fn loss_and_delay_act_on_their_sender_and_window_only() {
    let s = [
        spec(
            1.0,
            Fault::LossBurst {
                joint: Some(1),
                frames: 3,
            },
        ),
        spec(
            2.0,
            Fault::Delay {
                joint: Some(0),
                delay_s: 0.005,
                jitter_s: 0.002,
                duration_s: 0.01,
            },
        ),
    ];
    let mut f = Faults::new(&s, 1);
    let ms = 1_000_000;
    assert_eq!(f.link(Some(1), 999 * ms), Link::Arrives(999 * ms));
    for k in 0..3 {
        assert_eq!(f.link(Some(1), (1000 + k) * ms), Link::Lost);
        assert_eq!(
            f.link(Some(0), (1000 + k) * ms),
            Link::Arrives((1000 + k) * ms)
        );
    }
    assert_eq!(f.link(Some(1), 1003 * ms), Link::Arrives(1003 * ms));
    let mut last = 0;
    for k in 2000..2010 {
        let Link::Arrives(at) = f.link(Some(0), k * ms) else {
            panic!("delayed, not lost")
        };
        assert!(
            at >= k * ms + 5 * ms && at < k * ms + 7 * ms && at >= last,
            "{k}: {at}"
        );
        last = at;
        // Another sender is not delayed.
        assert_eq!(f.link(None, k * ms), Link::Arrives(k * ms));
    }
    // After the window the node's frames keep their order behind the delayed ones.
    assert!(matches!(f.link(Some(0), 2010 * ms), Link::Arrives(at) if at >= last));
    assert_eq!(f.link(Some(0), 2020 * ms), Link::Arrives(2020 * ms));
    assert_eq!(
        f.injected(),
        Injected {
            lost: 3,
            delayed: 10,
            ..Injected::default()
        }
    );
}

#[test]
fn every_flipped_bit_of_a_state_frame_fails_the_e2e_check() {
    use crate::can::protocol::{self, Joint, Message, State, StatusFlags};
    let state = Message::State(State {
        joint: Joint::new(0).unwrap(),
        angle_rad: 0.4,
        velocity_rad_s: -1.2,
        pilot_angle_rad: 0.5,
        flags: StatusFlags::CALIBRATED,
    });
    let enc = state
        .encode(crate::can::AliveCounter::new(3).unwrap())
        .unwrap();
    let n = enc.frame.len();
    for bit in 8..8 * n {
        let mut d = [0u8; 8];
        d[..n].copy_from_slice(enc.frame.bytes());
        d[bit / 8] ^= 1 << (bit % 8);
        let f = crate::can::Frame::new(enc.frame.can_id(), &d[..n]).unwrap();
        assert!(protocol::decode(&f).is_err(), "bit {bit}");
    }
    let s = [spec(
        0.0,
        Fault::BitFlip {
            joint: 0,
            frames: 200,
        },
    )];
    let mut f = Faults::new(&s, 5);
    let bits: Vec<usize> = (0..200).filter_map(|_| f.bit_flip(0, 0.0, 8)).collect();
    assert_eq!(bits.len(), 200);
    assert!(bits.iter().all(|b| (8..64).contains(b)));
    assert!(f.bit_flip(0, 0.0, 8).is_none(), "only `frames` frames");
}

#[test]
fn sensor_faults_hold_add_noise_or_read_nan() {
    let s = [
        spec(
            1.0,
            Fault::Stuck {
                joint: 0,
                sensor: Sensor::Encoder,
            },
        ),
        spec(
            1.0,
            Fault::NoisySensor {
                joint: 0,
                sensor: Sensor::Inclinometer,
                sd_rad: 0.1,
            },
        ),
        spec(
            1.0,
            Fault::NanSensor {
                joint: 1,
                sensor: Sensor::Inclinometer,
            },
        ),
    ];
    let mut f = Faults::new(&s, 2);
    assert_eq!(f.sensor(0, Sensor::Encoder, 0.5, 0.3), 0.3);
    assert_eq!(f.sensor(0, Sensor::Encoder, 1.0, 0.4), 0.4);
    assert_eq!(f.sensor(0, Sensor::Encoder, 1.5, 0.9), 0.4, "stuck");
    let xs: Vec<f64> = (0..20_000)
        .map(|_| f.sensor(0, Sensor::Inclinometer, 2.0, 0.0))
        .collect();
    let sd = crate::numeric::variance(&xs).sqrt();
    assert!((sd - 0.1).abs() < 0.003, "{sd}");
    assert!(f.sensor(1, Sensor::Inclinometer, 1.0, 0.2).is_nan());
    assert_eq!(f.sensor(1, Sensor::Encoder, 1.0, 0.2), 0.2);
}

#[test]
fn validation_names_the_fault_field_and_value() {
    let bad = [
        (
            Fault::FrameLoss {
                joint: None,
                probability: 1.5,
                duration_s: 1.0,
            },
            "faults[0]: FrameLoss.probability must be in [0, 1], got 1.5",
        ),
        (
            Fault::FrameLoss {
                joint: None,
                probability: f64::NAN,
                duration_s: 1.0,
            },
            "FrameLoss.probability must be in [0, 1], got NaN",
        ),
        (
            Fault::LossBurst {
                joint: Some(0),
                frames: 0,
            },
            "faults[0]: LossBurst.frames must be at least 1",
        ),
        (
            Fault::Delay {
                joint: None,
                delay_s: 0.09,
                jitter_s: 0.02,
                duration_s: 1.0,
            },
            "with a sum of at most 0.1 s",
        ),
        (
            Fault::Reorder {
                joint: 0,
                duration_s: 0.0,
            },
            "Reorder.duration_s must be a finite number > 0, got 0",
        ),
        (
            Fault::NoisySensor {
                joint: 0,
                sensor: Sensor::Encoder,
                sd_rad: -1.0,
            },
            "NoisySensor.sd_rad must be a finite number > 0, got -1",
        ),
        (
            Fault::Inclinometer {
                joint: 0,
                value_rad: f64::NAN,
            },
            "a NaN reading is NanSensor",
        ),
        (
            Fault::BitFlip {
                joint: 3,
                frames: 1,
            },
            "faults[0]: joint 3, but the plant has 1 joint(s)",
        ),
        (
            Fault::FrameLoss {
                joint: Some(1),
                probability: 0.1,
                duration_s: 1.0,
            },
            "faults[0]: joint 1, but the plant has 1 joint(s)",
        ),
    ];
    for (fault, needle) in bad {
        let e = spec(0.0, fault).validate(0, 1).unwrap_err().to_string();
        assert!(e.contains(needle), "{e}");
    }
}
