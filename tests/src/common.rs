//! The workspace's binaries, unique domains, a launcher guard and line readers.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Once;
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `config/small.toml`.
pub fn small() -> String {
    root().join("config/small.toml").display().to_string()
}

/// `target/<profile>/`: the directory of the workspace's binaries in the profile the running
/// test binary was built in (the test binary is `target/<profile>/deps/<name>-<hash>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    exe.parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .expect("a test binary is in target/<profile>/deps/")
}

/// The profile the test binaries were built in: the name of [`bin_dir`] (`debug` is the
/// dev profile's).
pub fn test_profile() -> String {
    bin_dir()
        .file_name()
        .and_then(|n| n.to_str())
        .map(str::to_owned)
        .expect("the binaries are in target/<profile>/")
}

/// The `wheretomap` binary, built from the current sources.
pub fn wheretomap() -> PathBuf {
    ensure_process_binaries();
    bin_dir().join("wheretomap")
}

/// The `wtm-supervisor` binary (the bare set), built from the current sources.
pub fn wtm_supervisor() -> PathBuf {
    ensure_process_binaries();
    bin_dir().join("wtm-supervisor")
}

/// The flight processes that `config/processes.toml` starts.
pub const FLIGHT_PROCESSES: [&str; 3] = ["map-fusion", "rover-nav", "copter-sched"];

/// Makes sure the workspace's binaries in [`bin_dir`] (the CLI, the flight processes and
/// `wtm-supervisor`) are built from the current sources, once per test binary: they belong
/// to other packages, which cargo does not build for this one's tests.
///
/// It builds every binary and example of the workspace in the test binary's profile. The
/// dependencies' features are then those of `cargo test --workspace` (examples, like tests,
/// turn on the dev-dependencies' features), so after that command the build reuses what it
/// built; a selection of packages would resolve other features and compile the
/// dependencies again. The build inherits the environment, `CARGO_PROFILE_*` overrides
/// included (`tools/test.sh` runs the allocation tests on optimised binaries that way).
pub fn ensure_process_binaries() {
    static BUILD: Once = Once::new();
    BUILD.call_once(|| build(&["--bins"]));
}

/// The variable naming extra environment (`NAME=VALUE`, separated by spaces; `NAME=` removes
/// NAME) for the build of [`ensure_flight_binaries`]: `tools/test.sh` sets it to the dev
/// profile's overrides of its optimised run, so that `process_alloc` (a dev test binary)
/// measures optimised processes.
pub const PROCESS_BUILD_ENV: &str = "WTM_PROCESS_BUILD_ENV";

/// Makes sure the [`FLIGHT_PROCESSES`] in [`bin_dir`] are built from the current sources,
/// once per test binary, and nothing else of the workspace's binaries: for a test that runs
/// the supervisor in-process (a no-op after [`ensure_process_binaries`], unless
/// [`PROCESS_BUILD_ENV`] asks for other settings).
pub fn ensure_flight_binaries() {
    static BUILD: Once = Once::new();
    BUILD.call_once(|| {
        let mut args = Vec::new();
        for name in FLIGHT_PROCESSES {
            args.extend(["--bin", name]);
        }
        let extra = std::env::var(PROCESS_BUILD_ENV).unwrap_or_default();
        let env: Vec<(&str, &str)> = extra
            .split_whitespace()
            .map(|pair| {
                pair.split_once('=')
                    .unwrap_or_else(|| panic!("{PROCESS_BUILD_ENV}: '{pair}' is not NAME=VALUE"))
            })
            .collect();
        build_with(&args, &env);
    });
}

/// `cargo build --workspace --examples` with `targets`, in the test binary's profile.
fn build(targets: &[&str]) {
    build_with(targets, &[]);
}

/// [`build`] with extra environment for cargo.
fn build_with(targets: &[&str], env: &[(&str, &str)]) {
    let profile = test_profile();
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(root()).args(["build", "--workspace", "--examples"]).args(targets);
    for &(name, value) in env {
        // `NAME=` takes NAME out of the build's environment (an empty value is not the same
        // as none to cargo's fingerprints).
        if value.is_empty() {
            cmd.env_remove(name);
        } else {
            cmd.env(name, value);
        }
    }
    match profile.as_str() {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    let status = cmd.status().expect("cargo runs");
    assert!(status.success(), "building the workspace's binaries ({targets:?}) in profile {profile} failed");
}

/// A domain name no other test uses.
pub fn domain(tag: &str) -> String {
    format!(
        "wtmt_{tag}_{}_{}",
        std::process::id(),
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos())
    )
}

/// Removes map-fusion's journal of a test domain (named domains keep theirs on purpose).
pub fn remove_journal(domain: &str) {
    let _ = std::fs::remove_dir_all(wtm_ipc::domain_state_dir(domain));
}

/// A spawned `wheretomap launch` of a test domain: SIGTERM and reap on drop, and the
/// domain's journal removed, so a failing test (an assertion unwinding past the normal
/// stop) leaves no process set running.
pub struct Launcher {
    child: Option<Child>,
    domain: String,
}

impl Launcher {
    /// Guards `child`, a launcher serving `domain`.
    pub fn new(child: Child, domain: &str) -> Self {
        Self { child: Some(child), domain: domain.to_string() }
    }

    /// The domain it serves.
    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// The launcher's pid (0 once stopped).
    pub fn id(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Whether it has exited (then whether with 0), without waiting.
    pub fn exited(&mut self) -> Option<bool> {
        let status = self.child.as_mut()?.try_wait().ok()??;
        self.child = None;
        Some(status.success())
    }

    /// SIGTERM, then waits up to 15 s (SIGKILL after); returns whether it exited 0.
    pub fn stop(&mut self) -> bool {
        let Some(mut child) = self.child.take() else { return false };
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        let until = Instant::now() + Duration::from_secs(15);
        loop {
            match child.try_wait() {
                Ok(Some(status)) => return status.success(),
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(20)),
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return false;
                }
            }
        }
    }
}

impl Drop for Launcher {
    fn drop(&mut self) {
        self.stop();
        remove_journal(&self.domain);
    }
}

/// Lines of a child's pipe, read on a thread.
pub fn lines_of(pipe: impl std::io::Read + Send + 'static) -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufRead::lines(std::io::BufReader::new(pipe)).map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Waits for a line containing `needle`; every line seen is kept in `log`.
pub fn wait_line(
    rx: &std::sync::mpsc::Receiver<String>,
    needle: &str,
    timeout: Duration,
    log: &mut Vec<String>,
    mut tick: impl FnMut(),
) -> bool {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(line) => {
                let hit = line.contains(needle);
                log.push(line);
                if hit {
                    return true;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => tick(),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return false,
        }
    }
    false
}
