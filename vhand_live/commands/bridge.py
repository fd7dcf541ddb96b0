"""``vhand bridge NAME``: carry the daemon's pose stream into LSL, OSC, MCAP or Rerun.

``vhand bridge lsl|osc|mcap|rerun [--pub EP] [options]``: one process per bridge, subscribed to
the daemon's PUB socket; it never slows the daemon (see :mod:`vhand_live.bridges`). Ctrl-C or
SIGTERM ends it cleanly (an MCAP or RRD file is finished); it prints what it carried.
"""

from __future__ import annotations

import argparse
from typing import Any

DEFAULT_PUB = "tcp://127.0.0.1:5557"
# A bridge yields the CPU to the daemon (as the twin process does): on a machine with few cores
# the pose stream stays on time and the bridge catches up from its socket's queue.
NICE = 10
BRIDGE_NAMES = ("lsl", "osc", "mcap", "rerun")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "bridge",
        help="carry the pose stream into LSL, OSC, MCAP or Rerun",
        description="Subscribe to the daemon's vhand.pose/1 stream and carry it into another "
        "tool: lsl (Lab Streaming Layer outlets vhand-right / vhand-left), osc (UDP, "
        "/vhand/<hand>/angles|keypoints|root), mcap (a Foxglove-ready .mcap log), rerun (a .rrd "
        "file or a Rerun viewer). `vhand bridge NAME --help` lists NAME's options.",
    )
    p.add_argument("name", choices=BRIDGE_NAMES, help="which bridge")
    p.add_argument("options", nargs=argparse.REMAINDER, help="the bridge's own options")
    p.set_defaults(func=run)


def bridge_parser(name: str) -> argparse.ArgumentParser:
    from vhand_live.bridges import bridge_class

    cls = bridge_class(name)
    parser = argparse.ArgumentParser(prog=f"vhand bridge {name}", description=cls.__doc__)
    parser.add_argument(
        "--pub", default=DEFAULT_PUB, help=f"the daemon's PUB endpoint ({DEFAULT_PUB})"
    )
    parser.add_argument(
        "--seconds", type=float, default=None, help="stop after N seconds (default: until Ctrl-C)"
    )
    parser.add_argument(
        "--nice",
        type=int,
        default=NICE,
        help=f"scheduling niceness added to the bridge process (default {NICE}: the daemon's "
        "hot path comes first on a busy machine)",
    )
    cls.add_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    import json
    import signal
    import sys
    import threading

    from vhand_live.bridges import bridge_class, run_bridge
    from vhand_live.errors import ConfigError

    parser = bridge_parser(args.name)
    try:
        options = parser.parse_args(args.options)
    except SystemExit as exc:  # --help, or argparse's own usage error (already printed)
        return int(exc.code or 0)
    if options.seconds is not None and not (0 < options.seconds < 1e9):
        raise ConfigError(f"--seconds must be a positive number, got {options.seconds}")
    if not 0 <= options.nice <= 19:
        raise ConfigError(f"--nice must be in 0..19, got {options.nice}")
    bridge = bridge_class(args.name).from_args(options)
    if options.nice:
        from vhand_live.process_priority import renice_threads

        renice_threads(options.nice)  # every thread: os.nice lowers the calling one only
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    timer = threading.Timer(options.seconds, stop.set) if options.seconds else None
    if timer is not None:
        timer.daemon = True
        timer.start()
    print(f"vhand bridge {args.name}: poses from {options.pub} -> {bridge.describe()}", flush=True)
    try:
        counters = run_bridge(bridge, options.pub, stop=stop)
    finally:
        if timer is not None:
            timer.cancel()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(f"vhand bridge {args.name}: stopped; {json.dumps(counters.as_dict())}", file=sys.stderr)
    return 0
