"""A window that shows the bridge's side-by-side view (input with landmarks | the twin).

OpenCV's headless build has no GUI, so the images go to a glfw window through moderngl: each
frame is uploaded to a texture and blitted to the window's framebuffer. Needs a display (or Xvfb).
The window opens at the first image's size and is opened anew if the size changes (the default
framebuffer's size is fixed when moderngl attaches to it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import RenderError

UInt8Array = NDArray[np.uint8]


class PreviewWindow:
    """A glfw window showing BGR uint8 images (OpenCV row order) at their own size."""

    def __init__(self, title: str = "vhand vision", visible: bool = True) -> None:
        import glfw

        if not glfw.init():
            raise RenderError("glfw could not initialise (is there a display? try Xvfb)")
        self.title = title
        self.visible = visible
        self._window: Any = None
        self.ctx: Any = None
        self._texture: Any = None
        self._fbo: Any = None
        self._size: tuple[int, int] | None = None

    def _open(self, size: tuple[int, int]) -> None:
        import glfw
        import moderngl

        self._release()
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.VISIBLE, self.visible)
        glfw.window_hint(glfw.RESIZABLE, False)
        # EGL, not GLX: MediaPipe keeps its own EGL context on the same X display, and a GLX
        # context made current next to it fails with BadAccess (X_GLXMakeCurrent).
        glfw.window_hint(glfw.CONTEXT_CREATION_API, glfw.EGL_CONTEXT_API)
        w, h = size
        self._window = glfw.create_window(w, h, self.title, None, None)
        if not self._window:
            raise RenderError(f"glfw could not open a {w}x{h} OpenGL 3.3 window")
        glfw.make_context_current(self._window)
        try:
            self.ctx = moderngl.create_context(require=330)
        except Exception as exc:
            raise RenderError(f"could not use the window's OpenGL context: {exc}") from exc
        self._texture = self.ctx.texture((w, h), 3)
        self._fbo = self.ctx.framebuffer(color_attachments=[self._texture])
        self._size = (w, h)

    def show(self, image_bgr: UInt8Array) -> None:
        """Display one image and handle pending window events."""
        import glfw

        h, w = image_bgr.shape[:2]
        if self._size != (w, h):
            self._open((w, h))
        # OpenGL rows run bottom-up and its channels are RGB.
        self._texture.write(np.ascontiguousarray(image_bgr[::-1, :, ::-1]).tobytes())
        self.ctx.copy_framebuffer(self.ctx.screen, self._fbo)
        glfw.swap_buffers(self._window)
        glfw.poll_events()

    def read(self) -> UInt8Array:
        """The last image shown, read back from the window's framebuffer (BGR, top-down)."""
        if self._size is None:
            raise RenderError("nothing has been shown yet")
        self.ctx.copy_framebuffer(self.ctx.screen, self._fbo)
        w, h = self._size
        data = np.frombuffer(self.ctx.screen.read(components=3), dtype=np.uint8)
        return np.ascontiguousarray(data.reshape(h, w, 3)[::-1, :, ::-1])

    @property
    def should_close(self) -> bool:
        """True once the user closed the window."""
        import glfw

        return self._window is not None and bool(glfw.window_should_close(self._window))

    def _release(self) -> None:
        import glfw

        if self.ctx is not None:
            self._fbo.release()
            self._texture.release()
            self.ctx.release()
            self.ctx = None
        if self._window is not None:
            glfw.destroy_window(self._window)
            self._window = None
        self._size = None

    def close(self) -> None:
        import glfw

        self._release()
        glfw.terminate()
