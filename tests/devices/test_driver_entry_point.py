"""A driver registered only through the ``vhand_live.drivers`` entry point works everywhere a
built-in driver does: ``vhand devices --drivers``, ``vhand serve --source sim:NAME`` with its
own default calibration and simulated firmware, and option validation before anything starts.

The driver lives in ``tests/plugins/vhand_test_glove`` and is "installed" for a subprocess by a
temporary ``.dist-info`` folder on its ``sys.path`` (what pip would write): nothing in
vhand_live names it.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

from tests.endpoints import free_endpoints
from tests.processes import spawn
from vhand_live.client import ControlClient, PoseStream
from vhand_live.model import DOF_INDEX

PLUGINS = Path(__file__).parents[1] / "plugins"
WORKTREE = Path(__file__).parents[2]


@pytest.fixture
def plugin_env(tmp_path: Path) -> dict[str, str]:
    """An environment whose Python finds vhand_test_glove and its entry point."""
    dist = tmp_path / "site" / "vhand_test_glove-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: vhand-test-glove\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[vhand_live.drivers]\nbend2 = vhand_test_glove:BendTwoGlove\n"
    )
    path = os.pathsep.join([str(WORKTREE), str(tmp_path / "site"), str(PLUGINS)])
    return dict(os.environ, PYTHONPATH=path, PYTHONUNBUFFERED="1")


def _vhand(
    env: dict[str, str], *args: str, timeout: float = 60
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "vhand_live.cli", *args],
        env=env, capture_output=True, text=True, timeout=timeout, check=False,
    )  # fmt: skip


def test_entry_point_driver_is_listed_with_its_options_and_simulator(
    plugin_env: dict[str, str],
) -> None:
    done = _vhand(plugin_env, "devices", "--drivers", "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert "bend2" in data["drivers"] and "bend2" in data["simulated"]
    assert "full_scale" in {o["name"] for o in data["options"]["bend2"]}
    # the same interpreter without the dist-info knows nothing of it
    bare = dict(plugin_env, PYTHONPATH=str(WORKTREE))
    assert (
        "bend2" not in json.loads(_vhand(bare, "devices", "--drivers", "--json").stdout)["drivers"]
    )


def test_entry_point_driver_recognises_its_own_usb_id(
    plugin_env: dict[str, str],
) -> None:
    code = (
        "from vhand_live.commands.devices import recognise_serial as r;"
        "print(r(0x1209, 0xB2B2)); print(r(0x10C4, 0xEA60)[0])"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=plugin_env, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["('bend2', 'bend-2 glove')", "lucidgloves"]


def test_bad_option_of_an_entry_point_driver_is_one_line_before_any_thread(
    plugin_env: dict[str, str], tmp_path: Path
) -> None:
    config = tmp_path / "bad.toml"
    config.write_text('[source]\nspec = "sim:bend2"\n[source.options]\nfull_scale = "big"\n')
    ports = free_endpoints()
    done = _vhand(
        plugin_env, "serve", "--config", str(config), "--no-render",
        "--database", str(tmp_path / "db.sqlite"),
        "--pub", ports["pub"], "--observe", ports["observe"], "--control", ports["control"],
    )  # fmt: skip
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "source.options.full_scale must be an integer >= 1, got 'big'" in done.stderr
    assert "Traceback" not in done.stderr


def test_entry_point_driver_runs_under_serve_with_its_calibration_and_simulator(
    plugin_env: dict[str, str], tmp_path: Path
) -> None:
    ports = free_endpoints()
    proc = spawn(
        [
            sys.executable, "-m", "vhand_live.cli", "serve", "--no-render",
            "--source", "sim:bend2", "--database", str(tmp_path / "db.sqlite"),
            "--pub", ports["pub"], "--observe", ports["observe"], "--control", ports["control"],
        ],
        logs=tmp_path, name="serve", env=plugin_env,
    )  # fmt: skip
    ctx = zmq.Context()
    poses = PoseStream(ports["pub"], context=ctx)
    client = ControlClient(ports["control"], context=ctx, timeout_s=1.0)
    try:
        status = None
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            assert proc.poll() is None, proc.tail()
            with contextlib.suppress(TimeoutError):
                status = client.request("status")
                if status["ok"] and status["source"].get("device", {}).get("samples", 0) > 20:
                    break
            time.sleep(0.2)
        assert status is not None and status["ok"], status
        source = status["source"]
        assert source["name"] == "sim:bend2" and source["simulated"] is True
        assert source["device"]["driver"] == "bend2" and source["device"]["samples"] > 20
        assert source["calibration"] == {"profile": "default", "channels": 2, "error": None}
        # published poses come from the plugin's calibration: its two DOFs follow the motion
        flex = []
        end = time.monotonic() + 20
        while time.monotonic() < end and len(flex) < 200:
            msg = poses.receive(0.5)
            if msg is not None:
                assert msg.source == "sim:bend2"
                flex.append(msg.pose.angles_deg[0][DOF_INDEX["index_mcp_flex"]])
        assert len(flex) >= 50
        assert np.ptp(flex) > 10.0  # the simulated hand moves its index; the glove carries it
    finally:
        client.close()
        poses.close()
        ctx.term()
        _out, err = proc.stop(timeout=30)
    assert proc.returncode == 0, err
