//! The bad-input matrix of `docs/bad-input.md`, run row by row: the table is the specification
//! and this test its check, so the two cannot drift apart. For every row: the exit code, the
//! quoted text on standard error, no panic, every pre-existing `out.*` untouched, no `new.*`
//! after a failure, and no temporary or partial file left in the folder.

use crate::common::{repo, Workdir};

/// A row of the table.
struct Row {
    line: usize,
    stage: String,
    case: String,
    command: String,
    exit: i32,
    needle: String,
}

/// A cell's text without its code quotes (`x` or ``x``).
fn unquote(cell: &str) -> String {
    let c = cell.trim();
    let c = c
        .strip_prefix("``")
        .and_then(|c| c.strip_suffix("``"))
        .or_else(|| c.strip_prefix('`').and_then(|c| c.strip_suffix('`')))
        .unwrap_or(c);
    c.trim().to_string()
}

fn rows() -> Vec<Row> {
    let doc = std::fs::read_to_string(repo().join("docs/bad-input.md")).unwrap();
    let mut rows = Vec::new();
    for (i, l) in doc.lines().enumerate() {
        let cells: Vec<&str> = l.split('|').collect();
        // | stage | input | case | command | exit | stderr |  → 8 pieces with the outer ones.
        if cells.len() != 8 || !l.starts_with("| ") || cells[4].contains("command") {
            continue;
        }
        let Ok(exit) = cells[5].trim().parse() else {
            continue;
        };
        rows.push(Row {
            line: i + 1,
            stage: cells[1].trim().into(),
            case: cells[3].trim().into(),
            command: unquote(cells[4]),
            exit,
            needle: unquote(cells[6]),
        });
    }
    rows
}

/// 4 KiB from a fixed linear congruential generator: the same "garbage" every run.
fn garbage() -> Vec<u8> {
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..4096)
        .map(|_| {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (x >> 56) as u8
        })
        .collect()
}

/// Replaces the second field of data line `line` (1-based, counting the header) with `value`.
fn with_cell(csv: &str, line: usize, value: &str) -> String {
    csv.split_inclusive('\n')
        .enumerate()
        .map(|(i, l)| match i + 1 == line {
            true => {
                let mut f: Vec<&str> = l.splitn(3, ',').collect();
                f[1] = value;
                f.join(",")
            }
            false => l.to_string(),
        })
        .collect()
}

