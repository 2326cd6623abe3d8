//! The clinical curves shipped in `data/gait/`, compiled into the binary so that the simulated
//! pilots and the default model work wherever `ccp` runs. Licence: CC-BY-SA, see
//! `data/gait/README.md`.

use super::conditions::Speed;

/// The percent-of-cycle CSV of a walking-speed group, as shipped.
pub fn csv(speed: Speed) -> &'static str {
    match speed {
        Speed::VerySlow => include_str!("../../data/gait/schwartz2008_very_slow.csv"),
        Speed::Slow => include_str!("../../data/gait/schwartz2008_slow.csv"),
        Speed::Free => include_str!("../../data/gait/schwartz2008_free.csv"),
        Speed::Fast => include_str!("../../data/gait/schwartz2008_fast.csv"),
        Speed::VeryFast => include_str!("../../data/gait/schwartz2008_very_fast.csv"),
    }
}

/// The file name of a group's curve in `data/gait/`.
pub fn file_name(speed: Speed) -> String {
    format!("data/gait/schwartz2008_{}.csv", speed.name())
}
