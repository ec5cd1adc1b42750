//! SIGINT/SIGTERM handling with a process-wide flag (async-signal-safe: the handler only
//! stores to an atomic).
//!
//! The harness and the supervisor install these handlers and create their iceoryx2 nodes and
//! WaitSets with `SignalHandlingMode::Disabled`, so there is exactly one owner of the signal
//! dispositions. A blocking `epoll`/`poll` inside a WaitSet returns with `EINTR` when a signal
//! arrives (these calls are never restarted), after which the loop checks
//! [`termination_requested`].

use core::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static TERMINATION: AtomicBool = AtomicBool::new(false);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_termination_signal(signal: libc::c_int) {
    LAST_SIGNAL.store(signal, Ordering::Relaxed);
    TERMINATION.store(true, Ordering::SeqCst);
}

/// Errors installing the handlers.
#[derive(Debug, thiserror::Error)]
pub enum SignalError {
    /// `sigaction` failed.
    #[error("sigaction({signal}) failed: {source}")]
    Sigaction {
        /// Signal number.
        signal: i32,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Installs handlers for SIGINT and SIGTERM that set the termination flag (instead of
/// killing the process). Idempotent. Without `SA_RESTART`, so blocking waits return.
pub fn install_termination_handler() -> Result<(), SignalError> {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction is a valid starting value; the handler is an
        // async-signal-safe `extern "C" fn(c_int)`.
        let rc = unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = on_termination_signal as extern "C" fn(libc::c_int) as usize;
            action.sa_flags = 0;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(SignalError::Sigaction { signal, source: std::io::Error::last_os_error() });
        }
    }
    Ok(())
}

/// True once SIGINT or SIGTERM arrived (or [`request_termination`] was called). Not
/// consumed by reading.
pub fn termination_requested() -> bool {
    TERMINATION.load(Ordering::SeqCst)
}

/// The last termination signal received (0 if none, or requested programmatically).
pub fn last_signal() -> i32 {
    LAST_SIGNAL.load(Ordering::Relaxed)
}

/// Sets the termination flag as if a signal had arrived (for tests and in-process drivers).
pub fn request_termination() {
    TERMINATION.store(true, Ordering::SeqCst);
}

/// Clears the flag (for in-process drivers that handled a request and carry on, and tests).
pub fn clear_termination_request() {
    TERMINATION.store(false, Ordering::SeqCst);
    LAST_SIGNAL.store(0, Ordering::Relaxed);
}
