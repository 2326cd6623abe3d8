//! The `ccp_params` (Θ) artifact loader: `theta::ParamsFile::parse`. Any text gives a file or
//! an error, never a panic; a file that parses survives `to_ron` → `parse` unchanged.
#![no_main]

use ccp::theta::ParamsFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(p) = ParamsFile::parse(text) else {
        return;
    };
    let ron = p.to_ron();
    let back = ParamsFile::parse(&ron).expect("a written Θ file parses");
    assert_eq!(back.to_ron(), ron);
});
