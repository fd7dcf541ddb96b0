"""The simulated glove's send schedule: late lines are caught up, a stall restarts it.

The schedule is driven by the times given here (no clock is read), so the rule is checked
exactly: a loop that wakes late sends what it owes back to back while it is at most
``CATCH_UP_S`` behind, and drops the owed lines (a restart) when it is further behind.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

from hypothesis import given
from hypothesis import strategies as st

from vhand_live.devices import open_device
from vhand_live.devices.sim import SimulatedGlove
from vhand_live.devices.sim.glove import CATCH_UP_S, SendSchedule


def run_loop(schedule: SendSchedule, wakes: list[float]) -> list[float]:
    """A firmware loop woken at each of ``wakes``: at each wake-up it sends every line that is
    due (as the glove thread does, one line per pass); the times it sent at."""
    return [now for now, _due in run_loop_with_due(schedule, wakes)]


def run_loop_with_due(schedule: SendSchedule, wakes: list[float]) -> list[tuple[float, float]]:
    """As :func:`run_loop`, with the time each line was due (after a restart: its wake-up)."""
    sent: list[tuple[float, float]] = []
    for now in wakes:
        while schedule.due(now):
            sent.append((now, schedule.next_s))
            schedule.sent()
    return sent


def test_a_late_wake_up_sends_the_owed_lines_then_keeps_the_schedule() -> None:
    schedule = SendSchedule(1000.0, now=0.0)
    # on time, then 5 ms late (lines due at 1..6 ms owed), then on time again
    sent = run_loop(schedule, [0.0, 0.0065, 0.007, 0.008])
    assert sent == [0.0] + [0.0065] * 6 + [0.007, 0.008]
    assert schedule.restarts == 0 and schedule.caught_up == 5
    assert abs(schedule.next_s - 0.009) < 1e-12  # the schedule, not the wake-ups, sets the pace


def test_a_stall_longer_than_the_catch_up_restarts_the_schedule() -> None:
    schedule = SendSchedule(1000.0, now=0.0)
    stall_end = 0.001 + CATCH_UP_S + 0.01
    sent = run_loop(schedule, [0.0, stall_end, stall_end + 0.001])
    # the lines owed for the stall are not sent: one line at its end, then the schedule again
    assert sent == [0.0, stall_end, stall_end + 0.001]
    assert schedule.restarts == 1


def test_restart_after_a_pause_owes_nothing() -> None:
    schedule = SendSchedule(200.0, now=0.0)
    run_loop(schedule, [0.0])
    schedule.restart(5.0)  # paused or unplugged until t = 5 s
    assert run_loop(schedule, [5.0]) == [5.0]
    assert schedule.restarts == 0 and abs(schedule.wait_s(5.0) - 1 / 200) < 1e-12


@given(
    rate_hz=st.floats(10.0, 5000.0),
    gaps=st.lists(st.floats(0.0, 3 * CATCH_UP_S), min_size=1, max_size=60),
)
def test_no_line_early_none_owed_past_the_catch_up_none_left_owed(
    rate_hz: float, gaps: list[float]
) -> None:
    """Over any wake-up times: no line leaves before it is due, none is sent more than the
    catch-up late, every line due by a wake-up has left by its end, and a restart happens only
    after a wake-up gap longer than the catch-up (a stall)."""
    schedule = SendSchedule(rate_hz, now=0.0)
    period = 1.0 / rate_hz
    wakes = [0.0]
    for gap in gaps:
        wakes.append(wakes[-1] + gap)
    sent = run_loop_with_due(schedule, wakes)
    for now, due in sent:
        assert due <= now <= due + CATCH_UP_S
    assert wakes[-1] < schedule.next_s <= wakes[-1] + period * (1 + 1e-9)
    if schedule.restarts:
        assert any(b - a > CATCH_UP_S for a, b in itertools.pairwise(wakes))
    else:  # no stall: one line per period from the start, none skipped
        assert len(sent) == round(schedule.next_s / period)


def test_a_free_running_glove_streams_on_its_schedule_through_the_pty() -> None:
    """The glove thread runs the schedule: a free-running glove at 1 kHz read by the driver
    streams, and books each line it sent late or after a restart (never both for one line)."""
    sim = SimulatedGlove("lucidgloves", rate_hz=1000, lockstep=False).start()
    got: list[Any] = []
    try:
        dev = open_device("lucidgloves", sim.port_path, reply=False)
        dev.start(on_sample=got.append)
        try:
            deadline = time.monotonic() + 10.0
            while len(got) < 50 and time.monotonic() < deadline:
                time.sleep(0.02)
        finally:
            dev.stop()
    finally:
        sim.stop()  # joins the glove thread: its counters are final
    assert len(got) >= 50
    assert sim.samples_sent >= len(got)
    assert sim.caught_up_lines + sim.schedule_restarts <= sim.samples_sent
