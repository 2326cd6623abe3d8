//! `ccp report`: the quick report end to end (its results.json against schemas/report.json, its
//! numbers against the run summaries and the logged coupling, the claims a quick run must
//! reproduce, the figures as SVG with their series), `--from` on the sessions it made, the bad
//! inputs, and `make reproduce` running the same commands.

use crate::common::{python, repo, Workdir};
use serde_json::Value;

/// Validates `results` against the schema and reads every figure as XML (Python's jsonschema
/// and ElementTree): per figure the number of coloured series and the texts.
fn check_with_python(wd: &Workdir, out: &str) -> Value {
    let script = r#"
import json, sys, jsonschema, xml.etree.ElementTree as ET
schema = json.load(open(sys.argv[1]))
jsonschema.Draft202012Validator.check_schema(schema)
jsonschema.validate(json.load(open(sys.argv[2])), schema, cls=jsonschema.Draft202012Validator)
ns = '{http://www.w3.org/2000/svg}'
figs = {}
for f in sys.argv[3:]:
    root = ET.parse(f).getroot()
    lines = [e for e in root.iter(ns + 'polyline') if e.get('stroke', '').upper() != '#000000']
    texts = [''.join(e.itertext()).strip() for e in root.iter(ns + 'text')]
    figs[f.rsplit('/', 1)[-1]] = {'polylines': len(lines), 'texts': texts}
print(json.dumps(figs))
"#;
    let dir = wd.path(out);
    let mut args = vec![
        "-c".to_string(),
        script.to_string(),
        repo().join("schemas/report.json").display().to_string(),
        dir.join("results.json").display().to_string(),
    ];
    for f in ["fig3", "fig4", "fig5", "fig6", "fig8", "fig9"] {
        args.push(dir.join(format!("{f}.svg")).display().to_string());
    }
    let o = std::process::Command::new(python())
        .args(&args)
        .output()
        .expect("run python");
    assert!(
        o.status.success(),
        "python: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("a JSON line")
}

fn claim(r: &Value, id: &str) -> bool {
    r["claims"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"] == id)
        .unwrap_or_else(|| panic!("no claim {id}"))["holds"]
        .as_bool()
        .unwrap()
}

fn row<'a>(r: &'a Value, id: &str) -> &'a Value {
    r["table3"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["id"] == id)
        .unwrap()
}

/// (max, mean) of cycle `c` from the end-of-run summary `ccp run` printed (its log).
fn summary_cycle(log: &str, c: u32) -> (f64, f64) {
    log.lines()
        .find_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            (w.len() == 3 && w[0].trim_end_matches('*') == c.to_string())
                .then(|| (w[1].parse().unwrap(), w[2].parse().unwrap()))
        })
        .unwrap_or_else(|| panic!("no cycle {c} in\n{log}"))
}

