"""Xsens MVN receiver: the loop's :class:`MocapSource`, fed by MXTP datagrams over UDP.

Each ``latest()`` drains every datagram pending on a non-blocking socket, merges the parts of a
sample (types 02, 20, 24, each possibly split across datagrams) by sample counter, and returns
the newest complete sample as a :class:`HumanSample`, or None when nothing new is complete.
Nothing is raised from ``latest()``: malformed datagrams, foreign senders, lost parts, stream
restarts and socket errors are counted in :attr:`XsensReceiver.stats`.

Frames and units: samples are in MVN's Z-up world M (origin and heading fixed at its last
reset; the loop's registration carries them into the robot's world W, see
docs/conventions.md#frames; the fields keep the ``_W`` suffix); positions in m (scaled from cm when
the stream looks like centimetres), velocities in m/s, the elbow angle in rad. The up axis is
checked on every sample: the pelvis must be above the feet along +z (a pelvis-to-feet distance
alone is the same in a Y-up stream); samples of any other orientation are rejected, and
:attr:`XsensStats.up_axis` names the axis found.

Senders: ``endpoint.sender`` set, only that address is accepted; empty with ``latch_sender``
(the robot's rule), the first sender is latched and every other one rejected and counted as
foreign; empty without it (simulation, dry runs), any sender on the bound interface.

Elbow: the type-20 joint between the right upper arm (segment 9) and the right forearm (10).
MVN reports joint angles as rotations about the ISB-based joint axes x, y, z; for the elbow z is
flexion/extension (flexion positive), x ulnar/radial deviation, y pronation/supination, so
``elbow_rad`` is the z component converted from degrees. Verify the sign on the real suit.
"""

from __future__ import annotations

import math
import socket
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import cast

import numpy as np

from balancebot.core.closing import Closing
from balancebot.core.errors import DriverError
from balancebot.core.interfaces import HumanSample
from balancebot.core.profiles import XsensEndpoint
from balancebot.drivers.mvn import (
    CENTER_OF_MASS,
    JOINT_ANGLES,
    POSE_QUATERNION,
    CenterOfMass,
    Datagram,
    JointAngles,
    MvnParseError,
    PoseQuaternion,
    Segment,
    SegmentPose,
    Skipped,
    parse_datagram,
)

RECEIVE_BUFFER_BYTES = 65536  # the largest UDP datagram: nothing is ever truncated
MAX_DRAIN = 4096  # datagrams per latest() call, so a flood cannot stall the loop
MAX_PENDING_SAMPLES = 32  # partial samples kept while waiting for their other datagrams
RESTART_BACKWARD_SAMPLES = 64  # a counter this far behind the newest one = a stream restart
# Distinct sample counters behind the last delivered one, with nothing newer between them, that
# make a smaller backward jump a restart too (one late datagram is reordering, three in a row are
# a restarted counter): at 240 Hz the stream is starved for two samples, about 8 ms.
RESTART_AFTER_SAMPLES = 3
JOINT_STREAM_WINDOW = 16  # samples: type 20 is awaited while one arrived this recently
PLAUSIBLE_BODY_M = (0.25, 2.5)  # m, pelvis to feet and CoM to feet of a standing adult
CANDIDATE_SCALES = (1.0, 0.01)  # stream unit → m: metres, then centimetres
ELBOW = (Segment.RIGHT_UPPER_ARM, Segment.RIGHT_FOREARM)
HAND_SEGMENT = {"right": Segment.RIGHT_HAND, "left": Segment.LEFT_HAND}
AXES = "xyz"
COUNTERS = (
    "received",
    "delivered",
    "superseded",
    "stale",
    "incomplete",
    "restarts",
    "gaps",
    "foreign",
    "skipped",
    "socket_errors",
    "legacy_headers",
)


