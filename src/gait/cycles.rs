//! From a parsed gait file to one demonstrated cycle per joint.
//!
//! A percent-of-cycle curve is one cycle already: its times are percent/100 · period.
//! A time series is cut into cycles at heel strikes (rows with `heel_strike` = 1), or every
//! `period` seconds from its first sample, or, with neither, taken whole as one cycle. Each
//! cycle is resampled by a cubic spline at the same normalised times, and the fitted
//! demonstration is the mean cycle with the mean period; the cycle-to-cycle spread (standard
//! deviation across cycles, per joint) is reported. Samples before the first and after the last
//! cycle boundary do not belong to a complete cycle: they are counted, never silently dropped.

use super::{GaitData, Shape};
use crate::numeric::spline::CubicSpline;
use crate::numeric::{mean, variance};

/// One joint's demonstration (the mean cycle).
#[derive(Debug, Clone, PartialEq)]
pub struct JointDemo {
    /// Joint name (from the column).
    pub joint: String,
    /// The source column's header.
    pub column: String,
    /// Angles at [`Demonstration::times_s`], rad.
    pub y_rad: Vec<f64>,
    /// Mean over the cycle of the across-cycle standard deviation, rad (0 for one cycle).
    pub spread_mean_rad: f64,
    /// Largest across-cycle standard deviation, rad.
    pub spread_max_rad: f64,
}

/// The demonstrated cycle of every chosen joint, on a common time grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// Sample times from 0 to the period, s.
    pub times_s: Vec<f64>,
    /// Per joint.
    pub joints: Vec<JointDemo>,
    /// Number of cycles averaged.
    pub cycles: usize,
    /// Mean period, s.
    pub period_s: f64,
    /// Standard deviation of the cycle periods, s.
    pub period_sd_s: f64,
    /// Samples outside every complete cycle.
    pub dropped_samples: usize,
}

/// Turns parsed data into the demonstration to fit. `period_s` is required for percent curves
/// and optional for time series (see the module doc). Errors do not name the file; the caller
/// does.
pub fn demonstration(data: &GaitData, period_s: Option<f64>) -> Result<Demonstration, CycleError> {
    match data.shape {
        Shape::PercentCycle => {
            let period = period_s.ok_or(CycleError::NoPeriod)?;
            let times = data.abscissa.iter().map(|p| p / 100.0 * period).collect();
            let joints = data
                .columns
                .iter()
                .map(|c| JointDemo {
                    joint: c.joint.clone(),
                    column: c.header.clone(),
                    y_rad: c.values_rad.clone(),
                    spread_mean_rad: 0.0,
                    spread_max_rad: 0.0,
                })
                .collect();
            Ok(Demonstration {
                times_s: times,
                joints,
                cycles: 1,
                period_s: period,
                period_sd_s: 0.0,
                dropped_samples: 0,
            })
        }
        Shape::TimeSeries => time_series(data, period_s),
    }
}

