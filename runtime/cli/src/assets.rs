//! The shipped assets the `cb` command's built-in groups start from. The launch files are
//! embedded, so `cb` needs no working directory; their relative paths resolve against their
//! folder in the source tree `cb` was built from, where the servo's parameter files are.

use anyhow::{Context, Result};
use cb_runtime::LaunchFile;
use std::path::{Path, PathBuf};

/// The folder of the shipped servo parameter files, `assets/params` of the source tree.
pub fn params_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/params")
}

/// The folder of the shipped launch files, `assets/launch` of the source tree.
pub fn launch_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/launch")
}

/// The shipped launch files `cb` starts its built-in groups from, by file name.
const LAUNCH_FILES: &[(&str, &str)] = &[
    (
        "stepping.toml",
        include_str!("../../../assets/launch/stepping.toml"),
    ),
    (
        "stepping-hw.toml",
        include_str!("../../../assets/launch/stepping-hw.toml"),
    ),
    (
        "stepping-nominal.toml",
        include_str!("../../../assets/launch/stepping-nominal.toml"),
    ),
    (
        "stepping-nominal-hw.toml",
        include_str!("../../../assets/launch/stepping-nominal-hw.toml"),
    ),
    (
        "stepping-python.toml",
        include_str!("../../../assets/launch/stepping-python.toml"),
    ),
];

/// The shipped launch file `assets/launch/NAME`, embedded in `cb`, to change through the
/// launch API (`member_mut`, `set_arg`, …); its relative paths resolve against
/// [`launch_dir`]. `name` must be one of [`LAUNCH_FILES`].
pub fn shipped_launch(name: &str) -> Result<LaunchFile> {
    let (_, text) = LAUNCH_FILES
        .iter()
        .find(|(n, _)| *n == name)
        .with_context(|| format!("`{name}` is not a launch file embedded in cb"))?;
    Ok(LaunchFile::parse(text, &launch_dir().join(name))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_embedded_launch_file_parses_and_is_the_shipped_one() {
        for (name, text) in LAUNCH_FILES {
            let lf = shipped_launch(name).unwrap();
            assert_eq!(lf.base_dir(), launch_dir(), "{name}");
            let on_disk = std::fs::read_to_string(launch_dir().join(name)).unwrap();
            assert_eq!(*text, on_disk, "{name}");
        }
    }
}
