//! Clinical gait data: the two CSV shapes the toolkit reads, turned into demonstrated cycles.
//!
//! - **Percent-of-cycle curves**: a `percent_gait_cycle` column (0–100, increasing), as in the
//!   shipped Schwartz et al. (2008) files; the duration comes from outside (a period, or a
//!   walking speed and leg length through [`conditions`]).
//! - **Time series**: a `time_s` column (increasing) of one or many cycles, cut into cycles at
//!   heel strikes (a `heel_strike` 0/1 column) or every given period ([`cycles`]).
//!
//! Angle columns are the ones whose name ends in `_deg` or `_rad`; columns containing `_sd_` are
//! spreads, not angles. The joint name is the column name without `_mean_deg`, `_mean_rad`,
//! `_deg` or `_rad`. Values are converted to radians here; nothing downstream sees degrees.
//! This module parses from any reader; opening files is the caller's business.

pub mod conditions;
pub mod cycles;
pub mod shipped;

use std::fmt;
use std::io::Read;

/// The abscissa column of a percent-of-cycle file.
pub const PERCENT_COLUMN: &str = "percent_gait_cycle";
/// The abscissa column of a time series.
pub const TIME_COLUMN: &str = "time_s";
/// The optional heel-strike marker column of a time series.
pub const HEEL_STRIKE_COLUMN: &str = "heel_strike";
/// The largest |value| of an angle column, in its own unit (degrees or radians): a full turn.
pub const MAX_ANGLE_VALUE: f64 = 360.0;

/// A problem in a gait CSV, located by file and (where there is one) line.
#[derive(Debug, Clone, PartialEq)]
pub struct GaitError {
    /// The file as the user named it.
    pub file: String,
    /// 1-based line number, when the problem is on one line.
    pub line: Option<u64>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for GaitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: {}", self.file, l, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl std::error::Error for GaitError {}

/// Which kind of abscissa the file has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// `percent_gait_cycle`, 0–100.
    PercentCycle,
    /// `time_s`, seconds.
    TimeSeries,
}

/// The unit an angle column was given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AngleUnit {
    /// `_deg`.
    Degrees,
    /// `_rad`.
    Radians,
}

/// One angle column, converted to radians.
#[derive(Debug, Clone, PartialEq)]
pub struct AngleColumn {
    /// The header as in the file.
    pub header: String,
    /// The joint name derived from it.
    pub joint: String,
    /// The unit of the file's values.
    pub unit: AngleUnit,
    /// The values, rad.
    pub values_rad: Vec<f64>,
}

/// A parsed gait file: its abscissa, the chosen angle columns and any heel-strike markers.
#[derive(Debug, Clone, PartialEq)]
pub struct GaitData {
    /// The file as the user named it (for messages and provenance).
    pub file: String,
    /// Percent-of-cycle or time series.
    pub shape: Shape,
    /// Percent (0–100) or time (s), one per row.
    pub abscissa: Vec<f64>,
    /// The angle columns asked for (all of them when none were named), in file order.
    pub columns: Vec<AngleColumn>,
    /// Heel-strike markers of a time series, when the file has them.
    pub heel_strike: Option<Vec<bool>>,
    /// Things that look wrong but do not stop the fit (e.g. degrees that look like radians).
    pub warnings: Vec<String>,
}

/// The joint name of an angle column, or `None` if the column is not an angle.
pub fn joint_name(header: &str) -> Option<(String, AngleUnit)> {
    if header.contains("_sd_") {
        return None;
    }
    let (stem, unit) = if let Some(s) = header.strip_suffix("_deg") {
        (s, AngleUnit::Degrees)
    } else if let Some(s) = header.strip_suffix("_rad") {
        (s, AngleUnit::Radians)
    } else {
        return None;
    };
    let stem = stem.strip_suffix("_mean").unwrap_or(stem);
    (!stem.is_empty()).then(|| (stem.to_string(), unit))
}

