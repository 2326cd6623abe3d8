//! The gait CSV loader (`ccp fit-dmp`'s input): `gait::parse_csv`, then the demonstration it
//! becomes, with and without a period. Any bytes give data or a `GaitError`, never a panic; a
//! parsed file has one finite value per row in every column and a strictly increasing abscissa.
#![no_main]

use ccp::gait::{cycles::demonstration, parse_csv};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(g) = parse_csv(data, "fuzz.csv", &[]) else {
        return;
    };
    assert!(g.abscissa.windows(2).all(|w| w[0] < w[1]));
    for c in &g.columns {
        assert_eq!(c.values_rad.len(), g.abscissa.len());
        assert!(c.values_rad.iter().all(|v| v.is_finite()));
    }
    for period in [None, Some(1.1), Some(0.01)] {
        if let Ok(d) = demonstration(&g, period) {
            assert_eq!(d.joints.len(), g.columns.len());
            assert!(d.joints.iter().all(|j| j.y_rad.len() == d.times_s.len()));
        }
    }
});
