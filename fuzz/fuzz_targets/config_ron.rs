//! The run configuration loader (`ccp run --config`): `config::RunConfig::parse`, then
//! `validate`. Any text gives a configuration or an error, never a panic; a configuration that
//! parses survives `to_commented_ron` (the form `ccp run` records in a session) → `parse`.
#![no_main]

use ccp::config::RunConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(c) = RunConfig::parse(text) else {
        return;
    };
    let _ = c.validate();
    let ron = c.to_commented_ron();
    let back = RunConfig::parse(&ron).expect("a written configuration parses");
    assert_eq!(back.to_commented_ron(), ron);
});
