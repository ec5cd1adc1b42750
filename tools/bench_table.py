#!/usr/bin/env python3
"""Writes the README's benchmark table (and docs/benchmarks.md) from the benches' JSON.

Usage: tools/bench_table.py DIR  -- DIR holds rover.json, flight.json, copter.json and
ipc.json as `wheretomap bench <name> --json DIR/<name>.json` writes them (tools/bench.sh
runs all four). Whatever files are missing are left out. The README's table sits between
the markers `<!-- bench:begin -->` and `<!-- bench:end -->`; everything else is kept.
"""

import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def load(directory, name):
    path = directory / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def rows(benches):
    """(command, what, figure, target) rows of the short table."""
    out = []
    rover = benches.get("rover")
    if rover:
        out.append((
            "`bench rover`",
            f"our rover solve vs `pathfinding::dijkstra`, {rover['side']} x {rover['side']}",
            f"{rover['ours_ms']:.1f} ms vs {rover['pathfinding_ms']:.0f} ms: "
            f"**{rover['ratio']:.1f}x** (fastest runs {rover['ratio_best']:.1f}x)",
            ">= 20x",
        ))
        out.append((
            "",
            f"p-quantile hull search ({rover['hull_probes']} searches)",
            f"{rover['hull_ms']:.0f} ms, **{rover['hull_over_solve']:.1f}** solves' time",
            "<= 12",
        ))
        sweep = [r for r in rover.get("sweep", []) if r.get("instructions_per_cell")]
        if sweep:
            per_cell = " / ".join(f"{r['instructions_per_cell']:.0f}" for r in sweep)
            sides = " / ".join(f"{r['side']}^2" for r in sweep)
            out.append(("", f"scaling, instructions per cell ({sides})", per_cell, "near-linear"))
    flight = benches.get("flight")
    if flight:
        it = flight["iteration"]
        rad = next((s["rad750_s"] for s in flight["stages"] if s["stage"] == "total iteration"), None)
        rad = f", {rad:.1f} s on a RAD750-class CPU" if rad is not None else ""
        out.append((
            "`bench flight`",
            f"one iteration, n = {it['images']}, {it['scenario']}, callgrind",
            f"**{flight['iteration_instructions'] / 1e9:.2f}e9** instructions{rad}",
            f"<= {flight['target_instructions'] / 1e9:.1f}e9",
        ))
    copter = benches.get("copter")
    if copter:
        exact = [r for r in copter["runs"] if r["solver"] == "exact" and r["n"] == 3]
        gaps = [r for r in copter["runs"] if r["solver"] == "greedy" and r.get("gap_to_exact_pct") is not None]
        gap = " / ".join(f"{r['gap_to_exact_pct']:.1f}" for r in gaps)
        out.append((
            "`bench copter`",
            "exact n = 3; greedy's gap to exact, n = 1..",
            f"{exact[0]['ms']:.1f} ms; {gap} %" if exact else gap,
            "<= 1 s",
        ))
    ipc = benches.get("ipc")
    if ipc:
        transport = ipc.get("transport", {})
        path = ipc.get("end_to_end", {}).get("measurement_to_rover_path", {})
        figures = []
        if transport.get("iceoryx2_full_over_small_p50") is not None:
            figures.append(f"full belief / 4 KiB p50 {transport['iceoryx2_full_over_small_p50']:.2f}x")
        if transport.get("socket_over_iceoryx2_full_p50") is not None:
            figures.append(f"Unix socket {transport['socket_over_iceoryx2_full_p50']:.1f}x slower p50")
        if path.get("p50_us") is not None:
            figures.append(f"measurement to replanned path p50 {path['p50_us'] / 1e3:.0f} ms")
        out.append(("`bench ipc`", "iceoryx2 zero-copy belief; the set's latency", "; ".join(figures),
                    "<= 1.5x; >= 20x"))
    return out


def table(benches, machine):
    lines = [
        f"Measured on {machine}; `tools/bench.sh` measures again and rewrites this table.",
        "",
        "| command | what | figure | target |",
        "|---|---|---|---|",
    ]
    lines += [f"| {c} | {w} | {f} | {t} |" for c, w, f, t in rows(benches)]
    return "\n".join(lines)


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    directory = pathlib.Path(sys.argv[1])
    benches = {n: load(directory, n) for n in ["rover", "flight", "copter", "ipc"]}
    benches = {n: b for n, b in benches.items() if b is not None}
    if not benches:
        sys.exit(f"no bench JSON in {directory}")
    machine = (directory / "machine.txt").read_text().strip() if (directory / "machine.txt").exists() else "this machine"
    readme = ROOT / "README.md"
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        sys.exit(f"README.md lacks the markers {BEGIN} and {END}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{BEGIN}\n{table(benches, machine)}\n{END}{tail}")
    detail = ["# Benchmark figures", "", table(benches, machine), "", "## The benches' JSON", ""]
    for name, b in benches.items():
        detail += [f"### {name}", "", "```json", json.dumps(b, indent=2), "```", ""]
    (ROOT / "docs" / "benchmarks.md").write_text("\n".join(detail))
    print(f"README.md and docs/benchmarks.md written from {', '.join(benches)}")


if __name__ == "__main__":
    main()
