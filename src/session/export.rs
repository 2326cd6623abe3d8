//! A session as a CSV table for MATLAB, pandas or OpenSim users: one row per control tick,
//! every joint side by side (the wide table) or one joint alone, with the gait and safety
//! events on the row of the tick they happened at. Units are in the column names (`t_s`,
//! `theta_e_rad`, `torque_cmd_nm`; `_deg` with [`ExportOptions::degrees`]).
//!
//! Streaming: rows are written as the records are read ([`super::records_from_reader`]), with
//! one row pending (the current tick, until a later record shows it complete) and the events
//! logged ahead of their tick; memory does not grow with the session.
//!
//! A record's log time is its tick's time, so a tick's row gathers the joint states, the
//! pilot truth and the events whose `t_ns` equal it. The writer places a loop event (the
//! safety event) before the next tick's records; one that comes after its tick's row was
//! written (a wall-clock flush could do it) goes on the next row and is counted
//! ([`ExportStats::late_events`]). An event at a time without a tick gets a row of its own.

use super::provenance::{parse_rfc3339_utc, START_UTC_KEY};
use super::record::{Foot, GaitEvent, GaitEventKind, JointState, PilotTruth, Record, RecordKind};
use super::schema::{PILOT_TRUTH_TOPIC, SAFETY_EVENT_TOPIC};
use super::{Decoded, ReadError, Records, MAX_JOINTS};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write;

/// Which table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Layout {
    /// Every joint, its columns prefixed with its name (`knee_right_theta_e_rad`).
    Wide,
    /// One joint, columns without prefix (`theta_e_rad`).
    Joint(String),
}

/// How the table is written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportOptions {
    /// Wide or one joint.
    pub layout: Layout,
    /// Angles in degrees and angular velocities in degrees per second (`_deg`, `_deg_s`).
    pub degrees: bool,
}

/// What was exported.
#[derive(Debug, Default)]
pub struct ExportStats {
    /// Data rows written (without the header line).
    pub rows: u64,
    /// Gait events written.
    pub gait_events: u64,
    /// Safety events written.
    pub safety_events: u64,
    /// Events that came after their tick's row had been written (written on the next row).
    pub late_events: u64,
    /// The session's `start_utc`, when it has one (then the table has `t_unix_s`).
    pub start_utc: Option<String>,
    /// Where a truncated session ended: the table holds its readable part.
    pub truncated: Option<ReadError>,
}

