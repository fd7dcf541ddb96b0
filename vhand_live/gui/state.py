"""Everything the GUI shows, as plain data: what the panels draw and what the actions change.

The widgets read this state and call :class:`~vhand_live.gui.actions.GuiActions` to change it;
nothing here touches OpenGL or ImGui, so a test can build, inspect and assert on it directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final, Literal

from vhand_live.db.records import Keyframe
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.skeleton import HandSize

DrawStyle = Literal["solid", "lines", "points"]
Lighting = Literal["phong", "diffuse"]
Colouring = Literal["skin", "fingers"]
Axis = Literal["x", "y", "z"]

DRAW_STYLES: Final[tuple[DrawStyle, ...]] = ("solid", "lines", "points")
LIGHTINGS: Final[tuple[Lighting, ...]] = ("phong", "diffuse")
COLOURINGS: Final[tuple[Colouring, ...]] = ("skin", "fingers")
AXES: Final[tuple[Axis, ...]] = ("x", "y", "z")
NUM_DISPLAYS: Final = 5  # figure 1: one large display area and four small ones
NUM_CAMERAS: Final = 9  # camera 0 movable, 1-8 at the rig box's corners
PANELS: Final = (
    "Viewing",
    "Thumb control",
    "Finger control",
    "Wrist control",
    "Gestures",
    "Animation",
    "Recording",
)


@dataclass
class DisplayArea:
    """One display area: the camera it shows and how the hand is drawn in it."""

    camera: int
    style: DrawStyle = "solid"


@dataclass
class ViewingState:
    """The Viewing panel (figure 4)."""

    displays: list[DisplayArea] = field(
        default_factory=lambda: [DisplayArea(c) for c in (0, 1, 3, 6, 8)]
    )
    selected_display: int = 0
    lighting: Lighting = "phong"
    colouring: Colouring = "skin"
    background_rgb: tuple[float, float, float] = (0.18, 0.22, 0.28)
    rotation_axis: Axis = "y"
    skeleton_overlay: bool = False  # draw the 21 keypoints and bones over the mesh
    rotation_dial_deg: float = 0.0  # the "Camera rot" dial; turning it turns the camera


@dataclass
class HandSettings:
    """The Hand menu: constraints, size, side. The size is the edited hand's; the other hand
    of a pair may have its own (``other_size``)."""

    constraints_on: bool = True
    size_preset: str | None = "male-p50"  # None when a custom size is in use
    custom_length_mm: float = 193.0
    custom_breadth_mm: float = 88.0
    # the hand not edited, when its size is not the menu's (a two-hand gesture or animation
    # loaded, a two-hand daemon's channels, the menu used on the other hand); None: the same
    other_size: HandSize | None = None


@dataclass
class GestureBrowser:
    """The Gestures panel (figure 6): the selection and the text fields."""

    selected: tuple[str, str] | None = None  # (group, name)
    save_group: str = "my-gestures"
    save_name: str = "gesture-1"
    rename_to: str = ""
    confirm_delete: tuple[str, str] | None = None  # awaiting "really delete?"
    selected_size: str = ""  # the selected gesture's hand size(s), as the panel shows them
    tree: dict[str, list[str]] = field(default_factory=dict)  # group -> gesture names
    animation_tree: dict[str, list[str]] = field(default_factory=dict)


@dataclass
class AnimationEditor:
    """The Animation panel (figure 7): the animation being built, and its playback."""

    group: str = "my-animations"
    name: str = "animation-1"
    keyframes: list[Keyframe] = field(default_factory=list)
    selected: int | None = None  # the keyframe after which "Copy" inserts
    start_time_s: float = 0.0  # the "start time" field under Edit
    speed: float = 1.0  # "Speed X"
    playing: bool = False
    play_time_s: float = 0.0


@dataclass
class RecordingSettings:
    """The Recording panel (figure 8)."""

    cameras: list[bool] = field(default_factory=lambda: [c == 0 for c in range(NUM_CAMERAS)])
    width: int = 640
    height: int = 480
    out_dir: str = "recordings/take-1"
    prefix: str = "hand"
    source: Literal["pose", "animation"] = "pose"  # record the current pose or the animation
    frames: int = 3
    fps: float = 20.0
    depth: bool = False
    masks: bool = False
    overwrite: bool = False  # replace an existing recording in the folder
    running: bool = False  # a recording runs in the background (the panel offers Cancel)
    progress: float = 0.0  # 0..1 of the running or last recording
    message: str = ""
    last_manifest: str | None = None


@dataclass
class Status:
    """The status bar: where poses come from and how the live loop is doing."""

    source: str = "standalone"
    rate_hz: float = 0.0
    latency_ms: float | None = None
    corrections: dict[str, float] = field(default_factory=dict)
    recording: str = "idle"
    message: str = ""  # the last action's result or error, shown until replaced


@dataclass
class GuiState:
    """The whole GUI: the hand being shown plus every panel's state."""

    pose: HandPose = field(default_factory=HandPose.rest)  # the hand the panels edit
    # the other hand, shown beside the edited one (a two-hand daemon, a two-hand gesture, the
    # Hand menu's "Both hands"); None when one hand is shown
    other_pose: HandPose | None = None
    hand: HandSettings = field(default_factory=HandSettings)
    viewing: ViewingState = field(default_factory=ViewingState)
    gestures: GestureBrowser = field(default_factory=GestureBrowser)
    animation: AnimationEditor = field(default_factory=AnimationEditor)
    recording: RecordingSettings = field(default_factory=RecordingSettings)
    status: Status = field(default_factory=Status)
    active_panel: str = "Finger control"
    requested_panel: str | None = None  # set by actions/tests to switch tabs on the next frame
    selected_finger: str = "index"
    follow_stream: bool = True  # attached mode: show the daemon's poses

    @property
    def side(self) -> Hand:
        """Which hand is shown (with two, the one the panels edit)."""
        return self.pose.hand

    @property
    def shown_hands(self) -> tuple[Hand, ...]:
        """The hands on screen, the edited one first."""
        return (self.side,) if self.other_pose is None else (self.side, self.other_pose.hand)
