"""Feet frame F and support polygon from the two MVN foot segment poses.

Foot segment frame: origin at the ankle joint, x along the foot (heel → toe). Floor: z = 0 in W.
Feet frame F: origin midway between the two ankles projected on the floor, x = the mean
horizontal heading of the two feet, z up, y = z × x (to the person's left).
Foot outline: a rectangle ``foot_length`` × ``foot_width`` whose heel lies
``heel_offset_frac · foot_length`` behind the ankle, aligned with the foot's horizontal heading.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from balancebot.core.geometry import convex_hull
from balancebot.core.types import FloatArray

Pose2 = tuple[float, float, float, float]  # (x, y, cos ψ, sin ψ): a horizontal pose


class FeetSize(Protocol):
    """The foot dimensions of a subject (a ``SubjectProfile`` has them): metres, and the heel's
    offset behind the ankle as a fraction of the foot's length."""

    @property
    def foot_length(self) -> float: ...
    @property
    def foot_width(self) -> float: ...
    @property
    def heel_offset_frac(self) -> float: ...
    @property
    def stance_width(self) -> float: ...


def foot_pose2(T_W_foot: FloatArray) -> Pose2:
    """Horizontal pose of a foot in W: ankle (x, y) and the heading of its x axis.

    A foot at (0.1, 0.2) pointing along y (its heading normalised):

    >>> T = np.eye(4)
    >>> T[:3, 3], T[:2, 0] = (0.1, 0.2, 0.08), (0.0, 2.0)
    >>> foot_pose2(T)
    (0.1, 0.2, 0.0, 1.0)
    """
    hx, hy = float(T_W_foot[0, 0]), float(T_W_foot[1, 0])
    n = math.hypot(hx, hy)
    if n < 1e-6:
        raise ValueError("foot x axis is vertical: no horizontal heading")
    return float(T_W_foot[0, 3]), float(T_W_foot[1, 3]), hx / n, hy / n


def feet_pose2(left: Pose2, right: Pose2) -> Pose2:
    """Horizontal pose of F in W: midpoint of the ankles and the mean of the two headings.

    One foot along x, the other along y: F heads at 45° (cos = sin = 1/√2):

    >>> feet_pose2((0.0, 0.1, 1.0, 0.0), (0.0, -0.1, 0.0, 1.0))
    (0.0, 0.0, 0.7071067811865475, 0.7071067811865475)
    """
    hc, hs = left[2] + right[2], left[3] + right[3]
    n = math.hypot(hc, hs)
    if n < 1e-6:
        raise ValueError("the two feet point in opposite directions: no mean heading")
    return 0.5 * (left[0] + right[0]), 0.5 * (left[1] + right[1]), hc / n, hs / n


def T_W_F(T_W_foot_left: FloatArray, T_W_foot_right: FloatArray) -> FloatArray:
    """Feet frame F in W (4, 4): origin on the floor midway between the ankles, x the mean
    horizontal heading of the feet, z up.

    >>> left, right = np.eye(4), np.eye(4)
    >>> left[:3, 3], right[:3, 3] = (0.5, 0.1, 0.08), (0.5, -0.1, 0.08)
    >>> T_W_F(left, right)[:3, 3].tolist()  # on the floor between the ankles
    [0.5, 0.0, 0.0]
    """
    x, y, c, s = feet_pose2(foot_pose2(T_W_foot_left), foot_pose2(T_W_foot_right))
    T = np.eye(4)
    T[:2, :2] = ((c, -s), (s, c))
    T[:2, 3] = (x, y)
    return T


def transform_points(pose: Pose2, pts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Points of a frame into its parent: p' = (x, y) + R(ψ) p, metres.

    A frame at (1, 0) turned by π/2: its x axis points along the parent's y:

    >>> transform_points((1.0, 0.0, 0.0, 1.0), [(1.0, 0.0)])
    [(1.0, 1.0)]
    """
    x, y, c, s = pose
    return [(x + c * px - s * py, y + s * px + c * py) for px, py in pts]


def invert_pose2(pose: Pose2) -> Pose2:
    """Inverse of a horizontal pose: (x, y, R) → (−Rᵀ(x, y), Rᵀ).

    >>> invert_pose2((1.0, 2.0, 0.0, 1.0))  # at (1, 2), turned by π/2
    (-2.0, 1.0, 0.0, -1.0)
    """
    x, y, c, s = pose
    return -(c * x + s * y), s * x - c * y, c, -s


def compose_pose2(a: Pose2, b: Pose2) -> Pose2:
    """Product a ∘ b of horizontal poses (b expressed in a's frame).

    >>> pose = (1.0, 2.0, 0.0, 1.0)
    >>> compose_pose2(pose, invert_pose2(pose))  # the identity
    (0.0, 0.0, 1.0, 0.0)
    """
    ax, ay, ac, as_ = a
    bx, by, bc, bs = b
    return ax + ac * bx - as_ * by, ay + as_ * bx + ac * by, ac * bc - as_ * bs, as_ * bc + ac * bs


def foot_outline(subject: FeetSize) -> list[tuple[float, float]]:
    """Heel and toe corners (4) of one foot in its horizontal frame (ankle at the origin), ccw."""
    heel = -subject.heel_offset_frac * subject.foot_length
    toe = heel + subject.foot_length
    w = 0.5 * subject.foot_width
    return [(heel, -w), (toe, -w), (toe, w), (heel, w)]


def support_hull(left: Pose2, right: Pose2, outline: list[tuple[float, float]]) -> FloatArray:
    """Support polygon (N, 2), ccw: convex hull of both feet's outlines placed at their poses."""
    return convex_hull(transform_points(left, outline) + transform_points(right, outline))


def support_polygon_W(
    T_W_foot_left: FloatArray, T_W_foot_right: FloatArray, subject: FeetSize
) -> FloatArray:
    """Support polygon (N, 2) in W, ccw: convex hull of both feet's heel and toe corners."""
    left, right = foot_pose2(T_W_foot_left), foot_pose2(T_W_foot_right)
    return support_hull(left, right, foot_outline(subject))


def nominal_support_F(subject: FeetSize) -> FloatArray:
    """Support polygon (N, 2) in F, ccw, for parallel feet ``stance_width`` apart (ankle to
    ankle), the left foot at y = +stance_width/2."""
    half = 0.5 * subject.stance_width
    return support_hull((0.0, half, 1.0, 0.0), (0.0, -half, 1.0, 0.0), foot_outline(subject))
