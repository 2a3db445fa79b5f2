//! A group's iceoryx2 domain: the file prefix of its segments in /dev/shm and the root
//! directory of its static files, both its user's alone.
//!
//! iceoryx2 keeps a domain's shared memory in /dev/shm, which every user of the machine
//! shares, under a file prefix, and its service and node files under a root directory
//! (`/tmp/iceoryx2/` by default, which the first user to run makes `drwxr-x---` for everyone
//! else). It creates the domain's management segment with mode 0666 and, opening a segment
//! that exists but is empty, waits without end. A domain whose names another user can guess
//! can therefore be planted (a launch that hangs), truncated (an e-stop that hangs) or read.
//! A run's domain ([`Domain::create`]) is instead:
//!
//! * **unguessable**: the prefix `cb<uid>_<group>_<16 random hex digits>_`, drawn fresh for
//!   each run from `getrandom` and recorded in the group's state file, where every tool
//!   finds it ([`Domain::from_state`]); members get it as `CB_IOX_PREFIX` and `CB_IOX_ROOT`;
//! * **private**: the root is `<state dir>/iox/<the same random part>/`, created 0700 inside
//!   the private state directory ([`crate::state_dir`]), so no other user can enter it;
//! * **checked before use**: a /dev/shm file with the prefix, or a root, that already exists
//!   is refused by name with its owner, before anything is created;
//! * **sealed**: [`Domain::seal`] takes the group and other bits off every segment of the
//!   prefix (iceoryx2's 0666 management segment among them) as soon as it exists, and reports
//!   any file of the prefix that another user made;
//! * **removed whole** at the end of the run or by `cb stop` ([`Domain::remove`]).

use crate::ipc::IpcError;
use iceoryx2::prelude::*;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path as StdPath, PathBuf};

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The environment variable carrying a domain's prefix to a member.
pub const PREFIX_ENV: &str = "CB_IOX_PREFIX";
/// The environment variable carrying a domain's root directory to a member.
pub const ROOT_ENV: &str = "CB_IOX_ROOT";

/// Random bytes in a run's prefix (16 hex digits, 64 bits; chosen here: far beyond what a
/// local user can try before the run creates its files).
const RANDOM_BYTES: usize = 8;

/// What is wrong with a domain.
#[derive(Debug, thiserror::Error)]
pub enum DomainError {
    /// A file or directory of the domain exists and belongs to another user, or is not what
    /// the domain would have made.
    #[error(
        "{path} is owned by uid {owner}, not by this user (uid {uid}): another user made it; \
         the group will not use it"
    )]
    Foreign {
        /// The file.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// This user.
        uid: u32,
    },
    /// A file of the domain exists before the run made it.
    #[error("{path} exists before the run made it (owner uid {owner}); refusing to use it")]
    Exists {
        /// The file.
        path: PathBuf,
        /// Its owner.
        owner: u32,
    },
    /// The private directories could not be made or read.
    #[error(transparent)]
    StateDir(#[from] crate::state_dir::StateDirError),
    /// An OS call failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A member was started without its domain.
    #[error(
        "no iceoryx2 domain: {PREFIX_ENV} and {ROOT_ENV} are unset and group `{group}` has no \
         state file ({why}); start the group with `cb launch`"
    )]
    Unknown {
        /// The group.
        group: String,
        /// Why its state file gave none.
        why: String,
    },
}

/// A group's iceoryx2 domain (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain {
    prefix: String,
    root: PathBuf,
}

fn uid() -> u32 {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() }
}

/// Fills `buf` from the kernel's random source.
pub fn random_bytes(buf: &mut [u8]) -> std::io::Result<()> {
    let mut got = 0;
    while got < buf.len() {
        // SAFETY: writes at most buf.len() - got bytes into the rest of `buf`.
        let r = unsafe { libc::getrandom(buf[got..].as_mut_ptr().cast(), buf.len() - got, 0) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e);
        }
        got += r as usize;
    }
    Ok(())
}

impl Domain {
    /// The domain of `prefix` with its root `root`, as recorded (a state file, a member's
    /// environment). Creates and checks nothing.
    pub fn new(prefix: impl Into<String>, root: impl Into<PathBuf>) -> Self {
        Self {
            prefix: prefix.into(),
            root: root.into(),
        }
    }

