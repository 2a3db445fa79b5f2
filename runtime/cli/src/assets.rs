//! The shipped assets the `cb` command's built-in launch files name: found in the source tree
//! `cb` was built from, so its benchmarks, the fault table and the latency test run from any
//! folder (relative paths in a launch file resolve against the file's own folder, and these
//! files have none).

use std::path::{Path, PathBuf};

/// The folder of the shipped servo parameter files, `assets/params` of the source tree.
pub fn params_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/params")
}

/// `text`, a built-in launch file, with its `"assets/params/…"` paths made absolute.
pub fn with_shipped_params(text: &str) -> String {
    text.replace(
        "\"assets/params/",
        &format!("\"{}/", params_dir().display()),
    )
}
