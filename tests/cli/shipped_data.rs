//! The shipped Schwartz et al. (2008) curves: every knee and hip curve of every walking speed,
//! fitted with 25 kernels, reproduces within the foundation's accuracy targets.

use ccp::dmp::{self, fit::reproduction, DmpParams, FitOptions, Integrator, Kernels, Solver};
use ccp::gait::{conditions::Speed, cycles::demonstration, parse_csv};

fn load(speed: Speed) -> ccp::gait::cycles::Demonstration {
    let path = crate::common::repo().join(format!("data/gait/schwartz2008_{}.csv", speed.name()));
    let bytes = std::fs::read(&path).unwrap();
    let wanted = [
        "hip_flexion_mean_deg".to_string(),
        "knee_flexion_mean_deg".to_string(),
    ];
    let data = parse_csv(&bytes[..], "shipped", &wanted).unwrap();
    assert!(data.warnings.is_empty(), "{:?}", data.warnings);
    demonstration(&data, Some(speed.stride_period_s(0.9))).unwrap()
}

fn opts(solver: Solver) -> FitOptions {
    FitOptions {
        params: DmpParams::default(),
        kernels: Kernels::paper(25, 2.0).unwrap(),
        solver,
    }
}

#[test]
fn least_squares_meets_the_targets_on_every_curve() {
    for speed in Speed::ALL {
        let demo = load(speed);
        for j in &demo.joints {
            let d = dmp::fit(&opts(Solver::Ls), &demo.times_s, &j.y_rad).unwrap();
            let q = reproduction(&d, &demo.times_s, &j.y_rad).unwrap();
            assert!(q.nmse < 1e-3, "{speed} {}: nMSE {}", j.joint, q.nmse);
            assert!(
                q.max_error_rad.to_degrees() < 1.0,
                "{speed} {}: {}°",
                j.joint,
                q.max_error_rad.to_degrees()
            );
        }
    }
}

/// LWR with the paper's kernel widths cannot reach the targets (measured: nMSE 0.006–0.023,
/// max error 1.6–5.4°); this pins that finding down, so a change that alters it is noticed.
#[test]
fn lwr_fits_every_curve_but_less_accurately() {
    for speed in Speed::ALL {
        let demo = load(speed);
        for j in &demo.joints {
            let d = dmp::fit(&opts(Solver::Lwr), &demo.times_s, &j.y_rad).unwrap();
            let ls = dmp::fit(&opts(Solver::Ls), &demo.times_s, &j.y_rad).unwrap();
            let q = reproduction(&d, &demo.times_s, &j.y_rad).unwrap();
            let q_ls = reproduction(&ls, &demo.times_s, &j.y_rad).unwrap();
            assert!(q.nmse < 0.05, "{speed} {}: nMSE {}", j.joint, q.nmse);
            assert!(q.max_error_rad.to_degrees() < 6.0, "{speed} {}", j.joint);
            assert!(q_ls.rmse_rad * 10.0 < q.rmse_rad, "{speed} {}", j.joint);
        }
    }
}

#[test]
fn a_fitted_knee_cycle_reproduces_its_end_velocity() {
    let demo = load(Speed::Free);
    let knee = demo
        .joints
        .iter()
        .find(|j| j.joint == "knee_flexion")
        .unwrap();
    let t = &demo.times_s;
    let n = t.len();
    let s = ccp::numeric::spline::CubicSpline::not_a_knot(t, &knee.y_rad).unwrap();
    let (_, want) = s.eval(t[n - 1]);
    // The knee is flexing again when the next heel strike comes: the end velocity is not 0.
    assert!(want.abs() > 0.5, "end velocity {want} rad/s");
    let d = dmp::fit(&opts(Solver::Ls), t, &knee.y_rad).unwrap();
    let end = Integrator::new(d, 0.001)
        .unwrap()
        .sample_at(&[t[n - 1]], 0.001)[0];
    assert!(
        (end.phase - 0.1353).abs() < 1e-4,
        "phase at the end: {}",
        end.phase
    );
    assert!(
        (end.dy - want).abs() < 0.02 * want.abs(),
        "{} vs {want} rad/s",
        end.dy
    );
}
