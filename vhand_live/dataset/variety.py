"""What varies between frames: skin, hand size, light, background, cameras, sleeves.

Each ``draw_*`` takes a numpy ``Generator`` and returns a JSON-ready record; the record alone
is enough to render the frame again (backgrounds carry their own seed), and it is written into
the frame's entry of the shard's manifest and its per-frame file under ``variety``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from vhand_live.dataset.spec import (
    BackgroundSpec,
    CameraJitterSpec,
    HandSizeSpec,
    LightingSpec,
    OccluderSpec,
    SkinSpec,
)
from vhand_live.errors import ConfigError
from vhand_live.model.skeleton import HandSize

UInt8Image = NDArray[np.uint8]
Record = dict[str, Any]

# The Monk Skin Tone scale (Ellis Monk, 2019; published by Google at skintone.google, the ten
# swatches' sRGB hex values as listed there and in Wikipedia's "Monk Skin Tone Scale").
MONK_SKIN_TONES_HEX: Final = (
    "#f6ede4",
    "#f3e7db",
    "#f7ead0",
    "#eadaba",
    "#d7bd96",
    "#a07e56",
    "#825c43",
    "#604134",
    "#3a312a",
    "#292420",
)

# ANSUR II (2012) hand length and breadth, mm (hand_reference.yaml: adult_hand_size_ANSUR_II,
# mean and sd computed over the public CSVs). The survey's files give no correlation in the
# reference, so it is a spec parameter (hand_size.length_breadth_correlation).
ANSUR_HAND_MM: Final = {
    "female": {"length": (181.1, 10.1), "breadth": (78.2, 3.8)},
    "male": {"length": (193.3, 9.9), "breadth": (88.3, 4.4)},
}

IMAGE_SUFFIXES: Final = (".png", ".jpg", ".jpeg")


def hex_to_srgb(text: str) -> tuple[float, float, float]:
    value = int(text.lstrip("#"), 16)
    return ((value >> 16) / 255.0, ((value >> 8) & 0xFF) / 255.0, (value & 0xFF) / 255.0)


def draw_skin(rng: np.random.Generator, spec: SkinSpec) -> Record:
    tone = int(spec.tones[int(rng.integers(len(spec.tones)))])
    srgb = hex_to_srgb(MONK_SKIN_TONES_HEX[tone - 1])
    return {"scale": "monk", "tone": tone, "srgb": [round(c, 6) for c in srgb]}


def draw_hand_size(rng: np.random.Generator, spec: HandSizeSpec) -> Record:
    """A hand length and breadth from the ANSUR II distribution of one sex.

    Length and breadth are a bivariate normal with the survey's means and standard deviations
    and the spec's correlation; a draw beyond ``clip_sd`` standard deviations is clipped there.
    """
    sex = "female" if rng.random() < spec.female_fraction else "male"
    (ml, sl), (mb, sb) = ANSUR_HAND_MM[sex]["length"], ANSUR_HAND_MM[sex]["breadth"]
    z1, z2 = rng.standard_normal(2)
    r = spec.length_breadth_correlation
    zl, zb = z1, r * z1 + math.sqrt(1.0 - r * r) * z2
    c = spec.clip_sd
    zl, zb = float(np.clip(zl, -c, c)), float(np.clip(zb, -c, c))
    length, breadth = round(ml + sl * zl, 2), round(mb + sb * zb, 2)
    HandSize(length, breadth)  # the skeleton's own bounds
    return {"source": "ANSUR II", "sex": sex, "length_mm": length, "breadth_mm": breadth}


def colour_temperature_srgb(kelvin: float) -> tuple[float, float, float]:
    """sRGB (0..1) of a black body at ``kelvin``: Tanner Helland's fit to Mitchell Charity's
    blackbody table ("How to Convert Temperature (K) to RGB", tannerhelland.com, 2012),
    valid 1000-40000 K."""
    t = kelvin / 100.0
    if t <= 66.0:
        r = 255.0
        g = 99.4708025861 * math.log(t) - 161.1195681661
    else:
        r = 329.698727446 * (t - 60.0) ** -0.1332047592
        g = 288.1221695283 * (t - 60.0) ** -0.0755148492
    if t >= 66.0:
        b = 255.0
    elif t <= 19.0:
        b = 0.0
    else:
        b = 138.5177312231 * math.log(t - 10.0) - 305.0447927307
    r_, g_, b_ = (min(max(v, 0.0), 255.0) / 255.0 for v in (r, g, b))
    return r_, g_, b_


def light_rgb(kelvin: float, intensity: float) -> tuple[float, float, float]:
    """Linear radiance of a light: its colour at unit luminance times ``intensity``."""
    linear = np.array(colour_temperature_srgb(kelvin)) ** 2.2
    luminance = float(linear @ (0.2126, 0.7152, 0.0722))  # Rec. 709 / sRGB luminance weights
    rgb = linear / max(luminance, 1e-6) * intensity
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]))


# Metering: a camera that exposes for the hand brings its skin toward one stop over middle
# grey (36 % reflectance: the photographic convention that places average skin in zone VI of
# Adams' zone system, middle grey 18 % being zone V), but only halfway in stops (the square
# root), as a scene's background pulls a real meter back; at most 2 stops up, 0.4 down.
SKIN_EXPOSURE_TARGET: Final = 0.36
EXPOSURE_RANGE: Final = (0.75, 4.0)


def exposure_for(skin_srgb: Sequence[float]) -> float:
    """Light multiplier of a camera metering on skin of this sRGB colour (see above)."""
    linear = np.asarray(skin_srgb, np.float64) ** 2.2
    luminance = float(linear @ (0.2126, 0.7152, 0.0722))
    value = math.sqrt(SKIN_EXPOSURE_TARGET / max(luminance, 1e-4))
    return round(float(np.clip(value, *EXPOSURE_RANGE)), 4)


def direction_from_angles(azimuth_deg: float, elevation_deg: float) -> tuple[float, float, float]:
    """Toward a light in the camera's OpenGL eye frame (x right, y up, z toward the viewer)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return (math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az))


