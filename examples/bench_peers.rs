//! The `ccp` side of `make bench-peers` (scripts/bench_peers.py): fits one cycle of the shipped
//! knee curve with N kernels (least squares and LWR), rolls the primitive out at 1 kHz and prints
//! one JSON object with the timings, the reproduction error (and the largest deviation of the
//! forcing term from the sum of every kernel) and the demonstration itself, so that
//! the peer libraries are timed on exactly the same samples in the same run.
//!
//! ```text
//! cargo run --release --example bench_peers -- [--kernels 25] [--period 1.1]
//! cargo run --release --example bench_peers -- --steps 110000   # only steps, for callgrind
//! ```
//!
//! Each time is the median over batches of the per-call wall time (`Instant`), after a warm-up.
//! With `--steps N` the program only fits the primitive and takes N integration steps (resetting
//! at the end of each cycle, as `benches/dmp.rs` does), so that `valgrind --tool=callgrind` can
//! count the instructions of a step without the timing loops.

use std::hint::black_box;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use ccp::dmp::{self, Dmp, DmpParams, FitOptions, Integrator, Kernels, Solver};
use ccp::gait::{cycles::demonstration, parse_csv};
use serde_json::json;

const DT_S: f64 = 0.001;
const ROLLOUT_S: f64 = 1.0;

struct Args {
    kernels: usize,
    period_s: f64,
    steps: Option<usize>,
}

fn parse_args() -> Result<Args> {
    let mut args = Args {
        kernels: 25,
        period_s: 1.1,
        steps: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().with_context(|| format!("{flag} needs a value"))?;
        let bad = || format!("{flag}: {value:?} is not a valid value");
        match flag.as_str() {
            "--kernels" => args.kernels = value.parse().with_context(bad)?,
            "--period" => args.period_s = value.parse().with_context(bad)?,
            "--steps" => args.steps = Some(value.parse().with_context(bad)?),
            _ => bail!("unknown argument {flag} (expected --kernels, --period or --steps)"),
        }
    }
    Ok(args)
}

/// One cycle of the shipped knee curve: sample times (s) and angles (rad).
fn knee_cycle(period_s: f64) -> Result<(Vec<f64>, Vec<f64>)> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/gait/schwartz2008_free.csv"
    );
    let bytes = std::fs::read(path).with_context(|| format!("reading {path}"))?;
    let data = parse_csv(&bytes[..], path, &["knee_flexion_mean_deg".to_string()])?;
    let demo = demonstration(&data, Some(period_s)).map_err(anyhow::Error::msg)?;
    Ok((demo.times_s, demo.joints[0].y_rad.clone()))
}

