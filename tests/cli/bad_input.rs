//! Every bad input of the foundation stages: a clear message on stderr, exit code 2, no panic,
//! and no output file (or the previous one intact).

use crate::common::Workdir;

const GOOD: &str =
    "percent_gait_cycle,knee_flexion_mean_deg,knee_flexion_sd_deg,hip_flexion_mean_deg\n";

/// A valid percent curve with `rows` rows, then `edit` applied to its text.
fn curve(rows: usize) -> String {
    let mut s = String::from(GOOD);
    for i in 0..rows {
        let p = 100.0 * i as f64 / (rows - 1) as f64;
        let a = (p / 100.0 * std::f64::consts::TAU).sin();
        s += &format!("{p},{},{},{}\n", 30.0 + 25.0 * a, 5.0, 20.0 * a);
    }
    s
}

/// Runs `fit-dmp` on `text` with `-o out.ron` plus `extra`, expecting failure with `needle`;
/// checks that no output (nor temporary file) was left.
fn fit_fails(text: &str, extra: &[&str], needle: &str) {
    let wd = Workdir::new();
    wd.write("g.csv", text);
    let mut args = vec!["fit-dmp", "g.csv", "-o", "out.ron"];
    args.extend(extra);
    wd.run(&args).fails_with(needle);
    assert_eq!(
        wd.files(),
        ["g.csv"],
        "no output and no temporary file after a failure"
    );
}

#[test]
fn missing_file() {
    let wd = Workdir::new();
    wd.run(&["fit-dmp", "nope.csv", "--period", "1"])
        .fails_with("nope.csv: cannot read");
    wd.run(&["rollout", "nope.ron"])
        .fails_with("nope.ron: cannot read");
}

#[test]
fn empty_file() {
    fit_fails("", &["--period", "1"], "g.csv: the file is empty");
}

#[test]
fn header_without_rows() {
    fit_fails(
        GOOD,
        &["--period", "1"],
        "g.csv: the file has a header but no data rows",
    );
}

#[test]
fn misspelt_column_lists_the_angle_columns() {
    fit_fails(
        &curve(51),
        &["--period", "1", "--column", "knee_flex_mean_deg"],
        "no column `knee_flex_mean_deg`; angle columns are: knee_flexion_mean_deg, hip_flexion_mean_deg",
    );
}

#[test]
fn spread_column_is_not_an_angle() {
    fit_fails(
        &curve(51),
        &["--period", "1", "--column", "knee_flexion_sd_deg"],
        "is not an angle column",
    );
}

#[test]
fn no_abscissa_column() {
    fit_fails(
        "t,knee_deg\n0,1\n1,2\n",
        &["--period", "1"],
        "g.csv:1: no `percent_gait_cycle` or `time_s` column (columns found: t, knee_deg)",
    );
}

#[test]
fn non_numeric_cell_names_file_line_and_column() {
    let mut lines: Vec<String> = curve(51).lines().map(str::to_string).collect();
    lines[3] = "4,n/a,5,1".into();
    let text = lines.join("\n") + "\n";
    fit_fails(
        &text,
        &["--period", "1"],
        "g.csv:4: column knee_flexion_mean_deg: \"n/a\" is not a number",
    );
}

#[test]
fn nan_and_infinite_cells() {
    for bad in ["NaN", "inf", "-inf"] {
        let mut lines: Vec<String> = curve(51).lines().map(str::to_string).collect();
        lines[10] = format!("18,{bad},5,1");
        fit_fails(
            &(lines.join("\n") + "\n"),
            &["--period", "1"],
            &format!("g.csv:11: column knee_flexion_mean_deg: \"{bad}\" is not a finite number"),
        );
    }
}

#[test]
fn ragged_row() {
    let mut lines: Vec<String> = curve(51).lines().map(str::to_string).collect();
    lines[5] = "8,1".into();
    fit_fails(
        &(lines.join("\n") + "\n"),
        &["--period", "1"],
        "g.csv:6: row has 2 fields, the header has 4",
    );
}

#[test]
fn binary_garbage() {
    let wd = Workdir::new();
    wd.write("g.csv", [0u8, 159, 146, 150, 255, 10, 1, 2, 3]);
    wd.run(&["fit-dmp", "g.csv", "--period", "1", "-o", "o.ron"])
        .fails_with("g.csv");
    assert!(!wd.exists("o.ron"));
}

#[test]
fn fewer_samples_than_kernels() {
    fit_fails(
        &curve(11),
        &["--period", "1"],
        "11 samples cannot determine 25 kernel weights",
    );
}

#[test]
fn percent_not_increasing() {
    let mut lines: Vec<String> = curve(51).lines().map(str::to_string).collect();
    lines[6] = "2,1,1,1".into();
    fit_fails(
        &(lines.join("\n") + "\n"),
        &["--period", "1"],
        "g.csv:7: percent_gait_cycle 2 is not after the previous row's 8 (it must increase)",
    );
}

