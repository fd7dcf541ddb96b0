"""The interactive twin: the paper's user interface (vHand section 4) in a live window.

- :mod:`vhand_live.gui.state`      what the panels show, as plain data.
- :mod:`vhand_live.gui.actions`    every operation a widget can trigger (testable without drawing).
- :mod:`vhand_live.gui.panels`     the ImGui panels, menus and status bar; they call the actions.
- :mod:`vhand_live.gui.app`        the glfw window, the figure-1 layout and the frame loop.
- :mod:`vhand_live.gui.daemon_link` attached mode: a daemon's pose stream and control commands.

Importing this package needs no display; opening a :class:`GuiApp` does.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from vhand_live.gui.actions import GuiActions
from vhand_live.gui.state import GuiState

__all__ = ["GuiActions", "GuiApp", "GuiState"]


def __getattr__(name: str) -> Any:
    if name == "GuiApp":  # pulls in glfw, moderngl and imgui: only when a window is wanted
        return import_module("vhand_live.gui.app").GuiApp
    raise AttributeError(f"module 'vhand_live.gui' has no attribute {name!r}")
