"""Names in the database: ``GROUP/NAME`` keys, and what a group or gesture name may contain."""

from __future__ import annotations

import re
from typing import Final

from vhand_live.errors import DatabaseError

# Letters, digits and a few separators; no "/" (it joins GROUP/NAME) and no leading space, so a
# name survives a shell, a file name and a URL path unchanged.
_NAME_RE: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+ -]{0,63}")
NAME_RULE: Final = (
    "1-64 characters: letters, digits, '.', '_', '+', '-', space; starting with a letter or digit"
)


def check_name(kind: str, name: object) -> str:
    """Return ``name`` if it is a valid group/gesture/animation name; raise otherwise."""
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name) or name != name.rstrip():
        raise DatabaseError(f"{kind} name must be {NAME_RULE}; got {name!r}")
    return name


def split_key(key: str) -> tuple[str, str]:
    """``"GROUP/NAME"`` -> ``(group, name)``, both validated."""
    if not isinstance(key, str) or key.count("/") != 1:
        raise DatabaseError(f"expected GROUP/NAME (exactly one '/'), got {key!r}")
    group, name = key.split("/")
    return check_name("group", group), check_name("item", name)


def join_key(group: str, name: str) -> str:
    """``(group, name)`` -> ``"GROUP/NAME"``."""
    return f"{group}/{name}"