#[test]
fn quick_report_reproduces_every_table_and_figure_and_reads_its_sessions_back() {
    let wd = Workdir::new();
    wd.run(&["report", "--quick", "--out", "out"]).ok();
    for f in [
        "report.md",
        "results.json",
        "table2.csv",
        "table3.csv",
        "table4.csv",
        "table5.csv",
        "fig6.csv",
    ] {
        assert!(wd.exists(&format!("out/{f}")), "{f} missing");
    }
    let figs = check_with_python(&wd, "out");
    let r: Value = serde_json::from_str(&wd.read("out/results.json")).unwrap();
    assert_eq!(r["seeds"], serde_json::json!([1]));
    assert_eq!(r["quick"], true);
    let ids: Vec<&str> = r["table3"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["id"].as_str().unwrap())
        .collect();
    assert_eq!(
        ids,
        ["dmp", "feedback", "ccp", "ccp-lag", "learned", "replayed"]
    );
    assert_eq!(r["table4"].as_array().unwrap().len(), 6);
    assert_eq!(r["table5"].as_array().unwrap().len(), 20);
    assert_eq!(r["fig8"].as_array().unwrap().len(), 6);
    assert_eq!(
        r["table3"][0]["paper"]["cycle5"],
        serde_json::json!([3.04, 2.54])
    );

    // The claims of the full report that a quick run reproduces.
    for id in [
        "ccp-lag-below-dmp",
        "ccp-lag-below-dmp-eq6",
        "learned-below-dmp",
        "replayed-below-dmp",
        "ccp-below-dmp",
        "ccp-above-dmp-steady",
        "ccp-lag-below-feedback-steady",
        "feedback-below-dmp",
        "irregular-learned-below-dmp",
        "hualex-learning-without-safe-stop",
    ] {
        assert!(claim(&r, id), "claim {id} does not hold");
    }

    // The numbers are the run's own: DMP-HIL's cycles 5 and 9 as `ccp run` summarised them
    // (from the pilot's truth; the report from the session), to the printed 2 decimals.
    let log = wd.read("out/sessions/knee-dmp-s1.mcap.log");
    let dmp = &row(&r, "dmp")["physical"];
    for (c, key) in [(5, "cycle5"), (9, "cycle9")] {
        let (max, mean) = summary_cycle(&log, c);
        let ours = (
            dmp[key]["max"]["mean"].as_f64().unwrap(),
            dmp[key]["mean"]["mean"].as_f64().unwrap(),
        );
        assert!(
            (ours.0 - max).abs() < 0.006,
            "cycle {c} max {ours:?} vs {max}"
        );
        assert!(
            (ours.1 - mean).abs() < 0.02,
            "cycle {c} mean {ours:?} vs {mean}"
        );
    }
    // The eq (6) value of the paper's coupling with the hand-set Θ is the logged coupling.
    let bytes = std::fs::read(wd.path("out/sessions/knee-ccp-s1.mcap")).unwrap();
    let t = ccp::session::Trajectories::from_bytes(&bytes).unwrap();
    let max5 = t.states[0]
        .iter()
        .filter(|s| s.cycle + 1 == 5)
        .map(|s| s.coupling.abs())
        .fold(0.0, f64::max);
    let eq6 = row(&r, "ccp")["eq6"]["cycle5"]["max"]["mean"]
        .as_f64()
        .unwrap();
    assert!((eq6 - max5).abs() < 1e-9 * max5, "{eq6} vs {max5}");
    // Ratios are per seed.
    let ratio = row(&r, "ccp-lag")["ratio"]["cycle9"]["mean"]["mean"]
        .as_f64()
        .unwrap();
    let want = row(&r, "ccp-lag")["physical"]["cycle9"]["mean"]["mean"]
        .as_f64()
        .unwrap()
        / dmp["cycle9"]["mean"]["mean"].as_f64().unwrap();
    assert!((ratio - want).abs() < 1e-12);

    // Figures: valid XML, one coloured polyline per series and one per legend entry.
    for (fig, series, legend) in [
        ("fig3.svg", 1, "seed 1"),
        ("fig4.svg", 4, "seed 1"),
        ("fig5.svg", 4, "eq (6) value"),
        ("fig6.svg", 3, "DMP-HIL"),
        ("fig8.svg", 6, "pilot C (from B's Θ)"),
        ("fig9.svg", 6, "pilot (true angle)"),
    ] {
        let f = &figs[fig];
        assert_eq!(f["polylines"].as_u64(), Some(2 * series), "{fig}: {f}");
        let texts: Vec<&str> = f["texts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap())
            .collect();
        assert!(
            texts.contains(&legend),
            "{fig}: no legend {legend:?} in {texts:?}"
        );
    }
    let md = wd.read("out/report.md");
    for needle in [
        "## Table III",
        "![Fig. 5](fig5.svg)",
        "joint torque in N·m",
        "## Table V",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}");
    }

    // --from reads the same sessions into the same numbers.
    wd.run(&[
        "report",
        "--quick",
        "--from",
        "out/sessions",
        "--out",
        "again",
    ])
    .ok();
    assert_eq!(wd.read("again/results.json"), wd.read("out/results.json"));

    // A missing experiment is named with the command that makes it.
    let walk = wd.path("out/sessions/knee-walk-s1.mcap");
    let aside = wd.path("walk.mcap");
    std::fs::rename(&walk, &aside).unwrap();
    wd.run(&["report", "--quick", "--from", "out/sessions", "--out", "x"])
        .fails_with("out/sessions/knee-walk-s1.mcap: missing")
        .stderr_has("ccp run --config data/config/knee-learn.ron --protocol learning:10 --encoding protobuf --compression lz4 --seed 1 -o out/sessions/knee-walk-s1.mcap");
    std::fs::rename(&aside, &walk).unwrap();

    // A session made with other settings is refused, with the command that remakes it.
    let dmp = wd.path("out/sessions/knee-dmp-s1.mcap");
    std::fs::rename(&dmp, &aside).unwrap();
    wd.run(&[
        "run",
        "--controller",
        "dmp",
        "--cycles",
        "2",
        "--seed",
        "2",
        "-o",
        "out/sessions/knee-dmp-s1.mcap",
    ])
    .ok();
    wd.run(&["report", "--quick", "--from", "out/sessions", "--out", "x"])
        .fails_with("knee-dmp-s1.mcap: made with seed 2, but the report's experiment has seed 1")
        .stderr_has("ccp run --config data/config/paper.ron --controller dmp --protocol paper-sine --encoding protobuf --compression lz4 --seed 1 -o out/sessions/knee-dmp-s1.mcap");

    // A session of an unknown format version.
    std::fs::write(&dmp, future_session()).unwrap();
    wd.run(&["report", "--quick", "--from", "out/sessions", "--out", "x"])
        .fails_with("knee-dmp-s1.mcap: session format_version 7 is not supported");
    std::fs::rename(&aside, &dmp).unwrap();
}