#[test]
fn percent_not_spanning_the_cycle() {
    let text: String = curve(51)
        .lines()
        .take(50)
        .map(|l| format!("{l}\n"))
        .collect();
    fit_fails(
        &text,
        &["--period", "1"],
        "percent_gait_cycle runs from 0 to 96; a cycle must span 0 to 100",
    );
}

#[test]
fn time_not_increasing() {
    let text = "time_s,knee_deg\n0,10\n0.01,11\n0.01,12\n0.03,13\n";
    fit_fails(
        text,
        &[],
        "g.csv:4: time_s 0.01 is not after the previous row's 0.01 (it must increase)",
    );
}

#[test]
fn fewer_than_two_heel_strikes() {
    let mut text = String::from("time_s,heel_strike,knee_deg\n");
    for i in 0..40 {
        text += &format!(
            "{},{},{}\n",
            i as f64 / 100.0,
            (i == 3) as u8,
            10.0 + i as f64
        );
    }
    fit_fails(
        &text,
        &["--kernels", "5"],
        "g.csv: fewer than two heel strikes",
    );
}

#[test]
fn degrees_that_look_like_radians_warn() {
    let wd = Workdir::new();
    let text = curve(51).replace("knee_flexion_mean_deg", "knee_flexion_mean_rad");
    wd.write("g.csv", text);
    wd.run(&["fit-dmp", "g.csv", "--period", "1", "-o", "m.ron"])
        .ok()
        .stderr_has("warning: g.csv: column knee_flexion_mean_rad: values reach 55.0, which looks like degrees, not radians");
    let small: String = curve(51)
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                return format!("{l}\n");
            }
            let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            format!("{},{},{},{}\n", f[0], f[1].to_radians(), f[2], f[3])
        })
        .collect();
    wd.write("g.csv", small);
    wd.run(&["fit-dmp", "g.csv", "--period", "1", "-o", "m.ron"])
        .ok()
        .stderr_has("column knee_flexion_mean_deg: every value is within ±0.96, which looks like radians, not degrees");
}

#[test]
fn zero_kernels() {
    fit_fails(
        &curve(51),
        &["--period", "1", "--kernels", "0"],
        "--kernels",
    );
}

#[test]
fn non_positive_period() {
    for p in ["0", "-1.1", "nan"] {
        fit_fails(&curve(51), &["--period", p], "--period");
    }
    fit_fails(
        &curve(51),
        &["--period", "0"],
        "must be a finite number greater than 0, got 0",
    );
    let wd = Workdir::new();
    wd.copy_data("gait/schwartz2008_free.csv");
    wd.run(&[
        "fit-dmp",
        "schwartz2008_free.csv",
        "--period",
        "1",
        "-o",
        "m.ron",
    ])
    .ok();
    wd.run(&["rollout", "m.ron", "--period", "-2"])
        .fails_with("must be a finite number greater than 0, got -2");
    wd.run(&["rollout", "m.ron", "--dt", "0"])
        .fails_with("--dt");
    wd.run(&["rollout", "m.ron", "--samples", "1"])
        .fails_with("--samples");
}

#[test]
fn percent_curve_without_a_period() {
    fit_fails(&curve(51), &[], "g.csv: a percent-of-cycle file has no time: give --period S, or --speed NAME with --leg-length M");
}

#[test]
fn unknown_speed_lists_the_valid_ones() {
    fit_fails(
        &curve(51),
        &["--speed", "brisk", "--leg-length", "0.9"],
        "unknown walking speed `brisk` (expected one of: very_slow, slow, free, fast, very_fast)",
    );
}

#[test]
fn speed_needs_a_leg_length() {
    fit_fails(&curve(51), &["--speed", "free"], "--leg-length");
    fit_fails(
        &curve(51),
        &["--speed", "free", "--leg-length", "0"],
        "--leg-length",
    );
}

#[test]
fn period_and_speed_conflict() {
    fit_fails(
        &curve(51),
        &["--period", "1", "--speed", "free", "--leg-length", "0.9"],
        "cannot be used with",
    );
}

#[test]
fn output_equal_to_input_is_refused_and_the_input_kept() {
    let wd = Workdir::new();
    wd.write("g.csv", curve(51));
    wd.run(&["fit-dmp", "g.csv", "--period", "1", "-o", "g.csv"])
        .fails_with("the output is also an input");
    assert_eq!(wd.read("g.csv"), curve(51));
}

#[test]
fn unwritable_output_is_reported_before_any_work() {
    let wd = Workdir::new();
    wd.write("g.csv", curve(51));
    wd.run(&[
        "fit-dmp",
        "g.csv",
        "--period",
        "1",
        "-o",
        "no/such/dir/m.ron",
    ])
    .fails_with("no/such/dir/m.ron: cannot write here");
}

