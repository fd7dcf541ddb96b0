"""Built-in channel lists and default calibrations of the built-in drivers.

Each default calibration is the exact inverse of the sensor model of the matching simulated
glove (:mod:`vhand_live.devices.sim.sensors`), so a pose played by a simulated glove comes out
of driver + default calibration unchanged, within the format's quantisation, for the DOFs the
format carries. For a real glove the defaults are a starting point: ``vhand calibrate`` writes
a per-user profile.
"""

from __future__ import annotations

from typing import Any

from vhand_live.devices.calibration import (
    ABD_RANGES_DEG,
    FLEX_RANGES_DEG,
    WRIST_RANGES_DEG,
    Calibration,
    ChannelMap,
    DofMap,
)
from vhand_live.errors import ConfigError

FINGERS = ("index", "middle", "ring", "pinky")

# CyberGlove sensor order (glove_protocols.md section 2, 22-sensor glove); the 18-sensor glove
# is the same without the DIP sensors.
CYBERGLOVE_22 = (
    "thumb_rotation", "thumb_mcp", "thumb_ip", "thumb_abduction",
    "index_mcp", "index_pip", "index_dip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_index_abduction",
    "ring_mcp", "ring_pip", "ring_dip", "ring_middle_abduction",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_ring_abduction",
    "palm_arch", "wrist_pitch", "wrist_yaw",
)  # fmt: skip
CYBERGLOVE_18 = tuple(n for n in CYBERGLOVE_22 if not n.endswith("_dip"))

# Thumb-base cross-coupling of the simulated CyberGlove: the rotation and abduction sensors
# each see a mix of CMC flexion and CMC abduction (glove_protocols.md: "the two thumb-base
# angles are linear combinations of two sensors each"). Rows: sensors (rotation, abduction);
# columns: normalised (cmc_flex, cmc_abd). The mix weights are illustrative [I].
CYBERGLOVE_THUMB_MIX = ((0.8, 0.2), (0.25, 0.75))
# Spread sensors measure the angle between neighbouring fingers (degrees, span of the sensor).
CYBERGLOVE_SPREAD_RANGES_DEG = {
    "middle_index_abduction": (-20.0, 30.0),  # index_abd - middle_abd
    "ring_middle_abduction": (-15.0, 25.0),  # ring_abd + middle_abd
    "pinky_ring_abduction": (-20.0, 30.0),  # pinky_abd - ring_abd
}

# 5DT sensor orders (glove_protocols.md section 3).
FIVEDT_5 = ("thumb", "index", "middle", "ring", "little", "pitch", "roll")
FIVEDT_16 = (
    "thumb_near", "thumb_far", "thumb_index",
    "index_near", "index_far", "index_middle",
    "middle_near", "middle_far", "middle_ring",
    "ring_near", "ring_far", "ring_little",
    "little_near", "little_far",
    "thumb_palm", "wrist",
)  # fmt: skip
FIVEDT_SPREAD_RANGES_DEG = {
    "thumb_index": ABD_RANGES_DEG["thumb_cmc_abd"],  # thumb_cmc_abd
    "index_middle": (-20.0, 30.0),  # index_abd - middle_abd
    "middle_ring": (-15.0, 25.0),  # ring_abd + middle_abd
    "ring_little": (-20.0, 30.0),  # pinky_abd - ring_abd
}
FIVEDT_RAW_MAX = {
    "glove5": 255.0,
    "glove16": 4095.0,
    "ultra": 4095.0,
    "ultra-usb": 1.0,
    "ultra5-usb": 1.0,
}
FIVEDT_5_USB = ("thumb", "index", "middle", "ring", "little")

_DIGIT_TO_5DT = {"thumb": "thumb", "index": "index", "middle": "middle", "ring": "ring",
                 "pinky": "little"}  # fmt: skip


