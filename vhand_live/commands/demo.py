"""``vhand demo``: the main job on its embedded default.

A simulated LucidGloves glove behind a pseudo-terminal plays the built-in ASL alphabet and the
GOOD-BYE and GREEN signs through the real serial driver, its calibration, the constraint engine
and the publisher, as the right hand. First, and after each pass, both hands sign BOOK, a
two-handed sign of the database played into the right and the left hand channel from one clock;
then the left hand rests and the glove spells. The twin shows in a window when there is a
display (offscreen otherwise); a short recording from three cameras of both hands signing BOOK
is written to ``./vhand-demo/recording`` (it starts once the twin draws both hands, and the
first BOOK lasts until it has its frames; a later run writes ``recording-2``, ``recording-3``,
...: an earlier recording is never replaced); the database gets a take of the glove's first
pass through the signs. Ctrl-C stops it cleanly; ``--seconds N`` bounds it. With sources of
the user's own (``--source``), the recording starts with the first pose, as the one hand.

The kernels are compiled (or loaded from numba's cache) and the twin's renderer is opened before
the demo's clock starts: ``--seconds`` counts from the first pose (of BOOK, or of the glove).
Every line about the recording reports what its manifest lists.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from vhand_live.errors import RenderError

DEMO_DIR = "vhand-demo"
RECORDING_FRAMES = 6
GLOVE_SOURCE = "sim:lucidgloves"
# the two-handed sign shown first and after each pass, played once: its 0.5 s animation slowed
# to 2 s so that the eye can follow both hands
PAIR_SIGN = "asl-two-handed/book"
PAIR_SPEED = 0.25


def register(sub: Any) -> None:
    from vhand_live.commands.serve import add_daemon_arguments

    p = sub.add_parser(
        "demo",
        help="a simulated glove spells the ASL set through the whole live pipeline",
        description="A simulated LucidGloves glove (pty) spells the ASL alphabet, GOOD-BYE and "
        "GREEN through the driver, calibration, constraints and publisher; first and after each "
        f"pass both hands sign BOOK ({PAIR_SIGN}); the twin renders it; a short recording of "
        f"both hands goes to ./{DEMO_DIR}/ and a take into the database.",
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
        source=replace(base.source, spec=GLOVE_SOURCE, sim_rate_hz=args.rate),
        twin=replace(base.twin, cameras=areas),
        recording=replace(base.recording, dir=DEMO_DIR, cameras=(0, 3, 5), fps=5.0),
    )
    if args.source is None:
        # the glove is the right hand; the left hand's channel waits for the two-handed sign
        args.source = [f"right={GLOVE_SOURCE}", "left=none"]
    return config_from_args(args, base=base)


def _without_sources(cfg: Any) -> Any:
    """``cfg`` with every hand's source ``none`` (the demo starts them after the warm-up)."""
    from dataclasses import replace

    return replace(
        cfg,
        source=replace(cfg.source, spec="none"),
        hands={
            hand: replace(section, source=replace(section.source, spec="none"))
            for hand, section in cfg.hands.items()
        },
    )


