//! The pilot a run names: A, B or C, or a pilot file (`kind: "pilot"`, `sim::profile`).

use super::io::read_artifact;
use anyhow::{anyhow, Context, Result};
use ccp::sim::pilot::PilotBody;
use ccp::sim::profile::PilotProfile;

/// The pilot called `name` (`--pilot`, the configuration's `pilot`), with the file's text when
/// it came from one (the session attaches it).
pub fn resolve(name: &str) -> Result<(PilotProfile, Option<String>)> {
    if name.ends_with(".ron") {
        let input = read_artifact(std::path::Path::new(name))?;
        let text = input.text()?.to_string();
        let p = PilotProfile::from_ron(&text).with_context(|| input.name.clone())?;
        return Ok((p, Some(text)));
    }
    let body = PilotBody::parse(name).map_err(|e| anyhow!("--pilot: {e}, or a pilot FILE.ron"))?;
    Ok((PilotProfile::named(body), None))
}
