"""The DZ edge the CoP has crossed, seen from the robot's side (docs/method.md#strategies): its
inward normal, the CoP mirrored across it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from balancebot.core.interfaces import BalanceState
from balancebot.core.types import FloatArray


@dataclass(frozen=True)
class Mirror:
    """MBA geometry in W: the CoP mirrored across the mirror line, outside the DZ only."""

    cop_mirrored_W: FloatArray  # (2,) m; the CoP itself when it is not outside the line
    distance_m: float  # Δc_p = max(0, distance of the CoP outside the line) [m]
    p1_W: FloatArray  # (3,) the line's horizontal inward unit normal (toward the DZ)


def inward_normal(edge_W: tuple[FloatArray, FloatArray], dz_W: FloatArray) -> FloatArray:
    """(2,) unit normal of the edge line pointing toward the DZ (its vertex mean).

    The right edge of the unit square: inward is −x:

    >>> square = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    >>> inward_normal((square[1], square[2]), square).tolist()
    [-1.0, 0.0]
    """
    (ax, ay), (bx, by) = edge_W[0].tolist(), edge_W[1].tolist()
    length = math.hypot(bx - ax, by - ay)
    nx, ny = -(by - ay) / length, (bx - ax) / length
    xs, ys = zip(*np.asarray(dz_W).tolist(), strict=True)
    cx, cy = sum(xs) / len(xs), sum(ys) / len(ys)
    sign = 1.0 if (cx - ax) * nx + (cy - ay) * ny >= 0.0 else -1.0
    return np.array((sign * nx, sign * ny))


def mirror_cop(cop_W: FloatArray, point_W: FloatArray, normal_in_W: FloatArray) -> Mirror:
    """Mirror the CoP across the line through ``point_W`` with unit inward normal ``n`` (W, m).

    ``Δc_p = max(0, −(c_p − a)·n)``: only the distance *outside* the line counts, so a CoP on
    the DZ side of the line (back inside, or inside the border tolerance) yields Δc_p = 0 and
    no push; p1 is always n, the inward normal, never its opposite.

    A CoP 0.2 m below the x axis, the DZ above it:

    >>> m = mirror_cop(np.array([0.5, -0.2]), np.zeros(2), np.array([0.0, 1.0]))
    >>> m.cop_mirrored_W.tolist(), m.distance_m, m.p1_W.tolist()
    ([0.5, 0.2], 0.2, [0.0, 1.0, 0.0])
    """
    cx, cy = float(cop_W[0]), float(cop_W[1])
    nx, ny = float(normal_in_W[0]), float(normal_in_W[1])
    outside = max(0.0, -((cx - float(point_W[0])) * nx + (cy - float(point_W[1])) * ny))
    mirrored = np.array((cx + 2.0 * outside * nx, cy + 2.0 * outside * ny))
    return Mirror(mirrored, outside, np.array((nx, ny, 0.0)))


def crossed_edge(balance: BalanceState) -> tuple[FloatArray, FloatArray]:
    """The DZ edge crossed at {1}: ``balance.edge_W``, else the DZ edge nearest to the CoP."""
    if balance.edge_W is not None:
        return balance.edge_W
    dz = np.asarray(balance.dz_W, dtype=float)
    ends = np.roll(dz, -1, axis=0)
    seg = ends - dz
    along = np.clip(np.einsum("ij,ij->i", balance.cop_W - dz, seg) / np.sum(seg**2, axis=1), 0, 1)
    gaps = np.linalg.norm(dz + along[:, None] * seg - balance.cop_W, axis=1)
    i = int(np.argmin(gaps))
    return dz[i], ends[i]
