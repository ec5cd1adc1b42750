#!/usr/bin/env bash
# The project's test command (README "Set up"; `.ci/run` runs exactly this after fmt and clippy).
#
# 1. Every test of the workspace in the dev profile: debug assertions on, optimised enough
#    (opt-level 1, dependencies 2) that the 800 x 800 plans and the process-set tests run
#    in seconds.
# 2. The tests whose subject changes with the optimiser, again optimised (profile
#    release-test: release without link-time optimisation, see Cargo.toml): every
#    allocation-counting test (the hot loops must allocate nothing in the flight build too),
#    and the process set's allocation figures on optimised processes.
# 3. The fuzz targets' smoke run (tools/fuzz.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets
# `--workspace` and test-target filters: the dependencies' features are the workspace's, so
# the optimised build of the binaries below reuses this one's.
cargo test --profile release-test --workspace --test alloc --test block_pool --test harness --test no_alloc \
    --test copter_alloc --test rover_large
# The process set's allocation figures on optimised processes (the test binary is the dev one
# built above: only the processes' profile matters).
WTM_PROCESS_PROFILE=release-test cargo test --workspace --test process_alloc
# The fuzz targets' smoke run (tools/fuzz.sh: stable toolchain, installs cargo-fuzz once).
bash tools/fuzz.sh
