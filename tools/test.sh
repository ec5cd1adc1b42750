#!/usr/bin/env bash
# The project's test command (README "Set up"; `.ci/run` runs exactly this after fmt and clippy).
# Runs every test of the workspace in debug, then in release: the allocation-counting tests
# must hold in both, and the release run also exercises the benchmarks' quick mode.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets
cargo test --workspace --all-targets --release
# The fuzz targets' smoke run (tools/fuzz.sh: stable toolchain, installs cargo-fuzz once).
bash tools/fuzz.sh
