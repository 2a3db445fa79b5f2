//! A supervised member: its process, its restarts, its health, and how it is started.

use super::watchdog::Health;
use super::{Supervisor, SupervisorError};
use crate::process;
use cb_shm_types::LoopStats;
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};

/// One member of the launch file, as the supervisor tracks it.
pub(super) struct Member {
    /// Its index in the launch file's members.
    pub idx: usize,
    pub binary: PathBuf,
    pub child: Option<Child>,
    pub pid: i32,
    /// The start time of `pid` (`/proc/<pid>/stat`), recorded beside it in the state file so
    /// that `cb stop` signals only this process and never a later holder of the pid.
    pub pid_start: Option<u64>,
    pub restarts: u32,
    pub exit: Option<ExitStatus>,
    pub last_stats: Option<LoopStats>,
    /// Its heartbeats, as the watchdog judges them.
    pub health: Health,
    /// When a restart is due, after its back-off, `CLOCK_MONOTONIC` ns.
    pub restart_at: Option<u64>,
}

impl Member {
    /// Member `idx` of the launch file, not started, running `binary`.
    pub fn new(idx: usize, binary: PathBuf) -> Self {
        Self {
            idx,
            binary,
            child: None,
            pid: 0,
            pid_start: None,
            restarts: 0,
            exit: None,
            last_stats: None,
            health: Health::default(),
            restart_at: None,
        }
    }
}

pub use crate::process::pid_alive;

/// Describes an exit status: "exit code 0" or "signal 9 (SIGKILL)".
pub fn describe_exit(st: &ExitStatus) -> String {
    if let Some(c) = st.code() {
        format!("exit code {c}")
    } else if let Some(s) = st.signal() {
        let name = match s {
            libc::SIGKILL => "SIGKILL",
            libc::SIGTERM => "SIGTERM",
            libc::SIGINT => "SIGINT",
            libc::SIGSEGV => "SIGSEGV",
            libc::SIGABRT => "SIGABRT",
            _ => "",
        };
        format!("signal {s} ({name})")
    } else {
        "unknown".into()
    }
}

impl Supervisor {
    /// Starts member `i` with the group's environment ([`crate::member`]), the application's
    /// ([`super::RunOptions::env`]) and its own (`env` in the launch file), in that order.
    pub(super) fn spawn(&mut self, i: usize) -> Result<(), SupervisorError> {
        let spec = self.launch.members[self.members[i].idx].clone();
        let mut cmd = Command::new(&self.members[i].binary);
        cmd.args(crate::run_key::substitute(
            &spec.args,
            self.run_key.as_deref(),
        ))
        .env("CB_GROUP", &self.group)
        .env("CB_MEMBER", &spec.name.0)
        .env("CB_MODE", self.mode.to_string())
        .env("CB_VERBOSE", if self.opts.verbose { "1" } else { "0" })
        .envs(self.domain.iter().flat_map(|d| {
            [
                (crate::domain::PREFIX_ENV, d.prefix().to_string()),
                (crate::domain::ROOT_ENV, d.root().display().to_string()),
            ]
        }))
        .env(
            "CB_LAUNCH",
            std::path::absolute(&self.launch.path).unwrap_or_else(|_| self.launch.path.clone()),
        )
        .env("CB_BASE_DIR", self.launch.base_dir())
        .env("CB_RESTART", self.members[i].restarts.to_string())
        .env(
            crate::contract::CONTRACT_ENV,
            crate::contract::fingerprint_hex(),
        )
        .stdin(Stdio::null());
        if let Some(d) = self.duration_s {
            cmd.env("CB_DURATION_S", d.to_string());
        }
        if let Some(p) = spec.rt_priority {
            cmd.env("CB_RT_PRIORITY", p.0.to_string());
        }
        if let Some(c) = spec.cpu {
            cmd.env("CB_CPU", c.to_string());
        }
        if let Some(ms) = spec.pacing_stall_ms {
            cmd.env("CB_PACING_STALL_MS", ms.to_string());
        }
        cmd.envs(spec.wait.unwrap_or_default().env());
        if let Some(o) = &self.opts.out {
            // Absolute: a member resolves its own paths against the launch file's folder.
            cmd.env(
                "CB_OUT",
                std::path::absolute(o).unwrap_or_else(|_| o.clone()),
            );
        }
        if let Some(seed) = self.opts.seed {
            cmd.env("CB_SEED", seed.to_string());
        }
        let error_file = self.error_file(i);
        let _ = std::fs::remove_file(&error_file);
        cmd.env(crate::member::ERROR_FILE_ENV, &error_file);
        cmd.envs(self.opts.env.iter().map(|(k, v)| (k, v)));
        cmd.envs(&spec.env);
        let child = cmd.spawn().map_err(|source| SupervisorError::Spawn {
            member: spec.name.0.clone(),
            binary: self.members[i].binary.clone(),
            source,
        })?;
        let m = &mut self.members[i];
        m.pid = child.id() as i32;
        m.pid_start = process::start_time(m.pid);
        m.child = Some(child);
        m.exit = None;
        m.health.started();
        m.restart_at = None;
        let pid = m.pid;
        self.event(&spec.name.0, "started", format!("pid {pid}"));
        Ok(())
    }

    /// Where member `i` writes the error it exits with ([`crate::member::reporting_errors`]).
    pub(super) fn error_file(&self, i: usize) -> PathBuf {
        super::state::state_dir().join(format!(".{}.{}.error", self.group, self.name(i)))
    }

    /// How member `i` exited: its status, and the error it wrote, if it wrote one (the file is
    /// removed once read).
    pub(super) fn exit_detail(&self, i: usize, st: &ExitStatus) -> String {
        let p = self.error_file(i);
        let Some(name) = p.file_name().and_then(|n| n.to_str()) else {
            return describe_exit(st);
        };
        match crate::state_dir::read_file(&super::state::state_dir(), name) {
            Ok(e) if !e.trim().is_empty() => {
                let _ = std::fs::remove_file(&p);
                format!("{}: {}", describe_exit(st), e.trim())
            }
            _ => describe_exit(st),
        }
    }

    /// Member `i`'s name in the launch file.
    pub(super) fn name(&self, i: usize) -> String {
        self.launch.members[self.members[i].idx].name.0.clone()
    }
}
