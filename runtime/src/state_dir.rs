//! The state directory: one JSON file per running group, where `cb status`, `cb stop` and the
//! other commands find a group's supervisor, its members' pids and its iceoryx2 prefix.
//!
//! It is private to the user who runs the groups: `$CB_STATE_DIR`, else
//! `$XDG_RUNTIME_DIR/cb`, else `/tmp/cb-state-<uid>`, created with mode 0700. A directory
//! that is a symlink, is owned by another user, or is writable by group or others is refused
//! with an error that names it (another local user who made it first could otherwise plant
//! pids for `cb stop` to signal, or links for the supervisor to write through). Files are
//! written to a fresh temporary opened with `O_NOFOLLOW | O_EXCL` and renamed into place, and
//! read with `O_NOFOLLOW`.
//!
//! Each pid in a state file is stored with its start time, and is signalled only while it is
//! still that process ([`crate::process::same_process`]), so a pid recycled by the kernel or
//! planted in a state file is never signalled.

use std::io::{Read, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// What is wrong with the state directory.
#[derive(Debug, thiserror::Error)]
pub enum StateDirError {
    /// It could not be created or read.
    #[error("state directory {path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A folder on its path, or a run folder, could be changed by another user.
    #[error(
        "{path} could be changed by another user ({why}): use a folder whose every parent \
         belongs to you or root and is not writable by others (unless sticky, as /tmp)"
    )]
    Untrusted {
        /// The folder or link.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// It is not a private directory of this user.
    #[error(
        "state directory {path} is not private to this user ({why}): remove it, or set \
         CB_STATE_DIR to a directory of your own with mode 0700"
    )]
    NotPrivate {
        /// The directory.
        path: PathBuf,
        /// What is wrong: a symlink, another owner, or the mode.
        why: String,
    },
}

/// The state directory: `$CB_STATE_DIR`, else `$XDG_RUNTIME_DIR/cb`, else
/// `/tmp/cb-state-<uid>`. Not created or checked here: see [`ensure_private`].
pub fn state_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("CB_STATE_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(d).join("cb");
    }
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    PathBuf::from(format!("/tmp/cb-state-{uid}"))
}

/// Creates `dir` (mode 0700, parents as needed) if it is missing, then checks that it is a
/// directory (not a symlink to one) owned by this user and not writable by group or others.
pub fn ensure_private(dir: &Path) -> Result<(), StateDirError> {
    if std::fs::symlink_metadata(dir).is_err() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|source| StateDirError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
    }
    check_private(dir)
}

