//! What the report needs of one session, computed in one pass over its records and kept small:
//! per joint and gait cycle the interaction torque (physical and eq 6), the trajectory nMSE
//! against the pilot's true motion, the learning records, whether and where the run entered the
//! safe state, and decimated time series for the figures.
//!
//! # Metrics
//! - **Physical interaction torque**: |τ_strap|, the simulated strap's torque on the joint
//!   (`torque_interaction_nm`), per tick; per cycle its maximum and its mean over the cycle's ticks.
//! - **Eq (6) value**: |I| with I = k_p(θ_h − θ_e) + k_d(θ̇_h − θ̇_e) from the measured signals
//!   (inclinometer θ_h, encoder θ_e), as the paper computed its "interaction force through (6)",
//!   with one reference impedance for every controller: the hand-set Θ's k_p and k_d
//!   ([`reference_impedance`]), so that DMP-HIL and feedback, which have no impedance model,
//!   get the same yardstick. With the paper's coupling and the hand-set Θ it is the logged
//!   `coupling` itself.
//! - **Cycles** are the joint's own gait cycles (heel strikes of its foot), numbered from 1 as in
//!   the paper; a last "cycle" shorter than [`MIN_CYCLE_TICKS`] ticks (the run's final tick
//!   landing on the next heel strike) is dropped.
//! - **A tick with a value that is not finite** (a sensor's NaN, written as null) makes its
//!   cycle's maximum and mean, and the run's mean, NaN: the cycle was not measured whole, so
//!   neither its peak nor its mean is known. It is not skipped (a maximum over the other ticks
//!   would claim a peak the cycle may not have had), and a claim judged on it does not hold
//!   (every comparison with NaN is false); `results.json` writes it as null.
//! - **Trajectory nMSE** = MSE(θ_e − θ_h) / Var(θ_h) over the whole run, θ_h the pilot's true
//!   angle (`/pilot/truth`), θ_e the encoder.
//! - **Safe state**: `/safety/event` records it (reason and time) in sessions that have the
//!   channel; for older sessions it is inferred: the latched safe state has a
//!   signature nothing else has: every joint is commanded exactly 0 N·m on every tick from the
//!   stop to the end. The reason is read back from the joint's state at that tick and the
//!   session's limits (angle or velocity; otherwise watchdog or emergency stop).

use super::ReportError;
use crate::config::RunConfig;
use crate::session::{self, Decoded, JointState, Record};
use std::collections::BTreeMap;

/// Cycles with fewer ticks are not cycles (see the module doc).
pub const MIN_CYCLE_TICKS: usize = 50;
/// Points per decimated time series (min/max pairs keep the peaks).
pub const SERIES_POINTS: usize = 1500;

/// (k_p, k_d) of the eq (6) value: the hand-set Θ of `ccp run --controller ccp`.
pub fn reference_impedance() -> (f64, f64) {
    let t = RunConfig::default().theta;
    (t.k_p, t.k_d)
}

/// One gait cycle of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleTorque {
    /// Cycle number from 1.
    pub cycle: u32,
    /// Max |physical strap torque|, N·m.
    pub max_nm: f64,
    /// Mean |physical strap torque|, N·m.
    pub mean_nm: f64,
    /// Max |I| of eq (6).
    pub eq6_max: f64,
    /// Mean |I| of eq (6).
    pub eq6_mean: f64,
}

/// Where a run entered the safe state.
#[derive(Debug, Clone, PartialEq)]
pub struct SafeStop {
    /// Time of the first tick in the safe state, s.
    pub t_s: f64,
    /// Its gait cycle (from 1) on the first joint.
    pub cycle: u32,
    /// What tripped it, as far as the session tells.
    pub reason: String,
}

/// A decimated time series of one joint: time, s, and values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Times, s.
    pub t_s: Vec<f64>,
    /// Physical strap torque, N·m.
    pub torque_nm: Vec<f64>,
    /// Eq (6) value.
    pub eq6: Vec<f64>,
    /// Encoder angle, rad.
    pub theta_e_rad: Vec<f64>,
    /// The pilot's true angle, rad (empty without `/pilot/truth`).
    pub theta_h_rad: Vec<f64>,
}

/// One noiseless evaluation of the learning schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// The joint's gait cycle it was (from 1; the warm-up cycle is 1).
    pub cycle: u32,
    /// R of eq (17).
    pub total: f64,
}

