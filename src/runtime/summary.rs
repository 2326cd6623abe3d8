//! The end-of-run summary: per gait cycle the interaction torque of every joint, and the
//! trajectory error, from a simulation's ground truth; on a field bus the controller's own
//! cycle counts. Accumulated tick by tick without allocating (room for every cycle of the
//! protocol is reserved up front), formatted once at the end.

use super::world::World;
use crate::control::controller::{Controller, TickReport};
use crate::control::tap::Tap;
use crate::sim::bus::Truth;

/// Per-cycle interaction torque and trajectory error of every joint. Cycles are the pilot's
/// (left leg's) gait cycles.
pub struct RunSummary {
    ticks: u64,
    joints: usize,
    /// Whether ground truth was known (simulation); without it only the controller's own
    /// cycle counts are reported.
    truthful: bool,
    heel_cycles: [u32; 4],
    cycles: Vec<[CycleStats; 4]>,
    err2: [f64; 4],
    h_sum: [f64; 4],
    h2_sum: [f64; 4],
}

#[derive(Default, Clone, Copy)]
struct CycleStats {
    max_nm: f64,
    sum_nm: f64,
    n: u64,
}

/// The summary's text: lines to print, then warnings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SummaryText {
    /// What the run did.
    pub lines: Vec<String>,
    /// What the user must know (records dropped, an interrupted run).
    pub warnings: Vec<String>,
}

impl RunSummary {
    /// An empty summary with room for `cycles` gait cycles (the protocol's; more only
    /// allocates).
    pub fn with_cycles(cycles: usize) -> Self {
        Self {
            ticks: 0,
            joints: 0,
            truthful: false,
            heel_cycles: [0; 4],
            cycles: Vec::with_capacity(cycles),
            err2: [0.0; 4],
            h_sum: [0.0; 4],
            h2_sum: [0.0; 4],
        }
    }

    /// Ticks seen.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Adds one tick.
    pub fn add(&mut self, r: &TickReport, truth: Option<&Truth>) {
        self.ticks += 1;
        self.joints = r.n;
        for j in 0..r.n {
            self.heel_cycles[j] = r.joints[j].cycle;
        }
        let Some(truth) = truth else {
            return;
        };
        self.truthful = true;
        let c = truth.pilot.cycle;
        if self.cycles.len() <= c {
            self.cycles.resize(c + 1, [CycleStats::default(); 4]);
        }
        for j in 0..r.n {
            let tau = truth.strap_torque_nm[j].abs();
            let s = &mut self.cycles[c][j];
            s.max_nm = s.max_nm.max(tau);
            s.sum_nm += tau;
            s.n += 1;
            let (e, h) = (
                truth.exo_angle_rad[j] - truth.pilot.angle[j],
                truth.pilot.angle[j],
            );
            self.err2[j] += e * e;
            self.h_sum[j] += h;
            self.h2_sum[j] += h * h;
        }
    }

    /// The summary of a run over `c`, with `dropped` session records lost, whether the run
    /// was `interrupted`, and the process's peak resident set.
    pub fn text<W: World>(
        &self,
        c: &Controller<Tap<W>>,
        dropped: u64,
        interrupted: bool,
        peak_rss_kib: Option<u64>,
    ) -> SummaryText {
        let mut out = SummaryText::default();
        let names: Vec<&str> = c.joint_names().collect();
        if self.truthful {
            self.truth_lines(c, &mut out.lines);
        } else {
            for (j, name) in names.iter().enumerate() {
                out.lines.push(format!(
                    "{name}: {} cycles (heel strikes), {} ticks; {} refits",
                    self.heel_cycles[j],
                    self.ticks,
                    c.motion(j).refits()
                ));
            }
        }
        let st = c.stats();
        out.lines.push(format!(
            "bus: {} frames received, {} unknown, {} bad, {} lost, {} tx errors; session: {} records dropped",
            st.rx_frames, st.unknown_frames, st.bad_frames, st.lost, st.tx_errors, dropped
        ));
        if st.repeated + st.wrong_sequence > 0 {
            out.lines.push(format!(
                "bus: {} state frames repeated, {} out of sequence (alive counter)",
                st.repeated, st.wrong_sequence
            ));
        }
        if let Some(link) = c.bus().inner().link() {
            out.lines.push(format!("link: {link}"));
        }
        if let Some(kib) = peak_rss_kib {
            out.lines.push(format!(
                "memory: peak resident set {:.1} MiB",
                kib as f64 / 1024.0
            ));
        }
        if dropped > 0 {
            out.warnings.push(format!(
                "{dropped} session records were dropped (the session writer fell behind, or stopped on an error: then `run` names it)"
            ));
        }
        if interrupted {
            out.warnings
                .push("interrupted: the session holds the run up to the interruption".into());
        }
        out
    }

    /// The interaction torque per cycle and the trajectory error, from the ground truth.
    fn truth_lines<W: World>(&self, c: &Controller<Tap<W>>, out: &mut Vec<String>) {
        let specs = c.bus().inner().cycle_specs();
        let names: Vec<&str> = c.joint_names().collect();
        out.push("interaction torque |N·m| (physical strap), max / mean per gait cycle; * = pattern change".into());
        let mut head = String::from("cycle");
        for n in &names {
            head.push_str(&format!(" {n:>17}"));
        }
        out.push(head);
        for (i, row) in self.cycles.iter().enumerate() {
            let changed = i > 0 && i < specs.len() && specs[i] != specs[i - 1];
            let mut line = format!("{:>4}{}", i + 1, if changed { "*" } else { " " });
            for s in &row[..self.joints] {
                line.push_str(&format!(
                    " {:>8.2} {:>8.2}",
                    s.max_nm,
                    s.sum_nm / s.n.max(1) as f64
                ));
            }
            out.push(line);
        }
        let n = self.ticks.max(1) as f64;
        for (j, name) in names.iter().enumerate() {
            let var = self.h2_sum[j] / n - (self.h_sum[j] / n).powi(2);
            out.push(format!(
                "{name}: {} cycles, {} ticks, trajectory nMSE {:.4} (exo vs pilot, truth); {} refits",
                self.cycles.len(),
                self.ticks,
                self.err2[j] / n / var,
                c.motion(j).refits()
            ));
        }
    }
}