def run(args: argparse.Namespace) -> int:
    import signal

    from vhand_live.daemon import Daemon
    from vhand_live.errors import VHandError

    cfg = demo_config(args)
    specs = {hand: hand_cfg.source.spec for hand, hand_cfg in cfg.hand_configs().items()}
    glove_hand = next((h for h, spec in specs.items() if spec != "none"), next(iter(specs)))
    # The glove starts only when the warm-up is over, so that its motion's clock (seconds since
    # the simulation started) is the demo's clock and no sign is spent compiling.
    daemon = Daemon(_without_sources(cfg))
    stamp = time.strftime("%Y%m%d-%H%M%S")
    take = f"take-{stamp}"

    def on_signal(signum: int, frame: object) -> None:
        daemon.stop_requested.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    recording: Path | None = None
    try:
        print(
            "vhand demo: warming up (the first run after an install compiles the kernels, "
            "which can take a minute; `make setup` and `vhand warmup` do it ahead)",
            flush=True,
        )
        warm_start = time.monotonic()
        daemon.start()
        if not _twin_ready(daemon):
            print("vhand demo: stopped during the warm-up; nothing recorded", flush=True)
            return 0
        # both hands sign BOOK first and after each pass when the left hand's channel is free
        pair = _pair_hand(daemon, specs, glove_hand)
        planned = daemon.recording_root / fresh_recording_name(daemon.recording_root)
        database_key = f"demo/{take}"
        pair_until: float | None = None  # while both hands sign: when the glove comes back
        if pair:
            # the demo opens with the two-handed sign, so that its recording shows both hands
            pair_until = _sign_pair(daemon)
        else:
            recording = _start_recording(daemon)
            daemon.handle("take_start", {"group": "demo", "name": take, "hand": glove_hand})
            for hand, spec in specs.items():
                daemon.set_source(spec, hand=hand)
        # the first pose: the first play also loads (or on a fresh install compiles) the
        # playback kernels, part of the warm-up rather than of the demo's seconds
        t_start = time.monotonic()
        deadline = None if args.seconds is None else t_start + args.seconds
        ep = daemon.endpoints
        motion = daemon.sim_motion_for(glove_hand)
        period = float(getattr(motion, "period_s", 30.0))
        twin = "off" if daemon.twin is None else ("a window" if _display(cfg) else "offscreen")
        python, vhand = _runnable(sys.executable), _runnable(_vhand_script())
        glove = daemon.channels[glove_hand].source
        url = getattr(glove, "url", None)
        glove_at = f"on {url}" if url else "(behind a pty from the end of the first BOOK)"
        pair_s = daemon.db.get_animation(PAIR_SIGN).duration_s / PAIR_SPEED if pair else 0.0
        then = f"; both hands sign BOOK first and after each pass, {pair_s:.1f} s" if pair else ""
        left_topic = f"; 'pose/{pair}' too while both hands sign" if pair else ""
        two_hands = (
            f"first and after each pass {PAIR_SIGN} (a two-handed sign of the database) plays "
            f"into the right and the left hand from one clock, then the {pair} hand rests"
            if pair
            else f"{vhand} serve --source playback:{PAIR_SIGN} (a two-handed sign, both hands "
            "from one clock)"
        )
        taken = "while both hands sign BOOK" if pair else "from the first pose"
        print(
            f"vhand demo: ready after {t_start - warm_start:.1f} s of warm-up; a simulated "
            f"LucidGloves glove {glove_at} spells the ASL "
            f"alphabet, GOOD-BYE and GREEN (one pass takes {period:.1f} s{then})\n"
            f"  corrected poses: {ep['pub']} (topic 'pose/{glove_hand}'{left_topic}; "
            "vhand.pose/1, msgpack)\n"
            f'  subscribe:       {python} -c "import zmq,msgpack; s=zmq.Context().socket(zmq.SUB); '
            f"s.connect('{ep['pub']}'); s.subscribe(b'pose'); "
            f"print(msgpack.unpackb(s.recv_multipart()[1])['angles_deg'])\"\n"
            f"  control:         {ep['control']}  ({vhand} status --control {ep['control']}; "
            f"{vhand} ctl --control {ep['control']} play --name asl-words/green"
            f"{f' --hand {glove_hand}' if len(specs) > 1 else ''})\n"
            f"  twin:            {twin}\n"
            f"  two hands:       {two_hands}\n"
            f"  recording:       {planned} ({RECORDING_FRAMES} frames planned {taken}, "
            f"cameras {', '.join(str(c) for c in cfg.recording.cameras)})\n"
            f"  stop:            Ctrl-C",
            flush=True,
        )
        if pair:
            _announce_pair(glove_hand, pair, pair_s)
        recording_open = recording is not None
        take_open = not pair
        take_since = None if pair else t_start  # the take starts with the glove
        next_report = t_start + 2.0
        glove_since = t_start  # when the glove's motion clock last started
        # the first BOOK lasts until the recording has its frames (at most this much longer)
        hold_s = RECORDING_FRAMES / cfg.recording.fps + 2.0

        def left() -> float:
            return float("inf") if deadline is None else deadline - time.monotonic()

        while not daemon.stop_requested.is_set() and left() > 0:
            daemon.run(seconds=min(0.25, max(left(), 0.0)))
            now = time.monotonic()
            if recording is None and (
                _twin_shows_both(daemon) or pair_until is None or now >= pair_until
            ):
                recording = _start_recording(daemon)
                recording_open = True
            if recording_open and recording is not None and _recording_finished(daemon):
                recording_open = False
                _stop_recording(daemon, recording)
            if take_open and take_since is not None and now - take_since >= period:
                summary = daemon.handle("take_stop", {})
                take_open = False
                print(
                    f"  take saved:      {database_key} ({summary['frames']} frames -> "
                    f"{summary['keyframes']} keyframes; vhand animations show {database_key})",
                    flush=True,
                )
            if pair and pair_until is None and now - glove_since >= period:
                pair_until = _sign_pair(daemon)
                _announce_pair(glove_hand, pair, pair_s)
            elif (
                pair
                and pair_until is not None
                and now >= pair_until
                and (not recording_open or now >= pair_until + hold_s)
            ):
                _rest(daemon, pair)
                daemon.set_source(specs[glove_hand], hand=glove_hand)
                glove_since, pair_until = time.monotonic(), None
                if take_since is None:  # the glove's first pass: the demo's take
                    daemon.handle("take_start", {"group": "demo", "name": take, "hand": glove_hand})
                    take_open, take_since = True, glove_since
                # a rate over the last 2 s: the next line's window holds the glove alone
                next_report = glove_since + 2.0
            if pair_until is None and now >= next_report:
                next_report = now + 2.0
                sign = getattr(motion, "label_at", lambda t_s: "?")(now - glove_since)
                _report(daemon, sign, glove_hand)
        if recording_open and recording is not None:
            _stop_recording(daemon, recording)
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
    if recording is not None:
        # what a reader of the folder finds, after every exit path has finalised it
        print(f"  recording:       {_manifest_summary(recording)}", flush=True)
    print("vhand demo: stopped cleanly", flush=True)
    return 0


