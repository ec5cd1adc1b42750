#!/usr/bin/env bash
# Runs the cargo-fuzz targets (fuzz/fuzz_targets/) on the stable toolchain.
#
#   tools/fuzz.sh [TARGET...]              smoke (tools/test.sh runs it): each target (default:
#                                          all) for a few seconds from the checked-in seeds
#   tools/fuzz.sh --minutes N [TARGET...]  long run: N minutes per target, on a corpus kept
#                                          between runs
#   tools/fuzz.sh --build                  installs cargo-fuzz and builds the targets, runs none
#                                          (tools/test.sh builds them while other tests run)
#   --jobs N                               targets run side by side, N at a time (default: one
#                                          per core)
#
# Smoke and long run print one line per target with the inputs executed, and fail if any
# target crashed:
# the crashing input is in fuzz/artifacts/<target>/, and the report printed ends with
# cargo-fuzz's command to reproduce it. Once fixed, the input goes into fuzz/seeds/<target>/,
# from which every run starts (and which no run writes).
#
# cargo-fuzz comes from crates.io, pinned: one already on PATH at that version is used, else
# it is installed once into target/fuzz-tools/ (`cargo install --locked`, a debug build
# without debug info), where later runs find it.
#
# Sanitizer: AddressSanitizer where the toolchain ships its runtime (rust-std of Linux x86_64
# and aarch64). `-Zsanitizer=address` is an unstable flag, which stable rustc accepts with
# RUSTC_BOOTSTRAP=1, as OSS-Fuzz does; the targets build into fuzz/target/asan/. Elsewhere
# they run with `--sanitizer none` (fuzz/target/), and the output says so. Every mode uses
# the same build (cargo-fuzz's release: opt-level 3, one codegen unit per crate), so a long
# run after the smoke builds nothing.
#
# Smoke: SMOKE_SECONDS per target, from libFuzzer seed 1, with the seeds as the corpus; new
# inputs go to a scratch corpus that is deleted afterwards, so every smoke starts from the
# seeds alone. Long run: the corpus is fuzz/corpus/<target>/, so a later run goes on from
# there, and fuzz/corpus/<target>.runs logs each run (date, executions, seconds, sanitizer,
# outcome, commit); the line printed ends with the log's total.
#
# The journal target writes files under TMPDIR, which points at a scratch directory of the
# target's own on /dev/shm (tmpfs) when there is one.
set -euo pipefail

CARGO_FUZZ_VERSION=0.13.2
# Seconds per target in the smoke.
SMOKE_SECONDS=5

# Seconds since $1 (an $EPOCHREALTIME), one decimal.
since() {
    awk -v a="$1" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }'
}

usage() {
    sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
}

