//! `ccp run --encoding protobuf`: every channel with a FileDescriptorSet, decoded by the Python
//! `mcap-protobuf-support` package without our code to the same values as the JSON session of
//! the same run; and ccp's own readers (`export`, `learn-ccp`, `inspect`) give the same
//! results from either encoding.

use crate::common::{run_python, Workdir};

#[test]
fn a_protobuf_session_holds_the_json_sessions_values_for_python_and_for_ccp() {
    let wd = Workdir::new();
    let run = |enc: &str, out: &str| {
        wd.run(&[
            "run",
            "--learn",
            "--protocol",
            "learning:12",
            "--log-can",
            "--encoding",
            enc,
            "-o",
            out,
        ])
        .ok();
    };
    run("protobuf", "p.mcap");
    run("json", "j.mcap");
    let counts = run_python(
        "check_protobuf_session.py",
        &[wd.path("p.mcap").as_os_str(), wd.path("j.mcap").as_os_str()],
    );
    let counts: serde_json::Value = serde_json::from_str(counts.lines().last().unwrap()).unwrap();
    for topic in [
        "/joint/knee/state",
        "/pilot/truth",
        "/can/frames",
        "/ccp/rollout",
        "/ccp/update",
    ] {
        assert!(counts[topic].as_u64().unwrap_or(0) > 0, "{topic}: {counts}");
    }
    // ccp's reader decodes a protobuf message straight into its record: the records and JSON
    // values of the two files are the same, bit for bit (`Debug` shows every float's digits,
    // -0.0 and NaN), in the same order.
    let read = |f: &str| -> Vec<String> {
        let bytes = std::fs::read(wd.path(f)).unwrap();
        ccp::session::records(&bytes)
            .map(|d| format!("{:?}", d.unwrap()))
            .collect()
    };
    let (p, j) = (read("p.mcap"), read("j.mcap"));
    assert!(p.len() > 10_000, "{} messages", p.len());
    if let Some(i) = (0..p.len().min(j.len())).find(|&i| p[i] != j[i]) {
        panic!("message {i} differs:\n{}\n{}", p[i], j[i]);
    }
    assert_eq!(p.len(), j.len());
    // ccp's readers: the CSV export and the learning update are the same.
    wd.run(&["export", "p.mcap", "-o", "p.csv"]).ok();
    wd.run(&["export", "j.mcap", "-o", "j.csv"]).ok();
    assert!(wd.read("p.csv") == wd.read("j.csv"), "the exports differ");
    wd.run(&["learn-ccp", "--mode", "update", "p.mcap", "-o", "tp.ron"])
        .ok();
    wd.run(&["learn-ccp", "--mode", "update", "j.mcap", "-o", "tj.ron"])
        .ok();
    // Θ and everything else equal; only the provenance names the file it came from.
    let strip = |s: String| -> Vec<String> {
        s.lines()
            .filter(|l| !l.contains(".mcap"))
            .map(String::from)
            .collect()
    };
    assert_eq!(strip(wd.read("tp.ron")), strip(wd.read("tj.ron")));
    let inspect = wd.run(&["inspect", "p.mcap"]).ok().stdout();
    assert!(inspect.contains("/joint/knee/state"), "{inspect}");
    let candump = |f: &str| wd.run(&["inspect", "--candump", f]).ok().stdout();
    assert_eq!(candump("p.mcap"), candump("j.mcap"));
}

#[test]
fn an_unknown_encoding_is_refused() {
    let wd = Workdir::new();
    wd.run(&["run", "--cycles", "1", "--encoding", "xml", "-o", "s.mcap"])
        .fails_with("\"xml\": expected one of protobuf, json, protobuf-block, protobuf-block-f32");
}

