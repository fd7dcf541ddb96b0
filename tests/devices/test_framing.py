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


_COUNT = st.integers(0, 4096)


@given(
    curls=st.lists(_COUNT, min_size=5, max_size=5),
    splay=st.none() | st.lists(_COUNT, min_size=5, max_size=5),
    joints=st.none() | st.just([[7, 8, 9]] + [[1, 2, 3, 4]] * 4),
    trigger=st.none() | _COUNT,
    flags=st.dictionaries(st.sampled_from(lg.FLAG_NAMES), st.booleans()),
)
def test_fast_and_key_by_key_decoders_agree(
    curls: list[int],
    splay: list[int] | None,
    joints: list[list[int]] | None,
    trigger: int | None,
    flags: dict[str, bool],
) -> None:
    line = lg.format_alpha(
        curls, joints=joints, splay=splay, joystick=(2047, 2047), trigger=trigger, flags=flags
    ).strip()
    fast = lg._decode_well_formed(line, 4095)
    slow = lg._decode_key_by_key(line, 4095)
    assert fast is not None and slow.bad_keys == ()
    np.testing.assert_array_equal(fast.channels, slow.channels)
    assert fast.flags == slow.flags


def _decoded_or_error(decode: Callable[[bytes], lg.AlphaLine], line: bytes) -> object:
    try:
        decoded = decode(line)
    except ProtocolError as exc:
        return ("error", str(exc))
    channels = [None if np.isnan(v) else v for v in decoded.channels.tolist()]  # NaN != NaN
    return (channels, decoded.flags, decoded.bad_keys)


@st.composite
def _glove_lines(draw: st.DrawFn) -> bytes:
    """Lines as a glove sends them (any keys the format has, values in and out of range),
    some of them damaged: bytes inserted, the line cut, a key repeated."""
    count = st.integers(0, 5000) if draw(st.booleans()) else st.integers(0, 4096)
    line = lg.format_alpha(
        draw(st.lists(count, min_size=5, max_size=5)),
        joints=draw(st.none() | st.just([[7, 8, 9]] + [[1, 2, 3, 4]] * 4)),
        splay=draw(st.none() | st.lists(count, min_size=5, max_size=5)),
        joystick=draw(st.none() | st.tuples(count, count)),
        trigger=draw(st.none() | count),
        flags=draw(st.dictionaries(st.sampled_from(lg.FLAG_NAMES), st.booleans())),
    ).strip()
    damage = draw(st.sampled_from(["none", "none", "insert", "cut", "repeat"]))
    at = draw(st.integers(0, len(line)))
    if damage == "insert":
        line = line[:at] + draw(st.binary(min_size=1, max_size=4)) + line[at:]
    elif damage == "cut":
        line = line[:at]
    elif damage == "repeat":
        line = line + line[:at]
    return line


@given(st.lists(_glove_lines(), min_size=1, max_size=12), st.sampled_from([1023, 4095]))
def test_a_glove_streams_decoder_agrees_with_decode_alpha(
    lines: list[bytes], analog_max: int
) -> None:
    """The driver's decoder (which decodes by the shapes of recent lines) gives what
    decode_alpha gives, line after line of one stream, good lines and bad."""
    decoder = lg.AlphaDecoder(analog_max)
    for line in [*lines, *lines]:  # the second pass meets every shape it has learnt
        expected = _decoded_or_error(lambda b: lg.decode_alpha(b, analog_max), line)
        assert _decoded_or_error(decoder.decode, line) == expected, line


@given(st.binary(max_size=120))
def test_alpha_decoder_takes_any_bytes(line: bytes) -> None:
    """Noise is a ProtocolError or a sample whose channels are counts in range or NaN."""
    try:
        decoded = lg.decode_alpha(line)
    except ProtocolError:
        return
    finite = decoded.channels[np.isfinite(decoded.channels)]
    assert ((finite >= 0) & (finite <= 4096)).all()
    assert np.isfinite(decoded.channels[:5]).any()


@given(key=st.sampled_from(["Z", "(FB)", "(AC)", "Q"]), value=st.integers(0, 99999))
def test_one_bad_key_costs_only_itself(key: str, value: int) -> None:
    line = f"A1B2C3D4E5F2047G2047{key}{value}(BB)3000".encode()
    decoded = lg.decode_alpha(line)
    assert decoded.channels[:5].tolist() == [1, 2, 3, 4, 5]
    assert decoded.channels[lg.CHANNEL_INDEX["index_splay"]] == 3000
    assert len(decoded.bad_keys) == 1 and decoded.bad_keys[0].startswith(key)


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


