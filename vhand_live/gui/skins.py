"""The window's hand skins: built once, then adapted to every new hand size, never rebuilt.

Building a skin samples a distance field and meshes it (about a second per size on llvmpipe
machines, the GUI frozen meanwhile). :func:`~vhand_live.render.mesh_resize.resize_mesh` moves
the vertices of a built skin bone by bone to a new size in milliseconds with the same topology,
so the Hand menu's size change only recomputes vertex positions and normals and gives the
renderer new vertex buffers (:meth:`~vhand_live.render.Renderer.use_meshes`). The other hand
is the mirror image of the first (as :func:`~vhand_live.render.mesh.build_hand_mesh` makes it).

Every size is adapted from the first skin built (the template), not from the previous size,
so a slider moved back and forth lands on the same vertices each time. Each hand has its own
size (:meth:`HandSkins.prepare_hands`): a pair of two sizes is two adapted skins.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from vhand_live.model.pose import Hand
from vhand_live.model.skeleton import HandSize
from vhand_live.render.mesh_resize import resize_mesh

if TYPE_CHECKING:
    from vhand_live.render import Renderer
    from vhand_live.render.mesh import HandMesh


class HandSkins:
    """Keeps a renderer drawing skins of the wanted size, adapted from one template per hand.

    Parameters
    ----------
    renderer : the window's renderer (used from the UI thread only).
    adapt : ``False`` builds every new size afresh instead (the behaviour before; the
        benchmark's same-run baseline).
    """

    def __init__(self, renderer: Renderer, *, adapt: bool = True) -> None:
        self.renderer = renderer
        self.adapt = adapt
        self._templates: dict[Hand, HandMesh] = {}
        self._shown: dict[Hand, HandSize] = {}  # the sizes of the meshes given to the renderer
        self.adapted = 0  # how many times the renderer was given adapted skins

    def prepare(self, hand: Hand, size: HandSize) -> None:
        """Make the renderer's next draws of ``hand`` use a skin of ``size``."""
        self.prepare_hands({hand: size})

    def prepare_hands(self, sizes: Mapping[Hand, HandSize]) -> None:
        """Make the renderer's next draws of each hand in ``sizes`` use a skin of its size (a
        hand not named keeps the size it was last given)."""
        renderer = self.renderer
        if not sizes:
            return
        if not self.adapt:
            if len(sizes) == 1:
                renderer.set_hand_size(next(iter(sizes.values())))
            else:
                renderer.set_hand_sizes(dict(sizes))
            return
        if not self._templates:
            hand, size = next(iter(sizes.items()))
            renderer.set_hand_size(size)
            self._templates[hand] = renderer.mesh(hand)  # the one full build
            self._shown = {hand: size}
        for hand in sizes:
            if hand not in self._templates:
                self._templates[hand] = next(iter(self._templates.values())).mirrored()
        first = next(iter(sizes.values()))
        wanted = {h: sizes.get(h, self._shown.get(h, first)) for h in self._templates}
        # a recording or script may have switched the renderer's sizes behind our back
        if wanted != self._shown or any(renderer.size_of(h) != s for h, s in wanted.items()):
            renderer.use_meshes(self.mesh(h, s) for h, s in wanted.items())
            self._shown = wanted
            self.adapted += 1

    def mesh(self, hand: Hand, size: HandSize) -> HandMesh:
        """The skin of ``hand`` at ``size``, adapted from the template (plain arrays: safe to
        hand to another thread's renderer). Raises ``KeyError`` before the first build."""
        templates = self._templates
        template = templates[hand] if hand in templates else templates[_other(hand)].mirrored()
        return resize_mesh(template, size)

    def has_template(self) -> bool:
        """True once a skin was built (before that :meth:`mesh` has nothing to adapt)."""
        return bool(self._templates)


def _other(hand: Hand) -> Hand:
    return "left" if hand == "right" else "right"


__all__ = ["HandSkins"]
