#!/usr/bin/env bash
# Runs every benchmark in release and rewrites the README's benchmark table (and
# docs/benchmarks.md) from their JSON (tools/bench_table.py). The figures are printed as
# the benches run; none is asserted. `--quick` runs the small versions (what CI smoke-tests).
set -euo pipefail
cd "$(dirname "$0")/.."
quick=()
if [ "${1:-}" = "--quick" ]; then
    quick=(--quick)
fi
cargo build --release --workspace --bins
out=target/bench
mkdir -p "$out"
cpu=$(grep -m1 'model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2 | sed 's/^ *//' || true)
echo "a $(nproc)-core ${cpu:-machine}, $(date -u +%Y-%m-%d)" > "$out/machine.txt"
for bench in rover flight copter ipc; do
    echo "== bench $bench"
    target/release/wheretomap bench "$bench" "${quick[@]}" --json "$out/$bench.json"
done
if [ ${#quick[@]} -eq 0 ]; then
    python3 tools/bench_table.py "$out"
fi
