"""Dear ImGui on moderngl and glfw: the renderer and the platform glue of the GUI.

imgui-bundle ships a glfw + OpenGL backend written against PyOpenGL; the rest of the project
talks to OpenGL through moderngl, so this module draws ImGui's vertex lists with moderngl in the
same context as the 3D displays, and feeds glfw's input events to ImGui. It honours ImGui's
``RendererHasTextures`` protocol (the font atlas is created and updated through
``platform_io.textures``), so fonts work with ImGui 1.92+.
"""

from __future__ import annotations

import ctypes
from typing import Any

import glfw
import moderngl
import numpy as np
from imgui_bundle import imgui


def _uniform(program: moderngl.Program, name: str) -> moderngl.Uniform:
    member = program[name]
    assert isinstance(member, moderngl.Uniform), name
    return member


_VERTEX_SHADER = """
#version 330
uniform mat4 projection;
in vec2 in_position;
in vec2 in_uv;
in vec4 in_colour;
out vec2 uv;
out vec4 colour;
void main() {
    uv = in_uv;
    colour = in_colour;
    gl_Position = projection * vec4(in_position, 0.0, 1.0);
}
"""
_FRAGMENT_SHADER = """
#version 330
uniform sampler2D atlas;
in vec2 uv;
in vec4 colour;
out vec4 out_colour;
void main() {
    out_colour = colour * texture(atlas, uv);
}
"""


class ModernglImguiRenderer:
    """Draws ImGui draw data into the current moderngl framebuffer.

    Parameters
    ----------
    ctx : the moderngl context of the window (ImGui's own context must already exist).
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
        _uniform(self.program, "atlas").value = 0
        self._vbo = ctx.buffer(reserve=1 << 16, dynamic=True)
        self._ibo = ctx.buffer(reserve=1 << 16, dynamic=True)
        stride = imgui.VERTEX_SIZE
        assert stride == 20, "ImDrawVert layout changed"  # pos 2f, uv 2f, colour 4 bytes
        self._vao = ctx.vertex_array(
            self.program,
            [(self._vbo, "2f 2f 4f1", "in_position", "in_uv", "in_colour")],
            index_buffer=self._ibo,
            index_element_size=imgui.INDEX_SIZE,
        )
        self._textures: dict[int, moderngl.Texture] = {}
        io = imgui.get_io()
        io.backend_flags |= imgui.BackendFlags_.renderer_has_textures
        max_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        platform_io = imgui.get_platform_io()
        platform_io.renderer_texture_max_width = max_size
        platform_io.renderer_texture_max_height = max_size

    # ------------------------------------------------------------------ textures
    def _update_textures(self) -> None:
        for tex in imgui.get_platform_io().textures:
            status = tex.status
            if status == imgui.ImTextureStatus.want_create:
                pixels = np.asarray(tex.get_pixels_array(), dtype=np.uint8)
                texture = self.ctx.texture((tex.width, tex.height), 4, pixels.tobytes())
                texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
                texture.repeat_x = texture.repeat_y = False
                self._textures[texture.glo] = texture
                tex.set_tex_id(texture.glo)
                tex.status = imgui.ImTextureStatus.ok
            elif status == imgui.ImTextureStatus.want_updates:
                texture = self._textures[int(tex.tex_id)]
                pixels = np.asarray(tex.get_pixels_array(), dtype=np.uint8).reshape(
                    tex.height, tex.width, 4
                )
                for r in tex.updates:
                    block = np.ascontiguousarray(pixels[r.y : r.y + r.h, r.x : r.x + r.w])
                    texture.write(block.tobytes(), viewport=(r.x, r.y, r.w, r.h))
                tex.status = imgui.ImTextureStatus.ok
            elif status == imgui.ImTextureStatus.want_destroy:
                stale = self._textures.pop(int(tex.tex_id), None)
                if stale is not None:
                    stale.release()
                tex.set_tex_id(0)
                tex.status = imgui.ImTextureStatus.destroyed

    # ------------------------------------------------------------------ drawing
    def render(self, draw_data: Any) -> None:
        """Draw one frame's ``imgui.get_draw_data()`` over what the framebuffer holds."""
        self._update_textures()
        io = imgui.get_io()
        width, height = io.display_size
        scale_x, scale_y = io.display_framebuffer_scale
        fb_width, fb_height = int(width * scale_x), int(height * scale_y)
        if fb_width <= 0 or fb_height <= 0:
            return
        draw_data.scale_clip_rects(io.display_framebuffer_scale)
        ctx = self.ctx
        ctx.viewport = (0, 0, fb_width, fb_height)
        ctx.enable_only(moderngl.BLEND)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        ctx.blend_equation = (moderngl.FUNC_ADD, moderngl.FUNC_ADD)
        # ImGui's coordinates: origin top left, y down.
        _uniform(self.program, "projection").write(
            np.array(
                [
                    [2.0 / width, 0.0, 0.0, 0.0],
                    [0.0, -2.0 / height, 0.0, 0.0],
                    [0.0, 0.0, -1.0, 0.0],
                    [-1.0, 1.0, 0.0, 1.0],
                ],
                dtype="f4",
            ).tobytes()
        )
        for commands in draw_data.cmd_lists:
            vtx_bytes = commands.vtx_buffer.size() * imgui.VERTEX_SIZE
            idx_bytes = commands.idx_buffer.size() * imgui.INDEX_SIZE
            self._write(self._vbo, commands.vtx_buffer.data_address(), vtx_bytes)
            self._write(self._ibo, commands.idx_buffer.data_address(), idx_bytes)
            for command in commands.cmd_buffer:
                texture = self._textures.get(int(command.tex_ref.get_tex_id()))
                if texture is None:
                    continue
                texture.use(0)
                x0, y0, x1, y1 = command.clip_rect
                if x1 <= x0 or y1 <= y0:
                    continue
                ctx.scissor = (int(x0), int(fb_height - y1), int(x1 - x0), int(y1 - y0))
                self._vao.render(
                    moderngl.TRIANGLES,
                    vertices=command.elem_count,
                    first=command.idx_offset,
                )
        ctx.scissor = None
        ctx.disable(moderngl.BLEND)

    @staticmethod
    def _write(buffer: moderngl.Buffer, address: int, size: int) -> None:
        if size > buffer.size:
            buffer.orphan(max(size, 2 * buffer.size))
        buffer.write((ctypes.c_char * size).from_address(address))

    def release(self) -> None:
        """Free every GL object this renderer made."""
        for texture in self._textures.values():
            texture.release()
        self._textures.clear()
        for obj in (self._vao, self._vbo, self._ibo, self.program):
            obj.release()