/// `--compression zstd|lz4|none`: the chunks say which, Foxglove's Python reader reads every
/// choice, and ccp's readers get the same messages, bit for bit, from each (with either
/// encoding).
#[test]
fn every_chunk_compression_holds_the_same_messages_for_python_and_for_ccp() {
    let wd = Workdir::new();
    let run = |enc: &str, compression: Option<&str>, out: &str| {
        let mut args = vec![
            "run",
            "--learn",
            "--protocol",
            "learning:6",
            "--log-can",
            "--encoding",
            enc,
            "-o",
            out,
        ];
        if let Some(c) = compression {
            args.extend(["--compression", c]);
        }
        wd.run(&args).ok();
    };
    run("json", None, "default.mcap");
    run("json", Some("zstd"), "zstd.mcap");
    run("json", Some("lz4"), "lz4.mcap");
    run("json", Some("none"), "none.mcap");
    run("protobuf", Some("lz4"), "p-lz4.mcap");
    // The default is zstd, the same bytes as asking for it.
    assert!(
        std::fs::read(wd.path("default.mcap")).unwrap()
            == std::fs::read(wd.path("zstd.mcap")).unwrap()
    );
    for (file, compression) in [
        ("zstd.mcap", "zstd"),
        ("lz4.mcap", "lz4"),
        ("none.mcap", "none"),
        ("p-lz4.mcap", "lz4"),
    ] {
        let out = run_python(
            "check_compression.py",
            &[wd.path(file).as_os_str(), std::ffi::OsStr::new(compression)],
        );
        let counts: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
        assert!(
            counts["messages"].as_u64().unwrap() > 1_000,
            "{file}: {counts}"
        );
    }
    // Python decodes the protobuf lz4 session to the values of the uncompressed JSON one.
    run_python(
        "check_protobuf_session.py",
        &[
            wd.path("p-lz4.mcap").as_os_str(),
            wd.path("none.mcap").as_os_str(),
        ],
    );
    let read = |f: &str| -> Vec<String> {
        let bytes = std::fs::read(wd.path(f)).unwrap();
        ccp::session::records(&bytes)
            .map(|d| format!("{:?}", d.unwrap()))
            .collect()
    };
    let zstd = read("zstd.mcap");
    assert!(zstd.len() > 1_000, "{} messages", zstd.len());
    for f in ["lz4.mcap", "none.mcap", "p-lz4.mcap"] {
        assert!(
            read(f) == zstd,
            "{f}: its messages differ from the zstd session's"
        );
    }
    let sizes: Vec<u64> = ["zstd.mcap", "lz4.mcap", "none.mcap"]
        .iter()
        .map(|f| std::fs::metadata(wd.path(f)).unwrap().len())
        .collect();
    assert!(
        sizes[0] < sizes[1] && sizes[1] < sizes[2],
        "sizes {sizes:?}"
    );
    wd.run(&["export", "lz4.mcap", "-o", "lz4.csv"]).ok();
    wd.run(&["export", "zstd.mcap", "-o", "zstd.csv"]).ok();
    assert!(
        wd.read("lz4.csv") == wd.read("zstd.csv"),
        "the exports differ"
    );
}

#[test]
fn an_unknown_compression_is_refused() {
    let wd = Workdir::new();
    wd.run(&[
        "run",
        "--cycles",
        "1",
        "--compression",
        "gzip",
        "-o",
        "s.mcap",
    ])
    .fails_with("\"gzip\": expected zstd, lz4 or none");
    assert!(!wd.path("s.mcap").exists());
}

#[test]
fn the_default_encoding_is_protobuf_and_json_stays_one_flag_away() {
    let wd = Workdir::new();
    let run = |extra: &[&str], out: &str| {
        let mut args = vec!["run", "--protocol", "learning:4", "--seed", "2"];
        args.extend_from_slice(extra);
        args.extend(["-o", out]);
        wd.run(&args).ok();
    };
    run(&[], "default.mcap");
    run(&["--encoding", "protobuf"], "protobuf.mcap");
    run(&["--encoding", "json"], "json.mcap");
    // The default is protobuf: the same bytes as asking for it.
    assert!(
        std::fs::read(wd.path("default.mcap")).unwrap()
            == std::fs::read(wd.path("protobuf.mcap")).unwrap()
    );
    for (file, message, schema) in [
        ("default.mcap", "protobuf", "protobuf"),
        ("json.mcap", "json", "jsonschema"),
    ] {
        let bytes = std::fs::read(wd.path(file)).unwrap();
        let s = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert!(
            s.channels.len() >= 3,
            "{file}: {} channels",
            s.channels.len()
        );
        for c in s.channels.values() {
            let schema_encoding = c.schema.as_ref().map(|s| s.encoding.as_str());
            assert_eq!(
                (c.message_encoding.as_str(), schema_encoding),
                (message, Some(schema)),
                "{file}: {}",
                c.topic
            );
        }
    }
    // And the Python reader decodes the default session without ccp's code, to the values of
    // the JSON one.
    run_python(
        "check_protobuf_session.py",
        &[
            wd.path("default.mcap").as_os_str(),
            wd.path("json.mcap").as_os_str(),
        ],
    );
}

