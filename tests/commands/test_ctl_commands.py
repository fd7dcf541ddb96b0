"""``vhand ctl`` / ``vhand status`` against a running daemon, and CURVE-protected endpoints."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import pytest
import zmq
import zmq.auth

from tests.daemon.test_daemon import ctx, daemon_config, running
from tests.processes import spawn
from vhand_live import cli
from vhand_live.client import ControlClient, PoseStream
from vhand_live.commands.ctl import parse_fields
from vhand_live.errors import ConfigError

__all__ = ["ctx"]


def test_parse_fields() -> None:
    assert parse_fields(["--group", "g", "--loop", "false", "--force", "--speed=1.5"]) == {
        "group": "g",
        "loop": False,
        "force": True,
        "speed": 1.5,
    }
    assert parse_fields(["--cameras", "[0, 3]", "--position-m", "[0, 0.1, 0.4]"]) == {
        "cameras": [0, 3],
        "position_m": [0, 0.1, 0.4],
    }
    with pytest.raises(ConfigError, match="--field"):
        parse_fields(["stray"])


def test_ctl_and_status_commands(
    tmp_path: Path, ctx: zmq.Context, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = daemon_config(tmp_path)
    with running(cfg, ctx) as r:
        ep = r.daemon.endpoints["control"]
        assert cli.main(["ctl", "--control", ep, "play", "--name", "asl-letters/C"]) == 0
        reply = json.loads(capsys.readouterr().out)
        assert reply["ok"] and reply["source"] == "playback:asl-letters/C"
        r.wait_pose(lambda m: m.source == "playback:asl-letters/C")
        assert cli.main(["status", "--control", ep]) == 0
        text = capsys.readouterr().out
        assert "playback:asl-letters/C" in text and "latency" in text and "drops" in text
        assert cli.main(["status", "--control", ep, "--json"]) == 0
        st = json.loads(capsys.readouterr().out)
        assert st["stats"]["published"] > 0
        assert cli.main(["ctl", "--control", ep, "snapshot", "--group", "mine"]) == 1
        captured = capsys.readouterr()
        assert "vhand ctl: error:" in captured.err
    # nothing listening: a one-line error and exit 2
    assert cli.main(["status", "--control", ep, "--timeout", "0.2"]) == 2
    assert "no reply from the daemon" in capsys.readouterr().err


def _certs(tmp_path: Path) -> tuple[Path, Path, Path, Path]:
    server_dir, clients, others = tmp_path / "server", tmp_path / "clients", tmp_path / "others"
    for d in (server_dir, clients, others):
        d.mkdir()
    _, server_secret = zmq.auth.create_certificates(server_dir, "server")
    _, client_secret = zmq.auth.create_certificates(clients, "client")
    _, stranger_secret = zmq.auth.create_certificates(others, "stranger")
    # the clients folder holds only public keys
    Path(client_secret).rename(tmp_path / "client.key_secret")
    return Path(server_secret), clients, tmp_path / "client.key_secret", Path(stranger_secret)


def test_curve_admits_only_known_clients(tmp_path: Path, ctx: zmq.Context) -> None:
    server_secret, clients, client_secret, stranger_secret = _certs(tmp_path)
    cfg = daemon_config(tmp_path, spec="playback:asl-letters/D")
    cfg = replace(
        cfg,
        endpoints=replace(
            cfg.endpoints,
            allow_remote=True,
            curve_server_secret_file=str(server_secret),
            curve_clients_dir=str(clients),
        ),
    ).validate()
    server_public, _ = zmq.auth.load_certificate(server_secret)

    def subscriber(cert: Path, endpoint: str) -> PoseStream:
        public, secret = zmq.auth.load_certificate(cert)
        assert secret is not None
        return PoseStream(
            endpoint,
            context=ctx,
            curve_server_key=server_public,
            curve_client_keys=(public, secret),
        )

    with running(cfg, ctx) as r:
        pub = r.daemon.endpoints["pub"]
        known = subscriber(client_secret, pub)
        stranger = subscriber(stranger_secret, pub)
        plain = r.poses  # no CURVE at all
        msg = known.receive(10.0)
        assert msg is not None, "the known client got nothing"
        assert msg.source == "playback:asl-letters/D"
        time.sleep(0.5)
        assert not stranger.wait(0.2) and not plain.wait(0)
        public, secret = zmq.auth.load_certificate(client_secret)
        with ControlClient(
            r.daemon.endpoints["control"],
            context=ctx,
            curve_server_key=server_public,
            curve_client_keys=(public, secret),
        ) as client:
            assert client.request("status")["ok"]
        known.close()
        stranger.close()


def test_the_systemd_unit_example_runs_a_valid_serve_command() -> None:
    """examples/vhand.service: its ExecStart parses as `vhand serve` flags, the stop signal goes
    to the daemon alone, and it is not restarted after exit status 2 (what a bad config or a
    port in use exits with: tests/daemon/test_attacks.py)."""
    import configparser
    import shlex

    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str  # type: ignore[assignment,method-assign]
    unit.read(Path(__file__).parents[2] / "examples" / "vhand.service", encoding="utf-8")
    service = unit["Service"]
    argv = shlex.split(service["ExecStart"])
    assert Path(argv[0]).name == "vhand"
    args = cli.build_parser().parse_args(argv[1:])
    assert args.command == "serve" and args.headless and args.config
    assert service["KillMode"] == "mixed" and service["KillSignal"] == "SIGTERM"
    assert service["Type"] == "notify" and service["NotifyAccess"] == "main"
    assert service["RestartPreventExitStatus"] == "2"
    assert int(service["TimeoutStopSec"]) >= 10


def test_serve_tells_systemd_when_it_is_ready_and_stopping(tmp_path: Path) -> None:
    """As a Type=notify service: READY=1 (after the sockets are bound) then STOPPING=1, sent to
    the datagram socket systemd names in $NOTIFY_SOCKET."""
    import os
    import socket
    import sys

    address = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(address)
        sock.settimeout(120)
        proc = spawn(
            [sys.executable, "-m", "vhand_live.cli", "serve", "--no-render", "--source", "none",
             "--database", str(tmp_path / "vhand.sqlite"), "--seconds", "1",
             "--pub", "tcp://127.0.0.1:*", "--observe", "tcp://127.0.0.1:*",
             "--control", "tcp://127.0.0.1:*"],
            logs=tmp_path,
            name="serve",
            env=dict(os.environ, NOTIFY_SOCKET=address),
        )  # fmt: skip
        try:
            ready = sock.recv(4096).decode()
            stopping = sock.recv(4096).decode()
            _, err = proc.finish(timeout=60)
        finally:
            proc.kill_all()
    assert proc.returncode == 0, err
    assert ready.startswith("READY=1\n") and "STATUS=source none; poses on tcp://" in ready
    assert stopping == "STOPPING=1"


def test_a_two_hand_play_on_a_one_hand_daemon_says_what_it_left_out(
    tmp_path: Path,
    ctx: zmq.Context,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Only the right hand runs: playing a two-hand gesture (``play`` or ``set_source``) plays
    its right side, and the reply, the daemon's log (once) and ``vhand ctl`` each say the left
    side was not played."""
    with running(daemon_config(tmp_path), ctx) as r:
        ep = r.daemon.endpoints["control"]
        with caplog.at_level("WARNING", logger="vhand_live.daemon"):
            code = cli.main(["ctl", "--control", ep, "play", "--name", "asl-two-handed/book"])
        assert code == 0
        out, err = capsys.readouterr()
        reply = json.loads(out)
        assert reply["hands"] == ["right"]
        assert "left side is not played" in reply["note"]
        assert err.strip().splitlines() == [f"vhand ctl: note: {reply['note']}"]
        logged = [rec.getMessage() for rec in caplog.records if "left side" in rec.getMessage()]
        assert logged == [f"play: {reply['note']}"]
        # set_source of the same playback says so too; the log has said it already (once)
        source = "playback:asl-two-handed/book"
        with caplog.at_level("WARNING", logger="vhand_live.daemon"):
            assert cli.main(["ctl", "--control", ep, "set_source", "--source", source]) == 0
            assert cli.main(["ctl", "--control", ep, "play", "--name", "asl-two-handed/book"]) == 0
        out, err = capsys.readouterr()
        assert err.strip().splitlines() == [f"vhand ctl: note: {reply['note']}"] * 2
        again = [rec.getMessage() for rec in caplog.records if "left side" in rec.getMessage()]
        assert again == logged
        status = r.daemon.status()
        assert status["source"]["name"] == "playback:asl-two-handed/book", status["source"]
        # a one-hand gesture has nothing left out: no note
        for args in (["play", "--name", "asl-letters/C"], ["set_source", "--source", "none"]):
            assert cli.main(["ctl", "--control", ep, *args]) == 0
            out, err = capsys.readouterr()
            assert "note" not in json.loads(out) and err == ""
