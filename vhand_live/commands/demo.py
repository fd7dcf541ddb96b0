"""``vhand demo``: the main job on its embedded default.

A simulated LucidGloves glove behind a pseudo-terminal plays the built-in ASL alphabet and the
GOOD-BYE and GREEN signs through the real serial driver, its calibration, the constraint engine
and the publisher. The twin shows in a window when there is a display (offscreen otherwise); a
short recording from three cameras is written to ``./vhand-demo/``; the database gets a take of
one pass through the signs. Ctrl-C stops it cleanly; ``--seconds N`` bounds it.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

DEMO_DIR = "vhand-demo"
RECORDING_FRAMES = 6


def register(sub: Any) -> None:
    from vhand_live.commands.serve import add_daemon_arguments

    p = sub.add_parser(
        "demo",
        help="a simulated glove spells the ASL set through the whole live pipeline",
        description="A simulated LucidGloves glove (pty) spells the ASL alphabet, GOOD-BYE and "
        "GREEN through the driver, calibration, constraints and publisher; the twin renders "
        f"it; a short recording goes to ./{DEMO_DIR}/ and a take into the database.",
    )
    add_daemon_arguments(p)
    p.add_argument("--rate", type=float, default=100.0, help="glove samples per second")
    p.set_defaults(func=run)


def demo_config(args: argparse.Namespace) -> Any:
    """The embedded default: serve's defaults with a simulated glove and a demo recording."""
    from dataclasses import replace

    from vhand_live.commands.serve import config_from_args
    from vhand_live.daemon.config import DaemonConfig
    from vhand_live.daemon.twin import has_display

    base = DaemonConfig()
    # in a window: the paper's five display areas (a large view and four small ones)
    areas = (0, 1, 2, 5, 6) if has_display() and not args.headless else (0,)
    base = replace(
        base,
        source=replace(base.source, spec="sim:lucidgloves", sim_rate_hz=args.rate),
        twin=replace(base.twin, cameras=areas),
        recording=replace(base.recording, dir=DEMO_DIR, cameras=(0, 3, 5), fps=5.0),
    )
    if args.source is None:
        args.source = "sim:lucidgloves"
    return config_from_args(args, base=base)


def run(args: argparse.Namespace) -> int:
    import signal
    from pathlib import Path

    from vhand_live.daemon import Daemon
    from vhand_live.errors import VHandError

    cfg = demo_config(args)
    daemon = Daemon(cfg)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    take = f"take-{stamp}"
    deadline = None if args.seconds is None else time.monotonic() + args.seconds

    def left() -> float:
        return float("inf") if deadline is None else deadline - time.monotonic()

    def on_signal(signum: int, frame: object) -> None:
        daemon.stop_requested.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        daemon.start()
        ep = daemon.endpoints
        motion = daemon.sim_motion
        period = float(getattr(motion, "period_s", 30.0))
        twin = "off" if daemon.twin is None else ("a window" if _display(cfg) else "offscreen")
        print(
            "vhand demo: a simulated LucidGloves glove on "
            f"{getattr(daemon.source, 'url', '?')} spells the ASL alphabet, GOOD-BYE and GREEN\n"
            f"  corrected poses: {ep['pub']} (topic 'pose', vhand.pose/1, msgpack)\n"
            f'  subscribe:       python -c "import zmq,msgpack; s=zmq.Context().socket(zmq.SUB); '
            f"s.connect('{ep['pub']}'); s.subscribe(b'pose'); "
            f"print(msgpack.unpackb(s.recv_multipart()[1])['angles_deg'])\"\n"
            f"  control:         {ep['control']}  (vhand status --control {ep['control']}; "
            f"vhand ctl --control {ep['control']} play --name asl-words/green)\n"
            f"  twin:            {twin}\n"
            f"  stop:            Ctrl-C",
            flush=True,
        )
        database_key = f"demo/{take}"
        daemon.handle("take_start", {"group": "demo", "name": take})
        recording = Path(DEMO_DIR) / "recording"
        rec = daemon.handle(
            "record_start",
            {"name": "recording", "max_frames": RECORDING_FRAMES, "force": True},
        )
        print(f"  recording:       {rec['path']} ({RECORDING_FRAMES} frames, cameras 0, 3, 5)")
        recording_open = True
        take_open = True
        t_start = time.monotonic()
        next_report = t_start + 2.0
        while not daemon.stop_requested.is_set() and left() > 0:
            daemon.run(seconds=min(0.25, max(left(), 0.0)))
            now = time.monotonic()
            if recording_open and _recorded(daemon) >= RECORDING_FRAMES:
                summary = daemon.handle("record_stop", {})
                recording_open = False
                print(f"  recording done:  {summary['written']} frames in {recording}/", flush=True)
            if take_open and now - t_start >= period:
                summary = daemon.handle("take_stop", {})
                take_open = False
                print(
                    f"  take saved:      {database_key} ({summary['frames']} frames -> "
                    f"{summary['keyframes']} keyframes; vhand animations show {database_key})",
                    flush=True,
                )
            if now >= next_report:
                next_report = now + 2.0
                _report(daemon, motion, now - t_start)
        if take_open:
            try:
                summary = daemon.handle("take_stop", {})
                print(f"  take saved:      {database_key} ({summary['frames']} frames)")
            except VHandError as exc:
                print(f"  take not saved:  {exc}")
    finally:
        daemon.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print("vhand demo: stopped cleanly", flush=True)
    return 0


def _display(cfg: Any) -> bool:
    from vhand_live.daemon.twin import has_display

    return bool(has_display() and not cfg.twin.headless)


def _recorded(daemon: Any) -> int:
    twin = daemon.twin.describe() if daemon.twin is not None else {}
    rec = twin.get("recording") or {}
    return int(rec.get("written", 0)) + int(rec.get("dropped", 0)) + int(rec.get("failed", 0))


def _report(daemon: Any, motion: Any, t_s: float) -> None:
    st = daemon.status()
    stats = st["stats"]
    sign = motion.label_at(t_s) if hasattr(motion, "label_at") else "?"
    lat = stats["latency_ms"]
    print(
        f"  {sign:<20} {stats['rates_hz']['publish']:6.1f} poses/s  latency p50 "
        f"{lat['p50']} ms p99 {lat['p99']} ms  corrected {stats['corrected_poses']}  "
        f"dropped {stats['dropped_total']}  glove {st['source']['state']}",
        flush=True,
    )