    /// A fresh domain for a run of `group`: an unguessable prefix, a new 0700 root in the
    /// private state directory, and nothing of either existing before (each refused by name
    /// with its owner).
    pub fn create(group: &str) -> Result<Self, DomainError> {
        let mut r = [0u8; RANDOM_BYTES];
        let dir = crate::state_dir::state_dir();
        random_bytes(&mut r).map_err(|source| DomainError::Io {
            path: dir.clone(),
            source,
        })?;
        let tag: String = r.iter().map(|b| format!("{b:02x}")).collect();
        crate::state_dir::ensure_private(&dir)?;
        let iox = dir.join("iox");
        crate::state_dir::ensure_private(&iox)?;
        let d = Self {
            prefix: format!("cb{}_{group}_{tag}_", uid()),
            root: iox.join(&tag),
        };
        d.refuse_existing()?;
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&d.root)
            .map_err(|source| DomainError::Io {
                path: d.root.clone(),
                source,
            })?;
        Ok(d)
    }

    /// The domain a member was given (`CB_IOX_PREFIX`, `CB_IOX_ROOT`), if both are set.
    pub fn from_env() -> Option<Self> {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        Some(Self::new(var(PREFIX_ENV)?, var(ROOT_ENV)?))
    }

    /// The domain a running group's state file records.
    pub fn from_state(state: &serde_json::Value) -> Option<Self> {
        Some(Self::new(
            state["prefix"].as_str()?,
            state["iox_root"].as_str()?,
        ))
    }

    /// The domain of the running group `group`, found through its state file.
    pub fn of_running_group(group: &str) -> Result<Self, DomainError> {
        let unknown = |why: String| DomainError::Unknown {
            group: group.into(),
            why,
        };
        crate::launch::check_group_name(group).map_err(|e| unknown(e.to_string()))?;
        let state = crate::supervisor::state::load_state(group).map_err(unknown)?;
        Self::from_state(&state).ok_or_else(|| unknown("it names no domain".into()))
    }

    /// The domain given in the environment, else that of the running group `group`.
    pub fn for_member(group: &str) -> Result<Self, DomainError> {
        match Self::from_env() {
            Some(d) => Ok(d),
            None => Self::of_running_group(group),
        }
    }

    /// The file prefix of the domain's segments in /dev/shm.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The root directory of the domain's static files.
    pub fn root(&self) -> &StdPath {
        &self.root
    }

    /// The iceoryx2 configuration of the domain: the default with this prefix and root.
    pub fn config(&self) -> Result<Config, IpcError> {
        let invalid = |name: String, e: String| IpcError::InvalidName { name, reason: e };
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(|e| invalid(self.prefix.clone(), format!("{e:?}")))?;
        let root = format!("{}/", self.root.display());
        let path =
            Path::new(root.as_bytes()).map_err(|e| invalid(root.clone(), format!("{e:?}")))?;
        config.global.set_root_path(&path);
        Ok(config)
    }

    /// The domain's segments in /dev/shm now.
    pub fn segments(&self) -> Vec<PathBuf> {
        std::fs::read_dir(SHM_DIR)
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .filter(|e| e.file_name().to_string_lossy().starts_with(&self.prefix))
                    .map(|e| e.path())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Refuses a domain any of whose files already exists.
    fn refuse_existing(&self) -> Result<(), DomainError> {
        for p in self
            .segments()
            .into_iter()
            .chain(std::iter::once(self.root.clone()))
        {
            if let Ok(md) = std::fs::symlink_metadata(&p) {
                if md.uid() != uid() {
                    return Err(DomainError::Foreign {
                        path: p,
                        owner: md.uid(),
                        uid: uid(),
                    });
                }
                return Err(DomainError::Exists {
                    path: p,
                    owner: md.uid(),
                });
            }
        }
        Ok(())
    }

    /// Takes the group and other permission bits off every segment of the domain (iceoryx2
    /// makes its management segment 0666); returns how many it changed. A segment of the
    /// prefix that another user made, or that is not a regular file, is an error naming it:
    /// the domain is no longer its user's alone.
    ///
    /// Safe against a planted link: a file's owner is checked with `lstat` first, and in the
    /// sticky /dev/shm nobody but its owner can replace a file of this user's.
    pub fn seal(&self) -> Result<usize, DomainError> {
        let mut changed = 0;
        for p in self.segments() {
            let Ok(md) = std::fs::symlink_metadata(&p) else {
                continue; // gone meanwhile (a port closed)
            };
            if md.uid() != uid() || !md.file_type().is_file() {
                return Err(DomainError::Foreign {
                    path: p,
                    owner: md.uid(),
                    uid: uid(),
                });
            }
            let mode = md.permissions().mode() & 0o7777;
            if mode & 0o077 != 0 {
                match std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode & 0o700)) {
                    Ok(()) => changed += 1,
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(source) => return Err(DomainError::Io { path: p, source }),
                }
            }
        }
        Ok(changed)
    }

    /// Removes the domain: every segment of the prefix that is this user's, and the root
    /// directory with all in it. Call once no member uses it. Returns how many segments it
    /// removed.
    pub fn remove(&self) -> usize {
        let mut n = 0;
        for p in self.segments() {
            let ours = std::fs::symlink_metadata(&p).is_ok_and(|md| md.uid() == uid());
            if ours && std::fs::remove_file(&p).is_ok() {
                n += 1;
            }
        }
        // A root that is a link is not followed (remove_dir_all removes the link itself).
        let _ = std::fs::remove_dir_all(&self.root);
        n
    }
}

