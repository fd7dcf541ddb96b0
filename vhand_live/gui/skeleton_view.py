"""The skeleton overlay: the 21 keypoints and their bones drawn over the rendered hand.

It shows where the ground-truth keypoints sit inside the skin (the Viewing panel's "Skeleton
overlay"): one small draw call of 22 nodes per display area.
"""

from __future__ import annotations

from typing import Final

import moderngl
import numpy as np
from numpy.typing import NDArray

from vhand_live.model.dofs import KEYPOINT_PARENTS
from vhand_live.model.kinematics import FOREARM_NODE


def _uniform(program: moderngl.Program, name: str) -> moderngl.Uniform:
    member = program[name]
    assert isinstance(member, moderngl.Uniform), name
    return member


_VERTEX_SHADER = """
#version 330
uniform mat4 clip_from_world;
uniform float point_size;
in vec3 in_position;
in vec3 in_colour;
out vec3 colour;
void main() {
    colour = in_colour;
    gl_Position = clip_from_world * vec4(in_position, 1.0);
    gl_PointSize = point_size;
}
"""
_FRAGMENT_SHADER = """
#version 330
in vec3 colour;
out vec4 out_colour;
void main() {
    out_colour = vec4(colour, 1.0);
}
"""

# Bones: every keypoint to its parent, plus wrist -> forearm end.
_BONES: Final = np.array(
    [(i, p) for i, p in enumerate(KEYPOINT_PARENTS) if p >= 0] + [(0, FOREARM_NODE)],
    dtype=np.int32,
)
# Per node colour: one per digit (thumb, index, middle, ring, pinky); wrist and forearm grey.
_DIGIT_RGB: Final = np.array(
    [
        (0.95, 0.55, 0.25),
        (0.95, 0.85, 0.30),
        (0.45, 0.85, 0.45),
        (0.35, 0.65, 0.95),
        (0.80, 0.45, 0.90),
    ]
)
_SKIN_RGB: Final = np.array((0.93, 0.76, 0.64))


def node_colours(per_finger: bool) -> NDArray[np.float32]:
    """(22, 3) colour of each node: per digit, or skin for all."""
    out = np.tile(_SKIN_RGB, (FOREARM_NODE + 1, 1))
    if per_finger:
        for node in range(1, 21):
            out[node] = _DIGIT_RGB[(node - 1) // 4]
        out[0] = out[FOREARM_NODE] = (0.7, 0.7, 0.7)
    return out.astype(np.float32)


class SkeletonView:
    """Draws a hand's node positions as a stick figure into a viewport of the framebuffer."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
        self._vbo = ctx.buffer(reserve=(FOREARM_NODE + 1) * 6 * 4, dynamic=True)
        self._bones = ctx.buffer(_BONES.tobytes())
        self._lines = ctx.vertex_array(
            self.program,
            [(self._vbo, "3f 3f", "in_position", "in_colour")],
            index_buffer=self._bones,
            index_element_size=4,
        )
        self._points = ctx.vertex_array(
            self.program, [(self._vbo, "3f 3f", "in_position", "in_colour")]
        )

    def draw(
        self,
        nodes_m: NDArray[np.float64],
        clip_from_world: NDArray[np.float64],
        colours: NDArray[np.float32],
        *,
        lines: bool = True,
        points: bool = True,
        point_size: float = 6.0,
    ) -> None:
        """Draw into the current viewport.

        Parameters
        ----------
        nodes_m : (22, 3) world positions (keypoints then the forearm end).
        clip_from_world : (4, 4) ``projection @ modelview`` (OpenGL, column vectors).
        colours : (22, 3) per-node colours.
        """
        data = np.concatenate([nodes_m.astype(np.float32), colours], axis=1)
        self._vbo.write(np.ascontiguousarray(data).tobytes())
        _uniform(self.program, "clip_from_world").write(clip_from_world.T.astype("f4").tobytes())
        _uniform(self.program, "point_size").value = float(point_size)
        self.ctx.enable(moderngl.PROGRAM_POINT_SIZE)
        if lines:
            self._lines.render(moderngl.LINES)
        if points:
            self._points.render(moderngl.POINTS)

    def release(self) -> None:
        """Free the GL objects."""
        for obj in (self._lines, self._points, self._vbo, self._bones, self.program):
            obj.release()
