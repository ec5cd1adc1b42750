//! The benchmarks in quick mode: each runs and its report is well-formed. No time or
//! instruction count is asserted against a target. One test binary for all.

mod copter;
mod flight;
mod ipc;
mod rover;

mod common {
    use std::path::{Path, PathBuf};
    use std::process::Command;
    use std::sync::Once;

    /// The workspace root.
    pub fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    /// The `wtm-bench` binary.
    pub fn bench_exe() -> PathBuf {
        PathBuf::from(env!("CARGO_BIN_EXE_wtm-bench"))
    }

    static BUILD: Once = Once::new();

    /// Makes sure the process binaries beside `wtm-bench` are built from the current sources
    /// (they belong to other packages; an up-to-date build is a no-op). It builds the
    /// workspace's binaries and examples, whose dependencies' features are those of `cargo
    /// test --workspace` (examples turn on the dev-dependencies' features as tests do): a
    /// narrower selection would resolve other features and compile the dependencies again.
    pub fn ensure_process_binaries() {
        BUILD.call_once(|| {
            let mut cmd = Command::new(env!("CARGO"));
            cmd.current_dir(root()).args(["build", "--workspace", "--bins", "--examples"]);
            if !cfg!(debug_assertions) {
                cmd.arg("--release");
            }
            let status = cmd.status().expect("cargo runs");
            assert!(status.success(), "building the process binaries failed");
        });
    }
}
