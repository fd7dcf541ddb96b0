"""`vhand devices` and `vhand calibrate` end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vhand_live.cli import main
from vhand_live.commands import calibrate as calibrate_cmd
from vhand_live.commands import devices as devices_cmd
from vhand_live.devices import open_device
from vhand_live.devices.calibration import Calibration, load_profile
from vhand_live.devices.guided import DEFAULT_STEPS, Step
from vhand_live.devices.hid import builtin_hid_profiles, load_hid_profile
from vhand_live.devices.sim import SimulatedGlove
from vhand_live.devices.sim.fakehid import FakeHidBus, FakeHidGlove
from vhand_live.model import DOF_INDEX, DOF_NAMES


def test_recognise_serial_bridges_and_bluetooth_names() -> None:
    assert devices_cmd.recognise_serial(0x10C4, 0xEA60)[0] == "lucidgloves"
    assert devices_cmd.recognise_serial(0x1A86, 0x7523)[0] == "lucidgloves"
    assert devices_cmd.recognise_serial(None, None, "lucidgloves-left", "/dev/rfcomm0")[0] == (
        "lucidgloves"
    )
    assert devices_cmd.recognise_serial(0x0403, 0x6001, "FT232R")[0] is None


def test_list_hid_marks_known_gloves() -> None:
    bus = FakeHidBus(
        FakeHidGlove("5dt-ultra-usb", None, product_id=0x0001, path=b"a"),
        FakeHidGlove("bifrost-pulse", channel_source=lambda t: {}, product_id=0xEEE1, path=b"b"),
        FakeHidGlove("5dt-ultra5-usb", None, product_id=0x0010, path=b"c"),
    )
    unknown = FakeHidGlove("5dt-ultra-usb", None, vendor_id=0x046D, product_id=0xC077, path=b"d")
    bus.add(unknown)
    found, problem = devices_cmd.list_hid(bus)
    assert problem is None
    by_path = {d["device"]: d for d in found}
    assert by_path["a"]["driver"] == "5dt-usb" and by_path["a"]["usb_id"] == "5D70:0001"
    assert by_path["b"]["driver"] == "hid" and by_path["b"]["note"] == "profile bifrost-pulse"
    assert by_path["c"]["note"] == "profile 5dt-ultra5-usb"
    assert by_path["d"]["driver"] is None


def test_devices_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["devices", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert isinstance(data["serial"], list) and isinstance(data["hid"], list)
    assert main(["devices", "--drivers", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert "lucidgloves" in listed["drivers"] and "bifrost-pulse" in listed["hid_profiles"]


def test_builtin_profiles_are_package_data() -> None:
    assert set(builtin_hid_profiles()) >= {"5dt-ultra-usb", "5dt-ultra5-usb", "bifrost-pulse"}
    assert load_hid_profile("5dt-ultra-usb").report_length == 64


def test_calibrate_bad_input_exits_2(tmp_path: Path) -> None:
    out = tmp_path / "p.toml"
    proc = subprocess.run(
        [sys.executable, "-m", "vhand_live.cli", "calibrate", "--device", "loop://",
         "--driver", "lucidgloves", "--out", str(out), "--steps", "flat,wave", "--yes"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "unknown step(s) ['wave']" in proc.stderr
    assert calibrate_cmd.parse_options(["analog_max=1023", "reply=false", "variant=glove16"]) == {
        "analog_max": 1023, "reply": False, "variant": "glove16",
    }  # fmt: skip


def test_guided_calibration_fixes_a_glove_that_uses_part_of_its_range(tmp_path: Path) -> None:
    """A LucidGloves whose sensors span only 20..70 % of the ADC: the default calibration is
    wrong, the guided one recovers the pose."""
    poses = {s.name: s.reference() for s in DEFAULT_STEPS}
    current = [poses["flat"]]
    sim = SimulatedGlove("lucidgloves", lambda t: current[0], rate_hz=300, span=(0.2, 0.7))
    sim.start()
    dev = open_device("lucidgloves", sim.port_path).start()
    try:
        assert dev.wait_state("connected", 5.0)
        base = Calibration.default_for("lucidgloves")

        def hold(step: Step) -> None:
            current[0] = poses[step.name]

        with open(tmp_path / "log", "w") as log:
            captures = calibrate_cmd.capture_steps(
                dev, base, DEFAULT_STEPS, 0.2, before_step=hold, out=log
            )
        from vhand_live.devices.guided import fit_calibration

        fitted, report = fit_calibration(base, captures)
        test_pose = np.zeros(24)
        for dof, v in {"index_mcp_flex": 40.0, "index_pip_flex": 70.0, "ring_dip_flex": 20.0,
                       "thumb_cmc_abd": 25.0, "pinky_mcp_abd": 12.0,
                       "thumb_ip_flex": 35.0}.items():  # fmt: skip
            test_pose[DOF_INDEX[dof]] = v
        current[0] = test_pose
        while True:  # wait until the stream carries the test pose
            s = dev.read_sample(2.0)
            if abs(fitted.to_angles(s.channels)[0][DOF_INDEX["index_pip_flex"]] - 70) < 1:
                break
        s = dev.read_sample(2.0)
    finally:
        dev.stop()
        sim.stop()
    good, mask = fitted.to_angles(s.channels)
    bad, _ = base.to_angles(s.channels)
    err_good = np.abs(good - test_pose)[mask]
    err_bad = np.abs(bad - test_pose)[mask]
    assert err_good.max() < 0.2, [
        (n, e) for n, e in zip(np.array(DOF_NAMES)[mask], err_good.round(3), strict=True) if e > 0.2
    ]
    assert err_bad.max() > 10  # the default really was wrong for this glove
    how = {r.name: (r.fitted, r.reason) for r in report}
    assert all(how[n] == (True, "") for n in ("index_j2", "thumb_splay", "pinky_splay"))
    # No step moves the middle finger sideways: only its offset is fitted.
    assert how["middle_splay"] == (True, "offset only: no step moves it")


def test_calibrate_command_writes_a_profile(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sim = SimulatedGlove("cyberglove", None, rate_hz=200, sensors=18).start()
    out = tmp_path / "me.toml"
    try:
        code = main([
            "calibrate", "--device", sim.port_path, "--driver", "cyberglove", "--option",
            "sensors=18", "--out", str(out), "--seconds", "0.2", "--yes", "--model", "table",
        ])  # fmt: skip
    finally:
        sim.stop()
    assert code == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "recorded" in text
    # A glove held still in every step: channels that should have moved keep their default.
    profile = load_profile(out)
    assert profile.driver == "cyberglove" and len(profile.channel_names) == 18
    assert "index_mcp" in text and "moved only 0 counts" in text
    assert profile.meta["device"] == sim.port_path
