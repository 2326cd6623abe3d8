//! A recorded walk: what replay learning (`learn::replay`, `ccp learn-ccp --mode replay`) takes
//! from a session — the platform and configuration it ran with, the pilot's motion as the strap
//! inclinometers measured it, the left heel strikes, and the primitives it ran.
//!
//! Ticks are logged joint by joint; a tick's time is taken once, from joint 0, and a tick
//! counts only once every joint's record of it has come, so a truncated tail (a killed run's
//! session) yields whole ticks. The cut itself is returned, for the caller to report.

use super::{attachment, records, Decoded, Foot, GaitEventKind, ReadError, Record, Summary};
use crate::config::RunConfig;
use crate::dmp::Dmp;
use crate::platform::Platform;

/// The motion a session recorded, and how it was recorded.
#[derive(Debug)]
pub struct RecordedWalk {
    /// The platform (from the session's joints).
    pub platform: Platform,
    /// The session's joint names.
    pub joints: Vec<String>,
    /// The run configuration it ran with.
    pub config: RunConfig,
    /// Tick times, s.
    pub t_s: Vec<f64>,
    /// Per joint, the pilot's angle as the inclinometer measured it (θ_h), rad, per tick.
    pub theta_h: Vec<Vec<f64>>,
    /// The left foot's heel strikes, s.
    pub left_strikes_s: Vec<f64>,
    /// Where a truncated session was cut (the ticks before it are used).
    pub truncation: Option<ReadError>,
}

