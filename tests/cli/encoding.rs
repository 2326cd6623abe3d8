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
