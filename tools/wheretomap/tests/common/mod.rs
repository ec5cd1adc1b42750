//! Helpers of the process-set tests: the binaries, unique domains, the small scenario.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Once;
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `config/small.toml`.
pub fn small() -> String {
    root().join("config/small.toml").display().to_string()
}

/// The wheretomap binary.
pub fn wheretomap() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_wheretomap"))
}

/// The `wtm-supervisor` binary (the bare set), beside the wheretomap binary.
pub fn wtm_supervisor() -> PathBuf {
    wheretomap().with_file_name("wtm-supervisor")
}

/// The profile the test binaries were built in: the name of the wheretomap binary's
/// directory (`debug` is the dev profile's).
pub fn test_profile() -> String {
    wheretomap()
        .parent()
        .and_then(|d| d.file_name())
        .and_then(|n| n.to_str())
        .map(str::to_owned)
        .expect("the wheretomap binary is in target/<profile>/")
}

static BUILD: Once = Once::new();

/// Makes sure the process binaries (and `wtm-supervisor`) beside the wheretomap binary are
/// built from the current sources: they belong to other packages, which `cargo test -p
/// wheretomap` does not build.
pub fn ensure_process_binaries() {
    BUILD.call_once(|| {
        binaries_in(&test_profile());
    });
}

/// The workspace's binaries (the flight processes and `wtm-supervisor` among them) built in
/// cargo profile `profile` (`debug` for the dev profile) from the current sources, and the
/// directory they are in. It builds every binary and example of the workspace: their
/// dependencies' features are then those of `cargo test --workspace` (examples, like tests,
/// turn on the dev-dependencies' features), so the build after that command (or after
/// `cargo test --workspace --release`) reuses what it built, and is a no-op in its profile.
pub fn binaries_in(profile: &str) -> PathBuf {
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(root()).args(["build", "--workspace", "--bins", "--examples"]);
    if profile != "debug" {
        cmd.args(["--profile", profile]);
    }
    let status = cmd.status().expect("cargo runs");
    assert!(status.success(), "building the binaries in profile {profile} failed");
    wheretomap()
        .parent()
        .and_then(Path::parent)
        .map(|target| target.join(profile))
        .expect("the wheretomap binary is in target/<profile>/")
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
