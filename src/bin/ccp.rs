//! The `ccp` command: parses the command line and dispatches to a stage in `cmd`.
//! Exit codes: 0 success (also when a downstream reader closed the pipe, or a run stopped by a
//! signal), 1 a run that ended in the safe state (a safety stop), 2 any error (bad input,
//! unwritable output, a session write error).

use clap::{CommandFactory, Parser, Subcommand};
use std::process::ExitCode;

// The stages live beside the library, not in it: the library's API has no command-line types
// (clap, indicatif and signal-hook are the binary's).
#[path = "../cmd/mod.rs"]
mod cmd;

/// Coupled cooperative primitives for lower-limb exoskeletons.
///
/// Stages exchange RON and MCAP artifacts: fit-dmp (gait CSV → model.ron) → run (the controller
/// over a simulated or field CAN bus → session.mcap) → learn-ccp (sessions → Θ.ron) → report
/// (the paper's tables and figures). Wherever a file is read or written, `-` means standard
/// input or output.
#[derive(Parser, Debug)]
#[command(name = "ccp", version = ccp::FULL_VERSION, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per process: the size of the largest variant (`run`'s arguments) costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
enum Command {
    /// Fit a DMP per joint to a clinical gait CSV (LWR or least squares).
    FitDmp(cmd::fit_dmp::Args),
    /// Integrate a fitted model over one cycle and write the trajectory as CSV.
    Rollout(cmd::rollout::Args),
    /// Make a pilot file (body, gait curves, straps) from a gait CSV and body measurements.
    MakePilot(cmd::make_pilot::Args),
    /// Run the controller over a (simulated) CAN bus and record an MCAP session.
    Run(cmd::run::Args),
    /// Put the simulated node controllers and plant on a field bus (SLCAN, SocketCAN).
    SimNodes(cmd::sim_nodes::Args),
    /// Measure each joint's zero and direction through its commercial drive (calibration.ron).
    Calibrate(cmd::calibrate::Args),
    /// Learn Θ offline from logged sessions: one update from the logged roll-outs, or a whole
    /// learning run replayed over a recorded walk.
    LearnCcp(cmd::learn_ccp::Args),
    /// Describe an artifact: kind, version, joints, channels, counts, time range.
    Inspect(cmd::inspect::Args),
    /// Write a session as a CSV table: one row per tick, every joint or one, with the events.
    Export(cmd::export::Args),
    /// Rebuild a valid, indexed session from one cut short (a killed run's SESSION.mcap.partial).
    Recover(cmd::recover::Args),
    /// Reproduce the paper's tables and figures (runs the experiments, or reads --from).
    Report(cmd::report::Args),
    /// Print the shell completion script (e.g. `ccp completions bash > ~/.local/share/bash-completion/completions/ccp`).
    Completions(cmd::completions::Args),
    /// Write the manual pages (`ccp man -o DIR`), or print the page of `ccp`.
    Man(cmd::completions::ManArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::FitDmp(a) => cmd::fit_dmp::run(a),
        Command::Rollout(a) => cmd::rollout::run(a),
        Command::MakePilot(a) => cmd::make_pilot::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::SimNodes(a) => cmd::sim_nodes::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::LearnCcp(a) => cmd::learn_ccp::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Recover(a) => cmd::recover::run(a),
        Command::Report(a) => cmd::report::run(a),
        Command::Completions(a) => cmd::completions::run(a, Cli::command()),
        Command::Man(a) => cmd::completions::man(a, Cli::command()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) if e.is::<cmd::run::SafeStateExit>() => {
            eprintln!("ccp: {e}");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("ccp: error: {}", message(&e));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes, `: `-joined as `{:#}` joins them, each cause left out when the
/// text so far already holds it: a library error's message includes its cause's (so that it
/// reads whole on its own), and also returns the cause from `source()` for programs.
fn message(e: &anyhow::Error) -> String {
    ccp::session::with_causes(e.as_ref())
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
