//! SIGINT/SIGTERM as a flag a loop polls.
//!
//! A signal handler can only touch process-global state, so the flag is a `static`; it is the
//! one piece of global state in the runtime, written only by the handler.

use core::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static TERMINATE: AtomicBool = AtomicBool::new(false);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    LAST_SIGNAL.store(sig, Ordering::SeqCst);
    TERMINATE.store(true, Ordering::SeqCst);
}

/// Installs the SIGINT/SIGTERM handler (idempotent). After it, [`terminate_requested`] turns
/// true at the first such signal instead of the process dying.
pub fn install() {
    // SAFETY: the handler only stores to atomics, which is async-signal-safe.
    unsafe {
        let mut sa: libc::sigaction = core::mem::zeroed();
        sa.sa_sigaction = on_signal as *const () as usize;
        sa.sa_flags = 0;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGINT, &sa, core::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, core::ptr::null_mut());
    }
}

/// True once SIGINT or SIGTERM arrived (after [`install`]).
#[inline]
pub fn terminate_requested() -> bool {
    TERMINATE.load(Ordering::Relaxed)
}

/// The last termination signal received (0 if none).
pub fn last_signal() -> i32 {
    LAST_SIGNAL.load(Ordering::Relaxed)
}

/// Sets the flag as a signal would (for a member's own clean shutdown paths and tests).
pub fn request_terminate() {
    TERMINATE.store(true, Ordering::SeqCst);
}
