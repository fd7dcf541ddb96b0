"""A contact sheet of gestures: one rendered tile per gesture, labelled, in one PNG.

Each tile is seen from camera 0's direction (the addressee's view: looking along ``-z``) with
the camera re-aimed at the hand's own centre, so a hand pointing down (P, Q) is framed as well
as one pointing up. A two-hand item is drawn with both hands in one tile, at their stored
placement (the camera aims at the middle of both hands): each hand is rendered with the same
camera and the nearer surface wins per pixel. Each hand is drawn at its stored size (an item's
``hand_sizes``; a two-hand item's hands each at its own), the camera at the same distance from
the hand whatever its size, so a small hand looks small.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.skeleton import HandSize, hand_size

if TYPE_CHECKING:
    from vhand_live.render.camera import Camera

# Camera distance from the hand's centre (the default rig's camera 0 is 0.4 m from its target;
# closer here so small tiles still show the fingers).
VIEW_DISTANCE_M = 0.34
VIEW_FOV_Y_DEG = 38.0


@dataclass(frozen=True)
class SheetItem:
    """One tile: a label, the pose drawn in it and each hand's size (a record's
    ``hand_sizes``; a hand not named, or None, is drawn at the default size)."""

    label: str
    pose: HandPose
    pair_pose: HandPose | None = None  # the left hand of a two-hand item
    hand_sizes: Mapping[Hand, HandSize] | None = None

    def size_of(self, pose: HandPose) -> HandSize:
        """The size ``pose``'s hand is drawn at."""
        sizes = self.hand_sizes or {}
        return hand_size(sizes.get(pose.hand))

    @property
    def hands(self) -> tuple[HandPose, ...]:
        """The poses drawn in this tile."""
        return (self.pose,) if self.pair_pose is None else (self.pose, self.pair_pose)


def tile_camera(item: SheetItem, tile_px: int) -> Camera:
    """The camera of ``item``'s tile: camera 0's direction, aimed at the middle of the hands;
    for two hands backed off until both fit with a margin (the forearm stubs may leave it)."""
    from vhand_live.render.camera import Camera

    points = np.concatenate([kinematics_for(item.size_of(p)).keypoints(p)[0] for p in item.hands])
    centre = points.mean(axis=0)
    distance = VIEW_DISTANCE_M
    if item.pair_pose is not None:
        half_extent = float(np.max(np.abs(points[:, :2] - centre[:2])))
        distance = max(distance, 1.25 * half_extent / np.tan(np.radians(VIEW_FOV_Y_DEG) / 2))
    return Camera(
        centre + np.array([0.0, 0.0, distance]),
        centre,
        fov_y_deg=VIEW_FOV_Y_DEG,
        size=(tile_px, tile_px),
        id=0,
        name="sheet",
    )


def render_tiles(items: Sequence[SheetItem], tile_px: int = 200) -> list[NDArray[np.uint8]]:
    """(tile_px, tile_px, 3) RGB images, one per item, from an offscreen renderer."""
    from vhand_live.render import Renderer

    tiles = []
    with Renderer.offscreen((tile_px, tile_px)) as renderer:
        for item in items:
            cam = tile_camera(item, tile_px)
            tile: NDArray[np.uint8] | None = None
            nearest: NDArray[np.float32] | None = None
            for pose in item.hands:
                # the hand's own size: adapted from the mesh already built, not built anew
                renderer.set_hand_size(item.size_of(pose), pose.hand)
                out = renderer.render(pose, [cam], cameras=[0], outputs=("rgb", "depth"))[0]
                rgb = np.asarray(out.rgb, dtype=np.uint8)
                depth = np.asarray(out.depth_m, dtype=np.float32)
                depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
                if tile is None or nearest is None:
                    tile, nearest = rgb.copy(), depth
                    continue
                closer = depth < nearest
                tile[closer] = rgb[closer]
                nearest = np.minimum(nearest, depth)
            assert tile is not None
            tiles.append(tile)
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
