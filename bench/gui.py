"""GUI frame time: every panel over five display areas, a 1280x800 window under Xvfb.

Each frame does what a user's does: poll input, draw the five display areas with the mesh
renderer (solid, Phong), lay out and draw the menu bar, the tab dialog and the status bar, and
swap. Frames are timed from their start until the GPU (llvmpipe) has finished them. The hand is
moving (an animation plays), so every frame re-renders all five views; ``idle_frame_ms`` is the
same window with nothing moving (the views are reused). Uses $DISPLAY if set,
otherwise starts a private Xvfb. Prints one JSON object; target <= 33 ms per frame (30 frames/s).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

WARMUP_FRAMES = 20
FRAMES_PER_PANEL = 40
TARGET_MS = 33.0


def _start_xvfb() -> subprocess.Popen[bytes] | None:
    if os.environ.get("DISPLAY"):
        return None
    for number in range(200, 300):
        if not Path(f"/tmp/.X{number}-lock").exists():
            break
    proc = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 10
    while not Path(f"/tmp/.X11-unix/X{number}").exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"Xvfb :{number} did not start")
        time.sleep(0.05)
    os.environ["DISPLAY"] = f":{number}"
    return proc


def main() -> None:
    xvfb = _start_xvfb()
    try:
        from vhand_live.db import GestureDB
        from vhand_live.gui import GuiActions, GuiApp, GuiState
        from vhand_live.gui.state import PANELS
        from vhand_live.model import HandPose
        from vhand_live.render.camera import CameraRig

        with (
            tempfile.TemporaryDirectory() as tmp,
            GestureDB.open(Path(tmp) / "bench.db", seed=False) as db,
        ):
            curl = {
                f"{f}_{j}_flex": 70.0 for f in ("index", "middle", "ring") for j in ("mcp", "pip")
            }
            db.save_gesture("bench", "open", HandPose.rest())
            db.save_gesture("bench", "curl", HandPose.from_angles(curl))
            actions = GuiActions(GuiState(), CameraRig.default(), db=db)
            with GuiApp(actions, size=(1280, 800), vsync=False) as app:
                actions.new_animation("loop", group="bench")
                actions.copy_gesture("bench", "open", 0.0)
                actions.copy_gesture("bench", "curl", 1.0)
                per_panel: dict[str, list[float]] = {}
                cpu: list[float] = []
                for _ in range(WARMUP_FRAMES):
                    app.frame()
                for panel in PANELS:
                    actions.select_panel(panel)
                    times = per_panel.setdefault(panel, [])
                    for _ in range(FRAMES_PER_PANEL):
                        if not actions.state.animation.playing:
                            actions.play(speed=1.0)
                        start, cpu_start = time.perf_counter(), time.process_time()
                        app.frame()
                        app.ctx.finish()
                        times.append((time.perf_counter() - start) * 1000.0)
                        cpu.append((time.process_time() - cpu_start) * 1000.0)
                actions.stop()
                idle = []
                for _ in range(FRAMES_PER_PANEL):
                    start = time.perf_counter()
                    app.frame()
                    app.ctx.finish()
                    idle.append((time.perf_counter() - start) * 1000.0)
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(timeout=10)
    every = np.concatenate([np.array(v) for v in per_panel.values()])
    print(
        json.dumps(
            {
                "bench": "gui",
                "window": [1280, 800],
                "display_areas": 5,
                "frame_ms": {
                    "median": round(float(np.median(every)), 2),
                    "p99": round(float(np.percentile(every, 99)), 2),
                    "target_max": TARGET_MS,
                    "frames": int(every.size),
                },
                "frame_cpu_ms": {
                    "median": round(float(np.median(cpu)), 2),
                    "p99": round(float(np.percentile(cpu, 99)), 2),
                    "note": "CPU time of this process's threads (llvmpipe's included) per "
                    "frame: less sensitive to other load than wall time; the X server's share "
                    "of the swap is not in it",
                },
                "load_average_1min": round(os.getloadavg()[0], 2),
                "idle_frame_ms": {
                    "median": round(float(np.median(idle)), 2),
                    "p99": round(float(np.percentile(idle, 99)), 2),
                    "note": "nothing moving: the display areas are reused, not re-rendered",
                },
                "per_panel_median_ms": {
                    k: round(float(np.median(v)), 2) for k, v in per_panel.items()
                },
            }
        )
    )


if __name__ == "__main__":
    main()
