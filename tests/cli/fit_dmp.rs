//! `ccp fit-dmp`: good paths, artifacts, pipes, time series.

use crate::common::{parse_rollout, Workdir};

#[test]
fn fits_the_shipped_curves_and_reports_each_joint() {
    let wd = Workdir::new();
    wd.copy_data("gait/schwartz2008_free.csv");
    let r = wd
        .run(&[
            "fit-dmp",
            "schwartz2008_free.csv",
            "--period",
            "1.1",
            "-o",
            "m.ron",
        ])
        .ok();
    for j in [
        "hip_flexion: nMSE",
        "knee_flexion: nMSE",
        "ankle_dorsiflexion: nMSE",
    ] {
        assert!(r.stderr().contains(j), "{}", r.stderr());
    }
    let m = ccp::model::ModelFile::parse(&wd.read("m.ron")).unwrap();
    assert_eq!(m.joints.len(), 3);
    assert_eq!(m.period_s, 1.1);
    assert_eq!(m.source.file, "schwartz2008_free.csv");
    let bytes = std::fs::read(wd.path("schwartz2008_free.csv")).unwrap();
    assert_eq!(m.source.sha256, ccp::model::sha256_hex(&bytes));
    assert_eq!(m.joints[1].column, "knee_flexion_mean_deg");
    assert_eq!(m.joints[1].weights.len(), 25);
    assert_eq!(m.joints[1].solver, "ls");
    assert!(m.joints[1].fit.nmse < 1e-3);
    // No temporary file is left beside the output.
    assert_eq!(wd.files(), ["m.ron", "schwartz2008_free.csv"]);
}

#[test]
fn writes_to_standard_output_without_o_and_with_dash() {
    let wd = Workdir::new();
    wd.copy_data("gait/schwartz2008_fast.csv");
    let a = wd
        .run(&["fit-dmp", "schwartz2008_fast.csv", "--period", "0.9"])
        .ok();
    let b = wd
        .run(&[
            "fit-dmp",
            "schwartz2008_fast.csv",
            "--period",
            "0.9",
            "-o",
            "-",
        ])
        .ok();
    assert!(a.stdout().contains("kind: \"dmp_model\""));
    assert_eq!(a.stdout(), b.stdout(), "same inputs, same output");
}

