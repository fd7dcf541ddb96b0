"""The skinned hand mesh, the nine-camera rig and the moderngl renderer.

- :mod:`vhand_live.render.camera`   cameras and the box rig; owns the OpenCV/OpenGL conventions.
- :mod:`vhand_live.render.mesh`     the procedurally built, skinned hand surface.
- :mod:`vhand_live.render.renderer` offscreen (EGL) and windowed (glfw) rendering.

The heavy modules are imported on first use, so ``import vhand_live.render.camera`` stays cheap.
"""

from __future__ import annotations

from typing import Final

from vhand_live._lazy import lazy_exports
from vhand_live.render.camera import Camera, CameraRig

# Mesa llvmpipe's raster threads, read when a renderer opens its context (GPU drivers ignore
# it): the twin ([twin] render_threads) and the dataset workers set it
RASTER_THREADS_ENV: Final = "LP_NUM_THREADS"

_HOMES = {
    "Renderer": "renderer",
    "RenderStyle": "renderer",
    "Light": "renderer",
    "Sleeve": "renderer",
    "RenderOutput": "renderer",
    "Viewport": "renderer",
    "default_layout": "renderer",
    "keypoint_visibility": "renderer",
    "HandMesh": "mesh",
    "build_hand_mesh": "mesh",
    "PART_NAMES": "mesh",
}

__all__ = [
    "PART_NAMES",
    "RASTER_THREADS_ENV",
    "Camera",
    "CameraRig",
    "HandMesh",
    "Light",
    "RenderOutput",
    "RenderStyle",
    "Renderer",
    "Sleeve",
    "Viewport",
    "build_hand_mesh",
    "default_layout",
    "keypoint_visibility",
]


__getattr__ = lazy_exports(__name__, _HOMES)