/// One joint's digest.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointDigest {
    /// Per cycle.
    pub cycles: Vec<CycleTorque>,
    /// Mean |physical torque| over all ticks, N·m.
    pub mean_nm: f64,
    /// Mean |eq (6)| over all ticks.
    pub eq6_mean: f64,
    /// Trajectory nMSE against the truth (NaN without truth).
    pub nmse: f64,
    /// Noiseless evaluations, in order.
    pub evaluations: Vec<Evaluation>,
    /// Θ after each update (not guard reverts), in order.
    pub updates: Vec<[f64; 4]>,
    /// Decimated time series.
    pub series: Series,
}

/// What the report keeps of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct Digest {
    /// The `ccp` metadata (controller, protocol, pilot, seed, …).
    pub metadata: BTreeMap<String, String>,
    /// The toolkit version that wrote it.
    pub toolkit_version: String,
    /// The configuration it ran with.
    pub config: RunConfig,
    /// Joint names.
    pub joints: Vec<String>,
    /// Per joint, in `joints` order.
    pub per_joint: Vec<JointDigest>,
    /// The safe state, if the run ended in it.
    pub safe_stop: Option<SafeStop>,
    /// The model it ran (`model.ron` attachment), if any.
    pub model: Option<crate::model::ModelFile>,
}

impl Digest {
    /// The digest of joint `name`.
    pub fn joint(&self, name: &str) -> Option<&JointDigest> {
        let i = self.joints.iter().position(|j| j == name)?;
        self.per_joint.get(i)
    }
}

/// Reads a complete session; `check` judges its `ccp` metadata before the records are read.
/// Errors are the reader's (version, truncation, schema), `check`'s, or name what the session
/// lacks.
pub fn digest(
    bytes: &[u8],
    check: impl Fn(&BTreeMap<String, String>) -> Result<(), super::error::MetadataMismatch>,
) -> Result<Digest, ReportError> {
    // One pass: the header (metadata, attachments, channels) is read with the first message,
    // and the session is judged on it before any record is used. (Reading a summary first,
    // then the model attachment, then the records read and decompressed the file three
    // times.)
    let mut items = session::records(bytes).keep_attachment("model.ron");
    let first = match items.next() {
        // Cut (or not a session) before the first message: that is the news.
        Some(Err(e)) => return Err(e.into()),
        first => first,
    };
    let toolkit_version = items.toolkit_version()?.to_string();
    let meta = items
        .metadata()
        .get(session::METADATA_NAME)
        .cloned()
        .unwrap_or_default();
    check(&meta).map_err(ReportError::Refused)?;
    let invalid = |m: String| ReportError::Invalid(m);
    let config_text = meta
        .get("config_ron")
        .ok_or_else(|| invalid("no run configuration in the session's metadata".into()))?;
    let config =
        RunConfig::parse(config_text).map_err(|e| invalid(format!("its configuration: {e}")))?;
    let model = match items.attachment() {
        Some(b) => {
            let text =
                std::str::from_utf8(b).map_err(|_| invalid("its model.ron is not UTF-8".into()))?;
            Some(
                crate::model::ModelFile::parse(text)
                    .map_err(|e| invalid(format!("its model.ron: {e}")))?,
            )
        }
        None => None,
    };
    let joints = items.joints().to_vec();
    let n = joints.len();
    let impedance = reference_impedance();
    let mut acc: Vec<Accumulator> = (0..n).map(|_| Accumulator::new(impedance)).collect();
    let mut scan = SafeScan::default();
    let mut event: Option<(u64, String)> = None;
    for item in first.into_iter().chain(items) {
        match item? {
            Decoded::Record(Record::JointState(s)) => {
                let a = acc
                    .get_mut(usize::from(s.joint))
                    .ok_or_else(|| invalid("a joint state of an unknown joint".into()))?;
                a.state(&s)?;
                scan.state(s);
            }
            Decoded::Record(Record::PilotTruth(p)) => {
                for (j, th, _) in p.entries() {
                    if let Some(a) = acc.get_mut(usize::from(j)) {
                        a.truth(p.t_ns, th);
                    }
                }
            }
            // The supervisor's own record of the safe state (sessions since /safety/event).
            Decoded::Json { topic, value, .. }
                if topic == session::schema::SAFETY_EVENT_TOPIC
                    && value["kind"] != "signal"
                    && event.is_none() =>
            {
                let t = value["t_ns"].as_u64().unwrap_or(0);
                let reason = value["reason"].as_str().unwrap_or("?").to_string();
                event = Some((t, reason));
            }
            Decoded::Json { topic, .. } if topic == session::schema::SAFETY_EVENT_TOPIC => {}
            Decoded::Json { topic, value, .. } => {
                let joint = value["joint"].as_str().unwrap_or("");
                if let Some(j) = joints.iter().position(|x| x == joint) {
                    acc[j].json(&topic, &value)?;
                }
            }
            _ => {}
        }
    }
    let inferred = scan
        .finish()
        .map(|states| safe_reason(&states, &joints, &config));
    // The logged event is the word of the supervisor; older sessions have only the inference.
    let safe_stop = match (event, inferred) {
        (Some((t_ns, reason)), inferred) => Some(SafeStop {
            t_s: t_ns as f64 * 1e-9,
            cycle: inferred.map_or(0, |i| i.cycle),
            reason,
        }),
        (None, inferred) => inferred,
    };
    let per_joint = acc.into_iter().map(Accumulator::finish).collect();
    Ok(Digest {
        metadata: meta,
        toolkit_version,
        config,
        joints,
        per_joint,
        safe_stop,
        model,
    })
}

