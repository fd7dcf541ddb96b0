"""A contact sheet of gestures: one rendered tile per gesture, labelled, in one PNG.

Each tile is seen from camera 0's direction (the addressee's view: looking along ``-z``) with
the camera re-aimed at the hand's own centre, so a hand pointing down (P, Q) is framed as well
as one pointing up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import HandPose

# Camera distance from the hand's centre (the default rig's camera 0 is 0.4 m from its target;
# closer here so small tiles still show the fingers).
VIEW_DISTANCE_M = 0.34
VIEW_FOV_Y_DEG = 38.0


@dataclass(frozen=True)
class SheetItem:
    """One tile: a label and the pose drawn in it."""

    label: str
    pose: HandPose


def render_tiles(items: Sequence[SheetItem], tile_px: int = 200) -> list[NDArray[np.uint8]]:
    """(tile_px, tile_px, 3) RGB images, one per item, from an offscreen renderer."""
    from vhand_live.render import Renderer
    from vhand_live.render.camera import Camera

    kin = kinematics_for(None)
    tiles = []
    with Renderer.offscreen((tile_px, tile_px)) as renderer:
        for item in items:
            centre = kin.keypoints(item.pose)[0].mean(axis=0)
            cam = Camera(
                centre + np.array([0.0, 0.0, VIEW_DISTANCE_M]),
                centre,
                fov_y_deg=VIEW_FOV_Y_DEG,
                size=(tile_px, tile_px),
                id=0,
                name="sheet",
            )
            out = renderer.render(item.pose, [cam], cameras=[0])
            tiles.append(np.asarray(out[0].rgb, dtype=np.uint8))
    return tiles


def contact_sheet(
    items: Sequence[SheetItem], out: str | Path, *, columns: int = 8, tile_px: int = 200
) -> Path:
    """Render ``items`` and write the labelled sheet to ``out`` (PNG); returns the path."""
    from PIL import Image, ImageDraw

    tiles = render_tiles(items, tile_px)
    label_px = 18
    rows = (len(tiles) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * tile_px, rows * (tile_px + label_px)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, (item, tile) in enumerate(zip(items, tiles, strict=True)):
        x, y = (i % columns) * tile_px, (i // columns) * (tile_px + label_px)
        sheet.paste(Image.fromarray(tile[..., :3]), (x, y + label_px))
        draw.text((x + 4, y + 3), item.label, fill=(0, 0, 0))
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return path
