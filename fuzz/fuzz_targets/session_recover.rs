//! Session recovery (`ccp recover`): `session::recover` over any bytes gives a rebuilt file or
//! an error, never a panic. A rebuilt file is complete (recovering it again cuts nothing) and a
//! fixed point: recovering it again gives the same bytes.
#![no_main]

use ccp::session::recover;
use libfuzzer_sys::fuzz_target;
use std::io::Cursor;

fuzz_target!(|data: &[u8]| {
    let Ok((first, out)) = recover(data, Cursor::new(Vec::new())) else {
        return;
    };
    let out = out.into_inner();
    let (again, out2) =
        recover(&out, Cursor::new(Vec::new())).expect("a recovered session recovers");
    assert!(
        again.cut.is_none(),
        "the rebuilt file is cut: {:?}",
        again.cut
    );
    assert_eq!(again.messages(), first.messages());
    assert_eq!(again.channels, first.channels);
    assert!(
        out2.into_inner() == out,
        "recovering a rebuilt file changed it"
    );
});
