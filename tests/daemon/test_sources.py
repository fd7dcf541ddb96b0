"""Glove sources of the daemon: the device layer's reconnect backoff, driver options forwarded
to the driver, the simulated glove and the calibration, and ``[source]`` config keys."""

from __future__ import annotations

import inspect
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import zmq

from tests.daemon.test_daemon import Running, constrained, daemon_config
from tests.endpoints import free_endpoint
from tests.fakes.daemon import NullPipeline
from vhand_live.client import ObservationSender
from vhand_live.daemon import Daemon
from vhand_live.daemon.config import EndpointConfig, config_from_mapping
from vhand_live.daemon.sockets import SocketFactory
from vhand_live.daemon.sources import DeviceSource, ObservationSource
from vhand_live.daemon.status import DaemonStats
from vhand_live.devices.base import Device
from vhand_live.devices.calibration import Calibration
from vhand_live.errors import ConfigError
from vhand_live.model import HandPose
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.wire import encode_observation

DEVICE_DEFAULTS = {
    name: p.default
    for name, p in inspect.signature(Device.__init__).parameters.items()
    if name.startswith("backoff_")
}


@pytest.fixture
def ctx() -> Iterator[zmq.Context[zmq.Socket[bytes]]]:
    c: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    yield c
    c.destroy(linger=0)


def source(**kw: object) -> DeviceSource:
    return DeviceSource(
        "lucidgloves",
        "loop://",
        stats=DaemonStats(),
        rlog=RateLimitedLog(logging.getLogger("test")),
        **kw,  # type: ignore[arg-type]
    )


def test_reconnect_uses_the_device_layer_backoff_unless_configured(tmp_path: Path) -> None:
    cfg = daemon_config(tmp_path, spec="observation")
    assert cfg.source.reconnect_min_s is None and cfg.source.reconnect_max_s is None
    # the device layer's backoff tops out well inside the 1 s reconnect target (issue 7)
    assert DEVICE_DEFAULTS["backoff_max_s"] <= 0.5
    src = source()
    try:
        src.start(NullPipeline())  # type: ignore[arg-type]
        assert src.device is not None
        assert src.device.backoff_initial_s == DEVICE_DEFAULTS["backoff_initial_s"]
        assert src.device.backoff_max_s == DEVICE_DEFAULTS["backoff_max_s"]
    finally:
        src.stop()
    src = source(backoff_initial_s=0.02, backoff_max_s=0.2)
    try:
        src.start(NullPipeline())  # type: ignore[arg-type]
        assert src.device is not None
        assert (src.device.backoff_initial_s, src.device.backoff_max_s) == (0.02, 0.2)
    finally:
        src.stop()


def test_options_reach_the_driver_and_the_default_calibration() -> None:
    src = source(options={"analog_max": 1023, "auto_range": False})
    try:
        src.start(NullPipeline())  # type: ignore[arg-type]
        assert src.device is not None and src.device.analog_max == 1023
        channels = np.full(len(src.device.channel_names), 1023.0)
        got, _ = src.calibration.to_angles(channels)
        want, _ = Calibration.default_for("lucidgloves", analog_max=1023).to_angles(channels)
        assert np.allclose(got, want)
        assert not np.allclose(got, Calibration.default_for("lucidgloves").to_angles(channels)[0])
    finally:
        src.stop()
    with pytest.raises(ConfigError, match="lucidgloves"):
        source(options={"sensors": 18}).start(NullPipeline())  # type: ignore[arg-type]


