"""The GUI window: glfw + moderngl + Dear ImGui, laid out as the paper's figure 1.

Menus on top; the upper half holds five display areas (one large, four small), each showing
the hand from its bound rig camera; the lower half is the tab dialog of control panels, with the
small display of an animated hand at its right; a status bar runs along the bottom. Every frame:
poll input (and the daemon's stream when attached), advance playback, draw the display areas
into their viewport rectangles, then the widgets.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import glfw
import moderngl
import numpy as np
from imgui_bundle import imgui
from numpy.typing import NDArray

from vhand_live.errors import RenderError
from vhand_live.gui.actions import GuiActions
from vhand_live.gui.imgui_backend import GlfwImguiPlatform, ModernglImguiRenderer
from vhand_live.gui.panels import (
    draw_menu_bar,
    draw_status_bar,
    draw_tabs,
    fit_label,
    text_width,
)
from vhand_live.gui.skeleton_view import SkeletonView, node_colours
from vhand_live.gui.skins import HandSkins
from vhand_live.gui.state import NUM_DISPLAYS
from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import HandPose

MENU_HEIGHT_PX = 22
STATUS_HEIGHT_PX = 44  # two lines: the readings, and the last message (see draw_status_bar)
STATUS_PADDING_PX = (8.0, 4.0)
LABEL_MARGIN_PX = 6
DISPLAY_FRACTION = 0.52  # of the window height below the menu, as in figure 1
LARGE_DISPLAY_FRACTION = 0.42  # of the window width
# The paper's figure 1 shows "a small display area for demonstrating an animated hand image
# sequence" in the lower right (section 4): a column right of the control panels.
ANIMATION_FRACTION = 0.18  # of the window width
ANIMATION_MAX_W_PX = 240
ANIMATION_FPS = 15.0  # it advances this often; an idle window wakes up for it
ANIMATION_CAMERA = 1  # front-top-left: the hand's palm side, as the figure shows it
MAX_FPS = 60.0
FRAME_SMOOTHING = 0.05  # weight of the newest frame in the status bar's frame time

# A full-window triangle that copies texel (x, y) of the display areas' texture to pixel (x, y).
_BLIT_VERTEX_SHADER = """
#version 330
void main() {
    vec2 corner = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}
