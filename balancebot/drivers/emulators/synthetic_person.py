"""A synthetic standing person: the motion model behind the MVN emulator, and the ground truth
the tests compare the receiver with.

The person stands in W (z up, facing +x, y to the left) with the ankles fixed at
``(0, ±stance_width/2, ankle_height)`` and the body an inverted pendulum about the ankle midpoint:
the motion sets the CoM ground projection, the CoM height follows from the pendulum length.
Segment poses (type 02, metres), joint angles (type 20, degrees, with the right elbow) and the
CoM (type 24: position, velocity, acceleration) are all functions of time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from balancebot.drivers.mvn import (
    JointAngle,
    Segment,
    SegmentPose,
    point_id,
)
from balancebot.drivers.xsens import ELBOW, quaternion_matrix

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
