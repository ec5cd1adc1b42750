#!/usr/bin/env bash
# Builds the workspace's binaries in release, then starts the supervised process set:
#   tools/launch.sh [wheretomap launch options...]
# e.g. `tools/launch.sh` (a mission day on the default scenario), `tools/launch.sh --serve`,
# `tools/launch.sh --domain mars1 --json out.json`, `tools/launch.sh --campaign` (a multi-sol
# campaign on the process set, rover-drive included; `--policy`, `--truth-seed`, `--sols`).
# All arguments go to `wheretomap launch`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
cargo build --release --workspace --bins
exec "$root/target/release/wheretomap" launch "$@"