/// Median over `batches` of the mean time of one call of `f` in a batch of `per_batch`, in s.
fn median_s(per_batch: usize, batches: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..per_batch {
        f();
    }
    let mut times: Vec<f64> = (0..batches)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..per_batch {
                f();
            }
            start.elapsed().as_secs_f64() / per_batch as f64
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Positions at 0, Δt, 2Δt, … (`steps` + 1 of them) from the start state.
fn rollout(it: &mut Integrator, steps: usize) -> Vec<f64> {
    it.reset();
    let mut y = Vec::with_capacity(steps + 1);
    y.push(it.state().y);
    for _ in 0..steps {
        y.push(it.step().y);
    }
    y
}

/// RMSE (degrees) of a 1 kHz rollout over the cycle at the demonstration's sample times.
fn rmse_deg(d: &Dmp, t: &[f64], y: &[f64]) -> Result<f64> {
    let mut it = Integrator::new(d.clone(), DT_S)?;
    let steps = ((t[t.len() - 1] - t[0]) / DT_S).round() as usize;
    let out = rollout(&mut it, steps);
    let sq: f64 = t
        .iter()
        .zip(y)
        .map(|(&ti, &yi)| (out[((ti - t[0]) / DT_S).round() as usize] - yi).powi(2))
        .sum();
    Ok((sq / t.len() as f64).sqrt().to_degrees())
}

/// The largest |f − f_full| over 10 001 phases among the centres, where f_full sums every
/// kernel with `f64::exp` (no skipping, no inlined exponential): what the fast forcing term
/// gives up.
fn forcing_max_abs_error(d: &Dmp) -> f64 {
    let k = d.kernels();
    let x_min = k.centres().iter().fold(1.0f64, |m, &c| m.min(c));
    let full = |x: f64| {
        let (mut a, mut s) = (0.0, 0.0);
        for ((&c, &h), &w) in k.centres().iter().zip(k.widths()).zip(d.weights()) {
            let psi = (-h * (x - c) * (x - c)).exp();
            (a, s) = (a + w * psi, s + psi);
        }
        x * a / s
    };
    (0..=10_000)
        .map(|i| x_min + (1.0 - x_min) * i as f64 / 10_000.0)
        .map(|x| (d.forcing(x).0 - full(x)).abs())
        .fold(0.0, f64::max)
}

/// Steps a fresh integrator `n` times, restarting at the end of each cycle.
fn step_loop(it: &mut Integrator, n: usize, period_s: f64) {
    for _ in 0..n {
        if it.state().t_s > period_s {
            it.reset();
        }
        black_box(it.step());
    }
}

/// The machine's yardsticks for docs/performance.md: one `f64::exp` (independent calls, as the
/// kernels of a step are) and one dependent f64 addition (4 cycles on x86-64 cores since
/// Skylake, so a quarter of it is one clock cycle).
fn yardsticks() -> (f64, f64) {
    let exp_s = median_s(1, 21, || {
        let mut sum = 0.0;
        for i in 0..1000 {
            sum += black_box(-(i as f64) * 0.04).exp();
        }
        black_box(sum);
    }) / 1000.0;
    let add_s = median_s(1, 21, || {
        let mut v = black_box(0.0f64);
        let k = black_box(1e-9);
        for _ in 0..100_000 {
            v += k;
        }
        black_box(v);
    }) / 100_000.0;
    (exp_s, add_s)
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let (t, y) = knee_cycle(args.period_s)?;
    let opts = |solver| -> Result<FitOptions> {
        Ok(FitOptions {
            params: DmpParams::default(),
            kernels: Kernels::paper(args.kernels, DmpParams::default().alpha_x)?,
            solver,
        })
    };
    let (ls, lwr) = (opts(Solver::Ls)?, opts(Solver::Lwr)?);
    let d = dmp::fit(&ls, &t, &y)?;
    let mut it = Integrator::new(d.clone(), DT_S)?;
    if let Some(n) = args.steps {
        step_loop(&mut it, n, args.period_s);
        return Ok(());
    }
    let d_lwr = dmp::fit(&lwr, &t, &y)?;
    let fit_ls_s = median_s(200, 21, || {
        black_box(dmp::fit(black_box(&ls), &t, &y).ok());
    });
    let fit_lwr_s = median_s(200, 21, || {
        black_box(dmp::fit(black_box(&lwr), &t, &y).ok());
    });
    // A following curve: the grid's work kept in a `Fitter` (as `fit-dmp` fits its columns).
    let (mut kept_ls, mut kept_lwr) = (dmp::Fitter::new(&ls)?, dmp::Fitter::new(&lwr)?);
    let fit_ls_kept_s = median_s(200, 21, || {
        black_box(kept_ls.fit(&t, &y).ok());
    });
    let fit_lwr_kept_s = median_s(200, 21, || {
        black_box(kept_lwr.fit(&t, &y).ok());
    });
    let steps = (ROLLOUT_S / DT_S).round() as usize;
    let rollout_s = median_s(20, 21, || {
        black_box(rollout(&mut it, steps));
    });
    it.reset();
    let step_s = median_s(100_000, 21, || step_loop(&mut it, 1, args.period_s));
    let (exp_s, add_latency_s) = yardsticks();
    let out = json!({
        "library": "ccp",
        "kernels": args.kernels,
        "period_s": args.period_s,
        "dt_s": DT_S,
        "rollout_duration_s": ROLLOUT_S,
        "fit_ls_s": fit_ls_s,
        "fit_lwr_s": fit_lwr_s,
        "fit_ls_kept_s": fit_ls_kept_s,
        "fit_lwr_kept_s": fit_lwr_kept_s,
        "rollout_s": rollout_s,
        "step_s": step_s,
        "rmse_ls_deg": rmse_deg(&d, &t, &y)?,
        "rmse_lwr_deg": rmse_deg(&d_lwr, &t, &y)?,
        "forcing_max_abs_error": forcing_max_abs_error(&d),
        "forcing_max_abs_weight": d.weights().iter().fold(0.0f64, |m, w| m.max(w.abs())),
        "libm_exp_s": exp_s,
        "dependent_add_s": add_latency_s,
        "demo": {
            "t_s": t,
            "y_deg": y.iter().map(|v| v.to_degrees()).collect::<Vec<_>>(),
        },
    });
    println!("{out}");
    Ok(())
}
