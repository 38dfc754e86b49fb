"""Typed, frozen records passed between the loop's stages, and the roles the loop talks to.

Frames (docs/conventions.md#frames): W = the robot's world (its odometry frame, z up), M =
the mocap's world (a sample's ``*_W`` fields are in M until the registration carries them into
W), S = F/T sensor, F = feet frame (origin midway between the ankles on the floor, x the way
the person faces, z up). Units SI.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

from balancebot.core.types import FloatArray


class DzState(enum.IntEnum):
    """Where the CoP is relative to the deadband zone (docs/method.md#conditions)."""

    STABLE = 0  # inside the DZ
    BORDER = 1  # condition {1}: the tick the CoP reaches the DZ border
    OUTSIDE = 2  # condition {2}: outside the DZ


@dataclass(frozen=True)
class HumanSample:
    """One merged mocap sample, world frame W, metres.

    ``t`` is the arrival time on the loop clock [s]; ``counter`` the sender's sample counter.
    Foot poses are the MVN foot segments (origin at the ankle joint, x along the foot).
    """

    t: float
    counter: int
    com_W: FloatArray  # (3,) m
    T_W_foot_left: FloatArray  # (4, 4)
    T_W_foot_right: FloatArray  # (4, 4)
    com_vel_W: FloatArray | None = None  # (3,) m/s, when the stream carries it
    elbow_rad: float | None = None  # elbow flexion of the arm holding the handle
    # Position (3,) of the hand segment that holds the handle, in the mocap world, m: paired
    # with the handle from the robot's kinematics to register the mocap world to the robot's.
    hand_W: FloatArray | None = None
    # Positions (23, 3) of MVN's segments in its segment order, m, for the live view.
    segments_W: FloatArray | None = None


@dataclass(frozen=True)
class WrenchReading:
    """Raw F/T reading in the sensor frame S: ``[f (N); tau (N·m)]`` as the sensor reports it."""

    t: float
    counter: int
    wrench_S: FloatArray  # (6,)


@dataclass(frozen=True)
class RobotState:
    """Measured joint state: q (9) = base_x [m], base_y [m], base_yaw [rad], 6 arm joints [rad]."""

    t: float
    q: FloatArray  # (9,)
    qd: FloatArray  # (9,)


@dataclass(frozen=True)
class BalanceState:
    """Balance estimate in W (docs/method.md#balance-state). Polygons are (N, 2) counter-clockwise,
    metres."""

    t: float
    cop_W: FloatArray  # (2,) CoP estimate: ground projection of the CoM (or the XCoM)
    support_W: FloatArray  # (N, 2) support polygon
    dz_W: FloatArray  # (M, 2) deadband zone in W
    state: DzState
    distance_out_m: float  # signed distance to the DZ border, > 0 outside
    edge_W: tuple[FloatArray, FloatArray] | None  # DZ edge (a, b) the CoP is outside of
    fresh: bool  # False when the mocap is stale: no new assistance decision
    # Feet frame F in W as (x [m], y [m], cos ψ, sin ψ): the person's frame (x forward)
    T_W_F: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)


@dataclass(frozen=True)
class Setpoint:
    """Admittance reference from the strategy (docs/method.md#admittance).

    ``M = H diag(m_p) Hᵀ`` etc. with ``H = diag(R_WP, R_WP)``; entries 0–2 translational
    (kg, N·s/m, N/m), 3–5 rotational (kg·m², N·m·s/rad, N·m/rad).
    """

    T_W_ref: FloatArray  # (4, 4)
    R_WP: FloatArray  # (3, 3) principal frame, columns p1 p2 p3
    m_p: FloatArray  # (6,)
    d_p: FloatArray  # (6,)
    k_p: FloatArray  # (6,)
    wrench_extra_W: FloatArray | None = None  # (6,) added force field, N and N·m
    # Unilateral floor on the admittance state (HWA): below ``floor_z_W`` the admittance adds
    # F_z = max(0, floor_stiffness·(floor_z_W − z_d) − floor_damping·ż_d); needs p3 = z.
    floor_z_W: float | None = None  # m, None = no floor
    floor_stiffness: float = 0.0  # N/m
    floor_damping: float = 0.0  # N·s/m


@dataclass(frozen=True)
class Target:
    """Desired handle pose and twist in W from the admittance: ``x_d``, ``ẋ_d = [v; ω]``."""

    T_W_d: FloatArray  # (4, 4)
    twist_W: FloatArray  # (6,)
    clamped: bool = False  # a wind-up bound held x_d back this tick


class MocapSource(Protocol):
    def latest(self) -> HumanSample | None:
        """Newest complete sample, or None when nothing new arrived."""


class WrenchSource(Protocol):
    def latest(self) -> WrenchReading | None:
        """Newest reading, or None when nothing new arrived."""


class Robot(Protocol):
    def read(self) -> RobotState: ...

    def command(self, qdot: FloatArray) -> None:
        """Joint velocities (9): base (ẋ, ẏ, ψ̇) in W and 6 arm joint rates."""

    def stop(self) -> None:
        """Controlled deceleration to rest; safe to call more than once."""


class Clock(Protocol):
    def now(self) -> float: ...

    def wait(self) -> None:
        """Block (hardware) or step physics (simulation) until the next tick."""
