//! `ccp rollout`: rows, joints, temporal scaling, input checks.

use crate::common::{parse_rollout, Workdir};

fn fitted(wd: &Workdir) {
    wd.copy_data("gait/schwartz2008_free.csv");
    wd.run(&[
        "fit-dmp",
        "schwartz2008_free.csv",
        "--period",
        "1.1",
        "-o",
        "m.ron",
    ])
    .ok();
}

#[test]
fn samples_are_equally_spaced_and_reproduce_the_demonstration() {
    let wd = Workdir::new();
    fitted(&wd);
    let r = wd
        .run(&[
            "rollout",
            "m.ron",
            "--samples",
            "51",
            "--joint",
            "knee_flexion",
        ])
        .ok();
    let (header, rows) = parse_rollout(&r.stdout());
    assert_eq!(
        header,
        [
            "time_s",
            "phase",
            "knee_flexion_rad",
            "knee_flexion_rad_s",
            "knee_flexion_rad_s2"
        ]
    );
    assert_eq!(rows.len(), 51);
    let demo = std::fs::read_to_string(wd.path("schwartz2008_free.csv")).unwrap();
    for (row, line) in rows.iter().zip(demo.lines().skip(1)) {
        let knee_deg: f64 = line.split(',').nth(3).unwrap().parse().unwrap();
        assert!(
            (row[2].to_degrees() - knee_deg).abs() < 0.1,
            "t {}: {} vs {knee_deg}",
            row[0],
            row[2].to_degrees()
        );
    }
    assert!(
        (rows[50][1] - (-2.0f64).exp()).abs() < 1e-12,
        "phase at the end of a cycle"
    );
}

#[test]
fn dt_sets_step_and_rows_and_100hz_agrees_with_1khz() {
    let wd = Workdir::new();
    fitted(&wd);
    let fine = parse_rollout(&wd.run(&["rollout", "m.ron", "--dt", "0.001"]).ok().stdout()).1;
    let coarse = parse_rollout(&wd.run(&["rollout", "m.ron", "--dt", "0.01"]).ok().stdout()).1;
    assert_eq!(fine.len(), 1101);
    assert_eq!(coarse.len(), 111);
    let mut worst = 0.0f64;
    for (k, row) in coarse.iter().enumerate() {
        let f = &fine[k * 10];
        assert!((f[0] - row[0]).abs() < 1e-9);
        for col in [2, 5] {
            worst = worst.max((f[col] - row[col]).abs());
        }
    }
    // 100 Hz stays within 0.05° of 1 kHz over the whole cycle, for hip and knee.
    assert!(worst.to_degrees() < 0.05, "{}", worst.to_degrees());
}

#[test]
fn period_override_scales_time() {
    let wd = Workdir::new();
    fitted(&wd);
    let a = parse_rollout(
        &wd.run(&["rollout", "m.ron", "--samples", "11"])
            .ok()
            .stdout(),
    )
    .1;
    let b = parse_rollout(
        &wd.run(&["rollout", "m.ron", "--samples", "11", "--period", "2.2"])
            .ok()
            .stdout(),
    )
    .1;
    for (p, q) in a.iter().zip(&b) {
        assert!((2.0 * p[0] - q[0]).abs() < 1e-12);
        // Equal up to the 1 kHz discretisation error, which differs with Δt/τ (measured 4e-6).
        assert!((p[2] - q[2]).abs() < 2e-5, "position is unchanged");
        assert!((p[3] - 2.0 * q[3]).abs() < 1e-4, "velocity halves");
    }
}

#[test]
fn writes_a_file_with_o() {
    let wd = Workdir::new();
    fitted(&wd);
    wd.run(&["rollout", "m.ron", "--samples", "5", "-o", "r.csv"])
        .ok();
    assert_eq!(parse_rollout(&wd.read("r.csv")).1.len(), 5);
}

#[test]
fn check_inputs_refuses_a_model_whose_input_changed() {
    let wd = Workdir::new();
    fitted(&wd);
    wd.run(&["rollout", "m.ron", "--samples", "3", "--check-inputs"])
        .ok();
    let mut text = wd.read("schwartz2008_free.csv");
    text.push('\n');
    wd.write("schwartz2008_free.csv", text);
    wd.run(&["rollout", "m.ron", "--samples", "3", "--check-inputs"])
        .fails_with("its input schwartz2008_free.csv was modified after the model was fitted");
    std::fs::remove_file(wd.path("schwartz2008_free.csv")).unwrap();
    wd.run(&["rollout", "m.ron", "--check-inputs"])
        .fails_with("cannot be read");
    // Without the flag the model is still usable.
    wd.run(&["rollout", "m.ron", "--samples", "3"]).ok();
}

#[test]
fn a_closed_pipe_is_not_an_error() {
    let wd = Workdir::new();
    fitted(&wd);
    let mut child = wd
        .command(&["rollout", "m.ron", "--dt", "0.00001"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_annotated_schema_example_is_a_valid_model() {
    let wd = Workdir::new();
    let example = crate::common::repo().join("schemas/dmp_model.ron");
    let r = wd
        .run(&["rollout", example.to_str().unwrap(), "--samples", "3"])
        .ok();
    let (header, rows) = parse_rollout(&r.stdout());
    assert_eq!(header[2], "knee_flexion_rad");
    assert_eq!(rows.len(), 3);
    // The example is the fit its comment says produced it.
    let fresh = wd
        .run(&[
            "fit-dmp",
            crate::common::repo()
                .join("data/gait/schwartz2008_free.csv")
                .to_str()
                .unwrap(),
            "--speed",
            "free",
            "--leg-length",
            "0.9",
            "--kernels",
            "5",
            "--column",
            "knee_flexion_mean_deg",
        ])
        .ok();
    let fresh = ccp::model::ModelFile::parse(&fresh.stdout()).unwrap();
    let doc = ccp::model::ModelFile::parse(&std::fs::read_to_string(&example).unwrap()).unwrap();
    assert_eq!(fresh.joints, doc.joints);
    assert_eq!(fresh.period_s, doc.period_s);
}