@dataclass(frozen=True)
class XsensStats:
    """Receiver counters since construction.

    ``received``: datagrams from the accepted sender; ``delivered``: samples returned;
    ``superseded``: complete samples dropped because a newer one was complete; ``stale``:
    datagrams whose counter was not newer than the last delivered sample; ``incomplete``:
    samples dropped with datagrams missing; ``restarts``: sample counter jumped back;
    ``gaps``: sample counters the stream skipped (lost or never sent); ``foreign``: datagrams
    from other addresses; ``skipped``: valid datagrams of unused types or other characters;
    ``legacy_headers``: datagrams without a payload size (MVN older than 2018);
    ``malformed``: rejected datagrams by reason; ``rejected``: complete samples that failed
    the sanity checks, by reason. ``pose_scale`` and ``com_scale`` convert the type-02 and
    type-24 positions to metres (None until decided); ``up_axis`` is the MVN axis along which
    the pelvis was above the feet in the last complete sample ("+z" is the only one accepted;
    None before any); ``sender`` the address accepted ("" = any); ``notes`` explains, once,
    each unit decision that was not metres and a latched sender.
    """

    received: int = 0
    delivered: int = 0
    superseded: int = 0
    stale: int = 0
    incomplete: int = 0
    restarts: int = 0
    gaps: int = 0
    foreign: int = 0
    skipped: int = 0
    socket_errors: int = 0
    legacy_headers: int = 0
    malformed: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    rejected: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    pose_scale: float | None = None
    com_scale: float | None = None
    up_axis: str | None = None
    sender: str = ""
    notes: tuple[str, ...] = ()


@dataclass
class _Parts:
    """The datagrams of one sample received so far, by type and datagram index."""

    t: float
    datagrams: dict[str, dict[int, PoseQuaternion | JointAngles | CenterOfMass]] = field(
        default_factory=dict
    )
    last_index: dict[str, int] = field(default_factory=dict)

    def add(self, datagram: PoseQuaternion | JointAngles | CenterOfMass, t: float) -> None:
        header = datagram.header
        self.datagrams.setdefault(header.message_type, {})[header.datagram_index] = datagram
        if header.is_last:
            self.last_index[header.message_type] = header.datagram_index
        self.t = t

    def has(self, message_type: str) -> bool:
        last = self.last_index.get(message_type)
        got = self.datagrams.get(message_type, {})
        return last is not None and got.keys() == set(range(last + 1))

    def ordered(self, message_type: str) -> list[Datagram]:
        parts = self.datagrams.get(message_type, {})
        return [parts[i] for i in sorted(parts)]


