"""Configuration of ``vhand serve``: dataclasses, a TOML loader and CLI overrides, validated once.

The example file ``examples/vhand.toml`` documents every key; the tests load it. Errors are
:class:`~vhand_live.errors.ConfigError` and name the key, e.g. ``twin.fps must be a number > 0,
got 'fast'`` (the words of :mod:`vhand_live.checks`, as every boundary says them).
"""

from __future__ import annotations

import ipaddress
import logging
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Literal, TypeVar
from urllib.parse import urlsplit

from vhand_live.checks import (
    CONFIG_ERROR,
    check_bool,
    check_int,
    check_map,
    check_number,
    check_str,
)
from vhand_live.errors import ConfigError
from vhand_live.model.pose import HANDS, Hand
from vhand_live.wire import DEFAULT_CONTROL, DEFAULT_OBSERVE, DEFAULT_PUB, MAX_MESSAGE_BYTES

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from vhand_live.constraints import ConstraintConfig as EngineConstraints

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, packaged separately
    import tomli as tomllib

SourceKind = Literal["observation", "device", "playback", "sim", "manual", "none"]


@dataclass(frozen=True)
class SourceSpec:
    """A parsed ``--source`` value.

    ``observation`` -> the ZeroMQ observation stream; ``DRIVER:URL`` -> a glove driver on a port
    or URL; ``playback:GROUP/NAME`` -> a database gesture or animation; ``sim:DRIVER`` -> a
    simulated glove of that driver behind a pseudo-terminal; ``manual`` -> a pose held by hand
    (the ``set_pose`` control command; starts from the last published pose); ``none`` -> no
    source (control only).
    """

    kind: SourceKind
    driver: str = ""
    target: str = ""

    @property
    def label(self) -> str:
        """The ``source`` field of published poses."""
        if self.kind in ("observation", "manual", "none"):
            return self.kind
        if self.kind == "device":
            return f"{self.driver}:{self.target}"
        if self.kind == "sim":
            return f"sim:{self.driver}"
        return f"playback:{self.target}"


def parse_source(spec: str, key: str = "source.spec") -> SourceSpec:
    """Parse a source string (see :class:`SourceSpec`); a :class:`ConfigError` names ``key``."""
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(
            f"{key}: expected 'observation', 'DRIVER:URL', 'playback:GROUP/NAME', "
            f"'sim:DRIVER', 'manual' or 'none', got {spec!r}"
        )
    spec = spec.strip()
    if spec in ("observation", "manual", "none"):
        return SourceSpec(spec)  # type: ignore[arg-type]
    head, sep, rest = spec.partition(":")
    if not sep or not head or not rest:
        raise ConfigError(
            f"{key}: expected 'observation', 'DRIVER:URL', 'playback:GROUP/NAME', "
            f"'sim:DRIVER', 'manual' or 'none', got {spec!r}"
        )
    if head == "playback":
        if rest.count("/") != 1 or rest.startswith("/") or rest.endswith("/"):
            raise ConfigError(f"{key}: playback needs GROUP/NAME, got {rest!r}")
        return SourceSpec("playback", target=rest)
    if head == "sim":
        return SourceSpec("sim", driver=rest)
    return SourceSpec("device", driver=head, target=rest)


def check_driver_options(source: SourceConfig) -> None:
    """``[source.options]`` checked against the glove driver's own option specs (its class
    says which options it, its calibration and its simulator read), before anything starts;
    a bad or unknown option is a :class:`ConfigError` naming ``source.options.KEY``."""
    spec = source.parsed
    if spec.kind not in ("device", "sim"):
        return
    from vhand_live.devices import driver_class

    cls = driver_class(spec.driver)
    cls.check_options(source.options, prefix="source.options.")
    if spec.kind == "sim" and cls.simulator is None:
        raise ConfigError(f"source.spec: driver {spec.driver!r} has no simulated glove (sim:)")


