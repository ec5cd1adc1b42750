#!/usr/bin/env bash
# The project's test command (README "Set up"; `.ci/run` runs exactly this, with --clippy,
# after fmt).
#
#   tools/test.sh            every test, as below
#   tools/test.sh --clippy   the same, and clippy lints every target of the workspace with
#                            `-D warnings` as it compiles them (what .ci/run does)
#
# 1. Every test of the workspace in the dev profile: debug assertions on, optimised enough
#    (opt-level 1, dependencies 2) that the 800 x 800 plans and the process-set tests run
#    in seconds. `--tests` is every target with `test = true`: the targets that have no unit
#    tests say `test = false` in their Cargo.toml, and get no empty test binary (cargo's
#    `--all-targets` would build one for each). The binaries and examples are built next,
#    before the tests (the system tests start them).
# 2. The tests whose subject changes with the optimiser, again on an optimised build: every
#    allocation-counting test (the hot loops must allocate nothing in the flight build too),
#    and the process set's allocation figures on optimised processes. The workspace's crates
#    are compiled as the release profile compiles them (opt-level 3, no debug assertions, no
#    overflow checks, no debug info) by overriding the dev profile's settings; the
#    dependencies' settings are pinned in Cargo.toml, so this build links the dependencies
#    of step 1 instead of compiling them all again. It leaves out release's link-time
#    optimisation: LTO only inlines more, which can remove an allocation but never adds one,
#    so a hot loop that allocates nothing here allocates nothing in the flight build. The
#    next dev build puts the dev binaries back in place (cargo keeps both builds).
# 3. The fuzz targets' smoke run (tools/fuzz.sh: stable toolchain, installs cargo-fuzz once).
#    The targets (their own workspace and target directory) build at the lowest priority
#    while the tests of steps 1 and 2 run, which leave a core idle much of the time (tests
#    that wait on processes). Started during step 1's build instead, the fuzz build slowed
#    that build by about a third and finished no sooner.
#
# --clippy runs clippy the way `cargo clippy` does, as the compiler of the workspace's own
# crates (clippy-driver as RUSTC_WORKSPACE_WRAPPER), but inside step 1's builds instead of a
# `cargo check` of its own, with RUSTFLAGS=-Dwarnings: every target that
# `cargo clippy --workspace --all-targets -- -D warnings` checks (libraries, also as unit
# tests, binaries, integration tests and examples; there are no bench targets, and one
# added would have to be built in step 1 too) is compiled and linted there, and the
# dependencies are compiled once instead of checked and then compiled. clippy-driver turns
# MIR optimisations off in what it compiles, so step 2's optimised build, which stands for
# the flight build, is compiled by rustc alone; the fuzz build gets neither setting.
set -euo pipefail
cd "$(dirname "$0")/.."

# Stops process $1 and everything it started.
stop_tree() {
    local child
    for child in $(pgrep -P "$1" || true); do
        stop_tree "$child"
    done
    kill "$1" 2>/dev/null || true
}

lint=()
user_rustflags="${RUSTFLAGS-}"
case "${1:-}" in
    "") ;;
    --clippy)
        driver="$(command -v clippy-driver || true)"
        if [ -z "$driver" ]; then
            echo "tools/test.sh --clippy: no clippy-driver on PATH (rustup component add clippy)" >&2
            exit 2
        fi
        lint=(RUSTC_WORKSPACE_WRAPPER="$driver")
        # Every cargo run of this script has the same RUSTFLAGS, so they share what they
        # compile; the dependencies' lints are capped by cargo.
        export RUSTFLAGS="${user_rustflags:+$user_rustflags }-Dwarnings"
        ;;
    *)
        sed -n '5,7p' "$0" | sed 's/^# \{0,1\}//' >&2
        exit 2
        ;;
esac

env "${lint[@]}" cargo test --workspace --tests --no-run
env "${lint[@]}" cargo build --workspace --bins --examples

fuzz_log=target/fuzz-build.log
RUSTFLAGS="$user_rustflags" nice -n 19 bash tools/fuzz.sh --build >"$fuzz_log" 2>&1 &
fuzz_build=$!
trap '[ -z "$fuzz_build" ] || stop_tree "$fuzz_build"' EXIT

env "${lint[@]}" cargo test --workspace --tests

# Step 2's settings for the workspace's crates (the dependencies' are pinned in Cargo.toml).
optimised=(CARGO_PROFILE_DEV_OPT_LEVEL=3 CARGO_PROFILE_DEV_DEBUG_ASSERTIONS=false
    CARGO_PROFILE_DEV_OVERFLOW_CHECKS=false CARGO_PROFILE_DEV_DEBUG=false
    CARGO_PROFILE_DEV_INCREMENTAL=false CARGO_PROFILE_DEV_CODEGEN_UNITS=16)
env "${optimised[@]}" cargo test --workspace --test alloc --test block_pool --test harness \
    --test no_alloc --test copter_alloc --test rover_large
# process_alloc measures the processes, not itself: its dev test binary (step 1's, with
# step 1's settings) builds the flight processes with these settings before it starts them
# (`RUSTC_WORKSPACE_WRAPPER=` there removes the wrapper). `--workspace`, not `-p`: the
# dependencies' features stay those of the builds above, which this one reuses.
env "${lint[@]}" WTM_PROCESS_BUILD_ENV="${optimised[*]} RUSTC_WORKSPACE_WRAPPER=" \
    cargo test --workspace --test system process_alloc

status=0
wait "$fuzz_build" || status=$?
fuzz_build=""
cat "$fuzz_log"
if [ "$status" -ne 0 ]; then
    exit "$status"
fi
RUSTFLAGS="$user_rustflags" bash tools/fuzz.sh
