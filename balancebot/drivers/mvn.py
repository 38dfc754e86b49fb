"""Xsens MVN real-time network streaming protocol (MXTP): parse and build datagrams.

Pure functions, no sockets. A datagram is a 24-byte big-endian header and a payload:

    offset size  field
    0      6     b"MXTP" + two ASCII digits of the message type (b"02", b"20", b"24", ...)
    6      4     sample counter, uint32, +1 per sample
    10     1     datagram counter: bits 0-6 index within the sample, bit 7 = last of the sample
    11     1     number of items in this datagram
    12     4     time code, uint32 [ms] of MVN's clock
    16     1     character ID
    17     1     number of body segments (23)
    18     1     number of props
    19     1     number of finger-tracking segments
    20     2     reserved
    22     2     payload size, uint16 [bytes] = datagram length - 24

Bytes 17-19 came with MVN 2019 / 2018.3 and the payload size with MVN 2018 (comments of Xsens'
own example parser, ``Datagram::deserialize`` in the Developer Toolkit sample, also in
hrii-iit/xsens_mvn_sdk ``src/datagram.cpp``); older versions leave them zero. A zero payload
size is therefore "not given": the payload is then checked by its item sizes alone.

Payloads, big-endian, floats IEEE-754 32-bit, in MVN's Z-up right-handed frame:

- ``02`` pose quaternion, 32 B per item: int32 segment ID (index + 1), position x, y, z
  (metres per the MVN manual; the spec says cm, the receiver checks), quaternion w, x, y, z.
- ``20`` joint angles, 20 B per item: int32 parent and child point IDs (256·segment ID + local
  point), rotation about x, y, z [deg].
- ``24`` centre of mass: position x, y, z (12 B); velocity [m/s] and acceleration [m/s²] follow
  when the payload is at least 36 B.
- ``25`` time code and every other type: skipped by the payload size.

A sample too large for one datagram is split: same sample counter, consecutive datagram
indices, bit 7 set on the last one. Anything malformed raises :class:`MvnParseError`.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from balancebot.core.errors import DriverError

HEADER = struct.Struct(">6sIBBIBBBB2sH")
POSE_ITEM = struct.Struct(">i3f4f")
JOINT_ITEM = struct.Struct(">ii3f")
COM_POSITION = struct.Struct(">3f")
COM_KINEMATICS = struct.Struct(">9f")

MAGIC = b"MXTP"
POSE_QUATERNION, JOINT_ANGLES, CENTER_OF_MASS, TIME_CODE = "02", "20", "24", "25"
LAST_DATAGRAM_BIT = 0x80
BODY_SEGMENT_COUNT = 23
POINTS_PER_SEGMENT = 256
MAX_DATAGRAM_SIZE = 1472  # bytes: one Ethernet MTU minus the IPv4 and UDP headers
QUATERNION_NORM_TOLERANCE = 0.02


class Segment(enum.IntEnum):
    """MVN body segment IDs as sent on the wire (segment index + 1)."""

    PELVIS = 1
    L5 = 2
    L3 = 3
    T12 = 4
    T8 = 5
    NECK = 6
    HEAD = 7
    RIGHT_SHOULDER = 8
    RIGHT_UPPER_ARM = 9
    RIGHT_FOREARM = 10
    RIGHT_HAND = 11
    LEFT_SHOULDER = 12
    LEFT_UPPER_ARM = 13
    LEFT_FOREARM = 14
    LEFT_HAND = 15
    RIGHT_UPPER_LEG = 16
    RIGHT_LOWER_LEG = 17
    RIGHT_FOOT = 18
    RIGHT_TOE = 19
    LEFT_UPPER_LEG = 20
    LEFT_LOWER_LEG = 21
    LEFT_FOOT = 22
    LEFT_TOE = 23


class MvnParseError(DriverError):
    """A datagram that is not valid MXTP; ``reason`` is short and stable, fit to count by."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"malformed MVN datagram: {reason}")


@dataclass(frozen=True)
class Header:
    """The 24-byte datagram header, decoded (``time_code_ms`` in ms of MVN's clock)."""

    message_type: str
    sample_counter: int
    datagram_index: int
    is_last: bool
    item_count: int
    time_code_ms: int
    character_id: int
    body_segment_count: int
    prop_count: int
    finger_segment_count: int
    payload_size: int


@dataclass(frozen=True)
class SegmentPose:
    """One type-02 item: position in stream units (m, or cm from some MVN versions)."""

    segment_id: int
    position: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]


@dataclass(frozen=True)
class JointAngle:
    """One type-20 item: rotation of the child about the parent's x, y, z axes [deg]."""

    parent_point_id: int
    child_point_id: int
    angles_deg: tuple[float, float, float]

    @property
    def parent_segment(self) -> int:
        return self.parent_point_id // POINTS_PER_SEGMENT

    @property
    def child_segment(self) -> int:
        return self.child_point_id // POINTS_PER_SEGMENT