def channel_names(driver: str, **options: Any) -> tuple[str, ...]:
    """Channel names of a built-in driver configured with ``options``."""
    if driver in ("lucidgloves", "opengloves"):
        from vhand_live.devices.lucidgloves import CHANNEL_NAMES

        return CHANNEL_NAMES
    if driver == "cyberglove":
        return CYBERGLOVE_18 if int(options.get("sensors") or 22) == 18 else CYBERGLOVE_22
    if driver == "5dt":
        return FIVEDT_5 if options.get("variant", "glove5") == "glove5" else FIVEDT_16
    if driver in ("5dt-usb", "hid"):
        from vhand_live.devices.hid import load_hid_profile

        default = "5dt-ultra-usb" if driver == "5dt-usb" else None
        profile = options.get("profile", default)
        if profile is None:
            raise ConfigError("the hid driver needs profile=NAME_OR_PATH for its channels")
        return load_hid_profile(profile).channel_names
    raise ConfigError(f"no built-in channel list for driver {driver!r}")


def options_for_channels(driver: str, names: tuple[str, ...]) -> dict[str, Any]:
    """The default-calibration options that a connected device's channel list implies.

    A CyberGlove driver left to ask the glove (``sensors`` unset) reads 18 or 22 sensors,
    whichever the glove reports (glove_protocols.md section 2); its default calibration must
    be built for the same count. Other built-in drivers fix their channels by their options.
    """
    if driver == "cyberglove" and names in (CYBERGLOVE_18, CYBERGLOVE_22):
        return {"sensors": len(names)}
    return {}


def _range_term(dof: str, channel: str, lo_hi: tuple[float, float]) -> tuple[str, DofMap]:
    lo, hi = lo_hi
    return dof, DofMap(lo, {channel: hi - lo})


def _lucidgloves(analog_max: int = 4095, auto_range: bool = False, **_: Any) -> Calibration:
    """``auto_range=True``: running min/max per channel, as the firmware's own calibration
    does (glove_protocols.md section 1); angles read 0 until each sensor has moved."""
    from vhand_live.devices.lucidgloves import CHANNEL_NAMES, SPLAY_CHANNELS

    if auto_range:
        nan = float("nan")
        channels = {n: ChannelMap("minmax", nan, nan, auto=True) for n in CHANNEL_NAMES}
    else:
        channels = {n: ChannelMap("minmax", 0.0, float(analog_max)) for n in CHANNEL_NAMES}
    dofs: dict[str, DofMap] = {}
    # Per-joint curls, by the joint numbering chosen in lucidgloves.JOINTS_PER_DIGIT [I]:
    # thumb j0..j2 = CMC, MCP, IP; finger j0 = metacarpal (no DOF in the model, unmapped),
    # j1..j3 = MCP, PIP, DIP.
    for j, dof in enumerate(("thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex")):
        dofs.update([_range_term(dof, f"thumb_j{j}", FLEX_RANGES_DEG[dof])])
    for f in FINGERS:
        for j, joint in enumerate(("mcp", "pip", "dip"), start=1):
            dof = f"{f}_{joint}_flex"
            dofs.update([_range_term(dof, f"{f}_j{j}", FLEX_RANGES_DEG[dof])])
    abd = ("thumb_cmc_abd", *(f"{f}_mcp_abd" for f in FINGERS))
    for dof, ch in zip(abd, SPLAY_CHANNELS, strict=True):
        dofs.update([_range_term(dof, ch, ABD_RANGES_DEG[dof])])
    # The whole-finger curls map to nothing: the driver folds them into the joint channels
    # (a joint the glove does not send reads its finger's curl).
    return Calibration("lucidgloves", CHANNEL_NAMES, channels, dofs)


