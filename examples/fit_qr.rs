//! The least-squares fit by a QR factorisation of the design matrix (faer) against ccp's
//! ridge-guarded normal equations: the condition numbers, the difference of the weights and
//! the time of each, on the shipped hip and knee curves of every walking speed (51 samples
//! of a 1.1 s cycle, as `fit-dmp --period 1.1`).
//!
//! ```text
//! cargo run --profile bench --example fit_qr [-- --kernels N]
//! ```
//!
//! Φ is the 1,001 × N matrix of the normalised features φ_i(x_k) = Ψ_i(x_k) x_k / Σ_j Ψ_j(x_k)
//! on the fit grid ([`Kernels::features`]: every kernel, libm's exponential, as
//! `dmp::fit::plain`); the targets are `dmp::fit`'s. The QR fit solves min ‖Φ w − f‖ without
//! the normal equations' ridge δ = 10⁻¹⁰ · tr(ΦᵀΦ)/N, so the printed difference of the weights
//! holds the ridge's effect as well as the two methods' rounding. docs/performance.md,
//! "Fitting", has the numbers and why the normal equations stay.

use ccp::dmp::{self, DmpParams, FitOptions, Fitter, ForcingTargets, Kernels, Solver};
use ccp::gait::conditions::Speed;
use ccp::gait::{cycles::demonstration, parse_csv, shipped};
use faer::linalg::solvers::SolveLstsq;
use faer::Mat;
use std::hint::black_box;
use std::time::Instant;

/// The median of `reps` timings of `f`, µs.
fn median_us(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n = args
        .iter()
        .position(|a| a == "--kernels")
        .and_then(|i| args.get(i + 1))
        .map_or(25, |v| v.parse().expect("--kernels takes a number"));
    let params = DmpParams::default();
    let opts = FitOptions {
        params,
        kernels: Kernels::paper(n, params.alpha_x).unwrap(),
        solver: Solver::Ls,
    };
    let cols = ["hip_flexion_mean_deg", "knee_flexion_mean_deg"].map(String::from);
    let mut curves = Vec::new();
    for speed in Speed::ALL {
        let data = parse_csv(
            shipped::csv(speed).as_bytes(),
            &shipped::file_name(speed),
            &cols,
        )
        .unwrap();
        let demo = demonstration(&data, Some(1.1)).unwrap();
        for j in demo.joints {
            curves.push((
                format!("{} {}", speed.name(), j.column),
                demo.times_s.clone(),
                j.y_rad,
            ));
        }
    }
    // Φ: the same for every curve (the grid's phases do not depend on the cycle).
    let grid = ForcingTargets::from_cycle(&params, &curves[0].1, &curves[0].2).unwrap();
    let rows = grid.phase.len();
    let mut phi = vec![0.0; n];
    let mut design = Mat::<f64>::zeros(rows, n);
    for (k, &x) in grid.phase.iter().enumerate() {
        opts.kernels.features(x, &mut phi);
        for (i, &p) in phi.iter().enumerate() {
            design[(k, i)] = p;
        }
    }
    let sv = design.singular_values().expect("the SVD of Φ converges");
    let (largest, smallest) = (sv[0], sv[sv.len() - 1]);
    let ata = design.transpose() * &design;
    let ridge = 1e-10 * (0..n).map(|i| ata[(i, i)]).sum::<f64>() / n as f64;
    println!(
        "Φ: {rows} × {n}; singular values {largest:.4e} … {smallest:.4e}: cond(Φ) = {:.4e}, \
         cond(ΦᵀΦ) = {:.4e}; ridge {ridge:.3e} = {:.2e} of σ_min²",
        largest / smallest,
        (largest / smallest).powi(2),
        ridge / (smallest * smallest)
    );
    println!(
        "\n| curve | max \\|w\\| | max \\|w_qr − w_ne\\| | relative | RMSE ne (°) | RMSE qr (°) |"
    );
    println!("|---|---|---|---|---|---|");
    let mut fitter = Fitter::new(&opts).unwrap();
    let mut worst: f64 = 0.0;
    for (name, t, y) in &curves {
        let ne = fitter.fit(t, y).unwrap();
        let ft = ForcingTargets::from_cycle(&params, t, y).unwrap();
        let f = Mat::<f64>::from_fn(rows, 1, |k, _| ft.target[k]);
        let w_qr = design.qr().solve_lstsq(&f);
        let w_qr: Vec<f64> = (0..n).map(|i| w_qr[(i, 0)]).collect();
        let scale = ne.weights().iter().fold(0.0f64, |m, w| m.max(w.abs()));
        let gap = ne
            .weights()
            .iter()
            .zip(&w_qr)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        worst = worst.max(gap / scale);
        let qr = dmp::Dmp::new(
            params,
            opts.kernels.clone(),
            w_qr,
            ne.start_rad(),
            ne.goal_rad(),
            ne.period_s(),
        )
        .unwrap();
        let rmse = |d: &dmp::Dmp| {
            dmp::fit::reproduction(d, t, y)
                .unwrap()
                .rmse_rad
                .to_degrees()
        };
        println!(
            "| {name} | {scale:.3} | {gap:.2e} | {:.2e} | {:.6} | {:.6} |",
            gap / scale,
            rmse(&ne),
            rmse(&qr)
        );
    }
    println!("\nlargest relative difference of the weights: {worst:.2e}");

    let (t, y) = (&curves[1].1, &curves[1].2);
    let ft = ForcingTargets::from_cycle(&params, t, y).unwrap();
    let f = Mat::<f64>::from_fn(rows, 1, |k, _| ft.target[k]);
    let reps = 301;
    let qr_solve = median_us(reps, || {
        black_box(design.qr().solve_lstsq(&f));
    });
    let qr_whole = median_us(reps, || {
        let ft = ForcingTargets::from_cycle(&params, t, y).unwrap();
        let mut design = Mat::<f64>::zeros(rows, n);
        let mut phi = vec![0.0; n];
        for (k, &x) in ft.phase.iter().enumerate() {
            opts.kernels.features(x, &mut phi);
            for (i, &p) in phi.iter().enumerate() {
                design[(k, i)] = p;
            }
        }
        let f = Mat::<f64>::from_fn(rows, 1, |k, _| ft.target[k]);
        black_box(design.qr().solve_lstsq(&f));
    });
    let ne_first = median_us(reps, || {
        black_box(dmp::fit(&opts, t, y).unwrap());
    });
    let ne_next = median_us(reps, || {
        black_box(fitter.fit(t, y).unwrap());
    });
    println!(
        "\ntime, median of {reps} (the knee curve of very slow walking… the second curve):\n\
         - faer QR of Φ and the solve, Φ given: {qr_solve:.1} µs\n\
         - a QR fit from the samples (targets, Φ with libm's exp, QR, solve): {qr_whole:.1} µs\n\
         - ccp's fit from scratch (dmp::fit: the grid's work and the fit): {ne_first:.1} µs\n\
         - ccp's fit with the grid's work kept (Fitter::fit): {ne_next:.1} µs"
    );
}
