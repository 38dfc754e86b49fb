"""Setpoints of the admittance (docs/method.md#strategies): the stable law and the stiff hold
around a handle pose, the principal frame of a push direction, and the ramp that fades a
stiffness in and out (never switched)."""

from __future__ import annotations

import functools
import math
from typing import TypedDict, Unpack

import numpy as np

from balancebot.core.interfaces import Setpoint
from balancebot.core.profiles import AdmittanceSection, RobotProfile
from balancebot.core.types import FloatArray


def read_only(values: tuple[float, ...] | list[float] | FloatArray) -> FloatArray:
    array = np.array(values, dtype=float)
    array.flags.writeable = False
    return array


ZERO6 = read_only(np.zeros(6))
IDENTITY3 = read_only(np.eye(3))


@functools.lru_cache(maxsize=8)
def law_arrays(
    mass: tuple[float, ...], damping: tuple[float, ...]
) -> tuple[FloatArray, FloatArray]:
    """Read-only ``(m_p, d_p)`` of a stable law, built once per profile."""
    return read_only(mass), read_only(damping)


class _Floor(TypedDict, total=False):
    """The optional floor fields of :class:`Setpoint`."""

    floor_z_W: float | None
    floor_stiffness: float
    floor_damping: float


def stable_setpoint(
    T_W_handle: FloatArray, law: AdmittanceSection, **floor: Unpack[_Floor]
) -> Setpoint:
    """The stable-state law: K = 0, the profile's mass and damping per W axis (R_WP = I).

    ``floor`` passes the optional floor fields of :class:`Setpoint` (HWA).
    """
    m_p, d_p = law_arrays(tuple(law.mass), tuple(law.damping))
    return Setpoint(np.array(T_W_handle, dtype=float), IDENTITY3, m_p, d_p, ZERO6, **floor)


def hold_setpoint(T_W_handle: FloatArray, robot: RobotProfile) -> Setpoint:
    """Stiff hold at ``T_W_handle`` (mocap stale during assistance, force cap).

    Translational stiffness ``safety.hold_stiffness`` [N/m]; each axis i gets
    ``k_i = hold_stiffness·m_i/m_1`` (the same natural frequency on all six axes, so the
    rotational stiffness in N·m/rad follows from the rotational inertia) and is critically
    damped, ``d_i = 2·sqrt(k_i·m_i)``. Call once when the hold starts and reuse the result.
    """
    m_p = np.array(robot.admittance.mass, dtype=float)
    k_p = robot.safety.hold_stiffness * m_p / m_p[0]
    return Setpoint(
        T_W_ref=np.array(T_W_handle, dtype=float),
        R_WP=IDENTITY3,
        m_p=read_only(m_p),
        d_p=read_only(2.0 * np.sqrt(k_p * m_p)),
        k_p=read_only(k_p),
    )


def principal_frame(p1_W: FloatArray) -> FloatArray:
    """``R_WP = [p1 p2 p3]``: p2 = unit(e_z × p1) (e_x × p1 when p1 is near vertical), p3 = p1 × p2.

    For a horizontal p1 this gives p3 = z.

    >>> R_WP = principal_frame(np.array([3.0, 4.0, 0.0]))
    >>> R_WP[:, 0].tolist(), R_WP[:, 1].tolist(), float(R_WP[2, 2])
    ([0.6, 0.8, 0.0], [-0.8, 0.6, 0.0], 1.0)
    """
    x1, y1, z1 = p1_W.tolist()
    n1 = math.sqrt(x1 * x1 + y1 * y1 + z1 * z1)
    x1, y1, z1 = x1 / n1, y1 / n1, z1 / n1
    x2, y2, z2 = (-y1, x1, 0.0) if abs(z1) < 0.9 else (0.0, -z1, y1)  # e_z × p1, e_x × p1
    n2 = math.sqrt(x2 * x2 + y2 * y2 + z2 * z2)
    x2, y2, z2 = x2 / n2, y2 / n2, z2 / n2
    x3, y3, z3 = y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2  # p1 × p2
    return np.array(((x1, x2, x3), (y1, y2, y3), (z1, z2, z3)))


class StiffnessRamp:
    """Level s ∈ [0, 1] moving toward 0 or 1 at rate 1/duration_s, shaped by 3φ² − 2φ³.

    Reversing mid-way continues from the current level, so s is continuous and
    ``|Δs| ≤ 1.5·Δt/duration_s`` between any two calls.
    """

    def __init__(self, duration_s: float):
        self.duration_s = duration_s
        self.reset()

    def reset(self) -> None:
        self._phase0, self._t0, self._rising = 0.0, 0.0, False

    @property
    def rising(self) -> bool:
        """Moving toward 1 (or resting there)."""
        return self._rising

    def set_rising(self, rising: bool, t: float) -> None:
        self._phase0, self._t0, self._rising = self._phase(t), t, rising

    def set(self, phase: float, rising: bool, t: float) -> None:
        """Continue from ``phase`` ∈ [0, 1] at time t (a crossfade that starts full)."""
        self._phase0, self._t0, self._rising = phase, t, rising

    def _phase(self, t: float) -> float:
        step = max(0.0, t - self._t0) / self.duration_s
        return min(1.0, self._phase0 + step) if self._rising else max(0.0, self._phase0 - step)

    def level(self, t: float) -> float:
        phase = self._phase(t)
        return phase * phase * (3.0 - 2.0 * phase)
