#!/usr/bin/env bash
# Smoke run of every cargo-fuzz target (fuzz/): each builds with libFuzzer and runs a fixed
# number of inputs from a fixed seed, starting from the checked-in seeds (fuzz/seeds/<target>,
# read-only; new inputs go to a scratch corpus). A crash fails the run and leaves the input
# in fuzz/artifacts/<target>/. `tools/test.sh` calls this last. Needs a nightly toolchain
# with cargo-fuzz; without one it says so and succeeds (the proptest suites still run).
#
# Longer runs: `cd fuzz && cargo +nightly fuzz run <target> -- -max_total_time=600`.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "fuzz smoke: skipped (no nightly toolchain with cargo-fuzz)"
    exit 0
fi
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
for target in $(cargo +nightly fuzz list); do
    case "$target" in
        journal_open) runs=3000 ;;   # file I/O and fsync per input
        raster_*) runs=20000 ;;      # a temp file per input
        scenario_toml) runs=30000 ;; # seeds are whole scenario files
        *) runs=100000 ;;
    esac
    mkdir -p "$scratch/$target"
    echo "fuzz smoke: $target, $runs runs"
    cargo +nightly fuzz run "$target" "$scratch/$target" "seeds/$target" -- \
        -runs="$runs" -seed=1 2>&1 | grep -E "^Done|panicked|ERROR|SUMMARY|^ +at fuzz_targets"
    # grep keeps the result and any crash report, not libFuzzer's progress lines; with
    # pipefail a crash (cargo's non-zero status) still fails the script.
done
