//! The tiny test process used by the supervisor's tests: it runs the [`Harness`] and
//! heartbeats, and can be told to misbehave.
//!
//! ```text
//! wtm-test-process --domain D [--name NAME] [--heartbeat-ms MS]
//!                  [--crash-after N | --hang-after N | --exit-after N [--exit-code C]]
//!                  [--startup-delay-ms MS] [--replay-ms MS] [--once MARKER_FILE]
//! ```
//! * `--crash-after N`: `abort()` (SIGABRT) in cycle N (a heartbeat tick is a cycle);
//! * `--hang-after N`: in cycle N stop heartbeating and sleep forever (ignores SIGTERM, so
//!   only SIGKILL ends it);
//! * `--exit-after N`: return from the loop in cycle N and exit with `--exit-code` (0);
//! * `--startup-delay-ms MS`: sleep before `startup_complete()` (a slow start);
//! * `--replay-ms MS`: announce `REPLAYING` (as map-fusion does before its journal replay),
//!   then sleep MS without heartbeating before start-up completes;
//! * `--once MARKER`: apply the fault only if `MARKER` does not exist, and create it right
//!   before faulting, so the restarted process behaves.
//!
//! The binary is `tools/wheretomap/src/supervisor/test_process_main.rs` (`wtm-test-process`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use wtm_ipc::ProcessState;

use crate::args::{ArgsError, CommonArgs};
use crate::harness::{Flow, Harness, RunExit};

/// What the test process does after N cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Run normally.
    None,
    /// `abort()` in cycle N.
    Crash(u64),
    /// Stop heartbeating and sleep forever in cycle N.
    Hang(u64),
    /// Leave the loop in cycle N and exit with the code.
    Exit(u64, u8),
}

/// Parsed test-process options.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TestProcessArgs {
    /// The common arguments.
    pub common: CommonArgs,
    /// Node / process name.
    pub name: String,
    /// The fault to inject.
    pub fault: Fault,
    /// Sleep before start-up completes.
    pub startup_delay: Duration,
    /// Silence in the `REPLAYING` state before start-up completes.
    pub replay: Duration,
    /// Marker file of `--once`.
    pub once: Option<PathBuf>,
}

impl TestProcessArgs {
    /// Parses the arguments (without the program name).
    pub fn parse<I: IntoIterator<Item = String>>(args: I) -> Result<Self, ArgsError> {
        let common = CommonArgs::parse(args)?;
        let mut name = "wtm-test-process".to_string();
        let mut fault = Fault::None;
        let mut exit_code = 0u8;
        let mut startup_delay = Duration::ZERO;
        let mut replay = Duration::ZERO;
        let mut once = None;
        let mut it = common.rest.clone().into_iter();
        while let Some(flag) = it.next() {
            let mut value = || it.next().ok_or_else(|| ArgsError::MissingValue(flag.clone()));
            let num = |v: String| {
                v.parse::<u64>().map_err(|e| ArgsError::InvalidValue {
                    flag: flag.clone(),
                    value: v.clone(),
                    reason: e.to_string(),
                })
            };
            match flag.as_str() {
                "--name" => name = value()?,
                "--crash-after" => fault = Fault::Crash(num(value()?)?),
                "--hang-after" => fault = Fault::Hang(num(value()?)?),
                "--exit-after" => fault = Fault::Exit(num(value()?)?, 0),
                "--exit-code" => exit_code = u8::try_from(num(value()?)?).unwrap_or(u8::MAX),
                "--startup-delay-ms" => startup_delay = Duration::from_millis(num(value()?)?),
                "--replay-ms" => replay = Duration::from_millis(num(value()?)?),
                "--once" => once = Some(PathBuf::from(value()?)),
                other => {
                    return Err(ArgsError::InvalidValue {
                        flag: other.to_string(),
                        value: String::new(),
                        reason: "unknown flag".into(),
                    });
                }
            }
        }
        if let Fault::Exit(n, _) = fault {
            fault = Fault::Exit(n, exit_code);
        }
        Ok(Self { common, name, fault, startup_delay, replay, once })
    }
}

/// `main` of the test process: parses `std::env::args()`, runs, returns the exit code.
pub fn main() -> ExitCode {
    let args = match TestProcessArgs::parse(std::env::args().skip(1)) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("wtm-test-process: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{}: {e}", args.name);
            ExitCode::from(1)
        }
    }
}

/// Runs the test process until a signal or its fault.
pub fn run(args: &TestProcessArgs) -> Result<ExitCode, crate::harness::RuntimeError> {
    let mut harness = Harness::new(&args.common, &args.name, 100)?;
    std::thread::sleep(args.startup_delay);
    if !args.replay.is_zero() {
        harness.announce_state(ProcessState::Replaying)?;
        std::thread::sleep(args.replay);
    }
    let armed = match &args.once {
        Some(marker) => !marker.exists(),
        None => true,
    };
    let fault = if armed { args.fault } else { Fault::None };
    let mark = || {
        if let Some(m) = &args.once {
            let _ = std::fs::write(m, b"faulted\n");
        }
    };
    let name = args.name.clone();
    let mut exit_code = 0u8;
    harness.startup_complete();
    let exit = harness.run(&[], |cycle, _wake| {
        let n = cycle.cycle_count() + 1;
        match fault {
            Fault::Crash(at) if n >= at => {
                mark();
                crate::wtm_log!(&name, "crashing (abort) in cycle {n}");
                std::process::abort();
            }
            Fault::Hang(at) if n >= at => {
                mark();
                crate::wtm_log!(&name, "hanging in cycle {n}");
                // SAFETY: ignoring SIGTERM/SIGINT so only SIGKILL ends the hang.
                unsafe {
                    libc::signal(libc::SIGTERM, libc::SIG_IGN);
                    libc::signal(libc::SIGINT, libc::SIG_IGN);
                }
                loop {
                    std::thread::sleep(Duration::from_secs(3600));
                }
            }
            Fault::Exit(at, code) if n >= at => {
                mark();
                exit_code = code;
                Flow::Stop
            }
            _ => {
                cycle.set_state(ProcessState::Idle);
                Flow::Continue
            }
        }
    })?;
    if exit == RunExit::Terminated {
        crate::wtm_log!(&args.name, "termination requested");
    }
    drop(harness);
    Ok(ExitCode::from(exit_code))
}