"""
_BLIT_FRAGMENT_SHADER = """
#version 330
uniform sampler2D displays;
out vec4 colour;
void main() {
    colour = texelFetch(displays, ivec2(gl_FragCoord.xy), 0);
}
"""


@dataclass(frozen=True)
class Rect:
    """A window rectangle in ImGui coordinates: origin top left, y down, pixels."""

    x: int
    y: int
    w: int
    h: int

    def contains(self, px: float, py: float) -> bool:
        return self.x <= px < self.x + self.w and self.y <= py < self.y + self.h


@dataclass(frozen=True)
class Layout:
    """Where everything goes in a window of a given size."""

    displays: tuple[Rect, ...]
    panels: Rect
    status: Rect
    animation: Rect  # the small display of an animated hand, right of the panels

    @classmethod
    def for_window(cls, width: int, height: int) -> Layout:
        top = MENU_HEIGHT_PX
        display_h = int((height - top - STATUS_HEIGHT_PX) * DISPLAY_FRACTION)
        large_w = int(width * LARGE_DISPLAY_FRACTION)
        small_w = (width - large_w) // 2
        small_h = display_h // 2
        rects = [Rect(0, top, large_w, display_h)]
        for row in range(2):
            for col in range(2):
                rects.append(Rect(large_w + col * small_w, top + row * small_h, small_w, small_h))
        panels_y = top + display_h
        panels_h = height - STATUS_HEIGHT_PX - panels_y
        animation_w = min(int(width * ANIMATION_FRACTION), ANIMATION_MAX_W_PX)
        panels = Rect(0, panels_y, width - animation_w, panels_h)
        animation = Rect(width - animation_w, panels_y, animation_w, panels_h)
        status = Rect(0, height - STATUS_HEIGHT_PX, width, STATUS_HEIGHT_PX)
        return cls(tuple(rects), panels, status, animation)


class GuiApp:
    """The window and its frame loop over a :class:`GuiActions`.

    Parameters
    ----------
    actions : the action layer (it holds the state, rig, database, link).
    size : window size in pixels.
    visible : show the window (tests and benchmarks run hidden windows under Xvfb too).
    vsync : wait for the display's refresh when swapping.

    The display areas are drawn by the project's :class:`~vhand_live.render.Renderer` on the
    window's own context (the hand mesh is built on first use, a few seconds per hand size),
    with an optional stick-figure overlay of the 21 keypoints.
    """

    def __init__(
        self,
        actions: GuiActions,
        *,
        size: tuple[int, int] = (1280, 800),
        visible: bool = True,
        vsync: bool = True,
        title: str = "vhand-live",
    ) -> None:
        self.actions = actions
        self.state = actions.state
        if not glfw.init():
            raise RenderError("glfw could not initialise (is DISPLAY set? try xvfb-run)")
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.VISIBLE, visible)
        self.window = glfw.create_window(size[0], size[1], title, None, None)
        if not self.window:
            glfw.terminate()
            raise RenderError(f"glfw could not open a {size[0]}x{size[1]} OpenGL 3.3 window")
        glfw.make_context_current(self.window)
        glfw.swap_interval(1 if vsync else 0)
        self.ctx = moderngl.create_context()
        self._imgui = imgui.create_context()
        imgui.get_io().set_ini_filename("")  # the layout is fixed: no imgui.ini next to the user
        imgui.style_colors_dark()
        self.imgui_renderer = ModernglImguiRenderer(self.ctx)
        self.platform = GlfwImguiPlatform(self.window)
        from vhand_live.render import Renderer

        self.renderer = Renderer(self.ctx, hand_size=actions.hand_size())
        self.skins = HandSkins(self.renderer)
        actions.skins = self.skins  # a background recording draws the window's skin
        self.skeleton = SkeletonView(self.ctx)
        self._last_frame_s = time.perf_counter()
        self.frame_ms = 0.0
        self.average_frame_ms = 0.0  # smoothed, for the status bar
        self._drag_from: tuple[float, float] | None = None
        self._displays: moderngl.Framebuffer | None = None
        self._last_key: tuple[object, ...] | None = None  # what the last frame showed
        self._cached_key: tuple[object, ...] | None = None  # what the offscreen copy holds
        self.displays_rendered = 0  # how many times the five views were rendered
        self.display_labels: list[str] = []  # the labels the last frame drew on the displays
        self.animation_label = ""  # what the small animation display plays
        self.animation_frames = 0  # how often it was drawn
        self._capture = False
        self._captured: NDArray[np.uint8] | None = None
        self._blit_program = self.ctx.program(
            vertex_shader=_BLIT_VERTEX_SHADER, fragment_shader=_BLIT_FRAGMENT_SHADER
        )
        self._blit = self.ctx.vertex_array(self._blit_program, [])

    # ------------------------------------------------------------------ geometry
    def size(self) -> tuple[int, int]:
        """Window size (ImGui coordinates)."""
        return self.platform.window_size

    def layout(self) -> Layout:
        """The current layout."""
        return Layout.for_window(*self.size())

    # ------------------------------------------------------------------ frame
    def frame(self) -> float:
        """Run one frame; returns its duration in milliseconds (input to swap, inclusive)."""
        start = time.perf_counter()
        dt = start - self._last_frame_s
        self._last_frame_s = start
        glfw.poll_events()
        if self.actions.link is not None:
            self.actions.poll_daemon()
        self.actions.tick(dt)
        layout = self.layout()
        self.platform.new_frame(start)
        imgui.new_frame()
        self._mouse_on_displays(layout)
        self._draw_widgets(layout)
        imgui.render()
        self._draw_displays(layout)
        self._clear_panels(layout)
        self._draw_animation_display(layout, start)
        self.imgui_renderer.render(imgui.get_draw_data())
        if self._capture:
            self._capture = False
            self._captured = self._read_screen()
        glfw.swap_buffers(self.window)
        self.frame_ms = (time.perf_counter() - start) * 1000.0
        self.average_frame_ms += FRAME_SMOOTHING * (self.frame_ms - self.average_frame_ms)
        return self.frame_ms

    def _view_key(self, layout: Layout, fb_size: tuple[int, int]) -> tuple[object, ...]:
        """Everything the display areas' pixels depend on."""
        viewing = self.state.viewing
        poses = (
            [self.state.pose]
            if self.state.other_pose is None
            else [
                self.state.pose,
                self.state.other_pose,
            ]
        )
        cameras = tuple(
            (
                d.camera,
                d.style,
                self.actions.rig[d.camera].world_from_camera.tobytes(),
                self.actions.rig[d.camera].fov_y_deg,
            )
            for d in viewing.displays
        )
        return (
            fb_size,
            layout.displays,
            tuple(
                (
                    pose.angles_deg.tobytes(),
                    pose.root_position_m.tobytes(),
                    pose.root_quaternion_wxyz.tobytes(),
                    pose.hand,
                )
                for pose in poses
            ),
            cameras,
            viewing.lighting,
            viewing.colouring,
            viewing.background_rgb,
            viewing.skeleton_overlay,
            tuple(self.actions.hand_sizes().items()),
        )

    def _draw_displays(self, layout: Layout) -> None:
        """Bring the display areas to the window, rendering them only when needed.

        While what they show changes, the five views are rendered straight into the window.
        Once it stops changing they are rendered once more into an offscreen copy, and from
        then on every frame just presents that copy: an idle GUI costs a quad, not five renders.
        """
        fb_w, fb_h = self.platform.framebuffer_size
        fb_size = (max(fb_w, 1), max(fb_h, 1))
        if self._displays is None or self._displays.size != fb_size:
            if self._displays is not None:
                self._release_displays()
            self._displays = self.ctx.framebuffer(
                color_attachments=[self.ctx.texture(fb_size, 4)],
                depth_attachment=self.ctx.depth_renderbuffer(fb_size),
            )
            self._cached_key = None
        key = self._view_key(layout, fb_size)
        if key != self._last_key:
            self._last_key = key
            self._render_displays(layout, self.ctx.screen)
            self.displays_rendered += 1
            return
        if key != self._cached_key:
            self._render_displays(layout, self._displays)
            self._cached_key = key
            self.displays_rendered += 1
        self._present_displays(layout, fb_size)

    def _present_displays(self, layout: Layout, fb_size: tuple[int, int]) -> None:
        """Copy the display areas' pixels to the window (a texel-exact quad over their band).

        A quad is used rather than ``copy_framebuffer``: on llvmpipe the blit of the whole
        window costs several times more than drawing the band the displays occupy.
        """
        assert self._displays is not None
        fb_w, fb_h = fb_size
        sy = fb_h / max(self.size()[1], 1)
        top = min(r.y for r in layout.displays)
        bottom = max(r.y + r.h for r in layout.displays)
        screen = self.ctx.screen
        screen.use()
        screen.viewport = (0, 0, fb_w, fb_h)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        texture = self._displays.color_attachments[0]
        assert isinstance(texture, moderngl.Texture)
        texture.use(0)
        self.ctx.scissor = (0, int(fb_h - bottom * sy), fb_w, int((bottom - top) * sy))
        self._blit.render(moderngl.TRIANGLES, vertices=3)
        self.ctx.scissor = None

    def _release_displays(self) -> None:
        if self._displays is not None:
            for attachment in (*self._displays.color_attachments, self._displays.depth_attachment):
                if attachment is not None:
                    attachment.release()
            self._displays.release()
            self._displays = None

    def _render_displays(self, layout: Layout, target: moderngl.Framebuffer) -> None:
        from vhand_live.render import RenderStyle

        state = self.state
        viewing = state.viewing
        sizes = self.actions.hand_sizes()  # each hand at its own
        self.skins.prepare_hands({side: sizes[side] for side in state.shown_hands})
        drawn = self.actions.drawn_hands()
        hand_poses = [drawn] if isinstance(drawn, HandPose) else list(drawn.values())
        target.use()
        target.clear(0.1, 0.1, 0.1, 1.0)
        fb_w, fb_h = target.size
        win_w, win_h = self.size()
        sx, sy = fb_w / max(win_w, 1), fb_h / max(win_h, 1)
        overlays = []
        if viewing.skeleton_overlay:
            overlays = [
                kinematics_for(sizes[pose.hand]).frames(pose).position_m[0] for pose in hand_poses
            ]
        colours = node_colours(viewing.colouring == "fingers")
        for display, rect in zip(viewing.displays, layout.displays, strict=True):
            fb_rect = (int(rect.x * sx), int(rect.y * sy), int(rect.w * sx), int(rect.h * sy))
            if fb_rect[2] <= 0 or fb_rect[3] <= 0:
                continue
            camera = self.actions.rig[display.camera]
            style = RenderStyle(
                drawing=display.style,
                lighting=viewing.lighting,
                colors=viewing.colouring,
                background_rgb=viewing.background_rgb,
                point_size_px=3.0,
            )
            self.renderer.draw(drawn, camera, fb_rect, style, framebuffer=target)
            if overlays:
                x, y, w, h = fb_rect
                target.viewport = (x, fb_h - y - h, w, h)
                view = camera.resized((w, h))
                self.ctx.disable(moderngl.DEPTH_TEST)  # the overlay shows through the skin
                for overlay in overlays:
                    self.skeleton.draw(overlay, view.projection_gl @ view.modelview_gl, colours)

    def _draw_animation_display(self, layout: Layout, now_s: float) -> None:
        """The small lower-right display: an animated hand, stepped at ``ANIMATION_FPS``."""
        from vhand_live.render import RenderStyle

        rect = layout.animation
        fb_w, fb_h = self.platform.framebuffer_size
        win_w, win_h = self.size()
        sx, sy = fb_w / max(win_w, 1), fb_h / max(win_h, 1)
        margin = LABEL_MARGIN_PX
        fb_rect = (
            int((rect.x + margin) * sx),
            int((rect.y + margin) * sy),
            int((rect.w - 2 * margin) * sx),
            int((rect.h - 2 * margin) * sy),
        )
        if fb_rect[2] <= 0 or fb_rect[3] <= 0:
            return
        t_s = int(now_s * ANIMATION_FPS) / ANIMATION_FPS
        shown = self.actions.showcase(t_s)
        if shown is None:
            self.animation_label = ""
            return
        pose, self.animation_label = shown
        style = RenderStyle(lighting=self.state.viewing.lighting, background_rgb=(0.1, 0.1, 0.1))
        self.skins.prepare(pose.hand, self.actions.hand_sizes()[pose.hand])
        self.renderer.draw(
            pose, self.actions.rig[ANIMATION_CAMERA], fb_rect, style, framebuffer=self.ctx.screen
        )
        self.animation_frames += 1

    def _draw_widgets(self, layout: Layout) -> None:
        actions = self.actions
        draw_menu_bar(actions)
        self._label_displays(layout)
        fixed = (
            imgui.WindowFlags_.no_move
            | imgui.WindowFlags_.no_resize
            | imgui.WindowFlags_.no_collapse
            | imgui.WindowFlags_.no_title_bar
            | imgui.WindowFlags_.no_bring_to_front_on_focus
            # their background is a clear of the band below the displays (_clear_panels):
            # on llvmpipe a blended fill of that area costs several milliseconds a frame
            | imgui.WindowFlags_.no_background
        )
        p = layout.panels
        imgui.set_next_window_pos(imgui.ImVec2(p.x, p.y))
        imgui.set_next_window_size(imgui.ImVec2(p.w, p.h))
        imgui.begin("Control panels", None, fixed)
        draw_tabs(actions)
        imgui.end()
        s = layout.status
        imgui.set_next_window_pos(imgui.ImVec2(s.x, s.y))
        imgui.set_next_window_size(imgui.ImVec2(s.w, s.h))
        imgui.push_style_var(imgui.StyleVar_.window_padding, imgui.ImVec2(*STATUS_PADDING_PX))
        imgui.begin("Status", None, fixed | imgui.WindowFlags_.no_scrollbar)
        draw_status_bar(actions, self.average_frame_ms)
        imgui.end()
        imgui.pop_style_var()

    def _clear_panels(self, layout: Layout) -> None:
        """Paint the panels' and status bar's background: the window colour of the style."""
        fb_w, fb_h = self.platform.framebuffer_size
        sy = fb_h / max(self.size()[1], 1)
        bottom_of_displays = int(layout.panels.y * sy)
        colour = imgui.get_style().color_(imgui.Col_.window_bg)
        screen = self.ctx.screen
        screen.use()
        self.ctx.scissor = (0, 0, fb_w, fb_h - bottom_of_displays)
        screen.clear(colour.x, colour.y, colour.z, 1.0)
        self.ctx.scissor = None

    def _label_displays(self, layout: Layout) -> None:
        draw = imgui.get_background_draw_list()
        viewing = self.state.viewing
        labels = []
        for i, (display, rect) in enumerate(zip(viewing.displays, layout.displays, strict=True)):
            cam = self.actions.rig[display.camera]
            colour = imgui.get_color_u32(imgui.ImVec4(1.0, 1.0, 1.0, 0.85))
            area = "Large" if i == 0 else f"Small {i}"
            # the longest form that fits the area's width: small areas of a small window
            # would otherwise run their labels into the next area
            label = fit_label(
                (
                    f"{area}: camera {cam.id} ({cam.name}), {display.style}",
                    f"{area}: camera {cam.id}, {display.style}",
                    f"{area}: camera {cam.id}",
                    f"{'L' if i == 0 else f'S{i}'}: cam {cam.id}",
                ),
                rect.w - 2 * LABEL_MARGIN_PX,
                text_width,
            )
            labels.append(label)
            draw.add_text(imgui.ImVec2(rect.x + LABEL_MARGIN_PX, rect.y + 4), colour, label)
            if i == viewing.selected_display:
                border = imgui.get_color_u32(imgui.ImVec4(1.0, 0.8, 0.2, 1.0))
                draw.add_rect(
                    imgui.ImVec2(rect.x + 1, rect.y + 1),
                    imgui.ImVec2(rect.x + rect.w - 1, rect.y + rect.h - 1),
                    border,
                    thickness=2.0,
                )
        self.display_labels = labels
        if self.animation_label:
            a = layout.animation
            draw.add_text(
                imgui.ImVec2(a.x + 2 * LABEL_MARGIN_PX, a.y + LABEL_MARGIN_PX + 2),
                imgui.get_color_u32(imgui.ImVec4(1.0, 1.0, 1.0, 0.85)),
                fit_label((self.animation_label,), a.w - 4 * LABEL_MARGIN_PX, text_width),
            )

    def _mouse_on_displays(self, layout: Layout) -> None:
        """A click selects a display area (for the Viewing panel); on one showing the movable
        camera, a left drag orbits it and the wheel zooms it."""
        io = imgui.get_io()
        wheel, self.platform.scroll_y = self.platform.scroll_y, 0.0
        if io.want_capture_mouse:
            self._drag_from = None
            return
        mx, my = io.mouse_pos.x, io.mouse_pos.y
        over_movable = any(
            rect.contains(mx, my) and display.camera == 0
            for display, rect in zip(self.state.viewing.displays, layout.displays, strict=True)
        )
        if imgui.is_mouse_clicked(imgui.MouseButton_.left):
            for i, rect in enumerate(layout.displays):
                if rect.contains(mx, my):
                    self.actions.select_display(i)
        if wheel and over_movable:
            self.actions.attempt(self.actions.zoom_movable, wheel)
        if imgui.is_mouse_down(imgui.MouseButton_.left):
            if self._drag_from is None and over_movable:
                self._drag_from = (mx, my)
            elif self._drag_from is not None:
                dx, dy = mx - self._drag_from[0], my - self._drag_from[1]
                self.actions.attempt(self.actions.orbit_movable, dx, dy)
                self._drag_from = (mx, my)
        else:
            self._drag_from = None

    # ------------------------------------------------------------------ outputs
    def screenshot(self, rect: Rect | None = None) -> NDArray[np.uint8]:
        """Draw one frame and return its pixels: (H, W, 3) RGB, top row first; optionally only
        a window rectangle. (After a swap the back buffer's content is undefined, so the image
        is read before the swap of a frame drawn for it.)"""
        self._capture = True
        self.frame()
        image = self._captured
        assert image is not None
        self._captured = None
        if rect is not None:
            image = image[rect.y : rect.y + rect.h, rect.x : rect.x + rect.w]
        return np.ascontiguousarray(image)

    def _read_screen(self) -> NDArray[np.uint8]:
        fb_w, fb_h = self.platform.framebuffer_size
        data = self.ctx.screen.read(viewport=(0, 0, fb_w, fb_h), components=3, alignment=1)
        return np.frombuffer(data, dtype=np.uint8).reshape(fb_h, fb_w, 3)[::-1]

    def should_close(self) -> bool:
        """True once the user closed the window."""
        return bool(glfw.window_should_close(self.window))

    def run(self, seconds: float | None = None, max_fps: float = MAX_FPS) -> None:
        """Frame loop until the window closes (or ``seconds`` pass), at most ``max_fps``.

        The cap matters where swaps do not wait for a display (Xvfb, vsync off): the loop would
        otherwise spin a core the daemon and the renderer need. When nothing moves by itself
        the loop waits for input instead, refreshing a few times a second.
        """
        end = None if seconds is None else time.perf_counter() + seconds
        period = 1.0 / max_fps
        while not self.should_close():
            start = time.perf_counter()
            if end is not None and start >= end:
                break
            self.frame()
            rest = period - (time.perf_counter() - start)
            if self._idle():
                # Nothing else moves by itself: sleep until input arrives, or the animation
                # display's next step.
                glfw.wait_events_timeout(max(rest, 1.0 / ANIMATION_FPS))
            elif rest > 0:
                time.sleep(rest)

    def _idle(self) -> bool:
        """True when no frame would change without input: no playback, no daemon stream, no
        recording whose progress the panel shows."""
        return (
            not self.state.animation.playing
            and self.actions.link is None
            and self.actions.recording_job is None
        )

    def close(self) -> None:
        """Stop a running recording (its manifest lists the frames written, marked
        ``interrupted``), then release GL objects, ImGui and the window."""
        job = self.actions.recording_job
        if job is not None:
            job.cancel()
            job.wait()
            self.actions.tick(0.0)
        self._release_displays()
        self._blit.release()
        self._blit_program.release()
        self.skeleton.release()
        self.imgui_renderer.release()
        imgui.destroy_context(self._imgui)
        self.renderer.close()  # releases the context too
        glfw.destroy_window(self.window)
        glfw.terminate()

    def __enter__(self) -> GuiApp:
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.close()


assert NUM_DISPLAYS == 5
