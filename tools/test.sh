#!/usr/bin/env bash
# The project's test command (README "Set up"; `.ci/run` runs exactly this after fmt and clippy).
#
# 1. Every test of the workspace in the dev profile: debug assertions on, optimised enough
#    (opt-level 1, dependencies 2) that the 800 x 800 plans and the process-set tests run
#    in seconds.
# 2. The tests whose subject changes with the optimiser, again in release: every
#    allocation-counting test (the hot loops must allocate nothing in the flight build too)
#    and the process set's allocation figures, on release-built processes.
# 3. The fuzz targets' smoke run (tools/fuzz.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets
release_tests=(
    "wtm-belief alloc"
    "wtm-mission alloc"
    "wtm-planner copter_alloc"
    "wtm-planner rover_large"
    "wtm-runtime alloc"
    "wtm-runtime block_pool"
    "wtm-runtime harness"
    "wtm-journal no_alloc"
    "wheretomap process_alloc"
)
args=()
for t in "${release_tests[@]}"; do
    read -r package target <<< "$t"
    args+=(-p "$package" --test "$target")
done
cargo test --release "${args[@]}"
# The fuzz targets' smoke run (tools/fuzz.sh: stable toolchain, installs cargo-fuzz once).
bash tools/fuzz.sh
