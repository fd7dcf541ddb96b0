"""The daemon's template encoder packs exactly what ``wire.pose_payload`` packs."""

from __future__ import annotations

import msgpack
import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vhand_live import wire
from vhand_live.daemon.sockets import HandsPayloads
from vhand_live.model import DOF_NAMES
from vhand_live.model.pose import Hand
from vhand_live.wire import PosePayloadEncoder

ENCODER = PosePayloadEncoder()
finite = st.floats(allow_nan=False, allow_infinity=False)


@given(
    arrays(np.float64, 24, elements=finite),
    arrays(np.float64, 3, elements=finite),
    arrays(np.float64, 4, elements=finite),
    arrays(np.float64, (21, 3), elements=finite),
    st.sampled_from(["right", "left"]),
    st.integers(0, 2**64 - 1),
    finite,
    finite,
    st.text(max_size=40),
    st.dictionaries(st.sampled_from(DOF_NAMES), finite, max_size=24),
    st.booleans(),
)
def test_template_equals_pose_payload(
    angles: np.ndarray,
    position: np.ndarray,
    quaternion: np.ndarray,
    keypoints: np.ndarray,
    hand: str,
    seq: int,
    stamp: float,
    published: float,
    source: str,
    corrections: dict[str, float],
    stale: bool,
) -> None:
    kwargs = dict(
        hand=hand,
        seq=seq,
        stamp=stamp,
        source=source,
        corrections_deg=corrections,
        published=published,
        stale=stale,
    )
    got = ENCODER.encode(angles, position, quaternion, keypoints, **kwargs)  # type: ignore[arg-type]
    want = wire.pose_payload(angles, position, quaternion, keypoints_m=keypoints, **kwargs)  # type: ignore[arg-type]
    assert got == want
    fields = msgpack.unpackb(got)
    assert fields["seq"] == seq and fields.get("stale", False) == stale
    assert fields["angles_deg"] == dict(zip(DOF_NAMES, angles.tolist(), strict=True))
    assert fields["keypoints_m"] == keypoints.tolist()


# vhand.pose/1 as the public interface states it (README "Wire schemas"): key -> type
SPEC_TYPES = {
    "schema": str,
    "seq": int,
    "stamp": float,
    "published": float,
    "source": str,
    "hand": str,
    "angles_deg": dict,
    "root": dict,
    "keypoints_m": list,
    "corrections_deg": dict,
}


@given(
    arrays(np.float64, 24, elements=finite),
    arrays(np.float64, (21, 3), elements=finite),
    st.integers(0, 2**63 - 1),
    st.dictionaries(st.sampled_from(DOF_NAMES), finite, max_size=5),
    st.booleans(),
)
def test_template_bytes_decode_to_the_spec(
    angles: np.ndarray, keypoints: np.ndarray, seq: int, corrections: dict[str, float], stale: bool
) -> None:
    quaternion = np.array([0.5, -0.5, 0.5, 0.5])
    got = ENCODER.encode(
        angles, np.array([0.1, -0.2, 0.3]), quaternion, keypoints,
        hand="left", seq=seq, stamp=12.5, source="sim", corrections_deg=corrections, stale=stale,
    )  # fmt: skip
    fields = msgpack.unpackb(got)
    assert set(fields) == set(SPEC_TYPES) | ({"stale"} if stale else set())
    for key, kind in SPEC_TYPES.items():
        assert type(fields[key]) is kind, key
    assert fields["schema"] == "vhand.pose/1" and fields["hand"] == "left"
    assert list(fields["angles_deg"]) == list(DOF_NAMES)
    assert all(type(v) is float for v in fields["angles_deg"].values())
    assert set(fields["root"]) == {"position_m", "quaternion_wxyz"}
    assert fields["root"]["quaternion_wxyz"] == quaternion.tolist()
    assert [len(p) for p in fields["keypoints_m"]] == [3] * 21
    assert all(type(v) is float for p in fields["keypoints_m"] for v in p)
    assert fields["corrections_deg"] == corrections
    # and the checked decoder reads back what went in
    msg = wire.decode_pose(got)
    np.testing.assert_array_equal(msg.pose.angles_deg[0], angles)
    np.testing.assert_array_equal(msg.keypoints_m, keypoints)
    assert msg.seq == seq and msg.stale == stale and msg.corrections_deg == corrections


def test_template_packs_any_mapping_of_corrections_and_many_sources() -> None:
    from types import MappingProxyType

    encoder = PosePayloadEncoder()
    arrays_ = (np.zeros(24), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros((21, 3)))
    corrections = MappingProxyType({"index_pip_flex": -2.5})
    for i in range(100):  # more sources than the encoder caches: each still packs right
        kwargs = dict(
            hand="right", seq=i, stamp=1.0, source=f"s{i}", corrections_deg=corrections,
            published=2.0,
        )  # fmt: skip
        got = encoder.encode(*arrays_, **kwargs)  # type: ignore[arg-type]
        assert got == wire.pose_payload(*arrays_[:3], keypoints_m=arrays_[3], **kwargs)  # type: ignore[arg-type]


@given(
    arrays(np.float64, 24, elements=finite),
    arrays(np.float64, (21, 3), elements=finite),
    st.dictionaries(st.sampled_from(DOF_NAMES), finite, max_size=5),
    st.booleans(),
)
def test_a_decoded_message_maps_back_to_the_bytes_it_came_from(
    angles: np.ndarray, keypoints: np.ndarray, corrections: dict[str, float], stale: bool
) -> None:
    payload = ENCODER.encode(
        angles, np.array([0.0, 0.1, 0.2]), np.array([1.0, 0.0, 0.0, 0.0]), keypoints,
        hand="right", seq=3, stamp=5.0, source="sim", corrections_deg=corrections, stale=stale,
    )  # fmt: skip
    message = wire.decode_pose(payload)
    assert wire.pack(message.to_map()) == payload


pose_bytes = st.none() | st.binary(min_size=1, max_size=64)


@given(st.integers(0, 2**64 - 1), finite, pose_bytes, pose_bytes, st.booleans())
def test_publishers_hands_payload_equals_hands_payload(
    seq: int, stamp: float, right: bytes | None, left: bytes | None, only_right: bool
) -> None:
    """The publisher's hands message is byte for byte ``wire.hands_payload``'s (which defines
    it), with either hand missing or None."""
    poses: dict[Hand, bytes | None] = (
        {"right": right} if only_right else {"right": right, "left": left}
    )
    assert HandsPayloads().payload(seq, stamp, poses) == wire.hands_payload(seq, stamp, poses)
