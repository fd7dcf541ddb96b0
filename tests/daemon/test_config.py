"""Daemon configuration: the example file loads, errors name the key, flags override the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from vhand_live.daemon.config import (
    DaemonConfig,
    SourceSpec,
    config_from_mapping,
    load_config,
    parse_source,
    with_overrides,
)
from vhand_live.errors import ConfigError

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "vhand.toml"


def test_example_file_loads_with_documented_values() -> None:
    cfg = load_config(EXAMPLE)
    assert cfg.source.parsed == SourceSpec("sim", driver="lucidgloves")
    assert cfg.endpoints.pub == "tcp://127.0.0.1:5557"
    assert cfg.endpoints.observe == "tcp://127.0.0.1:5556"
    assert cfg.endpoints.control == "tcp://127.0.0.1:5558"
    assert cfg.twin.cameras == (0,)
    assert cfg.recording.size == ()  # record_start then uses the twin's size
    # every key of the example is a default except the source
    assert cfg.endpoints == DaemonConfig().endpoints
    assert cfg.smoothing == DaemonConfig().smoothing


def test_example_file_lists_every_glove_option() -> None:
    """Each built-in driver's own options (beyond the serial and device ones every driver
    shares) appear in the example's [source.options] table, e.g. the 5DT's checksum."""
    from vhand_live.devices import BUILTIN_DRIVERS, driver_class
    from vhand_live.devices.base import SerialDevice

    text = EXAMPLE.read_text(encoding="utf-8")
    shared = set(SerialDevice.option_specs)
    for name in BUILTIN_DRIVERS:
        for option in set(driver_class(name).option_specs) - shared:
            assert f"\n# {option} = " in text, (name, option)


def test_a_retired_twin_hand_key_loads_with_one_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    with caplog.at_level("WARNING", logger="vhand_live.daemon.config"):
        cfg = config_from_mapping({"twin": {"hand": "left", "fps": 20.0}})
    assert cfg.twin.fps == 20.0 and not hasattr(cfg.twin, "hand")
    warned = [r.getMessage() for r in caplog.records if "twin.hand" in r.getMessage()]
    assert warned == ["twin.hand is no longer used (the twin draws every hand that runs); ignored"]
    with pytest.raises(ConfigError, match=r"twin\.hands: unknown key"):
        config_from_mapping({"twin": {"hands": "left"}})


def test_twin_priority_and_render_threads_are_checked() -> None:
    cfg = config_from_mapping({"twin": {"priority": "low", "render_threads": 2}})
    assert (cfg.twin.priority, cfg.twin.render_threads) == ("low", 2)
    assert (DaemonConfig().twin.priority, DaemonConfig().twin.render_threads) == ("idle", 0)
    with pytest.raises(ConfigError, match=r"twin\.priority: expected one of idle, low, normal"):
        config_from_mapping({"twin": {"priority": "realtime"}})
    with pytest.raises(ConfigError, match=r"twin\.render_threads"):
        config_from_mapping({"twin": {"render_threads": 1000}})
    with pytest.raises(ConfigError, match=r"twin\.render_threads"):
        config_from_mapping({"twin": {"render_threads": -1}})
    assert config_from_mapping({"twin": {"frame_pieces": 1}}).twin.frame_pieces == 1
    assert DaemonConfig().twin.frame_pieces == 32
    for bad in (0, 5000):
        with pytest.raises(ConfigError, match=r"twin\.frame_pieces"):
            config_from_mapping({"twin": {"frame_pieces": bad}})


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("observation", SourceSpec("observation")),
        ("none", SourceSpec("none")),
        ("lucidgloves:/dev/ttyUSB0", SourceSpec("device", "lucidgloves", "/dev/ttyUSB0")),
        ("cyberglove:socket://host:4000", SourceSpec("device", "cyberglove", "socket://host:4000")),
        ("playback:asl-words/green", SourceSpec("playback", target="asl-words/green")),
        ("sim:lucidgloves", SourceSpec("sim", driver="lucidgloves")),
    ],
)
def test_parse_source(spec: str, expected: SourceSpec) -> None:
    assert parse_source(spec) == expected


@pytest.mark.parametrize("spec", ["", "lucidgloves", "playback:green", "playback:a/b/c", ":x"])
def test_parse_source_rejects(spec: str) -> None:
    with pytest.raises(ConfigError, match=r"source\.spec"):
        parse_source(spec)


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"twin": {"fps": "fast"}}, "twin.fps"),
        ({"twin": {"fps": 0}}, "twin.fps"),
        ({"twin": {"size": [640]}}, "twin.size"),
        ({"twin": {"cameras": [0, 1, 2, 3, 4, 5]}}, "twin.cameras"),
        ({"recording": {"cameras": [9]}}, "recording.cameras"),
        ({"source": {"spec": "bogus"}}, "source.spec"),
        ({"source": {"hand": "middle"}}, "source.hand"),
        ({"source": {"colour": "red"}}, "source.colour"),
        ({"sorce": {}}, "sorce"),
        ({"endpoints": {"pub": "udp://1.2.3.4:5"}}, "endpoints.pub"),
        ({"endpoints": {"pub": "tcp://0.0.0.0:5557"}}, "endpoints.pub"),
        ({"endpoints": {"control": "tcp://127.0.0.1:99999"}}, "endpoints.control"),
        ({"endpoints": {"observe": "tcp://127.0.0.1:5557"}}, "endpoints.observe"),
        ({"model": {"size": "giant"}}, "model.size"),
        ({"constraints": {"enabled": "yes"}}, "constraints.enabled"),
        ({"endpoints": {"curve_clients_dir": "/tmp"}}, "curve"),
    ],
)
def test_errors_name_the_key(data: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        config_from_mapping(data)


def test_remote_bind_needs_explicit_setting() -> None:
    cfg = config_from_mapping({"endpoints": {"pub": "tcp://0.0.0.0:5557", "allow_remote": True}})
    assert cfg.endpoints.pub == "tcp://0.0.0.0:5557"


def test_file_errors_name_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[twin]\nfps = -3\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: twin\.fps"):
        load_config(bad)
    bad.write_text("[twin\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")


def test_flags_override_file() -> None:
    cfg = with_overrides(
        load_config(EXAMPLE),
        source="observation",
        pub="tcp://127.0.0.1:6001",
        observe="tcp://127.0.0.1:6002",
        control="tcp://127.0.0.1:6003",
        headless=True,
        no_render=True,
    )
    assert cfg.source.parsed.kind == "observation"
    assert (cfg.endpoints.pub, cfg.endpoints.observe, cfg.endpoints.control) == (
        "tcp://127.0.0.1:6001",
        "tcp://127.0.0.1:6002",
        "tcp://127.0.0.1:6003",
    )
    assert cfg.twin.headless and not cfg.twin.enabled
    with pytest.raises(ConfigError, match=r"endpoints\.pub"):
        with_overrides(cfg, pub="tcp://10.0.0.1:5557")


def test_a_source_named_for_no_hand_says_which_hands_there_are() -> None:
    """``--source middle=sim:lucidgloves`` was read as the driver ``middle=sim``; a word before
    ``=`` is a hand name, and a URL's own ``=`` (a HID serial number) is not."""
    from vhand_live.daemon.config import DaemonConfig, with_overrides

    for value in ("middle=sim:lucidgloves", "Left=observation", "both=none"):
        with pytest.raises(ConfigError, match=r"--source: .*right= or left=.*got '"):
            with_overrides(DaemonConfig(), source=value)
    url = "hid:hid://5D70:0000?serial=ABC&interface=1"
    assert with_overrides(DaemonConfig(), source=url).source.spec == url
