//! The command-line stages. Each module has its `Args` (parsed by clap in `src/bin/ccp.rs`)
//! and a `run` that validates them, reads the inputs, calls the library and writes the
//! outputs. Everything that touches files, streams or the terminal lives here.

pub mod fit_dmp;
pub mod inspect;
pub mod io;
pub mod learn_ccp;
pub mod recover;
pub mod report;
pub mod rollout;
pub mod run;
pub mod sim_nodes;

/// Prints a warning on standard error.
pub fn warn(message: &str) {
    eprintln!("ccp: warning: {message}");
}

/// A clap value parser for a finite number greater than zero.
pub fn positive_f64(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        Ok(v) => Err(format!("must be a finite number greater than 0, got {v}")),
        Err(_) => Err(format!("\"{s}\" is not a number")),
    }
}
