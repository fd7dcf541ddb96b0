"""The hand renderer: one moderngl pipeline, two surfaces (offscreen EGL, glfw window).

Offscreen, every requested camera is drawn into its own tile of one framebuffer. The hands
are skinned once per pose (``shaders/skin.vert`` through transform feedback, with the ambient
occlusion), not once per camera; their skinned vertices, projected by each camera, give the
tile's rectangle the hands (and sleeves) can cover, and the GPU clears, draws, resolves and
reads only that rectangle (a scissor box). The rest of each image is filled in memory:
background colour or image, label 0, depth 0 (on llvmpipe, clearing, drawing and reading
background pixels cost as much as shading the hand; a multisampled clear four times more).
Each output is read back with one ``glReadPixels`` per rectangle, straight into its place in
the atlas-sized output image (``GL_PACK_ROW_LENGTH``): RGBA, whose alpha holds the part label
(so RGB and mask come in one read), and metric depth when asked for; the tiles are drawn
upside down so the rows come back top-down. The output images are recycled once nothing holds
an output of theirs (:class:`_OutputBlocks`): a fresh ~11 MB image for nine 640x480 views cost
more (the kernel mapping and zeroing it page by page) than the pixels read into it; a recycled
one is filled again whole, with the backgrounds, while the rasteriser still draws. (A
pixel-buffer-object path was measured too: on llvmpipe it only adds a copy, 0.9 ms against
0.4 ms for nine RGBA views; the time a read waits is the rasterisation itself.)

Two things keep a CPU rasteriser busy: each camera's draw is flushed at once, so llvmpipe's
raster threads work on camera ``k`` while this thread transforms and bins camera ``k + 1``; and
the render waits for the last tile with ``glFinish`` called through ctypes, which lets go of
Python's GIL (moderngl holds it), so other threads (a recorder's PNG encoders) run meanwhile.
On a GPU both cost nothing measurable (nine flushes a frame).

Outputs (:class:`RenderOutput`), per camera, OpenCV pixel layout (row 0 = image top):

- ``rgb`` (H, W, 3) uint8, sRGB.
- ``depth_m`` (H, W) float32: camera-frame ``z`` in metres (distance along the optical axis,
  as :meth:`Camera.project` returns it); **0.0 where there is no hand** (background).
- ``mask`` (H, W) uint8: the part label of :data:`~vhand_live.render.mesh.PART_NAMES`
  (0 = background, 1 palm, 2-16 the fifteen digit parts, 17 forearm). A render of two hands
  (``pose`` a ``{"right": ..., "left": ...}`` map) keeps these labels for the right hand and
  gives the left hand's parts ``label + LEFT_LABEL_OFFSET`` (18-34); one hand of either side is
  labelled 1-17 as before (:func:`mask_label_names`).

Two hands are two instances of one program: each its own skinned mesh (the left one the mirror
image of the right), pose and root, drawn into the same tiles with the depth test between them.
Each hand may have its own size (:meth:`Renderer.set_hand_size` with ``hand``): the first mesh
is built from its distance field, a hand of another size is that mesh adapted bone by bone
(:func:`~vhand_live.render.mesh_resize.resize_mesh`, milliseconds instead of seconds), and each
hand is skinned on its own skeleton with its own shading scale.

Windowed, :meth:`Renderer.draw` renders a camera into a rectangle of whatever framebuffer is
bound, so a GUI can lay out display areas (the paper's five windows, :func:`default_layout`)
and draw its own widgets over them with :attr:`Renderer.ctx`.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Final, Literal

import moderngl
import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError, RenderError
from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import HANDS, Hand, HandPose
from vhand_live.model.skeleton import HandSize, HandSkeleton, hand_sizes
from vhand_live.render.camera import Camera, CameraRig
from vhand_live.render.mesh import NUM_PARTS, PART_NAMES, HandMesh, build_hand_mesh

UInt8Array = NDArray[np.uint8]

FloatArray = NDArray[np.float64]
Drawing = Literal["solid", "lines", "points"]
Lighting = Literal["phong", "diffuse"]
Colors = Literal["skin", "fingers"]
OUTPUTS: Final = ("rgb", "depth", "mask")
# The skin shader's vertex inputs (the hand's and a sleeve's vertices): position, normal, the
# four bone indices and weights, part label, nail, skin-detail coordinates, palmar side.
# The skin shader's vertices (the hand's and a sleeve's) are one row of 21 floats: position,
# normal, the four bone indices and weights (read by the skinning pass, shaders/skin.vert), then
# part label, nail, skin-detail coordinates and palmar side (read by each camera's draw,
# shaders/hand.vert, beside the skinned copy).
_SKIN_PASS_LAYOUT: Final = (
    "3f 3f 4f 4f 28x",
    "in_position",
    "in_normal",
    "in_joints",
    "in_weights",
)
_DRAW_PASS_LAYOUT: Final = ("56x 1f 1f 4f 1f", "in_label", "in_nail", "in_detail", "in_palmar")
# What the skinning pass captures per vertex: world position (m), world normal, occlusion.
_SKINNED_OUTPUTS: Final = ("out_world_m", "out_world_normal", "out_occlusion")
_SKINNED_LAYOUT: Final = ("3f 3f 1f", "in_world_m", "in_world_normal", "in_occlusion")
_SKINNED_BYTES: Final = 7 * 4
_Rect = tuple[int, int, int, int]  # x, y, width, height in atlas pixels
# A hand-program variant: skin detail on, the number of lights, a bit per light with a highlight.
_Variant = tuple[bool, int, int]
DRAWINGS: Final = ("solid", "lines", "points")
LIGHTINGS: Final = ("phong", "diffuse")
COLORS: Final = ("skin", "fingers")

# A light-to-medium skin tone and nail tint, sRGB (shape choices, picked by eye).
SKIN_RGB: Final = (0.86, 0.64, 0.52)
NAIL_RGB: Final = (0.93, 0.76, 0.72)
BACKGROUND_RGB: Final = (0.93, 0.93, 0.93)
# Per-finger colours (sRGB) for the coloured hand; the three parts of a digit get three shades.
DIGIT_RGB: Final = (
    (0.90, 0.30, 0.25),  # thumb
    (0.95, 0.75, 0.20),  # index
    (0.35, 0.75, 0.30),  # middle
    (0.25, 0.55, 0.90),  # ring
    (0.65, 0.40, 0.85),  # pinky
)
PALM_RGB: Final = (0.80, 0.80, 0.78)
FOREARM_RGB: Final = (0.55, 0.55, 0.55)
# Lights fixed in the camera's OpenGL eye frame (RUB): a key from the upper left, a soft fill.
KEY_DIR: Final = (-0.35, 0.5, 0.8)
FILL_DIR: Final = (0.6, -0.15, 0.8)
MAX_LIGHTS: Final = 4
MAX_CAPSULES: Final = 24  # as in shaders/skin.vert
MSAA_SAMPLES: Final = (1, 2, 4, 8)
PRESETS: Final = ("fast", "quality")
# The bones that shade each other in the ambient-occlusion term: keypoint index pairs (the
# digits' phalanges, then the palm as four rays from the wrist to the finger bases).
OCCLUDER_BONES: Final = (
    *((1 + 4 * d + s, 2 + 4 * d + s) for d in range(5) for s in range(3)),
    (0, 5),
    (0, 9),
    (0, 13),
    (0, 17),
)
MAX_TEXTURE_PX: Final = 8192  # atlas height/width we allow (llvmpipe and GPUs support 16384)
_FLIP_Y: Final = np.diag([1.0, -1.0, 1.0, 1.0])
# Added to the left hand's part labels when two hands share a render (labels 18-34).
LEFT_LABEL_OFFSET: Final = NUM_PARTS - 1


_GL_PACK_ROW_LENGTH: Final = 0x0D02


def piece_ranges(count: int, pieces: int, multiple: int = 1) -> list[tuple[int, int]]:
    """``(first, count)`` of at most ``pieces`` consecutive parts that cover ``count`` items,
    each part but the last a whole number of ``multiple`` items (a triangle's three indices)
    and all about the same size (Renderer.set_frame_pieces)."""
    if pieces <= 1 or count <= multiple:
        return [(0, count)]
    step = -(-count // (pieces * multiple)) * multiple  # ceil(count / pieces), whole multiples
    return [(first, min(step, count - first)) for first in range(0, count, step)]


class _GLSync:
    """``glFlush`` and ``glFinish`` through ctypes, so that waiting for the rasteriser lets go of
    the GIL (and ``glPixelStorei``, which moderngl does not expose for ``GL_PACK_ROW_LENGTH``).

    moderngl keeps the GIL through every call, ``read_into`` included; a ctypes foreign call
    releases it. The functions come from the GL dispatch library (libglvnd), which forwards to
    whichever context (EGL or GLX) is current on the calling thread. Without that library the
    moderngl calls are used: the same result, only holding the GIL.
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        import ctypes
        import ctypes.util

        self._ctx = ctx
        self._flush: Any = None
        self._finish: Any = None
        self._pixel_store: Any = None
        name = ctypes.util.find_library("GL") or ctypes.util.find_library("OpenGL")
        if name is None:
            return
        try:
            # glFlush only hands work over: it keeps the GIL (PyDLL), or this thread would wait
            # for it behind a thread busy in a long C call, once per camera.
            self._flush = ctypes.PyDLL(name).glFlush
            self._finish = ctypes.CDLL(name).glFinish
        except (OSError, AttributeError):
            self._flush = self._finish = None
            return
        self._flush.restype = self._finish.restype = None
        try:
            lib = ctypes.PyDLL(name)
            pixel_store, get_integer = lib.glPixelStorei, lib.glGetIntegerv
        except AttributeError:
            return
        pixel_store.argtypes = (ctypes.c_uint, ctypes.c_int)
        pixel_store.restype = get_integer.restype = None
        get_integer.argtypes = (ctypes.c_uint, ctypes.POINTER(ctypes.c_int))
        # The library found by name reaches this context only through a dispatching libGL
        # (libglvnd); a call that misses it would leave the stride at 0 and every rectangle
        # but the first at the wrong place. So the setting is used only if it reads back.
        value = ctypes.c_int(-1)
        pixel_store(_GL_PACK_ROW_LENGTH, 7)
        get_integer(_GL_PACK_ROW_LENGTH, ctypes.byref(value))
        pixel_store(_GL_PACK_ROW_LENGTH, 0)
        if value.value == 7:
            self._pixel_store = pixel_store

    @property
    def can_set_row_length(self) -> bool:
        """Whether :meth:`pack_row_length` works (moderngl does not expose the setting)."""
        return self._pixel_store is not None

    def pack_row_length(self, pixels: int) -> None:
        """``GL_PACK_ROW_LENGTH``: the row stride, in pixels, ``glReadPixels`` writes with (0:
        the width read), so a rectangle is read straight into its place in a larger image."""
        self._pixel_store(_GL_PACK_ROW_LENGTH, pixels)

    def flush(self) -> None:
        """Start executing what was issued (llvmpipe rasterises it on its own threads)."""
        if self._flush is not None:
            self._flush()

    def finish(self) -> None:
        """Wait until everything issued has been drawn, without the GIL."""
        if self._finish is not None:
            self._finish()
        else:
            self._ctx.finish()


def _rgb(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    try:
        r, g, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be 3 numbers in [0, 1], got {value!r}") from None
    if not all(0.0 <= c <= 1.0 for c in (r, g, b)):
        raise ConfigError(f"{name} must be 3 numbers in [0, 1], got {value!r}")
    return r, g, b


def _linear(rgb: Sequence[float]) -> tuple[float, ...]:
    return tuple(c**2.2 for c in rgb)


def _unorm8(rgb: Sequence[float]) -> tuple[int, ...]:
    """An RGBA8 target's value for colour channels in [0, 1], rounded to nearest as GL stores
    a clear colour (the float is the 32-bit one GL receives)."""
    return tuple(int(np.rint(np.float32(c) * np.float32(255.0))) for c in rgb)


def _or_zeros(values: NDArray[np.float32] | None, shape: tuple[int, ...]) -> NDArray[np.float32]:
    return np.zeros(shape, np.float32) if values is None else values


def _finite3(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be 3 numbers, got {value!r}") from None
    if not all(math.isfinite(c) for c in (x, y, z)):
        raise ConfigError(f"{name} must be 3 finite numbers, got {value!r}")
    return x, y, z


@dataclass(frozen=True)
class Light:
    """A directional light fixed to the camera.

    Attributes
    ----------
    direction : toward the light in the camera's OpenGL eye frame (x right, y up, z back toward
        the viewer), normalised on construction.
    rgb : linear radiance, colour times intensity, each in [0, 100].
    specular : how much of the light shows as a highlight (0: a diffuse fill).
    """

    direction: tuple[float, float, float]
    rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    specular: float = 1.0

    def __post_init__(self) -> None:
        d = np.array(_finite3("light direction", self.direction))
        norm = float(np.linalg.norm(d))
        if norm < 1e-9:
            raise ConfigError(f"light direction must not be zero, got {self.direction!r}")
        x, y, z = (float(c) for c in d / norm)
        object.__setattr__(self, "direction", (x, y, z))
        rgb = _finite3("light rgb", self.rgb)
        if not all(0.0 <= c <= 100.0 for c in rgb):
            raise ConfigError(f"light rgb must be 3 numbers in [0, 100], got {self.rgb!r}")
        object.__setattr__(self, "rgb", rgb)
        if not (math.isfinite(self.specular) and 0.0 <= self.specular <= 10.0):
            raise ConfigError(f"light specular must be in [0, 10], got {self.specular!r}")


# The lights of every style unless one says otherwise: the key (with the highlight) and a fill.
DEFAULT_LIGHTS: Final = (
    Light(KEY_DIR, (0.75, 0.75, 0.75), 1.0),
    Light(FILL_DIR, (0.3, 0.3, 0.3), 0.0),
)


@dataclass(frozen=True)
class RenderStyle:
    """How the hand is drawn (the paper's drawing styles, lighting models and colours).

    Attributes
    ----------
    drawing : ``"solid"``, ``"lines"`` (wireframe) or ``"points"``.
    lighting : ``"phong"`` or ``"diffuse"`` (base colour with diffuse light only).
    colors : ``"skin"`` (lifelike) or ``"fingers"`` (one colour per digit, shaded per part).
    skin_rgb, background_rgb : sRGB in [0, 1].
    point_size_px : size of the points in the ``"points"`` style.
    lights : up to four :class:`Light` (default: :data:`DEFAULT_LIGHTS`).
    ambient_rgb : linear ambient light.
    samples : multisampling per pixel (1 = off, 2, 4, 8); colour is anti-aliased, part labels
        and depth stay exact (see ``shaders/resolve.frag``).
    occlusion : the per-vertex ambient-occlusion term (``shaders/skin.vert``).
    subsurface : softer skin: a per-channel wrapped diffuse.
    skin_detail : procedural joint creases, palm lines and nail beds.

    :meth:`preset` gives the two named sets: ``fast`` (the defaults: live views, GUIs) and
    ``quality`` (datasets: 4x multisampling, occlusion, subsurface, skin detail).
    """

    drawing: Drawing = "solid"
    lighting: Lighting = "phong"
    colors: Colors = "skin"
    skin_rgb: tuple[float, float, float] = SKIN_RGB
    background_rgb: tuple[float, float, float] = BACKGROUND_RGB
    point_size_px: float = 2.0
    lights: tuple[Light, ...] = DEFAULT_LIGHTS
    ambient_rgb: tuple[float, float, float] = (0.22, 0.22, 0.22)
    samples: int = 1
    occlusion: bool = False
    subsurface: bool = False
    skin_detail: bool = False

    @classmethod
    def preset(cls, name: str, **changes: Any) -> RenderStyle:
        """The ``fast`` or ``quality`` style, with any other field changed."""
        if name == "fast":
            return cls(**changes)
        if name == "quality":
            quality: dict[str, Any] = {
                "samples": 4,
                "occlusion": True,
                "subsurface": True,
                "skin_detail": True,
            }
            return cls(**{**quality, **changes})
        raise ConfigError(f"render preset must be one of {', '.join(PRESETS)}, got {name!r}")

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("drawing", self.drawing, DRAWINGS),
            ("lighting", self.lighting, LIGHTINGS),
            ("colors", self.colors, COLORS),
        ):
            if value not in allowed:
                raise ConfigError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")
        object.__setattr__(self, "skin_rgb", _rgb("skin_rgb", self.skin_rgb))
        object.__setattr__(self, "background_rgb", _rgb("background_rgb", self.background_rgb))
        if not (math.isfinite(self.point_size_px) and 1.0 <= self.point_size_px <= 64.0):
            raise ConfigError(f"point_size_px must be in [1, 64], got {self.point_size_px!r}")
        lights = tuple(self.lights)
        if not 1 <= len(lights) <= MAX_LIGHTS or not all(isinstance(x, Light) for x in lights):
            raise ConfigError(f"lights must be 1 to {MAX_LIGHTS} Light objects, got {lights!r}")
        object.__setattr__(self, "lights", lights)
        ambient = _finite3("ambient_rgb", self.ambient_rgb)
        if not all(0.0 <= c <= 100.0 for c in ambient):
            raise ConfigError(f"ambient_rgb must be 3 numbers in [0, 100], got {ambient!r}")
        object.__setattr__(self, "ambient_rgb", ambient)
        if self.samples not in MSAA_SAMPLES:
            raise ConfigError(
                f"samples must be one of {', '.join(map(str, MSAA_SAMPLES))}, got {self.samples!r}"
            )


@dataclass(frozen=True)
class Sleeve:
    """A sleeve over the forearm (an occluder for datasets): a tube around the forearm from its
    far end to ``wrist_gap_m`` short of the wrist, ``radius_scale`` times the forearm's
    radius, coloured ``srgb``. Its pixels have depth but part label 0: it is not the hand."""

    srgb: tuple[float, float, float] = (0.2, 0.3, 0.5)
    wrist_gap_m: float = 0.01
    radius_scale: float = 1.15

    def __post_init__(self) -> None:
        object.__setattr__(self, "srgb", _rgb("sleeve srgb", self.srgb))
        if not (math.isfinite(self.wrist_gap_m) and 0.0 <= self.wrist_gap_m <= 0.1):
            raise ConfigError(f"sleeve wrist_gap_m must be in [0, 0.1], got {self.wrist_gap_m!r}")
        if not (math.isfinite(self.radius_scale) and 1.0 <= self.radius_scale <= 2.0):
            raise ConfigError(f"sleeve radius_scale must be in [1, 2], got {self.radius_scale!r}")


@dataclass(frozen=True, eq=False)
class RenderOutput:
    """One camera's images (see the module docstring for units and background values)."""

    camera_id: int
    rgb: NDArray[np.uint8] | None = field(default=None, repr=False)
    depth_m: NDArray[np.float32] | None = field(default=None, repr=False)
    mask: NDArray[np.uint8] | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Viewport:
    """A display area bound to a camera: ``rect = (x, y, width, height)`` in framebuffer
    pixels with the origin at the **top-left** (as GUI toolkits measure)."""

    camera_id: int
    rect: tuple[int, int, int, int]


def default_layout(
    framebuffer_size: Sequence[int], camera_ids: Sequence[int] = (0, 1, 2, 5, 6)
) -> list[Viewport]:
    """The paper's five display areas: a large one on the left, four small ones in a 2x2 grid."""
    w, h = (int(v) for v in framebuffer_size)
    ids = list(camera_ids)
    if not 1 <= len(ids) <= 5:
        raise ConfigError(f"a layout has 1 to 5 display areas, got {len(ids)}")
    half_w, half_h = w // 2, h // 2
    rects = [
        (0, 0, half_w, h),
        (half_w, 0, w - half_w - half_w // 2, half_h),
        (half_w + half_w // 2, 0, w - half_w - half_w // 2, half_h),
        (half_w, half_h, w - half_w - half_w // 2, h - half_h),
        (half_w + half_w // 2, half_h, w - half_w - half_w // 2, h - half_h),
    ]
    return [Viewport(cid, rect) for cid, rect in zip(ids, rects, strict=False)]


def _uniform(program: moderngl.Program, name: str) -> moderngl.Uniform:
    member = program[name]
    if not isinstance(member, moderngl.Uniform):
        raise RenderError(f"shader program has no uniform {name!r}")
    return member


def _shader_source(name: str) -> str:
    return resources.files("vhand_live.render").joinpath("shaders", name).read_text("utf-8")


def _part_palette(style: RenderStyle) -> list[tuple[float, ...]]:
    palette: list[tuple[float, ...]] = [_linear(style.background_rgb), _linear(PALM_RGB)]
    for rgb in DIGIT_RGB:
        for shade in (0.75, 0.9, 1.05):
            palette.append(_linear(tuple(min(1.0, c * shade) for c in rgb)))
    palette.append(_linear(FOREARM_RGB))
    assert len(palette) == NUM_PARTS
    return palette


Hands = HandPose | Mapping[Hand, HandPose | None]
"""What the renderer draws: one pose (its ``hand`` picks the mesh) or a ``{"right": pose,
"left": pose}`` map (a side absent or None is not drawn)."""


def hand_instances(hands: Hands) -> list[tuple[Hand, HandPose]]:
    """The (side, pose) pairs a render draws, right first; each pose's ``hand`` must match its
    side in a map."""
    if isinstance(hands, HandPose):
        return [(hands.hand, hands)]
    if not isinstance(hands, Mapping):
        raise ConfigError(
            f"pose must be a HandPose or a {{right, left}} map, got {type(hands).__name__}"
        )
    unknown = sorted(str(k) for k in hands if k not in HANDS)
    if unknown:
        raise ConfigError(
            f"pose must be a HandPose or a right/left map of HandPoses, got keys {unknown}"
        )
    out: list[tuple[Hand, HandPose]] = []
    for side in HANDS:
        pose = hands.get(side)
        if pose is None:
            continue
        if not isinstance(pose, HandPose):
            raise ConfigError(f"{side} pose must be a HandPose, got {type(pose).__name__}")
        if pose.hand != side:
            raise ConfigError(f"the {side} entry holds a {pose.hand} hand's pose")
        out.append((side, pose))
    if not out:
        raise ConfigError("no hand to draw: the map holds neither a right nor a left pose")
    return out


def label_offsets(sides: Sequence[Hand]) -> dict[Hand, int]:
    """Each drawn hand's mask label offset: 0 for one hand, the left's offset for two."""
    two = len(sides) > 1
    return {side: LEFT_LABEL_OFFSET if two and side == "left" else 0 for side in sides}


def mask_label_names(sides: Sequence[Hand] = ("right",)) -> dict[int, str]:
    """Mask label value -> name for a render of ``sides`` (see the module docstring); two
    hands prefix the names with their side (``right_palm``, ``left_palm``)."""
    names: dict[int, str] = {0: PART_NAMES[0]}
    offsets = label_offsets(sides)
    for side in sides:
        for label, name in PART_NAMES.items():
            if label == 0:
                continue
            names[label + offsets[side]] = f"{side}_{name}" if len(sides) > 1 else name
    return names


@dataclass(eq=False)
class _GLMesh:
    """A skin-shader mesh on the GPU (a hand or a sleeve): its vertices, the copy that
    ``shaders/skin.vert`` skins into once per pose, and the vertex arrays that draw that copy."""

    num_vertices: int
    skin: moderngl.VertexArray  # vertices -> skinned (transform feedback)
    skinned: moderngl.Buffer  # per vertex: world position (m), world normal, occlusion
    vertices: moderngl.Buffer
    indices: moderngl.Buffer
    # the vertex arrays (triangles, points) that draw the skinned copy, per hand-program
    # variant (a vertex array belongs to one program): made on the variant's first draw
    arrays: dict[_Variant, tuple[moderngl.VertexArray, moderngl.VertexArray]] = field(
        default_factory=dict
    )
    skinned_for: tuple[Any, ...] | None = None  # the pose and occlusion switch it holds
    world_m: FloatArray | None = None  # its skinned positions read back (the tiles' hand rects)

    def skinned_world_m(self) -> FloatArray:
        """(N, 3) the skinned vertex positions, metres (read back once per pose)."""
        if self.world_m is None:
            rows = np.frombuffer(self.skinned.read(), dtype="f4").reshape(self.num_vertices, -1)
            self.world_m = rows[:, :3].astype(np.float64)
        return self.world_m

    def release(self) -> None:
        for tris, points in self.arrays.values():
            tris.release()
            points.release()
        self.arrays.clear()
        # the vertex and index buffers are the renderer's (released with its meshes)
        for obj in (self.skin, self.skinned):
            obj.release()


@dataclass(frozen=True)
class _SkinnedHand:
    """One hand of a draw, skinned: its mesh (and sleeve) and its label offset."""

    side: Hand
    mesh: _GLMesh
    sleeve: _GLMesh | None
    label_offset: int
    hand_size_m: tuple[float, float]  # the hand's length and breadth (its skin detail scale)


class _Targets:
    """What both atlases hold: framebuffers over a colour, a metric depth and a z attachment."""

    color: moderngl.Texture
    depth_m: moderngl.Texture
    zbuffer: moderngl.Renderbuffer | moderngl.Texture
    full: moderngl.Framebuffer
    color_only: moderngl.Framebuffer
    depth_only: moderngl.Framebuffer

    def release(self) -> None:
        # the framebuffers first: they hold the attachments
        for obj in (
            self.full,
            self.color_only,
            self.depth_only,
            self.color,
            self.depth_m,
            self.zbuffer,
        ):
            obj.release()


@dataclass
class _Atlas(_Targets):
    """The offscreen framebuffer holding one tile per camera."""

    size: tuple[int, int]
    color: moderngl.Texture  # RGBA8: sRGB colour, alpha = part label
    depth_m: moderngl.Texture
    zbuffer: moderngl.Renderbuffer
    full: moderngl.Framebuffer
    color_only: moderngl.Framebuffer
    depth_only: moderngl.Framebuffer


@dataclass
class _MultisampleAtlas(_Targets):
    """The multisample twin of :class:`_Atlas`, drawn into and then resolved into it."""

    size: tuple[int, int]
    samples: int
    color: moderngl.Texture
    depth_m: moderngl.Texture
    zbuffer: moderngl.Texture
    full: moderngl.Framebuffer
    color_only: moderngl.Framebuffer
    depth_only: moderngl.Framebuffer


@dataclass(eq=False)
class _OutputBlock:
    """An atlas-sized output image of a render (the RGBA one, or the metric depth), kept to be
    filled again once no output of it is alive."""

    array: NDArray[Any]
    render: int = 0  # the render it was last handed to


class _OutputBlocks:
    """The render outputs' images, recycled.

    A fresh atlas-sized image costs more than the pixels read into it: the kernel maps and
    zeroes its ~11 MB (nine 640x480 RGBA views) page by page, and the background is written
    over all of it, about 6 ms of the frame's serial part. An image comes back here only when
    nothing references it any more (every output of its render, and every view of those,
    dropped), so outputs still held are never touched; it is filled again whole (~0.4 ms for
    11 MB of memory already mapped), so nothing a caller wrote into an output it dropped can
    show in a later one.
    """

    def __init__(self, keep: int = 6) -> None:
        self._keep = keep
        self._blocks: list[_OutputBlock] = []
        self._render = 0

    def next_render(self) -> None:
        """Blocks taken from now on belong to a new render (until their outputs exist, nothing
        references them but this pool: they must not count as free within their render)."""
        self._render += 1

    def _free(self, block: _OutputBlock) -> bool:
        # the list's reference and getrefcount's argument: nothing outside holds the array
        return block.render != self._render and sys.getrefcount(block.array) == 2

    def take(self, shape: tuple[int, ...], dtype: type[np.generic], fill: int) -> _OutputBlock:
        """An image of ``shape`` (4 bytes a pixel) whose every pixel is the 32-bit word
        ``fill`` (one word a pixel: numpy fills a 4-byte pixel ~70x slower)."""
        for block in self._blocks:
            if block.array.shape == shape and block.array.dtype == dtype and self._free(block):
                block.array.view(np.uint32).fill(fill)
                block.render = self._render
                return block
        if fill == 0:
            array = np.zeros(shape, dtype)  # zero pages are mapped lazily
        else:
            array = np.empty(shape, dtype)
            array.view(np.uint32).fill(fill)
        new = _OutputBlock(array, self._render)
        if len(self._blocks) < self._keep:
            self._blocks.append(new)
        else:
            # in place of one nothing holds (of another size or kind), else not kept
            for i, block in enumerate(self._blocks):
                if self._free(block):
                    self._blocks[i] = new
                    break
        return new

    def clear(self) -> None:
        self._blocks.clear()


class Renderer:
    """Renders a posed hand from cameras; see the module docstring.

    Build one with :meth:`offscreen` (EGL, no display needed) or :meth:`windowed` (glfw).
    ``hand_size`` picks the skeleton (a preset name or :class:`HandSize`) the mesh is built on;
    :meth:`set_hand_size` with ``hand`` gives one hand a size of its own.
    """

    def __init__(
        self,
        ctx: moderngl.Context,
        window: Any = None,
        hand_size: str | HandSize | None = None,
        voxel_m: float | None = None,
    ) -> None:
        self.ctx = ctx
        self.window = window
        self._voxel_m = voxel_m
        # the hand program per variant (_hand_program), made on first use
        self._programs: dict[_Variant, moderngl.Program] = {}
        self._variant = self._variant_of(RenderStyle())
        self._program = self._hand_program(self._variant)
        self._skin_program = ctx.program(
            vertex_shader=_shader_source("skin.vert"), varyings=_SKINNED_OUTPUTS
        )
        self._background_program = ctx.program(
            vertex_shader=_shader_source("background.vert"),
            fragment_shader=_shader_source("background.frag"),
        )
        self._background_vao = ctx.vertex_array(self._background_program, [])
        self._background_textures: dict[tuple[int, int], moderngl.Texture] = {}
        # the resolve's two passes per sample count (shaders/resolve.frag), made on first use
        self._resolve_passes: dict[tuple[int, int], moderngl.VertexArray] = {}
        self._ms_atlas: _MultisampleAtlas | None = None
        self._blocks = _OutputBlocks()  # the outputs' images, recycled
        self._sleeves: dict[tuple[Hand, float, float], _GLMesh] = {}
        # test hook: draw every pixel of each tile, not only those the hands can cover
        self._draw_whole_tiles = False
        self._meshes: dict[Hand, HandMesh] = {}
        self._gl_meshes: dict[Hand, _GLMesh] = {}
        self._buffers: list[moderngl.Buffer] = []
        self._atlas: _Atlas | None = None
        self._egl = False  # set by offscreen(): the context came from EGL
        self._sync = _GLSync(ctx)
        # set_frame_pieces(): each mesh's draw and skinning pass in this many parts, with a
        # scheduling point between them (1 = in one go, as a dataset worker renders)
        self._pieces = 1
        # The style each hand-program variant's uniforms hold now.
        self._styled: dict[_Variant, RenderStyle] = {}
        # The last render()'s tiles: camera id -> (camera, tile origin x, y, the atlas rectangle
        # drawn or None), for depth_at().
        self._tiles_drawn: dict[int, tuple[Camera, int, int, _Rect | None]] = {}
        self._resolved_depth = False  # the last render's depth is in the float attachment
        self._size = HandSkeleton.from_size(hand_size).size
        # hands drawn at a size other than _size (set_hand_size with a hand)
        self._own_sizes: dict[Hand, HandSize] = {}
        # the last mesh built from a distance field: the template a hand of another size is
        # adapted from (kept while a hand's size changes)
        self._template: HandMesh | None = None
        _uniform(self._skin_program, "u_occlusion_strength").value = 0.9

    # ----- construction -----------------------------------------------------------------------
    @classmethod
    def offscreen(
        cls,
        size: Sequence[int] = (640, 480),
        hand_size: str | HandSize | None = None,
        backend: str = "egl",
        voxel_m: float | None = None,
        device_index: int | None = None,
    ) -> Renderer:
        """A headless renderer (EGL: Mesa llvmpipe without a GPU). ``size`` pre-allocates the
        framebuffer for one camera of that size; larger requests grow it. ``device_index``
        picks an EGL device (one GPU of several; default the first)."""
        extra: dict[str, Any] = {} if device_index is None else {"device_index": device_index}
        try:
            ctx = moderngl.create_standalone_context(require=330, backend=backend, **extra)  # type: ignore[arg-type]
        except Exception as exc:
            raise RenderError(
                f"could not create an offscreen OpenGL 3.3 context ({backend}): {exc}"
            ) from exc
        renderer = cls(ctx, hand_size=hand_size, voxel_m=voxel_m)
        renderer._egl = backend == "egl"
        w, h = (int(v) for v in size)
        renderer._ensure_atlas((w, h))
        return renderer

    @classmethod
    def windowed(
        cls,
        size: Sequence[int] = (1280, 720),
        title: str = "vhand-live",
        visible: bool = True,
        hand_size: str | HandSize | None = None,
        voxel_m: float | None = None,
    ) -> Renderer:
        """A renderer drawing into a new glfw window (OpenGL 3.3 core); needs a display."""
        import glfw

        if not glfw.init():
            raise RenderError("glfw could not initialise (is there a display? try Xvfb)")
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.VISIBLE, visible)
        w, h = (int(v) for v in size)
        window = glfw.create_window(w, h, title, None, None)
        if not window:
            glfw.terminate()
            raise RenderError(f"glfw could not open a {w}x{h} OpenGL 3.3 window")
        glfw.make_context_current(window)
        try:
            ctx = moderngl.create_context(require=330)
        except Exception as exc:
            glfw.destroy_window(window)
            glfw.terminate()
            raise RenderError(f"could not use the window's OpenGL context: {exc}") from exc
        return cls(ctx, window=window, hand_size=hand_size, voxel_m=voxel_m)

    # ----- state ------------------------------------------------------------------------------
    @property
    def hand_size(self) -> HandSize:
        """The renderer's hand size (every hand's, unless :attr:`hand_sizes` differ)."""
        return self._size

    @property
    def hand_sizes(self) -> dict[Hand, HandSize]:
        """Each hand's size as drawn: ``{"right": size, "left": size}``."""
        return {hand: self.size_of(hand) for hand in HANDS}

    def size_of(self, hand: Hand) -> HandSize:
        """The size ``hand`` is drawn (and skinned) at."""
        return self._own_sizes.get(hand, self._size)

    def set_hand_size(self, size: str | HandSize, hand: Hand | None = None) -> None:
        """Switch the skeleton (and mesh) the renderer draws: of every hand, or of ``hand``
        alone (the other keeps its size; its mesh is adapted from the one already built)."""
        new = HandSkeleton.from_size(size).size
        if hand is None:
            if new != self._size or self._own_sizes:
                self._release_meshes()
                self._template = None  # one size for all: built as before, from its field
                self._own_sizes.clear()
                self._size = new
            return
        if hand not in HANDS:
            raise ConfigError(f"hand must be 'right' or 'left', got {hand!r}")
        if new == self.size_of(hand):
            return
        kept = {h: m for h, m in self._meshes.items() if h != hand}
        self._release_meshes()
        self._meshes.update(kept)
        if new == self._size:
            self._own_sizes.pop(hand, None)
        else:
            self._own_sizes[hand] = new

    def set_hand_sizes(self, sizes: str | HandSize | Mapping[Hand, str | HandSize | None]) -> None:
        """Each hand's size at once: one size for both, or a ``{"right", "left"}`` map (see
        :func:`~vhand_live.model.skeleton.hand_sizes`)."""
        wanted = hand_sizes(sizes)
        if wanted["right"] != self._size and wanted["left"] != self._size:
            self.set_hand_size(wanted["right"])
        for hand in HANDS:
            self.set_hand_size(wanted[hand], hand)

    def set_frame_pieces(self, pieces: int) -> None:
        """Do a frame's work in short pieces and let the system run something else between
        them: each hand's skinning pass and each draw of a hand in ``pieces`` parts (1 = each
        in one go, the default), with ``os.sched_yield`` between the parts and between the
        frame's stages.

        For a renderer that shares a few cores with latency-critical work (the daemon's live
        twin). A CPU rasteriser (Mesa llvmpipe) draws a whole frame, 5-9 ms of one core, in
        user space without entering the kernel; a thread woken meanwhile on that core (the
        kernel worker that hands a serial port's bytes to its reader, the reader itself) was
        seen waiting for that core until the next scheduler tick (up to 4 ms at HZ=250), even
        with the renderer in the idle scheduling class. A yield is a point where it does not
        wait. The pieces cost nothing measurable on llvmpipe (README, daemon performance).
        """
        if int(pieces) < 1:
            raise ConfigError(f"pieces must be >= 1, got {pieces!r}")
        self._pieces = int(pieces)

    @property
    def frame_pieces(self) -> int:
        """The parts of each draw and skinning pass (:meth:`set_frame_pieces`)."""
        return self._pieces

    @property
    def cpu_rasteriser(self) -> bool:
        """Whether the context draws on the CPU (Mesa llvmpipe, softpipe): where a frame holds
        a core (:meth:`set_frame_pieces`); a GPU draws beside the CPU."""
        name = str(self.ctx.info.get("GL_RENDERER", "")).lower()
        return any(cpu in name for cpu in ("llvmpipe", "softpipe", "swrast"))

    def between_pieces(self) -> None:
        """A scheduling point between two pieces of a frame (set_frame_pieces), else nothing."""
        if self._pieces > 1:
            os.sched_yield()

    def use_meshes(self, meshes: Iterable[HandMesh]) -> None:
        """Draw these meshes from now on (at most one per hand) and switch to their sizes,
        without building a skin: e.g. :func:`~vhand_live.render.mesh_resize.resize_mesh`
        results, or another renderer's meshes. Only the GL buffers are made anew (on the next
        draw, a copy of the vertex data); a hand not given is adapted from them on first use.
        Meshes of one size set the renderer's size; a right and a left of two sizes each give
        their hand its own.
        """
        given = list(meshes)
        hands = [m.hand for m in given]
        if len(set(hands)) != len(hands):
            raise ConfigError(f"one mesh per hand, got hands {hands}")
        sizes = {m.size for m in given}
        self._release_meshes()
        if sizes:
            size = (
                sizes.pop() if len(sizes) == 1 else next(m.size for m in given if m.hand == "right")
            )
            self._own_sizes = {m.hand: m.size for m in given if m.size != size}
            # the shading's bone radii and the skin detail scale follow each hand's size
            # (``_use_hand`` loads them per hand before its draw)
            self._size = size
        self._meshes.update({m.hand: m for m in given})
        if given:
            self._template = given[0]

    def mesh(self, hand: Hand = "right") -> HandMesh:
        """The mesh drawn for ``hand`` at its size: built on first use, or adapted from a mesh
        already built (the other hand's mirror image, resized if its size differs)."""
        if hand not in self._meshes:
            size = self.size_of(hand)
            template = next(iter(self._meshes.values()), self._template)
            if template is None:
                mesh = build_hand_mesh(size, hand=hand, voxel_m=self._voxel_m)
                self._template = mesh
            else:
                # build_hand_mesh's left hand is its right one mirrored: so is this
                mesh = template if template.hand == hand else template.mirrored()
                if mesh.size != size:
                    from vhand_live.render.mesh_resize import resize_mesh

                    mesh = resize_mesh(mesh, size)
            self._meshes[hand] = mesh
        return self._meshes[hand]

    def _gl_mesh(self, hand: Hand) -> _GLMesh:
        if hand not in self._gl_meshes:
            mesh = self.mesh(hand)
            data = np.concatenate(
                [
                    mesh.vertices_m,
                    mesh.normals,
                    mesh.joints,
                    mesh.weights,
                    mesh.part_label[:, None],
                    mesh.nail[:, None],
                    _or_zeros(mesh.detail, (mesh.num_vertices, 4)),
                    _or_zeros(mesh.palmar, (mesh.num_vertices,))[:, None],
                ],
                axis=1,
            )
            self._gl_meshes[hand] = self._upload_skin(data, mesh.faces)
        return self._gl_meshes[hand]

    def _release_meshes(self) -> None:
        for gl_mesh in (*self._gl_meshes.values(), *self._sleeves.values()):
            gl_mesh.release()
        self._sleeves.clear()
        for buf in self._buffers:
            buf.release()
        self._gl_meshes.clear()
        self._buffers.clear()
        self._meshes.clear()

    @staticmethod
    def _variant_of(style: RenderStyle) -> _Variant:
        specular = sum(1 << i for i, light in enumerate(style.lights) if light.specular > 0.0)
        return (style.skin_detail, len(style.lights), specular)

    def _hand_program(self, variant: _Variant) -> moderngl.Program:
        """The hand program of a variant: the skin detail compiled in or out, the lights'
        loop of a fixed length, the highlight computed only for the lights that have one.

        On llvmpipe both sides of a branch run for every fragment (masked), even on a uniform
        that is the same for all: a ``u_skin_detail`` switch made every ``fast`` fragment pay
        for the creases and palm lines it did not show, and a fill light for the highlight it
        has not, together ~30 % of a ``fast`` frame's CPU. Compiled as constants, the other
        operations are the same ones, so the images are the same bytes.
        """
        program = self._programs.get(variant)
        if program is not None:
            return program
        skin_detail, num_lights, specular = variant
        version, rest = _shader_source("hand.frag").split("\n", 1)
        fragment = (
            f"{version}\n#define SKIN_DETAIL {int(skin_detail)}\n"
            f"#define NUM_LIGHTS {num_lights}\n#define SPECULAR_LIGHTS {specular}\n{rest}"
        )
        program = self.ctx.program(
            vertex_shader=_shader_source("hand.vert"), fragment_shader=fragment
        )
        _uniform(program, "u_nail_color").value = _linear(NAIL_RGB)
        _uniform(program, "u_flat_color_on").value = 0
        if specular:  # without a highlight these are compiled out
            _uniform(program, "u_specular").value = 0.06
            _uniform(program, "u_shininess").value = 18.0
        self._programs[variant] = program
        return program

    def _mesh_arrays(self, mesh: _GLMesh) -> tuple[moderngl.VertexArray, moderngl.VertexArray]:
        """The mesh's triangle and point vertex arrays for the hand program in use."""
        arrays = mesh.arrays.get(self._variant)
        if arrays is None:
            prog = self._program
            # an input the variant does not read is compiled out: skip its bytes instead
            fmt, *names = _DRAW_PASS_LAYOUT
            kept, parts = [], []
            for part, name in zip(fmt.split(), [None, *names], strict=True):
                if name is None or name in prog:
                    parts.append(part)
                    kept += [name] if name else []
                else:
                    parts.append(f"{4 * int(part[:-1] or 1)}x")
            layout = [(mesh.skinned, *_SKINNED_LAYOUT), (mesh.vertices, " ".join(parts), *kept)]
            arrays = (
                self.ctx.vertex_array(prog, layout, index_buffer=mesh.indices),
                self.ctx.vertex_array(prog, layout),
            )
            mesh.arrays[self._variant] = arrays
        return arrays

    @staticmethod
    def _capsule_radii(size: HandSize) -> FloatArray:
        """The occluder capsules' radii of a hand of ``size``: a bone shades its neighbours as
        a capsule of its radius; the palm as four rays of a fifth of its breadth each
        (together about its thickness)."""
        sk = HandSkeleton.from_size(size)
        radii = [float(sk.thickness_m[d][s]) / 2.0 for d in range(5) for s in range(3)]
        radii += [0.1 * size.breadth_mm / 1000.0] * 4
        return np.array(radii)

    def _set_style(self, style: RenderStyle) -> None:
        self._variant = self._variant_of(style)
        self._program = prog = self._hand_program(self._variant)
        if self._styled.get(self._variant) == style:
            return
        self._styled[self._variant] = style
        _uniform(prog, "u_lighting").value = LIGHTINGS.index(style.lighting)
        _uniform(prog, "u_use_part_colors").value = int(style.colors == "fingers")
        _uniform(prog, "u_skin_color").value = _linear(style.skin_rgb)
        _uniform(prog, "u_part_colors").write(np.array(_part_palette(style), dtype="f4").tobytes())
        _uniform(prog, "u_point_size").value = float(style.point_size_px)
        lights = style.lights
        for name, values, pad in (
            ("u_light_dir", [x.direction for x in lights], (0.0, 0.0, 1.0)),
            ("u_light_rgb", [x.rgb for x in lights], (0.0, 0.0, 0.0)),
            ("u_light_spec", [x.specular for x in lights], 0.0),
        ):
            if name not in prog:
                continue  # no light has a highlight: the variant reads no u_light_spec
            # the program keeps the entries its loop reads (all four, or only the lights')
            length = _uniform(prog, name).array_length
            rows = (values + [pad] * MAX_LIGHTS)[:length]
            _uniform(prog, name).write(np.array(rows, dtype="f4").tobytes())
        _uniform(prog, "u_ambient_rgb").value = style.ambient_rgb
        _uniform(prog, "u_subsurface").value = int(style.subsurface)

    def _load_skin_uniforms(self, pose: HandPose, index: int, occlusion: bool) -> None:
        """The skinning pass's uniforms for pose ``index`` of ``pose``: the bones' dual
        quaternions and the occluder capsules."""
        size = self.size_of(pose.hand)
        frames = kinematics_for(size).frames(pose[index])
        self.between_pieces()
        dq = self.mesh(pose.hand).skinning_dual_quaternions(frames).astype("f4")
        prog = self._skin_program
        _uniform(prog, "u_dq_real").write(np.ascontiguousarray(dq[:, :4]).tobytes())
        _uniform(prog, "u_dq_dual").write(np.ascontiguousarray(dq[:, 4:]).tobytes())
        keypoints_m = frames.keypoints_m[0]
        bones = np.array(OCCLUDER_BONES)
        ends_a = np.zeros((MAX_CAPSULES, 4), dtype="f4")
        ends_b = np.zeros((MAX_CAPSULES, 3), dtype="f4")
        ends_a[: len(bones), :3] = keypoints_m[bones[:, 0]]
        ends_a[: len(bones), 3] = self._capsule_radii(size)
        ends_b[: len(bones)] = keypoints_m[bones[:, 1]]
        _uniform(prog, "u_capsule_a").write(ends_a.tobytes())
        _uniform(prog, "u_capsule_b").write(ends_b.tobytes())
        _uniform(prog, "u_num_capsules").value = len(OCCLUDER_BONES) if occlusion else 0

    def _skin_hands(
        self, pose: Hands, index: int, style: RenderStyle, sleeve: Sleeve | None = None
    ) -> list[_SkinnedHand]:
        """Each hand to draw (and its sleeve), skinned once per pose: a GUI draws one pose into
        several display areas, a render into several tiles, all from one skinned copy."""
        instances = hand_instances(pose)
        offsets = label_offsets([side for side, _ in instances])
        skinned = []
        for side, hand_pose in instances:
            if not 0 <= index < len(hand_pose):
                raise ConfigError(
                    f"pose index {index} out of range for a batch of {len(hand_pose)}"
                )
            key = (
                np.concatenate(
                    [
                        hand_pose.angles_deg[index],
                        hand_pose.root_position_m[index],
                        hand_pose.root_quaternion_wxyz[index],
                    ]
                ).tobytes(),
                style.occlusion,
            )
            mesh = self._gl_mesh(side)
            sleeve_mesh = self._sleeve_mesh(side, sleeve) if sleeve is not None else None
            stale = [m for m in (mesh, sleeve_mesh) if m is not None and m.skinned_for != key]
            if stale:
                if self.window is None and self._atlas is not None:
                    # a draw needs a complete framebuffer bound, even one that rasterises
                    # nothing (an EGL context without a surface has none of its own)
                    self._atlas.color_only.use()
                self._load_skin_uniforms(hand_pose, index, style.occlusion)
                for m in stale:
                    for first, count in piece_ranges(m.num_vertices, self._pieces):
                        self.between_pieces()
                        m.skin.transform(
                            m.skinned,
                            moderngl.POINTS,
                            vertices=count,
                            first=first,
                            buffer_offset=first * _SKINNED_BYTES,
                        )
                    m.skinned_for, m.world_m = key, None
            skinned.append(
                _SkinnedHand(side, mesh, sleeve_mesh, offsets[side], _size_m(self.size_of(side)))
            )
        return skinned

    def _use_hand(self, hand: _SkinnedHand) -> None:
        """Load one hand's shading uniforms."""
        if "u_hand_size_m" in self._program:  # only the skin detail reads it
            _uniform(self._program, "u_hand_size_m").value = hand.hand_size_m
        _uniform(self._program, "u_label_offset").value = hand.label_offset

    def _draw_mesh(
        self,
        mesh: _GLMesh,
        camera: Camera,
        style: RenderStyle,
        flip_y: bool,
    ) -> None:
        proj = camera.projection_gl
        if flip_y:
            proj = _FLIP_Y @ proj
        _uniform(self._program, "u_view").write(camera.modelview_gl.T.astype("f4").tobytes())
        _uniform(self._program, "u_projection").write(proj.T.astype("f4").tobytes())
        ctx = self.ctx
        ctx.front_face = "cw" if flip_y else "ccw"
        tris, points = self._mesh_arrays(mesh)
        if style.drawing == "solid":
            ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            ctx.wireframe = False
            self._render_in_pieces(tris, moderngl.TRIANGLES, 3)
        elif style.drawing == "lines":
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)
            ctx.wireframe = True
            self._render_in_pieces(tris, moderngl.TRIANGLES, 3)
            ctx.wireframe = False
        else:
            ctx.enable(moderngl.DEPTH_TEST | moderngl.PROGRAM_POINT_SIZE)
            ctx.disable(moderngl.CULL_FACE)
            self._render_in_pieces(points, moderngl.POINTS, 1)

    def _render_in_pieces(self, vao: moderngl.VertexArray, mode: int, per_primitive: int) -> None:
        """``vao.render(mode)``, in :attr:`_pieces` parts: each part is flushed (llvmpipe
        without raster threads rasterises it then, on this thread) before the scheduling point
        that follows it."""
        pieces = piece_ranges(vao.vertices, self._pieces, per_primitive)
        if len(pieces) == 1:
            vao.render(mode)
            return
        for first, count in pieces:
            vao.render(mode, vertices=count, first=first)
            self._sync.flush()
            self.between_pieces()

    # ----- offscreen --------------------------------------------------------------------------
    def _ensure_atlas(self, size: tuple[int, int]) -> _Atlas:
        if self._atlas is not None and self._atlas.size == size:
            return self._atlas
        if self._atlas is not None:
            self._atlas.release()
        ctx = self.ctx
        color = ctx.texture(size, 4, dtype="f1")
        depth_m = ctx.texture(size, 1, dtype="f4")
        zbuffer = ctx.depth_renderbuffer(size)
        self._atlas = _Atlas(
            size,
            color,
            depth_m,
            zbuffer,
            ctx.framebuffer([color, depth_m], zbuffer),
            ctx.framebuffer([color], zbuffer),
            ctx.framebuffer([depth_m]),
        )
        return self._atlas

    @staticmethod
    def _tiles(sizes: Sequence[tuple[int, int]]) -> tuple[tuple[int, int], list[tuple[int, int]]]:
        """Atlas size and each tile's (x, y) origin: one column, more when it gets too tall."""
        tile_w = max(w for w, _ in sizes)
        tile_h = max(h for _, h in sizes)
        per_column = max(1, MAX_TEXTURE_PX // tile_h)
        columns = math.ceil(len(sizes) / per_column)
        rows = min(len(sizes), per_column)
        origins = [
            ((i // per_column) * tile_w, (i % per_column) * tile_h) for i in range(len(sizes))
        ]
        if columns * tile_w > MAX_TEXTURE_PX:
            raise RenderError(
                f"{len(sizes)} images of up to {tile_w}x{tile_h} do not fit one "
                f"{MAX_TEXTURE_PX}px framebuffer; render fewer cameras per call"
            )
        return (columns * tile_w, rows * tile_h), origins

    def render(
        self,
        pose: Hands,
        rig: CameraRig | Sequence[Camera],
        cameras: Iterable[int] | None = None,
        style: RenderStyle | None = None,
        outputs: Sequence[str] = ("rgb",),
        index: int = 0,
        backgrounds: Mapping[int, UInt8Array] | None = None,
        sleeve: Sleeve | None = None,
    ) -> dict[int, RenderOutput]:
        """Render pose ``index`` of ``pose`` from some cameras of ``rig``.

        Parameters
        ----------
        pose : the hand pose (its ``hand`` picks the right or left mesh), or a
            ``{"right": pose, "left": pose}`` map of two hands drawn together.
        rig : a :class:`CameraRig` or a list of cameras.
        cameras : camera ids to render (default: all of the rig).
        style : drawing style, lighting and colours.
        outputs : any of ``"rgb"``, ``"depth"``, ``"mask"``.
        backgrounds : camera id -> (H, W, 3) uint8 sRGB image behind the hand (row 0 = top),
            the camera's size; cameras without one get ``style.background_rgb``. Background
            pixels keep label 0 and depth 0.
        sleeve : a :class:`Sleeve` drawn over the forearm.

        Returns
        -------
        ``{camera id: RenderOutput}``; new array objects each call, never memory an output
        still held uses (their memory may be a dropped output's, filled again whole): views
        into one atlas-sized block per output (``rgb`` and ``mask`` are views of one RGBA
        block, the mask its alpha; ``np.ascontiguousarray`` them if a library needs packed
        pixels). A block is filled again by a later render once every output
        (and every view) of it is dropped.
        """
        style = style or RenderStyle()
        wanted = tuple(outputs)
        bad = [o for o in wanted if o not in OUTPUTS]
        if bad or not wanted:
            raise ConfigError(
                f"outputs must be a non-empty subset of {', '.join(OUTPUTS)}, got {list(wanted)}"
            )
        cams = list(rig)
        if cameras is None:
            chosen = cams
        else:
            by_id = {c.id: c for c in cams}
            chosen = []
            for cid in cameras:
                if cid not in by_id:
                    raise ConfigError(f"no camera with id {cid!r}; the rig has {sorted(by_id)}")
                chosen.append(by_id[cid])
        if not chosen:
            raise ConfigError("no cameras to render")
        images = self._check_backgrounds(backgrounds, chosen)
        hands = self._skin_hands(pose, index, style, sleeve)
        self._set_style(style)
        atlas_size, origins = self._tiles([c.size for c in chosen])
        atlas = self._ensure_atlas_at_least(atlas_size)
        self.between_pieces()
        rects = self._hand_rects(hands, chosen, origins, style)
        self.between_pieces()
        draw_into: _Atlas | _MultisampleAtlas = atlas
        if style.samples > 1:
            draw_into = self._ensure_multisample_atlas(atlas.size, style.samples)
        # the fragment shader's depth write costs time: skip it when not wanted (multisampling
        # needs it: the resolve tells hand from background by it)
        with_depth = "depth" in wanted or style.samples > 1
        target = draw_into.full if with_depth else draw_into.color_only
        _uniform(self._program, "u_label_in_alpha").value = 1
        # one framebuffer for the whole frame: on llvmpipe every switch (a clear through another
        # one) ends a batch of work, and the thread waits when too many are queued
        target.use()
        for cam, (x, y), rect in zip(chosen, origins, rects, strict=True):
            if rect is None:
                continue  # no hand in this view: its images are the background alone
            target.viewport = (x, y, *cam.size)
            target.scissor = rect
            self._draw_background(
                images.get(cam.id), style.background_rgb, (rect[0] - x, rect[1] - y, *rect[2:])
            )
            if self._pieces > 1:  # the rectangle's clear and background are a piece too
                self._sync.flush()
                self.between_pieces()
            # the hands need no scissor: they lie inside the rectangle by its construction
            target.scissor = None  # type: ignore[assignment]
            for hand in hands:
                self._use_hand(hand)
                self._draw_mesh(hand.mesh, cam, style, flip_y=True)
                if hand.sleeve is not None and sleeve is not None:
                    self._draw_sleeve(hand.sleeve, sleeve)
            self._sync.flush()
        # the images' backgrounds are laid while the rasteriser still draws
        rgba, depth = self._output_blocks(atlas_size, chosen, origins, wanted, style, images)
        if isinstance(draw_into, _MultisampleAtlas):
            # the resolve reads what the draws write: binding those textures waits for the
            # draws inside moderngl, holding the GIL; this wait lets go of it
            self._sync.finish()
            self._resolve(draw_into, atlas, [r for r in rects if r is not None])
        self._tiles_drawn = {
            c.id: (c, x, y, rect) for c, (x, y), rect in zip(chosen, origins, rects, strict=True)
        }
        self._resolved_depth = isinstance(draw_into, _MultisampleAtlas)
        self._sync.finish()
        self.between_pieces()
        return self._read(atlas, chosen, origins, rects, wanted, rgba, depth)

    @staticmethod
    def _check_backgrounds(
        backgrounds: Mapping[int, UInt8Array] | None, cams: Sequence[Camera]
    ) -> dict[int, UInt8Array]:
        if not backgrounds:
            return {}
        by_id = {c.id: c for c in cams}
        out: dict[int, UInt8Array] = {}
        for cid, image in backgrounds.items():
            if cid not in by_id:
                continue
            w, h = by_id[cid].size
            arr = np.asarray(image)
            if arr.dtype != np.uint8 or arr.shape != (h, w, 3):
                raise ConfigError(
                    f"background of camera {cid} must be a ({h}, {w}, 3) uint8 image, "
                    f"got {arr.shape} {arr.dtype}"
                )
            out[cid] = np.ascontiguousarray(arr)
        return out

    def _draw_background(
        self, image: UInt8Array | None, rgb: tuple[float, float, float], rect: _Rect
    ) -> None:
        """Reset the bound framebuffer inside the scissor box ``rect`` (x, y, w, h in image
        pixels, row 0 on top): ``image`` there (only that part of it is uploaded), or ``rgb``,
        label 0, depth 0, and the z-buffer at the far plane (``shaders/background.frag``)."""
        prog = self._background_program
        if image is not None:
            h, w = image.shape[:2]
            tex = self._background_textures.get((w, h))
            if tex is None:
                tex = self.ctx.texture((w, h), 3, dtype="f1")
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
                self._background_textures[(w, h)] = tex
            # texture row r holds image row r, so the rectangle is the same in both
            x0, y0, rw, rh = rect
            tex.write(
                np.ascontiguousarray(image[y0 : y0 + rh, x0 : x0 + rw]).tobytes(), viewport=rect
            )
            tex.use(0)
            _uniform(prog, "u_image").value = 0
        _uniform(prog, "u_use_image").value = int(image is not None)
        _uniform(prog, "u_rgb").value = rgb
        _uniform(prog, "u_flip").value = 1
        ctx = self.ctx
        ctx.disable(moderngl.CULL_FACE)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "1"  # always: the far-plane triangle overwrites the old depth
        self._background_vao.render(moderngl.TRIANGLES, vertices=3)
        ctx.depth_func = "<"

    def _upload_skin(self, data: FloatArray, faces: NDArray[Any]) -> _GLMesh:
        """A skin-shader mesh (the hand's and a sleeve's vertices share one layout) on the GPU:
        its vertex and index buffers, the buffer its skinned copy goes to, and the vertex
        arrays of both passes; released with the meshes."""
        ctx = self.ctx
        vbo = ctx.buffer(np.ascontiguousarray(data, dtype="f4").tobytes())
        ibo = ctx.buffer(np.ascontiguousarray(faces, dtype="i4").tobytes())
        self._buffers += [vbo, ibo]
        n = len(data)
        skinned = ctx.buffer(reserve=n * _SKINNED_BYTES)
        skin = ctx.vertex_array(self._skin_program, [(vbo, *_SKIN_PASS_LAYOUT)])
        return _GLMesh(n, skin, skinned, vbo, ibo)

    def _sleeve_mesh(self, hand: Hand, sleeve: Sleeve) -> _GLMesh:
        key = (hand, sleeve.wrist_gap_m, sleeve.radius_scale)
        cached = self._sleeves.get(key)
        if cached is not None:
            return cached
        mesh = self.mesh(hand)
        data, faces = _sleeve_geometry(mesh, HandSkeleton.from_size(self.size_of(hand)), sleeve)
        self._sleeves[key] = self._upload_skin(data, faces)
        return self._sleeves[key]

    def _draw_sleeve(self, mesh: _GLMesh, sleeve: Sleeve) -> None:
        prog = self._program
        _uniform(prog, "u_flat_color_on").value = 1
        _uniform(prog, "u_flat_color").value = _linear(sleeve.srgb)
        # both sides: the inside of the tube shows past its open end
        self.ctx.disable(moderngl.CULL_FACE)
        self._render_in_pieces(self._mesh_arrays(mesh)[0], moderngl.TRIANGLES, 3)
        _uniform(prog, "u_flat_color_on").value = 0

    def _ensure_multisample_atlas(self, size: tuple[int, int], samples: int) -> _MultisampleAtlas:
        ms = self._ms_atlas
        if ms is not None and ms.size == size and ms.samples == samples:
            return ms
        if ms is not None:
            ms.release()
        ctx = self.ctx
        color = ctx.texture(size, 4, dtype="f1", samples=samples)
        depth_m = ctx.texture(size, 1, dtype="f4", samples=samples)
        zbuffer = ctx.depth_texture(size, samples=samples)
        self._ms_atlas = _MultisampleAtlas(
            size,
            samples,
            color,
            depth_m,
            zbuffer,
            ctx.framebuffer([color, depth_m], zbuffer),
            ctx.framebuffer([color], zbuffer),
            ctx.framebuffer([depth_m]),
        )
        return self._ms_atlas

    def _hand_rects(
        self,
        hands: Sequence[_SkinnedHand],
        cams: Sequence[Camera],
        origins: Sequence[tuple[int, int]],
        style: RenderStyle,
    ) -> list[_Rect | None]:
        """Per tile, the atlas rectangle the hands (and sleeves) can cover, padded, or None
        when they cover none of it: outside it every pixel (every sample) is the background's,
        so the GPU clears, draws, resolves and reads only these, and the rest of each image
        is filled in memory (on a CPU rasteriser, clearing and drawing background pixels cost
        about as much as shading the hand).

        The points are the skinned vertices the draws use (read back from the skinning pass);
        a camera that has any of them behind it gets its whole tile.
        """
        if self._draw_whole_tiles:
            return [(x, y, *cam.size) for cam, (x, y) in zip(cams, origins, strict=True)]
        points = []
        for hand in hands:
            points.append(hand.mesh.skinned_world_m())
            if hand.sleeve is not None:
                points.append(hand.sleeve.skinned_world_m())
        world = np.concatenate(points)
        # a sample lies within a pixel of a covered pixel's centre; points are point_size wide
        pad = 2 + (math.ceil(style.point_size_px / 2.0) if style.drawing == "points" else 0)
        # every camera at once (Camera.project per camera cost ~0.5 ms each, before the first
        # draw, while the rasteriser waits): rows 3k, 3k + 1, 3k + 2 are camera k's frame x,
        # y, z of every point (points along the rows: numpy's loops run long)
        rotations = np.concatenate([c.camera_from_world[:3, :3] for c in cams])
        offsets = np.concatenate([c.camera_from_world[:3, 3] for c in cams])
        in_cams = rotations @ world.T
        in_cams += offsets[:, None]
        in_cams = in_cams.reshape(len(cams), 3, -1)
        z = in_cams[:, 2]
        behind = np.any(z <= 0.0, axis=1)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xy = in_cams[:, :2] / z[:, None]  # (cameras, 2, N)
        finite = np.all(np.isfinite(xy), axis=(1, 2))
        xy_lo, xy_hi = xy.min(axis=2), xy.max(axis=2)  # (cameras, 2)
        rects: list[_Rect | None] = []
        for k, (cam, (x, y)) in enumerate(zip(cams, origins, strict=True)):
            w, h = cam.size
            if behind[k] or not finite[k]:
                rects.append((x, y, w, h))
                continue
            # OpenCV pixel (u, v) is tile pixel (u, v): tiles are drawn flipped, row 0 on top;
            # the focal length is positive, so the extremes of x / z give those of u
            f = cam.focal_px
            cx, cy = cam.principal_px
            lo = np.floor(f * xy_lo[k] + (cx, cy)).astype(int) - pad
            hi = np.ceil(f * xy_hi[k] + (cx, cy)).astype(int) + pad + 1
            x0, y0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
            x1, y1 = min(int(hi[0]), w), min(int(hi[1]), h)
            rects.append((x + x0, y + y0, x1 - x0, y1 - y0) if x1 > x0 and y1 > y0 else None)
        return rects

    def _resolve(self, ms: _MultisampleAtlas, atlas: _Atlas, rects: Sequence[_Rect]) -> None:
        """Average the colour samples, keep the nearest sample's label and depth
        (``shaders/resolve.frag``), into the single-sample atlas the reads come from, inside
        ``rects`` (the rest of each image is the background's)."""
        ms.color.use(0)
        ms.depth_m.use(1)
        atlas.full.use()
        ctx = self.ctx
        ctx.disable(moderngl.CULL_FACE)
        # pass 1 writes every pixel and marks in the z-buffer those whose samples differ;
        # pass 2, the full resolve, is shaded only where a mark lets it through
        ctx.enable(moderngl.DEPTH_TEST)
        for resolve_pass, depth_func in ((1, "1"), (2, "<")):
            ctx.depth_func = depth_func
            vao = self._resolve_pass(ms.samples, resolve_pass)
            for rect in rects:
                atlas.full.viewport = rect
                vao.render(moderngl.TRIANGLES, vertices=3)
        ctx.disable(moderngl.DEPTH_TEST)
        self._sync.flush()

    def _resolve_pass(self, samples: int, resolve_pass: int) -> moderngl.VertexArray:
        """The vertex array (no vertices: a full-viewport triangle) of one resolve pass."""
        vao = self._resolve_passes.get((samples, resolve_pass))
        if vao is None:
            version, rest = _shader_source("resolve.frag").split("\n", 1)
            program = self.ctx.program(
                vertex_shader=_shader_source("resolve.vert"),
                fragment_shader=f"{version}\n#define SAMPLES {samples}\n"
                f"#define PASS {resolve_pass}\n{rest}",
            )
            _uniform(program, "u_color").value = 0
            _uniform(program, "u_depth_m").value = 1
            vao = self.ctx.vertex_array(program, [])
            self._resolve_passes[(samples, resolve_pass)] = vao
        return vao

    def depth_at(
        self, camera_id: int, cols: NDArray[np.integer], rows: NDArray[np.integer]
    ) -> NDArray[np.float32]:
        """Depth of the last :meth:`render` at some pixels of one camera, as ``depth_m`` gives it
        (camera-frame ``z``, metres; 0 where there is no hand), from the depth buffer.

        For a few pixels (the keypoints' visibility) this spares a render its full-image depth
        output. The 24-bit depth buffer resolves about 1 um at half a metre (znear 5 cm).

        Parameters
        ----------
        camera_id : a camera of the last :meth:`render`.
        cols, rows : (K,) integer pixel coordinates inside the image (OpenCV: row 0 = top).
        """
        if camera_id not in self._tiles_drawn or self._atlas is None:
            raise ConfigError(f"camera {camera_id!r} was not in the last render")
        cam, x, y, rect = self._tiles_drawn[camera_id]
        cols = np.asarray(cols, np.int64).reshape(-1)
        rows = np.asarray(rows, np.int64).reshape(-1)
        w, h = cam.size
        if cols.shape != rows.shape or np.any((cols < 0) | (cols >= w) | (rows < 0) | (rows >= h)):
            raise ConfigError(f"pixels must be (K,) columns and rows inside {w}x{h}")
        out = np.zeros(cols.shape, np.float32)
        if rect is None:
            return out
        # only the hands' rectangle was drawn this time (outside it the buffers hold older
        # frames); tiles are drawn upside down: image row r is framebuffer row y + r
        inside = (
            (cols >= rect[0] - x)
            & (cols < rect[0] - x + rect[2])
            & (rows >= rect[1] - y)
            & (rows < rect[1] - y + rect[3])
        )
        if not inside.any():
            return out
        cols, rows = cols[inside], rows[inside]
        c0, r0 = int(cols.min()), int(rows.min())
        bw, bh = int(cols.max()) - c0 + 1, int(rows.max()) - r0 + 1
        window = np.empty((bh, bw), np.float32)
        if self._resolved_depth:
            # after multisampling the resolve wrote the metric depth of each pixel's sample
            self._atlas.full.read_into(
                window, viewport=(x + c0, y + r0, bw, bh), components=1, attachment=1, dtype="f4"
            )
            out[inside] = window[rows - r0, cols - c0]
            return out
        self._atlas.color_only.read_into(
            window, viewport=(x + c0, y + r0, bw, bh), components=1, attachment=-1, dtype="f4"
        )
        d = window[rows - r0, cols - c0].astype(np.float64)
        proj = cam.projection_gl
        hit = d < 1.0
        # window depth -> NDC z -> eye distance, inverting the projection's third row
        seen = np.zeros(d.shape, np.float32)
        seen[hit] = proj[2, 3] / ((2.0 * d[hit] - 1.0) + proj[2, 2])
        out[inside] = seen
        return out

    def _ensure_atlas_at_least(self, size: tuple[int, int]) -> _Atlas:
        if (
            self._atlas is not None
            and self._atlas.size[0] >= size[0]
            and self._atlas.size[1] >= size[1]
        ):
            return self._atlas
        current = self._atlas.size if self._atlas is not None else (0, 0)
        return self._ensure_atlas((max(size[0], current[0]), max(size[1], current[1])))

    def _output_blocks(
        self,
        used: tuple[int, int],
        cams: Sequence[Camera],
        origins: Sequence[tuple[int, int]],
        wanted: Sequence[str],
        style: RenderStyle,
        images: Mapping[int, UInt8Array],
    ) -> tuple[_OutputBlock | None, _OutputBlock | None]:
        """The RGBA (colour and mask) and depth images the atlas is read into, each already
        its background (colour or image, label 0, depth 0); done while the rasteriser draws."""
        aw, ah = used
        rgba = depth = None
        self._blocks.next_render()
        if "rgb" in wanted or "mask" in wanted:
            pixel = np.array((*_unorm8(style.background_rgb), 0), dtype=np.uint8)
            rgba = self._blocks.take((ah, aw, 4), np.uint8, int(pixel.view(np.uint32)[0]))
            if images:
                from vhand_live.recorder.pixel_packing import rgb_into_rgba

                for cam, (x, y) in zip(cams, origins, strict=True):
                    if cam.id in images:
                        w, h = cam.size
                        rgb_into_rgba(images[cam.id], rgba.array[y : y + h, x : x + w], 0)
        if "depth" in wanted:
            depth = self._blocks.take((ah, aw), np.float32, 0)
        return rgba, depth

    def _read_rect(
        self,
        fbo: moderngl.Framebuffer,
        image: NDArray[Any],
        rect: _Rect,
        components: int,
        attachment: int,
        dtype: str,
    ) -> None:
        """Read atlas rectangle ``rect`` into the same rectangle of ``image`` (atlas-sized,
        C-contiguous): straight into place with the row stride set, else through a copy."""
        rx, ry, rw, rh = rect
        if self._sync.can_set_row_length:
            pixel_bytes = image.itemsize * components
            self._sync.pack_row_length(image.shape[1])
            try:
                fbo.read_into(
                    image,
                    viewport=rect,
                    components=components,
                    attachment=attachment,
                    dtype=dtype,
                    write_offset=(ry * image.shape[1] + rx) * pixel_bytes,
                )
            finally:
                self._sync.pack_row_length(0)
            return
        block = np.empty((rh, rw, components), dtype=image.dtype)
        fbo.read_into(
            block, viewport=rect, components=components, attachment=attachment, dtype=dtype
        )
        image[ry : ry + rh, rx : rx + rw] = block.reshape(image[ry : ry + rh, rx : rx + rw].shape)

    def _read(
        self,
        atlas: _Atlas,
        cams: Sequence[Camera],
        origins: Sequence[tuple[int, int]],
        rects: Sequence[_Rect | None],
        wanted: Sequence[str],
        rgba: _OutputBlock | None,
        depth: _OutputBlock | None,
    ) -> dict[int, RenderOutput]:
        """The outputs: the hands' rectangles read back from the atlas over the backgrounds
        :meth:`_output_blocks` prepared. Each output is one ``glReadPixels`` per rectangle:
        RGBA comes back as a plain copy (asking the driver for RGB converts per pixel), its
        alpha the mask."""
        drawn = [r for r in rects if r is not None]
        rgba_image = depth_image = None
        if rgba is not None:
            rgba_image = rgba.array
            for rect in drawn:
                self._read_rect(atlas.full, rgba_image, rect, 4, 0, "f1")
        if depth is not None:
            depth_image = depth.array
            for rect in drawn:
                self._read_rect(atlas.full, depth_image, rect, 1, 1, "f4")
        rgb = rgba_image[..., :3] if rgba_image is not None and "rgb" in wanted else None
        mask = rgba_image[..., 3] if rgba_image is not None and "mask" in wanted else None
        out: dict[int, RenderOutput] = {}
        for cam, (x, y) in zip(cams, origins, strict=True):
            w, h = cam.size
            rows, cols = slice(y, y + h), slice(x, x + w)
            out[cam.id] = RenderOutput(
                cam.id,
                rgb[rows, cols] if rgb is not None else None,
                depth_image[rows, cols] if depth_image is not None else None,
                mask[rows, cols] if mask is not None else None,
            )
        return out

    # ----- any framebuffer (windows, GUIs) ----------------------------------------------------
    def draw(
        self,
        pose: Hands,
        camera: Camera,
        rect: Sequence[int],
        style: RenderStyle | None = None,
        framebuffer: moderngl.Framebuffer | None = None,
        index: int = 0,
    ) -> None:
        """Draw the hand seen by ``camera`` into ``rect`` (x, y, w, h; top-left origin) of
        ``framebuffer`` (default: the one bound now, e.g. the window), clearing the rectangle to
        the style's background first. The camera's field of view is kept; its image size is
        taken from the rectangle."""
        style = style or RenderStyle()
        fbo = framebuffer or self.ctx.fbo
        x, y, w, h = (int(v) for v in rect)
        if w <= 0 or h <= 0:
            raise ConfigError(f"rect must have a positive width and height, got {tuple(rect)}")
        fb_h = fbo.size[1]
        gl_rect = (x, fb_h - y - h, w, h)
        hands = self._skin_hands(pose, index, style)
        self._set_style(style)
        _uniform(self._program, "u_label_in_alpha").value = 0
        fbo.use()
        fbo.viewport = gl_rect
        fbo.scissor = gl_rect
        fbo.clear(*style.background_rgb, 1.0, viewport=gl_rect)
        for hand in hands:
            self._use_hand(hand)
            self._draw_mesh(hand.mesh, camera.resized((w, h)), style, flip_y=False)
        fbo.scissor = None  # type: ignore[assignment]
        # leave the state 2-D overlays (a GUI drawn on top) expect
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)

    def draw_views(
        self,
        pose: Hands,
        rig: CameraRig,
        viewports: Sequence[Viewport],
        style: RenderStyle | None = None,
    ) -> None:
        """Draw up to five display areas, each bound to a camera of ``rig``."""
        if len(viewports) > 5:
            raise ConfigError(f"at most 5 display areas, got {len(viewports)}")
        for vp in viewports:
            self.draw(pose, rig.by_id(vp.camera_id), vp.rect, style)

    # glfw helpers for the windowed surface
    def framebuffer_size(self) -> tuple[int, int]:
        """Size of the window's framebuffer (or the offscreen atlas)."""
        if self.window is not None:
            import glfw

            w, h = glfw.get_framebuffer_size(self.window)
            return int(w), int(h)
        return self._atlas.size if self._atlas is not None else (0, 0)

    def swap_buffers(self) -> None:
        import glfw

        glfw.swap_buffers(self.window)

    def poll_events(self) -> None:
        import glfw

        glfw.poll_events()

    def should_close(self) -> bool:
        import glfw

        return bool(glfw.window_should_close(self.window))

    def close(self) -> None:
        """Release every GL object, the context and the window."""
        self._release_meshes()
        self._blocks.clear()
        if self._atlas is not None:
            self._atlas.release()
            self._atlas = None
        if self._ms_atlas is not None:
            self._ms_atlas.release()
            self._ms_atlas = None
        for tex in self._background_textures.values():
            tex.release()
        self._background_textures.clear()
        self._background_vao.release()
        for vao in self._resolve_passes.values():
            program = vao.program
            vao.release()
            program.release()
        self._resolve_passes.clear()
        self._background_program.release()
        self._skin_program.release()
        for program in self._programs.values():
            program.release()
        self._programs.clear()
        self.ctx.release()
        if self._egl:
            _release_egl_thread()
        if self.window is not None:
            import glfw

            glfw.destroy_window(self.window)
            glfw.terminate()
            self.window = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _size_m(size: HandSize) -> tuple[float, float]:
    """``u_hand_size_m``: a hand's length and breadth in metres."""
    return (size.length_mm / 1000.0, size.breadth_mm / 1000.0)


def _sleeve_geometry(
    mesh: HandMesh, skeleton: HandSkeleton, sleeve: Sleeve, segments: int = 40, rings: int = 12
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Vertex rows (the hand program's layout) and triangles of a sleeve tube.

    Built in the forearm node's bind frame (``+y`` from the elbow end toward the wrist, the
    section elliptic as the mesh's forearm is) and carried rigidly by that node.
    """
    from vhand_live.model.kinematics import FOREARM_NODE

    hb = skeleton.size.breadth_mm / 1000.0
    fl = skeleton.forearm_length_m
    r_elbow, r_wrist, aspect = 0.37 * hb, 0.31 * hb, 0.64  # as the mesh's forearm
    ys = np.linspace(0.0, max(fl - sleeve.wrist_gap_m, 0.2 * fl), rings)
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    radius = sleeve.radius_scale * (r_elbow + (r_wrist - r_elbow) * ys / fl)
    c, s = np.cos(angles), np.sin(angles)
    local = np.stack(
        [
            radius[:, None] * c[None, :],
            np.broadcast_to(ys[:, None], (rings, segments)),
            aspect * radius[:, None] * s[None, :],
        ],
        axis=-1,
    ).reshape(-1, 3)
    normals = np.stack([c * aspect, np.zeros_like(c), s], axis=-1)
    normals = np.broadcast_to(
        normals / np.linalg.norm(normals, axis=1, keepdims=True), (rings, segments, 3)
    ).reshape(-1, 3)
    bind = mesh.bind_world_from_node[FOREARM_NODE]
    world = local @ bind[:3, :3].T + bind[:3, 3]
    world_n = normals @ bind[:3, :3].T
    n = len(world)
    rows = np.zeros((n, 3 + 3 + 4 + 4 + 1 + 1 + 4 + 1))
    rows[:, 0:3] = world
    rows[:, 3:6] = world_n
    rows[:, 6:10] = FOREARM_NODE
    rows[:, 10] = 1.0
    faces = []
    for r in range(rings - 1):
        for k in range(segments):
            a, b = r * segments + k, r * segments + (k + 1) % segments
            faces += [(a, a + segments, b), (b, a + segments, b + segments)]
    return rows, np.array(faces, dtype=np.int64)


def _release_egl_thread() -> None:
    """Leave no EGL context current on this thread once ours is destroyed.

    Releasing a moderngl standalone context destroys it but leaves the thread's EGL state
    bound; a GLX context made current later in the same process (a glfw window) then fails
    with ``BadAccess`` and Xlib's default handler exits the process.
    """
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        egl = ctypes.CDLL(name)
    except OSError:
        return
    egl.eglGetCurrentDisplay.restype = ctypes.c_void_p
    egl.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
    display = egl.eglGetCurrentDisplay()
    if display:
        egl.eglMakeCurrent(display, None, None, None)
    egl.eglReleaseThread()


def keypoint_depth_tolerance_m(hand_size: str | HandSize | None = None) -> FloatArray:
    """(21,) how far each keypoint lies under the skin facing a camera, at most, metres.

    Joint centres sit about a radius deep in their digit (the skeleton's segment thickness);
    the wrist and the thumb's CMC lie deeper, under the heel of the hand and the thenar pad.
    """
    sk = HandSkeleton.from_size(hand_size)
    hb = sk.size.breadth_mm / 1000.0
    tol = np.empty(21)
    tol[0] = 0.30 * hb
    for d in range(5):
        radii = sk.thickness_m[d] / 2.0
        tol[1 + 4 * d : 4 + 4 * d] = 1.3 * radii
        tol[4 + 4 * d] = 1.3 * radii[2]
    tol[1] = 0.30 * hb
    tol[[5, 9, 13, 17]] = 0.22 * hb  # finger MCPs lie under the palm's pads
    return tol


def keypoint_visibility(
    camera: Camera,
    keypoints_world: FloatArray,
    depth_m: NDArray[np.float32],
    tolerance_m: float | FloatArray | None = None,
    hand_size: str | HandSize | None = None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Project keypoints and tell which are seen (not hidden behind another part of the hand).

    A keypoint (a joint centre, inside the flesh) is visible when it is in front of the camera,
    inside the image, and the rendered surface at its pixel is not more than ``tolerance_m``
    nearer than it: by default :func:`keypoint_depth_tolerance_m`, its own depth under the skin.

    Parameters
    ----------
    camera : the camera the depth image was rendered from.
    keypoints_world : (21, 3) metres.
    depth_m : (H, W) the renderer's depth output (0 = background).

    Returns
    -------
    pixels : (21, 2) OpenCV pixel coordinates; visible : (21,) bool.
    """
    px, z = camera.project(np.asarray(keypoints_world, dtype=np.float64))
    tol = keypoint_depth_tolerance_m(hand_size) if tolerance_m is None else tolerance_m
    w, h = camera.size
    col = np.rint(px[:, 0]).astype(np.int64)
    row = np.rint(px[:, 1]).astype(np.int64)
    inside = (z > camera.znear) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    surface = np.zeros(len(px), dtype=np.float64)
    surface[inside] = depth_m[row[inside], col[inside]]
    occluded = (surface > 0) & (surface < z - tol)
    return px, inside & ~occluded
