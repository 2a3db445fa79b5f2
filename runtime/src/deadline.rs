//! A deadline on opening a group's shared memory, for the operator's tools and the members.
//!
//! iceoryx2 opens a segment that exists but is empty by waiting for it without end, and a
//! call into it cannot be interrupted. A tool that must not hang (`cb estop`, `cb status`,
//! `cb topic`, `cb view`, `cb log`) arms an [`OpenDeadline`] before it joins the group and
//! disarms it once its ports are open; if the deadline passes first, a watchdog thread runs
//! the tool's fallback (the e-stop's second path), prints why, and ends the process with
//! [`EXIT_CODE`], whatever the thread inside iceoryx2 is doing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How long an operator's tool waits for the group's shared memory to open, by default (1 s;
/// chosen here: a healthy open takes a few ms on this machine, docs/SECURITY.md).
pub const DEFAULT_OPEN_DEADLINE: Duration = Duration::from_secs(1);

/// The exit code of a process whose open deadline passed.
pub const EXIT_CODE: i32 = 3;

/// A deadline on an open: disarm it in time, or the process ends (see the module docs).
#[derive(Debug)]
pub struct OpenDeadline {
    done: Arc<AtomicBool>,
}

impl OpenDeadline {
    /// Arms a deadline of `limit` on opening `what` (a phrase: "group `g`'s shared memory").
    /// If it is not [disarmed](Self::disarm) in time, `fallback` runs on the watchdog thread
    /// and returns what it did instead (a line, or an empty string), the message is written to
    /// stderr and (if `CB_ERROR_FILE` is set) to the member's error file, and the process
    /// exits with [`EXIT_CODE`].
    pub fn arm(
        limit: Duration,
        what: impl Into<String>,
        fallback: impl FnOnce() -> String + Send + 'static,
    ) -> Self {
        let done = Arc::new(AtomicBool::new(false));
        let flag = done.clone();
        let what = what.into();
        let spawned = std::thread::Builder::new()
            .name("open-deadline".into())
            .spawn(move || {
                let step = Duration::from_millis(2);
                let mut waited = Duration::ZERO;
                while waited < limit {
                    if flag.load(Ordering::Acquire) {
                        return;
                    }
                    std::thread::sleep(step);
                    waited += step;
                }
                if flag.load(Ordering::Acquire) {
                    return;
                }
                let instead = fallback();
                let mut msg = format!(
                    "{what} did not open within {} ms: its shared memory is damaged or held \
                     (another user's file, a truncated segment)",
                    limit.as_millis()
                );
                if !instead.is_empty() {
                    msg.push_str("; ");
                    msg.push_str(&instead);
                }
                crate::member::record_error(&msg);
                eprintln!("error: {msg}");
                std::process::exit(EXIT_CODE);
            });
        if spawned.is_err() {
            // No thread, no deadline: the open goes on unguarded rather than not at all.
            done.store(true, Ordering::Release);
        }
        Self { done }
    }

    /// The open finished in time: the deadline no longer applies.
    pub fn disarm(self) {
        self.done.store(true, Ordering::Release);
    }
}

impl Drop for OpenDeadline {
    fn drop(&mut self) {
        // An error return before `disarm` is no hang either.
        self.done.store(true, Ordering::Release);
    }
}
