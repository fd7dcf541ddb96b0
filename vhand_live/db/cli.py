"""Helpers shared by the ``vhand gestures``, ``vhand animations`` and ``vhand spell`` commands:
opening the database from ``--db``, reading poses from files and ``--set`` flags, tables."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from vhand_live.errors import ConfigError, DatabaseError


def add_db_argument(p: argparse.ArgumentParser) -> None:
    """``--db PATH`` (default ``$VHAND_DB`` or the user data directory's vhand.sqlite)."""
    p.add_argument(
        "--db",
        default=None,
        metavar="PATH",
        help="database file (default: $VHAND_DB, else vhand.sqlite in the user data directory)",
    )


@contextmanager
def open_db(args: argparse.Namespace) -> Iterator[Any]:
    """The database named by ``args.db``, closed afterwards."""
    from vhand_live.db.store import GestureDB

    db = GestureDB.open(args.db)
    try:
        yield db
    finally:
        db.close()


def read_json_file(path: str) -> Any:
    """JSON from a file, or from stdin for ``-``."""
    try:
        if path == "-":
            text = sys.stdin.read()
        else:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
    except OSError as exc:
        raise ConfigError(f"cannot read {path!r}: {exc.strerror}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path!r} is not valid JSON: {exc}") from None


def parse_settings(items: Sequence[str]) -> dict[str, float]:
    """``["index_mcp_flex=40", ...]`` -> ``{"index_mcp_flex": 40.0}`` (names checked later)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(
                f"--set expects DOF=DEGREES (e.g. index_mcp_flex=40), got {item!r}"
            ) from None
    return out


def table(rows: Sequence[Sequence[object]], headers: Sequence[str]) -> str:
    """A plain text table with columns padded to their widest cell."""
    cells = [[str(h) for h in headers], *[[str(c) for c in r] for r in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def first_line(text: str, width: int = 60) -> str:
    """The first line of ``text``, shortened to ``width``."""
    line = text.splitlines()[0] if text else ""
    return line if len(line) <= width else line[: width - 3] + "..."


def print_json(value: Any) -> None:
    """Machine-readable output for ``--json``."""
    print(json.dumps(value, indent=2))


def do_export(db: Any, items: Sequence[str], out: str, builtins: bool) -> dict[str, int]:
    """Write a ``vhand.gestures/1`` document of ``items`` to ``out`` (``-`` = stdout)."""
    from vhand_live.db.store import dumps_pretty

    doc = db.export_data(items, include_builtins=builtins)
    text = dumps_pretty(doc)
    if out == "-":
        sys.stdout.write(text)
    else:
        try:
            with open(out, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            raise DatabaseError(f"cannot write {out!r}: {exc.strerror}") from None
    return {
        "groups": len(doc["groups"]),
        "gestures": len(doc["gestures"]),
        "animations": len(doc["animations"]),
    }