@dataclass(frozen=True)
class PoseQuaternion:
    """Type 02 (one datagram of the sample: its part of the segments)."""

    header: Header
    segments: tuple[SegmentPose, ...]


@dataclass(frozen=True)
class JointAngles:
    """Type 20 (one datagram of the sample: its part of the joints)."""

    header: Header
    joints: tuple[JointAngle, ...]


@dataclass(frozen=True)
class CenterOfMass:
    """Type 24: CoM position (stream units), velocity [m/s] and acceleration [m/s²] if sent."""

    header: Header
    position: tuple[float, float, float]
    velocity: tuple[float, float, float] | None = None
    acceleration: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Skipped:
    """A valid datagram of a type balancebot does not use (time code 25, meta data, ...)."""

    header: Header


Datagram = PoseQuaternion | JointAngles | CenterOfMass | Skipped


def parse_datagram(data: bytes) -> Datagram:
    """Decode one UDP datagram; raise :class:`MvnParseError` if it is malformed."""
    header = parse_header(data)
    payload = memoryview(data)[HEADER.size :]
    if header.message_type == POSE_QUATERNION:
        return PoseQuaternion(header, _parse_segments(header, payload))
    if header.message_type == JOINT_ANGLES:
        return JointAngles(header, _parse_joints(header, payload))
    if header.message_type == CENTER_OF_MASS:
        return _parse_center_of_mass(header, payload)
    return Skipped(header)


def parse_header(data: bytes) -> Header:
    """Decode and check the header against the datagram length."""
    if len(data) < HEADER.size:
        raise MvnParseError("shorter than the 24-byte header")
    (
        ident,
        counter,
        datagram_counter,
        items,
        time_ms,
        character,
        bodies,
        props,
        fingers,
        _,
        size,
    ) = HEADER.unpack_from(data)
    if ident[:4] != MAGIC:
        raise MvnParseError("no MXTP identifier")
    if not ident[4:].isdigit():
        raise MvnParseError("message type is not two ASCII digits")
    if size and size != len(data) - HEADER.size:  # 0: an MVN older than 2018 gives none
        raise MvnParseError("payload size field does not match the datagram length")
    return Header(
        message_type=ident[4:].decode("ascii"),
        sample_counter=counter,
        datagram_index=datagram_counter & ~LAST_DATAGRAM_BIT,
        is_last=bool(datagram_counter & LAST_DATAGRAM_BIT),
        item_count=items,
        time_code_ms=time_ms,
        character_id=character,
        body_segment_count=bodies,
        prop_count=props,
        finger_segment_count=fingers,
        payload_size=size,
    )


def _check_items(header: Header, payload: memoryview, item: struct.Struct) -> None:
    if len(payload) % item.size:
        raise MvnParseError(f"type {header.message_type} payload not a multiple of {item.size} B")
    if header.item_count != len(payload) // item.size:
        raise MvnParseError("item count does not match the payload size")


def _finite(values: Sequence[float]) -> bool:
    return all(map(math.isfinite, values))