# playback sampling: above 1 kHz nothing downstream (a 100 Hz display, a 30 Hz vision rig) gains
PLAYBACK_FPS_RANGE = (1.0, 1000.0)


@dataclass(frozen=True)
class SourceConfig:
    """``[source]``. ``reconnect_*_s`` None = the device layer's own backoff (0.05 s doubling
    to 0.4 s, so a replugged glove is back within 1 s). ``options`` go to the glove driver and
    to its default calibration (``analog_max``, ``sensors``, ``variant``, ``profile``, ...)."""

    spec: str = "observation"
    hand: Hand = "right"
    stale_after_s: float = 0.5
    reconnect_min_s: float | None = None
    reconnect_max_s: float | None = None
    playback_loop: bool = True
    playback_speed: float = 1.0
    playback_fps: float = 60.0
    sim_rate_hz: float = 100.0
    # observations stamped further than this from the daemon's clock are dropped (0: no check)
    max_clock_skew_s: float = 3600.0
    calibration: str = ""
    options: Mapping[str, str | int | float | bool] = field(default_factory=dict)
    # with both hands on the observation stream: sides by identity tracking across frames
    # (vhand_live.vision.hand_identity), not by each message's own (unreliable) ``hand``
    track_hands: bool = True
    # where observations' pixel keypoints sit on the hand (vhand_live.vision.landmarks):
    # "mediapipe" (MediaPipe Hands' landmarks), "joints" (the model's joint centres) or the
    # path of a landmark-model JSON file
    landmarks: str = "mediapipe"
    # the hand size a keypoint fit uses: "" estimates it from the keypoints (the first frames),
    # a preset name (as [model] size) fixes it, e.g. when the tracked person's size is known
    fit_size: str = ""
    # the learned pose prior's weight in a one-view pixel fit (vhand_live.fitting.pose_prior):
    # one standard deviation costs as much as a keypoint missed by this many mm; 0 = off
    # (the default is vision.fitting.ONE_VIEW_POSE_PRIOR_MM's; a test checks they agree)
    one_view_pose_prior_mm: float = 2.5

    def __post_init__(self) -> None:
        from vhand_live.model.skeleton import HAND_SIZE_PRESETS

        if self.fit_size and self.fit_size not in HAND_SIZE_PRESETS:
            raise ConfigError(
                f"source.fit_size: expected '' (estimate) or one of "
                f"{', '.join(sorted(HAND_SIZE_PRESETS))}, got {self.fit_size!r}"
            )
        if self.landmarks not in ("mediapipe", "joints") and not self.landmarks.endswith(".json"):
            raise ConfigError(
                "source.landmarks: expected 'mediapipe', 'joints' or a landmark-model .json "
                f"file, got {self.landmarks!r}"
            )

    @property
    def parsed(self) -> SourceSpec:
        return parse_source(self.spec)


@dataclass(frozen=True)
class EndpointConfig:
    pub: str = DEFAULT_PUB
    observe: str = DEFAULT_OBSERVE
    control: str = DEFAULT_CONTROL
    allow_remote: bool = False
    curve_server_secret_file: str = ""
    curve_clients_dir: str = ""
    send_hwm: int = 1000
    max_message_bytes: int = MAX_MESSAGE_BYTES


@dataclass(frozen=True)
class ModelConfig:
    size: str = "male-p50"


@dataclass(frozen=True)
class ConstraintSection:
    """``[constraints]``: ``enabled``, and the rules the engine enforces -- every other key of
    the table, read by :meth:`vhand_live.constraints.ConstraintConfig.from_mapping` (see
    ``vhand_live/constraints/constraints.example.toml``). ``rules`` None = the engine's
    default, the streaming preset."""

    enabled: bool = True
    rules: EngineConstraints | None = None