/// Every fixture the table names, in `wd`.
fn fixtures(wd: &Workdir) {
    wd.write("empty", "");
    wd.write("empty.ron", "");
    wd.write("garbage", garbage());
    let curve = std::fs::read_to_string(repo().join("data/gait/schwartz2008_free.csv")).unwrap();
    wd.write("curve.csv", &curve);
    wd.write("curve_truncated.csv", &curve[..1500]);
    wd.write("curve_nan.csv", with_cell(&curve, 10, "NaN"));
    wd.write("curve_huge.csv", with_cell(&curve, 10, "1e300"));
    let huge = std::fs::File::create(wd.path("curve_huge_file.csv")).unwrap();
    huge.set_len(100 << 20).unwrap(); // sparse: no disk is used
    let mut rad = String::from("percent_gait_cycle,knee_flexion_mean_rad\n");
    for l in curve.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        rad.push_str(&format!("{},{}\n", f[0], f[3]));
    }
    wd.write("curve_degrees_as_rad.csv", rad);

    let fit = |out: &str, extra: &[&str]| {
        let mut args = vec!["fit-dmp", "curve.csv", "--period", "1.1", "--kernels", "5"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["-o", out]);
        wd.run(&args).ok();
    };
    fit("model.ron", &[]);
    fit("model_hip_only.ron", &["--column", "hip_flexion_mean_deg"]);
    let model = wd.read("model.ron");
    let edit = |name: &str, from: &str, to: &str| {
        assert!(model.contains(from), "model.ron has no {from:?}");
        wd.write(name, model.replacen(from, to, 1));
    };
    edit("model_v9.ron", "format_version: 1", "format_version: 9");
    edit(
        "model_kind.ron",
        "kind: \"dmp_model\"",
        "kind: \"ccp_params\"",
    );
    let period = model
        .lines()
        .find(|l| l.starts_with("  period_s: "))
        .expect("a period_s line")
        .to_string();
    edit(
        "model_unknown_field.ron",
        &period,
        &format!("  period_sec: 1.0,\n{period}"),
    );
    edit("model_wrong_type.ron", &period, "  period_s: \"fast\",");
    let weights = model.find("weights: [").expect("weights") + "weights: [".len();
    let first_end = weights + model[weights..].find(',').unwrap();
    wd.write(
        "model_nan.ron",
        format!("{}NaN{}", &model[..weights], &model[first_end..]),
    );
    wd.write("model_truncated.ron", &model[..model.len() / 2]);

    let theta = std::fs::read_to_string(repo().join("schemas/ccp_params.ron")).unwrap();
    wd.write("theta.ron", &theta);
    wd.write("theta_inf.ron", theta.replacen("c_k: 2.0", "c_k: inf", 1));
    wd.write(
        "theta_huge.ron",
        theta.replacen("c_k: 2.0", "c_k: 1e300", 1),
    );
    wd.write(
        "theta_wrong_joint.ron",
        theta.replacen("\"knee\": (", "\"ankle\": (", 1),
    );

    let config = wd.run(&["run", "--print-config"]).ok().stdout();
    let rate = config
        .lines()
        .find(|l| l.starts_with("  rate_hz: "))
        .expect("a rate_hz line")
        .to_string();
    wd.write("config.ron", &config);
    wd.write(
        "config_unknown_field.ron",
        config.replacen(&rate, &format!("  rate_hertz: 5,\n{rate}"), 1),
    );
    wd.write(
        "config_wrong_type.ron",
        config.replacen(&rate, "  rate_hz: \"fast\", // control rate, Hz", 1),
    );
    let drives = |d: &str| format!("(format_version: 1, kind: \"run_config\", drives: {{{d}}})\n");
    wd.write(
        "config_drive_kind.ron",
        drives("\"knee\": (kind: \"epos\", can_id: 1)"),
    );
    wd.write(
        "config_drive_model.ron",
        drives("\"knee\": (kind: \"ak-mit\", can_id: 1, model: \"AK99-1\")"),
    );
    wd.write(
        "config_drive_kd.ron",
        drives("\"knee\": (kind: \"ak-mit\", can_id: 1, mode: \"drive-pd\", drive_kd: 10.0)"),
    );
    wd.write(
        "config_drive_hot.ron",
        drives("\"knee\": (kind: \"ak-mit\", can_id: 1, max_temperature_c: 20.0)"),
    );
    let exo = |a: &str, b: &str| {
        format!(
            "\"left_hip\": {a}, \"left_knee\": {b}, \"right_hip\": (kind: \"ak-mit\", can_id: 3), \"right_knee\": (kind: \"ak-mit\", can_id: 4)"
        )
    };
    wd.write(
        "config_drive_dup.ron",
        drives(&exo(
            "(kind: \"ak-mit\", can_id: 1)",
            "(kind: \"ak-mit\", can_id: 1)",
        )),
    );
    wd.write(
        "config_drive_mix.ron",
        drives(&exo(
            "(kind: \"ak-mit\", can_id: 1)",
            "(kind: \"cia402\", can_id: 2)",
        )),
    );
    let protocol = std::fs::read_to_string(repo().join("schemas/pilot_protocol.ron")).unwrap();
    wd.write(
        "protocol_bad.ron",
        protocol.replacen("period_s: Some(1.2)", "period_s: Some(-1.2)", 1),
    );

    wd.run(&["run", "--cycles", "2", "-o", "session.mcap"]).ok();
    let session = std::fs::read(wd.path("session.mcap")).unwrap();
    wd.write("session_truncated.mcap", &session[..30_000]);
    wd.run(&[
        "run",
        "--cycles",
        "2",
        "--pilot",
        "B",
        "-o",
        "session_pilot_b.mcap",
    ])
    .ok();
    wd.run(&[
        "run",
        "--cycles",
        "2",
        "--encoding",
        "protobuf-block-f32",
        "-o",
        "session_f32.mcap",
    ])
    .ok();
    report_folders(wd, &session, &theta);
}