/// `--encoding protobuf-block` and `protobuf-block-f32`: the joint states 256 ticks a message;
/// the Python decoder reads them from the file alone to the default session's values (f64: bit
/// for bit, f32: rounded to the nearest f32), and ccp's readers give the default's records:
/// the same CSV (f64), the same report digest and replay (f64); replay refuses f32.
#[test]
fn a_block_session_holds_the_default_sessions_values_for_python_and_for_ccp() {
    let wd = Workdir::new();
    let run = |extra: &[&str], out: &str| {
        let mut args = vec!["run", "--protocol", "learning:14", "--log-can"];
        args.extend_from_slice(extra);
        args.extend(["-o", out]);
        wd.run(&args).ok();
    };
    run(&[], "d.mcap");
    run(&["--encoding", "protobuf-block"], "b.mcap");
    run(&["--encoding", "protobuf-block-f32"], "f.mcap");
    let size = |f: &str| std::fs::metadata(wd.path(f)).unwrap().len();
    assert!(size("f.mcap") < size("b.mcap") && size("b.mcap") < size("d.mcap"));
    for (file, precision) in [("b.mcap", "f64"), ("f.mcap", "f32")] {
        let counts = run_python(
            "check_block_session.py",
            &[
                wd.path(file).as_os_str(),
                wd.path("d.mcap").as_os_str(),
                std::ffi::OsStr::new(precision),
            ],
        );
        let counts: serde_json::Value =
            serde_json::from_str(counts.lines().last().unwrap()).unwrap();
        let knee = &counts["/joint/knee/state"];
        let (messages, records) = (knee["messages"].as_u64(), knee["records"].as_u64());
        // 256 ticks a block: the 15,000-odd ticks in 60-odd messages.
        assert!(
            records.unwrap() > 15_000 && messages.unwrap() * 256 >= records.unwrap(),
            "{counts}"
        );
        assert!(messages.unwrap() * 250 < records.unwrap(), "{counts}");
        assert!(counts["/can/frames"]["records"].as_u64().unwrap() > 10_000);
        // And the validator: the blocks against their schema, every tick against JointState's.
        run_python(
            "validate_session.py",
            &[
                wd.path(file).as_os_str(),
                crate::common::repo().join("schemas/session").as_os_str(),
            ],
        );
    }
    // ccp's reader: every joint state of the default, bit for bit (f64) and, for every
    // channel, the same records in the same order (a CAN frame stamped before its tick's joint
    // states may move after them: compared per kind).
    let read = |f: &str| -> Vec<Vec<String>> {
        let bytes = std::fs::read(wd.path(f)).unwrap();
        let mut by_kind = vec![Vec::new(); 3];
        for d in ccp::session::records(&bytes) {
            let d = d.unwrap();
            let k = match &d {
                ccp::session::Decoded::Record(ccp::session::Record::JointState(_)) => 0,
                ccp::session::Decoded::Record(ccp::session::Record::CanFrame(_)) => 1,
                _ => 2,
            };
            by_kind[k].push(format!("{d:?}"));
        }
        by_kind
    };
    let (d, b) = (read("d.mcap"), read("b.mcap"));
    for k in 0..3 {
        assert!(!d[k].is_empty());
        if let Some(i) = (0..d[k].len().min(b[k].len())).find(|&i| d[k][i] != b[k][i]) {
            panic!("kind {k}, record {i} differs:\n{}\n{}", d[k][i], b[k][i]);
        }
        assert_eq!(d[k].len(), b[k].len());
    }
    // The CSV export, byte for byte; the f32 one has the same rows.
    for f in ["d", "b", "f"] {
        wd.run(&["export", &format!("{f}.mcap"), "-o", &format!("{f}.csv")])
            .ok();
    }
    assert!(wd.read("b.csv") == wd.read("d.csv"), "the exports differ");
    assert_eq!(
        wd.read("f.csv").lines().count(),
        wd.read("d.csv").lines().count()
    );
    assert!(wd.read("f.csv") != wd.read("d.csv"));
    // The report's digest of a session: the same from the f64 blocks; the f32 one reads.
    let digest = |f: &str| {
        let bytes = std::fs::read(wd.path(f)).unwrap();
        let mut d = ccp::report::digest::digest(&bytes, |_| Ok(())).unwrap();
        // The header names the encoding (and its format version): nothing else may differ.
        d.metadata.remove("encoding");
        d.metadata.remove("format_version");
        d
    };
    assert!(digest("b.mcap") == digest("d.mcap"), "the digests differ");
    digest("f.mcap");
    // Replay learning: the same Θ from the f64 blocks; f32 is refused, naming why.
    let replay = |f: &str, out: &str| {
        wd.run(&[
            "learn-ccp",
            f,
            "--mode",
            "replay",
            "--cycles",
            "6",
            "--iterations",
            "2",
            "-o",
            out,
        ])
    };
    replay("d.mcap", "td.ron").ok();
    replay("b.mcap", "tb.ron").ok();
    let strip = |s: String| -> Vec<String> {
        s.lines()
            .filter(|l| !l.contains(".mcap"))
            .map(String::from)
            .collect()
    };
    assert_eq!(strip(wd.read("td.ron")), strip(wd.read("tb.ron")));
    replay("f.mcap", "tf.ron").fails_with(
        "its joint states are f32 (channel /joint/knee/state, schema ccp.JointStateBlockF32",
    );
    assert!(!wd.path("tf.ron").exists());
    // The header says what it is; inspect reads it.
    let inspect = wd.run(&["inspect", "b.mcap"]).ok().stdout();
    assert!(inspect.contains("format_version 2"), "{inspect}");
    assert!(inspect.contains("ccp.JointStateBlock"), "{inspect}");
    let s = ccp::session::Summary::from_path(&wd.path("f.mcap")).unwrap();
    assert_eq!(s.metadata["ccp"]["encoding"], "protobuf-block-f32");
    assert_eq!(s.format_version, ccp::session::BLOCK_FORMAT_VERSION);
}

