"""Turn the benches' JSON lines into the README's performance table (Markdown).

``make bench`` saves every bench's output in ``.cache/bench.jsonl`` and runs this script on it;
by hand: ``python bench/table.py FILE`` (or ``-`` for stdin). Each bench prints one JSON object
in its own shape; a figure is any map with a ``median`` (or ``median_s``). Its floor or
baseline is the map's own ``floor_median``, else the bench's top-level ``floor*`` entry for that
figure; its ratio the map's own ``ratio*`` number, else ours / floor (for rates, the fraction of
the floor's rate). The
machine (CPU model, cores, the load average each bench reported) heads the table: the
same scripts give figures 2x apart from one day to the next on shared machines.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

LOAD_KEYS = ("loadavg_1m", "load_avg_1min", "load_1m", "load_average_1min")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def _median(node: Any) -> float | None:
    if isinstance(node, dict):
        for key in ("median", "median_s"):
            if isinstance(node.get(key), (int, float)):
                return float(node[key])
        return None
    return float(node) if isinstance(node, (int, float)) and not isinstance(node, bool) else None


def figures(
    node: Any, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], dict[str, Any]]]:
    """Every map with a median, with its path, depth first."""
    if isinstance(node, dict):
        if _median(node) is not None:
            yield path, node
        for key, value in node.items():
            if not key.startswith(("floor", "baseline")):
                yield from figures(value, (*path, key))


def load_of(bench: dict[str, Any]) -> float | None:
    for key in LOAD_KEYS:
        if isinstance(bench.get(key), (int, float)):
            return float(bench[key])
    machine = bench.get("machine")
    return load_of(machine) if isinstance(machine, dict) else None


def _floor_in(holder: dict[str, Any], path: tuple[str, ...], whole: bool) -> float | None:
    """The floor a ``floor*`` entry of ``holder`` gives the figure at ``path`` below it: the same
    figure's name under it, or (``whole``) one number or median standing for every figure."""
    for key, value in holder.items():
        if not key.startswith("floor"):
            continue
        if whole and _median(value) is not None:
            return _median(value)
        if isinstance(value, dict):
            for name in reversed(path):
                if name in value and _median(value[name]) is not None:
                    return _median(value[name])
    return None


def floor_for(bench: dict[str, Any], path: tuple[str, ...], node: dict[str, Any]) -> float | None:
    if isinstance(node.get("floor_median"), (int, float)):
        return float(node["floor_median"])
    # a bench-wide floor (one number or one median) stands for every figure of it
    found = _floor_in(bench, path, whole=True)
    if found is not None:
        return found
    # else the nearest map above the figure with a floor of the same figure beside it (the
    # pipeline's per-rate results carry their own "floor" run)
    holders: list[dict[str, Any]] = []
    holder: Any = bench
    for name in path[:-1]:
        holder = holder.get(name) if isinstance(holder, dict) else None
        if not isinstance(holder, dict):
            break
        holders.append(holder)
    for depth in range(len(holders), 0, -1):
        found = _floor_in(holders[depth - 1], path[depth:], whole=False)
        if found is not None:
            return found
    return None


def ratio_for(node: dict[str, Any], median: float | None, floor: float | None) -> float | None:
    """The figure's own ``ratio*`` number, else ours / floor."""
    for key, value in node.items():
        if key.startswith("ratio") and isinstance(value, (int, float)):
            return float(value)
    if median is None or not floor:
        return None
    return median / floor


def _cell(value: float | None) -> str:
    if value is None:
        return ""
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:,.0f}"


def table(lines: list[str]) -> str:
    rows = [
        "| bench | figure | median | p99 | floor / baseline | ratio | load (1 min) |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for line in lines:
        line = line.strip()
        if not line.startswith("{"):
            continue
        bench = json.loads(line)
        name = str(bench.get("bench", "?"))
        load = load_of(bench)
        for path, node in figures(bench):
            p99 = node.get("p99", node.get("p99_s", node.get("p99_low")))
            median, floor = _median(node), floor_for(bench, path, node)
            rows.append(
                f"| {name} | {'.'.join(path)} | {_cell(median)} | "
                f"{_cell(p99 if isinstance(p99, (int, float)) else None)} | "
                f"{_cell(floor)} | {_cell(ratio_for(node, median, floor))} | {_cell(load)} |"
            )
    head = f"Machine: {cpu_model()}, {os.cpu_count()} cores (load as each bench reported it).\n\n"
    return head + "\n".join(rows)


def main() -> None:
    source = sys.argv[1] if len(sys.argv) > 1 else ".cache/bench.jsonl"
    text = sys.stdin.read() if source == "-" else Path(source).read_text()
    print(table(text.splitlines()))


if __name__ == "__main__":
    main()
