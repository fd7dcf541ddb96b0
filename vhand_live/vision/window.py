"""A window that shows the bridge's side-by-side view (input with landmarks | the twin).

OpenCV's headless build has no GUI, so the images go to a glfw window through moderngl: each
frame is uploaded to a texture and blitted to the window's framebuffer. Needs a display (or Xvfb).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import RenderError

UInt8Array = NDArray[np.uint8]


class PreviewWindow:
    """A glfw window sized to the images it is given (BGR uint8, OpenCV row order)."""

    def __init__(self, title: str = "vhand vision", visible: bool = True) -> None:
        import glfw
        import moderngl

        if not glfw.init():
            raise RenderError("glfw could not initialise (is there a display? try Xvfb)")
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.VISIBLE, visible)
        glfw.window_hint(glfw.RESIZABLE, False)
        self._window: Any = glfw.create_window(640, 480, title, None, None)
        if not self._window:
            glfw.terminate()
            raise RenderError("glfw could not open an OpenGL 3.3 window")
        glfw.make_context_current(self._window)
        try:
            self.ctx: Any = moderngl.create_context(require=330)
        except Exception as exc:
            glfw.destroy_window(self._window)
            glfw.terminate()
            raise RenderError(f"could not use the window's OpenGL context: {exc}") from exc
        self._texture: Any = None
        self._fbo: Any = None

    def show(self, image_bgr: UInt8Array) -> None:
        """Display one image (the window takes its size) and handle pending window events."""
        import glfw

        h, w = image_bgr.shape[:2]
        if self._texture is None or self._texture.size != (w, h):
            if self._fbo is not None:
                self._fbo.release()
                self._texture.release()
            glfw.set_window_size(self._window, w, h)
            self._texture = self.ctx.texture((w, h), 3)
            self._fbo = self.ctx.framebuffer(color_attachments=[self._texture])
        # OpenGL rows run bottom-up and its channels are RGB.
        rgb = np.ascontiguousarray(image_bgr[::-1, :, ::-1])
        self._texture.write(rgb.tobytes())
        self.ctx.copy_framebuffer(self.ctx.screen, self._fbo)
        glfw.swap_buffers(self._window)
        glfw.poll_events()

    def read(self) -> UInt8Array:
        """The last image shown, read back from the window's framebuffer (BGR, top-down)."""
        self.ctx.copy_framebuffer(self.ctx.screen, self._fbo)
        w, h = self.ctx.screen.size
        data = np.frombuffer(self.ctx.screen.read(components=3), dtype=np.uint8)
        return np.ascontiguousarray(data.reshape(h, w, 3)[::-1, :, ::-1])

    @property
    def should_close(self) -> bool:
        """True once the user closed the window."""
        import glfw

        return bool(glfw.window_should_close(self._window))

    def close(self) -> None:
        import glfw

        if self._window is not None:
            self.ctx.release()
            glfw.destroy_window(self._window)
            glfw.terminate()
            self._window = None
