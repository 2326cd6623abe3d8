//! `ccp fit-dmp`: fits one primitive per angle column of a clinical gait CSV and writes them
//! as one `dmp_model` RON artifact (standard output unless `-o` names a file). Prints each fit's
//! quality on standard error.

use super::io::{read_artifact, Input, Output};
use super::{positive_f64, warn};
use anyhow::{Context, Result};
use ccp::dmp::{self, FitOptions, Kernels, Solver};
use ccp::gait::conditions::Speed;
use ccp::gait::cycles::{demonstration, Demonstration};
use ccp::gait::{self, GaitData, Shape};
use ccp::model::{self, FitReport, JointModel, ModelFile, Source};
use std::path::PathBuf;

/// Arguments of `ccp fit-dmp`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gait CSV: a percent-of-cycle curve (`percent_gait_cycle` column) or a time series
    /// (`time_s`, optional `heel_strike`); `-` reads standard input.
    pub csv: PathBuf,
    /// Angle column to fit (repeatable); default: every column ending in _deg or _rad that is not
    /// an _sd_ spread.
    #[arg(long = "column", value_name = "NAME")]
    pub columns: Vec<String>,
    /// Number of Gaussian kernels N.
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub kernels: u32,
    /// Kernel standard deviation in normalised time t/τ [default: the paper's 0.0386 at 25
    /// kernels, scaled with the kernel spacing for other N].
    #[arg(long, value_name = "SIGMA", value_parser = positive_f64)]
    pub kernel_sigma: Option<f64>,
    /// Regression of the kernel weights: `ls` (global least squares, more accurate) or `lwr`
    /// (the paper's locally weighted regression).
    #[arg(long, value_enum, default_value_t = SolverArg::Ls)]
    pub solver: SolverArg,
    /// Gait-cycle period τ in seconds (percent curves; cuts a time series without heel strikes).
    #[arg(long, value_name = "S", value_parser = super::period_s, allow_negative_numbers = true, conflicts_with_all = ["speed", "leg_length"])]
    pub period: Option<f64>,
    /// Walking-speed group of Schwartz et al. (2008): very_slow, slow, free, fast, very_fast;
    /// with --leg-length it gives the period.
    #[arg(long, value_name = "NAME", value_parser = Speed::parse, requires = "leg_length")]
    pub speed: Option<Speed>,
    /// The pilot's leg length L in metres (with --speed).
    #[arg(long, value_name = "M", value_parser = positive_f64, allow_negative_numbers = true, requires = "speed")]
    pub leg_length: Option<f64>,
    /// Output RON file; `-` or absent: standard output.
    #[arg(short = 'o', long, value_name = "OUT.ron")]
    pub output: Option<PathBuf>,
}

/// The `--solver` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum SolverArg {
    /// Locally weighted regression (the paper's).
    Lwr,
    /// Global least squares over the same features.
    Ls,
}

impl From<SolverArg> for Solver {
    fn from(s: SolverArg) -> Self {
        match s {
            SolverArg::Lwr => Solver::Lwr,
            SolverArg::Ls => Solver::Ls,
        }
    }
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    let output = Output::create(args.output.as_deref(), &[&args.csv])?;
    let input = read_artifact(&args.csv)?;
    let data = gait::parse_csv(&input.bytes[..], &input.name, &args.columns)?;
    data.warnings.iter().for_each(|w| warn(w));
    let (period, period_from) = period(args, &data)?;
    let demo = demonstration(&data, period).with_context(|| input.name.clone())?;
    if demo.dropped_samples > 0 {
        warn(&format!(
            "{}: {} samples lie outside every complete cycle and were not used",
            input.name, demo.dropped_samples
        ));
    }
    let model = fit_all(args, &input, &data, &demo, period_from)?;
    output.commit(model.to_ron().as_bytes())?;
    report(&model, &demo);
    Ok(())
}