#[test]
fn stages_pipe_through_standard_streams() {
    let wd = Workdir::new();
    wd.copy_data("gait/schwartz2008_free.csv");
    let fit = wd
        .run(&["fit-dmp", "schwartz2008_free.csv", "--period", "1.1"])
        .ok();
    let csv_text = std::fs::read(wd.path("schwartz2008_free.csv")).unwrap();
    // fit-dmp reading standard input, rollout reading standard input.
    let fit2 = wd
        .run_stdin(&["fit-dmp", "-", "--period", "1.1"], &csv_text)
        .ok();
    let roll = wd
        .run_stdin(
            &["rollout", "-", "--samples", "51"],
            fit2.stdout().as_bytes(),
        )
        .ok();
    let (header, rows) = parse_rollout(&roll.stdout());
    assert_eq!(
        header[..5],
        [
            "time_s",
            "phase",
            "hip_flexion_rad",
            "hip_flexion_rad_s",
            "hip_flexion_rad_s2"
        ]
    );
    assert_eq!(rows.len(), 51);
    assert!((rows[50][0] - 1.1).abs() < 1e-12);
    // Only the provenance differs between the file and the stdin fit.
    let strip = |s: &str| {
        s.lines()
            .filter(|l| !l.contains("file:"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&fit.stdout()), strip(&fit2.stdout()));
}

#[test]
fn speed_and_leg_length_give_the_period() {
    let wd = Workdir::new();
    wd.copy_data("gait/schwartz2008_free.csv");
    wd.run(&[
        "fit-dmp",
        "schwartz2008_free.csv",
        "--speed",
        "free",
        "--leg-length",
        "0.9",
        "-o",
        "m.ron",
    ])
    .ok();
    let m = ccp::model::ModelFile::parse(&wd.read("m.ron")).unwrap();
    // T = 2 / (0.5648 · sqrt(9.80665 / 0.9)) = 1.0727 s.
    assert!((m.period_s - 1.0727).abs() < 1e-4, "{}", m.period_s);
    assert!(m
        .source
        .period_from
        .contains("--speed free --leg-length 0.9"));
}

#[test]
fn lwr_is_selectable_and_less_accurate_than_least_squares() {
    let wd = Workdir::new();
    wd.copy_data("gait/schwartz2008_free.csv");
    let col = ["--column", "knee_flexion_mean_deg"];
    let mut args = vec![
        "fit-dmp",
        "schwartz2008_free.csv",
        "--period",
        "1.1",
        "-o",
        "lwr.ron",
        "--solver",
        "lwr",
    ];
    args.extend(col);
    wd.run(&args).ok();
    let mut args = vec![
        "fit-dmp",
        "schwartz2008_free.csv",
        "--period",
        "1.1",
        "-o",
        "ls.ron",
    ];
    args.extend(col);
    wd.run(&args).ok();
    let lwr = ccp::model::ModelFile::parse(&wd.read("lwr.ron")).unwrap();
    let ls = ccp::model::ModelFile::parse(&wd.read("ls.ron")).unwrap();
    assert_eq!(lwr.joints.len(), 1);
    assert_eq!(lwr.joints[0].solver, "lwr");
    assert!(ls.joints[0].fit.rmse_deg * 10.0 < lwr.joints[0].fit.rmse_deg);
}

/// A time series of `cycles` knee cycles (scaled shipped curve, growing amplitude) at 100 Hz,
/// with heel strikes, plus lead-in and tail samples that belong to no complete cycle.
fn knee_series(cycles: usize, period: f64) -> String {
    let curve =
        std::fs::read_to_string(crate::common::repo().join("data/gait/schwartz2008_free.csv"))
            .unwrap();
    let pts: Vec<(f64, f64)> = curve
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            (f[0] / 100.0, f[3])
        })
        .collect();
    let (x, y): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
    let s = ccp::numeric::spline::CubicSpline::not_a_knot(&x, &y).unwrap();
    let mut out = String::from("time_s,heel_strike,knee_flexion_deg\n");
    let lead = 0.25;
    let n = ((cycles as f64 * period + 2.0 * lead) * 100.0).round() as usize;
    for i in 0..=n {
        let t = i as f64 / 100.0;
        let u = (t - lead) / period;
        let k = u.floor();
        let frac = u - k;
        let on_boundary =
            (u - u.round()).abs() < 1e-6 && u.round() >= 0.0 && u.round() <= cycles as f64;
        let scale = 1.0 + 0.02 * k.clamp(0.0, cycles as f64 - 1.0);
        let v = s.eval(frac).0 * scale;
        out += &format!("{t:.2},{},{v:.4}\n", on_boundary as u8);
    }
    out
}

#[test]
fn a_multi_cycle_time_series_fits_the_mean_cycle_and_reports_spread() {
    let wd = Workdir::new();
    wd.write("walk.csv", knee_series(5, 1.0));
    let r = wd.run(&["fit-dmp", "walk.csv", "-o", "m.ron"]).ok();
    assert!(r.stderr().contains("mean of 5 cycles"), "{}", r.stderr());
    assert!(r.stderr().contains("cycle-to-cycle SD"), "{}", r.stderr());
    assert!(
        r.stderr()
            .contains("50 samples lie outside every complete cycle"),
        "{}",
        r.stderr()
    );
    let m = ccp::model::ModelFile::parse(&wd.read("m.ron")).unwrap();
    assert!((m.period_s - 1.0).abs() < 1e-9);
    assert_eq!(m.source.cycles, 5);
    assert_eq!(m.source.dropped_samples, 50);
    assert_eq!(m.source.shape, "time_series");
    let j = &m.joints[0];
    assert_eq!(j.name, "knee_flexion");
    // Amplitudes 1.00…1.08 of a ≤ 60° curve: SD across cycles up to ~1.7°.
    assert!(
        j.fit.spread_max_deg > 1.0 && j.fit.spread_max_deg < 2.5,
        "{}",
        j.fit.spread_max_deg
    );
    assert!(j.fit.nmse < 1e-3);
}

#[test]
fn a_time_series_without_markers_is_cut_at_the_period() {
    let wd = Workdir::new();
    let text: String = knee_series(3, 1.0)
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            format!("{},{}\n", f[0], f[2])
        })
        .collect();
    wd.write("walk.csv", text);
    let r = wd
        .run(&["fit-dmp", "walk.csv", "--period", "1.0", "-o", "m.ron"])
        .ok();
    // Cut from the first sample, so the lead-in shifts the cycles; three whole periods fit.
    assert!(r.stderr().contains("mean of 3 cycles"), "{}", r.stderr());
}
