//! `ccp make-pilot`: a pilot file (`kind: "pilot"`, `schemas/pilot.md`) from a user's own gait
//! CSV (the `fit-dmp` input format: a percent-of-cycle curve or a time series with heel
//! strikes) and body measurements; or, with `--population N`, N seeded pilots who differ
//! within the clinical spread (`sim::population`) as `DIR/P001.ron`, ….

use super::io::{read_artifact, Output};
use super::{positive_f64, warn};
use anyhow::{anyhow, bail, Context, Result};
use ccp::gait::conditions::Speed;
use ccp::gait::cycles::demonstration;
use ccp::gait::{self, Shape};
use ccp::sim::profile::{PilotProfile, ProfileError, SpeedCurves};
use std::path::PathBuf;

/// Arguments of `ccp make-pilot`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gait CSV with hip and knee flexion columns (`hip_flexion_mean_deg` or `hip_deg`, …): a
    /// percent-of-cycle curve or a time series (`time_s`, optional `heel_strike`).
    #[arg(long, value_name = "CSV", required_unless_present = "population", requires_all = ["mass", "height"])]
    pub gait: Option<PathBuf>,
    /// Body mass, kg.
    #[arg(long, value_name = "KG", value_parser = positive_f64, allow_negative_numbers = true)]
    pub mass: Option<f64>,
    /// Body height, m.
    #[arg(long, value_name = "M", value_parser = positive_f64, allow_negative_numbers = true)]
    pub height: Option<f64>,
    /// Make N pilots (`sim::population`) into the folder -o DIR instead.
    #[arg(long, value_name = "N", conflicts_with_all = ["gait", "mass", "height", "name"], requires = "output")]
    pub population: Option<usize>,
    /// Seed of the population.
    #[arg(long, default_value_t = 1, requires = "population")]
    pub seed: u64,
    /// The population's deviations from the mean curves, in clinical SDs.
    #[arg(long, default_value_t = 1.0, requires = "population")]
    pub spread: f64,
    /// The speed group the curves were walked at (very_slow, slow, free, fast, very_fast);
    /// the other speeds walk them at their own cadence.
    #[arg(long, value_name = "NAME", value_parser = Speed::parse, default_value = "free")]
    pub speed: Speed,
    /// The pilot's name [default: the CSV's file stem].
    #[arg(long)]
    pub name: Option<String>,
    /// Output pilot file (`-` or absent: standard output); with --population, the folder.
    #[arg(short = 'o', long, value_name = "PILOT.ron")]
    pub output: Option<PathBuf>,
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    if let Some(n) = args.population {
        return population(args, n);
    }
    let (Some(gait), Some(mass), Some(height)) = (&args.gait, args.mass, args.height) else {
        bail!("give --gait CSV --mass KG --height M, or --population N -o DIR");
    };
    from_gait(args, gait, mass, height)
}

/// `--population N -o DIR`: the pilots, one file each; a folder that holds pilot files
/// already is refused (no silent mixing of two populations).
fn population(args: &Args, n: usize) -> Result<()> {
    let pilots = ccp::sim::population::population(n, args.seed, args.spread)?;
    let dir = args
        .output
        .as_deref()
        .expect("clap requires -o with --population");
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot make the folder", dir.display()))?;
    if let Some(f) = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the folder", dir.display()))?
        .flatten()
        .find(|e| e.file_name().to_string_lossy().ends_with(".ron"))
    {
        bail!(
            "{}: already holds {}; give an empty or new folder",
            dir.display(),
            f.file_name().to_string_lossy()
        );
    }
    for p in &pilots {
        let path = dir.join(format!("{}.ron", p.body.name));
        Output::create(Some(&path), &[])?.commit(p.to_ron().as_bytes())?;
    }
    eprintln!(
        "{}: {n} pilots (seed {}, spread {} SD)",
        dir.display(),
        args.seed,
        args.spread
    );
    Ok(())
}

fn from_gait(args: &Args, gait: &std::path::Path, mass: f64, height: f64) -> Result<()> {
    let output = Output::create(args.output.as_deref(), &[gait])?;
    let input = read_artifact(gait)?;
    let data = gait::parse_csv(&input.bytes[..], &input.name, &[])?;
    data.warnings.iter().for_each(|w| warn(w));
    let column = |names: &[&str]| {
        data.columns
            .iter()
            .position(|c| names.contains(&c.joint.as_str()))
            .ok_or_else(|| {
                let have: Vec<&str> = data.columns.iter().map(|c| c.header.as_str()).collect();
                anyhow!(
                    "{}: no {} column (the file has: {}); expected e.g. {}_mean_deg",
                    input.name,
                    names[0],
                    have.join(", "),
                    names[0]
                )
            })
    };
    let (hip, knee) = (
        column(&["hip_flexion", "hip"])?,
        column(&["knee_flexion", "knee"])?,
    );
    // A percent curve is one cycle already; its period does not matter here (cadence does).
    let period = matches!(data.shape, Shape::PercentCycle).then_some(1.0);
    let demo = demonstration(&data, period).with_context(|| input.name.clone())?;
    let t_end = demo.times_s[demo.times_s.len() - 1];
    let percent: Vec<f64> = demo.times_s.iter().map(|t| 100.0 * t / t_end).collect();
    let curves = SpeedCurves {
        speed: args.speed,
        percent,
        hip_rad: demo.joints[hip].y_rad.clone(),
        knee_rad: demo.joints[knee].y_rad.clone(),
    };
    let name = match &args.name {
        Some(n) => n.clone(),
        None => gait
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "pilot".into()),
    };
    if demo.cycles > 1 {
        eprintln!(
            "{}: the mean of {} cycles (period {:.3} ± {:.3} s)",
            input.name, demo.cycles, demo.period_s, demo.period_sd_s
        );
    }
    let source = format!(
        "ccp make-pilot --gait {} --mass {} --height {} --speed {} ({} cycle{})",
        input.name,
        mass,
        height,
        args.speed.name(),
        demo.cycles,
        if demo.cycles == 1 { "" } else { "s" }
    );
    let p = PilotProfile::from_curves(&name, height, mass, vec![curves], source).map_err(|e| {
        // A body measurement out of range is the flags', anything else the curve file's.
        let context = match &e {
            ProfileError::Range { field, .. } if field.starts_with("body.") => {
                format!("--mass {mass} --height {height}")
            }
            _ => input.name.clone(),
        };
        anyhow::Error::new(e).context(context)
    })?;
    output.commit(p.to_ron().as_bytes())
}