def _spread_dofs(
    names: dict[str, str], ranges: dict[str, tuple[float, float]]
) -> dict[str, DofMap]:
    """Finger abduction from three spread sensors, assuming the middle finger at 0.

    ``names`` maps the roles ``index_middle``, ``middle_ring``, ``ring_pinky`` to channels.
    index_abd = s_im; ring_abd = s_mr; pinky_abd = s_rp + ring_abd.
    """
    im, mr, rp = (names[k] for k in ("index_middle", "middle_ring", "ring_pinky"))
    (im_lo, im_hi), (mr_lo, mr_hi), (rp_lo, rp_hi) = ranges[im], ranges[mr], ranges[rp]
    return {
        "index_mcp_abd": DofMap(im_lo, {im: im_hi - im_lo}),
        "ring_mcp_abd": DofMap(mr_lo, {mr: mr_hi - mr_lo}),
        "pinky_mcp_abd": DofMap(rp_lo + mr_lo, {rp: rp_hi - rp_lo, mr: mr_hi - mr_lo}),
    }


def _cyberglove(sensors: int | None = 22, mode: str = "stream", **_: Any) -> Calibration:
    names = CYBERGLOVE_18 if int(sensors or 22) == 18 else CYBERGLOVE_22
    # Sensor bytes are 1..255 (0 is the terminator): u = (v - 1) / 254. The CyberGlove III
    # USB stream's 12-bit words are 1..4094: u = (v - 1) / 4093 (glove_protocols.md section 2).
    span = 4093.0 if mode == "stream16" else 254.0
    channels = {n: ChannelMap("linear", gain=1.0 / span, offset=-1.0 / span) for n in names}
    dofs: dict[str, DofMap] = {}
    for dof, ch in (("thumb_mcp_flex", "thumb_mcp"), ("thumb_ip_flex", "thumb_ip")):
        dofs.update([_range_term(dof, ch, FLEX_RANGES_DEG[dof])])
    for f in FINGERS:
        for joint in ("mcp", "pip", "dip"):
            ch = f"{f}_{joint}"
            if ch in names:
                dof = f"{f}_{joint}_flex"
                dofs.update([_range_term(dof, ch, FLEX_RANGES_DEG[dof])])
    # Thumb base: invert the 2x2 mix, then scale each normalised angle to its range.
    (a, b), (c, d) = CYBERGLOVE_THUMB_MIX
    det = a * d - b * c
    inv = ((d / det, -b / det), (-c / det, a / det))
    for row, dof in enumerate(("thumb_cmc_flex", "thumb_cmc_abd")):
        lo, hi = FLEX_RANGES_DEG.get(dof) or ABD_RANGES_DEG[dof]
        span = hi - lo
        dofs[dof] = DofMap(
            lo, {"thumb_rotation": span * inv[row][0], "thumb_abduction": span * inv[row][1]}
        )
    dofs.update(
        _spread_dofs(
            {
                "index_middle": "middle_index_abduction",
                "middle_ring": "ring_middle_abduction",
                "ring_pinky": "pinky_ring_abduction",
            },
            CYBERGLOVE_SPREAD_RANGES_DEG,
        )
    )
    dofs.update([_range_term("wrist_flex", "wrist_pitch", WRIST_RANGES_DEG["wrist_flex"])])
    dofs.update([_range_term("wrist_dev", "wrist_yaw", WRIST_RANGES_DEG["wrist_dev"])])
    meta = {"mode": mode} if mode == "stream16" else {}
    return Calibration("cyberglove", names, channels, dofs, meta)


def fivedt_whole_finger_dofs(digit: str) -> tuple[str, ...]:
    """The flexion DOFs a 5-sensor 5DT finger sensor spans (its curl is their sum)."""
    if digit == "thumb":
        return ("thumb_mcp_flex", "thumb_ip_flex")
    return tuple(f"{digit}_{j}_flex" for j in ("mcp", "pip", "dip"))


def fivedt_near_far_dofs(digit: str) -> tuple[str, str]:
    """The DOFs of the near (knuckle) and far (middle joint) sensors of a 14/16-sensor 5DT."""
    if digit == "thumb":
        return ("thumb_mcp_flex", "thumb_ip_flex")
    return (f"{digit}_mcp_flex", f"{digit}_pip_flex")


