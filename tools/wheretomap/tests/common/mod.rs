//! Helpers of the process-set tests: the binaries, unique domains, the small scenario.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Once;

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

static BUILD: Once = Once::new();

/// Makes sure the three process binaries beside the wheretomap binary are built from the
/// current sources (they belong to other packages, which `cargo test -p wheretomap` does not
/// build; an up-to-date build is a no-op).
pub fn ensure_process_binaries() {
    BUILD.call_once(|| {
        let mut cmd = Command::new(env!("CARGO"));
        cmd.current_dir(root()).args(["build", "-p", "map-fusion", "-p", "rover-nav", "-p", "copter-sched"]);
        if !cfg!(debug_assertions) {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("cargo runs");
        assert!(status.success(), "building the process binaries failed");
    });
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
    let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("wheretomap-{domain}")));
}
