"""MVN wire protocol: hand-built datagrams of every type, malformed input, round trips."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from balancebot.core.errors import DriverError
from balancebot.drivers.mvn import (
    CenterOfMass,
    JointAngle,
    JointAngles,
    MvnParseError,
    PoseQuaternion,
    SegmentPose,
    Skipped,
    build_center_of_mass,
    build_joint_angles,
    build_pose_quaternion,
    parse_datagram,
)


def header(
    message_type: bytes,
    payload: bytes,
    *,
    counter: int = 7,
    datagram_counter: int = 0x80,
    items: int = 0,
    time_ms: int = 1234,
    character: int = 0,
) -> bytes:
    """A header packed field by field from the spec table (independent of the builders)."""
    return (
        b"MXTP"
        + message_type
        + struct.pack(">I", counter)
        + bytes([datagram_counter, items])
        + struct.pack(">I", time_ms)
        + bytes([character, 23, 0, 0])
        + b"\0\0"
        + struct.pack(">H", len(payload))
        + payload
    )


def test_header_is_24_bytes_and_decoded():
    datagram = parse_datagram(header(b"99", b"abc", counter=0xDEADBEEF, time_ms=42, character=3))
    h = datagram.header
    assert isinstance(datagram, Skipped)
    assert (h.message_type, h.sample_counter, h.time_code_ms, h.character_id) == (
        "99",
        0xDEADBEEF,
        42,
        3,
    )
    assert (h.body_segment_count, h.prop_count, h.finger_segment_count, h.payload_size) == (
        23,
        0,
        0,
        3,
    )


@pytest.mark.parametrize(
    ("datagram_counter", "index", "last"), [(0x80, 0, True), (0x00, 0, False), (0x82, 2, True)]
)
def test_datagram_counter_bits(datagram_counter, index, last):
    h = parse_datagram(header(b"25", b"", datagram_counter=datagram_counter)).header
    assert (h.datagram_index, h.is_last) == (index, last)


def test_pose_quaternion_type_02():
    half = math.sqrt(0.5)
    payload = struct.pack(">i3f4f", 22, 0.0, 0.1, 0.08, 1.0, 0.0, 0.0, 0.0) + struct.pack(
        ">i3f4f", 18, 0.5, -0.1, 0.25, half, 0.0, 0.0, half
    )
    datagram = parse_datagram(header(b"02", payload, items=2))
    assert isinstance(datagram, PoseQuaternion)
    left, right = datagram.segments
    assert left.segment_id == 22
    assert left.position == pytest.approx((0.0, 0.1, 0.08), abs=1e-7)
    assert left.quaternion_wxyz == (1.0, 0.0, 0.0, 0.0)
    assert right.segment_id == 18
    assert right.quaternion_wxyz == pytest.approx((half, 0.0, 0.0, half), abs=1e-7)


def test_joint_angles_type_20():
    payload = struct.pack(">ii3f", 256 * 9 + 3, 256 * 10 + 0, 1.5, -2.0, 90.0)
    datagram = parse_datagram(header(b"20", payload, items=1))
    assert isinstance(datagram, JointAngles)
    (joint,) = datagram.joints
    assert (joint.parent_segment, joint.child_segment) == (9, 10)
    assert (joint.parent_point_id, joint.child_point_id) == (2307, 2560)
    assert joint.angles_deg == (1.5, -2.0, 90.0)


def test_center_of_mass_type_24_position_only():
    datagram = parse_datagram(header(b"24", struct.pack(">3f", 0.5, 0.25, 1.0), items=1))
    assert isinstance(datagram, CenterOfMass)
    assert datagram.position == (0.5, 0.25, 1.0)
    assert datagram.velocity is None and datagram.acceleration is None


def test_center_of_mass_type_24_with_velocity_and_acceleration():
    values = (0.5, 0.25, 1.0, 0.125, -0.5, 0.0, 2.0, 0.0, -4.0)
    datagram = parse_datagram(header(b"24", struct.pack(">9f", *values), items=1))
    assert datagram.position == values[:3]
    assert datagram.velocity == values[3:6]
    assert datagram.acceleration == values[6:]


@pytest.mark.parametrize(
    "payload", [struct.pack(">i12s", 12, b"01:02:03.456"), b"01:02:03.456", b""]
)
def test_time_code_type_25_is_skipped(payload):
    assert isinstance(parse_datagram(header(b"25", payload)), Skipped)


def test_unknown_type_skipped_by_payload_size():
    datagram = parse_datagram(header(b"13", bytes(range(200)), items=5))
    assert isinstance(datagram, Skipped)
    assert datagram.header.payload_size == 200


POSE = struct.pack(">i3f4f", 1, 0.0, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "shorter than the 24-byte header"),
        (header(b"02", POSE, items=1)[:23], "shorter than the 24-byte header"),
        (b"MXTQ" + header(b"02", POSE, items=1)[4:], "no MXTP identifier"),
        (header(b"0x", POSE, items=1), "message type is not two ASCII digits"),
        (header(b"02", POSE, items=1)[:-1], "payload size field does not match"),
        (header(b"02", POSE, items=1) + b"\0", "payload size field does not match"),
        (header(b"02", POSE[:-4] + b"\0" * 3, items=1), "payload not a multiple of 32 B"),
        (header(b"02", POSE, items=2), "item count does not match"),
        (header(b"02", struct.pack(">i3f4f", 0, 0, 0, 0, 1, 0, 0, 0), items=1), "segment ID"),
        (header(b"02", struct.pack(">i3f4f", 1, math.nan, 0, 0, 1, 0, 0, 0), items=1), "finite"),
        (header(b"02", struct.pack(">i3f4f", 1, 0, 0, 0, 0.5, 0, 0, 0), items=1), "quaternion"),
        (header(b"20", struct.pack(">ii3f", 9, 2560, 0, 0, 0), items=1), "point ID"),
        (header(b"20", struct.pack(">ii3f", 2304, 2560, 0, math.inf, 0), items=1), "finite"),
        (header(b"24", struct.pack(">2f", 0, 0), items=1), "shorter than 12 B"),
        (header(b"24", struct.pack(">3f", 0, math.nan, 0), items=1), "finite"),
    ],
)
def test_malformed_datagrams_name_the_reason(data, reason):
    with pytest.raises(MvnParseError, match=reason) as caught:
        parse_datagram(data)
    assert isinstance(caught.value, DriverError)
    assert reason in caught.value.reason


def test_large_pose_split_across_datagrams():
    segments = [SegmentPose(i, (0.0, 0.0, i / 4), (1.0, 0.0, 0.0, 0.0)) for i in range(1, 24)]
    datagrams = build_pose_quaternion(5, segments, max_datagram_size=24 + 10 * 32)
    assert [d[10] for d in datagrams] == [0x00, 0x01, 0x82]
    parsed = [parse_datagram(d) for d in datagrams]
    assert [p.header.item_count for p in parsed] == [10, 10, 3]
    assert {p.header.sample_counter for p in parsed} == {5}
    assert [s for p in parsed for s in p.segments] == segments


def test_23_segments_fit_one_datagram():
    segments = [SegmentPose(i, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)) for i in range(1, 24)]
    (datagram,) = build_pose_quaternion(0, segments)
    assert len(datagram) == 24 + 23 * 32
    assert datagram[10] == 0x80


# Round trips: values exactly representable as float32 survive build→parse unchanged.
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
counters = st.integers(0, 2**32 - 1)


def _f32(x: float) -> float:
    return struct.unpack(">f", struct.pack(">f", x))[0]


@st.composite
def unit_quaternions(draw) -> tuple[float, float, float, float]:
    q = draw(st.tuples(*[st.floats(-1, 1)] * 4))
    norm = math.sqrt(sum(c * c for c in q))
    assume(norm > 0.1)
    return tuple(_f32(c / norm) for c in q)


segment_poses = st.builds(
    SegmentPose, st.integers(1, 2**31 - 1), st.tuples(f32, f32, f32), unit_quaternions()
)
joint_angles = st.builds(
    JointAngle,
    st.integers(256, 2**31 - 1),
    st.integers(256, 2**31 - 1),
    st.tuples(f32, f32, f32),
)


@given(counters, st.lists(segment_poses, max_size=120), st.integers(56, 2000))
def test_pose_round_trip(counter, segments, max_size):
    datagrams = build_pose_quaternion(counter, segments, max_datagram_size=max_size)
    parsed = [parse_datagram(d) for d in datagrams]
    assert all(len(d) <= max_size for d in datagrams)
    assert [p.header.datagram_index for p in parsed] == list(range(len(parsed)))
    assert [p.header.is_last for p in parsed] == [False] * (len(parsed) - 1) + [True]
    assert [s for p in parsed for s in p.segments] == segments


@given(counters, st.lists(joint_angles, max_size=60), st.integers(44, 2000))
def test_joint_angles_round_trip(counter, joints, max_size):
    parsed = [
        parse_datagram(d) for d in build_joint_angles(counter, joints, max_datagram_size=max_size)
    ]
    assert {p.header.sample_counter for p in parsed} == {counter}
    assert [j for p in parsed for j in p.joints] == joints


@given(counters, st.tuples(f32, f32, f32), st.none() | st.tuples(*[st.tuples(f32, f32, f32)] * 2))
def test_center_of_mass_round_trip(counter, position, kinematics):
    velocity, acceleration = kinematics or (None, None)
    parsed = parse_datagram(build_center_of_mass(counter, position, velocity, acceleration))
    assert (parsed.position, parsed.velocity, parsed.acceleration) == (
        position,
        velocity,
        acceleration,
    )


@given(st.binary(max_size=300))
def test_random_bytes_raise_only_parse_errors(data):
    try:
        parse_datagram(data)
    except MvnParseError as err:
        assert err.reason


@given(
    st.sampled_from([b"02", b"20", b"24", b"25", b"77"]),
    st.binary(max_size=200),
    st.integers(0, 255),
)
def test_random_payloads_raise_only_parse_errors(message_type, payload, items):
    try:
        parse_datagram(header(message_type, payload, items=items))
    except MvnParseError as err:
        assert err.reason


def legacy(datagram: bytes) -> bytes:
    """Bytes 17-23 zeroed field by field: MVN before 2018 has no counts and no payload size."""
    return datagram[:17] + b"\0\0\0" + b"\0\0" + b"\0\0" + datagram[24:]


def test_zero_payload_size_means_not_given_and_items_are_checked_instead():
    pose = parse_datagram(legacy(header(b"02", POSE, items=1)))
    assert isinstance(pose, PoseQuaternion) and pose.header.payload_size == 0
    assert pose.segments[0].position == pytest.approx((0.0, 0.0, 0.9))
    com = parse_datagram(legacy(header(b"24", struct.pack(">3f", 0.1, 0.0, 1.0), items=1)))
    assert isinstance(com, CenterOfMass) and com.position == pytest.approx((0.1, 0.0, 1.0))
    with pytest.raises(MvnParseError, match="payload not a multiple of 32 B"):
        parse_datagram(legacy(header(b"02", POSE + b"\0", items=1)))
    with pytest.raises(MvnParseError, match="item count does not match"):
        parse_datagram(legacy(header(b"02", POSE, items=2)))


def test_a_given_payload_size_that_is_wrong_is_still_rejected():
    datagram = bytearray(header(b"02", POSE, items=1))
    datagram[22:24] = struct.pack(">H", len(POSE) - 1)
    with pytest.raises(MvnParseError, match="payload size field does not match"):
        parse_datagram(bytes(datagram))