def _fivedt(variant: str = "glove5", **_: Any) -> Calibration:
    if variant not in FIVEDT_RAW_MAX:
        raise ConfigError(f"5DT variant must be one of {sorted(FIVEDT_RAW_MAX)}, got {variant!r}")
    raw_max = FIVEDT_RAW_MAX[variant]
    dofs: dict[str, DofMap] = {}
    names: tuple[str, ...]
    if variant in ("glove5", "ultra5-usb"):
        names = FIVEDT_5 if variant == "glove5" else FIVEDT_5_USB
        # One sensor per finger: its curl spreads over the finger's joints in proportion.
        for digit in ("thumb", *FINGERS):
            for dof in fivedt_whole_finger_dofs(digit):
                dofs.update([_range_term(dof, _DIGIT_TO_5DT[digit], FLEX_RANGES_DEG[dof])])
        driver = "5dt" if variant == "glove5" else "5dt-usb"
    else:
        names = FIVEDT_16
        for digit in ("thumb", *FINGERS):
            near, far = fivedt_near_far_dofs(digit)
            d5 = _DIGIT_TO_5DT[digit]
            dofs.update([_range_term(near, f"{d5}_near", FLEX_RANGES_DEG[near])])
            dofs.update([_range_term(far, f"{d5}_far", FLEX_RANGES_DEG[far])])
        dofs.update(
            [_range_term("thumb_cmc_abd", "thumb_index", FIVEDT_SPREAD_RANGES_DEG["thumb_index"])]
        )
        dofs.update(
            _spread_dofs(
                {
                    "index_middle": "index_middle",
                    "middle_ring": "middle_ring",
                    "ring_pinky": "ring_little",
                },
                FIVEDT_SPREAD_RANGES_DEG,
            )
        )
        dofs.update(
            [_range_term("thumb_cmc_flex", "thumb_palm", FLEX_RANGES_DEG["thumb_cmc_flex"])]
        )
        dofs.update([_range_term("wrist_flex", "wrist", WRIST_RANGES_DEG["wrist_flex"])])
        driver = "5dt-usb" if variant == "ultra-usb" else "5dt"
    channels = {n: ChannelMap("minmax", 0.0, raw_max) for n in names}
    return Calibration(driver, names, channels, dofs, {"variant": variant})


def _hid(driver: str, profile: Any = None, **_: Any) -> Calibration:
    from vhand_live.devices.calibration import CALIBRATION_SCHEMA
    from vhand_live.devices.hid import HidProfile, load_hid_profile

    if profile is None and driver == "5dt-usb":
        profile = "5dt-ultra-usb"
    if profile is None:
        raise ConfigError("the hid driver's default calibration needs profile=NAME_OR_PATH")
    loaded = profile if isinstance(profile, HidProfile) else load_hid_profile(profile)
    if loaded.name == "5dt-ultra-usb":
        return _fivedt(variant="ultra-usb")
    if loaded.name == "5dt-ultra5-usb":
        return _fivedt(variant="ultra5-usb")
    if loaded.calibration is None:
        raise ConfigError(
            f"HID profile {loaded.name!r} has no [calibration] section; run `vhand calibrate`"
            " or add one"
        )
    data = {"schema": CALIBRATION_SCHEMA, "driver": driver, **loaded.calibration}
    return Calibration.from_dict(data, loaded.channel_names)


def default_calibration(driver: str, **options: Any) -> Calibration:
    """The built-in calibration of ``driver`` (see the module docstring)."""
    if driver in ("lucidgloves", "opengloves"):
        return _lucidgloves(**options)
    if driver == "cyberglove":
        return _cyberglove(**options)
    if driver == "5dt":
        return _fivedt(**options)
    if driver in ("5dt-usb", "hid"):
        return _hid(driver, **options)
    raise ConfigError(
        f"no default calibration for driver {driver!r}; run `vhand calibrate` to make a profile"
    )