/// Parses a gait CSV from `reader`; `file` names it in messages. `wanted` selects angle columns
/// by header (empty: every angle column).
pub fn parse_csv<R: Read>(reader: R, file: &str, wanted: &[String]) -> Result<GaitData, GaitError> {
    let err = |line: Option<u64>, message: String| GaitError {
        file: file.to_string(),
        line,
        message,
    };
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(Newlines::new(reader));
    let headers: Vec<String> = match rdr.headers() {
        Ok(h) => h.iter().map(str::to_string).collect(),
        Err(e) => return Err(err(csv_line(&e, rdr.get_ref()), csv_message(&e))),
    };
    if headers.iter().all(|h| h.is_empty()) {
        return Err(err(
            None,
            "the file is empty (expected a header line such as \
             `percent_gait_cycle,knee_flexion_mean_deg`)"
                .into(),
        ));
    }
    let find = |name: &str| headers.iter().position(|h| h == name);
    let (shape, xcol) = match (find(PERCENT_COLUMN), find(TIME_COLUMN)) {
        (Some(i), _) => (Shape::PercentCycle, i),
        (None, Some(i)) => (Shape::TimeSeries, i),
        (None, None) => {
            return Err(err(
                Some(1),
                format!(
                    "no `{PERCENT_COLUMN}` or `{TIME_COLUMN}` column (columns found: {})",
                    headers.join(", ")
                ),
            ))
        }
    };
    let angle_cols: Vec<(usize, String, AngleUnit)> = headers
        .iter()
        .enumerate()
        .filter_map(|(i, h)| joint_name(h).map(|(j, u)| (i, j, u)))
        .collect();
    let available = || {
        angle_cols
            .iter()
            .map(|(i, _, _)| headers[*i].as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let chosen: Vec<(usize, String, AngleUnit)> = if wanted.is_empty() {
        if angle_cols.is_empty() {
            return Err(err(
                Some(1),
                format!(
                    "no angle columns (names ending in _deg or _rad, not _sd_); columns found: {}",
                    headers.join(", ")
                ),
            ));
        }
        angle_cols.clone()
    } else {
        let mut v = Vec::new();
        for w in wanted {
            match angle_cols.iter().find(|(i, _, _)| &headers[*i] == w) {
                Some(c) => v.push(c.clone()),
                None if find(w).is_some() => {
                    return Err(err(
                        Some(1),
                        format!(
                        "column `{w}` is not an angle column (angle columns end in _deg or _rad \
                         and are not _sd_ spreads); angle columns are: {}", available()
                    ),
                    ))
                }
                None => {
                    return Err(err(
                        Some(1),
                        format!("no column `{w}`; angle columns are: {}", available()),
                    ))
                }
            }
        }
        v
    };
    let hs_col = (shape == Shape::TimeSeries)
        .then(|| find(HEEL_STRIKE_COLUMN))
        .flatten();
    let mut abscissa = Vec::new();
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); chosen.len()];
    let mut heel = hs_col.map(|_| Vec::new());
    let mut rec = csv::StringRecord::new();
    loop {
        match rdr.read_record(&mut rec) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(err(csv_line(&e, rdr.get_ref()), csv_message(&e))),
        }
        let line = rec.position().map(|p| rdr.get_ref().line_of(p.byte()));
        let cell = |i: usize| -> Result<f64, GaitError> {
            let text = rec.get(i).unwrap_or("");
            let v: f64 = text.parse().map_err(|_| {
                err(
                    line,
                    format!("column {}: \"{}\" is not a number", headers[i], text),
                )
            })?;
            if !v.is_finite() {
                return Err(err(
                    line,
                    format!("column {}: \"{}\" is not a finite number", headers[i], text),
                ));
            }
            Ok(v)
        };
        let x = cell(xcol)?;
        if let Some(&prev) = abscissa.last() {
            if !(x > prev) {
                return Err(err(
                    line,
                    format!(
                        "{} {} is not after the previous row's {} (it must increase)",
                        headers[xcol], x, prev
                    ),
                ));
            }
        }
        abscissa.push(x);
        for (k, (i, _, unit)) in chosen.iter().enumerate() {
            let v = cell(*i)?;
            // A full turn in either unit: no joint goes further, and a degree column labelled
            // radians (which `unit_warning` reports) stays below it.
            if v.abs() > MAX_ANGLE_VALUE {
                return Err(err(
                    line,
                    format!(
                        "column {}: {} is beyond any joint angle (expected |value| ≤ {MAX_ANGLE_VALUE}, in the column's unit)",
                        headers[*i],
                        rec.get(*i).unwrap_or("").trim()
                    ),
                ));
            }
            values[k].push(match unit {
                AngleUnit::Degrees => v.to_radians(),
                AngleUnit::Radians => v,
            });
        }
        if let (Some(i), Some(h)) = (hs_col, heel.as_mut()) {
            match cell(i)? {
                0.0 => h.push(false),
                1.0 => h.push(true),
                v => {
                    return Err(err(
                        line,
                        format!("column {HEEL_STRIKE_COLUMN}: {v} is not 0 or 1"),
                    ))
                }
            }
        }
    }
    if abscissa.is_empty() {
        return Err(err(None, "the file has a header but no data rows".into()));
    }
    if shape == Shape::PercentCycle {
        let (a, b) = (abscissa[0], abscissa[abscissa.len() - 1]);
        if a != 0.0 || b != 100.0 {
            return Err(err(
                None,
                format!("{PERCENT_COLUMN} runs from {a} to {b}; a cycle must span 0 to 100"),
            ));
        }
    }
    let mut warnings = Vec::new();
    let columns = chosen
        .into_iter()
        .zip(values)
        .map(|((i, joint, unit), values_rad)| {
            if let Some(w) = unit_warning(&headers[i], unit, &values_rad) {
                warnings.push(format!("{file}: {w}"));
            }
            AngleColumn {
                header: headers[i].clone(),
                joint,
                unit,
                values_rad,
            }
        })
        .collect();
    Ok(GaitData {
        file: file.to_string(),
        shape,
        abscissa,
        columns,
        heel_strike: heel,
        warnings,
    })
}

