#!/usr/bin/env bash
# Builds the CLI and the flight processes in release, then starts the supervised process set:
#   tools/launch.sh [wheretomap launch options...]
# e.g. `tools/launch.sh` (a mission day on the default scenario), `tools/launch.sh --serve`,
# `tools/launch.sh --domain mars1 --json out.json`, `tools/launch.sh --campaign` (a multi-sol
# campaign on the process set, rover-drive included; `--policy`, `--truth-seed`, `--sols`).
# All arguments go to `wheretomap launch`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# Only what `launch` runs: the benchmark and test binaries would add minutes of link-time
# optimisation on a small machine.
cargo build --release -p wheretomap -p map-fusion -p rover-nav -p copter-sched -p rover-drive
exec "$root/target/release/wheretomap" launch "$@"
