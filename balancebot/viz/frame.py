"""What the view draws, as one frozen record per published frame, from a tick or a log row.

Frames: W = the robot's world (the base's odometry), where the loop works; F = the feet frame
(x the way the person faces); P = the simulated person's own world (the plant's, which is F).
Everything in a :class:`SceneFrame` is in W; the simulated person is posed in P
(:func:`person_pose`, the one place the view reads the person model) and drawn as MVN's
skeleton (:func:`pose_segments`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from balancebot.core.feet import Pose2
from balancebot.core.interfaces import DzState
from balancebot.core.outcomes import Mode
from balancebot.core.physics import GRAVITY_M_S2
from balancebot.drivers.emulators.synthetic_person import JOINTS, TOE_OFFSET_M, UPRIGHT_W
from balancebot.drivers.mvn import Segment

if TYPE_CHECKING:
    from balancebot.core.anthropometry import SagittalBody
    from balancebot.runtime.loop import TickResult
    from balancebot.sim.person import Person

#: The CoP's class at a glance: inside the DZ, outside it, a hold, a stop.
COP_CLASSES = ("inside", "outside", "hold", "stop")
#: MVN's 22 joints as (parent, child) rows of ``segments_W`` (segment id − 1).
BONES: tuple[tuple[int, int], ...] = tuple((p - 1, c - 1) for p, c in JOINTS)
HEAD = Segment.HEAD - 1
_UPRIGHT_ANKLE_M, _UPRIGHT_SHOULDER_M = 0.08, 1.42  # of UPRIGHT_W's 1.75 m person
_FEET_HALF_WIDTH_M = 0.1


@dataclass(frozen=True)
class PersonPose:
    """The simulated person in P [m, rad]: ankle, forward lean, trunk (ankle → shoulder height
    along the body), half the shoulder width, and the holding arm's joints."""

    ankle_P: np.ndarray
    lean_rad: float
    trunk_m: float
    half_width_m: float
    shoulder_P: np.ndarray
    elbow_P: np.ndarray
    hand_P: np.ndarray


def person_pose(person: Person) -> PersonPose:
    """The pose of the simulated person (ankle above P's origin, sagittal arm): the one place
    the live view reads the person model."""
    b = person.body
    lean, shoulder, elbow = person.q
    ankle_P, shoulder_P = body_line(b, lean)
    b1, b2 = shoulder - lean, shoulder + elbow - lean
    elbow_P = shoulder_P + b.upper_arm_length_m * np.array([math.sin(b1), 0.0, -math.cos(b1)])
    hand_P = elbow_P + b.forearm_length_m * np.array([math.sin(b2), 0.0, -math.cos(b2)])
    return PersonPose(ankle_P, lean, b.shoulder_m, b.shoulder_y_m, shoulder_P, elbow_P, hand_P)


