"""Start-up cost of the ``vhand`` command line, against a bare interpreter in the same run.

Each command runs as a fresh process (what a person at a shell waits for), interleaved with the
floor ``python -c pass`` so that both see the same machine load. Prints one JSON object: per
command the wall time (median, p99 in ms), the peak resident set size (MiB, from ``wait4``), and
the ratio of each to the floor's; the before/after ``import numba`` cost is reported for scale.
Bytecode is cached as in an installed package (a warm-up run fills a private cache first).
Target (issue 20): ``--help`` and database/CLI-only commands <= 0.2 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RUNS = 15
# The console script's entry point, as `vhand` runs it.
VHAND = [sys.executable, "-c", "import sys; from vhand_live.cli import main; sys.exit(main())"]
FLOOR = [sys.executable, "-c", "pass"]
COMMANDS: dict[str, list[str]] = {
    "vhand --help": [*VHAND, "--help"],
    "vhand gestures list": [*VHAND, "gestures", "list"],
    "vhand gestures show asl-letters/A": [*VHAND, "gestures", "show", "asl-letters/A"],
    "vhand animations list": [*VHAND, "animations", "list"],
    "vhand spell HELLO": [*VHAND, "spell", "HELLO"],
    # for scale: numpy is the least any database command needs (poses are arrays); numba is what
    # `vhand --help` used to import
    "python -c 'import numpy' (for scale)": [sys.executable, "-c", "import numpy"],
    "python -c 'import numba' (for scale)": [sys.executable, "-c", "import numba"],
}


GNU_TIME = Path("/usr/bin/time")


def run_once(argv: list[str], env: dict[str, str]) -> float:
    """Wall seconds of one process run to completion."""
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{argv[3:]} failed ({proc.returncode}): {proc.stderr.decode().strip()}")
    return wall


def peak_rss_mib(argv: list[str], env: dict[str, str]) -> float | None:
    """Peak resident set size of one run, MiB (None without GNU time)."""
    if not GNU_TIME.exists():
        return None
    with tempfile.NamedTemporaryFile("r") as report:
        subprocess.run(
            [str(GNU_TIME), "-f", "%M", "-o", report.name, *argv],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True,
        )  # fmt: skip
        return round(int(report.read().split()[-1]) / 1024.0, 1)  # %M is in KiB


def summary(walls_s: list[float], rss_mib: float | None) -> dict[str, float | None]:
    wall_ms = np.array(walls_s) * 1000.0
    return {
        "median_ms": round(float(np.median(wall_ms)), 1),
        "p99_ms": round(float(np.percentile(wall_ms, 99)), 1),
        "peak_rss_mib": rss_mib,
    }


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        # As an installed package runs: bytecode compiled once and cached (here in a private
        # prefix, so the source tree stays clean, even where PYTHONDONTWRITEBYTECODE is set).
        env = {
            **os.environ,
            "VHAND_DB": str(Path(tmp) / "bench.sqlite"),
            "PYTHONPYCACHEPREFIX": str(Path(tmp) / "pycache"),
        }
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        for argv in COMMANDS.values():  # seeds the built-ins and fills the bytecode cache
            run_once(argv, env)
        floor: list[float] = []
        results: dict[str, list[float]] = {name: [] for name in COMMANDS}
        for _ in range(RUNS):
            for name, argv in COMMANDS.items():
                floor.append(run_once(FLOOR, env))
                results[name].append(run_once(argv, env))
        base_rss = peak_rss_mib(FLOOR, env)
        rss = {name: peak_rss_mib(argv, env) for name, argv in COMMANDS.items()}
    base = summary(floor, base_rss)
    out: dict[str, object] = {
        "bench": "cli",
        "runs": RUNS,
        "target_ms": 200,
        "floor_python_c_pass": base,
    }
    for name, walls in results.items():
        name_rss = rss[name]
        s = summary(walls, name_rss)
        out[name] = {
            **s,
            "median_ratio_to_floor": round(
                float(s["median_ms"] or 0) / float(base["median_ms"] or 1), 2
            ),
            "median_minus_floor_ms": round(
                float(s["median_ms"] or 0) - float(base["median_ms"] or 0), 1
            ),
            "rss_ratio_to_floor": (
                None if name_rss is None or base_rss is None else round(name_rss / base_rss, 2)
            ),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