def draw_lighting(rng: np.random.Generator, spec: LightingSpec) -> Record:
    lo, hi = (int(v) for v in spec.lights)
    count = int(rng.integers(lo, hi + 1))
    lights = []
    for i in range(count):
        kelvin = float(rng.uniform(*spec.temperature_k))
        intensity = float(rng.uniform(*spec.intensity))
        # the first light is the key; the others are fills without a highlight
        lights.append(
            {
                "azimuth_deg": round(float(rng.uniform(*spec.azimuth_deg)), 3),
                "elevation_deg": round(float(rng.uniform(*spec.elevation_deg)), 3),
                "temperature_k": round(kelvin, 1),
                "intensity": round(intensity if i == 0 else 0.5 * intensity, 4),
                "specular": 1.0 if i == 0 else 0.0,
            }
        )
    ambient = round(float(rng.uniform(*spec.ambient)), 4)
    return {"lights": lights, "ambient": ambient, "frame": "camera (each view is lit alike)"}


def image_files(spec: BackgroundSpec, base: Path | None) -> list[str]:
    """The user's background images, sorted by name (the order the seed picks from)."""
    if not spec.images:
        return []
    folder = Path(spec.images) if base is None else base
    if not folder.is_dir():
        raise ConfigError(f"background.images: {str(folder)!r} is not a folder")
    files = sorted(
        p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )
    if not files:
        raise ConfigError(f"background.images: no PNG or JPEG files in {str(folder)!r}")
    return files


def draw_background(
    rng: np.random.Generator, spec: BackgroundSpec, images: Sequence[str]
) -> Record:
    use_image = bool(images) and (not spec.kinds or rng.random() < spec.image_fraction)
    seed = int(rng.integers(2**31))
    if use_image:
        return {"kind": "image", "file": images[int(rng.integers(len(images)))], "seed": seed}
    return {"kind": spec.kinds[int(rng.integers(len(spec.kinds)))], "seed": seed}


def draw_camera_jitter(
    rng: np.random.Generator, spec: CameraJitterSpec, camera_ids: Sequence[int]
) -> Record:
    out = {}
    for cid in camera_ids:
        direction = rng.standard_normal(3)
        direction /= max(float(np.linalg.norm(direction)), 1e-12)
        radius = spec.position_m * float(rng.random()) ** (1.0 / 3.0)  # uniform in the ball
        out[str(cid)] = {
            "offset_m": [round(float(v), 6) for v in direction * radius],
            "rotation_deg": [
                round(float(v), 4) for v in rng.uniform(-spec.rotation_deg, spec.rotation_deg, 3)
            ],
            "fov_deg": round(float(rng.uniform(-spec.fov_deg, spec.fov_deg)), 4),
        }
    return out


def draw_sleeve(rng: np.random.Generator, spec: OccluderSpec) -> Record | None:
    if rng.random() >= spec.sleeve_probability:
        return None
    colour = rng.uniform(0.05, 0.95, 3)
    return {
        "kind": "sleeve",
        "srgb": [round(float(c), 4) for c in colour],
        "wrist_gap_m": round(float(rng.uniform(0.0, 0.03)), 4),
        "radius_scale": round(float(rng.uniform(1.05, 1.3)), 4),
    }


# ------------------------------------------------------------------------- backgrounds
def _colours(rng: np.random.Generator, n: int) -> NDArray[np.float64]:
    return rng.uniform(0.0, 1.0, (n, 3))


