//! DMP benchmarks: one integration step at N = 10, 25, 50 kernels, a 25-kernel fit (LS and
//! LWR) of one 51-sample cycle of the shipped knee curve, `fit-dmp`'s fits of the shipped
//! free-walking file (one `Fitter`, its 3 angle curves), and a 1 s rollout at 1 kHz (1000 steps
//! from the start state, positions collected). Run with `make bench`; the numbers are in
//! docs/performance.md.

use ccp::dmp::{self, Dmp, DmpParams, FitOptions, Integrator, Kernels, Solver};
use ccp::gait::{cycles::demonstration, parse_csv};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;

fn knee_cycle() -> (Vec<f64>, Vec<f64>) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/gait/schwartz2008_free.csv"
    );
    let bytes = std::fs::read(path).expect("shipped knee curve");
    let data = parse_csv(&bytes[..], "free", &["knee_flexion_mean_deg".to_string()]).unwrap();
    let demo = demonstration(&data, Some(1.1)).unwrap();
    (demo.times_s, demo.joints[0].y_rad.clone())
}

fn fitted(n: usize) -> Dmp {
    let (t, y) = knee_cycle();
    dmp::fit(&options(n, Solver::Ls), &t, &y).unwrap()
}

/// The paper's `n` kernels with `solver`.
fn options(n: usize, solver: Solver) -> FitOptions {
    FitOptions {
        params: DmpParams::default(),
        kernels: Kernels::paper(n, 2.0).unwrap(),
        solver,
    }
}

fn step(c: &mut Criterion) {
    let mut g = c.benchmark_group("dmp_step_1khz");
    for n in [10, 25, 50] {
        let mut it = Integrator::new(fitted(n), 0.001).unwrap();
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                // Stay within one cycle so the phase covers the kernels, as in a gait cycle.
                if it.state().t_s > 1.1 {
                    it.reset();
                }
                black_box(it.step())
            })
        });
    }
    g.finish();
}

fn fit(c: &mut Criterion) {
    let (t, y) = knee_cycle();
    let mut g = c.benchmark_group("dmp_fit_25_kernels_51_samples");
    for solver in [Solver::Ls, Solver::Lwr] {
        let opts = options(25, solver);
        g.bench_function(solver.name(), |b| {
            b.iter(|| dmp::fit(black_box(&opts), &t, &y).unwrap())
        });
    }
    g.finish();
    // What `fit-dmp` runs on the shipped free-walking file: one `Fitter` (the grid's work) and
    // a fit of every angle column (3 curves); the time per curve is this divided by 3.
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/gait/schwartz2008_free.csv"
    ))
    .expect("shipped gait curves");
    let all = parse_csv(&bytes[..], "free", &[]).unwrap();
    let all = demonstration(&all, Some(1.1)).unwrap();
    let mut g = c.benchmark_group("fit_dmp_shipped_file_3_curves");
    for solver in [Solver::Ls, Solver::Lwr] {
        let opts = options(25, solver);
        g.bench_function(solver.name(), |b| {
            b.iter(|| {
                let mut fitter = dmp::Fitter::new(black_box(&opts)).unwrap();
                for j in &all.joints {
                    black_box(fitter.fit(&all.times_s, &j.y_rad).unwrap());
                }
            })
        });
    }
    g.finish();
}

fn rollout(c: &mut Criterion) {
    let mut g = c.benchmark_group("dmp_rollout_1s_1khz");
    let mut it = Integrator::new(fitted(25), 0.001).unwrap();
    g.bench_function("25", |b| {
        b.iter(|| {
            it.reset();
            let mut y = Vec::with_capacity(1001);
            y.push(it.state().y);
            for _ in 0..1000 {
                y.push(it.step().y);
            }
            black_box(y)
        })
    });
    g.finish();
}

criterion_group!(benches, step, fit, rollout);
criterion_main!(benches);