def _sign_pair(daemon: Any) -> float:
    """Play the two-handed sign into both hands; returns when its time is up (monotonic)."""
    # looping, so that its end is not taken for a silent source (stale) before the glove
    # takes over again
    reply = daemon.handle("play", {"name": PAIR_SIGN, "loop": True, "speed": PAIR_SPEED})
    # switching sources takes a moment on a busy machine: the sign's time starts now
    return time.monotonic() + float(reply["duration_s"])


def _announce_pair(glove_hand: str, pair: str, seconds: float) -> None:
    print(
        f"  {PAIR_SIGN:<20} both hands from one clock, on 'pose/{glove_hand}' and "
        f"'pose/{pair}' ({seconds:.1f} s; then the {pair} hand rests)",
        flush=True,
    )


def _start_recording(daemon: Any) -> Path:
    """Start the demo's recording (its folder: the first free ``recording`` name)."""
    name = fresh_recording_name(daemon.recording_root)
    reply = daemon.handle("record_start", {"name": name, "max_frames": RECORDING_FRAMES})
    return Path(reply["path"])


def _twin_shows_both(daemon: Any) -> bool:
    """The twin has heard both hands: a recording started now records both."""
    twin = daemon.twin.describe() if daemon.twin is not None else {}
    return len(twin.get("hands") or []) == 2


def _pair_hand(daemon: Any, specs: dict[str, str], glove_hand: str) -> str | None:
    """The other hand, when the demo can show the two-handed sign: both hand channels run,
    the other one without a source of its own, and the database holds the sign."""
    others = [h for h in specs if h != glove_hand]
    if len(others) != 1 or specs[others[0]] != "none" or not daemon.db.has_animation(PAIR_SIGN):
        return None
    return others[0]