def body_line(body: SagittalBody, lean_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The ankle (above P's origin) and the holding shoulder (3,) in P [m] of the straight
    body leaning forward by ``lean_rad`` about the ankle."""
    ankle = np.array([0.0, 0.0, body.ankle_height_m])
    shoulder = ankle + body.shoulder_m * np.array([math.sin(lean_rad), 0.0, math.cos(lean_rad)])
    shoulder[1] = -body.shoulder_y_m
    return ankle, shoulder


def pose_segments(pose: PersonPose) -> np.ndarray:
    """The simulated person as MVN's 23 segment origins (23, 3) in P [m], to draw as a
    skeleton: the straight body (MVN's upright layout, its heights scaled to ``trunk_m`` and
    leaned about the ankle), the holding (right) arm as posed, the other arm hanging."""
    c, s = math.cos(pose.lean_rad), math.sin(pose.lean_rad)
    k = pose.trunk_m / (_UPRIGHT_SHOULDER_M - _UPRIGHT_ANKLE_M)
    points = np.zeros((23, 3))
    for segment, (_, y, z) in UPRIGHT_W.items():
        h = (z - _UPRIGHT_ANKLE_M) * k  # along the body from the ankle
        points[segment - 1] = pose.ankle_P + (h * s, y, h * c)
    points[Segment.RIGHT_UPPER_ARM - 1] = pose.shoulder_P
    points[Segment.RIGHT_FOREARM - 1] = pose.elbow_P
    points[Segment.RIGHT_HAND - 1] = pose.hand_P
    for side, foot, toe in ((1, Segment.LEFT_FOOT, Segment.LEFT_TOE),
                            (-1, Segment.RIGHT_FOOT, Segment.RIGHT_TOE)):  # fmt: skip
        ankle = pose.ankle_P + (0.0, side * _FEET_HALF_WIDTH_M, 0.0)
        points[foot - 1], points[toe - 1] = ankle, ankle + TOE_OFFSET_M
    return points


@dataclass(frozen=True)
class SceneFrame:
    """One drawn instant in W (metres, newtons).

    ``cop_class`` indexes COP_CLASSES; ``edge_W`` is the DZ edge the CoP is outside of (MBA's
    mirror line), None inside; ``skeleton_W`` the person as MVN's 23 segment positions (23, 3)
    (the suit's, or the simulated person's), None when unknown; ``hand_W`` the suit's hand
    segment; ``residual_m`` the registration's RMS residual, None before a fit.
    """

    q: np.ndarray  # (9,) joints, the base in W
    T_W_F: Pose2  # (x, y, cos ψ, sin ψ)
    support_W: np.ndarray  # (N, 2)
    dz_W: np.ndarray  # (M, 2)
    cop_W: np.ndarray  # (2,)
    cop_class: int
    handle_W: np.ndarray  # (3,)
    force_W: np.ndarray  # (3,) N, the human force on the handle
    force_pct_bw: float  # |force| in % of body weight
    ref_W: np.ndarray  # (3,) admittance reference x_ref
    edge_W: tuple[np.ndarray, np.ndarray] | None = None
    residual_m: float | None = None
    skeleton_W: np.ndarray | None = None
    hand_W: np.ndarray | None = None


def cop_class(mode: str, state: int) -> int:
    """Index into COP_CLASSES: a stop, a hold (the start-up registration counts as one: no
    assistance decisions yet), else outside or inside the DZ. ``mode``: a :class:`Mode` or
    its word in a replayed log."""
    if mode == Mode.STOP:
        return 3
    if mode in (Mode.HOLD, Mode.REGISTER):
        return 2
    return 0 if state == DzState.STABLE else 1


def percent_body_weight(force_N: np.ndarray, mass_kg: float) -> float:
    """``100 · ‖f‖ / (m g)`` [% BW]."""
    return (
        100.0
        * math.hypot(*np.asarray(force_N, dtype=float)[:3].tolist())
        / (mass_kg * GRAVITY_M_S2)
    )


def frame_from_tick(
    tick: TickResult,
    q: np.ndarray,
    mass_kg: float,
    skeleton_W: np.ndarray | None = None,
    hand_W: np.ndarray | None = None,
) -> SceneFrame:
    """The frame of one control tick, with the person's newest skeleton and the suit's hand."""
    b, fit = tick.balance, tick.registration
    force = np.asarray(tick.wrench_W[:3], dtype=float)
    return SceneFrame(
        q=np.asarray(q, dtype=float),
        T_W_F=b.T_W_F,
        support_W=np.asarray(b.support_W, dtype=float),
        dz_W=np.asarray(b.dz_W, dtype=float),
        cop_W=np.asarray(b.cop_W, dtype=float),
        cop_class=cop_class(tick.mode, int(b.state)),
        handle_W=tick.T_W_handle[:3, 3],
        force_W=force,
        force_pct_bw=percent_body_weight(force, mass_kg),
        ref_W=tick.setpoint.T_W_ref[:3, 3],
        edge_W=b.edge_W,
        residual_m=None if fit is None else fit.residual_m,
        skeleton_W=skeleton_W,
        hand_W=hand_W,
    )