fn period(args: &Args, data: &GaitData) -> Result<(Option<f64>, String)> {
    if let Some(p) = args.period {
        return Ok((Some(p), format!("--period {p}")));
    }
    if let (Some(speed), Some(leg)) = (args.speed, args.leg_length) {
        if !(0.4..=1.3).contains(&leg) {
            warn(&format!(
                "--leg-length {leg} m is outside the adult range 0.4–1.3 m; is it in metres?"
            ));
        }
        let p = speed.stride_period_s(leg);
        return Ok((
            Some(p),
            format!("--speed {speed} --leg-length {leg} (T = 2/(cadence·sqrt(g/L)) = {p:.4} s)"),
        ));
    }
    let from = match (data.shape, &data.heel_strike) {
        (Shape::TimeSeries, Some(_)) => "heel strikes of the time series",
        _ => "duration of the time series",
    };
    Ok((None, from.to_string()))
}

fn fit_all(
    args: &Args,
    input: &Input,
    data: &GaitData,
    demo: &Demonstration,
    period_from: String,
) -> Result<ModelFile> {
    let params = dmp::DmpParams::default();
    let n = args.kernels as usize;
    let sigma = args
        .kernel_sigma
        .unwrap_or_else(|| dmp::kernels::paper_sigma(n));
    let kernels = Kernels::evenly_in_time(n, params.alpha_x, sigma)?;
    let opts = FitOptions {
        params,
        kernels,
        solver: args.solver.into(),
    };
    // One fitter for every column: the grid's features (and ΦᵀΦ) are computed once.
    let mut fitter = dmp::Fitter::new(&opts)?;
    let mut joints = Vec::new();
    for j in &demo.joints {
        let ctx = || format!("{}: column {}", input.name, j.column);
        let prim = fitter.fit(&demo.times_s, &j.y_rad).with_context(ctx)?;
        let q = dmp::fit::reproduction(&prim, &demo.times_s, &j.y_rad).with_context(ctx)?;
        let report = FitReport {
            samples: demo.times_s.len(),
            nmse: q.nmse,
            max_error_deg: q.max_error_rad.to_degrees(),
            rmse_deg: q.rmse_rad.to_degrees(),
            spread_mean_deg: j.spread_mean_rad.to_degrees(),
            spread_max_deg: j.spread_max_rad.to_degrees(),
        };
        joints.push(JointModel::from_dmp(
            &j.joint,
            &j.column,
            &prim,
            opts.solver.name(),
            sigma,
            report,
        ));
    }
    Ok(ModelFile {
        format_version: model::FORMAT_VERSION,
        kind: model::KIND.into(),
        toolkit_version: ccp::VERSION.into(),
        period_s: demo.period_s,
        source: Source {
            file: input.name.clone(),
            sha256: model::sha256_hex(&input.bytes),
            shape: match data.shape {
                Shape::PercentCycle => "percent_cycle",
                Shape::TimeSeries => "time_series",
            }
            .into(),
            period_from,
            cycles: demo.cycles,
            period_sd_s: demo.period_sd_s,
            dropped_samples: demo.dropped_samples,
        },
        joints,
    })
}

fn report(model: &ModelFile, demo: &Demonstration) {
    if demo.cycles > 1 {
        eprintln!(
            "{}: mean of {} cycles, period {:.4} ± {:.4} s",
            model.source.file, demo.cycles, demo.period_s, demo.period_sd_s
        );
    }
    for j in &model.joints {
        let spread = if demo.cycles > 1 {
            format!(
                ", cycle-to-cycle SD mean {:.2}° max {:.2}°",
                j.fit.spread_mean_deg, j.fit.spread_max_deg
            )
        } else {
            String::new()
        };
        eprintln!(
            "{}: nMSE {:.3e}, max error {:.3}°, RMSE {:.3}° ({} kernels, {}, {} samples, period {:.4} s){spread}",
            j.name,
            j.fit.nmse,
            j.fit.max_error_deg,
            j.fit.rmse_deg,
            j.weights.len(),
            j.solver,
            j.fit.samples,
            model.period_s
        );
    }
}