/// A warning when the values do not look like the unit the column claims. Joint angles in
/// gait span tens of degrees; all values within ±π "degrees" look like radians, and any value
/// beyond 2π "radians" looks like degrees.
fn unit_warning(header: &str, unit: AngleUnit, rad: &[f64]) -> Option<String> {
    let max_abs = rad.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    match unit {
        AngleUnit::Degrees if max_abs.to_degrees() <= std::f64::consts::PI => Some(format!(
            "column {header}: every value is within ±{:.2}, which looks like radians, not degrees",
            max_abs.to_degrees()
        )),
        AngleUnit::Radians if max_abs > 2.0 * std::f64::consts::PI => Some(format!(
            "column {header}: values reach {max_abs:.1}, which looks like degrees, not radians"
        )),
        _ => None,
    }
}

fn csv_line<R>(e: &csv::Error, lines: &Newlines<R>) -> Option<u64> {
    e.position().map(|p| lines.line_of(p.byte()))
}

/// A reader that notes where every `\n` is, so that a byte offset gives its line. The csv
/// crate's own line count is one short per CRLF line ending before the record
/// (BurntSushi/rust-csv#395), and the shipped curves have CRLF endings.
struct Newlines<R> {
    inner: R,
    offset: u64,
    at: Vec<u64>,
}

impl<R> Newlines<R> {
    fn new(inner: R) -> Self {
        Self {
            inner,
            offset: 0,
            at: Vec::new(),
        }
    }

    /// The 1-based line of the record starting at byte offset `byte`. With CRLF endings the
    /// csv crate starts a record at the `\n` of the one before, so a newline *at* the offset
    /// ends the previous line too.
    fn line_of(&self, byte: u64) -> u64 {
        1 + self.at.partition_point(|&n| n <= byte) as u64
    }
}

impl<R: Read> Read for Newlines<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let start = self.offset;
        self.at.extend(
            buf[..n]
                .iter()
                .enumerate()
                .filter(|(_, &b)| b == b'\n')
                .map(|(i, _)| start + i as u64),
        );
        self.offset += n as u64;
        Ok(n)
    }
}