fn time_series(data: &GaitData, period_s: Option<f64>) -> Result<Demonstration, CycleError> {
    let t = &data.abscissa;
    let (t_first, t_last) = (t[0], t[t.len() - 1]);
    let bounds: Vec<f64> = match (&data.heel_strike, period_s) {
        (Some(hs), _) => t
            .iter()
            .zip(hs)
            .filter(|(_, &h)| h)
            .map(|(&t, _)| t)
            .collect(),
        (None, Some(p)) => {
            let n = period_cycles(t_last - t_first, p, t.len())?;
            (0..=n).map(|k| t_first + k as f64 * p).collect()
        }
        (None, None) => vec![t_first, t_last],
    };
    if bounds.len() < 2 {
        return Err(match (&data.heel_strike, period_s) {
            (Some(_), _) => CycleError::HeelStrikes,
            _ => CycleError::TooShort {
                duration_s: t_last - t_first,
                period_s: period_s.unwrap_or(0.0),
            },
        });
    }
    let (b0, b1) = (bounds[0], bounds[bounds.len() - 1]);
    let dropped = t.iter().filter(|&&x| x < b0 || x > b1 + 1e-12).count();
    let periods: Vec<f64> = bounds.windows(2).map(|w| w[1] - w[0]).collect();
    let per_cycle: Vec<usize> = bounds
        .windows(2)
        .map(|w| t.iter().filter(|&&x| x >= w[0] && x <= w[1]).count())
        .collect();
    let grid = median(&per_cycle).max(2);
    let cycles = periods.len();
    let mut joints = Vec::new();
    for c in &data.columns {
        let spline =
            CubicSpline::not_a_knot(t, &c.values_rad).map_err(|source| CycleError::Spline {
                column: c.header.clone(),
                source,
            })?;
        // samples[k][j]: cycle k at normalised time j/(grid−1).
        let samples: Vec<Vec<f64>> = bounds
            .windows(2)
            .map(|w| {
                (0..grid)
                    .map(|j| {
                        spline
                            .eval(w[0] + (w[1] - w[0]) * j as f64 / (grid - 1) as f64)
                            .0
                    })
                    .collect()
            })
            .collect();
        let (mut y, mut sd) = (Vec::with_capacity(grid), Vec::with_capacity(grid));
        for j in 0..grid {
            let col: Vec<f64> = samples.iter().map(|s| s[j]).collect();
            y.push(mean(&col));
            sd.push(variance(&col).sqrt());
        }
        joints.push(JointDemo {
            joint: c.joint.clone(),
            column: c.header.clone(),
            y_rad: y,
            spread_mean_rad: mean(&sd),
            spread_max_rad: sd.iter().fold(0.0, |m: f64, v| m.max(*v)),
        });
    }
    let period = mean(&periods);
    Ok(Demonstration {
        times_s: (0..grid)
            .map(|j| period * j as f64 / (grid - 1) as f64)
            .collect(),
        joints,
        cycles,
        period_s: period,
        period_sd_s: variance(&periods).sqrt(),
        dropped_samples: dropped,
    })
}

/// The complete cycles of `period_s` in a series lasting `duration_s` with `samples` samples.
/// More cycles than sample intervals would be cycles without data, and a period far too short
/// for the series (a period in ms, times in ns) would make that many cycles: refused, before
/// anything is allocated for them (found by the gait_csv fuzz target).
fn period_cycles(duration_s: f64, period_s: f64, samples: usize) -> Result<usize, CycleError> {
    let n = (duration_s / period_s + 1e-9).floor();
    let most = samples.saturating_sub(1);
    if !(n <= most as f64) {
        return Err(CycleError::TooManyCycles {
            period_s,
            duration_s,
            cycles: n,
            samples,
        });
    }
    Ok(n.max(0.0) as usize)
}

/// Why the cycles of a gait file could not be cut into a demonstration (the caller names the
/// file).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CycleError {
    /// A percent-of-cycle file without a period.
    #[error(
        "a percent-of-cycle file has no time: give --period S, or --speed NAME with --leg-length M"
    )]
    NoPeriod,
    /// A heel-strike column with fewer than two strikes.
    #[error("fewer than two heel strikes (heel_strike = 1), so no complete cycle")]
    HeelStrikes,
    /// A series shorter than one period.
    #[error("the series lasts {duration_s:.3} s, shorter than one period of {period_s:.3} s")]
    TooShort {
        /// The series' duration, s.
        duration_s: f64,
        /// The period, s.
        period_s: f64,
    },
    /// A period that cuts the series into more cycles than it has sample intervals.
    #[error("a period of {period_s} s cuts the {duration_s} s series into {cycles} cycles, more than its {samples} samples can hold (at most {}); are the period and time_s in seconds?", samples.saturating_sub(1))]
    TooManyCycles {
        /// The period, s.
        period_s: f64,
        /// The series' duration, s.
        duration_s: f64,
        /// The cycles it would make.
        cycles: f64,
        /// The series' samples.
        samples: usize,
    },
    /// A column's samples give no spline.
    #[error("column {column}: {source}")]
    Spline {
        /// The column's header.
        column: String,
        /// Why.
        #[source]
        source: crate::numeric::spline::SplineError,
    },
}