# glfw key -> ImGui key for the keys the panels need (text fields, navigation, shortcuts).
def _key_map() -> dict[int, Any]:
    k = imgui.Key
    mapping = {
        glfw.KEY_TAB: k.tab,
        glfw.KEY_LEFT: k.left_arrow,
        glfw.KEY_RIGHT: k.right_arrow,
        glfw.KEY_UP: k.up_arrow,
        glfw.KEY_DOWN: k.down_arrow,
        glfw.KEY_PAGE_UP: k.page_up,
        glfw.KEY_PAGE_DOWN: k.page_down,
        glfw.KEY_HOME: k.home,
        glfw.KEY_END: k.end,
        glfw.KEY_INSERT: k.insert,
        glfw.KEY_DELETE: k.delete,
        glfw.KEY_BACKSPACE: k.backspace,
        glfw.KEY_SPACE: k.space,
        glfw.KEY_ENTER: k.enter,
        glfw.KEY_KP_ENTER: k.keypad_enter,
        glfw.KEY_ESCAPE: k.escape,
        glfw.KEY_LEFT_CONTROL: k.left_ctrl,
        glfw.KEY_RIGHT_CONTROL: k.right_ctrl,
        glfw.KEY_LEFT_SHIFT: k.left_shift,
        glfw.KEY_RIGHT_SHIFT: k.right_shift,
        glfw.KEY_LEFT_ALT: k.left_alt,
        glfw.KEY_RIGHT_ALT: k.right_alt,
        glfw.KEY_PERIOD: k.period,
        glfw.KEY_MINUS: k.minus,
    }
    for i in range(26):
        mapping[glfw.KEY_A + i] = getattr(k, chr(ord("a") + i))
    for i in range(10):
        mapping[glfw.KEY_0 + i] = getattr(k, f"_{i}")
    return mapping


