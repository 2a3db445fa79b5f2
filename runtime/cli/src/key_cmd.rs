//! `cb key`: robot link keys (docs/SECURITY.md).

use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum KeyCmd {
    /// Writes a fresh link key: 32 random bytes, mode 0600, never over an existing file. Give
    /// the same file (copied by a private channel) to the bridge's and the robot's
    /// `--key-file`.
    New {
        /// Where to write it.
        path: PathBuf,
    },
}

/// `cb key`.
pub fn main(cmd: KeyCmd) -> Result<()> {
    match cmd {
        KeyCmd::New { path } => {
            cb_wire::LinkKey::create(&path).with_context(|| "cb key new".to_string())?;
            println!(
                "wrote {} (32 random bytes, mode 0600): give it to both ends as --key-file",
                path.display()
            );
            Ok(())
        }
    }
}
