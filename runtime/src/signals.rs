//! SIGINT/SIGTERM, and the e-stop signal SIGUSR1, as flags a loop polls.
//!
//! A signal handler can only touch process-global state, so the flags are `static`s; they are
//! the one piece of global state in the runtime, written only by the handlers.
//!
//! [`ESTOP_SIGNAL`] is the e-stop's second path: `cb estop` sends it to the robot's source (the
//! hardware bridge or the sim) when the group's shared memory cannot be opened, and that member
//! latches its e-stop as it would for an `estop` request ([`take_estop_request`]).

use core::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static TERMINATE: AtomicBool = AtomicBool::new(false);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);
static ESTOP: AtomicBool = AtomicBool::new(false);

/// The signal that asks the robot's source to latch its e-stop (the second path).
pub const ESTOP_SIGNAL: libc::c_int = libc::SIGUSR1;

extern "C" fn on_estop(_sig: libc::c_int) {
    ESTOP.store(true, Ordering::SeqCst);
}

extern "C" fn on_signal(sig: libc::c_int) {
    LAST_SIGNAL.store(sig, Ordering::SeqCst);
    TERMINATE.store(true, Ordering::SeqCst);
}

/// Installs the SIGINT/SIGTERM handler and the [`ESTOP_SIGNAL`] handler (idempotent). After
/// it, [`terminate_requested`] turns true at the first SIGINT or SIGTERM instead of the
/// process dying, and [`ESTOP_SIGNAL`] is a request [`take_estop_request`] returns.
pub fn install() {
    // SAFETY: the handlers only store to atomics, which is async-signal-safe.
    unsafe {
        let mut sa: libc::sigaction = core::mem::zeroed();
        sa.sa_sigaction = on_signal as *const () as usize;
        sa.sa_flags = 0;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGINT, &sa, core::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, core::ptr::null_mut());
        let mut se: libc::sigaction = core::mem::zeroed();
        se.sa_sigaction = on_estop as *const () as usize;
        se.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut se.sa_mask);
        libc::sigaction(ESTOP_SIGNAL, &se, core::ptr::null_mut());
    }
}

/// Whether [`ESTOP_SIGNAL`] arrived since the last call (and clears it). Never blocks, never
/// allocates: a hard loop polls it every tick.
#[inline]
pub fn take_estop_request() -> bool {
    ESTOP.swap(false, Ordering::Relaxed)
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
