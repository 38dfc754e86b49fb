"""A synthetic standing person streamed as real Xsens MVN datagrams over UDP (loopback default).

The person stands in W (z up, facing +x, y to the left) with the ankles fixed at
``(0, ±stance_width/2, ankle_height)`` and the body an inverted pendulum about the ankle midpoint:
the motion sets the CoM ground projection, the CoM height follows from the pendulum length. Each
sample sends type 02 (23 segments, metres), 20 (22 joints, degrees, with the right elbow) and 24
(CoM position, velocity, acceleration), all from the same functions of time that tests use as the
ground truth.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import click
import numpy as np

from balancebot.closing import Closing
from balancebot.drivers.mvn import (
    MAX_DATAGRAM_SIZE,
    TIME_CODE,
    JointAngle,
    Segment,
    SegmentPose,
    build_center_of_mass,
    build_datagram,
    build_joint_angles,
    build_pose_quaternion,
    point_id,
    with_legacy_header,
)
from balancebot.drivers.xsens import ELBOW, quaternion_matrix
from balancebot.errors import DriverError

Motion = Literal["quiet", "sway", "lean-fwd", "lean-bwd"]
MOTIONS: tuple[str, ...] = get_args(Motion)

# Upright segment origins in W [m] for a person of about 1.75 m, ankles at the origin's sides.
UPRIGHT_W: dict[Segment, tuple[float, float, float]] = {
    Segment.PELVIS: (0.0, 0.0, 0.93),
    Segment.L5: (0.0, 0.0, 1.03),
    Segment.L3: (0.0, 0.0, 1.12),
    Segment.T12: (0.0, 0.0, 1.21),
    Segment.T8: (0.0, 0.0, 1.33),
    Segment.NECK: (0.0, 0.0, 1.50),
    Segment.HEAD: (0.0, 0.0, 1.60),
    Segment.RIGHT_SHOULDER: (0.0, -0.03, 1.45),
    Segment.RIGHT_UPPER_ARM: (0.0, -0.18, 1.42),
    Segment.LEFT_SHOULDER: (0.0, 0.03, 1.45),
    Segment.LEFT_UPPER_ARM: (0.0, 0.18, 1.42),
    Segment.LEFT_FOREARM: (0.0, 0.20, 1.13),
    Segment.LEFT_HAND: (0.0, 0.20, 0.87),
    Segment.RIGHT_UPPER_LEG: (0.0, -0.09, 0.93),
    Segment.RIGHT_LOWER_LEG: (0.0, -0.10, 0.50),
    Segment.LEFT_UPPER_LEG: (0.0, 0.09, 0.93),
    Segment.LEFT_LOWER_LEG: (0.0, 0.10, 0.50),
}
UPPER_ARM_M, FOREARM_M = 0.29, 0.26
TOE_OFFSET_M = (0.14, 0.0, -0.06)  # ball of the foot from the ankle, foot frame
# (parent, child) segments of MVN's 22 joints.
JOINTS: tuple[tuple[Segment, Segment], ...] = tuple(
    (Segment(p), Segment(c))
    for p, c in (
        (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 7),
        (5, 8), (8, 9), (9, 10), (10, 11), (5, 12), (12, 13), (13, 14), (14, 15),
        (1, 16), (16, 17), (17, 18), (18, 19), (1, 20), (20, 21), (21, 22), (22, 23),
    )
)  # fmt: skip
DERIVATIVE_STEP_S = 1e-4


def _quaternion_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _quaternion_tilting_z_to(u: np.ndarray) -> np.ndarray:
    """Shortest rotation (w, x, y, z) taking +z to the unit vector ``u``."""
    axis = np.cross([0.0, 0.0, 1.0], u)
    sin_angle = float(np.linalg.norm(axis))
    if sin_angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    half = math.atan2(sin_angle, u[2]) / 2
    return np.concatenate([[math.cos(half)], axis / sin_angle * math.sin(half)])


@dataclass(frozen=True)
class SyntheticPerson:
    """A standing person in W whose CoM moves with ``motion``; every length in m, time in s.

    - ``quiet``: small sway around ``quiet_offset_m`` ahead of the ankles.
    - ``sway``: widest oscillations for calibration, a Lissajous figure whose CoM ground
      projection reaches exactly ``sway_forward_m`` ahead of and ``sway_backward_m`` behind the
      ankle line and ``sway_lateral_m`` to either side (:attr:`sway_extremes_m`).
    - ``lean-fwd`` / ``lean-bwd``: a slow lean by ``lean_m`` from the quiet offset, out past a
      typical deadband zone and back, once per ``lean_period_s``.

    ``hand_W``, when given, is where the right hand is at time t (3,) [m] in W, e.g. on the
    handle of a stand-in robot; otherwise the hand hangs at the end of the forearm.
    """

    motion: Motion = "quiet"
    com_height_m: float = 0.95
    stance_width_m: float = 0.20
    ankle_height_m: float = 0.08
    quiet_offset_m: float = 0.03
    sway_forward_m: float = 0.10
    sway_backward_m: float = 0.05
    sway_lateral_m: float = 0.08
    sway_period_s: float = 4.0
    lean_m: float = 0.15
    lean_period_s: float = 8.0
    hand_W: Callable[[float], np.ndarray] | None = None

    def __post_init__(self) -> None:
        if self.motion not in MOTIONS:
            raise ValueError(f"unknown motion {self.motion!r}; choose from {', '.join(MOTIONS)}")

    @property
    def sway_extremes_m(self) -> dict[str, float]:
        """CoM ground projection extremes of ``sway`` in W: x forward/backward, y left/right."""
        return {
            "forward": self.sway_forward_m,
            "backward": -self.sway_backward_m,
            "left": self.sway_lateral_m,
            "right": -self.sway_lateral_m,
        }

    def com_ground_W(self, t: float) -> tuple[float, float]:
        """CoM ground projection (x, y) in W at time ``t``."""
        tau = 2 * math.pi
        if self.motion == "quiet":
            return (
                self.quiet_offset_m + 0.008 * math.sin(tau * t / 3.3),
                0.005 * math.sin(tau * t / 5.1),
            )
        if self.motion == "sway":
            centre = (self.sway_forward_m - self.sway_backward_m) / 2
            amplitude = (self.sway_forward_m + self.sway_backward_m) / 2
            return (
                centre + amplitude * math.sin(tau * t / self.sway_period_s),
                self.sway_lateral_m * math.sin(tau * t / (1.5 * self.sway_period_s)),
            )
        lean = self.lean_m * math.sin(math.pi * t / self.lean_period_s) ** 2
        sign = 1.0 if self.motion == "lean-fwd" else -1.0
        return self.quiet_offset_m + sign * lean, 0.0

    def com_W(self, t: float) -> np.ndarray:
        """CoM (3,) in W [m] at time ``t``: on a sphere of the pendulum length about the ankles."""
        x, y = self.com_ground_W(t)
        length = self.com_height_m - self.ankle_height_m
        return np.array([x, y, self.ankle_height_m + math.sqrt(length**2 - x * x - y * y)])

    def com_vel_W(self, t: float) -> np.ndarray:
        """CoM velocity (3,) in W [m/s] (central difference)."""
        h = DERIVATIVE_STEP_S
        return (self.com_W(t + h) - self.com_W(t - h)) / (2 * h)

    def com_acc_W(self, t: float) -> np.ndarray:
        """CoM acceleration (3,) in W [m/s²] (central difference)."""
        h = DERIVATIVE_STEP_S
        return (self.com_W(t + h) - 2 * self.com_W(t) + self.com_W(t - h)) / (h * h)

    def elbow_rad(self, t: float) -> float:
        """Right elbow flexion [rad]: the arm on the handle, flexed 25° ± 10°."""
        return math.radians(25.0 + 10.0 * math.sin(2 * math.pi * t / 2.5))

    def ankle_W(self, side: Literal["left", "right"]) -> np.ndarray:
        """Ankle joint (3,) in W [m]: the fixed origin of that foot segment."""
        y = self.stance_width_m / 2 * (1.0 if side == "left" else -1.0)
        return np.array([0.0, y, self.ankle_height_m])

    def T_W_foot(self, side: Literal["left", "right"]) -> np.ndarray:
        """Foot segment pose (4, 4) in W: at the ankle, x along the foot (= W's x)."""
        T = np.eye(4)
        T[:3, 3] = self.ankle_W(side)
        return T

    def segment_poses(self, t: float) -> tuple[SegmentPose, ...]:
        """All 23 segments at time ``t``, as MVN sends them in type 02 (metres, w-first)."""
        pivot = np.array([0.0, 0.0, self.ankle_height_m])
        lean = self.com_W(t) - pivot
        q_body = _quaternion_tilting_z_to(lean / np.linalg.norm(lean))
        R_body = quaternion_matrix(tuple(q_body))
        poses: dict[int, tuple[np.ndarray, np.ndarray]] = {
            s: (pivot + R_body @ (np.asarray(p) - pivot), q_body) for s, p in UPRIGHT_W.items()
        }
        flexion = self.elbow_rad(t)
        q_forearm = _quaternion_mul(
            q_body, np.array([math.cos(flexion / 2), 0.0, -math.sin(flexion / 2), 0.0])
        )
        elbow = poses[Segment.RIGHT_UPPER_ARM][0] + R_body @ np.array([0.0, 0.0, -UPPER_ARM_M])
        wrist = elbow + quaternion_matrix(tuple(q_forearm)) @ np.array([0.0, 0.0, -FOREARM_M])
        poses[Segment.RIGHT_FOREARM] = (elbow, q_forearm)
        hand = wrist if self.hand_W is None else np.asarray(self.hand_W(t), dtype=float)
        poses[Segment.RIGHT_HAND] = (hand, q_forearm)
        identity = np.array([1.0, 0.0, 0.0, 0.0])
        feet: tuple[tuple[Literal["left", "right"], Segment, Segment], ...] = (
            ("left", Segment.LEFT_FOOT, Segment.LEFT_TOE),
            ("right", Segment.RIGHT_FOOT, Segment.RIGHT_TOE),
        )
        for side, foot, toe in feet:
            poses[foot] = (self.ankle_W(side), identity)
            poses[toe] = (self.ankle_W(side) + np.asarray(TOE_OFFSET_M), identity)
        return tuple(
            SegmentPose(
                int(s),
                (float(p[0]), float(p[1]), float(p[2])),
                (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            )
            for s, (p, q) in sorted(poses.items())
        )

    def joint_angles(self, t: float) -> tuple[JointAngle, ...]:
        """MVN's 22 joints [deg]; all neutral except the right elbow's flexion (z).

        Local point IDs are 0 (placeholders: the receiver matches joints by segment only).
        """
        flexion_deg = math.degrees(self.elbow_rad(t))
        return tuple(
            JointAngle(
                point_id(parent, 0),
                point_id(child, 0),
                (0.0, 0.0, flexion_deg if (parent, child) == ELBOW else 0.0),
            )
            for parent, child in JOINTS
        )


class XsensEmulator(Closing):
    """Sends a :class:`SyntheticPerson` to ``host:port`` as MVN datagrams at ``rate_hz``.

    Sample ``n`` (counter ``first_counter + n``) shows the person at ``t = n / rate_hz``.
    ``garbage_every``/``other_types_every`` = N > 0 add one malformed datagram / one time-code
    datagram (type 25) every N samples. ``units="cm"`` sends positions (02, 24) in centimetres,
    as some MVN versions do. ``up="y"`` sends the world Y-up, (x, y, z) of W as (y, z, x), the
    inverse of the Y-up to Z-up mapping of Xsens' example parser (``convertFromYupToZup``).
    ``legacy_header`` zeroes header bytes 17-23 as MVN versions before 2018 do.
    ``source`` binds the sending socket to a local address.
    """

    def __init__(
        self,
        person: SyntheticPerson,
        host: str = "127.0.0.1",
        port: int = 9763,
        rate_hz: float = 240.0,
        garbage_every: int = 0,
        *,
        other_types_every: int = 0,
        units: Literal["m", "cm"] = "m",
        up: Literal["z", "y"] = "z",
        legacy_header: bool = False,
        first_counter: int = 0,
        max_datagram_size: int = MAX_DATAGRAM_SIZE,
        source: str = "",
    ):
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.person = person
        self.rate_hz = rate_hz
        self.first_counter = first_counter
        self.counter = first_counter  # the next sample to send
        self._garbage_every = garbage_every
        self._other_types_every = other_types_every
        self._position_scale = {"m": 1.0, "cm": 100.0}[units]
        self._axes = {"z": [0, 1, 2], "y": [1, 2, 0]}[up]  # W components sent as x, y, z
        self._legacy_header = legacy_header
        self._max_datagram_size = max_datagram_size
        try:
            self._target = (socket.gethostbyname(host), port)
        except OSError as err:
            raise DriverError(f"cannot resolve the Xsens emulator target {host!r}: {err}") from None
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if source:
            try:
                self._socket.bind((source, 0))
            except OSError as err:
                self._socket.close()
                raise DriverError(f"cannot send from {source}: {err.strerror or err}") from None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sample_time(self, counter: int) -> float:
        """Time [s] of the person shown by the sample with this counter."""
        return (counter - self.first_counter) / self.rate_hz

    def reset_counter(self, counter: int) -> None:
        """Restart the sample counter at ``counter`` (as MVN does on a new recording); the
        person's motion goes on where it was."""
        self.first_counter += counter - self.counter
        self.counter = counter

    def sample_datagrams(self, counter: int) -> list[bytes]:
        """The type 02, 20 and 24 datagrams of one sample, in that order."""
        t = self.sample_time(counter)
        person, scale, axes = self.person, self._position_scale, self._axes
        stamp = {"time_code_ms": int(t * 1000) & 0xFFFFFFFF}

        i, j, k = axes

        def sent(v_W: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
            return float(v_W[i]) * scale, float(v_W[j]) * scale, float(v_W[k]) * scale

        segments = [
            SegmentPose(
                s.segment_id,
                sent(s.position),
                (
                    s.quaternion_wxyz[0],
                    s.quaternion_wxyz[1 + i],
                    s.quaternion_wxyz[1 + j],
                    s.quaternion_wxyz[1 + k],
                ),
            )
            for s in person.segment_poses(t)
        ]
        datagrams = [
            *build_pose_quaternion(
                counter, segments, max_datagram_size=self._max_datagram_size, **stamp
            ),
            *build_joint_angles(
                counter,
                person.joint_angles(t),
                max_datagram_size=self._max_datagram_size,
                **stamp,
            ),
            build_center_of_mass(
                counter,
                sent(person.com_W(t)),
                sent(person.com_vel_W(t)),
                sent(person.com_acc_W(t)),
                **stamp,
            ),
        ]
        return [with_legacy_header(d) for d in datagrams] if self._legacy_header else datagrams

    def send_sample(self) -> int:
        """Send the next sample (plus any scheduled extra datagrams); return its counter."""
        counter = self.counter
        datagrams = self.sample_datagrams(counter)
        n = counter - self.first_counter + 1
        if self._garbage_every and n % self._garbage_every == 0:
            datagrams.append(_garbage(n // self._garbage_every, datagrams[0]))
        if self._other_types_every and n % self._other_types_every == 0:
            text = time.strftime("%H:%M:%S", time.gmtime(self.sample_time(counter))) + ".000"
            payload = len(text).to_bytes(4, "big") + text.encode("ascii")
            datagrams.append(build_datagram(TIME_CODE, counter, payload))
        for datagram in datagrams:
            try:
                self._socket.sendto(datagram, self._target)
            except OSError as err:
                host, port = self._target
                raise DriverError(f"cannot send MVN datagrams to {host}:{port}: {err}") from None
        self.counter = (counter + 1) & 0xFFFFFFFF
        return counter

    def run(self, duration_s: float | None = None) -> int:
        """Stream in real time for ``duration_s`` (None: until :meth:`stop`); samples sent."""
        period = 1.0 / self.rate_hz
        total = None if duration_s is None else round(duration_s * self.rate_hz)
        start = time.monotonic()
        sent = 0
        while not self._stop.is_set() and (total is None or sent < total):
            self.send_sample()
            sent += 1
            delay = start + sent * period - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
        return sent

    def start(self) -> None:
        """Stream from a background thread (tests only; the control loop never uses threads)."""
        if self._thread is not None:
            raise RuntimeError("the emulator is already streaming")
        self._thread = threading.Thread(target=self.run, name="xsens-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the background stream, if any; safe to call more than once."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self._stop.clear()

    def close(self) -> None:
        self.stop()
        self._socket.close()


def _garbage(index: int, valid: bytes) -> bytes:
    """A malformed datagram, cycling through the ways a stream goes wrong."""
    kinds = (
        b"not an MVN datagram",  # shorter than the header
        b"XXXX" + valid[4:],  # bad identifier
        valid[:-5],  # truncated: payload size field disagrees
        valid[:28] + b"\x7f\xc0\x00\x00" + valid[32:],  # NaN as the first segment's x
    )
    return kinds[index % len(kinds)]


@click.command("xsens")
@click.option("--motion", type=click.Choice(MOTIONS), default="sway", show_default=True)
@click.option("--host", default="127.0.0.1", show_default=True, help="Receiver address.")
@click.option("--port", type=click.IntRange(1, 65535), default=9763, show_default=True)
@click.option(
    "--rate", type=click.FloatRange(1, 1000), default=240.0, show_default=True, help="Hz."
)
@click.option(
    "--duration",
    type=click.FloatRange(0, min_open=True),
    default=None,
    help="Seconds to stream [default: until Ctrl-C].",
)
@click.option(
    "--garbage",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Add one malformed datagram every N samples (0 = none).",
)
def emulate_xsens(
    motion: Motion, host: str, port: int, rate: float, duration: float | None, garbage: int
) -> None:
    """Stream a synthetic standing person as Xsens MVN datagrams (types 02, 20, 24)."""
    with XsensEmulator(SyntheticPerson(motion), host, port, rate, garbage) as emulator:
        extra = f", a malformed datagram every {garbage} samples" if garbage else ""
        length = f"for {duration:g} s" if duration else "until Ctrl-C"
        click.echo(
            f"streaming MVN '{motion}' (types 02, 20, 24) at {rate:g} Hz to {host}:{port}"
            f"{extra}, {length}"
        )
        with contextlib.suppress(KeyboardInterrupt):
            emulator.run(duration)