fn csv_message(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => {
            format!("row has {len} fields, the header has {expected_len}")
        }
        csv::ErrorKind::Utf8 { .. } => "the file is not UTF-8 text (is it a CSV file?)".into(),
        _ => e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str, wanted: &[&str]) -> Result<GaitData, GaitError> {
        let w: Vec<String> = wanted.iter().map(|s| s.to_string()).collect();
        parse_csv(text.as_bytes(), "g.csv", &w)
    }

    #[test]
    fn joint_names_drop_mean_and_unit() {
        assert_eq!(
            joint_name("knee_flexion_mean_deg"),
            Some(("knee_flexion".into(), AngleUnit::Degrees))
        );
        assert_eq!(
            joint_name("hip_rad"),
            Some(("hip".into(), AngleUnit::Radians))
        );
        assert_eq!(joint_name("knee_flexion_sd_deg"), None);
        assert_eq!(joint_name("percent_gait_cycle"), None);
        assert_eq!(joint_name("_deg"), None);
    }

    #[test]
    fn reads_every_angle_column_in_radians() {
        let d = parse(
            "percent_gait_cycle,a_mean_deg,a_sd_deg,b_rad\n0,90,1,0.5\n100,180,1,0.6\n",
            &[],
        )
        .unwrap();
        assert_eq!(d.shape, Shape::PercentCycle);
        let names: Vec<_> = d.columns.iter().map(|c| c.joint.as_str()).collect();
        assert_eq!(names, ["a", "b"]);
        assert!((d.columns[0].values_rad[1] - std::f64::consts::PI).abs() < 1e-15);
    }

    #[test]
    fn lines_are_counted_alike_with_crlf_and_lf_endings() {
        let lf = "percent_gait_cycle,k_deg\n0,1\n2,2\n50,NaN\n100,3\n";
        for text in [lf.to_string(), lf.replace('\n', "\r\n")] {
            let e = parse(&text, &[]).unwrap_err();
            assert!(e.to_string().starts_with("g.csv:4: "), "{e}");
            let e = parse(&text.replacen("2,2", "2,2,9", 1), &[]).unwrap_err();
            assert!(e.to_string().starts_with("g.csv:3: "), "{e}");
        }
    }

    #[test]
    fn angles_beyond_a_full_turn_are_refused() {
        let e = parse("percent_gait_cycle,k_deg\n0,1\n50,1e300\n100,3\n", &[]).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("g.csv:3: column k_deg: 1e300 is beyond any joint angle"),
            "{e}"
        );
        assert!(parse("percent_gait_cycle,k_deg\n0,-360\n50,360\n100,3\n", &[]).is_ok());
    }

    #[test]
    fn bad_cells_name_file_line_and_column() {
        let e = parse("percent_gait_cycle,k_deg\n0,1\n50,n/a\n100,3\n", &[]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "g.csv:3: column k_deg: \"n/a\" is not a number"
        );
        let e = parse("percent_gait_cycle,k_deg\n0,1\n50,NaN\n100,3\n", &[]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "g.csv:3: column k_deg: \"NaN\" is not a finite number"
        );
    }

    #[test]
    fn a_missing_column_lists_the_angle_columns() {
        let e = parse(
            "percent_gait_cycle,knee_mean_deg,hip_mean_deg\n0,1,2\n100,1,2\n",
            &["kne_mean_deg"],
        )
        .unwrap_err();
        assert!(
            e.message.contains(
                "no column `kne_mean_deg`; angle columns are: knee_mean_deg, hip_mean_deg"
            ),
            "{e}"
        );
    }

    #[test]
    fn percent_must_increase_and_span_the_cycle() {
        let e = parse("percent_gait_cycle,k_deg\n0,10\n50,20\n40,30\n100,5\n", &[]).unwrap_err();
        assert_eq!(e.line, Some(4));
        let e = parse("percent_gait_cycle,k_deg\n0,10\n50,20\n98,5\n", &[]).unwrap_err();
        assert!(e.message.contains("runs from 0 to 98"), "{e}");
    }

    #[test]
    fn unit_mismatches_warn() {
        let d = parse("percent_gait_cycle,k_deg\n0,0.1\n100,1.2\n", &[]).unwrap();
        assert!(
            d.warnings[0].contains("looks like radians"),
            "{:?}",
            d.warnings
        );
        let d = parse("percent_gait_cycle,k_rad\n0,10\n100,60\n", &[]).unwrap();
        assert!(
            d.warnings[0].contains("looks like degrees"),
            "{:?}",
            d.warnings
        );
    }

    #[test]
    fn empty_and_header_only_files_are_refused() {
        assert!(parse("", &[]).unwrap_err().message.contains("empty"));
        assert!(parse("percent_gait_cycle,k_deg\n", &[])
            .unwrap_err()
            .message
            .contains("no data rows"));
    }

    #[test]
    fn heel_strikes_must_be_zero_or_one() {
        let e = parse("time_s,heel_strike,k_deg\n0,1,5\n0.1,2,6\n", &[]).unwrap_err();
        assert!(e.message.contains("2 is not 0 or 1"), "{e}");
    }
}
