//! Which workspace package builds a member binary, so that `cb launch` of a launch file whose
//! member is not built says the exact `cargo build` line instead of only "not found".
//!
//! The README's first command builds only the `cb` command and the main job's members (the
//! workspace's `default-members`); the hardware bridge, the robot emulator, the Zenoh bridge
//! and the ping pair are built by `cargo build --workspace` or by the line this module prints.

use cb_runtime::launch::LaunchError;
use cb_runtime::supervisor::SupervisorError;
use std::path::Path;

/// Every member binary of this workspace and the package that builds it (the `[[bin]]`
/// tables of the process crates' `Cargo.toml`; a unit test keeps the two in step).
pub const MEMBER_PACKAGES: &[(&str, &str)] = &[
    ("cb-logger", "cb-logger"),
    ("cb-learner", "cb-learner"),
    ("cb-sim", "cb-sim"),
    ("cb-servo", "cb-servo"),
    ("cb-hw-bridge", "cb-hw-bridge"),
    ("cb-robot-emu", "cb-robot-emu"),
    ("cb-zenoh", "cb-zenoh"),
    ("cb-ticker", "cb-ping"),
    ("cb-echo", "cb-ping"),
];

/// The package that builds member binary `binary` (a bare name or a path ending in one).
pub fn package_of(binary: &str) -> Option<&'static str> {
    let name = Path::new(binary).file_name()?.to_str()?;
    MEMBER_PACKAGES
        .iter()
        .find(|(b, _)| *b == name)
        .map(|(_, p)| *p)
}

/// `--release` when the running `cb` is a release build (it sits in a `release` folder), so
/// that the member is built into the folder `cb` looks in.
fn profile_flag(exe: Option<&Path>) -> &'static str {
    let in_release = exe
        .and_then(Path::parent)
        .and_then(Path::file_name)
        .is_some_and(|d| d == "release");
    if in_release {
        " --release"
    } else {
        ""
    }
}

/// The build line for a missing member binary found anywhere in `err`'s chain, if the binary
/// is one of this workspace's.
pub fn hint(err: &anyhow::Error) -> Option<String> {
    let binary = err.chain().find_map(|c| {
        let launch = c.downcast_ref::<LaunchError>().or_else(|| {
            c.downcast_ref::<SupervisorError>().and_then(|s| match s {
                SupervisorError::Launch(l) => Some(l),
                _ => None,
            })
        })?;
        match launch {
            LaunchError::MissingBinary { binary, .. } => Some(binary.clone()),
            _ => None,
        }
    })?;
    let exe = std::env::current_exe().ok();
    Some(hint_for(&binary, exe.as_deref()))
}

/// The hint for `binary` when `cb` runs as `exe`.
fn hint_for(binary: &str, exe: Option<&Path>) -> String {
    let flag = profile_flag(exe);
    match package_of(binary) {
        Some(pkg) => format!(
            "`{binary}` is built by package `{pkg}`, which `cargo build{flag}` alone leaves \
             out: build it with `cargo build{flag} -p {pkg}` (or every member with \
             `cargo build{flag} --workspace`)"
        ),
        None => format!(
            "`{binary}` is not one of this workspace's binaries: install it on PATH, or give \
             its path in the launch file's `binary`"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `[[bin]]` names of every package in the workspace, read from the manifests.
    fn workspace_bins() -> Vec<(String, String)> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut out = Vec::new();
        for dir in std::fs::read_dir(root.join("processes")).expect("processes/") {
            let manifest = dir.expect("entry").path().join("Cargo.toml");
            let txt = std::fs::read_to_string(&manifest).expect("Cargo.toml");
            let v: toml::Value = toml::from_str(&txt).expect("manifest parses");
            let pkg = v["package"]["name"].as_str().expect("name").to_string();
            for b in v
                .get("bin")
                .and_then(|b| b.as_array())
                .into_iter()
                .flatten()
            {
                let name = b["name"].as_str().expect("bin name").to_string();
                out.push((name, pkg.clone()));
            }
        }
        out
    }

    #[test]
    fn the_table_names_every_member_binary_and_its_package() {
        let mut bins = workspace_bins();
        bins.sort();
        let mut table: Vec<(String, String)> = MEMBER_PACKAGES
            .iter()
            .map(|(b, p)| (b.to_string(), p.to_string()))
            .collect();
        table.sort();
        assert_eq!(
            table, bins,
            "MEMBER_PACKAGES is out of step with processes/*/Cargo.toml"
        );
    }

    #[test]
    fn the_hint_gives_the_package_and_the_profile_of_the_running_cb() {
        let rel = Path::new("/x/target/release/cb");
        let dbg = Path::new("/x/target/debug/cb");
        let h = hint_for("cb-zenoh", Some(rel));
        assert!(h.contains("cargo build --release -p cb-zenoh"), "{h}");
        let h = hint_for("/some/where/cb-ticker", Some(dbg));
        assert!(h.contains("cargo build -p cb-ping"), "{h}");
        assert!(!h.contains("--release"), "{h}");
        let h = hint_for("my-robot-driver", Some(rel));
        assert!(h.contains("not one of this workspace's binaries"), "{h}");
    }
}