def _rest(daemon: Any, hand: str) -> None:
    """Hold ``hand`` in its rest pose (a set pose, republished): the twin keeps drawing the
    last pose of a hand it has heard, so a hand that went silent would freeze mid-sign."""
    from vhand_live.model.pose import HandPose, check_hand

    daemon.handle("set_pose", HandPose.rest(hand=check_hand(hand)).to_dict())


def fresh_recording_name(root: Path) -> str:
    """``recording``, else ``recording-2``, ``recording-3``, ...: the first name under ``root``
    that nothing uses yet, so that a new demo never replaces an earlier recording."""
    if not (root / "recording").exists():
        return "recording"
    n = 2
    while (root / f"recording-{n}").exists():
        n += 1
    return f"recording-{n}"


def _twin_ready(daemon: Any) -> bool:
    """Wait for the twin's renderer (it builds the skin mesh and loads its kernels while it
    starts); False if a signal asked to stop first."""
    from vhand_live.daemon.twin import START_TIMEOUT_S

    if daemon.twin is None:
        return not daemon.stop_requested.is_set()
    deadline = time.monotonic() + START_TIMEOUT_S
    while not daemon.twin.wait_ready(0.25):
        if daemon.stop_requested.is_set():
            return False
        if time.monotonic() > deadline:
            raise RenderError(f"the twin did not start in {START_TIMEOUT_S:g} s")
    return not daemon.stop_requested.is_set()


def _recording_finished(daemon: Any) -> bool:
    """The twin closed the recording on its own (it took its ``max_frames``)."""
    twin = daemon.twin.describe() if daemon.twin is not None else {}
    return bool((twin.get("recording") or {}).get("finished"))


def _stop_recording(daemon: Any, folder: Path) -> None:
    from vhand_live.errors import VHandError

    try:
        daemon.handle("record_stop", {})
    except VHandError as exc:
        print(f"  recording:       {exc}", flush=True)
        return
    print(f"  recording done:  {_manifest_summary(folder)}", flush=True)


def _manifest_summary(folder: Path) -> str:
    """What the recording's manifest lists: the frame count and status a reader will see."""
    from vhand_live.errors import RecordingError
    from vhand_live.recorder import load_recording

    try:
        manifest = load_recording(folder).manifest
    except RecordingError as exc:
        return f"{folder}: {exc}"
    frames = len(manifest["frames"])
    return f"{frames} frame(s) listed in {folder}/manifest.json (status {manifest['status']})"


def _vhand_script() -> str:
    """The ``vhand`` next to this interpreter (the venv's), else ``vhand`` on the PATH."""
    script = Path(sys.executable).with_name("vhand")
    return str(script) if script.is_file() else "vhand"


def _runnable(program: str) -> str:
    """``program`` as the banner prints it: a path that works when pasted into a shell without
    the venv on its PATH (relative to here when it lies below), shell-quoted."""
    if os.sep in program:
        relative = os.path.relpath(os.path.abspath(program))
        if not relative.startswith(os.pardir):
            program = relative if os.sep in relative else os.path.join(os.curdir, relative)
    return shlex.quote(program)


def _display(cfg: Any) -> bool:
    from vhand_live.daemon.twin import has_display

    return bool(has_display() and not cfg.twin.headless)


def _report(daemon: Any, sign: str, hand: str) -> None:
    """One line of the glove's hand's figures."""
    st = daemon.status()
    # one hand: the top-level figures are its own
    stats = st["hands"][hand].get("stats", st["stats"])
    lat = stats["latency_ms"]
    print(
        f"  {sign:<20} {stats['rates_hz']['publish']:6.1f} poses/s  latency p50 "
        f"{lat['p50']:.2f} ms p99 {lat['p99']:.2f} ms  corrected {stats['corrected_poses']}  "
        f"dropped {stats['dropped_total']}  glove {st['hands'][hand]['source']['state']}",
        flush=True,
    )