@dataclass(frozen=True)
class SmoothingConfig:
    """One Euro filter (Casiez et al. 2012, glove_protocols.md section 6): ``min_cutoff_hz`` is
    the paper's default; ``beta`` (per deg/s) is the smoother's own default, which lets fast
    finger motion through with little lag where beta 0 would be a plain 1 Hz low-pass."""

    enabled: bool = True
    min_cutoff_hz: float = 1.0
    beta: float = 0.02
    d_cutoff_hz: float = 1.0


# ``[twin] priority``: the twin process's scheduling (vhand_live.daemon.twin.set_priority)
TWIN_PRIORITIES = ("idle", "low", "normal")


@dataclass(frozen=True)
class TwinConfig:
    """``[twin]``. ``priority`` and ``render_threads`` keep the twin off the hot path's cores
    (``vhand_live.daemon.twin``): ``idle`` runs every thread of its process in the idle
    scheduling class, ``low`` at nice +5, ``normal`` as the daemon; ``render_threads`` is the
    number of raster threads of a CPU rasteriser (Mesa llvmpipe; 0 = the twin's own thread):
    the twin process sets ``LP_NUM_THREADS`` from it, so an ``LP_NUM_THREADS`` in the daemon's
    environment does not reach the twin (set this key instead). ``frame_pieces``: each frame's
    skinning and draws in this many parts with a scheduling point between them
    (``Renderer.set_frame_pieces``; 1 = in one go)."""

    enabled: bool = True
    headless: bool = False
    size: tuple[int, int] = (640, 480)
    fps: float = 30.0
    cameras: tuple[int, ...] = (0,)
    priority: str = "idle"
    render_threads: int = 0
    frame_pieces: int = 32


@dataclass(frozen=True)
class RecordingConfig:
    """``[recording]``. ``dir`` is the recording root (``~`` expanded, relative to the daemon's
    working directory): ``record_start`` writes under it, or under one of ``allowed_dirs``."""

    dir: str = "recordings"
    allowed_dirs: tuple[str, ...] = ()
    cameras: tuple[int, ...] = (0, 3, 5)
    # () = the twin's size ([twin] size): a smaller image than the twin's shows the hand small
    size: tuple[int, ...] = ()
    fps: float = 10.0
    max_frames: int = 0
    depth: bool = False  # also write depth images (16-bit PNG, mm)
    masks: bool = False  # also write part-label masks


@dataclass(frozen=True)
class DatabaseConfig:
    """``[database]``: ``url`` (a shared ``postgresql://user@host/dbname``) or ``path`` (a
    SQLite file), not both; both empty = ``$VHAND_DB``, else the per-user SQLite file."""

    path: str = ""
    url: str = ""

    @property
    def target(self) -> str:
        """What ``GestureDB.open`` gets ("" = its default)."""
        return self.url or self.path

    def check(self) -> None:
        from vhand_live.db.location import is_database_url

        if self.url and self.path:
            raise ConfigError("database: give url or path, not both")
        if self.url and not is_database_url(self.url):
            raise ConfigError(
                f"database.url: expected postgresql://user@host/dbname, got {self.url!r}"
            )

    @classmethod
    def for_target(cls, target: str) -> DatabaseConfig:
        """A ``--db`` value: a ``postgresql://`` URL or a SQLite path."""
        from vhand_live.db.location import is_database_url

        return cls(url=target) if is_database_url(target) else cls(path=target)


@dataclass(frozen=True)
class LogConfig:
    rate_limit_s: float = 5.0


@dataclass(frozen=True)
class HandSection:
    """``[hands.right]`` / ``[hands.left]``: one hand channel's source (the keys of ``[source]``,
    whose values it starts from), ``size`` (as ``[model] size``) and its own ``[hands.X.smoothing]``
    and ``[hands.X.constraints]`` tables (starting from ``[smoothing]`` / ``[constraints]``)."""

    source: SourceConfig
    model: ModelConfig
    constraints: ConstraintSection
    smoothing: SmoothingConfig