def test_a_10_bit_glove_end_to_end(tmp_path: Path, ctx: zmq.Context) -> None:
    """``analog_max = 1023`` for the simulated firmware, the driver and the calibration: the
    pose comes out as it went in (a 12-bit calibration would read a quarter of the flexion)."""
    pose = HandPose.from_angles(
        {"index_mcp_flex": 60.0, "middle_mcp_flex": 55.0, "ring_pip_flex": 70.0}
    )
    cfg = daemon_config(tmp_path, spec="sim:lucidgloves", sim_rate_hz=200.0)
    cfg = replace(cfg, source=replace(cfg.source, options={"analog_max": 1023}))
    r = Running(Daemon(cfg, sim_motion=lambda t: pose).start(), ctx)
    try:
        msg = r.wait_pose(lambda m: m.pose.angle("ring_pip_flex")[0] > 10)
        expected = constrained(r.daemon, pose)
        for name in ("index_mcp_flex", "middle_mcp_flex", "ring_pip_flex"):
            assert abs(msg.pose.angle(name)[0] - expected.angle(name)[0]) < 6.0, name
    finally:
        r.close()


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"reconnect_min_s": 0}, "source.reconnect_min_s"),
        ({"reconnect_max_s": "soon"}, "source.reconnect_max_s"),
        ({"reconnect_min_s": 0.5, "reconnect_max_s": 0.1}, "source.reconnect_max_s"),
        ({"options": 4}, "source.options"),
        ({"options": {"analog_max": [1, 2]}}, "source.options.analog_max"),
    ],
)
def test_source_keys_are_checked(table: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        config_from_mapping({"source": table})


@pytest.mark.parametrize(
    ("source", "message"),
    [
        (
            {"spec": "sim:lucidgloves", "options": {"analog_max": "big"}},
            "source.options.analog_max must be an integer, got 'big'",
        ),
        (
            {"spec": "lucidgloves:/dev/ttyUSB0", "options": {"analog_max": 2048}},
            "source.options.analog_max must be 1023 or 4095, got 2048",
        ),
        (
            {"spec": "cyberglove:/dev/ttyS0", "options": {"variant": "glove5"}},
            "source.options.variant: unknown option for driver 'cyberglove'",
        ),
        ({"spec": "sim:hid", "options": {"profile": "bifrost-pulse"}}, "no simulated glove"),
        ({"spec": "sim:mystery"}, "unknown glove driver 'mystery'"),
    ],
)
def test_driver_options_are_checked_by_the_driver_class_at_load(
    source: dict[str, object], message: str
) -> None:
    """Before any thread starts (issue: a bad option printed a thread traceback first)."""
    with pytest.raises(ConfigError) as err:
        config_from_mapping({"source": source})
    assert message in str(err.value)


def test_source_options_and_backoff_load() -> None:
    cfg = config_from_mapping(
        {"source": {"reconnect_max_s": 0.8, "options": {"sensors": 18, "variant": "glove16"}}}
    )
    assert cfg.source.reconnect_max_s == 0.8 and cfg.source.reconnect_min_s is None
    assert cfg.source.options == {"sensors": 18, "variant": "glove16"}


CYBERGLOVE_POSE = {
    "index_mcp_flex": 40.0,
    "index_pip_flex": 50.0,
    "middle_mcp_flex": 30.0,
    "ring_pip_flex": 60.0,
    "pinky_mcp_flex": 25.0,
    "thumb_mcp_flex": 20.0,
    "wrist_flex": 10.0,
}


def _cyberglove_daemon(tmp_path: Path, port: str, **source: object) -> Daemon:
    """A daemon reading a CyberGlove at ``port`` with no constraints (angles come out as the
    calibration reads them)."""
    cfg = daemon_config(tmp_path, spec=f"cyberglove:{port}", **source)
    return Daemon(replace(cfg, constraints=replace(cfg.constraints, enabled=False)))


def test_an_18_sensor_cyberglove_is_calibrated_for_the_sensors_it_reports(
    tmp_path: Path, ctx: zmq.Context
) -> None:
    """The driver asks ``?S`` and reads 18 sensors; the default calibration follows it (a
    22-channel one would drop every sample)."""
    from vhand_live.devices.cyberglove import CYBERGLOVE_18
    from vhand_live.devices.sim import SimulatedGlove

    pose = HandPose.from_angles(CYBERGLOVE_POSE)
    with SimulatedGlove("cyberglove", pose, rate_hz=200.0, sensors=18, reported_sensors=18) as sim:
        r = Running(_cyberglove_daemon(tmp_path, sim.port_path).start(), ctx)
        try:
            msg = r.wait_pose(lambda m: m.pose.angle("ring_pip_flex")[0] > 10)
            device = r.daemon.source.device  # type: ignore[union-attr]
            assert device.reported_sensors == 18 and device.channel_names == CYBERGLOVE_18
            _, mask = Calibration.default_for("cyberglove", sensors=18).to_angles(
                np.full(18, 128.0)
            )
            got, want = msg.pose.angles_deg[0], pose.angles_deg[0]
            # 8-bit sensors: one step is under 0.6 degrees of any mapped range
            assert np.all(np.abs(got - want)[mask] < 1.0), (got - want)[mask]
            assert np.all(got[~mask] == 0.0)  # the DIP joints: no sensor, nothing measured
            st = r.stats()
            assert st["source"]["calibration"] == {
                "profile": "default",
                "channels": 18,
                "error": None,
            }
            assert st["stats"]["dropped"].get("calibration", 0) == 0
        finally:
            r.close()


def test_a_profile_for_other_channels_is_reported_not_applied(
    tmp_path: Path, ctx: zmq.Context
) -> None:
    from vhand_live.devices.calibration import save_profile
    from vhand_live.devices.sim import SimulatedGlove

    profile = save_profile(Calibration.default_for("cyberglove"), tmp_path / "cg22.toml")
    pose = HandPose.from_angles(CYBERGLOVE_POSE)
    with SimulatedGlove("cyberglove", pose, rate_hz=200.0, sensors=18, reported_sensors=18) as sim:
        daemon = _cyberglove_daemon(tmp_path, sim.port_path, calibration=str(profile))
        r = Running(daemon.start(), ctx)
        try:
            deadline = time.monotonic() + 10
            while not r.stats()["stats"]["dropped"].get("calibration"):
                assert time.monotonic() < deadline, r.stats()
                time.sleep(0.05)
            error = r.stats()["source"]["calibration"]["error"]
            assert "cg22.toml is for 22 channels" in error and "sends 18" in error
            assert r.daemon.pipeline is not None and r.daemon.pipeline.latest() is None
        finally:
            r.close()


class SlowObservationSink:
    """A pipeline whose handling of one observation outlasts the source's stop (as a kernel
    that compiles on a loaded machine does), until the test releases it."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()

    def warm_up_fitter(self) -> None:
        pass

    def submit_observation(self, obs: object, received: float, source: str = "") -> bool:
        self.entered.set()
        self.release.wait(20.0)
        return True


def test_a_stop_that_times_out_mid_observation_does_not_hold_the_daemons_close() -> None:
    """The daemon's close terminates the ZeroMQ context after stopping its sources; a source
    thread still busy then must still close its sockets, or that term waits forever."""
    factory = SocketFactory(EndpointConfig(observe=free_endpoint()))
    src = ObservationSource(factory, DaemonStats(), RateLimitedLog(logging.getLogger("test")))
    sink = SlowObservationSink()
    src.start(sink)  # type: ignore[arg-type]
    closer = threading.Thread(target=factory.close, name="test-close")
    try:
        with ObservationSender(src.endpoint) as sender:
            assert sender.wait_for_subscriber(5.0)
            message = encode_observation(seq=1, stamp=time.time(), angles_deg={"index_pip_flex": 9})
            while not sink.entered.wait(0.1):
                sender.send(message)
        src.stop()  # gives up after its join timeout: the thread is inside the observation
        closer.start()
        closer.join(0.5)
        assert closer.is_alive()  # the term waits for the source's sockets...
    finally:
        sink.release.set()
    closer.join(30.0)
    assert not closer.is_alive()  # ...which the thread closes once its observation is done
