//! `cb bench sim` (filled in with the sim issue).

use anyhow::Result;

pub fn run(_steps: usize, _iterations: Option<usize>, _json: bool) -> Result<()> {
    anyhow::bail!("cb bench sim: not built yet")
}