# All of the work is in main, which bash reads whole before it runs: a long run is not
# disturbed when this file changes under it.
main() {
    minutes=""
    build_only=""
    jobs=""
    targets=()
    while [ $# -gt 0 ]; do
        case "$1" in
            --minutes)
                [ $# -ge 2 ] || usage
                minutes="$2"
                shift 2
                ;;
            --minutes=*)
                minutes="${1#--minutes=}"
                shift
                ;;
            --jobs)
                [ $# -ge 2 ] || usage
                jobs="$2"
                shift 2
                ;;
            --jobs=*)
                jobs="${1#--jobs=}"
                shift
                ;;
            --build)
                build_only=yes
                shift
                ;;
            -h | --help) usage ;;
            -*) usage ;;
            *)
                targets+=("$1")
                shift
                ;;
        esac
    done
    if [ -n "$minutes" ] && ! [[ "$minutes" =~ ^[1-9][0-9]*$ ]]; then
        echo "fuzz: --minutes takes a whole number of minutes, got '$minutes'" >&2
        exit 2
    fi
    if [ -n "$jobs" ] && ! [[ "$jobs" =~ ^[1-9][0-9]*$ ]]; then
        echo "fuzz: --jobs takes a whole number of targets, got '$jobs'" >&2
        exit 2
    fi

    root="$(cd "$(dirname "$0")/.." && pwd)"
    fuzz_dir="$root/fuzz"
    cd "$fuzz_dir"

    # cargo-fuzz: the pinned version from PATH, or installed once under target/.
    tools="$root/target/fuzz-tools"
    cargo_fuzz=""
    for candidate in "$(command -v cargo-fuzz || true)" "$tools/bin/cargo-fuzz"; do
        if [ -n "$candidate" ] && [ -x "$candidate" ] &&
            [ "$("$candidate" --version 2>/dev/null)" = "cargo-fuzz $CARGO_FUZZ_VERSION" ]; then
            cargo_fuzz="$candidate"
            break
        fi
    done
    if [ -z "$cargo_fuzz" ]; then
        echo "fuzz: installing cargo-fuzz $CARGO_FUZZ_VERSION from crates.io into target/fuzz-tools"
        start=$EPOCHREALTIME
        # --debug without debug info: a third of the release build's CPU time, and cargo-fuzz
        # only starts cargo and the fuzzer.
        CARGO_PROFILE_DEV_DEBUG=0 cargo install --quiet --locked --debug cargo-fuzz \
            --version "=$CARGO_FUZZ_VERSION" --root "$tools"
        cargo_fuzz="$tools/bin/cargo-fuzz"
        printf 'fuzz: installed cargo-fuzz in %.0f s\n' "$(since "$start")"
    fi

    sanitizer=none
    libdir="$(rustc --print target-libdir)"
    case "$(uname -s)-$(uname -m)" in
        Linux-x86_64 | Linux-aarch64)
            if compgen -G "$libdir/librustc-*_rt.asan.a" >/dev/null; then
                sanitizer=address
            fi
            ;;
    esac
    if [ "$sanitizer" = address ]; then
        export RUSTC_BOOTSTRAP=1
        build_args=(--sanitizer address --target-dir "$fuzz_dir/target/asan")
    else
        echo "fuzz: no AddressSanitizer runtime in this toolchain, running without a sanitizer"
        build_args=(--sanitizer none)
    fi
    if [ -n "$build_only" ]; then
        mode=build
    elif [ -n "$minutes" ]; then
        mode=long
    else
        mode=smoke
    fi

    all_targets=()
    while IFS= read -r t; do all_targets+=("$t"); done < <("$cargo_fuzz" fuzz list)
    if [ ${#targets[@]} -eq 0 ]; then
        targets=("${all_targets[@]}")
    fi
    for t in "${targets[@]}"; do
        if ! printf '%s\n' "${all_targets[@]}" | grep -qx "$t"; then
            echo "fuzz: no target '$t' (targets: ${all_targets[*]})" >&2
            exit 2
        fi
    done

    if [ -d /dev/shm ] && [ -w /dev/shm ]; then
        scratch="$(mktemp -d /dev/shm/wtm-fuzz.XXXXXX)"
    else
        scratch="$(mktemp -d)"
    fi
    # The targets running side by side stop with this script.
    trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$scratch"' EXIT
    trap 'exit 130' INT TERM

    start=$EPOCHREALTIME
    "$cargo_fuzz" fuzz build "${build_args[@]}" >"$scratch/build.log" 2>&1 || {
        cat "$scratch/build.log"
        echo "fuzz $mode: the fuzz targets do not build"
        exit 1
    }
    printf 'fuzz %s: built %d targets (sanitizer %s) in %.0f s\n' "$mode" ${#all_targets[@]} "$sanitizer" \
        "$(since "$start")"
    if [ "$mode" = build ]; then
        return 0
    fi

    revision="$(git -C "$root" describe --always --dirty=+ 2>/dev/null || echo unknown)"
    # The targets run side by side, one per core (libFuzzer runs one thread).
    if [ -z "$jobs" ]; then
        jobs="$(nproc 2>/dev/null || echo 1)"
    fi
    running=0
    for target in "${targets[@]}"; do
        if [ "$running" -ge "$jobs" ]; then
            wait -n || true
            running=$((running - 1))
        fi
        run_target "$target" &
        running=$((running + 1))
    done
    wait || true

    # Each target's line, in the order given, after its crash report if it crashed.
    failed=()
    for target in "${targets[@]}"; do
        if [ -s "$scratch/$target.report" ]; then
            cat "$scratch/$target.report"
        fi
        if [ -s "$scratch/$target.line" ]; then
            echo "fuzz $mode: $(cat "$scratch/$target.line")"
        else
            echo "fuzz $mode: $target: did not finish"
        fi
        if ! [ -e "$scratch/$target.ok" ]; then
            failed+=("$target")
        fi
    done

    if [ ${#failed[@]} -gt 0 ]; then
        echo "fuzz $mode: crashed: ${failed[*]}"
        exit 1
    fi
}

# Runs target $1 in the mode of `main` and writes its line to $scratch/$1.line, a crash's
# report to $scratch/$1.report, and $scratch/$1.ok when it did not crash.
run_target() {
    local target="$1" corpus budget log start status seconds execs rate cov outcome result line
    if [ "$mode" = smoke ]; then
        corpus="$scratch/corpus-$target"
        budget=(-max_total_time="$SMOKE_SECONDS" -seed=1)
    else
        corpus="$fuzz_dir/corpus/$target"
        budget=(-max_total_time=$((minutes * 60)))
    fi
    mkdir -p "$corpus" "$fuzz_dir/artifacts/$target" "$scratch/tmp-$target"
    log="$scratch/$target.log"
    start=$EPOCHREALTIME
    status=0
    TMPDIR="$scratch/tmp-$target" "$cargo_fuzz" fuzz run "${build_args[@]}" "$target" "$corpus" \
        "seeds/$target" -- "${budget[@]}" -timeout=30 -print_final_stats=1 >"$log" 2>&1 || status=$?
    seconds="$(since "$start")"
    execs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)"
    execs="${execs:-0}"
    rate="$(awk -v n="$execs" -v s="$seconds" 'BEGIN { printf "%d", (s > 0 ? n / s : 0) }')"
    if [ "$status" -eq 0 ]; then
        # libFuzzer's last status line: "#N DONE cov: C ft: F corp: K/size ...".
        cov="$(awk '/DONE/ { for (i = 1; i < NF; i++) { if ($i == "cov:") c = $(i + 1); if ($i == "corp:") k = $(i + 1) } }
            END { split(k, a, "/"); printf "%s edges, %s inputs", c, a[1] }' "$log")"
        outcome="coverage $cov, no crash"
        result="no crash"
        touch "$scratch/$target.ok"
    else
        outcome="CRASH (exit $status, report above), input in fuzz/artifacts/$target/"
        result=crash
        # libFuzzer's report (a panic, sanitizer error, timeout or out-of-memory) up to the
        # end of cargo-fuzz's summary, which names the input and how to reproduce it.
        awk '/panicked at|==[0-9]+==ERROR|ERROR: libFuzzer/ { on = 1 } on { print } /^Error: Fuzz target exited/ { exit }' \
            "$log" | head -n 150 >"$scratch/$target.report"
    fi
    line="$(printf '%s: %d execs in %.0f s (%d exec/s, sanitizer %s), %s' \
        "$target" "$execs" "$seconds" "$rate" "$sanitizer" "$outcome")"
    if [ "$mode" = long ]; then
        local runs_log="$fuzz_dir/corpus/$target.runs" total
        # date, executions, seconds, sanitizer, outcome, the commit it ran (+ when the work
        # tree had changes)
        printf '%s\t%s\t%.0f\t%s\t%s\t%s\n' "$(date -u +%Y-%m-%dT%H:%M:%SZ)" "$execs" "$seconds" \
            "$sanitizer" "$result" "$revision" >>"$runs_log"
        total="$(awk -F '\t' '{ s += $2 } END { printf "%d", s }' "$runs_log")"
        line="$line; $total execs in total on fuzz/corpus/$target"
    fi
    echo "$line" >"$scratch/$target.line"
}

main "$@"
exit