/// Checks that no other user can replace `path` or a folder on its way: every link on the
/// path belongs to this user or root, and every folder above the path's final target belongs
/// to this user or root and is writable by no one else, unless it is sticky (as /tmp is, where
/// nobody but an entry's owner may rename or remove it).
pub fn check_ancestors(path: &Path) -> Result<(), StateDirError> {
    let uid = current_uid();
    let untrusted = |p: &Path, why: String| StateDirError::Untrusted {
        path: p.to_path_buf(),
        why,
    };
    let abs = std::path::absolute(path).map_err(|source| StateDirError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    // The links on the path as written.
    let mut prefix = PathBuf::new();
    for c in abs.components() {
        prefix.push(c);
        if let Ok(md) = std::fs::symlink_metadata(&prefix) {
            if md.file_type().is_symlink() && md.uid() != uid && md.uid() != 0 {
                return Err(untrusted(
                    &prefix,
                    format!("a link owned by uid {}", md.uid()),
                ));
            }
        }
    }
    // The folders above the final target.
    let real = std::fs::canonicalize(&abs).map_err(|source| StateDirError::Io {
        path: abs.clone(),
        source,
    })?;
    for dir in real.ancestors().skip(1) {
        let md = std::fs::metadata(dir).map_err(|source| StateDirError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        if md.uid() != uid && md.uid() != 0 {
            return Err(untrusted(dir, format!("owned by uid {}", md.uid())));
        }
        let mode = md.permissions().mode();
        if mode & 0o022 != 0 && mode & 0o1000 == 0 {
            return Err(untrusted(
                dir,
                format!(
                    "mode {:04o}, writable by others and not sticky",
                    mode & 0o7777
                ),
            ));
        }
    }
    Ok(())
}

/// Creates the run folder `dir` (parents as needed) if it is missing, then checks that it is
/// this user's, no link, not writable by group or others, and on a path no other user can
/// change ([`check_ancestors`]): a folder another user made first, with links planted in it,
/// is refused rather than written through.
pub fn ensure_run_folder(dir: &Path) -> Result<(), StateDirError> {
    if std::fs::symlink_metadata(dir).is_err() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .create(dir)
            .map_err(|source| StateDirError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
    }
    let md = std::fs::symlink_metadata(dir).map_err(|source| StateDirError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let refuse = |why: String| {
        Err(StateDirError::Untrusted {
            path: dir.to_path_buf(),
            why,
        })
    };
    if md.file_type().is_symlink() {
        return refuse("the run folder is a link".into());
    }
    if !md.is_dir() {
        return refuse("not a directory".into());
    }
    if md.uid() != current_uid() {
        return refuse(format!("the run folder is owned by uid {}", md.uid()));
    }
    let mode = md.permissions().mode() & 0o7777;
    if mode & 0o022 != 0 {
        return refuse(format!(
            "the run folder's mode {mode:04o} lets others write in it"
        ));
    }
    check_ancestors(dir)
}

fn current_uid() -> u32 {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() }
}

/// Checks, without creating anything, that `dir` is a private directory of this user, on a
/// path no other user can change ([`check_ancestors`]).
pub fn check_private(dir: &Path) -> Result<(), StateDirError> {
    let md = std::fs::symlink_metadata(dir).map_err(|source| StateDirError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let refuse = |why: String| {
        Err(StateDirError::NotPrivate {
            path: dir.to_path_buf(),
            why,
        })
    };
    if md.file_type().is_symlink() {
        return refuse("a symlink".into());
    }
    if !md.is_dir() {
        return refuse("not a directory".into());
    }
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    if md.uid() != uid {
        return refuse(format!("owned by uid {}, not {uid}", md.uid()));
    }
    let mode = md.permissions().mode() & 0o777;
    if mode & 0o022 != 0 {
        return refuse(format!("mode {mode:04o}, writable by group or others"));
    }
    check_ancestors(dir)
}

/// Writes `bytes` to `dir/name` through a fresh temporary in `dir` (`O_CREAT | O_EXCL |
/// O_NOFOLLOW`, mode 0600) renamed over it, so no reader sees half a file and no link planted
/// in the directory is followed.
pub fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = dir.join(format!(".{name}.tmp"));
    // A temporary left by a crash (or a planted link: unlink does not follow it).
    let _ = std::fs::remove_file(&tmp);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(&tmp)?;
    f.write_all(bytes)?;
    drop(f);
    std::fs::rename(&tmp, dir.join(name))
}

/// Reads `dir/name`, refusing to follow a symlink.
pub fn read_file(dir: &Path, name: &str) -> std::io::Result<String> {
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(dir.join(name))?;
    let mut s = String::new();
    f.read_to_string(&mut s)?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cb-state-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_missing_directory_is_made_private_and_a_shared_or_linked_one_is_refused() {
        let d = scratch("mk").join("nested");
        ensure_private(&d).unwrap();
        let mode = std::fs::metadata(&d).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);

        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ensure_private(&d).unwrap_err().to_string();
        assert!(
            e.contains(&d.display().to_string()) && e.contains("0777"),
            "{e}"
        );

        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).unwrap();
        let link = d.with_file_name("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&d, &link).unwrap();
        let e = ensure_private(&link).unwrap_err().to_string();
        assert!(e.contains("symlink"), "{e}");
        let _ = std::fs::remove_dir_all(d.parent().unwrap());
    }

    #[test]
    fn a_file_is_written_whole_and_a_planted_link_is_neither_followed_nor_read() {
        let d = scratch("write");
        ensure_private(&d).unwrap();
        let victim = d.join("victim");
        std::fs::write(&victim, b"keep").unwrap();
        // A link where the temporary goes, and one in the file's place.
        std::os::unix::fs::symlink(&victim, d.join(".g.json.tmp")).unwrap();
        std::os::unix::fs::symlink(&victim, d.join("g.json")).unwrap();
        assert!(read_file(&d, "g.json").is_err(), "a link was read");
        write_file(&d, "g.json", b"{}").unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
        assert_eq!(read_file(&d, "g.json").unwrap(), "{}");
        let md = std::fs::symlink_metadata(d.join("g.json")).unwrap();
        assert!(md.is_file() && md.permissions().mode() & 0o777 == 0o600);
        let _ = std::fs::remove_dir_all(&d);
    }
}