/// The loop's own messages (a safety event and its ramp, learning roll-outs and updates) wait
/// behind the open blocks and come back where the default session has them: the reader's
/// records, message for message, and the CSV export are the default's.
#[test]
fn a_block_session_keeps_safety_events_and_learning_messages_in_place() {
    let wd = Workdir::new();
    let repo = crate::common::repo();
    let estop = repo.join("data/faults/estop.ron");
    let learn = repo.join("data/config/knee-learn.ron");
    let cases: [(&str, Vec<&str>); 2] = [
        (
            "estop",
            vec![
                "run",
                "--protocol",
                "paper-sine",
                "--config",
                estop.to_str().unwrap(),
            ],
        ),
        (
            "learn",
            vec![
                "run",
                "--config",
                learn.to_str().unwrap(),
                "--learn",
                "--protocol",
                "learning:12",
            ],
        ),
    ];
    for (name, args) in cases {
        let mut files = Vec::new();
        for enc in ["protobuf", "protobuf-block"] {
            let out = format!("{name}-{enc}.mcap");
            let mut a = args.clone();
            a.extend(["--encoding", enc, "-o", &out]);
            // The e-stop ends in the safe state: exit code 1, a complete session.
            let r = wd.run(&a);
            assert!(matches!(r.code(), Some(0 | 1)), "{name} {enc}");
            files.push(out);
        }
        let read = |f: &str| -> Vec<String> {
            let bytes = std::fs::read(wd.path(f)).unwrap();
            ccp::session::records(&bytes)
                .map(|d| format!("{:?}", d.unwrap()))
                .collect()
        };
        let (d, b) = (read(&files[0]), read(&files[1]));
        if let Some(i) = (0..d.len().min(b.len())).find(|&i| d[i] != b[i]) {
            panic!("{name}: message {i} differs:\n{}\n{}", d[i], b[i]);
        }
        assert_eq!(d.len(), b.len(), "{name}");
        let json = d.iter().filter(|m| m.starts_with("Json")).count();
        assert!(json > 0, "{name}: no loop messages");
        for f in &files {
            wd.run(&["export", f, "-o", &format!("{f}.csv")]).ok();
        }
        assert!(
            wd.read(&format!("{}.csv", files[0])) == wd.read(&format!("{}.csv", files[1])),
            "{name}: the exports differ"
        );
    }
}
