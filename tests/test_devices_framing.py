"""Pure framing and codecs of the glove formats: exact bytes, resync, and fuzzing."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vhand_live.devices import cyberglove as cg
from vhand_live.devices import fivedt
from vhand_live.devices import lucidgloves as lg
from vhand_live.devices.framing import FixedPacketFramer, Framer, LineFramer
from vhand_live.errors import ProtocolError

# ---------------------------------------------------------------- LucidGloves


def ch(channels: np.ndarray, name: str) -> float:
    return float(channels[lg.CHANNEL_INDEX[name]])


def test_reference_open_hand_line() -> None:
    # glove_protocols.md section 1 example lines.
    channels, flags = lg.parse_alpha(b"A0B0C0D0E0F2047G2047P0")
    assert channels[:5].tolist() == [0, 0, 0, 0, 0]
    assert ch(channels, "joy_x") == 2047 and ch(channels, "trigger") == 0
    assert not any(flags.values())
    assert np.isnan(ch(channels, "index_splay"))
    assert ch(channels, "index_j2") == 0  # per-joint falls back to the whole curl


def test_reference_fist_line_trigger_reaches_4096() -> None:
    channels, flags = lg.parse_alpha(b"A4095B4095C4095D4095E4095F2047G2047P4096ILM")
    assert ch(channels, "trigger") == 4096
    assert flags["trigger_button"] and flags["grab"] and flags["pinch"]
    assert not flags["menu"] and not flags["a_button"]
    assert ch(channels, "pinky_j3") == 4095


def test_reference_splay_line() -> None:
    line = b"A300B3100C3000D2900E2800F2047G2047P2106IL(AB)2048(BB)1900(CB)2048(DB)2200(EB)2300"
    channels, flags = lg.parse_alpha(line)
    assert [ch(channels, f"{d}_splay") for d in lg.DIGIT_NAMES] == [2048, 1900, 2048, 2200, 2300]
    assert flags["trigger_button"] and flags["grab"] and not flags["pinch"]


def test_per_joint_keys_override_the_whole_curl() -> None:
    channels, _ = lg.parse_alpha(b"A10B2000C0D0E0(BAA)1(BAB)2(BAC)3(AAC)7(AAD)99")
    assert [ch(channels, f"index_j{j}") for j in range(4)] == [1, 2, 3, 2000]
    assert [ch(channels, f"thumb_j{j}") for j in range(3)] == [10, 10, 7]  # (AAD) unused


def test_legacy_line() -> None:
    channels, flags = lg.parse_line(b"4095&4095&4095&4095&4095&2047&2047&0&1&0&0&1&1")
    assert channels[:5].tolist() == [4095] * 5
    assert flags["trigger_button"] and flags["grab"] and flags["pinch"]
    assert not flags["joystick_click"] and not flags["a_button"]


@pytest.mark.parametrize(
    "line",
    [
        b"A1B2C3D4",  # lacks E
        b"A1B2C3D4E5A6",  # repeated key (a truncated line merged with the next)
        b"A1B2C3D4E5F",  # F without a value
        b"A1B2C3D4E5Z9",  # unknown key
        b"A1B2C3D4E5000000000",  # absurdly long value
        b"A5000B0C0D0E0",  # above 4096 on a 12-bit glove
        b"4095&4095&4095",  # legacy with too few fields
        b"4095&4095&4095&4095&4095&2047&2047&0&2&0&0&1&1",  # legacy flag 2
    ],
)
def test_bad_lines_raise_protocol_error(line: bytes) -> None:
    with pytest.raises(ProtocolError):
        lg.parse_line(line)


def test_ten_bit_range() -> None:
    channels, _ = lg.parse_alpha(b"A1023B0C0D0E0P1024", analog_max=1023)
    assert channels[0] == 1023 and ch(channels, "trigger") == 1024
    with pytest.raises(ProtocolError, match="analog_max=4095"):
        lg.parse_alpha(b"A4095B0C0D0E0", analog_max=1023)


def test_format_parse_round_trip() -> None:
    line = lg.format_alpha(
        [1, 2, 3, 4, 5],
        joints=[[6, 7, 8], [9, 10, 11, 12], [13, 14, 15, 16], [17, 18, 19, 20], [21, 22, 23, 24]],
        splay=[25, 26, 27, 28, 29],
        trigger=30,
        flags={"menu": True, "b_button": True},
    )
    assert line.endswith(b"\n") and len(line) < 256
    channels, flags = lg.parse_alpha(line.strip())
    assert channels[5:29].tolist() == list(range(6, 30))
    assert flags["menu"] and flags["b_button"] and not flags["grab"]


def test_host_commands() -> None:
    assert lg.format_force_feedback([0, 1000, 500, 0, 0]) == b"A0B1000C500D0E0\n"
    assert lg.parse_host_line(b"A0B1000C500D0E0") == {
        "thumb": 0, "index": 1000, "middle": 500, "ring": 0, "pinky": 0,
    }  # fmt: skip
    assert lg.parse_host_line(b"") is None
    with pytest.raises(ProtocolError):
        lg.format_force_feedback([0, 1001, 0, 0, 0])
    assert lg.format_haptic(100, 0.5, 1) == b"F100G0.5H1\n"


# ---------------------------------------------------------------- line framer


def test_line_framer_resplits_and_stamps_first_byte() -> None:
    f = LineFramer(32)
    assert f.feed(b"A1B", 1.0) == []
    frames = f.feed(b"2\r\nC3\n\nD", 2.0)
    assert [(fr.t_s, fr.data) for fr in frames] == [(1.0, b"A1B2"), (2.0, b"C3")]
    assert [fr.data for fr in f.feed(b"4\n", 3.0)] == [b"D4"]


def test_line_framer_bounds_line_length() -> None:
    f = LineFramer(8)
    frames = f.feed(b"x" * 50 + b"\nok\n", 0.0)
    assert [fr.data for fr in frames] == [b"ok"]
    assert f.bad_frames == 1


# ---------------------------------------------------------------- CyberGlove


def test_cyberglove_poll_reply_reference_framing() -> None:
    # glove_protocols.md: poll TX 47; RX 47 <22 bytes 01..FF> 00 (24 bytes).
    sensors = bytes(range(1, 23))
    reply = b"G" + sensors + b"\x00"
    assert len(reply) == 24
    frames = cg.make_framer(22).feed(reply, 5.0)
    assert len(frames) == 1
    channels, flags = cg.parse_frame(frames[0].data, 22)
    assert channels.tolist() == list(range(1, 23)) and not flags["has_status"]


def test_cyberglove_status_and_timestamp_inferred_from_length() -> None:
    body = bytes([128] * 18)
    with_status = cg.format_frame(b"S", body, status=cg.STATUS_PLUGGED | cg.STATUS_LIGHT)
    with_both = cg.format_frame(b"S", body, timestamp=b"\x01\x02\x03\x04\x05", status=3)
    framer = cg.make_framer(18)
    frames = framer.feed(with_status + with_both, 0.0)
    (_, f1), (_, f2) = (cg.parse_frame(fr.data, 18) for fr in frames)
    assert f1["glove_plugged"] and f1["light"] and not f1["wrist_switch"]
    assert f2["wrist_switch"] and f2["has_status"]


def test_cyberglove_error_replies_and_resync() -> None:
    framer = cg.make_framer(22)
    good = b"S" + bytes([10] * 22) + b"\x00"
    stream = b"Se g\x00" + b"\xff\xfe" + good[:9] + good + b"Ges\x00"
    frames = framer.feed(stream, 0.0)
    assert [fr.data for fr in frames] == [b"Se g", good[:-1], b"Ges"]
    assert framer.resyncs == 1
    assert cg.parse_frame(b"Se g", 22)[1]["glove_unplugged"]
    assert cg.parse_frame(b"Ges", 22)[1]["sample_error"]


def test_cyberglove_sensor_bytes_never_zero() -> None:
    assert 0 not in cg.format_sensor_bytes(np.linspace(-1, 2, 50))
    with pytest.raises(ProtocolError):
        cg.parse_frame(b"S" + bytes(21) + b"\x01", 22)


# ---------------------------------------------------------------- 5DT


def test_glove5_packet_and_trailer() -> None:
    packet = fivedt.format_glove5([1, 2, 3, 4, 5, 6, 7])
    assert len(packet) == 9 and packet[0] == 0x80
    framer = FixedPacketFramer(b"\x80", 9, lambda p: fivedt._sum_ok(p, 0), optional_trailer=b"U")
    frames = framer.feed(b"\x01\x02" + packet + b"\x55" + packet, 0.0)
    assert [fivedt.parse_glove5(fr.data).tolist() for fr in frames] == [[1, 2, 3, 4, 5, 6, 7]] * 2
    assert framer.resyncs == 1 and framer.bad_frames == 0
    corrupt = bytearray(packet)
    corrupt[3] ^= 0x40
    with pytest.raises(ProtocolError, match="checksum"):
        fivedt.parse_glove5(bytes(corrupt))


def test_glove5_info_block() -> None:
    block = fivedt.format_glove5_info(right_hand=False, pitch_roll=True, name="Glove5")
    assert fivedt.parse_glove5_info(block) == {
        "right_hand": False, "pitch_roll": True, "name": "Glove5",
    }  # fmt: skip


@pytest.mark.parametrize("variant", ["glove16", "ultra"])
def test_16_sensor_packets(variant: str) -> None:
    values = list(range(0, 4096, 256))
    packet = fivedt.format_glove16(values) if variant == "glove16" else fivedt.format_ultra(values)
    assert len(packet) == (36 if variant == "glove16" else 37)
    assert packet[:2] == b"<D" and packet[-1:] == b">"
    assert fivedt.parse_words(packet, variant).tolist() == values  # type: ignore[arg-type]


# ---------------------------------------------------------------- fuzzing

Decoder = Callable[[bytes], object]


def _lucid_frames() -> tuple[Callable[[], Framer], Decoder, list[bytes]]:
    lines = [
        lg.format_alpha([i, 2 * i, 3 * i, 4 * i, 5 * i], splay=[i] * 5, trigger=i) for i in range(5)
    ] + [lg.format_legacy([9] * 5, (1, 2), {"grab": True})]
    return (lambda: LineFramer(lg.MAX_LINE_BYTES)), (lambda b: lg.parse_line(b)), lines


def _cyber_frames() -> tuple[Callable[[], Framer], Decoder, list[bytes]]:
    frames = [cg.format_frame(b"S", bytes([1 + 11 * i] * 22), status=1) for i in range(5)]
    return (lambda: cg.make_framer(22)), (lambda b: cg.parse_frame(b, 22)), frames


def _glove5_frames() -> tuple[Callable[[], Framer], Decoder, list[bytes]]:
    packets = [fivedt.format_glove5([i * 30 + k for k in range(7)]) for i in range(5)]

    def framer() -> Framer:
        check = lambda p: fivedt._sum_ok(p, 0)  # noqa: E731
        return FixedPacketFramer(b"\x80", 9, check, optional_trailer=b"\x55")

    return framer, fivedt.parse_glove5, packets


def _glove16_frames() -> tuple[Callable[[], Framer], Decoder, list[bytes]]:
    packets = [fivedt.format_glove16([i * 100 + k for k in range(16)]) for i in range(5)]

    def framer() -> Framer:
        return FixedPacketFramer(b"<D", 36, lambda p: p[-1] == 62 and fivedt._sum_ok(p, 1))

    return framer, (lambda b: fivedt.parse_words(b, "glove16")), packets


FORMATS = {
    "lucidgloves": _lucid_frames,
    "cyberglove": _cyber_frames,
    "glove5": _glove5_frames,
    "glove16": _glove16_frames,
}


def _run(framer: Framer, decode: Decoder, chunks: list[bytes]) -> list[bytes]:
    """Feed chunks, decode every frame; ProtocolError is the only allowed failure."""
    good: list[bytes] = []
    for i, chunk in enumerate(chunks):
        for frame in framer.feed(chunk, float(i)):
            try:
                decode(frame.data)
            except ProtocolError:
                continue
            good.append(frame.data)
    return good


def _split(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    bounds = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(bounds)]


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@given(data=st.binary(max_size=600), cuts=st.lists(st.integers(0, 10_000), max_size=8))
def test_random_bytes_never_crash(fmt: str, data: bytes, cuts: list[int]) -> None:
    make_framer, decode, _ = FORMATS[fmt]()
    _run(make_framer(), decode, _split(data, cuts))


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@given(cuts=st.lists(st.integers(0, 10_000), max_size=12), seed=st.integers(0, 2**16))
def test_clean_stream_any_split_recovers_every_frame(fmt: str, cuts: list[int], seed: int) -> None:
    make_framer, decode, frames = FORMATS[fmt]()
    stream = b"".join(frames)
    good = _run(make_framer(), decode, _split(stream, cuts))
    assert len(good) == len(frames)


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@given(
    edits=st.lists(
        st.tuples(st.sampled_from(["flip", "delete", "insert"]), st.integers(0, 10_000),
                  st.integers(0, 255)),
        min_size=1, max_size=6,
    ),
    cuts=st.lists(st.integers(0, 10_000), max_size=6),
)  # fmt: skip
def test_mutated_stream_resyncs_on_the_next_good_frame(
    fmt: str, edits: list[tuple[str, int, int]], cuts: list[int]
) -> None:
    make_framer, decode, frames = FORMATS[fmt]()
    damaged = bytearray(b"".join(frames))
    for op, pos, value in edits:
        i = pos % max(1, len(damaged))
        if op == "flip" and damaged:
            damaged[i] ^= value or 1
        elif op == "delete" and damaged:
            del damaged[i]
        else:
            damaged.insert(i, value)
    trailer = frames[0]
    framer = make_framer()
    # Whatever the damage, the framer stays bounded and a clean frame after it is decoded.
    _run(framer, decode, _split(bytes(damaged), cuts))
    recovered = _run(framer, decode, [trailer + trailer])
    assert trailer.rstrip(b"\n").rstrip(b"\x00") in [r.rstrip(b"\x00") for r in recovered]


@given(report=st.binary(max_size=80))
def test_hid_profiles_decode_any_report_or_raise_protocol_error(report: bytes) -> None:
    from vhand_live.devices.hid import builtin_hid_profiles, load_hid_profile

    for name in builtin_hid_profiles():
        profile = load_hid_profile(name)
        try:
            values = profile.decode(report)
        except ProtocolError:
            assert len(report) < profile.report_length
            continue
        assert values.shape == (len(profile.channels),) and np.isfinite(values).all()
        # encode is the inverse of decode on the bits the channels cover
        np.testing.assert_allclose(profile.decode(profile.encode(values.tolist())), values)
