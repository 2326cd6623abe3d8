//! `ccp rollout`: integrates the primitives of a `dmp_model` artifact from their start state
//! over one period and writes the trajectory as CSV: `time_s,phase`, then per joint
//! `<joint>_rad,<joint>_rad_s,<joint>_rad_s2`.

use super::io::{read_artifact, Output};
use super::positive_f64;
use anyhow::{bail, Context, Result};
use ccp::dmp::{Dmp, Integrator, State};
use ccp::model::{sha256_hex, ModelFile};
use std::path::{Path, PathBuf};

/// Largest number of rows a rollout writes.
pub const MAX_ROWS: usize = 10_000_000;

/// Internal integration step when rows are given by `--samples`, s (1 kHz).
pub const INTERNAL_DT_S: f64 = 0.001;

/// Arguments of `ccp rollout`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model written by `ccp fit-dmp`; `-` reads standard input.
    pub model: PathBuf,
    /// Joint to roll out (repeatable); default: every joint of the model.
    #[arg(long = "joint", value_name = "NAME")]
    pub joints: Vec<String>,
    /// N rows equally spaced from 0 to the period inclusive (integrated at 1 kHz internally).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(2..=MAX_ROWS as i64), conflicts_with = "dt")]
    pub samples: Option<u32>,
    /// Integration step and row spacing in seconds [default: 0.001].
    #[arg(long, value_name = "S", value_parser = positive_f64, allow_negative_numbers = true)]
    pub dt: Option<f64>,
    /// Roll out with this period τ instead of the model's (temporal scaling).
    #[arg(long, value_name = "S", value_parser = super::period_s, allow_negative_numbers = true)]
    pub period: Option<f64>,
    /// Refuse a model whose input file changed (or is missing) since it was fitted.
    #[arg(long)]
    pub check_inputs: bool,
    /// Output CSV file; `-` or absent: standard output.
    #[arg(short = 'o', long, value_name = "OUT.csv")]
    pub output: Option<PathBuf>,
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    let output = Output::create(args.output.as_deref(), &[&args.model])?;
    let input = read_artifact(&args.model)?;
    let model = ModelFile::parse(input.text()?).with_context(|| input.name.clone())?;
    if args.check_inputs {
        check_inputs(&model, &input.name)?;
    }
    let prims = select(&model, &args.joints, &input.name)?;
    let period = args.period.unwrap_or(model.period_s);
    let (times, max_dt) = grid(args, period)?;
    let mut columns = Vec::new();
    for (name, dmp) in prims {
        let dmp = dmp.with_period(period)?;
        let mut it = Integrator::new(dmp, max_dt)?;
        columns.push((name, it.sample_at(&times, max_dt)));
    }
    output.commit(&csv_text(&columns, times.len())?)?;
    Ok(())
}

fn check_inputs(model: &ModelFile, model_name: &str) -> Result<()> {
    let src = &model.source.file;
    if src == "-" {
        bail!("{model_name}: fitted from standard input, so its input cannot be checked (--check-inputs)");
    }
    let bytes = std::fs::read(Path::new(src)).with_context(|| {
        format!("{model_name}: its input {src} cannot be read (--check-inputs)")
    })?;
    if sha256_hex(&bytes) != model.source.sha256 {
        bail!("{model_name}: its input {src} was modified after the model was fitted (SHA-256 differs); refit it with `ccp fit-dmp`");
    }
    Ok(())
}

fn select(model: &ModelFile, wanted: &[String], name: &str) -> Result<Vec<(String, Dmp)>> {
    let all = model.primitives().with_context(|| name.to_string())?;
    if wanted.is_empty() {
        return Ok(all);
    }
    wanted
        .iter()
        .map(|w| {
            all.iter().find(|(n, _)| n == w).cloned().ok_or_else(|| {
                let names: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
                anyhow::anyhow!(
                    "{name}: no joint `{w}` (the model has: {})",
                    names.join(", ")
                )
            })
        })
        .collect()
}

fn grid(args: &Args, period: f64) -> Result<(Vec<f64>, f64)> {
    if let Some(n) = args.samples {
        let n = n as usize;
        return Ok((
            (0..n).map(|k| period * k as f64 / (n - 1) as f64).collect(),
            INTERNAL_DT_S,
        ));
    }
    let dt = args.dt.unwrap_or(INTERNAL_DT_S);
    let steps = (period / dt + 1e-9).floor();
    if steps + 1.0 > MAX_ROWS as f64 {
        bail!(
            "--dt {dt:e} s over a period of {period} s gives {:e} rows, more than {MAX_ROWS}",
            steps + 1.0
        );
    }
    Ok(((0..=steps as usize).map(|k| k as f64 * dt).collect(), dt))
}

/// The trajectory as CSV (through `csv::Writer`, so that a joint name with a comma or a quote
/// stays one column).
fn csv_text(columns: &[(String, Vec<State>)], rows: usize) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut record: Vec<String> = vec!["time_s".into(), "phase".into()];
    for (name, _) in columns {
        record.extend([
            format!("{name}_rad"),
            format!("{name}_rad_s"),
            format!("{name}_rad_s2"),
        ]);
    }
    w.write_record(&record)?;
    for r in 0..rows {
        record.clear();
        let first = &columns[0].1[r];
        record.extend([first.t_s.to_string(), first.phase.to_string()]);
        for (_, states) in columns {
            let st = &states[r];
            record.extend([st.y.to_string(), st.dy.to_string(), st.ddy.to_string()]);
        }
        w.write_record(&record)?;
    }
    w.into_inner().map_err(|e| anyhow::anyhow!("{}", e.error()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_joint_name_with_a_comma_or_a_quote_stays_one_column() {
        let st = |t: f64| State {
            t_s: t,
            phase: 1.0 - t,
            y: 0.5,
            dy: -0.25,
            ddy: 2.0,
            z: 0.0,
        };
        let columns = vec![
            ("knee, left".to_string(), vec![st(0.0), st(0.5)]),
            ("hip \"r\"".to_string(), vec![st(0.0), st(0.5)]),
        ];
        let bytes = csv_text(&columns, 2).unwrap();
        let mut r = csv::Reader::from_reader(bytes.as_slice());
        let head: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        assert_eq!(head.len(), 8, "{head:?}");
        assert_eq!(head[2], "knee, left_rad");
        assert_eq!(head[5], "hip \"r\"_rad");
        let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
        assert_eq!(rows.len(), 2);
        assert_eq!(&rows[1][0], "0.5");
        assert_eq!(&rows[1][7], "2");
    }
}