/// A session that does not hold a walk replay can use.
#[derive(Debug, thiserror::Error)]
pub enum WalkError {
    /// The file is not a readable session.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// Its joints are neither platform's.
    #[error("replay drives the knee platform (joint `knee`) or the exoskeleton (joints {}); the session's joints are {joints:?}", Platform::Exoskeleton.joint_names().join(", "))]
    Platform {
        /// The session's joints.
        joints: Vec<String>,
    },
    /// Its joint states are rounded (`--encoding protobuf-block-f32`): a replay of them would
    /// not be the run's walk.
    #[error(
        "its joint states are f32 (channel {topic}, schema {schema}: recorded with `run --encoding \
         protobuf-block-f32`, about 7 significant digits), and replay needs the inclinometer angles \
         bit for bit; record the walk with `--encoding protobuf` (the default) or `protobuf-block`"
    )]
    Rounded {
        /// The first rounded channel.
        topic: String,
        /// Its schema.
        schema: String,
    },
    /// No configuration in the metadata.
    #[error("no run configuration in the session's metadata")]
    NoConfig,
    /// The configuration does not parse.
    #[error("its configuration: {0}")]
    Config(#[source] crate::config::ConfigError),
    /// No model attachment.
    #[error("no model.ron attachment (the DMP it ran)")]
    NoModel,
    /// The model attachment is not text.
    #[error("its model.ron is not UTF-8")]
    ModelText,
    /// The model does not parse, or a primitive of it is invalid.
    #[error("its model.ron: {0}")]
    Model(#[source] crate::model::ModelError),
    /// The model lacks a joint's primitive.
    #[error("its model.ron: {0}")]
    MissingPrimitive(#[source] crate::platform::MissingPrimitive),
}

/// Reads the walk of a session (the readable part of a truncated one).
pub fn read(bytes: &[u8]) -> Result<RecordedWalk, WalkError> {
    let (summary, truncation) = Summary::from_readable_bytes(bytes)?;
    if let Some(c) = summary.channels.iter().find(|c| {
        super::schema::by_name(&c.schema).and_then(super::schema::block_precision)
            == Some(super::block::Precision::F32)
    }) {
        return Err(WalkError::Rounded {
            topic: c.topic.clone(),
            schema: c.schema.clone(),
        });
    }
    let platform =
        Platform::of_joint_names(&summary.joints).ok_or_else(|| WalkError::Platform {
            joints: summary.joints.clone(),
        })?;
    let config = summary
        .metadata
        .get(super::METADATA_NAME)
        .and_then(|m| m.get("config_ron"))
        .ok_or(WalkError::NoConfig)?;
    let config = RunConfig::parse(config).map_err(WalkError::Config)?;
    let n = platform.joints().len();
    let (mut t_s, mut theta_h, mut strikes) = (Vec::new(), vec![Vec::new(); n], Vec::new());
    let mut pending = vec![0usize; n];
    for item in records(bytes) {
        let Ok(item) = item else { break };
        match item {
            Decoded::Record(Record::JointState(s)) if (s.joint as usize) < n => {
                let j = s.joint as usize;
                if j == 0 {
                    t_s.push(s.t_ns as f64 * 1e-9);
                }
                theta_h[j].push(s.theta_h_meas_rad);
                pending[j] += 1;
            }
            Decoded::Record(Record::GaitEvent(e))
                if e.kind == GaitEventKind::HeelStrike && e.foot == Foot::Left =>
            {
                strikes.push(e.t_ns as f64 * 1e-9)
            }
            _ => {}
        }
    }
    let ticks = pending.iter().copied().min().unwrap_or(0);
    t_s.truncate(ticks);
    theta_h.iter_mut().for_each(|v| v.truncate(ticks));
    Ok(RecordedWalk {
        platform,
        joints: summary.joints,
        config,
        t_s,
        theta_h,
        left_strikes_s: strikes,
        truncation,
    })
}

/// The primitive each joint of `platform` ran, from the session's `model.ron` attachment.
pub fn primitives(bytes: &[u8], platform: Platform) -> Result<Vec<Dmp>, WalkError> {
    let model = attachment(bytes, "model.ron")?.ok_or(WalkError::NoModel)?;
    let text = String::from_utf8(model).map_err(|_| WalkError::ModelText)?;
    let m = crate::model::ModelFile::parse(&text).map_err(WalkError::Model)?;
    let prims = m.primitives().map_err(WalkError::Model)?;
    platform
        .pick_models(&prims)
        .map_err(WalkError::MissingPrimitive)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::{GaitEvent, Header, JointState, Output, SessionWriter, WriterOptions};
    use std::sync::{Arc, Mutex};

    #[derive(Clone, Default)]
    struct Buf(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Buf {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn state(tick: u64, joint: u8) -> JointState {
        JointState {
            t_ns: tick * 1_000_000,
            seq: tick,
            joint,
            cycle: 0,
            phase: 1.0,
            theta_e_rad: 0.0,
            dtheta_e_rad_s: 0.0,
            theta_h_meas_rad: 0.001 * tick as f64 + joint as f64,
            dtheta_h_meas_rad_s: 0.0,
            y_rad: 0.0,
            dy_rad_s: 0.0,
            coupling: 0.0,
            torque_cmd_nm: 0.0,
            torque_interaction_nm: None,
            cost: 0.0,
        }
    }

    /// A session of `joints` with `ticks` ticks, a left heel strike every 100, and the last
    /// tick's joints after the first left out (a cut tail).
    fn session(joints: &[&str], config: &str, ticks: u64) -> Vec<u8> {
        let buf = Buf::default();
        let (w, mut sink) = SessionWriter::create(
            &Header::new(joints, config),
            Output::Stream(Box::new(buf.clone())),
            WriterOptions::default(),
        )
        .unwrap();
        for k in 0..ticks {
            let n = if k + 1 == ticks { 1 } else { joints.len() };
            for j in 0..n {
                assert!(sink.push_or_wait(Record::JointState(state(k, j as u8))));
            }
            if k % 100 == 50 {
                assert!(sink.push_or_wait(Record::GaitEvent(GaitEvent {
                    t_ns: k * 1_000_000,
                    foot: Foot::Left,
                    kind: GaitEventKind::HeelStrike,
                    cycle: (k / 100) as u32,
                })));
            }
        }
        w.finish().unwrap();
        let bytes = buf.0.lock().unwrap().clone();
        bytes
    }

    #[test]
    fn a_walk_holds_whole_ticks_per_joint_and_the_left_heel_strikes() {
        let exo = Platform::Exoskeleton.joint_names();
        let w = read(&session(&exo, "()", 301)).unwrap();
        assert_eq!(w.platform, Platform::Exoskeleton);
        assert_eq!(w.t_s.len(), 300, "the cut last tick is left out");
        assert!(w.theta_h.iter().all(|v| v.len() == 300));
        assert_eq!(w.theta_h[2][10], 2.0 + 0.010);
        let want = [50_000_000u64, 150_000_000, 250_000_000].map(|t| t as f64 * 1e-9);
        assert_eq!(w.left_strikes_s, want);
        assert_eq!(w.config, RunConfig::default());
        assert!(w.truncation.is_none());
    }

    #[test]
    fn a_session_of_other_joints_or_without_its_configuration_is_named() {
        let e = read(&session(&["ankle"], "()", 10)).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("the session's joints are [\"ankle\"]"),
            "{e}"
        );
        let e = read(&session(&["knee"], "(rate_hz: -1.0", 10)).unwrap_err();
        assert!(matches!(e, WalkError::Config(_)), "{e}");
        let e = primitives(&session(&["knee"], "()", 10), Platform::Knee).unwrap_err();
        assert_eq!(e.to_string(), "no model.ron attachment (the DMP it ran)");
    }
}