/// Finds the trailing run of ticks in which every joint was commanded exactly 0 N·m, after a
/// tick that commanded torque: the latched safe state.
#[derive(Default)]
struct SafeScan {
    /// The states of the tick being read.
    tick: Vec<JointState>,
    /// Some tick commanded torque.
    any_torque: bool,
    /// The first tick of the trailing all-zero run.
    first_zero: Option<Vec<JointState>>,
}

impl SafeScan {
    fn state(&mut self, s: JointState) {
        if self.tick.first().is_some_and(|f| f.t_ns != s.t_ns) {
            self.close();
        }
        self.tick.push(s);
    }

    fn close(&mut self) {
        let tick = std::mem::take(&mut self.tick);
        if tick.iter().all(|s| s.torque_cmd_nm == 0.0) {
            if self.any_torque && self.first_zero.is_none() {
                self.first_zero = Some(tick);
            }
        } else {
            self.any_torque = true;
            self.first_zero = None;
        }
    }

    fn finish(mut self) -> Option<Vec<JointState>> {
        self.close();
        self.first_zero
    }
}

/// The reason of a safe stop, from the joint states of its first tick and the limits.
fn safe_reason(at: &[JointState], joints: &[String], config: &RunConfig) -> SafeStop {
    let t_ns = at.first().map_or(0, |s| s.t_ns);
    let cycle = at.first().map_or(0, |s| s.cycle + 1);
    let mut reason = "no joint beyond its limits: the watchdog or an emergency stop".to_string();
    for s in at {
        let name = joints.get(usize::from(s.joint)).map_or("?", String::as_str);
        let lim = if name.contains("hip") {
            config.hip_safety
        } else {
            config.safety
        };
        if !(s.dtheta_e_rad_s.abs() <= lim.velocity_limit_rad_s) {
            reason = format!(
                "{name}: velocity {:.2} rad/s beyond its limit {:.0} rad/s",
                s.dtheta_e_rad_s, lim.velocity_limit_rad_s
            );
            break;
        }
        if !(s.theta_e_rad >= lim.angle_min_rad && s.theta_e_rad <= lim.angle_max_rad) {
            reason = format!(
                "{name}: angle {:.1}° outside [{:.0}°, {:.0}°]",
                s.theta_e_rad.to_degrees(),
                lim.angle_min_rad.to_degrees(),
                lim.angle_max_rad.to_degrees()
            );
            break;
        }
    }
    SafeStop {
        t_s: t_ns as f64 * 1e-9,
        cycle,
        reason,
    }
}

/// Running sums of one joint.
#[derive(Default)]
struct Accumulator {
    /// (k_p, k_d) of the eq (6) value ([`reference_impedance`], built once per session).
    impedance: (f64, f64),
    cycles: Vec<(u32, CycleSums)>,
    all: CycleSums,
    /// θ_e of the ticks whose pilot truth has not come yet.
    pending: BTreeMap<u64, f64>,
    err2: f64,
    h: (f64, f64, u64),
    raw: Vec<(f64, f64, f64, f64, f64)>,
    evaluations: Vec<Evaluation>,
    rollouts: u32,
    updates: Vec<[f64; 4]>,
}

#[derive(Default, Clone, Copy)]
struct CycleSums {
    max: f64,
    sum: f64,
    eq6_max: f64,
    eq6_sum: f64,
    n: usize,
}

/// The larger of `max` and `v`, NaN once either is (`f64::max` drops a NaN argument).
fn max_or_nan(max: f64, v: f64) -> f64 {
    if max.is_nan() || v.is_nan() {
        f64::NAN
    } else {
        max.max(v)
    }
}

