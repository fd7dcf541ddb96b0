"""Seeding of the built-in gestures and animations."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from vhand_live.db.store import GestureDB


def seed_builtins(db: GestureDB) -> None:
    """Insert the built-ins that are missing (placeholder until the data lands)."""
