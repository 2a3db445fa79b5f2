//! The link key: 32 random bytes in a file only its owner can read.
//!
//! [`LinkKey::load`] refuses, with an error that names the file and says how to fix it, a path
//! that is a symlink or not a regular file, a file another user owns, one whose mode gives
//! group or others any access (it must be 0600 or 0400), and one that is not exactly
//! [`KEY_LEN`] bytes. [`LinkKey::create`] writes a fresh one safely (`O_CREAT | O_EXCL |
//! O_NOFOLLOW`, mode 0600, the bytes from the kernel's `getrandom`). A key never travels on a
//! command line or in the environment: members take `--key-file PATH`.

use std::io::{Read, Write};
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// Opens a secret file (a link key, a TLS private key) for reading, refusing, by the rule of
/// the module docs, a symlink or anything but a regular file, a file of another user's, and one
/// whose mode gives group or others any access. Its length is the caller's to check.
pub fn open_secret(path: &Path) -> Result<std::fs::File, KeyError> {
    let p = || path.to_path_buf();
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(path)
        .map_err(|source| {
            if source.raw_os_error() == Some(libc::ELOOP) {
                KeyError::NotRegular { path: p() }
            } else {
                KeyError::Io { path: p(), source }
            }
        })?;
    let m = f
        .metadata()
        .map_err(|source| KeyError::Io { path: p(), source })?;
    if !m.file_type().is_file() {
        return Err(KeyError::NotRegular { path: p() });
    }
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    if m.uid() != uid {
        return Err(KeyError::Owner {
            path: p(),
            owner: m.uid(),
            uid,
        });
    }
    let mode = m.mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(KeyError::Mode { path: p(), mode });
    }
    Ok(f)
}

/// Bytes of a link key.
pub const KEY_LEN: usize = 32;

/// Why a key file is refused.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The file cannot be opened or read.
    #[error("key file {path}: {source} (create one with `cb key new {path}`)")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A symlink, a directory, a device…
    #[error("key file {path}: not a regular file (a symlink is refused too): point --key-file at the file itself")]
    NotRegular {
        /// The file.
        path: PathBuf,
    },
    /// Owned by another user.
    #[error("key file {path}: owned by uid {owner}, this process runs as uid {uid}: a key must belong to the user who uses it (`chown {uid} {path}`)")]
    Owner {
        /// The file.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// This process's uid.
        uid: u32,
    },
    /// Group or others may read or write it.
    #[error("key file {path}: mode {mode:04o} lets others read or change it: `chmod 600 {path}`")]
    Mode {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Not 32 bytes.
    #[error("key file {path}: {len} bytes, a key is {KEY_LEN} random bytes (write one with `cb key new PATH`)")]
    Length {
        /// The file.
        path: PathBuf,
        /// Its length.
        len: u64,
    },
    /// The file exists (`create` never overwrites).
    #[error("{path} exists: a key is never overwritten; remove it first if it is to be replaced")]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// The kernel gave no random bytes.
    #[error("no random bytes from the kernel: {0}")]
    Random(String),
}

/// A link's pre-shared key.
#[derive(Clone)]
pub struct LinkKey([u8; KEY_LEN]);

impl core::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("LinkKey(..)")
    }
}

/// Fills `buf` from the kernel's random source.
pub fn random_bytes(buf: &mut [u8]) -> Result<(), KeyError> {
    use rand::RngCore;
    rand::rngs::OsRng
        .try_fill_bytes(buf)
        .map_err(|e| KeyError::Random(e.to_string()))
}

impl LinkKey {
    /// A key from its bytes (tests, benches).
    pub fn from_bytes(b: [u8; KEY_LEN]) -> Self {
        Self(b)
    }

    /// The key's bytes.
    pub fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// Reads a key file, refusing any that others could read or change (module docs).
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let p = || path.to_path_buf();
        let mut f = open_secret(path)?;
        let m = f
            .metadata()
            .map_err(|source| KeyError::Io { path: p(), source })?;
        if m.len() != KEY_LEN as u64 {
            return Err(KeyError::Length {
                path: p(),
                len: m.len(),
            });
        }
        let mut b = [0u8; KEY_LEN];
        f.read_exact(&mut b)
            .map_err(|source| KeyError::Io { path: p(), source })?;
        Ok(Self(b))
    }

    /// Writes a fresh random key to `path` (mode 0600; never over an existing file or through
    /// a symlink) and returns it.
    pub fn create(path: &Path) -> Result<Self, KeyError> {
        let mut b = [0u8; KEY_LEN];
        random_bytes(&mut b)?;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(path)
            .map_err(|source| match source.kind() {
                std::io::ErrorKind::AlreadyExists => KeyError::Exists {
                    path: path.to_path_buf(),
                },
                _ => KeyError::Io {
                    path: path.to_path_buf(),
                    source,
                },
            })?;
        f.write_all(&b)
            .and_then(|_| f.sync_all())
            .map_err(|source| KeyError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self(b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cb-key-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_created_key_loads_and_is_never_overwritten() {
        let d = dir("create");
        let p = d.join("robot.key");
        let k = LinkKey::create(&p).unwrap();
        let m = std::fs::metadata(&p).unwrap();
        assert_eq!(m.permissions().mode() & 0o777, 0o600);
        assert_eq!(LinkKey::load(&p).unwrap().bytes(), k.bytes());
        assert!(matches!(LinkKey::create(&p), Err(KeyError::Exists { .. })));
        let other = LinkKey::create(&d.join("b.key")).unwrap();
        assert_ne!(other.bytes(), k.bytes(), "random");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_open_mode_a_symlink_and_a_short_file_are_refused_by_name() {
        let d = dir("refuse");
        let p = d.join("k");
        LinkKey::create(&p).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = LinkKey::load(&p).unwrap_err().to_string();
        assert!(
            e.contains(&p.display().to_string()) && e.contains("chmod 600"),
            "{e}"
        );
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        let link = d.join("link");
        std::os::unix::fs::symlink(&p, &link).unwrap();
        let e = LinkKey::load(&link).unwrap_err();
        assert!(matches!(e, KeyError::NotRegular { .. }), "{e}");
        let short = d.join("short");
        std::fs::write(&short, b"0123").unwrap();
        std::fs::set_permissions(&short, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(matches!(
            LinkKey::load(&short),
            Err(KeyError::Length { len: 4, .. })
        ));
        let e = LinkKey::load(&d.join("missing")).unwrap_err().to_string();
        assert!(e.contains("cb key new"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