def _bilinear(image: NDArray[Any], out_h: int, out_w: int) -> NDArray[Any]:
    """Resample (h, w, ...) to (out_h, out_w, ...) bilinearly, corners to corners."""
    h, w = image.shape[:2]
    ys = np.linspace(0.0, h - 1.0, out_h)
    xs = np.linspace(0.0, w - 1.0, out_w)
    y0 = np.minimum(ys.astype(np.int64), max(h - 2, 0))
    x0 = np.minimum(xs.astype(np.int64), max(w - 2, 0))
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    fy = (ys - y0).reshape((-1, 1) + (1,) * (image.ndim - 2))
    fx = (xs - x0).reshape((1, -1) + (1,) * (image.ndim - 2))
    # along x once per source row, then between rows: the same products and sums per pixel
    # as interpolating each output pixel from its four neighbours, a third of the work
    across = image[:, x0] * (1.0 - fx) + image[:, x1] * fx
    out: NDArray[Any] = across[y0] * (1.0 - fy) + across[y1] * fy
    return out


def _value_noise(rng: np.random.Generator, size: tuple[int, int], octaves: int) -> NDArray[Any]:
    """Fractal value noise in [0, 1]: random grids, bilinearly enlarged, summed by octave."""
    w, h = size
    total = np.zeros((h, w))
    amplitude, weight = 1.0, 0.0
    cells = int(rng.integers(2, 6))
    for _ in range(octaves):
        total += amplitude * _bilinear(rng.random((cells + 1, cells + 1)), h, w)
        weight += amplitude
        amplitude *= 0.5
        cells *= 2
    out: NDArray[Any] = total / weight
    return out


def render_background(record: Record, size: tuple[int, int], image_dir: Path | None) -> UInt8Image:
    """The (H, W, 3) uint8 image a background record describes, for an image of ``size``."""
    w, h = size
    rng = np.random.default_rng(int(record["seed"]))
    kind = record["kind"]
    if kind == "image":
        if image_dir is None:
            raise ConfigError("a background image was planned but no images folder is set")
        return _image_background(image_dir / record["file"], size, rng)
    # a row and a column that broadcast: the same values as full coordinate grids, without them
    xs = np.arange(w, dtype=np.float64)[None, :] / max(w, h)
    ys = np.arange(h, dtype=np.float64)[:, None] / max(w, h)
    t: NDArray[Any]
    if kind == "plain":
        t = np.zeros((h, w))
    elif kind == "gradient":
        angle = rng.uniform(0.0, 2.0 * math.pi)
        t = xs * math.cos(angle) + ys * math.sin(angle)
        t = (t - t.min()) / max(float(np.ptp(t)), 1e-9)
    elif kind in ("checker", "stripes"):
        angle = rng.uniform(0.0, math.pi)
        cell = rng.uniform(0.03, 0.2)
        u = (xs * math.cos(angle) + ys * math.sin(angle)) / cell
        v = (-xs * math.sin(angle) + ys * math.cos(angle)) / cell
        if kind == "checker":
            t = ((np.floor(u) + np.floor(v)) % 2).astype(np.float64)
        else:
            t = 0.5 + 0.5 * np.sin(2.0 * math.pi * u)
    elif kind == "noise":
        t = _value_noise(rng, size, octaves=int(rng.integers(3, 6)))
    else:
        raise ConfigError(f"unknown background kind {kind!r}")
    a, b = _colours(rng, 2)
    t = np.broadcast_to(t, (h, w))[..., None]
    image = a[None, None, :] * (1.0 - t)
    image += b[None, None, :] * t
    image *= 255.0
    image += 0.5
    return np.ascontiguousarray(np.clip(image, 0, 255, out=image).astype(np.uint8))


def _image_background(path: Path, size: tuple[int, int], rng: np.random.Generator) -> UInt8Image:
    """A random crop of a user image, scaled to fill ``size`` (aspect kept), maybe mirrored."""
    image = _read_image(path)
    w, h = size
    ih, iw = image.shape[:2]
    scale = max(w / iw, h / ih) * float(rng.uniform(1.0, 1.5))
    crop_w, crop_h = min(iw, math.ceil(w / scale)), min(ih, math.ceil(h / scale))
    x0 = int(rng.integers(0, iw - crop_w + 1))
    y0 = int(rng.integers(0, ih - crop_h + 1))
    crop = image[y0 : y0 + crop_h, x0 : x0 + crop_w].astype(np.float64)
    big = _bilinear(crop, h, w)
    if rng.random() < 0.5:
        big = big[:, ::-1]
    return np.ascontiguousarray(np.clip(big + 0.5, 0, 255).astype(np.uint8))


def _read_image(path: Path) -> UInt8Image:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            return np.ascontiguousarray(np.asarray(image.convert("RGB"), dtype=np.uint8))
    except (OSError, UnidentifiedImageError) as exc:
        raise ConfigError(f"background image {str(path)!r} cannot be read: {exc}") from None
