//! `wtm-test-process`: a process of the set that only runs the harness and heartbeats, with
//! flags to crash, hang or exit (see `wtm_runtime::test_process`). Used by the supervisor
//! tests (`env!("CARGO_BIN_EXE_wtm-test-process")`).

wtm_runtime::install_counting_allocator!();

fn main() -> std::process::ExitCode {
    wtm_runtime::test_process::main()
}