impl CycleSums {
    /// One tick. A NaN makes the maximum and the sum NaN (the module doc: a tick that is not
    /// finite).
    fn add(&mut self, tau: f64, i6: f64) {
        self.max = max_or_nan(self.max, tau);
        self.sum += tau;
        self.eq6_max = max_or_nan(self.eq6_max, i6);
        self.eq6_sum += i6;
        self.n += 1;
    }
}

impl Accumulator {
    fn new(impedance: (f64, f64)) -> Self {
        Self {
            impedance,
            ..Self::default()
        }
    }

    fn state(&mut self, s: &JointState) -> Result<(), ReportError> {
        let tau = s.torque_interaction_nm.ok_or_else(|| {
            ReportError::Invalid(
                "no physical strap torque (torque_interaction_nm): a field session has no ground truth"
                    .into(),
            )
        })?;
        let (kp, kd) = self.impedance;
        let i6 = kp * (s.theta_h_meas_rad - s.theta_e_rad)
            + kd * (s.dtheta_h_meas_rad_s - s.dtheta_e_rad_s);
        let cycle = s.cycle + 1;
        match self.cycles.last_mut() {
            Some((c, sums)) if *c == cycle => sums.add(tau.abs(), i6.abs()),
            _ => {
                let mut sums = CycleSums::default();
                sums.add(tau.abs(), i6.abs());
                self.cycles.push((cycle, sums));
            }
        }
        self.all.add(tau.abs(), i6.abs());
        // The pilot truth of a tick follows its joint states: pair them when it comes.
        self.raw
            .push((s.t_ns as f64 * 1e-9, tau, i6, s.theta_e_rad, f64::NAN));
        self.pending.insert(s.t_ns, s.theta_e_rad);
        Ok(())
    }

    fn truth(&mut self, t_ns: u64, theta_h: f64) {
        if let Some(theta_e) = self.pending.remove(&t_ns) {
            let e = theta_e - theta_h;
            self.err2 += e * e;
            self.h.0 += theta_h;
            self.h.1 += theta_h * theta_h;
            self.h.2 += 1;
            if let Some(last) = self.raw.last_mut() {
                if (last.0 - t_ns as f64 * 1e-9).abs() < 1e-12 {
                    last.4 = theta_h;
                }
            }
        }
    }

    fn json(&mut self, topic: &str, v: &serde_json::Value) -> Result<(), ReportError> {
        if topic == session::schema::CCP_ROLLOUT_TOPIC {
            self.rollouts += 1;
            if v["kind"] == "noiseless" {
                let total = v["total"].as_f64().ok_or_else(|| {
                    ReportError::Invalid("a /ccp/rollout record without a numeric total".into())
                })?;
                // Roll-out n ends the joint's cycle n + 1: the warm-up cycle is not logged.
                self.evaluations.push(Evaluation {
                    cycle: self.rollouts + 1,
                    total,
                });
            }
        } else if topic == session::schema::CCP_UPDATE_TOPIC && v["cause"] == "update" {
            let after: [f64; 4] =
                serde_json::from_value(v["theta_after"].clone()).map_err(|e| {
                    ReportError::Invalid(format!("a /ccp/update record's theta_after: {e}"))
                })?;
            self.updates.push(after);
        }
        Ok(())
    }

    fn finish(self) -> JointDigest {
        let cycles = self
            .cycles
            .iter()
            .filter(|(_, s)| s.n >= MIN_CYCLE_TICKS)
            .map(|(c, s)| CycleTorque {
                cycle: *c,
                max_nm: s.max,
                mean_nm: s.sum / s.n as f64,
                eq6_max: s.eq6_max,
                eq6_mean: s.eq6_sum / s.n as f64,
            })
            .collect();
        let n = self.all.n.max(1) as f64;
        let nmse = match self.h.2 {
            0 => f64::NAN,
            k => {
                let k = k as f64;
                let var = self.h.1 / k - (self.h.0 / k).powi(2);
                self.err2 / k / var
            }
        };
        JointDigest {
            cycles,
            mean_nm: self.all.sum / n,
            eq6_mean: self.all.eq6_sum / n,
            nmse,
            evaluations: self.evaluations,
            updates: self.updates,
            series: decimate(&self.raw, SERIES_POINTS),
        }
    }
}