fn median(v: &[usize]) -> usize {
    let mut s = v.to_vec();
    s.sort_unstable();
    s[s.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait::parse_csv;

    fn series(cycles: usize, period: f64, hz: f64, lead: f64) -> String {
        let mut s = String::from("time_s,heel_strike,knee_deg\n");
        let n = ((cycles as f64 * period + 2.0 * lead) * hz) as usize;
        for i in 0..=n {
            let t = i as f64 / hz;
            let phase = (t - lead) / period;
            let hs = phase >= -1e-9
                && (phase - phase.round()).abs() < 0.5 / (hz * period)
                && phase.round() <= cycles as f64;
            let c = phase.floor().max(0.0);
            let amp = 30.0 + 2.0 * c;
            let y = amp * (2.0 * std::f64::consts::PI * phase).sin() + 20.0;
            s += &format!("{t},{},{y}\n", hs as u8);
        }
        s
    }

    #[test]
    fn cuts_at_heel_strikes_and_averages() {
        let text = series(4, 1.0, 100.0, 0.2);
        let d = parse_csv(text.as_bytes(), "s.csv", &[]).unwrap();
        let demo = demonstration(&d, None).unwrap();
        assert_eq!(demo.cycles, 4);
        assert!((demo.period_s - 1.0).abs() < 1e-9, "{}", demo.period_s);
        // Lead-in and tail samples are counted.
        assert_eq!(demo.dropped_samples, 40);
        // The amplitude grows 2° per cycle: mean amplitude 33°, spread > 0.
        let j = &demo.joints[0];
        let peak = j.y_rad.iter().fold(f64::MIN, |m, v| m.max(*v)).to_degrees();
        assert!((peak - 53.0).abs() < 0.1, "{peak}");
        assert!(j.spread_max_rad.to_degrees() > 2.0 && j.spread_max_rad.to_degrees() < 2.5);
    }

    #[test]
    fn cuts_every_period_without_markers() {
        let text = series(3, 0.8, 200.0, 0.0).replace(",heel_strike", "");
        let text: String = text
            .lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                if f.len() == 3 {
                    f.remove(1);
                }
                f.join(",") + "\n"
            })
            .collect();
        let d = parse_csv(text.as_bytes(), "s.csv", &[]).unwrap();
        let demo = demonstration(&d, Some(0.8)).unwrap();
        assert_eq!(demo.cycles, 3);
        assert_eq!(demo.dropped_samples, 0);
    }

    #[test]
    fn percent_curves_need_a_period() {
        let d = parse_csv(
            "percent_gait_cycle,k_deg\n0,1\n100,2\n".as_bytes(),
            "p.csv",
            &[],
        )
        .unwrap();
        assert!(demonstration(&d, None)
            .unwrap_err()
            .to_string()
            .contains("--period"));
        let demo = demonstration(&d, Some(2.0)).unwrap();
        assert_eq!(demo.times_s, [0.0, 2.0]);
    }

    #[test]
    fn a_period_far_shorter_than_the_samples_is_refused_not_allocated() {
        let d = parse_csv("time_s,k_deg\n0,1\n1,2\n2,1\n".as_bytes(), "s.csv", &[]).unwrap();
        let e = demonstration(&d, Some(0.25)).unwrap_err().to_string();
        assert!(
            e.contains(
                "a period of 0.25 s cuts the 2 s series into 8 cycles, more than its 3 samples"
            ),
            "{e}"
        );
        // What took 18 GB and did not finish: `fit-dmp --period 1e-9` on a 2 s series.
        assert!(demonstration(&d, Some(1e-9)).is_err());
        assert_eq!(demonstration(&d, Some(1.0)).unwrap().cycles, 2);
        assert!(
            demonstration(&d, Some(0.5)).is_err(),
            "4 cycles in 3 samples"
        );
    }

    #[test]
    fn one_heel_strike_is_not_a_cycle() {
        let d = parse_csv(
            "time_s,heel_strike,k_deg\n0,1,5\n0.1,0,6\n0.2,0,7\n".as_bytes(),
            "s.csv",
            &[],
        )
        .unwrap();
        assert!(demonstration(&d, None)
            .unwrap_err()
            .to_string()
            .contains("fewer than two heel strikes"));
    }

    #[test]
    fn cycle_errors_carry_the_numbers() {
        let d = parse_csv("time_s,k_deg\n0,1\n1,2\n2,1\n".as_bytes(), "s.csv", &[]).unwrap();
        assert_eq!(
            demonstration(&d, Some(0.25)).unwrap_err(),
            CycleError::TooManyCycles {
                period_s: 0.25,
                duration_s: 2.0,
                cycles: 8.0,
                samples: 3
            }
        );
        let d = parse_csv(
            "percent_gait_cycle,k_deg\n0,1\n100,2\n".as_bytes(),
            "p.csv",
            &[],
        )
        .unwrap();
        assert_eq!(demonstration(&d, None).unwrap_err(), CycleError::NoPeriod);
    }
}