class GlfwImguiPlatform:
    """Feeds a glfw window's size, time and input to ImGui (the platform half of a backend).

    It owns the window's input callbacks; the wheel motion is also kept in :attr:`scroll_y`
    so that the 3D views can zoom with it when ImGui does not want the mouse.
    """

    def __init__(self, window: Any) -> None:
        self.window = window
        self.io = imgui.get_io()
        self._keys = _key_map()
        self._modifiers = (
            (imgui.Key.mod_ctrl, (glfw.KEY_LEFT_CONTROL, glfw.KEY_RIGHT_CONTROL)),
            (imgui.Key.mod_shift, (glfw.KEY_LEFT_SHIFT, glfw.KEY_RIGHT_SHIFT)),
            (imgui.Key.mod_alt, (glfw.KEY_LEFT_ALT, glfw.KEY_RIGHT_ALT)),
            (imgui.Key.mod_super, (glfw.KEY_LEFT_SUPER, glfw.KEY_RIGHT_SUPER)),
        )
        self._last_time: float | None = None
        glfw.set_key_callback(window, self._on_key)
        glfw.set_char_callback(window, self._on_char)
        glfw.set_cursor_pos_callback(window, self._on_cursor)
        glfw.set_mouse_button_callback(window, self._on_button)
        glfw.set_scroll_callback(window, self._on_scroll)
        glfw.set_window_size_callback(window, self._on_window_size)
        glfw.set_framebuffer_size_callback(window, self._on_framebuffer_size)
        # Sizes are tracked from the callbacks: asking X for them is a round trip per call,
        # milliseconds each when the X server is starved of CPU.
        width, height = glfw.get_window_size(window)
        self.window_size = (int(width), int(height))
        fb_width, fb_height = glfw.get_framebuffer_size(window)
        self.framebuffer_size = (int(fb_width), int(fb_height))
        self.scroll_y = 0.0  # wheel motion not consumed by ImGui since the last frame

    def _on_key(self, window: Any, key: int, _scancode: int, action: int, _mods: int) -> None:
        if action == glfw.REPEAT:
            return
        io = self.io
        # Modifier state from the keys themselves: on X11 the callback's ``mods`` of a
        # modifier's own release still has it set, which would leave Ctrl stuck down.
        for imgui_mod, keys in self._modifiers:
            io.add_key_event(imgui_mod, any(glfw.get_key(window, k) == glfw.PRESS for k in keys))
        imgui_key = self._keys.get(key)
        if imgui_key is not None:
            io.add_key_event(imgui_key, action == glfw.PRESS)

    def _on_char(self, _window: Any, codepoint: int) -> None:
        self.io.add_input_character(codepoint)

    def _on_cursor(self, _window: Any, x: float, y: float) -> None:
        self.io.add_mouse_pos_event(float(x), float(y))

    def _on_button(self, _window: Any, button: int, action: int, _mods: int) -> None:
        if 0 <= button < imgui.MouseButton_.count:
            self.io.add_mouse_button_event(button, action == glfw.PRESS)

    def _on_scroll(self, _window: Any, dx: float, dy: float) -> None:
        self.io.add_mouse_wheel_event(float(dx), float(dy))
        self.scroll_y += float(dy)

    def _on_window_size(self, _window: Any, width: int, height: int) -> None:
        self.window_size = (int(width), int(height))

    def _on_framebuffer_size(self, _window: Any, width: int, height: int) -> None:
        self.framebuffer_size = (int(width), int(height))

    def new_frame(self, now_s: float) -> None:
        """Update display size and the frame's time step; call before ``imgui.new_frame``."""
        width, height = self.window_size
        fb_width, fb_height = self.framebuffer_size
        io = self.io
        io.display_size = imgui.ImVec2(float(width), float(height))
        if width > 0 and height > 0:
            io.display_framebuffer_scale = imgui.ImVec2(fb_width / width, fb_height / height)
        dt = 1.0 / 60.0 if self._last_time is None else max(now_s - self._last_time, 1e-4)
        io.delta_time = dt
        self._last_time = now_s
