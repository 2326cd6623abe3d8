//! The `dmp_model` artifact loader: `ModelFile::parse`. Any text gives a model or a
//! `ModelError`, never a panic; a model that parses yields its primitives and survives
//! `to_ron` → `parse` unchanged (compared as RON text, so that NaN-free equality is not assumed).
#![no_main]

use ccp::model::ModelFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(m) = ModelFile::parse(text) else {
        return;
    };
    m.primitives().expect("a parsed model has valid primitives");
    let ron = m.to_ron();
    let back = ModelFile::parse(&ron).expect("a written model parses");
    assert_eq!(back.to_ron(), ron);
});