/// Keeps, per bucket of ticks, the ticks of the torque's minimum and maximum (in time order),
/// so that the peaks survive.
fn decimate(raw: &[(f64, f64, f64, f64, f64)], points: usize) -> Series {
    let mut s = Series::default();
    let bucket = raw.len().div_ceil(points / 2).max(1);
    for chunk in raw.chunks(bucket) {
        let (mut lo, mut hi) = (0, 0);
        for (i, r) in chunk.iter().enumerate() {
            if r.1 < chunk[lo].1 {
                lo = i;
            }
            if r.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let mut picks = vec![lo, hi];
        picks.sort_unstable();
        picks.dedup();
        for i in picks {
            let r = chunk[i];
            s.t_s.push(r.0);
            s.torque_nm.push(r.1);
            s.eq6.push(r.2);
            s.theta_e_rad.push(r.3);
            if !r.4.is_nan() {
                s.theta_h_rad.push(r.4);
            }
        }
    }
    if s.theta_h_rad.len() != s.t_s.len() {
        s.theta_h_rad.clear();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sums(ticks: &[(f64, f64)]) -> CycleSums {
        let mut s = CycleSums::default();
        for &(tau, i6) in ticks {
            s.add(tau, i6);
        }
        s
    }

    #[test]
    fn a_cycle_of_finite_ticks_has_their_max_and_sum() {
        let s = sums(&[(1.0, 0.5), (3.0, 0.25), (2.0, 4.0)]);
        assert_eq!(
            (s.max, s.sum, s.eq6_max, s.eq6_sum, s.n),
            (3.0, 6.0, 4.0, 4.75, 3)
        );
    }

    #[test]
    fn a_not_finite_tick_makes_its_cycles_max_and_mean_nan_wherever_it_falls() {
        for at in 0..3 {
            let mut ticks = vec![(1.0, 1.0), (5.0, 5.0), (2.0, 2.0)];
            ticks[at].1 = f64::NAN;
            let s = sums(&ticks);
            assert!(s.eq6_max.is_nan() && s.eq6_sum.is_nan(), "NaN at tick {at}");
            // The physical torque of the same ticks is still known.
            assert_eq!((s.max, s.sum), (5.0, 8.0));
            ticks[at].0 = f64::NAN;
            let s = sums(&ticks);
            assert!(s.max.is_nan() && s.sum.is_nan(), "NaN at tick {at}");
        }
    }

    fn state(cycle: u32, t_ns: u64, theta_h: f64) -> JointState {
        JointState {
            t_ns,
            seq: t_ns / 1_000_000,
            joint: 0,
            cycle,
            phase: 1.0,
            theta_e_rad: 0.1,
            dtheta_e_rad_s: 0.0,
            theta_h_meas_rad: theta_h,
            dtheta_h_meas_rad_s: 0.0,
            y_rad: 0.1,
            dy_rad_s: 0.0,
            coupling: 0.0,
            torque_cmd_nm: 0.0,
            torque_interaction_nm: Some(2.0),
            cost: 0.0,
        }
    }

    #[test]
    fn a_cycle_with_a_null_inclinometer_tick_has_no_eq6_value_and_the_others_keep_theirs() {
        let mut a = Accumulator::new(reference_impedance());
        for i in 0..2 * MIN_CYCLE_TICKS as u64 {
            let cycle = (i / MIN_CYCLE_TICKS as u64) as u32;
            let theta_h = if i == 7 { f64::NAN } else { 0.3 };
            a.state(&state(cycle, i * 1_000_000, theta_h)).unwrap();
        }
        let d = a.finish();
        let (kp, _) = reference_impedance();
        assert_eq!(d.cycles.len(), 2);
        assert!(d.cycles[0].eq6_max.is_nan() && d.cycles[0].eq6_mean.is_nan());
        assert_eq!(d.cycles[0].max_nm, 2.0);
        assert!((d.cycles[1].eq6_max - kp * 0.2).abs() < 1e-12);
        assert!((d.cycles[1].eq6_mean - kp * 0.2).abs() < 1e-12);
        assert!(d.eq6_mean.is_nan());
        assert_eq!(d.mean_nm, 2.0);
    }

    #[test]
    fn decimation_keeps_the_peaks() {
        let raw: Vec<_> = (0..10_000)
            .map(|i| {
                let t = i as f64 * 1e-3;
                let v = if i == 4321 { 99.0 } else { (t * 7.0).sin() };
                (t, v, 0.0, 0.0, 0.0)
            })
            .collect();
        let s = decimate(&raw, 200);
        assert!(s.t_s.len() <= 200);
        assert!(s.torque_nm.contains(&99.0));
        assert!(s.t_s.windows(2).all(|w| w[0] < w[1]));
    }
}
