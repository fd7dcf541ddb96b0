"""The ``check_*`` validators of every boundary: config files, control fields, wire messages,
poses, database imports.

Each check takes a value that came from outside (a file, a socket, a flag, a caller), returns it
as the plain type the code works with (``float``, ``int``, ``bool``, ``str``, a float64 array of
a known shape), or refuses it with one line that names the field, says what was expected and
quotes what came. The words are the same everywhere; only the error type differs by boundary, so
each check raises through ``error``: a callable ``(kind, message) -> Exception``.
:class:`~vhand_live.wire.WireError` has that signature (its ``kind`` is what the daemon counts
drops by); :func:`raising` adapts an error that takes only a message (``ConfigError``,
``PoseError``). ``kind`` is ``KIND_NON_FINITE`` for a NaN or infinity and ``KIND_FIELD`` for
anything else (both in :mod:`vhand_live.errors`).

This module is a leaf (numpy and the exception tree only), so that any floor can use it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Collection, Mapping
from typing import Any, Final, TypeVar

import numpy as np
from numpy.typing import DTypeLike, NDArray

from vhand_live.errors import KIND_FIELD, KIND_NON_FINITE, ConfigError, PoseError, VHandError

ErrorFactory = Callable[[str, str], Exception]
# an expected shape: ints, or None where any length is allowed
Shape = tuple[int | None, ...]
_T = TypeVar("_T")

_NUMBER_TYPES: Final = (int, float, np.integer, np.floating)
_CONTROL_CHARS: Final = re.compile(r"[\x00-\x1f\x7f]")


class CheckError(VHandError, ValueError):
    """A value refused by a check that was given no ``error`` of its boundary."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def raising(cls: Callable[[str], Exception], prefix: str = "") -> ErrorFactory:
    """The ``error`` argument for an exception class that takes only its message; ``prefix``
    goes before the message (where in a document the value sat)."""

    def make(kind: str, message: str) -> Exception:
        return cls(prefix + message)

    return make


# the ``error`` of the config loaders and the control-command checks, and of the pose's checks
CONFIG_ERROR: Final[ErrorFactory] = raising(ConfigError)
POSE_ERROR: Final[ErrorFactory] = raising(PoseError)


def _range_text(what: str, lo: float | None, hi: float | None, *, above: bool = False) -> str:
    """``"a number in [lo, hi]"`` and its one-sided forms; ints as they are, floats by ``:g``."""

    def text(v: float) -> str:
        return str(v) if isinstance(v, int) else f"{v:g}"

    if lo is not None and hi is not None:
        return f"{what} in {'(' if above else '['}{text(lo)}, {text(hi)}]"
    if lo is not None:
        return f"{what} {'>' if above else '>='} {text(lo)}"
    if hi is not None:
        return f"{what} <= {text(hi)}"
    return what


def check_number(
    value: object,
    name: str,
    lo: float | None = None,
    hi: float | None = None,
    *,
    above: bool = False,
    error: ErrorFactory = CheckError,
) -> float:
    """``value`` as a float if it is a finite number (not a bool) in ``[lo, hi]``; ``above``
    makes ``lo`` exclusive (``> lo``)."""
    # the range's text only for an error: a decoded message checks ~30 numbers
    if isinstance(value, bool) or not isinstance(value, _NUMBER_TYPES):
        wanted = _range_text("a number", lo, hi, above=above)
        raise error(KIND_FIELD, f"{name} must be {wanted}, got {value!r:.60}")
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range (JSON can carry one)
        raise error(KIND_NON_FINITE, f"{name} is not finite: {value!r:.60}") from None
    if not math.isfinite(number):
        raise error(KIND_NON_FINITE, f"{name} is not finite: {value!r}")
    if (lo is not None and (number <= lo if above else number < lo)) or (
        hi is not None and number > hi
    ):
        wanted = _range_text("a number", lo, hi, above=above)
        raise error(KIND_FIELD, f"{name} must be {wanted}, got {value!r:.60}")
    return number