#[test]
fn a_failed_run_leaves_the_previous_output_intact() {
    let wd = Workdir::new();
    wd.write("g.csv", curve(51));
    wd.run(&["fit-dmp", "g.csv", "--period", "1", "-o", "m.ron"])
        .ok();
    let before = wd.read("m.ron");
    wd.write("bad.csv", curve(51).replace("\n50,", "\n50,x"));
    wd.run(&["fit-dmp", "bad.csv", "--period", "1", "-o", "m.ron"])
        .fails_with("is not a number");
    assert_eq!(wd.read("m.ron"), before);
    wd.run(&["rollout", "m.ron", "--joint", "nope", "-o", "m.ron"])
        .fails_with("the output is also an input");
    assert_eq!(wd.read("m.ron"), before);
    wd.run(&["fit-dmp", "g.csv", "--period", "1", "-o", "r.csv"])
        .ok();
    wd.write("r.csv", "keep me");
    wd.run(&["rollout", "m.ron", "--joint", "nope", "-o", "r.csv"])
        .fails_with("no joint `nope`");
    assert_eq!(wd.read("r.csv"), "keep me");
}

fn model(wd: &Workdir) -> String {
    wd.write("g.csv", curve(51));
    wd.run(&["fit-dmp", "g.csv", "--period", "1", "-o", "m.ron"])
        .ok();
    wd.read("m.ron")
}

#[test]
fn ron_of_another_version() {
    let wd = Workdir::new();
    let text = model(&wd).replace("format_version: 1,", "format_version: 2,");
    wd.write("m.ron", text);
    wd.run(&["rollout", "m.ron", "-o", "r.csv"]).fails_with(
        "m.ron: format_version 2 is not supported (this ccp 0.1.0 reads format_version 1)",
    );
    assert!(!wd.exists("r.csv"));
}

#[test]
fn ron_of_another_kind() {
    let wd = Workdir::new();
    let text = model(&wd).replace("kind: \"dmp_model\"", "kind: \"ccp_params\"");
    wd.write("m.ron", text);
    wd.run(&["rollout", "m.ron"])
        .fails_with("m.ron: this is a `ccp_params` artifact, not a `dmp_model`");
    wd.write("x.ron", "(format_version: 1)");
    wd.run(&["rollout", "x.ron"])
        .fails_with("x.ron: no `kind` field");
}

#[test]
fn ron_with_unknown_field_or_bad_syntax_or_bad_values() {
    let wd = Workdir::new();
    let good = model(&wd);
    wd.write(
        "m.ron",
        good.replace("period_s:", "period_ms: 3,\n  period_s:"),
    );
    wd.run(&["rollout", "m.ron"]).fails_with("period_ms");
    wd.write("m.ron", &good[..good.len() / 2]);
    wd.run(&["rollout", "m.ron"]).fails_with("m.ron:");
    wd.write("m.ron", good.replace("period_s: 1.0", "period_s: -1.0"));
    wd.run(&["rollout", "m.ron"])
        .fails_with("period_s must be a finite positive number, got -1");
    wd.write("m.ron", "\u{0}\u{1}garbage");
    wd.run(&["rollout", "m.ron"]).fails_with("m.ron:");
    // A gait CSV given where a model is expected.
    wd.run(&["rollout", "g.csv"]).fails_with("g.csv:");
}

#[test]
fn rollout_of_an_unknown_joint_lists_the_joints() {
    let wd = Workdir::new();
    model(&wd);
    wd.run(&["rollout", "m.ron", "--joint", "ankle"])
        .fails_with("no joint `ankle` (the model has: knee_flexion, hip_flexion)");
}

#[test]
fn stdin_model_cannot_be_input_checked() {
    let wd = Workdir::new();
    model(&wd);
    let stdin_model = wd
        .run_stdin(&["fit-dmp", "-", "--period", "1"], curve(51).as_bytes())
        .ok()
        .stdout();
    assert!(stdin_model.contains("file: \"-\""));
    wd.run_stdin(&["rollout", "-", "--check-inputs"], stdin_model.as_bytes())
        .fails_with("fitted from standard input");
}

#[test]
fn a_period_far_too_short_for_a_time_series_is_refused_not_allocated() {
    // It grew to 18 GB before (docs/fuzzing.md).
    fit_fails(
        "time_s,knee_deg\n0,1\n1,2\n2,1\n",
        &["--period", "1e-9"],
        "g.csv: a period of 0.000000001 s cuts the 2 s series into",
    );
}

#[test]
fn a_cause_is_printed_once() {
    // A library error's message includes its cause, which it also returns as `source()`
    // (here: the RON reader's error under the Θ file's); `ccp` prints the chain without
    // repeating the cause, as `{:#}` would.
    let wd = Workdir::new();
    wd.write(
        "t.ron",
        "(\n  format_version: 1,\n  kind: \"ccp_params\",\n  joints: {\"knee\": (c_k: \"x\", c_d: 0.0, k_p: 1.0, k_d: 0.0)},\n)\n",
    );
    let err = wd
        .run(&["inspect", "t.ron"])
        .fails_with("t.ron: 4:")
        .stderr();
    assert_eq!(err.matches("Expected").count(), 1, "{err}");
}