def _parse_segments(header: Header, payload: memoryview) -> tuple[SegmentPose, ...]:
    _check_items(header, payload, POSE_ITEM)
    segments = []
    for segment_id, *values in POSE_ITEM.iter_unpack(payload):
        if segment_id < 1:
            raise MvnParseError("segment ID below 1")
        if not _finite(values):
            raise MvnParseError("non-finite number")
        quaternion = tuple(values[3:])
        if abs(math.sqrt(sum(q * q for q in quaternion)) - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise MvnParseError("quaternion not of unit length")
        segments.append(SegmentPose(segment_id, tuple(values[:3]), quaternion))
    return tuple(segments)


def _parse_joints(header: Header, payload: memoryview) -> tuple[JointAngle, ...]:
    _check_items(header, payload, JOINT_ITEM)
    joints = []
    for parent, child, *angles in JOINT_ITEM.iter_unpack(payload):
        if min(parent, child) < POINTS_PER_SEGMENT:
            raise MvnParseError("point ID names no segment")
        if not _finite(angles):
            raise MvnParseError("non-finite number")
        joints.append(JointAngle(parent, child, tuple(angles)))
    return tuple(joints)


def _parse_center_of_mass(header: Header, payload: memoryview) -> CenterOfMass:
    if len(payload) < COM_POSITION.size:
        raise MvnParseError("centre-of-mass payload shorter than 12 B")
    if len(payload) < COM_KINEMATICS.size:
        position = COM_POSITION.unpack_from(payload)
        if not _finite(position):
            raise MvnParseError("non-finite number")
        return CenterOfMass(header, position)
    values = COM_KINEMATICS.unpack_from(payload)
    if not _finite(values):
        raise MvnParseError("non-finite number")
    return CenterOfMass(header, values[:3], values[3:6], values[6:9])


def build_datagram(
    message_type: str,
    sample_counter: int,
    payload: bytes,
    *,
    datagram_index: int = 0,
    is_last: bool = True,
    item_count: int = 0,
    time_code_ms: int = 0,
    character_id: int = 0,
) -> bytes:
    """Header + payload for one datagram (23 body segments, no props, no fingers)."""
    if len(message_type) != 2 or not message_type.isdigit():
        raise ValueError(f"message type must be two digits, got {message_type!r}")
    if not 0 <= datagram_index < LAST_DATAGRAM_BIT:
        raise ValueError(f"datagram index {datagram_index} outside 0..127")
    if len(payload) > 0xFFFF:
        raise ValueError(f"payload of {len(payload)} B exceeds the uint16 size field")
    header = HEADER.pack(
        MAGIC + message_type.encode("ascii"),
        sample_counter,
        datagram_index | (LAST_DATAGRAM_BIT if is_last else 0),
        item_count,
        time_code_ms,
        character_id,
        BODY_SEGMENT_COUNT,
        0,
        0,
        b"\0\0",
        len(payload),
    )
    return header + payload


def with_legacy_header(datagram: bytes) -> bytes:
    """The datagram as an MVN older than 2018 sends it: header bytes 17-23 zero (no segment,
    prop and finger counts, no payload size)."""
    return datagram[:17] + bytes(7) + datagram[HEADER.size :]


def _build_split(
    message_type: str,
    sample_counter: int,
    items: Sequence[bytes],
    item_size: int,
    max_datagram_size: int,
    time_code_ms: int,
    character_id: int,
) -> list[bytes]:
    per_datagram = min((max_datagram_size - HEADER.size) // item_size, 0xFF)
    if per_datagram < 1:
        raise ValueError(f"max_datagram_size {max_datagram_size} B holds no {item_size}-B item")
    chunks = [items[i : i + per_datagram] for i in range(0, len(items), per_datagram)] or [[]]
    if len(chunks) > LAST_DATAGRAM_BIT:
        raise ValueError(f"a sample of {len(items)} items needs more than 128 datagrams")
    return [
        build_datagram(
            message_type,
            sample_counter,
            b"".join(chunk),
            datagram_index=index,
            is_last=index == len(chunks) - 1,
            item_count=len(chunk),
            time_code_ms=time_code_ms,
            character_id=character_id,
        )
        for index, chunk in enumerate(chunks)
    ]


def build_pose_quaternion(
    sample_counter: int,
    segments: Sequence[SegmentPose],
    *,
    time_code_ms: int = 0,
    character_id: int = 0,
    max_datagram_size: int = MAX_DATAGRAM_SIZE,
) -> list[bytes]:
    """Type-02 datagrams for one sample, split so none exceeds ``max_datagram_size`` bytes."""
    items = [POSE_ITEM.pack(s.segment_id, *s.position, *s.quaternion_wxyz) for s in segments]
    return _build_split(
        POSE_QUATERNION,
        sample_counter,
        items,
        POSE_ITEM.size,
        max_datagram_size,
        time_code_ms,
        character_id,
    )


def build_joint_angles(
    sample_counter: int,
    joints: Sequence[JointAngle],
    *,
    time_code_ms: int = 0,
    character_id: int = 0,
    max_datagram_size: int = MAX_DATAGRAM_SIZE,
) -> list[bytes]:
    """Type-20 datagrams for one sample, split so none exceeds ``max_datagram_size`` bytes."""
    items = [JOINT_ITEM.pack(j.parent_point_id, j.child_point_id, *j.angles_deg) for j in joints]
    return _build_split(
        JOINT_ANGLES,
        sample_counter,
        items,
        JOINT_ITEM.size,
        max_datagram_size,
        time_code_ms,
        character_id,
    )


def build_center_of_mass(
    sample_counter: int,
    position: Sequence[float],
    velocity: Sequence[float] | None = None,
    acceleration: Sequence[float] | None = None,
    *,
    time_code_ms: int = 0,
    character_id: int = 0,
) -> bytes:
    """One type-24 datagram: 12 B position, or 36 B with velocity and acceleration."""
    if (velocity is None) != (acceleration is None):
        raise ValueError("give both velocity and acceleration, or neither")
    if velocity is None or acceleration is None:
        payload = COM_POSITION.pack(*position)
    else:
        payload = COM_KINEMATICS.pack(*position, *velocity, *acceleration)
    return build_datagram(
        CENTER_OF_MASS,
        sample_counter,
        payload,
        item_count=1,
        time_code_ms=time_code_ms,
        character_id=character_id,
    )


def point_id(segment: int, local_point: int) -> int:
    """Type-20 point ID of a point on a segment: 256·segment ID + local point ID."""
    return POINTS_PER_SEGMENT * segment + local_point