/// A domain of its own for a test or a benchmark ([`Domain::create`]), removed whole when
/// dropped: drop the contexts that use it first.
#[derive(Debug)]
pub struct ScratchDomain(Domain);

impl ScratchDomain {
    /// A fresh domain tagged `tag` (a group name's characters).
    pub fn new(tag: &str) -> Result<Self, DomainError> {
        Ok(Self(Domain::create(tag)?))
    }
}

impl std::ops::Deref for ScratchDomain {
    type Target = Domain;
    fn deref(&self) -> &Domain {
        &self.0
    }
}

impl Drop for ScratchDomain {
    fn drop(&mut self) {
        self.0.remove();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn with_state_dir<R>(tag: &str, f: impl FnOnce(&StdPath) -> R) -> R {
        // Tests of this module run one at a time through this lock: they set CB_STATE_DIR.
        static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _g = LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let d = std::env::temp_dir().join(format!("cb-domain-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::env::set_var("CB_STATE_DIR", &d);
        let r = f(&d);
        std::env::remove_var("CB_STATE_DIR");
        let _ = std::fs::remove_dir_all(&d);
        r
    }

    #[test]
    fn two_runs_of_one_group_get_distinct_private_domains_and_a_planted_segment_is_refused() {
        with_state_dir("fresh", |dir| {
            let a = Domain::create("g").unwrap();
            let b = Domain::create("g").unwrap();
            assert_ne!(a.prefix(), b.prefix());
            assert!(
                a.prefix().starts_with(&format!("cb{}_g_", uid())),
                "{}",
                a.prefix()
            );
            assert_eq!(a.prefix().len(), format!("cb{}_g_", uid()).len() + 17);
            assert!(a.root().starts_with(dir));
            let mode = std::fs::metadata(a.root()).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o700);

            // A segment of a's prefix made before its use, 0666 as iceoryx2 makes the
            // management segment: refused when the domain is checked, sealed to 0600 after.
            let seg = PathBuf::from(SHM_DIR).join(format!("{}node.x", a.prefix()));
            let mut f = std::fs::File::create(&seg).unwrap();
            f.write_all(b"x").unwrap();
            std::fs::set_permissions(&seg, std::fs::Permissions::from_mode(0o666)).unwrap();
            let e = a.refuse_existing().unwrap_err().to_string();
            assert!(
                e.contains(&seg.display().to_string()) && e.contains("uid"),
                "{e}"
            );
            assert_eq!(a.seal().unwrap(), 1);
            let mode = std::fs::metadata(&seg).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600);
            assert_eq!(a.seal().unwrap(), 0);

            assert_eq!(a.remove(), 1);
            assert!(!seg.exists() && !a.root().exists());
            b.remove();
        });
    }

    #[test]
    fn the_config_carries_the_prefix_and_the_root() {
        let d = Domain::new("cb0_g_00_", "/tmp/x/iox/00");
        let c = d.config().unwrap();
        assert_eq!(c.global.prefix.as_bytes(), b"cb0_g_00_");
        assert_eq!(c.global.root_path().as_bytes(), b"/tmp/x/iox/00/");
    }
}
