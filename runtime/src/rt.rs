//! Real-time setup of the calling process: SCHED_FIFO, `mlockall`, CPU pinning.
//!
//! Each step is tried separately; what the machine does not permit (no CAP_SYS_NICE, an
//! rtprio or memlock limit of 0 in a container) is reported as a warning, never an error: a
//! loop still runs, only with looser timing. See `docs/LATENCY.md`.

/// What [`configure`] asked for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority 1–99; `None` keeps SCHED_OTHER.
    pub priority: Option<u8>,
    /// CPU to pin the process to; `None` leaves affinity alone.
    pub cpu: Option<usize>,
    /// Lock current and future memory (`mlockall`) so no page fault stalls the loop.
    pub lock_memory: bool,
}

/// What [`configure`] achieved.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtStatus {
    /// SCHED_FIFO is in force.
    pub fifo: bool,
    /// Memory is locked.
    pub memory_locked: bool,
    /// The process is pinned to the requested CPU.
    pub pinned: bool,
    /// One line per request that failed, with the OS's reason.
    pub warnings: Vec<String>,
}

impl RtStatus {
    /// The warnings joined into the one line a member logs at start.
    pub fn warning_line(&self) -> Option<String> {
        if self.warnings.is_empty() {
            None
        } else {
            Some(format!(
                "real-time setup incomplete: {}",
                self.warnings.join("; ")
            ))
        }
    }
}

fn last_os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Applies `req` to the calling process (all its threads created afterwards inherit it).
pub fn configure(req: RtRequest) -> RtStatus {
    let mut st = RtStatus::default();
    if req.lock_memory {
        // SAFETY: plain syscall with constant flags.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            st.memory_locked = true;
        } else {
            st.warnings.push(format!("mlockall: {}", last_os_error()));
        }
    }
    if let Some(cpu) = req.cpu {
        // SAFETY: cpu_set_t is plain data; CPU_SET writes inside it.
        unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            if libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                st.pinned = true;
            } else {
                st.warnings
                    .push(format!("pin to cpu {cpu}: {}", last_os_error()));
            }
        }
    }
    if let Some(p) = req.priority {
        let param = libc::sched_param {
            sched_priority: i32::from(p.clamp(1, 99)),
        };
        // SAFETY: valid param pointer.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            st.fifo = true;
        } else {
            st.warnings
                .push(format!("SCHED_FIFO priority {p}: {}", last_os_error()));
        }
    }
    st
}

/// Whether the calling thread runs under SCHED_FIFO.
pub fn is_fifo() -> bool {
    // SAFETY: plain syscall.
    unsafe { libc::sched_getscheduler(0) == libc::SCHED_FIFO }
}