# ---------------------------------------------------------------- CyberGlove III USB stream

TIMESTAMP = b"12:34:56:78:9S"


def stream16(values: list[int], timestamp: bytes = TIMESTAMP) -> bytes:
    return cg.format_stream16_frame(values, timestamp)


def test_stream16_reference_layout() -> None:
    # glove_protocols.md: sync 0D 0A 00, 14-byte ASCII timestamp ending in S, 22 x uint16 BE.
    values = [1, 4094, *range(100, 2100, 100)]
    frame = b"\x0d\x0a\x00" + TIMESTAMP + b"".join(v.to_bytes(2, "big") for v in values)
    assert len(frame) == 61 and stream16(values) == frame
    frames = cg.make_stream16_framer().feed(frame + frame, 3.0)
    assert [(f.t_s, f.data) for f in frames] == [(3.0, frame)] * 2
    channels, flags = cg.parse_stream16_frame(frames[0].data)
    assert channels.tolist() == values and not any(flags.values())


def test_stream16_frame_ending_like_a_sync_waits_for_the_next_byte() -> None:
    frame = stream16([2000] * 21 + [0x000D])  # its last byte could begin the next frame
    framer = cg.make_stream16_framer()
    assert framer.feed(frame, 1.0) == []
    assert [(f.t_s, f.data) for f in framer.feed(b"\r", 2.0)] == [(1.0, frame)]
    framer = cg.make_stream16_framer()
    assert framer.feed(frame, 1.0) == []
    assert [f.data for f in framer.flush()] == [frame]  # an idle line decides it too


@pytest.mark.parametrize("bad_value", [0, 4095, 0x0D0A << 4, 0xFFFF])
def test_stream16_rejects_out_of_range_values(bad_value: int) -> None:
    words = [2000] * 22
    words[5] = bad_value
    frame = b"\r\n\x00" + TIMESTAMP + b"".join(w.to_bytes(2, "big") for w in words)
    with pytest.raises(ProtocolError, match="sensor 5 reads"):
        cg.parse_stream16_frame(frame)
    with pytest.raises(ProtocolError, match=r"1\.\.4094"):
        cg.format_stream16_frame(words, TIMESTAMP)


@pytest.mark.parametrize(
    "header",
    [b"\r\n\x0112:34:56:78:9S", b"\r\n\x0012:34:56:78:9T", b"\r\n\x001x:34:56:78:9S"],
)
def test_stream16_rejects_a_bad_header(header: bytes) -> None:
    frame = header + bytes(2) * 0 + (2000).to_bytes(2, "big") * 22
    with pytest.raises(ProtocolError, match="0D 0A 00"):
        cg.parse_stream16_frame(frame)


def test_stream16_sync_bytes_inside_the_data_do_not_split_frames() -> None:
    # 0x0D0A followed by 0x00xx puts 0D 0A 00 inside the words; 0x000D ends a frame in 0D.
    values = [0x0D0A, 0x0031, 0x0D0A, 0x0001] * 5 + [0x0D0A, 0x000D]
    frames = [stream16(values, f"00:00:0{i}:00:0S".encode()) for i in range(4)]
    framer = cg.make_stream16_framer()
    got = framer.feed(b"".join(frames), 0.0) + framer.flush()
    assert [f.data for f in got] == frames
    assert framer.bad_frames == 0 and framer.resyncs == 0


@pytest.mark.parametrize("cut", range(1, 61))
def test_stream16_frame_cut_anywhere_is_dropped_and_the_next_one_kept(cut: int) -> None:
    values = [0x0D0A, 0x0031] * 11  # words that look like the start of a frame
    first, cut_short, after, last = (
        stream16(values, f"00:00:0{i}:00:0S".encode()) for i in range(4)
    )
    framer = cg.make_stream16_framer()
    got = framer.feed(first + cut_short[:cut] + after + last, 0.0) + framer.flush()
    decoded = []
    for frame in got:
        try:
            cg.parse_stream16_frame(frame.data)
        except ProtocolError:
            continue
        decoded.append(frame.data)
    assert decoded == [first, after, last]
    assert framer.bad_frames + framer.resyncs >= 1


def test_stream16_garbage_is_skipped_and_counted() -> None:
    frame = stream16([1234] * 22)
    framer = cg.make_stream16_framer()
    got = framer.feed(b"\r\n\x00\xff\xfe junk \r\n" + frame + frame, 1.0)
    assert [f.data for f in got] == [frame, frame]
    assert framer.resyncs == 1 and framer.bad_frames == 0 and framer.flush() == []