def check_int(
    value: object,
    name: str,
    lo: int | None = None,
    hi: int | None = None,
    *,
    error: ErrorFactory = CheckError,
) -> int:
    """``value`` as an int if it is an integer (not a bool) in ``[lo, hi]``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or (lo is not None and value < lo)
        or (hi is not None and value > hi)
    ):
        wanted = _range_text("an integer", lo, hi)
        raise error(KIND_FIELD, f"{name} must be {wanted}, got {value!r:.60}")
    return int(value)


def check_bool(value: object, name: str, *, error: ErrorFactory = CheckError) -> bool:
    """``value`` if it is true or false (the text ``"false"`` is not a way to say false)."""
    if not isinstance(value, (bool, np.bool_)):
        raise error(KIND_FIELD, f"{name} must be true or false, got {value!r:.60}")
    return bool(value)


def check_str(
    value: object,
    name: str,
    *,
    plain: bool = False,
    error: ErrorFactory = CheckError,
) -> str:
    """``value`` if it is a string; ``plain`` also requires it non-empty and free of control
    characters (newline, tab, NUL, ...), as names and folders must be."""
    if not isinstance(value, str):
        raise error(KIND_FIELD, f"{name} must be a string, got {value!r:.60}")
    if plain and (not value or _CONTROL_CHARS.search(value)):
        raise error(
            KIND_FIELD, f"{name} must be text without control characters, got {value!r:.80}"
        )
    return value


def check_choice(
    value: object, name: str, choices: Collection[_T], *, error: ErrorFactory = CheckError
) -> _T:
    """``value`` if it is one of ``choices``."""
    if value in choices:
        return value  # type: ignore[return-value]
    names = [repr(c) for c in choices]
    wanted = " or ".join(names) if len(names) <= 2 else f"one of {', '.join(names)}"
    raise error(KIND_FIELD, f"{name} must be {wanted}, got {value!r:.60}")


def check_map(
    value: object, name: str, what: str = "a map", *, error: ErrorFactory = CheckError
) -> Mapping[str, Any]:
    """``value`` if it is a mapping; ``what`` says what it maps (``"a map of DOF name ->
    degrees"``)."""
    if not isinstance(value, Mapping):
        raise error(KIND_FIELD, f"{name} must be {what}, got {type(value).__name__}")
    return value


def check_list(value: object, name: str, *, error: ErrorFactory = CheckError) -> list[Any]:
    """``value`` if it is a list."""
    if not isinstance(value, list):
        raise error(KIND_FIELD, f"{name} must be a list, got {type(value).__name__}")
    return value


def _shape_text(shape: Shape) -> str:
    inner = ", ".join("N" if n is None else str(n) for n in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def check_array(
    value: object,
    name: str,
    shape: Shape | None = None,
    *,
    dtype: DTypeLike = np.float64,
    lists_only: bool = False,
    allow_inf: bool = False,
    allow_nan: bool = False,
    error: ErrorFactory = CheckError,
) -> NDArray[Any]:
    """A new ``dtype`` array of ``value`` with the given ``shape`` (None: any shape; a None
    length: any length); a float array must be finite unless ``allow_inf`` (infinity means
    "no limit") or ``allow_nan`` (NaN marks a missing value). ``lists_only`` refuses anything
    but nested lists (what a decoded message holds), so a string cannot pass as a sequence."""

    def wanted() -> str:  # only for an error: a decoded message checks four arrays
        return "numbers" if shape is None else f"numbers of shape {_shape_text(shape)}"

    if lists_only and not isinstance(value, (list, tuple)):
        raise error(KIND_FIELD, f"{name} must be a list of {wanted()}, got {type(value).__name__}")
    try:
        arr = np.array(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError):
        raise error(KIND_FIELD, f"{name} must be nested lists of {wanted()}") from None
    if shape is not None and (
        arr.ndim != len(shape)
        or any(want is not None and got != want for got, want in zip(arr.shape, shape, strict=True))
    ):
        expected = f"have shape {_shape_text(shape)}"
        if len(shape) == 1 and shape[0] is not None:
            expected = f"be a list of {shape[0]} numbers, {expected}"
        raise error(KIND_FIELD, f"{name} must {expected}, got {arr.shape}")
    if arr.dtype.kind in "fc" and not (allow_inf and allow_nan):
        if allow_inf:
            finite = ~np.isnan(arr)
        elif allow_nan:
            finite = ~np.isinf(arr)
        else:
            finite = np.isfinite(arr)
        if not finite.all():
            bad = tuple(int(i) for i in np.argwhere(~finite)[0])
            raise error(KIND_NON_FINITE, f"{name} has a non-finite value at {bad}")
    return arr