@dataclass(frozen=True)
class DaemonConfig:
    """Everything ``vhand serve`` needs; each field is a ``[section]`` of the TOML file.

    ``hands`` empty: one hand, ``[source]`` with its ``hand``; else one channel per entry
    (:meth:`hand_configs`), and ``[source]`` only holds the defaults of the hands' tables.
    """

    source: SourceConfig = field(default_factory=SourceConfig)
    endpoints: EndpointConfig = field(default_factory=EndpointConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    constraints: ConstraintSection = field(default_factory=ConstraintSection)
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    database: DatabaseConfig = field(default_factory=DatabaseConfig)
    log: LogConfig = field(default_factory=LogConfig)
    hands: Mapping[Hand, HandSection] = field(default_factory=dict)

    def hand_configs(self) -> dict[Hand, DaemonConfig]:
        """The configuration of each hand channel, right first: this one for a one-hand
        config, else this one with the hand's source, model, constraints and smoothing."""
        if not self.hands:
            return {self.source.hand: self}
        return {
            hand: replace(
                self,
                source=section.source,
                model=section.model,
                constraints=section.constraints,
                smoothing=section.smoothing,
                hands={},
            )
            for hand in HANDS
            if (section := self.hands.get(hand)) is not None
        }

    def validate(self) -> DaemonConfig:
        """Cross-field checks; returns ``self`` or raises :class:`ConfigError`."""
        for hand, section in self.hands.items():
            if hand not in HANDS:
                raise ConfigError(f"hands.{hand}: expected [hands.right] or [hands.left]")
            try:
                replace(self, source=section.source, model=section.model, hands={}).validate()
            except ConfigError as exc:
                # the hand's own keys, named as its table: hands.left: model.size: ...
                raise ConfigError(f"hands.{hand}: {exc}") from None
        self.source.parsed  # noqa: B018 (parsing is the check)
        check_driver_options(self.source)
        self.database.check()
        if self.source.hand not in HANDS:
            raise ConfigError(f"source.hand: expected 'right' or 'left', got {self.source.hand!r}")
        lo, hi = self.source.reconnect_min_s, self.source.reconnect_max_s
        if lo is not None and hi is not None and hi < lo:
            raise ConfigError("source.reconnect_max_s: must be >= source.reconnect_min_s")
        ep = self.endpoints
        seen: dict[str, str] = {}
        for key in ("pub", "observe", "control"):
            url = getattr(ep, key)
            check_endpoint(url, f"endpoints.{key}", allow_remote=ep.allow_remote)
            if url in seen and not url.endswith(":*"):
                raise ConfigError(f"endpoints.{key}: same endpoint as endpoints.{seen[url]}: {url}")
            seen[url] = key
        if bool(ep.curve_server_secret_file) != bool(ep.curve_clients_dir):
            raise ConfigError(
                "endpoints.curve_server_secret_file and endpoints.curve_clients_dir go together"
            )
        from vhand_live.model.skeleton import HAND_SIZE_PRESETS

        if self.model.size not in HAND_SIZE_PRESETS:
            raise ConfigError(
                f"model.size: expected one of {', '.join(sorted(HAND_SIZE_PRESETS))}, "
                f"got {self.model.size!r}"
            )
        for key, cams in (
            ("twin.cameras", self.twin.cameras),
            ("recording.cameras", self.recording.cameras),
        ):
            if not cams or any(c < 0 or c > 8 for c in cams):
                raise ConfigError(f"{key}: expected camera ids 0..8, got {list(cams)}")
        self._check_ranges()
        if not self.recording.dir.strip() or not self.recording.dir.isprintable():
            raise ConfigError(f"recording.dir: expected a folder name, got {self.recording.dir!r}")
        if self.twin.priority not in TWIN_PRIORITIES:
            raise ConfigError(
                f"twin.priority: expected one of {', '.join(TWIN_PRIORITIES)}, "
                f"got {self.twin.priority!r}"
            )
        if len(self.twin.cameras) > 5:
            raise ConfigError(
                f"twin.cameras: at most 5 display areas, got {len(self.twin.cameras)}"
            )
        return self

    def _check_ranges(self) -> None:
        """Upper bounds the loader's ``>= 0`` checks leave open: a rate of 1e9 per second or
        an image of 100,000 pixels is a typo that would spin a loop or exhaust memory. The
        same ranges as the control commands (:mod:`vhand_live.daemon.checks`)."""
        from vhand_live.daemon import checks

        src, twin, rec = self.source, self.twin, self.recording
        for key, value, (lo, hi) in (
            ("source.playback_speed", src.playback_speed, checks.PLAY_SPEED_RANGE),
            ("source.playback_fps", src.playback_fps, PLAYBACK_FPS_RANGE),
            ("twin.fps", twin.fps, checks.RECORD_FPS_RANGE),
            ("recording.fps", rec.fps, checks.RECORD_FPS_RANGE),
        ):
            check_number(value, key, lo, hi, error=CONFIG_ERROR)
        lo_px, hi_px = checks.RECORD_SIZE_RANGE_PX
        for key, size in (("twin.size", twin.size), ("recording.size", rec.size)):
            for side in size:
                check_int(side, key, lo_px, hi_px, error=CONFIG_ERROR)
        check_int(
            rec.max_frames, "recording.max_frames", 0, checks.RECORD_MAX_FRAMES, error=CONFIG_ERROR
        )
        # a typo guard: more raster threads than cores only queue behind each other
        check_int(twin.render_threads, "twin.render_threads", 0, 64, error=CONFIG_ERROR)
        # a piece of a hand's draw is ~250 triangles at 32; far finer only adds calls
        check_int(twin.frame_pieces, "twin.frame_pieces", 1, 1024, error=CONFIG_ERROR)


def check_endpoint(url: str, key: str, *, allow_remote: bool) -> None:
    """Refuse malformed endpoints and, unless ``allow_remote``, any bind beyond loopback."""
    if not isinstance(url, str):
        raise ConfigError(f"{key}: expected an endpoint string, got {url!r}")
    if url.startswith("ipc://") or url.startswith("inproc://"):
        return
    parts = urlsplit(url)
    if parts.scheme != "tcp" or not parts.hostname or ":" not in parts.netloc:
        raise ConfigError(f"{key}: expected 'tcp://HOST:PORT' (or ipc://, inproc://), got {url!r}")
    port = parts.netloc.rsplit(":", 1)[1]
    if port != "*" and not (port.isdigit() and 0 < int(port) < 65536):
        raise ConfigError(f"{key}: port must be 1..65535 or '*', got {port!r}")
    host = parts.hostname
    if host == "localhost":
        return
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback and not allow_remote:
        raise ConfigError(
            f"{key}: {url} binds beyond loopback; set endpoints.allow_remote = true "
            "(and CURVE keys) to allow it"
        )


# ------------------------------------------------------------------------------------ loading
_T = TypeVar("_T")
# Keys whose zero would make no sense (a rate, a period, a cutoff); the others may be 0.
_POSITIVE = frozenset(
    {
        "source.stale_after_s",
        "source.reconnect_min_s",
        "source.reconnect_max_s",
        "source.playback_speed",
        "source.playback_fps",
        "source.sim_rate_hz",
        "smoothing.min_cutoff_hz",
        "smoothing.d_cutoff_hz",
        "twin.fps",
        "recording.fps",
        "log.rate_limit_s",
    }
)


# Keys whose value is a list of strings (the other list keys hold integers).
_TEXT_LISTS = frozenset({"recording.allowed_dirs"})


def _coerce(value: Any, default: Any, key: str) -> Any:
    """``value`` converted to the type of ``default``, or a ConfigError naming ``key``.

    A None default stands for an optional number > 0; a dict default for a table of scalars.
    """
    error = CONFIG_ERROR
    if default is None:
        return check_number(value, key, 0.0, above=True, error=error)
    if isinstance(default, dict):
        table = check_map(value, key, "a table", error=error)
        for name, item in table.items():
            if not isinstance(item, (str, int, float, bool)):
                raise ConfigError(f"{key}.{name} must be a string, number or boolean, got {item!r}")
        return dict(table)
    if isinstance(default, bool):
        return check_bool(value, key, error=error)
    if isinstance(default, int):
        return check_int(value, key, 0, error=error)
    if isinstance(default, float):
        # TOML has inf and nan: neither is a rate, a period or a cutoff
        return check_number(value, key, 0.0, above=key in _POSITIVE, error=error)
    if isinstance(default, str):
        return check_str(value, key, error=error)
    if key in _TEXT_LISTS:
        if not isinstance(value, list) or not all(
            isinstance(v, str) and v.strip() and v.isprintable() for v in value
        ):
            raise ConfigError(f"{key} must be a list of folder names, got {value!r}")
        return tuple(value)
    if isinstance(default, tuple):
        if not isinstance(value, list):
            raise ConfigError(f"{key} must be a list of integers >= 0, got {value!r}")
        items = tuple(check_int(v, key, 0, error=error) for v in value)
        if key.endswith(".size") and (len(items) != 2 or min(items) <= 0):
            raise ConfigError(f"{key} must be [width, height] in pixels, got {value!r}")
        return items
    raise ConfigError(f"{key}: unsupported value {value!r}")


def _section(cls: type[_T], data: object, name: str) -> _T:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{name}: expected a [{name}] table, got {data!r}")
    defaults = cls()
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    for key in data:
        if key not in known:
            raise ConfigError(
                f"{name}.{key}: unknown key; expected one of {', '.join(sorted(known))}"
            )
    values = {
        key: _coerce(value, getattr(defaults, key), f"{name}.{key}") for key, value in data.items()
    }
    return replace(defaults, **values)  # type: ignore[type-var]


def _constraint_section(data: object) -> ConstraintSection:
    """``[constraints]``: ``enabled`` here, the rest checked by the engine's config (its errors
    name the key, e.g. ``constraints.limits_deg.index_mcp_flex``)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"constraints: expected a [constraints] table, got {data!r}")
    enabled = _coerce(data.get("enabled", True), True, "constraints.enabled")
    rules = {key: value for key, value in data.items() if key != "enabled"}
    if not rules:
        return ConstraintSection(enabled)
    from vhand_live.constraints import ConstraintConfig as EngineConstraints

    return ConstraintSection(enabled, EngineConstraints.from_mapping(rules))


def _hand_sections(data: object, base: DaemonConfig) -> dict[Hand, HandSection]:
    """``[hands.right]`` / ``[hands.left]``, each starting from ``base``'s sections."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"hands: expected [hands.right] / [hands.left] tables, got {data!r}")
    out: dict[Hand, HandSection] = {}
    for hand, table in data.items():
        key = f"hands.{hand}"
        if hand not in HANDS:
            raise ConfigError(f"{key}: unknown hand; expected [hands.right] or [hands.left]")
        if not isinstance(table, Mapping):
            raise ConfigError(f"{key}: expected a table, got {table!r}")
        rest = dict(table)
        if "hand" in rest:
            raise ConfigError(f"{key}.hand: the table's name gives the hand")
        size = _coerce(rest.pop("size", base.model.size), "", f"{key}.size")
        smoothing = _section(SmoothingConfig, rest.pop("smoothing", {}), f"{key}.smoothing")
        smoothing_given = {
            f.name: getattr(smoothing, f.name)
            for f in fields(SmoothingConfig)
            if f.name in table.get("smoothing", {})
        }
        constraints = (
            _constraint_section(rest.pop("constraints"))
            if "constraints" in rest
            else base.constraints
        )
        source = _section(SourceConfig, rest, key)
        given = {k: getattr(source, k) for k in rest}
        out[hand] = HandSection(
            source=replace(base.source, **given, hand=hand),
            model=replace(base.model, size=size),
            constraints=constraints,
            smoothing=replace(base.smoothing, **smoothing_given),
        )
    return out


def config_from_mapping(data: Mapping[str, Any]) -> DaemonConfig:
    """A validated :class:`DaemonConfig` from the parsed TOML tables."""
    sections = {f.name: f for f in fields(DaemonConfig)}
    for name in data:
        if name not in sections:
            raise ConfigError(f"{name}: unknown section; expected one of {', '.join(sections)}")
    base = DaemonConfig()
    data = _without_retired_keys(data)
    values: dict[str, Any] = {
        name: _constraint_section(table)
        if name == "constraints"
        else _section(type(getattr(base, name)), table, name)
        for name, table in data.items()
        if name != "hands"
    }
    cfg = replace(base, **values)
    if "hands" in data:
        cfg = replace(cfg, hands=_hand_sections(data["hands"], cfg))
    return cfg.validate()


# Keys an older vhand.toml may hold that no longer do anything: accepted, ignored, warned of.
RETIRED_KEYS: Final[dict[tuple[str, str], str]] = {
    ("twin", "hand"): "the twin draws every hand that runs",
}


def _without_retired_keys(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """``data`` without the :data:`RETIRED_KEYS` (one warning line each), so that a config
    written for an earlier version keeps loading."""
    out = dict(data)
    for (section, key), why in RETIRED_KEYS.items():
        table = out.get(section)
        if isinstance(table, Mapping) and key in table:
            log.warning("%s.%s is no longer used (%s); ignored", section, key, why)
            out[section] = {k: v for k, v in table.items() if k != key}
    return out


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate a TOML configuration file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {str(p)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    try:
        return config_from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def with_overrides(
    cfg: DaemonConfig,
    *,
    source: str | list[str] | None = None,
    pub: str | None = None,
    observe: str | None = None,
    control: str | None = None,
    headless: bool = False,
    no_render: bool = False,
    database: str | None = None,
) -> DaemonConfig:
    """``cfg`` with the CLI flags applied (flags win over the file), validated again.

    ``source``: one spec, or the list of ``--source`` values: a bare ``SRC`` (one hand, with
    ``[source] hand``) or ``right=SRC`` / ``left=SRC`` (a channel per named hand).
    """
    sources = [source] if isinstance(source, str) else list(source or [])
    src, hands = cfg.source, dict(cfg.hands)
    named: dict[Hand, str] = {}
    for value in sources:
        side, sep, spec = value.partition("=")
        if sep and side not in HANDS and side.isidentifier():  # a word, not a URL's "key=value"
            raise ConfigError(
                f"--source: name the hand as right= or left= (right=SRC), got {side + '='!r}"
            )
        if sep and side in HANDS:
            hand = side
            if hand in named:
                raise ConfigError(f"--source: {hand}= given twice")
            named[hand] = spec
        elif len(sources) > 1:
            raise ConfigError(
                f"--source: with more than one source each names its hand (right=SRC, "
                f"left=SRC), got {value!r}"
            )
        elif hands:
            raise ConfigError(
                f"--source: the config has [hands.*] tables; name the hand (right={value})"
            )
        else:
            src = replace(src, spec=value)
    for hand, spec in named.items():
        section = hands.get(hand)
        if section is None:
            section = HandSection(
                replace(src, hand=hand), cfg.model, cfg.constraints, cfg.smoothing
            )
        hands[hand] = replace(section, source=replace(section.source, spec=spec))
    ep = cfg.endpoints
    ep = replace(
        ep,
        pub=pub or ep.pub,
        observe=observe or ep.observe,
        control=control or ep.control,
    )
    twin = cfg.twin
    if headless:
        twin = replace(twin, headless=True)
    if no_render:
        twin = replace(twin, enabled=False)
    db = cfg.database if database is None else DatabaseConfig.for_target(database)
    return replace(cfg, source=src, endpoints=ep, twin=twin, database=db, hands=hands).validate()