def test_stream16_timestamp_format() -> None:
    ts = cg.format_stream16_timestamp(3600 * 13 + 60 * 7 + 9.25, sample=13)
    assert ts == b"13:07:09:25:3S" and cg.stream16_header_ok(cg.STREAM16_SYNC + ts)


def test_sensor_count_reply() -> None:
    frame = cg.format_frame(b"S", bytes([60] * 22), status=1)
    assert cg.parse_sensor_count_reply(frame + b"?S\x16\x00") == 22
    assert cg.parse_sensor_count_reply(b"?S\x12\x00") == 18
    assert cg.parse_sensor_count_reply(frame + b"?S\x16") is None  # not terminated yet
    # A streamed frame whose last sensor bytes are '?', 'S' and whose status byte is 1.
    lookalike = cg.format_frame(b"S", bytes([60] * 20) + b"?S", status=1)
    assert cg.parse_sensor_count_reply(lookalike) is None
    assert cg.parse_sensor_count_reply(b"S\x10\x10?S\x16\x00") == 22  # after a cut frame


# ---------------------------------------------------------------- 5DT


def test_glove5_packet_and_trailer() -> None:
    packet = fivedt.format_glove5([1, 2, 3, 4, 5, 6, 7])
    assert len(packet) == 9 and packet[0] == 0x80
    framer = FixedPacketFramer(
        b"\x80", 9, lambda p: fivedt._sum_ok(p, 0), optional_trailers=(b"U",)
    )
    frames = framer.feed(b"\x01\x02" + packet + b"\x55" + packet, 0.0)
    assert [fivedt.parse_glove5(fr.data).tolist() for fr in frames] == [[1, 2, 3, 4, 5, 6, 7]] * 2
    assert framer.resyncs == 1 and framer.bad_frames == 0
    corrupt = bytearray(packet)
    corrupt[3] ^= 0x40
    with pytest.raises(ProtocolError, match="checksum"):
        fivedt.parse_glove5(bytes(corrupt), verify=True)
    # the checksum rule is not published: by default it is not checked
    assert fivedt.parse_glove5(bytes(corrupt))[2] == 3 ^ 0x40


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


def _stream16_frames() -> tuple[Callable[[], Framer], Decoder, list[bytes]]:
    frames = [
        cg.format_stream16_frame([1 + (0x0D0A * i + 97 * k) % 4094 for k in range(22)],
                                 f"10:00:0{i}:00:{i}S".encode())
        for i in range(5)
    ]  # fmt: skip
    return cg.make_stream16_framer, cg.parse_stream16_frame, frames


def _glove5_frames() -> tuple[Callable[[], Framer], Decoder, list[bytes]]:
    packets = [fivedt.format_glove5([i * 30 + k for k in range(7)]) for i in range(5)]

    def framer() -> Framer:
        check = lambda p: fivedt._sum_ok(p, 0)  # noqa: E731
        return FixedPacketFramer(b"\x80", 9, check, optional_trailers=(b"\x55",))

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
    "cyberglove_stream16": _stream16_frames,
}


def _run(framer: Framer, decode: Decoder, chunks: list[bytes]) -> list[bytes]:
    """Feed chunks, decode every frame; ProtocolError is the only allowed failure."""
    good: list[bytes] = []
    for i, chunk in enumerate(chunks):
        frames = framer.feed(chunk, float(i))
        if i == len(chunks) - 1:
            frames += framer.flush()  # the line goes idle after the last chunk
        for frame in frames:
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


@given(
    values=st.lists(
        st.lists(st.sampled_from([1, 0x0D0A, 0x000D, 0x0A00, 0x0031, 0x0D00, 4094])
                 | st.integers(1, 4094), min_size=22, max_size=22),
        min_size=1, max_size=5,
    ),
    cuts=st.lists(st.integers(0, 10_000), max_size=8),
)  # fmt: skip
def test_stream16_any_values_any_split_round_trip(values: list[list[int]], cuts: list[int]) -> None:
    frames = [cg.format_stream16_frame(v, TIMESTAMP) for v in values]
    framer = cg.make_stream16_framer()
    got = _run(framer, cg.parse_stream16_frame, _split(b"".join(frames), cuts) or [b""])
    assert got == frames
    assert [cg.parse_stream16_frame(f)[0].tolist() for f in got] == values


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