/// A valid MCAP file whose `ccp` metadata says format_version 7.
fn future_session() -> Vec<u8> {
    let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
    let metadata = std::collections::BTreeMap::from([
        ("format_version".to_string(), "7".to_string()),
        ("toolkit_version".to_string(), "9.9.9".to_string()),
        ("joints".to_string(), r#"["knee"]"#.to_string()),
        ("config_ron".to_string(), "()".to_string()),
    ]);
    w.write_metadata(&mcap::records::Metadata {
        name: "ccp".into(),
        metadata,
    })
    .unwrap();
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn report_refuses_an_unwritable_output_folder_and_bad_arguments() {
    let wd = Workdir::new();
    wd.write("file.txt", "not a folder");
    wd.run(&["report", "--quick", "--out", "file.txt/report"])
        .fails_with("file.txt/report: cannot create the output folder");
    wd.run(&["report", "--seeds", "0", "--out", "r"])
        .fails_with("--seeds");
    wd.run(&["report", "--from", "nothing", "--out", "r"])
        .fails_with("nothing/knee-learn-s1.mcap: missing")
        .stderr_has("ccp run --config data/config/knee-learn.ron --learn --params-out nothing/knee-learn-s1.theta.ron --encoding protobuf --compression lz4 --seed 1 -o nothing/knee-learn-s1.mcap");
}

#[test]
fn make_reproduce_runs_the_commands_report_runs() {
    let plan = Workdir::new()
        .run(&[
            "report",
            "--plan",
            "--seeds",
            "2",
            "--from",
            "target/reproduce/sessions",
        ])
        .ok()
        .stdout();
    let make = std::process::Command::new("make")
        .args(["-n", "-B", "--no-print-directory", "-C"])
        .arg(repo())
        .args(["reproduce", "N_SEEDS=2"])
        .output()
        .expect("run make");
    assert!(
        make.status.success(),
        "{}",
        String::from_utf8_lossy(&make.stderr)
    );
    let mut from_make: Vec<String> = String::from_utf8_lossy(&make.stdout)
        .lines()
        .filter_map(|l| l.strip_prefix("target/release/ccp "))
        .filter(|l| !l.starts_with("report "))
        .map(|l| {
            let l = l.split(" 2> ").next().unwrap();
            format!("ccp {l}")
        })
        .collect();
    let mut from_plan: Vec<String> = plan.lines().map(str::to_string).collect();
    from_make.sort();
    from_plan.sort();
    assert_eq!(from_make, from_plan);
}