def quaternion_matrix(q_wxyz: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion ``(w, x, y, z)``, normalised first."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / math.sqrt(sum(c * c for c in q_wxyz))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _transform(pose: SegmentPose, scale: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quaternion_matrix(pose.quaternion_wxyz)
    T[:3, 3] = np.asarray(pose.position, dtype=float) * scale
    return T


class XsensReceiver(Closing):
    """Non-blocking UDP receiver of one MVN character, bound to ``endpoint.host:endpoint.port``.

    ``endpoint.sender`` set: datagrams from any other address are counted as foreign and
    dropped; unset with ``latch_sender``: the first sender is kept and all others dropped.
    ``clock`` stamps arrival times on the loop's clock [s]: ``HumanSample.t`` is the time the
    sample's last datagram was read. ``endpoint.hand`` names the hand in ``HumanSample.hand_W``.
    """

    def __init__(
        self,
        endpoint: XsensEndpoint,
        clock: Callable[[], float],
        *,
        character_id: int = 0,
        latch_sender: bool = False,
    ):
        self._clock = clock
        self._character_id = character_id
        self._sender = _resolve_sender(endpoint.sender)
        self._latch_sender = latch_sender
        self._hand = HAND_SEGMENT[endpoint.hand]
        self._socket = _bind(endpoint.host, endpoint.port)
        self._counts: Counter[str] = Counter()
        self._malformed: Counter[str] = Counter()
        self._rejected: Counter[str] = Counter()
        self._scales: dict[str, float] = {}
        self._notes: list[str] = []
        self._pending: dict[int, _Parts] = {}
        self._newest: int | None = None  # newest sample counter seen
        self._delivered: int | None = None  # counter of the last sample returned
        self._joints_seen: int | None = None  # counter of the last type-20 datagram
        self._behind: set[int] = set()  # counters behind the delivered one, none newer since
        self._up_axis: str | None = None

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (interface, UDP port): the ephemeral port when the endpoint asked for 0."""
        host, port = self._socket.getsockname()
        return str(host), int(port)

    @property
    def port(self) -> int:
        """The bound UDP port (the ephemeral one when the endpoint asked for port 0)."""
        return self.local_address[1]

    @property
    def stats(self) -> XsensStats:
        return XsensStats(
            **{name: self._counts[name] for name in COUNTERS},
            malformed=MappingProxyType(dict(self._malformed)),
            rejected=MappingProxyType(dict(self._rejected)),
            pose_scale=self._scales.get(POSE_QUATERNION),
            com_scale=self._scales.get(CENTER_OF_MASS),
            up_axis=self._up_axis,
            sender=self._sender,
            notes=tuple(self._notes),
        )

    def latest(self) -> HumanSample | None:
        """Drain the socket; newest complete sample not returned before, or None."""
        self._drain()
        return self._take_newest()

    def close(self) -> None:
        self._socket.close()

    def _drain(self) -> None:
        for _ in range(MAX_DRAIN):
            try:
                data, (address, _port) = self._socket.recvfrom(RECEIVE_BUFFER_BYTES)
            except BlockingIOError:
                return
            except OSError:
                self._counts["socket_errors"] += 1
                return
            if not self._sender and self._latch_sender:
                self._sender = address
                self._notes.append(f"latched the first sender, {address}; others are rejected")
            if self._sender and address != self._sender:
                self._counts["foreign"] += 1
                continue
            self._counts["received"] += 1
            try:
                datagram = parse_datagram(data)
            except MvnParseError as err:
                self._malformed[err.reason] += 1
                continue
            self._accept(datagram, self._clock())

    def _accept(self, datagram: Datagram, t: float) -> None:
        header = datagram.header
        if isinstance(datagram, Skipped) or header.character_id != self._character_id:
            self._counts["skipped"] += 1
            return
        if header.payload_size == 0:
            self._counts["legacy_headers"] += 1
        counter = header.sample_counter
        if self._newest is not None and counter < self._newest - RESTART_BACKWARD_SAMPLES:
            self._restart()
        if self._delivered is not None and counter <= self._delivered:
            if counter < self._delivered:
                self._behind.add(counter)
            if len(self._behind) < RESTART_AFTER_SAMPLES:
                self._counts["stale"] += 1
                return
            self._restart()
        self._behind.clear()
        if self._newest is not None and counter > self._newest + 1:
            self._counts["gaps"] += counter - self._newest - 1
        self._newest = counter if self._newest is None else max(self._newest, counter)
        if header.message_type == JOINT_ANGLES:
            self._joints_seen = (
                counter if self._joints_seen is None else max(self._joints_seen, counter)
            )
        self._pending.setdefault(counter, _Parts(t)).add(datagram, t)
        if len(self._pending) > MAX_PENDING_SAMPLES:
            del self._pending[min(self._pending)]
            self._counts["incomplete"] += 1

    def _restart(self) -> None:
        self._counts["restarts"] += 1
        self._counts["incomplete"] += len(self._pending)
        self._pending.clear()
        self._behind.clear()
        self._newest = self._delivered = self._joints_seen = None

    def _complete(self, parts: _Parts) -> bool:
        joints_expected = (
            self._joints_seen is not None
            and self._newest is not None
            and self._newest - self._joints_seen <= JOINT_STREAM_WINDOW
        )
        return (
            parts.has(POSE_QUATERNION)
            and parts.has(CENTER_OF_MASS)
            and (parts.has(JOINT_ANGLES) or not joints_expected)
        )

    def _take_newest(self) -> HumanSample | None:
        complete = [c for c, parts in self._pending.items() if self._complete(parts)]
        if not complete:
            return None
        counter = max(complete)
        for older in [c for c in self._pending if c < counter]:
            self._counts["superseded" if older in complete else "incomplete"] += 1
            del self._pending[older]
        parts = self._pending.pop(counter)
        self._delivered = counter
        sample = self._build(counter, parts)
        if sample is not None:
            self._counts["delivered"] += 1
        return sample

    def _build(self, counter: int, parts: _Parts) -> HumanSample | None:
        pose_datagrams = cast(list[PoseQuaternion], parts.ordered(POSE_QUATERNION))
        poses = {s.segment_id: s for d in pose_datagrams for s in d.segments}
        if not {Segment.PELVIS, Segment.LEFT_FOOT, Segment.RIGHT_FOOT} <= poses.keys():
            self._rejected["pose lacks the pelvis or a foot"] += 1
            return None
        com = cast(CenterOfMass, parts.ordered(CENTER_OF_MASS)[0])
        left, right = poses[Segment.LEFT_FOOT].position, poses[Segment.RIGHT_FOOT].position
        mid_feet = [(a + b) / 2 for a, b in zip(left, right, strict=True)]
        pelvis = poses[Segment.PELVIS].position
        self._up_axis = _up_axis([p - f for p, f in zip(pelvis, mid_feet, strict=True)])
        if self._up_axis != "+z":
            self._rejected[f"pelvis above the feet along {self._up_axis}, not +z"] += 1
            return None
        pose_scale = self._decide(POSE_QUATERNION, lambda s: s * math.dist(pelvis, mid_feet))
        if pose_scale is None:
            self._rejected["pelvis-to-feet distance implausible in m and in cm"] += 1
            return None
        feet_m = [c * pose_scale for c in mid_feet]
        com_scale = self._decide(
            CENTER_OF_MASS, lambda s: math.dist([c * s for c in com.position], feet_m)
        )
        if com_scale is None:
            self._rejected["CoM-to-feet distance implausible in m and in cm"] += 1
            return None
        return HumanSample(
            t=parts.t,
            counter=counter,
            com_W=np.asarray(com.position, dtype=float) * com_scale,
            T_W_foot_left=_transform(poses[Segment.LEFT_FOOT], pose_scale),
            T_W_foot_right=_transform(poses[Segment.RIGHT_FOOT], pose_scale),
            com_vel_W=None
            if com.velocity is None
            else np.asarray(com.velocity, dtype=float) * com_scale,
            elbow_rad=_elbow_rad(cast(list[JointAngles], parts.ordered(JOINT_ANGLES))),
            hand_W=_position(poses.get(self._hand), pose_scale),
            segments_W=_all_positions(poses, pose_scale),
        )

    def _decide(self, message_type: str, distance_m: Callable[[float], float]) -> float | None:
        """Stream-unit scale of a type: decided on the first plausible sample, then kept."""
        low, high = PLAUSIBLE_BODY_M
        chosen = self._scales.get(message_type)
        for scale in CANDIDATE_SCALES if chosen is None else (chosen,):
            if low <= distance_m(scale) <= high:
                if chosen is None:
                    self._scales[message_type] = scale
                    if scale != 1.0:
                        self._notes.append(
                            f"type {message_type} positions look like centimetres; "
                            f"scaled by {scale:g} to metres"
                        )
                return scale
        return None


def _up_axis(pelvis_from_feet: list[float]) -> str:
    """The signed MVN axis ("+z", "-y", ...) closest to the feet-to-pelvis direction.

    The quaternion stream is Z-up (MVN User Manual MV0319P, network streaming; protocol spec
    MV0305P §2.5), MVN's other streams Y-up (Xsens' example parser converts them with
    ``convertFromYupToZup``): a Y-up world here would put the CoM on a vertical plane.
    """
    index = max(range(3), key=lambda i: abs(pelvis_from_feet[i]))
    return ("+" if pelvis_from_feet[index] >= 0 else "-") + AXES[index]


def _position(pose: SegmentPose | None, scale: float) -> np.ndarray | None:
    return None if pose is None else np.asarray(pose.position, dtype=float) * scale


def _all_positions(poses: Mapping[int, SegmentPose], scale: float) -> np.ndarray | None:
    """(23, 3) positions [m] in MVN segment order (ID 1..23); None unless all 23 were sent."""
    if not all(segment in poses for segment in Segment):
        return None
    return np.array([poses[segment].position for segment in Segment], dtype=float) * scale


def _elbow_rad(datagrams: list[JointAngles]) -> float | None:
    for joint in (j for d in datagrams for j in d.joints):
        if (joint.parent_segment, joint.child_segment) == ELBOW:
            return math.radians(joint.angles_deg[2])
    return None


def _resolve_sender(sender: str) -> str:
    if not sender:
        return ""
    try:
        return socket.gethostbyname(sender)
    except OSError as err:
        raise DriverError(f"Xsens sender address {sender!r} does not resolve: {err}") from None


def _bind(host: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as err:
        sock.close()
        reason = err.strerror or str(err)
        raise DriverError(
            f"cannot bind the Xsens MVN receiver to {host}:{port}: {reason}"
        ) from None
    sock.setblocking(False)
    return sock
