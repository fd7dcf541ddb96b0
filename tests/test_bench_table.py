"""bench/table.py: each figure's row takes the floor measured beside it, wherever the bench
keeps it, and the machine's load."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType


def _table_module() -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "bench" / "table.py"
    spec = importlib.util.spec_from_file_location("bench_table", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows(*benches: dict) -> dict[str, list[str]]:
    text = _table_module().table([json.dumps(b) for b in benches])
    rows = [line.split("|")[1:-1] for line in text.splitlines() if line.startswith("| ")]
    return {f"{r[0].strip()} {r[1].strip()}": [c.strip() for c in r[2:]] for r in rows[1:]}


def test_a_floor_beside_the_figure_a_bench_wide_floor_and_the_load() -> None:
    pipeline = {
        "bench": "pipeline",
        "load_average_1min": 1.2,
        "results": {
            "1000": {
                "latency_ms": {"median": 0.4, "p99": 2.0},
                "floor": {"latency_ms": {"median": 0.25, "p99": 0.4}},
            }
        },
    }
    startup = {
        "bench": "startup",
        "machine": {"load_avg_1min": 0.8},
        "floor_python_c_pass": {"median_s": 0.03},
        "warm": {"median_s": 1.2, "p99_s": 1.3},
    }
    rows = _rows(pipeline, startup)
    assert rows["pipeline results.1000.latency_ms"] == ["0.4", "2", "0.25", "1.6", "1.2"]
    assert rows["startup warm"] == ["1.2", "1.3", "0.03", "40", "0.8"]
    assert not any(name.startswith("pipeline results.1000.floor") for name in rows)