/// The sessions folders of the report's rows: every file of the `--quick` plan present (a
/// copy of `session.mcap` or `theta.ron`), except that its first session in plan order,
/// `knee-learn-s1.mcap`, is cut short (`sessions_truncated/`), of pilot B
/// (`sessions_pilot/`), or of the paper-sine protocol (`sessions_protocol/`); and `reports/`,
/// an existing output folder.
fn report_folders(wd: &Workdir, session: &[u8], theta: &str) {
    let plan = ccp::report::plan::Plan {
        seeds: vec![1],
        quick: true,
    };
    let jobs = plan.jobs();
    assert_eq!(
        jobs[0].outputs[0], "knee-learn-s1.mcap",
        "the first in plan order"
    );
    let pilot_b = std::fs::read(wd.path("session_pilot_b.mcap")).unwrap();
    for (dir, first) in [
        ("sessions_truncated", &session[..30_000]),
        ("sessions_pilot", &pilot_b[..]),
        ("sessions_protocol", session),
    ] {
        std::fs::create_dir(wd.path(dir)).unwrap();
        for o in jobs.iter().flat_map(|j| &j.outputs) {
            let path = format!("{dir}/{o}");
            match o.ends_with(".theta.ron") {
                true => wd.write(&path, theta),
                false => wd.write(&path, session),
            };
        }
        wd.write(&format!("{dir}/knee-learn-s1.mcap"), first);
    }
    std::fs::create_dir(wd.path("reports")).unwrap();
}

const PREVIOUS: &str = "previous artifact\n";

#[test]
fn every_row_of_the_bad_input_table_holds() {
    let rows = rows();
    assert!(rows.len() >= 50, "only {} rows parsed", rows.len());
    let wd = Workdir::new();
    fixtures(&wd);
    let outs = ["out.ron", "out.csv", "out.mcap"];
    let mut before = wd.files();
    before.extend(outs.iter().map(|s| s.to_string()));
    before.sort();
    before.dedup();
    let mut failures = Vec::new();
    for row in &rows {
        for o in outs {
            wd.write(o, PREVIOUS);
        }
        let mut news = Vec::new();
        let args: Vec<String> = row
            .command
            .split_whitespace()
            .map(
                |a| match a.strip_prefix('{').and_then(|a| a.strip_suffix('}')) {
                    Some(name) => {
                        if name.starts_with("new.") {
                            news.push(name.to_string());
                        }
                        wd.path(name).to_string_lossy().into_owned()
                    }
                    None => a.to_string(),
                },
            )
            .collect();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let run = wd.run(&args);
        let (stderr, code) = (run.stderr(), run.code());
        let mut wrong = Vec::new();
        if code != Some(row.exit) {
            wrong.push(format!("exit {code:?}, expected {}", row.exit));
        }
        if !stderr.contains(&row.needle) {
            wrong.push(format!("stderr lacks {:?}", row.needle));
        }
        if stderr.contains("panicked") {
            wrong.push("a panic".into());
        }
        for o in outs {
            if args.iter().any(|a| a.ends_with(o)) && row.exit != 0 && wd.read(o) != PREVIOUS {
                wrong.push(format!("{o} was overwritten"));
            }
        }
        for n in &news {
            match (row.exit, wd.exists(n)) {
                (0, false) => wrong.push(format!("{n} was not written")),
                (0, true) => std::fs::remove_file(wd.path(n)).unwrap(),
                (_, true) => wrong.push(format!("{n} exists after a failure")),
                _ => {}
            }
        }
        let stray: Vec<String> = wd
            .files()
            .into_iter()
            .filter(|f| !before.contains(f))
            .collect();
        if !stray.is_empty() {
            wrong.push(format!("left behind: {stray:?}"));
            for f in &stray {
                let p = wd.path(f);
                let _ = std::fs::remove_file(&p).or_else(|_| std::fs::remove_dir_all(&p));
            }
        }
        if !wrong.is_empty() {
            failures.push(format!(
                "docs/bad-input.md:{} ({} / {}): {}\n  ccp {}\n  stderr: {}",
                row.line,
                row.stage,
                row.case,
                wrong.join("; "),
                row.command,
                stderr.trim()
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} rows fail:\n{}",
        failures.len(),
        rows.len(),
        failures.join("\n")
    );
}
