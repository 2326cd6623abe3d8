//! `ccp calibrate`: each joint's zero and direction through its commercial drive
//! (`drive::calibrate`), written to a `calibration` artifact for `run --calibration FILE`.

use anyhow::{anyhow, bail, Result};
use ccp::can::field::FieldBus;
use ccp::can::spec::BusSpec;
use ccp::config::RunConfig;
use ccp::drive::calibrate::{calibrate, calibration_entries, Procedure};
use ccp::drive::DriveBus;
use ccp::platform::Platform;
use ccp::runtime::{plan, WallClock};
use std::path::PathBuf;

/// Arguments of `ccp calibrate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Field bus of the drives: `slcan:<device>[@bitrate]` or `socketcan:<iface>`; one per leg
    /// (`left=<bus>,right=<bus>`, or `NAME(JOINT,…)=<bus>,…`) calibrates each group's drives
    /// on its bus in turn, into one file.
    #[arg(long)]
    pub bus: String,
    /// Joints: knee (1 joint, the default) or hualex (4 joints).
    #[arg(long, default_value = "knee", value_name = "knee|hualex")]
    pub plant: String,
    /// The drives, as for `run --drive` (the configuration's `drives` sets them per joint).
    #[arg(long, value_name = "ak-mit|cia402", value_parser = ["ak-mit", "cia402"])]
    pub drive: Option<String>,
    /// Run configuration with the `drives` (and `rate_hz`, `safety.state_timeout_s`).
    #[arg(long, value_name = "RUN.ron")]
    pub config: Option<PathBuf>,
    /// Seconds to hold the zero pose (straight leg) after the drives start.
    #[arg(long, value_name = "S", default_value_t = 1.0, value_parser = super::positive_f64)]
    pub hold: f64,
    /// Seconds to flex each joint after the hold.
    #[arg(long, value_name = "S", default_value_t = 3.0, value_parser = super::positive_f64)]
    pub flex: f64,
    /// The calibration file to write (`kind: "calibration"`, schemas/calibration.md).
    #[arg(short, long, value_name = "CALIBRATION.ron")]
    pub output: PathBuf,
}

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    let spec = BusSpec::parse(&args.bus).map_err(|e| anyhow!("--bus: {e}"))?;
    let grouped = matches!(spec, BusSpec::Groups(_));
    if !spec.is_field() {
        bail!("--bus: calibrate measures real drives: expected slcan:<device>[@bitrate] or socketcan:<iface>, not `{}`", args.bus);
    }
    let platform = Platform::parse(&args.plant).map_err(|e| anyhow!("--plant: {e}"))?;
    let config = match &args.config {
        Some(p) => {
            let input = super::io::read_artifact(p)?;
            RunConfig::parse(input.text()?)
                .map_err(|e| anyhow!(super::io::located(&input.name, &e)))?
        }
        None => RunConfig::default(),
    };
    let joints = platform.joints();
    let mut entries = config.drives.clone();
    plan::drive_entries(&mut entries, args.drive.as_deref(), None, joints)?;
    if entries.is_empty() {
        bail!("calibrate: no drives: give --drive ak-mit|cia402 or a --config with `drives`");
    }
    let cal_entries = calibration_entries(&entries);
    let timeouts = plan::state_timeouts(&config, joints);
    // One bus (one group of every joint), or one per group of joints (`left=…,right=…`):
    // each group's drives are calibrated on their own bus, one group after the other, into
    // one file. Every joint has a plan, in joint order.
    let buses = plan::bus_groups(&spec, joints)?;
    let on: Vec<&[usize]> = buses.iter().map(|b| b.joints.as_slice()).collect();
    let plans =
        ccp::drive::plan::plans_on_buses(&cal_entries, joints, &timeouts, config.rate_hz, &on)?
            .ok_or_else(|| anyhow!("calibrate: no drives"))?;
    let inputs: Vec<&std::path::Path> = args.config.as_deref().into_iter().collect();
    let out = super::io::Output::create(Some(&args.output), &inputs)?;
    let mut fields = Vec::with_capacity(buses.len());
    for b in &buses {
        let f = FieldBus::open(&b.spec).map_err(|e| match grouped {
            true => anyhow!("--bus: group `{}`: {e}", b.name),
            false => anyhow!("--bus: {e}"),
        })?;
        fields.push(f);
    }
    let mut all: Option<ccp::drive::calibrate::Calibration> = None;
    for (b, field) in buses.iter().zip(fields) {
        let mine: Vec<_> = b.joints.iter().map(|&j| plans[j]).collect();
        let mut bus = DriveBus::new(field, &mine)
            .and_then(|d| d.with_joints(&b.joints))
            .map_err(|e| anyhow!("drives: {e}"))?;
        let names: Vec<&str> = b.joints.iter().map(|&j| joints[j].name).collect();
        if grouped {
            eprintln!(
                "calibrate: bus `{}` ({}): {}",
                b.name,
                b.spec,
                names.join(", ")
            );
        }
        let c = calibrate_bus(args, &config, &mut bus, &names, &cal_entries)?;
        match &mut all {
            None => all = Some(c),
            Some(a) => a.joints.extend(c.joints),
        }
    }
    let c = all.ok_or_else(|| anyhow!("calibrate: no drives"))?;
    for (name, j) in &c.joints {
        eprintln!(
            "calibrate: {name}: {} id {}, {}, zero offset {:.4} rad ({:.2}°), invert {}, travel {:.1}°",
            j.drive,
            j.can_id,
            j.method,
            j.zero_offset_rad,
            j.zero_offset_rad.to_degrees(),
            j.invert,
            j.travel_rad.to_degrees()
        );
    }
    out.commit(c.to_ron().as_bytes())?;
    eprintln!("calibrate: wrote {}", args.output.display());
    Ok(())
}

/// The calibration procedure on one bus's drives.
fn calibrate_bus(
    args: &Args,
    config: &RunConfig,
    bus: &mut DriveBus<FieldBus>,
    names: &[&str],
    cal_entries: &std::collections::BTreeMap<String, ccp::drive::plan::DriveEntry>,
) -> Result<ccp::drive::calibrate::Calibration> {
    let procedure = Procedure {
        hold_s: args.hold,
        flex_s: args.flex,
        min_travel_rad: 10f64.to_radians(),
        dt_ns: (1e9 / config.rate_hz).round() as u64,
        startup_timeout_ns: 2_000_000_000,
    };
    let hold = args.hold;
    let flex = args.flex;
    calibrate(
        bus,
        &mut WallClock::new(0),
        names,
        cal_entries,
        &procedure,
        &mut |phase| match phase {
            "hold" => eprintln!("calibrate: hold the zero pose (leg straight) for {hold} s"),
            _ => eprintln!("calibrate: now flex each joint (about 30°) within {flex} s"),
        },
    )
    .map_err(|e| anyhow!("{}: {e}", args.bus))
}
