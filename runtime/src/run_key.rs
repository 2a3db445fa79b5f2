//! A secret for one run: `{run_key}` in a member's arguments is replaced by the path of a file
//! of 32 random bytes that the supervisor writes into its private state directory (mode 0600,
//! never through a symlink; [`crate::state_dir`]) before the members start and removes when
//! the run ends.
//!
//! Members of one group on one machine that must authenticate to each other (the hardware
//! bridge and the robot emulator on loopback) get a key that no other user can read and that
//! no earlier run had, without anyone provisioning one. Links between hosts take a provisioned
//! key file instead (`cb key new PATH`).

use std::path::{Path, PathBuf};

/// The placeholder in a member's arguments.
pub const PLACEHOLDER: &str = "{run_key}";
/// Bytes of a run key.
pub const LEN: usize = 32;

/// Whether any of `args` names the run key.
pub fn wanted<'a>(mut args: impl Iterator<Item = &'a String>) -> bool {
    args.any(|a| a.contains(PLACEHOLDER))
}

/// `args` with the placeholder replaced by `path`.
pub fn substitute(args: &[String], path: Option<&Path>) -> Vec<String> {
    match path {
        None => args.to_vec(),
        Some(p) => args
            .iter()
            .map(|a| a.replace(PLACEHOLDER, &p.display().to_string()))
            .collect(),
    }
}

/// Writes a fresh run key for `group` into `dir` (already private) and returns its path.
pub fn create(dir: &Path, group: &str) -> std::io::Result<PathBuf> {
    let mut b = [0u8; LEN];
    crate::domain::random_bytes(&mut b)?;
    let name = format!("{group}.run-key");
    crate::state_dir::write_file(dir, &name, &b)?;
    Ok(dir.join(name))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_run_key_is_private_random_and_substituted() {
        let d = std::env::temp_dir().join(format!("cb-runkey-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        crate::state_dir::ensure_private(&d).unwrap();
        let a = create(&d, "g1").unwrap();
        let b = create(&d, "g2").unwrap();
        assert_eq!(
            std::fs::metadata(&a).unwrap().permissions().mode() & 0o777,
            0o600
        );
        let (ka, kb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(ka.len(), LEN);
        assert_ne!(ka, kb);
        let args = vec!["--key-file".to_string(), PLACEHOLDER.to_string()];
        assert!(wanted(args.iter()));
        assert_eq!(substitute(&args, Some(&a))[1], a.display().to_string());
        assert!(!wanted(["--x".to_string()].iter()));
        let _ = std::fs::remove_dir_all(&d);
    }
}
