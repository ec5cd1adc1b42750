//! Monotonic time and state-change logging.

use std::fmt::Arguments;
use std::io::Write;

/// `CLOCK_MONOTONIC` in nanoseconds: comparable between the processes of one machine (the
/// supervisor's and the processes' log lines interleave in order), unaffected by wall-clock
/// steps.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64).saturating_mul(1_000_000_000).saturating_add(ts.tv_nsec as u64)
}

/// Writes one log line to stderr: `[<monotonic seconds>] <who>[<pid>]: <message>`, e.g.
/// `[  1234.567890] map-fusion[4711]: running`. Used for every state change.
pub fn log_line(who: &str, message: Arguments<'_>) {
    let ns = monotonic_ns();
    let mut err = std::io::stderr().lock();
    let _ = writeln!(
        err,
        "[{:>7}.{:06}] {}[{}]: {}",
        ns / 1_000_000_000,
        (ns % 1_000_000_000) / 1000,
        who,
        std::process::id(),
        message
    );
}

/// `wtm_log!(who, "format", args..)`: [`log_line`] with `format_args!`.
#[macro_export]
macro_rules! wtm_log {
    ($who:expr, $($arg:tt)*) => {
        $crate::clock::log_line($who, format_args!($($arg)*))
    };
}