/// Why a session could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The session could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// `--joint` names no joint of the session.
    #[error("joint {joint:?} is not in this session (its joints: {})", joints.join(", "))]
    NoJoint {
        /// The joint asked for.
        joint: String,
        /// The session's joints.
        joints: Vec<String>,
    },
    /// The session's `start_utc` does not parse.
    #[error("metadata `{START_UTC_KEY}`: {0}")]
    StartUtc(#[source] super::provenance::TimeError),
    /// Writing the table failed.
    #[error("cannot write the table: {0}")]
    Write(#[from] csv::Error),
}

/// A value of a cell.
#[derive(Clone, Copy)]
enum Cell {
    Int(u64),
    Num(f64),
    /// An angle or angular velocity in rad (rad/s): degrees with `--degrees`.
    Angle(f64),
    Empty,
}

/// The columns of a joint state: (name in SI, name in degrees, value).
type StateColumn = (&'static str, &'static str, fn(&JointState) -> Cell);

const STATE_COLUMNS: [StateColumn; 12] = [
    ("cycle", "cycle", |s| Cell::Int(u64::from(s.cycle))),
    ("phase", "phase", |s| Cell::Num(s.phase)),
    ("theta_e_rad", "theta_e_deg", |s| Cell::Angle(s.theta_e_rad)),
    ("dtheta_e_rad_s", "dtheta_e_deg_s", |s| {
        Cell::Angle(s.dtheta_e_rad_s)
    }),
    ("theta_h_meas_rad", "theta_h_meas_deg", |s| {
        Cell::Angle(s.theta_h_meas_rad)
    }),
    ("dtheta_h_meas_rad_s", "dtheta_h_meas_deg_s", |s| {
        Cell::Angle(s.dtheta_h_meas_rad_s)
    }),
    ("y_rad", "y_deg", |s| Cell::Angle(s.y_rad)),
    ("dy_rad_s", "dy_deg_s", |s| Cell::Angle(s.dy_rad_s)),
    ("coupling_nm", "coupling_nm", |s| Cell::Num(s.coupling)),
    ("torque_cmd_nm", "torque_cmd_nm", |s| {
        Cell::Num(s.torque_cmd_nm)
    }),
    ("torque_interaction_nm", "torque_interaction_nm", |s| {
        s.torque_interaction_nm.map_or(Cell::Empty, Cell::Num)
    }),
    ("cost", "cost", |s| Cell::Num(s.cost)),
];

/// The columns of the pilot truth of a joint (simulation).
const TRUTH_COLUMNS: [(&str, &str); 2] = [
    ("theta_h_true_rad", "theta_h_true_deg"),
    ("dtheta_h_true_rad_s", "dtheta_h_true_deg_s"),
];

/// One control tick.
#[derive(Clone, Default)]
struct Row {
    t_ns: u64,
    /// By table slot (the joints exported, in order).
    states: [Option<JointState>; MAX_JOINTS],
    truth: [Option<(f64, f64)>; MAX_JOINTS],
    gait: Vec<String>,
    safety: Vec<String>,
}

impl Row {
    fn at(t_ns: u64) -> Self {
        Self {
            t_ns,
            ..Self::default()
        }
    }
}

/// An event, as its cell text.
enum EventCell {
    Gait(String),
    Safety { text: String, safe_state: String },
}

struct Table<W: Write> {
    out: csv::Writer<W>,
    degrees: bool,
    /// Session joint index → table slot.
    slot: [Option<usize>; MAX_JOINTS],
    slots: usize,
    truth: bool,
    start_unix_ns: Option<i128>,
    pending: Option<Row>,
    /// Events logged ahead of their tick, by time.
    ahead: BTreeMap<u64, Vec<EventCell>>,
    /// The safe state from the first safety event on.
    safe_state: String,
    cell: String,
    stats: ExportStats,
}

/// Writes the session `records` reads as a CSV table to `out` (header line first), row by
/// row; a truncated session gives the table of its readable part
/// ([`ExportStats::truncated`] says where it ended).
pub fn export<W: Write>(
    records: Records<'_>,
    options: &ExportOptions,
    out: W,
) -> Result<ExportStats, ExportError> {
    let mut records = records
        .only(&[
            RecordKind::JointState,
            RecordKind::GaitEvent,
            RecordKind::PilotTruth,
        ])
        .and_json(&[SAFETY_EVENT_TOPIC]);
    // The header, joints and channels precede the first message.
    let first = records.next();
    let start_utc = records
        .metadata()
        .get(super::METADATA_NAME)
        .and_then(|m| m.get(START_UTC_KEY))
        .cloned();
    // Cut before its header: there is no table to give, not even its columns.
    if let Some(Err(e)) = &first {
        if records.joints().is_empty() || !matches!(e, ReadError::Truncated { .. }) {
            return Err(first
                .and_then(Result::err)
                .map(ExportError::Read)
                .expect("an error"));
        }
    }
    let truth = records.has_channel(PILOT_TRUTH_TOPIC);
    let mut table = Table::new(records.joints(), start_utc, truth, options, out)?;
    let mut item = first;
    while let Some(next) = item {
        match next {
            Ok(decoded) => table.take(decoded)?,
            Err(e @ ReadError::Truncated { .. }) => {
                table.stats.truncated = Some(e);
                break;
            }
            Err(e) => return Err(e.into()),
        }
        item = records.next();
    }
    table.finish()
}

impl<W: Write> Table<W> {
    fn new(
        joints: &[String],
        start_utc: Option<String>,
        truth: bool,
        options: &ExportOptions,
        out: W,
    ) -> Result<Self, ExportError> {
        let mut slot = [None; MAX_JOINTS];
        let names: Vec<&str> =
            match &options.layout {
                Layout::Wide => {
                    for (i, s) in slot.iter_mut().enumerate().take(joints.len()) {
                        *s = Some(i);
                    }
                    joints.iter().map(String::as_str).collect()
                }
                Layout::Joint(name) => {
                    let i = joints.iter().position(|j| j == name).ok_or_else(|| {
                        ExportError::NoJoint {
                            joint: name.clone(),
                            joints: joints.to_vec(),
                        }
                    })?;
                    slot[i] = Some(0);
                    vec![name.as_str()]
                }
            };
        let start_unix_ns = match &start_utc {
            Some(s) => Some(parse_rfc3339_utc(s).map_err(ExportError::StartUtc)?),
            None => None,
        };
        let mut table = Self {
            out: csv::Writer::from_writer(out),
            degrees: options.degrees,
            slot,
            slots: names.len(),
            truth,
            start_unix_ns,
            pending: None,
            ahead: BTreeMap::new(),
            safe_state: String::new(),
            cell: String::new(),
            stats: ExportStats {
                start_utc,
                ..ExportStats::default()
            },
        };
        let prefix = matches!(options.layout, Layout::Wide);
        table.out.write_record(table.columns(&names, prefix))?;
        Ok(table)
    }

    /// The header line.
    fn columns(&self, joints: &[&str], prefix: bool) -> Vec<String> {
        let mut c = vec!["t_s".to_string()];
        if self.start_unix_ns.is_some() {
            c.push("t_unix_s".into());
        }
        c.push("seq".into());
        let name = |joint: &str, column: &str| match prefix {
            true => format!("{joint}_{column}"),
            false => column.to_string(),
        };
        let pick = |(rad, deg): (&'static str, &'static str)| if self.degrees { deg } else { rad };
        for j in joints {
            c.extend(STATE_COLUMNS.iter().map(|&(r, d, _)| name(j, pick((r, d)))));
            if self.truth {
                c.extend(TRUTH_COLUMNS.iter().map(|&cols| name(j, pick(cols))));
            }
        }
        c.extend(["gait_event", "safety_event", "safe_state"].map(String::from));
        c
    }

    fn take(&mut self, decoded: Decoded) -> Result<(), ExportError> {
        match decoded {
            Decoded::Record(Record::JointState(s)) => {
                if let Some(slot) = self.slot[usize::from(s.joint)] {
                    self.row(s.t_ns)?.states[slot] = Some(s);
                }
            }
            Decoded::Record(Record::PilotTruth(p)) => self.pilot_truth(&p)?,
            Decoded::Record(Record::GaitEvent(e)) => {
                self.stats.gait_events += 1;
                self.event(e.t_ns, EventCell::Gait(gait_text(&e)))?;
            }
            Decoded::Json { t_ns, value, .. } => {
                self.stats.safety_events += 1;
                let field = |k: &str| value.get(k).and_then(|v| v.as_str()).unwrap_or("");
                let text = match field("joint") {
                    "" => field("kind").to_string(),
                    joint => format!("{}({joint})", field("kind")),
                };
                let safe_state = field("safe_state").to_string();
                self.event(t_ns, EventCell::Safety { text, safe_state })?;
            }
            Decoded::Record(_) => {}
        }
        Ok(())
    }

    fn pilot_truth(&mut self, p: &PilotTruth) -> Result<(), ExportError> {
        let n = usize::from(p.count).min(MAX_JOINTS);
        let mut wanted = (0..n)
            .filter_map(|i| Some((self.slot[usize::from(p.joint[i])]?, i)))
            .peekable();
        if wanted.peek().is_none() {
            return Ok(());
        }
        let entries: Vec<(usize, usize)> = wanted.collect();
        let row = self.row(p.t_ns)?;
        for (slot, i) in entries {
            row.truth[slot] = Some((p.theta_h_rad[i], p.dtheta_h_rad_s[i]));
        }
        Ok(())
    }

    /// The row of tick `t_ns`: the pending one, or a new one once the pending row is written
    /// (with the events that were logged ahead of it, and rows for events between the two).
    fn row(&mut self, t_ns: u64) -> Result<&mut Row, ExportError> {
        if self.pending.as_ref().is_some_and(|r| r.t_ns != t_ns) {
            let done = self.pending.take().expect("checked above");
            self.write(&done)?;
        }
        if self.pending.is_none() {
            self.event_rows_before(t_ns)?;
            let mut row = Row::at(t_ns);
            for e in self.ahead.remove(&t_ns).unwrap_or_default() {
                self.attach(&mut row, e);
            }
            self.pending = Some(row);
        }
        Ok(self.pending.as_mut().expect("set above"))
    }

    fn event(&mut self, t_ns: u64, e: EventCell) -> Result<(), ExportError> {
        let Some(row) = self.pending.as_mut() else {
            self.ahead.entry(t_ns).or_default().push(e);
            return Ok(());
        };
        if t_ns > row.t_ns {
            self.ahead.entry(t_ns).or_default().push(e);
            return Ok(());
        }
        if t_ns < row.t_ns {
            self.stats.late_events += 1;
        }
        let mut row = self.pending.take().expect("checked above");
        self.attach(&mut row, e);
        self.pending = Some(row);
        Ok(())
    }

    fn attach(&mut self, row: &mut Row, e: EventCell) {
        match e {
            EventCell::Gait(text) => row.gait.push(text),
            EventCell::Safety { text, safe_state } => {
                row.safety.push(text);
                if self.safe_state.is_empty() {
                    self.safe_state = safe_state;
                }
            }
        }
    }

    /// Rows of their own for the events logged ahead at times before `t_ns` (no tick of
    /// theirs came).
    fn event_rows_before(&mut self, t_ns: u64) -> Result<(), ExportError> {
        while let Some(entry) = self.ahead.first_entry() {
            if *entry.key() >= t_ns {
                break;
            }
            let (t, events) = entry.remove_entry();
            let mut row = Row::at(t);
            for e in events {
                self.attach(&mut row, e);
            }
            self.write(&row)?;
        }
        Ok(())
    }

    fn write(&mut self, row: &Row) -> Result<(), ExportError> {
        let (s, ns) = (row.t_ns / 1_000_000_000, row.t_ns % 1_000_000_000);
        self.field(|c| write!(c, "{s}.{ns:09}"))?;
        if let Some(start) = self.start_unix_ns {
            let t = start + i128::from(row.t_ns);
            let (s, us) = (
                t.div_euclid(1_000_000_000),
                t.rem_euclid(1_000_000_000) / 1000,
            );
            self.field(|c| write!(c, "{s}.{us:06}"))?;
        }
        let seq = row.states.iter().flatten().map(|s| s.seq).next();
        self.cell_value(seq.map_or(Cell::Empty, Cell::Int))?;
        for slot in 0..self.slots {
            for (_, _, value) in &STATE_COLUMNS {
                self.cell_value(row.states[slot].as_ref().map_or(Cell::Empty, value))?;
            }
            if self.truth {
                let (a, b) = row.truth[slot].map_or((Cell::Empty, Cell::Empty), |(a, b)| {
                    (Cell::Angle(a), Cell::Angle(b))
                });
                self.cell_value(a)?;
                self.cell_value(b)?;
            }
        }
        self.out.write_field(row.gait.join(";"))?;
        self.out.write_field(row.safety.join(";"))?;
        self.out.write_field(&self.safe_state)?;
        self.out.write_record(None::<&[u8]>)?;
        self.stats.rows += 1;
        Ok(())
    }

    fn field(
        &mut self,
        f: impl FnOnce(&mut String) -> std::fmt::Result,
    ) -> Result<(), ExportError> {
        self.cell.clear();
        let _ = f(&mut self.cell);
        self.out.write_field(&self.cell)?;
        Ok(())
    }

    /// Floats in the shortest form that reads back to the same value; NaN (a non-finite
    /// value in the session) as `NaN`, which pandas, MATLAB and Python's `float` read.
    fn cell_value(&mut self, cell: Cell) -> Result<(), ExportError> {
        let degrees = self.degrees;
        self.field(|c| match cell {
            Cell::Int(v) => write!(c, "{v}"),
            Cell::Num(v) => write!(c, "{v:?}"),
            Cell::Angle(v) if degrees => write!(c, "{:?}", v.to_degrees()),
            Cell::Angle(v) => write!(c, "{v:?}"),
            Cell::Empty => Ok(()),
        })
    }

    fn finish(mut self) -> Result<ExportStats, ExportError> {
        if let Some(row) = self.pending.take() {
            self.write(&row)?;
        }
        // Events after the last tick (the clock never reaches u64::MAX ns, 584 years).
        self.event_rows_before(u64::MAX)?;
        self.out.flush().map_err(csv::Error::from)?;
        Ok(self.stats)
    }
}

/// `heel_strike_left`, `toe_off_right`.
fn gait_text(e: &GaitEvent) -> String {
    let kind = match e.kind {
        GaitEventKind::HeelStrike => "heel_strike",
        GaitEventKind::ToeOff => "toe_off",
    };
    let foot = match e.foot {
        Foot::Left => "left",
        Foot::Right => "right",
    };
    format!("{kind}_{foot}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t_ms: u64, joint: u8) -> Decoded {
        Decoded::Record(Record::JointState(JointState {
            t_ns: t_ms * 1_000_000,
            seq: t_ms,
            joint,
            cycle: 0,
            phase: 0.5,
            theta_e_rad: 0.25 + f64::from(joint),
            dtheta_e_rad_s: f64::NAN,
            theta_h_meas_rad: 0.0,
            dtheta_h_meas_rad_s: 0.0,
            y_rad: 0.1,
            dy_rad_s: 0.0,
            coupling: 0.0,
            torque_cmd_nm: -1.5,
            torque_interaction_nm: None,
            cost: 1e-9,
        }))
    }

    fn safety(t_ms: u64, kind: &str) -> Decoded {
        Decoded::Json {
            topic: SAFETY_EVENT_TOPIC.into(),
            t_ns: t_ms * 1_000_000,
            value: serde_json::json!({
                "t_ns": t_ms * 1_000_000, "kind": kind, "joint": "knee", "reason": "r",
                "safe_state": "damping",
            }),
        }
    }

    fn heel_strike(t_ms: u64) -> Decoded {
        Decoded::Record(Record::GaitEvent(GaitEvent {
            t_ns: t_ms * 1_000_000,
            foot: Foot::Left,
            kind: GaitEventKind::HeelStrike,
            cycle: 1,
        }))
    }

    fn table(items: Vec<Decoded>, layout: Layout, start: Option<&str>) -> (String, ExportStats) {
        let joints = ["hip".to_string(), "knee".to_string()];
        let options = ExportOptions {
            layout,
            degrees: false,
        };
        let mut out = Vec::new();
        let mut t =
            Table::new(&joints, start.map(String::from), false, &options, &mut out).unwrap();
        for item in items {
            t.take(item).unwrap();
        }
        let stats = t.finish().unwrap();
        (String::from_utf8(out).unwrap(), stats)
    }

    #[test]
    fn events_ahead_of_their_tick_late_or_between_ticks_each_find_a_row() {
        let items = vec![
            state(0, 0),
            heel_strike(0),
            state(0, 1),
            // Logged ahead of its tick, and at a time no tick has.
            safety(2, "watchdog"),
            heel_strike(1),
            // Tick 1 has no joint state (a dropped record); tick 2 only the knee's.
            state(3, 1),
            // Late: tick 2's row is written.
            safety(2, "estop"),
            state(4, 0),
        ];
        let (csv, stats) = table(items, Layout::Joint("knee".into()), None);
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows[0], "t_s,seq,cycle,phase,theta_e_rad,dtheta_e_rad_s,theta_h_meas_rad,dtheta_h_meas_rad_s,y_rad,dy_rad_s,coupling_nm,torque_cmd_nm,torque_interaction_nm,cost,gait_event,safety_event,safe_state");
        assert_eq!(
            rows[1],
            "0.000000000,0,0,0.5,1.25,NaN,0.0,0.0,0.1,0.0,0.0,-1.5,,1e-9,heel_strike_left,,"
        );
        assert_eq!(rows[2], "0.001000000,,,,,,,,,,,,,,heel_strike_left,,");
        assert_eq!(rows[3], "0.002000000,,,,,,,,,,,,,,,watchdog(knee),damping");
        assert_eq!(
            rows[4],
            "0.003000000,3,0,0.5,1.25,NaN,0.0,0.0,0.1,0.0,0.0,-1.5,,1e-9,,estop(knee),damping"
        );
        // The hip's state at 4 ms is not in the knee's table, which has no row for it.
        assert_eq!(rows.len(), 5, "{csv}");
        assert_eq!(
            (
                stats.rows,
                stats.gait_events,
                stats.safety_events,
                stats.late_events
            ),
            (4, 2, 2, 1)
        );
    }

    #[test]
    fn the_wide_table_has_every_joint_and_the_epoch_time_with_a_start_utc() {
        let items = vec![state(0, 0), state(0, 1), state(1, 1)];
        let (csv, stats) = table(items, Layout::Wide, Some("2026-12-17T11:30:04.123456Z"));
        let rows: Vec<&str> = csv.lines().collect();
        assert!(
            rows[0].starts_with("t_s,t_unix_s,seq,hip_cycle,hip_phase,hip_theta_e_rad,"),
            "{}",
            rows[0]
        );
        assert!(rows[0].contains(",knee_cost,gait_event,"), "{}", rows[0]);
        assert!(
            rows[1].starts_with("0.000000000,1797507004.123456,0,0,0.5,0.25,"),
            "{}",
            rows[1]
        );
        assert!(
            rows[2].starts_with("0.001000000,1797507004.124456,1,,,,"),
            "{}",
            rows[2]
        );
        assert_eq!(stats.rows, 2);
        assert_eq!(
            stats.start_utc.as_deref(),
            Some("2026-12-17T11:30:04.123456Z")
        );
    }

    #[test]
    fn an_unknown_joint_or_a_bad_start_time_is_refused() {
        let joints = ["knee".to_string()];
        let wide = ExportOptions {
            layout: Layout::Wide,
            degrees: false,
        };
        let hip = ExportOptions {
            layout: Layout::Joint("hip".into()),
            degrees: false,
        };
        let e = Table::new(&joints, None, false, &hip, Vec::new())
            .err()
            .unwrap();
        assert_eq!(
            e.to_string(),
            "joint \"hip\" is not in this session (its joints: knee)"
        );
        let e = Table::new(&joints, Some("yesterday".into()), false, &wide, Vec::new())
            .err()
            .unwrap();
        assert!(
            e.to_string()
                .starts_with("metadata `start_utc`: \"yesterday\" is not an RFC 3339"),
            "{e}"
        );
    }
}
