//! The command-line stages. Each module has its `Args` (parsed by clap in `src/bin/ccp.rs`)
//! and a `run` that validates them, reads the inputs, calls the library and writes the
//! outputs. Everything that touches files, streams or the terminal lives here.

pub mod calibrate;
pub mod completions;
pub mod export;
pub mod fit_dmp;
pub mod inspect;
pub mod io;
pub mod learn_ccp;
pub mod make_pilot;
pub mod pilot;
pub mod recover;
pub mod report;
pub mod rollout;
pub mod run;
pub mod sim_nodes;

/// A clap value parser for a [`Choice`](ccp::config::Choice): `--help` and shell completions
/// list the values, and a wrong one gets the library's message (which names the valid ones).
#[derive(Clone, Copy)]
pub struct ChoiceParser<T>(std::marker::PhantomData<T>);

impl<T> ChoiceParser<T> {
    /// The parser of `T`'s values.
    pub fn new() -> Self {
        Self(std::marker::PhantomData)
    }
}

impl<T> Default for ChoiceParser<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: ccp::config::Choice + Clone> clap::builder::TypedValueParser for ChoiceParser<T> {
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<T, clap::Error> {
        let s = value.to_string_lossy();
        T::parse(&s).map_err(|m| {
            let name = arg.map_or("the value".to_string(), |a| {
                format!("--{}", a.get_long().unwrap_or_else(|| a.get_id().as_str()))
            });
            clap::Error::raw(
                clap::error::ErrorKind::ValueValidation,
                format!("invalid value '{s}' for {name}: {m}\n"),
            )
            .with_cmd(cmd)
        })
    }

    fn possible_values(
        &self,
    ) -> Option<Box<dyn Iterator<Item = clap::builder::PossibleValue> + '_>> {
        Some(Box::new(
            T::ALL
                .iter()
                .map(|v| clap::builder::PossibleValue::new(v.name())),
        ))
    }
}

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

/// The longest gait-cycle period accepted on the command line, s (the slowest walking in the
/// shipped clinical data is about 1.5 s).
pub const MAX_PERIOD_S: f64 = 60.0;

/// A clap value parser for a gait-cycle period: a finite number in (0, [`MAX_PERIOD_S`]] s.
pub fn period_s(s: &str) -> Result<f64, String> {
    let v = positive_f64(s)?;
    match v <= MAX_PERIOD_S {
        true => Ok(v),
        false => Err(format!(
            "a gait cycle of {v:e} s? expected at most {MAX_PERIOD_S} s"
        )),
    }
}
